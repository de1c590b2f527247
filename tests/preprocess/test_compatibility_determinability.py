"""Data compatibility estimates only what the maneuvers determine (option ``hold_undetermined``).

Provenance of the truth: the analytic flights of _flight.py (exact kinematics, independent of
aerofit's integrator) measured by ``measure`` with SensorErrors' injected errors (seed 5), in a
constant wind (4, -3, 0) m/s, 50 Hz:

* ``SHSS``: a steady-heading sideslip defined below, 12 s: a slow rudder doublet (sideslip
  ±0.06 rad, bank 0.3 × sideslip) at a constant heading of 2 rad, pitch attitude within
  ±0.003 rad.  The airspeed bias b_V and the along-track wind are then told apart only by the
  pitch motion (the α vane sees the horizontal wind through sin θ), i.e. hardly at all: the
  fault the user reported.  The airspeed sensor here has no bias (b_V = 0 injected).
* ``TURN``: turn_flight (a 360° turn, 40 s), in the same block as SHSS, with b_V = 1.5 m/s
  injected in both: the heading change separates the wind from the airspeed bias.

Measured (seed 5, SciPy 1.17, default options but ``input_noise_draws=30``):
SHSS alone, without the rule (the behaviour before it): b_V = 1.60 ± 2.02 m/s, applied (the
airspeed shifted by 1.6 m/s, q̄ by 5 %); its std is 0.67 of the plausible range (3 m/s), above
the default fraction 0.5.  With the rule, b_V is held at 0 and named, and the refit recovers
every other injected error within 1.9 standard errors (b_az 1.9, k_beta 1.7).  SHSS + TURN:
b_V = 1.4985 ± 0.0031 m/s, its std 0.001 of the plausible range, estimated and applied as
before, every estimate within 1.1 standard errors.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from _flight import Flight, SensorErrors, doublet, make_aircraft, measure, truth, turn_flight
from test_commands import AIRCRAFT_TOML

from aerofit.cli import main
from aerofit.errors import SchemaError
from aerofit.preprocess import Calibration, CompatibilityOptions, apply_calibration, calibrate, preprocess
from aerofit.store.database import Database

WIND = (4.0, -3.0, 0.0)
OPTS = CompatibilityOptions(input_noise_draws=30)
OTHERS = ("b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "k_alpha", "b_alpha", "k_beta", "b_beta")
# absolute bounds beside the statistical ones (an absurd std would otherwise let anything pass)
ABS_TOL = {"b_ax": 0.01, "b_ay": 0.01, "b_az": 0.01, "b_p": 1e-4, "b_q": 1e-4, "b_r": 1e-4, "k_alpha": 0.1,
           "b_alpha": 0.01, "k_beta": 0.015, "b_beta": 0.01, "w_n": 0.5, "w_e": 0.5, "b_V": 0.1}


def steady_heading_sideslip(V0: float = 61.0, psi0: float = 2.0) -> Flight:
    b = doublet(0.06, 3.0, 1.5)
    return Flight(V=lambda t: V0 + 0.3 * np.sin(0.3 * t) + 0 * t,
                  alpha=lambda t: 0.075 + 0.003 * np.sin(0.6 * t) + 0 * t,
                  beta=b, phi=lambda t: 0.3 * b(t) + 0 * t,
                  theta=lambda t: 0.075 + 0.003 * np.sin(0.5 * t) + 0 * t,
                  psi=lambda t: psi0 + 0.0 * t)


def _shss(err: SensorErrors, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    ac = make_aircraft()
    man = measure(truth(steady_heading_sideslip(), np.arange(0, 12.0, 0.02), wind=WIND), ac, err, rng,
                  maneuver_id="SHSS")
    return ac, man, preprocess(man, ac).data


@pytest.fixture(scope="module")
def alone():  # type: ignore[no-untyped-def]
    ac, man, pre = _shss(SensorErrors(b_V=0.0), np.random.default_rng(5))
    return ac, man, pre, calibrate([pre], ac, OPTS), calibrate([pre], ac, CompatibilityOptions(
        input_noise_draws=30, hold_undetermined=False))


def _within(cal: Calibration, err: SensorErrors, names: tuple[str, ...]) -> None:
    for k in names:
        v, s = cal.value(k), cal.std_of(k)
        want = WIND[("w_n", "w_e").index(k)] if k.startswith("w_") else getattr(err, k)
        assert 0 < s < ABS_TOL[k], (k, s)
        assert abs(v - want) < 3 * s, (k, v, want, s)
        assert abs(v - want) < ABS_TOL[k], (k, v, want)


def test_without_the_rule_an_undetermined_airspeed_bias_is_applied(alone) -> None:  # type: ignore[no-untyped-def]
    # the behaviour the user reported (and the option's off state): b_V estimated with a std
    # larger than its value and beyond the determinability threshold, and applied to V and qbar
    ac, _, pre, _, off = alone
    assert off.success, off.message
    v, s = off.value("b_V"), off.std_of("b_V")
    assert s > abs(v) > 1.0 and s > 0.5 * 3.0, (v, s)
    assert off.undetermined == {}
    th = apply_calibration(pre, off, ac, maneuver_id="SHSS")
    np.testing.assert_allclose(th["V"], pre["V"] - v, rtol=1e-12)
    assert np.mean(th["qbar"] / pre["qbar"]) < 0.96  # q̄ 5 % low: every coefficient 5 % high


def test_an_undetermined_airspeed_bias_is_held_at_zero_and_named(alone) -> None:  # type: ignore[no-untyped-def]
    ac, _, pre, cal, off = alone
    assert cal.success, cal.message
    assert list(cal.undetermined) == ["b_V"]
    why = cal.undetermined["b_V"]
    assert why["plausible"] == 3.0 and why["threshold"] == pytest.approx(1.5)
    assert why["std"] > why["threshold"] and why["std"] > abs(why["estimate"])
    assert why["estimate"] == pytest.approx(off.value("b_V")) and why["std"] == pytest.approx(off.std_of("b_V"))
    assert why["reason"].startswith("std 2.02 > 0.5 × plausible range 3 = 1.5 m/s"), why["reason"]
    assert "b_V" not in cal.names and cal.held["b_V"] == 0.0 and cal.value("b_V") == 0.0
    assert any(n.startswith("b_V held at 0: not determined by these maneuvers (std 2.02 > 0.5") for n in cal.notes)
    assert cal.options["hold_undetermined"] is True and "b_V" in cal.options["estimate"]  # as the user gave them
    # the refit without it: every other injected error (and the wind) within 3 standard errors
    _within(cal, SensorErrors(b_V=0.0), (*OTHERS, "w_n", "w_e"))
    # not applied: the airspeed and dynamic pressure keep their measured values
    th = apply_calibration(pre, cal, ac, maneuver_id="SHSS")
    np.testing.assert_array_equal(th["V"], pre["V"])
    np.testing.assert_allclose(th["qbar"], pre["qbar"], rtol=1e-12)


def test_the_held_parameter_is_in_the_summary_and_the_record(alone) -> None:  # type: ignore[no-untyped-def]
    *_, cal, _ = alone
    line = next(ln for ln in cal.summary().splitlines() if ln.strip().startswith("b_V"))
    assert "(held: not determined, std 2.02 > 0.5 × plausible range 3 = 1.5 m/s)" in line
    d = cal.to_dict()
    assert set(d["undetermined"]) == {"b_V"} and d["held"]["b_V"] == 0.0
    back = Calibration.from_dict(d)
    assert back.undetermined == cal.undetermined
    assert Calibration.from_dict({k: v for k, v in d.items() if k != "undetermined"}).undetermined == {}  # older records


def test_a_parameter_the_user_fixed_stays_fixed(alone) -> None:  # type: ignore[no-untyped-def]
    ac, _, pre, *_ = alone
    est = tuple(k for k in OPTS.estimate if k != "b_V")
    cal = calibrate([pre], ac, CompatibilityOptions(input_noise_draws=30, estimate=est, fixed={"b_V": 0.3}))
    assert cal.success, cal.message
    assert cal.undetermined == {} and cal.held["b_V"] == 0.3
    th = apply_calibration(pre, cal, ac, maneuver_id="SHSS")
    np.testing.assert_allclose(th["V"], pre["V"] - 0.3, rtol=1e-12)


def test_a_determined_airspeed_bias_is_estimated_and_applied() -> None:
    # the same steady-heading sideslip in a block with a 360° turn: the heading change separates
    # the along-track wind from the airspeed bias, and b_V (1.5 m/s injected) is estimated
    err = SensorErrors()
    rng = np.random.default_rng(5)
    ac, _, shss = _shss(err, rng)
    turn = measure(truth(turn_flight(T=40.0), np.arange(0, 40.0, 0.02), wind=WIND), ac, err, rng, maneuver_id="TURN")
    pre = [shss, preprocess(turn, ac).data]
    cal = calibrate(pre, ac, OPTS, block="B1")
    assert cal.success, cal.message
    assert cal.undetermined == {}
    assert cal.std_of("b_V") < 0.05 * 3.0  # a twentieth of the plausible range: far from the threshold
    _within(cal, err, (*OTHERS, "b_V", "w_n", "w_e"))
    th = apply_calibration(shss, cal, ac, maneuver_id="SHSS")
    np.testing.assert_allclose(th["V"], shss["V"] - cal.value("b_V"), rtol=1e-12)


def test_the_determinability_fraction_must_be_positive() -> None:
    for bad in (0.0, -0.5, float("nan")):
        with pytest.raises(SchemaError, match="compatibility option determinability must be a positive number"):
            CompatibilityOptions(determinability=bad)
    assert CompatibilityOptions().determinability == 0.5 and CompatibilityOptions().hold_undetermined is True


def test_the_calibrate_command_names_the_held_parameter(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ac_file = tmp_path / "testjet.toml"
    ac_file.write_text(AIRCRAFT_TOML)
    d = tmp_path / "db"
    with Database.init(d) as db:
        db.save_aircraft(ac_file)
        _, man, _ = _shss(SensorErrors(b_V=0.0), np.random.default_rng(5))
        db.import_maneuver(man.meta, man.data)
    assert main(["--db", str(d), "-q", "preprocess", "--maneuver", "SHSS"]) == 0
    out = tmp_path / "cal.json"
    assert main(["--db", str(d), "calibrate", "--maneuver", "SHSS", "--json", str(out)]) == 0
    cap = capsys.readouterr()
    text = " ".join((cap.out + cap.err).split())
    # (the default 100 input-noise draws: std 1.99, the module's 30: 2.02)
    assert re.search(r"block B1: b_V held at 0, not determined \(std 1\.99 > 0\.5 × plausible range 3 = 1\.5 m/s; "
                     r"estimate was 1\.6 ± 1\.99\)", text), text
    (blk,) = json.loads(out.read_text())["blocks"]
    assert set(blk["undetermined"]) == {"b_V"} and "b_V" not in blk["parameters"] and blk["held"]["b_V"] == 0.0
    assert main(["--db", str(d), "-q", "calibrate", "--maneuver", "SHSS", "--keep-undetermined", "--json", str(out)]) == 0
    (blk,) = json.loads(out.read_text())["blocks"]
    assert blk["undetermined"] == {} and blk["parameters"]["b_V"]["std"] > 1.5
    # the campaign form (the stage as `aerofit run` runs it): the stage summary lists it per block
    assert main(["--db", str(d), "calibrate", "--campaign", "x", "--json", str(out)]) == 0
    cap = capsys.readouterr()
    assert "block B1: b_V held at 0, not determined (std 1.99 > 0.5" in " ".join((cap.out + cap.err).split())
    summary = json.loads(out.read_text())["summary"]
    assert summary["undetermined"] == {"B1": ["b_V"]} and "b_V" not in summary["blocks"]["B1"]["estimates"]
    assert summary["blocks"]["B1"]["undetermined"]["b_V"]["threshold"] == pytest.approx(1.5)
