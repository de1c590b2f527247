"""Figures for the report (matplotlib, Agg): each returns a Figure from plain arrays.

The report embeds them as inline SVG (:func:`to_svg`: vector graphics that print sharp, text
kept as text); :func:`to_data_uri` gives a PNG data URI where a raster is wanted.
"""

from __future__ import annotations

import base64
import hashlib
import io
import re
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402


def to_data_uri(fig: Figure, dpi: int = 90) -> str:
    """PNG data URI of *fig* (the report embeds figures so it is one self-contained file)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


_PATH_TOKEN = re.compile(r"[A-Za-z]|-?\d+(?:\.\d+)?")
_PLAIN_PATH = re.compile(r"(?:[A-DF-Za-df-z]|-?\d+(?:\.\d+)?|\s)*")  # no exponent (e, E)


def _tenths(n: int) -> str:
    """*n* tenths as the shortest SVG number: 6 → ``.6``, −7 → ``-.7``, 23 → ``2.3``, 10 → ``1``."""
    sign, n = ("-" if n < 0 else ""), abs(n)
    whole, frac = divmod(n, 10)
    return sign + (str(whole) if whole or not frac else "") + (f".{frac}" if frac else "")


def _truncated(token: str) -> int:
    """A plain decimal number in tenths, the digits after the first decimal cut (``-57.09`` → −570)."""
    neg = token[0] == "-"
    whole, _, frac = (token[1:] if neg else token).partition(".")
    n = int(whole) * 10 + (int(frac[0]) if frac else 0)
    return -n if neg else n


def _round_path(m: re.Match[str]) -> str:
    """A path's ``d`` to 0.1 pt, written compactly: ``M0 275.7L237.6 275.7z``, the line segments
    that follow a point in relative steps (``M55.8 -220.6l0 2.3.6-.7``, the SVG grammar): the same
    vertices, to the 0.1 pt kept, in about half the characters.  A path with anything but
    commands and plain decimal numbers (an exponent) is only cut to 0.1 pt."""
    d = m[1]
    if not _PLAIN_PATH.fullmatch(d):
        return 'd="' + re.sub(r"\s+", " ", re.sub(r"(\d+\.\d)\d+", r"\1", d)).strip() + '"'
    out: list[str] = []
    prev = ""  # the last number written ("" after a command letter)
    last: tuple[int, int] | None = None  # the current point, where the last command was M, L or l
    relative = False  # the last command written is l
    cmd = ""
    nums: list[int] = []

    def number(t: str) -> None:
        nonlocal prev
        out.append(t if not prev or t[0] == "-" or (t[0] == "." and "." in prev) else " " + t)
        prev = t

    def flush() -> None:
        nonlocal last, prev, relative
        if cmd in ("L", "M") and len(nums) % 2 == 0 and nums:
            pts = nums
            if cmd == "L" and last is not None:
                if not relative:
                    out.append("l")
                    prev, relative = "", True
                for i in range(0, len(pts), 2):
                    number(_tenths(pts[i] - last[0]))
                    number(_tenths(pts[i + 1] - last[1]))
                    last = (pts[i], pts[i + 1])
                return
            out.append(cmd)
            prev, relative = "", False
            for v in pts:
                number(_tenths(v))
            last = (pts[-2], pts[-1])
            return
        if cmd:
            out.append(cmd)
            prev, relative = "", False
            for v in nums:
                number(_tenths(v))
        last = None

    for tok in _PATH_TOKEN.findall(d):
        if tok.isalpha():
            flush()
            cmd, nums = tok, []
        else:
            nums.append(_truncated(tok))
    flush()
    return 'd="' + "".join(out) + '"'


def _compact_style(m: re.Match[str]) -> str:
    return 'style="' + re.sub(r"\s*([:;])\s*", r"\1", m[1]).strip().rstrip(";") + '"'


# the ids matplotlib gives every group (figure_1, line2d_7, matplotlib.axis_2, ...); a gid set on
# an artist (tolerance-r, oe-0-1) has a hyphen and is kept, as is every id something refers to
_AUTO_ID = re.compile(r'\s+id="([A-Za-z][\w.]*_\d+)"')


def _compact(text: str) -> str:
    """*text* (an SVG from matplotlib) without what does not change the drawing: indentation,
    the automatic ids nothing refers to, spaces in paths and styles, and polylines written in
    relative steps (the same vertices, to the 0.1 pt the paths are kept to)."""
    refs = set(re.findall(r"url\(#([^)]+)\)", text)) | set(re.findall(r'href="#([^"]+)"', text))
    text = _AUTO_ID.sub(lambda m: m[0] if m[1] in refs else "", text)
    text = re.sub(r'\bd="([^"]*)"', _round_path, text)
    text = re.sub(r'\bstyle="([^"]*)"', _compact_style, text)
    return re.sub(r">\s+<", "><", text).strip()


def to_svg(fig: Figure, label: str = "", tight: bool = True) -> str:
    """*fig* as an inline ``<svg>`` element for an HTML page (closes the figure).

    Text stays text (``svg.fonttype = "none"``), the output is reproducible (fixed hash salt, no
    date), path coordinates are kept to 0.1 pt (0.04 mm on paper), what does not change the
    drawing is left out (:func:`_compact`), and every ``id`` is prefixed
    with a hash of the figure so that several SVGs in one document never share one (their clip
    paths would clip each other).  The root element gets ``class="report-figure"`` and, with
    *label*, ``aria-label``.  *tight*: crop to the drawn area (``bbox_inches="tight"``; a figure
    laid out to its edges draws faster without).
    """
    buf = io.StringIO()
    with plt.rc_context({"svg.fonttype": "none", "svg.hashsalt": "aerofit"}):
        fig.savefig(buf, format="svg", bbox_inches="tight" if tight else None, metadata={"Date": None})
    plt.close(fig)
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    text = re.sub(r"\s*<metadata>.*?</metadata>", "", text, count=1, flags=re.S)
    text = _compact(text)
    uid = "s" + hashlib.sha256(text.encode()).hexdigest()[:10]
    text = re.sub(r'\bid="([^"]+)"', rf'id="{uid}-\1"', text)
    text = re.sub(r"url\(#([^)]+)\)", rf"url(#{uid}-\1)", text)
    text = re.sub(r'href="#([^"]+)"', rf'href="#{uid}-\1"', text)
    label = label.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;")
    return text.replace("<svg ", f'<svg class="report-figure" role="img" aria-label="{label}" ', 1)


def _thin(n: int, most: int = 300) -> slice:
    """Every k-th sample, so at most about *most* points a line are drawn (a small figure shows no more)."""
    return slice(None, None, max(1, -(-n // most)))


def coefficient_fit(t: np.ndarray, measured: np.ndarray, estimated: np.ndarray, coefficient: str,
                    title: str = "") -> Figure:
    """Paper Fig. 2 style: flight-reconstructed vs estimated coefficient history."""
    fig, ax = plt.subplots(figsize=(7, 2.6))
    ax.plot(t, measured, color="0.2", lw=1.0, label="flight reconstructed")
    ax.plot(t, estimated, color="tab:red", lw=1.0, ls="--", label="estimated")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(coefficient)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return fig


def corrections_vs_mach(mach: Sequence[float], ratios: Mapping[str, Sequence[float]],
                        errors: Mapping[str, Sequence[float]] | None = None,
                        truth: Mapping[str, Sequence[float]] | None = None) -> Figure:
    """Paper Fig. 3: output-error correction relative to the equation-error value vs Mach."""
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for i, (name, r) in enumerate(ratios.items()):
        color = f"C{i}"
        e = None if errors is None else errors.get(name)
        ax.errorbar(mach, 100 * np.asarray(r), yerr=None if e is None else 100 * np.asarray(e), marker="o",
                    capsize=3, color=color, label=f"Δ{name} (output error)")
        if truth is not None and name in truth:
            ax.plot(mach, 100 * np.asarray(truth[name]), ls=":", color=color, label=f"Δ{name} truth")
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xlabel("Mach")
    ax.set_ylabel("correction / equation-error value [%]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return fig


def derivatives_vs_alpha(panels: Sequence[Mapping[str, Any]], title: str = "") -> Figure:
    """Paper Fig. 2: estimated derivatives against angle of attack, one curve per Mach with its
    ±2σ band, the baseline model's derivative dashed in the same colour, and where output error
    corrected the model at that Mach, the corrected model's derivative dash-dotted with its ±2σ
    band hatched.

    Each panel: ``label`` (axis title), ``alpha_deg`` (n,), ``curves``: list of ``mach``,
    ``value`` (n,), ``std`` (n,), ``baseline`` (n,) or None, and optionally ``oe``: None or
    ``value`` (n,), ``std`` (n,) of the corrected model.  The corrected curve's SVG group has
    the id ``oe-P-C`` and its band ``oe-band-P-C`` (panel P, curve C, from 0).
    """
    if not panels:
        raise ValueError("derivatives_vs_alpha: no panel to draw")
    cols = min(len(panels), 4)
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.45 * cols, 1.95 * rows + 0.35), squeeze=False)
    for ax in axes.ravel()[len(panels):]:
        ax.set_visible(False)
    any_oe = False
    for j, (ax, p) in enumerate(zip(axes.ravel(), panels, strict=False)):
        a = np.asarray(p["alpha_deg"], float)
        shown = []
        for i, c in enumerate(p["curves"]):
            color = f"C{i}"
            v, s = np.asarray(c["value"], float), np.asarray(c["std"], float)
            shown.append(v)
            if np.all(np.isfinite(s)):
                ax.fill_between(a, v - 2 * s, v + 2 * s, color=color, alpha=0.22, lw=0)
                shown += [v - 2 * s, v + 2 * s]
            ax.plot(a, v, color=color, lw=1.3, label=f"M {c['mach']:.2f}")
            oe = c.get("oe")
            if oe is not None:
                any_oe = True
                ov, os_ = np.asarray(oe["value"], float), np.asarray(oe["std"], float)
                if np.all(np.isfinite(os_)):
                    ax.fill_between(a, ov - 2 * os_, ov + 2 * os_, facecolor="none", edgecolor=color, hatch="////",
                                    alpha=0.5, lw=0).set_gid(f"oe-band-{j}-{i}")
                    shown += [ov - 2 * os_, ov + 2 * os_]
                ax.plot(a, ov, color=color, lw=1.3, ls="-.")[0].set_gid(f"oe-{j}-{i}")
                shown.append(ov)
            if c.get("baseline") is not None:
                ax.plot(a, np.asarray(c["baseline"], float), color=color, lw=1.0, ls="--")
                shown.append(np.asarray(c["baseline"], float))
        # a band as wide as the axes reads as a background: show at least ±15 % of the value
        y = np.concatenate(shown)
        y = y[np.isfinite(y)]
        if y.size:
            lo, hi = float(y.min()), float(y.max())
            half = max(0.5 * (hi - lo) * 1.15, 0.15 * float(np.max(np.abs(y))), 1e-12)
            ax.set_ylim(0.5 * (lo + hi) - half, 0.5 * (lo + hi) + half)
        ax.set_title(p["label"], fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.set_xlabel("α [deg]", fontsize=7)
    key = "— EE ±2σ, -· OE ±2σ, -- baseline" if any_oe else "— estimate ±2σ, -- baseline"
    axes[0, 0].legend(fontsize=6, loc="best", title=key, title_fontsize=6)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def validation_small(t: np.ndarray, channels: Sequence[str], flight: Mapping[str, np.ndarray],
                     baseline: Mapping[str, np.ndarray] | None, updated: Mapping[str, np.ndarray],
                     scales: Mapping[str, tuple[float, str]] | None = None, title: str = "",
                     bands: Mapping[str, float] | None = None) -> Figure:
    """One small multiple of paper Figs. 4-6: flight, original and updated model, channel above
    channel, drawn with at most about 300 points a line; laid out to its edges (no
    ``tight_layout``: ``to_svg(fig, tight=False)``).

    *bands*: per channel a tolerance in the channel's display unit (that of *scales*), shaded
    as flight ± tolerance (the objective tests' tolerance bands); the shading's SVG group has
    the id ``tolerance-<channel>``."""
    scales = scales or {}
    bands = bands or {}
    t = np.asarray(t, float)
    t = t - t[0] if t.size else t  # from the maneuver's start
    k = _thin(t.size)
    height = 0.82 * len(channels) + 0.55
    fig, axes = plt.subplots(len(channels), 1, figsize=(3.3, height), sharex=True)
    fig.subplots_adjust(left=0.2, right=0.97, top=1 - 0.25 / height, bottom=0.36 / height, hspace=0.12)
    axes = np.atleast_1d(axes)
    for ax, ch in zip(axes, channels, strict=True):
        f, unit = scales.get(ch, (1.0, ""))
        if ch in bands and np.isfinite(bands[ch]):
            fl = np.asarray(flight[ch])[k] * f
            ax.fill_between(t[k], fl - bands[ch], fl + bands[ch], color="tab:green", alpha=0.18, lw=0,
                            label="tolerance").set_gid(f"tolerance-{ch}")
        ax.plot(t[k], np.asarray(flight[ch])[k] * f, color="0.1", lw=0.9, label="flight")
        if baseline is not None and ch in baseline:
            ax.plot(t[k], np.asarray(baseline[ch])[k] * f, color="tab:blue", lw=0.8, ls="--", label="original")
        ax.plot(t[k], np.asarray(updated[ch])[k] * f, color="tab:red", lw=0.8, label="updated")
        ax.set_ylabel(f"{ch} [{unit}]" if unit else ch, fontsize=6)
        ax.tick_params(labelsize=6, length=2)
        ax.yaxis.set_major_locator(MaxNLocator(3))  # few ticks: small, and quick to draw
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.grid(alpha=0.3)
    axes[0].set_title(title, fontsize=7)
    axes[-1].set_xlabel("time from start [s]", fontsize=6, labelpad=1)
    return fig


def coefficient_fit_small(t: np.ndarray, measured: np.ndarray, modeled: np.ndarray, coefficient: str,
                          title: str = "") -> Figure:
    """One small multiple of paper Fig. 2: the flight-reconstructed coefficient and the
    equation-error model's, and below them the residual (reconstructed − modeled), drawn with
    at most about 300 points a line; laid out to its edges (``to_svg(fig, tight=False)``)."""
    t = np.asarray(t, float)
    t = t - t[0] if t.size else t
    y, yh = np.asarray(measured, float), np.asarray(modeled, float)
    k = _thin(t.size)
    height = 2.2
    fig, (ax, ar) = plt.subplots(2, 1, figsize=(3.3, height), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    fig.subplots_adjust(left=0.22, right=0.97, top=1 - 0.25 / height, bottom=0.36 / height, hspace=0.12)
    ax.plot(t[k], y[k], color="0.1", lw=0.9, label="reconstructed")
    ax.plot(t[k], yh[k], color="tab:red", lw=0.8, ls="--", label="model")
    ax.set_ylabel(coefficient, fontsize=6)
    ar.plot(t[k], (y - yh)[k], color="tab:purple", lw=0.7)
    ar.axhline(0.0, color="0.5", lw=0.6)
    ar.set_ylabel("residual", fontsize=6)
    for a in (ax, ar):
        a.tick_params(labelsize=6, length=2)
        a.yaxis.set_major_locator(MaxNLocator(3))
        a.xaxis.set_major_locator(MaxNLocator(5))
        a.grid(alpha=0.3)
    ax.set_title(title, fontsize=7)
    ar.set_xlabel("time from start [s]", fontsize=6, labelpad=1)
    return fig


def estimates_by_block(panels: Sequence[Mapping[str, Any]], title: str = "") -> Figure:
    """Calibration estimates per block, ±2σ: one small panel per parameter (``label``,
    ``blocks`` (names), ``value`` and ``std`` (one per block)), the blocks one above the other."""
    if not panels:
        raise ValueError("estimates_by_block: no panel to draw")
    cols = min(len(panels), 4)
    rows = -(-len(panels) // cols)
    nb = max(len(p["blocks"]) for p in panels)
    fig, axes = plt.subplots(rows, cols, figsize=(2.1 * cols, (0.28 * nb + 0.75) * rows + 0.3), squeeze=False)
    for ax in axes.ravel()[len(panels):]:
        ax.set_visible(False)
    for ax, p in zip(axes.ravel(), panels, strict=False):
        v, s = np.asarray(p["value"], float), np.asarray(p["std"], float)
        y = np.arange(v.size)
        ax.errorbar(v, y, xerr=np.where(np.isfinite(s), 2 * s, 0.0), fmt="o", ms=3, capsize=2, color="C0", lw=0.9)
        ax.axvline(0.0, color="0.5", lw=0.6)
        ax.set_yticks(y, [str(b) for b in p["blocks"]], fontsize=6)
        ax.set_ylim(-0.6, v.size - 0.4)
        ax.invert_yaxis()
        ax.set_title(p["label"], fontsize=7)
        ax.tick_params(axis="x", labelsize=6, length=2)
        ax.xaxis.set_major_locator(MaxNLocator(3))
        ax.grid(alpha=0.3, axis="x")
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    return fig
