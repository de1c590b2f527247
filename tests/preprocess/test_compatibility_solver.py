"""The fast calibration path: normal-equation LM, block Jacobian, compiled skew spline, FFT
coloured covariance — each against the slow reference it replaces.

Provenance of the references: SciPy's ``CubicSpline`` (not-a-knot, the function
``compatibility.delayed`` uses), a forward-difference Jacobian of the whole model
(``_fd_jacobian``, the former ``_Problem.jac``), the former per-column convolution
``_colored_covariance``, ``numpy.linalg.lstsq`` and SciPy's MINPACK LM.  The known-answer
recovery of injected sensor errors by the default (fast) path is test_compatibility.py's;
here a short two-maneuver block (analytic flights of _flight.py, seed 11) checks the fast
path against SciPy LM and the truth.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _flight import SensorErrors, lat_flight, lon_flight, make_aircraft, measure, truth
from scipy.interpolate import CubicSpline

from aerofit.preprocess import CompatibilityOptions, calibrate, preprocess
from aerofit.preprocess import _kinematics as kin
from aerofit.preprocess import compatibility as cm

WIND = (3.0, -2.0, 0.0)
ERRORS = SensorErrors(tau_alpha_vane=0.05)


@pytest.fixture(scope="module")
def short_block():  # type: ignore[no-untyped-def]
    ac = make_aircraft()
    rng = np.random.default_rng(11)
    mans = []
    for name, fl in (("LON", lon_flight()), ("LAT", lat_flight())):
        t = np.arange(0, 12.0, 0.02)
        mans.append(measure(truth(fl, t, wind=WIND), ac, ERRORS, rng, maneuver_id=name))
    return ac, [preprocess(m, ac).data for m in mans]


def _problem(ac, pre, opt):  # type: ignore[no-untyped-def]
    """The _Problem calibrate builds, at a point off the optimum (tests of its pieces)."""
    notes: list[str] = []
    preps = [cm._prepare(th, ac, opt, notes) for th in pre]
    outputs = [o for o in cm.OUTPUTS if any(o in p.z for p in preps)]
    shared = [n for n in opt.estimate] + [f"tau_{o}" for o in opt.time_skew]
    held = {k: 0.0 for k in cm.SENSOR_PARAMETERS if k not in shared}
    ics = [[k for k in cm.IC_PARAMETERS if k != "h0" or "h" in p.z] for p in preps]
    wv: list[list[str]] = [[] for _ in preps]
    for m, p in enumerate(preps):
        if opt.wind_variation:  # as calibrate sets them up
            p.wind_knots, p.wind_basis = cm.wind_spline(p.t, opt.wind_knot_spacing)
            wv[m] = [f"d{c}@{j}" for c in opt.wind_variation for j in range(p.wind_basis.shape[1])]
    prob = cm._Problem(preps, shared, [], ics, held, outputs, 9.80665, wv, opt.wind_variation_sigma)
    x = []
    for n in prob.names:
        base, _, mid = n.partition("[")
        if base in cm.IC_PARAMETERS:
            m = [p.id for p in preps].index(mid[:-1])
            x.append(cm._initial_ics(preps[m], {k: 0.0 for k in cm.SENSOR_PARAMETERS}, False)[base])
        else:  # sensor errors near (not at) the injected ones, skews nonzero
            # skews off the sample grid: at t − τ = t0 exactly the slope has a kink (end value held)
            x.append({"k_alpha": 0.05, "b_alpha": 0.008, "tau_alpha_vane": 0.043, "tau_beta_vane": -0.031,
                      "tau_phi": 0.023, "b_V": 1.0, "k_beta": -0.03}.get(base, 0.0))
    return prob, np.array(x)


@pytest.mark.parametrize("tau", [0.0, 0.047, -0.13, 0.5])
def test_spline_delay_matches_scipy_cubic_spline(tau: float) -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.01, 0.03, 300))  # non-uniform grid
    Y = np.column_stack([np.sin(3 * t), rng.standard_normal(300)])
    val, der = kin.spline_delay(t, Y, tau, True)
    cs = CubicSpline(t, Y)
    ts = np.clip(t - tau, t[0], t[-1])
    np.testing.assert_allclose(val, cs(ts), rtol=0, atol=1e-12)
    inside = ((t - tau) >= t[0]) & ((t - tau) <= t[-1])
    np.testing.assert_allclose(der[inside], cs(ts[inside], 1), rtol=0, atol=1e-9)
    assert np.all(der[~inside] == 0.0)  # end value held: no slope
    np.testing.assert_allclose(cm._delay(t, Y, tau)[:, 0], cm.delayed(t, Y[:, 0], tau), atol=1e-12)


def test_block_jacobian_matches_finite_differences_of_the_whole_model(short_block) -> None:  # type: ignore[no-untyped-def]
    ac, pre = short_block
    opt = CompatibilityOptions(estimate=cm.DEFAULT_ESTIMATE, time_skew=("alpha_vane", "beta_vane", "phi"))
    prob, x = _problem(ac, pre, opt)
    J = prob.jac(x)
    Jfd = cm._fd_jacobian(prob, x)
    scale = np.maximum(np.abs(Jfd).max(axis=0), 1e-12)
    err = np.abs(J - Jfd).max(axis=0) / scale
    # forward differences of step 1e-6 * typical: truncation ~1e-5 of the column at worst
    assert err.max() < 2e-4, dict(zip(prob.names, err, strict=True))
    # block structure: a maneuver's rows touch only its own initial states
    rows_lon = slice(0, prob.rows[0][-1][1].stop)
    assert np.all(J[rows_lon, [i for i, n in enumerate(prob.names) if n.endswith("[LAT]")]] == 0.0)
    N, g, r = prob.normal(x)
    np.testing.assert_allclose(N, J.T @ J, rtol=1e-10, atol=1e-8 * np.abs(N).max())
    np.testing.assert_allclose(g, J.T @ r, rtol=1e-10, atol=1e-10 * np.abs(g).max())
    np.testing.assert_array_equal(r, prob.fun(x))


def test_jacobian_with_wind_splines_skewed_instrumented_vanes_matches_finite_differences(short_block) -> None:  # type: ignore[no-untyped-def]
    """The wind-deviation spline columns of skewed vanes are formed from the delayed dy/dW and
    the basis evaluated at t − τ, and the instrumented outputs' products through the
    instruments' basis: both against forward differences of the whole model and JᵀJ."""
    ac, pre = short_block
    opt = CompatibilityOptions(estimate=cm.DEFAULT_ESTIMATE, time_skew=("alpha_vane", "beta_vane", "phi"),
                               wind_variation=("w_n", "w_e", "w_d"), wind_knot_spacing=1.5,
                               instrumented=("alpha_vane", "beta_vane"),
                               instruments=("q", "p"))  # the analytic flights record no controls: any basis will do
    prob, x = _problem(ac, pre, opt)
    wind = [i for i, n in enumerate(prob.names) if n.startswith("dw_")]
    assert len(wind) > 30
    x[wind] = 0.3 * np.sin(np.arange(len(wind)))  # a wind deviation away from zero
    J_all = prob.jac(x)
    J = J_all[:prob.n_res]  # the prior's pseudo-residual rows (identity / sigma) follow
    np.testing.assert_array_equal(J_all[prob.n_res:][:, wind], np.eye(len(wind)) / opt.wind_variation_sigma)
    Jfd = cm._fd_jacobian(prob, x)
    scale = np.maximum(np.abs(Jfd).max(axis=0), 1e-12)
    err = np.abs(J - Jfd).max(axis=0) / scale
    assert err.max() < 2e-4, {n: e for n, e in zip(prob.names, err, strict=True) if e >= 2e-4}
    assert np.abs(J[:, wind]).max(axis=0).min() > 0.0  # every spline column is seen by the data
    N, g, r = prob.normal(x)
    np.testing.assert_allclose(N, J_all.T @ J_all, rtol=1e-10, atol=1e-9 * np.abs(N).max())
    np.testing.assert_allclose(g, J_all.T @ r, rtol=1e-10, atol=1e-10 * np.abs(g).max())


def test_fft_colored_information_matches_convolution_per_column(short_block) -> None:  # type: ignore[no-untyped-def]
    ac, pre = short_block
    opt = CompatibilityOptions(estimate=("b_ax", "b_az", "b_q", "k_alpha", "b_alpha", "b_V"), time_skew=("theta",))
    prob, x = _problem(ac, pre, opt)
    J, r = prob.jac(x), prob.fun(x)
    blocks = [sl for rr in prob.rows for _, sl in rr]
    A_ref = cm._colored_covariance(J, r, blocks, np.eye(x.size))  # Minv = I: the middle factor
    A = cm._colored_information(prob, x)
    np.testing.assert_allclose(A, A_ref, rtol=1e-9, atol=1e-9 * np.abs(A_ref).max())


def test_normal_solver_linear_least_squares_and_failure_modes() -> None:
    rng = np.random.default_rng(0)
    X = rng.standard_normal((500, 4)) * np.array([1.0, 1e3, 1e-3, 1.0])  # badly scaled columns
    y = X @ np.array([1.0, -2e-3, 3e2, 0.5]) + 0.1 * rng.standard_normal(500)
    ref = np.linalg.lstsq(X, y, rcond=None)[0]
    res = cm.normal_solver(lambda b: X @ b - y, np.zeros(4), lambda b: X, x_scale=np.ones(4), max_nfev=50)
    assert res.success, res.message
    se = 0.1 * np.sqrt(np.diag(np.linalg.inv(X.T @ X)))  # OLS standard errors (noise std 0.1)
    assert np.all(np.abs(res.x - ref) < 1.5e-3 * se), (res.x - ref) / se  # the documented sqrt(2 tol)
    tight = cm.normal_solver(lambda b: X @ b - y, np.zeros(4), lambda b: X, x_scale=np.ones(4), max_nfev=50, tol=1e-14)
    np.testing.assert_allclose(tight.x, ref, rtol=1e-8)
    assert res.nfev <= 4  # linear: one Gauss-Newton step (damped slightly) and a check
    bad = cm.normal_solver(lambda b: X @ b - y, np.zeros(4), lambda b: X, x_scale=np.ones(4), max_nfev=1)
    assert not bad.success and "maximum number of function evaluations" in bad.message
    nan = cm.normal_solver(lambda b: X @ b - y + np.nan, np.zeros(4), lambda b: X, x_scale=np.ones(4), max_nfev=5)
    assert not nan.success and "not finite" in nan.message


def test_fast_path_agrees_with_scipy_lm_and_truth(short_block) -> None:  # type: ignore[no-untyped-def]
    ac, pre = short_block
    opt = CompatibilityOptions(time_skew=("alpha_vane",), input_noise_draws=20)  # gyro noise: see calibrate
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        fast = calibrate(pre, ac, opt, block="B1")
        slow = calibrate(pre, ac, opt, solver=cm.scipy_solver, block="B1")
    assert fast.success and slow.success, (fast.message, slow.message)
    assert fast.names == slow.names
    z = np.abs(fast.values - slow.values) / slow.std
    assert z.max() < 0.01, dict(zip(fast.names, z, strict=True))
    np.testing.assert_allclose(fast.std, slow.std, rtol=1e-3)
    assert fast.cost <= slow.cost * (1 + 1e-9)
    assert fast.nfev < slow.nfev  # model evaluations (integrations) of the whole calibration
    for k in ("b_ax", "b_az", "b_q", "k_alpha", "b_alpha", "b_V", "tau_alpha_vane"):
        v, s = fast.value(k), fast.std_of(k)
        assert abs(v - getattr(ERRORS, k)) < 3.5 * s, (k, v, getattr(ERRORS, k), s)


def test_arrow_cholesky_solve_equals_dense_solve() -> None:
    """Block elimination of a block-arrow SPD system = a dense solve (analytic identity), and a
    matrix that is not positive definite is reported as such (None), like a dense Cholesky."""
    from aerofit.preprocess.compatibility import _arrow_cholesky_solve

    rng = np.random.default_rng(3)
    shared, sizes = 5, (7, 12, 4)
    n = shared + sum(sizes)
    blocks, start = [], shared
    J = np.zeros((400, n))
    J[:, :shared] = rng.standard_normal((400, shared))
    for k, m in enumerate(sizes):  # each block's columns touch their own rows only
        rows = slice(100 * (k + 1), 100 * (k + 2))
        J[rows, start:start + m] = rng.standard_normal((100, m))
        blocks.append(np.arange(start, start + m))
        start += m
    A = J.T @ J + 1e-3 * np.eye(n)
    b = rng.standard_normal(n)
    x = _arrow_cholesky_solve(A, b, blocks)
    assert x is not None
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
    A[blocks[1][0], blocks[1][0]] = -1.0
    assert _arrow_cholesky_solve(A, b, blocks) is None
