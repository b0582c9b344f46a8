"""Benchmark: the closed-loop team simulation (dcdc simulate's C++ loop).

    python bench/sim_bench.py [--sizes 16 1000] [--duration 60] [--repeat 5]

Each team flies its plan (paper: the Ceres fit from random weights, seed 1;
generated teams: their reference weights, a rigid translation along the
path) for --duration simulated seconds at 1 kHz with RK4, under IOFL and
SE(3), and on the vehicle profiles px4 and ardupilot (--controllers px4
ardupilot: their bodies with drag and motor lag, under their autopilots'
cascades). The minimum-distance check runs every step; records are taken at
1 Hz (recording is memory traffic, not simulation). The loop's own
wall-clock time (SimulationResult.summary["seconds"]) is reported as the
median of --repeat runs, with vehicle-steps per second from that median.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics

import dcdc
import dcdc.profiles


# The px4 profile's estimator error as measured from tests/data/px4-sih
# (dcdc.calibration.estimator_error; docs/simulator.md, "Estimator error").
ESTIMATOR_ERROR = {"EST_VEL_NOISE_XY": 0.184, "EST_VEL_NOISE_Z": 0.141, "EST_VEL_TAU": 3.25}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="*", default=[16, 1000])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--controllers", nargs="*", default=["iofl", "se3"])
    parser.add_argument("--estimator-error", action="store_true",
                        help="px4: with the estimator error measured from the reference logs "
                             "(EST_VEL_NOISE_XY 0.184, EST_VEL_NOISE_Z 0.141 m/s, EST_VEL_TAU 3.25 s)")
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    print("| agents | controller | simulated s | vehicle-steps | loop time (s, median) | "
          "min / max (s) | M vehicle-steps/s | max tracking error (m) |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        if n == 16:
            plan = dcdc.fit_plan(dcdc.load_scenario("paper"), start="random", seed=1)
        else:
            scenario = dcdc.layered_team(n)
            plan = dcdc.Plan(scenario, scenario.deformation().reference_parameters())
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


if __name__ == "__main__":
    main()
