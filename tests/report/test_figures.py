"""The report's figures as inline SVG, and the model derivatives that paper Fig. 2 plots."""

import re

import numpy as np
import pytest

from aerofit.aero.model import AeroModel, make_term
from aerofit.report.derivatives import FitCovariance, derivative, derivative_std, estimated_variables, nominal_state
from aerofit.report.figures import derivatives_vs_alpha, to_svg, validation_small


def _small(seed):
    t = np.linspace(100.0, 110.0, 2001)
    y = {c: np.sin(t + seed + k) for k, c in enumerate(("p", "r"))}
    return validation_small(t, ["p", "r"], y, {c: 0.9 * v for c, v in y.items()}, y, title=f"m{seed} <held out>")


def test_svg_is_inline_reproducible_and_keeps_its_ids_to_itself():
    a, b = to_svg(_small(0), 'first "one"'), to_svg(_small(1), "second")
    assert a == to_svg(_small(0), 'first "one"')  # no date, fixed hash salt
    assert a.startswith('<svg class="report-figure" role="img" aria-label="first &quot;one&quot;"')
    assert "<?xml" not in a and "<metadata>" not in a and "&lt;held out&gt;" in a  # titles escaped as text
    ids = [set(re.findall(r'\bid="([^"]+)"', s)) for s in (a, b)]
    assert ids[0] and not ids[0] & ids[1]
    for s, own in zip((a, b), ids, strict=True):
        refs = set(re.findall(r"url\(#([^)]+)\)", s)) | set(re.findall(r'href="#([^"]+)"', s))
        assert refs and refs <= own  # each SVG's clip paths are its own
    # at most about 400 points a line: a small multiple stays small
    longest = max(len(_points(d)) for d in re.findall(r'<path d="([^"]+)"', a))
    assert longest <= 450 and len(a) < 60_000


def _model(values):
    terms = [make_term("Cm_0", "Cm", "1", value=values[0]), make_term("Cm_alpha", "Cm", "alpha", value=values[1]),
             make_term("Cm_alpha_mach", "Cm", "alpha*(mach - 0.5)", value=values[2]),
             make_term("Cm_q", "Cm", "qhat", value=values[3]),
             make_term("dCm_alpha_F25", "Cm", "alpha", value=values[4], when={"flap_deg": 25})]
    return AeroModel(terms)


def test_derivatives_are_the_models_slopes_with_their_fits_sigma():
    model = _model([0.02, -1.1, -3.5, -22.0, 0.3])
    cruise, flap = {"flap_deg": 0.0, "gear": "up"}, {"flap_deg": 25.0, "gear": "down"}
    assert estimated_variables(model, "Cm", {"Cm_alpha", "Cm_alpha_mach", "Cm_q"}) == ["alpha", "qhat"]
    a = np.deg2rad(np.array([0.0, 4.0, 8.0]))
    st = nominal_state(a, 0.4, cruise)
    np.testing.assert_allclose(derivative(model, "Cm", "alpha", st, cruise), -1.1 - 3.5 * (0.4 - 0.5), rtol=1e-9)
    np.testing.assert_allclose(derivative(model, "Cm", "alpha", nominal_state(a, 0.4, flap), flap),
                               -1.1 + 0.35 + 0.3, rtol=1e-9)  # the configuration's increment applies
    np.testing.assert_allclose(derivative(model, "Cm", "qhat", st, cruise), -22.0, rtol=1e-9)
    # σ of Cm_alpha + (M - 0.5) Cm_alpha_mach from the base fit's covariance; the increment fit adds its own
    C = np.array([[0.04, -0.3], [-0.3, 4.0]])
    base = FitCovariance(("Cm_alpha", "Cm_alpha_mach"), C)
    inc = FitCovariance(("dCm_alpha_F25",), np.array([[0.01]]))
    g = np.array([1.0, -0.1])
    expect = np.sqrt(g @ C @ g)
    np.testing.assert_allclose(derivative_std(model, "Cm", "alpha", st, cruise, [base, inc]), expect, rtol=1e-6)
    np.testing.assert_allclose(derivative_std(model, "Cm", "alpha", nominal_state(a, 0.4, flap), flap, [base, inc]),
                               np.sqrt(expect ** 2 + 0.01), rtol=1e-6)
    assert np.all(np.isnan(derivative_std(model, "Cm", "qhat", st, cruise, [FitCovariance(("other",), np.eye(1))])))


def test_fit_covariance_from_a_stored_result_keeps_estimates_and_scales_to_sigma_total():
    result = {"names": ["a", "b", "c"], "cov": [[4.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]],
              "parameters": {"a": {"value": 1.0, "std": 2.0, "std_total": 4.0, "fixed": False},
                             "b": {"value": 1.0, "std": 1.0, "std_total": 1.0, "fixed": False},
                             "c": {"value": 0.3, "std": 0.0, "fixed": True}}}
    fc = FitCovariance.from_result(result)
    assert fc.names == ("a", "b")
    np.testing.assert_allclose(fc.cov, [[16.0, 2.0], [2.0, 1.0]])  # correlation kept, σ scaled to σ total
    assert FitCovariance.from_result({"names": ["a"]}) is None


def test_derivative_figure_draws_bands_and_baseline():
    alpha = np.linspace(-2, 10, 21)
    curve = {"mach": 0.4, "value": np.full(21, -1.1), "std": np.full(21, 0.01), "baseline": np.full(21, -1.0)}
    svg = to_svg(derivatives_vs_alpha([{"label": "∂Cm/∂α", "alpha_deg": alpha, "curves": [curve]}], "Cm"), "Cm")
    assert svg.count("<path") > 10 and "∂Cm/∂α" in svg  # text kept as text
    with pytest.raises(ValueError):
        derivatives_vs_alpha([], "empty")


def test_output_error_corrections_move_the_derivative_and_set_its_sigma():
    """Cm_alpha corrected by +0.2 (σ 0.05) at M 0.4: ∂Cm/∂α = −1.1 + 0.2 − 3.5 (0.4 − 0.5); its
    variance the correction's σ² plus (M − 0.5)² Var(Cm_alpha_mach) of the equation-error fit
    (its covariance with Cm_alpha dropped: that parameter is now the output-error estimate)."""
    from aerofit.report.derivatives import corrected_covariances, corrected_model

    model = _model([0.02, -1.1, -3.5, -22.0, 0.3])
    cruise = {"flap_deg": 0.0, "gear": "up"}
    st = nominal_state(np.deg2rad(np.array([0.0, 5.0])), 0.4, cruise)
    C = np.array([[0.04, -0.3], [-0.3, 4.0]])
    fits = [FitCovariance(("Cm_alpha", "Cm_alpha_mach"), C)]
    cm = corrected_model(model, {"Cm_alpha": 0.2, "not_in_model": 1.0})
    np.testing.assert_allclose(derivative(cm, "Cm", "alpha", st, cruise), -1.1 + 0.2 + 0.35, rtol=1e-9)
    np.testing.assert_allclose(derivative(cm, "Cm", "qhat", st, cruise), -22.0, rtol=1e-9)  # not corrected
    assert model.term("Cm_alpha").value == -1.1  # the model itself is left as it was
    covs = corrected_covariances(fits, {"Cm_alpha": 0.05})
    np.testing.assert_allclose(derivative_std(cm, "Cm", "alpha", st, cruise, covs), np.sqrt(0.05 ** 2 + 0.01 * 4.0),
                               rtol=1e-6)
    nan = corrected_covariances(fits, {"Cm_alpha": float("nan")})
    assert np.all(np.isnan(derivative_std(cm, "Cm", "alpha", st, cruise, nan)))  # no σ: no band


def _drawn_ids(svg: str, prefix: str) -> set[str]:
    """Ids (hash prefix removed) of the SVG's groups starting with *prefix* that hold a drawn path."""
    out = set()
    for gid, body in re.findall(r'<g id="s[0-9a-f]+-([^"]+)">(.*?)</g>', svg, re.S):
        if gid.startswith(prefix) and re.search(r'<path d="[^"]+"', body):
            out.add(gid)
    return out


def test_derivative_figure_draws_the_output_error_curve_where_given():
    alpha = np.linspace(-2, 10, 21)
    ee = {"mach": 0.4, "value": np.full(21, -1.1), "std": np.full(21, 0.01), "baseline": np.full(21, -1.0)}
    oe = {**ee, "mach": 0.6, "oe": {"value": np.full(21, -0.9), "std": np.full(21, 0.02)}}
    no_sigma = {**ee, "mach": 0.7, "oe": {"value": np.full(21, -0.8), "std": np.full(21, np.nan)}}
    panels = [{"label": "∂Cm/∂α", "alpha_deg": alpha, "curves": [ee, oe, no_sigma]},
              {"label": "∂Cm/∂q̂", "alpha_deg": alpha, "curves": [ee]}]
    svg = to_svg(derivatives_vs_alpha(panels, "Cm"), "Cm")
    assert _drawn_ids(svg, "oe-") == {"oe-0-1", "oe-band-0-1", "oe-0-2"}  # the band only with a σ
    assert "OE ±2σ" in svg
    plain = to_svg(derivatives_vs_alpha([{**panels[0], "curves": [ee]}], "Cm"), "Cm")
    assert not _drawn_ids(plain, "oe-") and "OE ±2σ" not in plain


_TOKEN = re.compile(r"[MLlzZ]|-?(?:\d+\.?\d*|\.\d+)")


def _points(d: str) -> list[tuple[float, float]]:
    """The vertices of an SVG path of M, L, l and z commands (the SVG grammar: ``2.3.6`` is 2.3, .6)."""
    out, cmd, nums, cur = [], "M", [], (0.0, 0.0)
    for tok in _TOKEN.findall(d) + ["z"]:
        if tok in "MLlzZ":
            cmd, nums = tok, []
            continue
        nums.append(float(tok))
        if len(nums) == 2:
            cur = (cur[0] + nums[0], cur[1] + nums[1]) if cmd == "l" else (nums[0], nums[1])
            out.append(cur)
            nums = []
    return out


def test_svg_is_compact_and_draws_the_same_points():
    """to_svg writes what matplotlib draws with less: every path's vertices those of matplotlib's
    own SVG to 0.1 pt, no indentation, no id nothing refers to; a third smaller or more."""
    import io

    import matplotlib.pyplot as plt

    buf = io.StringIO()
    with plt.rc_context({"svg.fonttype": "none", "svg.hashsalt": "aerofit"}):
        _small(0).savefig(buf, format="svg", metadata={"Date": None})
    raw = buf.getvalue()
    svg = to_svg(_small(0), "m0", tight=False)
    raw_d, new_d = re.findall(r'\bd="([^"]*)"', raw), re.findall(r'\bd="([^"]*)"', svg)
    assert len(raw_d) == len(new_d) > 20
    for a, b in zip(raw_d, new_d, strict=True):
        pa, pb = _points(a), _points(b)
        assert len(pa) == len(pb), (a[:80], b[:80])
        np.testing.assert_allclose(np.array(pb), np.array(pa), atol=0.1 + 1e-9)
    assert "\n" not in svg and "> <" not in svg and "line2d_" not in svg and "figure_1" not in svg
    assert len(svg) < 0.67 * len(raw)
