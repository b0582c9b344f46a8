"""Replaying a real autopilot's log through a vehicle profile.

A PX4 log resampled as in ``reference/px4-sih`` (per vehicle ``k``: ``vk_t_s``,
``vk_pos_*``, ``vk_vel_*``, ``vk_sp_pos_*``, ``vk_sp_vel_*``, ``vk_sp_acc_*``,
``vk_tilt_sp_deg``, ``vk_nav_state``; PX4's LOCAL_NED, metres) is replayed:
the setpoints PX4 received during OFFBOARD are fed, at the log's own rate,
to one vehicle of the profile in :class:`dcdc._core.VehicleBank`, started
where PX4's estimate was when OFFBOARD began. The profile's position is
compared as PX4 logged its own: as the estimate (the truth plus the
estimator model's position error, zero unless EST_POS_* is set). Both flights are then measured
the same way: the Chebyshev distance between setpoint and position at each
sample, over the OFFBOARD samples where the setpoint moves faster than
``min_speed`` (1 m/s), and the tilt of the attitude setpoint.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from .profiles import Profile, profile as make_profile

OFFBOARD = 14  # PX4 nav_state


def _ned_to_enu(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.stack([y, x, -z], axis=-1).astype(float)


def load_px4_log(path: str | Path) -> dict[int, dict[str, np.ndarray]]:
    """Per vehicle number: t (s), position, velocity, sp_position, sp_velocity,
    sp_acceleration (T, 3) in ENU, tilt_sp_deg (T,), offboard (T,) bool."""
    data = np.load(path)
    vehicles: dict[int, dict[str, np.ndarray]] = {}
    k = 1
    while f"v{k}_t_s" in data.files:
        g = lambda name: data[f"v{k}_{name}"]  # noqa: E731
        vehicles[k] = {
            "t": g("t_s").astype(float),
            "position": _ned_to_enu(g("pos_x"), g("pos_y"), g("pos_z")),
            "velocity": _ned_to_enu(g("vel_x"), g("vel_y"), g("vel_z")),
            "sp_position": _ned_to_enu(g("sp_pos_x"), g("sp_pos_y"), g("sp_pos_z")),
            "sp_velocity": _ned_to_enu(g("sp_vel_x"), g("sp_vel_y"), g("sp_vel_z")),
            "sp_acceleration": _ned_to_enu(g("sp_acc_x"), g("sp_acc_y"), g("sp_acc_z")),
            "tilt_sp_deg": g("tilt_sp_deg").astype(float),
            "offboard": g("nav_state") == OFFBOARD,
        }
        k += 1
    if not vehicles:
        raise ValueError(f"{path}: no vehicle arrays (v1_t_s, ...) in this file")
    return vehicles


def replay(log: dict[str, np.ndarray], vehicle: Profile, rate_hz: float = 1000.0,
           stream: int = 0) -> dict[str, np.ndarray]:
    """Flies the OFFBOARD setpoints of one logged vehicle on `vehicle`;
    returns t, position (T, 3) ENU and tilt_sp_deg over those samples.
    `stream`: the vehicle's estimator-error stream (EST_SEED), so that the
    logged vehicles do not all draw the same noise."""
    index = np.flatnonzero(log["offboard"])
    if index.size < 2:
        raise ValueError("the log has no OFFBOARD samples to replay")
    index = np.arange(index[0], index[-1] + 1)
    t = log["t"][index]
    bank = _core.VehicleBank(1, rate_hz=rate_hz, ground_z=None, **vehicle.bank_kwargs())
    bank.seed_estimator(0, stream)
    bank.set_spawn(0, log["position"][index[0]])
    bank.set_armed(np.array([True]))
    pos = np.empty((index.size, 3))
    tilt = np.empty(index.size)
    nan3 = np.full((1, 3), np.nan)
    for n, i in enumerate(index):
        sp = [log[key][i][None, :] for key in ("sp_position", "sp_velocity", "sp_acceleration")]
        sp = [a if np.all(np.isfinite(a)) else nan3 for a in sp]
        bank.set_setpoints(sp[0] if np.all(np.isfinite(sp[0])) else log["position"][i][None, :],
                           sp[1], sp[2], None)
        state = bank.state()
        # What PX4 logs is its estimate: the truth plus the estimator's position error.
        pos[n] = state["position"][0] + bank.position_estimate_errors()[0]
        tilt[n] = np.degrees(state["tilt_setpoint"][0])
        if n + 1 < index.size:
            bank.step(log["t"][index[n + 1]] - log["t"][i])
    return {"t": t, "index": index, "position": pos, "tilt_sp_deg": tilt}


def _stats(error: np.ndarray, tilt: np.ndarray, tilt_max: float) -> dict[str, float]:
    return {"p50_m": float(np.percentile(error, 50)), "p95_m": float(np.percentile(error, 95)),
            "max_m": float(error.max()), "tilt_p50_deg": float(np.percentile(tilt, 50)),
            "tilt_max_deg": float(tilt.max()),
            "tilt_at_limit": float(np.mean(tilt >= tilt_max - 0.5))}


def compare(path: str | Path, vehicle: Profile | None = None, min_speed: float = 1.0,
            vehicles: list[int] | None = None) -> list[dict[str, Any]]:
    """One row per logged vehicle: the real autopilot's tracking and the
    profile's on the same setpoints (p50/p95/max Chebyshev error in m, tilt
    setpoint p50/max in degrees and the fraction of samples at the tilt
    limit), and the fraction of samples where both are at the limit."""
    vehicle = vehicle or make_profile("px4")
    logs = load_px4_log(path)
    rows = []
    for k in vehicles or sorted(logs):
        log = logs[k]
        sim = replay(log, vehicle, stream=k - 1)
        i = sim["index"]
        speed = np.linalg.norm(log["sp_velocity"][i], axis=1)
        mask = np.isfinite(speed) & (speed > min_speed) & log["offboard"][i]
        sp = log["sp_position"][i][mask]
        real_error = np.abs(log["position"][i][mask] - sp).max(axis=1)
        model_error = np.abs(sim["position"][mask] - sp).max(axis=1)
        limit = vehicle.tilt_max_deg
        real = _stats(real_error, log["tilt_sp_deg"][i][mask], limit)
        model = _stats(model_error, sim["tilt_sp_deg"][mask], limit)
        both = float(np.mean((log["tilt_sp_deg"][i][mask] >= limit - 0.5) ==
                             (sim["tilt_sp_deg"][mask] >= limit - 0.5)))
        rows.append({"vehicle": k, "samples": int(mask.sum()), "real": real, "model": model,
                     "tilt_limit_agreement": both})
    return rows


def estimator_error(paths, window_s: float = 1.0) -> dict[str, float]:
    """The px4 profile's EST_VEL_* measured from PX4 logs: how far PX4's
    velocity estimate disagrees with the rate of its own position estimate,
    b = (p_hat(t + w) - p_hat(t)) / w - mean of v_hat over [t, t + w), over
    every OFFBOARD sample of every vehicle of every log in `paths`.
    EST_VEL_NOISE_XY: the RMS of b over both horizontal axes (m/s);
    EST_VEL_NOISE_Z: its vertical RMS; EST_VEL_TAU: the lag (s) at which
    b's horizontal autocorrelation falls below 1/e, the median over the
    vehicles. (A log holds the estimate only, so the position part, EST_POS_*,
    cannot be measured from it.)"""
    horizontal, vertical, taus = [], [], []
    for path in paths:
        for log in load_px4_log(path).values():
            index = np.flatnonzero(log["offboard"])
            index = np.arange(index[0], index[-1] + 1)
            b, dt = velocity_disagreement(log["t"][index], log["position"][index],
                                          log["velocity"][index], window_s)
            horizontal.append(b[:, :2])
            vertical.append(b[:, 2])
            taus.append(correlation_time(b[:, :2], dt))
    h, z = np.concatenate(horizontal), np.concatenate(vertical)
    return {"EST_VEL_NOISE_XY": float(np.sqrt(np.mean(h * h))), "EST_VEL_NOISE_Z": float(np.sqrt(np.mean(z * z))),
            "EST_VEL_TAU": float(np.median(taus))}


def velocity_disagreement(t: np.ndarray, p: np.ndarray, v: np.ndarray,
                          window_s: float = 1.0) -> tuple[np.ndarray, float]:
    """b = (p(t + w) - p(t)) / w - mean of v over [t, t + w), its mean
    removed, for samples t (T,) of an estimate p, v (T, 3); and the median
    sample step (s). (estimator_error's measure, shared with dcdc.calibrate.)"""
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(window_s / dt)))
    rate = (p[n:] - p[:-n]) / (t[n:] - t[:-n])[:, None]
    total = np.cumsum(np.vstack([np.zeros(3), v]), axis=0)
    b = rate - (total[n:] - total[:-n])[:len(rate)] / n
    return b - b.mean(axis=0), dt


def correlation_time(x: np.ndarray, dt: float) -> float:
    """The lag (s) at which the autocorrelation of x (T, k), pooled over its
    columns, falls below 1/e (half the record when it never does)."""
    var = float(np.mean(x * x))
    lag = next((k for k in range(1, len(x) // 2) if np.mean(x[:-k] * x[k:]) < var / np.e), len(x) // 2)
    return lag * dt
