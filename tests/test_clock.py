"""Clocks: the bridge follows the vehicles' clock (dcdc.mavlink.clock), the
harness runs on simulated time (dcdc_sitl.clock). Flights here run free
(not in lockstep) where the test is about a clock that is not the wall's."""

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

import dcdc
from dcdc.mavlink.clock import MissionClock, map_to_mission
from dcdc_sitl.cli import load_spawns
from mavharness import fly, fresh, gcs, wait_msg



class FakeWall:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


@pytest.mark.parametrize("rate", [0.98, 1.0, 1.02, 10.0])
def test_mapping_follows_a_clock_of_another_rate(rate):
    """Samples stamped by a vehicle clock running `rate` times the receiver's,
    delayed 1-3 ms with occasional 80 ms spikes, map back onto the receiver's
    clock to within the smallest delay; a fixed offset (the old map) drifts."""
    rng = np.random.default_rng(1)
    t_rx_true = np.arange(0.0, 120.0, 1 / 30)             # receiver seconds when sent
    stamps = 5.0 + rate * t_rx_true                       # the vehicle's clock
    delay = 0.001 + 0.002 * rng.random(len(stamps))
    delay[rng.random(len(stamps)) < 0.05] += 0.08
    mapped = map_to_mission(t_rx_true + delay, stamps)
    assert np.max(np.abs(mapped - t_rx_true)) < 0.004
    fixed = stamps + np.min(t_rx_true + delay - stamps)
    if rate != 1.0:
        assert np.max(np.abs(fixed - t_rx_true)) > 2.0   # what a fixed offset gets wrong


def test_mission_clock_runs_at_the_vehicles_rate():
    wall = FakeWall()
    clock = MissionClock(wall=wall)
    assert clock.now() == 0.0
    for k in range(200):                 # 10 s of wall time, vehicles at 4x, 30 Hz
        wall.t += 0.05
        for key in range(3):
            clock.observe(key, 7.0 + 4.0 * (wall.t - 100.0) + 0.001 * key)
    assert clock.rate == pytest.approx(4.0, rel=1e-3)
    before = clock.now()
    wall.t += 1.0
    assert clock.now() - before == pytest.approx(4.0, rel=1e-3)


@pytest.mark.parametrize("lockstep", [False, True])
def test_many_samples_at_once_as_one_at_a_time(lockstep):
    """MissionClock.observe_many (a poll's samples together) leaves the
    clock as observe() of each in turn: its rate, time, every vehicle's
    history and live delay, over batches of 1 to 300 samples at irregular
    wall times, vehicles heard twice in a batch, clocks that go back (a
    reboot), vehicles that fall silent."""
    rng = np.random.default_rng(4)
    walls = [FakeWall(), FakeWall()]
    one, many = (MissionClock(lockstep=lockstep, grid_s=0.02, wall=w) for w in walls)
    if lockstep:
        for c in (one, many):
            c.mark(0.0)
    clock = 5.0 + rng.random(40)  # 40 vehicles' clocks, at 2x wall time
    for batch in range(300):
        dt = rng.choice([0.004, 0.03, 0.2, 0.6])
        for w in walls:
            w.t += dt
        clock += 2.0 * dt
        size = int(rng.choice([1, 3, 7, 8, 20, 300]))
        keys = rng.integers(0, 40 if batch < 200 else 25, size)  # (then 15 fall silent)
        stamps = clock[keys] + rng.normal(0, 0.001, size)
        if rng.random() < 0.05:
            clock[keys[0]] = 0.0  # rebooted
        now = 3.0 * batch
        for k, t in zip(keys.tolist(), stamps.tolist()):
            one.observe(k, t, now, walls[0].t)
        many.observe_many(keys, stamps, now, walls[1].t)
        assert (one.rate, one.now()) == (many.rate, many.now())
        np.testing.assert_array_equal(one._count, many._count)
        np.testing.assert_array_equal(one._head, many._head)
        for k in range(len(one._count)):
            live = (one._head[k] - 1 - np.arange(one._count[k])) % 64
            assert one._hist_wall[k, live].tolist() == many._hist_wall[k, live].tolist()
            assert one._hist_vehicle[k, live].tolist() == many._hist_vehicle[k, live].tolist()
            assert one.map_live(k, 1.0, 2.0) == many.map_live(k, 1.0, 2.0)
        ask = np.arange(45)  # (keys 40-44 never heard)
        for a, b in zip(one.map_live_many(ask, np.ones(45), np.full(45, 2.0)),
                        many.map_live_many(ask, np.ones(45), np.full(45, 2.0))):
            np.testing.assert_array_equal(a, b)
    assert one.rate == pytest.approx(2.0, rel=0.01)


def test_live_times_and_slack_as_a_scan_of_each_window():
    """map_live / map_live_many keep each vehicle's least and greatest delay
    as the delays come (monotone queues); they give what a scan of every
    delay of the last WINDOW_S of wall time gives: the mission time (stamp +
    least delay) and the slack (the spread once LIVE_DELAYS are seen,
    LIVE_SLACK_S at the clock's rate before), over irregular arrivals,
    delays that jump, vehicles that fall silent, a rate change that forgets
    them all, and keys never heard."""
    from dcdc.mavlink import clock as C

    rng = np.random.default_rng(11)
    wall = FakeWall()
    clock = MissionClock(wall=wall)
    seen: dict[int, list] = {}  # key -> every (wall, delay) it was given
    for step in range(1500):
        wall.t += float(rng.choice([0.001, 0.02, 0.05, 0.4, 2.5]))
        keys = rng.integers(0, 12 if step < 1000 else 6, int(rng.integers(1, 10)))
        now = clock.now()
        delay = rng.normal(0.05, 0.02, len(keys)) + (0.3 if step % 400 > 350 else 0.0)
        for k, d in zip(keys.tolist(), delay.tolist()):
            rate_before = clock.rate
            clock.observe(k, now - d, now, wall.t)
            seen.setdefault(k, []).append((wall.t, now - (now - d)))
            seen[k] = [(w, x) for w, x in seen[k] if wall.t - w <= C.WINDOW_S]
            if abs(clock.rate / rate_before - 1.0) > C.RATE_CHANGE:
                seen.clear()  # (its delays were on the old clock: forgotten)
        ask = np.arange(15)
        t_rx, t_v = np.full(15, 3.0), rng.random(15)
        times, slack = clock.map_live_many(ask, t_rx, t_v)
        for k in ask.tolist():
            window = [x for _, x in seen.get(k, [])]
            unknown = C.LIVE_SLACK_S * clock.rate
            want_t = t_v[k] + min(window) if window else 3.0
            want_s = min(max(window) - min(window), unknown) if len(window) >= C.LIVE_DELAYS \
                else unknown
            assert times[k] == want_t and slack[k] == want_s, (step, k)
            assert clock.map_live(k, 3.0, t_v[k]) == want_t


def test_lockstep_clock_is_the_vehicles_time_and_falls_back():
    wall = FakeWall()
    clock = MissionClock(lockstep=True, grid_s=0.02, wall=wall)
    wall.t += 0.3
    assert clock.now() == pytest.approx(0.3)
    assert clock.mark(12.0)                       # first mark: offset on the 20 ms grid
    offset = clock.now() - 12.0
    assert offset == pytest.approx(round(offset / 0.02) * 0.02) and clock.now() >= 0.3 - 1e-9
    wall.t += 3.0                                 # wall time passes, the vehicles wait
    assert clock.now() == pytest.approx(12.0 + offset)
    assert not clock.mark(12.01)
    assert clock.now() == pytest.approx(12.01 + offset)
    np.testing.assert_allclose(clock.map_samples(np.zeros(2), [12.0, 12.5]),
                               [12.0 + offset, 12.5 + offset])
    wall.t += 10.0                                # the simulator is gone: run on
    assert clock.stalled and clock.now() > 12.01 + offset + 4.0
    stalled_at = clock.now()
    clock.mark(12.02)                             # it is back: on from there, never frozen
    wall.t += 0.1
    clock.mark(12.03)
    assert clock.now() == pytest.approx(stalled_at + 0.01, abs=0.021)


def _fly(plan_path, n, sitl, lockstep, **harness):
    running, port = sitl(vehicles=n, spawns=load_spawns(str(plan_path), 0.0)[:n],
                         lockstep=lockstep, speed=harness.pop("speed", math.inf if lockstep else 1.0),
                         settle_s=2.0, **harness)
    # Free-running at 3x, a busy machine can stall the bridge for a fraction
    # of a wall second, which is more than the default 0.5 s of the
    # vehicles' clock, and its late setpoints make the vehicles lag in the
    # transits by more than delta: these flights are about clocks, so a
    # link is lost after 3 s and a breach is recorded, not acted on.
    bridge, summary = fly(plan_path, port, n, lockstep=lockstep,
                          **({} if lockstep else {"link_timeout_s": 3.0, "on_breach": "continue"}))
    return running, bridge, summary


@pytest.mark.parametrize("vehicle_rate", [0.98, 1.02])
def test_flight_on_a_clock_two_percent_off(sitl, short_plan, vehicle_rate):
    """The harness's vehicles stamp their telemetry with a clock 2% fast or
    slow (free-running in real time): the bridge flies on their clock and
    the summary's tracking error stays that of the flight (0.04-0.07 m
    here), not of the clocks (a fixed offset from the first samples: 1-2 m
    by the end). Free-running, so the margin is delta, for a busy machine.
    (At 3x, a machine busy enough starved the harness, whose clock then
    wandered by 5% against the wall under the bridge's rate estimate.)"""
    n = 3
    running, bridge, summary = _fly(short_plan, n, sitl, lockstep=False, speed=1.0,
                                    bank=dcdc.VehicleBank(n), vehicle_clock_rate=vehicle_rate)
    assert summary["error"] is None and summary["lost"] == [] and summary["assumptions_held"], {
        k: summary[k] for k in ("error", "lost", "max_tracking_error_m", "min_distance_m",
                                "min_distance_pair", "min_distance_phase", "assurance")}
    assert summary["max_tracking_error_m"] <= 0.5
    # The flight's timeline is the vehicles': a second of their clock is a
    # mission second. Arrival on the mission clock is the stamp plus a delay
    # that a busy machine only lengthens (samples queued behind a stall), so
    # the clock's rate is the slope of the least delay per second of stamps,
    # which must be flat; a fit through every sample measured the stalls.
    s = bridge.samples.of(0)
    late = s[s[:, 1] > s[0, 1] + 5.0]  # once the rate is known
    second = np.floor(late[:, 1] - late[0, 1]).astype(int)
    delay = late[:, 0] - late[:, 1]
    least = np.full(second.max() + 1, np.inf)
    np.minimum.at(least, second, delay)
    heard = np.isfinite(least)
    assert heard.sum() >= 5, heard
    drift = np.polyfit(np.flatnonzero(heard) + 0.5, least[heard], 1)[0]
    # A clock on the wall's rate would drift by the 2% itself.
    assert abs(drift) <= 0.01, (drift, least)


def test_lockstep_flight_does_not_depend_on_load(sitl, short_plan):
    """The same lockstep flight twice, the second with both cores kept busy
    by other processes: the same tracking, distances and timeline."""
    n = 4
    _, _, quiet = _fly(short_plan, n, sitl, lockstep=True, bank=dcdc.VehicleBank(n))
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
    try:
        _, _, busy = _fly(short_plan, n, sitl, lockstep=True, bank=dcdc.VehicleBank(n))
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    for key in ("max_tracking_error_m", "max_tracking_error_axes_m", "tracking_error_by_agent_m",
                "min_distance_m", "min_distance_pair", "setpoints_sent", "telemetry_samples"):
        assert quiet[key] == busy[key], key
    assert quiet["ok"] and busy["ok"]
    # The timeline on the simulator's clock; before it, the bridge waited on
    # the wall clock for the simulator to start, which the load does change.
    assert busy["clock"]["simulated_s"] == pytest.approx(quiet["clock"]["simulated_s"], abs=0.011)
    for phase in ("takeoff", "transit-in", "lead-in", "plan", "lead-out", "transit-out", "land"):
        assert (busy["phase_times_s"][phase] - busy["clock"]["attached_at_s"]
                == pytest.approx(quiet["phase_times_s"][phase] - quiet["clock"]["attached_at_s"],
                                 abs=0.011)), phase


def test_harness_speed_and_timesync(sitl):
    """--speed 5: five simulated seconds per wall second (the vehicles'
    time_boot_ms and TIMESYNC say so); TIMESYNC requests are answered."""
    running, port = sitl(vehicles=1, speed=5.0)
    conn = gcs(port)
    first = fresh(conn, "LOCAL_POSITION_NED")
    t0 = time.monotonic()
    time.sleep(1.0)
    last = fresh(conn, "LOCAL_POSITION_NED")
    rate = (last.time_boot_ms - first.time_boot_ms) / 1000.0 / (time.monotonic() - t0)
    assert 3.0 < rate < 5.5  # generous: a busy machine slips the simulated clock, never speeds it
    conn.mav.timesync_send(0, 123456789)
    reply = wait_msg(conn, "TIMESYNC", cond=lambda m: m.ts1 == 123456789)
    assert reply is not None and reply.tc1 > 0
    assert abs(reply.tc1 / 1e6 - last.time_boot_ms) < 5000
    report = running.harness.report()
    assert report["simulated_s"] > 0


def test_speed_command_line_errors():
    from mavharness import script

    run = subprocess.run([script("dcdc-sitl"), "--speed", "0"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "must be a positive number or 'max'" in run.stderr
    run = subprocess.run([script("dcdc-sitl"), "--lockstep", "--processes", "2", "--vehicles", "4"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "--lockstep needs one process" in run.stderr
    run = subprocess.run([script("dcdc-sitl"), "--clock-rate", "3"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "vehicle clock rate must be in [0.5, 2]" in run.stderr

