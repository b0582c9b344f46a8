"""Obstacles, windows and geofences: the geometry behind a scenario's
``[[obstacles]]`` and ``[geofence]`` (docs/scenario.md, docs/safety.md).

Every obstacle becomes a union of convex pieces, and every piece a set of
directions y (|y|_1 = 1) with their support values h = max over the piece of
y . x: the Chebyshev distance from a point p to the piece is then
max_k (y_k . p - h_k) (cpp/include/dcdc/obstacles.hpp, O1), exactly, because
the directions are the face normals of the piece grown by a cube (its own
faces, the axes, and its edges crossed with the axes). A wall with windows
is its slab minus the windows' prisms, cut into convex pieces: for each
window, one edge whose outer side the piece lies on. A geofence is one
convex keep-in region, kept as its faces.

Walls are infinite in their plane unless given a ``width`` and ``height``;
they are clipped at CLIP_M from their point, far beyond any plan.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from . import _core

CLIP_M = 1e5
# A wall's windows may cut it into at most this many pieces (the product of
# their edge counts).
MAX_PIECES = 4096
_TOL = 1e-7


class GeometryError(ValueError):
    """Geometry that cannot be used (the scenario loader adds file and line)."""


@dataclass
class Piece:
    """One convex piece: ``directions`` (K, 3), |y|_1 = 1, ``support`` (K,)
    in metres, ``vertices`` (V, 3) and ``faces`` (index loops into vertices)."""

    directions: np.ndarray
    support: np.ndarray
    vertices: np.ndarray
    faces: list[list[int]]

    def core(self) -> Any:
        return _core.ConvexPiece(np.ascontiguousarray(self.directions.T), self.support)


def _unit_rows(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.linalg.norm(a, axis=1)
    return a / norm[:, None], b / norm


def piece_from_halfspaces(a: np.ndarray, b: np.ndarray) -> Piece | None:
    """The convex set {x : a x <= b} (a bounded one), or None when it is
    empty. Vertices by intersecting every three planes; directions as above."""
    a, b = _unit_rows(np.asarray(a, float), np.asarray(b, float))
    scale = max(1.0, float(np.abs(b).max()))
    vertices: list[np.ndarray] = []
    planes: list[frozenset[int]] = []
    for triple in itertools.combinations(range(len(a)), 3):
        m = a[list(triple)]
        if abs(np.linalg.det(m)) < 1e-9:
            continue
        v = np.linalg.solve(m, b[list(triple)])
        if np.all(a @ v <= b + _TOL * scale):
            on = frozenset(np.flatnonzero(np.abs(a @ v - b) <= _TOL * scale).tolist())
            for k, w in enumerate(vertices):
                if np.abs(w - v).max() <= _TOL * scale:
                    planes[k] = planes[k] | on
                    break
            else:
                vertices.append(v)
                planes.append(on)
    if not vertices:
        return None
    points = np.array(vertices)
    edges = [(i, j) for i, j in itertools.combinations(range(len(points)), 2)
             if len(planes[i] & planes[j]) >= 2]
    faces = []
    for m in range(len(a)):
        loop = [k for k in range(len(points)) if m in planes[k]]
        if len(loop) >= 3:
            faces.append(_ordered(points, loop, a[m]))
    return _piece(points, a, edges, faces)


def _ordered(points: np.ndarray, loop: list[int], normal: np.ndarray) -> list[int]:
    """The vertices of one face, in order around it."""
    centre = points[loop].mean(axis=0)
    u = points[loop[0]] - centre
    if np.linalg.norm(u) == 0:
        return loop
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    angles = [np.arctan2((points[k] - centre) @ v, (points[k] - centre) @ u) for k in loop]
    return [loop[k] for k in np.argsort(angles)]


def _piece(points: np.ndarray, normals: np.ndarray, edges, faces) -> Piece:
    candidates = [n for n in normals] + [s * e for e in np.eye(3) for s in (1.0, -1.0)]
    for i, j in edges:
        u = points[j] - points[i]
        for e in np.eye(3):
            y = np.cross(u, e)
            if np.abs(y).sum() > 1e-9 * max(1.0, np.abs(u).sum()):
                candidates += [y, -y]
    directions = np.array([y / np.abs(y).sum() for y in candidates])
    directions = np.unique(np.round(directions, 12), axis=0)
    support = (points @ directions.T).max(axis=0)
    return Piece(directions, support, points, faces)


def piece_from_vertices(vertices: np.ndarray) -> Piece:
    """The convex hull of points (a polytope obstacle)."""
    from scipy.spatial import ConvexHull, QhullError

    points = np.asarray(vertices, float)
    if len(points) < 4:
        raise GeometryError(f"a polytope needs at least 4 vertices, got {len(points)}")
    try:
        hull = ConvexHull(points)
    except QhullError:
        raise GeometryError("the vertices span no volume (all on one plane or line)") from None
    a, b = hull.equations[:, :3], -hull.equations[:, 3]
    piece = piece_from_halfspaces(a, b)
    if piece is None:  # pragma: no cover - a hull is never empty
        raise GeometryError("the vertices span no volume")
    return piece


def _box_halfspaces(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    eye = np.eye(3)
    return np.vstack([eye, -eye]), np.concatenate([np.asarray(hi, float), -np.asarray(lo, float)])


def _wall_frame(normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normal n, the wall's horizontal axis u and its other axis v
    (up, for a vertical wall); a horizontal wall has u = east."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    u = np.cross([0.0, 0.0, 1.0], n)
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([1.0, 0.0, 0.0])
    return n, u, np.cross(n, u)


def _convex_polygon(q: np.ndarray, what: str) -> np.ndarray:
    """2-D points of a convex polygon, counter-clockwise; GeometryError if not convex."""
    if len(q) < 3:
        raise GeometryError(f"{what} needs at least 3 corners, got {len(q)}")
    centre = q.mean(axis=0)
    order = np.argsort(np.arctan2(q[:, 1] - centre[1], q[:, 0] - centre[0]))
    q = q[order]
    area = 0.5 * np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1])
    if area <= 1e-9:
        raise GeometryError(f"{what} has no area")
    for k in range(len(q)):
        a, b, c = q[k], q[(k + 1) % len(q)], q[(k + 2) % len(q)]
        if (b - a)[0] * (c - b)[1] - (b - a)[1] * (c - b)[0] < -1e-9:
            raise GeometryError(f"{what} is not convex (corner {tuple(np.round(b, 3))})")
    return q


def _edges2(q: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Outward unit normals n and offsets c of a CCW polygon's edges: inside is n . q <= c."""
    out = []
    for k in range(len(q)):
        d = q[(k + 1) % len(q)] - q[k]
        n = np.array([d[1], -d[0]]) / np.linalg.norm(d)
        out.append((n, float(n @ q[k])))
    return out


@dataclass
class Obstacle:
    """One scenario obstacle: ``index`` in the file, ``kind`` (box,
    polytope, wall), its pieces, active times (None: always), its bounding
    box, and for walls the window polygons (3-D corner loops) and the fit's
    window prisms."""

    index: int
    kind: str
    name: str
    pieces: list[Piece]
    active: tuple[float, float] | None
    lower: np.ndarray
    upper: np.ndarray
    windows: list[np.ndarray] = field(default_factory=list)
    wall: dict[str, Any] | None = None

    def core(self) -> Any:
        o = _core.Obstacle()
        o.pieces = [p.core() for p in self.pieces]
        if self.active is not None:
            o.t_begin, o.t_end = self.active
        o.lower, o.upper = self.lower, self.upper
        return o

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Chebyshev distance from each point (..., 3) to the obstacle (m;
        negative inside): the smallest over pieces of max_k (y_k . p - h_k)."""
        points = np.asarray(points, float)
        best = np.full(points.shape[:-1], np.inf)
        for piece in self.pieces:
            best = np.minimum(best, (points @ piece.directions.T - piece.support).max(axis=-1))
        return best

    def active_at(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        if self.active is None:
            return np.ones(t.shape, bool)
        return (t >= self.active[0]) & (t <= self.active[1])

    def describe(self) -> str:
        label = f" '{self.name}'" if self.name else ""
        when = f", active {self.active[0]:g}-{self.active[1]:g} s" if self.active else ""
        windows = f", {len(self.windows)} window(s)" if self.windows else ""
        return f"obstacle {self.index}{label} ({self.kind}{windows}{when})"


@dataclass
class Geofence:
    """The keep-in region: faces y . x <= h (|y|_1 = 1) and its vertices."""

    directions: np.ndarray
    support: np.ndarray
    piece: Piece

    def core(self) -> Any:
        g = _core.Geofence()
        g.region = _core.ConvexPiece(np.ascontiguousarray(self.directions.T), self.support)
        return g

    def depth(self, points: np.ndarray) -> np.ndarray:
        """How far each point (..., 3) is inside (m; negative outside)."""
        return (self.support - np.asarray(points, float) @ self.directions.T).min(axis=-1)


def _l1_faces(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.abs(a).sum(axis=1)
    return a / norm[:, None], b / norm


def build_obstacle(index: int, spec: dict[str, Any]) -> Obstacle:
    """An Obstacle from a normalised [[obstacles]] table (see scenario.py)."""
    kind = spec["type"]
    windows: list[np.ndarray] = []
    wall = None
    if kind == "box":
        pieces = [piece_from_halfspaces(*_box_halfspaces(spec["min"], spec["max"]))]
    elif kind == "polytope":
        pieces = [piece_from_vertices(np.array(spec["vertices"], float))]
    elif kind == "wall":
        pieces, windows, wall = _wall(spec)
    else:  # the loader checks the type
        raise GeometryError(f"unknown obstacle type {kind!r}")
    pieces = [p for p in pieces if p is not None]
    if not pieces:
        raise GeometryError("the obstacle is empty (its windows cut all of it away)")
    lower = np.min([p.vertices.min(axis=0) for p in pieces], axis=0)
    upper = np.max([p.vertices.max(axis=0) for p in pieces], axis=0)
    active = tuple(spec["active"]) if "active" in spec else None
    return Obstacle(index, kind, spec.get("name", ""), pieces, active, lower, upper, windows, wall)


def _wall(spec: dict[str, Any]):
    point = np.array(spec["point"], float)
    n, u, v = _wall_frame(spec["normal"])
    half = spec["thickness"] / 2.0
    half_u = spec["width"] / 2.0 if "width" in spec else CLIP_M
    half_v = spec["height"] / 2.0 if "height" in spec else CLIP_M
    base_a = np.array([n, -n, u, -u, v, -v])
    base_b = base_a @ point + np.array([half, half, half_u, half_u, half_v, half_v])
    polygons = []
    for k, window in enumerate(spec.get("windows", [])):
        what = f"window {k}"
        if "polygon" in window:
            corners = np.array(window["polygon"], float) - point
            q = np.column_stack([corners @ u, corners @ v])
        else:
            c = np.array(window["center"], float) - point
            cu, cv = c @ u, c @ v
            w, h = window["width"] / 2.0, window["height"] / 2.0
            q = np.array([[cu - w, cv - h], [cu + w, cv - h], [cu + w, cv + h], [cu - w, cv + h]])
        q = _convex_polygon(q, what)
        if np.any(np.abs(q[:, 0]) > half_u + 1e-9) or np.any(np.abs(q[:, 1]) > half_v + 1e-9):
            raise GeometryError(f"{what} reaches beyond the wall's width or height")
        polygons.append(q)
    count = int(np.prod([len(q) for q in polygons])) if polygons else 1
    if count > MAX_PIECES:
        raise GeometryError(f"its windows cut it into {count} pieces, more than {MAX_PIECES}: "
                            "use fewer windows or corners")
    edge_sets = [_edges2(q) for q in polygons]
    pieces = []
    for choice in itertools.product(*edge_sets):
        # Outside each chosen edge: n2 . q >= c, i.e. -(n2 . (u, v)) . (x - point) <= -c.
        extra_a = [-(e[0] * u + e[1] * v) for e, _ in choice]
        extra_b = [-(c + (e[0] * u + e[1] * v) @ point) for e, c in choice]
        a = np.vstack([base_a] + extra_a) if extra_a else base_a
        b = np.concatenate([base_b, extra_b]) if extra_b else base_b
        pieces.append(piece_from_halfspaces(a, b))
    loops = [point + np.outer(q[:, 0], u) + np.outer(q[:, 1], v) for q in polygons]
    # The fit's ways through: the windows' prisms (inside a . x <= h), and
    # beyond each edge of a finite wall (a vehicle there passes beside it).
    prisms = []
    for q in polygons:
        rows = [(e[0] * u + e[1] * v, c + (e[0] * u + e[1] * v) @ point) for e, c in _edges2(q)]
        a, b = _l1_faces(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]))
        prisms.append((a, b))
    for axis, half_size in ((u, half_u), (v, half_v)):
        if half_size < CLIP_M:
            for sign in (1.0, -1.0):
                # beyond: sign axis . x >= sign axis . point + half, i.e. -sign axis . x <= ...
                a, b = _l1_faces(np.array([-sign * axis]), np.array([-(sign * axis @ point + half_size)]))
                prisms.append((a, b))
    wall = {"point": point, "normal": n, "u": u, "v": v, "half_thickness": half, "prisms": prisms,
            "half_width": half_u, "half_height": half_v}
    return pieces, loops, wall


def build_geofence(spec: dict[str, Any]) -> Geofence:
    """A Geofence from a normalised [geofence] table."""
    if "polygon" in spec:
        q = _convex_polygon(np.array(spec["polygon"], float), "the geofence polygon")
        edges = _edges2(q)
        a = np.array([[e[0], e[1], 0.0] for e, _ in edges] + [[0, 0, 1.0], [0, 0, -1.0]])
        b = np.array([c for _, c in edges] + [spec["ceiling"], -spec["floor"]])
    else:
        a, b = _box_halfspaces(spec["min"], spec["max"])
    piece = piece_from_halfspaces(a, b)
    if piece is None:
        raise GeometryError("the geofence is empty")
    directions, support = _l1_faces(a, b)
    return Geofence(directions, support, piece)


# ------------------------------------------------------------------ the fit

def clearance_terms(obstacles: Sequence[Obstacle], geofence: Geofence | None, positions, times,
                    margin_m: float, weight: float, dt_s: float, reach_m,
                    ramp_m: float = 3.0) -> list[Any]:
    """The fit's ClearanceTerms (cpp/include/dcdc/fit.hpp) for a scenario's
    obstacles and geofence. positions (T, N, 3): the desired positions of the
    fit's start at `times` (T,), which pick the samples the penalty needs: an
    agent within reach_m (3,: how far the fit may move it on each axis) of
    needing its margin.
    A wall with windows asks each agent inside its slab (grown by the margin
    and a ramp of ramp_m) to be inside one window, by its margin; other
    obstacles ask the agent to stay its margin away; the geofence, its margin
    inside."""
    positions = np.asarray(positions, float)
    times = np.asarray(times, float)
    reach = np.broadcast_to(np.asarray(reach_m, float), (3,))
    terms = []

    def term(keep: np.ndarray, pieces, inside: bool, gate=None) -> None:
        t_index, agents = np.nonzero(keep)
        if t_index.size == 0:
            return
        c = _core.ClearanceTerm()
        c.inside = inside
        c.pieces = pieces
        if gate is not None:
            c.gate_normal, c.gate_offset_m, c.gate_half_m, c.gate_ramp_m = gate
        c.margin_m = margin_m
        c.agents = agents.tolist()
        c.times = times[t_index].tolist()
        c.weight = weight
        c.dt_s = dt_s
        terms.append(c)

    for o in obstacles:
        active = o.active_at(times)[:, None]
        if o.kind == "wall" and o.windows:
            w = o.wall
            across = np.abs((positions - w["point"]) @ w["normal"])
            half = w["half_thickness"] + margin_m
            keep = active & (across < half + ramp_m + np.abs(w["normal"]) @ reach)
            prisms = [_core.ConvexPiece(np.ascontiguousarray(a.T), b) for a, b in w["prisms"]]
            term(keep, prisms, True, (w["normal"], float(w["normal"] @ w["point"]), half, ramp_m))
        else:
            keep = active & (o.distance(positions) < margin_m + reach.max())
            term(keep, [p.core() for p in o.pieces], False)
    if geofence is not None:
        # Near some face, by what the fit can move along it.
        slack = geofence.support - positions @ geofence.directions.T  # (T, N, faces)
        keep = (slack < margin_m + np.abs(geofence.directions) @ reach).any(axis=-1)
        term(keep, [geofence.core().region], True)
    return terms


def certificate_lines(cert: dict[str, Any], obstacles: Sequence[Obstacle], fenced: bool) -> list[str]:
    """The plan certificate's obstacle and geofence lines, for `dcdc certify`
    and `dcdc run` (empty when the scenario has neither)."""
    lines = []
    margin = cert["delta_m"] + cert["epsilon_m"]
    if obstacles:
        bound = cert["obstacle_clearance_lower_bound_m"]
        if bound is None:
            lines.append(f"  obstacles: {len(obstacles)}, none active during the plan")
        else:
            worst = obstacles[cert["worst_obstacle"]]
            lines.append(
                f"  obstacles: {'clear' if cert['obstacles_ok'] else 'NOT CLEAR'}: every vehicle's box "
                f"stays >= {bound:.4f} m beyond delta + epsilon = {margin:g} m from {len(obstacles)} "
                f"obstacle(s); nearest: agent {cert['worst_obstacle_agent']} and {worst.describe()} "
                f"near t = {cert['worst_obstacle_time_s']:.2f} s (sampled {cert['obstacle_sampled_min_m']:.4f} m)")
    if fenced:
        depth = cert["geofence_clearance_lower_bound_m"]
        lines.append(
            f"  geofence: {'inside' if cert['geofence_ok'] else 'BREACHED'}: every vehicle's box stays "
            f">= {depth:.4f} m inside beyond delta + epsilon; nearest the fence: agent "
            f"{cert['geofence_worst_agent']} near t = {cert['geofence_worst_time_s']:.2f} s")
    return lines


def flown_clearance(obstacles: Sequence[Obstacle], geofence: Geofence | None, t: np.ndarray,
                    positions: np.ndarray, agent_ids: Sequence[int], epsilon_m: float) -> dict[str, Any]:
    """What vehicles actually kept from the obstacles and the geofence, from
    sampled positions (T, N, 3) at times t (T,): the smallest Chebyshev
    distance from a vehicle's box (half-side epsilon) to an active obstacle
    (m; > 0: it touched none), and how far its box stayed inside the
    geofence. Between samples a vehicle moves up to its speed times the
    sample period: a measurement, not a proof (the plan certificate is the
    proof, for the desired positions)."""
    t = np.asarray(t, float)
    positions = np.asarray(positions, float)
    out: dict[str, Any] = {}
    if obstacles:
        best, where = np.inf, None
        for o in obstacles:
            active = o.active_at(t)
            if not active.any():
                continue
            gap = o.distance(positions[active]) - epsilon_m
            gap = np.where(np.isnan(gap), np.inf, gap)  # a flight's missing samples
            k = np.unravel_index(int(np.argmin(gap)), gap.shape)
            if gap[k] < best:
                best = float(gap[k])
                where = (o.index, int(agent_ids[k[1]]), float(t[active][k[0]]))
        out["min_obstacle_clearance_m"] = best if where else None
        out["min_obstacle_clearance_obstacle"] = where[0] if where else None
        out["min_obstacle_clearance_agent"] = where[1] if where else None
        out["min_obstacle_clearance_time_s"] = where[2] if where else None
        out["obstacles_clear"] = bool(where is None or best > 0)
    if geofence is not None:
        depth = geofence.depth(positions) - epsilon_m
        depth = np.where(np.isnan(depth), np.inf, depth)
        k = np.unravel_index(int(np.argmin(depth)), depth.shape)
        out["min_geofence_depth_m"] = float(depth[k])
        out["min_geofence_depth_agent"] = int(agent_ids[k[1]])
        out["min_geofence_depth_time_s"] = float(t[k[0]])
        out["inside_geofence"] = bool(depth[k] > 0)
    return out


def drawing(obstacles: Sequence[Obstacle], geofence: Geofence | None, lower, upper) -> dict[str, Any]:
    """Faces (corner loops, metres) of every obstacle and of the geofence,
    clipped to the box [lower, upper] (walls are otherwise 200 km wide), for
    the report's 3-D view; each obstacle with its active times and windows."""
    box_a, box_b = _box_halfspaces(lower, upper)

    def faces(piece: Piece) -> list[list[list[float]]]:
        clipped = piece_from_halfspaces(np.vstack([piece.directions, box_a]),
                                        np.concatenate([piece.support, box_b]))
        if clipped is None:
            return []
        return [np.round(clipped.vertices[loop], 2).tolist() for loop in clipped.faces]

    out = {"obstacles": [], "geofence": None}
    for o in obstacles:
        out["obstacles"].append({
            "index": o.index, "label": o.describe(),
            "active": list(o.active) if o.active else None,
            "faces": [f for p in o.pieces for f in faces(p)],
            "windows": [np.round(w, 2).tolist() for w in o.windows]})
    if geofence is not None:
        out["geofence"] = faces(geofence.piece)
    return out


def plan_clearance(plan, times: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Each agent's Chebyshev distance to the nearest active obstacle (T, N),
    and its depth inside the geofence (T, N), of the plan's desired positions."""
    s = plan.scenario
    positions = plan.positions(times)
    nearest = None
    if s.obstacles:
        nearest = np.full(positions.shape[:2], np.inf)
        for o in s.obstacles:
            active = o.active_at(times)
            nearest[active] = np.minimum(nearest[active], o.distance(positions[active]))
    depth = s.geofence.depth(positions) if s.geofence is not None else None
    return nearest, depth
