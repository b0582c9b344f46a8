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

The package (docs/report.md says what each section shows and how it is tested):

* ``writer.py``    :func:`write_report`: reads the folder, writes the figures,
  assembles the page's data and sections
* ``sections.py``  one function per section; ``campaign.py`` the campaign's
* ``markup.py``    the HTML pieces (tables, badges, figures, the team's SVG)
* ``data.py``      what the page embeds as JSON (animation, closest pairs)
* ``flight.py``    a flight log on the plan's clock, and its figures
* ``clearance.py`` the obstacles' clearance figure
* ``page.py``      the page's own code, package data inlined into one file:
  ``report.html`` (the skeleton), ``report.css``, ``report.js``
"""

from .campaign import campaign_headline
from .clearance import plan_clearance_actual
from .data import (CLOSE_FACTOR, LAYER_COLORS, MAX_CLOSE_PAIRS_PER_FRAME, MAX_DRAWN_AGENTS,
                   MAX_FRAMES, POINT_BUDGET, animation_data, closest_pairs, jsonable,
                   overlay_frames)
from .flight import Flight, flight_figures
from .markup import team_svg
from .sections import ALPHA_KEYS, BOUNDS_KEYS, CERT_KEYS
from .writer import write_report

__all__ = ["ALPHA_KEYS", "BOUNDS_KEYS", "CERT_KEYS", "CLOSE_FACTOR", "LAYER_COLORS",
           "MAX_CLOSE_PAIRS_PER_FRAME", "MAX_DRAWN_AGENTS", "MAX_FRAMES", "POINT_BUDGET", "Flight",
           "animation_data", "campaign_headline", "closest_pairs", "flight_figures", "jsonable",
           "overlay_frames", "plan_clearance_actual", "team_svg", "write_report"]
