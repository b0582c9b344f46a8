"""dcdc: deep continuum deformation coordination for large quadcopter teams.

The C++ core (``dcdc._core``) computes; this package composes it, reads and
writes scenario files and offers the ``dcdc`` command. Agents carry ids
``1..N`` and every array is ordered by id; positions are ENU metres.
"""

import importlib
import os
import sys
import types

# The core's threads (OpenMP) sleep while they wait instead of spinning:
# its parallel loops are coarse (milliseconds), and on a busy machine a
# spinning thread takes the core the working one needs. Read once, when
# the extension loads; a value already set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

try:
    from . import _core
except ImportError as error:  # pragma: no cover - only without a build
    raise ImportError(
        "dcdc's C++ extension dcdc._core is missing or failed to load "
        f"({error}). Build and install the package from the repository root "
        "with `scripts/setup.sh` (or `pip install .`)."
    ) from error

from . import threads as _threads

try:  # DCDC_THREADS; the dcdc command reports a bad value as its error
    _threads.from_environment()
except ValueError as _bad:
    import warnings
    warnings.warn(f"{_bad}; the core uses every core", stacklevel=2)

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

__version__ = "0.1.0"

# The Python layers' names, each loaded from its module on first use (PEP 562):
# importing a subpackage runs this file, so `import dcdc.mavlink.bridge` (the
# bridge process) loads the core and the wire, not the scenario, the fit and
# the simulator. Nothing inside the house imports these names from here (each
# imports them from their module; tests/test_layers.py).
_LAZY = {
    **dict.fromkeys(("Plan", "PlanError", "fit_plan", "load_plan", "random_start"), "plan"),
    **dict.fromkeys(("PlanNotCertified", "alpha_min", "certify_bounds"), "bounds"),
    **dict.fromkeys(("SimulationResult", "load_result", "simulate"), "simulate"),
    **dict.fromkeys(("layered_team",), "generate"),
    **dict.fromkeys(("Scenario", "ScenarioError", "builtin_names", "load_scenario",
                     "scenario_from_data"), "scenario"),
}


def __getattr__(name: str):
    """A lazy name of _LAZY, or a submodule (``dcdc.profiles``) not yet imported."""
    home = _LAZY.get(name)
    if home is None and name.startswith("_"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    try:
        module = importlib.import_module(f"{__name__}.{home or name}")
    except ModuleNotFoundError as error:
        if home is None and error.name == f"{__name__}.{name}":
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
        raise
    value = module if home is None else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


class _Package(types.ModuleType):
    """This package's module. `simulate` names both a submodule and the
    function re-exported here; the import system binds a submodule on its
    package once it has loaded it, and that must not replace the function
    (as it did not when this file imported it eagerly)."""

    def __setattr__(self, name: str, value) -> None:
        if _LAZY.get(name) == name and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

__all__ = [
    "PlanNotCertified",
    "alpha_min",
    "certify_bounds",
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
