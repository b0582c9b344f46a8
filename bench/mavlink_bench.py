"""Harness capacity: N vehicles (dcdc-sitl, real vehicle bank) and a ground
station process streaming 50 Hz position setpoints to all of them while it
reads their telemetry, on loopback.

    python bench/mavlink_bench.py --vehicles 250 --seconds 20
    python bench/mavlink_bench.py --vehicles 1000 --per-link 250 --seconds 20

Prints one JSON object: the harness's real-time factor, simulated time slipped behind the wall clock,
setpoints received / sent, telemetry received / expected, the ground
station's setpoint period p50/p99 and worst, and CPU seconds per wall second
of each process.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from dcdc.mavlink import px4 as ap  # noqa: E402
from dcdc.mavlink.link import UdpLinks  # noqa: E402


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process and its descendants, from /proc (Linux)."""
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / tick
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                for child in f.read().split():
                    total += _cpu_seconds(int(child))
    except (OSError, IndexError, ValueError):
        pass
    return total


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--vehicles", type=int, default=250)
    p.add_argument("--per-link", type=int, default=250)
    p.add_argument("--rate", type=float, default=50.0, help="setpoint rate per vehicle, Hz")
    p.add_argument("--telemetry-rate", type=float, default=30.0)
    p.add_argument("--physics-rate", type=float, default=500.0)
    p.add_argument("--seconds", type=float, default=20.0, help="streaming time")
    p.add_argument("--port", type=int, default=24540)
    p.add_argument("--processes", type=int, default=1, help="dcdc-sitl --processes")
    p.add_argument("--external", action="store_true",
                   help="do not start dcdc-sitl: stream to vehicles already sending to --port "
                        "(e.g. a profiled harness, or PX4 SITL with --per-link 1 ports)")
    args = p.parse_args()
    n = args.vehicles
    beside = Path(sys.executable).parent / "dcdc-sitl"
    exe = str(beside) if beside.exists() else shutil.which("dcdc-sitl")
    link = UdpLinks("127.0.0.1", args.port, n, shared_port=True, per_link=args.per_link)
    link.open()
    total = args.seconds + 12.0
    harness = None if args.external else subprocess.Popen(
        [exe, "--vehicles", str(n), "--udp", f"127.0.0.1:{args.port}", "--shared-port",
         "--per-link", str(args.per_link), "--telemetry-rate", str(args.telemetry_rate),
         "--rate", str(args.physics_rate), "--duration", str(total), "--stats",
         "--processes", str(args.processes), "--settle", "0"],  # arms at once: capacity, not pre-arm
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if harness is not None:
        harness.stdout.readline()  # ready
    keys = link.expected(n)
    seen: set = set()
    local_counts = {k: 0 for k in keys}
    t_start = time.monotonic()

    def poll(timeout):
        for key, msg in link.poll(timeout):
            mid = msg.get_msgId()
            if mid == 0:
                seen.add(key)
            elif mid == 32 and key in local_counts:
                local_counts[key] += 1

    while len(seen) < n and time.monotonic() - t_start < 10:
        poll(0.05)
    connect_s = time.monotonic() - t_start
    mav = link.mav
    for _ in range(3):
        for k in keys:
            link.send(k, mav.command_long_encode(k[1], 1, ap.CMD_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        poll(0.1)
    period = 1.0 / args.rate
    ticks: list[float] = []
    sent = 0
    cpu0 = time.process_time()
    harness_cpu0 = _cpu_seconds(harness.pid) if harness is not None else 0.0
    for k in local_counts:
        local_counts[k] = 0
    t0 = time.monotonic()
    next_tick = t0
    switched = False
    while True:
        now = time.monotonic()
        if now - t0 >= args.seconds:
            break
        if now >= next_tick:
            ticks.append(now)
            next_tick += period
            ms = int((now - t0) * 1000)
            for k in keys:
                link.send(k, mav.set_position_target_local_ned_encode(
                    ms, k[1], 1, 1, ap.MASK_POSITION, 0.0, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0))
            sent += n
            if not switched and now - t0 > 1.5:
                switched = True
                for k in keys:
                    link.send(k, mav.command_long_encode(k[1], 1, ap.CMD_DO_SET_MODE, 0, 1,
                                                         ap.PX4_OFFBOARD, 0, 0, 0, 0, 0))
        poll(max(0.0, next_tick - time.monotonic()))
    wall = time.monotonic() - t0
    gcs_cpu = (time.process_time() - cpu0) / wall
    harness_stream_cpu = ((_cpu_seconds(harness.pid) - harness_cpu0) / wall
                          if harness is not None else None)
    link.close()
    if harness is not None:
        _, status, usage = os.wait4(harness.pid, 0)
        stderr = harness.stderr.read()
        lines = [line for line in stderr.splitlines() if line.startswith("{")]
        if not lines:
            print(stderr[-3000:], file=sys.stderr)
        stats = json.loads(lines[-1])
        problems = [line for line in stderr.splitlines() if not line.startswith("{")]
        if problems:
            print("\n".join(problems[-20:]), file=sys.stderr)
        harness_cpu = harness_stream_cpu
    else:
        stats = {"real_time_factor": None, "slipped_s": None, "setpoints": 0}
        harness_cpu = None
    dt = np.diff(ticks) * 1000
    telemetry = sum(local_counts.values())
    result = {
        "vehicles": n, "links": -(-n // args.per_link), "harness_processes": args.processes,
        "setpoint_rate_hz": args.rate,
        "telemetry_rate_hz": args.telemetry_rate, "physics_rate_hz": args.physics_rate,
        "connect_s": round(connect_s, 2), "heartbeats_from": len(seen),
        "harness_real_time_factor": stats["real_time_factor"],
        "harness_slipped_s": stats["slipped_s"],
        "setpoints_sent": sent, "setpoints_received": stats["setpoints"],
        "setpoint_delivery": round(stats["setpoints"] / sent, 4) if sent else None,
        "telemetry_received_per_vehicle_hz": round(telemetry / n / wall, 2),
        "setpoint_period_ms_p50": round(float(np.percentile(dt, 50)), 2),
        "setpoint_period_ms_p99": round(float(np.percentile(dt, 99)), 2),
        "setpoint_period_ms_max": round(float(np.max(dt)), 2),
        "cpu_per_wall_s_harness": round(harness_cpu, 2) if harness_cpu is not None else None,
        "cpu_per_wall_s_ground_station": round(gcs_cpu, 2),
        "ground_station_link": dict(link.stats),
        "note": "hover setpoints at 2 m; CPU seconds per wall second while streaming",
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
