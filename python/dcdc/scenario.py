"""Scenario files: the team, its bounds, the path, the weights' splines and
the safety parameters, in TOML (DESIGN.md §4). The paper's scenario is built
in under the name ``paper``; ``dcdc scenario paper`` prints it.

Every key, its unit, its range and its default is listed in
``docs/scenario.md``; ``_SCHEMA`` is the same table in code, and
``_Loader.take`` checks each value against it (kind, finiteness, range)
before anything reaches the core. Bad input raises :class:`ScenarioError`
naming the file, the line where it can be found, the key, the agent and the
value.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from . import _core
from . import obstacles as _obstacles
from . import profiles as _profiles

_BUILTIN_PACKAGE = "dcdc.scenarios"

@dataclass(frozen=True)
class _Key:
    """One key of a scenario file: its kind, the range every number in it
    must lie in (inclusive; `low_open` excludes `low`), its unit, and what
    it is called in messages ("a non-negative weight")."""

    kind: str
    low: float | None = None
    high: float | None = None
    unit: str = ""
    what: str = ""
    low_open: bool = False

    def allows(self, v: int | float) -> bool:
        if self.low is not None and (v <= self.low if self.low_open else v < self.low):
            return False
        return self.high is None or v <= self.high

    def describe(self) -> str:
        """The range as messages and docs/scenario.md give it: "in 1..15",
        "in [0, 1e6] m", "in (0, 1e6] s"."""
        unit = f" {self.unit}" if self.unit else ""
        what = f"{self.what} " if self.what else ""
        if self.kind in ("int", "ints", "agents"):
            return f"{what}in {_number(self.low)}..{_number(self.high)}"
        left = "(" if self.low_open else "["
        return f"{what}in {left}{_number(self.low)}, {_number(self.high)}]{unit}"


def _number(x: float | None) -> str:
    """A range limit as written in docs/scenario.md: integers in full
    (1000000), floats short (1e6, 1000, 0.5)."""
    if x is None:
        return "inf"
    if isinstance(x, int) or (float(x).is_integer() and abs(x) < 1e4):
        return str(int(x))
    if abs(x) < 1e4:
        return repr(float(x))
    mantissa, exponent = f"{x:e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


# The documented ranges (docs/scenario.md): lengths in metres, times in
# seconds. Generous for any quadcopter team, and far enough from the
# limits of doubles and of the core's 32-bit integers that nothing derived
# from them overflows.
_MAX_COORDINATE_M = 1e6     # any position, centre or semi-axis
_MAX_TIME_S = 1e5           # any time or period (27 h)
MIN_DURATION_S = 0.01  # s: the shortest plan (half a setpoint period at 50 Hz)
_MAX_WEIGHT = 1e6           # any objective weight (the core refuses above 1e12)
_MAX_ID = 1_000_000         # agent ids
_MAX_SAMPLES = 10_000       # fit time grids
_MAX_CONTROL_POINTS = 1000  # per weight
_MAX_ITERATIONS = 100_000

_STR, _TABLE, _TABLES = _Key("str"), _Key("table"), _Key("array-of-tables")
_ID = dict(low=1, high=_MAX_ID, what="an agent id")
_POSITION = dict(low=-_MAX_COORDINATE_M, high=_MAX_COORDINATE_M, unit="m")
_TIME = dict(low=-_MAX_TIME_S, high=_MAX_TIME_S, unit="s")
_WEIGHT = dict(low=0.0, high=_MAX_WEIGHT, what="a non-negative weight")
_DISTANCE = dict(low=0.0, high=1e3, unit="m")

# Schema: section -> {key: _Key}; take() checks kinds and ranges.
_SCHEMA: dict[str, dict[str, _Key]] = {
    "": {"name": _STR, "description": _STR, "path": _TABLE, "time": _TABLE, "weights": _TABLE,
         "safety": _TABLE, "team": _TABLE, "agents": _TABLES, "fit": _TABLE, "vehicle": _TABLE,
         "obstacles": _TABLES, "geofence": _TABLE},
    "path": {"type": _STR,
             "a": _Key("float", 0.0, _MAX_COORDINATE_M, "m", low_open=True),
             "b": _Key("float", 0.0, _MAX_COORDINATE_M, "m", low_open=True),
             "period": _Key("float", 0.0, _MAX_TIME_S, "s", low_open=True),
             "center": _Key("vec3", **_POSITION),
             "phase": _Key("float", -1e3, 1e3, "rad"),
             "times": _Key("floats", **_TIME),
             "points": _Key("vec3s", **_POSITION)},
    "time": {"t0": _Key("float", **_TIME), "tf": _Key("float", **_TIME)},
    "weights": {"degree": _Key("int", 1, 15),
                "control_points": _Key("int", 2, _MAX_CONTROL_POINTS)},
    "safety": {"delta": _Key("float", **_DISTANCE), "epsilon": _Key("float", **_DISTANCE)},
    "team": {"boundary_leaders": _Key("ints", **_ID), "core_leader": _Key("int", **_ID),
             "alpha_min": _Key("float", 0.0, 1e3, low_open=True),
             "alpha_max": _Key("float", 0.0, 1e3, low_open=True),
             "reach_tolerance": _Key("float", **_DISTANCE), "layers": _TABLES},
    "team.layers": {"agents": _Key("ints", **_ID), "beta_min": _Key("float", 0.0, 1.0),
                    "beta_max": _Key("float", 0.0, 1.0)},
    "agents": {"id": _Key("int", **_ID), "reference": _Key("vec3", **_POSITION),
               "leaders": _Key("ints", **_ID), "weights": _Key("floats", 0.0, 1.0)},
    "fit": {"paper_loss": _Key("float", **_WEIGHT),
            "samples": _Key("int", 0, _MAX_SAMPLES),
            "smoothness": _Key("float", **_WEIGHT),
            "smoothness_order": _Key("int", 1, 4),
            "reference": _Key("float", **_WEIGHT),
            "max_iterations": _Key("int", 1, _MAX_ITERATIONS),
            "linear_solver": _STR, "targets": _TABLES,
            "obstacle_weight": _Key("float", **_WEIGHT),
            "obstacle_buffer": _Key("float", **_DISTANCE),
            "obstacle_dt": _Key("float", 0.0, 10.0, "s", low_open=True),
            "feasibility_weight": _Key("float", **_WEIGHT),
            "feasibility_margin": _Key("float", 0.0, 0.5),
            "feasibility_dt": _Key("float", 0.0, 10.0, "s", low_open=True)},
    # [[obstacles]] (dcdc.obstacles): boxes, convex polytopes, walls with windows.
    "obstacles": {"type": _STR, "name": _STR, "min": _Key("vec3", **_POSITION),
                  "max": _Key("vec3", **_POSITION), "vertices": _Key("vec3s", **_POSITION),
                  "point": _Key("vec3", **_POSITION), "normal": _Key("vec3", -1e3, 1e3),
                  "thickness": _Key("float", 0.0, 1e3, "m", low_open=True),
                  "width": _Key("float", 0.0, _MAX_COORDINATE_M, "m", low_open=True),
                  "height": _Key("float", 0.0, _MAX_COORDINATE_M, "m", low_open=True),
                  "active": _Key("floats", **_TIME), "windows": _TABLES},
    "obstacles.windows": {"center": _Key("vec3", **_POSITION),
                          "width": _Key("float", 0.0, _MAX_COORDINATE_M, "m", low_open=True),
                          "height": _Key("float", 0.0, _MAX_COORDINATE_M, "m", low_open=True),
                          "polygon": _Key("vec3s", **_POSITION)},
    # [geofence]: a keep-in box, or a convex polygon (x, y) with floor and ceiling.
    "geofence": {"min": _Key("vec3", **_POSITION), "max": _Key("vec3", **_POSITION),
                 "polygon": _Key("vec2s", **_POSITION), "floor": _Key("float", **_POSITION),
                 "ceiling": _Key("float", **_POSITION)},
    # [vehicle]: a profile and overrides of its body and autopilot
    # (dcdc.profiles; the autopilot's own parameter names are checked by
    # the profile, each against its own range).
    "vehicle": {"profile": _STR, "layout": _STR, "file": _STR,
                _profiles.MARGIN_KEY: _Key("float", *_profiles.MARGIN_RANGE),
                **{k: _Key("vec3" if k in _profiles.VECTOR_KEYS else "float", low, high, unit)
                   for k, (low, high, unit, _) in _profiles.BODY_KEYS.items()},
                **{k: _Key("float", -1e6, 1e6)
                   for name in ("px4", "ardupilot") for k in _profiles.autopilot_keys(name)}},
    "fit.targets": {"agents": _Key("agents", **_ID), "time": _Key("float", **_TIME),
                    "window": _Key("floats", **_TIME), "samples": _Key("int", 2, _MAX_SAMPLES),
                    "positions": _Key("vec3s", **_POSITION),
                    "scale": _Key("vec3", -1e3, 1e3), "frame": _STR, "axes": _STR,
                    "weight": _Key("float", **_WEIGHT)},
}

# Defaults of the [fit] table (the objective's weights; see docs/scenario.md).
FIT_DEFAULTS = {"paper_loss": 1.0, "samples": 0, "smoothness": 1e-3, "smoothness_order": 2,
                "reference": 1e-3, "max_iterations": 200, "linear_solver": "auto"}

# [fit] keys of the obstacle penalty, written only for scenarios with
# obstacles or a geofence: its weight, the clearance it asks beyond delta +
# epsilon (m), and its time step (s).
OBSTACLE_FIT_DEFAULTS = {"obstacle_weight": 100.0, "obstacle_buffer": 0.25, "obstacle_dt": 0.1}

# [fit] keys of the vehicle-limit penalty (dcdc.plan.penalty_term),
# written only when its weight is set: the weight (0: off), the fraction of
# each limit it keeps clear, and its time step (s).
FEASIBILITY_FIT_DEFAULTS = {"feasibility_weight": 0.0, "feasibility_margin": 0.02,
                            "feasibility_dt": 0.25}

_REQUIRED = {
    "obstacles": ["type"],
    "fit.targets": ["agents"],
    "path": ["type"],
    "team": ["boundary_leaders", "core_leader"],
    "team.layers": ["agents", "beta_min", "beta_max"],
    "agents": ["id"],
}


class ScenarioError(ValueError):
    """A scenario file that cannot be used: the message names the file, the
    line (where it can be found), the key, the agent and the value."""


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, accepted wherever a file is."""
    folder = resources.files(_BUILTIN_PACKAGE)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


@dataclass
class Scenario:
    """A loaded, validated scenario.

    ``team`` is the validated :class:`dcdc.Team`; ``path`` the nominal path
    d(t) (ENU metres); the deformation weights are B-splines of ``degree``
    with ``control_points`` control points on ``[t0, tf]`` seconds;
    ``delta_m`` and ``epsilon_m`` are the safety assumptions (DESIGN.md §2).
    """

    name: str
    description: str
    team: _core.Team
    path: _core.Path
    t0: float
    tf: float
    degree: int
    control_points: int
    delta_m: float
    epsilon_m: float
    source: str
    data: dict[str, Any] = field(repr=False)
    text: str | None = field(default=None, repr=False)
    fit: dict[str, Any] = field(default_factory=dict, repr=False)
    vehicle: dict[str, Any] = field(default_factory=lambda: {"profile": "paper"}, repr=False)
    obstacles: list[_obstacles.Obstacle] = field(default_factory=list, repr=False)
    geofence: _obstacles.Geofence | None = field(default=None, repr=False)

    def profile(self) -> _profiles.Profile:
        """The [vehicle] table as a :class:`dcdc.profiles.Profile` (paper by default)."""
        overrides = {k: v for k, v in self.vehicle.items() if k != "profile"}
        return _profiles.profile(self.vehicle.get("profile", "paper"), overrides)

    @property
    def required_m(self) -> float:
        """Chebyshev distance two desired positions must keep: 2 (delta + epsilon)."""
        return 2.0 * (self.delta_m + self.epsilon_m)

    def basis(self) -> _core.BSplineBasis:
        return _core.BSplineBasis.uniform(self.degree, self.control_points, self.t0, self.tf)

    def deformation(self) -> _core.Deformation:
        """The layered forward map of this team on this path."""
        return _core.Deformation(self.team, self.path, self.basis())

    def to_toml(self) -> str:
        """The scenario as a TOML file that loads back to the same scenario
        (normalised: every key written out with its default)."""
        return dump_toml(self.data)

    def clearance_terms(self, start: np.ndarray | None = None) -> list:
        """The fit's obstacle and geofence penalties (for dcdc.plan.fit_options,
        which assembles the fit's objective), sampled every
        [fit] obstacle_dt seconds where the plan starting at `start` (the
        reference weights by default) comes within reach of needing them
        (dcdc.obstacles.clearance_terms)."""
        fit = {**OBSTACLE_FIT_DEFAULTS, **(self.fit or {})}
        d = self.deformation()
        params = d.reference_parameters() if start is None else start
        times = np.append(np.arange(self.t0, self.tf, fit["obstacle_dt"]), self.tf)
        positions = d.positions(params, times)
        # How far the fit may move an agent: the team's extent times the
        # alpha range, and a few metres for the followers' weights.
        offsets = positions - np.asarray(self.path.evaluate(times, 0)).reshape(len(times), 1, 3)
        spread = self.team.alpha_max - self.team.alpha_min
        reach = np.abs(offsets).max(axis=(0, 1)) * spread + 2.0
        return _obstacles.clearance_terms(self.obstacles, self.geofence, positions, times,
                                          self.delta_m + self.epsilon_m + fit["obstacle_buffer"],
                                          fit["obstacle_weight"], fit["obstacle_dt"], reach)


# ---------------------------------------------------------------- loading

def load_scenario(source: str | FilePath) -> Scenario:
    """Load a scenario from a TOML file, or a built-in one by name (``paper``)."""
    text, label, default_name = _read(source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{label}: not valid TOML: {error}") from None
    scenario = _Loader(text, label).build(data, default_name)
    scenario.text = text
    return scenario


def scenario_from_data(data: dict[str, Any], label: str = "<data>") -> Scenario:
    """Build a scenario from the dictionary form of a TOML file (the form
    ``tomllib.loads`` returns); errors name `label`."""
    scenario = _Loader("", label).build(data, data.get("name", "scenario"))
    scenario.text = scenario.to_toml()
    return scenario


def load_scenario_text(text: str, label: str = "<text>") -> Scenario:
    """Load a scenario from TOML text (e.g. one embedded in a plan file)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{label}: not valid TOML: {error}") from None
    scenario = _Loader(text, label).build(data, "scenario")
    scenario.text = text
    return scenario


def _read(source: str | FilePath) -> tuple[str, str, str]:
    """(text, label for messages, default name) of a file or built-in name."""
    if isinstance(source, str) and source in builtin_names():
        resource = resources.files(_BUILTIN_PACKAGE) / f"{source}.toml"
        return resource.read_text(encoding="utf-8"), f"built-in scenario '{source}'", source
    path = FilePath(source)
    if not path.exists():
        names = ", ".join(builtin_names())
        raise ScenarioError(
            f"{path}: no such scenario file (built-in scenarios: {names})")
    try:
        return path.read_text(encoding="utf-8"), str(path), path.stem
    except (OSError, UnicodeDecodeError) as error:
        raise ScenarioError(f"{path}: cannot read: {error}") from None


class _Loader:
    def __init__(self, text: str, label: str):
        self.lines = text.splitlines()
        self.label = label

    # -- error reporting
    def _line_of(self, section: str | None = None, key: str | None = None,
                 agent: int | None = None, index: int = 0) -> int | None:
        """Best-effort 1-based line of a key: inside the [[agents]] block of
        `agent`, or the `index`-th [section] / [[section]] table, or anywhere."""
        start, stop = 0, len(self.lines)
        if agent is not None:
            block = self._agent_block(agent)
            if block is None:
                return None
            start, stop = block
        elif section:
            header = re.compile(r"^\s*\[\[?\s*" + re.escape(section) + r"\s*\]\]?")
            starts = [n for n, line in enumerate(self.lines) if header.match(line)]
            if index >= len(starts):
                return None
            start = starts[index]
            stop = next((n for n in range(start + 1, len(self.lines))
                         if re.match(r"^\s*\[", self.lines[n])), len(self.lines))
        if key is None:
            return start + 1
        pattern = re.compile(r"^\s*" + re.escape(key) + r"\s*=")
        for n in range(start, stop):
            if pattern.match(self.lines[n]):
                return n + 1
        return start + 1 if (agent is not None or section) else None

    def _agent_block(self, agent: int) -> tuple[int, int] | None:
        headers = [n for n, line in enumerate(self.lines) if re.match(r"^\s*\[\[\s*agents\s*\]\]", line)]
        for k, start in enumerate(headers):
            stop = headers[k + 1] if k + 1 < len(headers) else len(self.lines)
            for n in range(start, stop):
                m = re.match(r"^\s*id\s*=\s*(-?\d+)", self.lines[n])
                if m and int(m.group(1)) == agent:
                    return start, stop
                if re.match(r"^\s*\[", self.lines[n]) and n != start:
                    break
        return None

    def fail(self, message: str, section: str | None = None, key: str | None = None,
             agent: int | None = None, index: int = 0) -> None:
        line = self._line_of(section, key, agent, index) if self.lines else None
        where = f"{self.label}:{line}" if line else self.label
        raise ScenarioError(f"{where}: {message}")

    # -- typed access
    def check_keys(self, table: dict[str, Any], section: str, where: str,
                   agent: int | None = None, index: int = 0) -> None:
        allowed = _SCHEMA[section]
        for key in table:
            if key not in allowed:
                hint = difflib.get_close_matches(key, allowed, n=1)
                suggestion = f"; did you mean '{hint[0]}'?" if hint else \
                    f"; known keys: {', '.join(sorted(allowed))}"
                self.fail(f"{where}: unknown key '{key}'{suggestion}", section or None, key, agent, index)
        for key in _REQUIRED.get(section, []):
            if key not in table:
                self.fail(f"{where}: missing required key '{key}'", section or None, None, agent, index)

    def take(self, table: dict[str, Any], key: str, section: str, where: str,
             default: Any = None, agent: int | None = None, index: int = 0) -> Any:
        """table[key] checked against its _SCHEMA entry (kind and range), or
        `default` when absent; a ScenarioError names file:line, key, agent
        and value otherwise."""
        if key not in table:
            return default
        spec = _SCHEMA[section][key]
        kind = spec.kind
        value = table[key]
        full = f"{where}.{key}" if where else key

        def fail(message: str) -> None:
            self.fail(message, section or None, key, agent, index)

        def bad(expected: str) -> None:
            fail(f"{full} must be {expected}, got {value!r}")

        def in_range(v: int | float) -> None:
            # Compared before any conversion: a TOML integer can exceed a
            # double's range (and the core's 32 bits).
            if not spec.allows(v):
                shown = f"{full} = {value!r}" if v is value else f"{full} = {value!r}: {v!r}"
                fail(f"{shown} must be {spec.describe()}")

        def number(v: Any) -> float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                bad("a number" if kind == "float" else "numbers")
            if isinstance(v, float) and not math.isfinite(v):
                fail(f"{full} = {value!r} is not finite")
            in_range(v)
            return float(v)

        def integer(v: Any) -> int:
            if isinstance(v, bool) or not isinstance(v, int):
                bad("an integer" if kind == "int" else
                    "a list of integers" if kind == "ints" else '"all" or a non-empty list of agent ids')
            in_range(v)
            return v

        if kind == "str":
            if not isinstance(value, str):
                bad("a string")
            return value
        if kind == "int":
            return integer(value)
        if kind == "float":
            return number(value)
        if kind == "ints":
            if not isinstance(value, list):
                bad("a list of integers")
            return [integer(v) for v in value]
        if kind == "floats":
            if not isinstance(value, list):
                bad("a list of numbers")
            return [number(v) for v in value]
        if kind == "vec3":
            if not isinstance(value, list) or len(value) != 3:
                bad("three numbers [x, y, z] in metres" if spec.unit == "m" else "three numbers [x, y, z]")
            return [number(v) for v in value]
        if kind == "vec3s":
            if not isinstance(value, list) or any(not isinstance(p, list) or len(p) != 3 for p in value):
                bad("a list of [x, y, z] points in metres")
            return [[number(v) for v in p] for p in value]
        if kind == "vec2s":
            if not isinstance(value, list) or any(not isinstance(p, list) or len(p) != 2 for p in value):
                bad("a list of [x, y] points in metres")
            return [[number(v) for v in p] for p in value]
        if kind == "agents":
            if value == "all":
                return "all"
            if not isinstance(value, list) or not value:
                bad('"all" or a non-empty list of agent ids')
            return [integer(v) for v in value]
        if kind in ("table", "array-of-tables"):
            if kind == "table" and not isinstance(value, dict):
                bad("a table")
            if kind == "array-of-tables" and (not isinstance(value, list) or
                                              any(not isinstance(v, dict) for v in value)):
                bad("an array of tables ([[...]])")
            return value
        raise AssertionError(kind)

    # -- building
    def build(self, data: dict[str, Any], default_name: str) -> Scenario:
        self.check_keys(data, "", "scenario")
        name = self.take(data, "name", "", "", default=None)
        description = self.take(data, "description", "", "", default="")
        for section in ("path", "team"):
            if section not in data:
                self.fail(f"missing required table [{section}]")
        path_table = self.take(data, "path", "", "")
        path, path_data, (p_t0, p_tf) = self._path(path_table)

        time_table = self.take(data, "time", "", "", default={})
        self.check_keys(time_table, "time", "time")
        t0 = self.take(time_table, "t0", "time", "time", default=p_t0)
        tf = self.take(time_table, "tf", "time", "time", default=p_tf)
        if not tf > t0:
            self.fail(f"time: tf = {tf} s must be after t0 = {t0} s", "time", "tf")
        if tf - t0 < MIN_DURATION_S:
            self.fail(f"time: tf - t0 = {tf - t0:g} s is too short: a plan lasts at least "
                      f"{MIN_DURATION_S:g} s (its derivatives grow as a power of 1 / duration)",
                      "time", "tf")
        if t0 < path.t0 or tf > path.tf:
            self.fail(f"time: [{t0}, {tf}] s is outside the path's [{path.t0}, {path.tf}] s",
                      "time", "tf")

        weights_table = self.take(data, "weights", "", "", default={})
        self.check_keys(weights_table, "weights", "weights")
        degree = self.take(weights_table, "degree", "weights", "weights", default=5)
        control_points = self.take(weights_table, "control_points", "weights", "weights", default=16)
        if control_points < degree + 1:
            self.fail(f"weights.control_points = {control_points} must be at least degree + 1 = "
                      f"{degree + 1}", "weights", "control_points")

        safety_table = self.take(data, "safety", "", "", default={})
        self.check_keys(safety_table, "safety", "safety")
        delta = self.take(safety_table, "delta", "safety", "safety", default=0.5)
        epsilon = self.take(safety_table, "epsilon", "safety", "safety", default=0.3)

        team, team_data, agents_data = self._team(data)
        fit_data = self._fit(data, team, t0, tf, control_points)
        vehicle_data = self._vehicle(data)
        obstacles, obstacles_data = self._obstacles(data, t0, tf)
        geofence, geofence_data = self._geofence(data)
        if not obstacles_data and geofence_data is None:
            for key in OBSTACLE_FIT_DEFAULTS:
                fit_data.pop(key, None)
        if fit_data["feasibility_weight"] == 0:
            for key in FEASIBILITY_FIT_DEFAULTS:
                fit_data.pop(key, None)

        normalised = {
            "name": name or default_name,
            "description": description,
            "path": path_data,
            "time": {"t0": t0, "tf": tf},
            "weights": {"degree": degree, "control_points": control_points},
            "safety": {"delta": delta, "epsilon": epsilon},
            "team": team_data,
            "agents": agents_data,
            "fit": fit_data,
            "vehicle": vehicle_data,
        }
        if obstacles_data:
            normalised["obstacles"] = obstacles_data
        if geofence_data is not None:
            normalised["geofence"] = geofence_data
        return Scenario(
            name=normalised["name"], description=description, team=team, path=path,
            t0=t0, tf=tf, degree=degree, control_points=control_points, delta_m=delta,
            epsilon_m=epsilon, source=self.label, data=normalised, fit=fit_data,
            vehicle=vehicle_data, obstacles=obstacles, geofence=geofence)

    def _obstacles(self, data: dict[str, Any], t0: float, tf: float):
        """[[obstacles]]: normalised tables and their geometry."""
        out, built = [], []
        window_index = 0
        for k, table in enumerate(self.take(data, "obstacles", "", "", default=[])):
            where = f"obstacles[{k}]"
            self.check_keys(table, "obstacles", where, index=k)

            def get(key: str, default: Any = None) -> Any:
                return self.take(table, key, "obstacles", where, default=default, index=k)

            kind = get("type")
            needs = {"box": ("min", "max"), "polytope": ("vertices",),
                     "wall": ("point", "normal", "thickness")}
            if kind not in needs:
                self.fail(f"{where}.type must be one of box, polytope, wall, got {kind!r}",
                          "obstacles", "type", index=k)
            allowed = {"type", "name", "active", *needs[kind]} | (
                {"width", "height", "windows"} if kind == "wall" else set())
            for key in table:
                if key not in allowed:
                    self.fail(f"{where}: '{key}' does not apply to a {kind} (its keys: "
                              f"{', '.join(sorted(allowed))})", "obstacles", key, index=k)
            spec: dict[str, Any] = {"type": kind}
            if "name" in table:
                spec["name"] = get("name")
            for key in needs[kind]:
                if key not in table:
                    self.fail(f"{where}: a {kind} needs '{key}'", "obstacles", index=k)
                spec[key] = get(key)
            for key in ("width", "height"):
                if key in table:
                    spec[key] = get(key)
            if kind == "box" and not all(a < b for a, b in zip(spec["min"], spec["max"])):
                self.fail(f"{where}: min {spec['min']} must be below max {spec['max']} on every axis",
                          "obstacles", "max", index=k)
            if kind == "wall" and not any(spec["normal"]):
                self.fail(f"{where}.normal must not be zero", "obstacles", "normal", index=k)
            if "active" in table:
                active = get("active")
                if len(active) != 2 or not active[0] <= active[1]:
                    self.fail(f"{where}.active must be [start, end] seconds with start <= end, "
                              f"got {active}", "obstacles", "active", index=k)
                spec["active"] = active
            windows = self.take(table, "windows", "obstacles", where, default=[], index=k)
            if windows:
                spec["windows"] = []
            for j, window in enumerate(windows):
                wwhere = f"{where}.windows[{j}]"
                self.check_keys(window, "obstacles.windows", wwhere, index=window_index)

                def wget(key: str) -> Any:
                    return self.take(window, key, "obstacles.windows", wwhere, index=window_index)

                if ("polygon" in window) == ("center" in window):
                    self.fail(f"{wwhere}: give a 'polygon' or a 'center' with 'width' and 'height'",
                              "obstacles.windows", index=window_index)
                if "polygon" in window:
                    if "width" in window or "height" in window:
                        self.fail(f"{wwhere}: a polygon window takes no width or height",
                                  "obstacles.windows", index=window_index)
                    spec["windows"].append({"polygon": wget("polygon")})
                else:
                    for key in ("width", "height"):
                        if key not in window:
                            self.fail(f"{wwhere}: a rectangular window needs '{key}'",
                                      "obstacles.windows", index=window_index)
                    spec["windows"].append({key: wget(key) for key in ("center", "width", "height")})
                window_index += 1
            try:
                built.append(_obstacles.build_obstacle(k, spec))
            except _obstacles.GeometryError as e:
                self.fail(f"{where} ({kind}): {e}", "obstacles", index=k)
            out.append(spec)
        return built, out

    def _geofence(self, data: dict[str, Any]):
        if "geofence" not in data:
            return None, None
        table = self.take(data, "geofence", "", "")
        self.check_keys(table, "geofence", "geofence")

        def get(key: str) -> Any:
            return self.take(table, key, "geofence", "geofence")

        if "polygon" in table:
            keys = ("polygon", "floor", "ceiling")
        else:
            keys = ("min", "max")
        for key in table:
            if key not in keys:
                self.fail(f"geofence: '{key}' does not go with "
                          f"{'a polygon' if 'polygon' in table else 'a box (min, max)'}; give "
                          f"{', '.join(keys)}", "geofence", key)
        for key in keys:
            if key not in table:
                self.fail(f"geofence: missing '{key}' (a box has min and max; a polygon has "
                          "polygon, floor and ceiling)", "geofence")
        spec = {key: get(key) for key in keys}
        if "min" in spec and not all(a < b for a, b in zip(spec["min"], spec["max"])):
            self.fail(f"geofence: min {spec['min']} must be below max {spec['max']} on every axis",
                      "geofence", "max")
        if "floor" in spec and not spec["floor"] < spec["ceiling"]:
            self.fail(f"geofence: floor {spec['floor']} m must be below ceiling {spec['ceiling']} m",
                      "geofence", "ceiling")
        try:
            return _obstacles.build_geofence(spec), spec
        except _obstacles.GeometryError as e:
            self.fail(f"geofence: {e}", "geofence")

    def _vehicle(self, data: dict[str, Any]) -> dict[str, Any]:
        table = self.take(data, "vehicle", "", "", default={})
        self.check_keys(table, "vehicle", "vehicle")
        if "file" in table:  # a [vehicle] table of its own file (dcdc calibrate's), under this one's keys
            table = {**self._vehicle_file(self.take(table, "file", "vehicle", "vehicle")),
                     **{k: v for k, v in table.items() if k != "file"}}
        name = self.take(table, "profile", "vehicle", "vehicle", default="paper")
        if name not in _profiles.NAMES:
            self.fail(f"vehicle.profile must be one of {', '.join(_profiles.NAMES)}, got {name!r}",
                      "vehicle", "profile")
        out: dict[str, Any] = {"profile": name}
        allowed = _profiles.keys(name)
        for key in table:
            if key == "profile":
                continue
            if key not in allowed:
                self.fail(f"vehicle.{key} is not a parameter of the {name!r} profile", "vehicle", key)
            out[key] = self.take(table, key, "vehicle", "vehicle")
        try:
            _profiles.profile(name, {k: v for k, v in out.items() if k != "profile"})
        except ValueError as error:
            bad = next((k for k in out if k in str(error)), None)
            self.fail(str(error), "vehicle", bad)
        return out

    def _vehicle_file(self, name: str) -> dict[str, Any]:
        """The checked [vehicle] table of `name`, relative to this scenario's
        folder (the working folder for a built-in or text scenario)."""
        path = FilePath(name)
        here = FilePath(self.label)
        if not path.is_absolute() and here.is_file():
            path = here.parent / path
        try:
            text = path.read_text(encoding="utf-8")
            data = tomllib.loads(text)
        except OSError as error:
            self.fail(f"vehicle.file {name!r}: cannot read {path}: {error.strerror or error}", "vehicle", "file")
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
            self.fail(f"vehicle.file {name!r}: {path} is not valid TOML: {error}", "vehicle", "file")
        loader = _Loader(text, str(path))
        if not isinstance(data.get("vehicle"), dict) or set(data) != {"vehicle"}:
            loader.fail("a vehicle file holds one [vehicle] table and nothing else")
        if "file" in data["vehicle"]:
            loader.fail("vehicle.file cannot name another file from a vehicle file", "vehicle", "file")
        return loader._vehicle(data)

    def _path(self, table: dict[str, Any]):
        self.check_keys(table, "path", "path")
        kind = self.take(table, "type", "path", "path")
        if kind == "ellipse":
            allowed = {"type", "a", "b", "period", "center", "phase"}
            for key in table:
                if key not in allowed:
                    self.fail(f"path: key '{key}' does not apply to an ellipse "
                              f"(keys: {', '.join(sorted(allowed))})", "path", key)
            for key in ("a", "b", "period"):
                if key not in table:
                    self.fail(f"path: an ellipse needs '{key}'", "path")
            a = self.take(table, "a", "path", "path")
            b = self.take(table, "b", "path", "path")
            period = self.take(table, "period", "path", "path")
            center = self.take(table, "center", "path", "path", default=[0.0, 0.0, 0.0])
            phase = self.take(table, "phase", "path", "path", default=0.0)
            # The ellipse is periodic: define it on [0, period] and let [time] choose.
            try:
                path = _core.EllipsePath(a, b, period, np.array(center), 0.0, period, phase)
            except ValueError as error:
                self.fail(str(error), "path")
            data = {"type": "ellipse", "a": a, "b": b, "period": period, "center": center,
                    "phase": phase}
            return path, data, (0.0, period)
        if kind == "waypoints":
            allowed = {"type", "times", "points"}
            for key in table:
                if key not in allowed:
                    self.fail(f"path: key '{key}' does not apply to waypoints "
                              f"(keys: {', '.join(sorted(allowed))})", "path", key)
            for key in ("times", "points"):
                if key not in table:
                    self.fail(f"path: a waypoint path needs '{key}'", "path")
            times = self.take(table, "times", "path", "path")
            points = self.take(table, "points", "path", "path")
            if len(times) != len(points):
                self.fail(f"path: {len(times)} times but {len(points)} points", "path", "points")
            try:
                path = _core.WaypointPath(np.array(times, dtype=float),
                                          np.array(points, dtype=float).reshape(-1, 3))
            except ValueError as error:
                self.fail(f"path: {error}", "path", "times")
            return path, {"type": "waypoints", "times": times, "points": points}, (times[0], times[-1])
        self.fail(f"path.type must be 'ellipse' or 'waypoints', got {kind!r}", "path", "type")

    def _team(self, data: dict[str, Any]):
        table = self.take(data, "team", "", "")
        self.check_keys(table, "team", "team")
        boundary = self.take(table, "boundary_leaders", "team", "team")
        core = self.take(table, "core_leader", "team", "team")
        alpha_min = self.take(table, "alpha_min", "team", "team", default=0.5)
        alpha_max = self.take(table, "alpha_max", "team", "team", default=1.0)
        tolerance = self.take(table, "reach_tolerance", "team", "team", default=1e-3)
        layers_data = []
        layers = []
        for k, layer in enumerate(self.take(table, "layers", "team", "team", default=[])):
            where = f"team.layers[{k}] (layer {k + 2})"
            self.check_keys(layer, "team.layers", where, index=k)
            agents = self.take(layer, "agents", "team.layers", where, index=k)
            lo = self.take(layer, "beta_min", "team.layers", where, index=k)
            hi = self.take(layer, "beta_max", "team.layers", where, index=k)
            layers.append(_core.LayerSpec(agents, lo, hi))
            layers_data.append({"agents": agents, "beta_min": lo, "beta_max": hi})
        if "agents" not in data:
            self.fail("missing the [[agents]] entries")
        agent_specs = []
        agents_data = []
        for k, entry in enumerate(self.take(data, "agents", "", "")):
            where = f"agents[{k}]"
            agent = entry.get("id") if isinstance(entry.get("id"), int) else None
            if agent is not None:
                where = f"agents[{k}] (agent {agent})"
            self.check_keys(entry, "agents", where, agent)
            agent_id = self.take(entry, "id", "agents", where, agent=agent)
            reference = self.take(entry, "reference", "agents", where, agent=agent)
            leaders = self.take(entry, "leaders", "agents", where, default=[], agent=agent)
            weights = self.take(entry, "weights", "agents", where, default=[], agent=agent)
            agent_specs.append(_core.AgentSpec(
                agent_id, None if reference is None else np.array(reference), leaders, weights))
            item: dict[str, Any] = {"id": agent_id}
            if reference is not None:
                item["reference"] = reference
            if leaders:
                item["leaders"] = leaders
            if weights:
                item["weights"] = weights
            agents_data.append(item)
        spec = _core.TeamSpec(agent_specs, boundary, core, layers, alpha_min, alpha_max, tolerance)
        try:
            team = _core.Team(spec)
        except _core.TeamError as error:
            self._team_error(error)
        team_data = {"boundary_leaders": boundary, "core_leader": core, "alpha_min": alpha_min,
                     "alpha_max": alpha_max, "reach_tolerance": tolerance, "layers": layers_data}
        return team, team_data, agents_data

    def _fit(self, data: dict[str, Any], team: _core.Team, t0: float, tf: float,
             control_points: int) -> dict[str, Any]:
        table = self.take(data, "fit", "", "", default={})
        self.check_keys(table, "fit", "fit")
        out: dict[str, Any] = {}
        for key, default in {**FIT_DEFAULTS, **OBSTACLE_FIT_DEFAULTS, **FEASIBILITY_FIT_DEFAULTS}.items():
            out[key] = self.take(table, key, "fit", "fit", default=default)
        if out["smoothness"] > 0 and out["smoothness_order"] >= control_points:
            self.fail(f"fit.smoothness_order = {out['smoothness_order']} needs more than that many "
                      f"control points (weights.control_points = {control_points})", "fit",
                      "smoothness_order")
        solvers = ("auto", "lowrank", "dense_qr", "dense_normal_cholesky")
        if out["linear_solver"] not in solvers:
            self.fail(f"fit.linear_solver = {out['linear_solver']!r} is not one of "
                      f"{', '.join(solvers)}", "fit", "linear_solver")
        targets = []
        ids = set(team.agent_ids)
        for k, target in enumerate(self.take(table, "targets", "fit", "fit", default=[])):
            where = f"fit.targets[{k}]"
            self.check_keys(target, "fit.targets", where, index=k)
            t = {"agents": self.take(target, "agents", "fit.targets", where, index=k)}
            if t["agents"] != "all":
                for agent in t["agents"]:
                    if agent not in ids:
                        self.fail(f"{where}.agents: agent {agent} is not in the team", "fit.targets",
                                  "agents", index=k)
            has_time, has_window = "time" in target, "window" in target
            if has_time == has_window:
                self.fail(f"{where}: give exactly one of 'time' (s) or 'window' ([start, end] s)",
                          "fit.targets", index=k)
            if has_time:
                if "samples" in target:
                    self.fail(f"{where}: 'samples' applies to a 'window', not a single 'time'",
                              "fit.targets", "samples", index=k)
                time = self.take(target, "time", "fit.targets", where, index=k)
                t["window"] = [time, time]
                t["samples"] = 1
            else:
                window = self.take(target, "window", "fit.targets", where, index=k)
                if len(window) != 2 or not window[0] < window[1]:
                    self.fail(f"{where}.window must be [start, end] with start < end, got {window}",
                              "fit.targets", "window", index=k)
                t["window"] = window
                t["samples"] = self.take(target, "samples", "fit.targets", where, index=k, default=11)
            if t["window"][0] < t0 or t["window"][1] > tf:
                self.fail(f"{where}: time {t['window']} s is outside the scenario's [{t0}, {tf}] s",
                          "fit.targets", "window" if has_window else "time", index=k)
            has_positions, has_scale = "positions" in target, "scale" in target
            if has_positions == has_scale:
                self.fail(f"{where}: give exactly one of 'positions' or 'scale'", "fit.targets", index=k)
            count = len(team.agent_ids) if t["agents"] == "all" else len(t["agents"])
            if has_positions:
                t["positions"] = self.take(target, "positions", "fit.targets", where, index=k)
                if len(t["positions"]) not in (1, count):
                    self.fail(f"{where}.positions: {len(t['positions'])} positions for {count} "
                              f"agents (give one, or one per agent)", "fit.targets", "positions", index=k)
            else:
                t["scale"] = self.take(target, "scale", "fit.targets", where, index=k)
            t["frame"] = self.take(target, "frame", "fit.targets", where, index=k, default="relative")
            if t["frame"] not in ("relative", "absolute"):
                self.fail(f"{where}.frame must be 'relative' (to d(t)) or 'absolute', got "
                          f"{t['frame']!r}", "fit.targets", "frame", index=k)
            if has_scale and t["frame"] != "relative":
                self.fail(f"{where}: 'scale' targets are relative to d(t)", "fit.targets", "frame", index=k)
            t["axes"] = self.take(target, "axes", "fit.targets", where, index=k, default="xyz")
            if not t["axes"] or any(a not in "xyz" for a in t["axes"]):
                self.fail(f"{where}.axes must be letters of 'xyz', got {t['axes']!r}",
                          "fit.targets", "axes", index=k)
            t["weight"] = self.take(target, "weight", "fit.targets", where, index=k, default=1.0)
            targets.append(t)
        out["targets"] = targets
        return out

    def _team_error(self, error: _core.TeamError) -> None:
        """Re-raise a C++ TeamError at the best line: the agent's block (its
        reference, leaders or weights, else its id), else the team table."""
        agent = getattr(error, "agent", 0)
        key = getattr(error, "key", "")
        if agent and self._agent_block(agent) is not None:
            if key in ("beta_min", "beta_max"):
                key = "leaders"
            self.fail(str(error), key=key if key in ("reference", "leaders", "weights") else "id",
                      agent=agent)
        if key in ("layers", "beta_min", "beta_max"):
            m = re.search(r"\blayer (\d+)", str(error))
            index = int(m.group(1)) - 2 if m and int(m.group(1)) >= 2 else 0
            self.fail(str(error), "team.layers", None if key == "layers" else key, index=index)
        if key in ("boundary_leaders", "core_leader", "alpha_min", "alpha_max", "reach_tolerance"):
            self.fail(str(error), "team", key)
        self.fail(str(error))


# ---------------------------------------------------------------- writing

def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        out = []
        for ch in v:
            if ch == "\\" or ch == '"':
                out.append("\\" + ch)
            elif ord(ch) < 0x20 or ord(ch) == 0x7F:
                out.append(f"\\u{ord(ch):04x}")
            else:
                out.append(ch)
        return '"' + "".join(out) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


_COMMENTS = {
    ("path", "a"): "m, semi-axis along x (east)",
    ("path", "b"): "m, semi-axis along y (north)",
    ("path", "period"): "s, one lap",
    ("path", "center"): "m, ENU centre of the ellipse",
    ("path", "phase"): "rad",
    ("path", "times"): "s",
    ("path", "points"): "m, ENU",
    ("time", "t0"): "s",
    ("time", "tf"): "s",
    ("weights", "degree"): "B-spline degree of every alpha and beta",
    ("weights", "control_points"): "per weight",
    ("safety", "delta"): "m, per-axis tracking error bound",
    ("safety", "epsilon"): "m, half-side of each vehicle's box",
    ("team", "reach_tolerance"): "m",
}


def dump_toml(data: dict[str, Any]) -> str:
    """Write the normalised scenario dictionary as commented TOML."""
    out = [f"name = {_value(data['name'])}", f"description = {_value(data['description'])}"]
    for section in ("path", "time", "weights", "safety"):
        out += ["", f"[{section}]"]
        for key, value in data[section].items():
            comment = _COMMENTS.get((section, key))
            line = f"{key} = {_value(value)}"
            out.append(f"{line:<28} # {comment}" if comment else line)
    team = data["team"]
    out += ["", "[team]"]
    for key in ("boundary_leaders", "core_leader", "alpha_min", "alpha_max", "reach_tolerance"):
        comment = _COMMENTS.get(("team", key))
        line = f"{key} = {_value(team[key])}"
        out.append(f"{line:<28} # {comment}" if comment else line)
    for k, layer in enumerate(team["layers"]):
        out += ["", f"[[team.layers]]  # layer {k + 2}"]
        for key in ("agents", "beta_min", "beta_max"):
            out.append(f"{key} = {_value(layer[key])}")
    for agent in data["agents"]:
        out += ["", "[[agents]]"]
        for key, value in agent.items():
            out.append(f"{key} = {_value(value)}")
    vehicle = data.get("vehicle")
    if vehicle and vehicle != {"profile": "paper"}:
        out += ["", "[vehicle]"]
        for key, value in vehicle.items():
            out.append(f"{key} = {_value(value)}")
    fit = data.get("fit")
    if fit:
        out += ["", "[fit]"]
        for key in [*FIT_DEFAULTS, *OBSTACLE_FIT_DEFAULTS, *FEASIBILITY_FIT_DEFAULTS]:
            if key in fit:
                out.append(f"{key} = {_value(fit[key])}")
        for target in fit["targets"]:
            out += ["", "[[fit.targets]]"]
            t = dict(target)
            if t["samples"] == 1 and t["window"][0] == t["window"][1]:
                out.append(f"time = {_value(t['window'][0])}")
            else:
                out.append(f"window = {_value(t['window'])}")
                out.append(f"samples = {_value(t['samples'])}")
            for key in ("agents", "positions", "scale", "frame", "axes", "weight"):
                if key in t:
                    out.append(f"{key} = {_value(t[key])}")
    for spec in data.get("obstacles", []):
        out += ["", "[[obstacles]]"]
        for key, value in spec.items():
            if key != "windows":
                out.append(f"{key} = {_value(value)}")
        for window in spec.get("windows", []):
            out += ["", "[[obstacles.windows]]"]
            for key, value in window.items():
                out.append(f"{key} = {_value(value)}")
    if "geofence" in data:
        out += ["", "[geofence]"]
        for key, value in data["geofence"].items():
            out.append(f"{key} = {_value(value)}")
    return "\n".join(out) + "\n"
