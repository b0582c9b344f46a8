"""``dcdc calibrate LOG... -o vehicle.toml``: a vehicle profile fitted from
PX4 ULog or ArduPilot DataFlash flight logs (dcdc.calibrate), with each
log's setpoints replayed on it.

Prints what each fit found and the replay table (per log: the log's and the
profile's p50 / p95 / max tracking error and their ratio), and writes the
``[vehicle]`` table. ``--check LOG`` adds logs that are replayed but not
fitted: the profile's prediction of flights it did not see. ``--json``: one
object, {"output", "autopilot", "logs", "checks", "overrides", "notes",
"fits", "replay", "warnings"}. A log that cannot be used is bad input
(exit status 2), and nothing is written.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..jsonsafe import jsonable
from .common import EXIT_OK, add_json, add_output, to_stderr, write_json


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate", help="fit a vehicle profile from PX4 / ArduPilot flight logs",
        description="Read PX4 ULog (.ulg) or ArduPilot DataFlash (.bin) logs of flights on "
                    "external setpoints (OFFBOARD / GUIDED), fit what they tell (the autopilot's "
                    "recorded parameters, drag, hover thrust, the loops' response, the "
                    "estimator's error), replay each log's setpoints on the fitted profile, and "
                    "write a [vehicle] table with a comment naming the log and the fit behind "
                    "each number. Exit status 0, or 2 on a log that cannot be used.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="flight logs to fit from (.ulg, .bin)")
    add_output(p, "VEHICLE.toml", help="the [vehicle] table to write")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default=None,
                   help="the logs' autopilot (default: from each file's header)")
    p.add_argument("--check", action="append", default=[], metavar="LOG",
                   help="a log replayed on the fitted profile but not fitted (held out); "
                        "repeat for more")
    p.add_argument("--min-speed", type=float, default=1.0, metavar="M/S",
                   help="replay statistics over the samples whose setpoint moves faster than "
                        "this (default 1 m/s)")
    p.add_argument("--profile", action="store_true",
                   help="also print the [vehicle] table written")
    add_json(p, "print the result as one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..calibrate import calibrate

    if not args.min_speed >= 0:
        raise ValueError(f"--min-speed must be >= 0 m/s, got {args.min_speed}")
    result = calibrate(args.logs, autopilot=args.autopilot, check=args.check,
                       min_speed=args.min_speed)
    text = result.to_toml()
    Path(args.output).write_text(text, encoding="utf-8")
    echo = to_stderr if args.json else print
    for k, log in enumerate(result.logs):
        echo(f"[{k + 1}] {log.path}: {log.autopilot}, {log.duration_s:.1f} s, "
             f"{log.controlled_s:.1f} s on external setpoints"
             f"{', with the truth' if log.truth_position is not None else ''}")
    for name, fitted in result.fits.items():
        echo(f"  {name}: {fitted.summary}")
    for warning in result.warnings:
        echo(f"  not used: {warning}")
    echo("replay (tracking error, m):")
    for line in result.table():
        echo("  " + line)
    if args.profile:
        echo(text.rstrip())
    echo(f"wrote {args.output} ({len(result.overrides)} overrides of the {result.autopilot} profile)")
    if args.json:
        write_json(jsonable({"output": args.output, **result.to_json()}))
    return EXIT_OK
