"""``dcdc mission``: the whole flight of a plan, from the homes to the
landing spots, built and certified (docs/mission.md); and
:func:`certify_mission_main`, which ``dcdc certify`` calls when its input is
a mission file.

Bad input raises (dcdc.mission.MissionError, dcdc.PlanError: ValueErrors),
which the dispatcher reports with exit status 2.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..jsonsafe import jsonable
from ..mission.words import certificate_lines, stop_lines
from .common import EXIT_NOT_CERTIFIED, EXIT_OK, add_json, add_output, add_plan, write_json


def register(sub) -> None:
    from ..mission import ASSIGNMENTS

    p = sub.add_parser(
        "mission", help="the whole flight of a plan, from the homes to the landing, certified",
        description="Build every vehicle's whole timeline: on the ground at its home, a vertical "
                    "take-off, a straight transit to the plan's lead-in (staggered in altitude "
                    "where straight lines would come too close), the lead-in, the plan, the "
                    "lead-out, a transit to its landing spot and a vertical landing; assign the "
                    "homes and the landing spots to the agents; certify the whole mission in "
                    "continuous time (every pair more than 2 (delta + epsilon) apart, the ground, "
                    "the obstacles and the geofence) and write MISSION.npz. Prints each phase "
                    "with its duration and its certified clearance. Exit status 0 when "
                    "certified, 1 when not (nothing written unless --force), 2 on bad input.")
    add_plan(p)
    p.add_argument("--homes", required=True, metavar="HOMES",
                   help="grid:SPACING (a near-square grid dcdc lays out for the team, SPACING m "
                        "apart, centred under the formation's start) or a CSV file of x,y[,z] or "
                        "id,x,y[,z] rows (ENU metres)")
    add_output(p, "MISSION.npz")
    p.add_argument("--landing", default="homes", metavar="homes|PADS.csv",
                   help="land on the homes (default, assigned again from where the plan ends) or "
                        "on the pads of a CSV file (at least one per agent)")
    p.add_argument("--assign", choices=ASSIGNMENTS, default="squares",
                   help="which home serves which agent: least sum of squared distances "
                        "(default), least longest distance (bottleneck), or the home whose id is "
                        "the agent's (by-id); the landing is assigned the same way")
    p.add_argument("--transit-speed", type=float, default=None, metavar="M/S",
                   help="peak horizontal speed of the transits (default 5 m/s, within the "
                        "vehicle profile's limit)")
    p.add_argument("--climb-speed", type=float, default=None, metavar="M/S",
                   help="peak vertical speed of the take-off (default 2 m/s, within the "
                        "profile's limit)")
    p.add_argument("--segment", type=float, default=None, metavar="SECONDS",
                   help="certificate segment length off the plan (default automatic: an "
                        "interpolation error of at most 5 mm per vehicle)")
    p.add_argument("--force", action="store_true",
                   help="write the mission even when it does not certify (exit status 1)")
    add_json(p, "print the result as one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..mission import MissionOptions, build_mission
    from ..plan import load_plan

    plan = load_plan(args.plan)
    options = MissionOptions(assignment=args.assign, transit_speed_ms=args.transit_speed,
                             climb_speed_ms=args.climb_speed, segment_s=args.segment)
    mission = build_mission(plan, args.homes, args.landing, options)
    cert = mission.certificate
    written = bool(cert["safe"] or args.force)
    if written:
        mission.save(args.output)
    if args.json:
        out = {"plan": args.plan, "output": args.output, "written": written,
               "agents": mission.n, "duration_s": mission.duration_s,
               "homes": _spots(mission.homes, mission.home_of, mission.agent_ids),
               "landing": _spots(mission.pads, mission.pad_of, mission.agent_ids),
               "takeoff_layers": mission.takeoff_layers, "landing_layers": mission.landing_layers,
               "options": mission.options, "notes": mission.notes,
               "phases": [{"phase": n, "t_start_s": a, "t_end_s": b} for n, a, b in mission.phases],
               "certificate": cert}
        write_json(jsonable(out))
    else:
        o = mission.options
        print(f"mission of {args.plan}: {mission.n} agents of '{plan.scenario.name}', "
              f"{mission.duration_s:.2f} s from the first take-off to the last landing")
        print(f"  homes: {mission.homes.describe()}, assigned by {_method(o['assignment'])}")
        pads = "the homes" if args.landing == "homes" else mission.pads.describe()
        print(f"  landing: on {pads}, assigned by {_method(o['landing_assignment'])}")
        print(f"  speeds: climb {o['climb_speed_ms']:g} m/s, descent {o['descent_speed_ms']:g} m/s, "
              f"transit {o['transit_speed_ms']:g} m/s at {o['accel_ms2']:g} m/s^2 (peaks, profile "
              f"'{o['profile']}')")
        for note in mission.notes:
            print(f"  {note}")
        for line in certificate_lines(cert, mission):
            print(line)
        if written:
            print(f"wrote {args.output}")
        else:
            print("not written: the mission does not certify (--force writes it anyway)")
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def certify_mission_main(args: argparse.Namespace) -> int:
    """``dcdc certify MISSION.npz``: the certificate of the whole mission,
    then the stop-and-land certificate (dcdc.mission.stop; under "stop" in
    the JSON) and the failure certificates (dcdc.mission.failures, under
    "failures"); neither changes the exit status, which is the mission's.
    Reads args.plan (the file), args.delta, args.epsilon, args.segment
    (both the plan's segments and the other phases'), args.json."""
    from ..mission import certify_mission, load_mission
    from ..mission.stop import certify_stops

    mission = load_mission(args.plan)
    cert = certify_mission(mission, args.delta, args.epsilon, segment_s=args.segment,
                           plan_segment_s=args.segment)
    stop = certify_stops(mission, args.delta, args.epsilon)
    from ..mission.words import failure_lines

    failures = failures_for(args, mission, stop)
    if args.json:
        write_json(jsonable(dict(cert, stop=stop, failures=failures)))
    else:
        print(f"{args.plan}: {'SAFE' if cert['safe'] else 'NOT CERTIFIED'}")
        for line in certificate_lines(cert, mission) + stop_lines(stop) + failure_lines(failures):
            print(line)
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def failures_for(args: argparse.Namespace, mission, stop: dict) -> list[dict]:
    """``dcdc certify MISSION.npz``'s failure certificates (args.failures,
    args.failure_latency), one per kind."""
    from ..mission.failures import KINDS, FailureModel, certify_failures

    kinds = getattr(args, "failures", "auto")
    if kinds == "none":
        return []
    if kinds == "all":
        kinds = list(KINDS)
    elif kinds == "auto":
        ardupilot = mission.plan.scenario.profile().controller == "ardupilot"
        kinds = ["ardupilot-link-loss" if ardupilot else "px4-link-loss", "operator-stop"]
    latency = getattr(args, "failure_latency", None)
    model = FailureModel() if latency is None else FailureModel(latency_s=latency)
    from dataclasses import replace

    return [certify_failures(mission, stop, replace(model, kind=k), args.delta, args.epsilon)
            for k in kinds]


def is_mission_file(path: str) -> bool:
    """Whether `path` is a mission file (for ``dcdc certify`` to choose)."""
    from ..mission import MISSION_FORMAT
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            return "format" in data.files and str(data["format"]) == MISSION_FORMAT
    except (OSError, ValueError):
        return False


def _method(name: str) -> str:
    return {"squares": "least sum of squared distances", "bottleneck":
            "least longest distance (bottleneck)", "by-id": "id"}[name]


def _spots(spots, of, agent_ids) -> dict[str, Any]:
    return {"source": spots.source, "layout": spots.layout,
            "positions_enu": spots.positions_enu, "ids": spots.ids,
            "of_agent": {int(a): int(spots.ids[k]) for a, k in zip(agent_ids, of)}}
