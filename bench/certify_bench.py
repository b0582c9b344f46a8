"""Benchmark: the plan certificate on the paper scenario and generated teams.

    python bench/certify_bench.py [--sizes 16 1000 10000] [--threads 1 2]

Plans come from the fit (paper: from random weights, seed 1; generated
teams: from their reference weights); each is certified five times and the
median time reported. With --threads, each repetition certifies once per
thread count, back to back, and the line gives the medians, the speed-up
and Amdahl's serial fraction (bench/thread_ratio.py); the certificates of
every count must be equal (issue 27).
"""

from __future__ import annotations

import argparse
import statistics
import time

import dcdc
from thread_ratio import add_threads, cpu_line, interleaved, load, speedup


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="*", default=[16, 1000, 10000])
    parser.add_argument("--repeat", type=int, default=5)
    add_threads(parser)
    args = parser.parse_args()
    print(load(), flush=True)
    print("| team | agents | segments | candidate pair-segments | certify time (s, median) | "
          "lower bound (m) | sampled min (m) | safe |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        scenario = dcdc.load_scenario("paper") if n == 16 else dcdc.layered_team(n)
        plan = dcdc.fit_plan(scenario, start="random" if n == 16 else "reference", seed=1)
        certs = {}

        def measure(threads, plan=plan, certs=certs):
            cert = plan.certify()
            certs.setdefault(threads, []).append({k: v for k, v in cert.items() if k != "seconds"})
            return cert["seconds"]

        by_count = interleaved(args.threads, args.repeat, measure)
        runs = [c for cs in certs.values() for c in cs]
        assert all(c == runs[0] for c in runs), "the certificate depends on the thread count"
        cert = runs[0]
        times = next(iter(by_count.values()))
        print(f"| {scenario.name} | {n} | {cert['segments']} | {cert['candidate_pairs']} | "
              f"{statistics.median(times):.4g} | {cert['clearance_lower_bound_m']:.4f} | "
              f"{cert['sampled_min_m']:.4f} | {cert['safe']} |", flush=True)
        if args.threads:
            print(f"  {scenario.name}: {speedup(by_count)}; {cpu_line()}; {load()}", flush=True)
    print(load(), flush=True)


if __name__ == "__main__":
    main()
