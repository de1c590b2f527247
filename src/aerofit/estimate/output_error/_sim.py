"""The output-error :class:`~aerofit.estimate.output_error.problem.SimulationProblem` on aerofit's 6-DOF.

Each maneuver is simulated the way the paper's LSIDNT runs did: the simulation is trimmed to the
maneuver's recorded initial condition and driven by the recorded surface deflections (applied
about the trim, ``controls="about_trim"``, or as recorded, ``controls="recorded"``); thrust comes
from recorded channels (``Fx_T`` ..., or per-engine ``thrust_<name>``) or the engine model.

Trim depends on the aero parameters.  A trajectory is re-trimmed only when its parameters differ
from an already trimmed set *in the parameters that enter the trim equations*: for the
longitudinal trim (wings level, β = p = q = r = 0) those are the terms of CL, CD (or CX, CZ) and
Cm -- a lateral-directional fit never re-trims.  Trims are cached.

State override (:mod:`aerofit.estimate.output_error._kernel`): ``measured_states`` are taken from the
recorded channels throughout, ``hold_states`` held at their initial values -- e.g. a
longitudinal-only fit with ``measured_states=("beta", "p", "r", "phi")``, a lateral-directional
fit with ``measured_states=("V", "alpha", "q", "theta")``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ...aero.model import AeroModel
from ...aircraft import Aircraft
from ...errors import ChannelError, EstimationError, SimulationError, TrimError, missing_channel, suggest
from .problem import SimBatch

log = logging.getLogger(__name__)

INITIAL_STATE_NAMES = ("V", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "h")
_X0_SCALE = {"V": 1.0, "alpha": 0.01, "beta": 0.01, "phi": 0.01, "theta": 0.01, "psi": 0.01,
             "p": 0.01, "q": 0.01, "r": 0.01, "h": 1.0}
_LONGITUDINAL = {"CL", "CD", "CX", "CZ", "Cm"}

TrimKind = Literal["longitudinal", "general", "none"]


@dataclass
class BatchSetup:
    """The trajectories of one :meth:`AerofitSimProblem.simulate` call, trimmed and started.

    ``run`` indexes the trajectories that are simulated (the others' trim failed: ``diverged``,
    ``reasons``, ``fail_time`` already say so); for each of them ``idx`` picks its input set of
    ``sets`` (``set_man``: the maneuver of each set), ``x0s`` and ``thetas`` its initial
    simulator state and parameter vector.
    """

    k: int
    which: np.ndarray
    diverged: np.ndarray
    reasons: list[str]
    fail_time: np.ndarray
    run: np.ndarray
    sets: list[Any]
    set_man: list[int]
    idx: np.ndarray
    x0s: np.ndarray
    thetas: np.ndarray
    t0: list[float]

    def record(self, out: np.ndarray, div: np.ndarray, reasons: Sequence[str], at: np.ndarray,
               outputs: np.ndarray) -> None:
        """Write the run trajectories' outputs (and divergences) into the batch arrays."""
        for j, b in enumerate(self.run):
            outputs[b, :out.shape[1]] = out[j]
            self.diverged[b] = bool(div[j])
            self.reasons[b] = reasons[j]
            self.fail_time[b] = float(at[j]) - self.t0[int(self.which[b])] if div[j] else math.nan


@dataclass
class KernelArrays:
    """:func:`aerofit.sim._integrate.run_batch_serial`'s arguments for a :class:`BatchSetup`
    (without the output buffers), one row per run trajectory; ``which`` indexes ``U``/``OV``."""

    X0: np.ndarray
    U: np.ndarray
    OV: np.ndarray
    mask: np.ndarray
    nsamp: np.ndarray
    dt: np.ndarray
    which: np.ndarray
    substeps: int
    thetas: np.ndarray
    active: np.ndarray
    ca: Any
    ac: np.ndarray
    thrust: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    n_max: int


def _as_maneuver(item: Any, i: int) -> tuple[str, Any, dict[str, Any]]:
    """(id, history, meta dict) from a Maneuver, a TimeHistory, or a (history, meta) pair."""
    if isinstance(item, tuple) and len(item) == 2:
        hist, meta = item
        meta_d = meta.to_dict() if hasattr(meta, "to_dict") else dict(meta or {})
        mid = str(meta_d.get("maneuver_id") or getattr(hist, "name", "") or f"maneuver{i}")
        return mid, hist, meta_d
    if hasattr(item, "meta") and hasattr(item, "data"):
        meta_d = item.meta.to_dict() if hasattr(item.meta, "to_dict") else dict(item.meta)
        return str(getattr(item, "id", meta_d.get("maneuver_id", f"maneuver{i}"))), item.data, meta_d
    if hasattr(item, "t") and hasattr(item, "__getitem__"):
        return str(getattr(item, "name", "") or f"maneuver{i}"), item, {}
    raise EstimationError(f"maneuvers[{i}] is {type(item).__name__}; expected a Maneuver, a TimeHistory or "
                          "a (TimeHistory, meta) pair")


class AerofitSimProblem:
    """Output-error simulation problem on :mod:`aerofit.sim` (see module docstring).

    Parameters
    ----------
    model : AeroModel
        The aero model (with any increment terms already added); its ``theta`` is the start.
    maneuvers : sequence of Maneuver, TimeHistory or (TimeHistory, meta)
        Recorded maneuvers on uniform time grids, standard channel names.
    aircraft : Aircraft or path to its TOML file
    outputs : sequence of str
        Simulated outputs compared with the channels of the same names.
    trim : {"longitudinal", "general", "none"}
        Trim to the recorded initial condition (wings-level, or 6-DOF with the recorded sideslip
        and turn rate), or start from the measured states at t0 without trimming.
    controls : {"about_trim", "recorded"}
        Recorded deflections applied as increments about the trim (the paper), or as recorded.
    thrust : {"recorded", "engine", "none"}
        Thrust from recorded channels, from the engine model (N1 channels), or none.
    measured_states, hold_states : sequence of str
        State override (names in :data:`~aerofit.estimate.output_error._kernel.OVERRIDE_NAMES`).
    substeps : int
        RK4 steps per data interval.
    pitch : {"de", "dH"}
        Pitch control the trim solves for.
    n_avg : int
        Samples averaged for the recorded initial condition.
    input_options : mapping, optional
        More keywords for :func:`aerofit.sim.build_inputs` (``fuel_mass``, ``wind_ned``,
        ``delta_T``, ``interconnect``...).
    calibrated_wind : bool
        Fly each maneuver in its ``wind_n wind_e wind_d`` channels [m/s, NED] when it has them
        (what :func:`aerofit.preprocess.apply_calibration` writes: the block wind plus the
        maneuver's estimated slow gusts), instead of *input_options*' ``wind_ned``.
    recorded_gusts : bool
        Drive the simulation with the maneuver's ``gust_u gust_v gust_w`` channels [m/s, body
        axes] (known only for simulated data, e.g. a campaign's truth; for checking the method
        without turbulence as an error source).
    density : float, optional
        A constant air density [kg/m^3] instead of the ISA density of the integrated altitude
        (the textbook set-up of a short record).  The maneuver is flown at the ISA density
        altitude of *density* (with the maneuver's ``delta_T``), held there: the speed of sound,
        so Mach, is that altitude's, and the simulated ``h`` is that altitude.  No altitude
        channel is needed.
    measured_variables : sequence of str
        Aero model variables read from the record instead of the simulated state (at most
        four): a measured regressor inside the model, e.g. ``("qhat",)`` (q̂ of the recorded q
        and V) or ``("beta",)`` (the lateral two-state form, β a measured input).  Every state
        is still integrated; unlike ``measured_states`` only the aero model sees the record.
    initial_values : mapping, optional
        Given initial states (``trim="none"``): ``{"V": 120.0, "alpha": 0.05, ...}`` for every
        maneuver, or ``{maneuver id: {...}}`` per maneuver, SI units, names of
        :data:`INITIAL_STATE_NAMES`; the states not given come from the first recorded samples
        as before.  Initial-state offsets estimated by the estimator are added to them.
    """

    initial_state_names: tuple[str, ...] = INITIAL_STATE_NAMES

    def __init__(
        self,
        model: AeroModel,
        maneuvers: Sequence[Any],
        aircraft: Aircraft | str | Path,
        outputs: Sequence[str],
        *,
        trim: TrimKind = "longitudinal",
        controls: Literal["about_trim", "recorded"] = "about_trim",
        thrust: Literal["recorded", "engine", "none"] = "recorded",
        measured_states: Sequence[str] = (),
        hold_states: Sequence[str] = (),
        substeps: int = 1,
        pitch: Literal["de", "dH"] = "de",
        n_avg: int = 1,
        input_options: Mapping[str, Any] | None = None,
        recorded_gusts: bool = False,
        calibrated_wind: bool = False,
        density: float | None = None,
        initial_values: Mapping[str, Any] | None = None,
        measured_variables: Sequence[str] = (),
    ) -> None:
        from ...sim import OUTPUT_NAMES, SimModel, build_inputs
        from ._kernel import OVERRIDE_NAMES

        if not isinstance(aircraft, Aircraft):
            aircraft = Aircraft.from_toml(aircraft)
        if trim not in ("longitudinal", "general", "none"):
            raise EstimationError(f"trim must be 'longitudinal', 'general' or 'none', got {trim!r}")
        if controls not in ("about_trim", "recorded"):
            raise EstimationError(f"controls must be 'about_trim' or 'recorded', got {controls!r}")
        if controls == "about_trim" and trim == "none":
            controls = "recorded"
        for o in outputs:
            if o not in OUTPUT_NAMES:
                raise EstimationError(f"output {o!r} is not a simulated channel{suggest(o, OUTPUT_NAMES)}")
        for s in (*measured_states, *hold_states):
            if s not in OVERRIDE_NAMES:
                raise EstimationError(f"state {s!r} cannot be overridden{suggest(s, OVERRIDE_NAMES)}; "
                                      f"choose from {OVERRIDE_NAMES}")
        both = set(measured_states) & set(hold_states)
        if both:
            raise EstimationError(f"states {sorted(both)} are both measured and held")
        self.notes: list[str] = []
        self._densities, note = _flight_densities(density, [_as_maneuver(item, i)[2] for i, item in enumerate(maneuvers)])
        if note:
            self.notes.append(note)
        if self._densities and self._densities[0] is not None:  # all maneuvers or none
            if "h" in measured_states:
                raise EstimationError("density: a constant density holds the altitude; 'h' cannot also be measured")
            hold_states = tuple(dict.fromkeys((*hold_states, "h")))
        if initial_values and trim != "none":
            raise EstimationError(f"initial_values are the start of an untrimmed run: use trim='none' (got trim={trim!r})")
        self.model = model
        self.aircraft = aircraft
        self.output_names = tuple(outputs)
        self.parameter_names = tuple(model.parameter_names)
        self.trim_kind: TrimKind = trim
        self.controls = controls
        self.substeps = int(substeps)
        self.pitch = pitch
        self.measured_states = tuple(measured_states)
        self.hold_states = tuple(hold_states)
        self.override = bool(self.measured_states or self.hold_states)
        self._ov_mask = np.array([n in self.measured_states or n in self.hold_states for n in OVERRIDE_NAMES])
        uses_rates = bool({"adothat", "bdothat"} & model.required_variables())
        self.measured_variables = tuple(measured_variables)
        try:
            self.sim_model = SimModel(aircraft, aero=model, engine_model=(thrust == "engine"),
                                      alpha_dot_pass=uses_rates, measured_variables=self.measured_variables)
        except SimulationError as exc:
            raise EstimationError(str(exc)) from None
        self._theta0 = np.asarray(model.theta, float).copy()
        if trim == "longitudinal":
            rel = np.zeros(len(self._theta0), dtype=bool)
            for t in model.terms:
                if t.coefficient in _LONGITUDINAL:
                    rel[model.term_slice(t.name)] = True
        else:
            rel = np.full(len(self._theta0), trim == "general")
        self._trim_relevant = rel
        ids, hists, metas, inputs, measured, ovs = [], [], [], [], [], []
        opts = dict(input_options or {})
        for i, item in enumerate(maneuvers):
            mid, hist, meta = _as_maneuver(item, i)
            ids.append(mid)
            hists.append(hist)
            metas.append(meta)
            opts_m = dict(opts)
            if calibrated_wind and all(c in hist for c in ("wind_n", "wind_e", "wind_d")):
                opts_m["wind_ned"] = np.column_stack([np.asarray(hist[c], float) for c in ("wind_n", "wind_e", "wind_d")])
            if "delta_T" not in opts_m:  # the day's ISA temperature deviation, if the maneuver records it
                dT = meta.get("isa_delta_T", (meta.get("extra") or {}).get("isa_delta_T"))
                if dT is not None and math.isfinite(float(dT)):
                    opts_m["delta_T"] = float(dT)
            rho_m = self._densities[i]
            if rho_m is not None:
                hist = _at_density_altitude(hist, float(rho_m), float(opts_m.get("delta_T", 0.0)), mid)
                hists[-1] = hist
            try:
                inp = build_inputs(aircraft, hist, meta=meta, thrust=thrust, n_avg=n_avg, name=mid, **opts_m)
            except SimulationError as exc:
                raise EstimationError(f"maneuver {mid!r}: cannot build simulation inputs: {exc}") from None
            if self.measured_variables:
                from ...sim.inputs import measured_variable_columns

                try:
                    inp = measured_variable_columns(inp, hist, self.measured_variables, aircraft, meta)
                except (SimulationError, ChannelError) as exc:
                    raise EstimationError(f"maneuver {mid!r}: measured_variables: {exc}") from None
            if recorded_gusts:
                from ...sim._layout import I_GUST

                U = np.array(inp.U, float)
                for j, c in enumerate(("gust_u", "gust_v", "gust_w")):
                    if c not in hist:
                        raise missing_channel(c, list(hist), where=f"maneuver {mid!r}", needed_by="recorded_gusts")
                    U[:, I_GUST + j] = np.asarray(hist[c], float)[:inp.n]
                inp = replace(inp, U=U)
            inputs.append(inp)
            cols = []
            for o in self.output_names:
                if o not in hist:
                    raise missing_channel(o, list(hist), where=f"maneuver {mid!r}", needed_by="output-error fit")
                cols.append(np.asarray(hist[o], float))
            measured.append(np.stack(cols, axis=1))
            ov = np.zeros((inp.n, len(OVERRIDE_NAMES)))
            for j, s in enumerate(OVERRIDE_NAMES):
                if s in self.measured_states:
                    if s not in hist:
                        raise missing_channel(s, list(hist), where=f"maneuver {mid!r}", needed_by="measured_states")
                    v = np.asarray(hist[s], float)
                    ov[:, j] = np.unwrap(v) if s == "psi" else v
            ovs.append(ov)
        if not ids:
            raise EstimationError("no maneuvers given")
        if len(set(ids)) != len(ids):
            raise EstimationError(f"maneuver ids must be unique, got {ids}")
        self.maneuver_ids = tuple(ids)
        self._hists = hists
        self._metas = metas
        self._inputs = inputs
        self._measured = measured
        self._ov = ovs
        self._trims: dict[tuple[int, bytes], Any] = {}
        self._input_sets: dict[tuple[int, bytes], Any] = {}
        self._t0 = [float(inp.t[0]) for inp in inputs]
        if trim == "none":
            given = _given_initial_values(initial_values, ids)
            self._meas_ic = [self._measured_initial(h, n_avg, mid, given[mid])
                             for h, mid in zip(hists, ids, strict=True)]
        self.n_trims = 0

    # ---- the SimulationProblem interface ------------------------------------------------------
    @property
    def theta0(self) -> np.ndarray:
        return self._theta0.copy()

    def time(self, m: int) -> np.ndarray:
        return np.asarray(self._inputs[m].t, float)

    def measured(self, m: int) -> np.ndarray:
        return self._measured[m]

    def mach(self, m: int) -> float:
        meta = self._metas[m]
        mn = meta.get("mach_nominal", math.nan)
        if mn is not None and math.isfinite(float(mn)):
            return float(mn)
        hist = self._hists[m]
        if "mach" in hist:
            return float(np.nanmean(np.asarray(hist["mach"], float)))
        from ...atmosphere import isa

        init = self._inputs[m].initial
        if init is None:
            return math.nan
        return float(init.V / isa(init.h).speed_of_sound)

    def initial_state_scale(self) -> np.ndarray:
        return np.array([_X0_SCALE[n] for n in INITIAL_STATE_NAMES])

    def simulate(self, thetas: np.ndarray, which: np.ndarray, x0_offsets: np.ndarray | None = None) -> SimBatch:
        setup = self.batch_setup(thetas, which, x0_offsets)
        outputs = np.full((setup.k, max(inp.n for inp in self._inputs), len(self.output_names)), np.nan)
        if setup.run.size:
            if self.override:
                out, div, rea, at = self._run_override(setup)
            else:
                from ...sim import OUTPUT_NAMES, simulate

                res = simulate(self.sim_model, setup.sets, setup.x0s, theta=setup.thetas, input_index=setup.idx,
                               substeps=self.substeps, mode="absolute")
                oi = [OUTPUT_NAMES.index(o) for o in self.output_names]
                out = res.outputs[:, :, oi]
                div, rea, at = np.asarray(res.diverged), res.reasons, np.asarray(res.diverged_at)
            setup.record(out, div, rea, at, outputs)
        return SimBatch(outputs, setup.diverged, tuple(setup.reasons), setup.fail_time)

    def batch_setup(self, thetas: np.ndarray, which: np.ndarray, x0_offsets: np.ndarray | None = None) -> BatchSetup:
        """Trim (cached) and initial state of each trajectory of a :meth:`simulate` call; the
        trajectories whose trim failed are marked diverged and left out of ``run``."""
        from ...sim import initial_state
        from ...sim._layout import I_GUST, I_WIND

        thetas = np.atleast_2d(np.asarray(thetas, float))
        which = np.asarray(which, dtype=np.int64)
        k = len(which)
        if thetas.shape != (k, len(self._theta0)):
            raise EstimationError(f"thetas has shape {thetas.shape}, expected ({k}, {len(self._theta0)})")
        if x0_offsets is not None and np.any(x0_offsets[:, [INITIAL_STATE_NAMES.index(s) for s in
                                                            (*self.measured_states, *self.hold_states)
                                                            if s in INITIAL_STATE_NAMES]] != 0):
            raise EstimationError("initial-state offsets of overridden states cannot be estimated")
        diverged = np.zeros(k, dtype=bool)
        reasons = [""] * k
        fail_time = np.full(k, np.nan)
        x0s = np.zeros((k, 13))
        set_keys: list[tuple[int, bytes]] = []
        batch_sets: dict[tuple[int, bytes], Any] = {}  # held here: the caches may be cleared mid-batch
        run = []
        for b in range(k):
            m = int(which[b])
            try:
                key, trim_res, base = self._trim_for(m, thetas[b])
            except TrimError as exc:
                diverged[b] = True
                reasons[b] = f"trim failed: {exc}"
                fail_time[b] = 0.0
                continue
            ic = dict(zip(INITIAL_STATE_NAMES, base, strict=True))
            if x0_offsets is not None:
                for j, s in enumerate(INITIAL_STATE_NAMES):
                    ic[s] += float(x0_offsets[b, j])
            inp_b = self._input_set(m, key, trim_res)
            batch_sets[(m, key)] = inp_b
            U0 = inp_b.U[0]
            x0s[b] = initial_state(ic["V"], ic["alpha"], ic["beta"], ic["phi"], ic["theta"], ic["psi"], ic["p"],
                                   ic["q"], ic["r"], h=ic["h"], wind_ned=U0[I_WIND:I_WIND + 3],
                                   gust_body=U0[I_GUST:I_GUST + 3])
            set_keys.append((m, key))
            run.append(b)
        uniq = list(dict.fromkeys(set_keys))
        pos = {kk: i for i, kk in enumerate(uniq)}
        rb = np.array(run, dtype=np.int64)
        return BatchSetup(k, which, diverged, reasons, fail_time, rb, [batch_sets[kk] for kk in uniq],
                          [kk[0] for kk in uniq], np.array([pos[kk] for kk in set_keys], dtype=np.int64),
                          x0s[rb], thetas[rb], self._t0)

    # ---- internals ----------------------------------------------------------------------------
    def _measured_initial(self, hist: Any, n_avg: int, mid: str, given: Mapping[str, float]) -> np.ndarray:
        need = [c for c in ("V", "h", "alpha", "theta") if c not in given and c not in hist]
        if need:
            raise missing_channel(need[0], list(hist), where=f"maneuver {mid!r}",
                                  needed_by="trim='none' initial state (or give it in initial_values)")
        n = max(int(n_avg), 1)
        return np.array([float(given[c]) if c in given else
                         float(np.mean(np.asarray(hist[c], float)[:n])) if c in hist else 0.0
                         for c in INITIAL_STATE_NAMES])

    def _trim_for(self, m: int, theta: np.ndarray) -> tuple[bytes, Any, np.ndarray]:
        """(cache key, TrimResult or None, base initial state in INITIAL_STATE_NAMES order)."""
        if self.trim_kind == "none":
            return b"", None, self._meas_ic[m]
        key = np.ascontiguousarray(theta[self._trim_relevant]).tobytes()
        if (m, key) not in self._trims:
            from ...sim.trim import trim_general, trim_longitudinal

            fn = trim_longitudinal if self.trim_kind == "longitudinal" else trim_general
            tr = fn(self.sim_model, self._inputs[m], theta=theta, pitch=self.pitch)
            self.n_trims += 1
            if len(self._trims) > 64 * len(self._inputs):
                self._trims.clear()
                self._input_sets.clear()
            self._trims[(m, key)] = tr
        tr = self._trims[(m, key)]
        base = np.array([tr.condition.V, tr.alpha, tr.beta, tr.phi, tr.theta, tr.psi, tr.p, tr.q, tr.r, tr.condition.h])
        return key, tr, base

    def _input_set(self, m: int, key: bytes, trim_res: Any) -> Any:
        if (m, key) not in self._input_sets:
            inp = self._inputs[m]
            if self.controls == "about_trim" and trim_res is not None:
                inp = inp.about_trim(trim_res)
            self._input_sets[(m, key)] = replace(inp, name=self.maneuver_ids[m])
        return self._input_sets[(m, key)]

    def kernel_arrays(self, setup: BatchSetup) -> KernelArrays:
        """The batch kernel's arguments for *setup*'s trajectories, one input (and override) set
        per trajectory where held states need their own values; the initial states start on the
        override."""
        from ...sim._layout import N_IN
        from ...sim.simulate import kernel_array
        from ._kernel import N_OV, OVERRIDE_NAMES, apply_override

        sets, set_man, X0, thetas, idx = setup.sets, setup.set_man, setup.x0s, setup.thetas, setup.idx
        sm = self.sim_model
        M = len(sets)
        B = X0.shape[0]
        n_max = max(s.n for s in sets)
        U = np.empty((M, n_max, N_IN))
        OV = np.empty((M, n_max, N_OV))
        for i, s in enumerate(sets):
            U[i, :s.n] = s.U
            U[i, s.n:] = s.U[-1]
            ov = self._ov[set_man[i]].copy()
            OV[i, :s.n] = ov
            OV[i, s.n:] = ov[-1]
        # held states: their values at t0 of each trajectory's initial state
        held = [j for j, n in enumerate(OVERRIDE_NAMES) if n in self.hold_states]
        X0 = np.array(X0)
        if held:
            # one override set per trajectory (held values may differ with the initial state)
            from ...sim._layout import S_QUAT

            OVb = np.repeat(OV[idx], 1, axis=0)
            Ub = U[idx]
            for b in range(B):
                vals = _override_values(X0[b], Ub[b, 0], S_QUAT)
                for j in held:
                    OVb[b, :, j] = vals[j]
            OV, U, idx2 = OVb, Ub, np.arange(B, dtype=np.int64)
            nsamp = np.array([sets[i].n for i in idx], dtype=np.int64)
            dts = np.array([sets[i].dt for i in idx])
            metas = [sets[i].meta for i in idx]
        else:
            idx2 = idx
            nsamp = np.array([s.n for s in sets], dtype=np.int64)
            dts = np.array([s.dt for s in sets])
            metas = [s.meta for s in sets]
        # start on the override: the initial state sees the overridden values at t0
        for b in range(B):
            apply_override(X0[b], U[idx2[b], 0], OV[idx2[b], 0], self._ov_mask)
        act_sets = [np.asarray(sm.active(mt), dtype=np.bool_) for mt in metas]
        act = np.stack([act_sets[idx2[b]] for b in range(B)])
        ac = sm.pack(sm.uses_angle_rates(thetas))
        tn1, tm, ta, tt = sm.thrust_arrays()
        # the simulator's batch kernel, every array as simulate() passes it: one compiled signature
        K = kernel_array
        return KernelArrays(K(X0), K(U), K(OV), K(self._ov_mask, np.bool_), K(nsamp, np.int64), K(dts),
                            K(idx2, np.int64), int(self.substeps), K(thetas), K(act, np.bool_), sm.ca, K(ac),
                            (K(tn1), K(tm), K(ta), K(tt)), n_max)

    def _run_override(self, setup: BatchSetup) -> tuple[np.ndarray, np.ndarray, tuple[str, ...], np.ndarray]:
        from ...sim import OUTPUT_NAMES
        from ...sim._layout import N_OUT, N_STATE, REASONS
        from ...sim.simulate import run_kernel

        a = self.kernel_arrays(setup)
        B = a.X0.shape[0]
        states = np.empty((B, a.n_max, N_STATE))
        outputs = np.empty((B, a.n_max, N_OUT))
        status = np.zeros(B, dtype=np.int64)
        fail_k = np.zeros(B, dtype=np.int64)
        run_kernel((a.X0, a.U, a.OV, a.mask, a.nsamp, a.dt, a.which, a.substeps, a.thetas, a.active, a.ca, a.ac,
                    *a.thrust, states, outputs, status, fail_k))
        at = np.full(B, np.nan)
        for b in range(B):
            n = a.nsamp[a.which[b]]
            outputs[b, n:] = np.nan
            if status[b] != 0:
                at[b] = float(setup.sets[setup.idx[b]].t[fail_k[b]])
        oi = [OUTPUT_NAMES.index(o) for o in self.output_names]
        return outputs[:, :, oi], status != 0, tuple(REASONS[s] for s in status), at


def _flight_densities(density: float | None, metas: Sequence[Mapping[str, Any]]) -> tuple[list[float | None], str]:
    """Per maneuver the constant air density flown [kg/m^3] (None: the ISA of the integrated
    altitude) and the note saying where it came from: *density* for all, else each maneuver's
    ``loading`` rho when every maneuver has one."""
    def checked(x: Any, what: str) -> float:
        if not (isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x)) and float(x) > 0.0):
            raise EstimationError(f"{what} must be a positive number [kg/m^3], got {x!r}")
        return float(x)

    if density is not None:
        return [checked(density, "density")] * len(metas), ""
    rho = [(m.get("loading") or {}).get("rho") for m in metas]
    if all(r is None for r in rho):
        return [None] * len(metas), ""
    if any(r is None for r in rho):
        some = [str(m.get("maneuver_id", i)) for i, (m, r) in enumerate(zip(metas, rho, strict=True)) if r is not None]
        raise EstimationError(f"maneuvers {some} give a constant air density (loading rho) and the others do not: "
                              "fit them apart, or give one density for all")
    vals: list[float | None] = [checked(r, f"maneuver {m.get('maneuver_id', i)!s}: loading rho")
                                for i, (m, r) in enumerate(zip(metas, rho, strict=True))]
    shown = ", ".join(f"{r:.6g}" for r in dict.fromkeys(v for v in vals if v is not None))
    return vals, (f"constant air density from the records' loading rho ({shown} kg/m^3), flown at its ISA density "
                  "altitude, held")


def _at_density_altitude(hist: Any, density: float, delta_T: float, mid: str) -> Any:
    """A copy of *hist* whose altitude channel is the ISA density altitude of *density*."""
    from ...atmosphere import density_altitude

    try:
        h = density_altitude(density, delta_T)
    except ValueError as exc:
        raise EstimationError(f"maneuver {mid!r}: density: {exc}") from None
    return hist.with_channels({"h": np.full(len(np.asarray(hist.t)), h)})


def _given_initial_values(values: Mapping[str, Any] | None, ids: Sequence[str]) -> dict[str, dict[str, float]]:
    """``initial_values`` per maneuver id: one mapping for all maneuvers, or one per id."""
    values = dict(values or {})
    per_id = bool(values) and all(isinstance(v, Mapping) for v in values.values())
    out: dict[str, dict[str, float]] = {}
    for mid in ids:
        v = dict(values.get(mid, {})) if per_id else values
        for k, x in v.items():
            if k not in INITIAL_STATE_NAMES:
                raise EstimationError(f"initial_values: {k!r} is not an initial state{suggest(k, INITIAL_STATE_NAMES)}; "
                                      f"choose from {INITIAL_STATE_NAMES}")
            if not (isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))):
                raise EstimationError(f"initial_values[{k!r}] of maneuver {mid!r} must be a finite number, got {x!r}")
        out[mid] = {k: float(x) for k, x in v.items()}
    if per_id:
        unknown = sorted(set(values) - set(ids))
        if unknown:
            raise EstimationError(f"initial_values names maneuvers {unknown} that are not fitted; fitted: {list(ids)}")
    return out


def _override_values(x: np.ndarray, u0: np.ndarray, s_quat: int) -> np.ndarray:
    """The override quantities (V α β φ θ ψ p q r h) of state *x* with inputs *u0* (wind, gust)."""
    from ...frames import quat_to_dcm, quat_to_euler
    from ...sim._layout import I_GUST, I_WIND

    q = x[s_quat:s_quat + 4] / np.linalg.norm(x[s_quat:s_quat + 4])
    phi, theta, psi = quat_to_euler(q)
    C = quat_to_dcm(q)
    va = x[3:6] - C @ u0[I_WIND:I_WIND + 3] - u0[I_GUST:I_GUST + 3]
    V = float(np.linalg.norm(va))
    return np.array([V, math.atan2(va[2], va[0]), math.asin(va[1] / V), float(phi), float(theta), float(psi),
                     x[10], x[11], x[12], -x[2]])
