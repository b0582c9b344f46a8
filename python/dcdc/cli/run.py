"""``dcdc run`` (the main job, every stage into one folder) and ``dcdc fly``
(a plan over MAVLink on a loopback harness)."""

from __future__ import annotations

import argparse
from pathlib import Path as FilePath

from ..run import BOUNDS_BUDGET_S
from ..scenario import load_scenario
from .common import (EXIT_NOT_CERTIFIED, EXIT_OK, FitProgress, SimProgress, UsageError, add_budget,
                     add_flight_speed, add_json, add_output, add_scenario, to_stderr,
                     write_json)


def _add_run(sub) -> None:
    p = sub.add_parser(
        "run", help="the main job: certify, plan, simulate, fly over MAVLink and report",
        description="Validate the team, compute the bounds certificate and alpha_min, fit and "
                    "certify the plan (repairing it if it does not certify), simulate every "
                    "vehicle under IOFL, fly the plan through dcdc-mavlink on a loopback dcdc-sitl "
                    "harness, and write everything to DIR (plan.npz, certificate.json, bounds.json, "
                    "mission.npz, simulation.npz, flight.npz, report.html, figures/, summary.json). "
                    "The mission (take-off from --homes, transits, the plan, landing) is certified "
                    "too. Exit status 0 when the plan and its mission are certified and no "
                    "assumption broke, 1 otherwise, 2 on bad input.")
    add_scenario(p)
    add_output(p, "DIR")
    p.add_argument("--no-fly", action="store_true", help="stop after the simulation (no MAVLink flight)")
    add_flight_speed(p, "--fly-speed", "the flight's clock, as `dcdc fly --speed` (default lockstep)")
    p.add_argument("--retime", choices=["off", "auto"], default="off",
                   help="a plan whose predicted tracking error on the scenario's vehicle profile is "
                        "above delta: off (default) does not fly it and proposes the smallest "
                        "retiming factor; auto applies that factor and flies the retimed plan")
    p.add_argument("--start", choices=["reference", "random"], default="random",
                   help="initial weights of the fit (default random, as the paper trains)")
    p.add_argument("--seed", type=int, default=1, help="seed of --start random (default 1)")
    p.add_argument("--certify", choices=["report", "reject", "repair"], default="repair",
                   help="what to do with a plan that does not certify (default repair)")
    p.add_argument("--homes", default="start", metavar="start|grid:SPACING|HOMES.csv",
                   help="where the vehicles stand before take-off, for the mission (dcdc mission): "
                        "start (default: under the formation's start, where the flight's harness "
                        "places them), a take-off grid SPACING m apart, or a CSV of x,y[,z] rows")
    p.add_argument("--landing", default="homes", metavar="homes|PADS.csv",
                   help="where the mission lands: on the homes (default) or on the pads of a CSV")
    _add_prediction(p)
    add_budget(p, BOUNDS_BUDGET_S, "wall-time budget of the bounds stage; past it the stage reports what it "
                                   f"proved and the run goes on (default {BOUNDS_BUDGET_S:g})")
    add_json(p, "print the summary as one JSON object (progress goes to stderr)")
    p.set_defaults(run=cmd_run)


def _add_prediction(p) -> None:
    """The predict stage's bound: how many flights, which quantile, what confidence, where."""
    from ..predict import CONFIDENCE, QUANTILE

    g = p.add_argument_group("the prediction's bound (dcdc.predict)")
    g.add_argument("--draws", type=int, default=None, metavar="N",
                   help="flights of the team drawn for the prediction's bound (default: the fewest the "
                        "quantile and confidence need, 299 for the p99 at 95%%)")
    g.add_argument("--quantile", type=float, default=QUANTILE, metavar="Q",
                   help=f"the quantile of the per-flight maximum tracking error that is bounded (default {QUANTILE:g})")
    g.add_argument("--confidence", type=float, default=CONFIDENCE, metavar="C",
                   help=f"the confidence of its upper bound (default {CONFIDENCE:g})")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="banks of draws flown at once (default 1: each bank steps its vehicles on every --threads); with --scheduler unused")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="fly the draws on this Dask scheduler (tcp://HOST:8786) instead of this machine")


def _prediction(args: argparse.Namespace):
    from ..predict import BoundOptions

    options = BoundOptions(quantile=args.quantile, confidence=args.confidence, draws=args.draws,
                           workers=args.workers)
    problem = options.problem()
    if problem:
        raise UsageError(problem)
    return options


def cmd_run(args: argparse.Namespace) -> int:
    from ..run import numpy_default, run, summary_lines

    prediction = _prediction(args)
    scenario = load_scenario(args.scenario)
    echo = to_stderr if args.json else (lambda text: print(text, flush=True))
    summary = run(scenario, args.output, fly_plan=not args.no_fly, start=args.start, seed=args.seed,
                  certify_policy=args.certify, echo=echo, fit_progress=FitProgress("ceres", None),
                  sim_progress=SimProgress(), fly_speed=args.fly_speed, retime_policy=args.retime,
                  bounds_budget_s=args.budget, homes=args.homes, landing=args.landing,
                  prediction=prediction, scheduler=args.scheduler)
    if args.json:
        write_json(summary, default=numpy_default)
    else:
        print("\n".join(summary_lines(summary, args.output)))
    return EXIT_OK if summary["ok"] else EXIT_NOT_CERTIFIED


def _add_fly(sub) -> None:
    p = sub.add_parser(
        "fly", help="fly a mission or a plan over MAVLink on a loopback dcdc-sitl harness",
        description="Start dcdc-sitl with one simulated PX4-like vehicle per agent (on the ground "
                    "at the mission's homes, or under a plan's start) and fly the whole mission "
                    "with dcdc-mavlink: arm, take-off, transits, the plan, landing, watched, with "
                    "the certified stop on a breach. To fly other vehicles (PX4 SITL, real ones) "
                    "use dcdc-mavlink directly (docs/mavlink.md). Exit status 0 when the flight "
                    "kept every assumption, 1 otherwise.")
    p.add_argument("plan", metavar="MISSION.npz|PLAN.npz",
                   help="a mission from `dcdc mission` or `dcdc run`, or a plan from `dcdc plan`")
    add_output(p, "FLIGHT.npz")
    p.add_argument("--summary", metavar="FLIGHT.json", help="default: beside the log")
    p.add_argument("--rate", type=float, default=50.0, help="setpoint rate, Hz (default 50)")
    add_flight_speed(p, "--speed", "the harness's clock: K simulated seconds per wall second (1 = real "
                                   "time), or 'lockstep' (default: as fast as the bridge keeps up, the "
                                   "same result however busy the machine is)")
    add_json(p, "print the bridge's summary as JSON")
    p.set_defaults(run=cmd_fly)


def cmd_fly(args: argparse.Namespace) -> int:
    from ..run import fly

    if not 1 <= args.rate <= 1000:
        raise UsageError(f"--rate {args.rate:g}: must be in [1, 1000] Hz")
    output = FilePath(args.output)
    summary_path = FilePath(args.summary) if args.summary else output.with_suffix(".json")
    echo = to_stderr if args.json else print
    summary = fly(args.plan, output, summary_path, rate_hz=args.rate, echo=echo, speed=args.speed)
    if args.json:
        write_json(summary)
    else:
        print(f"wrote {output} and {summary_path}")
    return EXIT_OK if summary.get("ok") else EXIT_NOT_CERTIFIED


def register(sub) -> None:
    """run, fly."""
    _add_run(sub)
    _add_fly(sub)
