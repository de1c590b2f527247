"""``aerofit fit-ee MODEL.toml --group G``: equation-error fit of an analysis group (docs/CLI.md)."""

from __future__ import annotations

import argparse
import contextlib
import logging
from pathlib import Path
from typing import Any, Literal

from .._cliutil import add_json_option, console, progress, write_json
from ..errors import EstimationError, ModelSpecError
from ._stage import add_campaign_options, options_from, refuse_selection, run_campaign_stage

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "fit-ee", help="equation error (Athena): SVD principal-component regression over an analysis group",
        description="Fit the model structure MODEL.toml to the reconstructed coefficients of an analysis group; "
                    "with --freeze, hold a stored base model and estimate only the increments.  The fitted "
                    "model is saved as a new version of a model record.",
    )
    p.add_argument("model", metavar="MODEL.toml", help="model structure (docs/FORMATS.md)")
    p.add_argument("--group", metavar="G", help="analysis group (or --campaign: every group, as `aerofit run` does)")
    p.add_argument("--coefficient", "-c", action="append", metavar="C",
                   help="coefficient to fit (repeatable; default: every coefficient with terms and data)")
    p.add_argument("--freeze", metavar="BASE[@VERSION]",
                   help="stored base model (its full name as stored, or NAME@VERSION): its terms replace "
                        "same-named terms of MODEL and are held fixed")
    p.add_argument("--stepwise", action="store_true", help="automatic stepwise term selection (partial F / PSE)")
    p.add_argument("--criterion", choices=("F", "pse"), default="F", help="stepwise criterion (default F, cut 20)")
    p.add_argument("--f-in", type=float, default=20.0, help="stepwise partial-F to enter/stay (default 20)")
    p.add_argument("--solver", choices=("qr", "svd", "gram", "tsqr"), default=None,
                   help="regression solver (default qr; tsqr streams the group, and is implied by --workers/--scheduler)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, metavar="N", help="TSQR on a local Dask cluster of N workers")
    g.add_argument("--scheduler", metavar="ADDRESS", help="TSQR on an existing Dask scheduler")
    p.add_argument("--svd-rtol", type=float, default=None,
                   help="drop principal directions below this relative singular value (default sqrt(N eps))")
    p.add_argument("--no-colored", action="store_true", help="report white-residual standard errors only")
    p.add_argument("--drop-nonfinite", action="store_true",
                   help="leave out samples with non-finite coefficient or variables (counted per maneuver)")
    p.add_argument("--band-hz", type=band_arg, default=None, metavar="HZ|auto|none",
                   help="fit in the band below HZ: the coefficient and every regressor low-passed by the same "
                        "filter, so the reconstruction's smoothing and the regressors' noise do not bias the rate "
                        "and control derivatives (not with tsqr).  Default 'auto': chosen per coefficient from "
                        "the data's noise spectrum, half the lowest frequency, over the maneuvers, at which the "
                        "coefficient's or a regressor's sine-series spectrum meets its flat noise floor (the "
                        "Wiener smoother's cut-off of that signal), clipped to [0.3 Hz, 0.4 x Nyquist]; the "
                        "band, the signal that set it and every maneuver's edge are printed and in the JSON.  "
                        "'none': every frequency (the default with tsqr, which cannot band-limit)")
    p.add_argument("--uncertainty", choices=("calibration",), action="append", default=None,
                   help="also propagate the sensor calibration's covariance into the σ (std_total): each "
                        "maneuver re-corrected from its preprocess revision with each calibration parameter "
                        "moved by 1σ, reconstructed and refitted")
    p.add_argument("--aircraft", metavar="NAME", help="stored aircraft for b and c̄ (default: from the maneuvers)")
    p.add_argument("--revision", default="latest", help="time-history revision (default latest)")
    p.add_argument("--save", metavar="NAME",
                   help="model record name (default: MODEL's name + '@' + group, e.g. lat@CCGU-lat); a stored "
                        "record loads by its full name, a version as NAME@VERSION (lat@CCGU-lat@2)")
    p.add_argument("--no-save", action="store_true", help="do not store the fitted model")
    p.add_argument("--plot", metavar="DIR", help="write Fig. 2 style plots (PNG) per coefficient into DIR")
    add_campaign_options(p, "fit-ee")
    add_json_option(p)
    p.set_defaults(func=cmd_fit_ee)


def band_arg(text: str) -> float | str:
    """``--band-hz``: a frequency [Hz], ``auto`` or ``none``."""
    word = text.strip().lower()
    if word in ("auto", "none"):
        return word
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frequency in Hz, 'auto' or 'none', got {text!r}") from None


def resolve_band(band: float | str | None, solver: str) -> float | Literal["auto"] | None:
    """The band the fit uses: ``--band-hz`` as given, ``auto`` when not given (every frequency
    with the streaming solver ``tsqr``, which cannot band-limit); ``none`` is None."""
    if band is None:
        return None if solver == "tsqr" else "auto"
    if band == "auto":
        return "auto"
    return None if band == "none" else float(band)


def band_text(band_hz: float | str | None) -> str:
    """The equation-error band as said with every fit (the default changes the answer on noisy data)."""
    if band_hz is None:
        return ("every frequency (--band-hz none, or the tsqr solver): on noisy records the differentiated "
                "rates and the reconstruction's smoothing can bias the rate and control derivatives; "
                "--band-hz auto chooses a band from the data's noise spectrum")
    if band_hz == "auto":
        return ("chosen per coefficient from the data's noise spectrum (--band-hz auto: half the lowest "
                "frequency where the coefficient's or a regressor's spectrum meets its noise floor); "
                "each fit's band is printed with it")
    return f"below {float(band_hz):g} Hz (the coefficient and every regressor low-passed by the same filter)"


def cmd_fit_ee(args: argparse.Namespace) -> int:
    from ..aero.model import AeroModel
    from ..estimate.equation_error.increments import _merge, increments_of
    from ..estimate.equation_error.regression import EquationError, Solver
    from ..estimate.equation_error.stepwise import stepwise
    from ..parallel import Engine
    from ..store.database import Database
    from ..workflow.models import group_data, load_model_record, save_model_record

    if args.campaign:
        return _campaign_fit(args)
    if not args.group:
        raise EstimationError("aerofit fit-ee: give --group G (one analysis group) or --campaign NAME "
                              "(the base groups and their increments, as `aerofit run` does)")
    if args.options:
        raise EstimationError("--options holds the campaign section [estimation]: use it with --campaign NAME")
    distributed = bool(args.workers or args.scheduler)
    if distributed and args.solver not in (None, "tsqr"):
        raise EstimationError(f"--workers/--scheduler run the 'tsqr' solver, got --solver {args.solver}")
    if args.workers is not None and args.workers < 1:
        raise EstimationError(f"--workers must be >= 1, got {args.workers}")
    solver: Solver = args.solver or ("tsqr" if distributed else "qr")
    band = resolve_band(args.band_hz, solver)

    model = AeroModel.from_toml(args.model)
    with Database.open(args.db) as db, contextlib.ExitStack() as stack:
        base_spec = args.freeze
        if base_spec:
            base = load_model_record(db, base_spec)
            if (base.force_axes, base.moment_axes) != (model.force_axes, model.moment_axes):
                raise ModelSpecError(f"base model {base_spec!r} uses axes {base.force_axes}/{base.moment_axes}, "
                                     f"{args.model} uses {model.force_axes}/{model.moment_axes}")
            model = model.with_terms(base.frozen().terms)
        coefficients = args.coefficient
        if base_spec and not coefficients:
            # only the coefficients with something left to estimate: the frozen base's own have
            # every term fixed (a "fit" of rank 0 of 0)
            coefficients = [c for c in model.coefficients if any(not t.fixed for t in model.terms_of(c))] or None
        ids = db.group(args.group)
        maneuvers = [db.maneuver(i, args.revision) for i in progress(ids, f"loading {args.group}", quiet=args.quiet)]
        data = group_data(db, model, args.group, coefficients, aircraft=args.aircraft, maneuvers=maneuvers)
        engine = Engine(scheduler=args.scheduler, workers=args.workers) if distributed else None
        est = EquationError(svd_rtol=args.svd_rtol, solver=solver, colored_residuals=not args.no_colored,
                            engine=engine, drop_nonfinite=args.drop_nonfinite, band_hz=band)
        settings = {**est.get_params(), "stepwise": args.stepwise, "criterion": args.criterion, "f_in": args.f_in,
                    "revision": args.revision, "uncertainty": list(args.uncertainty or [])}
        propagation = None
        if args.uncertainty:
            from ..estimate.uncertainty.ee_calibration import _Corrections
            from ..workflow.calibrations import calibrations_from_database

            aircraft = db.aircraft(args.aircraft or (maneuvers[0].meta.aircraft or None))
            pre, cals = calibrations_from_database(db, [m.id for m in maneuvers])
            # one cache of re-corrected maneuvers for all the coefficients fitted
            propagation = (pre, cals, aircraft, _Corrections(pre, cals, aircraft, None))
        run_id = db.start_run("fit-ee", settings, {"model": str(args.model), "group": args.group,
                                                   "maneuvers": ids, "freeze": base_spec})
        results = []
        status = "failed"
        try:
            if engine is not None:
                stack.enter_context(engine)  # starts the cluster / connects; closed on exit
            if not args.quiet:
                console.print(f"axes: forces {model.force_axes}, moments Cl/Cn about {model.moment_axes} axes "
                              "(the model file's force_axes / moment_axes)")
                console.print(f"band: {band_text(band)}")
            for coef, items in data.items():
                if args.stepwise:
                    sw = stepwise(model, coef, items, criterion=args.criterion, f_in=args.f_in, estimator=est,
                                  group=args.group)
                    if not args.quiet:
                        console.print(sw.table())
                    model = AeroModel([t for t in model.terms if t.coefficient != coef or t.name in sw.selected],
                                      model.force_axes, model.moment_axes, model.name, model.metadata)
                    res = sw.result
                else:
                    res = est.fit(model, coef, items, args.group)
                if propagation is not None:
                    from ..estimate.uncertainty.ee_calibration import propagate_calibration

                    pre, cals, aircraft, cache = propagation
                    res = propagate_calibration(res, maneuvers, pre, cals, aircraft, estimator=est, _cache=cache)
                model = _merge(model, res.model, coef)
                results.append(res)
                db.save_result(run_id, f"equation_error/{args.group}/{coef}", res.to_dict(extended=True))
                if not args.quiet:
                    console.print(res.summary_table())
                    for dd in res.dropped:
                        console.print(f"  dropped {dd.describe()}")
                    for msg in res.diagnostics.messages:
                        console.print(f"  note: {msg}")
                    for inc in increments_of(res, items):
                        console.print(f"  increment: {inc.describe()}")
                if args.plot:
                    import matplotlib.pyplot as plt

                    out = Path(args.plot)
                    out.mkdir(parents=True, exist_ok=True)
                    fig = res.plot()
                    fig.savefig(out / f"{args.group}_{coef}.png", dpi=120)
                    plt.close(fig)
            saved = None
            unconverged = [f"{r.coefficient}: did not converge [{r.status}]: {r.message}"
                           for r in results if not r.success]
            if not args.no_save and results and not unconverged:
                name = args.save or f"{model.name}@{args.group}"
                version = save_model_record(db, name, model, results, group=args.group, run_id=run_id,
                                            parent=base_spec)
                saved = {"name": name, "version": version}
                if not args.quiet:
                    console.print(f"saved model [bold]{name}[/bold] version {version} (run {run_id})")
            for why in unconverged:
                console.print(f"[red]{why}[/red]")
            if unconverged and not args.no_save:
                console.print("[red]a coefficient's fit did not converge: no model saved[/red]")
            status = "partial" if unconverged else "ok"
        finally:
            stack.close()
            db.finish_run(run_id, status)
    write_json(args.json, {"run_id": run_id, "model": saved, "results": [r.to_dict() for r in results],
                           # the default that changes Cl/Cn, said with every fit
                           "axes": {"force": model.force_axes, "moment": model.moment_axes},
                           "band_hz": band,
                           # additive: the band each coefficient was fitted in (chosen where "auto")
                           "bands": {r.coefficient: r.settings.get("band_hz") for r in results},
                           "converged": not unconverged, "status": "not_converged" if unconverged else "converged",
                           "message": "; ".join(unconverged) or "every fit converged"})
    return 1 if unconverged else 0


def _campaign_fit(args: argparse.Namespace) -> int:
    """``fit-ee MODEL.toml --campaign NAME [--options FILE]``: the equation-error stage of ``aerofit run``."""
    from ..aero.model import AeroModel
    from ..workflow.options import EquationErrorStageOptions
    from ..workflow.stages import equation_error as runner

    refuse_selection(args, "coefficient", "freeze", "stepwise", "solver", "workers", "scheduler", "svd_rtol",
                     "no_colored", "drop_nonfinite", "aircraft", "save", "no_save", "plot")
    kw: dict[str, Any] = {}
    if args.band_hz is not None:
        kw["band_hz"] = args.band_hz
    if args.uncertainty:
        kw["uncertainty"] = list(args.uncertainty)
    merged = options_from(args, "fit-ee", kw)
    options = EquationErrorStageOptions.from_dict(merged)
    model = AeroModel.from_toml(args.model)
    return run_campaign_stage(args, "equation_error", lambda ws, engine: runner.run(ws, model, options), merged)
