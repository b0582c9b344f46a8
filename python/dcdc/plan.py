"""Plans: fitted deformation weights with the scenario they belong to.

A :class:`Plan` evaluates every agent's desired position and its time
derivatives at any time; it is saved to and loaded from an NPZ file that
embeds the scenario (TOML) and the fit report (JSON), so a plan file is
self-contained. :func:`fit_plan` makes one: the fit's objective is assembled
from the scenario here (:func:`fit_options`, with the vehicle-limit penalty
:func:`penalty_term`), and the certify-after-fit policy is dcdc.bounds'.
"""

from __future__ import annotations

import json
import math
from pathlib import Path as FilePath
from typing import Any, Callable

import numpy as np

from . import _core
from .bounds import CERTIFY_POLICIES, certify_fitted
from .profiles import HARD_LIMITS, Profile, limits, needs
from .scenario import (FEASIBILITY_FIT_DEFAULTS, FIT_DEFAULTS, Scenario, ScenarioError,
                       load_scenario_text)

PLAN_FORMAT = "dcdc-plan-1"


class PlanError(ValueError):
    """A plan file that cannot be used (names the file and what is wrong)."""


class Plan:
    """Fitted weights of a scenario's deformation.

    ``positions(t)`` takes times of shape (T,) in seconds and returns
    (T, N, 3) float64, ENU metres, ordered by agent id; ``derivative(t,
    order)`` the same for orders 1 (m/s) to 4 (snap, m/s^4).
    """

    def __init__(self, scenario: Scenario, params: np.ndarray, report: dict[str, Any] | None = None):
        self.scenario = scenario
        self.deformation = scenario.deformation()
        params = np.ascontiguousarray(params, dtype=np.float64)
        if params.shape != (self.deformation.num_parameters,):
            raise PlanError(f"plan has {params.size} parameters; scenario '{scenario.name}' "
                            f"needs {self.deformation.num_parameters}")
        bad = np.flatnonzero(~np.isfinite(params))
        if bad.size:
            raise PlanError(f"plan weights are not finite: {bad.size} of {params.size}, the "
                            f"first parameter {bad[0]} = {params[bad[0]]}")
        self.params = params
        self.report = report or {}

    @property
    def t0(self) -> float:
        return self.deformation.t0

    @property
    def tf(self) -> float:
        return self.deformation.tf

    @property
    def agent_ids(self) -> list[int]:
        return self.scenario.team.agent_ids

    def positions(self, t) -> np.ndarray:
        """(T, N, 3) desired positions, ENU metres, at times t (T,) s."""
        return self.deformation.positions(self.params, np.atleast_1d(np.asarray(t, dtype=float)))

    def derivative(self, t, order: int) -> np.ndarray:
        """(T, N, 3) d^order p / dt^order at times t (T,) s; order 0..4."""
        return self.deformation.derivative(self.params, np.atleast_1d(np.asarray(t, dtype=float)),
                                           order)

    def alphas(self, t: float) -> np.ndarray:
        """alpha of each boundary leader at t (in team.boundary_leaders order)."""
        return self.deformation.alphas(self.params, t)

    def betas(self, t: float) -> list[np.ndarray]:
        """Each follower's weights at t (team.followers order, leaders order)."""
        return self.deformation.betas(self.params, t)

    def max_constraint_violation(self) -> float:
        return self.deformation.max_constraint_violation(self.params)

    @property
    def time_scale(self) -> float:
        """How many times slower than the plan it was fitted as (dcdc.retime)."""
        return float(self.report.get("retimed", {}).get("factor", 1.0))

    def certify(self, delta_m: float | None = None, epsilon_m: float | None = None,
                segment_s: float | None = None) -> dict[str, Any]:
        """The plan certificate (cpp/include/dcdc/safety.hpp) as a dict:
        `safe`, `clearance_lower_bound_m` (guaranteed over continuous time),
        `sampled_min_m`, `required_m` = 2 (delta + epsilon), `worst_pair`,
        `worst_time_s`, `containment_ok`, ... delta and epsilon default to
        the scenario's [safety]. segment_s: the certificate's time segments
        (default 0.05 s, times the retiming factor of a retimed plan, so that
        its segments map onto the original's)."""
        if segment_s is None:
            segment_s = 0.05 * self.time_scale
        options = _core.PlanCertificateOptions()
        options.delta_m = self.scenario.delta_m if delta_m is None else delta_m
        options.epsilon_m = self.scenario.epsilon_m if epsilon_m is None else epsilon_m
        options.segment_s = segment_s
        options.obstacles = [o.core() for o in self.scenario.obstacles]
        if self.scenario.geofence is not None:
            options.geofence = self.scenario.geofence.core()
        problem = options.is_valid()
        if problem:
            raise ValueError(f"certificate: {problem}")
        cert = _core.certify_plan(self.deformation, self.params, options)
        cert["assumptions"] = [
            f"every vehicle stays within delta = {options.delta_m:g} m of its desired position "
            "on each axis",
            f"every vehicle fits in an axis-aligned box of half-side epsilon = {options.epsilon_m:g} m",
            "two vehicles are apart when their desired positions are more than "
            "2 (delta + epsilon) apart on at least one axis (Chebyshev distance)",
        ]
        if self.scenario.obstacles:
            cert["assumptions"].append(
                "a vehicle clears an obstacle when its desired position is more than delta + epsilon "
                "from it on at least one axis")
        if self.scenario.geofence is not None:
            cert["assumptions"].append(
                "a vehicle is inside the geofence when its desired position is more than "
                "delta + epsilon inside every face")
        return cert

    def npz_fields(self) -> dict[str, Any]:
        """The arrays of a plan file (format, parameters, scenario, report,
        ids, interval): what :meth:`save` writes and a mission file embeds."""
        report = {k: v for k, v in self.report.items() if k != "params"}
        return dict(format=PLAN_FORMAT, params=self.params, scenario=self.scenario.to_toml(),
                    report=json.dumps(report), agent_ids=np.array(self.agent_ids),
                    t0=self.t0, tf=self.tf)

    def save(self, path: str | FilePath) -> None:
        """Write the plan (parameters, scenario, report) to an NPZ file."""
        path = FilePath(path)
        if path.parent and not path.parent.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            np.savez(f, **self.npz_fields())


def read_npz(path: str | FilePath, what: str, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Every array of an NPZ file (no pickles), or a PlanError that names the
    file and says it is no `what`: missing, unreadable, or without one of
    the `required` keys."""
    path = FilePath(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            fields = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise PlanError(f"{path}: no such {what} file") from None
    except (OSError, ValueError) as error:
        raise PlanError(f"{path}: not a dcdc {what} (NPZ) file: {error}") from None
    missing = [k for k in required if k not in fields]
    if missing:
        raise PlanError(f"{path}: not a dcdc {what}: missing {', '.join(missing)}")
    return fields


def load_plan(path: str | FilePath) -> Plan:
    """Load a plan written by :meth:`Plan.save` (or ``dcdc plan``)."""
    path = FilePath(path)
    fields = read_npz(path, "plan", ("format", "params", "scenario"))
    if str(fields["format"]) != PLAN_FORMAT:
        raise PlanError(f"{path}: plan format {str(fields['format'])!r}, expected {PLAN_FORMAT!r}")
    return plan_from_fields(fields, path)


def plan_from_fields(fields: dict[str, np.ndarray], path: str | FilePath) -> Plan:
    """The Plan in the arrays of :meth:`Plan.npz_fields` (read from `path`,
    which errors name): a plan file's, or the plan a mission file embeds."""
    try:
        scenario = load_scenario_text(str(fields["scenario"]), f"{path} (embedded scenario)")
    except ScenarioError as error:
        raise PlanError(str(error)) from None
    report = json.loads(str(fields["report"])) if "report" in fields else {}
    try:
        return Plan(scenario, fields["params"], report)
    except PlanError as error:
        raise PlanError(f"{path}: {error}") from None


def random_start(scenario: Scenario, seed: int = 0) -> np.ndarray:
    """Random weights inside every bound: alpha uniform in its range, each
    follower's weights at each control point uniform on its capped simplex
    (a random point of the box coordinates the fit uses)."""
    rng = np.random.default_rng(seed)
    d = scenario.deformation()
    params = d.reference_parameters()
    team = scenario.team
    n = d.basis.num_control_points
    for slot in range(len(team.boundary_leaders)):
        o = d.alpha_offset(slot)
        params[o:o + n] = rng.uniform(team.alpha_min, team.alpha_max, n)
    for agent in team.followers:
        m = len(team.leaders(agent))
        lo, hi = team.beta_bounds(agent)
        for c in range(n):
            w = _stick_breaking(rng.uniform(0, 1, m - 1), m, lo, hi)
            for j in range(m):
                params[d.beta_index(agent, j, c)] = w[j]
    return params


def _stick_breaking(s: np.ndarray, m: int, lo: float, hi: float) -> np.ndarray:
    out = np.empty(m)
    remainder = 1.0
    for k in range(m - 1):
        rest = m - 1 - k
        low = max(lo, remainder - rest * hi)
        high = max(low, min(hi, remainder - rest * lo))
        out[k] = low + (high - low) * s[k]
        remainder -= out[k]
    out[m - 1] = min(hi, max(lo, remainder))
    return out


# ------------------------------------------------------- the fit's objective

def fit_options(scenario: Scenario) -> _core.FitOptions:
    """The scenario's [fit] table as the core's FitOptions: the objective's
    weights, the shape targets (resolved), the obstacle and geofence
    penalties (Scenario.clearance_terms) and the vehicle-limit penalty
    (:func:`penalty_term`, when [fit] feasibility_weight > 0)."""
    fit = scenario.fit or FIT_DEFAULTS
    options = _core.FitOptions()
    options.paper_loss_weight = fit.get("paper_loss", 1.0)
    options.paper_loss_samples = fit.get("samples", 0)
    options.smoothness_weight = fit.get("smoothness", 1e-3)
    options.smoothness_order = fit.get("smoothness_order", 2)
    options.reference_weight = fit.get("reference", 1e-3)
    options.max_iterations = fit.get("max_iterations", 200)
    options.linear_solver = fit.get("linear_solver", "auto")
    refs = scenario.team.references
    targets = []
    for t in fit.get("targets", []):
        ids = scenario.team.agent_ids if t["agents"] == "all" else t["agents"]
        target = _core.ShapeTarget()
        target.agents = [i - 1 for i in ids]
        if "positions" in t:
            pos = np.array(t["positions"], dtype=float).reshape(-1, 3)
            if len(pos) == 1:
                pos = np.repeat(pos, len(ids), axis=0)
        else:
            pos = refs[:, [i - 1 for i in ids]].T * np.array(t["scale"])
        target.positions = pos.T
        target.relative = t["frame"] == "relative"
        target.t_begin, target.t_end = t["window"]
        target.samples = t["samples"]
        target.axes = [a in t["axes"] for a in "xyz"]
        target.weight = t["weight"]
        targets.append(target)
    options.targets = targets
    if scenario.obstacles or scenario.geofence is not None:
        options.clearance = scenario.clearance_terms()
    lim = {**FEASIBILITY_FIT_DEFAULTS, **(scenario.fit or {})}
    if lim["feasibility_weight"] > 0:
        options.feasibility, _ = penalty_term(scenario, lim["feasibility_weight"],
                                              lim["feasibility_margin"], lim["feasibility_dt"])
    return options


def penalty_term(scenario, weight: float, margin: float = 0.02, dt_s: float = 0.25,
                 vehicle: Profile | None = None):
    """The fit's vehicle-limit penalty (dcdc._core.FeasibilityTerm, see
    cpp/include/dcdc/fit.hpp) for the scenario's profile: the hinges of the
    tilt, thrust and speed each agent needs beyond the profile's limits (the
    ones :func:`dcdc.feasibility.feasibility` checks), each limit lowered by
    the fraction `margin` so that the fitted plan is within it with room to
    spare, sampled every `dt_s` seconds for every agent but the core leader (who
    flies d(t) whatever the weights), at the times when the path d(t) itself
    is within the lowered limits: where it is not, the core leader is beyond
    whatever the weights, and the hinges of the agents around it would bend
    the whole team for nothing (only retiming helps there). Returns the term
    and the fraction of the samples left out for that reason."""
    vehicle = vehicle or scenario.profile()
    lim = limits(vehicle)
    term = _core.FeasibilityTerm()
    keep = 1.0 - margin
    lowered = {k: (lim[k] * keep if lim[k] is not None else math.inf) for k in HARD_LIMITS}
    if lim["tilt_deg"] is not None:
        term.tilt_max_rad = math.radians(lowered["tilt_deg"])
    term.thrust_max_n = lowered["thrust_n"]
    term.speed_max_mps = lowered["speed_mps"] if lim["speed_mps"] is not None else 0.0
    q = vehicle.quad
    term.mass_kg, term.gravity_mps2 = q.mass_kg, q.gravity
    term.drag_linear = np.asarray(q.drag_linear, dtype=float)
    term.drag_quadratic = np.asarray(q.drag_quadratic, dtype=float)
    grid = np.append(np.arange(scenario.t0, scenario.tf, dt_s), scenario.tf)
    path = [np.asarray(scenario.path.evaluate(grid, k)).reshape(len(grid), 3) for k in (1, 2)]
    needed = needs(vehicle, *path)
    within = np.all([needed[k] <= lowered[k] for k in HARD_LIMITS], axis=0)
    times = grid[within]
    core = list(scenario.team.agent_ids).index(scenario.team.core_leader)
    agents = [i for i in range(scenario.team.size) if i != core]
    term.agents = np.repeat(agents, times.size).tolist()
    term.times = np.tile(times, len(agents)).tolist()
    term.weight = weight
    term.dt_s = dt_s
    return term, 1.0 - times.size / grid.size


def fit_plan(scenario: Scenario, method: str = "ceres", start: str | np.ndarray = "reference",
             seed: int = 0, epochs: int = 6000, learning_rate: float = 0.01,
             exact_projection: bool = True,
             progress: Callable[[int, float], Any] | None = None,
             options: _core.FitOptions | None = None, certify: str = "off") -> Plan:
    """Fit the scenario's weights; returns the Plan (its ``report`` says how).

    method: "ceres" (the scenario's [fit] objective) or "sgd" (the paper's
    method on its loss alone, `epochs` steps at `learning_rate`).
    start: "reference" (the team's reference weights), "random" (random
    admissible weights from `seed`), or a parameter vector.
    certify: "off"; "report" (run the plan certificate, record it in the
    report); "reject" (raise dcdc.PlanNotCertified unless it certifies);
    "repair" (refit an uncertified plan with alpha_min raised to the
    independent-alpha bounds certificate's, which is safe by construction).
    The report's "certification" entry says what happened.
    """
    if certify not in CERTIFY_POLICIES:
        raise ValueError(f"certify must be one of {', '.join(CERTIFY_POLICIES)}, got {certify!r}")
    d = scenario.deformation()
    if isinstance(start, str):
        if start == "reference":
            initial = d.reference_parameters()
        elif start == "random":
            initial = random_start(scenario, seed)
        else:
            raise ValueError(f"start must be 'reference', 'random' or a parameter vector, got {start!r}")
    else:
        initial = np.asarray(start, dtype=float)
    if method == "ceres":
        # A refit (below) builds its own options from its scenario unless the caller gave some.
        used = options or fit_options(scenario)
        problem = used.is_valid(d)
        if problem:
            raise ScenarioError(f"{scenario.source}: [fit]: {problem}")
        report = _core.fit(d, initial, used, progress)
    elif method == "sgd":
        baseline = _core.BaselineOptions()
        baseline.epochs = epochs
        baseline.learning_rate = learning_rate
        baseline.exact_projection = exact_projection
        report = _core.fit_baseline(d, initial, baseline, progress)
    else:
        raise ValueError(f"method must be 'ceres' or 'sgd', got {method!r}")
    if not np.all(np.isfinite(report["params"])):
        # The baseline reports a divergence (a learning rate too large); the
        # Ceres fit throws before it would return such weights.
        raise ValueError(f"{method} fit: {report['message']} after {report['iterations']} "
                         f"iterations; the weights are not finite, no plan made")
    report["start"] = start if isinstance(start, str) else "given"
    plan = Plan(scenario, report["params"], report)

    def refit(repaired: Scenario, initial: np.ndarray) -> Plan:
        return fit_plan(repaired, method, initial, seed, epochs, learning_rate, exact_projection,
                        progress, options)

    return certify_fitted(plan, certify, refit)
