"""The report built from a database, read without a browser (the HTML parsed as a reader reads it).

Database: tests/report/conftest.py (fit-ee and fit-oe run by hand through aerofit.cli.main; a copy
with the validation stage's run added).
"""

from __future__ import annotations

import re

from conftest import FIT_EE, FIT_OE, FIXED, NOT_FLOWN, build_report
from htmltree import Node, parse

E_NOTATION = re.compile(r"\d[eE][-+]?\d")


def _document(path) -> Node:
    doc, errors = parse(path.read_text(encoding="utf-8"))
    assert not errors, errors[:5]
    return doc


def _section(doc: Node, key: str) -> Node:
    sec = doc.find("section", id=key)
    assert sec is not None, f"no section {key!r}"
    return sec


def test_fits_run_by_hand_are_reported(manual_db, tmp_path):
    """After `aerofit fit-ee` and `aerofit fit-oe` (runs of stages fit-ee / fit-oe, no `aerofit run`)
    the report shows both fits, and does not say that their stages were not run."""
    doc = _document(build_report(manual_db, tmp_path / "r.html"))
    for key in ("fits", "parameters", "derivatives", "output_error"):
        assert "not run" not in _section(doc, key).text, key
    params = _section(doc, "parameters").text
    assert all(n in params for n in FIT_EE), [n for n in FIT_EE if n not in params]
    oe = _section(doc, "output_error")
    assert all(n in oe.text for n in FIT_OE) and "fit-oe on CCGU-lat" in oe.text
    assert "fit-ee" in _section(doc, "fits").text  # the fit statistics name their source
    # nothing validated yet: the first page says so instead of scoring anything
    assert "Not validated" in _section(doc, "overview").text
    assert "not run" in _section(doc, "validation").text


def test_first_section_answers_is_the_new_model_better(validated_report):
    doc = _document(validated_report)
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
    doc = _document(validated_report)
    params = _section(doc, "parameters")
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
        for t in _section(doc, key).iter("table"):
            for r in t.rows():
                assert not any(E_NOTATION.search(c) for c in r), (key, r)


def test_figures_are_inline_svg_with_drawn_paths(validated_report):
    doc = _document(validated_report)
    figures = {}
    for key in ("derivatives", "output_error", "validation"):
        sec = _section(doc, key)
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
    doc = _document(validated_report)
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
