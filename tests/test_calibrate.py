"""dcdc calibrate on logs written by the tests (tests/logfiles.py: a flight
of a known body on the C++ VehicleBank, as PX4 ULog and ArduPilot DataFlash):
the fits recover the body, the replay matches, the table loads in a scenario,
and bad logs are refused with the file and what is missing."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dcdc.calibrate import LogError, calibrate, read_log
from dcdc.scenario import ScenarioError, load_scenario

import logfiles

PX4_TRUE = {"drag_linear": 1.4, "EST_VEL_NOISE_XY": 0.0, "EST_VEL_NOISE_Z": 0.0,
            "EST_POS_NOISE_XY": 0.1, "EST_POS_TAU": 1.0}
PX4_PARAMS = {"MPC_XY_P": 1.1, "MPC_TILTMAX_AIR": 40.0, "SIH_MASS": 1.0, "MPC_THR_HOVER": 0.5,
              "MC_ROLL_P": 6.5}
AP_PARAMS = {"WPNAV_SPEED": 800.0, "ANGLE_MAX": 3500.0, "PSC_POSXY_P": 1.0, "PSC_VELXY_IMAX": 900.0,
             "ATC_ANG_RLL_P": 4.5}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    px4 = logfiles.fly("px4", PX4_TRUE, speed=5.0)
    ap = logfiles.fly("ardupilot", {}, speed=6.0)
    return {"folder": folder, "px4_flight": px4, "ap_flight": ap,
            "ulg": logfiles.write_ulog(folder / "circle.ulg", px4, PX4_PARAMS),
            "bin": logfiles.write_dataflash(folder / "circle.bin", ap, AP_PARAMS)}


@pytest.fixture(scope="module")
def px4(logs):
    return calibrate([logs["ulg"]])


def test_px4_fit_recovers_the_body_it_was_flown_with(px4):
    o = px4.overrides
    assert o["drag_linear"][0] == pytest.approx(1.4, rel=0.03)
    assert o["drag_linear"][1] == pytest.approx(1.4, rel=0.03)
    assert o["drag_linear"][2] == 1.0                      # body z: the profile's, not fitted
    assert o["MPC_THR_HOVER"] == pytest.approx(9.80665 / 20.0, abs=0.01)
    assert o["max_thrust_n"] == pytest.approx(20.0, rel=0.03)
    assert o["EST_POS_NOISE_XY"] == pytest.approx(0.1, abs=0.04)
    assert o["EST_VEL_NOISE_XY"] == 0.0
    assert o["MPC_XY_P"] == 1.1 and o["MPC_TILTMAX_AIR"] == 40.0 and o["mass_kg"] == 1.0
    assert "MC_ROLL_P" in px4.fits["parameters"].details["unused"]
    assert "SIH_MASS" in px4.notes["mass_kg"] and "drag fit" in px4.notes["drag_linear"]


def test_px4_replay_of_its_own_log_agrees(px4):
    (row,) = px4.rows
    assert row["use"] == "fitted" and row["samples"] > 200
    assert 0.8 < row["ratio"]["max_m"] < 1.2 and 0.8 < row["ratio"]["p95_m"] < 1.2
    assert set(row["real"]) == {"p50_m", "p95_m", "max_m"} and "baseline" in row


def test_ardupilot_parameters_are_converted_to_si_and_the_drag_fitted(logs):
    result = calibrate([logs["bin"]], autopilot="ardupilot", replay=False)
    o = result.overrides
    assert o["WPNAV_SPEED"] == 8.0 and o["ANGLE_MAX"] == 35.0 and o["PSC_VELXY_IMAX"] == 9.0
    assert "3500 cdeg" in result.notes["ANGLE_MAX"]
    body = result.vehicle.quad
    assert o["drag_quadratic"][0] == pytest.approx(body.drag_quadratic[0], rel=0.05)
    assert o["drag_linear"][0] == pytest.approx(0.7238, rel=0.1)
    assert o["MOT_THST_HOVER"] == pytest.approx(0.235, abs=0.01)
    assert "ATC_ANG_RLL_P" in result.fits["parameters"].details["unused"]
    assert "measured only" in result.fits["estimator"].summary
    log = result.logs[0]
    assert log.sources["setpoint"] == "GUIP (NED)"
    moving = slice(560, 880)
    assert np.abs(log.sp_position[moving] - logs["ap_flight"]["sp_p"][moving]).max() < 0.05


def test_ardupilot_4_7_names_are_read_in_their_own_units(logs):
    path = logfiles.write_dataflash(logs["folder"] / "ac48.bin", logs["ap_flight"], {
        "WPNAV_SPD": 7.5, "ATC_ANGLE_MAX": 32.0, "PSC_NE_POS_P": 1.2, "PSC_NE_VEL_IMAX": 8.0,
        "PSC_D_ACC_P": 0.05, "PSC_D_ACC_I": 0.1})
    o = calibrate([path], replay=False).overrides
    assert (o["WPNAV_SPEED"], o["ANGLE_MAX"], o["PSC_POSXY_P"], o["PSC_VELXY_IMAX"]) == (7.5, 32.0, 1.2, 8.0)
    assert o["PSC_ACCZ_P"] == pytest.approx(0.5) and o["PSC_ACCZ_I"] == pytest.approx(1.0)


def test_a_held_out_log_is_replayed_not_fitted(logs):
    slow = logfiles.write_ulog(logs["folder"] / "slow.ulg",
                               logfiles.fly("px4", PX4_TRUE, speed=3.0), PX4_PARAMS)
    result = calibrate([logs["ulg"]], check=[slow])
    assert [r["use"] for r in result.rows] == ["fitted", "held out"]
    assert 0.8 < result.rows[1]["ratio"]["max_m"] < 1.25
    assert result.rows[1]["real"]["max_m"] < result.rows[0]["real"]["max_m"]  # slower: closer


def test_the_table_written_loads_in_a_scenario_under_its_keys(px4, tmp_path):
    (tmp_path / "vehicle.toml").write_text(px4.to_toml())
    text = load_scenario("paper").to_toml()
    assert "[vehicle]" not in text
    scenario = tmp_path / "s.toml"
    scenario.write_text(text + '\n[vehicle]\nfile = "vehicle.toml"\nMPC_XY_P = 0.9\n')
    s = load_scenario(scenario)
    vehicle = s.profile()
    assert vehicle.name == "px4" and s.vehicle["MPC_XY_P"] == 0.9   # the scenario's own key wins
    assert list(vehicle.quad.drag_linear) == pytest.approx(px4.overrides["drag_linear"])
    assert "file" not in s.vehicle  # the included keys are inlined (a plan file is self-contained)
    assert "[1] " in (tmp_path / "vehicle.toml").read_text() and "drag fit" in px4.to_toml()


def test_every_number_written_names_its_log_and_fit(px4):
    text = px4.to_toml()
    body = text[text.index("\n[vehicle]\n"):].splitlines()[3:]   # after the table header and the profile
    assert len(body) == len(px4.overrides) > 10
    for line in body:
        key, comment = line.split(" = ")[0], line.split("  # ")[1]
        assert comment.startswith("[1] ") and ("fit" in comment or "log parameter" in comment), line
        assert key in px4.overrides
    assert "# Replay: " in text and "[1] circle.ulg" in text


def test_a_bad_vehicle_file_is_named(tmp_path):
    text = load_scenario("paper").to_toml()
    (tmp_path / "s.toml").write_text(text + '\n[vehicle]\nfile = "nope.toml"\n')
    with pytest.raises(ScenarioError, match="vehicle.file 'nope.toml': cannot read"):
        load_scenario(tmp_path / "s.toml")
    (tmp_path / "v.toml").write_text('[vehicle]\nprofile = "px4"\nMPC_XY_P = -3\n')
    (tmp_path / "s.toml").write_text(text + '\n[vehicle]\nfile = "v.toml"\n')
    with pytest.raises(ScenarioError, match=r"v\.toml.*MPC_XY_P"):
        load_scenario(tmp_path / "s.toml")


def _damaged(logs, name: str) -> Path:
    folder, flight = logs["folder"], logs["px4_flight"]
    path = folder / f"bad-{name}"
    if name == "empty.ulg":
        path.write_bytes(b"")
    elif name == "text.ulg":
        path.write_text("this is not a flight log\n")
    elif name == "header.ulg":
        path.write_bytes(logs["ulg"].read_bytes()[:10])
    elif name == "cut.ulg":
        path.write_bytes(logs["ulg"].read_bytes()[:4000])
    elif name == "nosetpoint.ulg":
        topics = [t for t in logfiles.TOPICS if t != "trajectory_setpoint"]
        logfiles.write_ulog(path, flight, PX4_PARAMS, topics=topics)
    elif name == "nooffboard.ulg":
        logfiles.write_ulog(path, {**flight, "controlled": np.zeros_like(flight["controlled"])}, PX4_PARAMS)
    elif name == "nopscd.bin":
        messages = [m for m in logfiles.MESSAGES if m != "PSCD"]
        logfiles.write_dataflash(path, logs["ap_flight"], AP_PARAMS, messages=messages)
    elif name == "corrupt.bin":
        data = bytearray(logs["bin"].read_bytes())
        data[len(data) // 2: len(data) // 2 + 700] = bytes(range(256)) * 2 + bytes(188)
        path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("name, needle", [
    ("empty.ulg", "empty file"),
    ("text.ulg", "not a flight log"),
    ("header.ulg", "cannot be parsed as a PX4 ULog"),
    ("cut.ulg", "no vehicle_status data"),
    ("nosetpoint.ulg", "no trajectory_setpoint data"),
    ("nooffboard.ulg", "0.0 s of flight in OFFBOARD"),
    ("nopscd.bin", "no PSCD messages"),
    ("corrupt.bin", "corrupt DataFlash log"),
])
def test_a_bad_log_is_refused_with_its_name_and_what_is_missing(logs, name, needle):
    path = _damaged(logs, name)
    with pytest.raises(LogError) as error:
        calibrate([path])
    assert str(error.value).startswith(str(path)) and needle in str(error.value)


def test_logs_of_two_autopilots_are_refused(logs):
    with pytest.raises(ValueError, match="different autopilots"):
        calibrate([logs["ulg"], logs["bin"]], replay=False)
    with pytest.raises(ValueError, match="is a px4 log"):
        calibrate([logs["ulg"]], autopilot="ardupilot", replay=False)


def test_reader_frames(logs):
    log = read_log(logs["ulg"])
    flight = logs["px4_flight"]
    # ENU back from the file's NED, on the log's own clock (float32 in the file)
    assert np.allclose(log.truth_position[100], flight["p"][100], atol=1e-4)
    assert np.allclose(log.sp_velocity[300], flight["sp_v"][300], atol=1e-4)
    assert np.allclose(log.truth_attitude[300][:, 2], logfiles._rotation(flight["q"][300])[:, 2], atol=1e-4)


def test_a_setpoint_logged_sparsely_is_carried_along_its_own_velocity(logs):
    flight = logs["px4_flight"]
    path = logfiles.write_ulog(logs["folder"] / "sparse.ulg", flight, PX4_PARAMS,
                               every={"trajectory_setpoint": 10})   # 5 Hz, as PX4 logs it
    log = read_log(path)
    moving = slice(560, 880)  # on the circle at 5 m/s, past the ramp: a hold would lag up to 1 m
    assert np.abs(log.sp_position[moving] - flight["sp_p"][moving]).max() < 0.05
    assert np.abs(log.sp_velocity[moving] - flight["sp_v"][moving]).max() < 0.05


def test_cli_writes_the_table_and_prints_the_replay(run_dcdc, logs, tmp_path):
    out = tmp_path / "vehicle.toml"
    result = run_dcdc("calibrate", "--check", str(logs["ulg"]), str(logs["ulg"]), "-o", str(out), "--json",
                      check_rc=0)
    data = json.loads(result.stdout)
    assert data["autopilot"] == "px4" and data["replay"][0]["samples"] > 200
    assert [r["use"] for r in data["replay"]] == ["fitted", "held out"]
    assert out.read_text().startswith("# dcdc calibrate") and "ratio p50/p95/max" in result.stderr
    bad = run_dcdc("calibrate", str(_damaged(logs, "nosetpoint.ulg")), "-o", str(tmp_path / "x.toml"),
                   check_rc=2)
    assert "no trajectory_setpoint data" in bad.stderr and not (tmp_path / "x.toml").exists()
