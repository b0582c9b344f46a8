"""Benchmark: what the vehicle-limit penalty costs the fit.

    python bench/feasibility_bench.py [--scenario examples/reshape-px4.toml]
                                      [--weights 0 10 100 1000] [--repeat 3]

The scenario's fit with `[fit] feasibility_weight` set to each of
`--weights` (0: the fit without the penalty), `--repeat` times each, in
alternation: the fit's wall time and iterations (medians), how it ended,
its targets' and paper-loss terms (the fit's loss without the penalty),
the peak tilt and thrust on the scenario's profile (dcdc.feasibility, 20
samples a second) and whether it is within the limits, and the plan
certificate's guaranteed clearance. Every fit starts from the reference
weights.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import dcdc
from dcdc.feasibility import feasibility, with_penalty

HERE = Path(__file__).resolve().parent


def run(scenario, weight: float) -> dict:
    sc = with_penalty(scenario, weight) if weight > 0 else scenario
    start = time.perf_counter()
    plan = dcdc.fit_plan(sc)
    seconds = time.perf_counter() - start
    r = plan.report
    f = feasibility(plan)
    cert = plan.certify()
    return {"seconds": seconds, "iterations": r["iterations"], "termination": r["termination"],
            "targets": r["terms"].get("targets", {}).get("after", 0.0),
            "paper_loss": r["paper_loss"], "penalty": r["terms"].get("feasibility", {}).get("after", 0.0),
            "tilt": f["peak"]["tilt_deg"]["value"], "tilt_agent": f["peak"]["tilt_deg"]["agent"],
            "thrust": f["peak"]["thrust_n"]["value"], "feasible": f["feasible"],
            "clearance": cert["clearance_lower_bound_m"], "safe": cert["safe"],
            "residuals": r["num_residuals"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(HERE.parent / "examples" / "reshape-px4.toml"))
    ap.add_argument("--weights", type=float, nargs="+", default=[0.0, 10.0, 100.0, 1000.0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    scenario = dcdc.load_scenario(args.scenario)
    results: dict[float, list[dict]] = {w: [] for w in args.weights}
    for _ in range(args.repeat):
        for w in args.weights:
            results[w].append(run(scenario, w))
    print(f"{scenario.name}: {scenario.team.size} agents, {scenario.control_points} control points, "
          f"profile {scenario.profile().name}; medians of {args.repeat}")
    print("| feasibility_weight | fit time | iterations | ends | residuals | targets term | "
          "paper loss (m^2) | penalty term | peak tilt | peak thrust | within limits | "
          "certified clearance |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for w, rows in results.items():
        med = {k: statistics.median(r[k] for r in rows) for k in ("seconds", "iterations")}
        last = rows[-1]  # the fit is deterministic: every other figure is the same in each run
        ends = "/".join(sorted({r["termination"] for r in rows}))
        print(f"| {w:g} | {med['seconds']:.2f} s | {med['iterations']:.0f} | {ends} | {last['residuals']} | "
              f"{last['targets']:.3g} | {last['paper_loss']:.2e} | {last['penalty']:.3g} | "
              f"{last['tilt']:.2f} deg (agent {last['tilt_agent']}) | {last['thrust']:.2f} N | "
              f"{'yes' if last['feasible'] else 'no'} | {last['clearance']:.3f} m "
              f"({'safe' if last['safe'] else 'NOT safe'}) |")


if __name__ == "__main__":
    main()
