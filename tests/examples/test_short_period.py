"""examples/short-period through the command line, scored against its truth.

Provenance: the record is flown by the example's own longitudinal simulation
(examples/short-period/generate.py, not aerofit's simulator) with the linear model of its
truth.json, constant air density, the total thrust along a thrust line tilted 3 deg, and white
sensor noise; the test runs the README's commands on a new database and checks the primary
short-period derivatives within 3σ and 5 % of the truth, by equation error and by output error.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aerofit.cli import main

EX = Path(__file__).resolve().parents[2] / "examples" / "short-period"
PRIMARY = ("CL_alpha", "Cm_alpha", "Cm_q", "Cm_de")


def _within(p: dict, truth: float) -> tuple[float, float]:
    return abs(p["value"] - truth) / p["std"], abs(p["value"] / truth - 1)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    tmp = tmp_path_factory.mktemp("short_period")
    db = ["--db", str(tmp / "db"), "-q"]
    truth = json.loads((EX / "truth.json").read_text())
    init = ",".join(f"{k}={v:.6g}" for k, v in truth["initial_state"].items())
    steps = {
        "init": ["db", "init"],
        "import": ["db", "import", str(EX / "sp_elevator_3211.csv"), "--map", str(EX / "mapping.toml"),
                   "--aircraft", str(EX / "aircraft.toml")],
        "group": ["db", "group", "define", "sp", "--types", "elevator_*"],
        "preprocess": ["preprocess", "--group", "sp"],
        "reconstruct": ["reconstruct", "--group", "sp"],
        "fit-ee": ["fit-ee", str(EX / "model.toml"), "--group", "sp"],
        "fit-oe": ["fit-oe", "short-period@sp", "--group", "sp", "--trim", "none", "--initial", init,
                   "--outputs", "V,alpha,theta,q,ax,az", "--solver", "gauss-newton", "--no-save",
                   *[a for k in truth["model"] for a in ("-e", k)]],
    }
    out: dict[str, dict] = {"truth": truth}
    for name, args in steps.items():
        js = tmp / f"{name}.json"
        assert main([*db, *args, "--json", str(js)]) == 0, name
        out[name] = json.loads(js.read_text())
    return out


def test_air_data_come_from_the_constant_density_and_thrust_from_its_tilted_line(run: dict) -> None:
    (pre,) = run["preprocess"]["maneuvers"]
    assert any("density altitude" in n for n in pre["notes"]), pre["notes"]
    (rec,) = run["reconstruct"]["maneuvers"]
    assert set(rec["coefficients"]) >= {"CL", "CD", "Cm"} and "CY" not in rec["coefficients"]
    (oe,) = run["fit-oe"]["results"]
    assert "loading rho" in oe["message"] and oe["converged"] is True


@pytest.mark.parametrize("method", ["fit-ee", "fit-oe"])
def test_primary_derivatives_within_three_sigma_and_five_percent(run: dict, method: str) -> None:
    truth = run["truth"]["model"]
    params = ({k: v for r in run[method]["results"] for k, v in r["parameters"].items()})
    for k in PRIMARY:
        z, rel = _within(params[k], truth[k])
        assert z < 3.0 and rel < 0.05, (method, k, params[k]["value"], params[k]["std"], truth[k])
    if method == "fit-oe":  # the elevator's lift too, by output error
        z, rel = _within(params["CL_de"], truth["CL_de"])
        assert z < 3.0 and rel < 0.05, (params["CL_de"], truth["CL_de"])
