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


def quintic_coefficients(p0, v0, a0, p1, v1, a1, duration):
    """(c0, ..., c5), each like p0: the quintic sum_k c_k tau^k from (p0, v0,
    a0) at 0 to (p1, v1, a1) at `duration` (the lead-in's and the lead-out's,
    and the mission's legs, dcdc.mission.timeline)."""
    T = duration
    c0, c1, c2 = p0, v0, a0 / 2
    d = p1 - (c0 + c1 * T + c2 * T**2)
    dv = v1 - (c1 + 2 * c2 * T)
    da = a1 - 2 * c2
    c3 = (10 * d - 4 * dv * T + da * T**2 / 2) / T**3
    c4 = (-15 * d + 7 * dv * T - da * T**2) / T**4
    c5 = (6 * d - 3 * dv * T + da * T**2 / 2) / T**5
    return c0, c1, c2, c3, c4, c5


def quintic(p0, v0, a0, p1, v1, a1, duration):
    """Per-row quintic from (p0, v0, a0) at 0 to (p1, v1, a1) at duration;
    returns f(tau) -> (position, velocity, acceleration), tau clamped."""
    T = duration
    c0, c1, c2, c3, c4, c5 = quintic_coefficients(p0, v0, a0, p1, v1, a1, duration)

    def at(tau):
        t = min(max(tau, 0.0), T)
        pos = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        vel = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
        acc = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
        return pos, vel, acc

    return at


def lead_in(plan, start_enu: np.ndarray, accel_ms2: float):
    """The lead-in from rest to the plan's start, which begins in motion:
    (duration s, first point (n, 3) ENU m, f(tau) -> (position, velocity,
    acceleration)) reaching each vehicle's start position with its start
    velocity and acceleration, the fastest at `accel_ms2` on average, 1 s at
    least. The bridge flies it; the flight prediction (dcdc.predict) too."""
    n = len(start_enu)
    v_start = plan.derivative([plan.t0], 1)[0][:n]
    a_start = plan.derivative([plan.t0], 2)[0][:n]
    duration = max(1.0, 1.5 * float(np.max(np.linalg.norm(v_start, axis=1))) / accel_ms2)
    first = start_enu - v_start * duration / 2
    zeros = np.zeros_like(first)
    return duration, first, quintic(first, zeros, zeros, start_enu, v_start, a_start, duration)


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
