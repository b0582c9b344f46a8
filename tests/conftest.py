import shutil
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture
def run_dcdc():
    """Run the installed `dcdc` console command; returns CompletedProcess.
    The script next to the running interpreter comes first (a venv's), then PATH."""
    beside = Path(sys.executable).parent / "dcdc"
    exe = str(beside) if beside.exists() else shutil.which("dcdc")
    assert exe, "the dcdc console script is not installed (run scripts/setup.sh)"

    def run(*args, check_rc=None, timeout=120):
        result = subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout,
                                stdin=subprocess.DEVNULL)
        if check_rc is not None:
            assert result.returncode == check_rc, (result.returncode, result.stdout, result.stderr)
        return result

    return run


@pytest.fixture
def write_scenario(tmp_path):
    """Write the paper scenario with text edits applied; returns the path."""
    from importlib import resources

    text = (resources.files("dcdc.scenarios") / "paper.toml").read_text()

    def write(*edits, name="edited.toml"):
        out = text
        for old, new in edits:
            assert old in out, f"edit target not in paper.toml: {old!r}"
            out = out.replace(old, new, 1)
        path = tmp_path / name
        path.write_text(out)
        return path

    return write
