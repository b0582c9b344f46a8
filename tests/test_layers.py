"""The house's layers: the import graph of python/dcdc and sitl/dcdc_sitl,
read from the source with ast, has no cycle, and every import points down
the declared layer order (DESIGN.md §3: data flows one way).

The graph. Every ``import`` and ``from ... import`` statement counts, at
module level and inside functions alike: a lazy import is still a
dependency, it only runs later. Relative imports are resolved; ``from P
import x`` is an edge to the module ``P.x`` when there is one, else to
``P``. A package's ``__init__`` is the package's own node (``dcdc.mavlink``
is dcdc/mavlink/__init__.py). Importing ``a.b.c`` also runs the
``__init__`` of ``a.b`` and ``a``, so an edge into ``a.b.c`` adds edges into
those packages too, except the packages the importer is itself inside
(their ``__init__`` has already run by then). Edges into ``dcdc._core``, the
compiled core, are left out: it imports nothing of the house.

The root ``dcdc`` re-exports names from the layers lazily (PEP 562,
``importlib``), so its node has no edge into them. That hides nothing: the
root is in the top layer, which nothing below may import, so no cycle can
pass through it; and no other file of the house imports dynamically
(asserted below).

The order. LAYERS lists groups of modules from the bottom up; a module
belongs to the entry of its longest matching name (an entry names a module
and everything inside it). A module may import modules of lower layers, and
modules of its own entry (the files of one package). TOP holds the commands
and what composes the whole chain (the CLI, the main job, the report, the
figures, campaigns, the bridge's and the harness's commands): they may
import anything, each other included; only the cycle check binds them.
A new module must be placed in a layer (the test says which is missing).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = {"dcdc": REPO / "python" / "dcdc", "dcdc_sitl": REPO / "sitl" / "dcdc_sitl"}
COMPILED = {"dcdc._core"}

# Bottom first. Derived from the code: each entry imports only entries above
# it in this list (and its own files).
LAYERS: list[tuple[str, ...]] = [
    # What a scenario is made of (vehicle profiles and their limits, obstacles),
    # the wire (frames, MAVLink framing, the autopilots' protocol), JSON-safe values.
    ("dcdc.profiles", "dcdc.obstacles", "dcdc.mavlink.frames", "dcdc.mavlink.wire",
     "dcdc.mavlink.px4", "dcdc.mavlink.clock", "dcdc.mavlink.tracking", "dcdc_sitl.clock",
     "dcdc.jsonsafe", "dcdc.mavlink.progress", "dcdc.mavlink.assurance", "dcdc.confidence",
     "dcdc.threads"),
    # The scenario; beside it, what needs only the bottom: calibration of
    # profiles from logs, the bridge's links, the harness's vehicles.
    ("dcdc.scenario", "dcdc.calibration", "dcdc.mavlink", "dcdc.mavlink.link",
     "dcdc_sitl.vehicle"),
    # What needs a scenario only: generated teams, the bounds certificate (a
    # property of the team) with the certify-after-fit policy. The harness.
    # Profiles calibrated from the user's logs (replayed with dcdc.calibration);
    # the prediction's model margin.
    ("dcdc.generate", "dcdc.bounds", "dcdc_sitl.harness", "dcdc.calibrate", "dcdc.margin"),
    # The fit (its objective assembled from the scenario) and the plan.
    ("dcdc.plan",),
    ("dcdc.retime",),
    # What a plan is checked and flown with, and the mission built on it.
    ("dcdc.feasibility", "dcdc.simulate", "dcdc.mission"),
    # The prediction: a plan's lead-in, plan and lead-out (the mission's own
    # legs) or a whole mission, flown as the bridge flies it.
    ("dcdc.predict",),
    # The bridge flies a mission (built and certified at flight time, lazily:
    # importing it loads none of that). Show files in and out: written from a
    # mission, read into its certificate.
    ("dcdc.mavlink.bridge", "dcdc.show"),
    # Real flights against the prediction of the mission the bridge flew from
    # their homes, with its options (a profile's model margin).
    ("dcdc.flights",),
]
# Anything may import these and nothing below may: the commands and what
# composes the whole chain. The package roots name only themselves (their
# __init__), not the modules inside them.
TOP: tuple[str, ...] = ("dcdc", "dcdc.__main__", "dcdc.cli", "dcdc.run", "dcdc.report",
                        "dcdc.figures", "dcdc.campaign", "dcdc.mavlink.cli", "dcdc.mavlink.__main__",
                        "dcdc_sitl", "dcdc_sitl.cli", "dcdc_sitl.__main__")
# The only file that may import by name at run time (importlib): the root's
# lazy re-exports.
DYNAMIC_IMPORTS_ALLOWED = {"dcdc"}


@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    where: str   # file:line
    how: str     # "import", "lazy import" (inside a function or class), "package of X"

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}  ({self.how}, {self.where})"


def _modules(packages: dict[str, Path]) -> dict[str, tuple[Path, bool]]:
    """Every module of the packages: dotted name -> (file, is a package)."""
    found = {}
    for package, root in packages.items():
        for path in sorted(root.rglob("*.py")):
            parts = [package, *path.relative_to(root).with_suffix("").parts]
            is_package = parts[-1] == "__init__"
            if is_package:
                parts.pop()
            found[".".join(parts)] = (path, is_package)
    return found


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _imports(module: str, path: Path, is_package: bool, modules):
    """(target, line, lazy) of every import statement of the file, targets
    resolved to dotted names (of the house or not)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if is_package else module.rpartition(".")[0]
    lazy_lines = {node.lineno for scope in ast.walk(tree)
                  if isinstance(scope, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                  for node in ast.walk(scope) if isinstance(node, (ast.Import, ast.ImportFrom))}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                assert node.level - 1 < len(base), f"{path}:{node.lineno}: relative import beyond the top"
                base = base[:len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            targets = []
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                targets.append(sub if sub in modules or sub in COMPILED else source)
        else:
            continue
        for target in targets:
            yield target, node.lineno, node.lineno in lazy_lines


def _edges(packages: dict[str, Path] = PACKAGES) -> list[Edge]:
    modules = _modules(packages)
    edges = []
    for module, (path, is_package) in modules.items():
        where_file = path.relative_to(packages[module.split(".")[0]].parent)
        for target, line, lazy in _imports(module, path, is_package, modules):
            if target.split(".")[0] not in packages or target in COMPILED:
                continue
            where = f"{where_file}:{line}"
            assert target in modules, f"{where}: imports {target}, which is no module of the house"
            if target != module:
                edges.append(Edge(module, target, where, "lazy import" if lazy else "import"))
            inside = {*_ancestors(module), module}
            for package in _ancestors(target):
                if package not in inside:
                    edges.append(Edge(module, package, where, f"package of {target}"))
    return edges


def _cycles(edges: list[Edge]) -> list[tuple[list[str], list[Edge]]]:
    """Each strongly connected component of more than one module (Tarjan):
    its modules, and its shortest cycle through the first of them as the
    list of its edges."""
    out: dict[str, list[Edge]] = {}
    for e in edges:
        out.setdefault(e.source, []).append(e)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(v: str) -> None:  # the house is a few dozen modules deep at most
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for e in out.get(v, []):
            if e.target not in index:
                visit(e.target)
                low[v] = min(low[v], low[e.target])
            elif e.target in on_stack:
                low[v] = min(low[v], index[e.target])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(set(component))

    for v in sorted({e.source for e in edges}):
        if v not in index:
            visit(v)

    cycles = []
    for component in components:
        # Shortest cycle back to the component's first module, breadth first.
        start = min(component)
        paths = {start: []}
        frontier = [start]
        found = None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for e in sorted(out.get(v, []), key=lambda e: (e.target, e.where)):
                    if e.target not in component:
                        continue
                    if e.target == start:
                        found = paths[v] + [e]
                        break
                    if e.target not in paths:
                        paths[e.target] = paths[v] + [e]
                        nxt.append(e.target)
                if found:
                    break
            frontier = nxt
        cycles.append((sorted(component), found))
    return cycles


def _entry(module: str) -> tuple[int, str] | None:
    """(rank, entry) of the module: LAYERS' rank from 0, TOP = len(LAYERS)."""
    best = None
    for rank, entries in [*enumerate(LAYERS), (len(LAYERS), TOP)]:
        for entry in entries:
            inside = entry not in PACKAGES and module.startswith(entry + ".")
            if (module == entry or inside) and (
                    best is None or len(entry) > len(best[1])):
                best = (rank, entry)
    return best


def test_the_import_graph_has_no_cycle():
    cycles = _cycles(_edges())
    assert not cycles, "import cycles in the house:\n" + "\n\n".join(
        f"  modules {', '.join(modules)}; a cycle:\n" + "\n".join(f"    {e}" for e in cycle)
        for modules, cycle in cycles)


def test_every_import_points_down_the_layers():
    unplaced = sorted(m for m in _modules(PACKAGES) if _entry(m) is None)
    assert not unplaced, f"modules in no layer of tests/test_layers.py (add them to LAYERS or TOP): {unplaced}"
    upward = []
    for e in _edges():
        if e.how.startswith("package of"):
            continue  # the cycle check covers what a package's __init__ runs
        (rank, entry), (target_rank, target_entry) = _entry(e.source), _entry(e.target)
        if rank == len(LAYERS) or target_rank < rank or target_entry == entry:
            continue
        upward.append(f"  {e}: layer {rank} ({entry}) imports layer {target_rank} ({target_entry})")
    assert not upward, "imports that do not point down the layers:\n" + "\n".join(upward)


def test_the_graph_reader_sees_every_kind_of_import(tmp_path):
    """The reader itself, on a small house of its own: lazy, relative and
    absolute imports, packages, the package edges, and a cycle."""
    files = {
        "house/__init__.py": "from . import _core\n",
        "house/a.py": "import numpy as np\n\ndef f():\n    from .b import x\n",
        "house/b.py": "from .sub.c import y\n",
        "house/sub/__init__.py": "from . import c\n",
        "house/sub/c.py": "from .. import a\nfrom ..sub import d\nfrom house._core import z\n",
        "house/sub/d.py": "from . import c\n",
        "annex/__init__.py": "",
        "annex/e.py": "import house.sub.c\nfrom house import a, name\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    global COMPILED
    compiled, COMPILED = COMPILED, {"house._core"}
    try:
        edges = _edges({"house": tmp_path / "house", "annex": tmp_path / "annex"})
    finally:
        COMPILED = compiled
    got = {(e.source, e.target, e.how) for e in edges}
    assert got == {
        ("house.a", "house.b", "lazy import"),                  # inside a function
        ("house.b", "house.sub.c", "import"),
        ("house.b", "house.sub", "package of house.sub.c"),     # sub/__init__ runs first
        ("house.sub", "house.sub.c", "import"),
        ("house.sub.c", "house.a", "import"),                   # from .. import a: the module
        ("house.sub.c", "house.sub.d", "import"),               # c is inside house.sub: no package edge
        ("house.sub.d", "house.sub.c", "import"),
        ("annex.e", "house.sub.c", "import"),
        ("annex.e", "house.sub", "package of house.sub.c"),
        ("annex.e", "house", "package of house.sub.c"),
        ("annex.e", "house.a", "import"),
        ("annex.e", "house", "import"),                         # a name of the package: its __init__
        ("annex.e", "house", "package of house.a"),
    }, sorted(got)
    assert all(e.where.split(":")[0].endswith(".py") for e in edges)
    ((modules, cycle),) = _cycles(edges)
    assert modules == ["house.a", "house.b", "house.sub", "house.sub.c", "house.sub.d"]
    assert [e.source for e in cycle] == ["house.a", "house.b", "house.sub.c"]
    assert cycle[-1].target == "house.a"
    assert _entry("dcdc.cli.plan") == (len(LAYERS), "dcdc.cli")     # a package's files join its entry
    assert _entry("dcdc.mavlink.bridge")[1] == "dcdc.mavlink.bridge"  # the longest name wins
    assert _entry("dcdc.no_such_module") is None                      # the root names only itself


def test_only_the_root_imports_by_name_at_run_time():
    dynamic = set()
    for module, (path, _) in _modules(PACKAGES).items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                if name in ("import_module", "__import__"):
                    dynamic.add(module)
    assert dynamic <= DYNAMIC_IMPORTS_ALLOWED, f"dynamic imports outside the root: {sorted(dynamic - DYNAMIC_IMPORTS_ALLOWED)}"


def _loaded_by(statement: str) -> set[str]:
    """The modules a fresh interpreter holds after `statement`."""
    script = f"import sys\n{statement}\nprint('\\n'.join(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    return set(result.stdout.split())


HEAVY = ("dcdc.scenario", "dcdc.plan", "dcdc.bounds", "dcdc.simulate", "dcdc.feasibility",
         "dcdc.retime", "dcdc.predict", "dcdc.report", "dcdc.figures", "matplotlib", "scipy.optimize")


@pytest.mark.parametrize("statement", ["import dcdc.mavlink.bridge", "import dcdc.mavlink.link",
                                       "import dcdc_sitl.vehicle", "import dcdc"])
def test_the_bridge_and_the_wire_load_only_what_they_need(statement):
    loaded = _loaded_by(statement)
    assert statement.split()[-1] in loaded  # the statement did run
    heavy = sorted(loaded & set(HEAVY))
    assert not heavy, f"{statement} loads {heavy}"


def test_the_root_still_offers_every_name():
    """dcdc.fit_plan and the rest, loaded on first use: the same objects as
    in their modules; `dcdc.simulate` the function even when the submodule
    of the same name was imported first (as when the root loaded it)."""
    script = (
        "from dcdc.simulate import simulate\n"
        "import dcdc, dcdc.plan, dcdc.bounds, dcdc.scenario, dcdc.generate, dcdc.simulate as s\n"
        "assert dcdc.simulate is simulate and s is simulate, dcdc.simulate\n"
        "assert dcdc.fit_plan is dcdc.plan.fit_plan and dcdc.Plan is dcdc.plan.Plan\n"
        "assert dcdc.PlanNotCertified is dcdc.bounds.PlanNotCertified\n"
        "assert dcdc.load_scenario is dcdc.scenario.load_scenario\n"
        "assert dcdc.layered_team is dcdc.generate.layered_team\n"
        "assert dcdc.VehicleBank is dcdc._core.VehicleBank\n"
        "missing = [n for n in dcdc.__all__ if not hasattr(dcdc, n)]\n"
        "assert not missing, missing\n"
        "assert set(dcdc.__all__) <= set(dir(dcdc))\n"
        "assert not hasattr(dcdc, 'no_such_name')\n"
        "import dcdc.profiles, dcdc.obstacles\n"
        "ns = {}\n"
        "exec('from dcdc import *', ns)\n"
        "assert ns['simulate'] is simulate and ns['alpha_min'] is dcdc.bounds.alpha_min\n"
        "print('ok')\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120, check=False)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-2000:]
    # A fresh `import dcdc` then attribute access, the way the README uses it.
    fresh = subprocess.run([sys.executable, "-c", "import dcdc; print(dcdc.simulate.__module__, "
                            "dcdc.profiles.__name__, type(dcdc.load_plan).__name__)"],
                           capture_output=True, text=True, timeout=120, check=False)
    assert fresh.stdout.split() == ["dcdc.simulate", "dcdc.profiles", "function"], fresh.stderr[-2000:]
