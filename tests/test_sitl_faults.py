"""dcdc-sitl's fault models behave as the autopilots do, and go where the
failure certificate's envelope says (dcdc.mission.failures): each vehicle
is flown by a scripted ground station inside the test (Harness.deliver and
step_to, no sockets read), at cruise speed, then its fault is injected;
its true path comes from the truth log."""

import math

import numpy as np
import pytest

import dcdc
import mavharness  # noqa: F401  (MAVLink 2 before pymavlink loads)
from dcdc.mavlink import px4 as ap
from dcdc.mavlink.wire import mavlink2
from dcdc.mission.failures import FailureModel, link_loss_reach
from dcdc_sitl import Harness, HarnessOptions

SPEED = 6.0          # m/s, cruise along east
CRUISE_AT = 6.0      # s: take-off (3 s to 4 m) and the speed-up done by then
RATE = 50.0          # setpoints per second


def desired(t: float):
    """ENU position and velocity of the scripted flight: up to 4 m in 3 s,
    then a smooth speed-up (3 s) to SPEED along east."""
    z = 4.0 * min(1.0, t / 3.0)
    vz = 4.0 / 3.0 if t < 3.0 else 0.0
    u = np.clip((t - 3.0) / 3.0, 0.0, 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5          # speed fraction
    x_ramp = 3.0 * SPEED * (2.5 * u**4 - 3 * u**5 + u**6)  # integral of s over the ramp
    x = x_ramp + SPEED * max(0.0, t - 6.0)
    return np.array([x, 0.0, z]), np.array([SPEED * s, 0.0, vz])


class Station:
    """A ground station's messages for vehicle 1 of a harness, delivered in process."""

    def __init__(self, harness):
        self.h = harness
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(self, msg):
        self.h.deliver(0, msg.pack(self.mav))

    def command(self, cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        self.send(self.mav.command_long_encode(1, 1, cmd, 0, *p))

    def setpoint(self, t: float):
        p, v = desired(t)
        origin = self.h.vehicles[0].origin_enu
        x, y, z = p - origin
        self.send(self.mav.set_position_target_local_ned_encode(
            int(t * 1000), 1, 1, ap.FRAME_LOCAL_NED, ap.MASK_POS_VEL_ACC | 1024 | 2048,
            y, x, -z, v[1], v[0], -v[2], 0.0, 0.0, 0.0, 0.0, 0.0))


def fly(tmp_path, autopilot="px4", until=16.0, **faults):
    """Fly the scripted flight until `until` s with the faults given; returns
    (harness, truth log arrays, setpoints taken before and after each second)."""
    path = tmp_path / "truth.npz"
    h = Harness(HarnessOptions(vehicles=1, autopilot=autopilot, settle_s=0.0, port=1,
                               truth_log=str(path), spawns=np.zeros((1, 3)), **faults),
                bank=dcdc.VehicleBank(1, **dcdc.profiles.profile(autopilot).bank_kwargs()),
                log=lambda text: None)
    h.start()
    gs = Station(h)
    counts = {}
    t, dt = 0.0, 1.0 / RATE
    if autopilot == "px4":
        gs.command(ap.CMD_ARM_DISARM, 1)
        for _ in range(5):
            gs.setpoint(0.0)
        gs.command(ap.CMD_DO_SET_MODE, 1, 6, 0)
    else:
        gs.command(ap.CMD_DO_SET_MODE, 1, ap.APM_GUIDED)
        gs.command(ap.CMD_ARM_DISARM, 1)
        gs.command(ap.CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0.6)
        while not h.vehicles[0].airborne and t < 10.0:
            t += dt
            h.step_to(t)
        start = t
    start = t
    while t < until:
        t += dt
        gs.setpoint(t - start)
        h.step_to(t)
        counts[round(t, 2)] = (h.vehicles[0].stats["setpoints"], h.stats["datagrams_out"])
    h.close()
    with np.load(path) as log:
        truth = {k: log[k] for k in log.files}
    truth["t_plan"] = truth["t"] - start
    return h, truth, counts


def _check_envelope(truth, t_fail, kind, **model):
    """Every true position after t_fail inside the envelope from the true
    state at t_fail (so without delta); returns the largest distance from
    the failure point (m)."""
    r = FailureModel(kind=kind, **model).resolved()
    t = truth["t"]
    k = int(np.searchsorted(t, t_fail))
    x0, v0 = truth["position"][k, 0], truth["velocity"][k, 0]
    a0 = (truth["velocity"][k + 1, 0] - truth["velocity"][k - 1, 0]) / (t[k + 1] - t[k - 1])
    worst = 0.0
    for j in range(k, len(t)):
        tau = t[j] - t[k]
        low, high = link_loss_reach(v0[None], v0[None], np.abs(a0)[None] + 0.1, tau, r, tau)
        x = truth["position"][j, 0] - x0
        lo, hi = low[0], high[0]
        if kind == "px4-link-loss" and r["action"] == "land" and tau > r["keep_s"]:
            lo = lo.copy()
            lo[2] = -math.inf
        assert np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9), (tau, x, lo, hi)
        worst = max(worst, float(np.abs(x[:2]).max()))
    return worst


@pytest.mark.parametrize("action", [5, 0])
def test_px4_silenced_keeps_its_setpoint_then_holds_or_lands_inside_its_envelope(tmp_path, action):
    t_fail = 9.0
    h, truth, counts = fly(tmp_path, silence={0: t_fail}, params={"COM_OBL_RC_ACT": action},
                           until=20.0)
    v = h.vehicles[0]
    # The link is cut both ways: nothing taken, nothing sent after the cut.
    after = [c for t, c in counts.items() if t > t_fail + 0.1]
    assert after[0] == after[-1]
    # ... and its autopilot ran on: offboard loss after COM_OF_LOSS_T, then
    # Hold (5) or Land (0: PX4 would take NAV_RCL_ACT; the harness lands).
    assert v.failsafe is not None and v.offboard_lost
    assert v.behaviour == ("hold" if action == 5 else "land")
    tt, pos, vel = truth["t"], truth["position"][:, 0], truth["velocity"][:, 0]
    assert abs(vel[np.searchsorted(tt, t_fail), 0] - SPEED) < 0.5  # at cruise when cut
    reach = _check_envelope(truth, t_fail, "px4-link-loss",
                            action="hold" if action == 5 else "land")
    # It flew on, braked and stopped: metres beyond the cut, at rest at the end.
    assert reach > SPEED * 1.0 and np.linalg.norm(vel[-1, :2]) < 0.2
    if action == 5:
        assert pos[-1, 2] > 3.0
    else:
        assert pos[-1, 2] < pos[np.searchsorted(tt, t_fail), 2] - 2.0


def test_ardupilot_guided_flies_on_for_guid_timeout_then_stops_inside_its_envelope(tmp_path):
    t_fail = 10.0
    h, truth, counts = fly(tmp_path, autopilot="ardupilot", silence={0: t_fail}, until=22.0)
    tt, pos, vel = truth["t"], truth["position"][:, 0], truth["velocity"][:, 0]
    k = np.searchsorted(tt, t_fail)
    # Still at speed 2 s after the cut (GUID_TIMEOUT 3 s), at rest in the end.
    assert vel[np.searchsorted(tt, t_fail + 2.0), 0] > SPEED - 1.0
    assert np.linalg.norm(vel[-1]) < 0.3
    reach = _check_envelope(truth, t_fail, "ardupilot-link-loss")
    assert reach > SPEED * 3.0 - 1.0
    # It stops at the target's position: where the setpoint would have been at GUID_TIMEOUT.
    target = pos[k, 0] + SPEED * 3.0
    assert abs(pos[-1, 0] - target) < 1.5


def test_a_loss_burst_longer_than_com_of_loss_t_fails_over_then_rejoins(tmp_path):
    t_fail, burst = 9.0, 2.0
    h, truth, counts = fly(tmp_path, loss_bursts=[(0, t_fail, burst)],
                           params={"COM_OBL_RC_ACT": 5}, until=18.0)
    v = h.vehicles[0]
    during = [c for t, c in counts.items() if t_fail + 0.1 < t < t_fail + burst - 0.05]
    assert during[0] == during[-1]                            # nothing in or out
    assert counts[max(counts)][0] > during[-1][0]             # setpoints again after it
    assert v.behaviour == "offboard" and v.failsafe is None   # back in offboard
    assert any("offboard signal lost" in s for s in v.statustexts)
    assert any("regained" in s for s in v.statustexts)
    # During the burst it stayed inside its envelope (then the stream is back).
    sel = truth["t"] <= t_fail + burst
    cut = {k: a[sel] for k, a in truth.items() if k in ("t", "position", "velocity")}
    _check_envelope(cut, t_fail, "px4-link-loss", action="hold")


def test_a_push_takes_it_beyond_delta_and_it_comes_back(tmp_path):
    t_push, offset = 9.0, (0.0, 2.0, 0.0)
    h, truth, _ = fly(tmp_path, pushes=[(0, offset, t_push)], until=15.0)
    tt, pos = truth["t"], truth["position"][:, 0]
    off = np.abs(pos[:, 1])                     # the path is y = 0
    delta = 0.5
    assert off[tt < t_push].max() < delta      # on its path before
    assert off.max() > delta                   # left it beyond delta
    assert off.max() <= delta + 2.0            # within delta + the push (push_m 2 m here)
    assert off[-1] < delta                     # and came back


def test_fault_options_are_checked():
    from dcdc_sitl.cli import UsageError, build_parser, options_from_args

    def options(*argv):
        return options_from_args(build_parser().parse_args(["--vehicles", "2", *argv]))

    o = options("--loss-burst", "2@5:1.5", "--push", "1:1,-2,0@3", "--param", "COM_OBL_RC_ACT=5")
    assert o.loss_bursts == [(1, 5.0, 1.5)] and o.pushes == [(0, (1.0, -2.0, 0.0), 3.0)]
    assert o.params == {"COM_OBL_RC_ACT": 5.0}
    for argv, words in ((("--loss-burst", "3@5:1"), "vehicle 3 is not in 1..2"),
                        (("--loss-burst", "1@5:0"), "a duration > 0"),
                        (("--push", "1:1,2@3"), "three finite offsets"),
                        (("--push", "x"), "expected VEHICLE:DX,DY,DZ@SECONDS"),
                        (("--param", "COM_OBL_RC_ACT"), "expected NAME=NUMBER")):
        with pytest.raises(UsageError, match=words):
            options(*argv)
    with pytest.raises(ValueError, match="parameter NOPE is not one of"):
        Harness(HarnessOptions(vehicles=1, params={"NOPE": 1.0}), bank=dcdc.VehicleBank(1)).start()
