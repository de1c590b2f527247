"""Filter error on the nonlinear 6-DOF simulation (estimate/filter_error/nonlinear.py).

Known answers: the maneuvers are simulated by aerofit.sim with the linear truth model of
test_output_error.py (a generic business jet, values assumed) through a lateral gust that is a
first-order Gauss–Markov process of known intensity (σ 0.8 m/s) and time constant (L/V with L
= 533.4 m, the estimator's default), injected as the air mass's east velocity; the measurements
carry white noise of known σ.  The fits start from the equation-error values of
test_oe_turbulence.py and do not know the gusts.  With zero process noise filter error must be
output error exactly; with the gust estimated as process noise it must recover the truth within
2σ where output error is many σ off.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_oe_turbulence import EE, INCS, SIG, TRUE_INC
from test_output_error import AIRCRAFT, LAT_CONTROLS, LAT_OUT, linear_model, make_maneuver

from aerofit.aircraft import Aircraft
from aerofit.errors import EstimationError
from aerofit.estimate.filter_error.nonlinear import default_process_noise
from aerofit.estimate.output_error.estimator import OutputErrorEstimator
from aerofit.records import Maneuver, TimeHistory
from aerofit.workflow.options import OutputErrorStageOptions

SIGMA_G = 0.8  # [m/s] injected gust intensity
V0 = 150.0


def markov_gust(seed: int):
    """East wind [m/s]: first-order Gauss–Markov, time constant 533.4 m / V0, stationary start."""
    def wind(t):
        rng = np.random.default_rng(seed)
        d = math.exp(-(t[1] - t[0]) * V0 / 533.4)
        v = np.empty(t.size)
        v[0] = SIGMA_G * rng.standard_normal()
        for k in range(1, t.size):
            v[k] = d * v[k - 1] + SIGMA_G * math.sqrt(1 - d * d) * rng.standard_normal()
        W = np.zeros((t.size, 3))
        W[:, 1] = v
        return W
    return wind


def gusty_maneuver(ac, seed):
    man = make_maneuver(linear_model(), ac, LAT_CONTROLS, LAT_OUT, mid=f"gust{seed}", V=V0, T=16.0, noise=SIG,
                        seed=5 + seed, mach=0.45, wind=markov_gust(seed))
    data = dict(man.data.channels)
    for c in ("wind_n", "wind_e", "wind_d"):  # the fit does not know the gusts
        data.pop(c)
    return Maneuver(man.meta, TimeHistory(man.data.t, data, name=man.id))


@pytest.fixture(scope="module")
def ac():
    return Aircraft.from_dict(AIRCRAFT)


@pytest.fixture(scope="module")
def fits(ac):
    out = []
    for seed in (0, 1, 2):
        man = gusty_maneuver(ac, seed)
        oe = OutputErrorEstimator(INCS, LAT_OUT, solver="gauss-newton").fit(linear_model(EE, name="ee"), [man], ac)
        fe = OutputErrorEstimator(INCS, LAT_OUT, solver="gauss-newton", method="filter-error",
                                  gust_model="first-order").fit(linear_model(EE, name="ee"), [man], ac)
        out.append((man, oe, fe))
    return out


def test_default_process_noise_follows_the_axes_of_the_outputs():
    assert default_process_noise(LAT_OUT) == ("v_g",)
    assert default_process_noise(["alpha", "q", "az"]) == ("w_g",)
    assert default_process_noise(["V", "alpha", "q", "beta"]) == ("u_g", "v_g", "w_g")


def test_zero_process_noise_is_output_error_exactly(ac, fits):
    man, oe, _ = fits[0]
    fe0 = OutputErrorEstimator(INCS, LAT_OUT, solver="gauss-newton", method="filter-error",
                               process_noise_start={"v_g": 0.0}).fit(linear_model(EE, name="ee"), [man], ac)
    assert fe0.success and fe0.method == "filter_error"
    np.testing.assert_allclose(fe0.increment, oe.increment, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fe0.std, oe.std, rtol=1e-10)
    assert fe0.filter_error["process_noise"]["v_g"]["value"] == 0.0


def test_filter_error_recovers_the_truth_where_output_error_is_biased(fits):
    worst_oe = max(int(np.sum(np.abs(oe.increment - TRUE_INC) > 3 * oe.std)) for _, oe, _ in fits)
    assert worst_oe >= 2  # output error: two derivatives or more beyond 3σ on some record
    for man, _, fe in fits:
        assert fe.success, fe.message
        z = (fe.increment - TRUE_INC) / fe.std
        assert np.all(np.abs(z) <= 2.0), (man.id, z)
        sig = fe.filter_error["process_noise"]["v_g"]
        assert sig["value"] == pytest.approx(SIGMA_G, rel=0.35) and sig["std"] > 0
        # the filter: the gust state and the lateral states, each gain within the measurement
        kc = fe.filter_error["maneuvers"][man.id]["KC"]
        assert set(kc) == {"beta", "phi", "p", "r", "v_g"} and all(0 <= v <= 1 for v in kc.values())
        d = fe.to_dict()
        assert d["method"] == "filter_error" and json.loads(json.dumps(d["filter_error"]))["converged"] is True
        assert d["settings"]["method"] == "filter-error"


def test_a_filter_error_result_reruns_through_its_own_filter(ac, fits):
    """simulated_outputs (and the data sensitivities behind --uncertainty calibration) of a
    filter-error result run the result's filter: they give back the fitted predictions."""
    man, _, fe = fits[0]
    est = OutputErrorEstimator(INCS, LAT_OUT, solver="gauss-newton", method="filter-error", gust_model="first-order")
    (y,) = est.simulated_outputs(fe, linear_model(EE, name="ee"), [man], ac)
    np.testing.assert_allclose(y, fe.maneuvers[0].simulated, rtol=0, atol=1e-12)
    from aerofit.estimate.uncertainty.oe_turbulence import propagate_turbulence

    with pytest.raises(EstimationError, match="process noise"):
        propagate_turbulence(est, fe, linear_model(EE, name="ee"), man, ac)


def test_filter_error_settings_are_checked(ac, fits):
    man = fits[0][0]
    with pytest.raises(EstimationError, match="not a filter state.*w_g"):
        OutputErrorEstimator(INCS, LAT_OUT, method="filter-error", process_noise=("w_gust",)).fit(
            linear_model(EE), [man], ac)
    with pytest.raises(EstimationError, match="measured or held"):
        OutputErrorEstimator(INCS, LAT_OUT, method="filter-error", process_noise=("phi",)).fit(
            linear_model(EE), [man], ac, measured_states=("phi",))
    with pytest.raises(EstimationError, match="method must be"):
        OutputErrorEstimator(INCS, LAT_OUT, method="kalman")  # type: ignore[arg-type]


def test_stage_options_take_the_method():
    o = OutputErrorStageOptions.from_dict({"method": "filter-error", "process_noise": ["v_g"]})
    assert o.estimator_options() == {"solver": "nl2sol", "method": "filter-error", "process_noise": ("v_g",),
                                     "gust_scale_length": 533.4, "gust_model": "dryden"}
    assert OutputErrorStageOptions.from_dict(o.to_dict()) == o
    assert OutputErrorStageOptions().estimator_options() == {"solver": "nl2sol"}
    from aerofit.errors import SchemaError

    with pytest.raises(SchemaError, match="process_noise.*'v_gust'.*v_g"):
        OutputErrorStageOptions.from_dict({"process_noise": ["v_gust"]})
    with pytest.raises(SchemaError, match="method must be"):
        OutputErrorStageOptions.from_dict({"method": "fem"})
    with pytest.raises(SchemaError, match="turbulence.*process noise"):
        OutputErrorStageOptions.from_dict({"method": "filter-error", "uncertainty": ["turbulence"]})
    tv = OutputErrorStageOptions.from_dict({"method": "filter-error", "filter_gain": "time-varying"})
    assert tv.estimator_options()["filter_gain"] == "time-varying" and OutputErrorStageOptions.from_dict(tv.to_dict()) == tv
    with pytest.raises(SchemaError, match="filter_gain must be one of.*time-varying.*'ekf'"):
        OutputErrorStageOptions.from_dict({"method": "filter-error", "filter_gain": "ekf"})


def test_fit_oe_cli_by_filter_error(tmp_path, ac, fits, capsys):
    from test_oe_cli import AIRCRAFT_TOML, _model_toml

    from aerofit.cli import main
    from aerofit.records import ManeuverMeta
    from aerofit.store.database import Database

    man = fits[0][0]
    (tmp_path / "ac.toml").write_text(AIRCRAFT_TOML)
    with Database.init(tmp_path / "db") as d:
        d.save_aircraft(tmp_path / "ac.toml")
        d.import_maneuver(ManeuverMeta(man.id, aircraft="generic-jet", configuration="cruise",
                                       maneuver_type="pedal_doublet", mach_nominal=0.45), man.data)
    (tmp_path / "ee.toml").write_text(_model_toml(EE))  # the equation-error start, as linear_model(EE)
    out = tmp_path / "fe.json"
    args = ["--db", str(tmp_path / "db"), "-q", "fit-oe", str(tmp_path / "ee.toml"), "--maneuver", man.id,
            "-e", "dCn_beta=Cn:beta", "-e", "dCn_r=Cn:rshat", "-e", "dCn_dr=Cn:dr", "--solver", "gauss-newton",
            "--no-save", "--json", str(out)]
    assert main([*args, "--method", "filter-error", "--process-noise", "v_g",
                        "--gust-model", "first-order"]) == 0
    (r,) = json.loads(out.read_text())["results"]
    assert r["method"] == "filter_error" and r["converged"] is True
    fe = fits[0][2]
    for k, n in enumerate(("dCn_beta", "dCn_r", "dCn_dr")):
        assert r["parameters"][n]["value"] == pytest.approx(fe.increment[k], abs=1e-3 * fe.std[k] + 1e-12)
    assert set(r["filter_error"]) >= {"process_noise", "measurement_noise_std", "maneuvers", "passes"}
    assert main([*args, "--process-noise", "v_g"]) == 1
    assert "add --method filter-error" in capsys.readouterr().err
    assert main([*args, "--filter-gain", "time-varying"]) == 1
    assert "add --method filter-error" in capsys.readouterr().err


def test_longitudinal_filter_error_with_a_vertical_gust(ac):
    """The longitudinal outputs α q θ a_z, the same Gauss–Markov process as the air mass's
    vertical velocity (default process noise: w_g): output error beyond 3σ on two derivatives
    of seed 0's record; filter error within 2σ on 11 of the 12 estimates of three records, the
    last within 2.5σ."""
    from test_output_error import LON_CONTROLS, LON_OUT, TRUTH

    from aerofit.estimate.output_error.estimator import Correction

    params = ("CL_alpha", "Cm_alpha", "Cm_q", "Cm_de")
    truth = np.array([TRUTH[p][2] for p in params])
    noise = {"alpha": 5e-4, "q": 5e-4, "theta": 5e-4, "az": 0.05}
    zs, oe_off = [], []
    for seed in range(3):
        east = markov_gust(seed)

        def vertical(t, east=east):
            W = east(t)
            return np.column_stack([W[:, 0], np.zeros(t.size), W[:, 1]])

        man = make_maneuver(linear_model(), ac, LON_CONTROLS, LON_OUT, mid=f"lon{seed}", T=16.0, noise=noise,
                            seed=50 + seed, mach=0.45, wind=vertical)
        data = dict(man.data.channels)
        for c in ("wind_n", "wind_e", "wind_d"):
            data.pop(c)
        man = Maneuver(man.meta, TimeHistory(man.data.t, data, name=man.id))
        start = linear_model({p: 0.8 * TRUTH[p][2] for p in params}, name="start")
        fits = [OutputErrorEstimator([Correction(p) for p in params], LON_OUT, solver="gauss-newton", method=m,
                                     gust_model="first-order").fit(start, [man], ac)
                for m in ("output-error", "filter-error")]
        oe, fe = fits
        assert fe.success and fe.filter_error["filter_states"][-1] == "w_g"
        oe_off.append(int(np.sum(np.abs(oe.base + oe.increment - truth) > 3 * oe.std)))
        zs.append((fe.base + fe.increment - truth) / fe.std)
    z = np.abs(np.concatenate(zs))
    assert oe_off[0] >= 2
    assert np.sum(z <= 2.0) >= 11 and np.all(z <= 2.5), np.round(z, 2)


def test_a_diverging_start_is_reported_not_raised(ac, fits):
    """A start model that is directionally unstable (Cn_beta −3) leaves the envelope in the
    output-error start: the filter-error result says so, converged False, and its JSON is whole."""
    from aerofit.estimate.output_error.estimator import Correction

    man = fits[0][0]
    with pytest.warns(RuntimeWarning, match="diverged"):
        r = OutputErrorEstimator([Correction("Cn_beta")], LAT_OUT, solver="gauss-newton", method="filter-error").fit(
            linear_model({**EE, "Cn_beta": -3.0, "Cn_r": 2.0}), [man], ac)
    assert not r.success and r.status == "diverged_at_start" and "diverged at the start values" in r.message
    d = json.loads(json.dumps(r.to_dict(), default=float))
    assert d["method"] == "filter_error" and d["converged"] is False and d["filter_error"]["converged"] is False


def test_gain_sequence_stays_at_the_steady_gain_and_settles_on_the_next_one():
    """Known answers of the covariance recursion: started at the DARE solution of constant
    (Φ, C, Q, R_m) it stays there (gain and innovation covariance of the steady filter, SciPy's
    DARE); where Φ changes for good it settles on the new DARE solution."""
    from scipy.linalg import solve_discrete_are

    from aerofit.estimate.filter_error._gain_sequence import gain_sequence

    rng = np.random.default_rng(3)
    Phi1 = np.array([[0.95, 0.1, 0.0], [-0.08, 0.9, 0.02], [0.0, 0.0, 0.97]])
    Phi2 = np.array([[0.9, 0.15, 0.0], [-0.12, 0.85, 0.05], [0.0, 0.0, 0.97]])
    C = rng.standard_normal((2, 3))
    Q = np.diag([1e-4, 4e-4, 9e-4])
    R_m = np.array([1e-3, 2e-3])

    def steady(Phi):
        P = solve_discrete_are(Phi.T, C.T, Q, np.diag(R_m))
        S = C @ P @ C.T + np.diag(R_m)
        return P, P @ C.T @ np.linalg.inv(S), S

    n = 400
    P1, K1, S1 = steady(Phi1)
    K = np.empty((n, 3, 2))
    S = np.empty((n, 2, 2))
    gain_sequence(np.repeat(Phi1[None], n - 1, axis=0), np.repeat(C[None], n - 1, axis=0), Q, R_m, P1, K, S)
    np.testing.assert_allclose(K, np.broadcast_to(K1, K.shape), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(S, np.broadcast_to(S1, S.shape), rtol=1e-9)
    Phis = np.repeat(Phi1[None], n - 1, axis=0)
    Phis[50:] = Phi2
    gain_sequence(Phis, np.repeat(C[None], n - 1, axis=0), Q, R_m, P1, K, S)
    _, K2, S2 = steady(Phi2)
    assert np.max(np.abs(K[60] - K1)) > 1e-3  # it moved ...
    np.testing.assert_allclose(K[-1], K2, rtol=1e-8, atol=1e-12)  # ... to the new steady gain
    np.testing.assert_allclose(S[-1], S2, rtol=1e-8)


def test_time_varying_gain_recovers_the_truth_as_the_steady_one(ac, fits):
    """The time-varying gain on the lateral gust record of seed 0 (a maneuver near its start,
    where the two gains agree): within 2σ of the truth and within 0.25σ of the steady gain's
    estimates; diag(K C) within [0, 1] at every sample; the result reruns through its filter
    (gains computed again from its noise model) to its fitted predictions."""
    man, _, fe = fits[0]
    est = OutputErrorEstimator(INCS, LAT_OUT, solver="gauss-newton", method="filter-error", gust_model="first-order",
                               filter_gain="time-varying")
    tv = est.fit(linear_model(EE, name="ee"), [man], ac)
    assert tv.success, tv.message
    z = (tv.increment - TRUE_INC) / tv.std
    assert np.all(np.abs(z) <= 2.0), z
    assert np.all(np.abs(tv.increment - fe.increment) <= 0.25 * fe.std), (tv.increment - fe.increment) / fe.std
    f = tv.filter_error
    assert f["filter_gain"] == "time-varying" and tv.to_dict()["settings"]["filter_gain"] == "time-varying"
    kc = f["maneuvers"][man.id]["KC_range"]
    assert set(kc) == {"beta", "phi", "p", "r", "v_g"} and all(0 <= lo <= hi <= 1 for lo, hi in kc.values())
    assert f["maneuvers"][man.id]["riccati"].endswith("+time-varying")
    (y,) = est.simulated_outputs(tv, linear_model(EE, name="ee"), [man], ac)
    noise = np.array([SIG[o] for o in LAT_OUT])
    assert np.nanmax(np.abs(y - tv.maneuvers[0].simulated) / noise) < 1e-3
