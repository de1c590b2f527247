"""The end-to-end run used by ``aerofit demo`` and ``aerofit run`` (paper Fig. 1).

Stages, in order, each the runner of :mod:`aerofit.workflow.stages` that the stage's own
subcommand calls too::

    ingest          generate the bundled campaign (demo) or import your files with a mapping
    preprocess      dropouts, unwrap, smoothing, derivatives, air data        (per maneuver)
    calibrate       data compatibility per block: sensor errors, wind          (per block)
    reconstruct     total force and moment coefficients                        (per maneuver)
    equation_error  base model on the base group, frozen; increments on the other groups
    output_error    per-maneuver directional corrections through the 6-DOF simulation, averaged per Mach
    blend           identified model into the baseline database → full-envelope model
    validate        fly every maneuver with baseline and updated models; Theil F, Part 60 checks
    report          one self-contained HTML file

A campaign of longitudinal-only records (:mod:`aerofit.preprocess.axes`) runs every stage on
the longitudinal axis; what is made from the lateral axis alone (its equation-error fit, lateral
output-error corrections, lateral-directional validation) is skipped, and each stage's summary
says so under ``skipped`` (:meth:`PipelineResult.skipped`).

Stored runs are reused when their inputs have not changed, and an interrupted per-maneuver stage
is resumed (:mod:`aerofit.workflow.workspace`).  A stage that fails for one maneuver (a trim
that does not exist, a diverging simulation, a calibration that does not converge) records that
in its result and the report; the pipeline goes on with the rest and says so in its summary.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from ..aero.model import AeroModel
from ..parallel import Engine
from . import stages
from .spec import CampaignSpec
from .workspace import StageRecord, Workspace, failures_of, skipped_of

log = logging.getLogger("aerofit.workflow")

STAGES: tuple[str, ...] = ("ingest", "preprocess", "calibrate", "reconstruct", "equation_error", "output_error",
                           "blend", "validate", "report")


@dataclass(frozen=True)
class PipelineOptions:
    """How to run: where the database and the outputs go, what to recompute, where to compute."""

    db: Path
    out: Path
    recompute: bool | frozenset[str] = False
    workers: int | None = None
    scheduler: str | None = None
    quiet: bool = False
    stop_after: str | None = None

    def recompute_stage(self, stage: str) -> bool:
        return self.recompute is True or (isinstance(self.recompute, frozenset) and stage in self.recompute)


@dataclass
class PipelineResult:
    spec: CampaignSpec
    stages: list[StageRecord]
    report: Path | None
    seconds: float

    def stage(self, name: str) -> StageRecord:
        for s in self.stages:
            if s.stage == name:
                return s
        raise KeyError(name)

    def failures(self) -> dict[str, dict[str, str]]:
        """What each stage could not do, per item (maneuver or calibration block): ``{stage: {item: why}}``.

        Stages that did everything are left out; an empty dict means nothing failed.
        """
        return {s.stage: per for s in self.stages if (per := failures_of(s))}

    def skipped(self) -> dict[str, dict[str, str]]:
        """What each stage did not do for want of data, ``{stage: {what: why}}`` (the lateral axis
        of a longitudinal-only campaign); stages that did everything are left out."""
        return {s.stage: per for s in self.stages if (per := skipped_of(s))}

    def to_dict(self) -> dict[str, Any]:
        return {"campaign": self.spec.name, "seconds": self.seconds, "report": str(self.report) if self.report else None,
                "stages": [{"stage": s.stage, "run_id": s.run_id, "reused": s.reused, "seconds": s.seconds,
                            "summary": s.summary} for s in self.stages],
                "failures": self.failures(), "skipped": self.skipped()}


def _start_kernel_warm_up() -> subprocess.Popen[bytes] | None:
    """Compile the calibration's numba kernels in a second process (the pipeline's own work is
    single-threaded, so on a fresh install the other core does it while the campaign is
    generated or imported).  ``AEROFIT_WARMUP=0`` turns it off; any failure only means the
    calibration compiles its kernels itself."""
    if os.environ.get("AEROFIT_WARMUP", "1") == "0":
        return None
    try:
        return subprocess.Popen([sys.executable, "-c", "from aerofit.preprocess._kinematics import warm_up; warm_up()"],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


class Pipeline:
    """Runs a :class:`CampaignSpec` stage by stage on a database, each stage by its runner."""

    def __init__(self, spec: CampaignSpec, options: PipelineOptions,
                 on_stage: Callable[[str, str], None] | None = None) -> None:
        self.spec = spec
        self.opt = options
        self.on_stage = on_stage or (lambda stage, msg: None)
        self.ws: Workspace | None = None

    @property
    def db(self) -> Any:
        return None if self.ws is None else self.ws.db

    @property
    def records(self) -> list[StageRecord]:
        return [] if self.ws is None else self.ws.records

    @property
    def artifacts(self) -> dict[str, Any]:
        return {} if self.ws is None else self.ws.artifacts

    def steps(self, ws: Workspace, engine: Engine) -> list[tuple[str, Callable[[], StageRecord]]]:
        """The stages of the campaign in order, each bound to its runner and the spec's options."""
        spec = self.spec

        def baseline() -> AeroModel:
            return AeroModel.from_toml(spec.baseline)

        return [
            ("ingest", lambda: stages.ingest.run(ws, spec, self.opt.out)),
            ("preprocess", lambda: stages.preprocess.run(ws, engine, spec.stage_options("preprocess"))),
            ("calibrate", lambda: stages.calibrate.run(ws, engine, spec.calibration, key=spec.calibration_key)),
            ("reconstruct", lambda: stages.reconstruct.run(ws, engine, spec.stage_options("reconstruct"))),
            ("equation_error", lambda: stages.equation_error.run(ws, AeroModel.from_toml(spec.model),
                                                                 spec.stage_options("fit-ee"))),
            ("output_error", lambda: stages.output_error.run(ws, engine, spec.stage_options("fit-oe"))),
            ("blend", lambda: stages.blend.run(ws, baseline(), spec.stage_options("blend"))),
            ("validate", lambda: stages.validate.run(ws, baseline(), spec.stage_options("validate"))),
            ("report", lambda: stages.report.run(ws, baseline(), self.opt.out / "report.html")),
        ]

    def run(self) -> PipelineResult:
        from ..store.database import Database

        t0 = time.perf_counter()
        self.opt.out.mkdir(parents=True, exist_ok=True)
        db = Database.init(self.opt.db, exist_ok=True)
        ws = self.ws = Workspace(db, self.spec.name, recompute=self.opt.recompute, quiet=self.opt.quiet,
                                 on_stage=self.on_stage)
        report: Path | None = None
        warm = _start_kernel_warm_up()
        try:
            # every product in the pipeline is small (groups of ~10⁵ × 30, calibration blocks of a
            # few hundred parameters): BLAS threads only contend with numba and with each other;
            # Dask workers are separate processes
            with Engine(scheduler=self.opt.scheduler, workers=self.opt.workers) as engine, \
                    threadpool_limits(limits=1, user_api="blas"):
                for name, fn in self.steps(ws, engine):
                    if name == "calibrate" and warm is not None:
                        warm.wait()  # its kernels compiled beside the ingest; never two compilers at once
                    self.on_stage(name, "start")
                    fn()
                    if self.opt.stop_after == name:
                        break
            if ws.records and ws.records[-1].stage == "report":
                report = Path(ws.records[-1].summary["report"])
        finally:
            if warm is not None and warm.poll() is None:
                warm.kill()
                warm.wait()
            db.close()
        return PipelineResult(self.spec, ws.records, report, time.perf_counter() - t0)


def run_pipeline(spec: CampaignSpec, options: PipelineOptions,
                 on_stage: Callable[[str, str], None] | None = None) -> PipelineResult:
    """Run every stage of *spec* on ``options.db`` (see the module docstring)."""
    return Pipeline(spec, options, on_stage).run()


__all__ = ["STAGES", "Pipeline", "PipelineOptions", "PipelineResult", "run_pipeline"]
