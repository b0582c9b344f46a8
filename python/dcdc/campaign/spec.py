"""What a campaign flies: its disturbances and seed, and one run of it
(the draws from its seed, the simulation, the record). See dcdc.campaign."""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from .. import profiles as _profiles
from ..plan import Plan

# The default wind of a campaign (--wind): a gentle breeze, 3 m/s from a
# heading drawn per run, with 1.5 m/s gusts.
DEFAULT_WIND_MEAN_MPS = 3.0
DEFAULT_WIND_GUST_MPS = 1.5
# The setpoint stream when --loss is given without --setpoint-rate: the rate
# dcdc fly and dcdc-mavlink stream at.
DEFAULT_LINK_RATE_HZ = 50.0
# The simulator's wind drag on a drag-free body (WindOptions::drag_n_s_per_m).
PAPER_WIND_DRAG_N_S_PER_M = 0.1
# What a run does when a vehicle first leaves delta (--on-breach): the
# bridge's certified stop, or nothing (the plan flown on). The stop begins
# DETECTION_S after the breach: one 30 Hz telemetry sample and a 50 Hz tick,
# the bridge's monitor's latency.
BREACH_POLICIES = ("stop", "continue")
DETECTION_S = 0.05


class CampaignError(ValueError):
    """Bad campaign input or an output folder that cannot be used; the
    message names the option or file and the value."""


# ---------------------------------------------------------------- the spec

@dataclass(frozen=True)
class Disturbances:
    """What every run of a campaign is flown in (defaults: the default wind
    only). Per run, drawn from its seed: the wind's heading, the gusts'
    phases per vehicle, the sensor noise, which vehicles lose a rotor (which
    rotor, when) and which setpoint updates are lost.

    wind_mean_mps: horizontal mean wind speed, m/s, from a heading uniform
      in [0, 360) degrees per run (the same for the whole team).
    wind_gust_mps: gust amplitude, m/s: the simulator's sinusoidal gusts of
      period gust_period_s (s) with random phases per vehicle.
    wind_drag_n_s_per_m: the simulator's wind drag term, N s/m. None: 0 for
      a body with its own drag (px4, ardupilot: the wind acts through that
      drag, not counted twice), 0.1 for a drag-free body (paper), where it
      is the only way the wind acts and also drags the vehicle's own motion.
    noise_position_std_m: std of the white Gaussian noise on each measured
      position axis at every physics step, m.
    motor_lag_s: first-order motor time constant, s (None: the profile's).
    rotor_failure_probability: per vehicle and run, the probability that
      one of its rotors (uniform 1..4) drops to rotor_failure_efficiency of
      its thrust at a time uniform over the plan.
    loss_probability: per vehicle and setpoint update, the probability that
      the update is lost (the vehicle holds the last one it received).
    link_rate_hz: setpoint updates per second, Hz. None: the plan on board
      (0) when loss_probability is 0, else 50 Hz, dcdc-mavlink's rate.
    """

    wind_mean_mps: float = DEFAULT_WIND_MEAN_MPS
    wind_gust_mps: float = DEFAULT_WIND_GUST_MPS
    gust_period_s: float = 4.0
    wind_drag_n_s_per_m: float | None = None
    noise_position_std_m: float = 0.0
    motor_lag_s: float | None = None
    rotor_failure_probability: float = 0.0
    rotor_failure_efficiency: float = 0.0
    loss_probability: float = 0.0
    link_rate_hz: float | None = None

    def check(self) -> None:
        """Raise CampaignError naming the command-line option and the value
        of anything out of range."""
        def need(ok: bool, option: str, value: Any, expected: str) -> None:
            if not ok:
                raise CampaignError(f"{option} {value!r}: {expected}")

        def finite(v: Any) -> bool:
            return isinstance(v, (int, float)) and math.isfinite(v)

        need(finite(self.wind_mean_mps) and self.wind_mean_mps >= 0, "--wind", self.wind_mean_mps,
             "the mean wind speed must be >= 0 m/s")
        need(finite(self.wind_gust_mps) and self.wind_gust_mps >= 0, "--wind", self.wind_gust_mps,
             "the gust amplitude must be >= 0 m/s")
        need(finite(self.gust_period_s) and self.gust_period_s > 0, "gust_period_s", self.gust_period_s,
             "must be > 0 s")
        need(self.wind_drag_n_s_per_m is None or (finite(self.wind_drag_n_s_per_m)
                                                  and self.wind_drag_n_s_per_m >= 0),
             "wind_drag_n_s_per_m", self.wind_drag_n_s_per_m, "must be >= 0 N s/m")
        need(finite(self.noise_position_std_m) and self.noise_position_std_m >= 0, "--noise",
             self.noise_position_std_m, "must be >= 0 m")
        need(self.motor_lag_s is None or (finite(self.motor_lag_s) and 0 <= self.motor_lag_s <= 1),
             "--motor-lag", self.motor_lag_s, "must be in [0, 1] s")
        need(finite(self.rotor_failure_probability) and 0 <= self.rotor_failure_probability <= 1,
             "--rotor-failure", self.rotor_failure_probability, "the probability must be in [0, 1]")
        need(finite(self.rotor_failure_efficiency) and 0 <= self.rotor_failure_efficiency < 1,
             "--rotor-failure", self.rotor_failure_efficiency,
             "the failed rotor's efficiency must be in [0, 1)")
        need(finite(self.loss_probability) and 0 <= self.loss_probability < 1, "--loss",
             self.loss_probability, "must be in [0, 1)")
        need(self.link_rate_hz is None or (finite(self.link_rate_hz) and 0 <= self.link_rate_hz <= 1000),
             "--setpoint-rate", self.link_rate_hz, "must be in [0, 1000] Hz")
        need(not (self.loss_probability > 0 and self.link_rate_hz == 0), "--setpoint-rate",
             self.link_rate_hz, f"--loss {self.loss_probability:g} needs a setpoint stream (a rate > 0)")


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign flies, apart from the plan and the number of runs.

    seed: the campaign's seed (>= 0); run k draws from (seed, k).
    profile: vehicle profile name (None: the plan scenario's [vehicle]).
    rate_hz: physics and control rate, Hz. settle_s: seconds from t0 before
      the tracking error counts (the simulator's default; the distance
      counts from t0).
    on_breach: "stop" (default, as the bridge): when a vehicle first leaves
      delta, the whole team flies the certified stop from DETECTION_S
      later (the plan on the stop's clock, to rest on its paths, lasting
      stop_duration_s: None, the stop certificate's T for this plan and
      profile, dcdc.mission.stop.stop_duration); "continue": on as planned.
    """

    disturbances: Disturbances = field(default_factory=Disturbances)
    seed: int = 0
    profile: str | None = None
    rate_hz: float = 1000.0
    settle_s: float = 5.0
    on_breach: str = "stop"
    stop_duration_s: float | None = None

    def check(self) -> None:
        self.disturbances.check()
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2 ** 63):
            raise CampaignError(f"--seed {self.seed!r}: must be an integer in [0, 2^63)")
        if self.profile is not None and self.profile not in _profiles.NAMES:
            raise CampaignError(f"--profile {self.profile!r}: must be one of {', '.join(_profiles.NAMES)}")
        if not (math.isfinite(self.rate_hz) and 10 <= self.rate_hz <= 1e6):
            raise CampaignError(f"rate_hz {self.rate_hz!r}: must be in [10, 1e6] Hz")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise CampaignError(f"--settle {self.settle_s!r}: must be >= 0 s")
        if self.on_breach not in BREACH_POLICIES:
            raise CampaignError(f"--on-breach {self.on_breach!r}: must be one of {', '.join(BREACH_POLICIES)}")
        if self.stop_duration_s is not None and not (math.isfinite(self.stop_duration_s)
                                                     and self.stop_duration_s > 0):
            raise CampaignError(f"stop_duration_s {self.stop_duration_s!r}: must be > 0 s")

    def resolved(self, plan: Plan) -> "CampaignSpec":
        """The spec with every None default replaced by its value for this plan."""
        vehicle = flown_profile(plan, self.profile)
        d = self.disturbances
        drag = d.wind_drag_n_s_per_m
        if drag is None:
            drag = 0.0 if has_body_drag(vehicle.quad) else PAPER_WIND_DRAG_N_S_PER_M
        rate = d.link_rate_hz
        if rate is None:
            rate = DEFAULT_LINK_RATE_HZ if d.loss_probability > 0 else 0.0
        lag = d.motor_lag_s if d.motor_lag_s is not None else float(vehicle.quad.motor_time_constant_s)
        stop = self.stop_duration_s
        if stop is None and self.on_breach == "stop":
            stop = plan_stop_duration(plan, vehicle)
        return replace(self, profile=vehicle.name, stop_duration_s=stop,
                       disturbances=replace(d, wind_drag_n_s_per_m=float(drag), link_rate_hz=float(rate),
                                            motor_lag_s=float(lag)))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> "CampaignSpec":
        data = dict(data)
        return CampaignSpec(disturbances=Disturbances(**data.pop("disturbances")), **data)


def plan_stop_duration(plan: Plan, vehicle: _profiles.Profile) -> float:
    """The certified stop's duration T (s) for `plan` on `vehicle`: the stop
    certificate's, over the plan's mission from homes under its start (the
    plan's own motion decides it; dcdc.mission.stop.stop_duration)."""
    from ..mission.build import mission_from_homes
    from ..mission.stop import stop_duration

    return float(stop_duration(mission_from_homes(plan, np.zeros((0, 3))), vehicle))


def has_body_drag(quad) -> bool:
    """Whether a QuadParams body has translational drag of its own."""
    return bool(np.any(np.asarray(quad.drag_linear)) or np.any(np.asarray(quad.drag_quadratic)))


def flown_profile(plan: Plan, name: str | None) -> _profiles.Profile:
    """The profile a campaign flies: the scenario's [vehicle] (with its
    overrides) when `name` is None or names it, else the named profile."""
    scenario_profile = plan.scenario.profile()
    if name is None or name == scenario_profile.name:
        return scenario_profile
    return _profiles.profile(name)


def plan_digest(plan: Plan) -> str:
    """sha256 of the plan's scenario (TOML) and parameters: which plan a campaign flew."""
    h = hashlib.sha256(plan.scenario.to_toml().encode("utf-8"))
    h.update(np.ascontiguousarray(plan.params, dtype=np.float64).tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------- one run

def run_seeds(seed: int, run: int) -> tuple[int, np.random.Generator]:
    """Run `run`'s simulator seed (noise, gust phases, lost setpoints; a
    uint64) and the generator of its campaign draws (wind heading, rotor
    failures), both from (seed, run) alone."""
    simulator, draws = np.random.SeedSequence(seed, spawn_key=(run,)).spawn(2)
    return int(simulator.generate_state(1, np.uint64)[0]), np.random.default_rng(draws)


def draw_run(plan: Plan, spec: CampaignSpec, run: int) -> dict[str, Any]:
    """The disturbances of run `run` (spec resolved): the keyword arguments
    of :func:`dcdc.simulate` under ``"simulate"`` and what was drawn, JSON-able,
    under ``"drawn"``."""
    d = spec.disturbances
    sim_seed, rng = run_seeds(spec.seed, run)
    ids = plan.agent_ids
    heading = float(rng.uniform(0.0, 2.0 * math.pi))
    # Always draw every array, so a run's draws do not depend on P.
    fails = rng.random(len(ids)) < d.rotor_failure_probability
    rotors = rng.integers(1, 5, len(ids))
    times = rng.uniform(plan.t0, plan.tf, len(ids))
    failures = [(ids[i], int(rotors[i]), float(times[i]), d.rotor_failure_efficiency)
                for i in np.flatnonzero(fails)]
    wind_mean = [d.wind_mean_mps * math.cos(heading), d.wind_mean_mps * math.sin(heading), 0.0]
    vehicle = flown_profile(plan, spec.profile)
    quad = vehicle.quad
    quad.motor_time_constant_s = d.motor_lag_s
    kwargs = {
        "profile": vehicle, "quad": quad, "rate_hz": spec.rate_hz, "settle_s": spec.settle_s,
        "wind": {"mean_mps": wind_mean, "gust_mps": d.wind_gust_mps, "gust_period_s": d.gust_period_s,
                 "drag_n_s_per_m": d.wind_drag_n_s_per_m},
        "noise": {"position_std_m": d.noise_position_std_m, "seed": sim_seed},
        "rotor_failures": failures,
        "link": {"rate_hz": d.link_rate_hz, "loss_probability": d.loss_probability},
    }
    drawn = {"wind_heading_deg": math.degrees(heading), "wind_mean_mps": wind_mean,
             "rotor_failures": [{"agent": a, "rotor": r, "time_s": t, "efficiency": e}
                                for a, r, t, e in failures]}
    return {"seed": sim_seed, "simulate": kwargs, "drawn": drawn}


def obstacle_clearance(plan: Plan, summary: dict[str, Any]) -> float | None:
    """The run's smallest clearance between a vehicle's box and an active
    obstacle (m; the simulator's ``min_obstacle_clearance_m``,
    dcdc.obstacles.flown_clearance), or None when the scenario has none;
    the aggregates (``min_obstacle_clearance_m``, ``p_obstacle_hit``)
    reduce it wherever it is not None."""
    value = summary.get("min_obstacle_clearance_m")
    return None if value is None else float(value)


def _finite_or_none(value: Any) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


OBSTACLE_RECORD_HZ = 50.0


def run_record(plan: Plan, spec: CampaignSpec, run: int, record_rate_hz: float = 0.0):
    """Fly run `run` of the campaign (spec resolved); returns (record, result).
    The record is what runs.jsonl keeps (see docs/guide.md); result the
    :class:`dcdc.SimulationResult` (recorded at `record_rate_hz`)."""
    from ..simulate import simulate

    drawn = draw_run(plan, spec, run)
    if plan.scenario.obstacles or plan.scenario.geofence is not None:
        # The obstacle clearance is measured on recorded positions
        # (dcdc.obstacles.flown_clearance): at least 50 Hz, 0.2 m apart at 10 m/s.
        record_rate_hz = max(record_rate_hz, OBSTACLE_RECORD_HZ)
    result = simulate(plan, record_rate_hz=record_rate_hz, **drawn["simulate"])
    s = result.summary
    breach = s["first_delta_exceeded_time_s"]
    failures = drawn["drawn"]["rotor_failures"]
    first = None
    candidates = []
    if breach is not None:
        candidates.append(("delta", breach, [s["first_delta_exceeded_agent"]]))
    if s["first_separation_broken_time_s"] is not None:
        candidates.append(("separation", s["first_separation_broken_time_s"], s["first_separation_broken_pair"]))
    if candidates:
        kind, t, agents = min(candidates, key=lambda c: c[1])
        first = {"kind": kind, "time_s": t, "agents": agents,
                 "after_rotor_failure": any(f["agent"] in agents and f["time_s"] <= t for f in failures)}
    contingency = None
    if breach is not None and spec.on_breach == "stop":
        # The run as the bridge flies it: the same run (its draws, so the
        # same flight up to the stop), on the stop's clock from the breach.
        T = float(spec.stop_duration_s)
        t_s = breach + DETECTION_S
        contingency = {"breach_time_s": breach, "agent": s["first_delta_exceeded_agent"],
                       "stop_from_s": round(t_s, 6), "stop_duration_s": T,
                       "at_rest_s": round(t_s + T, 6), "within_plan": t_s + 0.5 * T <= plan.tf}
        if contingency["within_plan"]:
            result = simulate(plan, record_rate_hz=record_rate_hz, stop=(t_s, T), **drawn["simulate"])
            s = result.summary
        contingency["separation_held"] = bool(s["distance_above_2epsilon"]) if contingency["within_plan"] \
            else None
    record = {
        "run": run, "seed": drawn["seed"], "drawn": drawn["drawn"],
        "max_tracking_error_m": _finite_or_none(s["max_tracking_error_m"]),
        "max_tracking_error_agent": s["max_tracking_error_agent"],
        "max_tracking_error_time_s": s["max_tracking_error_time_s"],
        "agent_max_tracking_error_m": [_finite_or_none(float(f"{v:.6g}"))
                                       for v in result.agent_max_tracking_error_m],
        "min_distance_m": s["min_actual_distance_m"],
        "min_distance_pair": s["min_distance_pair"],
        "min_distance_time_s": s["min_distance_time_s"],
        "min_obstacle_clearance_m": obstacle_clearance(plan, s),
        "delta_exceeded": breach is not None or not s["tracking_within_delta"],
        "separation_broken": not s["distance_above_2epsilon"],
        "first_failure": first,
        "contingency": contingency,
        "saturated": s["saturated"], "saturated_vehicles": s["saturated_vehicles"],
        "near_singular_steps": s["near_singular_steps"], "non_finite_steps": s["non_finite_steps"],
        "max_tilt_deg": s["max_tilt_deg"],
        "setpoint_updates": s["setpoint_updates"], "setpoint_updates_lost": s["setpoint_updates_lost"],
        "seconds": s["seconds"], "worker_pid": os.getpid(),
    }
    return record, result


# What differs between two computations of the same run: not part of its result.
VOLATILE_KEYS = ("seconds", "worker_pid")

