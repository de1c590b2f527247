"""Faults through the real pipeline (issue 9, robustness): ``aerofit run`` on a 2-worker local
Dask cluster with workers SIGKILLed in the middle of a stage's database writes (once for one
maneuver, every time for another), and an in-process run interrupted in the middle of a stage
and run again.

Data: block B1 of the bundled reference campaign (9 maneuvers, seed 0), delivered as CSV with its
mapping, aircraft and baseline (as ``aerofit campaign generate --no-import`` writes them), run
through ingest, preprocess, calibrate and reconstruct (``--stop-after reconstruct``; a light
calibration, so that the test takes seconds).  The reference is the same campaign run in process
without faults; its revisions are checked against the stage functions applied directly.

After a fault the database must pass SQLite's integrity and foreign-key checks and
``Database.verify()``, every maneuver must have exactly one revision per stage with the content
of the undisturbed run (the maneuver that kills every worker: none for that stage, and the run
reports it by name), and a further run must reuse everything and store nothing.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from aerofit.campaign.generate import generate_campaign
from aerofit.pipeline import CampaignSpec, PipelineOptions, run_pipeline
from aerofit.store import Database
from aerofit.store import database as database_module

ROOT = Path(__file__).resolve().parents[2]
STAGES = ["raw", "preprocess", "calibrate", "reconstruct"]
TRANSIENT = "B1-05-aileron_3211"  # the worker writing its reconstruct revision is killed, once
POISONED = "B1-07-rudder_3211"  # every worker that writes its reconstruct revision is killed

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL (POSIX)")


@pytest.fixture(scope="module", autouse=True)
def _no_warm_up() -> Any:
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AEROFIT_WARMUP", "0")  # no kernel compiler in a second process beside the test
        yield


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The campaign file of block B1, delivered as files."""
    root = tmp_path_factory.mktemp("faults")
    generate_campaign(root, seed=0, blocks=["B1"], import_db=False)
    doc = tomllib.loads((ROOT / "examples" / "campaign" / "campaign.toml").read_text())
    lines = [f'name = "{doc["name"]}"', 'aircraft = "aircraft.toml"', 'baseline = "baseline.toml"',
             f'model = "{(ROOT / "src/aerofit/campaign/data/s3b_ee_model.toml").as_posix()}"',
             "[data]", 'files = ["raw/*.csv"]', 'mapping = "raw/mapping.toml"',
             # biases, vane errors and the block wind only: seconds instead of the demo's minute
             "[calibration]", 'estimate = ["b_ax", "b_ay", "b_az", "b_p", "b_q", "b_r", "k_alpha", "b_alpha", '
                              '"k_beta", "b_beta", "b_V", "w_n", "w_e"]']
    for g, q in doc["groups"].items():
        if g.startswith("CCGU"):
            lines += [f"[groups.{g}]", f"configuration = {json.dumps(q['configuration'])}",
                      f"maneuver_type = {json.dumps(q['maneuver_type'])}"]
    (root / "campaign.toml").write_text("\n".join(lines) + "\n")
    return root / "campaign.toml"


def _options(root: Path, name: str, **kw: Any) -> PipelineOptions:
    return PipelineOptions(db=root / name, out=root / f"{name}-out", quiet=True, stop_after="reconstruct", **kw)


@pytest.fixture(scope="module")
def reference(campaign: Path) -> dict[str, Any]:
    """An undisturbed in-process run: content hashes of each maneuver's revisions, stage by stage,
    and what it reported as not done."""
    spec = CampaignSpec.from_toml(campaign)
    res = run_pipeline(spec, _options(campaign.parent, "reference"))
    # the campaign's own dropouts: one roll capture has a long heading gap, so the block's
    # calibration is fitted without it (and applied to it); nothing else is left undone
    assert res.failures() == {"calibrate": {"B1-09-bank_to_bank_aileron":
                                            "left out of its block's fit: unrepaired dropouts in psi"}}
    return {"contents": _contents(campaign.parent / "reference"), "failures": res.failures()}


def _contents(path: Path, missing: dict[str, str] | None = None) -> dict[str, list[str]]:
    """Content hash of each maneuver's revisions; one per stage, but for the stage *missing* names."""
    with Database.open(path) as db:
        out = {}
        for mid in db.ids():
            revs = db.revisions(mid)
            expected = [st for st in STAGES if st != (missing or {}).get(mid)]
            assert [r.stage for r in revs] == expected, (mid, [r.stage for r in revs])  # one revision per stage
            out[mid] = [r.data_sha256 for r in revs]
        return out


def _stored(path: Path) -> dict[str, Any]:
    """What the stages stored: catalog rows of revisions, results and calibrations, and the data files."""
    con = sqlite3.connect(f"file:{path / 'catalog.sqlite'}?mode=ro", uri=True)
    try:
        rows = {t: sorted(map(repr, con.execute(f"SELECT * FROM {t}")))
                for t in ("revisions", "results", "calibrations", "runs")}
    finally:
        con.close()
    return {**rows, "files": sorted(p.relative_to(path).as_posix() for p in (path / "data").rglob("*") if p.is_file())}


def _arm(stage: str, action: Callable[[], None], nth: int = 1) -> Callable[[], None]:
    """In this process: call *action* inside the catalog transaction of the *nth* write of a *stage*
    revision (once).  Returns the function that disarms it."""
    original = Database.add_derived
    current = {"stage": "", "count": 0}

    def add_derived(self: Database, maneuver_id: str, timehistory: Any, parent_revision: int | str,
                    run_id: str, stage_: str) -> int:
        current["stage"] = stage_
        return original(self, maneuver_id, timehistory, parent_revision, run_id, stage_)

    def hook(point: str) -> None:
        if point == "in_transaction" and current["stage"] == stage:
            current["count"] += 1
            if current["count"] == nth:
                action()

    def disarm() -> None:
        Database.add_derived = original  # type: ignore[method-assign]
        database_module._crash_hook = None

    Database.add_derived = add_derived  # type: ignore[method-assign]
    database_module._crash_hook = hook
    return disarm


# --------------------------------------------------------------------------- in process
def test_reference_revisions_are_the_stage_functions_applied_directly(campaign: Path,
                                                                      reference: dict[str, Any]) -> None:
    from aerofit.preprocess import preprocess
    from aerofit.reconstruct import reconstruct
    from aerofit.store._parquet import content_sha256

    with Database.open(campaign.parent / "reference") as db:
        ac = db.aircraft()
        for mid, hashes in reference["contents"].items():
            assert content_sha256(preprocess(db.maneuver(mid, "raw"), ac).data) == hashes[1]
            assert content_sha256(reconstruct(db.maneuver(mid, "calibrate"), ac).data) == hashes[3]


def test_an_interrupted_run_resumes_its_unfinished_stage_without_storing_twice(
        campaign: Path, reference: dict[str, Any], assert_database_consistent: Callable[[Path], None]) -> None:
    root = campaign.parent
    spec = CampaignSpec.from_toml(campaign)

    def interrupt() -> None:
        raise KeyboardInterrupt  # the user's Ctrl-C (or a crash) in the middle of the 4th write

    disarm = _arm("reconstruct", interrupt, nth=4)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_pipeline(spec, _options(root, "interrupted"))
    finally:
        disarm()
    with Database.open(root / "interrupted") as db:
        (run,) = db.runs("reconstruct")
        assert run.status == "failed"
        done = [m for m in db.ids() if any(r.stage == "reconstruct" for r in db.revisions(m))]
        assert len(done) == 3
    assert_database_consistent(root / "interrupted")
    res = run_pipeline(spec, _options(root, "interrupted"))
    rec = res.stage("reconstruct")
    assert not rec.reused and rec.run_id == run.id  # the unfinished run taken up again, not a new one
    assert [s.reused for s in res.stages] == [True, True, True, False]
    assert_database_consistent(root / "interrupted")
    assert _contents(root / "interrupted") == reference["contents"]
    with Database.open(root / "interrupted") as db:
        assert [r.status for r in db.runs("reconstruct")] == ["ok"]
        assert db.orphans() == []  # the interrupted write removed its file again


# --------------------------------------------------------------------------- on Dask
def _arm_worker(log: str) -> None:
    """In this worker: SIGKILL it inside the catalog transaction of TRANSIENT's reconstruct revision
    (the first time only) and of POISONED's (every time), having noted the victim and pid in *log*."""
    original = Database.add_derived
    current = {"write": ("", "")}

    def add_derived(self: Database, maneuver_id: str, timehistory: Any, parent_revision: int | str,
                    run_id: str, stage: str) -> int:
        current["write"] = (maneuver_id, stage)
        return original(self, maneuver_id, timehistory, parent_revision, run_id, stage)

    def hook(point: str) -> None:
        mid, stage = current["write"]
        if point != "in_transaction" or stage != "reconstruct":
            return
        if mid == POISONED or (mid == TRANSIENT and TRANSIENT not in Path(log).read_text()):
            with open(log, "a") as f:
                f.write(f"{mid} {os.getpid()}\n")
            os.kill(os.getpid(), signal.SIGKILL)

    Database.add_derived = add_derived  # type: ignore[method-assign]
    database_module._crash_hook = hook


def test_aerofit_run_on_dask_with_workers_killed_mid_stage(campaign: Path, reference: dict[str, Any],
                                                          assert_database_consistent: Callable[[Path], None]) -> None:
    distributed = pytest.importorskip("dask.distributed", reason="the Dask engine needs the optional dask extra")
    import dask
    from distributed.diagnostics.plugin import WorkerPlugin

    from aerofit.cli import main

    class Saboteur(WorkerPlugin):  # set up on every worker, on those the nanny restarts too
        def __init__(self, log: str) -> None:
            self.log = log

        def setup(self, worker: Any) -> None:
            _arm_worker(self.log)

    root = campaign.parent
    db_path = root / "dask"
    log = root / "kills.log"
    log.write_text("")
    out = root / "dask.json"
    # Dask gives up on a task at the first worker death (default: the fourth), and the engine takes
    # over (reruns, then the items alone): the poisoned maneuver kills a few workers, not a dozen,
    # before it is reported.  Dask's own reruns: tests/parallel/test_worker_killed.py
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                                     host="127.0.0.1") as cluster, distributed.Client(cluster) as client:
        client.register_plugin(Saboteur(str(log)))
        rc = main(["--db", str(db_path), "-q", "run", str(campaign), "--out", str(root / "dask-out"),
                   "--scheduler", cluster.scheduler_address, "--stop-after", "reconstruct", "--json", str(out)])
    assert rc == 0
    kills = [line.split() for line in log.read_text().splitlines()]
    assert [m for m, _ in kills].count(TRANSIENT) == 1 and [m for m, _ in kills].count(POISONED) >= 2, kills
    assert str(os.getpid()) not in {pid for _, pid in kills}  # workers died, not this process
    result = json.loads(out.read_text())
    assert [s["stage"] for s in result["stages"]] == ["ingest", *STAGES[1:]]
    # TRANSIENT's lost work was rerun on a live worker and is not reported; POISONED is, by name,
    # and the run went on with the rest
    failures = dict(result["failures"])
    (why,) = failures.pop("reconstruct").items()
    assert failures == reference["failures"]
    assert why[0] == POISONED and "WorkerDied: worker failure: the worker process died each time" in why[1], why
    assert_database_consistent(db_path)
    got = _contents(db_path, missing={POISONED: "reconstruct"})  # one revision per stage, none twice
    want = dict(reference["contents"])
    want[POISONED] = want[POISONED][:3]
    assert got == want  # the content of the undisturbed in-process run
    with Database.open(db_path) as db:
        # each killed write leaves the file it placed before its transaction, named by no row
        orphans = db.orphans()
        assert sorted(o.relative_to(db_path).parts[1] for o in orphans) == sorted(m for m, _ in kills)
        assert sorted(db.gc(min_age_s=0.0)) == sorted(orphans) and db.orphans() == []
    # run again (in process): every stage is reused and nothing is stored.  The failed maneuver
    # is not retried by itself (it killed every worker it ran on; in process it would take the
    # run with it): `--recompute reconstruct` does that once its cause is fixed
    before = _stored(db_path)
    assert main(["--db", str(db_path), "-q", "run", str(campaign), "--out", str(root / "dask-out"),
                 "--stop-after", "reconstruct", "--json", str(out)]) == 0
    assert all(s["reused"] for s in json.loads(out.read_text())["stages"])
    assert _stored(db_path) == before
    assert_database_consistent(db_path)
