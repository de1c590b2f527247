"""The simulator's allocation-free term-model evaluator equals the aero package's kernel.

``aerofit.sim._aero.eval_term_aero`` re-implements ``aerofit.aero.compiled.eval_body_coefficients``
(docs/AERO_INTERFACE.md) without allocations, with the spline bases contracted with theta per
trajectory (``contract_theta``); both must give the same coefficients to rounding, for random
variables over (and beyond) the knot ranges, random parameters, every configuration's mask,
and the α̇ update must equal a full evaluation.  A ``LinearAero`` runs as the term model
``linear_term_aero``: it must give the affine formula itself (``linear_coefficients``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aerofit.aero.compiled import eval_body_coefficients
from aerofit.campaign import s3b
from aerofit.sim._aero import (
    COEFFICIENTS,
    LinearAero,
    TermAero,
    _locate,
    contract_theta,
    eval_plan,
    eval_plan_rates,
    eval_term_aero,
    eval_term_aero_rates,
    linear_coefficients,
    linear_term_aero,
    make_plan,
    term_aero,
)
from aerofit.sim._layout import N_VAR, V_ADOT, V_BDOT, VARIABLES


@njit(cache=True)
def _plan_all(X, theta, active, ta):  # type: ignore[no-untyped-def]
    n = X.shape[0]
    pln = np.empty((n, 6))
    pup = np.empty((n, 6))
    o = np.empty(6)
    plan = make_plan(theta, active, ta)
    for i in range(n):
        x = X[i].copy()
        eval_plan(x, plan, active, ta, o)
        pln[i] = o
        a, b = x[V_ADOT], x[V_BDOT]
        x[V_ADOT] = 0.0
        x[V_BDOT] = 0.0
        eval_plan(x, plan, active, ta, o)
        x[V_ADOT] = a
        x[V_BDOT] = b
        eval_plan_rates(x, plan, active, ta, o)
        pup[i] = o
    return pln, pup


@njit(cache=True)
def _both(X, theta, thc, active, ca, ta):  # type: ignore[no-untyped-def]
    n = X.shape[0]
    ref = np.empty((n, 6))
    raw = np.empty((n, 6))
    con = np.empty((n, 6))
    upd = np.empty((n, 6))
    o = np.empty(6)
    pln, pup = _plan_all(X, theta, active, ta)
    for i in range(n):
        x = X[i].copy()
        eval_body_coefficients(x, theta, active, ca, o)
        ref[i] = o
        eval_term_aero(x, theta, active, ta, o)
        raw[i] = o
        eval_term_aero(x, thc, active, ta, o)
        con[i] = o
        a, b = x[V_ADOT], x[V_BDOT]
        x[V_ADOT] = 0.0
        x[V_BDOT] = 0.0
        eval_term_aero(x, thc, active, ta, o)
        x[V_ADOT] = a
        x[V_BDOT] = b
        eval_term_aero_rates(x, thc, active, ta, o)
        upd[i] = o
    return ref, raw, con, upd, pln, pup


def test_term_evaluator_matches_aero_kernel():
    assert list(VARIABLES) == list(__import__("aerofit.aero.model", fromlist=["VARIABLES"]).VARIABLES)
    rng = np.random.default_rng(7)
    for model in (s3b.truth_model(), s3b.baseline_model()):
        ca = model.compile()
        ta = term_aero(ca)
        assert isinstance(ta, TermAero) and ta.n_theta == len(model.theta)
        n = 400
        X = np.zeros((n, N_VAR))
        lo = dict(alpha=-0.3, beta=-0.3, mach=0.1, de=-0.4, da=-0.3, dr=-0.4, dsp=-0.6, dH=-0.2, dF=0.0)
        hi = dict(alpha=0.7, beta=0.3, mach=0.9, de=0.3, da=0.3, dr=0.4, dsp=0.6, dH=0.1, dF=0.6)
        for j, v in enumerate(VARIABLES):
            X[:, j] = rng.uniform(lo.get(v, -0.05), hi.get(v, 0.05), n)
        X[:, VARIABLES.index("V")] = rng.uniform(60, 220, n)
        X[:, VARIABLES.index("dLG")] = rng.integers(0, 2, n)
        for meta in ({"flap_deg": 0, "gear": "up"}, {"flap_deg": 25, "gear": "down"}, {"flap_deg": 40, "gear": "down"}):
            act = np.asarray(model.active_mask(meta), dtype=np.bool_)
            theta = np.asarray(model.theta) * (1 + 0.1 * rng.standard_normal(len(model.theta)))
            thc = contract_theta(theta, ta)
            ref, raw, con, upd, pln, pup = _both(X, theta, thc, act, ca, ta)
            scale = np.maximum(np.max(np.abs(ref), axis=0), 1e-3)
            assert np.max(np.abs(raw - ref) / scale) < 1e-12
            assert np.max(np.abs(con - ref) / scale) < 1e-11
            assert np.max(np.abs(upd - ref) / scale) < 1e-11
            # the per-trajectory plan (what the simulator runs)
            assert np.max(np.abs(pln - ref) / scale) < 1e-11
            assert np.max(np.abs(pup - ref) / scale) < 1e-11
            assert np.max(np.abs(ref)) > 0.1


@njit(cache=True)
def _locate_all(ta, g, X):  # type: ignore[no-untyped-def]
    s = np.empty(X.shape[0], dtype=np.int64)
    d = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        s[i], d[i] = _locate(ta, g, X[i])
    return s, d


def test_interval_table_equals_the_search():
    """The plan locates a spline interval by a uniform table and a correction step; it must pick
    the interval ``aerofit.aero.compiled._basis`` searches for, #{knots[1 .. K-2] < x} with x
    clamped to the knots, also exactly at, and one ulp either side of, every knot."""
    rng = np.random.default_rng(3)
    n_groups = 0
    for model in (s3b.truth_model(), s3b.baseline_model()):
        ta = term_aero(model.compile())
        for g in range(ta.g_nk.shape[0]):
            K = int(ta.g_nk[g])
            kn = ta.g_knots[g, :K]
            X = np.concatenate([kn, np.nextafter(kn, -np.inf), np.nextafter(kn, np.inf),
                                rng.uniform(kn[0] - 0.3 * (kn[-1] - kn[0]), kn[-1] + 0.3 * (kn[-1] - kn[0]), 500)])
            s, d = _locate_all(ta, g, X)
            xc = np.clip(X, kn[0], kn[-1])
            ref = np.array([int(np.sum(kn[1:K - 1] < v)) for v in xc])
            np.testing.assert_array_equal(s, ref)
            np.testing.assert_array_equal(d, xc - kn[ref])
            n_groups += 1
        s, _ = _locate_all(ta, 0, np.array([np.nan]))
        assert 0 <= s[0] <= ta.g_nk[0] - 2  # NaN stays in range (the state check reports it)
    assert n_groups >= 3


def test_linear_model_runs_as_terms():
    """The linear model's term form: term p is parameter p (its name, coefficient and variable),
    its plan gives the affine formula bitwise (finite variables), the α̇ update to rounding, and
    masking a term is zeroing its parameter."""
    ta = linear_term_aero()
    P = LinearAero.n_params()
    assert isinstance(ta, TermAero) and ta.n_theta == P and ta.t_slot.shape[0] == P
    for p, name in enumerate(LinearAero.parameter_names()):
        coef, var = name.split("_", 1)
        assert ta.t_slot[p] == COEFFICIENTS.index(coef) and ta.t_poff[p] == p
        assert ta.t_rvar[p] == (-1 if var == "0" else VARIABLES.index(var)) and ta.t_rcoef[p] == 1.0
        assert ta.t_rate[p] == (var in ("adothat", "bdothat"))
    assert ta.force_mode == 0 and ta.moment_mode == 0 and np.all(ta.t_kind == 0)
    rng = np.random.default_rng(11)
    X = rng.uniform(-0.5, 0.5, (300, N_VAR))
    X[:, VARIABLES.index("V")] = rng.uniform(60, 220, X.shape[0])
    theta = rng.standard_normal(P) * (rng.uniform(size=P) < 0.6)
    theta[1 + VARIABLES.index("mach")::N_VAR + 1] = 0.0  # a variable no coefficient uses
    active = np.ones(P, dtype=np.bool_)
    ref = np.array([linear_coefficients(x, theta) for x in X])
    pln, pup = _plan_all(X, theta, active, ta)
    np.testing.assert_array_equal(pln, ref)
    np.testing.assert_allclose(pup, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
    off = rng.uniform(size=P) < 0.3
    pln_m, _ = _plan_all(X, theta, ~off, ta)
    np.testing.assert_array_equal(pln_m, np.array([linear_coefficients(x, np.where(off, 0.0, theta)) for x in X]))
    zero, _ = _plan_all(X, np.zeros(P), active, ta)  # the JSBSim check's "no aerodynamics"
    np.testing.assert_array_equal(zero, 0.0)
