"""The README's Python quickstart (a doctest) and the short path it uses: read_maneuver,
fit_equation_error, EquationErrorResult.conf_int, and preprocess's messages."""

from __future__ import annotations

import doctest
import json
from pathlib import Path

import pytest

import aerofit
from aerofit.errors import AerofitError

ROOT = Path(__file__).resolve().parents[2]
QS = ROOT / "examples" / "quickstart"


@pytest.fixture(scope="module")
def fits() -> dict:
    m = aerofit.read_maneuver(QS / "elevator_3211.csv", QS / "mapping.toml")
    return aerofit.fit_equation_error(QS / "model.toml", [m], QS / "aircraft.toml")


def test_readme_doctest(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # the example's paths are relative to the repository root
    res = doctest.testfile(str(ROOT / "README.md"), module_relative=False, optionflags=doctest.ELLIPSIS)
    assert res.attempted >= 1
    assert res.failed == 0


def test_example_files_small() -> None:
    assert sum(p.stat().st_size for p in QS.iterdir() if p.is_file()) < 300_000


def test_fit_recovers_truth(fits: dict) -> None:
    truth = json.loads((QS / "truth.json").read_text())["derivatives"]
    cm = fits["Cm"]
    assert cm.success
    assert cm.value("Cm_de") == pytest.approx(truth["Cm_de"], rel=0.03)
    assert fits["CL"].value("CL_alpha") == pytest.approx(truth["CL_alpha"], rel=0.15)
    lo, hi = cm.conf_int()["Cm_de"]
    assert lo < cm.value("Cm_de") < hi
    assert hi - lo == pytest.approx(2 * 1.959964 * cm.stderr("Cm_de"), rel=1e-6)
    lo99, hi99 = cm.conf_int(0.99)["Cm_de"]
    assert lo99 < lo and hi < hi99
    assert set(cm.conf_int()) == set(cm.names)
    with pytest.raises(AerofitError, match="level"):
        cm.conf_int(1.5)


def test_read_maneuver_is_si_with_metadata() -> None:
    m = aerofit.read_maneuver(QS / "elevator_3211.csv", QS / "mapping.toml", metadata={"block": "X"})
    assert isinstance(m, aerofit.Maneuver)
    assert m.id == "B1-03-elevator_3211" and m.meta.configuration == "CCGU" and m.meta.block == "X"
    assert m.data.channel("alpha_vane").unit == "rad"
    assert abs(m.data["alpha_vane"]).max() < 0.5


def test_preprocess_accepts_imported_file_and_names_missing_aircraft() -> None:
    from aerofit.preprocess import preprocess
    from aerofit.store.importers import read_file

    imp = read_file(QS / "elevator_3211.csv", QS / "mapping.toml")
    with pytest.raises(AerofitError, match="needs the aircraft .*'aircraft'"):
        preprocess(imp)
    with pytest.raises(AerofitError, match="must be an Aircraft"):
        preprocess(imp, str(QS / "aircraft.toml"))  # type: ignore[arg-type]
    with pytest.raises(AerofitError, match="read_maneuver"):
        preprocess(imp.data.t)  # type: ignore[arg-type]
    ac = aerofit.Aircraft.from_toml(QS / "aircraft.toml")
    from aerofit.records import Maneuver

    a = preprocess(imp, ac)
    b = preprocess(Maneuver(imp.meta, imp.data), ac)
    assert a.data.n == b.data.n and (a.data["qdot"] == b.data["qdot"]).all()


def test_fit_equation_error_messages() -> None:
    m = aerofit.read_maneuver(QS / "elevator_3211.csv", QS / "mapping.toml")
    with pytest.raises(AerofitError, match="needs the aircraft"):
        aerofit.fit_equation_error(QS / "model.toml", [m])
    with pytest.raises(AerofitError, match="read_maneuver"):
        aerofit.fit_equation_error(QS / "model.toml", [QS / "elevator_3211.csv"], QS / "aircraft.toml")  # type: ignore[list-item]


def test_fit_with_calibration(fits: dict) -> None:
    # One 3211 alone does not determine the airspeed bias (its σ is about twice its plausible
    # range): the calibration holds it at 0 instead of applying it, and the fit stays at the
    # truth of examples/quickstart/truth.json (Cm_de -1.24) -- applied, it had moved Cm_de to
    # about -0.95.
    import json

    m = aerofit.read_maneuver(QS / "elevator_3211.csv", QS / "mapping.toml")
    cal = aerofit.fit_equation_error(QS / "model.toml", m, QS / "aircraft.toml", ["Cm"], calibrate=True)
    assert set(cal) == {"Cm"} and cal["Cm"].success
    truth = json.loads((QS / "truth.json").read_text())["derivatives"]["Cm_de"]
    r = cal["Cm"]
    std = float(r.std[list(r.names).index("Cm_de")])
    assert abs(r.value("Cm_de") - truth) < 3 * std and abs(r.value("Cm_de") / truth - 1) < 0.05
