"""Output error per maneuver through the 6-DOF simulation, averaged per Mach point: the
directional corrections of the model ``NAME-ee``, stored as the model ``NAME-oe``.

In a campaign of longitudinal-only records (:mod:`aerofit.preprocess.axes`) the parameters of
the lateral coefficients (``CY``, ``Cl``, ``Cn``) and the lateral outputs no record has are left
out, and the summary's ``skipped`` says so; with no parameter left the stage fits nothing and
``NAME-oe`` is ``NAME-ee`` unchanged."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace as dc_replace
from typing import Any

from ...aero.model import AeroModel
from ...aircraft import Aircraft
from ...parallel import Engine, local_database
from ..options import OutputErrorStageOptions
from ..workspace import RECONSTRUCTED, StageRecord, Workspace, fingerprint
from .equation_error import model_name as ee_model_name

# six-degree-of-freedom trim (aileron and rudder trimmed against the roll-off bias), flown in each
# maneuver's calibrated wind history (block wind and estimated slow gusts)
SIM_OPTIONS: dict[str, Any] = {"trim": "general", "calibrated_wind": True}
# outputs of the lateral motion: left out where longitudinal-only records do not have them
LATERAL_OUTPUTS = ("beta", "p", "r", "phi", "psi", "ay")


def model_name(campaign: str) -> str:
    return f"{campaign}-oe"


def lateral_parameter(name: str) -> bool:
    """Whether parameter *name* (``Cn_beta``, ``Cl_s_pshat``, an increment ``dCn_beta``) is of a lateral coefficient."""
    from .equation_error import LATERAL_COEFFICIENTS

    return name.removeprefix("d").split("_", 1)[0] in LATERAL_COEFFICIENTS


def longitudinal_options(ws: Workspace, ids: list[str], options: OutputErrorStageOptions
                         ) -> tuple[OutputErrorStageOptions, dict[str, str]]:
    """*options* without what the lateral axis of longitudinal-only records (all of *ids*) cannot
    give, and what was left out with why (``{}`` when the records have lateral channels)."""
    if not ws.longitudinal_only(ids, RECONSTRUCTED):
        return options, {}
    why = "the records are longitudinal-only (no lateral channels)"
    recorded = set().union(*(ws.channels(i, RECONSTRUCTED) for i in ids))
    params = [p for p in options.estimate if lateral_parameter(p)]
    outs = [o for o in options.outputs if o in LATERAL_OUTPUTS and o not in recorded]
    skipped = {}
    if params:
        skipped["lateral parameters"] = f"{', '.join(params)} not corrected: {why}"
    if outs:
        skipped["lateral outputs"] = f"{', '.join(outs)} not fitted: {why}"
    return dc_replace(options, estimate=tuple(p for p in options.estimate if p not in params),
                      outputs=tuple(o for o in options.outputs if o not in outs)), skipped


def output_error_stored(item: tuple[str, int], db_path: str, run_id: str, model: AeroModel, aircraft: Aircraft,
                        estimator: Any, sim_options: Mapping[str, Any], uncertainty: Sequence[str] = (),
                        draws: int = 16) -> Any:
    """Fit *estimator*'s corrections on maneuver ``item = (id, revision)`` (a task): its
    OutputErrorResult, with the *uncertainty* sources propagated into ``std_total``, also stored
    as ``output_error/<id>`` of the run (a rerun replaces it, never adds a second)."""
    mid, rev = item
    db = local_database(db_path)
    man = db.maneuver(mid, rev)
    r = estimator.fit(model, [man], aircraft, **dict(sim_options))
    if r.success and uncertainty:
        from ..calibrations import propagate_oe_uncertainty

        r = propagate_oe_uncertainty(db, estimator, r, model, man, aircraft, uncertainty, draws=draws,
                                     **dict(sim_options))
    db.save_result(run_id, f"output_error/{mid}", r.to_dict())
    return r


def run(ws: Workspace, engine: Engine, options: OutputErrorStageOptions) -> StageRecord:
    """Correct ``<campaign>-ee`` on the maneuvers of *options*' types; stores ``<campaign>-oe``."""
    from ...estimate.output_error.estimator import OutputErrorEstimator, OutputErrorResult, average_by_mach

    ee_name, oe_name = ee_model_name(ws.campaign), model_name(ws.campaign)
    metas = ws.meta()
    ids = [i for i in ws.ids_with(RECONSTRUCTED) if metas[i].get("maneuver_type") in options.maneuver_types]
    options, skipped = longitudinal_options(ws, ids, options)
    sim_options = dict(SIM_OPTIONS)
    if options.trim != "general" or options.controls != "about_trim":  # (the stored runs of the default keep their key)
        sim_options.update(trim=options.trim, controls=options.controls)
    unc = list(options.uncertainty)
    fp = fingerprint("output_error", ws.data_state(ids, RECONSTRUCTED), ws.model_hash(ee_name),
                     list(options.estimate), list(options.outputs), sim_options,
                     *([unc, options.turbulence_draws] if unc else []),
                     *([options.solver] if options.solver != "nl2sol" else []),
                     # (the estimator's further settings only where set: the stored runs of the
                     # default keep their key)
                     *([options.estimator_options()]
                       if options.method != "output-error" or options.initial_states or options.output_biases
                       else []))

    def body(run_id: str) -> dict[str, Any]:
        ee = ws.stored_model(ee_name)
        if skipped and not options.estimate:  # nothing left to correct: the equation-error model stands
            skipped["output error"] = "no parameter to correct: the equation-error model is stored unchanged"
            version = ws.db.save_model(oe_name, {"model": AeroModel(
                ee.terms, ee.force_axes, ee.moment_axes, oe_name, ee.metadata).to_dict()}, run_id, parent=ee_name)
            return {"maneuvers": {}, "failed": [], "skipped": skipped, "model": {"name": oe_name, "version": version}}
        est = OutputErrorEstimator(list(options.estimate), list(options.outputs), **options.estimator_options())
        items = [(i, ws.revision(i, RECONSTRUCTED).rev) for i in ids]
        results = ws.map(engine, output_error_stored, items, ids, "output error",
                         (ws.db_path, run_id, engine.share(ee), ws.on_workers(engine, "aircraft", ws.aircraft), est,
                          sim_options, tuple(unc), options.turbulence_draws))
        per: dict[str, Any] = {}
        for mid, r in zip(ids, results, strict=True):
            if isinstance(r, OutputErrorResult):
                per[mid] = r.to_dict()  # the task stored it
            else:
                per[mid] = {"success": False, "message": str(r)}
        avg = average_by_mach(results)
        corrected = avg.corrected_model(ee, name=oe_name)
        version = ws.db.save_model(oe_name, {"model": corrected.to_dict()}, run_id, parent=ee_name)
        ws.artifacts["mach_average"] = avg
        return {"maneuvers": per, "mach_average": avg.to_dict(), "failed": list(avg.excluded),
                **({"skipped": skipped} if skipped else {}), "model": {"name": oe_name, "version": version}}

    return ws.stage("output_error", fp, body)
