"""Benchmark of the batched 6-DOF simulator against a ``solve_ivp`` baseline (issue 3).

Work: 200 trajectories of 20 s at 50 Hz (1000 RK4 steps each) of the S-3B-class truth model
(the campaign's term/spline aero model, engine table, α̇ pass), trimmed at 150 m/s, 3000 m and
driven by an elevator doublet and an aileron 3-2-1-1 about trim, each trajectory with its own
perturbed parameter vector (what one output-error Jacobian needs).

* aerofit: one :func:`aerofit.sim.simulate` call, serial (``parallel=False``, one thread) and
  parallel (slices of the batch on ``numba.get_num_threads()`` Python threads; the compiled
  kernel releases the GIL), median wall time of
  ``--repeats`` calls of each, alternating, after a warm-up call (compilation excluded; the
  numba cache is used when present).  The machine may be shared: CPU time per step is printed
  too (for the serial run it is the speed of one core regardless of the load).
* baseline: ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6, atol 1e-9, the usual choice in
  interpreted system-identification codes) on the *same* right-hand side
  (:func:`aerofit.sim.rhs`: the same compiled derivative, called from Python), evaluated at the
  same 1000 sample times.  Only ``--baseline`` trajectories are integrated; the time for 200 is
  extrapolated linearly (trajectories are independent), and the report says so.

Throughput is trajectory-steps per second: trajectories × data steps / wall time.  Usage:
``python benchmarks/sim.py [--trajectories 200] [--repeats 5] [--baseline 3]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "sim"))

from scipy.integrate import solve_ivp  # noqa: E402

from aerofit.campaign import s3b  # noqa: E402
from aerofit.sim import SimModel, TrimCondition, build_inputs, rhs, simulate  # noqa: E402
from aerofit.sim.trim import trim_general  # noqa: E402

DT, T_END = 0.02, 20.0


def setup(n_traj: int, seed: int = 0):
    ac = s3b.aircraft()
    model = SimModel(ac, s3b.truth_model(), engine_model=True)
    t = np.arange(int(round(T_END / DT)) + 1) * DT
    de = np.deg2rad(2.0) * (((t >= 1) & (t < 2)).astype(float) - ((t >= 2) & (t < 3)))
    da = np.deg2rad(3.0) * sum(s * ((t >= a) & (t < b)) for s, a, b in ((1, 6, 9), (-1, 9, 11), (1, 11, 12), (-1, 12, 13)))
    n1 = np.full(t.size, 80.0)
    inp = build_inputs(ac, t=t, channels={"de": de, "da": da, "n1_left": n1, "n1_right": n1}, fuel_mass=2500.0,
                       thrust="engine", initial=TrimCondition(V=150.0, h=3000.0), meta={"flap_deg": 0, "gear": "up"})
    tr = trim_general(model, inp)
    ins = inp.about_trim(tr)
    rng = np.random.default_rng(seed)
    th0 = np.asarray(model.theta0)
    thetas = th0[None, :] * (1.0 + 0.01 * rng.standard_normal((n_traj, th0.size)))
    return model, ins, tr, thetas


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectories", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline", type=int, default=3, help="solve_ivp trajectories actually run")
    args = ap.parse_args()
    B = args.trajectories
    model, ins, tr, thetas = setup(B)
    steps = ins.n - 1

    t0 = time.perf_counter()
    simulate(model, ins, tr.x0, theta=thetas[:2], parallel=False)
    simulate(model, ins, tr.x0, theta=thetas[:4], parallel=True)
    warm = time.perf_counter() - t0
    walls: dict[bool, list[float]] = {False: [], True: []}
    cpus: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(args.repeats):
        for par in (False, True):
            t0, c0 = time.perf_counter(), time.process_time()
            res = simulate(model, ins, tr.x0, theta=thetas, parallel=par)
            walls[par].append(time.perf_counter() - t0)
            cpus[par].append(time.process_time() - c0)
    wall = {par: float(np.median(w)) for par, w in walls.items()}
    cpu = {par: float(np.median(c)) for par, c in cpus.items()}
    rate = {par: B * steps / w for par, w in wall.items()}

    base_walls, nfevs, devs = [], [], []
    for b in range(args.baseline):
        f = rhs(model, ins, theta=thetas[b])
        f(ins.t[0], np.array(tr.x0))  # compiled (or loaded from the cache) outside the timing
        t0 = time.perf_counter()
        sol = solve_ivp(f, (ins.t[0], ins.t[-1]), np.array(tr.x0), method="RK45", rtol=1e-6, atol=1e-9, t_eval=ins.t)
        base_walls.append(time.perf_counter() - t0)
        nfevs.append(sol.nfev)
        devs.append(float(np.max(np.abs(sol.y[10:13].T - res.states[b, :, 10:13]))))
    per_traj = float(np.median(base_walls))
    base_rate = steps / per_traj

    nthreads = __import__("numba").get_num_threads()
    print(f"aerofit.sim batched RK4 vs solve_ivp, S-3B-class truth model, {B} trajectories x {T_END:g} s at "
          f"{1 / DT:g} Hz ({steps} steps each); {os.cpu_count()} CPUs, numba threads = {nthreads}; "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print(f"  warm-up calls {warm:.2f} s; diverged {int(res.diverged.sum())}")
    for par, label in ((False, "serial (1 thread)"), (True, f"parallel ({nthreads} threads)")):
        print(f"  aerofit {label}: median {wall[par]:.3f} s of {args.repeats} "
              f"(all: {', '.join(f'{w:.3f}' for w in walls[par])}); {rate[par]:,.0f} trajectory-steps/s; "
              f"CPU {cpu[par] / (B * steps) * 1e6:.2f} us per step (all threads)")
    print(f"  parallel / serial: {wall[False] / wall[True]:.2f}x; one idle core per thread would give "
          f"{nthreads * B * steps / cpu[False]:,.0f} trajectory-steps/s")
    print(f"  solve_ivp RK45 (rtol 1e-6): {args.baseline} trajectories run, median {per_traj:.3f} s each, "
          f"{int(np.median(nfevs))} rhs calls each; extrapolated to {B}: {per_traj * B:.1f} s")
    print(f"  solve_ivp throughput: {base_rate:,.0f} trajectory-steps/s")
    print(f"  ratio aerofit / solve_ivp: serial {rate[False] / base_rate:,.0f}x, parallel {rate[True] / base_rate:,.0f}x")
    print(f"  max |body-rate difference| RK4 (50 Hz) vs RK45 (rtol 1e-6): {max(devs):.2e} rad/s")


if __name__ == "__main__":
    main()
