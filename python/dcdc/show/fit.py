"""Fitting a vehicle timeline with Bézier segments (docs/shows.md, "The fit").

Every drone gets Hermite Bézier segments on knots shared by all drones:
degree 3 (position and velocity at both knots: C1, a .skyc cubic segment)
or degree 5 (position, velocity and acceleration: C2, the Crazyflie's
pieces, elevated to degree 7 when written). The knots start at the legs'
ends (where the timeline's smoothness may change) cut to at most
`max_segment_s`, on a millisecond grid (the resolution of a .skyc file's
timestamps and of its binary durations); a segment whose deviation from the
timeline exceeds the tolerance is halved until none does.

The deviation is measured after the control points are rounded to
`round_m` (what the file holds): on every segment at 32 interior points plus
the knots, per axis, against the timeline (the mission's own evaluation).
It is a sampled maximum, not a bound; the certificate runs on the curves
as written (dcdc.show.certify), and counts this deviation in its delta when
asked (``fit_error_m``), so that it also covers a vehicle that tracks the
original timeline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..mission import Mission
from .curves import Drone, Show, bezier_eval
from .source import breaks

MAX_SEGMENT_S = 65.535  # a .skyc segment's duration is a 16-bit count of milliseconds
TICK_S = 1e-3  # knots on a millisecond grid
_SAMPLES = 32  # interior points per segment where the deviation is measured
_CHUNK = 3_000_000  # doubles per evaluation chunk


@dataclass
class FitReport:
    """What the fit reached: `max_deviation_m` (sampled, per axis, after
    rounding) at drone `worst_drone` and show time `worst_time_s`; the
    `segments` per drone (shared knots) and their `shortest_s` /
    `longest_s`; the `degree` and `tolerance_m` asked; `rounding_m`."""

    degree: int
    tolerance_m: float
    max_deviation_m: float
    worst_drone: str
    worst_time_s: float
    segments: int
    shortest_s: float
    longest_s: float
    rounding_m: float | None
    rounds: int
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def drone_names(mission: Mission) -> list[str]:
    return [f"agent-{a}" for a in mission.agent_ids]


def hermite(p0, v0, a0, p1, v1, a1, T: np.ndarray, degree: int) -> np.ndarray:
    """Control points (..., degree+1, 3) of the Hermite Bézier segments of
    `degree` 3 (p, v at both ends) or 5 (p, v, a) over durations T, from
    (..., 3) end states (T broadcast against their leading axes)."""
    T = np.asarray(T, dtype=float)[..., None]
    if degree == 3:
        return np.stack([p0, p0 + v0 * T / 3, p1 - v1 * T / 3, p1], axis=-2)
    if degree == 5:
        T2 = T * T / 20.0
        return np.stack([p0, p0 + v0 * T / 5, p0 + 2 * v0 * T / 5 + a0 * T2,
                         p1 - 2 * v1 * T / 5 + a1 * T2, p1 - v1 * T / 5, p1], axis=-2)
    raise ValueError(f"Hermite segments have degree 3 or 5, got {degree}")


def initial_knots(mission: Mission, longest_s: float) -> np.ndarray:
    b = np.unique(np.round(breaks(mission) / TICK_S) * TICK_S)
    knots = [b[0]]
    for a, c in zip(b[:-1], b[1:]):
        pieces = max(1, math.ceil((c - a) / longest_s - 1e-12))
        inner = np.round((a + (c - a) * np.arange(1, pieces) / pieces) / TICK_S) * TICK_S
        knots.extend(inner.tolist())
        knots.append(c)
    return np.unique(np.array(knots))


def _control(mission: Mission, knots: np.ndarray, degree: int, round_m: float | None) -> np.ndarray:
    """(K, N, degree+1, 3) the Hermite segments between the knots."""
    p = mission.derivative(knots, 0)
    v = mission.derivative(knots, 1)
    a = mission.derivative(knots, 2) if degree == 5 else np.zeros_like(p)
    T = np.diff(knots)[:, None]
    c = hermite(p[:-1], v[:-1], a[:-1], p[1:], v[1:], a[1:], T, degree)
    if round_m:
        c = np.round(c / round_m) * round_m
        c[1:, :, 0] = c[:-1, :, -1]  # one rounded point per knot
    return c


def deviation(mission: Mission, knots: np.ndarray, control: np.ndarray,
              samples: int = _SAMPLES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per segment (K,): the largest per-axis deviation over the drones at
    `samples` interior points and the knots, the drone and the time."""
    K, n = control.shape[:2]
    u = np.r_[0.0, (np.arange(1, samples + 1)) / (samples + 1), 1.0]
    worst = np.zeros(K)
    who = np.zeros(K, dtype=int)
    when = np.zeros(K)
    step = max(1, _CHUNK // max(1, len(u) * n * 3))
    for a in range(0, K, step):
        ks = np.arange(a, min(K, a + step))
        t = (knots[ks][:, None] + np.diff(knots)[ks][:, None] * u[None, :])  # (k, S)
        truth = mission.positions(t.ravel()).reshape(len(ks), len(u), n, 3)
        c = control[ks]  # (k, N, D+1, 3)
        uu = np.broadcast_to(u[None, :, None], (len(ks), len(u), n)).ravel()
        cc = np.broadcast_to(c[:, None], (len(ks), len(u)) + c.shape[1:]).reshape(-1, *c.shape[2:])
        fitted = bezier_eval(cc, uu).reshape(len(ks), len(u), n, 3)
        err = np.abs(fitted - truth).max(axis=3)  # (k, S, N)
        flat = err.reshape(len(ks), -1)
        arg = flat.argmax(axis=1)
        worst[ks] = flat[np.arange(len(ks)), arg]
        who[ks] = arg % n
        when[ks] = t[np.arange(len(ks)), arg // n]
    return worst, who, when


def fit_show(mission: Mission, degree: int = 3, tolerance_m: float = 0.05,
             max_segment_s: float = 20.0, round_m: float | None = 1e-3,
             names: list[str] | None = None, max_rounds: int = 40) -> tuple[Show, FitReport]:
    """The show of `mission`: Bézier segments of `degree` (3 or 5) on shared
    knots, each at most `max_segment_s` (<= 65.535 s) long, within
    `tolerance_m` per axis of the timeline where the knots allow (see the
    module docstring); control points rounded to `round_m` (None: not
    rounded). Raises ValueError for an unusable argument."""
    if degree not in (3, 5):
        raise ValueError(f"fit degree must be 3 or 5, got {degree}")
    if not (tolerance_m > 0 and math.isfinite(tolerance_m)):
        raise ValueError(f"--tolerance must be a positive number of metres, got {tolerance_m:g}")
    if round_m is not None and not 0 < round_m <= tolerance_m / 4:
        raise ValueError(f"rounding of {round_m:g} m is too coarse for a tolerance of "
                         f"{tolerance_m:g} m (at most a quarter of it)")
    if not 0.002 <= max_segment_s <= MAX_SEGMENT_S:
        raise ValueError(f"segment length must be in [0.002, {MAX_SEGMENT_S}] s, got "
                         f"{max_segment_s:g}")
    names = names or drone_names(mission)
    knots = initial_knots(mission, max_segment_s)
    notes: list[str] = []
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        control = _control(mission, knots, degree, round_m)
        worst, _, _ = deviation(mission, knots, control, samples=16)
        lengths = np.diff(knots)
        split = np.flatnonzero((worst > 0.8 * tolerance_m) & (lengths >= 2 * TICK_S))
        if split.size == 0:
            break
        mids = np.round((knots[split] + lengths[split] / 2) / TICK_S) * TICK_S
        knots = np.unique(np.r_[knots, mids])
    control = _control(mission, knots, degree, round_m)
    worst, who, when = deviation(mission, knots, control)
    k = int(np.argmax(worst))
    if worst[k] > tolerance_m:
        notes.append(f"the deviation {worst[k]:.4f} m is above the tolerance {tolerance_m:g} m "
                     f"(segments of {np.diff(knots).min() * 1e3:.0f} ms at least)")
    lengths = np.diff(knots)
    report = FitReport(degree, tolerance_m, float(worst[k]), names[int(who[k])], float(when[k]),
                       len(lengths), float(lengths.min()), float(lengths.max()), round_m, rounds,
                       notes)
    homes = mission.home_positions
    pads = mission.pad_positions
    drones = [_trimmed(Drone(names[i], knots.copy(), control[:, i], homes[i].copy(), pads[i].copy()))
              for i in range(mission.n)]
    return Show(drones, meta={"title": f"dcdc: {mission.plan.scenario.name}"}), report


def _trimmed(drone: Drone) -> Drone:
    """The drone without its leading and trailing segments standing exactly
    at its first and last points (its time on the ground before take-off
    and after landing): the take-off time is its first knot."""
    c = drone.control
    still_first = np.all(c == c[0, 0], axis=(1, 2))
    still_last = np.all(c == c[-1, -1], axis=(1, 2))
    a = int(np.argmin(still_first)) if not still_first.all() else 0
    b = len(c) - int(np.argmin(still_last[::-1])) if not still_last.all() else len(c)
    if b <= a:
        a, b = 0, len(c)
    drone = Drone(drone.name, drone.times[a:b + 1], c[a:b], drone.home, drone.land_at)
    drone.takeoff_s = drone.start_s
    return drone
