"""The paper flight on each harness clock: `dcdc fly` (dcdc-sitl with the
real vehicle bank + dcdc-mavlink, two processes on loopback) at --speed 1,
--speed 10 and in lockstep, and lockstep again with both cores kept busy by
other processes.

    python bench/clock_bench.py [--speeds 1 10 lockstep] [--busy]

Prints one JSON line per flight: the clock, wall seconds, mission seconds,
the bridge's tracking error and minimum distance, setpoints sent, the
vehicles' clock rate the bridge measured, and whether the flight was ok.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import dcdc
from dcdc.run import fly


def one(plan_path: Path, folder: Path, speed, busy: bool) -> dict:
    hogs = []
    if busy:
        hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                for _ in range(os.cpu_count() or 2)]
    try:
        t0 = time.monotonic()
        s = fly(plan_path, folder / "flight.npz", folder / "flight.json", echo=None, speed=speed)
        wall = time.monotonic() - t0
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    return {"clock": "lockstep" if speed is None else f"speed {speed:g}", "busy": busy,
            "wall_s": round(wall, 1), "mission_s": s["seconds"],
            "max_tracking_error_m": s["max_tracking_error_m"],
            "min_distance_m": s["min_distance_m"], "setpoints_sent": s["setpoints_sent"],
            "vehicle_rate": s["clock"]["vehicle_rate"], "ok": s["ok"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--speeds", nargs="+", default=["1", "10", "lockstep"])
    p.add_argument("--busy", action="store_true", help="also lockstep with both cores busy")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        plan = dcdc.fit_plan(dcdc.load_scenario("paper"))
        plan.save(folder / "paper.npz")
        runs = [(None if k == "lockstep" else float(k), False) for k in args.speeds]
        if args.busy:
            runs.append((None, True))
        for speed, busy in runs:
            print(json.dumps(one(folder / "paper.npz", folder, speed, busy)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
