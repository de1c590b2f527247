"""Exports carry the fits' standard errors and say what was fitted (aero.export.provenance).

Known answers: a Cm model fitted here by equation error (a linear table in α, Cm_q, Cm_δe) with
one term held (fixed in the model) and a CL term no fit covers.  The σ written must equal the
fit's own ``std`` (repr, so exactly), or its ``std_total`` where the fit JSON carries one (the
field names EquationErrorResult.to_dict writes when the calibration was propagated); the held
and the never-estimated terms must be marked and carry no σ.  Every file is parsed with
defusedxml.
"""

from __future__ import annotations

import copy
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import defusedxml.ElementTree as DET
import numpy as np
import pytest

from aerofit.aero import AeroModel, make_term
from aerofit.aero.export import export_daveml, import_daveml
from aerofit.aero.export.jsbsim import export_jsbsim
from aerofit.aero.export.provenance import term_provenance
from aerofit.cli import main
from aerofit.estimate import EquationError
from aerofit.estimate.equation_error.regression import ManeuverData

NS = {"d": "http://daveml.org/2010/DAVEML"}
TAB = ["Cm_tab[alpha=0]", "Cm_tab[alpha=0.05]", "Cm_tab[alpha=0.1]"]


def _model() -> AeroModel:
    return AeroModel([
        make_term("Cm_tab", "Cm", "1", spline={"alpha": {"knots": [0.0, 0.05, 0.1], "degree": 1}},
                  value=[0.0, 0.0, 0.0]),
        make_term("Cm_q", "Cm", "qhat"),
        make_term("Cm_de", "Cm", "de"),
        make_term("Cm_dH", "Cm", "dH", value=-0.9, fixed=True),
        make_term("CL_0", "CL", "1", value=0.3),
    ], name="prov")


@pytest.fixture(scope="module")
def fitted() -> tuple[AeroModel, dict[str, Any]]:
    """The Cm fit (truth: table 0.05, 0.01, -0.04 at α = 0, 0.05, 0.1; Cm_q -12; Cm_δe -1.1) and
    its JSON, as a model record stores it."""
    rng = np.random.default_rng(3)
    data = []
    for k in range(3):
        t = np.arange(0.0, 10.0, 0.02)
        alpha = 0.05 + 0.045 * np.sin(0.9 * t + k)
        qhat = 0.002 * np.cos(1.7 * t + 2 * k)
        de = 0.03 * np.sign(np.sin(0.6 * t + k))
        dH = np.full(t.size, 0.01)
        tab = np.interp(alpha, [0.0, 0.05, 0.1], [0.05, 0.01, -0.04])
        cm = tab - 12.0 * qhat - 1.1 * de - 0.9 * dH + 0.002 * rng.standard_normal(t.size)
        data.append(ManeuverData({"alpha": alpha, "qhat": qhat, "de": de, "dH": dH}, cm, {}, f"m{k}", t))
    r = EquationError().fit(_model(), "Cm", data, group="G-lon")
    return r.model, {"Cm": json.loads(json.dumps(r.to_dict()))}


def _with_total(fits: dict[str, Any]) -> dict[str, Any]:
    """The fits as they are with the calibration propagated: std_total = √(std² + std_calibration²)."""
    out = copy.deepcopy(fits)
    for p in out["Cm"]["parameters"].values():
        if not p["fixed"]:
            p["std_calibration"] = 0.5 * p["std"]
            p["std_total"] = float(np.hypot(p["std"], p["std_calibration"]))
    return out


def _vardef(root: ET.Element, vid: str) -> ET.Element:
    return next(v for v in root.findall("d:variableDef", NS) if v.get("varID") == vid)


def _table_sigma(root: ET.Element, term: str) -> list[float]:
    gt = next(g for g in root.findall("d:griddedTableDef", NS) if g.get("gtID") == f"{term}_table")
    pdf = gt.find("d:uncertainty/d:normalPDF", NS)
    assert pdf is not None and pdf.get("numSigmas") == "1" and gt.find("d:uncertainty", NS).get("effect") == "additive"
    # S-119 order: breakpointRefs, uncertainty, dataTable
    assert [c.tag.split("}")[1] for c in gt] == ["breakpointRefs", "uncertainty", "dataTable"]
    return [float(x) for x in re.split(r"[\s,]+", pdf.find("d:bounds/d:dataTable", NS).text.strip())]


@pytest.mark.parametrize("total", [False, True])
def test_daveml_writes_each_fitted_sigma_and_marks_the_rest(tmp_path: Path, fitted, total: bool) -> None:
    model, fits = fitted
    fits = _with_total(fits) if total else fits
    key = "std_total" if total else "std"
    par = fits["Cm"]["parameters"]
    root = DET.parse(str(export_daveml(model, tmp_path / "m.dml", fits=fits))).getroot()
    for name in ("Cm_q", "Cm_de"):
        vd = _vardef(root, name)
        assert [c.tag.split("}")[1] for c in vd][-1] == "uncertainty"  # the last child of a variableDef
        unc = vd.find("d:uncertainty", NS)
        assert unc.get("effect") == "additive" and unc.find("d:normalPDF", NS).get("numSigmas") == "1"
        assert float(unc.find("d:normalPDF/d:bounds", NS).text) == par[name][key]  # repr: exact
        text = vd.find("d:description", NS).text
        assert "fitted (equation_error on group G-lon)" in text and f"aerofit: status=fitted std_kind={key}" in text
        assert ("σ total, the calibration's uncertainty included" in text) == total
    assert _table_sigma(root, "Cm_tab") == [par[n][key] for n in TAB]
    for name, said in (("Cm_dH", "held at its given value"), ("CL_0", "never estimated")):
        vd = _vardef(root, name)
        assert vd.find("d:uncertainty", NS) is None and said in vd.find("d:description", NS).text
    hdr = root.find("d:fileHeader/d:description", NS).text
    assert "Terms: 3 fitted (with 1-sigma uncertainty), 1 held at given values, 0 blended, 1 never estimated." in hdr
    # the file still reads back, its check cases verified, and the σ come with it
    back = import_daveml(tmp_path / "m.dml")
    got = {t.name: t.info.get("provenance") for t in back.terms}
    assert got["Cm_q"]["std"] == par["Cm_q"][key] and got["Cm_q"]["std_kind"] == key
    assert got["Cm_tab"]["std"] == [par[n][key] for n in TAB]
    assert got["Cm_dH"]["status"] == "held" and got["CL_0"]["status"] == "not_estimated" and "std" not in got["CL_0"]
    # and a re-export of the imported model writes the same σ and marks
    again = DET.parse(str(export_daveml(back, tmp_path / "again.dml"))).getroot()
    assert float(_vardef(again, "Cm_q").find("d:uncertainty/d:normalPDF/d:bounds", NS).text) == par["Cm_q"][key]
    assert _table_sigma(again, "Cm_tab") == [par[n][key] for n in TAB]
    assert "held at its given value" in _vardef(again, "Cm_dH").find("d:description", NS).text


def test_without_fits_nothing_is_said_to_be_fitted(tmp_path: Path, fitted) -> None:
    model, _ = fitted
    root = DET.parse(str(export_daveml(model, tmp_path / "m.dml"))).getroot()
    assert root.find(".//d:uncertainty", NS) is None
    for name in ("Cm_tab", "Cm_q", "Cm_de", "CL_0"):
        assert "never estimated (no fit stored with the model covers it)" in _vardef(root, name).find(
            "d:description", NS).text
    # a coefficient without terms is said to be written as 0
    assert "no terms in the model: written as 0, never estimated" in _vardef(root, "CD").find("d:description", NS).text


def _comments_before_functions(path: Path) -> dict[str, str]:
    """{function name: the XML comment just before it} (parsed with defusedxml, comments kept)."""
    parser = DET.DefusedXMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = DET.parse(str(path), parser=parser).getroot()
    out, last = {}, None
    for el in root:
        if el.tag is ET.Comment:
            last = el.text
        else:
            if el.tag == "function" and last is not None:
                out[el.get("name")] = last
            last = None
    return out


def test_jsbsim_marks_and_comments_each_term(tmp_path: Path, fitted) -> None:
    model, fits = fitted
    fits = _with_total(fits)
    par = fits["Cm"]["parameters"]
    path = export_jsbsim(model, tmp_path / "aero.xml", fits=fits)
    com = _comments_before_functions(path)
    q = com["aero/coefficient/Cm_q"]
    assert "Cm_q: fitted (equation_error on group G-lon)" in q and f"{par['Cm_q']['std_total']:.6g}" in q
    assert "σ total, the calibration's uncertainty included" in q
    tab = com["aero/coefficient/Cm_tab"]
    assert "sigma per table point" in tab and all(f"{par[n]['std_total']:.6g}" in tab for n in TAB)
    assert "Cm_dH: held at its given value" in com["aero/coefficient/Cm_dH"]
    assert "CL_0: never estimated" in com["aero/coefficient/CL_0"]
    assert "CD: no terms in the model: written as 0, never estimated" in com["aero/coefficient/CD"]
    root = DET.parse(str(path)).getroot()
    desc = {f.get("name"): f.findtext("description") for f in root.iter("function")}
    assert desc["aero/coefficient/Cm_q"].endswith("[fitted]") and desc["aero/coefficient/CL_0"].endswith("[not_estimated]")
    assert desc["aero/coefficient/Cm_dH"].endswith("[held]")


def test_export_command_json_says_what_was_fitted(tmp_path: Path, fitted) -> None:
    model, fits = fitted
    rec = tmp_path / "record.json"  # a model record's payload: the model with its fits
    rec.write_text(json.dumps({"model": model.to_dict(), "fits": fits}))
    js = tmp_path / "export.json"
    assert main(["--db", str(tmp_path / "nodb"), "-q", "export", "--format", "daveml", "--model", str(rec),
                 "--out", str(tmp_path / "m.dml"), "--allow-empty", "--json", str(js)]) == 0
    res = json.loads(js.read_text())
    par = fits["Cm"]["parameters"]
    assert res["terms"]["Cm_q"] == {"coefficient": "Cm", "status": "fitted", "std": par["Cm_q"]["std"],
                                    "std_kind": "std", "source": "equation_error on group G-lon"}
    assert res["terms"]["Cm_tab"]["std"] == [par[n]["std"] for n in TAB]
    assert res["terms"]["Cm_dH"]["status"] == "held" and res["terms"]["CL_0"]["status"] == "not_estimated"
    assert (res["n_fitted_terms"], res["n_held_terms"], res["n_never_estimated_terms"]) == (3, 1, 1)
    assert term_provenance(model, fits)["Cm_q"].std_kind == "std"


def test_a_blended_model_says_which_terms_hold_identified_values() -> None:
    """The blend of the S-3B baseline with the truth's lateral-directional moments identified:
    a blended term with identified terms in it is ``blended``, one without is the baseline's."""
    from dataclasses import replace

    from aerofit.aero.blend import blend
    from aerofit.campaign import s3b

    d = np.pi / 180
    truth = s3b.truth_model()
    env = {"alpha": [-2 * d, 12 * d], "mach": [0.23, 0.6]}
    ident = AeroModel([replace(t, info={**t.info, "envelope": env}) for t in truth.terms
                       if not t.fixed and t.coefficient in ("Cl", "Cn")], truth.force_axes, truth.moment_axes, "ident")
    prov = term_provenance(blend(s3b.baseline_model(), ident, {"alpha": 2 * d, "mach": 0.04}).model)
    assert prov["Cl_da"].status == "blended" and "identified Cl_da inside the envelope" in prov["Cl_da"].source
    assert prov["CL_basic"].status == "held" and "the baseline's CL_basic" in prov["CL_basic"].source
    assert all(p.std is None for p in prov.values())
    assert {p.status for k, p in prov.items() if k.startswith(("CL", "CD", "CY", "Cm"))} == {"held"}
