"""The failure certificate (dcdc.mission.failures) on the paper plan: how
slow (dcdc.retime) or how widely spaced the mission must be for a link loss
to be certified at every instant, and how long the certificate takes (the
paper's 16 agents; 1,000 agents of examples/grid1000.toml with --large).

    python3 bench/failures_bench.py [--kind px4-link-loss] [--factors 1,2,3]
        [--spacings 3,4,6] [--large]

Each row: a mission built from the plan retimed by K (transit and climb
speeds divided by K too, so every phase slows), homes on a grid, then
certify_failures: certified or not, the least bound (m, between actual
centres; > 2 epsilon = 0.6 m is safe), the failure time not covered
(agent-seconds) and the phases where it is, the seconds taken.
"""

from __future__ import annotations

import argparse
import time

import dcdc
from dcdc.mission import MissionOptions, build_mission
from dcdc.mission.failures import FailureModel, certify_failures
from dcdc.retime import retime


def row(plan, factor: float, spacing: float, kind: str) -> dict:
    p = retime(plan, factor) if factor != 1.0 else plan
    options = MissionOptions(transit_speed_ms=5.0 / factor, climb_speed_ms=2.0 / factor,
                             descent_speed_ms=1.0 / factor)
    started = time.perf_counter()
    mission = build_mission(p, f"grid:{spacing:g}", options=options)
    built = time.perf_counter() - started
    r = certify_failures(mission, model=FailureModel(kind=kind))
    phases = sorted({ph for u in r["unsafe"] for ph in u["phases"]})
    return {"factor": factor, "spacing": spacing, "mission_safe": mission.certificate["safe"],
            "certified": r["certified"], "least": r["least_bound_m"], "pair": r["least_pair"],
            "phase": r["least_phase"], "unsafe_s": r["unsafe_time_s"], "phases": phases,
            "reach": r["reach_m"], "seconds": r["seconds"], "build_s": built,
            "stop_s": r["stop_duration_s"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--kind", default="px4-link-loss")
    ap.add_argument("--factors", default="1,1.5,2,2.5,3,4")
    ap.add_argument("--spacings", default="3,4,6,8")
    ap.add_argument("--cases", default="", help="more K:SPACING pairs, comma-separated")
    ap.add_argument("--large", action="store_true", help="also examples/grid1000.toml, grid:2.5")
    args = ap.parse_args()
    plan = dcdc.fit_plan(dcdc.load_scenario("paper"))
    print("| retime K | homes | mission safe | certified | least bound m | pair (failed, other) | "
          "phase | not covered agent-s | unsafe phases | reach m (x, y, z) | T s | seconds |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    cases = [(float(k), 3.0) for k in args.factors.split(",")] + \
        [(1.0, float(s)) for s in args.spacings.split(",") if float(s) != 3.0] + \
        [tuple(map(float, c.split(":"))) for c in args.cases.split(",") if c]
    for factor, spacing in cases:
        r = row(plan, factor, spacing, args.kind)
        least = "-" if r["least"] is None else f"{r['least']:.3f}"
        print(f"| {factor:g} | grid:{spacing:g} | {'yes' if r['mission_safe'] else 'NO'} | "
              f"{'yes' if r['certified'] else 'NO'} | {least} | {r['pair']} | {r['phase']} | "
              f"{r['unsafe_s']:.1f} | {'/'.join(r['phases']) or '-'} | "
              f"{', '.join(f'{x:.1f}' for x in r['reach'])} | {r['stop_s']:.2f} | "
              f"{r['seconds']:.1f} |", flush=True)
    if args.large:
        big = dcdc.fit_plan(dcdc.load_scenario("examples/grid1000.toml"))
        started = time.perf_counter()
        mission = build_mission(big, "grid:2.5")
        print(f"grid1000: mission built and certified in {time.perf_counter() - started:.1f} s")
        for seg in (1.0,):
            r = certify_failures(mission, model=FailureModel(kind=args.kind, segment_s=seg,
                                                             window_s=seg))
            print(f"grid1000 {args.kind} segment/window {seg:g} s: certified {r['certified']}, least "
                  f"{r['least_bound_m']}, {len(r['unsafe'])} agents not covered, "
                  f"{r['candidate_pairs']:,} candidate pair-segments, {r['seconds']:.1f} s", flush=True)


if __name__ == "__main__":
    main()
