"""The main job: scenario -> bounds certificate and alpha_min -> plan ->
plan certificate -> closed-loop simulation -> MAVLink flight on a loopback
harness -> report, into one output folder (``dcdc run``, ``dcdc fly``).

Every stage writes the file the next one reads, so each can also be run
alone (``dcdc plan``, ``dcdc certify``, ``dcdc simulate``, ``dcdc fly``,
``dcdc report``). The flight is real: ``dcdc-sitl`` (N simulated PX4-like
vehicles on loopback UDP) and ``dcdc-mavlink`` (the bridge) run as their own
processes and exchange MAVLink 2 datagrams (dcdc.run.flight).
"""

from __future__ import annotations

import json
import time
from pathlib import Path as FilePath
from typing import Any, Callable

import numpy as np

from ..bounds import PlanNotCertified, alpha_min, bounds_verdict_line, progress_printer
from ..plan import Plan, fit_plan, load_plan
from ..scenario import Scenario
from .flight import FlightError, console_script, fly, free_port_block

# Independent-alpha alpha_min takes a dozen certificates; above this team
# size the run reports the uniform one only (docs/safety.md).
INDEPENDENT_BOUNDS_MAX_AGENTS = 64
# Recorded simulation samples (agents x samples) at most: a 1,000-agent run
# records at 25 Hz, a 10,000-agent one at 2.5 Hz (the metrics are taken at
# every step either way), so simulation.npz stays near 1 GB at most.
SIM_RECORD_SAMPLES = 1_500_000
# The bounds stage's wall-time budget by default, s: past it the stage
# reports what it proved (UNDECIDED when the requirement lies between).
BOUNDS_BUDGET_S = 60.0


def write_json(path: FilePath, value: Any) -> None:
    path.write_text(json.dumps(value, indent=2, default=numpy_default), encoding="utf-8")


class Stages:
    """Runs the stages in order, timing each and printing a header line."""

    def __init__(self, echo: Callable[[str], Any]):
        self.echo = echo
        self.seconds: dict[str, float] = {}

    def __call__(self, name: str, what: str, work: Callable[[], Any]) -> Any:
        self.echo(f"[{len(self.seconds) + 1}] {name}: {what}")
        start = time.monotonic()
        try:
            return work()
        finally:
            self.seconds[name] = round(time.monotonic() - start, 3)


def run(scenario: Scenario, out_dir: str | FilePath, fly_plan: bool = True,
        start: str = "random", seed: int = 1, certify_policy: str = "repair",
        echo: Callable[[str], Any] = print, fit_progress=None, sim_progress=None,
        fly_speed: float | None = None, retime_policy: str = "off",
        bounds_budget_s: float = BOUNDS_BUDGET_S) -> dict[str, Any]:
    """The whole pipeline into `out_dir`; returns the summary (also written
    to ``summary.json``). ``summary["ok"]`` is False when the plan is not
    certified, the predicted tracking error is above delta, or the
    simulation or the flight broke an assumption.

    `retime_policy`: "off" (a plan predicted above delta is not flown; the
    smallest retiming factor that would bring it under is proposed) or
    "auto" (that factor is applied, and the retimed plan certified,
    simulated and flown). `bounds_budget_s`: the bounds stage's budget of
    wall time; Ctrl-C there writes its partial answer to bounds.json and
    stops the run (KeyboardInterrupt)."""
    if retime_policy not in ("off", "auto"):
        raise ValueError(f"retime must be 'off' or 'auto', got {retime_policy!r}")
    out = FilePath(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    stages = Stages(echo)
    team = scenario.team
    vehicle = scenario.profile()
    summary: dict[str, Any] = {"scenario": scenario.name, "agents": team.size, "profile": vehicle.name,
                               "delta_m": scenario.delta_m, "delta_assumed_m": scenario.delta_m,
                               "epsilon_m": scenario.epsilon_m,
                               "required_m": scenario.required_m, "two_epsilon_m": 2 * scenario.epsilon_m}

    def validate():
        (out / "scenario.toml").write_text(scenario.to_toml(), encoding="utf-8")
        for warning in team.warnings:
            echo(f"  warning: {warning}")
        echo(f"  {team.size} agents in {team.num_layers} layers; delta {scenario.delta_m:g} m, "
             f"epsilon {scenario.epsilon_m:g} m: required distance {scenario.required_m:g} m")

    stages("validate", f"team '{scenario.name}'", validate)

    def bounds():
        started = time.monotonic()
        printer = progress_printer(echo)
        a_min = alpha_min(scenario, "uniform", budget_s=bounds_budget_s, progress=printer)
        cert = a_min["team_certificate"]
        record = {"certificate": cert, "alpha_min": a_min}
        interrupted = cert["stopped"] == "interrupted"
        left = bounds_budget_s - (time.monotonic() - started)
        if team.size <= INDEPENDENT_BOUNDS_MAX_AGENTS and not interrupted and left > 0:
            independent = alpha_min(scenario, "independent", budget_s=left, progress=printer)
            record["independent"] = independent["team_certificate"]
            record["alpha_min_independent"] = independent
            interrupted = independent["certificate"]["stopped"] == "interrupted"
        write_json(out / "bounds.json", record)
        echo(f"  every admissible weight (uniform alpha in [{team.alpha_min:g}, {team.alpha_max:g}]): "
             + bounds_verdict_line(cert))
        found = a_min["alpha_min"]
        echo(f"  alpha_min = {'none' if found is None else f'{found:.4f}'} uniform"
             + (f", {record['alpha_min_independent']['alpha_min'] or float('nan'):.4f} independent"
                if "alpha_min_independent" in record else "")
             + f" (scenario: {team.alpha_min:g})")
        if interrupted:
            echo(f"  interrupted: the partial answer is in {out / 'bounds.json'}")
            raise KeyboardInterrupt
        return record

    record = stages("bounds", "bounds certificate and alpha_min", bounds)
    summary["bounds_safe"] = record["certificate"]["safe"]
    summary["alpha_min"] = record["alpha_min"]["alpha_min"]

    def plan_stage():
        try:
            plan = fit_plan(scenario, start=start, seed=seed, progress=fit_progress,
                            certify=certify_policy)
        except PlanNotCertified as error:
            echo(f"  {error}")
            plan = error.plan
        plan.save(out / "plan.npz")
        r = plan.report
        echo(f"  {r['termination']} after {r['iterations']} iterations in {r['seconds']:.2f} s; "
             f"paper loss {r['paper_loss']:.2e} m^2; "
             f"{r.get('certification', {}).get('action', 'not certified during the fit')}")
        return plan

    plan: Plan = stages("plan", f"fit the weights (start {start}, certify {certify_policy})", plan_stage)

    def certify():
        cert = plan.certify()
        write_json(out / "certificate.json", cert)
        echo(f"  {'SAFE' if cert['safe'] else 'NOT CERTIFIED'}: clearance >= "
             f"{cert['clearance_lower_bound_m']:.4f} m over all t (required {cert['required_m']:g} m), "
             f"closest pair {cert['worst_pair']} at t = {cert['worst_time_s']:.2f} s")
        from ..obstacles import certificate_lines

        for line in certificate_lines(cert, scenario.obstacles, scenario.geofence is not None):
            echo(line)
        return cert

    cert = stages("certify", "plan certificate over continuous time", certify)
    summary.update(certified=bool(cert["safe"]), clearance_lower_bound_m=cert["clearance_lower_bound_m"],
                   worst_pair=cert["worst_pair"])

    def predict_stage():
        nonlocal plan, cert
        from ..predict import no_factor_reason, predict_flight, retime_factor
        from ..retime import retime

        prediction = predict_flight(plan, vehicle, progress=sim_progress)
        record: dict[str, Any] = {"prediction": prediction, "suggested_factor": 1.0, "applied_factor": 1.0}
        predicted = prediction["max_tracking_error_m"]
        echo(f"  on the '{vehicle.name}' profile the flight's tracking error will be {predicted:.3f} m "
             f"(delta {scenario.delta_m:g} m; tilt setpoint up to {prediction['max_tilt_setpoint_deg']:.1f} "
             f"deg, at the limit {100 * prediction['tilt_limited_fraction']:.0f}% of the time)")
        if predicted > scenario.delta_m:
            echo(f"  {predicted - scenario.delta_m:.3f} m above delta: searching the smallest retiming factor")
            search = retime_factor(plan, vehicle=vehicle, echo=echo, progress=sim_progress)
            record["search"] = search
            factor = search["factor"]
            record["suggested_factor"] = factor
            if factor is None:
                record["no_factor"] = no_factor_reason(search, scenario.delta_m)
                echo(f"  on the '{vehicle.name}' profile {record['no_factor']}")
            else:
                echo(f"  on the '{vehicle.name}' profile this plan needs {factor:g}x its duration "
                     f"({(plan.tf - plan.t0) * factor:.1f} s) for delta = {scenario.delta_m:g} m")
                if retime_policy == "auto":
                    plan.save(out / "plan-original.npz")
                    plan = retime(plan, factor)
                    plan.save(out / "plan.npz")
                    cert = plan.certify()
                    write_json(out / "certificate.json", cert)
                    prediction = predict_flight(plan, vehicle, progress=sim_progress)
                    record["prediction"] = prediction
                    record["applied_factor"] = factor
                    echo(f"  --retime auto: flying x{factor:g} ({plan.tf - plan.t0:.1f} s), predicted "
                         f"{prediction['max_tracking_error_m']:.3f} m; certificate "
                         f"{'SAFE' if cert['safe'] else 'NOT CERTIFIED'}, clearance >= "
                         f"{cert['clearance_lower_bound_m']:.4f} m (unchanged by retiming)")
                else:
                    echo(f"  not flying it: `dcdc run --retime auto` applies the factor, "
                         f"`dcdc retime PLAN --factor {factor:g}` writes the retimed plan")
        write_json(out / "prediction.json", record)
        return record

    prediction = stages("predict", f"the flight's tracking error on the '{vehicle.name}' profile", predict_stage)
    predicted = prediction["prediction"]["max_tracking_error_m"]
    summary.update(delta_predicted_m=predicted, predicted_within_delta=bool(predicted <= scenario.delta_m),
                   retime_suggested=prediction["suggested_factor"],
                   retime_applied=prediction["applied_factor"], duration_s=plan.tf - plan.t0,
                   retime_none_reason=prediction.get("no_factor"),
                   certified=bool(cert["safe"]), clearance_lower_bound_m=cert["clearance_lower_bound_m"],
                   obstacle_clearance_lower_bound_m=cert["obstacle_clearance_lower_bound_m"],
                   geofence_clearance_lower_bound_m=cert["geofence_clearance_lower_bound_m"])

    def simulate_stage():
        from ..simulate import simulate

        duration = plan.tf - plan.t0
        rate = min(50.0, max(0.5, SIM_RECORD_SAMPLES / (team.size * max(duration, 1e-9))))
        result = simulate(plan, progress=sim_progress, record_rate_hz=rate)
        result.save(out / "simulation.npz")
        s = result.summary
        write_json(out / "simulation.json", s)
        echo(f"  {s['controller']}: max tracking error {s['max_tracking_error_m']:.2e} m (delta {scenario.delta_m:g}), "
             f"min actual distance {s['min_actual_distance_m']:.3f} m (2 epsilon "
             f"{2 * scenario.epsilon_m:g}); {s['vehicle_steps']:,} vehicle-steps in {s['seconds']:.2f} s")
        for line in _clearance_lines(s, "every vehicle's box", with_obstacle=True):
            echo(line)
        return s

    what = ("every vehicle as a Table I quadcopter under IOFL, 1 kHz RK4" if vehicle.name == "paper" else
            f"every vehicle on the '{vehicle.name}' profile ({vehicle.controller}), 1 kHz RK4")
    sim = stages("simulate", what, simulate_stage)
    summary.update(sim_max_tracking_error_m=sim["max_tracking_error_m"],
                   sim_min_actual_distance_m=sim["min_actual_distance_m"],
                   sim_assumptions_held=bool(sim["certificate_held"]),
                   sim_min_obstacle_clearance_m=sim.get("min_obstacle_clearance_m"),
                   sim_min_geofence_depth_m=sim.get("min_geofence_depth_m"))

    flight = None
    if fly_plan and cert["safe"] and summary["predicted_within_delta"]:
        def fly_stage():
            try:
                flown = fly(out / "plan.npz", out / "flight.npz", out / "flight.json", echo=echo,
                            speed=fly_speed)
            except FlightError as error:
                echo(f"  flight failed: {error}")
                return {"ok": False, "error": str(error)}
            if (scenario.obstacles or scenario.geofence is not None) and (out / "flight.npz").exists():
                flown.update(_flight_clearance(out / "flight.npz", load_plan(out / "plan.npz"), scenario, echo))
                flown["ok"] = bool(flown.get("ok") and flown.get("obstacles_clear", True)
                                   and flown.get("inside_geofence", True))
                write_json(out / "flight.json", flown)
            return flown

        flight = stages("fly", "dcdc-sitl harness + dcdc-mavlink bridge on loopback UDP", fly_stage)
        summary.update(flight_max_tracking_error_m=flight.get("max_tracking_error_m"),
                       flight_min_distance_m=flight.get("min_distance_m"),
                       flight_min_obstacle_clearance_m=flight.get("min_obstacle_clearance_m"),
                       flight_min_geofence_depth_m=flight.get("min_geofence_depth_m"),
                       flight_ok=bool(flight.get("ok")))
        if flight.get("error"):
            summary["flight_error"] = flight["error"]
    else:
        summary.update(flight_max_tracking_error_m=None, flight_min_distance_m=None,
                       flight_ok=None, flight_skipped=_why_not_flown(fly_plan, cert, summary, scenario))

    flight_ok = summary["flight_ok"] is not False
    summary["delta_flown_m"] = summary["flight_max_tracking_error_m"]
    summary["ok"] = bool(summary["certified"] and summary["sim_assumptions_held"] and flight_ok
                         and summary["predicted_within_delta"]
                         and (fly_plan is False or flight is not None))
    summary["seconds_per_stage"] = stages.seconds

    def report():
        from ..report import write_report

        path = write_report(out, summary)
        echo(f"  wrote {path} and {out / 'figures'}/*.png")
        return path

    stages("report", "report.html and figures", report)
    summary["seconds_per_stage"] = stages.seconds
    write_json(out / "summary.json", summary)
    return summary


def _flight_clearance(log_path: FilePath, plan, scenario: Scenario, echo) -> dict[str, Any]:
    """What the flown vehicles kept from the obstacles and the geofence, from
    the flight log's plan phase (dcdc.obstacles.flown_clearance)."""
    from ..obstacles import flown_clearance
    from ..report import Flight

    flight = Flight(FilePath(log_path), plan)
    out = flown_clearance(scenario.obstacles, scenario.geofence, flight.t, flight.actual, flight.agent_ids,
                          scenario.epsilon_m)
    for line in _clearance_lines(out, "every flown vehicle's box"):
        echo(line)
    return out


def _clearance_lines(s: dict[str, Any], boxes: str, with_obstacle: bool = False) -> list[str]:
    """The obstacle and geofence lines of a measured clearance (dcdc.obstacles.flown_clearance's
    keys, as the simulation summary has them too); `boxes` says whose boxes."""
    lines = []
    if s.get("min_obstacle_clearance_m") is not None:
        which = f"obstacle {s['min_obstacle_clearance_obstacle']}, " if with_obstacle else ""
        lines.append(f"  obstacles: {boxes} kept >= {s['min_obstacle_clearance_m']:.3f} m from them "
                     f"(agent {s['min_obstacle_clearance_agent']}, {which}"
                     f"t = {s['min_obstacle_clearance_time_s']:.2f} s){'' if s['obstacles_clear'] else ': HIT'}")
    if "inside_geofence" in s:
        lines.append(f"  geofence: {boxes} stayed >= {s['min_geofence_depth_m']:.3f} m inside"
                     f"{'' if s['inside_geofence'] else ': BREACHED'}")
    return lines


def _why_not_flown(fly_plan: bool, cert: dict, summary: dict, scenario: Scenario) -> str:
    if not fly_plan:
        return "--no-fly"
    if not cert["safe"]:
        return "plan not certified"
    factor = summary["retime_suggested"]
    return (f"predicted tracking error {summary['delta_predicted_m']:.3f} m is above delta "
            f"{scenario.delta_m:g} m; " + (f"retimed x{factor:g} it would fly within delta "
                                           f"(--retime auto)" if factor
                                           else summary.get("retime_none_reason") or "no retiming factor helps"))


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
        f"  alpha_min (bounds)    {fmt(summary['alpha_min'])}   team bounds certified: "
        f"{'yes' if summary['bounds_safe'] else 'no'}",
        f"  predicted tracking    {fmt(summary['delta_predicted_m'], '.3f')} m   vs delta "
        f"{summary['delta_m']:g} m on the '{summary['profile']}' profile"
        + (f", retimed x{summary['retime_applied']:g} ({summary['duration_s']:.1f} s)"
           if summary["retime_applied"] != 1.0 else
           f"; needs x{summary['retime_suggested']:g}" if summary["retime_suggested"] not in (None, 1.0)
           else ""),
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
    if summary.get("flight_skipped"):
        lines.append(f"  MAVLink flight        skipped ({summary['flight_skipped']})")
    else:
        lines.append(f"  MAVLink flight        {fmt(summary['flight_max_tracking_error_m'], '.3f')} m   vs delta "
                     f"{summary['delta_m']:g} m;  min distance {fmt(summary['flight_min_distance_m'], '.3f')} m "
                     f"vs 2 epsilon {summary['two_epsilon_m']:g} m")
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in summary["seconds_per_stage"].items())
    lines.append(f"  time per stage        {stages}")
    lines.append(f"  outputs in {out_dir}/: plan.npz, certificate.json, bounds.json, simulation.npz, "
                 f"{'flight.npz, ' if not summary.get('flight_skipped') else ''}report.html, figures/")
    return lines


def numpy_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
