"""Vehicle profiles: the scenario's [vehicle] table, the autopilot cascades
in the simulator, and the px4 profile replayed against a real PX4's logs
(tests/data/px4-sih)."""
from pathlib import Path

import numpy as np
import pytest

import dcdc
from dcdc import calibration, profiles
from dcdc.scenario import ScenarioError, load_scenario, load_scenario_text

DATA = Path(__file__).resolve().parent / "data" / "px4-sih"
TOLERANCE = 0.30  # the issue's bar: the profile's p50 and p95 within 30% of PX4's


@pytest.fixture(scope="module")
def replays():
    """Vehicles 1 (a boundary leader) and 4 (the core leader) of both flights."""
    return {lap: calibration.compare(DATA / f"{lap}.npz", profiles.profile("px4"), vehicles=[1, 4])
            for lap in ("lap60", "lap120")}


def _ratio(row, stat):
    return row["model"][stat] / row["real"][stat]


@pytest.mark.parametrize("lap", ["lap60", "lap120"])
def test_px4_profile_median_error_within_30_percent_of_real_px4(replays, lap):
    for row in replays[lap]:
        assert abs(_ratio(row, "p50_m") - 1) <= TOLERANCE, (lap, row)


def test_px4_profile_p95_error_within_30_percent_on_the_paper_lap(replays):
    for row in replays["lap60"]:
        assert abs(_ratio(row, "p95_m") - 1) <= TOLERANCE, row


def test_px4_profile_p95_error_within_30_percent_on_the_slow_lap(replays):
    for row in replays["lap120"]:
        assert abs(_ratio(row, "p95_m") - 1) <= TOLERANCE, row


def test_px4_profiles_estimator_error_is_what_the_logs_measure():
    """The px4 profile's EST_VEL_* are PX4's own estimator error, measured from
    the logs' estimate (its velocity against the rate of its position), not
    fitted to the tracking figures; with them off, the slow lap's p95 misses
    the bar on a vehicle (the gap the model closes)."""
    measured = calibration.estimator_error([DATA / "lap60.npz", DATA / "lap120.npz"])
    default = profiles.profile("px4").px4
    for key, value in profiles.PX4_SIH_ESTIMATOR.items():
        assert getattr(default, key) == value
        assert measured[key] == pytest.approx(value, rel=0.02), key
    off = profiles.profile("px4", {"EST_VEL_NOISE_XY": 0.0, "EST_VEL_NOISE_Z": 0.0})
    rows = calibration.compare(DATA / "lap120.npz", off, vehicles=[1, 4])
    assert any(_ratio(row, "p95_m") < 1 - TOLERANCE for row in rows), rows


def test_px4_profile_saturates_its_tilt_where_px4_did(replays):
    for row in replays["lap60"]:  # held at MPC_TILTMAX_AIR = 45 degrees most of the lap
        assert row["real"]["tilt_at_limit"] > 0.5 and row["model"]["tilt_at_limit"] > 0.5, row
        assert abs(row["model"]["tilt_at_limit"] - row["real"]["tilt_at_limit"]) < 0.1, row
        assert row["tilt_limit_agreement"] > 0.85, row
    for row in replays["lap120"]:  # about 26 degrees, never at the limit
        assert row["real"]["tilt_at_limit"] == 0 and row["model"]["tilt_at_limit"] == 0, row
        assert abs(row["model"]["tilt_p50_deg"] - row["real"]["tilt_p50_deg"]) < 2.0, row


def test_the_paper_profile_is_the_default_and_unchanged():
    scenario = load_scenario("paper")
    assert scenario.profile().name == "paper" and scenario.profile().controller == "iofl"
    assert "[vehicle]" not in scenario.to_toml()
    plan = dcdc.fit_plan(scenario)
    result = dcdc.simulate(plan, record_rate_hz=0)
    assert result.summary["vehicle"]["profile"] == "paper"
    assert result.summary["max_tracking_error_m"] < 1e-5  # Table I under IOFL, matched start


def test_the_paper_plan_on_the_px4_profile_breaks_delta(write_scenario):
    scenario = load_scenario(write_scenario(("[team]", '[vehicle]\nprofile = "px4"\n\n[team]')))
    assert scenario.profile().controller == "px4"
    plan = dcdc.fit_plan(scenario)
    summary = dcdc.simulate(plan, record_rate_hz=0).summary
    assert summary["controller"] == "px4" and summary["vehicle"]["profile"] == "px4"
    assert summary["max_tracking_error_m"] > 5.0  # the real PX4: 9.6 m
    assert summary["max_tilt_setpoint_deg"] == pytest.approx(45.0, abs=0.01)
    assert summary["tilt_limited_steps"] > 0
    assert not summary["tracking_within_delta"]


def test_overrides_reach_the_simulation(write_scenario):
    text = '[vehicle]\nprofile = "px4"\nMPC_TILTMAX_AIR = 35.0\ndrag_linear = [1.5, 1.5, 1.5]\n\n[team]'
    scenario = load_scenario(write_scenario(("[team]", text)))
    p = scenario.profile()
    assert p.px4.MPC_TILTMAX_AIR == 35.0 and list(p.quad.drag_linear) == [1.5, 1.5, 1.5]
    assert "MPC_TILTMAX_AIR = 35.0" in scenario.to_toml()
    summary = dcdc.simulate(dcdc.fit_plan(scenario), record_rate_hz=0).summary
    assert summary["max_tilt_setpoint_deg"] == pytest.approx(35.0, abs=0.01)
    again = load_scenario_text(scenario.to_toml())
    assert again.profile().px4.MPC_TILTMAX_AIR == 35.0 and again.vehicle == scenario.vehicle


@pytest.mark.parametrize("text, needles", [
    ('profile = "betaflight"', ["vehicle.profile", "betaflight", "paper, px4, ardupilot"]),
    ('profile = "px4"\nPSC_VELXY_P = 2.0', ["PSC_VELXY_P", "not a parameter of the 'px4' profile"]),
    ('profile = "px4"\nMPC_TILTMAX_AIR = 95.0', ["MPC_TILTMAX_AIR", "95"]),
    ('profile = "ardupilot"\nmass_kg = 0.0', ["mass_kg", "0.0"]),
    ('profile = "px4"\ndrag_linear = 1.0', ["drag_linear", "three numbers"]),
    ('profile = "px4"\nEST_VEL_NOISE_XY = -0.2', ["EST_VEL_NOISE_XY", "-0.2"]),
    ('profile = "px4"\nEST_SEED = 1.5', ["EST_SEED", "integer"]),
])
def test_bad_vehicle_tables_name_file_line_key_and_value(write_scenario, text, needles):
    path = write_scenario(("[team]", f"[vehicle]\n{text}\n\n[team]"))
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert f"{path}:" in message, message
    for needle in needles:
        assert needle in message, message


def test_every_profile_number_is_documented():
    """docs/simulator.md's profile table lists every autopilot parameter and body key."""
    doc = (Path(__file__).resolve().parent.parent / "docs" / "simulator.md").read_text()
    for name in ("px4", "ardupilot"):
        for key in profiles.autopilot_keys(name):
            assert f"`{key}`" in doc, key
    for key in profiles.BODY_KEYS:
        assert f"`{key}`" in doc, key


def test_replay_refuses_a_log_without_offboard(tmp_path):
    data = dict(np.load(DATA / "lap120.npz"))
    data = {k: v for k, v in data.items() if k.startswith("v1_")}
    data["v1_nav_state"] = np.full_like(data["v1_nav_state"], 4.0)
    np.savez(tmp_path / "hold.npz", **data)
    with pytest.raises(ValueError, match="no OFFBOARD samples"):
        calibration.compare(tmp_path / "hold.npz")


def test_dcdc_sitl_flies_its_autopilots_profile_by_default():
    from dcdc_sitl.harness import Harness, HarnessOptions

    assert Harness(HarnessOptions()).vehicle_profile().name == "px4"
    assert Harness(HarnessOptions(autopilot="ardupilot")).vehicle_profile().name == "ardupilot"
    assert Harness(HarnessOptions(profile="paper")).vehicle_profile().controller == "iofl"
    assert "profile" in (HarnessOptions(profile="betaflight").check() or "")


def test_the_bank_reports_the_position_estimate_error_its_autopilot_flies_on():
    """EST_POS_* gives each vehicle its own seeded position-estimate error; the
    calibration compares truth + that error with PX4's logged estimate."""
    def errors(overrides, seed_stream=None):
        bank = dcdc.VehicleBank(3, rate_hz=500.0, ground_z=None,
                                **profiles.profile("px4", overrides).bank_kwargs())
        if seed_stream is not None:
            bank.seed_estimator(0, seed_stream)
        return bank.position_estimate_errors()

    assert not errors({}).any()
    on = {"EST_POS_NOISE_XY": 0.3, "EST_POS_NOISE_Z": 0.1}
    e = errors(on)
    assert e.shape == (3, 3) and np.all(e != 0) and len({tuple(r) for r in e}) == 3
    assert np.array_equal(errors(on), e)                      # seeded: the same again
    assert np.array_equal(errors(on, seed_stream=2)[0], e[2])  # vehicle 0 on vehicle 2's stream
    assert not np.array_equal(errors({**on, "EST_SEED": 5}), e)


@pytest.mark.parametrize("cls", [dcdc._core.Px4Params, dcdc._core.ArduPilotParams])
def test_every_bound_autopilot_parameter_is_validated_under_its_name(cls):
    """The parameter names are written twice in C++ (the bindings' table and
    IsValid): every name a scenario can set must be one IsValid checks."""
    for name in cls.names():
        params = cls()
        assert params.is_valid() == "", params.is_valid()
        setattr(params, name, float("nan"))
        assert name in params.is_valid(), name
