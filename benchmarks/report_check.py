"""Check a rendered report in headless Chromium (the demo's, or any): ``python benchmarks/report_check.py DIR/report.html``.

Prints what :func:`aerofit.report.browser.check_report` found -- every figure displayed, the
first page within 1400 x 900, no console error, no table cell with a zero σ -- writes the first
screen's screenshot beside the report (``report-first-page.png``) and exits 1 when a check
fails.  The tests run the same checks on a small database's report; this runs them on the demo's
(a 5-minute demo is too long for the test suite).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from aerofit.report.browser import check_report


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path)
    ap.add_argument("--screenshot", type=Path, help="PNG path (default: beside the report)")
    args = ap.parse_args()
    png = args.screenshot or args.report.with_name("report-first-page.png")
    t0 = time.perf_counter()
    res = check_report(args.report, png)
    print(f"{args.report} ({args.report.stat().st_size / 1e6:.2f} MB), checked in {time.perf_counter() - t0:.1f} s")
    for line in res.lines():
        print("  " + line)
    print("  all checks passed" if res.ok else "  FAILED")
    return 0 if res.ok else 1


if __name__ == "__main__":
    sys.exit(main())
