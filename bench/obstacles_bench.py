"""Benchmark: the plan certificate with obstacles and a geofence.

    python bench/obstacles_bench.py [--sizes 1000 10000] [--obstacles 100] [--repeat 3]

A generated team (dcdc.layered_team(N, spacing_m=8)) on the paper's
ellipse, its reference weights (the formation translating along the path,
60 s), and `--obstacles` boxes 4-10 m on a side scattered around the
ellipse (seeded; half of them near the path, each active for 20 s), plus a
keep-in box around the site. Each plan is certified with and without the
obstacles `--repeat` times in alternation; medians and their ratio.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

import dcdc
from dcdc.generate import layered_team_data
from dcdc.plan import Plan
from dcdc.scenario import scenario_from_data


def scenario_with_obstacles(n: int, count: int, seed: int = 0):
    data = layered_team_data(n, spacing_m=8.0)
    rng = np.random.default_rng(seed)
    extent = max(abs(c) for a in data["agents"] if "reference" in a for c in a["reference"])
    obstacles = []
    for k in range(count):
        angle = rng.uniform(0, 2 * np.pi)
        radius = 1.0 + rng.uniform(-1, 1) * (extent + 40.0) / 100.0 * (1.0 if k % 2 else 3.0)
        centre = [100.0 * radius * np.cos(angle), 80.0 * radius * np.sin(angle), 10.0 + rng.uniform(-20, 20)]
        size = rng.uniform(4.0, 10.0, size=3)
        start = float(rng.uniform(0, 40))
        obstacles.append({"type": "box", "min": [c - s / 2 for c, s in zip(centre, size)],
                          "max": [c + s / 2 for c, s in zip(centre, size)], "active": [start, start + 20.0]})
    data["obstacles"] = obstacles
    reach = 200.0 + extent
    data["geofence"] = {"min": [-reach, -reach, -50.0], "max": [reach, reach, 60.0]}
    return scenario_from_data(data, f"layered_team({n}) with {count} obstacles")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="*", default=[1000, 10000])
    parser.add_argument("--obstacles", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print("| agents | obstacles | certify without (s) | certify with (s) | ratio | agent-obstacle-segments "
          "examined | obstacle clearance (m) | geofence depth (m) |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        scenario = scenario_with_obstacles(n, args.obstacles)
        params = scenario.deformation().reference_parameters()
        plan = Plan(scenario, params)
        bare = Plan(scenario_from_data({k: v for k, v in scenario.data.items()
                                        if k not in ("obstacles", "geofence")}, "bare"), params)
        with_t, without_t, cert = [], [], None
        for _ in range(args.repeat):
            without_t.append(bare.certify()["seconds"])
            cert = plan.certify()
            with_t.append(cert["seconds"])
        a, b = statistics.median(without_t), statistics.median(with_t)
        print(f"| {n} | {args.obstacles} | {a:.3f} | {b:.3f} | {b / a:.2f} | {cert['obstacle_candidates']:,} | "
              f"{cert['obstacle_clearance_lower_bound_m']:.4f} | {cert['geofence_clearance_lower_bound_m']:.4f} |",
              flush=True)


if __name__ == "__main__":
    main()
