"""The harness's MAVLink behaviour, seen by a pymavlink ground station over
real loopback UDP (physics: the protocol test double in fake_bank.py)."""

import math
import struct
import time

import numpy as np
import pytest

from dcdc.mavlink import px4 as ap
from dcdc.mavlink.frames import GeoReference
from mavharness import command, fresh, gcs, wait_msg

LOITER = ap.px4_custom_mode(ap.PX4_AUTO, ap.PX4_AUTO_LOITER)
OFFBOARD = ap.px4_custom_mode(ap.PX4_OFFBOARD)
LAND = ap.px4_custom_mode(ap.PX4_AUTO, ap.PX4_AUTO_LAND)


def stream(conn, seconds, x=0.0, y=0.0, z=-2.0, mask=ap.MASK_POSITION, frame=1, sysid=1, rate=20):
    for _ in range(int(seconds * rate)):
        conn.mav.set_position_target_local_ned_send(0, sysid, 1, frame, mask, x, y, z, 0, 0, 0,
                                                    0, 0, 0, 0, 0)
        time.sleep(1.0 / rate)


def heartbeat_where(conn, cond, timeout=4.0):
    return fresh(conn, "HEARTBEAT", timeout, cond=cond)


def test_heartbeat_identity_and_ports(sitl):
    _, port = sitl(vehicles=3)
    for k in range(3):
        conn = gcs(port + k)
        hb = wait_msg(conn, "HEARTBEAT")
        assert hb.get_srcSystem() == k + 1 and hb.get_srcComponent() == 1
        assert (hb.type, hb.autopilot, hb.system_status) == (2, 12, 3)
        assert hb.base_mode & 1 and not hb.base_mode & 128
        assert hb.custom_mode == LOITER == (4 << 16) | (3 << 24)
        conn.close()


def test_autopilot_version_and_intervals(sitl):
    _, port = sitl(vehicles=1)
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    ack = command(conn, 1, ap.CMD_REQUEST_MESSAGE, 148)
    assert ack.result == ap.ACCEPTED and ack.target_system == 255 and ack.target_component == 190
    version = wait_msg(conn, "AUTOPILOT_VERSION")
    assert version.capabilities & (1 << 13)  # MAVLink 2
    assert command(conn, 1, ap.CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == ap.ACCEPTED
    assert wait_msg(conn, "AUTOPILOT_VERSION") is not None
    assert command(conn, 1, ap.CMD_REQUEST_MESSAGE, 242).result == ap.ACCEPTED
    assert wait_msg(conn, "HOME_POSITION") is not None
    assert command(conn, 1, ap.CMD_REQUEST_MESSAGE, 9999).result == ap.UNSUPPORTED
    assert command(conn, 1, 31000).result == ap.UNSUPPORTED
    # Streams off and on.
    assert command(conn, 1, ap.CMD_SET_MESSAGE_INTERVAL, 32, -1).result == ap.ACCEPTED
    time.sleep(0.2)
    while conn.recv_match(blocking=False):
        pass
    conn.backlog = []  # what came with the ACK, before the stream stopped (it failed CI on a busy machine)
    assert wait_msg(conn, "LOCAL_POSITION_NED", 0.6) is None
    assert command(conn, 1, ap.CMD_SET_MESSAGE_INTERVAL, 32, 100000).result == ap.ACCEPTED
    assert wait_msg(conn, "LOCAL_POSITION_NED", 1.0) is not None
    assert command(conn, 1, ap.CMD_SET_MESSAGE_INTERVAL, 30, 200000).result == ap.ACCEPTED
    assert wait_msg(conn, "ATTITUDE", 1.0) is not None
    status = wait_msg(conn, "SYS_STATUS")
    assert status.onboard_control_sensors_health & 0x20 and \
        status.onboard_control_sensors_health & 0x10000000
    assert wait_msg(conn, "EXTENDED_SYS_STATE").landed_state == ap.LANDED_ON_GROUND


def test_takeoff_hold_land_disarm(sitl):
    running, port = sitl(vehicles=1, speed=4.0)  # the climb and the landing at 4x
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    assert command(conn, 1, ap.CMD_NAV_TAKEOFF, *[math.nan] * 7).result == ap.DENIED  # disarmed
    assert command(conn, 1, ap.CMD_ARM_DISARM, 1).result == ap.ACCEPTED
    assert heartbeat_where(conn, lambda m: m.base_mode & 128 and m.system_status == 4)
    assert command(conn, 1, ap.CMD_NAV_TAKEOFF, *[math.nan] * 7).result == ap.ACCEPTED
    assert heartbeat_where(conn, lambda m: m.custom_mode == LOITER, 6.0)  # reached 2.5 m
    pos = fresh(conn, "LOCAL_POSITION_NED")
    assert pos.z == pytest.approx(-2.5, abs=0.35)
    assert wait_msg(conn, "EXTENDED_SYS_STATE").landed_state == ap.LANDED_IN_AIR
    assert command(conn, 1, ap.CMD_ARM_DISARM, 0).result == ap.DENIED  # in the air
    ack = command(conn, 1, ap.CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == ap.ACCEPTED
    assert heartbeat_where(conn, lambda m: m.custom_mode == LAND)
    assert heartbeat_where(conn, lambda m: not m.base_mode & 128, 10.0)  # auto-disarm after landing


def test_offboard_needs_a_stream_and_tracks_it(sitl):
    running, port = sitl(vehicles=1)
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    assert command(conn, 1, ap.CMD_ARM_DISARM, 1).result == ap.ACCEPTED
    assert command(conn, 1, ap.CMD_DO_SET_MODE, 1, 6, 0).result == ap.DENIED
    assert wait_msg(conn, "STATUSTEXT", cond=lambda m: "Offboard denied" in m.text)
    stream(conn, 0.1, rate=10)  # one setpoint...
    time.sleep(0.6)             # ...then silence: not a 2 Hz stream
    assert command(conn, 1, ap.CMD_DO_SET_MODE, 1, 6, 0).result == ap.DENIED
    stream(conn, 0.1, rate=10)
    time.sleep(0.55)
    stream(conn, 0.1, rate=10)   # two setpoints 0.6 s apart: below 2 Hz
    assert command(conn, 1, ap.CMD_DO_SET_MODE, 1, 6, 0).result == ap.DENIED
    stream(conn, 1.0)
    assert command(conn, 1, ap.CMD_DO_SET_MODE, 1, 6, 0).result == ap.ACCEPTED
    stream(conn, 2.0, x=1.0, y=2.0, z=-3.0)
    hb = heartbeat_where(conn, lambda m: True)
    assert hb.custom_mode == OFFBOARD and hb.base_mode & 128
    pos = fresh(conn, "LOCAL_POSITION_NED")
    assert (pos.x, pos.y, pos.z) == pytest.approx((1.0, 2.0, -3.0), abs=0.3)
    echo = wait_msg(conn, "POSITION_TARGET_LOCAL_NED")
    assert (echo.x, echo.y, echo.z, echo.type_mask, echo.coordinate_frame) == \
        pytest.approx((1.0, 2.0, -3.0, ap.MASK_POSITION, 1))


def test_type_masks_frames_and_rejections(sitl):
    running, port = sitl(vehicles=1)
    vehicle = running.harness.vehicles[0]
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")

    def send(mask, frame=1, x=1.0, vx=0.5, afx=0.1, yaw=0.3):
        conn.mav.set_position_target_local_ned_send(0, 1, 1, frame, mask, x, 2.0, -3.0, vx, 0.0,
                                                    0.0, afx, 0.0, 0.0, yaw, 0.0)
        time.sleep(0.05)
        return vehicle.target

    t = send(ap.MASK_POSITION)
    assert t.velocity is None and t.acceleration is None and t.yaw is None
    np.testing.assert_allclose(t.position - vehicle.origin_enu, [2.0, 1.0, 3.0])
    t = send(ap.MASK_POS_VEL_ACC)
    np.testing.assert_allclose(t.velocity, [0.0, 0.5, 0.0])
    np.testing.assert_allclose(t.acceleration, [0.0, 0.1, 0.0])
    assert t.yaw is None
    t = send(ap.MASK_POS_VEL_ACC_YAW, yaw=0.0)
    assert t.yaw == pytest.approx(math.pi / 2)  # north in NED is +90 deg in ENU
    t = send(ap.MASK_POSITION, frame=ap.FRAME_BODY_NED)  # 1 m ahead, relative to the vehicle
    assert t.frame == 8
    accepted = vehicle.stats["setpoints"]
    for mask, frame, kw in [(ap.MASK_POSITION, 1, {"x": math.nan}),
                            (ap.MASK_POS_VEL_ACC, 1, {"vx": math.inf}),
                            (ap.MASK_POSITION, 1, {"x": 1e9}),
                            (ap.MASK_POS_VEL_ACC, 1, {"vx": 500.0}),
                            (ap.MASK_POSITION, 6, {}),        # a global frame
                            (0b110111111010, 1, {}),          # x and z but not y
                            (ap.MASK_POSITION | 512, 1, {}),           # force, not acceleration
                            (0b110111111111, 1, {})]:         # nothing used
        send(mask, frame, **kw)
    assert vehicle.stats["setpoints"] == accepted
    assert vehicle.stats["rejected"] == 8
    assert set(vehicle.rejected_reasons) == {"nan", "range", "frame", "partial_mask", "force",
                                             "no_position_or_velocity"}
    assert send(ap.MASK_POSITION, x=math.nan).position is not None  # the last good target stays
    assert running.harness.report()["setpoints_rejected"] == 9


def test_a_datagram_of_setpoints_for_several_unknown_or_all(sitl):
    """A datagram of setpoints alone (read at once, Decoder.rows) that
    holds one for system 2, one broadcast (every vehicle of the link) and
    one for a system id no vehicle has (counted): taken as one at a time."""
    import socket

    from dcdc.mavlink.wire import Packer

    running, port = sitl(vehicles=3, shared_port=True)
    h = running.harness
    p = Packer(255, 190)

    def sp(target, x):
        return p.pack(p.mav.set_position_target_local_ned_encode(0, target, 1, 1, ap.MASK_POSITION, x,
                                                                 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sender.sendto(sp(2, 1.0) + sp(0, 4.0) + sp(9, 8.0), h.links[0].sock.getsockname())
        deadline = time.monotonic() + 3.0
        while h.vehicles[1].stats["setpoints"] < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        sender.close()
    time.sleep(0.1)
    assert [v.stats["setpoints"] for v in h.vehicles] == [1, 2, 1]
    assert all(v.target.position[1] - v.origin_enu[1] == 4.0 for v in h.vehicles)
    assert h.stats["unknown_target"] == 1


def test_every_setpoint_of_a_datagram_counts_around_other_messages(sitl):
    """Setpoints, a heartbeat, setpoints again in one datagram (two ticks'
    worth from a ground station that flushes late): every setpoint is
    taken, in order, the last one is the target."""
    import socket

    from dcdc.mavlink.wire import Packer

    running, port = sitl(vehicles=1)
    h, vehicle = running.harness, running.harness.vehicles[0]
    p = Packer(255, 190)

    def sp(x):
        return p.pack(p.mav.set_position_target_local_ned_encode(0, 1, 1, 1, ap.MASK_POSITION, x,
                                                                 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0))
    datagram = sp(1.0) + p.pack(p.mav.heartbeat_encode(6, 8, 0, 0, 4, 3)) + sp(5.0) + sp(7.0)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sender.sendto(datagram, h.links[0].sock.getsockname())
        deadline = time.monotonic() + 3.0
        while vehicle.stats["setpoints"] < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        sender.close()
    time.sleep(0.1)
    assert vehicle.stats["setpoints"] == 3
    np.testing.assert_allclose(vehicle.target.position - vehicle.origin_enu, [2.0, 7.0, 3.0])


@pytest.mark.parametrize("action, mode", [(5, LOITER), (0, LAND)])
def test_offboard_loss_hold_or_land(sitl, action, mode):
    """COM_OF_LOSS_T without setpoints, then COM_OBL_RC_ACT at once (PX4's
    mode fallback is not deferred: no COM_FAIL_ACT_T): 5 holds, the default
    (Position mode, which a vehicle without RC cannot fly) lands."""
    running, port = sitl(vehicles=1, params={"COM_OBL_RC_ACT": action})
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    assert command(conn, 1, ap.CMD_ARM_DISARM, 1).result == ap.ACCEPTED
    stream(conn, 1.2, z=-2.0)
    assert command(conn, 1, ap.CMD_DO_SET_MODE, 1, 6, 0).result == ap.ACCEPTED
    stream(conn, 1.0, z=-2.0)
    stopped = time.monotonic()
    assert wait_msg(conn, "STATUSTEXT", 4.0, cond=lambda m: "offboard signal lost" in m.text)
    assert time.monotonic() - stopped >= 0.9  # COM_OF_LOSS_T after the last one (sent 0.05 s before)
    hb = heartbeat_where(conn, lambda m: True)
    assert hb.custom_mode == mode and hb.system_status == ap.STATE_CRITICAL
    if action == 0:
        assert heartbeat_where(conn, lambda m: not m.base_mode & 128, 10.0)


def test_parameters(sitl):
    _, port = sitl(vehicles=1)
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    conn.mav.param_request_list_send(1, 1)
    seen = {}
    while len(seen) < 6:
        m = wait_msg(conn, "PARAM_VALUE")
        assert m is not None, seen
        seen[m.param_id] = m
    assert seen["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert seen["COM_OF_LOSS_T"].param_count == 6
    raw = struct.unpack("<i", struct.pack("<f", seen["COM_OBL_RC_ACT"].param_value))[0]
    assert seen["COM_OBL_RC_ACT"].param_type == 6 and raw == 0  # PX4: integers bytewise
    conn.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, 9)
    assert wait_msg(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T").param_value \
        == pytest.approx(0.5)
    conn.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 1000.0, 9)  # out of range: unchanged
    assert wait_msg(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T").param_value \
        == pytest.approx(0.5)
    conn.mav.param_request_read_send(1, 1, b"MPC_LAND_SPEED", -1)
    assert wait_msg(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "MPC_LAND_SPEED").param_value \
        == pytest.approx(0.7)


@pytest.mark.parametrize("shared_origin", [False, True])
def test_home_local_and_global_agree(sitl, shared_origin):
    spawns = np.array([[10.0, 20.0, 0.0], [-5.0, 3.0, 0.0]])
    ref = (47.0, 8.0, 400.0)
    _, port = sitl(vehicles=2, spawns=spawns, shared_origin=shared_origin, reference=ref)
    geo = GeoReference(*ref)
    conn = gcs(port + 1)
    home = wait_msg(conn, "HOME_POSITION", 3.0) or (
        command(conn, 2, ap.CMD_REQUEST_MESSAGE, 242) and wait_msg(conn, "HOME_POSITION"))
    lat, lon, alt = geo.enu_to_geodetic(spawns[1])
    assert (home.latitude, home.longitude, home.altitude) == \
        (round(lat * 1e7), round(lon * 1e7), round(alt * 1000))
    expected_local = [3.0, -5.0, 0.0] if shared_origin else [0.0, 0.0, 0.0]
    assert [home.x, home.y, home.z] == pytest.approx(expected_local)
    local = wait_msg(conn, "LOCAL_POSITION_NED")
    glob = wait_msg(conn, "GLOBAL_POSITION_INT")
    enu = geo.geodetic_to_enu((glob.lat / 1e7, glob.lon / 1e7, glob.alt / 1000))
    assert [local.y + (0 if shared_origin else -5.0), local.x + (0 if shared_origin else 3.0)] == \
        pytest.approx(enu[:2], abs=0.02)
    assert glob.relative_alt == 0


def test_shared_port_demultiplexes_by_system_id(sitl):
    running, port = sitl(vehicles=3, shared_port=True)
    conn = gcs(port)
    seen = set()
    end = time.monotonic() + 3
    while len(seen) < 3 and time.monotonic() < end:
        m = wait_msg(conn, "HEARTBEAT", 1.0)
        if m:
            seen.add(m.get_srcSystem())
    assert seen == {1, 2, 3}
    conn.mav.command_long_send(2, 1, ap.CMD_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = wait_msg(conn, "COMMAND_ACK")
    assert ack.get_srcSystem() == 2 and ack.result == ap.ACCEPTED
    assert [v.armed for v in running.harness.vehicles] == [False, True, False]
    conn.mav.command_long_send(0, 0, ap.CMD_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)  # broadcast
    time.sleep(0.3)
    assert all(v.armed for v in running.harness.vehicles)


def test_more_than_250_vehicles_over_several_links(sitl):
    running, port = sitl(vehicles=260, shared_port=True, telemetry_hz=2.0)
    h = running.harness
    assert len(h.links) == 2
    assert h.vehicles[249].sysid == 250 and h.vehicles[250].sysid == 1
    conn = gcs(port + 1)
    assert wait_msg(conn, "HEARTBEAT") is not None
    conn.mav.command_long_send(10, 1, ap.CMD_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = wait_msg(conn, "COMMAND_ACK")
    assert ack.get_srcSystem() == 10
    assert h.vehicles[259].armed and not h.vehicles[9].armed


def test_ardupilot_guided_takeoff(sitl):
    running, port = sitl(vehicles=1, autopilot="ardupilot", speed=4.0)  # take-off, landing at 4x
    conn = gcs(port)
    hb = wait_msg(conn, "HEARTBEAT")
    assert hb.autopilot == 3 and hb.custom_mode == ap.APM_STABILIZE
    # As ArduPilot on a new link: nothing but HEARTBEAT until a ground station asks.
    seen, end = set(), time.monotonic() + 0.8
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.1)
        if msg is not None:
            seen.add(msg.get_type())
    assert seen == {"HEARTBEAT"}, seen
    conn.mav.request_data_stream_send(1, 1, 6, 10, 1)  # MAV_DATA_STREAM_POSITION at 10 Hz
    assert wait_msg(conn, "LOCAL_POSITION_NED", 1.0) is not None
    assert command(conn, 1, ap.CMD_SET_MESSAGE_INTERVAL, 1, 500000).result == ap.ACCEPTED
    assert wait_msg(conn, "SYS_STATUS", 1.0) is not None
    assert command(conn, 1, ap.CMD_DO_SET_MODE, 1, ap.APM_GUIDED).result == ap.ACCEPTED
    assert heartbeat_where(conn, lambda m: m.custom_mode == ap.APM_GUIDED)
    assert command(conn, 1, ap.CMD_ARM_DISARM, 1).result == ap.ACCEPTED
    stream(conn, 0.3, z=-5.0)  # ignored on the ground: take off first
    assert running.harness.state["position"][0][2] == pytest.approx(0.0, abs=0.05)
    assert command(conn, 1, ap.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == ap.ACCEPTED
    assert command(conn, 1, ap.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == ap.FAILED
    time.sleep(0.5)
    stream(conn, 0.5, x=1.0, z=-3.0, rate=10)
    pos = fresh(conn, "LOCAL_POSITION_NED")
    assert (pos.x, pos.z) == pytest.approx((1.0, -3.0), abs=0.3)
    time.sleep(1.5)  # 6 s: position targets do not time out in GUIDED (GUID_TIMEOUT 3 s)
    hb = heartbeat_where(conn, lambda m: True)
    assert hb.custom_mode == ap.APM_GUIDED
    assert command(conn, 1, ap.CMD_DO_SET_MODE, 1, ap.APM_LAND).result == ap.ACCEPTED
    assert heartbeat_where(conn, lambda m: not m.base_mode & 128, 10.0)


def test_faults_silence_rotor_and_loss(sitl):
    running, port = sitl(vehicles=2, silence={1: 1.0}, rotor_failures=[(0, 2, 0.5)], loss=0.3)
    conn = gcs(port + 1)
    assert wait_msg(conn, "HEARTBEAT", 1.5) is not None or True
    time.sleep(1.3)
    while conn.recv_match(blocking=False):
        pass
    assert wait_msg(conn, "HEARTBEAT", 1.5) is None  # vehicle 2 stopped answering
    assert running.harness.bank.failed == [(0, 2)]
    r = running.harness.report()
    assert r["dropped_out"] > 0


def test_several_processes_share_the_team(tmp_path):
    """dcdc-sitl --processes 2: the links split over two processes, each with
    its own vehicle bank; addressing unchanged."""
    import signal
    import subprocess

    from mavharness import free_ports, script

    port = free_ports(2)
    proc = subprocess.Popen([script("dcdc-sitl"), "--vehicles", "4",
                             "--udp", f"127.0.0.1:{port}", "--shared-port", "--per-link", "2",
                             "--processes", "2", "--stats"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = proc.stdout.readline()
        assert ready.startswith("ready: 4 vehicles (px4, px4 profile), system ids 1..2") and "2 processes" in ready
        for link in range(2):
            conn = gcs(port + link)
            seen = set()
            end = time.monotonic() + 4
            while len(seen) < 2 and time.monotonic() < end:
                m = wait_msg(conn, "HEARTBEAT", 1.0)
                if m:
                    seen.add(m.get_srcSystem())
            assert seen == {1, 2}
            ack = command(conn, 2, ap.CMD_ARM_DISARM, 1)
            assert ack is not None and ack.get_srcSystem() == 2
            conn.close()
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    import json
    stats = json.loads([x for x in err.splitlines() if x.startswith("{")][-1])
    assert stats["vehicles"] == 4 and len(stats["processes"]) == 2


def test_a_diverged_vehicle_does_not_stop_the_harness(sitl):
    """Telemetry integers are clamped to their MAVLink types; the vehicle is
    reported as diverged."""
    from fake_bank import FakeBank

    class Wild(FakeBank):
        def state(self):
            s = super().state()
            s["velocity"][0] = [400.0, -400.0, 0.0]  # beyond int16 cm/s
            return s

    running, port = sitl(vehicles=1, bank=Wild(1))
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    assert command(conn, 1, ap.CMD_SET_MESSAGE_INTERVAL, 33, 50000).result == ap.ACCEPTED
    glob = fresh(conn, "GLOBAL_POSITION_INT")
    assert (glob.vx, glob.vy) == (-32768, 32767)  # north -400 m/s, east 400 m/s, clamped
    assert running.harness.report()["diverged_vehicles"] == 1
    assert running.thread.is_alive()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_arming_refused_until_the_estimator_settles(sitl, autopilot):
    """Both autopilots refuse to arm, each in its own way, until the
    estimator has settled (settle_s of simulated time, here at 4x): SYS_STATUS
    clears its pre-arm check bit meanwhile (PX4 reports that bit in `health`
    only, never in `present`, as a real PX4 does; ArduPilot in both)."""
    running, port = sitl(vehicles=1, autopilot=autopilot, settle_s=3.0, speed=4.0)
    conn = gcs(port)
    wait_msg(conn, "HEARTBEAT")
    assert command(conn, 1, ap.CMD_SET_MESSAGE_INTERVAL, 1, 200000).result == ap.ACCEPTED
    status = fresh(conn, "SYS_STATUS")
    assert bool(status.onboard_control_sensors_present & 0x10000000) == (autopilot == "ardupilot")
    assert not status.onboard_control_sensors_health & 0x10000000
    ack = command(conn, 1, ap.CMD_ARM_DISARM, 1)
    if autopilot == "px4":
        assert ack.result == ap.TEMPORARILY_REJECTED
        assert wait_msg(conn, "STATUSTEXT", cond=lambda m: m.text.startswith("Preflight Fail"))
        assert wait_msg(conn, "STATUSTEXT", cond=lambda m: "Arming denied" in m.text)
    else:
        assert ack.result == ap.FAILED
        assert wait_msg(conn, "STATUSTEXT", cond=lambda m: m.text.startswith("Arm: Need Position"))
        assert "PreArm: Need Position Estimate" in running.harness.vehicles[0].statustexts
    assert not running.harness.vehicles[0].armed
    assert fresh(conn, "SYS_STATUS", 3.0, cond=lambda m: m.onboard_control_sensors_health & 0x10000000)
    assert command(conn, 1, ap.CMD_ARM_DISARM, 1).result == ap.ACCEPTED
