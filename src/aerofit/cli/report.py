"""``aerofit report``: the customer report (one self-contained HTML file) of the stored results."""

from __future__ import annotations

import argparse

from .._cliutil import console
from ..errors import SchemaError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("report", help="the HTML report of the stored results (of the database, or of one group)",
                       description="Write the customer report of the stored results: one self-contained HTML file "
                                   "(figures inline; click a figure to enlarge it).  With --group NAME, the report "
                                   "of that analysis group alone: its maneuvers, its fits, the output-error "
                                   "corrections of its maneuvers and their validation, scored over them.")
    p.add_argument("--out", default="report.html", metavar="FILE", help="report file (default report.html)")
    p.add_argument("--model", metavar="NAME", help="stored updated model (e.g. s3b-demo-updated; with --campaign "
                                                   "NAME: default NAME-updated)")
    p.add_argument("--baseline", required=True, metavar="FILE.toml", help="baseline model file")
    p.add_argument("--group", metavar="NAME",
                   help="the report of this analysis group only (`aerofit db group list`); default: the whole database")
    p.add_argument("--campaign", metavar="NAME",
                   help="the report stage of `aerofit run`: recorded as a run of the database, titled NAME")
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..aero.model import AeroModel
    from ..store.database import Database
    from ..workflow.models import load_model_record
    from ..workflow.report import build_report_from_db

    baseline = AeroModel.from_toml(args.baseline)
    if args.campaign:
        from ..workflow.stages import report as runner
        from ..workflow.workspace import Workspace

        with Database.open(args.db) as db:
            rec = runner.run(Workspace(db, args.campaign, quiet=args.quiet), baseline, Path(args.out), model=args.model,
                             group=args.group)
        out = Path(rec.summary["report"])
    else:
        if not args.model:
            raise SchemaError("aerofit report: give --model NAME (or --campaign NAME)")
        with Database.open(args.db) as db:
            out = build_report_from_db(db, args.out, campaign=args.model, baseline=baseline,
                                       updated=load_model_record(db, args.model), group=args.group)
    if not args.quiet:
        console.print(f"report: [bold]{out}[/bold]")
    return 0
