"""The tracking error a flight will have, predicted before it, and the
retiming that brings it under delta.

The prediction flies the plan as the bridge will (docs/mavlink.md): every
vehicle of the scenario's profile (dcdc.profiles) in a
:class:`dcdc._core.VehicleBank`, at rest at the lead-in's first point, then
the bridge's lead-in to the plan's start, then the plan itself, commanded by
position / velocity / acceleration setpoints at the bridge's rate (50 Hz),
held between them. The tracking error is the bridge's: the largest per-axis
distance between position and desired position, over every vehicle and
setpoint tick of the plan after its first ``skip_s`` seconds
(dcdc.mavlink.tracking).

:func:`retime_factor` searches the smallest retiming factor K (the plan
flown K times slower, dcdc.retime) whose prediction is within delta
(dcdc.retime.smallest_factor: K doubles until it is, then bisects to
``resolution``).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from . import _core
from .mavlink import tracking
from .plan import Plan
from .profiles import Profile
from .retime import retime, smallest_factor

SETTLE_S = 3.0   # hover before the lead-in (the autopilots' integrators settle)
CHUNK = 500      # setpoint ticks evaluated at once
STALL_GAIN = 0.05  # retime_factor stops when two doublings take less than this off the error


def predict_flight(plan: Plan, vehicle: Profile | None = None, setpoint_hz: float = 50.0,
                   physics_hz: float = 500.0, skip_s: float = 5.0, lead_accel_ms2: float = 2.0,
                   progress: Callable[[float, float], Any] | None = None) -> dict[str, Any]:
    """Fly `plan` on `vehicle` (default: its scenario's profile) as the
    bridge will; returns the predicted tracking error and where it peaks."""
    vehicle = vehicle or plan.scenario.profile()
    ids = np.array(plan.agent_ids)
    n = ids.size
    started = time.monotonic()
    bank = _core.VehicleBank(n, rate_hz=physics_hz, ground_z=None, **vehicle.bank_kwargs())
    start = plan.positions([plan.t0])[0]
    lead_s, first, lead = tracking.lead_in(plan, start, lead_accel_ms2)
    bank.set_positions(first)
    bank.set_armed(np.ones(n, dtype=bool))
    dt = 1.0 / setpoint_hz
    zeros = np.zeros((n, 3))
    bank.set_setpoints(first, zeros, zeros, np.zeros(n))
    bank.step(SETTLE_S)
    for k in range(int(math.ceil(lead_s / dt))):
        p, v, a = lead(k * dt)
        bank.set_setpoints(p, v, a, np.zeros(n))
        bank.step(dt)
    # The plan, at the setpoint rate; the first tick is at t0 where the lead-in ends.
    ticks = np.minimum(plan.t0 + np.arange(int(math.floor((plan.tf - plan.t0) / dt + 1e-9)) + 1) * dt,
                       plan.tf)
    count_from = plan.t0 + min(skip_s, 0.5 * (plan.tf - plan.t0))
    agent_max = np.zeros(n)
    worst, worst_time, worst_agent = 0.0, plan.t0, 0
    tilt_max = 0.0
    limited = 0
    for c in range(0, ticks.size, CHUNK):
        t = ticks[c:c + CHUNK]
        pos, vel, acc = plan.positions(t), plan.derivative(t, 1), plan.derivative(t, 2)
        for j, tj in enumerate(t):
            state = bank.state()
            if tj >= count_from - 1e-9:
                err = np.abs(state["position"] - pos[j]).max(axis=1)
                np.maximum(agent_max, err, out=agent_max)
                i = int(np.argmax(err))
                if not err[i] <= worst:  # NaN counts as worst
                    worst, worst_time, worst_agent = float(err[i]), float(tj), i
                tilt = state["tilt_setpoint"]
                tilt_max = max(tilt_max, float(tilt.max()))
                limited += int(np.count_nonzero(tilt >= math.radians(vehicle.tilt_max_deg) - 1e-6))
            bank.set_setpoints(pos[j], vel[j], acc[j], np.zeros(n))
            bank.step(dt)
        if progress is not None:
            progress(float(t[-1]), plan.tf)
    counted = int(np.count_nonzero(ticks >= count_from - 1e-9))
    return {"profile": vehicle.name, "controller": vehicle.controller,
            "max_tracking_error_m": worst, "max_tracking_error_agent": int(ids[worst_agent]),
            "max_tracking_error_time_s": worst_time, "skip_s": skip_s,
            "agent_max_tracking_error_m": {int(i): float(e) for i, e in zip(ids, agent_max)},
            "max_tilt_setpoint_deg": math.degrees(tilt_max),
            "tilt_limited_fraction": limited / max(1, counted * n),
            "duration_s": plan.tf - plan.t0, "time_scale": plan.time_scale,
            "setpoint_hz": setpoint_hz, "physics_hz": physics_hz,
            "seconds": time.monotonic() - started}


def retime_factor(plan: Plan, delta_m: float | None = None, vehicle: Profile | None = None,
                  max_factor: float = 64.0, resolution: float = 0.02,
                  echo: Callable[[str], Any] | None = None, **predict_options) -> dict[str, Any]:
    """The smallest factor K (to `resolution`, relative) whose retimed plan's
    predicted tracking error is within delta (default: the scenario's).
    Returns {"factor", "predicted_m", "tries": [(K, predicted m), ...]};
    factor None when even `max_factor` is not enough."""
    delta = plan.scenario.delta_m if delta_m is None else delta_m
    vehicle = vehicle or plan.scenario.profile()
    tries: list[tuple[float, float]] = []
    errors: dict[float, float] = {}

    def within(k: float) -> bool:
        e = predict_flight(retime(plan, k) if k != 1.0 else plan, vehicle, **predict_options)
        errors[k] = e["max_tracking_error_m"]
        tries.append((k, errors[k]))
        if echo:
            echo(f"  x{k:.3g} ({(plan.tf - plan.t0) * k:.1f} s): predicted {errors[k]:.3f} m")
        return errors[k] <= delta

    def not_falling() -> bool:
        # Slowing down no longer helps: the last two doublings took less than
        # STALL_GAIN off the error (its floor is not the speed: e.g. the
        # estimator's wander, or a delta below what the vehicle holds hovering).
        return len(tries) >= 3 and tries[-1][1] > (1.0 - STALL_GAIN) * tries[-3][1]

    factor = smallest_factor(within, max_factor, resolution, give_up=not_falling)
    floor = None
    if factor is None and tries[-1][0] * 2.0 <= max_factor:
        floor = min(e for _, e in tries)
    return {"factor": factor, "predicted_m": None if factor is None else errors[factor], "tries": tries,
            "max_factor": max_factor, "floor_m": floor}


def no_factor_reason(search: dict[str, Any], delta_m: float) -> str:
    """Why retime_factor found no factor, in words."""
    if search.get("floor_m") is not None:
        k, e = search["tries"][-1]
        return (f"slowing down does not bring it under delta {delta_m:g} m: x{k:g} predicts "
                f"{e:.3f} m, and the least of any factor tried is {search['floor_m']:.3f} m")
    return f"even x{search.get('max_factor', 64.0):g} is not enough"
