"""Filter error on aerofit's nonlinear 6-DOF simulation: turbulence as process noise.

Output error simulates each maneuver from its start and fits the outputs; in turbulence the
gusts move the aircraft, the simulation without them drifts off the record, and the parameters
absorb what the gusts did.  Filter error (Maine & Iliff 1981; Jategaonkar, *Flight Vehicle
System Identification*, 2nd ed., ch. 5; FVSysID's ``ml_fem``) runs a Kalman filter on the
simulation instead: at every sample k the simulated output ỹ(k) of the predicted state x̃(k)
is compared with the measurement, and the state is corrected by the gain times the innovation
ε(k) = z(k) − ỹ(k) − b before the next step is integrated::

    x̂(k) = x̃(k) + K ε(k)            x̃(k+1) = ∫ f(x, u, θ) dt from x̂(k)

The parameters are those that make the innovations smallest (maximum likelihood on them: they
are white for a correct model, unlike output error's residuals in turbulence).

Filter states and process noise
    The corrected states are the physical ones (V α β φ θ ψ p q r h, the state override's
    quantities: :mod:`aerofit.sim._filter`), those the fitted outputs see, less any measured or
    held, and the gust states ``u_g v_g w_g`` of the process noise: body-axis gust velocities,
    first-order Gauss–Markov with time constant τ = L/V (``gust_scale_length`` L, the
    maneuver's initial airspeed V), which drive the simulation through its gust inputs
    exactly as turbulence does.  Their intensities σ [m/s] are the process-noise parameters;
    the state process noise of the book (white noise on α, q, ... , intensity per √s) is also
    available, but without the gust's memory it leaves colored innovations and biased
    estimates where the gusts are correlated over the short-period time scale.

The gain
    A steady-state gain per maneuver, as in the book for nonlinear systems: the simulation is
    linearized numerically at the maneuver's start (one batched simulator step with every
    filter state perturbed both ways: the transition matrix Φ of one sample and the output
    matrix C), the a priori covariance P solves the discrete Riccati equation with the
    process noise Q of one sample and the measurement-noise covariance R_m (SciPy's DARE; the
    recursion to its fixed point where the DARE has no stabilizing solution), and
    ``K = P Cᵀ (C P Cᵀ + R_m)⁻¹``.  The measurement-noise covariance is parameterized
    directly, so ``diag(K C) ≤ 1`` holds by construction (R_m > 0), and the innovation
    covariance is ``R = C P Cᵀ + R_m``.  The gain is computed again at every pass from the
    current parameters; inside one pass it is held (its sensitivity to the aerodynamic
    parameters is left out of theirs, the book's simplification).  With ``filter_gain =
    "time-varying"`` the gain follows the simulation instead: linearized at every predicted
    state of the pass's steady filter (:meth:`FilterErrorSimProblem.linearize_along`), the
    covariance propagated along it from the steady one (:mod:`._gain_sequence`), the noise
    step's likelihood then with every sample's innovation covariance.

The filter's sample loop is compiled (:func:`aerofit.sim._filter.filter_batch`); gains may be
one per maneuver or one per sample.

The estimation, by passes (the book's two-step relaxation, with the measurement noise direct)
    0. output error (zero gain) from the given values, the book's start;
    1. noise step, parameters held: the process-noise intensities and the measurement-noise
       variances minimize the negative log-likelihood ½ Σ εᵀR⁻¹ε + ½ N ln det R of the
       innovations, by Fisher scoring in their logarithms (steps taken in the variances), the
       gradient and the information matrix from central differences through the filter, all
       perturbations in one batched run; R_m starts at R̂ − C P Cᵀ from the innovations;
    2. parameter step, gain held: the output-error machinery on the filter's predictions
       (:class:`~aerofit.estimate.output_error.estimator.OutputErrorEstimator`, its solver,
       its R relaxation, its batched sensitivities, started from the last pass's estimate);
    until the intensities change by less than 1 % and the parameters by less than 0.05 of
    their standard errors.  With zero process noise the gain vanishes and the fit is output
    error's exactly.

Standard errors: the parameters' from the information matrix of the innovations at the final
gain (the output-error covariance on them), the intensities' from the curvature of the
likelihood in their logarithm.  Output biases are the innovations' biases (they enter the
filter's corrections, so the filter applies them itself).
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.linalg import LinAlgError, solve_discrete_are

from ...errors import EstimationError, suggest
from ..output_error.problem import ANGLE_OUTPUTS, SimBatch

log = logging.getLogger(__name__)

__all__ = ["GUST_STATES", "PHYSICAL_STATES", "PROCESS_NOISE_NAMES", "FilterErrorSimProblem", "default_process_noise",
           "fit_filter_error_6dof"]

#: Physical filter states (the state override's quantities, same order).
PHYSICAL_STATES = ("V", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "h")
#: Gust states: body-axis gust velocities [m/s], first-order Gauss–Markov.
GUST_STATES = ("u_g", "v_g", "w_g")
#: Names accepted as process noise: the gust states (intensity σ [m/s]) and the physical
#: states (white noise, intensity per √s in the state's SI unit).
PROCESS_NOISE_NAMES = GUST_STATES + PHYSICAL_STATES

#: MIL-F-8785C / MIL-HDBK-1797 scale length above 2000 ft (the simulator's Dryden model).
DEFAULT_GUST_SCALE_LENGTH = 533.4  # [m] (1750 ft)
DEFAULT_GUST_SIGMA = 0.5  # [m/s] start of a gust intensity (light turbulence)

_LON_OUT = {"V", "alpha", "q", "theta", "az", "ax", "alpha_vane", "qbar", "mach", "h", "pitch"}
_LAT_OUT = {"beta", "p", "r", "phi", "psi", "ay", "beta_vane"}
# the physical states each output sees directly (the linearization gives the rest of C); a
# state the outputs cannot see is left out of the filter (its covariance has no steady state)
_STEP_GUST2 = 0.05  # the internal state of a second-order gust [m/s]
_STEP = {"V": 0.1, "alpha": 1e-3, "beta": 1e-3, "phi": 1e-3, "theta": 1e-3, "psi": 1e-3, "p": 1e-3, "q": 1e-3,
         "r": 1e-3, "h": 1.0, "u_g": 0.05, "v_g": 0.05, "w_g": 0.05}
_BIAS_SCALE = 1e-3
# the arguments of sim._filter.filter_batch with one row per trajectory
_FILTER_PER_TRAJECTORY = (0, 6, 8, 9, 16, 18, 23, 24, 25, 26, 27, 28, 29, 30)


def default_process_noise(outputs: Sequence[str]) -> tuple[str, ...]:
    """The gust states the fitted outputs call for: ``w_g`` for longitudinal outputs, ``v_g``
    for lateral ones, ``u_g`` as well where the airspeed is an output."""
    out = set(outputs)
    names = []
    if "V" in out:
        names.append("u_g")
    if out & _LAT_OUT:
        names.append("v_g")
    if out & _LON_OUT:
        names.append("w_g")
    return tuple(names)


def _filter_states(outputs: Sequence[str], overridden: Sequence[str], process_noise: Sequence[str]) -> tuple[str, ...]:
    """Physical states the filter corrects (per the axes of the outputs, less the overridden ones)
    then the gust states of the process noise."""
    out = set(outputs)
    phys: set[str] = set()
    if out & _LON_OUT:
        phys |= {"V", "alpha", "q", "theta"}
    if out & _LAT_OUT:
        phys |= {"beta", "p", "r", "phi"}
    if "psi" in out:
        phys.add("psi")
    if "h" in out:
        phys.add("h")
    phys |= {s for s in process_noise if s in PHYSICAL_STATES}
    phys -= set(overridden)
    return tuple(s for s in PHYSICAL_STATES if s in phys) + tuple(s for s in GUST_STATES if s in process_noise)


#: Gust-state models: ``"dryden"`` (the MIL-F-8785C forms: u first order, v and w second order
#: with the zero at 1/(√3 τ)), ``"first-order"`` (every component first order, Gauss–Markov).
GUST_MODELS = ("dryden", "first-order")


def _gust_order(model: str, component: int) -> int:
    return 2 if model == "dryden" and component > 0 else 1


@dataclass(frozen=True)
class GustSystem:
    """The gust states of one maneuver: transition Φ over a sample, the map C to the body-axis
    gust velocity (3 × n), and per gust component its states and the Q of one sample for unit
    intensity (σ = 1 m/s)."""

    Phi: np.ndarray
    C: np.ndarray
    blocks: dict[int, tuple[slice, np.ndarray]]


def _gust_system(components: Sequence[int], orders: Sequence[int], tau: float, dt: float) -> GustSystem:
    """Exact discretization of the gust shaping filters, unit-variance gust velocity.

    First order ``1/(1 + τ s)``: x' = −x/τ + w.  Second order ``(1 + √3 τ s)/(1 + τ s)²``
    (Dryden's lateral and vertical forms): x₁' = −2x₁/τ + x₂ + (√3/τ) w, x₂' = −x₁/τ² + w/τ²,
    the gust velocity x₁.  The white-noise intensity makes the stationary variance of x₁ one;
    the stationary covariance Pₛ then gives the Q of one sample, Pₛ − Φ Pₛ Φᵀ."""
    from scipy.linalg import expm, solve_continuous_lyapunov

    n = int(sum(orders))
    Phi = np.zeros((n, n))
    C = np.zeros((3, n))
    blocks: dict[int, tuple[slice, np.ndarray]] = {}
    o = 0
    for c, k in zip(components, orders, strict=True):
        if k == 1:
            A = np.array([[-1.0 / tau]])
            B = np.array([[1.0]])
        else:
            A = np.array([[-2.0 / tau, 1.0], [-1.0 / tau ** 2, 0.0]])
            B = np.array([[math.sqrt(3.0) / tau], [1.0 / tau ** 2]])
        Ps = solve_continuous_lyapunov(A, -B @ B.T)
        Ps = Ps / Ps[0, 0]
        F = expm(A * dt)
        sl = slice(o, o + k)
        Phi[sl, sl] = F
        C[c, o] = 1.0
        Qu = Ps - F @ Ps @ F.T
        blocks[c] = (sl, 0.5 * (Qu + Qu.T))
        o += k
    return GustSystem(Phi, C, blocks)


@dataclass(frozen=True)
class ManeuverFilter:
    """The steady-state filter of one maneuver: states, Φ, C at the start, Q, R_m, P, K."""

    states: tuple[str, ...]
    Phi: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R_m: np.ndarray  # (ny,) measurement-noise variances
    P: np.ndarray
    K: np.ndarray  # (n_states, ny)
    method: str  # "dare" or "recursion" or "none"
    K_seq: np.ndarray | None = None  # time-varying: the gain at every sample (n, n_states, ny)
    S_seq: np.ndarray | None = None  # time-varying: the innovation covariance at every sample (n, ny, ny)
    KC_seq: np.ndarray | None = None  # time-varying: diag(K C) at every sample (n, n_states)

    @property
    def R(self) -> np.ndarray:
        """Innovation covariance C P Cᵀ + R_m (the steady filter's, at the start)."""
        return self.C @ self.P @ self.C.T + np.diag(self.R_m)

    @property
    def KC(self) -> np.ndarray:
        return np.einsum("ij,ji->i", self.K, self.C)

    @property
    def gain(self) -> np.ndarray:
        """What the filter runs with: the gain per sample, or the steady one."""
        return self.K_seq if self.K_seq is not None else self.K

    @property
    def innovation_cov(self) -> np.ndarray:
        """The innovation covariance per sample (n, ny, ny), or the steady one (ny, ny)."""
        return self.S_seq if self.S_seq is not None else self.R


def steady_gain(Phi: np.ndarray, C: np.ndarray, Q: np.ndarray, R_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """(P, K, how): the a priori covariance of the steady-state filter and its gain.

    P solves ``P = Φ P Φᵀ − Φ P Cᵀ (C P Cᵀ + R_m)⁻¹ C P Φᵀ + Q`` by the structure-preserving
    doubling algorithm (Chu, Fan & Lin 2005; quadratic convergence, a few small products per
    step; ``how = "doubling"``); where it does not converge (modes the outputs cannot see and
    the noise does not drive, on or outside the unit circle), by SciPy's DARE, else by the
    Riccati recursion run to its fixed point."""
    nx = Phi.shape[0]
    Rm = np.diag(R_m)
    if not np.any(Q):
        return np.zeros((nx, nx)), np.zeros((nx, C.shape[0])), "none"
    P = _doubling(Phi, C, Q, np.asarray(R_m, float))
    how = "doubling"
    if P is None:
        how = "dare"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                P = solve_discrete_are(Phi.T, C.T, Q, Rm)
            if not np.all(np.isfinite(P)):
                P = None
        except (LinAlgError, ValueError):
            P = None
    if P is None:
        how = "recursion"
        P = Q.copy()
        for _ in range(5000):
            S = C @ P @ C.T + Rm
            Kp = P @ C.T @ np.linalg.inv(S)
            Pn = Phi @ (P - Kp @ C @ P) @ Phi.T + Q
            Pn = 0.5 * (Pn + Pn.T)
            if np.max(np.abs(Pn - P)) <= 1e-12 * (1.0 + np.max(np.abs(P))):
                P = Pn
                break
            P = Pn
        if not np.all(np.isfinite(P)):
            raise EstimationError("the filter's Riccati recursion diverged (the linearized model has unstable "
                                  "modes the outputs do not see)")
    P = 0.5 * (P + P.T)
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rm)
    return P, K, how


def _doubling(Phi: np.ndarray, C: np.ndarray, Q: np.ndarray, R_m: np.ndarray, tol: float = 1e-12,
              max_iter: int = 60) -> np.ndarray | None:
    """The filter's DARE by structure-preserving doubling; None where it does not converge."""
    A = Phi.T.copy()
    G = C.T @ (C / R_m[:, None])
    H = Q.copy()
    eye = np.eye(Phi.shape[0])
    for _ in range(max_iter):
        W = eye + G @ H
        try:
            WiA = np.linalg.solve(W, A)
            WiG = np.linalg.solve(W, G)
        except LinAlgError:
            return None
        H_new = H + A.T @ H @ WiA
        G = G + A @ WiG @ A.T
        A = A @ WiA
        if not np.all(np.isfinite(H_new)):
            return None
        if np.max(np.abs(H_new - H)) <= tol * (1.0 + np.max(np.abs(H_new))):
            return 0.5 * (H_new + H_new.T)
        H = H_new
    return None


@dataclass(frozen=True)
class FilterTrajectory:
    """The a-priori (predicted) states of a filter run at every sample: the simulator's state
    vectors (k, n_max, N_STATE) and the gust model's states (k, n_max, n_gust); NaN past a
    trajectory's end."""

    states: np.ndarray
    gust: np.ndarray


def _gain_stack(chosen: Sequence[np.ndarray | None], ns: int, ny: int, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """The gains of the run trajectories as one array (n_gains, 1 or n_max, ns, ny) and each
    trajectory's index into it (the same gain object once); None is a zero gain."""
    keys: dict[int, int] = {}
    mats: list[np.ndarray] = []
    kidx = np.empty(len(chosen), dtype=np.int64)
    for j, g in enumerate(chosen):
        key = id(g)
        if key not in keys:
            keys[key] = len(mats)
            mats.append(np.zeros((1, ns, ny)) if g is None else np.asarray(g, float).reshape(-1, ns, ny))
        kidx[j] = keys[key]
    rows = max(m.shape[0] for m in mats)
    if rows > 1:  # a gain per sample: steady gains repeated, short sequences hold their last gain
        mats = [np.concatenate([m, np.repeat(m[-1:], n_max - m.shape[0], axis=0)]) if m.shape[0] < n_max
                else m[:n_max] for m in mats]
    return np.ascontiguousarray(np.stack(mats)), kidx


class FilterErrorSimProblem:
    """A :class:`~aerofit.estimate.output_error.problem.SimulationProblem` whose ``simulate``
    returns the Kalman filter's predicted outputs ỹ (module docstring) on an
    :class:`~aerofit.estimate.output_error._sim.AerofitSimProblem`.

    Output biases are initial-state-like nuisance parameters here (``bias_<output>`` in
    :attr:`initial_state_names`): the filter subtracts them from the measurements before it
    forms the innovations, and adds them to the outputs it returns.
    """

    def __init__(self, inner: Any, outputs: Sequence[str], process_noise: Sequence[str], *,
                 output_biases: Sequence[str] = (), gust_scale_length: float = DEFAULT_GUST_SCALE_LENGTH,
                 gust_model: str = "dryden") -> None:
        from ...sim import OUTPUT_NAMES

        self.inner = inner
        if tuple(outputs) != tuple(inner.output_names):
            raise EstimationError(f"filter error: outputs {tuple(outputs)} differ from the simulation's "
                                  f"{tuple(inner.output_names)}")
        for s in process_noise:
            if s not in PROCESS_NOISE_NAMES:
                raise EstimationError(f"process_noise: {s!r} is not a filter state{suggest(s, PROCESS_NOISE_NAMES)}; "
                                      f"choose from {PROCESS_NOISE_NAMES}")
        overridden = (*inner.measured_states, *inner.hold_states)
        bad = [s for s in process_noise if s in overridden]
        if bad:
            raise EstimationError(f"process_noise: states {bad} are measured or held, the filter cannot correct them")
        if not (gust_scale_length > 0 and math.isfinite(gust_scale_length)):
            raise EstimationError(f"gust_scale_length must be a positive length [m], got {gust_scale_length!r}")
        if gust_model not in GUST_MODELS:
            raise EstimationError(f"gust_model must be one of {GUST_MODELS}, got {gust_model!r}")
        self.gust_model = gust_model
        self.output_names = tuple(outputs)
        self.maneuver_ids = inner.maneuver_ids
        self.parameter_names = inner.parameter_names
        self.process_noise = tuple(process_noise)
        base = _filter_states(outputs, overridden, process_noise)
        self._gust_comps = [GUST_STATES.index(g) for g in base if g in GUST_STATES]
        self._gust_order = [_gust_order(gust_model, c) for c in self._gust_comps]
        # the gust states: per component its velocity, then (second order) an internal state
        gust_names = [n for c, k in zip(self._gust_comps, self._gust_order, strict=True)
                      for n in (GUST_STATES[c], f"{GUST_STATES[c]}.2")[:k]]
        self.states = tuple(x for x in base if x in PHYSICAL_STATES) + tuple(gust_names)
        self.bias_outputs = tuple(output_biases)
        self.initial_state_names = tuple(inner.initial_state_names) + tuple(f"bias_{o}" for o in self.bias_outputs)
        self.gust_scale_length = float(gust_scale_length)
        self._oi = np.array([OUTPUT_NAMES.index(o) for o in self.output_names], dtype=np.int64)
        self._wrap = np.array([o in ANGLE_OUTPUTS for o in self.output_names])
        self._phys = [PHYSICAL_STATES.index(s) for s in self.states if s in PHYSICAL_STATES]
        self._n_phys = len(self._phys)
        mask = np.zeros(len(PHYSICAL_STATES), dtype=np.bool_)
        mask[self._phys] = True
        self._mask = mask
        self._b_out = np.array([self.output_names.index(o) for o in self.bias_outputs], dtype=np.int64)
        ni = len(inner.initial_state_names)
        self._n_inner_x0 = ni
        self.gains: list[np.ndarray | None] = [None] * len(self.maneuver_ids)  # (n_states, ny) per maneuver
        self.gust_systems = []
        for m in range(len(self.maneuver_ids)):
            inp = inner._inputs[m]
            V0 = float(inp.initial.V) if inp.initial is not None else float(np.nanmean(inner._hists[m]["V"]))
            self.gust_systems.append(_gust_system(self._gust_comps, self._gust_order, self.gust_scale_length / V0,
                                                  float(inp.dt)))
        self.n_filter_runs = 0

    # ---- the SimulationProblem interface ------------------------------------------------------
    @property
    def theta0(self) -> np.ndarray:
        return np.asarray(self.inner.theta0, float)

    def time(self, m: int) -> np.ndarray:
        return self.inner.time(m)

    def measured(self, m: int) -> np.ndarray:
        return self.inner.measured(m)

    def mach(self, m: int) -> float:
        return float(self.inner.mach(m))

    def initial_state_scale(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.inner.initial_state_scale(), float),
                               np.full(len(self.bias_outputs), _BIAS_SCALE)])

    def simulate(self, thetas: np.ndarray, which: np.ndarray, x0_offsets: np.ndarray | None = None) -> SimBatch:
        return self.run(thetas, which, x0_offsets)[0]

    # ---- the filter ---------------------------------------------------------------------------
    def _split_x0(self, x0_offsets: np.ndarray | None, k: int) -> tuple[np.ndarray | None, np.ndarray]:
        if x0_offsets is None:
            return None, np.zeros((k, len(self.bias_outputs)))
        x0 = np.asarray(x0_offsets, float)
        return x0[:, :self._n_inner_x0], x0[:, self._n_inner_x0:]

    def run(self, thetas: np.ndarray, which: np.ndarray, x0_offsets: np.ndarray | None = None,
            gains: Sequence[np.ndarray | None] | None = None) -> tuple[SimBatch, np.ndarray]:
        """Filter *k* trajectories (as :meth:`simulate`); *gains* per trajectory (default: each
        maneuver's :attr:`gains`), each (n_states, ny) for all samples or (n, n_states, ny) one
        per sample.  Returns the batch of predicted outputs (biases added) and the innovations
        (k, n_max, ny), zero where a sample is missing or past the end."""
        batch, innov, _ = self._run(thetas, which, x0_offsets, gains, trajectory=False)
        return batch, innov

    def run_with_states(self, thetas: np.ndarray, which: np.ndarray, x0_offsets: np.ndarray | None = None,
                        gains: Sequence[np.ndarray | None] | None = None
                        ) -> tuple[SimBatch, np.ndarray, FilterTrajectory]:
        """:meth:`run`, and the a-priori states of every sample (:class:`FilterTrajectory`)."""
        return self._run(thetas, which, x0_offsets, gains, trajectory=True)

    def _run(self, thetas: np.ndarray, which: np.ndarray, x0_offsets: np.ndarray | None,
             gains: Sequence[np.ndarray | None] | None, trajectory: bool) -> tuple[SimBatch, np.ndarray, FilterTrajectory]:
        from ...sim._filter import filter_batch
        from ...sim._layout import N_STATE, REASONS
        from ...sim.simulate import run_threaded

        thetas = np.atleast_2d(np.asarray(thetas, float))
        which = np.asarray(which, dtype=np.int64)
        k = len(which)
        x0_inner, bias = self._split_x0(x0_offsets, k)
        setup = self.inner.batch_setup(thetas, which, x0_inner)
        n_max = max(inp.n for inp in self.inner._inputs)
        ny = len(self.output_names)
        ns = len(self.states)
        ng = sum(self._gust_order)
        outputs = np.full((k, n_max, ny), np.nan)
        innov = np.zeros((k, n_max, ny))
        traj = FilterTrajectory(np.full((k, n_max, N_STATE), np.nan), np.full((k, n_max, ng), np.nan))
        self.n_filter_runs += 1
        if not setup.run.size:
            return SimBatch(outputs, setup.diverged, tuple(setup.reasons), setup.fail_time), innov, traj
        run = setup.run
        man = which[run]
        chosen = [gains[b] if gains is not None else self.gains[int(which[b])] for b in run]
        if not trajectory and not any(g is not None and np.any(g) for g in chosen):
            return (*self._unfiltered(thetas, which, x0_inner, bias), traj)  # no gain: the filter is the simulation
        Kstack, kidx = _gain_stack(chosen, ns, ny, n_max)
        a = self.inner.kernel_arrays(setup)
        R = run.size
        Z = np.full((R, n_max, ny), np.nan)
        for j, m in enumerate(man):
            z = np.asarray(self.inner.measured(int(m)), float)
            Z[j, :z.shape[0]] = z
        if self.bias_outputs:
            Z[:, :, self._b_out] -= bias[run][:, None, :]
        Phig = np.ascontiguousarray(np.stack([self.gust_systems[int(m)].Phi for m in man]))
        Cg = np.ascontiguousarray(np.stack([self.gust_systems[int(m)].C for m in man]))
        ys = np.full((R, n_max, ny), np.nan)
        eps_all = np.zeros((R, n_max, ny))
        xs = np.full((R, n_max if trajectory else 0, N_STATE), np.nan)
        gs = np.full((R, n_max if trajectory else 0, ng), np.nan)
        status = np.zeros(R, dtype=np.int64)
        fail_k = np.zeros(R, dtype=np.int64)
        args = (a.X0, a.U, a.OV, a.mask, a.nsamp, a.dt, a.which, a.substeps, a.thetas, a.active, a.ca, a.ac, *a.thrust,
                Z, Kstack, kidx, self._oi, self._wrap, np.array(self._phys, dtype=np.int64), self._mask, Phig, Cg,
                ys, eps_all, xs, gs, status, fail_k)
        run_threaded(filter_batch, args, _FILTER_PER_TRAJECTORY, a.nsamp, a.which, a.substeps)
        for j, b in enumerate(run):
            n = int(self.inner._inputs[int(man[j])].n)
            y = ys[j, :n].copy()
            if self.bias_outputs:
                y[:, self._b_out] += bias[b]
            outputs[b, :n] = y
            innov[b, :n] = eps_all[j, :n]
            if trajectory:
                traj.states[b, :n] = xs[j, :n]
                traj.gust[b, :n] = gs[j, :n]
            if status[j] != 0 and 0 <= fail_k[j] < n:
                setup.diverged[b] = True
                setup.reasons[b] = REASONS[int(status[j])]
                setup.fail_time[b] = float(fail_k[j]) * float(a.dt[a.which[j]])
                outputs[b, fail_k[j]:] = np.nan
        return SimBatch(outputs, setup.diverged, tuple(setup.reasons), setup.fail_time), innov, traj

    def _unfiltered(self, thetas: np.ndarray, which: np.ndarray, x0_inner: np.ndarray | None,
                    bias: np.ndarray) -> tuple[SimBatch, np.ndarray]:
        """Zero gain: the output-error simulation, its residuals as the innovations."""
        batch = self.inner.simulate(thetas, which, x0_inner)
        out = np.array(batch.outputs)
        innov = np.zeros_like(out)
        for b, m in enumerate(which):
            z = np.asarray(self.inner.measured(int(m)), float)
            n = z.shape[0]
            if self.bias_outputs:
                out[b][:, self._b_out] += bias[b]
            e = z - out[b, :n]
            if self._wrap.any():
                e[:, self._wrap] = (e[:, self._wrap] + math.pi) % (2 * math.pi) - math.pi
            innov[b, :n] = np.where(np.isfinite(e), e, 0.0)
        return SimBatch(out, batch.diverged, batch.reasons, batch.fail_time), innov

    def linearize(self, theta: np.ndarray, m: int, x0_offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, C) of the filter states at the start of maneuver *m*: one batched simulator step
        of the start state with each filter state perturbed both ways (central differences)."""
        a = self._one_trajectory(theta, m, x0_offsets)
        ng = sum(self._gust_order)
        Phi, C = self._linearize_at(a, m, a.X0, np.zeros((1, ng)), np.array([0]))
        return Phi[0], C[0]

    def linearize_along(self, theta: np.ndarray, m: int, traj: FilterTrajectory, row: int,
                        x0_offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(Φ_k, C_k) at every sample k of maneuver *m* but the last, linearized at the predicted
        states of row *row* of a filter run (:meth:`run_with_states`): one batched simulator
        step per sample and perturbed filter state, as :meth:`linearize`.  Shapes (n-1, ns, ns)
        and (n-1, ny, ns)."""
        a = self._one_trajectory(theta, m, x0_offsets)
        n = int(self.inner._inputs[m].n)
        X = np.ascontiguousarray(traj.states[row, :n - 1])
        G = np.ascontiguousarray(traj.gust[row, :n - 1])
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(G))):
            raise EstimationError(f"maneuver {self.maneuver_ids[m]!r}: the filter run to linearize along diverged")
        return self._linearize_at(a, m, X, G, np.arange(n - 1))

    def _one_trajectory(self, theta: np.ndarray, m: int, x0_offsets: np.ndarray | None) -> Any:
        """The kernel arrays of maneuver *m* from its start at *theta* (the linearizations')."""
        setup = self.inner.batch_setup(np.asarray(theta, float)[None, :], np.array([m], dtype=np.int64),
                                       None if x0_offsets is None else np.asarray(x0_offsets, float)[None, :self._n_inner_x0])
        if setup.run.size != 1:
            raise EstimationError(f"maneuver {self.maneuver_ids[m]!r}: the trim for the filter's linearization "
                                  f"failed: {setup.reasons[0]}")
        return self.inner.kernel_arrays(setup)

    def _linearize_at(self, a: Any, m: int, X_ref: np.ndarray, G_ref: np.ndarray,
                      ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, C) at the reference points j: simulator state ``X_ref[j]`` and gust states
        ``G_ref[j]`` at sample ``ks[j]`` of maneuver *m* (*a*: the kernel arrays of one
        trajectory of it); each filter state perturbed both ways, all points' perturbations in
        one batched one-step run."""
        from ...sim._filter import correct_batch, physical_batch
        from ...sim._layout import I_GUST, N_OUT, N_STATE
        from ...sim.simulate import run_kernel

        ns = len(self.states)
        S = len(ks)
        B = 2 * ns * S
        gs = self.gust_systems[m]
        n = int(a.nsamp[a.which[0]])
        k1 = np.minimum(ks + 1, n - 1)
        Uset = a.U[a.which[0]]
        # every point's inputs over its step, the reference gust added (it varies linearly
        # over the step, as in the filter)
        U2p = np.stack([Uset[ks], Uset[k1]], axis=1)  # (S, 2, N_IN)
        U2p[:, 0, I_GUST:I_GUST + 3] += G_ref @ gs.C.T
        U2p[:, 1, I_GUST:I_GUST + 3] += G_ref @ (gs.C @ gs.Phi).T
        OVset = a.OV[a.which[0]]
        n_ov = OVset.shape[0]
        OV2p = np.stack([OVset[np.minimum(ks, n_ov - 1)], OVset[np.minimum(k1, n_ov - 1)]], axis=1)
        rep = 2 * ns
        U2 = np.repeat(U2p, rep, axis=0)
        OV2 = np.ascontiguousarray(np.repeat(OV2p, rep, axis=0))
        X = np.repeat(np.asarray(X_ref, float), rep, axis=0)
        # the states are measured against the unperturbed gust: a gust perturbation moves the air,
        # not the aircraft (the coordinates in which the filter corrects, see filter_batch)
        U_ref = np.ascontiguousarray(U2[:, 1].copy())
        D = np.zeros((B, len(PHYSICAL_STATES)))
        h = np.array([_STEP.get(s, _STEP_GUST2) for s in self.states])
        for i, s in enumerate(self.states):
            for sg, off in ((1.0, 2 * i), (-1.0, 2 * i + 1)):
                rows = slice(off, B, rep)
                if i < self._n_phys:
                    D[rows, PHYSICAL_STATES.index(s)] = sg * h[i]
                else:  # a gust state: the gust velocity it makes now and one step on
                    gi = i - self._n_phys
                    U2[rows, 0, I_GUST:I_GUST + 3] += sg * h[i] * gs.C[:, gi]
                    U2[rows, 1, I_GUST:I_GUST + 3] += sg * h[i] * (gs.C @ gs.Phi[:, gi])
        U2 = np.ascontiguousarray(U2)
        correct_batch(X, np.ascontiguousarray(U2[:, 0]), D, self._mask)
        states = np.empty((B, 2, N_STATE))
        outs = np.empty((B, 2, N_OUT))
        status = np.zeros(B, dtype=np.int64)
        rows0 = np.zeros(B, dtype=np.int64)
        run_kernel((X, U2, OV2, a.mask, np.full(B, 2, dtype=np.int64), np.full(B, float(a.dt[a.which[0]])),
                    np.arange(B, dtype=np.int64), a.substeps, np.ascontiguousarray(a.thetas[rows0]),
                    np.ascontiguousarray(a.active[rows0]), a.ca, a.ac, *a.thrust, states, outs, status,
                    np.zeros(B, dtype=np.int64)))
        if np.any(status != 0):
            raise EstimationError(f"maneuver {self.maneuver_ids[m]!r}: the filter's linearization step diverged")
        phys1 = np.empty((B, len(PHYSICAL_STATES)))
        physical_batch(np.ascontiguousarray(states[:, 1]), U_ref, phys1)
        ny = len(self.output_names)
        Phi = np.zeros((S, ns, ns))
        C = np.zeros((S, ny, ns))
        wrap_x = np.array([s in ("phi", "psi") for s in self.states[:self._n_phys]])
        for i in range(ns):
            plus, minus = slice(2 * i, B, rep), slice(2 * i + 1, B, rep)
            dphys = phys1[plus][:, self._phys] - phys1[minus][:, self._phys]
            dphys[:, wrap_x] = (dphys[:, wrap_x] + math.pi) % (2 * math.pi) - math.pi
            Phi[:, :self._n_phys, i] = dphys / (2 * h[i])
            dy = outs[plus, 0][:, self._oi] - outs[minus, 0][:, self._oi]
            dy[:, self._wrap] = (dy[:, self._wrap] + math.pi) % (2 * math.pi) - math.pi
            C[:, :, i] = dy / (2 * h[i])
        Phi[:, self._n_phys:, self._n_phys:] = gs.Phi
        return Phi, C

    def process_noise_q(self, m: int, intensities: Mapping[str, float]) -> np.ndarray:
        """Q of one sample of maneuver *m* for the intensities (σ [m/s] of the gust states, per √s
        of the physical states)."""
        ns = len(self.states)
        Q = np.zeros((ns, ns))
        dt = float(self.inner._inputs[m].dt)
        for i, s in enumerate(self.states[:self._n_phys]):
            f = float(intensities.get(s, 0.0))
            Q[i, i] = f * f * dt
        gs = self.gust_systems[m]
        for c, (sl, Qu) in gs.blocks.items():
            f = float(intensities.get(GUST_STATES[c], 0.0))
            Q[self._n_phys + sl.start:self._n_phys + sl.stop, self._n_phys + sl.start:self._n_phys + sl.stop] = f * f * Qu
        return Q


# ------------------------------------------------------------------------------------------------
def fit_filter_error_6dof(est: Any, model: Any, maneuvers: Sequence[Any], aircraft: Any,
                          sim_options: Mapping[str, Any]) -> Any:
    """Fit by filter error (module docstring) with the settings of the output-error estimator
    *est* (its ``process_noise``, ``gust_scale_length``, ``filter_passes``); returns an
    :class:`~aerofit.estimate.output_error.estimator.OutputErrorResult` whose ``filter_error``
    holds the noise model and the filter."""
    from ..output_error._sim import AerofitSimProblem

    t_start = time.perf_counter()
    model2 = est.prepare_model(model)
    inner = AerofitSimProblem(model2, maneuvers, aircraft, outputs=est.outputs, **sim_options)
    pn = tuple(est.process_noise) if est.process_noise is not None else default_process_noise(est.outputs)
    prob = FilterErrorSimProblem(inner, est.outputs, pn, output_biases=est.output_biases,
                                 gust_scale_length=est.gust_scale_length, gust_model=est.gust_model)
    fixed_zero = all(float(v) == 0.0 for v in (est.process_noise_start or {}).values()) and bool(est.process_noise_start)
    inner_est = replace_estimator(est, prob)
    M = len(prob.maneuver_ids)
    ny = len(est.outputs)
    sig = {s: float((est.process_noise_start or {}).get(s, DEFAULT_GUST_SIGMA if s in GUST_STATES else 1e-3))
           for s in pn}
    theta = prob.theta0
    res = None
    z = None
    passes: list[dict[str, Any]] = []
    filters: list[ManeuverFilter] = []
    # the start, as the book's: output error (zero gain) from the given values; the measurement
    # noise from the records' sample-to-sample differences (half their mean square: the noise
    # where the motion is smooth at the sampling rate), or output error's residual if smaller
    sig_std = {s: math.nan for s in pn}
    message = ""
    converged = False
    if pn and not fixed_zero:
        res = inner_est.fit_problem(prob, model2)
        if not res.success:
            message = f"the output-error start did not converge: {res.message}"
        z = np.concatenate([np.asarray(res.increment, float), np.asarray(res.nuisance, float)])
        theta = _theta_of(res, prob)
        passes.append({"pass": 0, "process_noise": {s: 0.0 for s in pn}, "cost": float(res.cost),
                       "success": bool(res.success), "iterations": int(res.iterations)})
    R_m = _noise_floor(prob, M)
    if res is not None and np.all(np.asarray(res.noise_std).shape[-1:] == (ny,)):
        R_m = np.minimum(R_m, np.asarray(res.noise_std, float).reshape(-1, ny).mean(axis=0) ** 2)
    time_varying = est.filter_gain == "time-varying" and bool(pn) and not fixed_zero
    for it in range(len(passes), max(int(est.filter_passes), 1) + len(passes)):
        if message:
            break
        x0 = _x0_of(res, prob, M) if res is not None else None
        lin = [prob.linearize(theta, m, None if x0 is None else x0[m]) for m in range(M)]
        along = _along(prob, lin, theta, x0, sig, R_m) if time_varying else None
        if pn and not fixed_zero:
            sig, sig_std, R_m = _noise_step(prob, lin, theta, x0, sig, R_m, along)
        filters = _filters(prob, lin, sig, R_m, along)
        prob.gains = [f.gain for f in filters]
        old = None if res is None else (np.asarray(res.increment, float).copy(), np.asarray(res.std, float).copy())
        res = inner_est.fit_problem(prob, model2, start=z)
        z = np.concatenate([np.asarray(res.increment, float), np.asarray(res.nuisance, float)])
        theta = _theta_of(res, prob)
        passes.append({"pass": it, "process_noise": dict(sig), "cost": float(res.cost), "success": bool(res.success),
                       "iterations": int(res.iterations)})
        log.info("filter error pass %d: process noise %s, cost %.6g", it, sig, res.cost)
        if not res.success:
            message = f"the parameter step of pass {it} did not converge: {res.message}"
            break
        if not pn or fixed_zero:
            converged = True
            break
        if old is not None:
            prev = passes[-2]["process_noise"]
            dsig = max(abs(sig[s] - prev[s]) / max(abs(prev[s]), 1e-12) for s in pn)
            std = np.where(res.std > 0, res.std, np.inf)
            dth = float(np.max(np.abs(res.increment - old[0]) / std)) if res.increment.size else 0.0
            if dsig < 0.01 and dth < 0.05:
                converged = True
                break
    assert res is not None
    if not message:
        message = (f"filter error converged in {len(passes)} pass(es)" if converged else
                   f"filter error: the process noise still changed after {len(passes)} passes")
    success = bool(res.success and converged)
    fe = {
        "process_noise": {s: {"value": float(sig[s]), "std": float(sig_std.get(s, math.nan)),
                              "unit": "m/s" if s in GUST_STATES else "per sqrt(s)"} for s in pn},
        "gust_scale_length_m": prob.gust_scale_length,
        "gust_model": prob.gust_model,
        "filter_gain": "time-varying" if time_varying else "steady",
        "filter_states": list(prob.states),
        "measurement_noise_std": {o: float(math.sqrt(R_m[j])) for j, o in enumerate(est.outputs)},
        "maneuvers": {mid: _filter_json(f, est.outputs) for mid, f in zip(prob.maneuver_ids, filters, strict=True)}
        if filters else {},
        "passes": passes,
        "converged": bool(converged),
    }
    nuis_names = tuple(_bias_name(n) for n in res.nuisance_names)
    status = res.status
    if res.success and not converged:
        status = "filter_not_converged"
    if not success:
        warnings.warn(f"filter error did not converge [{status}]: {message}", RuntimeWarning, stacklevel=3)
    out = replace(res, nuisance_names=nuis_names, success=success, status=status,
                  message=f"{message}; {res.message}", filter_error=fe, elapsed=time.perf_counter() - t_start,
                  settings=est.settings(),
                  model=(res.model.with_theta(theta, name=f"{model2.name}+fe") if res.model is not None else None))
    if inner.notes:
        out = replace(out, message="; ".join([out.message, *inner.notes]))
    return out


def _filter_json(f: ManeuverFilter, outputs: Sequence[str]) -> dict[str, Any]:
    """One maneuver's filter in the result's JSON: the innovations' σ (their mean over the
    samples for a time-varying gain), diag(K C) and the gain at the start (and diag(K C)'s
    range over the samples)."""
    d: dict[str, Any] = {"innovation_std": {o: float(math.sqrt(max(v, 0.0)))
                                            for o, v in zip(outputs, _mean_diag(f.innovation_cov), strict=True)},
                         "KC": {s: float(v) for s, v in zip(f.states, f.KC, strict=True)},
                         "gain": f.K.tolist(), "riccati": f.method}
    if f.KC_seq is not None:
        d["KC_range"] = {s: [float(lo), float(hi)] for s, lo, hi in
                         zip(f.states, f.KC_seq.min(axis=0), f.KC_seq.max(axis=0), strict=True)}
    return d


def filter_problem_at(est: Any, result: Any, inner: Any) -> tuple[FilterErrorSimProblem, Any]:
    """The filter problem of a filter-error *result* on the simulation problem *inner* (the same
    maneuvers, or the same with other data) with the result's gains, and the estimator of its
    parameter step: what output error's data sensitivities and simulated outputs run on.  A
    steady gain is the result's own; a time-varying one is computed again from the result's
    noise model and parameters along the filter on *inner*'s data."""
    fe = result.filter_error
    pn = tuple(fe["process_noise"])
    prob = FilterErrorSimProblem(inner, est.outputs, pn, output_biases=est.output_biases,
                                 gust_scale_length=float(fe["gust_scale_length_m"]),
                                 gust_model=str(fe.get("gust_model", "first-order")))
    if fe.get("filter_gain", "steady") == "time-varying":
        for mid in prob.maneuver_ids:
            if mid not in fe["maneuvers"]:
                raise EstimationError(f"maneuver {mid!r} was not fitted by this filter-error result "
                                      f"(fitted: {sorted(fe['maneuvers'])})")
        M = len(prob.maneuver_ids)
        theta = _theta_of(result, prob)
        x0 = _x0_of(result, prob, M)
        sig = {s: float(v["value"]) for s, v in fe["process_noise"].items()}
        R_m = np.array([float(fe["measurement_noise_std"][o]) ** 2 for o in est.outputs])
        lin = [prob.linearize(theta, m, x0[m]) for m in range(M)]
        prob.gains = [f.gain for f in _filters(prob, lin, sig, R_m, _along(prob, lin, theta, x0, sig, R_m))]
        return prob, replace_estimator(est, prob)
    gains = []
    for mid in prob.maneuver_ids:
        if mid not in fe["maneuvers"]:
            raise EstimationError(f"maneuver {mid!r} was not fitted by this filter-error result "
                                  f"(fitted: {sorted(fe['maneuvers'])})")
        K = np.asarray(fe["maneuvers"][mid]["gain"], float)
        if K.shape != (len(prob.states), len(est.outputs)):
            raise EstimationError(f"the result's gain of {mid!r} has shape {K.shape}; the filter has "
                                  f"{len(prob.states)} states and {len(est.outputs)} outputs")
        gains.append(K)
    prob.gains = gains  # type: ignore[assignment]
    return prob, replace_estimator(est, prob)


def replace_estimator(est: Any, prob: FilterErrorSimProblem) -> Any:
    """The output-error estimator of the parameter step: *est*'s settings, its output biases
    moved into the filter problem (as ``bias_<output>`` initial states)."""
    from ..output_error.estimator import OutputErrorEstimator

    kw = dict(est.settings())
    for k in ("method", "process_noise", "process_noise_start", "gust_scale_length", "gust_model", "filter_passes",
              "filter_gain"):
        kw.pop(k, None)
    kw["initial_states"] = list(est.initial_states) + [f"bias_{o}" for o in prob.bias_outputs]
    kw["output_biases"] = ()
    kw["estimate"] = est.estimate
    kw["colored_residuals"] = est.colored_residuals
    kw["callback"] = est.callback
    return OutputErrorEstimator(**kw)


def _bias_name(n: str) -> str:
    """``x0.bias_alpha@m`` (the filter problem's bias state) -> ``bias.alpha@m`` (output error's name)."""
    return "bias." + n[len("x0.bias_"):] if n.startswith("x0.bias_") else n


def _x0_of(res: Any, prob: FilterErrorSimProblem, M: int) -> np.ndarray:
    """Per maneuver the full initial-state offsets (inner states and biases) of a result (of
    the parameter step, or the final one with its output biases named ``bias.<output>@m``)."""
    names = prob.initial_state_names
    out = np.zeros((M, len(names)))
    for n, v in zip(res.nuisance_names, res.nuisance, strict=True):
        if n.startswith("x0."):
            s, mid = n[3:].rsplit("@", 1)
        elif n.startswith("bias."):
            s, mid = n[5:].rsplit("@", 1)
            s = f"bias_{s}"
        else:
            continue
        if mid in prob.maneuver_ids and s in names:
            out[prob.maneuver_ids.index(mid), names.index(s)] = float(v)
    return out


def _theta_of(res: Any, prob: FilterErrorSimProblem) -> np.ndarray:
    """The full parameter vector of a result (its corrected model's), else the start."""
    if res.model is not None:
        return np.asarray(res.model.theta, float)
    return prob.theta0


def _noise_floor(prob: FilterErrorSimProblem, M: int) -> np.ndarray:
    """Per output half the mean square of the records' sample-to-sample differences (white
    noise of variance r makes it r; the motion adds little at the sampling rate)."""
    ss = np.zeros(len(prob.output_names))
    n = np.zeros(len(prob.output_names))
    for m in range(M):
        d = np.diff(np.asarray(prob.measured(m), float), axis=0)
        if prob._wrap.any():
            d[:, prob._wrap] = (d[:, prob._wrap] + math.pi) % (2 * math.pi) - math.pi
        v = np.isfinite(d)
        ss += np.sum(np.where(v, d * d, 0.0), axis=0)
        n += v.sum(axis=0)
    return np.maximum(0.5 * ss / np.maximum(n, 1), 1e-16)


def _innovation_var(innov: np.ndarray, prob: FilterErrorSimProblem, M: int) -> np.ndarray:
    """Mean square of the innovations per output over all maneuvers (samples with data)."""
    ss = np.zeros(innov.shape[2])
    n = np.zeros(innov.shape[2])
    for m in range(M):
        z = np.asarray(prob.measured(m), float)
        v = np.isfinite(z)
        e = innov[m, :z.shape[0]]
        ss += np.sum(np.where(v, e * e, 0.0), axis=0)
        n += v.sum(axis=0)
    return np.maximum(ss / np.maximum(n, 1), 1e-16)


Along = Sequence[tuple[np.ndarray, np.ndarray]] | None


def _filters(prob: FilterErrorSimProblem, lin: Sequence[tuple[np.ndarray, np.ndarray]], sig: Mapping[str, float],
             R_m: np.ndarray, along: Along = None) -> list[ManeuverFilter]:
    """Per maneuver the steady filter of its start linearization *lin*; with *along* (Φ_k, C_k
    at every sample) also the time-varying gain, its covariance started at the steady one."""
    from ._gain_sequence import gain_sequence

    out = []
    for m, (Phi, C) in enumerate(lin):
        Q = prob.process_noise_q(m, sig)
        P, K, how = steady_gain(Phi, C, Q, R_m)
        f = ManeuverFilter(prob.states, Phi, C, Q, R_m.copy(), P, K, how)
        if along is not None:
            Phis, Cs = along[m]
            n = Phis.shape[0] + 1
            Ks = np.empty((n, K.shape[0], K.shape[1]))
            Ss = np.empty((n, C.shape[0], C.shape[0]))
            gain_sequence(np.ascontiguousarray(Phis), np.ascontiguousarray(Cs), Q, np.asarray(R_m, float), P, Ks, Ss)
            KC = np.einsum("kij,kji->ki", Ks, np.concatenate([Cs, Cs[-1:]]))
            f = replace(f, K_seq=Ks, S_seq=Ss, KC_seq=KC, method=f"{how}+time-varying")
        out.append(f)
    return out


def _along(prob: FilterErrorSimProblem, lin: Sequence[tuple[np.ndarray, np.ndarray]], theta: np.ndarray,
           x0: np.ndarray | None, sig: Mapping[str, float], R_m: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(Φ_k, C_k) of every maneuver at every sample, linearized at the predicted states of the
    steady filter of these noise parameters (one filter run, then one batched step per
    maneuver)."""
    M = len(prob.maneuver_ids)
    fl = _filters(prob, lin, sig, R_m)
    batch, _, traj = prob.run_with_states(np.repeat(theta[None, :], M, axis=0), np.arange(M), x0,
                                          gains=[f.K for f in fl])
    for m in range(M):
        if batch.diverged[m]:
            raise EstimationError(f"maneuver {prob.maneuver_ids[m]!r}: the filter run to linearize along diverged "
                                  f"({batch.reasons[m]})")
    return [prob.linearize_along(theta, m, traj, m, None if x0 is None else x0[m]) for m in range(M)]


def _noise_step(prob: FilterErrorSimProblem, lin: Sequence[tuple[np.ndarray, np.ndarray]], theta: np.ndarray,
                x0: np.ndarray | None, sig: Mapping[str, float], R_m: np.ndarray,
                along: Along = None) -> tuple[dict[str, float], dict[str, float], np.ndarray]:
    """The process-noise intensities and the measurement-noise variances at fixed parameters
    (module docstring): Fisher scoring in their logarithms on the negative log-likelihood of
    the innovations.  The gradient and the information matrix
    ``Σ_k ∂εᵀ/∂pᵢ R⁻¹ ∂ε/∂pⱼ + ½ N tr(R⁻¹ ∂R/∂pᵢ R⁻¹ ∂R/∂pⱼ)`` are written with the
    sensitivities of the innovations, by forward differences (the nominal and every perturbed
    filter in one batched run), and those of their covariance R = C P Cᵀ + R_m, by central
    differences (no simulation); a step that raises the cost is halved.  With a
    time-varying gain (*along*) R is the innovation covariance of every sample."""
    pn = prob.process_noise
    M = len(prob.maneuver_ids)
    nf = len(pn)
    hstep = 0.02
    # start the measurement noise where the innovations put it for these intensities,
    # R_m = R̂ − C P Cᵀ (one filter run): the scoring then has the ridge between process and
    # measurement noise to walk, not the way there
    fl = _filters(prob, lin, sig, R_m, along)
    _, innov = prob.run(np.repeat(theta[None, :], M, axis=0), np.arange(M), x0, gains=[f.gain for f in fl])
    Rhat = _innovation_var(innov, prob, M)
    CPC = np.mean([_mean_diag(f.innovation_cov) - f.R_m for f in fl], axis=0)
    R_m = np.maximum(Rhat - CPC, 0.05 * Rhat)
    lo = np.concatenate([np.full(nf, math.log(1e-6)), np.log(np.maximum(R_m, 1e-30)) - 12.0])
    hi = np.concatenate([np.full(nf, math.log(50.0)), np.log(np.maximum(R_m, 1e-30)) + 6.0])
    x = np.concatenate([np.log(np.clip([sig[s] for s in pn], 1e-6, 50.0)), np.log(np.maximum(R_m, 1e-30))])
    x = np.clip(x, lo, hi)
    n = x.size
    clip = np.concatenate([np.full(nf, 1.0), np.full(n - nf, 3.0)])  # log steps: factor e, e³
    info = np.eye(n)
    J_best = math.inf
    step = np.zeros(n)
    for it in range(20):
        # the nominal and each parameter perturbed forward are filtered (one batched run); the
        # innovation covariances, which need no simulation, are differenced centrally
        pts = [x] + [x + hstep * e for e in np.eye(n)]
        J, eps, Rs, N = _likelihoods(prob, lin, theta, x0, np.array(pts), nf, M, along)
        if not math.isfinite(J[0]) or J[0] > J_best + 1e-9 * abs(J_best):
            if float(np.max(np.abs(step))) < 1e-4:
                break
            step = 0.5 * step  # the last step raised the cost: back off along it
            x = np.clip(x - step, lo, hi)
            continue
        J_best = float(J[0])
        R_minus = [_innovation_covs(prob, lin, x - hstep * e, nf, along) for e in np.eye(n)]
        g = np.zeros(n)
        info = np.zeros((n, n))
        for m in range(M):
            E = eps[0][m]
            de = [(eps[1 + i][m] - E) / hstep for i in range(n)]
            if Rs[0][m].ndim == 2:
                Rinv = np.linalg.inv(Rs[0][m])
                dS = [(Rs[1 + i][m] - R_minus[i][m]) / (2 * hstep) for i in range(n)]
                W = E @ Rinv
                for i in range(n):
                    g[i] += (float(np.einsum("ka,ka->", W, de[i])) - 0.5 * float(np.einsum("ka,ab,kb->", W, dS[i], W))
                             + 0.5 * N[m] * float(np.trace(Rinv @ dS[i])))
                dR = [Rinv @ d for d in dS]
                for i in range(n):
                    for j in range(i, n):
                        v = (float(np.einsum("ka,ab,kb->", de[i], Rinv, de[j]))
                             + 0.5 * N[m] * float(np.trace(dR[i] @ dR[j])))
                        info[i, j] = info[j, i] = info[i, j] + v
            else:  # one covariance per sample (time-varying gain), over the samples with data
                valid = _with_data(prob, m)
                Rinv = np.linalg.inv(Rs[0][m][:valid.size])
                dS = [((Rs[1 + i][m] - R_minus[i][m])[:valid.size])[valid] / (2 * hstep) for i in range(n)]
                W = np.einsum("kab,kb->ka", Rinv, E)
                Wv = W[valid]
                for i in range(n):
                    g[i] += (float(np.einsum("ka,ka->", W, de[i])) - 0.5 * float(np.einsum("ka,kab,kb->", Wv, dS[i], Wv))
                             + 0.5 * float(np.einsum("kab,kba->", Rinv[valid], dS[i])))
                dR = [Rinv[valid] @ d for d in dS]
                for i in range(n):
                    for j in range(i, n):
                        v = (float(np.einsum("ka,kab,kb->", de[i], Rinv, de[j]))
                             + 0.5 * float(np.einsum("kab,kba->", dR[i], dR[j])))
                        info[i, j] = info[j, i] = info[i, j] + v
        try:
            step = -np.linalg.solve(info + 1e-9 * np.diag(np.diag(info) + 1e-12), g)
        except LinAlgError:
            step = -g / np.maximum(np.diag(info), 1e-12)
        # the scoring step taken in the variances (σ², R_m), not their logarithms: for one
        # variance alone that is the step straight to the innovations' mean square, where a
        # log step falls short by far when the start is far above it
        step = np.where(np.isfinite(step), step, 0.0)
        step[:nf] = 0.5 * np.log(np.maximum(1.0 + 2.0 * step[:nf], 0.05))
        step[nf:] = np.log(np.maximum(1.0 + step[nf:], 0.05))
        step = np.clip(step, -clip, clip)
        x_new = np.clip(x + step, lo, hi)
        step = x_new - x
        x = x_new
        log.debug("noise step %d: J %.6g, log-parameter step %s", it, J_best, np.round(step, 4))
        if float(np.max(np.abs(step))) < 5e-3:
            break
    sig_new = {s: float(math.exp(v)) for s, v in zip(pn, x[:nf], strict=True)}
    try:
        cov = np.linalg.inv(info)
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except LinAlgError:
        sd = np.full(n, math.nan)
    sig_std = {s: float(math.exp(v) * e) for s, v, e in zip(pn, x[:nf], sd[:nf], strict=True)}
    return sig_new, sig_std, np.exp(x[nf:])


def _innovation_covs(prob: FilterErrorSimProblem, lin: Sequence[tuple[np.ndarray, np.ndarray]], p: np.ndarray, nf: int,
                     along: Along) -> list[np.ndarray]:
    """Per maneuver the innovation covariance of the filter of log noise parameters *p*."""
    fl = _filters(prob, lin, dict(zip(prob.process_noise, np.exp(p[:nf]), strict=True)), np.exp(p[nf:]), along)
    return [f.innovation_cov for f in fl]


def _likelihoods(prob: FilterErrorSimProblem, lin: Sequence[tuple[np.ndarray, np.ndarray]], theta: np.ndarray,
                 x0: np.ndarray | None, points: np.ndarray, nf: int, M: int,
                 along: Along = None) -> tuple[np.ndarray, list[list[np.ndarray]], list[list[np.ndarray]], list[int]]:
    """At each row of log noise parameters (intensities, then measurement-noise variances): the
    negative log-likelihood of the innovations, the innovations and their covariance per
    maneuver; one batched filter run.  Also the samples per maneuver."""
    pn = prob.process_noise
    gains, which, Rs = [], [], []
    for p in points:
        fl = _filters(prob, lin, dict(zip(pn, np.exp(p[:nf]), strict=True)), np.exp(p[nf:]), along)
        Rs.append([f.innovation_cov for f in fl])
        for m in range(M):
            gains.append(fl[m].gain)
            which.append(m)
    th = np.repeat(theta[None, :], len(which), axis=0)
    xx = None if x0 is None else x0[np.array(which)]
    batch, innov = prob.run(th, np.array(which, dtype=np.int64), xx, gains=gains)
    J = np.zeros(points.shape[0])
    eps: list[list[np.ndarray]] = [[] for _ in range(points.shape[0])]
    N = []
    for m in range(M):
        z = np.asarray(prob.measured(m), float)
        N.append(int(np.isfinite(z).any(axis=1).sum()))
    for b, m in enumerate(which):
        i = b // M
        n_m = np.asarray(prob.measured(m)).shape[0]
        e = innov[b, :n_m]
        eps[i].append(e)
        if batch.diverged[b]:
            J[i] = np.inf
            continue
        R = Rs[i][m]
        if R.ndim == 2:
            J[i] += (0.5 * float(np.einsum("ni,ij,nj->", e, np.linalg.inv(R), e))
                     + 0.5 * N[m] * float(np.linalg.slogdet(R)[1]))
        else:
            valid = _with_data(prob, m)
            J[i] += (0.5 * float(np.einsum("ni,nij,nj->", e, np.linalg.inv(R[:n_m]), e))
                     + 0.5 * float(np.sum(np.linalg.slogdet(R[:n_m][valid])[1])))
    return J, eps, Rs, N


def _with_data(prob: FilterErrorSimProblem, m: int) -> np.ndarray:
    """The samples of maneuver *m* with a measurement (bool, n)."""
    return np.isfinite(np.asarray(prob.measured(m), float)).any(axis=1)


def _mean_diag(R: np.ndarray) -> np.ndarray:
    """The diagonal of a covariance, or its mean over samples of a covariance per sample."""
    return np.diagonal(R, axis1=-2, axis2=-1).reshape(-1, R.shape[-1]).mean(axis=0)
