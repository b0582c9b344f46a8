"""Benchmark: the prediction's setpoint loop in C++ (VehicleBank.track)
against the same ticks from Python (set_setpoints + step per tick, as
dcdc.predict flew them before).

    python bench/track_bench.py [--draws 32] [--retime 2.9] [--repeat 3] [--threads 2]

The paper plan (the Ceres fit from random weights, seed 1), retimed, on the
px4 profile: --draws copies of the 16-vehicle team in one bank, at rest at
the plan's start, flown over the plan's 50 Hz ticks, each tick's error
measured. Every repetition runs both loops back to back on fresh banks.
Prints the median wall time of each, vehicle-steps per second, the ratio,
and whether the two gave the same bits (every vehicle's position at the end
and its largest error).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

import dcdc
import dcdc.profiles
import dcdc.retime
import dcdc.threads

DT = 0.02
CHUNK = 500


def _bank(profile, start: np.ndarray, copies: int):
    n = len(start)
    bank = dcdc._core.VehicleBank(n * copies, rate_hz=500.0, ground_z=None, **profile.bank_kwargs())
    bank.set_positions(np.tile(start, (copies, 1)))
    bank.set_armed(np.ones(n * copies, dtype=bool))
    zeros = np.zeros((n * copies, 3))
    bank.set_setpoints(np.tile(start, (copies, 1)), zeros, zeros, np.zeros(n * copies))
    bank.step(1.0)
    return bank


def per_tick(bank, setpoints, copies: int) -> tuple[np.ndarray, int]:
    """The Python loop: each tick's error read back, then its setpoint and one step."""
    worst = np.zeros(bank.n)
    steps = 0
    for pos, vel, acc in setpoints:
        for j in range(len(pos)):
            err = np.abs(bank.state()["position"] - np.tile(pos[j], (copies, 1))).max(axis=1)
            np.maximum(worst, err, out=worst)
            bank.set_setpoints(np.tile(pos[j], (copies, 1)), np.tile(vel[j], (copies, 1)),
                               np.tile(acc[j], (copies, 1)), np.zeros(bank.n))
            steps += bank.step(DT)
    return worst, steps


def in_core(bank, setpoints, copies: int) -> tuple[np.ndarray, int]:
    """VehicleBank.track: a chunk of ticks per call."""
    worst = np.zeros(bank.n)
    steps = 0
    for pos, vel, acc in setpoints:
        out = bank.track(pos, vel, acc, DT, np.ones(len(pos), dtype=bool))
        np.maximum(worst, out["max_error_m"], out=worst)
        steps += out["steps"]
    return worst, steps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--draws", type=int, default=32)
    parser.add_argument("--retime", type=float, default=2.9)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    dcdc.threads.set_threads(args.threads)
    plan = dcdc.retime.retime(dcdc.fit_plan(dcdc.load_scenario("paper"), start="random", seed=1), args.retime)
    profile = dcdc.profiles.profile("px4")
    ticks = plan.t0 + np.arange(int((plan.tf - plan.t0) / DT) + 1) * DT
    setpoints = [(plan.positions(t), plan.derivative(t, 1), plan.derivative(t, 2))
                 for t in (ticks[c:c + CHUNK] for c in range(0, ticks.size, CHUNK))]
    start = plan.positions([plan.t0])[0]
    n = len(start) * args.draws
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"{time.strftime('%Y-%m-%d %H:%M')}; {n} vehicles, {ticks.size} ticks, {args.threads} threads")
    times: dict[str, list[float]] = {"python": [], "track": []}
    same = True
    for _ in range(args.repeat):
        results = {}
        for name, loop in (("python", per_tick), ("track", in_core)):
            bank = _bank(profile, start, args.draws)
            t = time.perf_counter()
            worst, steps = loop(bank, setpoints, args.draws)
            times[name].append(time.perf_counter() - t)
            results[name] = (worst, bank.state()["position"], steps)
        same &= all(np.array_equal(a, b) for a, b in zip(results["python"][:2], results["track"][:2]))
    for name, values in times.items():
        m = statistics.median(values)
        print(f"{name:7s} median {m:7.2f} s  ({steps * n / m / 1e6:.2f} M vehicle-steps/s)  runs "
              + ", ".join(f"{v:.2f}" for v in values))
    print(f"ratio python / track: {statistics.median(times['python']) / statistics.median(times['track']):.2f}x; "
          f"same bits: {same}")


if __name__ == "__main__":
    main()
