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
