"""``dcdc validate``, ``dcdc scenario``, ``dcdc positions``: a scenario's team,
its text, and its plan-free preview."""

from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path as FilePath

import numpy as np

from .. import _core
from ..scenario import Scenario, builtin_names, load_scenario
from .common import EXIT_OK, UsageError, add_output, add_scenario, parse_times


def _add_validate(sub) -> None:
    p = sub.add_parser("validate", help="check a scenario's team and print a summary")
    add_scenario(p)
    p.set_defaults(run=cmd_validate)


def cmd_validate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    team = scenario.team
    print(f"{scenario.source}: valid team '{scenario.name}'")
    print(team.summary(), end="")
    print(f"  path: {scenario.path.describe()}")
    print(f"  time: [{scenario.t0:g}, {scenario.tf:g}] s; weights: degree-{scenario.degree} "
          f"B-splines, {scenario.control_points} control points each")
    print(f"  safety: delta = {scenario.delta_m:g} m, epsilon = {scenario.epsilon_m:g} m, "
          f"required Chebyshev distance 2 (delta + epsilon) = {scenario.required_m:g} m")
    for warning in team.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return EXIT_OK


def _add_scenario(sub) -> None:
    p = sub.add_parser("scenario", help="print a scenario (e.g. the built-in 'paper') as TOML")
    add_scenario(p, dest="name")
    add_output(p, "FILE", required=False, help="write to FILE instead of stdout")
    p.set_defaults(run=cmd_scenario)


def cmd_scenario(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.name)
    # A built-in scenario is printed as written, with its comments; it loads
    # back to the same scenario (tested). Other files are normalised.
    text = scenario.text if args.name in builtin_names() else scenario.to_toml()
    if args.output:
        FilePath(args.output).write_text(text, encoding="utf-8")
        print(f"wrote {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return EXIT_OK


_ORDER_NAMES = ["position", "velocity", "acceleration", "jerk", "snap"]
_ORDER_UNITS = ["m", "m/s", "m/s^2", "m/s^3", "m/s^4"]


def preview_parameters(scenario: Scenario, deformation: _core.Deformation,
                       alpha: float | None) -> np.ndarray:
    """Plan-free weights: the reference weights, and alpha (default 1,
    clamped into the team's bounds) constant for every boundary leader."""
    params = deformation.reference_parameters()
    if alpha is not None:
        team = scenario.team
        if not team.alpha_min <= alpha <= team.alpha_max:
            raise UsageError(f"--alpha {alpha:g} is outside the team's "
                             f"[{team.alpha_min:g}, {team.alpha_max:g}]")
        n = deformation.basis.num_control_points
        for slot in range(len(team.boundary_leaders)):
            offset = deformation.alpha_offset(slot)
            params[offset:offset + n] = alpha
    return params


def _add_positions(sub) -> None:
    p = sub.add_parser(
        "positions",
        help="desired positions (or derivatives) of every agent from the reference weights",
        description="Plan-free preview: every follower keeps its reference weights and every "
                    "boundary leader a constant alpha (default 1, a rigid translation along the "
                    "path). Writes CSV (t_s, id, x, y, z) or NPZ (t, values (T, N, 3), agent_ids).")
    add_scenario(p)
    p.add_argument("--times", metavar="SPEC",
                   help="START:STOP:STEP, a comma list, or one time, seconds "
                        "(default: 61 times over the scenario)")
    p.add_argument("--order", type=int, default=0,
                   help="time derivative: 0 position, 1 velocity, ..., 4 snap (default 0)")
    p.add_argument("--alpha", type=float, default=None,
                   help="uniform contraction of the boundary leaders (default 1)")
    add_output(p, "FILE", required=False, help="FILE.csv or FILE.npz (default: CSV to stdout)")
    p.set_defaults(run=cmd_positions)


def cmd_positions(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if not 0 <= args.order <= 4:
        raise UsageError(f"--order {args.order}: must be 0 (position) to 4 (snap)")
    times = parse_times(args.times, scenario.t0, scenario.tf) if args.times else \
        np.linspace(scenario.t0, scenario.tf, 61)
    deformation = scenario.deformation()
    params = preview_parameters(scenario, deformation, args.alpha)
    values = deformation.derivative(params, times, args.order)
    ids = np.array(scenario.team.agent_ids)
    name = _ORDER_NAMES[args.order]
    output = args.output
    if output and output.endswith(".npz"):
        np.savez(output, t=times, values=values, agent_ids=ids, order=args.order,
                 quantity=name, unit=_ORDER_UNITS[args.order], scenario=scenario.to_toml())
    else:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        unit = _ORDER_UNITS[args.order].replace("/", "_per_").replace("^", "")
        writer.writerow(["t_s", "id", f"x_{unit}", f"y_{unit}", f"z_{unit}"])
        for k, t in enumerate(times):
            for i, agent in enumerate(ids):
                writer.writerow([f"{t:.6g}", agent] + [f"{v:.9g}" for v in values[k, i]])
        if output:
            FilePath(output).write_text(buffer.getvalue(), encoding="utf-8")
        else:
            sys.stdout.write(buffer.getvalue())
    if output:
        print(f"wrote {name} of {len(ids)} agents at {len(times)} times "
              f"({times[0]:g} to {times[-1]:g} s, {_ORDER_UNITS[args.order]}) to {output}",
              file=sys.stderr)
    return EXIT_OK


def register(sub) -> None:
    """validate, scenario, positions."""
    _add_validate(sub)
    _add_scenario(sub)
    _add_positions(sub)
