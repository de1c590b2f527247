"""Data compatibility of a longitudinal-only record: no p, r, ay, phi, psi, beta_vane channels.

Provenance of the truth: ``level_lon_flight`` of _flight.py, the analytic longitudinal flight
(``lon_flight``: airspeed, angle-of-attack doublets, pitch attitude) with no lateral motion at
all, in calm air, 12 s at 50 Hz, measured with SensorErrors' defaults (seed 5); the record then
leaves out the lateral channels and the heading, keeping the GPS ground velocity ``vn ve vd``.

Options: the defaults (``input_noise_draws=30`` for time).  Without ``psi`` the calibration
takes the heading as the direction of the air-relative ground track (zero sideslip), fits
``V alpha_vane theta vn ve vd``, holds the horizontal wind (it cannot be told from that heading)
and does not estimate the biases of the channels taken as zero (docs/FORMATS.md, "Data
compatibility of a longitudinal-only record").

Measured (seed 5, SciPy 1.17): every longitudinal sensor error within 1.8 standard errors
(b_az 1.75, b_q 1.76).  On ``lon_flight`` itself (its 0.02 rad roll, 0.003 rad sideslip and
±0.01 rad heading wander unrecorded and so taken as zero) the same calibration meets the
model error (vn residual 0.2 m/s rms against 0.05 m/s of GPS noise): b_az at 3.0 and b_ax at 2.6
standard errors, the b_ax one 7 times wider.
"""

from __future__ import annotations

import numpy as np
import pytest
from _flight import SensorErrors, level_lon_flight, longitudinal_record, make_aircraft, measure, truth

from aerofit.errors import ChannelError
from aerofit.preprocess import CompatibilityOptions, apply_calibration, calibrate, preprocess
from aerofit.records import TimeHistory

LON_CHECKED = ("b_ax", "b_az", "b_q", "k_alpha", "b_alpha", "b_V")
ABS_TOL = {"b_ax": 0.01, "b_az": 0.01, "b_q": 1e-4, "k_alpha": 0.01, "b_alpha": 1e-3, "b_V": 0.05}  # test_compatibility's
OPTS = CompatibilityOptions(input_noise_draws=30)
PSI0 = -1.0  # level_lon_flight's heading [rad]


def _record(wind: tuple[float, float, float] = (0.0, 0.0, 0.0), keep: tuple[str, ...] = ()):  # type: ignore[no-untyped-def]
    ac = make_aircraft()
    t = np.arange(0, 12.0, 0.02)
    tr = truth(level_lon_flight(psi0=PSI0), t, wind=wind)
    man = measure(tr, ac, SensorErrors(), np.random.default_rng(5), maneuver_id="L1")
    return ac, tr, man, preprocess(longitudinal_record(man, keep=keep), ac).data


@pytest.fixture(scope="module")
def calm():  # type: ignore[no-untyped-def]
    ac, tr, man, pre = _record()
    return ac, tr, man, pre, calibrate([pre], ac, OPTS)


def test_longitudinal_sensor_errors_recovered_within_three_standard_errors(calm) -> None:  # type: ignore[no-untyped-def]
    *_, cal = calm
    assert cal.success, cal.message
    err = SensorErrors()
    for k in LON_CHECKED:
        v, s = cal.value(k), cal.std_of(k)
        assert 0 < s < ABS_TOL[k], (k, s)
        assert abs(v - getattr(err, k)) < 3 * s, (k, v, getattr(err, k), s)
        assert abs(v - getattr(err, k)) < ABS_TOL[k], (k, v)


def test_what_was_taken_as_zero_held_and_not_fitted_is_said(calm) -> None:  # type: ignore[no-untyped-def]
    *_, cal = calm
    (note,) = [n for n in cal.notes if n.startswith("L1: longitudinal-only record")]
    for s in ("p = r = 0 rad/s", "ay = 0 m/s**2", "beta = 0 rad", "roll attitude phi0 = 0 (no phi output)",
              "zero sideslip", "heading = direction of the air-relative ground track (vn, ve)"):
        assert s in note, s
    for k, c in (("b_ay", "ay"), ("b_p", "p"), ("b_r", "r")):
        assert f"{k} not estimated: no {c} channel (taken as zero in longitudinal-only records)" in cal.notes
        assert cal.held[k] == 0.0
    assert any(n.startswith("horizontal wind w_n, w_e not estimated: no maneuver of the block fits a heading")
               for n in cal.notes)
    assert cal.wind == (0.0, 0.0, 0.0)
    # the initial states: no roll, the heading from the track; the ground velocity all estimated
    assert {"theta0[L1]", "vn0[L1]", "ve0[L1]", "vd0[L1]"} <= set(cal.names)
    assert "phi0[L1]" not in cal.names and "psi0[L1]" not in cal.names
    assert np.arctan2(cal.value("ve0[L1]"), cal.value("vn0[L1]")) == pytest.approx(PSI0, abs=2e-3)
    assert set(cal.fit["L1"]) == {"V", "alpha_vane", "theta", "vn", "ve", "vd"}


def test_apply_calibration_corrects_the_longitudinal_channels(calm) -> None:  # type: ignore[no-untyped-def]
    ac, tr, _, pre, cal = calm
    th = apply_calibration(pre, cal, ac, maneuver_id="L1")
    for k in ("alpha", "q", "ax", "az", "V", "theta", "qhat", "adothat", "alpha_dot"):
        assert th.channel(k).provenance == "compatibility", k
    for k in ("p", "r", "ay", "beta", "phi", "psi", "p_s", "beta_dot"):
        assert k not in th, k
    assert np.sqrt(np.mean((th["alpha"] - tr.alpha) ** 2)) < 2e-3  # test_compatibility's bounds
    assert np.sqrt(np.mean((th["V"] - tr.V) ** 2)) < 0.3
    assert np.sqrt(np.mean((pre["alpha"] - tr.alpha) ** 2)) > 0.01  # uncorrected: the vane errors


def test_without_a_heading_the_along_track_wind_goes_into_the_airspeed_bias() -> None:
    # what the notes say: with the wind held at zero, the airspeed bias takes up the difference
    # between the airspeed and the ground speed, i.e. b_V − W·track (plus the crosswind's
    # second-order part): -3.2 m/s here for a 1.5 m/s bias in a (4, -3) m/s wind
    wind = (4.0, -3.0, 0.0)
    ac, tr, _, pre = _record(wind)
    cal = calibrate([pre], ac, OPTS)
    assert cal.success, cal.message
    want = SensorErrors().b_V + float(np.mean(tr.V - np.linalg.norm(tr.v_ned, axis=1)))
    assert want == pytest.approx(1.5 - (4.0 * np.cos(PSI0) - 3.0 * np.sin(PSI0)), abs=0.05)
    v, s = cal.value("b_V"), cal.std_of("b_V")
    assert abs(v - want) < 3 * s, (v, want, s)
    assert cal.value("b_V") < -3.0


def test_one_heading_cannot_separate_the_horizontal_wind_from_the_airspeed_bias() -> None:
    # the heading recorded: the wind is estimated by default, and a block flown at one heading
    # cannot give its crosswind (no sideslip to see it).  Without the determinability rule the
    # calibration fails and says which option runs; with it (the default) the wind component
    # that dominates the singular direction (w_n: 71 % of the crosswind at heading -1 rad) is
    # held at zero and named, and the rest is estimated (calm air: the truth is zero)
    ac, _, _, pre = _record(keep=("psi",))
    with pytest.warns(RuntimeWarning, match=r"not identifiable.*w_n, w_e.*flown on different headings: hold it "
                                            r"\(leave w_n, w_e out of the option estimate, or give them in fixed\)"):
        bad = calibrate([pre], ac, CompatibilityOptions(input_noise=False, hold_undetermined=False))
    assert not bad.success
    ruled = calibrate([pre], ac, CompatibilityOptions(input_noise=False))
    assert ruled.success, ruled.message
    assert list(ruled.undetermined) == ["w_n"] and ruled.held["w_n"] == 0.0 and "w_n" not in ruled.names
    assert "condition number inf > max_condition 1e+09" in ruled.undetermined["w_n"]["reason"]
    assert abs(ruled.value("b_V") - SensorErrors().b_V) < 3 * ruled.std_of("b_V") < 1.0
    assert abs(ruled.value("w_e")) < 3 * ruled.std_of("w_e") < 1.0
    held = calibrate([pre], ac, CompatibilityOptions(input_noise=False, estimate=tuple(
        k for k in OPTS.estimate if k not in ("w_n", "w_e"))))
    assert held.success, held.message
    assert "psi0[L1]" in held.names and "psi" in held.fit["L1"]
    assert abs(held.value("b_V") - SensorErrors().b_V) < 3 * held.std_of("b_V")


def test_a_record_with_lateral_channels_still_needs_the_heading(calm) -> None:  # type: ignore[no-untyped-def]
    ac, _, man, _, _ = calm
    pre = preprocess(man, ac).data
    th = TimeHistory(pre.t, {k: c for k, c in pre.channels.items() if k != "psi"}, name="L1")
    with pytest.raises(ChannelError, match=r"channel 'psi' is missing in L1 \(needed by data compatibility: a record "
                                           r"with lateral channels \(p, r, ay, beta\) needs the heading; a "
                                           r"longitudinal-only record \(none of them\) runs without it"):
        calibrate([th], ac, OPTS)
