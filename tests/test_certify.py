"""The plan certificate from Python and `dcdc certify`; a property test
against brute force."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dcdc
from brute_force import brute_force_min


@pytest.fixture(scope="module")
def paper():
    return dcdc.load_scenario("paper")


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(min_value=0, max_value=10**6),
       alpha=st.floats(min_value=0.5, max_value=1.0))
def test_certified_bound_never_exceeds_brute_force(paper, seed, alpha):
    params = dcdc.random_start(paper, seed)
    d = paper.deformation()
    # random weights, the formation uniformly contracted to alpha: distances
    # near the requirement at alpha_min = 0.5
    for slot in range(3):
        o = d.alpha_offset(slot)
        params[o:o + d.basis.num_control_points] = alpha
    plan = dcdc.Plan(paper, params)
    cert = plan.certify()
    brute = brute_force_min(plan)
    assert cert["clearance_lower_bound_m"] <= brute + 1e-12
    assert cert["sampled_min_m"] >= cert["clearance_lower_bound_m"]
    assert cert["containment_ok"]
    assert cert["safe"] == (cert["clearance_lower_bound_m"] > cert["required_m"])


def test_certificate_fields_and_assumptions(paper):
    plan = dcdc.fit_plan(paper, start="random", seed=1)
    cert = plan.certify()
    for key in ("safe", "clearance_lower_bound_m", "sampled_min_m", "required_m", "worst_pair",
                "worst_time_s", "containment_ok", "delta_m", "epsilon_m", "seconds"):
        assert key in cert
    assert cert["required_m"] == pytest.approx(1.6)
    assert len(cert["worst_pair"]) == 2 and cert["worst_pair"][0] < cert["worst_pair"][1]
    assert any("Chebyshev" in a for a in cert["assumptions"])
    tighter = plan.certify(delta_m=3.0)
    assert tighter["required_m"] == pytest.approx(6.6)


def test_dcdc_certify_exit_status_and_json(run_dcdc, paper, tmp_path):
    path = tmp_path / "plan.npz"
    dcdc.fit_plan(paper, start="random", seed=2).save(path)
    ok = run_dcdc("certify", str(path), check_rc=0)
    assert "SAFE" in ok.stdout and "guaranteed clearance" in ok.stdout
    # with delta = 3 m the 6.5 m clearance is below 2 (3 + 0.3) = 6.6 m
    bad = run_dcdc("certify", str(path), "--delta", "3", "--json", check_rc=1)
    cert = json.loads(bad.stdout)
    assert cert["safe"] is False and cert["delta_m"] == 3.0
    assert cert["clearance_lower_bound_m"] < cert["required_m"]
    missing = run_dcdc("certify", str(tmp_path / "none.npz"), check_rc=2)
    assert "no such plan file" in missing.stderr
    negative = run_dcdc("certify", str(path), "--epsilon", "-1", check_rc=2)
    assert "epsilon" in negative.stderr
