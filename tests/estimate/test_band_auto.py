"""The equation-error band chosen from the data's noise spectrum (EquationError(band_hz="auto")).

Known answers: a linear short-period model with its truth set here (Cm = Cm_0 + Cm_α α +
Cm_q q̂ + Cm_δe δe; q̇ = K·Cm, α̇ = q + Z_α α), integrated exactly (matrix exponential, zero-order
hold on a grid ten times finer than the 50 Hz record) for 3-2-1-1 elevator inputs through a
0.08 s actuator lag.  The noisy record is made the way a flight record is: white noise on the
measured pitch rate, which is both the regressor q̂ and, differentiated by the reconstruction's
own derivative (:func:`aerofit.preprocess.smooth_derivative`, spectral, Wiener cut-off), the
coefficient Cm = q̇/K.  The clean record has the states exact and white noise on Cm only, for
which the every-frequency fit is unbiased.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg

from aerofit._cliutil import dumps
from aerofit.aero import AeroModel, make_term
from aerofit.estimate import EquationError
from aerofit.estimate.equation_error.band import MIN_BAND_HZ, RULE, choose_band, noise_edge
from aerofit.estimate.equation_error.regression import ManeuverData
from aerofit.maneuvers.signals import input_3211
from aerofit.preprocess.differentiate import smooth_derivative

DT = 0.02
TRUE = {"Cm_0": 0.02, "Cm_alpha": -0.8, "Cm_q": -12.0, "Cm_de": -1.1}
K = 12.5  # q̄Sc̄/Iyy [1/s²]: M_α = -10 /s², M_δe = -14 /s²
CHAT = 0.01  # c̄/(2V) [s]: M_q = -1.5 /s
Z_ALPHA = -1.0  # [1/s]


def model() -> AeroModel:
    return AeroModel([make_term("Cm_0", "Cm"), make_term("Cm_alpha", "Cm", "alpha"),
                      make_term("Cm_q", "Cm", "qhat"), make_term("Cm_de", "Cm", "de")])


def short_period(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, α, q, δe) of a 20 s 3-2-1-1 (pulse width 1 + 0.3·seed s), exact to the integration."""
    t = np.arange(0.0, 20.0, DT)
    fine = 10
    h = DT / fine
    tf = np.arange(t.size * fine) * h
    cmd = input_3211(tf, 1.0 + 0.3 * seed, 0.5, 0.02) - 0.02
    lag = np.exp(-h / 0.08)
    de_f = np.empty_like(cmd)
    z = cmd[0]
    for i, c in enumerate(cmd):
        de_f[i] = z
        z = lag * z + (1 - lag) * c
    A = np.array([[Z_ALPHA, 1.0], [K * TRUE["Cm_alpha"], K * TRUE["Cm_q"] * CHAT]])
    B = np.array([0.0, K * TRUE["Cm_de"]])
    c0 = np.array([0.0, K * TRUE["Cm_0"]])
    Ad = scipy.linalg.expm(A * h)
    Bd = np.linalg.solve(A, Ad - np.eye(2))
    x = np.linalg.solve(A, -(B * de_f[0] + c0))  # trimmed
    xs = np.empty((tf.size, 2))
    for i in range(tf.size):
        xs[i] = x
        x = Ad @ x + Bd @ (B * de_f[i] + c0)
    return t, xs[::fine, 0], xs[::fine, 1], de_f[::fine]


def noisy_record(seed: int, q_noise: float = 0.005) -> ManeuverData:
    """Pitch rate measured with white noise (rad/s); Cm reconstructed from its derivative."""
    rng = np.random.default_rng(seed)
    t, alpha, q, de = short_period(seed)
    qm = q + q_noise * rng.standard_normal(t.size)
    cm = smooth_derivative(qm, DT) / K
    am = alpha + 0.0002 * rng.standard_normal(t.size)
    return ManeuverData({"alpha": am, "qhat": qm * CHAT, "de": de}, cm, {}, f"m{seed}", t)


def clean_record(seed: int, noise: float = 0.0005) -> ManeuverData:
    """The states exact, white noise on the coefficient only (no bias in any band)."""
    rng = np.random.default_rng(seed)
    t, alpha, q, de = short_period(seed)
    cm = TRUE["Cm_0"] + TRUE["Cm_alpha"] * alpha + TRUE["Cm_q"] * CHAT * q + TRUE["Cm_de"] * de
    return ManeuverData({"alpha": alpha, "qhat": q * CHAT, "de": de}, cm + noise * rng.standard_normal(t.size),
                        {}, f"c{seed}", t)


def test_noisy_rate_biases_the_every_frequency_fit_and_the_auto_band_recovers_it() -> None:
    data = [noisy_record(s) for s in range(3)]
    plain = EquationError().fit(model(), "Cm", data)
    auto = EquationError(band_hz="auto").fit(model(), "Cm", data)
    # measured on this case: every frequency Cm_q -9.92 (17 % low, 8.1 σ), Cm_δe -1.002 (9 % low,
    # 9.5 σ): the noisy q̂ regressor and the smoothed q̇ in Cm; auto band 0.75 Hz (half the
    # 1.5 Hz edge of the q̂ regressor): Cm_q -11.67 (1.8 σ, 2.8 %), Cm_δe -1.086 (1.9 σ, 1.3 %)
    for n in ("Cm_q", "Cm_de"):
        assert abs(plain.value(n) - TRUE[n]) > 3 * plain.stderr(n), n
        assert abs(plain.value(n) / TRUE[n] - 1) > 0.05, n
    for n in ("Cm_alpha", "Cm_q", "Cm_de"):
        assert abs(auto.value(n) - TRUE[n]) < 3 * auto.stderr(n), n
        assert auto.value(n) == pytest.approx(TRUE[n], rel=0.05), n
    s = auto.settings
    assert s["band_rule"] == "auto" and s["band_auto"]["rule"] == RULE
    assert 0.5 < s["band_hz"] < 1.0 and s["band_auto"]["clipped"] is None
    edges = s["band_auto"]["per_maneuver"]
    assert set(edges) == {"m0", "m1", "m2"}
    lowest = min(e["edge_hz"] for e in edges.values())
    assert s["band_hz"] == pytest.approx(0.5 * lowest)
    # the noisy rate is what sets it
    assert any(e["limited_by"] == "Cm_q regressor" for e in edges.values())


def test_clean_record_gets_a_band_that_keeps_the_accuracy() -> None:
    data = [clean_record(s) for s in range(3)]
    plain = EquationError().fit(model(), "Cm", data)
    auto = EquationError(band_hz="auto").fit(model(), "Cm", data)
    # measured: band 1.84 Hz (the short period is at 0.54 Hz); σ of every parameter within 10 %
    # of the every-frequency fit's, both fits within 1 σ of the truth
    assert auto.settings["band_hz"] > 1.5
    for n, v in TRUE.items():
        assert abs(auto.value(n) - v) < 3 * auto.stderr(n), n
        assert auto.stderr(n) < 1.15 * plain.stderr(n), n


def test_the_chosen_band_is_in_the_json_and_the_summary() -> None:
    data = [noisy_record(s) for s in range(2)]
    r = EquationError(band_hz="auto").fit(model(), "Cm", data)
    plain = json.loads(dumps(r.to_dict()))
    ext = json.loads(dumps(r.to_dict(extended=True)))
    for d in (plain["band"], ext["settings"]["band_auto"]):
        assert d["band_hz"] == r.settings["band_hz"] and d["rule"] == RULE
        assert set(d["per_maneuver"]) == {"m0", "m1"}
        assert all(e["edge_hz"] > 0 and e["limited_by"] for e in d["per_maneuver"].values())
    assert ext["settings"]["band_hz"] == pytest.approx(r.settings["band_hz"]) and ext["settings"]["band_rule"] == "auto"
    text = r.summary()
    assert f"below {r.settings['band_hz']:.3g} Hz, chosen from the noise spectrum" in text
    assert f"below {r.settings['band_hz']:.3g} Hz, chosen from the noise spectrum" in r._repr_html_()
    # an explicit band and none are said too, and only the automatic one adds fields
    given = EquationError(band_hz=1.5).fit(model(), "Cm", data)
    assert "band" not in given.to_dict() and "band_rule" not in given.settings
    assert "below 1.5 Hz (given)" in given.summary()
    assert "band: every frequency" in EquationError().fit(model(), "Cm", data).summary()


def test_edges_and_clips_of_the_rule() -> None:
    t = np.arange(0.0, 20.0, DT)
    rng = np.random.default_rng(1)
    # a 0.5 Hz sine in white noise: its line-removed spectrum meets the floor a little above it
    e = noise_edge(0.1 * np.sin(2 * np.pi * 0.5 * t) + 0.001 * rng.standard_normal(t.size), DT)
    assert 0.5 <= e < 1.5
    # records too short for a spectrum (under 64 samples): no edge, the band at the maximum, 0.4 × Nyquist
    ts = t[:50]
    X = np.column_stack([np.ones(ts.size), np.sin(ts)])
    c = choose_band([("a", X, np.sin(ts), ts)], ["C_0", "C_x"], "C")
    assert c.band_hz == pytest.approx(0.4 * 25.0) and c.clipped == "max" and c.edges["a"]["edge_hz"] is None
    # a regressor of pure noise (the unmoved rudder of an aileron doublet: trim plus the sensor's
    # noise) is not excited: it does not set the band, and is named; the user report had such a
    # rudder take the lateral band to 0.3 Hz and Cl_beta, Cl_p, Cl_da 26-35 % small
    da = 0.05 * ((t > 2) & (t < 3)) - 0.05 * ((t >= 3) & (t < 4))
    smooth_da = np.convolve(da, np.ones(10) / 10, mode="same")
    Xn = np.column_stack([np.ones(t.size), smooth_da, 0.01 + 1e-4 * rng.standard_normal(t.size)])
    c = choose_band([("b", Xn, 0.1 * smooth_da + 1e-5 * rng.standard_normal(t.size), t)], ["C_0", "C_da", "C_dr"], "C")
    assert c.edges["b"]["unexcited"] == ["C_dr regressor"] and "C_dr" not in c.limited_by
    assert c.band_hz > 1.0
    # an excited signal that ends low: the band held at the minimum and said so
    slow = np.column_stack([np.ones(t.size), np.sin(2 * np.pi * 0.03 * t) + 0.01 * rng.standard_normal(t.size)])
    c = choose_band([("s", slow, 0.3 * (t / 20.0) ** 3, t)], ["C_0", "C_x"], "C")
    assert c.band_hz == MIN_BAND_HZ and c.clipped == "min" and c.edges["s"]["limited_by"] == "C_x regressor"
    assert "clipped to the minimum" in c.describe()
    from aerofit.errors import EstimationError

    for bad in ("automatic", True, 0.0):
        with pytest.raises(EstimationError, match="band_hz"):
            EquationError(band_hz=bad)  # type: ignore[arg-type]
    with pytest.raises(EstimationError, match="tsqr"):
        EquationError(band_hz="auto", solver="tsqr")


def test_stepwise_fits_the_selected_terms_in_the_band_chosen_for_the_search() -> None:
    from aerofit.estimate.equation_error.regression import GroupDesign
    from aerofit.estimate.equation_error.stepwise import stepwise

    data = [noisy_record(s) for s in range(2)]
    full = model().with_terms([make_term("Cm_junk", "Cm", "alpha*alpha")])
    chosen = GroupDesign(full, "Cm", data, band_hz="auto").band_choice
    assert chosen is not None
    sw = stepwise(full, "Cm", data, estimator=EquationError(band_hz="auto"))
    assert "Cm_q" in sw.selected and "Cm_de" in sw.selected
    s = sw.result.settings
    assert s["band_rule"] == "auto" and s["band_hz"] == chosen.band_hz
    assert s["band_auto"]["per_maneuver"] == chosen.to_dict()["per_maneuver"]
