"""Which spot serves which agent: an assignment on horizontal distances
(docs/mission.md, "Assignment").

``squares`` minimises the sum of squared horizontal distances from each
spot to its agent's transit target (scipy.optimize.linear_sum_assignment).
With every vehicle moving on a straight line, all on one clock, this is the
assignment of CAPT (Turpin, Michael and Kumar, "CAPT: Concurrent assignment
and planning of trajectories for multiple robots", IJRR 2014): for any two
agents swapping their spots cannot lower the sum, which is
(A_i - A_j) . (B_i - B_j) >= 0 for starts A and goals B, so their distance
never drops below min(|A_i - A_j|, |B_i - B_j|) / sqrt(2) (Euclidean) on the
way. That is a property, not the proof: the mission certificate checks the
transits, and staggers the ones that come too close.

The exact assignment costs about n^3 (2,000 agents 4 s, 4,000 agents 32 s,
10,000 about 500 s on one core), so above `EXACT_MAX` agents ``squares`` is
solved in blocks: the targets are split at their median along their wider
axis, and the spots in the same proportion along the same axis, until each
block has at most `BLOCK` agents; each block is assigned exactly; then any
two agents near each other (at the targets or at the spots) whose swap
lowers the sum swap, until none does. On generated show grids the sum is
within 0.06% of the exact one (bench/RESULTS.md); near pairs have the swap
property, far ones need not, and the certificate checks either way.

``bottleneck`` first minimises the longest distance (fewest long flights),
then the sum of squares among the assignments that achieve it; it is exact
only, so at most `EXACT_MAX` agents. ``by-id`` gives agent i the spot
whose id is i.
"""

from __future__ import annotations

import numpy as np

from .homes import MissionError, Spots

METHODS = ("squares", "bottleneck", "by-id")
EXACT_MAX = 2000   # agents: above, ``squares`` is solved in blocks
BLOCK = 500        # agents of a block, at most
NEIGHBOURS = 8     # the near agents a swap is tried with, at the targets and at the spots


def assign(targets_xy: np.ndarray, spots: Spots, agent_ids, method: str = "squares",
           exact_max: int = EXACT_MAX) -> np.ndarray:
    """(N,) index into `spots` of each agent's spot. targets_xy: (N, 2) ENU
    metres, each agent's transit target (ordered by agent id). Teams above
    `exact_max` agents are assigned in blocks (``squares``; see the module)."""
    if method not in METHODS:
        raise MissionError(f"assignment must be one of {', '.join(METHODS)}, got {method!r}")
    targets = np.asarray(targets_xy, dtype=float)[:, :2]
    n = len(targets)
    if len(spots) < n:
        raise MissionError(f"{spots.source}: {n} agents need {n} spots, only {len(spots)} given")
    if method == "by-id":
        where = {int(s): k for k, s in enumerate(spots.ids)}
        missing = [int(a) for a in agent_ids if int(a) not in where]
        if missing:
            raise MissionError(f"{spots.source}: assignment by id needs a spot with each agent's id; "
                               f"none for agent {missing[0]}")
        return np.array([where[int(a)] for a in agent_ids], dtype=int)
    from scipy.optimize import linear_sum_assignment

    places = spots.positions_enu[:, :2]
    if n > exact_max:
        if method == "bottleneck":
            raise MissionError(f"the bottleneck assignment is exact, and {n} agents are more than its "
                               f"{exact_max}: use the assignment 'squares' (solved in blocks) or 'by-id'")
        out = np.empty(n, dtype=int)
        _blocks(targets, places, np.arange(n), np.arange(len(places)), out)
        return _swap_near(targets, places, out)
    cost = _squares(targets, places)
    if method == "bottleneck":
        limit = _bottleneck(cost)
        # Among the assignments whose longest leg is `limit`: the least sum of
        # squares. Forbidden pairs cost more than any whole assignment.
        big = float(cost.max()) * (n + 1) + 1.0
        cost = np.where(cost <= limit, cost, big)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(n, dtype=int)
    out[rows] = cols
    return out


def _squares(targets: np.ndarray, places: np.ndarray) -> np.ndarray:
    diff = targets[:, None, :] - places[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


def _blocks(targets: np.ndarray, places: np.ndarray, who: np.ndarray, where: np.ndarray,
            out: np.ndarray) -> None:
    """out[who] = the spots (of `where`) of the agents `who`, by exact
    assignment once they are at most BLOCK, else by a median split along
    the targets' wider axis (the spots split in proportion, floor: each half
    keeps at least as many spots as agents)."""
    from scipy.optimize import linear_sum_assignment

    if len(who) <= BLOCK:
        rows, cols = linear_sum_assignment(_squares(targets[who], places[where]))
        out[who[rows]] = where[cols]
        return
    axis = int(np.argmax(np.ptp(targets[who], axis=0)))
    half = len(who) // 2
    who = who[np.argsort(targets[who, axis], kind="stable")]
    where = where[np.argsort(places[where, axis], kind="stable")]
    cut = max(half, len(where) * half // len(who))
    _blocks(targets, places, who[:half], where[:cut], out)
    _blocks(targets, places, who[half:], where[cut:], out)


def _swap_near(targets: np.ndarray, places: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Improve `out` while a local change lowers the sum of squares: two near
    agents (NEIGHBOURS at the targets and at the spots) swap spots, or an
    agent moves to a free spot among the NEIGHBOURS nearest its target (when
    there are more spots than agents). The best changes first, each agent
    and spot at most once a round."""
    from scipy.spatial import cKDTree

    n, m = len(targets), len(places)
    if n < 2:
        return out
    k = min(NEIGHBOURS + 1, n)
    spot_tree = cKDTree(places)
    nearest_spots = spot_tree.query(targets, k=min(NEIGHBOURS, m))[1].reshape(n, -1)
    for _ in range(100):
        near = [cKDTree(points).query(points, k=k)[1][:, 1:] for points in (targets, places[out])]
        i = np.tile(np.repeat(np.arange(n), k - 1), 2)
        j = np.concatenate([q.ravel() for q in near])
        a, b = targets[i], targets[j]
        pa, pb = places[out[i]], places[out[j]]
        gain = (((a - pa) ** 2).sum(1) + ((b - pb) ** 2).sum(1)
                - ((a - pb) ** 2).sum(1) - ((b - pa) ** 2).sum(1))
        moves = [(float(g), int(x), int(y), -1) for g, x, y in zip(gain, i, j)]
        if m > n:  # moves to a free spot
            used = np.zeros(m, dtype=bool)
            used[out] = True
            x = np.repeat(np.arange(n), nearest_spots.shape[1])
            free = nearest_spots.ravel()
            keep = ~used[free]
            x, free = x[keep], free[keep]
            g = ((targets[x] - places[out[x]]) ** 2).sum(1) - ((targets[x] - places[free]) ** 2).sum(1)
            moves += [(float(v), int(a_), -1, int(f)) for v, a_, f in zip(g, x, free)]
        scale = 1e-9 * (1.0 + max(abs(mv[0]) for mv in moves))
        moves = sorted((mv for mv in moves if mv[0] > scale), key=lambda mv: -mv[0])
        if not moves:
            break
        moved = np.zeros(n, dtype=bool)
        taken = np.zeros(m, dtype=bool)
        for _gain, x, y, free in moves:
            if free < 0 and not (moved[x] or moved[y]):
                moved[x] = moved[y] = True
                out[x], out[y] = out[y], out[x]
            elif free >= 0 and not (moved[x] or taken[free]):
                moved[x] = taken[free] = True
                out[x] = free
    return out


def _bottleneck(cost: np.ndarray) -> float:
    """The least c such that a matching of every row uses only entries <= c."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    n = cost.shape[0]
    values = np.unique(cost)
    # Every row must reach some column: no threshold below the largest row minimum works.
    lo = int(np.searchsorted(values, cost.min(axis=1).max()))
    hi = len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        graph = csr_matrix(cost <= values[mid])
        matched = maximum_bipartite_matching(graph, perm_type="column")
        if int((matched >= 0).sum()) == n:
            hi = mid
        else:
            lo = mid + 1
    return float(values[lo])
