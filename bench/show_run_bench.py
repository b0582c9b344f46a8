"""A show-scale `dcdc run` end to end (issue 27, item 4): a generated team
on a take-off grid, every stage but the MAVLink flight, timed.

    python bench/show_run_bench.py                       # 10,000 agents, homes grid:2.5
    python bench/show_run_bench.py --agents 1000 --out /tmp/show-run

The team is dcdc.generate.layered_team_data(N, spacing_m=4, beta=(0.47,
0.53)) (written to OUT/scenario-in.toml), run as

    dcdc run OUT/scenario-in.toml -o OUT/run --no-fly --homes grid:SPACING --start reference

in a child process. Prints the run's one-screen summary, its stage times
and the mission stage's parts (summary.json), the child's peak resident
memory (getrusage of the children), and the seconds headless Chromium
takes to load report.html and run its scripts (--dump-dom), when Chromium
is installed. Record the output in bench/RESULTS.md with the machine and
the date.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=10_000)
    ap.add_argument("--spacing", type=float, default=4.0, help="the formation's grid, m")
    ap.add_argument("--homes", default="grid:2.5")
    ap.add_argument("--out", default="/tmp/dcdc-show-run")
    args = ap.parse_args()

    import dcdc.generate

    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    scenario = dcdc.generate.layered_team(args.agents, spacing_m=args.spacing, beta=(0.47, 0.53))
    source = out / "scenario-in.toml"
    source.write_text(scenario.to_toml(), encoding="utf-8")
    command = [sys.executable, "-m", "dcdc", "run", str(source), "-o", str(out / "run"), "--no-fly",
               "--homes", args.homes, "--start", "reference"]
    print("$", " ".join(command), flush=True)
    started = time.monotonic()
    done = subprocess.run(command, stdin=subprocess.DEVNULL, env=dict(os.environ))
    wall = time.monotonic() - started
    peak_gb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 ** 2
    summary = json.loads((out / "run" / "summary.json").read_text())
    print(f"\nexit status {done.returncode}; wall {wall:.1f} s; peak RSS {peak_gb:.2f} GB")
    print("stages:", ", ".join(f"{k} {v:.1f} s" for k, v in summary["seconds_per_stage"].items()))
    print("mission stage:", ", ".join(f"{k} {v:.1f} s" for k, v in summary.get("mission_seconds", {}).items()))
    chromium = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                     if shutil.which(n)), None)
    report = out / "run" / "report.html"
    if chromium and report.exists():
        started = time.monotonic()
        subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                        f"--user-data-dir={out / 'browser'}", "--virtual-time-budget=1000", "--dump-dom",
                        report.resolve().as_uri()], capture_output=True, timeout=300, stdin=subprocess.DEVNULL)
        print(f"report.html ({report.stat().st_size / 1e6:.1f} MB) loaded by headless Chromium in "
              f"{time.monotonic() - started:.1f} s")
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
