"""A MAVLink flight log in the report: its "plan" phase on the plan's clock,
its figures beside the simulation's, and its row of the figures' table."""

from __future__ import annotations

import math
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..plan import Plan, read_npz


class Flight:
    """The "plan" phase of a flight log, on the plan's clock."""

    def __init__(self, path: FilePath, plan: Plan):
        fields = read_npz(path, "flight log", ("t", "actual_enu", "desired_enu", "agent_ids"))
        t = np.asarray(fields["t"], dtype=float)
        rows = np.ones(t.size, dtype=bool)
        if "phase" in fields and "phases" in fields:
            names = [str(p) for p in fields["phases"]]
            if "plan" in names:
                rows = np.asarray(fields["phase"]) == names.index("plan")
        t_plan_start = float(fields["t_plan_start"]) if "t_plan_start" in fields else math.nan
        if not math.isfinite(t_plan_start):  # not recorded: the first row of the plan phase
            t_plan_start = float(t[rows][0]) if rows.any() else 0.0
        self.t = t[rows] - t_plan_start + plan.t0
        self.actual = np.asarray(fields["actual_enu"], dtype=float)[rows]
        self.desired = np.asarray(fields["desired_enu"], dtype=float)[rows]
        self.agent_ids = np.asarray(fields["agent_ids"]).astype(int)
        # actual_enu holds, at each setpoint tick, the latest telemetry received, so it lags by
        # up to a telemetry period. The bridge also logs each vehicle's time-stamped telemetry
        # (telemetry_ID: (S, 4) bridge time s, x, y, z ENU m); when every vehicle has it, the
        # actual positions are those samples interpolated at the ticks, as the bridge's own
        # tracking summary measures them (NaN outside a vehicle's samples).
        self.source = "per-tick log (actual_enu)"
        self.max_sample_error = None  # the bridge's definition, when the log has the telemetry
        keys = [f"telemetry_{i}" for i in self.agent_ids]
        if self.t.size and all(k in fields and np.asarray(fields[k]).ndim == 2 and len(fields[k]) >= 2
                               for k in keys):
            self.actual = _interpolated(fields, keys, t[rows], np.full_like(self.actual, np.nan))
            self.source = "time-stamped telemetry interpolated at the setpoint ticks"
            if math.isfinite(t_plan_start) and "t_plan_start" in fields:
                self.max_sample_error = _bridge_max_error(fields, keys, plan, t_plan_start, t[rows])

    def index_of(self, agent_id: int) -> int:
        hits = np.flatnonzero(self.agent_ids == agent_id)
        if hits.size == 0:
            raise ValueError(f"agent {agent_id} is not in the flight log")
        return int(hits[0])

    def tracking_error(self) -> np.ndarray:
        """(T, N) per-axis maximum |actual - desired|, m; NaN where telemetry was missing."""
        return np.abs(self.actual - self.desired).max(axis=2)


def _interpolated(fields, keys: list[str], ticks: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """Each vehicle's telemetry samples interpolated at the ticks into actual
    (T, N, 3), left NaN outside that vehicle's samples."""
    for n, key in enumerate(keys):
        tel = np.asarray(fields[key], dtype=float)
        tel = tel[np.argsort(tel[:, 0], kind="stable")]
        inside = (ticks >= tel[0, 0]) & (ticks <= tel[-1, 0])
        for axis in range(3):
            actual[inside, n, axis] = np.interp(ticks[inside], tel[:, 0], tel[:, 1 + axis])
    return actual


def _bridge_max_error(fields, keys: list[str], plan: Plan, t_plan_start: float,
                      ticks: np.ndarray) -> float:
    """The bridge's own number (dcdc.mavlink.tracking): every sample against
    the plan at that sample's time, after the plan's first skip_s."""
    from ..mavlink import tracking

    end = float(fields["t_plan_end"]) if "t_plan_end" in fields else float(ticks[-1])
    skip = float(fields["skip_s"]) if "skip_s" in fields else 5.0
    lo, hi = tracking.window(plan, t_plan_start, end if math.isfinite(end) else
                             float(ticks[-1]), skip)
    grid, desired = tracking.desired_grid(plan, len(keys))
    worst = 0.0
    for n, key in enumerate(keys):
        _, err = tracking.sample_errors(np.asarray(fields[key], dtype=float), n,
                                        t_plan_start, plan.t0, grid, desired, lo, hi)
        if len(err):
            worst = max(worst, float(err.max()))
    return worst


def flight_info(flight: Flight, delta: float) -> dict[str, Any] | None:
    """The flight's table beside the simulation's (None for an empty plan phase)."""
    if not flight.t.size:
        return None
    err = flight.tracking_error()
    worst = float(np.nanmax(err)) if np.isfinite(err).any() else math.nan
    if flight.max_sample_error is not None:  # the summary's definition
        worst = flight.max_sample_error
    return {"samples (plan phase)": int(flight.t.size),
            "plan time span_s": [round(float(flight.t[0]), 3), round(float(flight.t[-1]), 3)],
            "max_tracking_error_m": worst,
            "missing samples (vehicle x time)": int((~np.isfinite(err)).sum()),
            "actual positions from": flight.source,
            "tracking_within_delta": bool(worst <= delta) if math.isfinite(worst) else None}


def flight_figures(flight: Flight, out_dir: FilePath, agent: int, epsilon_m: float | None,
                   delta_m: float | None, dpi: int = 120) -> dict[str, FilePath]:
    """Flight counterparts of the simulation's figures: flight_x.png,
    flight_y.png (agent's actual vs desired), flight_tracking_error.png,
    flight_min_distance.png. Returns {name: path}."""
    from ..figures import _pyplot

    plt = _pyplot()
    out: dict[str, FilePath] = {}

    def save(fig, name: str) -> None:
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        out[name] = path

    if flight.t.size == 0:
        return out
    index = flight.index_of(agent)
    for axis, name in ((0, "x"), (1, "y")):
        save(_axis_figure(plt, flight, agent, index, axis, name), f"flight_{name}.png")
    save(_tracking_figure(plt, flight, delta_m), "flight_tracking_error.png")
    if flight.actual.shape[1] >= 2:
        save(_distance_figure(plt, flight, epsilon_m), "flight_min_distance.png")
    return out


def _axis_figure(plt, flight: Flight, agent: int, index: int, axis: int, name: str):
    t = flight.t
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1]})
    top.plot(t, flight.desired[:, index, axis], "k--", lw=1.2, label="desired")
    top.plot(t, flight.actual[:, index, axis], color="C0", lw=1, label="actual (flight)")
    top.set_ylabel(f"{name} (m)")
    top.legend(loc="upper right")
    top.set_title(f"quadcopter {agent}: {name} (MAVLink flight)")
    bottom.plot(t, flight.actual[:, index, axis] - flight.desired[:, index, axis], color="C3", lw=1)
    bottom.set_ylabel("error (m)")
    bottom.set_xlabel("plan time t (s)")
    return fig


def _tracking_figure(plt, flight: Flight, delta_m: float | None):
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(flight.t, np.fmax(flight.tracking_error(), 1e-16), lw=0.6)
    if delta_m is not None:
        ax.axhline(delta_m, color="C3", ls="--", label=f"delta = {delta_m:g} m")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("plan time t (s)")
    ax.set_ylabel("max-axis error (m)")
    ax.set_title("tracking error, every vehicle (MAVLink flight)")
    return fig


def _distance_figure(plt, flight: Flight, epsilon_m: float | None):
    from scipy.spatial import cKDTree

    t = flight.t
    rows = np.unique(np.linspace(0, t.size - 1, min(t.size, 400)).round().astype(int))
    dmin = []
    for p in flight.actual[rows]:
        p = p[np.all(np.isfinite(p), axis=1)]  # vehicles whose telemetry is missing
        dmin.append(float(cKDTree(p).query(p, k=2, p=np.inf)[0][:, 1].min()) if len(p) >= 2
                    else math.nan)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t[rows], dmin, lw=1, label="min Chebyshev distance (actual, flight)")
    if epsilon_m is not None:
        ax.axhline(2 * epsilon_m, color="C3", ls="--", label=f"2 epsilon = {2 * epsilon_m:g} m")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("plan time t (s)")
    ax.set_ylabel("distance (m)")
    ax.legend(fontsize=8, loc="upper right")
    return fig
