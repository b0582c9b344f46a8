"""``dcdc export``: a plan or a mission as a show file (.skyc, Crazyswarm2,
CSV), fitted, certified as written and written only when it certifies; and
:func:`certify_show_main`, which ``dcdc certify`` calls for a show file
(docs/shows.md).

Bad input raises (dcdc.show.ShowError, dcdc.PlanError: ValueErrors), which
the dispatcher reports with exit status 2; a show that does not certify is
refused (exit status 1, nothing written unless --force).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..jsonsafe import jsonable
from .common import EXIT_NOT_CERTIFIED, EXIT_OK, Refused, add_json, add_output, write_json


def register(sub) -> None:
    from ..show.export import FORMATS

    p = sub.add_parser(
        "export", help="write a plan or a mission as a show file (.skyc, Crazyswarm2, CSV), certified",
        description="Fit every vehicle's whole timeline (a mission from the ground to the ground; "
                    "a plan with its lead-in and lead-out) with Bézier segments within "
                    "--tolerance, certify the curves as written (continuous time, the fit's "
                    "deviation added to delta) and write them: a Skybrush .skyc file, a "
                    "Crazyswarm2 folder (crazyflies.yaml and a piecewise-polynomial CSV per "
                    "drone, within the Crazyflie's trajectory memory) or CSV (t,x,y,z per drone "
                    "at --rate). Frame: the plan's local ENU, metres. Exit status 0 when written, "
                    "1 when refused (does not certify, beyond the tolerance, or does not fit; "
                    "nothing written unless --force), 2 on bad input.")
    p.add_argument("source", metavar="PLAN.npz|MISSION.npz")
    p.add_argument("--format", required=True, choices=FORMATS)
    add_output(p, "OUT", help="the .skyc file, the Crazyswarm2 folder, the CSV folder (or file "
                              "with --long)")
    p.add_argument("--tolerance", type=float, default=0.05, metavar="M",
                   help="largest deviation of the curves from the timeline, per axis (default "
                        "0.05 m)")
    p.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                   help="CSV rows per second (default 10)")
    p.add_argument("--long", action="store_true", help="CSV: one long file drone,t,x,y,z")
    p.add_argument("--delta", type=float, default=None, help="m (default: the scenario's)")
    p.add_argument("--epsilon", type=float, default=None, help="m (default: the scenario's)")
    p.add_argument("--origin", default=None, metavar="LAT,LON[,AMSL[,HEADING]]",
                   help=".skyc: the geodetic origin of the local frame (the scenario has none); "
                        "HEADING is the x axis's, degrees from north (default 90: east)")
    p.add_argument("--memory", type=int, default=None, metavar="BYTES",
                   help="Crazyswarm2: the trajectory memory (default 4096, the firmware's)")
    p.add_argument("--force", action="store_true", help="write even when refused (exit status 1)")
    add_json(p, "print the result as one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..show.export import export_show, parse_origin

    result = export_show(args.source, args.format, args.output, tolerance_m=args.tolerance,
                         rate_hz=args.rate, long=args.long, delta_m=args.delta,
                         epsilon_m=args.epsilon, origin=parse_origin(args.origin),
                         force=args.force, memory_bytes=args.memory)
    reason = _refusal(result)
    if not args.json:
        for line in export_lines(result):
            print(line)
    if not result["written"]:
        raise Refused(reason, result=jsonable(result))
    if args.json:
        write_json(jsonable(result))
        return EXIT_OK if result["ok"] else EXIT_NOT_CERTIFIED
    if not result["ok"]:
        print(f"written anyway (--force): {reason}")
        return EXIT_NOT_CERTIFIED
    return EXIT_OK


def _refusal(result: dict[str, Any]) -> str:
    cert, fit = result["certificate"], result["fit"]
    if not cert["safe"]:
        why = []
        if not cert["pairs_ok"]:
            why.append(f"guaranteed clearance {cert['clearance_lower_bound_m']:.4f} m <= "
                       f"required {cert['required_m']:.4f} m ({' and '.join(cert['worst_pair'] or [])}"
                       f" near t = {cert['worst_time_s'] or 0:.2f} s)")
        if not cert["ground"]["ok"]:
            why.append(f"below the ground ({cert['ground']['drone']})")
        for k in ("obstacles", "geofence"):
            if not cert.get(k, {}).get("ok", True):
                why.append(f"{k} not certified")
        return "the exported curves do not certify: " + "; ".join(why) + "; nothing written"
    if not fit["within_tolerance"]:
        return (f"the fit's deviation {fit['max_deviation_m']:.4f} m is above --tolerance "
                f"{fit['tolerance_m']:g} m; nothing written")
    if "memory" in result and not result["memory"]["fits"]:
        return result["memory"]["reason"] + "; nothing written"
    return ""


def export_lines(r: dict[str, Any]) -> list[str]:
    fit, cert = r["fit"], r["certificate"]
    src = r["source_certificate"]
    out = [f"export of {r['source']} ({r['source_kind']}): {r['drones']} drones, "
           f"{r['duration_s']:.2f} s, format {r['format']}"]
    if fit["degree"] == 1:
        out.append(f"  CSV rows every {1 / fit['rate_hz']:g} s ({fit['rows']} rows), straight "
                   f"lines between them")
    else:
        out.append(f"  fit: Bézier segments of degree {fit['degree']}, {fit['segments']} per drone "
                   f"({fit['shortest_s']:.3f} to {fit['longest_s']:.3f} s)")
    out.append(f"  maximum deviation from the timeline: {fit['max_deviation_m']:.4f} m "
               f"({fit['worst_drone']}, t = {fit['worst_time_s']:.2f} s; tolerance "
               f"{fit['tolerance_m']:g} m)")
    out += certificate_lines(cert, "  exported curves")
    out.append(f"  the timeline's own certificate: >= {src['clearance_lower_bound_m']:.4f} m; the "
               f"curves' bound differs by {r['bound_difference_m']:+.4f} m")
    if "memory" in r:
        m = r["memory"]
        out.append(f"  Crazyflie trajectory memory: {m['memory_bytes']} bytes hold "
                   f"{m['capacity_pieces']} pieces of {m['piece_bytes']} bytes; the most a drone "
                   f"needs: {m['most_pieces']}")
    out.append(f"  frame: {r['frame']['axes']}, from {r['frame']['origin']}"
               + (f"; geodetic origin {r['frame']['geodetic_origin']['lat_deg']:.7f}, "
                  f"{r['frame']['geodetic_origin']['lon_deg']:.7f}" if r["frame"]["geodetic_origin"]
                  else ""))
    if r["written"]:
        files = r["files"]
        out.append(f"wrote {files[0]}" if len(files) == 1 else
                   f"wrote {len(files)} files in {Path(r['output'])}")
    return out


def certificate_lines(cert: dict[str, Any], label: str) -> list[str]:
    verdict = "SAFE" if cert["safe"] else "NOT CERTIFIED"
    out = [f"{label}: {verdict}"]
    out.append(f"  guaranteed clearance (Chebyshev, continuous time, {cert['start_s']:.2f} to "
               f"{cert['end_s']:.2f} s): >= {cert['clearance_lower_bound_m']:.4f} m; required "
               f"2 (delta + {'fit + ' if cert['fit_error_m'] else ''}epsilon) = {cert['required_m']:.4f} m")
    if cert["worst_pair"]:
        a, b = cert["worst_pair"]
        s = cert["sampled_pair"]
        out.append(f"  closest pair: {a} and {b} near t = {cert['worst_time_s']:.2f} s; sampled "
                   f"every {cert['cell_s']:.3g} s the least distance is {cert['sampled_min_m']:.4f} m "
                   f"({s[0]} and {s[1]} at t = {cert['sampled_time_s']:.2f} s)")
    g = cert["ground"]
    out.append(f"  ground: lowest z >= {g['min_height_lower_bound_m']:.3f} m ({g['drone']}): "
               f"{'ok' if g['ok'] else 'BELOW THE GROUND'}")
    for k in ("obstacles", "geofence"):
        if k in cert:
            v = cert[k]
            value = v.get("clearance_lower_bound_m", v.get("depth_lower_bound_m"))
            out.append(f"  {k}: >= {value:.3f} m beyond delta + epsilon ({v.get('drone')}): "
                       f"{'ok' if v['ok'] else 'NOT CERTIFIED'}")
    out.append(f"  {cert['cells']} cells of {cert['cell_s']:.3g} s over {cert['drones']} drones and "
               f"{cert['segments']} segments, largest interpolation error bound "
               f"{cert['max_interpolation_error_m']:.2e} m, {cert['seconds']:.2f} s")
    return out


# ------------------------------------------------------------ dcdc certify SHOW

def is_show_path(path: str) -> bool:
    """Whether `path` is a show for ``dcdc certify``: a .skyc or show.json
    file, a .csv file, or a directory (CSV files or a Crazyswarm2 folder)."""
    p = Path(path)
    return p.is_dir() or p.suffix.lower() in (".skyc", ".json", ".csv")


def certify_show_main(args: argparse.Namespace) -> int:
    """``dcdc certify SHOW``: reads args.plan (the path), args.delta,
    args.epsilon, args.scenario, args.profile, args.report, args.json."""
    from ..show import certify_show, read_show, show_limits
    from ..show.limits import limit_lines

    show = read_show(args.plan)
    scenario = None
    if args.scenario:
        from ..scenario import load_scenario

        scenario = load_scenario(args.scenario)
    delta = args.delta if args.delta is not None else (scenario.delta_m if scenario else 0.5)
    epsilon = args.epsilon if args.epsilon is not None else (scenario.epsilon_m if scenario else 0.3)
    cert = certify_show(show, delta, epsilon,
                        obstacles=scenario.obstacles if scenario else (),
                        geofence=scenario.geofence if scenario else None)
    from ..profiles import profile

    vehicle = profile(args.profile) if args.profile else (scenario.profile() if scenario else
                                                           profile("px4"))
    lim = show_limits(show, vehicle)
    cert["limits"] = lim
    if args.report:
        from ..report.show import write_show_report

        write_show_report(show, cert, args.report)
    if args.json:
        write_json(jsonable(cert))
    else:
        for line in certificate_lines(cert, f"{args.plan}: {show.n} drones"):
            print(line)
        for line in limit_lines(lim):
            print(line)
        if args.report:
            print(f"wrote {args.report}")
    return EXIT_OK if cert["safe"] else EXIT_NOT_CERTIFIED
