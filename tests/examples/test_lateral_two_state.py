"""examples/lateral-two-state through the command line, scored against its truth.

Provenance: the record is flown by the example's own six-degree-of-freedom simulation
(examples/lateral-two-state/generate.py, not aerofit's simulator) with the body-axis linear
model of its truth.json, constant air density and white sensor noise; the test runs the
README's commands on a new database and checks the primary lateral-directional derivatives
within 3σ and 5 % of the truth: by equation error with its σ, by output error (the two-state
form, measured β an input) with the colored-residual σ, because the measured inputs carry
sensor noise into the moment equations (process noise, colored residuals) that the
Cramér-Rao σ of white residuals does not carry.
"""

from __future__ import annotations

import json

import pytest
from walkthrough import ROOT
from walkthrough import run as run_walkthrough

EX = ROOT / "examples" / "lateral-two-state"
PRIMARY = ("Cl_beta", "Cl_p", "Cl_da", "Cn_beta", "Cn_r", "Cn_dr")
OE_ESTIMATE = ("Cl_beta", "Cl_p", "Cl_r", "Cl_da", "Cl_dr", "Cn_beta", "Cn_p", "Cn_r", "Cn_da", "Cn_dr")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    """The README's commands as they stand (tests/examples/walkthrough.py), their JSON by stem."""
    out = run_walkthrough(EX, tmp_path_factory.mktemp("lateral_two_state"))
    assert [k for k, _ in out["fit-oe"]["results"][0]["parameters"].items()] == list(OE_ESTIMATE)
    return {**out, "truth": json.loads((EX / "truth.json").read_text())}


@pytest.mark.parametrize("method, sigma", [("fit-ee", "std"), ("fit-oe", "std_colored")])
def test_primary_derivatives_within_three_sigma_and_five_percent(run: dict, method: str, sigma: str) -> None:
    truth = run["truth"]["model"]
    params = {k: v for r in run[method]["results"] for k, v in r["parameters"].items()}
    for k in PRIMARY:
        p = params[k]
        z, rel = abs(p["value"] - truth[k]) / p[sigma], abs(p["value"] / truth[k] - 1)
        assert z < 3.0 and rel < 0.05, (method, k, p["value"], p[sigma], truth[k])


def test_the_two_state_fit_reads_beta_from_the_record_at_its_constant_density(run: dict) -> None:
    (oe,) = run["fit-oe"]["results"]
    assert oe["converged"] is True and "loading rho (0.9093 kg/m^3)" in oe["message"]
    # the measured inputs' noise colours the residuals: the corrected σ are larger than the
    # Cramér-Rao ones on every parameter (why the primary check uses them)
    assert all(v["std_colored"] > 1.5 * v["std"] for v in oe["parameters"].values())
