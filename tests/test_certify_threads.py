"""The certificates give the same answer for any thread count (issue 27):
the plan certificate (with obstacles: the gap example), the bounds
certificate and alpha_min through ``dcdc._core.set_threads``, and
``dcdc certify --threads 1`` against ``--threads 2`` (JSON outputs equal);
a long parallel bounds search still stops when asked. The bitwise
comparisons of the C++ results are the ctests ``*SameAnswerForAnyThreadCount``;
these check the Python surface carries them through."""

import json
import time
from pathlib import Path

import numpy as np
import pytest

import dcdc
from dcdc import _core
from dcdc import threads as core_threads
from dcdc.generate import layered_team

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _timeless(value):
    """The value without its wall-clock times (seconds, timings)."""
    if isinstance(value, dict):
        return {k: _timeless(v) for k, v in value.items() if "seconds" not in k and k != "timings"}
    if isinstance(value, list):
        return [_timeless(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


@pytest.fixture
def threads():
    """Runs a function under 1 thread and under 2 and returns both results;
    the count is restored afterwards."""
    before = _core.threads()

    def run(f):
        out = []
        for n in (1, 2):
            core_threads.set_threads(n)
            assert _core.threads() == n
            out.append(_timeless(f()))
        return out

    yield run
    _core.set_threads(before)


def test_plan_certificate_paper_and_gap(threads):
    for source in ("paper", str(EXAMPLES / "gap.toml")):
        sc = dcdc.load_scenario(source)
        plan = dcdc.Plan(sc, dcdc.random_start(sc, 5))
        one, two = threads(lambda plan=plan: plan.certify(segment_s=0.02))
        assert one == two, source
        assert one["candidate_pairs"] > 0
    # the gap example has its wall: the obstacle part ran
    assert one["obstacle_candidates"] > 0 and one["worst_obstacle"] >= 0


def test_plan_certificate_thousand_agents(threads):
    sc = layered_team(1000, spacing_m=8.0, beta=(0.47, 0.53))
    plan = dcdc.Plan(sc, dcdc.random_start(sc, 2))
    one, two = threads(lambda: plan.certify(segment_s=0.25))
    assert one == two
    assert one["candidate_pairs"] > 0


def test_bounds_certificate_and_alpha_min(threads):
    paper = dcdc.load_scenario("paper")
    for mode in ("uniform", "independent"):
        one, two = threads(lambda mode=mode: dcdc.certify_bounds(paper, mode=mode))
        assert one == two, mode
        assert one["boxes"] > 0
    one, two = threads(lambda: dcdc.alpha_min(paper, mode="uniform", step=0.05))
    assert one == two
    big = layered_team(1000, spacing_m=8.0, beta=(0.35, 0.65))
    one, two = threads(lambda: dcdc.certify_bounds(big, max_boxes=2000))
    assert one == two
    assert one["stopped"] == "box limit"


def test_mission_certificate(threads):
    """The whole mission's certificate: its plan phase is the core's plan
    certificate (in parallel), the other legs numpy."""
    from dcdc.mission import build_mission, certify_mission

    plan = dcdc.Plan(dcdc.load_scenario("paper"), dcdc.random_start(dcdc.load_scenario("paper"), 4))
    mission = build_mission(plan, "grid:3")
    one, two = threads(lambda: certify_mission(mission))
    assert one == two
    assert "plan" in [p["phase"] for p in one["phases"]]


def test_parallel_bounds_search_stops_when_asked():
    before = _core.threads()
    core_threads.set_threads(2)
    try:
        big = layered_team(1000, spacing_m=8.0, beta=(0.3, 0.7))
        asked = []

        def progress(p):
            if p["seconds"] < 0.3:
                return True
            asked.append(time.monotonic())
            return False

        cert = dcdc.certify_bounds(big, mode="independent", progress=progress)
        assert cert["stopped"] == "interrupted"
        assert time.monotonic() - asked[0] < 0.5
        start = time.monotonic()
        cert = dcdc.certify_bounds(big, mode="independent", budget_s=0.3)
        assert cert["stopped"] == "budget"
        assert time.monotonic() - start < 0.3 + 0.5
    finally:
        _core.set_threads(before)


def test_long_certificates_release_the_gil():
    """Python threads run while the core certifies (the bindings release the
    GIL around certify_plan, certify_bounds and alpha_min)."""
    import threading

    big = layered_team(1000, spacing_m=8.0, beta=(0.3, 0.7))
    plan = dcdc.Plan(big, big.deformation().reference_parameters())
    calls = {"bounds": lambda: dcdc.certify_bounds(big, mode="independent", budget_s=0.4),
             "plan": lambda: plan.certify(segment_s=0.1)}
    for name, call in calls.items():
        done = threading.Event()
        worker = threading.Thread(target=lambda call=call, done=done: (call(), done.set()))
        ticks = 0
        worker.start()
        while not done.is_set():
            ticks += 1
            time.sleep(0.001)
        worker.join()
        assert ticks >= 20, name  # the main thread kept running for >= 20 ms of it


def test_dcdc_certify_threads_1_and_2_print_the_same_json(run_dcdc, tmp_path):
    sc = dcdc.load_scenario(str(EXAMPLES / "gap.toml"))
    path = tmp_path / "gap.npz"
    dcdc.Plan(sc, dcdc.random_start(sc, 3)).save(path)
    outs = []
    for n in ("1", "2"):
        r = run_dcdc("certify", str(path), "--threads", n, "--json", check_rc=None)
        assert r.returncode in (0, 1), r.stderr
        outs.append(_timeless(json.loads(r.stdout)))
    assert outs[0] == outs[1]
    assert outs[0]["candidate_pairs"] > 0
