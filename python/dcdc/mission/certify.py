"""The mission certificate: the plan certificate's guarantee over the whole
mission, from the first vehicle on the ground to the last one landed
(docs/mission.md, "The certificate").

Assumptions (DESIGN.md §2, as the plan certificate's): every vehicle stays
within delta of its desired position on each axis and fits in an
axis-aligned box of half-side epsilon; two vehicles are apart while their
desired positions are more than 2 (delta + epsilon) apart on some axis
(Chebyshev distance).

The plan phase is the plan's own certificate (Plan.certify,
cpp/include/dcdc/safety.hpp), its times moved onto the mission clock. Every
other leg is a polynomial of degree <= 5 per agent and axis, and gets the
same argument, with exact polynomial bounds where the plan has B-spline
ones:

* Segments. Each leg of length T is cut into m segments of length h = T / m
  (h from `segment_s`, or chosen so that h^2 / 8 max|p''| is at most
  `tolerance_m`: a leg at rest is one segment).
* Curvature. On a segment, each agent's p''_q is a cubic; its Bernstein
  coefficients on the segment enclose it (convex hull property), so
  A_iq = max |Bernstein coefficient| >= max |p''_iq| over the segment:
  guaranteed, and exact at the segment's ends.
* Pairs. D = p_i - p_j differs from its linear interpolation L between the
  segment's ends by at most e_q = h^2 / 8 (A_iq + A_jq) on each axis, so the
  Chebyshev distance is at least min over the segment of
  max_q (|L_q(t)| - e_q): convex and piecewise linear in t, minimised
  exactly at its ends or breakpoints (the C++ SegmentLowerBound, here
  vectorised).
* Broad phase. Each agent's swept box on a segment (its ends' box grown by
  e) is a lower bound on its distance to any other's: a pair whose boxes are
  at least a threshold apart is at least the threshold apart. The threshold
  is above the smallest distance sampled at the segment ends (an upper bound
  on the clearance), so every pair that can be the closest is examined and
  the bound is the one all pairs would give. Candidates come from a
  cKDTree (Chebyshev) over every segment's box centres at once, the segment
  index a fourth coordinate spaced wider than any radius asked.
* Ground. The desired height z >= 0 always, and z > 0 from take-off to
  landing except over the agent's own home or pad: on the ground, take-off
  and landing legs the horizontal coefficients are checked to be exactly
  the spot's, and z's Bernstein coefficients bound it from below on each
  segment; in the plan, a second run of the plan certificate with the
  ground as its only geofence face bounds the lowest z.
* Obstacles and geofence (the scenario's), on the non-plan legs: for each
  convex piece with directions y_k (|y_k|_1 = 1) and support h_k, the
  Chebyshev distance to the piece is max_k (y_k . p - h_k) (obstacles.py);
  on a segment y_k . p >= y_k . L(t) - |y_k| . e, so
  min_t max_k (y_k . L(t) - h_k - |y_k| . e) bounds it from below: convex
  piecewise linear, bounded below by the two lines active at the ends of a
  bisection bracket (the max of any two of the lines is below the
  function). The geofence depth min_k (h_k - y_k . p) is at least its value
  at the segment's ends minus |y_k| . e. Obstacles' active windows are plan
  times: outside the plan every obstacle counts as active. On the ground,
  take-off and landing legs the geofence's floor faces are not checked (the
  vehicle is at its own spot).

Floating point: the bounds are computed in double precision without
directed rounding, as the plan certificate's.

Tightness: on a segment the true distance at the bound's minimiser is at
most max_q |L_q| + e_max, so the true clearance exceeds the bound by at most
2 max e (the `tightness_gap_m` reported, 4 tolerance_m with automatic
segments), plus the distance between the sampled ends.
"""

from __future__ import annotations

import math
import time
from typing import Any, Iterable

import numpy as np

from .. import _core
from ..threads import map_in_order
from .timeline import Leg, Mission, bernstein, evaluate

GROUND_PHASES = ("ground", "takeoff", "landing")  # at the agent's own spot
_FLOOR_TOL_M = 1e-9  # rounding allowance of "z >= 0" on the spot
MAX_SEGMENTS = 20000  # per leg
# Legs certified side by side at most (dcdc.threads.map_in_order; the core's
# threads beyond them go inside each leg): each holds its own (segments x
# agents) arrays: at 10,000 agents the run's peak was 3.29 GB with two in
# flight against 2.70 GB with one.
LEGS_IN_FLIGHT = 4


def certify_mission(mission: Mission, delta_m: float | None = None,
                    epsilon_m: float | None = None, segment_s: float | None = None,
                    tolerance_m: float | None = None, plan_segment_s: float | None = None,
                    phases: Iterable[str] | None = None,
                    conflict_margin_m: float | None = None) -> dict[str, Any]:
    """The certificate of the whole mission as a dict: `safe`;
    `clearance_lower_bound_m` (guaranteed, every pair, all mission times),
    `worst_pair` (ids), `worst_phase`, `worst_time_s` (mission clock);
    `sampled_min_m` (an upper bound: the least distance at the segments'
    ends); `required_m` = 2 (delta + epsilon); `ground_ok`,
    `obstacles_ok`, `geofence_ok`; and `phases`: the same per phase.

    delta_m, epsilon_m: default the scenario's. segment_s: the non-plan
    legs' segments (default automatic, from tolerance_m = the mission's, 5
    mm); plan_segment_s: the plan's (Plan.certify's default). phases: only
    these phase names (the staggering asks for the transits); the plan is
    then certified only when named. conflict_margin_m: list in each phase's
    `conflicts` every pair (ids) whose bound is at most required + margin.
    """
    started = time.perf_counter()
    plan = mission.plan
    sc = plan.scenario
    delta = sc.delta_m if delta_m is None else float(delta_m)
    epsilon = sc.epsilon_m if epsilon_m is None else float(epsilon_m)
    if not (delta >= 0 and epsilon >= 0):
        raise ValueError(f"certificate: delta and epsilon must be >= 0, got {delta:g} and {epsilon:g}")
    required = 2.0 * (delta + epsilon)
    if segment_s is None:
        segment_s = mission.options.get("segment_s")
    if segment_s is not None and not segment_s > 0:
        raise ValueError(f"certificate: segment length must be positive, got {segment_s:g} s")
    if tolerance_m is None:
        tolerance_m = mission.options.get("tolerance_m", 0.005)
    if not tolerance_m > 0:
        raise ValueError(f"certificate: tolerance must be positive, got {tolerance_m:g} m")
    wanted = None if phases is None else set(phases)
    ids = np.array(mission.agent_ids)
    context = dict(required=required, margin=delta + epsilon, segment_s=segment_s,
                   tolerance=tolerance_m, conflict=conflict_margin_m, ids=ids,
                   obstacles=sc.obstacles, geofence=sc.geofence)
    phases = [p for p in mission.phase_legs() if wanted is None or p[0] in wanted]
    # Every leg of the phases but the plan's (which the core certifies on
    # its own threads), on the core's thread count, in order.
    legs = [(leg, name) for name, _, _, members in phases if not members[0].is_plan for leg in members]

    def one_leg(item):
        leg, name = item
        spot = mission.pad_positions if _after_plan(mission, leg) else mission.home_positions
        return _certify_leg(leg, name, spot, context)

    leg_results = iter(map_in_order(one_leg, legs, LEGS_IN_FLIGHT))
    out_phases = []
    for name, t_start, t_end, members in phases:
        if members[0].is_plan:
            result = _plan_phase(mission, members[0], delta, epsilon, plan_segment_s)
        else:
            result = _merge([next(leg_results) for _ in members], required)
        result.update(phase=name, t_start_s=t_start, t_end_s=t_end, duration_s=t_end - t_start)
        out_phases.append(_finish_phase(result, required))
    return _overall(out_phases, delta, epsilon, required, sc, time.perf_counter() - started)


def _after_plan(mission: Mission, leg: Leg) -> bool:
    return leg.t_start_s >= mission.plan_leg.t_end_s - 1e-9


# ------------------------------------------------------------------ one leg

def _segments(leg: Leg, segment_s: float | None, tolerance: float) -> int:
    if segment_s is not None:
        return max(1, min(MAX_SEGMENTS, math.ceil(leg.duration_s / segment_s - 1e-9)))
    # Only the choice of h: the bound itself comes from the Bernstein enclosure below.
    tau = np.linspace(0.0, leg.duration_s, 65)
    peak = float(np.abs(evaluate(leg.coefficients, tau, 2)).max())
    if peak == 0.0:
        return 1
    h = math.sqrt(8.0 * tolerance / peak)
    return max(1, min(MAX_SEGMENTS, math.ceil(leg.duration_s / h)))


def _certify_leg(leg: Leg, phase: str, spot: np.ndarray, ctx: dict[str, Any]) -> dict[str, Any]:
    c = leg.coefficients
    m = _segments(leg, ctx["segment_s"], ctx["tolerance"])
    h = leg.duration_s / m
    tau = np.arange(m + 1) * h
    tau[-1] = leg.duration_s
    P = evaluate(c, tau, 0)  # (m + 1, N, 3) at the segments' ends
    starts = tau[:-1]
    A = np.abs(bernstein(c, 2, starts, h)).max(axis=-1)  # (m, N, 3) >= |p''| on each segment
    E = (h * h / 8.0) * A
    out: dict[str, Any] = {"segments": m, "segment_s": h,
                           "max_interpolation_error_m": float(E.max()) if E.size else 0.0}
    lo = np.minimum(P[:-1], P[1:]) - E  # each agent's swept box on each segment
    hi = np.maximum(P[:-1], P[1:]) + E
    out.update(_pairs(P, E, lo, hi, leg.t_start_s, h, ctx))
    out["ground"] = _ground(c, P, starts, h, leg, phase, spot, ctx["ids"])
    if ctx["obstacles"]:
        out["obstacles"] = _obstacles(P, E, lo, hi, leg.t_start_s, h, ctx)
    if ctx["geofence"] is not None:
        out["geofence"] = _geofence(P, E, leg.t_start_s, h, phase in GROUND_PHASES, ctx)
    return out


def _pairs(P: np.ndarray, E: np.ndarray, lo: np.ndarray, hi: np.ndarray, t_start: float, h: float,
           ctx: dict[str, Any]) -> dict:
    from scipy.spatial import cKDTree

    ids = ctx["ids"]
    required = ctx["required"]
    conflict = ctx["conflict"]
    ends, n, _ = P.shape
    m = ends - 1
    none = {"clearance_lower_bound_m": math.inf, "worst_pair": None, "worst_time_s": None,
            "sampled_min_m": math.inf, "sampled_pair": None, "sampled_time_s": None,
            "candidate_pairs": 0, "lower_bound_is_threshold": False, "conflicts": []}
    if n < 2:
        return none
    # The threshold: above the nearest pair at about 33 segment ends (an upper
    # bound on the clearance) by the largest interpolation error of a pair.
    nearest = math.inf
    for k in np.unique(np.r_[np.arange(0, ends, max(1, m // 32)), ends - 1]):
        nearest = min(nearest, float(cKDTree(P[k]).query(P[k], k=2, p=np.inf)[0][:, 1].min()))
    threshold = max(required + (conflict or 0.0), nearest + 2.0 * float(E.max())) + 1e-9
    seg, i, j, box = segment_candidates(lo, hi, threshold)
    keep = box < threshold
    seg, i, j = seg[keep], i[keep], j[keep]
    if seg.size == 0:  # pragma: no cover - the nearest sampled pair is always a candidate
        return dict(none, clearance_lower_bound_m=threshold, lower_bound_is_threshold=True)
    d0 = P[seg, i] - P[seg, j]
    d1 = P[seg + 1, i] - P[seg + 1, j]
    e = E[seg, i] + E[seg, j]
    a_id, b_id = np.minimum(ids[i], ids[j]), np.maximum(ids[i], ids[j])
    # Sampled: every pair nearer than the threshold at some end is a candidate.
    at = np.stack([np.abs(d0).max(axis=1), np.abs(d1).max(axis=1)], axis=1)
    end = np.argmin(at, axis=1)
    ends_t = t_start + (seg + end) * h
    w = np.lexsort((b_id, a_id, ends_t, at[np.arange(seg.size), end]))[0]
    result = dict(none, sampled_min_m=float(at[w, end[w]]), sampled_pair=[int(a_id[w]), int(b_id[w])],
                  sampled_time_s=float(ends_t[w]), candidate_pairs=int(seg.size))
    # A cheap lower bound first (an axis whose interpolation keeps one sign
    # stays min(|start|, |end|) - e away); the exact segment minimum only
    # where it might be the least, or a conflict.
    away = np.where(d0 * d1 > 0, np.minimum(np.abs(d0), np.abs(d1)), 0.0) - e
    quick = away.max(axis=1)
    order = np.argsort(quick, kind="stable")
    first = order[:4096]
    best = float(segment_lower_bound(d0[first], d1[first] - d0[first], e[first])[0].min())
    limit = max(best, required + conflict) if conflict is not None else best
    exact = np.flatnonzero(quick <= limit)
    bound, where = segment_lower_bound(d0[exact], d1[exact] - d0[exact], e[exact])
    times = t_start + (seg[exact] + where) * h
    a_x, b_x = a_id[exact], b_id[exact]
    w = np.lexsort((b_x, a_x, times, bound))[0]
    result.update(clearance_lower_bound_m=max(0.0, float(bound[w])),
                  worst_pair=[int(a_x[w]), int(b_x[w])], worst_time_s=float(times[w]))
    if conflict is not None:
        close = bound <= required + conflict
        result["conflicts"] = np.unique(np.column_stack([a_x[close], b_x[close]]), axis=0).tolist()
    return result


def segment_candidates(lo: np.ndarray, hi: np.ndarray, threshold: float) -> tuple[np.ndarray, ...]:
    """The broad phase: (seg, i, j, gap) for the pairs of agents i < j whose
    boxes [lo, hi] (m, N, D: segments, agents, axes, D = 2 or 3) on the same
    segment are nearer than `threshold` (Chebyshev), with `gap`, the
    Chebyshev distance between their boxes (0 where they overlap): exactly
    those pairs, sorted by segment, then i, then j. The core's uniform grid,
    one per segment, on its threads (dcdc/segments.hpp)."""
    m, n, dim = lo.shape
    seg, i, j, gap = _core.near_segment_pairs(_rows(lo, dim), _rows(hi, dim), n, float(threshold))
    return seg.astype(np.intp), i.astype(np.intp), j.astype(np.intp), gap


def segment_lower_bound(a: np.ndarray, b: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """min over s in [0, 1] of max_q (|a_q + s b_q| - e_q) for rows of
    (Q, 3) arrays, and the s that attains it: a convex piecewise-linear
    function, whose minimum is at s = 0, 1, a root of some a_q + s b_q, or
    where two of its six lines +-(a_q + s b_q) - e_q cross (17 candidates;
    the core's SegmentLowerBound, on its threads)."""
    return _core.segment_lower_bound(_rows(a, 3), _rows(b, 3), _rows(e, 3))


def _rows(x: np.ndarray, dim: int) -> np.ndarray:
    """x as the core takes it: C-ordered float rows of `dim` values."""
    return np.ascontiguousarray(x, dtype=float).reshape(-1, dim)


def min_max_lines(alpha: np.ndarray, beta: np.ndarray, steps: int = 60) -> np.ndarray:
    """A lower bound, tight to rounding, on min over s in [0, 1] of
    max_k (alpha_k + beta_k s) for rows of (Q, K) arrays: bisection on the
    slope of the active line, then the minimum over [0, 1] of the larger of
    the two lines active at the bracket's ends (both lie below the
    function everywhere, so this is a lower bound whatever the bracket)."""
    q = alpha.shape[0]
    rows = np.arange(q)
    lo, hi = np.zeros(q), np.ones(q)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        k = np.argmax(alpha + beta * mid[:, None], axis=1)
        down = beta[rows, k] < 0.0
        lo = np.where(down, mid, lo)
        hi = np.where(down, hi, mid)
    ka = np.argmax(alpha + beta * lo[:, None], axis=1)
    kb = np.argmax(alpha + beta * hi[:, None], axis=1)
    a1, b1, a2, b2 = alpha[rows, ka], beta[rows, ka], alpha[rows, kb], beta[rows, kb]
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = (a2 - a1) / (b1 - b2)
    cross = np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0)
    best = np.full(q, np.inf)
    for s in (np.zeros(q), np.ones(q), cross):
        best = np.minimum(best, np.maximum(a1 + b1 * s, a2 + b2 * s))
    return best


def _ground(c: np.ndarray, P: np.ndarray, starts: np.ndarray, h: float, leg: Leg, phase: str,
            spot: np.ndarray, ids: np.ndarray) -> dict[str, Any]:
    z = bernstein(c[:, 2:3, :], 0, starts, h)[:, :, 0, :].min(axis=-1)  # (m, N) <= z on each segment
    k, i = np.unravel_index(int(np.argmin(z)), z.shape)
    low = float(z[k, i])
    result = {"min_height_lower_bound_m": low, "agent": int(ids[i]),
              "time_s": float(leg.t_start_s + k * h)}
    if phase in GROUND_PHASES:
        moving = np.abs(c[:, :2, 1:]).max(axis=(1, 2))
        off = np.abs(c[:, :2, 0] - spot[:, :2]).max(axis=1)
        bad = np.flatnonzero((moving > 0) | (off > 1e-9))
        result["rule"] = "z >= 0, over its own spot"
        result["ok"] = bool(low >= -_FLOOR_TOL_M and bad.size == 0)
        if bad.size:
            result["off_spot_agent"] = int(ids[bad[0]])
    else:
        result["rule"] = "z > 0"
        result["ok"] = bool(low > 0.0)
    return result


def _obstacles(P, E, lo, hi, t_start: float, h: float, ctx: dict[str, Any]) -> dict[str, Any]:
    margin = ctx["margin"]
    best, where = math.inf, None
    m, n = E.shape[:2]
    for o in ctx["obstacles"]:
        gap = np.maximum(np.maximum(o.lower - hi, lo - o.upper), 0.0).max(axis=-1).ravel()
        order = np.argsort(gap, kind="stable")
        for a in range(0, order.size, 8192):
            chunk = order[a:a + 8192]
            if gap[chunk[0]] >= best:
                break  # every agent-segment left is at least this far from the obstacle
            k, i = chunk // n, chunk % n
            p0, p1, e = P[k, i], P[k + 1, i], E[k, i]
            value = np.full(chunk.size, np.inf)
            for piece in o.pieces:
                y, s = piece.directions, piece.support
                alpha = p0 @ y.T - s - e @ np.abs(y).T
                beta = (p1 - p0) @ y.T
                value = np.minimum(value, min_max_lines(alpha, beta))
            w = int(np.argmin(value))
            if value[w] < best:
                best = float(value[w])
                where = (o.index, int(ctx["ids"][i[w]]), float(t_start + k[w] * h))
    clearance = best - margin
    return {"clearance_lower_bound_m": clearance, "obstacle": where[0] if where else None,
            "agent": where[1] if where else None, "time_s": where[2] if where else None,
            "ok": bool(clearance > 0)}


def _geofence(P, E, t_start: float, h: float, on_spot: bool, ctx: dict[str, Any]) -> dict[str, Any]:
    fence = ctx["geofence"]
    y, s = fence.directions, fence.support
    if on_spot:  # on its own spot: the floor does not apply
        keep = y[:, 2] >= 0.0
        y, s = y[keep], s[keep]
    if len(s) == 0:
        return {"depth_lower_bound_m": math.inf, "agent": None, "time_s": None, "ok": True}
    slack = s - P @ y.T  # (m + 1, N, K)
    depth = (np.minimum(slack[:-1], slack[1:]) - E @ np.abs(y).T).min(axis=-1)  # (m, N)
    k, i = np.unravel_index(int(np.argmin(depth)), depth.shape)
    value = float(depth[k, i]) - ctx["margin"]
    return {"depth_lower_bound_m": value, "agent": int(ctx["ids"][i]),
            "time_s": float(t_start + k * h), "ok": bool(value > 0)}


def _merge(results: list[dict[str, Any]], required: float) -> dict[str, Any]:
    """One phase from its legs: the least of each bound."""
    def least(key, items):
        return min(items, key=lambda r: (r[key], r.get("worst_time_s") or 0.0))

    w = least("clearance_lower_bound_m", results)
    s = least("sampled_min_m", results)
    out = {k: w[k] for k in ("clearance_lower_bound_m", "worst_pair", "worst_time_s",
                             "lower_bound_is_threshold")}
    out.update({k: s[k] for k in ("sampled_min_m", "sampled_pair", "sampled_time_s")})
    out["segments"] = sum(r["segments"] for r in results)
    out["candidate_pairs"] = sum(r["candidate_pairs"] for r in results)
    out["max_interpolation_error_m"] = max(r["max_interpolation_error_m"] for r in results)
    conflicts = sorted({tuple(p) for r in results for p in r["conflicts"]})
    out["conflicts"] = [list(p) for p in conflicts]
    g = min((r["ground"] for r in results), key=lambda g: g["min_height_lower_bound_m"])
    out["ground"] = dict(g, ok=all(r["ground"]["ok"] for r in results))
    if "obstacles" in results[0]:
        o = min((r["obstacles"] for r in results), key=lambda o: o["clearance_lower_bound_m"])
        out["obstacles"] = dict(o, checked=True)
    if "geofence" in results[0]:
        out["geofence"] = dict(min((r["geofence"] for r in results),
                                   key=lambda g: g["depth_lower_bound_m"]), checked=True)
    return out


# ------------------------------------------------------------------ the plan

def _plan_phase(mission: Mission, leg: Leg, delta: float, epsilon: float,
                segment_s: float | None) -> dict[str, Any]:
    plan = mission.plan
    sc = plan.scenario
    cert = plan.certify(delta, epsilon, segment_s)

    def clock(t):
        return None if t is None else leg.t_start_s + (t - plan.t0)

    pair = cert["worst_pair"] if cert["worst_pair"][0] else None
    out = {"clearance_lower_bound_m": cert["clearance_lower_bound_m"], "worst_pair": pair,
           "worst_time_s": clock(cert["worst_time_s"]) if pair else None,
           "lower_bound_is_threshold": cert["lower_bound_is_threshold"],
           "sampled_min_m": cert["sampled_min_m"],
           "sampled_pair": cert["sampled_pair"] if cert["sampled_pair"][0] else None,
           "sampled_time_s": clock(cert["sampled_time_s"]), "segments": cert["segments"],
           "segment_s": cert["segment_s"], "candidate_pairs": cert["candidate_pairs"],
           "max_interpolation_error_m": cert["max_interpolation_error_m"], "conflicts": [],
           "containment_ok": cert["containment_ok"],
           "max_constraint_violation": cert["max_constraint_violation"]}
    # The ground: the plan certificate again, with z >= 0 as its only
    # geofence face and no obstacles; its pair threshold only keeps the pass
    # cheap (its pair bound is not used).
    o = _core.PlanCertificateOptions()
    o.delta_m, o.epsilon_m = delta, epsilon
    o.segment_s = cert["segment_s"]
    o.broad_phase_m = 2.0 * (delta + epsilon) or 1.0
    floor = _core.Geofence()
    floor.region = _core.ConvexPiece(np.array([[0.0], [0.0], [-1.0]]), np.array([0.0]))
    o.geofence = floor
    ground = _core.certify_plan(plan.deformation, plan.params, o)
    low = ground["geofence_clearance_lower_bound_m"] + delta + epsilon
    out["ground"] = {"min_height_lower_bound_m": low, "agent": ground["geofence_worst_agent"],
                     "time_s": clock(ground["geofence_worst_time_s"]), "rule": "z > 0",
                     "ok": bool(low > 0.0)}
    if sc.obstacles:
        bound = cert["obstacle_clearance_lower_bound_m"]
        out["obstacles"] = {"checked": True, "clearance_lower_bound_m":
                            math.inf if bound is None else bound,
                            "obstacle": cert["worst_obstacle"], "agent": cert["worst_obstacle_agent"],
                            "time_s": clock(cert["worst_obstacle_time_s"]),
                            "ok": bool(cert["obstacles_ok"])}
    if sc.geofence is not None:
        out["geofence"] = {"checked": True,
                           "depth_lower_bound_m": cert["geofence_clearance_lower_bound_m"],
                           "agent": cert["geofence_worst_agent"],
                           "time_s": clock(cert["geofence_worst_time_s"]),
                           "ok": bool(cert["geofence_ok"])}
    out["plan_certificate"] = cert
    return out


# ------------------------------------------------------------------ summary

def _finish_phase(result: dict[str, Any], required: float) -> dict[str, Any]:
    result["pairs_ok"] = bool(result["clearance_lower_bound_m"] > required)
    result["tightness_gap_m"] = 4.0 * result["max_interpolation_error_m"]
    result["safe"] = bool(result["pairs_ok"] and result["ground"]["ok"]
                          and result.get("containment_ok", True)
                          and result.get("obstacles", {}).get("ok", True)
                          and result.get("geofence", {}).get("ok", True))
    return result


def _overall(phases: list[dict[str, Any]], delta: float, epsilon: float, required: float, sc,
             seconds: float) -> dict[str, Any]:
    out: dict[str, Any] = {"delta_m": delta, "epsilon_m": epsilon, "required_m": required,
                           "phases": phases, "seconds": seconds}
    if not phases:
        return dict(out, safe=False)
    w = min(phases, key=lambda p: (p["clearance_lower_bound_m"], p["t_start_s"]))
    s = min(phases, key=lambda p: (p["sampled_min_m"], p["t_start_s"]))
    out.update(clearance_lower_bound_m=w["clearance_lower_bound_m"], worst_pair=w["worst_pair"],
               worst_phase=w["phase"], worst_time_s=w["worst_time_s"],
               sampled_min_m=s["sampled_min_m"], sampled_pair=s["sampled_pair"],
               sampled_phase=s["phase"], sampled_time_s=s["sampled_time_s"])
    out["pairs_ok"] = all(p["pairs_ok"] for p in phases)
    out["ground_ok"] = all(p["ground"]["ok"] for p in phases)
    out["containment_ok"] = all(p.get("containment_ok", True) for p in phases)
    out["obstacles_ok"] = all(p.get("obstacles", {}).get("ok", True) for p in phases)
    out["geofence_ok"] = all(p.get("geofence", {}).get("ok", True) for p in phases)
    out["obstacles"] = len(sc.obstacles)
    out["geofence"] = sc.geofence is not None
    out["safe"] = all(p["safe"] for p in phases)
    out["assumptions"] = [
        f"every vehicle stays within delta = {delta:g} m of its desired position on each axis, "
        "in every phase",
        f"every vehicle fits in an axis-aligned box of half-side epsilon = {epsilon:g} m",
        "two vehicles are apart when their desired positions are more than 2 (delta + epsilon) "
        "apart on at least one axis (Chebyshev distance)",
        "the ground is z = 0: desired z >= 0 always, and z > 0 except over the agent's own home "
        "or pad",
    ]
    if sc.obstacles:
        out["assumptions"].append(
            "a vehicle clears an obstacle when its desired position is more than delta + epsilon "
            "from it on at least one axis; outside the plan every obstacle counts as active")
    if sc.geofence is not None:
        out["assumptions"].append(
            "a vehicle is inside the geofence when its desired position is more than delta + "
            "epsilon inside every face (the floor not on the ground, take-off and landing)")
    return out
