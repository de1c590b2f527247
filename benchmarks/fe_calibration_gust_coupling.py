"""Why the filter-error calibration's vane lags come out long in turbulence: the gust's coupling.

The filter-error data compatibility (:mod:`aerofit.preprocess.compatibility_filter`) models the
gust as a wind state the vanes and the pitot see, and the kinematics as driven by the measured
accelerations, taken as exact inputs independent of the gust.  In flight the gust also drives
the aircraft: it changes the lift, the accelerometers read that, and the integrated (inertial)
angle of attack follows the gust a fraction of a second later.  A gust the model takes as
independent of the kinematics is then partly explained by a longer vane lag.  This benchmark
isolates that coupling on the reference campaign.  One block is generated three ways, with the
same sensor errors, noise and dropouts, the same seeds and the same gust series: the campaign's
Dryden vertical component (its intensity and seed per maneuver) as a vertical (NED) wind gust,
one of the calibration's own gust states (the campaign's body-axis u and v gusts are left out):

* ``coupled``: the gust is the air mass's: it drives the aircraft (its aerodynamics, and so
  the accelerometers) and the air data, as in flight;
* ``decoupled``: the aircraft flies in still air, and the air data alone see the gust (the
  vanes' angles and the pitot's Mach number from the air velocity less the gust rotated to body
  axes): exactly the calibration's model, in which the gust is independent of the
  accelerations the kinematics integrate;
* ``still``: no gust anywhere.

Each block is calibrated by filter error with the campaign's settings (``score_campaign.py
--method filter-error``: the pipeline's options less the wind splines and the instrumented
vanes) and its sensor parameters scored against the injected values.  Printed per variant: the
α vane's lag, scale factor and bias, estimate ± σ, injected, z.

    python benchmarks/fe_calibration_gust_coupling.py --out /tmp/coupling [--blocks B1 B2] [--seed 0]

``--profile TAU ...`` holds the α-vane skew at each value on the first block and prints the
filter's negative log-likelihood (everything else estimated again): whether the free fit's
skew is the likelihood's minimum or a local one.

Each variant's campaign goes to ``OUT/<variant>/`` (generated again when it was made with
other settings), its scores to ``OUT/<variant>/scores.json``.  ``--gust-shape markov`` replaces
the Dryden series by a first-order Gauss–Markov one of the same intensity and seed with the
calibration's correlation time: the ``decoupled`` variant is then the filter's model exactly,
spectrum included.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "preprocess"))
import score_campaign  # noqa: E402
from gust_coupling import VARIANTS, generate  # noqa: E402

SHOWN = ("tau_alpha_vane", "k_alpha", "b_alpha", "tau_beta_vane", "k_beta")


def profile(root: Path, block: str, taus: list[float]) -> list[tuple[float, float, bool]]:
    """The block's negative log-likelihood with the α-vane skew held at each of *taus* (every
    other parameter, the gust intensities and the noise estimated again): ``(τ, cost, converged)``."""
    import warnings

    from aerofit.preprocess import CompatibilityOptions, calibrate, preprocess
    from aerofit.store.database import Database
    from aerofit.workflow.stages.calibrate import inertial_gaps

    base = score_campaign.options_for("filter-error")
    base["time_skew"] = [c for c in base["time_skew"] if c != "alpha_vane"]
    with Database.open(root / "db") as db:
        ac = db.aircraft()
        ids = [m for m in db.ids() if db.maneuver(m, "raw").meta.block == block]
        pre = [p for p in (preprocess(db.maneuver(i, "raw"), ac).data for i in ids) if not inertial_gaps(p)]
    out = []
    for tau in taus:
        opts = CompatibilityOptions.from_dict({**base, "fixed": {"tau_alpha_vane": tau}})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal = calibrate(pre, ac, opts, block=block)
        out.append((tau, float(cal.cost), bool(cal.success)))
        print(f"  {block} τ_α held at {tau:.3f} s: cost {cal.cost:.1f}{'' if cal.success else ' (not converged)'}",
              flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--blocks", nargs="+", default=["B1"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    ap.add_argument("--gust-shape", choices=("dryden", "markov"), default="dryden",
                    help="the gust series: the campaign's Dryden vertical component (default), or a "
                         "first-order Gauss-Markov series with the calibration's correlation time")
    ap.add_argument("--gust-components", nargs="+", choices=("w_n", "w_e", "w_d"),
                    help="the calibration's gust states (default: its own, w_n w_e w_d)")
    ap.add_argument("--profile", nargs="+", type=float, metavar="TAU",
                    help="instead of scoring: the first block's cost with τ_α held at each TAU [s], per variant "
                         "(after the variants' campaigns exist)")
    args = ap.parse_args(argv)
    if args.gust_components:
        base = score_campaign.options_for
        score_campaign.options_for = lambda method: {**base(method), "gust_components": list(args.gust_components)}
    if args.profile:
        for v in args.variants:
            print(v)
            prof = profile(args.out / v, args.blocks[0], args.profile)
            best = min(prof, key=lambda r: r[1])
            print(f"  lowest at τ_α = {best[0]:.3f} s")
        return 0
    for v in args.variants:
        root = args.out / v
        t0 = time.perf_counter()
        stamp = {"gust_shape": args.gust_shape, "seed": args.seed, "blocks": args.blocks}
        if not (root / "stamp.json").exists() or json.loads((root / "stamp.json").read_text()) != stamp:
            shutil.rmtree(root, ignore_errors=True)  # generated for other settings (or not at all)
            generate(root, v, args.seed, args.blocks, args.gust_shape)
            (root / "stamp.json").write_text(json.dumps(stamp))
        res = score_campaign.score(root, args.blocks, "filter-error")
        res["gust_components"] = args.gust_components
        (root / "scores.json").write_text(json.dumps(res, indent=1, default=float))
        print(f"{v} ({time.perf_counter() - t0:.0f} s)")
    print(f"\n{'block':<6}{'parameter':<16}" + "".join(f"{v:>34}" for v in VARIANTS if (args.out / v / "scores.json").exists()))
    found = {v: json.loads((args.out / v / "scores.json").read_text()) for v in VARIANTS
             if (args.out / v / "scores.json").exists()}
    blocks = sorted({b for r in found.values() for b in r["blocks"]})
    for b in blocks:
        for k in SHOWN:
            cells = []
            for r in found.values():
                p = r["blocks"].get(b, {}).get("parameters", {}).get(k)
                cells.append(f"{p['estimate']:+.4f} ± {p['std']:.4f} z {p['z']:+6.1f}" if p else "")
            true = next((r["blocks"][b]["parameters"][k]["true"] for r in found.values() if b in r["blocks"]), float("nan"))
            print(f"{b:<6}{k:<16}" + "".join(f"{c:>34}" for c in cells) + f"   injected {true:+.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
