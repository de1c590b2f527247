"""The report of one analysis group (``aerofit report --group``), read without a browser.

Database: ``grouped_db`` of tests/report/conftest.py: the cruise group ``CCGU-lat`` (lat125,
lat175; fit-ee, fit-oe, validated) and the takeoff group ``TO-lat`` (low150; an increment fit
with the cruise fit frozen, truth 0; validated but not flyable, below the simulator's envelope).
"""

from __future__ import annotations

import math

import pytest
from conftest import build_report
from htmltree import Node, document, section


def _table(sec: Node, title: str) -> list[list[str]]:
    for t in sec.iter("table"):
        if t.find("caption").text.startswith(title):
            return t.rows()
    raise AssertionError(f"no table {title!r}")


def _labels(doc: Node, key: str) -> list[str]:
    return [s.attrs["aria-label"] for s in section(doc, key).iter("svg")]


@pytest.fixture(scope="module")
def reports(grouped_db, tmp_path_factory):
    out = tmp_path_factory.mktemp("group_reports")
    return {g: document(build_report(grouped_db, out / f"{g or 'all'}.html", group=g))
            for g in (None, "CCGU-lat", "TO-lat")}


def test_the_whole_report_holds_both_groups(reports):
    doc = reports[None]
    assert {r[0] for r in _table(section(doc, "campaign"), "Analysis groups")[1:]} == {"CCGU-lat", "TO-lat"}
    assert {r[0] for r in _table(section(doc, "fits"), "Fit statistics")[1:]} == {"CCGU-lat", "TO-lat"}
    assert sorted(_labels(doc, "validation")) == [f"{m} validation" for m in ("lat125", "lat175", "low150")]


def test_a_group_report_holds_that_group_and_no_other(reports, grouped_db):
    from aerofit.store import Database

    doc = reports["CCGU-lat"]
    assert doc.find("h1").text == "aerofit report: t, group CCGU-lat"
    camp = section(doc, "campaign")
    assert [r[0] for r in _table(camp, "Analysis groups")[1:]] == ["CCGU-lat"]
    assert sorted(r[0] for r in _table(camp, "Maneuvers")[1:]) == ["lat125", "lat175"]
    assert {r[0] for r in _table(section(doc, "fits"), "Fit statistics")[1:]} == {"CCGU-lat"}
    assert _labels(doc, "derivatives") == [f"{c} derivatives on CCGU-lat" for c in ("CY", "Cl", "Cn")]
    assert sorted(_labels(doc, "validation")) == ["lat125 validation", "lat175 validation"]
    body = doc.find("body").text
    assert "TO-lat" not in body and "low150" not in body  # nothing of the other group, nor its left-out maneuver
    # the first page scores the group's maneuvers alone: the mean of their stored axis F
    with Database.open(grouped_db / "db") as db:
        run = db.runs("validate")[-1].id
        stored = {m: db.load_result(run, f"validate/{m}") for m in ("lat125", "lat175")}
    rows = {r[0]: r for r in doc.find("table", id="overview-validation").rows()[1:]}
    assert rows["all"][2] == "2" and rows["held out"][2] == "1"  # the whole database's "all" has 3
    for label, mids in (("all", ("lat125", "lat175")), ("held out", ("lat175",))):
        for i, model in enumerate(("baseline", "updated")):
            F = sum(stored[m]["models"][model]["axis_F"] for m in mids) / len(mids)
            shown = float(rows[label][3].split(" → ")[i].split(" ")[0])
            assert math.isclose(shown, F, rel_tol=1e-3), (label, model, shown, F)


def test_the_report_of_an_increment_group(reports, grouped_db):
    """TO-lat: its increment fit only (dCn_beta_TO, truth 0), its maneuver's validation (not
    flown: the left-out list says why), nothing of the cruise group's maneuvers."""
    doc = reports["TO-lat"]
    assert [r[:3] for r in _table(section(doc, "fits"), "Fit statistics")[1:]] == [["TO-lat", "takeoff", "Cn"]]
    (head, *rows), = [t.rows() for t in section(doc, "parameters").iter("table")]
    assert [r[0] for r in rows] == ["dCn_beta_TO"]
    from aerofit import numformat as nf
    from aerofit.store import Database

    with Database.open(grouped_db / "db") as db:
        p = db.load_result(db.runs("fit-ee")[-1].id, "equation_error/TO-lat/Cn")["parameters"]["dCn_beta_TO"]
    assert rows[0][1] == nf.estimate(p["value"], p["std"])[0]
    assert abs(p["value"]) < 0.01 * 0.1  # 1 % of Cn_beta (0.1, the truth): no flap effect in the data
    assert _labels(doc, "validation") == ["low150 validation"]
    assert _labels(doc, "derivatives") == ["Cn derivatives on TO-lat"]
    left = [li.text for li in doc.find("div", id="overview-left-out").iter("li")]
    assert any("low150" in i and "altitude outside envelope" in i for i in left), left
    body = doc.find("body").text
    assert "lat125" not in body and "lat175" not in body and "CCGU-lat" not in body


def test_an_unknown_group_is_an_error_naming_the_groups(grouped_db, tmp_path):
    from aerofit.errors import NotFoundError

    with pytest.raises(NotFoundError, match="CCGU-lat"):
        build_report(grouped_db, tmp_path / "r.html", group="CCGU-lon")
    assert not (tmp_path / "r.html").exists()


def test_cli_report_group(grouped_db, tmp_path, capsys):
    from aerofit.cli import main

    with pytest.raises(SystemExit):
        main(["report", "--help"])
    assert "--group NAME" in capsys.readouterr().out
    out = tmp_path / "g.html"
    assert main(["--db", str(grouped_db / "db"), "-q", "report", "--model", "ee-oe", "--baseline",
                 str(grouped_db / "baseline.toml"), "--group", "TO-lat", "--out", str(out)]) == 0
    doc = document(out)
    assert doc.find("h1").text == "aerofit report: ee-oe, group TO-lat"
    assert sorted(r[0] for r in _table(section(doc, "campaign"), "Maneuvers")[1:]) == ["low150"]
