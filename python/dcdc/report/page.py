"""The page's own code as package data, inlined into one self-contained file.

``report.html`` is the skeleton, a :class:`string.Template` with the markers
``${title}``, ``${css}``, ``${header}``, ``${nav_extra}``, ``${sections}``,
``${data}`` and ``${js}``; ``report.css`` and ``report.js`` are inlined into
it as they are, so the page opens from disk with no network.

``report.js`` is small and defensive: every failure lands in ``#status``
(``data-status="error"``), which the browser test reads back with
``--dump-dom``; the script sets ``data-status="ok"`` after the first frame.
"""

from __future__ import annotations

import html
from importlib import resources
from string import Template

ASSETS = ("report.html", "report.css", "report.js")


def asset(name: str) -> str:
    """The text of one of the package's web files (:data:`ASSETS`)."""
    return (resources.files(__package__) / name).read_text(encoding="utf-8")


def render_page(title: str, header: str, sections: list[str], nav_extra: str, data_json: str) -> str:
    """The whole page: the skeleton with its CSS, JavaScript and data inlined.
    header and sections are HTML; title is text (escaped here)."""
    return Template(asset("report.html")).substitute(
        title=html.escape(title), css=asset("report.css"), header=header,
        nav_extra=nav_extra, sections="\n".join(sections), data=data_json, js=asset("report.js"))
