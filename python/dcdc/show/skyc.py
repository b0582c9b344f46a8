"""Skybrush compiled shows (.skyc): writer and reader (docs/shows.md, ".skyc").

A .skyc file is a zip archive holding ``show.json`` (the show specification,
version 1). What dcdc reads and writes of it:

    {"version": 1,
     "environment": {"type": "outdoor",
                     "location": {"origin": [lon, lat, amsl], "orientation": deg}},
     "meta": {"title": ..., "sources": [...], "dcdc": {...}},
     "swarm": {"drones": [{"type": "generic", "settings": {
         "name": "agent-1", "home": [x, y, z], "landAt": [x, y, z],
         "trajectory": {"version": 1, "takeoffTime": s, "landingTime": s,
                        "points": [[t, [x, y, z], [[cx, cy, cz], ...]], ...]}}}]}}

A trajectory's points are keyframes: the first is the start point (no
control points); each next one ends a segment, a Bézier curve from the
previous point through its control points to it (none: a straight line; one:
quadratic; two: cubic). Keyframe times are relative to the takeoff time.
The show's coordinates are local, metres, x east, y north, z up, from the
origin (``location``: longitude, latitude and altitude of the origin; its
``orientation`` the heading of the x axis in degrees from north, 90 for east).

Reading follows the Skybrush server's own rules (flockwave's
TrajectorySpecification): segment durations are rounded to milliseconds,
a duration that rounds to zero is time standing still; a segment may last
at most 65.535 s (the binary show format's 16-bit milliseconds; Skybrush
splits longer ones, dcdc refuses them so the file says what flies). Every
problem is a ShowError naming the file, the drone and the keyframe.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..jsonsafe import jsonable
from .curves import MAX_DEGREE, Drone, Show, ShowError, elevate
from .fit import MAX_SEGMENT_S

SHOW_JSON = "show.json"


def _round(x: float, digits: int = 3) -> float:
    return float(round(float(x), digits))


def _vec(p) -> list[float]:
    return [_round(v) for v in p]


def trajectory_json(drone: Drone) -> dict[str, Any]:
    """One drone's version-1 trajectory: keyframes relative to its take-off."""
    takeoff = drone.takeoff_s if drone.takeoff_s is not None else drone.start_s
    points = [[_round(drone.times[0] - takeoff), _vec(drone.first_point), []]]
    for k in range(len(drone.control)):
        c = drone.control[k]
        points.append([_round(drone.times[k + 1] - takeoff), _vec(c[-1]),
                       [_vec(p) for p in c[1:-1]] if drone.degree > 1 else []])
    return {"version": 1, "points": points, "takeoffTime": _round(takeoff),
            "landingTime": _round(drone.end_s)}


def show_json(show: Show, extra_meta: dict[str, Any] | None = None) -> dict[str, Any]:
    drones = []
    for d in show.drones:
        if d.degree > 3:
            raise ShowError(f"drone {d.name}: .skyc segments are Bézier curves of degree 3 at "
                            f"most, this one has degree {d.degree}")
        settings: dict[str, Any] = {"name": d.name, "trajectory": trajectory_json(d)}
        if d.home is not None:
            settings["home"] = _vec(d.home)
        if d.land_at is not None:
            settings["landAt"] = _vec(d.land_at)
        drones.append({"type": "generic", "settings": settings})
    environment: dict[str, Any] = {"type": "outdoor"}
    if show.origin:
        o = show.origin
        environment["location"] = {"origin": [o["lon_deg"], o["lat_deg"], o.get("amsl_m", 0.0)],
                                   "orientation": o.get("orientation_deg", 90.0)}
    meta = dict(show.meta)
    if extra_meta:
        meta.update(extra_meta)
    return {"version": 1, "environment": environment, "meta": jsonable(meta),
            "swarm": {"drones": drones}}


def write_skyc(show: Show, path: str | FilePath, extra_meta: dict[str, Any] | None = None) -> int:
    """Write `show` (Bézier segments of degree <= 3) as a .skyc file; returns
    its size in bytes. No light program is written (a dcdc show has none)."""
    path = FilePath(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(show_json(show, extra_meta), separators=(",", ":"), allow_nan=False)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(SHOW_JSON, text)
    return path.stat().st_size


# ------------------------------------------------------------------ reading

def read_skyc(path: str | FilePath) -> Show:
    """The show in a .skyc file (or a bare show.json). Raises ShowError."""
    path = FilePath(path)
    where = str(path)
    if path.suffix.lower() == ".json":
        try:
            text = path.read_text()
        except OSError as e:
            raise ShowError(f"{where}: cannot be read ({e.strerror})") from None
    else:
        if not zipfile.is_zipfile(path):
            raise ShowError(f"{where}: not a .skyc file (not a zip archive)")
        try:
            with zipfile.ZipFile(path) as z:
                if SHOW_JSON not in z.namelist():
                    raise ShowError(f"{where}: no {SHOW_JSON} in the archive (it holds "
                                    f"{', '.join(z.namelist()[:5]) or 'nothing'})")
                text = z.read(SHOW_JSON).decode("utf-8")
        except (zipfile.BadZipFile, UnicodeDecodeError, OSError) as e:
            raise ShowError(f"{where}: cannot read {SHOW_JSON} ({e})") from None
    try:
        data = _loads(text)
    except json.JSONDecodeError as e:
        raise ShowError(f"{where}: {SHOW_JSON} is not JSON ({e.msg} at line {e.lineno})") from None
    return parse_show(data, where)


def _loads(text: str) -> Any:
    """JSON, with orjson when it is installed (a large show parses several
    times faster); what orjson refuses (NaN, for one) json reads, so that
    the checks below name it."""
    try:
        import orjson
    except ImportError:  # pragma: no cover - orjson is optional (the "shows" extra)
        return json.loads(text)
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


def parse_show(data: Any, where: str = "show.json") -> Show:
    if not isinstance(data, dict):
        raise ShowError(f"{where}: the show specification must be a JSON object")
    if data.get("version") != 1:
        raise ShowError(f"{where}: show specification version {data.get('version')!r}, dcdc "
                        f"reads version 1")
    swarm = data.get("swarm")
    drones = swarm.get("drones") if isinstance(swarm, dict) else None
    if not isinstance(drones, list) or not drones:
        raise ShowError(f"{where}: no drones (swarm.drones is missing or empty)")
    out = [_drone(spec, k, where) for k, spec in enumerate(drones)]
    origin = None
    location = (data.get("environment") or {}).get("location") if isinstance(
        data.get("environment"), dict) else None
    if isinstance(location, dict) and isinstance(location.get("origin"), list):
        o = location["origin"]
        if len(o) >= 2 and all(_finite(v) for v in o):
            origin = {"lon_deg": float(o[0]), "lat_deg": float(o[1]),
                      "amsl_m": float(o[2]) if len(o) > 2 and o[2] is not None else 0.0,
                      "orientation_deg": float(location.get("orientation", 0.0) or 0.0)}
    meta = data.get("meta") if isinstance(data.get("meta"), dict) else {}
    return Show(out, origin=origin, meta=meta, source=where)


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _point(value, what: str) -> np.ndarray:
    if not (isinstance(value, (list, tuple)) and len(value) == 3 and all(_finite(v) for v in value)):
        raise ShowError(f"{what}: expected [x, y, z] of finite numbers, got {value!r}"[:300])
    return np.array(value, dtype=float)


def _drone(spec: Any, k: int, where: str) -> Drone:
    settings = spec.get("settings") if isinstance(spec, dict) else None
    if not isinstance(settings, dict):
        raise ShowError(f"{where}: drone {k + 1}: no settings")
    name = str(settings.get("name") or f"drone {k + 1}")
    label = f"{where}: drone {k + 1} ({name})"
    trajectory = settings.get("trajectory")
    if not isinstance(trajectory, dict):
        raise ShowError(f"{label}: no trajectory")
    if trajectory.get("version") != 1:
        raise ShowError(f"{label}: trajectory version {trajectory.get('version')!r}, dcdc reads "
                        f"version 1")
    points = trajectory.get("points")
    if not isinstance(points, list) or not points:
        raise ShowError(f"{label}: empty trajectory (no keyframes)")
    takeoff = trajectory.get("takeoffTime", 0.0)
    if takeoff is None:
        takeoff = 0.0
    if not _finite(takeoff):
        raise ShowError(f"{label}: takeoffTime {takeoff!r} is not a finite number")
    fast = _regular(points, float(takeoff))
    if fast is not None:
        t_abs, segs = fast
        return _finish(name, t_abs, segs, settings, label)
    times, ends, controls = [], [], []
    prev_t = None
    for j, kf in enumerate(points):
        at = f"{label}, keyframe {j + 1}"
        if not (isinstance(kf, (list, tuple)) and len(kf) == 3):
            raise ShowError(f"{at}: expected [t, [x, y, z], [control points]], got {kf!r}"[:300])
        t, p, c = kf
        if not _finite(t):
            raise ShowError(f"{at}: time {t!r} is not a finite number")
        p = _point(p, f"{at}: point")
        if not isinstance(c, (list, tuple)):
            raise ShowError(f"{at}: control points must be a list, got {c!r}"[:300])
        cs = [_point(q, f"{at}: control point {i + 1}") for i, q in enumerate(c)]
        if prev_t is None:
            if cs:
                raise ShowError(f"{at}: the first keyframe must have no control points")
        else:
            dt = round(float(t) - prev_t, 3)
            if dt < 0:
                raise ShowError(f"{at}: time goes backwards ({float(t):g} s after {prev_t:g} s)")
            if dt == 0:
                raise ShowError(f"{at}: time stands still at t = {float(t):g} s (a zero-length "
                                f"segment)")
            if dt > MAX_SEGMENT_S:
                raise ShowError(f"{at}: a segment of {dt:g} s, longer than the format's "
                                f"{MAX_SEGMENT_S} s")
            if len(cs) + 1 > MAX_DEGREE:
                raise ShowError(f"{at}: {len(cs)} control points (degree {len(cs) + 1}); dcdc "
                                f"reads Bézier segments of degree {MAX_DEGREE} at most")
            controls.append(cs)
        times.append(float(t))
        ends.append(p)
        prev_t = float(t)
    t_abs = float(takeoff) + np.array(times)
    if len(ends) == 1:  # a drone that never moves: one still segment of 1 s
        t_abs = np.r_[t_abs, t_abs[0] + 1.0]
        controls = [[]]
        ends.append(ends[0])
    degree = max(1, max(len(c) + 1 for c in controls))
    segs = np.stack([elevate(np.stack([ends[i], *controls[i], ends[i + 1]])[None], degree)[0]
                     for i in range(len(controls))])
    return _finish(name, t_abs, segs, settings, label)


def _regular(points: list, takeoff: float):
    """The fast path for a well-formed trajectory whose segments all have
    the same number of control points: (absolute knots, control points), or
    None (then the keyframe-by-keyframe reader runs and names the problem)."""
    if len(points) < 2:
        return None
    try:
        if any(len(kf) != 3 for kf in points) or points[0][2]:
            return None
        counts = {len(kf[2]) for kf in points[1:]}
        if len(counts) != 1:
            return None
        (m,) = counts
        if m + 1 > MAX_DEGREE:
            return None
        t = np.array([kf[0] for kf in points], dtype=float)
        ends = np.array([kf[1] for kf in points], dtype=float)
        inner = np.array([kf[2] for kf in points[1:]], dtype=float).reshape(len(points) - 1, m, 3)
    except (TypeError, ValueError):
        return None
    if ends.shape != (len(points), 3) or not (np.isfinite(t).all() and np.isfinite(ends).all()
                                              and np.isfinite(inner).all()):
        return None
    dt = np.round(np.diff(t), 3)
    if dt.min() <= 0 or dt.max() > MAX_SEGMENT_S:
        return None
    segs = np.concatenate([ends[:-1, None], inner, ends[1:, None]], axis=1)
    return takeoff + t, elevate(segs, max(1, m + 1))


def _finish(name: str, t_abs: np.ndarray, segs: np.ndarray, settings: dict, label: str) -> Drone:
    home = settings.get("home")
    land = settings.get("landAt")
    home = _point(home, f"{label}: home") if home is not None else None
    land = _point(land, f"{label}: landAt") if land is not None else None
    return Drone(name, t_abs, segs, home, land, float(t_abs[0]))
