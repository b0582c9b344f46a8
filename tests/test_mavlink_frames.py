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


def test_frames_are_pymavlinks_byte_for_byte():
    """wire.Packer (one message), wire.pack_frames (many payload rows, several
    senders) and the Decoder's own checks agree with pymavlink: the same
    frames, signed and not, and the same decoded messages."""
    import os

    from dcdc.mavlink.wire import Decoder, Packer, Signing, mavlink2, pack_frames, payload_dtype

    mav = mavlink2.MAVLink(None)
    msgs = []
    for k in range(50):
        msgs += [mav.local_position_ned_encode(k, 1.5, -2.0, 0.0, 0.0, 0.0, 0.0),
                 mav.attitude_quaternion_encode(k, 1, 0, 0, 0, 0.1, 0.0, 0.0),
                 mav.heartbeat_encode(2, 12, 129, 393216, 4, 3),
                 mav.statustext_encode(4, b"hello world"),
                 mav.set_position_target_local_ned_encode(k, 3, 1, 1, 3072, 1, 2, 3, 0, 0, 0, 0, 0,
                                                          0, 0.5, 0),
                 mav.home_position_encode(1, 2, 3, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)]

    def reference(msgs, key=None, stamps=None):
        ref = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
        out = []
        for k, m in enumerate(msgs):
            if key:
                ref.signing.secret_key, ref.signing.sign_outgoing = key, True
                ref.signing.link_id, ref.signing.timestamp = 0, stamps[k]
            out.append(m.pack(ref))
            ref.seq = (ref.seq + 1) % 256
        return out

    packer = Packer(7, 1)
    assert [packer.pack(m) for m in msgs] == reference(msgs)
    key = os.urandom(32)
    signing = Signing(key)
    packer, frames, stamps = Packer(7, 1, signing), [], []
    for m in msgs:
        frames.append(packer.pack(m))
        stamps.append(signing.timestamp)
    assert frames == reference(msgs, key, stamps)
    decoder = Decoder()
    for frame in reference(msgs):
        mine, theirs = decoder.decode(frame)[0], mav.decode(bytearray(frame))
        assert mine.to_dict() == theirs.to_dict()
        assert (mine.get_seq(), mine.get_crc(), bytes(mine.get_msgbuf())) == \
            (theirs.get_seq(), theirs.get_crc(), bytes(theirs.get_msgbuf()))
    T = mavlink2.MAVLink_local_position_ned_message
    senders = np.array([0, 1, 1, 4, 0, 2, 2, 2, 3])
    rows = np.zeros(len(senders), payload_dtype(T))
    rows["time_boot_ms"] = np.arange(len(senders)) * 1000
    rows["x"] = np.linspace(-1, 1, len(senders))
    batch = pack_frames(T.id, T.crc_extra, rows.view(np.uint8).reshape(len(senders), -1),
                        [Packer(s, 1) for s in range(1, 6)], senders)
    one = [Packer(s, 1) for s in range(1, 6)]
    assert batch == [one[s].pack(T(*(r[name].item() for name in T.fieldnames)))
                     for s, r in zip(senders.tolist(), rows)]
