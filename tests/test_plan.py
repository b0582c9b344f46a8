"""Fitting plans from Python and from `dcdc plan`; plan files; the generator."""

import json

import numpy as np
import pytest

import dcdc
from dcdc.generate import layered_team_data


@pytest.fixture(scope="module")
def paper():
    return dcdc.load_scenario("paper")


def test_fit_from_random_start_reaches_tiny_paper_loss(paper):
    plan = dcdc.fit_plan(paper, start="random", seed=2)
    report = plan.report
    assert report["converged"], report["message"]
    assert report["paper_loss_before"] > 1e-3
    assert report["paper_loss"] < 1e-10
    assert report["max_constraint_violation"] <= 1e-12
    assert set(report["terms"]) == {"paper_loss", "smoothness", "reference"}


def test_plan_evaluates_like_the_deformation(paper):
    plan = dcdc.fit_plan(paper, start="random", seed=3)
    t = np.linspace(0, 60, 7)
    p = plan.positions(t)
    assert p.shape == (7, 16, 3)
    np.testing.assert_array_equal(p, plan.deformation.positions(plan.params, t))
    for order in range(1, 5):
        assert plan.derivative(t, order).shape == (7, 16, 3)
    assert (plan.t0, plan.tf) == (0.0, 60.0)
    assert plan.agent_ids == list(range(1, 17))
    # the mean of the pure followers follows d(t)
    np.testing.assert_allclose(p[:, 7:, :].mean(axis=1), paper.path.evaluate(t), atol=1e-4)


def test_plan_file_round_trip(paper, tmp_path):
    plan = dcdc.fit_plan(paper, start="random", seed=4)
    path = tmp_path / "plan.npz"
    plan.save(path)
    again = dcdc.load_plan(path)
    np.testing.assert_array_equal(again.params, plan.params)
    assert again.scenario.to_toml() == paper.to_toml()
    assert again.report["paper_loss"] == plan.report["paper_loss"]
    t = np.array([0.0, 12.3, 60.0])
    np.testing.assert_array_equal(again.positions(t), plan.positions(t))


def test_bad_plan_files_are_named(tmp_path):
    with pytest.raises(dcdc.PlanError, match="no such plan file"):
        dcdc.load_plan(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(dcdc.PlanError, match="junk.npz: not a dcdc plan"):
        dcdc.load_plan(junk)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(dcdc.PlanError, match="missing format, params, scenario"):
        dcdc.load_plan(other)


def test_sgd_baseline_is_the_papers_method(paper):
    plan = dcdc.fit_plan(paper, method="sgd", start="random", seed=2, epochs=300)
    report = plan.report
    assert report["method"] == "sgd" and report["iterations"] == 300
    assert report["paper_loss"] < report["paper_loss_before"]
    assert report["max_constraint_violation"] <= 1e-12  # exact projection
    clamped = dcdc.fit_plan(paper, method="sgd", start="random", seed=2, epochs=300,
                            exact_projection=False)
    assert clamped.report["linear_solver"] == "clamp"


def test_progress_callback_and_stop(paper):
    seen = []
    plan = dcdc.fit_plan(paper, start="random", seed=5,
                         progress=lambda i, cost: seen.append((i, cost)) or len(seen) < 2)
    assert plan.report["termination"] == "aborted" and len(seen) == 2
    with pytest.raises(ZeroDivisionError):
        dcdc.fit_plan(paper, start="random", seed=5, progress=lambda i, c: 1 / 0)


def test_gap_example_squeezes_through_the_gap():
    from pathlib import Path

    # A shape target (the gap example before it had a real wall).
    scenario = dcdc.load_scenario(Path(__file__).resolve().parent / "data" / "gap-shape-target.toml")
    plan = dcdc.fit_plan(scenario)
    report = plan.report
    assert report["converged"], report["message"]
    t = np.linspace(27, 33, 61)
    offset_x = plan.positions(t)[:, :, 0] - scenario.path.evaluate(t)[:, None, 0]
    # gap half-width 15 m minus epsilon + delta = 0.8 m
    assert np.abs(offset_x).max() < 15 - 0.8
    # outside the window the team spreads to its full width again
    assert np.abs(plan.positions([0.0])[0, :, 0] - scenario.path.evaluate([0.0])[0, 0]).max() > 25
    assert report["paper_loss"] < 1e-4
    assert report["max_constraint_violation"] <= 1e-12


@pytest.mark.parametrize("n", [9, 30, 100, 300])
def test_generated_teams_are_valid(n):
    s = dcdc.layered_team(n)
    assert s.team.size == n
    assert s.team.warnings == []
    assert s.team.num_layers >= 2
    # every follower is the midpoint of its two leaders
    refs = s.team.references
    for i in s.team.followers:
        a, b = s.team.leaders(i)
        np.testing.assert_allclose(refs[:, i - 1], (refs[:, a - 1] + refs[:, b - 1]) / 2)
    again = dcdc.scenario_from_data(layered_team_data(n))
    np.testing.assert_array_equal(again.team.references, refs)


@pytest.mark.parametrize("edit, needle", [
    ('[fit]\nsmoothness = -1.0\n', "fit.smoothness = -1.0 must be a non-negative weight"),
    ('[fit]\nlinear_solver = "magic"\n', "fit.linear_solver = 'magic' is not one of"),
    ('[fit]\nsmothness = 1.0\n', "unknown key 'smothness'; did you mean 'smoothness'"),
    ('[[fit.targets]]\nagents = [42]\ntime = 3.0\nscale = [1.0, 1.0, 1.0]\n',
     "agent 42 is not in the team"),
    ('[[fit.targets]]\nagents = "all"\nscale = [1.0, 1.0, 1.0]\n', "exactly one of 'time'"),
    ('[[fit.targets]]\nagents = [9]\ntime = 90.0\npositions = [[0.0, 0.0, 0.0]]\n',
     "outside the scenario's [0.0, 60.0] s"),
    ('[[fit.targets]]\nagents = [9]\nwindow = [5.0, 1.0]\nscale = [1.0, 1.0, 1.0]\n',
     "start < end"),
    ('[[fit.targets]]\nagents = [9, 10]\ntime = 3.0\npositions = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]\n',
     "3 positions for 2 agents"),
    ('[[fit.targets]]\nagents = [9]\ntime = 3.0\nscale = [1.0, 1.0, 1.0]\naxes = "xw"\n',
     "axes must be letters of 'xyz'"),
    ('[[fit.targets]]\nagents = [9]\ntime = 3.0\nsamples = 4\nscale = [1.0, 1.0, 1.0]\n',
     "'samples' applies to a 'window'"),
])
def test_bad_fit_tables_are_named(write_scenario, edit, needle):
    path = write_scenario(("[team]\n", edit + "\n[team]\n"))
    with pytest.raises(dcdc.ScenarioError) as info:
        dcdc.load_scenario(path)
    assert str(info.value).startswith(f"{path}:")
    assert needle in str(info.value)


def test_error_in_the_second_target_points_at_it(write_scenario):
    targets = ('[[fit.targets]]\nagents = [9]\ntime = 3.0\nscale = [1.0, 1.0, 1.0]\nweight = 2.0\n'
               '[[fit.targets]]\nagents = [10]\ntime = 4.0\nscale = [1.0, 1.0, 1.0]\nweight = -1.0\n')
    path = write_scenario(("[team]\n", targets + "\n[team]\n"))
    with pytest.raises(dcdc.ScenarioError) as info:
        dcdc.load_scenario(path)
    lines = path.read_text().splitlines()
    line = next(n for n, text in enumerate(lines) if text == "weight = -1.0") + 1
    assert str(info.value).startswith(f"{path}:{line}: fit.targets[1].weight = -1.0")


def test_fit_table_round_trips():
    from pathlib import Path

    s = dcdc.load_scenario(Path(__file__).resolve().parent / "data" / "gap-shape-target.toml")
    again = dcdc.scenario.load_scenario_text(s.to_toml())
    assert again.fit == s.fit
    assert again.fit["targets"][0]["axes"] == "x"


def test_dcdc_plan_command_json(run_dcdc, tmp_path):
    out = tmp_path / "plan.npz"
    result = run_dcdc("plan", "paper", "-o", str(out), "--start", "random", "--seed", "1",
                      "--json", check_rc=0)
    report = json.loads(result.stdout)
    for key in ("seconds", "iterations", "converged", "paper_loss", "terms",
                "max_constraint_violation"):
        assert key in report
    assert report["terms"]["paper_loss"]["after"] < report["terms"]["paper_loss"]["before"]
    assert dcdc.load_plan(out).report["iterations"] == report["iterations"]


def test_dcdc_plan_command_prints_report_and_sgd(run_dcdc, tmp_path):
    out = tmp_path / "sgd.npz"
    result = run_dcdc("plan", "paper", "-o", str(out), "--method", "sgd", "--epochs", "50",
                      "--start", "random", check_rc=0)
    assert "fit: sgd (projection), epochs after 50 epochs" in result.stdout
    assert "constraints: max violation" in result.stdout
    bad = run_dcdc("plan", "paper", "-o", str(out), "--lr", "-1", check_rc=2)
    assert "--lr -1 must be positive" in bad.stderr
