"""``aerofit preprocess`` and ``aerofit calibrate`` (docs/CLI.md).

Both work on ``--group G`` or ``--maneuver ID...`` of the database (``--db``):

* ``preprocess`` reads each maneuver's raw revision and stores the preprocessed history as a
  derived revision (stage ``"preprocess"``);
* ``calibrate`` fits the data-compatibility model per block (maneuvers sharing ``block``
  metadata; a maneuver without one is its own block) on the newest ``preprocess`` revisions,
  stores each result as a calibration record, and, where it converged, the corrected history
  as a derived revision (stage ``"calibrate"``).  A calibration that does not converge is
  stored too (``success = false``); its maneuvers are left uncorrected and the summary says so.

A maneuver that cannot be processed (a missing channel, say) is reported with the message,
which names the channel and the step that needs it, and the others go on.  The exit status is
1 when any maneuver or block failed, else 0.  ``--json FILE`` writes the per-maneuver and
per-block results.
"""

from __future__ import annotations

import argparse
import logging
import warnings
from collections.abc import Sequence
from typing import Any

from rich.table import Table

from .._cliutil import add_json_option, console, print_table, progress, write_json
from ..errors import AerofitError, NotFoundError, SchemaError
from ._stage import add_campaign_options, options_from, per_maneuver_campaign_stage

log = logging.getLogger(__name__)


def add_selection_options(p: argparse.ArgumentParser) -> None:
    """``--group G`` | ``--maneuver ID...`` and ``--aircraft NAME`` (a selection, or ``--campaign``)."""
    sel = p.add_mutually_exclusive_group()
    sel.add_argument("--group", metavar="G", help="analysis group")
    sel.add_argument("--maneuver", nargs="+", metavar="ID", help="maneuver ids")
    p.add_argument("--aircraft", metavar="NAME",
                   help="stored aircraft (default: the one each maneuver names, or the only one stored)")


def selected_ids(db: Any, args: argparse.Namespace) -> list[str]:
    """Maneuver ids of ``--group`` or ``--maneuver`` (each checked to exist)."""
    if not args.group and not args.maneuver:
        raise SchemaError(f"aerofit {args.command}: give --group G or --maneuver ID... (a selection), "
                          "or --campaign NAME (every maneuver, as `aerofit run` does)")
    if args.group:
        ids = list(db.group(args.group))
        if not ids:
            raise SchemaError(f"analysis group {args.group!r} has no maneuvers")
        return ids
    known = set(db.ids())
    for mid in args.maneuver:
        if mid not in known:
            from ..errors import suggest

            raise NotFoundError(f"no maneuver {mid!r} in {db.path}{suggest(mid, known)}")
    return list(dict.fromkeys(args.maneuver))


class AircraftCache:
    """The aircraft of each maneuver, loaded once per name."""

    def __init__(self, db: Any, override: str | None) -> None:
        self.db = db
        self.override = override
        self._cache: dict[str | None, Any] = {}

    def __call__(self, maneuver: Any) -> Any:
        name = self.override or (maneuver.meta.aircraft or None)
        if name is not None and name not in self.db.aircraft_names() and not self.override:
            name = None  # the maneuver names an aircraft that is not stored: fall back to the only one
        if name not in self._cache:
            self._cache[name] = self.db.aircraft(name)
        return self._cache[name]


def newest_revision(db: Any, mid: str, stages: Sequence[str]) -> Any:
    """The newest revision of *mid* made by one of *stages*."""
    revs = [r for r in db.revisions(mid) if r.stage in stages]
    if not revs:
        have = sorted({r.stage for r in db.revisions(mid)})
        raise NotFoundError(f"maneuver {mid!r} has no revision from stage(s) {list(stages)} (it has {have}); "
                            f"run `aerofit {stages[-1]}` first")
    return revs[-1]


def per_maneuver_run(db: Any, args: argparse.Namespace, stage: str, settings: dict[str, Any],
                     one: Any) -> tuple[str, list[dict[str, Any]]]:
    """Run ``one(mid, run_id) -> row`` on each selected maneuver in one stored run of *stage*.

    A maneuver that raises an AerofitError gets ``{"ok": False, "error": ...}`` and the others go
    on; the run is recorded ``ok``, ``partial`` (some failed) or ``failed`` (interrupted).
    """
    ids = selected_ids(db, args)
    rows: list[dict[str, Any]] = []
    run_id = db.start_run(stage, settings, {"maneuvers": ids})
    status = "failed"
    try:
        for mid in progress(ids, stage, quiet=args.quiet):
            try:
                rows.append({"maneuver": mid, "ok": True, **one(mid, run_id)})
            except AerofitError as exc:
                rows.append({"maneuver": mid, "ok": False, "error": f"{stage}: {exc}"})
                log.error("%s: %s: %s", mid, stage, exc)
        status = "ok" if all(r["ok"] for r in rows) else "partial"
    finally:
        db.finish_run(run_id, status)
    return run_id, rows


def _print(args: argparse.Namespace, obj: Any) -> None:
    if not args.quiet:
        print_table(obj) if isinstance(obj, Table) else console.print(obj)  # tables: ids in full


# -- preprocess --------------------------------------------------------------------------------
def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "preprocess", help="DATPAR: dropouts, unwrap, smoothing, derivatives, air data, weight and balance, thrust",
        description="Preprocess maneuvers of the database (raw revision → derived revision 'preprocess').",
    )
    add_selection_options(p)
    p.add_argument("--max-gap", type=float, default=None, metavar="S", help="longest dropout gap interpolated [s] (0.1)")
    p.add_argument("--long-gaps", choices=("report", "split", "error"), default=None,
                   help="what to do with longer gaps (default report)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="resample to this rate")
    p.add_argument("--derivative", choices=("fourier", "spectral", "savgol", "deriv", "deriv_smooth"), default=None,
                   help="angular-acceleration method (default fourier)")
    p.add_argument("--skew", nargs="+", choices=("phi", "theta", "psi"), default=None,
                   help="estimate and remove these attitude channels' time skews against the gyros")
    add_campaign_options(p, "preprocess", engine=True)
    add_json_option(p)
    p.set_defaults(func=cmd_preprocess)

    c = sub.add_parser(
        "calibrate", help="data compatibility: sensor biases, scale factors, winds; writes calibration records",
        description="Flight-path reconstruction per block on the preprocessed revisions; results stored as "
                    "calibration records and, where converged, applied as derived revisions 'calibrate'.",
    )
    add_selection_options(c)
    c.add_argument("--estimate", nargs="+", metavar="PARAM", default=None,
                   help="parameters to estimate (default: accelerometer and gyro biases, vane scale factors and "
                        "biases, airspeed bias, horizontal wind)")
    c.add_argument("--time-skew", nargs="+", metavar="OUTPUT", default=None, help="outputs whose time skew is estimated")
    c.add_argument("--method", choices=("output-error", "filter-error"), default=None,
                   help="output-error (default): the integrated kinematics and a constant (or spline) wind fitted "
                        "by weighted least squares; filter-error: the gust is a Gauss-Markov state of an extended "
                        "Kalman filter, the sensor errors are estimated by maximum likelihood on its innovations and "
                        "the RTS-smoothed gust is the corrected records' wind (option method)")
    c.add_argument("--max-nfev", type=int, default=None, help="solver evaluations per run (default 100)")
    c.add_argument("--no-input-noise", action="store_true", help="skip the input-noise part of the standard errors")
    c.add_argument("--keep-undetermined", action="store_true",
                   help="estimate and apply every listed parameter, even one the maneuvers do not determine "
                        "(default: such a parameter is held at zero and named; option hold_undetermined)")
    c.add_argument("--determinability", type=float, default=None, metavar="F",
                   help="a standard error above F times the parameter's plausible range means not determined "
                        "(default 0.5)")
    c.add_argument("--key", default="block", metavar="META",
                   help="with --campaign: the metadata field whose value groups maneuvers into blocks (default block)")
    add_campaign_options(c, "calibrate", engine=True)
    add_json_option(c)
    c.set_defaults(func=cmd_calibrate)


def cmd_preprocess(args: argparse.Namespace) -> int:
    from ..preprocess.pipeline import PreprocessOptions, preprocess
    from ..store.database import Database

    kw: dict[str, Any] = {}
    for opt, key in (("max_gap", "max_gap"), ("long_gaps", "long_gaps"), ("rate", "rate"), ("derivative", "derivative")):
        if getattr(args, opt) is not None:
            kw[key] = getattr(args, opt)
    if args.skew:
        kw["estimate_skew"] = list(args.skew)
    merged = options_from(args, "preprocess", kw)
    options = PreprocessOptions.from_dict(merged)
    if args.campaign:
        from ..workflow.stages import preprocess as runner

        return per_maneuver_campaign_stage(args, "preprocess", lambda ws, engine: runner.run(ws, engine, options), merged)
    with Database.open(args.db) as db:
        aircraft = AircraftCache(db, args.aircraft)

        def one(mid: str, run_id: str) -> dict[str, Any]:
            m = db.maneuver(mid, "raw")
            res = preprocess(m, aircraft(m), options)
            return {"revision": db.add_derived(mid, res.data, "raw", run_id, "preprocess"), **res.to_dict()}

        run_id, rows = per_maneuver_run(db, args, "preprocess", options.to_dict(), one)
    t = Table(title=f"preprocess ({run_id})")
    for col in ("maneuver", "samples", "rate \\[Hz]", "dropouts", "repaired", "long gaps", "revision", "notes"):
        t.add_column(col)  # "\\[": a bracket, not markup
    for r in rows:
        if r["ok"]:
            d = r["dropouts"]
            n_rep = sum(1 for g in d["gaps"] if g["repaired"])
            t.add_row(r["maneuver"], str(r["n"]), f"{r['rate_hz']:.4g}", str(d["n_dropouts"]), str(n_rep),
                      str(len(d["gaps"]) - n_rep), str(r["revision"]), "; ".join(r["notes"]))
        else:
            t.add_row(r["maneuver"], "-", "-", "-", "-", "-", "-", f"[red]FAILED[/red] {r['error']}")
    _print(args, t)
    write_json(args.json, {"run_id": run_id, "stage": "preprocess", "options": options.to_dict(), "maneuvers": rows})
    return 0 if all(r["ok"] for r in rows) else 1


def undetermined_lines(undetermined: dict[str, Any]) -> list[str]:
    """One line per parameter a calibration held at zero as not determined (its ``undetermined``)."""
    return [f"{n} held at 0, not determined ({w['reason']}; estimate was {w['estimate']:.3g} ± {w['std']:.3g})"
            for n, w in undetermined.items()]


def cmd_calibrate(args: argparse.Namespace) -> int:
    from ..preprocess.compatibility import CompatibilityOptions
    from ..store.database import Database

    kw: dict[str, Any] = {}
    if args.estimate:
        kw["estimate"] = list(args.estimate)
    if args.time_skew:
        kw["time_skew"] = list(args.time_skew)
    if args.method:
        kw["method"] = args.method
    if args.max_nfev is not None:
        kw["max_nfev"] = args.max_nfev
    if args.no_input_noise:
        kw["input_noise"] = False
    if args.keep_undetermined:
        kw["hold_undetermined"] = False
    if args.determinability is not None:
        kw["determinability"] = args.determinability
    merged = options_from(args, "calibrate", kw)
    if args.campaign:
        from ..workflow.stages import calibrate as runner

        def campaign(ws: Any, engine: Any) -> Any:
            rec = runner.run(ws, engine, merged, key=args.key)
            if not args.quiet:
                for b, res in rec.summary.get("blocks", {}).items():
                    for line in undetermined_lines(res.get("undetermined") or {}):
                        console.print(f"block {b}: {line}")
            return rec

        return per_maneuver_campaign_stage(args, "calibrate", campaign, merged)
    options = CompatibilityOptions.from_dict(merged)
    from ..parallel import Engine
    from ..workflow.stages.calibrate import calibrate_blocks

    blocks_out: list[dict[str, Any]] = []
    with Database.open(args.db) as db:
        ids = selected_ids(db, args)
        aircraft = AircraftCache(db, args.aircraft)
        blocks: dict[str, list[Any]] = {}
        errors: dict[str, str] = {}
        for mid in ids:
            try:
                rev = newest_revision(db, mid, ("preprocess",))
                m = db.maneuver(mid, rev.rev)
            except AerofitError as exc:
                errors[mid] = f"calibrate: {exc}"
                continue
            blocks.setdefault(m.meta.block or f"maneuver {mid}", []).append(m)
        members: dict[str, set[str]] = {}
        for r in db.list_maneuvers():
            if r.meta.block:
                members.setdefault(r.meta.block, set()).add(r.id)
        run_id = db.start_run("calibrate", options.to_dict(), {"maneuvers": ids})
        status = "failed"
        try:
            # one aircraft per call of the stage's block calibration (a selection may span several)
            by_aircraft: dict[int, tuple[Any, dict[str, list[Any]]]] = {}
            for block, ms in blocks.items():
                ac = aircraft(ms[0])
                by_aircraft.setdefault(id(ac), (ac, {}))[1][block] = ms
            outcomes = {}
            with Engine() as engine, warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # the result says it; printed below
                for ac, group in by_aircraft.values():
                    for done in calibrate_blocks(db, engine, group, ac, merged, run_id, quiet=args.quiet,
                                                 own=[b for b in group if b.startswith("maneuver ")]):
                        outcomes[done.block] = done
            for block in blocks:
                res = outcomes[block]
                entry: dict[str, Any] = {"block": block, "maneuvers": res.maneuvers}
                not_selected = sorted(members.get(block, set()) - set(res.maneuvers))
                if not_selected:
                    # the block's heading-change turn and other axes carry information the
                    # selection lacks: say so, the estimates may be poorly determined
                    entry["left_out"] = not_selected
                    log.warning("block %s: calibrating %d of its maneuvers; not selected: %s", block,
                                len(res.maneuvers), ", ".join(not_selected))
                if res.calibration is None:
                    entry.update(success=False, error=f"calibrate: {res.error}", corrected=[])
                    log.error("block %s: calibrate: %s", block, res.error)
                    blocks_out.append(entry)
                    continue
                entry.update({**res.payload, "calibration_record": res.record,
                              "corrected": [{"maneuver": m, "revision": v} for m, v in res.corrected.items()]})
                entry["block"] = block
                if res.left_out:
                    entry["left_out_of_fit"] = {m: f"unrepaired dropouts in {', '.join(g)}" for m, g in res.left_out.items()}
                if res.not_applied:
                    entry["not_applied"] = dict(res.not_applied)
                if not res.success:
                    entry["error"] = (f"calibration not applied ({res.payload['message']}); "
                                      f"{', '.join(res.maneuvers)} left uncorrected")
                    log.warning("block %s: %s", block, entry["error"])
                blocks_out.append(entry)
            ok = not errors and all(b["success"] for b in blocks_out)
            status = "ok" if ok else "partial"
        finally:
            db.finish_run(run_id, status)
    t = Table(title=f"calibrate ({run_id})")
    for col in ("block", "maneuvers", "result", "estimates (value ± std)", "wind n, e [m/s]"):
        t.add_column(col)
    for b in blocks_out:
        if b["success"]:
            pars = b["parameters"]
            est = ", ".join(f"{k}={v['value']:.4g}±{v['std']:.2g}" for k, v in pars.items()
                            if "[" not in k and not k.startswith("w_"))
            wind = ", ".join(f"{pars[k]['value']:.2f}±{pars[k]['std']:.2f}" if k in pars else "held"
                             for k in ("w_n", "w_e"))
            note = f" (block members not selected: {', '.join(b['left_out'])})" if b.get("left_out") else ""
            if b.get("undetermined"):
                note += f"; held, not determined: {', '.join(b['undetermined'])} (below)"
            t.add_row(b["block"], " ".join(b["maneuvers"]), "[green]converged[/green]", est + note, wind)
        else:
            t.add_row(b["block"], " ".join(b["maneuvers"]), "[red]FAILED[/red]", b["error"], "-")
    for mid, msg in errors.items():
        t.add_row("-", mid, "[red]FAILED[/red]", msg, "-")
    _print(args, t)
    for b in blocks_out:
        for line in undetermined_lines(b.get("undetermined") or {}):
            _print(args, f"block {b['block']}: {line}")
    write_json(args.json, {"run_id": run_id, "stage": "calibrate", "options": options.to_dict(), "blocks": blocks_out,
                           "errors": errors})
    return 0 if not errors and all(b["success"] for b in blocks_out) else 1
