"""Objective-test checks on analytic responses with known frequency and damping."""

import numpy as np
import pytest

from aerofit.validate.modes import fit_oscillation
from aerofit.validate.qualification import DEG, dutch_roll, qualify, roll_response, short_period


def damped(t, wn, zeta, amp=0.05, phase=0.3):
    wd = wn * np.sqrt(1 - zeta**2)
    return amp * np.exp(-zeta * wn * t) * np.sin(wd * t + phase)


@pytest.mark.parametrize("wn,zeta", [(1.6, 0.12), (2.5, 0.3), (0.9, 0.05)])
def test_fit_oscillation_recovers_frequency_and_damping(wn, zeta):
    t = np.arange(0, 15, 0.02)
    rng = np.random.default_rng(0)
    y = damped(t, wn, zeta) + 0.01 + 0.0005 * rng.standard_normal(t.size)
    f = fit_oscillation(t, y)
    assert f.success
    assert f.omega_n == pytest.approx(wn, rel=0.01)
    assert f.zeta == pytest.approx(zeta, abs=0.005)
    assert f.period == pytest.approx(2 * np.pi / (wn * np.sqrt(1 - zeta**2)), rel=0.01)
    # amplitude and phase of the synthetic signal (damped() defaults)
    assert f.amplitude == pytest.approx(0.05, rel=0.02)
    assert f.phase == pytest.approx(0.3, abs=0.02)


def test_fit_reports_failure_on_flat_signal():
    t = np.arange(0, 5, 0.02)
    assert not fit_oscillation(t, np.zeros_like(t)).success


def test_dutch_roll_tolerances():
    t = np.arange(0, 20, 0.02)
    dr = np.where(t < 2.0, 5 * DEG, 0.0)
    free = np.where(t >= 2.0, damped(t - 2.0, 1.6, 0.12), 0.0)
    flight = {"r": free}
    # period error 4% (< 10%), damping +0.015 (< 0.02): pass
    ok = {"r": np.where(t >= 2.0, damped(t - 2.0, 1.6 * 1.04, 0.135), 0.0)}
    res = dutch_roll(t, flight, ok, dr)
    assert res.passed, res.criteria
    # damping off by 0.08 and T1/2 off by far more than 10%: fail on damping only
    bad = {"r": np.where(t >= 2.0, damped(t - 2.0, 1.6, 0.20), 0.0)}
    res = dutch_roll(t, flight, bad, dr)
    assert not res.passed
    per, damp = res.criteria
    assert per["passed"] and not damp["passed"]


def test_history_tolerances_use_the_larger_of_abs_and_percent():
    t = np.linspace(0, 10, 501)
    p = 30 * DEG * np.sin(t)  # peak 30 deg/s → 10% = 3 deg/s > 2 deg/s
    assert roll_response({"p": p}, {"p": p + 2.9 * DEG}).passed
    assert not roll_response({"p": p}, {"p": p + 3.1 * DEG}).passed
    f = {"theta": np.zeros_like(t), "q": np.zeros_like(t), "az": -9.80665 + 0 * t}
    s = {"theta": f["theta"] + 1.4 * DEG, "q": f["q"] + 5 * DEG, "az": f["az"] + 0.09 * 9.80665}
    assert short_period(f, s).passed  # pitch within 1.5 deg even though q is off
    s["az"] = f["az"] + 0.11 * 9.80665
    assert not short_period(f, s).passed


def test_dropout_samples_are_left_out_of_history_checks_not_failed():
    """A flight record with unrepaired dropouts (NaN) compared with a simulation equal to it:
    the check passes on the finite samples and counts the ones left out; a simulation that is
    not finite where flight is fails; a record mostly lost fails with a note."""
    t = np.linspace(0, 10, 501)
    f = {"theta": 0.02 * np.sin(t), "q": 0.02 * np.cos(t), "az": -9.80665 + 0 * t}
    s = {k: v.copy() for k, v in f.items()}
    for k in ("q", "az"):
        f[k][200:204] = np.nan
    res = short_period(f, s)
    assert res.passed, res.criteria
    assert [c["samples_left_out"] for c in res.criteria] == [0, 4, 4]
    s["az"][100] = np.nan
    assert not short_period(f, s).passed
    f["az"][:300] = np.nan
    bad = short_period(f, {k: v.copy() for k, v in f.items()})
    assert not bad.passed and "finite" in bad.criteria[2]["note"]


def test_qualify_selects_tests_by_maneuver_type():
    t = np.linspace(0, 10, 501)
    z = {k: np.zeros_like(t) for k in ("theta", "q", "az", "p", "r")}
    assert [c.test for c in qualify("elevator_3211", t, z, z)] == ["2.c.10"]
    assert [c.test for c in qualify("bank_to_bank", t, z, z)] == ["2.d.2"]
    names = [c.test for c in qualify("rudder_doublet", t, z, z, {"dr": np.zeros_like(t)})]
    assert names == ["2.d.6", "2.d.7"]
