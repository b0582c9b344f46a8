"""The aggregates of a campaign's records (exact intervals, quantiles, the
worst runs) and its histograms. See dcdc.campaign."""

from __future__ import annotations

import math
from pathlib import Path as FilePath
from typing import Any, Iterable

import numpy as np

from .spec import _finite_or_none

FIGURES = ("campaign_tracking_error.png", "campaign_min_distance.png", "campaign_agents.png")

CONFIDENCE = 0.95
QUANTILES = (0.0, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99, 1.0)
WORST_RUNS = 5


# ---------------------------------------------------------------- statistics

def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval for a binomial proportion
    after k successes in n trials: [B(a/2; k, n-k+1), B(1-a/2; k+1, n-k)]
    with B the beta quantile and a = 1 - confidence; 0 and 1 at the ends.
    n = 0 gives (0, 1)."""
    from scipy.stats import beta

    if not 0 <= k <= n:
        raise ValueError(f"clopper_pearson: need 0 <= k <= n, got k = {k}, n = {n}")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def describe_first_failure(first: dict[str, Any] | None) -> str:
    """A run's first failure in words: "delta: agent 7 at 12.30 s (after its
    rotor failed)", "separation: agents 3 and 4 at 20.01 s", or "none"."""
    if not first:
        return "none"
    agents = first["agents"]
    who = f"agent {agents[0]}" if len(agents) == 1 else f"agents {agents[0]} and {agents[1]}"
    return (f"{first['kind']}: {who} at {first['time_s']:.2f} s"
            + (" (after its rotor failed)" if first.get("after_rotor_failure") else ""))


def _quantiles(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {}
    with np.errstate(invalid="ignore"):  # inf - inf between two diverged runs: NaN, reported None
        q = np.quantile(values, QUANTILES)
    return {f"{p:g}": _finite_or_none(float(v)) for p, v in zip(QUANTILES, q)}


def _proportion(flags: list[bool]) -> tuple[float | None, list[float], int]:
    k, n = int(sum(flags)), len(flags)
    return (k / n if n else None), list(clopper_pearson(k, n)), k


def aggregate(records: Iterable[dict[str, Any]], delta_m: float, epsilon_m: float) -> dict[str, Any]:
    """The aggregates of a campaign's run records (ordered by run; every
    value a pure function of the records): probabilities with their
    Clopper-Pearson 95% intervals, quantiles and the worst runs."""
    rows = sorted(records, key=lambda r: r["run"])
    n = len(rows)
    tracking = np.array([math.inf if r["max_tracking_error_m"] is None else r["max_tracking_error_m"]
                         for r in rows], dtype=float)
    distance = np.array([math.inf if r["min_distance_m"] is None else r["min_distance_m"] for r in rows],
                        dtype=float)
    out: dict[str, Any] = {"runs": n, "delta_m": delta_m, "epsilon_m": epsilon_m,
                           "two_epsilon_m": 2 * epsilon_m, "confidence": CONFIDENCE}
    for name, flags in (("delta_exceeded", [r["delta_exceeded"] for r in rows]),
                        ("separation_broken", [r["separation_broken"] for r in rows]),
                        ("saturated", [r["saturated"] for r in rows])):
        p, ci, k = _proportion(flags)
        out[f"p_{name}"], out[f"p_{name}_ci"], out[f"{name}_runs"] = p, ci, k
    # The contingencies (CampaignSpec.on_breach "stop"): how often the team
    # flew the certified stop, and, of the stops flown, how often every pair
    # then stayed 2 epsilon apart (over the whole run as flown with it).
    fired = [r["contingency"] for r in rows if r.get("contingency")]
    p, ci, k = _proportion([bool(r.get("contingency")) for r in rows])
    out["p_contingency"], out["p_contingency_ci"], out["contingency_runs"] = p, ci, k
    p, ci, k = _proportion([c["separation_held"] for c in fired if c["separation_held"] is not None])
    out["p_separation_held_after_contingency"], out["p_separation_held_after_contingency_ci"] = p, ci
    out["separation_held_after_contingency_runs"] = k
    out["contingency_too_late_runs"] = sum(1 for c in fired if not c["within_plan"])
    out["max_tracking_error_m"] = {"quantiles": _quantiles(tracking),
                                   "mean": _finite_or_none(float(tracking.mean())) if n else None}
    out["min_distance_m"] = {"quantiles": _quantiles(distance),
                             "mean": _finite_or_none(float(distance.mean())) if n else None}
    clearance = [r.get("min_obstacle_clearance_m") for r in rows]
    if any(c is not None for c in clearance):  # scenarios with obstacles (obstacle_clearance)
        known = [c for c in clearance if c is not None]
        p, ci, k = _proportion([c <= 0 for c in known])
        out["min_obstacle_clearance_m"] = {"quantiles": _quantiles(np.array(known)), "runs": len(known)}
        out["p_obstacle_hit"], out["p_obstacle_hit_ci"], out["obstacle_hit_runs"] = p, ci, k
    else:
        out["min_obstacle_clearance_m"] = None
    # Per agent: how often each left delta (the agents that fail first, most).
    per_agent = np.array([[math.inf if v is None else v for v in r["agent_max_tracking_error_m"]]
                          for r in rows], dtype=float) if n else np.zeros((0, 0))
    exceed = (per_agent > delta_m).sum(axis=0) if n else np.zeros(0)
    out["delta_exceeded_by_agent"] = [int(v) for v in exceed]
    kinds = [(r["first_failure"] or {}).get("kind", "none") for r in rows]
    out["first_failure"] = {
        "delta": kinds.count("delta"), "separation": kinds.count("separation"), "none": kinds.count("none"),
        "after_rotor_failure": sum(1 for r in rows if (r["first_failure"] or {}).get("after_rotor_failure")),
        "median_time_s": (float(np.median([r["first_failure"]["time_s"] for r in rows if r["first_failure"]]))
                          if any(r["first_failure"] for r in rows) else None),
    }
    out["setpoint_updates_lost_fraction"] = (
        sum(r["setpoint_updates_lost"] for r in rows) / max(1, sum(r["setpoint_updates"] for r in rows)))
    out["rotor_failures_injected"] = sum(len(r["drawn"]["rotor_failures"]) for r in rows)

    def brief(r: dict[str, Any]) -> dict[str, Any]:
        return {"run": r["run"], "seed": r["seed"], "max_tracking_error_m": r["max_tracking_error_m"],
                "max_tracking_error_agent": r["max_tracking_error_agent"],
                "max_tracking_error_time_s": r["max_tracking_error_time_s"],
                "min_distance_m": r["min_distance_m"], "min_distance_pair": r["min_distance_pair"],
                "min_distance_time_s": r["min_distance_time_s"], "first_failure": r["first_failure"],
                "drawn": r["drawn"]}

    order_t = np.lexsort((np.arange(n), -tracking))  # largest error first, ties by run
    order_d = np.lexsort((np.arange(n), distance))    # smallest distance first
    out["worst_runs"] = {"max_tracking_error": [brief(rows[i]) for i in order_t[:WORST_RUNS]],
                         "min_distance": [brief(rows[i]) for i in order_d[:WORST_RUNS]]}
    return out


# ---------------------------------------------------------------- figures

def write_figures(records: list[dict[str, Any]], figures_dir: FilePath, delta_m: float,
                  epsilon_m: float, agent_ids: list[int]) -> list[FilePath]:
    """PNG histograms of the runs' max tracking error (against delta) and
    min distance (against 2 epsilon), and how often each agent left delta."""
    from ..figures import _pyplot

    plt = _pyplot()
    figures_dir.mkdir(parents=True, exist_ok=True)
    n = len(records)
    paths = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        fig.savefig(figures_dir / name, dpi=110)
        plt.close(fig)
        paths.append(figures_dir / name)

    def histogram(values: np.ndarray, line: float, line_label: str, xlabel: str, title: str, name: str):
        fig, ax = plt.subplots(figsize=(7, 3.6))
        finite = values[np.isfinite(values)]
        if finite.size:
            lo, hi = float(finite.min()), float(finite.max())
            log = lo > 0 and hi / lo > 100
            bins = (np.geomspace(lo, hi * 1.0001, 40) if log else
                    np.linspace(lo, hi + max(1e-9, 1e-6 * abs(hi)), 40))
            ax.hist(finite, bins=bins, color="C0", alpha=0.85)
            if log:
                ax.set_xscale("log")
        ax.axvline(line, color="C3", ls="--", label=line_label)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("runs")
        diverged = int((~np.isfinite(values)).sum())
        ax.set_title(title + (f" ({diverged} non-finite not drawn)" if diverged else ""))
        ax.legend(fontsize=8)
        save(fig, name)

    tracking = np.array([math.inf if r["max_tracking_error_m"] is None else r["max_tracking_error_m"]
                         for r in records], dtype=float)
    distance = np.array([math.nan if r["min_distance_m"] is None else r["min_distance_m"] for r in records],
                        dtype=float)
    histogram(tracking, delta_m, f"delta = {delta_m:g} m", "max tracking error of the run, per axis (m)",
              f"{n} runs: max tracking error", FIGURES[0])
    histogram(distance, 2 * epsilon_m, f"2 epsilon = {2 * epsilon_m:g} m",
              "min Chebyshev distance between vehicles (m)", f"{n} runs: closest vehicles", FIGURES[1])
    fig, ax = plt.subplots(figsize=(7, 3.2))
    per_agent = np.zeros(len(agent_ids))
    for r in records:
        per_agent += np.array([math.inf if v is None else v for v in r["agent_max_tracking_error_m"]]) > delta_m
    ax.bar(np.arange(len(agent_ids)), per_agent / max(n, 1), color="C1", width=1.0 if len(agent_ids) > 60 else 0.8)
    if len(agent_ids) <= 40:
        ax.set_xticks(np.arange(len(agent_ids)), [str(a) for a in agent_ids], fontsize=7)
    ax.set_xlabel("agent" if len(agent_ids) <= 40 else "agent (index by id)")
    ax.set_ylabel("fraction of runs")
    ax.set_ylim(0, 1)
    ax.set_title(f"how often each agent left delta = {delta_m:g} m")
    save(fig, FIGURES[2])
    return paths


def comparable(aggregates: dict[str, Any]) -> dict[str, Any]:
    """The aggregates without what depends on the machine (timing): equal
    for equal seeds."""
    return {k: v for k, v in aggregates.items() if k != "timing"}
