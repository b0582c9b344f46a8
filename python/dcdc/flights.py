"""A profile's model margin measured on whole real flights: what the
bridge's monitor saw against what dcdc.predict says of the same mission.

dcdc.margin measures a margin by replaying a real log's setpoints. This
measures it the way the bound is used: a record of each real flight (the
plan flown, the vehicles' real homes, the bridge's mission options, and the
largest tracking error the runtime-assurance monitor saw from the end of
the take-off to the landing, ``max_setpoint_error_m`` of the summary) is
turned back into the mission the bridge flew (dcdc.mission.build.
mission_from_homes, vehicle k as agent k), which dcdc.predict flies over
the same stretch (dcdc.predict.watched) for the agents flown. Then

    excess = real max / bound - 1,

the bound being the profile's, without its margin (for a profile with
nothing random, its one flight); dcdc.margin.model_margin takes the
largest over every flight. A flight the monitor stopped counts with the
maximum it saw before the stop (its first breach's error: the prediction
does not fly the stop), a lower bound of the whole flight's.

A record file (JSON) holds ``{"flights": [...]}``; each flight has
``name``, ``plan`` (a plan file, relative to the record file),
``vehicles`` (n: agents 1..n of the plan flew), ``homes_enu`` (n rows of
x, y, z in the plan's frame, m), ``mission_options`` (the MissionOptions
the bridge built with where they are not its defaults,
BridgeOptions.mission_options), ``real_max_m`` and
``stopped``; anything else (dates, builds, clock, load) is carried along.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .margin import model_margin
from .mavlink.bridge import BridgeOptions
from .mission.build import MissionOptions, mission_from_homes
from .plan import load_plan
from .predict import BoundOptions, predict_bound, watched
from .profiles import Profile

REQUIRED = {"name": str, "plan": str, "vehicles": int, "homes_enu": list, "mission_options": dict,
            "real_max_m": float, "stopped": bool}
KIND_WORDS = {str: "a string", int: "a whole number", list: "a list", dict: "a table", float: "a number",
              bool: "true or false"}


class FlightRecordError(ValueError):
    """A flight record that cannot be used, naming the file, the flight and the key."""


def load_flights(path: str | Path) -> list[dict[str, Any]]:
    """The flights of a record file, each checked (FlightRecordError names
    the file, the flight and the key), with ``plan`` made absolute."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise FlightRecordError(f"{path}: cannot read the flight records: {error}") from None
    flights = data.get("flights") if isinstance(data, dict) else None
    if not isinstance(flights, list) or not flights:
        raise FlightRecordError(f"{path}: expected {{\"flights\": [...]}} with at least one flight")
    out = []
    for k, f in enumerate(flights):
        name = f.get("name", f"#{k + 1}") if isinstance(f, dict) else f"#{k + 1}"
        if not isinstance(f, dict):
            raise FlightRecordError(f"{path}: flight {name} is not a table")
        for key, kind in REQUIRED.items():
            if not _is(f.get(key), kind):
                raise FlightRecordError(f"{path}: flight {name}: {key} must be {KIND_WORDS[kind]}, "
                                        f"got {f.get(key)!r}")
        try:
            homes = np.array(f["homes_enu"], dtype=float)
        except (TypeError, ValueError):
            homes = np.empty(0)
        if f["vehicles"] < 1 or homes.shape != (f["vehicles"], 3) or not np.isfinite(homes).all():
            raise FlightRecordError(f"{path}: flight {name}: homes_enu must be {f['vehicles']} rows of "
                                    f"finite x, y, z (one per vehicle), got {f['homes_enu']!r:.200}")
        if not 0 < f["real_max_m"] < float("inf"):
            raise FlightRecordError(f"{path}: flight {name}: real_max_m must be above 0, got "
                                    f"{f['real_max_m']!r}")
        unknown = set(f["mission_options"]) - set(MissionOptions.__dataclass_fields__)
        if unknown:
            raise FlightRecordError(f"{path}: flight {name}: mission_options has unknown keys "
                                    f"{sorted(unknown)}")
        plan = (path.parent / f["plan"]).resolve()
        if not plan.is_file():
            raise FlightRecordError(f"{path}: flight {name}: plan {f['plan']!r} not found at {plan}")
        out.append({**f, "plan": str(plan), "homes_enu": homes})
    return out


def _is(value: Any, kind: type) -> bool:
    """JSON's types: a bool is no number; a whole number is a float too."""
    if isinstance(value, bool):
        return kind is bool
    return isinstance(value, kind) or (kind is float and isinstance(value, int))


def flight_row(flight: dict[str, Any], vehicle: Profile, options: BoundOptions | None = None,
               pool: Any = None) -> dict[str, Any]:
    """One flight (load_flights' form) against the profile's bound for its
    mission: the real maximum, the point and the bound (without the
    profile's margin), and the excess."""
    plan = load_plan(flight["plan"])
    n = flight["vehicles"]
    if n > len(plan.agent_ids):
        raise FlightRecordError(f"flight {flight['name']}: {n} vehicles, but its plan has "
                                f"{len(plan.agent_ids)} agents")
    options_built = replace(BridgeOptions().mission_options(), **flight["mission_options"])
    mission = mission_from_homes(plan, flight["homes_enu"], options=options_built)
    bound = predict_bound(plan, vehicle, options, pool, watch=watched(plan, mission),
                          agents=list(range(n)))
    simulated = bound["simulated_bound_m"]
    return {"flight": flight["name"], "vehicles": n, "mission_s": round(mission.duration_s, 2),
            "real_max_m": float(flight["real_max_m"]), "stopped": flight["stopped"],
            "point_m": bound["point_m"], "bound_m": simulated, "draws": bound["draws"],
            "watched": bound["watched"],
            "excess": float(flight["real_max_m"]) / simulated - 1.0}


def flights_margin(path: str | Path, vehicle: Profile, options: BoundOptions | None = None,
                   pool: Any = None) -> tuple[float, list[dict[str, Any]]]:
    """The margin over every flight of a record file, and the rows."""
    rows = [flight_row(f, vehicle, options, pool) for f in load_flights(path)]
    return model_margin(rows), rows
