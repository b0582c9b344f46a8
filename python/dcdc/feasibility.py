"""Dynamic feasibility of a plan on a vehicle profile.

For every agent, over a fine time grid: its peak speed, acceleration and
jerk, and what flying it needs from the profile's body with its drag: the
specific force f = a + g e3 - F_d(v) / m (the thrust per unit mass, F_d the
body drag at the desired velocity in still air, dcdc.profiles), hence the
tilt angle(f, e3) and the collective thrust m |f|. Each is compared with the
profile's limit: the tilt limit (MPC_TILTMAX_AIR, ANGLE_MAX), the maximum
thrust (times MPC_THR_MAX), the autopilot's horizontal speed limit
(MPC_XY_VEL_MAX, WPNAV_SPEED) and its acceleration limit where it applies
(MPC_ACC_HOR_MAX: advisory, PX4 does not apply it to offboard setpoints).
Drag is evaluated with the body level (exact for isotropic drag; for the
ardupilot body, whose vertical drag differs, a slight underestimate at
large tilt).
"""
from __future__ import annotations

import math
import tomllib
from typing import Any

import numpy as np

# The profile's limits and what flying needs of them live with the profiles;
# the fit's penalty on them (penalty_term) with the fit, in dcdc.plan: both
# are below this module, which checks plans. Their names stay importable here.
from .plan import Plan, penalty_term  # noqa: F401  (penalty_term: re-exported)
from .profiles import HARD_LIMITS as _HARD, Profile, limits, needs as _needs
from .retime import retime, smallest_factor
from .scenario import scenario_from_data


def feasibility(plan: Plan, vehicle: Profile | None = None, samples_per_s: float = 20.0,
                max_samples: int = 4001, chunk_elements: int = 4_000_000) -> dict[str, Any]:
    """Peaks per agent and overall against the profile's limits; `feasible`
    is False when the tilt, thrust or speed limit is exceeded (the
    acceleration limit only advises)."""
    vehicle = vehicle or plan.scenario.profile()
    ids = np.array(plan.agent_ids)
    n = ids.size
    count = int(min(max_samples, max(101, math.ceil((plan.tf - plan.t0) * samples_per_s) + 1)))
    grid = np.linspace(plan.t0, plan.tf, count)
    names = ("speed_mps", "acceleration_mps2", "jerk_mps3", "tilt_deg", "thrust_n")
    peak = {k: np.zeros(n) for k in names}
    when = {k: np.zeros(n) for k in names}
    step = max(1, chunk_elements // max(1, 3 * n))
    for c in range(0, count, step):
        t = grid[c:c + step]
        v, a, j = (plan.derivative(t, k) for k in (1, 2, 3))
        values = {**_needs(vehicle, v, a), "acceleration_mps2": np.linalg.norm(a[..., :2], axis=2),
                  "jerk_mps3": np.linalg.norm(j, axis=2)}
        for k, x in values.items():
            i = np.argmax(x, axis=0)
            m = x[i, np.arange(n)]
            better = m > peak[k]
            peak[k][better] = m[better]
            when[k][better] = t[i[better]]
    lim = limits(vehicle)
    overall = {}
    for k in names:
        i = int(np.argmax(peak[k]))
        overall[k] = {"value": float(peak[k][i]), "agent": int(ids[i]), "time_s": float(when[k][i]),
                      "limit": lim.get(k)}
    violations = []
    for k in ("tilt_deg", "thrust_n", "speed_mps", "acceleration_mps2"):
        if lim.get(k) is not None and overall[k]["value"] > lim[k]:
            over = [int(a) for a in ids[peak[k] > lim[k]]]
            violations.append({"quantity": k, "value": overall[k]["value"], "limit": lim[k],
                               "agent": overall[k]["agent"], "time_s": overall[k]["time_s"],
                               "agents_over": len(over), "advisory": k == "acceleration_mps2"})
    return {"profile": vehicle.name, "samples": count, "limits": lim, "peak": overall,
            "feasible": not any(not v["advisory"] for v in violations), "violations": violations,
            "agents": [{"id": int(ids[i]), **{k: float(peak[k][i]) for k in names}} for i in range(n)]}


# The penalty's weight when `dcdc plan --feasible penalty` is asked for
# and the scenario sets none ([fit] feasibility_weight).
DEFAULT_PENALTY_WEIGHT = 100.0


def with_penalty(scenario, weight: float | None = None):
    """The scenario with the vehicle-limit penalty on: [fit]
    feasibility_weight = `weight`, or the scenario's own if set, else
    DEFAULT_PENALTY_WEIGHT."""
    data = tomllib.loads(scenario.to_toml())  # the file's form (targets as written)
    fit = data.setdefault("fit", {})
    if weight is not None:
        fit["feasibility_weight"] = float(weight)
    elif not fit.get("feasibility_weight"):
        fit["feasibility_weight"] = DEFAULT_PENALTY_WEIGHT
    return scenario_from_data(data, f"{scenario.source} (with the vehicle-limit penalty)")


def beyond_lines(plan: Plan, report: dict[str, Any]) -> list[str]:
    """What is still beyond the limits after a fit with the penalty, and
    whose: the leaders' (which the penalty cannot or may not bend: the core
    leader flies d(t) whatever the weights) or the followers'."""
    team = plan.scenario.team
    leaders = set(team.boundary_leaders) | {team.core_leader}
    lim = report["limits"]
    over = {}
    for agent in report["agents"]:
        quantities = [k for k in _HARD if lim.get(k) is not None and agent[k] > lim[k]]
        if quantities:
            over[agent["id"]] = quantities
    lead = sorted(i for i in over if i in leaders)
    rest = sorted(i for i in over if i not in leaders)
    units = {"tilt_deg": "deg", "thrust_n": "N", "speed_mps": "m/s"}
    lines = [f"  still beyond the '{report['profile']}' profile's limits after the penalty:"]
    for k in _HARD:
        p = report["peak"][k]
        if lim.get(k) is not None and p["value"] > lim[k]:
            lines.append(f"    {k.split('_')[0]} {p['value']:.2f} {units[k]} (limit {lim[k]:g}), agent "
                         f"{p['agent']} at t = {p['time_s']:.1f} s")
    if lead:
        core = " (the core leader flies d(t) whatever the weights)" if team.core_leader in lead else ""
        lines.append(f"    leaders beyond: {', '.join(map(str, lead))}{core}: the path itself is too "
                     f"fast for the profile; retiming (the fallback)")
    if rest and lead:
        lines.append(f"    followers beyond with them: {', '.join(map(str, rest))}")
    elif rest:
        lines.append(f"    followers beyond: {', '.join(map(str, rest))}: the penalty's weight or "
                     f"margin was not enough; retiming (the fallback)")
    return lines


def feasibility_lines(report: dict[str, Any]) -> list[str]:
    """The human-readable summary of :func:`feasibility`."""
    units = {"speed_mps": "m/s", "acceleration_mps2": "m/s^2 (horizontal)", "jerk_mps3": "m/s^3",
             "tilt_deg": "deg", "thrust_n": "N"}
    lines = [f"  dynamic feasibility on the '{report['profile']}' profile: "
             f"{'within its limits' if report['feasible'] else 'BEYOND ITS LIMITS'}"]
    for k, unit in units.items():
        p = report["peak"][k]
        limit = f" (limit {p['limit']:g})" if p["limit"] is not None else ""
        flag = " !" if p["limit"] is not None and p["value"] > p["limit"] else ""
        lines.append(f"    peak {k.split('_')[0]:<12} {p['value']:8.2f} {unit}{limit}{flag}  "
                     f"agent {p['agent']} at t = {p['time_s']:.1f} s")
    return lines


def feasible_factor(plan: Plan, vehicle: Profile | None = None, max_factor: float = 64.0,
                    resolution: float = 0.01) -> float | None:
    """The smallest retiming factor K >= 1 (to `resolution`, relative, rounded
    up to two decimals) at which the plan is within the profile's tilt,
    thrust and speed limits; None when even `max_factor` is not (e.g. a
    hover that needs more thrust than the vehicle has)."""
    vehicle = vehicle or plan.scenario.profile()
    return smallest_factor(
        lambda k: feasibility(retime(plan, k) if k != 1.0 else plan, vehicle)["feasible"],
        max_factor, resolution)
