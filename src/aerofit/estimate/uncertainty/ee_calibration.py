"""The sensor calibration's uncertainty carried into equation-error estimates.

An equation-error fit regresses coefficients reconstructed from *calibrated* data on regressors
computed from the same data.  Its standard errors (white or colored-residual) treat the
calibration as exact.  It is not: the α-vane scale factor of a block is known only to within
its standard error, and every CL_α of the block moves with it, the same way for all its
maneuvers.  No number of maneuvers from that block averages it out.  This module
propagates the calibration's covariance to the estimates, to first order, the same way as
:mod:`aerofit.estimate.uncertainty.oe_calibration` does for output error:

* for each block calibration that corrected the group's maneuvers, and each of its estimated
  parameters c_j that correct those data (sensor biases, scale factors, skews:
  :func:`~aerofit.estimate.uncertainty.oe_calibration.calibration_parameters`), the block's maneuvers are
  corrected again with c_j moved by one standard error
  (:func:`aerofit.preprocess.apply_calibration` on the preprocessed revision), their
  coefficients reconstructed again (:func:`aerofit.reconstruct.reconstruct`), and the fit
  redone on them: G[:, j] = (p(c + σ_j e_j) − p(c)) / σ_j;
* the reference p(c) is the same correction and reconstruction redone unperturbed, so that
  nothing but the perturbation differs;
* the block wind and the attitude biases and skews are skipped (the coefficients and the
  model's variables do not use those channels), and so is any parameter whose perturbation
  leaves every reconstructed channel unchanged;
* the result carries G and the parameters' covariance C (block-diagonal over blocks, each
  block's from its record's standard errors and correlation):
  ``std_calibration = √diag(G C Gᵀ)``, ``std_total = √(std² + std_calibration²)``.

Scope, stated where it matters: each fit is redone with the model it was fitted with, so an
increment fit sees the calibration of its own group's blocks, with the frozen base model held
at its value (:func:`propagate_workflow` gives the increments that ``std_total``).  The base
model's own calibration uncertainty, which moves every increment through the frozen base, is
not carried into the increments' σ.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.linalg

from ...errors import EstimationError
from ...preprocess.compatibility import Calibration, apply_calibration
from ...records import Maneuver
from ..equation_error.increments import ConfigurationIncrement, IncrementWorkflowResult, increments_of
from ..equation_error.regression import EquationError, EquationErrorResult, ManeuverData, drop_nonfinite_rows, maneuver_data
from .oe_calibration import calibration_parameters

__all__ = ["propagate_calibration", "propagate_workflow"]


# Calibration parameters that apply_calibration applies only to the attitude and wind channels,
# which neither the reconstruction nor any model variable (aero.model.VARIABLES) reads: they
# cannot move an equation-error estimate, so they are skipped without correcting the data again
# (9 of the demo calibration's 19 per maneuver).
_ATTITUDE_AND_WIND = frozenset(("w_n", "w_e", "w_d", "b_phi", "b_theta", "b_psi", "tau_phi", "tau_theta", "tau_psi"))


class _Corrections:
    """Re-corrected and re-reconstructed maneuvers, memoised per (maneuver, perturbation)."""

    def __init__(self, preprocessed: Mapping[str, Maneuver], calibrations: Mapping[str, Calibration],
                 aircraft: Any, reconstruct_options: Any) -> None:
        self.pre, self.cal, self.aircraft, self.opts = preprocessed, calibrations, aircraft, reconstruct_options
        self._memo: dict[tuple[str, str | None], Maneuver] = {}

    def get(self, mid: str, name: str | None = None) -> Maneuver:
        """*mid* corrected with its calibration (parameter *name* moved by one σ) and reconstructed."""
        key = (mid, name)
        if key not in self._memo:
            from ...reconstruct import reconstruct

            cal = self.cal[mid]
            values = np.array(cal.values, float)
            if name is not None:
                i = cal.names.index(name)
                values[i] += float(cal.std[i])
            pre = self.pre[mid]
            th = apply_calibration(pre, replace(cal, values=values), self.aircraft, maneuver_id=mid)
            rec = reconstruct(Maneuver(pre.meta, th), self.aircraft, self.opts)
            self._memo[key] = Maneuver(pre.meta, rec.data)
        return self._memo[key]

    def unchanged(self, mid: str, name: str) -> bool:
        a, b = self.get(mid), self.get(mid, name)
        return all(np.array_equal(np.asarray(a.data[c]), np.asarray(b.data[c]), equal_nan=True) for c in a.data)


def _block_key(cal: Calibration, mid: str) -> str:
    return cal.block or mid


def propagate_calibration(
    result: EquationErrorResult,
    maneuvers: Sequence[Maneuver],
    preprocessed: Mapping[str, Maneuver],
    calibrations: Mapping[str, Calibration],
    aircraft: Any,
    *,
    estimator: EquationError | None = None,
    reconstruct_options: Any = None,
    _cache: _Corrections | None = None,
) -> EquationErrorResult:
    """*result* with the calibration's uncertainty propagated (``calibration``, ``std_total``).

    Parameters
    ----------
    result : EquationErrorResult
        The fit, as made: ``estimator.fit(result.model, result.coefficient, data, result.group)``
        on the regression data of *maneuvers*.
    maneuvers : the maneuvers fitted (reconstructed revisions), in the fit's order.
    preprocessed : maneuver id -> the same maneuver before the calibration (``preprocess`` revision).
    calibrations : maneuver id -> the (successful) calibration that corrected it.  Maneuvers
        without one were fitted uncorrected and contribute nothing.
    aircraft : Aircraft (geometry, mass model, engines: as for the reconstruction).
    estimator : the estimator of the fit (default ``EquationError(drop_nonfinite=True)``).
    reconstruct_options : ReconstructOptions of the reconstruction (default its defaults).
    """
    est = estimator or EquationError(drop_nonfinite=True)
    ids = [m.id for m in maneuvers]
    for m in ids:
        if m in calibrations and m not in preprocessed:
            raise EstimationError(f"propagating the calibration into {result.coefficient} ({result.group}): "
                                  f"no preprocessed revision given for maneuver {m!r}")
        if m in calibrations and not calibrations[m].success:
            raise EstimationError(f"calibration of block {calibrations[m].block or '-'} failed: "
                                  f"maneuver {m!r} was not corrected by it; leave it out of `calibrations`")
    cache = _cache or _Corrections(preprocessed, calibrations, aircraft, reconstruct_options)
    geo = aircraft.geometry
    model, coef = result.model, result.coefficient

    # the refits need the values only: the colored-residual correction changes the σ, not them
    quick = copy.copy(est)
    quick.colored_residuals = False
    if quick.band_hz == "auto":  # the refits in the band the fit chose: a re-chosen band is no sensitivity
        quick.band_hz = result.settings.get("band_hz")
    items: dict[tuple[str, str | None], ManeuverData] = {}

    def item(k: int, name: str | None) -> ManeuverData:
        m = ids[k]
        key = (m, name if m in calibrations else None)
        if key not in items:
            man = cache.get(m, key[1]) if m in calibrations else maneuvers[k]
            items[key] = maneuver_data([man], model, coef, b=geo.b, cbar=geo.cbar)[0]
        return items[key]

    def fit(changed: Sequence[int] = (), name: str | None = None) -> np.ndarray:
        data = [item(k, name if k in changed else None) for k in range(len(ids))]
        return np.asarray(quick.fit(model, coef, data, result.group).values, float)

    p_ref = fit()
    blocks: dict[str, list[int]] = {}
    for k, m in enumerate(ids):
        if m in calibrations:
            blocks.setdefault(_block_key(calibrations[m], m), []).append(k)
    columns: list[np.ndarray] = []
    names: list[str] = []
    cov_blocks: list[np.ndarray] = []
    for b, ks in blocks.items():
        cal = calibrations[ids[ks[0]]]
        used = {n for k in ks for n in calibration_parameters(cal, ids[k])}
        mine = [n for n in cal.names if n in used]
        idx, cols = [], []
        for n in mine:
            i = cal.names.index(n)
            s = float(cal.std[i])
            if (n.partition("[")[0] in _ATTITUDE_AND_WIND or not (np.isfinite(s) and s > 0)
                    or all(cache.unchanged(ids[k], n) for k in ks)):
                continue
            cols.append((fit(ks, n) - p_ref) / s)
            idx.append(i)
        if not idx:
            continue
        std = np.asarray(cal.std, float)[idx]
        corr = np.asarray(cal.correlation, float)[np.ix_(idx, idx)]
        cov_blocks.append(corr * np.outer(std, std))
        columns += cols
        names += [f"{b}:{cal.names[i]}" for i in idx]
    if not names:
        return result
    # blocks are calibrated independently: their covariances sit on the diagonal
    return replace(result, calibration={"names": tuple(names), "sensitivity": np.column_stack(columns),
                                        "cov": scipy.linalg.block_diag(*cov_blocks)})


def propagate_workflow(
    workflow: IncrementWorkflowResult,
    groups: Mapping[str, Sequence[Maneuver]],
    preprocessed: Mapping[str, Maneuver],
    calibrations: Mapping[str, Calibration],
    aircraft: Any,
    *,
    estimator: EquationError | None = None,
    reconstruct_options: Any = None,
) -> IncrementWorkflowResult:
    """Every fit of *workflow* (base and increment groups) with the calibration propagated.

    *groups* maps each group of the workflow to the maneuvers its fits used, in order (as given
    to :func:`~aerofit.estimate.equation_error.increments.group_data`).  Re-corrected maneuvers are shared
    between the fits of one maneuver's coefficients.  See the module docstring for the scope.
    """
    est = estimator or EquationError(drop_nonfinite=True)  # the same default as propagate_calibration's
    cache = _Corrections(preprocessed, calibrations, aircraft, reconstruct_options)

    def one(g: str, fits: Mapping[str, EquationErrorResult]) -> dict[str, EquationErrorResult]:
        if g not in groups:
            raise EstimationError(f"propagating the calibration: no maneuvers given for group {g!r}")
        return {c: propagate_calibration(r, groups[g], preprocessed, calibrations, aircraft, estimator=est,
                                         reconstruct_options=reconstruct_options, _cache=cache)
                for c, r in fits.items()}

    base = one(workflow.base_group, workflow.base_fits)
    per = {g: one(g, f) for g, f in workflow.group_fits.items()}
    # the increments again, from the propagated fits: same values and σ, plus std_total
    geo = aircraft.geometry
    incs: list[ConfigurationIncrement] = []
    for g, fits in per.items():
        for c, r in fits.items():
            items = maneuver_data(groups[g], r.model, c, b=geo.b, cbar=geo.cbar)
            if est.drop_nonfinite:
                items = drop_nonfinite_rows(r.model, c, items)[0]
            incs += increments_of(r, items)
    return replace(workflow, base_fits=base, group_fits=per, increments=tuple(incs))
