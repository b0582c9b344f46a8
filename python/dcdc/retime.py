"""Retiming: the same geometry flown K times slower (K > 1) or faster.

Time is scaled about t = 0, t' = K t, a monotone reparametrization: the
retimed plan's desired positions are p'(t') = p(t' / K) exactly, its
velocities 1/K, accelerations 1/K^2 of the original's. Nothing else changes:
the path is scaled in time (an ellipse's period, a waypoint path's times),
the weights' uniform B-spline knots on [t0, tf] become knots on [K t0, K tf]
with the same control points (the plan's parameters are copied unchanged),
and fit targets move with their times. A retimed plan passes the same pairs
at the same distances, so its plan certificate's clearance is the
original's (docs/safety.md, "Retimed plans"); its certificate is computed
on segments K times as long, which map onto the original's one to one.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Callable

from .plan import Plan
from .scenario import Scenario, dump_toml, load_scenario_text

MIN_FACTOR, MAX_FACTOR = 1e-3, 1e3


def check_factor(factor: float) -> float:
    factor = float(factor)
    if not (math.isfinite(factor) and MIN_FACTOR <= factor <= MAX_FACTOR):
        raise ValueError(f"retiming factor must be in [{MIN_FACTOR:g}, {MAX_FACTOR:g}], got {factor!r}")
    return factor


def retime_scenario(scenario: Scenario, factor: float) -> Scenario:
    """The scenario with its times scaled by `factor` (t' = factor t)."""
    k = check_factor(factor)
    data: dict[str, Any] = copy.deepcopy(scenario.data)
    path = data["path"]
    if path["type"] == "ellipse":
        path["period"] = path["period"] * k
    else:
        path["times"] = [t * k for t in path["times"]]
    data["time"] = {"t0": data["time"]["t0"] * k, "tf": data["time"]["tf"] * k}
    for target in data.get("fit", {}).get("targets", []):
        target["window"] = [t * k for t in target["window"]]
    if k != 1.0:
        data["description"] = (f"{data['description']} (retimed x{k:g})" if data["description"]
                               else f"retimed x{k:g}")
    return load_scenario_text(dump_toml(data), f"{scenario.source} retimed x{k:g}")


def retime(plan: Plan, factor: float) -> Plan:
    """`plan` flown `factor` times slower (its duration times `factor`)."""
    k = check_factor(factor)
    report = dict(plan.report)
    previous = report.get("retimed", {}).get("factor", 1.0)
    report["retimed"] = {"factor": previous * k, "duration_s": (plan.tf - plan.t0) * k,
                         "original_duration_s": report.get("retimed", {}).get(
                             "original_duration_s", plan.tf - plan.t0)}
    return Plan(retime_scenario(plan.scenario, k), plan.params.copy(), report)


def factor_for_duration(plan: Plan, duration_s: float) -> float:
    """The factor that makes the plan last `duration_s` seconds."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration_s!r}")
    return check_factor(duration_s / (plan.tf - plan.t0))


def smallest_factor(ok: Callable[[float], bool], max_factor: float = 64.0,
                    resolution: float = 0.02,
                    give_up: Callable[[], bool] | None = None) -> float | None:
    """The smallest retiming factor K >= 1 with ok(K), assuming ok holds
    from some K on: 1 if ok(1); else K doubles until ok, then a geometric
    bisection to `resolution` (relative), rounded up to two decimals when
    that rounded factor is ok too. None when even `max_factor` is not, or
    when `give_up()` says so after a doubling that was not ok."""
    if ok(1.0):
        return 1.0
    lo, hi = 1.0, 2.0
    while not ok(hi):
        lo, hi = hi, hi * 2.0
        if hi > max_factor or (give_up is not None and give_up()):
            return None
    while hi / lo > 1.0 + resolution:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    rounded = math.ceil(hi * 100.0) / 100.0
    return rounded if rounded == hi or ok(rounded) else hi
