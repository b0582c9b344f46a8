"""The ``dcdc-sitl`` command: run the loopback harness until SIGINT/SIGTERM.

Prints one line ``ready: ...`` on stdout once every vehicle is up. Exit
status 0 after a signal (or --duration), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from pathlib import Path as FilePath

import numpy as np

from dcdc.mavlink.frames import DEFAULT_REFERENCE, parse_reference
from dcdc.mavlink.wire import key_from_passphrase, load_key

from .harness import Harness, HarnessOptions

EXIT_BAD_INPUT = 2


class UsageError(ValueError):
    pass


def parse_udp(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise UsageError(f"--udp {text!r}: expected HOST:PORT")
    try:
        value = int(port)
    except ValueError:
        raise UsageError(f"--udp {text!r}: port {port!r} is not a number") from None
    if not 1 <= value <= 65535:
        raise UsageError(f"--udp {text!r}: port {value} is outside 1..65535")
    return host, value


def load_spawns(source: str, ground_z: float) -> np.ndarray:
    """(N, 3) spawn points: a mission's homes; under a plan's or scenario's
    start (on the ground); or from a CSV of x,y[,z] rows / an .npy (N, 2|3),
    ENU metres."""
    path = FilePath(source)
    if path.suffix == ".npz":
        from dcdc.mission import load_plan_or_mission
        loaded = load_plan_or_mission(path)
        if hasattr(loaded, "legs"):
            return loaded.home_positions.copy()
        start = loaded.positions([loaded.t0])[0]
    elif path.suffix in (".csv", ".txt", ".npy"):
        try:
            rows = np.load(path) if path.suffix == ".npy" else np.loadtxt(
                path, delimiter=",", ndmin=2, comments="#")
        except (OSError, ValueError) as error:
            raise UsageError(f"--spawn {source}: cannot read spawn points: {error}") from None
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] not in (2, 3) or not np.all(np.isfinite(rows)):
            raise UsageError(f"--spawn {source}: expected rows of finite x,y[,z] (m, ENU), "
                             f"got shape {rows.shape}")
        if rows.shape[1] == 2:
            rows = np.column_stack([rows, np.full(len(rows), ground_z)])
        return rows
    else:
        from dcdc.scenario import load_scenario
        scenario = load_scenario(source)
        d = scenario.deformation()
        start = d.positions(d.reference_parameters(), np.array([scenario.t0]))[0]
    return np.column_stack([start[:, :2], np.full(len(start), ground_z)])


def _speed(text: str) -> float:
    if text == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'max', got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number or 'max', got {text!r}")
    return value


def _timed(spec: str, flag: str, n: int, with_rotor: bool = False):
    try:
        who, _, when = spec.partition("@")
        rotor = None
        if with_rotor:
            who, _, rotor = who.partition(":")
            rotor = int(rotor)
        vehicle, t = int(who), float(when)
    except ValueError:
        form = "VEHICLE:ROTOR@SECONDS" if with_rotor else "VEHICLE@SECONDS"
        raise UsageError(f"{flag} {spec!r}: expected {form}") from None
    if not 1 <= vehicle <= n:
        raise UsageError(f"{flag} {spec!r}: vehicle {vehicle} is not in 1..{n}")
    if with_rotor and not 1 <= rotor <= 4:
        raise UsageError(f"{flag} {spec!r}: rotor {rotor} is not in 1..4")
    return (vehicle - 1, rotor, t) if with_rotor else (vehicle - 1, t)


def _push(spec: str, n: int):
    """--push VEHICLE:DX,DY,DZ@SECONDS -> (index, (dx, dy, dz), t)."""
    form = "VEHICLE:DX,DY,DZ@SECONDS (m, ENU; s)"
    try:
        who, _, rest = spec.partition(":")
        offset, _, when = rest.partition("@")
        d = tuple(float(x) for x in offset.split(","))
        vehicle, t = int(who), float(when)
    except ValueError:
        raise UsageError(f"--push {spec!r}: expected {form}") from None
    if len(d) != 3 or not all(math.isfinite(x) for x in d) or not math.isfinite(t) or t < 0:
        raise UsageError(f"--push {spec!r}: expected {form}, three finite offsets and a time >= 0")
    if not 1 <= vehicle <= n:
        raise UsageError(f"--push {spec!r}: vehicle {vehicle} is not in 1..{n}")
    return vehicle - 1, d, t


def _burst(spec: str, n: int):
    """--loss-burst VEHICLE@SECONDS:DURATION -> (index, t, duration)."""
    try:
        who, _, rest = spec.partition("@")
        when, _, length = rest.partition(":")
        vehicle, t, d = int(who), float(when), float(length)
    except ValueError:
        raise UsageError(f"--loss-burst {spec!r}: expected VEHICLE@SECONDS:DURATION") from None
    if not 1 <= vehicle <= n:
        raise UsageError(f"--loss-burst {spec!r}: vehicle {vehicle} is not in 1..{n}")
    if not (math.isfinite(t) and t >= 0 and math.isfinite(d) and d > 0):
        raise UsageError(f"--loss-burst {spec!r}: needs a time >= 0 and a duration > 0 (s)")
    return vehicle - 1, t, d


def _param(spec: str):
    name, sep, value = spec.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not name or not math.isfinite(number):
        raise UsageError(f"--param {spec!r}: expected NAME=NUMBER (e.g. COM_OBL_RC_ACT=5)")
    return name, number


def _profile(value: str | None):
    """--profile: a profile name, or the [vehicle] table of a plan or scenario."""
    if value is None or value in ("paper", "px4", "ardupilot"):
        return value
    from dcdc.mission import load_plan_or_mission
    from dcdc.scenario import load_scenario
    try:
        loaded = load_plan_or_mission(value) if value.endswith(".npz") else None
        scenario = loaded.plan.scenario if hasattr(loaded, "legs") else \
            loaded.scenario if loaded is not None else load_scenario(value)
        return scenario.profile()
    except (OSError, ValueError) as error:
        raise UsageError(f"--profile {value}: not a profile (paper, px4, ardupilot) nor a plan or "
                         f"scenario file: {error}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dcdc-sitl",
        description="Loopback MAVLink 2 harness: N simulated quadcopters speaking PX4's (or "
                    "ArduPilot's) dialect on UDP. Vehicle i (system id i) sends to HOST:PORT+i-1 "
                    "(vehicles 10 and above all to HOST:PORT+9, as PX4's start-up script does), "
                    "or all to HOST:PORT with --shared-port, and answers whoever replies.")
    p.add_argument("--vehicles", "-n", type=int, default=None,
                   help="number of vehicles (default: as many as --spawn has, else 1)")
    p.add_argument("--udp", default="127.0.0.1:14540", metavar="HOST:PORT",
                   help="where the ground station listens (default 127.0.0.1:14540)")
    p.add_argument("--shared-port", action="store_true",
                   help="one socket per link of up to --per-link vehicles, demultiplexed by "
                        "system id; link k sends to PORT+k")
    p.add_argument("--per-link", type=int, default=250, help="vehicles per shared link (default 250)")
    p.add_argument("--local-port", type=int, default=0,
                   help="first local port (vehicle/link k binds it + k; default any)")
    p.add_argument("--spawn", metavar="MISSION|PLAN|SCENARIO|FILE",
                   help="spawn at a mission's homes (MISSION.npz), on the ground under a plan's "
                        "(PLAN.npz) or scenario's start, or at the x,y[,z] rows of a CSV/.npy "
                        "file (default: a 3 m grid)")
    p.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4",
                   help="whose dialect: PX4 streams telemetry unasked; ArduPilot sends only "
                        "HEARTBEAT until asked (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM)")
    p.add_argument("--profile", default=None, metavar="NAME|MISSION|PLAN|SCENARIO",
                   help="the vehicles' body and autopilot: paper (Table I under SE(3)), px4 (PX4 "
                        "SIH's quad under PX4's position control) or ardupilot, or the [vehicle] "
                        "table of a plan or scenario file (default: the --autopilot's own)")
    p.add_argument("--settle", type=float, default=None, metavar="SECONDS",
                   help="estimator settle time after boot, simulated s: arming is refused until "
                        "then (default as a cold-started SITL vehicle: PX4 8, ArduPilot 30)")
    p.add_argument("--rate", type=float, default=500.0, help="physics rate, Hz (default 500)")
    p.add_argument("--speed", type=_speed, default=None, metavar="K",
                   help="simulated seconds per wall second (default 1; with --lockstep default "
                        "'max': as fast as the ground station answers)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance simulated time one round at a time, each after the ground "
                        "station answers its TIMESYNC (dcdc-mavlink --lockstep): load can slow a "
                        "flight but not change it")
    p.add_argument("--clock-rate", type=float, default=1.0, metavar="R",
                   help="the vehicles' clock (time_boot_ms, TIMESYNC) runs R times simulated "
                        "time: 1.02 is a clock 2%% fast (default 1)")
    p.add_argument("--telemetry-rate", type=float, default=30.0,
                   help="position/attitude stream rate, Hz (default 30)")
    p.add_argument("--shared-origin", action="store_true",
                   help="every vehicle's LOCAL_NED origin at the reference (default: its home)")
    p.add_argument("--origin", default=",".join(map(str, DEFAULT_REFERENCE)), metavar="LAT,LON,ALT",
                   help="geodetic point of the ENU origin (default PX4 SITL's Zurich home)")
    p.add_argument("--loss", type=float, default=0.0, help="datagram loss probability, each direction")
    p.add_argument("--delay", type=float, default=0.0, help="added latency, s, each direction")
    p.add_argument("--jitter", type=float, default=0.0, help="uniform extra latency up to this, s")
    p.add_argument("--reorder", type=float, default=0.0,
                   help="probability a datagram is held back 5-25 ms")
    p.add_argument("--seed", type=int, default=0, help="fault injection seed")
    p.add_argument("--silence", action="append", default=[], metavar="VEHICLE@SECONDS",
                   help="vehicle (1..N)'s link is cut both ways from that time on, its autopilot "
                        "running on: PX4 takes its offboard-loss failsafe (COM_OF_LOSS_T, then "
                        "COM_OBL_RC_ACT), ArduPilot GUIDED stops after GUID_TIMEOUT (repeatable)")
    p.add_argument("--fail-rotor", action="append", default=[], metavar="VEHICLE:ROTOR@SECONDS",
                   help="vehicle (1..N) loses rotor 1..4 at that time (repeatable)")
    p.add_argument("--loss-burst", action="append", default=[], metavar="VEHICLE@SECONDS:DURATION",
                   help="all of vehicle (1..N)'s traffic is dropped both ways for DURATION s from "
                        "SECONDS, its autopilot running on (repeatable)")
    p.add_argument("--push", action="append", default=[], metavar="VEHICLE:DX,DY,DZ@SECONDS",
                   help="push vehicle (1..N) off its path by DX,DY,DZ m (ENU) at SECONDS: what its "
                        "controller tracks is offset for --push-time s, then it comes back "
                        "(repeatable)")
    p.add_argument("--push-time", type=float, default=1.0, metavar="SECONDS",
                   help="how long a --push lasts (default 1)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set an autopilot parameter on every vehicle at start (PX4: COM_OF_LOSS_T, "
                        "COM_OBL_RC_ACT, MPC_ACC_HOR, ...; ArduPilot: GUID_TIMEOUT, ...; repeatable)")
    key = p.add_mutually_exclusive_group()
    key.add_argument("--signing-key", metavar="FILE",
                     help="MAVLink 2 signing key: 32 bytes, 64 hex digits or a passphrase line")
    key.add_argument("--signing-passphrase", metavar="TEXT",
                     help="signing key = SHA-256 of TEXT (as MAVProxy's `signing key`)")
    p.add_argument("--processes", type=int, default=1,
                   help="split the links over this many processes, each with its own vehicle "
                        "bank (default 1; at most one per core helps)")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many simulated seconds (wall seconds with --processes)")
    p.add_argument("--stats", action="store_true", help="print the counters as JSON on exit (stderr)")
    p.add_argument("--log", metavar="FILE.npz", default=None,
                   help="write every vehicle's true state (position, velocity, armed; the truth, "
                        "not the telemetry) at --log-rate on simulated time, when the harness stops")
    p.add_argument("--log-rate", type=float, default=50.0, metavar="HZ",
                   help="samples per simulated second of --log (default 50; must divide --rate)")
    return p


def options_from_args(args) -> HarnessOptions:
    host, port = parse_udp(args.udp)
    spawns = load_spawns(args.spawn, 0.0) if args.spawn else None
    n = args.vehicles if args.vehicles is not None else (len(spawns) if spawns is not None else 1)
    if n < 1:
        raise UsageError(f"--vehicles {n}: must be >= 1")
    if spawns is not None and len(spawns) != n:
        if len(spawns) < n:
            raise UsageError(f"--spawn {args.spawn}: has {len(spawns)} positions, --vehicles is {n}")
        spawns = spawns[:n]
    if not args.shared_port and n > 1 and port + min(n, 10) - 1 > 65535:
        raise UsageError(f"--vehicles {n} from port {port} runs past 65535")
    key = None
    if args.signing_key:
        key = load_key(args.signing_key)
    elif args.signing_passphrase:
        key = key_from_passphrase(args.signing_passphrase)
    silence = dict(_timed(s, "--silence", n) for s in args.silence)
    rotors = [_timed(s, "--fail-rotor", n, with_rotor=True) for s in args.fail_rotor]
    bursts = [_burst(s, n) for s in args.loss_burst]
    pushes = [_push(s, n) for s in args.push]
    params = dict(_param(s) for s in args.param)
    ref = parse_reference(args.origin)
    options = HarnessOptions(
        vehicles=n, host=host, port=port, shared_port=args.shared_port, per_link=args.per_link,
        local_port=args.local_port, autopilot=args.autopilot, rate_hz=args.rate,
        telemetry_hz=args.telemetry_rate, spawns=spawns, shared_origin=args.shared_origin,
        reference=(ref.lat_deg, ref.lon_deg, ref.alt_m), signing_key=key, loss=args.loss,
        delay_s=args.delay, jitter_s=args.jitter, reorder=args.reorder, seed=args.seed,
        silence=silence, rotor_failures=rotors, loss_bursts=bursts, pushes=pushes,
        push_s=args.push_time, params=params, lockstep=args.lockstep,
        speed=args.speed if args.speed is not None else (math.inf if args.lockstep else 1.0),
        vehicle_clock_rate=args.clock_rate, settle_s=args.settle,
        profile=_profile(args.profile), truth_log=args.log, truth_rate_hz=args.log_rate)
    if args.lockstep and args.processes > 1:
        raise UsageError("--lockstep needs one process (--processes 1): one simulated clock")
    if args.log and args.processes > 1:
        raise UsageError("--log needs one process (--processes 1): one vehicle bank")
    problem = options.check()
    if problem:
        raise UsageError(problem)
    return options


def split(options: HarnessOptions, processes: int) -> list[HarnessOptions]:
    """One HarnessOptions per process: contiguous whole links."""
    import dataclasses

    links = options.num_links
    per = options.per_link if options.shared_port else 1
    bounds = [round(k * links / processes) for k in range(processes + 1)]
    parts = []
    for a, b in zip(bounds, bounds[1:]):
        lo, hi = a * per, min(b * per, options.vehicles)
        if lo >= hi:
            continue
        spawns = None if options.spawns is None else options.spawns[lo:hi]
        if spawns is None:
            from .harness import grid_spawns
            spawns = grid_spawns(options.vehicles, options.spacing_m, options.ground_z)[lo:hi]
        parts.append(dataclasses.replace(
            options, vehicles=hi - lo, first_index=lo, spawns=spawns, seed=options.seed + lo,
            silence={i - lo: t for i, t in options.silence.items() if lo <= i < hi},
            rotor_failures=[(i - lo, r, t) for i, r, t in options.rotor_failures if lo <= i < hi],
            loss_bursts=[(i - lo, t, d) for i, t, d in options.loss_bursts if lo <= i < hi],
            pushes=[(i - lo, d, t) for i, d, t in options.pushes if lo <= i < hi]))
    return parts


def _child(options: HarnessOptions, conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    harness = Harness(options)
    try:
        harness.start()
    except (ValueError, RuntimeError, OSError) as error:
        conn.send(("error", str(error)))
        return
    signal.signal(signal.SIGTERM, lambda signum, frame: harness.stop())
    conn.send(("ready", harness.ready_line()))
    try:
        harness.run()
    finally:
        conn.send(("stats", harness.report()))
        harness.close()


def _run_processes(args, options: HarnessOptions) -> int:
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    children = []
    for part in split(options, args.processes):
        parent_end, child_end = ctx.Pipe()
        proc = ctx.Process(target=_child, args=(part, child_end), daemon=True)
        proc.start()
        children.append((proc, parent_end))
    for proc, conn in children:
        kind, text = conn.recv()
        if kind == "error":
            print(f"dcdc-sitl: error: {text}", file=sys.stderr)
            for other, _ in children:
                other.terminate()
            return EXIT_BAD_INPUT
    stop = {"signal": False}
    signal.signal(signal.SIGINT, lambda s, f: stop.update(signal=True))
    signal.signal(signal.SIGTERM, lambda s, f: stop.update(signal=True))
    print(Harness(options).ready_line() + f", {len(children)} processes", flush=True)
    import time
    end = None if args.duration is None else time.monotonic() + args.duration
    while not stop["signal"] and (end is None or time.monotonic() < end) and \
            all(p.is_alive() for p, _ in children):
        time.sleep(0.1)
    reports = []
    for proc, conn in children:
        proc.terminate()  # SIGTERM: the child stops its loop and reports
    for proc, conn in children:
        if conn.poll(10):
            reports.append(conn.recv()[1])
        proc.join(5)
    if args.stats and reports:
        merged = {"vehicles": sum(r["vehicles"] for r in reports), "processes": reports}
        for key in ("datagrams_in", "datagrams_out", "dropped_in", "dropped_out", "bad_datagrams",
                    "setpoints", "setpoints_rejected", "physics_steps", "slipped_s"):
            merged[key] = sum(r[key] for r in reports)
        factors = [r["real_time_factor"] for r in reports if r["real_time_factor"] is not None]
        merged["real_time_factor"] = min(factors) if factors else None
        print(json.dumps(merged), file=sys.stderr, flush=True)
    return 0


def main(argv: list[str] | None = None, bank=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        options = options_from_args(args)
        if args.processes < 1:
            raise UsageError(f"--processes {args.processes}: must be >= 1")
        if args.processes > 1:
            return _run_processes(args, options)
        harness = Harness(options, bank=bank)
        harness.start()
    except (UsageError, ValueError, RuntimeError, OSError) as error:
        print(f"dcdc-sitl: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT

    def stop(signum, frame):
        harness.stop()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    print(harness.ready_line(), flush=True)
    try:
        harness.run(args.duration)
    finally:
        report = harness.report()
        harness.close()
        if args.stats:
            print(json.dumps(report), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
