"""The obstacles' and geofence's figure: each vehicle's clearance over time,
desired and simulated, against the margins the certificate needs."""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from ..plan import Plan


def clearance_figure(plan: Plan, result, figures_dir: FilePath, delta: float, epsilon: float) -> FilePath:
    """obstacle_clearance.png: each agent's distance to the nearest active
    obstacle (and its depth in the geofence) over time, desired and, where a
    simulation was recorded, actual, against the margins."""
    from ..figures import _pyplot
    from ..obstacles import plan_clearance

    plt = _pyplot()
    times = np.linspace(plan.t0, plan.tf, 1201)
    nearest, depth = plan_clearance(plan, times)
    panels = [(name, v) for name, v in (("obstacles", nearest), ("geofence", depth)) if v is not None]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 3.2 * len(panels)), squeeze=False)
    for ax, (name, values) in zip(axes[:, 0], panels):
        shown = np.where(np.isfinite(values), values, np.nan)
        ax.plot(times, shown, color="#7a8aa0", lw=0.5, alpha=0.5)
        worst = int(np.nanargmin(np.nanmin(shown, axis=0))) if np.isfinite(shown).any() else 0
        ax.plot(times, shown[:, worst], color="#ff9500", lw=1.5,
                label=f"desired, agent {plan.agent_ids[worst]} (nearest)")
        ax.axhline(delta + epsilon, color="#d62728", ls="--", lw=1, label=f"delta + epsilon = {delta + epsilon:g} m")
        if result is not None and result.t.size:
            actual = plan_clearance_actual(plan, result)
            if actual[name] is not None:
                ax.plot(result.t, actual[name][:, worst], color="#1f77b4", lw=1,
                        label=f"simulated, agent {plan.agent_ids[worst]}")
                ax.axhline(epsilon, color="#1f77b4", ls=":", lw=1, label=f"epsilon = {epsilon:g} m")
        top = np.nanpercentile(shown, 20) if np.isfinite(shown).any() else 10.0
        ax.set_ylim(min(0.0, np.nanmin(shown) if np.isfinite(shown).any() else 0.0) - 0.5,
                    max(4.0 * (delta + epsilon), min(top, 30.0)))
        ax.set_ylabel("distance to nearest obstacle (m)" if name == "obstacles" else "depth inside geofence (m)")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    path = figures_dir / "obstacle_clearance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plan_clearance_actual(plan: Plan, result) -> dict[str, np.ndarray | None]:
    """The simulated vehicles' distance to the nearest active obstacle and
    depth in the geofence (T, N), from the recorded positions."""
    s = plan.scenario
    out: dict[str, np.ndarray | None] = {"obstacles": None, "geofence": None}
    if s.obstacles:
        nearest = np.full(result.position.shape[:2], np.inf)
        for o in s.obstacles:
            active = o.active_at(result.t)
            nearest[active] = np.minimum(nearest[active], o.distance(result.position[active]))
        out["obstacles"] = np.where(np.isfinite(nearest), nearest, np.nan)
    if s.geofence is not None:
        out["geofence"] = s.geofence.depth(result.position)
    return out
