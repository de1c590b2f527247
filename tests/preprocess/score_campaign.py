"""Scored acceptance of preprocessing, data compatibility and reconstruction on the reference campaign.

Not collected by pytest (generating the campaign takes ~85 s per block on one core); run::

    .venv/bin/python tests/preprocess/score_campaign.py --out /tmp/camp [--seed 0] [--blocks B1 B2] [--json FILE]
        [--method {output-error,filter-error}]

It generates the campaign into ``--out`` unless ``--out/db`` exists already
(:func:`aerofit.campaign.generate.generate_campaign`), then per block: ``preprocess`` every
maneuver (raw revision), ``calibrate`` the block, ``apply_calibration``, ``reconstruct``, and
scores against the truth folder the pipeline never reads:

* sensor errors (``truth/sensors.json``, convention ``measured = scale·true(t − skew) + bias``):
  each estimate against the injected value, as a z-score (error / standard error) and against
  an absolute tolerance;
* airspeed: the campaign has no airspeed bias but a static-source error ``Δp_s = c_ps·q̄``; it is
  scored through the rms of corrected V − true V;
* winds (``truth/winds.json``): the delivery records the GPS/INS ground velocity ``vn ve vd``,
  so with the heading-change turns the block's horizontal wind is observable; each horizontal
  component of the estimate is scored against the block's wind within ``WIND_TOL`` (issue 5:
  0.5 m/s).  The truth is the constant block wind; the turbulence's own mean over the block is
  part of the error;
* coefficients: Theil F of CX CY CZ CL CD Cl Cm Cn against ``truth/coefficients/<id>.parquet``.

``--method filter-error`` calibrates by filter error (:mod:`aerofit.preprocess.compatibility_filter`)
with the pipeline's settings less the wind splines and the instrumented vanes (the gust is the
filter's state instead).

Exit status 0 when every scored criterion passes, else 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

Z_MAX = 3.0
ABS_TOL = {"b_ax": 0.02, "b_ay": 0.02, "b_az": 0.02, "b_p": 2e-4, "b_q": 2e-4, "b_r": 2e-4, "k_alpha": 0.03,
           "b_alpha": 0.004, "k_beta": 0.03, "b_beta": 0.003, "b_phi": 0.003, "b_theta": 0.003, "b_psi": 0.003,
           "tau_alpha_vane": 0.03, "tau_beta_vane": 0.03, "tau_phi": 0.02, "tau_theta": 0.02, "tau_psi": 0.02}
V_RMS_TOL = 0.5  # [m/s] corrected airspeed against truth
WIND_TOL = 0.5  # [m/s] each horizontal wind component against the block's wind
F_MIN = 95.0
COEFFICIENTS = ("CX", "CY", "CZ", "CL", "CD", "Cl", "Cm", "Cn")
ESTIMATE = ("b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "k_alpha", "b_alpha", "k_beta", "b_beta", "b_V", "b_phi",
            "b_theta", "b_psi")
TIME_SKEW = ("alpha_vane", "beta_vane", "phi", "theta", "psi")


def injected(errors: dict[str, Any]) -> dict[str, float]:
    b, s, k = errors["bias"], errors["scale"], errors["skew"]
    return {"b_ax": b["ax"], "b_ay": b["ay"], "b_az": b["az"], "b_p": b["p"], "b_q": b["q"], "b_r": b["r"],
            "k_alpha": s["alpha_vane"] - 1.0, "b_alpha": b["alpha_vane"], "k_beta": s["beta_vane"] - 1.0,
            "b_beta": b["beta_vane"], "b_phi": b["phi"], "b_theta": b["theta"], "b_psi": b["psi"],
            "tau_alpha_vane": k["air_data"], "tau_beta_vane": k["air_data"], "tau_phi": k["attitude"],
            "tau_theta": k["attitude"], "tau_psi": k["attitude"]}


def options_for(method: str) -> dict[str, Any]:
    """The pipeline's calibration settings for *method*: filter error drops the wind splines and the
    instrumental variables (the gust is its state)."""
    from aerofit.pipeline import DEMO_CALIBRATION

    d = dict(DEMO_CALIBRATION)
    if method == "filter-error":
        for k in ("wind_variation", "wind_knot_spacing", "wind_variation_sigma", "instrumented", "instruments",
                  "output_instruments"):
            d.pop(k, None)
    return {**d, "method": method}


def score(root: Path, blocks: list[str] | None, method: str = "output-error") -> dict[str, Any]:
    import pandas as pd

    from aerofit.estimate.statistics import theil
    from aerofit.preprocess import CompatibilityOptions, apply_calibration, calibrate, preprocess
    from aerofit.reconstruct import reconstruct
    from aerofit.store.database import Database

    sens = json.loads((root / "truth" / "sensors.json").read_text())
    winds = json.loads((root / "truth" / "winds.json").read_text())
    from aerofit.workflow.stages.calibrate import inertial_gaps as _inertial_gaps

    # the pipeline's own calibration settings (wind splines, instrumented vanes)
    options = CompatibilityOptions.from_dict(options_for(method))
    assert set(ESTIMATE) <= set(options.estimate) and set(options.time_skew) == set(TIME_SKEW), "scored set changed"
    out: dict[str, Any] = {"blocks": {}, "failures": []}
    with Database.open(root / "db") as db:
        ac = db.aircraft()
        by_block: dict[str, list[str]] = {}
        for mid in db.ids():
            by_block.setdefault(db.maneuver(mid, "raw").meta.block, []).append(mid)
        for blk in sorted(by_block):
            if blocks and blk not in blocks:
                continue
            ids = by_block[blk]
            t0 = time.perf_counter()
            pre = {i: preprocess(db.maneuver(i, "raw"), ac).data for i in ids}
            # as the pipeline does: a maneuver with an unrepaired inertial gap is left out of
            # its block's fit (the kinematic integration needs complete data)
            fitted = [i for i in ids if not _inertial_gaps(pre[i])]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                cal = calibrate([pre[i] for i in fitted], ac, options, block=blk)
            rec: dict[str, Any] = {"maneuvers": ids, "success": cal.success, "message": cal.message,
                                   "seconds_calibrate": time.perf_counter() - t0, "parameters": {}, "theil": {}}
            if not cal.success:
                out["failures"].append(f"{blk}: calibration failed: {cal.message}")
            truth_err = injected(sens["flights"][sens["maneuvers"][ids[0]]["flight"]])
            for k, v in truth_err.items():
                x, s = cal.value(k), cal.std_of(k)
                z = (x - v) / s if s > 0 else float("inf")
                ok = abs(z) <= Z_MAX and abs(x - v) <= ABS_TOL[k]
                rec["parameters"][k] = {"estimate": x, "std": s, "true": v, "z": z, "ok": ok}
                if not ok:
                    out["failures"].append(f"{blk}: {k} = {x:.5g} ± {s:.2g}, injected {v:.5g} (z = {z:.2f})")
            rec["wind_true"] = winds["blocks"][blk]["wind_ned"]
            rec["wind_estimated"] = list(cal.wind)
            rec["wind_note"] = "not observable without ground-velocity channels; held at 0" if "w_n" in cal.held else ""
            for j, comp in enumerate(("w_n", "w_e")):
                dw = rec["wind_estimated"][j] - rec["wind_true"][j]
                if comp in cal.held or abs(dw) > WIND_TOL:
                    out["failures"].append(f"{blk}: wind {comp} = {rec['wind_estimated'][j]:.3f} m/s, block wind "
                                           f"{rec['wind_true'][j]:.3f} (error {dw:+.3f}, tolerance {WIND_TOL})")
            for i in ids:
                th = apply_calibration(pre[i], cal, ac, maneuver_id=i)
                res = reconstruct(th, ac)
                tc = pd.read_parquet(root / "truth" / "coefficients" / f"{i}.parquet")
                v_rms = float(np.sqrt(np.mean((th["V"] - tc["V"].to_numpy()) ** 2)))
                Fs = {k: float(theil(tc[k].to_numpy(), res[k]).F) for k in COEFFICIENTS}
                rec["theil"][i] = {"F": Fs, "V_rms": v_rms}
                if v_rms > V_RMS_TOL:
                    out["failures"].append(f"{i}: corrected V rms error {v_rms:.3f} m/s > {V_RMS_TOL}")
                for k, F in Fs.items():
                    if F < F_MIN:
                        out["failures"].append(f"{i}: Theil F({k}) = {F:.1f} % < {F_MIN}")
            out["blocks"][blk] = rec
    allF = [(F, i, k) for b in out["blocks"].values() for i, r in b["theil"].items() for k, F in r["F"].items()]
    out["worst_theil"] = [{"F": F, "maneuver": i, "coefficient": k} for F, i, k in sorted(allF)[:10]]
    allz = [(abs(p["z"]), b, k) for b, r in out["blocks"].items() for k, p in r["parameters"].items()]
    out["worst_z"] = [{"z": z, "block": b, "parameter": k} for z, b, k in sorted(allz, reverse=True)[:10]]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="campaign folder (generated when it has no db/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--blocks", nargs="+", help="score only these blocks (and generate only these)")
    ap.add_argument("--json", type=Path, help="write the scores here")
    ap.add_argument("--method", choices=("output-error", "filter-error"), default="output-error",
                    help="calibration method (default output-error: the pipeline's own settings)")
    args = ap.parse_args(argv)
    if not (args.out / "db").exists():
        from aerofit.campaign.generate import generate_campaign

        generate_campaign(args.out, seed=args.seed, blocks=args.blocks)
    res = score(args.out, args.blocks, args.method)
    for blk, r in res["blocks"].items():
        print(f"{blk}: calibration {'converged' if r['success'] else 'FAILED'} ({r['seconds_calibrate']:.1f} s)")
        for k, p in r["parameters"].items():
            print(f"  {k:<15} {p['estimate']: .5f} ± {p['std']:.5f}  injected {p['true']: .5f}  z {p['z']: .2f}"
                  f"{'' if p['ok'] else '  FAIL'}")
        print(f"  wind true {np.round(r['wind_true'], 2).tolist()}  estimated {np.round(r['wind_estimated'], 2).tolist()}"
              f"  {r['wind_note']}")
        for i, t in r["theil"].items():
            print(f"  {i:<34} V rms {t['V_rms']:.3f}  " + " ".join(f"{k}:{F:.1f}" for k, F in t["F"].items()))
    print("worst Theil F:", ", ".join(f"{w['maneuver']} {w['coefficient']} {w['F']:.1f}" for w in res["worst_theil"][:5]))
    print("worst |z|:", ", ".join(f"{w['block']} {w['parameter']} {w['z']:.2f}" for w in res["worst_z"][:5]))
    print(f"{len(res['failures'])} failed criteria")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, default=float))
    return 0 if not res["failures"] else 1


if __name__ == "__main__":
    sys.exit(main())
