"""One simulated autopilot's MAVLink behaviour: modes, arming, commands and
their ACKs, parameters, setpoint validation, offboard rules and failsafes.

A :class:`Vehicle` holds no physics: the harness owns one batched vehicle
bank, and a vehicle reads its row of the bank's state and writes its row of
the setpoint arrays. Times are harness seconds (monotonic, from start).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from dcdc.mavlink import px4 as ap
from dcdc.mavlink.frames import enu_to_ned
from dcdc.mavlink.wire import mavlink2, payload_dtype

PARAM_REAL32, PARAM_INT32 = 9, 6

# name -> (type, default, min, max). The harness's failsafe parameters.
PX4_PARAMS = {
    "COM_OF_LOSS_T": (PARAM_REAL32, 1.0, 0.0, 60.0),    # s without setpoints before the failsafe
    # The offboard-loss action, at once (PX4's mode fallback is not deferred:
    # COM_FAIL_ACT_T does not apply): 5 Hold, 4 Land, 6 Terminate and 7 Disarm
    # (motors off); 0-2 (Position, Altitude, Stabilized: without RC PX4 takes
    # NAV_RCL_ACT, Return by default) and 3 (Return) are not modelled: Land.
    "COM_OBL_RC_ACT": (PARAM_INT32, 0, 0, 7),
    "COM_FAIL_ACT_T": (PARAM_REAL32, 5.0, 0.0, 25.0),  # s of Hold before a deferrable failsafe's action
    "COM_DISARM_LAND": (PARAM_REAL32, 2.0, -1.0, 20.0),  # s landed before auto-disarm (<0: never)
    "MIS_TAKEOFF_ALT": (PARAM_REAL32, 2.5, 0.0, 80.0),  # m above home for NAV_TAKEOFF without alt
    "MPC_LAND_SPEED": (PARAM_REAL32, 0.7, 0.2, 5.0),   # m/s descent in AUTO.LAND
}
# PX4's Hold braking from motion (navigator's stop point, the smooth
# trajectory to it): its defaults, not settable here.
MPC_ACC_HOR = 3.0    # m/s^2
MPC_JERK_AUTO = 4.0  # m/s^3
APM_PARAMS = {
    "GUID_TIMEOUT": (PARAM_REAL32, 3.0, 0.1, 5.0),     # s a velocity/acceleration target lasts
    # (ModeGuided: then the velocity and acceleration targets are zeroed and
    # the vehicle stops at the target's position)
    "LAND_SPEED": (PARAM_INT32, 50, 30, 200),          # cm/s final descent
    "FS_GCS_ENABLE": (PARAM_INT32, 0, 0, 7),
    "PILOT_TKOFF_ALT": (PARAM_REAL32, 0.0, 0.0, 1000.0),
}

# Absurd targets are rejected: farther than this from the origin, faster, harder.
MAX_POSITION_M = 10_000.0
MAX_SPEED_MS = 50.0
MAX_ACCEL_MS2 = 50.0


#: SET_POSITION_TARGET_LOCAL_NED as payload rows (check_setpoints).
SETPOINT = mavlink2.MAVLink_set_position_target_local_ned_message
SETPOINT_DTYPE = payload_dtype(SETPOINT)
#: Why a setpoint is rejected, in the order the checks run (check_setpoints' codes).
#: The same fields in float64: a message handed over in Python, not off the wire.
_SETPOINT_DTYPE_F64 = np.dtype([(n, np.float64 if SETPOINT_DTYPE[n].kind == "f" else SETPOINT_DTYPE[n])
                               for n in SETPOINT_DTYPE.names])
REJECT_REASONS = ("frame", "force", "partial_mask", "no_position_or_velocity", "nan", "range")
_FRAMES_PX4 = (ap.FRAME_LOCAL_NED, ap.FRAME_BODY_NED)
_FRAMES_APM = (ap.FRAME_LOCAL_NED, ap.FRAME_LOCAL_OFFSET_NED, ap.FRAME_BODY_NED,
               ap.FRAME_BODY_OFFSET_NED)


def check_setpoints(rows: np.ndarray, px4: np.ndarray, pos: np.ndarray, yaw: np.ndarray,
                    origin: np.ndarray) -> dict:
    """Validate M SET_POSITION_TARGET_LOCAL_NED targets at once and convert
    the good ones to the shared ENU frame (docs/mavlink.md "Setpoints").

    rows: (M,) SETPOINT_DTYPE; px4: (M,) bool, the receiving vehicle's
    autopilot; pos: (M, 3) its ENU position, yaw: (M,) its heading (rad from
    east), origin: (M, 3) its LOCAL_NED origin in ENU. Returns ``reason``
    (M,) int: -1 accepted, else an index into REJECT_REASONS (the first
    check that fails); ``p``, ``v``, ``a`` (M, 3) ENU and ``yaw`` (M,) rad
    from east, NaN where unused; ``use_p``, ``use_v``, ``use_a``,
    ``use_yaw`` (M,) bool."""
    frame = rows["coordinate_frame"].astype(np.int64)
    mask = rows["type_mask"].astype(np.int64)
    g = [(mask >> shift) & 7 for shift in (0, 3, 6)]
    use_p, use_v, use_a = (x == 0 for x in g)
    use_yaw = (mask & 1024) == 0
    f64 = lambda *names: np.column_stack([rows[n].astype(np.float64) for n in names])  # noqa: E731
    p, v, a = f64("x", "y", "z"), f64("vx", "vy", "vz"), f64("afx", "afy", "afz")
    yaw_ned = rows["yaw"].astype(np.float64)
    frame_ok = np.where(px4, np.isin(frame, _FRAMES_PX4), np.isin(frame, _FRAMES_APM))
    with np.errstate(invalid="ignore", over="ignore"):
        finite = [~use | np.all(np.isfinite(x), axis=1) for use, x in ((use_p, p), (use_v, v),
                                                                       (use_a, a))]
        nan = ~(finite[0] & finite[1] & finite[2]) | (use_yaw & ~np.isfinite(yaw_ned))
        out_of_range = ((use_p & (np.max(np.abs(p), axis=1) > MAX_POSITION_M))
                        | (use_v & (np.sqrt(np.sum(v * v, axis=1)) > MAX_SPEED_MS))
                        | (use_a & (np.sqrt(np.sum(a * a, axis=1)) > MAX_ACCEL_MS2))
                        | (use_yaw & (np.abs(yaw_ned) > 4 * math.pi)))
    checks = [~frame_ok, (mask & 512) != 0, ~((g[0] % 7 == 0) & (g[1] % 7 == 0) & (g[2] % 7 == 0)),
              ~(use_p | use_v), nan, out_of_range]
    reason = np.select(checks, np.arange(len(checks)), -1)
    # Into the shared ENU frame: (north, east, down) -> (east, north, up); body
    # frames rotated by the vehicle's heading, offsets from its position.
    body = (frame == ap.FRAME_BODY_NED) | (frame == ap.FRAME_BODY_OFFSET_NED)
    if body.any():
        c, s = np.cos(math.pi / 2 - yaw[body]), np.sin(math.pi / 2 - yaw[body])
        with np.errstate(invalid="ignore", over="ignore"):  # (NaN in unused fields)
            for x in (p, v, a):
                xb = x[body]
                x[body] = np.column_stack([c * xb[:, 0] - s * xb[:, 1], s * xb[:, 0] + c * xb[:, 1],
                                           xb[:, 2]])
    base = np.where((frame == ap.FRAME_LOCAL_NED)[:, None], origin, pos)
    nan3 = np.full_like(p, np.nan)
    return {"reason": reason, "use_p": use_p, "use_v": use_v, "use_a": use_a, "use_yaw": use_yaw,
            "p": np.where(use_p[:, None], np.column_stack(
                [p[:, 1] + base[:, 0], p[:, 0] + base[:, 1], base[:, 2] - p[:, 2]]), nan3),
            "v": np.where(use_v[:, None], np.column_stack([v[:, 1], v[:, 0], -v[:, 2]]), nan3),
            "a": np.where(use_a[:, None], np.column_stack([a[:, 1], a[:, 0], -a[:, 2]]), nan3),
            "yaw": np.where(use_yaw, math.pi / 2 - yaw_ned, np.nan),
            "frame": frame.tolist(), "type_mask": mask.tolist()}

GPS, AHRS, PREARM = 0x20, 0x200000, 0x10000000
SENSORS = (0x1 | 0x2 | 0x4 | 0x8 | GPS | 0x8000 | AHRS | PREARM)  # gyro accel mag baro GPS motors AHRS prearm
#: Why arming is refused before the estimator settles, as each autopilot says it.
PREARM_TEXT_PX4 = "Preflight Fail: No valid position estimate"
PREARM_TEXT_APM = "PreArm: Need Position Estimate"
PREARM_PERIOD_S = 5.0  # ArduPilot repeats its PreArm failures while disarmed

CAP_PARAM_FLOAT = 1 << 1
CAP_SET_POSITION_TARGET_LOCAL_NED = 1 << 7
CAP_MAVLINK2 = 1 << 13
CAP_PARAM_ENCODE_BYTEWISE = 1 << 11
CAP_PARAM_ENCODE_C_CAST = 1 << 17


class Target:
    """A validated setpoint in the shared ENU frame (None = field unused)."""
    __slots__ = ("position", "velocity", "acceleration", "yaw", "received_s", "frame", "type_mask",
                 "raw")

    def __init__(self, position, velocity, acceleration, yaw, received_s, frame, type_mask, raw):
        self.position, self.velocity, self.acceleration = position, velocity, acceleration
        self.yaw, self.received_s, self.frame, self.type_mask, self.raw = \
            yaw, received_s, frame, type_mask, raw


BEHAVIOURS = ("hold", "offboard", "takeoff", "land", "guided")
FAILSAFES = (None, "hold", "land")


class FleetState:
    """The mode, target and setpoint-stream state of N vehicles, a row each,
    in arrays: what the harness reads and writes for every vehicle at once
    (setpoints taken, what the controllers track, the mode logic's quiet
    case). A :class:`Vehicle`'s attributes of these names are its row (the
    model apart from the workspace: the vehicles' rules in Python, their
    state where numpy reaches all of it). None is NaN in the optional
    floats; a target's unused fields are NaN with their ``use_*`` False.
    """

    def __init__(self, n: int):
        self.n = n
        self.px4 = np.ones(n, dtype=bool)            # autopilot (fixed)
        self.ground_z = np.zeros(n)                  # ENU height of the ground (fixed)
        self.armed = np.zeros(n, dtype=bool)
        self.behaviour = np.zeros(n, dtype=np.int8)  # index into BEHAVIOURS
        self.airborne = np.zeros(n, dtype=bool)      # took off (ArduPilot uses position targets only then)
        self.silent = np.zeros(n, dtype=bool)        # stopped answering (fault injection)
        self.failsafe = np.zeros(n, dtype=np.int8)   # index into FAILSAFES
        self.failsafe_s = np.zeros(n)                # since when
        self.hold_point = np.zeros((n, 3))           # ENU
        self.hold_yaw = np.zeros(n)                  # rad from east
        self.takeoff_alt = np.full(n, np.nan)        # ENU z of a take-off under way
        self.land_z = np.full(n, np.nan)             # the descending position setpoint's z
        self.landed_since = np.full(n, np.nan)
        self.loss_s = np.full(n, np.inf)             # COM_OF_LOSS_T (PX4; inf: no such failsafe)
        self.keep_s = np.full(n, 0.5)                # s a position + velocity target is flown on
        #                                              (PX4: MAX_EXTRAPOLATION_S; ArduPilot: GUID_TIMEOUT)
        # Braking from motion (PX4 Hold and Land on offboard loss): since when
        # (NaN: not braking), from where, the horizontal velocity then, and the
        # profile's deceleration and jerk (MPC_ACC_HOR, MPC_JERK_AUTO).
        self.brake_s = np.full(n, np.nan)
        self.brake_p = np.zeros((n, 3))
        self.brake_v = np.zeros((n, 3))
        self.brake_a = np.full(n, 3.0)
        self.brake_j = np.full(n, 4.0)
        self.land_speed = np.zeros(n)                # m/s: MPC_LAND_SPEED (PX4), LAND_SPEED (ArduPilot)
        # The target (Target's fields) and the setpoint stream.
        self.has_target = np.zeros(n, dtype=bool)
        self.use_p, self.use_v, self.use_a, self.use_yaw = (np.zeros(n, dtype=bool) for _ in range(4))
        self.target_p, self.target_v, self.target_a = (np.full((n, 3), np.nan) for _ in range(3))
        self.target_yaw = np.full(n, np.nan)
        self.target_s = np.zeros(n)                  # when it arrived
        self.target_frame = np.zeros(n, dtype=np.int64)
        self.target_mask = np.zeros(n, dtype=np.int64)
        self.target_raw = np.zeros((n, 3))           # the vehicle's position then
        self.setpoints = np.zeros(n, dtype=np.int64)  # accepted so far
        self.setpoint_last = np.full(n, -np.inf)     # when the last two accepted ones arrived
        self.setpoint_prev = np.full(n, -np.inf)

    def target(self, r: int) -> Target | None:
        if not self.has_target[r]:
            return None

        def field(use, values):
            return values[r].copy() if use[r] else None

        return Target(field(self.use_p, self.target_p), field(self.use_v, self.target_v),
                      field(self.use_a, self.target_a),
                      float(self.target_yaw[r]) if self.use_yaw[r] else None, float(self.target_s[r]),
                      int(self.target_frame[r]), int(self.target_mask[r]), self.target_raw[r].copy())

    def put_target(self, r: int, t: Target | None) -> None:
        self.has_target[r] = t is not None
        if t is None:
            return
        for use, values, x in ((self.use_p, self.target_p, t.position),
                               (self.use_v, self.target_v, t.velocity),
                               (self.use_a, self.target_a, t.acceleration)):
            use[r] = x is not None
            values[r] = x if x is not None else np.nan
        self.use_yaw[r] = t.yaw is not None
        self.target_yaw[r] = t.yaw if t.yaw is not None else np.nan
        self.target_s[r], self.target_frame[r], self.target_mask[r] = t.received_s, t.frame, t.type_mask
        self.target_raw[r] = t.raw


    # ------------------------------------------- many vehicles at once (the harness)
    def take(self, idx: np.ndarray, checked: dict, nows: np.ndarray, pos: np.ndarray) -> None:
        """Accept rows of check_setpoints' result (those with reason -1) for
        vehicles idx (M,), which arrived at nows (M,) while at ENU pos (M,
        3), in row order: as Vehicle._set_position_target takes them one at
        a time (tests/test_sitl_fuzz.py) — each vehicle's last one its
        target, its last two the stream's times, a yaw the held yaw in
        offboard. (Rejections are the caller's to count.)"""
        acc = np.flatnonzero(checked["reason"] < 0)
        if not len(acc):
            return
        who = idx[acc]
        u, last = _last_of_each(who)           # each vehicle's last accepted row (in acc)
        rows = acc[last]
        self.has_target[u] = True
        for use, values, key in ((self.use_p, self.target_p, "p"), (self.use_v, self.target_v, "v"),
                                 (self.use_a, self.target_a, "a")):
            use[u] = checked["use_" + key][rows]
            values[u] = checked[key][rows]      # (NaN where unused)
        self.use_yaw[u] = checked["use_yaw"][rows]
        self.target_yaw[u] = checked["yaw"][rows]
        self.target_s[u] = nows[rows]
        self.target_frame[u] = np.asarray(checked["frame"])[rows]
        self.target_mask[u] = np.asarray(checked["type_mask"])[rows]
        self.target_raw[u] = pos[rows]
        count = np.bincount(who, minlength=self.n)[u]
        rest = np.ones(len(who), dtype=bool)
        rest[last] = False
        u2, last2 = _last_of_each(who[rest])    # the one before each vehicle's last
        prev = self.setpoint_last[u].copy()
        prev[np.searchsorted(u, u2)] = nows[acc[np.flatnonzero(rest)[last2]]]
        self.setpoint_prev[u], self.setpoint_last[u] = prev, nows[rows]
        self.setpoints[u] += count
        yawed = np.flatnonzero(checked["use_yaw"][acc]
                               & (self.behaviour[who] == BEHAVIOURS.index("offboard")))
        u3, last3 = _last_of_each(who[yawed])
        self.hold_yaw[u3] = checked["yaw"][acc[yawed[last3]]]

    def tracked(self, idx: np.ndarray, nows: np.ndarray, pos: np.ndarray, yaw: np.ndarray,
                dt: float):
        """What the controllers of vehicles idx (M,, distinct) track at nows
        (M,), given their ENU pos (M, 3) and yaw (M,), dt since the last
        call: position (M, 3), velocity and acceleration (M, 3) or NaN, yaw
        (M,). Disarmed: where it is (never below the ground), its yaw. In
        offboard (ArduPilot: guided, airborne, with a target): the target
        (a velocity-only one moves the position along it), else the held
        point. Taking off: above the held point at the take-off height.
        Landing: above it, descending at the land speed (the descent
        advanced by dt) to half a metre below the ground. Else the held point."""
        b, armed = self.behaviour[idx], self.armed[idx]
        guided = b == BEHAVIOURS.index("guided")
        follow = armed & ((b == BEHAVIOURS.index("offboard"))
                          | (guided & self.airborne[idx] & self.has_target[idx]))
        targeted = follow & self.has_target[idx]
        takeoff = armed & ~follow & ((b == BEHAVIOURS.index("takeoff"))
                                     | (guided & ~np.isnan(self.takeoff_alt[idx])))
        landing = armed & ~follow & ~takeoff & (b == BEHAVIOURS.index("land"))
        p = self.hold_point[idx]
        v = np.full((len(idx), 3), np.nan)
        a = v.copy()
        y = self.hold_yaw[idx]
        rest = ~armed  # on the ground, disarmed: where it is, never below the ground
        z = pos[rest, 2]
        ground = self.ground_z[idx][rest]
        p[rest] = np.column_stack([pos[rest, 0], pos[rest, 1], np.where(ground < z, ground, z)])
        y[rest] = yaw[rest]
        if targeted.any():
            k = idx[targeted]
            age = (nows[targeted] - self.target_s[k])[:, None]
            # A velocity-only target: the position setpoint moves along it.
            p[targeted] = np.where(self.use_p[k, None], self.target_p[k], self.target_raw[k]
                                   + self.target_v[k] * age)
            v[targeted], a[targeted] = self.target_v[k], self.target_a[k]
            y[targeted] = np.where(self.use_yaw[k], self.target_yaw[k], y[targeted])
            # ArduPilot GUIDED: a target with a velocity is flown on (its position
            # integrated along the velocity and acceleration) for GUID_TIMEOUT; then
            # the velocity and acceleration are zeroed and it stops at the position.
            late = guided[targeted] & ~self.px4[k] & self.use_v[k] & (age[:, 0] > self.keep_s[k])
            if late.any():
                rows = np.flatnonzero(targeted)[late]
                kk, T = k[late], self.keep_s[k[late]][:, None]
                base = np.where(self.use_p[kk, None], self.target_p[kk], self.target_raw[kk])
                acc = np.where(self.use_a[kk, None], self.target_a[kk], 0.0)
                p[rows] = base + self.target_v[kk] * T + 0.5 * acc * T * T
                v[rows], a[rows] = 0.0, 0.0
        p[takeoff, 2] = self.takeoff_alt[idx[takeoff]]
        braking = armed & ~follow & ~np.isnan(self.brake_s[idx])
        if braking.any():
            k = idx[braking]
            bp, bv, ba = brake_profile(self.brake_v[k], self.brake_a[k], self.brake_j[k],
                                       nows[braking] - self.brake_s[k])
            p[braking, :2] = self.brake_p[k, :2] + bp[:, :2]
            v[braking] = 0.0
            a[braking] = 0.0
            v[braking, :2], a[braking, :2] = bv[:, :2], ba[:, :2]
        if landing.any():
            k = idx[landing]
            speed, floor = self.land_speed[k], self.ground_z[k] - 0.5
            z = np.where(np.isnan(self.land_z[k]), pos[landing, 2], self.land_z[k]) - speed * dt
            self.land_z[k] = z = np.where(z > floor, z, floor)
            p[landing, 2] = z
            v[landing, 2] = np.where(z > floor, -speed, 0.0)
            plain = ~braking[landing]
            v[np.flatnonzero(landing)[plain]] = np.where(np.arange(3) == 2, v[np.flatnonzero(landing)[plain]], 0.0)
        return p, v, a, y

    def quiet(self, now: float, idx: np.ndarray, pos: np.ndarray, on_ground: np.ndarray) -> np.ndarray:
        """Vehicle.update for the vehicles idx (M,) with nothing to decide
        at `now` — a PX4 holding or in offboard with its setpoints coming,
        no failsafe, no take-off, not landed: it only notes that it is
        airborne — done here for all of them; returns the rows whose
        update must run (M,) bool."""
        b = self.behaviour[idx]
        offboard = b == BEHAVIOURS.index("offboard")
        busy = (~self.px4[idx] | (self.failsafe[idx] != 0) | (b == BEHAVIOURS.index("takeoff"))
                | (b == BEHAVIOURS.index("guided"))
                | (offboard & (now - self.setpoint_last[idx] > self.loss_s[idx]))
                | (self.armed[idx] & on_ground & (b == BEHAVIOURS.index("land"))))
        k = idx[~busy]
        lifted = ~on_ground[~busy] & (pos[~busy, 2] > self.ground_z[k] + 0.5)
        self.airborne[k] |= lifted
        self.landed_since[k] = np.nan
        return busy


def take_setpoints(vehicles: list, idx: np.ndarray, checked: dict, nows: np.ndarray,
                   pos: np.ndarray) -> None:
    """check_setpoints' result for vehicles[idx] (M,), which arrived at
    nows (M,) while at ENU pos (M, 3), in row order: each rejection counted
    by its vehicle, the rest taken (FleetState.take; the vehicles share one)."""
    reasons = checked["reason"]
    for r in np.flatnonzero(reasons >= 0).tolist():
        vehicles[idx[r]]._reject(REJECT_REASONS[reasons[r]])
    if len(idx):
        vehicles[idx[0]].fleet.take(idx, checked, nows, pos)


def braking_distance(speed, accel, jerk):
    """PX4's computeBrakingDistanceFromVelocity (navigator's braking stop
    point): speed (v / (2 a) + a / j), m; an upper bound on brake_profile's."""
    return speed * (speed / (2.0 * accel) + accel / jerk)


def brake_profile(v0: np.ndarray, accel: np.ndarray, jerk: np.ndarray, t: np.ndarray):
    """Braking from velocity v0 (M, 3) along it: the deceleration ramps up at
    `jerk` to `accel` (M,), then holds until at rest. Returns the
    displacement, velocity and acceleration (M, 3) at times t (M,) s since
    the start. Its distance, s0^2 / (2 a) + s0 a / (2 j) - a^3 / (24 j^2),
    is within braking_distance."""
    s0 = np.linalg.norm(v0, axis=1)
    u = np.divide(v0, s0[:, None], out=np.zeros_like(v0), where=s0[:, None] > 0)
    t = np.maximum(t, 0.0)
    t1 = np.minimum(accel / jerk, np.sqrt(2.0 * s0 / jerk))      # end of the ramp
    x1 = s0 * t1 - jerk * t1**3 / 6.0
    v1 = s0 - 0.5 * jerk * t1**2
    a1 = jerk * t1
    t2 = t1 + np.divide(v1, a1, out=np.zeros_like(v1), where=a1 > 0)  # at rest
    ramp = t <= t1
    tc = np.minimum(t, t2) - t1
    x = np.where(ramp, s0 * t - jerk * t**3 / 6.0, x1 + v1 * tc - 0.5 * a1 * tc**2)
    v = np.where(ramp, s0 - 0.5 * jerk * t**2, np.maximum(v1 - a1 * tc, 0.0))
    a = np.where(ramp, jerk * t, np.where(t < t2, a1, 0.0))
    return u * x[:, None], u * v[:, None], -u * a[:, None]


def _last_of_each(values: np.ndarray):
    """(the distinct values, ascending; the position of each one's last occurrence)."""
    u, first_from_end = np.unique(values[::-1], return_index=True)
    return u, len(values) - 1 - first_from_end


def _row(name: str, kind: str = "float"):
    """A Vehicle attribute kept in its row of the FleetState column `name`:
    kind bool, float, optional (None <-> NaN) or vector (a copy out)."""
    get = {"bool": bool, "float": float, "vector": np.copy,
           "optional": lambda x: None if x != x else float(x)}[kind]

    def fget(self):
        return get(getattr(self.fleet, name)[self.row])

    def fset(self, value):
        getattr(self.fleet, name)[self.row] = np.nan if value is None else value

    return property(fget, fset, doc=f"(this vehicle's row of FleetState.{name})")


class Vehicle:
    """Protocol state of vehicle ``index`` (system id ``sysid``, component 1).

    ``origin_enu`` is its LOCAL_NED origin in the shared ENU frame, ``home_enu``
    its home (spawn point). ``send(msg)`` queues a message to its ground
    station; ``log(text)`` reports to the harness's stderr. Its mode and
    target live in row ``row`` of ``fleet`` (a FleetState the harness shares
    among its vehicles; a vehicle of its own by default).
    """

    armed = _row("armed", "bool")
    airborne = _row("airborne", "bool")
    silent = _row("silent", "bool")
    hold_point = _row("hold_point", "vector")
    hold_yaw = _row("hold_yaw")
    takeoff_alt_enu = _row("takeoff_alt", "optional")
    land_z = _row("land_z", "optional")
    landed_since = _row("landed_since", "optional")

    def __init__(self, index: int, sysid: int, autopilot: int, home_enu, origin_enu, ground_z: float,
                 send, geo, settle_s: float = 0.0, fleet: FleetState | None = None, row: int = 0):
        self.index, self.sysid, self.autopilot = index, sysid, autopilot
        self.fleet, self.row = (fleet, row) if fleet is not None else (FleetState(1), 0)
        self.px4 = autopilot == ap.AUTOPILOT_PX4
        self.home_enu = np.asarray(home_enu, dtype=float)
        self.origin_enu = np.asarray(origin_enu, dtype=float)
        self.ground_z = ground_z
        self.fleet.px4[self.row], self.fleet.ground_z[self.row] = self.px4, ground_z
        self.send = send
        self.geo = geo
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)  # encoder only
        table = PX4_PARAMS if self.px4 else APM_PARAMS
        self.param_spec = dict(table)
        self.params = {name: spec[1] for name, spec in table.items()}
        self._params_changed()
        self.armed = False
        self.behaviour = "hold"   # hold | offboard | takeoff | land | guided
        self.custom_mode = (ap.px4_custom_mode(ap.PX4_AUTO, ap.PX4_AUTO_LOITER) if self.px4
                            else ap.APM_STABILIZE)
        self.target = None
        self.hold_point = self.home_enu.copy()
        self.hold_yaw = 0.0
        self.takeoff_alt_enu = None
        self.land_z = None
        self.failsafe = None       # None | ("hold", since_s) | ("land", since_s)
        self.landed_since = None
        self.airborne = False      # ArduPilot: took off (position targets used only then)
        self.silent = False
        self.offboard_lost = False  # PX4: in the offboard-loss failsafe (clears when the stream is back)
        self._counts = {"rejected": 0, "commands": 0, "unsupported": 0}
        self.rejected_reasons: dict[str, int] = {}
        self.statustexts: list[str] = []
        self.text_id = 0  # id of the last chunked STATUSTEXT
        self.settle_s = settle_s   # estimator settle time after boot: arming refused until then
        self.next_prearm_text = 0.0

    # ------------------------------------------------- state in the fleet's row
    @property
    def behaviour(self) -> str:
        return BEHAVIOURS[self.fleet.behaviour[self.row]]

    @behaviour.setter
    def behaviour(self, value: str) -> None:
        self.fleet.behaviour[self.row] = BEHAVIOURS.index(value)

    @property
    def failsafe(self):
        kind = FAILSAFES[self.fleet.failsafe[self.row]]
        return None if kind is None else (kind, float(self.fleet.failsafe_s[self.row]))

    @failsafe.setter
    def failsafe(self, value) -> None:
        self.fleet.failsafe[self.row] = FAILSAFES.index(None if value is None else value[0])
        self.fleet.failsafe_s[self.row] = 0.0 if value is None else value[1]
        if value is None:  # a mode change ends a failsafe's braking
            self.fleet.brake_s[self.row] = np.nan
            self.offboard_lost = False

    @property
    def target(self) -> Target | None:
        return self.fleet.target(self.row)

    @target.setter
    def target(self, t: Target | None) -> None:
        self.fleet.put_target(self.row, t)

    @property
    def stats(self) -> dict:
        return {"setpoints": int(self.fleet.setpoints[self.row]), **self._counts}

    def _params_changed(self) -> None:
        """Parameters the harness reads for every vehicle at once, into the fleet's row."""
        if self.px4:
            self.fleet.loss_s[self.row] = float(self.params["COM_OF_LOSS_T"])
        else:
            self.fleet.keep_s[self.row] = float(self.params["GUID_TIMEOUT"])
        self.fleet.land_speed[self.row] = (float(self.params["MPC_LAND_SPEED"]) if self.px4
                                           else self.params["LAND_SPEED"] / 100.0)

    def _took_setpoint(self, now: float) -> None:
        f, r = self.fleet, self.row
        f.setpoints[r] += 1
        f.setpoint_prev[r], f.setpoint_last[r] = f.setpoint_last[r], now

    # ----------------------------------------------------------------- helpers
    @property
    def in_offboard(self) -> bool:
        return self.behaviour == "offboard"

    def mode_label(self) -> str:
        return ap.mode_name(self.autopilot, self.custom_mode)

    def status(self, severity: int, text: str) -> None:
        """STATUSTEXT; a text longer than 50 bytes goes out in chunks of 50
        with one id and chunk_seq 0, 1, ... (MAVLink 2), as PX4 sends them."""
        self.statustexts.append(text)
        data = text.encode()
        if len(data) <= 50:
            self.send(self.mav.statustext_encode(severity, data))
            return
        self.text_id = self.text_id % 65535 + 1
        # A text that fills its last chunk ends with an empty one (MAVLink's rule).
        for seq, start in enumerate(range(0, len(data) + (len(data) % 50 == 0), 50)):
            self.send(self.mav.statustext_encode(severity, data[start:start + 50], self.text_id, seq))

    def stream_ok(self, now: float) -> bool:
        """Setpoints arriving above 2 Hz: the latest less than 0.5 s old and,
        when there are two, less than 0.5 s apart. (PX4 takes the offboard
        signal as present from the first setpoint, which is what MAVSDK's
        set-then-start relies on.)"""
        last, prev = self.fleet.setpoint_last[self.row], self.fleet.setpoint_prev[self.row]
        if now - last > 0.5:  # (also when there is none: -inf)
            return False
        return bool(prev == -math.inf or last - prev < 0.5)

    def _set_mode(self, behaviour: str, custom_mode: int, pos_enu, yaw: float | None = None) -> None:
        self.behaviour, self.custom_mode = behaviour, custom_mode
        if behaviour == "hold":
            self.hold_point = np.array(pos_enu, dtype=float)
            if yaw is not None:
                self.hold_yaw = yaw

    def _hold_mode(self) -> int:
        return ap.px4_custom_mode(ap.PX4_AUTO, ap.PX4_AUTO_LOITER) if self.px4 else ap.APM_LOITER

    def _land_mode(self) -> int:
        return ap.px4_custom_mode(ap.PX4_AUTO, ap.PX4_AUTO_LAND) if self.px4 else ap.APM_LAND

    def _start_land(self, pos) -> None:
        self._set_mode("land", self._land_mode(), pos)
        self.land_z = float(pos[2])
        self.hold_point = np.array(pos, dtype=float)

    # ------------------------------------------------------------ mode logic
    def update(self, now: float, pos, vel, yaw: float, on_ground: bool) -> bool:
        """Mode logic and failsafes; returns the armed flag the bank should use."""
        if not self.px4 and not self.armed and not self.settled(now) and now >= self.next_prearm_text:
            self.next_prearm_text = now + PREARM_PERIOD_S
            self.status(3, PREARM_TEXT_APM)
        if self.behaviour == "offboard" and self.failsafe is None:
            last = self.fleet.setpoint_last[self.row]
            if now - last > float(self.params["COM_OF_LOSS_T"]):
                self._offboard_lost(now, pos, vel, yaw)
        elif self.offboard_lost and self.failsafe is not None and self.stream_ok(now):
            # The mode fallback clears with its condition: the stream is back,
            # the vehicle is in offboard again (failsafe.cpp, WhenConditionClears).
            self.failsafe = None
            self.offboard_lost = False
            self.fleet.brake_s[self.row] = np.nan
            self._set_mode("offboard", ap.px4_custom_mode(ap.PX4_OFFBOARD, 0), pos)
            self.status(6, "Offboard signal regained")
        if self.behaviour == "takeoff" or (self.behaviour == "guided" and self.takeoff_alt_enu is not None):
            if pos[2] >= self.takeoff_alt_enu - 0.3:
                if self.behaviour == "takeoff":
                    self._set_mode("hold", self._hold_mode(),
                                   (self.hold_point[0], self.hold_point[1], self.takeoff_alt_enu))
                else:
                    self.hold_point = np.array([self.hold_point[0], self.hold_point[1],
                                                self.takeoff_alt_enu])
                self.takeoff_alt_enu = None
                self.airborne = True
        if not on_ground:
            self.airborne = self.airborne or pos[2] > self.ground_z + 0.5
        if self.armed and on_ground and self.behaviour == "land":
            if self.landed_since is None:
                self.landed_since = now
            delay = float(self.params.get("COM_DISARM_LAND", 2.0))
            if delay >= 0 and now - self.landed_since >= (delay if self.px4 else 1.0):
                self.armed = False
                self.airborne = False
                self.status(6, "Landing detected, disarmed")
        else:
            self.landed_since = None
        return self.armed

    def _offboard_lost(self, now: float, pos, vel, yaw: float) -> None:
        """PX4's offboard loss: COM_OBL_RC_ACT at once. Hold and Land brake
        from the vehicle's horizontal velocity to navigator's braking stop
        point (the deceleration MPC_ACC_HOR reached at MPC_JERK_AUTO); Land
        descends meanwhile; Terminate and Disarm stop the motors."""
        action = int(self.params["COM_OBL_RC_ACT"])
        self.offboard_lost = True
        if action in (6, 7):
            self.failsafe = ("land", now)
            self._set_mode("hold", self._hold_mode(), pos, yaw)
            self.armed = False
            self.status(2, "Failsafe: offboard signal lost, motors off")
            return
        f, r = self.fleet, self.row
        f.brake_s[r] = now
        f.brake_p[r] = np.array(pos, dtype=float)
        f.brake_v[r] = (float(vel[0]), float(vel[1]), 0.0)
        f.brake_a[r], f.brake_j[r] = MPC_ACC_HOR, MPC_JERK_AUTO
        if action == 5:
            self.failsafe = ("hold", now)
            self._set_mode("hold", self._hold_mode(), pos, yaw)
            self.status(2, "Failsafe: offboard signal lost, holding")
        else:
            self.failsafe = ("land", now)
            self._start_land(pos)
            self.status(2, "Failsafe: offboard signal lost, landing")

    def landed_state(self, on_ground: bool) -> int:
        if self.behaviour == "land" and self.armed and not on_ground:
            return ap.LANDED_LANDING
        if self.behaviour == "takeoff" or self.takeoff_alt_enu is not None:
            return ap.LANDED_TAKEOFF
        return ap.LANDED_ON_GROUND if on_ground or not self.armed else ap.LANDED_IN_AIR

    # --------------------------------------------------------------- messages
    def heartbeat(self):
        base = ap.BASE_CUSTOM | (ap.BASE_ARMED if self.armed else 0)
        status = ap.STATE_ACTIVE if self.armed else ap.STATE_STANDBY
        if self.failsafe is not None:
            status = ap.STATE_CRITICAL
        return self.mav.heartbeat_encode(ap.TYPE_QUADROTOR, self.autopilot, base, self.custom_mode,
                                         status, 3)

    def settled(self, now: float) -> bool:
        """The estimator has a position: arming checks can pass."""
        return now >= self.settle_s

    def not_ready_text(self) -> str:
        return PREARM_TEXT_PX4 if self.px4 else PREARM_TEXT_APM

    def sys_status(self, now: float = math.inf):
        """Sensors present, enabled, healthy; the pre-arm check bit and the
        GPS and AHRS health only once the estimator has settled. PX4 sets the
        pre-arm bit in `health` alone (never in present or enabled);
        ArduPilot in all three."""
        health = SENSORS if self.settled(now) else SENSORS & ~(PREARM | GPS | AHRS)
        present = SENSORS & ~PREARM if self.px4 else SENSORS
        return self.mav.sys_status_encode(present, present, health, 100, 16200, 500, 90,
                                          0, 0, 0, 0, 0, 0)

    def autopilot_version(self):
        caps = CAP_PARAM_FLOAT | CAP_SET_POSITION_TARGET_LOCAL_NED | CAP_MAVLINK2 | (
            CAP_PARAM_ENCODE_BYTEWISE if self.px4 else CAP_PARAM_ENCODE_C_CAST)
        version = (1 << 24) | (15 << 16) | (0 << 8) | 255 if self.px4 else (4 << 24) | (5 << 16) | 255
        return self.mav.autopilot_version_encode(caps, version, version, 0, 0, [0] * 8, [0] * 8,
                                                 [0] * 8, 0, 0, 0x10000 + self.sysid)

    def home_position(self):
        lat, lon, alt = self.geo.enu_to_geodetic(self.home_enu)
        x, y, z = enu_to_ned(self.home_enu - self.origin_enu)
        return self.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                             int(round(alt * 1000)), float(x), float(y), float(z),
                                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def position_target(self, time_ms: int):
        t = self.target
        if t is None:
            return None
        local = enu_to_ned(t.position - self.origin_enu) if t.position is not None else np.zeros(3)
        v = enu_to_ned(t.velocity) if t.velocity is not None else np.zeros(3)
        a = enu_to_ned(t.acceleration) if t.acceleration is not None else np.zeros(3)
        yaw = math.pi / 2 - t.yaw if t.yaw is not None else 0.0
        return self.mav.position_target_local_ned_encode(
            time_ms, ap.FRAME_LOCAL_NED, t.type_mask, *map(float, local), *map(float, v),
            *map(float, a), float(yaw), 0.0)

    def param_value(self, name: str, index: int):
        ptype = self.param_spec[name][0]
        value = self.params[name]
        if ptype == PARAM_INT32 and self.px4:  # PX4 encodes integers bytewise
            wire_value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            wire_value = float(value)
        return self.mav.param_value_encode(name.encode(), wire_value, ptype, len(self.params), index)

    def _ack(self, msg, command: int, result: int) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                              msg.get_srcComponent()))

    def _reject(self, reason: str) -> None:
        self._counts["rejected"] += 1
        self.rejected_reasons[reason] = self.rejected_reasons.get(reason, 0) + 1

    def handle(self, msg, now: float, pos, yaw: float, on_ground: bool, harness) -> None:
        """React to one message addressed to this vehicle (or broadcast)."""
        mtype = msg.get_msgId()
        if mtype == 84:
            self._set_position_target(msg, now, pos, yaw)
        elif mtype in (76, 75):  # COMMAND_LONG, COMMAND_INT
            self._command(msg, now, pos, yaw, on_ground, harness)
        elif mtype == 11:  # SET_MODE (legacy)
            self._do_set_mode(msg, msg.base_mode, msg.custom_mode, now, pos, yaw, on_ground,
                              legacy=True)
        elif mtype == 66:  # REQUEST_DATA_STREAM (ArduPilot; PX4 ignores it)
            if not self.px4:
                harness.request_data_stream(self.index, msg.req_stream_id, msg.req_message_rate,
                                            bool(msg.start_stop))
        elif mtype == 20:  # PARAM_REQUEST_READ
            names = list(self.params)
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            if msg.param_index >= 0:
                if msg.param_index < len(names):
                    self.send(self.param_value(names[msg.param_index], msg.param_index))
            elif name in self.params:
                self.send(self.param_value(name, names.index(name)))
        elif mtype == 21:  # PARAM_REQUEST_LIST
            for k, name in enumerate(self.params):
                self.send(self.param_value(name, k))
        elif mtype == 23:  # PARAM_SET
            self._param_set(msg)

    def _param_set(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        if name not in self.params:
            return
        ptype, _, lo, hi = self.param_spec[name]
        value = msg.param_value
        if ptype == PARAM_INT32 and self.px4:
            value = struct.unpack("<i", struct.pack("<f", value))[0]
        elif ptype == PARAM_INT32:
            value = int(round(value)) if math.isfinite(value) else value
        if isinstance(value, float) and not math.isfinite(value) or not lo <= value <= hi:
            self.status(4, f"param {name}: {value} out of range")
        else:
            self.params[name] = int(value) if ptype == PARAM_INT32 else float(value)
            self._params_changed()
        self.send(self.param_value(name, list(self.params).index(name)))

    def _set_position_target(self, msg, now, pos, yaw) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (a pymavlink message or any object
        with its fields): the same checks as check_setpoints, which takes
        many at once (tests/test_sitl_fuzz.py holds the two to the same
        results), in plain floats."""
        frames = (ap.FRAME_LOCAL_NED, ap.FRAME_BODY_NED) if self.px4 else (
            ap.FRAME_LOCAL_NED, ap.FRAME_LOCAL_OFFSET_NED, ap.FRAME_BODY_NED, ap.FRAME_BODY_OFFSET_NED)
        frame, mask = msg.coordinate_frame, msg.type_mask
        if frame not in frames:
            return self._reject("frame")
        if mask & 512:
            return self._reject("force")
        groups = [(mask >> s) & 7 for s in (0, 3, 6)]
        if any(g not in (0, 7) for g in groups):
            return self._reject("partial_mask")
        use_p, use_v, use_a = (g == 0 for g in groups)
        use_yaw = not mask & 1024
        if not (use_p or use_v):
            return self._reject("no_position_or_velocity")
        # Plain floats on this path (it runs for every setpoint of every vehicle).
        p = (msg.x, msg.y, msg.z) if use_p else None
        v = (msg.vx, msg.vy, msg.vz) if use_v else None
        a = (msg.afx, msg.afy, msg.afz) if use_a else None
        isfinite = math.isfinite
        for group in (p, v, a):
            if group is not None and not (isfinite(group[0]) and isfinite(group[1])
                                          and isfinite(group[2])):
                return self._reject("nan")
        if use_yaw and not isfinite(msg.yaw):
            return self._reject("nan")
        if (p is not None and max(abs(p[0]), abs(p[1]), abs(p[2])) > MAX_POSITION_M
                or v is not None and math.hypot(*v) > MAX_SPEED_MS
                or a is not None and math.hypot(*a) > MAX_ACCEL_MS2
                or use_yaw and abs(msg.yaw) > 4 * math.pi):
            return self._reject("range")
        # Into the shared ENU frame: (north, east, down) -> (east, north, up).
        if frame in (ap.FRAME_BODY_NED, ap.FRAME_BODY_OFFSET_NED):
            c, s = math.cos(math.pi / 2 - yaw), math.sin(math.pi / 2 - yaw)  # vehicle yaw in NED

            def rotate(u):
                return None if u is None else (c * u[0] - s * u[1], s * u[0] + c * u[1], u[2])

            p, v, a = rotate(p), rotate(v), rotate(a)
        p_enu = None
        if p is not None:
            base = pos if frame != ap.FRAME_LOCAL_NED else self.origin_enu
            p_enu = np.array((p[1] + base[0], p[0] + base[1], base[2] - p[2]))
        target = Target(p_enu, None if v is None else np.array((v[1], v[0], -v[2])),
                        None if a is None else np.array((a[1], a[0], -a[2])),
                        (math.pi / 2 - msg.yaw) if use_yaw else None, now, frame, mask,
                        np.array(pos, dtype=float))
        self.target = target
        self._took_setpoint(now)
        if self.behaviour == "offboard" and target.yaw is not None:
            self.hold_yaw = target.yaw

    def _command(self, msg, now, pos, yaw, on_ground, harness) -> None:
        self._counts["commands"] += 1
        cmd = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_msgId() == 76:
            p += [msg.param5, msg.param6, msg.param7]
        else:
            p += [msg.x / 1e7 if msg.x else math.nan, msg.y / 1e7 if msg.y else math.nan, msg.z]
        if cmd == ap.CMD_ARM_DISARM:
            self._ack(msg, cmd, self._arm(p[0], p[1], now, pos, on_ground))
        elif cmd == ap.CMD_DO_SET_MODE:
            if self.px4:
                custom = ap.px4_custom_mode(int(p[1]) if math.isfinite(p[1]) else 0,
                                            int(p[2]) if math.isfinite(p[2]) else 0)
            else:
                custom = int(p[1]) if math.isfinite(p[1]) else -1
            self._ack(msg, cmd, self._do_set_mode(msg, p[0], custom, now, pos, yaw, on_ground))
        elif cmd == ap.CMD_NAV_TAKEOFF:
            self._ack(msg, cmd, self._takeoff(p[6], pos, yaw, on_ground))
        elif cmd == ap.CMD_NAV_LAND:
            if not self.armed:
                self._ack(msg, cmd, ap.DENIED)
            else:
                self.failsafe = None
                self._start_land(pos)
                self._ack(msg, cmd, ap.ACCEPTED)
        elif cmd == ap.CMD_SET_MESSAGE_INTERVAL:
            ok = harness.set_interval(self.index, int(p[0]), p[1])
            self._ack(msg, cmd, ap.ACCEPTED if ok else ap.UNSUPPORTED)
        elif cmd == ap.CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            ok = harness.can_send(mid)
            self._ack(msg, cmd, ap.ACCEPTED if ok else ap.UNSUPPORTED)  # the ACK first, as PX4
            if ok:
                harness.send_requested(self.index, mid)
        elif cmd == ap.CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, cmd, ap.ACCEPTED)
            self.send(self.autopilot_version())
        elif cmd == ap.CMD_GET_HOME_POSITION:
            self._ack(msg, cmd, ap.ACCEPTED)
            self.send(self.home_position())
        else:
            self._counts["unsupported"] += 1
            self._ack(msg, cmd, ap.UNSUPPORTED)

    def _arm(self, arm: float, force: float, now, pos, on_ground) -> int:
        if arm == 1.0:
            if self.armed:
                return ap.ACCEPTED
            if not self.settled(now) and int(force) != ap.FORCE_DISARM_MAGIC:
                # PX4: "Arming denied: ..." and TEMPORARILY_REJECTED; ArduPilot: the
                # failing check prefixed "Arm: " and FAILED.
                if self.px4:
                    self.status(4, PREARM_TEXT_PX4)
                    self.status(4, "Arming denied: Resolve system health failures first")
                    return ap.TEMPORARILY_REJECTED
                self.status(3, "Arm: " + PREARM_TEXT_APM.removeprefix("PreArm: "))
                return ap.FAILED
            if self.behaviour == "land":
                self.status(4, "Arming denied: landing")
                return ap.DENIED
            if self.behaviour == "offboard" and not self.stream_ok(now):
                self.status(4, "Arming denied: no offboard setpoints")
                return ap.DENIED
            if not self.px4 and self.custom_mode not in (ap.APM_GUIDED, ap.APM_STABILIZE,
                                                         ap.APM_LOITER):
                return ap.DENIED
            self.armed = True
            self.failsafe = None
            if self.behaviour == "hold":
                self.hold_point = np.array([pos[0], pos[1], pos[2]])
            self.status(6, "Armed by external command")
            return ap.ACCEPTED
        if arm == 0.0:
            if not self.armed:
                return ap.ACCEPTED
            if not on_ground and int(force) != ap.FORCE_DISARM_MAGIC:
                self.status(4, "Disarming denied: not landed")
                return ap.DENIED
            self.armed = False
            self.airborne = False
            self.status(6, "Disarmed by external command")
            return ap.ACCEPTED
        return ap.DENIED

    def _do_set_mode(self, msg, base_mode, custom: int, now, pos, yaw, on_ground, legacy=False):
        if not (int(base_mode) & ap.BASE_CUSTOM):
            return ap.DENIED
        if self.px4:
            main, sub = ap.px4_main_sub(custom)
            if main == ap.PX4_OFFBOARD:
                if not self.stream_ok(now):
                    self.status(4, "Switching to Offboard denied: no setpoints")
                    return ap.DENIED
                self.failsafe = None
                self._set_mode("offboard", custom, pos)
            elif main == ap.PX4_AUTO and sub == ap.PX4_AUTO_LOITER or main in (
                    ap.PX4_POSCTL, ap.PX4_ALTCTL, ap.PX4_MANUAL, ap.PX4_STABILIZED):
                self.failsafe = None
                self._set_mode("hold", custom, pos, yaw)
            elif main == ap.PX4_AUTO and sub == ap.PX4_AUTO_LAND:
                if not self.armed:
                    self._set_mode("hold", self._hold_mode(), pos, yaw)
                    return ap.DENIED
                self.failsafe = None
                self._start_land(pos)
            elif main == ap.PX4_AUTO and sub == ap.PX4_AUTO_TAKEOFF:
                return self._takeoff(math.nan, pos, yaw, on_ground)
            else:
                return ap.UNSUPPORTED
            return ap.ACCEPTED
        if custom == ap.APM_GUIDED:
            self.failsafe = None
            self._set_mode("guided", custom, pos)
            self.hold_point = np.array(pos, dtype=float)
            self.target = None
        elif custom in (ap.APM_LOITER, ap.APM_STABILIZE):
            self._set_mode("hold", custom, pos, yaw)
        elif custom == ap.APM_LAND:
            self._start_land(pos)
        else:
            return ap.UNSUPPORTED
        return ap.ACCEPTED

    def _takeoff(self, alt_amsl: float, pos, yaw, on_ground) -> int:
        if not self.armed:
            self.status(4, "Takeoff denied: disarmed")
            return ap.DENIED
        if self.takeoff_alt_enu is not None:
            return ap.FAILED  # a second takeoff during a takeoff, as ArduPilot
        if self.px4:
            if math.isfinite(alt_amsl):
                alt = alt_amsl - self.geo.alt_m
            else:
                alt = self.home_enu[2] + float(self.params["MIS_TAKEOFF_ALT"])
            self._set_mode("takeoff", ap.px4_custom_mode(ap.PX4_AUTO, ap.PX4_AUTO_TAKEOFF), pos)
            self.hold_point = np.array(pos, dtype=float)
        else:
            if self.custom_mode != ap.APM_GUIDED or self.airborne:
                return ap.FAILED
            # ArduPilot: param7 is the altitude above home.
            alt = self.home_enu[2] + (alt_amsl if math.isfinite(alt_amsl) else 2.5)
            self.hold_point = np.array(pos, dtype=float)
        self.takeoff_alt_enu = float(alt)
        self.hold_yaw = yaw
        return ap.ACCEPTED
