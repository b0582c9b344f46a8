"""`dcdc run` before and after the prediction became a bound, in one session.

    python bench/bound_bench.py [--before COMMIT] [--scenario examples/paper-px4.toml]
                                [--repeat R] [-- EXTRA dcdc run ARGS]
    python bench/bound_bench.py --flights BANK [--plan-seconds S] [--repeat R]

Extracts the tree of COMMIT (default: the first parent of the commit that
made the prediction a bound, 594f556) into a scratch folder with the
installed extension linked in, then runs `python -m dcdc run SCENARIO --json`
R times with each tree in turn (before, after, before, ...), and prints per
run the wall time, each stage's time, the prediction (the bound and the
point estimate, the flights drawn) and the flight's maximum; then the
medians and their ratio. With --flights: what one flight of the point
estimate costs alone and what one flight costs in a bank of BANK teams.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _tree(commit: str, into: Path) -> Path:
    """The python/ and sitl/ folders of `commit`, with dcdc._core linked in."""
    import dcdc._core

    archive = subprocess.run(["git", "-C", str(REPO), "archive", commit, "python", "sitl"],
                             check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(into)
    core = Path(dcdc._core.__file__).resolve()
    (into / "python" / "dcdc" / core.name).symlink_to(core)
    return into


def _run(tree: Path, scenario: str, out: Path, extra: list[str]) -> dict:
    env = dict(os.environ, PYTHONPATH=f"{tree / 'python'}{os.pathsep}{tree / 'sitl'}")
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "dcdc", "run", scenario, "-o", str(out), "--json", *extra],
                            capture_output=True, text=True, env=env, cwd="/tmp", stdin=subprocess.DEVNULL)
    wall = time.monotonic() - started
    try:
        summary = json.loads(result.stdout)
    except json.JSONDecodeError:
        sys.exit(f"dcdc run failed (exit {result.returncode}):\n{result.stderr[-3000:]}")
    return {"wall_s": wall, "exit": result.returncode, "summary": summary}


def flights(scenario_path: str, seconds: float, bank: int, repeat: int) -> None:
    """--flights: the cost of one flight alone (the point estimate, as before)
    and of one flight in a bank of `bank` teams (the bound's draws), on the
    scenario's first `seconds` of plan, alternating, `repeat` times."""
    import dcdc
    from dcdc import predict
    from dcdc.scenario import load_scenario_text

    text = Path(scenario_path).read_text()
    scenario = load_scenario_text(text, scenario_path)
    plan = dcdc.Plan(scenario, scenario.deformation().reference_parameters())
    if seconds < plan.tf - plan.t0:
        import re
        text = re.sub(r"(?m)^tf = [0-9.]+", f"tf = {plan.t0 + seconds:g}", text, count=1)
        scenario = load_scenario_text(text, scenario_path)
        plan = dcdc.Plan(scenario, scenario.deformation().reference_parameters())
    vehicle = scenario.profile()
    alone, banked = [], []
    for _ in range(repeat):
        t = time.monotonic()
        predict.predict_flight(plan, vehicle)
        alone.append(time.monotonic() - t)
        t = time.monotonic()
        predict.fly_draws(plan, vehicle, list(range(1, bank + 1)))
        banked.append((time.monotonic() - t) / bank)
        print(f"  one flight alone {alone[-1]:.2f} s; in a bank of {bank}: {banked[-1]:.2f} s a flight", flush=True)
    a, b = statistics.median(alone), statistics.median(banked)
    print(f"{plan.tf - plan.t0:g} s of plan, {len(plan.agent_ids)} agents: median {a:.2f} s alone, {b:.2f} s a "
          f"flight in a bank of {bank} ({a / b:.2f}x cheaper); 298 more flights on one core: {298 * b:.0f} s")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--before", default="594f556", help="the commit before (default 594f556)")
    parser.add_argument("--scenario", default=str(REPO / "examples" / "paper-px4.toml"))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--flights", type=int, default=None, metavar="BANK",
                        help="instead: one flight alone against a flight in a bank of BANK teams")
    parser.add_argument("--plan-seconds", type=float, default=60.0, help="with --flights: the plan's first seconds")
    parser.add_argument("extra", nargs="*", help="more dcdc run arguments (after --)")
    args = parser.parse_args()
    if args.flights:
        flights(args.scenario, args.plan_seconds, args.flights, args.repeat)
        return
    with tempfile.TemporaryDirectory(prefix="bound-bench-") as scratch:
        scratch = Path(scratch)
        trees = {"before": _tree(args.before, scratch / "before"), "after": REPO}
        runs: dict[str, list[dict]] = {"before": [], "after": []}
        print(f"dcdc run {args.scenario} {' '.join(args.extra)}; before = {args.before}, after = {REPO}")
        print("| run | tree | wall (s) | exit | predicted (m) | point (m) | flights | margin | flown (m) | "
              "seconds per stage |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for k in range(args.repeat):
            for name, tree in trees.items():
                r = _run(tree, args.scenario, scratch / f"{name}-{k}", args.extra)
                runs[name].append(r)
                s = r["summary"]
                stages = ", ".join(f"{stage} {sec:.1f}" for stage, sec in s.get("seconds_per_stage", {}).items())
                flown = s.get("flight_max_tracking_error_m")
                print(f"| {k + 1} | {name} | {r['wall_s']:.1f} | {r['exit']} | {s['delta_predicted_m']:.3f} | "
                      f"{s.get('predicted_point_m', s['delta_predicted_m']):.3f} | {s.get('prediction_draws', 1)} | "
                      f"{s.get('prediction_margin', '-')} | {'-' if flown is None else f'{flown:.3f}'} | {stages} |",
                      flush=True)
        before = statistics.median(r["wall_s"] for r in runs["before"])
        after = statistics.median(r["wall_s"] for r in runs["after"])
        predict_before = statistics.median(r["summary"]["seconds_per_stage"]["predict"] for r in runs["before"])
        predict_after = statistics.median(r["summary"]["seconds_per_stage"]["predict"] for r in runs["after"])
        print(f"median wall: before {before:.1f} s, after {after:.1f} s: ratio {after / before:.2f} "
              f"(budget 2); predict stage {predict_before:.1f} s -> {predict_after:.1f} s")


if __name__ == "__main__":
    main()
