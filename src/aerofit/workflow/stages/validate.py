"""Validation: fly every PID maneuver with the baseline and the updated model in its calibrated
wind, score each against flight (Theil F, Part 60 tolerances), held-out maneuvers apart.  A
campaign of longitudinal-only records is scored on the longitudinal axis; the summary's
``skipped`` says why the lateral-directional one is not."""

from __future__ import annotations

from typing import Any

from ...aero.model import AeroModel
from ..options import ValidateStageOptions
from ..workspace import RECONSTRUCTED, StageRecord, Workspace, fingerprint
from .blend import model_name as updated_model_name

NOT_FLOWN = ("heading_turn",)  # the calibration's heading-change turns: no aerodynamic content to score


def run(ws: Workspace, baseline: AeroModel, options: ValidateStageOptions, model: str | None = None) -> StageRecord:
    """Score *baseline* and the stored *model* (default ``<campaign>-updated``) against flight."""
    from ...validate.compare import compare_models
    from ..calibrations import calibrated_wind_histories

    upd = model or updated_model_name(ws.campaign)
    ids = ws.ids_with(RECONSTRUCTED)
    metas = ws.meta()
    pid = [i for i in ids if metas[i].get("maneuver_type") not in NOT_FLOWN]
    fp = fingerprint("validate", ws.model_hash(upd), ws.data_state(pid, RECONSTRUCTED), baseline.to_dict(),
                     *([options.to_dict()] if options != ValidateStageOptions() else []))

    def body(run_id: str) -> dict[str, Any]:
        models = {"baseline": baseline, "updated": ws.stored_model(upd)}
        ms = [ws.load(i, RECONSTRUCTED) for i in pid]
        winds = calibrated_wind_histories(ws.db, ms)
        holdout = [i for i in pid if metas[i].get("maneuver_type") in options.holdout_types]
        res = compare_models(models, ms, ws.aircraft, holdout=holdout, winds=winds,
                             thrust="engine" if options.thrust == "engine" else "recorded")
        ws.artifacts["validation"] = res
        d = res.to_dict()
        for v in d["maneuvers"]:
            ws.db.save_result(run_id, f"validate/{v['maneuver']}", v)
        skipped = ({"lateral-directional": "lateral-directional validation not scored: the records are "
                                           "longitudinal-only (no lateral channels)"}
                   if ws.longitudinal_only(pid, RECONSTRUCTED) else {})
        return {"summary": d["summary"], "summary_holdout": d["summary_holdout"], "holdout": holdout,
                **({"skipped": skipped} if skipped else {})}

    return ws.stage("validate", fp, body)
