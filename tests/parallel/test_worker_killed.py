"""A Dask worker killed (SIGKILL) in the middle of a database write, while an Engine.map over
per-maneuver work that stores its own revisions is in flight (issue 9, robustness).

The kill lands inside the catalog transaction of one maneuver's revision (the store's test hook
pauses that write and names the worker's pid; the test checks the pid against
``client.run(os.getpid)`` and kills it).  Afterwards the map has completed (Dask reruns the
lost chunk on a live worker; the task skips maneuvers whose revision this run already stored),
the database passes SQLite's integrity check and ``Database.verify()``, every maneuver has
exactly one revision from the run with the right content, the killed write left one orphan
file (removed by ``gc``), and running the map again stores nothing new.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from aerofit.parallel import Engine, TaskFailure, local_database, revision_of_run
from aerofit.store import Channel, Database, ManeuverMeta, TimeHistory
from aerofit.store import database as database_module

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL (POSIX)")

N = 16
VICTIM = "m05"


def _raw(i: int) -> TimeHistory:
    rng = np.random.default_rng(i)
    t = np.arange(1500) * 0.02
    return TimeHistory(t, {"alpha": Channel(0.05 + 0.01 * rng.standard_normal(t.size), "rad"),
                           "q": Channel(0.1 * rng.standard_normal(t.size), "rad/s")})


def _smooth(th: TimeHistory) -> TimeHistory:
    k = np.ones(9) / 9.0
    return TimeHistory(th.t, {c: Channel(np.convolve(th[c], k, mode="same"), th.channel(c).unit) for c in th})


def _pause_victim_write(marker: Path) -> None:
    """In this worker: the first write of VICTIM's revision writes its pid to *marker* and waits
    inside the catalog transaction (to be killed there)."""

    def hook(point: str) -> None:
        if point == "in_transaction" and _current[0] == VICTIM and not marker.exists():
            marker.write_text(str(os.getpid()))
            time.sleep(30)  # killed long before

    database_module._crash_hook = hook


_current = [""]


def _store_smoothed(mid: str, db_path: str, run_id: str, marker: str) -> int:
    db = local_database(db_path)
    done = revision_of_run(db, mid, run_id, "preprocess")  # a rerun: this maneuver is stored already
    if done is not None:
        return done
    _pause_victim_write(Path(marker))
    _current[0] = mid
    time.sleep(0.05)  # some work per maneuver, so that the map is well in flight at the kill
    return db.add_derived(mid, _smooth(db.maneuver(mid, "raw").data), "raw", run_id, "preprocess")


def test_a_worker_killed_mid_write_leaves_the_database_consistent_and_the_map_completes(
        tmp_path: Path, assert_database_consistent: Callable[[Path], None]) -> None:
    path = tmp_path / "db"
    ids = [f"m{i:02d}" for i in range(N)]
    with Database.init(path) as db:
        for i, mid in enumerate(ids):
            db.import_maneuver(ManeuverMeta(mid), _raw(i))
        run = db.start_run("preprocess")
    marker = tmp_path / "victim.pid"
    killed: list[int] = []
    with Engine(workers=2) as eng:
        pids = set(eng.client.run(os.getpid).values())

        def kill_when_paused() -> None:
            deadline = time.monotonic() + 15
            while not marker.exists() or not marker.read_text():
                if time.monotonic() > deadline:
                    return
                time.sleep(0.01)
            pid = int(marker.read_text())
            assert pid in pids  # a worker process of this cluster, not this one
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

        killer = threading.Thread(target=kill_when_paused)
        killer.start()
        got = eng.map(_store_smoothed, ids, keys=ids, common=(str(path), run, str(marker)), chunk_size=3)
        killer.join()
        assert killed, "the victim's write never paused"
        # the map completed: the lost chunk ran again on a live worker
        assert not [r for r in got if isinstance(r, TaskFailure)]
        # running it again (a resume) stores nothing new: every maneuver is done
        again = eng.map(_store_smoothed, ids, keys=ids, common=(str(path), run, str(marker)))
        assert again == got
        assert killed[0] not in set(eng.client.run(os.getpid).values())  # it was really gone

    assert_database_consistent(path)  # integrity, foreign keys, every revision's file and hash
    with Database.open(path) as db:
        for i, mid in enumerate(ids):
            revs = db.revisions(mid)
            ours = [r for r in revs if r.run_id == run]
            assert [r.rev for r in ours] == [1] and got[i] == 1  # one revision per maneuver, no duplicate
            m = db.maneuver(mid, "preprocess")
            np.testing.assert_array_equal(m.data["q"], _smooth(_raw(i))["q"])
        # the killed write was never committed: the file it had placed (before its transaction) is
        # left as an orphan that no catalog row names, and gc removes it
        (orphan,) = db.orphans()
        assert orphan.relative_to(path).parts[:2] == ("data", VICTIM)
        assert db.gc(min_age_s=0.0) == [orphan] and db.orphans() == []
