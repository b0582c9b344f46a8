"""The report page of a show certified by ``dcdc certify SHOW --report``:
the report's own 3-D view (report.js), fed from the show's curves, and the
certificate and limits as tables (docs/shows.md, "The report")."""

from __future__ import annotations

import html
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..show.curves import Show
from .data import (CLOSE_FACTOR, LAYER_COLORS, MAX_DRAWN_AGENTS, MAX_FRAMES, POINT_BUDGET,
                   _close_pairs, embedded_json)
from .markup import flatten, table, verdict
from .page import render_page
from .sections import section, view3d_section


def show_animation(show: Show, required_m: float) -> dict[str, Any]:
    """The 3-D view's data (data.animation_data's keys) from the show."""
    n = show.n
    drawn = np.arange(n) if n <= MAX_DRAWN_AGENTS else \
        np.unique(np.linspace(0, n - 1, MAX_DRAWN_AGENTS).round().astype(int))
    frames = int(max(2, min(MAX_FRAMES, POINT_BUDGET // max(len(drawn), 1))))
    times = np.linspace(show.start_s, show.end_s, frames)
    pos = np.stack([show.drones[i].derivative(times) for i in drawn], axis=1)
    close = [_close_pairs(p, CLOSE_FACTOR * required_m) for p in pos]
    centre = pos.mean(axis=1)
    return {"t": np.round(times, 4).tolist(), "ids": [int(i) + 1 for i in drawn],
            "layers": [0] * len(drawn), "agents": n,
            "cm": np.round(pos * 100).astype(np.int64).tolist(), "close": close,
            "close_m": CLOSE_FACTOR * required_m, "required_m": required_m,
            "path_cm": np.round(centre * 100).astype(np.int64).tolist(), "colors": LAYER_COLORS}


def write_show_report(show: Show, cert: dict[str, Any], output: str | FilePath) -> FilePath:
    anim = show_animation(show, cert["required_m"])
    title = f"dcdc show: {FilePath(show.source).name or 'show'}"
    head = (f"<h1>{html.escape(title)}</h1><p>{show.n} drones, {show.segments} segments, "
            f"t in [{show.start_s:g}, {show.end_s:g}] s; drone k in the view is the k-th drone "
            f"of the file</p>")
    keys = ("safe", "clearance_lower_bound_m", "required_m", "worst_pair", "worst_time_s",
            "sampled_min_m", "sampled_pair", "sampled_time_s", "delta_m", "epsilon_m", "cells",
            "cell_s", "max_interpolation_error_m", "tightness_gap_m", "seconds")
    body = ("<p>" + verdict(cert["safe"], "certified", "NOT certified") + "</p>"
            + table([(k, cert.get(k)) for k in keys]) + table(flatten({"ground": cert["ground"]})))
    sections = [section("certificate", "Continuous-time certificate of the show's curves", body)]
    if "limits" in cert:
        lim = cert["limits"]
        sections.append(section("limits", f"Limits of profile '{html.escape(lim['profile'])}'",
                                "<p>" + verdict(lim["within"], "within", "EXCEEDED") + "</p>"
                                + table(flatten(lim["peak"]))))
    sections.append(view3d_section(anim, cert["required_m"]))
    page = render_page(title, head, sections, "", embedded_json({"animation": anim,
                                                                 "certificate": cert}))
    target = FilePath(output)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(page, encoding="utf-8")
    return target
