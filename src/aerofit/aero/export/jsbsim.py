"""JSBSim aerodynamics XML export.

:func:`export_jsbsim` writes an ``<aerodynamics>`` document a JSBSim aircraft includes with
``<aerodynamics file="..."/>`` (or pastes).  Layout, in JSBSim's evaluation order:

1. ``<property>`` declarations of the inputs JSBSim does not define itself (stabilizer, tabs,
   pylons: set them from your flight-control system);
2. pre-functions ``aero/aerofit/<var>`` for the derived inputs: nondimensional rates
   (JSBSim's aero rates times b/(2V) or c̄/(2V) from ``metrics/bw-ft``, ``metrics/cbarw-ft`` and
   ``velocities/vt-fps``), stability-axis rates,
   δa = (δa_left − δa_right)/2, V, q̄, h in SI;
3. one pre-function per term, ``aero/coefficient/<term>`` = [configuration test] × table ×
   regressor — linear ``<table>`` lookups on ``aero/alpha-rad``, ``velocities/mach``,
   ``fcs/...`` that hold their end values, as aerofit tables do;
4. one pre-function per coefficient, ``aero/coefficient/<C>`` = Σ terms;
5. the six ``<axis>`` elements: force = q̄ S C, moment = q̄ S {b, c̄} C.

Forces: ``frame="wind"`` (default) uses JSBSim's DRAG/SIDE/LIFT wind axes and rotates aerofit's
stability-axis drag and body side force by β exactly (D_w = D cos β − Y sin β,
Y_w = Y cos β + D sin β); ``frame="stability"`` uses ``<axis name="X|Y|Z" frame="STABILITY">``
(JSBSim's stability-axis convention: X holds the drag, Z the lift).  A body-axis model is written
on X/Y/Z body axes.  Moments: ROLL/PITCH/YAW, ``frame="STABILITY"`` when the model's moments are
stability-axis.  Moments are about JSBSim's AERORP; put it at the model's reference point.

Configuration scopes: ``flap_deg`` tests ``fcs/flap-pos-deg`` (within 0.5°), ``gear`` tests
``gear/gear-pos-norm`` (≥ 0.5 down), ``pylon`` the declared ``aero/aerofit/pylon``.

References
----------
JSBSim reference manual, "Aerodynamics" and "Functions"; FGAerodynamics.cpp (axis frames).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ...errors import ModelSpecError
from ..expr import FUNCTIONS, Monomial
from ..model import VARIABLES, AeroModel
from ._tables import COEFFICIENT_DESCRIPTIONS, TableTerm, tabulate

_FUNC_NAME = {code: name for name, code in FUNCTIONS.items()}
_PROP_RE = re.compile(r"[^A-Za-z0-9_\-]")
FT = 0.3048
PSF = 47.88025898033584  # Pa per lbf/ft²

#: JSBSim property of each aerofit variable that JSBSim has directly.
DEFAULT_PROPERTIES: dict[str, str] = {
    "alpha": "aero/alpha-rad",
    "beta": "aero/beta-rad",
    "mach": "velocities/mach",
    "de": "fcs/elevator-pos-rad",
    "dr": "fcs/rudder-pos-rad",
    "dsp": "fcs/spoiler-pos-rad",
    "dF": "fcs/flap-pos-rad",
    "dLG": "gear/gear-pos-norm",
}
#: Inputs JSBSim does not define: declared (value 0) so the file loads; drive them from the FCS.
DECLARED_PROPERTIES: dict[str, str] = {
    "dH": "fcs/stabilizer-pos-rad",
    "det": "fcs/elevator-tab-pos-rad",
    "dtr": "fcs/rudder-tab-pos-rad",
    "dpylon": "aero/aerofit/pylon",
}


def _el(tag: str, *children: ET.Element, text: str | None = None, **attrs: str) -> ET.Element:
    e = ET.Element(tag, attrs)
    if text is not None:
        e.text = text
    e.extend(children)
    return e


def _prop(p: str) -> ET.Element:
    return _el("property", text=p)


def _val(x: float) -> ET.Element:
    return _el("value", text=repr(float(x)))


def _product(*xs: ET.Element) -> ET.Element:
    return xs[0] if len(xs) == 1 else _el("product", *xs)


def _sum(*xs: ET.Element) -> ET.Element:
    if not xs:
        return _val(0.0)
    return xs[0] if len(xs) == 1 else _el("sum", *xs)


def _half_over_v(length: str) -> ET.Element:
    """length/(2V) from metrics and vt-fps.  Not aero/bi2vel or aero/ci2vel: FGAerodynamics updates
    those after its pre-functions run, so they would lag one frame."""
    return _el("quotient", _prop(length),
               _el("max", _product(_val(2.0), _prop("velocities/vt-fps")), _val(1e-6)))


def _derived(v: str) -> ET.Element:
    """JSBSim function body of a derived aerofit variable."""
    p, q, r = (_prop(f"velocities/{x}-aero-rad_sec") for x in "pqr")
    bi2v = _half_over_v("metrics/bw-ft")
    if v == "phat":
        return _product(p, bi2v)
    if v == "qhat":
        return _product(q, _half_over_v("metrics/cbarw-ft"))
    if v == "rhat":
        return _product(r, bi2v)
    if v == "pshat":
        return _product(bi2v, _sum(_product(p, _el("cos", _prop("aero/alpha-rad"))),
                                   _product(r, _el("sin", _prop("aero/alpha-rad")))))
    if v == "rshat":
        return _product(bi2v, _el("difference", _product(r, _el("cos", _prop("aero/alpha-rad"))),
                                  _product(p, _el("sin", _prop("aero/alpha-rad")))))
    if v == "adothat":
        return _product(_prop("aero/alphadot-rad_sec"), _half_over_v("metrics/cbarw-ft"))
    if v == "bdothat":
        return _product(_prop("aero/betadot-rad_sec"), bi2v)
    if v == "da":
        return _product(_val(0.5), _el("difference", _prop("fcs/left-aileron-pos-rad"), _prop("fcs/right-aileron-pos-rad")))
    if v == "V":
        return _product(_prop("velocities/vt-fps"), _val(FT))
    if v == "qbar":
        return _product(_prop("aero/qbar-psf"), _val(PSF))
    if v == "h":
        return _product(_prop("atmosphere/pressure-altitude"), _val(FT))
    if v in ("p", "q", "r"):  # the rates the normalised ones above are made of
        return _prop(f"velocities/{v}-aero-rad_sec")
    raise ModelSpecError(f"no JSBSim property for aerofit variable {v!r}; give one in properties={{{v!r}: ...}}")


def _comment(text: str) -> str:
    """*text* as XML comment content (no ``--``, padded)."""
    return " " + re.sub(r"-(?=-)", "- ", text) + " "


def _prop_name(name: str, used: set[str]) -> str:
    base = _PROP_RE.sub("_", name)
    out, i = base, 2
    while out in used:
        out, i = f"{base}_{i}", i + 1
    used.add(out)
    return out


def _table(tt: TableTerm, src: Mapping[str, str]) -> ET.Element:
    tab = ET.Element("table")
    lookups = ("row", "column")
    for (v, _), lk in zip(tt.dims, lookups, strict=False):
        tab.append(_el("independentVar", text=src[v], lookup=lk))
    vals = np.asarray(tt.values, float)
    if len(tt.dims) == 1:
        rows = [f"{g!r:>24} {y!r:>24}" for g, y in zip(map(float, tt.dims[0][1]), map(float, vals), strict=True)]
    else:
        g0, g1 = tt.dims[0][1], tt.dims[1][1]
        rows = [" " * 25 + " ".join(f"{float(x)!r:>24}" for x in g1)]
        rows += [f"{float(g0[i])!r:>24} " + " ".join(f"{float(y)!r:>24}" for y in vals[i]) for i in range(g0.size)]
    tab.append(_el("tableData", text="\n" + "\n".join(rows) + "\n"))
    return tab


def _monomial(mono: Monomial, coef: float, src: Mapping[str, str]) -> list[ET.Element]:
    fs: list[ET.Element] = [] if coef == 1.0 else [_val(coef)]
    for f, v in mono:
        atom = _prop(src[VARIABLES[v]])
        fs.append(atom if f == 0 else _el(_FUNC_NAME[f], atom))
    return fs


def _condition(tt: TableTerm) -> list[ET.Element]:
    out = []
    for c in tt.conditions:
        if c.key == "flap_deg":
            prop, vals, tol = "fcs/flap-pos-deg", [float(np.rad2deg(v)) for v in c.values], 0.5
        elif c.key == "gear":
            prop, vals, tol = "gear/gear-pos-norm", list(c.values), c.tol
        else:
            prop, vals, tol = "aero/aerofit/pylon", list(c.values), c.tol
        tests = [_el("lt", _el("abs", _el("difference", _prop(prop), _val(v))), _val(tol)) for v in vals]
        test = tests[0] if len(tests) == 1 else _el("or", *tests)
        out.append(_el("ifthen", test, _val(1.0), _val(0.0)))
    return out


def export_jsbsim(
    model: AeroModel,
    path: str | Path,
    *,
    frame: Literal["wind", "stability"] = "wind",
    properties: Mapping[str, str] | None = None,
    resample: int = 4,
    name: str | None = None,
    fits: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """Write *model* as a JSBSim ``<aerodynamics>`` XML file (see the module docstring).

    Parameters
    ----------
    model : AeroModel (cubic splines are resampled onto linear tables, ``resample`` per interval)
    path : output file
    frame : "wind" (DRAG/SIDE/LIFT) or "stability" (X/Y/Z frame="STABILITY") for a lift/drag model
    properties : aerofit variable -> JSBSim property, overriding :data:`DEFAULT_PROPERTIES` (and the
        derived definitions, e.g. ``{"da": "fcs/aileron-pos-rad"}``)
    name : the aerodynamics element's name attribute
    fits : the fits stored with the model (``{coefficient: fit JSON}``, a model record's
        ``fits``): each term function is preceded by an XML comment saying whether it was
        fitted (with its 1σ, σ total where the fit has it), held or never estimated
        (:func:`aerofit.aero.export.provenance.term_provenance`), and its description ends
        with the status; JSBSim has no uncertainty element, so the σ are comments only

    Returns
    -------
    Path of the written file.  The aircraft's ``<metrics>`` must give the model's S, b and c̄.
    """
    if frame not in ("wind", "stability"):
        raise ModelSpecError(f"frame must be 'wind' or 'stability', got {frame!r}")
    from .provenance import counts, term_provenance

    path = Path(path)
    tables = tabulate(model, resample)
    prov = term_provenance(model, fits)
    user = dict(properties or {})
    for k in user:
        if k not in VARIABLES:
            raise ModelSpecError(f"properties: {k!r} is not an aerofit variable; known: {', '.join(VARIABLES)}")
    needed = sorted(model.required_variables(), key=VARIABLES.index)
    root = ET.Element("aerodynamics", {"name": name or model.name})
    root.append(ET.Comment(
        f" aerofit export of model {model.name!r} (force axes {model.force_axes}, moment axes {model.moment_axes}). "
        "Coefficient = sum of term functions aero/coefficient/<term>; tables clamp at their ends. "))
    n = counts(prov)
    empty = [c for c in model.coefficients if not model.terms_of(c)]
    root.append(ET.Comment(_comment(
        f"terms: {n['fitted']} fitted (1-sigma in the comment before each), {n['held']} held at given values, "
        f"{n['blended']} blended, {n['not_estimated']} never estimated"
        + (f"; no terms, written as 0 and never estimated: {', '.join(empty)}" if empty else ""))))
    src: dict[str, str] = {}
    declared = []
    for v in needed:
        if v in user:
            src[v] = user[v]
        elif v in DEFAULT_PROPERTIES:
            src[v] = DEFAULT_PROPERTIES[v]
        elif v in DECLARED_PROPERTIES:
            src[v] = DECLARED_PROPERTIES[v]
            declared.append(src[v])
    if any(c.key == "pylon" for t in tables for c in t.conditions) and "aero/aerofit/pylon" not in declared:
        declared.append("aero/aerofit/pylon")
    for p in declared:
        root.append(_el("property", text=p, value="0"))
    for v in needed:
        if v not in src:
            src[v] = f"aero/aerofit/{v}"
            fn = _el("function", _derived(v), name=src[v])
            fn.insert(0, _el("description", text=f"aerofit variable {v}"))
            root.append(fn)

    used: set[str] = set(model.coefficients)
    term_prop: dict[str, str] = {}
    for tt in tables:
        pname = f"aero/coefficient/{_prop_name(tt.name, used)}"
        term_prop[tt.name] = pname
        factors = _condition(tt)
        factors.append(_table(tt, src) if tt.dims else _val(float(tt.values)))
        monos = sorted(tt.poly.items())
        if len(monos) == 1:
            factors += _monomial(*monos[0], src)
        else:
            factors.append(_sum(*[_product(*(_monomial(m, c, src) or [_val(1.0)])) for m, c in monos]))
        desc = f"{tt.coefficient} term {tt.name}: x {tt.regressor}"
        if tt.resampled:
            desc += f" (cubic spline resampled, max error {tt.max_resample_error:.3g})"
        pv = prov[tt.name]
        desc += f" [{pv.status}]"
        note = f"{tt.name}: {pv.describe()}"
        if pv.std is not None and pv.std.size > 1:
            note += "; sigma per table point (C order, as the table): " + ", ".join(f"{x:.6g}" for x in pv.std)
        if pv.std is not None and tt.resampled:
            note += " (the spline's knot values; the table is resampled from them)"
        root.append(ET.Comment(_comment(note)))
        root.append(_el("function", _el("description", text=desc), _product(*factors), name=pname))
    for coef in model.coefficients:
        parts = [_prop(term_prop[t.name]) for t in tables if t.coefficient == coef]
        if not parts:
            root.append(ET.Comment(_comment(f"{coef}: no terms in the model: written as 0, never estimated")))
        root.append(_el("function", _el("description", text=COEFFICIENT_DESCRIPTIONS[coef]), _sum(*parts),
                        name=f"aero/coefficient/{coef}"))

    def C(c: str) -> ET.Element:
        return _prop(f"aero/coefficient/{c}")

    qs = [_prop("aero/qbar-psf"), _prop("metrics/Sw-sqft")]

    def axis(ax: str, body: ET.Element, fname: str, fr: str | None = None) -> None:
        a = _el("axis", name=ax, **({"frame": fr} if fr else {}))
        a.append(_el("function", _el("description", text=fname), _product(*[_prop(p.text or "") for p in qs], body),
                     name=f"aero/force/{fname}" if ax in ("DRAG", "SIDE", "LIFT", "X", "Y", "Z") else f"aero/moment/{fname}"))
        root.append(a)

    if model.force_axes == "lift_drag":
        if frame == "wind":
            sb, cb = (_el(f, _prop("aero/beta-rad")) for f in ("sin", "cos"))
            axis("DRAG", _el("difference", _product(C("CD"), cb), _product(C("CY"), sb)), "drag_wind")
            sb, cb = (_el(f, _prop("aero/beta-rad")) for f in ("sin", "cos"))
            axis("SIDE", _sum(_product(C("CY"), cb), _product(C("CD"), sb)), "side_wind")
            axis("LIFT", C("CL"), "lift")
        else:
            axis("X", C("CD"), "drag_stability", "STABILITY")
            axis("Y", C("CY"), "side_stability", "STABILITY")
            axis("Z", C("CL"), "lift_stability", "STABILITY")
    else:
        axis("X", C("CX"), "x_body")
        axis("Y", C("CY"), "y_body")
        axis("Z", C("CZ"), "z_body")
    mf = "STABILITY" if model.moment_axes == "stability" else None
    axis("ROLL", _product(_prop("metrics/bw-ft"), C("Cl")), "roll", mf)
    axis("PITCH", _product(_prop("metrics/cbarw-ft"), C("Cm")), "pitch", mf)
    axis("YAW", _product(_prop("metrics/bw-ft"), C("Cn")), "yaw", mf)
    ET.indent(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


def write_jsbsim_aircraft(
    model: AeroModel,
    aircraft: object,
    directory: str | Path,
    name: str = "aerofit_aircraft",
    *,
    fuel_mass: float = 0.0,
    frame: Literal["wind", "stability"] = "wind",
    properties: Mapping[str, str] | None = None,
    resample: int = 4,
    fits: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """A minimal, loadable JSBSim aircraft (no engines, three plain ground contacts) flying *model*.

    Writes ``directory/aircraft/<name>/<name>.xml`` (metrics, mass balance from the aerofit
    :class:`~aerofit.aircraft.Aircraft` at *fuel_mass*, AERORP at the reference point) and the
    aerodynamics file beside it; returns the aircraft directory's parent (JSBSim root).
    Structural frame = body frame with x and z reversed (JSBSim: x aft, z up).  *fits* as
    :func:`export_jsbsim`'s.
    """
    from ...aircraft import Aircraft

    if not isinstance(aircraft, Aircraft):
        raise ModelSpecError(f"aircraft must be an aerofit Aircraft, got {type(aircraft).__name__}")
    root_dir = Path(directory)
    ac_dir = root_dir / "aircraft" / name
    ac_dir.mkdir(parents=True, exist_ok=True)
    export_jsbsim(model, ac_dir / "aero.xml", frame=frame, properties=properties, resample=resample, fits=fits)
    g = aircraft.geometry
    mp = aircraft.mass.properties(fuel_mass)
    cg = np.asarray(mp.cg, float).reshape(3)

    def loc(nm: str | None, xyz: np.ndarray) -> ET.Element:
        e = ET.Element("location", {"unit": "M", **({"name": nm} if nm else {})})
        for ax, val in zip("xyz", (-xyz[0], xyz[1], -xyz[2]), strict=True):
            ET.SubElement(e, ax).text = repr(float(val))
        return e

    fdm = ET.Element("fdm_config", {"name": name, "version": "2.0", "release": "BETA"})
    hdr = ET.SubElement(fdm, "fileheader")
    ET.SubElement(hdr, "author").text = "aerofit"
    ET.SubElement(hdr, "description").text = f"{aircraft.name} with aerofit model {model.name!r}"
    met = ET.SubElement(fdm, "metrics")
    ET.SubElement(met, "wingarea", {"unit": "M2"}).text = repr(g.S)
    ET.SubElement(met, "wingspan", {"unit": "M"}).text = repr(g.b)
    ET.SubElement(met, "chord", {"unit": "M"}).text = repr(g.cbar)
    ref = np.asarray(g.ref_point, float)
    met.append(loc("AERORP", ref))
    met.append(loc("EYEPOINT", ref))
    met.append(loc("VRP", np.zeros(3)))
    mb = ET.SubElement(fdm, "mass_balance")
    # JSBSim builds its tensor as [[ixx, -ixy, ixz], ..] and uses Ixz = -J13 (FGMassBalance::Load,
    # ::Run), so its file's ixz is minus aerofit's Ixz = ∫ x z dm (x z products: same in body and
    # structural axes, both flipped)
    for k, val in (("ixx", mp.Ixx), ("iyy", mp.Iyy), ("izz", mp.Izz), ("ixz", -np.asarray(mp.Ixz))):
        ET.SubElement(mb, k, {"unit": "KG*M2"}).text = repr(float(np.asarray(val)))
    ET.SubElement(mb, "emptywt", {"unit": "KG"}).text = repr(float(np.asarray(mp.mass)))
    mb.append(loc("CG", cg))
    # JSBSim needs ground contacts to load; three stiff BOGEY contacts under the CG
    gr = ET.SubElement(fdm, "ground_reactions")
    mass = float(np.asarray(mp.mass))
    legs = (("NOSE", 0.3 * g.b, 0.0), ("LEFT_MAIN", -0.05 * g.b, -0.15 * g.b), ("RIGHT_MAIN", -0.05 * g.b, 0.15 * g.b))
    for nm, dx, dy in legs:
        c = ET.SubElement(gr, "contact", {"type": "BOGEY", "name": nm})
        c.append(loc(None, cg + np.array([dx, dy, 2.0])))
        for k, val in (("static_friction", 0.8), ("dynamic_friction", 0.5), ("rolling_friction", 0.02)):
            ET.SubElement(c, k).text = repr(val)
        ET.SubElement(c, "spring_coeff", {"unit": "N/M"}).text = repr(10.0 * mass * 9.81)
        ET.SubElement(c, "damping_coeff", {"unit": "N/M/SEC"}).text = repr(2.0 * mass)
        ET.SubElement(c, "max_steer", {"unit": "DEG"}).text = "0"
        ET.SubElement(c, "brake_group").text = "NONE"
        ET.SubElement(c, "retractable").text = "0"
    ET.SubElement(fdm, "aerodynamics", {"file": "aero"})
    ET.indent(fdm)
    ET.ElementTree(fdm).write(ac_dir / f"{name}.xml", encoding="utf-8", xml_declaration=True)
    return root_dir
