"""Scenario files: the team, its bounds, the path, the weights' splines and
the safety parameters, in TOML (DESIGN.md §4). The paper's scenario is built
in under the name ``paper``; ``dcdc scenario paper`` prints it.

Every key, its unit and its default is listed in ``docs/scenario.md``. Bad
input raises :class:`ScenarioError` naming the file, the line where it can be
found, the key, the agent and the value.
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

_BUILTIN_PACKAGE = "dcdc.scenarios"

# Schema: section -> {key: kind}; kinds are checked by _take().
_SCHEMA: dict[str, dict[str, str]] = {
    "": {"name": "str", "description": "str", "path": "table", "time": "table",
         "weights": "table", "safety": "table", "team": "table", "agents": "array-of-tables"},
    "path": {"type": "str", "a": "float", "b": "float", "period": "float", "center": "vec3",
             "phase": "float", "times": "floats", "points": "vec3s"},
    "time": {"t0": "float", "tf": "float"},
    "weights": {"degree": "int", "control_points": "int"},
    "safety": {"delta": "float", "epsilon": "float"},
    "team": {"boundary_leaders": "ints", "core_leader": "int", "alpha_min": "float",
             "alpha_max": "float", "reach_tolerance": "float", "layers": "array-of-tables"},
    "team.layers": {"agents": "ints", "beta_min": "float", "beta_max": "float"},
    "agents": {"id": "int", "reference": "vec3", "leaders": "ints", "weights": "floats"},
}

_REQUIRED = {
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
                 agent: int | None = None) -> int | None:
        """Best-effort 1-based line of a key: inside the [[agents]] block of
        `agent`, or the [section] table, or anywhere."""
        start, stop = 0, len(self.lines)
        if agent is not None:
            block = self._agent_block(agent)
            if block is None:
                return None
            start, stop = block
        elif section:
            header = re.compile(r"^\s*\[\[?\s*" + re.escape(section) + r"\s*\]\]?")
            for n, line in enumerate(self.lines):
                if header.match(line):
                    start = n
                    break
            else:
                return None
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
             agent: int | None = None) -> None:
        line = self._line_of(section, key, agent) if self.lines else None
        where = f"{self.label}:{line}" if line else self.label
        raise ScenarioError(f"{where}: {message}")

    # -- typed access
    def check_keys(self, table: dict[str, Any], section: str, where: str,
                   agent: int | None = None) -> None:
        allowed = _SCHEMA[section]
        for key in table:
            if key not in allowed:
                hint = difflib.get_close_matches(key, allowed, n=1)
                suggestion = f"; did you mean '{hint[0]}'?" if hint else \
                    f"; known keys: {', '.join(sorted(allowed))}"
                self.fail(f"{where}: unknown key '{key}'{suggestion}", section or None, key, agent)
        for key in _REQUIRED.get(section, []):
            if key not in table:
                self.fail(f"{where}: missing required key '{key}'", section or None, None, agent)

    def take(self, table: dict[str, Any], key: str, section: str, where: str,
             default: Any = None, agent: int | None = None) -> Any:
        if key not in table:
            return default
        kind = _SCHEMA[section][key]
        value = table[key]
        full = f"{where}.{key}" if where else key

        def bad(expected: str) -> None:
            self.fail(f"{full} must be {expected}, got {value!r}", section or None, key, agent)

        def number(v: Any) -> float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                bad("a number" if kind == "float" else "numbers")
            if not math.isfinite(v):
                self.fail(f"{full} = {value!r} is not finite", section or None, key, agent)
            return float(v)

        if kind == "str":
            if not isinstance(value, str):
                bad("a string")
            return value
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                bad("an integer")
            return value
        if kind == "float":
            return number(value)
        if kind == "ints":
            if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, int) for v in value):
                bad("a list of integers")
            return list(value)
        if kind == "floats":
            if not isinstance(value, list):
                bad("a list of numbers")
            return [number(v) for v in value]
        if kind == "vec3":
            if not isinstance(value, list) or len(value) != 3:
                bad("three numbers [x, y, z] in metres")
            return [number(v) for v in value]
        if kind == "vec3s":
            if not isinstance(value, list) or any(not isinstance(p, list) or len(p) != 3 for p in value):
                bad("a list of [x, y, z] points in metres")
            return [[number(v) for v in p] for p in value]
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
        if t0 < path.t0 or tf > path.tf:
            self.fail(f"time: [{t0}, {tf}] s is outside the path's [{path.t0}, {path.tf}] s",
                      "time", "tf")

        weights_table = self.take(data, "weights", "", "", default={})
        self.check_keys(weights_table, "weights", "weights")
        degree = self.take(weights_table, "degree", "weights", "weights", default=5)
        control_points = self.take(weights_table, "control_points", "weights", "weights", default=16)
        if not 1 <= degree <= 15:
            self.fail(f"weights.degree = {degree} must be in 1..15", "weights", "degree")
        if control_points < degree + 1:
            self.fail(f"weights.control_points = {control_points} must be at least degree + 1 = "
                      f"{degree + 1}", "weights", "control_points")

        safety_table = self.take(data, "safety", "", "", default={})
        self.check_keys(safety_table, "safety", "safety")
        delta = self.take(safety_table, "delta", "safety", "safety", default=0.5)
        epsilon = self.take(safety_table, "epsilon", "safety", "safety", default=0.3)
        for key, value in (("delta", delta), ("epsilon", epsilon)):
            if value < 0:
                self.fail(f"safety.{key} = {value} m must not be negative", "safety", key)

        team, team_data, agents_data = self._team(data)

        normalised = {
            "name": name or default_name,
            "description": description,
            "path": path_data,
            "time": {"t0": t0, "tf": tf},
            "weights": {"degree": degree, "control_points": control_points},
            "safety": {"delta": delta, "epsilon": epsilon},
            "team": team_data,
            "agents": agents_data,
        }
        return Scenario(
            name=normalised["name"], description=description, team=team, path=path,
            t0=t0, tf=tf, degree=degree, control_points=control_points, delta_m=delta,
            epsilon_m=epsilon, source=self.label, data=normalised)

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
            self.check_keys(layer, "team.layers", where)
            agents = self.take(layer, "agents", "team.layers", where)
            lo = self.take(layer, "beta_min", "team.layers", where)
            hi = self.take(layer, "beta_max", "team.layers", where)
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
            self.fail(str(error), "team.layers", None if key == "layers" else key)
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
        escaped = v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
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
    return "\n".join(out) + "\n"
