"""The prediction's bound for a flight of real autopilots, before it flies:
a plan (retimed by --factor), the [vehicle] table `dcdc calibrate` wrote,
and the agents the real vehicles fly (a real flight of 4 vehicles flies
agents 1-4 of a 16-agent plan).

    python bench/real_bound_bench.py --plan lap60.npz --vehicle vehicle.toml \
        [--factor 1.5] [--agents 1 2 3 4] [--draws 299] [--save PLAN.npz]

It flies the draws of dcdc.predict (fly_draws: the whole team in banks, as
`dcdc run` predicts it; draw 0 is the point estimate) and prints one JSON
object: the point estimate and the 95% bound of the p99 (by default) of the
per-flight maximum over the agents flown (only they fly in the banks, each
on its estimator stream of the whole team's flight: fly_draws' `agents`),
times 1 + the profile's model margin, as dcdc.predict.predict_bound takes
them; with --save, the retimed plan that is then flown.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import tomllib

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

from dcdc.confidence import min_draws, quantile_upper_bound
from dcdc.plan import load_plan
from dcdc.predict import DRAWS_PER_BANK, LocalPool, Stop, Task, random_sources
from dcdc.profiles import profile
from dcdc.retime import retime


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--plan", required=True)
    p.add_argument("--vehicle", required=True, help="a [vehicle] table (dcdc calibrate -o)")
    p.add_argument("--factor", type=float, default=1.0, help="retime the plan by this first")
    p.add_argument("--agents", type=int, nargs="*", default=[1, 2, 3, 4])
    p.add_argument("--quantile", type=float, default=0.99)
    p.add_argument("--confidence", type=float, default=0.95)
    p.add_argument("--draws", type=int, default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--save", help="write the retimed plan here")
    args = p.parse_args()
    plan = load_plan(args.plan)
    if args.factor != 1.0:
        plan = retime(plan, args.factor)
    if args.save:
        plan.save(args.save)
    table = tomllib.loads(Path(args.vehicle).read_text())["vehicle"]
    vehicle = profile(table.get("profile", "paper"), {k: v for k, v in table.items() if k != "profile"})
    ids = list(plan.agent_ids)
    cols = [ids.index(a) for a in args.agents]
    random = random_sources(vehicle)
    n = (args.draws or min_draws(args.quantile, args.confidence)) if random else 1
    started = time.monotonic()
    per = DRAWS_PER_BANK * 4  # (banks of the flown vehicles only: as many vehicles as 32 teams)
    tasks = [Task(plan, vehicle, list(range(s, min(s + per, n))), {"agents": cols}, Stop())
             for s in range(0, n, per)]
    flown = LocalPool(args.workers).run(tasks)
    agent_max = np.concatenate([f["agent_max_m"] for f in flown])  # (draws, flown), draw order
    scale = 1.0 + (vehicle.model_margin or 0.0)
    out = {"plan": args.plan, "factor": args.factor, "vehicle": args.vehicle,
           "profile": vehicle.name, "agents": args.agents, "draws": int(n),
           "quantile": args.quantile, "confidence": args.confidence,
           "margin": vehicle.model_margin, "margin_source": vehicle.margin_source,
           "random": random, "duration_s": plan.tf - plan.t0,
           "peak_speed_mps": float(np.max(np.linalg.norm(
               plan.derivative(np.linspace(plan.t0, plan.tf, 2001), 1), axis=2)))}
    for label, sel in (("flown", list(range(len(cols)))),):
        per_draw = agent_max[:, sel].max(axis=1)
        point = float(per_draw[0])
        if n > 1:
            bound = quantile_upper_bound(per_draw.tolist(), args.quantile, args.confidence)["bound"]
        else:
            bound = point
        bound = max(bound, point)
        out[label] = {"point_m": round(point, 4), "bound_m": round(bound * scale, 4),
                      "simulated_bound_m": round(bound, 4),
                      "point_by_agent_m": {int(a): round(float(agent_max[0, k]), 4)
                                           for k, a in enumerate(args.agents)},
                      "draw_max_p50_m": round(float(np.median(per_draw)), 4)}
    out["seconds"] = round(time.monotonic() - started, 1)
    print(json.dumps(out, default=lambda x: None if isinstance(x, float) and math.isnan(x) else str(x)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
