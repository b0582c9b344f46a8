"""The one-screen summary at the end of ``dcdc run`` (without --json)."""

from __future__ import annotations

from pathlib import Path as FilePath
from typing import Any


def _predicted(summary: dict[str, Any], fmt) -> str:
    """The prediction (the bound), "at least" when its flights stopped once it was above delta."""
    value = f"{fmt(summary['delta_predicted_m'], '.3f')} m"
    return value if summary.get("predicted_complete", True) else f">= {value}"


def _bound_terms(summary: dict[str, Any], fmt) -> str:
    """What the prediction is made of: its quantile, confidence, flights, margin, and the point estimate."""
    margin = summary.get("prediction_margin")
    n, planned = summary["prediction_draws"], summary.get("prediction_draws_planned", summary["prediction_draws"])
    what = f"{100 * summary['prediction_confidence']:g}% upper bound of the p{100 * summary['prediction_quantile']:g}"
    if not summary.get("predicted_complete", True):
        flights = f"{what}, stopped above delta after {n} of {planned} flights"
    elif planned == 1:
        flights = "one flight (nothing random on this profile)"
    else:
        flights = f"{what} over {n} flights"
    return (f"bound: {flights}, "
            + ("no model margin (not measured)" if margin is None else f"x (1 + {margin:g}) model margin")
            + f"; point estimate {fmt(summary['predicted_point_m'], '.3f')} m")


def summary_lines(summary: dict[str, Any], out_dir: str | FilePath) -> list[str]:
    """The one-screen summary at the end of ``dcdc run``."""
    def fmt(value, spec=".4f"):
        return "-" if value is None else format(value, spec)

    verdict = "OK" if summary["ok"] else "NOT OK"
    lines = [
        "",
        f"dcdc run '{summary['scenario']}' ({summary['agents']} agents): {verdict}",
        f"  certified clearance   {fmt(summary['clearance_lower_bound_m'])} m   vs required "
        f"2 (delta + epsilon) = {summary['required_m']:g} m   "
        f"{'SAFE' if summary['certified'] else 'NOT CERTIFIED'}",
        *([f"  mission certified     {fmt(summary['mission_clearance_lower_bound_m'])} m   over "
           f"{len(summary['mission_phases'])} phases from take-off to landing ({summary['mission_duration_s']:.1f} s, "
           f"homes {summary['mission_homes']})   {'SAFE' if summary['mission_certified'] else 'NOT CERTIFIED'}"]
          if "mission_certified" in summary else []),
        *([f"  stop from any instant {'certified' if summary['mission_stop_certified'] else 'NOT CERTIFIED'}"
           f" (T = {summary['mission_stop_duration_s']:.2f} s, then a certified landing)"]
          if "mission_stop_certified" in summary else []),
        f"  alpha_min (bounds)    {fmt(summary['alpha_min'])}   team bounds certified: "
        f"{'yes' if summary['bounds_safe'] else 'no'}",
        f"  predicted tracking    {_predicted(summary, fmt)}   vs delta "
        f"{summary['delta_m']:g} m on the '{summary['profile']}' profile"
        + (f", retimed x{summary['retime_applied']:g} ({summary['duration_s']:.1f} s)"
           if summary["retime_applied"] != 1.0 else
           f"; needs x{summary['retime_suggested']:g}" if summary["retime_suggested"] not in (None, 1.0)
           else ""),
        *([f"                        {_bound_terms(summary, fmt)}"] if "predicted_point_m" in summary else []),
        *([f"                        over {summary['predicted_watched']}: "
           + ", ".join(f"{k} {v:.3f} m" for k, v in summary["predicted_by_phase_m"].items())]
          if summary.get("predicted_by_phase_m") else []),
        f"  simulation tracking   {fmt(summary['sim_max_tracking_error_m'], '.2e')} m   vs delta "
        f"{summary['delta_m']:g} m;  min distance {fmt(summary['sim_min_actual_distance_m'], '.3f')} m vs "
        f"2 epsilon {summary['two_epsilon_m']:g} m",
    ]
    if summary.get("obstacle_clearance_lower_bound_m") is not None:
        lines.append(f"  obstacle clearance    {fmt(summary['obstacle_clearance_lower_bound_m'])} m beyond "
                     f"delta + epsilon (certified); simulated {fmt(summary['sim_min_obstacle_clearance_m'], '.3f')} m, "
                     f"flown {fmt(summary.get('flight_min_obstacle_clearance_m'), '.3f')} m beyond epsilon")
    if summary.get("geofence_clearance_lower_bound_m") is not None:
        lines.append(f"  geofence depth        {fmt(summary['geofence_clearance_lower_bound_m'])} m beyond "
                     f"delta + epsilon (certified); simulated {fmt(summary['sim_min_geofence_depth_m'], '.3f')} m"
                     f"; flown {fmt(summary.get('flight_min_geofence_depth_m'), '.3f')} m")
    if "show_written" in summary:
        written = "written" if summary["show_written"] else "NOT WRITTEN (not certified, or beyond the fit's tolerance)"
        lines.append(f"  show.skyc             {fmt(summary['show_clearance_lower_bound_m'])} m   the curves as "
                     f"written, {fmt(summary['show_max_deviation_m'], '.3f')} m from the mission   {written}")
    if summary.get("flight_skipped"):
        lines.append(f"  MAVLink flight        skipped ({summary['flight_skipped']})")
    else:
        lines.append(f"  MAVLink flight        {fmt(summary['flight_max_tracking_error_m'], '.3f')} m   vs delta "
                     f"{summary['delta_m']:g} m;  min distance {fmt(summary['flight_min_distance_m'], '.3f')} m "
                     f"vs 2 epsilon {summary['two_epsilon_m']:g} m")
        by_phase = summary.get("flight_min_distance_by_phase_m") or {}
        if by_phase:
            lines.append("    least by phase      " + ", ".join(f"{k} {v:.2f} m" for k, v in by_phase.items()))
        c = summary.get("flight_contingency")
        if c:
            lines.append(f"    CONTINGENCY         {c['kind']} (agent {c['agent']}) at {c['time_s']:.2f} s: "
                         f"detected after {c['detection_latency_s']:.2f} s, stop after "
                         f"{fmt(c['reaction_latency_s'], '.3f')} s more; least distance since "
                         f"{fmt(c.get('least_distance_m'), '.3f')} m")
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in summary["seconds_per_stage"].items())
    lines.append(f"  time per stage        {stages}")
    lines.append(f"  outputs in {out_dir}/: plan.npz, certificate.json, bounds.json, mission.npz, simulation.npz, "
                 f"{'show.skyc, ' if summary.get('show_written') else ''}"
                 f"{'flight.npz, ' if not summary.get('flight_skipped') else ''}report.html, figures/")
    return lines
