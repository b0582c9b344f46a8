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
    pytest.importorskip("mavsdk", reason="MAVSDK-Python is not installed (pip install mavsdk)")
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
