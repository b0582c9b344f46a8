"""``dcdc export``'s work: a mission or a plan to a show file, fitted,
certified as written, and written only when it certifies (docs/shows.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..mission import Mission, certify_mission
from .certify import certify_show
from .csvfiles import linear_show, rows_of, write_csv
from .curves import Show
from .fit import deviation, drone_names, fit_show
from .source import load_source

FORMATS = ("skyc", "crazyswarm2", "csv")
CERTIFY_TOLERANCE_M = 0.01


def parse_origin(text: str | None) -> dict[str, float] | None:
    """--origin LAT,LON[,AMSL[,HEADING]]: the local frame's geodetic origin
    (degrees, metres above mean sea level, the x axis's heading in degrees
    from north: 90, east, by default)."""
    if text is None:
        return None
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--origin {text!r}: expected LAT,LON[,AMSL[,HEADING]] in degrees and "
                         f"metres") from None
    if not 2 <= len(parts) <= 4 or not all(math.isfinite(v) for v in parts):
        raise ValueError(f"--origin {text!r}: expected 2 to 4 finite numbers, "
                         f"LAT,LON[,AMSL[,HEADING]]")
    lat, lon = parts[0], parts[1]
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"--origin {text!r}: latitude must be in [-90, 90] and longitude in "
                         f"[-180, 180]")
    return {"lat_deg": lat, "lon_deg": lon, "amsl_m": parts[2] if len(parts) > 2 else 0.0,
            "orientation_deg": parts[3] if len(parts) > 3 else 90.0}


def csv_show(mission: Mission, rate_hz: float) -> tuple[Show, dict[str, Any]]:
    """The mission sampled at rate_hz, as the straight-line show a CSV
    reader flies, and its deviation from the mission (sampled)."""
    grid = rows_of(Show([_span(mission)]), rate_hz)
    p = np.round(mission.positions(grid) / 1e-3) * 1e-3
    show = linear_show(drone_names(mission), grid, p, mission.home_positions,
                       mission.pad_positions)
    control = np.stack([p[:-1], p[1:]], axis=2)  # (K, N, 2, 3)
    worst, who, when = deviation(mission, grid, control, samples=8)
    k = int(np.argmax(worst))
    return show, {"degree": 1, "rate_hz": rate_hz, "rows": len(grid),
                  "max_deviation_m": float(worst[k]), "worst_drone": show.names[int(who[k])],
                  "worst_time_s": float(when[k]), "rounding_m": 1e-3, "notes": []}


def _span(mission: Mission):
    from .curves import Drone

    return Drone("span", np.array([0.0, mission.duration_s]), np.zeros((1, 2, 3)))


def export_show(source: str, fmt: str, output: str, tolerance_m: float = 0.05,
                rate_hz: float = 10.0, long: bool = False, delta_m: float | None = None,
                epsilon_m: float | None = None, origin: dict[str, float] | None = None,
                force: bool = False, certify_tolerance_m: float = CERTIFY_TOLERANCE_M,
                memory_bytes: int | None = None) -> dict[str, Any]:
    """Fit, certify and (when it certifies, or with `force`) write. Returns
    the result (see docs/shows.md); `written` says whether a file was."""
    if fmt not in FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    mission, kind = load_source(source)
    sc = mission.plan.scenario
    delta = sc.delta_m if delta_m is None else float(delta_m)
    epsilon = sc.epsilon_m if epsilon_m is None else float(epsilon_m)
    if fmt == "csv":
        show, fit = csv_show(mission, rate_hz)
    else:
        show, report = fit_show(mission, degree=3 if fmt == "skyc" else 5, tolerance_m=tolerance_m)
        fit = report.as_dict()
    show.origin = origin
    show.source = str(source)
    fit["tolerance_m"] = tolerance_m
    fit["within_tolerance"] = bool(fit["max_deviation_m"] <= tolerance_m)
    cert = certify_show(show, delta, epsilon, fit_error_m=fit["max_deviation_m"],
                        tolerance_m=certify_tolerance_m, obstacles=sc.obstacles,
                        geofence=sc.geofence)
    src = mission.certificate if kind == "mission" and mission.certificate else \
        certify_mission(mission, delta, epsilon)
    result: dict[str, Any] = {
        "source": str(source), "source_kind": kind, "format": fmt, "output": output,
        "drones": show.n, "duration_s": mission.duration_s,
        "frame": {"axes": "ENU (x east, y north, z up), metres",
                  "origin": "the plan's local origin (its scenario's (0, 0, 0))",
                  "geodetic_origin": origin},
        "fit": fit, "certificate": cert,
        "source_certificate": {k: src.get(k) for k in ("safe", "clearance_lower_bound_m",
                                                       "worst_pair", "worst_phase",
                                                       "worst_time_s", "required_m")},
        "bound_difference_m": cert["clearance_lower_bound_m"] - src["clearance_lower_bound_m"]}
    fits = None
    if fmt == "crazyswarm2":
        from .crazyswarm import memory_report

        fits = memory_report(show, memory_bytes)
        result["memory"] = fits
    ok = bool(cert["safe"] and fit["within_tolerance"] and (fits is None or fits["fits"]))
    result["written"] = False
    if ok or force:
        result["files"] = _write(show, fmt, output, long, fit, cert, kind)
        result["written"] = True
    result["ok"] = ok
    return result


def _write(show: Show, fmt: str, output: str, long: bool, fit: dict, cert: dict,
           kind: str) -> list[str]:
    if fmt == "skyc":
        from .skyc import write_skyc

        summary = {k: cert[k] for k in ("safe", "clearance_lower_bound_m", "worst_pair",
                                        "worst_time_s", "required_m", "delta_m", "epsilon_m",
                                        "fit_error_m")}
        write_skyc(show, output, {"sources": [show.source], "dcdc": {
            "frame": "ENU, metres, the plan's local origin", "exported_from": kind,
            "fit": {k: fit[k] for k in ("degree", "tolerance_m", "max_deviation_m")},
            "certificate": summary}})
        return [output]
    if fmt == "crazyswarm2":
        from .crazyswarm import write_crazyswarm

        return write_crazyswarm(show, output)
    return write_csv(show, output, long=long)
