"""Equation error over the campaign's analysis groups: the base model on each axis's base group,
frozen, then the configuration increments on the axis's other groups (names ending ``-lon`` /
``-lat``).  Stores every fit and the model ``NAME-ee``.  The band is the campaign's
``[estimation] band_hz`` where given, else chosen per fit from the data (``"auto"``).

An axis no reconstructed maneuver has a coefficient of (the lateral axis of a campaign of
longitudinal-only records, :mod:`aerofit.preprocess.axes`) is not fitted: the summary's
``skipped`` names it and why, and ``NAME-ee`` has no terms of it (a-priori values are not
identified results; the blend leaves that axis to the baseline)."""

from __future__ import annotations

import logging
from typing import Any, Literal

import numpy as np

from ...aero.model import AeroModel
from ...errors import AerofitError
from ..options import EquationErrorStageOptions
from ..workspace import RECONSTRUCTED, StageRecord, Workspace, fingerprint

log = logging.getLogger("aerofit.workflow")

LONGITUDINAL_COEFFICIENTS = ("CL", "CD", "Cm")
LATERAL_COEFFICIENTS = ("CY", "Cl", "Cn")
AXES = {"longitudinal": LONGITUDINAL_COEFFICIENTS, "lateral": LATERAL_COEFFICIENTS}


def skipped_axes(ws: Workspace) -> dict[str, str]:
    """The axes no reconstructed maneuver has a coefficient of, each with why it is not fitted."""
    from ...preprocess.axes import LATERAL_CHANNELS

    have: set[str] = set()
    for i in ws.ids_with(RECONSTRUCTED):
        have |= ws.channels(i, RECONSTRUCTED)
    out = {}
    for ax, coefs in AXES.items():
        if not have & set(coefs):
            why = f"no reconstructed maneuver has {', '.join(coefs)}"
            if ax == "lateral":
                why += f" (longitudinal-only records: none of {', '.join(LATERAL_CHANNELS)} recorded)"
            out[ax] = f"{ax} axis not fitted: {why}"
    return out


def groups_of_axis(ws: Workspace, axis: str, options: EquationErrorStageOptions) -> list[str]:
    """The base group of *axis* first, then the axis's other groups in name order."""
    suffix = "-lon" if axis == "longitudinal" else "-lat"
    names = sorted(ws.db.groups())
    base = options.base_groups[axis if axis == "longitudinal" else "lateral"]
    return [base] + [g for g in names if g.endswith(suffix) and g != base]


def estimation_ids(ws: Workspace, group: str, options: EquationErrorStageOptions) -> list[str]:
    """The reconstructed maneuvers of *group* that are not of a held-out type."""
    metas = ws.meta()
    return [i for i in ws.ids_with(RECONSTRUCTED, ws.db.group(group))
            if metas[i].get("maneuver_type") not in options.holdout_types]


def all_estimation_ids(ws: Workspace, options: EquationErrorStageOptions) -> list[str]:
    """Every maneuver the stage fits, over the axes it fits (sorted)."""
    skipped = skipped_axes(ws)
    return sorted({i for ax in AXES if ax not in skipped for g in groups_of_axis(ws, ax, options)
                   for i in estimation_ids(ws, g, options)})


def model_name(campaign: str) -> str:
    return f"{campaign}-ee"


def run(ws: Workspace, model: AeroModel, options: EquationErrorStageOptions) -> StageRecord:
    """Fit *model*'s structure to the campaign; stores the model ``<campaign>-ee``."""
    from ...estimate.equation_error.increments import fit_groups
    from ...estimate.equation_error.regression import EquationError
    from ..models import group_data

    # the band: as the campaign gives it, else chosen per fit from the data's noise spectrum
    # (EquationError(band_hz="auto")); every frequency biases the rate and control derivatives
    # on noisy records
    band: float | Literal["auto"] | None = (
        "auto" if options.band_hz in (None, "auto") else None if options.band_hz == "none" else float(options.band_hz))
    skipped = skipped_axes(ws)
    if len(skipped) == len(AXES):
        raise AerofitError("equation error: no reconstructed maneuver has a coefficient to fit ("
                           + "; ".join(skipped.values()) + "): run the reconstruct stage first")
    groups = {ax: groups_of_axis(ws, ax, options) for ax in AXES if ax not in skipped}
    all_ids = sorted({i for gs in groups.values() for g in gs for i in estimation_ids(ws, g, options)})
    fp = fingerprint("equation_error", ws.data_state(all_ids, RECONSTRUCTED), model.to_dict(), groups,
                     list(options.uncertainty), band)
    name = model_name(ws.campaign)

    def body(run_id: str) -> dict[str, Any]:
        current = model
        out: dict[str, Any] = {"groups": {}, "increments": [], "fits": {}}
        if skipped:
            out["skipped"] = dict(skipped)
            for why in skipped.values():
                log.info("equation error: %s", why)
        for ax, coefs in AXES.items():
            if ax in skipped:
                continue
            data, fitted = {}, {}
            for g in groups[ax]:
                ms = [ws.load(i, RECONSTRUCTED) for i in estimation_ids(ws, g, options)]
                if ms:
                    data[g] = group_data(ws.db, current, g, coefs, aircraft=ws.aircraft, maneuvers=ms)
                    fitted[g] = ms
            # samples left non-finite by long dropout gaps are dropped (and counted), not fitted
            est = EquationError(drop_nonfinite=True, band_hz=band)
            wf = fit_groups(current, data, base_group=groups[ax][0], coefficients=list(coefs), estimator=est)
            if "calibration" in options.uncertainty:
                from .. import calibrations as wcal

                try:
                    wf = wcal.propagate_from_database(ws.db, wf, fitted, ws.aircraft, estimator=est)
                except (AerofitError, ValueError, np.linalg.LinAlgError) as exc:
                    # the fits stand; only their σ total is missing, and the summary says why
                    msg = f"{ax}: calibration uncertainty not propagated ({type(exc).__name__}: {exc})"
                    log.warning("equation error %s", msg)
                    out.setdefault("notes", []).append(msg)
            current = wf.model
            for g, fits in {wf.base_group: wf.base_fits, **wf.group_fits}.items():
                for c, r in fits.items():
                    ws.db.save_result(run_id, f"equation_error/{g}/{c}", r.to_dict(extended=True))
                    out["fits"].setdefault(g, {})[c] = r.to_dict()
            out["increments"] += [i.to_dict() for i in wf.increments]
            out["groups"][ax] = groups[ax]
        dropped = [t.name for t in current.terms if any(t.coefficient in AXES[ax] for ax in skipped)]
        if dropped:  # the structure's terms of an axis without data: not identified, not kept
            current = AeroModel([t for t in current.terms if t.name not in dropped], current.force_axes,
                                current.moment_axes, current.name, current.metadata)
            out["skipped"]["terms"] = f"{', '.join(dropped)}: not in {name} (no data for their axis)"
        version = ws.db.save_model(name, {"model": current.to_dict()}, run_id)
        out["model"] = {"name": name, "version": version}
        return out

    return ws.stage("equation_error", fp, body)
