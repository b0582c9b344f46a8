"""The mission: every vehicle's whole timeline, from its home to its landing
spot, and its certificate (docs/mission.md; DESIGN.md §3, "The mission is
the layer between the plan and any flight").

    from dcdc.mission import build_mission, load_mission, certify_mission
    mission = build_mission(plan, "grid:3")            # homes on a 3 m grid
    mission.positions(t)                              # (T, N, 3) ENU m
    mission.phases                                    # [(name, t_start_s, t_end_s)]
    mission.certificate["safe"]
    mission.save("mission.npz")

Modules: homes (spots on the ground), assign (which spot serves which
agent), timeline (legs, the Mission object and its file), build (the
phases and the staggering), certify (the certificate), stop (the certified
stop from any instant), failures (a vehicle failing at any instant).
"""

from .assign import METHODS as ASSIGNMENTS
from .assign import assign
from .build import MissionOptions, build_mission, rest_to_rest_s
from .certify import certify_mission
from .homes import MissionError, Spots
from .timeline import MISSION_FORMAT, PHASES, Leg, Mission, load_mission, load_plan_or_mission

__all__ = ["ASSIGNMENTS", "Leg", "MISSION_FORMAT", "Mission", "MissionError", "MissionOptions",
           "PHASES", "Spots", "assign", "build_mission", "certify_mission", "load_mission", "load_plan_or_mission",
           "rest_to_rest_s"]
