"""How close can reconstructed coefficients get to the truth?  An oracle bound (issue 5).

Issue 5 asks for Theil F >= 95 % between every reconstructed coefficient and the campaign's
truth on every maneuver.  On axes a maneuver does not excite (CY, Cl, Cn on elevator inputs; CX
on lateral ones) the truth coefficient is small and its variation is the turbulence's, broadband,
while the instruments' noise (gyro noise differentiated for the angular accelerations,
accelerometer noise) covers the same band.  This script measures what any smoothing could
achieve there, on a pipeline database built from a synthetic campaign (``aerofit demo`` or
``aerofit run``):

* **pipeline F**: the stored ``reconstruct`` revision against ``truth/coefficients``;
* **raw F**: the same calibrated data reconstructed with a plain central-difference derivative
  and no smoothing (:class:`~aerofit.reconstruct.ReconstructOptions` ``derivative="deriv",
  smooth=False``);
* **oracle bound**: the best linear time-invariant filter of the raw reconstruction, built
  from the *realized* spectra of the truth S and of the raw error N (per FFT bin, gain
  S / (S + N)): residual mean square ``sum S N / (S + N) / n^2``.  It knows the truth, so no
  filter *of the reconstructed coefficient* working from the data alone can beat it; F is
  computed with rms(ŷ) ≈ rms(y).  It is not a bound for smoothing each measured channel on
  its own before the coefficient is formed, which is what the pipeline does (p, q, r and the
  accelerometers each with their own Wiener weights): where one channel's noise dominates a
  coefficient's band, that can do better.  The script counts the pairs where it did (stop 18,
  demo database: 3 of 378, by up to 1.1 points);
  Errors that are biases (calibration) are in N at 0 Hz: filtering cannot remove them, a better
  calibration could;
* **bound without bias**: the oracle bound after removing the raw error's mean (what a perfect
  bias calibration would leave to the filter).

Usage::

    .venv/bin/python benchmarks/reconstruct_bound.py --db DEMO/aerofit-db --campaign DEMO/campaign
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from aerofit.errors import NotFoundError
from aerofit.estimate.statistics import theil
from aerofit.reconstruct import reconstruct
from aerofit.reconstruct.coefficients import ReconstructOptions
from aerofit.store.database import Database

COEFFICIENTS = ("CX", "CY", "CZ", "Cl", "Cm", "Cn")
F_MIN = 95.0


def oracle_F(y: np.ndarray, y_raw: np.ndarray) -> float:
    """Theil F [%] of the per-bin Wiener filter of *y_raw* that knows the truth *y*."""
    n = y.size
    S = np.abs(np.fft.fft(y)) ** 2
    N = np.abs(np.fft.fft(y_raw - y)) ** 2
    ms = float(np.sum(S * N / np.maximum(S + N, 1e-300))) / n**2
    return 100.0 * (1.0 - np.sqrt(ms) / (2.0 * np.sqrt(np.mean(y**2))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", type=Path, required=True, help="pipeline database (reconstruct stage run)")
    ap.add_argument("--campaign", type=Path, required=True, help="campaign folder with truth/coefficients")
    args = ap.parse_args()
    rows = []
    skipped = []
    with Database.open(args.db) as db:
        ac = db.aircraft()
        for mid in db.ids():
            try:
                stored = db.maneuver(mid, "reconstruct").data
                cal = db.maneuver(mid, "calibrate").data
            except NotFoundError as exc:  # a maneuver the pipeline left out of a stage
                skipped.append(f"{mid}: {exc}")
                continue
            # without the stored (smoothed) angular accelerations reconstruct differentiates p, q, r
            plain = cal.select([k for k in cal.keys() if k not in ("pdot", "qdot", "rdot")])
            raw = reconstruct(plain, ac, ReconstructOptions(derivative="deriv", smooth=False))
            truth = pd.read_parquet(args.campaign / "truth" / "coefficients" / f"{mid}.parquet")
            for k in COEFFICIENTS:
                y = truth[k].to_numpy()
                n = min(y.size, stored.n)
                y, yp, yr = y[:n], np.asarray(stored[k], float)[:n], np.asarray(raw[k], float)[:n]
                rows.append((mid, k, float(theil(y, yp).F), float(theil(y, yr).F), oracle_F(y, yr),
                             oracle_F(y, yr - np.mean(yr - y))))
    for line in skipped:
        print(f"skipped {line}")
    below = [r for r in rows if r[2] < F_MIN]
    print(f"{len(rows)} (maneuver, coefficient) pairs; pipeline F < {F_MIN:g} %: {len(below)}; "
          f"of these, the oracle bound is < {F_MIN:g} % on {sum(r[4] < F_MIN for r in below)}, "
          f"without the bias on {sum(r[5] < F_MIN for r in below)}")
    for k in COEFFICIENTS:
        rs = [r for r in below if r[1] == k]
        if rs:
            print(f"  {k}: {len(rs)} below (worst {min(r[2] for r in rs):.1f} %); bound below {F_MIN:g} % on "
                  f"{sum(r[4] < F_MIN for r in rs)} ({sum(r[5] < F_MIN for r in rs)} without the bias); median "
                  f"pipeline / bound / without bias {np.median([r[2] for r in rs]):.1f} / "
                  f"{np.median([r[4] for r in rs]):.1f} / {np.median([r[5] for r in rs]):.1f} %")
    above = [r for r in rows if r[2] > r[4]]
    if above:
        print(f"pipeline F above the bound (it filters the channels, not the coefficient): {len(above)} pairs, "
              f"by up to {max(r[2] - r[4] for r in above):.2f} points")
    print("worst cases (pipeline F, raw F, oracle bound, bound without bias):")
    for mid, k, fp, fr, fo, fb in sorted(below, key=lambda r: r[2])[:12]:
        print(f"  {mid:30s} {k:3s} {fp:5.1f} {fr:6.1f} {fo:6.1f} {fb:6.1f}")


if __name__ == "__main__":
    main()
