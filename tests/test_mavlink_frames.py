"""ENU <-> LOCAL_NED and geodetic conversions, both ways."""

import math

import numpy as np
import pytest

from dcdc.mavlink.frames import (GeoReference, LocalFrame, enu_to_ned, ned_to_enu, parse_reference,
                                 yaw_enu_to_ned, yaw_ned_to_enu)


def test_enu_to_ned_known_values_and_back():
    assert enu_to_ned([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]
    assert ned_to_enu([2.0, 1.0, -3.0]).tolist() == [1.0, 2.0, 3.0]
    v = np.random.default_rng(1).normal(size=(5, 7, 3))
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(v)), v)


def test_yaw_conversion():
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)      # facing east
    assert yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)      # facing north
    assert yaw_ned_to_enu(math.pi) == pytest.approx(-math.pi / 2)  # facing south
    for y in np.linspace(-3, 3, 13):
        assert yaw_ned_to_enu(yaw_enu_to_ned(y)) == pytest.approx(y)


def test_local_frame_round_trip():
    frame = LocalFrame([10.0, -4.0, 0.5])
    p = np.array([12.0, -1.0, 10.5])
    local = frame.position_to_local(p)
    assert local.tolist() == [3.0, 2.0, -10.0]  # 3 m north, 2 m east, 10 m up
    np.testing.assert_allclose(frame.position_to_shared(local), p)


def test_geodetic_round_trip_and_scale():
    ref = GeoReference(47.397742, 8.545594, 488.0)
    p = np.array([[0.0, 0.0, 0.0], [1000.0, -2500.0, 30.0], [-3.0, 7.0, -1.0]])
    lla = ref.enu_to_geodetic(p)
    np.testing.assert_allclose(ref.geodetic_to_enu(lla), p, atol=1e-6)
    north = ref.enu_to_geodetic([0.0, 1000.0, 0.0])
    assert math.radians(north[0] - 47.397742) * 6371000.0 == pytest.approx(1000.0, rel=1e-6)
    assert lla[1, 2] == pytest.approx(518.0)


def test_parse_reference_errors():
    assert parse_reference("1,2").alt_m == 0.0
    with pytest.raises(ValueError, match="LAT,LON"):
        parse_reference("1")
    with pytest.raises(ValueError, match="out of range"):
        parse_reference("95,0,0")
