"""PX4 ULog (.ulg) -> :class:`FlightLog`, with pyulog (PX4's own parser).

Topics read (PX4 uORB names; NED, body FRD, converted to ENU / FLU):

- required: ``vehicle_local_position`` (the estimate: x y z vx vy vz),
  ``trajectory_setpoint`` (the setpoint PX4 received in OFFBOARD: position,
  velocity, acceleration; NaN where not set), ``vehicle_status``
  (``nav_state``, 14 = OFFBOARD);
- for the fits: ``vehicle_attitude`` (q, the drag fit),
  ``vehicle_attitude_setpoint`` (q_d: the tilt setpoint),
  ``vehicle_thrust_setpoint`` (xyz[2], -1..0: hover thrust),
  ``vehicle_local_position_setpoint`` (vx vy vz and acceleration: the
  position and velocity loops' outputs);
- the truth where the log has it (SIH): ``vehicle_local_position_groundtruth``,
  ``vehicle_attitude_groundtruth``.

The parameters: the log's initial ones, updated by every change it records.
"""
from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from .log import (RATE_HZ, FlightLog, LogError, fresh, hold, hold_trajectory, interpolate, read_head,
                  interpolate_rotation, ned, quaternion_ned_to_rotation, tilt_deg, uniform_clock)

OFFBOARD = 14  # vehicle_status.nav_state

REQUIRED = ("vehicle_local_position", "trajectory_setpoint", "vehicle_status")
OPTIONAL = ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_thrust_setpoint",
            "vehicle_local_position_setpoint", "vehicle_local_position_groundtruth",
            "vehicle_attitude_groundtruth")
TOPICS = REQUIRED + OPTIONAL

ULOG_MAGIC = b"ULog\x01\x12\x35"


def _vector(data: dict, name: str) -> np.ndarray:
    return np.stack([data[f"{name}[{k}]"] for k in range(3)], axis=-1).astype(float)


def read_ulog(path: str | Path, rate_hz: float = RATE_HZ) -> FlightLog:
    """Reads one PX4 ULog. Raises LogError naming the file and what is
    missing or damaged."""
    from pyulog import ULog
    from pyulog.core import ULogException

    path = Path(path)
    head = read_head(path, 16, "a PX4 ULog")
    if not head.startswith(ULOG_MAGIC[:4]):
        raise LogError(f"{path}: not a PX4 ULog (it does not begin with the ULog header)")
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter), path.open("rb") as f:
            ulog = ULog(f, list(TOPICS))
    except (ULogException, Exception) as error:  # pyulog raises bare errors on damaged files too
        raise LogError(f"{path}: cannot be parsed as a PX4 ULog: {error}") from None
    if ulog.file_corruption:
        raise LogError(f"{path}: corrupt or truncated ULog (pyulog found damaged data"
                       f"{': ' + chatter.getvalue().strip().splitlines()[-1] if chatter.getvalue().strip() else ''})")
    datasets = {}
    for d in ulog.data_list:
        if d.name in TOPICS and d.multi_id == 0 and len(d.data["timestamp"]) > 0:
            datasets[d.name] = d.data
    missing = [name for name in REQUIRED if name not in datasets or len(datasets[name]["timestamp"]) < 2]
    if missing:
        raise LogError(f"{path}: the log has no {', '.join(missing)} data "
                       f"(needed: {', '.join(REQUIRED)}; the logger profile must record them)")

    lp = datasets["vehicle_local_position"]
    t_lp = lp["timestamp"] / 1e6
    t0 = float(t_lp[0])
    t = uniform_clock(t0, float(t_lp[-1]), rate_hz)
    sec = lambda data: data["timestamp"] / 1e6  # noqa: E731
    sources = {"position": "vehicle_local_position", "velocity": "vehicle_local_position",
               "setpoint": "trajectory_setpoint", "controlled": "vehicle_status.nav_state == 14"}

    ts = datasets["trajectory_setpoint"]
    sp = dict(zip(("position", "velocity", "acceleration"), hold_trajectory(
        sec(ts), *(ned(*_vector(ts, key).T) for key in ("position", "velocity", "acceleration")), t)))
    st = datasets["vehicle_status"]
    nav = hold(sec(st), st["nav_state"].astype(float), t)
    out = FlightLog(
        path=str(path), autopilot="px4", t=t - t0,
        position=interpolate(t_lp, ned(lp["x"], lp["y"], lp["z"]), t),
        velocity=interpolate(t_lp, ned(lp["vx"], lp["vy"], lp["vz"]), t),
        sp_position=sp["position"], sp_velocity=sp["velocity"], sp_acceleration=sp["acceleration"],
        controlled=nav == OFFBOARD, sources=sources)

    if all(k in lp for k in ("ax", "ay", "az")):
        out.acceleration = interpolate(t_lp, ned(lp["ax"], lp["ay"], lp["az"]), t)
        sources["acceleration"] = "vehicle_local_position ax ay az"
    if "vehicle_attitude" in datasets:
        att = datasets["vehicle_attitude"]
        out.attitude = interpolate_rotation(sec(att), quaternion_ned_to_rotation(_q(att, "q")), t)
        sources["attitude"] = "vehicle_attitude"
    if "vehicle_attitude_setpoint" in datasets:
        asp = datasets["vehicle_attitude_setpoint"]
        tilt = tilt_deg(quaternion_ned_to_rotation(_q(asp, "q_d")))
        out.tilt_sp_deg = hold(sec(asp), tilt, t)
        sources["tilt_sp_deg"] = "vehicle_attitude_setpoint.q_d"
    if "vehicle_thrust_setpoint" in datasets:
        th = datasets["vehicle_thrust_setpoint"]
        out.thrust_sp = hold(sec(th), -th["xyz[2]"].astype(float), t)
        sources["thrust_sp"] = "vehicle_thrust_setpoint.xyz[2]"
    if "vehicle_local_position_setpoint" in datasets:
        ls = datasets["vehicle_local_position_setpoint"]
        out.loop_position_sp = hold(sec(ls), ned(ls["x"], ls["y"], ls["z"]), t)
        out.loop_velocity_sp = hold(sec(ls), ned(ls["vx"], ls["vy"], ls["vz"]), t)
        out.loop_acceleration_sp = hold(sec(ls), ned(*_vector(ls, "acceleration").T), t)
        out.loop_fresh = fresh(sec(ls), t)
        sources["loop"] = "vehicle_local_position_setpoint"
    if "vehicle_local_position_groundtruth" in datasets:
        gt = datasets["vehicle_local_position_groundtruth"]
        out.truth_position = interpolate(sec(gt), ned(gt["x"], gt["y"], gt["z"]), t)
        out.truth_velocity = interpolate(sec(gt), ned(gt["vx"], gt["vy"], gt["vz"]), t)
        sources["truth"] = "vehicle_local_position_groundtruth"
    if "vehicle_attitude_groundtruth" in datasets:
        ag = datasets["vehicle_attitude_groundtruth"]
        out.truth_attitude = interpolate_rotation(sec(ag), quaternion_ned_to_rotation(_q(ag, "q")), t)
        sources["truth_attitude"] = "vehicle_attitude_groundtruth"

    # float32 in the file: 7 significant digits are what was set (1.1, not 1.100000024)
    parameters = {str(k): float(f"{v:.7g}") for k, v in ulog.initial_parameters.items()}
    for _, name, value in ulog.changed_parameters:
        parameters[str(name)] = float(f"{value:.7g}")
    out.parameters = parameters
    return out


def _q(data: dict, name: str) -> np.ndarray:
    return np.stack([data[f"{name}[{k}]"] for k in range(4)], axis=-1).astype(float)
