"""The ``dcdc-mavlink`` command: fly a mission over MAVLink.

    dcdc-mavlink --udp HOST:PORT --plan PLAN.npz | --mission MISSION.npz
                 [--shared-port] [--rate HZ] [--on-breach stop|land|continue]
                 [--log OUT.npz] [--signing-key FILE] [--json]

Listens on HOST:PORT + k (one port per vehicle, or one per link of up to 250
with --shared-port), as a ground station listens to PX4 SITL. With a plan,
the whole mission (take-off from where the vehicles stand, the plan,
landing) is built and certified from their HOME_POSITIONs before they arm.
Every link, tracking error and the operator are watched; on a breach the
team flies the certified stop and lands. Exit status 0 when the flight went
as planned, 1 when a breach happened, a vehicle was lost, the flight was cut
short or an assumption broke (tracking error above delta, two vehicles
closer than 2 epsilon), 2 on bad input, 130/143 after SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys

from ..plan import PlanError, fit_plan, load_plan
from .bridge import BREACH_POLICIES
from ..scenario import ScenarioError, load_scenario
from .bridge import Bridge, BridgeOptions
from .frames import parse_reference
from .link import UdpLinks
from .wire import key_from_passphrase, load_key

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _udp(text: str):
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--udp {text!r}: expected HOST:PORT with a port in 1..65535")
    return host, int(port)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dcdc-mavlink", description=__doc__.split("\n\n")[0])
    p.add_argument("--udp", required=True, metavar="HOST:PORT",
                   help="listen here (and on the following ports, one per vehicle or link)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--plan", metavar="PLAN.npz",
                     help="a plan from `dcdc plan`: its mission is built from the vehicles' homes")
    src.add_argument("--mission", metavar="MISSION.npz",
                     help="a mission from `dcdc mission` (built again from the real homes when "
                          "they are off by more than --home-tolerance)")
    src.add_argument("--scenario", metavar="SCENARIO", help="a scenario to fit first (file or built-in)")
    p.add_argument("--vehicles", type=int, default=None,
                   help="fly the first N agents only (default: all of the plan's)")
    p.add_argument("--shared-port", action="store_true", help="vehicles share ports, by system id")
    p.add_argument("--per-link", type=int, default=250, help="vehicles per shared port (default 250)")
    p.add_argument("--rate", type=float, default=50.0, help="setpoint rate, Hz (default 50)")
    p.add_argument("--log", metavar="OUT.npz", help="save desired vs actual per vehicle")
    p.add_argument("--summary", metavar="OUT.json", help="write the summary as JSON to a file")
    key = p.add_mutually_exclusive_group()
    key.add_argument("--signing-key", metavar="FILE",
                     help="MAVLink 2 signing key: 32 bytes, 64 hex digits, or a passphrase line")
    key.add_argument("--signing-passphrase", metavar="TEXT", help="key = SHA-256 of TEXT")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--on-breach", choices=BREACH_POLICIES, default="stop",
                   help="on a lost link, a tracking error above delta or an operator stop: fly "
                        "the certified stop, hold --hold s and land as certified (stop, the "
                        "default), land at once after the stop (land), or fly on (continue)")
    p.add_argument("--on-lost", choices=["hold", "land", "continue"], help=argparse.SUPPRESS)
    p.add_argument("--link-timeout", type=float, default=0.5,
                   help="a vehicle silent this long is lost, s (default 0.5)")
    p.add_argument("--timeout", type=float, default=15.0, help="for heartbeats and homes, s (default 15)")
    p.add_argument("--stream-timeout", type=float, default=15.0,
                   help="for every vehicle's requested SYS_STATUS stream to arrive, s (default 15)")
    p.add_argument("--arm-timeout", type=float, default=120.0,
                   help="for every vehicle to pass its pre-arm checks and stream its position, s "
                        "(default 120: a cold ArduPilot SITL needs about 30)")
    p.add_argument("--origin", default="auto", metavar="auto|LAT,LON[,ALT]",
                   help="geodetic point of the plan's ENU origin (default: fitted to the homes)")
    p.add_argument("--home-tolerance", type=float, default=0.5,
                   help="a mission's home farther than this from the vehicle's real one: build "
                        "its take-off and landing again from the real homes, m (default 0.5)")
    p.add_argument("--landing", default="homes", metavar="homes|grid:S|PADS.csv",
                   help="where a mission built from a plan lands (default: the homes)")
    p.add_argument("--climb-speed", type=float, default=2.0,
                   help="take-off climb of a mission built from a plan, m/s (default 2)")
    p.add_argument("--lead-accel", type=float, default=2.0,
                   help="lead-in/out acceleration to and from the plan's speed, m/s^2 (default 2)")
    p.add_argument("--hold", type=float, default=2.0,
                   help="after a certified stop, hover this long before landing, s (default 2)")
    p.add_argument("--retries", type=int, default=10, help="command retries (default 10)")
    p.add_argument("--quiet", action="store_true", help="no live view")
    p.add_argument("--lockstep", action="store_true",
                   help="the vehicles are a simulator in lockstep with this bridge (dcdc-sitl "
                        "--lockstep): the bridge's clock is their TIMESYNC time and never runs "
                        "ahead of it (default: follow their clock's rate, whatever it is)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        host, port = _udp(args.udp)
        if args.mission:
            from ..mission import load_mission
            plan = load_mission(args.mission)
        elif args.plan:
            plan = load_plan(args.plan)
        else:
            scenario = load_scenario(args.scenario)
            print(f"dcdc-mavlink: fitting '{scenario.name}'...", file=sys.stderr)
            plan = fit_plan(scenario)
        on_breach = {"hold": "stop", "land": "land", "continue": "continue"}[args.on_lost] \
            if args.on_lost else args.on_breach
        n = args.vehicles or len(plan.agent_ids)
        if not 1 <= n <= len(plan.agent_ids):
            raise ValueError(f"--vehicles {n}: the plan has {len(plan.agent_ids)} agents")
        key = load_key(args.signing_key) if args.signing_key else (
            key_from_passphrase(args.signing_passphrase) if args.signing_passphrase else None)
        options = BridgeOptions(
            rate_hz=args.rate, connect_timeout_s=args.timeout, on_breach=on_breach,
            link_timeout_s=args.link_timeout, landing=args.landing,
            command_retries=args.retries, climb_speed_ms=args.climb_speed, hold_s=args.hold,
            lead_accel_ms2=args.lead_accel, lockstep=args.lockstep,
            stream_timeout_s=args.stream_timeout, arm_timeout_s=args.arm_timeout,
            home_tolerance_m=args.home_tolerance,
            origin=None if args.origin == "auto" else parse_reference(args.origin),
            live_period_s=0.0 if args.quiet else 2.0)
        problem = options.check()
        if problem:
            raise ValueError(problem)
        from .bridge import _load_the_mission_code
        _load_the_mission_code()  # before the link opens: no vehicle waits for it
        link = UdpLinks(host, port, n, shared_port=args.shared_port, per_link=args.per_link,
                        signing_key=key)
        link.open()
    except (PlanError, ScenarioError, ValueError, OSError) as error:
        print(f"dcdc-mavlink: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    bridge = Bridge(link, plan, options, vehicles=n)
    received = {}

    def on_signal(signum, frame):
        received["signal"] = signum
        bridge.request_abort(f"{signal.Signals(signum).name} received")

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        summary = bridge.fly()
        summary["decode"] = link.decode_stats()
        summary["traffic"] = link.traffic_stats()
        if args.log:
            bridge.save_log(args.log)
            print(f"dcdc-mavlink: wrote {args.log}", file=sys.stderr)
    finally:
        link.close()
    text = json.dumps(summary, indent=2)
    if args.summary:
        with open(args.summary, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    if args.json:
        print(text)
    else:
        err = summary["max_tracking_error_m"]
        contingency = summary["assurance"]["contingency"]
        if contingency:
            print(f"contingency: {contingency['kind']} breach (agent {contingency['agent']}) at "
                  f"{contingency['time_s']:.2f} s, detected {contingency['detection_latency_s']:.2f} s "
                  f"later, stop started {contingency['reaction_latency_s']} s after that; least "
                  f"distance since {contingency.get('least_distance_m')} m (reported positions)")
        print(f"flew {summary['vehicles']} vehicles in {summary['seconds']:.1f} s of their clock "
              f"({summary['wall_seconds']:.1f} s wall): max tracking "
              f"error {err if err is not None else 'n/a'} m (delta {summary['delta_m']:g}), min "
              f"distance {summary['min_distance_m']} m (2 eps {2 * summary['epsilon_m']:g}), lost "
              f"{summary['lost'] or 'none'}, {summary['setpoints_sent']} setpoints"
              + (f"; ERROR: {summary['error']}" if summary["error"] else ""))
    if "signal" in received:
        return 128 + received["signal"]
    return EXIT_OK if summary["ok"] else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
