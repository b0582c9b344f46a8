"""The px4 vehicle profile against a real PX4 (tests/data/px4-sih).

    python bench/calibration_bench.py [--data tests/data/px4-sih]

Replays the setpoints a real PX4 SITL (SIH, airframe 10040) received in
each reference flight through the px4 profile (dcdc.calibration) and prints,
per flight and vehicle, the Chebyshev tracking error p50 / p95 / max of both
(OFFBOARD, setpoint faster than 1 m/s), the tilt setpoint p50 / max and the
fraction of samples at the tilt limit, and the model's ratio to PX4's.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from dcdc import calibration, profiles


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", default=str(Path(__file__).resolve().parent.parent / "tests" / "data"
                                              / "px4-sih"))
    parser.add_argument("--estimator-error", action="store_true",
                        help="fly the px4 profile with the estimator error measured from the logs "
                             "(dcdc.calibration.estimator_error; docs/simulator.md)")
    parser.add_argument("--seed", type=int, default=0, help="EST_SEED with --estimator-error")
    args = parser.parse_args()
    overrides = {}
    if args.estimator_error:
        overrides = calibration.estimator_error([Path(args.data) / f"{lap}.npz" for lap in ("lap60", "lap120")])
        overrides["EST_SEED"] = args.seed
        print("estimator error: " + ", ".join(f"{k} = {v:.3g}" for k, v in overrides.items()))
    vehicle = profiles.profile("px4", overrides)
    print("| flight | vehicle | samples | PX4 p50 / p95 / max (m) | px4 profile p50 / p95 / max (m) | "
          "ratio p50, p95 | tilt sp p50 / max, at limit: PX4 | profile | limit agreement |")
    print("|---|---|---|---|---|---|---|---|---|")
    started = time.monotonic()
    for lap in ("lap60", "lap120"):
        for row in calibration.compare(Path(args.data) / f"{lap}.npz", vehicle):
            r, m = row["real"], row["model"]
            print(f"| {lap} | {row['vehicle']} | {row['samples']} | {r['p50_m']:.2f} / {r['p95_m']:.2f} / "
                  f"{r['max_m']:.2f} | {m['p50_m']:.2f} / {m['p95_m']:.2f} / {m['max_m']:.2f} | "
                  f"{m['p50_m'] / r['p50_m']:.2f}, {m['p95_m'] / r['p95_m']:.2f} | "
                  f"{r['tilt_p50_deg']:.1f}° / {r['tilt_max_deg']:.1f}°, {100 * r['tilt_at_limit']:.0f}% | "
                  f"{m['tilt_p50_deg']:.1f}° / {m['tilt_max_deg']:.1f}°, {100 * m['tilt_at_limit']:.0f}% | "
                  f"{100 * row['tilt_limit_agreement']:.0f}% |", flush=True)
    print(f"({time.monotonic() - started:.1f} s)")


if __name__ == "__main__":
    main()
