"""Output-error estimation through aerofit's 6-DOF simulation (issue 7).

Known answers: every "measured" maneuver here is simulated by aerofit.sim with a known truth
model (a linear stability-derivative model of a generic 8 t business jet, values assumed and
plausible, nothing S-3B specific), so the parameters to recover are known exactly.  Noise, biases
and initial-state offsets are injected with fixed seeds and known values.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from aerofit.aero.model import AeroModel, make_term
from aerofit.aircraft import Aircraft
from aerofit.estimate.output_error.estimator import (
    Correction,
    OutputErrorEstimator,
    OutputErrorResult,
    average_by_mach,
    fit_output_error,
)
from aerofit.estimate.output_error.problem import SimBatch
from aerofit.records import Maneuver, ManeuverMeta, TimeHistory

AIRCRAFT = {
    "name": "generic-jet",
    "geometry": {"S": 30.0, "b": 16.0, "cbar": 2.0, "ref_point": [0.0, 0.0, 0.0]},
    "mass": {"empty_mass": 8000.0, "empty_cg": [0.0, 0.0, 0.0], "Ixx": 3.0e4, "Iyy": 5.0e4, "Izz": 7.5e4, "Ixz": 1.5e3},
}
MASS = {"mass": 8000.0, "Ixx": 3.0e4, "Iyy": 5.0e4, "Izz": 7.5e4, "Ixz": 1.5e3}

# name: (coefficient, regressor, truth value) -- lift/drag forces, stability-axis moments
TRUTH = {
    "CL_0": ("CL", "1", 0.25), "CL_alpha": ("CL", "alpha", 5.5), "CL_q": ("CL", "qhat", 4.0), "CL_de": ("CL", "de", 0.4),
    "CD_0": ("CD", "1", 0.025), "CD_a2": ("CD", "alpha*alpha", 0.3),
    "Cm_0": ("Cm", "1", 0.02), "Cm_alpha": ("Cm", "alpha", -0.8), "Cm_q": ("Cm", "qhat", -12.0), "Cm_de": ("Cm", "de", -1.2),
    "CY_beta": ("CY", "beta", -0.6), "CY_dr": ("CY", "dr", 0.15),
    "Cl_beta": ("Cl", "beta", -0.08), "Cl_p": ("Cl", "pshat", -0.45), "Cl_r": ("Cl", "rshat", 0.1),
    "Cl_da": ("Cl", "da", 0.12), "Cl_dr": ("Cl", "dr", 0.01),
    "Cn_beta": ("Cn", "beta", 0.1), "Cn_p": ("Cn", "pshat", -0.03), "Cn_r": ("Cn", "rshat", -0.15),
    "Cn_da": ("Cn", "da", -0.005), "Cn_dr": ("Cn", "dr", -0.07),
}
LAT_OUT = ["beta", "p", "r", "phi", "ay"]
LON_OUT = ["alpha", "q", "theta", "az"]


def linear_model(changes=None, name="truth", table=TRUTH):
    vals = {k: v[2] for k, v in table.items()}
    vals.update(changes or {})
    return AeroModel([make_term(k, c, r, value=vals[k]) for k, (c, r, _) in table.items()], name=name)


def doublet(t, start, width, amp):
    return amp * (((t > start) & (t <= start + width)).astype(float) - ((t > start + width) & (t <= start + 2 * width)))


@pytest.fixture(scope="module")
def aircraft():
    return Aircraft.from_dict(AIRCRAFT)


def make_maneuver(model, aircraft, controls, outputs, *, mid="m1", V=150.0, h=3000.0, T=12.0, dt=0.04,
                  mach=None, x0_change=None, noise=None, bias=None, seed=0, extra=None, thrust=None, wind=None):
    """Simulate *model* (trimmed at V, h; recorded controls about trim) into a measured Maneuver
    (in the NED wind ``wind(t)`` -> (n, 3) when given, recorded as ``wind_n wind_e wind_d``)."""
    from aerofit.sim import SimModel, build_inputs, initial_state, simulate
    from aerofit.sim.trim import trim_longitudinal

    n = int(round(T / dt)) + 1
    t = np.arange(n) * dt
    ch = {k: np.full(n, v) for k, v in MASS.items()}
    ch.update({"V": np.full(n, V), "h": np.full(n, h)})
    ch.update({k: f(t) for k, f in controls.items()})
    if thrust is not None:
        ch["Fx_T"] = thrust(t)
    sm = SimModel(aircraft, aero=model, alpha_dot_pass=False)
    W = None if wind is None else np.asarray(wind(t), float)
    inp = build_inputs(aircraft, TimeHistory(t, ch, name=mid), wind_ned=np.zeros(3) if W is None else W)
    tr = trim_longitudinal(sm, inp)
    if x0_change:
        ic = dict(V=V, alpha=tr.alpha, beta=0.0, phi=0.0, theta=tr.theta, psi=0.0, p=0.0, q=0.0, r=0.0, h=h)
        ic.update({k: ic[k] + v for k, v in x0_change.items()})
        tr = dataclasses.replace(tr, x0=initial_state(**ic))
    res = simulate(sm, inp, tr, mode="increments")
    assert not res.diverged[0], res.summary()
    rng = np.random.default_rng(seed)
    data = dict(ch)
    for o in sorted(set(outputs) | set(extra or ())):  # sorted: a reproducible noise draw order
        y = np.array(res.output(o)[0])
        if noise and o in noise:
            y = y + noise[o] * rng.standard_normal(n)
        if bias and o in bias:
            y = y + bias[o]
        data[o] = y
    if W is not None:
        data.update({"wind_n": W[:, 0], "wind_e": W[:, 1], "wind_d": W[:, 2]})
    return Maneuver(ManeuverMeta(mid, mach_nominal=mach if mach is not None else float("nan")), TimeHistory(t, data, name=mid))


LAT_CONTROLS = {"dr": lambda t: doublet(t, 1.0, 1.0, 0.05), "da": lambda t: doublet(t, 6.0, 1.0, 0.05)}
LON_CONTROLS = {"de": lambda t: doublet(t, 1.0, 1.0, 0.03)}


@pytest.fixture(scope="module")
def lat_maneuver(aircraft):
    return make_maneuver(linear_model(), aircraft, LAT_CONTROLS, LAT_OUT, mid="lat", mach=0.46)


# ---------------------------------------------------------------------------------- known answers
def test_calibrated_wind_channels_fly_the_maneuver_in_its_gusts(aircraft):
    """A lateral maneuver flown (truth values) through a known slow gust history, recorded in
    its wind channels as a calibration writes them: with calibrated_wind the fit recovers the
    truth exactly (noise-free); flown in calm air the same fit is biased."""
    gust = lambda t: np.column_stack([0.0 * t, 2.0 * np.sin(0.5 * t), 0.5 * np.sin(0.7 * t + 1.0)])  # noqa: E731
    m = make_maneuver(linear_model(), aircraft, LAT_CONTROLS, LAT_OUT, mid="gusty", mach=0.46, wind=gust)
    start = linear_model({"Cn_beta": 0.13, "Cn_r": -0.10, "Cn_dr": -0.05, "Cl_p": -0.35}, name="ee")
    names = ["Cn_beta", "Cn_r", "Cn_dr", "Cl_p"]
    truth = np.array([TRUTH[n][2] for n in names])
    flown = fit_output_error(start, [m], aircraft, estimate=names, outputs=LAT_OUT, cost="wls",
                             sim_options={"calibrated_wind": True})
    assert flown.success, flown.summary()
    np.testing.assert_allclose(flown.value, truth, rtol=1e-6)
    calm = fit_output_error(start, [m], aircraft, estimate=names, outputs=LAT_OUT, cost="wls")
    assert np.max(np.abs(calm.value / truth - 1.0)) > 0.01, calm.value


def test_noise_free_data_recovers_truth(aircraft, lat_maneuver):
    # Start 30-50 % off; noise-free data generated with the truth values -> exact recovery.
    start = linear_model({"Cn_beta": 0.13, "Cn_r": -0.10, "Cn_dr": -0.05, "Cl_p": -0.35}, name="ee")
    res = fit_output_error(start, [lat_maneuver], aircraft, estimate=["Cn_beta", "Cn_r", "Cn_dr", "Cl_p"],
                           outputs=LAT_OUT, cost="wls")
    assert res.success, res.summary()
    truth = np.array([TRUTH[n][2] for n in ("Cn_beta", "Cn_r", "Cn_dr", "Cl_p")])
    np.testing.assert_allclose(res.value, truth, rtol=1e-6)
    np.testing.assert_allclose(res.increment, truth - res.base, rtol=1e-6)
    assert res.solver == "nl2sol" and res.iterations >= 2 and len(res.history) >= 2
    assert res.history[0].cost > 1e6 * res.history[-1].cost  # convergence history from the solver's iterates
    # corrected model: the EE model with the increments applied
    np.testing.assert_allclose(res.model.theta[res.model.parameter_indices(["Cn_beta", "Cl_p"])], truth[[0, 3]], rtol=1e-6)
    d = res.to_dict()
    assert d["method"] == "output_error" and d["converged"] is True
    assert set(d["parameters"]["Cn_r"]) >= {"value", "std", "fixed"} and d["parameters"]["Cn_r"]["fixed"] is False
    assert set(d["fit"]["p"]) == {"F", "U", "Ub", "Uv", "Uc", "R2"} and d["fit"]["p"]["F"] > 99.99
    mf = res.maneuvers[0]
    assert mf.measured.shape == mf.simulated.shape == mf.simulated_start.shape == (lat_maneuver.data.n, 5)
    assert np.max(np.abs(mf.simulated_start - mf.measured)) > 1e3 * np.max(np.abs(mf.simulated - mf.measured))


def test_lateral_directional_increment_terms_and_fig3_ratio(aircraft, lat_maneuver):
    # The paper's Eq. (15): ΔCn_β, ΔCn_r, ΔCn_δr added to a wrong equation-error model.
    ee = {"Cn_beta": 0.08, "Cn_r": -0.20, "Cn_dr": -0.06}
    model = linear_model(ee, name="ee")
    incs = [Correction.new_term("dCn_beta", "Cn", "beta"), Correction.new_term("dCn_r", "Cn", "rshat"),
            Correction.new_term("dCn_dr", "Cn", "dr")]
    res = fit_output_error(model, [lat_maneuver], aircraft, estimate=incs, outputs=LAT_OUT)
    assert res.success, res.summary()
    want = np.array([TRUTH[k][2] - ee[k] for k in ("Cn_beta", "Cn_r", "Cn_dr")])
    np.testing.assert_allclose(res.increment, want, rtol=1e-6)
    assert res.reference_names == ("Cn_beta", "Cn_r", "Cn_dr")  # found by same-regressor matching
    np.testing.assert_allclose(res.ratio, want / np.array(list(ee.values())), rtol=1e-6)
    assert [t.name for t in res.model.terms][-3:] == ["dCn_beta", "dCn_r", "dCn_dr"]


def test_noisy_data_within_three_sigma_and_ml_noise_converges(aircraft):
    # White noise of known σ; ML re-estimates R.  Provenance of the bounds: Cramér-Rao (M⁻¹).
    sig = {"beta": 2e-3, "p": 2e-3, "r": 1e-3, "phi": 3e-3, "ay": 0.05}
    man = make_maneuver(linear_model(), aircraft, LAT_CONTROLS, LAT_OUT, mid="noisy", T=16.0, noise=sig, seed=7)
    start = linear_model({"Cn_beta": 0.13, "Cn_r": -0.10, "Cn_dr": -0.05}, name="ee")
    res = fit_output_error(start, [man], aircraft, estimate=["Cn_beta", "Cn_r", "Cn_dr"], outputs=LAT_OUT, cost="ml")
    assert res.success, res.summary()
    truth = np.array([0.1, -0.15, -0.07])
    z = (res.value - truth) / res.std
    assert np.all(np.abs(z) < 3.0), z
    assert np.all(res.std > 0) and np.all(res.std < 0.05 * np.abs(truth))
    # the ML noise estimate converges to the injected σ ...
    np.testing.assert_allclose(res.noise_std, [sig[o] for o in LAT_OUT], rtol=0.1)
    # ... and, more sharply, to the sample std of the noise actually injected (same seed)
    rng = np.random.default_rng(7)
    injected = np.array([np.std(sig[o] * rng.standard_normal(man.data.n)) for o in sorted(set(LAT_OUT))])
    sample = dict(zip(sorted(set(LAT_OUT)), injected, strict=True))
    np.testing.assert_allclose(res.noise_std, [sample[o] for o in LAT_OUT], rtol=0.02)
    passes = {h.outer for h in res.history}
    assert len(passes) >= 2  # R was re-estimated between solves
    assert res.cost < res.cost_start


def test_diverging_start_is_reported(aircraft, lat_maneuver):
    # Cn_beta = -0.5: directionally unstable, sideslip leaves the envelope within seconds.
    start = linear_model({"Cn_beta": -0.5}, name="bad")
    with pytest.warns(RuntimeWarning, match="did not converge"):
        res = fit_output_error(start, [lat_maneuver], aircraft, estimate=["Cn_beta"], outputs=LAT_OUT)
    assert not res.success and res.status == "diverged_at_start"
    assert res.divergences and res.divergences[0].phase == "start" and res.divergences[0].maneuver == "lat"
    assert "envelope" in res.divergences[0].reason or "non-finite" in res.divergences[0].reason
    assert 0.0 < res.divergences[0].time < 12.0
    assert "diverged" in res.message and np.all(np.isnan(res.std))
    assert res.to_dict()["converged"] is False


def test_bounds_hold_the_estimate(aircraft, lat_maneuver):
    start = linear_model({"Cn_r": -0.25}, name="ee")
    res = fit_output_error(start, [lat_maneuver], aircraft, estimate=[Correction("Cn_r", bounds=(-1.0, -0.17))],
                           outputs=LAT_OUT, cost="wls")
    assert res.value[0] == pytest.approx(-0.17, abs=1e-9)


# ----------------------------------------------------------------- nuisance parameters, several maneuvers
def test_joint_fit_with_initial_state_and_bias_nuisance(aircraft):
    # Two maneuvers fitted at once; maneuver "b" starts with p0 = 0.03 rad/s and its ay sensor
    # reads 0.08 m/s² high: both recovered as per-maneuver nuisance parameters.
    truth = linear_model()
    ma = make_maneuver(truth, aircraft, LAT_CONTROLS, LAT_OUT, mid="a", T=8.0)
    mb = make_maneuver(truth, aircraft, {"dr": lambda t: doublet(t, 0.5, 1.5, -0.04)}, LAT_OUT, mid="b", T=8.0,
                       V=170.0, x0_change={"p": 0.03}, bias={"ay": 0.08})
    start = linear_model({"Cn_beta": 0.12, "Cl_beta": -0.06}, name="ee")
    res = fit_output_error(start, [ma, mb], aircraft, estimate=["Cn_beta", "Cl_beta"], outputs=LAT_OUT, cost="wls",
                           initial_states=["p"], output_biases=["ay"])
    assert res.success, res.summary()
    np.testing.assert_allclose(res.value, [0.1, -0.08], rtol=1e-6)
    nu = dict(zip(res.nuisance_names, res.nuisance, strict=True))
    assert nu["x0.p@b"] == pytest.approx(0.03, rel=1e-6) and abs(nu["x0.p@a"]) < 1e-8
    assert nu["bias.ay@b"] == pytest.approx(0.08, rel=1e-6) and abs(nu["bias.ay@a"]) < 1e-8
    assert res.maneuver_ids == ("a", "b") and res.cov.shape == (6, 6)


def test_sensitivities_come_from_one_batched_call(aircraft, lat_maneuver):
    # Every Jacobian = ONE simulate() call with 2·p·M perturbed trajectories (central), and the
    # central and forward differences agree (smooth fixed-step RK4 outputs).
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    model = linear_model({"Cn_beta": 0.12}, name="ee")
    inner = AerofitSimProblem(model, [lat_maneuver], aircraft, outputs=LAT_OUT)
    calls: list[int] = []

    class Counting:
        def __getattr__(self, name):
            return getattr(inner, name)

        def simulate(self, thetas, which, x0_offsets=None) -> SimBatch:
            calls.append(len(which))
            return inner.simulate(thetas, which, x0_offsets)

    est = OutputErrorEstimator(["Cn_beta", "Cn_r", "Cn_dr"], LAT_OUT, cost="wls")
    res = est.fit_problem(Counting(), model)
    assert res.success
    # + the final covariance's, unless the solver stopped where it took its last Jacobian (then
    # those sensitivities are reused)
    final_is_last = np.array_equal(np.asarray(res.history[-1].x), np.asarray(res.increment))
    assert max(calls) == 6 and calls.count(6) == len(res.history) + (0 if final_is_last else 1)
    assert set(calls) == {1, 6}
    assert sum(calls) == res.n_trajectories

    from aerofit.estimate.output_error.estimator import _Fit, _resolve

    jac = {}
    for scheme in ("central", "forward"):
        e2 = OutputErrorEstimator(["Cn_beta", "Cn_r", "Cn_dr"], LAT_OUT, sensitivity=scheme)
        fit = _Fit(e2, inner, _resolve(model, e2.estimate), model)
        jac[scheme] = fit.sensitivities(np.zeros(3))[0]
    scale = np.max(np.abs(jac["central"]), axis=0)
    assert np.max(np.abs(jac["central"] - jac["forward"]) / scale) < 1e-5


# ------------------------------------------------------------------------------ accuracy statistics
def test_colored_residual_correction(aircraft, lat_maneuver):
    # Residuals colored by a first-order filter (time constant 0.4 s >> dt = 0.04 s) make the
    # conventional bounds optimistic (Morelli & Klein, AIAA 95-3499): the corrected std is larger.
    # White residuals: both agree.
    from scipy.signal import lfilter

    rng = np.random.default_rng(3)
    n = lat_maneuver.data.n
    sig = {"beta": 2e-3, "p": 2e-3, "r": 1e-3, "phi": 3e-3, "ay": 0.05}
    a = math.exp(-0.04 / 0.4)
    data = dict(lat_maneuver.data.channels)
    white = dict(data)
    for o in LAT_OUT:
        e = rng.standard_normal(n)
        colored = lfilter([math.sqrt(1 - a * a)], [1, -a], e)
        data[o] = lat_maneuver.data[o] + sig[o] * colored
        white[o] = lat_maneuver.data[o] + sig[o] * e
    ratios = {}
    for kind, d in (("colored", data), ("white", white)):
        man = Maneuver(lat_maneuver.meta, TimeHistory(lat_maneuver.data.t, d, name="lat"))
        res = fit_output_error(linear_model(name="ee"), [man], aircraft, estimate=["Cn_beta", "Cn_r", "Cn_dr"],
                               outputs=LAT_OUT)
        ratios[kind] = res.std_colored / res.std
    assert np.all(ratios["colored"] > 1.8), ratios
    assert np.all((ratios["white"] > 0.6) & (ratios["white"] < 1.4)), ratios


# ------------------------------------------------------------------------- other problem structures
def test_longitudinal_only_fit_with_measured_lateral_states(aircraft):
    # A longitudinal fit while the lateral axis moves (aileron doublet): beta, p, r, phi are taken
    # from the measured channels.  Overridden states are interpolated linearly between samples,
    # so recovery is to the interpolation error, not to rounding.
    controls = {"de": lambda t: doublet(t, 1.0, 1.0, 0.03), "da": lambda t: doublet(t, 3.0, 1.0, 0.03)}
    truth = linear_model()
    man = make_maneuver(truth, aircraft, controls, LON_OUT, mid="lon", T=8.0, dt=0.02, extra=["beta", "p", "r", "phi"])
    start = linear_model({"Cm_alpha": -0.6, "Cm_q": -9.0, "Cm_de": -1.0}, name="ee")
    est = ["Cm_alpha", "Cm_q", "Cm_de"]
    res = fit_output_error(start, [man], aircraft, estimate=est, outputs=LON_OUT, cost="wls",
                           sim_options={"measured_states": ("beta", "p", "r", "phi")})
    assert res.success, res.summary()
    np.testing.assert_allclose(res.value, [-0.8, -12.0, -1.2], rtol=2e-3)
    # the same with the lateral states held at their trim values (no lateral motion at all)
    man2 = make_maneuver(truth, aircraft, LON_CONTROLS, LON_OUT, mid="lon2", T=8.0)
    res2 = fit_output_error(start, [man2], aircraft, estimate=est, outputs=LON_OUT, cost="wls",
                            sim_options={"hold_states": ("beta", "p", "r", "phi")})
    np.testing.assert_allclose(res2.value, [-0.8, -12.0, -1.2], rtol=1e-6)


def test_altitude_can_be_held(aircraft):
    # Analytic case: holding h writes the initial altitude into the state at every RK4 stage, so
    # the simulated h is the trimmed h0 = 3000 m at every sample, while the same elevator doublet
    # flown free climbs and sinks by metres (the case of the user report: --hold-states h refused).
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    man = make_maneuver(linear_model(), aircraft, LON_CONTROLS, LON_OUT, mid="lonh", T=8.0)
    outs = ["h", "q"]
    sims = {}
    for label, held in (("free", ()), ("held", ("h",))):
        prob = AerofitSimProblem(linear_model(), [man], aircraft, outputs=outs, hold_states=held)
        sims[label] = prob.simulate(np.asarray(prob.theta0, float)[None, :], np.array([0]), None).outputs[0]
    np.testing.assert_allclose(sims["held"][:, 0], 3000.0, rtol=0, atol=1e-9)
    assert np.ptp(sims["free"][:, 0]) > 1.0
    # the pitch response is the same to the density change of a few metres
    np.testing.assert_allclose(sims["held"][:, 1], sims["free"][:, 1], atol=1e-3)


def test_measured_attitude_override_is_continuous_through_heading_180(aircraft):
    # Measured θ overrides the integrated attitude at every RK4 stage.  The quaternion rebuilt
    # from (φ, θ, ψ) changes sign where ψ passes ±180° (ψ/2 jumps by π); mixed into one RK4 step
    # the two signs gave φ jumps of ~1e-3 rad there, and a residual that jumps when a parameter
    # moves by 1e-6 (false convergence of the fits of the campaign's B6-07).  Flat earth, no
    # wind: the same maneuver flown at another heading must give the same φ, β, p, r.
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    controls = {"dr": lambda t: doublet(t, 1.0, 1.0, 0.08), "da": lambda t: doublet(t, 4.0, 1.0, 0.06)}
    man = make_maneuver(linear_model(), aircraft, controls, LAT_OUT, mid="hdg", T=10.0, dt=0.02,
                        extra=["V", "alpha", "q", "theta", "psi"])
    outs = ["phi", "beta", "p", "r", "psi"]
    sims = {}
    for label, psi0 in (("north", 0.0), ("south", math.pi - 0.02)):
        psi = (np.asarray(man.data["psi"]) + psi0 + math.pi) % (2 * math.pi) - math.pi
        m = Maneuver(man.meta, man.data.with_channels({"psi": psi}))
        prob = AerofitSimProblem(linear_model(), [m], aircraft, outputs=outs, trim="general",
                                 measured_states=("V", "alpha", "q", "theta"))
        sims[label] = prob.simulate(np.asarray(prob.theta0, float)[None, :], np.array([0]), None).outputs[0]
    south_psi = sims["south"][:, 4]
    assert south_psi.max() > 3.1 and south_psi.min() < -3.1  # the heading passes ±180° (wrapped output)
    np.testing.assert_allclose(sims["south"][:, :4], sims["north"][:, :4], atol=1e-9)


def test_linear_derivative_model_with_speed_regressor_and_recorded_thrust(aircraft):
    # Body-axis derivative model with V/V0 regressors (the classic published form), thrust from
    # a recorded Fx_T channel stepping 2 kN; the estimated CX/CZ/Cm parameters change the trim,
    # so every perturbed trajectory is re-trimmed.
    table = {
        "CX_0": ("CX", "1", -0.03), "CX_V": ("CX", "V/150 - 1", -0.05), "CX_alpha": ("CX", "alpha", 0.3),
        "CZ_0": ("CZ", "1", -0.3), "CZ_alpha": ("CZ", "alpha", -5.5), "CZ_V": ("CZ", "V/150 - 1", -0.1),
        "CZ_q": ("CZ", "qhat", -4.0), "CZ_de": ("CZ", "de", -0.4),
        "Cm_0": ("Cm", "1", 0.02), "Cm_alpha": ("Cm", "alpha", -0.8), "Cm_q": ("Cm", "qhat", -12.0),
        "Cm_de": ("Cm", "de", -1.2),
    }

    def body_model(changes=None, name="truth"):
        vals = {k: v[2] for k, v in table.items()} | dict(changes or {})
        return AeroModel([make_term(k, c, r, value=vals[k]) for k, (c, r, _) in table.items()], force_axes="body",
                         moment_axes="body", name=name)

    truth = body_model()
    thrust = lambda t: 9000.0 + 2000.0 * (t > 4.0)  # noqa: E731
    man = make_maneuver(truth, aircraft, LON_CONTROLS, ["V", "alpha", "q", "theta"], mid="lin", T=10.0,
                        thrust=thrust)
    start = body_model({"CX_V": -0.02, "CZ_alpha": -5.0, "Cm_q": -10.0}, name="ee")
    res = fit_output_error(start, [man], aircraft, estimate=["CX_V", "CZ_alpha", "Cm_q"],
                           outputs=["V", "alpha", "q", "theta"], cost="wls")
    assert res.success, res.summary()
    np.testing.assert_allclose(res.value, [-0.05, -5.5, -12.0], rtol=1e-6)


# ----------------------------------------------------------------------------- per-Mach averaging
def _fake(res: OutputErrorResult, mid: str, mach: float, inc, std) -> OutputErrorResult:
    mf = dataclasses.replace(res.maneuvers[0], maneuver_id=mid, mach=mach)
    return dataclasses.replace(res, maneuvers=(mf,), increment=np.asarray(inc, float), std=np.asarray(std, float),
                               std_colored=np.asarray(std, float))


def test_average_by_mach_weighted_and_fig3(aircraft, lat_maneuver):
    from matplotlib.figure import Figure

    model = linear_model({"Cn_beta": 0.08, "Cn_r": -0.2}, name="ee")
    r0 = fit_output_error(model, [lat_maneuver], aircraft, estimate=["Cn_beta", "Cn_r"], outputs=LAT_OUT, cost="wls")
    rs = [_fake(r0, "m1", 0.30, [0.010, -0.02], [0.001, 0.002]),
          _fake(r0, "m2", 0.31, [0.020, -0.04], [0.002, 0.002]),
          _fake(r0, "m3", 0.50, [0.030, -0.03], [0.003, 0.003])]
    failed = dataclasses.replace(rs[0], success=False, status="diverged_at_start")
    avg = average_by_mach(rs + [failed])
    assert avg.mach.tolist() == pytest.approx([0.305, 0.50])
    w = np.array([1 / 0.001**2, 1 / 0.002**2])
    assert avg.increment[0, 0] == pytest.approx((w @ [0.010, 0.020]) / w.sum())
    assert avg.std[0, 0] == pytest.approx(1 / math.sqrt(w.sum()))
    assert avg.increment[0, 1] == pytest.approx(-0.03) and avg.count[0].tolist() == [2, 2]
    # Birge ratio by hand: mean 0.012, chi2 = (0.002/0.001)^2 + (0.008/0.002)^2 = 20 on 1 dof;
    # the second parameter: two corrections 0.01 from their mean at sigma 0.002, chi2 = 50
    assert avg.birge[0].tolist() == pytest.approx([math.sqrt(20.0), math.sqrt(50.0)])
    assert avg.std_scaled[0, 0] == pytest.approx(avg.std[0, 0] * math.sqrt(20.0))
    # one maneuver at Mach 0.5: no scatter to judge by, the standard error as it is
    assert np.isnan(avg.birge[1]).all() and avg.std_scaled[1].tolist() == avg.std[1].tolist()
    assert avg.ratio[1, 0] == pytest.approx(0.030 / 0.08)
    assert len(avg.excluded) == 1 and "not converged" in avg.excluded[0]
    fig = avg.plot()
    assert isinstance(fig, Figure) and len(fig.axes) == 1 and len(fig.axes[0].get_lines()) >= 2
    # the averaged corrections as a Mach-spline increment term of a new model version
    corr = avg.corrected_model(model)
    t = corr.term("dCn_beta")
    assert [d.variable for d in t.dims] == ["mach"] and np.allclose(t.value, avg.increment[:, 0])
    assert isinstance(r0.plot(), Figure)
    assert "Cn_beta" in r0.summary() and r0.to_pandas().shape[0] == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert avg.to_pandas().shape[0] == 4 and avg.to_dict()["mach"] == pytest.approx([0.305, 0.5])
    assert avg.to_dict()["parameters"][avg.parameter_names[0]]["birge"][1] is None


# --------------------------------------------------------------- spline nodes, one by one, failures
SPLINE = {"mach": {"knots": [0.35, 0.55], "degree": 1}}


def spline_model(cnb_nodes, name):
    """The linear model with Cn_beta nodal-linear in Mach (values at Mach 0.35 and 0.55)."""
    terms = [make_term(k, c, r, value=v) for k, (c, r, v) in TRUTH.items() if k != "Cn_beta"]
    return AeroModel(terms + [make_term("Cn_beta", "Cn", "beta", spline=SPLINE, value=list(cnb_nodes))], name=name)


@pytest.fixture(scope="module")
def two_mach(aircraft):
    # Truth: Cn_beta rises with Mach, 0.09 at M 0.35 -> 0.12 at M 0.55 (the paper's Fig. 3 trend).
    # V = 125 and 175 m/s at 3000 m (a = 328.6 m/s): Mach 0.38 and 0.53.
    truth = spline_model([0.09, 0.12], "truth")
    extra = ["V", "alpha", "q", "theta"]
    return [make_maneuver(truth, aircraft, LAT_CONTROLS, LAT_OUT, mid=f"m{int(V)}", V=V, T=10.0, extra=extra)
            for V in (125.0, 175.0)]


def test_spline_node_increments_joint_and_lateral_only(aircraft, two_mach):
    # Increments on both Mach nodes of Cn_beta, from two maneuvers at two Mach numbers at once.
    start = spline_model([0.12, 0.09], "ee")
    names = ["Cn_beta[mach=0.35]", "Cn_beta[mach=0.55]"]
    res = fit_output_error(start, two_mach, aircraft, estimate=names + ["Cn_r"], outputs=LAT_OUT, cost="wls")
    assert res.success, res.summary()
    np.testing.assert_allclose(res.value, [0.09, 0.12, -0.15], rtol=1e-6)
    # naming the term estimates every node; a lateral-directional-only fit takes V, α, q, θ from
    # the measured channels (interpolated between samples: recovery to that error only)
    res2 = fit_output_error(start, two_mach, aircraft, estimate=["Cn_beta"], outputs=LAT_OUT, cost="wls",
                            sim_options={"measured_states": ("V", "alpha", "q", "theta")})
    assert res2.success and res2.parameter_names == tuple(names)
    np.testing.assert_allclose(res2.value, [0.09, 0.12], rtol=2e-3)


def test_fit_each_maneuver_then_average_shows_mach_trend(aircraft, two_mach):
    # One constant ΔCn_β per maneuver on a constant equation-error Cn_β = 0.10: each correction
    # is the truth's local slope minus 0.10 (Mach varies little within a lateral maneuver).
    from aerofit.estimate import fit_output_error_each

    ee = linear_model(name="ee")
    res = fit_output_error_each(ee, two_mach, aircraft, [Correction.new_term("dCn_beta", "Cn", "beta")], LAT_OUT,
                                cost="wls")
    assert [r.maneuver_ids for r in res] == [("m125",), ("m175",)] and all(r.success for r in res)
    avg = average_by_mach(res)
    local = 0.09 + 0.03 * (avg.mach - 0.35) / 0.20  # truth at each maneuver's nominal Mach
    np.testing.assert_allclose(avg.increment[:, 0], local - 0.10, atol=3e-4)
    assert avg.increment[1, 0] > avg.increment[0, 0]  # rising Cn_beta correction with Mach
    np.testing.assert_allclose(avg.ratio[:, 0], avg.increment[:, 0] / 0.10)
    # the new model version: dCn_beta nodal in Mach at the two points, Cn_beta kept
    new = avg.corrected_model(ee)
    d = new.term("dCn_beta")
    assert new.name == "ee+oe" and [dd.variable for dd in d.dims] == ["mach"]
    np.testing.assert_allclose(d.value, avg.increment[:, 0])
    assert new.term("Cn_beta").value == pytest.approx(0.10)


def test_non_converging_fit_is_reported_not_raised(aircraft, lat_maneuver):
    start = linear_model({"Cn_beta": 0.13, "Cn_r": -0.10, "Cn_dr": -0.05}, name="ee")
    with pytest.warns(RuntimeWarning, match="did not converge"):
        res = fit_output_error(start, [lat_maneuver], aircraft, estimate=["Cn_beta", "Cn_r", "Cn_dr"],
                               outputs=LAT_OUT, cost="wls", max_iterations=1)
    assert not res.success and res.iterations <= 1
    assert res.status == "10" and "iteration" in res.message.lower()
    assert res.cost < res.cost_start and np.all(np.isfinite(res.value))
    assert res.to_dict()["converged"] is False and "NOT CONVERGED" in res.summary()


def test_colored_information_equals_the_direct_double_sum():
    # Analytic identity: the frequency-domain form must equal Σ_i Σ_j A(i)ᵀ R(j-i) A(j) with the
    # biased correlations R(k) = (1/n) Σ_t e(t) e(t+k)ᵀ, summed directly (O(n²)), for odd and
    # even n, with missing samples (zeros) in the residuals.
    from aerofit.estimate.output_error.estimator import colored_information

    rng = np.random.default_rng(3)
    for n in (37, 64):
        A = rng.standard_normal((n, 3, 4))
        e = np.cumsum(rng.standard_normal((n, 3)), axis=0)  # strongly colored
        e[5:9, 1] = 0.0
        R = {k: sum(np.outer(e[t], e[t + k]) for t in range(n - k)) / n for k in range(n)}
        direct = np.zeros((4, 4))
        for i in range(n):
            for j in range(n):
                Rk = R[j - i] if j >= i else R[i - j].T
                direct += A[i].T @ Rk @ A[j]
        np.testing.assert_allclose(colored_information(A, e), direct, rtol=1e-10, atol=1e-10 * np.abs(direct).max())


def test_gauss_newton_with_r_at_every_iterate_reaches_the_relaxation_optimum(aircraft):
    # The book's ML Gauss-Newton (R re-estimated at every iterate) and the relaxation (NL2SOL
    # solves between R updates) minimise the same likelihood: the same optimum (parameters to
    # 1e-2 σ, det R to 1e-8 relative), within 3σ of the truth, in fewer simulated trajectories.
    sig = {"beta": 2e-3, "p": 2e-3, "r": 1e-3, "phi": 3e-3, "ay": 0.05}
    man = make_maneuver(linear_model(), aircraft, LAT_CONTROLS, LAT_OUT, mid="gn", T=16.0, noise=sig, seed=11)
    start = linear_model({"Cn_beta": 0.13, "Cn_r": -0.10, "Cn_dr": -0.05, "Cl_p": -0.35}, name="ee")
    est = ["Cn_beta", "Cn_r", "Cn_dr", "Cl_p"]
    res = {s: fit_output_error(start, [man], aircraft, estimate=est, outputs=LAT_OUT, cost="ml", solver=s)
           for s in ("nl2sol", "gauss-newton")}
    gn, rel = res["gauss-newton"], res["nl2sol"]
    assert gn.success and gn.status == "converged" and gn.solver == "gauss-newton", gn.summary()
    assert rel.success
    assert np.max(np.abs(gn.value - rel.value) / rel.std) < 1e-2
    det = {k: float(np.prod(np.asarray(r.noise_std) ** 2)) for k, r in res.items()}
    assert abs(det["gauss-newton"] - det["nl2sol"]) / det["nl2sol"] < 1e-8
    truth = np.array([TRUTH[n][2] for n in est])
    assert np.all(np.abs((gn.value - truth) / gn.std) < 3.0)
    np.testing.assert_allclose(gn.std, rel.std, rtol=1e-3)
    assert gn.n_trajectories < rel.n_trajectories
    assert gn.iterations <= 10 and len(gn.history) == gn.iterations + 1  # one record per sensitivity run
    # an iteration limit that stops it early is a non-converged result, said so
    with pytest.warns(RuntimeWarning, match="did not converge"):
        short = fit_output_error(start, [man], aircraft, estimate=est, outputs=LAT_OUT, cost="ml",
                                 solver="gauss-newton", max_iterations=1)
    assert not short.success and short.status == "max_iterations"
    assert short.to_dict()["converged"] is False


def test_constant_density_flies_at_the_density_altitude_without_an_altitude_channel(aircraft):
    # Analytic: with density ρ given, the simulated q̄ is ½ρV² at every sample (the altitude held
    # at the ISA density altitude), the record needs no altitude channel, and the fit of a record
    # flown at that density recovers the truth; the same record fitted through the ISA of its
    # (integrated) altitude is biased where thrust climbs the aircraft.
    from aerofit.atmosphere import density_altitude, isa
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    rho = 0.7927
    h_rho = density_altitude(rho)
    assert abs(float(isa(h_rho).density) - rho) < 1e-12
    thrust = lambda t: 9000.0 + 6000.0 * (t > 2.0)  # noqa: E731  (climbs: density falls under ISA)
    man = make_maneuver(linear_model(), aircraft, LON_CONTROLS, LON_OUT + ["V"], mid="rho", T=12.0, h=h_rho,
                        thrust=thrust)
    prob_free = AerofitSimProblem(linear_model(), [man], aircraft, outputs=["h", "V"])
    climb = np.ptp(prob_free.simulate(prob_free.theta0[None, :], np.array([0]), None).outputs[0][:, 0])
    assert climb > 10.0
    no_h = Maneuver(man.meta, TimeHistory(man.data.t, {k: man.data[k] for k in man.data.channels if k != "h"}, name="rho"))
    with_qbar = Maneuver(man.meta, no_h.data.with_channels({"qbar": np.zeros(no_h.data.n)}))
    prob = AerofitSimProblem(linear_model(), [with_qbar], aircraft, outputs=["qbar", "V", "h"], density=rho,
                             hold_states=("h",))
    out = prob.simulate(prob.theta0[None, :], np.array([0]), None).outputs[0]
    np.testing.assert_allclose(out[:, 0], 0.5 * rho * out[:, 1] ** 2, rtol=1e-12)
    np.testing.assert_allclose(out[:, 2], h_rho, atol=1e-9)
    # a record flown at constant density: the truth, where the ISA fit is off
    prob_rec = AerofitSimProblem(linear_model(), [no_h], aircraft, outputs=LON_OUT, density=rho)
    rec = prob_rec.simulate(prob_rec.theta0[None, :], np.array([0]), None).outputs[0]
    data = no_h.data.with_channels({o: rec[:, j] for j, o in enumerate(LON_OUT)})
    const = Maneuver(man.meta, data.with_channels({"h": np.full(data.n, h_rho)}))
    start = linear_model({"Cm_alpha": -0.6, "Cm_q": -9.0, "Cm_de": -1.0}, name="ee")
    est = ["Cm_alpha", "Cm_q", "Cm_de"]
    res = fit_output_error(start, [Maneuver(man.meta, data)], aircraft, estimate=est, outputs=LON_OUT, cost="wls",
                           sim_options={"density": rho})
    assert res.success, res.summary()
    np.testing.assert_allclose(res.value, [-0.8, -12.0, -1.2], rtol=1e-6)
    isa_fit = fit_output_error(start, [const], aircraft, estimate=est, outputs=LON_OUT, cost="wls")
    # off by ~5e-4 relative (the 17 m climb changes the ISA density by 0.2 %): 100x the tolerance above
    assert np.max(np.abs(isa_fit.value / np.array([-0.8, -12.0, -1.2]) - 1)) > 1e-4
    with pytest.raises(Exception, match="density must be a positive number"):
        AerofitSimProblem(linear_model(), [no_h], aircraft, outputs=["q"], density=-1.0)


def test_given_initial_states_start_an_untrimmed_run(aircraft):
    # Analytic: the simulated outputs at t0 are the given initial states, not the record's
    # first sample (here corrupted by a 0.01 rad spike on α, which the measured start copies).
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    man = make_maneuver(linear_model(), aircraft, LON_CONTROLS, ["V", "alpha", "q", "theta", "h"], mid="x0",
                        T=10.0)
    true0 = {k: float(man.data[k][0]) for k in ("V", "alpha", "theta", "q", "h")}
    spiked = man.data.with_channels({"alpha": np.r_[man.data["alpha"][0] + 0.01, man.data["alpha"][1:]]})
    bad = Maneuver(man.meta, spiked)
    given = dict(true0)
    prob = AerofitSimProblem(linear_model(), [bad], aircraft, outputs=["V", "alpha", "theta", "q"], trim="none",
                             initial_values=given)
    out = prob.simulate(prob.theta0[None, :], np.array([0]), None).outputs[0]
    np.testing.assert_allclose(out[0], [true0["V"], true0["alpha"], true0["theta"], true0["q"]], rtol=0, atol=1e-12)
    prob_meas = AerofitSimProblem(linear_model(), [bad], aircraft, outputs=["alpha"], trim="none")
    assert abs(prob_meas.simulate(prob_meas.theta0[None, :], np.array([0]), None).outputs[0][0, 0] - true0["alpha"]) > 9e-3
    # per maneuver, and bad names refused
    AerofitSimProblem(linear_model(), [bad], aircraft, outputs=["q"], trim="none", initial_values={"x0": given})
    with pytest.raises(Exception, match="not an initial state"):
        AerofitSimProblem(linear_model(), [bad], aircraft, outputs=["q"], trim="none", initial_values={"gamma": 0.0})
    with pytest.raises(Exception, match="use trim='none'"):
        AerofitSimProblem(linear_model(), [bad], aircraft, outputs=["q"], initial_values=given)


def test_measured_variables_feed_the_model_the_record_and_raw_rates_are_variables(aircraft, lat_maneuver):
    # Analytic: with measured_variables=("beta",) the model's β is the record's β channel, not the
    # simulated sideslip, while the states are integrated: the simulated side-force coefficient
    # is CY_beta·β_rec(t) + CY_dr·δr(t) at every sample (inputs are exact at the samples), here
    # with β_rec a made-up signal the flight never had; and a raw-rate regressor, a CY term on
    # "p*0.5", adds CY_p·0.5·p(t) of the simulated roll rate.
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    t = lat_maneuver.data.t
    fake_beta = 0.02 * np.sin(1.3 * t)
    data = lat_maneuver.data.with_channels({"beta": fake_beta, "CY": np.zeros(len(t))})
    table = {"CY_beta": ("CY", "beta", -0.6), "CY_dr": ("CY", "dr", 0.15), "CY_p": ("CY", "p*0.5", -0.05),
             "Cl_beta": ("Cl", "beta", -0.08), "Cl_p": ("Cl", "pshat", -0.45),
             "Cn_beta": ("Cn", "beta", 0.1), "Cn_r": ("Cn", "rshat", -0.15), "Cn_dr": ("Cn", "dr", -0.07),
             **{k: TRUTH[k] for k in ("CL_0", "CL_alpha", "CD_0", "Cm_0", "Cm_alpha", "Cm_q", "Cm_de")}}
    model = linear_model(table=table)
    prob = AerofitSimProblem(model, [Maneuver(lat_maneuver.meta, data)], aircraft, outputs=["CY", "p", "beta"],
                             measured_variables=("beta",))
    out = prob.simulate(prob.theta0[None, :], np.array([0]), None).outputs[0]
    dr = np.asarray(data["dr"])  # a symmetric aircraft trims with the rudder at zero: δr as recorded
    np.testing.assert_allclose(out[:, 0], -0.6 * fake_beta + 0.15 * dr - 0.05 * 0.5 * out[:, 1], rtol=0, atol=1e-12)
    assert np.max(np.abs(out[:, 1])) > 1e-2  # the roll rate term is exercised
    assert np.max(np.abs(out[:, 2] - fake_beta)) > 1e-3  # the simulated β is its own
    with pytest.raises(Exception, match="not aero model variables"):
        AerofitSimProblem(model, [lat_maneuver], aircraft, outputs=["p"], measured_variables=("adothat",))


def test_lateral_two_state_fit_with_measured_sideslip_as_input(aircraft):
    # The lateral two-state form (states p, r; β a measured input): the fit reads the model's β
    # from the record (measured_variables) and fits only p and r.  Noise-free: the truth to the
    # error of interpolating the sampled β linearly between samples (as measured states are).
    # With noise on β, p, r: within 3σ and 1 % of the truth.  A noisy input acts as process noise
    # on ṗ and ṙ, which the Cramér-Rao bounds of white residuals do not carry (its bias grows
    # with σ_noise/σ_β), so the vane noise is a good vane's: 3e-4 rad on a β of 0.03 rad rms.
    start = linear_model({"Cl_beta": -0.06, "Cl_p": -0.35, "Cn_beta": 0.13, "Cn_r": -0.10}, name="ee")
    est = ["Cl_beta", "Cl_p", "Cn_beta", "Cn_r"]
    truth = np.array([TRUTH[k][2] for k in est])
    for sig in (None, {"beta": 3e-4, "p": 2e-3, "r": 1e-3}):
        man = make_maneuver(linear_model(), aircraft, LAT_CONTROLS, ["beta", "p", "r"], mid="two", T=16.0, noise=sig,
                            seed=5)
        res = fit_output_error(start, [man], aircraft, estimate=est, outputs=["p", "r"], cost="ml",
                               solver="gauss-newton", sim_options={"measured_variables": ("beta",)})
        assert res.success, res.summary()
        if sig is None:
            np.testing.assert_allclose(res.value, truth, rtol=2e-3)
        else:
            z = (res.value - truth) / res.std
            assert np.all(np.abs(z) < 3.0), z
            assert np.all(np.abs(res.value / truth - 1) < 0.01)


def test_a_records_constant_density_is_the_simulations_and_said(aircraft):
    # A maneuver whose mapping gave a constant air density (loading rho) is flown at it without
    # being asked (q̄ = ½ρV² at every sample), and the result's message says so; a mix of
    # maneuvers with and without one is refused.
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    rho = 0.9
    man = make_maneuver(linear_model(), aircraft, LON_CONTROLS, LON_OUT, mid="lr", T=6.0)
    data = man.data.with_channels({"qbar": np.zeros(man.data.n), "V": np.full(man.data.n, 150.0)})
    with_rho = Maneuver(dataclasses.replace(man.meta, loading={"rho": rho}), data)
    prob = AerofitSimProblem(linear_model(), [with_rho], aircraft, outputs=["qbar", "V"])
    out = prob.simulate(prob.theta0[None, :], np.array([0]), None).outputs[0]
    np.testing.assert_allclose(out[:, 0], 0.5 * rho * out[:, 1] ** 2, rtol=1e-12)
    assert any("loading rho" in n for n in prob.notes)
    res = fit_output_error(linear_model(), [with_rho], aircraft, estimate=["Cm_q"], outputs=["q"], cost="wls")
    assert "loading rho (0.9 kg/m^3)" in res.message
    with pytest.raises(Exception, match="give a constant air density"):
        AerofitSimProblem(linear_model(), [with_rho, man], aircraft, outputs=["q"])
