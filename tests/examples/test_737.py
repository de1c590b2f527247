"""examples/737 end to end: the README's walkthrough, run line by line through aerofit's command
line (tests/examples/walkthrough.py), on JSBSim's Boeing 737 records, scored against JSBSim's own
aerodynamics (``truth.json``).

Known answers and their provenance: ``truth.json`` holds the derivatives of JSBSim's 737 model
read from its XML (``examples/737/generate.py``: ``truth``) at the flown α and Mach, and the
sensor errors put into the records.  Criterion: within 5 % and 3 σ of the truth.  Most
derivatives do not meet it here; ``SHORTFALL`` gives the measured numbers and the bound met,
which is what is asserted (README "Results": the data compatibility refused in light turbulence,
so the records go uncalibrated; the q/α̇ collinearity with the 737's large Cmadot; output error
without a gust model, with the yaw damper's feedback in the rudder).
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import pytest
from walkthrough import ROOT, check, generate_module, run, scores

from aerofit.cli import main

EX = ROOT / "examples" / "737"
TRUTH = json.loads((EX / "truth.json").read_text())

# method → parameter → the relative error bound met where the criterion is not: measured value ± σ
# against the truth, error, distance in σ
SHORTFALL = {
    "ee": {
        "CL_alpha": 0.05,  # 4.1754 ± 0.0147 vs 4.3478: −4.0 %, 11.7 σ (the α vane's +3 % scale, uncalibrated)
        "Cm_alpha": 0.57,  # −0.2714 ± 0.0207 vs −0.6: −54.8 %, 15.9 σ
        "Cm_qhat": 1.40,  # −63.98 ± 2.15 vs −27: +137 %, 17.2 σ
        "Cl_beta": 0.16,  # −0.0766 ± 0.0077 vs −0.09: −14.9 %, 1.7 σ
        "Cl_phat": 0.12,  # −0.3553 ± 0.0252 vs −0.4: −11.2 %, 1.8 σ
        "Cl_da": 0.11,  # 0.0713 ± 0.0042 vs 0.0795: −10.3 %, 2.0 σ
        "Cn_beta": 0.06,  # 0.2461 ± 0.0034 vs 0.26: −5.3 %, 4.1 σ
        "Cn_rhat": 0.06,  # −0.3699 ± 0.0287 vs −0.35: +5.7 %, 0.7 σ
    },
    "oe": {
        "Cm_alpha": 0.56,  # −0.2754 ± 0.0961: −54.1 %, 3.4 σ
        "Cm_qhat": 1.25,  # −59.96 ± 10.35 vs −27: +122 %, 3.2 σ
        "Cl_beta": 0.92,  # −0.1711 ± 0.0333 vs −0.09: +90 %, 2.4 σ
        "Cl_phat": 0.45,  # −0.5721 ± 0.0829 vs −0.4: +43 %, 2.1 σ
        "Cl_da": 0.22,  # 0.0958 ± 0.0149 vs 0.0795: +20.5 %, 1.1 σ
        "Cn_beta": 0.37,  # 0.3533 ± 0.0429 vs 0.26: +35.9 %, 2.2 σ
        "Cn_rhat": 2.7,  # −1.2725 ± 0.3679 vs −0.35: +264 %, 2.5 σ
        "Cn_dr": 0.37,  # −0.2715 ± 0.0282 vs −0.2: +35.8 %, 2.5 σ
    },
}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("b737")


@pytest.fixture(scope="module")
def results(workdir: Path) -> dict:
    return run(EX, workdir)


@pytest.mark.parametrize("method", ["ee", "oe"])
def test_primary_derivatives_against_jsbsim(results: dict, method: str) -> None:
    check(scores(results, method, TRUTH["derivatives"]), SHORTFALL[method])


def test_calibration_is_refused_in_light_turbulence(results: dict, workdir: Path) -> None:
    # why the walkthrough has no calibrate line: on these records the data compatibility fails
    # (exit 1) with the defaults (k_alpha −0.59: beyond ±0.5, rejected) and with the other
    # examples' calibration options (no decrease of the cost); the records stay uncorrected
    cwd = os.getcwd()
    os.chdir(workdir)
    try:
        assert main(["-q", "--db", "737-db", "calibrate", "--group", "cruise", "--json", "cal.json"]) == 1
    finally:
        os.chdir(cwd)
    (block,) = json.loads((workdir / "cal.json").read_text())["blocks"]
    assert block["success"] is False
    assert block["parameters"]["k_alpha"]["value"] < -0.5


def test_mapping_constants_are_the_flights_mass_properties() -> None:
    # the weight-and-balance constants of mapping.toml against JSBSim's loaded aircraft (truth.json)
    const = tomllib.loads((EX / "mapping.toml").read_text())["constants"]
    mp = TRUTH["mass_properties"]
    assert set(const) == set(mp)
    for k in ("x_cg", "y_cg", "z_cg"):
        assert const[k] == pytest.approx(mp[k], abs=1e-4), k
    for k in ("mass", "Ixx", "Iyy", "Izz", "Ixz"):
        assert const[k] == pytest.approx(mp[k], rel=1e-6), k
    assert const["Ixz"] < 0  # JSBSim's inertia/ixz-slugs_ft2 is positive: the sign turned


def test_generate_reproduces_the_records(tmp_path: Path) -> None:
    pytest.importorskip("jsbsim")
    doc = generate_module(EX).main(tmp_path)
    for p in sorted(EX.glob("bt*.csv")):
        assert (tmp_path / p.name).read_bytes() == p.read_bytes(), p.name
    assert doc["derivatives"] == pytest.approx(TRUTH["derivatives"], rel=1e-12)
    # the truth is the XML's: a few of its constants, as read
    d = doc["derivatives"]
    assert (d["Cm_qhat"], d["Cm_adothat"], d["Cl_phat"], d["Cn_rhat"], d["Cn_dr"]) == (-27.0, -16.0, -0.4, -0.35, -0.2)
    assert round(d["CL_alpha"], 6) == round(1 / 0.23, 6)
    assert sum(p.stat().st_size for p in EX.iterdir() if p.is_file()) < 1_000_000
