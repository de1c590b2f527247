"""Frequency and damping of a free oscillation from a time history.

Used by the qualification checks (Dutch roll, short period, phugoid): the simulated and the
measured response are fitted by the same damped-sinusoid model over the same window, so the
comparison of period, damping ratio and time to half amplitude is like for like.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares


@dataclass(frozen=True)
class OscillationFit:
    """y(t) ≈ c0 + c1 t + A·exp(−ζ ω_n t)·sin(ω_d t + φ) over a window."""

    omega_n: float  # natural frequency [rad/s]
    zeta: float  # damping ratio [-]
    amplitude: float
    phase: float
    rms_residual: float
    success: bool
    message: str = ""

    @property
    def period(self) -> float:
        """Damped period [s]."""
        wd = self.omega_n * np.sqrt(max(1.0 - self.zeta**2, 1e-12))
        return float(2 * np.pi / wd)

    @property
    def time_to_half(self) -> float:
        """Time to half amplitude [s] (negative: time to double amplitude)."""
        s = self.zeta * self.omega_n
        return float(np.log(2.0) / s) if s != 0 else float("inf")

    def to_dict(self) -> dict[str, float | bool | str]:
        return {"omega_n": self.omega_n, "zeta": self.zeta, "period": self.period,
                "time_to_half": self.time_to_half, "rms_residual": self.rms_residual,
                "success": self.success, "message": self.message}


def _basis(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Columns 1, t, e^(−ζω_n t) sin(ω_d t), e^(−ζω_n t) cos(ω_d t) at x = (ln ω_n, ζ)."""
    wn, z = np.exp(x[0]), x[1]
    wd = wn * np.sqrt(max(1 - z * z, 1e-9))
    e = np.exp(-z * wn * t)
    return np.column_stack([np.ones_like(t), t, e * np.sin(wd * t), e * np.cos(wd * t)])


def fit_oscillation(t: np.ndarray, y: np.ndarray) -> OscillationFit:
    """Fit a damped sinusoid plus linear trend to (t, y) by nonlinear least squares.

    Separable least squares (variable projection, Golub & Pereyra): the model is linear in
    the trend, the amplitude and the phase (as sine and cosine amplitudes) for a given
    frequency and damping, so only (ln ω_n, ζ) are iterated, each residual being the linear
    least-squares remainder.  Same minimum as the full six-parameter fit, without the starting
    phases that one needs.  The starting frequency is the FFT peak of the detrended signal,
    from three starting damping ratios; the fit is reported as failed (``success=False``)
    rather than raised when it does not converge or the signal has no oscillation.
    """
    t = np.asarray(t, float) - float(t[0])
    y = np.asarray(y, float)
    if t.size < 8:
        return OscillationFit(np.nan, np.nan, np.nan, np.nan, np.nan, False, "fewer than 8 samples")
    yd = y - np.polyval(np.polyfit(t, y, 1), t)
    if np.ptp(yd) <= 1e-12 * max(1.0, np.max(np.abs(y))):
        return OscillationFit(np.nan, np.nan, 0.0, 0.0, 0.0, False, "no oscillation in the window")
    dt = float(np.median(np.diff(t)))
    nfft = 8 * int(2 ** np.ceil(np.log2(t.size)))
    spec = np.abs(np.fft.rfft(yd * np.hanning(t.size), nfft))
    freqs = np.fft.rfftfreq(nfft, dt) * 2 * np.pi
    spec[0] = 0.0
    w0 = float(freqs[int(np.argmax(spec))])
    w0 = max(w0, 2 * np.pi / (t[-1] + dt))

    def res(x: np.ndarray) -> np.ndarray:
        A = _basis(x, t)
        return A @ np.linalg.lstsq(A, y, rcond=None)[0] - y

    best = None
    for z0 in (0.05, 0.2, 0.5):
        try:
            r = least_squares(res, np.array([np.log(w0), z0]), bounds=([-5, -0.5], [5, 0.99]), method="trf")
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or r.cost < best.cost:
            best = r
    if best is None:
        return OscillationFit(np.nan, np.nan, np.nan, np.nan, np.nan, False, "fit failed")
    rms = float(np.sqrt(np.mean(best.fun**2)))
    ok = bool(best.success) and rms < 0.5 * np.std(yd)
    b_sin, b_cos = np.linalg.lstsq(_basis(best.x, t), y, rcond=None)[0][2:]
    # b_sin sin(ω_d t) + b_cos cos(ω_d t) = A sin(ω_d t + φ)
    amp, ph = float(np.hypot(b_sin, b_cos)), float(np.arctan2(b_cos, b_sin))
    return OscillationFit(float(np.exp(best.x[0])), float(best.x[1]), amp, float(np.mod(ph, 2 * np.pi)), rms, ok,
                          "" if ok else "poor damped-sinusoid fit")
