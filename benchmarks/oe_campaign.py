"""The paper's directional output-error example on the reference campaign (issue 7 acceptance).

Per lateral-directional maneuver (rudder doublets and 3-2-1-1s by default, every block), the
paper's Eq. (15) increments ΔCn_β, ΔCn_r, ΔCn_δr -- plus the roll-axis ΔCl_β, ΔCl_p, ΔCl_δa
that the same responses need -- are estimated by output error through the 6-DOF: trimmed
(6-DOF trim) to the recorded initial condition, recorded surfaces about the trim, recorded
thrust, V/α/q/θ taken from the measurements (a lateral-directional-only fit), ML cost.  The
corrections are then averaged at each Mach point (paper Fig. 3) and scored:

* truth correction of a maneuver = (truth model's local derivative) − (starting model's local
  derivative), each averaged over the maneuver's true states (``truth/coefficients``);
* per Mach point: |averaged correction − averaged truth correction| <= 2σ (colored-residual σ of
  the weighted mean), and the Cn_β correction rising with Mach.

Input: a campaign processed through ``reconstruct`` (e.g. by benchmarks/ee_campaign.py or
``aerofit run``); the database is only read.  Starting model: a stored model record
(default ``s3b-baseline-oft``; the equation-error model when one is stored).

    .venv/bin/python benchmarks/oe_campaign.py --db DIR --campaign DIR [--start NAME] [--types ...]
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from aerofit.aero.model import AeroModel, compute_variables
from aerofit.estimate import Increment, OutputErrorEstimator, average_by_mach
from aerofit.estimate.increments import load_model_record
from aerofit.store.database import Database

INCREMENTS = [("dCn_beta", "Cn", "beta"), ("dCn_rs", "Cn", "rshat"), ("dCn_dr", "Cn", "dr"),
              ("dCl_beta", "Cl", "beta"), ("dCl_ps", "Cl", "pshat"), ("dCl_da", "Cl", "da")]
EXTRA = [("dCY_beta", "CY", "beta"), ("dCn_ps", "Cn", "pshat"), ("dCn_da", "Cn", "da")]
OUTPUTS = ["beta", "p", "r", "phi", "ay"]


def local_derivative(model: AeroModel, coef: str, variable: str, chans: dict[str, np.ndarray], meta: dict[str, Any],
                     b: float, cbar: float) -> float:
    """∂coef/∂variable of *model*, central differences, averaged over the samples of *chans*."""
    need = set(model.required_variables()) | {variable}
    v = compute_variables(chans, b, cbar, meta, need)
    h = 1e-4
    up, dn = dict(v), dict(v)
    up[variable] = np.asarray(v[variable], float) + h
    dn[variable] = np.asarray(v[variable], float) - h
    return float(np.mean((model.evaluate(up, meta)[coef] - model.evaluate(dn, meta)[coef]) / (2 * h)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", required=True, type=Path)
    ap.add_argument("--campaign", required=True, type=Path, help="campaign folder (with truth/)")
    ap.add_argument("--start", default="s3b-baseline-oft",
                    help="stored starting model record, or 'truth+baseline-cn': the truth model with the baseline's "
                         "Cn_beta (constant 0.112), Cn_rs (x1.31) and Cn_dr (x0.84) -- wrong exactly where the paper's "
                         "equation-error model was (then only the three Cn increments are estimated)")
    ap.add_argument("--types", nargs="+", default=["rudder_doublet", "rudder_3211"])
    ap.add_argument("--blocks", nargs="+", default=None)
    ap.add_argument("--extra", action="store_true", help="also ΔCY_β, ΔCn_p, ΔCn_δa and output biases")
    ap.add_argument("--data", choices=("measured", "truth"), default="measured",
                    help="fit the processed measurements (default) or the true states and controls of the same "
                         "maneuvers (truth/coefficients; isolates output error from the upstream stages)")
    ap.add_argument("--six-dof", action="store_true", help="integrate all states (no measured V, α, q, θ)")
    ap.add_argument("--drop-channels", default="", help="with --data truth: channels left out (comma-separated)")
    args = ap.parse_args()

    import pandas as pd

    truth = AeroModel.from_toml(args.campaign / "truth" / "model.toml")  # the model that flew this campaign
    with Database.open(args.db) as db:
        if args.start == "truth":  # the check of the setup itself: corrections should vanish
            start = truth
        elif args.start == "truth+baseline-cn":
            base = load_model_record(db, "s3b-baseline-oft")
            start = truth.with_terms([base.term(n) for n in ("Cn_beta", "Cn_rs", "Cn_dr")], name="truth+baseline-cn")
        else:
            start = load_model_record(db, args.start)
        ac = db.aircraft()
        recs = [r for r in db.list_maneuvers() if r.meta.maneuver_type in args.types
                and (args.blocks is None or r.meta.block in args.blocks)]
        mans = [db.maneuver(r.id, "reconstruct") for r in sorted(recs, key=lambda r: r.id)]
    b, cbar = ac.geometry.b, ac.geometry.cbar
    terms = INCREMENTS[:3] if args.start in ("truth", "truth+baseline-cn") else INCREMENTS + (EXTRA if args.extra else [])
    incs = [Increment.new_term(n, c, r) for n, c, r in terms]
    est = OutputErrorEstimator(incs, OUTPUTS, cost="ml", max_iterations=40,
                               output_biases=("beta", "p", "r", "ay") if args.extra else ())
    sim: dict[str, Any] = {"trim": "general", "thrust": "recorded", "measured_states": ("V", "alpha", "q", "theta")}
    if args.six_dof:
        sim["measured_states"] = ()
    if args.data == "truth":
        sim["recorded_gusts"] = True  # the truth's turbulence; winds from the per-sample channels
    else:
        sim["calibrated_wind"] = True  # fly in the calibration's wind history, as the pipeline does

    results, truth_corr = [], {}
    t0 = time.perf_counter()
    for man in mans:
        df = pd.read_parquet(args.campaign / "truth" / "coefficients" / f"{man.id}.parquet")
        chans = {c: df[c].to_numpy(float) for c in df.columns}
        meta = man.meta.to_dict()
        if args.data == "truth":
            from aerofit.store.records import Maneuver, TimeHistory

            drop = {"t", "t_rel"} | (set(args.drop_channels.split(",")) if args.drop_channels else set())
            keep = {c: v for c, v in chans.items() if c not in drop}
            man = Maneuver(man.meta, TimeHistory(chans["t_rel"], keep, name=man.id))
        truth_corr[man.id] = {n: local_derivative(truth, c, r, chans, meta, b, cbar)
                              - local_derivative(start, c, r, chans, meta, b, cbar) for n, c, r in terms}
        if args.data == "truth":
            sim["input_options"] = {"wind_ned": np.stack([chans["wind_n"], chans["wind_e"], chans["wind_d"]], axis=1)}
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                res = est.fit(start, [man], ac, **sim)
            except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
                print(f"{man.id}: setup failed: {exc}")
                continue
        results.append(res)
        row = "  ".join(f"{n} {res.increment[k]:+.4f}±{res.std_colored[k]:.4f} (truth {truth_corr[man.id][n]:+.4f})"
                        for k, n in enumerate(res.parameter_names[:3]))
        print(f"{man.id:<28} M {res.mach:.2f} {'ok ' if res.success else 'NOT'} [{res.status}] "
              f"{res.iterations:2d} it {time.perf_counter() - t1:5.1f} s  {row}", flush=True)
        for d in res.divergences[:2]:
            print(f"    diverged: {d}")
    print(f"{len(results)} fits in {time.perf_counter() - t0:.0f} s")
    avg = average_by_mach(results)
    print("\nper Mach point (weighted mean ± σ of the mean, colored residuals; z also with σ scaled by the"
          " Birge ratio of the maneuvers' scatter) vs truth correction:")
    ok_all = True
    within = {n: [0, 0] for n in avg.parameter_names[:3]}  # [with σ, with scaled σ]
    for i, m in enumerate(avg.mach):
        ids = avg.maneuvers[i]
        parts = []
        for k, n in enumerate(avg.parameter_names[:3]):
            tc = float(np.mean([truth_corr[j][n] for j in ids]))
            z = (avg.increment[i, k] - tc) / avg.std[i, k] if avg.std[i, k] > 0 else math.inf
            zs = (avg.increment[i, k] - tc) / avg.std_scaled[i, k] if avg.std_scaled[i, k] > 0 else math.inf
            ok_all &= abs(z) <= 2.0
            within[n][0] += abs(z) <= 2.0
            within[n][1] += abs(zs) <= 2.0
            parts.append(f"{n} {avg.increment[i, k]:+.4f}±{avg.std[i, k]:.4f} (Birge {avg.birge[i, k]:.1f}) "
                         f"truth {tc:+.4f} z {z:+.1f} scaled {zs:+.1f}")
        print(f"  M {m:.2f} ({len(ids)}): " + "  ".join(parts))
    print("within 2σ of truth, of " + str(avg.mach.size) + " Mach points (σ / Birge-scaled σ): "
          + ", ".join(f"{n} {a}/{b}" for n, (a, b) in within.items()))
    k = avg.parameter_names.index("dCn_beta")
    slope = np.polyfit(avg.mach, avg.increment[:, k], 1)[0] if avg.mach.size > 1 else math.nan
    print(f"\nwithin 2σ at every Mach point: {ok_all}; ΔCn_β trend with Mach: {slope:+.4f} per unit Mach "
          f"({'rising' if slope > 0 else 'not rising'})")
    print(f"excluded: {list(avg.excluded)}")


if __name__ == "__main__":
    main()
