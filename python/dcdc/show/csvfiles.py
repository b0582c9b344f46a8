"""Shows as CSV: one file per drone, or one long file (docs/shows.md, "CSV").

Per drone (the common show CSV import): ``NAME.csv`` with the header
``t,x,y,z`` and one row per sample, t in seconds on the show clock, x y z
local ENU metres. Skybrush Studio's own CSV (``Time [msec],x [m],y [m],z
[m],Red,Green,Blue``) is read too (its colours are ignored). The long form
is one file ``drone,t,x,y,z``.

The stated interpolation: straight lines between consecutive rows (a
drone stands at its first row before it and at its last row after it).
That is the show dcdc certifies when it reads CSV, and the one it measures
its deviation on when it writes CSV.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path as FilePath

import numpy as np

from .curves import Drone, Show, ShowError, natural_key

HEADER = ("t", "x", "y", "z")
_SKYBRUSH = ("time [msec]", "x [m]", "y [m]", "z [m]")


def rows_of(show: Show, rate_hz: float, start_s: float | None = None,
            end_s: float | None = None) -> np.ndarray:
    """The sample times (T,) s: every 1 / rate_hz from the show's start, and its end."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"--rate must be a positive number of samples per second, got {rate_hz:g}")
    a = show.start_s if start_s is None else start_s
    b = show.end_s if end_s is None else end_s
    count = int(math.floor((b - a) * rate_hz + 1e-9))
    t = np.round((a + np.arange(count + 1) / rate_hz) * 1e6) / 1e6
    return np.unique(np.r_[t[t < b - 1e-9], b])


def linear_show(names: list[str], times: np.ndarray, positions: np.ndarray, homes=None,
                pads=None, source: str = "") -> Show:
    """The straight-line show through samples: times (T,) s, positions (T, N, 3)."""
    drones = []
    for i, name in enumerate(names):
        p = positions[:, i]
        c = np.stack([p[:-1], p[1:]], axis=1)
        drones.append(Drone(name, times.copy(), c, None if homes is None else homes[i],
                            None if pads is None else pads[i], float(times[0])))
    return Show(drones, source=source, interpolation="linear")


def write_csv(show: Show, out: str | FilePath, long: bool = False, digits: int = 3) -> list[str]:
    """Write the show's rows (its drones' straight-line samples: each drone's
    knots, which must be shared) as one file per drone in the directory
    `out`, or one long file `out`. Returns the paths written."""
    out = FilePath(out)
    fmt = f"{{:.{digits}f}}"
    written = []
    if long:
        if out.parent and not out.parent.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
        with open(out, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(("drone",) + HEADER)
            for d in show.drones:
                for t, p in zip(d.times, _points(d)):
                    w.writerow([d.name, f"{t:.6g}", *(fmt.format(v) for v in p)])
        return [str(out)]
    out.mkdir(parents=True, exist_ok=True)
    for d in show.drones:
        path = out / f"{d.name}.csv"
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(HEADER)
            for t, p in zip(d.times, _points(d)):
                w.writerow([f"{t:.6g}", *(fmt.format(v) for v in p)])
        written.append(str(path))
    return written


def _points(d: Drone) -> np.ndarray:
    return np.r_[d.control[:, 0], d.control[-1:, -1]]


def read_csv_show(path: str | FilePath) -> Show:
    """A CSV show: a directory of per-drone files, or one long file."""
    path = FilePath(path)
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() == ".csv"),
                       key=lambda p: natural_key(p.stem))
        if not files:
            raise ShowError(f"{path}: no .csv files in the directory")
        drones = [_drone_file(p) for p in files]
        return Show(drones, source=str(path), interpolation="linear")
    if not path.exists():
        raise ShowError(f"{path}: no such file or directory")
    return _long_file(path)


def _table(path: FilePath) -> tuple[list[str], list[list[str]]]:
    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError) as e:
        raise ShowError(f"{path}: cannot be read ({e})") from None
    if not rows:
        raise ShowError(f"{path}: empty drone (no header, no rows)")
    return [c.strip().lower() for c in rows[0]], rows[1:]


def _number(text: str, where: str, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ShowError(f"{where}: {column} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ShowError(f"{where}: {column} is {text}, not a finite number")
    return value


def _drone_file(path: FilePath) -> Drone:
    header, rows = _table(path)
    if tuple(header[:4]) == HEADER:
        scale = 1.0
    elif tuple(header[:4]) == _SKYBRUSH:
        scale = 1e-3
    else:
        raise ShowError(f"{path}: header {','.join(header)!r}; expected 't,x,y,z' (seconds, "
                        f"metres) or Skybrush's 'Time [msec],x [m],y [m],z [m],...'")
    samples = []
    for k, r in enumerate(rows):
        where = f"{path}: row {k + 2}"
        if len(r) < 4:
            raise ShowError(f"{where}: {len(r)} columns, expected at least 4")
        samples.append([_number(r[0], where, "t") * scale] +
                       [_number(r[q], where, HEADER[q]) for q in (1, 2, 3)])
    return _from_samples(path.stem, np.array(samples).reshape(-1, 4), str(path), 2)


def _long_file(path: FilePath) -> Show:
    header, rows = _table(path)
    if tuple(header[:5]) != ("drone",) + HEADER:
        raise ShowError(f"{path}: header {','.join(header)!r}; a long CSV show has "
                        f"'drone,t,x,y,z' (or give a directory of per-drone files)")
    by: dict[str, list] = {}
    first_row: dict[str, int] = {}
    for k, r in enumerate(rows):
        where = f"{path}: row {k + 2}"
        if len(r) < 5:
            raise ShowError(f"{where}: {len(r)} columns, expected 5")
        name = r[0].strip()
        first_row.setdefault(name, k + 2)
        by.setdefault(name, []).append([_number(r[1], where, "t")] +
                                       [_number(r[q + 1], where, HEADER[q]) for q in (1, 2, 3)])
    if not by:
        raise ShowError(f"{path}: empty show (a header and no rows)")
    drones = [_from_samples(name, np.array(s), f"{path}: drone {name}", first_row[name])
              for name, s in by.items()]
    return Show(drones, source=str(path), interpolation="linear")


def _from_samples(name: str, s: np.ndarray, where: str, first_row: int) -> Drone:
    if len(s) == 0:
        raise ShowError(f"{where}: empty drone (a header and no rows)")
    t, p = s[:, 0], s[:, 1:]
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0])
        what = "goes backwards" if dt[k] < 0 else "stands still"
        raise ShowError(f"{where}: time {what} at row {first_row + k + 1} (t = {t[k + 1]:g} s "
                        f"after {t[k]:g} s)")
    if len(t) == 1:
        t = np.r_[t, t[0] + 1.0]
        p = np.r_[p, p]
    return Drone(name, t, np.stack([p[:-1], p[1:]], axis=1), None, None, float(t[0]))
