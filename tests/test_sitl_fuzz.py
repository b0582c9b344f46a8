"""100,000 random and mutated datagrams into a flying harness vehicle: no
crash, every bad one counted, the vehicle keeps flying and answering."""

import math
import socket
import time

import numpy as np
import pytest

import dcdc
from dcdc.mavlink import px4 as ap
from dcdc.mavlink.wire import Packer, mavlink2
from mavharness import command, fresh, gcs, wait_msg

COUNT = 100_000


def _valid_frames(rng):
    p = Packer(255, 190)
    m = p.mav
    return [p.pack(m.set_position_target_local_ned_encode(0, 1, 1, 1, 3576, 1.0, 2.0, -3.0, 0, 0, 0,
                                                          0, 0, 0, 0, 0)),
            p.pack(m.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)),
            p.pack(m.param_request_list_encode(1, 1)),
            p.pack(m.heartbeat_encode(6, 8, 0, 0, 4, 3))]


def _fuzz(rng, frames, k):
    """The k-th bad datagram (deterministic for a seed)."""
    kind = k % 6
    frame = bytearray(frames[rng.integers(len(frames))])
    if kind == 0:  # random bytes, one frame start, no other magic byte
        data = rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8)
        data[(data == 0xFD) | (data == 0xFE)] = 0
        data[0] = 0xFD if rng.random() < 0.9 else rng.integers(0, 0xFD)
        return bytes(data)
    if kind == 1:  # truncated
        return bytes(frame[:rng.integers(1, len(frame))])
    if kind == 2:  # bad CRC
        frame[-2] ^= int(rng.integers(1, 256))
        return bytes(frame)
    if kind == 3:  # wrong length byte
        frame[1] = int((frame[1] + rng.integers(1, 255)) % 256)
        return bytes(frame)
    if kind == 4:  # unknown message id (valid framing otherwise)
        frame[7:10] = bytes([0xF0, 0xFF, 0xFF])
        return bytes(frame)
    # 1 to 3 bit flips in distinct bytes past the magic byte (CRC-16 catches all of them)
    for pos in rng.choice(len(frame) - 1, size=int(rng.integers(1, 4)), replace=False) + 1:
        frame[pos] ^= 1 << int(rng.integers(8))
    return bytes(frame)


def _valid_by_pymavlink(data: bytes) -> bool:
    """The oracle: the datagram is exactly one well-formed MAVLink 2 frame
    that pymavlink's own decoder accepts (a few mutations do land on another
    valid message)."""
    if len(data) < 12 or data[0] != 0xFD or data[2] & ~1:
        return False
    if 12 + data[1] + (13 if data[2] & 1 else 0) != len(data):
        return False
    msgtype = mavlink2.mavlink_map.get(data[7] | data[8] << 8 | data[9] << 16)
    if msgtype is None or data[1] > msgtype.unpacker.size:
        return False
    try:
        mavlink2.MAVLink(None).decode(bytearray(data))
    except Exception:
        return False
    return True


def test_fuzz_counts_every_bad_datagram_and_keeps_flying(sitl):
    running, port = sitl(vehicles=1, bank=dcdc.VehicleBank(1), telemetry_hz=10.0)
    h = running.harness
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    assert command(conn, 1, ap.CMD_ARM_DISARM, 1).result == ap.ACCEPTED
    assert command(conn, 1, ap.CMD_NAV_TAKEOFF, *[math.nan] * 7).result == ap.ACCEPTED
    assert wait_msg(conn, "HEARTBEAT", 8.0, cond=lambda m: m.custom_mode == ap.px4_custom_mode(
        ap.PX4_AUTO, ap.PX4_AUTO_LOITER))
    before = h.report()
    target = h.links[0].sock.getsockname()
    rng = np.random.default_rng(2024)
    frames = _valid_frames(rng)
    fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sent = bad = 0
        while sent < COUNT:
            for _ in range(min(400, COUNT - sent)):
                data = _fuzz(rng, frames, sent)
                bad += not _valid_by_pymavlink(data)
                fuzzer.sendto(data, target)
                sent += 1
            deadline = time.monotonic() + 10
            while h.stats["datagrams_in"] - before["datagrams_in"] < sent - 50:
                assert time.monotonic() < deadline, "the harness stopped reading"
                time.sleep(0.002)
        deadline = time.monotonic() + 10
        while h.stats["datagrams_in"] - before["datagrams_in"] < COUNT and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        fuzzer.close()
    after = h.report()
    received = after["datagrams_in"] - before["datagrams_in"]
    assert received >= COUNT  # (plus the ground station's heartbeats)
    assert bad > COUNT - 10
    assert after["bad_datagrams"] - before["bad_datagrams"] == bad
    decode = after["decode"]
    for problem in ("junk_bytes", "truncated", "bad_crc", "unknown_id"):
        assert decode.get(problem, 0) > 1000, decode
    # Still flying where it was, still answering. (A mutation that is a valid
    # message made the fuzzer the link's peer: the ground station speaks again.)
    assert h.vehicles[0].armed and h.state["position"][0][2] > 2.0
    conn.mav.heartbeat_send(6, 8, 0, 0, 4)
    hb = fresh(conn, "HEARTBEAT", 3.0)
    assert hb is not None and hb.base_mode & 128
    assert command(conn, 1, ap.CMD_REQUEST_MESSAGE, 148).result == ap.ACCEPTED


@pytest.mark.parametrize("vehicles", [400, 37])
def test_setpoints_checked_many_at_once_as_one_at_a_time(vehicles):
    """vehicle.check_setpoints and take_setpoints (the harness's path for
    many setpoints) give the same verdict, reason and target, bit for bit,
    as Vehicle._set_position_target one message at a time, over random
    frames, masks and values, both autopilots; with several setpoints per
    vehicle in one batch (37 vehicles) the same last target, stream times,
    counts and held yaw."""
    import random

    from dcdc.mavlink.frames import GeoReference
    from dcdc_sitl.vehicle import SETPOINT_DTYPE, FleetState, Vehicle, check_setpoints, take_setpoints

    rng = random.Random(3)
    mav = mavlink2.MAVLink(None)
    geo = GeoReference(47.4, 8.5, 488.0)
    masks = [3576, 2552, 3520, 3072, 2048, 3527, 512 | 3072, 1 | 3072, 0, 4095, 3072 | 1024, 7 << 3]
    values = [0.0, -0.0, 1.5, math.nan, math.inf, 2e4, 60.0, 13.0]
    for autopilot in (ap.AUTOPILOT_PX4, ap.AUTOPILOT_ARDUPILOT):
        msgs, states = [], []
        for _ in range(400):
            fields = [rng.choice(values) if rng.random() < 0.3 else rng.uniform(-20, 20)
                      for _ in range(11)]
            msg = mav.set_position_target_local_ned_encode(5, 1, 1, rng.choice([1, 2, 7, 8, 9]),
                                                           rng.choice(masks), *fields)
            msgs.append(mav.decode(bytearray(msg.pack(mav))))  # float32, as off the wire
            states.append((np.array([rng.uniform(-9, 9), rng.uniform(-9, 9), rng.uniform(0, 9)]),
                           rng.uniform(-3, 3)))
        idx = np.arange(400) if vehicles == 400 else np.array([rng.randrange(vehicles) for _ in msgs])
        nows = np.sort(np.array([rng.uniform(0, 2) for _ in msgs]))
        home = np.array([4.0, -7.0, 0.0])
        one = [Vehicle(0, 1, autopilot, home, home / 2, 0.0, lambda m: None, geo)
               for _ in range(vehicles)]
        fleet = FleetState(vehicles)
        many = [Vehicle(0, 1, autopilot, home, home / 2, 0.0, lambda m: None, geo, fleet=fleet, row=r)
                for r in range(vehicles)]
        for v, w in zip(one, many):  # some in offboard (a target's yaw becomes the held yaw)
            if rng.random() < 0.5:
                v.behaviour = w.behaviour = "offboard"
        rows = np.zeros(len(msgs), SETPOINT_DTYPE)
        for name in SETPOINT_DTYPE.names:
            rows[name] = [getattr(m, name) for m in msgs]
        pos = np.array([p for p, _ in states])
        yaw = np.array([y for _, y in states])
        checked = check_setpoints(rows, np.full(len(msgs), autopilot == ap.AUTOPILOT_PX4),
                                  pos, yaw, np.tile(home / 2, (len(msgs), 1)))
        take_setpoints(many, idx, checked, nows, pos)
        for i, msg, now, (p, y) in zip(idx.tolist(), msgs, nows.tolist(), states):
            one[i]._set_position_target(msg, now, p, y)
        for a, b in zip(one, many):
            assert a.rejected_reasons == b.rejected_reasons
            assert a.stats == b.stats and a.hold_yaw == b.hold_yaw
            assert [a.stream_ok(t) for t in (0.5, 1.0, 1.9)] == [b.stream_ok(t) for t in (0.5, 1.0, 1.9)]
            assert (a.fleet.setpoint_last[a.row], a.fleet.setpoint_prev[a.row]) == \
                (b.fleet.setpoint_last[b.row], b.fleet.setpoint_prev[b.row])
            assert (a.target is None) == (b.target is None)
            if a.target is not None:
                for name in ("position", "velocity", "acceleration", "raw"):
                    x, z = getattr(a.target, name), getattr(b.target, name)
                    assert (x is None and z is None) or np.array_equal(x, z), name
                assert (a.target.yaw, a.target.frame, a.target.type_mask, a.target.received_s) == \
                    (b.target.yaw, b.target.frame, b.target.type_mask, b.target.received_s)


def _one_setpoint(v, now, pos, yaw, dt):
    """What one vehicle's controller tracks, the rules one vehicle at a time
    (as dcdc_sitl's Vehicle.setpoint had them): the oracle of FleetState.tracked."""
    nan3 = np.full(3, np.nan)
    b = v.behaviour
    if not v.armed:
        return np.array([pos[0], pos[1], min(pos[2], v.ground_z)]), nan3, nan3, yaw
    if b == "offboard" or (b == "guided" and v.airborne and v.target is not None):
        t = v.target
        if t is None:
            return v.hold_point, nan3, nan3, v.hold_yaw
        p = t.position if t.position is not None else t.raw + t.velocity * (now - t.received_s)
        T = float(v.params["GUID_TIMEOUT"]) if not v.px4 else math.inf
        if b == "guided" and t.velocity is not None and now - t.received_s > T:
            # GUID_TIMEOUT: flown on to where the target has got, then held there.
            base = t.position if t.position is not None else t.raw
            acc = t.acceleration if t.acceleration is not None else np.zeros(3)
            return (base + t.velocity * T + 0.5 * acc * T * T, np.zeros(3), np.zeros(3),
                    t.yaw if t.yaw is not None else v.hold_yaw)
        return (p, t.velocity if t.velocity is not None else nan3,
                t.acceleration if t.acceleration is not None else nan3,
                t.yaw if t.yaw is not None else v.hold_yaw)
    if b == "takeoff" or (b == "guided" and v.takeoff_alt_enu is not None):
        return np.array([v.hold_point[0], v.hold_point[1], v.takeoff_alt_enu]), nan3, nan3, v.hold_yaw
    if b == "land":
        speed = float(v.params["MPC_LAND_SPEED"]) if v.px4 else v.params["LAND_SPEED"] / 100.0
        v.land_z = max(v.ground_z - 0.5, (v.land_z if v.land_z is not None else pos[2]) - speed * dt)
        return (np.array([v.hold_point[0], v.hold_point[1], v.land_z]),
                np.array([0.0, 0.0, -speed if v.land_z > v.ground_z - 0.5 else 0.0]), nan3, v.hold_yaw)
    return v.hold_point, nan3, nan3, v.hold_yaw


def test_what_the_controllers_track_for_all_at_once_as_one_at_a_time():
    """FleetState.tracked (the harness's, every vehicle at once) gives what
    the rules for one vehicle give, bit for bit, over random modes, arming,
    targets (position, velocity-only, with or without yaw), take-offs and
    landings (whose descent it advances), both autopilots."""
    from dcdc.mavlink.frames import GeoReference
    from dcdc_sitl.vehicle import BEHAVIOURS, FleetState, Target, Vehicle

    rng = np.random.default_rng(8)
    geo = GeoReference(47.4, 8.5, 488.0)
    n = 600
    fleet, alone = FleetState(n), []
    for r in range(n):
        autopilot = ap.AUTOPILOT_PX4 if rng.random() < 0.6 else ap.AUTOPILOT_ARDUPILOT
        home, ground = rng.normal(size=3) * [5, 5, 0.1], float(rng.choice([0.0, 0.4]))
        pair = [Vehicle(r, 1, autopilot, home, home, ground, lambda m: None, geo, fleet=f, row=k)
                for f, k in ((fleet, r), (None, 0))]
        behaviour = str(rng.choice(BEHAVIOURS))
        armed, airborne = bool(rng.random() < 0.8), bool(rng.random() < 0.5)
        hold = rng.normal(size=3) * 4
        target = None if rng.random() < 0.2 else Target(
            rng.normal(size=3) if rng.random() < 0.7 else None, rng.normal(size=3),
            rng.normal(size=3) if rng.random() < 0.5 else None,
            float(rng.normal()) if rng.random() < 0.5 else None, float(rng.uniform(0, 2)), 1, 3576,
            rng.normal(size=3))
        takeoff = float(rng.uniform(1, 5)) if rng.random() < 0.4 or behaviour == "takeoff" else None
        land_z = None if rng.random() < 0.5 else float(rng.uniform(-1, 4))
        slow = rng.random() < 0.3
        for v in pair:
            v.behaviour, v.armed, v.airborne = behaviour, armed, airborne
            v.hold_point, v.hold_yaw, v.target = hold, 0.3, target
            v.takeoff_alt_enu, v.land_z = takeoff, land_z
            if slow:
                v.params["MPC_LAND_SPEED" if v.px4 else "LAND_SPEED"] = 1.3 if v.px4 else 90
                v._params_changed()
        alone.append(pair[1])
    idx = rng.permutation(n)[:500]
    nows = rng.uniform(0, 3, 500)
    pos = rng.normal(size=(500, 3)) * 3
    yaw = rng.normal(size=500)
    for dt in (0.0, 0.05):
        p, vel, acc, y = fleet.tracked(idx, nows, pos, yaw, dt)
        for r, i in enumerate(idx.tolist()):
            want = _one_setpoint(alone[i], nows[r], pos[r], float(yaw[r]), dt)
            for got, expected in zip((p[r], vel[r], acc[r], y[r]), want):
                np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(fleet.land_z[idx], [np.nan if alone[i].land_z is None
                                                          else alone[i].land_z for i in idx])
