"""Obstacles, windows and geofences: the geometry is exact, the certificate
is never above a brute force and close to it, the fit goes around them, and
bad input is refused with the file, line and key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import dcdc
from dcdc import obstacles as ob
from dcdc.plan import Plan, random_start
from dcdc.scenario import ScenarioError, load_scenario, load_scenario_text

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def chebyshev_lp(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    """Brute force: min |x - p|_inf over {a x <= b}, a linear programme."""
    # variables (x, s): minimise s with -s <= x - p <= s.
    eye = np.eye(3)
    a_ub = np.vstack([np.hstack([a, np.zeros((len(a), 1))]),
                      np.hstack([eye, -np.ones((3, 1))]),
                      np.hstack([-eye, -np.ones((3, 1))])])
    b_ub = np.concatenate([b, p, -p])
    res = linprog(np.array([0, 0, 0, 1.0]), A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * 4)
    assert res.status == 0
    return float(res.fun)


def test_polytope_distance_is_the_exact_chebyshev_distance():
    rng = np.random.default_rng(3)
    from scipy.spatial import ConvexHull

    for trial in range(5):
        vertices = rng.normal(size=(12, 3)) * [3.0, 2.0, 1.0]
        piece = ob.piece_from_vertices(vertices)
        hull = ConvexHull(vertices)
        a, b = hull.equations[:, :3], -hull.equations[:, 3]
        obstacle = ob.Obstacle(0, "polytope", "", [piece], None, vertices.min(0), vertices.max(0))
        points = rng.normal(size=(40, 3)) * 6.0
        bounds = obstacle.distance(points)
        outside = bounds > 1e-6
        assert outside.sum() > 20
        exact = np.array([chebyshev_lp(a, b, p) for p in points[outside]])
        # O1 with the cube's directions is exact, not just a lower bound.
        np.testing.assert_allclose(bounds[outside], exact, atol=1e-7)
        core = dcdc._core.outside_clearance([piece.core()], points[0])
        assert core == pytest.approx(bounds[0], abs=1e-12)


def test_wall_window_pieces_leave_the_window_open_and_the_wall_solid():
    spec = {"type": "wall", "point": [0.0, 0.0, 10.0], "normal": [0.0, 1.0, 0.0], "thickness": 0.5,
            "width": 80.0, "height": 40.0,
            "windows": [{"center": [5.0, 0.0, 10.0], "width": 20.0, "height": 6.0}]}
    wall = ob.build_obstacle(0, spec)
    # In the window's middle, inside the slab: 10 m from its side edges, 3 m from top and bottom.
    assert wall.distance(np.array([5.0, 0.0, 10.0])) == pytest.approx(3.0)
    assert wall.distance(np.array([14.0, 0.0, 10.0])) == pytest.approx(1.0)
    # In the wall itself: inside (negative); in front of it: the slab's distance.
    assert wall.distance(np.array([-20.0, 0.0, 10.0])) < 0
    assert wall.distance(np.array([-20.0, 3.25, 10.0])) == pytest.approx(3.0)
    # Beyond the finite panel: clear by the panel's edge.
    assert wall.distance(np.array([45.0, 0.0, 10.0])) == pytest.approx(5.0)
    # A second window cuts the wall into 4 x 4 convex pieces (fewer when empty).
    spec["windows"].append({"polygon": [[-30.0, 0.0, 5.0], [-20.0, 0.0, 5.0], [-25.0, 0.0, 15.0]]})
    two = ob.build_obstacle(0, spec)
    assert 1 < len(two.pieces) <= 12
    assert two.distance(np.array([-25.0, 0.0, 8.0])) > 0
    assert two.distance(np.array([5.0, 0.0, 10.0])) == pytest.approx(3.0)


def _paper_with(obstacles_toml: str) -> dcdc.Scenario:
    text = load_scenario("paper").to_toml()
    return load_scenario_text(text + "\n" + obstacles_toml, "test scenario")


def _brute(plan: Plan, step_s: float = 0.005):
    """Smallest distance of any desired position to any active obstacle, and
    smallest geofence depth, on a fine time grid with every obstacle's active
    window's ends on it (a window may open just after a grid time)."""
    times = np.append(np.arange(plan.t0, plan.tf, step_s), plan.tf)
    ends = [t for o in plan.scenario.obstacles if o.active is not None for t in o.active]
    times = np.unique(np.clip(np.concatenate([times, ends]), plan.t0, plan.tf))
    positions = plan.deformation.positions(plan.params, times)
    s = plan.scenario
    distance = np.inf
    where = None
    for o in s.obstacles:
        active = o.active_at(times)
        if active.any():
            d = o.distance(positions[active])
            k = np.unravel_index(np.argmin(d), d.shape)
            if d[k] < distance:
                distance, where = float(d[k]), (o.index, plan.agent_ids[k[1]], times[active][k[0]])
    depth = float(s.geofence.depth(positions).min()) if s.geofence is not None else np.inf
    return distance, where, depth


BOXES = st.lists(
    st.tuples(st.floats(-120, 120), st.floats(-100, 100), st.floats(1, 15), st.floats(1, 15),
              st.floats(0.0, 60.0)),
    min_size=1, max_size=3)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(boxes=BOXES, seed=st.integers(0, 10_000))
def test_certificate_is_never_above_the_brute_force_and_close_to_it(boxes, seed):
    toml = ""
    for x, y, w, h, t in boxes:
        toml += (f"\n[[obstacles]]\ntype = \"box\"\nmin = [{x}, {y}, 0.0]\nmax = [{x + w}, {y + h}, 12.0]\n"
                 f"active = [{t}, {min(t + 20.0, 60.0)}]\n")
    toml += "\n[geofence]\nmin = [-140.0, -120.0, -5.0]\nmax = [140.0, 120.0, 40.0]\n"
    scenario = _paper_with(toml)
    plan = Plan(scenario, random_start(scenario, seed))
    cert = plan.certify()
    margin = scenario.delta_m + scenario.epsilon_m
    distance, where, depth = _brute(plan)
    if cert["worst_obstacle"] is None:
        assert not np.isfinite(distance)
    else:
        bound = cert["obstacle_clearance_lower_bound_m"] + margin
        assert bound <= distance + 1e-9
        assert distance - bound < 0.05
        if cert["obstacle_sampled_min_m"] is not None:
            assert cert["obstacle_sampled_min_m"] + margin >= bound - 1e-9
    fence = cert["geofence_clearance_lower_bound_m"] + margin
    assert fence <= depth + 1e-9
    assert depth - fence < 0.05
    assert cert["safe"] == (cert["clearance_lower_bound_m"] > cert["required_m"] and cert["obstacles_ok"]
                            and cert["geofence_ok"] and cert["containment_ok"])


def test_a_planted_intersection_is_reported_with_its_agent_obstacle_and_time():
    scenario = load_scenario("paper")
    plan = Plan(scenario, scenario.deformation().reference_parameters())
    t = 23.4
    p = plan.positions(np.array([t]))[0, 6]  # agent 7
    toml = (f"[[obstacles]]\ntype = \"box\"\nmin = [-300.0, -300.0, 200.0]\nmax = [-290.0, -290.0, 210.0]\n"
            f"\n[[obstacles]]\ntype = \"box\"\nmin = {[float(v) for v in p - 0.1]}\nmax = {[float(v) for v in p + 0.1]}\n"
            f"active = [{t - 0.01}, {t + 0.01}]\n")
    planted = Plan(_paper_with(toml), plan.params)
    cert = planted.certify()
    assert not cert["safe"] and not cert["obstacles_ok"] and cert["geofence_ok"]
    assert cert["worst_obstacle"] == 1
    assert cert["worst_obstacle_agent"] == 7
    assert cert["worst_obstacle_time_s"] == pytest.approx(t, abs=0.06)
    assert cert["obstacle_clearance_lower_bound_m"] < -(scenario.delta_m + scenario.epsilon_m)
    # The same plan without the box is clear of the far one.
    far = Plan(_paper_with(toml.split("\n\n")[0] + "\n"), plan.params).certify()
    assert far["obstacles_ok"] and far["worst_obstacle"] == 0 and far["safe"]


@pytest.mark.parametrize("edit, message", [
    ('[[obstacles]]\ntype = "sphere"\n', "obstacles[0].type must be one of box, polytope, wall"),
    ('[[obstacles]]\ntype = "box"\nmin = [0.0, 0.0, 0.0]\n', "a box needs 'max'"),
    ('[[obstacles]]\ntype = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, -1.0, 1.0]\n', "must be below max"),
    ('[[obstacles]]\ntype = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 1.0]\nthickness = 2.0\n',
     "'thickness' does not apply to a box"),
    ('[[obstacles]]\ntype = "polytope"\nvertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], '
     '[1.0, 1.0, 0.0]]\n', "span no volume"),
    ('[[obstacles]]\ntype = "wall"\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 1.0, 0.0]\nthickness = 1.0\n'
     'width = 10.0\nheight = 10.0\n\n[[obstacles.windows]]\ncenter = [0.0, 0.0, 0.0]\nwidth = 20.0\n'
     'height = 2.0\n', "reaches beyond the wall"),
    ('[[obstacles]]\ntype = "wall"\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 1.0, 0.0]\nthickness = 1.0\n'
     '\n[[obstacles.windows]]\npolygon = [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [2.0, 0.0, 1.0], [4.0, 0.0, 4.0], '
     '[0.0, 0.0, 4.0]]\n', "is not convex"),
    ('[[obstacles]]\ntype = "box"\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 1.0]\nactive = [5.0, 1.0]\n',
     "start <= end"),
    ('[geofence]\nmin = [0.0, 0.0, 0.0]\n', "missing 'max'"),
    ('[geofence]\npolygon = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\nfloor = 5.0\nceiling = 1.0\n',
     "floor 5.0 m must be below ceiling"),
    ('[[obstacles]]\ntype = "box"\nmin = [0.0, 0.0, nan]\nmax = [1.0, 1.0, 1.0]\n', "is not finite"),
])
def test_bad_obstacles_are_refused_with_file_line_and_key(edit, message):
    text = load_scenario("paper").to_toml() + "\n" + edit
    with pytest.raises(ScenarioError) as e:
        load_scenario_text(text, "bad.toml")
    assert message in str(e.value)
    assert str(e.value).startswith("bad.toml:")


def test_obstacles_round_trip_through_the_plan_file(tmp_path):
    scenario = load_scenario(EXAMPLES / "windows.toml")
    again = load_scenario_text(scenario.to_toml(), "again")
    assert again.to_toml() == scenario.to_toml()
    assert len(again.obstacles) == len(scenario.obstacles)
    points = np.random.default_rng(0).normal(size=(50, 3)) * 50 + [0, 80, 10]
    for a, b in zip(scenario.obstacles, again.obstacles):
        np.testing.assert_array_equal(a.distance(points), b.distance(points))


@pytest.mark.parametrize("name", ["gap.toml", "windows.toml", "slot100.toml"])
def test_examples_fit_around_their_obstacles_and_certify(name):
    scenario = load_scenario(EXAMPLES / name)
    assert scenario.obstacles
    reference = Plan(scenario, scenario.deformation().reference_parameters()).certify()
    assert not reference["obstacles_ok"]  # flying the formation as it is would hit the wall
    plan = dcdc.fit_plan(scenario)
    cert = plan.certify()
    assert cert["safe"], cert
    assert cert["obstacle_clearance_lower_bound_m"] > 0
    distance, _, depth = _brute(plan, 0.01)
    margin = scenario.delta_m + scenario.epsilon_m
    assert distance - margin >= cert["obstacle_clearance_lower_bound_m"] - 1e-9


def test_repair_refits_a_plan_that_hits_an_obstacle_until_it_clears():
    # gap.toml with a penalty too weak to keep the margin: the first fit hits the
    # wall's window edges, the repair's larger buffer and weight clear them.
    text = (EXAMPLES / "gap.toml").read_text().replace("obstacle_weight = 100.0", "obstacle_weight = 0.001")
    scenario = load_scenario_text(text, "weak.toml")
    first = dcdc.fit_plan(scenario).certify()
    assert first["clearance_lower_bound_m"] > first["required_m"] and not first["obstacles_ok"]
    plan = dcdc.fit_plan(scenario, certify="repair")
    record = plan.report["certification"]
    assert record["action"].startswith("repaired: refitted"), record
    assert plan.certify()["safe"]
    with pytest.raises(dcdc.bounds.PlanNotCertified, match="obstacle clearance"):
        dcdc.fit_plan(scenario, certify="reject")


def test_flown_clearance_counts_a_hit_and_skips_missing_samples():
    scenario = load_scenario(EXAMPLES / "gap.toml")
    wall = scenario.obstacles[0]
    t = np.array([0.0, 1.0, 2.0])
    positions = np.array([[[-100.0, 30.0, 10.0], [np.nan, np.nan, np.nan]],
                          [[-96.0, 0.0, 10.0], [-130.0, 0.0, 10.0]],   # in the window; in the wall
                          [[-96.0, -30.0, 10.0], [np.nan, np.nan, np.nan]]])
    out = ob.flown_clearance(scenario.obstacles, None, t, positions, [1, 2], 0.3)
    assert not out["obstacles_clear"]
    assert out["min_obstacle_clearance_agent"] == 2 and out["min_obstacle_clearance_time_s"] == 1.0
    assert out["min_obstacle_clearance_m"] == pytest.approx(wall.distance(positions[1, 1]) - 0.3)
    clear = ob.flown_clearance(scenario.obstacles, None, t, positions[:, :1], [1], 0.3)
    assert clear["obstacles_clear"] and clear["min_obstacle_clearance_m"] == pytest.approx(5.0 - 0.3)
