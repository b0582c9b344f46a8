"""What the logs can tell about a vehicle, each fit on its own.

Every fit takes :class:`FlightLog` s and returns a :class:`Fitted`: the
values under the profile's key names, how many samples they rest on, and a
one-line account of where they came from (the comment the [vehicle] writer
puts beside each number). A fit that finds too little in the logs returns
no values and says why; the profile's own number then stands.

- :func:`parameters`: the autopilot's parameters the log records, under the
  profile's names and in its SI units (ArduPilot's cm/s, cm/s^2 and
  centidegrees converted); PX4 SIH's body (SIH_*) where the log has it.
- :func:`drag`: per body axis x and y, the specific force along the axis
  is the drag alone (the rotors push along body z): f_b = R^T (a + g e_z),
  -f_b,i = (D1_i v_b,i + D2_i |v_b,i| v_b,i) / m, non-negative least
  squares over the airborne samples; the truth where the log has it (SITL),
  else the estimate. Body z keeps the profile's (its force is the thrust's).
- :func:`hover`: the median thrust command while hovering (speed below
  0.3 m/s, acceleration below 0.3 m/s^2, tilt below 5 degrees, 1 m above
  the lowest point of the flight), MPC_THR_HOVER / MOT_THST_HOVER, and the
  thrust of all rotors, m g / hover command (both stacks command thrust
  linearly: SIH's rotors, ArduPilot's linearised throttle).
- :func:`loops`: the position and velocity loops' horizontal response:
  v_loop - v_ff = K_p (p_loop - p) over the samples below the speed limit,
  and a_loop - a_ff = K_vp e_v + K_vi int e_v + K_vd (d/dt) e_v + c over
  contiguous controlled stretches below the tilt limit; the gains compared
  with the parameters the log records (the recorded parameter is what the
  profile flies; a gain far from it says the model does not fit).
- :func:`estimator`: the estimate's error. With the truth: e = estimate -
  truth per axis (its mean removed), the RMS and the 1/e correlation time
  of position and velocity (EST_POS_*, EST_VEL_*). Without: the velocity
  estimate against the rate of the position estimate
  (dcdc.calibration.velocity_disagreement), EST_VEL_* only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..calibration import correlation_time, velocity_disagreement
from ..profiles import Profile, autopilot_keys
from .log import FlightLog

G = 9.80665

# ArduPilot parameters the profile takes: the log's name -> (the profile's
# key, the factor to its unit, the log's unit). Copter up to 4.6 spells them
# PSC_POSXY_P, WPNAV_SPEED (cm/s), ANGLE_MAX (cdeg)...; 4.7 renamed them in
# SI (PSC_NE_POS_P, WPNAV_SPD in m/s, ATC_ANGLE_MAX in degrees) and scaled
# the vertical acceleration gains by 0.1 ("_D_ACC_P is _ACCZ_P * 0.1"); 4.8
# moved WPNAV_* to WP_* (WP_SPD, WP_ACC, ...), read from a real 4.8.0-dev log.
ARDUPILOT_PARAMETERS: dict[str, tuple[str, float, str]] = {
    **{k: (k, 1.0, "") for k in ("PSC_POSXY_P", "PSC_VELXY_P", "PSC_VELXY_I", "PSC_VELXY_D",
                                 "PSC_VELXY_FLTE", "PSC_POSZ_P", "PSC_VELZ_P", "PSC_ACCZ_P",
                                 "PSC_ACCZ_I", "PSC_ACCZ_FLTE", "MOT_THST_HOVER")},
    "PSC_VELXY_IMAX": ("PSC_VELXY_IMAX", 0.01, "cm/s^2"),
    "WPNAV_SPEED": ("WPNAV_SPEED", 0.01, "cm/s"), "WPNAV_SPEED_UP": ("WPNAV_SPEED_UP", 0.01, "cm/s"),
    "WPNAV_SPEED_DN": ("WPNAV_SPEED_DN", 0.01, "cm/s"), "WPNAV_ACCEL": ("WPNAV_ACCEL", 0.01, "cm/s^2"),
    "WPNAV_ACCEL_Z": ("WPNAV_ACCEL_Z", 0.01, "cm/s^2"), "ANGLE_MAX": ("ANGLE_MAX", 0.01, "cdeg"),
    # Copter 4.7 and later
    "PSC_NE_POS_P": ("PSC_POSXY_P", 1.0, ""), "PSC_NE_VEL_P": ("PSC_VELXY_P", 1.0, ""),
    "PSC_NE_VEL_I": ("PSC_VELXY_I", 1.0, ""), "PSC_NE_VEL_D": ("PSC_VELXY_D", 1.0, ""),
    "PSC_NE_VEL_IMAX": ("PSC_VELXY_IMAX", 1.0, "m/s^2"), "PSC_NE_VEL_FLTE": ("PSC_VELXY_FLTE", 1.0, ""),
    "PSC_D_POS_P": ("PSC_POSZ_P", 1.0, ""), "PSC_D_VEL_P": ("PSC_VELZ_P", 1.0, ""),
    "PSC_D_ACC_P": ("PSC_ACCZ_P", 10.0, "(4.7's scale, x 10)"),
    "PSC_D_ACC_I": ("PSC_ACCZ_I", 10.0, "(4.7's scale, x 10)"),
    "PSC_D_ACC_FLTE": ("PSC_ACCZ_FLTE", 1.0, ""),
    "WPNAV_SPD": ("WPNAV_SPEED", 1.0, "m/s"), "WPNAV_SPD_UP": ("WPNAV_SPEED_UP", 1.0, "m/s"),
    "WPNAV_SPD_DN": ("WPNAV_SPEED_DN", 1.0, "m/s"), "WPNAV_ACC": ("WPNAV_ACCEL", 1.0, "m/s^2"),
    "WPNAV_ACC_Z": ("WPNAV_ACCEL_Z", 1.0, "m/s^2"), "ATC_ANGLE_MAX": ("ANGLE_MAX", 1.0, "deg"),
    # Copter 4.8: AC_WPNav's group is WP_ (WP_SPD, WP_ACC... in m/s, m/s^2)
    "WP_SPD": ("WPNAV_SPEED", 1.0, "m/s"), "WP_SPD_UP": ("WPNAV_SPEED_UP", 1.0, "m/s"),
    "WP_SPD_DN": ("WPNAV_SPEED_DN", 1.0, "m/s"), "WP_ACC": ("WPNAV_ACCEL", 1.0, "m/s^2"),
    "WP_ACC_Z": ("WPNAV_ACCEL_Z", 1.0, "m/s^2"),
}
# PX4 SIH's body parameters -> the profile's body keys.
SIH_BODY = {"SIH_MASS": "mass_kg", "SIH_IXX": "ixx", "SIH_IYY": "iyy", "SIH_IZZ": "izz",
            "SIH_T_TAU": "motor_time_constant_s", "SIH_KDW": "angular_drag"}
# Parameters read and reported that the profiles cannot take (yet).
REPORTED_PREFIXES = ("ATC_", "MC_", "ANGLE_MAX", "MPC_", "PSC_", "WPNAV_", "WP_", "MOT_")


@dataclass
class Fitted:
    """One fit's outcome: values under the profile's keys (empty when the
    logs could not tell), per-key notes, and what it rests on."""

    name: str
    values: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    samples: int = 0
    summary: str = ""
    details: dict[str, Any] = field(default_factory=dict)


def _label(logs: Sequence[FlightLog]) -> str:
    return ", ".join(f"[{k + 1}]" for k in range(len(logs)))


# ------------------------------------------------------------ parameters

def parameters(logs: Sequence[FlightLog], autopilot: str) -> Fitted:
    """The recorded parameters the profile takes (the last log's value where
    logs disagree, and a note that they do)."""
    out = Fitted("parameters")
    names = set(autopilot_keys(autopilot))
    seen: dict[str, list[tuple[int, float]]] = {}
    for k, log in enumerate(logs):
        for name, value in log.parameters.items():
            seen.setdefault(name, []).append((k, value))
    unused = []
    for name, values in sorted(seen.items()):
        k, raw = values[-1]
        where = f"[{k + 1}]"
        differ = " (the logs differ; the last one's)" if len({v for _, v in values}) > 1 else ""
        if autopilot == "px4" and name in SIH_BODY:
            out.values[SIH_BODY[name]] = raw
            out.notes[SIH_BODY[name]] = f"{where} log parameter {name} (PX4 SIH's simulated body){differ}"
            continue
        if autopilot == "ardupilot" and name in ARDUPILOT_PARAMETERS:
            target, factor, unit = ARDUPILOT_PARAMETERS[name]
            value = float(f"{raw * factor:.7g}")
            how = f"log parameter {name} = {raw:g} {unit}".rstrip() if unit else f"log parameter {name}"
        elif autopilot == "px4" and name in names and name != "rate_hz":
            target, value, how = name, raw, f"log parameter {name}"
        else:
            if name.startswith(REPORTED_PREFIXES):
                unused.append(name)
            continue
        if target in ("MPC_THR_HOVER", "MOT_THST_HOVER"):
            out.details[target] = value  # the hover fit decides; see hover()
            continue
        out.values[target] = value
        out.notes[target] = f"{where} {how}{differ}"
    out.details["unused"] = unused
    out.samples = len(out.values)
    out.summary = (f"{len(out.values)} recorded parameters the profile takes"
                   + (f"; {len(unused)} more of the position and attitude control not modelled"
                      if unused else ""))
    return out


# ------------------------------------------------------------ helpers

def _states(log: FlightLog) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, str]:
    """Velocity, acceleration, attitude: the truth's where the log has it."""
    if log.truth_velocity is not None and log.truth_attitude is not None:
        v, r, what = log.truth_velocity, log.truth_attitude, "the simulator's truth"
        a = _derivative(log.t, v)
    else:
        v, r, what = log.velocity, log.attitude, "the estimate"
        a = log.acceleration if log.acceleration is not None else _derivative(log.t, v)
    return v, a, r, what


def _derivative(t: np.ndarray, x: np.ndarray, half_window_s: float = 0.1) -> np.ndarray:
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    k = max(1, int(round(half_window_s / dt)))
    out = np.full_like(x, np.nan)
    if len(x) > 2 * k:
        out[k:-k] = (x[2 * k:] - x[:-2 * k]) / (t[2 * k:] - t[:-2 * k])[:, None]
    return out


def _height_ok(log: FlightLog, margin_m: float = 1.0) -> np.ndarray:
    """At least `margin_m` above the flight's lowest point: on the truth
    where the log has it (an estimate drifts on the ground: 0.4 m at
    arming and 1 m after landing in a PX4 SIH log)."""
    z = log.truth_position[:, 2] if log.truth_position is not None else log.position[:, 2]
    low = np.nanmin(z) if np.any(np.isfinite(z)) else 0.0
    return np.isfinite(z) & (z > low + margin_m)


def _airborne(log: FlightLog) -> np.ndarray:
    return log.controlled & _height_ok(log)


def _nnls(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    from scipy.optimize import nnls
    return nnls(x, y)[0]


# ------------------------------------------------------------ drag

def drag(logs: Sequence[FlightLog], vehicle: Profile, min_speed_range: float = 2.0) -> Fitted:
    out = Fitted("drag")
    mass = vehicle.quad.mass_kg
    xs: list[list[np.ndarray]] = [[], []]
    ys: list[list[np.ndarray]] = [[], []]
    whats = set()
    for log in logs:
        v, a, r, what = _states(log)
        if r is None:
            continue
        whats.add(what)
        f = a.copy()
        f[:, 2] += vehicle.quad.gravity
        f_b = np.einsum("tji,tj->ti", r, f)     # R^T f
        v_b = np.einsum("tji,tj->ti", r, v)
        ok = _airborne(log) & np.all(np.isfinite(f_b), axis=1) & np.all(np.isfinite(v_b), axis=1)
        for i in range(2):
            xs[i].append(np.stack([v_b[ok, i], np.abs(v_b[ok, i]) * v_b[ok, i]], axis=1))
            ys[i].append(-f_b[ok, i])
    if not whats:
        out.summary = "no attitude in the logs: the profile's drag kept"
        return out
    linear = list(np.asarray(vehicle.quad.drag_linear, float))
    quadratic = list(np.asarray(vehicle.quad.drag_quadratic, float))
    fitted_axes, rms, count = [], [], 0
    data = [(np.concatenate(xs[i]), np.concatenate(ys[i])) for i in range(2)]
    spans = [np.ptp(x[:, 0]) if len(x) else 0.0 for x, _ in data]
    if min(spans) >= min_speed_range and min(len(y) for _, y in data) >= 50:
        groups = [("x", [0]), ("y", [1])]
    else:  # one body axis saw too little speed (a vehicle yawing along its path): x and y pooled
        groups = [("x and y pooled", [0, 1])]
    for axis, members in groups:
        x = np.concatenate([data[i][0] for i in members])
        y = np.concatenate([data[i][1] for i in members])
        if len(y) < 50 or np.ptp(x[:, 0]) < min_speed_range:
            continue
        c = _nnls(x, y)
        for i in members:
            linear[i], quadratic[i] = mass * c[0], mass * c[1]
        rms.append(float(np.sqrt(np.mean((x @ c - y) ** 2))))
        fitted_axes.append(f"{axis} over {np.ptp(x[:, 0]):.1f} m/s of speed")
        count += len(y)
        out.details[f"body_{axis.replace(' ', '_')}"] = {
            "linear_per_kg": float(c[0]), "quadratic_per_kg": float(c[1]),
            "rms_mps2": rms[-1], "samples": int(len(y))}
    if not fitted_axes:
        out.summary = (f"the logs span less than {min_speed_range:g} m/s of body speed: "
                       "the profile's drag kept")
        return out
    source = " and ".join(sorted(whats))
    note = (f"{_label(logs)} drag fit: body specific force vs body velocity ({source}), "
            f"{', '.join(fitted_axes)}, {count} samples, RMS {max(rms):.3f} m/s^2, "
            f"mass {mass:g} kg; body z the profile's")
    truth = {log.parameters[k] for log in logs for k in ("SIH_KDV",) if k in log.parameters}
    if truth:  # PX4 SIH's own linear drag, N s/m: what the fit should find
        note += f" (the simulator's SIH_KDV: {', '.join(f'{v:g}' for v in sorted(truth))})"
    out.values = {"drag_linear": [round(v, 4) for v in linear],
                  "drag_quadratic": [round(v, 5) for v in quadratic]}
    out.notes = {"drag_linear": note, "drag_quadratic": note}
    out.samples = count
    out.summary = note
    return out


# ------------------------------------------------------------ hover

def hover(logs: Sequence[FlightLog], vehicle: Profile, autopilot: str, min_samples: int = 25) -> Fitted:
    out = Fitted("hover")
    values = []
    for log in logs:
        if log.thrust_sp is None:
            continue
        v, a, r, _ = _states(log)
        r = log.attitude if log.attitude is not None else r
        flying = log.thrust_sp[log.controlled & np.isfinite(log.thrust_sp)]
        floor = 0.5 * float(np.median(flying)) if flying.size else 0.0  # not idling on the ground
        ok = (np.isfinite(log.thrust_sp) & (log.thrust_sp > floor) & _height_ok(log)
              & (np.linalg.norm(v, axis=1) < 0.3) & (np.linalg.norm(a, axis=1) < 0.3))
        if r is not None:
            ok &= np.nan_to_num(r[:, 2, 2], nan=0.0) > np.cos(np.radians(5.0))
        values.append(log.thrust_sp[ok])
    key = "MPC_THR_HOVER" if autopilot == "px4" else "MOT_THST_HOVER"
    if not values:
        out.summary = "no thrust command in the logs: the profile's hover thrust kept"
        return out
    u = np.concatenate(values)
    if u.size < min_samples:
        out.summary = (f"less than {min_samples / 50:g} s of hover in the logs: "
                       "the profile's hover thrust kept")
        return out
    u_h = float(np.median(u))
    if not 0.02 < u_h < 0.98:
        out.summary = f"hover thrust command {u_h:.3f} is not plausible: the profile's kept"
        return out
    mass = vehicle.quad.mass_kg
    note = (f"{_label(logs)} hover fit: median thrust command {u_h:.3f} over {u.size} hovering samples "
            f"(IQR {np.percentile(u, 25):.3f}-{np.percentile(u, 75):.3f})")
    truth = {4 * log.parameters["SIH_T_MAX"] for log in logs if "SIH_T_MAX" in log.parameters}
    if truth:  # PX4 SIH's four rotors' thrust, N
        note += f" (the simulator's 4 SIH_T_MAX: {', '.join(f'{v:g} N' for v in sorted(truth))})"
    out.values = {key: round(u_h, 4), "max_thrust_n": round(mass * vehicle.quad.gravity / u_h, 3)}
    out.notes = {key: note, "max_thrust_n": f"{_label(logs)} hover fit: m g / {u_h:.3f} with mass {mass:g} kg"}
    out.samples = int(u.size)
    out.summary = note
    return out


# ------------------------------------------------------------ loops

def loops(logs: Sequence[FlightLog], vehicle: Profile, autopilot: str) -> Fitted:
    """Effective horizontal gains (details only: the recorded parameters are
    what the profile flies)."""
    out = Fitted("loops")
    if vehicle.controller == "px4":
        vmax, tilt_max = vehicle.px4.MPC_XY_VEL_MAX, vehicle.px4.MPC_TILTMAX_AIR
        names = ("MPC_XY_P", "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC")
    else:
        vmax, tilt_max = vehicle.ardupilot.WPNAV_SPEED, vehicle.ardupilot.ANGLE_MAX
        names = ("PSC_POSXY_P", "PSC_VELXY_P", "PSC_VELXY_I", "PSC_VELXY_D")
    px, py, vx, vy = [], [], [], []
    for log in logs:
        if log.loop_velocity_sp is None or log.loop_acceleration_sp is None:
            continue
        target = log.loop_position_sp if log.loop_position_sp is not None else log.sp_position
        v_ff = np.nan_to_num(log.sp_velocity)
        a_ff = np.nan_to_num(log.sp_acceleration)
        e_p = (target - log.position)[:, :2]
        dv = (log.loop_velocity_sp - v_ff)[:, :2]
        ok = (log.controlled & np.all(np.isfinite(e_p), axis=1) & np.all(np.isfinite(dv), axis=1)
              & (np.linalg.norm(log.loop_velocity_sp[:, :2], axis=1) < 0.95 * vmax)
              & (np.linalg.norm(e_p, axis=1) < 1.0))
        if log.loop_fresh is not None:
            ok &= log.loop_fresh
        px.append(e_p[ok].ravel())
        py.append(dv[ok].ravel())
        # velocity loop, over contiguous controlled stretches
        e_v = (log.loop_velocity_sp - log.velocity)[:, :2]
        da = (log.loop_acceleration_sp - a_ff)[:, :2]
        dt = np.diff(log.t, prepend=log.t[0])
        good = log.controlled & np.all(np.isfinite(e_v), axis=1) & np.all(np.isfinite(da), axis=1)
        if log.tilt_sp_deg is not None:
            good &= np.nan_to_num(log.tilt_sp_deg, nan=90.0) < tilt_max - 1.0
        edges = np.flatnonzero(np.diff(np.concatenate([[0], good.astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2]):
            if stop - start < 100:
                continue
            sl = slice(start, stop)
            integral = np.cumsum(e_v[sl] * dt[sl, None], axis=0)
            derivative = _derivative(log.t[sl], e_v[sl])
            fine = np.all(np.isfinite(derivative), axis=1)
            if log.loop_fresh is not None:
                fine &= log.loop_fresh[sl]
            n = int(fine.sum())
            for i in range(2):
                offsets = np.zeros((n, 2))
                offsets[:, i] = 1.0  # the integrator's start and the drag it carries, per axis
                vx.append(np.column_stack([e_v[sl][fine, i], integral[fine, i], derivative[fine, i],
                                           offsets]))
                vy.append(da[sl][fine, i])
    found = {}
    if px and sum(len(p) for p in px) >= 50:
        x, y = np.concatenate(px), np.concatenate(py)
        if np.ptp(x) > 0.05:
            k = float(np.dot(x, y) / np.dot(x, x))
            found[names[0]] = {"fitted": k, "samples": int(len(x) // 2),
                               "rms": float(np.sqrt(np.mean((k * x - y) ** 2)))}
    if vx and sum(len(v) for v in vy) >= 200:
        x, y = np.concatenate(vx), np.concatenate(vy)
        c, *_ = np.linalg.lstsq(x, y, rcond=None)
        for name, value in zip(names[1:], c[:3]):
            found[name] = {"fitted": float(value), "samples": int(len(y) // 2)}
        found[names[1]]["rms"] = float(np.sqrt(np.mean((x @ c - y) ** 2)))
    recorded = {}  # under the profile's names and units (ArduPilot 4.7's spellings mapped)
    for log in logs:
        for name, value in log.parameters.items():
            if autopilot == "ardupilot" and name in ARDUPILOT_PARAMETERS:
                target, factor, _ = ARDUPILOT_PARAMETERS[name]
                if target in names:
                    recorded[target] = float(f"{value * factor:.7g}")
            elif name in names:
                recorded[name] = value
    for name, entry in found.items():
        entry["recorded"] = recorded.get(name)
        entry["profile"] = float(getattr(vehicle.px4 if vehicle.px4 is not None else vehicle.ardupilot, name))
    out.details = found
    out.samples = max((e["samples"] for e in found.values()), default=0)
    if not found:
        out.summary = "the logs hold no loop outputs (or too few unsaturated samples): no response fit"
        return out
    out.summary = "response fit (log / recorded / profile): " + ", ".join(
        f"{n} {e['fitted']:.3g} / {e['recorded'] if e['recorded'] is not None else '-'} / {e['profile']:.3g}"
        for n, e in found.items())
    out.notes = {n: f"response fit {e['fitted']:.3g} over {e['samples']} samples" for n, e in found.items()}
    return out


# ------------------------------------------------------------ estimator

def estimator(logs: Sequence[FlightLog], autopilot: str) -> Fitted:
    out = Fitted("estimator")
    truth = [log for log in logs if log.truth_position is not None and log.truth_velocity is not None]
    pos_xy, pos_z, vel_xy, vel_z, tau_p, tau_v = [], [], [], [], [], []
    if truth:
        for log in truth:
            ok = _airborne(log)
            ep = (log.position - log.truth_position)[ok]
            ev = (log.velocity - log.truth_velocity)[ok]
            fine = np.all(np.isfinite(ep), axis=1) & np.all(np.isfinite(ev), axis=1)
            ep, ev = ep[fine], ev[fine]
            if len(ep) < 100:
                continue
            ep, ev = ep - ep.mean(axis=0), ev - ev.mean(axis=0)
            dt = float(np.median(np.diff(log.t)))
            pos_xy.append(ep[:, :2]), pos_z.append(ep[:, 2])
            vel_xy.append(ev[:, :2]), vel_z.append(ev[:, 2])
            tau_p.append(correlation_time(ep[:, :2], dt))
            tau_v.append(correlation_time(ev[:, :2], dt))
        how = "estimate - the simulator's truth"
    else:
        for log in logs:
            index = np.flatnonzero(_airborne(log))
            if index.size < 100:
                continue
            index = np.arange(index[0], index[-1] + 1)
            p, v = log.position[index], log.velocity[index]
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
                continue
            b, dt = velocity_disagreement(log.t[index], p, v)
            vel_xy.append(b[:, :2]), vel_z.append(b[:, 2])
            tau_v.append(correlation_time(b[:, :2], dt))
        how = "velocity estimate vs the rate of the position estimate (no truth in the logs)"
    if not vel_xy:
        out.summary = "too few airborne samples to measure the estimator's error"
        return out
    rms = lambda parts: float(np.sqrt(np.mean(np.concatenate([p.ravel() for p in parts]) ** 2)))  # noqa: E731
    values = {"EST_VEL_NOISE_XY": rms(vel_xy), "EST_VEL_NOISE_Z": rms(vel_z),
              "EST_VEL_TAU": float(np.median(tau_v))}
    if pos_xy:
        values.update({"EST_POS_NOISE_XY": rms(pos_xy), "EST_POS_NOISE_Z": rms(pos_z),
                       "EST_POS_TAU": float(np.median(tau_p))})
    samples = sum(len(v) for v in vel_z)
    note = f"{_label(truth or logs)} estimator fit: {how}, {samples} samples"
    out.samples = samples
    for part in ("VEL", "POS"):  # no correlation time of an error that is not there
        if f"EST_{part}_TAU" in values and max(values[f"EST_{part}_NOISE_XY"], values[f"EST_{part}_NOISE_Z"]) < 1e-4:
            del values[f"EST_{part}_TAU"]
    out.details = {k: round(v, 4) for k, v in values.items()}
    out.summary = note + ": " + ", ".join(f"{k} {v:.3g}" for k, v in out.details.items())
    if autopilot == "px4":
        out.values = {k: max(round(v, 4), 0.05 if k.endswith("TAU") else 0.0) for k, v in values.items()}
        out.notes = {k: note for k in out.values}
    else:
        out.summary += " (measured only: the ardupilot profile has no estimator-error model yet)"
    return out
