"""ArduPilot DataFlash (.bin) -> :class:`FlightLog`, with pymavlink's DFReader.

Messages read (ArduPilot's NED and body FRD, converted to ENU / FLU; DFReader
applies the multipliers the log's FMTU messages give, so positions are in
metres):

- required: ``PSCN``, ``PSCE``, ``PSCD`` (AC_PosControl per axis: the
  setpoint, unless ``GUIP`` has it, is the position controller's desired input ``DP*`` / ``DV*`` / ``DA*`` where the
  version logs them, else its target ``TP*`` / ``TV*`` / ``TA*``; the
  estimate ``P*`` / ``V*``; the inertial-nav acceleration ``A*``; and the
  loops' outputs, ``TV*`` and ``TA*``), ``MODE`` (``ModeNum``, 4 = GUIDED);
- the setpoint as GUIDED received it: ``GUIP`` (pX..aZ), when logged;
- for the fits: ``ATT`` (Roll, Pitch, Yaw and DesRoll, DesPitch, degrees),
  ``CTUN`` (``ThO``, the throttle out, 0..1, in ArduPilot's linearised
  thrust), ``PARM`` (every parameter);
- the truth where the log has it (SITL): ``SIM`` (Roll, Pitch, Yaw) and
  ``SIM2`` (PN PE PD VN VE VD from home).

DFReader skips damaged bytes, printing what it skipped; the reader counts
those reports and calls a log with any corrupt.
"""
from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from .log import (RATE_HZ, FlightLog, LogError, euler_ned_to_rotation, fresh, hold, hold_trajectory,
                  interpolate, interpolate_rotation, ned, quaternion_ned_to_rotation, read_head,
                  uniform_clock)

GUIDED = 4  # ArduCopter mode number
REQUIRED = ("PSCN", "PSCE", "PSCD", "MODE")
OPTIONAL = ("GUIP", "ATT", "CTUN", "PARM", "SIM", "SIM2")
HEADER = b"\xa3\x95\x80"  # the first FMT message


def _collect(reader, types) -> dict[str, dict[str, list]]:
    out: dict[str, dict[str, list]] = {name: {} for name in types}
    while True:
        m = reader.recv_match(type=list(types))
        if m is None:
            return out
        name = m.get_type()
        table = out[name]
        for column in m.fmt.columns:
            table.setdefault(column, []).append(getattr(m, column))


def _guided_target(guip: dict, time_s: np.ndarray, position: np.ndarray):
    """GUIP's position / velocity / acceleration targets as ENU arrays on
    their own clock, or None. Copter 4.7 and later log them NED in metres;
    earlier ones NEU (z up; FMTU's multiplier makes the cm metres): the
    frame is the one whose z agrees with the estimate's. Rows that carry a
    location (latitude, longitude) instead of metres are left out."""
    if len(guip.get("TimeUS", [])) < 10 or not all(k in guip for k in ("pX", "vX")):
        return None
    t = guip["TimeUS"] / 1e6
    p = np.stack([guip[k].astype(float) for k in ("pX", "pY", "pZ")], axis=-1)
    v = np.stack([guip[k].astype(float) for k in ("vX", "vY", "vZ")], axis=-1)
    a = (np.stack([guip[k].astype(float) for k in ("aX", "aY", "aZ")], axis=-1)
         if all(k in guip for k in ("aX", "aY", "aZ")) else None)
    ok = np.all(np.abs(p) < 1e5, axis=1) & np.all(np.isfinite(p), axis=1)
    if ok.sum() < 10:
        return None
    t, p, v = t[ok], p[ok], v[ok]
    a = a[ok] if a is not None else None
    up = np.interp(t, time_s, position[:, 2])  # the estimate's height (ENU z) at the targets
    if np.median(np.abs(p[:, 2] - up)) < np.median(np.abs(-p[:, 2] - up)):
        frame = "NEU"   # z up: east = y, north = x
        conv = lambda x: np.stack([x[:, 1], x[:, 0], x[:, 2]], axis=-1)  # noqa: E731
    else:
        frame = "NED"
        conv = lambda x: ned(x[:, 0], x[:, 1], x[:, 2])  # noqa: E731
    return t, conv(p), conv(v), (conv(a) if a is not None else None), frame


def read_dataflash(path: str | Path, rate_hz: float = RATE_HZ) -> FlightLog:
    """Reads one ArduPilot DataFlash log. Raises LogError naming the file
    and what is missing or damaged."""
    from pymavlink import DFReader

    path = Path(path)
    head = read_head(path, 3, "an ArduPilot DataFlash log")
    if head != HEADER:
        raise LogError(f"{path}: not an ArduPilot DataFlash log (it does not begin with an FMT message)")
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
            try:
                raw = _collect(reader, REQUIRED + OPTIONAL)
            finally:
                reader.data_map.close()
                reader.filehandle.close()
    except Exception as error:  # DFReader raises what struct and mmap raise
        raise LogError(f"{path}: cannot be parsed as a DataFlash log: {error}") from None
    damaged = [line for line in chatter.getvalue().splitlines()
               if line.startswith(("Skipped", "Failed", "bad msg"))]
    if damaged:
        raise LogError(f"{path}: corrupt DataFlash log ({len(damaged)} damaged stretch(es); "
                       f"first: {damaged[0]})")
    missing = [name for name in REQUIRED if len(raw[name].get("TimeUS", [])) < (1 if name == "MODE" else 2)]
    if missing:
        raise LogError(f"{path}: the log has no {', '.join(missing)} messages "
                       f"(needed: {', '.join(REQUIRED)}; set LOG_BITMASK to log the position "
                       f"controller, and fly a mode change into GUIDED)")

    arrays = {name: {k: np.asarray(v) for k, v in table.items()} for name, table in raw.items()}
    psc = [arrays[n] for n in ("PSCN", "PSCE", "PSCD")]
    axis = ("N", "E", "D")
    lengths = {len(a["TimeUS"]) for a in psc}
    count = min(lengths)
    time_s = psc[0]["TimeUS"][:count] / 1e6
    if np.any(np.diff(time_s) <= 0):
        order = np.argsort(time_s, kind="stable")
    else:
        order = np.arange(count)
    time_s = time_s[order]

    def column(prefix: str) -> np.ndarray | None:
        names = [f"{prefix}{a}" for a in axis]
        if not all(n in p for n, p in zip(names, psc)):
            return None
        return ned(*(np.asarray(p[n][:count], float)[order] for n, p in zip(names, psc)))

    t0 = float(time_s[0])
    t = uniform_clock(t0, float(time_s[-1]), rate_hz)
    desired = column("DP") is not None
    sp_p = column("DP") if desired else column("TP")
    sp_v, sp_a = column("DV"), column("DA")
    position, velocity = column("P"), column("V")
    if sp_p is None or position is None or velocity is None or sp_v is None:
        raise LogError(f"{path}: PSCN/PSCE/PSCD lack the position and velocity fields "
                       f"(TP*, P*, DV*, V*) this reader knows")
    mode = arrays["MODE"]
    mode_num = hold(mode["TimeUS"] / 1e6, np.asarray(mode["ModeNum"], float), t)
    prefix = "DP*, DV*, DA*" if desired else "TP*, DV*, DA*"
    out = FlightLog(
        path=str(path), autopilot="ardupilot", t=t - t0,
        position=interpolate(time_s, position, t), velocity=interpolate(time_s, velocity, t),
        **dict(zip(("sp_position", "sp_velocity", "sp_acceleration"),
                   hold_trajectory(time_s, sp_p, sp_v, sp_a, t))),
        controlled=mode_num == GUIDED,
        sources={"position": "PSCN/PSCE/PSCD P*", "velocity": "PSCN/PSCE/PSCD V*",
                 "setpoint": f"PSCN/PSCE/PSCD {prefix}", "controlled": "MODE.ModeNum == 4"})
    guip = _guided_target(arrays["GUIP"], time_s, position)
    if guip is not None:  # the target as GUIDED received it, every one the bridge sent
        t_g, p_g, v_g, a_g, frame = guip
        out.sp_position, out.sp_velocity, out.sp_acceleration = hold_trajectory(t_g, p_g, v_g, a_g, t)
        out.sources["setpoint"] = f"GUIP ({frame})"
    acceleration = column("A")
    if acceleration is not None:
        out.acceleration = interpolate(time_s, acceleration, t)
        out.sources["acceleration"] = "PSCN/PSCE/PSCD A*"
    tp, tv, ta = column("TP"), column("TV"), column("TA")
    if tp is not None and tv is not None and ta is not None:
        out.loop_position_sp = hold(time_s, tp, t)
        out.loop_velocity_sp = hold(time_s, tv, t)
        out.loop_acceleration_sp = hold(time_s, ta, t)
        out.loop_fresh = fresh(time_s, t)
        out.sources["loop"] = "PSCN/PSCE/PSCD TV*, TA*"

    att = arrays["ATT"]
    if len(att.get("TimeUS", [])) >= 2:
        ta_s = att["TimeUS"] / 1e6
        r = euler_ned_to_rotation(*(np.radians(att[k].astype(float)) for k in ("Roll", "Pitch", "Yaw")))
        out.attitude = interpolate_rotation(ta_s, r, t)
        out.sources["attitude"] = "ATT Roll, Pitch, Yaw"
        if "DesRoll" in att and "DesPitch" in att:
            roll, pitch = np.radians(att["DesRoll"].astype(float)), np.radians(att["DesPitch"].astype(float))
            tilt = np.degrees(np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1, 1)))
            out.tilt_sp_deg = hold(ta_s, tilt, t)
            out.sources["tilt_sp_deg"] = "ATT DesRoll, DesPitch"
    ctun = arrays["CTUN"]
    if len(ctun.get("TimeUS", [])) >= 2 and "ThO" in ctun:
        out.thrust_sp = hold(ctun["TimeUS"] / 1e6, ctun["ThO"].astype(float), t)
        out.sources["thrust_sp"] = "CTUN ThO"
    sim2 = arrays["SIM2"]
    if len(sim2.get("TimeUS", [])) >= 2:
        ts = sim2["TimeUS"] / 1e6
        out.truth_position = interpolate(ts, ned(sim2["PN"], sim2["PE"], sim2["PD"]), t)
        out.truth_velocity = interpolate(ts, ned(sim2["VN"], sim2["VE"], sim2["VD"]), t)
        out.sources["truth"] = "SIM2"
    sim = arrays["SIM"]
    if len(sim.get("TimeUS", [])) >= 2:
        if all(f"Q{k}" in sim for k in range(1, 5)):  # the quaternion: no multiplier to get wrong
            q = np.stack([sim[f"Q{k}"].astype(float) for k in range(1, 5)], axis=-1)
            r, how = quaternion_ned_to_rotation(q), "SIM Q1..Q4"
        else:  # Roll, Pitch, Yaw: centidegrees in the file, degrees once FMTU's multiplier applies
            angles = [sim[k].astype(float) for k in ("Roll", "Pitch", "Yaw")]
            if max(np.nanmax(np.abs(a)) for a in angles) > 400.0:
                angles = [a / 100.0 for a in angles]
            r, how = euler_ned_to_rotation(*(np.radians(a) for a in angles)), "SIM Roll, Pitch, Yaw"
        out.truth_attitude = interpolate_rotation(sim["TimeUS"] / 1e6, r, t)
        out.sources["truth_attitude"] = how
    parm = arrays["PARM"]
    out.parameters = {str(n): float(f"{v:.7g}")  # float32 in the file
                      for n, v in zip(parm.get("Name", []), parm.get("Value", []))}
    return out
