"""dcdc: deep continuum deformation coordination for large quadcopter teams.

The C++ core (``dcdc._core``) computes; this package composes it, reads and
writes scenario files and offers the ``dcdc`` command. Agents carry ids
``1..N`` and every array is ordered by id; positions are ENU metres.
"""

try:
    from . import _core
except ImportError as error:  # pragma: no cover - only without a build
    raise ImportError(
        "dcdc's C++ extension dcdc._core is missing or failed to load "
        f"({error}). Build and install the package from the repository root "
        "with `scripts/setup.sh` (or `pip install .`)."
    ) from error

from ._core import (
    AgentSpec,
    BSplineBasis,
    Deformation,
    EllipsePath,
    LayerSpec,
    Path,
    Team,
    TeamError,
    TeamSpec,
    WaypointPath,
    reference_weights,
)
from ._core import (
    BaselineOptions,
    FitOptions,
    PlanCertificateOptions,
    ShapeTarget,
    certify_plan,
    fit,
    fit_baseline,
    paper_loss,
)
from ._core import IoflGains, QuadParams, Se3Gains, SimulationOptions, VehicleBank
from .plan import Plan, PlanError, fit_plan, load_plan, random_start
from .simulate import SimulationResult, load_result, simulate
from .generate import layered_team
from .scenario import Scenario, ScenarioError, builtin_names, load_scenario, scenario_from_data

__version__ = "0.1.0"

__all__ = [
    "IoflGains",
    "QuadParams",
    "Se3Gains",
    "SimulationOptions",
    "SimulationResult",
    "VehicleBank",
    "load_result",
    "simulate",
    "BaselineOptions",
    "PlanCertificateOptions",
    "certify_plan",
    "FitOptions",
    "Plan",
    "PlanError",
    "ShapeTarget",
    "fit",
    "fit_baseline",
    "fit_plan",
    "layered_team",
    "scenario_from_data",
    "load_plan",
    "paper_loss",
    "random_start",
    "AgentSpec",
    "BSplineBasis",
    "Deformation",
    "EllipsePath",
    "LayerSpec",
    "Path",
    "Scenario",
    "ScenarioError",
    "Team",
    "TeamError",
    "TeamSpec",
    "WaypointPath",
    "builtin_names",
    "load_scenario",
    "reference_weights",
]
