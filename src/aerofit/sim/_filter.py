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

from ._layout import I_GUST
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
def filter_sample(kk, ypred, oi, Z, Kb, wrap, live, phys_idx, Gs, Phig, Cg, Ur, OVr, U2, OV2, X, mask, ys,  # type: ignore[no-untyped-def]
                  eps):
    """One sample *kk* of the filter on every trajectory row r, before its integration step:
    record the predicted outputs ``ypred[r, oi]`` in ``ys[r, kk]``, form the innovations
    ``Z[r, kk] − ỹ`` (angles in *wrap* wrapped to ±π; zero where the measurement is missing or
    the row not *live*) into ``eps[r, kk]``, add the gain's correction ``Kb[r] ε`` to the
    physical states *phys_idx* of ``X[r]`` (the first rows of *Kb*) and to the gust model's
    states ``Gs[r]`` (the rows after them), and load the step's two input rows and override rows
    into *U2*, *OV2*: the body-axis gust ``Cg[r] Gs[r]`` added to the first, its prediction
    ``Cg[r] Phig[r] Gs[r]`` to the second (the gust varies linearly over the step)."""
    n_max = Ur.shape[1]
    k1 = min(kk + 1, n_max - 1)
    ny = oi.shape[0]
    ns = Kb.shape[1]
    n_phys = phys_idx.shape[0]
    ng = Gs.shape[1]
    e = np.empty(ny)
    D = np.zeros(N_OV)
    ov = np.empty(N_OV)
    gn = np.empty(ng)
    for r in range(X.shape[0]):
        for j in range(ny):
            y = ypred[r, oi[j]]
            ej = Z[r, kk, j] - y
            if wrap[j]:
                ej = (ej + math.pi) % (2.0 * math.pi) - math.pi
            if live[r]:
                ys[r, kk, j] = y
            else:
                ej = 0.0
            if not math.isfinite(ej):
                ej = 0.0
            e[j] = ej
            eps[r, kk, j] = ej
        any_phys = False
        for i in range(ns):
            dx = 0.0
            for j in range(ny):
                dx += Kb[r, i, j] * e[j]
            if i < n_phys:
                D[phys_idx[i]] = dx
                any_phys = any_phys or dx != 0.0
            else:
                Gs[r, i - n_phys] += dx
        for c in range(Ur.shape[2]):
            U2[r, 0, c] = Ur[r, kk, c]
            U2[r, 1, c] = Ur[r, k1, c]
        for c in range(OVr.shape[2]):
            OV2[r, 0, c] = OVr[r, kk, c]
            OV2[r, 1, c] = OVr[r, k1, c]
        for i in range(ng):
            acc = 0.0
            for j in range(ng):
                acc += Phig[r, i, j] * Gs[r, j]
            gn[i] = acc
        for c in range(3):
            g0 = 0.0
            g1 = 0.0
            for i in range(ng):
                g0 += Cg[r, c, i] * Gs[r, i]
                g1 += Cg[r, c, i] * gn[i]
            U2[r, 0, I_GUST + c] += g0
            U2[r, 1, I_GUST + c] += g1
        if any_phys and live[r]:
            physical_state(X[r], U2[r, 0], ov)
            for j in range(N_OV):
                ov[j] += D[j]
            apply_override(X[r], U2[r, 0], ov, mask)


@njit(**_JIT)
def filter_advance(X, states, outs, ypred, Gs, Phig, alive):  # type: ignore[no-untyped-def]
    """After an integration step: the predicted states and outputs of the next sample (rows
    still *alive*) and the gust model's states propagated over the step (``Phig[r] Gs[r]``)."""
    ng = Gs.shape[1]
    gn = np.empty(ng)
    for r in range(X.shape[0]):
        if alive[r]:
            for i in range(X.shape[1]):
                X[r, i] = states[r, 1, i]
            for i in range(ypred.shape[1]):
                ypred[r, i] = outs[r, 1, i]
        for i in range(ng):
            acc = 0.0
            for j in range(ng):
                acc += Phig[r, i, j] * Gs[r, j]
            gn[i] = acc
        for i in range(ng):
            Gs[r, i] = gn[i]
