"""Clients nobody here wrote, against the harness: MAVSDK-Python (4.x native
binding) and MAVProxy. Skipped, with the reason, when they are not installed
(scripts/setup.sh installs them with DCDC_SETUP_TESTS=1)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import dcdc

HERE = Path(__file__).parent


def test_mavsdk_connects_arms_flies_offboard_and_lands(sitl):
    pytest.importorskip("mavsdk.asyncio",
                        reason="MAVSDK-Python 4.x is not installed (pip install 'mavsdk>=4,<5')")
    _, port = sitl(vehicles=1, bank=dcdc.VehicleBank(1))
    run = subprocess.run([sys.executable, str(HERE / "mavsdk_client.py"), str(port)],
                         capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert run.stdout.strip(), run.stderr[-2000:]
    seen = json.loads(run.stdout.strip().splitlines()[-1])
    assert seen["connected"] and seen["system_id"] == 1
    assert seen["healthy"], seen
    assert seen["home"][:2] == pytest.approx([47.397742, 8.545594], abs=1e-7)
    assert seen["armed"] and seen["converged"] and seen["disarmed"], seen
    assert run.returncode == 0


def test_mavproxy_arms_a_signed_vehicle(sitl, tmp_path):
    import os
    import threading
    import time

    beside = Path(sys.executable).parent / "mavproxy.py"
    exe = str(beside) if beside.exists() else shutil.which("mavproxy.py")
    if not exe:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy)")
    from dcdc.mavlink.wire import key_from_passphrase
    from fake_bank import FakeBank

    running, port = sitl(vehicles=1, bank=FakeBank(1), signing_key=key_from_passphrase("swarm"))
    proc = subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{port}", "--nowait",
                             "--cmd", "signing key swarm"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, stdin=subprocess.PIPE, text=True, cwd=tmp_path,
                            env=dict(os.environ, MAVLINK20="1"))
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and not any("online system 1" in x for x in lines):
            time.sleep(0.1)
        proc.stdin.write("arm throttle\n")
        proc.stdin.flush()
        while time.monotonic() < end and not running.harness.vehicles[0].armed:
            time.sleep(0.1)
        assert running.harness.vehicles[0].armed, "".join(lines)
        decode = running.harness.report()["decode"]
        assert decode.get("rejected_unsigned", 0) == 0 and decode.get("rejected_bad_signature", 0) == 0
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        reader.join(2)
        proc.stdout.close()
        proc.stdin.close()
