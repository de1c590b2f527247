"""Tabulation of an :class:`~aerofit.aero.model.AeroModel` for export (simulator tables).

Every term becomes a linear gridded table (its spline values on its knots) times its regressor
polynomial, optionally scoped to a configuration.  Linear (degree-1) splines are exported
exactly.  Natural-cubic splines have no exact linear table: they are resampled with
``resample`` points inside each knot interval and the maximum resampling error (checked on a grid
four times finer) is reported per term, so a user sees what the simulator will fly.

Also :func:`export_tables`: one CSV per table plus a JSON index (and the model itself as JSON).
"""

from __future__ import annotations

import csv
import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import ModelSpecError
from ..expr import Polynomial
from ..model import VARIABLES, AeroModel, Term

log = logging.getLogger(__name__)

#: SI unit of each model variable (docs/FORMATS.md, model structure).
VARIABLE_UNITS: dict[str, str] = {
    **{v: "rad" for v in ("alpha", "beta", "de", "da", "dr", "dsp", "dH", "det", "dtr", "dF")},
    **{v: "nd" for v in ("mach", "phat", "qhat", "rhat", "pshat", "rshat", "adothat", "bdothat", "dLG", "dpylon")},
    "V": "m/s", "qbar": "Pa", "h": "m", "p": "rad/s", "q": "rad/s", "r": "rad/s",
}

#: Meaning of each model variable (descriptions in the exported files).
VARIABLE_DESCRIPTIONS: dict[str, str] = {
    "alpha": "angle of attack", "beta": "angle of sideslip", "mach": "Mach number",
    "phat": "nondimensional body roll rate p b/(2V)", "qhat": "nondimensional pitch rate q cbar/(2V)",
    "rhat": "nondimensional body yaw rate r b/(2V)",
    "pshat": "nondimensional stability-axis roll rate (p cos(alpha) + r sin(alpha)) b/(2V)",
    "rshat": "nondimensional stability-axis yaw rate (r cos(alpha) - p sin(alpha)) b/(2V)",
    "adothat": "nondimensional angle-of-attack rate alphadot cbar/(2V)",
    "bdothat": "nondimensional sideslip rate betadot b/(2V)",
    "de": "elevator deflection, trailing edge down positive",
    "da": "aileron deflection (left - right)/2, positive rolls right wing down",
    "dr": "rudder deflection, trailing edge left positive", "dsp": "spoiler deflection, up positive",
    "dH": "stabilizer deflection, trailing edge down positive", "det": "elevator tab deflection",
    "dtr": "rudder trim tab deflection", "dF": "flap deflection, trailing edge down positive",
    "dLG": "landing gear position, 0 up, 1 down", "dpylon": "pylons fitted (0 or 1)",
    "V": "true airspeed", "qbar": "dynamic pressure", "h": "pressure altitude",
    "p": "body roll rate", "q": "body pitch rate", "r": "body yaw rate",
}

COEFFICIENT_DESCRIPTIONS: dict[str, str] = {
    "CL": "lift coefficient (stability axes, positive up)",
    "CD": "drag coefficient (stability axes, positive aft)",
    "CY": "side-force coefficient (body y axis, positive right)",
    "CX": "body x-force coefficient (positive forward)",
    "CZ": "body z-force coefficient (positive down)",
    "Cl": "rolling-moment coefficient (positive right wing down)",
    "Cm": "pitching-moment coefficient (positive nose up)",
    "Cn": "yawing-moment coefficient (positive nose right)",
}

#: `when` keys an exported table can express through a model variable.
WHEN_VARIABLES: dict[str, str] = {"flap_deg": "dF", "gear": "dLG", "pylon": "dpylon"}


@dataclass(frozen=True)
class Condition:
    """A configuration scope as a test on a variable: |x - value| < tol for any of *values*."""

    key: str  # the `when` key (flap_deg, gear, pylon)
    variable: str  # model variable tested (dF, dLG, dpylon)
    values: tuple[float, ...]  # in the variable's SI unit
    tol: float


@dataclass(frozen=True)
class TableTerm:
    """One exported term: ``values(grid) · regressor`` where every condition holds.

    Attributes
    ----------
    name, coefficient, regressor : as the model term
    poly : parsed regressor polynomial (monomial -> coefficient)
    dims : tuple of (variable, breakpoints [SI]), at most two; () for a scalar
    values : ndarray, shape = number of breakpoints per dim (C order, first dim slowest); () scalar
    conditions : configuration scope
    resampled : whether the spline was cubic and resampled onto a linear table
    max_resample_error : maximum |table - spline| on a 4x finer grid (0 when exact)
    """

    name: str
    coefficient: str
    regressor: str
    poly: Polynomial
    dims: tuple[tuple[str, np.ndarray], ...]
    values: np.ndarray
    conditions: tuple[Condition, ...]
    resampled: bool
    max_resample_error: float
    display_units: tuple[str, ...] = ()


def conditions_of(term: Term) -> tuple[Condition, ...]:
    """The term's `when` clause as variable tests (flap_deg, gear, pylon); others are refused."""
    out = []
    for key, allowed in term.when:
        if key not in WHEN_VARIABLES:
            raise ModelSpecError(
                f"term {term.name!r}: when = {{{key} = ...}} cannot be exported as a table condition; a simulator "
                f"sees the configuration only through {sorted(WHEN_VARIABLES)} (variables dF, dLG, dpylon)")
        if key == "flap_deg":
            out.append(Condition(key, "dF", tuple(float(np.deg2rad(float(a))) for a in allowed),
                                 float(np.deg2rad(0.5))))  # Term.applies: within 0.5 deg
        elif key == "gear":
            vals: list[float] = []
            for a in allowed:
                if str(a) not in ("up", "down"):
                    raise ModelSpecError(f"term {term.name!r}: when.gear must be 'up' or 'down', got {a!r}")
                vals.append(1.0 if str(a) == "down" else 0.0)
            out.append(Condition(key, "dLG", tuple(vals), 0.5))
        else:
            pv = [float(a) if not isinstance(a, str) else float(a.lower() in ("1", "true", "yes")) for a in allowed]
            out.append(Condition(key, "dpylon", tuple(pv), 0.5))
    return tuple(out)


def _resample_grid(knots: np.ndarray, n_inside: int) -> np.ndarray:
    pts = [knots[:1]]
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        pts.append(np.linspace(a, b, n_inside + 2)[1:])
    return np.concatenate(pts)


def tabulate_term(term: Term, resample: int = 4) -> TableTerm:
    """The term as a linear table (exact for linear splines; cubic resampled, error reported)."""
    conds = conditions_of(term)
    if not term.dims:
        return TableTerm(term.name, term.coefficient, term.regressor, dict(term.poly), (),
                         np.asarray(float(np.asarray(term.value).ravel()[0])), conds, False, 0.0)
    cubic = [d.basis.effective_degree == 3 for d in term.dims]
    if resample < 1 and any(cubic):
        raise ModelSpecError(f"term {term.name!r} is a cubic spline; resample must be >= 1 to export it as a table")
    grids = [(_resample_grid(np.asarray(d.basis.knots, float), resample) if c else np.asarray(d.basis.knots, float))
             for d, c in zip(term.dims, cubic, strict=True)]
    values = np.asarray(term.value, float).reshape(term.shape)
    err = 0.0
    if any(cubic):
        values = _spline_on(term, grids)
        fine = [_resample_grid(g, 3) for g in grids]
        exact = _spline_on(term, fine)
        err = float(np.max(np.abs(exact - _linear_on(grids, values, fine))))
    units = tuple(d.unit for d in term.dims)
    return TableTerm(term.name, term.coefficient, term.regressor, dict(term.poly),
                     tuple((d.variable, g) for d, g in zip(term.dims, grids, strict=True)), values, conds,
                     any(cubic), err, units)


def _spline_on(term: Term, grids: list[np.ndarray]) -> np.ndarray:
    mats = [d.basis.design_matrix(g) for d, g in zip(term.dims, grids, strict=True)]
    val = np.asarray(term.value, float).reshape(term.shape)
    if len(mats) == 1:
        return np.asarray(mats[0] @ val)
    return np.asarray(mats[0] @ val @ mats[1].T)


def _linear_on(grids: list[np.ndarray], values: np.ndarray, at: list[np.ndarray]) -> np.ndarray:
    from scipy.interpolate import RegularGridInterpolator

    if len(grids) == 1:
        return np.interp(at[0], grids[0], values)
    rgi = RegularGridInterpolator(tuple(grids), values, method="linear")
    mesh = np.meshgrid(*at, indexing="ij")
    return np.asarray(rgi(np.stack([m.ravel() for m in mesh], axis=-1)).reshape(mesh[0].shape))


def tabulate(model: AeroModel, resample: int = 4) -> list[TableTerm]:
    """All terms of *model* as linear tables (see :func:`tabulate_term`)."""
    out = [tabulate_term(t, resample) for t in model.terms]
    n_res = [t for t in out if t.resampled]
    if n_res:
        worst = max(n_res, key=lambda t: t.max_resample_error)
        log.info("%d cubic terms resampled onto linear tables (worst %s: %.3g)", len(n_res), worst.name,
                 worst.max_resample_error)
    return out


def table_model(model: AeroModel, resample: int = 4) -> AeroModel:
    """The model a simulator flies from the exported tables: every term a linear table."""
    from ..model import make_term

    terms = []
    for tt, t in zip(tabulate(model, resample), model.terms, strict=True):
        if not tt.resampled:
            terms.append(t)
            continue
        spline = {v: {"knots": [float(k) for k in (np.rad2deg(g) if u == "deg" else g)], "degree": 1,
                      **({"unit": u} if u else {})}
                  for (v, g), u in zip(tt.dims, tt.display_units, strict=True)}
        terms.append(make_term(t.name, t.coefficient, t.regressor, spline=spline,
                               value=[float(x) for x in tt.values.ravel()], fixed=t.fixed,
                               when={k: list(v) for k, v in t.when} or None, info=t.info))
    return AeroModel(terms, model.force_axes, model.moment_axes, model.name, model.metadata)


def _jsonable(o: Any) -> Any:
    if isinstance(o, Mapping):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return o


def export_tables(model: AeroModel, directory: str | Path, *, resample: int = 4) -> Path:
    """Write *model* as CSV tables plus a JSON index; returns the index path.

    Layout of *directory*::

        index.json          model name, axes, per coefficient its terms: regressor, table file,
                            breakpoint variables and units, configuration scope
        model.json          the full model (AeroModel.to_json; reloads with AeroModel.from_dict)
        <term>.csv          one table per term: columns ``<var> [unit]`` ... ``value``, one row
                            per grid point (first variable slowest); scalar terms are in index.json

    Units are SI (angles in rad).  The coefficient is
    ``C = Σ_term table(grid) · regressor`` over the terms whose configuration applies.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tables = tabulate(model, resample)
    index: dict[str, Any] = {
        "format": "aerofit-tables/1", "name": model.name, "force_axes": model.force_axes,
        "moment_axes": model.moment_axes, "coefficients": {c: [] for c in model.coefficients},
        "variables": {v: {"unit": VARIABLE_UNITS[v], "description": VARIABLE_DESCRIPTIONS[v]} for v in VARIABLES},
        "interpolation": "linear, inputs clamped to the breakpoint range",
        "metadata": _jsonable(model.metadata),
    }
    for tt in tables:
        entry: dict[str, Any] = {"name": tt.name, "regressor": tt.regressor}
        if tt.conditions:
            entry["when"] = {c.key: [float(v) for v in c.values] for c in tt.conditions}
            entry["when_variables"] = {c.key: {"variable": c.variable, "tolerance": c.tol} for c in tt.conditions}
        if not tt.dims:
            entry["value"] = float(tt.values)
        else:
            fname = f"{tt.name}.csv"
            entry["table"] = fname
            entry["breakpoints"] = {v: {"unit": VARIABLE_UNITS[v], "values": [float(x) for x in g]} for v, g in tt.dims}
            if tt.resampled:
                entry["resampled_from_cubic"] = True
                entry["max_resample_error"] = tt.max_resample_error
            mesh = np.meshgrid(*[g for _, g in tt.dims], indexing="ij")
            with (directory / fname).open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow([f"{v} [{VARIABLE_UNITS[v]}]" for v, _ in tt.dims] + ["value"])
                for row in zip(*[m.ravel() for m in mesh], tt.values.ravel(), strict=True):
                    w.writerow([repr(float(x)) for x in row])
        index["coefficients"][tt.coefficient].append(entry)
    (directory / "model.json").write_text(model.to_json())
    path = directory / "index.json"
    path.write_text(json.dumps(index, indent=1))
    return path
