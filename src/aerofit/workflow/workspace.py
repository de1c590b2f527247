"""What every stage runner works in: the database, the scale-out engine, stored runs.

Resuming: every stage records a run in the database with its settings and a fingerprint of its
inputs (the data hashes of the revisions it reads, the models it starts from, its options).  A
later run with the same fingerprint skips the stage and reuses its stored result, unless
``recompute`` names it (or is ``True``).  A stage that stores a revision per maneuver
(preprocess, reconstruct) and whose run did not finish (the process was killed, the user
pressed Ctrl-C) is taken up again under the same run: the revisions it had stored are kept, the
rest are made.

Per-maneuver stages map over :class:`aerofit.parallel.Engine`, so ``--workers N`` /
``--scheduler ADDRESS`` move them onto Dask.  Their tasks carry maneuver ids, load their inputs
from the database and store their revisions where they run; a worker that dies mid-task has its
work rerun elsewhere, and a maneuver already stored by the run is not stored again.  The
in-process engine runs the same task functions, so both paths store the same revisions.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._cliutil import _clean
from ..aircraft import Aircraft
from ..errors import AerofitError
from ..parallel import Engine

log = logging.getLogger("aerofit.workflow")

RECONSTRUCTED = ("reconstruct",)


@dataclass
class StageRecord:
    """One stage's run: its id, whether a stored run was reused, its wall time and summary."""

    stage: str
    run_id: str
    reused: bool
    seconds: float
    summary: dict[str, Any]


def failures_of(rec: StageRecord) -> dict[str, str]:
    """What the stage of *rec* could not do, per item (maneuver, calibration block, check): ``{item: why}``."""
    s = rec
    failed = s.summary.get("failed") or {}
    if s.stage == "calibrate":
        per = {b: str(s.summary["blocks"][b].get("message", "failed")) for b in failed}
        per.update({m: f"left out of its block's fit: {why}" for m, why in (s.summary.get("left_out") or {}).items()})
        per.update({m: str(why) for m, why in (s.summary.get("not_applied") or {}).items()})
    elif s.stage == "output_error":  # the Mach average's exclusions: "id: reason"
        per = {}
        for f in failed:
            item, _, why = str(f).partition(": ")
            per[item] = why
    elif s.stage == "equation_error":  # fits stand; what their σ could not carry
        per = {f"σ total ({n.partition(':')[0]})": n.partition(": ")[2] for n in s.summary.get("notes") or []}
    elif s.stage == "blend":  # the blended model's own checks (continuity, no new extrema)
        from ..aero.blend import failed_checks

        checks = s.summary.get("checks") or {}
        per = {"model checks": failed_checks(checks)} if checks.get("passed") is False else {}
    else:
        per = {str(k): str(v) for k, v in dict(failed).items()}
    return per


def skipped_of(rec: StageRecord) -> dict[str, str]:
    """What the stage of *rec* did not do for want of data (an axis, a whole stage), ``{what: why}``:
    its summary's ``skipped`` (a longitudinal-only campaign's lateral axis)."""
    return {str(k): str(v) for k, v in dict(rec.summary.get("skipped") or {}).items()}


def fingerprint(*parts: Any) -> str:
    """A short content hash of JSON-able *parts* (what a stage's result depends on)."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class Workspace:
    """A database with its stored runs, the engine's shared objects and the records of this session.

    Parameters
    ----------
    db : an open :class:`aerofit.store.Database`.
    campaign : the campaign's name: the models a stage stores are named after it
        (``NAME-ee``, ``NAME-oe``, ``NAME-updated``) and every run records it.
    recompute : ``True`` (every stage), a set of stage names, or ``False`` (reuse stored runs).
    quiet : no progress bars.
    on_stage : called ``(stage, message)`` as stages start, are reused or finish.
    """

    def __init__(self, db: Any, campaign: str, *, recompute: bool | frozenset[str] = False, quiet: bool = False,
                 on_stage: Callable[[str, str], None] | None = None) -> None:
        self.db = db
        self.campaign = campaign
        self.recompute = recompute
        self.quiet = quiet
        self.on_stage = on_stage or (lambda stage, msg: None)
        self._aircraft: Aircraft | None = None
        self.records: list[StageRecord] = []
        self.artifacts: dict[str, Any] = {}  # in-memory results handed from stage to stage (figures, objects)
        self._shared: dict[str, Any] = {}  # objects placed on the engine's workers (Engine.share)

    def recompute_stage(self, stage: str) -> bool:
        return self.recompute is True or (isinstance(self.recompute, frozenset) and stage in self.recompute)

    # ---- the database ------------------------------------------------------------------------
    @property
    def aircraft(self) -> Aircraft:
        if self._aircraft is None:
            self._aircraft = self.db.aircraft()
        assert self._aircraft is not None
        return self._aircraft

    def forget_aircraft(self) -> None:
        self._aircraft = None

    def ids(self) -> list[str]:
        return list(self.db.ids())

    def meta(self, refresh: bool = False) -> dict[str, dict[str, Any]]:
        """Maneuver metadata by id; read once (no stage after the import changes it)."""
        if refresh or "_meta" not in self.artifacts:
            self.artifacts["_meta"] = {r.id: r.meta.to_dict() for r in self.db.list_maneuvers()}
        return dict(self.artifacts["_meta"])

    def revision(self, mid: str, stages: Sequence[str]) -> Any:
        """The newest revision of *mid* made by the first of *stages* that made one."""
        revs = self.db.revisions(mid)
        for st in stages:
            hits = [r for r in revs if r.stage == st]
            if hits:
                return hits[-1]
        raise AerofitError(f"maneuver {mid!r} has no revision from stage(s) {list(stages)}; "
                           f"it has {[r.stage for r in revs]}: run the earlier stages first")

    def ids_with(self, stages: Sequence[str], ids: Sequence[str] | None = None) -> list[str]:
        """Maneuvers (of *ids*, default all) that have a revision from one of *stages*.

        A maneuver an earlier stage failed on has none; it is left out here and listed in that
        stage's result (and the report), so one bad maneuver does not stop the campaign.
        """
        return [mid for mid in (self.ids() if ids is None else ids)
                if any(r.stage in stages for r in self.db.revisions(mid))]

    def data_state(self, ids: Sequence[str], stages: Sequence[str]) -> list[tuple[str, str]]:
        """What a stage reads: per maneuver the content hash of its input revision."""
        return [(mid, self.revision(mid, stages).data_sha256) for mid in ids]

    def model_hash(self, name: str) -> str | None:
        """Content hash of the newest version of a stored model (None when there is none)."""
        if name not in self.db.models():
            return None
        return fingerprint(self.db.load_model(name))

    def channels(self, mid: str, stages: Sequence[str]) -> set[str]:
        """The channel names of *mid*'s revision from the first of *stages* (as :meth:`revision`), unread."""
        return {c.name for c in self.revision(mid, stages).channels}

    def longitudinal_only(self, ids: Sequence[str], stages: Sequence[str]) -> bool:
        """True when every maneuver of *ids* (at least one) is longitudinal-only
        (:func:`aerofit.preprocess.axes.longitudinal_only`): the campaign has no lateral data."""
        from ..preprocess.axes import longitudinal_only

        return bool(ids) and all(longitudinal_only(self.channels(i, stages)) for i in ids)

    def load(self, mid: str, stages: Sequence[str]) -> Any:
        return self.db.maneuver(mid, self.revision(mid, stages).rev)

    def stored_model(self, name: str) -> Any:
        from .models import load_model_record

        return load_model_record(self.db, name)

    @property
    def db_path(self) -> str:
        """Where the tasks open the database (an absolute path: Dask workers may run elsewhere)."""
        return str(Path(self.db.path).resolve())

    # ---- the engine --------------------------------------------------------------------------
    def map(self, engine: Engine, func: Callable[..., Any], items: Sequence[Any], keys: Sequence[str],
            label: str, common: Sequence[Any] = ()) -> list[Any]:
        from .._cliutil import progress_bar

        with progress_bar(len(items), label, quiet=self.quiet) as advance:
            return engine.map(func, items, keys=keys, progress=advance, common=common)

    def on_workers(self, engine: Engine, name: str, obj: Any) -> Any:
        """*obj* sent to every worker once for all the maps of this session (``common=`` of each)."""
        if name not in self._shared:
            self._shared[name] = engine.share(obj)
        return self._shared[name]

    def reset_shared(self) -> None:
        self._shared = {}

    # ---- stored runs -------------------------------------------------------------------------
    def stage(self, stage: str, fp: str, body: Callable[[str], dict[str, Any]],
              settings: Mapping[str, Any] | None = None, resumable: bool = False) -> StageRecord:
        """Reuse the stored run of *stage* with fingerprint *fp*, or run *body* in a new run.

        *resumable*: *body*'s tasks skip what their run has stored already (revision_of_run), so
        a run of this stage with the same fingerprint that did not finish (the process died or was
        interrupted) is taken up again under its own id; what it had stored is not stored twice.
        """
        t0 = time.perf_counter()
        run_id = None
        if not self.recompute_stage(stage):
            for run in reversed(self.db.runs(stage)):
                if run.settings.get("_fingerprint") != fp:
                    continue
                if run.status == "ok":
                    try:
                        summary = self.db.load_result(run.id, "summary")
                    except AerofitError:
                        continue
                    rec = StageRecord(stage, run.id, True, time.perf_counter() - t0, summary)
                    self.records.append(rec)
                    self.on_stage(stage, f"reused run {run.id}")
                    return rec
                if resumable and run_id is None:
                    run_id = run.id  # the newest unfinished one, unless a finished one follows
            if run_id is not None:
                log.info("%s: resuming unfinished run %s", stage, run_id)
                self.on_stage(stage, f"resuming run {run_id}")
        if run_id is None:
            run_id = self.db.start_run(stage, {**dict(settings or {}), "_fingerprint": fp},
                                       {"campaign": self.campaign})
        status = "failed"
        try:
            summary = _clean(body(run_id))  # NaN -> None, numpy -> Python, as every --json output
            self.db.save_result(run_id, "summary", summary)
            status = "ok"
        finally:
            self.db.finish_run(run_id, status)
        rec = StageRecord(stage, run_id, False, time.perf_counter() - t0, summary)
        self.records.append(rec)
        self.on_stage(stage, f"done in {rec.seconds:.1f} s")
        return rec


__all__ = ["RECONSTRUCTED", "StageRecord", "Workspace", "failures_of", "fingerprint", "skipped_of"]
