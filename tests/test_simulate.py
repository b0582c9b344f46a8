"""The simulator's Python surface: dcdc.simulate, SimulationResult, VehicleBank,
dcdc simulate and dcdc report-figures (the numerics are tested in C++)."""

import json

import numpy as np
import pytest

import dcdc


@pytest.fixture(scope="module")
def paper_plan():
    """The paper team fitted from random weights (as scripts/run-paper.sh does)."""
    return dcdc.fit_plan(dcdc.load_scenario("paper"), start="random", seed=1)


@pytest.fixture(scope="module")
def rigid_plan():
    s = dcdc.load_scenario("paper")
    return dcdc.Plan(s, s.deformation().reference_parameters())


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory, paper_plan):
    path = tmp_path_factory.mktemp("plans") / "plan.npz"
    paper_plan.save(path)
    return path


def test_api_shapes_units_and_summary(rigid_plan):
    r = dcdc.simulate(rigid_plan, duration_s=3.0, record_rate_hz=20.0)
    assert r.t.shape == (61,) and r.t[0] == 0.0 and r.t[-1] == pytest.approx(3.0)
    np.testing.assert_array_equal(r.agent_ids, np.arange(1, 17))
    for name, shape in [("position", (61, 16, 3)), ("desired_position", (61, 16, 3)),
                        ("velocity", (61, 16, 3)), ("quaternion", (61, 16, 4)),
                        ("thrust", (61, 16)), ("rotor_speed", (61, 16, 4)),
                        ("saturated", (61, 16)), ("min_distance", (61,))]:
        assert getattr(r, name).shape == shape, name
    assert r.saturated.dtype == bool
    np.testing.assert_allclose(np.linalg.norm(r.quaternion, axis=2), 1.0, atol=1e-12)
    # Newtons and rad/s: thrust near m g = 4.905 N, rotors near 202 rad/s; metres: z = 10.
    assert np.all((r.thrust > 4.9) & (r.thrust < 4.96))
    assert np.all((r.rotor_speed > 200) & (r.rotor_speed < 206))
    np.testing.assert_allclose(r.position[..., 2], 10.0, atol=1e-6)
    s = r.summary
    for key in ("max_tracking_error_m", "min_actual_distance_m", "saturated", "vehicle_steps",
                "seconds", "delta_m", "epsilon_m", "tracking_within_delta",
                "distance_above_2epsilon", "certificate_held"):
        assert key in s, key
    assert s["vehicle_steps"] == 3000 * 16
    assert s["delta_m"] == 0.5 and s["epsilon_m"] == 0.3  # the scenario's
    assert s["min_actual_distance_m"] == pytest.approx(6.5, abs=1e-4)
    json.dumps(s)  # JSON-able


def test_paper_plan_tracks_within_delta(paper_plan):
    r = dcdc.simulate(paper_plan, duration_s=12.0, record_rate_hz=10.0)
    s = r.summary
    assert s["max_tracking_error_m"] < 1e-3 < paper_plan.scenario.delta_m
    assert s["tracking_within_delta"] and s["distance_above_2epsilon"] and s["certificate_held"]
    assert not s["saturated"] and s["near_singular_steps"] == 0
    six = r.index_of(6)
    thrust = r.thrust[:, six]
    assert 4.905 < thrust.min() < thrust.max() < 4.95  # m g plus a small periodic wobble
    assert np.all(np.abs(r.rotor_speed[:, six] - 203) < 2)
    se3 = dcdc.simulate(paper_plan, controller="se3", duration_s=12.0, record_rate_hz=0)
    assert se3.summary["max_tracking_error_m"] < 0.05
    assert se3.t.shape == (0,)


def test_rest_start_is_a_transient_that_saturates_se3(rigid_plan):
    """From rest the plan's 8.4 m/s initial speed must be caught up: the stiff
    SE(3) loop clips rotors (reported), the slow IOFL poles leave a large error."""
    se3 = dcdc.simulate(rigid_plan, controller="se3", start="rest", duration_s=3.0, settle_s=0.0)
    assert se3.summary["saturated"] and se3.summary["saturated_vehicles"] == 16
    assert se3.saturated[:5].any() and se3.summary["max_rotor_speed_rad_s"] == pytest.approx(285.9, abs=0.1)
    iofl = dcdc.simulate(rigid_plan, start="rest", duration_s=3.0, settle_s=0.0)
    assert iofl.summary["max_tracking_error_m"] > 1.0 and not iofl.summary["tracking_within_delta"]
    assert np.all(np.isfinite(iofl.position))


def test_disturbances_change_the_outcome(rigid_plan):
    failed = dcdc.simulate(rigid_plan, duration_s=4.0, settle_s=0.0, record_rate_hz=10,
                           rotor_failures=[(6, 1, 1.0)])
    assert failed.summary["max_tracking_error_agent"] == 6
    assert not failed.summary["tracking_within_delta"]
    assert failed.summary["disturbances"]["rotor_failures"][0]["agent"] == 6
    lost = dcdc.simulate(rigid_plan, duration_s=3.0, settle_s=0.0, lost_vehicles=[(6, 1.0)])
    assert lost.summary["tracking_within_delta"]
    assert lost.position[-1, 5, 2] < 0  # it fell from 10 m
    noisy = dcdc.simulate(rigid_plan, duration_s=2.0, settle_s=0.0,
                          noise={"position_std_m": 0.02, "seed": 3}, wind={"gust_mps": 2.0})
    again = dcdc.simulate(rigid_plan, duration_s=2.0, settle_s=0.0,
                          noise={"position_std_m": 0.02, "seed": 3}, wind={"gust_mps": 2.0})
    np.testing.assert_array_equal(noisy.position, again.position)
    assert noisy.summary["max_tracking_error_m"] > 1e-3


@pytest.mark.parametrize("kwargs, message", [
    ({"controller": "pid"}, "controller must be 'iofl', 'se3', 'px4' or 'ardupilot'"),
    ({"duration_s": 100.0}, "longer than the plan"),
    ({"rate_hz": 1.0}, "rate_hz"),
    ({"rotor_failures": [(17, 1, 1.0)]}, "agent 17 is not in the team"),
    ({"rotor_failures": [(3, 5, 1.0)]}, "rotor 5 is not 1..4"),
    ({"lost_vehicles": [(0, 1.0)]}, "agent 0 is not in the team"),
    ({"noise": {"sigma": 1.0}}, "unknown key 'sigma'"),
    ({"start": "hover"}, "start must be 'matched' or 'rest'"),
])
def test_bad_options_raise_value_error(rigid_plan, kwargs, message):
    with pytest.raises(ValueError, match=message):
        dcdc.simulate(rigid_plan, **{"duration_s": 1.0, **kwargs})


def test_progress_is_called_and_can_stop_or_raise(rigid_plan):
    seen = []
    r = dcdc.simulate(rigid_plan, duration_s=4.0, progress=lambda t, end: seen.append((t, end)) or len(seen) < 2)
    assert len(seen) == 2 and seen[0][1] == pytest.approx(4.0)
    assert not r.summary["completed"]

    def boom(t, end):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        dcdc.simulate(rigid_plan, duration_s=3.0, progress=boom)


def test_result_round_trip(tmp_path, rigid_plan):
    r = dcdc.simulate(rigid_plan, duration_s=1.0, record_rate_hz=10)
    r.save(tmp_path / "r.npz")
    back = dcdc.load_result(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.position, r.position)
    assert back.summary == json.loads(json.dumps(r.summary))
    np.testing.assert_array_equal(back.plan().params, rigid_plan.params)
    with pytest.raises(dcdc.PlanError, match="no such simulation result"):
        dcdc.load_result(tmp_path / "missing.npz")


def test_cli_simulate_json_npz_and_figures(run_dcdc, plan_file, tmp_path):
    out = tmp_path / "res.npz"
    figures = tmp_path / "fig"
    result = run_dcdc("simulate", str(plan_file), "-o", str(out), "--json", "--duration", "6",
                      "--record-rate", "10", "--figures", str(figures), check_rc=0)
    summary = json.loads(result.stdout)
    for key in ("max_tracking_error_m", "min_actual_distance_m", "saturated", "vehicle_steps",
                "seconds", "delta_m", "epsilon_m", "tracking_within_delta",
                "distance_above_2epsilon"):
        assert key in summary, key
    assert summary["vehicle_steps"] == 6000 * 16
    assert summary["tracking_within_delta"] is True
    assert "simulating 16 vehicles" in result.stderr
    data = np.load(out)
    assert data["t"].shape == (61,)
    for key, shape in [("position", (61, 16, 3)), ("desired_position", (61, 16, 3)),
                       ("thrust", (61, 16)), ("rotor_speed", (61, 16, 4)), ("agent_ids", (16,))]:
        assert data[key].shape == shape, key
    names = sorted(p.name for p in figures.iterdir())
    assert names == sorted(["formation.png", "quad6_x.png", "quad6_y.png", "quad6_thrust.png",
                            "quad6_rotors.png", "weights.png", "min_distance.png",
                            "tracking_error.png"])
    again = tmp_path / "again"
    listed = run_dcdc("report-figures", str(out), "--plan", str(plan_file), "-o", str(again),
                      "--agent", "9", check_rc=0)
    assert (again / "quad9_rotors.png").stat().st_size > 1000
    assert str(again / "formation.png") in listed.stdout


def test_cli_simulate_text_and_strict(run_dcdc, plan_file, tmp_path):
    out = tmp_path / "r.npz"
    result = run_dcdc("simulate", str(plan_file), "-o", str(out), "--duration", "2", "--settle", "0",
                      "--controller", "se3", check_rc=0)
    assert "certificate assumptions in closed loop: HELD" in result.stdout
    failed = run_dcdc("simulate", str(plan_file), "-o", str(out), "--duration", "3", "--settle", "0",
                      "--fail-rotor", "6:2:0.5", "--strict", check_rc=1)
    assert "DID NOT HOLD" in failed.stdout


@pytest.mark.parametrize("args, message", [
    (["--rate", "-5"], "--rate -5"),
    (["--duration", "100"], "--duration 100"),
    (["--fail-rotor", "99:1:1"], "agent 99 is not in the team"),
    (["--fail-rotor", "6:x"], "--fail-rotor '6:x'"),
    (["--lose", "3:1:2"], "--lose '3:1:2'"),
    (["--record-rate", "0", "--figures", "fig"], "--figures needs recorded samples"),
])
def test_cli_simulate_bad_input_exits_2(run_dcdc, plan_file, tmp_path, args, message):
    result = run_dcdc("simulate", str(plan_file), "-o", str(tmp_path / "r.npz"), *args, check_rc=2)
    assert message in result.stderr
    assert "Traceback" not in result.stderr


def test_cli_bad_files_exit_2(run_dcdc, tmp_path):
    result = run_dcdc("simulate", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "r.npz"),
                      check_rc=2)
    assert "no such plan file" in result.stderr
    (tmp_path / "junk.npz").write_text("not a zip")
    result = run_dcdc("report-figures", str(tmp_path / "junk.npz"), "-o", str(tmp_path / "f"),
                      check_rc=2)
    assert "not a dcdc simulation result" in result.stderr


def test_vehicle_bank_takeoff_hover_land():
    bank = dcdc.VehicleBank(4)
    assert len(bank) == 4 and bank.dt == pytest.approx(1 / 500)
    spawn = np.array([[0, 0, 0], [3, 0, 0], [6, 0, 0], [9, 0, 0]], dtype=float)
    bank.set_positions(spawn)
    s = bank.state()
    assert s["on_ground"].all() and not s["armed"].any()
    assert s["position"].shape == (4, 3) and s["quaternion"].shape == (4, 4)
    assert s["rotor_speed"].shape == (4, 4) and s["thrust"].shape == (4,)
    assert s["armed"].dtype == bool and isinstance(s["time_s"], float)
    np.testing.assert_array_equal(s["quaternion"][:, 0], 1.0)
    armed = np.array([True, True, True, False])
    bank.set_armed(armed)
    target = spawn + [0, 0, 5]
    nan3 = np.full((4, 3), np.nan)
    bank.set_setpoints(target, nan3, nan3, np.full(4, np.nan))
    assert bank.step(10.0) == 5000
    s = bank.state()
    assert s["time_s"] == pytest.approx(10.0)
    np.testing.assert_allclose(s["position"][:3], target[:3], atol=0.02)
    assert not s["on_ground"][:3].any() and s["on_ground"][3]
    np.testing.assert_allclose(s["thrust"][:3], 4.905, atol=0.01)
    np.testing.assert_allclose(s["rotor_speed"][:3], 202.18, atol=0.5)
    np.testing.assert_array_equal(s["rotor_speed"][3], 0.0)
    # Velocity feed-forward and yaw: vehicle 0 moves east at 1 m/s along a moving setpoint.
    for k in range(50):
        p = target.copy()
        p[0, 0] = 0.1 * (k + 1)
        vel = np.zeros((4, 3))
        vel[0, 0] = 1.0
        bank.set_setpoints(p, vel, yaw=np.array([0.5, 0, 0, 0]))
        bank.step(0.1)
    s = bank.state()
    assert s["velocity"][0, 0] == pytest.approx(1.0, abs=0.05)
    w, z = s["quaternion"][0, 0], s["quaternion"][0, 3]
    assert 2 * np.arctan2(z, w) == pytest.approx(0.5, abs=0.02)
    # Disarm in the air: rotors stop, it falls and rests on the ground.
    bank.set_armed(np.array([True, False, True, False]))
    bank.fail_rotor(2, 1)
    bank.step(3.0)
    s = bank.state()
    assert s["on_ground"][1] and s["position"][1, 2] == 0.0 and s["thrust"][1] == 0.0
    assert abs(s["position"][2, 2] - 5.0) > 0.5  # lost a rotor


def test_vehicle_bank_bad_input():
    bank = dcdc.VehicleBank(2, rate_hz=200.0, layout="x", ground_z=None)
    with pytest.raises(ValueError, match="3 rows; the bank has 2"):
        bank.set_positions(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"position must have shape \(2, 3\)"):
        bank.set_setpoints(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"yaw must have shape \(2,\)"):
        bank.set_setpoints(np.zeros((2, 3)), yaw=np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        bank.set_armed(np.ones(3, bool))
    with pytest.raises(ValueError, match="rotor must be 1..4"):
        bank.fail_rotor(0, 0)
    with pytest.raises(IndexError, match="vehicle index 5"):
        bank.set_spawn(5, [0, 0, 0])
    with pytest.raises(ValueError, match="rotor layout"):
        dcdc.VehicleBank(2, layout="hexa")
    with pytest.raises(ValueError, match="rate_hz"):
        dcdc.VehicleBank(2, rate_hz=0.0)
    with pytest.raises(ValueError, match="infinite"):
        bank.set_setpoints(np.full((2, 3), np.inf))
    # No ground: a disarmed vehicle falls freely.
    bank.step(1.0)
    assert bank.state()["position"][0, 2] == pytest.approx(-0.5 * 9.81, abs=0.01)


def _px4_bank(n, copies=1, start=None):
    """A px4 bank of `copies` of n vehicles, at rest and armed at `start`
    (n, 3), each on its own estimator stream."""
    from dcdc import profiles
    bank = dcdc.VehicleBank(n * copies, rate_hz=500.0, ground_z=None, **profiles.profile("px4").bank_kwargs())
    start = np.random.default_rng(3).uniform(-20, 20, size=(n, 3)) if start is None else start
    bank.set_positions(np.tile(start, (copies, 1)))
    for i in range(n * copies):
        bank.seed_estimator(i, 11 * i + 2)
    bank.set_armed(np.ones(n * copies, dtype=bool))
    bank.set_setpoints(np.tile(start, (copies, 1)), yaw=np.zeros(n * copies))
    return bank, start


def test_track_flies_as_setpoints_and_steps_tick_by_tick():
    """bank.track is the prediction's loop in C++: the same vehicles, bit for
    bit, as set_setpoints + step per tick from Python, and the errors and
    tilts it reports are the ones measured at each counted tick; vehicle i
    follows row i % R (copies of one team), and a tick not a multiple of the
    physics step carries its remainder as step() does."""
    n, copies, ticks, dt = 5, 3, 60, 0.0213
    t = np.arange(ticks) * dt
    rng = np.random.default_rng(4)
    base = rng.uniform(-20, 20, size=(n, 3))
    speed = rng.uniform(-4, 4, size=(n, 3))
    pos = base[None] + t[:, None, None] * speed[None]
    vel = np.broadcast_to(speed, pos.shape).copy()
    acc = np.zeros_like(pos)
    counted = t >= 0.4
    a, _ = _px4_bank(n, copies, base)
    b, _ = _px4_bank(n, copies, base)
    limit = 0.05
    worst = np.zeros(n * copies)
    tick = np.full(n * copies, -1)
    tilt = np.zeros(n * copies)
    limited = np.zeros(n * copies, dtype=int)
    steps = 0
    for k in range(ticks):
        s = b.state()
        if counted[k]:
            err = np.abs(s["position"] - np.tile(pos[k], (copies, 1))).max(axis=1)
            higher = (tick < 0) | (err > worst)
            worst[higher], tick[higher] = err[higher], k
            tilt = np.maximum(tilt, s["tilt_setpoint"])
            limited += s["tilt_setpoint"] >= limit
        b.set_setpoints(np.tile(pos[k], (copies, 1)), np.tile(vel[k], (copies, 1)),
                        np.tile(acc[k], (copies, 1)), np.zeros(n * copies))
        steps += b.step(dt)
    out = a.track(pos, vel, acc, dt, counted, limit)
    for key in ("position", "velocity", "quaternion", "tilt_setpoint"):
        np.testing.assert_array_equal(a.state()[key], b.state()[key], err_msg=key)
    assert a.time_s == b.time_s and out["steps"] == steps
    np.testing.assert_array_equal(out["max_error_m"], worst)
    np.testing.assert_array_equal(out["max_tick"], tick)
    np.testing.assert_array_equal(out["tilt_max_rad"], tilt)
    np.testing.assert_array_equal(out["limited_ticks"], limited)
    assert limited.sum() > 0 and worst.max() > 0.01  # the comparison saw something
    # Nothing counted: no errors, no tick.
    none = a.track(pos[:3], vel[:3], acc[:3], dt, np.zeros(3, bool))
    assert (none["max_tick"] == -1).all() and (none["max_error_m"] == 0).all()


def test_track_bad_input_names_what_does_not_fit():
    bank, _ = _px4_bank(4)
    z = np.zeros((10, 4, 3))
    with pytest.raises(ValueError, match="not copies of 3 setpoint rows"):
        bank.track(np.zeros((10, 3, 3)), np.zeros((10, 3, 3)), np.zeros((10, 3, 3)), 0.02, np.ones(10, bool))
    with pytest.raises(ValueError, match=r"velocity must have shape \(10, 4, 3\)"):
        bank.track(z, np.zeros((9, 4, 3)), z, 0.02, np.ones(10, bool))
    with pytest.raises(ValueError, match=r"counted must have one flag per tick \(10\), got 9"):
        bank.track(z, z, z, 0.02, np.ones(9, bool))
    with pytest.raises(ValueError, match="the tick must be > 0 s, got 0"):
        bank.track(z, z, z, 0.0, np.ones(10, bool))
    bad = z.copy()
    bad[3, 1, 2] = np.nan
    with pytest.raises(ValueError, match="setpoints must be finite"):
        bank.track(bad, z, z, 0.02, np.ones(10, bool))
    with pytest.raises(ValueError, match=r"shape \(ticks, rows, 3\)"):
        bank.track(np.zeros((10, 3)), z, z, 0.02, np.ones(10, bool))


def test_options_are_keyword_constructible_with_repr():
    q = dcdc.QuadParams(layout="x", thrust_to_weight=3.0)
    assert q.rotor_speed_limit == pytest.approx(350.2, abs=0.1)
    assert "layout='x'" in repr(q)
    with pytest.raises(TypeError, match="unknown option 'masss'"):
        dcdc.QuadParams(masss=1.0)
    g = dcdc.IoflGains.from_poles(2.0, 4.0)
    assert (g.k0, g.k3, g.c0) == (16.0, 8.0, 16.0)
    assert dcdc.SimulationOptions(controller="se3").controller == "se3"
