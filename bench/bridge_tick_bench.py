"""The bridge's cost per tick while it flies a mission: 16 agents (the paper
plan) and 1,000 (examples/grid1000.toml), for two dcdc trees in one run
(each tick measured in a child process importing that tree's dcdc; the
trees' runs interleaved, so both see the same machine).

    python bench/bridge_tick_bench.py --tree before=/tmp/old/python \
        --tree after=python [--sizes 16 1000] [--ticks 500] [--repeat 5]

(`git archive COMMIT python sitl | tar -x -C /tmp/old` gives a tree of an
older commit; link the built extension into its python/dcdc.) The missions
are built once, by this process's dcdc, and saved for the children.

A Bridge (dcdc.mavlink.bridge) is put in the state it has in the plan phase
of a real flight, every vehicle framed, streaming and heard, on a real
UdpLinks whose datagrams go to a local socket nobody reads, and on a
scripted wall clock (20 ms a tick) so the bridge's clock (free-running, as
against a real autopilot, or lockstep) sees the same times in every run. Per
tick: the vehicles' LOCAL_POSITION_NED at 30 Hz (every vehicle, as the link
hands them over at once), then Bridge._tick (heartbeat, the link check, the
runtime-assurance monitor, the mission's setpoints, encoding and queueing
them, the per-tick log) and the link's flush. Prints one JSON line per
(size, clock, variant): the median and p99 over ticks of the whole tick,
of the setpoint evaluation alone, and of the telemetry handling, in
microseconds; the median of `--repeat` runs' medians is what RESULTS.md
gives.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

import dcdc
from dcdc.mavlink.bridge import Bridge, BridgeOptions
from dcdc.mavlink.clock import MissionClock
from dcdc.mavlink.frames import LocalFrame
from dcdc.mavlink.link import UdpLinks
from dcdc.mavlink.progress import Progress
from dcdc.mission import MissionOptions, build_mission


class Wall:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def airborne(mission, lockstep: bool, port: int, sink: tuple):
    """A bridge in the plan phase of `mission`, at mission time 0 of the plan."""
    n = mission.n
    wall = Wall()
    link = UdpLinks("127.0.0.1", port, n, shared_port=n > 250)
    link.open()
    options = BridgeOptions(live_period_s=0.0, lockstep=lockstep)
    b = Bridge(link, mission, options, log=lambda text: None)
    b.clock = MissionClock(lockstep=lockstep, grid_s=1.0 / options.rate_hz, wall=wall)
    b.period = 1.0 / options.rate_hz
    b.next_heartbeat = 0.0
    b.next_live = np.inf
    b.timesync_requests = []
    b._grid = None
    b.log_t, b.log_desired, b.log_actual, b.log_phase = [], [], [], []
    b.log_fresh, b.log_wall = [], []
    b._meet(link.expected(n))
    for v in b.vehicles:
        link.peers[v.key] = (v.key[0], sink)
        v.frame = LocalFrame(np.zeros(3))
        v.streaming = True
        v.last_heartbeat = 0.0
    b._streaming = 1
    b.has_frame[:] = True
    b.mission = mission
    phases = {name: (a, c) for name, a, c in mission.phases[::-1]}
    b.t_takeoff_end, b.t_landing = phases["takeoff"][1], phases["landing"][0]
    t_plan = phases["plan"][0]
    b.progress = Progress(0.0, t_plan, mission.duration_s)
    b.progress.run(0.0, until=b.t_landing)
    b.desired_fn = b._mission_setpoints
    b.phase = "plan"
    b.phase_times = {"plan": 0.0}
    b.assured = b.monitor.armed = True
    if lockstep:
        b.clock.mark(0.0)
    return b, wall, t_plan


def run(mission, ticks: int, lockstep: bool, port: int, sink) -> dict:
    b, wall, t_plan = airborne(mission, lockstep, port, sink)
    timed = b.desired_fn
    eval_s = []

    def desired(now):
        t0 = time.perf_counter()
        out = timed(now)
        eval_s.append(time.perf_counter() - t0)
        return out

    b.desired_fn = desired
    n = mission.n
    index = np.arange(n)
    tick_s, tele_s = [], []
    next_telemetry = 0.0
    for k in range(ticks):
        now = k * b.period
        wall.t = 1000.0 + now
        if lockstep:
            b.clock.mark(now)
        t0 = time.perf_counter()
        if now >= next_telemetry - 1e-9:  # 30 Hz, as the bridge asks
            next_telemetry += 1.0 / 30.0
            p = mission.positions([t_plan + now])[0]
            ned = np.column_stack([p[:, 1], p[:, 0], -p[:, 2]])  # (the frames' origins are 0)
            b._positions(index, np.full(n, int(now * 1000) + 5), ned[:, 0] + 0.01, ned[:, 1],
                         ned[:, 2], b._now(), wall.t)
            b.last_heard[:] = b._now()
        t1 = time.perf_counter()
        b._tick(b._now(), True)
        b.link.flush()
        t2 = time.perf_counter()
        tele_s.append(t1 - t0)
        tick_s.append(t2 - t1)
    b.link.close()
    skip = ticks // 10  # (the first ticks fill caches)
    us = lambda xs, q: round(float(np.percentile(np.array(xs[skip:]) * 1e6, q)), 1)
    return {"tick_us_p50": us(tick_s, 50), "tick_us_p99": us(tick_s, 99),
            "setpoints_us_p50": us(eval_s, 50), "telemetry_us_p50": us(tele_s, 50),
            "breaches": len(b.monitor.breaches)}


def mission_of(size: int):
    if size == 16:
        plan = dcdc.fit_plan(dcdc.load_scenario("paper"))
        homes = "grid:10"
    else:
        plan = dcdc.fit_plan(dcdc.load_scenario("examples/grid1000.toml"))
        homes = "grid:2.5"
    return build_mission(plan, homes, options=MissionOptions(), certify=False)


def child(args) -> int:
    from dcdc.mission import load_mission

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    out = run(load_mission(args.child), args.ticks, args.clock == "lockstep", args.port,
              sink.getsockname())
    print(json.dumps(out))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", action="append", default=[], metavar="NAME=PYTHONPATH",
                    help="a dcdc tree to time (its python folder); repeat (default: this one)")
    ap.add_argument("--sizes", type=int, nargs="*", default=[16, 1000])
    ap.add_argument("--ticks", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--port", type=int, default=29540)
    ap.add_argument("--child", help=argparse.SUPPRESS)  # a mission file: time one run, print it
    ap.add_argument("--clock", default="free", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    trees = dict(t.split("=", 1) for t in args.tree) or {"this": os.pathsep.join(sys.path[:1])}
    here = os.path.dirname(os.path.abspath(__file__))
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            path = os.path.join(tmp, f"mission{size}.npz")
            mission_of(size).save(path)
            for clock in ("free", "lockstep"):
                rows: dict[str, list] = {name: [] for name in trees}
                for _ in range(args.repeat):
                    for name, tree in trees.items():
                        env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
                        got = subprocess.run(
                            [sys.executable, os.path.join(here, "bridge_tick_bench.py"), "--child",
                             path, "--clock", clock, "--ticks", str(args.ticks), "--port",
                             str(args.port)], env=env, capture_output=True, text=True, check=True)
                        rows[name].append(json.loads(got.stdout.strip().splitlines()[-1]))
                med = {}
                for name, rs in rows.items():
                    med[name] = {key: float(np.median([r[key] for r in rs])) for key in rs[0]}
                    print(json.dumps({"agents": size, "clock": clock, "tree": name,
                                      "runs": args.repeat, **med[name]}), flush=True)
                if len(trees) == 2:
                    a, b = list(trees)
                    print(json.dumps({"agents": size, "clock": clock, f"tick_p50_{a}_over_{b}":
                                      round(med[a]["tick_us_p50"] / med[b]["tick_us_p50"], 2),
                                      f"setpoints_p50_{a}_over_{b}":
                                      round(med[a]["setpoints_us_p50"] / med[b]["setpoints_us_p50"],
                                            2)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
