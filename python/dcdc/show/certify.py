"""The continuous-time certificate of a show, over its own curves
(docs/shows.md, "The certificate").

Assumptions (DESIGN.md §2, as the plan's and the mission's certificates):
every vehicle stays within delta of its curve on each axis and fits in an
axis-aligned box of half-side epsilon; two vehicles are apart while their
curves are more than 2 (delta + epsilon) apart on some axis (Chebyshev).
When the curves were fitted to a timeline, ``fit_error_m`` (the fit's
deviation) is added to delta: the verdict then also covers a vehicle that
tracks the original timeline within delta.

The argument is the mission certificate's (dcdc.mission.certify), whose
pair bound, broad phase, obstacle and geofence bounds are reused as they
are; only the interpolation error is new, because a show's curves are
piecewise (each drone with its own knots, of any degree up to 7, and not
necessarily smooth at its knots: a CSV show's straight lines have corners):

* Cells. The show's clock [start, end] is cut into cells of one length h,
  shared by all drones. On a cell [a, b] each drone's position f is
  compared with its chord L (the line from f(a) to f(b)).
* Interpolation error, exactly bounded. Cut the cell at the drone's own
  knots inside it: on each part [s0, s1] the curve is one Bézier segment,
  restricted to the part by de Casteljau (curves.restrict: exact), and L is
  a line, written as a Bézier curve of the same degree (control points
  L(s0) + j/D (L(s1) - L(s0))). f - L is then a Bézier curve whose control
  points are the differences, so by the convex hull property
  |f_q - L_q| <= E_q = the largest |difference| on axis q, over the parts.
  No smoothness is assumed; a corner inside a cell only makes E larger.
* Pairs. With each drone within E of its chord, the pair bound is the
  mission's (mission.certify._pairs: the broad phase segment_candidates,
  the exact convex minimum segment_lower_bound), block of cells by block.
* Cell length: h^2 / 8 max|p''| <= tolerance_m on the smooth parts and
  h |jump of p'| / 4 <= tolerance_m at the corners (an estimate used only to
  choose h; E itself is the exact bound above).
* Ground: z's lower bound on each part is its least control point; the
  ground is z = 0 and the show must stay at z >= 0 (to 1 micrometre).
* Obstacles and the geofence (of a scenario, when given): the mission's
  bounds on the same cells (every obstacle active all show long).

Tightness: on a cell the true distance is at most the bound plus 2 max E,
as in the mission's certificate: `tightness_gap_m` = 4 max E.
Floating point: double precision without directed rounding, as the others.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..mission.certify import _geofence, _obstacles, _pairs
from .curves import Pieces, Show, bezier_eval, hodograph, restrict

_FLOOR_TOL_M = 1e-6
_BLOCK_ELEMENTS = 400_000  # cells x drones per block
MAX_CELLS = 100_000


def cell_length(show: Show, pieces: Pieces, tolerance_m: float) -> float:
    """The cells' length (module docstring, "Cell length")."""
    span = max(show.end_s - show.start_s, 1e-3)
    h = min(span, 2.0)
    if pieces.control.shape[1] > 2:
        second = hodograph(hodograph(pieces.control, pieces.duration), pieces.duration)
        peak = float(np.abs(second).max())
        if peak > 0:
            h = min(h, math.sqrt(8.0 * tolerance_m / peak))
    jump = 0.0
    for d in show.drones:
        if len(d.control) > 1:
            T = np.diff(d.times)
            out = d.control[:-1, -1] - d.control[:-1, -2]
            into = d.control[1:, 1] - d.control[1:, 0]
            v_end = d.degree * out / T[:-1, None]
            v_start = d.degree * into / T[1:, None]
            jump = max(jump, float(np.abs(v_start - v_end).max()))
    if jump > 1e-9:
        h = min(h, 4.0 * tolerance_m / jump)
    return max(h, span / MAX_CELLS)


class _Knots:
    """Every drone's knots in one sorted array (drone by drone), to find the
    segment under any (drone, time)."""

    def __init__(self, show: Show, pieces: Pieces):
        self.t0 = show.start_s
        self.width = (show.end_s - show.start_s) + 10.0
        self.times = np.concatenate([d.times for d in show.drones])
        self.drone = np.repeat(np.arange(show.n), [len(d.times) for d in show.drones])
        self.offset = np.concatenate([[0], np.cumsum([len(d.times) for d in show.drones])[:-1]])
        self.keys = self.drone * self.width + (self.times - self.t0)
        self.pieces = pieces
        self.first_point = np.stack([d.first_point for d in show.drones])
        self.last_point = np.stack([d.last_point for d in show.drones])
        c = pieces.control
        if c.shape[1] > 2:  # max |p''| on each segment, from its second hodograph's control points
            second = hodograph(hodograph(c, pieces.duration), pieces.duration)
            self.curvature = np.abs(second).max(axis=1)  # (M, 3)
        else:
            self.curvature = np.zeros((len(c), 3))

    def locate(self, drone: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The segment (global index) under each (drone, t), or -1 before
        the drone's first knot and -2 after its last."""
        p = self.pieces
        idx = np.searchsorted(self.keys, drone * self.width + (t - self.t0), side="right") - 1
        local = idx - self.offset[drone]
        seg = p.first[drone] + np.clip(local, 0, p.count[drone] - 1)
        return np.where(local < 0, -1, np.where(local >= p.count[drone], -2, seg))

    def evaluate(self, drone: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Positions (S, 3) of drones at times t (S,)."""
        seg = self.locate(drone, t)
        p = self.pieces
        s = np.maximum(seg, 0)
        u = np.clip((t - p.start[s]) / p.duration[s], 0.0, 1.0)
        out = bezier_eval(p.control[s], u)
        out[seg == -1] = self.first_point[drone[seg == -1]]
        out[seg == -2] = self.last_point[drone[seg == -2]]
        return out

    def parts(self, drone: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
        """Control points (S, D+1, 3) of each drone's curve over [s0, s1]
        (S,), an interval inside one of its segments or outside its knots."""
        p = self.pieces
        seg = self.locate(drone, 0.5 * (s0 + s1))
        s = np.maximum(seg, 0)
        dur = p.duration[s]
        u0 = np.clip((s0 - p.start[s]) / dur, 0.0, 1.0)
        u1 = np.clip((s1 - p.start[s]) / dur, 0.0, 1.0)
        out = restrict(p.control[s], u0, u1)
        out[seg == -1] = self.first_point[drone[seg == -1]][:, None, :]
        out[seg == -2] = self.last_point[drone[seg == -2]][:, None, :]
        return out

    def inside(self, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        keep = (self.times > a) & (self.times < b)
        return self.drone[keep], self.times[keep]


def _block(knots: _Knots, grid: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P (B+1, N, 3) at the grid, E (B, N, 3) each drone's interpolation
    error bound on each cell, zlow (B, N) a lower bound on its z there.

    A cell inside one segment of a drone (no knot of it inside, both ends on
    the same segment) has E = h^2 / 8 max|p''| over that segment (p is a
    polynomial there: the chord's error bound) and z at least its ends'
    least minus E; a cell with a knot inside, or a drone's first or last
    knot, is cut at the knots and bounded part by part (the module
    docstring: exact subdivision)."""
    B = len(grid) - 1
    h = grid[1] - grid[0]
    drone_g = np.repeat(np.arange(n)[None, :], B + 1, axis=0)  # (B+1, N)
    time_g = np.repeat(grid[:, None], n, axis=1)
    seg = knots.locate(drone_g.ravel(), time_g.ravel()).reshape(B + 1, n)
    P = knots.evaluate(drone_g.ravel(), time_g.ravel()).reshape(B + 1, n, 3)
    same = seg[:-1] == seg[1:]  # (B, N): no knot inside (or all before / after the knots)
    kd, kt = knots.inside(grid[0], grid[-1])
    kc = np.clip(np.searchsorted(grid, kt, side="right") - 1, 0, B - 1)
    on_grid = kt == grid[kc]
    same[kc[~on_grid], kd[~on_grid]] = False  # a knot strictly inside: exact parts
    E = np.zeros((B, n, 3))
    smooth = same & (seg[:-1] >= 0)
    E[smooth] = (h * h / 8.0) * knots.curvature[seg[:-1][smooth]]
    zlow = np.minimum(P[:-1, :, 2], P[1:, :, 2]) - E[:, :, 2]
    cells, who = np.nonzero(~same)
    if cells.size:
        inside = ~on_grid
        extra_d, extra_t = kd[inside], kt[inside]
        drone = np.r_[who, who, extra_d]
        times = np.r_[grid[cells], grid[cells + 1], extra_t]
        cell_of = np.r_[cells, cells, kc[inside]]
        # Only the knots inside the cells that need parts.
        want = np.zeros((B, n), dtype=bool)
        want[cells, who] = True
        keep = want[cell_of, drone]
        drone, times, cell_of = drone[keep], times[keep], cell_of[keep]
        order = np.lexsort((times, cell_of, drone))
        drone, times, cell_of = drone[order], times[order], cell_of[order]
        ok = (drone[:-1] == drone[1:]) & (cell_of[:-1] == cell_of[1:]) & (times[1:] > times[:-1])
        d, c = drone[:-1][ok], cell_of[:-1][ok]
        s0, s1 = times[:-1][ok], times[1:][ok]
        R = knots.parts(d, s0, s1)  # (S, D+1, 3)
        D = R.shape[1] - 1
        Pa, Pb = P[c, d], P[c + 1, d]
        L0 = Pa + ((s0 - grid[c]) / h)[:, None] * (Pb - Pa)
        L1 = Pa + ((s1 - grid[c]) / h)[:, None] * (Pb - Pa)
        j = (np.arange(D + 1) / max(D, 1))[None, :, None]
        dev = np.abs(R - (L0[:, None, :] + j * (L1 - L0)[:, None, :])).max(axis=1)  # (S, 3)
        E[cells, who] = 0.0
        np.maximum.at(E, (c, d), dev)
        zlow[cells, who] = np.inf
        np.minimum.at(zlow, (c, d), R[:, :, 2].min(axis=1))
    # Near the ground the chord's error is too coarse for z: the cell's own
    # hull (its restricted control points) where the coarse bound is below 0.
    low_c, low_d = np.nonzero(smooth & (zlow < 0.0))
    if low_c.size:
        R = knots.parts(low_d, grid[low_c], grid[low_c + 1])
        zlow[low_c, low_d] = R[:, :, 2].min(axis=1)
    return P, E, zlow


def certify_show(show: Show, delta_m: float, epsilon_m: float, fit_error_m: float = 0.0,
                 tolerance_m: float = 0.01, obstacles=(), geofence=None,
                 conflict_margin_m: float | None = None) -> dict[str, Any]:
    """The certificate of `show` as a dict: `safe`; `clearance_lower_bound_m`
    (guaranteed, every pair, all show times), `worst_pair` (drone names) and
    `worst_time_s`; `sampled_min_m` (at the cells' ends: an upper bound, and
    what a per-frame check at the cell rate sees); `required_m` =
    2 (delta + fit_error + epsilon); `ground` ({min_height_lower_bound_m,
    drone, time_s, ok}); `obstacles` / `geofence` when given (the
    mission's bounds); `cells`, `cell_s`, `max_interpolation_error_m`,
    `tightness_gap_m`, `seconds`."""
    started = time.perf_counter()
    for name, value in (("delta", delta_m), ("epsilon", epsilon_m), ("fit error", fit_error_m)):
        if not (value >= 0 and math.isfinite(value)):
            raise ValueError(f"certificate: {name} must be a finite number >= 0, got {value:g}")
    if not (tolerance_m > 0 and math.isfinite(tolerance_m)):
        raise ValueError(f"certificate: tolerance must be positive, got {tolerance_m:g} m")
    if show.n == 0:
        raise ValueError(f"{show.source or 'show'}: no drones")
    delta = float(delta_m) + float(fit_error_m)
    required = 2.0 * (delta + epsilon_m)
    pieces = show.pieces()
    knots = _Knots(show, pieces)
    h = cell_length(show, pieces, tolerance_m)
    t0, t1 = show.start_s, max(show.end_s, show.start_s + 1e-3)
    m = max(1, math.ceil((t1 - t0) / h - 1e-9))
    h = (t1 - t0) / m
    n = show.n
    ids = np.arange(n)
    ctx = dict(required=required, margin=delta + epsilon_m, conflict=conflict_margin_m, ids=ids,
               obstacles=list(obstacles), geofence=geofence)
    per = max(1, min(m, _BLOCK_ELEMENTS // n))
    best: dict[str, Any] | None = None
    sampled: dict[str, Any] | None = None
    ground = {"min_height_lower_bound_m": math.inf, "drone": None, "time_s": None}
    obstacle_best, fence_best = None, None
    max_e, candidates, conflicts = 0.0, 0, set()
    for a in range(0, m, per):
        b = min(m, a + per)
        grid = t0 + np.arange(a, b + 1) * h
        grid[-1] = t0 + b * h if b < m else t1
        P, E, zlow = _block(knots, grid, n)
        max_e = max(max_e, float(E.max()))
        lo = np.minimum(P[:-1], P[1:]) - E
        hi = np.maximum(P[:-1], P[1:]) + E
        if n >= 2:
            r = _pairs(P, E, lo, hi, float(grid[0]), h, ctx)
            candidates += r["candidate_pairs"]
            conflicts.update(tuple(p) for p in r["conflicts"])
            if best is None or r["clearance_lower_bound_m"] < best["clearance_lower_bound_m"]:
                best = r
            if sampled is None or r["sampled_min_m"] < sampled["sampled_min_m"]:
                sampled = r
        k, i = np.unravel_index(int(np.argmin(zlow)), zlow.shape)
        if zlow[k, i] < ground["min_height_lower_bound_m"]:
            ground = {"min_height_lower_bound_m": float(zlow[k, i]), "drone": show.names[i],
                      "time_s": float(grid[k])}
        if ctx["obstacles"]:
            o = _obstacles(P, E, lo, hi, float(grid[0]), h, ctx)
            if obstacle_best is None or o["clearance_lower_bound_m"] < obstacle_best["clearance_lower_bound_m"]:
                obstacle_best = o
        if geofence is not None:
            g = _geofence(P, E, float(grid[0]), h, False, ctx)
            if fence_best is None or g["depth_lower_bound_m"] < fence_best["depth_lower_bound_m"]:
                fence_best = g
    names = show.names

    def pair(p):
        return None if p is None else [names[p[0]], names[p[1]]]

    out: dict[str, Any] = {
        "delta_m": float(delta_m), "fit_error_m": float(fit_error_m), "epsilon_m": float(epsilon_m),
        "required_m": required, "drones": n, "segments": show.segments, "degree": show.degree,
        "interpolation": show.interpolation, "start_s": t0, "end_s": t1,
        "cells": m, "cell_s": h, "max_interpolation_error_m": max_e,
        "tightness_gap_m": 4.0 * max_e, "candidate_pairs": candidates}
    if best is None:
        out.update(clearance_lower_bound_m=math.inf, worst_pair=None, worst_time_s=None,
                   sampled_min_m=math.inf, sampled_pair=None, sampled_time_s=None,
                   lower_bound_is_threshold=False)
    else:
        out.update(clearance_lower_bound_m=best["clearance_lower_bound_m"],
                   worst_pair=pair(best["worst_pair"]), worst_time_s=best["worst_time_s"],
                   lower_bound_is_threshold=best["lower_bound_is_threshold"],
                   sampled_min_m=sampled["sampled_min_m"], sampled_pair=pair(sampled["sampled_pair"]),
                   sampled_time_s=sampled["sampled_time_s"])
    if conflict_margin_m is not None:
        out["conflicts"] = [pair(p) for p in sorted(conflicts)]
    out["pairs_ok"] = bool(out["clearance_lower_bound_m"] > required)
    ground["ok"] = bool(ground["min_height_lower_bound_m"] >= -_FLOOR_TOL_M)
    ground["rule"] = "z >= 0"
    out["ground"] = ground
    if obstacle_best is not None:
        o = dict(obstacle_best, checked=True)
        o["drone"] = names[o.pop("agent")] if o.get("agent") is not None else None
        out["obstacles"] = o
    if fence_best is not None:
        g = dict(fence_best, checked=True)
        g["drone"] = names[g.pop("agent")] if g.get("agent") is not None else None
        out["geofence"] = g
    out["safe"] = bool(out["pairs_ok"] and ground["ok"]
                       and out.get("obstacles", {}).get("ok", True)
                       and out.get("geofence", {}).get("ok", True))
    out["assumptions"] = [
        f"every vehicle stays within delta = {delta_m:g} m of its curve on each axis"
        + (f" (plus the fit's deviation {fit_error_m:.4f} m: {delta:.4f} m in all)"
           if fit_error_m else ""),
        f"every vehicle fits in an axis-aligned box of half-side epsilon = {epsilon_m:g} m",
        "two vehicles are apart when their curves are more than 2 (delta + epsilon) apart on at "
        "least one axis (Chebyshev distance)",
        "before its first keyframe a drone stands at its first point, after its last at its last",
    ]
    if show.interpolation == "linear":
        out["assumptions"].append("positions between a CSV file's rows are on the straight line "
                                  "between them (the stated interpolation)")
    out["seconds"] = time.perf_counter() - started
    return out
