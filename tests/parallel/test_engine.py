"""The per-maneuver engine: in process and on a local Dask cluster give the same answers."""

import os

import dask
import dask.distributed  # noqa: F401 - loads Dask's distributed configuration before the tests change it
import numpy as np

from aerofit.parallel import Engine, TaskFailure


def work(x):
    if x == "bad":
        raise ValueError("channel 'q' is missing")
    rng = np.random.default_rng(int(x))
    a = rng.standard_normal((200, 5))
    return float(np.linalg.svd(a, compute_uv=False)[0])


def killer(x):
    if x == "kill":
        os._exit(1)  # the worker process dies mid-task
    return work(x)


def test_in_process_map_reports_failures_in_order():
    items = ["1", "bad", "3"]
    out = Engine().map(work, items, keys=items)
    assert isinstance(out[1], TaskFailure) and "channel 'q'" in out[1].message and out[1].key == "bad"
    assert out[0] == work("1") and out[2] == work("3")


def test_local_dask_matches_in_process_and_survives_a_killed_worker():
    items = [str(i) for i in range(8)]
    ref = Engine().map(work, items)
    # one worker death is enough to give up on a task (Dask's default, 3 retries, costs a worker
    # restart each, twice over: the engine reruns the item alone before reporting it)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), Engine(workers=2) as eng:
        got = eng.map(work, items)
        assert got == ref  # bit-identical: same function, same inputs
        # "1" travels in the killer's chunk: it is rerun alone and survives; only the killer fails
        mixed = eng.map(killer, ["1", "kill", "2"], keys=["m1", "m-kill", "m2"], chunk_size=2)
    assert mixed[0] == work("1") and mixed[2] == work("2")
    assert isinstance(mixed[1], TaskFailure) and mixed[1].key == "m-kill"


def _double(x: int) -> int:
    return 2 * x


def _negate(x: int) -> int:
    return -x


def test_two_maps_over_the_same_keys_give_their_own_results() -> None:
    # regression: task keys were derived from the item keys only, so the second map over the same
    # maneuvers got the first map's cached results back from the scheduler
    with Engine(workers=1) as eng:
        keys = ["m1", "m2"]
        assert eng.map(_double, [1, 2], keys=keys) == [2, 4]
        assert eng.map(_negate, [1, 2], keys=keys) == [-1, -2]


def _environment(_: int) -> tuple[str | None, str | None]:
    return os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OMP_NUM_THREADS")


def test_local_workers_keep_glibc_adaptive_trimming_and_single_threaded_blas() -> None:
    # Dask's default MALLOC_TRIM_THRESHOLD_=65536 made a block calibration 1.6x slower on the
    # workers (parallel.Engine removes it); its single-threaded BLAS setting stays
    with Engine(workers=1) as eng:
        assert eng.map(_environment, [0]) == [(None, "1")]
    # the caller's Dask configuration is left as it was
    assert dask.config.get("distributed.nanny.pre-spawn-environ")["MALLOC_TRIM_THRESHOLD_"] == 65536
