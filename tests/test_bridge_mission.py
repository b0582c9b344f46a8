"""The bridge flies the whole mission from where the vehicles stand, and
meets a breach with the certified stop (docs/mavlink.md, "The bridge's
flight", "Runtime assurance"). Real physics (VehicleBank) in lockstep."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

import dcdc
from dcdc.mission import MissionOptions, build_mission
from dcdc.mission.homes import grid
from mavharness import fly

N = 6


def _homes(plan_path, spacing: float = 3.0) -> np.ndarray:
    """A take-off grid under the formation's centre, as show operators lay
    vehicles out: not under their start positions."""
    plan = dcdc.load_plan(plan_path)
    centre = plan.positions([plan.t0])[0][:N, :2].mean(axis=0)
    return grid(N, spacing, centre).positions_enu


def _team(sitl, spawns, **options):
    return sitl(vehicles=N, spawns=spawns, lockstep=True, speed=math.inf, settle_s=2.0,
                bank=dcdc.VehicleBank(N), **options)


def _truth(running):
    h = running.harness
    running.stop()  # closes the harness: the truth log is written
    return h


def _stop_in(bridge, phase: str, reason: str) -> None:
    """From a thread: the operator asks for a stop once the flight reaches `phase`."""
    def watch():
        while bridge.phase not in (phase, "done"):
            threading.Event().wait(0.01)
        bridge.request_abort(reason)
    threading.Thread(target=watch, daemon=True).start()


def _least_true_distance(path) -> tuple[float, np.ndarray]:
    """The least Chebyshev distance between any two vehicles' true positions
    while any of them is in the air (truth log), and every pair's."""
    with np.load(path) as log:
        p, armed = log["position"], log["armed"]
    rows = armed.any(axis=1) & (p[:, :, 2] > 0.2).any(axis=1)
    d = np.max(np.abs(p[rows, :, None, :] - p[rows, None, :, :]), axis=-1)
    d[:, np.arange(N), np.arange(N)] = np.inf
    return float(d.min()), d.min(axis=0)


def test_a_team_on_a_take_off_grid_flies_its_certified_mission(sitl, short_plan, tmp_path):
    homes = _homes(short_plan)
    truth = tmp_path / "truth.npz"
    running, port = _team(sitl, homes, truth_log=str(truth))
    bridge, summary = fly(short_plan, port, N)
    _truth(running)
    assert summary["ok"], (summary["error"], summary["assurance"]["breaches"])
    m = summary["mission"]
    assert m["source"] == "built from the vehicles' homes" and m["certified"]
    assert [p["phase"] for p in m["phases"]][:5] == ["ground", "takeoff", "transit-in", "lead-in",
                                                     "plan"]
    # Every phase flown, in order, each with its least distance above 2 epsilon.
    flown = [k for k in summary["phase_times_s"] if k not in ("landed",)]
    assert flown == ["ground", "takeoff", "transit-in", "lead-in", "plan", "lead-out",
                     "transit-out", "land"]
    two_eps = 2 * summary["epsilon_m"]
    by_phase = summary["min_distance_by_phase_m"]
    assert set(by_phase) == {"transit-in", "lead-in", "plan", "lead-out", "transit-out"}
    assert min(by_phase.values()) > two_eps
    assert summary["assurance"]["breaches"] == [] and summary["assurance"]["within_delta"]
    # The truth agrees, from the first motor to the last, and every vehicle
    # came down on its own home (landing on homes by id).
    least, _ = _least_true_distance(truth)
    assert least > two_eps
    with np.load(truth) as log:
        last = log["position"][-1]
        assert not log["armed"][-1].any()
    np.testing.assert_allclose(last[:, :2], homes[:, :2], atol=0.3)


def test_homes_too_close_to_certify_are_refused_before_anyone_arms(sitl, short_plan):
    homes = _homes(short_plan)
    homes[1, :2] = homes[0, :2] + [1.0, 0.0]  # 1 m apart: 2 (delta + epsilon) is 1.6 m
    running, port = _team(sitl, homes)
    _, summary = fly(short_plan, port, N)
    assert "cannot build the mission from the vehicles' homes" in summary["error"]
    assert "homes 1 and 2 are 1 m apart" in summary["error"]
    assert "takeoff" not in summary["phase_times_s"]
    assert not any(v.armed for v in running.harness.vehicles)


def test_a_mission_file_is_built_again_where_the_homes_are_not_its_own(sitl, short_plan, tmp_path):
    """Within the tolerance the file's mission flies as it is; beyond, its
    take-off and landing are built and certified again from the real homes
    (checked on the ground: the operator stops before the take-off)."""
    plan = dcdc.load_plan(short_plan)
    homes = _homes(short_plan)
    full = np.vstack([homes, plan.positions([plan.t0])[0][N:] * [1, 1, 0]])
    mission = build_mission(plan, full, options=MissionOptions(assignment="by-id"))
    path = tmp_path / "mission.npz"
    mission.save(path)
    moved = homes.copy()
    moved[2, :2] += [1.2, 0.0]

    def stop_on_the_ground(bridge):
        _stop_in(bridge, "ground", "operator")

    for spawns, replanned in ((homes + [0.2, -0.1, 0.0], False), (moved, True)):
        running, port = _team(sitl, spawns)
        _, summary = fly(path, port, N, before=stop_on_the_ground)
        running.stop()
        assert summary["mission"] is not None, summary["error"]
        assert summary["mission"]["source"] == "file"
        assert summary["mission"]["replanned"] is replanned
        assert summary["mission"]["certified"]
        assert summary["interrupted"] == "operator"


def test_a_lost_link_mid_plan_stops_the_team_on_its_paths_and_lands_it(sitl, short_plan,
                                                                       tmp_path):
    truth = tmp_path / "truth.npz"
    silent = 4  # vehicle index: agent 5
    running, port = _team(sitl, _homes(short_plan), silence={silent: 14.0}, truth_log=str(truth))
    bridge, summary = fly(short_plan, port, N)
    _truth(running)
    a = summary["assurance"]
    c = a["contingency"]
    assert c["kind"] == "link" and c["agent"] == silent + 1
    assert summary["lost"] == [silent + 1] and not summary["ok"]
    # Detected at the link timeout, the stop's first setpoint in the same tick.
    assert c["detection_latency_s"] == pytest.approx(a["link_timeout_s"], abs=0.03)
    assert c["reaction_latency_s"] == pytest.approx(0.0, abs=0.021)
    assert c["rest_at_mission_time_s"] == pytest.approx(  # (the summary rounds to 1 ms)
        c["stop_from_mission_time_s"] + c["stop_duration_s"] / 2, abs=2e-3)
    # During the stop every setpoint the others got is the mission's own at
    # some mission time in [stop start, rest]: on their paths.
    mission = bridge.mission
    taus = np.linspace(c["stop_from_mission_time_s"], c["rest_at_mission_time_s"], 400)
    path = mission.positions(taus)[:, :N]
    t = np.array(bridge.log_t)
    stopping = (t >= c["stop_started_s"]) & (np.array(bridge.log_phase) == 8)  # "stop"
    desired = np.array(bridge.log_desired)[stopping]
    others = [i for i in range(N) if i != silent]
    off = np.min(np.max(np.abs(desired[:, None, others] - path[None, :, others]), axis=-1), axis=1)
    assert off.max() < 0.05
    # And they came to rest there, landed and disarmed; true distances, the
    # silenced vehicle's included, never below 2 epsilon.
    np.testing.assert_allclose(desired[-1][others], mission.positions(
        [bridge.contingency["tau_end_s"]])[0][others], atol=1e-6)
    assert summary["phase_times_s"]["land"] > summary["phase_times_s"]["stop"]
    least, _ = _least_true_distance(truth)
    assert least > 2 * summary["epsilon_m"]
    with np.load(truth) as log:
        assert not log["armed"][-1, others].any()


def test_an_operator_stop_mid_plan_is_the_certified_stop(sitl, short_plan):
    running, port = _team(sitl, _homes(short_plan))

    def stop_in_the_plan(bridge):
        _stop_in(bridge, "plan", "SIGINT received")

    bridge, summary = fly(short_plan, port, N, before=stop_in_the_plan, on_breach="land")
    c = summary["assurance"]["contingency"]
    assert c["kind"] == "operator" and summary["interrupted"] == "SIGINT received"
    assert summary["lost"] == [] and not summary["ok"]
    plan_leg = bridge.mission.plan_leg
    assert plan_leg.t_start_s <= c["stop_from_mission_time_s"] <= plan_leg.t_start_s + 0.5
    assert c["descended_from_mission_time_s"] is not None
    assert summary["min_distance_by_phase_m"]["stop"] > 2 * summary["epsilon_m"]
    assert all(not v.armed for v in running.harness.vehicles)
