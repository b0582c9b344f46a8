"""Vehicle profiles: the body and the autopilot a plan is flown with.

A scenario's ``[vehicle]`` table names one profile and may override any of
its numbers (docs/simulator.md, "Vehicle profiles", lists each with its
unit, default and source):

- ``paper``: the paper's Table I quadcopter under IOFL, no drag; the default,
  so the paper's figures stay as they are;
- ``px4``: PX4 SIH's quadcopter (airframe 10040 ``sihsim_quadx``: 1 kg, linear
  drag 1 N s/m, 4 x 5 N, 50 ms motor lag) under PX4's default multicopter
  position control (MPC_*) in offboard mode;
- ``ardupilot``: ArduPilot SITL's default quad (3 kg, quadratic and momentum
  drag from its reference test at 15.08 m/s and 45 degrees) under ArduPilot
  Copter's default position control (PSC_*, WPNAV_*, ANGLE_MAX) in GUIDED.

Body keys (all profiles): mass_kg, ixx, iyy, izz, arm_m, layout, max_thrust_n
(all rotors together), motor_time_constant_s, drag_linear, drag_quadratic
(three numbers, body x y z, or one for all), angular_drag. Autopilot keys:
the stack's own parameter names (dcdc._core.Px4Params.names(),
ArduPilotParams.names()). And ``model_margin``: how far real flights
exceeded the profile's predicted bound, as a fraction (dcdc.predict
multiplies its bound by 1 + margin); each profile's default is
:data:`MODEL_MARGINS`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from . import _core

NAMES = ("paper", "px4", "ardupilot")

# Body keys: (low, high, unit, meaning). Vectors are per body axis.
BODY_KEYS: dict[str, tuple[float, float, str, str]] = {
    "mass_kg": (1e-3, 1e3, "kg", "mass"),
    "ixx": (1e-6, 1e3, "kg m^2", "moment of inertia about body x"),
    "iyy": (1e-6, 1e3, "kg m^2", "moment of inertia about body y"),
    "izz": (1e-6, 1e3, "kg m^2", "moment of inertia about body z"),
    "arm_m": (1e-3, 10.0, "m", "centre to rotor axis"),
    "max_thrust_n": (1e-3, 1e5, "N", "thrust of all rotors at full command"),
    "motor_time_constant_s": (0.0, 1.0, "s", "first-order motor lag"),
    "drag_linear": (0.0, 1e3, "N s/m", "linear drag per body axis"),
    "drag_quadratic": (0.0, 1e3, "N s^2/m^2", "quadratic drag per body axis"),
    "angular_drag": (0.0, 1e3, "N m s/rad", "angular damping"),
}
VECTOR_KEYS = ("drag_linear", "drag_quadratic")
LAYOUTS = ("plus", "x")

#: The px4 profile's estimator error: PX4 SIH's EKF2 velocity estimate
#: against the rate of its own position estimate, measured from the reference
#: logs (dcdc.calibration.estimator_error over lap60 and lap120, all four
#: vehicles; docs/simulator.md, "Estimator error"). 0 turns it off.
PX4_SIH_ESTIMATOR = {"EST_VEL_NOISE_XY": 0.184, "EST_VEL_NOISE_Z": 0.141, "EST_VEL_TAU": 3.25}

#: The model margin of each profile (key ``model_margin``): the largest
#: fraction by which a real flight's maximum tracking error exceeded the
#: profile's 95% upper bound of the p99 for that flight (for a profile with
#: nothing random, its one flight), over the flights it was calibrated on
#: and held-out ones (bench/margin_bench.py; bench/RESULTS.md, "The
#: prediction as a bound" and "The ardupilot profile's margin"). None: no
#: real flights to measure it on, and dcdc.predict says so beside its bound.
MODEL_MARGINS: dict[str, tuple[float | None, str]] = {
    "paper": (None, "the paper's Table I model: no real flights to measure it on"),
    # The real PX4's maximum against the bound over 299 replays, per vehicle of
    # lap60 and lap120: at most 0.993 of it in-sample, 1.001 held out (lap120
    # vehicle 1, EST_* measured from lap60 only): 0.0009, rounded up.
    "px4": (0.001, "measured on the reference PX4 SIH flights lap60 and lap120, in-sample and held out "
                   "(bench/margin_bench.py): a real maximum at most 1.001 x the profile's bound"),
    # Six real ArduPilot Copter SITL flights of the paper plan (4 and 16 vehicles, 3.5-7 m/s):
    # the monitor's maximum over the whole watched mission against the profile's prediction
    # of the mission the bridge flew (dcdc.flights): at most 1.1496 x, rounded up.
    "ardupilot": (0.15, "measured on 6 real ArduPilot Copter SITL flights of the paper plan, 4 and 16 "
                        "vehicles (tests/data/flights/ardupilot.json, dcdc.flights, bench/margin_bench.py "
                        "--flights): a real maximum at most 1.15 x the profile's prediction"),
}
MARGIN_KEY = "model_margin"
MARGIN_RANGE = (0.0, 10.0)

# A nominal rotor speed at full thrust for bodies given by their thrust:
# only b w^2 matters to the dynamics (no rotor inertia in these bodies).
_NOMINAL_MAX_ROTOR_SPEED = 1000.0  # rad/s


def _body(mass_kg: float, ixx: float, iyy: float, izz: float, arm_m: float, layout: str,
          max_thrust_n: float, yaw_torque_per_rotor_nm: float, motor_time_constant_s: float,
          drag_linear, drag_quadratic, angular_drag: float) -> _core.QuadParams:
    q = _core.QuadParams()
    q.mass_kg, q.ixx, q.iyy, q.izz, q.arm_m, q.layout = mass_kg, ixx, iyy, izz, arm_m, layout
    w = _NOMINAL_MAX_ROTOR_SPEED
    q.thrust_factor = max_thrust_n / (4.0 * w * w)
    q.drag_factor = yaw_torque_per_rotor_nm / (w * w)
    q.max_rotor_speed = w
    q.rotor_inertia = 0.0
    q.motor_time_constant_s = motor_time_constant_s
    q.drag_linear = np.asarray(drag_linear, dtype=float)
    q.drag_quadratic = np.asarray(drag_quadratic, dtype=float)
    q.angular_drag = angular_drag
    return q


def _sih_body() -> _core.QuadParams:
    """PX4 SIH, airframe 10040 (SIH_* defaults; reference/px4-sih/parameters.json)."""
    return _body(mass_kg=1.0, ixx=0.025, iyy=0.025, izz=0.03,
                 arm_m=0.2 * math.sqrt(2.0), layout="x",   # SIH_L_ROLL = SIH_L_PITCH = 0.2 m
                 max_thrust_n=4 * 5.0,                      # SIH_T_MAX = 5 N per rotor
                 yaw_torque_per_rotor_nm=0.1,               # SIH_Q_MAX
                 motor_time_constant_s=0.05,                # SIH_T_TAU
                 drag_linear=[1.0, 1.0, 1.0],               # SIH_KDV, N s/m (world = body: isotropic)
                 drag_quadratic=[0.0, 0.0, 0.0],
                 angular_drag=0.025)                        # SIH_KDW


def _ardupilot_body() -> _core.QuadParams:
    """ArduPilot SITL's default multicopter (libraries/SITL/SIM_Frame: 3 kg,
    0.35 m diagonal, hover throttle 0.39, reference test 15.08 m/s at 45
    degrees). Its drag: at the reference the drag equals m g tan 45 = 29.4 N,
    of which the momentum drag (0.2 v sqrt(T rho A), A = 0.385 m^2) is 6.5 N
    at hover thrust, linear in v, on body x and y; the rest is quadratic,
    0.5 rho areaCd = 0.101 N s^2/m^2 on every axis (rho = 1.156 kg/m^3 at its
    593 m reference altitude). Angular damping: 400/120 of the body rate per
    second (its terminal rotation rate), J * 3.33 1/s."""
    mass, rho = 3.0, 1.156
    drag_force = mass * 9.81 * math.tan(math.radians(45.0))
    cos_tilt = math.cos(math.radians(45.0))
    airspeed_bf = 15.08 * cos_tilt
    thrust_ref = mass * 9.81 / cos_tilt
    momentum = cos_tilt * 0.2 * airspeed_bf * math.sqrt(thrust_ref * rho * 0.385)
    area_cd = (drag_force - momentum) / (0.5 * rho * 15.08 ** 2)
    hover_momentum = 0.2 * math.sqrt(mass * 9.81 * rho * 0.385)  # N per m/s at hover thrust
    inertia = 0.05  # kg m^2, estimated (3 kg, 0.175 m arms); SITL estimates it from the mass
    return _body(mass_kg=mass, ixx=inertia, iyy=inertia, izz=1.6 * inertia,
                 arm_m=0.35 / 2, layout="x",
                 # Hover at 0.39 motor output on MOT_THST_EXPO = 0.65's curve
                 # (thrust fraction 0.35 u + 0.65 u^2 = 0.235): T/W 4.25.
                 max_thrust_n=mass * 9.81 / (0.35 * 0.39 + 0.65 * 0.39 ** 2),
                 yaw_torque_per_rotor_nm=0.3,
                 motor_time_constant_s=0.05,
                 drag_linear=[hover_momentum, hover_momentum, 0.0],
                 drag_quadratic=[0.5 * rho * area_cd] * 3,
                 angular_drag=inertia * 400.0 / 120.0)


@dataclass
class Profile:
    """A vehicle profile with its overrides applied.

    ``controller`` is what :func:`dcdc.simulate` flies it with ("iofl" for
    paper, "px4", "ardupilot"); ``quad`` the body; ``px4`` / ``ardupilot``
    the autopilot's parameters (None for paper).
    """

    name: str
    controller: str
    quad: _core.QuadParams
    px4: Any = None
    ardupilot: Any = None
    overrides: dict[str, Any] = field(default_factory=dict)
    model_margin: float | None = None   # fraction; None: not measured (MODEL_MARGINS)
    margin_source: str = ""             # where model_margin comes from, in words

    def bank_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of dcdc._core.VehicleBank for this profile (the
        paper profile's body under SE(3): the bank has no plan snap for IOFL)."""
        kw: dict[str, Any] = {"params": self.quad,
                              "controller": "se3" if self.controller == "iofl" else self.controller}
        if self.px4 is not None:
            kw["px4"] = self.px4
        if self.ardupilot is not None:
            kw["ardupilot"] = self.ardupilot
        return kw

    # -- limits, for feasibility (see limits() below)
    @property
    def tilt_max_deg(self) -> float:
        if self.controller == "px4":
            return self.px4.MPC_TILTMAX_AIR
        if self.controller == "ardupilot":
            return self.ardupilot.ANGLE_MAX
        return 90.0

    @property
    def max_thrust_n(self) -> float:
        thrust = self.quad.max_thrust
        if self.controller == "px4":
            thrust *= self.px4.MPC_THR_MAX
        return thrust


# The limits that make a plan infeasible (the acceleration limit only advises).
HARD_LIMITS = ("tilt_deg", "thrust_n", "speed_mps")


def limits(vehicle: Profile) -> dict[str, float | None]:
    """The profile's limits (None where it has none): tilt (deg), thrust
    (N), horizontal speed (m/s) and horizontal acceleration (m/s^2), as
    dcdc.feasibility checks them and the fit's penalty keeps within them."""
    speed = acc = None
    if vehicle.controller == "px4":
        speed, acc = vehicle.px4.MPC_XY_VEL_MAX, vehicle.px4.MPC_ACC_HOR_MAX
    elif vehicle.controller == "ardupilot":
        speed = vehicle.ardupilot.WPNAV_SPEED
    return {"tilt_deg": vehicle.tilt_max_deg if vehicle.tilt_max_deg < 90 else None,
            "thrust_n": vehicle.max_thrust_n, "speed_mps": speed, "acceleration_mps2": acc}


def _drag_acceleration(vehicle: Profile, v: np.ndarray) -> np.ndarray:
    """F_d / m for velocities v (..., 3), body level."""
    q = vehicle.quad
    d1 = np.asarray(q.drag_linear, dtype=float)
    d2 = np.asarray(q.drag_quadratic, dtype=float)
    return -(d1 * v + d2 * np.abs(v) * v) / q.mass_kg


def needs(vehicle: Profile, v: np.ndarray, a: np.ndarray) -> dict[str, np.ndarray]:
    """Tilt (deg), thrust (N) and speed (m/s) that flying velocities v and
    accelerations a (..., 3), ENU, need from the profile's body with its
    drag (evaluated with the body level; see dcdc.feasibility)."""
    f = a - _drag_acceleration(vehicle, v)
    f[..., 2] += vehicle.quad.gravity
    fn = np.linalg.norm(f, axis=-1)
    return {"tilt_deg": np.degrees(np.arccos(np.clip(f[..., 2] / np.maximum(fn, 1e-12), -1, 1))),
            "thrust_n": vehicle.quad.mass_kg * fn, "speed_mps": np.linalg.norm(v, axis=-1)}


def autopilot_keys(name: str) -> tuple[str, ...]:
    """The autopilot parameter names a profile accepts."""
    if name == "px4":
        return tuple(_core.Px4Params.names())
    if name == "ardupilot":
        return tuple(_core.ArduPilotParams.names())
    return ()


def keys(name: str) -> set[str]:
    """Every key a profile's [vehicle] table may set: its body's and its autopilot's."""
    return set(BODY_KEYS) | {"layout", MARGIN_KEY} | set(autopilot_keys(name))


def profile(name: str = "paper", overrides: Mapping[str, Any] | None = None) -> Profile:
    """The named profile with `overrides` (body and autopilot keys) applied.
    Raises ValueError naming the key and value for anything it cannot use."""
    if name not in NAMES:
        raise ValueError(f"vehicle profile must be one of {', '.join(NAMES)}, got {name!r}")
    overrides = dict(overrides or {})
    if name == "paper":
        quad, controller, px4, ardupilot = _core.QuadParams(), "iofl", None, None
    elif name == "px4":
        quad, controller, px4, ardupilot = _sih_body(), "px4", _core.Px4Params(), None
        for key, value in PX4_SIH_ESTIMATOR.items():
            setattr(px4, key, value)
    else:
        quad, controller, px4, ardupilot = _ardupilot_body(), "ardupilot", None, _core.ArduPilotParams()
    autopilot = px4 if px4 is not None else ardupilot
    margin, margin_source = MODEL_MARGINS[name]
    allowed = keys(name)
    for key, value in overrides.items():
        if key not in allowed:
            raise ValueError(f"vehicle: unknown key {key!r} for profile {name!r} "
                             f"(known: {', '.join(sorted(allowed))})")
        if key == "layout":
            if value not in LAYOUTS:
                raise ValueError(f"vehicle.layout must be 'plus' or 'x', got {value!r}")
            quad.layout = value
        elif key == MARGIN_KEY:
            low, high = MARGIN_RANGE
            if not (isinstance(value, (int, float)) and low <= value <= high):
                raise ValueError(f"vehicle.{MARGIN_KEY} must be a fraction in [{low:g}, {high:g}], got {value!r}")
            margin, margin_source = float(value), f"the scenario's [vehicle] {MARGIN_KEY}"
        elif key == "max_thrust_n":
            quad.max_rotor_speed = math.sqrt(float(value) / (4.0 * quad.thrust_factor))
        elif key in VECTOR_KEYS:
            vec = [float(value)] * 3 if np.ndim(value) == 0 else [float(v) for v in value]
            setattr(quad, key, np.array(vec))
        elif key in BODY_KEYS:
            setattr(quad, key, float(value))
        else:
            setattr(autopilot, key, float(value))
    problem = quad.is_valid()
    if problem:
        raise ValueError(f"vehicle (profile {name!r}): {problem}")
    if autopilot is not None:
        problem = autopilot.is_valid()
        if problem:
            raise ValueError(f"vehicle (profile {name!r}): {problem}")
    return Profile(name=name, controller=controller, quad=quad, px4=px4, ardupilot=ardupilot,
                   overrides=overrides, model_margin=margin, margin_source=margin_source)
