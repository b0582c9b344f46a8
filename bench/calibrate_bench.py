"""dcdc calibrate on real autopilot logs: fit from some flights, replay
others (held out), and print the replay table as markdown for RESULTS.md.

    python3 bench/calibrate_bench.py --fit A.ulg [--check B.ulg ...] [--autopilot px4]

Per log: the autopilot's own tracking (the log's setpoint vs its estimate,
Chebyshev, over the samples flown on setpoints faster than --min-speed),
the fitted profile's on the same setpoints, the ratio fitted / real per
statistic, and the uncalibrated profile's maximum with its ratio. Also the
wall time of the calibration (reading, fits, replays), median of --repeat.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

from dcdc.calibrate import calibrate  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--fit", nargs="+", required=True)
    p.add_argument("--check", nargs="*", default=[])
    p.add_argument("--autopilot", choices=("px4", "ardupilot"))
    p.add_argument("--min-speed", type=float, default=1.0)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--toml", help="also write the [vehicle] table here")
    args = p.parse_args()
    times, result = [], None
    for _ in range(args.repeat):
        start = time.perf_counter()
        result = calibrate(args.fit, autopilot=args.autopilot, check=args.check, min_speed=args.min_speed)
        times.append(time.perf_counter() - start)
    if args.toml:
        Path(args.toml).write_text(result.to_toml())
    print(f"- Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.system()} "
          f"{platform.release()}; date {time.strftime('%Y-%m-%d')}")
    print(f"- Command: `python3 bench/calibrate_bench.py --fit {' '.join(args.fit)}"
          + (f" --check {' '.join(args.check)}" if args.check else "") + "`")
    print(f"- Calibration wall time (read, fit, replay every log twice): "
          f"{statistics.median(times):.1f} s (median of {len(times)})")
    print("- Fits:")
    for name, f in result.fits.items():
        print(f"  - {name}: {f.summary}")
    print()
    print("| log | use | samples | max setpoint speed | real p50 / p95 / max | fitted p50 / p95 / max "
          "| ratio p50 / p95 / max | default profile max (ratio) |")
    print("|---|---|---|---|---|---|---|---|")
    labels = result.labels()
    for r in result.rows:
        if r["real"] is None:
            print(f"| {labels[r['log']]} | {r['use']} | 0 | | {r.get('note', '')} | | | |")
            continue
        s = lambda d: " / ".join(f"{d[k]:.2f}" for k in ("p50_m", "p95_m", "max_m"))  # noqa: E731
        ratio = " / ".join("-" if r["ratio"][k] is None else f"{r['ratio'][k]:.2f}"
                           for k in ("p50_m", "p95_m", "max_m"))
        base = r.get("baseline")
        print(f"| {labels[r['log']]} | {r['use']} | {r['samples']} | {r['speed_max_mps']:.1f} m/s "
              f"| {s(r['real'])} m | {s(r['model'])} m | {ratio} | "
              + (f"{base['max_m']:.2f} m ({r['baseline_ratio']['max_m']:.2f})" if base else "") + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
