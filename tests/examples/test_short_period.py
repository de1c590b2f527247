"""examples/short-period through the command line, scored against its truth.

Provenance: the record is flown by the example's own longitudinal simulation
(examples/short-period/generate.py, not aerofit's simulator) with the linear model of its
truth.json, constant air density, the total thrust along a thrust line tilted 3 deg, and white
sensor noise; the test runs the README's commands on a new database and checks the primary
short-period derivatives within 3σ and 5 % of the truth, by equation error and by output error.
"""

from __future__ import annotations

import json

import pytest
from walkthrough import ROOT
from walkthrough import run as run_walkthrough

EX = ROOT / "examples" / "short-period"
PRIMARY = ("CL_alpha", "Cm_alpha", "Cm_q", "Cm_de")


def _within(p: dict, truth: float) -> tuple[float, float]:
    return abs(p["value"] - truth) / p["std"], abs(p["value"] / truth - 1)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    """The README's commands as they stand (tests/examples/walkthrough.py), their JSON by stem."""
    out = run_walkthrough(EX, tmp_path_factory.mktemp("short_period"))
    truth = json.loads((EX / "truth.json").read_text())
    # the README gives the flight card's initial states: the trimmed state of truth.json
    init = ",".join(f"{k}={v:.6g}" for k, v in truth["initial_state"].items())
    assert f"--initial {init} " in (EX / "README.md").read_text()
    return {**out, "truth": truth}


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
