"""Regenerate the short-period example record (deterministic): ``python generate.py``.

An elevator 3-2-1-1 pair and a throttle step flown by a plain longitudinal simulation written
here -- not aerofit's simulator -- so the record belongs to neither of aerofit's estimators:
body-axis equations over a flat earth at the constant air density of ``mapping.toml``, the
linear aerodynamic model of ``truth.json``, the total thrust along the engines' thrust line of
``aircraft.toml`` (tilted 3 deg, above and aft of the CG), fixed-step RK4 at 200 Hz with the inputs
linear between samples, sampled at 50 Hz, with white sensor noise of the stated σ (seed 20261223).  Writes the provider-style CSV
``sp_elevator_3211.csv`` (knots, degrees, g, lbf) and ``truth.json`` (the model's values, the
trimmed initial state, the noise).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.optimize import fsolve

HERE = Path(__file__).resolve().parent
G = 9.80665
LB, FT, KT, DEG = 0.45359237, 0.3048, 1852.0 / 3600.0, math.pi / 180.0
SLUG = LB * G / FT
RHO = 0.0015381 * SLUG / FT**3  # the mapping's constant density [kg/m^3]
MASS = 16535 * LB
IYY = 40566 * SLUG * FT**2
S, CBAR = 30.0, 2.3
X_E, Z_E, EPS = -1.2, -0.5, 3.0 * DEG  # the thrust line (aircraft.toml)
V0 = 130.0
TRUTH = {"CL_0": 0.10, "CL_alpha": 5.0, "CL_de": 0.35, "CD_0": 0.03, "CD_alpha": 0.25,
         "Cm_0": 0.04, "Cm_alpha": -0.9, "Cm_q": -20.0, "Cm_de": -1.3}
NOISE = {"V": 0.25, "alpha": 0.1 * DEG, "theta": 0.05 * DEG, "q": 0.1 * DEG, "ax": 0.004 * G, "az": 0.01 * G,
         "de": 0.02 * DEG, "thrust": 20.0 * LB * G}
DT, N, SUB = 0.02, 1251, 4


def derivative(x: np.ndarray, de: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(ẋ, outputs V α θ q ax az) of the state (u, w, q, θ)."""
    u, w, q, th = x
    V = math.hypot(u, w)
    a = math.atan2(w, u)
    c = TRUTH
    CL = c["CL_0"] + c["CL_alpha"] * a + c["CL_de"] * de
    CD = c["CD_0"] + c["CD_alpha"] * a
    Cm = c["Cm_0"] + c["Cm_alpha"] * a + c["Cm_q"] * q * CBAR / (2 * V) + c["Cm_de"] * de
    qS = 0.5 * RHO * V * V * S
    fx = qS * (-CD * math.cos(a) + CL * math.sin(a)) + T * math.cos(EPS)
    fz = qS * (-CD * math.sin(a) - CL * math.cos(a)) - T * math.sin(EPS)
    my = qS * CBAR * Cm + Z_E * T * math.cos(EPS) + X_E * T * math.sin(EPS)
    xd = np.array([fx / MASS - G * math.sin(th) - q * w, fz / MASS + G * math.cos(th) + q * u, my / IYY, q])
    return xd, np.array([V, a, th, q, fx / MASS, fz / MASS])


def trim() -> tuple[np.ndarray, float, float]:
    def f(z: np.ndarray) -> np.ndarray:
        a, de, T = z
        return derivative(np.array([V0 * math.cos(a), V0 * math.sin(a), 0.0, a]), de, T)[0][:3]

    a, de, T = fsolve(f, [0.05, 0.0, 10000.0], xtol=1e-14)
    return np.array([V0 * math.cos(a), V0 * math.sin(a), 0.0, a]), float(de), float(T)


def u3211(t: np.ndarray, t0: float, unit: float, amp: float) -> np.ndarray:
    edges = t0 + unit * np.cumsum([0, 3, 2, 1, 1])
    return sum(sg * amp * ((t >= edges[i]) & (t < edges[i + 1])) for i, sg in enumerate((1, -1, 1, -1)))


def main() -> None:
    x, de0, T0 = trim()
    t = np.arange(N) * DT
    de = de0 + u3211(t, 2.0, 0.5, 1.5 * DEG) + u3211(t, 14.0, 0.5, -1.5 * DEG)
    T = T0 + 2500.0 * ((t >= 8.0) & (t < 12.0))
    Y = np.empty((N, 6))
    h = DT / SUB
    for k in range(N):  # the inputs move linearly between samples (a step takes one sample)
        Y[k] = derivative(x, de[k], T[k])[1]
        if k == N - 1:
            break

        def u(f: float, k: int = k) -> tuple[float, float]:
            return de[k] + f * (de[k + 1] - de[k]), T[k] + f * (T[k + 1] - T[k])

        for s in range(SUB):
            f0, f1, f2 = s / SUB, (s + 0.5) / SUB, (s + 1.0) / SUB
            k1 = derivative(x, *u(f0))[0]
            k2 = derivative(x + 0.5 * h * k1, *u(f1))[0]
            k3 = derivative(x + 0.5 * h * k2, *u(f1))[0]
            k4 = derivative(x + h * k3, *u(f2))[0]
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    rng = np.random.default_rng(20261223)
    meas = {o: Y[:, j] + NOISE[o] * rng.standard_normal(N) for j, o in enumerate(("V", "alpha", "theta", "q", "ax", "az"))}
    meas["de"] = de + NOISE["de"] * rng.standard_normal(N)
    meas["thrust"] = T + NOISE["thrust"] * rng.standard_normal(N)
    cols = {"TIME_S": t, "TAS_KT": meas["V"] / KT, "AOA_DEG": meas["alpha"] / DEG, "PITCH_DEG": meas["theta"] / DEG,
            "Q_DPS": meas["q"] / DEG, "NX_G": meas["ax"] / G, "NZ_G": -meas["az"] / G, "ELEV_DEG": meas["de"] / DEG,
            "THRUST_LBF": meas["thrust"] / (LB * G)}
    lines = ["# test point: sp_elevator_3211", '# maneuver_type = "elevator_3211"', "# mach_nominal = 0.40",
             ",".join(cols)]
    lines += [",".join(f"{cols[c][i]:.6f}" for c in cols) for i in range(N)]
    (HERE / "sp_elevator_3211.csv").write_text("\n".join(lines) + "\n")
    V, a = float(Y[0, 0]), float(Y[0, 1])
    truth = {"model": TRUTH, "axes": {"force": "lift_drag", "moment": "stability"},
             "initial_state": {"V": float(Y[0, 0]), "alpha": float(a), "theta": float(Y[0, 2]), "q": 0.0},
             "trim": {"de": de0, "thrust": T0}, "density": RHO, "noise": NOISE,
             "notes": "linear aero model, constant density, thrust along a line tilted 3 deg nose up"}
    (HERE / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    print(f"trim: alpha {a / DEG:.3f} deg, de {de0 / DEG:.3f} deg, thrust {T0:.0f} N; V {V:.2f} m/s")


if __name__ == "__main__":
    main()
