"""``aerofit fit-oe MODEL --maneuver ID... | --group G``: output error through the 6-DOF (docs/CLI.md)."""

from __future__ import annotations

import argparse
import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._cliutil import add_json_option, console, progress, write_json
from ..errors import EstimationError
from ._stage import add_campaign_options, options_from, refuse_selection, run_campaign_stage

log = logging.getLogger(__name__)

_DEFAULT_OUTPUTS = {"lat": ("beta", "p", "r", "phi", "ay"), "lon": ("alpha", "q", "theta", "az"),
                    "all": ("alpha", "q", "theta", "az", "beta", "p", "r", "phi", "ay")}


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "fit-oe", help="output error (LSIDNT): increments estimated through the trimmed 6-DOF simulation",
        description="Estimate increments on terms of MODEL (a TOML file, or a stored model record NAME[@VERSION], "
                    "typically the equation-error model) by output error: each maneuver is trimmed to its recorded "
                    "initial condition and driven by its recorded surfaces.  Maneuvers are fitted jointly, or one "
                    "by one with --each (then averaged per Mach point, paper Fig. 3).  The corrected model is "
                    "saved as a new version of a model record.",
    )
    p.add_argument("model", metavar="MODEL", nargs="?",
                   help="model TOML (docs/FORMATS.md) or stored model record: its full name as stored (fit-ee's "
                        "default MODEL@GROUP included), or NAME@VERSION with an integer VERSION")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--maneuver", nargs="+", metavar="ID", help="maneuver ids")
    src.add_argument("--group", metavar="G", help="analysis group")
    p.add_argument("--estimate", "-e", action="append", metavar="SPEC",
                   help="repeatable: a parameter (Cn_beta, 'Cn_beta[mach=0.4]'), a term (all its nodes), or a new "
                        "increment term NAME=COEF:REGRESSOR[:mach=K1,K2,...] (e.g. dCn_beta=Cn:beta)")
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO,HI",
                   help="bounds on the value of an estimated parameter or term (repeatable; 'inf' allowed)")
    p.add_argument("--axis", choices=tuple(_DEFAULT_OUTPUTS), default="lat", help="default outputs (default lat)")
    p.add_argument("--outputs", metavar="LIST", help="comma-separated outputs (default from --axis)")
    p.add_argument("--each", action="store_true", help="fit maneuvers one by one and average per Mach point")
    p.add_argument("--cost", choices=("ml", "wls"), default="ml", help="maximum likelihood (default) or weighted LS")
    p.add_argument("--noise", action="append", default=[], metavar="OUT=SIGMA",
                   help="measurement-noise std of an output, SI (WLS weights; ML start)")
    p.add_argument("--initial-states", metavar="LIST", default="", help="per-maneuver initial-state offsets estimated")
    p.add_argument("--output-biases", metavar="LIST", default="", help="outputs with a per-maneuver bias estimated")
    # the states of aerofit.sim._override.OVERRIDE_NAMES (not imported here: --help loads no numba)
    p.add_argument("--measured-states", metavar="LIST", default="",
                   help="states taken from the measured channels (lateral-only fit: V,alpha,q,theta), of "
                        "V,alpha,beta,phi,theta,psi,p,q,r,h")
    p.add_argument("--hold-states", metavar="LIST", default="",
                   help="states held at their initial values, of V,alpha,beta,phi,theta,psi,p,q,r,h (h: the "
                        "atmosphere of the initial altitude throughout)")
    p.add_argument("--measured-variables", metavar="LIST", default="",
                   help="aero model variables read from the record instead of the simulated state, at most 4 "
                        "(a measured regressor: e.g. qhat, or beta for the lateral two-state form); every state "
                        "is still integrated")
    p.add_argument("--density", type=float, metavar="RHO",
                   help="a constant air density [kg/m^3] instead of the ISA density of the integrated altitude: "
                        "the maneuver is flown at the ISA density altitude of RHO, held (no altitude channel needed)")
    p.add_argument("--initial", metavar="STATE=VALUE,...", default="",
                   help="given initial states with --trim none, SI units (e.g. V=120,alpha=0.052,theta=0.052,q=0); "
                        "the states not given start at the first recorded sample")
    p.add_argument("--trim", choices=("longitudinal", "general", "none"), default="longitudinal")
    p.add_argument("--controls", choices=("about_trim", "recorded"), default="about_trim")
    p.add_argument("--thrust", choices=("recorded", "engine", "none"), default="recorded")
    p.add_argument("--uncertainty", metavar="LIST", default="",
                   help="with --each: also carry into each σ (std_total) the maneuver's calibration record "
                        "('calibration') and simulated turbulence ('turbulence'), e.g. calibration,turbulence")
    p.add_argument("--turbulence-draws", type=int, default=None, metavar="N", help="gust histories per maneuver (16)")
    p.add_argument("--calibrated-wind", action="store_true",
                   help="fly each maneuver in its wind_n/e/d channels (what calibrate writes)")
    p.add_argument("--solver", choices=("nl2sol", "gauss-newton", "trf", "lm"), default=None,
                   help="nl2sol (default): adaptive trust-region solver, the ML noise covariance R "
                        "re-estimated between solves; gauss-newton: R re-estimated at every iterate, "
                        "the book's method, the same optimum in fewer simulations; trf, lm: SciPy")
    p.add_argument("--method", choices=("output-error", "filter-error"), default=None,
                   help="output-error (default): the simulation fits the outputs; filter-error: a Kalman "
                        "filter on the simulation forms the residuals and turbulence is estimated as process "
                        "noise (docs/FILTER_ERROR.md)")
    p.add_argument("--process-noise", metavar="LIST", default=None,
                   help="filter error: states with process noise, gust states u_g,v_g,w_g [m/s] or physical "
                        "states (default from the outputs: v_g lateral, w_g longitudinal, u_g with V)")
    p.add_argument("--gust-scale-length", type=float, default=None, metavar="L",
                   help="filter error: scale length of the gust states [m] (default 533.4, 1750 ft; time "
                        "constant L/V)")
    p.add_argument("--gust-model", choices=("dryden", "first-order"), default=None,
                   help="filter error: the gust states' shaping filters, dryden (default: u first order, v and "
                        "w second order) or first-order for every component")
    p.add_argument("--filter-gain", choices=("steady", "time-varying"), default=None,
                   help="filter error: one steady gain per maneuver from the simulation linearized at its start "
                        "(default), or a gain per sample from the covariance propagated along the simulation "
                        "linearized at every predicted state (about twice the time)")
    p.add_argument("--max-iterations", type=int, default=50)
    p.add_argument("--aircraft", metavar="NAME", help="stored aircraft (default: from the maneuvers)")
    p.add_argument("--revision", default="latest", help="time-history revision (default latest)")
    p.add_argument("--save", metavar="NAME", help="model record name (default: MODEL's name + '+oe')")
    p.add_argument("--no-save", action="store_true", help="do not store the corrected model")
    p.add_argument("--plot", metavar="DIR", help="measured vs simulated time histories (PNG) per maneuver, Fig. 3")
    add_campaign_options(p, "fit-oe", engine=True)
    add_json_option(p)
    p.set_defaults(func=cmd_fit_oe)


def _list(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def parse_estimate(specs: list[str], bounds: list[str]) -> list[Any]:
    """``--estimate`` / ``--bound`` texts -> names and :class:`Correction` objects."""
    from ..estimate.output_error.estimator import Correction

    bnd: dict[str, tuple[float, float]] = {}
    for text in bounds:
        name, sep, rng = text.partition("=")
        parts = rng.split(",")
        if not sep or len(parts) != 2:
            raise EstimationError(f"--bound {text!r}: expected NAME=LO,HI (e.g. Cn_r=-inf,0)")
        try:
            bnd[name.strip()] = (float(parts[0]), float(parts[1]))
        except ValueError:
            raise EstimationError(f"--bound {text!r}: LO and HI must be numbers or inf") from None
    out: list[Any] = []
    for s in specs:
        name, sep, rest = s.partition("=")
        name = name.strip()
        b = bnd.pop(name, (-math.inf, math.inf))
        if not sep:
            out.append(Correction(name, bounds=b) if b != (-math.inf, math.inf) else name)
            continue
        fields = rest.split(":")
        if len(fields) not in (2, 3) or not fields[0] or not fields[1]:
            raise EstimationError(f"--estimate {s!r}: a new term is NAME=COEF:REGRESSOR[:mach=K1,K2,...]")
        spline = None
        if len(fields) == 3:
            var, eq, knots = fields[2].partition("=")
            try:
                kn = [float(k) for k in knots.split(",")]
            except ValueError:
                kn = []
            if not eq or not var.strip() or len(kn) < 2:
                raise EstimationError(f"--estimate {s!r}: spline part must be VARIABLE=K1,K2,... (two knots or more)")
            spline = {var.strip(): {"knots": kn, "degree": 1}}
        out.append(Correction.new_term(name, fields[0].strip(), fields[1].strip(), spline=spline, bounds=b))
    if bnd:
        raise EstimationError(f"--bound names {sorted(bnd)}, which are not in --estimate")
    return out


def _load_model(db: Any, spec: str) -> tuple[Any, str | None]:
    """(AeroModel, stored record spec or None) from a TOML path or a stored model record."""
    from ..aero.model import AeroModel
    from ..workflow.models import load_model_record

    if Path(spec).suffix.lower() == ".toml" or Path(spec).exists():
        return AeroModel.from_toml(spec), None
    return load_model_record(db, spec), spec


def cmd_fit_oe(args: argparse.Namespace) -> int:
    from ..estimate.output_error.estimator import OutputErrorEstimator, average_by_mach
    from ..store.database import Database
    from ..workflow.models import save_model_record

    if args.campaign:
        return _campaign_fit(args)
    missing = [flag for flag, v in (("MODEL", args.model), ("--maneuver or --group", args.maneuver or args.group),
                                    ("--estimate", args.estimate)) if not v]
    if missing:
        raise EstimationError(f"aerofit fit-oe: give {', '.join(missing)} (or --campaign NAME: the output-error "
                              "stage of `aerofit run` on NAME-ee)")
    if args.options:
        raise EstimationError("--options holds the campaign section [output_error]: use it with --campaign NAME")
    outputs = _list(args.outputs) if args.outputs else _DEFAULT_OUTPUTS[args.axis]
    estimate = parse_estimate(args.estimate, args.bound)
    noise = _assignments(args.noise, "--noise", "OUTPUT=SIGMA")
    fe: dict[str, Any] = {}
    if args.method == "filter-error":
        fe = {"method": "filter-error", "process_noise": _list(args.process_noise) if args.process_noise else None,
              "gust_scale_length": 533.4 if args.gust_scale_length is None else args.gust_scale_length,
              "gust_model": args.gust_model or "dryden", "filter_gain": args.filter_gain or "steady"}
    elif (args.process_noise is not None or args.gust_scale_length is not None or args.gust_model is not None
          or args.filter_gain is not None):
        raise EstimationError("--process-noise, --gust-scale-length, --gust-model and --filter-gain are filter-error "
                              "settings: add --method filter-error")
    est = OutputErrorEstimator(estimate, outputs, cost=args.cost, noise_std=noise or None,
                               initial_states=_list(args.initial_states), output_biases=_list(args.output_biases),
                               solver=args.solver or "nl2sol", max_iterations=args.max_iterations, **fe)
    sim_options = {"trim": args.trim, "controls": args.controls, "thrust": args.thrust,
                   "measured_states": _list(args.measured_states), "hold_states": _list(args.hold_states),
                   "calibrated_wind": bool(args.calibrated_wind)}
    if args.measured_variables:
        sim_options["measured_variables"] = _list(args.measured_variables)
    if args.density is not None:
        sim_options["density"] = args.density
    if args.initial:
        sim_options["initial_values"] = _assignments(_list(args.initial), "--initial", "STATE=VALUE")
    uncertainty = _list(args.uncertainty)
    if uncertainty and not args.each:
        raise EstimationError("--uncertainty works maneuver by maneuver: add --each")
    from ..estimate.uncertainty.oe_uncertainty import check_sources
    from ..workflow.calibrations import propagate_oe_uncertainty

    check_sources(uncertainty, "--uncertainty")
    if fe and "turbulence" in uncertainty:
        raise EstimationError("--uncertainty turbulence is output error's: filter error estimates the turbulence as "
                              "process noise (its σ already hold it)")
    if args.turbulence_draws is None:
        args.turbulence_draws = 16
    if args.turbulence_draws < 2:
        raise EstimationError(f"--turbulence-draws must be at least 2, got {args.turbulence_draws}")
    with Database.open(args.db) as db:
        model, stored = _load_model(db, args.model)
        ids = list(args.maneuver) if args.maneuver else db.group(args.group)
        if not ids:
            raise EstimationError(f"analysis group {args.group!r} has no maneuvers")
        mans = [db.maneuver(i, args.revision) for i in progress(ids, "loading maneuvers", quiet=args.quiet)]
        ac_name = args.aircraft or (mans[0].meta.aircraft or None)
        aircraft = db.aircraft(ac_name)
        settings = {**est.settings(), **sim_options, "each": args.each, "revision": args.revision,
                    **({"uncertainty": uncertainty, "turbulence_draws": args.turbulence_draws} if uncertainty else {})}
        run_id = db.start_run("fit-oe", settings, {"model": args.model, "group": args.group, "maneuvers": ids})
        status = "failed"
        results: list[Any] = []
        failures: list[str] = []
        avg = None
        saved = None
        try:
            if args.each:
                for man in progress(mans, "output error per maneuver", quiet=args.quiet):
                    try:
                        r = est.fit(model, [man], aircraft, **sim_options)
                        results.append(propagate_oe_uncertainty(db, est, r, model, man, aircraft, uncertainty,
                                                                 draws=args.turbulence_draws, **sim_options))
                    except EstimationError as exc:  # setup failure of one maneuver: reported, others go on
                        failures.append(f"{man.id}: {exc}")
                        log.error("maneuver %s: %s", man.id, exc)
            else:
                results.append(est.fit(model, mans, aircraft, **sim_options))
            for r in results:
                key = f"output_error/{args.group or 'maneuvers'}/{','.join(r.maneuver_ids)}"
                db.save_result(run_id, key, r.to_dict())
                if not args.quiet:
                    console.print(r.summary())
            for f in failures:
                console.print(f"[red]failed[/red] {f}")
            usable = [r for r in results if r.success]
            if args.each and usable:
                avg = average_by_mach(results)
                db.save_result(run_id, f"output_error/{args.group or 'maneuvers'}/mach_average", avg.to_dict())
                if not args.quiet:
                    console.print(avg.to_pandas().to_string(index=False))
            corrected = None
            if avg is not None:
                corrected = avg.corrected_model(est.prepare_model(model))
            elif len(results) == 1 and results[0].success:
                corrected = results[0].model
            if args.plot:
                _plots(Path(args.plot), results, avg)
            if corrected is not None and not args.no_save:
                name = args.save or f"{model.name}+oe"
                version = save_model_record(db, name, corrected, (), group=args.group or "", run_id=run_id,
                                            parent=stored, output_error={"maneuvers": ids, "each": args.each,
                                                                          "estimate": est.settings()["estimate"]})
                saved = {"name": name, "version": version}
                if not args.quiet:
                    console.print(f"saved model [bold]{name}[/bold] version {version} (run {run_id})")
            elif not results or not any(r.success for r in results):
                console.print("[red]no converged fit: no model saved[/red]")
            status = "ok" if results and all(r.success for r in results) and not failures else "partial"
        finally:
            db.finish_run(run_id, status)
    unconverged = [f"{','.join(r.maneuver_ids)}: did not converge [{r.status}]: {r.message}"
                   for r in results if not r.success]
    converged = bool(results) and not unconverged and not failures
    # converged: every fit; not_converged: a fit stopped short; partial: a maneuver failed to set up
    word = ("failed" if not results else "not_converged" if unconverged else "partial" if failures
            else "converged")
    if not converged and not args.quiet:
        for why in unconverged:
            console.print(f"[red]{why}[/red]")
    write_json(args.json, {"run_id": run_id, "model": saved, "results": [r.to_dict() for r in results],
                           "failures": failures, "mach_average": avg.to_dict() if avg is not None else None,
                           "converged": converged, "status": word,
                           "message": "; ".join([*unconverged, *failures]) or "every fit converged"})
    return 0 if converged else 1


def _plots(out: Path, results: list[Any], avg: Any) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for r in results:
        for i, mid in enumerate(r.maneuver_ids):
            r.plot(i).savefig(out / f"oe_{mid}.png", dpi=110)
    if avg is not None:
        avg.plot().savefig(out / "oe_mach_average.png", dpi=110)


def _assignments(items: Sequence[str], flag: str, form: str) -> dict[str, float]:
    """``["V=120", "alpha=0.05"]`` -> {"V": 120.0, "alpha": 0.05}; a malformed item names *flag*."""
    out: dict[str, float] = {}
    for item in items:
        k, sep, v = item.partition("=")
        try:
            out[k.strip()] = float(v)
        except ValueError:
            sep = ""
        if not sep:
            raise EstimationError(f"{flag} {item!r}: expected {form} (SI units)")
    return out


def _campaign_fit(args: argparse.Namespace) -> int:
    """``fit-oe --campaign NAME [--options FILE]``: the output-error stage of ``aerofit run`` on ``NAME-ee``."""
    from ..workflow.options import OutputErrorStageOptions
    from ..workflow.stages import output_error as runner

    if args.model:
        raise EstimationError(f"--campaign {args.campaign} corrects the stored model {args.campaign}-ee: "
                              f"drop MODEL ({args.model})")
    refuse_selection(args, "maneuver", "group", "bound", "each", "noise", "initial_states", "output_biases",
                     "measured_states", "hold_states", "calibrated_wind", "aircraft", "save", "no_save", "plot",
                     "density", "initial", "measured_variables")
    kw: dict[str, Any] = {}
    if args.estimate:
        kw["estimate"] = list(args.estimate)
    if args.outputs:
        kw["outputs"] = list(_list(args.outputs))
    if args.uncertainty:
        kw["uncertainty"] = list(_list(args.uncertainty))
    if args.turbulence_draws is not None:
        kw["turbulence_draws"] = args.turbulence_draws
    if args.solver is not None:
        kw["solver"] = args.solver
    if args.method is not None:
        kw["method"] = args.method
    if args.process_noise is not None:
        kw["process_noise"] = list(_list(args.process_noise))
    if args.gust_scale_length is not None:
        kw["gust_scale_length"] = args.gust_scale_length
    if args.gust_model is not None:
        kw["gust_model"] = args.gust_model
    if args.filter_gain is not None:
        kw["filter_gain"] = args.filter_gain
    merged = options_from(args, "fit-oe", kw)
    options = OutputErrorStageOptions.from_dict(merged)
    return run_campaign_stage(args, "output_error", lambda ws, engine: runner.run(ws, engine, options), merged)
