"""Data compatibility (flight-path reconstruction) by filter error: EKF + RTS smoother on the gust.

The output-error calibration (:mod:`.compatibility`) explains the air data by the integrated
kinematics and a wind that is constant over the block (optionally plus B-splines).  In
turbulence the vanes and the pitot see the gust, which the aircraft partly follows, so a gust
left to the residuals correlates with the kinematic flow angles and biases the vane scale
factors and time skews.  Here the gust is a *state* of the model, driven by process noise, and
the sensor errors are estimated by maximum likelihood on the innovations of an extended Kalman
filter (Jategaonkar, *Flight Vehicle System Identification*, 2nd ed., ch. 5 and 7 for the filter
error method, ch. 10 for flight-path reconstruction; Mulder et al., *Prog. Aerosp. Sci.* 35, 1999).

Model
    Kinematics as in :mod:`._kinematics`, driven by the measured, bias-corrected accelerometers
    and gyros: ground velocity ``v`` (NED), attitude quaternion, altitude.  The wind is
    ``W(t) = W̄ + g(t)``: ``W̄ = (w_n, w_e, w_d)`` the block's mean wind (a parameter, as in
    output error) and ``g`` the gust, one first-order Gauss–Markov process per NED component
    (option ``gust_components``),

        g_{k+1} = φ g_k + w_k,   φ = exp(−Δt/T),   var(w_k) = σ²(1 − φ²),

    stationary with standard deviation ``σ`` (the gust intensity, per component) and correlation
    time ``T`` (option ``gust_time_constant``, or ``gust_scale_length`` over each maneuver's mean
    airspeed: Dryden's ``L/V`` for frozen turbulence).  The initial gust of
    each maneuver is drawn from the stationary distribution (``P₀ = σ²``).  The sensor-error
    model and the outputs are those of output error (``V alpha_vane beta_vane phi theta psi vn
    ve vd h``), measured ``z = y + v`` with white noise of covariance ``R`` (diagonal).

Only the gust carries process noise: the measured inputs drive the kinematic states, whose
uncertainty is that of the initial states, which are parameters (one set per maneuver).  The
kinematic states' filter covariance is therefore zero and stays zero, the Kalman gain acts on
the gust alone, and the filter is an EKF on the three gust states whose measurement equation
is the air data at the integrated kinematic state: the attitudes, ground velocities and
altitude do not see the gust, and their innovations are the output-error residuals.  With
``σ = 0`` the gain vanishes and the method *is* output error (same cost, same estimates).

Time skews
    An output with skew ``τ`` reads at ``t`` the value at ``t − τ`` (output error's
    convention).  The output model is evaluated on the delayed state: the kinematic states
    (ground velocity, attitude, rates) at ``t − τ`` by the not-a-knot cubic spline through the
    integrated history (:func:`._kinematics.spline_delay`, the quaternion renormalised), the gust
    at the filter's current estimate.  The kinematic history is deterministic given the
    parameters, so its delayed value is exact (to interpolation) and differentiable in ``τ``;
    the gust's own change over ``τ`` (a few samples, against a correlation time of seconds;
    variance ``≈ 2σ²τ/T``) is left to the measurement noise.  An augmented Padé or
    sample-delay state chain would model it, at the cost of 3 states per sample of delay and a
    skew that moves only in whole samples.

Estimation (the filter error method)
    Parameters ``θ`` (sensor errors, time skews, block wind ``W̄``, initial states per
    maneuver) minimise the negative log-likelihood of the innovations ``ε_k = z_k − ŷ_k|k−1``,

        J(θ) = ½ Σ_k (ε_kᵀ S_k⁻¹ ε_k + ln det S_k),   S_k = H_k P_k|k−1 H_kᵀ + R,

    by Levenberg–Marquardt-damped Gauss–Newton (Fisher scoring): steps ``(M + λ diag M) δ = −∇J``
    with the Fisher information of Gaussian innovations,
    ``M = Σ (∂ε/∂θ)ᵀ S⁻¹ (∂ε/∂θ) + ½ Σ tr(S⁻¹ ∂ᵢS S⁻¹ ∂ⱼS)`` (the second term: the scale factors
    and attitudes move the gust's share of the innovation covariance).  The sensitivities ``∂ε/∂θ`` are forward
    differences through the whole filter (gains and innovation covariances recomputed for each
    perturbed parameter vector), all perturbations of a maneuver in one batched pass of the
    compiled filter; the gradient is ``Σ (∂ε/∂θ)ᵀ S⁻¹ ε`` plus the part through ``S``,
    ``½ Σ ∂(ln det S + εᵀS⁻¹ε)|_ε``, differenced with the innovations held (a forward difference of
    the whole cost puts its truncation error into the gradient, where near the optimum it is
    not small against the gradient itself).  ``R`` and the gust
    intensities ``σ`` are held during a Gauss–Newton run and re-estimated between runs
    (relaxation): ``R`` by the EM step on the RTS-smoothed gust,

        R_jj = mean_k [(z_k − y(x_k, W̄ + ĝ_k|N))_j² + (H_k P_k|N H_kᵀ)_jj]

    (Shumway & Stoffer 1982), ``σ`` by Newton steps on ``ln σ`` per component for the
    likelihood itself, its slope and curvature by central differences through the filter (the
    EM step for ``σ`` creeps: where the records are a few correlation times long the smoothed
    gust hardly informs the increments' variance).  The book's constraint on the gain,
    ``diag(K C) ≤ 1``, keeps the measurement-noise covariance implied by an
    estimated *innovation* covariance positive; here the measurement-noise covariance ``R``
    itself is estimated (floored at :data:`.compatibility._SIGMA_MIN`), so the implied one is
    positive by construction and ``K C = P Hᵀ S⁻¹ H`` has eigenvalues in [0, 1).  The largest
    diagonal element over the record is reported (``Calibration.filter["kc_max"]``).

    Standard errors are the Cramér–Rao bound of that information matrix (the innovations of a correct model are white, so no
    coloured-residual correction is applied; ``Calibration.std_white``), plus, with the option
    ``input_noise``, the contribution of the accelerometer and gyro noise, which the filter
    treats as exact inputs (the gyro noise integrates into an attitude random walk that no
    gust state absorbs): Monte-Carlo draws through the linearised estimator, as output error
    does.

Results
    The same :class:`.compatibility.Calibration` as output error, with ``method =
    "filter-error"`` and ``filter``: the gust model (``T``, estimated ``σ`` per component), ``R``
    diagonal (as std), the largest ``diag(KC)``, and per maneuver and output the innovation
    statistics (rms of the normalised innovations ``ε/√S``, their lag-one autocorrelation).  The
    RTS-smoothed gust of each maneuver is its :attr:`Calibration.wind_profiles` entry, a
    degree-1 spline with a knot at every sample (coefficients: the smoothed gust about the
    block wind; ``std``: its smoothed standard deviation), so that
    :meth:`Calibration.wind_history` and :func:`.compatibility.apply_calibration` give the
    corrected records the gust wind sample by sample.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numba import njit
from threadpoolctl import threadpool_limits

from ..aircraft import Aircraft
from ..errors import DataError
from ..frames import euler_to_quat, wrap_angle
from ..records import Maneuver, TimeHistory
from . import _kinematics as _kin
from . import compatibility as _oe

log = logging.getLogger(__name__)

#: The air-data outputs, which see the gust (filter channels 0, 1, 2).
AIR = ("V", "alpha_vane", "beta_vane")
_AIR_ERRORS = (("k_V", "b_V"), ("k_alpha", "b_alpha"), ("k_beta", "b_beta"))
_WIND = ("w_n", "w_e", "w_d")
_MAX_LM = 60  # Gauss–Newton iterations per run (the relaxation runs several)


# ------------------------------------------------------------------------------------------
# compiled kernels
@njit(cache=True)
def _air(x: np.ndarray, r: np.ndarray, W: np.ndarray, ch: int, dW: np.ndarray) -> float:
    """Air-data output *ch* (0 V, 1 α vane, 2 β vane) at kinematic state *x* (``v`` NED,
    quaternion, body rates) for wind *W*, sensor at offset *r*; ``dW`` receives ``∂y/∂W``."""
    q0, q1, q2, q3 = x[3], x[4], x[5], x[6]
    nq = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q0, q1, q2, q3 = q0 / nq, q1 / nq, q2 / nq, q3 / nq
    C = np.empty((3, 3))
    C[0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    C[0, 1] = 2.0 * (q1 * q2 + q0 * q3)
    C[0, 2] = 2.0 * (q1 * q3 - q0 * q2)
    C[1, 0] = 2.0 * (q1 * q2 - q0 * q3)
    C[1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    C[1, 2] = 2.0 * (q2 * q3 + q0 * q1)
    C[2, 0] = 2.0 * (q1 * q3 + q0 * q2)
    C[2, 1] = 2.0 * (q2 * q3 - q0 * q1)
    C[2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    dn, de, dd = x[0] - W[0], x[1] - W[1], x[2] - W[2]
    p, qq, rr = x[7], x[8], x[9]
    us = C[0, 0] * dn + C[0, 1] * de + C[0, 2] * dd + qq * r[2] - rr * r[1]
    vs = C[1, 0] * dn + C[1, 1] * de + C[1, 2] * dd + rr * r[0] - p * r[2]
    ws = C[2, 0] * dn + C[2, 1] * de + C[2, 2] * dd + p * r[1] - qq * r[0]
    g = np.zeros(3)  # d y / d v_sensor
    if ch == 0:
        y = np.sqrt(us * us + vs * vs + ws * ws)
        g[0], g[1], g[2] = us / y, vs / y, ws / y
    elif ch == 1:
        y = np.arctan2(ws, us)
        d = us * us + ws * ws
        g[0], g[2] = -ws / d, us / d
    else:
        V2 = us * us + vs * vs + ws * ws
        V = np.sqrt(V2)
        s = min(1.0, max(-1.0, vs / V))
        y = np.arcsin(s)
        cb = max(np.sqrt(1.0 - s * s), 1e-12)
        g[0], g[1], g[2] = -vs * us / (V2 * V * cb), (V2 - vs * vs) / (V2 * V * cb), -vs * ws / (V2 * V * cb)
    for j in range(3):  # v_sensor = C (v - W) + ...: d/dW = -C
        dW[j] = -(g[0] * C[0, j] + g[1] * C[1, j] + g[2] * C[2, j])
    return y


@njit(cache=True)
def _inv3(S: np.ndarray, out: np.ndarray) -> float:
    """Inverse of the 3×3 matrix *S* into *out* (cofactors); returns det S."""
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) / det
    out[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
    out[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / det
    out[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) / det
    out[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
    out[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
    return det


@njit(cache=True)
def _ekf(t: np.ndarray, X: np.ndarray, roff: np.ndarray, Z: np.ndarray, Rv: np.ndarray, scale: np.ndarray,
         bias: np.ndarray, Wm: np.ndarray, T: float, sig2: np.ndarray):  # type: ignore[no-untyped-def]
    """Extended Kalman filter on the gust: X (3, n, 10) the kinematic state seen by each air-data
    channel (delayed by its skew), roff (3, n, 3) sensor offsets, Z (n, 3) measured air data
    (NaN: missing or not fitted), Rv (3,) noise variances, scale/bias (3,), Wm (3,) block wind,
    T correlation time, sig2 (3,) gust variances.  Returns innovations E (n, 3) (0 where
    missing), S⁻¹ (n, 3, 3), ln det S (n,), gains K (n, 3, 3), H (n, 3, 3), predicted and
    filtered gust and covariances, and the largest diagonal element of K H.

    A channel missing at a sample has a zero row of H and unit S row/column there (it adds
    nothing).  Covariance update in Joseph form, ``P⁺ = (I − KH)P(I − KH)ᵀ + KRKᵀ``."""
    n = t.size
    E = np.zeros((n, 3))
    Si = np.zeros((n, 3, 3))
    ld = np.zeros(n)
    K = np.zeros((n, 3, 3))
    Hs = np.zeros((n, 3, 3))
    gm = np.zeros((n, 3))
    gp = np.zeros((n, 3))
    Pm = np.zeros((n, 3, 3))
    Pp = np.zeros((n, 3, 3))
    g = np.zeros(3)
    P = np.zeros((3, 3))
    for j in range(3):
        P[j, j] = sig2[j]
    kc = 0.0
    dW = np.zeros(3)
    W = np.zeros(3)
    H = np.zeros((3, 3))
    PH = np.zeros((3, 3))  # P Hᵀ
    S = np.zeros((3, 3))
    Sv = np.zeros((3, 3))
    Kk = np.zeros((3, 3))
    A = np.zeros((3, 3))  # I - K H
    AP = np.zeros((3, 3))
    e = np.zeros(3)
    act = np.zeros(3, dtype=np.bool_)
    for k in range(n):
        gm[k] = g
        Pm[k] = P
        for j in range(3):
            W[j] = Wm[j] + g[j]
        for c in range(3):
            act[c] = np.isfinite(Z[k, c])
            if act[c]:
                y = scale[c] * _air(X[c, k], roff[c, k], W, c, dW) + bias[c]
                e[c] = Z[k, c] - y
                for j in range(3):
                    H[c, j] = scale[c] * dW[j]
            else:
                e[c] = 0.0
                for j in range(3):
                    H[c, j] = 0.0
        for i in range(3):
            for c in range(3):
                PH[i, c] = P[i, 0] * H[c, 0] + P[i, 1] * H[c, 1] + P[i, 2] * H[c, 2]
        for c in range(3):
            for d in range(3):
                S[c, d] = H[c, 0] * PH[0, d] + H[c, 1] * PH[1, d] + H[c, 2] * PH[2, d]
        for c in range(3):
            if act[c]:
                S[c, c] += Rv[c]
            else:
                for j in range(3):
                    S[c, j] = 0.0
                    S[j, c] = 0.0
                S[c, c] = 1.0
        det = _inv3(S, Sv)
        for i in range(3):
            for c in range(3):
                Kk[i, c] = PH[i, 0] * Sv[0, c] + PH[i, 1] * Sv[1, c] + PH[i, 2] * Sv[2, c]
        for i in range(3):
            g[i] += Kk[i, 0] * e[0] + Kk[i, 1] * e[1] + Kk[i, 2] * e[2]
            for j in range(3):
                A[i, j] = (1.0 if i == j else 0.0) - (Kk[i, 0] * H[0, j] + Kk[i, 1] * H[1, j] + Kk[i, 2] * H[2, j])
            kc = max(kc, 1.0 - A[i, i])
        for i in range(3):
            for j in range(3):
                AP[i, j] = A[i, 0] * P[0, j] + A[i, 1] * P[1, j] + A[i, 2] * P[2, j]
        for i in range(3):
            for j in range(3):
                v = AP[i, 0] * A[j, 0] + AP[i, 1] * A[j, 1] + AP[i, 2] * A[j, 2]
                for c in range(3):
                    if act[c]:
                        v += Kk[i, c] * Rv[c] * Kk[j, c]
                P[i, j] = v
        E[k] = e
        Si[k] = Sv
        ld[k] = np.log(det)
        K[k] = Kk
        Hs[k] = H
        gp[k] = g
        Pp[k] = P
        if k < n - 1:
            phi = np.exp(-(t[k + 1] - t[k]) / T)
            for i in range(3):
                g[i] *= phi
                for j in range(3):
                    P[i, j] *= phi * phi
                P[i, i] += sig2[i] * (1.0 - phi * phi)
    return E, Si, ld, K, Hs, gm, gp, Pm, Pp, kc


@njit(cache=True)
def _ekf_batch(t: np.ndarray, X: np.ndarray, roff: np.ndarray, Z: np.ndarray, Rv: np.ndarray, scale: np.ndarray,
               bias: np.ndarray, Wm: np.ndarray, T: float, sig2: np.ndarray,
               E0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_ekf` for a batch of kinematic histories X (B, 3, n, 10) and sensor errors scale,
    bias, Wm (B, 3), gains recomputed for each: innovations (B, n, 3) and, per sample, the
    terms of the negative log-likelihood that depend on the innovation covariance,
    ``ε₀ᵀS⁻¹ε₀ + ln det S`` with the nominal innovations *E0* (n, 3) (B, n): differenced
    against the nominal run they give the gradient's ``∂S`` part; and the innovation
    covariances S (B, n, 3, 3)."""
    B = X.shape[0]
    E = np.zeros((B, t.size, 3))
    L = np.zeros((B, t.size))
    Sb = np.zeros((B, t.size, 3, 3))
    Sv = np.zeros((3, 3))
    for b in range(B):
        e, Si, ld, _, _, _, _, _, _, _ = _ekf(t, X[b], roff, Z, Rv, scale[b], bias[b], Wm[b], T, sig2)
        E[b] = e
        for k in range(t.size):
            _inv3(Si[k], Sv)
            Sb[b, k] = Sv
        for k in range(t.size):
            q = ld[k]
            for i in range(3):
                for j in range(3):
                    q += E0[k, i] * Si[k, i, j] * E0[k, j]
            L[b, k] = q
    return E, L, Sb


@njit(cache=True)
def _rts(t: np.ndarray, gm: np.ndarray, gp: np.ndarray, Pm: np.ndarray, Pp: np.ndarray,
         T: float) -> tuple[np.ndarray, np.ndarray]:
    """Rauch–Tung–Striebel smoother of :func:`_ekf`'s gust: smoothed gust (n, 3) and its
    covariance (n, 3, 3), ``J_k = P_k|k φ P_k+1|k⁻¹``."""
    n = t.size
    gs = np.zeros((n, 3))
    Ps = np.zeros((n, 3, 3))
    gs[n - 1] = gp[n - 1]
    Ps[n - 1] = Pp[n - 1]
    jit = 1e-14 * np.eye(3)  # [m²/s²]: a component without gust has P = 0 (and J = 0)
    for k in range(n - 2, -1, -1):
        phi = np.exp(-(t[k + 1] - t[k]) / T)
        J = phi * Pp[k] @ np.linalg.inv(Pm[k + 1] + jit)
        gs[k] = gp[k] + J @ (gs[k + 1] - gm[k + 1])
        Ps[k] = Pp[k] + J @ (Ps[k + 1] - Pm[k + 1]) @ J.T
    return gs, Ps


@njit(cache=True)
def _smoothed_air(X: np.ndarray, roff: np.ndarray, Z: np.ndarray, scale: np.ndarray, bias: np.ndarray,
                  Wm: np.ndarray, gs: np.ndarray, Ps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Air-data residuals at the smoothed gust (n, 3) and ``diag(H P_s Hᵀ)`` (n, 3): the EM
    terms of the measurement-noise variance."""
    n = Z.shape[0]
    res = np.zeros((n, 3))
    var = np.zeros((n, 3))
    dW = np.zeros(3)
    W = np.zeros(3)
    for k in range(n):
        for j in range(3):
            W[j] = Wm[j] + gs[k, j]
        for c in range(3):
            if np.isfinite(Z[k, c]):
                res[k, c] = Z[k, c] - (scale[c] * _air(X[c, k], roff[c, k], W, c, dW) + bias[c])
                h = scale[c] * dW
                var[k, c] = h @ Ps[k] @ h
    return res, var


# ------------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Maneuver:
    """One maneuver's fixed data for the filter."""

    prep: Any  # compatibility._Prepared
    Z: np.ndarray  # (n, 3) air data fitted (NaN: missing or not fitted)
    roff: np.ndarray  # (3, n, 3) pitot, α vane, β vane offsets
    others: list[str]  # the fitted outputs that do not see the gust
    T: float = 5.0  # gust correlation time [s]


def _inputs(prep: Any, P: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Bias-corrected accelerometers and gyros (inputs taken as zero carry no bias), as
    :func:`.compatibility._model_raw`."""
    zero = prep.zero_inputs
    acc = prep.acc - np.array([P["b_ax"], 0.0 if "ay" in zero else P["b_ay"], P["b_az"]])
    om = prep.omega - np.array([0.0 if "p" in zero else P["b_p"], P["b_q"], 0.0 if "r" in zero else P["b_r"]])
    return np.ascontiguousarray(acc), np.ascontiguousarray(om)


def _trajectory(prep: Any, P: Mapping[str, float], g: float) -> np.ndarray:
    """Integrated kinematic history (n, 10): ground velocity, quaternion, corrected rates.

    The rates of the history are the smoothed ones where option ``lever_arm_rates`` asks for them
    (its default for filter error; :attr:`.compatibility._Prepared.omega_smooth`, bias-corrected;
    the integration uses the measured): they enter the air data only through the sensors' lever
    arms ω × r, read at the skewed time by a cubic spline, and a spline through white gyro noise
    has a variance that depends on where between two samples it is read (the full variance at a
    sample, about two thirds midway).  With the measured rates the likelihood rose and fell with
    the skew's fraction of the sample interval, by some ten units over a block, and the skews'
    fits stopped in the resulting local minima."""
    acc, om = _inputs(prep, P)
    psi0 = P["psi0"] if not prep.heading_from_track else float(np.arctan2(P["ve0"] - P["w_e"], P["vn0"] - P["w_n"]))
    quat0 = np.asarray(euler_to_quat(np.asarray(P["phi0"]), np.asarray(P["theta0"]), np.asarray(psi0)), dtype=float)
    v0 = np.array([P["vn0"], P["ve0"], P["vd0"]])
    V, Q, _ = _kin.integrate(prep.t, acc, om, v0, quat0, float(P.get("h0", 0.0)), float(g))
    return np.ascontiguousarray(np.column_stack([V, Q, _oe.lever_arm_rates(prep, om)]))


def _delayed_states(t: np.ndarray, Xk: np.ndarray, taus: Sequence[float]) -> np.ndarray:
    """(3, n, 10): the kinematic history read by each air-data channel, ``x(t − τ)``."""
    out = np.empty((3, t.size, 10))
    for c, tau in enumerate(taus):
        out[c] = Xk if not tau or t.size < 4 else _kin.spline_delay(t, Xk, float(tau), False)[0]
    return out


def _other_residuals(man: _Maneuver, P: Mapping[str, float], g: float) -> np.ndarray:
    """(n, len(others)) residuals of the outputs that do not see the gust (as output error)."""
    prep = man.prep
    if not man.others:
        return np.zeros((prep.t.size, 0))
    Y = _oe._model_raw(prep, P, g)
    cols = []
    for o in man.others:
        y = Y[:, _oe._COLUMN[o]]
        if o in _oe._OUTPUT_ERRORS:
            y = y + P[_oe._OUTPUT_ERRORS[o][1]]
        tau = P.get(f"tau_{o}", 0.0)
        if tau:
            y = _oe._delay(prep.t, y[:, None], tau)[:, 0]
        d = prep.z[o] - y
        if o == "psi":
            d = wrap_angle(d)
        cols.append(np.where(np.isfinite(prep.z[o]), d, 0.0))
    return np.column_stack(cols)


def _sensor(P: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    scale = np.array([1.0 + P[k] for k, _ in _AIR_ERRORS])
    bias = np.array([P[b] for _, b in _AIR_ERRORS])
    return scale, bias, np.array([P[w] for w in _WIND])


class _FilterProblem:
    """The filter-error problem of one block (bookkeeping of :class:`.compatibility._Problem`)."""

    def __init__(self, prob: Any, mans: list[_Maneuver], sig2: np.ndarray, g: float) -> None:
        self.prob = prob
        self.mans = mans
        self.sig2 = np.asarray(sig2, dtype=float)
        self.g = float(g)
        self.R = {o: _oe._SIGMA0[o] ** 2 for o in prob.outputs}
        self.nfev = 0
        # per maneuver, (S⁻¹J, J of the other outputs) of the last normal(): the input-noise term
        self.last_jacobians: list[tuple[np.ndarray, np.ndarray]] = []

    def input_noise_covariance(self, theta: np.ndarray, runs: list[dict[str, Any]], Minv: np.ndarray,
                               draws: int) -> np.ndarray:
        """Covariance added by white noise on the measured inputs, which the filter (like output
        error) treats as exact: linearised at the estimate, ``δθ = −M⁻¹ Jᵀ S⁻¹ δε`` for the
        innovation change ``δε`` an input-noise sequence causes (noise std per input from the
        Fourier smoother's residual, :attr:`.compatibility._Prepared.input_sigma`; fixed seed;
        all draws of a maneuver through the filter in one batch, gains recomputed); the sample
        covariance over *draws* sequences (as output error's
        :func:`.compatibility._input_noise_covariance`)."""
        rng = np.random.default_rng(20240611)
        G = np.zeros((theta.size, draws))
        for m, run in enumerate(runs):
            man = self.mans[m]
            p = man.prep
            n = p.t.size
            P = run["P"]
            SJ, Jo = self.last_jacobians[m]
            Xb = np.empty((draws, 3, n, 10))
            dEo = np.zeros((draws, n, len(man.others)))
            for k in range(draws):
                noise = rng.standard_normal((n, 6)) * p.input_sigma
                pn = dataclasses.replace(p, acc=np.ascontiguousarray(p.acc + noise[:, :3]),
                                         omega=np.ascontiguousarray(p.omega + noise[:, 3:]))
                Xb[k] = _delayed_states(p.t, _trajectory(pn, P, self.g), [P.get(f"tau_{o}", 0.0) for o in AIR])
                if man.others:
                    dEo[k] = _other_residuals(dataclasses.replace(man, prep=pn), P, self.g) - run["Eo"]
            sc, bi, wm = (np.tile(a, (draws, 1)) for a in _sensor(P))
            E, _, _ = _ekf_batch(p.t, Xb, man.roff, man.Z, self._Rv(), sc, bi, wm, man.T, self.sig2, run["E"])
            self.nfev += draws
            ix = np.asarray(self.prob.idx[m])
            g = np.einsum("nip,kni->pk", SJ, E - run["E"][None])
            for i, o in enumerate(man.others):
                g += (Jo[:, i, :].T @ dEo[:, :, i].T) / self.R[o]
            G[ix] += g
        D = -(Minv @ G)
        return np.asarray(D @ D.T / max(draws, 1))

    def _Rv(self) -> np.ndarray:
        return np.array([self.R.get(o, 1.0) for o in AIR])

    def _state(self, m: int, P: Mapping[str, float]) -> np.ndarray:
        prep = self.mans[m].prep
        return _delayed_states(prep.t, _trajectory(prep, P, self.g), [P.get(f"tau_{o}", 0.0) for o in AIR])

    def nominal(self, theta: np.ndarray, m: int) -> dict[str, Any]:
        """The EKF of maneuver *m* at *theta*: innovations, gains, cost."""
        man = self.mans[m]
        P = self.prob.params(theta, m)
        X = self._state(m, P)
        scale, bias, Wm = _sensor(P)
        E, Si, ld, K, H, gm, gp, Pm, Pp, kc = _ekf(man.prep.t, X, man.roff, man.Z, self._Rv(), scale, bias, Wm,
                                                     man.T, self.sig2)
        Eo = _other_residuals(man, P, self.g)
        self.nfev += 1
        wo = np.array([1.0 / self.R[o] for o in man.others])
        cost = 0.5 * (float(np.einsum("ni,nij,nj->", E, Si, E)) + float(ld.sum()) + float(np.sum(Eo**2 * wo)))
        return {"P": P, "X": X, "E": E, "Si": Si, "ld": ld, "K": K, "H": H, "gm": gm, "gp": gp, "Pm": Pm, "Pp": Pp,
                "kc": kc, "Eo": Eo, "cost": cost}

    def cost(self, theta: np.ndarray) -> tuple[float, list[dict[str, Any]]]:
        """Negative log-likelihood of the innovations (R, σ held), with each maneuver's EKF."""
        runs = [self.nominal(theta, m) for m in range(len(self.mans))]
        return float(sum(r["cost"] for r in runs)), runs

    def jacobian(self, theta: np.ndarray, m: int,
                 run: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Forward-difference sensitivities of maneuver *m*'s innovations through the whole
        filter (gains and innovation covariances recomputed): (n, 3, p_m) for the air data,
        (n, len(others), p_m) for the other outputs, the gradient of the air data's negative
        log-likelihood (p_m,) and the information carried by the innovation covariance,
        ``½ Σ tr(S⁻¹∂ᵢS S⁻¹∂ⱼS)`` (p_m, p_m); all perturbed parameter vectors through the
        compiled filter in one batch.  The gradient is ``JᵀS⁻¹ε`` (analytic in J: its truncation error
        then only scales the noise) plus ``½ Σ ∂(ln det S + ε₀ᵀS⁻¹ε₀)``, differenced with ε held."""
        man = self.mans[m]
        prep = man.prep
        keys = self.prob.keys[m]
        idx = self.prob.idx[m]
        P = run["P"]
        n = prep.t.size
        B = len(keys) + 1
        Xb = np.empty((B, 3, n, 10))
        sc = np.empty((B, 3))
        bi = np.empty((B, 3))
        wm = np.empty((B, 3))
        Eo = np.empty((B, n, len(man.others)))
        Xb[0] = run["X"]
        sc[0], bi[0], wm[0] = _sensor(P)
        Eo[0] = run["Eo"]
        hs = np.empty(len(keys))
        traj0 = None
        for c, key in enumerate(keys):
            j = idx[c]
            h = 1e-6 * max(abs(theta[j]), _oe.parameter_info(self.prob.names[j]).typical)
            hs[c] = h
            P2 = dict(P)
            P2[key] += h
            moves = key in _oe._INTEGRATED and not (key in _WIND and not prep.heading_from_track)
            if moves:
                Xb[c + 1] = self._state(m, P2)
            elif key.startswith("tau_") and key[4:] in AIR:
                if traj0 is None:
                    traj0 = _trajectory(prep, P, self.g)
                Xb[c + 1] = _delayed_states(prep.t, traj0, [P2.get(f"tau_{o}", 0.0) for o in AIR])
            else:
                Xb[c + 1] = run["X"]
            sc[c + 1], bi[c + 1], wm[c + 1] = _sensor(P2)
            touches_others = moves or (key.startswith("b_") and key not in ("b_V", "b_alpha", "b_beta")) or (
                key.startswith("tau_") and key[4:] not in AIR)
            Eo[c + 1] = _other_residuals(man, P2, self.g) if touches_others and man.others else run["Eo"]
        E, L, Sb = _ekf_batch(prep.t, Xb, man.roff, man.Z, self._Rv(), sc, bi, wm, man.T, self.sig2, run["E"])
        self.nfev += B
        Ja = np.moveaxis((E[1:] - E[:1]) / hs[:, None, None], 0, 2)
        Jo = np.moveaxis((Eo[1:] - Eo[:1]) / hs[:, None, None], 0, 2)
        # Fisher information of the innovation covariance, ½ Σ tr(S⁻¹∂ᵢS S⁻¹∂ⱼS)
        D = np.einsum("nab,pnbc->pnac", run["Si"], (Sb[1:] - Sb[:1]) / hs[:, None, None, None])
        D1 = D.reshape(len(keys), -1)
        FS = 0.5 * D1 @ np.swapaxes(D, 2, 3).reshape(len(keys), -1).T
        return Ja, Jo, 0.5 * np.sum(L[1:] - L[:1], axis=1) / hs, 0.5 * (FS + FS.T)

    def normal(self, theta: np.ndarray, runs: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
        """Fisher information ``Σ JᵀS⁻¹J + ½ Σ tr(S⁻¹∂ᵢS S⁻¹∂ⱼS)`` (J = ∂ε/∂θ) and the gradient of the
        negative log-likelihood (forward differences of the filter's cost for the air data,
        ``Σ JᵀR⁻¹ε`` for the other outputs)."""
        p = theta.size
        N = np.zeros((p, p))
        gr = np.zeros(p)
        self.last_jacobians = []
        for m, run in enumerate(runs):
            Ja, Jo, gS, FS = self.jacobian(theta, m, run)
            ix = np.asarray(self.prob.idx[m])
            SJ = np.einsum("nij,njp->nip", run["Si"], Ja)
            self.last_jacobians.append((SJ, Jo))
            Nm = np.einsum("nip,niq->pq", Ja, SJ) + FS
            gm = np.einsum("nip,ni->p", SJ, run["E"]) + gS
            for i, o in enumerate(self.mans[m].others):
                w = 1.0 / self.R[o]
                Nm += w * (Jo[:, i, :].T @ Jo[:, i, :])
                gm += w * (Jo[:, i, :].T @ run["Eo"][:, i])
            N[np.ix_(ix, ix)] += Nm
            gr[ix] += gm
        return N, gr


def _solve(fp: _FilterProblem, theta: np.ndarray, max_iter: int) -> tuple[np.ndarray, bool, str, list[dict[str, Any]]]:
    """Levenberg–Marquardt-damped Gauss–Newton on the filter-error cost (R, σ held): steps
    ``(M + λ diag M) δ = −∇J`` with the information matrix ``M = Σ JᵀS⁻¹J`` and the gradient of
    the negative log-likelihood, accepted when the cost decreases; stops when the full step is
    below 1e-4 standard errors in every parameter, or below 0.1 of them when the cost no longer
    decreases by 1e-7, or below 0.05 of them when it decreased by less than 1e-4 over five
    iterations.  Returns the EKF runs at the solution."""
    cost, runs = fp.cost(theta)
    lam = 1e-6
    it = 0
    history = [cost]
    for it in range(max_iter):
        N, gr = fp.normal(theta, runs)
        d = np.sqrt(np.maximum(np.diag(N), 1e-300))
        Ns = N / np.outer(d, d)
        try:
            cov_s = np.linalg.inv(Ns)
        except np.linalg.LinAlgError:
            return theta, False, "information matrix singular", runs
        full = -(cov_s @ (gr / d)) / d
        sd = np.sqrt(np.maximum(np.diag(cov_s), 0.0)) / d
        small = float(np.max(np.abs(full) / np.maximum(sd, 1e-300)))
        history.append(cost)
        # linear convergence in a direction the information matrix models poorly: the cost has
        # stopped moving (1e-4 nats over five iterations, where one standard error of one
        # parameter is worth half a nat) and the step is a twentieth of a σ
        if small < 5e-2 and len(history) > 5 and history[-6] - cost < 1e-4:
            break
        log.debug("filter error: iteration %d, cost %.12g, step %.3g sigma (%s)", it, cost, small,
                  fp.prob.names[int(np.argmax(np.abs(full) / np.maximum(sd, 1e-300)))])
        if small < 1e-4:
            break
        flat = exhausted = False
        for _ in range(30):
            try:
                step = -np.linalg.solve(Ns + lam * np.eye(theta.size), gr / d) / d
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            trial = theta + step
            try:
                with np.errstate(invalid="ignore", over="ignore"):
                    c2, r2 = fp.cost(trial)
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):  # a step into non-finite states
                c2, r2 = float("inf"), runs
            log.debug("filter error: iteration %d, lambda %.3g, cost %.10g -> %.10g", it, lam, cost, c2)
            if np.isfinite(c2) and c2 <= cost:
                flat = cost - c2 <= 1e-7  # [nats]
                theta, cost, runs = trial, c2, r2
                lam = max(lam / 10.0, 1e-9)
                break
            lam *= 10.0
        else:
            exhausted = True
        if flat or exhausted:
            # no decrease beyond 1e-7 of the log-likelihood, and the remaining step small: where
            # the cost has a kink (a skew crossing a sample at the record's start, where the
            # delayed state is held) Gauss–Newton cannot shrink its step further
            if small < 0.1:
                break
            if not exhausted:
                continue
            return theta, False, "no decrease of the filter-error cost along the damped Gauss-Newton step", runs
    else:
        return theta, False, f"not converged in {max_iter} Gauss-Newton iterations", runs
    return theta, True, f"converged ({it} Gauss-Newton iterations, last step {small:.2g} standard errors)", runs


def _gust_ml(fp: _FilterProblem, theta: np.ndarray, steps: int = 4) -> float:
    """Maximum-likelihood step for the gust intensities with θ and R held: Newton on
    ``u_c = ln σ_c`` per component, gradient and curvature of the negative log-likelihood by
    central differences (δu = 0.05) through the filter, the step halved until the cost
    decreases (at most a factor e^0.7 per step), σ floored at
    :data:`.compatibility._PRIOR_SIGMA_MIN`.  Returns the largest relative change of σ."""
    act = np.flatnonzero(fp.sig2 > 0)
    start = np.sqrt(fp.sig2.copy())
    du_fd = 0.05
    for _ in range(steps):
        base = fp.cost(theta)[0]
        u = 0.5 * np.log(fp.sig2)
        du = np.zeros(3)
        for c in act:
            cc = []
            for sgn in (1.0, -1.0):
                s2 = fp.sig2.copy()
                s2[c] = np.exp(2.0 * (u[c] + sgn * du_fd))
                keep, fp.sig2 = fp.sig2, s2
                cc.append(fp.cost(theta)[0])
                fp.sig2 = keep
            g = (cc[0] - cc[1]) / (2 * du_fd)
            h = (cc[0] - 2.0 * base + cc[1]) / du_fd**2
            du[c] = float(np.clip(-g / h if h > 0 else -0.5 * np.sign(g), -0.7, 0.7))
        keep = fp.sig2
        for _ in range(4):
            s2 = keep.copy()
            s2[act] = np.maximum(np.exp(2.0 * (u[act] + du[act])), _oe._PRIOR_SIGMA_MIN**2)
            fp.sig2 = s2
            if fp.cost(theta)[0] <= base:
                break
            du *= 0.5
        else:
            fp.sig2 = keep
            break
        if np.max(np.abs(du)) < 0.005:
            break
    return float(np.max(np.abs(np.sqrt(fp.sig2[act]) / start[act] - 1.0))) if act.size else 0.0


# ------------------------------------------------------------------------------------------
def calibrate_filter_error(
    maneuvers: Sequence[Maneuver | TimeHistory],
    aircraft: Aircraft,
    options: Any = None,
    *,
    block: str | None = None,
) -> Any:
    """Estimate sensor errors, block wind and initial states by filter error (module docstring).

    Same inputs and result as :func:`.compatibility.calibrate` (which dispatches here for
    ``CompatibilityOptions(method="filter-error")``); option ``hold_undetermined`` works as there:
    the worst undetermined parameter is held at zero and the block refitted.
    """
    opt = options or _oe.CompatibilityOptions(method="filter-error")
    with threadpool_limits(limits=1, user_api="blas"):
        return _oe.hold_undetermined(lambda now, weak: _fit(maneuvers, aircraft, now, block=block, weak=weak), opt,
                                     block, "data compatibility (filter error)")


def _fit(maneuvers: Sequence[Maneuver | TimeHistory], aircraft: Aircraft, opt: Any, *, block: str | None,
         weak: list[tuple[str, dict[str, Any]]]) -> Any:
    """One filter-error calibration with *opt* (the parameter selection of output error)."""
    notes: list[str] = []
    sel = _oe.select_parameters(maneuvers, aircraft, opt, block, notes)
    preps, block, outputs, present = sel.preps, sel.block, sel.outputs, sel.present
    estimate, held, shared, own, ics = sel.estimate, sel.held, sel.shared, sel.own, sel.ics
    ids = [p.id for p in preps]
    for what, used in (("wind_variation (the gust is the filter's state)", opt.wind_variation),
                       ("instrumented (the filter models the gust instead)", opt.instrumented)):
        if used:
            notes.append(f"filter error: option {what.split(' ')[0]} ignored{what[len(what.split(' ')[0]):]}")
    for p in preps:
        p.instrument_bases = {}
        for o in p.z:
            if not np.any(np.isfinite(p.z[o])):
                raise DataError(f"{p.id}: output channel {o!r} has no valid samples; leave it out of the option "
                                "outputs or repair it")
    has_h = "h" in present
    prob = _oe._Problem(preps, shared, own, ics, held, outputs, opt.g)
    mans = []
    for p in preps:
        Z = np.full((p.t.size, 3), np.nan)
        for c, o in enumerate(AIR):
            if o in p.z:
                Z[:, c] = p.z[o]
        roff = np.ascontiguousarray(np.stack([p.r_pitot, p.r_alpha, p.r_beta]))
        mans.append(_Maneuver(p, np.ascontiguousarray(Z), roff, [o for o in outputs if o in p.z and o not in AIR]))
    air_present = present & set(AIR)
    comps = tuple(opt.gust_components) if air_present else ()
    if opt.gust_components and not air_present:
        notes.append("no gust states: no air-data output (V, alpha_vane, beta_vane) sees the wind")
    sig2 = np.array([opt.gust_sigma**2 if w in comps else 0.0 for w in _WIND])
    for man in mans:
        man.T = float(opt.gust_time_constant)
        if opt.gust_scale_length is not None:
            if "V" in man.prep.z and np.any(np.isfinite(man.prep.z["V"])):
                man.T = float(opt.gust_scale_length / np.nanmean(man.prep.z["V"]))
            else:
                notes.append(f"{man.prep.id}: no airspeed for the gust correlation time gust_scale_length / V: "
                             f"gust_time_constant {opt.gust_time_constant:g} s used")
    fp = _FilterProblem(prob, mans, sig2, opt.g)
    P0 = {**{k: 0.0 for k in _oe.SENSOR_PARAMETERS}, **held, **{k: float(opt.initial.get(k, 0.0)) for k in estimate}}
    x0 = []
    for n in prob.names:
        base, _, mid = n.partition("[")
        if base in _oe.IC_PARAMETERS:
            m = ids.index(mid[:-1])
            x0.append(_oe._initial_ics(preps[m], P0, has_h and "h" in preps[m].z)[base])
        else:
            x0.append(P0[base])
    theta = np.array(x0, dtype=float)
    names = tuple(prob.names)
    opts_dict = opt.to_dict()
    estimate_gust = bool(opt.estimate_gust_sigma and comps and opt.gust_sigma > 0)

    def filter_info(extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        return {"method": "filter-error", "gust_components": list(comps),
                "gust_time_constant": {man.prep.id: man.T for man in mans},
                "gust_sigma": {w: float(np.sqrt(fp.sig2[i])) for i, w in enumerate(_WIND) if w in comps},
                "gust_sigma_estimated": estimate_gust, "R_std": {o: float(np.sqrt(v)) for o, v in fp.R.items()},
                **(extra or {})}

    def failed(msg: str, theta_: np.ndarray) -> Any:
        nan = np.full(theta_.size, np.nan)
        return _oe.Calibration(False, msg, tuple(ids), block or "", names, theta_, nan, nan,
                               np.full((theta_.size, theta_.size), np.nan), held,
                               {o: float(np.sqrt(v)) for o, v in fp.R.items()}, {}, fp.nfev, float("nan"),
                               tuple(notes), opts_dict, method="filter-error", filter=filter_info())

    runs: list[dict[str, Any]] = []
    change = 0.0
    it = 0
    for it in range(max(1, opt.noise_iterations) + (6 if estimate_gust else 0)):
        try:
            theta, ok, msg, runs = _solve(fp, theta, _MAX_LM)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            return failed(f"solver error: {exc}", theta)
        if not ok or not np.all(np.isfinite(theta)):
            return failed(msg, theta)
        # relaxation: R from the smoothed gust (EM step), then the gust intensity (ML step)
        sums = {o: 0.0 for o in outputs}
        counts = {o: 0 for o in outputs}
        for m, run in enumerate(runs):
            man = mans[m]
            gs, Ps = _rts(man.prep.t, run["gm"], run["gp"], run["Pm"], run["Pp"], man.T)
            scale, bias, Wm = _sensor(run["P"])
            res, var = _smoothed_air(run["X"], man.roff, man.Z, scale, bias, Wm, gs, Ps)
            for c, o in enumerate(AIR):
                ok_c = np.isfinite(man.Z[:, c])
                if o in sums:
                    sums[o] += float(np.sum(res[ok_c, c] ** 2 + var[ok_c, c]))
                    counts[o] += int(ok_c.sum())
            for i, o in enumerate(man.others):
                ok_o = np.isfinite(man.prep.z[o])
                sums[o] += float(np.sum(run["Eo"][ok_o, i] ** 2))
                counts[o] += int(ok_o.sum())
        newR = {o: max(sums[o] / max(counts[o], 1), _oe._SIGMA_MIN[o] ** 2) for o in outputs}
        change = max(abs(np.sqrt(newR[o] / fp.R[o]) - 1.0) for o in outputs)
        fp.R = newR
        if estimate_gust:
            change = max(change, _gust_ml(fp, theta))
        if change < 0.02 and it > 0:
            break
    if estimate_gust and change >= 0.02:
        notes.append(f"filter error: noise levels and gust intensity not converged: they still changed by "
                     f"{100 * change:.1f} % in the last of {it + 1} runs (raise noise_iterations)")
    # final filter at the last R, σ (the estimates are those of the last Gauss–Newton run)
    cost, runs = fp.cost(theta)
    info = _oe.ScaledInformation.of(fp.normal(theta, runs)[0])
    why_not = _oe.not_identifiable(info, prob.names, theta, opt, weak, "scaled information-matrix condition number",
                                   "scaled condition number")
    if why_not is not None:
        return failed(why_not, theta)
    cov_w = info.covariance()
    cov = cov_w
    if opt.input_noise and opt.input_noise_draws > 0:
        cov = cov_w + fp.input_noise_covariance(theta, runs, cov_w, opt.input_noise_draws)
    std_w = np.sqrt(np.diag(cov_w))
    std = np.sqrt(np.abs(np.diag(cov)))
    corr = cov / np.outer(std, std)
    fit: dict[str, dict[str, dict[str, float]]] = {}
    innov: dict[str, dict[str, dict[str, float]]] = {}
    profiles: dict[str, Any] = {}
    kc = 0.0
    for m, run in enumerate(runs):
        man = mans[m]
        p = man.prep
        kc = max(kc, float(run["kc"]))
        fit[p.id] = {}
        innov[p.id] = {}
        for c, o in enumerate(AIR):
            if o not in p.z:
                continue
            ok_c = np.isfinite(man.Z[:, c])
            e = run["E"][ok_c, c]
            s_c = np.sqrt(np.linalg.inv(run["Si"][ok_c])[:, c, c])  # √S_cc, the innovation's std
            nu = e / s_c
            fit[p.id][o] = {"rms": float(np.sqrt(np.mean(e**2))), "mean": float(np.mean(e)),
                            "rms_measured": float(np.std(p.z[o][ok_c]))}
            innov[p.id][o] = {"normalized_rms": float(np.sqrt(np.mean(nu**2))),
                              "lag1_autocorrelation": float(np.sum(nu[1:] * nu[:-1]) / max(np.sum(nu**2), 1e-300)),
                              "innovation_std": float(np.mean(s_c))}
        for i, o in enumerate(man.others):
            ok_o = np.isfinite(p.z[o])
            e = run["Eo"][ok_o, i]
            fit[p.id][o] = {"rms": float(np.sqrt(np.mean(e**2))), "mean": float(np.mean(e)),
                            "rms_measured": float(np.std(p.z[o][ok_o]))}
        if comps:
            gs, Ps = _rts(p.t, run["gm"], run["gp"], run["Pm"], run["Pp"], man.T)
            t = np.asarray(p.t, dtype=float)
            knots = np.concatenate([[t[0]], t, [t[-1]]])
            profiles[p.id] = {"degree": 1, "knots": [float(v) for v in knots], "components": {
                w: {"coefficients": [float(v) for v in gs[:, i]],
                    "std": [float(v) for v in np.sqrt(np.maximum(Ps[:, i, i], 0.0))]}
                for i, w in enumerate(_WIND) if w in comps}}
    fi = filter_info({"kc_max": kc, "condition": info.cond, "innovations": innov})
    if comps:
        notes.append("filter error: gust std " + ", ".join(f"{w} {v:.3f} m/s" for w, v in fi["gust_sigma"].items())
                     + (" (estimated" if estimate_gust else " (held") + "; correlation time "
                     + (f"{opt.gust_scale_length:g} m / mean airspeed: " if opt.gust_scale_length else "")
                     + ", ".join(f"{m.prep.id} {m.T:.3g} s" for m in mans) + ")")
    cal = _oe.Calibration(True, msg, tuple(ids), block or "", names, theta, std, std_w, corr, held,
                          {o: float(np.sqrt(v)) for o, v in fp.R.items()}, fit, fp.nfev, float(cost), tuple(notes),
                          opts_dict, profiles, method="filter-error", filter=fi)
    log.info("%s", cal.summary())
    return cal
