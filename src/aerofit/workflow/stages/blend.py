"""Blend the identified model ``NAME-oe`` into the baseline database: the full-envelope model
``NAME-updated``.  The identified terms hold where the estimation maneuvers flew (their
envelopes), the baseline elsewhere, with a smooth transition band."""

from __future__ import annotations

from dataclasses import replace as dc_replace
from typing import Any

from ...aero.model import AeroModel
from ...errors import DataError, NotFoundError
from ..options import BlendStageOptions
from ..workspace import RECONSTRUCTED, StageRecord, Workspace, fingerprint
from .equation_error import model_name as ee_model_name
from .output_error import model_name as oe_model_name

ENVELOPE_VARIABLES = ("alpha", "mach")  # aerofit.aero.blend.attach_envelopes' default


def model_name(campaign: str) -> str:
    return f"{campaign}-updated"


def fitted_maneuvers(ws: Workspace, ee_name: str) -> list[str]:
    """The maneuvers the equation-error run that stored *ee_name* fitted (sorted): where the
    identified model was flown, so where its envelopes are."""
    rec = ws.db.model_record(ee_name)
    if rec.run_id is None:
        raise NotFoundError(f"model {ee_name!r} was not stored by an equation-error run: "
                            "its estimation maneuvers (the envelopes of the blend) are unknown")
    fits = ws.db.load_result(rec.run_id, "summary").get("fits", {})
    return sorted({m for per in fits.values() for r in per.values() for m in r.get("maneuvers", [])})


def run(ws: Workspace, baseline: AeroModel, options: BlendStageOptions) -> StageRecord:
    """Blend ``<campaign>-oe`` into *baseline*; stores ``<campaign>-updated``."""
    from ...aero.blend import attach_envelopes, blend
    from ...aero.model import compute_variables

    oe_name = oe_model_name(ws.campaign)
    est_ids = fitted_maneuvers(ws, ee_model_name(ws.campaign))
    fp = fingerprint("blend", ws.model_hash(oe_name), baseline.to_dict(), dict(options.band),
                     ws.data_state(est_ids, RECONSTRUCTED))
    name = model_name(ws.campaign)

    def body(run_id: str) -> dict[str, Any]:
        ident = ws.stored_model(oe_name)
        geo = ws.aircraft.geometry
        datasets = []
        # the envelopes bound alpha and Mach (attach_envelopes' variables) also where no term of
        # the identified model varies with them (a model of constant derivatives)
        needed = ident.required_variables() | set(ENVELOPE_VARIABLES)
        for mid in est_ids:
            m = ws.load(mid, RECONSTRUCTED)
            meta = m.meta.to_dict()
            chans = {k: m.data[k] for k in m.data}
            datasets.append((compute_variables(chans, geo.b, geo.cbar, meta, needed), meta))
        # a term no maneuver supports (an increment for a configuration not flown) kept its
        # a-priori value: it is held as such, and the baseline stays in charge there
        unsupported = []
        for t in ident.terms:
            if t.fixed:
                continue
            try:
                attach_envelopes(AeroModel([t], ident.force_axes, ident.moment_axes, ident.name), datasets,
                                 ENVELOPE_VARIABLES)
            except DataError:
                unsupported.append(t.name)
        if unsupported:
            ident = AeroModel([dc_replace(t, fixed=True) if t.name in unsupported else t for t in ident.terms],
                              ident.force_axes, ident.moment_axes, ident.name, ident.metadata)
        ident = attach_envelopes(ident, datasets, ENVELOPE_VARIABLES)
        res = blend(baseline, ident, options.band, name=name)
        version = ws.db.save_model(name, {"model": res.model.to_dict()}, run_id, parent=oe_name)
        ws.artifacts["blend"] = res
        return {"model": {"name": name, "version": version},
                "checks": getattr(res, "checks", {}), "unsupported_terms": unsupported}

    return ws.stage("blend", fp, body)
