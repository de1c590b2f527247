"""The report's tolerance-shaded validation overlays, equation-error time histories and
calibration per block, read without a browser (the HTML parsed; numbers against the stored results).

Database: tests/report/conftest.py.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import CALIBRATION, build_report
from htmltree import Node, document


def _figures(doc: Node, key: str) -> list[tuple[Node, str]]:
    sec = doc.find("section", id=key)
    assert sec is not None and "not run" not in sec.text, key
    out = []
    for fig in sec.iter("figure"):
        svg = fig.find("svg")
        assert svg is not None and "report-figure" in svg.classes(), key  # inline SVG, no raster
        assert len([p for p in svg.iter("path") if p.attrs.get("d", "").strip()]) > 10, svg.attrs.get("aria-label")
        out.append((svg, fig.find("figcaption").text))
    return out


def _drawn_group(svg: Node, suffix: str) -> Node | None:
    """The SVG group whose (prefixed) id ends in *suffix*, if it holds a drawn path."""
    for g in svg.iter("g"):
        if g.attrs.get("id", "").endswith(suffix) and any(p.attrs.get("d", "").strip() for p in g.iter("path")):
            return g
    return None


def test_validation_overlays_shade_the_part60_tolerance(validated_report, validated_db):
    from aerofit.store import Database
    from aerofit.validate.qualification import qualify

    figs = {svg.attrs["aria-label"].split()[0]: (svg, cap) for svg, cap in _figures(document(validated_report),
                                                                                      "validation")}
    assert set(figs) == {"lat125", "lat175", "low150"}
    with Database.open(validated_db / "db") as db:
        run = db.runs("validate")[-1].id
        for mid, (svg, caption) in figs.items():
            stored = db.load_result(run, f"validate/{mid}")
            crits = {(c["test"], k["channel"]): k["tolerance"] for r in stored["models"].values()
                     for c in r["checks"] for k in c["criteria"] if "channel" in k}
            if not crits:  # not flown (low150): the tolerance as qualification.py gives it for the flight record
                m = db.maneuver(mid)
                flight = {c: np.asarray(m.data[c], float) for c in ("p", "r") if c in m.data}
                crits = {(c.test, k["channel"]): k["tolerance"]
                         for c in qualify(stored["maneuver_type"], np.asarray(m.data.t), flight, flight)
                         for k in c.criteria}
            assert crits, mid
            expected = {"rudder_doublet": {("2.d.6", "r")}, "aileron_doublet": {("2.d.2", "p")}}[stored["maneuver_type"]]
            assert set(crits) == expected, (mid, crits)
            for (test, ch), tol in crits.items():
                shown = re.search(rf"{re.escape(test)} {ch} ±([\d.]+) deg/s", caption)
                assert shown, (mid, caption)
                assert float(shown[1]) == pytest.approx(tol, rel=5e-3), (mid, ch)  # the stored tolerance
                assert _drawn_group(svg, f"-tolerance-{ch}") is not None, (mid, ch)  # the band is drawn
            # channels no check compares are not shaded
            assert not [g for g in svg.iter("g") if "-tolerance-" in g.attrs.get("id", "")
                        and not any(g.attrs["id"].endswith(f"-tolerance-{ch}") for _, ch in crits)]


def test_equation_error_fits_drawn_per_maneuver_with_residuals(validated_report, validated_db):
    from aerofit.store import Database

    figs = _figures(document(validated_report), "ee_histories")
    with Database.open(validated_db / "db") as db:
        run = db.runs("fit-ee")[-1].id
        stored = {c: db.load_result(run, f"equation_error/CCGU-lat/{c}") for c in ("CY", "Cl", "Cn")}
    def worst(c: str) -> str:  # the fit's maneuver with the lowest stored F: the one drawn
        return min(stored[c]["maneuvers"], key=lambda m: stored[c]["fit_by_maneuver"][m]["F"])

    expected = [f"{c} fit {worst(c)} on CCGU-lat" for c in ("CY", "Cl", "Cn")]
    assert [svg.attrs["aria-label"] for svg, _ in figs] == expected  # every fit, in order
    for svg, caption in figs:
        c, _, mid = svg.attrs["aria-label"].split()[:3]
        texts = [t.text for t in svg.iter("text")]
        assert "residual" in texts and c in texts, texts  # two panels: the coefficient, and its residual
        F_stored, F_drawn = (float(x) for x in re.search(r"F stored ([\d.]+) %, drawn ([\d.]+) %", caption).groups())
        assert F_stored == round(stored[c]["fit_by_maneuver"][mid]["F"], 2)
        assert abs(F_drawn - F_stored) < 0.02, (c, mid)  # redrawn from the stored model: the fit's own curves


@pytest.fixture(scope="module")
def calibrated_report(calibrated_db, tmp_path_factory):
    return build_report(calibrated_db, tmp_path_factory.mktemp("cal") / "r.html")


def test_calibration_per_block_with_sigma(calibrated_report, calibrated_db):
    from aerofit import numformat as nf
    from aerofit.store import Database

    doc = document(calibrated_report)
    sec = doc.find("section", id="calibration")
    with Database.open(calibrated_db / "db") as db:
        records = {r.block: r.payload for r in db.calibrations(run_id=db.runs("calibrate")[-1].id)}
    assert set(records) == set(CALIBRATION)
    for block, payload in records.items():
        table = sec.find("table", id=f"calibration-{block}")
        assert table is not None, block
        head, *rows = table.rows()
        assert head == ["parameter", "unit", "estimate ± σ", "|value|/σ"]
        shown = {r[0]: r for r in rows}
        listed = {n for n in payload["parameters"] if not n.startswith("vn0")}  # initial states counted, not listed
        assert set(shown) == listed, block
        for n in listed:
            p = payload["parameters"][n]
            assert shown[n][1] == p["unit"] and shown[n][2] == nf.estimate(p["value"], p["std"])[0], (block, n)
            assert "±" in shown[n][2] or block == "B3"
    assert "1 initial states" in sec.text and "NOT applied" in sec.text  # B3 failed, and says so
    (svg, caption), = _figures(doc, "calibration")
    assert svg.attrs["aria-label"] == "calibration estimates per block" and "± 2σ" in caption
    texts = {t.text.strip() for t in svg.iter("text")}
    # a panel per sensor parameter of the converged blocks, each with those blocks (not B3, not per-maneuver ones)
    assert {"b_p [rad/s]", "b_q [rad/s]", "b_r [rad/s]", "k_alpha [1]", "b_alpha [rad]"} <= texts, texts
    assert {"B1", "B2"} <= texts and "B3" not in texts and not any("[lat125]" in t for t in texts)
