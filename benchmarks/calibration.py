"""Data-compatibility calibration: SciPy LM (MINPACK QR of the dense Jacobian) against the
normal-equation Levenberg–Marquardt path, on one block of a reference campaign database.

Run once (2 shared cores: nothing else heavy at the same time)::

    .venv/bin/python benchmarks/calibration.py [--db /tmp/demo1/aerofit-db] [--block B1]
        [--baseline-rev 227cae2] [--repeat 1]

Timed in the same process, after a warm-up that compiles the numba kernels:

* ``head``   — the module as it was at ``--baseline-rev`` (SciPy LM, finite-difference
  Jacobian of every column, ``CubicSpline`` skews, convolution per column for the coloured
  residuals), loaded from git; skipped when git or the revision is not available;
* ``scipy``  — today's module with ``solver=scipy_solver`` (same problem code as the fast path:
  analytic output-parameter columns, compiled skew spline, FFT coloured covariance);
* ``normal`` — today's default, :func:`~aerofit.preprocess.compatibility.normal_solver`.

Prints wall and CPU seconds of each, the ratios, and the largest difference of the estimates
(and of their standard errors) between the paths, in units of the reference's standard errors.
Options: the campaign's (tests/preprocess/score_campaign.py); with ``--demo-options`` the demo's
(``aerofit.pipeline.DEMO_CALIBRATION``: wind-deviation splines every 1.5 s, instrumented vanes,
several hundred parameters per block), where ``--no-scipy`` leaves out the dense-QR path and
``--baseline-rev cc1cd25`` times the Jacobian before its stop-17 rewrites.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import time
import types
import warnings
from pathlib import Path
from typing import Any

import numpy as np

ESTIMATE = ("b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "k_alpha", "b_alpha", "k_beta", "b_beta", "b_V", "b_phi",
            "b_theta")
TIME_SKEW = ("alpha_vane", "beta_vane", "phi", "theta")
ROOT = Path(__file__).resolve().parents[1]
MODULE = "src/aerofit/preprocess/compatibility.py"


def load_revision(rev: str) -> types.ModuleType | None:
    """The compatibility module as of git revision *rev*, imported beside today's one."""
    try:
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{MODULE}"], check=True, capture_output=True,
                             text=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"baseline revision {rev!r} not available ({exc}); skipped")
        return None
    name = "aerofit.preprocess._compatibility_baseline"
    spec = importlib.util.spec_from_loader(name, loader=None)
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "aerofit.preprocess"
    sys.modules[name] = mod
    exec(compile(src, f"{rev}:{MODULE}", "exec"), mod.__dict__)
    return mod


def timed(fn: Any, repeat: int) -> tuple[float, float, Any]:
    best_w, best_c, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out = fn()
        best_w = min(best_w, time.perf_counter() - w0)
        best_c = min(best_c, time.process_time() - c0)
    return best_w, best_c, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", type=Path, default=Path("/tmp/demo1/aerofit-db"))
    ap.add_argument("--block", default="B1")
    ap.add_argument("--baseline-rev", default="227cae2", help="git revision of the 'head' baseline ('' to skip)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--demo-options", action="store_true", help="the demo's calibration options (gust treatment)")
    ap.add_argument("--no-scipy", action="store_true", help="skip the SciPy LM path")
    args = ap.parse_args(argv)

    from aerofit.preprocess import compatibility as cm
    from aerofit.store import Database

    with Database.open(args.db) as db:
        ids = [r.id for r in db.list_maneuvers() if r.meta.block == args.block]
        mans = [db.maneuver(i, "preprocess") for i in ids]
        ac = db.aircraft()
    n = sum(m.data.n for m in mans)
    print(f"block {args.block}: {len(mans)} maneuvers, {n} samples")
    base = load_revision(args.baseline_rev) if args.baseline_rev else None

    def options(mod: types.ModuleType, **kw: Any) -> Any:
        if args.demo_options:
            from aerofit.pipeline import DEMO_CALIBRATION

            return mod.CompatibilityOptions.from_dict({**DEMO_CALIBRATION, **kw})
        return mod.CompatibilityOptions(estimate=ESTIMATE, time_skew=TIME_SKEW, input_noise_draws=30, **kw)

    # warm-up: numba kernels compiled (or loaded from cache) outside the timings
    for mod in (cm, base):
        if mod is not None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                mod.calibrate(mans[:1], ac, options(mod, max_nfev=3, noise_iterations=1, input_noise=False))

    runs: dict[str, tuple[float, float, Any]] = {}
    if base is not None:
        runs["head"] = timed(lambda: base.calibrate(mans, ac, options(base), block=args.block), args.repeat)
    if not args.no_scipy:
        runs["scipy"] = timed(lambda: cm.calibrate(mans, ac, options(cm), solver=cm.scipy_solver, block=args.block),
                              args.repeat)
    runs["normal"] = timed(lambda: cm.calibrate(mans, ac, options(cm), block=args.block), args.repeat)

    for k, (w, c, cal) in runs.items():
        print(f"{k:<7} wall {w:7.2f} s  cpu {c:7.2f} s  success {cal.success}  nfev {cal.nfev:5d}  "
              f"cost {cal.cost:.6f}  {cal.message}")
    ref_key = "head" if "head" in runs else "scipy" if "scipy" in runs else "normal"
    ref = runs[ref_key][2]
    for k in runs:
        if k == ref_key:
            continue
        w, c, cal = runs[k]
        print(f"{ref_key}/{k}: wall ratio {runs[ref_key][0] / w:.1f}x, cpu ratio {runs[ref_key][1] / c:.1f}x")
        if not (ref.success and cal.success) or cal.names != ref.names:
            print(f"  {k}: not comparable (success {cal.success}, same names {cal.names == ref.names})")
            continue
        dz = np.abs(cal.values - ref.values) / ref.std
        ds = np.abs(cal.std - ref.std) / ref.std
        sensor = [i for i, nm in enumerate(ref.names) if "[" not in nm]
        i = int(np.argmax(dz))
        print(f"  {k} vs {ref_key}: max |Δestimate|/σ {dz.max():.2e} ({ref.names[i]}; sensor parameters "
              f"{dz[sensor].max():.2e}), max |Δσ|/σ {ds.max():.2e}")
    w, c, cal = runs["normal"]
    print("estimates (normal path):")
    for nm, v, s in zip(cal.names, cal.values, cal.std, strict=True):
        if "[" not in nm:
            print(f"  {nm:<16} {v: .6g} ± {s:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
