"""The simulation model: an aircraft, a force model and options, packed for the kernels."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..aircraft import Aircraft
from ..atmosphere import G0
from ..errors import SimulationError
from ._aero import LinearAero, _CompiledAero, linear_aero, linear_term_aero, term_aero
from ._layout import (
    AC_ADOT,
    AC_AVANE,
    AC_B,
    AC_BVANE,
    AC_CBAR,
    AC_ENG0,
    AC_ENG_STRIDE,
    AC_ENGINE,
    AC_ENV,
    AC_G,
    AC_IMU,
    AC_MEAS,
    AC_NENG,
    AC_PITOT,
    AC_QGAIN,
    AC_REF,
    AC_S,
    AC_SIZE,
    N_MEAS,
    NE_MAX,
    VARIABLES,
)

_SENSOR_SLOTS = {"imu": AC_IMU, "alpha_vane": AC_AVANE, "beta_vane": AC_BVANE, "pitot": AC_PITOT}


def _is_term_model(aero: Any) -> bool:
    return aero is not None and not isinstance(aero, LinearAero) and hasattr(aero, "compile")


@dataclass(frozen=True)
class SimModel:
    """What is simulated: airframe, aerodynamic force model and options.

    Parameters
    ----------
    aircraft : Aircraft
        Geometry, engines (positions, thrust table, spool momentum), sensors, envelope.
    aero : AeroModel, LinearAero or None
        The aerodynamic model.  An ``aerofit.aero.model.AeroModel`` runs as the
        :class:`~aerofit.sim._aero.TermAero` of its ``compile()``;
        :class:`~aerofit.sim._aero.LinearAero` is an affine stability-derivative model whose
        parameters are ``theta`` (run as the equivalent term model
        :func:`~aerofit.sim._aero.linear_term_aero`); ``None`` is a :class:`LinearAero`, with
        ``theta = 0`` (the default) no aerodynamic forces (all forces come from the applied force
        inputs, as in the JSBSim check).
    engine_model : bool
        Thrust from the aircraft's thrust table with the engines' N1 inputs (else only the
        recorded/applied force channels act).
    gravity : float [m/s²]
        Constant gravitational acceleration (flat earth).
    quat_gain : float [1/s]
        Gain of the quaternion norm-restoring term (see :mod:`aerofit.sim.eom`).
    alpha_dot_pass : bool or None
        Evaluate the aero model a second time with α̇, β̇ (see :mod:`aerofit.sim.eom`).  ``None``
        decides from the model: on when it uses ``adothat`` or ``bdothat``.
    measured_variables : tuple of str
        Aero model variables (at most four, of ``VARIABLES`` but ``adothat``/``bdothat``) the
        model reads from the inputs' ``measured_<i>`` columns instead of the simulated state: a
        measured regressor (e.g. ``"qhat"`` from the recorded q and V, ``"beta"`` from the
        recorded sideslip) while every state is still integrated.  The caller fills the
        columns, in this order (:func:`aerofit.sim.inputs.measured_variable_columns`).
    """

    aircraft: Aircraft
    aero: Any = None
    engine_model: bool = False
    gravity: float = G0
    quat_gain: float = 1.0
    alpha_dot_pass: bool | None = None
    measured_variables: tuple[str, ...] = ()
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        ac = self.aircraft
        mv = tuple(self.measured_variables)
        bad = [v for v in mv if v not in VARIABLES or v in ("adothat", "bdothat")]
        if bad:
            raise SimulationError(f"measured_variables {bad} are not aero model variables the record can give; "
                                  f"choose from {[v for v in VARIABLES if v not in ('adothat', 'bdothat')]}")
        if len(mv) > N_MEAS or len(set(mv)) != len(mv):
            raise SimulationError(f"measured_variables {list(mv)}: at most {N_MEAS} distinct variables")
        if len(ac.engines) > NE_MAX:
            raise SimulationError(f"aircraft {ac.name!r} has {len(ac.engines)} engines; the simulator supports {NE_MAX}")
        if self.engine_model and ac.thrust_table is None:
            raise SimulationError(
                f"engine_model=True but aircraft {ac.name!r} ({ac.source}) has no [thrust_table]; "
                "use recorded thrust channels (Fx_T, ...) instead"
            )
        if _is_term_model(self.aero) and _CompiledAero is None:
            raise SimulationError("aerofit.aero.compiled is not importable; cannot compile the aero model")

    # ---- aero model ------------------------------------------------------------------------
    @property
    def ca(self) -> Any:
        """The aero model as the kernels take it: a :class:`~aerofit.sim._aero.TermAero` (the
        only representation they know, see :mod:`aerofit.sim._aero`)."""
        if "ca" not in self._cache:
            if _is_term_model(self.aero):
                self._cache["ca"] = term_aero(self.aero.compile(), n_theta=self.n_params)
            else:
                self._cache["ca"] = linear_term_aero()
        return self._cache["ca"]

    @property
    def n_params(self) -> int:
        if _is_term_model(self.aero):
            return len(self.aero.theta)
        return LinearAero.n_params()

    @property
    def theta0(self) -> np.ndarray:
        """Default parameter vector: the model's current values (zeros for ``aero=None``)."""
        if _is_term_model(self.aero):
            return np.asarray(self.aero.theta, dtype=float)
        return np.zeros(LinearAero.n_params())

    def active(self, meta: Mapping[str, Any] | None) -> np.ndarray:
        """Term activity mask for a maneuver's configuration (a linear model: all true, one entry
        per parameter, which is its term)."""
        if _is_term_model(self.aero):
            return np.asarray(self.aero.active_mask(dict(meta or {})), dtype=np.bool_)
        return np.ones(LinearAero.n_params(), dtype=np.bool_)

    def check_active(self, active: Any) -> np.ndarray:
        """*active* (T,) or (B, T) as a bool array, checked against the model's T terms (the
        kernels read ``active[i]`` for every term without bounds checks)."""
        act = np.asarray(active, dtype=np.bool_)
        T = int(self.ca.t_slot.shape[0])
        if act.ndim not in (1, 2) or act.shape[-1] != T:
            raise SimulationError(f"active has shape {act.shape}; the aero model has {T} terms "
                                  f"(expected ({T},) or (B, {T}); SimModel.active gives it)")
        return act

    def uses_angle_rates(self, theta: np.ndarray | None = None) -> bool:
        """Whether the aero model depends on ``adothat``/``bdothat`` (then α̇ needs a second pass)."""
        if self.alpha_dot_pass is not None:
            return bool(self.alpha_dot_pass)
        if _is_term_model(self.aero):
            fn = getattr(self.aero, "uses_variable", None)
            if fn is not None:
                return bool(fn("adothat") or fn("bdothat"))
            return True
        if theta is None:
            return False
        th = np.atleast_2d(theta)
        nv = len(VARIABLES)
        cols = [i * (nv + 1) + 1 + VARIABLES.index(v) for i in range(6) for v in ("adothat", "bdothat")]
        return bool(np.any(th[:, cols] != 0.0))

    # ---- packed constants --------------------------------------------------------------------
    def pack(self, alpha_dot: bool) -> np.ndarray:
        """Aircraft constants for the kernels (layout in :mod:`aerofit.sim._layout`)."""
        a = self.aircraft
        ac = np.zeros(AC_SIZE)
        ac[AC_S], ac[AC_B], ac[AC_CBAR] = a.geometry.S, a.geometry.b, a.geometry.cbar
        ac[AC_REF:AC_REF + 3] = a.geometry.ref_point
        for name, slot in _SENSOR_SLOTS.items():
            ac[slot:slot + 3] = a.sensors.get(name, (np.nan, np.nan, np.nan))
        env = a.envelope
        ac[AC_ENV:AC_ENV + 9] = (*env.alpha, *env.beta, *env.V, *env.h, env.rate)
        ac[AC_G] = self.gravity
        ac[AC_QGAIN] = self.quat_gain
        ac[AC_ADOT] = 1.0 if alpha_dot else 0.0
        ac[AC_ENGINE] = 1.0 if self.engine_model else 0.0
        ac[AC_NENG] = len(a.engines)
        for i, e in enumerate(a.engines):
            o = AC_ENG0 + i * AC_ENG_STRIDE
            ac[o:o + 3] = e.position
            ac[o + 3] = e.thrust_angle
            ac[o + 4] = e.spool_momentum_100
            ac[o + 5], ac[o + 6] = np.cos(e.thrust_angle), np.sin(e.thrust_angle)
        ac[AC_MEAS:AC_MEAS + N_MEAS] = -1.0
        for k, v in enumerate(self.measured_variables):
            ac[AC_MEAS + k] = VARIABLES.index(v)
        return ac

    def thrust_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(N1 grid, Mach grid, altitude grid, thrust (n1, mach, alt)) for the kernels."""
        tt = self.aircraft.thrust_table
        if tt is None:
            z = np.zeros(1)
            return z, z.copy(), z.copy(), np.zeros((1, 1, 1))
        return (np.ascontiguousarray(tt.n1, float), np.ascontiguousarray(tt.mach, float),
                np.ascontiguousarray(tt.altitude, float), np.ascontiguousarray(tt.thrust, float))

    def n1_limits(self) -> tuple[float, float]:
        tt = self.aircraft.thrust_table
        if tt is None:
            raise SimulationError(f"aircraft {self.aircraft.name!r} has no thrust table")
        return float(tt.n1[0]), float(tt.n1[-1])


def linear_model(aircraft: Aircraft, derivatives: Mapping[str, Mapping[str, float]], **kw: Any) -> tuple[SimModel, np.ndarray]:
    """A :class:`SimModel` with an affine aero model and its parameter vector ``theta``.

    ``derivatives`` as :meth:`LinearAero.theta_from`, e.g. ``{"CZ": {"1": -0.3, "alpha": -5.2}}``.
    """
    theta = LinearAero.theta_from(derivatives)
    return SimModel(aircraft, linear_aero(), **kw), theta
