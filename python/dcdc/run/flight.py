"""The MAVLink flight of a mission or plan file (``dcdc fly``, and the fly
stage of ``dcdc run``): ``dcdc-sitl`` (N simulated PX4-like vehicles on loopback UDP)
and ``dcdc-mavlink`` (the bridge) run as their own processes and exchange
MAVLink 2 datagrams; this module starts them, relays the bridge's lines and
stops the harness, whatever happens."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path as FilePath
from typing import Any, Callable

from ..mission import load_plan_or_mission

Echo = Callable[[str], Any]


class FlightError(RuntimeError):
    """The harness or the bridge could not be started or did not finish."""


def console_script(name: str) -> str:
    """The path of an installed console script: beside the running
    interpreter first (a venv), then on PATH."""
    beside = FilePath(sys.executable).parent / name
    if beside.exists():
        return str(beside)
    found = shutil.which(name)
    if not found:
        raise FlightError(f"the '{name}' command is not installed (run scripts/setup.sh)")
    return found


def free_port_block(count: int, start: int = 14540, host: str = "127.0.0.1") -> int:
    """The first port p >= start with p .. p + count - 1 free for UDP."""
    for base in range(start, 60000 - count, max(count, 10)):
        sockets = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise FlightError(f"no block of {count} free UDP ports found from {start}")


def fly(plan_path: str | FilePath, log_path: str | FilePath, summary_path: str | FilePath,
        rate_hz: float = 50.0, physics_hz: float = 500.0, echo: Echo | None = print,
        timeout_s: float | None = None, extra_bridge_args: list[str] | None = None,
        speed: float | None = None, extra_sitl_args: list[str] | None = None) -> dict[str, Any]:
    """Fly a mission (or a plan) through MAVLink: start ``dcdc-sitl`` with
    one vehicle per agent spawned at the mission's homes (a plan's: on the
    ground under the formation's start), run ``dcdc-mavlink`` against it
    (the whole mission: arm, take-off, transits, the plan with
    position/velocity/acceleration feed-forward, landing, disarm; watched,
    with the certified stop on a breach), and return the bridge's summary
    (also written to `summary_path`; the log to `log_path`). The bridge's
    live status lines go to `echo`; `extra_sitl_args` go to the harness
    (faults: ``--silence``, ``--fail-rotor``, ``--log``...).

    `speed`: the harness runs K simulated seconds per wall second; None
    (the default) runs harness and bridge in lockstep, as fast as they go,
    with a result that does not depend on the machine's load."""
    loaded = load_plan_or_mission(plan_path)
    is_mission = hasattr(loaded, "legs")
    mission = loaded if is_mission else None
    plan = loaded.plan if is_mission else loaded
    sitl_cmd, bridge_cmd = _commands(plan_path, len(plan.agent_ids), rate_hz, physics_hz, log_path,
                                     summary_path, speed, "--mission" if is_mission else "--plan")
    bridge_cmd += extra_bridge_args or []
    sitl_cmd += extra_sitl_args or []
    # The flight's wall time grows with the team: about real time in
    # lockstep at 1,000 vehicles here (bench/RESULTS.md), so a second per
    # vehicle on top of the mission's own time leaves room for a busy machine.
    flown_s = mission.duration_s if is_mission else (plan.tf - plan.t0) + 60.0
    limit = timeout_s or flown_s + 300.0 + 1.0 * len(plan.agent_ids)
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    sitl_log_path = FilePath(log_path).with_name("sitl.log")
    with open(sitl_log_path, "w", encoding="utf-8") as sitl_log:
        # The harness's output goes to a file, never to an unread pipe.
        sitl = subprocess.Popen(sitl_cmd, stdin=subprocess.DEVNULL, stdout=sitl_log,
                                stderr=subprocess.STDOUT, text=True, env=env)
    try:
        ready = _wait_until_ready(sitl, sitl_log_path)
        if echo:
            echo(f"  harness: {ready.strip().splitlines()[0]}")
        code = _run_bridge(bridge_cmd, env, echo, limit)
    finally:
        _stop(sitl)
    if not FilePath(summary_path).exists():
        raise FlightError(f"dcdc-mavlink exited with status {code} without a summary")
    summary = json.loads(FilePath(summary_path).read_text())
    summary["exit_status"] = code
    return summary


def _commands(plan_path, n: int, rate_hz: float, physics_hz: float, log_path, summary_path,
              speed: float | None, what: str = "--plan") -> tuple[list[str], list[str]]:
    """The harness's and the bridge's command lines for `n` vehicles on a
    free block of loopback ports (one port per vehicle up to 64, then one
    per 250 vehicles, shared)."""
    shared = n > 64
    links = -(-n // 250) if shared else n
    port = free_port_block(links)
    sitl_cmd = [console_script("dcdc-sitl"), "--vehicles", str(n), "--udp", f"127.0.0.1:{port}",
                "--spawn", str(plan_path), "--profile", str(plan_path), "--rate", f"{physics_hz:g}"]
    bridge_cmd = [console_script("dcdc-mavlink"), "--udp", f"127.0.0.1:{port}", what, str(plan_path),
                  "--rate", f"{rate_hz:g}", "--log", str(log_path), "--summary", str(summary_path)]
    if shared:
        sitl_cmd.append("--shared-port")
        bridge_cmd.append("--shared-port")
    if speed is None:
        sitl_cmd.append("--lockstep")
        bridge_cmd.append("--lockstep")
    else:
        sitl_cmd += ["--speed", f"{speed:g}"]
    return sitl_cmd, bridge_cmd


def _wait_until_ready(sitl: subprocess.Popen, sitl_log_path: FilePath) -> str:
    """The harness's log once it says ``ready:``, at most 60 s from now."""
    deadline = time.monotonic() + 60.0
    ready = ""
    while "ready:" not in ready:
        if sitl.poll() is not None:
            raise FlightError(f"dcdc-sitl exited at start (status {sitl.returncode}): "
                              f"{sitl_log_path.read_text().strip()}")
        if time.monotonic() > deadline:
            raise FlightError(f"dcdc-sitl was not ready after 60 s (see {sitl_log_path})")
        time.sleep(0.05)
        ready = sitl_log_path.read_text()
    return ready


def _run_bridge(bridge_cmd: list[str], env: dict[str, str], echo: Echo | None, limit: float) -> int:
    """Run the bridge to its end, its lines to `echo`; its exit status. Past
    `limit` seconds it is killed (FlightError)."""
    bridge = subprocess.Popen(bridge_cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, env=env)
    start = time.monotonic()
    assert bridge.stdout is not None
    for line in bridge.stdout:
        if echo:
            echo(f"  {line.rstrip()}")
        if time.monotonic() - start > limit:
            bridge.kill()
            raise FlightError(f"the flight took longer than {limit:.0f} s; stopped")
    return bridge.wait(timeout=30)


def _stop(sitl: subprocess.Popen) -> None:
    """Stop the harness if it still runs: Ctrl-C, then kill after 10 s."""
    if sitl.poll() is None:
        sitl.send_signal(signal.SIGINT)
        try:
            sitl.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sitl.kill()
