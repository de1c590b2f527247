"""Batched 6-DOF simulation: many trajectories (maneuvers × parameter sets) in one compiled call.

>>> # result = simulate(model, inputs, trim, theta=thetas)          # doctest: +SKIP
>>> # result.output("alpha"), result.diverged, result.time_history(0)

Each trajectory has its own input set (``input_index``), parameter vector ``theta``, active
mask and initial state.  Integration is fixed-step RK4 at the data rate with ``substeps``
sub-steps per sample (:mod:`aerofit.sim._integrate`).  A trajectory that produces a
non-finite state or leaves the aircraft's envelope stops there; the others go on, and the
result says which stopped, when, and why.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Literal

import numba
import numpy as np

from ..errors import SimulationError, missing_channel
from ..records import Channel, TimeHistory
from ._integrate import call_kernel, derivative_at, derivative_plan_at, no_override, prepare, run_batch_serial
from ._layout import N_IN, N_OUT, N_STATE, OUTPUT_NAMES, OUTPUT_UNITS, REASONS, STATE_NAMES
from .inputs import SimInputs
from .model import SimModel


def kernel_array(a: Any, dtype: Any = np.float64) -> np.ndarray:
    """*a* as a C-contiguous, writable array of *dtype*, copied only when it is not one.

    numba specialises a compiled kernel on the exact array type, read-only included: a frozen
    trim state or parameter vector would compile a second copy of the simulator (about 25 s on
    this machine, once per install) beside the one the campaign's writable arrays compiled.
    Every kernel call goes through this, so each kernel has one signature."""
    arr = np.asarray(a, dtype=dtype)
    if arr.flags.c_contiguous and arr.flags.writeable:
        return arr
    return np.array(arr, dtype=dtype, order="C")

log = logging.getLogger(__name__)

#: Trajectory-steps from which :func:`simulate` runs a batch on several threads by default
#: (below, starting the threads costs more than it saves).
PARALLEL_MIN_STEPS = 20_000

Mode = Literal["absolute", "increments"]


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SimResult:
    """Simulated trajectories.

    Attributes
    ----------
    t : ndarray (B, n) [s] -- sample times (NaN beyond a trajectory's own length)
    n_samples : ndarray (B,) -- samples of each trajectory's input set
    states : ndarray (B, n, 13) -- :data:`STATE_NAMES`; NaN from the failing sample on
    outputs : ndarray (B, n, N_OUT) -- :data:`OUTPUT_NAMES` (standard channel names, SI)
    diverged : ndarray (B,) bool
    reasons : tuple of str -- why each diverged trajectory stopped ("" if it did not)
    diverged_at : ndarray (B,) [s] -- time of the first bad sample (NaN if none)
    names : tuple of str -- a label per trajectory
    """

    t: np.ndarray
    n_samples: np.ndarray
    states: np.ndarray
    outputs: np.ndarray
    diverged: np.ndarray
    reasons: tuple[str, ...]
    diverged_at: np.ndarray
    names: tuple[str, ...]

    output_names = OUTPUT_NAMES
    state_names = STATE_NAMES

    @property
    def n_trajectories(self) -> int:
        return int(self.states.shape[0])

    @property
    def success(self) -> bool:
        """True when no trajectory diverged."""
        return not bool(np.any(self.diverged))

    def output(self, name: str) -> np.ndarray:
        """One output channel, shape (B, n)."""
        if name not in OUTPUT_NAMES:
            raise missing_channel(name, OUTPUT_NAMES, where="simulation outputs")
        return self.outputs[:, :, OUTPUT_NAMES.index(name)]

    def state(self, name: str) -> np.ndarray:
        if name not in STATE_NAMES:
            raise missing_channel(name, STATE_NAMES, where="simulation states")
        return self.states[:, :, STATE_NAMES.index(name)]

    def valid_length(self, i: int) -> int:
        """Samples of trajectory *i* before divergence."""
        bad = np.flatnonzero(np.isnan(self.states[i, : int(self.n_samples[i]), 0]))
        if self.diverged[i] and bad.size:
            return int(bad[0])
        return int(self.n_samples[i])

    def time_history(self, i: int, channels: Sequence[str] | None = None) -> TimeHistory:
        """Trajectory *i* as a :class:`TimeHistory` of output channels (samples before divergence)."""
        n = self.valid_length(i)
        if n < 2:
            raise SimulationError(f"trajectory {self.names[i]!r} diverged at its first step ({self.reasons[i]}); no history")
        names = list(channels) if channels is not None else list(OUTPUT_NAMES)
        for c in names:
            if c not in OUTPUT_NAMES:
                raise missing_channel(c, OUTPUT_NAMES, where="simulation outputs")
        chans = {c: Channel(self.outputs[i, :n, OUTPUT_NAMES.index(c)], unit=OUTPUT_UNITS[c], provenance="sim")
                 for c in names}
        return TimeHistory(self.t[i, :n], chans, name=self.names[i])

    def to_pandas(self, i: int) -> Any:
        return self.time_history(i).to_pandas()

    def summary(self) -> str:
        nd = int(np.sum(self.diverged))
        lines = [f"{self.n_trajectories} trajectories, {nd} diverged"]
        for i in np.flatnonzero(self.diverged)[:20]:
            lines.append(f"  {self.names[i]}: {self.reasons[i]} at t = {self.diverged_at[i]:.3f} s")
        return "\n".join(lines)


def _as_list(inputs: SimInputs | Sequence[SimInputs]) -> list[SimInputs]:
    if isinstance(inputs, SimInputs):
        return [inputs]
    out = list(inputs)
    for i, s in enumerate(out):
        if not isinstance(s, SimInputs):
            raise SimulationError(f"inputs[{i}] is {type(s).__name__}, expected SimInputs (see build_inputs)")
    if not out:
        raise SimulationError("no inputs given")
    return out


def _initial_states(initial: Any, B_hint: int | None) -> tuple[np.ndarray, list[Any] | None]:
    from .trim import TrimResult

    if isinstance(initial, TrimResult):
        return initial.x0[None, :], [initial]
    if isinstance(initial, (list, tuple)) and initial and isinstance(initial[0], TrimResult):
        return np.stack([tr.x0 for tr in initial]), list(initial)
    x0 = np.atleast_2d(np.asarray(initial, dtype=float))
    if x0.shape[1] != N_STATE:
        raise SimulationError(f"initial states must have {N_STATE} columns {STATE_NAMES}, got shape {x0.shape}")
    return x0, None


#: Positions of the per-trajectory arrays in :func:`run_batch_serial`'s arguments (the rest are
#: shared by all trajectories); the last one, *deriv*, is appended by :func:`run_kernel`.
_PER_TRAJECTORY = (0, 6, 8, 9, 16, 17, 18, 19, 20)


def run_kernel(args: tuple[Any, ...], parallel: bool | None = None) -> None:
    """Run the batch kernel on ``args`` (:func:`run_batch_serial`'s arguments without *deriv*)
    through :func:`run_threaded`."""
    B = args[0].shape[0]
    run_threaded(run_batch_serial, (*args, np.empty((B, 0))), _PER_TRAJECTORY, args[4], args[6], args[7], parallel)


def run_threaded(kernel: Any, args: tuple[Any, ...], per_trajectory: tuple[int, ...], nsamp: np.ndarray,
                 which: np.ndarray, nsub: int, parallel: bool | None = None) -> None:
    """``kernel(*args)`` for a compiled batch kernel whose first argument holds one row per
    trajectory (the arguments at *per_trajectory* are sliced with it; *nsamp*, *which*, *nsub*
    size the work).

    In parallel, slices of the batch go to ``numba.get_num_threads()`` Python threads (the
    kernel releases the GIL), handed out as threads free up: a core slowed by other processes,
    or a trajectory that stops early, does not leave the others idle.  Threads rather than a
    numba ``prange`` kernel because a parallel kernel is one more compiled copy of the whole
    simulator (about 20 s of compiling on a fresh install).  Default as :func:`simulate`'s.
    """
    B = args[0].shape[0]
    threads = numba.get_num_threads()
    if parallel is None:
        work = int(np.sum(nsamp[which])) * int(nsub)
        parallel = threads > 1 and B >= 2 * threads and work >= PARALLEL_MIN_STEPS
    if not parallel or threads < 2 or B < 2:
        call_kernel(kernel, *args)
        return
    size = max(1, min(8, B // (8 * threads)))

    def piece(lo: int) -> None:
        hi = min(B, lo + size)
        call_kernel(kernel, *(a[lo:hi] if i in per_trajectory else a for i, a in enumerate(args)))

    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="aerofit-sim") as pool:
        for f in [pool.submit(piece, lo) for lo in range(0, B, size)]:
            f.result()


def simulate(
    model: SimModel,
    inputs: SimInputs | Sequence[SimInputs],
    initial: Any,
    *,
    theta: np.ndarray | None = None,
    active: np.ndarray | None = None,
    input_index: np.ndarray | Sequence[int] | None = None,
    substeps: int = 1,
    mode: Mode = "absolute",
    names: Sequence[str] | None = None,
    parallel: bool | None = None,
) -> SimResult:
    """Simulate B trajectories in one compiled, parallel call.

    Parameters
    ----------
    model : SimModel
    inputs : SimInputs or sequence of M of them (maneuvers)
    initial : initial state(s) (13,) or (B, 13), or a :class:`TrimResult` / sequence of B
        (their ``x0``; needed for ``mode="increments"``)
    theta : (P,) or (B, P) aero parameters; default the model's own values
    active : (B, T) bool term masks; default from each maneuver's configuration
    input_index : (B,) which input set each trajectory uses; default ``range(B)`` when B = M,
        zeros when M = 1
    substeps : RK4 steps per data interval (≥ 1)
    mode : "absolute" -- recorded inputs as given; "increments" -- recorded deflections applied
        about each trajectory's trim (:meth:`SimInputs.about_trim`)
    names : a label per trajectory
    parallel : integrate the trajectories on ``numba.get_num_threads()`` threads (set with
        ``numba.set_num_threads``; :func:`run_kernel`); default
        when there are at least two threads and the batch has enough work to share
        (:data:`PARALLEL_MIN_STEPS` trajectory-steps, at least two trajectories per thread).
        The results do not depend on it.
    """
    ins = _as_list(inputs)
    x0, trims = _initial_states(initial, None)
    M = len(ins)
    P = model.n_params
    th = model.theta0 if theta is None else np.asarray(theta, dtype=float)
    if th.ndim == 1:
        th = th[None, :]
    B = max(x0.shape[0], th.shape[0]) if input_index is None else len(np.asarray(input_index))
    if input_index is None:
        if B == M or M == 1:
            idx = np.arange(B) if B == M else np.zeros(B, dtype=np.int64)
        elif x0.shape[0] == 1 and th.shape[0] == 1:
            B = M
            idx = np.arange(M)
        else:
            raise SimulationError(f"{M} input sets and {B} trajectories: give input_index= to pair them")
    else:
        idx = np.asarray(input_index, dtype=np.int64)
        if np.any(idx < 0) or np.any(idx >= M):
            raise SimulationError(f"input_index must lie in 0..{M - 1}, got {idx.min()}..{idx.max()}")
    if x0.shape[0] == 1 and B > 1:
        x0 = np.repeat(x0, B, axis=0)
        if trims is not None:
            trims = trims * B
    if th.shape[0] == 1 and B > 1:
        th = np.repeat(th, B, axis=0)
    if x0.shape[0] != B or th.shape[0] != B:
        raise SimulationError(f"{B} trajectories but {x0.shape[0]} initial states and {th.shape[0]} theta rows")
    if th.shape[1] != P:
        raise SimulationError(f"theta has {th.shape[1]} parameters, the model has {P}")
    if substeps < 1:
        raise SimulationError(f"substeps must be >= 1, got {substeps}")
    if mode == "increments":
        if trims is None:
            raise SimulationError("mode='increments' needs TrimResult initial conditions (the trim inputs)")
        # one input set per distinct (maneuver, trim) pair
        sets: dict[tuple[int, int], int] = {}
        new_ins: list[SimInputs] = []
        new_idx = np.empty(B, dtype=np.int64)
        for b in range(B):
            key = (int(idx[b]), id(trims[b]))
            if key not in sets:
                sets[key] = len(new_ins)
                new_ins.append(ins[idx[b]].about_trim(trims[b]))
            new_idx[b] = sets[key]
        ins, idx, M = new_ins, new_idx, len(new_ins)
    elif mode != "absolute":
        raise SimulationError(f"mode must be 'absolute' or 'increments', got {mode!r}")

    if active is None:
        masks = [model.active(s.meta) for s in ins]
        act = np.stack([masks[idx[b]] for b in range(B)])
    else:
        act = model.check_active(active)
        if act.ndim == 1:
            act = np.repeat(act[None, :], B, axis=0)
    n_max = max(s.n for s in ins)
    U = np.empty((M, n_max, N_IN))
    for m, s in enumerate(ins):
        U[m, :s.n] = s.U
        U[m, s.n:] = s.U[-1]
    nsamp = np.array([s.n for s in ins], dtype=np.int64)
    dt = np.array([s.dt for s in ins])
    ac = model.pack(model.uses_angle_rates(th))
    tn1, tm, ta, tt = model.thrust_arrays()
    states = np.empty((B, n_max, N_STATE))
    outputs = np.empty((B, n_max, N_OUT))
    status = np.zeros(B, dtype=np.int64)
    fail_k = np.zeros(B, dtype=np.int64)
    K = kernel_array
    args = (K(x0), U, *no_override(M), nsamp, dt, K(idx, np.int64), int(substeps), K(th), K(act, np.bool_), model.ca,
            K(ac), K(tn1), K(tm), K(ta), K(tt), states, outputs, status, fail_k)
    run_kernel(args, parallel)
    t = np.full((B, n_max), np.nan)
    for b in range(B):
        s = ins[idx[b]]
        t[b, :s.n] = s.t
        states[b, s.n:] = np.nan
        outputs[b, s.n:] = np.nan
    diverged = status != 0
    at = np.where(diverged, [t[b, fail_k[b]] if diverged[b] else np.nan for b in range(B)], np.nan)
    if names is None:
        names = [ins[idx[b]].name or f"trajectory {b}" for b in range(B)]
        if len(set(names)) < B:
            names = [f"{nm}#{b}" for b, nm in enumerate(names)]
    reasons = tuple(REASONS[s] for s in status)
    if np.any(diverged):
        log.info("%d of %d trajectories diverged", int(diverged.sum()), B)
    return SimResult(
        t=_ro(t), n_samples=_ro(np.array([ins[idx[b]].n for b in range(B)])), states=_ro(states),
        outputs=_ro(outputs), diverged=_ro(diverged), reasons=reasons, diverged_at=_ro(np.asarray(at, float)),
        names=tuple(names),
    )


def rhs(model: SimModel, inputs: SimInputs, theta: np.ndarray | None = None, active: np.ndarray | None = None,
        segment: int | None = None) -> Any:
    """The simulator's right-hand side ``f(t, x)`` for an independent integrator (solve_ivp).

    Inputs are interpolated exactly as the RK4 kernel does.  With *segment* = k the inputs
    come from data interval k for every t (so a segment-wise integrator sees one smooth
    polynomial piece); otherwise the interval containing t.
    """
    th = model.theta0 if theta is None else np.asarray(theta, float)
    act = model.active(inputs.meta) if active is None else model.check_active(active)
    ac = model.pack(model.uses_angle_rates(th))
    tn1, tm, ta, tt = model.thrust_arrays()
    K = kernel_array
    U = K(inputs.U)
    n, dt, t0 = inputs.n, inputs.dt, float(inputs.t[0])
    ca = model.ca
    act = K(act, np.bool_)
    ac, tn1, tm, ta, tt = K(ac), K(tn1), K(tm), K(ta), K(tt)
    plan = call_kernel(prepare, K(th), act, ca)

    def f(t: float, x: np.ndarray) -> np.ndarray:
        s = (t - t0) / dt
        k = int(np.floor(s)) if segment is None else segment
        k = min(max(k, 0), n - 2)
        xdot, _, _ = call_kernel(derivative_plan_at, K(x), U, k, s - k, n, dt, plan, act, ca, ac,
                                 tn1, tm, ta, tt)
        return xdot
    return f


def evaluate(model: SimModel, inputs: SimInputs, x: np.ndarray, k: int = 0, f: float = 0.0,
             theta: np.ndarray | None = None, active: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, float]]:
    """(state derivative, outputs by name) at state *x* and fraction *f* of data interval *k*."""
    th = model.theta0 if theta is None else np.asarray(theta, float)
    act = model.active(inputs.meta) if active is None else model.check_active(active)
    ac = model.pack(model.uses_angle_rates(th))
    K = kernel_array
    xdot, _, out = derivative_at(K(x), K(inputs.U), k, f, inputs.n, inputs.dt, K(th), K(act, np.bool_), model.ca,
                                 K(ac), *(K(a) for a in model.thrust_arrays()))
    return xdot, dict(zip(OUTPUT_NAMES, out.tolist(), strict=True))
