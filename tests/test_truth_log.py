"""dcdc-sitl's truth log (--log, HarnessOptions.truth_log): every vehicle's
true state on a fixed grid of simulated time, telemetry or not, without
changing the flight it records."""

import math

import numpy as np
import pytest

import dcdc
from dcdc_sitl.cli import load_spawns, main as sitl_main
from mavharness import fly


def _flight(sitl, plan, n, **options):
    running, port = sitl(vehicles=n, spawns=load_spawns(str(plan), 0.0)[:n], lockstep=True,
                         speed=math.inf, settle_s=2.0, bank=dcdc.VehicleBank(n), **options)
    _, summary = fly(plan, port, n)
    h = running.harness
    running.stop()  # closes the harness: the log is written
    return h, summary


def test_the_truth_log_records_a_silenced_vehicle_and_changes_nothing(sitl, short_plan, tmp_path):
    n, silent_at = 3, 9.0
    path = tmp_path / "truth.npz"
    hold = {"COM_OBL_RC_ACT": 5}  # the offboard-loss failsafe holds (its default lands)
    logged, summary = _flight(sitl, short_plan, n, silence={1: silent_at}, truth_log=str(path),
                              params=hold)
    plain, plain_summary = _flight(sitl, short_plan, n, silence={1: silent_at}, params=hold)
    assert summary["lost"] == plain_summary["lost"] == [2]
    # The same physics, step for step: logging cuts the bank's steps, never changes them.
    assert logged.steps_done == plain.steps_done
    np.testing.assert_array_equal(logged.state["position"], plain.state["position"])
    with np.load(path) as log:
        t, position, armed = log["t"], log["position"], log["armed"]
        assert log["sysid"].tolist() == [1, 2, 3] and float(log["rate_hz"]) == 50.0
        assert position.shape == (len(t), n, 3) and armed.shape == (len(t), n)
        # A sample every 20 ms of simulated time, from 0 to the end of the run.
        np.testing.assert_allclose(t, np.arange(len(t)) * 0.02, atol=1e-12)
        assert t[-1] == pytest.approx(logged.steps_done / logged.options.rate_hz, abs=0.02)
        if logged.steps_done % 10 == 0:  # the run ended on a sample: the last one is the bank's state
            np.testing.assert_array_equal(position[-1], logged.state["position"])
        # The silenced vehicle sent nothing after 9 s, but its truth goes on:
        # it stays armed and in the air where PX4 holds on offboard loss.
        after = t > silent_at + 1.0
        assert after.sum() > 50
        assert armed[after, 1].all()
        assert (position[after, 1, 2] > 0.5).all()
        # The others landed and disarmed (the bridge's hold and land).
        assert not armed[-1, 0] and not armed[-1, 2]
        assert (position[-1, [0, 2], 2] < 0.05).all()


def test_truth_log_options_are_checked(capsys, tmp_path):
    argv = ["--vehicles", "2", "--log", str(tmp_path / "t.npz"), "--duration", "0.1"]
    assert sitl_main(argv + ["--log-rate", "300"]) == 2
    assert "truth log rate must divide the physics rate 500 Hz, got 300 Hz" in capsys.readouterr().err
    assert sitl_main(argv + ["--processes", "2"]) == 2
    assert "--log needs one process" in capsys.readouterr().err
    assert not (tmp_path / "t.npz").exists()
