"""The certificate of failures (dcdc.mission.failures): every failure time,
every failed agent, the team's certified stop after the latency; checked
against trajectories of the failed vehicle that its model allows, sampled
densely, and against a mission built to fail."""

import math

import numpy as np
import pytest

import dcdc
from dcdc.mission import MissionOptions, build_mission
from dcdc.mission.failures import KINDS, FailureModel, certify_failures, link_loss_reach
from dcdc.mission.stop import stop_duration, stopped_positions
from dcdc.retime import retime
from dcdc_sitl.vehicle import brake_profile, braking_distance


@pytest.fixture(scope="module")
def slow_mission(tmp_path_factory):
    """The short paper plan four times slower, homes 6 m apart: certified for
    a PX4 link loss at every instant."""
    from conftest import make_short_plan

    plan = retime(dcdc.load_plan(make_short_plan(tmp_path_factory.mktemp("plan"))), 4.0)
    return build_mission(plan, "grid:6", options=MissionOptions(transit_speed_ms=1.25,
                                                                 climb_speed_ms=0.5,
                                                                 descent_speed_ms=0.25))


@pytest.fixture(scope="module")
def fast_mission(tmp_path_factory):
    """The short paper plan as fitted (about 3 m/s), homes on a 3 m grid."""
    from conftest import make_short_plan

    return build_mission(dcdc.load_plan(make_short_plan(tmp_path_factory.mktemp("plan"))), "grid:3")


def test_a_slow_mission_is_certified_and_sampled_failures_agree(slow_mission):
    mission = slow_mission
    model = FailureModel()
    r = certify_failures(mission, model=model)
    assert r["certified"] and r["unsafe"] == [] and r["kind"] == "px4-link-loss"
    assert r["least_bound_m"] > r["required_m"] == 0.6
    # Failures the model allows: the vehicle flies on at its desired velocity
    # for COM_OF_LOSS_T (its speed bound), then brakes along it at MPC_ACC_HOR
    # with MPC_JERK_AUTO (PX4's Hold from motion; what dcdc-sitl flies); the
    # others fly the mission for the latency, then the certified stop.
    m = model.resolved()
    T = stop_duration(mission)
    rng = np.random.default_rng(3)
    delta = mission.plan.scenario.delta_m
    least = math.inf
    for t_f in rng.uniform(0.0, mission.duration_s, 60):
        p0 = mission.positions([t_f])[0]
        v0 = mission.derivative([t_f], 1)[0]
        tau = np.linspace(0.0, m["latency_s"] + T + 3.0, 120)
        t = t_f + tau
        team = np.where((tau <= m["latency_s"])[:, None, None], mission.positions(t),
                        stopped_positions(mission, t_f + m["latency_s"], t, T))
        keep = np.minimum(tau, m["keep_s"])[:, None, None] * v0[None]
        at_k = p0 + m["keep_s"] * v0
        for f in range(mission.n):
            braked, _, _ = brake_profile(np.repeat(v0[f:f + 1] * [1, 1, 0], len(tau), axis=0),
                                         np.full(len(tau), m["brake_accel_ms2"]),
                                         np.full(len(tau), m["brake_jerk_ms3"]),
                                         tau - m["keep_s"])
            path = np.where((tau <= m["keep_s"])[:, None], p0[f] + keep[:, f], at_k[f] + braked)
            d = np.abs(team - path[:, None, :]).max(axis=2)
            d[:, f] = np.inf
            least = min(least, float(d.min()))
    # Certified: the sampled failed vehicle (on its desired start, so without
    # its delta) and the others (desired, without theirs) are apart by more
    # than 2 epsilon + 2 delta.
    assert least > r["required_m"] + 2.0 * delta, least


def test_a_fast_mission_names_when_and_whom(fast_mission):
    r = certify_failures(fast_mission, model=FailureModel())
    assert not r["certified"]
    failed = {u["failed"] for u in r["unsafe"]}
    assert failed and failed <= set(fast_mission.agent_ids)
    for u in r["unsafe"]:
        assert u["others"] and u["failed"] not in u["others"]
        assert all(0.0 <= a < b <= fast_mission.duration_s + 1e-9 for a, b in u["intervals_s"])
        assert u["least_bound_m"] <= r["required_m"]
        assert set(u["phases"]) <= {name for name, _, _ in fast_mission.phases}
    a, b = r["least_pair"]
    assert a in failed and r["least_bound_m"] == min(u["least_bound_m"] for u in r["unsafe"])
    # The plan's own pairs move at about 3 m/s: a failed vehicle's braking
    # (1 s of its last setpoint, then 3 m/s^2) reaches metres.
    assert max(r["reach_m"][:2]) > 3.0


def test_slower_reaction_and_longer_keep_only_widen_the_envelope():
    r = FailureModel().resolved()
    vlo, vhi, A = np.array([[4.0, -1.0, 0.0]]), np.array([[5.0, 0.0, 0.0]]), np.full((1, 3), 0.5)
    lows, highs = [], []
    for tau in (0.0, 0.5, 1.0, 2.0, 5.0, math.inf):
        lo, hi = link_loss_reach(vlo, vhi, A, tau, r, 0.0)
        lows.append(lo)
        highs.append(hi)
        assert np.all(lo <= hi)
    assert np.all(np.diff(np.array(highs), axis=0) >= -1e-12)
    # Its final forward reach covers PX4's braking stop point from the speed bound.
    speed = 5.0 * 1.05 + 0.2 + 0.5
    assert highs[-1][0, 0] >= 1.0 * 5.45 + braking_distance(speed, 3.0, 4.0) * 0.99
    longer = FailureModel(keep_s=3.0).resolved()
    assert np.all(link_loss_reach(vlo, vhi, A, math.inf, longer, 0.0)[1]
                  >= link_loss_reach(vlo, vhi, A, math.inf, r, 0.0)[1])


def test_brake_profile_stops_within_the_braking_distance():
    v0 = np.array([[10.0, 0.0, 0.0], [0.0, 0.3, 0.0], [3.0, -4.0, 0.0]])
    t = np.linspace(0.0, 20.0, 2001)
    for row in range(3):
        x, v, a = brake_profile(np.repeat(v0[row:row + 1], len(t), 0), np.full(len(t), 3.0),
                                np.full(len(t), 4.0), t)
        s = np.linalg.norm(v0[row])
        assert np.linalg.norm(x[-1]) <= braking_distance(s, 3.0, 4.0) + 1e-9
        assert np.all(np.linalg.norm(v, axis=1) <= s + 1e-9) and np.allclose(v[-1], 0.0)
        assert np.all(np.linalg.norm(a, axis=1) <= 3.0 + 1e-9)
        np.testing.assert_allclose(np.diff(x, axis=0) / np.diff(t)[:, None],
                                   0.5 * (v[1:] + v[:-1]), atol=0.02)


def test_every_kind_reports_and_the_operator_stop_is_the_stop_certificate(slow_mission):
    for kind in KINDS:
        r = certify_failures(slow_mission, model=FailureModel(kind=kind, latency_s=0.3,
                                                              segment_s=1.0, window_s=1.0))
        assert r["kind"] == kind and isinstance(r["certified"], bool) and r["latency_s"] == 0.3
        assert r["assumptions"] and r["stop_duration_s"] > 0
    stop = certify_failures(slow_mission, model=FailureModel(kind="operator-stop"))
    assert stop["certified"] == slow_mission.certificate["safe"]
    assert stop["least_bound_m"] == pytest.approx(
        slow_mission.certificate["clearance_lower_bound_m"] - 2 * slow_mission.plan.scenario.delta_m)


@pytest.mark.parametrize("field, value, words", [
    ("kind", "meteor", "failure kind must be one of"),
    ("action", "rtl", "failure action must be hold or land"),
    ("latency_s", -1.0, "latency_s must be a finite number >= 0, got -1.0"),
    ("brake_accel_ms2", 0.0, "brake_accel_ms2 must be a finite number > 0, got 0.0"),
    ("segment_s", math.nan, "segment_s must be a finite number > 0"),
])
def test_bad_models_are_refused_naming_the_field(slow_mission, field, value, words):
    with pytest.raises(ValueError, match=words):
        certify_failures(slow_mission, model=FailureModel(**{field: value}))


def test_dcdc_certify_prints_the_failure_section(run_dcdc, tmp_path, slow_mission):
    path = tmp_path / "mission.npz"
    slow_mission.save(path)
    out = run_dcdc("certify", str(path), "--failures", "px4-link-loss,push", check_rc=0).stdout
    assert "failures: the team starts the certified stop 0.6 s after" in out
    assert "px4-link-loss: certified at every failure instant" in out
    import json

    data = json.loads(run_dcdc("certify", str(path), "--failures", "none", "--json",
                               check_rc=0).stdout)
    assert data["failures"] == []
    bad = json.loads(run_dcdc("certify", str(path), "--failures", "meteor", "--json",
                              check_rc=2).stdout)
    assert bad["ok"] is False and "unknown failure kind meteor" in bad["error"]


def test_the_broad_phase_finds_what_every_pair_finds(fast_mission, monkeypatch):
    from dcdc.mission import failures

    model = FailureModel(segment_s=1.0, window_s=1.0)
    every = certify_failures(fast_mission, model=model, failure_times_s=(20.0, 35.0))
    monkeypatch.setattr(failures, "BRUTE_FORCE_AGENTS", 0)
    tree = certify_failures(fast_mission, model=model, failure_times_s=(20.0, 35.0))
    assert every["unsafe"] and tree["unsafe"] == every["unsafe"]
    assert tree["least_bound_m"] == every["least_bound_m"]
    assert tree["candidate_pairs"] == every["candidate_pairs"]
    assert all(20.0 - 1.0 <= a and b <= 35.0 + 1.0 for u in tree["unsafe"] for a, b in u["intervals_s"])
