"""The `dcdc` command, run as a user would (a subprocess of the installed script)."""

import csv
import io

import numpy as np
import pytest

import dcdc


def test_validate_paper_prints_summary(run_dcdc):
    result = run_dcdc("validate", "paper", check_rc=0)
    out = result.stdout
    assert "valid team 'paper'" in out
    assert "16 agents in 3 layers" in out
    assert "B = {1, 2, 3}, C = {4}" in out
    assert "layer 2 (leaders): {5, 6, 7}, beta in [0.2, 0.6], in-neighbours: 2 (3 agents)" in out
    assert "layer 3 (pure followers): {8..16}, beta in [0.35, 0.65]" in out
    assert "2 (delta + epsilon) = 1.6 m" in out
    assert result.stderr == ""


def test_validate_invalid_team_exits_2_naming_agent(run_dcdc, write_scenario):
    path = write_scenario(("leaders = [5, 2]", "leaders = [5, 12]"))
    result = run_dcdc("validate", str(path), check_rc=2)
    assert result.stdout == ""
    assert "agent 9" in result.stderr and "agent 12 of layer 3" in result.stderr
    assert str(path) in result.stderr
    assert "Traceback" not in result.stderr


def test_validate_warns_on_identical_leader_sets(run_dcdc, write_scenario):
    path = write_scenario(("leaders = [6, 2]", "leaders = [2, 5]"),
                          ("reference = [-13.0, -15.0, 0.0]\n", ""))
    result = run_dcdc("validate", str(path), check_rc=0)
    assert "warning: agents 9 and 10 have the same leaders" in result.stderr


def test_validate_missing_file_exits_2(run_dcdc, tmp_path):
    result = run_dcdc("validate", str(tmp_path / "missing.toml"), check_rc=2)
    assert "no such scenario file" in result.stderr


def test_scenario_paper_prints_toml_that_loads_back(run_dcdc, tmp_path):
    result = run_dcdc("scenario", "paper", check_rc=0)
    path = tmp_path / "paper.toml"
    path.write_text(result.stdout)
    again = dcdc.load_scenario(path)
    original = dcdc.load_scenario("paper")
    np.testing.assert_array_equal(again.team.references, original.team.references)
    assert again.to_toml() == original.to_toml()


def _read_csv(text):
    rows = list(csv.reader(io.StringIO(text)))
    return rows[0], np.array([[float(v) for v in row] for row in rows[1:]])


def test_positions_csv_matches_the_api(run_dcdc, tmp_path):
    out = tmp_path / "p.csv"
    result = run_dcdc("positions", "paper", "--times", "0:60:15", "-o", str(out), check_rc=0)
    assert "wrote position of 16 agents at 5 times" in result.stderr
    header, rows = _read_csv(out.read_text())
    assert header == ["t_s", "id", "x_m", "y_m", "z_m"]
    assert rows.shape == (5 * 16, 5)
    s = dcdc.load_scenario("paper")
    d = s.deformation()
    expected = d.positions(d.reference_parameters(), np.array([0, 15, 30, 45, 60.0]))
    np.testing.assert_allclose(rows[:, 2:].reshape(5, 16, 3), expected, rtol=1e-8, atol=1e-7)
    np.testing.assert_array_equal(rows[:16, 1], np.arange(1, 17))
    # at t = 15 s the core leader is at d = (0, 80, 10)
    np.testing.assert_allclose(rows[16 + 3, 2:], [0, 80, 10], atol=1e-7)


def test_positions_npz_with_contraction_and_order(run_dcdc, tmp_path):
    out = tmp_path / "v.npz"
    run_dcdc("positions", "paper", "--times", "0,30", "--alpha", "0.5", "--order", "1",
             "-o", str(out), check_rc=0)
    data = np.load(out)
    assert data["values"].shape == (2, 16, 3)
    np.testing.assert_array_equal(data["agent_ids"], np.arange(1, 17))
    assert str(data["quantity"]) == "velocity" and str(data["unit"]) == "m/s"
    # constant weights: every agent moves with d'(t); at t = 0, (0, 80 * 2 pi / 60, 0)
    np.testing.assert_allclose(data["values"][0], np.tile([0, 80 * 2 * np.pi / 60, 0], (16, 1)),
                               atol=1e-9)
    # the embedded scenario loads back
    from dcdc.scenario import load_scenario_text
    assert load_scenario_text(str(data["scenario"])).team.size == 16


@pytest.mark.parametrize("args, needle", [
    (["--times", "0:70:1"], "70 s is outside the scenario's [0, 60] s"),
    (["--times", "abc"], "expected START:STOP:STEP"),
    (["--times", "0:10:0"], "STEP must be positive"),
    (["--alpha", "0.2"], "--alpha 0.2 is outside the team's [0.5, 1]"),
    (["--order", "5"], "--order 5"),
])
def test_positions_bad_arguments_exit_2(run_dcdc, args, needle):
    result = run_dcdc("positions", "paper", *args, check_rc=2)
    assert needle in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("module", ["dcdc", "dcdc.cli"])
@pytest.mark.parametrize("args", [["--help"], ["plan", "--help"], ["validate", "paper"],
                                  ["positions", "paper", "--times", "abc"]])
def test_python_m_dcdc_is_the_dcdc_command(run_dcdc, module, args):
    """`python -m dcdc` for a Python whose console scripts are not on PATH."""
    import subprocess
    import sys

    script = run_dcdc(*args)
    as_module = subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                               timeout=120, stdin=subprocess.DEVNULL)
    assert (as_module.returncode, as_module.stdout, as_module.stderr) == \
        (script.returncode, script.stdout, script.stderr)
    assert script.stdout or script.stderr
