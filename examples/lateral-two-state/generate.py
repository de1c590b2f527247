"""Regenerate the lateral two-state example record (deterministic): ``python generate.py``.

An aileron doublet and a rudder doublet flown by a plain six-degree-of-freedom simulation
written here -- not aerofit's simulator -- so the record belongs to neither of aerofit's
estimators: rigid-body equations in body axes over a flat earth (Euler angles), the constant
air density of ``mapping.toml``, the body-axis linear aerodynamic model of ``truth.json``,
thrust along body x held at its trim value, fixed-step RK4 at 200 Hz with the inputs linear
between samples, sampled at 50 Hz, with white sensor noise of the stated σ (seed 20261224).
Writes the provider-style CSV ``lat_doublets.csv`` and ``truth.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.optimize import fsolve

HERE = Path(__file__).resolve().parent
G, DEG = 9.80665, math.pi / 180.0
RHO, MASS = 0.9093, 7500.0
IXX, IYY, IZZ, IXZ = 30000.0, 55000.0, 80000.0, 2000.0
S, B, CBAR = 30.0, 14.5, 2.3
V0 = 140.0
TRUTH = {
    "CX_0": -0.03, "CX_alpha": 0.25, "CZ_0": -0.15, "CZ_alpha": -5.0, "CZ_de": -0.35,
    "Cm_0": 0.03, "Cm_alpha": -0.8, "Cm_q": -18.0, "Cm_de": -1.3,
    "CY_beta": -0.70, "CY_dr": 0.16,
    "Cl_beta": -0.09, "Cl_p": -0.45, "Cl_r": 0.12, "Cl_da": 0.11, "Cl_dr": 0.012,
    "Cn_beta": 0.11, "Cn_p": -0.04, "Cn_r": -0.16, "Cn_da": -0.006, "Cn_dr": -0.075,
}
NOISE = {"V": 0.2, "alpha": 0.05 * DEG, "beta": 0.03 * DEG, "p": 0.05 * DEG, "q": 0.05 * DEG, "r": 0.05 * DEG,
         "phi": 0.05 * DEG, "theta": 0.05 * DEG, "psi": 0.05 * DEG, "ax": 0.02, "ay": 0.02, "az": 0.05,
         "da": 0.02 * DEG, "dr": 0.02 * DEG, "de": 0.02 * DEG}
OUT = ("V", "alpha", "beta", "p", "q", "r", "phi", "theta", "psi", "ax", "ay", "az")
DT, N, SUB = 0.02, 1001, 4


def derivative(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ẋ, outputs OUT) of the state (u v w p q r φ θ ψ) with inputs (δe δa δr T)."""
    uu, vv, ww, p, q, r, phi, th, psi = x
    de, da, dr, T = u
    V = math.sqrt(uu * uu + vv * vv + ww * ww)
    a, bt = math.atan2(ww, uu), math.asin(vv / V)
    ph, qh, rh = p * B / (2 * V), q * CBAR / (2 * V), r * B / (2 * V)
    c = TRUTH
    CX = c["CX_0"] + c["CX_alpha"] * a
    CZ = c["CZ_0"] + c["CZ_alpha"] * a + c["CZ_de"] * de
    Cm = c["Cm_0"] + c["Cm_alpha"] * a + c["Cm_q"] * qh + c["Cm_de"] * de
    CY = c["CY_beta"] * bt + c["CY_dr"] * dr
    Cl = c["Cl_beta"] * bt + c["Cl_p"] * ph + c["Cl_r"] * rh + c["Cl_da"] * da + c["Cl_dr"] * dr
    Cn = c["Cn_beta"] * bt + c["Cn_p"] * ph + c["Cn_r"] * rh + c["Cn_da"] * da + c["Cn_dr"] * dr
    qS = 0.5 * RHO * V * V * S
    fx, fy, fz = qS * CX + T, qS * CY, qS * CZ
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
    ud = fx / MASS - G * st - (q * ww - r * vv)
    vd = fy / MASS + G * sf * ct - (r * uu - p * ww)
    wd = fz / MASS + G * cf * ct - (p * vv - q * uu)
    L, M, Nn = qS * B * Cl, qS * CBAR * Cm, qS * B * Cn
    hx, hy, hz = IXX * p - IXZ * r, IYY * q, IZZ * r - IXZ * p
    rx, ry, rz = L - (q * hz - r * hy), M - (r * hx - p * hz), Nn - (p * hy - q * hx)
    gam = IXX * IZZ - IXZ * IXZ
    pd, qd, rd = (IZZ * rx + IXZ * rz) / gam, ry / IYY, (IXZ * rx + IXX * rz) / gam
    phd = p + st / ct * (q * sf + r * cf)
    thd = q * cf - r * sf
    psd = (q * sf + r * cf) / ct
    xd = np.array([ud, vd, wd, pd, qd, rd, phd, thd, psd])
    return xd, np.array([V, a, bt, p, q, r, phi, th, psi, fx / MASS, fy / MASS, fz / MASS])


def trim() -> tuple[np.ndarray, float, float]:
    def f(z: np.ndarray) -> np.ndarray:
        a, de, T = z
        x = np.array([V0 * math.cos(a), 0.0, V0 * math.sin(a), 0, 0, 0, 0, a, 0])
        return derivative(x, np.array([de, 0.0, 0.0, T]))[0][[0, 2, 4]]

    a, de, T = fsolve(f, [0.05, 0.0, 5000.0], xtol=1e-12)
    return np.array([V0 * math.cos(a), 0.0, V0 * math.sin(a), 0, 0, 0, 0, a, 0]), float(de), float(T)


def doublet(t: np.ndarray, t0: float, width: float, amp: float) -> np.ndarray:
    return amp * (((t >= t0) & (t < t0 + width)).astype(float) - ((t >= t0 + width) & (t < t0 + 2 * width)))


def main() -> None:
    x, de0, T0 = trim()
    t = np.arange(N) * DT
    U = np.column_stack([np.full(N, de0), doublet(t, 1.0, 1.0, 4.0 * DEG), doublet(t, 8.0, 1.5, 4.0 * DEG),
                         np.full(N, T0)])
    Y = np.empty((N, len(OUT)))
    h = DT / SUB
    for k in range(N):
        Y[k] = derivative(x, U[k])[1]
        if k == N - 1:
            break
        for s in range(SUB):
            u0, u1, u2 = (U[k] + f * (U[k + 1] - U[k]) for f in (s / SUB, (s + 0.5) / SUB, (s + 1.0) / SUB))
            k1 = derivative(x, u0)[0]
            k2 = derivative(x + 0.5 * h * k1, u1)[0]
            k3 = derivative(x + 0.5 * h * k2, u1)[0]
            k4 = derivative(x + h * k3, u2)[0]
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    rng = np.random.default_rng(20261224)
    meas = {o: Y[:, j] + NOISE[o] * rng.standard_normal(N) for j, o in enumerate(OUT)}
    for j, o in enumerate(("de", "da", "dr")):
        meas[o] = U[:, j] + NOISE[o] * rng.standard_normal(N)
    deg = {"alpha", "beta", "p", "q", "r", "phi", "theta", "psi", "da", "dr", "de"}
    names = {"V": "VTAS", "alpha": "AOA", "beta": "AOS", "p": "P", "q": "Q", "r": "R", "phi": "PHI", "theta": "THETA",
             "psi": "PSI", "ax": "AX", "ay": "AY", "az": "AZ", "da": "AIL", "dr": "RUD", "de": "ELEV"}
    cols = {"TIME": t, **{names[o]: meas[o] / (DEG if o in deg else 1.0) for o in names}, "THRUST": U[:, 3]}
    lines = ["# test point: lat_doublets", '# maneuver_type = "lateral_doublets"', "# mach_nominal = 0.43",
             ",".join(cols)]
    lines += [",".join(f"{cols[c][i]:.6f}" for c in cols) for i in range(N)]
    (HERE / "lat_doublets.csv").write_text("\n".join(lines) + "\n")
    truth = {"model": TRUTH, "axes": {"force": "body", "moment": "body"},
             "initial_state": {"beta": 0.0, "p": 0.0, "r": 0.0, "phi": 0.0, "psi": 0.0},
             "trim": {"de": de0, "thrust": T0, "alpha": float(Y[0, 1])}, "density": RHO, "noise": NOISE}
    (HERE / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    print(f"trim: alpha {Y[0, 1] / DEG:.3f} deg, de {de0 / DEG:.3f} deg, thrust {T0:.0f} N; "
          f"beta rms {np.std(Y[:, 2]) / DEG:.2f} deg, p max {np.max(np.abs(Y[:, 3])) / DEG:.1f} deg/s")


if __name__ == "__main__":
    main()
