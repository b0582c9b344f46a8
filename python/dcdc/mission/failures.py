"""The certificate of failures: for every failure instant of a mission
(continuous time) and every vehicle as the failed one, the rest of the team
reacts with the certified stop, and every pair, the failed vehicle
included, stays at least 2 epsilon apart (docs/mission.md, "Failures";
issue 24, item 4).

The reaction. A vehicle f fails at mission time t_f. The others notice after
the detection latency L (the bridge's ``link_timeout_s`` and one setpoint
period), fly the mission until t_f + L, then fly the certified stop
(dcdc.mission.stop: the mission's clock slowing to zero in T seconds, at
rest T / 2 of mission time later). So at time t_f + tau every other agent i
is at p_i(sigma(t_f, tau)) (within delta per axis), with

    sigma = t_f + tau                                   tau <= L
    sigma = t_f + L + T Phi((tau - L) / T)              L <= tau <= L + T
    sigma = t_f + L + T / 2                             after,

Phi(u) = u - (2.5 u^4 - 3 u^5 + u^6) (the integral of 1 - s, s the
rest-to-rest quintic): sigma is non-decreasing in both t_f and tau. Pairs of
non-failed agents are at one mission time sigma: the mission certificate
covers them (required 2 (delta + epsilon) between desired positions). What
is new is every pair (f, i).

The failed vehicle's envelope. At t_f it is within delta of p_f(t_f) (the
tracking assumption) with a velocity within the speed margin of the desired
one (per axis, |v_q| (1 + speed_margin_rel) + speed_margin_ms: an
assumption of the same kind as delta, measured by tests/test_sitl_faults.py
on the simulator). What it does then is its autopilot's (the sources, as
read for this module, are cited in docs/mission.md):

* ``px4-link-loss``: PX4 in offboard keeps tracking its last
  trajectory_setpoint (position, velocity and acceleration feed-forward)
  until the offboard signal is lost for COM_OF_LOSS_T (``keep_s``, 1 s);
  the commander's mode fallback (failsafe.cpp checkModeFallback, not
  deferred, so COM_FAIL_ACT_T does not apply) then switches to
  COM_OBL_RC_ACT: Hold (5) or Land (4). Hold in a multicopter flies to the
  braking stop point navigator computes from its horizontal velocity
  (calculate_breaking_stop: computeBrakingDistanceFromVelocity with
  MPC_JERK_AUTO and MPC_ACC_HOR); Land descends from there. The other
  values (Position, Altitude, Stabilized without RC fall back to
  NAV_RCL_ACT, Return by default; Return; Terminate; Disarm) are not
  modelled: set COM_OBL_RC_ACT to 4 or 5.
* ``ardupilot-link-loss``: ArduPilot in GUIDED with position + velocity
  (+ acceleration) targets integrates the target along its velocity
  (AC_PosControl::input_pos_vel_accel updates the target in place) until
  GUID_TIMEOUT (``keep_s``, 3 s) passes without an update
  (ModeGuided::posvelaccel_control_run zeroes the velocity and acceleration
  targets), then its kinematic shaping brings it to rest at the target
  position (at WPNAV_ACCEL, jerk PSC_JERK_XY): it overshoots by at most the
  braking distance and comes back.
* ``fall``: a vehicle that cannot track and falls (a rotor failure with
  the motors stopped by its failure detector, flight termination): free
  fall from its position and velocity to the ground, drag neglected (drag
  only shortens the flight), then at rest on the ground.
* ``push``: a vehicle pushed beyond delta that keeps tracking (its link is
  up: it flies the stop with the team): within delta + ``push_m`` of its
  own desired path.
* ``operator-stop``: no vehicle fails; the team flies the stop from the
  operator's instant: the stop certificate itself (a monotone retiming keeps
  the mission certificate), reported as such.

The envelope bound (both link losses). Per axis q, with u_q^+ and u_q^- the
speed bounds outward in +q and -q (at least the speed margin, whatever the
sign of the desired velocity: the vehicle may slow down, it does not speed
up beyond them) and A_q the mission's acceleration bound on the segment,
the displacement from its position at t_f is within [-R^-_q(tau),
R^+_q(tau)]:

    R_q(tau) = u_q tau + A_q tau^2 / 2                  tau <= K (keep_s)
    R_q(tau) = min(R_q(K) + u'_q (tau - K), R_q(K) + b_q) + margin,   after,

u'_q = u_q + A_q K (the speed at K, bounded), and the braking distance
along the axis b_q = u'_q (S / (2 a) + a / j) with S the horizontal speed
bound (the norm of the per-axis bounds) and a, j the braking deceleration
and jerk (vertically the vertical ones, S = u'_z): PX4's
computeBrakingDistanceFromVelocity with its acceleration delay a / j, an
upper bound on the distance a jerk-limited braking profile takes
(v^2 / (2 a) + v a / (2 j) - a^3 / (24 j^2)). margin = brake_margin_m +
brake_margin_rel b covers the stop point's estimate and the tracking of
the braking trajectory. Land: after K the lower z goes down at
``descent_speed_ms`` to the ground. Every envelope stays above the ground.

The pair bound. Mission time is cut into segments of at most ``segment_s``
(inside legs, and inside the plan's knot spans); on a segment [a, b] each
agent's desired position lies in the box of its ends grown by h^2 / 8
A_q (the mission certificate's interpolation bound, A_q a guaranteed bound
on |p''_q| there: Bernstein coefficients on the polynomial legs, the plan's
exact pieces plus the path's bounds on the plan, as dcdc.mission.stop), and
its velocity in [(v(a) + v(b) - A_q h) / 2, (v(a) + v(b) + A_q h) / 2]
(|v'| <= A_q from both ends). The reaction time tau is cut into windows
[tau_w, tau_w+1] (the latency, the stop and the envelope's growth each in
steps of at most ``window_s``, then one window to infinity). For failure
times t_f in [a, b] and tau in a window, agent i is somewhere in the box of
its desired positions over the mission times [sigma(a, tau_w), sigma(b,
tau_w+1)] grown by delta, and f in its box on [a, b] grown by delta and by
R(tau_w+1) (R is non-decreasing). If the Chebyshev distance between the two
boxes exceeds 2 epsilon, no failure of f in [a, b] brings the two closer
than 2 epsilon during that window: the boxes are rigorous, so a
``certified`` verdict is, under the stated assumptions. A pair and segment
where some window's bound is at most 2 epsilon is reported unsafe (it may
be a false alarm: the bound is conservative; ``least_bound_m`` is the
smallest box distance, a lower bound on the true least distance).

The broad phase. Up to BRUTE_FORCE_AGENTS agents every pair is compared;
above, the sweeps' box centres go in one cKDTree per chunk of segments and
window (the segment a fourth coordinate, spaced wider than any radius, as
the mission certificate's certify.segment_candidates), and the envelopes,
grouped by size, are searched against it with their group's radius: every
pair whose boxes are nearer than 2 epsilon + REPORT_MARGIN_M is found.

"push" is the mission certificate with 2 (delta + epsilon) + push_m
required (both vehicles fly one clock, the pushed one within delta + push_m
of its desired position); "operator-stop" the mission certificate itself.

Not covered here: the team's landing after the stop (the stop's certificate
covers it without a failed vehicle), a second failure, obstacles and the
geofence for the failed vehicle's envelope.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from .timeline import Mission, bernstein, evaluate

KINDS = ("px4-link-loss", "ardupilot-link-loss", "fall", "push", "operator-stop")
ACTIONS = ("hold", "land")
GRAVITY = 9.80665
BRUTE_FORCE_AGENTS = 64  # up to this many agents, every pair is examined
MAX_SEGMENTS = 40000
REPORT_MARGIN_M = 2.0  # pairs nearer than 2 epsilon + this get their exact bound
CHUNK_BOXES = 4e6  # boxes (segments x windows x agents) handled at once

# The autopilots' own defaults, each with the parameter it stands for.
_DEFAULTS = {
    "px4-link-loss": {"keep_s": 1.0,                   # COM_OF_LOSS_T
                      "brake_accel_ms2": 3.0,          # MPC_ACC_HOR
                      "brake_jerk_ms3": 4.0,           # MPC_JERK_AUTO
                      "vertical_brake_accel_ms2": 3.0,  # MPC_ACC_DOWN_MAX (MPC_ACC_UP_MAX is 4)
                      "descent_speed_ms": 1.5,         # MPC_Z_V_AUTO_DN (Land descends no faster)
                      "max_decel_ms2": 20.0},          # g tan(MPC_TILTMAX_AIR 45 deg) and drag
    "ardupilot-link-loss": {"keep_s": 3.0,             # GUID_TIMEOUT
                            "brake_accel_ms2": 2.5,    # WPNAV_ACCEL
                            "brake_jerk_ms3": 5.0,     # PSC_JERK_XY
                            "vertical_brake_accel_ms2": 1.0,  # WPNAV_ACCEL_Z
                            "descent_speed_ms": 1.5,   # WPNAV_SPEED_DN
                            "max_decel_ms2": 15.0},    # g tan(ANGLE_MAX 30 deg) and drag
}


@dataclass(frozen=True)
class FailureModel:
    """What a failed vehicle does and how the team reacts (the module's
    docstring gives the argument). None takes the kind's autopilot default
    (``resolved``)."""

    kind: str = "px4-link-loss"          # one of KINDS
    latency_s: float = 0.6               # s from the failure to the team's stop: the bridge's
                                         # link_timeout_s (0.5 s) and one setpoint period
    action: str = "land"                 # PX4 COM_OBL_RC_ACT: "hold" (5) or "land" (4);
                                         # ArduPilot GUIDED stops and holds (action ignored)
    keep_s: float | None = None          # s the last setpoint is kept: COM_OF_LOSS_T 1 / GUID_TIMEOUT 3
    brake_accel_ms2: float | None = None  # m/s^2, horizontal braking: MPC_ACC_HOR 3 / WPNAV_ACCEL 2.5
    brake_jerk_ms3: float | None = None  # m/s^3: MPC_JERK_AUTO 4 / PSC_JERK_XY 5
    max_decel_ms2: float | None = None   # m/s^2, the hardest it can slow down: 20 (PX4's position
                                         # loop pulls back to the held setpoint at the tilt limit,
                                         # 45 deg, plus drag) / 15 (ArduPilot: 30 deg and drag)
    vertical_brake_accel_ms2: float | None = None  # m/s^2: MPC_ACC_DOWN_MAX 3 / WPNAV_ACCEL_Z 1
    descent_speed_ms: float | None = None  # m/s, the failsafe Land's descent: 1.5
    speed_margin_ms: float = 0.2         # m/s, per axis: the true velocity's error at t_f ...
    speed_margin_rel: float = 0.05       # ... plus this fraction of the desired speed on the axis
    brake_margin_m: float = 0.2          # m, the braking's stop point and tracking ...
    brake_margin_rel: float = 0.1        # ... plus this fraction of the braking distance
    push_m: float = 1.0                  # m beyond delta, per axis ("push")
    ground_z_m: float = 0.0              # m, ENU height of the ground (no envelope below it)
    segment_s: float = 0.25              # s, the failure-time intervals (at most)
    window_s: float = 0.25               # s, the reaction-time windows (at most)

    def resolved(self) -> dict[str, Any]:
        """Every number, the kind's autopilot defaults filled in."""
        out = asdict(self)
        for key, value in _DEFAULTS.get(self.kind, {}).items():
            if out[key] is None:
                out[key] = value
        return out

    def check(self) -> str | None:
        """None when usable, else what is wrong (naming the field and value)."""
        if self.kind not in KINDS:
            return f"failure kind must be one of {', '.join(KINDS)}, got {self.kind!r}"
        if self.action not in ACTIONS:
            return f"failure action must be hold or land, got {self.action!r}"
        r = self.resolved()
        for key in ("latency_s", "keep_s", "speed_margin_ms", "speed_margin_rel", "brake_margin_m",
                    "brake_margin_rel", "push_m"):
            value = r[key]
            if value is not None and not (math.isfinite(value) and value >= 0):
                return f"failure model: {key} must be a finite number >= 0, got {value!r}"
        for key in ("brake_accel_ms2", "brake_jerk_ms3", "vertical_brake_accel_ms2", "max_decel_ms2",
                    "descent_speed_ms", "segment_s", "window_s"):
            value = r[key]
            if value is not None and not (math.isfinite(value) and value > 0):
                return f"failure model: {key} must be a finite number > 0, got {value!r}"
        if not math.isfinite(self.ground_z_m):
            return f"failure model: ground_z_m must be finite, got {self.ground_z_m!r}"
        return None


# ------------------------------------------------------------------ the envelope

def _outward(vlo: np.ndarray, vhi: np.ndarray, r: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The true speeds outward along +q and -q (m/s, >= 0) from a desired
    velocity range [vlo, vhi] per axis, the speed margin added."""
    c, rel = r["speed_margin_ms"], r["speed_margin_rel"]
    return np.maximum(vhi, 0.0) * (1.0 + rel) + c, np.maximum(-vlo, 0.0) * (1.0 + rel) + c


def _advance(s0: np.ndarray, decel: float, t: float) -> np.ndarray:
    """The least distance (>= 0) covered in t s from a speed of at least s0
    (clipped at 0) slowing down at no more than `decel`."""
    s0 = np.maximum(s0, 0.0)
    stop = s0 / decel
    tt = np.minimum(t, stop)
    return s0 * tt - 0.5 * decel * tt * tt


def link_loss_reach(vlo: np.ndarray, vhi: np.ndarray, A: np.ndarray, tau: float,
                    r: dict[str, Any], tau0: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The failed vehicle's displacement from its box at the failure, per
    axis: (low, high), signed (low <= high), so that it stays in [low, high]
    at every reaction time in [tau0, tau] (s; tau may be inf, tau0 defaults
    to tau), from its desired velocity range
    [vlo, vhi] and acceleration bound A (..., 3) on the failure's segment.

    Outward: keeping the last setpoint for K = keep_s, PX4 tracks a fixed
    position with the velocity feed-forward at no more than the outward
    speed bound (plus A tau from the acceleration feed-forward); ArduPilot
    tracks the target it integrates along v + a tau, within delta (already
    in the box). Then braking from the speed at K along the horizontal
    velocity, distance u (S / (2 a) + a / j) per axis, plus the braking
    margin. Inward: the vehicle does not slow down harder than
    max_decel_ms2, so it covers at least the distance of that braking from
    the inward speed bound (vlo (1 - rel) - margin along +q); ArduPilot's
    stays ahead of its target's least position at K (it overshoots, then
    comes back to the target)."""
    K, c, rel = r["keep_s"], r["speed_margin_ms"], r["speed_margin_rel"]
    t = min(tau, K)
    decel = r["max_decel_ms2"]
    ou, od = _outward(vlo, vhi, r)
    if r["kind"] == "ardupilot-link-loss":
        high = vhi * t + 0.5 * A * t * t
        low = vlo * t - 0.5 * A * t * t
        su, sd = _outward(vlo - A * K, vhi + A * K, r)
    else:
        high, low = ou * t + 0.5 * A * t * t, -(od * t + 0.5 * A * t * t)
        su, sd = ou + A * K, od + A * K
    # (The outward bounds grow with tau, the inward ones too: the window's
    # box takes the outward at its end and the inward at its start.)
    t0 = tau if tau0 is None else tau0
    ahead = _advance(vlo * (1.0 - rel) - c, decel, t0)      # along +q at least
    behind = _advance(-vhi * (1.0 - rel) - c, decel, t0)    # along -q at least
    def clamp(lo_, hi_):
        return (np.where(ahead > 0, np.maximum(lo_, ahead), lo_),
                np.where(behind > 0, np.minimum(hi_, -behind), hi_))

    if tau <= K:
        return clamp(low, high)
    speed = np.maximum(su, sd)
    horizontal = np.hypot(speed[..., 0], speed[..., 1])
    a = np.array([r["brake_accel_ms2"]] * 2 + [r["vertical_brake_accel_ms2"]])
    S = np.stack([horizontal, horizontal, speed[..., 2]], axis=-1)
    factor = S / (2.0 * a) + a / r["brake_jerk_ms3"]
    out = []
    for x, s_ in ((-low, sd), (high, su)):
        brake = s_ * factor
        moved = np.minimum(s_ * (tau - K), brake) if math.isfinite(tau) else brake
        out.append(x + moved + r["brake_margin_m"] + r["brake_margin_rel"] * brake)
    low2, high2 = -out[0], out[1]
    if r["kind"] == "ardupilot-link-loss":
        low2 = np.maximum(low2, low - r["brake_margin_m"])
    return clamp(low2, high2)


def settle_s(vlo: np.ndarray, vhi: np.ndarray, A: np.ndarray, r: dict[str, Any]) -> float:
    """Reaction time (s) after which link_loss_reach no longer grows (the
    largest over the arrays)."""
    K = r["keep_s"]
    su, sd = _outward(vlo - A * K, vhi + A * K, r)
    speed = np.maximum(su, sd)
    horizontal = float(np.hypot(speed[..., 0], speed[..., 1]).max(initial=0.0))
    vertical = float(speed[..., 2].max(initial=0.0))
    a_xy, a_z, j = r["brake_accel_ms2"], r["vertical_brake_accel_ms2"], r["brake_jerk_ms3"]
    return K + max(horizontal / (2.0 * a_xy), vertical / (2.0 * a_z)) + max(a_xy, a_z) / j


def fall_time_s(up_z: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Longest time (s) to reach the ground in free fall from `height` (m
    above it) with an upward speed of at most `up_z` (m/s)."""
    h = np.maximum(height, 0.0)
    return (up_z + np.sqrt(up_z * up_z + 2.0 * GRAVITY * h)) / GRAVITY


# ------------------------------------------------------------------ the mission on a grid

class _Grid:
    """The mission on segments of at most `segment_s`: edges (M + 1,)
    mission s; P, V (M + 1, N, 3) desired positions and velocities at the
    edges; A (M, N, 3) guaranteed |p''| bounds on each segment; lo, hi (M,
    N, 3) the boxes of the desired positions on each segment; vlo, vhi the
    velocity ranges; phase (M,) the segment's phase name."""

    def __init__(self, mission: Mission, segment_s: float):
        from .stop import PlanPieces, _path_bounds

        edges, P, V, A, phase = [], [], [], [], []
        pieces = None
        for leg in mission.legs:
            if leg.is_plan:
                plan = mission.plan
                pieces = pieces or PlanPieces(plan)
                d = _path_bounds(plan)
                extra = np.array([d["a_xy"], d["a_xy"], d["a_z"]])
                for span in range(len(pieces.spans)):
                    a, b = pieces.spans[span]
                    m = max(1, math.ceil((b - a) / segment_s - 1e-9))
                    e = np.linspace(a, b, m + 1)
                    edges.append(leg.t_start_s + (e - plan.t0))
                    P.append(plan.positions(e))
                    V.append(plan.derivative(e, 1))
                    A.append(pieces.bound(2, span, e) + extra)
                    phase += [leg.phase] * m
                continue
            m = max(1, min(MAX_SEGMENTS, math.ceil(leg.duration_s / segment_s - 1e-9)))
            h = leg.duration_s / m
            tau = np.arange(m + 1) * h
            tau[-1] = leg.duration_s
            edges.append(leg.t_start_s + tau)
            P.append(evaluate(leg.coefficients, tau, 0))
            V.append(evaluate(leg.coefficients, tau, 1))
            A.append(np.abs(bernstein(leg.coefficients, 2, tau[:-1], h)).max(axis=-1))
            phase += [leg.phase] * m
        # Consecutive pieces share their joining edge: keep one (the next piece's).
        self.edges = np.concatenate([e[:-1] for e in edges] + [edges[-1][-1:]])
        self.P = np.concatenate([p[:-1] for p in P] + [P[-1][-1:]])
        self.V = np.concatenate([v[:-1] for v in V] + [V[-1][-1:]])
        self.A = np.concatenate(A)
        self.phase = np.array(phase)
        h = np.diff(self.edges)[:, None, None]
        E = h * h / 8.0 * self.A
        self.lo = np.minimum(self.P[:-1], self.P[1:]) - E
        self.hi = np.maximum(self.P[:-1], self.P[1:]) + E
        mid = 0.5 * (self.V[:-1] + self.V[1:])
        self.vlo = mid - 0.5 * h * self.A
        self.vhi = mid + 0.5 * h * self.A

    @property
    def m(self) -> int:
        return len(self.edges) - 1

    def segment_of(self, t: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.edges, t, side="right") - 1, 0, self.m - 1)

    def sweep(self, s0: np.ndarray, s1: np.ndarray, agents: np.ndarray | None = None):
        """Boxes (K, N', 3) lo and hi of each agent's desired positions over
        the segments s0[k]..s1[k] (inclusive)."""
        lo = self.lo if agents is None else self.lo[:, agents]
        hi = self.hi if agents is None else self.hi[:, agents]
        idx = np.empty(2 * len(s0), dtype=np.int64)
        idx[0::2], idx[1::2] = s0, s1 + 1
        last = idx[1::2] >= self.m
        idx[1::2] = np.minimum(idx[1::2], self.m - 1)
        out_lo = np.minimum.reduceat(lo, idx, axis=0)[0::2]
        out_hi = np.maximum.reduceat(hi, idx, axis=0)[0::2]
        # reduceat stops before idx[2k + 1]: the last segment needs adding back.
        if last.any():
            out_lo[last] = np.minimum(out_lo[last], lo[self.m - 1])
            out_hi[last] = np.maximum(out_hi[last], hi[self.m - 1])
        single = s0 >= self.m - 1
        if single.any():
            out_lo[single], out_hi[single] = lo[s0[single]], hi[s0[single]]
        return out_lo, out_hi


def _clock(t_f: np.ndarray, tau: float, latency: float, T: float) -> np.ndarray:
    """sigma(t_f, tau): the mission time the non-failed agents are at."""
    if tau <= latency:
        return t_f + tau
    if not math.isfinite(tau) or tau >= latency + T:
        return t_f + latency + 0.5 * T
    u = (tau - latency) / T
    return t_f + latency + T * (u - (2.5 * u**4 - 3.0 * u**5 + u**6))


def _windows(r: dict[str, Any], T: float, grow_s: float) -> list[float]:
    """The reaction-time breakpoints 0 = tau_0 < ... < tau_W = inf."""
    L, step = r["latency_s"], r["window_s"]
    points = {0.0}
    for a, b, d in ((0.0, L, step), (L, L + T, step), (0.0, min(grow_s, L + T), step),
                    (L + T, grow_s, 4.0 * step)):
        if b > a:
            k = max(1, math.ceil((b - a) / d - 1e-9))
            points.update(np.linspace(a, b, k + 1).tolist())
    if r["kind"] in ("px4-link-loss", "ardupilot-link-loss"):
        points.add(min(r["keep_s"], max(points)))
    return sorted(points) + [math.inf]


# ------------------------------------------------------------------ the certificate

def certify_failures(mission: Mission, stop: dict[str, Any] | None = None,
                     model: FailureModel = FailureModel(), delta_m: float | None = None,
                     epsilon_m: float | None = None,
                     failure_times_s: tuple[float, float] | None = None) -> dict[str, Any]:
    """The failure certificate of `model.kind` for every failure time of the
    whole mission and every agent as the failed one (the module's
    docstring). `stop`: certify_stops' result (its ``duration_s``; default
    stop_duration(mission)). delta_m, epsilon_m: default the scenario's.
    failure_times_s: (t0, t1) mission s, only failures then (default every
    instant of the mission; the segments overlapping the range are certified).

    Returns a dict: ``kind``; ``certified``; ``required_m`` (2 epsilon,
    between the vehicles' actual centres, Chebyshev); ``least_bound_m`` (the
    least guaranteed distance over every failure time, failed agent, other
    agent and reaction time; None when nothing comes near), ``least_pair``
    ([failed id, other id]), ``least_time_s`` (the failure time interval's
    start, mission s), ``least_phase``; ``unsafe``: one entry per failed
    agent with a failure time that is not certified: {``kind``,
    ``failed`` (id), ``others`` (ids it may come within 2 epsilon of),
    ``intervals_s`` ([[t_start, t_end], ...] mission s, merged),
    ``phases``, ``least_bound_m``, ``closest`` (the other id of the least
    bound)}; ``unsafe_time_s`` (their failure-time measure, summed over the
    failed agents); ``model`` (every number used), ``latency_s``,
    ``stop_duration_s``, ``delta_m``, ``epsilon_m``, ``segments``,
    ``windows``, ``candidate_pairs``, ``reach_m`` (the largest envelope
    reach, per axis), ``assumptions`` and ``seconds``."""
    started = time.perf_counter()
    problem = model.check()
    if problem:
        raise ValueError(problem)
    sc = mission.plan.scenario
    delta = sc.delta_m if delta_m is None else float(delta_m)
    epsilon = sc.epsilon_m if epsilon_m is None else float(epsilon_m)
    if not (delta >= 0 and epsilon >= 0):
        raise ValueError(f"failure certificate: delta and epsilon must be >= 0, got {delta:g} and "
                         f"{epsilon:g}")
    if stop is None:
        from .stop import stop_duration

        T = stop_duration(mission)
    else:
        T = float(stop["duration_s"])
    r = model.resolved()
    required = 2.0 * epsilon
    ids = np.array(mission.agent_ids)
    base = {"kind": model.kind, "model": r, "latency_s": r["latency_s"], "stop_duration_s": T,
            "delta_m": delta, "epsilon_m": epsilon, "required_m": required,
            "assumptions": _assumptions(r, delta, epsilon)}
    if model.kind == "operator-stop":
        return _operator_stop(mission, base, delta, epsilon, started)
    if model.kind == "push":
        return _push(mission, base, delta, epsilon, r["push_m"], started)
    grid = _Grid(mission, r["segment_s"])
    n, m = mission.n, grid.m
    grow = 0.0
    if model.kind.endswith("link-loss"):
        grow = settle_s(grid.vlo, grid.vhi, grid.A, r)
        if r["action"] == "land" and model.kind == "px4-link-loss":
            height = float((grid.hi[..., 2] - r["ground_z_m"]).max()) + delta
            grow = max(grow, r["keep_s"] + height / r["descent_speed_ms"])
    elif model.kind == "fall":
        up = _outward(grid.vlo, grid.vhi, r)[0]
        grow = float(fall_time_s(up[..., 2], grid.hi[..., 2] + delta - r["ground_z_m"]).max())
    taus = _windows(r, T, grow)
    threshold = required + REPORT_MARGIN_M
    found, window = [], []  # (k, f, i, gap): near pairs only, of each chunk, of its windows
    best = np.full((m, n, n), np.inf) if n <= BRUTE_FORCE_AGENTS else None
    chunk = max(1, int(CHUNK_BOXES // max(1, (len(taus) - 1) * n)))
    first, last = 0, m
    if failure_times_s is not None:
        t0, t1 = map(float, failure_times_s)
        if not (math.isfinite(t0) and math.isfinite(t1) and t0 <= t1):
            raise ValueError(f"failure times must be a finite range t0 <= t1, got {failure_times_s}")
        first = int(grid.segment_of(np.array([t0]))[0])
        last = int(grid.segment_of(np.array([t1]))[0]) + 1
    for c0 in range(first, last, chunk):
        c1 = min(last, c0 + chunk)
        ks = np.arange(c0, c1)
        for w in range(len(taus) - 1):
            s0 = grid.segment_of(_clock(grid.edges[ks], taus[w], r["latency_s"], T))
            s1 = grid.segment_of(_clock(grid.edges[ks + 1], taus[w + 1], r["latency_s"], T))
            lo, hi = grid.sweep(s0, s1)
            I_lo, I_hi = lo - delta, hi + delta
            F_lo, F_hi = _envelope(grid, ks, taus[w + 1], r, delta, (lo, hi), taus[w])
            if best is not None:
                view = best[c0:c1]
                np.minimum(view, _gaps(I_lo, I_hi, F_lo, F_hi), out=view)
            else:
                window.append(_near(ks, I_lo, I_hi, F_lo, F_hi, threshold, n))
        if best is None:  # each chunk's pairs reduced at once: memory by pairs, not windows
            found.append(_least_per_pair(window, n))
            window = []
    if best is not None:
        best[:, np.arange(n), np.arange(n)] = np.inf
        k_idx, f_idx, i_idx = np.nonzero(best < threshold)
        bound = best[k_idx, f_idx, i_idx]
    else:
        k_idx, f_idx, i_idx, bound = _least_per_pair(found, n)
    out = dict(base, segments=m, windows=len(taus) - 1, candidate_pairs=int(len(k_idx)),
               broad_phase_threshold_m=threshold,
               reach_m=_reach_summary(grid, r, delta))
    out.update(_verdict(bound, k_idx, f_idx, i_idx, grid, ids, required, model.kind))
    out["seconds"] = time.perf_counter() - started
    return out


def _envelope(grid: _Grid, ks: np.ndarray, tau: float, r: dict[str, Any], delta: float,
              own: tuple[np.ndarray, np.ndarray], tau0: float = 0.0):
    """The failed agents' boxes (K, N, 3) for failures on segments `ks`, at
    reaction time `tau` (the reach is non-decreasing: the window's end);
    own: every agent's sweep box on the window (for "push")."""
    kind = r["kind"]
    lo, hi = grid.lo[ks] - delta, grid.hi[ks] + delta
    ground = r["ground_z_m"]
    if kind == "fall":
        up, dn = _outward(grid.vlo[ks], grid.vhi[ks], r)
        t_ground = fall_time_s(up[..., 2], hi[..., 2] - ground)
        t = np.minimum(tau, t_ground)
        flo, fhi = lo - dn * t[..., None], hi + up * t[..., None]
        rise = up[..., 2] ** 2 / (2.0 * GRAVITY)
        fhi[..., 2] = hi[..., 2] + np.minimum(up[..., 2] * t, rise)
        flo[..., 2] = lo[..., 2] - (dn[..., 2] * t + 0.5 * GRAVITY * t * t)
    else:
        low, high = link_loss_reach(grid.vlo[ks], grid.vhi[ks], grid.A[ks], tau, r, tau0)
        flo, fhi = lo + low, hi + high
        if kind == "px4-link-loss" and r["action"] == "land" and tau > r["keep_s"]:
            descent = r["descent_speed_ms"] * (tau - r["keep_s"]) if math.isfinite(tau) else math.inf
            flo[..., 2] = flo[..., 2] - descent
    flo[..., 2] = np.maximum(flo[..., 2], ground)
    fhi[..., 2] = np.maximum(fhi[..., 2], ground)
    return flo, fhi


def _gaps(I_lo, I_hi, F_lo, F_hi) -> np.ndarray:
    """(K, f, i) Chebyshev distances between every envelope and every sweep."""
    out = None
    for q in range(3):
        g = np.maximum(F_lo[:, :, None, q] - I_hi[:, None, :, q], I_lo[:, None, :, q] - F_hi[:, :, None, q])
        out = g if out is None else np.maximum(out, g, out=out)
    return out


def _near(ks: np.ndarray, I_lo, I_hi, F_lo, F_hi, threshold: float, n: int):
    """(k, f, i, gap) for every failed agent f, other agent i and segment k
    of `ks` whose boxes (K, N, 3: the sweeps I, the envelopes F) are nearer
    than `threshold` (Chebyshev), from a cKDTree on the sweeps' centres (the segment a fourth coordinate) queried
    with each envelope's own radius."""
    K = len(ks)
    from scipy.spatial import cKDTree

    ci, cf = 0.5 * (I_lo + I_hi), 0.5 * (F_lo + F_hi)
    hi_half = float(0.5 * (I_hi - I_lo).max())
    f_half = 0.5 * (F_hi - F_lo).max(axis=-1).ravel()
    span = float(max(np.ptp(ci.reshape(-1, 3), axis=0).max(), np.ptp(cf.reshape(-1, 3), axis=0).max()))
    spacing = 4.0 * (span + threshold + hi_half + float(f_half.max()) + 1.0)
    which = np.repeat(np.arange(K), n) * spacing
    tree = cKDTree(np.column_stack([ci.reshape(-1, 3), which]))
    points = np.column_stack([cf.reshape(-1, 3), which])
    # The envelopes by size, each group against the sweeps with its own radius
    # (a few cKDTree pair searches in C rather than one radius per point).
    a_parts, b_parts = [], []
    edges = [0.0, 1.0, 3.0, 10.0, 30.0, math.inf]
    for lo_, hi_ in zip(edges[:-1], edges[1:]):
        group = np.flatnonzero((f_half >= lo_) & (f_half < hi_))
        if not len(group):
            continue
        radius = threshold + hi_half + float(f_half[group].max())
        pairs = cKDTree(points[group]).sparse_distance_matrix(tree, radius, p=np.inf,
                                                              output_type="ndarray")
        a_parts.append(group[pairs["i"]])
        b_parts.append(pairs["j"].astype(np.int64))
    a = np.concatenate(a_parts) if a_parts else np.zeros(0, dtype=np.int64)
    b = np.concatenate(b_parts) if b_parts else np.zeros(0, dtype=np.int64)
    k, f, i = a // n, a % n, b % n
    keep = f != i
    k, f, i = k[keep], f[keep], i[keep]
    gap = np.maximum(F_lo[k, f] - I_hi[k, i], I_lo[k, i] - F_hi[k, f]).max(axis=-1)
    near = gap < threshold
    return ks[k[near]], f[near], i[near], gap[near]


def _least_per_pair(found: list, n: int):
    """The least gap of each (k, f, i) over the windows."""
    if not found:
        return (np.zeros(0, dtype=np.int64),) * 3 + (np.zeros(0),)
    k, f, i, g = (np.concatenate(x) for x in zip(*found))
    if not len(k):
        return k, f, i, g
    key = (k.astype(np.int64) * n + f) * n + i
    order = np.lexsort((g, key))
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    pick = order[first]
    return k[pick], f[pick], i[pick], g[pick]


def _verdict(bound, k_idx, f_idx, i_idx, grid: _Grid, ids, required: float, kind: str) -> dict:
    out: dict[str, Any] = {"least_bound_m": None, "least_pair": None, "least_time_s": None,
                           "least_phase": None}
    if bound.size:
        w = int(np.lexsort((i_idx, f_idx, k_idx, bound))[0])
        out.update(least_bound_m=float(bound[w]), least_pair=[int(ids[f_idx[w]]), int(ids[i_idx[w]])],
                   least_time_s=float(grid.edges[k_idx[w]]), least_phase=str(grid.phase[k_idx[w]]))
    bad = bound <= required
    unsafe = []
    total = 0.0
    for f in np.unique(f_idx[bad]):
        rows = np.flatnonzero(bad & (f_idx == f))
        segs = np.unique(k_idx[rows])
        intervals: list[list[float]] = []
        for k in segs.tolist():
            a, b = float(grid.edges[k]), float(grid.edges[k + 1])
            if intervals and a <= intervals[-1][1] + 1e-9:
                intervals[-1][1] = b
            else:
                intervals.append([a, b])
        w = rows[np.argmin(bound[rows])]
        total += sum(b - a for a, b in intervals)
        phases = list(dict.fromkeys(grid.phase[segs].tolist()))
        unsafe.append({"kind": kind, "failed": int(ids[f]),
                       "others": sorted({int(ids[i]) for i in i_idx[rows]}),
                       "intervals_s": intervals, "phases": phases,
                       "least_bound_m": float(bound[w]), "closest": int(ids[i_idx[w]])})
    out.update(unsafe=unsafe, unsafe_time_s=total, certified=not unsafe)
    return out


def _reach_summary(grid: _Grid, r: dict[str, Any], delta: float) -> list[float]:
    """The largest reach of any failed vehicle's final envelope beyond its
    box at the failure, per axis (m)."""
    ks = np.arange(grid.m)
    flo, fhi = _envelope(grid, ks, math.inf, r, delta, (grid.lo, grid.hi))
    reach = np.maximum((grid.lo - delta) - flo, fhi - (grid.hi + delta)).max(axis=(0, 1))
    return [float(x) for x in reach]


def _push(mission: Mission, base: dict, delta: float, epsilon: float, push: float,
          started: float) -> dict[str, Any]:
    """A vehicle pushed up to `push` beyond delta that keeps tracking: it and
    the team fly the same clock (the mission, then the stop: a retiming), so
    the pair is the mission certificate's with one of the two within
    delta + push of its desired position: the mission certificate with
    required 2 (delta + epsilon) + push (its delta raised by push / 2 for
    both, the same requirement per pair), every pair it cannot certify
    named per phase."""
    from .certify import certify_mission

    cert = certify_mission(mission, delta + 0.5 * push, epsilon, conflict_margin_m=0.0)
    unsafe: dict[int, dict[str, Any]] = {}
    for p in cert["phases"]:
        pairs = [tuple(x) for x in p.get("conflicts", [])]
        if p["phase"] == "plan" and not p["pairs_ok"] and p["worst_pair"]:
            pairs.append(tuple(p["worst_pair"]))  # the plan certificate names its worst pair only
        for a, b in pairs:
            for f, i in ((a, b), (b, a)):
                u = unsafe.setdefault(f, {"kind": "push", "failed": int(f), "others": set(),
                                          "intervals_s": [], "phases": [], "least_bound_m": math.inf,
                                          "closest": None})
                u["others"].add(int(i))
                if p["phase"] not in u["phases"]:
                    u["phases"].append(p["phase"])
                    span = [p["t_start_s"], p["t_end_s"]]
                    if u["intervals_s"] and span[0] <= u["intervals_s"][-1][1] + 1e-9:
                        u["intervals_s"][-1][1] = span[1]
                    else:
                        u["intervals_s"].append(span)
                bound = p["clearance_lower_bound_m"] - 2.0 * delta - push
                if bound < u["least_bound_m"]:
                    u["least_bound_m"], u["closest"] = bound, int(i)
    out = [dict(u, others=sorted(u["others"])) for f, u in sorted(unsafe.items())]
    bound = cert["clearance_lower_bound_m"] - 2.0 * delta - push
    return dict(base, certified=bool(cert["pairs_ok"]), least_bound_m=bound,
                least_pair=cert.get("worst_pair"), least_time_s=cert.get("worst_time_s"),
                least_phase=cert.get("worst_phase"), unsafe=out,
                unsafe_time_s=sum(b - a for u in out for a, b in u["intervals_s"]),
                segments=sum(p["segments"] for p in cert["phases"]), windows=0,
                candidate_pairs=sum(p["candidate_pairs"] for p in cert["phases"]),
                reach_m=[push] * 3, seconds=time.perf_counter() - started)


def _operator_stop(mission: Mission, base: dict, delta: float, epsilon: float,
                   started: float) -> dict[str, Any]:
    """An operator stop: no vehicle fails; the stop is a retiming of the
    mission, so its pairs are the mission certificate's (desired positions
    apart by more than 2 (delta + epsilon), so actual ones by more than
    2 epsilon)."""
    from .certify import certify_mission

    cert = mission.certificate
    if cert is None or cert.get("delta_m") != delta or cert.get("epsilon_m") != epsilon:
        cert = certify_mission(mission, delta, epsilon)
    bound = cert["clearance_lower_bound_m"] - 2.0 * delta
    return dict(base, certified=bool(cert["safe"]), least_bound_m=bound,
                least_pair=cert.get("worst_pair"), least_time_s=cert.get("worst_time_s"),
                least_phase=cert.get("worst_phase"), unsafe=[], unsafe_time_s=0.0,
                segments=0, windows=0, candidate_pairs=0, reach_m=[0.0, 0.0, 0.0],
                note="the stop certificate: a monotone retiming of the mission keeps the mission "
                     "certificate, so every pair stays as far apart as the mission keeps it",
                seconds=time.perf_counter() - started)


def _assumptions(r: dict[str, Any], delta: float, epsilon: float) -> list[str]:
    kind = r["kind"]
    out = [f"every vehicle is within delta = {delta:g} m of its desired position per axis until it "
           f"fails, and fits in a box of half-side epsilon = {epsilon:g} m",
           f"the team starts the certified stop {r['latency_s']:g} s after the failure"]
    if kind.endswith("link-loss") or kind == "fall":
        out.append(f"at the failure the vehicle's velocity is within {r['speed_margin_ms']:g} m/s + "
                   f"{r['speed_margin_rel']:g} |v| of the desired one on each axis")
    if kind == "px4-link-loss":
        out.append(f"PX4 keeps its last setpoint for COM_OF_LOSS_T = {r['keep_s']:g} s, then "
                   f"{'Hold' if r['action'] == 'hold' else 'Land'} (COM_OBL_RC_ACT = "
                   f"{5 if r['action'] == 'hold' else 4}) from the braking stop point (MPC_ACC_HOR = "
                   f"{r['brake_accel_ms2']:g} m/s^2, MPC_JERK_AUTO = {r['brake_jerk_ms3']:g} m/s^3)")
    elif kind == "ardupilot-link-loss":
        out.append(f"ArduPilot GUIDED flies its last target on for GUID_TIMEOUT = {r['keep_s']:g} s, "
                   f"then stops at the target (WPNAV_ACCEL = {r['brake_accel_ms2']:g} m/s^2, "
                   f"PSC_JERK_XY = {r['brake_jerk_ms3']:g} m/s^3)")
    elif kind == "fall":
        out.append("the failed vehicle falls freely (motors stopped) to the ground, drag neglected")
    elif kind == "push":
        out.append(f"the pushed vehicle stays within delta + {r['push_m']:g} m of its own stopping "
                   "path")
    if kind.endswith("link-loss"):
        out.append(f"braking overshoots its bound by at most {r['brake_margin_m']:g} m + "
                   f"{r['brake_margin_rel']:g} of the braking distance")
    return out


def failure_kinds_for(mission: Mission) -> tuple[str, ...]:
    """The kinds `dcdc certify MISSION.npz` reports (all of them)."""
    return KINDS


def with_kind(model: FailureModel, kind: str) -> FailureModel:
    """`model` for another kind (the other numbers kept)."""
    return replace(model, kind=kind)
