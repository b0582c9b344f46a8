"""PNG figures of a simulation result (matplotlib, Agg backend).

:func:`write_figures` draws the paper's figures from a
:class:`~dcdc.simulate.SimulationResult` and the plan it flew:

* ``formation.png``       the team at several times over the path (paper Fig. 3)
* ``quad{ID}_x.png``      agent ID's x, actual vs desired (Fig. 4)
* ``quad{ID}_y.png``      its y (Fig. 5)
* ``quad{ID}_thrust.png`` its thrust against m g (Fig. 6)
* ``quad{ID}_rotors.png`` its four rotor speeds against the hover speed (Fig. 7)
* ``weights.png``         every alpha and beta over time against its bounds
* ``min_distance.png``    the smallest Chebyshev distance between vehicles
                          over time against 2 epsilon (and 2 (delta + epsilon))
* ``tracking_error.png``  every vehicle's per-axis tracking error against delta
"""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from .plan import Plan
from .simulate import SimulationResult


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def write_figures(result: SimulationResult, out_dir: str | FilePath, plan: Plan | None = None,
                  agent: int = 6, formation_times: int = 7, dpi: int = 120) -> list[FilePath]:
    """Write the PNG figures into `out_dir` (created); returns their paths.

    `plan` defaults to the plan embedded in the result; `agent` is the id of
    the vehicle of the per-vehicle figures (the paper's quadcopter 6).
    """
    if result.t.size == 0:
        raise ValueError("the result has no recorded samples (record_rate_hz <= 0): nothing to draw")
    plan = plan or result.plan()
    index = result.index_of(agent)
    out = FilePath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plt = _pyplot()
    written: list[FilePath] = []

    def save(fig, name: str) -> None:
        path = out / name
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        written.append(path)

    t = result.t
    pos, des = result.position, result.desired_position

    # Formation over the path (Fig. 3).
    fig, ax = plt.subplots(figsize=(7, 6))
    dense = np.linspace(plan.t0, plan.tf, 600)
    path = plan.deformation.path.evaluate(dense, 0)
    ax.plot(path[:, 0], path[:, 1], color="0.7", lw=1, label="path d(t)")
    team = plan.scenario.team
    boundary = [team.agent_ids.index(i) for i in team.boundary_leaders]
    picks = np.unique(np.linspace(0, t.size - 1, formation_times).round().astype(int))
    colors = plt.cm.viridis(np.linspace(0, 1, picks.size))
    for color, k in zip(colors, picks):
        hull = des[k, boundary + boundary[:1], :2]
        ax.plot(hull[:, 0], hull[:, 1], color=color, lw=0.8, alpha=0.7)
        ax.scatter(pos[k, :, 0], pos[k, :, 1], s=9, color=color, label=f"t = {t[k]:.0f} s")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("formation (actual positions; leaders' triangle desired)")
    ax.legend(fontsize=7, loc="center")
    save(fig, "formation.png")

    # Quadcopter `agent`: x and y (Figs. 4-5).
    for axis, name in ((0, "x"), (1, "y")):
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True,
                                          gridspec_kw={"height_ratios": [3, 1]})
        top.plot(t, des[:, index, axis], "k--", lw=1.2, label="desired")
        top.plot(t, pos[:, index, axis], color="C0", lw=1, label="actual")
        top.set_ylabel(f"{name} (m)")
        top.legend(loc="upper right")
        top.set_title(f"quadcopter {agent}: {name}")
        bottom.plot(t, pos[:, index, axis] - des[:, index, axis], color="C3", lw=1)
        bottom.set_ylabel("error (m)")
        bottom.set_xlabel("t (s)")
        save(fig, f"quad{agent}_{name}.png")

    # Thrust (Fig. 6).
    summary = result.summary
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, result.thrust[:, index], lw=1, label="thrust")
    quad_weight = _vehicle(result, "hover_thrust_n")
    if quad_weight:
        ax.axhline(quad_weight, color="0.5", ls=":", label="m g")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("T (N)")
    ax.set_title(f"quadcopter {agent}: thrust ({summary.get('controller', '')})")
    ax.legend(loc="upper right")
    save(fig, f"quad{agent}_thrust.png")

    # Rotor speeds (Fig. 7).
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for r in range(4):
        ax.plot(t, result.rotor_speed[:, index, r], lw=1, label=f"rotor {r + 1}")
    hover = _vehicle(result, "hover_rotor_speed_rad_s")
    if hover:
        ax.axhline(hover, color="0.5", ls=":", label="hover")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("rotor speed (rad/s)")
    ax.set_title(f"quadcopter {agent}: rotor speeds")
    ax.legend(ncol=4, fontsize=8, loc="upper right")
    save(fig, f"quad{agent}_rotors.png")

    # Weights against their bounds, over the span the simulation flew.
    fig = weights_figure(plan, t_end=plan.t0 + (t[-1] - t[0]), samples=min(400, max(t.size, 2)))
    save(fig, "weights.png")

    # Minimum pairwise distance.
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, result.min_distance, lw=1, label="min Chebyshev distance (actual)")
    eps, delta = summary.get("epsilon_m"), summary.get("delta_m")
    if eps is not None:
        ax.axhline(2 * eps, color="C3", ls="--", label=f"2 epsilon = {2 * eps:g} m")
        if delta is not None:
            ax.axhline(2 * (eps + delta), color="C1", ls=":",
                       label=f"2 (delta + epsilon) = {2 * (eps + delta):g} m")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.legend(fontsize=8, loc="upper right")
    save(fig, "min_distance.png")

    # Tracking error of every vehicle.
    fig, ax = plt.subplots(figsize=(7, 3.5))
    err = result.tracking_error()
    ax.set_yscale("log")
    _lines(ax, t, np.maximum(err, 1e-16).T, lw=0.6)
    if delta is not None:
        ax.axhline(delta, color="C3", ls="--", label=f"delta = {delta:g} m")
        ax.legend(fontsize=8, loc="upper right")
    settle = summary.get("settle_s")
    if settle is not None:
        ax.axvline(t[0] + settle, color="0.5", ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max-axis error (m)")
    ax.set_title("tracking error, every vehicle")
    save(fig, "tracking_error.png")
    return written


def _lines(ax, x: np.ndarray, ys: np.ndarray, lw: float, colors=None) -> None:
    """Draw each row of `ys` (K, T) against `x` (T,) as one collection: what
    K calls of ax.plot draw (in the colour cycle unless `colors`), at a
    fraction of the cost when K is in the thousands. NaN leaves a gap."""
    from matplotlib.collections import LineCollection

    if ys.size == 0:
        return
    if colors is None:
        colors = [f"C{k % 10}" for k in range(ys.shape[0])]
    segments = np.stack(np.broadcast_arrays(x[None, :], ys), axis=-1)
    ax.add_collection(LineCollection(segments, colors=colors, linewidths=lw))
    finite = ys[np.isfinite(ys)]
    if finite.size:
        ax.update_datalim([(float(np.min(x)), float(finite.min())),
                           (float(np.max(x)), float(finite.max()))])
    ax.autoscale_view()


def weights_figure(plan: Plan, t_end: float | None = None, samples: int = 400,
                   max_followers: int = 200):
    """A matplotlib figure of every alpha and beta of `plan` over
    [t0, t_end] (default: the whole plan) against its bounds (dotted); of at
    most `max_followers` followers, evenly picked, in a larger team."""
    plt = _pyplot()
    team = plan.scenario.team
    t_end = plan.tf if t_end is None else min(float(t_end), plan.tf)
    fig, (a_ax, b_ax) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    times = np.linspace(plan.t0, t_end, max(int(samples), 2))
    alphas = np.array([plan.alphas(float(s)) for s in times])
    for j, leader in enumerate(team.boundary_leaders):
        a_ax.plot(times, alphas[:, j], lw=1, label=f"alpha {leader}")
    for bound in (team.alpha_min, team.alpha_max):
        a_ax.axhline(bound, color="k", ls=":", lw=0.8)
    a_ax.set_ylabel("alpha")
    a_ax.legend(fontsize=7, ncol=3, loc="upper right")
    a_ax.set_title("weights over time (dotted: bounds)")
    betas = [plan.betas(float(s)) for s in times]
    bounds_seen = set()
    followers = list(enumerate(team.followers))
    if len(followers) > max_followers:
        picks = np.unique(np.linspace(0, len(followers) - 1, max_followers).round().astype(int))
        b_ax.set_title(f"{picks.size} of {len(followers)} followers", fontsize=9)
        followers = [followers[k] for k in picks]
    curves, colors = [], []
    for f, follower in followers:
        lo, hi = team.beta_bounds(follower)
        values = np.array([b[f] for b in betas])
        curves += list(values.T)
        colors += [plt.cm.tab20(f % 20)] * values.shape[1]
        for bound in (lo, hi):
            if bound not in bounds_seen:
                bounds_seen.add(bound)
                b_ax.axhline(bound, color="k", ls=":", lw=0.8)
    _lines(b_ax, times, np.array(curves).reshape(-1, times.size), lw=0.7, colors=colors)
    b_ax.set_ylabel("beta")
    b_ax.set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def _vehicle(result: SimulationResult, key: str) -> float | None:
    return result.summary.get("vehicle", {}).get(key)
