"""``aerofit demo`` and ``aerofit run``: the whole pipeline (:mod:`aerofit.workflow.pipeline`)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from .._cliutil import add_json_option, console, write_json

log = logging.getLogger(__name__)


def _engine_options(p: argparse.ArgumentParser, auto_workers: bool = False) -> None:
    g = p.add_mutually_exclusive_group()
    extra = (" (default: one per core, up to 4, when Dask is installed and there are two or more cores; "
             "0 runs every stage in this process)") if auto_workers else " (0: in this process, the default)"
    g.add_argument("--workers", type=int, metavar="N", help="run per-maneuver stages on a local Dask cluster of N workers"
                   + extra)
    g.add_argument("--scheduler", metavar="ADDRESS", help="run per-maneuver stages on an existing Dask scheduler")


def _recompute_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--recompute", nargs="*", metavar="STAGE",
                   help="recompute instead of reusing stored results: every stage (no argument) or the named ones")
    p.add_argument("--stop-after", metavar="STAGE", help="stop after this stage")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="whole pipeline on the bundled S-3B-class campaign",
                       description="Generate the bundled S-3B-class flight-test campaign and run every stage: "
                                   "preprocess, calibrate, reconstruct, equation error, output error, blend, "
                                   "validate, report.  The database goes to DIR/aerofit-db unless --db is given.")
    p.add_argument("--out", default="aerofit-demo", metavar="DIR", help="output directory (default ./aerofit-demo)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    _engine_options(p, auto_workers=True)
    _recompute_option(p)
    add_json_option(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("run", help="whole pipeline on your own campaign definition",
                       description="Run every stage on the campaign defined in CAMPAIGN.toml "
                                   "(see aerofit.pipeline.CampaignSpec for the format).")
    p.add_argument("campaign", metavar="CAMPAIGN.toml")
    p.add_argument("--out", default="aerofit-out", metavar="DIR", help="output directory (default ./aerofit-out)")
    _engine_options(p)
    _recompute_option(p)
    add_json_option(p)
    p.set_defaults(func=cmd_run)


def _options(args: argparse.Namespace, db: Path) -> Any:
    from ..workflow.pipeline import STAGES, PipelineOptions

    if args.recompute is None:
        recompute: bool | frozenset[str] = False
    elif not args.recompute:
        recompute = True
    else:
        bad = [s for s in args.recompute if s not in STAGES]
        if bad:
            raise SystemExit(f"aerofit: unknown stage(s) {bad} for --recompute; stages: {', '.join(STAGES)}")
        recompute = frozenset(args.recompute)
    if args.stop_after and args.stop_after not in STAGES:
        raise SystemExit(f"aerofit: unknown stage {args.stop_after!r} for --stop-after; stages: {', '.join(STAGES)}")
    return PipelineOptions(db=db, out=Path(args.out), recompute=recompute, workers=args.workers,
                           scheduler=args.scheduler, quiet=args.quiet, stop_after=args.stop_after)


def _announce(quiet: bool) -> Any:
    def on_stage(stage: str, msg: str) -> None:
        if not quiet and msg != "start":
            console.print(f"[bold]{stage:<15}[/bold] {msg}")
    return on_stage


def print_summary(result: Any) -> None:
    from rich.table import Table

    t = Table(title="stages")
    for c in ("stage", "seconds", "reused"):
        t.add_column(c)
    for s in result.stages:
        t.add_row(s.stage, f"{s.seconds:.1f}", "yes" if s.reused else "")
    console.print(t)
    try:
        ee = result.stage("equation_error").summary
        t = Table(title="equation error: Theil F [%] per axis and group")
        for c in ("group", "coefficient", "F", "Ub", "Uv", "Uc"):
            t.add_column(c)
        for g, per in ee.get("fits", {}).items():
            for c, r in per.items():
                f = r.get("fit", {})
                t.add_row(g, c, *(f"{f.get(k, float('nan')):.3g}" if f.get(k) is not None else "–"
                                  for k in ("F", "Ub", "Uv", "Uc")))
        console.print(t)
    except KeyError:
        pass
    try:
        val = result.stage("validate").summary
        t = Table(title="validation against flight: mean Theil F [%] (checks passed)")
        for c in ("set", "axis", "original model", "updated model"):
            t.add_column(c)
        for label, key in (("all", "summary"), ("held out", "summary_holdout")):
            for axis, per in val.get(key, {}).items():
                b, u = per["baseline"], per["updated"]
                t.add_row(label, axis,
                          f"{b['F']:.3g} ({int(b['checks_passed'])}/{int(b['checks_total'])})" if b["F"] is not None else "–",
                          f"{u['F']:.3g} ({int(u['checks_passed'])}/{int(u['checks_total'])})" if u["F"] is not None else "–")
        console.print(t)
    except KeyError:
        pass
    for title, what, per_stage in (("not run: no data for them", "what", result.skipped()),
                                   ("left out or failed, per item (the run went on with the rest)", "item",
                                    result.failures())):
        if per_stage:
            t = Table(title=title)
            for c in ("stage", what, "why"):
                t.add_column(c)
            for stage, per in per_stage.items():
                for key, why in per.items():
                    t.add_row(stage, key, why)
            console.print(t)
    if result.report:
        console.print(f"report: [bold]{result.report}[/bold]")
    console.print(f"total {result.seconds:.1f} s")


def local_workers() -> int:
    """Workers of the demo's default local cluster: one per core this process may use (up to 4),
    0 (in process) on one core or without Dask.  The demo's per-maneuver stages (calibration
    blocks, output-error fits) are independent, so they scale with the workers."""
    import importlib.util
    import os

    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    if cores < 2 or importlib.util.find_spec("distributed") is None:
        return 0
    return min(cores, 4)


def cmd_demo(args: argparse.Namespace) -> int:
    from ..workflow.pipeline import run_pipeline
    from ..workflow.spec import demo_spec

    if args.workers is None and args.scheduler is None:
        args.workers = local_workers()
    db = Path(args.out) / "aerofit-db" if args.db == "aerofit-db" else Path(args.db)
    result = run_pipeline(demo_spec(args.seed), _options(args, db), _announce(args.quiet))
    if not args.quiet:
        print_summary(result)
    write_json(args.json, result.to_dict())
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from ..workflow.pipeline import run_pipeline
    from ..workflow.spec import CampaignSpec

    spec = CampaignSpec.from_toml(args.campaign)
    result = run_pipeline(spec, _options(args, Path(args.db)), _announce(args.quiet))
    if not args.quiet:
        print_summary(result)
    write_json(args.json, result.to_dict())
    return 0
