"""One flight log in the form the fits read, whatever autopilot wrote it.

A reader (``ulog`` for PX4, ``dataflash`` for ArduPilot) turns a file into a
:class:`FlightLog`: every signal resampled on one uniform clock (the log's
own, seconds from its first position estimate, ``rate_hz`` 50 by default) by
holding the last value logged (a setpoint is what the autopilot last
received; no value before the first), in dcdc's frame, ENU metres (x east,
y north, z up), body axes FLU (x forward, y left, z up). What a log does
not hold is None; what the fits cannot do without makes the reader raise
:class:`LogError`, naming the file and the missing topic or message.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

RATE_HZ = 50.0

# NED (x north, y east, z down) -> ENU, and FRD body -> FLU body.
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


class LogError(ValueError):
    """A log that cannot be calibrated from: not a log, corrupt, truncated,
    empty, or without the topics / messages the fits need. The message
    starts with the file's path."""


@dataclass
class FlightLog:
    """One vehicle's flight, resampled (module docstring).

    Arrays are (T,) or (T, 3) float64 on ``t`` (s); rotations (T, 3, 3)
    body FLU -> world ENU. ``controlled``: the samples flown on external
    setpoints (PX4 OFFBOARD, ArduPilot GUIDED), the ones replayed.
    ``parameters``: every parameter the log records, in the stack's own
    units (ArduPilot's centidegrees, cm/s...), its last value in the log.
    ``sources``: which topic or message each field came from.
    """

    path: str
    autopilot: str                      # "px4" or "ardupilot"
    t: np.ndarray
    position: np.ndarray                # the autopilot's estimate, ENU m
    velocity: np.ndarray                # ENU m/s
    sp_position: np.ndarray             # the setpoint received, ENU (NaN: none)
    sp_velocity: np.ndarray
    sp_acceleration: np.ndarray
    controlled: np.ndarray              # bool
    acceleration: np.ndarray | None = None      # the estimate's, ENU m/s^2 (None: differentiate)
    attitude: np.ndarray | None = None          # estimated, body FLU -> ENU
    tilt_sp_deg: np.ndarray | None = None       # tilt of the attitude setpoint
    thrust_sp: np.ndarray | None = None         # collective thrust command, 0..1
    truth_position: np.ndarray | None = None    # the simulator's truth (SITL logs)
    truth_velocity: np.ndarray | None = None
    truth_attitude: np.ndarray | None = None
    loop_position_sp: np.ndarray | None = None  # the position loop's input, ENU m
    loop_velocity_sp: np.ndarray | None = None  # the position loop's output, ENU m/s
    loop_acceleration_sp: np.ndarray | None = None  # the velocity loop's output, ENU m/s^2
    loop_fresh: np.ndarray | None = None        # bool: a loop output was logged at this sample
    parameters: dict[str, float] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return Path(self.path).name

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    @property
    def controlled_s(self) -> float:
        dt = np.diff(self.t, append=self.t[-1])
        return float(dt[self.controlled].sum())

    def replay_input(self) -> dict[str, np.ndarray]:
        """The dict :func:`dcdc.calibration.replay` flies."""
        return {"t": self.t, "position": self.position, "sp_position": self.sp_position,
                "sp_velocity": self.sp_velocity, "sp_acceleration": self.sp_acceleration,
                "offboard": self.controlled}

    def summary(self) -> dict[str, Any]:
        return {"path": self.path, "autopilot": self.autopilot, "duration_s": self.duration_s,
                "controlled_s": self.controlled_s, "samples": int(self.t.size),
                "truth": self.truth_position is not None, "parameters": len(self.parameters),
                "sources": dict(self.sources)}


def read_head(path: Path, size: int, what: str) -> bytes:
    """The first `size` bytes of a log file; LogError naming the file when
    it cannot be read or is empty (`what`: the kind of log expected)."""
    try:
        with path.open("rb") as f:
            head = f.read(size)
    except OSError as error:
        raise LogError(f"{path}: cannot read: {error.strerror or error}") from None
    if not head:
        raise LogError(f"{path}: empty file, not {what}")
    return head


def uniform_clock(start_s: float, stop_s: float, rate_hz: float = RATE_HZ) -> np.ndarray:
    count = int(np.floor((stop_s - start_s) * rate_hz + 1e-9)) + 1
    return start_s + np.arange(count) / rate_hz


def hold(t_log: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """`values` logged at `t_log` (sorted), sampled at `t` by holding the last
    value; NaN before the first."""
    values = np.asarray(values, dtype=float)
    index = np.searchsorted(t_log, t, side="right") - 1
    out = values[np.clip(index, 0, None)].copy()
    out[index < 0] = np.nan
    return out


def fresh(t_log: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Whether a new value was logged in (t[k-1], t[k]]: the samples a fit on
    a slower topic should use (the others repeat it)."""
    index = np.searchsorted(t_log, t, side="right") - 1
    return (index >= 0) & (np.diff(index, prepend=-1) > 0)


def hold_trajectory(t_log: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray | None,
                    t: np.ndarray, horizon_s: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A trajectory setpoint (position, velocity, acceleration; (N, 3), NaN
    where not set) logged at `t_log`, at `t`: the last one carried forward
    along its own velocity and acceleration for up to `horizon_s` (the
    stream the autopilot received is far denser than what a logger keeps,
    e.g. PX4's default 5 Hz of trajectory_setpoint; a plain hold would make
    a moving setpoint jump), held beyond."""
    index = np.searchsorted(t_log, t, side="right") - 1
    k = np.clip(index, 0, None)
    h = np.clip(t - t_log[k], 0.0, horizon_s)[:, None]
    a_k = np.zeros_like(p[k]) if a is None else np.nan_to_num(np.asarray(a, float)[k])
    v_k = np.asarray(v, float)[k]
    p_out = np.asarray(p, float)[k] + np.nan_to_num(v_k) * h + 0.5 * a_k * h * h
    v_out = v_k + a_k * h
    a_out = np.full_like(p_out, np.nan) if a is None else np.asarray(a, float)[k].copy()
    for x in (p_out, v_out, a_out):
        x[index < 0] = np.nan
    return p_out, v_out, a_out


def interpolate(t_log: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """`values` (N,) or (N, k) linearly interpolated at `t` (a state, not a command)."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        return np.interp(t, t_log, values, left=np.nan, right=np.nan)
    return np.stack([np.interp(t, t_log, values[:, k], left=np.nan, right=np.nan)
                     for k in range(values.shape[1])], axis=-1)


def ned(x, y, z) -> np.ndarray:
    """(N, 3) ENU from NED components."""
    return np.stack([np.asarray(y, float), np.asarray(x, float), -np.asarray(z, float)], axis=-1)


def quaternion_ned_to_rotation(q: np.ndarray) -> np.ndarray:
    """(N, 4) w x y z, body FRD -> NED (PX4's convention) -> (N, 3, 3) body FLU -> ENU."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return NED_TO_ENU @ r @ FRD_TO_FLU


def euler_ned_to_rotation(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad; ZYX, body FRD -> NED, ArduPilot's ATT) -> (N, 3, 3) body FLU -> ENU."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    r = np.empty((np.size(roll), 3, 3))
    r[:, 0, 0] = cy * cp
    r[:, 0, 1] = cy * sp * sr - sy * cr
    r[:, 0, 2] = cy * sp * cr + sy * sr
    r[:, 1, 0] = sy * cp
    r[:, 1, 1] = sy * sp * sr + cy * cr
    r[:, 1, 2] = sy * sp * cr - cy * sr
    r[:, 2, 0] = -sp
    r[:, 2, 1] = cp * sr
    r[:, 2, 2] = cp * cr
    return NED_TO_ENU @ r @ FRD_TO_FLU


def interpolate_rotation(t_log: np.ndarray, r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rotations at `t`: the nearest logged one (attitude is logged far
    faster than the 50 Hz the fits use)."""
    index = np.clip(np.searchsorted(t_log, t), 0, len(t_log) - 1)
    previous = np.clip(index - 1, 0, None)
    nearer = np.abs(t_log[previous] - t) < np.abs(t_log[index] - t)
    out = r[np.where(nearer, previous, index)].copy()
    out[(t < t_log[0]) | (t > t_log[-1])] = np.nan
    return out


def tilt_deg(r: np.ndarray) -> np.ndarray:
    """The tilt (deg) of rotations (N, 3, 3): the angle of body z from up."""
    return np.degrees(np.arccos(np.clip(r[:, 2, 2], -1.0, 1.0)))
