"""Benchmark: building and certifying whole missions (docs/mission.md).

    python bench/mission_bench.py                       # paper (grid:3) and grid1000 (grid:2.5)
    python bench/mission_bench.py --plan g.npz --homes grid:2.5
    python bench/mission_bench.py --agents 2000 --threads 1 2   # the certificates, 1 against 2 threads

The targets: the paper plan with grid:3 homes certified over the whole
mission; examples/grid1000.toml's plan with grid:2.5 homes built and
certified in under 60 s. Plans are fitted first (not timed: `dcdc plan`'s
work), or read with --plan. Each mission is built `--repeat` times (the
staggering's own certificates included) and certified once more alone; the
medians are reported, wall clock and this process's CPU time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import dcdc
import dcdc.generate
from dcdc.jsonsafe import jsonable
from dcdc.mission import build_mission, certify_mission
from dcdc.mission.stop import certify_stops

from thread_ratio import add_threads, cpu_line, interleaved, load, speedup

ROOT = Path(__file__).resolve().parent.parent


def measure(label: str, plan, homes: str, repeat: int) -> None:
    builds, cpus, mission = [], [], None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        mission = build_mission(plan, homes)
        builds.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    wall, cpu = time.perf_counter(), time.process_time()
    cert = certify_mission(mission)
    certify_wall, certify_cpu = time.perf_counter() - wall, time.process_time() - cpu
    worst = f"{cert['worst_pair'][0]} and {cert['worst_pair'][1]}" if cert["worst_pair"] else "-"
    segments = sum(p["segments"] for p in cert["phases"] if p["phase"] != "plan")
    print(f"| {label} | {mission.n} | {homes} | {mission.duration_s:.1f} | "
          f"{int(mission.takeoff_layers.max()) + 1}/{int(mission.landing_layers.max()) + 1} | "
          f"{segments} | {statistics.median(builds):.2f} ({statistics.median(cpus):.2f}) | "
          f"{certify_wall:.2f} ({certify_cpu:.2f}) | {cert['clearance_lower_bound_m']:.4f} | "
          f"{cert['sampled_min_m']:.4f} | {worst} in {cert['worst_phase']} | {cert['safe']} |",
          flush=True)
    wall, cpu = time.perf_counter(), time.process_time()
    stops = certify_stops(mission)
    stop_wall, stop_cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"{label}: stop certificate (every stop instant, and the landing from it) "
          f"{'certified' if stops['certified'] else 'NOT CERTIFIED'}, T = {stops['duration_s']:.2f} s, "
          f"in {stop_wall:.2f} s ({stop_cpu:.2f} s CPU); build (with its certificate) + stop "
          f"certificate {statistics.median(builds) + stop_wall:.1f} s", flush=True)
    for p in cert["phases"]:
        print(f"|   {p['phase']} | | | {p['duration_s']:.2f} | | {p['segments']} | | | "
              f"{p['clearance_lower_bound_m']:.4f} | {p['sampled_min_m']:.4f} | "
              f"{p['candidate_pairs']} candidates | {p['safe']} |")


def untimed(value):
    """The answer without its own timings ("seconds" at any depth)."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def compare_threads(agents: int, homes: str, counts: list[int], repeat: int) -> None:
    scenario = dcdc.generate.layered_team(agents, spacing_m=4, beta=(0.47, 0.53))
    plan = dcdc.Plan(scenario, scenario.deformation().reference_parameters())
    wall = time.perf_counter()
    mission = build_mission(plan, homes)
    print(f"{agents} agents, homes {homes}: mission of {mission.duration_s:.1f} s built in "
          f"{time.perf_counter() - wall:.1f} s; {load()}")
    for name, certify in (("certify_mission", certify_mission), ("certify_stops", certify_stops)):
        answers = {}

        def measure(n, certify=certify, answers=answers):
            started = time.perf_counter()
            answer = certify(mission)
            answers.setdefault(n, json.dumps(untimed(jsonable(answer)), sort_keys=True))
            return time.perf_counter() - started

        times = interleaved(counts, repeat, measure)
        same = len(set(answers.values())) == 1
        print(f"{name}: {speedup(times)}; {cpu_line()}; identical: {'yes' if same else 'NO'}", flush=True)
    print(load())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--plan", default=None, help="a plan file (default: the two targets)")
    parser.add_argument("--homes", default="grid:2.5")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--agents", type=int, default=None,
                        help="a generated team of this size, its certificates on each --threads count")
    add_threads(parser)
    args = parser.parse_args()
    if args.agents:
        return compare_threads(args.agents, args.homes, args.threads or [1, 2], args.repeat)
    print("| plan | agents | homes | mission (s) | layers in/out | segments off the plan | "
          "build + certify, s (CPU s), median | certify alone, s (CPU s) | lower bound (m) | "
          "sampled min (m) | closest | safe |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    if args.plan:
        measure(args.plan, dcdc.load_plan(args.plan), args.homes, args.repeat)
        return
    measure("paper", dcdc.fit_plan(dcdc.load_scenario("paper")), "grid:3", args.repeat)
    scenario = dcdc.load_scenario(ROOT / "examples" / "grid1000.toml")
    measure("grid1000", dcdc.fit_plan(scenario), "grid:2.5", args.repeat)


if __name__ == "__main__":
    main()
