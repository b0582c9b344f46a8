"""Helpers for the MAVLink tests: a harness in a background thread on free
loopback ports, and a pymavlink ground station listening on them."""

import os
import socket
import threading
import time

os.environ["MAVLINK20"] = "1"  # before pymavlink.mavutil is imported anywhere

from pymavlink import mavutil  # noqa: E402

from dcdc_sitl import Harness, HarnessOptions  # noqa: E402


_NEXT = 0


def free_ports(count: int) -> int:
    """A base port with `count` free consecutive UDP ports on loopback,
    below the kernel's ephemeral range (32768-60999 here), so no socket bound
    to port 0 (a harness's vehicles, a client) can take one later; each
    pytest-xdist worker searches its own stretch of 20000-32000."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    k = int(worker[2:]) if worker[2:].isdigit() else 0
    lo = 20000 + (k % 4) * 3000
    global _NEXT
    start = lo + (os.getpid() * 37 + _NEXT) % 2000
    _NEXT += 97  # each call elsewhere: no stale datagram of a finished test arrives
    for attempt in range(200):
        base = lo + (start - lo + attempt * max(count, 16)) % (3000 - count)
        socks = []
        try:
            for j in range(count):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", base + j))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free port range")


class RunningHarness:
    def __init__(self, options: HarnessOptions, bank=None):
        self.harness = Harness(options, bank=bank, log=lambda text: None)
        self.harness.start()
        self.thread = threading.Thread(target=self.harness.run, daemon=True)
        self.thread.start()

    def stop(self):
        self.harness.stop()
        self.thread.join(5)
        self.harness.close()


OPEN = []  # connections the sitl fixture closes at the end of a test


def gcs(port: int, **kwargs):
    """A pymavlink ground station listening on 127.0.0.1:port (as MAVSDK's udpin)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190, **kwargs)
    OPEN.append(conn)
    return conn


def close_all():
    while OPEN:
        OPEN.pop().close()


def wait_msg(conn, mtype, timeout=3.0, cond=None):
    """The first message of mtype (satisfying cond) from the backlog that
    command() kept, or from the link within timeout s."""
    backlog = getattr(conn, "backlog", [])
    for k, msg in enumerate(backlog):
        if msg.get_type() == mtype and (cond is None or cond(msg)):
            del backlog[:k + 1]
            return msg
    backlog.clear()
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(type=mtype, blocking=True, timeout=max(0.01, end - time.monotonic()))
        if msg is not None and (cond is None or cond(msg)):
            return msg
    return None


def command(conn, sysid, cmd, *params, timeout=2.0):
    """Send COMMAND_LONG, return its COMMAND_ACK (None without); messages
    received meanwhile stay in conn.backlog for wait_msg."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
    conn.backlog = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=max(0.01, end - time.monotonic()))
        if msg is None:
            continue
        if msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
            return msg
        conn.backlog.append(msg)
    return None


def fresh(conn, mtype, timeout=3.0, cond=None):
    """The next message of mtype received after everything already queued."""
    while conn.recv_match(blocking=False) is not None:
        pass
    conn.backlog = []
    return wait_msg(conn, mtype, timeout, cond)


def script(name: str) -> str:
    """An installed console script: the one beside the running interpreter (a
    venv's) first, then PATH."""
    import shutil
    import sys
    from pathlib import Path

    beside = Path(sys.executable).parent / name
    found = str(beside) if beside.exists() else shutil.which(name)
    assert found, f"the {name} console script is not installed (run scripts/setup.sh)"
    return found


# The mission's code, imported once before any harness starts: a first import
# during a flight (seconds) would be time the harness spends re-sending its
# heartbeats before the bridge answers, and a lossy lockstep flight would then
# depend on which test in the process flew first (bridge._load_the_mission_code).
from dcdc.mavlink.bridge import _load_the_mission_code  # noqa: E402

_load_the_mission_code()

#: Bridge options that keep test flights short.
FAST = dict(climb_speed_ms=4.0, hold_s=0.5, live_period_s=0.0, connect_timeout_s=5.0)


def fly(plan_path, port, n, log=None, before=None, **options):
    """Fly the plan's first n agents with the bridge on loopback ports from
    `port` (in lockstep unless told), FAST options overridden by `options`;
    `log` gets the bridge's lines, `before(bridge)` runs before the flight.
    Returns (bridge, summary); the bridge's link is `bridge.link`."""
    from dcdc.mavlink.bridge import Bridge, BridgeOptions
    from dcdc.mavlink.link import UdpLinks
    from dcdc.mission import load_plan_or_mission

    options.setdefault("lockstep", True)
    plan = load_plan_or_mission(plan_path)
    link = UdpLinks("127.0.0.1", port, n, shared_port=options.pop("shared_port", False),
                    signing_key=options.pop("signing_key", None))
    link.open()
    try:
        bridge = Bridge(link, plan, BridgeOptions(**{**FAST, **options}), vehicles=n,
                        log=log or (lambda text: None))
        if before is not None:
            before(bridge)
        summary = bridge.fly()
    finally:
        link.close()
    return bridge, summary
