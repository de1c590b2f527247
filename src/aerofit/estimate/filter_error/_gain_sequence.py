"""The time-varying gain of the filter-error method: the Kalman filter's covariance propagated
along a linearization at every sample (:func:`gain_sequence`).

Compiled because the recursion is a few small matrix products per sample, run for every
perturbed noise model of the noise step; in NumPy the per-call overhead of those products
would cost more than the filter runs themselves.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

_JIT: dict[str, Any] = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def gain_sequence(Phis, Cs, Q, R_m, P0, K, S):  # type: ignore[no-untyped-def]
    """Gains ``K[k]`` (n, ns, ny) and innovation covariances ``S[k]`` (n, ny, ny) at every sample
    k = 0..n-1 of the filter whose a priori covariance at sample 0 is *P0*, with transition
    ``Phis[k]`` (from k to k+1) and output matrix ``Cs[k]`` (n-1 of each; the last sample uses
    the last output matrix), process noise *Q* of one sample and measurement-noise variances
    *R_m* (ny)::

        S = C P Cᵀ + R_m     K = P Cᵀ S⁻¹     P⁺ = (I − K C) P (I − K C)ᵀ + K R_m Kᵀ
        P ← Φ P⁺ Φᵀ + Q

    (Joseph's form of the update: P stays symmetric and positive semi-definite.)"""
    n = K.shape[0]
    ns = P0.shape[0]
    ny = R_m.shape[0]
    P = P0.copy()
    eye = np.eye(ns)
    for k in range(n):
        j = min(k, Cs.shape[0] - 1)
        C = Cs[j]
        PCt = P @ C.T
        Sk = C @ PCt
        for i in range(ny):
            Sk[i, i] += R_m[i]
        Kk = np.linalg.solve(Sk, PCt.T).T
        K[k] = Kk
        S[k] = Sk
        if k == n - 1:
            break
        A = eye - Kk @ C
        Pp = A @ P @ A.T
        for a in range(ns):
            for b in range(ns):
                acc = 0.0
                for i in range(ny):
                    acc += Kk[a, i] * R_m[i] * Kk[b, i]
                Pp[a, b] += acc
        Pn = Phis[min(k, Phis.shape[0] - 1)] @ Pp @ Phis[min(k, Phis.shape[0] - 1)].T + Q
        for a in range(ns):
            for b in range(a, ns):
                v = 0.5 * (Pn[a, b] + Pn[b, a])
                P[a, b] = v
                P[b, a] = v
