"""The simulator's entry points compile with fewer garbage collections, and restore the thresholds.

``aerofit.sim._integrate.call_kernel`` raises Python's cyclic-GC thresholds while a kernel
without a compiled signature runs (the compile is mostly numba making and dropping IR objects);
the thresholds must come back exactly, also when the kernel raises and when threads overlap.
"""

from __future__ import annotations

import gc
import threading

import pytest

from aerofit.sim._integrate import COMPILE_GC_THRESHOLD, call_kernel


class _Kernel:
    def __init__(self, signatures, body=None):  # type: ignore[no-untyped-def]
        self.signatures = signatures
        self.body = body
        self.seen = None

    def __call__(self, *args):  # type: ignore[no-untyped-def]
        self.seen = gc.get_threshold()
        if self.body is not None:
            self.body()
        return args


def test_thresholds_raised_only_while_compiling():
    before = gc.get_threshold()
    fresh = _Kernel([])
    assert call_kernel(fresh, 1, 2) == (1, 2)
    assert fresh.seen == COMPILE_GC_THRESHOLD and gc.get_threshold() == before
    compiled = _Kernel(["(float64,)"])
    call_kernel(compiled)
    assert compiled.seen == before

    def fail():  # type: ignore[no-untyped-def]
        raise ValueError("boom")

    with pytest.raises(ValueError):
        call_kernel(_Kernel([], fail))
    assert gc.get_threshold() == before


def test_overlapping_threads_restore_the_thresholds():
    before = gc.get_threshold()
    inside = threading.Barrier(2)
    kernels = [_Kernel([], lambda: inside.wait(timeout=10)) for _ in range(2)]
    threads = [threading.Thread(target=call_kernel, args=(k,)) for k in kernels]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(k.seen == COMPILE_GC_THRESHOLD for k in kernels)
    assert gc.get_threshold() == before
