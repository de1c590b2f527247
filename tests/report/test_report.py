"""The HTML report: self-contained, escapes input, and displays in headless Chromium."""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from aerofit.report import render_report
from aerofit.report.figures import coefficient_fit, to_data_uri

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# CI installs Debian chromium (.ci/run) and must run these tests; elsewhere they need chromium on PATH.
needs_chromium = pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"), reason="Debian chromium not installed")


def _flags(tmp_path):
    return ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0"]


def _context():
    t = np.linspace(0, 10, 200)
    fig = coefficient_fit(t, np.sin(t), 0.95 * np.sin(t), "Cl_s", "test")
    return {
        "title": "Test <report>",
        "summary": [("maneuvers", 3), ("F", 91.234)],
        "warnings": ["fit of Cn on group X did not converge"],
        "fits": {"tables": [{"title": "Fit", "columns": ["coef", "F", "pass"], "rows": [["Cl", 86.8, True]]}],
                 "figures": [{"title": "Fig. 2", "uri": to_data_uri(fig)}]},
        "provenance": {"items": {"sha256": "abc"}},
    }


def test_report_is_self_contained_and_escaped(tmp_path):
    out = render_report(_context(), tmp_path / "r.html")
    html = out.read_text()
    assert "Test &lt;report&gt;" in html  # title escaped (jinja autoescape)
    assert "data:image/png;base64," in html
    assert 'src="http' not in html and "<link" not in html  # nothing external
    assert "This stage was not run" in html  # missing sections say so
    assert "did not converge" in html


@needs_chromium
def test_chromium_renders_report_with_figures(tmp_path):
    out = render_report(_context(), tmp_path / "r.html")
    flags = _flags(tmp_path)
    dom = subprocess.run([CHROMIUM, *flags, "--dump-dom", out.as_uri()], capture_output=True, text=True, timeout=120)
    assert "Figures: 1 of 1 displayed" in dom.stdout, dom.stdout[-500:]
    console = [ln for ln in dom.stderr.splitlines() if ":CONSOLE" in ln]
    assert not console, console
    png = tmp_path / "shot.png"
    subprocess.run([CHROMIUM, *flags, f"--screenshot={png}", "--window-size=1100,1400", out.as_uri()],
                   capture_output=True, timeout=120)
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000  # a real, non-blank page


@needs_chromium
def test_chromium_draws_every_figure_and_the_first_page_fits_one_screen(validated_report, tmp_path):
    """The report of a database (tests/report/conftest.py): every figure (inline SVG) drawn, no
    console error, the first page within 1400 × 900, no table cell with a zero σ; its screenshot
    is kept as the test's artifact (first-page-1400x900.png under the test's tmp path).  The same
    checks as ``python benchmarks/report_check.py`` runs on the demo's report."""
    from aerofit.report.browser import check_report

    png = tmp_path / "first-page-1400x900.png"
    res = check_report(validated_report, png, window=(1400, 900), executable=CHROMIUM)
    assert res.figures >= 6 and res.displayed == res.figures, res.lines()
    assert not res.console_errors and not res.zero_sigma_cells, res.lines()
    right, bottom = res.first_page
    assert 200 < bottom <= 900 and right <= 1400, res.lines()
    assert res.ok
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000  # a real, non-blank page


def test_a_cell_with_a_zero_sigma_is_found():
    # Constructed cells: an unestimated value prints with σ exactly 0; estimated ones do not.
    from aerofit.report.browser import _ZERO_SIGMA

    bad = ["<td>0.031 ± 0</td>", "<td>-1.2 ± 0.0 ×10⁻³</td>", "<td>+2.0 ± 0 %</td>"]
    good = ["<td>0.0 ± 1.2 ×10⁻³</td>", "<td>0.031 ± 0.002</td>", "<td>5.0 ± 0.05</td>"]
    assert all(_ZERO_SIGMA.search(c) for c in bad)
    assert not any(_ZERO_SIGMA.search(c) for c in good)


@needs_chromium
def test_chromium_opens_a_figure_enlarged(validated_report, tmp_path):
    """``#enlarge=ID`` opens the figure of that id in the page's dialog (the function a click
    calls), scaled up to the window: the small multiple of one maneuver's validation, 300 px
    wide in its grid, at least 1.5 times that in a 1400 × 900 window (the dump shows it in the
    dialog, once in the document); without the link the dialog stays closed."""
    html = validated_report.read_text(encoding="utf-8")
    fid = "validation-lat125"  # a maneuver's validation figure has the maneuver's id
    assert re.search(rf'<figure class="zoomable" id="{fid}"[^>]*><svg[^>]*aria-label="lat125 validation"', html)
    flags = [*_flags(tmp_path), "--window-size=1400,900"]
    dom = subprocess.run([CHROMIUM, *flags, "--dump-dom", f"{validated_report.as_uri()}#enlarge={fid}"],
                         capture_output=True, text=True, timeout=120)
    dialog = re.search(r"<dialog[^>]*>.*?</dialog>", dom.stdout, re.S)
    assert dialog, dom.stdout[-500:]
    head = re.match(r"<dialog[^>]*>", dialog[0])[0]
    assert " open" in head and f'data-figure="{fid}"' in head, head
    assert 'aria-label="lat125 validation"' in dialog[0]  # the figure itself is in the dialog
    assert dom.stdout.count('aria-label="lat125 validation"') == 1  # moved, not copied
    inline = int(re.search(r'data-inline-width="(\d+)"', head)[1])
    shown = int(re.search(r'data-width="(\d+)"', head)[1])
    assert 200 < inline < 500 and 1.5 * inline <= shown <= 1400, head
    console = [ln for ln in dom.stderr.splitlines() if ":CONSOLE" in ln]
    assert not console, console
    closed = subprocess.run([CHROMIUM, *flags, "--dump-dom", validated_report.as_uri()], capture_output=True,
                            text=True, timeout=120)
    assert " open" not in re.search(r'<dialog id="figure-zoom"[^>]*>', closed.stdout)[0]


@needs_chromium
def test_chromium_draws_the_compact_svg_as_matplotlibs_own(tmp_path):
    """to_svg's compact SVG (relative steps, no indentation, no unreferenced ids) draws what
    matplotlib's own SVG of the same figure draws with its paths cut to 0.1 pt (what the report
    wrote before the compaction): the two screenshots agree pixel for pixel, to anti-aliasing
    shades (8 of 255; up to 32 on a few edge pixels)."""
    import io

    import matplotlib.pyplot as plt
    from PIL import Image

    from aerofit.report.figures import derivatives_vs_alpha, to_svg, validation_small

    t = np.linspace(100.0, 110.0, 2001)
    y = {c: np.sin(t + k) for k, c in enumerate(("p", "r", "phi"))}

    def figures():
        a = np.linspace(-2, 10, 41)
        curve = {"mach": 0.4, "value": -1.1 + 0.01 * a, "std": np.full(41, 0.01), "baseline": np.full(41, -1.0),
                 "oe": {"value": -1.0 + 0.01 * a, "std": np.full(41, 0.02)}}
        return [validation_small(t, list(y), y, {c: 0.9 * v for c, v in y.items()}, y, title="m", bands={"p": 0.1}),
                derivatives_vs_alpha([{"label": "∂Cm/∂α", "alpha_deg": a, "curves": [curve]}] * 2, "Cm")]

    def own(fig):
        buf = io.StringIO()
        with plt.rc_context({"svg.fonttype": "none", "svg.hashsalt": "aerofit"}):
            fig.savefig(buf, format="svg", metadata={"Date": None})
        plt.close(fig)
        text = buf.getvalue()
        return re.sub(r'\bd="[^"]*"', lambda m: re.sub(r"(\d+\.\d)\d+", r"\1", m[0]), text[text.index("<svg"):])

    pages = {"own": [own(f) for f in figures()], "compact": [to_svg(f, tight=False) for f in figures()]}
    shots = {}
    for name, svgs in pages.items():
        page = tmp_path / f"{name}.html"
        page.write_text("<!DOCTYPE html><html><body style='margin:0'>" + "".join(f"<div>{s.strip()}</div>" for s in svgs)
                        + "</body></html>", encoding="utf-8")
        png = tmp_path / f"{name}.png"
        subprocess.run([CHROMIUM, *_flags(tmp_path), f"--screenshot={png}", "--window-size=900,1000", page.as_uri()],
                       capture_output=True, timeout=120)
        shots[name] = np.asarray(Image.open(png).convert("L"), float)
    assert shots["own"].shape == shots["compact"].shape
    assert shots["own"].min() < 100  # something is drawn
    diff = np.abs(shots["own"] - shots["compact"])
    # relative steps are summed by the renderer in single precision: a few edge pixels shade apart
    assert diff.max() <= 32 and (diff > 8).sum() <= 20, ((diff > 8).sum(), diff.max())
