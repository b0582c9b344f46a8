"""A generator of valid layered teams of any size, for benchmarks and tests.

The team is a square grid refined dyadically, like a mesh: the four corners
are the boundary leaders and the centre the core leader (layer 1); every
other grid point is the midpoint of two points of coarser levels (its
leaders, weights 0.5 / 0.5), and its level is its layer. Only points of the
finest level are dropped to reach exactly N agents, and they are pure
followers, so every remaining follower keeps its leaders. No two followers
share a leader pair.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _level(i: int, k: int) -> int:
    """Smallest j with i a multiple of 2^(k - j) (0 for the ends)."""
    if i == 0 or i == 2 ** k:
        return 0
    j = k
    while i % 2 == 0:
        i //= 2
        j -= 1
    return j


def layered_team_data(n: int, spacing_m: float = 4.0, seed: int = 0,
                      beta: tuple[float, float] = (0.35, 0.65),
                      alpha: tuple[float, float] = (0.5, 1.0)) -> dict[str, Any]:
    """Scenario data (the dictionary form of a TOML file) of a generated team
    of `n` >= 9 agents on a grid of `spacing_m`, flying the paper's ellipse."""
    if n < 9:
        raise ValueError(f"a generated team needs at least 9 agents, got {n}")
    k = 1
    while (2 ** k + 1) ** 2 < n:
        k += 1
    side = 2 ** k
    half = side // 2
    points = [(ix, iy) for ix in range(side + 1) for iy in range(side + 1)]
    level = {}
    for ix, iy in points:
        level[(ix, iy)] = max(_level(ix, k), _level(iy, k))
    level[(half, half)] = 0  # the centre is the core leader
    finest = [p for p in points if level[p] == k]
    keep_finest = n - (len(points) - len(finest))
    rng = np.random.default_rng(seed)
    kept = set(map(tuple, np.array(finest)[rng.choice(len(finest), keep_finest, replace=False)]))
    chosen = [p for p in points if level[p] < k or p in kept]
    # ids: by layer, then row-major, so leaders have smaller ids.
    chosen.sort(key=lambda p: (level[p], p[1], p[0]))
    corners = [(0, 0), (side, 0), (side, side), (0, side)]
    order = corners + [(half, half)] + [p for p in chosen if p not in corners and p != (half, half)]
    ids = {p: i + 1 for i, p in enumerate(order)}

    def leaders_of(p):
        ix, iy = p
        jx, jy = _level(ix, k), _level(iy, k)
        if jx > jy:
            h = 2 ** (k - jx)
            return [(ix - h, iy), (ix + h, iy)]
        if jy > jx:
            h = 2 ** (k - jy)
            return [(ix, iy - h), (ix, iy + h)]
        h = 2 ** (k - jx)
        return [(ix - h, iy - h), (ix + h, iy + h)]

    agents = []
    layers: dict[int, list[int]] = {}
    for p in order:
        ix, iy = p
        agent: dict[str, Any] = {"id": ids[p],
                                 "reference": [(ix - half) * spacing_m, (iy - half) * spacing_m, 0.0]}
        if level[p] > 0:
            agent["leaders"] = [ids[q] for q in leaders_of(p)]
            agent["weights"] = [0.5, 0.5]
            layers.setdefault(level[p] + 1, []).append(ids[p])
        agents.append(agent)
    return {
        "name": f"grid-{n}",
        "description": f"Generated layered team: {n} agents on a {spacing_m:g} m grid "
                       f"refined in {k} levels",
        "path": {"type": "ellipse", "a": 100.0, "b": 80.0, "period": 60.0,
                 "center": [0.0, 0.0, 10.0]},
        "time": {"t0": 0.0, "tf": 60.0},
        "weights": {"degree": 5, "control_points": 16},
        "safety": {"delta": 0.5, "epsilon": 0.3},
        "team": {"boundary_leaders": [1, 2, 3, 4], "core_leader": 5,
                 "alpha_min": alpha[0], "alpha_max": alpha[1],
                 "layers": [{"agents": layers[layer], "beta_min": beta[0], "beta_max": beta[1]}
                            for layer in sorted(layers)]},
        "agents": agents,
    }


def layered_team(n: int, **kwargs):
    """A generated :class:`dcdc.Scenario` of `n` agents (see layered_team_data)."""
    from .scenario import scenario_from_data

    data = layered_team_data(n, **kwargs)
    return scenario_from_data(data, f"generated team of {n} agents")
