"""A certified stop from any instant of a mission, and the landing from it
(docs/mission.md, "The stop"; DESIGN.md §3: "A stop is a monotone retiming
of the mission").

The stop. Started at mission time t_s, the whole team flies p(tau(t)) on one
clock tau with

    tau(t) = t                         for t <= t_s,
    tau'(t) = 1 - s(u),  u = (t - t_s) / T in [0, 1],
    s(u) = 10 u^3 - 15 u^4 + 6 u^5     (the rest-to-rest quintic profile),

so tau' falls from 1 to 0 in T seconds, C^2 (s' and s'' vanish at both
ends), and tau stays at tau_end = t_s + T / 2 (the integral of 1 - s) for
t >= t_s + T.

Why it is safe. tau is non-decreasing and maps [t_s, t_s + T] onto
[t_s, tau_end]: every configuration the team passes through during the stop
(and while stopped) is the mission's own at some mission time in
[t_s, tau_end]. Every pair's Chebyshev distance is therefore at least the
mission certificate's bound over that window, every height at least its
ground bound, and the same for obstacles and the geofence: the stop needs no
certificate of its own, for any t_s. (The tracking assumption, delta, is the
mission's: the stop is flown as the mission is.)

Its acceleration. d^2/dt^2 p(tau) = p''(tau) tau'^2 + p'(tau) tau'', with
0 <= tau' <= 1 and |tau''| = s'(u) / T <= 1.875 / T. So on the horizontal
axes |a_xy| <= A_xy + 1.875 V_xy / T and on the vertical |a_z| <= A_z + 1.875
V_z / T, with V and A guaranteed bounds on the mission's speed and
acceleration over the whole mission (motion_bounds: exact Bernstein bounds
on the polynomial legs, and on the plan the exact piecewise polynomial of
r = p - d (each weight a B-spline of degree k, r of degree k times the
number of layers on every knot span, recovered exactly by interpolation at
Chebyshev points and bounded by the sum of its Chebyshev coefficients on
short segments) plus the path's own bounds). T is the shortest duration
(at least MIN_STOP_S) that keeps both within the profile's limits
(`accel_ms2`, `vertical_accel_ms2` of MissionOptions.resolved), by the
joint bound max over segments of max_u A (1 - s)^2 + (V / T) s'(u)
(stop_acceleration_bound). Where the mission alone already reaches a limit
(its transits and leads are built at it), no T can keep the total within it:
T then keeps the stop's own braking term 1.875 V / T within the limit, and
the total bound is reported as it is (`acceleration_notes`).

The landing from a stop. Stopped at tau_end, each vehicle descends
vertically (x, y fixed) to z = 0 at the mission's descent speed. During
simultaneous descents every pair keeps its horizontal offset, so the pair
stays apart if its horizontal Chebyshev distance at tau_end exceeds
2 (delta + epsilon), whatever the heights. horizontal_windows bounds the
horizontal distance from below over the whole mission in continuous time
with the mission certificate's segment method on the x and y axes only,
and reports for each pair the mission-time windows where that bound does not
exceed the requirement: only there can a vertical descent be unsafe (and
there the pair is apart only vertically: the mission certificate holds).
As tau_end ranges over the whole mission, this covers every stop time.

Inside a window the vertical descent is not certified: ordering the descents
(the lower first) does not make it so, since the upper vehicle would come to
rest on the ground within 2 (delta + epsilon) of the lower one. The landing
rule is therefore: stopped at tau_end outside every window, all descend at
once; inside a window, the team first resumes the mission (another monotone
retiming, safe by the same argument) to the end of the union of windows that
contains tau_end, and descends there (landing_time). A window that lasts to
the mission's end, or an obstacle in the scenario (the descents are not
checked against obstacles), makes the stop-and-land NOT certified.

Floating point, as the mission certificate: double precision, no directed
rounding.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np

from ..threads import map_in_order
from .certify import LEGS_IN_FLIGHT, _segments, segment_candidates, segment_lower_bound
from .timeline import Mission, bernstein, evaluate

SMOOTH_PEAK = 1.875  # max s'(u) of s = 10u^3 - 15u^4 + 6u^5, at u = 1/2
MIN_STOP_S = 1.0  # no stop shorter
INTERPOLATION_CHECK_M = 1e-6  # the plan's pieces must match p to this, or the degree is wrong


# ------------------------------------------------------------------ the clock

def stop_clock(t_s: float, T: float) -> tuple[Callable, Callable, Callable]:
    """The stop's clock started at mission time `t_s`, lasting `T` s: three
    functions of mission times t (array, s): tau(t), tau'(t), tau''(t)."""
    t_s, T = float(t_s), float(T)
    if not T > 0:
        raise ValueError(f"stop duration must be positive, got {T:g} s")

    def u(t):
        return np.clip((np.asarray(t, dtype=float) - t_s) / T, 0.0, 1.0)

    def tau(t):
        t = np.asarray(t, dtype=float)
        x = u(t)
        stopped = t_s + T * (x - (2.5 * x**4 - 3.0 * x**5 + x**6))  # integral of 1 - s
        return np.where(t <= t_s, t, stopped)

    def rate(t):
        x = u(t)
        return 1.0 - (10.0 * x**3 - 15.0 * x**4 + 6.0 * x**5)

    def curvature(t):
        x = u(t)
        return -30.0 * x**2 * (1.0 - x) ** 2 / T

    return tau, rate, curvature


def stopped_positions(mission: Mission, t_s: float, t, T: float | None = None) -> np.ndarray:
    """(len(t), N, 3) ENU m: the team stopping from mission time `t_s`, at
    times t (s) on the same clock; T defaults to stop_duration(mission)."""
    return stopped_derivative(mission, t_s, t, 0, T)


def stopped_derivative(mission: Mission, t_s: float, t, order: int,
                       T: float | None = None) -> np.ndarray:
    """d^order/dt^order of the stopping team (orders 0..2), (len(t), N, 3)."""
    T = stop_duration(mission) if T is None else T
    tau, rate, curvature = stop_clock(t_s, T)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    x = tau(t)
    if order == 0:
        return mission.positions(x)
    v = mission.derivative(x, 1)
    if order == 1:
        return v * rate(t)[:, None, None]
    if order == 2:
        return (mission.derivative(x, 2) * (rate(t) ** 2)[:, None, None]
                + v * curvature(t)[:, None, None])
    raise ValueError(f"derivative order must be 0, 1 or 2, got {order}")


# ------------------------------------------------------------------ bounds

def _chebyshev_matrix(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points of the first kind on [-1, 1] (n,), and the matrix
    taking values there to the interpolant's Chebyshev coefficients."""
    theta = np.pi * (np.arange(n) + 0.5) / n
    M = (2.0 / n) * np.cos(np.outer(np.arange(n), theta))
    M[0] /= 2.0
    return np.cos(theta), M


class PlanPieces:
    """The plan's r = p - d (d the path, the core leader's position) as exact
    polynomials on the knot spans of the weights' basis, in Chebyshev form:
    each weight is a polynomial of degree k on a span, and an agent new in
    layer L is a sum of products of L of them, so r has degree k * layers.

    bound(order, segments) gives, per segment (S, 2) in plan time, agent and
    axis, a guaranteed bound on |r^(order)| (the sum of |Chebyshev
    coefficients| of the polynomial re-expanded on the segment)."""

    def __init__(self, plan):
        sc = plan.scenario
        basis = plan.deformation.basis
        self.plan = plan
        self.degree = int(basis.degree) * int(sc.team.num_layers)
        knots = np.unique(np.asarray(basis.knots, dtype=float))
        self.spans = np.column_stack([knots[:-1], knots[1:]])
        self.core = sc.team.agent_ids.index(sc.team.core_leader)
        nodes, M = _chebyshev_matrix(self.degree + 1)
        coefficients, worst = [], 0.0
        for a, b in self.spans:
            t = 0.5 * (a + b) + 0.5 * (b - a) * nodes
            r = self._r(t)  # (D + 1, N, 3)
            c = np.tensordot(M, r, axes=(1, 0))  # (D + 1, N, 3)
            check = np.linspace(a, b, 7)
            x = (2.0 * check - a - b) / (b - a)
            worst = max(worst, float(np.abs(np.polynomial.chebyshev.chebval(x, c).transpose(2, 0, 1)
                                            - self._r(check)).max()))
            coefficients.append(c)
        if worst > INTERPOLATION_CHECK_M:
            raise RuntimeError(f"stop: the plan is not a polynomial of degree {self.degree} on its "
                               f"knot spans (interpolation misses by {worst:.3g} m)")
        self.coefficients = coefficients
        self.interpolation_residual_m = worst

    def _r(self, t) -> np.ndarray:
        p = self.plan.positions(t)
        return p - p[:, self.core:self.core + 1, :]

    def span_of(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.spans[:, 0], t, side="right") - 1, 0,
                           len(self.spans) - 1))

    def bound(self, order: int, span: int, edges: np.ndarray) -> np.ndarray:
        """(S, N, 3): |r^(order)| <= this on each [edges[k], edges[k + 1]]
        inside span `span`."""
        a, b = self.spans[span]
        c = self.coefficients[span]
        d = np.polynomial.chebyshev.chebder(c, order, scl=2.0 / (b - a)) if order else c
        n = max(1, d.shape[0])
        nodes, M = _chebyshev_matrix(n)
        lo, hi = edges[:-1], edges[1:]
        t = 0.5 * (lo + hi)[:, None] + 0.5 * (hi - lo)[:, None] * nodes[None, :]  # (S, n)
        x = (2.0 * t - a - b) / (b - a)
        # The local coefficients on each segment are a linear map of the
        # span's: values at the segment's Chebyshev points (the Vandermonde
        # matrix of the span's basis there), then interpolation (M). One
        # (n x n) matrix a segment, applied to every agent and axis at once.
        K = np.matmul(M[None], np.polynomial.chebyshev.chebvander(x, n - 1))  # (S, n, n)
        local = np.matmul(K, d.reshape(n, -1))  # (S, n, N * 3)
        return np.abs(local).sum(axis=1).reshape((len(lo),) + d.shape[1:])


def _path_bounds(plan) -> dict[str, float]:
    """Guaranteed bounds on the path's |d'| and |d''| (horizontal norm and
    vertical) over the plan: the ellipse's a w^k, b w^k; a waypoint path's
    quintic pieces interpolated exactly between its waypoint times."""
    data = plan.scenario.data["path"]
    if data["type"] == "ellipse":
        w = 2.0 * math.pi / float(data["period"])
        r = max(float(data["a"]), float(data["b"]))
        return {"v_xy": r * w, "a_xy": r * w * w, "v_z": 0.0, "a_z": 0.0}
    times = np.asarray(data["times"], dtype=float)
    path = plan.scenario.path
    nodes, M = _chebyshev_matrix(6)
    out = {"v_xy": 0.0, "a_xy": 0.0, "v_z": 0.0, "a_z": 0.0}
    for a, b in zip(times[:-1], times[1:]):
        for order, v in ((1, "v"), (2, "a")):
            t = 0.5 * (a + b) + 0.5 * (b - a) * nodes
            c = np.abs(M @ path.evaluate(t, order)).sum(axis=0)  # (3,) >= |d^(order)| on the span
            out[f"{v}_xy"] = max(out[f"{v}_xy"], float(math.hypot(c[0], c[1])))
            out[f"{v}_z"] = max(out[f"{v}_z"], float(c[2]))
    return out


def _pareto(points: np.ndarray) -> np.ndarray:
    """The rows (A, V) of `points` (K, 2) not dominated by another (both
    coordinates at most another's): g(A, V) below is increasing in both."""
    if points.size == 0:
        return np.zeros((1, 2))
    points = points[np.lexsort((-points[:, 1], -points[:, 0]))]
    keep = points[:, 1] > np.maximum.accumulate(np.r_[-np.inf, points[:-1, 1]])
    return points[keep]


def motion_bounds(mission: Mission, pieces: PlanPieces | None = None) -> dict[str, Any]:
    """Guaranteed bounds over the whole mission on every agent's speed and
    acceleration: `v_xy`, `a_xy` (horizontal norms), `v_z`, `a_z` (m/s,
    m/s^2), the phase of each largest (`phases`), and `pairs_xy`,
    `pairs_z`: the (A, V) bounds of every agent on every segment that no
    other segment's dominates, (K, 2) arrays, for the stop's joint bound."""
    pieces = pieces or PlanPieces(mission.plan)
    tol = mission.options.get("tolerance_m", 0.005)
    best = {k: (0.0, None) for k in ("v_xy", "a_xy", "v_z", "a_z")}
    joint: dict[str, list[np.ndarray]] = {"xy": [], "z": []}

    def summarise(vxy, axy, vz, az):  # bounds of each agent on each segment, kept small
        peaks = {key: float(values.max()) for key, values in
                 (("v_xy", vxy), ("a_xy", axy), ("v_z", vz), ("a_z", az)) if values.size}
        return (peaks, _pareto(np.column_stack([axy.ravel(), vxy.ravel()])),
                _pareto(np.column_stack([az.ravel(), vz.ravel()])))

    def take(phase, reduced):  # in leg order: the first leg of a largest names its phase
        peaks, xy, z = reduced
        for key, peak in peaks.items():
            if peak > best[key][0]:
                best[key] = (peak, phase)
        joint["xy"].append(xy)
        joint["z"].append(z)

    def norms(B):
        return np.hypot(B[..., 0], B[..., 1]), B[..., 2]

    def leg_bounds(leg):  # a leg but the plan, on a pool thread: its bounds, reduced
        m = min(4 * _segments(leg, None, tol), 80000)
        h = leg.duration_s / m
        starts = np.arange(m) * h
        V = np.abs(bernstein(leg.coefficients, 1, starts, h)).max(axis=-1)  # (m, N, 3)
        A = np.abs(bernstein(leg.coefficients, 2, starts, h)).max(axis=-1)
        (vxy, vz), (axy, az) = norms(V), norms(A)
        return summarise(vxy, axy, vz, az)

    legs = iter(map_in_order(leg_bounds, [leg for leg in mission.legs if not leg.is_plan], LEGS_IN_FLIGHT))
    for leg in mission.legs:
        if leg.is_plan:
            d = _path_bounds(mission.plan)
            for span in range(len(pieces.spans)):
                a, b = pieces.spans[span]
                edges = np.linspace(a, b, 33)
                (vxy, vz), (axy, az) = norms(pieces.bound(1, span, edges)), \
                    norms(pieces.bound(2, span, edges))
                # p = d + r: |p^(m)| <= |d^(m)| + |r^(m)|.
                take("plan", summarise(vxy + d["v_xy"], axy + d["a_xy"], vz + d["v_z"], az + d["a_z"]))
        else:
            take(leg.phase, next(legs))
    out: dict[str, Any] = {k: v for k, (v, _) in best.items()}
    out["phases"] = {k: p for k, (_, p) in best.items()}
    out["pairs_xy"] = _pareto(np.vstack(joint["xy"]))
    out["pairs_z"] = _pareto(np.vstack(joint["z"]))
    return out


def stop_acceleration_bound(pairs: np.ndarray, T: float, grid: int = 2000) -> float:
    """A guaranteed bound on |p''(tau) tau'^2 + p'(tau) tau''| over every stop
    of duration T: max over the (A, V) rows of `pairs` of max over u in
    [0, 1] of g(u) = A (1 - s(u))^2 + (V / T) s'(u), evaluated on a grid of
    `grid` intervals plus half an interval times a bound on |g'| (|s'| <=
    1.875, |s''| <= 10 / sqrt(3))."""
    A, V = pairs[:, :1], pairs[:, 1:] / T
    u = np.linspace(0.0, 1.0, grid + 1)[None, :]
    s = 10.0 * u**3 - 15.0 * u**4 + 6.0 * u**5
    ds = 30.0 * u**2 * (1.0 - u) ** 2
    g = A * (1.0 - s) ** 2 + V * ds
    slope = 2.0 * A * SMOOTH_PEAK + V * 10.0 / math.sqrt(3.0)
    return float((g.max(axis=1) + slope[:, 0] * 0.5 / grid).max())


def _limits(mission: Mission, profile=None) -> tuple[float, float]:
    """The horizontal and vertical acceleration limits (m/s^2): the mission's
    (resolved from its scenario's profile when it was built), or those
    MissionOptions picks for `profile` (a dcdc.profiles.Profile)."""
    if profile is None:
        return float(mission.options["accel_ms2"]), float(mission.options["vertical_accel_ms2"])
    from .build import MissionOptions

    shim = SimpleNamespace(scenario=SimpleNamespace(profile=lambda: profile,
                                                    required_m=mission.plan.scenario.required_m))
    o = MissionOptions().resolved(shim)
    return float(o["accel_ms2"]), float(o["vertical_accel_ms2"])


def _duration(pairs: np.ndarray, limit: float) -> tuple[float, bool]:
    """The shortest T >= MIN_STOP_S (to 1 ms) whose joint bound is within
    `limit`, and True; or, when none is (the mission alone reaches the
    limit), the T whose braking term 1.875 V / T alone is the limit, and
    False."""
    v = float(pairs[:, 1].max())
    if stop_acceleration_bound(pairs, MIN_STOP_S) <= limit:
        return MIN_STOP_S, True
    if float(pairs[:, 0].max()) >= limit or stop_acceleration_bound(pairs, 1e4) > limit:
        return max(MIN_STOP_S, SMOOTH_PEAK * v / limit), False
    lo, hi = MIN_STOP_S, 1e4
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if stop_acceleration_bound(pairs, mid) <= limit else (mid, hi)
    return hi, True


def stop_duration(mission: Mission, profile=None) -> float:
    """The stop's duration T (s): the shortest, at least MIN_STOP_S, whose
    guaranteed acceleration bound stays within the profile's limits on the
    horizontal and the vertical axes (see the module's docstring)."""
    return _stop(motion_bounds(mission), *_limits(mission, profile))["duration_s"]


def _stop(bounds: dict[str, Any], limit_xy: float, limit_z: float) -> dict[str, Any]:
    T_xy, ok_xy = _duration(bounds["pairs_xy"], limit_xy)
    T_z, ok_z = _duration(bounds["pairs_z"], limit_z)
    T = max(T_xy, T_z)
    return {"duration_s": T, "within_limits": bool(ok_xy and ok_z), "within_xy": ok_xy,
            "within_z": ok_z,
            "accel_bound_xy_ms2": stop_acceleration_bound(bounds["pairs_xy"], T),
            "accel_bound_z_ms2": stop_acceleration_bound(bounds["pairs_z"], T),
            "braking_bound_xy_ms2": SMOOTH_PEAK * bounds["v_xy"] / T,
            "braking_bound_z_ms2": SMOOTH_PEAK * bounds["v_z"] / T}


# ------------------------------------------------------------------ horizontal windows

def _horizontal_pairs(P: np.ndarray, E: np.ndarray, Ez: np.ndarray, t_edges: np.ndarray,
                      required: float) -> list[tuple]:
    """(i, j, k, bound, dz_lo, dz_hi) for every agent pair and segment k
    whose horizontal Chebyshev lower bound is at most `required`. P
    (m + 1, N, 3) at the segment ends, E (m, N, 3) the per-axis error bounds
    of each agent on each segment."""
    m = P.shape[0] - 1
    n = P.shape[1]
    if n < 2 or m < 1:
        return []
    lo = np.minimum(P[:-1, :, :2], P[1:, :, :2]) - E[..., :2]
    hi = np.maximum(P[:-1, :, :2], P[1:, :, :2]) + E[..., :2]
    seg, i, j, box = segment_candidates(lo, hi, required + 1e-9)
    if seg.size == 0:
        return []
    keep = box <= required  # a pair whose boxes are farther apart is farther apart
    seg, i, j = seg[keep], i[keep], j[keep]
    d0 = P[seg, i, :2] - P[seg, j, :2]
    d1 = P[seg + 1, i, :2] - P[seg + 1, j, :2]
    e = E[seg, i, :2] + E[seg, j, :2]
    pad = np.zeros((len(seg), 1))
    bound, _ = segment_lower_bound(np.hstack([d0, pad]), np.hstack([d1 - d0, pad]),
                                   np.hstack([e, np.full((len(seg), 1), np.inf)]))
    close = bound <= required
    seg, i, j, bound = seg[close], i[close], j[close], bound[close]
    z0 = P[seg, i, 2] - P[seg, j, 2]
    z1 = P[seg + 1, i, 2] - P[seg + 1, j, 2]
    ez = Ez[seg, i] + Ez[seg, j]
    dz_lo = np.minimum(z0, z1) - ez
    dz_hi = np.maximum(z0, z1) + ez
    return list(zip(i.tolist(), j.tolist(), seg.tolist(), bound.tolist(), dz_lo.tolist(),
                    dz_hi.tolist()))


def horizontal_windows(mission: Mission, delta_m: float | None = None,
                       epsilon_m: float | None = None,
                       pieces: PlanPieces | None = None) -> dict[str, Any]:
    """Where over the whole mission (continuous time) a pair's horizontal
    Chebyshev distance may not exceed 2 (delta + epsilon): `windows`, a
    list of {"pair": [a, b] (ids), "t_start_s", "t_end_s" (mission clock),
    "phases", "least_bound_m" (the smallest horizontal lower bound in it),
    "lower": the id of the lower agent throughout, or None when the order
    is not fixed}; `segments` examined; `required_m`."""
    sc = mission.plan.scenario
    delta = sc.delta_m if delta_m is None else float(delta_m)
    epsilon = sc.epsilon_m if epsilon_m is None else float(epsilon_m)
    required = 2.0 * (delta + epsilon)
    ids = np.array(mission.agent_ids)
    tol = mission.options.get("tolerance_m", 0.005)
    pieces = pieces or PlanPieces(mission.plan)
    hits: dict[tuple[int, int], list[tuple]] = {}
    segments = 0

    def collect(edges, phase, found):  # a stretch's pairs, segment k from edges[k] to edges[k + 1]
        nonlocal segments
        segments += len(edges) - 1
        for i, j, k, bound, zl, zh in found:
            a, b = (i, j) if ids[i] < ids[j] else (j, i)
            if a != i:
                zl, zh = -zh, -zl
            hits.setdefault((a, b), []).append((float(edges[k]), float(edges[k + 1]), bound,
                                                zl, zh, phase))

    def leg_pairs(leg):  # a leg but the plan, with its pairs (on a pool thread)
        m = _segments(leg, None, tol)
        h = leg.duration_s / m
        tau = np.arange(m + 1) * h
        tau[-1] = leg.duration_s
        P = evaluate(leg.coefficients, tau, 0)
        E = (h * h / 8.0) * np.abs(bernstein(leg.coefficients, 2, tau[:-1], h)).max(axis=-1)
        edges = leg.t_start_s + tau
        return edges, leg.phase, _horizontal_pairs(P, E, E[..., 2], edges, required)

    legs = iter(map_in_order(leg_pairs, [leg for leg in mission.legs if not leg.is_plan], LEGS_IN_FLIGHT))
    for leg in mission.legs:
        if leg.is_plan:
            plan = mission.plan
            for span in range(len(pieces.spans)):
                a, b = pieces.spans[span]
                peak = float(pieces.bound(2, span, np.array([a, b])).max())
                m = 1 if peak == 0 else max(1, math.ceil((b - a) / math.sqrt(8.0 * tol / peak)))
                edges = np.linspace(a, b, m + 1)
                A = pieces.bound(2, span, edges)
                E = ((edges[1:] - edges[:-1]) ** 2 / 8.0)[:, None, None] * A
                # p_i - p_j = r_i - r_j: the path cancels, positions serve.
                at = leg.t_start_s + (edges - plan.t0)
                collect(at, "plan", _horizontal_pairs(plan.positions(edges), E, E[..., 2], at, required))
        else:
            collect(*next(legs))

    windows = []
    for (a, b), items in sorted(hits.items()):
        items.sort()
        current = None
        for t0, t1, bound, zl, zh, phase in items:
            if current and t0 <= current["t_end_s"] + 1e-9:
                current["t_end_s"] = max(current["t_end_s"], t1)
                current["least_bound_m"] = min(current["least_bound_m"], bound)
                current["_z"] = (min(current["_z"][0], zl), max(current["_z"][1], zh))
                if phase not in current["phases"]:
                    current["phases"].append(phase)
                continue
            current = {"pair": [int(ids[a]), int(ids[b])], "t_start_s": t0, "t_end_s": t1,
                       "phases": [phase], "least_bound_m": bound, "_z": (zl, zh)}
            windows.append(current)
    for w in windows:
        zl, zh = w.pop("_z")
        w["lower"] = w["pair"][1] if zl > 0 else w["pair"][0] if zh < 0 else None
        w["least_bound_m"] = max(0.0, w["least_bound_m"])
    windows.sort(key=lambda w: (w["t_start_s"], w["pair"]))
    return {"windows": windows, "segments": segments, "required_m": required}


def _union(windows: list[dict[str, Any]]) -> list[list[float]]:
    out: list[list[float]] = []
    for a, b in sorted((w["t_start_s"], w["t_end_s"]) for w in windows):
        if out and a <= out[-1][1] + 1e-9:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def landing_time(stop: dict[str, Any], tau_end: float) -> float:
    """The mission time from which the team, stopped at mission time
    `tau_end`, descends vertically (certify_stops' rule): tau_end itself
    outside every window, else the end of the union of windows holding it."""
    for a, b in stop["unsafe_intervals_s"]:
        if a <= tau_end <= b:
            return b
    return float(tau_end)


# ------------------------------------------------------------------ the certificate

def certify_stops(mission: Mission, delta_m: float | None = None, epsilon_m: float | None = None,
                  profile=None) -> dict[str, Any]:
    """The stop-and-land certificate of the whole mission, for every stop
    time: `duration_s` (T), `tau_end_offset_s` (T / 2: where on the mission
    the team comes to rest), `accel_bound_xy_ms2`, `accel_bound_z_ms2` (the
    stop's guaranteed acceleration bounds), the limits and `within_limits`;
    `motion` (the mission's speed and acceleration bounds); `windows` (pairs
    apart only vertically: ids, mission-time window, phases, least
    horizontal bound, the lower agent); `unsafe_intervals_s` (their union),
    `simultaneous_descent_safe` (no window at all), `landing_rule` (words),
    `descent_speed_ms`, `not_certified` (list of {phase, pair, time_s,
    reason}) and `certified`."""
    started = time.perf_counter()
    pieces = PlanPieces(mission.plan)
    bounds = motion_bounds(mission, pieces)
    limit_xy, limit_z = _limits(mission, profile)
    stop = _stop(bounds, limit_xy, limit_z)
    T = stop["duration_s"]
    h = horizontal_windows(mission, delta_m, epsilon_m, pieces)
    windows = h["windows"]
    unsafe = _union(windows)
    end = mission.duration_s
    problems = []
    for w in windows:
        if w["t_end_s"] >= end - 1e-9:
            problems.append({"phase": w["phases"][-1], "pair": w["pair"], "time_s": w["t_start_s"],
                             "reason": "apart only vertically until the mission's end: no "
                                       "instant to descend from"})
    if mission.plan.scenario.obstacles:
        problems.append({"phase": None, "pair": None, "time_s": None,
                         "reason": "the scenario has obstacles; vertical descents are not "
                                   "checked against them"})
    notes = []
    for axis, key in (("xy", "a_xy"), ("z", "a_z")):
        if not stop[f"within_{axis}"]:
            notes.append(f"the mission itself reaches {key} <= {bounds[key]:.3f} m/s^2 (in "
                         f"{bounds['phases'][key]}), no room under the {axis} limit: T keeps the "
                         f"stop's braking term within it, the total is bounded as stated")
    longest = max((b - a for a, b in unsafe), default=0.0)
    if windows:
        rule = ("stopped outside every window: all vehicles descend vertically at once; inside a "
                "window: resume the mission (a retiming) to the end of the windows holding the "
                f"stop (at most {longest:.2f} s of mission time), then all descend at once")
    else:
        rule = "all vehicles descend vertically at once, from wherever the team stopped"
    motion = {k: v for k, v in bounds.items() if not k.startswith("pairs_")}
    return {**stop, "tau_end_offset_s": T / 2.0, "accel_limit_xy_ms2": limit_xy,
            "accel_limit_z_ms2": limit_z, "motion": motion, "required_m": h["required_m"], "windows": windows,
            "unsafe_intervals_s": unsafe, "segments": h["segments"],
            "simultaneous_descent_safe": not windows, "landing_rule": rule,
            "descent_speed_ms": float(mission.options.get("descent_speed_ms", 1.0)),
            "plan_interpolation_residual_m": pieces.interpolation_residual_m,
            "acceleration_notes": notes, "not_certified": problems, "certified": not problems,
            "seconds": time.perf_counter() - started}
