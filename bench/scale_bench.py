"""Benchmark: plan and certify generated teams up to 100,000 agents.

    python bench/scale_bench.py                          # 1k, 10k, 20k, 50k, 100k
    python bench/scale_bench.py --sizes 1000 10000 --repeat 3
    python bench/scale_bench.py --sizes 10000 --threads 1 2 --no-fit

Each size runs in its own subprocess (so its peak RSS is its own) and
prints one JSON line: the time to generate the team (`dcdc.layered_team(n)`,
the scenario and its deformation), the fit from the reference weights
(`dcdc.fit_plan`, the scenario's [fit] objective), the plan certificate
(`Plan.certify()`, default segments) and the peak RSS. The driver prints a
Markdown table for bench/RESULTS.md (medians over --repeat runs) and the
fitted exponent: the least-squares slope of log(time) against log(n).
With --threads, each repetition runs once per thread count (DCDC_THREADS in
the subprocess), back to back, and a line per size gives the certificate's
medians, speed-up and Amdahl's serial fraction (bench/thread_ratio.py);
--no-fit certifies the reference weights instead of fitting.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

from thread_ratio import add_threads, load, speedup


def run_one(n: int, fit: bool = True) -> dict:
    import dcdc

    t = time.perf_counter()
    scenario = dcdc.layered_team(n)
    scenario.deformation()
    generate = time.perf_counter() - t
    rss_team = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t = time.perf_counter()
    if fit:
        plan = dcdc.fit_plan(scenario)
    else:
        plan = dcdc.Plan(scenario, scenario.deformation().reference_parameters())
    fit_wall = time.perf_counter() - t
    rss_fit = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t = time.perf_counter()
    cert = plan.certify()
    certify_wall = time.perf_counter() - t
    r = plan.report if fit else {"seconds": 0.0, "iterations": 0, "converged": None, "paper_loss": None}
    return {
        "n": n, "threads": dcdc.threads.threads(), "generate_s": generate, "fit_s": fit_wall,
        "fit_core_s": r["seconds"],
        "iterations": r["iterations"], "converged": r["converged"], "paper_loss": r["paper_loss"],
        "certify_s": certify_wall, "certify_core_s": cert["seconds"],
        "candidate_pairs": cert["candidate_pairs"], "segments": cert["segments"],
        "clearance_m": cert["clearance_lower_bound_m"], "sampled_min_m": cert["sampled_min_m"],
        "worst_pair": list(cert["worst_pair"]), "safe": cert["safe"],
        "rss_team_mb": rss_team, "rss_fit_mb": rss_fit,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def measure(n: int, threads: int | None = None, fit: bool = True) -> dict:
    env = dict(os.environ)
    if threads is not None:
        env["DCDC_THREADS"] = str(threads)
    out = subprocess.run([sys.executable, __file__, "--one", str(n)] + ([] if fit else ["--no-fit"]),
                         capture_output=True, text=True, check=True, env=env)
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
    parser.add_argument("--no-fit", action="store_true", help="certify the reference weights, no fit")
    add_threads(parser)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one, fit=not args.no_fit)))
        return

    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''}, "
          f"python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}", flush=True)
    print(load(), flush=True)
    rows = []
    for n in args.sizes:
        by_count: dict = {}
        for _ in range(args.repeat):
            for threads in args.threads or [None]:
                by_count.setdefault(threads, []).append(measure(n, threads, fit=not args.no_fit))
        runs = next(iter(by_count.values()))
        rows.append(runs)
        print(json.dumps(by_count), file=sys.stderr, flush=True)
        if args.threads:
            keys = ("clearance_m", "sampled_min_m", "worst_pair", "candidate_pairs", "safe")
            same = all({k: r[k] for k in keys} == {k: runs[0][k] for k in keys}
                       for rs in by_count.values() for r in rs)
            print(f"  {n:,} agents, certify: "
                  f"{speedup({t: [r['certify_core_s'] for r in rs] for t, rs in by_count.items()})}; "
                  f"fit: {speedup({t: [r['fit_s'] for r in rs] for t, rs in by_count.items()})}; "
                  f"same certificate: {same}", flush=True)
    print(load(), flush=True)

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
