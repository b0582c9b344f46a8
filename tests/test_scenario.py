"""The scenario files and the built-in paper scenario."""

import numpy as np
import pytest

import dcdc
from dcdc.scenario import load_scenario_text

# The paper team as written in cpp/tests/test_teams.hpp (reference positions
# of agents 1..16, metres, z = 0) and the in-neighbour sets of Fig. 1.
PAPER_REFERENCES = [
    (0, 30), (-26, -15), (26, -15), (0, 0), (-13, 7.5), (0, -15), (13, 7.5), (-6.5, 18.75),
    (-19.5, -3.75), (-13, -15), (13, -15), (19.5, -3.75), (6.5, 18.75), (0, 15), (-13, -7.5),
    (13, -7.5),
]
PAPER_LEADERS = {5: [1, 2], 6: [2, 3], 7: [3, 1], 8: [5, 1], 9: [5, 2], 10: [6, 2], 11: [6, 3],
                 12: [7, 3], 13: [7, 1], 14: [1, 4], 15: [2, 4], 16: [3, 4]}


def test_paper_scenario_is_the_papers_team():
    s = dcdc.load_scenario("paper")
    team = s.team
    assert team.agent_ids == list(range(1, 17))
    assert team.boundary_leaders == [1, 2, 3] and team.core_leader == 4
    assert team.num_layers == 3
    assert [i for i in team.agent_ids if team.layer(i) == 2] == [5, 6, 7]
    assert team.pure_followers == list(range(8, 17))
    assert team.leaders(9) == [5, 2]
    assert team.layer_bounds(1) == (0.2, 0.6) and team.layer_bounds(2) == (0.35, 0.65)
    assert team.alpha_min == 0.5
    for i, leaders in PAPER_LEADERS.items():
        assert team.leaders(i) == leaders
    refs = team.references
    assert refs.shape == (3, 16)
    np.testing.assert_allclose(refs[:2].T, np.array(PAPER_REFERENCES, dtype=float), atol=1e-12)
    assert s.delta_m == 0.5 and s.epsilon_m == 0.3 and s.required_m == pytest.approx(1.6)
    np.testing.assert_allclose(s.path.evaluate(np.array([0.0, 15.0])),
                               [[100, 0, 10], [0, 80, 10]], atol=1e-12)
    assert (s.t0, s.tf) == (0.0, 60.0)
    assert team.warnings == []


def test_paper_reference_formation_is_spread_out():
    refs = dcdc.load_scenario("paper").team.references.T
    gaps = np.abs(refs[:, None, :] - refs[None, :, :]).max(axis=2)
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() == pytest.approx(6.5)  # the value written in paper.toml


def _same_scenario(a, b):
    assert a.team.agent_ids == b.team.agent_ids
    for i in a.team.agent_ids:
        assert a.team.leaders(i) == b.team.leaders(i)
        assert a.team.layer(i) == b.team.layer(i)
        np.testing.assert_allclose(a.team.reference_weights(i), b.team.reference_weights(i),
                                   atol=1e-15)
    np.testing.assert_array_equal(a.team.references, b.team.references)
    assert (a.t0, a.tf, a.degree, a.control_points, a.delta_m, a.epsilon_m) == \
           (b.t0, b.tf, b.degree, b.control_points, b.delta_m, b.epsilon_m)
    t = np.linspace(a.t0, a.tf, 7)
    da, db = a.deformation(), b.deformation()
    np.testing.assert_array_equal(da.positions(da.reference_parameters(), t),
                                  db.positions(db.reference_parameters(), t))


def test_normalised_toml_round_trips():
    s = dcdc.load_scenario("paper")
    again = load_scenario_text(s.to_toml())
    _same_scenario(s, again)
    assert again.name == "paper"
    assert again.to_toml() == s.to_toml()


def test_waypoint_example_loads_and_interpolates(tmp_path):
    s = dcdc.load_scenario(_example("waypoints.toml"))
    times = np.array(s.data["path"]["times"])
    points = np.array(s.data["path"]["points"])
    np.testing.assert_allclose(s.path.evaluate(times), points, atol=1e-9)
    # followers given only by reference positions get computed weights
    assert s.team.size == 7
    for i in s.team.followers:
        w = np.array(s.team.reference_weights(i))
        lo, hi = s.team.beta_bounds(i)
        assert abs(w.sum() - 1) < 1e-12 and w.min() >= lo - 1e-15 and w.max() <= hi + 1e-15
    _same_scenario(s, load_scenario_text(s.to_toml()))


def _example(name):
    from pathlib import Path
    return Path(__file__).resolve().parent.parent / "examples" / name


def _line(path, anchor, needle):
    """1-based line of the first line containing `needle` at or after the
    first line containing `anchor`."""
    lines = path.read_text().splitlines()
    first = next(n for n, line in enumerate(lines) if anchor in line)
    return next(n for n in range(first, len(lines)) if needle in lines[n]) + 1


AGENT_9 = ("id = 9", "leaders")

@pytest.mark.parametrize("edits, where, needles", [
    # unknown key with a suggestion
    ([("alpha_min = 0.5 ", "alpha_mni = 0.5 ")], ("[team]", "alpha_mni"),
     ["unknown key 'alpha_mni'", "did you mean 'alpha_min'"]),
    # wrong types and values
    ([("degree = 5 ", "degree = 5.5 ")], ("[weights]", "degree"),
     ["weights.degree must be an integer", "5.5"]),
    ([("reference = [0.0, 30.0, 0.0]", "reference = [0.0, 30.0]")], ("id = 1", "reference"),
     ["agents[0] (agent 1).reference must be three numbers", "[0.0, 30.0]"]),
    ([("period = 60.0 ", "period = nan ")], ("[path]", "period"),
     ["path.period = nan is not finite"]),
    ([('type = "ellipse"', 'type = "circle"')], ("[path]", "type"),
     ["path.type must be", "'circle'"]),
    ([("tf = 60.0 ", "tf = 90.0 ")], ("[time]", "tf"), ["outside the path's [0.0, 60.0] s"]),
    ([("tf = 60.0 ", "tf = 1e-300 ")], ("[time]", "tf"), ["tf - t0 = 1e-300 s is too short", "0.01 s"]),
    ([("delta = 0.5 ", "delta = -0.5 ")], ("[safety]", "delta"), ["safety.delta = -0.5"]),
    # errors found by the C++ team validation, located in the agent's block
    ([("leaders = [5, 2]", "leaders = [5, 42]")], AGENT_9,
     ["agent 9: leader 42 is not an agent"]),
    ([("leaders = [5, 2]", "leaders = [9, 2]")], AGENT_9, ["agent 9: is led by itself"]),
    ([("leaders = [5, 2]", "leaders = [5, 10]")], AGENT_9,
     ["agent 9: (layer 3) is led by agent 10 of layer 3"]),
    ([("leaders = [5, 2]\nweights = [0.5, 0.5]", "leaders = [5, 2]\nweights = [0.3, 0.7]")],
     ("id = 9", "weights"), ["agent 9: weight 0.3", "outside [0.35, 0.65]"]),
    ([("reference = [-19.5, -3.75, 0.0]\nleaders = [5, 2]\nweights = [0.5, 0.5]",
       "reference = [-19.5, 0.0, 0.0]\nleaders = [5, 2]")], ("id = 9", "reference"),
     ["agent 9: cannot reach its reference position (-19.5, 0, 0)", "leaders 5, 2"]),
    ([("id = 16", "id = 17")], ("id = 17", "id = 17"), ["agent 17", "missing: 16"]),
    ([("agents = [5, 6, 7]", "agents = [5, 6]")], ("id = 7", "id = 7"), ["agent 7", "in no layer"]),
    ([("beta_max = 0.65", "beta_max = 0.45")], ("id = 8", "leaders"),
     ["agent 8: infeasible bounds: 2 leaders x beta_max 0.45 = 0.9 < 1"]),
    ([("core_leader = 4", "core_leader = 40")], ("[team]", "core_leader"),
     ["core_leader lists agent 40"]),
])
def test_bad_scenarios_name_file_line_key_and_value(write_scenario, edits, where, needles):
    _assert_refused(write_scenario, edits, where, needles)


def _assert_refused(write_scenario, edits, where, needles):
    """The edited paper scenario is refused with a ScenarioError at the
    line of `where` (its text, its key) that contains every needle."""
    path = write_scenario(*edits)
    with pytest.raises(dcdc.ScenarioError) as info:
        dcdc.load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{_line(path, *where)}: "), message
    for needle in needles:
        assert needle in message, f"{needle!r} not in {message!r}"


def test_toml_syntax_error_names_file_and_line(write_scenario):
    path = write_scenario(("a = 100.0", "a = = 100.0"))
    line = _line(path, "[path]", "a = = 100.0")
    with pytest.raises(dcdc.ScenarioError, match=rf"{path}: not valid TOML.*line {line}"):
        dcdc.load_scenario(path)


def test_errors_in_a_later_table_point_at_that_table(write_scenario):
    # layer 3's bounds, not layer 2's
    path = write_scenario(("beta_min = 0.35", "beta_min = 0.7"))
    with pytest.raises(dcdc.ScenarioError) as info:
        dcdc.load_scenario(path)
    assert str(info.value).startswith(f"{path}:{_line(path, 'beta_min = 0.7', 'beta_min')}: ")
    assert "layer 3" in str(info.value)


def test_strings_with_control_characters_round_trip():
    s = dcdc.load_scenario("paper")
    data = dict(s.data)
    data["description"] = 'tab\there, cr\rthere, quote " and backslash \\'
    again = load_scenario_text(dcdc.scenario_from_data(data).to_toml())
    assert again.description == data["description"]


def test_missing_file_lists_builtins(tmp_path):
    with pytest.raises(dcdc.ScenarioError, match="no such scenario file.*paper"):
        dcdc.load_scenario(tmp_path / "nope.toml")


def test_identical_leader_sets_warn_but_load(write_scenario):
    path = write_scenario(("leaders = [6, 2]", "leaders = [2, 5]"),
                          ("reference = [-13.0, -15.0, 0.0]\n", ""))
    s = dcdc.load_scenario(path)
    assert s.team.uncertifiable_pairs == [(9, 10)]
    assert "agents 9 and 10 have the same leaders" in s.team.warnings[0]


# ---------------------------------------------------------------- ranges (issue 13)

FIT = ("[team]\n", "[fit]\n{}\n\n[team]\n")  # a [fit] table before [team]
TARGET = ("[team]\n", "[[fit.targets]]\n{}\n\n[team]\n")
HUGE = 999999999999  # beyond 32 bits: pybind11 refused it with a TypeError


def _fit(line):
    return [(FIT[0], FIT[1].format(line))]


def _target(lines):
    return [(TARGET[0], TARGET[1].format(lines))]


@pytest.mark.parametrize("edits, where, needles", [
    # integers beyond 32 bits, every int key
    (_fit(f"max_iterations = {HUGE}"), ("[fit]", "max_iterations"),
     [f"fit.max_iterations = {HUGE} must be in 1..100000"]),
    (_fit(f"samples = {HUGE}"), ("[fit]", "samples"), [f"fit.samples = {HUGE} must be in 0..10000"]),
    (_fit(f"smoothness_order = {HUGE}"), ("[fit]", "smoothness_order"), ["must be in 1..4"]),
    ([("id = 9\n", f"id = {HUGE}\n")], (f"id = {HUGE}", "id"),
     [f"agents[8] (agent {HUGE}).id = {HUGE} must be an agent id in 1..1000000"]),
    ([("degree = 5 ", f"degree = {HUGE} ")], ("[weights]", "degree"),
     [f"weights.degree = {HUGE} must be in 1..15"]),
    ([("control_points = 16 ", f"control_points = {HUGE} ")], ("[weights]", "control_points"),
     [f"weights.control_points = {HUGE} must be in 2..1000"]),
    ([("leaders = [5, 2]", f"leaders = [5, {HUGE}]")], AGENT_9,
     [f"agents[8] (agent 9).leaders = [5, {HUGE}]: {HUGE} must be an agent id in 1..1000000"]),
    ([("boundary_leaders = [1, 2, 3]", f"boundary_leaders = [1, 2, {HUGE}]")],
     ("[team]", "boundary_leaders"), [f"team.boundary_leaders = [1, 2, {HUGE}]: {HUGE} must be"]),
    ([("core_leader = 4", f"core_leader = {HUGE}")], ("[team]", "core_leader"),
     [f"team.core_leader = {HUGE} must be an agent id"]),
    ([("agents = [5, 6, 7]", f"agents = [5, 6, {HUGE}]")], ("[[team.layers]]", "agents ="),
     [f"team.layers[0] (layer 2).agents = [5, 6, {HUGE}]: {HUGE} must be"]),
    (_target(f"agents = [{HUGE}]\ntime = 3.0\nscale = [1.0, 1.0, 1.0]"), ("[[fit.targets]]", "agents"),
     [f"fit.targets[0].agents = [{HUGE}]: {HUGE} must be an agent id"]),
    (_target(f"agents = [9]\nwindow = [1.0, 2.0]\nsamples = {HUGE}\nscale = [1.0, 1.0, 1.0]"),
     ("[[fit.targets]]", "samples"), [f"fit.targets[0].samples = {HUGE} must be in 2..10000"]),
    # an integer beyond a double's range where a number is expected
    ([("a = 100.0", "a = 1" + "0" * 400)], ("[path]", "a = 1"), ["path.a = 1000", "(0, 1e6] m"]),
    # finite but absurd numbers
    (_fit("smoothness = 1e308"), ("[fit]", "smoothness"),
     ["fit.smoothness = 1e+308 must be a non-negative weight in [0, 1e6]"]),
    (_fit("paper_loss = 1e7"), ("[fit]", "paper_loss"), ["fit.paper_loss = 10000000.0 must be"]),
    (_fit("reference = 1e308"), ("[fit]", "reference"), ["fit.reference = 1e+308"]),
    (_target("agents = [9]\ntime = 3.0\nscale = [1.0, 1.0, 1.0]\nweight = 1e308"),
     ("[[fit.targets]]", "weight"), ["fit.targets[0].weight = 1e+308 must be a non-negative weight"]),
    ([("period = 60.0 ", "period = 1e308 ")], ("[path]", "period"),
     ["path.period = 1e+308 must be in (0, 1e5] s"]),
    ([("period = 60.0 ", "period = 0.0 ")], ("[path]", "period"), ["path.period = 0.0 must be in (0"]),
    ([("delta = 0.5 ", "delta = 1e308 ")], ("[safety]", "delta"),
     ["safety.delta = 1e+308 must be in [0, 1000] m"]),
    ([("reference = [0.0, 30.0, 0.0]", "reference = [0.0, 1e308, 0.0]")], ("id = 1", "reference"),
     ["agents[0] (agent 1).reference = [0.0, 1e+308, 0.0]: 1e+308 must be in [-1e6, 1e6] m"]),
    ([("beta_min = 0.35", "beta_min = 1e308")], ("beta_min = 1e308", "beta_min"),
     ["team.layers[1] (layer 3).beta_min = 1e+308 must be in [0, 1]"]),
])
def test_out_of_range_numbers_name_file_line_key_and_value(write_scenario, edits, where, needles):
    _assert_refused(write_scenario, edits, where, needles)


def test_every_range_is_documented():
    """Each ranged key's limits appear in its row of docs/scenario.md."""
    from pathlib import Path

    from dcdc.scenario import _SCHEMA, _number

    rows = [line for line in (Path(__file__).resolve().parent.parent / "docs" / "scenario.md")
            .read_text().splitlines() if line.startswith("| `")]
    for section, keys in _SCHEMA.items():
        for key, spec in keys.items():
            if spec.low is None:
                continue
            limits = [_number(spec.low), _number(spec.high)]
            if key == "agents" and section == "fit.targets":
                continue  # "ids in the team"
            mine = [r for r in rows if f"`{key}`" in r.split("|")[1]
                    and all(x in r for x in limits)]
            assert mine, f"[{section}] {key}: range {spec.describe()} not in docs/scenario.md"


def test_plan_refuses_an_overflowing_weight_without_crashing(write_scenario, run_dcdc, tmp_path):
    # smoothness = 1e308 loaded, then the fit's residuals overflowed to NaN
    # and `dcdc plan` died of a segmentation fault.
    path = write_scenario(*_fit("smoothness = 1e308"))
    result = run_dcdc("plan", str(path), "-o", str(tmp_path / "plan.npz"))
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert "fit.smoothness = 1e+308" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "plan.npz").exists()


def test_core_fit_refuses_an_overflowing_weight_in_a_subprocess():
    """The core's own guard, past the loader: a ValueError naming the
    weight, not a crash (run apart, since the crash killed the process)."""
    import subprocess
    import sys

    script = (
        "import dcdc\n"
        "from dcdc import _core\n"
        "from dcdc.plan import fit_options\n"
        "s = dcdc.load_scenario('paper')\n"
        "d = s.deformation()\n"
        "o = fit_options(s)\n"
        "o.smoothness_weight = 1e308\n"
        "try:\n"
        "    _core.fit(d, d.reference_parameters(), o, None)\n"
        "except ValueError as error:\n"
        "    print(error)\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, (result.returncode, result.stderr[-2000:])
    assert "smoothness weight = 1e+308" in result.stdout, result.stdout


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_plans_with_non_finite_weights_are_refused(run_dcdc, tmp_path, bad):
    from dcdc.plan import Plan

    paper = dcdc.load_scenario("paper")
    path = tmp_path / "plan.npz"
    Plan(paper, paper.deformation().reference_parameters()).save(path)
    with np.load(path) as data:
        fields = {k: data[k] for k in data.files}
    fields["params"] = fields["params"].copy()
    fields["params"][7] = bad
    np.savez(path, **fields)
    with pytest.raises(dcdc.PlanError, match=rf"{path}: plan weights are not finite: 1 of 432, "
                                             rf"the first parameter 7 = {bad}"):
        dcdc.load_plan(path)
    for command in (["certify", str(path)], ["simulate", str(path), "-o", str(tmp_path / "s.npz")]):
        result = run_dcdc(*command)
        assert result.returncode == 2, (command, result.returncode, result.stderr[-2000:])
        assert f"{path}: plan weights are not finite" in result.stderr, result.stderr
        assert "Traceback" not in result.stderr


def test_a_diverging_baseline_fit_writes_no_plan(run_dcdc, tmp_path):
    # The paper's method with a huge learning rate diverged to infinite
    # weights, and `dcdc plan` wrote them to the plan file.
    out = tmp_path / "sgd.npz"
    result = run_dcdc("plan", "paper", "-o", str(out), "--method", "sgd", "--lr", "1e308",
                      "--epochs", "20")
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert "sgd fit: the weights diverged" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr and not out.exists()
