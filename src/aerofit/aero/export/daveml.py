"""DAVE-ML (ANSI/AIAA S-119) export and import of aerodynamic models.

Export (:func:`export_daveml`) writes one ``DAVEfunc`` document:

* ``fileHeader``: name, author, creation date, description (with the model's axes), provenance;
* ``variableDef`` per model input (aerofit variable names as ``varID``, SI units), per term
  (a gridded-table output, or a constant with ``initialValue``), and per coefficient, the
  coefficient defined by a MathML ``calculation`` — the sum of term × regressor, each term
  scoped to its configuration by a ``piecewise`` test on the flap, gear or pylon variable;
* ``breakpointDef`` per distinct breakpoint vector, ``griddedTableDef`` per table (last
  breakpoint varies fastest), ``function`` per table (``independentVarRef`` with the table's
  range and ``extrapolate="neither"``: inputs clamped, as aerofit tables clamp);
* ``checkData``: static check cases computed by aerofit, so any DAVE-ML tool can verify its
  implementation of the file (the importer here verifies them).

Import (:func:`import_daveml`) parses with :mod:`defusedxml` (entity expansion, external
entities and DTD tricks are refused with :class:`~aerofit.errors.ImportFileError`) and turns the
MathML into aerofit terms by symbolic expansion: every output coefficient must be a polynomial in
the inputs whose coefficients are products of at most one table and constants.  That covers
files written here and the common shape of S-119 aero databases (sums of table × state
products); anything else is refused with the element that could not be expressed.

References
----------
ANSI/AIAA S-119-2011, *Flight Dynamic Model Exchange Standard*; DAVE-ML 2.0 reference manual
(daveml.org).
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import AerofitError, DataError, ImportFileError, UnitError
from ..expr import FUNCTIONS, Monomial
from ..model import VAR_INDEX, VARIABLES, AeroModel, make_term
from ._tables import (
    COEFFICIENT_DESCRIPTIONS,
    VARIABLE_DESCRIPTIONS,
    VARIABLE_UNITS,
    Condition,
    TableTerm,
    tabulate,
)

log = logging.getLogger(__name__)

DAVEML_NS = "http://daveml.org/2010/DAVEML"
MATHML_NS = "http://www.w3.org/1998/Math/MathML"
_FUNC_NAME = {code: name for name, code in FUNCTIONS.items()}
_ID_RE = re.compile(r"[^A-Za-z0-9_]")
_AXES_RE = re.compile(r"aerofit:\s*force_axes=(\w+)\s+moment_axes=(\w+)")
#: Largest DAVE-ML file the importer reads [bytes] (a model database is far smaller).
MAX_FILE_BYTES = 64 * 1024 * 1024


# ============================================================================ export
def _num(x: float) -> str:
    return repr(float(x))


def _m(tag: str, *children: ET.Element, text: str | None = None) -> ET.Element:
    el = ET.Element(tag)
    if text is not None:
        el.text = text
    el.extend(children)
    return el


def _apply(op: str, *args: ET.Element) -> ET.Element:
    return _m("apply", ET.Element(op), *args)


def _ci(name: str) -> ET.Element:
    return _m("ci", text=name)


def _cn(x: float) -> ET.Element:
    return _m("cn", text=_num(x))


def _monomial_ml(mono: Monomial, coef: float) -> list[ET.Element]:
    factors: list[ET.Element] = [] if coef == 1.0 else [_cn(coef)]
    for f, v in mono:
        factors.append(_ci(VARIABLES[v]) if f == 0 else _apply(_FUNC_NAME[f], _ci(VARIABLES[v])))
    return factors


def _poly_ml(poly: Mapping[Monomial, float]) -> ET.Element | None:
    """The regressor polynomial as MathML (None for the constant 1)."""
    items = sorted(poly.items())
    if len(items) == 1 and not items[0][0] and items[0][1] == 1.0:
        return None
    parts = []
    for mono, c in items:
        fs = _monomial_ml(mono, c)
        parts.append(fs[0] if len(fs) == 1 else (_cn(1.0) if not fs else _apply("times", *fs)))
    return parts[0] if len(parts) == 1 else _apply("plus", *parts)


def _condition_ml(c: Condition) -> ET.Element:
    tests = [_apply("lt", _apply("abs", _apply("minus", _ci(c.variable), _cn(v))), _cn(c.tol)) for v in c.values]
    test = tests[0] if len(tests) == 1 else _apply("or", *tests)
    return _m("piecewise", _m("piece", _cn(1.0), test), _m("otherwise", _cn(0.0)))


def _data_table(arr: np.ndarray) -> ET.Element:
    rows = arr.reshape(1, -1) if arr.ndim <= 1 else arr.reshape(arr.shape[0], -1)
    return _m("dataTable", text="\n" + ",\n".join(", ".join(_num(x) for x in r) for r in rows) + "\n")


def _uncertainty(bounds: ET.Element) -> ET.Element:
    """DAVE-ML 2.0 ``uncertainty``: an additive normal distribution whose *bounds* are its 1σ."""
    u = ET.Element("uncertainty", {"effect": "additive"})
    pdf = ET.SubElement(u, "normalPDF", {"numSigmas": "1"})
    pdf.append(bounds)
    return u


def _unique_id(name: str, used: set[str]) -> str:
    base = _ID_RE.sub("_", name) or "v"
    if base[0].isdigit():
        base = "v" + base
    out, i = base, 2
    while out in used:
        out, i = f"{base}_{i}", i + 1
    used.add(out)
    return out


def _check_points(model: AeroModel, tables: Sequence[TableTerm], n: int, seed: int
                  ) -> list[tuple[dict[str, float], dict[str, Any]]]:
    """Check-case inputs: random points inside the tables' ranges, one per configuration in turn."""
    rng = np.random.default_rng(seed)
    ranges: dict[str, tuple[float, float]] = {}
    for tt in tables:
        for v, g in tt.dims:
            lo, hi = ranges.get(v, (math.inf, -math.inf))
            ranges[v] = (min(lo, float(g[0])), max(hi, float(g[-1])))
    default = {"alpha": (-0.1, 0.3), "beta": (-0.1, 0.1), "mach": (0.2, 0.6), "V": (80.0, 200.0),
               "qbar": (3000.0, 20000.0), "h": (0.0, 8000.0)}
    configs: list[dict[str, Any]] = [{}]
    for tt in tables:
        for c in tt.conditions:
            for cv in c.values:
                cfg = {c.key: (float(np.rad2deg(cv)) if c.key == "flap_deg" else
                               ("down" if cv >= 0.5 else "up") if c.key == "gear" else float(cv))}
                if cfg not in configs:
                    configs.append(cfg)
    used = sorted(model.required_variables() | {"dF", "dLG", "dpylon"}, key=VAR_INDEX.__getitem__)
    out = []
    for i in range(n):
        meta = dict(configs[i % len(configs)])
        x: dict[str, float] = {}
        for v in used:
            lo, hi = ranges.get(v, default.get(v, (-0.05, 0.05)))
            # a little beyond the ends too: the clamping is part of the model
            x[v] = float(rng.uniform(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))) if hi > lo else lo
        x["dF"] = float(np.deg2rad(meta.get("flap_deg", 0.0)))
        x["dLG"] = 1.0 if meta.get("gear") == "down" else 0.0
        x["dpylon"] = float(meta.get("pylon", 0.0))
        meta.setdefault("flap_deg", float(np.rad2deg(x["dF"])))
        meta.setdefault("gear", "down" if x["dLG"] >= 0.5 else "up")
        meta.setdefault("pylon", x["dpylon"])
        out.append((x, meta))
    return out


def export_daveml(
    model: AeroModel,
    path: str | Path,
    *,
    resample: int = 4,
    check_cases: int = 8,
    seed: int = 0,
    author: str = "aerofit",
    organization: str = "",
    description: str = "",
    fits: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """Write *model* as a DAVE-ML 2.0 (AIAA S-119) file.

    Parameters
    ----------
    model : AeroModel
        Linear-table terms are written exactly; cubic splines are resampled (``resample`` points
        inside each knot interval; see :func:`aerofit.aero.export.tabulate`).
    path : output file (``.dml`` or ``.xml``)
    check_cases : number of ``staticShot`` check cases (aerofit's own evaluation; 0 for none)
    seed : random seed of the check-case inputs
    author, organization, description : ``fileHeader`` content
    fits : the fits stored with the model (a model record's ``fits``, ``{coefficient: fit
        JSON}``): each term's description then says whether it was fitted, held or never
        estimated (:func:`aerofit.aero.export.provenance.term_provenance`), and a fitted term's
        standard errors are written as DAVE-ML ``uncertainty`` (1σ ``normalPDF``, additive):
        in the ``variableDef`` of a constant, in the ``griddedTableDef`` of a linear table (one
        σ per table point, a ``dataTable`` in ``bounds``).  σ total (calibration included) where
        the fit has it, and the description says which.  Without fits, every term not fixed in
        the model is said to be never estimated.

    Returns
    -------
    Path of the written file.
    """
    from .provenance import counts, term_provenance

    path = Path(path)
    tables = tabulate(model, resample)
    prov = term_provenance(model, fits)
    root = ET.Element("DAVEfunc", {"xmlns": DAVEML_NS})
    hdr = ET.SubElement(root, "fileHeader", {"name": model.name})
    ET.SubElement(hdr, "author", {"name": author, **({"org": organization} if organization else {})})
    ET.SubElement(hdr, "creationDate", {"date": _dt.date.today().isoformat()})
    from ... import __version__

    ET.SubElement(hdr, "fileVersion").text = f"aerofit {__version__}"
    desc = (description + "\n" if description else "") + (
        f"Aerodynamic model {model.name!r} exported by aerofit.\n"
        f"aerofit: force_axes={model.force_axes} moment_axes={model.moment_axes}\n"
        "Units SI, angles in radians; nondimensional rates phat = p b/(2V), qhat = q cbar/(2V), rhat = r b/(2V). "
        "Configuration-scoped terms test dF (flap, rad), dLG (gear 0 up / 1 down) or dpylon. "
        "Tables interpolate linearly and hold their end values outside the breakpoints.")
    n_res = sum(t.resampled for t in tables)
    if n_res:
        worst = max(t.max_resample_error for t in tables)
        desc += (f"\n{n_res} cubic-spline terms were resampled onto linear tables (resample={resample}); "
                 f"largest resampling error {worst:.3g}.")
    n = counts(prov)
    desc += (f"\nTerms: {n['fitted']} fitted (with 1-sigma uncertainty), {n['held']} held at given values, "
             f"{n['blended']} blended, {n['not_estimated']} never estimated.")
    empty = [c for c in model.coefficients if not model.terms_of(c)]
    if empty:
        desc += f"\nNo terms (written as 0, never estimated): {', '.join(empty)}."
    ET.SubElement(hdr, "description").text = desc  # S-119 fileHeader: author+, creationDate, fileVersion?, description?

    used_ids: set[str] = set(VARIABLES) | set(model.coefficients)
    inputs = sorted(model.required_variables() | {c.variable for t in tables for c in t.conditions},
                    key=VAR_INDEX.__getitem__)
    for v in inputs:
        vd = ET.SubElement(root, "variableDef", {"name": v, "varID": v, "units": VARIABLE_UNITS[v]})
        ET.SubElement(vd, "description").text = VARIABLE_DESCRIPTIONS[v]
        ET.SubElement(vd, "isInput")

    term_ids: dict[str, str] = {}
    for tt in tables:
        tid = _unique_id(tt.name, used_ids)
        term_ids[tt.name] = tid
        attrs = {"name": tt.name, "varID": tid, "units": "nd"}
        if not tt.dims:
            attrs["initialValue"] = _num(float(tt.values))
        vd = ET.SubElement(root, "variableDef", attrs)
        text = f"{tt.coefficient} term {tt.name!r}, multiplies {tt.regressor}"
        if tt.conditions:
            text += "; applies when " + ", ".join(f"{c.key} in {list(c.values)} ({c.variable})" for c in tt.conditions)
        if tt.resampled:
            text += f"; resampled from a cubic spline (max error {tt.max_resample_error:.3g})"
        pv = prov[tt.name]
        text += f". {pv.describe()}"
        if pv.std is not None and tt.resampled:
            text += " (the σ are the spline's, not written for the resampled table)"
        ET.SubElement(vd, "description").text = f"{text}. {pv.tag()}"
        if pv.std is not None and not tt.dims:
            vd.append(_uncertainty(_m("bounds", text=_num(float(pv.std[0])))))

    axis_of = {"CL": "stability", "CD": "stability", "CY": "body", "CX": "body", "CZ": "body", "Cm": "body",
               "Cl": model.moment_axes, "Cn": model.moment_axes}
    for coef in model.coefficients:
        vd = ET.SubElement(root, "variableDef", {"name": coef, "varID": coef, "units": "nd",
                                                  "axisSystem": axis_of[coef]})
        ET.SubElement(vd, "description").text = COEFFICIENT_DESCRIPTIONS[coef] + (
            "" if model.terms_of(coef) else "; no terms in the model: written as 0, never estimated")
        parts = []
        for tt in tables:
            if tt.coefficient != coef:
                continue
            factors = [_condition_ml(c) for c in tt.conditions] + [_ci(term_ids[tt.name])]
            reg = _poly_ml(tt.poly)
            if reg is not None:
                factors.append(reg)
            parts.append(factors[0] if len(factors) == 1 else _apply("times", *factors))
        if not parts:
            parts = [_cn(0.0)]
        calc = ET.SubElement(vd, "calculation")
        math_el = ET.SubElement(calc, "math", {"xmlns": MATHML_NS})
        math_el.append(parts[0] if len(parts) == 1 else _apply("plus", *parts))
        ET.SubElement(vd, "isOutput")

    bp_ids: dict[tuple[str, tuple[float, ...]], str] = {}
    bp_defs = []
    for tt in tables:
        for v, g in tt.dims:
            k = (v, tuple(float(x) for x in g))
            if k not in bp_ids:
                bp_ids[k] = _unique_id(f"{v}_bp{sum(1 for kk in bp_ids if kk[0] == v) + 1}", used_ids)
                bp_defs.append(k)
    for v, vals in bp_defs:
        bd = ET.SubElement(root, "breakpointDef", {"name": bp_ids[(v, vals)], "bpID": bp_ids[(v, vals)],
                                                   "units": VARIABLE_UNITS[v]})
        ET.SubElement(bd, "bpVals").text = ", ".join(_num(x) for x in vals)
    gt_ids = {}
    for tt in tables:
        if not tt.dims:
            continue
        gid = _unique_id(f"{term_ids[tt.name]}_table", used_ids)
        gt_ids[tt.name] = gid
        gt = ET.SubElement(root, "griddedTableDef", {"name": gid, "gtID": gid, "units": "nd"})
        refs = ET.SubElement(gt, "breakpointRefs")
        for v, g in tt.dims:
            ET.SubElement(refs, "bpRef", {"bpID": bp_ids[(v, tuple(float(x) for x in g))]})
        arr = np.asarray(tt.values, float)
        pv = prov[tt.name]
        if pv.std is not None and not tt.resampled:  # one σ per table point, in the table's order
            gt.append(_uncertainty(_m("bounds", _data_table(np.asarray(pv.std, float).reshape(arr.shape)))))
        gt.append(_data_table(arr))
    for tt in tables:
        if not tt.dims:
            continue
        fn = ET.SubElement(root, "function", {"name": term_ids[tt.name]})
        ET.SubElement(fn, "description").text = f"table of {tt.name}"
        for v, g in tt.dims:
            ET.SubElement(fn, "independentVarRef", {"varID": v, "min": _num(g[0]), "max": _num(g[-1]),
                                                    "extrapolate": "neither"})
        ET.SubElement(fn, "dependentVarRef", {"varID": term_ids[tt.name]})
        fd = ET.SubElement(fn, "functionDefn", {"name": f"{term_ids[tt.name]}_fn"})
        ET.SubElement(fd, "griddedTableRef", {"gtID": gt_ids[tt.name]})

    if check_cases > 0:
        from ._tables import table_model

        flown = table_model(model, resample)
        cd = ET.SubElement(root, "checkData")
        points = _check_points(model, tables, check_cases, seed)
        outs = _evaluate_points(flown, points)
        for i, (x, meta) in enumerate(points):
            shot = ET.SubElement(cd, "staticShot", {"name": f"case{i + 1}"})
            ET.SubElement(shot, "description").text = "configuration " + ", ".join(f"{k}={v}" for k, v in meta.items())
            ci = ET.SubElement(shot, "checkInputs")
            for v in inputs:
                s = ET.SubElement(ci, "signal")
                ET.SubElement(s, "signalName").text = v
                ET.SubElement(s, "signalUnits").text = VARIABLE_UNITS[v]
                ET.SubElement(s, "signalValue").text = _num(x[v])
            out = outs[i]
            co = ET.SubElement(shot, "checkOutputs")
            for coef in model.coefficients:
                s = ET.SubElement(co, "signal")
                ET.SubElement(s, "signalName").text = coef
                ET.SubElement(s, "signalUnits").text = "nd"
                ET.SubElement(s, "signalValue").text = _num(out[coef])
                ET.SubElement(s, "tol").text = "1e-10"
    ET.indent(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _evaluate_points(model: AeroModel, points: Sequence[tuple[Mapping[str, float], Mapping[str, Any]]]
                     ) -> list[dict[str, float]]:
    """Coefficients at each (variables, meta) point, one batched evaluation per configuration."""
    out: list[dict[str, float]] = [{} for _ in points]
    groups: dict[str, list[int]] = {}
    for i, (_, meta) in enumerate(points):
        groups.setdefault(repr(sorted(meta.items(), key=lambda kv: kv[0])), []).append(i)
    for idx in groups.values():
        names = set().union(*(points[i][0] for i in idx))
        x = {k: np.array([float(points[i][0].get(k, 0.0)) for i in idx]) for k in names}
        res = model.evaluate(x, points[idx[0]][1])
        for j, i in enumerate(idx):
            out[i] = {c: float(res[c][j]) for c in model.coefficients}
    return out


# ============================================================================ import
# symbolic value: {(opaque factors, monomial): coefficient}; an opaque factor is
# ("table", varID), ("param", varID) or ("cond", key, values)
Factor = tuple[Any, ...]
Sym = dict[tuple[tuple[Factor, ...], Monomial], float]


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _sym_mul(a: Sym, b: Sym) -> Sym:
    out: Sym = {}
    for (fa, ma), ca in a.items():
        for (fb, mb), cb in b.items():
            k = (tuple(sorted(fa + fb, key=repr)), tuple(sorted(ma + mb)))
            out[k] = out.get(k, 0.0) + ca * cb
    return {k: c for k, c in out.items() if c != 0.0}


def _sym_add(a: Sym, b: Sym, sign: float = 1.0) -> Sym:
    out = dict(a)
    for k, c in b.items():
        out[k] = out.get(k, 0.0) + sign * c
    return {k: c for k, c in out.items() if c != 0.0}


def _sym_const(s: Sym) -> float | None:
    if not s:
        return 0.0
    if set(s) == {((), ())}:
        return s[((), ())]
    return None


class _Reader:
    def __init__(self, root: ET.Element, where: str, variable_map: Mapping[str, str]) -> None:
        self.where = where
        self.vmap = dict(variable_map)
        self.vars: dict[str, ET.Element] = {}
        self.bps: dict[str, np.ndarray] = {}
        self.gts: dict[str, tuple[list[str], np.ndarray]] = {}
        self.funcs: dict[str, tuple[list[tuple[str, np.ndarray]], np.ndarray]] = {}
        #: 1σ of each table point (griddedTableDef uncertainty), by gtID and by function output varID
        self.gt_std: dict[str, np.ndarray] = {}
        self.func_std: dict[str, np.ndarray] = {}
        self.header = root.find("fileHeader")
        for el in root:
            tag = el.tag
            if tag == "variableDef":
                vid = self._attr(el, "varID")
                if vid in self.vars:
                    raise self._err(f"variableDef varID {vid!r} defined twice")
                self.vars[vid] = el
            elif tag == "breakpointDef":
                self.bps[self._attr(el, "bpID")] = self._numbers(el.find("bpVals"), f"breakpointDef {el.get('bpID')!r}")
        for el in root.iter("griddedTableDef"):
            gid = el.get("gtID")
            if gid:
                self.gts[gid] = self._gridded(el)
        for el in root.findall("function"):
            self._function(el)
        self.memo: dict[str, Sym] = {}
        self.stack: list[str] = []

    # -- helpers
    def _err(self, msg: str) -> ImportFileError:
        return ImportFileError(f"{self.where}: {msg}")

    def _attr(self, el: ET.Element, name: str) -> str:
        v = el.get(name)
        if not v:
            raise self._err(f"<{el.tag}> without the required attribute {name!r}")
        return v

    def _numbers(self, el: ET.Element | None, what: str) -> np.ndarray:
        text = "" if el is None else (el.text or "").strip()
        if not text:
            raise self._err(f"{what}: no values")
        try:
            a = np.asarray([float(t) for t in re.split(r"[\s,]+", text) if t], dtype=float)
        except ValueError as exc:
            raise self._err(f"{what}: not a list of numbers ({exc})") from None
        if not np.all(np.isfinite(a)):
            raise self._err(f"{what}: non-finite values")
        return a

    def _gridded(self, el: ET.Element) -> tuple[list[str], np.ndarray]:
        name = el.get("gtID") or el.get("name") or "?"
        refs = el.find("breakpointRefs")
        if refs is None:
            raise self._err(f"griddedTableDef {name!r} has no breakpointRefs")
        ids = [self._attr(r, "bpID") for r in refs.findall("bpRef")]
        for b in ids:
            if b not in self.bps:
                raise self._err(f"griddedTableDef {name!r} refers to an undefined breakpointDef {b!r}")
        data = self._numbers(el.find("dataTable"), f"griddedTableDef {name!r} dataTable")
        shape = tuple(self.bps[b].size for b in ids)
        if data.size != int(np.prod(shape)):
            raise self._err(f"griddedTableDef {name!r}: {data.size} values, breakpoints need {shape} = {int(np.prod(shape))}")
        std = self.uncertainty(el, f"griddedTableDef {name!r}")
        if std is not None:
            if std.size != data.size:
                raise self._err(f"griddedTableDef {name!r}: {std.size} uncertainty bounds for {data.size} table values")
            self.gt_std[name] = std.reshape(shape)
        return ids, data.reshape(shape)

    def uncertainty(self, el: ET.Element, what: str) -> np.ndarray | None:
        """The 1σ of an additive ``normalPDF`` uncertainty of *el* (bounds / numSigmas); None if absent
        or of another kind (logged)."""
        u = el.find("uncertainty")
        if u is None:
            return None
        pdf = u.find("normalPDF")
        if pdf is None or u.get("effect", "additive") != "additive":
            log.info("%s: %s: uncertainty other than an additive normalPDF not read", self.where, what)
            return None
        b = pdf.find("bounds")
        if b is None:
            raise self._err(f"{what}: normalPDF without bounds")
        table = b.find("dataTable")
        vals = self._numbers(table if table is not None else b, f"{what} uncertainty bounds")
        try:
            k = float(pdf.get("numSigmas", "1"))
        except ValueError:
            raise self._err(f"{what}: numSigmas {pdf.get('numSigmas')!r} is not a number") from None
        if not (math.isfinite(k) and k > 0):
            raise self._err(f"{what}: numSigmas must be positive, got {k!r}")
        return np.abs(vals) / k

    def _function(self, fn: ET.Element) -> None:
        name = fn.get("name", "?")
        dep = fn.find("dependentVarRef")
        if dep is None:
            dvp = fn.find("dependentVarPts")
            ivp = fn.findall("independentVarPts")
            if dvp is None or len(ivp) != 1:
                raise self._err(f"function {name!r} has neither dependentVarRef nor a simple 1-D table")
            dv = self._attr(dvp, "varID")
            x = self._numbers(ivp[0], f"function {name!r} independentVarPts")
            y = self._numbers(dvp, f"function {name!r} dependentVarPts")
            if x.size != y.size:
                raise self._err(f"function {name!r}: {x.size} independent and {y.size} dependent points")
            self.funcs[dv] = ([(self._attr(ivp[0], "varID"), x)], y)
            return
        dv = self._attr(dep, "varID")
        ivs = fn.findall("independentVarRef")
        fd = fn.find("functionDefn")
        if fd is None:
            raise self._err(f"function {name!r} has no functionDefn")
        ref = fd.find("griddedTableRef")
        if ref is not None:
            gid = self._attr(ref, "gtID")
            if gid not in self.gts:
                raise self._err(f"function {name!r} refers to an undefined griddedTableDef {gid!r}")
            ids, data = self.gts[gid]
        else:
            gt = fd.find("griddedTableDef")
            if gt is None:
                raise self._err(f"function {name!r}: only gridded tables are supported (no griddedTableRef/Def)")
            gid = gt.get("gtID") or gt.get("name") or "?"
            ids, data = self._gridded(gt)
        if gid in self.gt_std:
            self.func_std[dv] = self.gt_std[gid]
        if len(ivs) != len(ids):
            raise self._err(f"function {name!r}: {len(ivs)} independentVarRef for a {len(ids)}-D table")
        dims = []
        for iv, bid in zip(ivs, ids, strict=True):
            ext = iv.get("extrapolate", "neither")
            if ext != "neither":
                log.warning("%s: function %r extrapolates (%s) in %s; aerofit tables hold end values",
                            self.where, name, ext, iv.get("varID"))
            dims.append((self._attr(iv, "varID"), self.bps[bid]))
        self.funcs[dv] = (dims, data)

    # -- inputs
    def input_variable(self, vid: str) -> tuple[str, float] | None:
        """(aerofit variable, scale to SI) of an input varID, None if not an input."""
        el = self.vars.get(vid)
        if el is None or el.find("calculation") is not None or vid in self.funcs:
            return None
        name = self.vmap.get(vid, vid)
        if name not in VAR_INDEX:
            return None
        units = (el.get("units") or "nd").strip()
        if units in ("nd", "", "ND", "none"):
            return name, 1.0
        try:
            from ...units import to_si

            return name, float(to_si(1.0, units, expect=VARIABLE_UNITS[name] if VARIABLE_UNITS[name] != "nd" else None))
        except (UnitError, AerofitError) as exc:
            raise self._err(f"variableDef {vid!r}: units {units!r} do not fit aerofit variable {name!r} "
                            f"[{VARIABLE_UNITS[name]}]: {exc}") from None

    # -- symbolic evaluation
    def value(self, vid: str) -> Sym:
        if vid in self.memo:
            return self.memo[vid]
        if vid in self.stack:
            raise self._err(f"circular definition: {' -> '.join(self.stack + [vid])}")
        if vid not in self.vars:
            raise self._err(f"<ci>{vid}</ci> refers to no variableDef")
        self.stack.append(vid)
        el = self.vars[vid]
        inp = self.input_variable(vid)
        if inp is not None:  # the file's value x_file = x_SI / scale
            out: Sym = {((), ((0, VAR_INDEX[inp[0]]),)): 1.0 / inp[1]}
        elif vid in self.funcs:
            out = {((("table", vid),), ()): 1.0}
        elif el.find("calculation") is not None:
            calc = el.find("calculation")
            assert calc is not None
            math_el = next((c for c in calc if c.tag == "math"), None)
            if math_el is None or len(math_el) != 1:
                raise self._err(f"variableDef {vid!r}: calculation needs one MathML <math> expression")
            out = self.expr(math_el[0], vid)
        else:
            try:
                iv = float(el.get("initialValue", "0"))
            except ValueError:
                raise self._err(f"variableDef {vid!r}: initialValue {el.get('initialValue')!r} is not a number") from None
            if not math.isfinite(iv):
                raise self._err(f"variableDef {vid!r}: initialValue is not finite")
            out = {((("param", vid),), ()): 1.0}
        self.stack.pop()
        self.memo[vid] = out
        return out

    def expr(self, el: ET.Element, vid: str, depth: int = 0) -> Sym:
        if depth > 200:
            raise self._err(f"variableDef {vid!r}: MathML nested too deeply")
        tag = el.tag
        if tag == "cn":
            try:
                c = float((el.text or "").strip())
            except ValueError:
                raise self._err(f"variableDef {vid!r}: <cn>{el.text}</cn> is not a number") from None
            return {((), ()): c} if c != 0.0 else {}
        if tag == "ci":
            return self.value((el.text or "").strip())
        if tag == "piecewise":
            return self._piecewise(el, vid, depth)
        if tag != "apply" or len(el) == 0:
            raise self._err(f"variableDef {vid!r}: MathML <{tag}> is not supported (cn, ci, apply, piecewise)")
        op, args = el[0].tag, list(el[1:])
        if op in FUNCTIONS:
            if len(args) != 1 or args[0].tag != "ci":
                raise self._err(f"variableDef {vid!r}: <{op}/> is supported only of an input variable")
            inp = self.input_variable((args[0].text or "").strip())
            if inp is None or inp[1] != 1.0:
                raise self._err(f"variableDef {vid!r}: <{op}/> of {args[0].text!r}: must be an SI input variable")
            return {((), ((FUNCTIONS[op], VAR_INDEX[inp[0]]),)): 1.0}
        vals = [self.expr(a, vid, depth + 1) for a in args]
        if op == "plus":
            out: Sym = {}
            for v in vals:
                out = _sym_add(out, v)
            return out
        if op == "minus":
            if len(vals) == 1:
                return {k: -c for k, c in vals[0].items()}
            if len(vals) == 2:
                return _sym_add(vals[0], vals[1], -1.0)
        if op == "times":
            out = {((), ()): 1.0}
            for v in vals:
                out = _sym_mul(out, v)
            return out
        if op == "divide" and len(vals) == 2:
            d = _sym_const(vals[1])
            if d is None or d == 0.0:
                raise self._err(f"variableDef {vid!r}: <divide/> only by a non-zero constant")
            return {k: v / d for k, v in vals[0].items()}
        if op == "power" and len(vals) == 2:
            e = _sym_const(vals[1])
            if e is None or e != int(e) or not 0 <= e <= 6:
                raise self._err(f"variableDef {vid!r}: <power/> only with an integer constant exponent 0..6")
            out = {((), ()): 1.0}
            for _ in range(int(e)):
                out = _sym_mul(out, vals[0])
            return out
        raise self._err(f"variableDef {vid!r}: MathML operator <{op}/> with {len(args)} arguments is not supported")

    def _condition(self, el: ET.Element, vid: str) -> tuple[str, tuple[Any, ...]]:
        """A test written by export_daveml: |x - v| < tol (or an <or/> of such) -> (when key, values)."""
        tests = list(el[1:]) if el.tag == "apply" and len(el) and el[0].tag == "or" else [el]
        key, values = None, []
        for t in tests:
            try:
                assert t.tag == "apply" and t[0].tag == "lt" and t[1][0].tag == "abs"
                diff = t[1][1]
                assert diff[0].tag == "minus" and diff[1].tag == "ci" and diff[2].tag == "cn"
                var = (diff[1].text or "").strip()
                inp = self.input_variable(var)
                assert inp is not None
                x = float(diff[2].text or "") * inp[1]
            except (AssertionError, IndexError, ValueError):
                raise self._err(f"variableDef {vid!r}: piecewise condition not understood; aerofit reads "
                                f"|x - value| < tol on dF, dLG or dpylon") from None
            k = {"dF": "flap_deg", "dLG": "gear", "dpylon": "pylon"}.get(inp[0])
            if k is None or (key is not None and k != key):
                raise self._err(f"variableDef {vid!r}: piecewise condition on {var!r}: only dF, dLG, dpylon")
            key = k
            values.append(round(float(np.rad2deg(x)), 9) if k == "flap_deg" else
                          ("down" if x >= 0.5 else "up") if k == "gear" else x)
        assert key is not None
        return key, tuple(values)

    def _piecewise(self, el: ET.Element, vid: str, depth: int) -> Sym:
        pieces = el.findall("piece")
        other = el.find("otherwise")
        if len(pieces) != 1 or (other is not None and _sym_const(self.expr(other[0], vid, depth + 1)) != 0.0):
            raise self._err(f"variableDef {vid!r}: only piecewise(piece(value, condition), otherwise 0) is supported")
        val = self.expr(pieces[0][0], vid, depth + 1)
        key, values = self._condition(pieces[0][1], vid)
        return _sym_mul(val, {(((("cond", key, values)),), ()): 1.0})


def _parse(path: Path) -> ET.Element:
    import defusedxml
    import defusedxml.ElementTree as DET

    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ImportFileError(f"{path}: cannot read DAVE-ML file: {exc}") from None
    if size > MAX_FILE_BYTES:
        raise ImportFileError(f"{path}: {size} bytes; DAVE-ML files over {MAX_FILE_BYTES} bytes are refused")
    try:
        tree = DET.parse(str(path), forbid_dtd=False, forbid_entities=True, forbid_external=True)
    except defusedxml.DTDForbidden as exc:
        raise ImportFileError(f"{path}: DAVE-ML file has a forbidden DTD ({exc})") from None
    except defusedxml.EntitiesForbidden as exc:
        raise ImportFileError(f"{path}: DAVE-ML file declares XML entities ({exc}); entity declarations are refused "
                              "(entity-expansion and external-entity attacks)") from None
    except defusedxml.ExternalReferenceForbidden as exc:
        raise ImportFileError(f"{path}: DAVE-ML file refers to an external resource ({exc}); refused") from None
    except defusedxml.DefusedXmlException as exc:
        raise ImportFileError(f"{path}: unsafe XML refused ({exc})") from None
    except ET.ParseError as exc:
        raise ImportFileError(f"{path}: not well-formed XML: {exc}") from None
    root = tree.getroot()
    for el in root.iter():
        if isinstance(el.tag, str):
            el.tag = _local(el.tag)
    if root.tag != "DAVEfunc":
        raise ImportFileError(f"{path}: root element is <{root.tag}>, expected <DAVEfunc> (DAVE-ML)")
    return root


def import_daveml(
    path: str | Path,
    *,
    variable_map: Mapping[str, str] | None = None,
    coefficient_map: Mapping[str, str] | None = None,
    force_axes: str | None = None,
    moment_axes: str | None = None,
    verify: bool = True,
    name: str | None = None,
) -> AeroModel:
    """Read a DAVE-ML file into an :class:`AeroModel`.

    Parameters
    ----------
    path : the DAVE-ML file; parsed with defusedxml (entity declarations, external references
        refused: :class:`~aerofit.errors.ImportFileError`).
    variable_map : DAVE-ML input varID -> aerofit variable (default: the same name), e.g.
        ``{"angleOfAttack": "alpha", "mach": "mach"}``.  Units convert to SI (``deg`` -> rad).
    coefficient_map : aerofit coefficient -> DAVE-ML output varID (default: the same name,
        ``CL CD CY Cl Cm Cn`` or ``CX CY CZ Cl Cm Cn``).
    force_axes, moment_axes : override the axes (default: from the file header written by
        :func:`export_daveml`, else the ``axisSystem`` of ``Cl``, else lift_drag / stability).
    verify : evaluate the ``checkData`` static check cases and raise
        :class:`~aerofit.errors.DataError` when an output differs by more than its ``tol``.
    """
    path = Path(path)
    root = _parse(path)
    rd = _Reader(root, str(path), variable_map or {})
    cmap = dict(coefficient_map or {})
    fa, ma = force_axes, moment_axes
    desc = " ".join((d.text or "") for d in root.iter("description"))
    m = _AXES_RE.search(desc)
    if m:
        fa, ma = fa or m.group(1), ma or m.group(2)
    if fa is None:
        fa = "lift_drag" if cmap.get("CL", "CL") in rd.vars else "body"
    if ma is None:
        cl = rd.vars.get(cmap.get("Cl", "Cl"))
        ma = "body" if cl is not None and cl.get("axisSystem") == "body" else "stability"
    probe = AeroModel([], fa, ma)
    terms = []
    used: set[str] = set()
    for coef in probe.coefficients:
        vid = cmap.get(coef, coef)
        if vid not in rd.vars:
            log.info("%s: no output %r; coefficient %s is zero", path, vid, coef)
            continue
        groups: dict[tuple[Factor, ...], dict[Monomial, float]] = {}
        for (factors, mono), c in rd.value(vid).items():
            groups.setdefault(factors, {})[mono] = c
        for factors, poly in groups.items():
            terms.append(_term_from_factors(rd, coef, factors, poly, used))
    header_name = rd.header.get("name") if rd.header is not None else None
    model = AeroModel(terms, fa, ma, name or header_name or path.stem, {"source": {"format": "DAVE-ML", "file": str(path)}})
    if verify:
        _verify(root, model, rd, path, cmap)
    return model


def _term_from_factors(rd: _Reader, coef: str, factors: tuple[Factor, ...], poly: Mapping[Monomial, float],
                       used: set[str]) -> Any:
    tables = [f for f in factors if f[0] == "table"]
    params = [f for f in factors if f[0] == "param"]
    conds = [f for f in factors if f[0] == "cond"]
    if len(tables) > 1:
        raise rd._err(f"output {coef!r}: a product of tables {[t[1] for t in tables]} cannot be one aerofit term")
    scale = 1.0
    for p in params:
        scale *= float(rd.vars[p[1]].get("initialValue", "0"))
    when: dict[str, Any] = {}
    for _, key, values in conds:
        if key in when and set(when[key]) != set(values):
            raise rd._err(f"output {coef!r}: two different conditions on {key!r} in one product")
        when[key] = list(values)
    items = sorted(poly.items())
    if len(items) == 1 and items[0][1] == 1.0:
        reg = _mono_text(items[0][0])
        k = 1.0
    elif len(items) == 1:
        reg, k = _mono_text(items[0][0]), items[0][1]
    else:
        reg = " + ".join(f"{c!r}*{_mono_text(mn)}" if mn else repr(c) for mn, c in items)
        k = 1.0
    label = tables[0][1] if tables else (params[0][1] if params else f"{coef}_const")
    name = label
    i = 2
    while name in used:
        name, i = f"{label}_{i}", i + 1
    used.add(name)
    # the σ scale as the values: a table's σ by every constant factor; a constant's own σ by the others
    others = scale if tables else math.prod(float(rd.vars[p[1]].get("initialValue", "0")) for p in params[1:])
    info = _provenance_info(rd, tables[0][1] if tables else (params[0][1] if params else None),
                            bool(tables), abs(others * k))
    if tables:
        dims, data = rd.funcs[tables[0][1]]
        if len(dims) > 2:
            raise rd._err(f"table {tables[0][1]!r} has {len(dims)} dimensions; aerofit terms have at most two")
        spline = {}
        for ivid, bp in dims:
            inp = rd.input_variable(ivid)
            if inp is None:
                raise rd._err(f"table {tables[0][1]!r}: independent variable {ivid!r} is not an aerofit input "
                              f"(map it with variable_map)")
            spline[inp[0]] = {"knots": [float(x) * inp[1] for x in bp], "degree": 1}
        if len(spline) != len(dims):
            raise rd._err(f"table {tables[0][1]!r}: the same variable twice")
        value: Any = [float(x) * scale * k for x in np.asarray(data).ravel()] if (scale * k != 1.0) else \
            [float(x) for x in np.asarray(data).ravel()]
        return make_term(name, coef, reg, spline=spline, value=value, when=when or None, info=info)
    return make_term(name, coef, reg, value=scale * k, when=when or None, info=info)


def _provenance_info(rd: _Reader, vid: str | None, table: bool, scale: float) -> dict[str, Any] | None:
    """``{"provenance": {...}}`` for a term read from *vid*: the status the file's description tags
    (written by :func:`export_daveml`) and the 1σ of its ``uncertainty`` (scaled as the values are)."""
    from .provenance import parse_tag

    if vid is None or vid not in rd.vars:
        return None
    el = rd.vars[vid]
    tag = parse_tag(el.findtext("description") or "")
    std = rd.func_std.get(vid) if table else rd.uncertainty(el, f"variableDef {vid!r}")
    if not tag and std is None:
        return None
    pv: dict[str, Any] = {"status": tag.get("status", "fitted"), "source": f"as read from {Path(rd.where).name}"}
    if std is not None:
        flat = [float(x) * scale for x in np.asarray(std).ravel()]
        pv["std"] = flat[0] if not table else flat
        pv["std_kind"] = tag.get("std_kind", "std")
    return {"provenance": pv}


def _mono_text(mono: Monomial) -> str:
    if not mono:
        return "1"
    return "*".join(VARIABLES[v] if f == 0 else f"{_FUNC_NAME[f]}({VARIABLES[v]})" for f, v in mono)


def _verify(root: ET.Element, model: AeroModel, rd: _Reader, path: Path, cmap: Mapping[str, str]) -> None:
    cd = root.find("checkData")
    if cd is None:
        return
    shots = cd.findall("staticShot")
    points: list[tuple[dict[str, float], dict[str, Any]]] = []
    for shot in shots:
        x: dict[str, float] = {}
        for s in shot.iterfind("checkInputs/signal"):
            sig = (s.findtext("signalName") or s.findtext("varID") or "").strip()
            inp = rd.input_variable(sig) if sig in rd.vars else None
            if inp is None:
                continue
            try:
                x[inp[0]] = float(s.findtext("signalValue") or "nan") * inp[1]
            except ValueError:
                raise ImportFileError(f"{path}: check case {shot.get('name', '?')!r}: signal {sig!r} value is not a "
                                      f"number") from None
        for v in VARIABLES:
            x.setdefault(v, 0.0)
        meta = {"flap_deg": float(np.rad2deg(x["dF"])), "gear": "down" if x["dLG"] >= 0.5 else "up",
                "pylon": float(x["dpylon"])}
        points.append((x, meta))
    outs = _evaluate_points(model, points)
    for shot, out in zip(shots, outs, strict=True):
        sname = shot.get("name", "?")
        for s in shot.iterfind("checkOutputs/signal"):
            sig = (s.findtext("signalName") or s.findtext("varID") or "").strip()
            coef = next((c for c in model.coefficients if cmap.get(c, c) == sig), None)
            if coef is None:
                continue
            try:
                want = float(s.findtext("signalValue") or "nan")
                tol = float(s.findtext("tol") or "1e-6")
            except ValueError:
                raise ImportFileError(f"{path}: check case {sname!r}: output {sig!r} value or tol is not a number") from None
            got = out[coef]
            if not abs(got - want) <= tol * max(1.0, abs(want)):
                raise DataError(f"{path}: check case {sname!r}: {sig} = {got!r} from the imported model, "
                                f"file says {want!r} (tol {tol:g})")
