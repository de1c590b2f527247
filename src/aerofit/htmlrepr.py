"""HTML of a result for Jupyter (``_repr_html_``): a table of its estimates or scores and its statistics."""

from __future__ import annotations

import html
from collections.abc import Sequence
from typing import Any

from .numformat import eng

_STYLE = ("border-collapse:collapse;font-size:0.9em;margin:0.3em 0", "border:1px solid #ccd;padding:2px 8px;"
          "text-align:right", "border:1px solid #ccd;padding:2px 8px;text-align:left;background:#eef1f6")


def fit_statistics(label: str, fit: Any) -> tuple[str, str]:
    """``(label, "F 99.31 %  U 0.0069  Ub 0.000  Uv 0.000  Uc 1.000  R² 0.9998")`` of a FitStatistics."""
    return label, (f"F {fit.F:.2f} %  U {fit.U:.4f}  Ub {fit.Ub:.3f}  Uv {fit.Uv:.3f}  Uc {fit.Uc:.3f}"
                   + (f"  R² {fit.R2:.4f}" if fit.R2 == fit.R2 else ""))


def result_html(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]],
                statistics: Sequence[tuple[str, Any]], note: str = "") -> str:
    """A titled table of *rows* (the estimates), a note, and a table of (label, value) *statistics*."""
    table, cell, head = _STYLE
    esc = html.escape
    out = [f'<div class="aerofit-result"><table style="{table}"><caption style="text-align:left;font-weight:600">'
           f"{esc(title)}</caption><thead><tr>" + "".join(f'<th style="{head}">{esc(c)}</th>' for c in columns)
           + "</tr></thead><tbody>"]
    for r in rows:
        out.append("<tr>" + "".join(f'<td style="{head if i == 0 else cell}">{esc(str(v))}</td>'
                                    for i, v in enumerate(r)) + "</tr>")
    out.append("</tbody></table>")
    if note:
        out.append(f'<p style="font-size:0.85em;color:#555;margin:0.2em 0">{esc(note)}</p>')
    out.append(f'<table style="{table}"><tbody>')
    for label, value in statistics:
        text = eng(value) if isinstance(value, float) else str(value)
        out.append(f'<tr><th style="{head}">{esc(label)}</th><td style="{cell}">{esc(text)}</td></tr>')
    out.append("</tbody></table></div>")
    return "".join(out)


__all__ = ["fit_statistics", "result_html"]
