"""A show: every drone's trajectory as piecewise Bézier curves on one clock
(docs/shows.md, "The show model").

Each drone has knots t_0 < t_1 < ... < t_K (show seconds, absolute) and, on
each segment [t_k, t_k+1], a Bézier curve of degree D with control points
b_0 .. b_D (ENU metres; b_0 is the previous segment's b_D, so the curve is
continuous). With u = (t - t_k) / (t_k+1 - t_k),

    p(t) = sum_j C(D, j) u^j (1 - u)^(D - j) b_j.

Before its first knot a drone stands at its first point, after its last at
its last point (the Skybrush reading of a trajectory). Every format dcdc
reads or writes is this model: a .skyc segment is a Bézier curve of degree
1 to 3 (its keyframe's control points), a Crazyflie piece a polynomial of
degree 7 (converted exactly), a CSV file straight lines between its rows.

The Bernstein facts the certificate and the limits rest on, all exact:

* convex hull: on a segment the curve lies in the convex hull of its
  control points, so each coordinate lies between its control points'
  extremes, and any convex function of p (a norm) is at most its largest
  value at a control point;
* derivatives: p' is a Bézier curve of degree D - 1 with control points
  D (b_j+1 - b_j) / T (the hodograph), so speed and acceleration are bounded
  the same way;
* subdivision (de Casteljau): the part of a segment over [u0, u1] is again a
  Bézier curve of degree D, with control points computed exactly
  (:func:`restrict`); its hull is tighter, and converges to the curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MAX_DEGREE = 7


class ShowError(ValueError):
    """A show file or show data that cannot be used (names the file, the drone
    and the keyframe or row, and the value)."""


@dataclass
class Drone:
    """One drone's trajectory. times: (K+1,) knots, show seconds, strictly
    increasing; control: (K, D+1, 3) each segment's Bézier control points,
    ENU m; home / land_at: (3,) or None (the first / last point when None);
    takeoff_s: when it leaves the ground (show seconds; the first knot by
    default)."""

    name: str
    times: np.ndarray
    control: np.ndarray
    home: np.ndarray | None = None
    land_at: np.ndarray | None = None
    takeoff_s: float | None = None

    @property
    def degree(self) -> int:
        return self.control.shape[1] - 1

    @property
    def start_s(self) -> float:
        return float(self.times[0])

    @property
    def end_s(self) -> float:
        return float(self.times[-1])

    @property
    def first_point(self) -> np.ndarray:
        return self.control[0, 0]

    @property
    def last_point(self) -> np.ndarray:
        return self.control[-1, -1]

    def elevated(self, degree: int) -> "Drone":
        """The same curves written with `degree` >= self.degree."""
        if degree == self.degree:
            return self
        return Drone(self.name, self.times, elevate(self.control, degree), self.home, self.land_at,
                     self.takeoff_s)

    def derivative(self, t, order: int = 0) -> np.ndarray:
        """(T, 3) d^order p / dt^order at show times t (T,) s (holds outside)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.control) - 1)
        T = self.times[k + 1] - self.times[k]
        u = np.clip((t - self.times[k]) / T, 0.0, 1.0)
        c = self.control[k]
        for _ in range(order):
            c = hodograph(c, T)
        out = bezier_eval(c, u)
        if order:
            out[(t < self.times[0]) | (t > self.times[-1])] = 0.0
        return out


@dataclass
class Show:
    """Drones on one clock. origin: the local frame's geodetic origin
    ({"lat_deg", "lon_deg", "amsl_m", "orientation_deg"}: the x axis's
    heading, degrees from north) or None; meta: title and other fields of
    the file it came from; source: where it came from (a path)."""

    drones: list[Drone]
    origin: dict[str, float] | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    interpolation: str = "bezier"  # "linear" for a CSV show (its stated interpolation)

    @property
    def n(self) -> int:
        return len(self.drones)

    @property
    def names(self) -> list[str]:
        return [d.name for d in self.drones]

    @property
    def degree(self) -> int:
        return max(d.degree for d in self.drones)

    @property
    def start_s(self) -> float:
        return min(d.start_s for d in self.drones)

    @property
    def end_s(self) -> float:
        return max(d.end_s for d in self.drones)

    @property
    def segments(self) -> int:
        return sum(len(d.control) for d in self.drones)

    def positions(self, t) -> np.ndarray:
        """(T, N, 3) positions, ENU m, at show times t (T,) s."""
        return self.derivative(t, 0)

    def derivative(self, t, order: int) -> np.ndarray:
        """(T, N, 3) d^order p / dt^order at show times t (T,) s."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([d.derivative(t, order) for d in self.drones], axis=1)

    def pieces(self) -> "Pieces":
        return Pieces.of(self)


@dataclass
class Pieces:
    """Every segment of every drone in flat arrays, for vectorised work:
    start (M,) s, duration (M,) s, control (M, D+1, 3) at the show's degree,
    drone (M,) its drone's index; first (N,) each drone's first segment;
    count (N,) its number of segments."""

    start: np.ndarray
    duration: np.ndarray
    control: np.ndarray
    drone: np.ndarray
    first: np.ndarray
    count: np.ndarray

    @classmethod
    def of(cls, show: Show) -> "Pieces":
        degree = show.degree
        count = np.array([len(d.control) for d in show.drones])
        first = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(int)
        return cls(np.concatenate([d.times[:-1] for d in show.drones]),
                   np.concatenate([np.diff(d.times) for d in show.drones]),
                   np.concatenate([elevate(d.control, degree) for d in show.drones]),
                   np.repeat(np.arange(show.n), count), first, count)


# ------------------------------------------------------------ Bernstein tools

def natural_key(name: str) -> list:
    """Sort key that orders 'agent-2' before 'agent-10' (files of a folder)."""
    import re

    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def bezier_eval(control: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points (S, 3) of Bézier curves control (S, D+1, 3) at u (S,) in [0, 1]
    (de Casteljau: stable, and exact at the ends)."""
    b = np.array(control, dtype=float, copy=True)
    u = np.asarray(u, dtype=float)[:, None, None]
    for r in range(b.shape[1] - 1, 0, -1):
        b = (1.0 - u) * b[:, :r] + u * b[:, 1:r + 1]
    return b[:, 0]


def hodograph(control: np.ndarray, duration: np.ndarray) -> np.ndarray:
    """Control points (S, D, 3) of dp/dt of Bézier curves (S, D+1, 3) over
    segments of `duration` (S,) s (degree 0 curves: zero)."""
    d = control.shape[1] - 1
    if d == 0:
        return np.zeros_like(control)
    return d * np.diff(control, axis=1) / np.asarray(duration, dtype=float)[:, None, None]


def elevate(control: np.ndarray, degree: int) -> np.ndarray:
    """The same curves (S, D+1, 3) written with control points of `degree` >= D."""
    c = np.asarray(control, dtype=float)
    while c.shape[1] - 1 < degree:
        d = c.shape[1] - 1
        j = np.arange(1, d + 1)[None, :, None] / (d + 1)
        inner = j * c[:, :-1] + (1 - j) * c[:, 1:]
        c = np.concatenate([c[:, :1], inner, c[:, -1:]], axis=1)
    return c


def restrict(control: np.ndarray, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
    """Control points (S, D+1, 3) of the parts over [u0, u1] (S,) of the
    Bézier curves control (S, D+1, 3): de Casteljau at u1 keeps [0, u1], then
    at u0 / u1 keeps its right part."""
    u0 = np.asarray(u0, dtype=float)
    u1 = np.asarray(u1, dtype=float)
    left = _split(control, u1)[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(u1 > 0, u0 / u1, 0.0)
    return _split(left, s)[1]


def _split(control: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """de Casteljau at u (S,): (left, right) control points, each (S, D+1, 3)."""
    b = np.array(control, dtype=float, copy=True)
    u = np.asarray(u, dtype=float)[:, None, None]
    d = b.shape[1] - 1
    left = [b[:, 0]]
    right = [b[:, d]]
    for r in range(d, 0, -1):
        b = (1.0 - u) * b[:, :r] + u * b[:, 1:r + 1]
        left.append(b[:, 0])
        right.append(b[:, r - 1])
    return np.stack(left, axis=1), np.stack(right[::-1], axis=1)


def power_to_bezier(coefficients: np.ndarray, duration: np.ndarray) -> np.ndarray:
    """Control points (S, D+1, 3) of polynomials sum_k c_k tau^k in tau in
    [0, duration] (S,) s, from coefficients (S, 3, D+1) (power basis in
    seconds, as a Crazyflie piece)."""
    c = np.asarray(coefficients, dtype=float)
    d = c.shape[-1] - 1
    # in u = tau / T: a_k = c_k T^k; then b_j = sum_{k<=j} C(j,k)/C(d,k) a_k
    T = np.asarray(duration, dtype=float)[:, None, None]
    a = c * T ** np.arange(d + 1)
    b = np.zeros_like(a)
    for j in range(d + 1):
        for k in range(j + 1):
            b[..., j] += (math.comb(j, k) / math.comb(d, k)) * a[..., k]
    return np.transpose(b, (0, 2, 1))


def bezier_to_power(control: np.ndarray, duration: np.ndarray) -> np.ndarray:
    """Coefficients (S, 3, D+1) in tau seconds of Bézier curves (S, D+1, 3)
    over [0, duration] (S,): the inverse of :func:`power_to_bezier`."""
    b = np.transpose(np.asarray(control, dtype=float), (0, 2, 1))
    d = b.shape[-1] - 1
    a = np.zeros_like(b)
    for k in range(d + 1):  # a_k = C(d,k) sum_{j<=k} (-1)^(k-j) C(k,j) b_j
        for j in range(k + 1):
            a[..., k] += math.comb(d, k) * (-1) ** (k - j) * math.comb(k, j) * b[..., j]
    T = np.asarray(duration, dtype=float)[:, None, None]
    return a / T ** np.arange(d + 1)
