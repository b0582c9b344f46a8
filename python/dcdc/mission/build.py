"""Building a mission from a plan and the team's spots on the ground
(docs/mission.md, "Phases").

Phases, on one mission clock:

  ground      at home (its z, usually 0), ``ground_s``
  takeoff     vertical climbs, all on one clock, to each agent's transit
              altitude: its lead-in's first height, plus its layer's
  transit-in  straight horizontal lines, one clock, to above the lead-in's
              first point; then (only when layered) straight down to it
  lead-in     dcdc.mavlink.tracking.lead_in: from rest to the plan's start
              position, velocity and acceleration
  plan        the plan itself
  lead-out    the bridge's hold: quintic(p_end, v_end, a_end,
              p_end + v_end T / 2, 0, 0, T), T = max(1, 1.5 max|v_end| / a)
  transit-out (when layered) straight up to the layer, then straight
              horizontal lines to above the landing spot
  landing     vertical descents, one clock, to the landing spot
  ground      on the landing spot, ``ground_s``

Every line leg is the rest-to-rest quintic profile s(u) = 10u^3 - 15u^4 +
6u^5 on one clock for all agents (the bridge's climb), lasting the longest
that the farthest agent needs at the peak speed and acceleration given.

Staggering. Straight synchronised transits keep pairs apart under the
assignment (assign.py, CAPT) but not always by 2 (delta + epsilon). The
transits are certified alone first; every pair that comes within it gets an
edge of a conflict graph, whose greedy colouring (largest class lowest)
gives each agent an altitude layer, ``layer_gap_m`` apart: agents of
different layers transit at different heights, agents of one layer on the
same lines as before. Repeated (new conflicts add edges) until the transits
certify or ``max_layers`` is reached; the notes say what was done.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from ..mavlink import tracking
from ..plan import Plan
from . import homes as _homes
from .assign import METHODS, assign
from .homes import MissionError
from .timeline import Leg, Mission, hold, line, quintic

PEAK_SPEED = 1.875  # peak / average speed of the rest-to-rest quintic
PEAK_ACCEL = 10.0 / math.sqrt(3.0)  # peak acceleration of it, times distance / T^2


@dataclass
class MissionOptions:
    """How a mission is built. None: from the vehicle profile's limits where
    it has them (MPC_* for px4, WPNAV_* for ardupilot), else the default
    named. Speeds and accelerations are the peaks of the legs' profiles."""

    ground_s: float = 1.0                    # on the ground before take-off and after landing, s
    climb_speed_ms: float | None = None      # up: 2 m/s (the bridge's), <= MPC_Z_VEL_MAX_UP / WPNAV_SPEED_UP
    descent_speed_ms: float | None = None    # down: 1 m/s, <= MPC_Z_VEL_MAX_DN / WPNAV_SPEED_DN
    transit_speed_ms: float | None = None    # horizontal: 5 m/s, <= MPC_XY_VEL_MAX / WPNAV_SPEED
    accel_ms2: float | None = None           # horizontal: 2 m/s^2, <= MPC_ACC_HOR_MAX / WPNAV_ACCEL
    vertical_accel_ms2: float | None = None  # vertical: 2 m/s^2, <= WPNAV_ACCEL_Z
    lead_accel_ms2: float = 2.0              # lead-in and lead-out, as the bridge's lead_accel_ms2
    min_leg_s: float = 1.0                   # no line leg shorter, s (as the bridge's climb)
    layer_gap_m: float | None = None         # between transit layers; None: 2 (delta + epsilon) + 1 m
    max_layers: int = 8                      # staggering gives up beyond this many layers
    assignment: str = "squares"              # squares | bottleneck | by-id (assign.py)
    landing_assignment: str | None = None    # the same for the pads; None: as assignment
    segment_s: float | None = None           # certificate segments off the plan; None: automatic
    tolerance_m: float = 0.005               # automatic segments: interpolation error at most this

    def check(self) -> str | None:
        """None when usable, else what is wrong (names the field)."""
        for name in ("climb_speed_ms", "descent_speed_ms", "transit_speed_ms", "accel_ms2",
                     "vertical_accel_ms2", "layer_gap_m", "segment_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                return f"{name} must be a positive number, got {value!r}"
        for name in ("lead_accel_ms2", "min_leg_s", "tolerance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                return f"{name} must be a positive number, got {value!r}"
        if not (math.isfinite(self.ground_s) and self.ground_s >= 0):
            return f"ground_s must be >= 0, got {self.ground_s!r}"
        if int(self.max_layers) != self.max_layers or self.max_layers < 1:
            return f"max_layers must be a positive integer, got {self.max_layers!r}"
        for name in ("assignment", "landing_assignment"):
            value = getattr(self, name)
            if value is not None and value not in METHODS:
                return f"{name} must be one of {', '.join(METHODS)}, got {value!r}"
        return None

    def resolved(self, plan: Plan) -> dict[str, Any]:
        """Every number, the profile's limits applied."""
        vehicle = plan.scenario.profile()
        px4, apm = vehicle.px4, vehicle.ardupilot

        def pick(value, default, *limits):
            if value is not None:
                return float(value)
            return float(min([default] + [x for x in limits if x is not None and x > 0]))

        out = asdict(self)
        out["climb_speed_ms"] = pick(self.climb_speed_ms, 2.0, px4 and px4.MPC_Z_VEL_MAX_UP,
                                     apm and apm.WPNAV_SPEED_UP)
        out["descent_speed_ms"] = pick(self.descent_speed_ms, 1.0, px4 and px4.MPC_Z_VEL_MAX_DN,
                                       apm and apm.WPNAV_SPEED_DN)
        out["transit_speed_ms"] = pick(self.transit_speed_ms, 5.0, px4 and px4.MPC_XY_VEL_MAX,
                                       apm and apm.WPNAV_SPEED)
        out["accel_ms2"] = pick(self.accel_ms2, 2.0, px4 and px4.MPC_ACC_HOR_MAX,
                                apm and apm.WPNAV_ACCEL)
        out["vertical_accel_ms2"] = pick(self.vertical_accel_ms2, 2.0, apm and apm.WPNAV_ACCEL_Z)
        out["layer_gap_m"] = pick(self.layer_gap_m, plan.scenario.required_m + 1.0)
        out["landing_assignment"] = self.landing_assignment or self.assignment
        out["profile"] = vehicle.name
        return out


def rest_to_rest_s(distance_m: float, speed_ms: float, accel_ms2: float, min_s: float) -> float:
    """The shortest rest-to-rest quintic over `distance_m` within a peak
    speed and a peak acceleration, `min_s` at least."""
    if distance_m <= 0:
        return min_s
    return max(min_s, PEAK_SPEED * distance_m / speed_ms,
               math.sqrt(PEAK_ACCEL * distance_m / accel_ms2))


def build_mission(plan: Plan, homes, landing="homes", options: MissionOptions | None = None,
                  certify: bool = True) -> Mission:
    """The mission of `plan` from `homes` (Spots, ``grid:SPACING``, a CSV
    path or an (N, 2|3) array, ENU m) to `landing` ("homes": the same spots,
    assigned again for the landing; or pads as Spots, a CSV path or an
    array; more pads than agents may be given). Staggers the transits until
    they certify (or says in ``notes`` why not); with `certify`, the
    certificate of the whole mission is ``mission.certificate``
    (certify.certify_mission). Raises MissionError for unusable input."""
    from .certify import certify_mission

    options = options or MissionOptions()
    problem = options.check()
    if problem:
        raise MissionError(f"mission options: {problem}")
    o = options.resolved(plan)
    n = len(plan.agent_ids)
    required = plan.scenario.required_m
    pieces = plan_core(plan, o["lead_accel_ms2"])
    start, first, last = pieces["start"], pieces["first"], pieces["last"]

    centre = start[:, :2].mean(axis=0)
    home_spots = _homes.parse(homes, n, centre, "home")
    _homes.check(home_spots, n, required, "home", exact=True)
    if isinstance(landing, str) and landing == "homes":
        pad_spots = home_spots
    else:
        pad_spots = _homes.parse(landing, n, last[:, :2].mean(axis=0), "pad")
        _homes.check(pad_spots, n, required, "pad", exact=False)
    home_of = assign(first, home_spots, plan.agent_ids, o["assignment"])
    pad_of = assign(last, pad_spots, plan.agent_ids, o["landing_assignment"])
    home = home_spots.positions_enu[home_of]
    pad = pad_spots.positions_enu[pad_of]
    for what, spot, target, verb in (("home", home, first, "lead-in's first point"),
                                     ("pad", pad, last, "lead-out's last point")):
        low = np.flatnonzero(target[:, 2] <= spot[:, 2])
        if low.size:
            i = low[0]
            raise MissionError(f"agent {plan.agent_ids[i]}: its {verb} is at z = {target[i, 2]:g} m, "
                               f"not above its {what} (z = {spot[i, 2]:g} m)")

    pieces.update(home=home, pad=pad)
    layers_in = np.zeros(n, dtype=int)
    layers_out = np.zeros(n, dtype=int)
    edges = {"transit-in": set(), "transit-out": set()}
    notes: list[str] = []
    index = {a: k for k, a in enumerate(plan.agent_ids)}
    first_round: dict[str, dict] = {}
    for _ in range(o["max_layers"] + 1):
        mission = Mission(plan, _legs(plan, o, pieces, layers_in, layers_out), home_spots, home_of,
                          pad_spots, pad_of, layers_in.copy(), layers_out.copy(), o, notes)
        partial = certify_mission(mission, phases=("transit-in", "transit-out"), conflict_margin_m=0.0)
        changed = False
        for phase in partial["phases"]:
            name = phase["phase"]
            first_round.setdefault(name, phase)
            new = {(index[a], index[b]) for a, b in phase["conflicts"]} - edges[name]
            if not new:
                continue
            edges[name] |= new
            layers = _colour(n, edges[name])
            if layers.max() + 1 > o["max_layers"]:
                continue
            target = layers_in if name == "transit-in" else layers_out
            if not np.array_equal(layers, target):
                target[:] = layers
                changed = True
        if not changed:
            break
    else:  # the last layers were never certified
        mission = Mission(plan, _legs(plan, o, pieces, layers_in, layers_out), home_spots, home_of,
                          pad_spots, pad_of, layers_in.copy(), layers_out.copy(), o, notes)
        partial = certify_mission(mission, phases=("transit-in", "transit-out"), conflict_margin_m=0.0)
    for phase in partial["phases"]:
        name = phase["phase"]
        layers = layers_in if name == "transit-in" else layers_out
        notes.append(_stagger_note(name, first_round[name], phase, layers, o["layer_gap_m"],
                                   required, o["max_layers"]))
    mission = Mission(plan, _legs(plan, o, pieces, layers_in, layers_out), home_spots, home_of,
                      pad_spots, pad_of, layers_in, layers_out, o, notes)
    if certify:
        mission.certificate = certify_mission(mission)
    return mission


def mission_from_homes(plan: Plan, homes_enu, given: Mission | None = None, landing="homes",
                       options: MissionOptions | None = None) -> Mission:
    """The mission a bridge flies from its vehicles' real homes: `homes_enu`
    (n, 3) ENU m, one row per vehicle flown, vehicle k being agent k of the
    plan (assignment by id); the plan's agents beyond n stand under their
    start. From `given` (a mission file whose homes are not where the
    vehicles stand): its other homes, its options, and its pads unless it
    lands on its homes. Certified as build_mission certifies; raises
    MissionError for unusable homes."""
    homes = np.array(homes_enu, dtype=float)
    homes[:, 2] = np.maximum(homes[:, 2], 0.0)  # (the mission's ground is z = 0 at the lowest)
    if given is None:
        spots = plan.positions([plan.t0])[0] * np.array([1.0, 1.0, 0.0])
    else:
        spots = given.home_positions.copy()
        if not lands_on_homes(given):
            landing = given.pad_positions
        options = MissionOptions(**{k: v for k, v in given.options.items()
                                    if k in MissionOptions.__dataclass_fields__})
    spots[:len(homes)] = homes
    options = replace(options or MissionOptions(), assignment="by-id")
    return build_mission(plan, _homes.from_array(spots, ids=plan.agent_ids, source="HOME_POSITION"),
                         landing, options)


def lands_on_homes(mission: Mission) -> bool:
    """The mission lands its vehicles on their homes (not on pads)."""
    return mission.pads.source == mission.homes.source and np.array_equal(
        mission.pads.positions_enu, mission.homes.positions_enu)


def plan_core(plan: Plan, lead_accel_ms2: float) -> dict[str, Any]:
    """The plan with its lead-in from rest and its lead-out to rest (the
    bridge's, dcdc.mavlink.tracking.lead_in): start (N, 3) the plan's first
    positions, first (N, 3) where the lead-in leaves from, lead_in_s; p_end,
    v_end, a_end (N, 3) the plan's last state, last (N, 3) where the
    lead-out brings each vehicle to rest, lead_out_s."""
    start = plan.positions([plan.t0])[0]
    v_end = plan.derivative([plan.tf], 1)[0]
    lead_in_s, first, _ = tracking.lead_in(plan, start, lead_accel_ms2)
    lead_out_s = max(1.0, 1.5 * float(np.max(np.linalg.norm(v_end, axis=1))) / lead_accel_ms2)
    p_end = plan.positions([plan.tf])[0]
    return dict(start=start, first=first, lead_in_s=lead_in_s, p_end=p_end, v_end=v_end,
                a_end=plan.derivative([plan.tf], 2)[0], lead_out_s=lead_out_s,
                last=p_end + v_end * lead_out_s / 2)


def core_legs(plan: Plan, p: dict[str, Any], t_start_s: float) -> list[Leg]:
    """The lead-in, the plan and the lead-out of plan_core's pieces `p`, as
    legs from `t_start_s` on."""
    zeros = np.zeros_like(p["first"])
    lead_in = Leg("lead-in", t_start_s, p["lead_in_s"],
                  quintic(p["first"], zeros, zeros, p["start"], plan.derivative([plan.t0], 1)[0],
                          plan.derivative([plan.t0], 2)[0], p["lead_in_s"]))
    flown = Leg("plan", lead_in.t_end_s, plan.tf - plan.t0)
    lead_out = Leg("lead-out", flown.t_end_s, p["lead_out_s"],
                   quintic(p["p_end"], p["v_end"], p["a_end"], p["last"], zeros, zeros, p["lead_out_s"]))
    return [lead_in, flown, lead_out]


def _legs(plan: Plan, o: dict[str, Any], p: dict[str, np.ndarray], layers_in: np.ndarray,
          layers_out: np.ndarray) -> list[Leg]:
    """The legs, end to end on the mission clock."""
    legs: list[Leg] = []
    clock = [0.0]

    def add(phase: str, duration: float, coefficients) -> None:
        legs.append(Leg(phase, clock[0], duration, coefficients))
        clock[0] += duration

    def move(phase: str, a: np.ndarray, b: np.ndarray, vertical: bool, up: bool = True) -> None:
        distance = float(np.max(np.abs(b - a).max(axis=1) if vertical else
                                np.linalg.norm((b - a)[:, :2], axis=1)))
        speed = o["climb_speed_ms"] if up else o["descent_speed_ms"]
        if not vertical:
            speed = o["transit_speed_ms"]
        accel = o["vertical_accel_ms2"] if vertical else o["accel_ms2"]
        duration = rest_to_rest_s(distance, speed, accel, o["min_leg_s"])
        add(phase, duration, line(a, b, duration))

    gap = o["layer_gap_m"]
    home, pad, first, last = p["home"], p["pad"], p["first"], p["last"]
    cruise_in = np.column_stack([home[:, :2], first[:, 2] + layers_in * gap])
    above_first = np.column_stack([first[:, :2], cruise_in[:, 2]])
    cruise_out = np.column_stack([last[:, :2], last[:, 2] + layers_out * gap])
    above_pad = np.column_stack([pad[:, :2], cruise_out[:, 2]])
    if o["ground_s"] > 0:
        add("ground", o["ground_s"], hold(home))
    move("takeoff", home, cruise_in, vertical=True, up=True)
    move("transit-in", cruise_in, above_first, vertical=False)
    if layers_in.any():
        move("transit-in", above_first, first, vertical=True, up=False)
    for leg in core_legs(plan, p, clock[0]):
        add(leg.phase, leg.duration_s, leg.coefficients)
    if layers_out.any():
        move("transit-out", last, cruise_out, vertical=True, up=True)
    move("transit-out", cruise_out, above_pad, vertical=False)
    move("landing", above_pad, pad, vertical=True, up=False)
    if o["ground_s"] > 0:
        add("ground", o["ground_s"], hold(pad))
    return legs


def _colour(n: int, edges: set[tuple[int, int]]) -> np.ndarray:
    """A greedy colouring (most constrained first) of the conflict graph;
    colours renumbered by class size, largest 0 (fewest agents leave the
    base altitude). Agents in no conflict stay at 0."""
    neighbours: dict[int, set[int]] = {}
    for i, j in edges:
        neighbours.setdefault(i, set()).add(j)
        neighbours.setdefault(j, set()).add(i)
    colour: dict[int, int] = {}
    for v in sorted(neighbours, key=lambda v: (-len(neighbours[v]), v)):
        used = {colour[u] for u in neighbours[v] if u in colour}
        colour[v] = next(c for c in range(len(used) + 1) if c not in used)
    sizes: dict[int, int] = {}
    for c in colour.values():
        sizes[c] = sizes.get(c, 0) + 1
    rank = {c: k for k, c in enumerate(sorted(sizes, key=lambda c: (-sizes[c], c)))}
    out = np.zeros(n, dtype=int)
    for v, c in colour.items():
        out[v] = rank[c]
    return out


def _stagger_note(name: str, before: dict, after: dict, layers: np.ndarray, gap: float,
                  required: float, max_layers: int) -> str:
    if not before["conflicts"]:
        return (f"{name}: straight lines on one clock, no staggering needed (clearance >= "
                f"{before['clearance_lower_bound_m']:.3f} m)")
    a, b = before["worst_pair"]
    head = (f"{name}: on straight lines {len(before['conflicts'])} pair(s) came within 2 (delta + "
            f"epsilon) = {required:g} m (closest agents {a} and {b}, >= "
            f"{before['clearance_lower_bound_m']:.3f} m)")
    count = int(layers.max()) + 1
    moved = int((layers > 0).sum())
    if after["conflicts"]:
        return (f"{head}; staggering into at most {max_layers} altitude layers did not clear "
                f"{len(after['conflicts'])} of them: NOT certified")
    return (f"{head}; staggered into {count} altitude layers {gap:g} m apart ({moved} agent(s) "
            f"transit higher), clearance now >= {after['clearance_lower_bound_m']:.3f} m")
