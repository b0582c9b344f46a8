"""The bridge flying short plans against the harness over loopback UDP: the
real vehicle bank (dcdc.VehicleBank) unless a test says otherwise. Flights
run in lockstep (dcdc_sitl.clock): as fast as the two ends go, with a result
that does not depend on the machine's load."""

import json
import math
import signal
import subprocess
import time

import numpy as np
import pytest

import dcdc
from dcdc.mavlink.tracking import quintic as _quintic
from dcdc_sitl.cli import load_spawns
from fake_bank import FakeBank
from mavharness import fly, free_ports, script

def team(sitl, plan_path, n, **options):
    """A harness of n vehicles under the plan's start, in lockstep unless told."""
    options.setdefault("lockstep", True)
    options.setdefault("speed", math.inf if options["lockstep"] else 1.0)
    options.setdefault("settle_s", 2.0)  # the estimators settle fast here (real: 8 s PX4, 30 s ArduPilot)
    return sitl(vehicles=n, spawns=load_spawns(str(plan_path), 0.0)[:n], **options)


def test_quintic_meets_its_ends():
    p0, v0, a0 = np.array([[0.0, 1, 2]]), np.zeros((1, 3)), np.zeros((1, 3))
    p1, v1, a1 = np.array([[5.0, -1, 2]]), np.array([[2.0, 0, 0]]), np.array([[0.0, 1, 0]])
    f = _quintic(p0, v0, a0, p1, v1, a1, 3.0)
    for got, want in zip(f(0.0), (p0, v0, a0)):
        np.testing.assert_allclose(got, want, atol=1e-12)
    for got, want in zip(f(3.0), (p1, v1, a1)):
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_heartbeat_timeout_names_the_missing_vehicles(sitl, short_plan):
    running, port = team(sitl, short_plan, 2)
    _, summary = fly(short_plan, port, 3, connect_timeout_s=1.5)
    assert summary["error"].startswith("no heartbeat within 1.5 s from 1 of 3 vehicles: agent 3 "
                                       f"(system id 3 on 127.0.0.1:{port + 2})")
    assert not summary["ok"]


@pytest.mark.parametrize("shared_origin", [False, True])
def test_flight_px4_real_physics(sitl, short_plan, tmp_path, shared_origin):
    n = 6
    running, port = team(sitl, short_plan, n, bank=dcdc.VehicleBank(n), shared_origin=shared_origin)
    bridge, summary = fly(short_plan, port, n)
    assert summary["error"] is None and summary["lost"] == []
    assert summary["ok"], summary
    assert summary["max_tracking_error_m"] <= 0.5
    assert summary["min_distance_m"] > 0.6
    assert summary["setpoints_sent"] > n * 50 * 8
    h = running.harness
    assert not any(v.armed for v in h.vehicles)
    assert np.all(h.state["position"][:, 2] < 0.05)  # landed
    bridge.save_log(tmp_path / "flight.npz")
    with np.load(tmp_path / "flight.npz") as log:
        assert log["actual_enu"].shape == log["desired_enu"].shape == (len(log["t"]), n, 3)
        assert log["agent_ids"].tolist() == list(range(1, n + 1))
        plan_rows = log["phase"] == list(log["phases"]).index("plan")
        err = np.abs(log["actual_enu"][plan_rows] - log["desired_enu"][plan_rows])
        assert np.nanmax(err) < 1.0  # sample-and-hold of 30 Hz telemetry against 50 Hz desired
    # One tracking error: the report measures the log as the summary did.
    from dcdc.report import Flight

    report_flight = Flight(tmp_path / "flight.npz", dcdc.load_plan(short_plan))
    assert report_flight.max_sample_error == pytest.approx(summary["max_tracking_error_m"], abs=1e-4)


def test_flight_ardupilot_guided(sitl, tiny_plan):
    n = 3
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n), autopilot="ardupilot")
    bridge, summary = fly(tiny_plan, port, n)
    assert summary["autopilots"] == ["ardupilot"]
    assert summary["ok"], summary
    assert not any(v.armed for v in running.harness.vehicles)


def test_lost_vehicle_stops_and_lands_the_rest(sitl, short_plan):
    n = 3
    running, port = team(sitl, short_plan, n, bank=FakeBank(n), silence={1: 12.0})
    bridge, summary = fly(short_plan, port, n)
    assert summary["lost"] == [2]
    contingency = summary["assurance"]["contingency"]
    assert (contingency["kind"], contingency["agent"]) == ("link", 2)
    assert summary["interrupted"] is None and summary["error"] is None
    assert not summary["ok"]
    h = running.harness
    assert not h.vehicles[0].armed and not h.vehicles[2].armed


def test_command_retries_under_loss(sitl, tiny_plan):
    n = 3
    # 40% loss each way: a command and its ACK both arrive with probability 0.36, so
    # all 11 attempts fail with probability 0.64^11 = 0.7% per vehicle and command,
    # and five 1 Hz heartbeats can all be lost (wait 15 s for them). In lockstep the
    # flight is the same every run: seeds 3 and 5 lose every ACK of one command
    # (as a real link may); seed 4 needs 21 retries and completes.
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n), loss=0.4, seed=4)
    bridge, summary = fly(tiny_plan, port, n, hold_s=0.0, connect_timeout_s=15.0)
    assert summary["command_retries"] > 0, (summary["error"], summary["interrupted"], summary["lost"])
    assert summary["lost"] == []
    assert summary["error"] is None


def test_lossy_lockstep_flight_is_reproducible(sitl, tiny_plan):
    """The same seed, the same lossy lockstep flight: each link draws its
    faults from its own generators, in the order its datagrams arrive."""
    n = 3
    summaries = []
    for _ in range(2):
        running, port = team(sitl, tiny_plan, n, bank=FakeBank(n), loss=0.2, seed=11)
        _, summary = fly(tiny_plan, port, n, hold_s=0.0, connect_timeout_s=15.0)
        summaries.append(summary)
        report = running.harness.report()
        summary["dropped"] = (report["dropped_in"], report["dropped_out"])
    for key in ("command_retries", "setpoints_sent", "telemetry_samples", "max_tracking_error_m",
                "dropped"):
        assert summaries[0][key] == summaries[1][key], key
    assert summaries[0]["dropped"][0] > 0 and summaries[0]["ok"]


def test_signed_flight(sitl, tiny_plan):
    from dcdc.mavlink.wire import key_from_passphrase

    key = key_from_passphrase("team")
    n = 2
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n), signing_key=key)
    bridge, summary = fly(tiny_plan, port, n, signing_key=key)
    assert summary["ok"], summary
    assert running.harness.report()["decode"].get("rejected_unsigned", 0) == 0


def _read_until(stream, text: str, timeout_s: float) -> str:
    """Lines of a child's pipe up to the first containing `text` (the live
    view's phase), within timeout_s of wall time."""
    import select

    lines, end = [], time.monotonic() + timeout_s
    while time.monotonic() < end:
        ready, _, _ = select.select([stream], [], [], 0.5)
        if ready:
            line = stream.readline()
            if not line:
                break
            lines.append(line)
            if text in line:
                return "".join(lines)
    raise AssertionError(f"no {text!r} line within {timeout_s} s: {''.join(lines)[-2000:]}")


def _spawn(args, **kw):
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, **kw)


class _Sitl:
    """dcdc-sitl as a process under the tiny plan's start, flying the plan's
    own vehicle profile (paper: the 3 s lap needs 9 m/s^2 that only Table I
    under SE(3) tracks within delta), stopped on exit."""

    def __init__(self, plan, n, *flags):
        self.port = free_ports(n)
        self.proc = _spawn([script("dcdc-sitl"), "--vehicles", str(n), "--udp",
                            f"127.0.0.1:{self.port}", "--spawn", str(plan), "--profile", str(plan),
                            "--shared-port", *flags])
        self.ready = self.proc.stdout.readline()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.send_signal(signal.SIGINT)
        self.proc.communicate(timeout=10)
        assert self.proc.returncode == 0


def _bridge_args(port, plan, n, *flags):
    return [script("dcdc-mavlink"), "--udp", f"127.0.0.1:{port}", "--plan", str(plan), "--vehicles",
            str(n), "--shared-port", "--json", "--climb-speed", "4", "--hold", "0.5", *flags]


def test_command_line_flight_on_the_wall_clock(tiny_plan, tmp_path):
    """dcdc-sitl and dcdc-mavlink as processes on the wall clock (--speed 1,
    the default): the checks that are about real time, with generous margins."""
    n = 4
    with _Sitl(tiny_plan, n, "--settle", "1") as sitl:
        assert sitl.ready.startswith("ready: 4 vehicles (px4, paper profile), system ids 1..4, sending to shared "
                                     f"port 127.0.0.1:{sitl.port}"), sitl.ready
        assert "clock 1x wall" in sitl.ready
        log = tmp_path / "flight.npz"
        # (a link silent for 2 s is lost: on the wall clock a busy machine can
        # stall either process for longer than the default 0.5 s)
        run = subprocess.run(_bridge_args(sitl.port, tiny_plan, n, "--log", str(log), "--quiet",
                                          "--link-timeout", "2"),
                             capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert run.returncode == 0, (run.stdout, run.stderr)
    summary = json.loads(run.stdout)
    for key in ("vehicles", "lost", "max_tracking_error_m", "min_distance_m", "setpoints_sent",
                "seconds", "wall_seconds", "clock"):
        assert key in summary
    assert summary["vehicles"] == n and summary["lost"] == []
    assert log.exists()
    # 50 Hz setpoints as the vehicles see them (p50 within 20%, p99 under 100 ms),
    # and the flight as long on the wall clock as on the vehicles'.
    assert summary["clock"] == {"mode": "free", "vehicle_rate": pytest.approx(1.0, abs=0.1)}
    assert summary["wall_seconds"] == pytest.approx(summary["seconds"], rel=0.15)
    assert 16.0 <= summary["setpoint_period_ms_p50"] <= 24.0
    assert summary["setpoint_period_ms_p99"] < 100.0


def test_command_line_sigterm_holds_and_lands(tiny_plan):
    """SIGTERM in flight (lockstep): every vehicle holds then lands; exit 143."""
    n = 4
    with _Sitl(tiny_plan, n, "--lockstep", "--settle", "1") as sitl:
        assert "clock lockstep" in sitl.ready
        bridge = _spawn(_bridge_args(sitl.port, tiny_plan, n, "--lockstep"))
        seen = _read_until(bridge.stderr, " plan ", timeout_s=60)
        bridge.send_signal(signal.SIGTERM)
        out, err = bridge.communicate(timeout=60)
    err = seen + err
    assert bridge.returncode == 128 + signal.SIGTERM, err
    summary = json.loads(out)
    assert summary["interrupted"] == "SIGTERM received"
    assert "BREACH (operator)" in err and "certified stop from mission time" in err
    assert summary["assurance"]["contingency"]["kind"] == "operator"
    assert summary["lost"] == []


def test_command_line_errors(tmp_path, short_plan):
    run = subprocess.run([script("dcdc-mavlink"), "--udp", "nowhere", "--plan", str(short_plan)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "--udp 'nowhere': expected HOST:PORT" in run.stderr
    run = subprocess.run([script("dcdc-mavlink"), "--udp", "127.0.0.1:14540", "--plan",
                          str(tmp_path / "missing.npz")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "missing.npz: no such plan file" in run.stderr
    run = subprocess.run([script("dcdc-sitl"), "--vehicles", "2", "--fail-rotor", "3:1@2"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "vehicle 3 is not in 1..2" in run.stderr
    run = subprocess.run([script("dcdc-sitl"), "--loss", "1.5"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "loss must be in [0, 1)" in run.stderr


# ---------------------------------------------------------------- real autopilots' ways
def test_sixteen_vehicles_on_px4s_ports(sitl, short_plan, tmp_path):
    """PX4's start-up script: instances above 9 all send to PORT + 9. The
    bridge finds each vehicle by system id on whichever port it arrives."""
    plan = dcdc.load_plan(short_plan)
    n = len(plan.agent_ids)
    assert n == 16
    running, port = team(sitl, short_plan, n, bank=FakeBank(n))
    dests = [link.dest[1] - port for link in running.harness.links]
    assert dests == list(range(10)) + [9] * 6
    bridge, summary = fly(short_plan, port, n)
    assert summary["ok"], summary
    assert summary["vehicles"] == 16 and summary["lost"] == []


def test_strangers_on_the_ports_are_counted_and_never_flown(sitl, tiny_plan):
    """A system id not in the plan, a ground station's heartbeat, another
    component and a second sender claiming system id 2: counted, dropped."""
    import socket
    import threading

    from dcdc.mavlink.wire import Packer

    n = 3
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n))
    stop = threading.Event()

    def intruders():
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
        senders = [(Packer(77, 1), 0), (Packer(200, 190), 1), (Packer(1, 42), 0), (Packer(2, 1), 1)]
        try:
            while not stop.is_set():
                for sock, (packer, k) in zip(socks, senders):
                    hb = packer.mav.heartbeat_encode(2, 12, 1, 0, 3, 3)
                    sock.sendto(packer.pack(hb), ("127.0.0.1", port + k))
                stop.wait(0.02)
        finally:
            for sock in socks:
                sock.close()

    thread = threading.Thread(target=intruders, daemon=True)

    def start_after_connecting(bridge):
        # The real vehicle 2 must be heard first for the impostor to be the duplicate.
        original = bridge._connect

        def connect():
            original()
            thread.start()

        bridge._connect = connect

    try:
        bridge, summary = fly(tiny_plan, port, n, before=start_after_connecting)
    finally:
        stop.set()
    assert thread.ident is not None  # it ran
    traffic = bridge.link.traffic_stats()
    assert summary["ok"], summary
    for kind in ("unknown_system", "other_component", "duplicate_system"):
        assert traffic.get(kind, 0) > 10, traffic


def test_bridge_asks_for_streams_and_waits_for_prearm(sitl, tiny_plan):
    """ArduPilot as it is: nothing but HEARTBEAT until asked, arming refused
    (PreArm) until its estimator settles. The bridge asks for each stream,
    waits, says who waits and why, then flies."""
    n = 3
    lines = []
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n), autopilot="ardupilot", settle_s=20.0)
    _, summary = fly(tiny_plan, port, n, log=lines.append, live_period_s=2.0)
    assert summary["ok"], summary
    waiting = [x for x in lines if "waiting for pre-arm checks" in x]
    assert waiting and "agents 1, 2, 3 'PreArm: Need Position Estimate'" in waiting[0], lines
    assert not any(v.stats["rejected"] for v in running.harness.vehicles)


def test_prearm_timeout_names_the_vehicles_and_why(sitl, tiny_plan):
    n = 2
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n), autopilot="ardupilot", settle_s=100.0)
    _, summary = fly(tiny_plan, port, n, arm_timeout_s=5.0)
    assert summary["error"].startswith("2 of 2 vehicles not ready to arm after 5 s: agent 1 "
                                       f"(system id 1 on 127.0.0.1:{port}): 'PreArm: Need Position "
                                       "Estimate'"), summary["error"]
    assert not any(v.armed for v in running.harness.vehicles)


def test_live_view_and_summary_measure_the_same_error(sitl, short_plan):
    """One tracking error: the live view's (each vehicle's latest sample
    against the plan at that sample's time) never exceeds the summary's
    maximum of the same quantity."""
    n = 6
    lines = []
    running, port = team(sitl, short_plan, n, bank=dcdc.VehicleBank(n))
    _, summary = fly(short_plan, port, n, log=lines.append, live_period_s=0.25)
    assert summary["ok"], summary
    import re
    live = [float(m.group(1)) for x in lines for m in [re.search(r"tracking err ([0-9.]+) m", x)] if m]
    assert len(live) > 10, lines
    assert max(live) <= summary["max_tracking_error_m"] + 1e-3
    assert max(live) >= 0.3 * summary["max_tracking_error_m"]


def test_link_rehomes_a_px4_first_heard_on_its_gcs_port():
    """16 PX4 SITL instances: each also sends its GCS link to 14550, inside
    the bridge's 14540..14555. A vehicle heard there first moves to its own
    port (PX4's rule: PORT + min(i, 9)) at its first heartbeat there; a
    second address on the same port stays a duplicate."""
    import socket

    from dcdc.mavlink import px4 as ap
    from dcdc.mavlink.link import UdpLinks
    from dcdc.mavlink.wire import Packer

    port = free_ports(16)
    link = UdpLinks("127.0.0.1", port, 16)
    link.open()
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    try:
        packer = Packer(12, 1)
        hb = packer.pack(packer.mav.heartbeat_encode(2, ap.AUTOPILOT_PX4, 1, 0, 3, 3))
        socks[0].sendto(hb, ("127.0.0.1", port + 10))  # its GCS link (14550), heard first
        socks[1].sendto(hb, ("127.0.0.1", port + 9))   # its API link: PX4's rule for i > 9
        socks[2].sendto(hb, ("127.0.0.1", port + 9))   # an impostor on the same port
        got = []
        end = time.monotonic() + 2
        while len(got) < 2 and time.monotonic() < end:
            got += link.poll(0.1)
        assert link.peers[(0, 12)] == (9, ("127.0.0.1", socks[1].getsockname()[1]))
        stats = link.traffic_stats()
        assert stats["rehomed"] == 1 and stats["duplicate_system"] == 1, stats
    finally:
        for s in socks:
            s.close()
        link.close()


def test_px4_statustext_longer_than_50_characters_is_reassembled(sitl, tiny_plan):
    """dcdc-sitl sends PX4's long texts in 50-byte chunks, as PX4 does; the
    bridge keeps the whole text (the not-ready reason), not its last chunk."""
    from dcdc.mavlink.bridge import Bridge
    from dcdc.mavlink.wire import Decoder
    from dcdc.plan import load_plan

    running, port = team(sitl, tiny_plan, 1, bank=FakeBank(1))
    vehicle = running.harness.vehicles[0]
    sent = []
    vehicle.send = lambda msg: sent.append(msg)  # what the vehicle would put on the wire
    text = "Arming denied: Resolve system health failures first"  # 52 characters, PX4's own
    vehicle.status(4, text)
    vehicle.status(4, "y" * 100)  # a multiple of 50: an empty chunk ends it
    assert [len(m.text) for m in sent] == [50, len(text) - 50, 50, 50, 0]
    assert len({m.id for m in sent}) == 2 and [m.chunk_seq for m in sent] == [0, 1, 0, 1, 2]
    decoder = Decoder()
    from dcdc.mavlink.link import UdpLinks

    bridge = Bridge(UdpLinks("127.0.0.1", port, 1), load_plan(tiny_plan), vehicles=1)
    bridge._meet([(0, 1)])  # as Bridge.fly() meets them
    for msg in sent:
        for got in decoder.decode(vehicle.mav.send_bytes(msg) if hasattr(vehicle.mav, "send_bytes")
                                  else msg.pack(vehicle.mav)):
            bridge._handle((0, 1), got, 0.0)
    assert bridge.vehicles[0].texts[-2:] == [text, "y" * 100], bridge.vehicles[0].texts


def test_bridge_waits_for_px4_health_before_arming(sitl, tiny_plan):
    """A real PX4 sets SYS_STATUS' pre-arm bit in `health` only (never in
    `present`), about 5 s after boot: the bridge waits for that bit and never
    has an arming request refused (16 real PX4 SIH instances refused the
    bridge that read the unset `present` bit as 'does not report')."""
    n = 2
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n), settle_s=4.0)
    bridge, summary = fly(tiny_plan, port, n)
    assert summary["ok"], summary
    texts = [t for v in running.harness.vehicles for t in v.statustexts]
    assert not [t for t in texts if t.startswith("Arming denied")], texts


def test_min_chebyshev_is_the_first_closest_pair_of_all():
    """The minimum distance of the summary and the live view (a k-d tree,
    then one row): the value and the first (i, j) in row order of the scan
    of every pair, ties and coincident vehicles included."""
    from dcdc.mavlink.bridge import _min_chebyshev

    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(2, 50))
        points = np.round(rng.normal(size=(n, 3)) * 3, int(rng.integers(0, 3)))  # rounded: ties
        if rng.random() < 0.2:
            points[rng.integers(n)] = points[rng.integers(n)]
        pairs = [(float(np.max(np.abs(points[j] - points[i]))), (i, j))
                 for i in range(n) for j in range(i + 1, n)]
        best = min(d for d, _ in pairs)
        assert _min_chebyshev(points) == (best, next(p for d, p in pairs if d == best))
    assert _min_chebyshev(np.zeros((1, 3)))[1] is None


def test_no_disarm_is_sent_to_vehicles_that_disarmed_after_landing(sitl, tiny_plan):
    """A vehicle disarms itself once landed (PX4's COM_DISARM_LAND, ArduPilot's LAND
    mode); the bridge then disarms only those still armed. With none still armed it
    sent a disarm to every vehicle (an empty list read as 'all'): 4 real PX4 SIH
    instances logged that ARM_DISARM(0) after their own disarm."""
    n = 3
    running, port = team(sitl, tiny_plan, n, bank=FakeBank(n))
    late = []  # (system id) of every disarm that reached an already disarmed vehicle
    for vehicle in running.harness.vehicles:
        def command(msg, *args, vehicle=vehicle, original=vehicle._command):
            if msg.command == 400 and msg.param1 == 0 and not vehicle.armed:
                late.append(vehicle.index + 1)
            return original(msg, *args)
        vehicle._command = command
    bridge, summary = fly(tiny_plan, port, n)
    assert summary["ok"], summary
    assert not any(v.armed for v in running.harness.vehicles)
    assert late == []
