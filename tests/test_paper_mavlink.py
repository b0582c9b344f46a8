"""The paper scenario flown end to end over MAVLink with 20% of the
datagrams lost in each direction: every vehicle within delta of its desired
position (per axis, telemetry, after the plan's first 5 s) and no two closer
than 2 epsilon (Chebyshev, actual positions)."""

import dcdc
from dcdc.mavlink.bridge import Bridge, BridgeOptions
from dcdc.mavlink.link import UdpLinks
from dcdc_sitl.cli import load_spawns


def test_paper_plan_over_lossy_mavlink(sitl, tmp_path):
    scenario = dcdc.load_scenario("paper")
    plan = dcdc.fit_plan(scenario)
    plan.save(tmp_path / "paper.npz")
    n = len(plan.agent_ids)
    running, port = sitl(vehicles=n, spawns=load_spawns(str(tmp_path / "paper.npz"), 0.0),
                         bank=dcdc.VehicleBank(n), loss=0.2, seed=7)
    for v in running.harness.vehicles:  # land at 2 m/s to keep the test short
        v.params["MPC_LAND_SPEED"] = 2.0
    link = UdpLinks("127.0.0.1", port, n)
    link.open()
    try:
        bridge = Bridge(link, plan, BridgeOptions(climb_speed_ms=6.0, lead_accel_ms2=3.0,
                                                  hold_s=0.5, live_period_s=0.0),
                        log=lambda text: None)
        summary = bridge.fly()
    finally:
        link.close()
    report = running.harness.report()
    assert report["dropped_in"] > 0 and report["dropped_out"] > 0
    assert summary["error"] is None and summary["lost"] == [], summary
    assert summary["max_tracking_error_m"] <= scenario.delta_m, summary
    assert summary["min_distance_m"] > 2 * scenario.epsilon_m, summary
    assert summary["ok"]
    assert not any(v.armed for v in running.harness.vehicles)
