"""The loopback MAVLink harness: N simulated PX4 (or ArduPilot) vehicles on
UDP, their physics one batched vehicle bank stepped on simulated time (the
wall clock, K times faster, or in lockstep with the ground station: see
:mod:`dcdc_sitl.clock`).

Addressing as PX4 multi-vehicle SITL: vehicle ``i`` (0-based) has system id
``i + 1`` and component 1, and sends from its own socket to ``HOST:PORT +
min(i, 9)`` — PX4's start-up rule: instances above 9 all share PORT + 9 —
so a ground station tells them apart by system id; with ``shared_port``
the vehicles of link ``k`` (at most
``per_link``, system ids 1..per_link) share one socket that sends to
``HOST:PORT + k``, and incoming messages are demultiplexed by target system.
Each link answers whoever last sent it a valid packet.

No sockets are opened and no physics is created in the constructor:
:meth:`Harness.start` does that, :meth:`Harness.run` loops until stopped.
"""

from __future__ import annotations

import heapq
import math
import selectors
import socket
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from dcdc.mavlink import px4 as ap
from dcdc.mavlink.frames import DEFAULT_REFERENCE, GeoReference
from dcdc.mavlink.wire import (Decoder, Outbox, Packers, RawFrame, Signing, light_type, mavlink2,
                               pack_blocks, payload_dtype, rows_of)

from .clock import DETACH_S, RESEND_S, SimClock
from .vehicle import (APM_PARAMS, PARAM_INT32, PX4_PARAMS, BEHAVIOURS, SETPOINT, SETPOINT_DTYPE, FleetState, Vehicle, check_setpoints,
                      take_setpoints)

#: PX4's start-up script: instance i's API link sends to PORT + i for i <= 9,
#: every instance above 9 to PORT + 9.
PX4_LAST_OWN_PORT = 9
#: ArduPilot's REQUEST_DATA_STREAM groups (MAV_DATA_STREAM) -> the message ids
#: of ours each one starts: EXTENDED_STATUS, POSITION, EXTRA1; ALL is every one.
DATA_STREAMS = {2: (1, 245), 6: (32, 33), 10: (30,)}
#: Default estimator settle time after boot (simulated s) before arming is
#: allowed: about what a cold-started SITL vehicle needs for its EKF and GPS.
SETTLE_S = {"px4": 8.0, "ardupilot": 30.0}

# Telemetry streams: message id -> default interval (s); None = telemetry rate.
# GLOBAL_POSITION_INT and the target echo at 10 Hz (PX4's onboard profile streams
# POSITION_TARGET_LOCAL_NED at 10 Hz); SET_MESSAGE_INTERVAL changes any of them.
STREAMS = {0: 1.0, 1: 1.0, 245: 1.0, 32: None, 33: 0.1, 31: None, 85: 0.1, 30: math.inf,
           242: math.inf}
_STREAM_IDS = list(STREAMS)
#: Streams framed for every due vehicle at once (numpy rows, wire.pack_frames)
#: rather than one message object at a time: the three at the telemetry
#: rate or 10 Hz: the bank's state and the target echo.
_BATCHED = {32: mavlink2.MAVLink_local_position_ned_message,
            33: mavlink2.MAVLink_global_position_int_message,
            31: mavlink2.MAVLink_attitude_quaternion_message,
            85: mavlink2.MAVLink_position_target_local_ned_message}
_BATCH_DTYPES = {mid: payload_dtype(t) for mid, t in _BATCHED.items()}
MAX_DATAGRAM = 1400  # bytes of MAVLink frames per UDP datagram
#: Below this many, streams and setpoints go one message at a time (numpy's
#: fixed cost per batch is more than the per-message cost of a few).
BATCH_MIN = 32
_SETPOINT_RECORD = light_type(SETPOINT)
MAX_EXTRAPOLATION_S = 0.5  # a position + velocity target advances along its velocity this long


@dataclass
class HarnessOptions:
    """Everything a harness run needs; defaults as ``dcdc-sitl``."""
    vehicles: int = 1                 # number of vehicles N
    host: str = "127.0.0.1"           # where the ground station listens
    port: int = 14540                 # vehicle i sends to port + i (link k to port + k when shared)
    shared_port: bool = False         # one socket per link of up to per_link vehicles
    per_link: int = 250               # vehicles per link; system ids 1..per_link on each
    bind_host: str = "127.0.0.1"      # local address of the vehicles' sockets
    local_port: int = 0               # first local port (vehicle/link k binds local_port + k); 0 = any
    autopilot: str = "px4"            # px4 | ardupilot (HEARTBEAT autopilot, modes, takeoff rules)
    rate_hz: float = 500.0            # physics rate
    tick_s: float = 0.01              # simulated time between batched physics calls (a lockstep round)
    speed: float = 1.0                # simulated seconds per wall second (inf: lockstep as fast as it goes)
    lockstep: bool = False            # advance only as fast as the ground station answers TIMESYNC
    vehicle_clock_rate: float = 1.0   # the vehicles' clock (time_boot_ms) against simulated time
    settle_s: float | None = None     # estimator settle time before arming; None: SETTLE_S[autopilot]
    logic_hz: float = 20.0            # mode logic and failsafe checks
    telemetry_hz: float = 30.0        # position, attitude and target echo rate
    spawns: np.ndarray | None = None  # (N, 3) ENU spawn points; default a 3 m grid
    spacing_m: float = 3.0            # default grid spacing
    ground_z: float = 0.0             # ENU height of the ground
    shared_origin: bool = False       # every LOCAL_NED origin at the geodetic reference
    reference: tuple = DEFAULT_REFERENCE  # lat, lon (deg), alt (m AMSL) of ENU (0, 0, 0)
    signing_key: bytes | None = None  # 32 bytes: sign outgoing, reject unsigned/bad/replayed
    loss: float = 0.0                 # probability of dropping a datagram (each direction)
    delay_s: float = 0.0              # added latency (each direction)
    jitter_s: float = 0.0             # uniform extra latency in [0, jitter_s]
    reorder: float = 0.0              # probability a datagram is held back 5-25 ms (overtaken)
    seed: int = 0                     # fault injection randomness
    # Faults. A silenced vehicle's link is cut both ways (nothing it sends
    # leaves, nothing sent to it arrives) while its autopilot runs on (its
    # failsafes: PX4's offboard loss, ArduPilot GUIDED's GUID_TIMEOUT).
    silence: dict = field(default_factory=dict)   # index -> time s: silent from then on
    loss_bursts: list = field(default_factory=list)  # (index, time s, duration s): silent meanwhile
    rotor_failures: list = field(default_factory=list)  # (index, rotor, time s)
    # (index, (dx, dy, dz) m ENU, time s): for push_s what the vehicle's
    # controller tracks is moved by the offset, then back (a gust that pushes
    # it off its path; the vehicle bank has no external-force input).
    pushes: list = field(default_factory=list)
    push_s: float = 1.0
    params: dict = field(default_factory=dict)    # autopilot parameter -> value, every vehicle
    layout: str | None = None         # rotor layout of the vehicle bank (None: the profile's)
    # The vehicles' body and autopilot (dcdc.profiles): a profile name, or a
    # dcdc.profiles.Profile (a scenario's [vehicle] table); None: the
    # autopilot's own profile (px4 -> "px4", ardupilot -> "ardupilot").
    profile: object = None
    first_index: int = 0              # team index of this process's first vehicle (--processes)
    # The truth log (dcdc-sitl --log): every vehicle's true state, not its
    # telemetry, every 1 / truth_rate_hz simulated seconds, written as .npz
    # when the harness closes (TruthLog). None: no log.
    truth_log: str | None = None
    truth_rate_hz: float = 50.0

    def check(self) -> str | None:
        """None when usable, else what is wrong."""
        if self.vehicles < 1:
            return f"vehicles must be >= 1, got {self.vehicles}"
        if not 1 <= self.per_link <= 250:
            return f"per_link must be 1..250, got {self.per_link}"
        if not self.shared_port and self.vehicles > 250 and self.per_link != 250:
            return "per_link only applies with shared_port"
        links = self.num_links
        if not self.shared_port and self.first_index + self.vehicles > 250:
            return (f"{self.first_index + self.vehicles} vehicles need shared ports (system ids "
                    f"are 1..250 and vehicles above 9 share a port): use shared_port")
        top = self.port + (links - 1 if self.shared_port else
                           min(self.first_index + self.vehicles - 1, PX4_LAST_OWN_PORT))
        if not 1 <= self.port <= 65535 or top > 65535:
            return f"ports {self.port}..{top} are outside 1..65535"
        if self.autopilot not in ("px4", "ardupilot"):
            return f"autopilot must be px4 or ardupilot, got {self.autopilot!r}"
        if isinstance(self.profile, str) and self.profile not in ("paper", "px4", "ardupilot"):
            return f"vehicle profile must be paper, px4 or ardupilot, got {self.profile!r}"
        if self.settle_s is not None and not 0 <= self.settle_s <= 600:
            return f"settle time must be in [0, 600] s, got {self.settle_s:g}"
        if not (0.01 <= self.speed <= 1000 or (self.lockstep and self.speed == math.inf)):
            return (f"speed must be in [0.01, 1000] (or unlimited with lockstep), "
                    f"got {self.speed:g}")
        if not 0.5 <= self.vehicle_clock_rate <= 2.0:
            return f"vehicle clock rate must be in [0.5, 2], got {self.vehicle_clock_rate:g}"
        if not 0.001 <= self.tick_s <= 0.1:
            return f"tick must be in [0.001, 0.1] s, got {self.tick_s:g}"
        if not self.rate_hz >= 50:
            return f"physics rate must be >= 50 Hz, got {self.rate_hz:g}"
        if not 0 < self.telemetry_hz <= 250:
            return f"telemetry rate must be in (0, 250] Hz, got {self.telemetry_hz:g}"
        for name in ("loss", "reorder"):
            if not 0 <= getattr(self, name) < 1:
                return f"{name} must be in [0, 1), got {getattr(self, name):g}"
        if self.delay_s < 0 or self.jitter_s < 0:
            return "delay and jitter must be >= 0"
        if self.spawns is not None and np.shape(self.spawns) != (self.vehicles, 3):
            return f"spawns must be ({self.vehicles}, 3), got {np.shape(self.spawns)}"
        for i, t, d in self.loss_bursts:
            if not (0 <= i < self.vehicles and t >= 0 and d > 0):
                return f"loss burst ({i + 1}, {t:g} s, {d:g} s): vehicle 1..{self.vehicles}, time >= 0, duration > 0"
        for i, offset, t in self.pushes:
            if not (0 <= i < self.vehicles and t >= 0 and np.all(np.isfinite(offset))
                    and np.shape(offset) == (3,)):
                return f"push of vehicle {i + 1}: needs 3 finite offsets (m) and a time >= 0"
        if not 0 < self.push_s <= 60:
            return f"push duration must be in (0, 60] s, got {self.push_s:g}"
        if self.signing_key is not None and len(self.signing_key) != 32:
            return "signing key must be 32 bytes"
        if self.first_index < 0 or (self.shared_port and self.first_index % self.per_link):
            return "first_index must start a link"
        if self.truth_log is not None:
            every = self.rate_hz / self.truth_rate_hz if self.truth_rate_hz > 0 else math.nan
            if not (self.truth_rate_hz > 0 and abs(every - round(every)) < 1e-9 and round(every) >= 1):
                return (f"truth log rate must divide the physics rate {self.rate_hz:g} Hz, "
                        f"got {self.truth_rate_hz:g} Hz")
        return None

    @property
    def first_link(self) -> int:
        """Team-wide number of this process's first link (its port offset)."""
        return self.first_index // self.per_link if self.shared_port else self.first_index

    @property
    def num_links(self) -> int:
        return -(-self.vehicles // self.per_link) if self.shared_port else self.vehicles


class _Link:
    __slots__ = ("index", "sock", "dest", "peer", "decoder", "signing", "vehicles", "by_sysid",
                 "outbox", "rng_in", "rng_out")

    def __init__(self, index, sock, dest, signing):
        self.index, self.sock, self.dest, self.peer = index, sock, dest, dest
        self.outbox = Outbox()
        self.signing = signing
        # Setpoints come as raw frames and are decoded and checked many at once.
        self.decoder = Decoder(Signing(signing.key) if signing is not None else None,
                               raw=frozenset({SETPOINT.id}))
        self.vehicles: list[int] = []
        self.by_sysid: dict[int, int] = {}
        # Faults draw from the link's own generators, one per direction: a
        # link's datagrams arrive in order, so a lossy lockstep flight is the
        # same whatever order the sockets are read in.
        self.rng_in = self.rng_out = None


def _int(value: float, bits: int) -> int:
    """A field of a MAVLink integer type: rounded, clamped to its range (a
    diverged vehicle must not stop the harness), 0 when not finite."""
    if not math.isfinite(value):
        return 0
    lo, hi = (0, (1 << bits) - 1) if bits == 16 else (-(1 << bits), (1 << bits) - 1)
    return min(hi, max(lo, int(round(value))))


def _ints(values: np.ndarray, bits: int) -> np.ndarray:
    """:func:`_int` of every element (int64)."""
    lo, hi = (0, (1 << bits) - 1) if bits == 16 else (-(1 << bits), (1 << bits) - 1)
    v = np.where(np.isfinite(values), values, 0.0)
    return np.clip(np.rint(v), lo, hi).astype(np.int64)


class _SetpointDatagram(NamedTuple):
    """A datagram of setpoints alone (Decoder.whole), queued whole: read with the round's others."""
    link: object
    data: bytes
    now: float


def _is_timesync_datagram(data: bytes) -> bool:
    """One MAVLink 2 TIMESYNC frame alone in a datagram (the lockstep clock's)."""
    return (len(data) >= 12 and data[0] == 0xFD and data[7:10] == b"\x6f\x00\x00"
            and len(data) == 12 + data[1] + (13 if data[2] & 1 else 0))


def grid_spawns(n: int, spacing_m: float, ground_z: float = 0.0) -> np.ndarray:
    """n points on a square grid centred on the origin, on the ground."""
    side = int(math.ceil(math.sqrt(n)))
    k = np.arange(n)
    xy = np.stack([k % side, k // side], axis=1) * spacing_m
    xy = xy - (side - 1) * spacing_m / 2
    return np.column_stack([xy, np.full(n, ground_z)])


def _qmul(a, b):
    w1, x1, y1, z1 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    w2, x2, y2, z2 = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2],
                    axis=-1)


_Q_NED_ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
_Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def quaternion_enu_flu_to_ned_frd(q_wxyz):
    """(..., 4) body FLU -> ENU quaternions to body FRD -> NED (MAVLink's)."""
    q = _qmul(_qmul(np.broadcast_to(_Q_NED_ENU, np.shape(q_wxyz)), q_wxyz),
              np.broadcast_to(_Q_FLU_FRD, np.shape(q_wxyz)))
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def yaw_from_quaternion(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class _TelemetryCache:
    """The bank's state converted for every vehicle at once, on first use:
    LOCAL_NED positions and velocities, geodetic positions, FRD->NED
    quaternions and FRD body rates, as Python lists."""

    def __init__(self, harness):
        self.h = harness

    def __getattr__(self, name):
        h, st = self.h, self.h.state
        if name in ("local", "vel"):
            self.local = ((st["position"] - h.origins)[:, [1, 0, 2]] * [1.0, 1.0, -1.0]).tolist()
            self.vel = (st["velocity"][:, [1, 0, 2]] * [1.0, 1.0, -1.0]).tolist()
        elif name == "geo":
            lla = h.geo.enu_to_geodetic(st["position"])
            rel = st["position"][:, 2] - h.homes_z
            hdg = np.degrees(math.pi / 2 - h.yaw) % 360.0
            self.geo = np.column_stack([lla, rel, hdg]).tolist()
        elif name in ("quat", "rates"):
            self.quat = quaternion_enu_flu_to_ned_frd(st["quaternion"]).tolist()
            self.rates = (st["angular_velocity"] * [1.0, -1.0, -1.0]).tolist()
        else:
            raise AttributeError(name)
        return getattr(self, name)


class TruthLog:
    """Every vehicle's true state every `every` physics steps, from the
    bank itself (not the telemetry, which a silenced or lossy vehicle does
    not send), for tests and analysis that measure what no link reported.

    The file (np.savez): ``t`` (T,) simulated s; ``position`` and
    ``velocity`` (T, N, 3) ENU m and m/s; ``armed`` (T, N) bool; ``sysid``
    (N,) the vehicles' system ids; ``rate_hz``."""

    def __init__(self, path: str, every: int, rate_hz: float, sysids: list[int]):
        self.path, self.every, self.rate_hz, self.sysids = path, every, rate_hz, sysids
        self.t: list[float] = []
        self.position: list[np.ndarray] = []
        self.velocity: list[np.ndarray] = []
        self.armed: list[np.ndarray] = []

    def record(self, step: int, state: dict, armed: np.ndarray) -> None:
        self.t.append(step / self.rate_hz)
        self.position.append(np.array(state["position"], dtype=float))
        self.velocity.append(np.array(state["velocity"], dtype=float))
        self.armed.append(np.array(armed, dtype=bool))

    def write(self) -> None:
        n = len(self.sysids)
        np.savez(self.path, t=np.array(self.t), position=np.array(self.position).reshape(-1, n, 3),
                 velocity=np.array(self.velocity).reshape(-1, n, 3),
                 armed=np.array(self.armed).reshape(-1, n), sysid=np.array(self.sysids),
                 rate_hz=self.rate_hz * 1.0 / self.every)


class Harness:
    def __init__(self, options: HarnessOptions, bank=None, log=None):
        problem = options.check()
        if problem:
            raise ValueError(problem)
        self.options = options
        self._bank = bank
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.vehicles: list[Vehicle] = []
        self.links: list[_Link] = []
        self.stats: Counter[str] = Counter()
        self._stop = threading.Event()
        self._started = False

    # --------------------------------------------------------------- set-up
    def vehicle_profile(self):
        """The dcdc.profiles.Profile the vehicles fly."""
        from dcdc import profiles
        p = self.options.profile
        if p is None:
            p = self.options.autopilot
        return profiles.profile(p) if isinstance(p, str) else p

    def start(self) -> None:
        o = self.options
        n = o.vehicles
        table = PX4_PARAMS if o.autopilot == "px4" else APM_PARAMS
        for name, value in o.params.items():  # before any socket is opened
            if name not in table:
                raise ValueError(f"parameter {name} is not one of the {o.autopilot} vehicles' "
                                 f"({', '.join(table)})")
            _, _, lo, hi = table[name]
            if not lo <= value <= hi:
                raise ValueError(f"parameter {name} = {value:g} is outside [{lo:g}, {hi:g}]")
        self.geo = GeoReference(*o.reference)
        spawns = np.asarray(o.spawns, dtype=float) if o.spawns is not None else grid_spawns(
            n, o.spacing_m, o.ground_z)
        self.spawns = spawns
        if self._bank is None:
            try:
                from dcdc._core import VehicleBank
            except ImportError:
                raise RuntimeError("dcdc.VehicleBank is missing: this dcdc build has no vehicle "
                                   "simulator (issue 5); rebuild from a tree that has it") from None
            self._bank = VehicleBank(n, rate_hz=o.rate_hz, layout=o.layout, ground_z=o.ground_z,
                                     **self.vehicle_profile().bank_kwargs())
        self.bank = self._bank
        self.bank.set_positions(spawns)
        self.rng = np.random.default_rng(o.seed)
        self.clock = SimClock(o.speed, o.lockstep, o.vehicle_clock_rate)
        self._engaged = False        # lockstep: a ground station answers the rounds' TIMESYNC
        self._awaiting = None        # lockstep: ts1 (ns) of the round's unanswered request
        self._awaiting_wall = 0.0
        self._resends = 0            # lockstep: requests sent again this round
        self._answered = False       # lockstep: a ground station has answered once
        self._sent_marks: set[int] = set()
        key = o.signing_key
        self.selector = selectors.DefaultSelector()
        autopilot = ap.AUTOPILOT_PX4 if o.autopilot == "px4" else ap.AUTOPILOT_ARDUPILOT
        for k in range(o.num_links):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
            sock.bind((o.bind_host, o.local_port + o.first_link + k if o.local_port else 0))
            sock.setblocking(False)
            offset = o.first_link + k if o.shared_port else min(o.first_index + k, PX4_LAST_OWN_PORT)
            link = _Link(k, sock, (o.host, o.port + offset),
                         Signing(key, link_id=0) if key else None)
            link.rng_in = np.random.default_rng([o.seed, o.first_link + k, 0])
            link.rng_out = np.random.default_rng([o.seed, o.first_link + k, 1])
            self.links.append(link)
            self.selector.register(sock, selectors.EVENT_READ, link)
        senders = []  # each vehicle's (system id, component, signing): self.packers
        self.vehicle_link = np.zeros(n, dtype=int)
        self.fleet = FleetState(n)  # the vehicles' modes and targets, a row each
        self.index_of = np.full((o.num_links, 256), -1, dtype=np.int64)  # link, system id -> vehicle
        for i in range(n):
            k = i // o.per_link if o.shared_port else i
            g = o.first_index + i
            sysid = g % o.per_link + 1 if o.shared_port else g % 250 + 1
            link = self.links[k]
            link.vehicles.append(i)
            link.by_sysid[sysid] = i
            self.index_of[k, sysid] = i
            self.vehicle_link[i] = k
            origin = np.zeros(3) if o.shared_origin else spawns[i]
            v = Vehicle(i, sysid, autopilot, spawns[i], origin, o.ground_z,
                        (lambda msg, i=i: self._send(i, msg)), self.geo,
                        settle_s=SETTLE_S[o.autopilot] if o.settle_s is None else o.settle_s,
                        fleet=self.fleet, row=i)
            self.vehicles.append(v)
            senders.append((sysid, 1, link.signing))
        self.packers = Packers(senders)  # one sequence number each, all in one array
        self._packer = [self.packers[i] for i in range(n)]  # (each one's, as a list: one at a time)
        self.sp_pos = spawns.copy()
        self.sp_vel = np.full((n, 3), np.nan)
        self.sp_acc = np.full((n, 3), np.nan)
        self.sp_yaw = np.zeros(n)
        self.armed = np.zeros(n, dtype=bool)
        self.truth = None
        if o.truth_log is not None:
            self.truth = TruthLog(o.truth_log, round(o.rate_hz / o.truth_rate_hz), o.rate_hz,
                                  [v.sysid for v in self.vehicles])
            self.truth.record(0, self.bank.state(), self.armed)
        self.sp_traj = np.zeros(n, dtype=bool)
        self.sp_time = np.zeros(n)
        self.intervals = np.empty((n, len(STREAMS)))
        for k, mid in enumerate(_STREAM_IDS):
            self.intervals[:, k] = self._default_interval(mid)
        # Spread the vehicles' streams over their periods (not all in one burst).
        phase = self.rng.uniform(0.0, 1.0, self.intervals.shape) * np.where(
            np.isfinite(self.intervals), self.intervals, 0.0)
        self.next_due = np.where(np.isfinite(self.intervals), phase, math.inf)
        self.origins = np.array([v.origin_enu for v in self.vehicles])
        self._px4 = np.array([v.px4 for v in self.vehicles], dtype=bool)
        self._settle_s = np.array([v.settle_s for v in self.vehicles])  # (Vehicle.settled)
        self._pending_setpoints: list = []  # (vehicle index, SET_POSITION_TARGET payload)
        self.homes_z = np.array([v.home_enu[2] for v in self.vehicles])
        self.yaw = np.zeros(n)
        self._diverged = np.zeros(n, dtype=bool)
        self.steps_done = 0
        self.state = self.bank.state()
        self._queue: list = []  # delayed datagrams: (release, seq, kind, link, data, addr)
        self._queue_seq = 0
        self._last_logic = 0.0
        # Link events (time, vehicle, silent or not), in time order.
        self._link_events = sorted([(t, i, True) for i, t in o.silence.items()]
                                   + [(t, i, True) for i, t, d in o.loss_bursts]
                                   + [(t + d, i, False) for i, t, d in o.loss_bursts])
        self._rotor_failures = sorted(o.rotor_failures, key=lambda f: f[2])
        self._pushes = [(i, np.asarray(d, dtype=float), t) for i, d, t in o.pushes]
        for name, value in o.params.items():
            for v in self.vehicles:
                ptype = v.param_spec[name][0]
                v.params[name] = int(value) if ptype == PARAM_INT32 else float(value)
                v._params_changed()
        self._started = True
        if o.autopilot == "px4":  # PX4 announces its home; ArduPilot waits to be asked
            for i in range(n):
                self._send(i, self.vehicles[i].home_position())
        if o.lockstep:
            # Simulated time stays at 0 until a ground station answers: every
            # lockstep flight starts from the same state at the same time.
            self._engaged = True
            self._heartbeats()
            self._flush()
            self._mark(0.0)

    def _default_interval(self, mid: int) -> float:
        """What a stream runs at unasked (and after SET_MESSAGE_INTERVAL 0):
        PX4's onboard link streams; ArduPilot sends only HEARTBEAT until a
        ground station asks (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM)."""
        if self.options.autopilot == "ardupilot" and mid != 0:
            return math.inf
        d = STREAMS[mid]
        return 1.0 / self.options.telemetry_hz if d is None else d

    def ready_line(self) -> str:
        o = self.options
        n = o.vehicles
        if o.shared_port:
            ports = f"{o.port}" if o.num_links == 1 else f"{o.port}..{o.port + o.num_links - 1}"
            where = f"shared port{'s' if o.num_links > 1 else ''} {o.host}:{ports} " \
                    f"({o.num_links} link{'s' if o.num_links > 1 else ''})"
        else:
            top = o.port + min(n - 1, PX4_LAST_OWN_PORT)
            where = f"{o.host}:{o.port}..{top}" if n > 1 else f"{o.host}:{o.port}"
            if n > PX4_LAST_OWN_PORT + 1:
                where += f" (vehicles {PX4_LAST_OWN_PORT + 1}..{n} all to {top}, as PX4)"
        sysids = f"1..{min(n, o.per_link if o.shared_port else 250)}"
        return (f"ready: {n} vehicle{'s' if n > 1 else ''} ({o.autopilot}, "
                f"{self.vehicle_profile().name} profile), system ids {sysids}, "
                f"sending to {where}, physics {o.rate_hz:g} Hz, telemetry {o.telemetry_hz:g} Hz"
                f"{', signed' if o.signing_key else ''}, clock "
                + ("lockstep" + (f" (at most {o.speed:g}x)" if math.isfinite(o.speed) else "")
                   if o.lockstep else f"{o.speed:g}x wall"))

    def now(self) -> float:
        """Simulated seconds since start."""
        return self.clock.t

    # ------------------------------------------------------------ sending
    def _send(self, i: int, msg) -> None:
        if self._is_silent(i):
            return
        data = self._packer[i].pack(msg)
        link = self.links[self.vehicle_link[i]]
        self._emit(link, data)

    def _is_silent(self, i: int) -> bool:
        return self.vehicles[i].silent if self.vehicles else False

    def _emit(self, link: _Link, data: bytes) -> None:
        link.outbox.add(data)

    def _flush(self) -> None:
        """Send each link's queued frames, several per datagram (up to
        MAX_DATAGRAM bytes, as PX4 fills its UDP packets); faults apply per
        datagram."""
        o = self.options
        for link in self.links:
            for data in link.outbox.datagrams(MAX_DATAGRAM):
                if o.loss and link.rng_out.random() < o.loss:
                    self.stats["dropped_out"] += 1
                    continue
                delay = self._fault_delay(link.rng_out)
                if delay > 0:
                    self._push(delay, "out", link, data, link.peer)
                else:
                    self._sendto(link, data, link.peer)

    def _sendto(self, link, data, addr) -> None:
        try:
            link.sock.sendto(data, addr)
            self.stats["datagrams_out"] += 1
        except BlockingIOError:
            self.stats["send_buffer_full"] += 1
        except OSError:
            self.stats["send_errors"] += 1

    def _fault_delay(self, rng) -> float:
        o = self.options
        delay = o.delay_s
        if o.jitter_s:
            delay += rng.random() * o.jitter_s
        if o.reorder and rng.random() < o.reorder:
            delay += 0.005 + 0.02 * rng.random()
        return delay

    def _push(self, delay, kind, link, data, addr) -> None:
        self._queue_seq += 1
        heapq.heappush(self._queue, (self.now() + delay, self._queue_seq, kind, link.index, data,
                                     addr))

    # ------------------------------------------------------------ receiving
    def _receive(self, link: _Link, data: bytes, addr) -> None:
        now = self.now()
        if link.decoder.whole(data, SETPOINT):  # a datagram of setpoints and nothing else
            link.peer = addr
            self._pending_setpoints.append(_SetpointDatagram(link, data, now))
            return
        msgs = link.decoder.decode(data)
        if not msgs:
            return
        link.peer = addr
        for msg in msgs:
            mid = msg.get_msgId()
            if mid == SETPOINT.id:  # a RawFrame: decoded with the others, in order (below)
                self._pending_setpoints += self._queued(link, msg.payload, now)
                continue
            if self._pending_setpoints:  # what came before this message is applied before it
                self._apply_setpoints()
            if mid == 111:
                self._timesync(link, msg, now)
                continue
            target = getattr(msg, "target_system", None)
            comp = getattr(msg, "target_component", 0)
            if target is None or comp not in (0, 1):
                continue
            for i in self._targets(link, target):
                v = self.vehicles[i]
                if v.silent:
                    continue
                v.handle(msg, now, self.state["position"][i], float(self.yaw[i]),
                         bool(self.state["on_ground"][i]), self)
                self._refresh(i, now, 0.0)

    def _queued(self, link: _Link, payload: bytes, now: float) -> list:
        """What one SET_POSITION_TARGET_LOCAL_NED payload (as received:
        trailing zeros trimmed) queues for _apply_setpoints: (vehicle,
        payload, time) for each vehicle it is for."""
        fields = payload if len(payload) >= 52 else payload.ljust(52, b"\0")
        target, comp = fields[50], fields[51]
        if comp not in (0, 1):
            return []
        return [(i, payload, now) for i in self._targets(link, target) if not self.fleet.silent[i]]

    def _targets(self, link, target: int):
        """The vehicles a message for system `target` on `link` is for:
        every one of the link's for 0 (broadcast), none for an unknown id
        (counted as unknown_target)."""
        if target == 0:
            return link.vehicles
        i = link.by_sysid.get(target)
        if i is None:
            self.stats["unknown_target"] += 1
            return ()
        return (i,)

    def _apply_setpoints(self) -> None:
        """The setpoints received since the last call, decoded and checked at
        once (vehicle.check_setpoints), each at the time it arrived, in the
        order they came: as Vehicle.handle takes them one at a time.

        They wait here until something could see them: before the next other
        message is handled (in a datagram or after it), and before the
        physics (:meth:`_advance`). Nothing else reads a vehicle's target,
        and the bank's state does not change while they wait, so applying a
        lockstep round's thousand setpoints at once is applying each as it
        came — in one call instead of one per datagram."""
        pending = self._pending_setpoints
        if not pending:
            return
        self._pending_setpoints = []
        if len(pending) < BATCH_MIN and not any(type(p) is _SetpointDatagram for p in pending):
            for i, payload, now in pending:
                v = self.vehicles[i]
                v.handle(_SETPOINT_RECORD.from_raw(RawFrame(SETPOINT.id, 255, 0, payload)), now,
                         self.state["position"][i], float(self.yaw[i]),
                         bool(self.state["on_ground"][i]), self)
            idx = np.array([i for i, _, _ in pending])
            nows = np.array([now for _, _, now in pending])
        else:
            rows, idx, nows = self._setpoint_arrays(pending)
            pos = self.state["position"][idx]
            checked = check_setpoints(rows, self._px4[idx], pos, self.yaw[idx], self.origins[idx])
            take_setpoints(self.vehicles, idx, checked, nows, pos)
        # What each vehicle tracks now, once (at its last setpoint's time: a refresh
        # reads only its own vehicle, so the last is all that stays).
        who, last = np.unique(idx[::-1], return_index=True)
        self._refresh_many(who, nows[::-1][last], 0.0)

    def _setpoint_arrays(self, pending: list):
        """Queued setpoints — (vehicle, payload, time) one at a time, and
        _SetpointDatagram — as (rows (M,) SETPOINT_DTYPE, vehicles (M,),
        times (M,)), in order. The datagrams next to each other are read at
        once: each setpoint for one known vehicle of its link (else all of
        them as _setpoint takes one: broadcast, unknown, other components)."""
        size = SETPOINT_DTYPE.itemsize
        rows, idx, nows, single, run = [], [], [], [], []

        def flush_single():
            if single:
                rows.append(np.frombuffer(b"".join(p.ljust(size, b"\0") for _, p, _ in single),
                                          SETPOINT_DTYPE))
                idx.append(np.array([i for i, _, _ in single], dtype=np.int64))
                nows.append(np.array([t for _, _, t in single]))
                single.clear()

        def flush_run():
            if not run:
                return
            frames = rows_of([d.data for d in run], SETPOINT)
            counts = [len(d.data) // frames.itemsize for d in run]
            link = np.repeat([d.link.index for d in run], counts)
            vehicle = self.index_of[link, frames["target_system"]]
            if np.any(vehicle < 0) or np.any(frames["target_component"] > 1):
                width = frames.itemsize
                for d in run:
                    for k in range(len(d.data) // width):
                        single.extend(self._queued(d.link, d.data[k * width + 10:(k + 1) * width - 2],
                                                   d.now))
                flush_single()
            else:
                keep = ~self.fleet.silent[vehicle]
                rows.append(frames[keep][list(SETPOINT_DTYPE.names)].astype(SETPOINT_DTYPE))
                idx.append(vehicle[keep])
                nows.append(np.repeat([d.now for d in run], counts)[keep])
            run.clear()

        for item in pending:
            if type(item) is _SetpointDatagram:
                flush_single()
                run.append(item)
            else:
                flush_run()
                single.append(item)
        flush_run()
        flush_single()
        return np.concatenate(rows), np.concatenate(idx), np.concatenate(nows)

    def _drain(self, link: _Link) -> None:
        o = self.options
        for _ in range(512):
            try:
                data, addr = link.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from a previous send, on Linux
                self.stats["recv_errors"] += 1
                continue
            self.stats["datagrams_in"] += 1
            if o.lockstep and _is_timesync_datagram(data):
                self._receive(link, data, addr)  # the lockstep clock, not the vehicles' link
                continue
            if o.loss and link.rng_in.random() < o.loss:
                self.stats["dropped_in"] += 1
                continue
            delay = self._fault_delay(link.rng_in)
            if delay > 0:
                self._push(delay, "in", link, data, addr)
            else:
                self._receive(link, data, addr)

    # ----------------------------------------------------- vehicles, physics
    def _refresh(self, i: int, now: float, dt: float) -> None:
        self._refresh_many([i], [now], dt)

    def _refresh_many(self, indices, nows, dt: float) -> None:
        """What the bank's controller tracks, for vehicles `indices` (each at
        its time in `nows`; a landing one's descent advanced by dt), written
        to the setpoint arrays at once (FleetState.tracked)."""
        idx = np.asarray(indices, dtype=np.int64)
        if not len(idx):
            return
        nows = np.broadcast_to(np.asarray(nows, dtype=float), idx.shape)
        pos, on_ground = self.state["position"][idx], self.state["on_ground"]
        p, vel, acc, y = self.fleet.tracked(idx, nows, pos, self.yaw[idx], dt)
        for i, offset, t in self._pushes:
            rows = np.flatnonzero((idx == i) & (nows >= t) & (nows < t + self.options.push_s))
            p[rows] += offset
        f = self.fleet
        # A position + velocity target is a trajectory sample: its position
        # advances along the velocity (and acceleration) until the next one.
        b = f.behaviour[idx]
        traj = f.has_target[idx] & f.use_p[idx] & f.use_v[idx] & (
            (b == BEHAVIOURS.index("offboard")) | ((b == BEHAVIOURS.index("guided")) & f.airborne[idx]))
        self.sp_pos[idx], self.sp_vel[idx], self.sp_acc[idx] = p, vel, acc
        # Yaw is locked on the ground, as PX4 does until take-off (the vehicle
        # bank also does not lift off while asked to yaw on the ground).
        self.sp_yaw[idx] = np.where(on_ground[idx], math.nan, y)
        # A braking profile (PX4's Hold from motion) is a trajectory sample of now.
        braking = f.armed[idx] & ~traj & ~np.isnan(f.brake_s[idx])
        self.armed[idx], self.sp_traj[idx] = f.armed[idx], traj | braking
        self.sp_time[idx] = np.where(f.has_target[idx] & ~braking, f.target_s[idx], nows)

    def _logic(self, now: float) -> None:
        dt = now - self._last_logic
        self._last_logic = now
        st = self.state
        yaws = self.yaw
        updated = np.arange(len(self.vehicles))  # silent ones too: only their link is cut
        # Most vehicles have nothing to decide (FleetState.quiet); the others in turn.
        busy = self.fleet.quiet(now, updated, st["position"][updated], st["on_ground"][updated])
        for i in updated[busy].tolist():
            self.vehicles[i].update(now, st["position"][i], st["velocity"][i], float(yaws[i]),
                                    bool(st["on_ground"][i]))
        self._refresh_many(updated, now, dt)
        while self._link_events and self._link_events[0][0] <= now:
            _, i, silent = self._link_events.pop(0)
            self.vehicles[i].silent = silent
            self.log(f"dcdc-sitl: vehicle {self.vehicles[i].sysid} (index {i}) "
                     f"{'link cut' if silent else 'link back'} at {now:.1f} s")
        while self._rotor_failures and self._rotor_failures[0][2] <= now:
            i, rotor, _ = self._rotor_failures.pop(0)
            self.bank.fail_rotor(i, rotor)
            self.log(f"dcdc-sitl: vehicle index {i} loses rotor {rotor} at {now:.1f} s")

    def _physics(self, now: float) -> None:
        o = self.options
        # Whole physics steps up to simulated time `now` (the clock caps how far
        # a late loop catches up; see dcdc_sitl.clock).
        due = int(now * o.rate_hz + 1e-6) - self.steps_done
        if due <= 0:
            return
        self.bank.set_armed(self.armed)
        position = self.sp_pos
        velocity = self.sp_vel
        if self.sp_traj.any():
            # (keep_s: MAX_EXTRAPOLATION_S for PX4, GUID_TIMEOUT for ArduPilot.)
            age = np.where(self.sp_traj, np.clip(now - self.sp_time, 0.0, self.fleet.keep_s),
                           0.0)[:, None]
            acc = np.nan_to_num(self.sp_acc)
            position = self.sp_pos + np.nan_to_num(self.sp_vel) * age + 0.5 * acc * age**2
            # ArduPilot integrates its target's velocity along the acceleration too.
            velocity = np.where((self.sp_traj & ~self._px4)[:, None] & ~np.isnan(self.sp_vel),
                                self.sp_vel + acc * age, self.sp_vel)
        self.bank.set_setpoints(position, velocity, self.sp_acc, self.sp_yaw)
        if self.truth is None:
            self.bank.step(due / o.rate_hz)
            self.steps_done += due
        else:  # the same steps, cut at the truth log's instants (the bank's steps are fixed)
            target = self.steps_done + due
            while self.steps_done < target:
                chunk = min(target, (self.steps_done // self.truth.every + 1) * self.truth.every) \
                    - self.steps_done
                self.bank.step(chunk / o.rate_hz)
                self.steps_done += chunk
                if self.steps_done % self.truth.every == 0:
                    self.truth.record(self.steps_done, self.bank.state(), self.armed)
        self.stats["physics_calls"] += 1
        self.state = self.bank.state()
        self.yaw = yaw_from_quaternion(self.state["quaternion"])
        wild = ~np.all(np.isfinite(self.state["position"]), axis=1) | (
            np.max(np.abs(self.state["velocity"]), axis=1) > 100.0)
        if wild.any():
            for i in np.nonzero(wild & ~self._diverged)[0].tolist():
                v = self.vehicles[i]
                self.log(f"dcdc-sitl: vehicle {v.sysid} (index {v.index + o.first_index}) "
                         f"diverged at {now:.1f} s: position {self.state['position'][i].tolist()}, "
                         f"velocity {self.state['velocity'][i].tolist()}, mode {v.mode_label()}")
            self._diverged |= wild

    def _telemetry(self, now: float) -> None:
        due = self.next_due <= now
        if not due.any():
            return
        rows, cols = np.nonzero(due)
        late = self.next_due[rows, cols] + self.intervals[rows, cols] < now
        self.next_due[rows, cols] = np.where(late, now, self.next_due[rows, cols]) + \
            self.intervals[rows, cols]
        keep = ~self.fleet.silent[rows]
        rows, cols = rows[keep], cols[keep]
        mids = np.asarray(_STREAM_IDS)[cols]
        batched = np.isin(mids, list(_BATCHED))  # (those of few vehicles go one at a time too)
        # One at a time: the rare streams and those that need a vehicle's own state.
        cache = _TelemetryCache(self)
        for i, mid in zip(rows[~batched].tolist(), mids[~batched].tolist()):
            self._send_stream(i, mid, now, cache)
        # Every due vehicle at once: LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
        # ATTITUDE_QUATERNION. Each vehicle's frames keep consecutive sequence
        # numbers in the order they are queued.
        for mid, msgtype in _BATCHED.items():
            idx = rows[mids == mid]
            if len(idx) < BATCH_MIN:
                for i in idx.tolist():
                    self._send_stream(i, mid, now, cache)
                continue
            if mid in (32, 33) and len(idx):  # ArduPilot: no position before its EKF has an origin
                idx = idx[self._px4[idx] | (now >= self._settle_s[idx])]
            elif mid == 85 and len(idx):  # the echo of a target, once there is one
                idx = idx[self.fleet.has_target[idx]]
            if len(idx):
                self._send_batch(idx, msgtype, self._stream_rows(mid, idx, now))
            if mid == 32 and self._engaged and len(idx) >= BATCH_MIN * len(self.links):
                # In lockstep the ground station reads the positions while the
                # rest is framed: the same frames, the round read whole all the
                # same (worth a datagram more per link when each link has many).
                self._flush()

    def _stream_rows(self, mid: int, idx: np.ndarray, now: float) -> np.ndarray:
        """Payload rows of stream `mid` for vehicles `idx` (as _send_stream's
        messages, field for field)."""
        st = self.state
        rows = np.zeros(len(idx), _BATCH_DTYPES[mid])
        rows["time_boot_ms"] = self.clock.vehicle_ms(now)
        vel = st["velocity"][idx][:, [1, 0, 2]] * [1.0, 1.0, -1.0]
        if mid == 32:
            local = (st["position"][idx] - self.origins[idx])[:, [1, 0, 2]] * [1.0, 1.0, -1.0]
            rows["x"], rows["y"], rows["z"] = local.T
            rows["vx"], rows["vy"], rows["vz"] = vel.T
        elif mid == 33:
            lla = self.geo.enu_to_geodetic(st["position"][idx])
            rel = st["position"][idx, 2] - self.homes_z[idx]
            hdg = np.degrees(math.pi / 2 - self.yaw[idx]) % 360.0
            rows["lat"], rows["lon"] = _ints(lla[:, 0] * 1e7, 31), _ints(lla[:, 1] * 1e7, 31)
            rows["alt"], rows["relative_alt"] = _ints(lla[:, 2] * 1000, 31), _ints(rel * 1000, 31)
            rows["vx"], rows["vy"], rows["vz"] = (_ints(vel[:, k] * 100, 15) for k in range(3))
            rows["hdg"] = _ints(hdg * 100, 16) % 36000
        elif mid == 85:  # as Vehicle.position_target
            f = self.fleet
            rows["coordinate_frame"] = ap.FRAME_LOCAL_NED
            rows["type_mask"] = f.target_mask[idx]
            for names, used, values, base in (
                    (("x", "y", "z"), f.use_p[idx], f.target_p[idx], self.origins[idx]),
                    (("vx", "vy", "vz"), f.use_v[idx], f.target_v[idx], 0.0),
                    (("afx", "afy", "afz"), f.use_a[idx], f.target_a[idx], 0.0)):
                enu = np.where(used[:, None], values, 0.0) - base
                ned = np.where(used[:, None], np.column_stack([enu[:, 1], enu[:, 0], -enu[:, 2]]),
                               0.0)  # (an unused field is +0, as in position_target)
                rows[names[0]], rows[names[1]], rows[names[2]] = ned.T
            rows["yaw"] = np.where(f.use_yaw[idx], math.pi / 2 - f.target_yaw[idx], 0.0)
        else:
            q = quaternion_enu_flu_to_ned_frd(st["quaternion"][idx])
            rates = st["angular_velocity"][idx] * [1.0, -1.0, -1.0]
            rows["q1"], rows["q2"], rows["q3"], rows["q4"] = q.T
            rows["rollspeed"], rows["pitchspeed"], rows["yawspeed"] = rates.T
        return rows.view(np.uint8).reshape(len(idx), -1)

    def _send_batch(self, idx: np.ndarray, msgtype, payloads: np.ndarray) -> None:
        """Frames of one message for vehicles idx (rows of payloads), queued on their links."""
        for k, data, lengths in pack_blocks(msgtype.id, msgtype.crc_extra, payloads, self.packers,
                                            idx, groups=self.vehicle_link[idx]):
            self.links[k].outbox.add_block(data, lengths)

    def _send_stream(self, i: int, mid: int, now: float, cache=None) -> bool:
        v = self.vehicles[i]
        cache = cache or _TelemetryCache(self)
        ms = self.clock.vehicle_ms(now)
        mav = v.mav
        if mid == 0:
            msg = v.heartbeat()
        elif mid == 1:
            msg = v.sys_status(now)
        elif mid == 245:
            msg = mav.extended_sys_state_encode(0, v.landed_state(bool(self.state["on_ground"][i])))
        elif mid in (32, 33) and not v.px4 and not v.settled(now):
            return True  # ArduPilot: no local or global position before its EKF has an origin
        elif mid == 32:
            msg = mav.local_position_ned_encode(ms, *cache.local[i], *cache.vel[i])
        elif mid == 33:
            lat, lon, alt, rel, hdg = cache.geo[i]
            vx, vy, vz = cache.vel[i]
            msg = mav.global_position_int_encode(
                ms, _int(lat * 1e7, 31), _int(lon * 1e7, 31), _int(alt * 1000, 31),
                _int(rel * 1000, 31), _int(vx * 100, 15), _int(vy * 100, 15), _int(vz * 100, 15),
                _int(hdg * 100, 16) % 36000)
        elif mid == 31:
            msg = mav.attitude_quaternion_encode(ms, *cache.quat[i], *cache.rates[i])
        elif mid == 30:
            w0, x, y, z = cache.quat[i]
            roll = math.atan2(2 * (w0 * x + y * z), 1 - 2 * (x * x + y * y))
            pitch = math.asin(max(-1.0, min(1.0, 2 * (w0 * y - z * x))))
            yaw = math.atan2(2 * (w0 * z + x * y), 1 - 2 * (y * y + z * z))
            msg = mav.attitude_encode(ms, roll, pitch, yaw, *cache.rates[i])
        elif mid == 85:
            msg = v.position_target(ms)
            if msg is None:
                return True
        elif mid == 242:
            msg = v.home_position()
        elif mid == 148:
            msg = v.autopilot_version()
        else:
            return False
        self._send(i, msg)
        return True

    # the vehicles call these
    def set_interval(self, i: int, mid: int, interval_us: float) -> bool:
        if mid not in STREAMS:
            return False
        k = _STREAM_IDS.index(mid)
        if not math.isfinite(interval_us) or interval_us < -1:
            return False
        if interval_us == -1:
            self.intervals[i, k] = math.inf
        elif interval_us == 0:
            self.intervals[i, k] = self._default_interval(mid)
        else:
            self.intervals[i, k] = max(interval_us / 1e6, 0.004)
        self.next_due[i, k] = self.now()
        return True

    def request_data_stream(self, i: int, stream_id: int, rate_hz: float, start: bool) -> None:
        """ArduPilot's REQUEST_DATA_STREAM: a group of streams at rate_hz (0 or
        start_stop 0: off)."""
        groups = DATA_STREAMS.values() if stream_id == 0 else [DATA_STREAMS.get(stream_id, ())]
        for mids in groups:
            for mid in mids:
                interval = 1e6 / rate_hz if start and rate_hz > 0 else -1
                self.set_interval(i, mid, interval)

    @staticmethod
    def can_send(mid: int) -> bool:
        return mid in STREAMS or mid == 148

    def send_requested(self, i: int, mid: int) -> bool:
        if not self.can_send(mid):
            return False
        return self._send_stream(i, mid, self.now())

    # ------------------------------------------------------------ clocks
    def _timesync(self, link: _Link, msg, now: float) -> None:
        """TIMESYNC: answer a ground station's request from the link's first
        answering vehicle (as PX4 and ArduPilot do); a ground station's
        answer to the lockstep round's request releases the round."""
        if msg.tc1 == 0:
            for i in link.vehicles:
                if not self.vehicles[i].silent:
                    self._send(i, self.vehicles[i].mav.timesync_encode(self.clock.vehicle_ns(now),
                                                                       msg.ts1))
                    break
            return
        if not self.options.lockstep:
            return
        if msg.ts1 == self._awaiting:
            self._awaiting = None
            if not self._answered:
                self._answered = True
                self.log(f"dcdc-sitl: lockstep with the ground station from {self.now():.2f} s")
        elif not self._engaged and msg.ts1 in self._sent_marks:
            self._engaged = True
            self._awaiting = None
            self.log(f"dcdc-sitl: lockstep with the ground station from {self.now():.2f} s")

    def _mark(self, now: float) -> None:
        """Send the round's TIMESYNC request, alone in its datagram and after
        the round's telemetry, from the first vehicle still answering."""
        ts = self.clock.vehicle_ns(now)
        if not self._send_mark(ts):  # nobody answers any more: run on at the free speed
            self._awaiting = None
            time.sleep(self.options.tick_s / self.clock.free_speed)
            return
        self._awaiting = ts if self._engaged else None
        self._awaiting_wall = time.monotonic()
        if not self._engaged:
            self._sent_marks.add(ts)
            if len(self._sent_marks) > 256:
                self._sent_marks = {ts}

    # ------------------------------------------------------------ the loop
    def _advance(self, now: float) -> None:
        """Everything due up to simulated time `now`: the fault queue, the
        physics, mode logic, telemetry; then send."""
        o = self.options
        while self._queue and self._queue[0][0] <= now:
            _, _, kind, k, data, addr = heapq.heappop(self._queue)
            link = self.links[k]
            if kind == "in":
                self._receive(link, data, addr)
            else:
                self._sendto(link, data, addr)
        self._apply_setpoints()
        self._physics(now)
        if now - self._last_logic >= 1.0 / o.logic_hz - 1e-9:
            self._logic(now)
        self._telemetry(now)
        self._flush()

    def run_once(self, max_wait: float | None = None) -> None:
        """One loop iteration: free-running, wait for datagrams until the
        next physics tick, then advance simulated time with the wall clock;
        in lockstep, wait for the ground station's answer to the last round,
        then advance one round."""
        if self._engaged:
            self._lockstep_round()
            return
        o = self.options
        clock = self.clock
        now = self.now()
        wait = o.tick_s / clock.free_speed if max_wait is None else max_wait
        if self._queue:
            wait = min(wait, max(0.0, (self._queue[0][0] - now) / clock.free_speed))
        for key, _ in self.selector.select(max(0.0, wait)):
            self._drain(key.data)
        if self._engaged:  # a ground station answered: the next round waits for it
            clock.rewind_wall()
            return
        now = clock.run_free()
        self._advance(now)
        if o.lockstep:
            self._mark(now)

    def _lockstep_round(self) -> None:
        o = self.options
        if self._awaiting is not None:
            for key, _ in self.selector.select(0.05):
                self._drain(key.data)
            if self._awaiting is not None:
                waited = time.monotonic() - self._awaiting_wall
                if not self._answered:  # nobody yet: keep asking, time stays where it is
                    if waited > RESEND_S * (1 + self._resends):
                        self._resends += 1
                        self._heartbeats()
                        self._flush()
                        self._send_mark(self._awaiting)
                    return
                if waited > DETACH_S:
                    self._engaged = False
                    self._awaiting = None
                    self.clock.rewind_wall()
                    self.log(f"dcdc-sitl: no TIMESYNC answer for {DETACH_S:g} s: running free at "
                             f"{self.now():.2f} s")
                elif waited > RESEND_S * (1 + self._resends):
                    self.stats["lockstep_resends"] += 1
                    self._resends += 1
                    self._send_mark(self._awaiting)
                return
            # Everything the ground station sent before its answer is queued now.
            for link in self.links:
                self._drain(link)
        self._resends = 0
        if math.isfinite(o.speed):
            behind = self._awaiting_wall + o.tick_s / o.speed - time.monotonic()
            if behind > 0:
                time.sleep(behind)
        now = self.clock.step(o.tick_s)
        self.stats["lockstep_rounds"] += 1
        self._advance(now)
        self._mark(now)

    def _heartbeats(self) -> None:
        """Every answering vehicle's HEARTBEAT now (a lockstep harness waiting
        for its first answer is still visible to any ground station)."""
        for i, v in enumerate(self.vehicles):
            if not v.silent:
                self._send(i, v.heartbeat())

    def _send_mark(self, ts: int) -> bool:
        """TIMESYNC request ts (ns) from the first vehicle still answering,
        straight to its link's peer (no outbox, no faults); False if none is."""
        i = next((i for i, v in enumerate(self.vehicles) if not v.silent), None)
        if i is None:
            return False
        link = self.links[self.vehicle_link[i]]
        self._sendto(link, self.packers[i].pack(self.vehicles[i].mav.timesync_encode(0, ts)),
                     link.peer)
        return True

    def step_to(self, t: float) -> None:
        """Advance simulated time to `t` (s) at once, without a ground
        station's clock: scripted runs and tests drive the harness so, with
        deliver() for what a ground station would send."""
        if not self._started:
            self.start()
        now = max(self.clock.t, float(t))
        self.clock.t = now
        self._advance(now)

    def deliver(self, i: int, data: bytes) -> None:
        """A datagram as received on vehicle i's link now (through the same
        decoding, checks and faults as one off the socket, loss aside)."""
        link = self.links[self.vehicle_link[i]]
        self._receive(link, data, link.peer)

    def run(self, duration_s: float | None = None) -> None:
        if not self._started:
            self.start()
        end = None if duration_s is None else self.now() + duration_s  # simulated seconds
        while not self._stop.is_set() and (end is None or self.now() < end):
            self.run_once()

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        if getattr(self, "truth", None) is not None:
            self.truth.write()
            self.truth = None
        for link in self.links:
            try:
                self.selector.unregister(link.sock)
            except (KeyError, ValueError):
                pass
            link.sock.close()
        self.links = []

    # ------------------------------------------------------------ reporting
    def report(self) -> dict:
        """Counters: datagrams, decode problems, rejected setpoints, physics."""
        decode: Counter[str] = Counter()
        bad = 0
        for link in self.links:
            decode.update(link.decoder.stats)
            bad += link.decoder.bad_datagrams
        return {
            "vehicles": self.options.vehicles,
            "datagrams_in": self.stats["datagrams_in"], "datagrams_out": self.stats["datagrams_out"],
            "dropped_in": self.stats["dropped_in"], "dropped_out": self.stats["dropped_out"],
            "bad_datagrams": bad, "decode": dict(decode),
            "setpoints": int(self.fleet.setpoints.sum()) if self._started else 0,
            "setpoints_rejected": sum(v.stats["rejected"] for v in self.vehicles),
            "physics_steps": self.steps_done, "physics_calls": self.stats["physics_calls"],
            "simulated_s": round(self.now(), 3), "slipped_s": round(self.clock.slipped_s, 3),
            "lockstep_rounds": self.stats["lockstep_rounds"],
            "lockstep_resends": self.stats["lockstep_resends"],
            "diverged_vehicles": int(self._diverged.sum()) if self._started else 0,
            "real_time_factor": self.clock.real_time_factor() if self._started else None,
        }
