"""``dcdc certify``, ``dcdc certify-bounds``, ``dcdc alpha-min``: the plan
certificate, the bounds certificate, and the smallest alpha it proves safe."""

from __future__ import annotations

import argparse

from ..scenario import load_scenario
from .common import (EXIT_INTERRUPTED, EXIT_NOT_CERTIFIED, EXIT_OK, add_budget, add_json, add_scenario, to_stderr, write_json)


def _add_certify(sub) -> None:
    p = sub.add_parser(
        "certify", help="prove that no two agents of a plan can collide (or say where)",
        description="The plan certificate: a guaranteed lower bound on the smallest Chebyshev "
                    "distance between any two agents' desired positions over the whole plan, "
                    "compared with 2 (delta + epsilon). Given a mission file (dcdc mission), the "
                    "whole mission's certificate, phase by phase. Given a show (a .skyc file, a "
                    "CSV file or folder, a Crazyswarm2 folder), the certificate over its own "
                    "curves and its limits (docs/shows.md). Exit status 0 when safe, 1 when not "
                    "certified, 2 on bad input.")
    p.add_argument("plan", metavar="PLAN.npz|MISSION.npz|SHOW")
    p.add_argument("--delta", type=float, default=None,
                   help="per-axis tracking error bound, m (default: the plan's scenario)")
    p.add_argument("--epsilon", type=float, default=None,
                   help="half-side of each vehicle's box, m (default: the plan's scenario)")
    p.add_argument("--segment", type=float, default=None,
                   help="segment length of the continuous-time bound, s (default 0.05, times the "
                        "retiming factor of a retimed plan)")
    p.add_argument("--scenario", default=None, metavar="SCENARIO",
                   help="a show's delta, epsilon, profile, obstacles and geofence (shows only)")
    p.add_argument("--profile", default=None, help="a show's vehicle profile for its limits "
                   "(shows only; default the scenario's, else px4)")
    p.add_argument("--report", default=None, metavar="REPORT.html",
                   help="a show's report page with the 3-D view (shows only)")
    p.add_argument("--failures", type=_failure_kinds, default="auto", metavar="KINDS",
                   help="a mission file only: the failure certificates to add, comma-separated "
                        "(px4-link-loss, ardupilot-link-loss, fall, push, operator-stop), all, or "
                        "none; default auto: the profile's autopilot's link loss and the operator "
                        "stop (docs/mission.md, \"Failures\")")
    p.add_argument("--failure-latency", type=float, default=None, metavar="SECONDS",
                   help="a mission file only: seconds from a failure to the team's stop (default "
                        "0.6: the bridge's link timeout and one setpoint period)")
    add_json(p, "print the certificate as one JSON object")
    p.set_defaults(run=cmd_certify)


def _failure_kinds(text: str) -> list[str] | str:
    from ..mission.failures import KINDS

    if text in ("auto", "all", "none"):
        return text
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise argparse.ArgumentTypeError(f"unknown failure kind {', '.join(bad) or repr(text)}: "
                                         f"expected {', '.join(KINDS)}, all, auto or none")
    return kinds


def cmd_certify(args: argparse.Namespace) -> int:
    from ..plan import load_plan
    from .export import certify_show_main, is_show_path
    from .mission import certify_mission_main, is_mission_file

    if is_show_path(args.plan):
        return certify_show_main(args)
    if is_mission_file(args.plan):
        return certify_mission_main(args)

    plan = load_plan(args.plan)
    cert = plan.certify(args.delta, args.epsilon, args.segment)
    from ..feasibility import feasibility, feasibility_lines

    cert["feasibility"] = feasibility(plan)
    if args.json:
        write_json(cert)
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
        from ..obstacles import certificate_lines

        for line in certificate_lines(cert, plan.scenario.obstacles, plan.scenario.geofence is not None):
            print(line)
        print(f"  {cert['segments']} segments of {cert['segment_s']:.3g} s, largest interpolation "
              f"error bound {cert['max_interpolation_error_m']:.2e} m, {cert['seconds']:.3f} s")
        print("\n".join(feasibility_lines(cert["feasibility"])))
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def _bounds_options(p: argparse.ArgumentParser) -> None:
    """What certify-bounds and alpha-min share."""
    add_scenario(p)
    p.add_argument("--mode", choices=["uniform", "independent"], default="uniform",
                   help="uniform: one alpha for all boundary leaders (the paper's); independent: "
                        "each leader's own alpha, as a fitted plan has (default uniform)")
    p.add_argument("--delta", type=float, default=None, help="m (default: the scenario's)")
    p.add_argument("--epsilon", type=float, default=None, help="m (default: the scenario's)")
    add_json(p, "print one JSON object")
    add_budget(p, None, "stop the search after SECONDS of wall time and report what it proved "
                        "(UNDECIDED when the requirement lies between its bounds); default none. "
                        "Progress goes to stderr; Ctrl-C stops it the same way (exit status 130)")


def _bounds_search_args(args: argparse.Namespace) -> dict:
    from ..bounds import progress_printer

    return {"budget_s": args.budget, "progress": progress_printer(to_stderr)}


def _print_bounds(cert: dict, label: str) -> None:
    from ..bounds import bounds_verdict_line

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


def _add_certify_bounds(sub) -> None:
    p = sub.add_parser(
        "certify-bounds", help="prove that no admissible weights of a team can collide (or say which)",
        description="The bounds certificate: for every choice of weights inside the team's bounds "
                    "(betas in their capped simplices, alpha in its range), every pair of desired "
                    "positions stays more than 2 (delta + epsilon) apart (Chebyshev), or the pair "
                    "and weights that break it. Exit status 0 when safe, 1 when not, 2 on bad input.")
    _bounds_options(p)
    p.add_argument("--alpha-min", type=float, default=None, help="lower end of the alpha range "
                   "(default: the team's)")
    p.add_argument("--alpha-max", type=float, default=None, help="upper end (default: the team's)")
    p.set_defaults(run=cmd_certify_bounds)


def cmd_certify_bounds(args: argparse.Namespace) -> int:
    from ..bounds import certify_bounds

    scenario = load_scenario(args.scenario)
    cert = certify_bounds(scenario, args.mode, args.delta, args.epsilon, args.alpha_min, args.alpha_max,
                          **_bounds_search_args(args))
    if args.json:
        write_json(cert)
    else:
        _print_bounds(cert, scenario.source)
    if cert["stopped"] == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED


def _fmt_alpha(value) -> str:
    return "none" if value is None else f"{value:.4f}"


def _add_alpha_min(sub) -> None:
    p = sub.add_parser(
        "alpha-min", help="the smallest contraction alpha the bounds certificate proves safe",
        description="The paper's Algorithm 1 done right: the smallest alpha_lo for which every "
                    "admissible weight with alpha in [alpha_lo, alpha_max] is safe, with the pair "
                    "that binds. The property is monotone, so the search is closed-form (uniform) or "
                    "a bisection (independent); --step also runs the paper's scan. Exit status 0 "
                    "when some alpha certifies, 1 when none does, 2 on bad input.")
    _bounds_options(p)
    p.add_argument("--step", type=float, default=0.0,
                   help="also run the paper's scan from alpha_max down in steps of STEP")
    p.set_defaults(run=cmd_alpha_min)


def cmd_alpha_min(args: argparse.Namespace) -> int:
    from ..bounds import alpha_min

    scenario = load_scenario(args.scenario)
    result = alpha_min(scenario, args.mode, args.step, args.delta, args.epsilon, **_bounds_search_args(args))
    interrupted = result["certificate"]["stopped"] == "interrupted"
    if args.json:
        write_json(result)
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


def register(sub) -> None:
    """certify, certify-bounds, alpha-min."""
    _add_certify(sub)
    _add_certify_bounds(sub)
    _add_alpha_min(sub)
