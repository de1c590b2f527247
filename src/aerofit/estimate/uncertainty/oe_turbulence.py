"""Turbulence the output-error fit does not model, carried into its standard errors.

Output error treats every difference between measured and simulated outputs as measurement
noise.  In turbulence part of it is the aircraft's response to the gusts (process noise).  In
a 20-second maneuver that response is a few oscillations of the Dutch roll, in the same band
as the response to the controls, so the fit takes part of it for the model: the estimates move
by more than their Cramér–Rao bounds say, which count only the measurement noise.  A
filter-error method would model the gusts; this module measures what they do to the estimates
instead, by simulation, and widens the standard errors accordingly:

* *draws* Dryden gust histories of unit intensity (:func:`aerofit.sim.turbulence.dryden_gusts`,
  MIL-HDBK-1797 scale lengths at the maneuver's altitude, frozen at its mean airspeed) are
  flown through the fitted model; their output responses Δy_d are what such turbulence adds to
  the data;
* :meth:`~aerofit.estimate.output_error.estimator.OutputErrorEstimator.data_sensitivity` gives how far
  the estimate moves on the data plus Δy_d (one Gauss-Newton step, no new fit), and what of
  Δy_d the moved model leaves in the residual; the moves scale with the intensity σ, and σ²
  times their sample covariance is the turbulence's covariance of the estimates;
* σ is estimated from the fit's own residuals unless given: per output, the residual variance
  less its white-noise part (half the variance of its first differences) is matched, in least
  squares over the outputs, to σ² times the same statistic of what the gusts leave in the
  residual.  Model error left in the residuals counts as turbulence here: the σ it gives errs
  on the large side.

The result carries it (``turbulence``, ``std_turbulence``, in ``std_total``), and
:func:`~aerofit.estimate.output_error.estimator.average_by_mach` adds it, independent between maneuvers,
to ``std_total`` of each Mach point.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ...aero.model import AeroModel
from ...errors import EstimationError
from ...records import Maneuver
from ...sim.turbulence import Dryden, dryden_gusts
from ..output_error.estimator import OutputErrorEstimator, OutputErrorResult

__all__ = ["propagate_turbulence", "turbulence_intensity"]

_GUSTS = ("gust_u", "gust_v", "gust_w")


def turbulence_intensity(residual: np.ndarray, responses: np.ndarray) -> float:
    """σ [m/s] of the turbulence that explains the residuals' excess over white noise.

    *residual* (n, n_y): measured minus simulated; *responses* (draws, n, n_y): what unit-intensity
    gusts leave in the residual (their output response less what the re-fitted model absorbs).
    Per output the residual's variance less its white-noise estimate (half the variance of its
    first differences) is matched to σ² times the same statistic of the responses, in least
    squares over the outputs, each relative to its residual variance.  Outputs with no response
    are ignored; 0 when nothing is in excess.
    """
    e = np.asarray(residual, float)
    R = np.asarray(responses, float)
    v = np.nanvar(e, axis=0)
    excess = np.maximum(v - 0.5 * np.nanvar(np.diff(e, axis=0), axis=0), 0.0)
    # the same statistic of the gust responses: their own high-frequency part counts as "white" too
    g2 = np.mean(np.nanvar(R, axis=1) - 0.5 * np.nanvar(np.diff(R, axis=1), axis=1), axis=0)
    ok = (g2 > 0) & (v > 0) & np.isfinite(g2) & np.isfinite(v)
    if not ok.any():
        return 0.0
    a, b = excess[ok] / v[ok], g2[ok] / v[ok]
    return float(math.sqrt(max(float(a @ b) / float(b @ b), 0.0)))


def propagate_turbulence(
    estimator: OutputErrorEstimator,
    result: OutputErrorResult,
    model: AeroModel,
    maneuver: Maneuver,
    aircraft: Any,
    *,
    intensity: float | None = None,
    draws: int = 30,
    seed: int = 0,
    resolved_spacing: float | None = None,
    credit_resolved: bool = False,
    **sim_options: Any,
) -> OutputErrorResult:
    """*result* with the turbulence's effect on its estimates (``turbulence``, ``std_total``).

    Parameters
    ----------
    estimator, result, model, maneuver, aircraft, sim_options
        The fit as made: ``result = estimator.fit(model, [maneuver], aircraft, **sim_options)``.
    intensity : float, optional
        Dryden σ [m/s] (all three components); default: estimated from the residuals
        (:func:`turbulence_intensity`).
    draws : int
        Gust histories simulated (the covariance's sampling error is about 1/√(2·draws)).
    seed : int
        Of the first gust history (the others take the next seeds): the same seed, the same σ.
    resolved_spacing : float, optional
        When the fit flies in wind channels that already follow the slow gusts -- the
        calibration's per-maneuver wind splines (``calibrated_wind`` with the compatibility
        option ``wind_variation``), knots every *resolved_spacing* seconds -- the residuals only
        hold what those channels cannot follow: the intensity is estimated from the simulated
        gusts less their least-squares projection on the same cubic B-splines (matching the
        residuals against the whole spectrum would underestimate the intensity, most where the
        gusts are slow).
    credit_resolved : bool
        Also leave the slow part out of the gusts' effect on the estimates.  That credits the
        splines with following the slow gusts exactly; their estimates are shrunk and noisy,
        and where the gusts are mostly slow (low airspeed, L/V of several seconds) the credit
        leaves out most of the effect, and the standard errors come out too small.  Default:
        the effect of the whole spectrum (conservative).
    """
    if result.filter_error:
        raise EstimationError("a filter-error fit estimates the turbulence as process noise: its standard errors "
                              "already hold it; propagate_turbulence is for output-error fits")
    if len(result.maneuvers) != 1 or result.maneuver_ids[0] != maneuver.id:
        raise EstimationError("propagate_turbulence works on a one-maneuver result of the given maneuver "
                              f"(result has {list(result.maneuver_ids)}, maneuver is {maneuver.id!r})")
    if sim_options.get("recorded_gusts"):
        raise EstimationError("propagate_turbulence: the fit already flew recorded gusts; nothing left to propagate")
    if draws < 2:
        raise EstimationError(f"draws must be at least 2, got {draws}")
    if credit_resolved and resolved_spacing is None:
        raise EstimationError("credit_resolved needs resolved_spacing (the wind splines' knot spacing)")
    th = maneuver.data
    t = np.asarray(th.t, float)
    V = float(np.nanmean(np.asarray(th["V"], float)))
    h = float(np.nanmean(np.asarray(th["h"], float))) if "h" in th else 3000.0
    n = result.maneuvers[0].measured.shape[0]
    nominal = estimator.simulated_outputs(result, model, [maneuver], aircraft, **sim_options)[0]
    slow = None
    if resolved_spacing is not None:
        from ...preprocess.compatibility import wind_spline

        slow = wind_spline(t, float(resolved_spacing))[1]

    def gusty_data(fast: bool) -> list[list[Maneuver]]:
        """The maneuver plus each unit-intensity gust history's output response (less the gusts'
        slow part when *fast*); the estimate's moves on them scale with the intensity."""
        out = []
        for d in range(draws):
            g = dryden_gusts(t, V, h, Dryden(intensity=1.0, seed=seed + d))
            if fast and slow is not None:
                g = g - slow @ np.linalg.lstsq(slow, g, rcond=None)[0]
            gusty = Maneuver(maneuver.meta, th.with_channels({c: g[:, j] for j, c in enumerate(_GUSTS)}))
            y = estimator.simulated_outputs(result, model, [gusty], aircraft, recorded_gusts=True, **sim_options)[0]
            chans = {}
            for j, o in enumerate(result.output_names):
                v = np.array(th[o], float)
                v[:n] += y[:n, j] - nominal[:n, j]
                chans[o] = v
            out.append([Maneuver(maneuver.meta, th.with_channels(chans))])
        return out

    # the effect on the estimates: the whole spectrum unless credited; the intensity: from what
    # the residuals hold (both from one data_sensitivity call when they differ)
    effect = gusty_data(fast=slow is not None and credit_resolved)
    seen = [] if slow is None or credit_resolved or intensity is not None else gusty_data(fast=True)
    dz_all, left_all = estimator.data_sensitivity(result, model, [maneuver], effect + seen, aircraft,
                                                  with_residuals=True, **sim_options)
    dz = dz_all[:draws]
    left = left_all[draws:] if seen else left_all
    mf = result.maneuvers[0]
    sigma = (turbulence_intensity(mf.measured - mf.simulated, np.array([p[0] for p in left]))
             if intensity is None else float(intensity))
    if not (math.isfinite(sigma) and sigma >= 0):
        raise EstimationError(f"turbulence intensity must be a non-negative number, got {sigma!r}")
    pa = len(result.parameter_names)
    L, _ = Dryden(intensity=1.0).parameters(h)
    G = dz[:, :pa]
    cov = sigma ** 2 * (G.T @ G) / draws
    return replace(result, turbulence={"intensity": sigma, "estimated": intensity is None,
                                       "scale_lengths": [float(x) for x in L], "draws": int(draws),
                                       "resolved_spacing": resolved_spacing, "credit_resolved": bool(credit_resolved),
                                       "cov": cov})
