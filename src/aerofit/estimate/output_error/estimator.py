"""Output-error estimation of aerodynamic model increments through the 6-DOF simulation.

The paper's "Model Adjustments Using Output Error" (LSIDNT): incremental parameters are added
to the equation-error model inside the nonlinear simulation, which is trimmed to each
maneuver's recorded initial condition and driven by the recorded surfaces; the increments are
estimated by nonlinear least squares on the measured-minus-simulated outputs, maneuver by
maneuver (then averaged per Mach point, paper Fig. 3) or over several maneuvers at once.

Unknowns
    * aero increments: on existing model parameters (``"Cn_beta"``, a spline node
      ``"Cn_beta[mach=0.4]"``, or every node of a term) or on new terms added to the model
      (:class:`Correction` with a :func:`~aerofit.aero.model.make_term` term, e.g. ΔCn_β on
      regressor ``beta`` with a Mach spline), each with optional bounds on its value;
    * per-maneuver nuisance parameters: initial-state offsets and output biases.

Cost
    ``cost="ml"``: maximum likelihood with a diagonal measurement-noise covariance R
    re-estimated between Gauss-Newton solves (the relaxation algorithm, Klein & Morelli §6.2;
    Jategaonkar §4.4), J = ½ Σ vᵀR⁻¹v + ½ N ln|R|.  ``cost="wls"``: weighted least squares with
    fixed weights 1/σ² (``noise_std`` given, else the initial residual variance).

Sensitivities
    Batched finite differences: the nominal trajectories of all maneuvers and every ± parameter
    perturbation go through one :meth:`SimulationProblem.simulate` call (see
    :mod:`aerofit.estimate.output_error.problem`).  With the fixed-step RK4 simulator the outputs are a
    smooth function of the parameters, so central differences are accurate to ~1e-9 relative;
    forward sensitivity equations would need the Jacobians of the compiled right-hand side
    (spline kernel, trim), and evaluated by directional differences they cost the same right-hand
    side evaluations as perturbed trajectories.

Accuracy
    Cramér–Rao bounds Cov = M⁻¹, M = Σ Sᵀ R⁻¹ S (S the output sensitivities), in sandwich form
    when the weights are not R⁻¹; and the colored-residual correction of Morelli & Klein
    (AIAA 95-3499), Cov = M⁻¹ [Σ_i Σ_j S(i)ᵀ R⁻¹ R_vv(i-j) R⁻¹ S(j)] M⁻¹ with the biased residual
    auto/cross-correlations R_vv.

Failures are results: a simulation that diverges at the start, during the iterations (the
solver shortens its step; each event is recorded) or in a sensitivity run is reported in the
result (``success``, ``status``, ``message``, ``divergences``), never hidden behind a penalty.

References
----------
Klein, V. and Morelli, E. A., *Aircraft System Identification: Theory and Practice*, AIAA, 2006,
ch. 6 (output error), §6.4 (colored residuals).  Morelli, E. A. and Klein, V., "Determining the
accuracy of aerodynamic model parameters estimated from flight test data", AIAA 95-3499.
Jategaonkar, R. V., *Flight Vehicle System Identification*, AIAA, 2006, ch. 4.
S-3B paper, section "Model Adjustments Using Output Error", Eq. (15), Fig. 3.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ...aero.model import AeroModel, Term, make_term
from ...errors import EstimationError, suggest
from ..vocabulary import vocabulary_json
from .problem import ANGLE_OUTPUTS, SimBatch, SimulationProblem, check_problem

log = logging.getLogger(__name__)

__all__ = [
    "Correction",
    "OEIteration",
    "DivergenceEvent",
    "ManeuverFit",
    "OutputErrorEstimator",
    "OutputErrorResult",
    "MachAverage",
    "fit_output_error",
    "fit_output_error_each",
    "average_by_mach",
]

_EPS = float(np.finfo(float).eps)
#: Filter error's gains (``filter_gain``).
FILTER_GAINS = ("steady", "time-varying")
_REL_STEP = {"central": _EPS ** (1.0 / 3.0), "forward": math.sqrt(_EPS)}


def _ro(a: Any, dtype: Any = float) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


# =============================================================================================
# What is estimated
# =============================================================================================
@dataclass(frozen=True)
class Correction:
    """One estimated increment.

    Parameters
    ----------
    target : str
        An existing term name (every parameter of the term gets an increment), an existing
        parameter name (``"Cn_beta[mach=0.4]"``), or -- with *term* -- the name of a new term.
    term : Term, optional
        A new increment term added to the model (from :func:`~aerofit.aero.model.make_term`),
        e.g. ``make_term("dCn_beta", "Cn", "beta", spline={"mach": {"knots": [...]}})``; its
        parameters (start values = the term's values, usually 0) are estimated.
    bounds : (float, float)
        Bounds on the parameter *value* (base + increment), e.g. ``(-inf, 0)`` keeps yaw damping
        negative.
    reference : str, optional
        The equation-error parameter or term the correction is compared with (Fig. 3 ratio).
        Default: the parameter itself; for a new term, the one term of the same coefficient with
        the same regressor.
    step : float, optional
        Absolute finite-difference step (default: relative step × max(|value|, |reference|, 0.01)).
    """

    target: str
    term: Term | None = None
    bounds: tuple[float, float] = (-math.inf, math.inf)
    reference: str | None = None
    step: float | None = None

    @classmethod
    def new_term(cls, name: str, coefficient: str, regressor: str, spline: Mapping[str, Any] | None = None,
                 when: Mapping[str, Any] | None = None, reference: str | None = None,
                 bounds: tuple[float, float] = (-math.inf, math.inf)) -> Correction:
        """An increment on a new term ``name`` (``coefficient += Δ(spline) · regressor``)."""
        return cls(name, make_term(name, coefficient, regressor, spline=spline, when=when, value=0.0),
                   bounds=bounds, reference=reference)


@dataclass(frozen=True)
class _AeroUnknowns:
    names: tuple[str, ...]
    index: np.ndarray  # into the expanded model's theta
    base: np.ndarray  # start values (equation-error values; 0 for new terms)
    reference: np.ndarray  # equation-error value the correction is compared with (NaN: none)
    reference_names: tuple[str, ...]
    lower: np.ndarray  # bounds on the value
    upper: np.ndarray
    step: np.ndarray  # NaN = automatic
    new_terms: tuple[str, ...]


def _as_increment(e: str | Term | Correction) -> Correction:
    if isinstance(e, Correction):
        return e
    if isinstance(e, Term):
        return Correction(e.name, term=e)
    if isinstance(e, str):
        return Correction(e)
    raise EstimationError(f"estimate entries must be names, Terms or Increments, got {e!r}")


def prepare_model(model: AeroModel, estimate: Sequence[str | Term | Correction]) -> AeroModel:
    """The model with the new increment terms of *estimate* added (values as given, usually 0)."""
    new = [inc.term for inc in map(_as_increment, estimate) if inc.term is not None]
    for t in new:
        if t.name in {tt.name for tt in model.terms}:
            raise EstimationError(f"increment term {t.name!r} already exists in model {model.name!r}; "
                                  "name the existing term to perturb it, or give the new term another name")
    return model.with_terms(new) if new else model


def _term_coords(term: Term) -> list[dict[str, float]]:
    """Knot coordinates (internal units) of each parameter of *term*, C order."""
    if not term.dims:
        return [{}]
    grids = np.meshgrid(*[np.asarray(d.basis.knots) for d in term.dims], indexing="ij")
    return [{d.variable: float(g[idx]) for d, g in zip(term.dims, grids, strict=True)}
            for idx in np.ndindex(*term.shape)]


def _term_value_at(term: Term, coords: Mapping[str, float]) -> float:
    if not term.dims:
        return float(np.asarray(term.value).ravel()[0])
    if any(d.variable not in coords for d in term.dims):
        return math.nan
    B = term.basis_matrix({d.variable: np.array([coords[d.variable]]) for d in term.dims}, 1)
    return float(B[0] @ np.asarray(term.value, float).ravel())


def _resolve(model: AeroModel, estimate: Sequence[str | Term | Correction]) -> _AeroUnknowns:
    """Map the *estimate* entries onto parameters of *model* (already :func:`prepare_model`-ed)."""
    if not estimate:
        raise EstimationError("nothing to estimate: give at least one parameter, term or Correction")
    pnames = model.parameter_names
    pindex = {n: i for i, n in enumerate(pnames)}
    theta = model.theta
    names: list[str] = []
    idx: list[int] = []
    ref: list[float] = []
    ref_names: list[str] = []
    lo: list[float] = []
    hi: list[float] = []
    steps: list[float] = []
    new_terms: list[str] = []
    for inc in map(_as_increment, estimate):
        if inc.term is not None:
            term = model.term(inc.term.name)
            new_terms.append(term.name)
            sl = model.term_slice(term.name)
            ref_term = _reference_term(model, term, inc.reference)
            coords = _term_coords(term)
            for k, (n, i) in enumerate(zip(term.parameter_names(), range(sl.start, sl.stop), strict=True)):
                names.append(n)
                idx.append(i)
                if ref_term is None:
                    ref.append(math.nan)
                    ref_names.append("")
                elif isinstance(ref_term, str):  # a parameter name
                    ref.append(float(theta[pindex[ref_term]]))
                    ref_names.append(ref_term)
                else:
                    ref.append(_term_value_at(ref_term, coords[k]))
                    ref_names.append(ref_term.name)
        elif inc.target in pindex:
            i = pindex[inc.target]
            names.append(inc.target)
            idx.append(i)
            r = inc.reference or inc.target
            if r not in pindex:
                raise EstimationError(f"reference {r!r} of {inc.target!r} is not a parameter{suggest(r, pnames)}")
            ref.append(float(theta[pindex[r]]))
            ref_names.append(r)
        elif inc.target in {t.name for t in model.terms}:
            term = model.term(inc.target)
            sl = model.term_slice(term.name)
            for n, i in zip(term.parameter_names(), range(sl.start, sl.stop), strict=True):
                names.append(n)
                idx.append(i)
                ref.append(float(theta[i]))
                ref_names.append(n)
        else:
            raise EstimationError(
                f"model {model.name!r} has no parameter or term {inc.target!r}"
                f"{suggest(inc.target, list(pindex) + [t.name for t in model.terms])}; "
                "to add a new increment term use Correction.new_term(...)")
        n_added = len(names) - len(lo)
        lo.extend([float(inc.bounds[0])] * n_added)
        hi.extend([float(inc.bounds[1])] * n_added)
        steps.extend([math.nan if inc.step is None else float(inc.step)] * n_added)
    if len(set(idx)) != len(idx):
        dup = sorted({names[k] for k in range(len(idx)) if idx.count(idx[k]) > 1})
        raise EstimationError(f"parameters estimated twice: {dup}")
    base = theta[np.array(idx, dtype=np.int64)]
    lo_a, hi_a = np.array(lo), np.array(hi)
    if np.any(lo_a >= hi_a):
        k = int(np.flatnonzero(lo_a >= hi_a)[0])
        raise EstimationError(f"bounds of {names[k]!r}: lower {lo_a[k]} must be below upper {hi_a[k]}")
    if np.any((base < lo_a) | (base > hi_a)):
        k = int(np.flatnonzero((base < lo_a) | (base > hi_a))[0])
        raise EstimationError(f"start value {base[k]} of {names[k]!r} is outside its bounds [{lo_a[k]}, {hi_a[k]}]")
    return _AeroUnknowns(tuple(names), np.array(idx, dtype=np.int64), base, np.array(ref), tuple(ref_names),
                         lo_a, hi_a, np.array(steps), tuple(new_terms))


def _reference_term(model: AeroModel, term: Term, reference: str | None) -> Term | str | None:
    if reference is not None:
        if reference in model.parameter_names:
            return reference
        return model.term(reference)
    same = [t for t in model.terms_of(term.coefficient) if t.name != term.name and t.poly == term.poly]
    return same[0] if len(same) == 1 else None


# =============================================================================================
# Solver adapter (the adaptive NL2SOL-type solver of estimate/nls.py, else SciPy)
# =============================================================================================
@dataclass
class _SolveOut:
    x: np.ndarray
    success: bool
    status: int
    message: str
    nfev: int
    njev: int
    nit: int
    solver: str
    history: tuple[Any, ...] = ()


class _Abort(Exception):
    """Raised inside the residual/Jacobian callbacks to stop the solver with a reported reason."""

    def __init__(self, status: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def _solve(fun: Callable[[np.ndarray], np.ndarray], jac: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
           lower: np.ndarray, upper: np.ndarray, solver: str, max_iterations: int, xtol: float | None,
           ftol: float | None, gtol: float | None) -> _SolveOut:
    """Minimise ½‖fun(x)‖² from *x0* within bounds; non-finite residuals mean "not computable".

    ``solver="nl2sol"``: :class:`aerofit.estimate.solvers.nls.AdaptiveNLS` (adaptive Gauss-Newton /
    augmented secant model in a trust region, halving the radius at trial points whose
    simulation diverged).  ``"trf"``/``"lm"``: :func:`scipy.optimize.least_squares` (TRF also
    shrinks its radius at non-finite residuals).  Tolerances ``None`` take each solver's defaults.
    """
    if solver in ("nl2sol", "auto"):
        try:
            from ..solvers.nls import AdaptiveNLS
        except ImportError:  # pragma: no cover - nls.py is part of the package
            AdaptiveNLS = None  # type: ignore[assignment,misc]
        if AdaptiveNLS is not None:
            kw: dict[str, Any] = {"max_iter": max_iterations, "max_nfev": 4 * max_iterations + 10,
                                  "covariance": None, "warn": False}
            if xtol is not None:
                kw["xctol"] = xtol
            if ftol is not None:
                kw["rfctol"] = ftol
            res = AdaptiveNLS(**kw).solve(fun, x0, jac=jac, bounds=(lower, upper))
            return _SolveOut(np.asarray(res.x, float), bool(res.success), int(res.status), str(res.message),
                             int(res.nfev), int(res.njev), int(res.niter), "nl2sol", tuple(res.history))
        solver = "trf"
    from scipy.optimize import least_squares

    method = solver
    bounded = bool(np.any(np.isfinite(lower)) or np.any(np.isfinite(upper)))
    if method == "lm" and bounded:
        method = "trf"
    tol = {"xtol": 1e-10 if xtol is None else xtol, "ftol": 1e-10 if ftol is None else ftol,
           "gtol": 1e-10 if gtol is None else gtol}
    res = least_squares(fun, x0, jac=jac, bounds=(lower, upper) if bounded else (-np.inf, np.inf),
                        method=method, x_scale="jac", max_nfev=4 * max_iterations + 10, **tol)
    status = {-1: "improper_input", 0: "max_evaluations", 1: "gtol", 2: "ftol", 3: "xtol", 4: "ftol_xtol"}
    return _SolveOut(np.asarray(res.x, float), bool(res.status > 0), int(res.status),
                     f"{status.get(int(res.status), res.status)}: {res.message}", int(res.nfev), int(res.njev or 0),
                     int(res.njev or 0), f"scipy.least_squares[{method}]", ())


# =============================================================================================
# Results
# =============================================================================================
@dataclass(frozen=True)
class OEIteration:
    """One accepted iterate: cost, parameters (all unknowns) and the noise std used."""

    outer: int  # ML relaxation pass (R update); 0 for WLS
    iteration: int  # solver iteration within the pass (one Jacobian each)
    cost: float  # ½ Σ w e² at x with the pass's weights
    x: np.ndarray
    noise_std: np.ndarray  # (n_y,) or (M, n_y)
    nfev: int  # simulation calls so far (residual evaluations)

    def to_dict(self) -> dict[str, Any]:
        return {"outer": self.outer, "iteration": self.iteration, "cost": self.cost, "x": self.x.tolist(),
                "noise_std": self.noise_std.tolist(), "nfev": self.nfev}


@dataclass(frozen=True)
class DivergenceEvent:
    """A simulation that diverged: where in the fit, which maneuver, why and when."""

    phase: str  # "start", "iteration", "sensitivity", "final"
    maneuver: str
    reason: str
    time: float  # [s] from the maneuver start
    parameter: str = ""  # perturbed unknown (sensitivity runs)

    def __str__(self) -> str:
        what = f" (perturbing {self.parameter})" if self.parameter else ""
        return f"{self.phase}: maneuver {self.maneuver!r}{what}: {self.reason} at t = {self.time:.2f} s"


@dataclass(frozen=True)
class ManeuverFit:
    """Measured and simulated time histories of one maneuver (SI)."""

    maneuver_id: str
    t: np.ndarray  # (n,)
    output_names: tuple[str, ...]
    measured: np.ndarray  # (n, n_y), NaN where missing
    simulated: np.ndarray  # (n, n_y) at the estimate (output biases included)
    simulated_start: np.ndarray  # (n, n_y) at the start values (NaN if it diverged)
    mach: float
    fit: Mapping[str, Any]  # output -> FitStatistics

    def __post_init__(self) -> None:
        for f in ("t", "measured", "simulated", "simulated_start"):
            object.__setattr__(self, f, _ro(getattr(self, f)))

    def to_pandas(self) -> Any:
        import pandas as pd

        data: dict[str, np.ndarray] = {"t": self.t}
        for j, o in enumerate(self.output_names):
            data[f"{o}_measured"] = self.measured[:, j]
            data[f"{o}_simulated"] = self.simulated[:, j]
            data[f"{o}_start"] = self.simulated_start[:, j]
        return pd.DataFrame(data)


@dataclass(frozen=True)
class OutputErrorResult:
    """Output-error estimates, their accuracy, the fit and how the solver got there.

    Arrays are read-only.  ``value = base + increment`` for each estimated aero parameter;
    ``std`` is the Cramér–Rao standard error, ``std_colored`` the colored-residual corrected
    one (Morelli & Klein); ``reference`` the equation-error value the correction is compared
    with (``ratio = increment / reference``, paper Fig. 3).

    The shared result vocabulary (:mod:`aerofit.estimate.vocabulary`): ``names`` are the
    ``parameter_names``, ``values`` the corrected values ``base + increment``, ``std``, ``success``,
    ``status``, ``message`` as above, and ``cov`` the covariance of all unknowns, the aero
    parameters (``names`` order) first, then the nuisance parameters.
    """

    parameter_names: tuple[str, ...]
    base: np.ndarray
    increment: np.ndarray
    std: np.ndarray
    std_colored: np.ndarray
    cov: np.ndarray  # all unknowns (aero, then nuisance)
    cov_colored: np.ndarray
    reference: np.ndarray
    reference_names: tuple[str, ...]
    nuisance_names: tuple[str, ...]
    nuisance: np.ndarray
    nuisance_std: np.ndarray
    output_names: tuple[str, ...]
    noise_std: np.ndarray  # (n_y,) shared, or (M, n_y) per maneuver: final residual std
    maneuvers: tuple[ManeuverFit, ...]
    fit: Mapping[str, Any]  # output -> FitStatistics over all maneuvers
    cost: float  # final cost (ML negative log-likelihood up to a constant, or ½ Σ w e²)
    cost_start: float
    cost_kind: str  # "ml" or "wls"
    success: bool
    status: str
    message: str
    iterations: int
    nfev: int  # residual evaluations (batched simulation calls)
    n_trajectories: int  # trajectories simulated in all
    history: tuple[OEIteration, ...]
    divergences: tuple[DivergenceEvent, ...]
    model: AeroModel | None  # the corrected model (None if unavailable)
    solver: str
    elapsed: float  # [s]
    settings: Mapping[str, Any] = field(default_factory=dict)
    solver_history: tuple[Any, ...] = ()  # per ML pass: (pass, the solver's own iteration records)
    # the sensor calibration's uncertainty carried into the estimates (estimate/oe_calibration.py):
    # {"block", "names", "sensitivity" (aero x calibration: d increment / d parameter), "cov"}
    calibration: Mapping[str, Any] = field(default_factory=dict)
    # turbulence (process noise) carried into the estimates (estimate/oe_turbulence.py):
    # {"intensity" [m/s], "scale_lengths" [m], "draws", "cov" (aero x aero)}
    turbulence: Mapping[str, Any] = field(default_factory=dict)
    # the σ per output the last solve weighted the residuals with (1/σ²), shaped like noise_std:
    # the ML pass's R (≈ noise_std), or WLS's fixed weights; empty when unknown
    weight_std: np.ndarray = field(default_factory=lambda: np.empty(0))
    # the filter-error method's noise model and filter, when the fit was made by filter error
    # (estimate/filter_error/nonlinear.py): process noise, measurement noise, gains, passes
    filter_error: Mapping[str, Any] = field(default_factory=dict)

    @property
    def method(self) -> str:
        """``"filter_error"`` or ``"output_error"``: how the residuals were formed (the JSON's ``method``)."""
        return "filter_error" if self.filter_error else "output_error"

    def __post_init__(self) -> None:
        for f in ("base", "increment", "std", "std_colored", "cov", "cov_colored", "reference", "nuisance",
                  "nuisance_std", "noise_std", "weight_std"):
            object.__setattr__(self, f, _ro(getattr(self, f)))

    @property
    def std_calibration(self) -> np.ndarray:
        """Standard error of each aero estimate due to the calibration's uncertainty: √diag(G C Gᵀ)
        with G = ∂increment/∂(calibration parameters), C their covariance; NaN where not propagated."""
        if not self.calibration:
            return _ro(np.full(len(self.parameter_names), np.nan))
        G = np.asarray(self.calibration["sensitivity"], float)
        C = np.asarray(self.calibration["cov"], float)
        return _ro(np.sqrt(np.clip(np.einsum("ij,jk,ik->i", G, C, G), 0, None)))

    @property
    def std_turbulence(self) -> np.ndarray:
        """Standard error of each aero estimate due to turbulence the fit did not model (process
        noise, estimated by simulation: estimate/oe_turbulence.py); NaN where not propagated."""
        if not self.turbulence:
            return _ro(np.full(len(self.parameter_names), np.nan))
        return _ro(np.sqrt(np.clip(np.diag(np.asarray(self.turbulence["cov"], float)), 0, None)))

    @property
    def std_total(self) -> np.ndarray:
        """√(std_colored² + std_calibration² + std_turbulence²): the estimate's standard error with
        the calibration's uncertainty and the turbulence included where they were propagated."""
        extra = np.nan_to_num(self.std_calibration) ** 2 + np.nan_to_num(self.std_turbulence) ** 2
        return _ro(np.sqrt(self.std_colored ** 2 + extra))

    # ---- derived -----------------------------------------------------------------------------
    @property
    def value(self) -> np.ndarray:
        """Corrected parameter values, base + increment."""
        return _ro(self.base + self.increment)

    @property
    def names(self) -> tuple[str, ...]:
        """The estimated aero parameters (the shared result vocabulary's name for ``parameter_names``)."""
        return self.parameter_names

    @property
    def values(self) -> np.ndarray:
        """Their corrected values, base + increment (the shared vocabulary's name for :attr:`value`)."""
        return self.value

    @property
    def correlation(self) -> np.ndarray:
        """Correlation matrix of all unknowns (aero first, then nuisance)."""
        d = np.sqrt(np.clip(np.diag(self.cov), 0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            c = self.cov / np.outer(d, d)
        return _ro(np.where(np.outer(d, d) > 0, c, np.nan))

    @property
    def ratio(self) -> np.ndarray:
        """Correction relative to the equation-error value (paper Fig. 3), NaN where none."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return _ro(np.where(np.abs(self.reference) > 0, self.increment / self.reference, np.nan))

    @property
    def maneuver_ids(self) -> tuple[str, ...]:
        return tuple(m.maneuver_id for m in self.maneuvers)

    @property
    def mach(self) -> float:
        """Mean Mach number of the maneuvers fitted."""
        return float(np.mean([m.mach for m in self.maneuvers]))

    @property
    def n_samples(self) -> int:
        return int(sum(int(np.sum(np.all(np.isfinite(m.measured), axis=1))) for m in self.maneuvers))

    def parameter(self, name: str) -> dict[str, float]:
        """``{value, increment, base, std, std_colored, reference, ratio}`` of one parameter."""
        if name not in self.parameter_names:
            raise EstimationError(f"no estimated parameter {name!r}{suggest(name, self.parameter_names)}")
        k = self.parameter_names.index(name)
        return {"value": float(self.base[k] + self.increment[k]), "increment": float(self.increment[k]),
                "base": float(self.base[k]), "std": float(self.std[k]), "std_colored": float(self.std_colored[k]),
                "reference": float(self.reference[k]), "ratio": float(self.ratio[k])}

    # ---- output ------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The result JSON (the field names of the equation-error result's JSON, and the shared
        vocabulary of :mod:`aerofit.estimate.vocabulary`)."""
        params = {}
        for k, n in enumerate(self.parameter_names):
            params[n] = {"value": float(self.base[k] + self.increment[k]), "std": float(self.std[k]), "fixed": False,
                         "increment": float(self.increment[k]), "base": float(self.base[k]),
                         "std_colored": float(self.std_colored[k]), "reference": float(self.reference[k]),
                         "reference_name": self.reference_names[k], "ratio": float(self.ratio[k])}
            if self.calibration:
                params[n]["std_calibration"] = float(self.std_calibration[k])
            if self.turbulence:
                params[n]["std_turbulence"] = float(self.std_turbulence[k])
            if self.calibration or self.turbulence:
                params[n]["std_total"] = float(self.std_total[k])
        nuis = {n: {"value": float(v), "std": float(s), "fixed": False}
                for n, v, s in zip(self.nuisance_names, self.nuisance, self.nuisance_std, strict=True)}
        noise = (dict(zip(self.output_names, self.noise_std.tolist(), strict=True)) if self.noise_std.ndim == 1 else
                 {m.maneuver_id: dict(zip(self.output_names, self.noise_std[i].tolist(), strict=True))
                  for i, m in enumerate(self.maneuvers)})
        return {
            "method": self.method,
            "model": self.model.name if self.model is not None else None,
            "maneuvers": list(self.maneuver_ids),
            "mach": {m.maneuver_id: m.mach for m in self.maneuvers},
            "n_samples": self.n_samples,
            "outputs": list(self.output_names),
            "cost_function": self.cost_kind,
            "parameters": params,
            "nuisance": nuis,
            "noise_std": noise,
            "fit": {o: s.to_dict() for o, s in self.fit.items()},
            "fit_by_maneuver": {m.maneuver_id: {o: s.to_dict() for o, s in m.fit.items()} for m in self.maneuvers},
            "converged": bool(self.success),
            "status": self.status,
            "message": self.message,
            "iterations": self.iterations,
            "nfev": self.nfev,
            "n_trajectories": self.n_trajectories,
            "cost": self.cost,
            "cost_start": self.cost_start,
            "solver": self.solver,
            "elapsed_s": self.elapsed,
            "divergences": [str(d) for d in self.divergences],
            "history": [h.to_dict() for h in self.history],
            "settings": dict(self.settings),
            **({"calibration": {"block": self.calibration.get("block", ""), "names": list(self.calibration["names"]),
                                "sensitivity": np.asarray(self.calibration["sensitivity"], float).tolist()}}
               if self.calibration else {}),
            **({"turbulence": {k: v for k, v in self.turbulence.items() if k != "cov"}} if self.turbulence else {}),
            **({"filter_error": dict(self.filter_error)} if self.filter_error else {}),
            **self._vocabulary_missing(),
        }

    def _vocabulary_missing(self) -> dict[str, Any]:
        """The shared vocabulary's JSON keys this result's JSON does not carry under the same name
        (``status`` and ``message`` it does): ``cov`` is the aero parameters' block, in ``names`` order."""
        P = len(self.parameter_names)
        voc = vocabulary_json(self.names, self.values, self.std, self.cov[:P, :P], self.success, self.status,
                              self.message)
        return {k: v for k, v in voc.items() if k not in ("status", "message")}

    def to_pandas(self) -> Any:
        """Parameter table (one row per estimated aero parameter)."""
        import pandas as pd

        return pd.DataFrame({
            "parameter": list(self.parameter_names), "base": self.base, "increment": self.increment,
            "value": self.value, "std": self.std, "std_colored": self.std_colored,
            "reference": self.reference, "ratio": self.ratio,
        }).set_index("parameter")

    def summary(self) -> str:
        head = (f"output error ({self.cost_kind}, {self.solver}) on {len(self.maneuvers)} maneuver(s), "
                f"{self.n_samples} samples: {'converged' if self.success else 'NOT CONVERGED'} "
                f"[{self.status}] after {self.iterations} iterations, {self.nfev} simulation calls, "
                f"{self.elapsed:.2f} s")
        lines = [head, f"  {self.message}" if self.message else "",
                 f"  {'parameter':<28}{'base':>12}{'increment':>12}{'value':>12}{'std':>11}{'std col.':>11}"]
        for k, n in enumerate(self.parameter_names):
            lines.append(f"  {n:<28}{self.base[k]:>12.5g}{self.increment[k]:>12.5g}{self.base[k] + self.increment[k]:>12.5g}"
                         f"{self.std[k]:>11.3g}{self.std_colored[k]:>11.3g}")
        for n, v, s in zip(self.nuisance_names, self.nuisance, self.nuisance_std, strict=True):
            lines.append(f"  {n:<28}{'':>12}{v:>12.5g}{'':>12}{s:>11.3g}")
        for o, s in self.fit.items():
            lines.append(f"  fit {o:<8} {s}")
        for d in self.divergences[:10]:
            lines.append(f"  diverged: {d}")
        return "\n".join(line for line in lines if line)

    def _repr_html_(self) -> str:
        """Jupyter: the estimated parameters (corrected value ± σ colored-residual corrected, the
        increment, σ total where calibration or turbulence were propagated), each to the second
        significant digit of its σ, and the fit statistics per output."""
        from ...htmlrepr import fit_statistics, result_html
        from ...numformat import estimate

        total = bool(self.calibration or self.turbulence)
        tot = self.std_total
        rows = []
        for k, n in enumerate(self.parameter_names):
            value, *extra = estimate(self.base[k] + self.increment[k], self.std_colored[k], *([tot[k]] if total else []))
            rows.append([n, value, estimate(self.increment[k], self.std_colored[k])[0], *extra])
        stats: list[tuple[str, Any]] = [
            ("maneuvers", ", ".join(self.maneuver_ids)), ("samples", self.n_samples),
            ("cost", f"{self.cost_kind} ({self.solver}), {self.iterations} iterations, {self.nfev} simulation calls"),
            ("status", f"{self.status}: {self.message}" if self.message else self.status)]
        stats += [fit_statistics(f"fit {o}", f) for o, f in self.fit.items()]
        stats += [(n, estimate(v, s)[0]) for n, v, s in zip(self.nuisance_names, self.nuisance, self.nuisance_std,
                                                             strict=True)]
        return result_html("output error", ["parameter", "value ± σ", "increment ± σ", *(["σ total"] if total else [])],
                           rows, stats)

    def plot(self, maneuver: str | int = 0, outputs: Sequence[str] | None = None) -> Any:
        """Measured vs simulated (start and estimate) time histories of one maneuver (Figure)."""
        from matplotlib.figure import Figure

        mf = self.maneuvers[maneuver] if isinstance(maneuver, int) else self.maneuvers[self.maneuver_ids.index(maneuver)]
        outs = list(outputs or self.output_names)
        fig = Figure(figsize=(8, 1.9 * len(outs) + 0.6), layout="constrained")
        axes = fig.subplots(len(outs), 1, sharex=True, squeeze=False)[:, 0]
        for ax, o in zip(axes, outs, strict=True):
            j = self.output_names.index(o)
            scale, unit = (180 / math.pi, "deg") if o in _ANGLE_UNITS else (1.0, _UNITS.get(o, ""))
            if o in ("p", "q", "r"):
                unit = "deg/s"
            ax.plot(mf.t, mf.measured[:, j] * scale, "k", lw=1.0, label="measured")
            ax.plot(mf.t, mf.simulated_start[:, j] * scale, "C1--", lw=1.0, label="start model")
            ax.plot(mf.t, mf.simulated[:, j] * scale, "C0", lw=1.2, label="output-error estimate")
            ax.set_ylabel(f"{o} [{unit}]" if unit else o)
            ax.grid(alpha=0.3)
        axes[0].legend(loc="best", fontsize=8)
        axes[0].set_title(f"{mf.maneuver_id} (Mach {mf.mach:.2f})")
        axes[-1].set_xlabel("t [s]")
        return fig


_ANGLE_UNITS = {"alpha", "beta", "phi", "theta", "psi", "alpha_vane", "beta_vane", "gamma", "p", "q", "r"}
_UNITS = {"V": "m/s", "ax": "m/s²", "ay": "m/s²", "az": "m/s²", "h": "m"}


# =============================================================================================
# The estimator
# =============================================================================================
CostKind = Literal["ml", "wls"]


class OutputErrorEstimator:
    """Output-error estimator (see module docstring).

    Parameters
    ----------
    estimate : sequence of str, Term or Correction
        The aero increments (see :class:`Correction`).
    outputs : sequence of str
        Measured outputs fitted (standard channel names, e.g. ``["beta", "p", "r", "phi", "ay"]``).
    cost : {"ml", "wls"}
        Maximum likelihood with R re-estimated, or weighted least squares with fixed weights.
    noise_std : mapping output -> σ, optional
        Measurement-noise standard deviations: WLS weights 1/σ² (ML starts from them).
    initial_states : sequence of str
        Per-maneuver initial-state offsets estimated (names the problem supports, e.g.
        ``"beta"``, ``"p"``, ``"phi"``).
    output_biases : sequence of str or True
        Outputs that get a per-maneuver constant bias (True: all outputs).
    sensitivity : {"central", "forward"}
        Finite-difference scheme of the batched sensitivity runs.
    solver : {"nl2sol", "gauss-newton", "trf", "lm"}
        ``"nl2sol"``: the project's adaptive solver (estimate/nls.py) when available, else
        SciPy's trust-region reflective; ``"trf"``, ``"lm"``: SciPy.  ``"gauss-newton"``: the
        modified Newton-Raphson of the output-error literature (Maine & Iliff; Jategaonkar §4.5),
        with the ML noise covariance re-estimated at every iterate instead of between solves,
        so a well-posed problem converges in the handful of iterations the book's method needs
        (see :meth:`_Fit.run_gauss_newton`); ``max_iterations`` bounds its iterations, ``xtol``
        is its step criterion in standard errors (default 1e-3).
    noise_per_maneuver : bool
        ML: one R per maneuver instead of one shared by all maneuvers.
    max_iterations : int
        Solver iteration limit per ML pass.
    xtol, ftol, gtol : float, optional
        Solver tolerances (NL2SOL: ``xctol``, ``rfctol``; SciPy: its three); default: the
        solver's own (NL2SOL's √eps and max(1e-10, eps^(2/3)); 1e-10 for SciPy).
    ml_passes : int
        Most R updates of the ML relaxation.  The relaxation converges linearly: where model
        error dominates a channel's residual its variance falls by a near-constant factor per
        pass, which can be well above one half, so the default allows 20.
    ml_rtol : float
        ML stops when every noise variance changes by less than this fraction.
    callback : callable(OEIteration), optional
        Called at every accepted iterate (progress reporting).
    method : {"output-error", "filter-error"}
        ``"filter-error"``: a Kalman filter on the simulation forms the residuals (the
        innovations) and turbulence is estimated as process noise
        (:mod:`aerofit.estimate.filter_error.nonlinear`); only :meth:`fit` supports it.
    process_noise : sequence of str, optional
        Filter error: the states that carry process noise, gust states ``u_g v_g w_g`` (σ in
        m/s) or physical states (``alpha``, ``q``, ...: white noise); default
        :func:`~aerofit.estimate.filter_error.nonlinear.default_process_noise` of the outputs
        (``w_g`` for longitudinal outputs, ``v_g`` for lateral ones, ``u_g`` with ``V``).
    process_noise_start : mapping, optional
        Filter error: start values of the intensities (default 0.5 m/s for gusts); all zero
        means none (the fit is then output error's).
    gust_scale_length : float
        Filter error: the gust states' scale length L [m]; their time constant is L/V.
    gust_model : {"dryden", "first-order"}
        Filter error: the gust states' shaping filters, Dryden's (u first order, v and w second
        order) or first order for every component.
    filter_passes : int
        Filter error: most passes of the noise step and the parameter step.
    filter_gain : {"steady", "time-varying"}
        Filter error: one steady-state gain per maneuver from the simulation linearized at its
        start (the book's), or a gain per sample from the covariance propagated along the
        simulation linearized at every predicted state (an extended Kalman filter's gain;
        for maneuvers that move far from their start, at several times the cost).
    """

    def __init__(
        self,
        estimate: Sequence[str | Term | Correction],
        outputs: Sequence[str],
        *,
        cost: CostKind = "ml",
        noise_std: Mapping[str, float] | None = None,
        initial_states: Sequence[str] = (),
        output_biases: Sequence[str] | bool = (),
        sensitivity: Literal["central", "forward"] = "central",
        solver: str = "nl2sol",
        noise_per_maneuver: bool = False,
        max_iterations: int = 50,
        xtol: float | None = None,
        ftol: float | None = None,
        gtol: float | None = None,
        ml_passes: int = 20,
        ml_rtol: float = 2e-3,
        colored_residuals: bool = True,
        callback: Callable[[OEIteration], None] | None = None,
        method: Literal["output-error", "filter-error"] = "output-error",
        process_noise: Sequence[str] | None = None,
        process_noise_start: Mapping[str, float] | None = None,
        gust_scale_length: float = 533.4,
        gust_model: str = "dryden",
        filter_passes: int = 8,
        filter_gain: str = "steady",
    ) -> None:
        if method not in ("output-error", "filter-error"):
            raise EstimationError(f"method must be 'output-error' or 'filter-error', got {method!r}")
        self.method = method
        self.process_noise = None if process_noise is None else tuple(process_noise)
        self.process_noise_start = dict(process_noise_start or {})
        self.gust_scale_length = float(gust_scale_length)
        self.gust_model = gust_model
        self.filter_passes = int(filter_passes)
        if filter_gain not in FILTER_GAINS:
            raise EstimationError(f"filter_gain must be one of {FILTER_GAINS}, got {filter_gain!r}")
        self.filter_gain = filter_gain
        if cost not in ("ml", "wls"):
            raise EstimationError(f"cost must be 'ml' or 'wls', got {cost!r}")
        if sensitivity not in _REL_STEP:
            raise EstimationError(f"sensitivity must be 'central' or 'forward', got {sensitivity!r}")
        if solver not in ("nl2sol", "auto", "gauss-newton", "trf", "lm", "dogbox"):
            raise EstimationError(f"solver must be 'nl2sol', 'gauss-newton', 'trf' or 'lm', got {solver!r}")
        outputs = tuple(outputs)
        if not outputs:
            raise EstimationError("outputs: give at least one measured output to fit")
        if len(set(outputs)) != len(outputs):
            raise EstimationError(f"outputs listed twice: {outputs}")
        self.estimate = tuple(estimate)
        self.outputs = outputs
        self.cost = cost
        self.noise_std = dict(noise_std or {})
        for o, s in self.noise_std.items():
            if o not in outputs:
                raise EstimationError(f"noise_std names {o!r}, which is not a fitted output{suggest(o, outputs)}")
            if not (s > 0 and math.isfinite(s)):
                raise EstimationError(f"noise_std[{o!r}] must be positive, got {s!r}")
        self.initial_states = tuple(initial_states)
        biases = outputs if output_biases is True else tuple(output_biases or ())
        for o in biases:
            if o not in outputs:
                raise EstimationError(f"output_biases names {o!r}, which is not a fitted output{suggest(o, outputs)}")
        self.output_biases = tuple(biases)
        self.sensitivity = sensitivity
        self.solver = solver
        self.noise_per_maneuver = bool(noise_per_maneuver)
        self.max_iterations = int(max_iterations)
        self.xtol, self.ftol, self.gtol = xtol, ftol, gtol
        self.ml_passes = int(ml_passes)
        self.ml_rtol = float(ml_rtol)
        self.colored_residuals = bool(colored_residuals)
        self.callback = callback

    def settings(self) -> dict[str, Any]:
        return {"estimate": [_as_increment(e).target for e in self.estimate], "outputs": list(self.outputs),
                "cost": self.cost, "noise_std": self.noise_std, "initial_states": list(self.initial_states),
                "output_biases": list(self.output_biases), "sensitivity": self.sensitivity, "solver": self.solver,
                "noise_per_maneuver": self.noise_per_maneuver, "max_iterations": self.max_iterations,
                "xtol": self.xtol, "ftol": self.ftol, "gtol": self.gtol, "ml_passes": self.ml_passes,
                "ml_rtol": self.ml_rtol,
                **({"method": self.method, "process_noise": None if self.process_noise is None else list(self.process_noise),
                    "process_noise_start": dict(self.process_noise_start), "gust_scale_length": self.gust_scale_length,
                    "gust_model": self.gust_model, "filter_passes": self.filter_passes,
                    "filter_gain": self.filter_gain} if self.method == "filter-error" else {})}

    # ---- entry points ------------------------------------------------------------------------
    def prepare_model(self, model: AeroModel) -> AeroModel:
        """*model* with this estimator's new increment terms added (build the problem from it)."""
        return prepare_model(model, self.estimate)

    def fit(self, model: AeroModel, maneuvers: Sequence[Any], aircraft: Any, **sim_options: Any) -> OutputErrorResult:
        """Fit all *maneuvers* jointly through aerofit's 6-DOF simulation.

        ``sim_options`` go to :class:`aerofit.estimate.output_error._sim.AerofitSimProblem` (e.g.
        ``hold_states``, ``measured_states``, ``engine_model``, ``substeps``).
        """
        from ._sim import AerofitSimProblem

        if self.method == "filter-error":
            from ..filter_error.nonlinear import fit_filter_error_6dof

            return fit_filter_error_6dof(self, model, maneuvers, aircraft, sim_options)
        model2 = self.prepare_model(model)
        problem = AerofitSimProblem(model2, maneuvers, aircraft, outputs=self.outputs, **sim_options)
        result = self.fit_problem(problem, model2)
        if problem.notes:  # what the set-up took from the records, said with the result
            from dataclasses import replace

            result = replace(result, message="; ".join([result.message, *problem.notes]))
        return result

    def fit_problem(self, problem: SimulationProblem, model: AeroModel | None = None, *,
                    start: np.ndarray | None = None) -> OutputErrorResult:
        """Fit on any :class:`~aerofit.estimate.output_error.problem.SimulationProblem`.

        *model* is the (prepared) aero model whose parameters ``problem.theta0`` holds; without
        it the estimate entries must be names in ``problem.parameter_names`` and no corrected
        model is returned.  *start*: the unknown vector to start from (a previous result's
        ``increment`` then ``nuisance``), instead of zero increments and offsets.
        """
        check_problem(problem, self.outputs)
        if model is not None:
            if tuple(model.parameter_names) != tuple(problem.parameter_names):
                raise EstimationError(
                    f"model {model.name!r} does not match the simulation problem's parameters "
                    f"({model.n_params} vs {len(problem.parameter_names)}); build the problem from "
                    "estimator.prepare_model(model)")
            unk = _resolve(model, self.estimate)
        else:
            unk = _resolve_names(problem, self.estimate)
        for s in self.initial_states:
            if s not in problem.initial_state_names:
                raise EstimationError(f"initial state {s!r} cannot be estimated by {type(problem).__name__}"
                                      f"{suggest(s, problem.initial_state_names)}; supported: {problem.initial_state_names}")
        return _Fit(self, problem, unk, model).run(start)

    def _fit_at(self, result: OutputErrorResult, model2: AeroModel, maneuvers: Sequence[Any], aircraft: Any,
                sim_options: Mapping[str, Any]) -> tuple[_Fit, np.ndarray]:
        """The fit machinery on *maneuvers* (prepared model *model2*) and *result*'s unknown vector."""
        from ._sim import AerofitSimProblem

        problem: SimulationProblem = AerofitSimProblem(model2, maneuvers, aircraft, outputs=self.outputs, **sim_options)
        est: OutputErrorEstimator = self
        if result.filter_error:  # the filter of the fit, its gains as estimated
            from ..filter_error.nonlinear import filter_problem_at

            problem, est = filter_problem_at(self, result, problem)
        f = _Fit(est, problem, _resolve(model2, est.estimate), model2)
        z = np.concatenate([np.asarray(result.increment, float), np.asarray(result.nuisance, float)])
        if z.size != f.nz or f.ny != len(result.output_names):
            raise EstimationError(f"result has {z.size} unknowns and {len(result.output_names)} outputs; this "
                                  f"estimator on these data has {f.nz} and {f.ny}")
        return f, z

    def simulated_outputs(self, result: OutputErrorResult, model: AeroModel, maneuvers: Sequence[Any], aircraft: Any,
                          **sim_options: Any) -> list[np.ndarray]:
        """The fitted outputs (n, n_y) per maneuver at *result*'s estimate (biases included), on
        *maneuvers* -- the fitted ones, or the same with other inputs (e.g. gust channels)."""
        f, z = self._fit_at(result, self.prepare_model(model), maneuvers, aircraft, sim_options)
        raw = f.raw_at(z, "simulate")
        if raw is None:
            raise EstimationError("the simulation diverged at the estimate: " + "; ".join(str(d) for d in f.divergences[-3:]))
        return f.with_bias(raw, z)

    def data_sensitivity(self, result: OutputErrorResult, model: AeroModel, maneuvers: Sequence[Any],
                         perturbed: Sequence[Sequence[Any]], aircraft: Any, *, with_residuals: bool = False,
                         **sim_options: Any) -> Any:
        """Linearized change of the estimates when the data change (errors-in-the-data propagation).

        *result* is this estimator's fit of *model* to *maneuvers*; each entry of *perturbed* is
        the same maneuvers with some channels changed (e.g. corrected by another calibration).
        At the estimate ẑ, with the Jacobian J and the weights of the fit (``weight_std``), one Gauss-Newton step
        on the changed data gives δz = −(JᵀJ)⁻¹ Jᵀ (r'(ẑ) − r(ẑ)): how far the optimum moves.
        The change in the residual includes the simulation's own dependence on the data (trim
        to the recorded initial condition, measured states, wind channels).  Cost: one batched
        sensitivity run and one simulation per entry, no new fit.

        Returns
        -------
        ndarray, shape (len(perturbed), n_unknowns)
            δz per entry: the aero increments, then the nuisance parameters (result's order).
            With *with_residuals*, also per entry and maneuver the change of the residual
            (measured − simulated) after the step, (n, n_y), NaN where a sample is missing:
            what of the data change the re-fitted model does not absorb.
        """
        model2 = self.prepare_model(model)
        noise = np.asarray(result.weight_std if np.size(result.weight_std) else result.noise_std, float)
        if not np.all(np.isfinite(result.increment)) or not np.all(np.isfinite(result.nuisance)) \
                or not np.all(np.isfinite(noise)):
            raise EstimationError("data_sensitivity needs a result with finite estimates and noise levels")

        def fit_of(mans: Sequence[Any]) -> _Fit:
            f, _ = self._fit_at(result, model2, mans, aircraft, sim_options)
            f.sqrt_w = 1.0 / np.broadcast_to(noise, (f.M, f.ny))
            return f

        z = np.concatenate([np.asarray(result.increment, float), np.asarray(result.nuisance, float)])

        def weighted_errors(f: _Fit, valid: list[np.ndarray]) -> list[np.ndarray]:
            raw = f.raw_at(z, "data")
            if raw is None:
                raise EstimationError("the simulation diverged at the estimate on changed data: "
                                      + "; ".join(str(d) for d in f.divergences[-3:]))
            es = f.errors(f.with_bias(raw, z))
            return [np.where(valid[m] & f.valid[m], es[m], 0.0) * f.sqrt_w[m] for m in range(f.M)]

        f0 = fit_of(maneuvers)
        S = f0.sensitivities(z, "data")
        J = np.concatenate([(-S[m] * f0.sqrt_w[m][None, :, None])[f0.valid[m]] for m in range(f0.M)])
        Hi = _inv_psd(J.T @ J)
        e0 = weighted_errors(f0, f0.valid)
        out = np.zeros((len(perturbed), f0.nz))
        post: list[list[np.ndarray]] = []
        for k, mans in enumerate(perturbed):
            fk = fit_of(mans)
            if [y.shape for y in fk.y] != [y.shape for y in f0.y]:
                raise EstimationError(f"perturbed data set {k} does not have the fitted maneuvers' samples")
            ek = weighted_errors(fk, f0.valid)
            d = np.concatenate([(ek[m] - e0[m])[f0.valid[m]] for m in range(f0.M)])
            out[k] = -Hi @ (J.T @ d)
            if with_residuals:
                post.append([np.where(f0.valid[m], (ek[m] - e0[m]) / f0.sqrt_w[m] - S[m] @ out[k], np.nan)
                             for m in range(f0.M)])
        return (out, post) if with_residuals else out


def _resolve_names(problem: SimulationProblem, estimate: Sequence[str | Term | Correction]) -> _AeroUnknowns:
    """Estimate entries as plain parameter names of the problem (no model available)."""
    names = tuple(problem.parameter_names)
    incs = [_as_increment(e) for e in estimate]
    if any(i.term is not None for i in incs):
        raise EstimationError("new increment terms need the aero model: pass model= to fit_problem")
    idx = []
    for i in incs:
        if i.target not in names:
            raise EstimationError(f"problem has no parameter {i.target!r}{suggest(i.target, names)}")
        idx.append(names.index(i.target))
    th = np.asarray(problem.theta0, float)
    ix = np.array(idx, dtype=np.int64)
    return _AeroUnknowns(tuple(i.target for i in incs), ix, th[ix], th[ix], tuple(i.target for i in incs),
                         np.array([i.bounds[0] for i in incs], float), np.array([i.bounds[1] for i in incs], float),
                         np.array([math.nan if i.step is None else i.step for i in incs], float), ())


class _Fit:
    """One output-error fit: the state shared by the residual and sensitivity callbacks.

    Unknown vector ``z``: the aero increments (``pa``), then per maneuver its initial-state
    offsets (``ns``) and output biases (``nb``).  Residual rows: per maneuver, per valid
    sample, per output (C order), scaled by √w = 1/σ of the output.
    """

    def __init__(self, est: OutputErrorEstimator, problem: SimulationProblem, unk: _AeroUnknowns,
                 model: AeroModel | None) -> None:
        self.est, self.problem, self.unk, self.model = est, problem, unk, model
        self.M = len(problem.maneuver_ids)
        self.out_idx = np.array([problem.output_names.index(o) for o in est.outputs], dtype=np.int64)
        self.ny = len(est.outputs)
        self.y = [np.asarray(problem.measured(m), float)[:, self.out_idx] for m in range(self.M)]
        self.valid = [np.isfinite(y) for y in self.y]
        for m, v in enumerate(self.valid):
            if not v.any():
                raise EstimationError(f"maneuver {problem.maneuver_ids[m]!r}: no finite samples in outputs {est.outputs}")
        self.n_valid = np.array([v.sum(axis=0) for v in self.valid])  # (M, n_y)
        self.n_res = int(self.n_valid.sum())
        self.wrap = np.array([o in ANGLE_OUTPUTS for o in est.outputs])
        self.theta0 = np.asarray(problem.theta0, float).copy()
        self.pa = len(unk.names)
        self.ns = len(est.initial_states)
        self.s_idx = np.array([problem.initial_state_names.index(s) for s in est.initial_states], dtype=np.int64)
        self.nb = len(est.output_biases)
        self.b_idx = np.array([est.outputs.index(o) for o in est.output_biases], dtype=np.int64)
        self.nper = self.ns + self.nb
        self.nz = self.pa + self.M * self.nper
        self.names = list(unk.names)
        for mid in problem.maneuver_ids:
            self.names += [f"x0.{s}@{mid}" for s in est.initial_states]
            self.names += [f"bias.{o}@{mid}" for o in est.output_biases]
        if self.n_res <= self.nz:
            raise EstimationError(f"{self.nz} unknowns but only {self.n_res} measured values")
        self.nfev = 0
        self.n_traj = 0
        self.divergences: list[DivergenceEvent] = []
        self.history: list[OEIteration] = []
        self.solver_history: list[tuple[int, tuple[Any, ...]]] = []
        self._cache: dict[bytes, list[np.ndarray] | None] = {}
        self._sens: tuple[bytes, list[np.ndarray]] | None = None  # the last point's sensitivities
        self._outer = 0
        self._iter = 0
        self.sqrt_w = np.ones((self.M, self.ny))
        sc = np.asarray(problem.initial_state_scale(), float) if self.ns else np.zeros(0)
        self.x0_scale = sc[self.s_idx] if self.ns else np.zeros(0)
        scale = np.array([[np.std(self.y[m][self.valid[m][:, j], j]) if self.valid[m][:, j].any() else 1.0
                           for j in range(self.ny)] for m in range(self.M)])
        # floor of the noise variance: rounding of a perfect fit must not make weights infinite
        self.var_floor = (1e-10 * np.maximum(scale, 1e-12)) ** 2

    # ---- unknown vector ----------------------------------------------------------------------
    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rest = z[self.pa:].reshape(self.M, self.nper)
        return z[:self.pa], rest[:, :self.ns], rest[:, self.ns:]

    def theta(self, z: np.ndarray) -> np.ndarray:
        th = self.theta0.copy()
        th[self.unk.index] = self.unk.base + z[:self.pa]
        return th

    def _x0_full(self, x0: np.ndarray) -> np.ndarray | None:
        """(k, n_s) estimated offsets -> (k, all initial states of the problem)."""
        n_all = len(self.problem.initial_state_names)
        if n_all == 0 or self.ns == 0:
            return None
        full = np.zeros((x0.shape[0], n_all))
        full[:, self.s_idx] = x0
        return full

    # ---- simulation --------------------------------------------------------------------------
    def _simulate(self, thetas: np.ndarray, which: np.ndarray, x0: np.ndarray) -> SimBatch:
        batch = self.problem.simulate(np.ascontiguousarray(thetas), np.ascontiguousarray(which, dtype=np.int64),
                                      self._x0_full(x0))
        self.n_traj += len(which)
        return batch

    def raw_at(self, z: np.ndarray, phase: str) -> list[np.ndarray] | None:
        """Simulated outputs (no biases) of every maneuver at *z*; None if any diverged."""
        key = z.tobytes()
        if key in self._cache:
            return self._cache[key]
        _, x0, _ = self.split(z)
        th = self.theta(z)
        batch = self._simulate(np.repeat(th[None, :], self.M, axis=0), np.arange(self.M), x0)
        self.nfev += 1
        out: list[np.ndarray] | None
        if np.any(batch.diverged):
            for m in np.flatnonzero(batch.diverged):
                self.divergences.append(DivergenceEvent(phase, self.problem.maneuver_ids[m],
                                                        batch.reasons[m] or "diverged", float(batch.fail_time[m])))
            out = None
        else:
            out = [np.array(batch.outputs[m, :self.y[m].shape[0]][:, self.out_idx], dtype=float) for m in range(self.M)]
        if len(self._cache) >= 6:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = out
        return out

    def with_bias(self, raw: list[np.ndarray], z: np.ndarray) -> list[np.ndarray]:
        if not self.nb:
            return raw
        _, _, bias = self.split(z)
        out = []
        for m, r in enumerate(raw):
            y = r.copy()
            y[:, self.b_idx] += bias[m]
            out.append(y)
        return out

    def _wrap(self, d: np.ndarray) -> np.ndarray:
        if self.wrap.any():
            d = d.copy()
            d[..., self.wrap] = (d[..., self.wrap] + math.pi) % (2 * math.pi) - math.pi
        return d

    def errors(self, yh: list[np.ndarray]) -> list[np.ndarray]:
        """Measured minus simulated, zero where a sample is missing."""
        return [np.where(self.valid[m], self._wrap(self.y[m] - yh[m]), 0.0) for m in range(self.M)]

    def residual(self, z: np.ndarray) -> np.ndarray:
        raw = self.raw_at(z, "iteration" if self.history else "start")
        if raw is None:
            return np.full(self.n_res, np.nan)
        es = self.errors(self.with_bias(raw, z))
        return np.concatenate([(e * self.sqrt_w[m])[self.valid[m]] for m, e in enumerate(es)])

    def sensitivities(self, z: np.ndarray, phase: str = "sensitivity") -> list[np.ndarray]:
        """dŷ/dz per maneuver, shape (n_m, n_y, nz): every perturbation in ONE batched simulation call."""
        key = z.tobytes()
        if self._sens is not None and self._sens[0] == key:
            return self._sens[1]
        raw = self.raw_at(z, phase)
        if raw is None:
            raise _Abort("diverged", "the simulation diverged where sensitivities were needed")
        delta, x0, _ = self.split(z)
        th = self.theta(z)
        central = self.est.sensitivity == "central"
        rel = _REL_STEP[self.est.sensitivity]
        ref = np.where(np.isfinite(self.unk.reference), np.abs(self.unk.reference), 0.0)
        h_a = rel * np.maximum(np.maximum(np.abs(self.unk.base + delta), ref), 1e-2)
        h_a = np.where(np.isfinite(self.unk.step), self.unk.step, h_a)
        h_s = rel * np.maximum(np.abs(x0), self.x0_scale[None, :]) if self.ns else np.zeros((self.M, 0))
        signs = (1.0, -1.0) if central else (1.0,)
        thetas: list[np.ndarray] = []
        which: list[int] = []
        x0s: list[np.ndarray] = []
        tags: list[tuple[int, int, float, float]] = []  # (column, maneuver, sign, step)
        for j in range(self.pa):
            for m in range(self.M):
                for sg in signs:
                    t = th.copy()
                    t[self.unk.index[j]] += sg * h_a[j]
                    thetas.append(t)
                    which.append(m)
                    x0s.append(x0[m])
                    tags.append((j, m, sg, float(h_a[j])))
        for m in range(self.M):
            for s in range(self.ns):
                for sg in signs:
                    xx = x0[m].copy()
                    xx[s] += sg * h_s[m, s]
                    thetas.append(th)
                    which.append(m)
                    x0s.append(xx)
                    tags.append((self.pa + m * self.nper + s, m, sg, float(h_s[m, s])))
        S = [np.zeros((self.y[m].shape[0], self.ny, self.nz)) for m in range(self.M)]
        if thetas:
            batch = self._simulate(np.array(thetas), np.array(which), np.array(x0s).reshape(len(x0s), self.ns))
            got: dict[tuple[int, int], dict[float, np.ndarray | None]] = {}
            steps: dict[tuple[int, int], float] = {}
            for k, (col, m, sg, h) in enumerate(tags):
                if batch.diverged[k]:
                    self.divergences.append(DivergenceEvent(phase, self.problem.maneuver_ids[m],
                                                            batch.reasons[k] or "diverged", float(batch.fail_time[k]),
                                                            self.names[col]))
                    val = None
                else:
                    val = np.asarray(batch.outputs[k, :self.y[m].shape[0]][:, self.out_idx], dtype=float)
                got.setdefault((col, m), {})[sg] = val
                steps[(col, m)] = h
            for (col, m), side in got.items():
                h = steps[(col, m)]
                yp, ym = side.get(1.0), side.get(-1.0)
                if yp is not None and ym is not None:
                    d = self._wrap(yp - ym) / (2 * h)
                elif yp is not None:
                    d = self._wrap(yp - raw[m]) / h
                elif ym is not None:
                    d = self._wrap(raw[m] - ym) / h
                else:
                    raise _Abort("sensitivity_diverged",
                                 f"the sensitivity runs of {self.names[col]!r} diverged for maneuver "
                                 f"{self.problem.maneuver_ids[m]!r} (on both sides of the step)")
                S[m][:, :, col] = d
        for m in range(self.M):
            for b, o in enumerate(self.b_idx):
                S[m][:, o, self.pa + m * self.nper + self.ns + b] = 1.0
        self._sens = (key, S)
        return S

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, float)
        S = self.sensitivities(z)
        J = np.concatenate([(-S[m] * self.sqrt_w[m][None, :, None])[self.valid[m]] for m in range(self.M)])
        r = self.residual(z)
        rec = OEIteration(self._outer, self._iter, 0.5 * float(r @ r), _ro(z), _ro(self.noise_std_now()), self.nfev)
        self.history.append(rec)
        self._iter += 1
        if self.est.callback is not None:
            self.est.callback(rec)
        return J

    # ---- noise covariance --------------------------------------------------------------------
    def noise_var(self, yh: list[np.ndarray]) -> np.ndarray:
        """Residual mean square per output, shape (M, n_y) (equal rows when shared)."""
        ss = np.array([np.sum(e ** 2, axis=0) for e in self.errors(yh)])  # (M, n_y)
        if self.est.noise_per_maneuver:
            var = ss / np.maximum(self.n_valid, 1)
        else:
            var = np.broadcast_to(ss.sum(axis=0) / np.maximum(self.n_valid.sum(axis=0), 1), (self.M, self.ny)).copy()
        return np.maximum(var, self.var_floor)

    def noise_std_now(self) -> np.ndarray:
        s = 1.0 / self.sqrt_w
        return s if self.est.noise_per_maneuver else s[0]

    def ml_cost(self, yh: list[np.ndarray], var: np.ndarray) -> float:
        """½ Σ vᵀR⁻¹v + ½ Σ N ln R (negative log-likelihood without its constant)."""
        c = 0.0
        for m, e in enumerate(self.errors(yh)):
            c += 0.5 * float(np.sum(e ** 2 / var[m])) + 0.5 * float(np.sum(self.n_valid[m] * np.log(var[m])))
        return c

    def wls_cost(self, yh: list[np.ndarray]) -> float:
        return 0.5 * float(sum(np.sum((e * self.sqrt_w[m]) ** 2) for m, e in enumerate(self.errors(yh))))

    # ---- run ---------------------------------------------------------------------------------
    def run(self, start_z: np.ndarray | None = None) -> OutputErrorResult:
        t_start = time.perf_counter()
        est = self.est
        lower = np.full(self.nz, -np.inf)
        upper = np.full(self.nz, np.inf)
        lower[:self.pa] = self.unk.lower - self.unk.base
        upper[:self.pa] = self.unk.upper - self.unk.base
        z = np.zeros(self.nz)
        if start_z is not None:
            start_z = np.asarray(start_z, float)
            if start_z.shape != (self.nz,) or not np.all(np.isfinite(start_z)):
                raise EstimationError(f"start: expected {self.nz} finite unknowns ({self.pa} aero, then nuisance), "
                                      f"got shape {start_z.shape}")
            z = np.clip(start_z, lower, upper)
        raw0 = self.raw_at(z, "start")
        if raw0 is None:
            return self._result(z, None, None, False, "diverged_at_start",
                                "the simulation diverged at the start values: "
                                + "; ".join(str(d) for d in self.divergences), 0, est.solver, t_start)
        start = self.with_bias(raw0, z)
        var = self.noise_var(start)
        for j, o in enumerate(est.outputs):
            if o in est.noise_std:
                var[:, j] = est.noise_std[o] ** 2
        var_used = var.copy()
        self.sqrt_w = 1.0 / np.sqrt(var)
        cost_start = self.ml_cost(start, var) if est.cost == "ml" else self.wls_cost(start)
        if est.solver == "gauss-newton":
            return self.run_gauss_newton(z, lower, upper, start, var, cost_start, t_start)
        status, message, success, solver_name = "", "", False, est.solver
        nit = 0
        passes = est.ml_passes if est.cost == "ml" else 1
        for outer in range(passes):
            self._outer, self._iter = outer, 0
            try:
                out = _solve(self.residual, self.jacobian, z, lower, upper, est.solver, est.max_iterations,
                             est.xtol, est.ftol, est.gtol)
            except _Abort as exc:
                return self._result(self._best_point(z), start, var_used, False, exc.status, exc.message, nit,
                                    solver_name, t_start, cost_start)
            except (ValueError, EstimationError) as exc:
                return self._result(self._best_point(z), start, var_used, False, "solver_failed",
                                    f"the solver stopped: {exc}", nit, solver_name, t_start, cost_start)
            solver_name = out.solver
            self.solver_history.append((outer, out.history))
            nit += out.nit
            dz = float(np.max(np.abs(out.x - z) / np.maximum(np.abs(out.x) + np.abs(z), 1e-300))) if self.nz else 0.0
            z = out.x
            success, status, message = out.success, str(out.status), out.message
            if not success or est.cost == "wls":
                break
            raw = self.raw_at(z, "iteration")
            assert raw is not None  # the solver only returns points it could evaluate
            new_var = self.noise_var(self.with_bias(raw, z))
            change = float(np.max(np.abs(new_var - var_used) / var_used))
            var_used = new_var
            self.sqrt_w = 1.0 / np.sqrt(new_var)
            log.info("ML pass %d: %s; max relative change of R %.3g", outer, message, change)
            if np.all(new_var <= self.var_floor * (1 + 1e-9)):
                message = f"{message}; the residuals vanish (noise-free data): R at its floor after {outer + 1} pass(es)"
                break
            if change < est.ml_rtol or dz < 1e-12:
                message = f"{message}; noise covariance converged after {outer + 1} pass(es) (max ΔR/R {change:.2g})"
                break
        else:
            if est.cost == "ml":
                success, status = False, "ml_not_converged"
                message = f"the noise covariance still changed after {passes} ML passes ({message})"
        return self._result(z, start, var_used, success, status, message, nit, solver_name, t_start, cost_start)

    def run_gauss_newton(self, z: np.ndarray, lower: np.ndarray, upper: np.ndarray, start: list[np.ndarray],
                         var0: np.ndarray, cost_start: float, t_start: float) -> OutputErrorResult:
        """The modified Newton-Raphson (Gauss-Newton) method of the output-error literature.

        At every iterate: R = the residuals' mean square per output (ML; outputs with a given
        ``noise_std`` keep it, and WLS keeps its fixed weights), the information matrix
        M = Σ Sᵀ R⁻¹ S and gradient g = Σ Sᵀ R⁻¹ v from one batched sensitivity run, the step
        M⁻¹ g, halved (up to 10 times) until the ML cost ½ Σ vᵀR⁻¹v + ½ N ln|R| with R
        re-estimated at the trial point decreases; bounds are applied by clipping the trial
        point.  Converged when the accepted step is below ``xtol`` (default 1e-3) standard
        errors in every unknown, the standard errors taken from M⁻¹.  Why R at every iterate:
        the relaxation of :meth:`run` re-solves the whole least-squares problem per R, and
        where model error dominates a channel R converges linearly over many passes; updating
        R inside the iteration is the book's method and needs the iterations Gauss-Newton
        needs (Jategaonkar, *Flight Vehicle System Identification*, §4.5, §4.7).
        """
        est = self.est
        ml = est.cost == "ml"
        given = np.array([o in est.noise_std for o in est.outputs])
        xtol = 1e-3 if est.xtol is None else float(est.xtol)

        def var_at(yh: list[np.ndarray]) -> np.ndarray:
            if not ml:
                return var0
            v = self.noise_var(yh)
            v[:, given] = var0[:, given]
            return v

        def cost_of(yh: list[np.ndarray], v: np.ndarray) -> float:
            return self.ml_cost(yh, v) if ml else 0.5 * float(
                sum(np.sum(e ** 2 / v[m]) for m, e in enumerate(self.errors(yh))))

        yh = start
        v = var_at(yh)
        cost = cost_of(yh, v)
        success, status, message = False, "max_iterations", ""
        nit = 0
        for it in range(est.max_iterations):
            self._outer, self._iter = 0, it
            self.sqrt_w = 1.0 / np.sqrt(v)
            try:
                S = self.sensitivities(z)
            except _Abort as exc:
                return self._result(z, start, v, False, exc.status, exc.message, nit, "gauss-newton", t_start,
                                    cost_start)
            H = np.zeros((self.nz, self.nz))
            g = np.zeros(self.nz)
            for m, e in enumerate(self.errors(yh)):
                Sm = S[m] * self.valid[m][:, :, None]
                A = Sm * (1.0 / v[m])[None, :, None]
                H += np.einsum("noi,noj->ij", Sm, A)
                g += np.einsum("noi,no->i", A, e)
            rec = OEIteration(0, it, cost, _ro(z), _ro(self.noise_std_now()), self.nfev)
            self.history.append(rec)
            if est.callback is not None:
                est.callback(rec)
            d = np.sqrt(np.clip(np.diag(H), 1e-300, None))
            Hs = H / np.outer(d, d)
            step = np.linalg.lstsq(Hs, g / d, rcond=1e-12)[0] / d
            sig = np.sqrt(np.clip(np.diag(np.linalg.pinv(Hs, hermitian=True)), 1e-300, None)) / d
            full = float(np.max(np.abs(step) / sig)) if self.nz else 0.0
            if full < xtol:
                # converged here: the point's sensitivities are the covariance's (no re-run)
                success, status = True, "converged"
                message = (f"converged after {nit} Gauss-Newton iteration(s): the next step is {full:.2g} σ "
                           f"(xtol {xtol:g})" + ("; R re-estimated at every iterate" if ml else ""))
                break
            lam, accepted = 1.0, False
            for _ in range(11):
                zt = np.clip(z + lam * step, lower, upper)
                raw = self.raw_at(zt, "iteration")
                if raw is not None:
                    yt = self.with_bias(raw, zt)
                    vt = var_at(yt)
                    ct = cost_of(yt, vt)
                    if ct <= cost:
                        accepted = True
                        break
                lam *= 0.5
            if not accepted:
                status = "line_search_failed"
                message = f"no cost decrease along the Gauss-Newton step ({full:.2g} σ) after 10 halvings"
                break
            z, yh, v, cost = zt, yt, vt, ct
            nit += 1
            if np.all(v <= self.var_floor * (1 + 1e-9)):
                success, status = True, "converged"
                message = f"the residuals vanish (noise-free data) after {nit} iteration(s)"
                break
        else:
            message = f"not converged after {est.max_iterations} Gauss-Newton iterations"
        self.sqrt_w = 1.0 / np.sqrt(v)
        return self._result(z, start, v, success, status, message, nit, "gauss-newton", t_start, cost_start)

    def _best_point(self, z: np.ndarray) -> np.ndarray:
        return np.array(self.history[-1].x) if self.history else z

    # ---- covariance and result ----------------------------------------------------------------
    def _result(self, z: np.ndarray, start: list[np.ndarray] | None, var_used: np.ndarray | None, success: bool,
                status: str, message: str, nit: int, solver: str, t_start: float,
                cost_start: float = math.nan) -> OutputErrorResult:
        from ..statistics import theil

        est = self.est
        nz = self.nz
        cov = np.full((nz, nz), np.nan)
        cov_c = np.full((nz, nz), np.nan)
        raw = self.raw_at(z, "final") if start is not None else None
        yh = self.with_bias(raw, z) if raw is not None else None
        var = self.noise_var(yh) if yh is not None else np.full((self.M, self.ny), np.nan)
        cost = math.nan
        if yh is not None:
            try:
                S = self.sensitivities(z, "final")
                w_var = var_used if (est.cost == "wls" and var_used is not None) else var
                cov, cov_c = self._covariance(S, self.errors(yh), var, w_var)
            except _Abort as exc:
                message = f"{message}; no covariance: {exc.message}"
            cost = self.ml_cost(yh, var) if est.cost == "ml" else self.wls_cost(yh)
        std = np.sqrt(np.clip(np.diag(cov), 0, None))
        std_c = np.sqrt(np.clip(np.diag(cov_c), 0, None))
        fits = []
        all_y: dict[str, list[np.ndarray]] = {o: [] for o in est.outputs}
        all_h: dict[str, list[np.ndarray]] = {o: [] for o in est.outputs}
        for m, mid in enumerate(self.problem.maneuver_ids):
            n = self.y[m].shape[0]
            sim = yh[m] if yh is not None else np.full((n, self.ny), np.nan)
            st = start[m] if start is not None else np.full((n, self.ny), np.nan)
            stats = {}
            for j, o in enumerate(est.outputs):
                v = self.valid[m][:, j] & np.isfinite(sim[:, j])
                if v.any():
                    stats[o] = theil(self.y[m][v, j], sim[v, j])
                    all_y[o].append(self.y[m][v, j])
                    all_h[o].append(sim[v, j])
            fits.append(ManeuverFit(mid, np.asarray(self.problem.time(m), float), tuple(est.outputs), self.y[m], sim,
                                    st, float(self.problem.mach(m)), stats))
        group = {o: theil(np.concatenate(all_y[o]), np.concatenate(all_h[o])) for o in est.outputs if all_y[o]}
        noise = np.sqrt(var) if est.noise_per_maneuver else np.sqrt(var[0])
        weight_std = np.empty(0)
        if var_used is not None:
            weight_std = np.sqrt(var_used) if est.noise_per_maneuver else np.sqrt(var_used[0])
        corrected = None
        if self.model is not None:
            corrected = self.model.with_theta(self.theta(z), name=f"{self.model.name}+oe")
        if not success:
            warnings.warn(f"output error did not converge [{status}]: {message}", RuntimeWarning, stacklevel=4)
        delta = z[:self.pa].copy()
        return OutputErrorResult(
            parameter_names=self.unk.names, base=self.unk.base, increment=delta, std=std[:self.pa],
            std_colored=std_c[:self.pa], cov=cov, cov_colored=cov_c, reference=self.unk.reference,
            reference_names=self.unk.reference_names, nuisance_names=tuple(self.names[self.pa:]),
            nuisance=z[self.pa:].copy(), nuisance_std=std[self.pa:], output_names=tuple(est.outputs), noise_std=noise,
            maneuvers=tuple(fits), fit=group, cost=cost, cost_start=cost_start, cost_kind=est.cost, success=success,
            status=status, message=message, iterations=nit, nfev=self.nfev, n_trajectories=self.n_traj,
            history=tuple(self.history), divergences=tuple(self.divergences), model=corrected, solver=solver,
            elapsed=time.perf_counter() - t_start, settings=est.settings(), solver_history=tuple(self.solver_history),
            weight_std=weight_std,
        )

    def _covariance(self, S: list[np.ndarray], es: list[np.ndarray], var: np.ndarray,
                    var_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cramér–Rao (sandwich when the weights are not R̂⁻¹) and colored-residual covariances.

        H = Σ Sᵀ W S, W = diag(1/var_w); white: H⁻¹ (Σ Sᵀ W R̂ W S) H⁻¹ (= H⁻¹ = M⁻¹ when
        W = R̂⁻¹); colored: H⁻¹ [Σ_i Σ_j S(i)ᵀ W R_vv(i-j) W S(j)] H⁻¹ with the biased sample
        auto- and cross-correlations R_vv(k) = (1/N) Σ_t v(t) v(t+k)ᵀ of each maneuver's residuals.
        """
        nz = self.nz
        H = np.zeros((nz, nz))
        G = np.zeros((nz, nz))
        C = np.zeros((nz, nz))
        for m in range(self.M):
            Sm = S[m] * self.valid[m][:, :, None]
            A = Sm * (1.0 / var_w[m])[None, :, None]  # W S
            H += np.einsum("noi,noj->ij", Sm, A)
            G += np.einsum("noi,o,noj->ij", A, var[m], A)
            if self.est.colored_residuals:
                C += colored_information(A, es[m])
        Hi = _inv_psd(H)
        cov = Hi @ G @ Hi
        cov_c = Hi @ C @ Hi if self.est.colored_residuals else cov
        return 0.5 * (cov + cov.T), 0.5 * (cov_c + cov_c.T)


def colored_information(A: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Σ_i Σ_j A(i)ᵀ R_vv(j-i) A(j) with the biased sample correlations of the residuals *e*.

    *A* (n, n_y, n_z) are the weighted sensitivities W S of one maneuver, *e* (n, n_y) its
    residuals (zero where missing), R_vv(k) = (1/n) Σ_t e(t) e(t+k)ᵀ.  Computed in the
    frequency domain, exactly: zero-padded to L ≥ 2n - 1 samples, the DFT of the biased
    correlation sequence is the periodogram Ê Êᴴ / n, and the double sum is
    (1/(nL)) Σ_f b(f) b(f)ᴴ with b(f) = Σ_o Â_o(f) conj(Ê_o(f)).  O(n log n · n_y n_z) instead
    of the n² of a Toeplitz product per output pair.
    """
    from scipy.fft import next_fast_len, rfft

    n = e.shape[0]
    L = next_fast_len(2 * n - 1, real=True)
    Af = rfft(A, n=L, axis=0)  # (F, n_y, n_z)
    Ef = rfft(e, n=L, axis=0)  # (F, n_y)
    b = np.einsum("foi,fo->fi", Af, np.conj(Ef))  # (F, n_z)
    w = np.full(b.shape[0], 2.0)  # rfft: every interior frequency stands for itself and its mirror
    w[0] = 1.0
    if L % 2 == 0:
        w[-1] = 1.0
    C = np.einsum("f,fi,fj->ij", w, b, np.conj(b)).real / (n * L)
    return 0.5 * (C + C.T)


def _inv_psd(H: np.ndarray) -> np.ndarray:
    """Inverse of an information matrix; pseudo-inverse (with a warning) when singular."""
    d = np.sqrt(np.clip(np.diag(H), 1e-300, None))
    Hs = H / np.outer(d, d)
    cond = np.linalg.cond(Hs)
    if not np.isfinite(cond) or cond > 1e12:
        warnings.warn(f"information matrix is near singular (cond {cond:.2g}): some parameters are not identifiable "
                      "from these maneuvers; their standard errors are unreliable", RuntimeWarning, stacklevel=4)
        return np.linalg.pinv(Hs, hermitian=True) / np.outer(d, d)
    return np.linalg.inv(Hs) / np.outer(d, d)


# =============================================================================================
# Convenience functions (the API the campaign pipeline calls)
# =============================================================================================
def fit_output_error(
    model: AeroModel,
    maneuvers: Sequence[Any],
    aircraft: Any,
    estimate: Sequence[str | Term | Correction],
    outputs: Sequence[str],
    sim_options: Mapping[str, Any] | None = None,
    **settings: Any,
) -> OutputErrorResult:
    """Fit *maneuvers* jointly; ``settings`` as :class:`OutputErrorEstimator`.

    Examples
    --------
    The paper's directional corrections (Eq. 15) on one pedal doublet::

        res = fit_output_error(ee_model, [maneuver], aircraft,
                               estimate=["Cn_beta", "Cn_rs", "Cn_dr"],
                               outputs=["beta", "p", "r", "phi", "ay"])
        res.parameter("Cn_beta")["increment"], res.std
    """
    est = OutputErrorEstimator(estimate, outputs, **settings)
    return est.fit(model, maneuvers, aircraft, **dict(sim_options or {}))


def fit_output_error_each(
    model: AeroModel,
    maneuvers: Sequence[Any],
    aircraft: Any,
    estimate: Sequence[str | Term | Correction],
    outputs: Sequence[str],
    sim_options: Mapping[str, Any] | None = None,
    engine: Any = None,
    **settings: Any,
) -> list[Any]:
    """Fit each maneuver on its own (the paper's per-maneuver corrections).

    Returns one :class:`OutputErrorResult` per maneuver, in order; a maneuver whose setup failed
    comes back as :class:`aerofit.parallel.TaskFailure`.  *engine* (an
    :class:`aerofit.parallel.Engine`) runs them on Dask; default in process.
    """
    from ...parallel import Engine

    est = OutputErrorEstimator(estimate, outputs, **settings)
    opts = dict(sim_options or {})

    def one(man: Any) -> OutputErrorResult:
        return est.fit(model, [man], aircraft, **opts)

    eng = engine or Engine()
    keys = [getattr(m, "id", str(i)) for i, m in enumerate(maneuvers)]
    return eng.map(one, list(maneuvers), keys=keys)


# =============================================================================================
# Per-Mach averaging (paper Fig. 3)
# =============================================================================================

def _nan_to_none(a: np.ndarray) -> list[float | None]:
    """JSON-friendly list: NaN as null."""
    return [float(v) if np.isfinite(v) else None for v in a]


@dataclass(frozen=True)
class MachAverage:
    """Per-maneuver corrections averaged at each Mach point, weighted by 1/σ².

    ``increment[i, k]`` is the weighted mean correction of parameter k at Mach point i,
    ``std[i, k]`` its standard error (Σ 1/σ²)^(-1/2), ``scatter[i, k]`` the sample standard
    deviation of the individual corrections, ``count[i, k]`` how many maneuvers contributed.

    ``birge[i, k]`` is the Birge ratio √(χ²/(n−1)), χ² = Σ (c_j − c̄)²/σ_j², of the n individual
    corrections about their mean: about 1 when they scatter as their standard errors say, larger
    when something the standard errors leave out (model-structure error, a calibration error
    that differs between maneuvers) moves them.  ``std_scaled`` is ``std`` times max(1, birge),
    the usual correction for mutually inconsistent measurements (Birge 1932; the Particle Data
    Group's scale factor); with one maneuver it is ``std``.  Neither can show an error every
    maneuver at the point shares.
    """

    mach: np.ndarray  # (n_points,)
    parameter_names: tuple[str, ...]
    increment: np.ndarray  # (n_points, p)
    std: np.ndarray
    scatter: np.ndarray
    count: np.ndarray
    reference: np.ndarray  # (n_points, p) equation-error value at each point
    maneuvers: tuple[tuple[str, ...], ...]  # per point
    excluded: tuple[str, ...]  # results left out (not converged / parameter missing), with reason
    terms: Mapping[str, Term] = field(default_factory=dict)  # the estimated terms (new increment terms)
    birge: np.ndarray = field(default_factory=lambda: np.empty(0))  # (n_points, p) Birge ratio; NaN: one maneuver
    # (n_points, p) σ of the same weighted mean with each maneuver's calibration uncertainty (correlated
    # between maneuvers of one calibration block) and turbulence included; NaN where no member carries them
    std_total: np.ndarray = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        for f in ("birge", "std_total"):
            if np.shape(getattr(self, f)) != np.shape(self.increment):
                object.__setattr__(self, f, np.full(np.shape(self.increment), np.nan))
        for f in ("mach", "increment", "std", "scatter", "reference", "birge", "std_total"):
            object.__setattr__(self, f, _ro(getattr(self, f)))
        object.__setattr__(self, "count", _ro(self.count, int))

    @property
    def std_scaled(self) -> np.ndarray:
        """``std`` times max(1, Birge ratio): the standard error the scatter between maneuvers supports."""
        return _ro(self.std * np.where(np.isfinite(self.birge), np.maximum(self.birge, 1.0), 1.0))

    @property
    def ratio(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return _ro(self.increment / self.reference)

    @property
    def ratio_std(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return _ro(self.std / np.abs(self.reference))

    def to_dict(self) -> dict[str, Any]:
        std_scaled = self.std_scaled
        return {
            "mach": self.mach.tolist(),
            "parameters": {
                n: {"increment": self.increment[:, k].tolist(), "std": self.std[:, k].tolist(),
                    "scatter": self.scatter[:, k].tolist(), "count": self.count[:, k].tolist(),
                    "reference": self.reference[:, k].tolist(), "ratio": self.ratio[:, k].tolist(),
                    "ratio_std": self.ratio_std[:, k].tolist(), "birge": _nan_to_none(self.birge[:, k]),
                    "std_scaled": std_scaled[:, k].tolist(), "std_total": _nan_to_none(self.std_total[:, k])}
                for k, n in enumerate(self.parameter_names)},
            "maneuvers": [list(m) for m in self.maneuvers],
            "excluded": list(self.excluded),
        }

    def to_pandas(self) -> Any:
        import pandas as pd

        rows = []
        std_scaled = self.std_scaled
        for i, mach in enumerate(self.mach):
            for k, n in enumerate(self.parameter_names):
                rows.append({"mach": mach, "parameter": n, "increment": self.increment[i, k], "std": self.std[i, k],
                             "scatter": self.scatter[i, k], "count": self.count[i, k],
                             "reference": self.reference[i, k], "ratio": self.ratio[i, k],
                             "ratio_std": self.ratio_std[i, k], "birge": self.birge[i, k],
                             "std_scaled": std_scaled[i, k]})
        return pd.DataFrame(rows)

    def plot(self, parameters: Sequence[str] | None = None, sigma: float = 1.0) -> Any:
        """Paper Fig. 3: correction / equation-error value vs Mach, ±sigma·σ error bars."""
        from matplotlib.figure import Figure

        names = list(parameters or self.parameter_names)
        fig = Figure(figsize=(6.4, 4.2), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        markers = "osD^v<>p*h"
        for k, n in enumerate(names):
            j = self.parameter_names.index(n)
            ok = self.count[:, j] > 0
            ax.errorbar(self.mach[ok], self.ratio[ok, j], yerr=sigma * self.ratio_std[ok, j], marker=markers[k % 10],
                        capsize=3, lw=1.2, label=f"Δ{n} / {n}")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("Mach")
        ax.set_ylabel("output-error correction / equation-error value")
        ax.set_title("Output-error corrections vs Mach")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        return fig

    def corrected_model(self, model: AeroModel, degree: int = 1, name: str | None = None) -> AeroModel:
        """*model* with the averaged corrections applied: a new model version.

        * A spline-node parameter ``P[mach=m]`` gets the mean correction of the Mach point nearest
          its knot added to its value.
        * A new increment term (value 0 in *model*, or absent from it: the term estimated, as
          recorded in :attr:`terms`) becomes a term nodal in Mach at the averaged points whose
          values are the mean corrections.
        * A scalar parameter ``P`` of an existing term keeps its value and gets a term ``dP``
          with the same regressor and configuration scope, nodal in Mach at the averaged points:
          the Mach trend the equation-error structure missed (paper Fig. 3).
        """
        terms: list[Term] = []
        theta = model.theta.copy()
        pindex = {n: i for i, n in enumerate(model.parameter_names)}
        have = {t.name for t in model.terms}
        for k, n in enumerate(self.parameter_names):
            ok = self.count[:, k] > 0
            if not ok.any():
                continue
            base_name = n.split("[", 1)[0]
            if n in pindex and "[" in n:
                knot = _knot_of(n, "mach")
                if knot is None:
                    continue
                i = int(np.argmin(np.abs(self.mach[ok] - knot)))
                theta[pindex[n]] += self.increment[ok][i, k]
                continue
            term = model.term(base_name) if base_name in have else self.terms.get(base_name)
            if term is None or term.dims:
                continue
            pure_increment = base_name not in have or not np.any(np.asarray(term.value, float))
            mk, vals = self.mach[ok], self.increment[ok, k]
            spline = {"mach": {"knots": [float(x) for x in mk], "degree": degree}} if mk.size > 1 else None
            value: Any = [float(v) for v in vals] if mk.size > 1 else float(vals[0])
            when = {kk: (list(v) if len(v) > 1 else v[0]) for kk, v in term.when}
            info = {"source": "output_error", "averaged_at_mach": [float(x) for x in mk]}
            new_name = term.name if pure_increment else f"d{term.name}"
            terms.append(make_term(new_name, term.coefficient, term.regressor, spline=spline, value=value,
                                   when=when or None, info=info))
        out = model.with_theta(theta)
        return out.with_terms(terms, name=name or f"{model.name}+oe") if terms else out.with_theta(out.theta, name=name)


def _knot_of(param: str, variable: str) -> float | None:
    inside = param.split("[", 1)[1].rstrip("]") if "[" in param else ""
    for part in inside.split(","):
        if "=" in part:
            k, v = part.split("=", 1)
            if k.strip() == variable:
                try:
                    return float(v)
                except ValueError:
                    return None
    return None


def average_by_mach(results: Sequence[Any], parameters: Sequence[str] | None = None, tolerance: float = 0.025,
                    use_colored: bool = True, require_success: bool = True) -> MachAverage:
    """Average per-maneuver corrections at each Mach point, weights 1/σ² (paper Fig. 3).

    Parameters
    ----------
    results : sequence of OutputErrorResult
        Typically one per maneuver (:func:`fit_output_error_each`); other items
        (``TaskFailure``) and, with *require_success*, non-converged fits are left out and
        listed in ``excluded``.
    parameters : names to average (default: those of the first result).
    tolerance : float
        Maneuvers whose Mach numbers lie within this of a point's first member form one point.
    use_colored : bool
        Weight by the colored-residual standard errors (else the Cramér–Rao ones).

    ``std_total`` is the standard error of the same weighted mean when the results carry their
    calibration's uncertainty (:func:`aerofit.estimate.uncertainty.oe_calibration.propagate_calibration`)
    or the turbulence's (:func:`aerofit.estimate.uncertainty.oe_turbulence.propagate_turbulence`):
    var = wᵀ C w / (Σw)², C = diag(σ² + σ_turb²) + G_i C_cal G_jᵀ, the calibration part shared by
    two maneuvers of one block through the parameters they have in common (a block's sensor
    errors move all of its maneuvers' corrections together: averaging them does not reduce it),
    the turbulence part independent between maneuvers.
    """
    usable: list[OutputErrorResult] = []
    excluded: list[str] = []
    for r in results:
        if not isinstance(r, OutputErrorResult):
            excluded.append(f"{r}")
        elif require_success and not r.success:
            excluded.append(f"{','.join(r.maneuver_ids)}: not converged [{r.status}]")
        else:
            usable.append(r)
    if not usable:
        raise EstimationError(f"no usable output-error results to average ({len(excluded)} excluded: {excluded[:3]})")
    names = tuple(parameters or usable[0].parameter_names)
    usable.sort(key=lambda r: r.mach)
    groups: list[list[OutputErrorResult]] = []
    for r in usable:
        if groups and abs(r.mach - groups[-1][0].mach) <= tolerance:
            groups[-1].append(r)
        else:
            groups.append([r])
    P, p = len(groups), len(names)
    inc = np.full((P, p), np.nan)
    std = np.full((P, p), np.nan)
    scat = np.full((P, p), np.nan)
    birge = np.full((P, p), np.nan)
    std_tot = np.full((P, p), np.nan)
    cnt = np.zeros((P, p), dtype=int)
    ref = np.full((P, p), np.nan)
    machs = np.zeros(P)
    members = []
    for i, g in enumerate(groups):
        machs[i] = float(np.mean([r.mach for r in g]))
        members.append(tuple(mid for r in g for mid in r.maneuver_ids))
        for k, n in enumerate(names):
            vals, sig, refs = [], [], []
            cals: list[_CalRow | None] = []
            turb: list[float] = []  # σ from turbulence: a different realization in every maneuver
            for r in g:
                if n not in r.parameter_names:
                    excluded.append(f"{','.join(r.maneuver_ids)}: no parameter {n!r}")
                    continue
                j = r.parameter_names.index(n)
                s = float(r.std_colored[j] if use_colored and np.isfinite(r.std_colored[j]) else r.std[j])
                if not (s > 0 and np.isfinite(s)):
                    excluded.append(f"{','.join(r.maneuver_ids)}: no standard error for {n!r}")
                    continue
                vals.append(float(r.increment[j]))
                sig.append(s)
                refs.append(float(r.reference[j]))
                cals.append(_calibration_row(r, j))
                turb.append(float(r.std_turbulence[j]) if r.turbulence else math.nan)
            if not vals:
                continue
            w = 1.0 / np.square(sig)
            inc[i, k] = float(np.sum(w * np.array(vals)) / np.sum(w))
            std[i, k] = float(1.0 / math.sqrt(np.sum(w)))
            if any(c is not None for c in cals) or np.isfinite(turb).any():
                std_tot[i, k] = _total_std(w, np.square(sig) + np.nan_to_num(np.square(turb)), cals)
            scat[i, k] = float(np.std(vals, ddof=1)) if len(vals) > 1 else math.nan
            if len(vals) > 1:
                birge[i, k] = math.sqrt(float(np.sum(w * np.square(np.array(vals) - inc[i, k]))) / (len(vals) - 1))
            cnt[i, k] = len(vals)
            ref[i, k] = float(np.mean(refs))
    terms: dict[str, Term] = {}
    for r in usable:
        if r.model is not None:
            for t in r.model.terms:
                if t.name in {n.split("[", 1)[0] for n in names}:
                    terms.setdefault(t.name, t)
    return MachAverage(machs, names, inc, std, scat, cnt, ref, tuple(members), tuple(excluded), terms, birge, std_tot)


_CalRow = tuple[str, list[str], np.ndarray, np.ndarray]  # block, parameter names, ∂increment_j/∂name, covariance


def _calibration_row(r: OutputErrorResult, j: int) -> _CalRow | None:
    """A result's propagated calibration, for its aero parameter *j*."""
    if not r.calibration:
        return None
    return (str(r.calibration.get("block", "")), [str(n) for n in r.calibration["names"]],
            np.asarray(r.calibration["sensitivity"], float)[j], np.asarray(r.calibration["cov"], float))


def _total_std(w: np.ndarray, var: np.ndarray, cals: Sequence[_CalRow | None]) -> float:
    """σ of Σ w c / Σ w with C = diag(var) + the calibration covariances (same block: through the
    parameters the two maneuvers share; a calibration's covariance is of its own parameters)."""
    C = np.diag(var)
    for a, ca in enumerate(cals):
        for b, cb in enumerate(cals):
            if ca is None or cb is None or (a != b and ca[0] != cb[0]):
                continue
            common = [x for x in ca[1] if x in cb[1]]
            ia = [ca[1].index(x) for x in common]
            ib = [cb[1].index(x) for x in common]
            C[a, b] += float(ca[2][ia] @ ca[3][np.ix_(ia, ia)] @ cb[2][ib])
    return float(math.sqrt(max(float(w @ C @ w), 0.0)) / np.sum(w))
