"""Equation-error modeling ("Athena"): spline principal-component regression over a group.

One total coefficient (CL, CD, CY, Cm, Cl, Cn, ...) of an analysis group of maneuvers is
modeled as y = A p + v (paper Eq. 3), A being the stacked design matrices of all the group's
maneuvers, each built with its own metadata so configuration-scoped (``when``) increment terms
switch on only where they apply.  The estimate follows the paper's Eqs. (5)-(9):

1. p0 = a-priori values (``prior``) where given, else the term's current value; fixed
   parameters at their fixed values.  y_s = y - A p0                                   (5)
2. A is thinned to the free columns A_s that have data in this group (columns that are
   identically zero, e.g. an increment for a configuration absent from the group, are left at
   p0 and reported as *unsupported*).  y_s = A_s p_s + v                                (6)
3. A_s (columns scaled to unit length, Belsley) = U S Vᵀ                                (7)
4. Singular values below ``svd_rtol · s_max`` are dropped (principal-component regression);
   p_s = V S⁺ Uᵀ y_s, so components of p along dropped right singular vectors stay exactly
   at p0; each dropped direction is reported with the parameters it involves.           (8)
5. p = p0 + p_s                                                                         (9)

Truncation rule (documented default): ``svd_rtol = sqrt(N · eps)`` relative to the largest
singular value of the column-scaled matrix, the rule of SIDPAC ``lesq`` (which truncates the
eigenvalues of XᵀX at N·eps relative; σ(XᵀX) = σ(X)²).  Column scaling makes the rule
independent of the regressors' units; without truncation the estimate does not depend on it.

Optional a-priori weighting (SIDPAC ``lesq`` inputs p0, crb0): parameters whose
prior carries a standard deviation σ_p are pulled towards it by stacking the pseudo-data rows
(p - p0)_j / σ_p,j = 0 under the data rows scaled by 1/σ̂ (σ̂ from the unweighted fit unless
``noise_std`` is given): p̂ = (AᵀA/σ̂² + M0)⁻¹(Aᵀy/σ̂² + M0 p0), M0 = diag(1/σ_p²).

Solvers (all give the same answer; the known-answer tests run every one):

``"qr"`` (default)
    QR of each maneuver's [A_s | y_s] folded into one (P+1)×(P+1) triangular factor (TSQR),
    then the SVD of the small factor: A_s = Q R = (Q U_r) S Vᵀ.  The n×P matrix U is never
    formed; cost ≈ one Householder QR of A.  Accurate to the conditioning of A.
``"svd"``
    Thin SVD of the stacked A_s, literally Eqs. (7)-(8).
``"tsqr"``
    The ``"qr"`` algebra without keeping A: each maneuver's [A_s | y] is built, folded into the
    triangular factor (streaming NumPy QR over chunks of maneuvers, or
    ``dask.array.linalg.tsqr`` on a Dask cluster) and dropped; the residual pass rebuilds the
    design matrices one maneuver at a time.  Memory O(P² + one chunk) instead of O(N P); the
    estimates equal the in-memory ones to rounding (module :mod:`aerofit.estimate.equation_error.tsqr`).
``"gram"``
    Eigen-decomposition of AᵀA accumulated per maneuver.  Fastest and lightest, but squares
    the condition number: singular values below sqrt(eps) relative cannot be resolved, so the
    effective ``svd_rtol`` is at least 1e-7.

Covariance.  Conventional: σ̂² V_r S_r⁻² V_rᵀ (unscaled), σ̂² = RSS/(N - p_free), zero along
dropped directions.  Colored-residual correction (Morelli & Klein, AIAA
95-3499; SIDPAC ``r_colores``): Cov = H⁺ (A_sᵀ R A_s) H⁺, H⁺ = V_r S_r⁻² V_rᵀ, R block-diagonal
over maneuvers (residuals of different maneuvers are independent), each block the Toeplitz
matrix of the *biased* residual autocorrelation R_vv(k) = (1/n) Σ v(i) v(i+k).  Aᵀ R A is
evaluated exactly (all lags) in O(P n log n) per maneuver by embedding the Toeplitz matrix in
a circulant of size >= 2n - 1 whose spectrum is |FFT(v)|²/n (non-negative, so the corrected
covariance stays positive semi-definite).  The lag sum is truncated (``max_lag``; default
``"auto"``: twice the lag where the residual autocorrelation enters the white-noise band), because
with all lags the correction is biased low for slowly varying regressors such as the bias term
(residuals orthogonal to a regressor make the far lags cancel the near ones); ``max_lag=None``
keeps all lags as SIDPAC does.

Identifiability diagnostics: Belsley-Kuh-Welsch condition indices η_k = s_max/s_k of the
column-scaled matrix with variance-decomposition proportions (η > 30 with two or more
parameters above 0.5 = a collinear set), pairwise regressor correlations and parameter
correlations above ``corr_threshold`` (e.g. α̇ vs q: hold one at its baseline value, as the
paper did for C_m_α̇), and knots with little or no data.

References
----------
The S-3B paper, Eqs. 3-13.  Klein, V. and Morelli, E. A., *Aircraft System Identification*,
AIAA 2006, ch. 5.  Morelli, E. A. and Klein, V., AIAA 95-3499, 1995.  Belsley, D. A., Kuh, E.
and Welsch, R. E., *Regression Diagnostics*, Wiley, 1980.
"""

from __future__ import annotations

import io
import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import scipy.fft
import scipy.linalg

from ...aero.expr import evaluate_polynomial, variables_of
from ...aero.model import VAR_INDEX, VARIABLES, AeroModel, Term, compute_variables
from ...errors import DataError, EstimationError, ModelSpecError, missing_channel
from ..statistics import FitStatistics, TheilMoments
from ..vocabulary import status_word, vocabulary_json
from .band import BandChoice, choose_band
from .design import (
    DataLike,
    Design,
    ManeuverData,
    ResidualPass,
    _ro,
    as_maneuver_data,
    auto_lag,
    colored_information,
    design_block,
    maneuver_residuals,
)
from .tsqr import StreamingDesign

log = logging.getLogger(__name__)

__all__ = [
    "DataLike",
    "Design",
    "DroppedDirection",
    "EquationError",
    "EquationErrorResult",
    "IdentifiabilityDiagnostics",
    "ManeuverData",
    "ResidualPass",
    "as_maneuver_data",
    "auto_lag",
    "coefficient_channel",
    "colored_information",
    "band_limit",
    "design_block",
    "drop_nonfinite_rows",
    "maneuver_data",
    "maneuver_residuals",
]

Solver = Literal["qr", "svd", "gram", "tsqr"]
_SOLVERS = ("qr", "svd", "gram", "tsqr")
_EPS = float(np.finfo(float).eps)


# ---------------------------------------------------------------------------------------------
# Data (ManeuverData, design_block and the Design interface: .design)
# ---------------------------------------------------------------------------------------------
# Channel names the reconstruct stage writes per coefficient, by axes.  The first present wins.
_CHANNEL_CANDIDATES: dict[tuple[str, str], tuple[str, ...]] = {
    ("Cl", "stability"): ("Cl_s", "Cl_stab", "Cls"),
    ("Cn", "stability"): ("Cn_s", "Cn_stab", "Cns"),
    ("Cl", "body"): ("Cl", "Cl_b", "Cl_body"),
    ("Cn", "body"): ("Cn", "Cn_b", "Cn_body"),
}


def coefficient_channel(coefficient: str, moment_axes: str, available: Iterable[str]) -> str:
    """Name of the reconstructed-coefficient channel to regress for *coefficient*.

    Forces and Cm use their own names (CL CD CY CX CZ Cm); Cl and Cn use ``Cl_s``/``Cn_s`` for a
    stability-axis model and ``Cl``/``Cn`` for a body-axis model.
    """
    avail = set(available)
    cands = _CHANNEL_CANDIDATES.get((coefficient, moment_axes), (coefficient,))
    for c in cands:
        if c in avail:
            return c
    raise missing_channel(cands[0], avail, where="maneuver",
                          needed_by=f"equation error for {coefficient} ({moment_axes} axes)")


def _needed_variables(model: AeroModel, coefficient: str) -> set[str]:
    names: set[str] = set()
    for t in model.terms_of(coefficient):
        names |= {VARIABLES[i] for i in variables_of(t.poly)} | {d.variable for d in t.dims}
    return names


def maneuver_data(
    maneuvers: Iterable[Any],
    model: AeroModel,
    coefficient: str,
    *,
    b: float,
    cbar: float,
    channel: str | None = None,
) -> list[ManeuverData]:
    """Regression data for *coefficient* from :class:`~aerofit.records.Maneuver` objects.

    Parameters
    ----------
    maneuvers : iterable of Maneuver
        Each with ``.meta`` (ManeuverMeta) and ``.data`` (TimeHistory) holding the standard
        channels and the reconstructed coefficient channel.
    model : AeroModel
        Decides which variables are computed and the moment axes (Cl_s/Cn_s vs Cl/Cn).
    b, cbar : float [m]
        Span and mean aerodynamic chord for the nondimensional rates.
    channel : str, optional
        Override the coefficient channel name.
    """
    need = _needed_variables(model, coefficient)
    out = []
    for m in maneuvers:
        meta = m.meta.to_dict() if hasattr(m.meta, "to_dict") else dict(m.meta)
        th = m.data
        chans = {k: th[k] for k in th}
        name = channel or coefficient_channel(coefficient, model.moment_axes, chans)
        if name not in chans:
            raise missing_channel(name, chans, where=f"maneuver {m.id!r}", needed_by="equation error")
        variables = compute_variables(chans, b, cbar, meta, need)
        out.append(ManeuverData(variables, np.asarray(chans[name], float), meta, str(m.id), np.asarray(th.t)))
    return out


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DroppedDirection:
    """A principal direction left at the prior by truncation.

    ``loadings`` are the components of the unit right singular vector (column-scaled
    parameters) above 0.05 in magnitude, largest first: the parameters whose combination
    ``Σ loading_j · p_j · ‖a_j‖`` the data could not determine.
    """

    index: int
    singular_value: float
    relative: float
    loadings: dict[str, float]

    def describe(self) -> str:
        combo = " ".join(f"{v:+.2f}·{k}" for k, v in self.loadings.items())
        return f"direction {self.index}: s/s_max = {self.relative:.2e}, left at prior: {combo}"


@dataclass(frozen=True)
class IdentifiabilityDiagnostics:
    """Conditioning of the regression (Belsley et al. 1980) and correlation warnings."""

    condition_number: float
    condition_indices: np.ndarray
    variance_proportions: np.ndarray  # (n_free, n_dims): π_jk, rows parameters, cols dimensions
    free_names: tuple[str, ...]
    collinear_sets: tuple[tuple[float, tuple[str, ...]], ...]  # (condition index, parameters)
    correlated_regressors: tuple[tuple[str, str, float], ...]
    correlated_parameters: tuple[tuple[str, str, float], ...]
    unsupported: tuple[str, ...]
    weak_knots: tuple[str, ...]
    messages: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "condition_number": self.condition_number,
            "condition_indices": [float(x) for x in self.condition_indices],
            "collinear_sets": [{"condition_index": c, "parameters": list(p)} for c, p in self.collinear_sets],
            "correlated_regressors": [{"a": a, "b": b, "r": r} for a, b, r in self.correlated_regressors],
            "correlated_parameters": [{"a": a, "b": b, "r": r} for a, b, r in self.correlated_parameters],
            "unsupported": list(self.unsupported),
            "weak_knots": list(self.weak_knots),
            "messages": list(self.messages),
        }


@dataclass(frozen=True)
class EquationErrorResult:
    """Result of :meth:`EquationError.fit` (read-only arrays).

    Attributes
    ----------
    model : AeroModel
        The input model with this coefficient's parameters set to the estimates.
    coefficient, group : str
    maneuvers : tuple of str
    n_samples : int
    names : tuple of str
        This coefficient's parameters (column order of the design matrix).
    values, std, std_conventional, p0 : ndarray, shape (P,)
        Estimates, their standard errors (colored-residual corrected when enabled), the
        conventional (white-residual) errors, and the a-priori vector of Eq. (5).
    fixed, estimated : ndarray of bool, shape (P,)
        Held parameters; parameters that the regression estimated (free and supported).
    cov, cov_conventional, corr : ndarray, shape (P, P)
    fit : FitStatistics
        Group statistics (Eqs. 10-13, R²).
    fit_by_maneuver : dict of str to FitStatistics
    dropped : tuple of DroppedDirection
    diagnostics : IdentifiabilityDiagnostics
    rank : int
        Retained principal directions.
    svd_rtol : float
        Truncation threshold used (relative singular value).
    sigma : float
        Residual standard deviation σ̂ = sqrt(RSS/(N - p_free)).
    pse : float
        Predicted square error with σ²_max = Σ(y - ȳ)²/(2N).
    converged : bool
        Always True for this single-pass method unless the solve produced non-finite values.
    success, status, message
        The shared result vocabulary (:mod:`aerofit.estimate.vocabulary`): ``success`` is
        ``converged``, ``status`` ``"converged"`` or ``"failed"``.
    predictions : dict of str to (t, y, yhat)
    settings : dict
    """

    model: AeroModel
    coefficient: str
    group: str
    maneuvers: tuple[str, ...]
    n_samples: int
    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    std_conventional: np.ndarray
    p0: np.ndarray
    fixed: np.ndarray
    estimated: np.ndarray
    cov: np.ndarray
    cov_conventional: np.ndarray
    corr: np.ndarray
    fit: FitStatistics
    fit_by_maneuver: dict[str, FitStatistics]
    dropped: tuple[DroppedDirection, ...]
    diagnostics: IdentifiabilityDiagnostics
    rank: int
    svd_rtol: float
    sigma: float
    pse: float
    converged: bool
    predictions: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(repr=False)
    settings: dict[str, Any] = field(default_factory=dict)
    # the sensor calibration's uncertainty, when propagated (estimate/ee_calibration.py):
    # {"names": calibration parameters, "sensitivity": G (P × n) = ∂values/∂c, "cov": C (n × n)}
    calibration: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def cov_calibration(self) -> np.ndarray | None:
        """The parameters' covariance due to the calibration's uncertainty, G C Gᵀ (P × P); None
        where it was not propagated (:func:`aerofit.estimate.uncertainty.ee_calibration.propagate_calibration`)."""
        if not self.calibration:
            return None
        G = np.asarray(self.calibration["sensitivity"], float)
        return _ro(G @ np.asarray(self.calibration["cov"], float) @ G.T)

    @property
    def std_calibration(self) -> np.ndarray:
        """Standard error of each parameter due to the calibration's uncertainty, √diag(G C Gᵀ);
        NaN where it was not propagated."""
        cov = self.cov_calibration
        if cov is None:
            return _ro(np.full(len(self.names), np.nan))
        return _ro(np.sqrt(np.clip(np.diag(cov), 0, None)))

    @property
    def std_total(self) -> np.ndarray:
        """√(std² + std_calibration²): the standard error with the calibration's uncertainty
        included where it was propagated (equal to ``std`` elsewhere)."""
        return _ro(np.sqrt(self.std ** 2 + np.nan_to_num(self.std_calibration) ** 2))

    # ---- the shared result vocabulary (aerofit.estimate.vocabulary) ------------------------
    @property
    def success(self) -> bool:
        """Whether the estimates are usable: :attr:`converged` (the single-pass solve gave finite values)."""
        return bool(self.converged)

    @property
    def status(self) -> str:
        """``"converged"`` or ``"failed"`` (non-finite estimates)."""
        return status_word(self.success)

    @property
    def message(self) -> str:
        """Why the fit stopped, in a sentence."""
        if not self.success:
            return "the solve produced non-finite estimates"
        return (f"solved in one pass: {self.rank} principal directions retained for "
                f"{int(self.estimated.sum())} estimated parameters")

    # ---- access -------------------------------------------------------------------------
    @property
    def parameters(self) -> dict[str, dict[str, Any]]:
        """``{name: {"value", "std", "fixed"}}`` (plus ``std_calibration``, ``std_total`` when the
        calibration's uncertainty was propagated)."""
        out = {n: {"value": float(v), "std": float(s), "fixed": bool(f)}
               for n, v, s, f in zip(self.names, self.values, self.std, self.fixed, strict=True)}
        if self.calibration:  # additive keys, present only when propagated
            for n, sc, st in zip(self.names, self.std_calibration, self.std_total, strict=True):
                out[n]["std_calibration"] = float(sc)
                out[n]["std_total"] = float(st)
        return out

    def value(self, name: str) -> float:
        return float(self.values[self._index(name)])

    def conf_int(self, level: float = 0.95) -> dict[str, tuple[float, float]]:
        """``{name: (low, high)}``: value ± z·std, z the two-sided normal quantile of *level*
        (1.96 for 0.95)."""
        if not 0 < level < 1:
            raise EstimationError(f"conf_int level must be in (0, 1), got {level!r}")
        from scipy.stats import norm

        z = float(norm.ppf(0.5 + level / 2))
        return {n: (float(v - z * s), float(v + z * s)) for n, v, s in zip(self.names, self.values, self.std, strict=True)}

    def stderr(self, name: str) -> float:
        return float(self.std[self._index(name)])

    def _index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            from ...errors import suggest

            raise ModelSpecError(f"{self.coefficient} fit has no parameter {name!r}{suggest(name, self.names)}") from None

    # ---- output -------------------------------------------------------------------------
    def to_dict(self, extended: bool = False) -> dict[str, Any]:
        """The result JSON; ``extended=True`` adds per-maneuver fits, diagnostics and the shared
        vocabulary (:data:`aerofit.estimate.vocabulary.RESULT_FIELDS`: ``names``, ``values``, ``std``,
        ``cov``, ``success``, ``status``, ``message``)."""
        d: dict[str, Any] = {
            "method": "equation_error",
            "coefficient": self.coefficient,
            "group": self.group,
            "maneuvers": list(self.maneuvers),
            "n_samples": int(self.n_samples),
            "parameters": self.parameters,
            "fit": self.fit.to_dict(),
            "converged": bool(self.converged),
        }
        if self.settings.get("band_rule") == "auto":  # additive: the band chosen from the data
            d["band"] = dict(self.settings["band_auto"])
        if extended:
            # defaults that change the answer are said with the fit: Cl/Cn about stability or
            # body axes, forces as CL/CD/CY or CX/CY/CZ
            d["axes"] = {"force": self.model.force_axes, "moment": self.model.moment_axes}
            d["fit_by_maneuver"] = {k: v.to_dict() for k, v in self.fit_by_maneuver.items()}
            d["std_conventional"] = {n: float(s) for n, s in zip(self.names, self.std_conventional, strict=True)}
            d["dropped"] = [{"index": x.index, "singular_value": x.singular_value, "relative": x.relative,
                             "loadings": x.loadings} for x in self.dropped]
            d["diagnostics"] = self.diagnostics.to_dict()
            d["rank"] = self.rank
            d["svd_rtol"] = self.svd_rtol
            d["sigma"] = self.sigma
            d["pse"] = self.pse
            d["settings"] = dict(self.settings)
            # the shared vocabulary, in the extended form only: the plain one is stored inside
            # model records (``fits``), which keep their content
            voc = vocabulary_json(self.names, self.values, self.std, self.cov, self.success, self.status, self.message)
            d.update({k: v for k, v in voc.items() if k not in d})
        return d

    def to_pandas(self) -> Any:
        import pandas as pd

        return pd.DataFrame({"value": self.values, "std": self.std, "std_conventional": self.std_conventional,
                             "p0": self.p0, "fixed": self.fixed, "estimated": self.estimated},
                            index=pd.Index(self.names, name="parameter"))

    def summary_table(self) -> Any:
        """A rich Table of the parameters with the group fit statistics in the caption."""
        from rich.table import Table

        tab = Table(title=f"{self.coefficient} — group {self.group or '?'}: {len(self.maneuvers)} maneuvers, "
                          f"{self.n_samples} samples",
                    caption=f"{self.fit}   rank {self.rank}/{int(self.estimated.sum())}, "
                            f"σ̂ {self.sigma:.3g}, PSE {self.pse:.3g}\nband: {self.band_text()}")
        tab.add_column("parameter")
        tab.add_column("value", justify="right")
        tab.add_column("σ", justify="right")
        tab.add_column("σ white", justify="right")
        if self.calibration:
            tab.add_column("σ total", justify="right")
        tab.add_column("|value/σ|", justify="right")
        tab.add_column("")
        tot = self.std_total
        for i, n in enumerate(self.names):
            if self.fixed[i]:
                flag = "fixed"
            elif not self.estimated[i]:
                flag = "no data (at prior)"
            else:
                flag = ""
            s = self.std[i]
            ratio = abs(self.values[i]) / s if s > 0 else float("inf")
            cells = [n, f"{self.values[i]:.5g}", f"{s:.2g}" if not self.fixed[i] else "—",
                     f"{self.std_conventional[i]:.2g}" if not self.fixed[i] else "—"]
            if self.calibration:
                cells.append(f"{tot[i]:.2g}" if not self.fixed[i] else "—")
            tab.add_row(*cells, f"{ratio:.1f}" if not self.fixed[i] and math.isfinite(ratio) else "", flag)
        return tab

    def band_text(self) -> str:
        """The band the fit used, said with every summary (the band changes the answer on noisy data)."""
        band = self.settings.get("band_hz")
        if self.settings.get("band_rule") == "auto":
            auto = self.settings["band_auto"]
            clip = f", clipped to the {'minimum' if auto['clipped'] == 'min' else 'maximum'}" if auto["clipped"] else ""
            return (f"below {band:.3g} Hz, chosen from the noise spectrum (half the lowest noise edge, "
                    f"set by {auto['limited_by']}{clip})")
        if band is None:
            return "every frequency"
        return f"below {band:g} Hz (given)"

    def summary(self) -> str:
        """Plain-text summary: parameter table, dropped directions and diagnostics messages."""
        from rich.console import Console

        con = Console(record=True, width=110, file=io.StringIO())
        con.print(self.summary_table())
        for dd in self.dropped:
            con.print(dd.describe())
        for m in self.diagnostics.messages:
            con.print(f"note: {m}")
        return con.export_text()

    def _repr_html_(self) -> str:
        """Jupyter: the estimated parameters (value ± σ, σ total where the calibration was
        propagated), each to the second significant digit of its σ, and the fit statistics;
        held parameters and those without data are counted, not listed."""
        from ...htmlrepr import fit_statistics, result_html
        from ...numformat import estimate

        total = bool(self.calibration)
        tot = self.std_total
        rows = [[n, *estimate(self.values[i], self.std[i], *([tot[i]] if total else []))]
                for i, n in enumerate(self.names) if self.estimated[i] and not self.fixed[i]]
        left = len(self.names) - len(rows)
        stats = [("group", self.group or "?"), ("maneuvers", len(self.maneuvers)), ("samples", int(self.n_samples)),
                 fit_statistics("fit", self.fit), ("rank", f"{self.rank} of {int(self.estimated.sum())}"),
                 ("σ̂ (residual)", float(self.sigma)), ("PSE", float(self.pse)), ("band", self.band_text()),
                 ("status", self.message)]
        return result_html(f"{self.coefficient}: equation error", ["parameter", "value ± σ", *(["σ total"] if total else [])],
                           rows, stats, f"{left} held or without data, not shown" if left else "")

    def plot(self, maneuvers: Sequence[str] | None = None, ax: Any = None) -> Any:
        """Fig. 2 style: flight-reconstructed vs Athena-estimated coefficient per maneuver.

        Parameters
        ----------
        maneuvers : sequence of str, optional
            Maneuver ids to show (default: up to the first four).
        ax : matplotlib Axes, optional
            Draw a single maneuver into this axes.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt

        ids = list(maneuvers) if maneuvers is not None else list(self.maneuvers[:4])
        for i in ids:
            if i not in self.predictions:
                raise DataError(f"maneuver {i!r} is not in this fit; it has {list(self.predictions)}")
        if ax is not None:
            axes = [ax]
            fig = ax.figure
            ids = ids[:1]
        else:
            fig, axs = plt.subplots(len(ids), 1, figsize=(8, 2.6 * len(ids)), squeeze=False, sharex=False)
            axes = list(axs[:, 0])
        for a, mid in zip(axes, ids, strict=True):
            t, y, yh = self.predictions[mid]
            a.plot(t, y, "-", color="k", lw=1.0, label="flight reconstructed")
            a.plot(t, yh, "--", color="C3", lw=1.2, label="Athena estimated")
            st = self.fit_by_maneuver[mid]
            a.set_title(f"{mid}: F = {st.F:.1f}%  (Ub {100 * st.Ub:.1f}%, Uv {100 * st.Uv:.1f}%, "
                        f"Uc {100 * st.Uc:.1f}%)", fontsize=9)
            a.set_ylabel(self.coefficient)
            a.grid(True, alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        axes[0].legend(loc="best", fontsize=8)
        fig.tight_layout()
        return fig


def band_limit(X: np.ndarray, y: np.ndarray, t: np.ndarray | None, band_hz: float, order: int = 6
               ) -> tuple[np.ndarray, np.ndarray]:
    """*X* and *y* low-passed by one and the same linear filter (the band-limited equation error).

    A reconstructed coefficient is smoothed (the Wiener-weighted Fourier smoother of the
    specific force and of the rates before differentiation) and its regressors are not: a
    control stepped by the pilot keeps its sharp edges while the coefficient's response to it
    loses the part above the smoother's cut-off, which biases the control derivative low,
    even in calm air and without noise.  ``y = X θ`` holds sample
    by sample, so it holds after any linear operator applied to both sides; with the operator's
    pass band below the smoothers' roll-off the smoothing no longer matters, and the regressors'
    own noise above the band goes too.  This is the time-domain form of fitting in a frequency
    band (Morelli's Fourier-transform regression, Klein & Morelli 2006 §5.5).

    The filter: the straight line through the end samples is removed, the rest expanded in a
    sine series (odd periodic extension, no end discontinuity) and weighted by
    ``1 / (1 + (f / band_hz)^order)``, then the line added back: linear in the data, zero phase,
    the same for every column.  Records with time gaps (dropped samples) are filtered per
    contiguous segment; segments under 16 samples are left as they are.
    """
    n = y.size
    if n < 16:
        return X, y
    M = np.column_stack([X, y])
    tt = np.arange(n, dtype=float) if t is None else np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(tt)))
    cuts = np.flatnonzero(np.diff(tt) > 1.5 * dt) + 1
    for seg in np.split(np.arange(n), cuts):
        m = seg.size
        if m < 16:
            continue
        A = M[seg]
        line = A[:1] + (A[-1:] - A[:1]) * (np.arange(m) / (m - 1))[:, None]
        b = scipy.fft.dst((A - line)[1:-1], type=1, axis=0)
        f = np.arange(1, m - 1) / (2.0 * (m - 1) * dt)  # sin(kπ i/(m-1)) has period 2T/k
        w = 1.0 / (1.0 + (f / band_hz) ** order)
        A = line.copy()
        A[1:-1] += scipy.fft.idst(b * w[:, None], type=1, axis=0)
        M[seg] = A
    return np.ascontiguousarray(M[:, :-1]), np.ascontiguousarray(M[:, -1])


def drop_nonfinite_rows(model: AeroModel, coefficient: str, items: Sequence[ManeuverData]
                        ) -> tuple[list[ManeuverData], dict[str, int]]:
    """*items* without the samples where the coefficient or a variable *coefficient* needs is not finite.

    Returns the cleaned maneuvers and ``{maneuver_id: samples left out}`` (only those with any).
    """
    need = _needed_variables(model, coefficient)
    out: list[ManeuverData] = []
    dropped: dict[str, int] = {}
    for d in items:
        y = np.asarray(d.y, float).ravel()
        keep = np.isfinite(y)
        for v in need:
            a = d.variables.get(v)
            if isinstance(a, np.ndarray) and a.shape == y.shape:
                keep &= np.isfinite(a)
        nbad = int(y.size - keep.sum())
        if nbad == 0:
            out.append(d)
            continue
        dropped[d.maneuver_id] = nbad
        log.warning("maneuver %s: %d of %d samples with non-finite %s or variables left out of the %s fit",
                    d.maneuver_id, nbad, y.size, coefficient, coefficient)
        variables = {k: (np.asarray(a)[keep] if isinstance(a, np.ndarray) and np.shape(a) == y.shape else a)
                     for k, a in d.variables.items()}
        t = None if d.t is None else np.asarray(d.t)[keep]
        out.append(ManeuverData(variables, y[keep], d.meta, d.maneuver_id, t))
    return out, dropped


# ---------------------------------------------------------------------------------------------
# Group design (stacked design matrices, kept per maneuver)
# ---------------------------------------------------------------------------------------------
class GroupDesign(Design):
    """Design matrices and measurements of one coefficient over a group, per maneuver.

    Built once, then fitted any number of times with different fixed/free splits (the stepwise
    search re-fits subsets from the cached triangular factor without touching the samples).
    """

    def __init__(self, model: AeroModel, coefficient: str, data: Iterable[DataLike],
                 band_hz: float | Literal["auto"] | None = None) -> None:
        self.coefficient = coefficient
        self.names = tuple(model.parameters_of(coefficient))
        self.items = as_maneuver_data(data)
        self.X: list[np.ndarray] = []
        self.y: list[np.ndarray] = []
        P = len(self.names)
        colsum = np.zeros(P)
        colsq = np.zeros(P)
        ysum = 0.0
        blocks = [design_block(model, coefficient, d, self.names) for d in self.items]
        #: the band chosen from the data (band_hz="auto"), with the rule and each maneuver's edge
        self.band_choice: BandChoice | None = None
        if band_hz == "auto":
            self.band_choice = choose_band([(d.maneuver_id, X, y, d.t) for d, (X, y) in zip(self.items, blocks,
                                                                                           strict=True)],
                                           self.names, coefficient)
            band_hz = self.band_choice.band_hz
        self.band_hz: float | None = None if band_hz is None else float(band_hz)
        for d, (X, y) in zip(self.items, blocks, strict=True):
            if self.band_hz is not None:
                X, y = band_limit(X, y, d.t, self.band_hz)
            self.X.append(X)
            self.y.append(y)
            colsum += X.sum(axis=0)
            colsq += np.einsum("ij,ij->j", X, X)
            ysum += float(y.sum())
        self.colsum = colsum
        self.colsq = colsq
        self.ysum = ysum
        self.n = int(sum(y.size for y in self.y))
        self._R: np.ndarray | None = None
        self._G: np.ndarray | None = None

    def residual_pass(self, p: np.ndarray, est: np.ndarray, colored: bool,
                      max_lag: int | Literal["auto"] | None) -> ResidualPass:
        """Predictions, Theil moments, RSS and (optionally) the colored information at *p*."""
        moments: dict[str, TheilMoments] = {}
        preds: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        rss = 0.0
        info = np.zeros((est.size, est.size)) if colored and est.size else None
        for d, X, y in zip(self.items, self.X, self.y, strict=True):
            mom, pr, r, inf = maneuver_residuals(X, y, d, p, est, colored, max_lag)
            moments[d.maneuver_id] = mom
            preds[d.maneuver_id] = pr
            rss += r
            if info is not None and inf is not None:
                info += inf
        return ResidualPass(moments, preds, rss, info)

    def r_factor(self) -> np.ndarray:
        """Upper-triangular R of [A | y] over the group (P+1, P+1), by QR per maneuver (TSQR)."""
        if self._R is None:
            P = len(self.names)
            acc = np.zeros((0, P + 1))
            for X, y in zip(self.X, self.y, strict=True):
                M = np.empty((acc.shape[0] + X.shape[0], P + 1), order="F")  # LAPACK's order: no copy
                M[: acc.shape[0]] = acc
                M[acc.shape[0]:, :P] = X
                M[acc.shape[0]:, P] = y
                # mode="raw": R from the in-place factor (mode="r" copies triu of the tall matrix)
                acc = scipy.linalg.qr(M, mode="raw", overwrite_a=True, check_finite=False)[1][: P + 1]
            if acc.shape[0] < P + 1:
                acc = np.vstack([acc, np.zeros((P + 1 - acc.shape[0], P + 1))])
            self._R = acc
        return self._R

    def gram(self) -> np.ndarray:
        """[A | y]ᵀ[A | y] (P+1, P+1)."""
        if self._G is None:
            P = len(self.names)
            G = np.zeros((P + 1, P + 1))
            for X, y in zip(self.X, self.y, strict=True):
                G[:P, :P] += X.T @ X
                g = X.T @ y
                G[:P, P] += g
                G[P, :P] += g
                G[P, P] += y @ y
            self._G = G
        return self._G


# ---------------------------------------------------------------------------------------------
# Core solve
# ---------------------------------------------------------------------------------------------
@dataclass
class _Decomp:
    s: np.ndarray  # singular values, descending (scaled problem)
    V: np.ndarray  # (k, r) right singular vectors
    c: np.ndarray  # Uᵀ b
    yy: float  # ‖b‖² (data part)


def _small_svd(M: np.ndarray, b: np.ndarray, yy: float) -> _Decomp:
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    return _Decomp(s, Vt.T, U.T @ b, yy)


@dataclass
class _Solution:
    est: np.ndarray  # indices of estimated parameters
    p: np.ndarray  # full P
    D: np.ndarray  # column norms of estimated columns
    data: _Decomp  # data-only decomposition (scaled)
    final: _Decomp  # decomposition actually inverted (data, or data + prior rows)
    keep: np.ndarray  # bool over final.s
    tol: float
    w: float  # data row weight (1/σ̂ with prior weighting, else 1)
    M0s: np.ndarray | None  # scaled prior information diag, over est
    rss_data: float  # RSS of the solution from the small problem (data part, unweighted)


def _data_decomposition(design: Design, est: np.ndarray, p0: np.ndarray, D: np.ndarray,
                        solver: Solver) -> _Decomp:
    P = len(design.names)
    if solver == "qr":
        R = design.r_factor()
        r_s = R[:, P] - R[:, :P] @ p0
        M = np.column_stack([R[:, est] / D, r_s])
        Rk = scipy.linalg.qr(M, mode="r", check_finite=False)[0]
        k = est.size
        Rk = Rk[: k + 1] if Rk.shape[0] >= k + 1 else np.vstack([Rk, np.zeros((k + 1 - Rk.shape[0], k + 1))])
        return _small_svd(Rk[:k, :k], Rk[:k, k], float(r_s @ r_s))
    if solver == "gram":
        G = design.gram()
        Gss = G[np.ix_(est, est)] / np.outer(D, D)
        g = (G[est, P] - G[est, :P] @ p0) / D
        yy = float(G[P, P] - 2 * p0 @ G[:P, P] + p0 @ G[:P, :P] @ p0)
        lam, V = np.linalg.eigh(Gss)
        order = np.argsort(lam)[::-1]
        lam, V = lam[order], V[:, order]
        s = np.sqrt(np.clip(lam, 0.0, None))
        proj = V.T @ g
        c = np.where(s > 0, proj / np.where(s > 0, s, 1.0), 0.0)
        return _Decomp(s, V, c, yy)
    if solver == "svd":
        if not isinstance(design, GroupDesign):
            raise EstimationError("solver 'svd' needs the in-memory GroupDesign (the stacked regressor matrix)")
        A = np.concatenate([X[:, est] for X in design.X]) / D
        b = np.concatenate([y - X @ p0 for X, y in zip(design.X, design.y, strict=True)])
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        return _Decomp(s, Vt.T, U.T @ b, float(b @ b))
    raise EstimationError(f"solver must be 'qr', 'svd' or 'gram' here, got {solver!r}")


def _solve(design: Design, est: np.ndarray, p0: np.ndarray, prior_std: np.ndarray, *, solver: Solver,
           rtol: float, prior_weighting: bool, noise_std: float | None) -> _Solution:
    p = p0.copy()
    D = np.sqrt(design.colsq[est])
    k = est.size
    if k == 0:
        empty = _Decomp(np.zeros(0), np.zeros((0, 0)), np.zeros(0), 0.0)
        return _Solution(est, p, D, empty, empty, np.zeros(0, bool), rtol, 1.0, None, float("nan"))
    data = _data_decomposition(design, est, p0, D, solver)
    smax = float(data.s[0]) if data.s.size else 0.0
    keep = data.s > rtol * smax
    rss0 = max(data.yy - float(np.sum(data.c[keep] ** 2)), 0.0)
    final, w, M0s = data, 1.0, None
    ps = prior_std[est]
    has_prior = np.isfinite(ps) & (ps > 0)
    if prior_weighting and np.any(has_prior):
        if noise_std is not None:
            sig = float(noise_std)
        else:
            dof = design.n - int(keep.sum())
            sig = math.sqrt(rss0 / dof) if dof > 0 else float("nan")
        if not math.isfinite(sig) or sig <= 0:
            sig = math.sqrt(max(rss0, _EPS) / max(design.n, 1)) or 1.0
        w = 1.0 / sig
        rows = np.flatnonzero(has_prior)
        Prow = np.zeros((rows.size, k))
        Prow[np.arange(rows.size), rows] = 1.0 / (ps[rows] * D[rows])  # scaled coordinates z = D p_s
        M0s = np.zeros(k)
        M0s[rows] = 1.0 / (ps[rows] * D[rows]) ** 2
        B = np.vstack([w * (data.s[:, None] * data.V.T), Prow])
        rhs = np.concatenate([w * data.c, np.zeros(rows.size)])
        final = _small_svd(B, rhs, float(w * w * data.yy))
        keep = final.s > rtol * float(final.s[0])
    z = final.V[:, keep] @ (final.c[keep] / final.s[keep])
    p[est] = p0[est] + z / D
    return _Solution(est, p, D, data, final, keep, rtol, w, M0s, rss0)


def _hplus(sol: _Solution) -> np.ndarray:
    """(AᵀA)⁺ of the inverted (scaled, weighted) problem over the retained directions."""
    V = sol.final.V[:, sol.keep]
    return (V / sol.final.s[sol.keep] ** 2) @ V.T


# ---------------------------------------------------------------------------------------------
# Estimator
# ---------------------------------------------------------------------------------------------
class EquationError:
    """Equation-error estimator: SVD principal-component regression over an analysis group.

    Parameters
    ----------
    svd_rtol : float, optional
        Drop principal directions with singular value below ``svd_rtol · s_max`` of the
        column-scaled thinned regressor matrix.  Default ``sqrt(N · eps)`` (SIDPAC lesq rule).
    solver : {"qr", "svd", "gram", "tsqr"}
        See the module docstring; all give the same estimates.  ``"tsqr"`` streams the group
        (:class:`aerofit.estimate.equation_error.tsqr.StreamingDesign`): design matrices are built maneuver
        by maneuver, reduced to the triangular factor of [A | y] and dropped, then rebuilt once
        for the residual pass; on Dask when *engine* is distributed.
    colored_residuals : bool
        Report standard errors corrected for colored residuals (``std``); the conventional
        ones are always in ``std_conventional``.
    max_lag : int, "auto" or None
        Truncate the residual autocorrelation at this lag: ``"auto"`` (default) per maneuver by
        :func:`auto_lag`; ``None`` all lags (SIDPAC ``r_colores``).
    prior_weighting : bool
        Use prior standard deviations (``prior = {value, std}``) as a-priori information.
    noise_std : float, optional
        Measurement-noise standard deviation for the prior weighting (default: from the
        unweighted fit).
    cond_threshold : float
        Condition index above which a dimension is reported as collinear (Belsley: 30).
    corr_threshold : float
        |correlation| above which regressor pairs and parameter pairs are flagged.
    min_knot_samples : int
        Knots whose neighbourhood holds fewer samples are reported as weakly supported.
    engine : aerofit.parallel.Engine or dask.distributed.Client, optional
        Where the ``"tsqr"`` solver builds and reduces the blocks: in process (None or a
        non-distributed Engine) or on a Dask cluster (``dask.array.linalg.tsqr``).
    chunk_rows : int
        ``"tsqr"`` in process: fold maneuvers into the triangular factor once this many rows
        are pending (bounds the memory to about ``chunk_rows · (P + 1)`` floats).
    drop_nonfinite : bool
        Leave out samples whose coefficient or model variables are not finite (unrepaired
        dropouts), reporting the count per maneuver in ``diagnostics.messages`` and
        ``settings["dropped_rows"]``; default False: such a sample is an error naming the
        maneuver and row.
    band_hz : float, "auto" or None
        Fit in the band below this frequency [Hz]: the coefficient and every regressor column
        of each maneuver low-passed by the same filter (:func:`band_limit`), which removes the
        bias the reconstruction's smoothing and the regressors' noise put on control and rate
        derivatives.  The fit statistics, residuals and predictions are then those of the
        band-limited data.  ``"auto"``: chosen per fit from the data's noise spectrum
        (:func:`aerofit.estimate.equation_error.band.choose_band`: half the lowest frequency
        where the coefficient's or a regressor's spectrum meets its noise floor, clipped);
        the chosen band, the rule and each maneuver's edge are in ``settings``
        (``band_hz``, ``band_rule``, ``band_auto``).  None (default): every frequency.  Not
        with solver ``"tsqr"``.

    Examples
    --------
    >>> import numpy as np
    >>> from aerofit.aero import AeroModel, make_term
    >>> m = AeroModel([make_term("Cm_0", "Cm"), make_term("Cm_alpha", "Cm", "alpha")])
    >>> a = np.linspace(0.0, 0.2, 50)
    >>> res = EquationError().fit(m, "Cm", [({"alpha": a}, 0.05 - 0.8 * a, {}, "m1")])
    >>> round(res.value("Cm_alpha"), 12), round(res.fit.F, 6)
    (-0.8, 100.0)
    """

    def __init__(
        self,
        svd_rtol: float | None = None,
        solver: Solver = "qr",
        colored_residuals: bool = True,
        max_lag: int | Literal["auto"] | None = "auto",
        prior_weighting: bool = True,
        noise_std: float | None = None,
        cond_threshold: float = 30.0,
        corr_threshold: float = 0.9,
        min_knot_samples: int = 20,
        engine: Any = None,
        chunk_rows: int = 100_000,
        drop_nonfinite: bool = False,
        band_hz: float | Literal["auto"] | None = None,
    ) -> None:
        if solver not in _SOLVERS:
            raise EstimationError(f"solver must be one of {', '.join(map(repr, _SOLVERS))}, got {solver!r}")
        if engine is not None and solver != "tsqr":
            raise EstimationError(f"engine is used by solver 'tsqr' only, got solver {solver!r}")
        if not isinstance(chunk_rows, int) or chunk_rows < 1:
            raise EstimationError(f"chunk_rows must be a positive integer, got {chunk_rows!r}")
        if band_hz is not None and band_hz != "auto" and not (
                isinstance(band_hz, (int, float)) and not isinstance(band_hz, bool) and math.isfinite(band_hz)
                and band_hz > 0):
            raise EstimationError(f"band_hz must be a positive frequency in Hz, 'auto' or None, got {band_hz!r}")
        if band_hz is not None and solver == "tsqr":
            raise EstimationError("band_hz (band-limited equation error) is not available with solver 'tsqr'; "
                                  "use 'qr', 'svd' or 'gram'")
        if svd_rtol is not None and not (0 <= svd_rtol < 1):
            raise EstimationError(f"svd_rtol must be in [0, 1), got {svd_rtol!r}")
        if max_lag is not None and max_lag != "auto" and (not isinstance(max_lag, int) or max_lag < 0):
            raise EstimationError(f"max_lag must be >= 0, got {max_lag!r}")
        self.svd_rtol = svd_rtol
        self.solver: Solver = solver
        self.colored_residuals = colored_residuals
        self.max_lag = max_lag
        self.prior_weighting = prior_weighting
        self.noise_std = noise_std
        self.cond_threshold = cond_threshold
        self.corr_threshold = corr_threshold
        self.min_knot_samples = min_knot_samples
        self.engine = engine
        self.chunk_rows = chunk_rows
        self.drop_nonfinite = drop_nonfinite
        self.band_hz = band_hz

    def get_params(self) -> dict[str, Any]:
        """Settings as JSON-ready values (the engine as a short description)."""
        d = {k: getattr(self, k) for k in ("svd_rtol", "solver", "colored_residuals", "max_lag",
                                           "prior_weighting", "noise_std", "cond_threshold",
                                           "corr_threshold", "min_knot_samples", "drop_nonfinite")}
        if self.band_hz is not None:  # additive: present only when used
            d["band_hz"] = self.band_hz
        if self.solver == "tsqr":
            d["chunk_rows"] = self.chunk_rows
            d["engine"] = _describe_engine(self.engine)
        return d

    def tolerance(self, n: int) -> float:
        """Relative singular-value threshold used for *n* samples."""
        rtol = math.sqrt(max(n, 1) * _EPS) if self.svd_rtol is None else float(self.svd_rtol)
        if self.solver == "gram":
            rtol = max(rtol, 1e-7)
        return rtol

    # -------------------------------------------------------------------------------------
    def fit(self, model: AeroModel, coefficient: str, data: Iterable[DataLike] | Design,
            group: str = "") -> EquationErrorResult:
        """Estimate *coefficient*'s free parameters of *model* from the group *data*.

        Parameters
        ----------
        model : AeroModel
            Structure, fixed parameters, priors and starting values.
        coefficient : str
            One of ``model.coefficients``.
        data : iterable of ManeuverData or (variables, y, meta, maneuver_id[, t]), or a Design
            A prebuilt :class:`GroupDesign` or :class:`~aerofit.estimate.equation_error.tsqr.StreamingDesign`
            is fitted as it is (solvers "qr"/"tsqr" and "gram" accept either; "svd" needs a
            GroupDesign).
        group : str
            Analysis-group name for the record.
        """
        if coefficient not in model.coefficients:
            raise ModelSpecError(f"model {model.name!r} has no coefficient {coefficient!r}; it has {model.coefficients}")
        dropped_rows: dict[str, int] = {}
        if not isinstance(data, Design) and self.drop_nonfinite:
            data, dropped_rows = drop_nonfinite_rows(model, coefficient, as_maneuver_data(data))
        if isinstance(data, Design):
            design = data
        elif self.solver == "tsqr":
            design = StreamingDesign(model, coefficient, data, engine=self.engine, chunk_rows=self.chunk_rows)
        else:
            design = GroupDesign(model, coefficient, data, band_hz=self.band_hz)
        if design.names != tuple(model.parameters_of(coefficient)):
            raise EstimationError("GroupDesign was built for a different model structure")
        res = self._fit_design(model, design, group)
        if dropped_rows:
            msgs = tuple(f"maneuver {k}: {v} samples with non-finite values left out" for k, v in dropped_rows.items())
            res = replace(res, diagnostics=replace(res.diagnostics, messages=res.diagnostics.messages + msgs),
                          settings={**res.settings, "dropped_rows": dropped_rows})
        return res

    def _fit_design(self, model: AeroModel, design: Design, group: str) -> EquationErrorResult:
        coefficient = design.coefficient
        names = design.names
        P = len(names)
        idx = model.parameter_indices(list(names))
        theta_all = model.theta
        theta = theta_all[idx]
        fixed = model.fixed_mask[idx]
        pv_all, ps_all = model.prior()
        prior_v, prior_std = pv_all[idx], ps_all[idx]
        p0 = theta.copy()
        use_prior = ~fixed & np.isfinite(prior_v)
        p0[use_prior] = prior_v[use_prior]
        N = design.n
        colmax = max(float(design.colsq.max()) if P else 0.0, 1e-300)
        supported = design.colsq > 1e-24 * colmax
        estimated = ~fixed & supported
        est = np.flatnonzero(estimated)
        rtol = self.tolerance(N)
        sol = _solve(design, est, p0, prior_std, solver="qr" if self.solver == "tsqr" else self.solver, rtol=rtol,
                     prior_weighting=self.prior_weighting, noise_std=self.noise_std)
        p = sol.p

        # second pass: predictions, residuals, statistics (and the colored-residual information)
        rp = design.residual_pass(p, est, self.colored_residuals, self.max_lag)
        preds, moments, rss = rp.predictions, rp.moments, rp.rss
        total = None
        for m in moments.values():
            total = m if total is None else total + m
        assert total is not None
        fit = total.statistics()
        dof = N - est.size
        sigma2 = rss / dof if dof > 0 else float("nan")
        var_y = total.m2y / N
        pse_val = rss / N + 2.0 * (var_y / 2.0) * est.size / N

        # covariance
        cov_c = np.zeros((P, P))
        cov_col = np.zeros((P, P))
        if est.size:
            Hp = _hplus(sol)
            Dinv = 1.0 / sol.D
            if sol.M0s is None:
                Cs = sigma2 * Hp
            else:
                Cs = Hp
            cov_c[np.ix_(est, est)] = Cs * np.outer(Dinv, Dinv)
            if self.colored_residuals:
                assert rp.info is not None
                info_s = rp.info * np.outer(Dinv, Dinv)
                mid = (sol.w ** 4) * info_s
                if sol.M0s is not None:
                    mid = mid + np.diag(sol.M0s)
                Ccol = Hp @ mid @ Hp
                cov_col[np.ix_(est, est)] = 0.5 * (Ccol + Ccol.T) * np.outer(Dinv, Dinv)
            else:
                cov_col = cov_c
        # unsupported free parameters with a prior σ keep that uncertainty
        unsup = ~fixed & ~supported
        for j in np.flatnonzero(unsup & np.isfinite(prior_std)):
            cov_c[j, j] = cov_col[j, j] = prior_std[j] ** 2
        cov = cov_col if self.colored_residuals else cov_c
        std = np.sqrt(np.clip(np.diag(cov), 0, None))
        std_c = np.sqrt(np.clip(np.diag(cov_c), 0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(std, std)
        corr[~np.isfinite(corr)] = 0.0
        np.fill_diagonal(corr, np.where(std > 0, 1.0, 0.0))

        dropped = self._dropped(sol, names)
        diag = self._diagnostics(model, design, sol, names, supported, fixed, corr, est)
        for dd in dropped:
            log.info("%s: %s", coefficient, dd.describe())
        converged = bool(np.all(np.isfinite(p)))
        if not converged:
            log.warning("%s equation-error fit produced non-finite estimates", coefficient)
        theta_new = theta_all.copy()
        theta_new[idx] = p
        settings = self.get_params()
        settings["svd_rtol_used"] = rtol
        choice = getattr(design, "band_choice", None)
        if choice is not None:  # additive: the band chosen from the data, and why
            settings["band_hz"] = choice.band_hz
            settings["band_rule"] = "auto"
            settings["band_auto"] = choice.to_dict()
        return EquationErrorResult(
            model=model.with_theta(theta_new), coefficient=coefficient, group=group, maneuvers=design.ids,
            n_samples=N, names=names, values=_ro(p), std=_ro(std), std_conventional=_ro(std_c), p0=_ro(p0),
            fixed=_robool(fixed), estimated=_robool(estimated), cov=_ro(cov), cov_conventional=_ro(cov_c),
            corr=_ro(corr), fit=fit, fit_by_maneuver={k: m.statistics() for k, m in moments.items()},
            dropped=tuple(dropped), diagnostics=diag, rank=int(sol.keep.sum()), svd_rtol=rtol,
            sigma=math.sqrt(sigma2) if math.isfinite(sigma2) else float("nan"), pse=pse_val,
            converged=converged, predictions=preds, settings=settings,
        )

    # -------------------------------------------------------------------------------------
    @staticmethod
    def _dropped(sol: _Solution, names: Sequence[str]) -> list[DroppedDirection]:
        out: list[DroppedDirection] = []
        if sol.est.size == 0:
            return out
        smax = float(sol.final.s[0]) if sol.final.s.size else 0.0
        V = sol.final.V
        est_names = [names[j] for j in sol.est]
        # directions beyond the rank of the small matrix (more parameters than rows) count too
        k = sol.est.size
        ndir = V.shape[1]
        for j in range(ndir):
            if sol.keep[j]:
                continue
            out.append(_direction(j, float(sol.final.s[j]), smax, V[:, j], est_names))
        if ndir < k:  # null space not represented by the thin SVD
            Q, _ = np.linalg.qr(np.column_stack([V, np.eye(k)]))
            for j in range(ndir, k):
                out.append(_direction(j, 0.0, smax, Q[:, j], est_names))
        return out

    def _diagnostics(self, model: AeroModel, design: Design, sol: _Solution, names: Sequence[str],
                     supported: np.ndarray, fixed: np.ndarray, corr: np.ndarray,
                     est: np.ndarray) -> IdentifiabilityDiagnostics:
        msgs: list[str] = []
        est_names = tuple(names[j] for j in est)
        unsupported = tuple(n for n, s, f in zip(names, supported, fixed, strict=True) if not s and not f)
        if unsupported:
            msgs.append(f"no data in this group for {', '.join(unsupported)}: left at prior/starting value")
        s = sol.data.s
        V = sol.data.V
        if s.size:
            with np.errstate(divide="ignore"):
                eta = np.where(s > 0, s[0] / s, np.inf)
            cond = float(eta[-1]) if eta.size else 1.0
            # variance-decomposition proportions over dimensions with s > 0
            pos = s > 0
            phi = np.zeros_like(V)
            phi[:, pos] = V[:, pos] ** 2 / s[pos] ** 2
            tot = phi.sum(axis=1, keepdims=True)
            pi = np.divide(phi, tot, out=np.zeros_like(phi), where=tot > 0)
        else:
            eta = np.zeros(0)
            cond = 1.0
            pi = np.zeros((0, 0))
        sets = []
        for kdim in range(eta.size):
            if eta[kdim] > self.cond_threshold:
                if math.isfinite(eta[kdim]):
                    inv = tuple(est_names[j] for j in np.flatnonzero(pi[:, kdim] > 0.5))
                else:
                    inv = tuple(est_names[j] for j in np.flatnonzero(np.abs(V[:, kdim]) > 0.3))
                if len(inv) >= 2 or not math.isfinite(eta[kdim]):
                    sets.append((float(eta[kdim]), inv))
        for c, inv in sets:
            # beyond 1e12 the index is rounding noise: say what it means instead of its digits
            ctext = f"{c:.3g}" if c < 1e12 else "> 1e12, exactly collinear in this group"
            msgs.append(f"collinear set (condition index {ctext}): {', '.join(inv)}")
        # regressor correlations (Pearson over the group) from the Gram matrix
        creg = []
        if est.size >= 2:
            G = (V * s ** 2) @ V.T * np.outer(sol.D, sol.D)  # AᵀA of estimated columns
            mu = design.colsum[est] / design.n
            C = G / design.n - np.outer(mu, mu)
            var = np.diag(C).copy()
            ok = var > 1e-12 * np.maximum(np.diag(G) / design.n, 1e-300)
            sd = np.sqrt(np.where(ok, var, 1.0))
            R = C / np.outer(sd, sd)
            for a in range(est.size):
                for b in range(a + 1, est.size):
                    if ok[a] and ok[b] and abs(R[a, b]) > self.corr_threshold:
                        creg.append((est_names[a], est_names[b], float(np.clip(R[a, b], -1, 1))))
        cpar = []
        for a in range(len(est)):
            for b in range(a + 1, len(est)):
                r = corr[est[a], est[b]]
                if abs(r) > self.corr_threshold:
                    cpar.append((names[est[a]], names[est[b]], float(r)))
        for na, nb, r in creg:
            msgs.append(f"regressors of {na} and {nb} are correlated (r = {r:+.3f}) in this group: "
                        f"hold one at its baseline value (fixed = ...) and estimate the other, "
                        f"as the paper did for the α̇ and q terms of Cm")
        for na, nb, r in cpar:
            if not any({na, nb} == {x, y} for x, y, _ in creg):
                msgs.append(f"estimates of {na} and {nb} are correlated (r = {r:+.3f}): consider fixing one")
        weak = self._weak_knots(model, design)
        for w in weak:
            msgs.append(f"knot with little data: {w}")
        for m in msgs:
            log.info("%s: %s", design.coefficient, m)
        return IdentifiabilityDiagnostics(
            condition_number=cond, condition_indices=_ro(eta), variance_proportions=_ro(pi),
            free_names=est_names, collinear_sets=tuple(sets), correlated_regressors=tuple(creg),
            correlated_parameters=tuple(cpar), unsupported=unsupported, weak_knots=tuple(weak),
            messages=tuple(msgs),
        )

    def _weak_knots(self, model: AeroModel, design: Design) -> list[str]:
        out = []
        for t in model.terms_of(design.coefficient):
            if t.fixed or not t.dims:
                continue
            counts = knot_counts(t, design.items)
            if counts is None:
                continue
            for dim, cnt in zip(t.dims, counts, strict=True):
                for kn, c in zip(dim.display_knots, cnt, strict=True):
                    if 0 < sum(int(x) for x in cnt) and c < self.min_knot_samples:
                        out.append(f"{t.name} {dim.variable}={kn:g} has {int(c)} samples")
        return out


def _describe_engine(engine: Any) -> str | None:
    if engine is None:
        return None
    sched = getattr(engine, "scheduler", None)
    workers = getattr(engine, "workers", None)
    if sched or workers:
        return f"dask scheduler {sched}" if sched else f"dask local cluster, {workers} workers"
    if hasattr(engine, "submit"):
        try:
            addr = str(engine.scheduler_info().get("address", "?"))
        except Exception:  # a closed client still describes itself
            addr = "?"
        return f"dask client {addr}"
    return "in process"


def _robool(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=bool, copy=True)
    a.setflags(write=False)
    return a


def _direction(j: int, sj: float, smax: float, v: np.ndarray, names: Sequence[str]) -> DroppedDirection:
    order = np.argsort(-np.abs(v))
    load = {names[i]: float(v[i]) for i in order if abs(v[i]) > 0.05}
    return DroppedDirection(j, sj, sj / smax if smax > 0 else 0.0, load)


def knot_counts(term: Term, items: Sequence[ManeuverData]) -> list[np.ndarray] | None:
    """Samples nearest to each knot of *term*'s spline dimensions, over maneuvers where it applies.

    A sample counts for the knot it is closest to; samples where the term is inactive or its
    regressor is exactly zero carry no information about the knot values and are not counted.
    """
    if not term.dims:
        return None
    counts = [np.zeros(d.basis.size) for d in term.dims]
    for d in items:
        if not term.applies(d.meta):
            continue
        n = len(np.atleast_1d(d.y))
        needed = {VARIABLES[i] for i in variables_of(term.poly)}
        cols = {VAR_INDEX[v]: np.atleast_1d(np.asarray(d.variables[v], float)) for v in needed}
        reg = evaluate_polynomial(term.poly, cols, n)
        live = reg != 0
        for k, dim in enumerate(term.dims):
            x = np.atleast_1d(np.asarray(d.variables[dim.variable], float))[live]
            kn = np.asarray(dim.basis.knots)
            nearest = np.argmin(np.abs(x[:, None] - kn[None, :]), axis=1)
            counts[k] += np.bincount(nearest, minlength=kn.size)
    return counts
