"""dcdc calibrate on real autopilot logs (tests/data/logs, README there):
PX4 SIH's body found from its own flight, and a flight at another speed
predicted by the profile calibrated on the first."""
from __future__ import annotations

from pathlib import Path

import pytest

from dcdc.calibrate import calibrate, read_log

LOGS = Path(__file__).parent / "data" / "logs"
PX4_LAP120 = LOGS / "px4-sih-lap120-agent1.ulg"
PX4_LAP60 = LOGS / "px4-sih-lap60-agent1.ulg"


@pytest.fixture(scope="module")
def px4():
    return calibrate([PX4_LAP120], check=[PX4_LAP60])


def test_a_real_px4_log_is_read_whole():
    log = read_log(PX4_LAP120)
    assert log.autopilot == "px4" and log.truth_position is not None and log.attitude is not None
    assert 40 < log.controlled_s < 70  # OFFBOARD from the climb on
    assert log.parameters["SIH_KDV"] == 1.0 and log.parameters["MPC_XY_P"] == 0.95


def test_px4_sih_body_is_found_from_its_flight(px4):
    o = px4.overrides
    assert o["drag_linear"][:2] == pytest.approx([1.0, 1.0], rel=0.03)     # SIH_KDV
    assert sum(o["drag_quadratic"][:2]) < 0.01                             # SIH has none
    assert o["max_thrust_n"] == pytest.approx(20.0, rel=0.03)              # 4 SIH_T_MAX
    assert o["mass_kg"] == 1.0 and o["MPC_TILTMAX_AIR"] == 45.0
    loops = px4.fits["loops"].details
    assert loops["MPC_XY_P"]["fitted"] == pytest.approx(0.95, rel=0.05)    # the position loop, as recorded
    assert 0.05 < o["EST_VEL_NOISE_XY"] < 0.5


def test_the_profile_fitted_at_one_speed_predicts_the_other_within_25_percent(px4):
    fitted, held = px4.rows
    assert (fitted["use"], held["use"]) == ("fitted", "held out")
    assert held["speed_max_mps"] > 1.9 * fitted["speed_max_mps"]  # twice the speed: 10.5 vs 5.2 m/s
    assert 0.75 <= held["ratio"]["max_m"] <= 1.25
    assert 0.75 <= fitted["ratio"]["max_m"] <= 1.25


AP_LAP120 = LOGS / "ardupilot-sitl-lap120-agent1.bin"


@pytest.fixture(scope="module")
def ardupilot():
    return calibrate([AP_LAP120])


def test_a_real_ardupilot_log_is_read_whole():
    log = read_log(AP_LAP120)
    assert log.autopilot == "ardupilot" and log.truth_position is not None
    assert log.sources["setpoint"] == "GUIP (NED)"        # Copter 4.8 logs GUIDED's target in metres NED
    assert log.sources["truth"] == "SIM2" and log.sources["truth_attitude"] == "SIM Q1..Q4"
    assert 140 < log.controlled_s < 150                    # GUIDED from the take-off to the landing
    assert log.parameters["WP_ACC"] == 2.5 and log.parameters["PSC_NE_POS_P"] == 1.0


def test_ardupilot_4_8_parameters_reach_the_profile(ardupilot):
    o, notes = ardupilot.overrides, ardupilot.fits["parameters"].notes
    # 4.8's WP_* (m/s, m/s^2), 4.7's PSC_NE_* / PSC_D_* (x 10 for the acceleration gains), ATC_ANGLE_MAX
    assert (o["WPNAV_SPEED"], o["WPNAV_ACCEL"], o["WPNAV_ACCEL_Z"]) == (10.0, 2.5, 1.0)
    assert "WP_ACC" in notes["WPNAV_ACCEL"] and "WP_SPD_DN" in notes["WPNAV_SPEED_DN"]
    assert (o["PSC_POSXY_P"], o["PSC_VELXY_P"], o["PSC_ACCZ_P"], o["ANGLE_MAX"]) == (1.0, 2.0, 0.5, 30.0)


def test_ardupilot_sitl_hover_and_its_own_tracking_replayed(ardupilot):
    o = ardupilot.overrides
    # SITL's quad: 3 kg, hover throttle 0.39 at 593 m AMSL (SIM_Frame.h); the home is at 488 m
    assert 0.34 < o["MOT_THST_HOVER"] < 0.40
    assert o["max_thrust_n"] == pytest.approx(3.0 * 9.80665 / o["MOT_THST_HOVER"], rel=1e-3)
    (row,) = ardupilot.rows
    assert row["speed_max_mps"] == pytest.approx(5.24, abs=0.05)  # lap120: the paper plan x2
    for key in ("p50_m", "p95_m", "max_m"):
        assert 0.75 <= row["ratio"][key] <= 1.25, (key, row["ratio"])
