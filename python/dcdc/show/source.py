"""What an export writes: a vehicle timeline on one clock (docs/shows.md,
"What is exported").

A mission file (dcdc mission) is exported whole, from the ground to the
ground. A plan file, which has no homes, is exported with the lead-in and
the lead-out the bridge flies around it (dcdc.mavlink.tracking.lead_in, and
the mission's lead-out quintic): a mission without its ground phases, whose
clock starts at the lead-in. Either way the source is a
:class:`dcdc.mission.Mission`, so its own certificate is
:func:`dcdc.mission.certify_mission`.
"""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from ..mavlink import tracking
from ..mission import Leg, Mission, MissionOptions, Spots, load_mission
from ..mission.timeline import MISSION_FORMAT, quintic
from ..plan import Plan, load_plan


def plan_timeline(plan: Plan, lead_accel_ms2: float | None = None) -> Mission:
    """The plan with its lead-in and lead-out (from rest and to rest), as a
    mission whose 'homes' are the lead-in's first points and whose 'pads'
    are the lead-out's last (no take-off, transit or landing)."""
    accel = MissionOptions().lead_accel_ms2 if lead_accel_ms2 is None else float(lead_accel_ms2)
    start = plan.positions([plan.t0])[0]
    p_end = plan.positions([plan.tf])[0]
    v_end = plan.derivative([plan.tf], 1)[0]
    a_end = plan.derivative([plan.tf], 2)[0]
    lead_in_s, first, _ = tracking.lead_in(plan, start, accel)
    lead_out_s = max(1.0, 1.5 * float(np.max(np.linalg.norm(v_end, axis=1))) / accel)
    last = p_end + v_end * lead_out_s / 2
    zeros = np.zeros_like(first)
    legs = [Leg("lead-in", 0.0, lead_in_s,
                quintic(first, zeros, zeros, start, plan.derivative([plan.t0], 1)[0],
                        plan.derivative([plan.t0], 2)[0], lead_in_s)),
            Leg("plan", lead_in_s, plan.tf - plan.t0, None),
            Leg("lead-out", lead_in_s + plan.tf - plan.t0, lead_out_s,
                quintic(p_end, v_end, a_end, last, zeros, zeros, lead_out_s))]
    n = len(plan.agent_ids)
    ids = np.array(plan.agent_ids)
    return Mission(plan, legs, Spots(first, ids, "lead-in", "the lead-in's first points"),
                   np.arange(n), Spots(last, ids, "lead-out", "the lead-out's last points"),
                   np.arange(n), np.zeros(n, dtype=int), np.zeros(n, dtype=int),
                   {"lead_accel_ms2": accel}, ["a plan with its lead-in and lead-out"])


def is_mission_file(path: str | FilePath) -> bool:
    try:
        with np.load(path, allow_pickle=False) as data:
            return "format" in data.files and str(data["format"]) == MISSION_FORMAT
    except (OSError, ValueError):
        return False


def load_source(path: str | FilePath) -> tuple[Mission, str]:
    """(the timeline to export, "mission" or "plan") from a mission or plan file."""
    if is_mission_file(path):
        return load_mission(path), "mission"
    return plan_timeline(load_plan(path)), "plan"


def breaks(mission: Mission) -> np.ndarray:
    """The legs' ends on the mission clock (where a curve may change its
    smoothness): the knots every fit keeps."""
    return np.unique(np.r_[[leg.t_start_s for leg in mission.legs], mission.duration_s])
