"""The customer report: one self-contained HTML file from what the database holds."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from ...aero.model import AeroModel
from ..workspace import StageRecord, Workspace, fingerprint
from .blend import model_name as updated_model_name


def validation_flights(ws: Workspace) -> tuple[str, dict[str, dict[str, Any]]] | None:
    """The flights the validate stage made in this workspace (its run id, and per maneuver per
    model the FlownManeuver), so the report draws them instead of flying every maneuver again;
    None where the stage did not fly in this process (its stored run was reused, or it did not
    run), and the report flies what it draws."""
    res = ws.artifacts.get("validation")
    rec = next((r for r in reversed(ws.records) if r.stage == "validate"), None)
    if res is None or rec is None or rec.reused:
        return None
    return rec.run_id, {v.maneuver_id: dict(v.flown) for v in res.maneuvers}


def run(ws: Workspace, baseline: AeroModel, path: Path, model: str | None = None,
        group: str | None = None) -> StageRecord:
    """Write the report of the newest stored stage runs to *path* (always rebuilt); with
    *group*, the report of that analysis group alone."""
    from ..report import build_report_from_db

    upd = model or updated_model_name(ws.campaign)
    fp = fingerprint("report", [(r.stage, r.run_id) for r in ws.records], time.time(), *([group] if group else []))

    def body(run_id: str) -> dict[str, Any]:
        out = build_report_from_db(ws.db, path, campaign=ws.campaign, baseline=baseline,
                                   updated=ws.stored_model(upd), group=group, flights=validation_flights(ws))
        return {"report": str(out), **({"group": group} if group else {})}

    return ws.stage("report", fp, body)
