"""Benchmark: the prediction's draws (dcdc.predict.predict_bound) on 1 and 2
threads of the core.

    python bench/predict_bench.py [--draws 64] [--repeat 3] [--threads 1 2]
    python bench/predict_bench.py --retime 2.9    # the plan retimed as --retime auto picks

The paper plan (the Ceres fit from random weights, seed 1) on the px4
profile (its estimator error drawn per vehicle and flight), --draws flights
of the 16-vehicle team in banks of 32 teams (512 vehicles a bank), flown
as `dcdc run` flies them: one Python thread, each bank stepping its
vehicles on the core's threads. Every repetition runs each thread count in
turn, back to back. Prints the median wall time per count, vehicle-steps
per second, the speed-up, Amdahl's serial fraction f = (p/S - 1)/(p - 1)
and whether the bounds (every flight's maximum) were identical.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import dcdc
import dcdc.predict
import dcdc.profiles
import dcdc.retime
import dcdc.threads


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--draws", type=int, default=64)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--retime", type=float, default=1.0, help="retime the plan by this factor first")
    args = parser.parse_args()
    plan = dcdc.fit_plan(dcdc.load_scenario("paper"), start="random", seed=1)
    if args.retime != 1.0:
        plan = dcdc.retime.retime(plan, args.retime)
    vehicle = dcdc.profiles.profile("px4")
    options = dcdc.predict.BoundOptions(draws=args.draws, quantile=0.5, confidence=0.5)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at the start; {args.draws} draws, retime x{args.retime:g}")
    times = {t: [] for t in args.threads}
    maxima = {}
    steps = 0
    for _ in range(args.repeat):
        for t in args.threads:
            dcdc.threads.set_threads(t)
            start = time.perf_counter()
            record = dcdc.predict.predict_bound(plan, vehicle, options)
            times[t].append(time.perf_counter() - start)
            maxima[t] = (tuple(record["draw_max_m"]), record["predicted_m"])
            steps = record.get("vehicle_steps", 0)
    medians = {t: statistics.median(times[t]) for t in args.threads}
    first, last = args.threads[0], args.threads[-1]
    speedup = medians[first] / medians[last]
    p = last / first
    serial = (p / speedup - 1) / (p - 1) if p > 1 else float("nan")
    cells = " | ".join(f"{medians[t]:.1f}" + (f" ({steps / medians[t] / 1e6:.2f} M/s)" if steps else "")
                       for t in args.threads)
    print("| draws | " + " | ".join(f"{t} thread{'s' if t > 1 else ''} (s)" for t in args.threads)
          + " | speed-up | serial fraction | identical |")
    print("|---|" + "---|" * len(args.threads) + "---|---|---|")
    print(f"| {args.draws} | {cells} | {speedup:.2f}x | {serial:.2f} | "
          f"{'yes' if len(set(maxima.values())) == 1 else 'NO'} |")


if __name__ == "__main__":
    main()
