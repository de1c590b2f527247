"""Batched RK4 with *state override*: some states taken from measurements (or held) throughout.

A longitudinal-only output-error fit replaces the lateral states (β, p, r, φ) by their measured
values (or holds them at their initial values), a lateral-directional-only fit the longitudinal
ones (V, α, q, θ) -- Klein & Morelli §6.3 ("measured states as inputs"), SIDPAC's ``ims``.  The
simulator of :mod:`aerofit.sim` integrates all 13 states; this kernel is its RK4 loop with one
addition: at every RK4 stage, and after every step, the overridden quantities are written into
the state before the derivative is evaluated, so the integrated states only see measured values
of the overridden ones.  The right-hand side, sensor model and divergence checks are the
simulator's own compiled functions (``aerofit.sim.eom.derivative``, ``sensors.sensor_outputs``,
``_integrate.check_state`` / ``interp_inputs``), so both kernels compute the same physics.

Override quantities (columns of ``OV``, in this order): V, α, β (air-relative at the CG, wind and
gust of the inputs accounted for), φ, θ, ψ (3-2-1 Euler angles), p, q, r.  They are interpolated
linearly between samples like the inputs (ψ must be unwrapped by the caller).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

from ..sim._aero import prepare_theta
from ..sim._integrate import check_state, interp_inputs
from ..sim._layout import I_GUST, I_WIND, N_AUX, N_IN, N_OUT, N_STATE, N_VAR, ST_OK
from ..sim.eom import derivative
from ..sim.sensors import sensor_outputs

OVERRIDE_NAMES = ("V", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r")
N_OV = len(OVERRIDE_NAMES)

_JIT: dict[str, Any] = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def _interp_ov(OV, k, f, n, out):  # type: ignore[no-untyped-def]
    k0 = k if k < n - 1 else n - 2
    ff = f if k < n - 1 else 1.0
    for j in range(OV.shape[1]):
        a = OV[k0, j]
        out[j] = a + ff * (OV[k0 + 1, j] - a)


@njit(**_JIT)
def apply_override(x, u, ov, mask):  # type: ignore[no-untyped-def]
    """Write the masked override quantities *ov* (N_OV) into state *x* in place."""
    att = mask[3] or mask[4] or mask[5]
    vel = mask[0] or mask[1] or mask[2]
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    if att:
        nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0, q1, q2, q3 = q0 / nq, q1 / nq, q2 / nq, q3 / nq
        phi = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
        theta = math.asin(min(max(2.0 * (q0 * q2 - q3 * q1), -1.0), 1.0))
        psi = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
        if mask[3]:
            phi = ov[3]
        if mask[4]:
            theta = ov[4]
        if mask[5]:
            psi = ov[5]
        c1, s1 = math.cos(psi / 2), math.sin(psi / 2)
        c2, s2 = math.cos(theta / 2), math.sin(theta / 2)
        c3, s3 = math.cos(phi / 2), math.sin(phi / 2)
        q0 = c1 * c2 * c3 + s1 * s2 * s3
        q1 = c1 * c2 * s3 - s1 * s2 * c3
        q2 = c1 * s2 * c3 + s1 * c2 * s3
        q3 = s1 * c2 * c3 - c1 * s2 * s3
        x[6], x[7], x[8], x[9] = q0, q1, q2, q3
    if vel:
        c11 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
        c12 = 2.0 * (q1 * q2 + q0 * q3)
        c13 = 2.0 * (q1 * q3 - q0 * q2)
        c21 = 2.0 * (q1 * q2 - q0 * q3)
        c22 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
        c23 = 2.0 * (q2 * q3 + q0 * q1)
        c31 = 2.0 * (q1 * q3 + q0 * q2)
        c32 = 2.0 * (q2 * q3 - q0 * q1)
        c33 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
        nq2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
        wn, we, wd = u[I_WIND], u[I_WIND + 1], u[I_WIND + 2]
        wbx = (c11 * wn + c12 * we + c13 * wd) / nq2 + u[I_GUST]
        wby = (c21 * wn + c22 * we + c23 * wd) / nq2 + u[I_GUST + 1]
        wbz = (c31 * wn + c32 * we + c33 * wd) / nq2 + u[I_GUST + 2]
        ua, va, wa = x[3] - wbx, x[4] - wby, x[5] - wbz
        V = math.sqrt(ua * ua + va * va + wa * wa)
        alpha = math.atan2(wa, ua)
        beta = math.asin(min(max(va / V, -1.0), 1.0))
        if mask[0]:
            V = ov[0]
        if mask[1]:
            alpha = ov[1]
        if mask[2]:
            beta = ov[2]
        cb = math.cos(beta)
        x[3] = V * math.cos(alpha) * cb + wbx
        x[4] = V * math.sin(beta) + wby
        x[5] = V * math.sin(alpha) * cb + wbz
    for j in range(3):
        if mask[6 + j]:
            x[10 + j] = ov[6 + j]


@njit(**_JIT)
def run_one_override(x0, U, OV, mask, n, dt, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table,  # type: ignore[no-untyped-def]
                     states, outputs):
    """One trajectory with overridden states; returns (status, failing sample index or -1).

    The RK4 loop of :func:`aerofit.sim._integrate.run_one` with the override applied before
    every derivative evaluation.  One call site each for the (inlined, large) derivative and the
    override, as in the simulator's kernel: numba compiles one copy instead of five.
    """
    plan = prepare_theta(theta, active, ca)
    x = x0.copy()
    xt = np.empty(N_STATE)
    K = np.empty((4, N_STATE))
    u = np.empty(N_IN)
    ud = np.empty(N_IN)
    ov = np.empty(OV.shape[1])
    aux = np.empty(N_AUX)
    var = np.empty(N_VAR)
    coef = np.empty(6)
    h = dt / nsub
    fs = 1.0 / nsub
    status = ST_OK
    fail = -1
    for k in range(n):
        for s in range(nsub):
            for st in range(4):
                if st == 0:
                    f = s * fs
                    # the state itself carries the override at each (sub)step start
                    _interp_ov(OV, k, f, n, ov)
                    interp_inputs(U, k, f, n, dt, u, ud)
                    apply_override(x, u, ov, mask)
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
                interp_inputs(U, k, f, n, dt, u, ud)
                _interp_ov(OV, k, f, n, ov)
                apply_override(xt, u, ov, mask)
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
    return status, fail


@njit(parallel=True, **_JIT)
def run_batch_override(X0, U, OV, mask, nsamp, dt, which, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table,  # type: ignore[no-untyped-def]
                       states, outputs, status, fail_k):
    """Trajectories b = 0..B-1 in parallel; trajectory b uses input and override set ``which[b]``."""
    for b in prange(X0.shape[0]):
        m = which[b]
        st, kf = run_one_override(X0[b], U[m], OV[m], mask, nsamp[m], dt[m], nsub, theta[b], active[b], ca, ac,
                                  g_n1, g_mach, g_alt, table, states[b], outputs[b])
        status[b] = st
        fail_k[b] = kf
