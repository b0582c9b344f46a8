"""The report's sections, one function each, in the page's order: summary,
tracking, 3-D view, obstacles, team, weights, certificates, figures (the
campaign's is in :mod:`dcdc.report.campaign`). Each returns its HTML."""

from __future__ import annotations

import html
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..plan import Plan
from .data import CLOSE_FACTOR
from .markup import flatten, fmt, img, layers_table, pairs_table, table, team_svg, verdict

CERT_KEYS = ("safe", "clearance_lower_bound_m", "sampled_min_m", "required_m", "worst_pair",
             "worst_time_s", "containment_ok", "max_constraint_violation", "delta_m", "epsilon_m",
             "segments", "segment_s", "candidate_pairs", "max_interpolation_error_m",
             "obstacles_ok", "obstacle_clearance_lower_bound_m", "worst_obstacle", "worst_obstacle_agent",
             "worst_obstacle_time_s", "geofence_ok", "geofence_clearance_lower_bound_m", "seconds")
BOUNDS_KEYS = ("safe", "mode", "clearance_lower_bound_m", "clearance_upper_bound_m", "required_m",
               "worst_pair", "uncertifiable_pairs", "seconds")
ALPHA_KEYS = ("mode", "found", "alpha_min", "alpha_max", "binding_pair", "table_ii_alpha_min",
              "clearance_at_unit_alpha_m", "evaluations", "seconds")
SIM_KEYS = ("controller", "duration_s", "max_tracking_error_m", "tracking_within_delta",
            "min_actual_distance_m", "distance_above_2epsilon", "certificate_held", "saturated")


def section(name: str, title: str, body: str) -> str:
    """<section id=name> with its <h2> title (HTML) and body."""
    return f'<section id="{name}"><h2>{title}</h2>' + body + "</section>"


def _get(d: dict[str, Any] | None, key: str) -> Any:
    return d.get(key) if d else None


def _keys_table(d: dict[str, Any], keys: tuple[str, ...]) -> str:
    """The table of those of keys that d has, in the order of keys."""
    return table([(k, d.get(k)) for k in keys if k in d])


def header(title: str, plan: Plan) -> str:
    return (f"<h1>{html.escape(title)}</h1><p>{html.escape(plan.scenario.description)}"
            f" &mdash; {len(plan.scenario.team.agent_ids)} agents, t in [{plan.t0:g}, {plan.tf:g}] s</p>")


def summary_section(summary: dict | None, notes: list[str], certificate: dict | None,
                    sim_summary: dict | None, flight_info: dict | None) -> str:
    """The three verdicts, the run summary (flattened) and what is missing."""
    verdicts = ("<p class=\"verdicts\">plan certificate "
                + verdict(_get(certificate, "safe"), "certified", "NOT certified")
                + " simulation tracking &le; delta "
                + verdict(_get(sim_summary, "tracking_within_delta"), "yes", "no")
                + " flight tracking &le; delta "
                + verdict(_get(flight_info, "tracking_within_delta"), "yes", "no")
                + "</p>")
    return section("summary", "Summary", verdicts
                   + (table(flatten(summary)) if summary else "<p>no run summary (summary.json)</p>")
                   + (f"<ul class=\"notes\">{''.join(f'<li>{html.escape(n)}</li>' for n in notes)}</ul>"
                      if notes else ""))


def tracking_section(delta: float, prediction: dict | None, sim: dict | None,
                     flight: dict | None, plan: Plan, flown: dict | None = None) -> str:
    """delta assumed by the certificate, predicted on the vehicle profile
    before the flight, met by the simulation, and flown (`flight`: the
    log's plan phase; `flown`: the bridge's summary, flight.json)."""
    def cell(value):
        return "-" if value is None else f"{value:.3f} m" + (
            " (within)" if value <= delta else " (ABOVE delta)")

    p = (prediction or {}).get("prediction") or {}
    bound = (prediction or {}).get("bound")
    profile = p.get("profile", plan.scenario.profile().name)
    rows = {"delta assumed (the certificate's)": f"{delta:g} m"}
    if bound:
        rows[f"predicted on the '{profile}' profile (the bound, predicted_m)"] = (
            ("at least " if not bound["complete"] else "") + cell(bound["predicted_m"]))
        rows["the bound is"] = (f"the {100 * bound['confidence']:g}% upper bound of the p{100 * bound['quantile']:g} "
                                f"of the flight's maximum over {bound['draws']} simulated flights"
                                + ("" if bound["complete"] else
                                   f" (stopped once above delta; {bound['draws_planned']} planned)")
                                + (" (nothing random in this profile: one flight)" if bound.get("deterministic")
                                   else f", order statistic {bound['rank']} of {bound['draws_planned']}"))
        rows["model margin"] = ("not measured: " + bound["margin_source"] if bound["margin"] is None
                                else f"x (1 + {bound['margin']:g}): {bound['margin_source']}")
        rows["drawn at random"] = "; ".join(bound["random"]) or "nothing"
        rows["not drawn"] = "; ".join(bound["not_drawn"])
        rows["point estimate (the profile's own seeds)"] = cell(bound["point_m"])
        if bound.get("phase_predicted_m"):
            rows[f"predicted by phase, over {bound['watched']}"] = ", ".join(
                f"{k} {v:.3f} m" for k, v in bound["phase_predicted_m"].items())
        plan_bound = (prediction or {}).get("plan_bound")
        if plan_bound:
            rows["predicted over the plan's own part (which chose the retiming)"] = (
                ("at least " if not plan_bound["complete"] else "") + cell(plan_bound["predicted_m"]))
    else:
        rows[f"predicted on the '{profile}' profile"] = cell(p.get("max_tracking_error_m"))
    rows["simulated (closed loop, matched start)"] = cell((sim or {}).get("max_tracking_error_m"))
    rows["flown (dcdc-sitl over MAVLink), the plan after its first seconds"] = cell(
        (flight or {}).get("max_tracking_error_m"))
    rows["flown, against the setpoints sent from take-off to landing (the monitor's)"] = cell(
        ((flown or {}).get("assurance") or {}).get("max_setpoint_error_m"))
    if prediction:
        suggested = prediction.get("suggested_factor")
        rows["retiming factor needed"] = "none found up to x64" if suggested is None else f"x{suggested:g}"
        rows["retiming factor applied"] = f"x{prediction.get('applied_factor', 1.0):g}"
    rows["plan duration"] = f"{plan.tf - plan.t0:g} s"
    return section("tracking", "Tracking: delta assumed, predicted, flown", table(rows))


def view3d_section(anim: dict[str, Any], required: float) -> str:
    """The canvas and its controls; report.js draws the animation's data."""
    return section("view3d", "The team along its path (desired positions)",
                   '<div class="viewer"><canvas id="view" width="900" height="560"></canvas>'
                   '<div class="controls"><button id="play" type="button">pause</button>'
                   '<input id="scrub" type="range" min="0" value="0" step="1">'
                   '<span id="time">t = 0 s</span>'
                   '<label><input id="show-sim" type="checkbox" checked> simulation (white rings)</label>'
                   '<label><input id="show-flight" type="checkbox" checked> flight (yellow rings)</label>'
                   '<label><input id="follow" type="checkbox"> follow the team</label></div>'
                   f'<p class="small">Drag to orbit, wheel to zoom. Red lines: pairs within '
                   f"{CLOSE_FACTOR:g} &times; required = {CLOSE_FACTOR * required:.2f} m (Chebyshev). "
                   f"{len(anim['ids'])} of {anim['agents']} agents drawn, {len(anim['t'])} frames. "
                   "Rings: actual positions where the simulation or the flight recorded them "
                   "(plan time).</p></div>")


def obstacles_section(plan: Plan, figure: FilePath) -> str:
    """The obstacles described, and their clearance figure."""
    return section("obstacles", "Obstacles and geofence", '<p class="small">'
                   + "<br>".join(html.escape(o.describe()) for o in plan.scenario.obstacles)
                   + ("<br>geofence: keep-in region" if plan.scenario.geofence is not None else "")
                   + "</p>" + img(figure, "each vehicle's clearance over time against the margin it "
                                  "needs (desired positions: delta + epsilon; actual: epsilon)"))


def team_section(plan: Plan) -> str:
    return section("team", "Team: layers and graph", '<div class="row">' + team_svg(plan)
                   + "<div>" + layers_table(plan) + "</div></div>")


def weights_section(figures_dir: FilePath) -> str:
    return section("weights", "Weights over time against their bounds",
                   img(figures_dir / "plan_weights.png", "every alpha and beta over the whole plan"))


def certificate_section(plan: Plan, certificate: dict | None, bounds: dict, grid: np.ndarray,
                        pairs: list[dict], required: float) -> str:
    """The plan certificate, the bounds certificate, alpha_min, and the plan's
    closest pairs on the time grid."""
    body = "<h3>Plan certificate " + verdict(_get(certificate, "safe"), "safe", "NOT certified") + "</h3>"
    if certificate:
        body += _keys_table(certificate, CERT_KEYS)
        body += "<ul class=\"small\">" + "".join(
            f"<li>{html.escape(a)}</li>" for a in certificate.get("assumptions", [])) + "</ul>"
    else:
        body += "<p>no certificate.json</p>"
    bc, am = bounds.get("certificate"), bounds.get("alpha_min")
    body += "<h3>Bounds certificate " + verdict(_get(bc, "safe"), "safe", "not safe") + "</h3>"
    body += _keys_table(bc, BOUNDS_KEYS) if bc else "<p>no bounds.json</p>"
    if am:
        body += "<h3>alpha_min</h3>" + _keys_table(am, ALPHA_KEYS)
    body += (f"<h3>Closest pairs of the plan</h3><p class=\"small\">minimum Chebyshev distance "
             f"of desired positions on {grid.size} times over [{plan.t0:g}, {plan.tf:g}] s; "
             f"required 2 (delta + epsilon) = {required:.3f} m. The certificate's bound holds "
             "over continuous time; this table is sampled.</p>" + pairs_table(pairs, required))
    return section("certificate", "Safety certificates", body)


def mission_section(mission: dict[str, Any], flight: dict[str, Any] | None = None) -> str:
    """The whole mission's certificate (mission.json, dcdc.mission): each
    phase's window on the mission clock, its guaranteed least distance, its
    closest pair and verdict, and the least distance flown in it (flight.json);
    the ground, obstacles and geofence; the stop from any instant; and the
    flight's breaches and contingency, if any."""
    flown = (flight or {}).get("min_distance_by_phase_m") or {}
    rows = "".join(
        f"<tr><td>{html.escape(p['phase'])}</td><td>{p['t_start_s']:.2f}</td><td>{p['t_end_s']:.2f}</td>"
        f"<td>{html.escape(fmt(p['clearance_lower_bound_m']))}</td>"
        f"<td>{html.escape(fmt(p['worst_pair']) if p['worst_pair'] else '-')}</td>"
        f"<td>{verdict(p['safe'], 'safe', 'NOT certified')}</td>"
        f"<td>{html.escape(fmt(flown.get(p['phase'])) if p['phase'] in flown else '-')}</td></tr>"
        for p in mission["phases"])
    body = ("<h3>Mission certificate " + verdict(mission.get("safe"), "safe", "NOT certified") + "</h3>"
            f"<p class=\"small\">every pair's desired positions over the whole mission, from the ground "
            f"at each home to the landing, more than 2 (delta + epsilon) = {mission['required_m']:g} m "
            "apart (Chebyshev, continuous time): the plan phase by the plan certificate, the other "
            "phases by their polynomial legs (docs/mission.md)</p>"
            '<table class="grid"><tr><th>phase</th><th>start (s)</th><th>end (s)</th>'
            "<th>clearance &ge; (m)</th><th>closest pair</th><th>verdict</th>"
            "<th>least flown (m)</th></tr>" + rows + "</table>"
            + _keys_table(mission, ("clearance_lower_bound_m", "worst_pair", "worst_phase", "worst_time_s",
                                    "sampled_min_m", "ground_ok", "obstacles_ok", "geofence_ok",
                                    "seconds")))
    stop = mission.get("stop")
    if stop:
        body += ("<h3>Stop from any instant " + verdict(stop.get("certified"), "certified", "NOT certified")
                 + "</h3><p class=\"small\">a monotone retiming of the mission to rest along the same paths "
                 "(docs/mission.md, \"The stop\"); the landing from it: "
                 + html.escape(stop.get("landing_rule", "")) + "</p>"
                 + _keys_table(stop, ("duration_s", "tau_end_offset_s", "accel_bound_xy_ms2",
                                      "accel_bound_z_ms2", "accel_limit_xy_ms2", "unsafe_intervals_s",
                                      "simultaneous_descent_safe", "seconds")))
    assurance = (flight or {}).get("assurance")
    if assurance:
        c = assurance.get("contingency")
        body += ("<h3>Runtime assurance in the flight " + verdict(not assurance.get("breaches"),
                                                                   "no breach", "CONTINGENCY")
                 + "</h3>" + _keys_table(assurance, ("link_timeout_s", "max_setpoint_error_m",
                                                     "max_setpoint_error_agent", "within_delta",
                                                     "monitored_samples")))
        if c:
            body += "<p class=\"small\">the first breach and the certified stop it started</p>" + \
                _keys_table(c, tuple(c))
    return section("mission", "Whole mission", body)


def figures_section(agent: int, sim_summary: dict | None, sim_figs: dict[str, FilePath],
                    flight_info: dict | None, flight_figs: dict[str, FilePath]) -> str:
    """The paper's figures, the simulation's beside the flight's, under
    their two tables."""
    def side(sim_name: str, flight_name: str, caption: str) -> str:
        return ('<div class="pair">' + img(sim_figs.get(sim_name), f"simulation: {caption}")
                + img(flight_figs.get(flight_name), f"flight: {caption}") + "</div>")

    info = "<div class=\"row\">"
    if sim_summary:
        info += "<div><h3>simulation</h3>" + table([(k, sim_summary.get(k)) for k in SIM_KEYS]) + "</div>"
    if flight_info:
        info += "<div><h3>flight</h3>" + table(flight_info) + "</div>"
    info += "</div>"
    return section(
        "figures", "The paper's figures: simulation and MAVLink flight", info
        + side(f"quad{agent}_x.png", "flight_x.png", f"quadcopter {agent}, x (Fig. 4)")
        + side(f"quad{agent}_y.png", "flight_y.png", f"quadcopter {agent}, y (Fig. 5)")
        + side("tracking_error.png", "flight_tracking_error.png", "tracking error against delta")
        + side("min_distance.png", "flight_min_distance.png", "minimum distance against 2 epsilon")
        + '<div class="pair">' + img(sim_figs.get("formation.png"), "simulation: formation (Fig. 3)")
        + img(sim_figs.get(f"quad{agent}_thrust.png"), f"simulation: quadcopter {agent} thrust (Fig. 6)")
        + "</div><div class=\"pair\">"
        + img(sim_figs.get(f"quad{agent}_rotors.png"), f"simulation: quadcopter {agent} rotor speeds (Fig. 7)")
        + "</div><p class=\"small\">The flight log has no thrust or rotor speeds.</p>")
