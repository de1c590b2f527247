"""Compiled kernel of the flight-path reconstruction: strapdown kinematics in NED.

States: ground velocity in NED axes ``v = (v_N, v_E, v_D)`` [m/s], attitude quaternion
``q`` (scalar first, earth→body, :mod:`aerofit.frames` convention) and altitude ``h`` [m]:

    v̇ = C_beᵀ(q) a_b + (0, 0, g),   q̇ = ½ Ω(ω) q,   ḣ = −v_D

with ``a_b`` the specific force at the CG and ``ω`` the body rates, both sampled on the time
grid and linearly interpolated between samples; classical 4th-order Runge–Kutta, the
quaternion renormalised each step.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _deriv(v: np.ndarray, q: np.ndarray, a: np.ndarray, w: np.ndarray, g: float,
           dv: np.ndarray, dq: np.ndarray) -> float:
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    # C_be (earth->body); v_dot = C_be^T a + g e_z
    c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    c01 = 2.0 * (q1 * q2 + q0 * q3)
    c02 = 2.0 * (q1 * q3 - q0 * q2)
    c10 = 2.0 * (q1 * q2 - q0 * q3)
    c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    c12 = 2.0 * (q2 * q3 + q0 * q1)
    c20 = 2.0 * (q1 * q3 + q0 * q2)
    c21 = 2.0 * (q2 * q3 - q0 * q1)
    c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    dv[0] = c00 * a[0] + c10 * a[1] + c20 * a[2]
    dv[1] = c01 * a[0] + c11 * a[1] + c21 * a[2]
    dv[2] = c02 * a[0] + c12 * a[1] + c22 * a[2] + g
    p, qq, r = w[0], w[1], w[2]
    dq[0] = -0.5 * (p * q1 + qq * q2 + r * q3)
    dq[1] = 0.5 * (p * q0 + r * q2 - qq * q3)
    dq[2] = 0.5 * (qq * q0 - r * q1 + p * q3)
    dq[3] = 0.5 * (r * q0 + qq * q1 - p * q2)
    return -v[2]


@njit(cache=True)
def integrate(t: np.ndarray, acc: np.ndarray, omega: np.ndarray, v0: np.ndarray, quat0: np.ndarray,
              h0: float, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the strapdown equations over the samples of *t*.

    Parameters
    ----------
    t : float64[n] [s]
    acc, omega : float64[n, 3] specific force at the CG [m/s²] and body rates [rad/s]
    v0 : float64[3] NED ground velocity at t[0]; quat0 : float64[4]; h0 : float [m]; g [m/s²]

    Returns
    -------
    v (n, 3), quat (n, 4), h (n,)
    """
    n = t.size
    V = np.empty((n, 3))
    Q = np.empty((n, 4))
    H = np.empty(n)
    v = v0.copy()
    q = quat0 / np.sqrt(np.sum(quat0 * quat0))
    h = h0
    k1v = np.empty(3)
    k2v = np.empty(3)
    k3v = np.empty(3)
    k4v = np.empty(3)
    k1q = np.empty(4)
    k2q = np.empty(4)
    k3q = np.empty(4)
    k4q = np.empty(4)
    vt = np.empty(3)
    qt = np.empty(4)
    am = np.empty(3)
    wm = np.empty(3)
    V[0] = v
    Q[0] = q
    H[0] = h
    for k in range(n - 1):
        dt = t[k + 1] - t[k]
        for i in range(3):
            am[i] = 0.5 * (acc[k, i] + acc[k + 1, i])
            wm[i] = 0.5 * (omega[k, i] + omega[k + 1, i])
        k1h = _deriv(v, q, acc[k], omega[k], g, k1v, k1q)
        for i in range(3):
            vt[i] = v[i] + 0.5 * dt * k1v[i]
        for i in range(4):
            qt[i] = q[i] + 0.5 * dt * k1q[i]
        k2h = _deriv(vt, qt, am, wm, g, k2v, k2q)
        for i in range(3):
            vt[i] = v[i] + 0.5 * dt * k2v[i]
        for i in range(4):
            qt[i] = q[i] + 0.5 * dt * k2q[i]
        k3h = _deriv(vt, qt, am, wm, g, k3v, k3q)
        for i in range(3):
            vt[i] = v[i] + dt * k3v[i]
        for i in range(4):
            qt[i] = q[i] + dt * k3q[i]
        k4h = _deriv(vt, qt, acc[k + 1], omega[k + 1], g, k4v, k4q)
        for i in range(3):
            v[i] += dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i])
        nq = 0.0
        for i in range(4):
            q[i] += dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i])
            nq += q[i] * q[i]
        nq = np.sqrt(nq)
        for i in range(4):
            q[i] /= nq
        h += dt / 6.0 * (k1h + 2.0 * k2h + 2.0 * k3h + k4h)
        V[k + 1] = v
        Q[k + 1] = q
        H[k + 1] = h
    return V, Q, H


@njit(cache=True)
def outputs(t: np.ndarray, acc: np.ndarray, omega: np.ndarray, v0: np.ndarray, quat0: np.ndarray, h0: float, g: float,
            wind: np.ndarray, r_alpha: np.ndarray, r_beta: np.ndarray, r_pitot: np.ndarray,
            omega_arm: np.ndarray) -> np.ndarray:
    """Integrate and return the error-free sensor outputs, shape (n, 10).

    Columns: V at the pitot, α at the α vane, β at the β vane, φ, θ, ψ (continuous, not
    wrapped), v_N, v_E, v_D, h.  ``v_air = C_be (v − wind)`` with *wind* (n, 3) NED, one row
    per sample (the wind only enters the air data: the ground velocity integrates without
    it); a vane at ``r`` (offset from the CG, (n, 3)) sees ``v_air + ω × r``, ω from
    *omega_arm* (n, 3) (the smoothed rates; *omega* integrates the attitude).
    """
    V, Q, H = integrate(t, acc, omega, v0, quat0, h0, g)
    n = t.size
    Y = np.empty((n, 10))
    psi_prev = 0.0
    for k in range(n):
        q0, q1, q2, q3 = Q[k, 0], Q[k, 1], Q[k, 2], Q[k, 3]
        c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
        c01 = 2.0 * (q1 * q2 + q0 * q3)
        c02 = 2.0 * (q1 * q3 - q0 * q2)
        c10 = 2.0 * (q1 * q2 - q0 * q3)
        c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
        c12 = 2.0 * (q2 * q3 + q0 * q1)
        c20 = 2.0 * (q1 * q3 + q0 * q2)
        c21 = 2.0 * (q2 * q3 - q0 * q1)
        c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
        dn = V[k, 0] - wind[k, 0]
        de = V[k, 1] - wind[k, 1]
        dd = V[k, 2] - wind[k, 2]
        u = c00 * dn + c01 * de + c02 * dd
        v = c10 * dn + c11 * de + c12 * dd
        w = c20 * dn + c21 * de + c22 * dd
        p, qq, r = omega_arm[k, 0], omega_arm[k, 1], omega_arm[k, 2]
        # pitot
        x, y, z = r_pitot[k, 0], r_pitot[k, 1], r_pitot[k, 2]
        us = u + qq * z - r * y
        vs = v + r * x - p * z
        ws = w + p * y - qq * x
        Y[k, 0] = np.sqrt(us * us + vs * vs + ws * ws)
        x, y, z = r_alpha[k, 0], r_alpha[k, 1], r_alpha[k, 2]
        us = u + qq * z - r * y
        ws = w + p * y - qq * x
        Y[k, 1] = np.arctan2(ws, us)
        x, y, z = r_beta[k, 0], r_beta[k, 1], r_beta[k, 2]
        us = u + qq * z - r * y
        vs = v + r * x - p * z
        ws = w + p * y - qq * x
        vv = np.sqrt(us * us + vs * vs + ws * ws)
        Y[k, 2] = np.arcsin(min(1.0, max(-1.0, vs / vv)))
        Y[k, 3] = np.arctan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
        Y[k, 4] = np.arcsin(min(1.0, max(-1.0, 2.0 * (q0 * q2 - q3 * q1))))
        psi = np.arctan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
        if k > 0:
            psi += 2.0 * np.pi * np.round((psi_prev - psi) / (2.0 * np.pi))
        Y[k, 5] = psi
        psi_prev = psi
        Y[k, 6] = V[k, 0]
        Y[k, 7] = V[k, 1]
        Y[k, 8] = V[k, 2]
        Y[k, 9] = H[k]
    return Y


@njit(cache=True)
def spline_delay(t: np.ndarray, Y: np.ndarray, tau: float, derivative: bool) -> tuple[np.ndarray, np.ndarray]:
    """Columns of *Y* delayed by *tau*: the not-a-knot cubic spline through ``(t, Y[:, j])``
    evaluated at ``clip(t − tau, t[0], t[-1])`` (SciPy ``CubicSpline`` default; same formulas,
    tridiagonal solve without pivoting), and, when *derivative*, the spline's slope there (0
    where the time was clipped: the end value is held).

    Parameters: t float64[n] increasing (n ≥ 4), Y float64[n, m].  Returns (n, m), (n, m) (the
    second empty when not *derivative*).
    """
    n, m = Y.shape
    dx = np.empty(n - 1)
    for i in range(n - 1):
        dx[i] = t[i + 1] - t[i]
    # banded system (sub a, diag b, super c) for the knot slopes, not-a-knot ends
    a = np.zeros(n)
    b = np.empty(n)
    c = np.zeros(n)
    for i in range(1, n - 1):
        a[i] = dx[i]
        b[i] = 2.0 * (dx[i - 1] + dx[i])
        c[i] = dx[i - 1]
    d0 = t[2] - t[0]
    b[0] = dx[1]
    c[0] = d0
    d1 = t[n - 1] - t[n - 3]
    b[n - 1] = dx[n - 3]
    a[n - 1] = d1
    # forward elimination factors (shared by all columns)
    cp = np.empty(n)
    den = np.empty(n)
    den[0] = b[0]
    cp[0] = c[0] / den[0]
    for i in range(1, n):
        den[i] = b[i] - a[i] * cp[i - 1]
        cp[i] = c[i] / den[i] if i < n - 1 else 0.0
    # evaluation points: interval index and offset
    idx = np.empty(n, dtype=np.int64)
    off = np.empty(n)
    clipped = np.zeros(n, dtype=np.bool_)
    j = 0
    for k in range(n):
        ts = t[k] - tau
        if ts <= t[0]:
            if ts < t[0]:
                clipped[k] = True
            ts = t[0]
        elif ts >= t[n - 1]:
            if ts > t[n - 1]:
                clipped[k] = True
            ts = t[n - 1]
        # SciPy PPoly: interval i with t[i] <= ts < t[i+1], last interval closed
        if j > n - 2:
            j = n - 2
        while j > 0 and ts < t[j]:
            j -= 1
        while j < n - 2 and ts >= t[j + 1]:
            j += 1
        idx[k] = j
        off[k] = ts - t[j]
    out = np.empty((n, m))
    dout = np.empty((n if derivative else 0, m))
    slope = np.empty(n - 1)
    rhs = np.empty(n)
    s = np.empty(n)
    for col in range(m):
        for i in range(n - 1):
            slope[i] = (Y[i + 1, col] - Y[i, col]) / dx[i]
        for i in range(1, n - 1):
            rhs[i] = 3.0 * (dx[i] * slope[i - 1] + dx[i - 1] * slope[i])
        rhs[0] = ((dx[0] + 2.0 * d0) * dx[1] * slope[0] + dx[0] * dx[0] * slope[1]) / d0
        rhs[n - 1] = (dx[n - 2] * dx[n - 2] * slope[n - 3] + (2.0 * d1 + dx[n - 2]) * dx[n - 3] * slope[n - 2]) / d1
        s[0] = rhs[0] / den[0]
        for i in range(1, n):
            s[i] = (rhs[i] - a[i] * s[i - 1]) / den[i]
        for i in range(n - 2, -1, -1):
            s[i] -= cp[i] * s[i + 1]
        for k in range(n):
            i = idx[k]
            h = dx[i]
            c0 = (s[i] + s[i + 1] - 2.0 * slope[i]) / (h * h)
            c1 = (3.0 * slope[i] - 2.0 * s[i] - s[i + 1]) / h
            x = off[k]
            out[k, col] = ((c0 * x + c1) * x + s[i]) * x + Y[i, col]
            if derivative:
                dout[k, col] = 0.0 if clipped[k] else (3.0 * c0 * x + 2.0 * c1) * x + s[i]
    return out, dout


@njit(cache=True)
def support_gram(B: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``BᵀB`` for columns with known row supports: column ``j`` is zero outside rows
    ``lo[j]:hi[j]``.  Pairs whose supports do not overlap are zero without a product; each
    other pair costs only its overlap.  For the compatibility Jacobian, whose wind-deviation
    spline columns each cover a few seconds of a long record, this is several times cheaper than
    a dense product.

    Parameters: B float64[n, p] (C order), lo, hi int64[p].  Returns float64[p, p].
    """
    p = B.shape[1]
    G = np.zeros((p, p))
    for a in range(p):
        for b in range(a, p):
            s = max(lo[a], lo[b])
            e = min(hi[a], hi[b])
            acc = 0.0
            for k in range(s, e):
                acc += B[k, a] * B[k, b]
            G[a, b] = acc
            G[b, a] = acc
    return G


def warm_up(n: int = 16) -> None:
    """Compile (or load from numba's cache) every kernel of this module with the argument
    types the calibration uses, on a few dummy samples.  ``aerofit demo``/``run`` does this in
    a second process while the first generates or imports the campaign, so the calibration
    stage finds its kernels compiled (about 20 s on this machine for a fresh install)."""
    t = np.arange(n) * 0.02
    z3 = np.zeros((n, 3))
    acc = z3.copy()
    acc[:, 2] = -9.80665
    Y = outputs(t, acc, z3.copy(), np.array([100.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]), 0.0, 9.80665,
                z3.copy(), z3.copy(), z3.copy(), z3.copy(), z3.copy())
    spline_delay(t, np.ascontiguousarray(Y), 0.01, True)
    lo = np.zeros(Y.shape[1], dtype=np.int64)
    support_gram(np.ascontiguousarray(Y), lo, np.full(Y.shape[1], n, dtype=np.int64))
