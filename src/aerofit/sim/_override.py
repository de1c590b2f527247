"""State override for the simulator's RK4 loop: some states taken from given histories.

A longitudinal-only output-error fit replaces the lateral states (β, p, r, φ) by their measured
values (or holds them at their initial values), a lateral-directional-only fit the longitudinal
ones (V, α, q, θ) -- Klein & Morelli §6.3 ("measured states as inputs"), SIDPAC's ``ims``.
:func:`aerofit.sim._integrate.run_core` applies :func:`apply_override` at every RK4 stage and
at every step start when any entry of its mask is set, so the integrated states only see the
given values of the overridden ones.

Override quantities (columns of ``OV``, in this order): V, α, β (air-relative at the CG, wind and
gust of the inputs accounted for), φ, θ, ψ (3-2-1 Euler angles), p, q, r, h (altitude, the
state's -z_down).  They are interpolated linearly between samples like the inputs (ψ must be
unwrapped by the caller).  Holding h keeps the atmosphere (density, speed of sound) of the
initial altitude through the maneuver.
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit

from ._layout import I_GUST, I_WIND

OVERRIDE_NAMES = ("V", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "h")
N_OV = len(OVERRIDE_NAMES)

_JIT: dict[str, Any] = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def interp_override(OV, k, f, n, out):  # type: ignore[no-untyped-def]
    """Override quantities at fraction *f* of data interval *k* (k = n-1 holds the last sample)."""
    k0 = k if k < n - 1 else n - 2
    ff = f if k < n - 1 else 1.0
    for j in range(OV.shape[1]):
        a = OV[k0, j]
        out[j] = a + ff * (OV[k0 + 1, j] - a)


@njit(**_JIT)
def quat_euler(q0, q1, q2, q3):  # type: ignore[no-untyped-def]
    """3-2-1 Euler angles (φ, θ, ψ) of the unit quaternion (q0, q1, q2, q3), earth to body."""
    phi = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    theta = math.asin(min(max(2.0 * (q0 * q2 - q3 * q1), -1.0), 1.0))
    psi = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return phi, theta, psi


@njit(**_JIT)
def air_velocity(q0, q1, q2, q3, vx, vy, vz, u):  # type: ignore[no-untyped-def]
    """Body-axis velocity of the air mass (wind of *u* in NED, rotated by the quaternion, which
    need not be a unit one, plus the body-axis gust of *u*) and the aircraft's velocity
    (vx, vy, vz) relative to it: (wbx, wby, wbz, ua, va, wa)."""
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
    return wbx, wby, wbz, vx - wbx, vy - wby, vz - wbz


@njit(**_JIT)
def apply_override(x, u, ov, mask):  # type: ignore[no-untyped-def]
    """Write the masked override quantities *ov* (N_OV) into state *x* in place."""
    att = mask[3] or mask[4] or mask[5]
    vel = mask[0] or mask[1] or mask[2]
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    if att:
        nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0, q1, q2, q3 = q0 / nq, q1 / nq, q2 / nq, q3 / nq
        phi, theta, psi = quat_euler(q0, q1, q2, q3)
        if mask[3]:
            phi = ov[3]
        if mask[4]:
            theta = ov[4]
        if mask[5]:
            psi = ov[5]
        c1, s1 = math.cos(psi / 2), math.sin(psi / 2)
        c2, s2 = math.cos(theta / 2), math.sin(theta / 2)
        c3, s3 = math.cos(phi / 2), math.sin(phi / 2)
        n0 = c1 * c2 * c3 + s1 * s2 * s3
        n1 = c1 * c2 * s3 - s1 * s2 * c3
        n2 = c1 * s2 * c3 + s1 * c2 * s3
        n3 = s1 * c2 * c3 - c1 * s2 * s3
        # q and -q are the same attitude, but the rebuilt one flips sign where ψ passes ±180°
        # (ψ/2 jumps by π): keep the integrated quaternion's sign, or an RK4 step that mixes
        # stages of both signs makes the attitude jump
        if n0 * q0 + n1 * q1 + n2 * q2 + n3 * q3 < 0.0:
            n0, n1, n2, n3 = -n0, -n1, -n2, -n3
        q0, q1, q2, q3 = n0, n1, n2, n3
        x[6], x[7], x[8], x[9] = q0, q1, q2, q3
    if vel:
        wbx, wby, wbz, ua, va, wa = air_velocity(q0, q1, q2, q3, x[3], x[4], x[5], u)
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
    if mask[9]:
        x[2] = -ov[9]
