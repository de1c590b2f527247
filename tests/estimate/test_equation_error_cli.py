"""``aerofit fit-ee`` end to end on a small temporary database (base, then frozen increments)."""

import json

import numpy as np
import pytest

from aerofit.cli import main
from aerofit.records import ManeuverMeta, TimeHistory
from aerofit.store.database import Database

AIRCRAFT = """
name = "testplane"
[geometry]
S = 55.0
b = 20.0
cbar = 3.0
ref_point = [0.0, 0.0, 0.0]
[mass]
empty_mass = 10000.0
empty_cg = [0.0, 0.0, 0.0]
Ixx = 1e5
Iyy = 2e5
Izz = 3e5
"""

MODEL = """
name = "lat"
[coefficient.Cl]
terms = [
  { name = "Cl_0", regressor = "1" },
  { name = "Cl_beta", regressor = "beta" },
  { name = "Cl_p", regressor = "pshat" },
  { name = "Cl_da", regressor = "da" },
  { name = "Cl_junk", regressor = "beta*beta" },
  { name = "dCl_da_F25", regressor = "da", when = { flap_deg = 25 } },
]
"""


def _th(mid, rng, da_gain, n=400):
    t = np.arange(n) * 0.02
    V = np.full(n, 120.0)
    alpha = np.full(n, 0.05)
    p = 0.3 * np.sin(2.0 * t + rng.uniform(0, 3))
    r = 0.02 * np.cos(t)
    beta = 0.03 * np.sin(1.1 * t + rng.uniform(0, 3))
    da = 0.08 * np.sign(np.sin(0.7 * t + rng.uniform(0, 3)))
    ps = (p * np.cos(alpha) + r * np.sin(alpha)) * 20.0 / (2 * V)
    Cl = 0.002 - 0.07 * beta - 0.5 * ps - da_gain * 0.1 * da + 2e-4 * rng.normal(size=n)
    return TimeHistory(t, {"V": V, "alpha": alpha, "beta": beta, "p": p, "r": r, "da": da, "Cl_s": Cl}, name=mid)


@pytest.fixture
def db(tmp_path):
    ac = tmp_path / "ac.toml"
    ac.write_text(AIRCRAFT)
    rng = np.random.default_rng(0)
    d = Database.init(tmp_path / "db")
    d.save_aircraft(ac)
    for i in range(3):
        d.import_maneuver(ManeuverMeta(f"c{i}", aircraft="testplane", flap_deg=0, configuration="cruise"),
                          _th(f"c{i}", rng, 1.0))
    for i in range(2):
        d.import_maneuver(ManeuverMeta(f"t{i}", aircraft="testplane", flap_deg=25, gear="down",
                                       configuration="takeoff"), _th(f"t{i}", rng, 1.235))
    d.define_group("CCGU-lat", {"configuration": ["cruise"]})
    d.define_group("TOGD-lat", {"configuration": ["takeoff"]})
    d.close()
    (tmp_path / "model.toml").write_text(MODEL)
    return tmp_path


def test_fit_ee_base_then_frozen_increments(db, capsys):
    dbp, model = str(db / "db"), str(db / "model.toml")
    out1 = db / "base.json"
    rc = main(["--db", dbp, "-q", "fit-ee", model, "--group", "CCGU-lat", "--stepwise", "--save", "base",
               "--json", str(out1), "--plot", str(db / "plots")])
    assert rc == 0
    res = json.loads(out1.read_text())
    (cl,) = res["results"]
    # the band key is the automatic band's (the default), added to the result's keys
    assert list(cl) == ["method", "coefficient", "group", "maneuvers", "n_samples", "parameters", "fit", "converged",
                        "band"]
    assert cl["coefficient"] == "Cl" and cl["maneuvers"] == ["c0", "c1", "c2"] and cl["n_samples"] == 1200
    assert "Cl_junk" not in cl["parameters"]  # rejected by the stepwise search
    assert cl["parameters"]["Cl_da"]["value"] == pytest.approx(-0.1, abs=5e-4)
    assert res["model"] == {"name": "base", "version": 1}
    assert (db / "plots" / "CCGU-lat_Cl.png").stat().st_size > 1000
    out2 = db / "inc.json"
    rc = main(["--db", dbp, "fit-ee", model, "--group", "TOGD-lat", "--freeze", "base", "--save", "final",
               "--json", str(out2)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "aileron effectiveness +23." in printed
    r2 = json.loads(out2.read_text())["results"][0]
    assert r2["parameters"]["Cl_da"]["fixed"] is True
    assert r2["parameters"]["dCl_da_F25"]["value"] / r2["parameters"]["Cl_da"]["value"] == pytest.approx(0.235, abs=0.01)
    with Database.open(dbp) as d:
        payload = d.load_model("final")
        assert payload["freeze"] == "base" and d.model_record("final").parent == "base"
        assert payload["fits"]["Cl"]["group"] == "TOGD-lat"
        assert [r.stage for r in d.runs()] == ["fit-ee", "fit-ee"] and d.runs()[1].status == "ok"
        from aerofit.aero import AeroModel

        AeroModel.from_dict(payload["model"])  # usable by the simulation
    # the export of the stored record says what its fit estimated, with the fit's σ, and what it held
    js = db / "export.json"
    assert main(["--db", dbp, "-q", "export", "--format", "jsbsim", "--model", "final", "--allow-empty",
                 "--out", str(db / "aero.xml"), "--json", str(js)]) == 0
    terms = json.loads(js.read_text())["terms"]
    assert terms["Cl_da"]["status"] == "held"  # frozen from the base model
    assert terms["dCl_da_F25"] == {"coefficient": "Cl", "status": "fitted", "std_kind": "std",
                                   "std": r2["parameters"]["dCl_da_F25"]["std"],
                                   "source": "equation_error on group TOGD-lat"}
    assert f"{r2['parameters']['dCl_da_F25']['std']:.6g}" in (db / "aero.xml").read_text()


def test_fit_ee_errors_name_the_problem(db, capsys):
    rc = main(["--db", str(db / "db"), "fit-ee", str(db / "model.toml"), "--group", "CCGU"])
    assert rc == 1 and "CCGU-lat" in capsys.readouterr().err
    rc = main(["--db", str(db / "db"), "fit-ee", str(db / "model.toml"), "--group", "CCGU-lat", "--freeze", "nope"])
    assert rc == 1 and "nope" in capsys.readouterr().err


def test_fit_ee_tsqr_solver_matches_default(db, capsys):
    dbp, model = str(db / "db"), str(db / "model.toml")
    outs = {}
    for solver in ("qr", "tsqr"):
        out = db / f"{solver}.json"
        # tsqr fits every frequency (it cannot band-limit): so does qr with --band-hz none
        band = ["--band-hz", "none"] if solver == "qr" else []
        assert main(["--db", dbp, "-q", "fit-ee", model, "--group", "CCGU-lat", "--solver", solver, "--no-save",
                     *band, "--json", str(out)]) == 0
        outs[solver] = json.loads(out.read_text())["results"][0]["parameters"]
    for k, v in outs["qr"].items():
        assert outs["tsqr"][k]["value"] == pytest.approx(v["value"], rel=1e-10, abs=1e-14)
        assert outs["tsqr"][k]["std"] == pytest.approx(v["std"], rel=1e-8)
    with Database.open(dbp) as d:
        assert d.runs()[1].settings["solver"] == "tsqr" and d.models() == {}
    rc = main(["--db", dbp, "fit-ee", model, "--group", "CCGU-lat", "--solver", "svd", "--workers", "2"])
    assert rc == 1 and "tsqr" in capsys.readouterr().err


def test_fit_ee_band_and_uncertainty_options(db, capsys):
    dbp, model = str(db / "db"), str(db / "model.toml")
    out = db / "band.json"
    # the data are unsmoothed (Cl from the model plus white noise): the band-limited fit recovers the same
    # parameters (the filter is applied to both sides); no calibration record exists, so nothing is propagated
    assert main(["--db", dbp, "-q", "fit-ee", model, "--group", "CCGU-lat", "--band-hz", "1.0", "--uncertainty",
                 "calibration", "--no-save", "--json", str(out)]) == 0
    par = json.loads(out.read_text())["results"][0]["parameters"]
    assert par["Cl_beta"]["value"] == pytest.approx(-0.07, rel=0.02)
    assert par["Cl_da"]["value"] == pytest.approx(-0.1, rel=0.01)
    assert "std_total" not in par["Cl_beta"]
    with Database.open(dbp) as d:
        s = d.runs()[-1].settings
        assert s["band_hz"] == 1.0 and s["uncertainty"] == ["calibration"]
    rc = main(["--db", dbp, "fit-ee", model, "--group", "CCGU-lat", "--band-hz", "1.0", "--solver", "tsqr"])
    assert rc == 1 and "tsqr" in capsys.readouterr().err


def test_default_record_name_loads_back(db):
    # Constructed database (fixture): fit-ee without --save names the record MODEL's name + '@' +
    # group, "lat@CCGU-lat"; the loaders (fit-oe, fit-ee --freeze, validate) read it by that name, and
    # NAME@VERSION with an integer version after the last '@' (the user report: "model version must
    # be an integer" for a name fit-ee itself had stored).
    from aerofit.errors import ModelSpecError
    from aerofit.workflow import load_model_record

    dbp, model = str(db / "db"), str(db / "model.toml")
    assert main(["--db", dbp, "-q", "fit-ee", model, "--group", "CCGU-lat", "--json", str(db / "a.json")]) == 0
    assert json.loads((db / "a.json").read_text())["model"] == {"name": "lat@CCGU-lat", "version": 1}
    assert main(["--db", dbp, "-q", "fit-ee", model, "--group", "CCGU-lat", "--coefficient", "Cl"]) == 0
    with Database.open(dbp) as d:
        assert d.models() == {"lat@CCGU-lat": 2}
        newest, first = load_model_record(d, "lat@CCGU-lat"), load_model_record(d, "lat@CCGU-lat@1")
        assert first.name == newest.name == "lat" and [t.name for t in first.terms] == [t.name for t in newest.terms]
        assert d.find_model("lat@CCGU-lat").version == 2 and d.find_model("lat@CCGU-lat@1").version == 1
        with pytest.raises(ModelSpecError, match=r"version after '@' must be an integer.*versions \[1, 2\]"):
            load_model_record(d, "lat@CCGU-lat@latest")
    # the frozen-base form reads it too
    assert main(["--db", dbp, "-q", "fit-ee", model, "--group", "TOGD-lat", "--freeze", "lat@CCGU-lat@1",
                 "--no-save"]) == 0
    from aerofit.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["fit-ee"]
    assert "NAME@VERSION" in " ".join(sub.format_help().split())


def test_fit_ee_json_to_stdout_is_json_alone(db, capsys):
    # Without -q fit-ee prints its summary tables; with `--json -` they go to standard error and
    # standard output holds the JSON alone (the user report: json.loads failed on it).
    capsys.readouterr()
    assert main(["--db", str(db / "db"), "fit-ee", str(db / "model.toml"), "--group", "CCGU-lat", "--no-save",
                 "--json", "-"]) == 0
    cap = capsys.readouterr()
    res = json.loads(cap.out)
    assert res["model"] is None and [r["coefficient"] for r in res["results"]] == ["Cl"]
    assert "Cl_da" in cap.err  # the summary table, on standard error


def test_fit_ee_with_a_coefficient_that_did_not_converge_exits_1(db, monkeypatch):
    # Constructed result: the single-pass solve fails only on non-finite arithmetic, which the data
    # checks rule out before it, so the real Cl fit of the fixture is returned with its converged
    # flag cleared.  The command must exit 1, say it in the JSON, and store no model.
    import dataclasses

    from aerofit.estimate.equation_error.regression import EquationError

    real_fit = EquationError.fit
    monkeypatch.setattr(EquationError, "fit", lambda self, *a, **k: dataclasses.replace(real_fit(self, *a, **k),
                                                                                         converged=False))
    out = db / "unconverged.json"
    assert main(["--db", str(db / "db"), "-q", "fit-ee", str(db / "model.toml"), "--group", "CCGU-lat",
                 "--json", str(out)]) == 1
    res = json.loads(out.read_text())
    assert res["converged"] is False and res["status"] == "not_converged" and res["model"] is None
    assert res["message"] == "Cl: did not converge [failed]: the solve produced non-finite estimates"
    assert res["results"][0]["converged"] is False
    with Database.open(db / "db") as d:
        assert d.models() == {} and d.runs()[-1].status == "partial"
    monkeypatch.undo()
    assert main(["--db", str(db / "db"), "-q", "fit-ee", str(db / "model.toml"), "--group", "CCGU-lat",
                 "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert (res["converged"], res["status"], res["message"]) == (True, "converged", "every fit converged")


def test_fit_ee_says_the_model_axes_in_its_summary_and_json(db, capsys):
    """The moment axes change Cl/Cn: the default (stability) is printed and written with the fit.
    Provenance: the lateral model file above gives no force_axes / moment_axes."""
    out = db / "axes.json"
    rc = main(["--db", str(db / "db"), "fit-ee", str(db / "model.toml"), "--group", "CCGU-lat", "--no-save",
               "--json", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "moments Cl/Cn about stability axes" in printed
    # the other default that changes the answer: the band, chosen from the data's noise spectrum
    assert "band: chosen per coefficient from the data's noise spectrum" in printed
    res = json.loads(out.read_text())
    assert res["axes"] == {"force": "lift_drag", "moment": "stability"} and res["band_hz"] == "auto"
    fit = res["results"][0]
    assert res["bands"] == {"Cl": fit["band"]["band_hz"]}
    assert f"below {fit['band']['band_hz']:.3g} Hz, chosen from the noise spectrum" in printed
    with Database.open(db / "db") as d:
        assert set(fit["band"]["per_maneuver"]) == set(d.group("CCGU-lat"))
    # --band-hz none: every frequency, said so
    rc = main(["--db", str(db / "db"), "fit-ee", str(db / "model.toml"), "--group", "CCGU-lat", "--no-save",
               "--band-hz", "none", "--json", str(out)])
    assert rc == 0 and "band: every frequency (--band-hz none" in capsys.readouterr().out
    res = json.loads(out.read_text())
    assert res["band_hz"] is None and res["bands"] == {"Cl": None} and "band" not in res["results"][0]


def test_band_option_words_and_what_a_campaign_takes(db, capsys):
    dbp, model = str(db / "db"), str(db / "model.toml")
    with pytest.raises(SystemExit):
        main(["--db", dbp, "fit-ee", model, "--group", "CCGU-lat", "--band-hz", "automatic"])
    assert "expected a frequency in Hz, 'auto' or 'none'" in capsys.readouterr().err
    # a campaign's band takes the same three forms as the flag
    from aerofit.workflow.options import EquationErrorStageOptions

    assert [EquationErrorStageOptions.from_dict({"band_hz": b}).band_hz for b in (1.5, "auto", "none")] == \
        [1.5, "auto", "none"]
    assert EquationErrorStageOptions.from_dict({}).band_hz is None  # the stage then chooses it (auto)
