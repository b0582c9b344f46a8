"""The certified stop from any instant and the landing from it
(dcdc.mission.stop, docs/mission.md "The stop"): against brute force over
random stop times, and a staggered mission whose pairs are apart only
vertically in the transit; `dcdc certify MISSION.npz` prints and emits it."""

import json

import numpy as np
import pytest

import dcdc
from dcdc import cli
from dcdc.mission import MissionOptions, build_mission
from dcdc.mission.stop import (PlanPieces, certify_stops, horizontal_windows, landing_time,
                               motion_bounds, stop_acceleration_bound, stop_clock,
                               stop_duration, stopped_derivative, stopped_positions)


@pytest.fixture(scope="module")
def plan():
    return dcdc.fit_plan(dcdc.load_scenario("paper"))


@pytest.fixture(scope="module")
def mission(plan):
    return build_mission(plan, "grid:3")


@pytest.fixture(scope="module")
def staggered(plan):
    """By id, grid homes cross: the transit-in is staggered in altitude."""
    return build_mission(plan, "grid:3", options=MissionOptions(assignment="by-id",
                                                                landing_assignment="squares"))


@pytest.fixture(scope="module")
def stop(mission):
    return certify_stops(mission)


def pair_min(positions, axes=slice(0, 3)):
    n = positions.shape[1]
    i, j = np.triu_indices(n, 1)
    return np.abs(positions[:, i, axes] - positions[:, j, axes]).max(axis=2)  # (T, pairs)


def test_the_clock_is_monotone_c2_and_comes_to_rest():
    tau, rate, curvature = stop_clock(10.0, 4.0)
    t = np.linspace(0.0, 20.0, 20001)
    x = tau(t)
    assert np.all(np.diff(x) >= 0)
    assert x[t <= 10.0] == pytest.approx(t[t <= 10.0])
    assert x[t >= 14.0] == pytest.approx(np.full((t >= 14.0).sum(), 12.0))  # t_s + T / 2
    # tau' is the derivative of tau, tau'' of tau', and both are continuous.
    dt = t[1] - t[0]
    assert np.gradient(x, dt)[1:-1] == pytest.approx(rate(t)[1:-1], abs=1e-6)
    assert np.gradient(rate(t), dt)[1:-1] == pytest.approx(curvature(t)[1:-1], abs=1e-5)
    assert rate(t).max() == 1.0 and rate(t).min() == 0.0
    assert np.abs(curvature(t)).max() == pytest.approx(1.875 / 4.0, rel=1e-6)
    with pytest.raises(ValueError, match="positive"):
        stop_clock(0.0, 0.0)


def test_plan_pieces_are_the_plan(plan):
    pieces = PlanPieces(plan)
    assert pieces.interpolation_residual_m < 1e-9
    # Their derivative bounds hold against the plan's own derivatives.
    for span in range(len(pieces.spans)):
        a, b = pieces.spans[span]
        edges = np.linspace(a, b, 5)
        t = np.linspace(a, b, 401)
        k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, 3)
        core = pieces.core
        for order in (1, 2):
            d = plan.derivative(t, order)
            r = d - d[:, core:core + 1]
            bound = pieces.bound(order, span, edges)[k]
            assert np.all(np.abs(r) <= bound + 1e-9)


def test_motion_bounds_hold(mission):
    b = motion_bounds(mission)
    t = np.linspace(0.0, mission.duration_s, 40001)
    v, a = mission.derivative(t, 1), mission.derivative(t, 2)
    assert np.hypot(v[..., 0], v[..., 1]).max() <= b["v_xy"] + 1e-9
    assert np.hypot(a[..., 0], a[..., 1]).max() <= b["a_xy"] + 1e-9
    assert np.abs(v[..., 2]).max() <= b["v_z"] + 1e-9
    assert np.abs(a[..., 2]).max() <= b["a_z"] + 1e-9
    # ... and are not loose: within 2 % of the sampled peaks.
    assert b["v_xy"] <= 1.02 * np.hypot(v[..., 0], v[..., 1]).max()
    assert b["a_xy"] <= 1.02 * np.hypot(a[..., 0], a[..., 1]).max()


def test_a_thousand_random_stops_keep_the_certificate_and_the_acceleration_bound(mission, stop):
    cert = mission.certificate
    T = stop["duration_s"]
    assert T == pytest.approx(stop_duration(mission))
    rng = np.random.default_rng(24)
    starts = rng.uniform(0.0, mission.duration_s, 1000)
    dt = 1e-3
    worst_d, worst_a_xy, worst_a_z = np.inf, 0.0, 0.0
    for t_s in starts:
        t = t_s + np.linspace(-0.5, T + 0.5, 241)
        p = stopped_positions(mission, t_s, t, T)
        worst_d = min(worst_d, float(pair_min(p).min()))
        # Finite differences of the positions, not the formula.
        q = stopped_positions(mission, t_s, np.concatenate([t - dt, t, t + dt]), T)
        a = (q[:t.size] - 2 * q[t.size:2 * t.size] + q[2 * t.size:]) / dt**2
        worst_a_xy = max(worst_a_xy, float(np.hypot(a[..., 0], a[..., 1]).max()))
        worst_a_z = max(worst_a_z, float(np.abs(a[..., 2]).max()))
        # The team comes to rest at tau_end, where the mission was.
        end = stopped_positions(mission, t_s, [t_s + T, t_s + T + 5.0], T)
        assert end[0] == pytest.approx(end[1])
        assert end[0] == pytest.approx(mission.positions([t_s + T / 2])[0])
    assert worst_d >= cert["clearance_lower_bound_m"] > cert["required_m"]
    # Finite-difference error: |p''''| dt^2 / 12, far below this margin.
    margin = 1e-3
    assert worst_a_xy <= stop["accel_bound_xy_ms2"] + margin
    assert worst_a_z <= stop["accel_bound_z_ms2"] + margin
    # The analytic second derivative agrees with the finite differences.
    t_s = float(starts[0])
    t = t_s + np.linspace(0.1, T - 0.1, 50)
    q = stopped_positions(mission, t_s, np.concatenate([t - dt, t, t + dt]), T)
    fd = (q[:50] - 2 * q[50:100] + q[100:]) / dt**2
    assert stopped_derivative(mission, t_s, t, 2, T) == pytest.approx(fd, abs=1e-3)


def test_the_stop_duration_follows_the_limit(mission, stop):
    # The paper mission's leads and transits are built at 2 m/s^2: the stop's
    # braking term is held at the limit, and the total reported as it is.
    assert stop["braking_bound_xy_ms2"] == pytest.approx(stop["accel_limit_xy_ms2"])
    assert stop["accel_bound_xy_ms2"] > stop["accel_limit_xy_ms2"]
    assert stop["acceleration_notes"]
    # With a limit above the mission's own peak, T is the shortest within it.
    pairs = motion_bounds(mission)["pairs_xy"]
    limit = 4.0
    from dcdc.mission.stop import _duration
    T, ok = _duration(pairs, limit)
    assert ok and stop_acceleration_bound(pairs, T) <= limit < stop_acceleration_bound(pairs, T - 0.01)


def _brute_windows(m, stop, step=0.01):
    """Every sampled instant with some pair horizontally within the
    requirement must lie in a reported window of that pair."""
    t = np.arange(0.0, m.duration_s, step)
    h = pair_min(m.positions(t), slice(0, 2))
    ids = np.array(m.agent_ids)
    i, j = np.triu_indices(m.n, 1)
    close_t, close_p = np.nonzero(h <= stop["required_m"])
    missing = []
    for k, p in zip(close_t, close_p):
        pair = sorted([int(ids[i[p]]), int(ids[j[p]])])
        if not any(w["pair"] == pair and w["t_start_s"] <= t[k] <= w["t_end_s"]
                   for w in stop["windows"]):
            missing.append((pair, float(t[k])))
    return close_t.size, missing


def test_no_window_in_the_paper_mission(mission, stop):
    assert stop["simultaneous_descent_safe"] and stop["certified"]
    count, missing = _brute_windows(mission, stop)
    assert count == 0 and missing == []
    assert landing_time(stop, 50.0) == 50.0


def test_staggered_transit_needs_ordered_descents(staggered):
    stop = certify_stops(staggered)
    assert staggered.certificate["safe"]
    assert not stop["simultaneous_descent_safe"] and stop["windows"]
    count, missing = _brute_windows(staggered, stop, 0.005)
    assert count > 0 and missing == []
    _, a, b = next(p for p in staggered.phases if p[0] == "transit-in")
    for w in stop["windows"]:
        assert w["phases"] == ["transit-in"] and a <= w["t_start_s"] < w["t_end_s"] <= b
        # Apart only vertically: the lower agent is the one reported, by more
        # than the requirement (the mission certificate holds there).
        t = np.linspace(w["t_start_s"], w["t_end_s"], 50)
        p = staggered.positions(t)
        k = {a_: n for n, a_ in enumerate(staggered.agent_ids)}
        lo, hi = (w["pair"] if w["lower"] == w["pair"][0] else w["pair"][::-1])
        assert np.all(p[:, k[lo], 2] < p[:, k[hi], 2])
    # At the window's least horizontal instant, the sampled distance is below the
    # requirement for the pair with a zero bound (7 and 11 cross in plan view).
    assert min(w["least_bound_m"] for w in stop["windows"]) < stop["required_m"]
    # The landing rule: from inside the windows, descend at their union's end.
    (u0, u1), = stop["unsafe_intervals_s"]
    assert landing_time(stop, 0.5 * (u0 + u1)) == u1
    assert landing_time(stop, u1 + 1.0) == u1 + 1.0
    assert stop["certified"]
    # And at that instant every pair is horizontally apart.
    assert pair_min(staggered.positions([u1]), slice(0, 2)).min() > stop["required_m"]


def test_horizontal_windows_react_to_the_requirement(staggered):
    small = horizontal_windows(staggered, delta_m=0.0, epsilon_m=0.01)["windows"]
    large = horizontal_windows(staggered)["windows"]
    assert len(small) < len(large)


def test_dcdc_certify_mission_prints_and_emits_the_stop(staggered, tmp_path, capsys):
    path = tmp_path / "mission.npz"
    staggered.save(path)
    assert cli.main(["certify", str(path)]) == 0
    out = capsys.readouterr().out
    assert "stop from any instant: certified by retiming (T = " in out
    assert "landing from a stop: vertical descent at 1 m/s safe at every instant except [" in out
    assert "agents 7 and 11 in transit-in" in out
    assert cli.main(["certify", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["safe"] and data["stop"]["windows"]
    assert data["stop"]["duration_s"] == pytest.approx(stop_duration(staggered))
