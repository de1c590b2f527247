"""Numba kernel that evaluates a compiled :class:`~aerofit.aero.model.AeroModel`.

``eval_body_coefficients`` is the reference evaluation of a :class:`CompiledAero` (flat arrays,
docs/AERO_INTERFACE.md).  The simulator does not call it: its kernels run the same model as
``aerofit.sim._aero.TermAero`` (``term_aero`` of these arrays), and tests/sim check that both
give the same coefficients.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .model import NV, VAR_INDEX, CompiledAero

_ALPHA = VAR_INDEX["alpha"]


@njit(cache=True, inline="always")
def _atom(code: int, x: np.ndarray) -> float:
    f = code // NV
    v = x[code % NV]
    if f == 0:
        return v
    if f == 1:
        return abs(v)
    if f == 2:
        return np.sin(v)
    return np.cos(v)


@njit(cache=True)
def _basis(xv: float, i: int, j: int, ca: CompiledAero, out: np.ndarray) -> int:
    """Fill out[:K] with the nodal basis of dim j of term i at xv; return K."""
    K = ca.t_nk[i, j]
    if K == 1:
        out[0] = 1.0
        return 1
    kn = ca.knots[i, j]
    if xv <= kn[0]:
        xv = kn[0]
    if xv >= kn[K - 1]:
        xv = kn[K - 1]
    s = 0
    while s < K - 2 and xv > kn[s + 1]:
        s += 1
    dx = xv - kn[s]
    c = ca.poly[i, j, s]
    for k in range(K):
        out[k] = ((c[0, k] * dx + c[1, k]) * dx + c[2, k]) * dx + c[3, k]
    return K


@njit(cache=True)
def eval_body_coefficients(x: np.ndarray, theta: np.ndarray, active: np.ndarray, ca: CompiledAero, out: np.ndarray) -> None:
    """Body-axis CX CY CZ Cl Cm Cn into *out* (6,) for variables *x* (NV,) and parameters *theta*."""
    T = ca.t_slot.shape[0]
    kmax = ca.knots.shape[2]
    ba = np.empty(kmax)
    bm = np.empty(kmax)
    reg = np.zeros(T)
    for m in range(ca.m_term.shape[0]):
        i = ca.m_term[m]
        if not active[i]:
            continue
        v = ca.m_coef[m]
        for a in range(ca.m_atoms.shape[1]):
            code = ca.m_atoms[m, a]
            if code < 0:
                break
            v *= _atom(code, x)
        reg[i] += v
    c = np.zeros(6)
    for i in range(T):
        if not active[i] or reg[i] == 0.0:
            continue
        off = ca.t_poff[i]
        d0 = ca.t_dim_var[i, 0]
        if d0 < 0:
            val = theta[off]
        else:
            ka = _basis(x[d0], i, 0, ca, ba)
            d1 = ca.t_dim_var[i, 1]
            if d1 < 0:
                val = 0.0
                for k in range(ka):
                    val += ba[k] * theta[off + k]
            else:
                km = _basis(x[d1], i, 1, ca, bm)
                val = 0.0
                for k in range(ka):
                    row = 0.0
                    for l in range(km):
                        row += bm[l] * theta[off + k * km + l]
                    val += ba[k] * row
        c[ca.t_slot[i]] += val * reg[i]
    alpha = x[_ALPHA]
    ca_, sa = np.cos(alpha), np.sin(alpha)
    if ca.force_mode == 1:  # slots hold CD, CY, CL
        CD, CL = c[0], c[2]
        out[0] = -CD * ca_ + CL * sa
        out[2] = -CD * sa - CL * ca_
    else:
        out[0] = c[0]
        out[2] = c[2]
    out[1] = c[1]
    out[4] = c[4]
    if ca.moment_mode == 1:
        out[3] = c[3] * ca_ - c[5] * sa
        out[5] = c[5] * ca_ + c[3] * sa
    else:
        out[3] = c[3]
        out[5] = c[5]


def variable_vector(values: dict[str, float]) -> np.ndarray:
    """Helper for tests and callers: a variable vector (NV,) from a name→value dict (others 0)."""
    x = np.zeros(NV)
    for k, v in values.items():
        x[VAR_INDEX[k]] = v
    return x
