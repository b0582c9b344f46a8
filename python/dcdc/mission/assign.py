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

``bottleneck`` first minimises the longest distance (fewest long flights),
then the sum of squares among the assignments that achieve it. ``by-id``
gives agent i the spot whose id is i.
"""

from __future__ import annotations

import numpy as np

from .homes import MissionError, Spots

METHODS = ("squares", "bottleneck", "by-id")


def assign(targets_xy: np.ndarray, spots: Spots, agent_ids, method: str = "squares") -> np.ndarray:
    """(N,) index into `spots` of each agent's spot. targets_xy: (N, 2) ENU
    metres, each agent's transit target (ordered by agent id)."""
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

    diff = targets[:, None, :] - spots.positions_enu[None, :, :2]
    cost = np.einsum("ijk,ijk->ij", diff, diff)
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
