"""The bounds certificate, alpha_min and the fit's certify policies from
Python and the command line; a property test against the plan certificate
and brute force."""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dcdc
from brute_force import brute_force_min

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def paper():
    return dcdc.load_scenario("paper")


@pytest.fixture
def squeeze(tmp_path):
    """The gap example squeezed to a fifth of its size with alpha_min 0.1:
    the fit contracts the team below what the bounds certificate allows."""
    text = (Path(__file__).resolve().parent / "data" / "gap-shape-target.toml").read_text()
    for old, new in [("alpha_min = 0.5", "alpha_min = 0.1"),
                     ('scale = [0.5, 1.0, 1.0]\naxes = "x"\nweight = 10.0',
                      'scale = [0.2, 0.2, 1.0]\naxes = "xy"\nweight = 1000.0')]:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "squeeze.toml"
    path.write_text(text)
    return path


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(min_value=0, max_value=10**6))
def test_bounds_certificate_holds_for_every_admissible_plan(paper, seed):
    """Any plan inside the bounds is covered: the independent-alpha bound is
    below the plan's own certified clearance and its brute-force minimum."""
    bounds = dcdc.certify_bounds(paper, "independent")
    plan = dcdc.Plan(paper, dcdc.random_start(paper, seed))
    assert bounds["clearance_lower_bound_m"] <= plan.certify()["clearance_lower_bound_m"] + 1e-12
    assert bounds["clearance_lower_bound_m"] <= brute_force_min(plan, dt=0.02) + 1e-12


def test_paper_bounds_certificate_and_witness(paper):
    cert = dcdc.certify_bounds(paper)
    assert cert["safe"] and cert["decided"]
    assert cert["required_m"] == pytest.approx(1.6)
    assert 0 <= cert["clearance_upper_bound_m"] - cert["clearance_lower_bound_m"] <= 1e-4
    # The witness, evaluated here from its weights, reaches the upper bound.
    team = paper.team
    r = {i: np.zeros(3) for i in team.agent_ids}
    refs = team.references
    for b, alpha in cert["witness"]["alpha"].items():
        r[int(b)] = alpha * refs[:, int(b) - 1]
    for f, weights in cert["witness"]["beta"].items():
        r[int(f)] = sum(w * r[int(j)] for j, w in weights.items())
    a, b = cert["worst_pair"]
    assert np.abs(r[a] - r[b]).max() == pytest.approx(cert["clearance_upper_bound_m"], abs=1e-12)
    assert any("delta = 0.5 m" in s for s in cert["assumptions"])


def test_alpha_min_uniform_and_independent(paper):
    uniform = dcdc.alpha_min(paper, "uniform", step=0.05)
    independent = dcdc.alpha_min(paper, "independent")
    assert uniform["found"] and independent["found"]
    # Table II's 0.5 is certified, with margin.
    assert uniform["alpha_min"] < 0.5 and independent["alpha_min"] < 0.5
    assert uniform["alpha_min"] == pytest.approx(1.6 / uniform["clearance_at_unit_alpha_m"])
    # Independent alphas cover more motions, so they need at least as much.
    assert independent["alpha_min"] >= uniform["alpha_min"] - 1e-9
    scan = uniform["scan"]
    assert scan["scan_alpha_min"] == scan["grid_alpha_min"]
    assert scan["first_failed"] == pytest.approx(scan["scan_alpha_min"] - 0.05)
    below = dcdc.certify_bounds(paper, "uniform", alpha_min=uniform["alpha_min"] * 0.999)
    assert not below["safe"]


def test_cli_alpha_min_and_certify_bounds(run_dcdc):
    out = run_dcdc("alpha-min", "paper", "--json", "--step", "0.1", check_rc=0)
    result = json.loads(out.stdout)
    for key in ("alpha_min", "binding_pair", "found", "certificate", "scan", "evaluations", "seconds"):
        assert key in result
    assert len(result["binding_pair"]) == 2 and all(result["binding_pair"])
    text = run_dcdc("alpha-min", "paper", check_rc=0).stdout
    assert "alpha_min = 0.41" in text and "binding pair" in text
    run_dcdc("certify-bounds", "paper", check_rc=0)
    broken = run_dcdc("certify-bounds", "paper", "--alpha-min", "0.3", check_rc=1)
    assert "NOT CERTIFIED" in broken.stdout and "witness weights" in broken.stdout
    bad = run_dcdc("certify-bounds", "paper", "--alpha-min", "-1", check_rc=2)
    assert "alpha_min = -1" in bad.stderr
    bad = run_dcdc("alpha-min", "paper", "--step", "-0.1", check_rc=2)
    assert "step" in bad.stderr


def test_identical_leader_sets_are_named(run_dcdc, write_scenario):
    path = write_scenario(("id = 16\nreference = [13.0, -7.5, 0.0]\nleaders = [3, 4]",
                           "id = 16\nleaders = [5, 1]"))
    out = run_dcdc("certify-bounds", str(path), check_rc=1)
    assert "followers 8 and 16 have the same leaders" in out.stdout
    assert "agents 8 and 16" in out.stdout
    assert run_dcdc("alpha-min", str(path)).returncode == 1


def test_fit_certify_policies(squeeze):
    scenario = dcdc.load_scenario(squeeze)
    reported = dcdc.fit_plan(scenario, certify="report")
    assert not reported.report["certification"]["certificate"]["safe"]
    with pytest.raises(dcdc.PlanNotCertified, match="not certified"):
        dcdc.fit_plan(scenario, certify="reject")
    repaired = dcdc.fit_plan(scenario, certify="repair")
    record = repaired.report["certification"]
    assert record["action"].startswith("repaired")
    assert record["certificate"]["safe"] and not record["first_certificate"]["safe"]
    bound = dcdc.alpha_min(scenario, "independent")["alpha_min"]
    assert record["alpha_min_raised_to"] == pytest.approx(bound)
    assert repaired.scenario.team.alpha_min == pytest.approx(bound)
    assert repaired.certify()["safe"]
    with pytest.raises(ValueError, match="certify must be"):
        dcdc.fit_plan(scenario, certify="maybe")


def test_cli_plan_certify(run_dcdc, squeeze, tmp_path):
    out = tmp_path / "plan.npz"
    rejected = run_dcdc("plan", str(squeeze), "-o", str(out), "--certify", "reject", check_rc=1)
    assert "not certified" in rejected.stderr and not out.exists()
    repaired = run_dcdc("plan", str(squeeze), "-o", str(out), "--certify", "repair", check_rc=0)
    assert "certificate: repaired" in repaired.stdout
    run_dcdc("certify", str(out), check_rc=0)
