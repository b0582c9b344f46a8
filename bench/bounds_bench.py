"""Benchmark: the bounds certificate and alpha_min on the paper team and
generated teams, and the paper's scan against the fast search.

    python bench/bounds_bench.py [--sizes 16 100 1000] [--repeat 5]
        [--independent-max 1000] [--wide] [--budget 600] [--threads 1 2] [--no-alpha-min]

16 is the paper team; other sizes are generated grid teams with the narrow
bounds of examples/grid100.toml (8 m spacing, beta in [0.45, 0.55]), and
with --wide also `dcdc.layered_team(n)` itself (4 m spacing, beta in
[0.35, 0.65]: the issue's team, not certifiable). Independent alphas are run
up to --independent-max agents. Each certificate runs `--repeat` times (with
a budget of --budget s) and the median is reported. The scan uses step 0.01
(uniform) and 0.05 (independent) on teams of at most 100 agents; the ratio
compares the scan's time with the fast search's in the same run. With
--threads, each repetition certifies once per thread count, back to back,
and a line under each row gives the medians, the speed-up and Amdahl's
serial fraction (bench/thread_ratio.py); the certificates must be equal.
"""

from __future__ import annotations

import argparse
import statistics

import dcdc
from thread_ratio import add_threads, cpu_line, interleaved, load, speedup


def _g(value) -> str:
    return "none" if value is None else f"{value:.4g}"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="*", default=[16, 100, 1000])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--independent-max", type=int, default=1000)
    parser.add_argument("--wide", action="store_true", help="also the wide-bounds generated teams")
    parser.add_argument("--budget", type=float, default=600.0)
    parser.add_argument("--no-alpha-min", action="store_true", help="skip the alpha_min table")
    add_threads(parser)
    args = parser.parse_args()
    print(load(), flush=True)
    print("| team | agents | mode | certify (s, median) | verdict (search) | lower / upper bound (m) | "
          "pairs | boxes |")
    print("|---|---|---|---|---|---|---|---|")
    scenarios = {}
    teams = []
    for n in args.sizes:
        if n == 16:
            teams.append(("paper", n, dcdc.load_scenario("paper")))
            continue
        teams.append(("narrow", n, dcdc.layered_team(n, spacing_m=8.0, beta=(0.45, 0.55))))
        if args.wide:
            wide = dcdc.layered_team(n)
            teams.append(("wide", n, wide))
    for kind, n, scenario in teams:
        if kind != "wide":
            scenarios[n] = scenario
        for mode in ("uniform", "independent") if n <= args.independent_max else ("uniform",):
            certs = []

            def measure(threads, scenario=scenario, mode=mode, certs=certs):
                c = dcdc.certify_bounds(scenario, mode, budget_s=args.budget)
                certs.append({k: v for k, v in c.items() if k != "seconds"})
                return c["seconds"]

            by_count = interleaved(args.threads, args.repeat, measure)
            if all(c["stopped"] != "budget" for c in certs):
                assert all(c == certs[0] for c in certs), "the certificate depends on the thread count"
            cert = certs[0]
            times = next(iter(by_count.values()))
            name = scenario.name if kind != "wide" else f"{scenario.name} (4 m, beta 0.35-0.65)"
            print(f"| {name} | {n} | {mode} | {statistics.median(times):.4g} | {cert['verdict']} "
                  f"({cert['stopped']}) | "
                  f"{cert['clearance_lower_bound_m']:.4f} / {cert['clearance_upper_bound_m']:.4f} | "
                  f"{cert['candidate_pairs']:,} | {cert['boxes']:,} |", flush=True)
            if args.threads:
                print(f"  {name} {mode}: {speedup(by_count)}; {cpu_line()}; {load()}", flush=True)
    print(load(), flush=True)
    if args.no_alpha_min:
        return
    print()
    print("| team | mode | alpha_min | binding pair | fast: certificates, s | scan step | scan: "
          "smallest pass, first failure | scan: certificates, s | scan / fast |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n, scenario in scenarios.items():
        if n > 100:
            continue
        for mode, step in (("uniform", 0.01), ("independent", 0.05)) if n <= 64 else (("uniform", 0.01),):
            r = dcdc.alpha_min(scenario, mode, step=step)
            scan = r["scan"]
            alpha = "none" if r["alpha_min"] is None else f"{r['alpha_min']:.4f}"
            print(f"| {scenario.name} | {mode} | {alpha} | {r['binding_pair']} | {r['evaluations']}, "
                  f"{r['seconds']:.3f} | {step} | {_g(scan['scan_alpha_min'])}, {_g(scan['first_failed'])} | "
                  f"{scan['scan_evaluations']}, {scan['scan_seconds']:.3f} | "
                  f"{scan['scan_seconds'] / max(r['seconds'], 1e-9):.1f} |", flush=True)


if __name__ == "__main__":
    main()
