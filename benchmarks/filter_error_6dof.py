"""Benchmark: one maneuver in turbulence fitted through the 6-DOF simulation by output error and
by filter error, in the same process.

The record is simulated by aerofit.sim with the linear truth model of
``tests/estimate/test_output_error.py`` (a generic business jet at 150 m/s, 3000 m): rudder and
aileron doublets with the lateral outputs β p r φ a_y (``--axis lat``), or an elevator doublet
with α q θ a_z (``--axis lon``), through a gust of σ ``--sigma`` m/s injected as the air mass's
motion, either a first-order Gauss–Markov process with the estimator's default time constant
(``--gust markov``: the filter's gust model is the truth's) or Dryden turbulence, all three
components (``--gust dryden``; ``dryden-one``: only the axis's own component), with
white measurement noise.  The fits start from derivatives off the truth and do not know the
gusts; each method fits ``--repeat`` times (the median time is printed).

Printed: the median times, their ratio (target: filter error within 5× output error), the
passes, filter runs and iterations, the estimated gust intensity, and each estimate against the
truth in units of its standard error.  Usage::

    python benchmarks/filter_error_6dof.py [--axis lat|lon] [--gust markov|dryden] [--seed 0]
        [--gust-model dryden|first-order] [--filter-gain steady|time-varying] [--T 30] [--dt 0.02]
        [--repeat 3]
    python benchmarks/filter_error_6dof.py --db DIR/aerofit-db [--maneuver B2-07-rudder_3211]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "estimate"))

from test_output_error import AIRCRAFT, LAT_CONTROLS, LON_CONTROLS, TRUTH, linear_model, make_maneuver  # noqa: E402

from aerofit.aircraft import Aircraft  # noqa: E402
from aerofit.estimate.output_error.estimator import Correction, OutputErrorEstimator  # noqa: E402
from aerofit.records import Maneuver, TimeHistory  # noqa: E402

V0, H0, L_GUST = 150.0, 3000.0, 533.4
AXES = {
    "lat": {"outputs": ["beta", "p", "r", "phi", "ay"], "controls": LAT_CONTROLS, "gust": 1,
            "noise": {"beta": 5e-4, "p": 5e-4, "r": 3e-4, "phi": 5e-4, "ay": 0.02},
            "params": ("Cn_beta", "Cn_r", "Cn_dr", "Cl_beta", "Cl_p", "Cl_da")},
    "lon": {"outputs": ["alpha", "q", "theta", "az"], "controls": LON_CONTROLS, "gust": 2,
            "noise": {"alpha": 5e-4, "q": 5e-4, "theta": 5e-4, "az": 0.05},
            "params": ("CL_alpha", "Cm_alpha", "Cm_q", "Cm_de")},
}


def gust(kind: str, component: int, sigma: float, seed: int):
    """The air mass's NED velocity (n, 3) of the benchmark's turbulence."""
    def wind(t: np.ndarray) -> np.ndarray:
        if kind.startswith("dryden"):
            from aerofit.sim.turbulence import Dryden, dryden_gusts

            W = np.asarray(dryden_gusts(t, V0, H0, Dryden(intensity=sigma, seed=seed)), float)
            if kind == "dryden-one":  # only the component the axis sees
                W[:, [c for c in range(3) if c != component]] = 0.0
            return W
        rng = np.random.default_rng(seed)
        d = math.exp(-(t[1] - t[0]) * V0 / L_GUST)
        v = np.empty(t.size)
        v[0] = sigma * rng.standard_normal()
        for k in range(1, t.size):
            v[k] = d * v[k - 1] + sigma * math.sqrt(1 - d * d) * rng.standard_normal()
        W = np.zeros((t.size, 3))
        W[:, component] = v
        return W
    return wind


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--axis", choices=tuple(AXES), default="lat")
    ap.add_argument("--gust", choices=("markov", "dryden", "dryden-one"), default="markov")
    ap.add_argument("--sigma", type=float, default=0.8)
    ap.add_argument("--gust-model", choices=("dryden", "first-order"), default="dryden",
                    help="the filter's gust states (default dryden)")
    ap.add_argument("--filter-gain", choices=("steady", "time-varying"), default="steady",
                    help="the filter's gain (default steady)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--T", type=float, default=30.0)
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--db", type=Path, help="instead: a maneuver of a demo database (DIR/aerofit-db), fitted as the "
                                            "pipeline's output-error stage fits it (Cn_beta, Cn_rs, Cn_dr of s3b-demo-ee)")
    ap.add_argument("--maneuver", default="B2-07-rudder_3211", help="with --db: the maneuver")
    a = ap.parse_args()
    if a.db is not None:
        campaign_maneuver(a)
        return
    cfg = AXES[a.axis]
    ac = Aircraft.from_dict(AIRCRAFT)
    man = make_maneuver(linear_model(), ac, cfg["controls"], cfg["outputs"], mid="bench", V=V0, h=H0, T=a.T, dt=a.dt,
                        noise=cfg["noise"], seed=100 + a.seed, mach=0.45,
                        wind=gust(a.gust, cfg["gust"], a.sigma, a.seed))
    data = dict(man.data.channels)
    for c in ("wind_n", "wind_e", "wind_d"):
        data.pop(c)
    man = Maneuver(man.meta, TimeHistory(man.data.t, data, name="bench"))
    truth = np.array([TRUTH[p][2] for p in cfg["params"]])
    start = linear_model({p: 0.8 * TRUTH[p][2] for p in cfg["params"]}, name="start")
    print(f"{a.axis} record, {a.T:g} s at {1 / a.dt:g} Hz, {a.gust} gust sigma {a.sigma} m/s (seed {a.seed}); "
          f"{len(cfg['params'])} parameters from 80 % of the truth; the filter's gust model {a.gust_model}")
    times: dict[str, list[float]] = {}
    results = {}
    for method in ("output-error", "filter-error"):
        est = OutputErrorEstimator([Correction(p) for p in cfg["params"]], cfg["outputs"], solver="gauss-newton",
                                   method=method, gust_model=a.gust_model,  # type: ignore[arg-type]
                                   filter_gain=a.filter_gain if method == "filter-error" else "steady")
        est.fit(start, [man], ac)  # warm-up: compiled kernels, caches
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = est.fit(start, [man], ac)
            times.setdefault(method, []).append(time.perf_counter() - t0)
        results[method] = res
    for method, res in results.items():
        z = (res.base + res.increment - truth) / res.std
        extra = ""
        if res.filter_error:
            fe = res.filter_error
            extra = (f", {len(fe['passes'])} passes, process noise "
                     + ", ".join(f"{k} {v['value']:.3f}±{v['std']:.3f}" for k, v in fe["process_noise"].items()))
        print(f"{method:13s} median {statistics.median(times[method]):7.2f} s  {res.status}, "
              f"{res.iterations} iterations, {res.n_trajectories} trajectories{extra}")
        print("   (value - truth)/std: " + ", ".join(f"{p} {v:+.1f}" for p, v in zip(cfg["params"], z, strict=True)))
    ratio = statistics.median(times["filter-error"]) / statistics.median(times["output-error"])
    print(f"filter error / output error time: {ratio:.1f}x (target <= 5x)")


def campaign_maneuver(a: argparse.Namespace) -> None:
    """One maneuver of a demo database by both methods, as the pipeline's stage sets them up."""
    from aerofit.store.database import Database
    from aerofit.workflow import load_model_record
    from aerofit.workflow.stages.output_error import SIM_OPTIONS

    with Database.open(a.db) as db:
        model = load_model_record(db, "s3b-demo-ee")
        ac = db.aircraft()
        man = db.maneuver(a.maneuver, "reconstruct")
    print(f"{a.maneuver} of {a.db}: {man.data.n} samples, Cn_beta Cn_rs Cn_dr of s3b-demo-ee, {SIM_OPTIONS}")
    times: dict[str, list[float]] = {}
    for method in ("output-error", "filter-error"):
        est = OutputErrorEstimator(["Cn_beta", "Cn_rs", "Cn_dr"], ["beta", "p", "r", "phi", "ay"],
                                   solver="gauss-newton", method=method,  # type: ignore[arg-type]
                                   filter_gain=a.filter_gain if method == "filter-error" else "steady")
        est.fit(model, [man], ac, **SIM_OPTIONS)  # warm-up
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            res = est.fit(model, [man], ac, **SIM_OPTIONS)
            times.setdefault(method, []).append(time.perf_counter() - t0)
        extra = ""
        if res.filter_error:
            extra = ", process noise " + ", ".join(f"{k} {v['value']:.3f}±{v['std']:.3f}"
                                                   for k, v in res.filter_error["process_noise"].items())
        print(f"{method:13s} median {statistics.median(times[method]):7.2f} s  {res.status}{extra}")
        print("   " + ", ".join(f"{n} {v:+.4f}±{sd:.4f}" for n, v, sd in
                                zip(res.parameter_names, res.base + res.increment, res.std_colored, strict=True)))
    ratio = statistics.median(times["filter-error"]) / statistics.median(times["output-error"])
    print(f"filter error / output error time: {ratio:.1f}x (target <= 5x)")


if __name__ == "__main__":
    main()
