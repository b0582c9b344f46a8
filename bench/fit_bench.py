"""Benchmark: the Ceres fit against the paper's method (projected SGD).

    python bench/fit_bench.py                 # paper scenario + N = 100, 1000
    python bench/fit_bench.py --sizes 100 1000 10000 --sgd-epochs 100

Every measurement runs in a fresh subprocess (so its peak RSS is its own)
and prints one JSON line; the driver prints a Markdown table for
bench/RESULTS.md. The paper scenario starts from random admissible weights
(several seeds, medians reported); generated teams start from their
reference weights, which do not zero the paper's loss there.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import subprocess
import sys
import time


def run_case(case: str, n: int, seed: int, epochs: int) -> dict:
    import dcdc

    scenario = dcdc.load_scenario("paper") if n == 16 else dcdc.layered_team(n)
    start = "random" if n == 16 else "reference"
    t = time.perf_counter()
    if case == "ceres":
        plan = dcdc.fit_plan(scenario, start=start, seed=seed)
    elif case == "ceres-paper-only":
        from dcdc.plan import fit_options

        options = fit_options(scenario)
        options.smoothness_weight = 0.0
        options.reference_weight = 0.0
        plan = dcdc.fit_plan(scenario, start=start, seed=seed, options=options)
    elif case in ("sgd-projection", "sgd-clamp"):
        plan = dcdc.fit_plan(scenario, method="sgd", start=start, seed=seed, epochs=epochs,
                             exact_projection=case == "sgd-projection")
    else:
        raise SystemExit(f"unknown case {case}")
    wall = time.perf_counter() - t
    r = plan.report
    return {
        "case": case, "n": n, "seed": seed, "epochs": epochs if case.startswith("sgd") else None,
        "fit_seconds": r["seconds"], "wall_seconds": wall, "iterations": r["iterations"],
        "converged": r["converged"], "paper_loss": r["paper_loss"],
        "terms": {k: v["after"] for k, v in r["terms"].items()},
        "max_constraint_violation": r["max_constraint_violation"],
        "linear_solver": r["linear_solver"], "num_parameters": r["num_parameters"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def measure(case: str, n: int, seed: int, epochs: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", case, str(n), str(seed), str(epochs)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--one", nargs=4, metavar=("CASE", "N", "SEED", "EPOCHS"))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="*", default=[100, 1000])
    parser.add_argument("--sgd-epochs", type=int, default=100,
                        help="epochs of the SGD baseline on generated teams")
    args = parser.parse_args()
    if args.one:
        case, n, seed, epochs = args.one
        print(json.dumps(run_case(case, int(n), int(seed), int(epochs))))
        return

    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''}, "
          f"python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}", flush=True)
    rows = []
    cases = ["ceres", "ceres-paper-only", "sgd-projection", "sgd-clamp"]
    for case in cases:
        results = [measure(case, 16, seed, 6000) for seed in range(1, args.seeds + 1)]
        rows.append(("paper (N=16)", case, results))
        print(f"  paper {case}: done", file=sys.stderr, flush=True)
    for n in args.sizes:
        for case in ("ceres", "sgd-projection"):
            results = [measure(case, n, 0, args.sgd_epochs)]
            rows.append((f"grid N={n}", case, results))
            print(f"  N={n} {case}: done", file=sys.stderr, flush=True)

    def med(results, key):
        return statistics.median(r[key] for r in results)

    print("\n| problem | method | epochs / iterations | fit time (s, median) | paper loss (median) "
          "| max constraint violation | peak RSS (MB) | converged |")
    print("|---|---|---|---|---|---|---|---|")
    for problem, case, results in rows:
        its = results[0]["epochs"] or int(med(results, "iterations"))
        conv = sum(r["converged"] for r in results)
        print(f"| {problem} | {case} | {its} | {med(results, 'fit_seconds'):.4g} | "
              f"{med(results, 'paper_loss'):.3g} | {max(r['max_constraint_violation'] for r in results):.1g} | "
              f"{med(results, 'peak_rss_mb'):.0f} | {conv}/{len(results)} |")
    # Ratios at equal or lower loss, per seed, on the paper scenario.
    by = {(p, c): res for p, c, res in rows}
    for baseline in ("sgd-projection", "sgd-clamp"):
        ratios = []
        for ours, theirs in zip(by[("paper (N=16)", "ceres")], by[("paper (N=16)", baseline)]):
            if ours["paper_loss"] <= theirs["paper_loss"]:
                ratios.append(theirs["fit_seconds"] / ours["fit_seconds"])
        if ratios:
            print(f"\npaper scenario, {baseline} (6000 epochs) time / ceres time at lower loss: "
                  f"median {statistics.median(ratios):.0f}x over {len(ratios)} seeds "
                  f"(min {min(ratios):.0f}x, max {max(ratios):.0f}x)")


if __name__ == "__main__":
    main()
