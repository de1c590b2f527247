"""The report built from a database, read without a browser (the HTML parsed as a reader reads it).

Database: tests/report/conftest.py (fit-ee and fit-oe run by hand through aerofit.cli.main; a copy
with the validation stage's run added).
"""

from __future__ import annotations

import re

import numpy as np
from conftest import FIT_EE, FIT_OE, FIXED, NOT_FLOWN, build_report
from htmltree import document, section

E_NOTATION = re.compile(r"\d[eE][-+]?\d")


def test_fits_run_by_hand_are_reported(manual_db, tmp_path):
    """After `aerofit fit-ee` and `aerofit fit-oe` (runs of stages fit-ee / fit-oe, no `aerofit run`)
    the report shows both fits, and does not say that their stages were not run."""
    doc = document(build_report(manual_db, tmp_path / "r.html"))
    for key in ("fits", "parameters", "derivatives", "output_error"):
        assert "not run" not in section(doc, key).text, key
    params = section(doc, "parameters").text
    assert all(n in params for n in FIT_EE), [n for n in FIT_EE if n not in params]
    oe = section(doc, "output_error")
    assert all(n in oe.text for n in FIT_OE) and "fit-oe on CCGU-lat" in oe.text
    assert "fit-ee" in section(doc, "fits").text  # the fit statistics name their source
    # nothing validated yet: the first page says so instead of scoring anything
    assert "Not validated" in section(doc, "overview").text
    assert "not run" in section(doc, "validation").text


def test_first_section_answers_is_the_new_model_better(validated_report):
    doc = document(validated_report)
    first = next(doc.find("body").iter("section"))
    assert first.attrs["id"] == "overview"
    val = first.find("table", id="overview-validation")
    assert val is not None
    rows = val.rows()
    assert rows[0][:3] == ["maneuvers", "axis", "n"]
    assert {(r[0], r[1]) for r in rows[1:]} == {("held out", "lateral-directional"), ("all", "lateral-directional")}
    held = next(r for r in rows[1:] if r[0] == "held out")
    F_orig, F_upd = (float(x) for x in re.findall(r"[\d.]+", held[3])[:2])
    assert F_upd > F_orig  # the updated model (Cn_beta, Cn_r corrected) flies the held-out maneuver better
    assert "better than the original" in first.find("p").text and "Qualification checks passed" in first.text
    # the largest changes to the baseline, with their σ: the two corrected directional derivatives lead
    changes = first.find("table", id="overview-changes").rows()
    assert changes[0][:4] == ["derivative", "where", "baseline", "identified ± σ"]
    assert {r[0] for r in changes[1:5]} == {"∂Cn/∂β", "∂Cn/∂r̂ₛ"} and all("±" in r[3] for r in changes[1:])
    assert all(r[-1] == "OE" for r in changes[1:5])  # set by output error
    # what was left out, and why: the maneuver the simulator could not fly
    left = first.find("div", id="overview-left-out")
    items = [li.text for li in left.iter("li")]
    assert any("low150" in i and "altitude outside envelope" in i for i in items), items


def test_tables_show_only_what_was_estimated_to_the_digits_of_its_sigma(validated_report):
    doc = document(validated_report)
    params = section(doc, "parameters")
    tables = list(params.iter("table"))
    assert [t.find("caption").text.split(" ")[0] for t in tables] == ["CY", "Cl", "Cn"]  # per coefficient
    shown = set()
    for t in tables:
        head, *rows = t.rows()
        assert head[:2] == ["parameter", "estimate ± σ"]
        for r in rows:
            shown.add(r[0])
            assert re.fullmatch(r"-?\d+(\.\d+)? ± \d+(\.\d+)?( ×10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)?", r[1]), r[1]
    assert shown == set(FIT_EE)  # neither the held term nor the increment of a configuration not flown
    assert FIXED not in params.text and NOT_FLOWN not in params.text
    assert "1 held fixed" in params.text and "1 without data" in params.text  # counted where folded
    for key in ("overview", "parameters", "output_error", "fits"):
        for t in section(doc, key).iter("table"):
            for r in t.rows():
                assert not any(E_NOTATION.search(c) for c in r), (key, r)


def test_figures_are_inline_svg_with_drawn_paths(validated_report):
    doc = document(validated_report)
    figures = {}
    for key in ("derivatives", "output_error", "validation"):
        sec = section(doc, key)
        assert not list(sec.iter("img")), key  # vector graphics only
        svgs = list(sec.iter("svg"))
        assert svgs and all("report-figure" in s.classes() for s in svgs), key
        for s in svgs:
            paths = [p for p in s.iter("path") if p.attrs.get("d", "").strip()]
            assert len(paths) > 10, (key, s.attrs.get("aria-label"))
        figures[key] = svgs
    assert [s.attrs["aria-label"] for s in figures["derivatives"]] == [f"{c} derivatives on CCGU-lat" for c in ("CY", "Cl", "Cn")]
    # every validated maneuver, each a small multiple
    assert sorted(s.attrs["aria-label"] for s in figures["validation"]) == [
        f"{m} validation" for m in ("lat125", "lat175", "low150")]
    ids = [n.attrs["id"] for n in doc.iter() if "id" in n.attrs]
    assert len(ids) == len(set(ids))  # several SVGs in one page share no id (their clip paths stay their own)


def test_every_figure_can_be_opened_enlarged_without_anything_external(validated_report):
    """Each figure is a focusable target of the page's own script (no script or style from
    elsewhere), with an id a link ``#enlarge=ID`` can name; one dialog holds the enlarged one."""
    doc = document(validated_report)
    figures = list(doc.iter("figure"))
    assert len(figures) >= 6
    ids = [f.attrs.get("id", "") for f in figures]
    assert all(ids) and len(set(ids)) == len(ids)
    assert all("zoomable" in f.classes() and f.attrs.get("tabindex") == "0" for f in figures)
    assert all(f.find("svg") is not None and "report-figure" in f.find("svg").classes() for f in figures)
    dialogs = list(doc.iter("dialog"))
    assert [d.attrs.get("id") for d in dialogs] == ["figure-zoom"]
    assert "open" not in dialogs[0].attrs  # closed until asked
    scripts = list(doc.iter("script"))
    assert scripts and not any("src" in s.attrs for s in scripts)  # inline only
    code = "".join(s.text for s in scripts)
    assert "showModal" in code and "#enlarge=" in code and "http" not in code
    assert not list(doc.iter("link")) and not any(n.attrs.get("src", "").startswith(("http", "//"))
                                                  for n in doc.iter())


def test_derivative_figures_show_the_output_error_correction(validated_db, tmp_path, monkeypatch):
    """`fit-oe --each -e Cn_beta -e Cn_r` corrected Cn_beta and Cn_r at each Mach point (one
    maneuver each): the Cn figure draws, beside the equation-error curves, the corrected model's
    ∂Cn/∂β and ∂Cn/∂r̂ₛ at each Mach: the fit's value plus the stored correction, with the stored
    correction's σ (those derivatives involve no other parameter), near the truth the data were
    made with (tests/estimate/test_output_error.py: 0.1 and −0.15); CY and Cl have none."""
    from test_output_error import TRUTH

    import aerofit.report.figures as figures
    from aerofit.store import Database

    drawn: list[tuple[str, list]] = []
    real = figures.derivatives_vs_alpha

    def capture(panels, title=""):
        drawn.append((title, panels))
        return real(panels, title)

    monkeypatch.setattr(figures, "derivatives_vs_alpha", capture)
    doc = document(build_report(validated_db, tmp_path / "r.html"))
    with Database.open(validated_db / "db") as db:
        oe_run = db.runs("fit-oe")[-1].id
        avg = db.load_result(oe_run, "output_error/CCGU-lat/mach_average")
        ee = db.load_result(db.runs("fit-ee")[-1].id, "equation_error/CCGU-lat/Cn")["parameters"]
    by = {t.split(" ")[0]: p for t, p in drawn}
    assert set(by) == {"CY", "Cl", "Cn"}
    for c in ("CY", "Cl"):
        assert all(cv["oe"] is None for p in by[c] for cv in p["curves"]), c
    panels = {p["label"]: p for p in by["Cn"]}
    assert {lab for lab, p in panels.items() if any(cv["oe"] is not None for cv in p["curves"])} == {"∂Cn/∂β",
                                                                                                  "∂Cn/∂r̂ₛ"}
    assert len(avg["mach"]) == 2
    for lab, name in (("∂Cn/∂β", "Cn_beta"), ("∂Cn/∂r̂ₛ", "Cn_r")):
        p = avg["parameters"][name]
        for i, m in enumerate(avg["mach"]):
            cv = next(cv for cv in panels[lab]["curves"] if abs(cv["mach"] - m) < 0.015)
            std = p["std_total"][i] if p.get("std_total") and p["std_total"][i] is not None else p["std"][i]
            np.testing.assert_allclose(cv["oe"]["value"], ee[name]["value"] + p["increment"][i], rtol=1e-6)
            np.testing.assert_allclose(cv["oe"]["std"], std, rtol=1e-6)
            np.testing.assert_allclose(cv["value"], ee[name]["value"], rtol=1e-6)  # the EE curve beside it
            assert abs(cv["oe"]["value"][0] - TRUTH[name][2]) < 0.05 * abs(TRUTH[name][2]), (name, m)
    svg = next(s for s in section(doc, "derivatives").iter("svg") if s.attrs["aria-label"].startswith("Cn "))
    gids = {g.attrs["id"].split("-", 1)[1] for g in svg.iter("g") if "-oe-" in g.attrs.get("id", "")}
    assert {"oe-0-0", "oe-0-1", "oe-band-0-0", "oe-band-0-1"} <= gids  # drawn, with bands
    fig = next(f for f in section(doc, "derivatives").iter("figure") if f.find("svg") is svg)
    assert "∂Cn/∂β, ∂Cn/∂r̂ₛ corrected by output error at M 0.38, 0.53 (fit-oe on CCGU-lat" in fig.find("figcaption").text
