"""The report stage draws the validation's own flights (no maneuver flown twice), and draws the
same figures as the report that flies them again.

Database: ``validated_db`` of tests/report/conftest.py, copied; the validate stage run again in
the workspace the report stage then uses, as ``aerofit run`` does.
"""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from conftest import build_report


def _validation_svgs(path) -> dict[str, str]:
    text = path.read_text(encoding="utf-8")
    sec = re.search(r'<section id="validation">(.*?)</section>', text, re.S)[1]
    return {re.search(r'aria-label="([^"]+)"', s)[1]: s for s in re.findall(r"<svg.*?</svg>", sec, re.S)}


@pytest.fixture
def workspace_db(validated_db, tmp_path):
    shutil.copytree(validated_db / "db", tmp_path / "db")
    shutil.copy(validated_db / "baseline.toml", tmp_path / "baseline.toml")
    return tmp_path


def test_the_report_stage_draws_the_validations_flights(workspace_db, monkeypatch):
    import aerofit.validate.compare as compare
    from aerofit.aero.model import AeroModel
    from aerofit.store import Database
    from aerofit.workflow.options import ValidateStageOptions
    from aerofit.workflow.stages import report, validate
    from aerofit.workflow.workspace import Workspace

    flown_again = build_report(workspace_db, workspace_db / "flown.html")  # no flights given: flies each maneuver
    baseline = AeroModel.from_toml(workspace_db / "baseline.toml")
    with Database.open(workspace_db / "db") as db:
        ws = Workspace(db, "t", quiet=True, recompute=frozenset({"validate"}))
        rec = validate.run(ws, baseline, ValidateStageOptions(holdout_types=("aileron_doublet",)), model="ee-oe")
        assert not rec.reused
        flights = report.validation_flights(ws)
        assert flights is not None and flights[0] == rec.run_id
        assert set(flights[1]) == {"lat125", "lat175", "low150"}

        def no_flying(*args, **kwargs):
            raise AssertionError("the report flew a maneuver the validation had flown")

        monkeypatch.setattr(compare, "fly_maneuver", no_flying)
        out = report.run(ws, baseline, workspace_db / "reused.html", model="ee-oe")
    reused = _validation_svgs(workspace_db / "reused.html")
    assert str(workspace_db / "reused.html") == out.summary["report"]
    again = _validation_svgs(flown_again)
    assert sorted(reused) == ["lat125 validation", "lat175 validation", "low150 validation"]
    assert reused == again  # the same figures, to the byte


def test_flights_of_another_validation_run_are_not_drawn(workspace_db):
    """Flights of a run that is not the newest validation are ignored: the report flies."""
    from aerofit.aero.model import AeroModel
    from aerofit.store import Database
    from aerofit.validate.compare import FlownManeuver
    from aerofit.workflow import load_model_record
    from aerofit.workflow.report import build_report_from_db

    with Database.open(workspace_db / "db") as db:
        mid = "lat125"
        t = np.asarray(db.maneuver(mid).data.t)
        wrong = {lab: FlownManeuver(mid, lab, True, "", t, {c: np.zeros(t.size) for c in ("p", "r", "phi", "beta",
                                                                                         "ay")})
                 for lab in ("baseline", "updated")}
        kw = {"campaign": "t", "baseline": AeroModel.from_toml(workspace_db / "baseline.toml"),
              "updated": load_model_record(db, "ee-oe")}
        run = db.runs("validate")[-1].id
        build_report_from_db(db, workspace_db / "other.html", flights=("validate-not-this-one", {mid: wrong}), **kw)
        build_report_from_db(db, workspace_db / "this.html", flights=(run, {mid: wrong}), **kw)
    flown = _validation_svgs(build_report(workspace_db, workspace_db / "flown.html"))
    assert _validation_svgs(workspace_db / "other.html") == flown
    this = _validation_svgs(workspace_db / "this.html")
    assert this[f"{mid} validation"] != flown[f"{mid} validation"]  # the given flights are what is drawn
    assert this["lat175 validation"] == flown["lat175 validation"]  # maneuvers not given are flown
