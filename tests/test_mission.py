"""The mission (dcdc.mission, docs/mission.md): homes, assignment, the whole
timeline and its certificate, against brute force; the `dcdc mission`
command (dcdc.cli.mission) and `dcdc certify MISSION.npz` through the CLI's own dispatcher."""

import itertools
import json
import math
import sys

import numpy as np
import pytest

import dcdc
from dcdc import cli
from dcdc.cli import mission as cli_mission
from dcdc.mavlink import tracking
from dcdc.mission import (PHASES, Mission, MissionError, MissionOptions, assign,
                          build_mission, certify_mission, load_mission)
from dcdc.mission import homes as H
from dcdc.mission.certify import min_max_lines, segment_lower_bound
from dcdc.mission.timeline import bernstein, evaluate, line, quintic
from dcdc.plan import Plan, PlanError
from dcdc.scenario import load_scenario_text


@pytest.fixture(scope="module")
def plan():
    return dcdc.fit_plan(dcdc.load_scenario("paper"))


@pytest.fixture(scope="module")
def mission(plan):
    return build_mission(plan, "grid:3")


def chebyshev_min(positions):
    """(T,) least Chebyshev distance over pairs, and the (T, 2) pair, of (T, N, 3)."""
    n = positions.shape[1]
    i, j = np.triu_indices(n, 1)
    d = np.abs(positions[:, i] - positions[:, j]).max(axis=2)
    k = np.argmin(d, axis=1)
    return d[np.arange(len(d)), k], np.column_stack([i[k], j[k]])


def dense(mission, step=0.01, skip_plan=True):
    """Times (T,) every `step` s over the mission (its plan phase left out)."""
    t = np.arange(0.0, mission.duration_s, step)
    if skip_plan:
        _, a, b = next(p for p in mission.phases if p[0] == "plan")
        t = t[(t < a) | (t > b)]
    return t


# ------------------------------------------------------------------ homes

def write(tmp_path, text, name="homes.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_homes_csv_forms(tmp_path):
    a = H.read_csv(write(tmp_path, "# homes\n0,0\n3,0\n\n0,3\n"))
    assert a.positions_enu.tolist() == [[0, 0, 0], [3, 0, 0], [0, 3, 0]]
    assert a.ids.tolist() == [1, 2, 3]
    b = H.read_csv(write(tmp_path, "7,0,0,0.5\n2,3,0,0\n"))
    assert b.ids.tolist() == [7, 2] and b.positions_enu[0, 2] == 0.5
    c = H.read_csv(write(tmp_path, "x, y, z\n1,2,3\n4,5,6\n"))
    assert c.positions_enu.tolist() == [[1, 2, 3], [4, 5, 6]]
    d = H.read_csv(write(tmp_path, "y,id,x\n1,5,2\n"))
    assert d.ids.tolist() == [5] and d.positions_enu.tolist() == [[2, 1, 0]]


@pytest.mark.parametrize("text, message", [
    ("0,0\n3,abc\n", "homes.csv:2: y = 'abc' is not a finite number"),
    ("0,0\n3,nan\n", "homes.csv:2: y = 'nan' is not a finite number"),
    ("0,0,0\n", "homes.csv:1: 3 columns are ambiguous"),
    ("0,0\n3,0,1\n", "homes.csv:2: expected 2 values (x,y), got 3"),
    ("1,0,0,-1\n", "homes.csv:1: z = -1 m is below the ground"),
    ("1,0,0,0\n1,5,0,0\n", "homes.csv:2: home id 1 again (first on line 1)"),
    ("2.5,0,0,0\n", "homes.csv:1: id = '2.5' is not a positive integer"),
    ("x,q\n0,0\n", "homes.csv:1: unknown column 'q'"),
    ("x,z\n0,0\n", "homes.csv:1: the header needs columns x and y"),
    ("# nothing\n", "homes.csv: no homes in the file"),
    ("1\n", "homes.csv:1: expected x,y[,z] or id,x,y[,z]"),
])
def test_homes_csv_errors_name_file_line_and_value(tmp_path, text, message):
    with pytest.raises(MissionError) as error:
        H.read_csv(write(tmp_path, text))
    assert message in str(error.value)


def test_missing_homes_file(tmp_path):
    with pytest.raises(MissionError, match="no such home file"):
        H.read_csv(tmp_path / "none.csv")


def test_home_count_and_spacing_checks():
    spots = H.from_array([[0, 0], [3, 0], [0, 3]])
    H.check(spots, 3, 1.6)
    with pytest.raises(MissionError, match="4 agents need 4 homes, only 3 given"):
        H.check(spots, 4, 1.6)
    with pytest.raises(MissionError, match="2 agents need 2 homes, 3 given"):
        H.check(spots, 2, 1.6)
    H.check(spots, 2, 1.6, exact=False)  # more pads than agents is fine
    with pytest.raises(MissionError, match="homes 1 and 2 are at the same place"):
        H.check(H.from_array([[1, 1], [1, 1]]), 2, 1.6)
    with pytest.raises(MissionError, match=r"expected an \(H, 2\) or \(H, 3\) array"):
        H.from_array([[1, 1], [1, 1, 0]])
    with pytest.raises(MissionError, match=r"homes 2 and 3 are 1.5 m apart .* 1.6 m"):
        H.check(H.from_array([[0, 0], [5, 0], [5, 1.5]]), 3, 1.6)
    with pytest.raises(MissionError, match="below the ground"):
        H.from_array([[0, 0, -0.1]])


@pytest.mark.parametrize("count, rows, cols", [(16, 4, 4), (10, 3, 4), (1000, 32, 32), (1, 1, 1),
                                               (5, 2, 3)])
def test_grid_is_near_square_and_centred(count, rows, cols):
    spots = H.grid(count, 2.5, (40.0, -7.0))
    xy = spots.positions_enu[:, :2]
    assert len(spots) == count and np.all(spots.positions_enu[:, 2] == 0)
    assert len(np.unique(xy[:, 1])) == rows and len(np.unique(xy[:, 0][xy[:, 1] == xy[0, 1]])) == cols
    centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
    assert centre == pytest.approx([40.0, -7.0])
    if count > 1:
        H.check(spots, count, 2.49)
        with pytest.raises(MissionError, match="not more than"):
            H.check(spots, count, 2.5)


def test_grid_spec_errors():
    with pytest.raises(MissionError, match="grid:SPACING"):
        H.parse("grid:abc", 4, (0, 0))
    with pytest.raises(MissionError, match="positive"):
        H.parse("grid:-1", 4, (0, 0))


# ------------------------------------------------------------------ assignment

def brute_assignments(targets, spots):
    n = len(targets)
    best = []
    for perm in itertools.permutations(range(len(spots)), n):
        d2 = ((targets - spots[list(perm)]) ** 2).sum(axis=1)
        best.append((d2.sum(), d2.max(), perm))
    return best


@pytest.mark.parametrize("seed", range(6))
def test_assignment_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    targets = rng.uniform(-10, 10, (5, 2))
    spots = H.from_array(rng.uniform(-10, 10, (6, 2)))
    every = brute_assignments(targets, spots.positions_enu[:, :2])
    squares = assign(targets, spots, range(1, 6), "squares")
    d2 = ((targets - spots.positions_enu[squares, :2]) ** 2).sum(axis=1)
    assert d2.sum() == pytest.approx(min(e[0] for e in every))
    bottleneck = assign(targets, spots, range(1, 6), "bottleneck")
    d2 = ((targets - spots.positions_enu[bottleneck, :2]) ** 2).sum(axis=1)
    least_max = min(e[1] for e in every)
    assert d2.max() == pytest.approx(least_max)
    assert d2.sum() == pytest.approx(min(e[0] for e in every if e[1] <= least_max * (1 + 1e-12)))


def test_squares_assignment_has_the_capt_property():
    """Swapping two agents' homes never lowers the sum: (A_i - A_j) . (B_i - B_j) >= 0."""
    rng = np.random.default_rng(3)
    targets = rng.uniform(-50, 50, (60, 2))
    spots = H.grid(60, 3.0, (0, 0))
    k = assign(targets, spots, range(1, 61))
    a = spots.positions_enu[k, :2]
    dot = np.einsum("ijk,ijk->ij", a[:, None] - a[None], targets[:, None] - targets[None])
    assert dot.min() >= -1e-9


def test_squares_assignment_in_blocks_is_near_the_exact_one(monkeypatch):
    """Above exact_max agents the assignment is solved in blocks, then near
    agents swap: every spot used once, the sum within 1% of the exact one
    (5% with spare spots, whose choice is local), and no near pair whose
    swap would lower it."""
    monkeypatch.setattr(sys.modules["dcdc.mission.assign"], "BLOCK", 60)
    rng = np.random.default_rng(5)
    targets = np.array([(x, y) for x in range(20) for y in range(20)], dtype=float) * 4.0
    targets += rng.uniform(-0.5, 0.5, targets.shape) + [100.0, 0.0]
    for count, within in ((400, 1.01), (420, 1.05)):
        spots = H.grid(count, 2.5, (120.0, 30.0))
        exact = assign(targets, spots, range(1, 401))
        blocks = assign(targets, spots, range(1, 401), exact_max=50)
        assert len(set(blocks.tolist())) == 400
        places = spots.positions_enu[:, :2]
        total = [float(((targets - places[k]) ** 2).sum()) for k in (exact, blocks)]
        assert total[0] <= total[1] <= within * total[0]
        near = np.array([(i, j) for i in range(400) for j in range(400)
                         if i != j and np.abs(targets[i] - targets[j]).max() < 4.5])
        a, b = targets[near[:, 0]], targets[near[:, 1]]
        pa, pb = places[blocks[near[:, 0]]], places[blocks[near[:, 1]]]
        gain = (((a - pa) ** 2).sum(1) + ((b - pb) ** 2).sum(1)
                - ((a - pb) ** 2).sum(1) - ((b - pa) ** 2).sum(1))
        assert gain.max() <= 1e-6
        assert np.array_equal(blocks, assign(targets, spots, range(1, 401), exact_max=50))
    with pytest.raises(MissionError, match="bottleneck assignment is exact, and 400 agents"):
        assign(targets, spots, range(1, 401), "bottleneck", exact_max=50)


def test_assignment_by_id():
    spots = H.from_array([[0, 0], [5, 0], [10, 0]], ids=[3, 1, 2])
    assert assign(np.zeros((3, 2)), spots, [1, 2, 3], "by-id").tolist() == [1, 2, 0]
    with pytest.raises(MissionError, match="none for agent 4"):
        assign(np.zeros((3, 2)), spots, [1, 2, 4], "by-id")
    with pytest.raises(MissionError, match="must be one of"):
        assign(np.zeros((3, 2)), spots, [1, 2, 3], "nearest")


# ------------------------------------------------------------------ polynomials

def test_quintic_is_the_bridge_quintic():
    rng = np.random.default_rng(0)
    p0, v0, a0, p1, v1, a1 = (rng.normal(size=(4, 3)) for _ in range(6))
    c = quintic(p0, v0, a0, p1, v1, a1, 2.5)
    f = tracking.quintic(p0, v0, a0, p1, v1, a1, 2.5)
    for tau in np.linspace(0, 2.5, 11):
        for order, want in enumerate(f(tau)):
            assert evaluate(c, [tau], order)[0] == pytest.approx(want, abs=1e-12)


def test_line_is_rest_to_rest_with_the_stated_peaks():
    a, b = np.zeros((1, 3)), np.array([[3.0, -4.0, 0.0]])
    c = line(a, b, 2.0)
    tau = np.linspace(0, 2.0, 20001)
    assert evaluate(c, [0.0, 2.0], 0)[:, 0].tolist() == [a[0].tolist(), b[0].tolist()]
    assert np.abs(evaluate(c, [0.0, 2.0], 1)).max() == 0.0
    assert np.abs(evaluate(c, [0.0, 2.0], 2)).max() == pytest.approx(0.0, abs=1e-12)
    speed = np.linalg.norm(evaluate(c, tau, 1)[:, 0], axis=1).max()
    accel = np.linalg.norm(evaluate(c, tau, 2)[:, 0], axis=1).max()
    assert speed == pytest.approx(1.875 * 5.0 / 2.0, rel=1e-6)
    assert accel == pytest.approx(10 / math.sqrt(3) * 5.0 / 4.0, rel=1e-6)


@pytest.mark.parametrize("order", [0, 2])
def test_bernstein_encloses_the_polynomial(order):
    rng = np.random.default_rng(order)
    c = rng.normal(size=(7, 3, 6))
    starts, h = np.array([0.0, 0.3, 1.1]), 0.25
    b = bernstein(c, order, starts, h)
    for k, a in enumerate(starts):
        tau = np.linspace(a, a + h, 501)
        v = evaluate(c, tau, order)  # (T, N, 3)
        assert np.all(v <= b[k].max(axis=-1) + 1e-12) and np.all(v >= b[k].min(axis=-1) - 1e-12)
        assert v[0] == pytest.approx(b[k][..., 0], abs=1e-12)  # exact at the ends
        assert v[-1] == pytest.approx(b[k][..., -1], abs=1e-9)


def test_segment_lower_bound_is_the_exact_minimum():
    rng = np.random.default_rng(1)
    a, b, e = rng.normal(size=(500, 3)), rng.normal(size=(500, 3)), rng.uniform(0, 0.2, (500, 3))
    bound, s = segment_lower_bound(a, b, e)
    grid = np.linspace(0, 1, 20001)
    f = (np.abs(a[:, None] + grid[None, :, None] * b[:, None]) - e[:, None]).max(axis=2)
    assert np.all(bound <= f.min(axis=1) + 1e-12)
    assert np.all(f.min(axis=1) - bound <= 1e-3)
    at = (np.abs(a + s[:, None] * b) - e).max(axis=1)
    assert at == pytest.approx(bound, abs=1e-12)


def test_min_max_lines_is_a_tight_lower_bound():
    rng = np.random.default_rng(2)
    alpha, beta = rng.normal(size=(400, 14)), rng.normal(size=(400, 14)) * 3
    bound = min_max_lines(alpha, beta)
    grid = np.linspace(0, 1, 20001)
    f = (alpha[:, None] + grid[None, :, None] * beta[:, None]).max(axis=2).min(axis=1)
    assert np.all(bound <= f + 1e-12)
    assert np.all(f - bound <= 1e-3)


# ------------------------------------------------------------------ the mission

def test_phases_in_order_on_one_clock(mission, plan):
    names = [p[0] for p in mission.phases]
    assert tuple(names) == PHASES
    ends = [(a, b) for _, a, b in mission.phases]
    assert ends[0][0] == 0.0 and all(b1 == pytest.approx(a2) for (_, b1), (a2, _) in zip(ends, ends[1:]))
    _, a, b = mission.phases[names.index("plan")]
    assert b - a == pytest.approx(plan.tf - plan.t0)
    t = np.linspace(a, b, 7)
    assert mission.positions(t) == pytest.approx(plan.positions(plan.t0 + t - a), abs=1e-12)


def test_every_phase_joins_the_next_in_position_velocity_and_acceleration(mission):
    for order in (0, 1, 2):
        for _, _, b in mission.phases[:-1]:
            before = mission.derivative([b - 1e-7], order)[0]
            after = mission.derivative([b + 1e-7], order)[0]
            assert np.abs(before - after).max() < 1e-4 * (10 ** order), order


def test_ground_takeoff_and_landing_at_the_spots(mission):
    names = [p[0] for p in mission.phases]
    home, pad = mission.home_positions, mission.pad_positions
    assert mission.positions([0.0])[0] == pytest.approx(home)
    assert mission.positions([mission.duration_s])[0] == pytest.approx(pad)
    _, a, b = mission.phases[names.index("takeoff")]
    p = mission.positions(np.linspace(a, b, 50))
    assert np.abs(p[..., :2] - home[:, :2]).max() == 0.0  # straight up
    assert np.all(np.diff(p[..., 2], axis=0) >= 0)
    # The landing: assigned again from where the plan ends, on the homes.
    assert sorted(mission.pad_of.tolist()) == list(range(16))


def test_lead_in_and_lead_out_are_the_bridge_s(mission, plan):
    start = plan.positions([plan.t0])[0]
    duration, first, f = tracking.lead_in(plan, start, 2.0)
    _, a, b = next(p for p in mission.phases if p[0] == "lead-in")
    assert b - a == pytest.approx(duration)
    for tau in np.linspace(0, duration, 9):
        for order, want in enumerate(f(tau)):
            assert mission.derivative([a + tau], order)[0] == pytest.approx(want, abs=1e-9)
    # The lead-out: quintic(p_end, v_end, a_end, p_end + v_end T / 2, 0, 0, T) (bridge.py).
    p_end, v_end, a_end = (plan.derivative([plan.tf], k)[0] for k in (0, 1, 2))
    T = max(1.0, 1.5 * float(np.max(np.linalg.norm(v_end, axis=1))) / 2.0)
    stop = tracking.quintic(p_end, v_end, a_end, p_end + v_end * T / 2, 0 * v_end, 0 * v_end, T)
    _, a, b = next(p for p in mission.phases if p[0] == "lead-out")
    assert b - a == pytest.approx(T)
    for tau in np.linspace(0, T, 9):
        assert mission.positions([a + tau])[0] == pytest.approx(stop(tau)[0], abs=1e-9)


def test_derivatives_are_the_positions_derivatives(mission):
    t = dense(mission, 0.37)
    dt = 1e-5
    v = (mission.positions(t + dt) - mission.positions(t - dt)) / (2 * dt)
    a = (mission.derivative(t + dt, 1) - mission.derivative(t - dt, 1)) / (2 * dt)
    assert np.abs(v - mission.derivative(t, 1)).max() < 1e-5
    assert np.abs(a - mission.derivative(t, 2)).max() < 1e-4
    with pytest.raises(ValueError, match="order"):
        mission.derivative(t, 3)


def test_state_is_the_three_derivatives_at_one_time(mission):
    """Mission.state (the bridge's setpoints of a tick: one leg look-up)
    gives exactly derivative() of orders 0, 1 and 2, on every leg, at the
    legs' joins and outside [0, duration] (clamped)."""
    joins = [leg.t_start_s for leg in mission.legs]
    times = np.r_[-1.0, joins, np.nextafter(joins, -np.inf)[1:], mission.duration_s + 2.0,
                  np.linspace(0.0, mission.duration_s, 97)]
    for t in times.tolist():
        got = mission.state(t)
        for order in (0, 1, 2):
            np.testing.assert_array_equal(got[order], mission.derivative([t], order)[0],
                                          err_msg=f"t = {t}, order {order}")


def test_save_and_load(mission, tmp_path):
    path = tmp_path / "mission.npz"
    mission.save(path)
    again = Mission.load(path)
    t = np.linspace(0, mission.duration_s, 3001)
    assert np.array_equal(again.positions(t), mission.positions(t))
    assert again.phases == mission.phases and again.notes == mission.notes
    assert again.home_of.tolist() == mission.home_of.tolist()
    assert again.homes.source == "grid:3" and again.options == mission.options
    assert again.certificate["clearance_lower_bound_m"] == mission.certificate["clearance_lower_bound_m"]
    with np.load(path, allow_pickle=False) as data:  # no pickles
        assert str(data["format"]) == "dcdc-mission-1"
    with pytest.raises(PlanError, match="not a dcdc mission: missing"):
        load_mission_from_plan_file(mission, tmp_path)


def load_mission_from_plan_file(mission, tmp_path):
    path = tmp_path / "plan.npz"
    mission.plan.save(path)
    return load_mission(path)


# ------------------------------------------------------------------ the certificate

def test_the_paper_mission_certifies(mission):
    cert = mission.certificate
    assert cert["safe"] and cert["ground_ok"] and cert["pairs_ok"]
    assert [p["phase"] for p in cert["phases"]] == list(PHASES)
    assert cert["clearance_lower_bound_m"] > cert["required_m"] == pytest.approx(1.6)
    plan_phase = next(p for p in cert["phases"] if p["phase"] == "plan")
    own = mission.plan.certify()
    assert plan_phase["clearance_lower_bound_m"] == own["clearance_lower_bound_m"]
    start = mission.plan_leg.t_start_s
    assert plan_phase["worst_time_s"] == pytest.approx(start + own["worst_time_s"] - mission.plan.t0)
    assert plan_phase["ground"]["min_height_lower_bound_m"] == pytest.approx(10.0, abs=1e-6)


def test_certified_bound_never_exceeds_the_true_distance_and_is_tight(mission):
    """Dense sampling of the true positions never goes below a phase's
    bound; near the bound's worst time the true minimum is within the stated
    gap (tightness_gap_m) of it."""
    cert = mission.certificate
    t = dense(mission, 0.005)
    d, _ = chebyshev_min(mission.positions(t))
    for p in cert["phases"]:
        if p["phase"] == "plan":
            continue
        inside = (t >= p["t_start_s"]) & (t <= p["t_end_s"])
        assert d[inside].min() >= p["clearance_lower_bound_m"] - 1e-12, p["phase"]
        a, b = np.array(p["worst_pair"]) - 1
        near = np.clip(p["worst_time_s"] + np.linspace(-0.5, 0.5, 20001), p["t_start_s"], p["t_end_s"])
        pos = mission.positions(near)
        true = np.abs(pos[:, a] - pos[:, b]).max(axis=1).min()
        assert p["clearance_lower_bound_m"] <= true <= p["clearance_lower_bound_m"] + p["tightness_gap_m"]
        # The sampled minimum is a true distance (an upper bound on the clearance).
        sa, sb = np.array(p["sampled_pair"]) - 1
        at = mission.positions([p["sampled_time_s"]])[0]
        assert np.abs(at[sa] - at[sb]).max() == pytest.approx(p["sampled_min_m"], abs=1e-9)
        assert p["sampled_min_m"] >= p["clearance_lower_bound_m"]
    assert cert["sampled_min_m"] >= cert["clearance_lower_bound_m"]


def test_ground_bound_is_below_the_true_heights(mission):
    t = dense(mission, 0.01)
    z = mission.positions(t)[..., 2]
    for p in mission.certificate["phases"]:
        if p["phase"] == "plan":
            continue
        inside = (t >= p["t_start_s"]) & (t <= p["t_end_s"])
        assert z[inside].min() >= p["ground"]["min_height_lower_bound_m"] - 1e-12
    assert z.min() >= -1e-12


def test_crossing_homes_are_staggered_until_the_transit_certifies(plan):
    """By id, grid homes send agents across each other: the transit is
    staggered into altitude layers and then certifies."""
    m = build_mission(plan, "grid:3", options=MissionOptions(assignment="by-id",
                                                             landing_assignment="squares"))
    assert m.takeoff_layers.max() >= 1 and not m.landing_layers.any()
    assert "staggered into" in m.notes[0] and "no staggering" in m.notes[1]
    cert = m.certificate
    assert cert["safe"], cert["worst_phase"]
    t = dense(m, 0.005)
    d, _ = chebyshev_min(m.positions(t))
    assert d.min() >= cert["clearance_lower_bound_m"] > cert["required_m"]
    # Layers are layer_gap_m apart in the transit.
    _, a, b = next(p for p in m.phases if p[0] == "transit-in")
    z = m.positions([(a + b) / 2])[0, :, 2]
    gap = m.options["layer_gap_m"]
    assert z == pytest.approx(10.0 + gap * m.takeoff_layers)


def test_an_unsafe_mission_names_the_pair_phase_and_time(plan, tmp_path):
    """Crossing paths that may not be staggered: NOT CERTIFIED, naming a pair
    that truly comes closer than 2 (delta + epsilon) near the time given."""
    m = build_mission(plan, "grid:3", options=MissionOptions(assignment="by-id", max_layers=1))
    cert = m.certificate
    assert not cert["safe"] and not cert["pairs_ok"]
    assert "did not clear" in m.notes[0]
    assert cert["worst_phase"] == "transit-in"
    a, b = np.array(cert["worst_pair"]) - 1
    near = cert["worst_time_s"] + np.linspace(-0.5, 0.5, 2001)
    pos = m.positions(near)
    assert np.abs(pos[:, a] - pos[:, b]).max(axis=1).min() < cert["required_m"]
    # The command says it too.
    path = tmp_path / "unsafe.npz"
    m.save(path)
    code, out = certify_command(path)
    assert code == 1
    assert "NOT CERTIFIED" in out.splitlines()[0]
    assert (f"NOT CERTIFIED in transit-in: agents {a + 1} and {b + 1} near t = "
            f"{cert['worst_time_s']:.2f} s") in out


def test_a_dip_below_the_ground_is_caught(plan):
    m = build_mission(plan, "grid:3", certify=False)
    leg = next(leg for leg in m.legs if leg.phase == "transit-in")
    leg.coefficients = leg.coefficients.copy()
    leg.coefficients[4, 2, 2] -= 0.3  # agent 5's z dips (-0.3 tau^2) below zero mid-transit
    cert = certify_mission(m)
    phase = next(p for p in cert["phases"] if p["phase"] == "transit-in")
    assert not phase["ground"]["ok"] and phase["ground"]["agent"] == 5 and not cert["safe"]
    assert phase["ground"]["min_height_lower_bound_m"] <= m.positions(
        np.linspace(phase["t_start_s"], phase["t_end_s"], 2001))[:, 4, 2].min()
    # A take-off that drifts sideways leaves its spot.
    m2 = build_mission(plan, "grid:3", certify=False)
    up = next(leg for leg in m2.legs if leg.phase == "takeoff")
    up.coefficients = up.coefficients.copy()
    up.coefficients[2, 0, 3] += 1e-3
    phase = next(p for p in certify_mission(m2)["phases"] if p["phase"] == "takeoff")
    assert not phase["ground"]["ok"] and phase["ground"]["off_spot_agent"] == 3


def with_scenario_text(plan, extra):
    scenario = load_scenario_text(plan.scenario.to_toml() + extra, "edited")
    return Plan(scenario, plan.params, plan.report)


def obstacle_toml(low, high):
    return f'\n[[obstacles]]\ntype = "box"\nmin = {low}\nmax = {high}\nactive = [20.0, 40.0]\n'


def test_obstacles_on_the_transits_against_brute_force(plan):
    # Active only mid-plan (the team is then far away): outside the plan it counts as always there.
    box = obstacle_toml([66.0, -34.0, 0.0], [70.0, -30.0, 20.0])
    p = with_scenario_text(plan, box)
    m = build_mission(p, "grid:3")
    cert = m.certificate
    assert cert["obstacles"] == 1 and cert["obstacles_ok"] and cert["safe"]
    t = dense(m, 0.01)
    obstacle = p.scenario.obstacles[0]
    gap = obstacle.distance(m.positions(t)) - (p.scenario.delta_m + p.scenario.epsilon_m)
    for ph in cert["phases"]:
        if ph["phase"] == "plan":
            continue
        inside = (t >= ph["t_start_s"]) & (t <= ph["t_end_s"])
        assert gap[inside].min() >= ph["obstacles"]["clearance_lower_bound_m"] - 1e-12
    worst = min((ph for ph in cert["phases"] if ph["phase"] != "plan"),
                key=lambda ph: ph["obstacles"]["clearance_lower_bound_m"])
    assert gap.min() - worst["obstacles"]["clearance_lower_bound_m"] < 0.05
    # Moved onto agent 2's transit: NOT CLEAR, naming the agent and the phase.
    across = obstacle_toml([80.0, -25.0, 5.0], [84.0, -22.0, 20.0])
    m = build_mission(with_scenario_text(plan, across), "grid:3")
    cert = m.certificate
    assert not cert["obstacles_ok"] and not cert["safe"]
    bad = [ph for ph in cert["phases"] if not ph["obstacles"]["ok"]]
    assert bad and bad[0]["phase"] in ("transit-in", "lead-in", "lead-out", "transit-out")
    plan_phase = next(ph for ph in cert["phases"] if ph["phase"] == "plan")
    assert plan_phase["obstacles"]["ok"]  # the plan alone would have passed
    lines = "\n".join(cli_mission.certificate_lines(cert, m))
    assert "obstacles: NOT CLEAR" in lines


def test_geofence_on_the_transits(plan):
    fence = '\n[geofence]\nmin = [-150.0, -125.0, 0.0]\nmax = [150.0, 125.0, 40.0]\n'
    p = with_scenario_text(plan, fence)
    m = build_mission(p, "grid:3")
    cert = m.certificate
    assert cert["geofence"] and cert["geofence_ok"] and cert["safe"]  # the floor not on the ground
    t = dense(m, 0.01)
    depth = p.scenario.geofence.depth(m.positions(t)) - 0.8
    airborne = next(ph for ph in cert["phases"] if ph["phase"] == "transit-in")
    inside = (t >= airborne["t_start_s"]) & (t <= airborne["t_end_s"])
    assert depth[inside].min() >= airborne["geofence"]["depth_lower_bound_m"] - 1e-12
    low = with_scenario_text(plan, fence.replace("40.0]", "9.5]"))  # a ceiling below the transit
    cert = build_mission(low, "grid:3").certificate
    assert not cert["geofence_ok"]
    assert not next(ph for ph in cert["phases"] if ph["phase"] == "transit-in")["geofence"]["ok"]


def test_pads_from_a_csv(plan, tmp_path):
    rows = "\n".join(f"{100 + 4 * (k % 5) - 8},{40 + 4 * (k // 5)}" for k in range(20))
    pads = write(tmp_path, "x,y\n" + rows + "\n", "pads.csv")
    m = build_mission(plan, "grid:3", landing=str(pads))
    assert m.pads.source == str(pads) and len(set(m.pad_of.tolist())) == 16
    assert m.positions([m.duration_s])[0] == pytest.approx(m.pads.positions_enu[m.pad_of])
    assert m.certificate["safe"]


def test_homes_under_the_plan_are_refused_when_above_the_lead_in(plan):
    high = H.from_array(np.column_stack([H.grid(16, 3, (100, 0)).positions_enu[:, :2],
                                         np.full(16, 12.0)]))
    with pytest.raises(MissionError, match="not above its home"):
        build_mission(plan, high)


def test_mission_options_are_checked(plan):
    assert MissionOptions(climb_speed_ms=-1).check() == "climb_speed_ms must be a positive number, got -1"
    with pytest.raises(MissionError, match="max_layers"):
        build_mission(plan, "grid:3", options=MissionOptions(max_layers=0))


def test_profile_limits_set_the_speeds(plan):
    o = MissionOptions().resolved(plan)
    assert (o["climb_speed_ms"], o["descent_speed_ms"], o["transit_speed_ms"], o["accel_ms2"]) == \
        (2.0, 1.0, 5.0, 2.0)
    px4 = with_scenario_text(plan, '\n[vehicle]\nprofile = "ardupilot"\n')
    o = MissionOptions().resolved(px4)
    assert o["vertical_accel_ms2"] == 1.0 and o["accel_ms2"] == 2.0 and o["profile"] == "ardupilot"


# ------------------------------------------------------------------ the command

def command(argv):
    return cli.main(argv)


def certify_command(path, *extra):
    """`dcdc certify PATH [--KEY VALUE | --KEY]...`: (exit status, stdout)."""
    import contextlib
    import io

    argv = ["certify", str(path)]
    for key, value in extra:
        argv += [f"--{key}"] if value is True else [f"--{key}", str(value)]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main(argv)
    return code, out.getvalue()


def test_dcdc_mission_command(plan, tmp_path, capsys):
    plan_path, out = tmp_path / "plan.npz", tmp_path / "mission.npz"
    plan.save(plan_path)
    assert command(["mission", str(plan_path), "--homes", "grid:3", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    for name in ("ground", "takeoff", "transit-in", "lead-in", "plan", "lead-out", "transit-out",
                 "landing"):
        assert f"\n  {name:<12}" in text
    assert "whole mission: SAFE" in text and f"wrote {out}" in text
    assert cli_mission.is_mission_file(str(out)) and not cli_mission.is_mission_file(str(plan_path))
    code, text = certify_command(out)
    assert code == 0 and text.splitlines()[0] == f"{out}: SAFE"
    code, text = certify_command(out, ("json", True))
    data = json.loads(text)
    assert code == 0 and data["safe"] and len(data["phases"]) == 9
    assert data["phases"][2]["phase"] == "transit-in" and data["worst_pair"]
    # --json of the command itself.
    assert command(["mission", str(plan_path), "--homes", "grid:3", "-o", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["written"] and data["certificate"]["safe"] and data["homes"]["source"] == "grid:3"
    assert len(data["homes"]["of_agent"]) == 16 and data["phases"][0]["phase"] == "ground"
    # Bad input: exit status 2, the reason on stderr (and as the --json error object).
    argv = ["mission", str(plan_path), "--homes", "grid:1.5", "-o", str(tmp_path / "x.npz")]
    assert command(argv) == 2
    assert "not more than 2" in capsys.readouterr().err
    assert command(argv + ["--json"]) == 2
    error = json.loads(capsys.readouterr().out)
    assert error["kind"] == "bad_input" and "not more than 2" in error["error"]
    assert not (tmp_path / "x.npz").exists()


def test_dcdc_mission_not_certified_writes_nothing_without_force(plan, tmp_path, capsys,
                                                                 monkeypatch):
    plan_path, out = tmp_path / "plan.npz", tmp_path / "m.npz"
    plan.save(plan_path)
    import dcdc.mission as M

    real = M.MissionOptions
    monkeypatch.setattr(M, "MissionOptions", lambda **kw: real(max_layers=1, **kw))
    argv = ["mission", str(plan_path), "--homes", "grid:3", "-o", str(out), "--assign", "by-id"]
    assert command(argv) == 1
    assert "not written" in capsys.readouterr().out and not out.exists()
    assert command(argv + ["--force"]) == 1
    assert out.exists() and "NOT CERTIFIED" in capsys.readouterr().out


def test_the_broad_phase_gives_the_all_pairs_bound():
    """100 agents from a dense 2 m grid: every phase's bound equals the one
    every pair's narrow phase gives on the same segments."""
    from pathlib import Path

    from dcdc.mission.certify import _segments

    root = Path(__file__).resolve().parent.parent
    plan = dcdc.fit_plan(dcdc.load_scenario(root / "examples" / "grid100.toml"))
    m = build_mission(plan, "grid:2")
    cert = m.certificate
    i, j = np.triu_indices(m.n, 1)
    for (name, _, _, legs), phase in zip(m.phase_legs(), cert["phases"]):
        if name == "plan":
            continue
        least = np.inf
        for leg in legs:
            count = _segments(leg, None, m.options["tolerance_m"])
            h = leg.duration_s / count
            tau = np.arange(count + 1) * h
            tau[-1] = leg.duration_s
            P = evaluate(leg.coefficients, tau)
            E = h * h / 8 * np.abs(bernstein(leg.coefficients, 2, tau[:-1], h)).max(axis=-1)
            for k in range(count):
                d0, d1 = P[k, i] - P[k, j], P[k + 1, i] - P[k + 1, j]
                least = min(least, segment_lower_bound(d0, d1 - d0, E[k, i] + E[k, j])[0].min())
        assert phase["clearance_lower_bound_m"] == pytest.approx(max(0.0, least), abs=1e-12), name
        assert phase["candidate_pairs"] < len(i) * phase["segments"] / 10  # it did prune
