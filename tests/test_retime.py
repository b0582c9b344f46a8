"""Retiming: the same geometry at another speed, the same certificate."""
import json
import subprocess

import numpy as np
import pytest

import dcdc
from brute_force import brute_force_min
from dcdc.plan import load_plan
from dcdc.retime import retime


@pytest.fixture(scope="module")
def paper_plan():
    return dcdc.fit_plan(dcdc.load_scenario("paper"))


@pytest.mark.parametrize("factor", [0.5, 2.0, 3.7])
def test_retimed_certificate_equals_the_original(paper_plan, factor):
    retimed = retime(paper_plan, factor)
    assert retimed.t0 == pytest.approx(paper_plan.t0 * factor)
    assert retimed.tf == pytest.approx(paper_plan.tf * factor)
    a, b = paper_plan.certify(), retimed.certify()
    assert b["segment_s"] == pytest.approx(a["segment_s"] * factor)
    assert b["safe"] == a["safe"]
    assert b["clearance_lower_bound_m"] == pytest.approx(a["clearance_lower_bound_m"], abs=1e-9)
    assert b["sampled_min_m"] == pytest.approx(a["sampled_min_m"], abs=1e-9)
    assert b["worst_pair"] == a["worst_pair"]
    assert b["containment_ok"] == a["containment_ok"]
    # Brute force on the retimed plan, at the original's fine steps mapped: the same minimum,
    # and never below the guaranteed bound.
    brute = brute_force_min(retimed, dt=0.02 * factor)
    assert brute == pytest.approx(brute_force_min(paper_plan, dt=0.02), abs=1e-9)
    assert brute >= b["clearance_lower_bound_m"] - 1e-9


def test_retimed_plan_is_the_same_geometry_slower(paper_plan):
    k = 2.5
    retimed = retime(paper_plan, k)
    t = np.linspace(paper_plan.t0, paper_plan.tf, 37)
    np.testing.assert_allclose(retimed.positions(t * k), paper_plan.positions(t), atol=1e-9)
    for order in (1, 2, 3):
        np.testing.assert_allclose(retimed.derivative(t * k, order) * k**order,
                                   paper_plan.derivative(t, order), atol=1e-6)
    assert retimed.time_scale == k and retime(retimed, 2.0).time_scale == pytest.approx(5.0)
    assert retimed.scenario.profile().name == paper_plan.scenario.profile().name


def test_retime_command_line(paper_plan, tmp_path, run_dcdc):
    src = tmp_path / "paper.npz"
    paper_plan.save(src)
    result = run_dcdc("retime", str(src), "--factor", "2", "-o", str(tmp_path / "slow.npz"), "--json")
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["duration_s"] == [60.0, 120.0]
    assert out["peak_speed_mps"][1] == pytest.approx(out["peak_speed_mps"][0] / 2, rel=1e-6)
    slow = load_plan(tmp_path / "slow.npz")
    assert slow.tf == 120.0 and slow.time_scale == 2.0
    assert slow.certify()["clearance_lower_bound_m"] == pytest.approx(
        paper_plan.certify()["clearance_lower_bound_m"], abs=1e-9)
    result = run_dcdc("retime", str(src), "--duration", "90", "-o", str(tmp_path / "d.npz"))
    assert result.returncode == 0 and load_plan(tmp_path / "d.npz").tf == pytest.approx(90.0)
    for bad, needle in (("0", "retiming factor must be in"), ("nan", "retiming factor must be in")):
        result = run_dcdc("retime", str(src), "--factor", bad, "-o", str(tmp_path / "x.npz"))
        assert result.returncode == 2 and needle in result.stderr, result.stderr


def test_plan_duration_option(tmp_path, run_dcdc):
    result = run_dcdc("plan", "paper", "-o", str(tmp_path / "p.npz"), "--duration", "150")
    assert result.returncode == 0, result.stderr
    assert load_plan(tmp_path / "p.npz").tf == pytest.approx(150.0)


def test_plan_feasible_retimes_to_the_profiles_limits(write_scenario, tmp_path, run_dcdc):
    """The paper plan needs 47 degrees of tilt on the px4 profile (limit 45):
    --feasible retimes it by the smallest factor that keeps it within."""
    path = write_scenario(("[team]", '[vehicle]\nprofile = "px4"\n\n[team]'))
    out = tmp_path / "p.npz"
    result = run_dcdc("plan", str(path), "-o", str(out), "--json")
    report = json.loads(result.stdout)["feasibility"]
    assert not report["feasible"] and report["violations"][0]["quantity"] == "tilt_deg"
    assert report["peak"]["tilt_deg"]["value"] > 45.0 and report["peak"]["tilt_deg"]["limit"] == 45.0
    result = run_dcdc("plan", str(path), "-o", str(out), "--feasible", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)["feasibility"]
    plan = load_plan(out)
    assert report["feasible"] and 1.0 < plan.time_scale < 1.3
    assert 44.0 < report["peak"]["tilt_deg"]["value"] <= 45.0  # the smallest such factor
    result = run_dcdc("plan", str(path), "-o", str(out), "--feasible", "--duration", "90")
    assert result.returncode == 2 and "give one" in result.stderr


def test_smallest_factor_gives_up_when_told():
    from dcdc.retime import smallest_factor

    tried = []

    def ok(k):
        tried.append(k)
        return k >= 5.0

    assert 5.0 <= smallest_factor(ok) <= 5.0 * 1.02 + 0.01
    tried.clear()
    assert smallest_factor(ok, give_up=lambda: len(tried) >= 3) is None
    assert tried == [1.0, 2.0, 4.0]


def test_retime_search_stops_when_slowing_down_does_not_help(write_scenario):
    """With the estimator's wander (EST_VEL_*, here 0.5 m/s: a poor estimate),
    the px4 profile's error has a floor that no speed removes: the search
    says so after a few tries rather than flying x64, and names the floor.
    (With the shipped 0.184 m/s the floor shows only past x32: the lead-in
    and the plan's first seconds, which the prediction counts, still gain
    from each doubling until then.)"""
    from dcdc.predict import no_factor_reason, retime_factor
    from dcdc.scenario import load_scenario

    path = write_scenario(("tf = 60.0", "tf = 8.0"),
                          ("[team]", '[vehicle]\nprofile = "px4"\nEST_VEL_NOISE_XY = 0.5\n'
                                     'EST_VEL_NOISE_Z = 0.141\nEST_VEL_TAU = 3.25\n\n[team]'))
    scenario = load_scenario(path)
    plan = dcdc.Plan(scenario, scenario.deformation().reference_parameters())
    search = retime_factor(plan, delta_m=0.05)
    assert search["factor"] is None
    factors = [k for k, _ in search["tries"]]
    assert factors[-1] < 64.0 and factors == [2.0 ** j for j in range(len(factors))]
    errors = [e for _, e in search["tries"]]
    assert errors[-1] > 0.95 * errors[-3] and search["floor_m"] == min(errors) > 0.05
    assert "slowing down does not bring it under delta 0.05 m" in no_factor_reason(search, 0.05)
