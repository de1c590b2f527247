"""Check a rendered report in headless Chromium as a reader's browser shows it.

What is checked (the report's own page script reports the first two in its footer): every
inline figure is displayed (``Figures: N of N displayed``), the first page fits one screen of
the given size, the browser logs no console error, no parameter table shows an unestimated
zero (a value with a σ of exactly zero), and a screenshot of the first screen is written.
Used by the report tests and by ``python benchmarks/report_check.py REPORT.html``.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

#: A table cell whose σ is exactly zero: "0.031 ± 0", "-1.2 ± 0.0 ×10⁻³" (an unestimated value).
_ZERO_SIGMA = re.compile(r"±\s*0(?:\.0+)?(?:\s*(?:×10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+|%))?\s*<")


@dataclass(frozen=True)
class BrowserCheck:
    """What headless Chromium showed of a report."""

    figures: int  # inline figures in the file
    displayed: int  # of them, drawn by the browser (non-blank)
    first_page: tuple[int, int]  # (right, bottom) of the first page [CSS px]
    window: tuple[int, int]
    console_errors: list[str] = field(default_factory=list)
    zero_sigma_cells: list[str] = field(default_factory=list)
    screenshot: Path | None = None

    @property
    def ok(self) -> bool:
        w, h = self.window
        right, bottom = self.first_page
        return (self.displayed == self.figures and not self.console_errors and not self.zero_sigma_cells
                and 0 < bottom <= h and right <= w)

    def lines(self) -> list[str]:
        w, h = self.window
        return [f"figures displayed: {self.displayed} of {self.figures}",
                f"first page: right {self.first_page[0]} px, bottom {self.first_page[1]} px (window {w} x {h})",
                f"console errors: {len(self.console_errors)}" + (f" (first: {self.console_errors[0]})"
                                                                 if self.console_errors else ""),
                f"table cells with a zero σ: {len(self.zero_sigma_cells)}",
                f"screenshot: {self.screenshot}"]


def chromium() -> str | None:
    """The Chromium executable on PATH, if any."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _flags(profile: Path) -> list[str]:
    return ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0"]


def check_report(report: Path, screenshot: Path | None = None, window: tuple[int, int] = (1400, 900),
                 timeout: float = 300.0, executable: str | None = None) -> BrowserCheck:
    """Render *report* in headless Chromium and check it (see the module)."""
    exe = executable or chromium()
    if exe is None:
        raise FileNotFoundError("headless Chromium ('chromium' on PATH) is needed to check a report in a browser")
    report = Path(report).resolve()
    html = report.read_text(encoding="utf-8")
    n = html.count('class="report-figure"')
    zero = [m.group(0) for m in _ZERO_SIGMA.finditer(html)]
    w, h = window
    with tempfile.TemporaryDirectory() as tmp:
        flags = [*_flags(Path(tmp) / "profile"), f"--window-size={w},{h}"]
        dom = subprocess.run([exe, *flags, "--dump-dom", report.as_uri()], capture_output=True, text=True,
                             timeout=timeout)
        shown = re.search(r"Figures: (\d+) of (\d+) displayed", dom.stdout)
        status = re.search(r'<span id="first-page-status"[^>]*>', dom.stdout)
        right = bottom = -1
        if status:
            b = re.search(r'data-bottom="(\d+)"', status[0])
            r = re.search(r'data-right="(\d+)"', status[0])
            bottom, right = (int(b[1]) if b else -1), (int(r[1]) if r else -1)
        console = [ln for ln in dom.stderr.splitlines() if ":CONSOLE" in ln]
        if screenshot is not None:
            screenshot = Path(screenshot).resolve()
            subprocess.run([exe, *flags, f"--screenshot={screenshot}", report.as_uri()], capture_output=True,
                           timeout=timeout)
    return BrowserCheck(figures=n, displayed=int(shown[1]) if shown else 0, first_page=(right, bottom),
                        window=window, console_errors=console, zero_sigma_cells=zero,
                        screenshot=screenshot if screenshot is not None and screenshot.exists() else None)


__all__ = ["BrowserCheck", "check_report", "chromium"]
