"""The "Robustness campaign" section (a folder with ``campaign.json``, from
``dcdc campaign``), and the summary of a folder that holds only a campaign."""

from __future__ import annotations

import html
from pathlib import Path as FilePath
from typing import Any

from .markup import fmt, img, table
from .sections import section


def campaign_section(campaign: dict[str, Any], figures_dir: FilePath) -> str:
    """The campaign's probabilities with their intervals, quantiles, what
    failed first, the worst runs (with the command that flies one again)
    and the histograms."""
    spec = campaign["spec"]
    return section(
        "campaign", "Robustness campaign",
        f"<p class=\"small\">{campaign['runs']} closed-loop flights of the plan, each under disturbances "
        "drawn from its own seed; the intervals are exact (Clopper-Pearson). Fly run K again alone: "
        f"<code>dcdc campaign {html.escape(campaign['plan']['source'])} -o DIR --seed {spec['seed']} "
        "... --only K</code> with this campaign's options.</p>"
        + table(_rows(campaign)) + "<h3>Quantiles over the runs</h3>" + _quantiles(campaign)
        + _worst_runs(campaign) + _figures(figures_dir))


def _rows(campaign: dict[str, Any]) -> list[tuple[str, Any]]:
    """The runs, the plan, the spec, each probability with its interval,
    every disturbance and what failed first."""
    def p(name: str, of: str = "") -> str:
        value, (lo, hi) = campaign[f"p_{name}"], campaign[f"p_{name}_ci"]
        return (f"{campaign[f'{name}_runs']} of {of or str(campaign['runs']) + ' runs'}: "
                + ("-" if value is None else f"{value:.4f}") + f" [{lo:.4f}, {hi:.4f}]")

    spec = campaign["spec"]
    rows = [("runs", f"{campaign['runs']} of {campaign['runs_requested']} requested"
             + ("" if campaign["complete"] else " (incomplete: dcdc campaign ... --resume)")),
            ("plan", f"{campaign['plan']['source']} ({campaign['plan']['agents']} agents, "
                     f"digest {campaign['plan']['digest'][:12]})"),
            ("profile, seed", f"{spec['profile']}, {spec['seed']}"),
            (f"P(delta = {campaign['delta_m']:g} m exceeded), {100 * campaign['confidence']:g}% CI",
             p("delta_exceeded")),
            (f"P(separation 2 epsilon = {campaign['two_epsilon_m']:g} m broken), "
             f"{100 * campaign['confidence']:g}% CI", p("separation_broken")),
            ("P(a rotor saturated)", p("saturated"))]
    if campaign.get("p_contingency") is not None and spec.get("on_breach") == "stop":
        rows.append((f"P(the certified stop flown on a breach, T = {spec['stop_duration_s']:.2f} s)",
                     p("contingency")))
        if campaign["p_separation_held_after_contingency"] is not None:
            flown = campaign["contingency_runs"] - campaign["contingency_too_late_runs"]
            rows.append(("P(separation held, of the stops flown)",
                         p("separation_held_after_contingency", f"{flown} stops")))
    if campaign.get("p_obstacle_hit") is not None:
        rows.append(("P(an obstacle hit)", p("obstacle_hit")))
    rows += [(f"disturbances.{k}", v) for k, v in spec["disturbances"].items()]
    ff = campaign["first_failure"]
    rows.append(("what failed first", f"delta {ff['delta']} (after a rotor failure of that agent "
                                      f"{ff['after_rotor_failure']}), separation {ff['separation']}, "
                                      f"nothing {ff['none']}"))
    return rows


def _quantiles(campaign: dict[str, Any]) -> str:
    """The quantiles of the max tracking error, the min distance (and the
    min obstacle clearance) over the runs."""
    quantiles = [("max tracking error (m)", campaign["max_tracking_error_m"]),
                 ("min distance (m)", campaign["min_distance_m"])]
    if campaign.get("min_obstacle_clearance_m"):
        quantiles.append(("min obstacle clearance (m)", campaign["min_obstacle_clearance_m"]))
    keys = list((campaign["max_tracking_error_m"] or {}).get("quantiles", {}))
    return ('<table class="grid"><tr><th>quantile</th>' + "".join(f"<th>{html.escape(k)}</th>" for k in keys)
            + "</tr>" + "".join(
                f"<tr><th>{html.escape(name)}</th>" + "".join(
                    f"<td>{html.escape(fmt(block['quantiles'].get(k)))}</td>" for k in keys) + "</tr>"
                for name, block in quantiles) + "</table>")


def _worst_runs(campaign: dict[str, Any]) -> str:
    """The worst runs by tracking error and by distance, each with its seed,
    first failure, wind heading and failed rotors."""
    from ..campaign.stats import describe_first_failure

    worst = ""
    for what, runs in (("largest tracking error", campaign["worst_runs"]["max_tracking_error"]),
                       ("closest vehicles", campaign["worst_runs"]["min_distance"])):
        body = "".join(
            f"<tr><td>{r['run']}</td><td>{r['seed']}</td><td>{html.escape(fmt(r['max_tracking_error_m']))}"
            f" (agent {r['max_tracking_error_agent']})</td><td>{html.escape(fmt(r['min_distance_m']))}"
            f" ({html.escape(fmt(r['min_distance_pair']))})</td>"
            f"<td>{html.escape(describe_first_failure(r['first_failure']))}</td>"
            f"<td>{r['drawn']['wind_heading_deg']:.0f}&deg;, {len(r['drawn']['rotor_failures'])} rotor "
            f"failures</td></tr>" for r in runs)
        worst += (f"<h3>Worst runs: {what}</h3><table class=\"grid\"><tr><th>run</th><th>seed</th>"
                  "<th>max tracking error (m)</th><th>min distance (m)</th><th>first failure</th>"
                  f"<th>wind heading, failures</th></tr>{body}</table>")
    return worst


def _figures(figures_dir: FilePath) -> str:
    return ('<div class="pair">'
            + img(figures_dir / "campaign_tracking_error.png", "max tracking error of each run against delta")
            + img(figures_dir / "campaign_min_distance.png", "closest vehicles of each run against 2 epsilon")
            + "</div>" + img(figures_dir / "campaign_agents.png", "how often each agent left delta"))


def campaign_headline(campaign: dict[str, Any]) -> dict[str, Any]:
    """The summary of a folder that holds a campaign and no run summary."""
    return {"campaign runs": campaign["runs"], "complete": campaign["complete"],
            "profile": campaign["spec"]["profile"], "delta_m": campaign["delta_m"],
            "p_delta_exceeded": campaign["p_delta_exceeded"], "p_delta_exceeded_ci": campaign["p_delta_exceeded_ci"],
            "p_separation_broken": campaign["p_separation_broken"],
            "p_separation_broken_ci": campaign["p_separation_broken_ci"]}
