"""The self-contained HTML report of an output folder (``dcdc report DIR``).

:func:`write_report` reads what the pipeline wrote into an output folder and
writes ``DIR/report.html`` and the PNG figures ``DIR/figures/*.png``. The
HTML opens from disk with no network: CSS and JavaScript are inline, the
figures are embedded as base64 data URIs and the animation's data as JSON.

Files read (only ``plan.npz`` is required):

* ``plan.npz``          the plan (:func:`dcdc.load_plan`)
* ``certificate.json``  the plan certificate (``plan.certify()``)
* ``bounds.json``       ``{"certificate": certify_bounds(...), "alpha_min": alpha_min(...)}``
* ``simulation.npz``    a simulation result (:func:`dcdc.load_result`)
* ``flight.npz``        a MAVLink flight log: ``t`` (T,) s, ``actual_enu`` and
  ``desired_enu`` (T, N, 3) ENU m, ``phase`` (T,) index into ``phases``
  (strings), ``agent_ids`` (N,), ``t_plan_start`` s (plan time is
  ``t - t_plan_start + plan.t0``; only rows of phase "plan" are drawn)
* ``summary.json``      the run summary (when no summary is passed)
* ``campaign.json``     a robustness campaign's aggregates (``dcdc campaign``), with
  its histograms ``figures/campaign_*.png``: the "Robustness campaign" section

See docs/report.md for what each section shows and how it is tested.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from .jsonsafe import jsonable
from .plan import Plan, load_plan, read_npz

# The animation keeps the file small: at most this many frames, and at most
# about this many drawn points (frames x agents) in total.
MAX_FRAMES = 600
POINT_BUDGET = 400_000
MAX_DRAWN_AGENTS = 2000
# Pairs closer than this multiple of the required distance are highlighted.
CLOSE_FACTOR = 1.5
MAX_CLOSE_PAIRS_PER_FRAME = 200
LAYER_COLORS = ["#e6550d", "#3182bd", "#31a354", "#756bb1", "#e7ba52", "#17becf", "#d6616b",
                "#8c6d31", "#bcbd22", "#ce6dbd"]


# ---------------------------------------------------------------- inputs

def _tracking_section(delta: float, prediction: dict | None, sim: dict | None,
                      flight: dict | None, plan) -> str:
    """delta assumed by the certificate, predicted on the vehicle profile
    before the flight, met by the simulation, and flown."""
    def cell(value):
        return "-" if value is None else f"{value:.3f} m" + (
            " (within)" if value <= delta else " (ABOVE delta)")

    p = (prediction or {}).get("prediction") or {}
    rows = {"delta assumed (the certificate's)": f"{delta:g} m",
            f"predicted on the '{p.get('profile', plan.scenario.profile().name)}' profile":
                cell(p.get("max_tracking_error_m")),
            "simulated (closed loop, matched start)": cell((sim or {}).get("max_tracking_error_m")),
            "flown (dcdc-sitl over MAVLink)": cell((flight or {}).get("max_tracking_error_m"))}
    if prediction:
        suggested = prediction.get("suggested_factor")
        rows["retiming factor needed"] = "none found up to x64" if suggested is None else f"x{suggested:g}"
        rows["retiming factor applied"] = f"x{prediction.get('applied_factor', 1.0):g}"
    rows["plan duration"] = f"{plan.tf - plan.t0:g} s"
    return ("<section id=\"tracking\"><h2>Tracking: delta assumed, predicted, flown</h2>"
            + _table(rows) + "</section>")


def _read_json(path: FilePath) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError as error:
        raise ValueError(f"{path}: not valid JSON: {error}") from None


class Flight:
    """The "plan" phase of a flight log, on the plan's clock."""

    def __init__(self, path: FilePath, plan: Plan):
        fields = read_npz(path, "flight log", ("t", "actual_enu", "desired_enu", "agent_ids"))
        t = np.asarray(fields["t"], dtype=float)
        rows = np.ones(t.size, dtype=bool)
        if "phase" in fields and "phases" in fields:
            names = [str(p) for p in fields["phases"]]
            if "plan" in names:
                rows = np.asarray(fields["phase"]) == names.index("plan")
        t_plan_start = float(fields["t_plan_start"]) if "t_plan_start" in fields else math.nan
        if not math.isfinite(t_plan_start):  # not recorded: the first row of the plan phase
            t_plan_start = float(t[rows][0]) if rows.any() else 0.0
        self.t = t[rows] - t_plan_start + plan.t0
        self.actual = np.asarray(fields["actual_enu"], dtype=float)[rows]
        self.desired = np.asarray(fields["desired_enu"], dtype=float)[rows]
        self.agent_ids = np.asarray(fields["agent_ids"]).astype(int)
        # actual_enu holds, at each setpoint tick, the latest telemetry received, so it lags by
        # up to a telemetry period. The bridge also logs each vehicle's time-stamped telemetry
        # (telemetry_ID: (S, 4) bridge time s, x, y, z ENU m); when every vehicle has it, the
        # actual positions are those samples interpolated at the ticks, as the bridge's own
        # tracking summary measures them (NaN outside a vehicle's samples).
        self.source = "per-tick log (actual_enu)"
        self.max_sample_error = None  # the bridge's definition, when the log has the telemetry
        keys = [f"telemetry_{i}" for i in self.agent_ids]
        if self.t.size and all(k in fields and np.asarray(fields[k]).ndim == 2 and len(fields[k]) >= 2
                               for k in keys):
            ticks = t[rows]
            actual = np.full_like(self.actual, np.nan)
            for n, key in enumerate(keys):
                tel = np.asarray(fields[key], dtype=float)
                tel = tel[np.argsort(tel[:, 0], kind="stable")]
                inside = (ticks >= tel[0, 0]) & (ticks <= tel[-1, 0])
                for axis in range(3):
                    actual[inside, n, axis] = np.interp(ticks[inside], tel[:, 0], tel[:, 1 + axis])
            self.actual = actual
            self.source = "time-stamped telemetry interpolated at the setpoint ticks"
            # The bridge's own number (dcdc.mavlink.tracking): every sample against
            # the plan at that sample's time, after the plan's first skip_s.
            if math.isfinite(t_plan_start) and "t_plan_start" in fields:
                from .mavlink import tracking

                end = float(fields["t_plan_end"]) if "t_plan_end" in fields else float(ticks[-1])
                skip = float(fields["skip_s"]) if "skip_s" in fields else 5.0
                lo, hi = tracking.window(plan, t_plan_start, end if math.isfinite(end) else
                                         float(ticks[-1]), skip)
                grid, desired = tracking.desired_grid(plan, len(keys))
                worst = 0.0
                for n, key in enumerate(keys):
                    _, err = tracking.sample_errors(np.asarray(fields[key], dtype=float), n,
                                                    t_plan_start, plan.t0, grid, desired, lo, hi)
                    if len(err):
                        worst = max(worst, float(err.max()))
                self.max_sample_error = worst

    def index_of(self, agent_id: int) -> int:
        hits = np.flatnonzero(self.agent_ids == agent_id)
        if hits.size == 0:
            raise ValueError(f"agent {agent_id} is not in the flight log")
        return int(hits[0])

    def tracking_error(self) -> np.ndarray:
        """(T, N) per-axis maximum |actual - desired|, m; NaN where telemetry was missing."""
        return np.abs(self.actual - self.desired).max(axis=2)


# ---------------------------------------------------------------- geometry

def closest_pairs(positions: np.ndarray, times: np.ndarray, agent_ids, k: int = 10) -> list[dict]:
    """The k pairs whose minimum Chebyshev distance over the time grid is
    smallest: [{pair: [id, id], min_distance_m, time_s}], closest first.

    Exact on the grid: a pair among the k closest at its worst time is among
    each member's k nearest neighbours there, so a k+1-nearest query per
    time (scipy's cKDTree, p = inf) finds it without testing all pairs.
    """
    from scipy.spatial import cKDTree

    n = positions.shape[1]
    if n < 2:
        return []
    q = min(n, k + 1)
    # Each pair's minimum so far, as arrays: pair key a * n + b (a < b), distance, time.
    keys, dists, when = np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    threshold = np.inf  # the k-th smallest pair minimum so far: nothing above it can rank
    for t, p in zip(times, positions):
        dist, idx = cKDTree(p).query(p, k=q, p=np.inf)
        rows, cols = np.nonzero(dist[:, 1:] <= threshold)
        other = idx[rows, cols + 1]
        keys = np.concatenate([keys, np.minimum(rows, other) * n + np.maximum(rows, other)])
        dists = np.concatenate([dists, dist[rows, cols + 1]])
        when = np.concatenate([when, np.full(rows.size, float(t))])
        # Keep each pair's first smallest distance (a stable sort keeps time order).
        order = np.lexsort((dists, keys))
        keys, dists, when = keys[order], dists[order], when[order]
        first = np.ones(keys.size, dtype=bool)
        first[1:] = keys[1:] != keys[:-1]
        keys, dists, when = keys[first], dists[first], when[first]
        if keys.size >= k:
            threshold = np.partition(dists, k - 1)[k - 1]
            keep = dists <= threshold
            keys, dists, when = keys[keep], dists[keep], when[keep]
    ranked = np.argsort(dists, kind="stable")[:k]
    return [{"pair": [int(agent_ids[keys[r] // n]), int(agent_ids[keys[r] % n])],
             "min_distance_m": float(dists[r]), "time_s": float(when[r])} for r in ranked]


def _close_pairs(p: np.ndarray, radius: float) -> list[list[int]]:
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(radius, p=np.inf, output_type="ndarray")
    if len(pairs) > MAX_CLOSE_PAIRS_PER_FRAME:
        d = np.abs(p[pairs[:, 0]] - p[pairs[:, 1]]).max(axis=1)
        pairs = pairs[np.argsort(d)[:MAX_CLOSE_PAIRS_PER_FRAME]]
    return pairs.tolist()


def animation_data(plan: Plan, required_m: float) -> dict[str, Any]:
    """Frames of desired positions (integer cm) for the 3-D view, the drawn
    agents, their layers, the path, and per frame the pairs (indices into the
    drawn agents) within CLOSE_FACTOR x required_m."""
    team = plan.scenario.team
    ids = list(team.agent_ids)
    n = len(ids)
    drawn = np.arange(n)
    if n > MAX_DRAWN_AGENTS:  # every k-th agent, but always the primary leaders
        leaders = [ids.index(i) for i in list(team.boundary_leaders) + [team.core_leader]]
        drawn = np.unique(np.concatenate([np.linspace(0, n - 1, MAX_DRAWN_AGENTS).round().astype(int),
                                          leaders]))
    frames = int(max(2, min(MAX_FRAMES, POINT_BUDGET // max(len(drawn), 1))))
    times = np.linspace(plan.t0, plan.tf, frames)
    pos = plan.positions(times)
    close = [_close_pairs(p[drawn], CLOSE_FACTOR * required_m) for p in pos]
    path = plan.deformation.path.evaluate(np.linspace(plan.t0, plan.tf, 200), 0)
    extra = {}
    if plan.scenario.obstacles or plan.scenario.geofence is not None:
        from .obstacles import drawing

        lo = np.minimum(pos.min(axis=(0, 1)), path.min(axis=0)) - 30.0
        hi = np.maximum(pos.max(axis=(0, 1)), path.max(axis=0)) + 30.0
        extra = drawing(plan.scenario.obstacles, plan.scenario.geofence, lo, hi)
    return {**extra,
        "t": np.round(times, 4).tolist(),
        "ids": [ids[i] for i in drawn],
        "layers": [int(team.layer(ids[i])) for i in drawn],
        "agents": n,
        "cm": np.round(pos[:, drawn, :] * 100).astype(np.int64).tolist(),
        "close": close,
        "close_m": CLOSE_FACTOR * required_m,
        "required_m": required_m,
        "path_cm": np.round(path * 100).astype(np.int64).tolist(),
        "colors": LAYER_COLORS,
    }


def overlay_frames(times: np.ndarray, drawn_ids: list[int], t: np.ndarray, positions: np.ndarray,
                   agent_ids) -> list | None:
    """Actual positions (T, N, 3) recorded at times t, interpolated linearly
    at the animation's frame times for the drawn agents, integer cm; None for
    a frame outside the recording and for an agent whose sample is missing
    (NaN); None altogether when an agent is not in the recording."""
    index = {int(i): k for k, i in enumerate(np.asarray(agent_ids).tolist())}
    if t.size < 2 or any(i not in index for i in drawn_ids):
        return None
    cols = [index[i] for i in drawn_ids]
    sub = positions[:, cols, :]
    inside = (times >= t[0]) & (times <= t[-1])
    k = np.clip(np.searchsorted(t, times) - 1, 0, t.size - 2)
    w = ((times - t[k]) / np.maximum(t[k + 1] - t[k], 1e-12))[:, None, None]
    cm = np.round(((1 - w) * sub[k] + w * sub[k + 1]) * 100)
    finite = np.all(np.isfinite(cm), axis=2)
    frames = np.where(finite[..., None], cm, 0).astype(np.int64).tolist()
    return [None if not ok else [p if good else None for p, good in zip(f, fin)]
            for f, fin, ok in zip(frames, finite.tolist(), inside)]


def team_svg(plan: Plan, width: int = 640, height: int = 480) -> str:
    """The team at its reference positions (x east, y north) as inline SVG:
    edges leader -> follower, agents colored by layer, labelled by id."""
    team = plan.scenario.team
    ids = list(team.agent_ids)
    refs = np.asarray(team.references, dtype=float)[:2].T  # (N, 2)
    lo, hi = refs.min(axis=0), refs.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    pad = 30
    scale = min((width - 2 * pad) / span[0], (height - 2 * pad) / span[1])
    centre = (lo + hi) / 2

    def xy(k: int) -> tuple[float, float]:
        x = width / 2 + (refs[k, 0] - centre[0]) * scale
        y = height / 2 - (refs[k, 1] - centre[1]) * scale
        return round(float(x), 1), round(float(y), 1)

    many = len(ids) > 300
    parts = [f'<svg viewBox="0 0 {width} {height}" '
             f'width="{width}" height="{height}" class="team">',
             '<defs><marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="5" '
             'markerHeight="5" orient="auto"><path d="M0,0 L10,5 L0,10 z" fill="#999"/></marker></defs>']
    edges = []
    index = {agent: k for k, agent in enumerate(ids)}
    for f in team.followers:
        for leader in team.leaders(f):
            (x1, y1), (x2, y2) = xy(index[leader]), xy(index[f])
            edges.append(f'<line x1="{x1}" y1="{y1}" x2="{x2}" y2="{y2}"'
                         + ("" if many else ' marker-end="url(#arrow)"') + "/>")
    parts.append('<g stroke="#999" stroke-width="0.8">' + "".join(edges) + "</g>")
    r = 2 if many else 9
    for k, i in enumerate(ids):
        x, y = xy(k)
        color = LAYER_COLORS[(team.layer(i) - 1) % len(LAYER_COLORS)]
        parts.append(f'<circle cx="{x}" cy="{y}" r="{r}" fill="{color}"><title>agent {i}, '
                     f'layer {team.layer(i)}</title></circle>')
        if not many:
            parts.append(f'<text x="{x}" y="{y + 3.5}" text-anchor="middle" font-size="9" '
                         f'fill="#fff">{i}</text>')
    parts.append("</svg>")
    return "".join(parts)


# ---------------------------------------------------------------- figures

def _pyplot():
    from .figures import _pyplot as pyplot

    return pyplot()


def flight_figures(flight: Flight, out_dir: FilePath, agent: int, epsilon_m: float | None,
                   delta_m: float | None, dpi: int = 120) -> dict[str, FilePath]:
    """Flight counterparts of the simulation's figures: flight_x.png,
    flight_y.png (agent's actual vs desired), flight_tracking_error.png,
    flight_min_distance.png. Returns {name: path}."""
    from scipy.spatial import cKDTree

    plt = _pyplot()
    out: dict[str, FilePath] = {}

    def save(fig, name: str) -> None:
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        out[name] = path

    t = flight.t
    if t.size == 0:
        return out
    index = flight.index_of(agent)
    for axis, name in ((0, "x"), (1, "y")):
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True,
                                          gridspec_kw={"height_ratios": [3, 1]})
        top.plot(t, flight.desired[:, index, axis], "k--", lw=1.2, label="desired")
        top.plot(t, flight.actual[:, index, axis], color="C0", lw=1, label="actual (flight)")
        top.set_ylabel(f"{name} (m)")
        top.legend(loc="upper right")
        top.set_title(f"quadcopter {agent}: {name} (MAVLink flight)")
        bottom.plot(t, flight.actual[:, index, axis] - flight.desired[:, index, axis], color="C3", lw=1)
        bottom.set_ylabel("error (m)")
        bottom.set_xlabel("plan time t (s)")
        save(fig, f"flight_{name}.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(t, np.fmax(flight.tracking_error(), 1e-16), lw=0.6)
    if delta_m is not None:
        ax.axhline(delta_m, color="C3", ls="--", label=f"delta = {delta_m:g} m")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("plan time t (s)")
    ax.set_ylabel("max-axis error (m)")
    ax.set_title("tracking error, every vehicle (MAVLink flight)")
    save(fig, "flight_tracking_error.png")

    if flight.actual.shape[1] >= 2:
        rows = np.unique(np.linspace(0, t.size - 1, min(t.size, 400)).round().astype(int))
        dmin = []
        for p in flight.actual[rows]:
            p = p[np.all(np.isfinite(p), axis=1)]  # vehicles whose telemetry is missing
            dmin.append(float(cKDTree(p).query(p, k=2, p=np.inf)[0][:, 1].min()) if len(p) >= 2
                        else math.nan)
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(t[rows], dmin, lw=1, label="min Chebyshev distance (actual, flight)")
        if epsilon_m is not None:
            ax.axhline(2 * epsilon_m, color="C3", ls="--", label=f"2 epsilon = {2 * epsilon_m:g} m")
        ax.set_ylim(bottom=0)
        ax.set_xlabel("plan time t (s)")
        ax.set_ylabel("distance (m)")
        ax.legend(fontsize=8, loc="upper right")
        save(fig, "flight_min_distance.png")
    return out


def _clearance_figure(plan: Plan, result, figures_dir: FilePath, delta: float, epsilon: float) -> FilePath:
    """obstacle_clearance.png: each agent's distance to the nearest active
    obstacle (and its depth in the geofence) over time, desired and, where a
    simulation was recorded, actual, against the margins."""
    from .obstacles import plan_clearance

    plt = _pyplot()
    times = np.linspace(plan.t0, plan.tf, 1201)
    nearest, depth = plan_clearance(plan, times)
    panels = [(name, v) for name, v in (("obstacles", nearest), ("geofence", depth)) if v is not None]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 3.2 * len(panels)), squeeze=False)
    for ax, (name, values) in zip(axes[:, 0], panels):
        shown = np.where(np.isfinite(values), values, np.nan)
        ax.plot(times, shown, color="#7a8aa0", lw=0.5, alpha=0.5)
        worst = int(np.nanargmin(np.nanmin(shown, axis=0))) if np.isfinite(shown).any() else 0
        ax.plot(times, shown[:, worst], color="#ff9500", lw=1.5,
                label=f"desired, agent {plan.agent_ids[worst]} (nearest)")
        ax.axhline(delta + epsilon, color="#d62728", ls="--", lw=1, label=f"delta + epsilon = {delta + epsilon:g} m")
        if result is not None and result.t.size:
            actual = plan_clearance_actual(plan, result)
            if actual[name] is not None:
                ax.plot(result.t, actual[name][:, worst], color="#1f77b4", lw=1,
                        label=f"simulated, agent {plan.agent_ids[worst]}")
                ax.axhline(epsilon, color="#1f77b4", ls=":", lw=1, label=f"epsilon = {epsilon:g} m")
        top = np.nanpercentile(shown, 20) if np.isfinite(shown).any() else 10.0
        ax.set_ylim(min(0.0, np.nanmin(shown) if np.isfinite(shown).any() else 0.0) - 0.5,
                    max(4.0 * (delta + epsilon), min(top, 30.0)))
        ax.set_ylabel("distance to nearest obstacle (m)" if name == "obstacles" else "depth inside geofence (m)")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    path = figures_dir / "obstacle_clearance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plan_clearance_actual(plan: Plan, result) -> dict[str, np.ndarray | None]:
    """The simulated vehicles' distance to the nearest active obstacle and
    depth in the geofence (T, N), from the recorded positions."""
    s = plan.scenario
    out: dict[str, np.ndarray | None] = {"obstacles": None, "geofence": None}
    if s.obstacles:
        nearest = np.full(result.position.shape[:2], np.inf)
        for o in s.obstacles:
            active = o.active_at(result.t)
            nearest[active] = np.minimum(nearest[active], o.distance(result.position[active]))
        out["obstacles"] = np.where(np.isfinite(nearest), nearest, np.nan)
    if s.geofence is not None:
        out["geofence"] = s.geofence.depth(result.position)
    return out


def _img(path: FilePath | None, caption: str) -> str:
    if path is None or not path.exists():
        return f'<figure class="missing"><div>not available</div><figcaption>{html.escape(caption)}</figcaption></figure>'
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f'<figcaption>{html.escape(caption)} <code>figures/{html.escape(path.name)}</code>'
            '</figcaption></figure>')


# ---------------------------------------------------------------- HTML pieces

def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if value is None:
        return "–"
    if isinstance(value, (list, tuple)) and len(value) <= 8 and all(
            isinstance(v, (int, float, str)) for v in value):
        return ", ".join(_fmt(v) for v in value)
    if isinstance(value, (dict, list, tuple)):
        text = json.dumps(jsonable(value))
        return text if len(text) < 200 else text[:197] + "..."
    return str(value)


def _table(rows: dict[str, Any] | list[tuple[str, Any]], cls: str = "kv") -> str:
    items = rows.items() if isinstance(rows, dict) else rows
    body = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_fmt(v))}</td></tr>"
                   for k, v in items)
    return f'<table class="{cls}">{body}</table>'


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and v and len(v) <= 20:
            rows.extend(_flatten(v, name + "."))
        else:
            rows.append((name, v))
    return rows


def _verdict(ok: bool | None, yes: str, no: str) -> str:
    if ok is None:
        return '<span class="badge na">n/a</span>'
    return f'<span class="badge {"ok" if ok else "bad"}">{html.escape(yes if ok else no)}</span>'


CERT_KEYS = ("safe", "clearance_lower_bound_m", "sampled_min_m", "required_m", "worst_pair",
             "worst_time_s", "containment_ok", "max_constraint_violation", "delta_m", "epsilon_m",
             "segments", "segment_s", "candidate_pairs", "max_interpolation_error_m",
             "obstacles_ok", "obstacle_clearance_lower_bound_m", "worst_obstacle", "worst_obstacle_agent",
             "worst_obstacle_time_s", "geofence_ok", "geofence_clearance_lower_bound_m", "seconds")
BOUNDS_KEYS = ("safe", "mode", "clearance_lower_bound_m", "clearance_upper_bound_m", "required_m",
               "worst_pair", "uncertifiable_pairs", "seconds")
ALPHA_KEYS = ("mode", "found", "alpha_min", "alpha_max", "binding_pair", "table_ii_alpha_min",
              "clearance_at_unit_alpha_m", "evaluations", "seconds")


def _layers_table(plan: Plan) -> str:
    team = plan.scenario.team
    by_layer: dict[int, list[int]] = {}
    for i in team.agent_ids:
        by_layer.setdefault(int(team.layer(i)), []).append(int(i))
    rows = []
    for layer, members in sorted(by_layer.items()):
        color = LAYER_COLORS[(layer - 1) % len(LAYER_COLORS)]
        if layer == 1:
            bounds = f"alpha in [{team.alpha_min:g}, {team.alpha_max:g}]"
        else:
            bs = sorted({tuple(team.beta_bounds(i)) for i in members})
            bounds = "; ".join(f"beta in [{lo:g}, {hi:g}]" for lo, hi in bs)
        shown = ", ".join(map(str, members[:40])) + (f", ... ({len(members)} agents)"
                                                      if len(members) > 40 else "")
        rows.append(f'<tr><th><span class="dot" style="background:{color}"></span>L{layer}</th>'
                    f"<td>{html.escape(shown)}</td><td>{html.escape(bounds)}</td></tr>")
    leads = []
    for f in team.followers[:60]:
        leads.append(f"{f} &larr; {', '.join(map(str, team.leaders(f)))}")
    more = f" ... ({len(team.followers)} followers)" if len(team.followers) > 60 else ""
    return ('<table class="grid"><tr><th>layer</th><th>new agents</th><th>bounds</th></tr>'
            + "".join(rows) + "</table>"
            + f"<p class=\"small\">boundary leaders {', '.join(map(str, team.boundary_leaders))}; "
              f"core leader {team.core_leader}. In-neighbours: {'; '.join(leads)}{more}</p>")


def _pairs_table(pairs: list[dict], required_m: float) -> str:
    rows = "".join(
        f'<tr class="{"near" if p["min_distance_m"] <= CLOSE_FACTOR * required_m else ""}">'
        f"<td>{k + 1}</td><td>{p['pair'][0]} &ndash; {p['pair'][1]}</td>"
        f"<td>{p['min_distance_m']:.3f}</td><td>{p['min_distance_m'] / required_m:.2f}</td>"
        f"<td>{p['time_s']:.2f}</td></tr>" for k, p in enumerate(pairs))
    return ('<table class="grid"><tr><th>#</th><th>pair</th><th>min Chebyshev distance (m)</th>'
            "<th>/ required</th><th>at t (s)</th></tr>" + rows + "</table>")


def _campaign_section(campaign: dict[str, Any], figures_dir: FilePath) -> str:
    """The campaign's probabilities with their intervals, quantiles, what
    failed first, the worst runs (with the command that flies one again)
    and the histograms."""
    from .campaign.stats import describe_first_failure

    def p(name: str) -> str:
        value, (lo, hi) = campaign[f"p_{name}"], campaign[f"p_{name}_ci"]
        return (f"{campaign[f'{name}_runs']} of {campaign['runs']} runs: "
                + ("-" if value is None else f"{value:.4f}") + f" [{lo:.4f}, {hi:.4f}]")

    spec = campaign["spec"]
    rows = [("runs", f"{campaign['runs']} of {campaign['runs_requested']} requested"
             + ("" if campaign["complete"] else " (incomplete: dcdc campaign ... --resume)")),
            ("plan", f"{campaign['plan']['source']} ({campaign['plan']['agents']} agents, "
                     f"digest {campaign['plan']['digest'][:12]})"),
            ("profile, seed", f"{spec['profile']}, {spec['seed']}"),
            (f"P(delta = {campaign['delta_m']:g} m exceeded), {100 * campaign['confidence']:g}% CI",
             p("delta_exceeded")),
            (f"P(separation 2 epsilon = {campaign['two_epsilon_m']:g} m broken), "
             f"{100 * campaign['confidence']:g}% CI", p("separation_broken")),
            ("P(a rotor saturated)", p("saturated"))]
    if campaign.get("p_obstacle_hit") is not None:
        rows.append(("P(an obstacle hit)", p("obstacle_hit")))
    rows += [(f"disturbances.{k}", v) for k, v in spec["disturbances"].items()]
    ff = campaign["first_failure"]
    rows.append(("what failed first", f"delta {ff['delta']} (after a rotor failure of that agent "
                                      f"{ff['after_rotor_failure']}), separation {ff['separation']}, "
                                      f"nothing {ff['none']}"))
    quantiles = [("max tracking error (m)", campaign["max_tracking_error_m"]),
                 ("min distance (m)", campaign["min_distance_m"])]
    if campaign.get("min_obstacle_clearance_m"):
        quantiles.append(("min obstacle clearance (m)", campaign["min_obstacle_clearance_m"]))
    keys = list((campaign["max_tracking_error_m"] or {}).get("quantiles", {}))
    qtable = ('<table class="grid"><tr><th>quantile</th>' + "".join(f"<th>{html.escape(k)}</th>" for k in keys)
              + "</tr>" + "".join(
                  f"<tr><th>{html.escape(name)}</th>" + "".join(
                      f"<td>{html.escape(_fmt(block['quantiles'].get(k)))}</td>" for k in keys) + "</tr>"
                  for name, block in quantiles) + "</table>")
    source = campaign["plan"]["source"]
    worst = ""
    for what, runs in (("largest tracking error", campaign["worst_runs"]["max_tracking_error"]),
                       ("closest vehicles", campaign["worst_runs"]["min_distance"])):
        body = "".join(
            f"<tr><td>{r['run']}</td><td>{r['seed']}</td><td>{html.escape(_fmt(r['max_tracking_error_m']))}"
            f" (agent {r['max_tracking_error_agent']})</td><td>{html.escape(_fmt(r['min_distance_m']))}"
            f" ({html.escape(_fmt(r['min_distance_pair']))})</td>"
            f"<td>{html.escape(describe_first_failure(r['first_failure']))}</td>"
            f"<td>{r['drawn']['wind_heading_deg']:.0f}&deg;, {len(r['drawn']['rotor_failures'])} rotor "
            f"failures</td></tr>" for r in runs)
        worst += (f"<h3>Worst runs: {what}</h3><table class=\"grid\"><tr><th>run</th><th>seed</th>"
                  "<th>max tracking error (m)</th><th>min distance (m)</th><th>first failure</th>"
                  f"<th>wind heading, failures</th></tr>{body}</table>")
    figures = ('<div class="pair">'
               + _img(figures_dir / "campaign_tracking_error.png", "max tracking error of each run against delta")
               + _img(figures_dir / "campaign_min_distance.png", "closest vehicles of each run against 2 epsilon")
               + "</div>" + _img(figures_dir / "campaign_agents.png", "how often each agent left delta"))
    return ('<section id="campaign"><h2>Robustness campaign</h2>'
            f"<p class=\"small\">{campaign['runs']} closed-loop flights of the plan, each under disturbances "
            "drawn from its own seed; the intervals are exact (Clopper-Pearson). Fly run K again alone: "
            f"<code>dcdc campaign {html.escape(source)} -o DIR --seed {spec['seed']} ... --only K</code> "
            "with this campaign's options.</p>"
            + _table(rows) + "<h3>Quantiles over the runs</h3>" + qtable + worst + figures + "</section>")


def campaign_headline(campaign: dict[str, Any]) -> dict[str, Any]:
    """The summary of a folder that holds a campaign and no run summary."""
    return {"campaign runs": campaign["runs"], "complete": campaign["complete"],
            "profile": campaign["spec"]["profile"], "delta_m": campaign["delta_m"],
            "p_delta_exceeded": campaign["p_delta_exceeded"], "p_delta_exceeded_ci": campaign["p_delta_exceeded_ci"],
            "p_separation_broken": campaign["p_separation_broken"],
            "p_separation_broken_ci": campaign["p_separation_broken_ci"]}


# ---------------------------------------------------------------- the report

def write_report(out_dir: str | FilePath, summary: dict | None = None,
                 output: str | FilePath | None = None, agent: int | None = None) -> FilePath:
    """Write ``out_dir/report.html`` (or `output`) and ``out_dir/figures/*.png``
    from the files of an output folder (module docstring); returns the HTML path.

    summary: the run summary shown at the top (default: ``out_dir/summary.json``
    when present). agent: id of the vehicle of the per-vehicle figures
    (default 6, the paper's, when the team has it, else the last agent).
    Only ``plan.npz`` is required; a missing input leaves its section saying so.
    """
    out_dir = FilePath(out_dir)
    plan_path = out_dir / "plan.npz"
    plan = load_plan(plan_path)
    team = plan.scenario.team
    ids = list(team.agent_ids)
    if agent is None:
        agent = 6 if 6 in ids else ids[-1]
    campaign = _read_json(out_dir / "campaign.json")
    if summary is None:
        summary = _read_json(out_dir / "summary.json")
    if summary is None and campaign is not None:
        summary = campaign_headline(campaign)
    certificate = _read_json(out_dir / "certificate.json")
    bounds = _read_json(out_dir / "bounds.json") or {}
    figures_dir = out_dir / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []

    def assumed(key: str, default: float) -> float:  # the certificate's, else the scenario's
        value = (certificate or {}).get(key)
        return default if value is None else float(value)

    delta = assumed("delta_m", plan.scenario.delta_m)
    epsilon = assumed("epsilon_m", plan.scenario.epsilon_m)
    required = assumed("required_m", 2.0 * (delta + epsilon))

    # Figures: the simulation's (figures.py), the whole plan's weights, the flight's.
    from .figures import weights_figure

    plt = _pyplot()
    fig = weights_figure(plan)
    fig.savefig(figures_dir / "plan_weights.png", dpi=120)
    plt.close(fig)
    sim_figs: dict[str, FilePath] = {}
    sim_summary: dict[str, Any] | None = None
    result = flight = None
    sim_path = out_dir / "simulation.npz"
    if sim_path.exists():
        from .figures import write_figures
        from .simulate import load_result

        result = load_result(sim_path)
        sim_summary = result.summary
        try:
            sim_figs = {p.name: p for p in write_figures(result, figures_dir, plan=plan, agent=agent)}
        except ValueError as error:
            notes.append(f"simulation figures: {error}")
    else:
        notes.append("no simulation.npz: the simulation's figures are missing")
    flight_figs: dict[str, FilePath] = {}
    flight_info: dict[str, Any] | None = None
    flight_path = out_dir / "flight.npz"
    if flight_path.exists():
        flight = Flight(flight_path, plan)
        try:
            flight_figs = flight_figures(flight, figures_dir, agent, epsilon, delta)
        except ValueError as error:
            notes.append(f"flight figures: {error}")
        if flight.t.size:
            err = flight.tracking_error()
            worst = float(np.nanmax(err)) if np.isfinite(err).any() else math.nan
            if flight.max_sample_error is not None:  # the summary's definition
                worst = flight.max_sample_error
            flight_info = {"samples (plan phase)": int(flight.t.size),
                           "plan time span_s": [round(float(flight.t[0]), 3), round(float(flight.t[-1]), 3)],
                           "max_tracking_error_m": worst,
                           "missing samples (vehicle x time)": int((~np.isfinite(err)).sum()),
                           "actual positions from": flight.source,
                           "tracking_within_delta": bool(worst <= delta) if math.isfinite(worst) else None}
    else:
        notes.append("no flight.npz (e.g. --no-fly): the flight's figures are missing")

    # The closest pairs of the plan on a time grid, and the animation's data.
    grid = np.linspace(plan.t0, plan.tf, 241 if len(ids) <= MAX_DRAWN_AGENTS else 121)
    pairs = closest_pairs(plan.positions(grid), grid, ids, k=10)
    anim = animation_data(plan, required)
    frame_times = np.asarray(anim["t"])
    anim["sim_cm"] = (overlay_frames(frame_times, anim["ids"], result.t, result.position, result.agent_ids)
                      if result is not None and result.t.size else None)
    anim["flight_cm"] = (overlay_frames(frame_times, anim["ids"], flight.t, flight.actual, flight.agent_ids)
                         if flight is not None and flight.t.size else None)
    data = {"scenario": plan.scenario.name, "t0": plan.t0, "tf": plan.tf,
            "closest_pairs": pairs, "animation": anim,
            "certificate": certificate, "bounds": bounds, "summary": summary, "campaign": campaign}
    data_json = json.dumps(jsonable(data), separators=(",", ":"), allow_nan=False)
    data_json = data_json.replace("</", "<\\/")

    verdicts = (
        "<p class=\"verdicts\">plan certificate "
        + _verdict(certificate.get("safe") if certificate else None, "certified", "NOT certified")
        + " simulation tracking &le; delta "
        + _verdict(sim_summary.get("tracking_within_delta") if sim_summary else None, "yes", "no")
        + " flight tracking &le; delta "
        + _verdict(flight_info.get("tracking_within_delta") if flight_info else None, "yes", "no")
        + "</p>")
    sections: list[str] = []
    sections.append("<section id=\"summary\"><h2>Summary</h2>" + verdicts
                    + (_table(_flatten(summary)) if summary else "<p>no run summary (summary.json)</p>")
                    + (f"<ul class=\"notes\">{''.join(f'<li>{html.escape(n)}</li>' for n in notes)}</ul>"
                       if notes else "") + "</section>")
    sections.append(_tracking_section(delta, _read_json(out_dir / "prediction.json"), sim_summary,
                                      flight_info, plan))
    sections.append(
        '<section id="view3d"><h2>The team along its path (desired positions)</h2>'
        '<div class="viewer"><canvas id="view" width="900" height="560"></canvas>'
        '<div class="controls"><button id="play" type="button">pause</button>'
        '<input id="scrub" type="range" min="0" value="0" step="1">'
        '<span id="time">t = 0 s</span>'
        '<label><input id="show-sim" type="checkbox" checked> simulation (white rings)</label>'
        '<label><input id="show-flight" type="checkbox" checked> flight (yellow rings)</label>'
        '<label><input id="follow" type="checkbox"> follow the team</label></div>'
        f'<p class="small">Drag to orbit, wheel to zoom. Red lines: pairs within '
        f"{CLOSE_FACTOR:g} &times; required = {CLOSE_FACTOR * required:.2f} m (Chebyshev). "
        f"{len(anim['ids'])} of {anim['agents']} agents drawn, {len(anim['t'])} frames. Rings: actual "
        "positions where the simulation or the flight recorded them (plan time).</p></div></section>")
    if plan.scenario.obstacles or plan.scenario.geofence is not None:
        figure = _clearance_figure(plan, result, figures_dir, delta, epsilon)
        sections.append('<section id="obstacles"><h2>Obstacles and geofence</h2><p class="small">'
                        + "<br>".join(html.escape(o.describe()) for o in plan.scenario.obstacles)
                        + ("<br>geofence: keep-in region" if plan.scenario.geofence is not None else "")
                        + "</p>" + _img(figure, "each vehicle's clearance over time against the margin it "
                                        "needs (desired positions: delta + epsilon; actual: epsilon)")
                        + "</section>")
    sections.append('<section id="team"><h2>Team: layers and graph</h2><div class="row">'
                    + team_svg(plan) + "<div>" + _layers_table(plan) + "</div></div></section>")
    sections.append('<section id="weights"><h2>Weights over time against their bounds</h2>'
                    + _img(figures_dir / "plan_weights.png", "every alpha and beta over the whole plan")
                    + "</section>")
    cert_html = "<h3>Plan certificate " + _verdict(certificate.get("safe") if certificate else None,
                                                    "safe", "NOT certified") + "</h3>"
    if certificate:
        cert_html += _table([(k, certificate.get(k)) for k in CERT_KEYS if k in certificate])
        cert_html += "<ul class=\"small\">" + "".join(
            f"<li>{html.escape(a)}</li>" for a in certificate.get("assumptions", [])) + "</ul>"
    else:
        cert_html += "<p>no certificate.json</p>"
    bc, am = bounds.get("certificate"), bounds.get("alpha_min")
    cert_html += "<h3>Bounds certificate " + _verdict(bc.get("safe") if bc else None, "safe",
                                                       "not safe") + "</h3>"
    cert_html += _table([(k, bc.get(k)) for k in BOUNDS_KEYS if k in bc]) if bc else "<p>no bounds.json</p>"
    if am:
        cert_html += "<h3>alpha_min</h3>" + _table([(k, am.get(k)) for k in ALPHA_KEYS if k in am])
    cert_html += (f"<h3>Closest pairs of the plan</h3><p class=\"small\">minimum Chebyshev distance "
                  f"of desired positions on {grid.size} times over [{plan.t0:g}, {plan.tf:g}] s; "
                  f"required 2 (delta + epsilon) = {required:.3f} m. The certificate's bound holds "
                  "over continuous time; this table is sampled.</p>" + _pairs_table(pairs, required))
    sections.append('<section id="certificate"><h2>Safety certificates</h2>' + cert_html + "</section>")

    def side(sim_name: str | None, flight_name: str | None, caption: str) -> str:
        return ('<div class="pair">'
                + _img(sim_figs.get(sim_name) if sim_name else None, f"simulation: {caption}")
                + _img(flight_figs.get(flight_name) if flight_name else None, f"flight: {caption}")
                + "</div>")

    info = "<div class=\"row\">"
    if sim_summary:
        keys = ("controller", "duration_s", "max_tracking_error_m", "tracking_within_delta",
                "min_actual_distance_m", "distance_above_2epsilon", "certificate_held", "saturated")
        info += "<div><h3>simulation</h3>" + _table([(k, sim_summary.get(k)) for k in keys]) + "</div>"
    if flight_info:
        info += "<div><h3>flight</h3>" + _table(flight_info) + "</div>"
    info += "</div>"
    sections.append(
        '<section id="figures"><h2>The paper\'s figures: simulation and MAVLink flight</h2>' + info
        + side(f"quad{agent}_x.png", "flight_x.png", f"quadcopter {agent}, x (Fig. 4)")
        + side(f"quad{agent}_y.png", "flight_y.png", f"quadcopter {agent}, y (Fig. 5)")
        + side("tracking_error.png", "flight_tracking_error.png", "tracking error against delta")
        + side("min_distance.png", "flight_min_distance.png", "minimum distance against 2 epsilon")
        + '<div class="pair">' + _img(sim_figs.get("formation.png"), "simulation: formation (Fig. 3)")
        + _img(sim_figs.get(f"quad{agent}_thrust.png"), f"simulation: quadcopter {agent} thrust (Fig. 6)")
        + "</div><div class=\"pair\">"
        + _img(sim_figs.get(f"quad{agent}_rotors.png"), f"simulation: quadcopter {agent} rotor speeds (Fig. 7)")
        + "</div><p class=\"small\">The flight log has no thrust or rotor speeds.</p></section>")

    if campaign is not None:
        sections.append(_campaign_section(campaign, figures_dir))
    title = f"dcdc report: {plan.scenario.name}"
    page = (_TEMPLATE.replace("%TITLE%", html.escape(title))
            .replace("%CSS%", _CSS)
            .replace("%HEADER%", f"<h1>{html.escape(title)}</h1><p>{html.escape(plan.scenario.description)}"
                                 f" &mdash; {len(ids)} agents, t in [{plan.t0:g}, {plan.tf:g}] s</p>")
            .replace("%SECTIONS%", "\n".join(sections))
            .replace("%NAV_EXTRA%", ' <a href="#campaign">campaign</a>' if campaign is not None else "")
            .replace("%DATA%", data_json)
            .replace("%JS%", _JS))
    target = FilePath(output) if output is not None else out_dir / "report.html"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(page, encoding="utf-8")
    return target


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>%TITLE%</title><style>%CSS%</style></head>
<body><header>%HEADER%<div id="status" data-status="pending">script not run</div></header>
<nav><a href="#summary">summary</a> <a href="#view3d">3-D view</a> <a href="#obstacles">obstacles</a> <a href="#team">team</a>
<a href="#weights">weights</a> <a href="#certificate">certificates</a> <a href="#figures">figures</a>%NAV_EXTRA%</nav>
<main>
%SECTIONS%
</main>
<script type="application/json" id="dcdc-data">%DATA%</script>
<script>%JS%</script>
</body></html>
"""

_CSS = """
body{font:14px/1.45 system-ui,sans-serif;margin:0;color:#222;background:#fafafa}
header{padding:12px 24px;background:#1f2a38;color:#eee}header h1{margin:0 0 4px;font-size:22px}
header p{margin:0;color:#bbb}
#status{font:12px monospace;margin-top:6px}#status[data-status=ok]{color:#7c7}
#status[data-status=error]{color:#f77}
nav{padding:6px 24px;background:#e8ebef}nav a{margin-right:12px;color:#246}
main{padding:0 24px 40px}section{margin:18px 0;border-bottom:1px solid #ddd;padding-bottom:12px}
h2{font-size:18px;margin:12px 0}h3{font-size:15px;margin:10px 0 6px}
table{border-collapse:collapse;margin:4px 0}td,th{padding:2px 8px;border:1px solid #ddd;
text-align:left;vertical-align:top;font-size:13px}table.kv th{background:#f0f2f5;font-weight:500}
table.grid th{background:#f0f2f5}tr.near td{background:#fde0dd}
.badge{padding:1px 8px;border-radius:8px;font-size:12px;color:#fff}.badge.ok{background:#2a8}
.badge.bad{background:#c33}.badge.na{background:#999}
.row{display:flex;flex-wrap:wrap;gap:24px;align-items:flex-start}
.pair{display:flex;flex-wrap:wrap;gap:12px}figure{margin:6px 0;flex:1 1 420px;max-width:700px}
figure img{width:100%;border:1px solid #ddd;background:#fff}figure.missing div{height:80px;
display:flex;align-items:center;justify-content:center;background:#eee;color:#888}
figcaption{font-size:12px;color:#555}.small{font-size:12px;color:#555}
.dot{display:inline-block;width:10px;height:10px;border-radius:5px;margin-right:4px}
svg.team{background:#fff;border:1px solid #ddd;max-width:100%;height:auto}
.viewer canvas{border:1px solid #333;max-width:100%;cursor:grab;touch-action:none}
.controls{display:flex;gap:10px;align-items:center;max-width:900px}
.controls input[type=range]{flex:1}.controls label{font-size:12px;white-space:nowrap}
.verdicts .badge{margin-right:14px}.controls span{font:13px monospace;min-width:110px}
"""

# Small and defensive: every failure lands in #status (data-status="error"),
# which the browser test reads back with --dump-dom.
_JS = r"""
(function () {
  var status = document.getElementById('status');
  var errors = [];
  function fail(msg) {
    errors.push(String(msg));
    status.setAttribute('data-status', 'error');
    status.textContent = 'error: ' + errors.join(' | ');
  }
  window.onerror = function (msg, src, line) { fail(msg + ' (line ' + line + ')'); };
  window.addEventListener('unhandledrejection', function (e) { fail('unhandled rejection: ' + e.reason); });
  var consoleError = console.error;
  console.error = function () {
    fail('console.error: ' + Array.prototype.join.call(arguments, ' '));
    consoleError.apply(console, arguments);
  };

  var data = JSON.parse(document.getElementById('dcdc-data').textContent);
  var A = data.animation, F = A.cm.length, N = A.ids.length;
  var canvas = document.getElementById('view'), g = canvas.getContext('2d');
  var scrub = document.getElementById('scrub'), play = document.getElementById('play');
  var label = document.getElementById('time');
  scrub.max = String(F - 1);

  // Bounds of everything drawn, in metres.
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  function grow(p) { for (var a = 0; a < 3; a++) { var v = p[a] / 100;
    if (v < lo[a]) lo[a] = v; if (v > hi[a]) hi[a] = v; } }
  for (var f = 0; f < F; f++) for (var i = 0; i < N; i++) grow(A.cm[f][i]);
  A.path_cm.forEach(grow);
  var c = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2];
  var radius = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1) / 2;
  var yaw = -0.6, pitch = 0.75, zoom = 1.0;

  // Orbit camera: rotate about z (yaw), tilt about the view's x (pitch), perspective.
  function project(p) {
    var x = p[0] / 100 - c[0], y = p[1] / 100 - c[1], z = p[2] / 100 - c[2];
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    var x1 = cy * x - sy * y, y1 = sy * x + cy * y;
    var depth = cp * y1 + sp * z, up = -sp * y1 + cp * z;
    var dist = 3.2 * radius, s = zoom * Math.min(canvas.width, canvas.height) * 0.9 / (dist - depth);
    return [canvas.width / 2 + x1 * s * 1.6, canvas.height / 2 - up * s * 1.6, depth];
  }
  function line(a, b) { g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke(); }

  var frame = 0, follow = document.getElementById('follow');
  var home = [c.slice(), radius];
  function draw() {
    if (follow && follow.checked) {  // centre on this frame's team, zoom to its extent
      var m = [0, 0, 0], P0 = A.cm[frame], ext = 1;
      for (var i = 0; i < N; i++) for (var a = 0; a < 3; a++) m[a] += P0[i][a] / 100 / N;
      for (var i = 0; i < N; i++) for (var a = 0; a < 3; a++) ext = Math.max(ext, Math.abs(P0[i][a] / 100 - m[a]));
      c = m; radius = 1.3 * ext;
    } else { c = home[0]; radius = home[1]; }
    g.fillStyle = '#10151d';
    g.fillRect(0, 0, canvas.width, canvas.height);
    // ground grid at the lowest z
    g.strokeStyle = '#2a3340'; g.lineWidth = 1;
    var step = Math.pow(10, Math.floor(Math.log(radius) / Math.LN10));
    var z0 = lo[2] * 100;
    for (var gx = Math.floor(lo[0] / step) * step; gx <= hi[0] + 1e-9; gx += step)
      line(project([gx * 100, lo[1] * 100, z0]), project([gx * 100, hi[1] * 100, z0]));
    for (var gy = Math.floor(lo[1] / step) * step; gy <= hi[1] + 1e-9; gy += step)
      line(project([lo[0] * 100, gy * 100, z0]), project([hi[0] * 100, gy * 100, z0]));
    // the path d(t)
    g.strokeStyle = '#8899aa'; g.lineWidth = 1.5; g.beginPath();
    A.path_cm.forEach(function (p, k) { var q = project(p); if (k) g.lineTo(q[0], q[1]); else g.moveTo(q[0], q[1]); });
    g.stroke();
    // obstacles (solid while active, faint otherwise), windows, the geofence
    function loop(face, fill, stroke) {
      g.beginPath();
      face.forEach(function (p, k) { var q = project([p[0] * 100, p[1] * 100, p[2] * 100]);
        if (k) g.lineTo(q[0], q[1]); else g.moveTo(q[0], q[1]); });
      g.closePath(); if (fill) { g.fillStyle = fill; g.fill(); } g.strokeStyle = stroke; g.stroke();
    }
    g.lineWidth = 1;
    (A.obstacles || []).forEach(function (o) {
      var t = A.t[frame], on = !o.active || (t >= o.active[0] && t <= o.active[1]);
      o.faces.forEach(function (f) { loop(f, on ? 'rgba(255,149,0,0.16)' : null, on ? '#ff9500' : '#4a3a20'); });
      o.windows.forEach(function (w) { loop(w, null, on ? '#30d158' : '#20402a'); });
    });
    if (A.geofence) { g.setLineDash([4, 4]); A.geofence.forEach(function (f) { loop(f, null, '#5ac8fa'); }); g.setLineDash([]); }
    var P = A.cm[frame], Q = new Array(N);
    for (var i = 0; i < N; i++) Q[i] = project(P[i]);
    // close pairs
    g.strokeStyle = '#ff3b30'; g.lineWidth = 2;
    A.close[frame].forEach(function (pr) { line(Q[pr[0]], Q[pr[1]]); });
    // actual positions (simulation, flight) as rings where recorded
    [['sim_cm', 'show-sim', '#ffffff', 9], ['flight_cm', 'show-flight', '#ffd60a', 6.5]].forEach(function (o) {
      var box = document.getElementById(o[1]);
      var R = A[o[0]] && A[o[0]][frame];
      if (box) box.disabled = !A[o[0]];
      if (!R || !box || !box.checked) return;
      g.strokeStyle = o[2]; g.lineWidth = 1;
      for (var i = 0; i < N; i++) { if (!R[i]) continue; var q = project(R[i]);
        g.beginPath(); g.arc(q[0], q[1], N > 500 ? o[3] / 2.5 : o[3], 0, 2 * Math.PI); g.stroke(); }
    });
    // agents, far first
    var order = []; for (var k = 0; k < N; k++) order.push(k);
    order.sort(function (a, b) { return Q[a][2] - Q[b][2]; });
    var r = N > 500 ? 1.5 : 4;
    order.forEach(function (k) {
      g.fillStyle = A.colors[(A.layers[k] - 1) % A.colors.length];
      g.beginPath(); g.arc(Q[k][0], Q[k][1], r, 0, 2 * Math.PI); g.fill();
    });
    g.fillStyle = '#ccd'; g.font = '13px monospace';
    g.fillText('t = ' + A.t[frame].toFixed(2) + ' s   close pairs: ' + A.close[frame].length, 10, 20);
    label.textContent = 't = ' + A.t[frame].toFixed(2) + ' s';
    scrub.value = String(frame);
  }

  var playing = true, last = null, fps = Math.max(10, Math.min(60, F / 20));
  function tick(now) {
    if (playing) {
      if (last === null || now - last >= 1000 / fps) {
        frame = (frame + 1) % F; last = now; draw();
      }
    }
    window.requestAnimationFrame(tick);
  }
  play.addEventListener('click', function () {
    playing = !playing; last = null; play.textContent = playing ? 'pause' : 'play';
  });
  scrub.addEventListener('input', function () { frame = parseInt(scrub.value, 10) || 0; draw(); });
  ['show-sim', 'show-flight', 'follow'].forEach(function (id) {
    var box = document.getElementById(id); if (box) box.addEventListener('change', draw);
  });
  var drag = null;
  canvas.addEventListener('pointerdown', function (e) { drag = [e.clientX, e.clientY]; });
  window.addEventListener('pointerup', function () { drag = null; });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) return;
    yaw += (e.clientX - drag[0]) * 0.01;
    pitch = Math.max(0.05, Math.min(1.55, pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY]; draw();
  });
  canvas.addEventListener('wheel', function (e) {
    e.preventDefault(); zoom *= e.deltaY < 0 ? 1.1 : 1 / 1.1; draw();
  }, {passive: false});

  // A moment can be linked: report.html?frame=120&follow=1&paused
  var query = window.location.search || '';
  var fm = /[?&]frame=(\d+)/.exec(query);
  if (fm) frame = Math.min(F - 1, parseInt(fm[1], 10));
  if (follow && /[?&]follow=1/.test(query)) follow.checked = true;
  if (/[?&]paused/.test(query)) { playing = false; play.textContent = 'play'; }

  draw();
  if (!errors.length) {
    status.setAttribute('data-status', 'ok');
    status.textContent = 'ok: ' + F + ' frames, ' + N + ' agents drawn';
  }
  window.requestAnimationFrame(tick);
})();
"""
