"""Rigid-body equations of motion over a flat, non-rotating earth (compiled).

State (13, :data:`~aerofit.sim._layout.STATE_NAMES`): NED position [m], inertial velocity in
body axes [m/s], attitude quaternion earth→body (scalar first, as :mod:`aerofit.frames`), body
rates [rad/s].  The derivative runs the models in JSBSim's order (``FGFDMExec``'s model list): inputs →
atmosphere → air data → aerodynamics → propulsion → mass → equations of motion.

Equations (body axes about the CG; Stevens & Lewis, *Aircraft Control and Simulation*, §1.7):

* m (v̇ + ω × v) = F_aero + F_prop + m g C e_z
* I ω̇ + ω × (I ω + h e_x) = M_aero,cg + M_prop,cg, with I = [[Ixx, 0, -Ixz], [0, Iyy, 0],
  [-Ixz, 0, Izz]] (Ixz = ∫ x z dm) and h the engine spool angular momentum,
  signed along +x_body, so ω × (h e_x) = h (0, r, -q) whatever the spin direction (published
  F-16 models carry this term with either sign, depending on how they sign h).
* q̇ = ½ Ω(ω) q + λ (1 - |q|²) q -- the second term (λ = ``quat_gain``, 1/s) pulls the
  quaternion back to unit norm; it is part of the model, so an independent integrator of the
  same right-hand side sees it too.
* ṗ_NED = Cᵀ v.

Air-relative velocity v_a = v - C W_NED - g_body (wind W, turbulence g); α = atan2(w_a, u_a),
β = asin(v_a/V).  Aerodynamic moments come about the reference point and move to the CG by
M_cg = M_ref + (r_ref - r_cg) × F.

α̇ and β̇: the aerodynamic model may use ``adothat`` = α̇ c̄/2V and ``bdothat`` = β̇ b/2V, which
depend on the very accelerations being computed.  The derivative evaluates the model once with
α̇ = β̇ = 0, gets v̇ and from it (v̇_a) α̇ and β̇, then evaluates the model again with them: one
fixed-point iteration.  The force error left is second order in the α̇ force derivatives
(CZ_adot (c̄/2V)(q̄S/mV) ≈ 1e-3 for usual aircraft, squared), and zero when α̇ only enters the
moments (the usual Cm_adot), because v̇ does not depend on the moments.  Models that use
neither variable skip the second evaluation (``alpha_dot_pass``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from ..atmosphere import _H_BASE, _LAPSE, _P_BASE, _T_BASE, G0, GAMMA, R_AIR
from ._aero import plan_eval, plan_eval_rates
from ._layout import (
    A_ADOT,
    A_ALPHA,
    A_BDOT,
    A_BETA,
    A_COEF,
    A_FT,
    A_MACH,
    A_MASS,
    A_PS,
    A_QBAR,
    A_RHO,
    A_SF,
    A_TS,
    A_UA,
    A_V,
    AC_ADOT,
    AC_B,
    AC_CBAR,
    AC_ENG0,
    AC_ENG_STRIDE,
    AC_ENGINE,
    AC_G,
    AC_MEAS,
    AC_NENG,
    AC_QGAIN,
    AC_REF,
    AC_S,
    I_CTRL,
    I_DTEMP,
    I_FT,
    I_GUST,
    I_MASS,
    I_MEAS,
    I_N1,
    I_WIND,
    N_AUX,
    N_CTRL,
    N_IN,
    N_MEAS,
    N_STATE,
    N_VAR,
    V_ADOT,
    V_ALPHA,
    V_BDOT,
    V_BETA,
    V_CTRL,
    V_H,
    V_MACH,
    V_P,
    V_PHAT,
    V_PSHAT,
    V_Q,
    V_QBAR,
    V_QHAT,
    V_R,
    V_RHAT,
    V_RSHAT,
    V_V,
)
from ._nrt import _ix

_HB = np.ascontiguousarray(_H_BASE, dtype=np.float64)
_LB = np.ascontiguousarray(_LAPSE, dtype=np.float64)
_TB = np.ascontiguousarray(_T_BASE, dtype=np.float64)
_PB = np.ascontiguousarray(_P_BASE, dtype=np.float64)

_JIT: dict[str, Any] = dict(cache=True, error_model="numpy", nogil=True)
# Inlined into the kernels: a call between compiled functions increments and decrements the
# reference count of every array argument (atomic operations, and a shared cache line between
# threads in a parallel batch), which cost more than the arithmetic here.
_INL: dict[str, Any] = dict(inline="always", **_JIT)


@njit(**_INL)
def isa_point(h, delta_T):  # type: ignore[no-untyped-def]
    """ISA 1976 at geopotential altitude *h* [m] (same layers as :func:`aerofit.atmosphere.isa`).

    Returns (temperature [K], pressure [Pa], density [kg/m³], speed of sound [m/s]).
    """
    hc = min(max(h, -5000.0), 86000.0)
    i = 0
    while i < _HB.shape[0] - 2 and hc >= _HB[i + 1]:
        i += 1
    lapse = _LB[i]
    tb = _TB[i]
    dh = hc - _HB[i]
    t = tb + lapse * dh
    if lapse == 0.0:
        p = _PB[i] * math.exp(-G0 * dh / (R_AIR * tb))
    else:
        p = _PB[i] * (t / tb) ** (-G0 / (R_AIR * lapse))
    ta = t + delta_T
    return ta, p, p / (R_AIR * ta), math.sqrt(GAMMA * R_AIR * ta)


@njit(**_INL)
def _axis(grid, x):  # type: ignore[no-untyped-def]
    """Lower index and fraction of *x* on *grid*, clamped to the grid (linear interpolation)."""
    n = grid.shape[0]
    if n == 1 or x <= grid[0]:
        return 0, 0.0
    if x >= grid[_ix(n - 1)]:
        return n - 2, 1.0
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if grid[_ix(mid)] <= x:
            lo = mid
        else:
            hi = mid
    return lo, (x - grid[_ix(lo)]) / (grid[_ix(lo + 1)] - grid[_ix(lo)])


@njit(**_INL)
def thrust_lookup(n1, mach, h, g_n1, g_mach, g_alt, table):  # type: ignore[no-untyped-def]
    """Trilinear interpolation of the thrust table, inputs clamped (as :class:`ThrustTable`)."""
    j, fj = _axis(g_mach, mach)
    k, fk = _axis(g_alt, h)
    return thrust_at(n1, j, fj, k, fk, g_n1, g_mach, g_alt, table)


@njit(**_INL)
def thrust_at(n1, j, fj, k, fk, g_n1, g_mach, g_alt, table):  # type: ignore[no-untyped-def]
    """:func:`thrust_lookup` with the Mach and altitude cells (:func:`_axis`) given: the engines
    of one evaluation share them."""
    i, fi = _axis(g_n1, n1)
    i1 = _ix(min(i + 1, g_n1.shape[0] - 1))
    j1 = _ix(min(j + 1, g_mach.shape[0] - 1))
    k1 = _ix(min(k + 1, g_alt.shape[0] - 1))
    i, j, k = _ix(i), _ix(j), _ix(k)
    c00 = table[i, j, k] * (1 - fk) + table[i, j, k1] * fk
    c01 = table[i, j1, k] * (1 - fk) + table[i, j1, k1] * fk
    c10 = table[i1, j, k] * (1 - fk) + table[i1, j, k1] * fk
    c11 = table[i1, j1, k] * (1 - fk) + table[i1, j1, k1] * fk
    c0 = c00 * (1 - fj) + c01 * fj
    c1 = c10 * (1 - fj) + c11 * fj
    return c0 * (1 - fi) + c1 * fi


@njit(**_INL)
def derivative(x, u, ud, plan, active, ca, ac, g_n1, g_mach, g_alt, table, xdot, aux, var, coef):  # type: ignore[no-untyped-def]
    """State derivative *xdot* (13) at state *x* with inputs *u* (N_IN) and their rates *ud*.

    *plan* is the aero model's evaluation plan, :func:`aerofit.sim._aero.make_plan` of its
    parameters and mask, and *ca* its :class:`~aerofit.sim._aero.TermAero`.

    *aux* (N_AUX) receives air data, coefficients, forces and specific force for the sensor
    model; *var* (N_VAR) and *coef* (6) are scratch buffers.
    """
    # ---- kinematics --------------------------------------------------------------------
    ub, vb, wb = x[3], x[4], x[5]
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    p, q, r = x[10], x[11], x[12]
    c11 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    c12 = 2.0 * (q1 * q2 + q0 * q3)
    c13 = 2.0 * (q1 * q3 - q0 * q2)
    c21 = 2.0 * (q1 * q2 - q0 * q3)
    c22 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    c23 = 2.0 * (q2 * q3 + q0 * q1)
    c31 = 2.0 * (q1 * q3 + q0 * q2)
    c32 = 2.0 * (q2 * q3 - q0 * q1)
    c33 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    h = -x[2]

    # ---- atmosphere --------------------------------------------------------------------
    t_s, p_s, rho, a_s = isa_point(h, u[I_DTEMP])

    # ---- air data ----------------------------------------------------------------------
    wn, we, wd = u[I_WIND], u[I_WIND + 1], u[I_WIND + 2]
    wbx = c11 * wn + c12 * we + c13 * wd
    wby = c21 * wn + c22 * we + c23 * wd
    wbz = c31 * wn + c32 * we + c33 * wd
    ua = ub - wbx - u[I_GUST]
    va = vb - wby - u[I_GUST + 1]
    wa = wb - wbz - u[I_GUST + 2]
    uw2 = ua * ua + wa * wa
    V = math.sqrt(uw2 + va * va)
    alpha = math.atan2(wa, ua)
    beta = math.asin(min(max(va / V, -1.0), 1.0))
    mach = V / a_s
    qbar = 0.5 * rho * V * V
    S, b, cbar = ac[AC_S], ac[AC_B], ac[AC_CBAR]
    qS = qbar * S
    ruw = math.sqrt(uw2)
    inv_ruw = 1.0 / ruw
    ca_, sa_ = ua * inv_ruw, wa * inv_ruw  # cos α, sin α

    # ---- mass --------------------------------------------------------------------------
    m = u[I_MASS]
    inv_m = 1.0 / m
    cgx, cgy, cgz = u[I_MASS + 1], u[I_MASS + 2], u[I_MASS + 3]
    ixx, iyy, izz, ixz = u[I_MASS + 4], u[I_MASS + 5], u[I_MASS + 6], u[I_MASS + 7]

    # ---- propulsion (recorded/applied forces plus the engine model) ---------------------
    fpx, fpy, fpz = u[I_FT], u[I_FT + 1], u[I_FT + 2]
    mpx, mpy, mpz = u[I_FT + 3], u[I_FT + 4], u[I_FT + 5]
    heng = 0.0
    neng = int(ac[AC_NENG])
    use_table = ac[AC_ENGINE] > 0.5
    jm, fm, kh, fh = 0, 0.0, 0, 0.0
    if use_table and neng > 0:
        jm, fm = _axis(g_mach, mach)
        kh, fh = _axis(g_alt, h)
    n1_last = math.nan
    thr = 0.0
    for e in range(neng):
        o = _ix(AC_ENG0 + e * AC_ENG_STRIDE)
        n1 = u[_ix(I_N1 + e)]
        heng += ac[o + _ix(4)] * n1 * 0.01
        if use_table:
            if n1 != n1_last:  # engines at the same N1 give the same thrust
                thr = thrust_at(n1, jm, fm, kh, fh, g_n1, g_mach, g_alt, table)
                n1_last = n1
            fx = thr * ac[o + _ix(5)]
            fz = -thr * ac[o + _ix(6)]
            rx, ry, rz = ac[o] - cgx, ac[o + _ix(1)] - cgy, ac[o + _ix(2)] - cgz
            fpx += fx
            fpz += fz
            mpx += ry * fz
            mpy += rz * fx - rx * fz
            mpz += -ry * fx

    # ---- aerodynamics ------------------------------------------------------------------
    b2v = b / (2.0 * V)  # the normalisations p b / 2V, q c̄ / 2V
    c2v = cbar / (2.0 * V)
    var[V_ALPHA] = alpha
    var[V_BETA] = beta
    var[V_MACH] = mach
    var[V_PHAT] = p * b2v
    var[V_QHAT] = q * c2v
    var[V_RHAT] = r * b2v
    var[V_PSHAT] = (p * ca_ + r * sa_) * b2v
    var[V_RSHAT] = (r * ca_ - p * sa_) * b2v
    var[V_ADOT] = 0.0
    var[V_BDOT] = 0.0
    for i in range(N_CTRL):
        var[V_CTRL + i] = u[I_CTRL + i]
    var[V_V] = V
    var[V_QBAR] = qbar
    var[V_H] = h
    var[V_P] = p
    var[V_Q] = q
    var[V_R] = r
    # aero variables taken from the record (measured regressors, e.g. a measured q̂ or β): the
    # states stay integrated, only the model sees the recorded values
    for k in range(N_MEAS):
        vi = ac[AC_MEAS + k]
        if vi >= 0.0:
            var[_ix(int(vi))] = u[_ix(I_MEAS + k)]
    g = ac[AC_G]
    gx = c13 * g
    gy = c23 * g
    gz = c33 * g
    # rate of the wind as seen in body axes: d/dt (C W) = -ω × (C W) + C Ẇ; plus gust rate
    wdn, wde, wdd = ud[I_WIND], ud[I_WIND + 1], ud[I_WIND + 2]
    dwbx = -(q * wbz - r * wby) + c11 * wdn + c12 * wde + c13 * wdd + ud[I_GUST]
    dwby = -(r * wbx - p * wbz) + c21 * wdn + c22 * wde + c23 * wdd + ud[I_GUST + 1]
    dwbz = -(p * wby - q * wbx) + c31 * wdn + c32 * wde + c33 * wdd + ud[I_GUST + 2]

    npass = 2 if ac[AC_ADOT] > 0.5 else 1
    inv_uw2 = 1.0 / uw2
    inv_vvr = 1.0 / (V * V * ruw)
    udot = 0.0
    vdot = 0.0
    wdot = 0.0
    adot = 0.0
    bdot = 0.0
    for it in range(npass):
        if it == 0:
            plan_eval(var, plan, active, ca, coef, ca_, sa_)
        else:
            plan_eval_rates(var, plan, active, ca, coef, ca_, sa_)
        udot = (qS * coef[0] + fpx) * inv_m + gx - (q * wb - r * vb)
        vdot = (qS * coef[1] + fpy) * inv_m + gy - (r * ub - p * wb)
        wdot = (qS * coef[2] + fpz) * inv_m + gz - (p * vb - q * ub)
        uad = udot - dwbx
        vad = vdot - dwby
        wad = wdot - dwbz
        adot = (ua * wad - wa * uad) * inv_uw2
        bdot = (vad * uw2 - va * (ua * uad + wa * wad)) * inv_vvr
        if it + 1 < npass:
            var[V_ADOT] = adot * c2v
            var[V_BDOT] = bdot * b2v

    fax, fay, faz = qS * coef[0], qS * coef[1], qS * coef[2]
    dx, dy, dz = ac[AC_REF] - cgx, ac[AC_REF + 1] - cgy, ac[AC_REF + 2] - cgz
    mx = qS * b * coef[3] + (dy * faz - dz * fay) + mpx
    my = qS * cbar * coef[4] + (dz * fax - dx * faz) + mpy
    mz = qS * b * coef[5] + (dx * fay - dy * fax) + mpz

    # ---- rotational dynamics -------------------------------------------------------------
    hx = ixx * p - ixz * r + heng
    hy = iyy * q
    hz = izz * r - ixz * p
    rx_ = mx - (q * hz - r * hy)
    ry_ = my - (r * hx - p * hz)
    rz_ = mz - (p * hy - q * hx)
    inv_gam = 1.0 / (ixx * izz - ixz * ixz)
    pdot = (izz * rx_ + ixz * rz_) * inv_gam
    qdot = ry_ / iyy
    rdot = (ixz * rx_ + ixx * rz_) * inv_gam

    # ---- kinematics derivatives ----------------------------------------------------------
    xdot[0] = c11 * ub + c21 * vb + c31 * wb
    xdot[1] = c12 * ub + c22 * vb + c32 * wb
    xdot[2] = c13 * ub + c23 * vb + c33 * wb
    xdot[3] = udot
    xdot[4] = vdot
    xdot[5] = wdot
    lam = ac[AC_QGAIN] * (1.0 - (q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3))
    xdot[6] = 0.5 * (-p * q1 - q * q2 - r * q3) + lam * q0
    xdot[7] = 0.5 * (p * q0 + r * q2 - q * q3) + lam * q1
    xdot[8] = 0.5 * (q * q0 - r * q1 + p * q3) + lam * q2
    xdot[9] = 0.5 * (r * q0 + q * q1 - p * q2) + lam * q3
    xdot[10] = pdot
    xdot[11] = qdot
    xdot[12] = rdot

    # ---- auxiliary outputs -----------------------------------------------------------------
    aux[A_V] = V
    aux[A_ALPHA] = alpha
    aux[A_BETA] = beta
    aux[A_MACH] = mach
    aux[A_QBAR] = qbar
    aux[A_PS] = p_s
    aux[A_TS] = t_s
    aux[A_RHO] = rho
    aux[A_ADOT] = adot
    aux[A_BDOT] = bdot
    for i in range(6):
        aux[A_COEF + i] = coef[i]
    aux[A_FT] = fpx
    aux[A_FT + 1] = fpy
    aux[A_FT + 2] = fpz
    aux[A_FT + 3] = mpx
    aux[A_FT + 4] = mpy
    aux[A_FT + 5] = mpz
    aux[A_SF] = (fax + fpx) * inv_m
    aux[A_SF + 1] = (fay + fpy) * inv_m
    aux[A_SF + 2] = (faz + fpz) * inv_m
    aux[A_UA] = ua
    aux[A_UA + 1] = va
    aux[A_UA + 2] = wa
    aux[A_MASS] = m


def empty_buffers() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scratch arrays (xdot, aux, var, coef) for one call of :func:`derivative`."""
    return np.zeros(N_STATE), np.zeros(N_AUX), np.zeros(N_VAR), np.zeros(6)


__all__ = ["derivative", "isa_point", "thrust_lookup", "empty_buffers", "N_IN"]


def initial_state(
    V: float, alpha: float = 0.0, beta: float = 0.0, phi: float = 0.0, theta: float = 0.0, psi: float = 0.0,
    p: float = 0.0, q: float = 0.0, r: float = 0.0, h: float = 0.0, x_north: float = 0.0, y_east: float = 0.0,
    wind_ned: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    gust_body: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """State vector (13,) from air-relative V [m/s], α, β, Euler angles [rad], rates, altitude.

    The inertial body velocity is the air-relative one plus the wind (rotated into body axes)
    and the gust.
    """
    from ..frames import body_velocity, euler_to_dcm, euler_to_quat

    C = euler_to_dcm(np.asarray(phi, float), np.asarray(theta, float), np.asarray(psi, float))
    v_air = body_velocity(np.asarray(V, float), np.asarray(alpha, float), np.asarray(beta, float))
    v = v_air + C @ np.asarray(wind_ned, float) + np.asarray(gust_body, float)
    x = np.empty(N_STATE)
    x[0], x[1], x[2] = x_north, y_east, -h
    x[3:6] = v
    x[6:10] = euler_to_quat(np.asarray(phi, float), np.asarray(theta, float), np.asarray(psi, float))
    x[10:13] = p, q, r
    return x
