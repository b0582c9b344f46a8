"""The bounds certificate on show-scale generated teams: random
falsification never below its bound, the witness reproduces its upper
bound, deep teams decided in few boxes, and a search that always answers
(budget, box limit, progress, Ctrl-C)."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dcdc

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def positions(scenario, alpha, pick):
    """Positions relative to the path (N x 3, by agent id) for a uniform
    alpha and each follower's weights from pick(agent, beta_min, beta_max)."""
    data = scenario.data
    bounds = {a: (layer["beta_min"], layer["beta_max"])
              for layer in data["team"]["layers"] for a in layer["agents"]}
    boundary = set(data["team"]["boundary_leaders"])
    r = {}
    for agent in data["agents"]:  # leaders come first (generated ids)
        i = agent["id"]
        if "leaders" not in agent:
            r[i] = alpha * np.array(agent["reference"]) if i in boundary else np.zeros(3)
        else:
            w = pick(agent, *bounds[i])
            r[i] = sum(wj * r[j] for wj, j in zip(w, agent["leaders"]))
    ids = sorted(r)
    return ids, np.array([r[i] for i in ids])


def falsify(scenario, samples, seed):
    """The smallest Chebyshev distance over random admissible two-leader
    weights (half of them at a bound), at the range's smallest alpha."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    alpha = scenario.team.alpha_min

    def pick(agent, lo, hi):
        x = rng.choice([lo, hi]) if rng.random() < 0.5 else rng.uniform(lo, hi)
        return [x, 1.0 - x]

    best = np.inf
    for _ in range(samples):
        _, r = positions(scenario, alpha, pick)
        d, _ = cKDTree(r).query(r, k=2, p=np.inf)
        best = min(best, d[:, 1].min())
    return best


@pytest.mark.parametrize("spacing, beta, verdict", [(4.0, (0.35, 0.65), "NOT CERTIFIED"),
                                                    (8.0, (0.45, 0.55), "SAFE")])
def test_generated_team_never_above_falsification(spacing, beta, verdict):
    scenario = dcdc.layered_team(289, spacing_m=spacing, beta=beta)
    cert = dcdc.certify_bounds(scenario, "uniform")
    assert cert["verdict"] == verdict and cert["decided"]
    assert cert["clearance_lower_bound_m"] <= cert["clearance_upper_bound_m"]
    assert cert["clearance_lower_bound_m"] <= falsify(scenario, 200, seed=1) + 1e-9
    # The witness weights bring the worst pair exactly as close as reported.
    witness = cert["witness"]
    ids, r = positions(scenario, witness["alpha"]["1"],
                       lambda agent, lo, hi: list(witness["beta"][str(agent["id"])].values()))
    a, b = (ids.index(i) for i in cert["worst_pair"])
    assert np.abs(r[a] - r[b]).max() == pytest.approx(cert["clearance_upper_bound_m"], abs=1e-9)


def test_deep_team_is_decided_in_few_boxes():
    """Six layers of shared ancestors: with every agent's remainder an
    interval of its own (counted once for each agent of a pair), 2.5 M boxes
    left this team UNDECIDED; with the remainders kept symbolic it is SAFE
    in tens of thousands."""
    scenario = dcdc.layered_team(1000, spacing_m=8.0, beta=(0.45, 0.55))
    cert = dcdc.certify_bounds(scenario, "uniform", max_boxes=300_000)
    assert cert["verdict"] == "SAFE", (cert["stopped"], cert["open_pair_count"])
    assert cert["clearance_lower_bound_m"] > cert["required_m"]


def test_show_example_certifies_within_a_small_budget(run_dcdc):
    result = run_dcdc("certify-bounds", str(EXAMPLES / "grid1000.toml"), "--budget", "30", "--json",
                      check_rc=0)
    cert = json.loads(result.stdout)
    assert cert["verdict"] == "SAFE" and cert["open_pair_count"] == 0


def test_box_limit_gives_undecided_with_open_pairs():
    scenario = dcdc.layered_team(289, spacing_m=8.0, beta=(0.45, 0.55))
    full = dcdc.certify_bounds(scenario, "uniform")
    cert = dcdc.certify_bounds(scenario, "uniform", max_boxes=50)
    assert cert["verdict"] == "UNDECIDED" and cert["stopped"] == "box limit" and not cert["decided"]
    assert cert["boxes"] <= 50
    assert cert["open_pair_count"] > 0 and cert["open_pairs"]
    ids = {a["id"] for a in scenario.data["agents"]}
    assert all(a in ids and b in ids for a, b in cert["open_pairs"])
    # What it proved is still true, only weaker.
    assert cert["clearance_lower_bound_m"] <= full["clearance_lower_bound_m"]
    assert cert["clearance_upper_bound_m"] >= full["clearance_upper_bound_m"]


def test_budget_stops_the_search():
    scenario = dcdc.layered_team(1000)
    cert = dcdc.certify_bounds(scenario, "uniform", budget_s=0.001)
    assert cert["stopped"] == "budget"
    assert cert["verdict"] in ("UNDECIDED", "NOT CERTIFIED")
    assert cert["clearance_lower_bound_m"] <= cert["clearance_upper_bound_m"]
    with pytest.raises(ValueError, match="budget"):
        dcdc.certify_bounds(scenario, "uniform", budget_s=0.0)


def test_progress_reports_and_can_stop_the_search():
    scenario = dcdc.layered_team(289)
    seen = []

    def progress(p):
        seen.append(p)
        return False

    cert = dcdc.certify_bounds(scenario, "uniform", progress=progress)
    assert cert["stopped"] == "interrupted"
    assert len(seen) == 1
    p = seen[0]
    assert p["phase"] == "pairs" and p["pairs_total"] > 0 and p["required_m"] == pytest.approx(1.6)
    assert dcdc.certify_bounds(scenario, "uniform", progress=lambda p: True)["stopped"] != "interrupted"


def test_ctrl_c_prints_the_partial_answer(tmp_path):
    """Independent alphas on 10,000 agents whose witness is 1.63 m against
    the required 1.6 m: minutes of search, interrupted after its first
    progress line."""
    path = tmp_path / "team10000.toml"
    path.write_text(dcdc.layered_team(10_000, spacing_m=8.0, beta=(0.47, 0.53)).to_toml())
    # Ctrl-C's default handling in the child even where the test runner
    # ignores SIGINT (pytest-xdist's workers do, and a child inherits that).
    process = subprocess.Popen([sys.executable, "-m", "dcdc.cli", "certify-bounds", str(path), "--mode",
                                "independent"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               stdin=subprocess.DEVNULL,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = process.stderr.readline()  # the first progress line comes after 2 s
        assert "bounds:" in line, line
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, (out, err)
    assert "search interrupted" in out
    assert "UNDECIDED (interrupted)" in out, out
