"""``dcdc simulate``, ``dcdc report-figures``, ``dcdc report``: fly a plan's
team in closed loop, and draw and write up what came out."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path as FilePath

from .common import (EXIT_NOT_CERTIFIED, EXIT_OK, SimProgress, UsageError, add_json, add_output,
                     add_plan, write_json)


def _add_agent(p: argparse.ArgumentParser) -> None:
    p.add_argument("--agent", type=int, default=6, help="agent of the per-vehicle figures (default 6)")


def _parse_event(spec: str, option: str, fields: int) -> tuple:
    """'ID:ROTOR:TIME[:EFF]' or 'ID:TIME' into numbers."""
    parts = spec.split(":")
    if len(parts) not in ((3, 4) if fields == 3 else (2,)):
        raise UsageError(f"{option} {spec!r}: expected "
                         f"{'ID:ROTOR:TIME[:EFFICIENCY]' if fields == 3 else 'ID:TIME'}")
    try:
        if fields == 3:
            values = (int(parts[0]), int(parts[1]), float(parts[2]))
            return values + ((float(parts[3]),) if len(parts) == 4 else ())
        return int(parts[0]), float(parts[1])
    except ValueError:
        raise UsageError(f"{option} {spec!r}: not numbers") from None


def _simulation_lines(path: str, s: dict) -> list[str]:
    held = "HELD" if s["certificate_held"] else "DID NOT HOLD"
    dist = s["min_actual_distance_m"]
    lines = [
        f"{path}: {s['agents']} vehicles, {s['controller']} at {s['rate_hz']:g} Hz, "
        f"{s['duration_s']:g} s from a {s['start']} start{'' if s['completed'] else ' (STOPPED EARLY)'}",
        f"  tracking error (per axis, after {s['settle_s']:g} s): max {s['max_tracking_error_m']:.3e} m "
        f"(agent {s['max_tracking_error_agent']} at t = {s['max_tracking_error_time_s']:.2f} s) "
        f"{'<=' if s['tracking_within_delta'] else '>'} delta = {s['delta_m']:g} m",
        "  closest vehicles (Chebyshev, actual): "
        + (f"{dist:.3f} m (agents {s['min_distance_pair'][0]} and {s['min_distance_pair'][1]} at "
           f"t = {s['min_distance_time_s']:.2f} s) {'>' if s['distance_above_2epsilon'] else '<='} "
           f"2 epsilon = {2 * s['epsilon_m']:g} m" if dist is not None else "fewer than two vehicles"),
        f"  certificate assumptions in closed loop: {held}",
        f"  saturated: {'yes' if s['saturated'] else 'no'} ({s['saturated_steps']} vehicle-steps, "
        f"{s['saturated_vehicles']} vehicles); near-singular IOFL steps: {s['near_singular_steps']}; "
        f"max tilt {s['max_tilt_deg']:.1f} deg; max rotor speed {s['max_rotor_speed_rad_s']:.1f} rad/s",
        f"  {s['vehicle_steps']} vehicle-steps in {s['seconds']:.3f} s"
        + (f" ({s['vehicle_steps_per_second'] / 1e6:.2f} M/s)" if s["vehicle_steps_per_second"] else ""),
    ]
    return lines


def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate", help="fly a plan's team in closed loop (6-DOF quadcopters, IOFL or SE(3))",
        description="Simulate every vehicle of PLAN as a Table I quadcopter (RK4) under "
                    "input-output feedback linearization (--controller iofl, the paper's) or the "
                    "geometric SE(3) controller, and check the certificate's assumptions: the "
                    "per-axis tracking error after --settle seconds against delta, the actual "
                    "Chebyshev distance against 2 epsilon. Writes RESULT.npz (t, position, "
                    "desired_position, velocity, quaternion, thrust, rotor_speed, ..., agent_ids, "
                    "summary) and prints the summary. Exit status 0 (1 with --strict when the "
                    "assumptions did not hold), 2 on bad input.")
    add_plan(p)
    add_output(p, "RESULT.npz")
    p.add_argument("--profile", choices=["paper", "px4", "ardupilot"], default=None,
                   help="vehicle profile (default: the plan scenario's [vehicle], paper: Table I "
                        "under IOFL)")
    p.add_argument("--controller", choices=["iofl", "se3", "px4", "ardupilot"], default=None,
                   help="default: the profile's (iofl for paper)")
    p.add_argument("--rate", type=float, default=1000.0, help="physics and control rate, Hz (default 1000)")
    p.add_argument("--record-rate", type=float, default=50.0,
                   help="recorded samples per second (default 50; 0: summary only)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the whole plan)")
    p.add_argument("--start", choices=["matched", "rest"], default="matched",
                   help="matched: on the plan at t0 (default); rest: level and at rest at the start")
    p.add_argument("--settle", type=float, default=5.0,
                   help="seconds before the tracking error counts (default 5)")
    p.add_argument("--delta", type=float, default=None, help="tracking bound, m (default: the scenario's)")
    p.add_argument("--epsilon", type=float, default=None, help="vehicle half-size, m (default: the scenario's)")
    p.add_argument("--layout", choices=["plus", "x"], default=None,
                   help="rotor layout (default: the profile's; plus in Table I)")
    p.add_argument("--motor-lag", type=float, default=None, metavar="TAU",
                   help="first-order motor time constant, s (default: the profile's; 0 in Table I)")
    p.add_argument("--wind-gust", type=float, default=0.0, metavar="MPS", help="gust amplitude, m/s")
    p.add_argument("--wind-mean", type=float, nargs=3, default=None, metavar=("E", "N", "U"),
                   help="mean wind, m/s ENU")
    p.add_argument("--noise-position", type=float, default=0.0, metavar="M", help="position noise std, m")
    p.add_argument("--noise-velocity", type=float, default=0.0, metavar="MPS", help="velocity noise std, m/s")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and the gusts' phases (default 0)")
    p.add_argument("--fail-rotor", action="append", default=[], metavar="ID:ROTOR:TIME[:EFF]",
                   help="agent ID's rotor 1..4 keeps EFF (default 0) of its thrust from TIME s; repeatable")
    p.add_argument("--lose", action="append", default=[], metavar="ID:TIME",
                   help="agent ID is lost (rotors stop) at TIME s; repeatable")
    p.add_argument("--figures", metavar="DIR", help="also write the PNG figures into DIR")
    _add_agent(p)
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when the certificate's assumptions did not hold in closed loop")
    add_json(p, "print the summary as one JSON object")
    p.set_defaults(run=cmd_simulate)


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..plan import load_plan
    from ..simulate import simulate

    if not 10 <= args.rate <= 1e6:
        raise UsageError(f"--rate {args.rate:g}: must be in [10, 1e6] Hz")
    if args.record_rate > args.rate:
        raise UsageError(f"--record-rate {args.record_rate:g} exceeds --rate {args.rate:g}")
    plan = load_plan(args.plan)
    if args.duration is not None and not 0 < args.duration <= plan.tf - plan.t0 + 1e-9:
        raise UsageError(f"--duration {args.duration:g}: must be in (0, {plan.tf - plan.t0:g}] s "
                         f"(the plan's length)")
    if args.figures and args.record_rate <= 0:
        raise UsageError("--figures needs recorded samples: --record-rate must be positive")
    wind = {"gust_mps": args.wind_gust} if args.wind_gust else None
    if args.wind_mean:
        wind = dict(wind or {}, mean_mps=args.wind_mean)
    # The seed also draws the gusts' phases: passed with or without noise.
    noise = {"position_std_m": args.noise_position, "velocity_std_mps": args.noise_velocity,
             "seed": args.seed}
    failures = [_parse_event(s, "--fail-rotor", 3) for s in args.fail_rotor]
    losses = [_parse_event(s, "--lose", 2) for s in args.lose]
    from ..profiles import profile as make_profile

    try:
        vehicle = make_profile(args.profile) if args.profile else plan.scenario.profile()
    except ValueError as error:
        raise UsageError(f"--profile: {error}") from None
    quad = vehicle.quad
    if args.layout is not None:
        quad.layout = args.layout
    if args.motor_lag is not None:
        quad.motor_time_constant_s = args.motor_lag
    controller = args.controller or vehicle.controller
    print(f"simulating {len(plan.agent_ids)} vehicles of {args.plan} ({vehicle.name} profile, "
          f"{controller}, {args.rate:g} Hz)...", file=sys.stderr)
    result = simulate(plan, controller=controller, profile=vehicle, rate_hz=args.rate, duration_s=args.duration,
                      record_rate_hz=args.record_rate, start=args.start, settle_s=args.settle,
                      delta_m=args.delta, epsilon_m=args.epsilon, quad=quad, wind=wind, noise=noise,
                      rotor_failures=failures, lost_vehicles=losses, progress=SimProgress())
    result.save(args.output)
    figures = []
    if args.figures:
        from ..figures import write_figures

        figures = write_figures(result, args.figures, plan=plan, agent=args.agent)
    summary = dict(result.summary, output=args.output, figures=[str(f) for f in figures])
    if args.json:
        write_json(summary)
    else:
        print("\n".join(_simulation_lines(args.plan, summary)))
        print(f"wrote {args.output}" + (f" and {len(figures)} figures in {args.figures}" if figures else ""))
    if args.strict and not summary["certificate_held"]:
        return EXIT_NOT_CERTIFIED
    return EXIT_OK


def _add_report_figures(sub) -> None:
    p = sub.add_parser(
        "report-figures", help="draw the PNG figures of a simulation result",
        description="The paper's figures from RESULT.npz (dcdc simulate): formation.png, "
                    "quad6_x.png, quad6_y.png, quad6_thrust.png, quad6_rotors.png, weights.png, "
                    "min_distance.png, tracking_error.png. The plan defaults to the one the "
                    "result embeds.")
    p.add_argument("result", metavar="RESULT.npz")
    p.add_argument("--plan", metavar="PLAN.npz", default=None)
    add_output(p, "DIR")
    _add_agent(p)
    p.set_defaults(run=cmd_report_figures)


def cmd_report_figures(args: argparse.Namespace) -> int:
    from ..figures import write_figures
    from ..plan import load_plan
    from ..simulate import load_result

    result = load_result(args.result)
    plan = load_plan(args.plan) if args.plan else None
    if plan is not None and list(plan.agent_ids) != list(result.agent_ids):
        raise UsageError(f"--plan {args.plan}: its agents do not match those of {args.result}")
    try:
        figures = write_figures(result, args.output, plan=plan, agent=args.agent)
    except ValueError as error:
        raise UsageError(f"{args.result}: {error}") from None
    for f in figures:
        print(f)
    return EXIT_OK


def _add_report(sub) -> None:
    p = sub.add_parser(
        "report", help="write the self-contained HTML report of an output folder",
        description="Read DIR/plan.npz and, when present, DIR/certificate.json, DIR/bounds.json, "
                    "DIR/simulation.npz, DIR/flight.npz and DIR/summary.json; write DIR/report.html "
                    "(opens from disk, no network: figures and data embedded) and the PNG figures "
                    "in DIR/figures. See docs/report.md.")
    p.add_argument("dir", metavar="DIR")
    add_output(p, "FILE", required=False, help="the HTML file (default DIR/report.html)")
    p.add_argument("--agent", type=int, default=None,
                   help="agent of the per-vehicle figures (default 6 when present, else the last)")
    p.set_defaults(run=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from ..report import write_report

    folder = FilePath(args.dir)
    if not (folder / "plan.npz").exists():
        raise UsageError(f"{folder}: no plan.npz (an output folder of dcdc run, or of dcdc plan -o DIR/plan.npz)")
    path = write_report(folder, output=args.output, agent=args.agent)
    print(path)
    return EXIT_OK


def register(sub) -> None:
    """simulate, report-figures, report."""
    _add_simulate(sub)
    _add_report_figures(sub)
    _add_report(sub)
