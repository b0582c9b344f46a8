"""Benchmark: robustness campaigns on a dask.distributed LocalCluster.

    python bench/campaign_bench.py [--teams paper grid1000] [--workers 1 2]
                                   [--paper-runs 40] [--big-runs 4] [--repeat 3]
                                   [--thousand]

For each team and each LocalCluster size, a campaign in the default
disturbances (the default wind, 3 m/s from a heading drawn per run with
1.5 m/s gusts; dcdc.campaign.Disturbances()) on a fresh cluster, into a
fresh folder: runs per second while flying (the cluster's start excluded:
``campaign.json`` timing), the call's whole wall time beside it, median of
--repeat campaigns. Scaling efficiency = runs/s with W workers / (W x runs/s
with 1). Teams: "paper" (the paper scenario fitted as dcdc run fits it: random
start, seed 1, repaired) and "grid1000" (examples/grid1000.toml, 1,000
agents, its reference weights: a rigid translation along the paper's
ellipse, as bench/sim_bench.py flies it). --thousand also times the target
of the campaign issue: 1,000 paper flights in the default wind on the
default cluster (one worker per core), the whole `run_campaign` call.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import dcdc
from dcdc import campaign


def team(name: str) -> dcdc.Plan:
    if name == "paper":
        return dcdc.fit_plan(dcdc.load_scenario("paper"), start="random", seed=1, certify="repair")
    root = Path(__file__).resolve().parent.parent
    scenario = dcdc.load_scenario(root / "examples" / f"{name}.toml")
    return dcdc.Plan(scenario, scenario.deformation().reference_parameters())


def one(plan: dcdc.Plan, runs: int, workers: int | None) -> tuple[dict, float, float]:
    """A campaign: its aggregates, the call's wall time (s) and the mean
    C++ loop time of its runs (s, the records' own clock)."""
    with tempfile.TemporaryDirectory() as folder:
        start = time.monotonic()
        result = campaign.run_campaign(plan, Path(folder) / "c", runs, campaign.CampaignSpec(),
                                       workers=workers)
        wall = time.monotonic() - start
        loop = statistics.mean(r["seconds"] for r in campaign.read_runs(Path(folder) / "c" / campaign.RUNS_FILE).values())
        return result, wall, loop


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--teams", nargs="*", default=["paper", "grid1000"])
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--paper-runs", type=int, default=40)
    parser.add_argument("--big-runs", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--thousand", action="store_true")
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; load average {os.getloadavg()[0]:.2f} at the start")
    print("| team | agents | workers | runs | batch | runs/s (median) | min / max | whole call (s, median) "
          "| scaling efficiency | loop s per run (mean) | p(delta exceeded) | p(separation broken) "
          "| load average after |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.teams:
        plan = team(name)
        runs = args.paper_runs if len(plan.agent_ids) <= 100 else args.big_runs
        repeat = args.repeat if len(plan.agent_ids) <= 100 else 1
        base = None
        for workers in args.workers:
            rates, walls, loops, result = [], [], [], None
            for _ in range(repeat):
                result, wall, loop = one(plan, runs, workers)
                rates.append(result["timing"]["runs_per_second"])
                walls.append(wall)
                loops.append(loop)
            rate = statistics.median(rates)
            base = rate if workers == 1 else base
            efficiency = f"{rate / (workers * base):.2f}" if base else "-"
            print(f"| {name} | {len(plan.agent_ids)} | {workers} | {runs} | {result['timing']['batch']} | "
                  f"{rate:.3f} | {min(rates):.3f} / {max(rates):.3f} | {statistics.median(walls):.1f} | "
                  f"{efficiency} | {statistics.median(loops):.3f} | {result['p_delta_exceeded']:.3f} | {result['p_separation_broken']:.3f} | "
                  f"{os.getloadavg()[0]:.2f} |", flush=True)
    if args.thousand:
        plan = team("paper")
        result, wall, _ = one(plan, 1000, None)
        t = result["timing"]
        print(f"\n1,000 paper flights in the default wind on {t['scheduler']}: {wall:.1f} s for the whole "
              f"call ({t['cluster_start_s']:.1f} s cluster start, {t['runs_per_second']:.2f} runs/s while "
              f"flying, {t['batch']} runs per task); p(delta exceeded) = {result['p_delta_exceeded']:.4f} "
              f"{result['p_delta_exceeded_ci']}, p(separation broken) = {result['p_separation_broken']:.4f} "
              f"{result['p_separation_broken_ci']}; max tracking error median "
              f"{result['max_tracking_error_m']['quantiles']['0.5']:.3f} m, min distance "
              f"{result['min_distance_m']['quantiles']['0']:.3f} m", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
