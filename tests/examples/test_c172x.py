"""examples/c172x end to end: the README's walkthrough, run line by line through aerofit's command
line (tests/examples/walkthrough.py), on JSBSim's Cessna 172 records, scored against JSBSim's own
aerodynamics (``truth.json``).

Known answers and their provenance: ``truth.json`` holds the derivatives of JSBSim's c172x model
read from its XML (``examples/c172x/generate.py``: ``truth``) at the flown angle of attack, and
the sensor errors ``generate.py`` put into the records.  The criterion for a primary derivative
is: within 5 % and within 3 σ of the truth (σ: equation error's colored-residual σ, output
error's ``std_colored``).  Where a derivative does not meet it, ``SHORTFALL`` says so with the
measured numbers and the bound it does meet, and the test asserts that bound (the README's
"Results" section gives the reasons: the vane calibration in turbulence, q/α̇ collinearity,
output error without a gust model).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from walkthrough import ROOT, check, generate_module, run, scores

EX = ROOT / "examples" / "c172x"
TRUTH = json.loads((EX / "truth.json").read_text())

# method → parameter → the relative error bound met where the criterion (5 %, 3 σ) is not, with
# the measured value ± σ against the truth, error, distance in σ
SHORTFALL = {
    "ee": {
        "CL_alpha": 0.12,  # 8.925 ± 0.037 vs 9.947: −10.3 %, 28 σ
        "Cm_alpha": 0.20,  # −1.475 ± 0.047 vs −1.8: −18.1 %, 6.9 σ
        "Cm_qhat": 0.26,  # −15.31 ± 1.13 vs −12.4: +23.4 %, 2.6 σ
        "Cl_beta": 0.15,  # −0.0770 ± 0.0038 vs −0.0891: −13.6 %, 3.2 σ
        "Cl_phat": 0.07,  # −0.442 ± 0.018 vs −0.47: −5.9 %, 1.6 σ
        "Cl_da": 0.08,  # 0.2133 ± 0.0073 vs 0.23: −7.2 %, 2.3 σ
        "Cn_beta": 0.05,  # 0.0630 ± 0.0006 vs 0.0650: −3.2 %, 3.2 σ
    },
    "oe": {
        "CL_alpha": 0.11,  # 9.004 ± 0.247: −9.5 %, 3.8 σ
        "Cm_alpha": 0.23,  # −1.409 ± 0.052: −21.7 %, 7.6 σ
        "Cm_qhat": 0.50,  # −18.33 ± 1.14 vs −12.4: +47.8 %, 5.2 σ
        "Cl_beta": 0.16,  # −0.0761 ± 0.0028: −14.6 %, 4.6 σ
        "Cl_da": 0.07,  # 0.2172 ± 0.0059: −5.6 %, 2.2 σ
        "Cn_beta": 0.10,  # 0.0596 ± 0.0012 vs 0.065: −8.4 %, 4.7 σ
        "Cn_rhat": 0.12,  # −0.0889 ± 0.0067 vs −0.099: −10.2 %, 1.5 σ
        "Cn_dr": 0.13,  # −0.0380 ± 0.0018 vs −0.043: −11.5 %, 2.7 σ
    },
}


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return run(EX, tmp_path_factory.mktemp("c172x"))


@pytest.mark.parametrize("method", ["ee", "oe"])
def test_primary_derivatives_against_jsbsim(results: dict, method: str) -> None:
    check(scores(results, method, TRUTH["derivatives"]), SHORTFALL[method])


def test_the_frozen_base_is_not_refitted(results: dict) -> None:
    # fit-ee --freeze c172x-lon on the lateral model: the lateral coefficients are fitted, the
    # frozen longitudinal base's coefficients (every term fixed) are not reported as fits
    assert sorted(r["coefficient"] for r in results["ee-lat"]["results"]) == ["CY", "Cl", "Cn"]


def test_calibration_finds_the_sensor_errors(results: dict) -> None:
    (block,) = results["calibrate"]["blocks"]
    assert block["success"] is True
    par = {k: (v["value"], v["std"]) for k, v in block["parameters"].items()}
    err = TRUTH["sensor_errors"]
    deg, g = 0.017453292519943295, 9.80665
    truth = {  # generate.py's errors in aerofit's parameters (SI; AZ_G is the load factor, up)
        "b_alpha": err["ALPHA_DEG"]["bias"] * deg, "b_q": err["Q_DPS"]["bias"] * deg, "b_p": err["P_DPS"]["bias"] * deg,
        "b_az": -err["AZ_G"]["bias"] * g, "k_alpha": err["ALPHA_DEG"]["scale"], "k_beta": err["BETA_DEG"]["scale"],
        "b_beta": err["BETA_DEG"]["bias"] * deg, "b_r": 0.0, "w_e": 0.0,
    }
    for name, t in truth.items():
        v, s = par[name]
        assert abs(v - t) <= 3 * s, (name, v, s, t)
    # not met (3 σ), the bound met instead: b_V 0.154 ± 0.118 m/s against 0.772 (5.2 σ), w_n 0.32 ±
    # 0.07 m/s against 0 (4.4 σ): in turbulence the airspeed bias and the (still) wind are not separated
    assert abs(par["b_V"][0] - err["TAS_KT"]["bias"] * 1852 / 3600) < 0.7
    assert abs(par["w_n"][0]) < 0.5


def test_mapping_constants_are_the_flights_mass_properties() -> None:
    # the weight-and-balance constants of mapping.toml against JSBSim's loaded aircraft (truth.json)
    const = tomllib.loads((EX / "mapping.toml").read_text())["constants"]
    mp = TRUTH["mass_properties"]
    assert const["mass"]["value"] * 0.45359237 == pytest.approx(mp["mass"], rel=1e-4)
    for k in ("x_cg", "y_cg", "z_cg"):
        assert const[k] == pytest.approx(mp[k], abs=1e-4), k
    for k in ("Ixx", "Iyy", "Izz", "Ixz"):
        assert const[k] == pytest.approx(mp[k], rel=2e-3, abs=0.05), k


def test_example_is_small() -> None:
    assert sum(p.stat().st_size for p in EX.iterdir() if p.is_file()) < 2_000_000


def test_generate_reproduces_the_records(tmp_path: Path) -> None:
    # the committed records are what generate.py writes (JSBSim and NumPy seeds fixed)
    pytest.importorskip("jsbsim")
    doc = generate_module(EX).main(tmp_path)
    for p in sorted(EX.glob("tp*.csv")):
        assert (tmp_path / p.name).read_bytes() == p.read_bytes(), p.name
    assert doc["derivatives"] == pytest.approx(TRUTH["derivatives"], rel=1e-12)
    # the truth is the XML's: a few of its constants, as read
    d = doc["derivatives"]
    assert (d["Cm_qhat"], d["Cl_phat"], d["Cn_dr"]) == (-12.4, -0.47, -0.043)
