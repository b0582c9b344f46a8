"""``dcdc plan`` and ``dcdc retime``: fit a scenario's weights into a plan
file, and fly a plan slower or faster."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..plan import fit_plan
from ..scenario import load_scenario
from .common import (EXIT_OK, FitProgress, Refused, UsageError, add_json, add_output, add_plan,
                     add_scenario, write_json)


def _report_lines(report: dict) -> list[str]:
    lines = [
        f"fit: {report['method']} ({report['linear_solver']}), {report['termination']}"
        f"{' (converged)' if report['converged'] else ''} after {report['iterations']} "
        f"{'epochs' if report['method'] == 'sgd' else 'iterations'} in {report['seconds']:.3f} s",
        f"  paper loss (mean over 601 times, m^2): {report['paper_loss_before']:.3e} -> "
        f"{report['paper_loss']:.3e}",
    ]
    for name, term in report["terms"].items():
        lines.append(f"  {name:<11} weight {term['weight']:<8g} {term['before']:.3e} -> {term['after']:.3e}")
    violation = report["max_constraint_violation"]
    lines.append(f"  constraints: max violation {violation:.1e} "
                 f"({'bounds and sums hold' if violation <= 1e-12 else 'VIOLATED'})")
    if not report["converged"]:
        lines.append(f"  solver: {report['message']}")
    certification = report.get("certification")
    if certification:
        cert = certification["certificate"]
        lines.append(f"  certificate: {certification['action']}; clearance >= "
                     f"{cert['clearance_lower_bound_m']:.4f} m vs required {cert['required_m']:g} m")
    return lines


def _with_penalty(scenario):
    """--feasible penalty: the scenario with the profile's limits as a term
    of the fit, and what it says about them."""
    from ..feasibility import penalty_term, with_penalty

    scenario = with_penalty(scenario)
    fit = scenario.fit
    print(f"  with the '{scenario.profile().name}' profile's limits as a penalty (weight "
          f"{fit['feasibility_weight']:g}, margin {fit['feasibility_margin']:g}, every "
          f"{fit['feasibility_dt']:g} s)", file=sys.stderr)
    _, skipped = penalty_term(scenario, fit["feasibility_weight"], fit["feasibility_margin"],
                              fit["feasibility_dt"])
    if skipped > 0:
        print(f"  the path itself (the core leader's d(t)) is beyond the limits at {skipped:.0%} "
              f"of the times: no weights can help there, the penalty leaves them out, and "
              f"retiming (the fallback) takes care of them", file=sys.stderr)
    return scenario


def _within_limits(plan, penalty: bool):
    """--feasible: the plan retimed by the smallest factor that keeps it
    within its profile's limits (none needed: the plan itself)."""
    from ..feasibility import beyond_lines, feasibility, feasible_factor
    from ..retime import retime

    name = plan.scenario.profile().name
    if penalty:
        report = feasibility(plan)
        if report["feasible"]:
            print(f"  the fitted plan is within the '{name}' profile's limits", file=sys.stderr)
        else:
            print("\n".join(beyond_lines(plan, report)), file=sys.stderr)
    factor = feasible_factor(plan)
    if factor is None:
        raise Refused(f"beyond the '{name}' profile's limits even retimed x64; no plan written",
                      kind="not_feasible")
    if factor != 1.0:
        print(f"retimed x{factor:g} ({plan.tf - plan.t0:g} s -> {(plan.tf - plan.t0) * factor:.1f} s) "
              f"to keep within the '{name}' profile's limits", file=sys.stderr)
        plan = retime(plan, factor)
    return plan


def _add_plan(sub) -> None:
    p = sub.add_parser(
        "plan", help="fit the deformation weights and write a plan file",
        description="Fit the weights of every alpha and beta (B-spline control points) with "
                    "Ceres on the scenario's [fit] objective, or with the paper's projected SGD "
                    "(--method sgd) on its loss alone, and write PLAN.npz (parameters, scenario, "
                    "report). Prints the fit report.")
    add_scenario(p)
    add_output(p, "PLAN.npz")
    p.add_argument("--method", choices=["ceres", "sgd"], default="ceres")
    p.add_argument("--epochs", type=int, default=6000, help="sgd: epochs (default 6000, the paper's)")
    p.add_argument("--lr", type=float, default=0.01, help="sgd: learning rate (default 0.01)")
    p.add_argument("--clamp", action="store_true",
                   help="sgd: clamp each weight into its bounds instead of projecting (loses sum = 1)")
    p.add_argument("--start", choices=["reference", "random"], default="reference",
                   help="initial weights (default: the team's reference weights)")
    p.add_argument("--seed", type=int, default=0, help="seed of --start random")
    p.add_argument("--certify", choices=["off", "report", "reject", "repair"], default="off",
                   help="run the plan certificate after the fit: report it, reject an uncertified "
                        "plan (exit 1, nothing written), or repair it by refitting with alpha_min "
                        "raised to the bounds certificate's (default off)")
    p.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                   help="retime the fitted plan to last this long (the same geometry, slower or "
                        "faster; dcdc retime)")
    p.add_argument("--feasible", nargs="?", const="retime", choices=["retime", "penalty"],
                   default=None,
                   help="keep within the vehicle profile's tilt, thrust and speed limits: 'retime' "
                        "(the default) retimes the fitted plan by the smallest factor that does; "
                        "'penalty' fits with the limits' penalty on the weights ([fit] "
                        "feasibility_weight, 100 if unset), so followers keep within them where "
                        "the leaders allow, and retimes what is still beyond (exit 1 if nothing "
                        "up to x64 does)")
    add_json(p, "print the report as one JSON object")
    p.set_defaults(run=cmd_plan)


def cmd_plan(args: argparse.Namespace) -> int:
    if args.duration is not None and args.feasible:
        raise UsageError("--duration and --feasible both set the plan's duration: give one")
    scenario = load_scenario(args.scenario)
    if args.epochs < 0:
        raise UsageError(f"--epochs {args.epochs} must be >= 0")
    if not args.lr > 0:
        raise UsageError(f"--lr {args.lr:g} must be positive")
    progress = FitProgress(args.method, args.epochs if args.method == "sgd" else None)
    print(f"fitting {scenario.team.size} agents of '{scenario.name}' ({args.method}, start "
          f"{args.start})...", file=sys.stderr)
    from ..bounds import PlanNotCertified

    if args.feasible == "penalty":
        if args.method != "ceres":
            raise UsageError("--feasible penalty is a term of the ceres fit; --method sgd has none")
        scenario = _with_penalty(scenario)
    try:
        plan = fit_plan(scenario, method=args.method, start=args.start, seed=args.seed,
                        epochs=args.epochs, learning_rate=args.lr,
                        exact_projection=not args.clamp, progress=progress, certify=args.certify)
    except PlanNotCertified as error:
        raise Refused(f"{error}; no plan written") from None
    if args.feasible:
        plan = _within_limits(plan, args.feasible == "penalty")
    if args.duration is not None:
        from ..retime import factor_for_duration, retime

        try:
            plan = retime(plan, factor_for_duration(plan, args.duration))
        except ValueError as error:
            raise UsageError(f"--duration {args.duration:g}: {error}") from None
    plan.save(args.output)
    from ..feasibility import feasibility, feasibility_lines

    report = {k: v for k, v in plan.report.items() if k != "params"}
    report["feasibility"] = feasibility(plan)
    if args.json:
        write_json(report)
    else:
        print("\n".join(_report_lines(report) + feasibility_lines(report["feasibility"])))
        print(f"wrote {args.output}")
    return EXIT_OK


def _add_retime(sub) -> None:
    p = sub.add_parser(
        "retime", help="the same plan flown K times slower (or faster)",
        description="Write the plan with its time scaled by K (t' = K t): the same geometry and "
                    "the same pairs at the same distances, so the same certified clearance; "
                    "velocities / K, accelerations / K^2. Prints the old and new duration and "
                    "peak speed.")
    add_plan(p)
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--factor", type=float, metavar="K", help="K > 1 slower, K < 1 faster")
    group.add_argument("--duration", type=float, metavar="SECONDS", help="the new plan's length")
    add_output(p, "OUT.npz")
    add_json(p, "print the result as one JSON object")
    p.set_defaults(run=cmd_retime)


def cmd_retime(args: argparse.Namespace) -> int:
    from ..plan import load_plan
    from ..retime import check_factor, factor_for_duration, retime

    plan = load_plan(args.plan)
    try:
        factor = (factor_for_duration(plan, args.duration) if args.duration is not None
                  else check_factor(args.factor))
        out = retime(plan, factor)
    except ValueError as error:
        raise UsageError(str(error)) from None
    out.save(args.output)

    def peak_speed(p):
        t = np.linspace(p.t0, p.tf, 601)
        return float(np.linalg.norm(p.derivative(t, 1), axis=2).max())

    result = {"input": args.plan, "output": args.output, "factor": factor,
              "duration_s": [plan.tf - plan.t0, out.tf - out.t0],
              "peak_speed_mps": [peak_speed(plan), peak_speed(out)],
              "total_factor": out.time_scale}
    if args.json:
        write_json(result)
    else:
        print(f"{args.plan}: x{factor:g}: {plan.tf - plan.t0:g} s -> {out.tf - out.t0:g} s, peak speed "
              f"{result['peak_speed_mps'][0]:.2f} -> {result['peak_speed_mps'][1]:.2f} m/s "
              f"(same geometry, same certified clearance)")
        print(f"wrote {args.output}")
    return EXIT_OK


def register(sub) -> None:
    """plan, retime."""
    _add_plan(sub)
    _add_retime(sub)
