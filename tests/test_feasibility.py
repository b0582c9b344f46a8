"""The vehicle-limit penalty of the fit: `[fit] feasibility_weight`, `dcdc plan
--feasible penalty`, and its retiming fallback when the leaders themselves
are beyond the limits. The term's Jacobian is checked in C++
(cpp/tests/fit_test.cpp)."""
import json
from pathlib import Path

import pytest

import dcdc
from dcdc.feasibility import feasibility, with_penalty
from dcdc.plan import fit_options, load_plan
from dcdc.scenario import load_scenario_text

RESHAPE = Path(__file__).resolve().parent.parent / "examples" / "reshape-px4.toml"
LEADERS = {1, 2, 3, 4}


def _beyond(report, quantity="tilt_deg"):
    """Ids of the agents whose peak is beyond the profile's limit."""
    limit = report["limits"][quantity]
    return {a["id"] for a in report["agents"] if a[quantity] > limit}


def test_followers_beyond_the_limits_are_brought_within_by_the_penalty(run_dcdc, tmp_path):
    """On examples/reshape-px4.toml the leaders need 38.8 degrees of the px4
    profile's 45, but the slide asked of layer 2 needs over 50 from the
    followers: the penalty keeps them within 45 without retiming."""
    scenario = dcdc.load_scenario(RESHAPE)
    options = fit_options(scenario)
    options.max_iterations = 30  # the targets are met within a few iterations
    free = dcdc.fit_plan(scenario, options=options)
    report = feasibility(free)
    assert not report["feasible"] and report["peak"]["tilt_deg"]["value"] > 50.0
    assert _beyond(report) and not _beyond(report) & LEADERS
    assert max(a["tilt_deg"] for a in report["agents"] if a["id"] in LEADERS) < 40.0

    out = tmp_path / "r.npz"
    result = run_dcdc("plan", str(RESHAPE), "-o", str(out), "--feasible", "penalty", "--json")
    assert result.returncode == 0, result.stderr
    assert "within the 'px4' profile's limits" in result.stderr and "retimed" not in result.stderr
    fitted = json.loads(result.stdout)
    assert fitted["feasibility"]["feasible"]
    assert fitted["feasibility"]["peak"]["tilt_deg"]["value"] <= 45.0
    assert fitted["terms"]["feasibility"]["weight"] == 100.0
    plan = load_plan(out)
    assert plan.time_scale == 1.0 and plan.tf == pytest.approx(80.0)
    # The plan records how it was fitted: its scenario carries the penalty.
    assert plan.scenario.fit["feasibility_weight"] == 100.0
    assert plan.certify()["safe"]


def test_penalty_falls_back_to_retiming_when_the_leaders_are_beyond(write_scenario, tmp_path, run_dcdc):
    """The paper plan on px4: the core leader itself needs 47 degrees, which no
    weights can change; the output says so, and the plan is retimed."""
    path = write_scenario(("[team]", '[vehicle]\nprofile = "px4"\n\n[team]'))
    out = tmp_path / "p.npz"
    result = run_dcdc("plan", str(path), "-o", str(out), "--feasible", "penalty", "--json")
    assert result.returncode == 0, result.stderr
    assert "leaders beyond: " in result.stderr and "the core leader" in result.stderr
    assert "retimed x" in result.stderr
    report = json.loads(result.stdout)["feasibility"]
    assert report["feasible"] and 1.0 < load_plan(out).time_scale < 1.3


def test_penalty_on_the_sgd_baseline_is_a_usage_error(tmp_path, run_dcdc):
    result = run_dcdc("plan", "paper", "--method", "sgd", "--feasible", "penalty",
                      "-o", str(tmp_path / "p.npz"))
    assert result.returncode == 2 and "--method sgd has none" in result.stderr


def test_feasibility_keys_round_trip_and_bad_values_name_the_key(write_scenario):
    scenario = with_penalty(dcdc.load_scenario(RESHAPE), weight=30.0)
    again = load_scenario_text(scenario.to_toml())
    assert again.fit["feasibility_weight"] == 30.0 and again.fit["feasibility_dt"] == 0.25
    term = fit_options(again).feasibility
    assert term.weight == 30.0 and len(term.agents) == 15 * 321  # all but the core, 0.25 s over 80 s
    assert 4 not in {i + 1 for i in term.agents}
    # Off unless asked: the paper scenario writes no feasibility keys.
    assert "feasibility" not in dcdc.load_scenario("paper").to_toml()
    for key, value, needle in (("feasibility_weight", "-1.0", "fit.feasibility_weight = -1.0"),
                               ("feasibility_margin", "0.9", "fit.feasibility_margin = 0.9"),
                               ("feasibility_dt", "0.0", "fit.feasibility_dt = 0.0")):
        path = write_scenario(("[team]", f"[fit]\n{key} = {value}\n\n[team]"))
        with pytest.raises(dcdc.ScenarioError) as info:
            dcdc.load_scenario(path)
        assert str(path) in str(info.value) and needle in str(info.value), str(info.value)
