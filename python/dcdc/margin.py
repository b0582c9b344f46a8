"""The model margin of a vehicle profile: how far real flights exceeded the
bound the profile gives for them (dcdc.predict's bound, flight by flight).

For each vehicle of each real log (dcdc.calibration's resampled PX4 logs),
the setpoints the autopilot received are replayed through the profile as
dcdc.calibration.replay does, but n times at once, each replay with its own
estimator-error stream (replay d of logged vehicle k on stream d V + k - 1,
V the vehicles in the log, so replay 0 is calibration.compare's). Each is
measured as compare measures it (Chebyshev distance between setpoint and
the position as logged, over the OFFBOARD samples where the setpoint moves
faster than ``min_speed``); their maxima give the profile's upper bound of
that quantity (dcdc.confidence, the quantile and confidence of the
prediction). The real log's maximum over the same samples is then set
against it:

    excess = real max / bound - 1,

and the profile's margin is the largest excess over every logged vehicle
of every flight, 0 when the bound held on all of them. dcdc.predict
multiplies its bound by 1 + margin. A flight whose estimator error was
measured from other flights (``held_out``) counts the same way.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import _core
from .calibration import load_px4_log
from .confidence import min_draws, quantile_upper_bound
from .profiles import Profile


def replay_draws(log: dict[str, np.ndarray], vehicle: Profile, streams: Sequence[int],
                 min_speed: float = 1.0, rate_hz: float = 1000.0) -> dict[str, Any]:
    """Replays one logged vehicle's OFFBOARD setpoints through `vehicle`
    once per estimator stream in `streams`, all in one bank. Returns the
    measured samples' count, the real maximum and each replay's maximum
    (max_m (D,)), Chebyshev, m."""
    index = np.flatnonzero(log["offboard"])
    if index.size < 2:
        raise ValueError("the log has no OFFBOARD samples to replay")
    index = np.arange(index[0], index[-1] + 1)
    count = len(streams)
    bank = _core.VehicleBank(count, rate_hz=rate_hz, ground_z=None, **vehicle.bank_kwargs())
    for k, stream in enumerate(streams):
        bank.seed_estimator(k, int(stream))
    bank.set_positions(np.tile(log["position"][index[0]], (count, 1)))
    bank.set_armed(np.ones(count, dtype=bool))
    speed = np.linalg.norm(log["sp_velocity"][index], axis=1)
    measured = np.isfinite(speed) & (speed > min_speed) & log["offboard"][index]
    nan3 = np.full(3, np.nan)
    model_max = np.zeros(count)
    for n, i in enumerate(index):
        sp = [log[key][i] for key in ("sp_position", "sp_velocity", "sp_acceleration")]
        sp = [a if np.all(np.isfinite(a)) else nan3 for a in sp]
        position = sp[0] if np.all(np.isfinite(sp[0])) else log["position"][i]
        bank.set_setpoints(np.tile(position, (count, 1)), np.tile(sp[1], (count, 1)),
                           np.tile(sp[2], (count, 1)), None)
        if measured[n]:
            # What PX4 logs is its estimate: the truth plus the estimator's position error.
            estimate = bank.state()["position"] + bank.position_estimate_errors()
            np.maximum(model_max, np.abs(estimate - log["sp_position"][i]).max(axis=1), out=model_max)
        if n + 1 < index.size:
            bank.step(log["t"][index[n + 1]] - log["t"][i])
    real = np.abs(log["position"][index][measured] - log["sp_position"][index][measured]).max(axis=1)
    return {"samples": int(measured.sum()), "real_max_m": float(real.max()), "max_m": model_max}


def flight_margins(paths: Sequence[str | Path], vehicle: Profile, quantile: float = 0.99,
                   confidence: float = 0.95, draws: int | None = None, held_out: bool = False,
                   min_speed: float = 1.0, pool=None) -> list[dict[str, Any]]:
    """One row per logged vehicle of every log in `paths`: the real maximum,
    the profile's point (replay 0) and its bound over `draws` replays
    (default: the fewest the quantile and confidence need), and the excess
    of the real maximum over the bound. `pool`: a concurrent.futures
    executor the logged vehicles are replayed on (the bank releases the GIL)."""
    n = draws or min_draws(quantile, confidence)
    jobs = []
    for path in paths:
        logs = load_px4_log(path)
        for k in sorted(logs):
            streams = [d * len(logs) + k - 1 for d in range(n)]
            jobs.append((Path(path).stem, k, logs[k], streams))

    def one(job):
        name, k, log, streams = job
        r = replay_draws(log, vehicle, streams, min_speed)
        stat = quantile_upper_bound(r["max_m"], quantile, confidence)
        return {"flight": name, "vehicle": k, "held_out": held_out, "samples": r["samples"],
                "real_max_m": r["real_max_m"], "point_m": float(r["max_m"][0]),
                "median_m": float(np.median(r["max_m"])), "bound_m": stat["bound"], "draws": n,
                "rank": stat["rank"], "excess": r["real_max_m"] / stat["bound"] - 1.0,
                "excess_over_point": r["real_max_m"] / float(r["max_m"][0]) - 1.0}

    return list(pool.map(one, jobs)) if pool is not None else [one(j) for j in jobs]


def model_margin(rows: Sequence[dict[str, Any]]) -> float:
    """The margin: the largest excess of a real maximum over its bound, 0 at least."""
    if not rows:
        raise ValueError("no flights to measure the model margin on")
    return max(0.0, max(r["excess"] for r in rows))
