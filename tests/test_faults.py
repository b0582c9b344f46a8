"""Injected faults at instants hypothesis draws (issue 24, item 6): a
silenced link, a loss burst, a failed rotor, a push beyond delta, an
operator stop. In each the team stops on
its paths and lands, and the least true distance between any two vehicles,
the failed one included (dcdc-sitl's truth log, not the telemetry), stays
above 2 epsilon. Lockstep with real physics (VehicleBank): the same flight
whatever the machine's load; derandomized, so CI draws the same instants
(hypothesis draws where in the watched mission each fault happens)."""

from __future__ import annotations

import bisect
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dcdc
from dcdc.mission.homes import grid
from dcdc_sitl import HarnessOptions
from mavharness import RunningHarness, free_ports, fly

N = 4
FAILED = 2  # vehicle index of the failing vehicle (agent 3)


def _inject(bridge, harness, kind: str, fraction: float) -> None:
    """Once the watched mission (from the end of the take-off to the
    landing) is `fraction` through, the fault happens in the harness (or the
    operator asks for a stop): checked on the bridge's own ticks, so in
    lockstep the instant is the same however busy the machine is."""
    watched = bridge._assure
    done = []

    def assure(now, newly_lost):
        tau = bridge.progress.at(now)[0]
        if not done and tau >= bridge.t_takeoff_end + fraction * (bridge.t_landing -
                                                                bridge.t_takeoff_end):
            done.append(now)
            at = harness.now()
            if kind == "operator":
                bridge.request_abort("operator stop")
            elif kind == "silence":  # (due at once: at the harness's next logic step)
                bisect.insort(harness._link_events, (at, FAILED, True))
            elif kind == "burst":  # all its traffic dropped for 2 s, then back
                bisect.insort(harness._link_events, (at, FAILED, True))
                bisect.insort(harness._link_events, (at + 2.0, FAILED, False))
            elif kind == "push":  # what it tracks moved 2 m for 1 s (HarnessOptions.pushes)
                harness._pushes.append((FAILED, np.array([2.0, -1.0, 0.5]), at))
            else:
                harness._rotor_failures.append((FAILED, 1, 0.0))
        watched(now, newly_lost)

    bridge._assure = assure


def _fly_with(plan_path, tmp_path, kind: str, fraction: float):
    plan = dcdc.load_plan(plan_path)
    centre = plan.positions([plan.t0])[0][:N, :2].mean(axis=0)
    homes = grid(N, 3.0, centre).positions_enu
    truth = tmp_path / f"truth-{kind}-{fraction:.4f}.npz"
    port = free_ports(N)
    running = RunningHarness(HarnessOptions(vehicles=N, port=port, lockstep=True, speed=math.inf,
                                            settle_s=2.0, spawns=homes, truth_log=str(truth)),
                             bank=dcdc.VehicleBank(N))
    try:
        bridge, summary = fly(plan_path, port, N,
                              before=lambda b: _inject(b, running.harness, kind, fraction))
    finally:
        running.stop()  # the truth log is written
    return bridge, summary, truth


@pytest.mark.parametrize("kind", ["silence", "burst", "rotor", "push", "operator"])
@settings(max_examples=2, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(min_value=0.02, max_value=0.98))
def test_every_fault_stops_the_team_on_its_paths_and_lands_it_apart(short_plan, tmp_path, kind,
                                                                    fraction):
    bridge, summary, truth = _fly_with(short_plan, tmp_path, kind, fraction)
    at = (kind, fraction)
    c = summary["assurance"]["contingency"]
    assert c is not None, (at, summary["error"])
    expected = {"silence": "link", "burst": "link", "rotor": "tracking", "push": "tracking",
                "operator": "operator"}[kind]
    assert c["kind"] == expected, (at, summary["assurance"]["breaches"])
    if kind != "operator":
        assert c["agent"] == FAILED + 1
    assert c["reaction_latency_s"] is not None and c["reaction_latency_s"] <= 0.021
    # The others' setpoints from the stop on are the mission's own, at mission
    # times between where the stop began and where the descent began.
    mission = bridge.mission
    t = np.array(bridge.log_t)
    after = t >= bridge.contingency["started_s"]
    desired = np.array(bridge.log_desired)[after]
    lo = bridge.contingency["tau_start_s"]
    hi = bridge.contingency.get("descend_from_tau_s", bridge.contingency["tau_end_s"])
    path = mission.positions(np.linspace(lo, hi, 600))[:, :N]
    others = [i for i in range(N) if i != FAILED or kind == "operator"]
    off = np.min(np.max(np.abs(desired[:, None, others] - path[None, :, others]), axis=-1), axis=1)
    assert off.max() < 0.05, (at, off.max())
    # The truth: every vehicle that could land did, and no two vehicles, the
    # failed one included, ever came within 2 epsilon.
    with np.load(truth) as log:
        p, armed = log["position"], log["armed"]
    assert not armed[-1, others].any(), at
    air = (p[:, :, 2] > 0.2).any(axis=1)
    d = np.max(np.abs(p[air, :, None, :] - p[air, None, :, :]), axis=-1)
    d[:, np.arange(N), np.arange(N)] = np.inf
    assert d.min() > 2 * summary["epsilon_m"], (at, float(d.min()))
