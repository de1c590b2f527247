"""Data compatibility in a wind that changes within the maneuver (option ``wind_variation``).

Provenance of the truth: the analytic flights of _flight.py, flown in a wind W(t) = W0 + gust(t)
(exact kinematics with the C_be·Ẇ term in the specific force).  The gust is built the way
turbulence hurts a calibration: a directionally and statically stable aircraft turns into a
slow gust, so the air-relative angles keep a slow component s(t) while the gust velocity is
−c·V·s(t) along the body axis that angle measures; the sideslip from the ground track and a
constant wind then carries (1 − c)·s(t) and the vane (1 + k)·s(t): a constant-wind fit biases
the vane scale factor (on the reference campaign k_beta came out −0.04 for a true +0.03).
Measured with seed 11: constant wind k_beta +0.012 (truth −0.04) and k_alpha 0.001 (truth
0.06), 14 and 27 conventional standard errors off (the coloured-residual correction widens
them to 0.046 and 0.031: the residuals show the misfit); with the spline wind every checked
estimate within 1.4 σ, the cross-track gust recovered to 0.063 m/s rms (gust rms 0.33 m/s)
and the vertical one to 0.049 m/s (gust 0.21 m/s).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _flight import SensorErrors, lat_flight, lon_flight, make_aircraft, measure, truth, turn_flight

from aerofit.preprocess import Calibration, CompatibilityOptions, apply_calibration, calibrate, preprocess

W0 = np.array([4.0, -3.0, 0.0])
ERRORS = SensorErrors()
C_GUST = 0.6  # share of the slow air-relative angle the aircraft has "turned into" the gust
CHECKED = ("k_alpha", "b_alpha", "k_beta", "b_beta", "b_V", "b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r")
ABS_TOL = {"b_ax": 0.01, "b_ay": 0.01, "b_az": 0.01, "b_p": 1e-4, "b_q": 1e-4, "b_r": 1e-4, "k_alpha": 0.01,
           "b_alpha": 1e-3, "k_beta": 0.01, "b_beta": 2e-3, "b_V": 0.08}
# (b_beta: twice the constant-wind test's tolerance; a vane bias and the mean cross-track gust
# of a maneuver differ only through the gust prior and the heading changes, σ 0.7e-3 here)


def _slow(a: float, w: float) -> object:
    return lambda t: a * np.sin(w * t + 0.4)


def _flights():  # type: ignore[no-untyped-def]
    """(id, flight, duration, wind function) with the gusts of the module docstring."""
    s_beta, s_alpha = _slow(0.012, 0.35), _slow(0.008, 0.45)
    lat = lat_flight()
    lat_g = type(lat)(V=lat.V, alpha=lat.alpha, beta=lambda t: lat.beta(t) + s_beta(t), phi=lat.phi,
                      theta=lat.theta, psi=lat.psi)
    lon = lon_flight()
    lon_g = type(lon)(V=lon.V, alpha=lambda t: lon.alpha(t) + s_alpha(t), beta=lon.beta, phi=lon.phi,
                      theta=lon.theta, psi=lon.psi)

    def lat_wind(t):  # type: ignore[no-untyped-def]
        # cross-track (body y at the mean heading 2 rad) gust that leaves (1 - c) s in the ground track
        g = -C_GUST * 61.0 * s_beta(t)
        return W0 + np.stack([-np.sin(2.0) * g, np.cos(2.0) * g, 0 * g], axis=-1)

    def lon_wind(t):  # type: ignore[no-untyped-def]
        g = -C_GUST * 62.0 * s_alpha(t)  # downward gust: w_air = w_ground - W_d
        return W0 + np.stack([0 * g, 0 * g, -g], axis=-1)

    return (("TURN", turn_flight(T=40.0), 40.0, tuple(W0)), ("LON", lon_g, 24.0, lon_wind),
            ("LAT", lat_g, 24.0, lat_wind))


@pytest.fixture(scope="module")
def gusty():  # type: ignore[no-untyped-def]
    ac = make_aircraft()
    rng = np.random.default_rng(11)
    mans, truths = [], {}
    for name, fl, T, wind in _flights():
        t = np.arange(0, T, 0.02)
        tr = truth(fl, t, wind=wind)
        truths[name] = tr
        mans.append(measure(tr, ac, ERRORS, rng, maneuver_id=name))
    pre = [preprocess(m, ac).data for m in mans]
    base = dict(input_noise_draws=20, estimate=(*CHECKED, "w_n", "w_e"))
    const = calibrate(pre, ac, CompatibilityOptions(**base), block="B1")  # type: ignore[arg-type]
    varying = calibrate(pre, ac, CompatibilityOptions(**base, wind_variation=("w_n", "w_e", "w_d"),  # type: ignore[arg-type]
                                                      wind_knot_spacing=3.0, wind_variation_sigma=0.5), block="B1")
    return ac, mans, pre, truths, const, varying


def test_constant_wind_fit_is_biased_by_the_gust(gusty) -> None:  # type: ignore[no-untyped-def]
    """The premise: without the wind variation the vane scale factors are far off."""
    *_, const, _ = gusty
    assert const.success, const.message
    for k in ("k_beta", "k_alpha"):
        v = const.value(k)
        assert abs(v - getattr(ERRORS, k)) > 3 * ABS_TOL[k], (k, v)
        assert abs(v - getattr(ERRORS, k)) > 10 * const.std_white[const.names.index(k)], (k, v)


def test_wind_variation_recovers_sensor_errors(gusty) -> None:  # type: ignore[no-untyped-def]
    *_, varying = gusty
    assert varying.success, varying.message
    for k in CHECKED:
        v, s = varying.value(k), varying.std_of(k)
        assert 0 < s < ABS_TOL[k], (k, s)
        assert abs(v - getattr(ERRORS, k)) < 3 * s, (k, v, getattr(ERRORS, k), s)
        assert abs(v - getattr(ERRORS, k)) < ABS_TOL[k], (k, v)
    np.testing.assert_allclose(varying.wind[:2], W0[:2], atol=0.1)
    # the spline coefficients are not in the parameter table (they are the wind profile)
    assert not any(n.startswith("dw_") for n in varying.names)
    assert set(varying.wind_profiles) == {"TURN", "LON", "LAT"}


def test_estimated_gust_follows_the_truth(gusty) -> None:  # type: ignore[no-untyped-def]
    _, _, pre, truths, _, varying = gusty
    for mid, comp, axis in (("LAT", (-np.sin(2.0), np.cos(2.0), 0.0), "cross-track"), ("LON", (0.0, 0.0, 1.0), "down")):
        tr = truths[mid]
        u = np.asarray(comp)
        est = varying.wind_history(tr.t, mid) @ u
        true = tr.wind @ u
        core = slice(int(1.0 / 0.02), -int(1.0 / 0.02))  # the ends of a spline are the least constrained
        err = est[core] - true[core]
        gust = true[core] - W0 @ u
        assert np.sqrt(np.mean(err**2)) < 0.3 * np.sqrt(np.mean(gust**2)), (mid, axis, np.sqrt(np.mean(err**2)))


def test_profiles_round_trip_and_reach_the_corrected_channels(gusty) -> None:  # type: ignore[no-untyped-def]
    ac, _, pre, truths, _, varying = gusty
    back = Calibration.from_dict(varying.to_dict())
    t = truths["LAT"].t
    np.testing.assert_allclose(back.wind_history(t, "LAT"), varying.wind_history(t, "LAT"), rtol=0, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = apply_calibration(pre[2], varying, ac, maneuver_id="LAT")
    W = np.column_stack([out["wind_n"], out["wind_e"], out["wind_d"]])
    np.testing.assert_allclose(W, varying.wind_history(np.asarray(pre[2].t), "LAT"), atol=1e-12)
    assert np.ptp(W[:, 1]) > 0.3  # it varies: the gust is in the corrected data's wind channels
    # a maneuver without a profile gets the block wind
    np.testing.assert_allclose(varying.wind_history(t[:5], "OTHER"), np.tile(varying.wind, (5, 1)))


def test_dryden_correlated_prior_whitens_its_covariance_and_recovers_the_errors(gusty) -> None:  # type: ignore[no-untyped-def]
    """wind_scale_length: coefficients correlated as Dryden turbulence (transverse form).
    Known answers: L⁻¹ K L⁻ᵀ = I for the documented K; on the gusty flights every checked
    estimate within 3 σ (measured: within 1 σ; b_V's σ 0.12 m/s is wider than with
    independent coefficients, 0.075)."""
    from aerofit.preprocess.compatibility import dryden_prior_whitener, wind_spline

    t = np.arange(0.0, 20.0, 0.02)
    knots, _ = wind_spline(t, 2.0)
    Li = dryden_prior_whitener(knots, 0.5, 533.0, 150.0)
    g = np.array([knots[j + 1:j + 4].mean() for j in range(knots.size - 4)])
    xi = 150.0 * np.abs(g[:, None] - g[None, :]) / 533.0
    K = 0.25 * np.exp(-xi) * (1 - xi / 2) + 0.25e-6 * np.eye(g.size)
    np.testing.assert_allclose(Li @ K @ Li.T, np.eye(g.size), atol=1e-9)
    ac, _, pre, *_ = gusty
    cal = calibrate(pre, ac, CompatibilityOptions(input_noise_draws=20, estimate=(*CHECKED, "w_n", "w_e"),
                                                  wind_variation=("w_n", "w_e", "w_d"), wind_knot_spacing=2.0,
                                                  wind_variation_sigma=0.5, wind_scale_length=533.0), block="B1")
    assert cal.success, cal.message
    for k in CHECKED:
        v, s = cal.value(k), cal.std_of(k)
        assert abs(v - getattr(ERRORS, k)) < 3 * s, (k, v, getattr(ERRORS, k), s)


def test_estimated_gust_intensity_shrinks_in_calm_air_and_keeps_the_gusts(gusty) -> None:  # type: ignore[no-untyped-def]
    """Option estimate_wind_sigma (EM on the spline prior's σ, started at 0.5 m/s).  Known answers:
    the same three flights in the constant wind W0 (no gust: the splines have nothing to follow)
    and in the gusts of the module docstring (cross-track gust rms 0.33 m/s on LAT, vertical
    0.21 m/s on LON, none on TURN)."""
    ac, _, pre, *_ = gusty
    rng = np.random.default_rng(12)
    calm = [preprocess(measure(truth(fl, np.arange(0, T, 0.02), wind=tuple(W0)), ac, ERRORS, rng, maneuver_id=name),
                       ac).data for name, fl, T, _ in _flights()]
    opts = dict(input_noise_draws=20, estimate=(*CHECKED, "w_n", "w_e"), wind_variation=("w_n", "w_e", "w_d"),
                wind_knot_spacing=3.0, wind_variation_sigma=0.5)
    fixed = calibrate(calm, ac, CompatibilityOptions(**opts), block="C")  # type: ignore[arg-type]
    em_calm = calibrate(calm, ac, CompatibilityOptions(**opts, estimate_wind_sigma=True), block="C")  # type: ignore[arg-type]
    em_gust = calibrate(pre, ac, CompatibilityOptions(**opts, estimate_wind_sigma=True), block="B1")  # type: ignore[arg-type]
    for cal in (fixed, em_calm, em_gust):
        assert cal.success, cal.message
        for k in CHECKED:
            v, s = cal.value(k), cal.std_of(k)
            assert abs(v - getattr(ERRORS, k)) < 3 * s, (k, v, getattr(ERRORS, k), s)

    def sigmas(cal: Calibration) -> dict[str, float]:
        note = next(n for n in cal.notes if n.startswith("gust intensity"))
        return {part.split()[0]: float(part.split()[1]) for part in note.split(": ", 1)[1].split(", ")}

    s_calm, s_gust = sigmas(em_calm), sigmas(em_gust)
    assert set(s_calm) == {"w_n", "w_e", "w_d"} and max(s_calm.values()) < 0.1, s_calm  # no gust: far below 0.5
    # the gusts are there: each component well above calm air, and not above the gusts' own rms
    assert all(0.05 < s_gust[c] < 0.35 and s_gust[c] > 2 * s_calm[c] for c in ("w_n", "w_e", "w_d")), (s_gust, s_calm)
    # in calm air the tighter prior buys back the precision the fixed 0.5 m/s prior gives away
    # (seed 12: b_V σ 0.074 -> 0.004 m/s, b_beta 6.9e-4 -> 6.9e-5 rad, k_beta 4.7e-3 -> 3.0e-3;
    # k_alpha, which the wind hardly touches, 1.2e-3 -> 1.4e-3 with the coloured-residual term)
    for k in ("k_beta", "b_beta", "b_V"):
        assert em_calm.std_of(k) < 0.8 * fixed.std_of(k), (k, em_calm.std_of(k), fixed.std_of(k))
