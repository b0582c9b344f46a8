"""The ``dcdc`` command: ``dcdc <subcommand> ...``; ``dcdc --help`` lists them.

Exit status: 0 on success, 1 when a certificate does not hold, 2 on bad input
(the error goes to stderr).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from pathlib import Path as FilePath

import numpy as np

from . import _core
from .plan import PlanError, fit_plan
from .scenario import Scenario, ScenarioError, builtin_names, load_scenario

EXIT_OK = 0
EXIT_NOT_CERTIFIED = 1
EXIT_BAD_INPUT = 2


class UsageError(ValueError):
    """A command-line argument that cannot be used."""


def parse_times(spec: str, t0: float, tf: float) -> np.ndarray:
    """Times from 'START:STOP:STEP' (STOP included when on the grid), a comma
    list '0,15,30', or one number; all must lie in [t0, tf] seconds."""
    try:
        if ":" in spec:
            parts = [float(x) for x in spec.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not step > 0:
                raise UsageError(f"--times {spec}: STEP must be positive")
            count = int(np.floor((stop - start) / step + 1e-9)) + 1
            if count < 1:
                raise UsageError(f"--times {spec}: STOP is before START")
            times = start + step * np.arange(count)
        else:
            times = np.array([float(x) for x in spec.split(",")])
    except UsageError:
        raise
    except ValueError:
        raise UsageError(
            f"--times {spec!r}: expected START:STOP:STEP, a comma list or one number") from None
    if not np.all(np.isfinite(times)):
        raise UsageError(f"--times {spec}: times must be finite")
    bad = times[(times < t0 - 1e-12) | (times > tf + 1e-12)]
    if bad.size:
        worst = bad.max() if bad.max() > tf else bad.min()
        raise UsageError(f"--times {spec}: {worst:g} s is outside the scenario's [{t0:g}, {tf:g}] s")
    return np.clip(times, t0, tf)


def _load(source: str) -> Scenario:
    return load_scenario(source)


def cmd_validate(args: argparse.Namespace) -> int:
    scenario = _load(args.scenario)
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


def cmd_scenario(args: argparse.Namespace) -> int:
    scenario = _load(args.name)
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


def cmd_positions(args: argparse.Namespace) -> int:
    scenario = _load(args.scenario)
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


class _FitProgress:
    """Prints the fit's progress to stderr about twice a second (a fit that
    ends sooner prints nothing but its report)."""

    def __init__(self, method: str, total: int | None):
        self.method, self.total = method, total
        self.start = time.monotonic()
        self.last = self.start

    def __call__(self, iteration: int, cost: float) -> bool:
        now = time.monotonic()
        if now - self.last >= 0.5:
            self.last = now
            unit = "epoch" if self.method == "sgd" else "iteration"
            of = f"/{self.total}" if self.total else ""
            print(f"  {unit} {iteration}{of}: cost {cost:.3e} ({now - self.start:.1f} s)",
                  file=sys.stderr, flush=True)
        return True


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


def cmd_plan(args: argparse.Namespace) -> int:
    scenario = _load(args.scenario)
    if args.epochs < 0:
        raise UsageError(f"--epochs {args.epochs} must be >= 0")
    if not args.lr > 0:
        raise UsageError(f"--lr {args.lr:g} must be positive")
    progress = _FitProgress(args.method, args.epochs if args.method == "sgd" else None)
    print(f"fitting {scenario.team.size} agents of '{scenario.name}' ({args.method}, start "
          f"{args.start})...", file=sys.stderr)
    from .bounds import PlanNotCertified

    try:
        plan = fit_plan(scenario, method=args.method, start=args.start, seed=args.seed,
                        epochs=args.epochs, learning_rate=args.lr,
                        exact_projection=not args.clamp, progress=progress, certify=args.certify)
    except PlanNotCertified as error:
        print(f"dcdc plan: {error}; no plan written", file=sys.stderr)
        return EXIT_NOT_CERTIFIED
    plan.save(args.output)
    report = {k: v for k, v in plan.report.items() if k != "params"}
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(_report_lines(report)))
        print(f"wrote {args.output}")
    return EXIT_OK



def cmd_certify(args: argparse.Namespace) -> int:
    from .plan import load_plan

    plan = load_plan(args.plan)
    cert = plan.certify(args.delta, args.epsilon, args.segment)
    if args.json:
        json.dump(cert, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        verdict = "SAFE" if cert["safe"] else "NOT CERTIFIED"
        bound = cert["clearance_lower_bound_m"]
        print(f"{args.plan}: {verdict}")
        print(f"  guaranteed clearance (Chebyshev, desired positions, all t in "
              f"[{plan.t0:g}, {plan.tf:g}] s): >= {bound:.4f} m"
              f"{' (no pair came closer than this broad-phase threshold)' if cert['lower_bound_is_threshold'] else ''}")
        print(f"  required 2 (delta + epsilon) = 2 ({cert['delta_m']:g} + {cert['epsilon_m']:g}) "
              f"= {cert['required_m']:g} m")
        a, b = cert["worst_pair"]
        if a:
            print(f"  closest pair: agents {a} and {b} near t = {cert['worst_time_s']:.2f} s; sampled "
                  f"minimum {cert['sampled_min_m']:.4f} m (agents {cert['sampled_pair'][0]} and "
                  f"{cert['sampled_pair'][1]} at t = {cert['sampled_time_s']:.2f} s)")
        print(f"  containment: {'ok' if cert['containment_ok'] else 'VIOLATED'} (max violation "
              f"{cert['max_constraint_violation']:.1e})")
        print(f"  {cert['segments']} segments of {cert['segment_s']:.3g} s, largest interpolation "
              f"error bound {cert['max_interpolation_error_m']:.2e} m, {cert['seconds']:.3f} s")
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def _fmt_alpha(value) -> str:
    return "none" if value is None else f"{value:.4f}"


def _print_bounds(cert: dict, label: str) -> None:
    verdict = "SAFE for every admissible weight" if cert["safe"] else "NOT CERTIFIED"
    lo, hi = cert["alpha_range"]
    print(f"{label}: {verdict} (alpha in [{lo:.4g}, {hi:.4g}], {cert['mode']} alphas)")
    print(f"  guaranteed clearance over all admissible weights: >= {cert['clearance_lower_bound_m']:.4f} m "
          f"(witness weights reach {cert['clearance_upper_bound_m']:.4f} m)")
    print(f"  required 2 (delta + epsilon) = 2 ({cert['delta_m']:g} + {cert['epsilon_m']:g}) "
          f"= {cert['required_m']:g} m")
    a, b = cert["worst_pair"]
    if a:
        print(f"  closest pair: agents {a} and {b}")
    if not cert["safe"] and a:
        beta = cert["witness"]["beta"]
        parts = [f"{f}: " + ", ".join(f"{w:.3f}" for w in beta[str(f)].values())
                 for f in (a, b) if str(f) in beta]
        alphas = ", ".join(f"{k}: {v:.3f}" for k, v in cert["witness"]["alpha"].items())
        print(f"  witness weights: beta {'; '.join(parts) or '(leaders)'}; alpha {alphas}")
    for i, j in cert["uncertifiable_pairs"]:
        print(f"  followers {i} and {j} have the same leaders and bounds: no bound-based "
              f"certificate can separate them (DESIGN.md §2 item 3)")
    if not cert["decided"]:
        print("  the search budget ran out before the verdict was settled")
    print(f"  {cert['candidate_pairs']} candidate pairs, {cert['boxes']} boxes, {cert['seconds']:.3f} s")


def cmd_certify_bounds(args: argparse.Namespace) -> int:
    from .bounds import certify_bounds

    scenario = _load(args.scenario)
    cert = certify_bounds(scenario, args.mode, args.delta, args.epsilon, args.alpha_min, args.alpha_max)
    if args.json:
        json.dump(cert, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _print_bounds(cert, scenario.source)
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def cmd_alpha_min(args: argparse.Namespace) -> int:
    from .bounds import alpha_min

    scenario = _load(args.scenario)
    result = alpha_min(scenario, args.mode, args.step, args.delta, args.epsilon)
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return EXIT_OK if result["found"] else EXIT_NOT_CERTIFIED
    a, b = result["binding_pair"]
    if result["found"]:
        print(f"{scenario.source}: alpha_min = {result['alpha_min']:.4f} ({args.mode} alphas, "
              f"alpha_max = {result['alpha_max']:g}); binding pair: agents {a} and {b}")
    else:
        print(f"{scenario.source}: no alpha in (0, {result['alpha_max']:g}] certifies "
              f"({args.mode} alphas); closest pair: agents {a} and {b}")
    if "clearance_at_unit_alpha_m" in result:
        print(f"  proven clearance at alpha = 1: {result['clearance_at_unit_alpha_m']:.4f} m; distances "
              f"scale with alpha, so alpha_min = required / clearance = "
              f"{result['required_m']:g} / {result['clearance_at_unit_alpha_m']:.4f}")
    print(f"  the scenario's alpha_min (the paper's Table II for 'paper'): "
          f"{result['table_ii_alpha_min']:g}")
    print(f"  fast search: {result['evaluations']} certificate(s), {result['seconds']:.3f} s")
    if "scan" in result:
        scan = result["scan"]
        print(f"  paper's scan (step {scan['step']:g}, from alpha_max down): smallest passing "
              f"{_fmt_alpha(scan['scan_alpha_min'])} after {scan['scan_evaluations']} certificates in "
              f"{scan['scan_seconds']:.3f} s; the printed Algorithm 1 would return the first failure, "
              f"{_fmt_alpha(scan['first_failed'])}; fast search on the same grid: "
              f"{_fmt_alpha(scan['grid_alpha_min'])}")
    return EXIT_OK if result["found"] else EXIT_NOT_CERTIFIED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dcdc",
        description="Deep continuum deformation coordination of quadcopter teams. "
                    f"SCENARIO is a TOML file or a built-in name ({', '.join(builtin_names())}).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("validate", help="check a scenario's team and print a summary")
    p.add_argument("scenario", metavar="SCENARIO")
    p.set_defaults(run=cmd_validate)

    p = sub.add_parser("scenario", help="print a scenario (e.g. the built-in 'paper') as TOML")
    p.add_argument("name", metavar="SCENARIO")
    p.add_argument("-o", "--output", metavar="FILE", help="write to FILE instead of stdout")
    p.set_defaults(run=cmd_scenario)

    p = sub.add_parser(
        "positions",
        help="desired positions (or derivatives) of every agent from the reference weights",
        description="Plan-free preview: every follower keeps its reference weights and every "
                    "boundary leader a constant alpha (default 1, a rigid translation along the "
                    "path). Writes CSV (t_s, id, x, y, z) or NPZ (t, values (T, N, 3), agent_ids).")
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--times", metavar="SPEC",
                   help="START:STOP:STEP, a comma list, or one time, seconds "
                        "(default: 61 times over the scenario)")
    p.add_argument("--order", type=int, default=0,
                   help="time derivative: 0 position, 1 velocity, ..., 4 snap (default 0)")
    p.add_argument("--alpha", type=float, default=None,
                   help="uniform contraction of the boundary leaders (default 1)")
    p.add_argument("-o", "--output", metavar="FILE", help="FILE.csv or FILE.npz (default: CSV to stdout)")
    p.set_defaults(run=cmd_positions)

    p = sub.add_parser(
        "plan", help="fit the deformation weights and write a plan file",
        description="Fit the weights of every alpha and beta (B-spline control points) with "
                    "Ceres on the scenario's [fit] objective, or with the paper's projected SGD "
                    "(--method sgd) on its loss alone, and write PLAN.npz (parameters, scenario, "
                    "report). Prints the fit report.")
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("-o", "--output", metavar="PLAN.npz", required=True)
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
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(run=cmd_plan)

    p = sub.add_parser(
        "certify", help="prove that no two agents of a plan can collide (or say where)",
        description="The plan certificate: a guaranteed lower bound on the smallest Chebyshev "
                    "distance between any two agents' desired positions over the whole plan, "
                    "compared with 2 (delta + epsilon). Exit status 0 when safe, 1 when not "
                    "certified, 2 on bad input.")
    p.add_argument("plan", metavar="PLAN.npz")
    p.add_argument("--delta", type=float, default=None,
                   help="per-axis tracking error bound, m (default: the plan's scenario)")
    p.add_argument("--epsilon", type=float, default=None,
                   help="half-side of each vehicle's box, m (default: the plan's scenario)")
    p.add_argument("--segment", type=float, default=0.05,
                   help="segment length of the continuous-time bound, s (default 0.05)")
    p.add_argument("--json", action="store_true", help="print the certificate as one JSON object")
    p.set_defaults(run=cmd_certify)

    def bounds_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("scenario", metavar="SCENARIO")
        p.add_argument("--mode", choices=["uniform", "independent"], default="uniform",
                       help="uniform: one alpha for all boundary leaders (the paper's); independent: "
                            "each leader's own alpha, as a fitted plan has (default uniform)")
        p.add_argument("--delta", type=float, default=None, help="m (default: the scenario's)")
        p.add_argument("--epsilon", type=float, default=None, help="m (default: the scenario's)")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser(
        "certify-bounds", help="prove that no admissible weights of a team can collide (or say which)",
        description="The bounds certificate: for every choice of weights inside the team's bounds "
                    "(betas in their capped simplices, alpha in its range), every pair of desired "
                    "positions stays more than 2 (delta + epsilon) apart (Chebyshev), or the pair "
                    "and weights that break it. Exit status 0 when safe, 1 when not, 2 on bad input.")
    bounds_options(p)
    p.add_argument("--alpha-min", type=float, default=None, help="lower end of the alpha range "
                   "(default: the team's)")
    p.add_argument("--alpha-max", type=float, default=None, help="upper end (default: the team's)")
    p.set_defaults(run=cmd_certify_bounds)

    p = sub.add_parser(
        "alpha-min", help="the smallest contraction alpha the bounds certificate proves safe",
        description="The paper's Algorithm 1 done right: the smallest alpha_lo for which every "
                    "admissible weight with alpha in [alpha_lo, alpha_max] is safe, with the pair "
                    "that binds. The property is monotone, so the search is closed-form (uniform) or "
                    "a bisection (independent); --step also runs the paper's scan. Exit status 0 "
                    "when some alpha certifies, 1 when none does, 2 on bad input.")
    bounds_options(p)
    p.add_argument("--step", type=float, default=0.0,
                   help="also run the paper's scan from alpha_max down in steps of STEP")
    p.set_defaults(run=cmd_alpha_min)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (ScenarioError, UsageError, PlanError, _core.TeamError) as error:
        print(f"dcdc {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ValueError, IndexError) as error:
        # Bad input the core caught (a time outside a path, a bad size...).
        print(f"dcdc {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `dcdc positions paper | head`
        return EXIT_OK
    except OSError as error:
        print(f"dcdc {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
