"""Crazyswarm2 / Crazyflie piecewise polynomials: writer and reader
(docs/shows.md, "Crazyswarm2").

The Crazyflie's onboard high-level commander flies a trajectory of pieces,
each a duration and four polynomials of degree 7 (x, y, z, yaw) in the
piece's own time tau in seconds (crazyflie-firmware pptraj's poly4d: 32
float coefficients and a float duration, 132 bytes). Crazyswarm2 uploads them
from a CSV file per drone (its uav_trajectory format)::

    Duration,x^0,...,x^7,y^0,...,y^7,z^0,...,z^7,yaw^0,...,yaw^7

A trajectory must fit in the Crazyflie's trajectory memory, 4096 bytes in
the firmware (31 pieces of 132 bytes); :func:`memory_report` says how many
pieces each drone needs, and export refuses a drone that does not fit.

Written: ``OUT/crazyflies.yaml`` (each drone's initial_position, its home)
and ``OUT/trajectories/NAME.csv``. Every trajectory starts at the show's
start (a drone that leaves later holds its first point first), so one
broadcast ``startTrajectory`` starts them all; the take-off is part of the
trajectory. yaw is 0 throughout.
"""

from __future__ import annotations

from pathlib import Path as FilePath
from typing import Any

import numpy as np

from .curves import (Drone, Show, ShowError, bezier_to_power, elevate, natural_key,
                     power_to_bezier)

PIECE_BYTES = 4 * 8 * 4 + 4  # struct poly4d: float p[4][8]; float duration
MEMORY_BYTES = 4096  # crazyflie-firmware TRAJECTORY_MEMORY_SIZE
DEGREE = 7
COLUMNS = ["Duration"] + [f"{axis}^{k}" for axis in ("x", "y", "z", "yaw") for k in range(8)]


def pieces_of(drone: Drone, start_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(durations (P,), coefficients (P, 4, 8)) of the drone's trajectory
    from the show's `start_s`: a hold first if it starts later."""
    control = elevate(drone.control, DEGREE)
    T = np.diff(drone.times)
    coefficients = bezier_to_power(control, T)  # (K, 3, 8)
    if drone.start_s > start_s + 1e-9:
        hold = np.zeros((1, 3, 8))
        hold[0, :, 0] = drone.first_point
        coefficients = np.r_[hold, coefficients]
        T = np.r_[drone.start_s - start_s, T]
    out = np.zeros((len(T), 4, 8))
    out[:, :3] = coefficients
    return T, out


def clock_start(show: Show) -> float:
    """Where every trajectory's time 0 is on the show clock: the show
    clock's 0 (the mission's), or the show's start if that is earlier."""
    return min(0.0, show.start_s)


def memory_report(show: Show, memory_bytes: int | None = None) -> dict[str, Any]:
    memory = MEMORY_BYTES if memory_bytes is None else int(memory_bytes)
    capacity = memory // PIECE_BYTES
    start = clock_start(show)
    counts = [len(pieces_of(d, start)[0]) for d in show.drones]
    over = [(d.name, c) for d, c in zip(show.drones, counts) if c > capacity]
    report = {"memory_bytes": memory, "piece_bytes": PIECE_BYTES, "capacity_pieces": capacity,
              "most_pieces": max(counts), "fits": not over, "drones_over": len(over)}
    if over:
        name, c = max(over, key=lambda x: x[1])
        report["reason"] = (f"drone {name} needs {c} pieces ({c * PIECE_BYTES} bytes); the "
                            f"Crazyflie's trajectory memory of {memory} bytes holds {capacity} "
                            f"({len(over)} drone(s) do not fit; a larger --tolerance needs fewer "
                            f"pieces)")
    return report


def write_crazyswarm(show: Show, out: str | FilePath) -> list[str]:
    out = FilePath(out)
    folder = out / "trajectories"
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    start = clock_start(show)
    for d in show.drones:
        T, c = pieces_of(d, start)
        rows = np.column_stack([T, c.reshape(len(T), 32)])
        path = folder / f"{d.name}.csv"
        np.savetxt(path, rows, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")
        written.append(str(path))
    lines = ["# dcdc export: every drone's initial position (its home), ENU metres in the",
             "# show's local frame. Radio URIs are placeholders: set your own.",
             "fileversion: 3", "robots:"]
    for k, d in enumerate(show.drones):
        home = d.home if d.home is not None else d.first_point
        lines += [f"  {_yaml_key(d.name)}:", "    enabled: true",
                  f"    uri: radio://0/80/2M/E7E7E7E7{k + 1:02X}" if k < 255 else
                  f"    uri: radio://0/80/2M/E7E7E7{k + 1:04X}",
                  f"    initial_position: [{home[0]:.3f}, {home[1]:.3f}, {home[2]:.3f}]",
                  "    type: cf21"]
    (out / "crazyflies.yaml").write_text("\n".join(lines) + "\n")
    written.append(str(out / "crazyflies.yaml"))
    return written


def _yaml_key(name: str) -> str:
    return "cf" + "".join(ch for ch in name if ch.isalnum()) if not name.startswith("cf") else name


def read_trajectory_csv(path: str | FilePath, start_s: float = 0.0) -> Drone:
    """One Crazyswarm2 trajectory file as a drone (starting at start_s)."""
    path = FilePath(path)
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as e:
        raise ShowError(f"{path}: not a Crazyswarm2 trajectory ({e})") from None
    if data.size == 0:
        raise ShowError(f"{path}: empty drone (no pieces)")
    if data.shape[1] != 33:
        raise ShowError(f"{path}: {data.shape[1]} columns, a Crazyswarm2 trajectory has 33")
    if not np.all(np.isfinite(data)):
        r = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0])
        raise ShowError(f"{path}: piece {r + 1} has a value that is not finite")
    T = data[:, 0]
    if np.any(T <= 0):
        r = int(np.flatnonzero(T <= 0)[0])
        raise ShowError(f"{path}: piece {r + 1} has duration {T[r]:g} s (must be positive)")
    c = data[:, 1:25].reshape(-1, 3, 8)
    control = power_to_bezier(c, T)
    times = start_s + np.r_[0.0, np.cumsum(T)]
    return Drone(path.stem, times, control, None, None, float(times[0]))


def read_crazyswarm(folder: str | FilePath) -> Show:
    folder = FilePath(folder)
    files = sorted((folder / "trajectories").glob("*.csv"), key=lambda p: natural_key(p.stem))
    if not files:
        raise ShowError(f"{folder}: no trajectories/*.csv")
    return Show([read_trajectory_csv(p) for p in files], source=str(folder))
