"""Benchmark: the plan certificate on the paper scenario and generated teams.

    python bench/certify_bench.py [--sizes 16 1000 10000]

Plans come from the fit (paper: from random weights, seed 1; generated
teams: from their reference weights); each is certified five times and the
median time reported.
"""

from __future__ import annotations

import argparse
import statistics
import time

import dcdc


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="*", default=[16, 1000, 10000])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print("| team | agents | segments | candidate pair-segments | certify time (s, median) | "
          "lower bound (m) | sampled min (m) | safe |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        scenario = dcdc.load_scenario("paper") if n == 16 else dcdc.layered_team(n)
        plan = dcdc.fit_plan(scenario, start="random" if n == 16 else "reference", seed=1)
        times, cert = [], None
        for _ in range(args.repeat):
            cert = plan.certify()
            times.append(cert["seconds"])
        print(f"| {scenario.name} | {n} | {cert['segments']} | {cert['candidate_pairs']} | "
              f"{statistics.median(times):.4g} | {cert['clearance_lower_bound_m']:.4f} | "
              f"{cert['sampled_min_m']:.4f} | {cert['safe']} |", flush=True)


if __name__ == "__main__":
    main()
