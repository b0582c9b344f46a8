"""A whole flight over MAVLink: a generated team of N agents (the paper's
ellipse, 60 s), dcdc-sitl with the real vehicle bank under the plan's start,
and dcdc-mavlink flying it, both on loopback, 50 Hz setpoints, 30 Hz
telemetry.

    python bench/mavlink_flight_bench.py --vehicles 250
    python bench/mavlink_flight_bench.py --plan PLAN.npz --as-run [--summary OUT.json]

With ``--as-run`` it flies PLAN.npz exactly as ``dcdc run``'s fly stage does
(``dcdc.run.fly``: lockstep, the plan's own vehicle profile, 50 Hz
setpoints, 500 Hz physics) and prints the flight's wall time, mission
seconds and real-time factor. Both processes import dcdc from the same
place this script does (PYTHONPATH), so a work tree can be timed without
installing it.

Prints one JSON object: the harness's real-time factor and slip behind the wall clock, the
bridge's setpoint period p50/p99 (during the plan), CPU seconds per wall
second of each process, and the bridge's measured tracking error and
minimum distance.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import dcdc


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--vehicles", type=int, default=250)
    p.add_argument("--per-link", type=int, default=250)
    p.add_argument("--port", type=int, default=28540)
    p.add_argument("--loss", type=float, default=0.0)
    p.add_argument("--log", help="keep the bridge's flight log here (NPZ)")
    p.add_argument("--summary", help="keep the bridge's summary here (JSON)")
    p.add_argument("--plan", help="fly this plan (NPZ) instead of a generated team")
    p.add_argument("--timeout", type=float, default=None,
                   help="--as-run: stop the flight after this many wall seconds (default: "
                        "dcdc run's, the plan's duration + 300 s)")
    p.add_argument("--as-run", action="store_true",
                   help="as `dcdc run` flies it: dcdc.run.fly, lockstep (needs --plan)")
    args = p.parse_args()
    if args.as_run:
        if not args.plan:
            p.error("--as-run needs --plan")
        return as_run(args)
    n = args.vehicles
    def script(name):
        beside = Path(sys.executable).parent / name
        return str(beside) if beside.exists() else shutil.which(name)
    with tempfile.TemporaryDirectory() as tmp:
        scenario = dcdc.layered_team(n)
        plan = dcdc.fit_plan(scenario)
        plan_path = Path(tmp) / "plan.npz"
        plan.save(plan_path)
        n = len(plan.agent_ids)
        t0 = time.monotonic()
        harness = subprocess.Popen(
            [script("dcdc-sitl"), "--vehicles", str(n), "--udp", f"127.0.0.1:{args.port}",
             "--shared-port", "--per-link", str(args.per_link), "--spawn", str(plan_path),
             "--loss", str(args.loss), "--stats"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        harness.stdout.readline()
        b0 = time.monotonic()
        bridge = subprocess.Popen(
            [script("dcdc-mavlink"), "--udp", f"127.0.0.1:{args.port}", "--plan",
             str(plan_path), "--shared-port", "--per-link", str(args.per_link), "--json",
             "--quiet", "--climb-speed", "6", "--lead-accel", "3", "--hold", "1",
             "--timeout", "30"] + (["--log", args.log] if args.log else [])
            + (["--summary", args.summary] if args.summary else []),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        out, err = bridge.communicate()
        bridge_wall = time.monotonic() - b0
        if harness.poll() is not None:
            raise SystemExit(f"dcdc-sitl exited early ({harness.returncode}): "
                             f"{harness.stderr.read()[-2000:]}\nbridge: {err[-2000:]}")
        harness.send_signal(2)
        _, _, usage = os.wait4(harness.pid, 0)
        harness_wall = time.monotonic() - t0
        harness_log = harness.stderr.read().splitlines()
        stats = json.loads([x for x in harness_log if x.startswith("{")][-1])
        notes = [x for x in harness_log if not x.startswith("{")]
        if notes:
            print("\n".join(notes[-10:]), file=sys.stderr)
    summary = json.loads(out) if out.strip() else {"error": err[-500:]}
    import resource
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    result = {
        "vehicles": n, "links": -(-n // args.per_link), "loss": args.loss,
        "flight_s": summary.get("seconds"), "bridge_exit_status": bridge.returncode,
        "harness_real_time_factor": stats["real_time_factor"],
        "harness_slipped_s": stats["slipped_s"],
        "diverged_vehicles": stats.get("diverged_vehicles"),
        "setpoint_delivery": round(stats["setpoints"] / max(1, summary.get("setpoints_sent", 1)), 4),
        "bridge_setpoint_period_ms_p50": summary.get("setpoint_period_ms_p50"),
        "bridge_setpoint_period_ms_p99": summary.get("setpoint_period_ms_p99"),
        "cpu_per_wall_s_harness": round((usage.ru_utime + usage.ru_stime) / harness_wall, 2),
        "cpu_per_wall_s_bridge": round((children.ru_utime + children.ru_stime
                                        - usage.ru_utime - usage.ru_stime) / bridge_wall, 2),
        "max_tracking_error_m": summary.get("max_tracking_error_m"),
        "min_distance_m": summary.get("min_distance_m"),
        "lost": summary.get("lost"), "error": summary.get("error"),
    }
    print(json.dumps(result, indent=2))
    return 0


def as_run(args) -> int:
    from dcdc.run import fly

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        summary = fly(args.plan, Path(tmp) / "flight.npz", Path(tmp) / "flight.json", echo=None,
                      timeout_s=args.timeout)
        wall = time.monotonic() - t0
        if args.summary:
            shutil.copy(Path(tmp) / "flight.json", args.summary)
    result = {
        "vehicles": summary.get("vehicles"), "mode": "lockstep (dcdc.run.fly)",
        "wall_s": round(wall, 1), "bridge_wall_s": summary.get("wall_seconds"),
        "mission_s": summary.get("seconds"),
        "real_time_factor": round(summary["seconds"] / summary["wall_seconds"], 3)
        if summary.get("wall_seconds") else None,
        "ok": summary.get("ok"), "error": summary.get("error"),
        "setpoints_sent": summary.get("setpoints_sent"),
        "max_tracking_error_m": summary.get("max_tracking_error_m"),
        "min_distance_m": summary.get("min_distance_m"), "lost": summary.get("lost"),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
