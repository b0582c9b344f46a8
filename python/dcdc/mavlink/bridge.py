"""Fly a mission on PX4 or ArduPilot vehicles over MAVLink.

The :class:`Bridge` takes a link object (see :mod:`dcdc.mavlink.link`) and a
plan or a mission (dcdc.mission); nothing blocks in the constructor.
:meth:`Bridge.fly` waits for every vehicle's heartbeat, reads the homes,
converts the plan's shared ENU frame into each vehicle's LOCAL_NED, and
flies the whole mission (docs/mavlink.md, "Flying a mission"): from a plan,
one built and certified from the vehicles' own HOME_POSITIONs before they
arm; from a mission file, that mission, built again from the real homes
when they are not where it has them. It arms, takes off (streaming
setpoints before OFFBOARD on PX4, NAV_TAKEOFF in GUIDED on ArduPilot),
flies the transits, the plan and the way back with position, velocity and
acceleration feed-forward, and lands every vehicle vertically on its spot.
Throughout it watches every link, every tracking error against delta and
the operator (dcdc.mavlink.assurance); on a breach it flies the certified
stop and lands as certified. It returns the flight summary.
"""

from __future__ import annotations

import math
import sys
import time
import zipfile
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import px4 as ap
from . import tracking
from .assurance import Breach, Monitor
from .clock import MissionClock
from .frames import GeoReference, LocalFrame, enu_to_ned, ned_to_enu, yaw_enu_to_ned
from .progress import Progress, move_duration
from .wire import last_of_each, mavlink2, payload_dtype

#: The bridge's phases: the mission's own while it runs (dcdc.mission.PHASES),
#: "stop" for a certified stop and what follows it, "land" once the
#: vehicles were told to land.
PHASES = ["wait", "ground", "takeoff", "transit-in", "lead-in", "plan", "lead-out", "transit-out",
          "stop", "land", "done"]
AIRBORNE = ("transit-in", "lead-in", "plan", "lead-out", "transit-out", "stop")
BREACH_POLICIES = ("stop", "land", "continue")
TAKEOFF_TOLERANCE_M = 0.5  # below its take-off height by at most this: the take-off is done
#: ... and horizontally within this fraction of delta of its take-off point, at most
#: TAKEOFF_TOLERANCE_M (a vehicle that drifted in the climb would carry the offset into the
#: transit and the lead-in, which the monitor watches; a real PX4 SIH hovers 0.1-0.65 m off),
#: waiting for that at most TAKEOFF_SETTLE_S once every height is reached (then the mission
#: goes on, and the monitor judges)
TAKEOFF_SETTLE_XY = 0.5
TAKEOFF_SETTLE_S = 10.0

#: The streams the bridge reads, at the rate it asks each vehicle for (Hz):
#: LOCAL_POSITION_NED, SYS_STATUS (the pre-arm check bit), EXTENDED_SYS_STATE.
STREAMS_WANTED = {32: 30.0, 1: 2.0, 245: 1.0}
#: For an autopilot that refuses SET_MESSAGE_INTERVAL: the REQUEST_DATA_STREAM
#: group (MAV_DATA_STREAM POSITION, EXTENDED_STATUS) carrying each of them.
DATA_STREAM_OF = {32: 6, 1: 2, 245: 2}
STREAM_NAMES = {32: "LOCAL_POSITION_NED", 1: "SYS_STATUS", 245: "EXTENDED_SYS_STATE"}
SYS_STATUS_PREARM = 0x10000000
#: In lockstep a tick's setpoints leave before it is logged when there are at
#: least this many (the simulator checks them meanwhile; for a few, the
#: wake-up costs more than it saves).
EARLY_FLUSH_FROM = 256
_SETPOINT = mavlink2.MAVLink_set_position_target_local_ned_message
_SETPOINT_DTYPE = payload_dtype(_SETPOINT)


class BridgeError(RuntimeError):
    """The flight cannot go on: names the vehicle(s) and what happened."""


class Aborted(Exception):
    pass


@dataclass
class BridgeOptions:
    """Defaults as ``dcdc-mavlink``."""
    rate_hz: float = 50.0              # setpoint rate per vehicle
    connect_timeout_s: float = 15.0    # for every heartbeat and home
    link_timeout_s: float = 0.5        # silence after which a vehicle is lost (a breach)
    on_breach: str = "stop"            # stop (then land after hold_s) | land | continue
    command_timeout_s: float = 0.5     # wait per attempt for a COMMAND_ACK
    command_retries: int = 10          # attempts after the first
    stream_before_offboard_s: float = 1.5  # setpoints before OFFBOARD (>= 1 s)
    climb_speed_ms: float = 2.0        # take-off climb of a mission built here (peak speed)
    hold_s: float = 2.0                # after a certified stop, before landing (on_breach stop)
    land_timeout_s: float = 90.0       # until every vehicle reports disarmed
    home_tolerance_m: float = 0.5      # a mission's home farther than this from the real one: re-plan
    landing: str = "homes"             # a mission built here lands on: homes | grid:S | a pads CSV
    landing_assignment: str = "by-id"  # ... which spot each lands on: by-id | squares | bottleneck
    origin: GeoReference | None = None  # geodetic point of the plan's ENU origin; None: fit to homes
    yaw_enu: float = 0.0               # heading held by every vehicle (rad, from east)
    live_period_s: float = 2.0         # live view period on stderr (0: off)
    skip_s: float = 5.0                # tracking error counts after this much of the plan
    lead_accel_ms2: float = 2.0        # lead-in/out: reach the plan's start velocity at this rate
    lockstep: bool = False             # the vehicles' simulator waits for our TIMESYNC answers
    stream_timeout_s: float = 15.0     # for every vehicle's SYS_STATUS stream to arrive
    arm_timeout_s: float = 120.0       # for every vehicle to pass its pre-arm checks and stream its position

    def check(self) -> str | None:
        if not 1 <= self.rate_hz <= 200:
            return f"rate must be in [1, 200] Hz, got {self.rate_hz:g}"
        if self.on_breach not in BREACH_POLICIES:
            return f"on_breach must be stop, land or continue, got {self.on_breach!r}"
        if not self.link_timeout_s > 0:
            return f"link timeout must be positive, got {self.link_timeout_s!r}"
        if not self.hold_s >= 0:
            return f"hold must be >= 0 s, got {self.hold_s!r}"
        if self.stream_before_offboard_s < 1.0:
            return "setpoints must stream at least 1 s before OFFBOARD"
        if not self.climb_speed_ms > 0:
            return "climb speed must be positive"
        if not self.lead_accel_ms2 > 0:
            return "lead-in acceleration must be positive"
        if self.command_retries < 0:
            return "command retries must be >= 0"
        if not self.stream_timeout_s > 0 or not self.arm_timeout_s > 0:
            return "stream and arm timeouts must be positive"
        if self.lockstep and self.rate_hz > 100:
            return (f"rate {self.rate_hz:g} Hz: in lockstep the bridge ticks at most once per "
                    f"simulator round (10 ms), so at most 100 Hz")
        return None

    def mission_options(self):
        """The MissionOptions of a mission built here from the vehicles'
        homes (not from a mission file, whose own options are kept)."""
        from ..mission import MissionOptions

        return MissionOptions(climb_speed_ms=self.climb_speed_ms, lead_accel_ms2=self.lead_accel_ms2,
                              landing_assignment=self.landing_assignment)


class _Vehicle:
    def __init__(self, agent: int, key, index: int):
        self.agent, self.key, self.index = agent, key, index
        self.autopilot = None
        self.custom_mode = 0
        self.armed = False
        self.last_heartbeat = -math.inf
        self.home = None           # (lat, lon, alt, x, y, z)
        self.frame: LocalFrame | None = None
        self.landed_state = 0
        self.lost = False
        # Setpoints go to this vehicle: PX4 from the ground (OFFBOARD needs the
        # stream first), ArduPilot once its take-off is done (a GUIDED target
        # during NAV_TAKEOFF ends the take-off at that target).
        self.streaming = False
        self.acks: dict[int, int] = {}
        self.texts: list[str] = []
        self.text_chunks: dict[int, dict[int, str]] = {}  # STATUSTEXT id -> chunk_seq -> text
        self.sensors = None        # SYS_STATUS (present, enabled, healthy) bits
        self.streams: set[int] = set()  # stream message ids received

    def ready_to_arm(self) -> bool:
        """Its pre-arm checks pass (SYS_STATUS' pre-arm bit), or it does not
        report them (then arming itself is the check). PX4 reports the bit in
        `health` only, never in `present` or `enabled` (its SYS_STATUS stream
        sets it while it could arm in its current mode), so for PX4 the health
        bit alone decides."""
        if self.sensors is None:
            return False
        present, _, healthy = self.sensors
        if self.autopilot == ap.AUTOPILOT_PX4:
            return bool(healthy & SYS_STATUS_PREARM)
        return not present & SYS_STATUS_PREARM or bool(healthy & SYS_STATUS_PREARM)

    def not_ready(self) -> str | None:
        """Why it cannot arm yet (None: it can): no SYS_STATUS; its pre-arm
        checks failing, in its last STATUSTEXT (ArduPilot's PreArm reasons,
        PX4's Preflight Fail) or SYS_STATUS' word when it sent none; or no
        position stream yet (an estimator without an origin sends none)."""
        if self.sensors is None:
            return "no SYS_STATUS"
        if not self.ready_to_arm():
            return f"'{self.texts[-1]}'" if self.texts else "'SYS_STATUS: pre-arm check not passed'"
        if 32 not in self.streams:
            return "no LOCAL_POSITION_NED yet"
        return None

    @property
    def px4(self) -> bool:
        return self.autopilot != ap.AUTOPILOT_ARDUPILOT

    def mode(self) -> str:
        return ap.mode_name(self.autopilot or ap.AUTOPILOT_PX4, self.custom_mode)


class _Samples:
    """Every vehicle's LOCAL_POSITION_NED samples in the ENU frame, in the
    order they came, as rows (t_rx mission s, t_vehicle s, x, y, z ENU m):
    each vehicle's latest and their count at hand (``latest`` (N, 5), NaN
    before the first; ``count`` (N,)), one vehicle's all on demand."""

    def __init__(self, n: int):
        self.latest = np.full((n, 5), np.nan)
        self.count = np.zeros(n, dtype=np.int64)
        self._index: list[np.ndarray] = []
        self._rows: list[np.ndarray] = []
        self._by_vehicle: list[np.ndarray] | None = None

    def add(self, index: np.ndarray, t_rx: float, t_vehicle: np.ndarray, enu: np.ndarray) -> None:
        """Samples of vehicles index (M,) that arrived at t_rx, stamped t_vehicle (M,), at enu (M, 3)."""
        rows = np.empty((len(index), 5))
        rows[:, 0], rows[:, 1], rows[:, 2:] = t_rx, t_vehicle, enu
        self._index.append(index)
        self._rows.append(rows)
        self._by_vehicle = None
        if len(index) < 8:  # (a few: in turn, cheaper than sorting them)
            for r, i in enumerate(index.tolist()):
                self.latest[i] = rows[r]
                self.count[i] += 1
            return
        u, last = last_of_each(index)
        self.latest[u] = rows[last]
        self.count += np.bincount(index, minlength=len(self.count))

    def of(self, i: int) -> np.ndarray:
        """(S, 5) vehicle i's samples, in the order they came."""
        if self._by_vehicle is None:
            index = np.concatenate(self._index) if self._index else np.zeros(0, dtype=np.int64)
            rows = np.concatenate(self._rows) if self._rows else np.zeros((0, 5))
            order = np.argsort(index, kind="stable")
            self._by_vehicle = np.split(rows[order], np.cumsum(self.count)[:-1])
        return self._by_vehicle[i]

    @property
    def total(self) -> int:
        return int(self.count.sum())


def _smoothstep(s):
    """Quintic 0 -> 1 with zero velocity and acceleration at both ends, and its
    first two derivatives (in s)."""
    s = np.clip(s, 0.0, 1.0)
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3)


class Bridge:
    def __init__(self, link, plan, options: BridgeOptions | None = None, log=None,
                 vehicles: int | None = None):
        """`plan`: a Plan (the mission is built from the vehicles' homes when
        they are known) or a Mission (dcdc.mission) to fly."""
        self.link = link
        self.given_mission = plan if hasattr(plan, "legs") else None
        self.plan = plan.plan if self.given_mission is not None else plan
        plan = self.plan
        self.options = options or BridgeOptions()
        problem = self.options.check()
        if problem:
            raise ValueError(problem)
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.ids = list(plan.agent_ids)[: vehicles or len(plan.agent_ids)]
        self.n = len(self.ids)
        self.abort_reason = None
        self.phase = "wait"
        self.setpoints_sent = 0
        self.retries = 0
        self.lost_events: list[tuple[int, float]] = []
        self.mission = None          # what is flown (dcdc.mission.Mission), once the homes are known
        self.mission_record: dict = {}
        self.progress: Progress | None = None  # the mission's clock (progress.py)
        self.monitor = Monitor(self.n, plan.scenario.delta_m, self.options.link_timeout_s,
                               period_s=1.0 / self.options.rate_hz)
        self.assured = False         # the monitor acts (from the end of the take-off to the landing)
        self.contingency: dict | None = None
        self.land_now = False

    # ------------------------------------------------------------ plumbing
    def request_abort(self, reason: str = "interrupted") -> None:
        """Safe from a signal handler: the flight holds, lands and returns."""
        self.abort_reason = reason

    def _now(self) -> float:
        """Mission seconds: the vehicles' clock (dcdc.mavlink.clock)."""
        return self.clock.now()

    def _handle(self, key, msg, now: float, wall: float | None = None) -> None:
        v = self.by_key.get(key)
        if v is None:
            return
        if msg.get_srcComponent() != 1:
            return
        mid = msg.get_msgId()
        self.last_heard[v.index] = now
        v.streams.add(mid)
        if mid == 0:
            if msg.type == ap.TYPE_GCS:
                return
            v.last_heartbeat = now
            v.autopilot, v.custom_mode = msg.autopilot, msg.custom_mode
            v.armed = bool(msg.base_mode & ap.BASE_ARMED)
        elif mid == 111:
            if msg.tc1 == 0:  # a request: answered after what arrived with it is handled
                self.timesync_requests.append((key, msg.ts1))
                if msg.ts1 > self.last_round_ts:
                    self.last_round_ts = msg.ts1
                    self.round_ended = True
        elif mid == 242:
            v.home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0,
                      msg.x, msg.y, msg.z)
        elif mid == 77:
            if msg.command not in v.acks:
                v.acks[msg.command] = msg.result
        elif mid == 245:
            v.landed_state = msg.landed_state
        elif mid == 1:
            v.sensors = (msg.onboard_control_sensors_present, msg.onboard_control_sensors_enabled,
                         msg.onboard_control_sensors_health)
        elif mid == 253:
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = text.split("\0", 1)[0]
            if getattr(msg, "id", 0):  # a text longer than 50 characters, in chunks (PX4)
                chunks = v.text_chunks.setdefault(msg.id, {})
                chunks[msg.chunk_seq] = text
                if len(text) == 50:
                    return  # more to come
                text = "".join(chunks[k] for k in sorted(chunks))
                del v.text_chunks[msg.id]
                if len(v.text_chunks) > 8:  # chunks whose end was lost
                    v.text_chunks.pop(next(iter(v.text_chunks)))
            v.texts.append(text.rstrip())

    def _positions(self, index, time_boot_ms, x, y, z, now: float, wall: float | None) -> None:
        """LOCAL_POSITION_NED of vehicles index (M,), in the order they came
        (fields (M,) each): heard, their clocks observed, and each a sample
        in the plan's ENU frame once the vehicle's frame is known."""
        self.last_heard[index] = now
        first = ~self.has_position[index]
        if first.any():
            for i in index[first].tolist():
                self.vehicles[i].streams.add(32)
            self.has_position[index] = True
        t_vehicle = np.asarray(time_boot_ms) / 1000.0
        self.clock.observe_many(index, t_vehicle, now, wall)
        framed = self.has_frame[index]
        if not framed.all():
            if not framed.any():
                return
            index, t_vehicle, x, y, z = (np.asarray(a)[framed] for a in (index, t_vehicle, x, y, z))
        # frame.position_to_shared: (north, east, down) -> (east, north, up)
        o = self.origins[index]
        enu = np.empty((len(index), 3))
        enu[:, 0], enu[:, 1], enu[:, 2] = y + o[:, 0], x + o[:, 1], o[:, 2] - z
        self.samples.add(index, now, t_vehicle, enu)

    def _pump(self, duration_s: float = 0.0, until=None, stream: bool = True) -> bool:
        """Process the link for duration_s (or until `until()` is true),
        streaming setpoints at the rate. Returns whether `until` held."""
        end = self._now() + duration_s
        while True:
            now = self._now()
            if self.abort_reason is not None and not self.assured and \
                    self.phase not in ("land", "done", "abort"):
                raise Aborted(self.abort_reason)
            if until is not None and until():
                return True
            if now >= end:
                return until is None
            self._read(min(end - now, max(0.0, self.next_tick - now)))
            now = self._now()
            if now >= self.next_tick - 1e-9:
                # Ticks keep a fixed cadence (a late one restarts it at now). In
                # lockstep a tick's setpoints are for its scheduled time, which the
                # simulator waits at; running free they are for now, when they
                # leave: a vehicle applies a setpoint when it arrives.
                scheduled = self.next_tick if now - self.next_tick < self.period else now
                self.next_tick = scheduled + self.period
                self._tick(scheduled if self.options.lockstep else now, stream)

    def _read(self, wait: float) -> None:
        """Handle what arrives within `wait` s. In lockstep, once the
        simulator's clock is seen, a round is read whole — up to its TIMESYNC
        request, which the simulator sends after the round's telemetry, and
        what came with it — and only then does the clock move to the round's
        end: nothing is decided mid-round, so a flight does not depend on how
        the datagrams were batched. The round's TIMESYNC is answered here,
        when the bridge is about to wait, after everything it decided since."""
        if self.timesync_requests:
            self._answer_timesync()
        if not self.options.lockstep:  # the wait is mission seconds: wall = mission / rate
            self._handle_all(self.link.poll(wait / max(self.clock.rate, 1e-3)))
            return
        self.round_ended = False
        self._handle_all(self.link.poll(wait))
        while self.clock.attached and not self.round_ended and not self.clock.stalled:
            self._handle_all(self.link.poll(0.05))  # (a resent request does not end a round)
        if self.round_ended:
            self._handle_all(self.link.poll(0.0))
            if self.clock.mark(self.last_round_ts / 1e9):  # ticks on the vehicles' grid from now on
                self.next_tick = round(self._now() / self.period) * self.period
                self.attached_at = self._now()

    def _handle_all(self, received) -> None:
        """What one poll returned, all stamped with the time the poll ended
        (its messages arrived by then)."""
        if received:
            now, wall = self._now(), self.clock.wall()
            one = []  # LOCAL_POSITION_NED one message at a time: (index, time_boot_ms, x, y, z)
            for key, msg in received:
                if key is None:  # many vehicles' at once (link.py)
                    f = msg.fields
                    self._positions(msg.index, f["time_boot_ms"], f["x"], f["y"], f["z"], now, wall)
                elif msg.get_msgId() == 32:
                    v = self.by_key.get(key)
                    if v is not None and msg.get_srcComponent() == 1:
                        one.append((v.index, msg.time_boot_ms, msg.x, msg.y, msg.z))
                else:
                    self._handle(key, msg, now, wall)
            if one:
                index, time_boot_ms, x, y, z = (np.array(c) for c in zip(*one))
                self._positions(index, time_boot_ms, x, y, z, now, wall)

    def _answer_timesync(self) -> None:
        """TIMESYNC answers (tc1 = our clock, ns; ts1 echoed), each alone in
        its datagram after everything sent before it."""
        self.link.flush()
        tc1 = int(self._now() * 1e9)
        for key, ts1 in self.timesync_requests:
            self.link.send(key, self.link.mav.timesync_encode(tc1, ts1))
            self.link.flush()
        self.timesync_requests.clear()

    def _tick(self, now: float, stream: bool) -> None:
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + 1.0
            hb = self.link.mav.heartbeat_encode(ap.TYPE_GCS, 8, 0, 0, ap.STATE_ACTIVE, 3)
            for v in self.vehicles:
                self.link.send(v.key, hb)
        newly_lost = self._check_lost(now)
        if self.assured:
            self._assure(now, newly_lost)
        if stream and self.desired_fn is not None and self.phase not in ("land", "done", "wait"):
            p, vel, acc = self.desired_fn(now)
            sent = self._stream(p, vel, acc, now)
            self.monitor.sent(now, p)
            if self.contingency is not None and self.contingency.get("first_setpoint_s") is None:
                self.contingency["first_setpoint_s"] = now
                for b in self.monitor.breaches:
                    if b is self.contingency["breach"]:
                        b.reaction_s = now
            if self.options.lockstep and sent >= EARLY_FLUSH_FROM:
                self.link.flush()  # (the simulator checks them while this tick is logged)
            self.log_t.append(now)
            self.log_wall.append(time.monotonic())
            self.log_desired.append(p.copy())
            self.log_actual.append(self._latest_actual())
            self.log_fresh.append(now - self.samples.latest[:, 0] <= self.options.link_timeout_s)
            self.log_phase.append(PHASES.index(self.phase) if self.phase in PHASES else -1)
        if self.options.live_period_s and now >= self.next_live:
            self.next_live = now + self.options.live_period_s
            self._live(now)

    def _latest_actual(self) -> np.ndarray:
        return self.samples.latest[:, 2:].copy()

    def _stream(self, p, vel, acc, now) -> int:
        """Every streaming vehicle's setpoint; returns how many were queued."""
        ms = int(now * 1000) & 0xFFFFFFFF
        yaw = float(yaw_enu_to_ned(self.options.yaw_enu))
        to, idx, origins, sysids, keys = self._recipients()
        if not to:
            return 0
        send_payloads = getattr(self.link, "send_payloads", None)
        if send_payloads is None:  # a link without it: one message at a time
            for v in to:
                lp = v.frame.position_to_local(p[v.index])
                lv, la = enu_to_ned(vel[v.index]), enu_to_ned(acc[v.index])
                msg = self.link.mav.set_position_target_local_ned_encode(
                    ms, v.key[1], 1, ap.FRAME_LOCAL_NED, ap.MASK_POS_VEL_ACC_YAW, *map(float, lp),
                    *map(float, lv), *map(float, la), yaw, 0.0)
                self.link.send(v.key, msg)
            self.setpoints_sent += len(to)
            return len(to)
        # Every vehicle's setpoint at once: the same fields as the messages above.
        rows = np.zeros(len(to), _SETPOINT_DTYPE)
        rows["time_boot_ms"] = ms
        rows["target_system"] = sysids
        rows["target_component"] = 1
        rows["coordinate_frame"] = ap.FRAME_LOCAL_NED
        rows["type_mask"] = ap.MASK_POS_VEL_ACC_YAW
        rows["x"], rows["y"], rows["z"] = enu_to_ned(p[idx] - origins).T
        rows["vx"], rows["vy"], rows["vz"] = enu_to_ned(vel[idx]).T
        rows["afx"], rows["afy"], rows["afz"] = enu_to_ned(acc[idx]).T
        rows["yaw"] = yaw
        send_payloads(keys, _SETPOINT, rows.view(np.uint8).reshape(len(to), -1))
        self.setpoints_sent += len(to)
        return len(to)

    def _recipients(self):
        """The vehicles that get setpoints (not lost, their frame known,
        streaming) and, for all of them, their index, LOCAL_NED origin, system
        id and link key: worked out again only when one of those changes."""
        version = (len(self.lost_events), self._streaming, int(self.has_frame.sum()))
        if self._to is None or self._to[0] != version:
            to = [v for v in self.vehicles if not v.lost and v.frame is not None and v.streaming]
            idx = np.array([v.index for v in to], dtype=np.int64)
            self._to = (version, to, idx, self.origins[idx], [v.key[1] for v in to],
                        [v.key for v in to])
        return self._to[1:]

    def _start_streaming(self, vehicles) -> None:
        for v in vehicles:
            v.streaming = True
        self._streaming += 1

    def _check_lost(self, now: float) -> list:
        """Mark the vehicles silent for more than link_timeout_s as lost;
        returns those newly lost. Before the mission runs (on the ground, in
        the take-off) a loss lands every vehicle (Aborted)."""
        if self.phase in ("wait",):
            return []
        newly = []
        for i in np.flatnonzero(now - self.last_heard > self.options.link_timeout_s).tolist():
            v = self.vehicles[i]
            if not v.lost:
                v.lost = True
                self.is_lost[i] = True
                newly.append(v)
                self.lost_events.append((v.agent, now))
                self.log(f"dcdc-mavlink: LOST agent {v.agent} ({self.link.describe(v.key)}): "
                         f"nothing heard for {now - self.last_heard[i]:.2f} s; "
                         f"policy {self.options.on_breach}")
                if not self.assured and self.options.on_breach != "continue" and \
                        self.phase in ("ground", "takeoff"):
                    self.abort_reason = f"agent {v.agent} lost"
        return newly

    def _live(self, now: float) -> None:
        modes: dict[str, int] = {}
        for v in self.vehicles:
            label = ("LOST " if v.lost else "") + v.mode() + (" armed" if v.armed else "")
            modes[label] = modes.get(label, 0) + 1
        actual = self._latest_actual()
        line = f"[{now:6.1f} s] {self.phase:<6} " + ", ".join(f"{k} x{c}" for k, c in sorted(modes.items()))
        if self.phase_detail:
            line += f" | {self.phase_detail}"
            if self.phase_detail == "waiting for pre-arm checks":
                reasons: dict[str, list[int]] = {}
                for v in self.vehicles:
                    why = None if v.lost else v.not_ready()
                    if why is not None:
                        reasons.setdefault(why, []).append(v.agent)
                line += ": " + "; ".join(f"agents {_ids(a)} {why}" for why, a in reasons.items())
            elif self.phase_detail == "waiting for streams":
                line += ": agents " + _ids([v.agent for v in self.vehicles if 1 not in v.streams])
        if self.phase == "plan":
            err = self._current_tracking_error()
            line += (f" | tracking err {err:.3f} m (delta {self.plan.scenario.delta_m:g})"
                     if err is not None else f" | tracking err - (first {self.options.skip_s:g} s)")
        if self.phase in ("takeoff",) + AIRBORNE:
            fresh = np.all(np.isfinite(actual), axis=1) & \
                (now - self.samples.latest[:, 0] <= self.options.link_timeout_s)
            dmin = _min_chebyshev(actual[fresh])[0]
            line += f" | min dist {dmin:.2f} m (2 eps {2 * self.plan.scenario.epsilon_m:g})"
        lost = sum(v.lost for v in self.vehicles)
        line += f" | link {self.n - lost}/{self.n} ok"
        self.log(line)

    def _current_tracking_error(self) -> float | None:
        """The summary's tracking error (docs/mavlink.md) on each vehicle's
        latest sample: its stamp on the mission clock, against the plan's
        desired position at that time; None before the plan's first skip_s."""
        t_plan0 = self.phase_times.get("plan")
        if t_plan0 is None:
            return None
        lo, hi = tracking.window(self.plan, t_plan0, np.inf, self.options.skip_s)
        worst = None
        for v in self.vehicles:
            if self.samples.count[v.index] and not v.lost:
                t_rx, t_vehicle, x, y, z = self.samples.latest[v.index].tolist()
                sample = np.array([[self.clock.map_live(v.index, t_rx, t_vehicle), x, y, z]])
                _, e = tracking.sample_errors(sample, v.index, t_plan0, self.plan.t0,
                                              *self._desired_grid(), lo, hi)
                if len(e):
                    worst = max(worst or 0.0, float(e.max()))
        return worst

    def _desired_grid(self):
        """(plan times, desired positions) the tracking error interpolates
        (dcdc.mavlink.tracking), built once per flight."""
        if self._grid is None:
            self._grid = tracking.desired_grid(self.plan, self.n)
        return self._grid

    def _command_all(self, cmd: int, params, what: str, vehicles=None, accept=(ap.ACCEPTED,),
                     required: bool = True, retries: int | None = None) -> dict:
        """Send COMMAND_LONG to every vehicle (params: a list or a function of
        the vehicle) until each ACKs, retrying a bounded number of times.
        Returns each agent's last result (absent: no ACK)."""
        # (an empty list is no vehicle, not every vehicle: after a landing in which
        # every vehicle disarmed itself, 'disarm those still armed' disarms none)
        pending = [v for v in (self.vehicles if vehicles is None else vehicles) if not v.lost]
        results = {}
        retries = self.options.command_retries if retries is None else retries
        for attempt in range(retries + 1):
            if not pending:
                break
            if attempt:
                self.retries += len(pending)
            for v in pending:
                v.acks.pop(cmd, None)
                p = params(v) if callable(params) else params
                p = list(p) + [0.0] * (7 - len(p))
                self.link.send(v.key, self.link.mav.command_long_encode(
                    v.key[1], 1, cmd, min(attempt, 255), *map(float, p)))
            self._pump(self.options.command_timeout_s,
                       until=lambda: all(cmd in v.acks for v in pending))
            still = []
            for v in pending:
                result = v.acks.get(cmd)
                if result in accept:
                    results[v.agent] = result
                else:
                    still.append(v)
                    if result is not None:
                        results[v.agent] = result
            pending = still
        if pending and required:
            worst = ", ".join(
                f"agent {v.agent} ({self.link.describe(v.key)}): "
                + (f"result {v.acks[cmd]}" if cmd in v.acks else "no ACK")
                + (f", last message '{v.texts[-1]}'" if v.texts else "") for v in pending[:5])
            raise BridgeError(f"{what} failed after {retries + 1} attempts: {worst}")
        return results

    # ------------------------------------------------------------ the flight
    def fly(self) -> dict:
        o = self.options
        self.clock = MissionClock(lockstep=o.lockstep, grid_s=1.0 / o.rate_hz)
        self.wall_start = time.monotonic()
        self.timesync_requests: list = []
        self.last_round_ts = -1       # lockstep: the newest simulator round's TIMESYNC (ns)
        self.round_ended = False
        self._grid = None  # (plan times, desired positions) for the tracking error
        self.phase_detail = ""
        self.stream_refusals: dict = {}
        self._refused: dict = {}
        self.period = 1.0 / o.rate_hz
        self.next_tick = 0.0
        self.next_heartbeat = 0.0
        self.next_live = o.live_period_s
        self.desired_fn = None
        self.log_t, self.log_desired, self.log_actual, self.log_phase = [], [], [], []
        self.log_fresh: list[np.ndarray] = []  # each vehicle's newest sample within link_timeout_s
        self.log_wall: list[float] = []  # when each tick's setpoints left, wall clock
        _load_the_mission_code()  # (before the vehicles' clock runs: see there)
        self._meet(self.link.expected(self.n))
        self.phase_times: dict[str, float] = {}
        self.attached_at = None  # lockstep: mission s when the simulator's clock was first seen
        error = None
        interrupted = None
        try:
            self._connect()
            self._mission_for_flight()
            self._takeoff_and_fly()
        except Aborted as reason:
            interrupted = str(reason)
            self.log(f"dcdc-mavlink: {interrupted}: holding, then landing every vehicle")
            self._emergency_land()
        except BridgeError as e:
            error = str(e)
            self.log(f"dcdc-mavlink: error: {error}")
            if self.phase not in ("wait",):
                self._emergency_land()
        self.phase = "done"
        if self.timesync_requests:  # let a lockstep simulator run on
            self._answer_timesync()
        summary = self.summary()
        summary["error"] = error
        operator = [b for b in self.monitor.breaches if b.kind == "operator"]
        summary["interrupted"] = interrupted or (operator[0].text if operator else None)
        summary["ok"] = bool(error is None and interrupted is None and not summary["lost"]
                             and summary["assumptions_held"] and not self.monitor.breaches)
        return summary

    def _meet(self, keys) -> None:
        """The team: a _Vehicle per agent (its link key from `keys`), and what
        is kept of all of them in arrays."""
        n = len(keys)
        self.vehicles = [_Vehicle(a, k, i) for i, (a, k) in enumerate(zip(self.ids, keys))]
        self.by_key = {v.key: v for v in self.vehicles}
        self.last_heard = np.full(n, -math.inf)      # mission s, anything from the vehicle
        self.has_position = np.zeros(n, dtype=bool)  # a LOCAL_POSITION_NED heard
        self.samples = _Samples(n)
        self.origins = np.zeros((n, 3))              # each LOCAL_NED origin in ENU (_frames)
        self.has_frame = np.zeros(n, dtype=bool)
        self.is_lost = np.zeros(n, dtype=bool)       # each vehicle's _Vehicle.lost, as an array
        self._streaming = 0                          # times vehicles started streaming
        self._to = None                              # _recipients, as last worked out

    def _connect(self) -> None:
        o = self.options
        self.log(f"dcdc-mavlink: waiting for {self.n} vehicles' heartbeats...")
        ok = self._pump(o.connect_timeout_s, stream=False,
                        until=lambda: all(v.last_heartbeat > -math.inf for v in self.vehicles))
        if not ok:
            missing = [v for v in self.vehicles if v.last_heartbeat == -math.inf]
            raise BridgeError(f"no heartbeat within {o.connect_timeout_s:g} s from {len(missing)} of "
                              f"{self.n} vehicles: {self._named(missing)}")
        self._request_streams()
        self._wait_ready_to_arm()  # an autopilot sets its home once its estimator has settled
        # Homes: ask every 0.3 s until each has answered.
        deadline = self._now() + o.connect_timeout_s
        while not all(v.home for v in self.vehicles):
            for v in self.vehicles:
                if v.home is None:
                    self.link.send(v.key, self.link.mav.command_long_encode(
                        v.key[1], 1, ap.CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0))
            self._pump(0.3, stream=False, until=lambda: all(v.home for v in self.vehicles))
            if self._now() > deadline:
                missing = [v.agent for v in self.vehicles if v.home is None]
                raise BridgeError(f"no HOME_POSITION within {o.connect_timeout_s:g} s from agents "
                                  f"{missing}")
        self._frames()

    def _named(self, vehicles, why: bool = False, most: int = 10) -> str:
        """'agent A (system id S on HOST:PORT)[: why it cannot arm], ...' for
        an error message, the first `most` of them."""
        names = ", ".join(f"agent {v.agent} ({self.link.describe(v.key)})"
                          + (f": {v.not_ready()}" if why else "") for v in vehicles[:most])
        return names + (f" and {len(vehicles) - most} more" if len(vehicles) > most else "")

    def _request_streams(self) -> None:
        """Ask every vehicle for each stream the bridge reads, at the rate it
        needs: SET_MESSAGE_INTERVAL, checking its COMMAND_ACK; where it is
        refused or never acknowledged, REQUEST_DATA_STREAM (ArduPilot's older
        way). Then wait until every vehicle streams SYS_STATUS, asking again
        every second; name those that never start."""
        o = self.options
        self.phase_detail = "asking for streams"
        refused: dict[int, list[_Vehicle]] = {}
        for mid, hz in STREAMS_WANTED.items():
            results = self._command_all(ap.CMD_SET_MESSAGE_INTERVAL, [mid, 1e6 / hz],
                                        f"SET_MESSAGE_INTERVAL {STREAM_NAMES[mid]}", required=False,
                                        retries=2)
            refused[mid] = [v for v in self.vehicles if results.get(v.agent) != ap.ACCEPTED]
        self.stream_refusals = {STREAM_NAMES[m]: [v.agent for v in vs] for m, vs in refused.items() if vs}
        self._refused = refused
        # SYS_STATUS flows at once; LOCAL_POSITION_NED only once the estimator
        # has an origin (a cold ArduPilot: tens of seconds), so the position
        # stream is awaited with the pre-arm checks.
        self.phase_detail = "waiting for streams"
        deadline = self._now() + o.stream_timeout_s
        while True:
            self._request_data_streams()
            if self._pump(1.0, stream=False, until=lambda: all(1 in v.streams for v in self.vehicles)):
                break
            if self._now() > deadline:
                silent = [v for v in self.vehicles if 1 not in v.streams]
                asked = "SET_MESSAGE_INTERVAL" + (" and REQUEST_DATA_STREAM" if refused[1] else "")
                raise BridgeError(f"no SYS_STATUS stream within {o.stream_timeout_s:g} s from "
                                  f"{len(silent)} of {self.n} vehicles, asked with {asked}: "
                                  f"{self._named(silent)}")
        self.phase_detail = ""

    def _request_data_streams(self, ask_again: bool = False) -> None:
        """REQUEST_DATA_STREAM, for the vehicles that refused SET_MESSAGE_INTERVAL,
        for each group with a stream not yet arriving, at the group's highest
        wanted rate (with ask_again, SET_MESSAGE_INTERVAL too, unacknowledged)."""
        for v in self.vehicles:
            if v.lost:
                continue
            groups: dict[int, float] = {}
            for mid, vs in self._refused.items():
                if v in vs and mid not in v.streams:
                    group = DATA_STREAM_OF[mid]
                    groups[group] = max(groups.get(group, 0.0), STREAMS_WANTED[mid])
            for group, hz in groups.items():
                self.link.send(v.key, self.link.mav.request_data_stream_encode(
                    v.key[1], 1, group, int(math.ceil(hz)), 1))
            if ask_again:
                for mid, hz in STREAMS_WANTED.items():
                    if mid not in v.streams:
                        self.link.send(v.key, self.link.mav.command_long_encode(
                            v.key[1], 1, ap.CMD_SET_MESSAGE_INTERVAL, 0, mid, 1e6 / hz,
                            0, 0, 0, 0, 0))

    def _wait_ready_to_arm(self) -> None:
        """Until every vehicle's pre-arm checks pass (SYS_STATUS' pre-arm bit:
        ArduPilot's PreArm checks, PX4's health and arming checks); the live
        view says who waits and why; the timeout names them and their last
        message."""
        o = self.options
        waiting = lambda: [v for v in self.vehicles if not v.lost and v.not_ready()]  # noqa: E731
        self.phase_detail = "waiting for pre-arm checks"
        deadline = self._now() + o.arm_timeout_s
        while not self._pump(min(1.0, max(0.0, deadline - self._now())), until=lambda: not waiting()):
            if self._now() >= deadline:
                break
            self._request_data_streams(ask_again=True)  # SYS_STATUS may have been lost
        if waiting():
            slow = waiting()
            raise BridgeError(f"{len(slow)} of {self.n} vehicles not ready to arm after "
                              f"{o.arm_timeout_s:g} s: {self._named(slow, why=True)}")
        self.phase_detail = ""

    def _frames(self) -> None:
        """Each vehicle's LOCAL_NED origin in the plan's ENU frame, and its
        home there (homes_enu). Without a geodetic origin the team's homes
        are placed as a whole: their centroid over the centroid of the given
        mission's homes, or (from a plan) under the formation's start."""
        o = self.options
        ref0 = GeoReference(*self.vehicles[0].home[:3])
        homes = np.array([ref0.geodetic_to_enu(v.home[:3]) for v in self.vehicles])
        if o.origin is not None:
            offset = ref0.geodetic_to_enu((o.origin.lat_deg, o.origin.lon_deg, o.origin.alt_m))
        elif self.given_mission is not None:
            offset = np.mean(homes - self.given_mission.home_positions[: self.n], axis=0)
        else:
            start = self.plan.positions([self.plan.t0])[0][: self.n]
            offset = np.mean(homes - np.column_stack([start[:, :2], np.zeros(self.n)]), axis=0)
        self.homes_enu = homes - offset
        for v, h in zip(self.vehicles, self.homes_enu):
            v.frame = LocalFrame(h - ned_to_enu(v.home[3:6]))
            self.origins[v.index] = v.frame.origin_enu
        self.has_frame[:] = True

    def _mission_for_flight(self) -> None:
        """The mission to fly, certified, with its stop, before any vehicle
        arms. From a plan: built from the real homes (the agents the plan
        has beyond the vehicles flown stand under their start). From a
        mission: flown as it is when every real home is within
        home_tolerance_m of the mission's, else its take-off and landing
        built again from the real homes. Refused (BridgeError) when it does
        not certify, naming the pair, the phase and the time."""
        from ..mission import MissionError, certify_mission
        from ..mission.build import mission_from_homes
        from ..mission.stop import certify_stops
        from ..mission.words import certificate_lines

        o = self.options
        plan, n, given = self.plan, self.n, self.given_mission
        record = {"source": "file" if given is not None else "built from the vehicles' homes",
                  "replanned": False}
        if given is not None:
            off = np.max(np.abs(self.homes_enu[:, :2] - given.home_positions[:n, :2]), axis=1)
            record["home_offset_max_m"] = round(float(off.max()), 4)
            if off.max() <= o.home_tolerance_m:
                mission = given
            else:
                i = int(np.argmax(off))
                self.log(f"dcdc-mavlink: agent {self.ids[i]} is {off[i]:.2f} m from its home in the "
                         f"mission (tolerance {o.home_tolerance_m:g} m): building the take-off "
                         f"and landing again from where the vehicles are")
                record["replanned"] = True
        if given is None or record["replanned"]:
            options = None if given is not None else o.mission_options()
            try:
                mission = mission_from_homes(plan, self.homes_enu[:n], given, o.landing, options)
            except MissionError as error:
                raise BridgeError(f"cannot build the mission from the vehicles' homes: {error}") \
                    from None
        cert = mission.certificate or certify_mission(mission)
        mission.certificate = cert
        if not cert["safe"]:
            lines = certificate_lines(cert, mission)
            raise BridgeError("the mission from the vehicles' homes is NOT CERTIFIED, not flying: "
                              + "; ".join(line.strip() for line in lines if "NOT" in line or
                                          "pair" in line)[:600])
        stop = mission.stop if mission.stop is not None and mission is given else \
            certify_stops(mission)
        mission.stop = stop
        self.mission, self.stop_cert = mission, stop
        phases = {name: (a, b) for name, a, b in mission.phases[::-1]}  # (the first of each name)
        self.t_takeoff_end = phases["takeoff"][1]
        self.t_landing = phases["landing"][0]
        record.update(
            certified=bool(cert["safe"]), clearance_lower_bound_m=cert["clearance_lower_bound_m"],
            duration_s=round(mission.duration_s, 3),
            phases=[{"phase": p, "t_start_s": round(a, 3), "t_end_s": round(b, 3)}
                    for p, a, b in mission.phases],
            stop_duration_s=round(float(stop["duration_s"]), 3),
            stop_certified=bool(stop["certified"]), landing_rule=stop["landing_rule"])
        self.mission_record = record
        self.log(f"dcdc-mavlink: mission {record['source']}"
                 + (" (re-planned)" if record["replanned"] else "")
                 + f": {mission.duration_s:.1f} s, certified >= "
                 f"{cert['clearance_lower_bound_m']:.3f} m (2 (delta + eps) = "
                 f"{plan.scenario.required_m:g} m); certified stop T = {stop['duration_s']:.2f} s")

    def _mission_setpoints(self, now: float):
        """(positions, velocities, accelerations) (n, 3) ENU of the mission
        on its clock (progress.py): p(tau), p'(tau) tau', p''(tau) tau'^2 +
        p'(tau) tau''; the mission evaluated once (Mission.state; at rest
        its positions only)."""
        tau, rate, curve = self.progress.at(now)
        m, n = self.mission, self.n
        if rate == 0.0 and curve == 0.0:
            return m.positions([tau])[0][:n], np.zeros((n, 3)), np.zeros((n, 3))
        p, v, a = m.state(tau)
        p, v, a = p[:n], v[:n], a[:n]
        return p, v * rate, a * rate * rate + v * curve

    def _takeoff_and_fly(self) -> None:
        o = self.options
        n = self.n
        mission = self.mission
        ok = self._pump(o.connect_timeout_s, stream=False, until=lambda: self.samples.count.all())
        if not ok:
            raise BridgeError("no LOCAL_POSITION_NED from agents "
                              f"{[v.agent for v in self.vehicles if not self.samples.count[v.index]]}")
        self.progress = Progress(self._now(), 0.0, mission.duration_s)
        self.desired_fn = self._mission_setpoints
        self.phase = "ground"
        self.phase_times["ground"] = self._now()
        px4 = [v for v in self.vehicles if v.px4]
        apm = [v for v in self.vehicles if not v.px4]
        self._start_streaming(px4)
        if apm:
            self._command_all(ap.CMD_DO_SET_MODE, [1, ap.APM_GUIDED], "GUIDED mode", apm)
        if px4:  # out of whatever mode the last flight left (PX4 refuses to arm in AUTO.LAND)
            self._command_all(ap.CMD_DO_SET_MODE, [1, ap.PX4_AUTO, ap.PX4_AUTO_LOITER],
                              "Hold mode", px4)
        self._command_all(ap.CMD_ARM_DISARM, [1], "arming")
        # The take-off: vertical climbs over each vehicle's home, safe in any
        # timing since the homes are apart by more than 2 (delta + epsilon)
        # horizontally. PX4 climbs on the mission's setpoints, ArduPilot by
        # its own NAV_TAKEOFF (it takes no position target before); the
        # mission's clock then waits at the end of the take-off (a pause of
        # a retiming) for the slowest vehicle.
        top = mission.positions([self.t_takeoff_end])[0][:n]
        if apm:
            alt = {v.agent: top[v.index, 2] - self.homes_enu[v.index, 2] for v in apm}
            self._command_all(ap.CMD_NAV_TAKEOFF, lambda v: [0, 0, 0, math.nan, math.nan, math.nan,
                                                              alt[v.agent]], "takeoff", apm,
                              accept=(ap.ACCEPTED,))
        if px4:
            self._pump(o.stream_before_offboard_s)
            self._command_all(ap.CMD_DO_SET_MODE, [1, ap.PX4_OFFBOARD, 0], "OFFBOARD mode", px4)
        self.phase = "takeoff"
        self.phase_times["takeoff"] = self._now()
        self.progress.run(self._now(), until=self.t_takeoff_end)
        xy_tolerance = min(TAKEOFF_TOLERANCE_M, TAKEOFF_SETTLE_XY * self.plan.scenario.delta_m)

        high_since = [None]  # when every vehicle was first at its take-off height

        def at_height() -> np.ndarray:  # (n,) bool (a lost vehicle counts as there)
            with np.errstate(invalid="ignore"):
                return (self.samples.latest[:, 4] > top[:, 2] - TAKEOFF_TOLERANCE_M) | self.is_lost

        def up() -> bool:
            now = self._now()
            if not (self.progress.done(now) and at_height().all()):
                return False
            if high_since[0] is None:
                high_since[0] = now
            with np.errstate(invalid="ignore"):
                off = np.max(np.abs(self.samples.latest[:, 2:4] - top[:, :2]), axis=1)
            return bool(np.all((off <= xy_tolerance) | self.is_lost)) or \
                now - high_since[0] >= TAKEOFF_SETTLE_S

        if not self._pump(self.t_takeoff_end + 60.0, until=up):
            low = [self.ids[i] for i in np.flatnonzero(~at_height()).tolist()]
            raise BridgeError(f"agents {_ids(low)} did not reach their take-off height within 60 s "
                              f"of the mission's")
        self._start_streaming(apm)
        self._desired_grid()  # built before the plan: the live view needs it from its start
        # The mission, watched: from here a breach is met by the certified stop.
        self.assured = self.monitor.armed = True
        self.progress.run(self._now(), until=self.t_landing)
        self._pump(math.inf, until=lambda: self.land_now)
        self.assured = self.monitor.armed = False
        self._land()

    def _assure(self, now: float, newly_lost: list) -> None:
        """Once per tick while the mission is watched: the phase, the
        checks (link, tracking, operator), and the contingency's steps."""
        tau = self.progress.at(now)[0]
        if self.contingency is None:
            name = self.mission.phase_at(tau) if tau < self.t_landing else "transit-out"
            if name != self.phase:
                self.phase = name
                # When the mission's clock passed the phase's start (at rate 1: this
                # tick's time less how far past it the clock is), not this tick's
                # time: the plan's tracking error is measured from it.
                begins = max(a for p, a, _ in self.mission.phases if p == name and a <= tau + 1e-9)
                self.phase_times.setdefault(name, now - max(0.0, tau - begins))
            if tau >= self.t_landing - 1e-9:
                self.land_now = True
        breaches = [Breach("link", v.agent, float(self.last_heard[v.index]), now,
                           now - float(self.last_heard[v.index]),
                           text=f"agent {v.agent}: nothing heard for "
                                f"{now - self.last_heard[v.index]:.2f} s") for v in newly_lost]
        rows = np.flatnonzero(self.samples.count > 0)
        if len(rows):
            latest = self.samples.latest[rows]
            t_sample, slack = self.clock.map_live_many(rows, latest[:, 0], latest[:, 1])
            live = ~self.is_lost[rows]
            breaches += self.monitor.check_tracking(rows[live], latest[live, 0], t_sample[live],
                                                    latest[live, 2:5], self.ids, now, slack[live])
        if self.abort_reason is not None:
            breaches.append(Breach("operator", None, now, now, text=self.abort_reason))
            self.abort_reason = None
        for b in breaches:
            b.tau_s = tau
            self.monitor.add(b)
            self.log(f"dcdc-mavlink: BREACH ({b.kind}) at {now:.2f} s, mission time {tau:.2f} s: "
                     f"{b.text}; policy {self.options.on_breach}")
        if breaches and self.contingency is None and self.options.on_breach != "continue":
            self._start_stop(now, breaches[0])
        elif breaches and self.contingency is not None and \
                any(b.kind == "operator" for b in breaches):
            self.contingency["hold_until"] = now  # asked again: land without the hold
        if self.contingency is not None:
            self._contingency_step(now)

    def _start_stop(self, now: float, breach: Breach) -> None:
        """The certified stop from now: the mission's clock slows to rest in
        T (the stop certificate's duration) along the same paths."""
        tau = self.progress.at(now)[0]
        T = float(self.stop_cert["duration_s"])
        tau_end = self.progress.stop(now, T)
        self.phase = "stop"
        self.phase_times.setdefault("stop", now)
        self.contingency = {"breach": breach, "state": "stopping", "started_s": now,
                            "tau_start_s": tau, "tau_end_s": tau_end, "stop_duration_s": T,
                            "first_setpoint_s": None, "hold_until": None}
        self.log(f"dcdc-mavlink: certified stop from mission time {tau:.2f} s, T = {T:.2f} s: the "
                 f"team comes to rest at mission time {tau_end:.2f} s on its paths")

    def _contingency_step(self, now: float) -> None:
        """stopping -> (hold) -> (on to where the descent is certified) -> land."""
        from ..mission.stop import landing_time

        c = self.contingency
        if c["state"] == "stopping" and self.progress.done(now):
            c["state"] = "holding"
            c["stopped_s"] = now
            if c["hold_until"] is None:
                c["hold_until"] = now + (self.options.hold_s if self.options.on_breach == "stop"
                                         else 0.0)
        if c["state"] == "holding" and now >= c["hold_until"]:
            tau_end = self.progress.at(now)[0]
            b = min(landing_time(self.stop_cert, tau_end), self.t_landing)
            c["descend_from_tau_s"] = b
            if b > tau_end + 1e-6:
                D = move_duration(b - tau_end, c["stop_duration_s"])
                self.log(f"dcdc-mavlink: stopped where two vehicles are apart only vertically: on "
                         f"along the mission to {b:.2f} s ({D:.1f} s) before descending")
                self.progress.move(now, b, D)
                c["state"] = "moving"
            else:
                c["state"] = "descend"
        if c["state"] == "moving" and self.progress.done(now):
            c["state"] = "descend"
        if c["state"] == "descend":
            c["land_s"] = now
            self.land_now = True

    def _land(self) -> None:
        o = self.options
        self.phase = "land"
        self.phase_times["land"] = self._now()
        live = [v for v in self.vehicles if not v.lost]
        px4 = [v for v in live if v.px4]
        apm = [v for v in live if not v.px4]
        if px4:
            self._command_all(ap.CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan],
                              "landing", px4, required=False)
        if apm:
            self._command_all(ap.CMD_DO_SET_MODE, [1, ap.APM_LAND], "LAND mode", apm,
                              required=False)
        done = self._pump(o.land_timeout_s, stream=False,
                          until=lambda: all(not v.armed or v.lost for v in self.vehicles))
        if not done:
            self.log("dcdc-mavlink: not every vehicle disarmed after landing: "
                     f"{[v.agent for v in self.vehicles if v.armed and not v.lost]}")
        self._command_all(ap.CMD_ARM_DISARM, [0], "disarming", required=False,
                          vehicles=[v for v in self.vehicles if v.armed and not v.lost])
        self.phase_times["landed"] = self._now()

    def _emergency_land(self) -> None:
        """After an error or an interruption outside the watched mission (on
        the ground, in the take-off: every vehicle over its home): hold where
        each is, then land vertically. In the watched mission an error still
        gets the certified stop first."""
        self.abort_reason = None
        try:
            if self.assured and self.contingency is None and self.progress is not None:
                self._start_stop(self._now(), self.monitor.add(
                    Breach("error", None, self._now(), self._now(), text="bridge error")))
                self._pump(math.inf, until=lambda: self.land_now)
                self.assured = False
            elif self.desired_fn is not None and self.phase in ("ground", "takeoff"):
                frozen = self._latest_actual()
                current = np.where(np.isfinite(frozen), frozen, self.log_desired[-1]
                                   if self.log_desired else frozen)
                zeros = np.zeros((self.n, 3))
                self.desired_fn = lambda now: (current, zeros, zeros)
                self._pump(self.options.hold_s)
            self._land()
        except (BridgeError, Aborted) as error:
            self.log(f"dcdc-mavlink: during the emergency landing: {error}")

    # ------------------------------------------------------------ the figures
    def summary(self) -> dict:
        plan = self.plan
        sc = plan.scenario
        o = self.options
        lost = sorted(v.agent for v in self.vehicles if v.lost)
        out = {
            "vehicles": self.n, "agent_ids": self.ids, "lost": lost,
            "lost_events": [{"agent": a, "time_s": round(t, 3)} for a, t in self.lost_events],
            "autopilots": sorted({("ardupilot" if not v.px4 else "px4") for v in self.vehicles
                                  if v.autopilot is not None}),
            "setpoints_sent": self.setpoints_sent, "command_retries": self.retries,
            "rate_hz": o.rate_hz, "seconds": round(self._now(), 3),
            "wall_seconds": round(time.monotonic() - self.wall_start, 3),
            "clock": self._clock_summary(),
            "phase_times_s": {k: round(v, 3) for k, v in self.phase_times.items()},
            "delta_m": sc.delta_m, "epsilon_m": sc.epsilon_m,
            "max_tracking_error_m": None, "max_tracking_error_axes_m": None,
            "tracking_error_by_agent_m": None,
            "landing_max_drift_m": None, "min_distance_m": None, "min_distance_pair": None,
            "min_distance_time_s": None, "min_distance_phase": None, "min_distance_by_phase_m": {},
            "max_tracking_error_agent": None, "max_tracking_error_time_s": None,
            "telemetry_samples": self.samples.total,
            "stream_refusals": self.stream_refusals,
            "mission": self.mission_record or None,
            "on_breach": o.on_breach,
            "assurance": self._assurance_summary(),
        }
        if "plan" in self.phase_times:
            self._tracking(out)
        self._distances(out)
        err = out["max_tracking_error_m"]
        dmin = out["min_distance_m"]
        out["within_delta"] = err is not None and err <= sc.delta_m
        out["min_distance_ok"] = dmin is not None and dmin > 2 * sc.epsilon_m
        out["assumptions_held"] = bool(out["within_delta"] and out["min_distance_ok"])
        # The simulator's report names for the same figures (dcdc.simulate).
        out["agents"] = self.n
        out["settle_s"] = o.skip_s
        out["min_actual_distance_m"] = dmin
        out["tracking_within_delta"] = out["within_delta"]
        out["distance_above_2epsilon"] = out["min_distance_ok"]
        out["certificate_held"] = out["assumptions_held"]
        return out

    def _assurance_summary(self) -> dict:
        """The monitor's record, the largest setpoint error while watched
        (mission-wide, the live check's), and the contingency if one ran."""
        out = self.monitor.summary()
        k = out.pop("max_setpoint_error_index")
        out["max_setpoint_error_agent"] = self.ids[k] if self.monitor.worst.any() else None
        out["within_delta"] = bool(out["max_setpoint_error_m"] is None
                                   or out["max_setpoint_error_m"] <= self.plan.scenario.delta_m)
        c = self.contingency
        if c is None:
            out["contingency"] = None
            return out
        b = c["breach"]
        out["contingency"] = {
            "kind": b.kind, "agent": b.agent, "time_s": round(b.time_s, 3),
            "detected_s": round(b.detected_s, 3),
            "detection_latency_s": round(b.detected_s - b.time_s, 3),
            "reaction_latency_s": None if c["first_setpoint_s"] is None
            else round(c["first_setpoint_s"] - b.detected_s, 3),
            "stop_started_s": round(c["started_s"], 3),
            "stop_from_mission_time_s": round(c["tau_start_s"], 3),
            "rest_at_mission_time_s": round(c["tau_end_s"], 3),
            "stop_duration_s": round(c["stop_duration_s"], 3),
            "descended_from_mission_time_s": None if c.get("descend_from_tau_s") is None
            else round(c["descend_from_tau_s"], 3),
            "state": c["state"]}
        return out

    def _clock_summary(self) -> dict:
        """The clock the flight ran on. In lockstep, `attached_at_s` is the
        wall-clock wait for the simulator (mission seconds before its clock
        was first seen, which depends on how busy the machine is) and
        `simulated_s` the flight on the simulator's clock from then on (which
        does not)."""
        out = {"mode": "lockstep" if self.options.lockstep else "free",
               "vehicle_rate": round(self.clock.rate, 4)}
        if self.options.lockstep and self.attached_at is not None:
            out["attached_at_s"] = round(self.attached_at, 3)
            out["simulated_s"] = round(self._now() - self.attached_at, 3)
        return out

    def _aligned(self, v: _Vehicle) -> np.ndarray:
        """(S, 4) samples (t mission s, x, y, z ENU): each stamp on the
        vehicle's own clock mapped to the mission clock (clock.py)."""
        s = self.samples.of(v.index)
        if not len(s):
            return np.zeros((0, 4))
        return np.column_stack([self.clock.map_samples(s[:, 0], s[:, 1]), s[:, 2:5]])

    def _tracking(self, out: dict) -> None:
        """The plan phase's tracking error (docs/mavlink.md, "Tracking
        error"), the landing's drift and the setpoint period."""
        plan, o = self.plan, self.options
        t_plan0 = self.phase_times["plan"]
        ends = [self.phase_times[p] for p in ("lead-out", "stop") if p in self.phase_times
                and self.phase_times[p] >= t_plan0]
        end = min(ends) if ends else self._now()
        lo, end = tracking.window(plan, t_plan0, end, o.skip_s)
        grid, desired = self._desired_grid()
        axes = np.zeros(3)
        by_agent = []
        worst = (-1.0, None, None)  # error, agent, plan time
        land_drift = 0.0
        for v in self.vehicles:
            s = self._aligned(v)
            tp, err = tracking.sample_errors(s, v.index, t_plan0, plan.t0, grid, desired, lo, end)
            e = np.zeros(3)
            if len(tp):
                dev = np.max(err, axis=1)
                e = np.max(err, axis=0)
                k = int(np.argmax(dev))
                if dev[k] > worst[0]:
                    worst = (float(dev[k]), v.agent, float(tp[k]))
            axes = np.maximum(axes, e)
            by_agent.append(round(float(np.max(e)), 4))
            if "land" in self.phase_times:
                ml = s[:, 0] >= self.phase_times["land"]
                if ml.any():
                    xy = s[ml, 1:3]
                    land_drift = max(land_drift, float(np.max(np.abs(xy - xy[0]))))
        # No sample in the window (a flight stopped in the plan's first skip_s): no figure, not 0.
        counted = worst[1] is not None
        out["max_tracking_error_axes_m"] = [round(float(x), 4) for x in axes] if counted else None
        out["max_tracking_error_m"] = round(float(np.max(axes)), 4) if counted else None
        out["max_tracking_error_agent"] = worst[1]
        out["max_tracking_error_time_s"] = None if worst[2] is None else round(worst[2], 3)
        out["tracking_error_by_agent_m"] = by_agent
        out["landing_max_drift_m"] = round(land_drift, 4)
        phase = np.array(self.log_phase)
        plan_ticks = np.array(self.log_wall)[phase == PHASES.index("plan")]
        if len(plan_ticks) > 2:
            # As the vehicles see it: wall-clock gaps between ticks at their clock's rate.
            dt = np.diff(plan_ticks) * 1000 * self.clock.rate
            out["setpoint_period_ms_p50"] = round(float(np.percentile(dt, 50)), 3)
            out["setpoint_period_ms_p99"] = round(float(np.percentile(dt, 99)), 3)

    def _distances(self, out: dict) -> None:
        """The least Chebyshev distance between the vehicles' reported
        positions at each tick of the airborne phases, overall and per
        phase, counting only positions newer than link_timeout_s (a lost
        vehicle's last report is not where it is; the truth log of dcdc-sitl
        measures what no link reported)."""
        t = np.array(self.log_t)
        if not len(t):
            return
        plan = self.plan
        t_plan0 = self.phase_times.get("plan", self.phase_times.get("ground", 0.0))
        actual = np.array(self.log_actual)
        fresh = np.array(self.log_fresh)
        phase = np.array(self.log_phase)
        stride = max(1, int(len(t) * self.n * self.n / 2e8) + 1) if self.n > 100 else 1
        by_phase: dict[str, tuple] = {}
        for name in AIRBORNE:
            ticks = np.flatnonzero(phase == PHASES.index(name))[::stride]
            best = (math.inf, None, None)
            for k in ticks:
                row = actual[k]
                ok = np.all(np.isfinite(row), axis=1) & fresh[k]
                dmin, pair = _min_chebyshev(row[ok])
                if dmin < best[0]:
                    idx = np.nonzero(ok)[0]
                    best = (dmin, [self.ids[idx[pair[0]]], self.ids[idx[pair[1]]]] if pair else None,
                            float(t[k]))
            if math.isfinite(best[0]):
                by_phase[name] = best
        out["min_distance_by_phase_m"] = {k: round(float(v[0]), 4) for k, v in by_phase.items()}
        if by_phase:
            name, best = min(by_phase.items(), key=lambda kv: kv[1][0])
            out["min_distance_m"] = round(float(best[0]), 4)
            out["min_distance_pair"] = best[1]
            out["min_distance_phase"] = name
            # On the plan's clock (as before: the plan's time at that tick, had it run on).
            out["min_distance_time_s"] = round(best[2] - t_plan0 + plan.t0, 3)
        c = self.contingency
        if c is not None:
            rows = np.flatnonzero(t >= c["started_s"])
            best = (math.inf, None)
            for k in rows[::stride]:
                ok = np.all(np.isfinite(actual[k]), axis=1) & fresh[k]
                dmin, pair = _min_chebyshev(actual[k][ok])
                if dmin < best[0]:
                    idx = np.nonzero(ok)[0]
                    best = (dmin, [self.ids[idx[pair[0]]], self.ids[idx[pair[1]]]])
            if math.isfinite(best[0]):
                out["assurance"]["contingency"]["least_distance_m"] = round(float(best[0]), 4)
                out["assurance"]["contingency"]["least_distance_pair"] = best[1]

    def save_log(self, path) -> None:
        """flight.npz: t (T,) s, actual_enu and desired_enu (T, N, 3) m, phase (T,)
        (index into `phases`), agent_ids (N,), and each agent's raw telemetry."""
        arrays = {
            "t": np.array(self.log_t), "actual_enu": np.array(self.log_actual).reshape(-1, self.n, 3),
            "desired_enu": np.array(self.log_desired).reshape(-1, self.n, 3),
            "phase": np.array(self.log_phase, dtype=int), "phases": np.array(PHASES),
            "agent_ids": np.array(self.ids),
            "fresh": np.array(self.log_fresh, dtype=bool).reshape(-1, self.n),
            "t_plan_start": self.phase_times.get("plan", np.nan),
            "t_plan_end": min([self.phase_times[p] for p in ("lead-out", "stop")
                               if p in self.phase_times] or [np.nan]),
            "skip_s": self.options.skip_s,
        }
        for v in self.vehicles:
            arrays[f"telemetry_{v.agent}"] = self._aligned(v)
        # np.savez_compressed's zip, at deflate level 1: a 1,000-agent log (365 MB of
        # float64) in 6 s instead of 13-20 s, 10% larger (floats hardly compress).
        path = str(path) if str(path).endswith(".npz") else f"{path}.npz"  # (as np.savez names it)
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
            for name, value in arrays.items():
                with z.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)


def _load_the_mission_code() -> None:
    """Import what builds and certifies a mission now, before any vehicle is
    heard: the first import takes seconds (SciPy's optimisers and spatial
    trees), and while the mission is computed between two lockstep rounds
    the simulator waits for the bridge — up to 5 s of wall time before it
    runs free (dcdc_sitl.clock.DETACH_S), which would make the flight depend
    on how busy the machine is. dcdc-mavlink calls it before it opens its
    link (a simulator waiting for a first answer re-sends its heartbeats
    meanwhile, every 0.25 s of wall time)."""
    import scipy.optimize  # noqa: F401
    import scipy.spatial  # noqa: F401

    from ..mission import build, certify, stop, words  # noqa: F401


def _ids(agents: list[int], most: int = 8) -> str:
    return ", ".join(map(str, agents[:most])) + (f" and {len(agents) - most} more" if len(agents) > most else "")


def _min_chebyshev(points: np.ndarray):
    """Smallest Chebyshev distance between any two rows, and the pair: the
    first (i, j), i < j, in row order that has it. Every row's nearest
    neighbour (a k-d tree in the max norm) gives the smallest and the first
    row i in such a pair; i's row of distances then gives j and the value,
    as the scan of every pair would."""
    n = len(points)
    if n < 2:
        return math.inf, None
    nearest = cKDTree(points).query(points, k=2, p=np.inf)[0][:, 1]
    i = int(np.argmin(nearest))  # (its partners come after it: none before has a pair as close)
    d = np.max(np.abs(points[i + 1:] - points[i]), axis=1)
    j = int(np.argmin(d))
    return float(d[j]), (i, i + 1 + j)
