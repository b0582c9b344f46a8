"""The stages of the main job, in the order of ``dcdc.run.STAGES``. Each is
a function of the run's context (dcdc.run.context.RunContext): it reads the
earlier stages' outputs from the context, writes its file into the folder,
prints its own lines, adds its figures to the summary and returns its output
(kept as ``ctx.results[its name]``)."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path as FilePath
from typing import Any, Callable

import numpy as np

from ..bounds import PlanNotCertified, alpha_min, bounds_verdict_line, progress_printer
from ..plan import Plan, fit_plan, load_plan
from . import flight
from .context import RunContext, stage, write_json

# Independent-alpha alpha_min takes a dozen certificates; above this team
# size the run reports the uniform one only (docs/safety.md).
INDEPENDENT_BOUNDS_MAX_AGENTS = 64
# Recorded simulation samples (agents x samples) at most: a 1,000-agent run
# records at 25 Hz, a 10,000-agent one at 2.5 Hz (the metrics are taken at
# every step either way), so simulation.npz stays near 1 GB at most.
SIM_RECORD_SAMPLES = 1_500_000
# The predict stage (a screen) flies every agent of a team up to this size,
# above it only the most demanding ones; the mission stage's bound flies all.
SCREEN_ALL_AGENTS = 2000


@stage(lambda ctx: f"team '{ctx.scenario.name}'")
def validate(ctx: RunContext) -> None:
    """scenario.toml: the scenario as it runs; the team's warnings."""
    scenario, team = ctx.scenario, ctx.scenario.team
    (ctx.out / "scenario.toml").write_text(scenario.to_toml(), encoding="utf-8")
    for warning in team.warnings:
        ctx.echo(f"  warning: {warning}")
    ctx.echo(f"  {team.size} agents in {team.num_layers} layers; delta {scenario.delta_m:g} m, "
             f"epsilon {scenario.epsilon_m:g} m: required distance {scenario.required_m:g} m")


@stage("bounds certificate and alpha_min")
def bounds(ctx: RunContext) -> dict[str, Any]:
    """bounds.json: the team's bounds certificate over every admissible
    weight and alpha_min, uniform (and independent for small teams), within
    the budget. Interrupted, it writes its partial answer and stops the run
    (KeyboardInterrupt)."""
    team = ctx.scenario.team
    record, interrupted = _alpha_min_record(ctx)
    write_json(ctx.out / "bounds.json", record)
    cert = record["certificate"]
    ctx.echo(f"  every admissible weight (uniform alpha in [{team.alpha_min:g}, {team.alpha_max:g}]): "
             + bounds_verdict_line(cert))
    found = record["alpha_min"]["alpha_min"]
    ctx.echo(f"  alpha_min = {'none' if found is None else f'{found:.4f}'} uniform"
             + (f", {record['alpha_min_independent']['alpha_min'] or float('nan'):.4f} independent"
                if "alpha_min_independent" in record else "")
             + f" (scenario: {team.alpha_min:g})")
    if interrupted:
        ctx.echo(f"  interrupted: the partial answer is in {ctx.out / 'bounds.json'}")
        raise KeyboardInterrupt
    ctx.summary.update(bounds_safe=cert["safe"], alpha_min=found)
    return record


def _alpha_min_record(ctx: RunContext) -> tuple[dict[str, Any], bool]:
    """bounds.json's record, and whether Ctrl-C stopped it."""
    started = time.monotonic()
    budget_s = ctx.options.bounds_budget_s
    printer = progress_printer(ctx.echo)
    a_min = alpha_min(ctx.scenario, "uniform", budget_s=budget_s, progress=printer)
    cert = a_min["team_certificate"]
    record = {"certificate": cert, "alpha_min": a_min}
    interrupted = cert["stopped"] == "interrupted"
    left = budget_s - (time.monotonic() - started)
    if ctx.scenario.team.size <= INDEPENDENT_BOUNDS_MAX_AGENTS and not interrupted and left > 0:
        independent = alpha_min(ctx.scenario, "independent", budget_s=left, progress=printer)
        record["independent"] = independent["team_certificate"]
        record["alpha_min_independent"] = independent
        interrupted = independent["certificate"]["stopped"] == "interrupted"
    return record, interrupted


@stage(lambda ctx: f"fit the weights (start {ctx.options.start}, certify {ctx.options.certify_policy})")
def plan(ctx: RunContext) -> Plan:
    """plan.npz: the fitted weights (kept when the fit's certification
    fails: the certify stage says so)."""
    options = ctx.options
    try:
        fitted = fit_plan(ctx.scenario, start=options.start, seed=options.seed,
                          progress=options.fit_progress, certify=options.certify_policy)
    except PlanNotCertified as error:
        ctx.echo(f"  {error}")
        fitted = error.plan
    fitted.save(ctx.out / "plan.npz")
    r = fitted.report
    ctx.echo(f"  {r['termination']} after {r['iterations']} iterations in {r['seconds']:.2f} s; "
             f"paper loss {r['paper_loss']:.2e} m^2; "
             f"{r.get('certification', {}).get('action', 'not certified during the fit')}")
    return fitted


@stage("plan certificate over continuous time")
def certify(ctx: RunContext) -> dict[str, Any]:
    """certificate.json: the plan's clearance over continuous time, between
    the pairs and from the obstacles and the geofence."""
    from ..obstacles import certificate_lines

    cert = ctx.plan.certify()
    write_json(ctx.out / "certificate.json", cert)
    ctx.echo(f"  {_verdict_word(cert)}: clearance >= "
             f"{cert['clearance_lower_bound_m']:.4f} m over all t (required {cert['required_m']:g} m), "
             f"closest pair {cert['worst_pair']} at t = {cert['worst_time_s']:.2f} s")
    for line in certificate_lines(cert, ctx.scenario.obstacles, ctx.scenario.geofence is not None):
        ctx.echo(line)
    ctx.summary.update(certified=bool(cert["safe"]), clearance_lower_bound_m=cert["clearance_lower_bound_m"],
                       worst_pair=cert["worst_pair"])
    return cert


@stage(lambda ctx: f"the flight's tracking error on the '{ctx.vehicle.name}' profile, as a bound")
def predict(ctx: RunContext) -> dict[str, Any]:
    """prediction.json: the tracking error the flight will have on the
    scenario's vehicle profile over the plan's own part of the flight (its
    lead-in, the plan, its lead-out), as an upper confidence bound over
    many flights with the profile's model margin (dcdc.predict.predict_bound);
    above delta, the smallest retiming factor whose bound is under, applied
    with ``--retime auto``. The bound here screens (BoundOptions.screen: the
    90% bound of the p90 at most, 22 flights): the mission stage flies the
    whole watched mission with the full bound, which decides."""
    from ..predict import bound_words, predict_bound

    delta_m, vehicle = ctx.scenario.delta_m, ctx.vehicle
    flight = _screened(ctx)
    with _draws_pool(ctx) as pool:
        bound = predict_bound(ctx.plan, vehicle, _screen_options(ctx), pool, within_m=delta_m,
                              progress=ctx.options.sim_progress, draws_done=_draws_printer(ctx), **flight)
        record: dict[str, Any] = {"prediction": bound["point"], "bound": _bound_json(bound),
                                  "suggested_factor": 1.0, "applied_factor": 1.0}
        point = bound["point"]
        ctx.echo(f"  on the '{vehicle.name}' profile the tracking error over {bound['watched']} will be "
                 f"{'at least ' if not bound['complete'] else ''}{bound['predicted_m']:.3f} m: "
                 f"{bound_words(bound)} (delta {delta_m:g} m; a screening bound: the mission's, "
                 f"in full, decides)")
        ctx.echo(f"  point estimate {bound['point_m']:.3f} m (the profile's own seeds; tilt setpoint up to "
                 f"{point['max_tilt_setpoint_deg']:.1f} deg, at the limit "
                 f"{100 * point['tilt_limited_fraction']:.0f}% of the time)"
                 + (f"; margin: {bound['margin_source']}" if bound["margin"] is not None
                    else f"; no model margin: {bound['margin_source']}"))
        if bound["random"]:
            ctx.echo(f"  drawn: {'; '.join(bound['random'])}; not drawn: {'; '.join(bound['not_drawn'])}")
        if not (bound["complete"] and bound["predicted_m"] <= delta_m):
            ctx.echo(f"  above delta {delta_m:g} m: searching the smallest retiming factor")
            _search_retiming(ctx, record, pool, bound, flight)
    write_json(ctx.out / "prediction.json", record)
    bound, cert = record["bound"], ctx.certificate
    ctx.summary.update(**_bound_summary(bound, delta_m),
                       retime_suggested=record["suggested_factor"],
                       retime_applied=record["applied_factor"], duration_s=ctx.plan.tf - ctx.plan.t0,
                       retime_none_reason=record.get("no_factor"),
                       certified=bool(cert["safe"]), clearance_lower_bound_m=cert["clearance_lower_bound_m"],
                       obstacle_clearance_lower_bound_m=cert["obstacle_clearance_lower_bound_m"],
                       geofence_clearance_lower_bound_m=cert["geofence_clearance_lower_bound_m"])
    return record


def _bound_summary(bound: dict[str, Any], delta_m: float) -> dict[str, Any]:
    """A prediction's keys in summary.json (the predict stage's, then the mission stage's)."""
    return dict(delta_predicted_m=bound["predicted_m"], predicted_m=bound["predicted_m"],
                predicted_point_m=bound["point_m"], predicted_complete=bound["complete"],
                prediction_draws=bound["draws"], prediction_draws_planned=bound["draws_planned"],
                prediction_quantile=bound["quantile"], prediction_confidence=bound["confidence"],
                prediction_margin=bound["margin"],
                predicted_within_delta=bool(bound["complete"] and bound["predicted_m"] <= delta_m))


def _bound_json(bound: dict[str, Any]) -> dict[str, Any]:
    """predict_bound's record for prediction.json (its point flight is the "prediction" beside it)."""
    return {k: v for k, v in bound.items() if k != "point"}


class _draws_pool:
    """Where the prediction's draws fly: on Dask with ``--scheduler``
    (dcdc.campaign's cluster client, closed after the stage), else on this
    machine's cores (dcdc.predict.LocalPool)."""

    def __init__(self, ctx: RunContext):
        self.ctx, self.cluster = ctx, None

    def __enter__(self):
        from ..predict import DaskPool, LocalPool

        options = self.ctx.options
        workers = options.prediction.workers if options.prediction is not None else None
        if not options.scheduler:
            return LocalPool(workers)
        from ..campaign.cluster import _Cluster

        self.cluster = _Cluster(options.scheduler, workers)
        return DaskPool(self.cluster.client, f"Dask at {self.cluster.label}")

    def __exit__(self, *exc) -> None:
        if self.cluster is not None:
            self.cluster.close()


def _draws_printer(ctx: RunContext, every_s: float = 10.0):
    """draws_done(done, total) printing a line at most every `every_s` seconds."""
    started = last = time.monotonic()

    def report(done: int, total: int) -> None:
        nonlocal last
        now = time.monotonic()
        if now - last >= every_s or done == total:
            last = now
            ctx.echo(f"  {done} / {total} flights ({now - started:.0f} s)")

    return report


def _screened(ctx: RunContext) -> dict[str, Any]:
    """The predict stage's flight options: for a team above
    SCREEN_ALL_AGENTS, only its most demanding agents fly
    (dcdc.predict.demanding_agents); the mission stage's bound flies all."""
    from ..predict import DEMANDING_PER_MEASURE, demanding_agents

    n = ctx.scenario.team.size
    if n <= SCREEN_ALL_AGENTS:
        return {}
    agents = demanding_agents(ctx.plan)
    ctx.echo(f"  screening on {agents.size} of {n} agents: the {DEMANDING_PER_MEASURE} with the highest peak "
             f"speed, acceleration and jerk each (the mission stage's bound flies all {n})")
    return {"agents": agents.tolist()}


def _screen_options(ctx: RunContext) -> Any:
    """The predict stage's bound options: the run's, screening (BoundOptions.screen)."""
    from ..predict import BoundOptions

    return (ctx.options.prediction or BoundOptions()).screen()


def _search_retiming(ctx: RunContext, record: dict[str, Any], pool: Any, first: dict[str, Any],
                     flight: dict[str, Any]) -> None:
    """The smallest retiming factor whose bound is within delta, into
    `record`; applied with ``--retime auto``, proposed otherwise."""
    from ..predict import no_factor_reason, retime_factor

    delta_m, vehicle = ctx.scenario.delta_m, ctx.vehicle
    search = retime_factor(ctx.plan, vehicle=vehicle, echo=ctx.echo, options=_screen_options(ctx),
                           pool=pool, known={1.0: first}, progress=ctx.options.sim_progress, **flight)
    records = search.pop("records")
    record["search"] = search
    factor = search["factor"]
    record["suggested_factor"] = factor
    if factor is None:
        record["no_factor"] = no_factor_reason(search, delta_m)
        ctx.echo(f"  on the '{vehicle.name}' profile {record['no_factor']}")
        return
    ctx.echo(f"  on the '{vehicle.name}' profile this plan needs {factor:g}x its duration "
             f"({(ctx.plan.tf - ctx.plan.t0) * factor:.1f} s) for delta = {delta_m:g} m")
    if ctx.options.retime_policy == "auto":
        _apply_retiming(ctx, record, factor, records[factor])
    else:
        ctx.echo(f"  not flying it: `dcdc run --retime auto` applies the factor, "
                 f"`dcdc retime PLAN --factor {factor:g}` writes the retimed plan")


def _apply_retiming(ctx: RunContext, record: dict[str, Any], factor: float, bound: dict[str, Any]) -> None:
    """``--retime auto``: the retimed plan becomes the run's plan (the fit's
    is kept as plan-original.npz), certified again; its prediction is the
    search's at that factor (the same plan, flown the same way)."""
    _retime_plan(ctx, factor)
    cert = ctx.certificate
    record.update(prediction=bound["point"], bound=_bound_json(bound), applied_factor=factor)
    ctx.echo(f"  --retime auto: flying x{factor:g} ({ctx.plan.tf - ctx.plan.t0:.1f} s), predicted "
             f"{bound['predicted_m']:.3f} m (point {bound['point_m']:.3f} m); certificate "
             f"{_verdict_word(cert)}, clearance >= "
             f"{cert['clearance_lower_bound_m']:.4f} m (unchanged by retiming)")


def _retime_plan(ctx: RunContext, factor: float) -> None:
    """The fit's plan retimed by `factor` becomes the run's plan (plan.npz;
    the fit's is kept as plan-original.npz), certified again."""
    from ..retime import retime

    original = ctx.results.setdefault("plan_original", ctx.plan)
    original.save(ctx.out / "plan-original.npz")
    retimed = retime(original, factor)
    retimed.save(ctx.out / "plan.npz")
    cert = retimed.certify()
    write_json(ctx.out / "certificate.json", cert)
    ctx.results.update(plan=retimed, certify=cert)


@stage(lambda ctx: f"every vehicle's timeline from its home ({ctx.options.homes}) to its landing")
def mission(ctx: RunContext) -> Any:
    """mission.npz and mission.json: the whole mission of the plan as it
    will fly (take-off, transits, the plan, landing; dcdc.mission) and its
    certificate over every phase."""
    from ..mission import build_mission
    from ..mission.certify import certify_mission
    from ..mission.stop import certify_stops
    from ..mission.words import certificate_lines, stop_lines

    plan, homes = ctx.plan, ctx.options.homes
    if homes == "start":  # where the flight's harness spawns them (dcdc-sitl --spawn)
        homes = plan.positions([plan.t0])[0] * np.array([1.0, 1.0, 0.0])
    seconds = {"build": 0.0, "prediction": 0.0, "certificate": 0.0, "stop certificate": 0.0}

    def timed(part: str, work: Callable[[], Any]) -> Any:
        started = time.monotonic()
        try:
            return work()
        finally:
            seconds[part] += time.monotonic() - started

    built, bound = timed("prediction", lambda: _mission_within_delta(ctx, lambda options: timed(
        "build", lambda: build_mission(ctx.plan, homes, ctx.options.landing, options, certify=False))))
    seconds["prediction"] -= seconds["build"]  # (the builds ran inside it)
    built.certificate = timed("certificate", lambda: certify_mission(built))
    built.stop = timed("stop certificate", lambda: certify_stops(built))
    built.save(ctx.out / "mission.npz")
    cert = built.certificate
    write_json(ctx.out / "mission.json", dict(cert, stop=built.stop))
    for note in built.notes:
        ctx.echo(f"  {note}")
    for line in certificate_lines(cert, built) + stop_lines(built.stop):
        ctx.echo(line)
    _record_mission_prediction(ctx, bound)
    ctx.echo("  mission stage: " + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items()))
    ctx.summary.update(
        mission_seconds={k: round(v, 3) for k, v in seconds.items()},
        mission_stop_certified=bool(built.stop["certified"]),
        mission_stop_duration_s=built.stop["duration_s"],
        mission_stop_seconds=built.stop["seconds"],
        mission_certified=bool(cert["safe"]), mission_duration_s=built.duration_s,
        mission_clearance_lower_bound_m=cert["clearance_lower_bound_m"],
        mission_worst_pair=cert.get("worst_pair"), mission_worst_phase=cert.get("worst_phase"),
        mission_homes=ctx.options.homes, mission_transit_speed_ms=built.options["transit_speed_ms"],
        mission_phases=[{"phase": p["phase"], "t_start_s": p["t_start_s"], "t_end_s": p["t_end_s"],
                         "clearance_lower_bound_m": p["clearance_lower_bound_m"], "safe": p["safe"]}
                        for p in cert["phases"]])
    return built


def _no_show(ctx: RunContext) -> str | None:
    built = ctx.results.get("mission")
    if built is None:
        return "no mission"
    return None if built.certificate["safe"] else "the mission is not certified"


@stage("the mission as a Skybrush show file (show.skyc), certified as written", unless=_no_show)
def show(ctx: RunContext) -> dict[str, Any]:
    """show.skyc and show.json: the certified mission exported for Skybrush
    (``dcdc export mission.npz --format skyc``: cubic Bézier keyframes
    fitted within 0.05 m, the curves as written certified again), written
    only when they certify."""
    from ..jsonsafe import jsonable
    from ..show.export import export_show

    result = export_show(str(ctx.out / "mission.npz"), "skyc", str(ctx.out / "show.skyc"))
    write_json(ctx.out / "show.json", jsonable(result))
    fit, cert = result["fit"], result["certificate"]
    ctx.echo(f"  {result['drones']} drones, {fit['segments']} cubic Bézier segments each; deviation from the "
             f"mission {fit['max_deviation_m']:.4f} m ({fit['worst_drone']}, tolerance {fit['tolerance_m']:g} m)")
    ctx.echo(f"  the curves as written: {_verdict_word(cert)}, clearance >= {cert['clearance_lower_bound_m']:.4f} m "
             f"(required 2 (delta + fit + epsilon) = {cert['required_m']:.4f} m; the mission's "
             f"{result['source_certificate']['clearance_lower_bound_m']:.4f} m)")
    ctx.echo(f"  wrote {ctx.out / 'show.skyc'}" if result["written"] else
             "  nothing written: the exported curves do not certify, or deviate more than the tolerance")
    ctx.summary.update(show_written=bool(result["written"]), show_ok=bool(result["ok"]),
                       show_clearance_lower_bound_m=cert["clearance_lower_bound_m"],
                       show_max_deviation_m=fit["max_deviation_m"])
    return result


TRANSITS = ("transit-in", "transit-out")
STALL_GAIN = 0.05   # slower transits that take less than this off their prediction do not help
SLOWER_TRIES = 6    # --retime auto: slower transits or plan tried at most this many times
PLAN_STEP = 1.03    # --retime auto: the least step of the plan's factor in the mission


def _mission_within_delta(ctx: RunContext, build: Callable[[Any], Any]) -> tuple[Any, dict[str, Any]]:
    """The mission `build(MissionOptions)` makes of the run's plan and its
    prediction over what the bridge will hold to delta (_mission_bound).

    The predict stage retimed the plan on its own part of the flight (the
    lead-in from rest, the plan, the lead-out); the mission adds transits,
    which fly at the profile's speed limits by default (MissionOptions) and
    on a vehicle that lags its setpoints at speed can be above delta, and
    the state they leave the vehicles in at the lead-in, which moves the
    plan's own maximum a little. With ``--retime auto`` the run slows down
    what is above until the mission's prediction is within: the transits
    (their speed and acceleration and the leads' by one factor, from delta
    over their prediction, at most 0.8, while that helps: STALL_GAIN), else
    the plan (its factor by delta over its phase's prediction, at least
    PLAN_STEP), certified again."""
    from ..mission import MissionOptions

    options = MissionOptions()
    built = build(options)
    bound = _mission_bound(ctx, built)
    delta_m = ctx.scenario.delta_m
    tried_transits: list[tuple[float, Any, dict[str, Any]]] = []  # (their prediction, mission, bound)
    for _ in range(SLOWER_TRIES if ctx.options.retime_policy == "auto" else 0):
        if bound["complete"] and bound["predicted_m"] <= delta_m:
            break
        phases = bound["phase_predicted_m"]
        at = ">= " if not bound["complete"] else ""
        transit = max(phases.get(p, 0.0) for p in TRANSITS)
        if transit > delta_m:
            tried_transits.append((transit, built, bound))
            if len(tried_transits) > 1 and transit > (1.0 - STALL_GAIN) * tried_transits[-2][0]:
                # Slower did not help (what is off there is not the speed, e.g. the
                # estimator's wander over a longer leg): the least predicted so far.
                ctx.echo(f"  --retime auto: slower transits do not bring them under delta {delta_m:g} m "
                         f"({transit:.3f} m against {tried_transits[-2][0]:.3f} m before)")
                _, built, bound = min(tried_transits, key=lambda x: x[2]["predicted_m"])
                break
            o = built.options
            factor = min(0.8, 0.9 * delta_m / transit)
            # The lead-in and lead-out too: a vehicle that lags at speed overshoots
            # when a short lead-out stops it, into the transit after it.
            options = replace(options, transit_speed_ms=o["transit_speed_ms"] * factor,
                              accel_ms2=o["accel_ms2"] * factor,
                              lead_accel_ms2=o["lead_accel_ms2"] * factor)
            ctx.echo(f"  --retime auto: the transits are predicted at {at}{transit:.3f} m at "
                     f"{o['transit_speed_ms']:.3g} m/s, {o['accel_ms2']:.3g} m/s^2 (peaks) and leads at "
                     f"{o['lead_accel_ms2']:.3g} m/s^2, above delta {delta_m:g} m: flying them at "
                     f"{options.transit_speed_ms:.3g} m/s, {options.accel_ms2:.3g} m/s^2 and "
                     f"{options.lead_accel_ms2:.3g} m/s^2")
        else:
            record = ctx.results["predict"]
            if record.get("suggested_factor") is None:
                break  # no factor made the plan's own part within: no slower plan will do here either
            worst = max(phases, key=lambda k: phases[k])
            before = record["applied_factor"]
            after = round(before * max(PLAN_STEP, phases[worst] / delta_m), 2)
            ctx.echo(f"  --retime auto: in the mission the {worst} is predicted at {at}{phases[worst]:.3f} m, "
                     f"above delta {delta_m:g} m (the vehicles reach the lead-in from a transit): "
                     f"flying the plan x{after:g} instead of x{before:g}")
            _retime_plan(ctx, after)
            tried_transits.clear()  # missions of the plan before: none of them is this plan's
            record.update(applied_factor=after, suggested_factor=after)
            ctx.summary.update(retime_applied=after, retime_suggested=after,
                               duration_s=ctx.plan.tf - ctx.plan.t0,
                               certified=bool(ctx.certificate["safe"]),
                               clearance_lower_bound_m=ctx.certificate["clearance_lower_bound_m"])
        built = build(options)
        bound = _mission_bound(ctx, built)
    return built, bound


def _mission_bound(ctx: RunContext, built: Any) -> dict[str, Any]:
    """predict_bound over the mission from the end of its take-off to its
    landing (dcdc.predict.watched): its transits and the state they leave
    the vehicles in included."""
    from ..predict import predict_bound, watched

    with _draws_pool(ctx) as pool:
        return predict_bound(ctx.plan, ctx.vehicle, ctx.options.prediction, pool, within_m=ctx.scenario.delta_m,
                             progress=ctx.options.sim_progress, draws_done=_draws_printer(ctx),
                             watch=watched(ctx.plan, built))


def _record_mission_prediction(ctx: RunContext, bound: dict[str, Any]) -> None:
    """The mission's prediction becomes the run's (predicted_m, the decision
    to fly); the plan's own (the predict stage's, which chose the retiming)
    is kept as plan_predicted_m and in prediction.json as plan_bound."""
    delta_m = ctx.scenario.delta_m
    record = ctx.results["predict"]
    record.update(plan_prediction=record["prediction"], plan_bound=record["bound"],
                  prediction=bound["point"], bound=_bound_json(bound))
    write_json(ctx.out / "prediction.json", record)
    within = bool(bound["complete"] and bound["predicted_m"] <= delta_m)
    ctx.echo(f"  predicted over {bound['watched']}: {'at least ' if not bound['complete'] else ''}"
             f"{bound['predicted_m']:.3f} m (point {bound['point_m']:.3f} m), "
             f"{'within' if within else 'ABOVE'} delta {delta_m:g} m; by phase "
             + ", ".join(f"{k} {v:.3f} m" for k, v in bound["phase_predicted_m"].items()))
    summary = ctx.summary
    summary.update(plan_predicted_m=summary["predicted_m"],
                   plan_predicted_within_delta=summary["predicted_within_delta"])
    # (all of the bound's keys: its quantile and confidence are the run's, not the screening ones)
    summary.update(**_bound_summary(bound, delta_m), predicted_watched=bound["watched"],
                   predicted_by_phase_m=bound["phase_predicted_m"])


def _simulate_what(ctx: RunContext) -> str:
    if ctx.vehicle.name == "paper":
        return "every vehicle as a Table I quadcopter under IOFL, 1 kHz RK4"
    return f"every vehicle on the '{ctx.vehicle.name}' profile ({ctx.vehicle.controller}), 1 kHz RK4"


@stage(_simulate_what)
def simulate(ctx: RunContext) -> dict[str, Any]:
    """simulation.npz and simulation.json: every vehicle flown in closed
    loop on the plan, with the tracking error and the distances measured."""
    from ..simulate import simulate as simulate_plan

    scenario, duration = ctx.scenario, ctx.plan.tf - ctx.plan.t0
    rate = min(50.0, max(0.5, SIM_RECORD_SAMPLES / (scenario.team.size * max(duration, 1e-9))))
    result = simulate_plan(ctx.plan, progress=ctx.options.sim_progress, record_rate_hz=rate)
    result.save(ctx.out / "simulation.npz")
    s = result.summary
    write_json(ctx.out / "simulation.json", s)
    ctx.echo(f"  {s['controller']}: max tracking error {s['max_tracking_error_m']:.2e} m "
             f"(delta {scenario.delta_m:g}), min actual distance {s['min_actual_distance_m']:.3f} m (2 epsilon "
             f"{2 * scenario.epsilon_m:g}); {s['vehicle_steps']:,} vehicle-steps in {s['seconds']:.2f} s")
    for line in _clearance_lines(s, "every vehicle's box", with_obstacle=True):
        ctx.echo(line)
    ctx.summary.update(sim_max_tracking_error_m=s["max_tracking_error_m"],
                       sim_min_actual_distance_m=s["min_actual_distance_m"],
                       sim_assumptions_held=bool(s["certificate_held"]),
                       sim_min_obstacle_clearance_m=s.get("min_obstacle_clearance_m"),
                       sim_min_geofence_depth_m=s.get("min_geofence_depth_m"))
    return s


def why_not_flown(ctx: RunContext) -> str | None:
    """Why the run does not fly its plan, or None when it does: it flies a
    certified plan predicted within delta, unless --no-fly."""
    if not ctx.options.fly:
        return "--no-fly"
    if not ctx.certificate["safe"]:
        return "plan not certified"
    summary = ctx.summary
    if summary["predicted_within_delta"]:
        return None
    factor = summary["retime_suggested"]
    above = (f"predicted tracking error (its bound) {'at least ' if not summary.get('predicted_complete', True) else ''}"
             f"{summary['delta_predicted_m']:.3f} m is above delta {ctx.scenario.delta_m:g} m")
    if summary.get("plan_predicted_within_delta"):  # the plan's own part is within: the rest of the mission is not
        phases = summary.get("predicted_by_phase_m") or {}
        worst = max(phases, key=lambda k: phases[k]) if phases else "the mission"
        return (f"{above} over the mission ({worst} {phases.get(worst, math.nan):.3f} m), though its plan, "
                f"lead-in and lead-out are within: slower transits would fly within (--retime auto slows them)")
    return (f"{above}; " + (f"retimed x{factor:g} it would fly within delta (--retime auto)" if factor
                            else summary.get("retime_none_reason") or "no retiming factor helps"))


@stage("dcdc-sitl harness + dcdc-mavlink bridge on loopback UDP", unless=why_not_flown)
def fly(ctx: RunContext) -> dict[str, Any]:
    """flight.npz and flight.json: the plan flown over MAVLink on the
    loopback harness (dcdc.run.flight.fly), with its clearance from the
    obstacles and the geofence measured on the log."""
    out, scenario = ctx.out, ctx.scenario
    try:
        flown_file = out / "mission.npz" if ctx.results.get("mission") is not None else \
            out / "plan.npz"
        flown = flight.fly(flown_file, out / "flight.npz", out / "flight.json", echo=ctx.echo,
                           speed=ctx.options.fly_speed)
    except flight.FlightError as error:
        ctx.echo(f"  flight failed: {error}")
        flown = {"ok": False, "error": str(error)}
    else:
        if (scenario.obstacles or scenario.geofence is not None) and (out / "flight.npz").exists():
            flown.update(_flight_clearance(out / "flight.npz", load_plan(out / "plan.npz"), ctx))
            flown["ok"] = bool(flown.get("ok") and flown.get("obstacles_clear", True)
                               and flown.get("inside_geofence", True))
            write_json(out / "flight.json", flown)
    ctx.summary.update(flight_max_tracking_error_m=flown.get("max_tracking_error_m"),
                       flight_min_distance_m=flown.get("min_distance_m"),
                       flight_min_distance_by_phase_m=flown.get("min_distance_by_phase_m"),
                       flight_breaches=len((flown.get("assurance") or {}).get("breaches", [])),
                       flight_contingency=(flown.get("assurance") or {}).get("contingency"),
                       flight_min_obstacle_clearance_m=flown.get("min_obstacle_clearance_m"),
                       flight_min_geofence_depth_m=flown.get("min_geofence_depth_m"),
                       flight_ok=bool(flown.get("ok")))
    if flown.get("error"):
        ctx.summary["flight_error"] = flown["error"]
    return flown


@stage("report.html and figures")
def report(ctx: RunContext) -> FilePath:
    """report.html and figures/: the run's verdict and what each stage
    found."""
    from ..report import write_report

    _settle_verdict(ctx)
    path = write_report(ctx.out, ctx.summary)
    ctx.echo(f"  wrote {path} and {ctx.out / 'figures'}/*.png")
    return path


def _settle_verdict(ctx: RunContext) -> None:
    """The summary's verdict: ``ok`` when the plan and its mission are
    certified, predicted within delta, its simulation held the assumptions
    and its flight (if it was to fly) flew."""
    summary = ctx.summary
    if "fly" in ctx.skipped:
        summary.update(flight_max_tracking_error_m=None, flight_min_distance_m=None,
                       flight_ok=None, flight_skipped=ctx.skipped["fly"])
    flight_ok = summary["flight_ok"] is not False
    summary["delta_flown_m"] = summary["flight_max_tracking_error_m"]
    summary["ok"] = bool(summary["certified"] and summary["sim_assumptions_held"] and flight_ok
                         and summary.get("mission_certified", True) and summary.get("show_ok", True)
                         and summary["predicted_within_delta"]
                         and (ctx.options.fly is False or ctx.results.get("fly") is not None))
    summary["seconds_per_stage"] = ctx.seconds


def _verdict_word(cert: dict[str, Any]) -> str:
    return "SAFE" if cert["safe"] else "NOT CERTIFIED"


def _flight_clearance(log_path: FilePath, plan: Plan, ctx: RunContext) -> dict[str, Any]:
    """What the flown vehicles kept from the obstacles and the geofence, from
    the flight log's plan phase (dcdc.obstacles.flown_clearance)."""
    from ..obstacles import flown_clearance
    from ..report import Flight

    scenario = ctx.scenario
    flown = Flight(FilePath(log_path), plan)
    out = flown_clearance(scenario.obstacles, scenario.geofence, flown.t, flown.actual, flown.agent_ids,
                          scenario.epsilon_m)
    for line in _clearance_lines(out, "every flown vehicle's box"):
        ctx.echo(line)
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
