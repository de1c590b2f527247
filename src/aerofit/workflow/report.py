"""The customer report of a pipeline run, built from what the database holds.

Everything comes from the stored results, so ``aerofit report`` after ``aerofit run`` rebuilds
the same file without recomputing anything but what it draws: the validation time histories
(every validated maneuver flown again with the stored models, so the report shows exactly the
models in the database; in a pipeline, the report stage draws the flights the validate stage
has just made instead) and the derivatives of the stored models against angle of attack.

Which results: the newest successful run of each stage of ``aerofit run``; and the fits of
``aerofit fit-ee`` / ``fit-oe`` (runs of stage ``fit-ee`` / ``fit-oe``), so a database worked
on by hand reports its fits too.  Of several equation-error fits of one group and coefficient
the newest is shown; of several ``fit-oe`` runs on one group, the newest.

The first section answers "is the new model better, where, and how sure are we": validation
scores per axis and set, qualification checks, the largest changes to the baseline with their
σ, and what was left out and why.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import numformat as nf
from ..errors import AerofitError, NotFoundError

DEG = 180.0 / np.pi
_SCALES = {"alpha": (DEG, "deg"), "beta": (DEG, "deg"), "theta": (DEG, "deg"), "phi": (DEG, "deg"),
           "p": (DEG, "deg/s"), "q": (DEG, "deg/s"), "r": (DEG, "deg/s"), "az": (1 / 9.80665, "g"),
           "ay": (1 / 9.80665, "g"), "V": (1.0, "m/s")}
COEFFICIENT_ORDER = ("CL", "CD", "CX", "CZ", "Cm", "CY", "Cl", "Cn")
STAGE_LABELS = {"ingest": "import", "preprocess": "preprocessing", "calibrate": "calibration",
                "reconstruct": "reconstruction", "equation_error": "equation error", "output_error": "output error",
                "blend": "blend", "validate": "validation"}
FIRST_PAGE_CHANGES = 8  # rows of the largest changes on the first page
FIRST_PAGE_LEFT_OUT = 6  # items of the left-out list on the first page (all of them below it)


def _latest(db: Any, stage: str) -> tuple[str, dict[str, Any]] | None:
    for run in reversed(db.runs(stage)):
        if run.status == "ok":
            try:
                return run.id, db.load_result(run.id, "summary")
            except NotFoundError:
                continue
    return None


def _num(x: Any, digits: int = 4) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return "–" if not math.isfinite(x) else f"{x:.{digits}g}"
    return str(x)


def _fixed(x: Any, decimals: int) -> str:
    """A fraction or percentage to fixed decimals (a Theil proportion of 1e-26 reads 0.000)."""
    return f"{x:.{decimals}f}" if _finite(x) else "–"


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


# ---- what the database holds ----------------------------------------------------------------
@dataclass(frozen=True)
class _Fit:
    """One stored equation-error fit: a coefficient on an analysis group, and the run that made it."""

    run_id: str
    stage: str  # "equation_error" (aerofit run) or "fit-ee"
    group: str
    coefficient: str
    result: dict[str, Any]

    @property
    def source(self) -> str:
        return "aerofit run" if self.stage == "equation_error" else "fit-ee"


def _ee_fits(db: Any) -> tuple[dict[tuple[str, str], _Fit], tuple[str, dict[str, Any]] | None]:
    """The newest fit per (group, coefficient) over the equation-error stage's newest successful
    run and every successful ``fit-ee`` run; and that stage run (id, summary)."""
    stage = _latest(db, "equation_error")
    runs = [r for r in db.runs("equation_error") if stage and r.id == stage[0]]
    runs += [r for r in db.runs("fit-ee") if r.status == "ok"]
    fits: dict[tuple[str, str], _Fit] = {}
    for run in sorted(runs, key=lambda r: r.started_at):
        for rec in db.results(run_id=run.id):
            parts = rec.key.split("/")
            if len(parts) == 3 and parts[0] == "equation_error":
                fits[(parts[1], parts[2])] = _Fit(run.id, run.stage, parts[1], parts[2], db.load_result(run.id, rec.key))
    return fits, stage


def _run_model(db: Any, run_id: str, cache: dict[str, Any]) -> Any:
    """The AeroModel a run stored (its newest version of a model record), or None."""
    if run_id not in cache:
        from ..aero.model import AeroModel

        cache[run_id] = None
        for name, newest in db.models().items():
            for v in range(newest, 0, -1):
                rec = db.model_record(name, v)
                if rec.run_id == run_id:
                    payload = rec.payload
                    doc = payload["model"] if "model" in payload and "coefficient" not in payload else payload
                    cache[run_id] = AeroModel.from_dict(doc, where=f"stored model {name}@{v}")
                    return cache[run_id]
    return cache[run_id]


@dataclass
class _OESource:
    """The output-error fits of one run: the stage's, or a ``fit-oe`` run's on one group."""

    run_id: str
    stage: str
    label: str
    fits: dict[str, dict[str, Any]] = field(default_factory=dict)  # fit label -> result JSON
    mach_average: dict[str, Any] | None = None
    failures: list[str] = field(default_factory=list)


def _mach_points(avg: Mapping[str, Any] | None, members: set[str]) -> dict[str, Any] | None:
    """The Mach points of a stored Mach average (``MachAverage.to_dict``) whose maneuvers include
    one of *members*: the corrections that apply to a group's maneuvers (averaged, as stored, over
    every maneuver of the point).  None where none does."""
    if not avg or not avg.get("mach"):
        return None
    mans = avg.get("maneuvers")
    if not mans:
        return dict(avg)
    keep = [i for i, ms in enumerate(mans) if members & set(ms)]
    if not keep:
        return None
    def pick(v: Any) -> Any:
        return [v[i] for i in keep] if isinstance(v, list) and len(v) == len(avg["mach"]) else v
    out = {k: pick(v) for k, v in avg.items() if k not in ("parameters", "excluded")}
    out["parameters"] = {n: {k: pick(v) for k, v in p.items()} for n, p in avg.get("parameters", {}).items()}
    out["excluded"] = [e for e in avg.get("excluded", []) if str(e).partition(":")[0] in members]
    return out


def _oe_sources(db: Any, group: str | None = None, members: set[str] | None = None) -> list[_OESource]:
    """The output-error stage's newest successful run, and the newest ``fit-oe`` run per group
    (or maneuver list), oldest first.  With *group*: the stage's fits of the group's maneuvers
    (*members*) and its Mach points that hold one of them, and the ``fit-oe`` runs on *group*."""
    out: list[tuple[str, _OESource]] = []
    stage = _latest(db, "output_error")
    if stage:
        run = db.run(stage[0])
        avg = stage[1].get("mach_average")
        failed = list(stage[1].get("failed", []))
        if members is not None:
            avg = _mach_points(avg, members)
            failed = [f for f in failed if str(f).partition(":")[0] in members]
        src = _OESource(run.id, "output_error", f"aerofit run (run {run.id})", mach_average=avg, failures=failed)
        for mid, r in stage[1].get("maneuvers", {}).items():
            if members is None or mid in members:
                src.fits[mid] = r
        if src.fits or members is None:
            out.append((run.started_at, src))
    newest: dict[str, tuple[str, _OESource]] = {}
    for run in db.runs("fit-oe"):
        if run.status not in ("ok", "partial"):
            continue
        keys = [k.key for k in db.results(run_id=run.id) if k.key.startswith("output_error/")]
        if not keys:
            continue
        target = keys[0].split("/")[1]
        if group is not None and target != group:
            continue
        src = _OESource(run.id, "fit-oe", f"fit-oe on {target} (run {run.id})")
        for k in keys:
            what = k.split("/", 2)[2]
            payload = db.load_result(run.id, k)
            if what == "mach_average":
                src.mach_average = payload
            else:
                src.fits[what] = payload
        if run.status == "partial":
            src.failures.append(f"{src.label}: some maneuvers failed or did not converge")
        newest[target] = (run.started_at, src)
    out += list(newest.values())
    return [s for _, s in sorted(out, key=lambda x: x[0])]


# ---- sections -------------------------------------------------------------------------------
def _campaign_section(db: Any, members: set[str] | None = None, group: str | None = None) -> dict[str, Any]:
    """The maneuvers and analysis groups; with *group*, that group and its maneuvers (*members*) only."""
    recs = [r for r in db.list_maneuvers() if members is None or r.id in members]
    rows = [[r.id, r.meta.maneuver_type, r.meta.configuration, _num(r.meta.mach_nominal, 3),
             _num(r.meta.altitude_nominal, 5), r.meta.block, _num(r.duration, 3)] for r in recs]
    groups = [[g, len(db.group(g)), db.group_description(g)] for g in sorted(db.groups()) if group in (None, g)]
    return {"text": f"{len(recs)} maneuvers in {len(groups)} analysis groups.",
            "tables": [{"title": "Analysis groups", "columns": ["group", "maneuvers", "description"], "rows": groups},
                       {"title": "Maneuvers", "columns": ["id", "type", "configuration", "Mach", "altitude [m]",
                                                          "block", "duration [s]"], "rows": rows}]}


def _calibration_section(db: Any, run_id: str, summary: Mapping[str, Any], members: set[str] | None = None
                         ) -> dict[str, Any]:
    """The calibration per block; with *members* (a group's maneuvers), the blocks holding one of them."""
    if members is not None:
        summary = {**summary, "blocks": {b: r for b, r in summary.get("blocks", {}).items()
                                         if members & set(r.get("maneuvers") or [])}}
    rows = []
    names: list[str] = []
    for r in summary.get("blocks", {}).values():
        for n in r.get("estimates", {}):
            if n not in names and not n.startswith(("x0_", "ic_")) and "[" not in n:
                names.append(n)
    for b, r in summary.get("blocks", {}).items():
        est = r.get("estimates", {})
        rows.append([b, "yes" if r.get("success") else "FAILED"]
                    + [nf.estimate(est[n]["value"], est[n]["std"])[0] if n in est else "–" for n in names])
    tables, figures = _calibration_records(db, run_id, members)
    return {"text": "Sensor errors and winds estimated per block by output error on the kinematic equations "
                    "(flight-path reconstruction); estimates ± Cramér–Rao standard errors (colored-residual corrected).",
            "tables": [{"title": "Calibration per block", "columns": ["block", "converged", *names], "rows": rows},
                       *tables], "figures": figures}


def _calibration_records(db: Any, run_id: str, members: set[str] | None = None
                         ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The calibration records the run stored (``db.calibrations``): per block a table of every
    sensor parameter estimated (value ± σ, its unit), and one compact figure of the blocks'
    sensor estimates ± 2σ, a panel per sensor parameter (the initial states are counted, not
    listed; winds and per-maneuver parameters are in the tables only)."""
    from ..preprocess.compatibility import IC_PARAMETERS, SENSOR_PARAMETERS
    from ..report.figures import estimates_by_block, to_svg

    tables: list[dict[str, Any]] = []
    per: dict[str, dict[str, tuple[float, float]]] = {}  # parameter -> block -> (value, std)
    units: dict[str, str] = {}
    for rec in reversed(db.calibrations(run_id=run_id)):  # oldest first: the blocks in the order fitted
        block = str(rec.block if rec.block is not None else rec.maneuver_id)
        pay = rec.payload
        if members is not None and not members & {*(pay.get("maneuvers") or []), rec.maneuver_id}:
            continue
        rows, n_ic = [], 0
        for n, p in (pay.get("parameters") or {}).items():
            if n.split("[", 1)[0] in IC_PARAMETERS:
                n_ic += 1
                continue
            v, sd = p.get("value"), p.get("std")
            t = abs(v) / sd if _finite(v) and _finite(sd) and sd > 0 else math.nan
            rows.append([n, p.get("unit") or "", nf.estimate(v, sd)[0],
                         f"{t:.0f}" if t >= 100 else f"{t:.1f}" if math.isfinite(t) else "–"])
            if n in SENSOR_PARAMETERS and _finite(v) and pay.get("success"):
                per.setdefault(n, {})[block] = (float(v), float(sd) if _finite(sd) else math.nan)
                units.setdefault(n, p.get("unit") or "")
        state = "converged" if pay.get("success") else "NOT applied: " + str(pay.get("message") or "failed")
        tables.append({"title": f"Calibration of block {block}", "columns": ["parameter", "unit", "estimate ± σ",
                                                                             "|value|/σ"],
                       "rows": rows, "id": f"calibration-{block}",
                       "note": f"{state}; {len(pay.get('maneuvers') or [])} maneuvers"
                               + (f"; {n_ic} initial states also estimated (not listed)" if n_ic else "")
                               + f"; record {rec.id}."})
    figures = []
    if per:
        panels = [{"label": f"{n} [{units[n]}]" if units[n] else n, "blocks": list(b), "value": [x[0] for x in b.values()],
                   "std": [x[1] for x in b.values()]} for n, b in per.items()]
        figures.append({"title": "Sensor calibration per block", "svg": to_svg(estimates_by_block(panels),
                                                                                "calibration estimates per block"),
                        "caption": "each block's estimate ± 2σ (Cramér–Rao, colored-residual corrected) per sensor "
                                   "parameter; blocks whose calibration failed are left out"})
    return tables, figures


def _configuration(maneuvers: Sequence[str], metas: Mapping[str, Mapping[str, Any]]) -> str:
    return ", ".join(sorted({str(metas[m].get("configuration") or "?") for m in maneuvers if m in metas})) or "?"


def _ordered(fits: Mapping[tuple[str, str], _Fit]) -> list[_Fit]:
    """Per coefficient (longitudinal first), the base fits (fewest held terms) before the increments."""
    def key(f: _Fit) -> tuple[int, int, str]:
        c = COEFFICIENT_ORDER.index(f.coefficient) if f.coefficient in COEFFICIENT_ORDER else len(COEFFICIENT_ORDER)
        n_fixed = sum(1 for p in f.result.get("parameters", {}).values() if p.get("fixed"))
        return c, n_fixed, f.group
    return sorted(fits.values(), key=key)


def _estimated(result: Mapping[str, Any]) -> tuple[list[tuple[str, dict[str, Any]]], int, int]:
    """The parameters a fit estimated (free, with data and a standard error), and how many were
    held fixed and how many were free but had no data (other configurations' increments)."""
    unsupported = set(result.get("diagnostics", {}).get("unsupported", []))
    est, n_fixed, n_none = [], 0, 0
    for n, p in result.get("parameters", {}).items():
        if p.get("fixed"):
            n_fixed += 1
        elif n in unsupported or not (_finite(p.get("std")) and p["std"] > 0):
            n_none += 1
        else:
            est.append((n, p))
    return est, n_fixed, n_none


def _fits_section(fits: Sequence[_Fit], metas: Mapping[str, Mapping[str, Any]]
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
    rows, par_tables = [], []
    any_total = False
    for fit in fits:
        r = fit.result
        f = r.get("fit", {})
        config = _configuration(r.get("maneuvers", []), metas)
        rows.append([fit.group, config, fit.coefficient, fit.source, r.get("n_samples"), _fixed(f.get("F"), 2),
                     *(_fixed(f.get(k), 3) for k in ("U", "Ub", "Uv", "Uc")), _fixed(f.get("R2"), 4)])
        est, n_fixed, n_none = _estimated(r)
        total = any(_finite(p.get("std_total")) for _, p in est)  # the calibration's covariance propagated
        any_total = any_total or total
        prow = []
        for n, p in est:
            s = p.get("std_total") if total and _finite(p.get("std_total")) else p["std"]
            cells = nf.estimate(p["value"], p["std"], *([p.get("std_total")] if total else []))
            t = abs(p["value"]) / s if s else math.nan
            prow.append([n, *cells, f"{t:.0f}" if t >= 100 else f"{t:.1f}" if math.isfinite(t) else "–"])
        cols = ["parameter", "estimate ± σ", *(["σ total"] if total else []), "|value|/σ" + (" total" if total else "")]
        folded = []
        if n_fixed:
            folded.append(f"{n_fixed} held fixed (base model or a-priori values)")
        if n_none:
            folded.append(f"{n_none} without data in this group (other configurations' increments, left at zero)")
        par_tables.append({"title": f"{fit.coefficient} — {config} ({fit.group}, {fit.source})", "columns": cols,
                           "rows": prow, "note": ("Folded away: " + "; ".join(folded) + ".") if folded else ""})
    stats = {"text": "Equation error (SVD principal-component regression) per analysis group. Theil statistics: "
                     "F = 100 (1 − U) %; Ub, Uv, Uc the bias, variance and covariance proportions (sum 1). "
                     "Source: aerofit run (the equation_error stage) or aerofit fit-ee.",
             "tables": [{"title": "Fit statistics", "columns": ["group", "configuration", "coefficient", "source",
                                                                "samples", "F %", "U", "Ub", "Uv", "Uc", "R²"],
                         "rows": rows}]}
    text = ("Only what each fit estimated, per coefficient and configuration; each estimate to the second "
            "significant digit of its standard error (corrected for colored residuals)")
    if any_total:
        text += ("; σ total also carries the sensor calibration's covariance (the calibration's error moves "
                 "every estimate of a block the same way)")
    return stats, {"text": text + ".", "tables": par_tables}


def _ee_histories(db: Any, fits: Sequence[_Fit], models: dict[str, Any], aircraft: Any) -> dict[str, Any]:
    """Per fit, the reconstructed coefficient against the stored model's (paper Fig. 2) with the
    residual, on the fit's worst-fitted maneuver (lowest stored per-maneuver F: where a reader
    should look; one figure per fit keeps a campaign's report readable and quick to build):
    recomputed from the stored model and the maneuver's reconstructed revision (the fits store
    statistics, not time histories); the caption gives the stored per-maneuver F and the F of
    what is drawn."""
    from ..estimate.equation_error.increments import group_data
    from ..estimate.statistics import theil
    from ..report.figures import coefficient_fit_small, to_svg

    multiples, skipped = [], []
    loaded: dict[str, Any] = {}
    for fit in fits:
        g, c = fit.group, fit.coefficient
        model = _run_model(db, fit.run_id, models)
        by_man = fit.result.get("fit_by_maneuver") or {}
        if model is None or c not in model.coefficients:
            skipped.append(f"{c} on {g}")
            continue
        try:
            mans = []
            for mid in fit.result.get("maneuvers", []):
                if mid not in loaded:
                    stages = {rv.stage for rv in db.revisions(mid)}
                    loaded[mid] = db.maneuver(mid, "reconstruct" if "reconstruct" in stages else "latest")
                mans.append(loaded[mid])
            data = group_data(mans, model, aircraft, [c], group=g)[c]
        except (AerofitError, KeyError, ValueError):
            skipped.append(f"{c} on {g}")
            continue
        sl = [model.term_slice(t.name) for t in model.terms_of(c)]
        theta = np.concatenate([model.theta[x] for x in sl]) if sl else np.zeros(0)
        banded = _finite((fit.result.get("settings") or {}).get("band_hz"))
        raw_F = [(by_man.get(md.maneuver_id) or {}).get("F") for md in data]
        stored: list[float] = [float(f) if _finite(f) and f is not None else math.inf for f in raw_F]
        order = sorted(range(len(data)), key=lambda k: stored[k])
        worst = [data[k] for k in order[:1]]
        for md in worst:
            X, _ = model.design_matrix(c, md.variables, md.meta)
            t = md.t if md.t is not None else np.arange(md.y.size, dtype=float)
            y = md.y
            if banded:  # drawn as fitted: the coefficient and the model in the fit's band
                from ..estimate.equation_error.regression import band_limit

                band = float((fit.result.get("settings") or {})["band_hz"])
                ok0 = np.isfinite(y) & np.all(np.isfinite(X), axis=1)
                Xb, yb = band_limit(X[ok0], y[ok0], np.asarray(t)[ok0], band)
                X, y, t = Xb, yb, np.asarray(t)[ok0]
            yhat = X @ theta if X.shape[1] else np.zeros(X.shape[0])
            ok = np.isfinite(y) & np.isfinite(yhat)
            drawn = theil(y[ok], yhat[ok]).F if ok.sum() > 2 else math.nan
            stored_F = (by_man.get(md.maneuver_id) or {}).get("F")
            fig = coefficient_fit_small(np.asarray(t), y, yhat, c, title=f"{c}: {md.maneuver_id} ({g})")
            multiples.append({"title": f"{c}: {md.maneuver_id} ({g}, {fit.source})",
                              "svg": to_svg(fig, f"{c} fit {md.maneuver_id} on {g}", tight=False),
                              "caption": f"F stored {_fixed(stored_F, 2)} %, drawn {_fixed(drawn, 2)} %"
                                         + (f"; drawn in the fit's band, below {_fixed(band, 3)} Hz, as fitted"
                                            if banded else "")
                                         + (f"; the lowest F of the fit's {len(data)} maneuvers" if len(data) > 1
                                            else "")})
    text = ("Per fit, on its worst-fitted maneuver: the flight-reconstructed coefficient (black) and the "
            "equation-error model's "
            "(red, dashed), and below them the residual, reconstructed − model (paper Fig. 2).  Redrawn from the "
            "stored model and the maneuver's reconstructed revision; F stored is the fit's per-maneuver Theil F, "
            "F drawn that of the curves shown.")
    if skipped:
        text += " Not drawn (no stored model of the fit, or its data cannot be read): " + ", ".join(skipped) + "."
    return {"text": text, "multiples": multiples} if multiples or skipped else {}


def _flap_section(summary: Mapping[str, Any], keep: set[tuple[str, str]]) -> dict[str, Any]:
    incs = [i for i in summary.get("increments", []) if (i.get("group"), i.get("coefficient")) in keep]
    total = any(_finite(i.get("std_total")) for i in incs)  # the calibration's covariance propagated
    rows = [[i.get("configuration"), i.get("effect"), i.get("term"),
             *nf.estimate(i.get("value"), i.get("std"), *([i.get("std_total")] if total else [])),
             nf.percent(i.get("percent"))] for i in incs]
    cols = ["configuration", "effect", "term", "increment ± σ", *(["σ total"] if total else []), "change"]
    return {"text": "Configuration increments estimated with the cruise base model frozen (paper Eq. 14)"
                    + ("; σ total also carries the calibration of the group's own blocks." if total else "."),
            "tables": [{"title": "Increments", "columns": cols, "rows": rows}]}


def _mach_table(avg: Mapping[str, Any]) -> tuple[list[list[Any]], dict[str, list[float]], dict[str, list[float]], bool]:
    mach = avg.get("mach", [])
    rows, ratios, errors = [], {}, {}
    total = False
    for n, p in avg.get("parameters", {}).items():
        ratios[n] = [np.nan if v is None else v for v in p["ratio"]]
        # error bars: σ with the calibration and turbulence included when the stage propagated them
        tot = p.get("std_total") or [None] * len(mach)
        total = total or any(t is not None for t in tot)
        errors[n] = [np.nan if v is None else v for v in p["ratio_std"]]
        for i, m in enumerate(mach):
            ref = p["reference"][i]
            if tot[i] is not None and ref:
                errors[n][i] = tot[i] / abs(ref)
            ratio, rstd = p["ratio"][i], errors[n][i]
            rows.append([n, _num(m, 3), nf.eng(ref), *nf.estimate(p["increment"][i], p["std"][i], tot[i]),
                         nf.percent(100 * ratio if ratio is not None else None,
                                    100 * rstd if _finite(rstd) else None), p["count"][i]])
    return rows, ratios, errors, total


def _oe_section(sources: Sequence[_OESource], metas: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    from ..report.figures import corrections_vs_mach, to_svg

    tables, figs, texts = [], [], []
    for src in sources:
        n_ok = sum(1 for r in src.fits.values() if r.get("converged", r.get("success")))
        texts.append(f"{src.label}: {n_ok} of {len(src.fits)} fits converged.")
        names = list(dict.fromkeys(n for r in src.fits.values() for n in r.get("parameters", {})))
        total = any(_finite(p.get("std_total")) for r in src.fits.values() for p in r.get("parameters", {}).values())
        rows = []
        for label, r in src.fits.items():
            mach = [m for m in (r.get("mach") or {}).values() if _finite(m)]
            cells = []
            for n in names:
                p = r.get("parameters", {}).get(n)
                if p is None:
                    cells.append("–")
                    continue
                shown = nf.estimate(p.get("value"), p.get("std_colored", p.get("std")), p.get("std_total"))
                cells.append(shown[0] + (f" (σ total {shown[1]})" if _finite(p.get("std_total")) else ""))
            rows.append([label, _num(float(np.mean(mach)), 3) if mach else "–",
                         "yes" if r.get("converged", r.get("success")) else "NO: " + str(r.get("message", "")),
                         *cells])
        if rows:
            tables.append({"title": f"Output-error fits: {src.label}", "columns": ["maneuvers", "Mach", "converged",
                                                                                    *names], "rows": rows,
                           "note": "Corrected values ± σ (colored-residual corrected)"
                                   + ("; σ total adds the calibration and the turbulence the fit does not model."
                                      if total else ".")})
        avg = src.mach_average
        if avg and avg.get("mach"):
            mrows, ratios, errors, mtotal = _mach_table(avg)
            tables.append({"title": f"Corrections per Mach point: {src.label}",
                           "columns": ["parameter", "Mach", "EE value", "correction ± σ", "σ total",
                                       "correction / EE value", "maneuvers"], "rows": mrows})
            if ratios:
                figs.append({"title": f"Output-error corrections vs Mach (paper Fig. 3): {src.label}",
                             "svg": to_svg(corrections_vs_mach(avg["mach"], ratios, errors), "corrections vs Mach"),
                             "caption": "Per-maneuver corrections averaged at each Mach point (1/σ² weights), "
                                        "as a fraction of the equation-error value; bars ±1σ"
                                        + (" total (residuals, calibration and turbulence)." if mtotal else ".")})
    return {"text": " ".join(texts), "tables": tables, "figures": figs}


# ---- derivatives against alpha (paper Fig. 2) and the changes to the baseline -----------------
@dataclass
class _Change:
    """A derivative of the identified model against the baseline's, at one flight condition."""

    coefficient: str
    variable: str
    group: str
    configuration: str
    mach: float
    alpha_deg: float
    baseline: float
    value: float
    std: float
    source: str = "EE"  # equation error, or "OE": output error

    @property
    def relative(self) -> float:
        return (self.value - self.baseline) / abs(self.baseline) if abs(self.baseline) > 1e-12 else math.nan


def _flown_range(db: Any, ids: Sequence[str], cache: dict[str, tuple[float, float, float]]
                 ) -> tuple[float, float, float] | None:
    """Lowest, highest and mean angle of attack [rad] the maneuvers *ids* flew (stored alpha)."""
    lo, hi, tot, n = math.inf, -math.inf, 0.0, 0
    for mid in ids:
        if mid not in cache:
            try:
                a = np.asarray(db.maneuver(mid).data["alpha"], float)
                a = a[np.isfinite(a)]
                cache[mid] = (float(a.min()), float(a.max()), float(a.mean())) if a.size else (math.nan,) * 3
            except (AerofitError, KeyError):
                cache[mid] = (math.nan,) * 3
        a_lo, a_hi, a_mean = cache[mid]
        if math.isfinite(a_mean):
            lo, hi, tot, n = min(lo, a_lo), max(hi, a_hi), tot + a_mean, n + 1
    return (lo, hi, tot / n) if n else None


def _derivatives(db: Any, fits: Sequence[_Fit], baseline: Any, metas: Mapping[str, Mapping[str, Any]],
                 models: dict[str, Any], all_fits: Sequence[_Fit] | None = None,
                 corrections: Sequence[_Correction] = ()) -> tuple[dict[str, Any], list[_Change]]:
    """The derivative figures of *fits*, and the changes to the baseline; the covariances of
    *all_fits* (default *fits*) enter the σ (a group's increment fit with its base fit's).  Where
    *corrections* (output error) act on a derivative at a Mach of the figure, the corrected
    model's derivative is drawn beside the equation-error one, with its σ band where the
    corrections have a σ (:func:`aerofit.report.derivatives.corrected_covariances`)."""
    from ..report.derivatives import (
        FitCovariance,
        corrected_covariances,
        corrected_model,
        derivative,
        derivative_of,
        derivative_std_of,
        design_derivative,
        estimated_variables,
        label,
        nominal_state,
    )
    from ..report.figures import derivatives_vs_alpha, to_svg

    covs = {(f.group, f.coefficient): FitCovariance.from_result(f.result) for f in (all_fits or fits)}
    figs, changes, skipped = [], [], []
    alpha_cache: dict[str, tuple[float, float, float]] = {}
    for fit in fits:
        g, c = fit.group, fit.coefficient
        model = _run_model(db, fit.run_id, models)
        own = covs[(g, c)]
        ids = [m for m in fit.result.get("maneuvers", []) if m in metas]
        if model is None or own is None or c not in model.coefficients or not ids:
            skipped.append(f"{c} on {g}")
            continue
        variables = estimated_variables(model, c, set(own.names))
        machs = sorted({round(float(metas[i]["mach_nominal"]), 2) for i in ids if _finite(metas[i].get("mach_nominal"))})
        flown = _flown_range(db, ids, alpha_cache)
        if not variables:
            continue  # only biases estimated: no derivative
        if not machs or flown is None:
            skipped.append(f"{c} on {g}")
            continue
        # the base fit's covariance acts at every configuration, an increment fit's at its own
        # (its parameters' columns are zero elsewhere); fits sharing a parameter are not added twice
        cov_list, seen = [own], set(own.names)
        for (g2, c2), cv in covs.items():
            if c2 == c and g2 != g and cv is not None and not seen & set(cv.names):
                cov_list.append(cv)
                seen |= set(cv.names)
        meta = metas[ids[0]]
        config = _configuration(ids, metas)
        lo, hi, mean = flown
        grid = np.linspace(lo - np.deg2rad(1.0), hi + np.deg2rad(1.0), 41)
        with_base = (baseline is not None and c in baseline.coefficients
                     and (baseline.force_axes, baseline.moment_axes) == (model.force_axes, model.moment_axes))
        corrected: dict[float, tuple[Any, list[Any], list[_Correction]]] = {}
        for m in machs:
            here = _corrections_at(corrections, model, c, m, config)
            if here:
                corrected[m] = (corrected_model(model, {k.parameter: k.increment for k in here}),
                                corrected_covariances(cov_list, {k.parameter: k.std for k in here}), here)
        panels = []
        oe_drawn: dict[float, list[str]] = {}
        for v in variables:
            curves: list[dict[str, Any]] = []
            for m in machs:
                st = nominal_state(grid, m, meta)
                dX, names = design_derivative(model, c, v, st, meta)  # one for the value, its σ and OE's
                value = derivative_of(model, c, dX, names)
                oe = None
                if m in corrected:
                    cm, ccov, _ = corrected[m]
                    ov = derivative_of(cm, c, dX, names)
                    if not np.allclose(ov, value, rtol=0, atol=1e-12 * max(1.0, float(np.max(np.abs(value))))):
                        oe = {"value": ov, "std": derivative_std_of(dX, names, ccov)}
                        oe_drawn.setdefault(m, []).append(label(c, v))
                curves.append({"mach": m, "value": value, "std": derivative_std_of(dX, names, cov_list),
                               "baseline": derivative(baseline, c, v, st, meta) if with_base else None, "oe": oe})
                if with_base:
                    at = nominal_state(np.array([mean]), m, meta)
                    dXa, na = design_derivative(model, c, v, at, meta)
                    changes.append(_Change(c, v, g, config, m, mean * DEG, float(derivative(baseline, c, v, at, meta)[0]),
                                           float(derivative_of(model, c, dXa, na)[0]),
                                           float(derivative_std_of(dXa, na, cov_list)[0])))
            if all(np.allclose(cv["value"], 0) and (cv["baseline"] is None or np.allclose(cv["baseline"], 0))
                   for cv in curves):
                continue  # e.g. the slope of a term even in its variable, at zero
            panels.append({"label": label(c, v), "alpha_deg": grid * DEG, "curves": curves})
        if not panels:
            continue
        figs.append({"title": f"{c}, {config} ({g})",
                     "svg": to_svg(derivatives_vs_alpha(panels, f"{c} — {config} ({g})"), f"{c} derivatives on {g}"),
                     "caption": f"Mach {', '.join(f'{m:.2f}' for m in machs)}"
                                + ("" if with_base else "; no baseline curve: the baseline model uses other axes")
                                + _oe_caption(oe_drawn, corrected)})
    text = ("Each estimated derivative ∂C/∂x of the equation-error model against angle of attack over the range "
            "flown (±1°), at each Mach of the group, per rad or per unit of the nondimensional rate; at the nominal "
            "state (the other inputs zero, the configuration's flap and gear).  Bands ±2σ from the fits' covariance "
            "(scaled to σ total where the calibration was propagated; a configuration's increment fit and the base "
            "fit taken as independent); dashed: the baseline model (paper Fig. 2).  Dash-dot, where output error corrected "
            "the model at that Mach: the corrected model's derivative, its band (hatched) ±2σ with the correction's σ "
            "(σ total where propagated) in place of the corrected parameters' equation-error σ.")
    if skipped:
        text += (" Not drawn (no stored model of the fit, no covariance, no Mach number or no angle of attack): "
                 + ", ".join(skipped) + ".")
    return ({"text": text, "flow": figs} if figs or skipped else {}), changes


@dataclass(frozen=True)
class _Correction:
    """An output-error correction of one parameter at one Mach point of a stored Mach average."""

    parameter: str
    mach: float
    configurations: frozenset[str]  # of the maneuvers averaged at the point
    increment: float
    std: float  # σ total where propagated, else σ (NaN: none)
    source: str  # the source's label


def _oe_corrections(sources: Sequence[_OESource], metas: Mapping[str, Mapping[str, Any]]) -> list[_Correction]:
    """The finite corrections of the sources' Mach averages; of several sources' for one parameter,
    Mach point and set of configurations, the newest (*sources* come oldest first)."""
    out: dict[tuple[str, float, frozenset[str]], _Correction] = {}
    for src in sources:
        avg = src.mach_average or {}
        mach = avg.get("mach") or []
        mans = avg.get("maneuvers") or []
        for n, p in avg.get("parameters", {}).items():
            tots = p.get("std_total") or [None] * len(mach)
            for i, m in enumerate(mach):
                inc = p["increment"][i]
                if not (_finite(inc) and _finite(m)):
                    continue
                std = tots[i] if _finite(tots[i]) else p["std"][i]
                configs = frozenset(str(metas[x].get("configuration")) for x in (mans[i] if i < len(mans) else [])
                                    if x in metas)
                out[(n, round(float(m), 2), configs)] = _Correction(n, float(m), configs, float(inc),
                                                                    float(std) if _finite(std) else math.nan,
                                                                    src.label)
    return list(out.values())


def _corrections_at(corrections: Sequence[_Correction], model: Any, coefficient: str, mach: float,
                    configuration: str) -> list[_Correction]:
    """The corrections of *model*'s parameters of *coefficient* at *mach* (to 0.015) that were
    estimated on maneuvers of *configuration*."""
    names = set(model.parameters_of(coefficient))
    return [k for k in corrections if k.parameter in names and abs(k.mach - mach) < 0.015
            and configuration in k.configurations]


def _oe_caption(drawn: Mapping[float, list[str]], corrected: Mapping[float, tuple[Any, Any, list[_Correction]]]
                ) -> str:
    """"; dash-dot: ... corrected by output error at M ... (source)", the Mach points of one list
    of derivatives and sources together."""
    by: dict[tuple[tuple[str, ...], tuple[str, ...]], list[float]] = {}
    for m in sorted(drawn):
        by.setdefault((tuple(drawn[m]), tuple(sorted({k.source for k in corrected[m][2]}))), []).append(m)
    return "".join(f"; dash-dot: {', '.join(d)} corrected by output error at M {', '.join(f'{m:.2f}' for m in ms)} "
                   f"({'; '.join(src)})" for (d, src), ms in by.items())


def _apply_oe(changes: list[_Change], sources: Sequence[_OESource], db: Any, models: dict[str, Any],
              corrections: Sequence[_Correction], ee_model: Any) -> None:
    """Where output error corrected a derivative at a Mach point (a term linear in one variable),
    the change reads the corrected value with the correction's σ (σ total where propagated)."""
    oe_models = [_run_model(db, src.run_id, models) for src in sources]
    for k in corrections:
        term = None
        for mod in (ee_model, *oe_models):
            if mod is not None and k.parameter in {t.name for t in mod.terms}:
                term = mod.term(k.parameter)
                break
        if term is None:
            continue
        for ch in changes:
            if (ch.coefficient == term.coefficient and ch.variable == term.regressor.strip()
                    and abs(ch.mach - k.mach) < 0.015 and ch.configuration in k.configurations):
                ch.value += k.increment
                ch.std = k.std
                ch.source = "OE"


def _largest_changes(changes: Sequence[_Change]) -> list[list[Any]]:
    from ..report.derivatives import label

    ranked = sorted((c for c in changes if math.isfinite(c.relative)), key=lambda c: -abs(c.relative))
    rows = []
    for c in ranked[:FIRST_PAGE_CHANGES]:
        z = abs(c.value - c.baseline) / c.std if _finite(c.std) and c.std > 0 else math.nan
        rows.append([label(c.coefficient, c.variable), f"{c.configuration} M {c.mach:.2f} α {c.alpha_deg:.1f}°",
                     nf.eng(c.baseline), nf.estimate(c.value, c.std)[0],
                     nf.percent(100 * c.relative, 100 * c.std / abs(c.baseline) if _finite(c.std) else None),
                     f"{z:.0f}σ" if math.isfinite(z) else "–", c.source])
    return rows


# ---- validation ------------------------------------------------------------------------------
def _tolerance_bands(v: Mapping[str, Any], meta: Mapping[str, Any], m: Any, chans: Sequence[str]
                     ) -> tuple[dict[str, float], dict[str, str]]:
    """Per drawn channel a time-history check compares, its tolerance in the channel's display
    unit, and the test's number: as the validation stored it (the checks' criteria), else (no
    model flown far enough to be checked) as :func:`aerofit.validate.qualification.qualify`
    gives it for the flight record (tolerances depend on the flight alone)."""
    crits = [(c["test"], k) for r in (v.get("models") or {}).values() for c in r.get("checks", [])
             for k in c.get("criteria", [])]
    if not crits:
        from ..validate.qualification import qualify

        flight = {ch: np.asarray(m.data[ch], float) for ch in ("theta", "q", "az", "p", "r") if ch in m.data}
        try:
            crits = [(c.test, k) for c in qualify(str(meta.get("maneuver_type") or ""), np.asarray(m.data.t),
                                                  flight, flight) for k in c.criteria]
        except (KeyError, ValueError):
            crits = []
    bands: dict[str, float] = {}
    tests: dict[str, str] = {}
    for test, k in crits:
        ch = k.get("channel")
        if ch in chans and ch not in bands and _finite(k.get("tolerance")) and k.get("unit") == _SCALES.get(ch, (0, ""))[1]:
            bands[ch], tests[ch] = float(k["tolerance"]), str(test)
    return bands, tests


def _validation_summary(results: Sequence[Mapping[str, Any]], holdout_only: bool = False
                        ) -> dict[str, dict[str, dict[str, float]]]:
    """axis → model → {F, checks_passed, checks_total, n, failed} of the stored per-maneuver
    validation *results*, as :meth:`aerofit.validate.compare.ValidationResult.summary` makes it
    for the maneuvers it flew: the scores of a group's maneuvers alone."""
    from ..validate.compare import AXES

    models = list(dict.fromkeys(m for v in results for m in v.get("models", {})))
    out: dict[str, dict[str, dict[str, float]]] = {}
    for axis in AXES:
        items = [v for v in results if v.get("axis") == axis and (v.get("holdout") or not holdout_only)]
        out[axis] = {}
        for m in models:
            Fs = [(v["models"].get(m) or {}).get("axis_F") for v in items]
            good = [float(f) for f in Fs if f is not None and _finite(f)]
            checks = [c for v in items for c in (v["models"].get(m) or {}).get("checks", [])]
            out[axis][m] = {"F": float(np.mean(good)) if good else math.nan,
                            "checks_passed": float(sum(bool(c.get("passed")) for c in checks)),
                            "checks_total": float(len(checks)), "n": float(len(items)),
                            "failed": float(len(Fs) - len(good))}
    return out


def _validation_sections(db: Any, summary: Mapping[str, Any], models: Mapping[str, Any], aircraft: Any,
                         results: Sequence[Mapping[str, Any]], n_plots: int | None, warnings: list[str],
                         flights: Mapping[str, Mapping[str, Any]] | None = None
                         ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The validation and qualification sections; each drawn maneuver flown with *models*,
    unless *flights* (maneuver id → model label → :class:`~aerofit.validate.compare.FlownManeuver`,
    the flights the validation run itself made) holds it on the maneuver's samples."""
    from ..report.figures import to_svg, validation_small
    from ..sim import SimModel
    from ..validate.compare import AXES, fly_maneuver
    from .calibrations import calibrated_wind_histories

    rows = []
    for label, key in (("all maneuvers", "summary"), ("held-out maneuvers", "summary_holdout")):
        for axis, per in summary.get(key, {}).items():
            b, u = per.get("baseline", {}), per.get("updated", {})
            rows.append([label, axis, int(b.get("n", 0)), _num(b.get("F"), 4), _num(u.get("F"), 4),
                         f"{int(b.get('checks_passed', 0))}/{int(b.get('checks_total', 0))}",
                         f"{int(u.get('checks_passed', 0))}/{int(u.get('checks_total', 0))}"])
    qrows = []
    for v in results:
        for label, mres in v.get("models", {}).items():
            if not mres.get("ok"):
                warnings.append(f"validation {v['maneuver']} ({label}): {mres.get('message')}")
            for c in mres.get("checks", []):
                qrows.append([v["maneuver"], "yes" if v.get("holdout") else "", label, c["test"], c["name"],
                              "pass" if c["passed"] else "FAIL", c.get("message", "")])
    multiples = []
    picks = sorted(results, key=lambda v: (list(AXES).index(v["axis"]) if v["axis"] in AXES else 9,
                                           not v.get("holdout"), v["maneuver"]))
    if n_plots is not None:
        picks = picks[:n_plots]
    sims: dict[str, Any] = {}

    def fly(m: Any, meta: Mapping[str, Any]) -> dict[str, Any]:
        given = (flights or {}).get(str(m.id)) or {}
        n = len(np.asarray(m.data.t))
        if all(lab in given and len(np.asarray(given[lab].t)) == n for lab in models):
            return {lab: given[lab] for lab in models}  # what the validation flew: nothing to recompute
        if not sims:
            for lab, mod in models.items():  # compiled once per model (fly_maneuver says why one cannot be)
                try:
                    sims[lab] = SimModel(aircraft, aero=mod)
                except AerofitError:
                    sims[lab] = None
        wind = calibrated_wind_histories(db, [m]).get(str(m.id), np.zeros(3))
        return {lab: fly_maneuver(mod, aircraft, m.data, meta, label=lab, wind_ned=wind, sim_model=sims[lab])
                for lab, mod in models.items()}

    for v in picks:
        m = db.maneuver(v["maneuver"])
        meta = m.meta.to_dict()
        chans = [c for c in AXES[v["axis"]][:4] if c in m.data]
        flown = fly(m, meta)
        if not chans or not all(f.outputs for f in flown.values()):
            continue
        flight = {c: np.asarray(m.data[c], float) for c in chans}
        held = " (held out)" if v.get("holdout") else ""
        bands, tests = _tolerance_bands(v, meta, m, chans)
        fig = validation_small(np.asarray(m.data.t), chans, flight, flown["baseline"].outputs,
                               flown["updated"].outputs, _SCALES, title=f"{v['maneuver']}{held}", bands=bands)
        caption = []
        for lab, word in (("baseline", "original"), ("updated", "updated")):
            r = v["models"].get(lab, {})
            caption.append(f"{word} F {_num(r.get('axis_F'), 3)} %" if r.get("ok", True)
                           else f"{word}: {r.get('message') or 'not flown'}")
        if bands:
            caption.append("shaded: Part 60 " + ", ".join(
                f"{tests[ch]} {ch} ±{bands[ch]:.3g} {_SCALES[ch][1]}" for ch in bands))
        multiples.append({"title": f"{v['maneuver']}{held}", "svg": to_svg(fig, f"{v['maneuver']} validation", tight=False),
                          "caption": "; ".join(caption), "id": "validation-" + re.sub(r"[^\w.-]", "-", v["maneuver"])})
    validation = {"text": "Every PID maneuver flown with the original (baseline) and the updated model, trimmed at "
                          "the recorded initial condition and driven by the recorded surfaces; mean Theil F [%] over "
                          "the channels of the maneuver's axis.  Below, every validated maneuver: flight (black), "
                          "original model (blue, dashed), updated model (red); shaded green, flight ± the tolerance of "
                          "each objective test that applies to the maneuver, on the channels the test compares "
                          "(14 CFR Part 60 Appendix A, as aerofit.validate.qualification defines it).",
                  "tables": [{"title": "Fit to flight", "columns": ["set", "axis", "maneuvers", "F original",
                                                                    "F updated", "checks original",
                                                                    "checks updated"], "rows": rows}],
                  "multiples": multiples}
    qual = {"text": "Objective tests in the style of 14 CFR Part 60 Appendix A "
                    "(each test's tolerance as aerofit.validate.qualification defines it).",
            "tables": [{"title": "Objective tests", "columns": ["maneuver", "held out", "model", "test", "name",
                                                               "result", "detail"], "rows": qrows}]}
    return validation, qual


# ---- the first page --------------------------------------------------------------------------
def _left_out(db: Any, sources: Sequence[_OESource], warnings: Sequence[str], group: str | None = None,
              members: set[str] | None = None) -> list[str]:
    """What the stages could not do, item by item, with why; then the report's own warnings.
    With *group*: the items of other maneuvers, of calibration blocks without one of the group's
    maneuvers (*members*) and of runs by hand on other groups are left out."""
    from .pipeline import STAGES
    from .workspace import StageRecord, failures_of, skipped_of

    items: list[str] = []
    all_ids = set(db.ids()) if members is not None else set()
    for stage in STAGES:
        runs = db.runs(stage)
        if stage == "report" or not runs:
            continue
        label = STAGE_LABELS.get(stage, stage)
        ok = _latest(db, stage)
        if runs[-1].status != "ok":
            items.append(f"{label}: the newest run ({runs[-1].id}) is {runs[-1].status}"
                         + ("; shown is the run before it" if ok else "; nothing of it is shown"))
        if ok is None:
            continue
        # not done for want of data (the lateral axis of a longitudinal-only campaign)
        items += [f"{label}: {why}" for why in skipped_of(StageRecord(stage, ok[0], False, 0.0, ok[1])).values()]
        failed_blocks = set(ok[1].get("failed") or []) if stage == "calibrate" else set()
        for item, why in failures_of(StageRecord(stage, ok[0], False, 0.0, ok[1])).items():
            if members is not None and not _concerns(item, stage, ok[1], members, all_ids):
                continue
            items.append(f"{label}: {item}: {why}" + ("; its data are uncorrected" if item in failed_blocks else ""))
        if stage == "blend" and ok[1].get("unsupported_terms"):
            u = list(ok[1]["unsupported_terms"])
            items.append(f"blend: {len(u)} terms without data kept at their a-priori values, the baseline in charge "
                         f"there ({', '.join(u[:4])}{', …' if len(u) > 4 else ''})")
    for stage in ("fit-ee", "fit-oe"):  # runs by hand that stopped on an error
        for run in db.runs(stage):
            if run.status not in ("ok", "partial"):
                target = (run.inputs or {}).get("group") if isinstance(run.inputs, Mapping) else None
                if group is not None and target not in (None, group):
                    continue
                items.append(f"{stage} run {run.id}{f' on {target}' if target else ''} is {run.status}: "
                             "nothing of it is shown")
    for src in sources:
        if src.stage == "fit-oe":  # the stage's own are its summary's, above
            items += src.failures
            items += [f"output error ({src.label}): {e}" for e in (src.mach_average or {}).get("excluded", [])]
            items += [f"output error ({src.label}): {k} did not converge: {r.get('message', '')}"
                      for k, r in src.fits.items() if not r.get("converged", r.get("success"))]
    return list(dict.fromkeys([*items, *warnings]))


def _concerns(item: str, stage: str, summary: Mapping[str, Any], members: set[str], all_ids: set[str]) -> bool:
    """Whether a stage's failure *item* (a maneuver, a calibration block, or another thing) concerns
    a group of maneuvers *members*: a maneuver of it, a block holding one of them, or anything else."""
    if item in all_ids:
        return item in members
    block = (summary.get("blocks") or {}).get(item) if stage == "calibrate" else None
    if isinstance(block, Mapping):
        return bool(members & set(block.get("maneuvers") or []))
    return True


def _overview(val: tuple[str, dict[str, Any]] | None, changes: Sequence[_Change], left_out: Sequence[str],
              has_fits: bool) -> dict[str, Any]:
    rows = []
    verdict = []
    checks = {"baseline": [0, 0], "updated": [0, 0]}
    if val:
        for label, key in (("held out", "summary_holdout"), ("all", "summary")):
            better, deltas = 0, []
            for axis, per in val[1].get(key, {}).items():
                b, u = per.get("baseline", {}), per.get("updated", {})
                if not b.get("n") and not u.get("n"):
                    continue  # no maneuver of this axis in this set
                Fb, Fu = b.get("F"), u.get("F")
                d = Fu - Fb if _finite(Fb) and _finite(Fu) else None
                deltas.append(f"{axis} {d:+.1f}" if d is not None else f"{axis} –")
                better += bool(d is not None and d > 0)
                rows.append([label, axis, int(b.get("n", 0)),
                             f"{_num(Fb, 4)} → {_num(Fu, 4)}" + (f" ({d:+.1f})" if d is not None else ""),
                             f"{int(b.get('checks_passed', 0))}/{int(b.get('checks_total', 0))} → "
                             f"{int(u.get('checks_passed', 0))}/{int(u.get('checks_total', 0))}"])
                if key == "summary":
                    for mod, r in (("baseline", b), ("updated", u)):
                        checks[mod][0] += int(r.get("checks_passed", 0))
                        checks[mod][1] += int(r.get("checks_total", 0))
            if deltas:
                what = "the held-out maneuvers" if key == "summary_holdout" else "all maneuvers"
                verdict.append(f"on {better} of {len(deltas)} axes of {what} (F {', '.join(deltas)} points)")
    tables = []
    if rows:
        tables.append({"title": "Validation: mean Theil F [%] against flight, original → updated",
                       "columns": ["maneuvers", "axis", "n", "F original → updated (ΔF)",
                                   "checks passed original → updated"], "rows": rows, "id": "overview-validation"})
    change_rows = _largest_changes(changes)
    if change_rows:
        tables.append({"title": "Largest changes to the baseline", "id": "overview-changes",
                       "columns": ["derivative", "where", "baseline", "identified ± σ", "change", "|Δ|/σ", "by"],
                       "rows": change_rows})
    if val:
        text = ("The updated model fits flight better than the original " + " and ".join(verdict) + "."
                if verdict else "Validated, but no axis has a score.")
        if checks["baseline"][1]:
            text += (f" Qualification checks passed: original {checks['baseline'][0]} of {checks['baseline'][1]}, "
                     f"updated {checks['updated'][0]} of {checks['updated'][1]}.")
    else:
        text = "Not validated: no validation run is stored, so nothing here says whether the new model flies better."
    if not has_fits:
        text += " No equation-error fit is stored."
    return {"text": text, "tables": tables, "left_out": list(left_out[:FIRST_PAGE_LEFT_OUT]),
            "left_out_more": list(left_out[FIRST_PAGE_LEFT_OUT:]),
            "changes_note": ("Derivatives ∂C/∂x at the mean angle of attack flown, per configuration and Mach, set "
                             "by equation error (EE) or corrected by output error (OE); σ of the estimate that set "
                             "the value (σ total where propagated).") if change_rows else ""}


def _provenance(db: Any, members: set[str] | None = None) -> dict[str, Any]:
    from .. import __version__

    runs = [[r.id, r.stage, r.status, r.started_at, r.finished_at or "", r.aerofit_version] for r in db.runs()]
    revs = []
    for r in db.list_maneuvers():
        if members is not None and r.id not in members:
            continue
        for rv in db.revisions(r.id):
            revs.append([r.id, rv.rev, rv.stage, rv.data_sha256[:16], rv.run_id or ""])
    models = [[n, v] for n, v in db.models().items()]
    return {"text": f"aerofit {__version__}; database {db.path}.",
            "tables": [{"title": "Runs", "columns": ["run", "stage", "status", "started", "finished", "aerofit"],
                        "rows": runs},
                       {"title": "Models", "columns": ["name", "newest version"], "rows": models},
                       {"title": "Time-history revisions (data sha256)", "columns": ["maneuver", "rev", "stage",
                                                                                      "sha256", "run"], "rows": revs}]}


def build_report_from_db(db: Any, out: str | Path, *, campaign: str, baseline: Any, updated: Any,
                         title: str | None = None, n_plots: int | None = None, group: str | None = None,
                         flights: tuple[str, Mapping[str, Mapping[str, Any]]] | None = None) -> Path:
    """Write the HTML report of the stored results in *db* to *out*.

    *n_plots*: at most this many validation maneuvers drawn (default: every one).
    *group*: the report of one analysis group: its maneuvers, its equation-error fits (their σ
    still from the base fit where the group's are increments), the output-error fits of its
    maneuvers (the stage's Mach points that hold one of them, ``fit-oe`` runs on the group), and
    the validation of its maneuvers, scored over them alone.  An unknown group is an error
    (:class:`~aerofit.errors.NotFoundError`, naming the groups there are).
    *flights*: (validation run id, maneuver id → model label → FlownManeuver): the flights that
    run made of *baseline* and *updated* (``ValidationResult.maneuvers[i].flown``, which the
    validate stage of a pipeline leaves in memory); where the run is the newest validation, the
    figures draw them instead of flying the maneuvers again (the same simulation: the report's
    cost in a pipeline is then drawing alone).  Without it, every maneuver drawn is flown.
    """
    from ..report.html import render_report

    warnings: list[str] = []
    members = set(db.group(group)) if group is not None else None
    metas = {r.id: r.meta.to_dict() for r in db.list_maneuvers()}
    default_title = f"aerofit report: {campaign}" + (f", group {group}" if group is not None else "")
    ctx: dict[str, Any] = {"title": title or default_title, "campaign": _campaign_section(db, members, group)}
    cal = _latest(db, "calibrate")
    if cal:
        ctx["calibration"] = _calibration_section(db, cal[0], cal[1], members)
    stored, stage = _ee_fits(db)
    sources = _oe_sources(db, group, members)
    corrections = _oe_corrections(sources, metas)
    all_fits = _ordered(stored)
    fits = [f for f in all_fits if group is None or f.group == group]
    models: dict[str, Any] = {}
    changes: list[_Change] = []
    if fits:
        ctx["fits"], ctx["parameters"] = _fits_section(fits, metas)
        try:
            aircraft = db.aircraft()
        except AerofitError as exc:  # the fits are still reported; their time histories need b and c̄
            aircraft = None
            warnings.append(f"equation-error time histories not drawn: {exc}")
        if aircraft is not None:
            ctx["ee_histories"] = _ee_histories(db, fits, models, aircraft)
        ctx["derivatives"], changes = _derivatives(db, fits, baseline, metas, models, all_fits, corrections)
    if stage:
        keep = {k for k, f in stored.items() if f.run_id == stage[0] and group in (None, f.group)}
        if stage[1].get("increments") and keep:
            ctx["flap_effects"] = _flap_section(stage[1], keep)
    if sources:
        ctx["output_error"] = _oe_section(sources, metas)
        ee_model = _run_model(db, stage[0], models) if stage else None
        _apply_oe(changes, sources, db, models, corrections, ee_model)
    val = _latest(db, "validate")
    if val:
        results = [db.load_result(val[0], f"validate/{m}") for m in
                   [k.key.split("/", 1)[1] for k in db.results(run_id=val[0]) if k.key.startswith("validate/")]
                   if members is None or m in members]
        if members is not None:  # the group's maneuvers scored alone
            val = (val[0], {**val[1], "summary": _validation_summary(results),
                            "summary_holdout": _validation_summary(results, holdout_only=True)})
        ctx["validation"], ctx["qualification"] = _validation_sections(
            db, val[1], {"baseline": baseline, "updated": updated}, db.aircraft(), results, n_plots, warnings,
            flights[1] if flights is not None and flights[0] == val[0] else None)
    ctx["provenance"] = _provenance(db, members)
    ctx["overview"] = _overview(val, changes, _left_out(db, sources, warnings, group, members), bool(fits))
    ctx["warnings"] = []  # all of them are in the first page's list of what was left out
    return render_report(ctx, out)


__all__ = ["build_report_from_db"]
