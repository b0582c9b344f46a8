"""The flight's tracking error: one definition, used by the bridge's summary,
its live view and the report (docs/mavlink.md, "Tracking error").

A vehicle's tracking error at one of its telemetry samples is the largest
per-axis distance (Chebyshev, metres, ENU) between the position it
reported and the plan's desired position *at that sample's own time*: its
stamp on the vehicle's clock, mapped to the mission clock
(:mod:`dcdc.mavlink.clock`), less the plan's start. Desired positions are
the plan's, linearly interpolated from a ``GRID_S`` grid (at most 1e-4 m off
at the paper plan's accelerations). Only samples of the plan phase after its
first ``skip_s`` count (the vehicles settle from the lead-in).
"""

from __future__ import annotations

import numpy as np

GRID_S = 0.01  # s between the plan positions the desired positions are interpolated from


def window(plan, t_plan_start: float, t_plan_end: float, skip_s: float) -> tuple[float, float]:
    """Mission-clock interval whose samples count: the plan phase after its
    first skip_s (at most half the plan)."""
    return t_plan_start + min(skip_s, 0.5 * (plan.tf - plan.t0)), t_plan_end


def desired_grid(plan, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(grid (G,) plan seconds, desired (G, n, 3) ENU m) for the first n agents."""
    grid = np.arange(plan.t0, plan.tf + GRID_S, GRID_S)
    return grid, plan.positions(np.minimum(grid, plan.tf))[:, :n]


def sample_errors(samples: np.ndarray, index: int, t_plan_start: float, plan_t0: float,
                  grid: np.ndarray, desired: np.ndarray, lo: float, hi: float):
    """One vehicle's samples ((S, 4): mission s, x, y, z) inside [lo, hi]:
    returns (plan times (K,), per-axis |actual - desired| (K, 3))."""
    inside = (samples[:, 0] >= lo) & (samples[:, 0] <= hi)
    tp = plan_t0 + samples[inside, 0] - t_plan_start
    d = np.column_stack([np.interp(tp, grid, desired[:, index, k]) for k in range(3)])
    return tp, np.abs(samples[inside, 1:4] - d)
