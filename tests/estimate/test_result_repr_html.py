"""``_repr_html_`` of the fit results (Jupyter): valid HTML holding every estimated parameter."""

from __future__ import annotations

from html.parser import HTMLParser

import numpy as np
import pytest
from test_equation_error import TRUTH as EE_TRUTH
from test_equation_error import lat_data, lat_model
from test_output_error import LAT_CONTROLS, LAT_OUT, linear_model, make_maneuver

from aerofit.estimate.equation_error.regression import EquationError
from aerofit.estimate.output_error.estimator import fit_output_error

VOID = {"br", "hr", "img", "meta", "link", "input", "col", "wbr"}


class _Cells(HTMLParser):
    """Checks the nesting (every element closed by its own end tag) and collects the cells' text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.cells: list[str] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag not in VOID:
            self.stack.append(tag)
        if tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
            return
        self.stack.pop()
        if tag in ("td", "th") and self._cell is not None:
            self.cells.append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _cells(text: str) -> list[str]:
    p = _Cells()
    p.feed(text)
    p.close()
    assert not p.errors and not p.stack, (p.errors, p.stack)
    assert text.startswith("<div") and text.endswith("</div>")
    return p.cells


def test_equation_error_result_html_lists_each_estimate_with_its_sigma():
    model = lat_model(Cl_dr={"value": 0.012, "fixed": True})  # a held term: counted, not listed
    r = EquationError().fit(model, "Cl", lat_data(noise=1e-4), group="CCGU-lat")
    cells = _cells(r._repr_html_())
    estimated = [n for n in EE_TRUTH if n != "Cl_dr"]
    for n in estimated:
        i = cells.index(n)
        assert "±" in cells[i + 1]  # value ± σ beside the name
    assert "Cl_dr" not in cells and "1 held or without data, not shown" in r._repr_html_()
    assert "F" in " ".join(cells) and "CCGU-lat" in cells and str(r.n_samples) in cells


@pytest.fixture(scope="module")
def oe_result():
    from test_output_error import AIRCRAFT

    from aerofit.aircraft import Aircraft

    ac = Aircraft.from_dict(AIRCRAFT)
    m = make_maneuver(linear_model(), ac, LAT_CONTROLS, LAT_OUT, mid="lat", mach=0.46, noise={o: 1e-4 for o in LAT_OUT})
    start = linear_model({"Cn_beta": 0.13, "Cn_r": -0.10}, name="ee")
    return fit_output_error(start, [m], ac, estimate=["Cn_beta", "Cn_r"], outputs=LAT_OUT, cost="wls")


def test_output_error_result_html_lists_each_estimate_and_the_fit(oe_result):
    assert oe_result.success
    cells = _cells(oe_result._repr_html_())
    for n in oe_result.parameter_names:
        i = cells.index(n)
        assert "±" in cells[i + 1] and "±" in cells[i + 2]  # value and increment, each ± σ
    assert any(c.startswith("F ") for c in cells) and "lat" in cells
    assert np.isfinite(oe_result.std_colored).all()


def test_calibration_and_validation_results_render_their_numbers():
    # Constructed records with known numbers: the calibration's estimates to their σ's digits with
    # their units, the undetermined parameter named; the validation's mean F and checks per axis
    # and set (mean of 90 and 94 = 92.0 %).
    from types import SimpleNamespace

    from aerofit.preprocess.compatibility import Calibration
    from aerofit.validate.compare import ManeuverValidation, ValidationResult

    cal = Calibration(success=True, message="converged", maneuvers=("m1", "m2"), block="B1",
                      names=("b_ax", "k_alpha"), values=np.array([0.0123, 0.041]), std=np.array([0.0011, 0.0032]),
                      std_white=np.array([0.001, 0.003]), correlation=np.eye(2), held={"b_V": 0.0},
                      noise_std={}, fit={}, nfev=7, cost=1.0,
                      undetermined={"b_V": {"reason": "σ above the threshold", "std": 2.0}})
    cells = _cells(cal._repr_html_())
    assert cells[3:9] == ["b_ax", "12.3 ± 1.1 ×10⁻³", "m/s**2", "k_alpha", "41.0 ± 3.2 ×10⁻³", "1"]
    assert cells[cells.index("held as not determined") + 1] == "b_V"
    score = lambda F: [SimpleNamespace(F=F)]  # noqa: E731
    check = lambda ok: [SimpleNamespace(passed=ok)]  # noqa: E731
    mans = [ManeuverValidation(f"m{i}", "elevator_doublet", "longitudinal", 0.4, "cruise", i == 1, np.zeros(2), {}, {},
                               {}, {"orig": score(F0), "new": score(F1)}, {"orig": check(False), "new": check(True)})
            for i, (F0, F1) in enumerate(((85.0, 90.0), (87.0, 94.0)))]
    cells = _cells(ValidationResult(("orig", "new"), mans)._repr_html_())
    row = cells.index("all: longitudinal")
    assert cells[row + 1:row + 3] == ["86.0 % (0/2)", "92.0 % (2/2)"]
    row = cells.index("held out: longitudinal")
    assert cells[row + 1:row + 3] == ["87.0 % (0/1)", "94.0 % (1/1)"]
