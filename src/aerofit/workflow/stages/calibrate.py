"""Calibrate (data compatibility) per block, apply each converged, plausible calibration.

The maneuvers of a block (metadata ``block``; a maneuver without one is its own block) are
fitted together on their ``preprocess`` revisions.  The runner's policy, the same from
``aerofit run`` and ``aerofit calibrate --campaign``:

* a maneuver with a long unrepaired gap in an inertial channel is left out of its block's fit
  (the kinematic integration needs complete inertial data); the block's calibration is still
  applied to it;
* a calibration that converged to values no instrument has (a scale factor beyond ±50 %, a time
  skew beyond ±0.3 s) is refitted once without the parameters that ran away; if that fails too
  it is stored as not successful and not applied;
* each result is stored as a calibration record of its block, and each corrected history as a
  revision ``calibrate``; a maneuver the correction cannot take stays uncorrected and the
  summary says so;
* a parameter the block's maneuvers do not determine is held at zero by the calibration itself
  (option ``hold_undetermined``): the summary lists it per block (``undetermined``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...aircraft import Aircraft
from ...errors import AerofitError
from ...parallel import Engine, TaskFailure, local_database
from ..workspace import StageRecord, Workspace, fingerprint

log = logging.getLogger("aerofit.workflow")

# Plausibility limits of a calibration (flight-test practice): vane scale factors within ±50 %,
# time skews within the ±0.3 s a recorder can be off; beyond them the fit has found a
# non-physical minimum (e.g. a skew trading against a scale factor) and correcting the data
# with it would do harm.
MAX_SCALE = 0.5
MAX_SKEW = 0.3


def calibrate_stored(item: tuple[str, list[tuple[str, int]]], db_path: str, aircraft: Aircraft,
                     options: Mapping[str, Any]) -> Any:
    """Calibrate one block from its members' ``(id, revision)`` (a task); the Calibration (stored by the caller)."""
    from ...preprocess import CompatibilityOptions, calibrate

    block, members = item
    db = local_database(db_path)
    return calibrate([db.maneuver(m, rev) for m, rev in members], aircraft, CompatibilityOptions.from_dict(options),
                     block=block)


def implausible(cal: Any) -> list[str]:
    """The estimates of *cal* beyond the plausibility limits, described."""
    bad = []
    for name, (value, _std) in cal.estimates().items():
        base = name.split("[")[0]
        if base.startswith("k_") and abs(value) > MAX_SCALE:
            bad.append(f"{name} = {value:.3g} (scale-factor error beyond ±{MAX_SCALE:g})")
        if base.startswith("tau_") and abs(value) > MAX_SKEW:
            bad.append(f"{name} = {value:.3g} s (time skew beyond ±{MAX_SKEW:g} s)")
    return bad


def inertial_gaps(th: Any) -> list[str]:
    """Inertial channels of *th* with non-finite samples (long dropout gaps left by preprocessing)."""
    from ...preprocess.compatibility import REQUIRED

    return [c for c in REQUIRED if c in th and not np.all(np.isfinite(np.asarray(th[c], float)))]


@dataclass
class BlockOutcome:
    """What the calibration stage did with one block."""

    block: str
    maneuvers: list[str]  # the block's maneuvers given
    left_out: dict[str, list[str]] = field(default_factory=dict)  # left out of the fit: inertial gaps
    calibration: Any = None  # the Calibration fitted (None when the fit raised)
    payload: dict[str, Any] = field(default_factory=dict)  # as stored; success False when implausible
    record: int | None = None  # the calibration record
    corrected: dict[str, int] = field(default_factory=dict)  # maneuver -> its revision 'calibrate'
    not_applied: dict[str, str] = field(default_factory=dict)  # maneuver -> why it stays uncorrected
    retry_note: str = ""
    error: str = ""  # the fit raised: why

    @property
    def success(self) -> bool:
        return bool(self.payload.get("success")) and not self.error


def calibrate_blocks(db: Any, engine: Engine, blocks: Mapping[str, Sequence[Any]], aircraft: Aircraft,
                     options: Mapping[str, Any], run_id: str, *, own: Sequence[str] = (),
                     db_path: str | None = None, on_workers: Callable[[Any], Any] | None = None,
                     quiet: bool = True) -> list[BlockOutcome]:
    """Calibrate each block of preprocessed maneuvers (*blocks*: name -> Maneuvers) and apply the result.

    The stage's policy, for every caller: members with inertial gaps are left out of the fit and
    corrected by it; an implausible fit is refitted once without the parameters that ran away,
    else stored as not successful; each fit is stored as a calibration record (of the maneuver
    for the blocks named in *own*, else of the block) and each corrected history as a revision
    ``calibrate`` of the revision it corrects.  The first fits map over *engine*.
    """
    from ...preprocess import Calibration, apply_calibration

    path = db_path or str(Path(db.path).resolve())
    names = list(blocks)
    left_out = {b: {m.id: gaps for m in ms if (gaps := inertial_gaps(m.data))} for b, ms in blocks.items()}
    members = {b: [(m.id, m.revision) for m in ms if m.id not in left_out[b]] for b, ms in blocks.items()}
    from ..._cliutil import progress_bar

    shared = on_workers(aircraft) if on_workers is not None else aircraft
    with progress_bar(len(names), "calibrate", quiet=quiet) as advance:
        fits = engine.map(calibrate_stored, [(b, members[b]) for b in names], keys=names, progress=advance,
                          common=(path, shared, dict(options)))
    out: list[BlockOutcome] = []
    for b, cal in zip(names, fits, strict=True):
        res = BlockOutcome(b, [m.id for m in blocks[b]], left_out=left_out[b])
        out.append(res)
        if isinstance(cal, TaskFailure):
            res.error = str(cal)
            res.payload = {"success": False, "message": str(cal)}
            continue
        assert isinstance(cal, Calibration)
        bad = implausible(cal) if cal.success else []
        if bad:
            # one retry without the parameters that ran away (e.g. a skew trading against a
            # scale factor): a block calibrated without one skew beats a block left uncorrected
            opts = dict(options)
            drop = {n.split("[")[0] for n in cal.names if any(m.startswith(n + " ") for m in bad)}
            opts["time_skew"] = [o for o in opts.get("time_skew", ()) if f"tau_{o}" not in drop]
            if "estimate" in opts:
                opts["estimate"] = [e for e in opts["estimate"] if e not in drop]
            again = calibrate_stored((b, members[b]), path, aircraft, opts)
            if again.success and not implausible(again):
                res.retry_note = (f"first fit converged to implausible values ({'; '.join(bad)}); "
                                  f"refitted holding {', '.join(sorted(drop))} at zero")
                log.warning("calibration of block %s: %s", b, res.retry_note)
                cal, bad = again, []
        res.calibration = cal
        payload = cal.to_dict()
        if bad:  # converged, but to values no instrument has: not applied
            payload["success"] = False
            payload["message"] = "converged to implausible values: " + "; ".join(bad)
            log.warning("calibration of block %s rejected: %s", b, payload["message"])
        where = {"maneuver_id": res.maneuvers[0]} if b in own else {"block": b}
        res.record = db.save_calibration(payload, run_id, **where)
        if payload["success"]:
            for m in blocks[b]:  # the preprocess revisions the fit read
                try:
                    corrected = apply_calibration(m, cal, aircraft, maneuver_id=m.id)
                except (AerofitError, ValueError, FloatingPointError) as exc:
                    # one maneuver's data the correction cannot take: that maneuver stays
                    # uncorrected (reconstruct falls back to its preprocess revision), the
                    # block's others are corrected, and the summary says so
                    res.not_applied[m.id] = (f"calibration of block {b} not applied "
                                             f"({type(exc).__name__}: {exc}); left uncorrected")
                    log.warning("%s: %s", m.id, res.not_applied[m.id])
                    continue
                res.corrected[m.id] = db.add_derived(m.id, corrected, m.revision, run_id, "calibrate")
        if res.retry_note:
            payload["notes"] = [*payload.get("notes", []), res.retry_note]
        res.payload = payload
    return out


def run(ws: Workspace, engine: Engine, options: Mapping[str, Any], key: str = "block") -> StageRecord:
    """Calibrate every preprocessed maneuver, per value of metadata *key*, with *options*
    (:class:`aerofit.preprocess.CompatibilityOptions` fields)."""
    from ...preprocess import CompatibilityOptions

    options = dict(options)
    ids = ws.ids_with(("preprocess",))
    # the options as the calibration resolves them, defaults included: a changed default
    # must not reuse a calibration made with the old one
    resolved = CompatibilityOptions.from_dict(options).to_dict()
    fp = fingerprint("calibrate", ws.data_state(ids, ("preprocess",)), resolved)

    def body(run_id: str) -> dict[str, Any]:
        metas = ws.meta()
        blocks: dict[str, list[Any]] = {}
        own = []
        for mid in ids:
            b = str(metas[mid].get(key) or mid)
            if not metas[mid].get(key):
                own.append(b)
            blocks.setdefault(b, []).append(ws.load(mid, ("preprocess",)))
        outcomes = calibrate_blocks(ws.db, engine, blocks, ws.aircraft, options, run_id, own=own,
                                    db_path=ws.db_path, quiet=ws.quiet,
                                    on_workers=lambda ac: ws.on_workers(engine, "aircraft", ac))
        out: dict[str, Any] = {}
        for r in outcomes:
            if r.calibration is None:
                out[r.block] = dict(r.payload)
                continue
            out[r.block] = {"success": r.payload["success"], "message": r.payload["message"],
                            "maneuvers": r.maneuvers, "notes": r.payload.get("notes", []),
                            "estimates": {k: {"value": v, "std": s} for k, (v, s) in r.calibration.estimates().items()},
                            "wind": list(r.calibration.wind),
                            # held at zero by the determinability rule (option hold_undetermined)
                            "undetermined": dict(r.payload.get("undetermined", {}))}
        return {"blocks": out, "failed": [b for b, r in out.items() if not r["success"]],
                "undetermined": {b: sorted(r.get("undetermined", {})) for b, r in out.items() if r.get("undetermined")},
                "left_out": {m: f"unrepaired dropouts in {', '.join(g)}" for r in outcomes for m, g in r.left_out.items()},
                "not_applied": {m: why for r in outcomes for m, why in r.not_applied.items()}}

    return ws.stage("calibrate", fp, body)
