"""Each log's setpoints flown again on a profile, and the two trackings
compared (dcdc.calibration.replay flies them: the setpoints at the log's
own rate, from where the autopilot's estimate was when it took them).

Tracking error, as the issue and dcdc.calibration measure it: the Chebyshev
distance between setpoint and position (the autopilot's estimate in the log;
the profile's estimate, truth plus its estimator error, in the replay) at
each controlled sample whose setpoint moves faster than ``min_speed``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..calibration import replay as fly
from ..profiles import Profile
from .log import FlightLog


def _stats(error: np.ndarray) -> dict[str, float]:
    return {"p50_m": float(np.percentile(error, 50)), "p95_m": float(np.percentile(error, 95)),
            "max_m": float(error.max())}


def compare(log: FlightLog, vehicle: Profile, min_speed: float = 1.0, stream: int = 0,
            baseline: Profile | None = None) -> dict[str, Any]:
    """One row of the replay table: the log's and the profile's p50 / p95 /
    max tracking error over the same samples, and profile / log per
    statistic; with `baseline`, also the uncalibrated profile's."""
    row: dict[str, Any] = {"log": log.path, "samples": 0, "real": None, "model": None, "ratio": None}
    index = np.flatnonzero(log.controlled)
    if index.size < 2:
        row["note"] = "no controlled samples (OFFBOARD / GUIDED) to replay"
        return row
    sim = fly(log.replay_input(), vehicle, stream=stream)
    i = sim["index"]
    speed = np.linalg.norm(log.sp_velocity[i], axis=1)
    sp = log.sp_position[i]
    mask = (np.isfinite(speed) & (speed > min_speed) & log.controlled[i]
            & np.all(np.isfinite(sp), axis=1) & np.all(np.isfinite(log.position[i]), axis=1))
    row["samples"] = int(mask.sum())
    if row["samples"] == 0:
        row["note"] = f"no controlled samples with the setpoint faster than {min_speed:g} m/s"
        return row
    real = _stats(np.abs(log.position[i][mask] - sp[mask]).max(axis=1))
    model = _stats(np.abs(sim["position"][mask] - sp[mask]).max(axis=1))
    row.update(real=real, model=model,
               ratio={k: (model[k] / real[k] if real[k] > 0 else None) for k in real},
               speed_max_mps=float(speed[mask].max()))
    if baseline is not None:
        base = fly(log.replay_input(), baseline, stream=stream)
        before = _stats(np.abs(base["position"][mask] - sp[mask]).max(axis=1))
        row["baseline"] = before
        row["baseline_ratio"] = {k: (before[k] / real[k] if real[k] > 0 else None) for k in real}
    return row


def table_lines(rows: list[dict[str, Any]], names: dict[str, str] | None = None) -> list[str]:
    """The replay table as text: per log, the log's and the profile's
    p50 / p95 / max (m) and the ratio profile / log."""
    names = names or {}
    has_base = any(r.get("baseline") for r in rows)
    head = (f"{'log':<24} {'use':<8} {'n':>6}  {'log p50/p95/max m':>20}  {'profile p50/p95/max m':>22}"
            f"  {'ratio p50/p95/max':>18}" + ("  default profile max (ratio)" if has_base else ""))
    lines = [head]
    for r in rows:
        name = names.get(r["log"], r["log"])
        use = r.get("use", "")
        if r["real"] is None:
            lines.append(f"{name:<24} {use:<8} {r['samples']:>6}  {r.get('note', '')}")
            continue
        fmt = lambda s: f"{s['p50_m']:.2f} / {s['p95_m']:.2f} / {s['max_m']:.2f}"  # noqa: E731
        ratio = " / ".join("-" if r["ratio"][k] is None else f"{r['ratio'][k]:.2f}"
                           for k in ("p50_m", "p95_m", "max_m"))
        line = f"{name:<24} {use:<8} {r['samples']:>6}  {fmt(r['real']):>20}  {fmt(r['model']):>22}  {ratio:>18}"
        if r.get("baseline"):
            b, br = r["baseline"], r["baseline_ratio"]["max_m"]
            line += f"  {b['max_m']:.2f} ({'-' if br is None else f'{br:.2f}'})"
        lines.append(line)
    return lines
