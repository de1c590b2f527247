"""Local derivatives of a model against angle of attack, with the fits' uncertainty (paper Fig. 2).

``∂C/∂x`` of an :class:`~aerofit.aero.model.AeroModel` is taken by a central difference of its
design matrix at a nominal state: angle of attack and Mach as given, the configuration's flap,
gear and pylon from the maneuver metadata, every other variable zero.  For models linear in
their parameters this is ``dX · θ``, so its variance from a fit's covariance ``C`` is
``dX C dXᵀ``: :func:`derivative_std` sums that over the fits whose estimated parameters act at
the state (the base fit and the configuration's increment fit, taken as independent).

Where output error corrected parameters (at a Mach point), :func:`corrected_model` gives the
model with the corrections applied and :func:`corrected_covariances` the covariances of its
derivative's σ: the corrected parameters' σ from the output-error fit in place of theirs in the
equation-error covariance.

These are what the report plots and compares; nothing is stored or estimated here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..aero.expr import variables_of
from ..aero.model import VARIABLES, AeroModel

STEP = 1e-4  # central-difference step [rad or the variable's unit]; exact for terms linear in x
NOT_DERIVATIVES = {"mach", "V", "qbar", "h", "dF", "dLG", "dpylon"}  # conditions, not inputs


SYMBOLS = {"alpha": "α", "beta": "β", "qhat": "q̂", "phat": "p̂", "rhat": "r̂", "pshat": "p̂ₛ", "rshat": "r̂ₛ",
           "adothat": "α̇̂", "bdothat": "β̇̂", "de": "δe", "da": "δa", "dr": "δr", "dsp": "δsp", "dH": "δH",
           "det": "δet", "dtr": "δtr"}


def label(coefficient: str, variable: str) -> str:
    """``∂Cm/∂α``: the derivative's name as the report writes it."""
    return f"∂{coefficient}/∂{SYMBOLS.get(variable, variable)}"


def nominal_state(alpha: np.ndarray, mach: float, meta: Mapping[str, Any] | None) -> dict[str, np.ndarray]:
    """Model variables at *alpha* (rad) and *mach*, the configuration from *meta*, the rest zero."""
    alpha = np.asarray(alpha, float)
    meta = meta or {}
    state = {v: np.zeros(alpha.shape) for v in VARIABLES}
    state["alpha"] = alpha.copy()
    state["mach"] = np.full(alpha.shape, float(mach))
    if meta.get("flap_deg") is not None:
        state["dF"] = np.full(alpha.shape, np.deg2rad(float(meta["flap_deg"])))
    state["dLG"] = np.full(alpha.shape, 1.0 if meta.get("gear") == "down" else 0.0)
    extra: Mapping[str, Any] = meta["extra"] if isinstance(meta.get("extra"), Mapping) else {}
    state["dpylon"] = np.full(alpha.shape, float(extra.get("pylon", meta.get("pylon", 0.0)) or 0.0))
    return state


def design_derivative(model: AeroModel, coefficient: str, variable: str, state: Mapping[str, np.ndarray],
                      meta: Mapping[str, Any] | None) -> tuple[np.ndarray, list[str]]:
    """``∂X/∂variable`` of *coefficient*'s design matrix at *state*: (n, P) and the column names."""
    up, down = dict(state), dict(state)
    up[variable] = np.asarray(state[variable], float) + STEP
    down[variable] = np.asarray(state[variable], float) - STEP
    Xu, names = model.design_matrix(coefficient, up, meta)
    Xd, _ = model.design_matrix(coefficient, down, meta)
    return (Xu - Xd) / (2 * STEP), names


def derivative(model: AeroModel, coefficient: str, variable: str, state: Mapping[str, np.ndarray],
               meta: Mapping[str, Any] | None) -> np.ndarray:
    """``∂C/∂variable`` of *model* at *state* (n,)."""
    dX, names = design_derivative(model, coefficient, variable, state, meta)
    return derivative_of(model, coefficient, dX, names)


def derivative_of(model: AeroModel, coefficient: str, dX: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """``dX · θ``: the derivative from *model*'s :func:`design_derivative` (*dX*, *names*), so
    that one design derivative serves the value, its σ and a corrected model's value (a model
    with other parameter values has the same design matrix)."""
    if not names:
        return np.zeros(dX.shape[0])
    theta = np.concatenate([np.asarray(t.value, float).ravel() for t in model.terms_of(coefficient)])
    return dX @ theta


@dataclass(frozen=True)
class FitCovariance:
    """A fit's estimated parameters and their covariance (from a stored fit result)."""

    names: tuple[str, ...]
    cov: np.ndarray

    @classmethod
    def from_result(cls, result: Mapping[str, Any]) -> FitCovariance | None:
        """The estimated parameters of a stored equation-error result (extended form) and their
        covariance; scaled to σ total where the calibration's uncertainty was propagated (the
        fit's correlations kept).  None where the result holds no covariance."""
        names, cov = result.get("names"), result.get("cov")
        if not names or cov is None:
            return None
        C = np.asarray(cov, float)
        params = result.get("parameters", {})
        std = np.sqrt(np.clip(np.diag(C), 0, None))
        scale = np.ones(len(names))
        for i, n in enumerate(names):
            p = params.get(n, {})
            tot = p.get("std_total")
            if tot is not None and std[i] > 0 and np.isfinite(tot):
                scale[i] = float(tot) / std[i]
        keep = [i for i, n in enumerate(names) if std[i] > 0 and not params.get(n, {}).get("fixed")]
        if not keep:
            return None
        C = (C * np.outer(scale, scale))[np.ix_(keep, keep)]
        return cls(tuple(names[i] for i in keep), C)


def derivative_std(model: AeroModel, coefficient: str, variable: str, state: Mapping[str, np.ndarray],
                   meta: Mapping[str, Any] | None, fits: Sequence[FitCovariance]) -> np.ndarray:
    """Standard error of ``∂C/∂variable`` at *state* from the covariances of *fits* (independent);
    NaN where none of the fits' parameters is in the model."""
    dX, names = design_derivative(model, coefficient, variable, state, meta)
    return derivative_std_of(dX, names, fits)


def derivative_std_of(dX: np.ndarray, names: Sequence[str], fits: Sequence[FitCovariance]) -> np.ndarray:
    """:func:`derivative_std` from a :func:`design_derivative` (*dX*, *names*)."""
    col = {n: i for i, n in enumerate(names)}
    var = np.zeros(dX.shape[0])
    used = False
    for f in fits:
        idx = [col.get(n, -1) for n in f.names]
        if all(i < 0 for i in idx):
            continue
        used = True
        G = np.zeros((dX.shape[0], len(f.names)))
        for j, i in enumerate(idx):
            if i >= 0:
                G[:, j] = dX[:, i]
        var += np.einsum("ni,ij,nj->n", G, f.cov, G)
    return np.sqrt(np.clip(var, 0, None)) if used else np.full(dX.shape[0], np.nan)


def corrected_model(model: AeroModel, increments: Mapping[str, float]) -> AeroModel:
    """*model* with each of its parameters named in *increments* moved by that increment (an
    output-error correction of the equation-error value); names the model lacks are ignored."""
    known = set(model.parameter_names)
    names = [n for n in increments if n in known]
    theta = model.theta.copy()
    if names:
        theta[model.parameter_indices(names)] += np.array([float(increments[n]) for n in names])
    return model.with_theta(theta)


def corrected_covariances(fits: Sequence[FitCovariance], stds: Mapping[str, float]) -> list[FitCovariance]:
    """The covariances for the σ of a derivative of :func:`corrected_model`: each fit's without
    the corrected parameters, and theirs (σ from the output-error fit, *stds*) as independent
    of the rest (the output-error fit estimates them with the others held at their values).  A
    corrected parameter without a finite σ makes the derivative's σ NaN where it acts."""
    out = []
    for f in fits:
        keep = [i for i, n in enumerate(f.names) if n not in stds]
        if keep:
            out.append(FitCovariance(tuple(f.names[i] for i in keep), f.cov[np.ix_(keep, keep)]))
    if stds:
        var = np.array([float(s) ** 2 if s is not None and np.isfinite(s) else np.nan for s in stds.values()])
        out.append(FitCovariance(tuple(stds), np.diag(var)))
    return out


def estimated_variables(model: AeroModel, coefficient: str, estimated: set[str]) -> list[str]:
    """The input variables of *coefficient*'s terms with an estimated parameter (model order), the
    flight conditions (Mach, configuration) left out: the derivatives the fits determine."""
    out: list[str] = []
    for t in model.terms_of(coefficient):
        if not set(t.parameter_names()) & estimated:
            continue
        for i in sorted(variables_of(t.poly)):
            v = VARIABLES[i]
            if v not in NOT_DERIVATIVES and v not in out:
                out.append(v)
    return out


__all__ = ["SYMBOLS", "FitCovariance", "corrected_covariances", "corrected_model", "derivative", "derivative_of",
           "derivative_std", "derivative_std_of", "design_derivative", "estimated_variables", "label", "nominal_state"]
