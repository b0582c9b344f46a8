"""Spots on the ground: the homes a team takes off from and the pads it
lands on (docs/mission.md, "Homes and pads").

A :class:`Spots` is a set of ENU positions (metres, z >= 0: on or above the
ground z = 0) with an id each. They come from a CSV file (:func:`read_csv`),
from a grid dcdc lays out for the team (:func:`grid`, ``grid:SPACING``), or
from an array (:func:`from_array`: the vehicles' own HOME_POSITIONs, when
the bridge passes them). :func:`check` refuses too few or too many spots and
any two closer than 2 (delta + epsilon) horizontally: the take-off and the
landing are vertical, so two vehicles on spots that close would already be
closer than the certificate allows.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path as FilePath

import numpy as np


class MissionError(ValueError):
    """Input a mission cannot be built from (names the file, line and value)."""


@dataclass(frozen=True)
class Spots:
    """Ground spots: ``positions_enu`` (H, 3) float64, ENU metres;
    ``ids`` (H,) int (the file's ids, else 1..H); ``source`` how they were
    given (a path, ``grid:3``, ``array``); ``layout`` a description."""

    positions_enu: np.ndarray
    ids: np.ndarray
    source: str
    layout: str = ""

    def __len__(self) -> int:
        return len(self.positions_enu)

    def describe(self) -> str:
        return f"{self.source} ({self.layout})" if self.layout else self.source


_COLUMNS = ("id", "x", "y", "z")


def read_csv(path: str | FilePath, what: str = "home") -> Spots:
    """Spots from a CSV file of rows ``x,y[,z]`` or ``id,x,y[,z]`` (ENU
    metres; z defaults to 0). An optional header names the columns (any of
    id, x, y, z; x and y required); without one, 2 columns are x,y and 4 are
    id,x,y,z (3 are ambiguous and need a header). Blank lines and lines
    starting with '#' are skipped. Raises MissionError naming the file, the
    line and the value."""
    path = FilePath(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise MissionError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise MissionError(f"{path}: cannot read the {what} file: {error}") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [c.strip() for c in next(csv.reader([stripped]))]
        rows.append((number, cells))
    if not rows:
        raise MissionError(f"{path}: no {what}s in the file")
    columns: tuple[str, ...] | None = None
    number, cells = rows[0]
    if not all(_is_number(c) for c in cells):
        names = tuple(c.lower() for c in cells)
        unknown = [c for c in names if c not in _COLUMNS]
        if unknown:
            raise MissionError(f"{path}:{number}: unknown column {unknown[0]!r} in the header "
                               f"(known: {', '.join(_COLUMNS)})")
        if len(set(names)) != len(names):
            raise MissionError(f"{path}:{number}: a column is named twice in the header")
        if "x" not in names or "y" not in names:
            raise MissionError(f"{path}:{number}: the header needs columns x and y, got "
                               f"{','.join(cells)}")
        columns = names
        rows = rows[1:]
        if not rows:
            raise MissionError(f"{path}: no {what}s in the file, only a header")
    if columns is None:
        width = len(rows[0][1])
        if width == 2:
            columns = ("x", "y")
        elif width == 4:
            columns = ("id", "x", "y", "z")
        elif width == 3:
            raise MissionError(f"{path}:{rows[0][0]}: 3 columns are ambiguous (id,x,y or x,y,z): "
                               f"add a header line such as 'x,y,z'")
        else:
            raise MissionError(f"{path}:{rows[0][0]}: expected x,y[,z] or id,x,y[,z] ({what} "
                               f"positions, ENU metres), got {width} values")
    ids, positions, lines = [], [], []
    for number, cells in rows:
        if len(cells) != len(columns):
            raise MissionError(f"{path}:{number}: expected {len(columns)} values "
                               f"({','.join(columns)}), got {len(cells)}")
        row = dict(zip(columns, cells))
        point = []
        for axis in "xyz":
            if axis not in row:
                point.append(0.0)
                continue
            value = row[axis]
            if not _is_number(value) or not math.isfinite(float(value)):
                raise MissionError(f"{path}:{number}: {axis} = {value!r} is not a finite number (m)")
            point.append(float(value))
        if point[2] < 0:
            raise MissionError(f"{path}:{number}: z = {point[2]:g} m is below the ground (z = 0)")
        if "id" in row:
            value = row["id"]
            if not value.isdigit() or int(value) < 1:
                raise MissionError(f"{path}:{number}: id = {value!r} is not a positive integer")
            ids.append(int(value))
        positions.append(point)
        lines.append(number)
    if ids:
        seen: dict[int, int] = {}
        for i, number in zip(ids, lines):
            if i in seen:
                raise MissionError(f"{path}:{number}: {what} id {i} again (first on line {seen[i]})")
            seen[i] = number
    else:
        ids = list(range(1, len(positions) + 1))
    return Spots(np.array(positions, dtype=float), np.array(ids, dtype=int), str(path),
                 f"{len(positions)} {what}s")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def grid(count: int, spacing_m: float, centre_xy, what: str = "home") -> Spots:
    """`count` spots on a square grid of `spacing_m`, z = 0: columns =
    ceil(sqrt(count)), rows as many as needed, filled row by row (south to
    north, west to east) with the last row's spots centred in it; the whole
    layout centred on `centre_xy` (the formation's start centroid). Ids
    1..count in that order."""
    if count < 1:
        raise MissionError(f"a {what} grid needs at least one spot, got {count}")
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise MissionError(f"grid:{spacing_m:g}: the spacing must be a positive number of metres")
    cols = math.ceil(math.sqrt(count))
    rows = math.ceil(count / cols)
    points = []
    for r in range(rows):
        in_row = min(cols, count - r * cols)
        offset = (cols - in_row) / 2.0
        for c in range(in_row):
            points.append(((c + offset) * spacing_m, r * spacing_m, 0.0))
    xyz = np.array(points, dtype=float)
    xyz[:, 0] += float(centre_xy[0]) - (cols - 1) * spacing_m / 2.0
    xyz[:, 1] += float(centre_xy[1]) - (rows - 1) * spacing_m / 2.0
    return Spots(xyz, np.arange(1, count + 1), f"grid:{spacing_m:g}",
                 f"{rows} x {cols} grid, {spacing_m:g} m, centred at "
                 f"({float(centre_xy[0]):.1f}, {float(centre_xy[1]):.1f})")


def from_array(positions_enu, ids=None, source: str = "array", what: str = "home") -> Spots:
    """Spots from an (H, 2) or (H, 3) array, ENU metres (e.g. the vehicles'
    HOME_POSITIONs); ids default to 1..H."""
    try:
        a = np.asarray(positions_enu, dtype=float)
    except (TypeError, ValueError):
        a = np.empty(0)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise MissionError(f"{what}s: expected an (H, 2) or (H, 3) array of ENU metres, got "
                           f"{np.shape(a) if a.size else positions_enu!r}")
    if a.shape[1] == 2:
        a = np.column_stack([a, np.zeros(len(a))])
    bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
    if bad.size:
        raise MissionError(f"{what}s: {what} {bad[0] + 1} is not finite: {a[bad[0]].tolist()}")
    low = np.flatnonzero(a[:, 2] < 0)
    if low.size:
        raise MissionError(f"{what}s: {what} {low[0] + 1} has z = {a[low[0], 2]:g} m, below the "
                           f"ground (z = 0)")
    ids = np.arange(1, len(a) + 1) if ids is None else np.asarray(ids, dtype=int)
    if ids.shape != (len(a),) or len(set(ids.tolist())) != len(a):
        raise MissionError(f"{what}s: need {len(a)} distinct ids, got {ids.tolist()}")
    return Spots(a.copy(), ids, source, f"{len(a)} {what}s")


def parse(spec, count: int, centre_xy, what: str = "home") -> Spots:
    """Spots from a command-line or API value: ``grid:SPACING``, a CSV path,
    an array, or Spots as they are."""
    if isinstance(spec, Spots):
        return spec
    if isinstance(spec, (str, FilePath)):
        text = str(spec)
        if text.startswith("grid:"):
            value = text[len("grid:"):]
            try:
                spacing = float(value)
            except ValueError:
                raise MissionError(f"{text}: expected grid:SPACING with SPACING in metres, got "
                                   f"{value!r}") from None
            return grid(count, spacing, centre_xy, what)
        return read_csv(text, what)
    return from_array(spec, what=what)


def check(spots: Spots, count: int, required_m: float, what: str = "home",
          exact: bool = True) -> None:
    """Refuse spots a mission cannot use: fewer than `count` (or more, when
    `exact`), or two closer than `required_m` = 2 (delta + epsilon)
    horizontally (Chebyshev: the larger of |dx| and |dy|)."""
    n = len(spots)
    if n < count or (exact and n != count):
        raise MissionError(f"{spots.source}: {count} agents need {count} {what}s, "
                           f"{'only ' if n < count else ''}{n} given")
    if n < 2:
        return
    from scipy.spatial import cKDTree

    xy = spots.positions_enu[:, :2]
    distance, index = cKDTree(xy).query(xy, k=2, p=np.inf)
    i = int(np.argmin(distance[:, 1]))
    j = int(index[i, 1] if index[i, 1] != i else index[i, 0])  # a duplicate may come first
    d = float(distance[i, 1])
    a, b = sorted((int(spots.ids[i]), int(spots.ids[j])))
    if d == 0.0:
        raise MissionError(f"{spots.source}: {what}s {a} and {b} are at the same place "
                           f"({xy[i, 0]:g}, {xy[i, 1]:g})")
    if d <= required_m:
        raise MissionError(f"{spots.source}: {what}s {a} and {b} are {d:.3g} m apart (Chebyshev, "
                           f"horizontal), not more than 2 (delta + epsilon) = {required_m:g} m")
