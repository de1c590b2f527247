"""State corrections of a Kalman filter run on the simulator, in physical coordinates.

The filter-error method (:mod:`aerofit.estimate.filter_error.nonlinear`) corrects the simulated
state at every sample by the gain times the innovation.  Its states are the physical ones of
the state override (:data:`aerofit.sim._override.OVERRIDE_NAMES`: V, α, β air-relative at the
CG, the 3-2-1 Euler angles, the body rates and the altitude), not the simulator's quaternion
and body velocities: a correction of α by δ is then the velocity rotated by δ at constant V and
β, as the linearized model the gain comes from means it, and the quaternion stays a unit one.
The corrected state is written back through :func:`~aerofit.sim._override.apply_override`, so
the two agree on the conversions.  Small compiled functions of their own: they do not inline
the right-hand side, so they compile in seconds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from ._aero import make_plan
from ._integrate import run_core
from ._layout import I_GUST, N_OUT, N_STATE
from ._override import N_OV, air_velocity, apply_override, quat_euler

_JIT: dict[str, Any] = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def physical_state(x, u, out):  # type: ignore[no-untyped-def]
    """The override quantities (V α β φ θ ψ p q r h) of simulator state *x* with inputs *u*
    (the wind and the gust of *u* make V, α, β air-relative) into *out* (N_OV)."""
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    out[3], out[4], out[5] = quat_euler(q0 / nq, q1 / nq, q2 / nq, q3 / nq)
    _, _, _, ua, va, wa = air_velocity(q0, q1, q2, q3, x[3], x[4], x[5], u)
    V = math.sqrt(ua * ua + va * va + wa * wa)
    out[0] = V
    out[1] = math.atan2(wa, ua)
    out[2] = math.asin(min(max(va / V, -1.0), 1.0))
    out[6] = x[10]
    out[7] = x[11]
    out[8] = x[12]
    out[9] = -x[2]


@njit(**_JIT)
def physical_batch(X, U, out):  # type: ignore[no-untyped-def]
    """:func:`physical_state` of every row of *X* (B, N_STATE) with inputs *U* (B, N_IN)."""
    for b in range(X.shape[0]):
        physical_state(X[b], U[b], out[b])


@njit(**_JIT)
def correct_batch(X, U, D, mask):  # type: ignore[no-untyped-def]
    """Add the corrections *D* (B, N_OV) to the masked physical quantities of every state row
    of *X* (B, N_STATE, in place), the air-relative ones with the inputs *U* (B, N_IN)."""
    ov = np.empty(N_OV)
    for b in range(X.shape[0]):
        physical_state(X[b], U[b], ov)
        for j in range(N_OV):
            ov[j] += D[b, j]
        apply_override(X[b], U[b], ov, mask)


@njit(**_JIT)
def filter_batch(X0, U, OV, mask, nsamp, dt, which, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table,  # type: ignore[no-untyped-def]
                 Z, K, kidx, oi, wrap, phys_idx, fmask, Phig, Cg, ys, eps, xs, gs, status, fail_k):
    """The Kalman filter on the simulator over whole trajectories r = 0..R-1 (arguments up to
    *table* as :func:`~aerofit.sim._integrate.run_batch_serial`'s, one trajectory per row).

    At every sample k of trajectory r: the predicted outputs ``ỹ[oi]`` go to ``ys[r, k]``, the
    innovations ``Z[r, k] − ỹ`` (angles in *wrap* wrapped to ±π; zero where the measurement is
    missing) to ``eps[r, k]``; the gain ``K[kidx[r], k or 0]`` (ns × ny: one row per sample, or
    one for all) times the innovation corrects the physical states *phys_idx* (its first rows,
    written back through :func:`apply_override` with *fmask*) and the gust model's states (the
    rows after them); then one step of :func:`~aerofit.sim._integrate.run_core` integrates from
    the corrected state with the body-axis gust ``Cg[r] g`` at the step's start and
    ``Cg[r] Phig[r] g`` at its end, and the gust states propagate by ``Phig[r]``.  Where *xs*
    (and *gs*) have samples, the a-priori simulator states (gust states) of every sample go
    there.  ``status[r]``, ``fail_k[r]``: the simulator's status and the first sample it failed
    at (-1 if none); *ys* past it are left as given (NaN).

    The aero plan is made once per trajectory and the sample loop stays compiled: stepping
    the simulator from Python one sample at a time cost a plan and a dispatch per sample.
    """
    R = X0.shape[0]
    ny = oi.shape[0]
    ns = K.shape[2]
    nK = K.shape[1]
    n_phys = phys_idx.shape[0]
    ng = Phig.shape[1]
    nin = U.shape[2]
    n_ov = OV.shape[1]
    keep = xs.shape[1] > 0
    e = np.empty(ny)
    D = np.zeros(N_OV)
    ov = np.empty(N_OV)
    G = np.empty(ng)
    gn = np.empty(ng)
    x = np.empty(N_STATE)
    y = np.empty(N_OUT)
    U2 = np.empty((2, nin))
    OV2 = np.empty((2, N_OV))
    st2 = np.empty((2, N_STATE))
    o2 = np.empty((2, N_OUT))
    nod = np.empty(0)
    one = np.int64(1)
    two = np.int64(2)
    for r in range(R):
        m = which[r]
        n = nsamp[m]
        plan = make_plan(theta[r], active[r], ca)
        for i in range(N_STATE):
            x[i] = X0[r, i]
        for i in range(ng):
            G[i] = 0.0
        # the prediction at sample 0: the start state's outputs (and its envelope check)
        for c in range(nin):
            U2[0, c] = U[m, 0, c]
            U2[1, c] = U[m, min(1, n - 1), c]
        for c in range(N_OV):
            OV2[0, c] = OV[m, 0, c]
            OV2[1, c] = OV[m, min(1, n_ov - 1), c]
        st, kf = run_core(x, U2, OV2, mask, one, dt[m], nsub, plan, active[r], ca, ac, g_n1, g_mach, g_alt, table,
                          st2, o2, nod)
        status[r] = st
        fail_k[r] = -1
        if st != 0:
            fail_k[r] = 0
            continue
        for i in range(N_OUT):
            y[i] = o2[0, i]
        for kk in range(n):
            for j in range(ny):
                yj = y[oi[j]]
                ej = Z[r, kk, j] - yj
                if wrap[j]:
                    ej = (ej + math.pi) % (2.0 * math.pi) - math.pi
                ys[r, kk, j] = yj
                if not math.isfinite(ej):
                    ej = 0.0
                e[j] = ej
                eps[r, kk, j] = ej
            if keep:
                for i in range(N_STATE):
                    xs[r, kk, i] = x[i]
                for i in range(ng):
                    gs[r, kk, i] = G[i]
            kr = kidx[r]
            kt = kk if nK > 1 else 0
            any_phys = False
            for i in range(ns):
                dx = 0.0
                for j in range(ny):
                    dx += K[kr, kt, i, j] * e[j]
                if i < n_phys:
                    D[phys_idx[i]] = dx
                    any_phys = any_phys or dx != 0.0
                else:
                    G[i - n_phys] += dx
            if kk == n - 1:
                break
            k1 = kk + 1
            for c in range(nin):
                U2[0, c] = U[m, kk, c]
                U2[1, c] = U[m, k1, c]
            for c in range(N_OV):
                OV2[0, c] = OV[m, min(kk, n_ov - 1), c]
                OV2[1, c] = OV[m, min(k1, n_ov - 1), c]
            for i in range(ng):
                acc = 0.0
                for j in range(ng):
                    acc += Phig[r, i, j] * G[j]
                gn[i] = acc
            for c in range(3):
                g0 = 0.0
                g1 = 0.0
                for i in range(ng):
                    g0 += Cg[r, c, i] * G[i]
                    g1 += Cg[r, c, i] * gn[i]
                U2[0, I_GUST + c] += g0
                U2[1, I_GUST + c] += g1
            if any_phys:
                physical_state(x, U2[0], ov)
                for j in range(N_OV):
                    ov[j] += D[j]
                apply_override(x, U2[0], ov, fmask)
            st, kf = run_core(x, U2, OV2, mask, two, dt[m], nsub, plan, active[r], ca, ac, g_n1, g_mach, g_alt, table,
                              st2, o2, nod)
            if st != 0:
                status[r] = st
                fail_k[r] = kk + kf
                break
            for i in range(N_STATE):
                x[i] = st2[1, i]
            for i in range(N_OUT):
                y[i] = o2[1, i]
            for i in range(ng):
                G[i] = gn[i]
