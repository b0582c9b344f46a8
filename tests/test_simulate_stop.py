"""The simulator flying the certified stop: the plan on the stop's clock
(dcdc.mission.stop.stop_clock) from a given instant, its derivatives by the
chain rule, to rest on the same paths."""
import numpy as np
import pytest

import dcdc
from dcdc.mission.stop import stop_clock


@pytest.fixture(scope="module")
def paper():
    return dcdc.fit_plan(dcdc.load_scenario("paper"))


def test_the_stop_flies_the_plan_on_the_stops_clock_to_rest(paper):
    t_s, T = paper.t0 + 20.0, 9.82
    r = dcdc.simulate(paper, stop=(t_s, T), record_rate_hz=50.0, duration_s=40.0)
    tau, rate, _ = stop_clock(t_s, T)
    t = np.asarray(r.t)
    want = np.asarray(paper.positions(tau(t)))
    assert np.max(np.abs(np.asarray(r.desired_position) - want)) < 1e-9
    # The desired velocity is the plan's times the clock's rate: zero at rest.
    v = np.asarray(paper.derivative(tau(t), 1)) * rate(t)[:, None, None]
    assert np.max(np.abs(np.asarray(r.desired_velocity) - v)) < 1e-9
    rest = t >= t_s + T
    assert rest.any() and np.max(np.abs(np.asarray(r.desired_velocity)[rest])) == 0.0
    # IOFL tracks the stop as it tracks the plan (its reference up to snap is smooth enough),
    # and the team comes to rest where the stop certificate says: T / 2 of plan time later.
    assert r.summary["max_tracking_error_m"] < 1e-3
    assert np.max(np.abs(np.asarray(r.velocity)[t >= t_s + T + 2.0])) < 1e-3
    assert np.allclose(np.asarray(r.desired_position)[-1], np.asarray(paper.positions([t_s + T / 2]))[0])


def test_before_the_stop_nothing_changes(paper):
    a = dcdc.simulate(paper, record_rate_hz=50.0, duration_s=12.0)
    b = dcdc.simulate(paper, stop=(paper.t0 + 10.0, 5.0), record_rate_hz=50.0, duration_s=12.0)
    t = np.asarray(a.t)
    before = t <= paper.t0 + 10.0
    assert np.array_equal(np.asarray(a.position)[before], np.asarray(b.position)[before])
    assert not np.array_equal(np.asarray(a.position)[~before], np.asarray(b.position)[~before])


def test_a_stop_that_would_rest_after_the_plan_is_refused(paper):
    with pytest.raises(ValueError, match="comes to rest at .* after the plan's end"):
        dcdc.simulate(paper, stop=(paper.tf - 1.0, 9.82))
    with pytest.raises(ValueError, match="stop_duration_s must be > 0"):
        dcdc.simulate(paper, stop=(paper.t0 + 1.0, 0.0))
