"""The bounds certificate and alpha_min (cpp/include/dcdc/safety.hpp), the
paper's Algorithm 1 done right, and the fit's certify-or-repair policy.

Below the plan: the certificate needs only the scenario's team, and the
policy takes the fitted plan and a refit function from dcdc.plan.fit_plan
(it uses only the plan's certify(), params and report), so this module
imports nothing above the scenario.

Both certificates assume what the paper assumes (docs/safety.md): every
vehicle tracks its desired position within ``delta`` per axis and fits in a
box of half-side ``epsilon``, so two vehicles cannot touch while their
desired positions are more than ``2 (delta + epsilon)`` apart on some axis.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from . import _core
from .scenario import OBSTACLE_FIT_DEFAULTS, Scenario, scenario_from_data

MODES = ("uniform", "independent")

_COVERS = {
    "uniform": "one alpha shared by every boundary leader at each instant (the paper's uniform "
               "contraction); with it, every distance scales linearly with alpha",
    "independent": "each boundary leader's alpha anywhere in the range on its own, which is what a "
                   "fitted plan does (one alpha spline per leader): a plan whose weights stay in "
                   "these bounds is safe by construction",
}


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"alpha mode must be one of {', '.join(MODES)}, got {mode!r}")


def _assumptions(delta_m: float, epsilon_m: float, mode: str) -> list[str]:
    return [
        f"every vehicle stays within delta = {delta_m:g} m of its desired position on each axis",
        f"every vehicle fits in an axis-aligned box of half-side epsilon = {epsilon_m:g} m",
        "every follower's weights lie in their bounds and sum to one at every instant (containment)",
        f"alpha motions covered: {_COVERS[mode]}",
    ]


def _search_options(budget_s: float | None, progress, max_boxes: int | None) -> dict[str, Any]:
    if budget_s is not None and not (budget_s > 0):
        raise ValueError(f"budget = {budget_s!r} s must be > 0")
    options: dict[str, Any] = {"budget_s": math.inf if budget_s is None else float(budget_s),
                               "progress": progress}
    if max_boxes is not None:
        options["max_boxes"] = int(max_boxes)
    return options


def certify_bounds(scenario: Scenario, mode: str = "uniform", delta_m: float | None = None,
                   epsilon_m: float | None = None, alpha_min: float | None = None,
                   alpha_max: float | None = None, budget_s: float | None = None,
                   progress=None, max_boxes: int | None = None) -> dict[str, Any]:
    """The bounds certificate of the scenario's team as a dict: ``verdict``
    (SAFE, NOT CERTIFIED with a witness, or UNDECIDED when the search
    stopped first), ``safe``, ``clearance_lower_bound_m`` (no admissible
    weights bring any pair closer), ``clearance_upper_bound_m`` (the witness
    weights reach it), ``worst_pair`` (ids), ``witness`` (``alpha`` by
    leader id, ``beta`` by follower id then leader id), ``stopped`` (why the
    search ended), ``open_pair_count`` and ``open_pairs`` (pairs not yet
    proven apart), ``uncertifiable_pairs``, ``required_m``...
    delta, epsilon and the alpha range default to the scenario's.

    `budget_s` (default none) bounds the search's wall time; `progress`
    receives a dict (phase, pairs_done, pairs_total, open_pairs, boxes,
    lower_m, upper_m, required_m, seconds, budget_s, seconds_left) about
    every half second and stops the search by returning False. Ctrl-C stops
    it too, with ``stopped == "interrupted"``: either way the answer is what
    was proven."""
    _check_mode(mode)
    delta = scenario.delta_m if delta_m is None else delta_m
    epsilon = scenario.epsilon_m if epsilon_m is None else epsilon_m
    cert = _core.certify_bounds(scenario.team, mode, delta, epsilon,
                                math.nan if alpha_min is None else alpha_min,
                                math.nan if alpha_max is None else alpha_max,
                                **_search_options(budget_s, progress, max_boxes))
    cert["assumptions"] = _assumptions(delta, epsilon, mode)
    return cert


def alpha_min(scenario: Scenario, mode: str = "uniform", step: float = 0.0,
              delta_m: float | None = None, epsilon_m: float | None = None,
              alpha_max: float | None = None, budget_s: float | None = None,
              progress=None, max_boxes: int | None = None) -> dict[str, Any]:
    """The smallest alpha_lo whose range [alpha_lo, alpha_max] the bounds
    certificate proves safe: ``alpha_min`` (None when none does),
    ``alpha_not_certified`` (alpha_min lies above it), ``binding_pair``
    (ids), ``certificate`` (at alpha_min), ``team_certificate`` (the
    certificate of the scenario's own alpha range, from the same search),
    and with ``step`` > 0 a ``scan`` entry comparing the paper's scan (from
    alpha_max down in steps, keeping the last value that passed) with the
    fast search. `budget_s` and `progress` as for certify_bounds, over the
    whole search."""
    _check_mode(mode)
    if not (math.isfinite(step) and step >= 0):
        raise ValueError(f"step = {step:g} must be >= 0")
    delta = scenario.delta_m if delta_m is None else delta_m
    epsilon = scenario.epsilon_m if epsilon_m is None else epsilon_m
    result = _core.alpha_min(scenario.team, mode, delta, epsilon,
                             math.nan if alpha_max is None else alpha_max, step,
                             **_search_options(budget_s, progress, max_boxes))
    result["required_m"] = 2.0 * (delta + epsilon)
    result["table_ii_alpha_min"] = scenario.team.alpha_min
    result["assumptions"] = _assumptions(delta, epsilon, mode)
    for key in ("certificate", "team_certificate"):
        result[key]["assumptions"] = result["assumptions"]
    return result


def progress_printer(echo, label: str = "bounds", every_s: float = 2.0):
    """A `progress` callback for certify_bounds and alpha_min that prints a
    line through `echo` at most every `every_s` seconds: pairs done and the
    time they still need, or, while refining, the open pairs; boxes; the
    proven clearance and the best witness against the requirement; the time
    spent against the budget."""
    last = [0.0]  # quiet for the first every_s seconds

    def report(p: dict[str, Any]) -> bool:
        if p["seconds"] - last[0] < every_s:
            return True
        last[0] = p["seconds"]
        echo("  " + progress_line(p, label))
        return True

    return report


def bounds_verdict_line(cert: dict[str, Any]) -> str:
    """The verdict of a bounds certificate in one line: SAFE with its proven
    clearance, NOT CERTIFIED with the witness, or UNDECIDED with both
    bounds, the open pairs and why the search stopped."""
    lower, upper = cert["clearance_lower_bound_m"], cert["clearance_upper_bound_m"]
    pair = cert["worst_pair"]
    if cert["safe"]:
        return f"SAFE, clearance >= {lower:.3f} m (closest pair {pair}, {upper:.3f} m)"
    stopped = {"budget": "the budget ran out", "interrupted": "interrupted",
               "box limit": "the box limit ran out"}.get(cert["stopped"], cert["stopped"])
    if cert["decided"]:
        return (f"NOT CERTIFIED: witness weights bring agents {pair[0]} and {pair[1]} within "
                f"{upper:.3f} m (required {cert['required_m']:g} m; clearance >= {lower:.3f} m)")
    first = ", ".join(f"{a}-{b}" for a, b in cert["open_pairs"][:5])
    return (f"UNDECIDED ({stopped}): clearance in [{lower:.3f}, {upper:.3f}] m against the required "
            f"{cert['required_m']:g} m; {cert['open_pair_count']:,} pairs still open"
            + (f" ({first}{', ...' if cert['open_pair_count'] > 5 else ''})" if first else ""))


def progress_line(p: dict[str, Any], label: str = "bounds") -> str:
    """One line of a search's progress dict."""
    if p["phase"] == "pairs":
        left = p["seconds_left"]
        work = (f"first bounds of {p['pairs_done']:,}/{p['pairs_total']:,} candidate pairs"
                + ("" if math.isnan(left) else f" (about {left:.0f} s more)"))
    else:
        work = f"branch and bound, {p['open_pairs']:,} pairs open"
    upper = "no witness yet" if math.isinf(p["upper_m"]) else f"{p['upper_m']:.3f} m"
    budget = "" if math.isinf(p["budget_s"]) else f" of {p['budget_s']:.0f} s"
    return (f"{label}: {work}, {p['boxes'] / 1e6:.2f} M boxes; clearance >= {p['lower_m']:.3f} m, "
            f"witness {upper}, required {p['required_m']:g} m; {p['seconds']:.0f} s{budget}")


def with_alpha_min(scenario: Scenario, value: float) -> Scenario:
    """The same scenario with the team's alpha_min raised to `value`."""
    data = copy.deepcopy(scenario.data)
    data["team"]["alpha_min"] = float(value)
    return scenario_from_data(data, f"{scenario.source} (alpha_min = {value:.6g})")


CERTIFY_POLICIES = ("off", "report", "reject", "repair")
# The repair's independent-alpha alpha_min may take a dozen certificates on a
# large team: past this many seconds it keeps the best alpha it certified.
REPAIR_BUDGET_S = 300.0


class PlanNotCertified(RuntimeError):
    """A plan the certificate does not prove safe, under the 'reject' policy
    (or 'repair' when no repair worked). ``plan`` and ``certificate`` hold
    the last attempt."""

    def __init__(self, message: str, plan, certificate: dict[str, Any]):
        super().__init__(message)
        self.plan = plan
        self.certificate = certificate


def _summary(cert: dict[str, Any]) -> dict[str, Any]:
    keys = ("safe", "clearance_lower_bound_m", "required_m", "worst_pair", "worst_time_s",
            "containment_ok", "obstacles_ok", "obstacle_clearance_lower_bound_m", "worst_obstacle",
            "worst_obstacle_agent", "worst_obstacle_time_s", "geofence_ok", "geofence_clearance_lower_bound_m")
    return {k: cert.get(k) for k in keys}


# The obstacle repair: refits with the penalty's buffer grown by the
# shortfall and its weight ten times, at most this many times.
OBSTACLE_REPAIRS = 3


def _repair_obstacles(plan, cert: dict[str, Any], record: dict[str, Any], fit):
    """'repair' for a plan whose pairs certify but whose obstacle or
    geofence clearance does not: refit from it with a larger margin and a
    heavier penalty until it certifies (OBSTACLE_REPAIRS times at most)."""
    record["first_certificate"] = record.pop("certificate")
    current, scenario = plan, plan.scenario
    for attempt in range(1, OBSTACLE_REPAIRS + 1):
        short = -min(v for v in (cert["obstacle_clearance_lower_bound_m"],
                                 cert["geofence_clearance_lower_bound_m"]) if v is not None)
        data = copy.deepcopy(scenario.data)
        fit_table = {**OBSTACLE_FIT_DEFAULTS, **data["fit"]}
        fit_table["obstacle_buffer"] = fit_table["obstacle_buffer"] + max(short, 0.0) + 0.25
        fit_table["obstacle_weight"] = min(fit_table["obstacle_weight"] * 10.0, 1e6)
        data["fit"] = fit_table
        scenario = scenario_from_data(data, f"{plan.scenario.source} (obstacle repair {attempt})")
        current = fit(scenario, current.params)
        cert = current.certify()
        if cert["safe"]:
            record["certificate"] = _summary(cert)
            record["action"] = (f"repaired: refitted {attempt} time(s) with the obstacle buffer raised to "
                                f"{fit_table['obstacle_buffer']:.3f} m and weight {fit_table['obstacle_weight']:g}")
            current.report["certification"] = record
            return current
    record["certificate"] = _summary(cert)
    record["action"] = "repair failed"
    current.report["certification"] = record
    raise PlanNotCertified(
        f"plan of '{plan.scenario.name}' is not certified: obstacle clearance "
        f"{cert['obstacle_clearance_lower_bound_m']} m, geofence {cert['geofence_clearance_lower_bound_m']} m "
        f"beyond delta + epsilon after {OBSTACLE_REPAIRS} refits with a larger margin", current, cert)


def certify_fitted(plan, policy: str, fit):
    """Applies a certify policy to a fitted plan (`fit(scenario, start)`
    refits). 'report' certifies and records; 'reject' raises
    PlanNotCertified unless safe; 'repair' refits an uncertified plan with
    alpha_min raised to the bounds certificate's alpha_min for independent
    alphas (safe by construction), and raises if even that does not certify.
    The plan's report gets a 'certification' entry saying which happened."""
    if policy not in CERTIFY_POLICIES:
        raise ValueError(f"certify policy must be one of {', '.join(CERTIFY_POLICIES)}, got {policy!r}")
    if policy == "off":
        return plan
    cert = plan.certify()
    record: dict[str, Any] = {"policy": policy, "certificate": _summary(cert)}
    if cert["safe"]:
        record["action"] = "certified as fitted"
        plan.report["certification"] = record
        return plan
    if policy == "report":
        record["action"] = "not certified (reported only)"
        plan.report["certification"] = record
        return plan
    pairs_ok = cert["clearance_lower_bound_m"] > cert["required_m"] and cert["containment_ok"]
    if pairs_ok and policy == "repair":
        return _repair_obstacles(plan, cert, record, fit)
    a, b = cert["worst_pair"]
    problem = (f"plan of '{plan.scenario.name}' is not certified: guaranteed clearance "
               f"{cert['clearance_lower_bound_m']:.4f} m <= required {cert['required_m']:g} m "
               f"(agents {a} and {b} near t = {cert['worst_time_s']:.2f} s)")
    if pairs_ok:
        problem = (f"plan of '{plan.scenario.name}' is not certified: obstacle clearance "
                   f"{cert['obstacle_clearance_lower_bound_m']} m (agent {cert['worst_obstacle_agent']}, "
                   f"obstacle {cert['worst_obstacle']}), geofence {cert['geofence_clearance_lower_bound_m']} m "
                   "beyond delta + epsilon")
    if policy == "reject":
        record["action"] = "rejected"
        plan.report["certification"] = record
        raise PlanNotCertified(problem, plan, cert)
    bound = alpha_min(plan.scenario, "independent", budget_s=REPAIR_BUDGET_S)
    record["first_certificate"] = record.pop("certificate")
    if not bound["found"]:
        record["action"] = "repair failed: no alpha range certifies these beta bounds"
        record["bounds_certificate"] = {k: bound["certificate"][k] for k in
                                        ("clearance_lower_bound_m", "worst_pair", "uncertifiable_pairs")}
        plan.report["certification"] = record
        raise PlanNotCertified(problem + "; repair failed: the bounds certificate proves no alpha range "
                               f"safe (closest pair {bound['binding_pair']})", plan, cert)
    raised = max(bound["alpha_min"], plan.scenario.team.alpha_min)
    scenario = with_alpha_min(plan.scenario, raised)
    # Start from the fitted weights with every alpha lifted into the new range.
    start = np.array(plan.params, copy=True)
    deformation = scenario.deformation()
    n = deformation.basis.num_control_points
    for slot in range(len(scenario.team.boundary_leaders)):
        o = deformation.alpha_offset(slot)
        start[o:o + n] = np.clip(start[o:o + n], raised, scenario.team.alpha_max)
    repaired = fit(scenario, start)
    cert = repaired.certify()
    record["alpha_min_raised_to"] = raised
    record["certificate"] = _summary(cert)
    repaired.report["certification"] = record
    if not cert["safe"]:
        record["action"] = "repair failed"
        raise PlanNotCertified(problem + "; refitting with alpha_min raised to "
                               f"{raised:.4f} did not certify", repaired, cert)
    record["action"] = f"repaired: refitted with alpha_min raised from {plan.scenario.team.alpha_min:g} " \
                       f"to {raised:.4f} (independent-alpha bounds certificate)"
    return repaired
