"""The paper's directional output-error example on the reference campaign (issue 7 acceptance).

Per lateral-directional maneuver (rudder doublets and 3-2-1-1s by default, every block), the
paper's Eq. (15) increments ΔCn_β, ΔCn_r, ΔCn_δr -- plus the roll-axis ΔCl_β, ΔCl_p, ΔCl_δa
that the same responses need -- are estimated by output error through the 6-DOF: trimmed
(6-DOF trim) to the recorded initial condition, recorded surfaces about the trim, recorded
thrust, V/α/q/θ taken from the measurements (a lateral-directional-only fit), ML cost.  The
corrections are then averaged at each Mach point (paper Fig. 3) and scored:

* truth correction of a maneuver = (truth model's local derivative) − (starting model's local
  derivative), each averaged over the maneuver's true states (``truth/coefficients``);
* a second truth, the *projection*: the truth model minus the starting model over the
  maneuver's true states, regressed (least squares, with a constant) on the increments'
  regressors -- what constant increments can represent of a truth whose structure is richer
  (the truth's Cn has a β|β| term the equation-error structure lacks: the mean local
  derivative and the best constant slope then differ by up to 0.003 in Cn_β).  It is the
  definition benchmarks/ee_campaign.py uses for equation error;
* per Mach point: |averaged correction − averaged truth correction| <= 2σ, σ of the weighted
  mean from the colored-residual σ, scaled by the Birge ratio, and (measured data) with the
  calibration's uncertainty propagated (``std_total``: estimate/oe_calibration.py, shared by
  the maneuvers of a block) and the turbulence the fit does not model (``std_total`` again:
  estimate/oe_turbulence.py, intensity from each fit's residuals, printed beside the campaign's
  truth); and the Cn_β correction rising with Mach.

Input: a campaign processed through ``reconstruct`` (e.g. by benchmarks/ee_campaign.py or
``aerofit run``); the database is only read.  Starting model: a stored model record
(default ``s3b-baseline-oft``; the equation-error model when one is stored).

    .venv/bin/python benchmarks/oe_campaign.py --db DIR --campaign DIR [--start NAME] [--types ...]
        [--method filter-error [--gust-model dryden|first-order]] [--solver gauss-newton]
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
from aerofit.estimate import Correction, OutputErrorEstimator, average_by_mach
from aerofit.estimate.uncertainty.oe_calibration import propagate_calibration
from aerofit.estimate.uncertainty.oe_turbulence import propagate_turbulence
from aerofit.preprocess.compatibility import Calibration
from aerofit.store.database import Database
from aerofit.workflow import load_model_record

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


def projected_corrections(truth: AeroModel, start: AeroModel, terms: list[tuple[str, str, str]],
                          chans: dict[str, np.ndarray], meta: dict[str, Any], b: float, cbar: float) -> dict[str, float]:
    """Per coefficient, (truth − start) over the true states regressed on the increments' regressors."""
    out: dict[str, float] = {}
    for coef in dict.fromkeys(c for _, c, _ in terms):
        mine = [(n, r) for n, c, r in terms if c == coef]
        need = truth.required_variables() | start.required_variables() | {r for _, r in mine}
        v = compute_variables(chans, b, cbar, meta, need)
        d = truth.evaluate(v, meta)[coef] - start.evaluate(v, meta)[coef]
        X = np.column_stack([np.ones_like(d)] + [np.asarray(v[r], float) for _, r in mine])
        sol = np.linalg.lstsq(X, d, rcond=None)[0]
        out.update({n: float(x) for (n, _), x in zip(mine, sol[1:], strict=True)})
    return out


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
    ap.add_argument("--true-gusts", action="store_true",
                    help="with --data measured: also fly the truth's turbulence (gust_u/v/w of truth/coefficients) "
                         "on top of the calibrated wind -- isolates what the unmodelled turbulence does to the fit")
    ap.add_argument("--draws", type=int, default=30, help="gust histories per maneuver for the turbulence σ")
    ap.add_argument("--resolved", action="store_true",
                    help="credit the calibrated wind with following the gusts slower than the calibration's "
                         "wind-spline knots also in their effect on the estimates (propagate_turbulence's "
                         "credit_resolved; the pipeline does not)")
    ap.add_argument("--six-dof", action="store_true", help="integrate all states (no measured V, α, q, θ)")
    ap.add_argument("--drop-channels", default="", help="with --data truth: channels left out (comma-separated)")
    ap.add_argument("--method", choices=("output-error", "filter-error"), default="output-error",
                    help="filter-error: turbulence estimated as process noise (then no turbulence σ is added)")
    ap.add_argument("--gust-model", choices=("dryden", "first-order"), default="dryden")
    ap.add_argument("--solver", choices=("nl2sol", "gauss-newton"), default="nl2sol")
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
        cal_of: dict[str, tuple[Any, Calibration]] = {}
        if args.data == "measured":  # for the propagation of the calibration's uncertainty
            for m in mans:
                rec = db.calibration_for(m.id)
                if rec is not None and rec.payload.get("success"):
                    cal_of[m.id] = (db.maneuver(m.id, "preprocess"), Calibration.from_dict(rec.payload))
    b, cbar = ac.geometry.b, ac.geometry.cbar
    terms = INCREMENTS[:3] if args.start in ("truth", "truth+baseline-cn") else INCREMENTS + (EXTRA if args.extra else [])
    incs = [Correction.new_term(n, c, r) for n, c, r in terms]
    fe = {"method": args.method, "gust_model": args.gust_model} if args.method == "filter-error" else {}
    est = OutputErrorEstimator(incs, OUTPUTS, cost="ml", max_iterations=40, solver=args.solver,
                               output_biases=("beta", "p", "r", "ay") if args.extra else (), **fe)
    sim: dict[str, Any] = {"trim": "general", "thrust": "recorded", "measured_states": ("V", "alpha", "q", "theta")}
    if args.six_dof:
        sim["measured_states"] = ()
    if args.data == "truth":
        sim["recorded_gusts"] = True  # the truth's turbulence; winds from the per-sample channels
    else:
        sim["calibrated_wind"] = True  # fly in the calibration's wind history, as the pipeline does

    results, truth_corr, truth_proj = [], {}, {}
    t0 = time.perf_counter()
    for man in mans:
        df = pd.read_parquet(args.campaign / "truth" / "coefficients" / f"{man.id}.parquet")
        chans = {c: df[c].to_numpy(float) for c in df.columns}
        meta = man.meta.to_dict()
        if args.data == "truth":
            from aerofit.records import Maneuver, TimeHistory

            drop = {"t", "t_rel"} | (set(args.drop_channels.split(",")) if args.drop_channels else set())
            keep = {c: v for c, v in chans.items() if c not in drop}
            man = Maneuver(man.meta, TimeHistory(chans["t_rel"], keep, name=man.id))
        truth_corr[man.id] = {n: local_derivative(truth, c, r, chans, meta, b, cbar)
                              - local_derivative(start, c, r, chans, meta, b, cbar) for n, c, r in terms}
        truth_proj[man.id] = projected_corrections(truth, start, terms, chans, meta, b, cbar)
        if args.data == "truth":
            sim["input_options"] = {"wind_ned": np.stack([chans["wind_n"], chans["wind_e"], chans["wind_d"]], axis=1)}
        elif args.true_gusts:
            from aerofit.records import Maneuver

            sim["recorded_gusts"] = True
            n = man.data.n
            man = Maneuver(man.meta, man.data.with_channels({c: chans[c][:n] for c in ("gust_u", "gust_v", "gust_w")}))
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                res = est.fit(start, [man], ac, **sim)
            except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
                print(f"{man.id}: setup failed: {exc}")
                continue
        t_fit = time.perf_counter() - t1
        t_cal = 0.0
        if man.id in cal_of and res.success:
            t2 = time.perf_counter()
            pre, cal = cal_of[man.id]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = propagate_calibration(est, res, start, man, pre, cal, ac, **sim)
                if not args.true_gusts and not fe:  # the turbulence the fit does not model (from its residuals)
                    spacing = cal.options.get("wind_knot_spacing") if cal.options.get("wind_variation") else None
                    res = propagate_turbulence(est, res, start, man, ac, draws=args.draws, resolved_spacing=spacing,
                                               credit_resolved=args.resolved and spacing is not None, **sim)
            t_cal = time.perf_counter() - t2
        results.append(res)
        if res.turbulence:
            import json

            block = man.meta.block
            tsig = json.loads((args.campaign / "truth" / "winds.json").read_text())["blocks"].get(block, {})
            print(f"    turbulence σ from the residuals {res.turbulence['intensity']:.3f} m/s "
                  f"(truth {tsig.get('turbulence_sigma', math.nan):.3f})")
        if res.filter_error:
            print("    filter error: process noise " + ", ".join(
                f"{k} {v['value']:.3f}±{v['std']:.3f}" for k, v in res.filter_error["process_noise"].items())
                + f", {len(res.filter_error['passes'])} passes")
        row = "  ".join(f"{n} {res.increment[k]:+.4f}±{res.std_colored[k]:.4f}"
                        + (f" cal ±{res.std_calibration[k]:.4f}" if res.calibration else "")
                        + (f" turb ±{res.std_turbulence[k]:.4f}" if res.turbulence else "")
                        + f" (truth {truth_corr[man.id][n]:+.4f}, projection {truth_proj[man.id][n]:+.4f})"
                        for k, n in enumerate(res.parameter_names[:3]))
        print(f"{man.id:<28} M {res.mach:.2f} {'ok ' if res.success else 'NOT'} [{res.status}] "
              f"{res.iterations:2d} it {t_fit:5.1f} s (+{t_cal:.1f} s calibration, turbulence)  {row}", flush=True)
        for d in res.divergences[:2]:
            print(f"    diverged: {d}")
    print(f"{len(results)} fits in {time.perf_counter() - t0:.0f} s")
    avg = average_by_mach(results)
    print("\nper Mach point (weighted mean ± σ of the mean, colored residuals; z also with σ scaled by the"
          " Birge ratio of the maneuvers' scatter) vs truth correction:")
    ok_all = True
    sigmas = {"σ": avg.std, "Birge-scaled σ": avg.std_scaled, "σ total": avg.std_total}
    truths = {"local derivative": truth_corr, "projection": truth_proj}
    within = {(t, s_): {n: 0 for n in avg.parameter_names[:3]} for t in truths for s_ in sigmas}
    for i, m in enumerate(avg.mach):
        ids = avg.maneuvers[i]
        print(f"  M {m:.2f} ({len(ids)}: {', '.join(ids)})")
        for k, n in enumerate(avg.parameter_names[:3]):
            tcs = {t: float(np.mean([tr[j][n] for j in ids])) for t, tr in truths.items()}
            zs = {}
            for t, tc in tcs.items():
                for s_, sig in sigmas.items():
                    z = (avg.increment[i, k] - tc) / sig[i, k] if sig[i, k] > 0 else math.inf
                    zs[(t, s_)] = z
                    within[(t, s_)][n] += bool(abs(z) <= 2.0)
            ok_all &= abs(zs[("projection", "σ total")]) <= 2.0
            print(f"    {n:<9} {avg.increment[i, k]:+.4f} ± {avg.std[i, k]:.4f} (Birge {avg.birge[i, k]:.1f}, "
                  f"total ± {avg.std_total[i, k]:.4f})  truth: local {tcs['local derivative']:+.4f} "
                  f"projection {tcs['projection']:+.4f};  z local/projection: "
                  + " ".join(f"{zs[('local derivative', s_)]:+.1f}/{zs[('projection', s_)]:+.1f}" for s_ in sigmas)
                  + "  (σ, scaled, total)")
    print(f"within 2σ of truth, of {avg.mach.size} Mach points:")
    for (t, s_), counts in within.items():
        print(f"  truth {t:<17} {s_:<19} " + ", ".join(f"{n} {c}/{avg.mach.size}" for n, c in counts.items()))
    k = avg.parameter_names.index("dCn_beta")
    slope = np.polyfit(avg.mach, avg.increment[:, k], 1)[0] if avg.mach.size > 1 else math.nan
    print(f"\nwithin 2σ at every Mach point (projection truth, σ total): {ok_all}; "
          f"ΔCn_β trend with Mach: {slope:+.4f} per unit Mach "
          f"({'rising' if slope > 0 else 'not rising'})")
    print(f"excluded: {list(avg.excluded)}")


if __name__ == "__main__":
    main()
