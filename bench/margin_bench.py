"""The px4 profile's model margin (dcdc.margin) from the reference PX4 flights,
or a profile's margin from records of whole real flights (dcdc.flights).

    python bench/margin_bench.py [--data tests/data/px4-sih] [--draws N] [--workers N]
    python bench/margin_bench.py --flights tests/data/flights/ardupilot.json

For every vehicle of the two reference flights (lap60, lap120): the real
PX4's maximum tracking error (OFFBOARD, setpoint faster than 1 m/s), the
px4 profile's replay with its own seeds (the point), the median and the 95%
upper bound of the p99 over N replays (each its own estimator stream), and
how far the real maximum exceeded that bound. In-sample: the profile as
shipped (its EST_VEL_* measured from both flights). Held out: EST_VEL_*
measured from the other flight only (dcdc.calibration.estimator_error).
The margin (dcdc.profiles.MODEL_MARGINS["px4"]) is the largest excess of
both, 0 at least.

With --flights: each recorded flight's mission rebuilt from its real homes
as the bridge built it, predicted by the record's profile with no margin,
against the bridge's monitor (MODEL_MARGINS["ardupilot"]).
"""
from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from dcdc import calibration, flights, margin, profiles


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", default=str(Path(__file__).resolve().parent.parent / "tests" / "data"
                                              / "px4-sih"))
    parser.add_argument("--draws", type=int, default=None, help="replays per logged vehicle (default 299)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--flights", help="a record of real flights (tests/data/flights/*.json)")
    args = parser.parse_args()
    if args.flights:
        return flight_table(args.flights)
    data = Path(args.data)
    laps = {lap: data / f"{lap}.npz" for lap in ("lap60", "lap120")}
    started = time.monotonic()
    rows = []
    with ThreadPoolExecutor(args.workers) as pool:
        rows += margin.flight_margins(list(laps.values()), profiles.profile("px4"), draws=args.draws, pool=pool)
        for lap, other in (("lap120", "lap60"), ("lap60", "lap120")):
            measured = calibration.estimator_error([laps[other]])
            print(f"held out {lap}: EST_* from {other} only: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in measured.items()), flush=True)
            rows += margin.flight_margins([laps[lap]], profiles.profile("px4", measured), draws=args.draws,
                                          held_out=True, pool=pool)
    print("| flight | vehicle | EST_* from | samples | real PX4 max (m) | profile: point / median / "
          "95% bound of the p99 (m) | real / point | real / bound |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['flight']} | {r['vehicle']} | {'the other flight' if r['held_out'] else 'both flights'} | "
              f"{r['samples']} | {r['real_max_m']:.3f} | {r['point_m']:.3f} / {r['median_m']:.3f} / "
              f"{r['bound_m']:.3f} | {1 + r['excess_over_point']:.3f} | {1 + r['excess']:.3f} |")
    inside = [r for r in rows if not r["held_out"]]
    print(f"margin in-sample {margin.model_margin(inside):.3f}, held out "
          f"{margin.model_margin([r for r in rows if r['held_out']]):.3f}, "
          f"both {margin.model_margin(rows):.3f} ({rows[0]['draws']} replays per vehicle, "
          f"rank {rows[0]['rank']}; {time.monotonic() - started:.0f} s)")


def flight_table(path: str) -> None:
    import json

    name = json.loads(Path(path).read_text()).get("profile", "ardupilot")
    started = time.monotonic()
    found, rows = flights.flights_margin(path, profiles.profile(name, {"model_margin": 0}))
    print("| flight | vehicles | mission (s) | stopped by the monitor | real max, monitor (m) | "
          "profile's point / bound (m), flights | real / point | real / bound |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['flight']} | {r['vehicles']} | {r['mission_s']:.1f} | {'yes' if r['stopped'] else 'no'} | "
              f"{r['real_max_m']:.3f} | {r['point_m']:.3f} / {r['bound_m']:.3f}, {r['draws']} | "
              f"{r['real_max_m'] / r['point_m']:.3f} | {1 + r['excess']:.3f} |")
    print(f"{name} margin {found:.4f} over {len(rows)} flights "
          f"(shipped: {profiles.MODEL_MARGINS[name][0]}; {time.monotonic() - started:.0f} s)")


if __name__ == "__main__":
    main()
