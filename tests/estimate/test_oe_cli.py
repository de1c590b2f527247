"""``aerofit fit-oe`` end to end on a small temporary database.

Known answer: the maneuvers are simulated by aerofit.sim with the truth model of
test_output_error.py (Cn_beta = 0.10, Cn_r = -0.15); the stored starting model is off.
"""

import json
import math

import numpy as np
import pytest
from test_output_error import LAT_CONTROLS, LAT_OUT, TRUTH, linear_model, make_maneuver

from aerofit.aircraft import Aircraft
from aerofit.cli import main
from aerofit.store.database import Database

AIRCRAFT_TOML = """
name = "generic-jet"
[geometry]
S = 30.0
b = 16.0
cbar = 2.0
ref_point = [0.0, 0.0, 0.0]
[mass]
empty_mass = 8000.0
empty_cg = [0.0, 0.0, 0.0]
Ixx = 3.0e4
Iyy = 5.0e4
Izz = 7.5e4
Ixz = 1.5e3
"""


def _model_toml(changes):
    vals = {k: v[2] for k, v in TRUTH.items()} | changes
    lines = ['name = "ee"']
    for coef in ("CL", "CD", "CY", "Cl", "Cm", "Cn"):
        terms = [f'  {{ name = "{k}", regressor = "{r}", value = {vals[k]!r} }},' for k, (c, r, _) in TRUTH.items() if c == coef]
        lines += [f"[coefficient.{coef}]", "terms = [", *terms, "]"]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("oe_cli")
    (tmp / "ac.toml").write_text(AIRCRAFT_TOML)
    ac = Aircraft.from_toml(tmp / "ac.toml")
    d = Database.init(tmp / "db")
    d.save_aircraft(tmp / "ac.toml")
    from aerofit.records import ManeuverMeta

    for V in (125.0, 175.0):
        man = make_maneuver(linear_model(), ac, LAT_CONTROLS, LAT_OUT, mid=f"lat{int(V)}", V=V, T=10.0)
        meta = ManeuverMeta(man.id, aircraft="generic-jet", configuration="cruise", maneuver_type="pedal_doublet",
                            mach_nominal=V / 328.6)
        d.import_maneuver(meta, man.data)
    d.define_group("CCGU-lat", {"configuration": ["cruise"]})
    (tmp / "ee.toml").write_text(_model_toml({"Cn_beta": 0.08, "Cn_r": -0.2}))
    from aerofit.aero.model import AeroModel
    from aerofit.workflow import save_model_record

    save_model_record(d, "ee", AeroModel.from_toml(tmp / "ee.toml"))  # as fit-ee would have stored it
    d.close()
    return tmp


def test_fit_oe_each_maneuver_then_mach_average(db):
    out = db / "each.json"
    rc = main(["--db", str(db / "db"), "-q", "fit-oe", str(db / "ee.toml"), "--group", "CCGU-lat", "--each",
               "-e", "dCn_beta=Cn:beta", "-e", "Cn_r", "--bound", "Cn_r=-1,0", "--cost", "wls", "--save", "ee-oe",
               "--json", str(out), "--plot", str(db / "plots")])
    assert rc == 0
    res = json.loads(out.read_text())
    assert [r["maneuvers"] for r in res["results"]] == [["lat125"], ["lat175"]]
    for r in res["results"]:
        assert r["method"] == "output_error" and r["converged"] is True
        assert r["parameters"]["dCn_beta"]["value"] == pytest.approx(0.02, rel=1e-5)  # 0.10 - 0.08
        assert r["parameters"]["Cn_r"]["value"] == pytest.approx(-0.15, rel=1e-5)
        assert set(r["parameters"]["Cn_r"]) >= {"value", "std", "fixed"}
        assert r["parameters"]["dCn_beta"]["reference_name"] == "Cn_beta"
    avg = res["mach_average"]
    assert avg["mach"] == pytest.approx([125 / 328.6, 175 / 328.6])
    assert avg["parameters"]["dCn_beta"]["ratio"] == pytest.approx([0.25, 0.25], rel=1e-4)
    assert res["model"] == {"name": "ee-oe", "version": 1}
    assert (db / "plots" / "oe_lat125.png").stat().st_size > 1000 and (db / "plots" / "oe_mach_average.png").exists()
    with Database.open(db / "db") as d:
        from aerofit.workflow import load_model_record

        m = load_model_record(d, "ee-oe")
        t = m.term("dCn_beta")
        assert [x.variable for x in t.dims] == ["mach"] and np.allclose(t.value, 0.02, rtol=1e-4)
        assert d.runs()[-1].stage == "fit-oe" and d.runs()[-1].status == "ok"


def test_fit_oe_joint_from_stored_model_and_errors(db, capsys):
    out = db / "joint.json"
    rc = main(["--db", str(db / "db"), "-q", "fit-oe", "ee@1", "--maneuver", "lat125", "lat175", "-e", "Cn_beta",
               "-e", "Cn_r", "--no-save", "--json", str(out)])
    assert rc == 0
    (r,) = json.loads(out.read_text())["results"]
    assert r["maneuvers"] == ["lat125", "lat175"] and r["converged"] is True and r["cost_function"] == "ml"
    assert r["parameters"]["Cn_beta"]["value"] == pytest.approx(0.10, rel=1e-5)
    assert r["parameters"]["Cn_r"]["value"] == pytest.approx(-0.15, rel=1e-5)
    rc = main(["--db", str(db / "db"), "fit-oe", str(db / "ee.toml"), "--group", "CCGU-lat", "-e", "Cn_bta"])
    assert rc == 1 and "Cn_beta" in capsys.readouterr().err  # suggests the close name
    rc = main(["--db", str(db / "db"), "fit-oe", str(db / "ee.toml"), "--group", "CCGU-lat", "-e", "x=Cn"])
    assert rc == 1 and "NAME=COEF:REGRESSOR" in capsys.readouterr().err


def test_fit_oe_carries_turbulence_into_the_standard_errors(db, capsys):
    out = db / "unc.json"
    rc = main(["--db", str(db / "db"), "-q", "fit-oe", str(db / "ee.toml"), "--group", "CCGU-lat", "--each",
               "-e", "Cn_beta", "-e", "Cn_r", "--cost", "wls", "--no-save", "--uncertainty", "calibration,turbulence",
               "--turbulence-draws", "3", "--json", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())
    for r in res["results"]:  # no calibration record in this database: the turbulence only
        assert r["turbulence"]["draws"] == 3 and "calibration" not in r
        p = r["parameters"]["Cn_beta"]
        assert p["std_total"] == pytest.approx(math.hypot(p["std_colored"], p["std_turbulence"]), rel=1e-9)
    assert all(t is not None for t in res["mach_average"]["parameters"]["Cn_beta"]["std_total"])
    rc = main(["--db", str(db / "db"), "fit-oe", str(db / "ee.toml"), "--group", "CCGU-lat", "-e", "Cn_beta",
               "--uncertainty", "turbulence"])
    assert rc == 1 and "--each" in capsys.readouterr().err
    rc = main(["--db", str(db / "db"), "fit-oe", str(db / "ee.toml"), "--group", "CCGU-lat", "--each", "-e", "Cn_beta",
               "--uncertainty", "turbulenc"])
    assert rc == 1 and "turbulence" in capsys.readouterr().err


def test_fit_oe_holds_altitude_and_reads_the_record_names_fit_ee_stores(db):
    # Constructed: the fixture's starting model stored again under the name fit-ee gives a record by
    # default (MODEL's name + '@' + group).  The user reports: fit-oe refused that name ("model
    # version must be an integer") and refused --hold-states h.  The maneuvers were flown with h
    # free; held at h0 the density differs by the few metres the lateral doublets move h, so the
    # truth comes back to well within 1e-3.
    from aerofit.aero.model import AeroModel
    from aerofit.workflow import save_model_record

    with Database.open(db / "db") as d:
        save_model_record(d, "ee@CCGU-lat", AeroModel.from_toml(db / "ee.toml"))
    out = db / "held.json"
    rc = main(["--db", str(db / "db"), "-q", "fit-oe", "ee@CCGU-lat", "--maneuver", "lat125", "-e", "Cn_beta",
               "-e", "Cn_r", "--hold-states", "h", "--no-save", "--json", str(out)])
    assert rc == 0
    (r,) = json.loads(out.read_text())["results"]
    assert r["converged"] is True
    assert r["parameters"]["Cn_beta"]["value"] == pytest.approx(0.10, rel=1e-3)
    assert r["parameters"]["Cn_r"]["value"] == pytest.approx(-0.15, rel=1e-3)
    with Database.open(db / "db") as d:
        run = d.runs()[-1]
        assert run.settings["hold_states"] == ["h"] and run.inputs["model"] == "ee@CCGU-lat"


def test_fit_oe_that_does_not_converge_exits_1_and_says_so(db):
    # Constructed: the fixture's starting model (Cn_beta 0.08, Cn_r -0.2 against the truth 0.10,
    # -0.15) given one iteration: the fit stops at the iteration limit, unconverged (the user report:
    # exit status 0 and the unconverged values in the JSON without a word).
    out = db / "unconverged.json"
    with pytest.warns(RuntimeWarning, match="did not converge"):
        rc = main(["--db", str(db / "db"), "-q", "fit-oe", str(db / "ee.toml"), "--maneuver", "lat125", "-e",
                   "Cn_beta", "-e", "Cn_r", "--max-iterations", "1", "--save", "never", "--json", str(out)])
    assert rc == 1
    res = json.loads(out.read_text())
    assert set(res) >= {"run_id", "model", "results", "failures", "mach_average"}  # the keys it had
    assert res["converged"] is False and res["status"] == "not_converged"
    (r,) = res["results"]
    assert r["converged"] is False and r["iterations"] <= 1
    assert res["message"] == f"lat125: did not converge [{r['status']}]: {r['message']}"
    assert res["model"] is None
    with Database.open(db / "db") as d:
        assert "never" not in d.models() and d.runs()[-1].status == "partial"
    # and a converged fit says so too
    out = db / "converged.json"
    assert main(["--db", str(db / "db"), "-q", "fit-oe", str(db / "ee.toml"), "--maneuver", "lat125", "-e", "Cn_beta",
                 "-e", "Cn_r", "--no-save", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert (res["converged"], res["status"], res["message"]) == (True, "converged", "every fit converged")


def test_fit_oe_at_a_constant_density_by_gauss_newton(db, capsys):
    # Known answer: the fixture's maneuver was flown at 3000 m (h free); at the constant ISA
    # density of 3000 m the fit sees the density change of the few metres the lateral doublet
    # moves h only, so the truth (Cn_beta 0.10, Cn_r -0.15) comes back to well within 1e-3.
    from aerofit.atmosphere import isa

    rho = float(isa(3000.0).density)
    out = db / "density.json"
    rc = main(["--db", str(db / "db"), "-q", "fit-oe", str(db / "ee.toml"), "--maneuver", "lat125", "-e", "Cn_beta",
               "-e", "Cn_r", "--density", repr(rho), "--solver", "gauss-newton", "--no-save", "--json", str(out)])
    assert rc == 0
    (r,) = json.loads(out.read_text())["results"]
    assert r["converged"] is True and r["solver"] == "gauss-newton"
    assert r["parameters"]["Cn_beta"]["value"] == pytest.approx(0.10, rel=1e-3)
    assert r["parameters"]["Cn_r"]["value"] == pytest.approx(-0.15, rel=1e-3)
    with Database.open(db / "db") as d:
        run = d.runs()[-1]
        assert run.settings["density"] == rho and run.settings["solver"] == "gauss-newton"
    # given initial states belong to an untrimmed run; a malformed one names the flag
    capsys.readouterr()
    base = ["--db", str(db / "db"), "-q", "fit-oe", str(db / "ee.toml"), "--maneuver", "lat125", "-e", "Cn_beta",
            "--no-save"]
    assert main([*base, "--initial", "V=125"]) == 1
    assert "use trim='none'" in capsys.readouterr().err
    assert main([*base, "--trim", "none", "--initial", "V=fast"]) == 1
    assert "--initial 'V=fast': expected STATE=VALUE" in capsys.readouterr().err
