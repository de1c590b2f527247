"""The customer report: one self-contained HTML file (figures embedded as inline SVG, or as
data URIs).

:func:`render_report` takes a plain mapping (so each stage contributes its own results
without importing the others) and writes the file atomically.  An ``overview`` comes first
(the first page: validation, the largest changes, what was left out); sections whose data
are missing say so instead of disappearing, and every warning (a fit that did not converge,
a simulation that diverged) is listed at the top.
"""

from __future__ import annotations

import datetime as _dt
import platform
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jinja2

from .. import __version__
from .._cliutil import write_text_atomic

_TEMPLATES = Path(__file__).parent / "templates"

SECTIONS = (
    ("campaign", "Flight-test campaign"),
    ("calibration", "Data compatibility (sensor calibration)"),
    ("fits", "Equation-error fits per analysis group"),
    ("parameters", "Parameter estimates"),
    ("ee_histories", "Equation-error fits: reconstructed vs model"),
    ("derivatives", "Derivatives against angle of attack"),
    ("flap_effects", "Flap and gear effects"),
    ("output_error", "Output-error corrections"),
    ("validation", "Validation against flight"),
    ("qualification", "Simulator qualification checks"),
    ("provenance", "Provenance"),
)


def _fmt(value: Any, digits: int = 4) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if value != value:  # NaN
            return "–"
        return f"{value:.{digits}g}"
    if value is None:
        return "–"
    return str(value)


FIGURE_LISTS = ("figures", "flow", "multiples")


def _with_figure_ids(key: str, sec: Mapping[str, Any] | None) -> Mapping[str, Any] | None:
    """*sec* with an ``id`` on each of its figures (``KEY-fig-N``, counted over the section's
    figure lists in the order drawn) unless it has one: the target of a link that opens the
    figure enlarged (``#enlarge=ID``).  The caller's mappings are not changed."""
    if not sec or not any(sec.get(k) for k in FIGURE_LISTS):
        return sec
    out = dict(sec)
    n = 0
    for k in FIGURE_LISTS:
        figs = []
        for fig in sec.get(k) or []:
            n += 1
            figs.append(fig if "id" in fig else {**fig, "id": f"{key}-fig-{n}"})
        if k in sec:
            out[k] = figs
    return out


def render_report(context: Mapping[str, Any], out: str | Path) -> Path:
    """Render *context* to the HTML file *out* and return its path.

    Expected keys (all optional): ``title``, ``summary`` (list of (label, value)),
    ``warnings`` (list of str), ``overview`` (the first page: ``text``, ``tables``,
    ``left_out`` and ``left_out_more`` (lists of str), ``changes_note``), and per section in
    :data:`SECTIONS` a mapping with ``text`` (str), ``tables`` (list of {title, columns, rows,
    note}), ``figures`` (list of {title, svg or uri, caption, id}), ``flow`` (figures side by
    side as they fit) and ``multiples`` (small figures in a grid), plus ``provenance`` (mapping
    of str to value).

    Every figure can be opened enlarged in the page (a click, or Enter on the focused figure;
    Esc closes), by a small inline script and the HTML ``<dialog>`` element, so the file stays
    self-contained; a link to ``#enlarge=ID`` opens the figure of that id (its ``id``, else
    ``SECTION-fig-N``).
    """
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(_TEMPLATES), autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
    )
    env.filters["fmt"] = _fmt
    template = env.get_template("report.html.j2")
    sections = []
    for key, heading in SECTIONS:
        sec = _with_figure_ids(key, context.get(key))
        sections.append({"key": key, "heading": heading, "data": sec or {}, "present": bool(sec)})
    html = template.render(
        title=context.get("title", "aerofit report"),
        generated=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        version=__version__,
        python=platform.python_version(),
        summary=context.get("summary", []),
        overview=context.get("overview") or {},
        warnings=context.get("warnings", []),
        sections=sections,
    )
    out = Path(out)
    write_text_atomic(out, html)
    return out
