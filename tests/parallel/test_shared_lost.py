"""Shared arguments (Engine.share) outlive the workers that held them: Dask cannot recover
scattered data once every worker holding it has died, so the engine sends it again."""

from __future__ import annotations

import os
import signal
import time

import pytest

from aerofit.parallel import Engine, Shared

pytest.importorskip("dask.distributed", reason="the Dask engine needs the optional dask extra")
pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL (POSIX)")


def _scaled(x: int, table: dict[str, int]) -> int:
    return x * table["scale"]


def test_a_shared_argument_lost_with_its_only_worker_is_sent_again() -> None:
    with Engine(workers=1) as eng:
        handle = eng.share({"scale": 3})
        assert isinstance(handle, Shared)
        assert eng.map(_scaled, [1, 2], common=(handle,)) == [3, 6]
        (pid,) = eng.client.run(os.getpid).values()
        os.kill(pid, signal.SIGKILL)  # the only copy goes with it; the nanny starts a new worker
        deadline = time.monotonic() + 60
        while eng._shared[handle.key][1].status == "finished":
            assert time.monotonic() < deadline, "the scheduler never noticed the lost worker"
            time.sleep(0.05)
        assert eng.map(_scaled, [1, 2, 3], common=(handle,)) == [3, 6, 9]
        assert pid not in set(eng.client.run(os.getpid).values())


def test_a_handle_of_another_engine_is_refused() -> None:
    from aerofit.errors import AerofitError

    with Engine(workers=1) as eng:
        with pytest.raises(AerofitError, match="shared handle of another"):
            eng.map(_scaled, [1], common=(Shared("not-ours"),))
