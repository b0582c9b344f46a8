"""Small flight logs written by the tests: a flight of a dcdc profile on
the C++ VehicleBank (the truth, hence known drag and hover thrust), written
as a PX4 ULog or an ArduPilot DataFlash log with the topics / messages
dcdc.calibrate reads, in each format's own layout (ULog: header, flag bits,
formats, parameters, subscriptions, data; DataFlash: FMT then messages). A
test can then damage them (truncate, overwrite, leave a topic out).
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from dcdc import _core
from dcdc.profiles import profile

ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def _rotation(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _quaternion(r):
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return np.array([w, x, y, z])


def fly(name: str, overrides: dict, speed: float = 4.0, radius: float = 8.0, hover_s: float = 8.0,
        lap_s: float | None = None, rate_hz: float = 50.0) -> dict[str, np.ndarray]:
    """From the ground, up to 5 m and a hover there for `hover_s`, then circles of `radius` at `speed` (the
    setpoint with its velocity and acceleration) for `lap_s` (default one
    lap); the truth and the estimate (truth + estimator position error) at
    `rate_hz`, ENU, with the controlled flag."""
    vehicle = profile(name, overrides)
    bank = _core.VehicleBank(1, rate_hz=400.0, ground_z=None, **vehicle.bank_kwargs())
    bank.set_spawn(0, np.array([radius, 0.0, 0.0]))
    bank.set_armed(np.array([True]))
    omega = speed / radius
    lap_s = lap_s if lap_s is not None else 2 * np.pi / omega
    n = int((hover_s + lap_s) * rate_hz)
    out = {k: np.zeros((n, 3)) for k in ("p", "v", "p_hat", "sp_p", "sp_v", "sp_a")}
    out.update(q=np.zeros((n, 4)), thrust=np.zeros(n), tilt_sp=np.zeros(n), t=np.arange(n) / rate_hz)
    for i in range(n):
        tau = max(0.0, out["t"][i] - hover_s)
        # ease into the circle: the angular rate ramps up over 3 s
        phase = omega * (tau * tau / 6.0 if tau < 3.0 else tau - 1.5)
        w, w_dot = omega * min(tau / 3.0, 1.0), (omega / 3.0 if 0.0 < tau < 3.0 else 0.0)
        c, s = np.cos(phase), np.sin(phase)
        sp_p = np.array([radius * c, radius * s, min(5.0, 2.0 * out["t"][i])])
        sp_v = np.array([-radius * w * s, radius * w * c, 0.0])
        sp_a = np.array([-radius * (w * w * c + w_dot * s), radius * (w_dot * c - w * w * s), 0.0])
        bank.set_setpoints(sp_p[None], sp_v[None], sp_a[None], None)
        st = bank.state()
        out["p"][i], out["v"][i], out["q"][i] = st["position"][0], st["velocity"][0], st["quaternion"][0]
        out["p_hat"][i] = st["position"][0] + bank.position_estimate_errors()[0]
        out["thrust"][i] = st["thrust"][0] / vehicle.quad.max_thrust
        out["tilt_sp"][i] = st["tilt_setpoint"][0]
        out["sp_p"][i], out["sp_v"][i], out["sp_a"][i] = sp_p, sp_v, sp_a
        bank.step(1.0 / rate_hz)
    out["controlled"] = np.ones(n, bool)
    out["controlled"][: int(1.0 * rate_hz)] = False  # a second of something else first
    return out


# ------------------------------------------------------------ ULog

def _ulog_message(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


TOPICS = {
    "vehicle_local_position": [("uint64_t", "timestamp"), ("float", "x"), ("float", "y"), ("float", "z"),
                               ("float", "vx"), ("float", "vy"), ("float", "vz")],
    "trajectory_setpoint": [("uint64_t", "timestamp"), ("float[3]", "position"), ("float[3]", "velocity"),
                            ("float[3]", "acceleration")],
    "vehicle_status": [("uint64_t", "timestamp"), ("uint8_t", "nav_state")],
    "vehicle_attitude": [("uint64_t", "timestamp"), ("float[4]", "q")],
    "vehicle_attitude_setpoint": [("uint64_t", "timestamp"), ("float[4]", "q_d")],
    "vehicle_thrust_setpoint": [("uint64_t", "timestamp"), ("float[3]", "xyz")],
    "vehicle_local_position_groundtruth": [("uint64_t", "timestamp"), ("float", "x"), ("float", "y"),
                                           ("float", "z"), ("float", "vx"), ("float", "vy"),
                                           ("float", "vz")],
    "vehicle_attitude_groundtruth": [("uint64_t", "timestamp"), ("float[4]", "q")],
}


def _px4_rows(flight: dict, topic: str, i: int) -> list[float]:
    ned = lambda x: ENU_TO_NED @ x  # noqa: E731
    q_ned = _quaternion(ENU_TO_NED @ _rotation(flight["q"][i]) @ FLU_TO_FRD)
    if topic == "vehicle_local_position":
        return [*ned(flight["p_hat"][i]), *ned(flight["v"][i])]
    if topic == "vehicle_local_position_groundtruth":
        return [*ned(flight["p"][i]), *ned(flight["v"][i])]
    if topic == "trajectory_setpoint":
        return [*ned(flight["sp_p"][i]), *ned(flight["sp_v"][i]), *ned(flight["sp_a"][i])]
    if topic == "vehicle_status":
        return [14 if flight["controlled"][i] else 4]
    if topic in ("vehicle_attitude", "vehicle_attitude_groundtruth"):
        return list(q_ned)
    if topic == "vehicle_attitude_setpoint":
        half = flight["tilt_sp"][i] / 2  # a tilt about body x
        return [np.cos(half), np.sin(half), 0.0, 0.0]
    if topic == "vehicle_thrust_setpoint":
        return [0.0, 0.0, -flight["thrust"][i]]
    raise KeyError(topic)


def write_ulog(path: Path, flight: dict, parameters: dict[str, float], topics=None,
               every: dict[str, int] | None = None) -> Path:
    """`every`: a topic logged at every k-th sample only (PX4's logger keeps
    trajectory_setpoint at 5 Hz by default)."""
    topics = list(topics or TOPICS)
    every = {"vehicle_status": 25, **(every or {})}
    out = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
    out += _ulog_message(b"B", bytes(8) + bytes(8) + bytes(24))
    packers = {}
    for topic in topics:
        fields = TOPICS[topic]
        out += _ulog_message(b"F", f"{topic}:{''.join(f'{t} {n};' for t, n in fields)}".encode())
        code = "<"
        for t, _ in fields:
            base, count = (t.split("[")[0], int(t.split("[")[1][:-1])) if "[" in t else (t, 1)
            code += {"uint64_t": "Q", "float": "f", "uint8_t": "B"}[base] * count
        packers[topic] = struct.Struct(code)
    key = b"char[9] sys_name"
    out += _ulog_message(b"I", bytes([len(key)]) + key + b"PX4 tests")
    for name, value in parameters.items():
        k = f"float {name}".encode()
        out += _ulog_message(b"P", bytes([len(k)]) + k + struct.pack("<f", value))
    for msg_id, topic in enumerate(topics):
        out += _ulog_message(b"A", struct.pack("<BH", 0, msg_id) + topic.encode())
    for i, t in enumerate(flight["t"]):
        stamp = int(round(1e6 * (1.0 + t)))
        for msg_id, topic in enumerate(topics):
            if i % every.get(topic, 1):
                continue
            out += _ulog_message(b"D", struct.pack("<H", msg_id)
                                 + packers[topic].pack(stamp, *_px4_rows(flight, topic, i)))
    path.write_bytes(bytes(out))
    return path


# ------------------------------------------------------------ DataFlash

def _fmt(type_id: int, name: str, fmt: str, columns: str) -> bytes:
    sizes = {"Q": 8, "f": 4, "B": 1, "N": 16, "Z": 64, "n": 4, "d": 8}
    length = 3 + sum(sizes[c] for c in fmt)
    return (b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", type_id, length, name.encode(), fmt.encode(),
                                          columns.encode()))


MESSAGES = {  # id, name, format, columns
    "PSCN": (200, "Qfffffffff", "TimeUS,DPN,TPN,PN,DVN,TVN,VN,DAN,TAN,AN"),
    "PSCE": (201, "Qfffffffff", "TimeUS,DPE,TPE,PE,DVE,TVE,VE,DAE,TAE,AE"),
    "PSCD": (202, "Qfffffffff", "TimeUS,DPD,TPD,PD,DVD,TVD,VD,DAD,TAD,AD"),
    "MODE": (203, "QBBB", "TimeUS,Mode,ModeNum,Rsn"),
    "ATT": (204, "Qfffff", "TimeUS,DesRoll,Roll,DesPitch,Pitch,Yaw"),
    "CTUN": (205, "Qff", "TimeUS,ThO,ThH"),
    "PARM": (206, "QNf", "TimeUS,Name,Value"),
    "SIM": (207, "Qfffffff", "TimeUS,Roll,Pitch,Yaw,Q1,Q2,Q3,Q4"),
    "SIM2": (208, "Qffffff", "TimeUS,PN,PE,PD,VN,VE,VD"),
    "GUIP": (209, "QBfffBfffffff", "TimeUS,Type,pX,pY,pZ,Terrain,vX,vY,vZ,aX,aY,aZ,Yaw"),
}


def write_dataflash(path: Path, flight: dict, parameters: dict[str, float], messages=None) -> Path:
    messages = list(messages or MESSAGES)
    out = bytearray()
    packers = {}
    for name in messages:
        type_id, fmt, columns = MESSAGES[name]
        out += _fmt(type_id, name, fmt, columns)
        packers[name] = struct.Struct("<" + fmt.replace("N", "16s"))
    emit = lambda name, *values: out.extend(  # noqa: E731
        b"\xa3\x95" + bytes([MESSAGES[name][0]]) + packers[name].pack(*values))
    if "PARM" in messages:
        for key, value in parameters.items():
            emit("PARM", 0, key.encode(), value)
    acc = np.gradient(flight["v"], flight["t"], axis=0)
    mode = None
    for i, t in enumerate(flight["t"]):
        us = int(round(1e6 * (1.0 + t)))
        if "MODE" in messages and flight["controlled"][i] != mode:
            mode = flight["controlled"][i]
            emit("MODE", us, 4 if mode else 5, 4 if mode else 5, 1)
        sp_p, sp_v, sp_a = (ENU_TO_NED @ flight[k][i] for k in ("sp_p", "sp_v", "sp_a"))
        p, v, a = ENU_TO_NED @ flight["p_hat"][i], ENU_TO_NED @ flight["v"][i], ENU_TO_NED @ acc[i]
        if "GUIP" in messages and flight["controlled"][i] and i % 2 == 0:  # 25 Hz of targets
            emit("GUIP", us, 3, *sp_p, 0, *sp_v, *sp_a, 0.0)
        for k, name in enumerate(("PSCN", "PSCE", "PSCD")):
            if name in messages:
                emit(name, us, sp_p[k], sp_p[k], p[k], sp_v[k], sp_v[k], v[k], sp_a[k], sp_a[k], a[k])
        r = ENU_TO_NED @ _rotation(flight["q"][i]) @ FLU_TO_FRD
        roll, pitch = np.degrees(np.arctan2(r[2, 1], r[2, 2])), np.degrees(-np.arcsin(r[2, 0]))
        yaw = np.degrees(np.arctan2(r[1, 0], r[0, 0]))
        if "ATT" in messages:
            emit("ATT", us, np.degrees(flight["tilt_sp"][i]), roll, 0.0, pitch, yaw)
        if "SIM" in messages:
            emit("SIM", us, roll, pitch, yaw, *_quaternion(r))
        if "SIM2" in messages:
            emit("SIM2", us, *(ENU_TO_NED @ flight["p"][i]), *(ENU_TO_NED @ flight["v"][i]))
        if "CTUN" in messages:
            emit("CTUN", us, flight["thrust"][i], flight["thrust"][i])
    path.write_bytes(bytes(out))
    return path
