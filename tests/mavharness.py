"""Helpers for the MAVLink tests: a harness in a background thread on free
loopback ports, and a pymavlink ground station listening on them."""

import os
import socket
import threading
import time

os.environ["MAVLINK20"] = "1"  # before pymavlink.mavutil is imported anywhere

from pymavlink import mavutil  # noqa: E402

from dcdc_sitl import Harness, HarnessOptions  # noqa: E402


def free_ports(count: int) -> int:
    """A base port with `count` free consecutive UDP ports on loopback."""
    for attempt in range(200):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + count > 65000:
            continue
        socks = []
        try:
            for k in range(count):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", base + k))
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


def gcs(port: int, **kwargs):
    """A pymavlink ground station listening on 127.0.0.1:port (as MAVSDK's udpin)."""
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190, **kwargs)


def wait_msg(conn, mtype, timeout=3.0, cond=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(type=mtype, blocking=True, timeout=max(0.01, end - time.monotonic()))
        if msg is not None and (cond is None or cond(msg)):
            return msg
    return None


def command(conn, sysid, cmd, *params, timeout=2.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
    return wait_msg(conn, "COMMAND_ACK", timeout, cond=lambda m: m.command == cmd)
