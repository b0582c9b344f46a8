"""The mission: every vehicle's whole setpoint timeline on one clock
(docs/mission.md, "The mission").

A mission is a sequence of legs on the mission clock (seconds from 0, the
first vehicle on the ground): each leg is either the plan itself, or one
polynomial of degree <= 5 per agent and axis in the leg's own time
tau = t - t_start (power basis, coefficients (N, 3, 6)). Legs carry the name
of their phase; consecutive legs of one name make the phase
(``ground, takeoff, transit-in, lead-in, plan, lead-out, transit-out,
landing, ground``).

A mission file (``mission.npz``) embeds the plan as the plan file holds it
(:meth:`dcdc.plan.Plan.npz_fields`), and adds the spots, the assignments,
the legs' coefficients and how the mission was built: self-contained, and
read by :func:`load_mission` without pickles.
"""

from __future__ import annotations

import bisect
import json
from dataclasses import dataclass, field
from math import comb
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..jsonsafe import jsonable
from ..mavlink.tracking import quintic_coefficients
from ..plan import PLAN_FORMAT, Plan, PlanError, plan_from_fields, read_npz
from .homes import Spots

MISSION_FORMAT = "dcdc-mission-1"
DEGREE = 5  # legs are polynomials of at most this degree

PHASES = ("ground", "takeoff", "transit-in", "lead-in", "plan", "lead-out", "transit-out",
          "landing", "ground")


@dataclass
class Leg:
    """One leg: `phase` name, `t_start_s` and `duration_s` on the mission
    clock, and per agent and axis the power-basis coefficients (N, 3, 6) of
    its position in tau = t - t_start_s, or None for the plan's leg."""

    phase: str
    t_start_s: float
    duration_s: float
    coefficients: np.ndarray | None = None

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    @property
    def is_plan(self) -> bool:
        return self.coefficients is None


def evaluate(coefficients: np.ndarray, tau: np.ndarray, order: int = 0) -> np.ndarray:
    """(T, N, 3) d^order/dtau^order of the polynomials (N, 3, 6) at tau (T,)."""
    c = np.asarray(coefficients, dtype=float)
    tau = np.asarray(tau, dtype=float)
    out = np.zeros((tau.size,) + c.shape[:2])
    for j in range(DEGREE - order, -1, -1):  # Horner on the derivative's coefficients
        k = j + order
        factor = float(np.prod(np.arange(j + 1, k + 1))) if order else 1.0
        out = out * tau[:, None, None] + factor * c[None, :, :, k]
    return out


def hold(points: np.ndarray) -> np.ndarray:
    """Coefficients of standing still at `points` (N, 3)."""
    c = np.zeros(points.shape + (DEGREE + 1,))
    c[..., 0] = points
    return c


def line(start: np.ndarray, end: np.ndarray, duration_s: float) -> np.ndarray:
    """Straight lines from `start` to `end` (N, 3) on one clock: p = start +
    s(tau / T) (end - start) with s = 10 u^3 - 15 u^4 + 6 u^5, at rest (zero
    velocity and acceleration) at both ends; the peak speed is 1.875 times
    the average, the peak acceleration 10 / sqrt(3) |end - start| / T^2.
    The bridge's climb is this profile (its _smoothstep)."""
    span = end - start
    T = float(duration_s)
    c = hold(start)
    c[..., 3] = 10.0 * span / T**3
    c[..., 4] = -15.0 * span / T**4
    c[..., 5] = 6.0 * span / T**5
    return c


def quintic(p0, v0, a0, p1, v1, a1, duration_s: float) -> np.ndarray:
    """Coefficients (N, 3, 6) of the quintic from (p0, v0, a0) at 0 to
    (p1, v1, a1) at `duration_s`: the same polynomial as
    dcdc.mavlink.tracking.quintic (the bridge's lead-in and lead-out)."""
    return np.stack(quintic_coefficients(p0, v0, a0, p1, v1, a1, float(duration_s)),
                    axis=-1).astype(float)


def bernstein(coefficients: np.ndarray, order: int, starts: np.ndarray, h: float) -> np.ndarray:
    """Bernstein coefficients (S, N, 3, 6 - order) on each segment
    [a, a + h] (a in `starts` (S,)) of the order-th derivative of the
    polynomials (N, 3, 6). A polynomial lies within the extremes of its
    Bernstein coefficients on the interval (convex hull property): a
    guaranteed bound on the segment, exact at its ends."""
    degree = DEGREE - order
    # Taylor coefficients at each segment start, in u = (tau - a) / h.
    g = [evaluate(coefficients, starts, order + j) * (h**j / float(np.prod(np.arange(1, j + 1))))
         for j in range(degree + 1)]
    out = []
    for k in range(degree + 1):
        b = np.zeros_like(g[0])
        for j in range(k + 1):
            b = b + (comb(k, j) / comb(degree, j)) * g[j]
        out.append(b)
    return np.stack(out, axis=-1)


def phase_spans(legs: list[Leg], begin_s: float = -np.inf, end_s: float = np.inf) -> list[tuple[str, float, float]]:
    """(name, start, end) of each phase of `legs` (consecutive legs of one
    name) inside [begin_s, end_s], in order."""
    out: list[list[Any]] = []
    for leg in legs:
        a, b = max(leg.t_start_s, begin_s), min(leg.t_end_s, end_s)
        if out and out[-1][0] == leg.phase:
            out[-1][2] = b
        else:
            out.append([leg.phase, a, b])
    return [(name, float(a), float(b)) for name, a, b in out]


def legs_derivative(plan: Plan, legs: list[Leg], t, order: int) -> np.ndarray:
    """(T, N, 3) d^order p / dt^order (order 0..2) at times t (T,) s of
    `legs`, consecutive on one clock (a mission's, or a part of one), the
    plan's leg (if any) being `plan`; times outside the legs are clamped."""
    if order not in (0, 1, 2):
        raise ValueError(f"derivative order must be 0, 1 or 2, got {order}")
    t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), legs[0].t_start_s, legs[-1].t_end_s)
    starts = np.array([leg.t_start_s for leg in legs])
    which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(legs) - 1)
    out = np.empty((t.size, len(plan.agent_ids), 3))
    for k in np.unique(which):
        leg = legs[k]
        mask = which == k
        tau = np.clip(t[mask] - leg.t_start_s, 0.0, leg.duration_s)
        if leg.is_plan:
            out[mask] = plan.derivative(plan.t0 + tau, order) if order else plan.positions(plan.t0 + tau)
        else:
            out[mask] = evaluate(leg.coefficients, tau, order)
    return out


@dataclass
class Mission:
    """Every vehicle's whole setpoint timeline.

    ``positions(t)`` takes mission times (T,) in seconds and returns
    (T, N, 3) float64, ENU metres, ordered by agent id; ``derivative(t,
    order)`` the same for orders 0 (m), 1 (m/s) and 2 (m/s^2). Times outside
    [0, duration] are clamped. ``phases`` lists (name, t_start_s, t_end_s).

    homes / pads: the Spots given; home_of / pad_of (N,): index of each
    agent's spot in them; takeoff_layers / landing_layers (N,): the altitude
    layer each agent transits at (0: no staggering); options: the numbers it
    was built with; notes: what the build did (lines of text); certificate:
    the certificate of the whole mission when built (dict) or None; stop: its
    stop-and-land certificate (dcdc.mission.stop.certify_stops) when
    computed, or None.
    """

    plan: Plan
    legs: list[Leg]
    homes: Spots
    home_of: np.ndarray
    pads: Spots
    pad_of: np.ndarray
    takeoff_layers: np.ndarray
    landing_layers: np.ndarray
    options: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    certificate: dict[str, Any] | None = None
    stop: dict[str, Any] | None = None

    @property
    def agent_ids(self) -> list[int]:
        return self.plan.agent_ids

    @property
    def n(self) -> int:
        return len(self.agent_ids)

    @property
    def duration_s(self) -> float:
        return self.legs[-1].t_end_s

    @property
    def phases(self) -> list[tuple[str, float, float]]:
        """(name, t_start_s, t_end_s) of each phase, in order."""
        return phase_spans(self.legs)

    def phase_legs(self) -> list[tuple[str, float, float, list[Leg]]]:
        """Each phase with its legs: consecutive legs of one name."""
        out: list[list[Any]] = []
        for leg in self.legs:
            if out and out[-1][0] == leg.phase:
                out[-1][2] = leg.t_end_s
                out[-1][3].append(leg)
            else:
                out.append([leg.phase, leg.t_start_s, leg.t_end_s, [leg]])
        return [(name, float(a), float(b), legs) for name, a, b, legs in out]

    @property
    def plan_leg(self) -> Leg:
        return next(leg for leg in self.legs if leg.is_plan)

    @property
    def home_positions(self) -> np.ndarray:
        """(N, 3) each agent's home, ENU m."""
        return self.homes.positions_enu[self.home_of]

    @property
    def pad_positions(self) -> np.ndarray:
        """(N, 3) each agent's landing spot, ENU m."""
        return self.pads.positions_enu[self.pad_of]

    def plan_time(self, t) -> np.ndarray:
        """The plan's own time at mission times t (clamped to [t0, tf])."""
        leg = self.plan_leg
        return np.clip(self.plan.t0 + (np.asarray(t, float) - leg.t_start_s), self.plan.t0,
                       self.plan.tf)

    def positions(self, t) -> np.ndarray:
        """(T, N, 3) desired positions, ENU metres, at mission times t (T,) s."""
        return self.derivative(t, 0)

    def derivative(self, t, order: int) -> np.ndarray:
        """(T, N, 3) d^order p / dt^order at mission times t (T,) s; order 0..2."""
        return legs_derivative(self.plan, self.legs, t, order)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, dp/dt, d2p/dt2), each (N, 3) (m, m/s, m/s^2), at one mission
        time t (s), clamped as derivative() clamps it: its leg found once and
        evaluated for the three orders (the bridge's setpoints of a tick)."""
        t = min(max(float(t), 0.0), self.duration_s)
        k = min(max(bisect.bisect_right([leg.t_start_s for leg in self.legs], t) - 1, 0),
                len(self.legs) - 1)
        leg = self.legs[k]
        tau = np.array([min(max(t - leg.t_start_s, 0.0), leg.duration_s)])
        if leg.is_plan:
            tp = self.plan.t0 + tau
            return (self.plan.positions(tp)[0], self.plan.derivative(tp, 1)[0],
                    self.plan.derivative(tp, 2)[0])
        return tuple(evaluate(leg.coefficients, tau, order)[0] for order in (0, 1, 2))

    def phase_at(self, t: float) -> str:
        for name, a, b in self.phases:
            if a <= t <= b:
                return name
        return self.phases[-1][0] if t > 0 else self.phases[0][0]

    # ------------------------------------------------------------ the file
    def save(self, path: str | FilePath) -> None:
        """Write the mission (with its plan, spots and legs) to an NPZ file."""
        path = FilePath(path)
        if path.parent and not path.parent.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
        fields = self.plan.npz_fields()
        fields["plan_format"] = fields.pop("format")
        poly = [leg.coefficients for leg in self.legs if not leg.is_plan]
        fields.update(
            format=MISSION_FORMAT,
            home_positions=self.homes.positions_enu, home_ids=self.homes.ids,
            home_source=self.homes.source, home_layout=self.homes.layout, home_of=self.home_of,
            pad_positions=self.pads.positions_enu, pad_ids=self.pads.ids,
            pad_source=self.pads.source, pad_layout=self.pads.layout, pad_of=self.pad_of,
            takeoff_layers=self.takeoff_layers, landing_layers=self.landing_layers,
            leg_phase=np.array([leg.phase for leg in self.legs]),
            leg_start_s=np.array([leg.t_start_s for leg in self.legs]),
            leg_duration_s=np.array([leg.duration_s for leg in self.legs]),
            leg_is_plan=np.array([leg.is_plan for leg in self.legs]),
            leg_coefficients=np.array(poly), options=json.dumps(self.options),
            notes=json.dumps(self.notes),
            certificate=json.dumps(jsonable(self.certificate)),
            stop_certificate=json.dumps(jsonable(self.stop)))
        with open(path, "wb") as f:
            np.savez(f, **fields)

    @classmethod
    def load(cls, path: str | FilePath) -> "Mission":
        """The mission in a file written by :meth:`save` (load_mission)."""
        return load_mission(path)


def load_plan_or_mission(path: str | FilePath) -> Plan | Mission:
    """The mission in a mission file, or the plan in a plan file (PlanError
    naming the file otherwise)."""
    from ..plan import load_plan

    if str(read_npz(path, "plan or mission", ("format",))["format"]) == MISSION_FORMAT:
        return load_mission(path)
    return load_plan(path)


def load_mission(path: str | FilePath) -> Mission:
    """Load a mission written by :meth:`Mission.save` (or ``dcdc mission``)."""
    path = FilePath(path)
    keys = ("format", "plan_format", "params", "scenario", "leg_phase", "leg_start_s",
            "leg_duration_s", "leg_is_plan", "leg_coefficients", "home_positions", "home_of",
            "pad_positions", "pad_of")
    fields = read_npz(path, "mission", keys)
    if str(fields["format"]) != MISSION_FORMAT:
        raise PlanError(f"{path}: mission format {str(fields['format'])!r}, expected "
                        f"{MISSION_FORMAT!r}")
    if str(fields["plan_format"]) != PLAN_FORMAT:
        raise PlanError(f"{path}: embedded plan format {str(fields['plan_format'])!r}, expected "
                        f"{PLAN_FORMAT!r}")
    plan = plan_from_fields(fields, path)
    n = len(plan.agent_ids)
    coefficients = iter(fields["leg_coefficients"])
    legs = []
    for name, start, duration, is_plan in zip(fields["leg_phase"], fields["leg_start_s"],
                                              fields["leg_duration_s"], fields["leg_is_plan"]):
        c = None if is_plan else np.array(next(coefficients), dtype=float)
        if c is not None and c.shape != (n, 3, DEGREE + 1):
            raise PlanError(f"{path}: leg '{name}' has coefficients {c.shape}, expected "
                            f"({n}, 3, {DEGREE + 1}) for the plan's {n} agents")
        legs.append(Leg(str(name), float(start), float(duration), c))
    if sum(leg.is_plan for leg in legs) != 1:
        raise PlanError(f"{path}: a mission has exactly one plan leg")

    def spots(prefix: str) -> Spots:
        return Spots(np.array(fields[f"{prefix}_positions"], dtype=float),
                     np.array(fields[f"{prefix}_ids"], dtype=int), str(fields[f"{prefix}_source"]),
                     str(fields[f"{prefix}_layout"]))

    certificate = json.loads(str(fields["certificate"])) if "certificate" in fields else None
    stop = json.loads(str(fields["stop_certificate"])) if "stop_certificate" in fields else None
    return Mission(plan, legs, spots("home"), np.array(fields["home_of"], dtype=int), spots("pad"),
                   np.array(fields["pad_of"], dtype=int),
                   np.array(fields["takeoff_layers"], dtype=int),
                   np.array(fields["landing_layers"], dtype=int),
                   json.loads(str(fields["options"])), json.loads(str(fields["notes"])),
                   certificate, stop)
