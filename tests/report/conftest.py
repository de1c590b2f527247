"""A small database worked on by hand, for the report built from the database.

Three lateral maneuvers of a generic business jet, simulated by aerofit.sim with the known truth
model of tests/estimate/test_output_error.py and stored with the aircraft's own coefficients
(CY, Cl_s, Cn_s from the truth model, plus noise) as a reconstruction would give them:

* ``lat125`` (rudder doublet) and ``lat175`` (aileron doublet, held out in validation): the
  cruise group ``CCGU-lat``;
* ``low150`` (takeoff flap): its recorded altitude is below the simulator's envelope, so the
  validation cannot fly it (what the report must list as left out).

``manual_db``: ``aerofit fit-ee`` (lateral coefficients of a full model, a held term and an
increment of a configuration not flown) and ``aerofit fit-oe --each`` (Cn_beta, Cn_r) through
:func:`aerofit.cli.main`.  ``validated_db``: a copy with the validation stage's run added
(the maneuvers stored as reconstructed, the stage runner of ``aerofit run``).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimate"))
from test_oe_cli import AIRCRAFT_TOML, _model_toml  # noqa: E402
from test_output_error import LAT_CONTROLS, LAT_OUT, TRUTH, linear_model, make_maneuver  # noqa: E402

FIT_EE = ("CY_beta", "CY_dr", "Cl_beta", "Cl_p", "Cl_r", "Cl_da", "Cl_dr", "Cn_beta", "Cn_p", "Cn_r", "Cn_dr")
FIT_OE = ("Cn_beta", "Cn_r")
FIXED, NOT_FLOWN = "Cn_da", "dCn_beta_F25"  # held in the fit; the increment of a configuration not in the group


def _store(db, man, meta_kw, rng, h=None):
    from aerofit.aero.model import compute_variables
    from aerofit.records import ManeuverMeta, TimeHistory

    ch = {k: np.asarray(man.data[k], float) for k in man.data}
    lat = linear_model(table={k: v for k, v in TRUTH.items() if v[0] in ("CY", "Cl", "Cn")})
    c = lat.evaluate(compute_variables(ch, 16.0, 2.0, needed=lat.required_variables()))
    n = ch["V"].size
    ch.update({"CY": c["CY"] + 1e-4 * rng.standard_normal(n), "Cl_s": c["Cl"] + 1e-5 * rng.standard_normal(n),
               "Cn_s": c["Cn"] + 1e-5 * rng.standard_normal(n)})
    if h is not None:
        ch["h"] = np.full(n, h)
    meta = ManeuverMeta(man.id, aircraft="generic-jet", **meta_kw)
    db.import_maneuver(meta, TimeHistory(man.data.t, ch, name=man.id))


@pytest.fixture(scope="session")
def manual_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from aerofit.aircraft import Aircraft
    from aerofit.cli import main
    from aerofit.store import Database

    tmp = tmp_path_factory.mktemp("report_db")
    (tmp / "ac.toml").write_text(AIRCRAFT_TOML)
    ac = Aircraft.from_toml(tmp / "ac.toml")
    rng = np.random.default_rng(1)
    extra = ("alpha", "q", "theta", "az")
    with Database.init(tmp / "db") as db:
        db.save_aircraft(tmp / "ac.toml")
        for V, kind in ((125.0, "rudder_doublet"), (175.0, "aileron_doublet")):
            man = make_maneuver(linear_model(), ac, LAT_CONTROLS, LAT_OUT, mid=f"lat{int(V)}", V=V, T=10.0, extra=extra)
            _store(db, man, {"configuration": "cruise", "maneuver_type": kind, "mach_nominal": V / 328.6}, rng)
        low = make_maneuver(linear_model(), ac, LAT_CONTROLS, LAT_OUT, mid="low150", V=150.0, T=6.0, extra=extra)
        _store(db, low, {"configuration": "takeoff", "flap_deg": 25.0, "gear": "down", "maneuver_type": "rudder_doublet",
                         "mach_nominal": 150.0 / 328.6}, rng, h=-3000.0)
        db.define_group("CCGU-lat", {"configuration": ["cruise"]})
    start = _model_toml({"Cn_beta": 0.08, "Cn_r": -0.2})  # the "original" model: directional terms off
    (tmp / "baseline.toml").write_text(start)
    held = '{ name = "Cn_da", regressor = "da", value = -0.005 },'
    assert held in start
    (tmp / "ee.toml").write_text(start.replace(held, held.replace(" },", ", fixed = true },")
                                              + '\n  { name = "dCn_beta_F25", regressor = "beta", when = { flap_deg = 25 } },'))
    dbp = str(tmp / "db")
    assert main(["--db", dbp, "-q", "fit-ee", str(tmp / "ee.toml"), "--group", "CCGU-lat", "-c", "CY", "-c", "Cl",
                 "-c", "Cn", "--save", "ee"]) == 0
    assert main(["--db", dbp, "-q", "fit-oe", "ee", "--group", "CCGU-lat", "--each", "-e", "Cn_beta", "-e", "Cn_r",
                 "--cost", "wls", "--save", "ee-oe"]) == 0
    return tmp


@pytest.fixture(scope="session")
def validated_db(manual_db: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from aerofit.aero.model import AeroModel
    from aerofit.store import Database
    from aerofit.workflow.options import ValidateStageOptions
    from aerofit.workflow.stages import validate
    from aerofit.workflow.workspace import Workspace

    tmp = tmp_path_factory.mktemp("report_validated")
    shutil.copytree(manual_db / "db", tmp / "db")
    shutil.copy(manual_db / "baseline.toml", tmp / "baseline.toml")
    with Database.open(tmp / "db") as db:
        run = db.start_run("reconstruct")  # the stored coefficients are the aircraft's own: as reconstructed
        for mid in db.ids():
            db.add_derived(mid, db.maneuver(mid).data, "latest", run, stage="reconstruct")
        db.finish_run(run)
        validate.run(Workspace(db, "t", quiet=True), AeroModel.from_toml(tmp / "baseline.toml"),
                     ValidateStageOptions(holdout_types=("aileron_doublet",)), model="ee-oe")
    return tmp


@pytest.fixture(scope="session")
def grouped_db(validated_db: Path, manual_db: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of ``validated_db`` with a second analysis group, ``TO-lat`` (the takeoff maneuver
    ``low150``), and its increment fit: ``aerofit fit-ee --freeze ee`` of Cn on it, which
    estimates ``dCn_beta_TO`` alone (the base model's terms held; truth 0: the data were made
    without a flap effect)."""
    from aerofit.cli import main
    from aerofit.store import Database

    tmp = tmp_path_factory.mktemp("report_grouped")
    shutil.copytree(validated_db / "db", tmp / "db")
    shutil.copy(validated_db / "baseline.toml", tmp / "baseline.toml")
    with Database.open(tmp / "db") as db:
        db.define_group("TO-lat", {"configuration": ["takeoff"]})
    (tmp / "to.toml").write_text((manual_db / "ee.toml").read_text().replace(NOT_FLOWN, "dCn_beta_TO"))
    assert main(["--db", str(tmp / "db"), "-q", "fit-ee", str(tmp / "to.toml"), "--group", "TO-lat", "-c", "Cn",
                 "--freeze", "ee", "--save", "ee-to"]) == 0
    return tmp


def build_report(root: Path, out: Path, group: str | None = None) -> Path:
    """The report of the database under *root* (baseline: ``baseline.toml``, updated: ``ee-oe``),
    or of its analysis *group*."""
    from aerofit.aero.model import AeroModel
    from aerofit.store import Database
    from aerofit.workflow import load_model_record
    from aerofit.workflow.report import build_report_from_db

    with Database.open(root / "db") as db:
        return build_report_from_db(db, out, campaign="t", baseline=AeroModel.from_toml(root / "baseline.toml"),
                                    updated=load_model_record(db, "ee-oe"), group=group)


@pytest.fixture(scope="session")
def validated_report(validated_db: Path) -> Path:
    return build_report(validated_db, validated_db / "report.html")


CALIBRATION = {  # per block: parameter -> (value, std); block "B3" failed (its values the starting ones)
    "B1": {"b_p": (1.2e-3, 1.1e-4), "b_q": (-4.0e-4, 9.0e-5), "b_r": (2.5e-4, 8.0e-5), "k_alpha": (0.031, 0.004),
           "b_alpha": (-0.0021, 0.0003), "vn0[lat125]": (175.2, 0.05), "b_ax[lat125]": (0.021, 0.002)},
    "B2": {"b_p": (9.0e-4, 1.4e-4), "b_q": (-3.1e-4, 1.2e-4), "b_r": (3.9e-4, 1.0e-4), "k_alpha": (0.027, 0.005),
           "b_alpha": (-0.0017, 0.0004)},
    "B3": {"b_p": (0.0, float("nan")), "k_alpha": (0.0, float("nan"))},
}


@pytest.fixture(scope="session")
def calibrated_db(manual_db: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of ``manual_db`` with a calibration stage run: a record per block in the form of
    ``Calibration.to_dict`` (blocks named apart from the maneuvers', so nothing else reads them)."""
    from aerofit.preprocess.compatibility import parameter_info
    from aerofit.store import Database

    tmp = tmp_path_factory.mktemp("report_calibrated")
    shutil.copytree(manual_db / "db", tmp / "db")
    shutil.copy(manual_db / "baseline.toml", tmp / "baseline.toml")
    with Database.open(tmp / "db") as db:
        run = db.start_run("calibrate")
        blocks = {}
        for b, pars in CALIBRATION.items():
            ok = b != "B3"
            payload = {"success": ok, "message": "" if ok else "did not converge", "maneuvers": ["lat125", "lat175"],
                       "block": b, "parameters": {n: {"value": v, "std": s, "std_white": s / 2,
                                                      "unit": parameter_info(n).unit} for n, (v, s) in pars.items()}}
            db.save_calibration(payload, run, block=b)
            blocks[b] = {"success": ok, "message": payload["message"], "maneuvers": payload["maneuvers"],
                         "estimates": {n: {"value": v, "std": s} for n, (v, s) in pars.items()}}
        db.save_result(run, "summary", {"blocks": blocks, "failed": ["B3"], "left_out": {}, "not_applied": {}})
        db.finish_run(run)
    return tmp
