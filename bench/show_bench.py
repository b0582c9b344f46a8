"""Benchmark: show files at scale (docs/shows.md; issue 26's targets).

    python bench/show_bench.py export --agents 1000          # dcdc export of a fitted plan
    python bench/show_bench.py certify --drones 1000 --minutes 10 [--keyframe 1.0]
    python bench/show_bench.py certify --drones 10000 --minutes 10 --keyframe 2.0

export: fits dcdc.layered_team(N) (not timed), then times dcdc.show.export_show
of the plan to .skyc (the fit, the certificate of the curves, the timeline's
own certificate, the file), and prints one JSON line.

certify: writes a .skyc show the way another tool would (its own JSON, not
dcdc's writer): N drones on a square grid 3 m apart at 20 m, the formation
turning about its centre (one turn in 5 minutes) and breathing (scale 1 +/-
0.15, period 60 s), keyframes every --keyframe seconds as cubic Bézier
segments (Hermite control points from the exact velocity); then times
dcdc.show.read_show and certify_show (delta 0.5 m, epsilon 0.3 m), and
prints one JSON line with the peak RSS.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np


def formation(n: int, t: np.ndarray, spacing: float = 3.0):
    """(T, N, 3) positions and velocities of the turning, breathing grid."""
    side = math.ceil(math.sqrt(n))
    k = np.arange(n)
    base = np.column_stack([(k % side - (side - 1) / 2) * spacing,
                            (k // side - (side - 1) / 2) * spacing])
    w = 2 * math.pi / 300.0
    b = 2 * math.pi / 60.0
    theta = w * t
    scale = 1.0 + 0.15 * np.sin(b * t)
    dscale = 0.15 * b * np.cos(b * t)
    c, s = np.cos(theta), np.sin(theta)
    x = scale[:, None] * (c[:, None] * base[:, 0] - s[:, None] * base[:, 1])
    y = scale[:, None] * (s[:, None] * base[:, 0] + c[:, None] * base[:, 1])
    dx = dscale[:, None] * x / scale[:, None] - w * y
    dy = dscale[:, None] * y / scale[:, None] + w * x
    p = np.stack([x, y, np.full_like(x, 20.0)], axis=-1)
    v = np.stack([dx, dy, np.zeros_like(dx)], axis=-1)
    return p, v


def write_foreign_skyc(path: Path, n: int, minutes: float, keyframe_s: float) -> dict:
    t = np.round(np.arange(0.0, minutes * 60.0 + 1e-9, keyframe_s), 3)
    p, v = formation(n, t)
    dt = np.diff(t)[:, None, None]
    c1 = np.round(p[:-1] + v[:-1] * dt / 3, 3)
    c2 = np.round(p[1:] - v[1:] * dt / 3, 3)
    pr = np.round(p, 3)
    drones = []
    for i in range(n):
        pts = [[0.0, pr[0, i].tolist(), []]]
        pts += [[float(t[k + 1]), pr[k + 1, i].tolist(), [c1[k, i].tolist(), c2[k, i].tolist()]]
                for k in range(len(t) - 1)]
        drones.append({"type": "generic", "settings": {
            "name": f"Drone {i + 1}", "home": pr[0, i].tolist(),
            "trajectory": {"version": 1, "points": pts, "takeoffTime": 0.0}}})
    data = {"version": 1, "environment": {"type": "outdoor"}, "meta": {"title": "bench grid"},
            "swarm": {"drones": drones}}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("show.json", json.dumps(data, separators=(",", ":")))
    return {"keyframes": len(t), "bytes": path.stat().st_size}


def run_certify(args) -> dict:
    from dcdc.show import certify_show, read_show

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "grid.skyc"
        t = time.perf_counter()
        info = write_foreign_skyc(path, args.drones, args.minutes, args.keyframe)
        write_s = time.perf_counter() - t
        t, c = time.perf_counter(), time.process_time()
        show = read_show(path)
        read_s, read_cpu = time.perf_counter() - t, time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        cert = certify_show(show, 0.5, 0.3, tolerance_m=args.certify_tolerance)
        cert_s, cert_cpu = time.perf_counter() - t, time.process_time() - c
    return {"drones": args.drones, "minutes": args.minutes, "keyframe_s": args.keyframe,
            "segments": show.segments, "skyc_bytes": info["bytes"], "write_s": write_s,
            "read_s": read_s, "read_cpu_s": read_cpu, "certify_s": cert_s,
            "certify_cpu_s": cert_cpu, "load_average": os.getloadavg()[0], "cells": cert["cells"],
            "cell_s": cert["cell_s"], "bound_m": cert["clearance_lower_bound_m"],
            "sampled_min_m": cert["sampled_min_m"], "gap_m": cert["tightness_gap_m"],
            "worst_pair": cert["worst_pair"], "worst_time_s": cert["worst_time_s"],
            "safe": cert["safe"],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def run_export(args) -> dict:
    import dcdc
    from dcdc.show import export_show

    with tempfile.TemporaryDirectory() as folder:
        plan = dcdc.fit_plan(dcdc.layered_team(args.agents))
        src = Path(folder) / "plan.npz"
        plan.save(src)
        t, c = time.perf_counter(), time.process_time()
        r = export_show(str(src), "skyc", str(Path(folder) / "out.skyc"))
        export_s, export_cpu = time.perf_counter() - t, time.process_time() - c
        size = (Path(folder) / "out.skyc").stat().st_size if r["written"] else 0
    return {"agents": args.agents, "export_s": export_s, "export_cpu_s": export_cpu,
            "load_average": os.getloadavg()[0], "written": r["written"],
            "segments_per_drone": r["fit"]["segments"], "max_deviation_m": r["fit"]["max_deviation_m"],
            "certify_s": r["certificate"]["seconds"], "bound_m": r["certificate"]["clearance_lower_bound_m"],
            "source_bound_m": r["source_certificate"]["clearance_lower_bound_m"], "skyc_bytes": size,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    e = sub.add_parser("export")
    e.add_argument("--agents", type=int, default=1000)
    c = sub.add_parser("certify")
    c.add_argument("--drones", type=int, default=1000)
    c.add_argument("--minutes", type=float, default=10.0)
    c.add_argument("--keyframe", type=float, default=1.0)
    c.add_argument("--certify-tolerance", type=float, default=0.01)
    args = parser.parse_args()
    out = run_export(args) if args.what == "export" else run_certify(args)
    out["python"] = platform.python_version()
    print(json.dumps(out))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
