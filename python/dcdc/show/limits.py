"""A show's speed, acceleration and tilt against a vehicle profile's limits
(docs/shows.md, "Limits").

Two numbers for each quantity, per drone and overall:

* `bound`: guaranteed, from the hodographs' control points (convex hull:
  |v_xy| and |a_xy| are at most their largest value at a control point of
  p' and p''; v_z likewise; tilt at most atan(max |a_xy| / (g + min a_z)),
  the thrust direction with no drag);
* `peak`: sampled (16 points a segment and the knots), with the profile's
  drag in the tilt as dcdc.feasibility computes it (dcdc.profiles.needs).

The verdict (`within`) compares the peaks with the profile's limits, as the
plan's feasibility does (the acceleration limit only advises); the bounds
say how far the curves could go between the samples.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..profiles import HARD_LIMITS, Profile, limits, needs
from .curves import Show, bezier_eval, hodograph

_SAMPLES = 16


def show_limits(show: Show, vehicle: Profile) -> dict[str, Any]:
    lim = limits(vehicle)
    g = vehicle.quad.gravity
    pieces = show.pieces()
    v_ctrl = hodograph(pieces.control, pieces.duration)
    a_ctrl = hodograph(v_ctrl, pieces.duration) if v_ctrl.shape[1] > 1 else np.zeros_like(v_ctrl)
    n = show.n
    bound = {k: np.zeros(n) for k in ("speed_mps", "vertical_speed_mps", "acceleration_mps2",
                                      "tilt_deg")}
    seg_speed = np.linalg.norm(v_ctrl[..., :2], axis=-1).max(axis=1)
    seg_vz = np.abs(v_ctrl[..., 2]).max(axis=1)
    seg_acc = np.linalg.norm(a_ctrl[..., :2], axis=-1).max(axis=1)
    lift = g + a_ctrl[..., 2].min(axis=1)
    with np.errstate(divide="ignore"):
        seg_tilt = np.where(lift > 0, np.degrees(np.arctan(seg_acc / np.maximum(lift, 1e-300))), 180.0)
    for k, v in (("speed_mps", seg_speed), ("vertical_speed_mps", seg_vz),
                 ("acceleration_mps2", seg_acc), ("tilt_deg", seg_tilt)):
        np.maximum.at(bound[k], pieces.drone, v)
    # Sampled, with drag.
    u = np.linspace(0.0, 1.0, _SAMPLES + 1)
    S = len(pieces.start)
    uu = np.tile(u, S)
    rep = np.repeat(np.arange(S), len(u))
    v = bezier_eval(v_ctrl[rep], uu)
    a = bezier_eval(a_ctrl[rep], uu)
    need = needs(vehicle, v, a)
    values = {"speed_mps": np.linalg.norm(v[:, :2], axis=1),
              "vertical_speed_mps": np.abs(v[:, 2]), "acceleration_mps2":
              np.linalg.norm(a[:, :2], axis=1), "tilt_deg": need["tilt_deg"],
              "thrust_n": need["thrust_n"]}
    times = pieces.start[rep] + uu * pieces.duration[rep]
    drone = pieces.drone[rep]
    peak: dict[str, Any] = {}
    for k, x in values.items():
        per = np.zeros(n)
        np.maximum.at(per, drone, x)
        w = int(np.argmax(x))
        peak[k] = {"value": float(x[w]), "drone": show.names[drone[w]], "time_s": float(times[w]),
                   "limit": lim.get(k),
                   "bound": float(bound[k].max()) if k in bound else None,
                   "drones_over": int((per > lim[k]).sum()) if lim.get(k) is not None else 0}
    violations = [dict(quantity=k, advisory=k not in HARD_LIMITS, **peak[k])
                  for k in peak if peak[k]["limit"] is not None and peak[k]["value"] > peak[k]["limit"]]
    return {"profile": vehicle.name, "limits": lim, "peak": peak,
            "within": not any(not v["advisory"] for v in violations), "violations": violations,
            "samples_per_segment": _SAMPLES}


def limit_lines(report: dict[str, Any]) -> list[str]:
    units = {"speed_mps": "m/s", "vertical_speed_mps": "m/s", "acceleration_mps2": "m/s^2",
             "tilt_deg": "deg", "thrust_n": "N"}
    words = {"speed_mps": "horizontal speed", "vertical_speed_mps": "vertical speed",
             "acceleration_mps2": "horizontal acceleration", "tilt_deg": "tilt",
             "thrust_n": "thrust"}
    out = [f"  limits of profile '{report['profile']}': "
           f"{'within' if report['within'] else 'EXCEEDED'}"]
    for k, p in report["peak"].items():
        limit = "no limit" if p["limit"] is None else f"limit {p['limit']:.3g} {units[k]}"
        bound = "" if p["bound"] is None or not math.isfinite(p["bound"]) else \
            f", at most {p['bound']:.3g} (hull bound{', no drag' if k == 'tilt_deg' else ''})"
        over = f", {p['drones_over']} drone(s) over" if p["drones_over"] else ""
        out.append(f"    {words[k]}: peak {p['value']:.3g} {units[k]} ({p['drone']}, t = "
                   f"{p['time_s']:.2f} s){bound}; {limit}{over}")
    return out
