"""The paper scenario flown end to end over MAVLink with 20% of the
datagrams lost in each direction: every vehicle within delta of its desired
position (per axis, telemetry, after the plan's first 5 s) and no two closer
than 2 epsilon (Chebyshev, actual positions). The harness runs as its own
process (dcdc-sitl), as it would beside a real ground station, in lockstep
with the bridge: the same flight however busy the machine is."""

import json
import signal
import subprocess

import dcdc
from dcdc.mavlink.bridge import Bridge, BridgeOptions
from dcdc.mavlink.link import UdpLinks
from mavharness import free_ports, script


def test_paper_plan_over_lossy_mavlink(tmp_path):
    scenario = dcdc.load_scenario("paper")
    plan = dcdc.fit_plan(scenario)
    plan.save(tmp_path / "paper.npz")
    n = len(plan.agent_ids)
    port = free_ports(n)
    sitl = subprocess.Popen([script("dcdc-sitl"), "--vehicles", str(n), "--udp", f"127.0.0.1:{port}",
                             "--spawn", str(tmp_path / "paper.npz"), "--profile", str(tmp_path / "paper.npz"),
                             "--loss", "0.2", "--seed", "7",
                             "--stats", "--lockstep"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    try:
        # The scenario's own vehicle (paper: Table I), as `dcdc run` flies it.
        assert sitl.stdout.readline().startswith("ready: 16 vehicles (px4, paper profile)")
        link = UdpLinks("127.0.0.1", port, n)
        link.open()
        try:
            bridge = Bridge(link, plan, BridgeOptions(climb_speed_ms=6.0, lead_accel_ms2=3.0,
                                                      hold_s=0.5, live_period_s=0.0, lockstep=True),
                            log=lambda text: None)
            summary = bridge.fly()
        finally:
            link.close()
    finally:
        sitl.send_signal(signal.SIGINT)
        _, err = sitl.communicate(timeout=30)
    report = json.loads([x for x in err.splitlines() if x.startswith("{")][-1])
    assert report["dropped_in"] > 0 and report["dropped_out"] > 0
    assert summary["error"] is None and summary["lost"] == [], summary
    assert summary["max_tracking_error_m"] <= scenario.delta_m, summary
    assert summary["min_distance_m"] > 2 * scenario.epsilon_m, summary
    assert summary["ok"]
