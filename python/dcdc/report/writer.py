"""write_report: read an output folder, write the figures, assemble the
page's data and sections (the files it reads: :mod:`dcdc.report`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

from ..plan import Plan, load_plan
from .campaign import campaign_headline, campaign_section
from .clearance import clearance_figure
from .data import add_overlays, animation_data, embedded_json, plan_pairs, read_json
from .flight import Flight, flight_figures, flight_info
from .page import render_page
from .sections import (certificate_section, figures_section, header, mission_section,
                       obstacles_section, summary_section, team_section, tracking_section,
                       view3d_section, weights_section)


@dataclass
class Folder:
    """What an output folder holds, read once, and the margins the report
    assumes: the certificate's delta, epsilon and required distance, else
    the scenario's."""
    out_dir: FilePath
    plan: Plan
    agent: int  # the vehicle of the per-vehicle figures
    summary: dict[str, Any] | None
    certificate: dict[str, Any] | None
    bounds: dict[str, Any]
    campaign: dict[str, Any] | None
    delta: float
    epsilon: float
    required: float
    notes: list[str] = field(default_factory=list)  # what is missing, shown in the summary

    @property
    def figures_dir(self) -> FilePath:
        return self.out_dir / "figures"


@dataclass
class Recorded:
    """What the simulation and the flight recorded, and their figures."""
    result: Any = None  # dcdc.simulate.SimulationResult
    sim_summary: dict[str, Any] | None = None
    sim_figs: dict[str, FilePath] = field(default_factory=dict)
    flight: Flight | None = None
    flight_info: dict[str, Any] | None = None
    flight_figs: dict[str, FilePath] = field(default_factory=dict)


def write_report(out_dir: str | FilePath, summary: dict | None = None,
                 output: str | FilePath | None = None, agent: int | None = None) -> FilePath:
    """Write ``out_dir/report.html`` (or `output`) and ``out_dir/figures/*.png``
    from the files of an output folder (:mod:`dcdc.report`); returns the HTML path.

    summary: the run summary shown at the top (default: ``out_dir/summary.json``
    when present). agent: id of the vehicle of the per-vehicle figures
    (default 6, the paper's, when the team has it, else the last agent).
    Only ``plan.npz`` is required; a missing input leaves its section saying so.
    """
    folder = read_folder(FilePath(out_dir), summary, agent)
    _weights_figure(folder)
    recorded = Recorded()
    _simulation(folder, recorded)
    _flight(folder, recorded)
    plan = folder.plan
    grid, pairs = plan_pairs(plan)
    anim = animation_data(plan, folder.required)
    add_overlays(anim, recorded.result, recorded.flight)
    data = {"scenario": plan.scenario.name, "t0": plan.t0, "tf": plan.tf,
            "closest_pairs": pairs, "animation": anim, "certificate": folder.certificate,
            "bounds": folder.bounds, "summary": folder.summary, "campaign": folder.campaign}
    title = f"dcdc report: {plan.scenario.name}"
    page = render_page(title, header(title, plan), _sections(folder, recorded, grid, pairs, anim),
                       _nav_extra(folder),
                       embedded_json(data))
    target = FilePath(output) if output is not None else folder.out_dir / "report.html"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(page, encoding="utf-8")
    return target


def read_folder(out_dir: FilePath, summary: dict | None, agent: int | None) -> Folder:
    """The folder's plan, summary (given, else summary.json, else the
    campaign's headline), certificates and campaign; makes figures/."""
    plan = load_plan(out_dir / "plan.npz")
    ids = list(plan.scenario.team.agent_ids)
    if agent is None:
        agent = 6 if 6 in ids else ids[-1]
    campaign = read_json(out_dir / "campaign.json")
    if summary is None:
        summary = read_json(out_dir / "summary.json")
    if summary is None and campaign is not None:
        summary = campaign_headline(campaign)
    certificate = read_json(out_dir / "certificate.json")
    bounds = read_json(out_dir / "bounds.json") or {}
    (out_dir / "figures").mkdir(parents=True, exist_ok=True)

    def assumed(key: str, default: float) -> float:  # the certificate's, else the scenario's
        value = (certificate or {}).get(key)
        return default if value is None else float(value)

    delta = assumed("delta_m", plan.scenario.delta_m)
    epsilon = assumed("epsilon_m", plan.scenario.epsilon_m)
    return Folder(out_dir, plan, agent, summary, certificate, bounds, campaign, delta, epsilon,
                  assumed("required_m", 2.0 * (delta + epsilon)))


def _weights_figure(folder: Folder) -> None:
    """figures/plan_weights.png: the whole plan's weights against their bounds."""
    from ..figures import _pyplot, weights_figure

    plt = _pyplot()
    fig = weights_figure(folder.plan)
    fig.savefig(folder.figures_dir / "plan_weights.png", dpi=120)
    plt.close(fig)


def _simulation(folder: Folder, recorded: Recorded) -> None:
    """simulation.npz, when there, and the paper's figures from it."""
    sim_path = folder.out_dir / "simulation.npz"
    if not sim_path.exists():
        folder.notes.append("no simulation.npz: the simulation's figures are missing")
        return
    from ..figures import write_figures
    from ..simulate import load_result

    recorded.result = load_result(sim_path)
    recorded.sim_summary = recorded.result.summary
    try:
        recorded.sim_figs = {p.name: p for p in write_figures(
            recorded.result, folder.figures_dir, plan=folder.plan, agent=folder.agent)}
    except ValueError as error:
        folder.notes.append(f"simulation figures: {error}")


def _flight(folder: Folder, recorded: Recorded) -> None:
    """flight.npz, when there, its figures and its table."""
    flight_path = folder.out_dir / "flight.npz"
    if not flight_path.exists():
        folder.notes.append("no flight.npz (e.g. --no-fly): the flight's figures are missing")
        return
    recorded.flight = Flight(flight_path, folder.plan)
    try:
        recorded.flight_figs = flight_figures(recorded.flight, folder.figures_dir, folder.agent,
                                              folder.epsilon, folder.delta)
    except ValueError as error:
        folder.notes.append(f"flight figures: {error}")
    recorded.flight_info = flight_info(recorded.flight, folder.delta)


def _nav_extra(folder: Folder) -> str:
    """Links to the sections only some folders have."""
    return ((' <a href="#mission">mission</a>' if (folder.out_dir / "mission.json").exists() else "")
            + (' <a href="#campaign">campaign</a>' if folder.campaign is not None else ""))


def _sections(folder: Folder, recorded: Recorded, grid, pairs: list[dict],
              anim: dict[str, Any]) -> list[str]:
    """Every section of the page, in order."""
    plan = folder.plan
    sections = [summary_section(folder.summary, folder.notes, folder.certificate,
                                recorded.sim_summary, recorded.flight_info),
                tracking_section(folder.delta, read_json(folder.out_dir / "prediction.json"),
                                 recorded.sim_summary, recorded.flight_info, plan,
                                 read_json(folder.out_dir / "flight.json")),
                view3d_section(anim, folder.required)]
    if plan.scenario.obstacles or plan.scenario.geofence is not None:
        figure = clearance_figure(plan, recorded.result, folder.figures_dir, folder.delta, folder.epsilon)
        sections.append(obstacles_section(plan, figure))
    sections += [team_section(plan), weights_section(folder.figures_dir),
                 certificate_section(plan, folder.certificate, folder.bounds, grid, pairs, folder.required)]
    mission = read_json(folder.out_dir / "mission.json")
    if mission is not None:
        sections.append(mission_section(mission, read_json(folder.out_dir / "flight.json")))
    sections += [figures_section(folder.agent, recorded.sim_summary, recorded.sim_figs,
                                 recorded.flight_info, recorded.flight_figs)]
    if folder.campaign is not None:
        sections.append(campaign_section(folder.campaign, folder.figures_dir))
    return sections
