"""The calibration's uncertainty carried into equation-error estimates (estimate/ee_calibration.py).

Known answers, exact for a linear regression: a β-vane scale factor k_β divides the corrected β
by (1 + k_β), so moving it by σ multiplies the fitted Cl_β by (1 + k_β + σ)/(1 + k_β) and leaves
every other parameter where it was (one regressor column rescaled); the vane bias b_β shifts the
corrected β by −σ/(1 + k_β), which only the intercept takes up, by Cl_β σ/(1 + k_β).  The
propagated σ is then √(g C gᵀ) with the record's correlation.  The maneuver is simulated by
aerofit.sim from the known linear model of test_output_error.py; its β vane reads 4 % high with a
0.002 rad bias, and a calibration record that estimated exactly that corrects it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_output_error import LAT_CONTROLS, aircraft, linear_model, make_maneuver  # noqa: F401  (tests/estimate is on sys.path: pytest prepend import mode)

from aerofit.aero import AeroModel, make_term
from aerofit.errors import EstimationError
from aerofit.estimate import EquationError, maneuver_data
from aerofit.estimate.equation_error.increments import fit_groups
from aerofit.estimate.uncertainty.ee_calibration import propagate_calibration, propagate_workflow
from aerofit.preprocess.compatibility import Calibration, apply_calibration
from aerofit.reconstruct import reconstruct
from aerofit.records import Maneuver

SIG = {"beta": 1e-3, "p": 1e-3, "r": 5e-4, "phi": 1e-3, "ay": 0.02}
K, B, SK, SB, RHO = 0.04, 0.002, 0.005, 0.001, 0.3  # the record: k_β, b_β, their σ and correlation


def cl_model() -> AeroModel:
    """Cl (stability axes) = Cl_0 + Cl_β β + Cl_p p̂s + Cl_r r̂s + Cl_δa δa + Cl_δr δr."""
    spec = {"Cl_0": "1", "Cl_beta": "beta", "Cl_p": "pshat", "Cl_r": "rshat", "Cl_da": "da", "Cl_dr": "dr"}
    return AeroModel([make_term(n, "Cl", r) for n, r in spec.items()], moment_axes="stability")


@pytest.fixture(scope="module")
def case(aircraft):  # noqa: F811
    extra = ("ax", "az", "q", "theta", "psi", "alpha", "V", "qbar", "mach")
    man = make_maneuver(linear_model(), aircraft, LAT_CONTROLS, ("beta", "p", "r", "phi", "ay"), mid="cal", T=14.0,
                        noise=SIG, seed=3, mach=0.45, extra=extra)
    clean = make_maneuver(linear_model(), aircraft, LAT_CONTROLS, ["beta"], mid="cal", T=14.0, mach=0.45)
    n = man.data.n
    beta = np.asarray(clean.data["beta"])
    pre = Maneuver(man.meta, man.data.with_channels(
        {"alpha_vane": np.asarray(man.data["alpha"]), "beta_vane": (1 + K) * beta + B,
         "x_cg": np.zeros(n), "y_cg": np.zeros(n), "z_cg": np.zeros(n)}))
    names = ("k_beta", "b_beta", "b_p", "vn0[cal]")
    corr = np.eye(4)
    corr[0, 1] = corr[1, 0] = RHO
    cal = Calibration(True, "ok", ("cal",), "B9", names, np.array([K, B, 0.0, 150.0]), np.array([SK, SB, 2e-4, 0.1]),
                      np.array([SK, SB, 2e-4, 0.1]), corr, {}, {}, {}, 1, 0.0)
    used = Maneuver(man.meta, reconstruct(Maneuver(man.meta, apply_calibration(pre, cal, aircraft, maneuver_id="cal")),
                                          aircraft).data)
    np.testing.assert_allclose(used.data["beta"], beta, atol=1e-9)  # the correction undid the vane error
    est = EquationError()
    res = est.fit(cl_model(), "Cl", maneuver_data([used], cl_model(), "Cl", b=aircraft.geometry.b,
                                                  cbar=aircraft.geometry.cbar), "G")
    return pre, cal, used, est, res


def test_vane_scale_and_bias_reach_the_estimates_as_the_regression_algebra_says(aircraft, case):  # noqa: F811
    pre, cal, used, est, res = case
    out = propagate_calibration(res, [used], {"cal": pre}, {"cal": cal}, aircraft, estimator=est)
    names = list(out.calibration["names"])
    # b_p (a rate bias) changes the data; the path's initial state vn0 corrects nothing: left out
    assert names == ["B9:k_beta", "B9:b_beta", "B9:b_p"]
    G = np.asarray(out.calibration["sensitivity"])
    i0, ib = out.names.index("Cl_0"), out.names.index("Cl_beta")
    cl_beta = res.values[ib]
    want_k = np.zeros(len(out.names))
    want_k[ib] = cl_beta / (1 + K)
    np.testing.assert_allclose(G[:, 0], want_k, atol=1e-9 * abs(cl_beta))
    want_b = np.zeros(len(out.names))
    want_b[i0] = cl_beta / (1 + K)
    np.testing.assert_allclose(G[:, 1], want_b, atol=1e-9 * abs(cl_beta))
    assert np.max(np.abs(G[:, 2] * 2e-4)) > 0  # the rate bias moves something
    C = np.array([[SK**2, RHO * SK * SB, 0], [RHO * SK * SB, SB**2, 0], [0, 0, 4e-8]])
    np.testing.assert_allclose(out.std_calibration, np.sqrt(np.diag(G @ C @ G.T)), rtol=1e-12)
    assert out.std_calibration[ib] == pytest.approx(abs(cl_beta) * SK / (1 + K), rel=1e-6)
    np.testing.assert_allclose(out.std_total, np.hypot(res.std, out.std_calibration), rtol=1e-12)
    # the fitted values are untouched; the JSON gains the two σ per parameter (additive to §7)
    np.testing.assert_array_equal(out.values, res.values)
    p = out.to_dict()["parameters"]["Cl_beta"]
    assert p["std_total"] == pytest.approx(out.std_total[ib]) and p["std"] == pytest.approx(res.std[ib])
    assert "std_total" not in res.to_dict()["parameters"]["Cl_beta"] and np.isnan(res.std_calibration).all()


def test_workflow_propagation_and_what_it_refuses(aircraft, case):  # noqa: F811
    pre, cal, used, est, res = case
    geo = aircraft.geometry
    data = {"G": {"Cl": maneuver_data([used], cl_model(), "Cl", b=geo.b, cbar=geo.cbar)}}
    wf = fit_groups(cl_model(), data, base_group="G", coefficients=["Cl"], estimator=est)
    out = propagate_workflow(wf, {"G": [used]}, {"cal": pre}, {"cal": cal}, aircraft, estimator=est)
    # the workflow's base fit carries what the single fit's propagation gives
    one = propagate_calibration(res, [used], {"cal": pre}, {"cal": cal}, aircraft, estimator=est)
    r = out.base_fits["Cl"]
    np.testing.assert_allclose(r.calibration["sensitivity"], one.calibration["sensitivity"], rtol=1e-9, atol=1e-12)
    assert r.calibration["names"] == one.calibration["names"]
    # an increment group (the same flight data filed as flap 25 with its own β slope increment):
    # the increments keep their values and σ and gain std_total from their group's propagated fit
    flap = Maneuver(dataclasses.replace(used.meta, maneuver_id="cal25", flap_deg=25.0), used.data)
    pre25 = Maneuver(dataclasses.replace(pre.meta, maneuver_id="cal25", flap_deg=25.0), pre.data)
    inc_model = AeroModel([*cl_model().terms, make_term("dCl_beta_F25", "Cl", "beta", when={"flap_deg": 25.0})],
                          moment_axes="stability")
    data2 = {"G": {"Cl": maneuver_data([used], inc_model, "Cl", b=geo.b, cbar=geo.cbar)},
             "T": {"Cl": maneuver_data([flap], inc_model, "Cl", b=geo.b, cbar=geo.cbar)}}
    wf2 = fit_groups(inc_model, data2, base_group="G", coefficients=["Cl"], estimator=est)
    out2 = propagate_workflow(wf2, {"G": [used], "T": [flap]}, {"cal": pre, "cal25": pre25},
                              {"cal": cal, "cal25": cal}, aircraft, estimator=est)
    (a,), (b,) = wf2.increments, out2.increments
    assert (a.term, a.value, a.std) == (b.term, b.value, b.std) == ("dCl_beta_F25", a.value, a.std)
    assert np.isnan(a.std_total) and b.std_total > b.std and "std_total" in b.to_dict()
    # an attitude bias changes θ, which neither the reconstruction nor a model variable reads: skipped
    att = dataclasses.replace(cal, names=(*cal.names, "b_theta"), values=np.append(cal.values, 0.0),
                              std=np.append(cal.std, 1e-3), std_white=np.append(cal.std_white, 1e-3),
                              correlation=np.eye(len(cal.names) + 1))
    assert propagate_calibration(res, [used], {"cal": pre}, {"cal": att}, aircraft,
                                 estimator=est).calibration["names"] == one.calibration["names"]
    # a maneuver no calibration corrected contributes nothing: the result is returned as fitted
    assert propagate_calibration(res, [used], {}, {}, aircraft, estimator=est) is res
    with pytest.raises(EstimationError, match="failed"):
        propagate_calibration(res, [used], {"cal": pre}, {"cal": dataclasses.replace(cal, success=False)}, aircraft)
    with pytest.raises(EstimationError, match="no preprocessed revision"):
        propagate_calibration(res, [used], {}, {"cal": cal}, aircraft)


def test_an_automatic_band_is_held_for_the_refits(aircraft, case, monkeypatch):  # noqa: F811
    """A fit in the band chosen from the data is propagated in that band: each refit with a
    calibration parameter moved uses the band the fit chose, not a band chosen again (a band that
    moved between refits would enter the finite-difference sensitivity).  The closed form of the
    k_β column holds in any fixed band: the band filter is linear, so a rescaled β column still
    rescales Cl_β alone."""
    pre, cal, used, _, _ = case
    est = EquationError(band_hz="auto")
    res = est.fit(cl_model(), "Cl", maneuver_data([used], cl_model(), "Cl", b=aircraft.geometry.b,
                                                  cbar=aircraft.geometry.cbar), "G")
    band = res.settings["band_hz"]
    assert res.settings["band_rule"] == "auto" and isinstance(band, float)
    seen = []
    fit = EquationError.fit

    def spy(self, *a, **k):
        seen.append(self.band_hz)
        return fit(self, *a, **k)

    monkeypatch.setattr(EquationError, "fit", spy)
    out = propagate_calibration(res, [used], {"cal": pre}, {"cal": cal}, aircraft, estimator=est)
    assert len(seen) >= 3 and set(seen) == {band}
    ib = out.names.index("Cl_beta")
    G = np.asarray(out.calibration["sensitivity"])
    want = np.zeros(len(out.names))
    want[ib] = res.values[ib] / (1 + K)
    np.testing.assert_allclose(G[:, 0], want, atol=1e-9 * abs(res.values[ib]))
