"""The HTML pieces the sections are made of: values, tables, badges,
embedded figures, and the team's graph as inline SVG."""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..plan import Plan
from .data import CLOSE_FACTOR, LAYER_COLORS, jsonable


def fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if value is None:
        return "–"
    if isinstance(value, (list, tuple)) and len(value) <= 8 and all(
            isinstance(v, (int, float, str)) for v in value):
        return ", ".join(fmt(v) for v in value)
    if isinstance(value, (dict, list, tuple)):
        text = json.dumps(jsonable(value))
        return text if len(text) < 200 else text[:197] + "..."
    return str(value)


def table(rows: dict[str, Any] | list[tuple[str, Any]], cls: str = "kv") -> str:
    items = rows.items() if isinstance(rows, dict) else rows
    body = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(fmt(v))}</td></tr>"
                   for k, v in items)
    return f'<table class="{cls}">{body}</table>'


def flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and v and len(v) <= 20:
            rows.extend(flatten(v, name + "."))
        else:
            rows.append((name, v))
    return rows


def verdict(ok: bool | None, yes: str, no: str) -> str:
    if ok is None:
        return '<span class="badge na">n/a</span>'
    return f'<span class="badge {"ok" if ok else "bad"}">{html.escape(yes if ok else no)}</span>'


def img(path: FilePath | None, caption: str) -> str:
    if path is None or not path.exists():
        return f'<figure class="missing"><div>not available</div><figcaption>{html.escape(caption)}</figcaption></figure>'
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f'<figcaption>{html.escape(caption)} <code>figures/{html.escape(path.name)}</code>'
            '</figcaption></figure>')


def pairs_table(pairs: list[dict], required_m: float) -> str:
    rows = "".join(
        f'<tr class="{"near" if p["min_distance_m"] <= CLOSE_FACTOR * required_m else ""}">'
        f"<td>{k + 1}</td><td>{p['pair'][0]} &ndash; {p['pair'][1]}</td>"
        f"<td>{p['min_distance_m']:.3f}</td><td>{p['min_distance_m'] / required_m:.2f}</td>"
        f"<td>{p['time_s']:.2f}</td></tr>" for k, p in enumerate(pairs))
    return ('<table class="grid"><tr><th>#</th><th>pair</th><th>min Chebyshev distance (m)</th>'
            "<th>/ required</th><th>at t (s)</th></tr>" + rows + "</table>")


def layers_table(plan: Plan) -> str:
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
