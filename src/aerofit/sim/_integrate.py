"""Compiled fixed-step RK4 over a batch of trajectories (one compiled copy, see :func:`run_core`).

Inputs are sampled on a uniform grid (the data rate) and interpolated linearly at every RK4
stage time: within data interval k a stage at fraction f uses u = U[k] + f (U[k+1] - U[k]) and
the interval's slope for input rates.  Outputs at sample k come from the derivative evaluated at
(t_k, x_k), which is also the first RK4 stage of the next step, so they cost nothing extra.
"""

from __future__ import annotations

import gc
import math
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numba import njit

from ._aero import make_plan
from ._layout import (
    A_ALPHA,
    A_BETA,
    A_V,
    AC_ENV,
    N_AUX,
    N_IN,
    N_OUT,
    N_STATE,
    N_VAR,
    ST_ALPHA,
    ST_BETA,
    ST_H,
    ST_NONFINITE,
    ST_OK,
    ST_RATE,
    ST_V,
)
from ._nrt import _ix, borrow
from ._override import N_OV, apply_override, interp_override
from .eom import derivative
from .sensors import sensor_outputs

# fastmath "contract" only: LLVM may fuse a multiply and an add into one FMA (one rounding instead
# of two), nothing else of fast-math (no reassociation, no reciprocal approximations, NaN and
# inf kept).  The derivative, the aero model and the sensors are inlined into run_core and so
# compile under its flags: 6 % of an RK4 step with the S-3B truth model (1.31 -> 1.23 us, six
# alternating runs on one core).  Results change in the last bits: the output-error
# benchmark's SciPy baseline, which integrates this kernel through solve_ivp, was sensitive to
# them until its finite-difference step was made 1e-5 (see benchmarks/output_error.py).
_JIT: dict[str, Any] = dict(cache=True, error_model="numpy", nogil=True, fastmath={"contract"})
_INL: dict[str, Any] = dict(inline="always", **_JIT)

#: Python's cyclic-GC thresholds while a simulator kernel may compile (see :func:`call_kernel`).
COMPILE_GC_THRESHOLD = (100_000, 20, 20)
_gc_lock = threading.Lock()
_gc_users = 0
_gc_saved = (700, 10, 10)


@contextmanager
def _fewer_collections() -> Iterator[None]:
    """:data:`COMPILE_GC_THRESHOLD` in force while any thread is inside (restored after the last)."""
    global _gc_users, _gc_saved
    with _gc_lock:
        if _gc_users == 0:
            _gc_saved = gc.get_threshold()
            gc.set_threshold(*COMPILE_GC_THRESHOLD)
        _gc_users += 1
    try:
        yield
    finally:
        with _gc_lock:
            _gc_users -= 1
            if _gc_users == 0:
                gc.set_threshold(*_gc_saved)


def call_kernel(kernel: Any, *args: Any) -> Any:
    """``kernel(*args)`` for a compiled simulator entry point; while it may compile (no
    signature in this process yet) Python's cyclic garbage collector runs ~140x less often.

    numba's compiler makes and drops millions of IR objects on the inlined derivative (every
    inlining deep-copies the callee's IR), and with the default thresholds (a young-generation
    pass every 700 allocations) the collector took about a quarter of the compile: the first
    simulation on an empty cache compiled in 69 s CPU with them, 50 s with these (peak memory
    601 -> 664 MB) on the shared 2-core machine.  A load from the cache is not slowed.
    """
    if kernel.signatures:
        return kernel(*args)
    with _fewer_collections():
        return kernel(*args)


@njit(**_INL)
def interp_inputs(U, k, f, n, dt, u, ud):  # type: ignore[no-untyped-def]
    """Inputs at fraction *f* of data interval *k* (k = n-1 holds the last sample)."""
    if k >= n - 1:
        k0 = n - 2
        f = 1.0
    else:
        k0 = k
    for j in range(U.shape[1]):
        a = U[k0, j]
        d = U[k0 + 1, j] - a
        u[j] = a + f * d
        ud[j] = d / dt


@njit(**_INL)
def check_state(x, aux, ac):  # type: ignore[no-untyped-def]
    """Divergence status of a state (0 = fine), see :data:`REASONS`."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return ST_NONFINITE
    for i in range(aux.shape[0]):
        if not math.isfinite(aux[i]):
            return ST_NONFINITE
    if aux[A_ALPHA] < ac[AC_ENV] or aux[A_ALPHA] > ac[AC_ENV + 1]:
        return ST_ALPHA
    if aux[A_BETA] < ac[AC_ENV + 2] or aux[A_BETA] > ac[AC_ENV + 3]:
        return ST_BETA
    if aux[A_V] < ac[AC_ENV + 4] or aux[A_V] > ac[AC_ENV + 5]:
        return ST_V
    h = -x[2]
    if h < ac[AC_ENV + 6] or h > ac[AC_ENV + 7]:
        return ST_H
    rmax = ac[AC_ENV + 8]
    if abs(x[10]) > rmax or abs(x[11]) > rmax or abs(x[12]) > rmax:
        return ST_RATE
    return ST_OK


@njit(**_JIT)
def run_core(x0, U, OV, mask, n, dt, nsub, plan, active, ca, ac, g_n1, g_mach, g_alt, table, states, outputs, deriv):  # type: ignore[no-untyped-def]
    """Integrate one trajectory over *n* samples; returns (status, index of the failing sample).

    The one compiled copy of the RK4 loop and the (inlined, large) right-hand side: the
    trajectory kernels, the state-override kernel of output error and the single derivative
    evaluation of trim and of independent integrators all run through it, because numba
    compiles an inlined function once per caller and every copy of the derivative costs about
    a minute of compiling on a fresh install.  One call site for the derivative: stage 0 of
    the first sub-step at sample k is also the output evaluation at t_k.

    *plan* is :func:`~aerofit.sim._aero.make_plan`'s.  State override (:mod:`aerofit.sim._override`): where any
    entry of *mask* is set, the masked quantities of ``OV`` (n, N_OV) are written into the state
    at every step start and every RK4 stage; otherwise ``OV`` is not read.  A non-empty *deriv*
    (N_STATE + N_AUX) asks for the derivative at sample 0 only (*n* = 1, ``U`` two rows: the
    inputs at 0 and one data interval later): state derivative and auxiliaries go to *deriv*,
    the sensor outputs to ``outputs[0]``, and the envelope is not checked.
    """
    # All scratch lives in one array, and the hot loop uses reference-count-free views of it
    # (see _nrt.py).  A borrowed view does not keep its data alive, so ``work`` is used again
    # after the loop (single exit, no early return): numba frees a local array after its last
    # use, and freed scratch would be handed to the next allocation inside the aero model.
    work = np.empty(6 * N_STATE + 4 * N_IN + N_AUX + N_VAR + 6 + N_OV)
    work[:N_STATE] = x0
    o = 0
    x = borrow(work[o:o + N_STATE])
    o += N_STATE
    xt = borrow(work[o:o + N_STATE])
    o += N_STATE
    K = borrow(work[o:o + 4 * N_STATE].reshape((4, N_STATE)))
    o += 4 * N_STATE
    u = borrow(work[o:o + N_IN])
    o += N_IN
    ud = borrow(work[o:o + N_IN])
    o += N_IN
    ua = borrow(work[o:o + N_IN])
    o += N_IN
    du = borrow(work[o:o + N_IN])
    o += N_IN
    aux = borrow(work[o:o + N_AUX])
    o += N_AUX
    var = borrow(work[o:o + N_VAR])
    o += N_VAR
    coef = borrow(work[o:o + 6])
    o += 6
    ov = borrow(work[o:o + N_OV])
    # the arguments are kept alive by the caller
    plan = borrow(plan)
    U, OV, mask, active, ca, ac = borrow(U), borrow(OV), borrow(mask), borrow(active), borrow(ca), borrow(ac)
    g_n1, g_mach, g_alt, table = borrow(g_n1), borrow(g_mach), borrow(g_alt), borrow(table)
    states, outputs, deriv = borrow(states), borrow(outputs), borrow(deriv)
    override = False
    for j in range(mask.shape[0]):
        override = override or mask[j]
    only_derivative = deriv.shape[0] > 0
    h = dt / nsub
    fs = 1.0 / nsub
    status = ST_OK
    fail = -1
    nin = U.shape[1]
    for k in range(n):
        # this data interval's inputs (as interp_inputs): u = ua + f du, rates du / dt
        k0 = _ix(k if k < n - 1 else max(n - 2, 0))
        for j in range(nin):
            a = U[k0, j]
            d = U[k0 + _ix(1), j] - a
            ua[j] = a
            du[j] = d
            ud[j] = d / dt
        for s in range(nsub):
            for st in range(4):
                if st == 0:
                    f = s * fs
                elif st == 3:
                    f = (s + 1.0) * fs
                else:
                    f = (s + 0.5) * fs
                if k >= n - 1 and n > 1:
                    f = 1.0
                if st != 2:  # stage 2 has stage 1's time
                    for j in range(nin):
                        u[j] = ua[j] + f * du[j]
                    if override:
                        interp_override(OV, k, f, n, ov)
                if st == 0:
                    if override:  # the state itself carries the override at each (sub)step start
                        apply_override(x, u, ov, mask)
                    for i in range(N_STATE):
                        xt[i] = x[i]
                elif st == 1:
                    for i in range(N_STATE):
                        xt[i] = x[i] + 0.5 * h * K[0, i]
                elif st == 2:
                    for i in range(N_STATE):
                        xt[i] = x[i] + 0.5 * h * K[1, i]
                else:
                    for i in range(N_STATE):
                        xt[i] = x[i] + h * K[2, i]
                if override and st != 0:
                    apply_override(xt, u, ov, mask)
                derivative(xt, u, ud, plan, active, ca, ac, g_n1, g_mach, g_alt, table, K[st], aux, var, coef)
                if st == 0 and s == 0:
                    if only_derivative:
                        for i in range(N_STATE):
                            deriv[i] = K[0, i]
                        for i in range(N_AUX):
                            deriv[N_STATE + i] = aux[i]
                    else:
                        status = check_state(x, aux, ac)
                    if status != ST_OK:
                        fail = k
                        break
                    for i in range(N_STATE):
                        states[k, i] = x[i]
                    sensor_outputs(x, K[0], aux, u, ac, outputs[k])
                    if k == n - 1:
                        break
            if status != ST_OK or k == n - 1:
                break
            for i in range(N_STATE):
                x[i] += h / 6.0 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
        if status != ST_OK or k == n - 1:
            break
    if status != ST_OK:
        for kk in range(fail, n):
            for i in range(N_STATE):
                states[kk, i] = np.nan
            for i in range(N_OUT):
                outputs[kk, i] = np.nan
    work[0] += 0.0  # keeps ``work`` alive until here (see above)
    return status, fail


def no_override(M: int) -> tuple[np.ndarray, np.ndarray]:
    """(OV, mask) arguments of the batch kernel for runs without state override."""
    return np.zeros((M, 1, N_OV)), np.zeros(N_OV, dtype=np.bool_)


def run_one(x0, U, n, dt, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table, states, outputs):  # type: ignore[no-untyped-def]
    """Integrate one trajectory over *n* samples into *states*, *outputs*; returns (status,
    index of the failing sample).  A batch of one through :func:`run_batch_serial`, so it
    shares the compiled code of every other run (C-contiguous writable arrays expected)."""
    status = np.zeros(1, dtype=np.int64)
    fail_k = np.zeros(1, dtype=np.int64)
    call_kernel(run_batch_serial, x0[None, :], U[None, :, :], *no_override(1), np.array([n], dtype=np.int64),
                np.array([float(dt)]), np.zeros(1, dtype=np.int64), int(nsub), theta[None, :], active[None, :], ca, ac,
                g_n1, g_mach, g_alt, table, states[None, :, :], outputs[None, :, :], status, fail_k, np.empty((1, 0)))
    return int(status[0]), int(fail_k[0])


@njit(**_JIT)
def run_batch_serial(X0, U, OV, mask, nsamp, dt, which, nsub, theta, active, ca, ac, g_n1, g_mach, g_alt, table,  # type: ignore[no-untyped-def]
                     states, outputs, status, fail_k, deriv):
    """Integrate trajectories b = 0..B-1 on the calling thread (it releases the GIL: the
    parallel batch runs slices of it on Python threads, see ``simulate.run_kernel``).

    Trajectory b uses input (and override) set ``which[b]``; ``OV`` (M, n, N_OV) is read only
    where *mask* has an entry set.  *deriv* is (B, 0) for trajectories, or (B, N_STATE + N_AUX)
    for one derivative evaluation each (:func:`run_core`).  The only entry point from Python
    into the simulator's compiled code besides :func:`derivative_plan_at`: every entry point
    links and emits its own copy of the large right-hand side (several seconds of compiling).
    """
    for b in range(X0.shape[0]):
        m = which[b]
        plan = make_plan(theta[b], active[b], ca)
        st, kf = run_core(X0[b], U[m], OV[m], mask, nsamp[m], dt[m], nsub, plan, active[b], ca, ac,
                          g_n1, g_mach, g_alt, table, states[b], outputs[b], deriv[b])
        status[b] = st
        fail_k[b] = kf


@njit(**_JIT)
def prepare(theta, active, ca):  # type: ignore[no-untyped-def]
    """The aero model's plan for (theta, active) (:func:`aerofit.sim._aero.make_plan`), for
    callers that evaluate the derivative many times with one parameter vector."""
    return make_plan(theta, active, ca)


def _inputs_at(U, k, f, n, dt):  # type: ignore[no-untyped-def]
    """:func:`interp_inputs` in NumPy: (u, ud) at fraction *f* of data interval *k*."""
    if k >= n - 1:
        k0, f = n - 2, 1.0
    else:
        k0 = k
    d = U[k0 + 1] - U[k0]
    return U[k0] + f * d, d / dt


def derivative_at(x, U, k, f, n, dt, theta, active, ca, ac, g_n1, g_mach, g_alt, table):  # type: ignore[no-untyped-def]
    """(xdot, aux, outputs) at fraction *f* of data interval *k*: the same right-hand side the
    integrator uses, for trim and tests (through :func:`run_batch_serial`'s one-evaluation
    mode; C-contiguous writable arrays expected)."""
    u, ud = _inputs_at(U, k, f, n, dt)
    U2 = np.empty((1, 2, N_IN))
    U2[0, 0] = u
    U2[0, 1] = u + ud * dt
    states = np.empty((1, 1, N_STATE))
    out = np.empty((1, 1, N_OUT))
    deriv = np.empty((1, N_STATE + N_AUX))
    status = np.zeros(1, dtype=np.int64)
    call_kernel(run_batch_serial, np.array(x, dtype=np.float64)[None, :], U2, *no_override(1), np.ones(1, dtype=np.int64),
                np.array([float(dt)]), np.zeros(1, dtype=np.int64), 1, theta[None, :], active[None, :], ca, ac,
                g_n1, g_mach, g_alt, table, states, out, status, status.copy(), deriv)
    return deriv[0, :N_STATE], deriv[0, N_STATE:], out[0, 0]


@njit(**_JIT)
def derivative_plan_at(x, U, k, f, n, dt, plan, active, ca, ac, g_n1, g_mach, g_alt, table):  # type: ignore[no-untyped-def]
    """:func:`derivative_at` with the plan made once by :func:`prepare`."""
    u = np.empty(N_IN)
    ud = np.empty(N_IN)
    interp_inputs(U, k, f, n, dt, u, ud)
    # run_core's one-evaluation mode: sample 0 of a two-row input history with these inputs
    # and rates
    U2 = np.empty((2, N_IN))
    for j in range(N_IN):
        U2[0, j] = u[j]
        U2[1, j] = u[j] + ud[j] * dt
    states = np.empty((1, N_STATE))
    out = np.empty((1, N_OUT))
    deriv = np.empty(N_STATE + N_AUX)
    one = np.int64(1)
    run_core(x.copy(), U2, np.zeros((1, N_OV)), np.zeros(N_OV, dtype=np.bool_), one, dt, one, plan, active, ca, ac,
             g_n1, g_mach, g_alt, table, states, out, deriv)
    return deriv[:N_STATE].copy(), deriv[N_STATE:].copy(), out[0].copy()
