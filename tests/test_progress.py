"""The mission's clock during a flight (dcdc.mavlink.progress) and the
runtime monitor (dcdc.mavlink.assurance): retimings that keep the
certificate, and breaches found where they are."""

from __future__ import annotations

import numpy as np
import pytest

from dcdc.mavlink.assurance import Monitor
from dcdc.mavlink.progress import SMOOTH_PEAK, Progress, move_duration


def sample(progress: Progress, t0: float, t1: float, dt: float = 1e-3):
    ts = np.arange(t0, t1, dt)
    return ts, np.array([progress.at(t) for t in ts])


def test_a_run_stops_at_its_end_and_a_pause_stands_still():
    p = Progress(t0=2.0, tau0=0.0, end=10.0)
    assert p.at(5.0) == (0.0, 0.0, 0.0) and p.done(5.0)
    p.run(5.0, until=3.0)
    assert p.at(6.5) == (1.5, 1.0, 0.0) and not p.done(6.5)
    assert p.at(9.0) == (3.0, 0.0, 0.0) and p.done(9.0)
    p.run(9.0)
    assert p.at(100.0)[0] == 10.0  # never past the mission's end


@pytest.mark.parametrize("T", [1.0, 2.95, 9.82])
def test_the_stop_is_a_monotone_retiming_to_rest_at_half_its_duration(T):
    p = Progress(end=1e9)
    p.run(0.0)
    tau_end = p.stop(4.0, T)
    assert tau_end == pytest.approx(4.0 + T / 2)
    ts, v = sample(p, 4.0, 4.0 + T + 1.0)
    tau, rate, curve = v.T
    assert np.all(np.diff(tau) >= -1e-12)                # monotone
    assert np.all((rate >= -1e-12) & (rate <= 1 + 1e-12))
    assert rate[0] == pytest.approx(1.0) and rate[-1] == 0.0  # from rate 1, C^1 at its start
    assert tau[-1] == pytest.approx(tau_end, abs=1e-9) and p.done(4.0 + T)
    assert np.max(np.abs(curve)) <= SMOOTH_PEAK / T + 1e-9
    np.testing.assert_allclose(np.gradient(tau, ts)[5:-5], rate[5:-5], atol=1e-3)
    np.testing.assert_allclose(np.gradient(rate, ts)[5:-5], curve[5:-5], atol=2e-3)


def test_a_stop_from_rest_stays_at_rest():
    p = Progress(end=20.0)
    p.run(0.0, until=3.0)
    assert p.stop(10.0, 2.0) == 3.0
    assert p.kind == "pause" and p.at(11.0) == (3.0, 0.0, 0.0)


@pytest.mark.parametrize("distance", [0.05, 1.0, 40.0])
def test_a_move_is_rest_to_rest_no_faster_than_the_mission_nor_the_stop(distance):
    T = 3.0
    D = move_duration(distance, T)
    p = Progress(end=1e9)
    p.move(0.0, distance, D)
    ts, v = sample(p, 0.0, D + 0.5)
    tau, rate, curve = v.T
    assert tau[0] == 0.0 and tau[-1] == pytest.approx(distance)
    assert rate[0] == 0.0 and rate[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(tau) >= -1e-12) and rate.max() <= 1.0 + 1e-9
    assert np.max(np.abs(curve)) <= SMOOTH_PEAK / T + 1e-9


def test_the_monitor_compares_each_sample_with_the_setpoint_at_its_own_time():
    m = Monitor(n=2, delta_m=0.5, link_timeout_s=0.5, armed=True)
    for k in range(10):  # both vehicles' setpoints move east at 10 m/s, ticks of 20 ms
        t = 0.02 * k
        m.sent(t, np.array([[10 * t, 0.0, 2.0], [10 * t, 5.0, 2.0]]))
    # Vehicle 0 reports a sample of t = 0.05 s where the setpoint was then (0.5 m): on track,
    # though the newest setpoint is 1.3 m ahead. Vehicle 1 reports 0.6 m behind its setpoint.
    got = m.check_tracking(np.array([0, 1]), np.array([0.1, 0.1]), np.array([0.05, 0.05]),
                           np.array([[0.5, 0.0, 2.0], [-0.1, 5.0, 2.0]]), [7, 8], now=0.18)
    assert [(b.kind, b.agent) for b in got] == [("tracking", 8)]
    assert got[0].value == pytest.approx(0.6) and got[0].time_s == pytest.approx(0.05)
    assert m.worst[0] == pytest.approx(0.0, abs=1e-12)
    # The same samples again are not checked twice; a breach is recorded once a vehicle.
    assert m.check_tracking(np.array([1]), np.array([0.1]), np.array([0.05]),
                            np.array([[-1.0, 5.0, 2.0]]), [7, 8], now=0.2) == []
    assert m.check_tracking(np.array([1]), np.array([0.15]), np.array([0.1]),
                            np.array([[-1.0, 5.0, 2.0]]), [7, 8], now=0.2) == []
    assert m.worst[1] == pytest.approx(2.0)


def test_a_breach_after_a_gap_in_the_bridges_own_ticks_says_so():
    m = Monitor(n=2, delta_m=0.5, link_timeout_s=0.5, armed=True, period_s=0.02)
    times = [0.02 * k for k in range(20)] + [0.38 + 0.2] + [0.6 + 0.02 * k for k in range(100)]
    for t in times:  # a 200 ms stall of the bridge between 0.38 s and 0.58 s
        m.sent(t, np.array([[0.0, 0.0, 2.0], [0.0, 5.0, 2.0]]))
    on_time = m.check_tracking(np.array([0]), np.array([0.3]), np.array([0.3]),
                               np.array([[0.7, 0.0, 2.0]]), [1, 2], now=0.32)
    late = m.check_tracking(np.array([1]), np.array([0.7]), np.array([0.65]),
                            np.array([[0.7, 5.0, 2.0]]), [1, 2], now=0.7)
    assert on_time[0].tick_gap_s == pytest.approx(0.02)
    assert "ran late" not in on_time[0].text
    assert late[0].tick_gap_s == pytest.approx(0.2)
    assert "after a 200 ms gap in the bridge's own setpoints" in late[0].text
    assert late[0].record()["tick_gap_s"] == pytest.approx(0.2)
    # A gap more than GAP_WINDOW_S before the sample is not this breach's.
    assert m.tick_gap(0.58 + 1.2) == pytest.approx(0.02)


def test_an_unarmed_monitor_checks_nothing():
    m = Monitor(n=1, delta_m=0.1, link_timeout_s=0.5)
    m.sent(0.0, np.zeros((1, 3)))
    m.sent(0.1, np.zeros((1, 3)))
    assert m.check_tracking(np.array([0]), np.array([0.1]), np.array([0.1]),
                            np.array([[5.0, 0.0, 0.0]]), [1], now=0.1) == []
