"""The core's threads change how fast, never what: simulations, the bank,
the prediction, the fit and the mission's certificates give the same bits on 1, 2 and 8 threads
(dcdc/threads.hpp), on the paper team and a 1,000-agent team."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys

import numpy as np
import pytest

import dcdc
from dcdc import _core, profiles, threads

THREADS = (1, 2, 8)


@pytest.fixture(autouse=True)
def restore_threads():
    before = threads.threads()
    yield
    _core.set_threads(before)


def each_thread_count(run):
    """run() on every count of THREADS, in order."""
    out = []
    for n in THREADS:
        threads.set_threads(n)
        out.append(run())
    return out


def assert_same_arrays(results, what):
    first = results[0]
    for n, other in zip(THREADS[1:], results[1:]):
        assert first.keys() == other.keys()
        for key in first:
            a, b = np.asarray(first[key]), np.asarray(other[key])
            assert a.shape == b.shape, (what, n, key)
            same = np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
            assert same, f"{what}: {key} differs on {n} threads"


@pytest.fixture(scope="module")
def big_plan():
    return dcdc.fit_plan(dcdc.layered_team(1000))


@pytest.fixture(scope="module")
def paper_plan():
    return dcdc.fit_plan(dcdc.load_scenario("paper"))


def simulation(plan, **kwargs):
    def run():
        r = dcdc.simulate(plan, **kwargs)
        out = dict(r.arrays)
        out["t"] = r.t
        out["agent_max"] = r.agent_max_tracking_error_m
        out.update({f"summary.{k}": v for k, v in r.summary.items()
                    if k not in ("seconds", "vehicle_steps_per_second") and np.isscalar(v)})
        return out
    return run


def test_threads_default_to_the_cores_and_reject_nonsense():
    assert threads.threads() >= 1
    assert threads.hardware_threads() >= 1
    for bad in (0, -1, 1025):
        with pytest.raises(ValueError, match="threads"):
            threads.set_threads(bad)
    with pytest.raises(ValueError, match="DCDC_THREADS='two'"):
        threads.parse("two", "DCDC_THREADS")


def test_the_1000_agent_simulation_is_the_same_on_any_thread_count(big_plan):
    results = each_thread_count(simulation(big_plan, duration_s=1.0, rate_hz=500.0, record_rate_hz=10.0,
                                           settle_s=0.2, noise={"position_std_m": 0.01, "seed": 3},
                                           wind={"gust_mps": 2.0, "drag_n_s_per_m": 0.3}))
    assert_same_arrays(results, "iofl, 1000 agents")
    assert results[0]["position"].shape[1] == 1000


def test_the_autopilot_simulation_is_the_same_on_any_thread_count(big_plan, paper_plan):
    for plan, what in ((big_plan, "px4, 1000 agents"), (paper_plan, "px4, paper")):
        results = each_thread_count(simulation(plan, profile="px4", duration_s=0.6, rate_hz=500.0,
                                               record_rate_hz=10.0, settle_s=0.1,
                                               link={"rate_hz": 50.0, "loss_probability": 0.2}))
        assert_same_arrays(results, what)


def test_the_bank_is_the_same_on_any_thread_count():
    profile = profiles.profile("px4")

    def run():
        n = 300
        bank = _core.VehicleBank(n, rate_hz=500.0, ground_z=None, **profile.bank_kwargs())
        rng = np.random.default_rng(5)
        start = rng.uniform(-50, 50, size=(n, 3))
        bank.set_positions(start)
        for i in range(n):
            bank.seed_estimator(i, 7 * i + 1)
        bank.set_armed(np.ones(n, dtype=bool))
        zeros = np.zeros((n, 3))
        for k in range(20):
            bank.set_setpoints(start + [0.1 * k, 0.0, 0.05 * k], zeros, zeros, np.full(n, np.nan))
            bank.step(0.02)
        return {key: np.asarray(value) for key, value in bank.state().items()}
    assert_same_arrays(each_thread_count(run), "bank, px4, 300 vehicles")


def test_the_fit_is_the_same_on_any_thread_count(big_plan):
    scenario = dcdc.layered_team(1000)
    results = each_thread_count(lambda: {"params": dcdc.fit_plan(scenario).params})
    assert_same_arrays(results, "fit, 1000 agents")
    np.testing.assert_array_equal(results[0]["params"], big_plan.params)
    paper = dcdc.load_scenario("paper")
    assert_same_arrays(each_thread_count(lambda: {"params": dcdc.fit_plan(paper).params}), "fit, paper")


def _child_simulates(plan, queue):
    queue.put(dcdc.simulate(plan, duration_s=0.2, rate_hz=500.0, record_rate_hz=10.0).position)


def test_a_forked_child_runs_serially_instead_of_hanging(big_plan):
    # GNU OpenMP's pool does not survive fork(): the core must notice.
    threads.set_threads(2)
    here = dcdc.simulate(big_plan, duration_s=0.2, rate_hz=500.0, record_rate_hz=10.0).position
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_child_simulates, args=(big_plan, queue))
    child.start()
    try:
        there = queue.get(timeout=120)  # before join: a large put waits for its reader
    except Exception:  # queue.Empty: nothing came
        child.kill()
        pytest.fail("the forked child hung in the core's threads")
    child.join(timeout=30)
    assert child.exitcode == 0
    np.testing.assert_array_equal(there, here)


def test_the_command_takes_threads_and_names_a_bad_value(tmp_path, paper_plan):
    env = dict(os.environ)
    plan = tmp_path / "plan.npz"
    paper_plan.save(plan)
    outs = []
    for n in ("1", "2"):
        out = tmp_path / f"sim{n}.npz"
        done = subprocess.run([sys.executable, "-m", "dcdc.cli", "simulate", str(plan), "--duration", "2",
                               "--threads", n, "-o", str(out), "--json"],
                              capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr
        outs.append(dict(np.load(out)))
    assert outs[0].keys() == outs[1].keys()
    for key in outs[0]:
        if outs[0][key].dtype.kind in "fiub":  # the summary (text) has the wall time in it
            assert np.array_equal(outs[0][key], outs[1][key]), key
    bad = subprocess.run([sys.executable, "-m", "dcdc.cli", "validate", "paper", "--threads", "0"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2 and "threads=0" in bad.stderr and "Traceback" not in bad.stderr
    env["DCDC_THREADS"] = "lots"
    bad = subprocess.run([sys.executable, "-m", "dcdc.cli", "validate", "paper"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2 and "DCDC_THREADS='lots'" in bad.stderr and "Traceback" not in bad.stderr


def _untimed(value):
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [_untimed(v) for v in value]
    return value


def test_the_mission_certificates_are_the_same_on_any_thread_count():
    # 400 agents: the segments' grids and the legs both go parallel.
    from dcdc.jsonsafe import jsonable
    from dcdc.mission import build_mission, certify_mission
    from dcdc.mission.stop import certify_stops

    scenario = dcdc.layered_team(400)
    mission = build_mission(dcdc.Plan(scenario, scenario.deformation().reference_parameters()), "grid:2.5")
    answers = each_thread_count(lambda: (_untimed(jsonable(certify_mission(mission))),
                                         _untimed(jsonable(certify_stops(mission)))))
    assert answers[0][0]["phases"], "the certificate has phases"
    for n, other in zip(THREADS[1:], answers[1:]):
        assert other == answers[0], f"the mission's certificates differ on {n} threads"


def test_map_in_order_keeps_the_order_and_the_first_error():
    def square_unless_5_or_9(x):
        if x in (5, 9):
            raise ValueError(f"item {x}")
        return x * x

    for n in THREADS:
        threads.set_threads(n)
        assert threads.map_in_order(lambda x: x * x, range(20)) == [x * x for x in range(20)]
        with pytest.raises(ValueError, match="item 5"):
            threads.map_in_order(square_unless_5_or_9, range(20))
        assert threads.map_in_order(square_unless_5_or_9, []) == []
        assert threads.map_in_order(lambda x: -x, range(9), most=2) == [-x for x in range(9)]
