"""`--json` prints exactly one JSON object on stdout, on success and on every
way a command can end without its result: bad input (argparse's own errors
too), a refusal, Ctrl-C. The human message still goes to stderr and the exit
status is the one without --json."""

import json

import pytest

from dcdc.cli import build_parser, main


def _one_object(stdout):
    """stdout parsed as exactly one JSON object (json.loads refuses trailing data)."""
    value = json.loads(stdout)
    assert isinstance(value, dict), stdout
    return value


def _assert_error(result, command, status, kind):
    assert result.returncode == status, (result.returncode, result.stdout, result.stderr)
    error = _one_object(result.stdout)
    assert error == {"ok": False, "command": command, "exit_status": status, "kind": kind,
                     "error": error["error"]}
    assert error["error"] and error["error"] in result.stderr
    assert "Traceback" not in result.stderr
    return error


@pytest.fixture
def twins(write_scenario):
    """Followers 8 and 16 with the same leaders and bounds: the fit puts them
    together, and no alpha range can repair that (a refusal in about a second)."""
    return write_scenario(("id = 16\nreference = [13.0, -7.5, 0.0]\nleaders = [3, 4]",
                           "id = 16\nleaders = [5, 1]"))


# Every command with --json, on one of its bad-input paths.
BAD_INPUT = {
    "plan": ["plan", "{missing}.toml", "-o", "{tmp}/p.npz"],
    "retime": ["retime", "{missing}.npz", "--factor", "2", "-o", "{tmp}/r.npz"],
    "certify": ["certify", "{missing}.npz"],
    "mission": ["mission", "{missing}.npz", "--homes", "grid:3", "-o", "{tmp}/m.npz"],
    "export": ["export", "{missing}.npz", "--format", "skyc", "-o", "{tmp}/s.skyc"],
    "certify-bounds": ["certify-bounds", "paper", "--alpha-min", "-1"],
    "alpha-min": ["alpha-min", "paper", "--step", "-0.1"],
    "run": ["run", "{missing}.toml", "-o", "{tmp}/run"],
    "fly": ["fly", "{missing}.npz", "-o", "{tmp}/f.npz"],
    "simulate": ["simulate", "{missing}.npz", "-o", "{tmp}/s.npz"],
    "campaign": ["campaign", "{missing}.npz", "--runs", "3", "-o", "{tmp}/c"],
    "calibrate": ["calibrate", "{missing}.ulg", "-o", "{tmp}/v.toml"],
}


def test_every_command_with_json_has_a_failure_case_here():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    with_json = {name for name, p in sub.choices.items() if p.get_default("json") is not None}
    assert with_json == set(BAD_INPUT)


@pytest.mark.parametrize("command", sorted(BAD_INPUT))
def test_bad_input_with_json_prints_one_error_object(run_dcdc, tmp_path, command):
    args = [a.format(missing=tmp_path / "missing", tmp=tmp_path) for a in BAD_INPUT[command]]
    error = _assert_error(run_dcdc(*args, "--json"), command, 2, "bad_input")
    assert f"dcdc {command}: error: {error['error']}" in run_dcdc(*args).stderr


def test_without_json_stdout_stays_empty_on_error(run_dcdc, tmp_path):
    result = run_dcdc("certify", str(tmp_path / "missing.npz"), check_rc=2)
    assert result.stdout == "" and "no such plan file" in result.stderr


@pytest.mark.parametrize("args, needle", [
    (["plan", "paper", "--json"], "the following arguments are required: -o/--output"),
    (["certify-bounds", "paper", "--budget", "-1", "--js"], "argument --budget"),
    (["certify", "x.npz", "--json", "--bogus"], "unrecognized arguments: --bogus"),
])
def test_argparse_errors_with_json_print_one_error_object(run_dcdc, args, needle):
    result = run_dcdc(*args)
    error = _assert_error(result, args[0], 2, "bad_input")
    assert needle in error["error"]
    assert result.stderr.startswith("usage: dcdc ")  # argparse's own message, unchanged


def test_json_after_double_dash_is_not_the_option(run_dcdc):
    result = run_dcdc("certify", "--", "--json", check_rc=2)
    assert result.stdout == ""


@pytest.mark.parametrize("policy", ["reject", "repair"])
def test_a_plan_refused_by_its_certificate_prints_one_error_object(run_dcdc, twins, tmp_path, policy):
    out = tmp_path / "twins.npz"
    result = run_dcdc("plan", str(twins), "-o", str(out), "--certify", policy, "--json")
    error = _assert_error(result, "plan", 1, "not_certified")
    assert "agents 8 and 16" in error["error"] and error["error"].endswith("; no plan written")
    assert ("repair failed" in error["error"]) == (policy == "repair")
    assert not out.exists()


def test_certificate_verdicts_stay_results(run_dcdc, twins):
    """A bounds certificate that does not hold is a result (exit 1), not an error object."""
    result = run_dcdc("alpha-min", str(twins), "--json", check_rc=1)
    value = _one_object(result.stdout)
    assert value["found"] is False and "ok" not in value


def _in_process(capsys, *args):
    code = main(list(args))
    captured = capsys.readouterr()
    return code, _one_object(captured.out), captured.err


def test_beyond_the_profile_even_retimed_is_an_error_object(capsys, tmp_path, monkeypatch):
    import dcdc.feasibility

    monkeypatch.setattr(dcdc.feasibility, "feasible_factor", lambda plan: None)
    code, error, err = _in_process(capsys, "plan", "paper", "-o", str(tmp_path / "p.npz"), "--feasible",
                                   "--json")
    assert code == 1 and error["kind"] == "not_feasible" and error["exit_status"] == 1
    assert f"dcdc plan: {error['error']}\n" in err and "even retimed x64" in error["error"]
    assert not (tmp_path / "p.npz").exists()


def test_ctrl_c_is_an_error_object(capsys, tmp_path, monkeypatch):
    import dcdc.cli.plan

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dcdc.cli.plan, "fit_plan", interrupted)
    code, error, err = _in_process(capsys, "plan", "paper", "-o", str(tmp_path / "p.npz"), "--json")
    assert code == 130
    assert error == {"ok": False, "command": "plan", "exit_status": 130, "kind": "interrupted",
                     "error": "interrupted"}
    assert err.endswith("dcdc plan: interrupted\n")


def test_an_interrupted_campaign_says_how_many_runs_it_wrote(capsys, tmp_path, monkeypatch):
    import dcdc.campaign

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dcdc.campaign, "run_campaign", interrupted)
    code, error, err = _in_process(capsys, "campaign", "plan.npz", "--runs", "4", "-o", str(tmp_path / "c"),
                                   "--json")
    assert code == 130 and error["kind"] == "interrupted" and error["runs_written"] == 0
    assert err == f"\ndcdc campaign: {error['error']}\n" and "--resume continues" in err


def test_a_job_that_could_not_run_is_an_error_object(capsys, tmp_path, monkeypatch):
    import dcdc.run

    def no_harness(*args, **kwargs):
        raise RuntimeError("dcdc-sitl did not start")

    monkeypatch.setattr(dcdc.run, "fly", no_harness)
    code, error, err = _in_process(capsys, "fly", "plan.npz", "-o", str(tmp_path / "f.npz"), "--json")
    assert code == 1 and error["kind"] == "failed" and error["error"] == "dcdc-sitl did not start"
    assert err == "dcdc fly: error: dcdc-sitl did not start\n"
