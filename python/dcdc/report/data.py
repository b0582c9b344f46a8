"""What the page embeds as JSON: the animation's frames and the plan's closest
pairs (made JSON-safe by dcdc.jsonsafe)."""

from __future__ import annotations

import json
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..jsonsafe import jsonable  # noqa: F401  (dcdc.report.jsonable, as before)
from ..plan import Plan

# about this many drawn points (frames x agents) in total.
MAX_FRAMES = 600
POINT_BUDGET = 400_000
MAX_DRAWN_AGENTS = 2000
# Pairs closer than this multiple of the required distance are highlighted.
CLOSE_FACTOR = 1.5
MAX_CLOSE_PAIRS_PER_FRAME = 200
LAYER_COLORS = ["#e6550d", "#3182bd", "#31a354", "#756bb1", "#e7ba52", "#17becf", "#d6616b",
                "#8c6d31", "#bcbd22", "#ce6dbd"]


def read_json(path: FilePath) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError as error:
        raise ValueError(f"{path}: not valid JSON: {error}") from None


def closest_pairs(positions: np.ndarray, times: np.ndarray, agent_ids, k: int = 10) -> list[dict]:
    """The k pairs whose minimum Chebyshev distance over the time grid is
    smallest: [{pair: [id, id], min_distance_m, time_s}], closest first.

    Exact on the grid: a pair among the k closest at its worst time is among
    each member's k nearest neighbours there, so a k+1-nearest query per
    time (scipy's cKDTree, p = inf) finds it without testing all pairs.
    """
    from scipy.spatial import cKDTree

    n = positions.shape[1]
    if n < 2:
        return []
    q = min(n, k + 1)
    # Each pair's minimum so far, as arrays: pair key a * n + b (a < b), distance, time.
    keys, dists, when = np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    threshold = np.inf  # the k-th smallest pair minimum so far: nothing above it can rank
    for t, p in zip(times, positions):
        dist, idx = cKDTree(p).query(p, k=q, p=np.inf)
        rows, cols = np.nonzero(dist[:, 1:] <= threshold)
        other = idx[rows, cols + 1]
        keys = np.concatenate([keys, np.minimum(rows, other) * n + np.maximum(rows, other)])
        dists = np.concatenate([dists, dist[rows, cols + 1]])
        when = np.concatenate([when, np.full(rows.size, float(t))])
        # Keep each pair's first smallest distance (a stable sort keeps time order).
        order = np.lexsort((dists, keys))
        keys, dists, when = keys[order], dists[order], when[order]
        first = np.ones(keys.size, dtype=bool)
        first[1:] = keys[1:] != keys[:-1]
        keys, dists, when = keys[first], dists[first], when[first]
        if keys.size >= k:
            threshold = np.partition(dists, k - 1)[k - 1]
            keep = dists <= threshold
            keys, dists, when = keys[keep], dists[keep], when[keep]
    ranked = np.argsort(dists, kind="stable")[:k]
    return [{"pair": [int(agent_ids[keys[r] // n]), int(agent_ids[keys[r] % n])],
             "min_distance_m": float(dists[r]), "time_s": float(when[r])} for r in ranked]


def _close_pairs(p: np.ndarray, radius: float) -> list[list[int]]:
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(radius, p=np.inf, output_type="ndarray")
    if len(pairs) > MAX_CLOSE_PAIRS_PER_FRAME:
        d = np.abs(p[pairs[:, 0]] - p[pairs[:, 1]]).max(axis=1)
        pairs = pairs[np.argsort(d)[:MAX_CLOSE_PAIRS_PER_FRAME]]
    return pairs.tolist()


def animation_data(plan: Plan, required_m: float) -> dict[str, Any]:
    """Frames of desired positions (integer cm) for the 3-D view, the drawn
    agents, their layers, the path, and per frame the pairs (indices into the
    drawn agents) within CLOSE_FACTOR x required_m."""
    team = plan.scenario.team
    ids = list(team.agent_ids)
    n = len(ids)
    drawn = np.arange(n)
    if n > MAX_DRAWN_AGENTS:  # every k-th agent, but always the primary leaders
        leaders = [ids.index(i) for i in list(team.boundary_leaders) + [team.core_leader]]
        drawn = np.unique(np.concatenate([np.linspace(0, n - 1, MAX_DRAWN_AGENTS).round().astype(int),
                                          leaders]))
    frames = int(max(2, min(MAX_FRAMES, POINT_BUDGET // max(len(drawn), 1))))
    times = np.linspace(plan.t0, plan.tf, frames)
    pos = plan.positions(times)
    close = [_close_pairs(p[drawn], CLOSE_FACTOR * required_m) for p in pos]
    path = plan.deformation.path.evaluate(np.linspace(plan.t0, plan.tf, 200), 0)
    extra = {}
    if plan.scenario.obstacles or plan.scenario.geofence is not None:
        from ..obstacles import drawing

        lo = np.minimum(pos.min(axis=(0, 1)), path.min(axis=0)) - 30.0
        hi = np.maximum(pos.max(axis=(0, 1)), path.max(axis=0)) + 30.0
        extra = drawing(plan.scenario.obstacles, plan.scenario.geofence, lo, hi)
    return {**extra,
        "t": np.round(times, 4).tolist(),
        "ids": [ids[i] for i in drawn],
        "layers": [int(team.layer(ids[i])) for i in drawn],
        "agents": n,
        "cm": np.round(pos[:, drawn, :] * 100).astype(np.int64).tolist(),
        "close": close,
        "close_m": CLOSE_FACTOR * required_m,
        "required_m": required_m,
        "path_cm": np.round(path * 100).astype(np.int64).tolist(),
        "colors": LAYER_COLORS,
    }


def overlay_frames(times: np.ndarray, drawn_ids: list[int], t: np.ndarray, positions: np.ndarray,
                   agent_ids) -> list | None:
    """Actual positions (T, N, 3) recorded at times t, interpolated linearly
    at the animation's frame times for the drawn agents, integer cm; None for
    a frame outside the recording and for an agent whose sample is missing
    (NaN); None altogether when an agent is not in the recording."""
    index = {int(i): k for k, i in enumerate(np.asarray(agent_ids).tolist())}
    if t.size < 2 or any(i not in index for i in drawn_ids):
        return None
    cols = [index[i] for i in drawn_ids]
    sub = positions[:, cols, :]
    inside = (times >= t[0]) & (times <= t[-1])
    k = np.clip(np.searchsorted(t, times) - 1, 0, t.size - 2)
    w = ((times - t[k]) / np.maximum(t[k + 1] - t[k], 1e-12))[:, None, None]
    cm = np.round(((1 - w) * sub[k] + w * sub[k + 1]) * 100)
    finite = np.all(np.isfinite(cm), axis=2)
    frames = np.where(finite[..., None], cm, 0).astype(np.int64).tolist()
    return [None if not ok else [p if good else None for p, good in zip(f, fin)]
            for f, fin, ok in zip(frames, finite.tolist(), inside)]


def plan_pairs(plan: Plan) -> tuple[np.ndarray, list[dict]]:
    """The time grid of the closest-pairs table and its 10 pairs
    (:func:`closest_pairs` on the plan's desired positions)."""
    ids = list(plan.scenario.team.agent_ids)
    grid = np.linspace(plan.t0, plan.tf, 241 if len(ids) <= MAX_DRAWN_AGENTS else 121)
    return grid, closest_pairs(plan.positions(grid), grid, ids, k=10)


def add_overlays(anim: dict[str, Any], result, flight) -> None:
    """The rings: anim["sim_cm"] and anim["flight_cm"], the simulation's and
    the flight's actual positions at the frame times (None without them)."""
    frame_times = np.asarray(anim["t"])
    anim["sim_cm"] = (overlay_frames(frame_times, anim["ids"], result.t, result.position, result.agent_ids)
                      if result is not None and result.t.size else None)
    anim["flight_cm"] = (overlay_frames(frame_times, anim["ids"], flight.t, flight.actual, flight.agent_ids)
                         if flight is not None and flight.t.size else None)


def embedded_json(data: dict[str, Any]) -> str:
    """data as compact JSON that can sit inside a <script> element."""
    text = json.dumps(jsonable(data), separators=(",", ":"), allow_nan=False)
    return text.replace("</", "<\\/")
