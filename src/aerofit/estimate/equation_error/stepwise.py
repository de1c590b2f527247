"""Model-structure building for equation error: structure comparison, stepwise search, knots.

* :func:`compare_structures` — the paper's manual loop: fit candidate structures of one
  coefficient on a group and compare Athena fit percentage F, Theil proportions, R², PSE.
* :func:`stepwise` — automatic search over candidate terms (SIDPAC ``swr``; Klein & Morelli
  §5.4; NASA TP-1916): a term enters when its partial F exceeds ``f_in`` (default 20, i.e. the
  ~95% single-regressor F of about 4 times a safety factor of 5) and leaves when it falls
  below ``f_out``; or, with ``criterion="pse"``, terms enter and leave while the predicted
  square error PSE = MSE + 2 σ²_max p/N decreases (σ²_max = Σ(y - ȳ)²/(2N), the ``mof``
  default).  The partial F of a term with k parameters (a spline) is θᵀ Cov⁻¹ θ / k, which is
  θ²/Var(θ) for one parameter (TP-1916 form).  Testing every excluded candidate's F-to-enter
  and taking the largest is equivalent to ranking candidates by partial correlation with the
  current residual.  Candidate fits re-use one triangular factor of the full design matrix, so
  each costs O(P³) regardless of the number of samples.
* :func:`suggest_knots` / :func:`check_knots` — knots where the group has data (quantiles or an
  even spread inside the data range, the paper's practice) and warnings about knots without
  support.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ...aero.model import AeroModel, Term
from ...errors import DataError, EstimationError, ModelSpecError, suggest
from ..statistics import FitStatistics, TheilMoments, partial_f
from .regression import (
    DataLike,
    Design,
    EquationError,
    EquationErrorResult,
    GroupDesign,
    ManeuverData,
    _hplus,
    _solve,
    as_maneuver_data,
    knot_counts,
)

log = logging.getLogger(__name__)

__all__ = [
    "KnotSupport",
    "StepRecord",
    "StepwiseResult",
    "StructureComparison",
    "check_knots",
    "compare_structures",
    "stepwise",
    "suggest_knots",
]


# ---------------------------------------------------------------------------------------------
# Structure comparison
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StructureComparison:
    """Fits of several structures of one coefficient on one group."""

    coefficient: str
    group: str
    results: dict[str, EquationErrorResult]

    def rows(self) -> list[dict[str, Any]]:
        out = []
        for name, r in self.results.items():
            out.append({"structure": name, "n_free": int(r.estimated.sum()), "rank": r.rank, "F": r.fit.F,
                        "U": r.fit.U, "Ub": r.fit.Ub, "Uv": r.fit.Uv, "Uc": r.fit.Uc, "R2": r.fit.R2, "PSE": r.pse})
        return out

    @property
    def best(self) -> str:
        """Structure with the lowest PSE (the fit F alone always prefers more terms)."""
        return min(self.results, key=lambda k: self.results[k].pse)

    def to_pandas(self) -> Any:
        import pandas as pd

        return pd.DataFrame(self.rows()).set_index("structure")

    def table(self) -> Any:
        from rich.table import Table

        tab = Table(title=f"{self.coefficient} structures on group {self.group or '?'}")
        for c in ("structure", "free", "F %", "Ub %", "Uv %", "Uc %", "R²", "PSE"):
            tab.add_column(c, justify="left" if c == "structure" else "right")
        best = self.best
        for r in self.rows():
            tab.add_row(("* " if r["structure"] == best else "") + r["structure"], str(r["n_free"]), f"{r['F']:.2f}",
                        f"{100 * r['Ub']:.1f}", f"{100 * r['Uv']:.1f}", f"{100 * r['Uc']:.1f}", f"{r['R2']:.4f}",
                        f"{r['PSE']:.4g}")
        return tab


def compare_structures(models: Mapping[str, AeroModel] | Sequence[AeroModel], coefficient: str,
                       data: Iterable[DataLike], estimator: EquationError | None = None,
                       group: str = "") -> StructureComparison:
    """Fit each structure of *coefficient* on the same group and collect F, Ub, Uv, Uc, R², PSE."""
    items = as_maneuver_data(data)
    est = estimator or EquationError()
    ms = models if isinstance(models, Mapping) else {m.name: m for m in models}
    if not ms:
        raise ModelSpecError("compare_structures needs at least one model")
    return StructureComparison(coefficient, group, {k: est.fit(m, coefficient, items, group) for k, m in ms.items()})


# ---------------------------------------------------------------------------------------------
# Stepwise
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepRecord:
    """One step of the search: ``action`` is "start", "add" or "remove"."""

    step: int
    action: str
    term: str
    statistic: float  # partial F of the term (criterion "F") or the new PSE (criterion "pse")
    F: float  # Athena fit percentage after the step
    R2: float
    pse: float
    n_free: int


@dataclass(frozen=True)
class StepwiseResult:
    """Outcome of :func:`stepwise`: the steps, the selected terms and the final fit."""

    coefficient: str
    criterion: str
    steps: tuple[StepRecord, ...]
    selected: tuple[str, ...]
    rejected: tuple[str, ...]
    model: AeroModel
    result: EquationErrorResult
    partial_f: dict[str, float] = field(default_factory=dict)

    def table(self) -> Any:
        from rich.table import Table

        tab = Table(title=f"stepwise {self.coefficient} ({self.criterion})")
        for c in ("step", "action", "term", "partial F" if self.criterion == "F" else "PSE", "F %", "R²", "PSE",
                  "free"):
            tab.add_column(c, justify="right" if c not in ("action", "term") else "left")
        for s in self.steps:
            tab.add_row(str(s.step), s.action, s.term, f"{s.statistic:.4g}" if math.isfinite(s.statistic) else "",
                        f"{s.F:.2f}", f"{s.R2:.4f}", f"{s.pse:.4g}", str(s.n_free))
        return tab

    def to_dict(self) -> dict[str, Any]:
        return {"coefficient": self.coefficient, "criterion": self.criterion, "selected": list(self.selected),
                "rejected": list(self.rejected), "partial_f": self.partial_f,
                "steps": [s.__dict__ for s in self.steps], "result": self.result.to_dict()}


class _SubsetFitter:
    """Fits of column subsets of one GroupDesign from its triangular factor (no sample pass)."""

    def __init__(self, model: AeroModel, design: Design, estimator: EquationError) -> None:
        self.model = model
        self.design = design
        names = list(design.names)
        idx = model.parameter_indices(names)
        self.theta = model.theta[idx]
        self.fixed = model.fixed_mask[idx]
        pv, ps = model.prior()
        self.prior_v, self.prior_std = pv[idx], ps[idx]
        colmax = max(float(design.colsq.max()) if names else 0.0, 1e-300)
        self.supported = design.colsq > 1e-24 * colmax
        self.est = estimator
        self.rtol = estimator.tolerance(design.n)
        self.R = design.r_factor()
        P = len(names)
        self.P = P
        n = design.n
        yy = float(self.R[:, P] @ self.R[:, P])
        self.sigma2_max = max(yy - design.ysum ** 2 / n, 0.0) / (2 * n)
        # the design's columns are the coefficient's parameters in term order; in the model's theta
        # they need not be contiguous (with_terms appends a new term after every other coefficient's)
        self.local: dict[str, slice] = {}
        col = 0
        for t in model.terms_of(design.coefficient):
            self.local[t.name] = slice(col, col + t.n_params)
            col += t.n_params

    def fit(self, included: Iterable[str]) -> dict[str, Any]:
        inc = set(included)
        active = np.zeros(self.P, bool)
        for name, sl in self.local.items():
            if name in inc:
                active[sl] = True
        p0 = np.where(self.fixed | ~np.isfinite(self.prior_v), self.theta, np.nan_to_num(self.prior_v))
        p0 = np.where(active, p0, 0.0)
        est = np.flatnonzero(active & ~self.fixed & self.supported)
        sol = _solve(self.design, est, p0, self.prior_std, solver="qr", rtol=self.rtol,
                     prior_weighting=self.est.prior_weighting, noise_std=self.est.noise_std)
        p = sol.p
        P, n = self.P, self.design.n
        R = self.R
        yhat_q = R[:, :P] @ p  # Qᵀŷ: [A | y] = Q R, so ŷ = Q R[:, :P] p and y - ŷ = Q (R[:, P] - R[:, :P] p)
        e_q = R[:, P] - yhat_q
        rss = float(e_q @ e_q)
        dof = n - est.size
        s2 = rss / dof if dof > 0 else float("nan")
        cov = np.zeros((P, P))
        if est.size:
            Hp = _hplus(sol)
            Dinv = 1.0 / sol.D
            cov[np.ix_(est, est)] = (s2 * Hp if sol.M0s is None else Hp) * np.outer(Dinv, Dinv)
        mom = TheilMoments.from_sums(n, self.design.ysum, float(self.design.colsum @ p), float(R[:, P] @ R[:, P]),
                                     float(yhat_q @ yhat_q), float(R[:, P] @ yhat_q), see=rss)
        st: FitStatistics = mom.statistics()
        pse = rss / n + 2.0 * self.sigma2_max * est.size / n
        return {"p": p, "cov": cov, "stats": st, "pse": pse, "n_free": int(est.size), "rss": rss}

    def term_f(self, fit: dict[str, Any], term: str) -> float:
        sl = self.local[term]
        cols = np.arange(sl.start, sl.stop)
        cols = cols[~self.fixed[cols] & self.supported[cols]]
        if cols.size == 0:
            return 0.0
        return partial_f(fit["p"][cols], fit["cov"][np.ix_(cols, cols)])


def stepwise(
    model: AeroModel,
    coefficient: str,
    data: Iterable[DataLike],
    candidates: Sequence[str] | None = None,
    *,
    start: Sequence[str] = (),
    criterion: Literal["F", "pse"] = "F",
    f_in: float = 20.0,
    f_out: float | None = None,
    max_steps: int = 100,
    estimator: EquationError | None = None,
    group: str = "",
) -> StepwiseResult:
    """Automatic structure search over candidate terms of *coefficient*.

    Parameters
    ----------
    model : AeroModel
        Contains every term that may appear: the forced terms (always in) and the candidates.
    candidates : sequence of str, optional
        Term names that may enter or leave (default: all free terms of the coefficient except
        a term with regressor "1", which is forced).
    start : sequence of str
        Candidates included at the start (default none: forward selection from the forced set).
    criterion : {"F", "pse"}
        Partial-F thresholds (``f_in``, ``f_out``; F_out defaults to F_in) or minimum PSE.
    estimator : EquationError, optional
        Settings for the final fit (and prior handling during the search).

    Returns
    -------
    StepwiseResult
        ``model`` has the rejected candidates removed; ``result`` is its fit.
    """
    est = estimator or EquationError()
    items = as_maneuver_data(data)
    terms = model.terms_of(coefficient)
    tnames = [t.name for t in terms]
    if candidates is None:
        candidates = [t.name for t in terms if not t.fixed and t.regressor.strip() != "1"]
    for c in list(candidates) + list(start):
        if c not in tnames:
            raise ModelSpecError(f"stepwise: {coefficient} has no term {c!r}{suggest(c, tnames)}")
    if criterion not in ("F", "pse"):
        raise EstimationError(f"criterion must be 'F' or 'pse', got {criterion!r}")
    f_out = f_in if f_out is None else f_out
    if f_out > f_in:
        raise EstimationError(f"f_out ({f_out}) must not exceed f_in ({f_in}), or terms cycle in and out")
    cand = list(dict.fromkeys(candidates))
    forced = [n for n in tnames if n not in cand]
    if est.solver == "tsqr":  # the subset fits need only the triangular factor: stream it
        from .tsqr import StreamingDesign

        design: Design = StreamingDesign(model, coefficient, items, engine=est.engine, chunk_rows=est.chunk_rows)
    else:
        design = GroupDesign(model, coefficient, items, band_hz=est.band_hz)
    sf = _SubsetFitter(model, design, est)
    included = set(start)
    cur = sf.fit(forced + sorted(included))
    steps = [StepRecord(0, "start", ", ".join(forced + sorted(included)) or "(none)", float("nan"),
                        cur["stats"].F, cur["stats"].R2, cur["pse"], cur["n_free"])]
    seen = {frozenset(included)}
    for k in range(1, max_steps + 1):
        changed = False
        # backward: the weakest included candidate leaves
        if included:
            if criterion == "F":
                fs = {t: sf.term_f(cur, t) for t in included}
                worst = min(fs, key=lambda t: fs[t])
                if fs[worst] < f_out and frozenset(included - {worst}) not in seen:
                    included.discard(worst)
                    cur = sf.fit(forced + sorted(included))
                    steps.append(StepRecord(k, "remove", worst, fs[worst], cur["stats"].F, cur["stats"].R2,
                                            cur["pse"], cur["n_free"]))
                    changed = True
            else:
                trials = {t: sf.fit(forced + sorted(included - {t})) for t in included}
                worst = min(trials, key=lambda t: trials[t]["pse"])
                if trials[worst]["pse"] < cur["pse"] and frozenset(included - {worst}) not in seen:
                    included.discard(worst)
                    cur = trials[worst]
                    steps.append(StepRecord(k, "remove", worst, cur["pse"], cur["stats"].F, cur["stats"].R2,
                                            cur["pse"], cur["n_free"]))
                    changed = True
        if not changed:
            excluded = [t for t in cand if t not in included]
            if not excluded:
                break
            trials = {t: sf.fit(forced + sorted(included | {t})) for t in excluded}
            if criterion == "F":
                score = {t: sf.term_f(trials[t], t) for t in excluded}
                best = max(score, key=lambda t: score[t])
                ok = score[best] > f_in
                stat = score[best]
            else:
                best = min(trials, key=lambda t: trials[t]["pse"])
                ok = trials[best]["pse"] < cur["pse"]
                stat = trials[best]["pse"]
            if not ok or frozenset(included | {best}) in seen:
                break
            included.add(best)
            cur = trials[best]
            steps.append(StepRecord(k, "add", best, stat, cur["stats"].F, cur["stats"].R2, cur["pse"],
                                    cur["n_free"]))
        seen.add(frozenset(included))
    selected = tuple(n for n in tnames if n in forced or n in included)
    rejected = tuple(n for n in cand if n not in included)
    keep = [t for t in model.terms if t.coefficient != coefficient or t.name in selected]
    new_model = AeroModel(keep, model.force_axes, model.moment_axes, model.name, model.metadata)
    if isinstance(design, GroupDesign) and design.band_choice is not None:
        # the final fit in the band the search chose from every candidate's regressor (a band
        # re-chosen from the selected ones alone could differ from the one the terms were selected in)
        final = GroupDesign(new_model, coefficient, items, band_hz=design.band_hz)
        final.band_choice = design.band_choice
        result = est.fit(new_model, coefficient, final, group)
    else:
        result = est.fit(new_model, coefficient, items, group)
    pf = {t: sf.term_f(cur, t) for t in selected if t in sf.local}
    for s in steps:
        log.info("stepwise %s: %s %s (stat %.4g, F %.2f%%)", coefficient, s.action, s.term, s.statistic, s.F)
    return StepwiseResult(coefficient, criterion, tuple(steps), selected, rejected, new_model, result, pf)


# ---------------------------------------------------------------------------------------------
# Knots
# ---------------------------------------------------------------------------------------------
def _pooled(data: Iterable[DataLike], variable: str) -> np.ndarray:
    items = as_maneuver_data(data)
    vals = []
    for d in items:
        if variable not in d.variables:
            raise DataError(f"maneuver {d.maneuver_id!r} has no variable {variable!r}"
                            f"{suggest(variable, d.variables)}")
        vals.append(np.atleast_1d(np.asarray(d.variables[variable], float)))
    return np.concatenate(vals)


def suggest_knots(
    data: Iterable[DataLike],
    variable: str,
    n_knots: int,
    *,
    method: Literal["quantile", "uniform"] = "quantile",
    coverage: float = 0.98,
    decimals: int | None = None,
) -> tuple[float, ...]:
    """Knot locations of *variable* where the group has data.

    ``"uniform"`` spreads the knots evenly between the (1-coverage)/2 and (1+coverage)/2
    quantiles of the pooled samples (the paper: "distributed evenly such that they fell within
    appropriate values for the data collectively within that group"); ``"quantile"`` places
    them at equally spaced quantiles, so each interval holds about the same number of samples
    (better for clustered variables such as Mach at a few test points).  Duplicates (clustered
    data) are merged, so fewer knots than asked may return.  Internal units (radians for angles).
    """
    if n_knots < 1:
        raise ModelSpecError(f"n_knots must be >= 1, got {n_knots}")
    x = _pooled(data, variable)
    lo_q, hi_q = (1 - coverage) / 2, (1 + coverage) / 2
    if n_knots == 1:
        k = np.array([np.median(x)])
    elif method == "uniform":
        lo, hi = np.quantile(x, [lo_q, hi_q])
        k = np.linspace(lo, hi, n_knots)
    elif method == "quantile":
        k = np.quantile(x, np.linspace(lo_q, hi_q, n_knots))
    else:
        raise ModelSpecError(f"method must be 'quantile' or 'uniform', got {method!r}")
    if decimals is not None:
        k = np.round(k, decimals)
    span = float(np.ptp(x)) or 1.0
    out: list[float] = []
    for v in k:
        if not out or v - out[-1] > 1e-6 * span:
            out.append(float(v))
    if len(out) < n_knots:
        log.warning("suggest_knots(%s): data support only %d distinct knots of %d asked", variable, len(out), n_knots)
    return tuple(out)


@dataclass(frozen=True)
class KnotSupport:
    """Samples nearest to one knot of a spline term (over maneuvers where the term applies)."""

    term: str
    variable: str
    knot: float  # display units of the term (degrees where the TOML said unit = "deg")
    samples: int
    ok: bool


def check_knots(model: AeroModel, coefficient: str, data: Iterable[DataLike],
                min_samples: int = 20) -> list[KnotSupport]:
    """Support of every knot of *coefficient*'s spline terms; logs a warning for weak knots."""
    items: list[ManeuverData] = as_maneuver_data(data)
    out = []
    for t in model.terms_of(coefficient):
        t_: Term = t
        counts = knot_counts(t_, items)
        if counts is None:
            continue
        for dim, cnt in zip(t_.dims, counts, strict=True):
            for kn, c in zip(dim.display_knots, cnt, strict=True):
                ok = int(c) >= min_samples
                out.append(KnotSupport(t_.name, dim.variable, float(kn), int(c), ok))
                if not ok:
                    log.warning("%s: knot %s=%g of term %s has %d samples nearby (fewer than %d); move it "
                                "where the group has data or fix its value", coefficient, dim.variable, kn,
                                t_.name, int(c), min_samples)
    return out
