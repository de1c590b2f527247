"""A small output-error problem: aerofit vs a plain NumPy Gauss-Newton + RK4 of the same problem.

Problem (the size of the classic business-jet longitudinal case of the literature, on a
synthetic record of our own): 60 s at 10 Hz (601 samples) of a generic 7.5 t twin jet at
120 m/s, 3000 m, flown by two elevator 3-2-1-1 inputs and a thrust step; 11 parameters of the
book's model

    CD = CD_0 + CD_V (V/V0 - 1) + CD_alpha α
    CL = CL_0 + CL_V (V/V0 - 1) + CL_alpha α
    Cm = Cm_0 + Cm_V (V/V0 - 1) + Cm_alpha α + Cm_q q c̄/2V + Cm_de δe

(lift and drag in wind axes, thrust measured along body x), 7 outputs V, α, θ, q, q̇, a_x, a_z
with white noise of known σ (seed 1), maximum-likelihood cost (R estimated), started 20 % off.
The "measured" record is integrated by the baseline's own equations with 10 RK4 steps per
sample, so it belongs to neither fitted simulator.  Both fits start from the first recorded
sample.

* aerofit: :func:`aerofit.estimate.fit_output_error` with ``solver="gauss-newton"`` (R
  re-estimated at every iterate), forward-difference sensitivities of all 11 parameters in one
  batched call of the compiled 6-DOF simulator (:mod:`aerofit.sim`, one RK4 step per sample,
  the lateral states left free: the record is symmetric), then the Cramér-Rao and
  colored-residual covariances.
* baseline: what one writes with NumPy alone (about 60 lines below): the same longitudinal
  equations in body axes (u, w, q, θ, h; ISA density), fixed-step RK4 with the inputs
  interpolated linearly, one trajectory at a time, forward-difference sensitivities,
  Gauss-Newton with R updated at every iteration and step halving.

Same optimum: the baseline's parameters are evaluated by aerofit's simulator and cost, and
det R at both estimates is printed with their relative difference (target 1e-6), as are the
parameter differences in standard errors.

Run: ``.venv/bin/python benchmarks/oe_small.py [--repeat 5]`` (prints times, iterations,
simulations, where aerofit's time goes, and the ratio; medians over the repeats).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from aerofit.aero.model import AeroModel, make_term
from aerofit.aircraft import Aircraft
from aerofit.atmosphere import G0, R_AIR
from aerofit.estimate import fit_output_error
from aerofit.records import Maneuver, ManeuverMeta, TimeHistory

S, CBAR, MASS, IYY = 30.0, 2.3, 7500.0, 5.5e4
AIRCRAFT = {
    "name": "generic-twin-jet",
    "geometry": {"S": S, "b": 14.5, "cbar": CBAR, "ref_point": [0.0, 0.0, 0.0]},
    "mass": {"empty_mass": MASS, "empty_cg": [0.0, 0.0, 0.0], "Ixx": 3.0e4, "Iyy": IYY, "Izz": 8.0e4, "Ixz": 0.0},
}
V0, H0, DT, N = 120.0, 3000.0, 0.1, 601
# name: (coefficient, regressor, truth) -- values assumed and plausible for a light twin jet
TRUTH = {
    "CD_0": ("CD", "1", 0.045), "CD_V": ("CD", "V", -0.02), "CD_alpha": ("CD", "alpha", 0.35),
    "CL_0": ("CL", "1", 0.12), "CL_V": ("CL", "V", 0.05), "CL_alpha": ("CL", "alpha", 4.9),
    "Cm_0": ("Cm", "1", 0.03), "Cm_V": ("Cm", "V", 0.01), "Cm_alpha": ("Cm", "alpha", -0.75),
    "Cm_q": ("Cm", "qhat", -18.0), "Cm_de": ("Cm", "de", -1.4),
}
NAMES = list(TRUTH)
OUTPUTS = ["V", "alpha", "theta", "q", "qdot", "ax", "az"]
NOISE = {"V": 0.2, "alpha": 0.0015, "theta": 0.001, "q": 0.001, "qdot": 0.004, "ax": 0.03, "az": 0.08}
EXPR = {"1": "1", "V": f"V/{V0:g} - 1", "alpha": "alpha", "qhat": "qhat", "de": "de"}


def aero_model(theta: np.ndarray, name: str) -> AeroModel:
    terms = [make_term(k, c, EXPR[r], value=float(v)) for (k, (c, r, _)), v in zip(TRUTH.items(), theta, strict=True)]
    return AeroModel(terms, force_axes="lift_drag", moment_axes="body", name=name)


# ------------------------------------------------------------------------------ the baseline
def rho_isa(h: float) -> float:
    T = 288.15 - 0.0065 * h
    return 101325.0 * (T / 288.15) ** (G0 / (R_AIR * 0.0065)) / (R_AIR * T)


def rhs(x: np.ndarray, de: float, thrust: float, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-axis longitudinal equations (flat earth); returns (ẋ, outputs)."""
    u, w, q, theta, h = x
    V = math.hypot(u, w)
    a = math.atan2(w, u)
    qh = q * CBAR / (2.0 * V)
    dv = V / V0 - 1.0
    CD = th[0] + th[1] * dv + th[2] * a
    CL = th[3] + th[4] * dv + th[5] * a
    Cm = th[6] + th[7] * dv + th[8] * a + th[9] * qh + th[10] * de
    qbS = 0.5 * rho_isa(h) * V * V * S
    X = qbS * (-CD * math.cos(a) + CL * math.sin(a)) + thrust
    Z = qbS * (-CD * math.sin(a) - CL * math.cos(a))
    qd = qbS * CBAR * Cm / IYY
    xd = np.array([X / MASS - G0 * math.sin(theta) - q * w, Z / MASS + G0 * math.cos(theta) + q * u, qd, q,
                   u * math.sin(theta) - w * math.cos(theta)])
    return xd, np.array([V, a, theta, q, qd, X / MASS, Z / MASS])


def simulate(th: np.ndarray, x0: np.ndarray, de: np.ndarray, thrust: np.ndarray, sub: int = 1) -> np.ndarray:
    """Fixed-step RK4, inputs linear between samples; outputs at the samples."""
    x = x0.copy()
    Y = np.empty((len(de), len(OUTPUTS)))
    h = DT / sub
    for k in range(len(de)):
        k1 = min(k, len(de) - 2)
        for s in range(sub):
            f0, f1 = s / sub, (s + 0.5) / sub
            f2 = (s + 1.0) / sub
            u0 = (de[k1] + f0 * (de[k1 + 1] - de[k1]), thrust[k1] + f0 * (thrust[k1 + 1] - thrust[k1]))
            u1 = (de[k1] + f1 * (de[k1 + 1] - de[k1]), thrust[k1] + f1 * (thrust[k1 + 1] - thrust[k1]))
            u2 = (de[k1] + f2 * (de[k1 + 1] - de[k1]), thrust[k1] + f2 * (thrust[k1 + 1] - thrust[k1]))
            a1, y = rhs(x, *u0, th)
            if s == 0:
                Y[k] = y
            if k == len(de) - 1:
                break
            a2, _ = rhs(x + 0.5 * h * a1, *u1, th)
            a3, _ = rhs(x + 0.5 * h * a2, *u1, th)
            a4, _ = rhs(x + h * a3, *u2, th)
            x = x + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
    return Y


def baseline_fit(th0: np.ndarray, x0: np.ndarray, de: np.ndarray, thrust: np.ndarray, Z: np.ndarray,
                 max_iter: int = 30) -> dict:
    """Plain Gauss-Newton on the ML cost, R = residual mean square updated at every iteration."""
    th = th0.copy()
    nsim = 1
    Yh = simulate(th, x0, de, thrust)
    E = Z - Yh
    R = np.mean(E ** 2, axis=0)
    cost = 0.5 * len(Z) * np.sum(np.log(R))
    iterations = 0
    while iterations < max_iter:
        iterations += 1
        Sens = np.empty((len(Z), len(OUTPUTS), len(th)))
        for j in range(len(th)):
            dth = th.copy()
            step = 1e-6 * max(abs(th[j]), 1e-2)
            dth[j] += step
            Sens[:, :, j] = (simulate(dth, x0, de, thrust) - Yh) / step
            nsim += 1
        W = 1.0 / R
        M = np.einsum("noi,o,noj->ij", Sens, W, Sens)
        g = np.einsum("noi,o,no->i", Sens, W, E)
        d = np.linalg.solve(M, g)
        for _ in range(10):  # step halving
            th_new = th + d
            Yn = simulate(th_new, x0, de, thrust)
            nsim += 1
            En = Z - Yn
            Rn = np.mean(En ** 2, axis=0)
            cn = 0.5 * len(Z) * np.sum(np.log(Rn))
            if cn <= cost:
                break
            d = d / 2
        sig = np.sqrt(np.diag(np.linalg.inv(M)))
        small = np.max(np.abs(th_new - th) / sig) < 1e-3
        th, Yh, E, R, cost = th_new, Yn, En, Rn, cn
        if small:
            break
    return {"theta": th, "iterations": iterations, "simulations": nsim, "detR": float(np.prod(R))}


# ------------------------------------------------------------------------------ the record
def trim(th: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Level flight at V0, H0: (x0, de0, thrust0)."""
    from scipy.optimize import fsolve

    def f(z: np.ndarray) -> np.ndarray:
        a, de, T = z
        x = np.array([V0 * math.cos(a), V0 * math.sin(a), 0.0, a, H0])
        return rhs(x, de, T, th)[0][[0, 1, 2]] / np.array([1.0, 1.0, 0.1])

    a, de, T = fsolve(f, [0.03, -0.02, 8000.0], xtol=1e-13)
    return np.array([V0 * math.cos(a), V0 * math.sin(a), 0.0, a, H0]), float(de), float(T)


def u3211(t: np.ndarray, t0: float, unit: float, amp: float) -> np.ndarray:
    edges = t0 + unit * np.cumsum([0, 3, 2, 1, 1])
    return sum(sg * amp * ((t > edges[i]) & (t <= edges[i + 1])) for i, sg in enumerate((1, -1, 1, -1)))


def make_record(seed: int = 1) -> tuple[Maneuver, dict]:
    th = np.array([TRUTH[k][2] for k in NAMES])
    x0, de0, T0 = trim(th)
    t = np.arange(N) * DT
    de = de0 + u3211(t, 2.0, 1.0, 0.025) + u3211(t, 32.0, 1.5, -0.02)
    thrust = T0 + 2500.0 * ((t > 16.0) & (t <= 26.0))
    Y = simulate(th, x0, de, thrust, sub=10)
    rng = np.random.default_rng(seed)
    Z = Y + rng.standard_normal(Y.shape) * np.array([NOISE[o] for o in OUTPUTS])
    ch = {o: Z[:, j] for j, o in enumerate(OUTPUTS)}
    ch.update({"de": de, "Fx_T": thrust, "h": np.full(N, H0), "mass": np.full(N, MASS),
               "Ixx": np.full(N, 3.0e4), "Iyy": np.full(N, IYY), "Izz": np.full(N, 8.0e4), "Ixz": np.zeros(N)})
    man = Maneuver(ManeuverMeta("lon3211"), TimeHistory(t, ch, name="lon3211"))
    # the baseline starts from the same first sample as aerofit's trim="none"
    V, a, theta, q = Z[0, 0], Z[0, 1], Z[0, 2], Z[0, 3]
    x0m = np.array([V * math.cos(a), V * math.sin(a), q, theta, H0])
    return man, {"de": de, "thrust": thrust, "Z": Z, "x0": x0m, "truth": th}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    man, rec = make_record()
    aircraft = Aircraft.from_dict(AIRCRAFT)
    th0 = 0.8 * rec["truth"]
    start = aero_model(th0, "start")
    opts = {"trim": "none"}

    def aerofit_fit() -> object:
        return fit_output_error(start, [man], aircraft, estimate=NAMES, outputs=OUTPUTS, cost="ml",
                                solver="gauss-newton", sensitivity="forward", sim_options=opts)

    aerofit_fit()  # compile / load the simulator's cache before timing
    t_a, t_sim, res = [], [], None
    from aerofit.estimate.output_error import _sim

    orig = _sim.AerofitSimProblem.simulate
    spent = [0.0]

    def timed(self, *a, **k):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        try:
            return orig(self, *a, **k)
        finally:
            spent[0] += time.perf_counter() - t0

    _sim.AerofitSimProblem.simulate = timed  # type: ignore[method-assign]
    for _ in range(args.repeat):
        spent[0] = 0.0
        t0 = time.perf_counter()
        res = aerofit_fit()
        t_a.append(time.perf_counter() - t0)
        t_sim.append(spent[0])
    _sim.AerofitSimProblem.simulate = orig  # type: ignore[method-assign]
    t_b, base = [], None
    for _ in range(max(1, min(args.repeat, 3))):
        t0 = time.perf_counter()
        base = baseline_fit(th0, rec["x0"], rec["de"], rec["thrust"], rec["Z"])
        t_b.append(time.perf_counter() - t0)
    assert res is not None and base is not None
    # both optima under aerofit's simulator and cost
    from aerofit.estimate.output_error._sim import AerofitSimProblem

    prob = AerofitSimProblem(aero_model(th0, "check"), [man], aircraft, outputs=OUTPUTS, trim="none")

    def det_r(theta: np.ndarray) -> float:
        y = prob.simulate(theta[None, :], np.array([0]), None).outputs[0]
        return float(np.prod(np.mean((rec["Z"] - y) ** 2, axis=0)))

    d_a, d_b = det_r(np.asarray(res.value)), det_r(base["theta"])
    ta, tb = statistics.median(t_a), statistics.median(t_b)
    print(f"problem: {N} samples, {len(NAMES)} parameters, {len(OUTPUTS)} outputs, ML cost")
    print(f"aerofit  : {ta * 1e3:7.1f} ms median of {len(t_a)}  ({res.iterations} iterations, {res.nfev} simulation "
          f"calls, {res.n_trajectories} trajectories; simulator {statistics.median(t_sim) * 1e3:.1f} ms, "
          f"the rest (sensitivity algebra, line search, covariances, result) "
          f"{(ta - statistics.median(t_sim)) * 1e3:.1f} ms) [{res.status}]")
    print(f"baseline : {tb * 1e3:7.1f} ms median of {len(t_b)}  ({base['iterations']} iterations, "
          f"{base['simulations']} simulations)")
    print(f"ratio    : aerofit is {tb / ta:.1f}x faster")
    print(f"det R    : aerofit {d_a:.6e}, baseline's estimate in aerofit's simulator {d_b:.6e} "
          f"(relative {abs(d_a - d_b) / d_a:.1e}); baseline in its own {base['detR']:.6e}")
    dz = (np.asarray(res.value) - base["theta"]) / np.asarray(res.std)
    print(f"estimates: max |aerofit - baseline| = {np.max(np.abs(dz)):.2g} σ")
    print(f"{'param':10s} {'truth':>9s} {'aerofit':>10s} {'σ':>8s} {'baseline':>10s}")
    for k, tr, v, s, b in zip(NAMES, rec["truth"], res.value, res.std, base["theta"], strict=True):
        print(f"{k:10s} {tr:9.4f} {v:10.4f} {s:8.4f} {b:10.4f}")


if __name__ == "__main__":
    main()
