"""Benchmark: plan and certify generated teams up to 100,000 agents.

    python bench/scale_bench.py                          # 1k, 10k, 20k, 50k, 100k
    python bench/scale_bench.py --sizes 1000 10000 --repeat 3

Each size runs in its own subprocess (so its peak RSS is its own) and
prints one JSON line: the time to generate the team (`dcdc.layered_team(n)`,
the scenario and its deformation), the fit from the reference weights
(`dcdc.fit_plan`, the scenario's [fit] objective), the plan certificate
(`Plan.certify()`, default segments) and the peak RSS. The driver prints a
Markdown table for bench/RESULTS.md (medians over --repeat runs) and the
fitted exponent: the least-squares slope of log(time) against log(n).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import resource
import statistics
import subprocess
import sys
import time


def run_one(n: int) -> dict:
    import dcdc

    t = time.perf_counter()
    scenario = dcdc.layered_team(n)
    scenario.deformation()
    generate = time.perf_counter() - t
    rss_team = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t = time.perf_counter()
    plan = dcdc.fit_plan(scenario)
    fit_wall = time.perf_counter() - t
    rss_fit = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t = time.perf_counter()
    cert = plan.certify()
    certify_wall = time.perf_counter() - t
    r = plan.report
    return {
        "n": n, "generate_s": generate, "fit_s": fit_wall, "fit_core_s": r["seconds"],
        "iterations": r["iterations"], "converged": r["converged"], "paper_loss": r["paper_loss"],
        "certify_s": certify_wall, "certify_core_s": cert["seconds"],
        "candidate_pairs": cert["candidate_pairs"], "segments": cert["segments"],
        "clearance_m": cert["clearance_lower_bound_m"], "sampled_min_m": cert["sampled_min_m"],
        "worst_pair": list(cert["worst_pair"]), "safe": cert["safe"],
        "rss_team_mb": rss_team, "rss_fit_mb": rss_fit,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def measure(n: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", str(n)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def slope(ns: list[int], ts: list[float]) -> float:
    """Least-squares slope of log t against log n."""
    x = [math.log(v) for v in ns]
    y = [math.log(v) for v in ts]
    mx, my = statistics.fmean(x), statistics.fmean(y)
    return sum((a - mx) * (b - my) for a, b in zip(x, y)) / sum((a - mx) ** 2 for a in x)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--one", type=int, metavar="N")
    parser.add_argument("--sizes", type=int, nargs="*", default=[1000, 10000, 20000, 50000, 100000])
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one)))
        return

    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''}, "
          f"python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}", flush=True)
    rows = []
    for n in args.sizes:
        runs = [measure(n) for _ in range(args.repeat)]
        rows.append(runs)
        print(json.dumps(runs), file=sys.stderr, flush=True)

    def med(runs, key):
        return statistics.median(r[key] for r in runs)

    print("\n| agents | generate (s) | fit (s) | iterations | certify (s) | fit + certify (s) "
          "| candidate pair-segments | clearance lower bound (m) | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for runs in rows:
        print(f"| {runs[0]['n']:,} | {med(runs, 'generate_s'):.3g} | {med(runs, 'fit_s'):.4g} | "
              f"{int(med(runs, 'iterations'))} | {med(runs, 'certify_s'):.4g} | "
              f"{med(runs, 'fit_s') + med(runs, 'certify_s'):.4g} | "
              f"{int(med(runs, 'candidate_pairs')):,} | {runs[0]['clearance_m']:.4f} | "
              f"{med(runs, 'peak_rss_mb'):.0f} |")
    ns = [runs[0]["n"] for runs in rows]
    if len(ns) >= 2:
        big = [k for k, n in enumerate(ns) if n >= 10000]
        for key, name in (("generate_s", "generate"), ("fit_s", "fit"), ("certify_s", "certify"),
                          ("peak_rss_mb", "peak RSS")):
            ts = [med(runs, key) for runs in rows]
            line = f"exponent ({name}, time ~ n^k): k = {slope(ns, ts):.2f} over all sizes"
            if len(big) >= 2 and len(big) < len(ns):
                line += f", {slope([ns[k] for k in big], [ts[k] for k in big]):.2f} from 10k"
            print(line)


if __name__ == "__main__":
    main()
