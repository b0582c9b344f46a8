"""Benchmark: the closed-loop team simulation (dcdc simulate's C++ loop).

    python bench/sim_bench.py [--sizes 16 1000] [--duration 60] [--repeat 5]
    python bench/sim_bench.py --threads 1 2      # the same runs on each thread count

Each team flies its plan (paper: the Ceres fit from random weights, seed 1;
generated teams: their reference weights, a rigid translation along the
path) for --duration simulated seconds at 1 kHz with RK4, under IOFL and
SE(3), and on the vehicle profiles px4 and ardupilot (--controllers px4
ardupilot: their bodies with drag and motor lag, under their autopilots'
cascades). The minimum-distance check runs every step; records are taken at
1 Hz (recording is memory traffic, not simulation). The loop's own
wall-clock time (SimulationResult.summary["seconds"]) is reported as the
median of --repeat runs, with vehicle-steps per second from that median.
With --threads, every repeat runs each thread count in turn (so the
machine's load falls alike on each), and the table gains the speed-up of
the last count over the first, Amdahl's serial fraction f = (p/S - 1) /
(p - 1) from it, and whether the results were identical.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics

import dcdc
import dcdc.profiles
import dcdc.threads


# The px4 profile's estimator error as measured from tests/data/px4-sih
# (dcdc.calibration.estimator_error; docs/simulator.md, "Estimator error").
ESTIMATOR_ERROR = {"EST_VEL_NOISE_XY": 0.184, "EST_VEL_NOISE_Z": 0.141, "EST_VEL_TAU": 3.25}


def team_plan(n: int) -> dcdc.Plan:
    """The paper plan (16) or a generated team of n on its reference weights."""
    if n == 16:
        return dcdc.fit_plan(dcdc.load_scenario("paper"), start="random", seed=1)
    scenario = dcdc.layered_team(n)
    return dcdc.Plan(scenario, scenario.deformation().reference_parameters())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="*", default=[16, 1000])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--controllers", nargs="*", default=["iofl", "se3"])
    parser.add_argument("--estimator-error", action="store_true",
                        help="px4: with the estimator error measured from the reference logs "
                             "(EST_VEL_NOISE_XY 0.184, EST_VEL_NOISE_Z 0.141 m/s, EST_VEL_TAU 3.25 s)")
    parser.add_argument("--threads", type=int, nargs="*", default=None,
                        help="thread counts to compare (default: the core's default only)")
    args = parser.parse_args()
    if args.threads:
        return compare_threads(args)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    print("| agents | controller | simulated s | vehicle-steps | loop time (s, median) | "
          "min / max (s) | M vehicle-steps/s | max tracking error (m) |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        plan = team_plan(n)
        for controller in args.controllers:
            times, summary = [], None
            for _ in range(args.repeat):
                profile = {"profile": controller} if controller in ("px4", "ardupilot") else {}
                if controller == "px4" and args.estimator_error:
                    profile = {"profile": dcdc.profiles.profile("px4", ESTIMATOR_ERROR)}
                result = dcdc.simulate(plan, controller=controller, duration_s=args.duration,
                                       record_rate_hz=1.0, **profile)
                summary = result.summary
                times.append(summary["seconds"])
            median = statistics.median(times)
            print(f"| {n} | {controller} | {summary['duration_s']:g} | {summary['vehicle_steps']} | "
                  f"{median:.3f} | {min(times):.3f} / {max(times):.3f} | "
                  f"{summary['vehicle_steps'] / median / 1e6:.2f} | "
                  f"{summary['max_tracking_error_m']:.2e} |", flush=True)


def compare_threads(args) -> None:
    counts = args.threads
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, load average {os.getloadavg()[0]:.1f} at the start")
    head = " | ".join(f"{t} thread{'s' if t > 1 else ''}: s (M steps/s)" for t in counts)
    print(f"| agents | controller | vehicle-steps | {head} | speed-up | serial fraction | identical |")
    print("|---|---|---|" + "---|" * len(counts) + "---|---|---|")
    for n in args.sizes:
        plan = team_plan(n)
        for controller in args.controllers:
            profile = {"profile": controller} if controller in ("px4", "ardupilot") else {}
            times = {t: [] for t in counts}
            finals = {}
            steps = 0
            for _ in range(args.repeat):
                for t in counts:
                    dcdc.threads.set_threads(t)
                    result = dcdc.simulate(plan, controller=controller, duration_s=args.duration,
                                           record_rate_hz=1.0, **profile)
                    times[t].append(result.summary["seconds"])
                    steps = result.summary["vehicle_steps"]
                    finals[t] = result.position[-1].tobytes() + result.agent_max_tracking_error_m.tobytes()
            medians = {t: statistics.median(times[t]) for t in counts}
            cells = " | ".join(f"{medians[t]:.3f} ({steps / medians[t] / 1e6:.2f})" for t in counts)
            first, last = counts[0], counts[-1]
            speedup = medians[first] / medians[last]
            p = last / first
            serial = (p / speedup - 1) / (p - 1) if p > 1 else float("nan")
            same = len(set(finals.values())) == 1
            print(f"| {n} | {controller} | {steps} | {cells} | {speedup:.2f}x | {serial:.2f} | "
                  f"{'yes' if same else 'NO'} |", flush=True)


if __name__ == "__main__":
    main()
