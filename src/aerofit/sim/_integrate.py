"""Compiled fixed-step RK4 over one trajectory and over a batch (numba ``prange``).

Inputs are sampled on a uniform grid (the data rate) and interpolated linearly at every RK4
stage time: within data interval k a stage at fraction f uses u = U[k] + f (U[k+1] - U[k]) and
the interval's slope for input rates.  Outputs at sample k come from the derivative evaluated at
(t_k, x_k), which is also the first RK4 stage of the next step, so they cost nothing extra.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

from ._aero import prepare_theta
from ._layout import (
    A_ALPHA,
    A_BETA,
    A_V,
    AC_ENV,
    N_AUX,
    N_IN,
    N_OUT,
    N_STATE,
    N_VAR,
    ST_ALPHA,
    ST_BETA,
    ST_H,
    ST_NONFINITE,
    ST_OK,
    ST_RATE,
    ST_V,
)
from ._nrt import borrow
from .eom import derivative
from .sensors import sensor_outputs

_JIT: dict[str, Any] = dict(cache=True, error_model="numpy", nogil=True)
_INL: dict[str, Any] = dict(inline="always", **_JIT)


@njit(**_INL)
def interp_inputs(U, k, f, n, dt, u, ud):  # type: ignore[no-untyped-def]
    """Inputs at fraction *f* of data interval *k* (k = n-1 holds the last sample)."""
    if k >= n - 1:
        k0 = n - 2
        f = 1.0
    else:
        k0 = k
    for j in range(U.shape[1]):
        a = U[k0, j]
        d = U[k0 + 1, j] - a
        u[j] = a + f * d
        ud[j] = d / dt


@njit(**_INL)
def check_state(x, aux, ac):  # type: ignore[no-untyped-def]
    """Divergence status of a state (0 = fine), see :data:`REASONS`."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return ST_NONFINITE
    for i in range(aux.shape[0]):
        if not math.isfinite(aux[i]):
            return ST_NONFINITE
    if aux[A_ALPHA] < ac[AC_ENV] or aux[A_ALPHA] > ac[AC_ENV + 1]:
        return ST_ALPHA
    if aux[A_BETA] < ac[AC_ENV + 2] or aux[A_BETA] > ac[AC_ENV + 3]:
        return ST_BETA
    if aux[A_V] < ac[AC_ENV + 4] or aux[A_V] > ac[AC_ENV + 5]:
        return ST_V
    h = -x[2]
    if h < ac[AC_ENV + 6] or h > ac[AC_ENV + 7]:
        return ST_H
    rmax = ac[AC_ENV + 8]
    if abs(x[10]) > rmax or abs(x[11]) > rmax or abs(x[12]) > rmax:
        return ST_RATE
    return ST_OK


@njit(**_JIT)
def run_one(x0, U, n, dt, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table, states, outputs):  # type: ignore[no-untyped-def]
    """Integrate one trajectory over *n* samples; returns (status, index of the failing sample).

    One call site for the (inlined) derivative: stage 0 of the first sub-step at sample k is
    also the output evaluation at t_k.
    """
    # All scratch lives in one array, and the hot loop uses reference-count-free views of it
    # (see _nrt.py).  A borrowed view does not keep its data alive, so ``work`` is used again
    # after the loop (single exit, no early return): numba frees a local array after its last
    # use, and freed scratch would be handed to the next allocation inside the aero model.
    work = np.empty(6 * N_STATE + 4 * N_IN + N_AUX + N_VAR + 6)
    work[:N_STATE] = x0
    o = 0
    x = borrow(work[o:o + N_STATE])
    o += N_STATE
    xt = borrow(work[o:o + N_STATE])
    o += N_STATE
    K = borrow(work[o:o + 4 * N_STATE].reshape((4, N_STATE)))
    o += 4 * N_STATE
    u = borrow(work[o:o + N_IN])
    o += N_IN
    ud = borrow(work[o:o + N_IN])
    o += N_IN
    ua = borrow(work[o:o + N_IN])
    o += N_IN
    du = borrow(work[o:o + N_IN])
    o += N_IN
    aux = borrow(work[o:o + N_AUX])
    o += N_AUX
    var = borrow(work[o:o + N_VAR])
    o += N_VAR
    coef = borrow(work[o:o + 6])
    # the model's parameters in the form its evaluation wants (the plan of a term model), made
    # once per trajectory and kept alive like ``work``
    thp = prepare_theta(theta, active, ca)
    plan = borrow(thp)
    # the arguments are kept alive by the caller
    U, active, ca, ac = borrow(U), borrow(active), borrow(ca), borrow(ac)
    g_n1, g_mach, g_alt, table = borrow(g_n1), borrow(g_mach), borrow(g_alt), borrow(table)
    states, outputs = borrow(states), borrow(outputs)
    h = dt / nsub
    fs = 1.0 / nsub
    status = ST_OK
    fail = -1
    nin = U.shape[1]
    for k in range(n):
        # this data interval's inputs (as interp_inputs): u = ua + f du, rates du / dt
        k0 = k if k < n - 1 else n - 2
        for j in range(nin):
            a = U[k0, j]
            d = U[k0 + 1, j] - a
            ua[j] = a
            du[j] = d
            ud[j] = d / dt
        for s in range(nsub):
            for st in range(4):
                if st == 0:
                    f = s * fs
                    for i in range(N_STATE):
                        xt[i] = x[i]
                elif st == 1:
                    f = (s + 0.5) * fs
                    for i in range(N_STATE):
                        xt[i] = x[i] + 0.5 * h * K[0, i]
                elif st == 2:
                    f = (s + 0.5) * fs
                    for i in range(N_STATE):
                        xt[i] = x[i] + 0.5 * h * K[1, i]
                else:
                    f = (s + 1.0) * fs
                    for i in range(N_STATE):
                        xt[i] = x[i] + h * K[2, i]
                if k >= n - 1:
                    f = 1.0
                if st != 2:  # stage 2 has stage 1's time
                    for j in range(nin):
                        u[j] = ua[j] + f * du[j]
                derivative(xt, u, ud, plan, active, ca, ac, g_n1, g_mach, g_alt, table, K[st], aux, var, coef)
                if st == 0 and s == 0:
                    status = check_state(x, aux, ac)
                    if status != ST_OK:
                        fail = k
                        break
                    for i in range(N_STATE):
                        states[k, i] = x[i]
                    sensor_outputs(x, K[0], aux, u, ac, outputs[k])
                    if k == n - 1:
                        break
            if status != ST_OK or k == n - 1:
                break
            for i in range(N_STATE):
                x[i] += h / 6.0 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
        if status != ST_OK or k == n - 1:
            break
    if status != ST_OK:
        for kk in range(fail, n):
            for i in range(N_STATE):
                states[kk, i] = np.nan
            for i in range(N_OUT):
                outputs[kk, i] = np.nan
    work[0] += 0.0 * (thp[0].size + thp[1].size)  # keeps ``work`` and ``thp`` alive until here (see above)
    return status, fail


@njit(parallel=True, **_JIT)
def run_batch(X0, U, nsamp, dt, which, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table, states, outputs, status, fail_k):  # type: ignore[no-untyped-def]
    """Integrate trajectories b = 0..B-1 in parallel; trajectory b uses input set ``which[b]``."""
    for b in prange(X0.shape[0]):
        m = which[b]
        st, kf = run_one(X0[b], U[m], nsamp[m], dt[m], nsub, theta[b], active[b], ca, ac,
                         g_n1, g_mach, g_alt, table, states[b], outputs[b])
        status[b] = st
        fail_k[b] = kf


@njit(**_JIT)
def run_batch_serial(X0, U, nsamp, dt, which, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table,  # type: ignore[no-untyped-def]
                     states, outputs, status, fail_k):
    """:func:`run_batch` on the calling thread (small batches; callers that parallelise themselves)."""
    for b in range(X0.shape[0]):
        m = which[b]
        st, kf = run_one(X0[b], U[m], nsamp[m], dt[m], nsub, theta[b], active[b], ca, ac,
                         g_n1, g_mach, g_alt, table, states[b], outputs[b])
        status[b] = st
        fail_k[b] = kf


@njit(**_JIT)
def prepare(theta, active, ca):  # type: ignore[no-untyped-def]
    """The aero model's plan for (theta, active) (:func:`aerofit.sim._aero.prepare_theta`), for
    callers that evaluate the derivative many times with one parameter vector."""
    return prepare_theta(theta, active, ca)


@njit(**_JIT)
def derivative_at(x, U, k, f, n, dt, theta, active, ca, ac, g_n1, g_mach, g_alt, table):  # type: ignore[no-untyped-def]
    """(xdot, aux, outputs) at fraction *f* of data interval *k*: the same right-hand side the
    integrator uses, for independent integrators, trim and tests."""
    return derivative_plan_at(x, U, k, f, n, dt, prepare_theta(theta, active, ca), active, ca, ac,
                              g_n1, g_mach, g_alt, table)


@njit(**_JIT)
def derivative_plan_at(x, U, k, f, n, dt, plan, active, ca, ac, g_n1, g_mach, g_alt, table):  # type: ignore[no-untyped-def]
    """:func:`derivative_at` with the plan made once by :func:`prepare`."""
    u = np.empty(N_IN)
    ud = np.empty(N_IN)
    xdot = np.empty(N_STATE)
    aux = np.empty(N_AUX)
    var = np.empty(N_VAR)
    coef = np.empty(6)
    out = np.empty(N_OUT)
    interp_inputs(U, k, f, n, dt, u, ud)
    derivative(x, u, ud, plan, active, ca, ac, g_n1, g_mach, g_alt, table, xdot, aux, var, coef)
    sensor_outputs(x, xdot, aux, u, ac, out)
    return xdot, aux, out
