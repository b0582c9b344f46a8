"""The ``dcdc`` command: ``dcdc <subcommand> ...``; ``dcdc --help`` lists them.

Exit status: 0 on success, 1 when a certificate does not hold, 2 on bad input
(the error goes to stderr).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from pathlib import Path as FilePath

import numpy as np

from . import _core
from .run import BOUNDS_BUDGET_S
from .plan import PlanError, fit_plan
from .scenario import Scenario, ScenarioError, builtin_names, load_scenario

EXIT_OK = 0
EXIT_NOT_CERTIFIED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130  # Ctrl-C, after the partial answer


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
    if args.duration is not None and args.feasible:
        raise UsageError("--duration and --feasible both set the plan's duration: give one")
    scenario = _load(args.scenario)
    if args.epochs < 0:
        raise UsageError(f"--epochs {args.epochs} must be >= 0")
    if not args.lr > 0:
        raise UsageError(f"--lr {args.lr:g} must be positive")
    progress = _FitProgress(args.method, args.epochs if args.method == "sgd" else None)
    print(f"fitting {scenario.team.size} agents of '{scenario.name}' ({args.method}, start "
          f"{args.start})...", file=sys.stderr)
    from .bounds import PlanNotCertified

    if args.feasible == "penalty":
        if args.method != "ceres":
            raise UsageError("--feasible penalty is a term of the ceres fit; --method sgd has none")
        from .feasibility import penalty_term, with_penalty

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
    try:
        plan = fit_plan(scenario, method=args.method, start=args.start, seed=args.seed,
                        epochs=args.epochs, learning_rate=args.lr,
                        exact_projection=not args.clamp, progress=progress, certify=args.certify)
    except PlanNotCertified as error:
        print(f"dcdc plan: {error}; no plan written", file=sys.stderr)
        return EXIT_NOT_CERTIFIED
    if args.feasible:
        from .feasibility import beyond_lines, feasibility, feasible_factor
        from .retime import retime

        name = plan.scenario.profile().name
        if args.feasible == "penalty":
            report = feasibility(plan)
            if report["feasible"]:
                print(f"  the fitted plan is within the '{name}' profile's limits", file=sys.stderr)
            else:
                print("\n".join(beyond_lines(plan, report)), file=sys.stderr)
        factor = feasible_factor(plan)
        if factor is None:
            print(f"dcdc plan: beyond the '{name}' profile's limits even retimed x64; no plan written",
                  file=sys.stderr)
            return EXIT_NOT_CERTIFIED
        if factor != 1.0:
            print(f"retimed x{factor:g} ({plan.tf - plan.t0:g} s -> {(plan.tf - plan.t0) * factor:.1f} s) "
                  f"to keep within the '{name}' profile's limits", file=sys.stderr)
            plan = retime(plan, factor)
    if args.duration is not None:
        from .retime import factor_for_duration, retime

        try:
            plan = retime(plan, factor_for_duration(plan, args.duration))
        except ValueError as error:
            raise UsageError(f"--duration {args.duration:g}: {error}") from None
    plan.save(args.output)
    from .feasibility import feasibility, feasibility_lines

    report = {k: v for k, v in plan.report.items() if k != "params"}
    report["feasibility"] = feasibility(plan)
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(_report_lines(report) + feasibility_lines(report["feasibility"])))
        print(f"wrote {args.output}")
    return EXIT_OK



def cmd_retime(args: argparse.Namespace) -> int:
    from .plan import load_plan
    from .retime import check_factor, factor_for_duration, retime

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
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"{args.plan}: x{factor:g}: {plan.tf - plan.t0:g} s -> {out.tf - out.t0:g} s, peak speed "
              f"{result['peak_speed_mps'][0]:.2f} -> {result['peak_speed_mps'][1]:.2f} m/s "
              f"(same geometry, same certified clearance)")
        print(f"wrote {args.output}")
    return EXIT_OK


def cmd_certify(args: argparse.Namespace) -> int:
    from .plan import load_plan

    plan = load_plan(args.plan)
    cert = plan.certify(args.delta, args.epsilon, args.segment)
    from .feasibility import feasibility, feasibility_lines

    cert["feasibility"] = feasibility(plan)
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
        from .obstacles import certificate_lines

        for line in certificate_lines(cert, plan.scenario.obstacles, plan.scenario.geofence is not None):
            print(line)
        print(f"  {cert['segments']} segments of {cert['segment_s']:.3g} s, largest interpolation "
              f"error bound {cert['max_interpolation_error_m']:.2e} m, {cert['seconds']:.3f} s")
        print("\n".join(feasibility_lines(cert["feasibility"])))
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def _fmt_alpha(value) -> str:
    return "none" if value is None else f"{value:.4f}"


def _print_bounds(cert: dict, label: str) -> None:
    from .bounds import bounds_verdict_line

    lo, hi = cert["alpha_range"]
    print(f"{label}: {bounds_verdict_line(cert)}")
    print(f"  covers every admissible weight with alpha in [{lo:.4g}, {hi:.4g}] ({cert['mode']} alphas)")
    print(f"  required 2 (delta + epsilon) = 2 ({cert['delta_m']:g} + {cert['epsilon_m']:g}) "
          f"= {cert['required_m']:g} m")
    a, b = cert["worst_pair"]
    if not cert["safe"] and a:
        beta = cert["witness"]["beta"]
        parts = [f"{f}: " + ", ".join(f"{w:.3f}" for w in beta[str(f)].values())
                 for f in (a, b) if str(f) in beta]
        alphas = ", ".join(f"{k}: {v:.3f}" for k, v in cert["witness"]["alpha"].items())
        print(f"  witness weights: beta {'; '.join(parts) or '(leaders)'}; alpha {alphas}")
    for i, j in cert["uncertifiable_pairs"]:
        print(f"  followers {i} and {j} have the same leaders and bounds: no bound-based "
              f"certificate can separate them (DESIGN.md §2 item 3)")
    print(f"  {cert['candidate_pairs']:,} candidate pairs, {cert['boxes']:,} boxes, {cert['seconds']:.3f} s "
          f"(search {cert['stopped']})")


def _bounds_search_args(args: argparse.Namespace) -> dict:
    from .bounds import progress_printer

    return {"budget_s": args.budget,
            "progress": progress_printer(lambda text: print(text, file=sys.stderr, flush=True))}


def cmd_certify_bounds(args: argparse.Namespace) -> int:
    from .bounds import certify_bounds

    scenario = _load(args.scenario)
    cert = certify_bounds(scenario, args.mode, args.delta, args.epsilon, args.alpha_min, args.alpha_max,
                          **_bounds_search_args(args))
    if args.json:
        json.dump(cert, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _print_bounds(cert, scenario.source)
    if cert["stopped"] == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def cmd_alpha_min(args: argparse.Namespace) -> int:
    from .bounds import alpha_min

    scenario = _load(args.scenario)
    result = alpha_min(scenario, args.mode, args.step, args.delta, args.epsilon, **_bounds_search_args(args))
    interrupted = result["certificate"]["stopped"] == "interrupted"
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return EXIT_INTERRUPTED if interrupted else EXIT_OK if result["found"] else EXIT_NOT_CERTIFIED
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


class _SimProgress:
    """Prints the simulated time to stderr about twice a second of wall time,
    with the wall time since this simulation began (a simulation that
    starts over, or one of another length, begins anew)."""

    def __init__(self):
        self.start = time.monotonic()
        self.last = self.start
        self.t = -math.inf
        self.end = None

    def __call__(self, t: float, end: float) -> bool:
        now = time.monotonic()
        if end != self.end or t < self.t:
            self.start = self.last = now
            self.end = end
        self.t = t
        if now - self.last >= 0.5:
            self.last = now
            print(f"  t = {t:.1f} / {end:.1f} s ({now - self.start:.1f} s)", file=sys.stderr, flush=True)
        return True


def _simulation_lines(path: str, s: dict) -> list[str]:
    held = "HELD" if s["certificate_held"] else "DID NOT HOLD"
    dist = s["min_actual_distance_m"]
    lines = [
        f"{path}: {s['agents']} vehicles, {s['controller']} at {s['rate_hz']:g} Hz, "
        f"{s['duration_s']:g} s from a {s['start']} start{'' if s['completed'] else ' (STOPPED EARLY)'}",
        f"  tracking error (per axis, after {s['settle_s']:g} s): max {s['max_tracking_error_m']:.3e} m "
        f"(agent {s['max_tracking_error_agent']} at t = {s['max_tracking_error_time_s']:.2f} s) "
        f"{'<=' if s['tracking_within_delta'] else '>'} delta = {s['delta_m']:g} m",
        f"  closest vehicles (Chebyshev, actual): "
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


def cmd_simulate(args: argparse.Namespace) -> int:
    from .plan import load_plan
    from .simulate import simulate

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
    from .profiles import profile as make_profile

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
                      rotor_failures=failures, lost_vehicles=losses, progress=_SimProgress())
    result.save(args.output)
    figures = []
    if args.figures:
        from .figures import write_figures

        figures = write_figures(result, args.figures, plan=plan, agent=args.agent)
    summary = dict(result.summary, output=args.output, figures=[str(f) for f in figures])
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(_simulation_lines(args.plan, summary)))
        print(f"wrote {args.output}" + (f" and {len(figures)} figures in {args.figures}" if figures else ""))
    if args.strict and not summary["certificate_held"]:
        return EXIT_NOT_CERTIFIED
    return EXIT_OK


def cmd_report_figures(args: argparse.Namespace) -> int:
    from .figures import write_figures
    from .plan import load_plan
    from .simulate import load_result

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


def cmd_report(args: argparse.Namespace) -> int:
    from .report import write_report

    folder = FilePath(args.dir)
    if not (folder / "plan.npz").exists():
        raise UsageError(f"{folder}: no plan.npz (an output folder of dcdc run, or of dcdc plan -o DIR/plan.npz)")
    path = write_report(folder, output=args.output, agent=args.agent)
    print(path)
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from .run import numpy_default, run, summary_lines

    scenario = _load(args.scenario)
    echo = (lambda text: print(text, file=sys.stderr, flush=True)) if args.json else \
        (lambda text: print(text, flush=True))
    fit_progress = _FitProgress("ceres", None)
    summary = run(scenario, args.output, fly_plan=not args.no_fly, start=args.start, seed=args.seed,
                  certify_policy=args.certify, echo=echo, fit_progress=fit_progress,
                  sim_progress=_SimProgress(), fly_speed=args.fly_speed, retime_policy=args.retime,
                  bounds_budget_s=args.budget)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=numpy_default)
        sys.stdout.write("\n")
    else:
        print("\n".join(summary_lines(summary, args.output)))
    return EXIT_OK if summary["ok"] else EXIT_NOT_CERTIFIED


def positive_seconds(text: str) -> float:
    """--budget: a positive number of seconds."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text}: must be a positive number of seconds")
    return value


def flight_speed(text: str) -> float | None:
    """--speed / --fly-speed: a positive number, or 'lockstep' (None)."""
    if text == "lockstep":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'lockstep', got {text!r}") from None
    if not 0.01 <= value <= 1000:
        raise argparse.ArgumentTypeError(f"{text}: must be in [0.01, 1000] or 'lockstep'")
    return value


def cmd_fly(args: argparse.Namespace) -> int:
    from .run import fly

    if not 1 <= args.rate <= 1000:
        raise UsageError(f"--rate {args.rate:g}: must be in [1, 1000] Hz")
    output = FilePath(args.output)
    summary_path = FilePath(args.summary) if args.summary else output.with_suffix(".json")
    echo = (lambda text: print(text, file=sys.stderr, flush=True)) if args.json else print
    summary = fly(args.plan, output, summary_path, rate_hz=args.rate, echo=echo, speed=args.speed)
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"wrote {output} and {summary_path}")
    return EXIT_OK if summary.get("ok") else EXIT_NOT_CERTIFIED


# ---------------------------------------------------------------- dcdc campaign

def _numbers(text: str, count: tuple[int, ...], what: str) -> list[float]:
    """`count` comma-separated finite numbers (argparse type helper)."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in count or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return values


def _wind(text: str) -> list[float]:
    return _numbers(text, (2,), "MEAN_MS,GUST_MS (e.g. 3,1.5)")


def _rotor_failure(text: str) -> list[float]:
    return _numbers(text, (1, 2), "P or P,EFFICIENCY (e.g. 0.001 or 0.001,0.5)")


class _CampaignProgress:
    """A progress bar on stderr: rewritten in place on a terminal, a line
    every few seconds otherwise."""

    def __init__(self, total_new: int):
        self.start = time.monotonic()
        self.last = 0.0
        self.new = 0
        self.total_new = total_new
        self.exceeded = self.broken = 0
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, records: list) -> None:
        self.new += len(records)
        self.exceeded += sum(r["delta_exceeded"] for r in records)
        self.broken += sum(r["separation_broken"] for r in records)
        now = time.monotonic()
        if not (self.tty or now - self.last >= 5.0 or done == total):
            return
        self.last = now
        elapsed = now - self.start
        rate = self.new / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.inf
        width = 30
        bar = "#" * round(width * done / total) + "-" * (width - round(width * done / total))
        line = (f"  [{bar}] {done}/{total} runs, {rate:.2f} runs/s, ETA {eta:.0f} s; "
                f"delta exceeded {self.exceeded}, separation broken {self.broken} (of {self.new} new)")
        print(("\r" + line) if self.tty else line, end="" if self.tty and done < total else "\n",
              file=sys.stderr, flush=True)


def _campaign_lines(result: dict, out_dir: str) -> list[str]:
    def p(name: str, what: str) -> str:
        lo, hi = result[f"p_{name}_ci"]
        value = result[f"p_{name}"]
        return (f"  {what} in {result[f'{name}_runs']} of {result['runs']} runs: p = "
                f"{'-' if value is None else f'{value:.4f}'} [{lo:.4f}, {hi:.4f}] "
                f"({100 * result['confidence']:g}% Clopper-Pearson)")

    def q(block: dict, key: str) -> str:
        value = (block.get("quantiles") or {}).get(key)
        return "inf" if value is None else f"{value:.4g} m"

    spec, d = result["spec"], result["spec"]["disturbances"]
    te, md = result["max_tracking_error_m"], result["min_distance_m"]
    worst = result["worst_runs"]["max_tracking_error"]
    closest = result["worst_runs"]["min_distance"]
    ff = result["first_failure"]
    lines = [
        f"campaign of {result['runs']} runs{'' if result['complete'] else ' (INCOMPLETE: ' + str(result['runs_requested']) + ' requested)'}"
        f" of {result['plan']['source']} ({result['plan']['agents']} agents, '{spec['profile']}' profile, "
        f"seed {spec['seed']})",
        f"  disturbances: wind {d['wind_mean_mps']:g} m/s from a random heading, gusts "
        f"{d['wind_gust_mps']:g} m/s; position noise {d['noise_position_std_m']:g} m; motor lag "
        f"{d['motor_lag_s']:g} s; rotor failure p = {d['rotor_failure_probability']:g} (efficiency "
        f"{d['rotor_failure_efficiency']:g}); setpoints "
        + (f"at {d['link_rate_hz']:g} Hz, lost p = {d['loss_probability']:g}" if d["link_rate_hz"] else "on board"),
        p("delta_exceeded", f"delta = {result['delta_m']:g} m exceeded"),
        p("separation_broken", f"separation (2 epsilon = {result['two_epsilon_m']:g} m) broken"),
        f"  max tracking error: median {q(te, '0.5')}, 95% {q(te, '0.95')}, max {q(te, '1')}"
        + (f" (run {worst[0]['run']}, seed {worst[0]['seed']})" if worst else ""),
        f"  min distance: min {q(md, '0')}, 5% {q(md, '0.05')}, median {q(md, '0.5')}"
        + (f" (run {closest[0]['run']}, seed {closest[0]['seed']})" if closest else ""),
        f"  what failed first: delta {ff['delta']} (after a rotor failure of that agent: "
        f"{ff['after_rotor_failure']}), separation {ff['separation']}, nothing {ff['none']}",
    ]
    timing = result["timing"]
    if timing.get("computed"):
        lines.append(f"  {timing['computed']} runs flown in {timing['seconds']:.1f} s "
                     f"({timing['runs_per_second']:.2f} runs/s) on {timing['scheduler']}, "
                     f"{timing['batch']} runs per task" + (f"; {timing['reused']} already written"
                                                           if timing["reused"] else ""))
    lines.append(f"  wrote {out_dir}/campaign.json, runs.jsonl, "
                 + ", ".join(result["histograms"]))
    return lines


def cmd_campaign(args: argparse.Namespace) -> int:
    from . import campaign as c

    if args.runs is None and args.only is None:
        raise UsageError("--runs N is required (or --only K for one run)")
    wind = args.wind if args.wind is not None else [c.DEFAULT_WIND_MEAN_MPS, c.DEFAULT_WIND_GUST_MPS]
    failure = args.rotor_failure or [0.0]
    spec = c.CampaignSpec(
        disturbances=c.Disturbances(
            wind_mean_mps=wind[0], wind_gust_mps=wind[1], noise_position_std_m=args.noise,
            motor_lag_s=args.motor_lag, rotor_failure_probability=failure[0],
            rotor_failure_efficiency=failure[1] if len(failure) > 1 else 0.0,
            loss_probability=args.loss, link_rate_hz=args.setpoint_rate),
        seed=args.seed, profile=args.profile, settle_s=args.settle)
    if args.only is not None:
        return _campaign_only(args, spec)
    progress = _CampaignProgress(args.runs)
    echo = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    try:
        result = c.run_campaign(args.source, args.output, args.runs, spec, scheduler=args.scheduler,
                                workers=args.workers, batch=args.batch, resume=args.resume,
                                progress=progress, echo=echo)
    except KeyboardInterrupt:
        done = len(c.read_runs(FilePath(args.output) / c.RUNS_FILE))
        print(f"\ndcdc campaign: interrupted: {done} runs are written to {args.output}/{c.RUNS_FILE}; "
              f"the same command with --resume continues", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.no_report:
        from .report import write_report

        echo(f"  writing {args.output}/report.html")
        write_report(args.output)
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(_campaign_lines(result, args.output)))
    return EXIT_OK


def _campaign_only(args: argparse.Namespace, spec) -> int:
    """--only K: run K alone, in this process, recorded: DIR/run-K.npz."""
    from . import campaign as c
    from .run import SIM_RECORD_SAMPLES

    if args.only < 0 or (args.runs is not None and args.only >= args.runs):
        raise UsageError(f"--only {args.only}: runs are numbered 0..{(args.runs or 1) - 1}")
    plan, resolved, *_ = c.prepare(args.source, args.output, spec, write=False)
    duration = plan.tf - plan.t0
    rate = min(50.0, max(0.5, SIM_RECORD_SAMPLES / (len(plan.agent_ids) * max(duration, 1e-9))))
    print(f"flying run {args.only} of the campaign (seed {spec.seed}) alone...", file=sys.stderr)
    record, result = c.run_record(plan, resolved, args.only, record_rate_hz=rate)
    out = FilePath(args.output)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"run-{args.only}.npz"
    result.save(path)
    stored = c.read_runs(out / c.RUNS_FILE).get(args.only)
    same = None
    if stored is not None:
        def strip(r):
            return {k: v for k, v in r.items() if k not in c.VOLATILE_KEYS}
        same = strip(json.loads(json.dumps(record))) == strip(stored)
    record = dict(record, output=str(path), matches_campaign_record=same)
    if args.json:
        json.dump(record, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"run {args.only} (seed {record['seed']}): max tracking error "
              f"{record['max_tracking_error_m']} m (agent {record['max_tracking_error_agent']}), min distance "
              f"{record['min_distance_m']} m (agents {record['min_distance_pair']}); delta "
              f"{'EXCEEDED' if record['delta_exceeded'] else 'held'}, separation "
              f"{'BROKEN' if record['separation_broken'] else 'held'}; first failure {record['first_failure']}")
        print(f"  drawn: {json.dumps(record['drawn'])}")
        if same is not None:
            print(f"  {'identical to' if same else 'DIFFERENT FROM'} run {args.only} in {out / c.RUNS_FILE}")
        print(f"wrote {path} (dcdc report-figures {path} -o FIGURES)")
    return EXIT_OK if same is not False else EXIT_NOT_CERTIFIED


def _add_campaign(sub) -> None:
    p = sub.add_parser(
        "campaign", help="N disturbed closed-loop flights of a plan on Dask: how often delta and the "
                         "separation hold",
        description="Fly the plan (a PLAN.npz, or a SCENARIO fitted as dcdc run fits it) N times in closed "
                    "loop, each run under disturbances drawn from its own seed (--seed S and its number "
                    "k: --only k flies it again alone), on a dask.distributed cluster (a LocalCluster of "
                    "one worker process per core, or --scheduler). Writes DIR/runs.jsonl as runs come "
                    "back (--resume continues an interrupted campaign), DIR/campaign.json (probabilities "
                    "with exact Clopper-Pearson 95% intervals, quantiles, worst runs with their seeds), "
                    "DIR/figures/campaign_*.png and DIR/report.html. See docs/guide.md. Exit status 0, "
                    "1 when tasks failed for good, 2 on bad input, 130 when interrupted.")
    p.add_argument("source", metavar="PLAN|SCENARIO")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="number of runs (0..N-1)")
    p.add_argument("-o", "--output", metavar="DIR", required=True)
    p.add_argument("--profile", choices=["paper", "px4", "ardupilot"], default=None,
                   help="vehicle profile (default: the scenario's [vehicle])")
    p.add_argument("--wind", type=_wind, default=None, metavar="MEAN_MS,GUST_MS",
                   help="mean wind speed from a heading drawn per run, and gust amplitude, m/s "
                        "(default 3,1.5)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA_M",
                   help="std of the position measurement noise, m (default 0)")
    p.add_argument("--motor-lag", type=float, default=None, metavar="S",
                   help="motor time constant, s (default: the profile's; 0 for paper)")
    p.add_argument("--rotor-failure", type=_rotor_failure, default=None, metavar="P[,EFFICIENCY]",
                   help="probability per vehicle and run that a rotor fails at a random time, keeping "
                        "EFFICIENCY of its thrust (default 0, and 0: dead)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="probability that a vehicle misses a setpoint update and holds the last one "
                        "(default 0)")
    p.add_argument("--setpoint-rate", type=float, default=None, metavar="HZ",
                   help="setpoint updates per second (default: 50 with --loss, else the plan on board)")
    p.add_argument("--settle", type=float, default=5.0, metavar="S",
                   help="seconds before the tracking error counts (default 5, as dcdc simulate)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="campaign seed (default 0)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--batch", type=int, default=None, metavar="K",
                   help="runs per task (default: about 5 s of simulation per task)")
    p.add_argument("--only", type=int, default=None, metavar="K",
                   help="fly run K alone in this process, recorded into DIR/run-K.npz (compared with "
                        "the campaign's record of it when DIR has one)")
    p.add_argument("--resume", action="store_true",
                   help="continue the campaign in DIR: computes only the runs not yet written")
    p.add_argument("--no-report", action="store_true", help="do not write DIR/report.html")
    p.add_argument("--json", action="store_true", help="print campaign.json (or the run's record) on stdout")
    p.set_defaults(run=cmd_campaign)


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
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(run=cmd_plan)

    p = sub.add_parser(
        "retime", help="the same plan flown K times slower (or faster)",
        description="Write the plan with its time scaled by K (t' = K t): the same geometry and "
                    "the same pairs at the same distances, so the same certified clearance; "
                    "velocities / K, accelerations / K^2. Prints the old and new duration and "
                    "peak speed.")
    p.add_argument("plan", metavar="PLAN.npz")
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--factor", type=float, metavar="K", help="K > 1 slower, K < 1 faster")
    group.add_argument("--duration", type=float, metavar="SECONDS", help="the new plan's length")
    p.add_argument("-o", "--output", metavar="OUT.npz", required=True)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(run=cmd_retime)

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
    p.add_argument("--segment", type=float, default=None,
                   help="segment length of the continuous-time bound, s (default 0.05, times the "
                        "retiming factor of a retimed plan)")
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
        p.add_argument("--budget", type=positive_seconds, default=None, metavar="SECONDS",
                       help="stop the search after SECONDS of wall time and report what it proved "
                            "(UNDECIDED when the requirement lies between its bounds); default none. "
                            "Progress goes to stderr; Ctrl-C stops it the same way (exit status 130)")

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

    p = sub.add_parser(
        "run", help="the main job: certify, plan, simulate, fly over MAVLink and report",
        description="Validate the team, compute the bounds certificate and alpha_min, fit and "
                    "certify the plan (repairing it if it does not certify), simulate every "
                    "vehicle under IOFL, fly the plan through dcdc-mavlink on a loopback dcdc-sitl "
                    "harness, and write everything to DIR (plan.npz, certificate.json, bounds.json, "
                    "simulation.npz, flight.npz, report.html, figures/, summary.json). Exit status 0 "
                    "when the plan is certified and no assumption broke, 1 otherwise, 2 on bad input.")
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("-o", "--output", metavar="DIR", required=True)
    p.add_argument("--no-fly", action="store_true", help="stop after the simulation (no MAVLink flight)")
    p.add_argument("--fly-speed", type=flight_speed, default=None, metavar="K|lockstep",
                   help="the flight's clock, as `dcdc fly --speed` (default lockstep)")
    p.add_argument("--retime", choices=["off", "auto"], default="off",
                   help="a plan whose predicted tracking error on the scenario's vehicle profile is "
                        "above delta: off (default) does not fly it and proposes the smallest "
                        "retiming factor; auto applies that factor and flies the retimed plan")
    p.add_argument("--start", choices=["reference", "random"], default="random",
                   help="initial weights of the fit (default random, as the paper trains)")
    p.add_argument("--seed", type=int, default=1, help="seed of --start random (default 1)")
    p.add_argument("--certify", choices=["report", "reject", "repair"], default="repair",
                   help="what to do with a plan that does not certify (default repair)")
    p.add_argument("--budget", type=positive_seconds, default=BOUNDS_BUDGET_S, metavar="SECONDS",
                   help="wall-time budget of the bounds stage; past it the stage reports what it "
                        f"proved and the run goes on (default {BOUNDS_BUDGET_S:g})")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object "
                   "(progress goes to stderr)")
    p.set_defaults(run=cmd_run)

    p = sub.add_parser(
        "fly", help="fly a plan over MAVLink on a loopback dcdc-sitl harness",
        description="Start dcdc-sitl with one simulated PX4-like vehicle per agent (on the ground "
                    "under the formation's start) and fly the plan with dcdc-mavlink: arm, climb, "
                    "offboard, the plan, hold, land. To fly other vehicles (PX4 SITL, real ones) "
                    "use dcdc-mavlink directly (docs/mavlink.md). Exit status 0 when the flight "
                    "kept every assumption, 1 otherwise.")
    p.add_argument("plan", metavar="PLAN.npz")
    p.add_argument("-o", "--output", metavar="FLIGHT.npz", required=True)
    p.add_argument("--summary", metavar="FLIGHT.json", help="default: beside the log")
    p.add_argument("--rate", type=float, default=50.0, help="setpoint rate, Hz (default 50)")
    p.add_argument("--speed", type=flight_speed, default=None, metavar="K|lockstep",
                   help="the harness's clock: K simulated seconds per wall second (1 = real "
                        "time), or 'lockstep' (default: as fast as the bridge keeps up, the "
                        "same result however busy the machine is)")
    p.add_argument("--json", action="store_true", help="print the bridge's summary as JSON")
    p.set_defaults(run=cmd_fly)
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
    p.add_argument("plan", metavar="PLAN.npz")
    p.add_argument("-o", "--output", metavar="RESULT.npz", required=True)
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
    p.add_argument("--agent", type=int, default=6, help="agent of the per-vehicle figures (default 6)")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when the certificate's assumptions did not hold in closed loop")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(run=cmd_simulate)

    p = sub.add_parser(
        "report-figures", help="draw the PNG figures of a simulation result",
        description="The paper's figures from RESULT.npz (dcdc simulate): formation.png, "
                    "quad6_x.png, quad6_y.png, quad6_thrust.png, quad6_rotors.png, weights.png, "
                    "min_distance.png, tracking_error.png. The plan defaults to the one the "
                    "result embeds.")
    p.add_argument("result", metavar="RESULT.npz")
    p.add_argument("--plan", metavar="PLAN.npz", default=None)
    p.add_argument("-o", "--output", metavar="DIR", required=True)
    p.add_argument("--agent", type=int, default=6, help="agent of the per-vehicle figures (default 6)")
    p.set_defaults(run=cmd_report_figures)

    p = sub.add_parser(
        "report", help="write the self-contained HTML report of an output folder",
        description="Read DIR/plan.npz and, when present, DIR/certificate.json, DIR/bounds.json, "
                    "DIR/simulation.npz, DIR/flight.npz and DIR/summary.json; write DIR/report.html "
                    "(opens from disk, no network: figures and data embedded) and the PNG figures "
                    "in DIR/figures. See docs/report.md.")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("-o", "--output", metavar="FILE", default=None,
                   help="the HTML file (default DIR/report.html)")
    p.add_argument("--agent", type=int, default=None,
                   help="agent of the per-vehicle figures (default 6 when present, else the last)")
    p.set_defaults(run=cmd_report)
    _add_campaign(sub)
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
    except RuntimeError as error:  # e.g. the flight harness could not start
        print(f"dcdc {args.command}: error: {error}", file=sys.stderr)
        return EXIT_NOT_CERTIFIED
    except BrokenPipeError:  # e.g. `dcdc positions paper | head`
        return EXIT_OK
    except KeyboardInterrupt:  # after a stage wrote its partial answer
        print(f"dcdc {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as error:
        print(f"dcdc {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
