"""Chunked maps with shared arguments, and worker-local database handles (a chunk whose worker
dies: test_engine.py; a worker killed mid-write: test_worker_killed.py).

Known answers: guided chunk sizes worked by hand from ceil(remaining / (2 x slots)).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aerofit.errors import AerofitError
from aerofit.parallel import Engine, TaskFailure, chunk_sizes, local_database
from aerofit.store import Channel, Database, ManeuverMeta, TimeHistory


def test_guided_chunk_sizes_shrink_to_single_items() -> None:
    # 10 over 2 slots: ceil(10/4)=3, ceil(7/4)=2, ceil(5/4)=2, then 1, 1, 1
    assert chunk_sizes(10, 2) == [3, 2, 2, 1, 1, 1]
    # 500 over 2 slots: 125, ceil(375/4)=94, ceil(281/4)=71, ...
    s = chunk_sizes(500, 2)
    assert s[:3] == [125, 94, 71] and s[-4:] == [1, 1, 1, 1] and sum(s) == 500
    assert all(a >= b for a, b in zip(s, s[1:], strict=False))
    assert chunk_sizes(7, 3, chunk_size=3) == [3, 3, 1] and chunk_sizes(0, 2) == []
    with pytest.raises(AerofitError, match="chunk_size=0"):
        chunk_sizes(5, 2, chunk_size=0)


def _scaled(x: int, table: dict[str, np.ndarray], scale: float) -> float:
    if x == 13:
        raise ValueError("maneuver 13 has no 'q' channel")
    return float(scale * table["w"][x % 5] + x)


def test_chunked_map_with_common_arguments_matches_in_process() -> None:
    items = list(range(40))
    table = {"w": np.arange(5.0) * 0.5}
    ref = Engine().map(_scaled, items, keys=[f"m{i}" for i in items], common=(table, 3.0))
    assert isinstance(ref[13], TaskFailure) and ref[13].key == "m13" and "'q'" in ref[13].message
    assert ref[7] == 3.0 * 1.0 + 7
    done: list[int] = []
    with Engine(workers=2) as eng:
        # everything the local cluster serves listens on the loopback interface only: the
        # scheduler, the workers and the dashboard's HTTP server (its sockets, as bound)
        listening = [eng._cluster.scheduler_address,
                     *(w["host"] for w in eng._client.scheduler_info()["workers"].values()),
                     *(sock.getsockname()[0] for sock in eng._cluster.scheduler.http_server._sockets.values())]
        assert len(listening) >= 4 and all("127.0.0.1" in a for a in listening), listening
        handle = eng.share(table)  # one copy per worker, for both maps below
        assert eng.slots == 2
        for size in (None, 7):
            done.clear()
            got = eng.map(_scaled, items, keys=[f"m{i}" for i in items], common=(handle, 3.0),
                          chunk_size=size, progress=done.append)
            assert got == ref  # same function, same inputs, failures in place
            assert sum(done) == len(items) and len(done) == len(chunk_sizes(40, 2, size))


def test_local_database_is_reused_and_reopened_when_the_database_is_made_anew(tmp_path: Path) -> None:
    th = TimeHistory(np.arange(4) * 0.1, {"alpha": Channel(np.zeros(4), "rad")})
    with Database.init(tmp_path / "db") as db:
        db.import_maneuver(ManeuverMeta("m1"), th)
    a = local_database(tmp_path / "db")
    assert local_database(str(tmp_path / "db")) is a and a.ids() == ["m1"]
    (tmp_path / "db").rename(tmp_path / "old")
    with Database.init(tmp_path / "db") as db:
        db.import_maneuver(ManeuverMeta("m2"), th)
    b = local_database(tmp_path / "db")
    assert b is not a and b.ids() == ["m2"]
