"""Show files in and out (docs/shows.md; DESIGN.md §3, "Show files are
import/export at the edge"): a mission or a plan fitted with Bézier curves
and written as a Skybrush .skyc file, Crazyswarm2 piecewise polynomials or
CSV; any show read back into one model (curves.Show) and certified over
its own curves in continuous time, with its speed, acceleration and tilt
against a vehicle profile.

    from dcdc.show import read_show, certify_show, export_show
    show = read_show("show.skyc")                    # or a CSV folder, a Crazyswarm2 folder
    cert = certify_show(show, delta_m=0.5, epsilon_m=0.3)
    export_show("mission.npz", "skyc", "out.skyc")   # fit, certify, write

Modules: curves (the model and the Bernstein tools), source (what is
exported), fit, certify, limits, skyc, crazyswarm, csvfiles, export.
"""

from __future__ import annotations

from pathlib import Path as _Path

from .certify import certify_show
from .curves import Drone, Show, ShowError
from .export import FORMATS, export_show
from .limits import show_limits


def read_show(path) -> Show:
    """The show at `path`: a .skyc file (or a bare show.json), a CSV file
    (long form) or folder of per-drone CSV files, or a Crazyswarm2 folder
    (with trajectories/). Raises ShowError naming what is wrong."""
    from .crazyswarm import read_crazyswarm
    from .csvfiles import read_csv_show
    from .skyc import read_skyc

    p = _Path(path)
    if p.is_dir():
        if (p / "trajectories").is_dir():
            return read_crazyswarm(p)
        return read_csv_show(p)
    if not p.exists():
        raise ShowError(f"{p}: no such file or directory")
    if p.suffix.lower() == ".csv":
        return read_csv_show(p)
    return read_skyc(p)


__all__ = ["Drone", "FORMATS", "Show", "ShowError", "certify_show", "export_show", "read_show",
           "show_limits"]
