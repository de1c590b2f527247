"""The equation-error band chosen from the data's noise spectrum (``EquationError(band_hz="auto")``).

Why a band at all: a reconstructed coefficient is smoothed (the Wiener-weighted Fourier
smoother of the specific force, and of the rates before they are differentiated into angular
accelerations) while its regressors are the measured, noisy states and controls.  Fitting every
frequency then biases the rate and control derivatives twice over: the coefficient lacks the
part of the response the smoother took off (near and above its cut-off) that the regressors
still carry, and the regressors' own noise (a noisy rate is a regressor with errors) pulls its
derivative towards zero.  :func:`~aerofit.estimate.equation_error.regression.band_limit` removes
both by low-passing the coefficient and every regressor by one filter; this module chooses the
filter's frequency from the data.

The rule (:func:`choose_band`), per fitted coefficient:

1. For each maneuver (each contiguous segment of at least :data:`MIN_SEGMENT` samples) and each
   signal of the fit -- the coefficient and every regressor column that is not constant on the
   segment -- the sine-series spectrum of the signal, its end-to-end line removed (the basis
   ``band_limit`` filters in), gives the **noise edge**: the cut-off the reconstruction's
   Wiener smoother (:func:`aerofit.preprocess.smoothing.wiener_weights`) finds for it, i.e. the
   highest frequency whose coefficient stands above the flat noise floor (the robust rms of the
   upper half of the spectrum, the median of the squared coefficients over that of chi-square(1))
   by the universal threshold ``sqrt(2 ln K)``, before a long run of coefficients in the noise.
   A noise-free smooth signal meets its own decaying spectrum's upper-half level instead, high
   up; a signal of pure noise has its edge at zero.
2. A maneuver's edge is the lowest edge of its *excited* signals (the signal named in the
   record as ``limited_by``): above it, some part of the fit is noise, or has been smoothed
   away.  A signal is excited when its signal power (the energy of its spectrum up to its edge
   above the floor) is at least :data:`EXCITED_SNR` times its noise power (the floor over the
   whole spectrum); one that is not (the rudder of an aileron doublet: a recorded trim and the
   sensor's noise, a few noise coefficients over the threshold by chance) carries no response
   the band could keep or lose, and its edge -- the noise's -- says nothing about the fit, so it
   is left out (named in ``unexcited``).
3. The band is :data:`EDGE_FRACTION` (one half) of the lowest maneuver edge: the band filter,
   ``1 / (1 + (f / band)^6)``, then passes 1.5 % at the edge, and the Wiener smoother, whose
   weights fall like the same sixth-order curve about its cut-off, still passes 98.5 % at the
   band frequency.
4. The band is clipped to ``[MIN_BAND_HZ, MAX_NYQUIST_FRACTION × Nyquist]`` (the Nyquist
   frequency of the most coarsely sampled maneuver), so that a maneuver of pure noise cannot
   take the band to zero and the filter's roll-off stays inside the sampled range.

The choice, the rule and every maneuver's edge are returned as a :class:`BandChoice` and
stored in the fit's ``settings`` (``band_hz``, ``band_rule``, ``band_auto``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.fft

from ...preprocess.smoothing import wiener_weights

#: The band as a fraction of the lowest noise edge.
EDGE_FRACTION = 0.5
#: The lowest band chosen [Hz]: a floor, so that a signal of pure noise cannot take the band to
#: zero.  A band this low already passes a 0.5 Hz short period at 4 % only; a fit clipped to it
#: says so (``clipped = "min"``), and its maneuvers are too noisy for the band-limited fit.
MIN_BAND_HZ = 0.3
#: The highest band chosen, as a fraction of the Nyquist frequency.
MAX_NYQUIST_FRACTION = 0.4
#: Contiguous segments shorter than this are not used to estimate an edge.
MIN_SEGMENT = 64
#: A signal sets an edge only when its signal power is this many times its noise power (an
#: unexcited regressor, a trim value plus noise, has a few per cent at most; a control or rate
#: the maneuver moves, tens to thousands).
EXCITED_SNR = 1.0

RULE = (f"auto: {EDGE_FRACTION:g} x the lowest noise edge over the maneuvers' excited coefficient and regressors "
        "(the Wiener smoother's cut-off of each signal: where its sine-series spectrum meets the flat "
        f"noise floor of the upper half of the spectrum; excited: signal power >= {EXCITED_SNR:g} x "
        "noise power), clipped to "
        f"[{MIN_BAND_HZ:g} Hz, {MAX_NYQUIST_FRACTION:g} x Nyquist]")


@dataclass(frozen=True)
class BandChoice:
    """The band chosen for one coefficient's fit and why.

    Attributes
    ----------
    band_hz : float
        The band [Hz] the fit uses.
    edges : dict
        ``{maneuver_id: {"edge_hz": float or None, "limited_by": str or None, "unexcited": [str]}}``:
        each maneuver's lowest noise edge and the signal (the coefficient's name or a parameter's
        regressor column) that sets it, None where no segment was long enough or nothing is
        excited; and the signals left out as not excited.
    limited_by : str
        The maneuver and signal that set the band (or the clip that did).
    clipped : str or None
        ``"min"`` or ``"max"`` where the clip set the band.
    nyquist_hz : float
        The lowest Nyquist frequency over the maneuvers.
    """

    band_hz: float
    edges: dict[str, dict[str, Any]]
    limited_by: str
    clipped: str | None
    nyquist_hz: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the rule, the band, the limits and every maneuver's edge."""
        return {"rule": RULE, "band_hz": self.band_hz, "limited_by": self.limited_by, "clipped": self.clipped,
                "edge_fraction": EDGE_FRACTION, "min_hz": MIN_BAND_HZ,
                "max_hz": MAX_NYQUIST_FRACTION * self.nyquist_hz, "nyquist_hz": self.nyquist_hz,
                "per_maneuver": {k: dict(v) for k, v in self.edges.items()}}

    def describe(self) -> str:
        """One line for a summary."""
        clip = f", clipped to the {'minimum' if self.clipped == 'min' else 'maximum'}" if self.clipped else ""
        return (f"below {self.band_hz:.3g} Hz chosen from the noise spectrum ({EDGE_FRACTION:g} x the lowest "
                f"noise edge, set by {self.limited_by}{clip})")


def noise_edge(x: np.ndarray, dt: float) -> float:
    """The frequency [Hz] where *x*'s sine-series spectrum meets its noise floor (see the module).

    *x* is one uniformly sampled segment; its line through the end samples is removed first.
    Returns the highest frequency of the series where the upper half of the spectrum is exactly
    zero (no floor to meet), and 0 where no coefficient stands above the floor (pure noise).
    """
    return edge_and_excitation(x, dt)[0]


def edge_and_excitation(x: np.ndarray, dt: float) -> tuple[float, float]:
    """(noise edge [Hz], excitation): the edge of :func:`noise_edge` and the signal-to-noise power
    ratio: the energy of the spectrum up to the edge above the floor over the floor's energy over
    the whole spectrum (inf without noise, about 0 for pure noise)."""
    m = x.size
    line = x[0] + (x[-1] - x[0]) * (np.arange(m) / (m - 1))
    b = scipy.fft.dst((x - line)[1:-1], type=1) / (m - 1)
    k = np.arange(1, m - 1, dtype=float)
    _, k_cut = wiener_weights(b, k)
    hi = b[k > k.size / 2]
    n0sq = float(np.median(hi**2) / 0.4549) if hi.size else 0.0
    inside = k <= k_cut
    if not inside.any():
        snr = 0.0
    elif n0sq == 0.0:
        snr = math.inf
    else:
        snr = float(np.sum(np.maximum(b[inside] ** 2 - n0sq, 0.0))) / (n0sq * b.size)
    return float(k_cut) / (2.0 * (m - 1) * dt), snr


def _segments(t: np.ndarray | None, n: int) -> tuple[list[np.ndarray], float]:
    tt = np.arange(n, dtype=float) if t is None else np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(tt))) if n > 1 else 1.0
    cuts = np.flatnonzero(np.diff(tt) > 1.5 * dt) + 1
    return [s for s in np.split(np.arange(n), cuts) if s.size >= MIN_SEGMENT], dt


def maneuver_edge(X: np.ndarray, y: np.ndarray, t: np.ndarray | None, names: Sequence[str], coefficient: str,
                  unexcited: list[str] | None = None) -> tuple[float | None, str | None, float]:
    """(lowest noise edge [Hz], the signal that sets it, Nyquist [Hz]) of one maneuver's design block.

    Signals: the coefficient *y* and each column of *X* (named by its parameter) that is not
    constant on the segment and is excited (:data:`EXCITED_SNR`; the others are appended to
    *unexcited*); None where no segment has :data:`MIN_SEGMENT` samples or no signal is excited.
    """
    segs, dt = _segments(t, y.size)
    nyq = 0.5 / dt
    best: float | None = None
    who: str | None = None
    signals = [(coefficient, y)] + [(f"{n} regressor", X[:, j]) for j, n in enumerate(names)]
    for seg in segs:
        for name, s in signals:
            v = s[seg]
            if not np.all(np.isfinite(v)) or float(np.ptp(v)) <= 1e-12 * max(float(np.max(np.abs(v))), 1e-300):
                continue  # constant (bias, or an increment that is off here)
            e, snr = edge_and_excitation(v, dt)
            if snr < EXCITED_SNR:
                if unexcited is not None and name not in unexcited:
                    unexcited.append(name)
                continue
            if best is None or e < best:
                best, who = e, name
    return best, who, nyq


def choose_band(blocks: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray | None]], names: Sequence[str],
                coefficient: str) -> BandChoice:
    """The band for one coefficient's fit from its maneuvers' design blocks (the rule: module docstring).

    Parameters
    ----------
    blocks : sequence of (maneuver_id, X, y, t)
        Each maneuver's unfiltered design matrix, coefficient and time [s] (None: unit steps).
    names : the parameter of each column of X.
    coefficient : the coefficient's name (for ``limited_by``).
    """
    edges: dict[str, dict[str, Any]] = {}
    low: float | None = None
    low_by = ""
    nyq = math.inf
    for mid, X, y, t in blocks:
        quiet: list[str] = []
        e, who, ny = maneuver_edge(X, y, t, names, coefficient, quiet)
        nyq = min(nyq, ny)
        edges[mid] = {"edge_hz": e, "limited_by": who, "unexcited": quiet}
        if e is not None and (low is None or e < low):
            low, low_by = e, f"{who} of maneuver {mid}"
    if not math.isfinite(nyq):
        nyq = 0.5
    hi = MAX_NYQUIST_FRACTION * nyq
    if low is None:
        return BandChoice(hi, edges, "no segment long enough to estimate an edge", "max", nyq)
    band = EDGE_FRACTION * low
    clipped = None
    if band < MIN_BAND_HZ:
        band, clipped = MIN_BAND_HZ, "min"
    if band > hi:
        band, clipped = hi, "max"
    return BandChoice(float(band), edges, low_by, clipped, float(nyq))


__all__ = ["EDGE_FRACTION", "EXCITED_SNR", "MAX_NYQUIST_FRACTION", "MIN_BAND_HZ", "MIN_SEGMENT", "RULE", "BandChoice",
           "choose_band", "edge_and_excitation", "maneuver_edge", "noise_edge"]
