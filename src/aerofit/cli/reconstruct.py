"""``aerofit reconstruct``: total coefficients of maneuvers in the database (docs/CLI.md).

Reads each maneuver's newest ``calibrate`` or ``preprocess`` revision (uncorrected data where a
block's calibration failed, which the summary shows in the ``from`` column) and stores the
history with the coefficient channels as a derived revision (stage ``"reconstruct"``).  A
maneuver that lacks a channel is reported with the channel and the step that needs it; the exit
status is then 1.
"""

from __future__ import annotations

import argparse
import logging
from typing import Any

from rich.table import Table

from .._cliutil import add_json_option, print_table, write_json
from ._stage import add_campaign_options, options_from, per_maneuver_campaign_stage
from .preprocess import AircraftCache, add_selection_options, newest_revision, per_maneuver_run

log = logging.getLogger(__name__)

SHOWN = ("CL", "CD", "CY", "Cl", "Cm", "Cn")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "reconstruct", help="total force and moment coefficients (CX CY CZ CL CD Cl Cm Cn)",
        description="Reconstruct total aerodynamic coefficients about the aerodynamic reference point from the "
                    "calibrated (else preprocessed) revisions; stores derived revisions 'reconstruct'.",
    )
    add_selection_options(p)
    p.add_argument("--no-engine-gyro", action="store_true", help="leave out the engine gyroscopic term")
    p.add_argument("--accel-at", choices=("auto", "imu", "cg"), default=None,
                   help="where the accelerometer channels are (default: auto)")
    add_campaign_options(p, "reconstruct", engine=True)
    add_json_option(p)
    p.set_defaults(func=cmd_reconstruct)


def cmd_reconstruct(args: argparse.Namespace) -> int:
    from ..reconstruct.coefficients import ReconstructOptions, reconstruct
    from ..store.database import Database

    kw: dict[str, Any] = {}
    if args.no_engine_gyro:
        kw["engine_gyro"] = False
    if args.accel_at is not None:
        kw["accel_at"] = args.accel_at
    merged = options_from(args, "reconstruct", kw)
    options = ReconstructOptions(**merged)
    if args.campaign:
        from ..workflow.stages import reconstruct as runner

        return per_maneuver_campaign_stage(args, "reconstruct", lambda ws, engine: runner.run(ws, engine, options), merged)
    with Database.open(args.db) as db:
        aircraft = AircraftCache(db, args.aircraft)

        def one(mid: str, run_id: str) -> dict[str, Any]:
            src = newest_revision(db, mid, ("calibrate", "preprocess"))
            m = db.maneuver(mid, src.rev)
            res = reconstruct(m, aircraft(m), options)
            rev = db.add_derived(mid, res.data, src.rev, run_id, "reconstruct")
            return {"from": {"revision": src.rev, "stage": src.stage}, "revision": rev, **res.to_dict()}

        run_id, rows = per_maneuver_run(db, args, "reconstruct", options.to_dict(), one)
    t = Table(title=f"reconstruct ({run_id}): mean ± std")
    for col in ("maneuver", "from", "samples", *SHOWN):
        t.add_column(col)
    for r in rows:
        if r["ok"]:
            c = r["coefficients"]
            frm = r["from"]["stage"] + ("" if r["from"]["stage"] == "calibrate" else " [yellow](uncorrected)[/yellow]")
            # a longitudinal-only record has no CY Cl Cn: "-" there
            t.add_row(r["maneuver"], frm, str(r["n"]),
                      *(f"{c[k]['mean']:.4f}±{c[k]['std']:.4f}" if k in c else "-" for k in SHOWN))
        else:
            t.add_row(r["maneuver"], "-", "-", f"[red]FAILED[/red] {r['error']}", *([""] * (len(SHOWN) - 1)))
    if not args.quiet:
        print_table(t)  # ids in full, however narrow the terminal
    write_json(args.json, {"run_id": run_id, "stage": "reconstruct", "options": options.to_dict(), "maneuvers": rows})
    return 0 if all(r["ok"] for r in rows) else 1
