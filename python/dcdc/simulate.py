"""Closed-loop simulation of a plan's team (the C++ loop in dcdc/simulate.hpp).

:func:`simulate` flies every agent of a :class:`~dcdc.plan.Plan` as a
Table I quadcopter under IOFL or SE(3) control and returns a
:class:`SimulationResult`: recorded arrays (numpy, ordered by agent id) and a
summary that says whether the plan certificate's assumptions held in closed
loop (per-axis tracking error <= delta after the first ``settle_s`` seconds,
actual Chebyshev distance > 2 epsilon). Units SI, frame ENU; see
docs/simulator.md.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from . import _core
from . import profiles as _profiles
from .plan import Plan, PlanError, load_plan, read_npz
from .scenario import load_scenario_text

RESULT_FORMAT = "dcdc-sim-1"

# Recorded arrays: name -> (shape after T, unit), for docs and the NPZ file.
RECORDED = {
    "position": ("(T, N, 3)", "ENU m, actual"),
    "desired_position": ("(T, N, 3)", "ENU m, from the plan"),
    "velocity": ("(T, N, 3)", "ENU m/s, actual"),
    "desired_velocity": ("(T, N, 3)", "ENU m/s"),
    "quaternion": ("(T, N, 4)", "w x y z, body -> ENU"),
    "euler": ("(T, N, 3)", "roll, pitch, yaw rad (ZYX)"),
    "angular_velocity": ("(T, N, 3)", "body rad/s"),
    "thrust": ("(T, N)", "N, produced by the rotors"),
    "rotor_speed": ("(T, N, 4)", "rad/s, rotors 1..4"),
    "saturated": ("(T, N)", "bool, a rotor command was clipped"),
    "status": ("(T, N)", "uint8, 0 ok, 1 near singular (IOFL fell back to SE(3)), 2 non-finite"),
    "min_distance": ("(T,)", "m, smallest Chebyshev distance between vehicles at t"),
}


@dataclass
class SimulationResult:
    """One closed-loop run.

    ``t`` (T,) s; ``agent_ids`` (N,); every name of :data:`RECORDED` is an
    attribute holding its array (e.g. ``position`` (T, N, 3) ENU m,
    ``thrust`` (T, N) N, ``rotor_speed`` (T, N, 4) rad/s). ``summary`` is a
    JSON-able dict (see :meth:`summary_keys`). ``scenario_toml`` and
    ``params`` are the plan flown, so a saved result is self-contained.
    """

    t: np.ndarray
    agent_ids: np.ndarray
    arrays: dict[str, np.ndarray]
    summary: dict[str, Any]
    scenario_toml: str = ""
    params: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (N,) m: each agent's largest per-axis tracking error after settle_s.
    agent_max_tracking_error_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def index_of(self, agent_id: int) -> int:
        """Array index of agent `agent_id` (ValueError when absent)."""
        hits = np.flatnonzero(self.agent_ids == agent_id)
        if hits.size == 0:
            raise ValueError(f"agent {agent_id} is not in this result "
                             f"(ids {int(self.agent_ids.min())}..{int(self.agent_ids.max())})")
        return int(hits[0])

    def tracking_error(self) -> np.ndarray:
        """(T, N) per-axis maximum |actual - desired|, m, at the recorded times."""
        return np.abs(self.position - self.desired_position).max(axis=2)

    def plan(self) -> Plan:
        """The plan that was flown (from the embedded scenario and parameters)."""
        if not self.scenario_toml:
            raise PlanError("this result does not embed its plan; pass the plan file")
        return Plan(load_scenario_text(self.scenario_toml, "simulation result (embedded scenario)"),
                    self.params)

    def save(self, path: str | FilePath) -> None:
        """Write every array, `agent_ids`, `summary` (JSON text) and the plan to an NPZ file."""
        path = FilePath(path)
        if path.parent and not path.parent.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            np.savez(f, format=RESULT_FORMAT, t=self.t, agent_ids=self.agent_ids,
                     summary=json.dumps(self.summary), scenario=self.scenario_toml,
                     params=self.params, agent_max_tracking_error_m=self.agent_max_tracking_error_m,
                     **self.arrays)

    @staticmethod
    def summary_keys() -> list[str]:
        return list(_SUMMARY_KEYS)


_SUMMARY_KEYS = (
    "controller", "rate_hz", "start", "duration_s", "agents", "completed",
    "max_tracking_error_m", "max_tracking_error_agent", "max_tracking_error_time_s", "settle_s",
    "min_actual_distance_m", "min_distance_pair", "min_distance_time_s",
    "delta_m", "epsilon_m", "tracking_within_delta", "distance_above_2epsilon", "certificate_held",
    "first_delta_exceeded_time_s", "first_delta_exceeded_agent",
    "first_separation_broken_time_s", "first_separation_broken_pair",
    "setpoint_updates", "setpoint_updates_lost",
    "saturated", "saturated_steps", "saturated_vehicles", "near_singular_steps",
    "non_finite_steps", "max_tilt_deg", "max_tilt_setpoint_deg", "tilt_limited_steps",
    "max_rotor_speed_rad_s",
    "steps", "vehicle_steps", "seconds", "vehicle_steps_per_second", "vehicle", "disturbances",
)


def load_result(path: str | FilePath) -> SimulationResult:
    """Read a result written by :meth:`SimulationResult.save` (or ``dcdc simulate``)."""
    path = FilePath(path)
    fields = read_npz(path, "simulation result")
    if str(fields.get("format", "")) != RESULT_FORMAT:
        raise PlanError(f"{path}: not a dcdc simulation result (format "
                        f"{str(fields.get('format', 'missing'))!r}, expected {RESULT_FORMAT!r})")
    arrays = {k: fields[k] for k in RECORDED if k in fields}
    return SimulationResult(t=fields["t"], agent_ids=fields["agent_ids"], arrays=arrays,
                            summary=json.loads(str(fields["summary"])),
                            scenario_toml=str(fields.get("scenario", "")),
                            params=fields.get("params", np.zeros(0)),
                            agent_max_tracking_error_m=fields.get("agent_max_tracking_error_m",
                                                                  np.zeros(0)))


def _agent_index(plan: Plan, agent_id: Any, what: str) -> int:
    ids = plan.agent_ids
    try:
        value = int(agent_id)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: agent id {agent_id!r} is not an integer") from None
    if value not in ids:
        raise ValueError(f"{what}: agent {value} is not in the team (ids {ids[0]}..{ids[-1]})")
    return ids.index(value)


def _set(options: Any, prefix: str, values: Mapping[str, Any] | None, allowed: Iterable[str]) -> None:
    if not values:
        return
    allowed = set(allowed)
    for key, value in values.items():
        if key not in allowed:
            raise ValueError(f"{prefix}: unknown key {key!r} (expected one of {', '.join(sorted(allowed))})")
        setattr(options, f"{prefix}_{key}", value)


def simulate(plan: Plan, controller: str | None = None, rate_hz: float = 1000.0,
             duration_s: float | None = None, record_rate_hz: float = 50.0,
             start: str = "matched", settle_s: float = 5.0,
             delta_m: float | None = None, epsilon_m: float | None = None,
             quad: _core.QuadParams | None = None, iofl_gains: _core.IoflGains | None = None,
             se3_gains: _core.Se3Gains | None = None, yaw_rad: float = 0.0,
             wind: Mapping[str, Any] | None = None, noise: Mapping[str, Any] | None = None,
             rotor_failures: Iterable[tuple] = (), lost_vehicles: Iterable[tuple] = (),
             link: Mapping[str, Any] | None = None, distance_check_every: int = 1,
             progress: Callable[[float, float], Any] | None = None,
             profile: _profiles.Profile | str | None = None,
             stop: tuple[float, float] | None = None) -> SimulationResult:
    """Fly `plan` in closed loop; returns a :class:`SimulationResult`.

    profile: the vehicle profile flown (a :class:`dcdc.profiles.Profile` or
      its name; None: the scenario's [vehicle] table, ``paper`` by default).
      It gives the body (unless `quad` is given) and the controller.
    controller: None (the profile's: "iofl" for paper, "px4", "ardupilot"),
      "iofl" (feedback linearization, needs the plan's snap), "se3"
      (geometric), "px4" or "ardupilot" (the autopilots' cascades,
      position/velocity/acceleration references like a MAVLink setpoint).
    rate_hz: physics and control rate, Hz. record_rate_hz: recorded samples
      per second (<= 0: summary only). Memory: T x N x 33 values of 8 bytes.
    duration_s: simulated seconds from the plan's t0 (None: the whole plan).
    start: "matched" (on the plan, attitude/thrust by differential flatness)
      or "rest" (level, at rest at the formation's start).
    settle_s: the tracking error counts from t0 + settle_s.
    delta_m, epsilon_m: the assumptions to check (default: the scenario's).
    wind: {mean_mps: (3,), gust_mps, gust_period_s, drag_n_s_per_m}.
    noise: {position_std_m, velocity_std_mps, attitude_std_rad,
      rate_std_radps, seed} on what the controllers measure.
    rotor_failures: (agent_id, rotor 1..4, time_s[, efficiency=0]) tuples.
    lost_vehicles: (agent_id, time_s): its rotors stop, it leaves the metrics.
    link: {rate_hz, loss_probability}: the setpoint stream (None or rate 0:
      the plan on board, the reference at every step). At rate_hz each
      vehicle is sent the reference sample of that instant and misses it
      with loss_probability (drawn from the noise seed), holding the last
      one it received; the error is measured against the plan.
    progress(t, t_end): called about once per simulated second; return
      False to stop early (summary["completed"] is then False).
    stop: (t_s, T): the certified stop from plan time t_s (s, the plan's
      clock), lasting T s (dcdc.mission.stop.stop_clock): the reference is the
      plan on the stop's clock from then on, at rest at t_s + T / 2 of plan
      time and standing there; it must come to rest within the plan.
    """
    scenario = plan.scenario
    if profile is None:
        profile = scenario.profile()
    elif isinstance(profile, str):
        profile = _profiles.profile(profile)
    options = _core.SimulationOptions()
    options.controller = controller or profile.controller
    if profile.px4 is not None:
        options.px4 = profile.px4
    if profile.ardupilot is not None:
        options.ardupilot = profile.ardupilot
    options.rate_hz = rate_hz
    options.record_rate_hz = record_rate_hz
    options.duration_s = 0.0 if duration_s is None else float(duration_s)
    if duration_s is not None and not float(duration_s) > 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    options.start = start
    options.settle_s = settle_s
    options.delta_m = scenario.delta_m if delta_m is None else delta_m
    options.epsilon_m = scenario.epsilon_m if epsilon_m is None else epsilon_m
    options.yaw_rad = yaw_rad
    if stop is not None:
        t_s, T = (float(x) for x in stop)
        options.stop_after_s = t_s - plan.t0
        options.stop_duration_s = T
    options.distance_check_every = distance_check_every
    options.quad = quad if quad is not None else profile.quad
    if iofl_gains is not None:
        options.iofl_gains = iofl_gains
    if se3_gains is not None:
        options.se3 = se3_gains
    _set(options, "wind", wind, ("mean_mps", "gust_mps", "gust_period_s", "drag_n_s_per_m"))
    _set(options, "noise", noise, ("position_std_m", "velocity_std_mps", "attitude_std_rad",
                                   "rate_std_radps", "seed"))
    _set(options, "link", link, ("rate_hz", "loss_probability"))
    failures = []
    for item in rotor_failures:
        agent, rotor, time_s, *rest = item
        failures.append((_agent_index(plan, agent, "rotor failure"), int(rotor), float(time_s),
                         float(rest[0]) if rest else 0.0))
    options.rotor_failures = failures
    options.lost_vehicles = [(_agent_index(plan, agent, "lost vehicle"), float(time_s))
                             for agent, time_s in lost_vehicles]
    problem = options.is_valid(len(plan.agent_ids), plan.tf - plan.t0)
    if problem:
        raise ValueError(f"simulation options: {problem}")

    raw = _core.simulate(plan.deformation, plan.params, options, progress)
    ids = np.array(plan.agent_ids)
    arrays = {k: raw[k] for k in RECORDED}
    summary = _summary(raw, options, ids, wind, noise, failures, options.lost_vehicles, link)
    summary["vehicle"]["profile"] = profile.name
    summary["vehicle"]["drag_linear"] = [float(v) for v in options.quad.drag_linear]
    summary["vehicle"]["drag_quadratic"] = [float(v) for v in options.quad.drag_quadratic]
    summary["vehicle"]["tilt_max_deg"] = profile.tilt_max_deg
    if scenario.obstacles or scenario.geofence is not None:
        from .obstacles import flown_clearance

        summary.update(flown_clearance(scenario.obstacles, scenario.geofence, raw["t"], raw["position"],
                                       ids, options.epsilon_m))
        summary["certificate_held"] = bool(summary["certificate_held"] and summary.get("obstacles_clear", True)
                                           and summary.get("inside_geofence", True))
    return SimulationResult(t=raw["t"], agent_ids=ids, arrays=arrays, summary=summary,
                            scenario_toml=scenario.to_toml(), params=plan.params.copy(),
                            agent_max_tracking_error_m=raw["agent_max_tracking_error_m"])


def _summary(raw: dict, options: Any, ids: np.ndarray, wind, noise, failures, losses, link) -> dict:
    def agent(index: int) -> int | None:
        return int(ids[index]) if index >= 0 else None

    def time_or_none(value: float) -> float | None:
        return float(value) if np.isfinite(value) else None

    a, b = raw["min_distance_pair_index"]
    fa, fb = raw["first_separation_broken_pair_index"]
    min_distance = raw["min_actual_distance_m"]
    seconds = raw["seconds"]
    summary = {
        "controller": options.controller,
        "rate_hz": options.rate_hz,
        "start": options.start,
        "duration_s": raw["steps"] / options.rate_hz,
        "agents": int(ids.size),
        "completed": bool(raw["completed"]),
        "max_tracking_error_m": raw["max_tracking_error_m"],
        "max_tracking_error_agent": agent(raw["max_tracking_error_agent_index"]),
        "max_tracking_error_time_s": raw["max_tracking_error_time_s"],
        "settle_s": options.settle_s,
        "min_actual_distance_m": min_distance if np.isfinite(min_distance) else None,
        "min_distance_pair": [agent(a), agent(b)] if a >= 0 else None,
        "min_distance_time_s": raw["min_distance_time_s"],
        "delta_m": options.delta_m,
        "epsilon_m": options.epsilon_m,
        "tracking_within_delta": bool(raw["tracking_within_delta"]),
        "distance_above_2epsilon": bool(raw["distance_above_2epsilon"]),
        "first_delta_exceeded_time_s": time_or_none(raw["first_delta_exceeded_time_s"]),
        "first_delta_exceeded_agent": agent(raw["first_delta_exceeded_agent_index"]),
        "first_separation_broken_time_s": time_or_none(raw["first_separation_broken_time_s"]),
        "first_separation_broken_pair": [agent(fa), agent(fb)] if fa >= 0 else None,
        "setpoint_updates": int(raw["setpoint_updates"]),
        "setpoint_updates_lost": int(raw["setpoint_updates_lost"]),
        "saturated": bool(raw["saturated_steps"] > 0),
        "saturated_steps": int(raw["saturated_steps"]),
        "saturated_vehicles": int(raw["saturated_vehicles"]),
        "near_singular_steps": int(raw["near_singular_steps"]),
        "non_finite_steps": int(raw["non_finite_steps"]),
        "max_tilt_deg": float(np.degrees(raw["max_tilt_rad"])),
        "max_tilt_setpoint_deg": float(np.degrees(raw["max_tilt_setpoint_rad"])),
        "tilt_limited_steps": int(raw["tilt_limited_steps"]),
        "max_rotor_speed_rad_s": raw["max_rotor_speed"],
        "steps": int(raw["steps"]),
        "vehicle_steps": int(raw["vehicle_steps"]),
        "seconds": seconds,
        "vehicle_steps_per_second": raw["vehicle_steps"] / seconds if seconds > 0 else None,
        "vehicle": {
            "layout": options.quad.layout,
            "mass_kg": options.quad.mass_kg,
            "hover_thrust_n": options.quad.hover_thrust,
            "hover_rotor_speed_rad_s": options.quad.hover_rotor_speed,
            "rotor_speed_limit_rad_s": options.quad.rotor_speed_limit,
            "motor_time_constant_s": options.quad.motor_time_constant_s,
        },
        "disturbances": {
            "wind": dict(wind or {}),
            "noise": dict(noise or {}),
            "rotor_failures": [{"agent": int(ids[i]), "rotor": r, "time_s": t, "efficiency": e}
                               for i, r, t, e in failures],
            "lost_vehicles": [{"agent": int(ids[i]), "time_s": t} for i, t in losses],
            "link": dict(link or {}),
        },
    }
    summary["certificate_held"] = summary["tracking_within_delta"] and summary["distance_above_2epsilon"]
    summary["disturbances"]["wind"] = {k: (list(map(float, v)) if np.ndim(v) else v)
                                       for k, v in summary["disturbances"]["wind"].items()}
    return summary


def simulate_file(plan_path: str | FilePath, **kwargs) -> SimulationResult:
    """:func:`simulate` on a plan file."""
    return simulate(load_plan(plan_path), **kwargs)
