"""`dcdc run`, the main job, end to end: the example scenarios without the
flight, a short paper scenario with the MAVLink flight on a loopback
harness, and the exit status of a plan that does not certify."""

import json
from pathlib import Path

import numpy as np
import pytest

from dcdc.plan import load_plan

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

SUMMARY_KEYS = ("certified", "clearance_lower_bound_m", "required_m", "sim_max_tracking_error_m",
                "flight_max_tracking_error_m", "delta_m", "seconds_per_stage", "ok", "mission_certified",
                "mission_clearance_lower_bound_m", "mission_phases")


@pytest.mark.parametrize("example", ["gap.toml", "grid100.toml", "paper-px4.toml"])
def test_examples_run_without_flight(run_dcdc, tmp_path, example):
    out = tmp_path / "out"
    cheap = CHEAP_BOUND if example == "paper-px4.toml" else ()  # (299 flights otherwise)
    result = run_dcdc("run", str(EXAMPLES / example), "-o", str(out), "--no-fly", "--json", *cheap,
                      check_rc=0, timeout=600)
    summary = json.loads(result.stdout)
    for key in SUMMARY_KEYS:
        assert key in summary, key
    assert summary["certified"] and summary["ok"]
    assert summary["clearance_lower_bound_m"] > summary["required_m"]
    assert summary["sim_max_tracking_error_m"] <= summary["delta_m"]
    assert summary["flight_max_tracking_error_m"] is None
    if example == "gap.toml":  # a wall with a window: certified clear and measured clear
        assert summary["obstacle_clearance_lower_bound_m"] > 0
        assert summary["sim_min_obstacle_clearance_m"] > summary["obstacle_clearance_lower_bound_m"]
    # The whole mission (homes under the formation's start) is certified too.
    assert summary["mission_certified"]
    assert summary["mission_clearance_lower_bound_m"] > summary["required_m"]
    assert [p["phase"] for p in summary["mission_phases"]][:3] == ["ground", "takeoff", "transit-in"]
    for name in ("plan.npz", "certificate.json", "bounds.json", "mission.npz", "mission.json",
                 "simulation.npz", "summary.json"):
        assert (out / name).exists(), name
    assert list((out / "figures").glob("*.png"))
    assert json.loads((out / "summary.json").read_text())["certified"]
    # The stages' files load on their own.
    # (the timeouts only catch a hang: 100 agents' mission took 120 s on a loaded machine)
    run_dcdc("certify", str(out / "plan.npz"), check_rc=0, timeout=600)
    run_dcdc("certify", str(out / "mission.npz"), check_rc=0, timeout=600)


def test_the_ardupilot_example_is_slowed_until_its_bound_with_the_margin_is_within_delta(run_dcdc, tmp_path):
    """examples/paper-ardupilot.toml at the paper's speed is far above delta
    on ArduPilot; --retime auto slows it until the prediction times 1 + the
    profile's margin (measured on real flights) is within delta over the
    whole mission: the plan 16 real ArduPilot SITL vehicles flew within it."""
    out = tmp_path / "out"
    result = run_dcdc("run", str(EXAMPLES / "paper-ardupilot.toml"), "-o", str(out), "--no-fly",
                      "--retime", "auto", "--homes", "grid:3", "--json", check_rc=0, timeout=600)
    summary = json.loads(result.stdout)
    assert summary["ok"] and summary["mission_certified"]
    assert summary["retime_applied"] > 1.5
    assert summary["prediction_margin"] == 0.15 and summary["prediction_draws"] == 1
    assert summary["predicted_m"] == pytest.approx(1.15 * summary["predicted_point_m"], rel=1e-9)
    assert summary["predicted_m"] <= summary["delta_m"] == 0.5
    assert summary["predicted_watched"] == "the mission from the end of its take-off to its landing"


def test_run_certifies_the_mission_from_a_take_off_grid(run_dcdc, tmp_path):
    """`dcdc run paper --homes grid:3`: the vehicles stand on a 3 m grid, which
    the formation (6.5 m apart) does not: the transit is certified, each phase
    with its own least distance; a grid too dense for 2 (delta + epsilon) is
    refused as bad input, naming the homes."""
    out = tmp_path / "out"
    result = run_dcdc("run", "paper", "-o", str(out), "--no-fly", "--homes", "grid:3", "--json",
                      check_rc=0, timeout=300)
    summary = json.loads(result.stdout)
    assert summary["ok"] and summary["mission_certified"] and summary["mission_homes"] == "grid:3"
    phases = {p["phase"]: p for p in summary["mission_phases"]}
    assert phases["ground"]["clearance_lower_bound_m"] == pytest.approx(3.0)
    assert summary["required_m"] < phases["transit-in"]["clearance_lower_bound_m"] < 3.0
    assert summary["mission_clearance_lower_bound_m"] == min(
        p["clearance_lower_bound_m"] for p in summary["mission_phases"])
    bad = run_dcdc("run", "paper", "-o", str(tmp_path / "bad"), "--no-fly", "--homes", "grid:1",
                   check_rc=2, timeout=300)
    assert "homes 1 and 2 are 1 m apart" in bad.stderr


def test_uncertified_plan_fails_the_run(run_dcdc, tmp_path):
    text = (Path(__file__).resolve().parent / "data" / "gap-shape-target.toml").read_text()
    for old, new in [("alpha_min = 0.5", "alpha_min = 0.1"),
                     ('scale = [0.5, 1.0, 1.0]\naxes = "x"\nweight = 10.0',
                      'scale = [0.2, 0.2, 1.0]\naxes = "xy"\nweight = 1000.0')]:
        text = text.replace(old, new)
    path = tmp_path / "squeeze.toml"
    path.write_text(text)
    out = tmp_path / "out"
    result = run_dcdc("run", str(path), "-o", str(out), "--certify", "report", "--start", "reference",
                      "--json", check_rc=1)
    summary = json.loads(result.stdout)
    assert not summary["certified"] and not summary["ok"]
    assert summary["flight_skipped"] == "plan not certified"
    assert (out / "certificate.json").exists() and not (out / "flight.npz").exists()


def test_short_paper_run_flies_over_mavlink(run_dcdc, write_scenario, tmp_path):
    path = write_scenario(("tf = 60.0", "tf = 12.0"))
    out = tmp_path / "out"
    result = run_dcdc("run", str(path), "-o", str(out), "--json", timeout=600)
    summary = json.loads(result.stdout)
    assert result.returncode == 0, ({k: v for k, v in summary.items() if k != "seconds_per_stage"},
                                    result.stderr[-3000:])
    assert summary["certified"] and summary["ok"] and summary["flight_ok"]
    assert summary["flight_max_tracking_error_m"] <= summary["delta_m"]
    assert summary["flight_min_distance_m"] > summary["two_epsilon_m"]
    with np.load(out / "flight.npz") as flight:
        assert flight["actual_enu"].shape[1:] == (16, 3)
        assert list(flight["agent_ids"]) == list(range(1, 17))
    assert (out / "report.html").exists()
    assert set(summary["seconds_per_stage"]) >= {"bounds", "plan", "certify", "show", "simulate", "fly", "report"}
    # The certified mission as a Skybrush show, read back: every drone, certified as written.
    assert summary["show_written"] and summary["show_ok"]
    assert summary["show_clearance_lower_bound_m"] > summary["required_m"]
    from dcdc.show import read_show

    show = read_show(out / "show.skyc")
    # (each drone's curve ends where it lands: the mission's last phase, on the ground, is left out)
    ground = summary["mission_phases"][-1]
    assert show.n == 16 and ground["phase"] == "ground"
    assert show.end_s == pytest.approx(ground["t_start_s"], abs=1e-3)
    assert set(summary["mission_seconds"]) == {"build", "prediction", "certificate", "stop certificate"}


# The prediction's bound from 8 flights (the 80% bound of the p80) instead of 299: the tests ask
# what the run does with its bound; tests/test_predict_bound.py checks the bound itself.
CHEAP_BOUND = ("--quantile", "0.8", "--confidence", "0.8")


def _px4_short(write_scenario):
    """The first 8 s of the paper plan on the px4 profile (10 m/s: beyond its tilt limit), with
    delta = 1 m (its estimate's wander leaves about 0.7 m at any speed: examples/paper-px4.toml)."""
    return write_scenario(("tf = 60.0", "tf = 8.0"), ("delta = 0.5", "delta = 1.0"),
                          ("[team]", '[vehicle]\nprofile = "px4"\n\n[team]'))


def test_run_does_not_fly_a_plan_predicted_above_delta(run_dcdc, write_scenario, tmp_path):
    """The paper plan on the px4 profile: predicted metres off, not flown, a factor proposed."""
    out = tmp_path / "out"
    result = run_dcdc("run", str(_px4_short(write_scenario)), "-o", str(out), "--json", *CHEAP_BOUND, timeout=600)
    assert result.returncode == 1, result.stderr[-2000:]
    summary = json.loads(result.stdout)
    assert summary["profile"] == "px4" and summary["certified"] and not summary["ok"]
    assert summary["delta_predicted_m"] > 2.0 and not summary["predicted_within_delta"]
    assert 2.0 < summary["retime_suggested"] < 8.0 and summary["retime_applied"] == 1.0
    assert "above delta" in summary["flight_skipped"] and "--retime auto" in summary["flight_skipped"]
    assert not (out / "flight.npz").exists()
    assert f"needs {summary['retime_suggested']:g}x its duration" in result.stderr
    prediction = json.loads((out / "prediction.json").read_text())
    factors = [k for k, _ in prediction["search"]["tries"]]
    errors = dict(prediction["search"]["tries"])
    assert errors[summary["retime_suggested"]] <= 1.0  # the factor found is within delta ...
    # ... and the smallest tried, to the two decimals it is rounded up to
    assert all(errors[k] > 1.0 for k in factors if k < summary["retime_suggested"] - 0.01)


def test_run_retime_auto_flies_the_retimed_plan_within_delta(run_dcdc, write_scenario, tmp_path):
    out = tmp_path / "out"
    result = run_dcdc("run", str(_px4_short(write_scenario)), "-o", str(out), "--retime", "auto",
                      "--json", *CHEAP_BOUND, timeout=900)
    summary = json.loads(result.stdout)
    # The prediction covers what the bridge watches (the mission from the top
    # of its take-off to its landing), every phase within delta, the
    # transits slowed or the plan retimed further in the mission if need be.
    assert list(summary["predicted_by_phase_m"]) == ["transit-in", "lead-in", "plan", "lead-out", "transit-out"]
    assert max(summary["predicted_by_phase_m"].values()) <= summary["predicted_m"] <= summary["delta_m"]
    assert summary["plan_predicted_m"] <= summary["delta_m"]
    # The flight is one more draw of the estimator's error (its random walk
    # begins at the vehicle's boot, not where the prediction's does), and the
    # bound here is only the p80's: it keeps delta, or the monitor sees the
    # breach and the certified stop keeps the team apart.
    c = summary["flight_contingency"]
    flight = json.loads((out / "flight.json").read_text())
    if c is None:
        assert result.returncode == 0 and summary["ok"], (summary, result.stderr[-3000:])
        assert flight["assurance"]["max_setpoint_error_m"] <= summary["delta_m"]
        assert summary["delta_flown_m"] <= summary["delta_m"]   # on dcdc-sitl's px4 profile
    else:
        first = flight["assurance"]["first_breach"]
        assert c["kind"] == first["kind"] == "tracking" and first["value"] > summary["delta_m"], first
        assert c["least_distance_m"] > summary["two_epsilon_m"] and result.returncode == 1
    assert summary["retime_applied"] == summary["retime_suggested"] > 1.0
    assert summary["duration_s"] == pytest.approx(8.0 * summary["retime_applied"])
    assert summary["delta_predicted_m"] <= summary["delta_m"]
    assert summary["predicted_point_m"] <= summary["predicted_m"] == summary["delta_predicted_m"]
    assert summary["prediction_draws"] == 8 and summary["prediction_quantile"] == 0.8
    assert summary["delta_assumed_m"] == summary["delta_m"] == 1.0
    retimed, original = load_plan(out / "plan.npz"), load_plan(out / "plan-original.npz")
    assert retimed.tf == pytest.approx(original.tf * summary["retime_applied"])
    assert json.loads((out / "certificate.json").read_text())["clearance_lower_bound_m"] == \
        pytest.approx(original.certify()["clearance_lower_bound_m"], abs=1e-9)
    report = (out / "report.html").read_text()
    assert "Tracking: delta assumed, predicted, flown" in report and "px4" in report


def test_a_stage_is_one_function_with_its_header_time_and_output(tmp_path):
    """The room the next stage (the mission) goes into: a function under
    dcdc.run.stage, numbered after the stages before it, its output kept
    under its name, and skipped silently, with its reason, by `unless`."""
    from dcdc.run import RunContext, RunOptions, stage

    lines = []
    ctx = RunContext(out=tmp_path, scenario=None, options=RunOptions(fly=False), echo=lines.append,
                     vehicle=None, summary={}, seconds={"validate": 0.0})

    @stage(lambda c: f"{len(c.results)} results so far")
    def mission(c):
        c.echo("  its own line")
        return {"phases": 5}

    @stage("a flight", unless=lambda c: None if c.options.fly else "--no-fly")
    def fly(c):
        raise AssertionError("a skipped stage does not run")

    assert mission(ctx) == {"phases": 5} and fly(ctx) is None
    assert lines == ["[2] mission: 0 results so far", "  its own line"]
    assert ctx.results == {"mission": {"phases": 5}, "fly": None} and ctx.skipped == {"fly": "--no-fly"}
    assert list(ctx.seconds) == ["validate", "mission"] and ctx.seconds["mission"] >= 0.0


def test_run_is_its_list_of_stages():
    import dcdc.run

    assert [s.__name__ for s in dcdc.run.STAGES] == ["validate", "bounds", "plan", "certify", "predict",
                                                     "mission", "show", "simulate", "fly", "report"]
    with pytest.raises(ValueError, match="retime must be 'off' or 'auto'"):
        dcdc.run.run(None, "/nonexistent/never-made", retime_policy="sometimes")
