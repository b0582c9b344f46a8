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


@pytest.fixture
def sitl():
    """Start loopback harnesses (dcdc_sitl.Harness in a thread) on free ports;
    `sitl(vehicles=3, ...)` returns (RunningHarness, base_port). Stopped at
    the end of the test. Uses the protocol test double unless bank= is given."""
    from fake_bank import FakeBank
    from mavharness import RunningHarness, free_ports

    from dcdc_sitl import HarnessOptions

    running = []

    def start(bank=None, **options):
        n = options.get("vehicles", 1)
        count = -(-n // options.get("per_link", 250)) if options.get("shared_port") else n
        port = options.pop("port", None) or free_ports(count)
        options.setdefault("settle_s", 0.0)  # estimators settled, unless a test says otherwise
        h = RunningHarness(HarnessOptions(port=port, **options), bank=bank or FakeBank(n))
        running.append(h)
        return h, port

    yield start
    from mavharness import close_all

    close_all()
    for h in running:
        h.stop()


@pytest.fixture
def short_plan(tmp_path_factory):
    """A short plan (paper team, 8 s lap of an 8 m x 6 m ellipse at z = 3 m)."""
    return make_short_plan(tmp_path_factory.mktemp("plan"))


@pytest.fixture
def tiny_plan(tmp_path_factory):
    """A 3 s plan (a 4 m x 3 m ellipse at z = 2 m), for flights that test the protocol."""
    return make_short_plan(tmp_path_factory.mktemp("plan"), period=3.0, a=2.0, b=1.5, z=2.0)


def make_short_plan(folder, period=8.0, a=4.0, b=3.0, z=3.0):
    from importlib import resources

    import dcdc

    text = (resources.files("dcdc.scenarios") / "paper.toml").read_text()
    for old, new in (("period = 60.0", f"period = {period}"), ("tf = 60.0", f"tf = {period}"),
                     ("a = 100.0", f"a = {a}"), ("b = 80.0", f"b = {b}"),
                     ("center = [0.0, 0.0, 10.0]", f"center = [0.0, 0.0, {z}]")):
        assert old in text, old
        text = text.replace(old, new, 1)
    path = folder / "short.toml"
    path.write_text(text)
    plan = dcdc.fit_plan(dcdc.load_scenario(path))
    out = folder / "short.npz"
    plan.save(out)
    return out
