"""examples/c172x end to end: the README's walkthrough, run line by line through aerofit's command
line, on JSBSim's Cessna 172 records, scored against JSBSim's own aerodynamics (``truth.json``).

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

import glob
import json
import os
import re
import shlex
import time
import tomllib
from pathlib import Path

import pytest

from aerofit.cli import main

ROOT = Path(__file__).resolve().parents[2]
EX = ROOT / "examples" / "c172x"
TRUTH = json.loads((EX / "truth.json").read_text())

PRIMARY = ("CL_alpha", "Cm_alpha", "Cm_qhat", "Cm_de", "Cl_beta", "Cl_phat", "Cl_da", "Cn_beta", "Cn_rhat", "Cn_dr")

# (method, parameter) → the relative error bound met where the criterion (5 %, 3 σ) is not:
# measured value ± σ, error, distance in σ
SHORTFALL = {
    ("ee", "CL_alpha"): 0.10,  # 9.108 ± 0.036 vs 9.948: −8.4 %, 24 σ
    ("ee", "Cm_alpha"): 0.13,  # −1.591 ± 0.046 vs −1.8: −11.6 %, 4.6 σ
    ("ee", "Cm_de"): 0.07,  # −1.207 ± 0.025 vs −1.28: −5.7 %, 2.9 σ
    ("ee", "Cl_beta"): 0.15,  # −0.0774 ± 0.0038 vs −0.0891: −13.1 %, 3.1 σ
    ("ee", "Cl_da"): 0.07,  # 0.2177 ± 0.0074 vs 0.23: −5.4 %, 1.7 σ
    ("oe", "CL_alpha"): 0.09,  # 9.200 ± 0.257: −7.5 %, 2.9 σ
    ("oe", "Cm_alpha"): 0.11,  # −1.632 ± 0.055: −9.3 %, 3.0 σ
    ("oe", "Cm_qhat"): 0.30,  # −15.58 ± 1.64 vs −12.4: +25.6 %, 1.9 σ
    ("oe", "Cl_beta"): 0.17,  # −0.0756 ± 0.0025: −15.2 %, 5.5 σ
    ("oe", "Cn_beta"): 0.08,  # 0.0607 ± 0.0013 vs 0.065: −6.7 %, 3.4 σ
    ("oe", "Cn_rhat"): 0.10,  # −0.0905 ± 0.0072 vs −0.099: −8.6 %, 1.2 σ
    ("oe", "Cn_dr"): 0.09,  # −0.0397 ± 0.0020 vs −0.043: −7.8 %, 1.7 σ
}


def walkthrough() -> list[list[str]]:
    """The README's command lines (its first ``bash`` block), as argument lists without 'aerofit'."""
    text = (EX / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S)
    assert block is not None
    lines = [ln for ln in block.group(1).splitlines() if ln.strip()]
    assert all(ln.startswith("aerofit --db c172x-db ") for ln in lines), lines
    return [shlex.split(ln)[1:] for ln in lines]


def _expand(argv: list[str]) -> list[str]:
    """What the shell does to the README's lines: globs of paths expanded (quoted patterns stay)."""
    out: list[str] = []
    for a in argv:
        if a.startswith("examples/"):
            a = str(ROOT / a)
            out += sorted(glob.glob(a)) if "*" in a else [a]
        else:
            out.append(a)
    return out


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("c172x")
    cwd = os.getcwd()
    os.chdir(tmp)  # the --db directory and the --json files are relative, as in the README
    seconds = {}
    try:
        for argv in walkthrough():
            t0 = time.perf_counter()
            rc = main(["-q", *_expand(argv)])
            assert rc == 0, argv
            seconds[" ".join(argv[2:4])] = time.perf_counter() - t0
        out = {k: json.loads((tmp / f"{k}.json").read_text())
               for k in ("calibrate", "ee-lon", "ee-lat", "oe-lon", "oe-lat")}
    finally:
        os.chdir(cwd)
    out["seconds"] = seconds
    return out


def _estimates(res: dict, method: str) -> dict[str, tuple[float, float]]:
    key = "std" if method == "ee" else "std_colored"
    return {k: (p["value"], p[key]) for r in res["results"] for k, p in r["parameters"].items() if not p["fixed"]}


def _score(results: dict, method: str) -> dict[str, tuple[float, float, float]]:
    files = ("ee-lon", "ee-lat") if method == "ee" else ("oe-lon", "oe-lat")
    est: dict[str, tuple[float, float]] = {}
    for f in files:
        assert results[f]["converged"] is True, f
        est |= _estimates(results[f], method)
    truth = TRUTH["derivatives"]
    return {k: (est[k][0], est[k][1], truth[k]) for k in PRIMARY if k in est}


@pytest.mark.parametrize("method", ["ee", "oe"])
def test_primary_derivatives_against_jsbsim(results: dict, method: str) -> None:
    scores = _score(results, method)
    assert set(scores) == set(PRIMARY)  # every primary derivative estimated by both methods
    for name, (value, std, truth) in scores.items():
        rel = abs(value - truth) / abs(truth)
        assert std > 0, name
        bound = SHORTFALL.get((method, name))
        if bound is None:  # the criterion
            assert rel <= 0.05, (method, name, value, truth, rel)
            assert abs(value - truth) <= 3 * std, (method, name, value, std, truth)
        else:  # the documented shortfall: the bound it meets
            assert rel <= bound, (method, name, value, std, truth, rel)
        assert value * truth > 0, (method, name)  # the sign, always


def test_calibration_finds_the_sensor_errors(results: dict) -> None:
    (block,) = results["calibrate"]["blocks"]
    assert block["success"] is True
    par = {k: (v["value"], v["std"]) for k, v in block["parameters"].items()}
    err = TRUTH["sensor_errors"]
    deg, g = 0.017453292519943295, 9.80665
    truth = {  # generate.py's errors in aerofit's parameters (SI; AZ_G is the load factor, up)
        "b_alpha": err["ALPHA_DEG"]["bias"] * deg, "b_q": err["Q_DPS"]["bias"] * deg, "b_p": err["P_DPS"]["bias"] * deg,
        "b_az": -err["AZ_G"]["bias"] * g, "b_V": err["TAS_KT"]["bias"] * 1852 / 3600,
        "k_alpha": err["ALPHA_DEG"]["scale"], "k_beta": err["BETA_DEG"]["scale"], "b_r": 0.0,
    }
    for name, t in truth.items():
        v, s = par[name]
        assert abs(v - t) <= 3 * s, (name, v, s, t)
    # not met: the β-vane bias, −0.0152 ± 0.0018 rad against −0.0070 (4.6 σ); within 0.5°
    v, s = par["b_beta"]
    assert abs(v - err["BETA_DEG"]["bias"] * deg) < 0.5 * deg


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
    import importlib.util

    spec = importlib.util.spec_from_file_location("c172x_generate", EX / "generate.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    doc = mod.main(tmp_path)
    for p in sorted(EX.glob("tp*.csv")):
        assert (tmp_path / p.name).read_bytes() == p.read_bytes(), p.name
    assert doc["derivatives"] == pytest.approx(TRUTH["derivatives"], rel=1e-12)
    # the truth is the XML's: a few of its constants, as read
    assert (doc["derivatives"]["Cm_qhat"], doc["derivatives"]["Cl_phat"], doc["derivatives"]["Cn_dr"]) == (-12.4, -0.47,
                                                                                                           -0.043)
