"""Simulation inputs per maneuver: controls, engines, thrust, mass properties, winds.

:func:`build_inputs` turns a recorded :class:`~aerofit.records.TimeHistory` (standard
channel names) into a :class:`SimInputs`: one row per data sample and the column layout of
:data:`aerofit.sim._layout.INPUT_NAMES`.  The simulator interpolates these linearly between
samples.  :class:`TrimCondition` is the maneuver's recorded initial flight condition.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..aircraft import Aircraft, Interconnect
from ..errors import SimulationError, missing_channel, suggest
from ..records import UNIFORM_EXACT, grid_jitter
from ._layout import CONTROLS, FT_NAMES, I_CTRL, I_DTEMP, I_FT, I_GUST, I_MASS, I_N1, I_WIND, INPUT_NAMES, N_IN
from .turbulence import Dryden, dryden_gusts

if TYPE_CHECKING:
    from .trim import TrimResult

ThrustSource = Literal["recorded", "engine", "none"]


@dataclass(frozen=True)
class TrimCondition:
    """A steady flight condition to trim to (air-mass relative).

    V [m/s], h [m] pressure altitude, gamma [rad] air-mass flight-path angle, beta [rad]
    sideslip, turn_rate [rad/s] heading rate ψ̇, psi [rad] heading.  ``phi`` [rad], if known, is
    the recorded bank angle (used as the starting guess and reported beside the trimmed one).
    """

    V: float
    h: float
    gamma: float = 0.0
    beta: float = 0.0
    turn_rate: float = 0.0
    psi: float = 0.0
    phi: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.V) or self.V <= 0:
            raise SimulationError(f"trim condition needs a positive airspeed V, got {self.V!r}")
        if not np.isfinite(self.h):
            raise SimulationError(f"trim condition needs a finite altitude h, got {self.h!r}")

    @classmethod
    def from_history(cls, th: Any, n_avg: int = 1, start: int = 0) -> TrimCondition:
        """The recorded condition over samples ``start .. start+n_avg-1`` of *th*.

        Needs ``V`` and ``h``; uses ``alpha, beta, phi, theta, psi, p, q, r`` when present:
        sin γ = cosα cosβ sinθ − (sinφ sinβ + cosφ sinα cosβ) cosθ and
        ψ̇ = (q sinφ + r cosφ)/cosθ (Stevens & Lewis, §2.4).
        """
        for ch in ("V", "h"):
            if ch not in th:
                raise missing_channel(ch, list(th), where=getattr(th, "name", "") or "time history",
                                      needed_by="TrimCondition.from_history")
        n = max(int(n_avg), 1)
        sl = th

        def get(name: str) -> float:
            return float(np.mean(np.asarray(th[name], float)[start:start + n])) if name in th else 0.0
        V, h = get("V"), get("h")
        alpha, beta, phi, theta, psi = get("alpha"), get("beta"), get("phi"), get("theta"), get("psi")
        if "gamma" in sl:
            gamma = get("gamma")
        elif "theta" in sl and "alpha" in sl:
            sg = (np.cos(alpha) * np.cos(beta) * np.sin(theta)
                  - (np.sin(phi) * np.sin(beta) + np.cos(phi) * np.sin(alpha) * np.cos(beta)) * np.cos(theta))
            gamma = float(np.arcsin(np.clip(sg, -1, 1)))
        else:
            gamma = 0.0
        turn = (get("q") * np.sin(phi) + get("r") * np.cos(phi)) / np.cos(theta) if ("q" in sl or "r" in sl) else 0.0
        return cls(V=V, h=h, gamma=gamma, beta=beta, turn_rate=float(turn), psi=psi, phi=phi)


@dataclass(frozen=True)
class SimInputs:
    """Input samples for one maneuver on a uniform time grid.

    Attributes
    ----------
    t : ndarray (n,) [s]
    U : ndarray (n, N_IN), columns :data:`~aerofit.sim._layout.INPUT_NAMES` (SI)
    name : str
    meta : dict -- configuration (flap_deg, gear, ...) for the aero model's ``active_mask``
    initial : TrimCondition or None -- the recorded initial condition
    dsp_from_da : bool -- spoiler follows the aileron through ``interconnect``
    interconnect : Interconnect or None
    """

    t: np.ndarray
    U: np.ndarray
    name: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    initial: TrimCondition | None = None
    dsp_from_da: bool = False
    interconnect: Interconnect | None = None

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=float)
        U = np.array(self.U, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise SimulationError(f"inputs {self.name!r}: time must be 1-D with >= 2 samples, got shape {t.shape}")
        dt = np.diff(t)
        if grid_jitter(t) > UNIFORM_EXACT:
            k = int(np.argmax(np.abs(dt - np.median(dt))))
            raise SimulationError(
                f"inputs {self.name!r}: the fixed-step simulator needs a uniform time grid (intervals within "
                f"{UNIFORM_EXACT:g} of their median); interval {k} is {float(dt[k]):.9g} s, the median "
                f"{float(np.median(dt)):.9g} s: preprocess the maneuver first (it makes the grid uniform)"
            )
        if U.shape != (t.size, N_IN):
            raise SimulationError(f"inputs {self.name!r}: U has shape {U.shape}, expected {(t.size, N_IN)}")
        if not np.all(np.isfinite(U)):
            r, c = np.argwhere(~np.isfinite(U))[0]
            raise SimulationError(f"inputs {self.name!r}: input {INPUT_NAMES[c]!r} is not finite at row {r} ({U[r, c]!r})")
        m = U[:, I_MASS]
        if np.any(m <= 0) or np.any(U[:, I_MASS + 4:I_MASS + 7] <= 0):
            raise SimulationError(f"inputs {self.name!r}: mass and principal inertias must be positive")
        t.setflags(write=False)
        U.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "U", U)

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    def column(self, name: str) -> np.ndarray:
        """One input column by name (:data:`INPUT_NAMES`)."""
        if name not in INPUT_NAMES:
            raise missing_channel(name, INPUT_NAMES, where=f"simulation inputs {self.name!r}")
        return self.U[:, INPUT_NAMES.index(name)]

    def with_columns(self, **columns: np.ndarray | float) -> SimInputs:
        """A copy with columns replaced (arrays of length n, or constants)."""
        U = np.array(self.U)
        for k, v in columns.items():
            if k not in INPUT_NAMES:
                raise SimulationError(f"unknown input column {k!r}{suggest(k, INPUT_NAMES)}")
            U[:, INPUT_NAMES.index(k)] = v
        return replace(self, U=U)

    def about_trim(self, trim: TrimResult) -> SimInputs:
        """Recorded inputs applied as increments about the trim solution.

        Each control the trim solved for becomes ``trim value + (recorded(t) - recorded(t0))``;
        with the engine model, N1 likewise; with recorded thrust the trim's constant thrust
        correction ``thrust_dx`` is added to Fx_T.  A spoiler driven by the interconnect follows
        the new aileron signal.
        """
        U = np.array(self.U)
        for name, value in trim.controls.items():
            j = I_CTRL + CONTROLS.index(name)
            U[:, j] = value + (U[:, j] - U[0, j])
        if trim.n1 is not None:
            for e in range(trim.n_engines):
                j = I_N1 + e
                U[:, j] = trim.n1 + (U[:, j] - U[0, j])
        U[:, I_FT] += trim.thrust_dx
        if self.dsp_from_da and self.interconnect is not None and "da" in trim.controls:
            U[:, I_CTRL + CONTROLS.index("dsp")] = self.interconnect.spoiler(U[:, I_CTRL + CONTROLS.index("da")])
        return replace(self, U=U, name=self.name)


def measured_variable_columns(inputs: SimInputs, history: Any, variables: Sequence[str], aircraft: Aircraft,
                              meta: Mapping[str, Any] | None = None) -> SimInputs:
    """*inputs* with the recorded values of the aero *variables* in its ``measured_<i>`` columns.

    The values come from the record's channels as equation error computes them
    (:func:`aerofit.aero.model.compute_variables`: ``qhat`` = q c̄ / 2V of the recorded q and V,
    ``beta`` the recorded sideslip...), for a :class:`SimModel` with the same
    ``measured_variables``.  A variable the record cannot give is an error naming the channel.
    """
    from ..aero.model import compute_variables

    hist = history.data if hasattr(history, "data") and hasattr(history, "meta") else history
    channels = {c: np.asarray(hist[c], float) for c in hist}
    vals = compute_variables(channels, aircraft.geometry.b, aircraft.geometry.cbar, meta=dict(meta or {}),
                             needed=set(variables))
    cols = {}
    for k, v in enumerate(variables):
        x = np.broadcast_to(np.asarray(vals[v], float), (len(np.asarray(hist.t)),))[:inputs.n]
        if not np.all(np.isfinite(x)):
            row = int(np.argmax(~np.isfinite(x)))
            raise SimulationError(f"inputs {inputs.name!r}: measured variable {v!r} is not finite at row {row}")
        cols[f"measured_{k}"] = x
    return inputs.with_columns(**cols)


def _as_series(v: Any, n: int, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise SimulationError(f"{what} must be a scalar or have {n} samples, got shape {a.shape}")
    return a


def build_inputs(
    aircraft: Aircraft,
    history: Any = None,
    *,
    t: np.ndarray | None = None,
    channels: Mapping[str, np.ndarray | float] | None = None,
    meta: Mapping[str, Any] | None = None,
    thrust: ThrustSource = "recorded",
    fuel_mass: np.ndarray | float | None = None,
    wind_ned: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    turbulence: Dryden | None = None,
    delta_T: float = 0.0,
    interconnect: bool | None = None,
    initial: TrimCondition | None = None,
    n_avg: int = 1,
    name: str = "",
) -> SimInputs:
    """Simulation inputs from a recorded time history (or from *t* and *channels*).

    Parameters
    ----------
    aircraft : Aircraft
    history : TimeHistory, optional
        Standard channels: controls ``de da dr dsp dH det dtr dF dLG dpylon`` [rad; dLG 0..1],
        engine N1 (each engine's ``n1_channel``) [%], thrust ``Fx_T Fy_T Fz_T L_T M_T N_T``
        [N, N m, body axes at the CG] or per-engine ``thrust_<engine name>`` [N along the thrust
        line], ``fuel_mass`` [kg] or mass properties ``mass x_cg y_cg z_cg Ixx Iyy Izz Ixz``.
    t, channels : alternative to *history*: time [s] and a mapping of the same channels.
    meta : configuration; ``flap_deg`` and ``gear`` fill dF and dLG when not recorded,
        ``spoiler_interconnect`` enables the aileron→spoiler law when dsp is not recorded.
    thrust : "recorded" (thrust channels; none present means zero), "engine" (N1 channels
        required, the thrust table acts in the simulation) or "none".
    fuel_mass : kg, scalar or per sample; overrides a ``fuel_mass`` channel.  Mass properties
        come from ``aircraft.mass.properties(fuel_mass)`` at every sample.
    wind_ned : constant wind (3,) or per sample (n, 3) [m/s], the air-mass velocity in NED.
    turbulence : Dryden settings; gusts are generated at the initial V and h.
    delta_T : ISA temperature offset [K].
    interconnect : force the aileron/spoiler interconnect on/off (default: from meta).
    initial : the trim condition; default from the history (``V``, ``h``, ...), if present.
    """
    if history is not None:
        t_arr = np.asarray(history.t, float)
        src: Mapping[str, Any] = history
        where = getattr(history, "name", "") or name or "time history"
    elif t is not None:
        t_arr = np.asarray(t, float)
        src = dict(channels or {})
        where = name or "inputs"
    else:
        raise SimulationError("build_inputs needs a time history or t= and channels=")
    name = name or where
    meta_d: dict[str, Any] = dict(meta or {})
    if history is not None and not meta_d and hasattr(history, "meta"):
        meta_d = dict(history.meta or {})
    n = t_arr.size
    U = np.zeros((n, N_IN))

    def has(ch: str) -> bool:
        return ch in src

    def col(ch: str) -> np.ndarray:
        return _as_series(src[ch], n, f"channel {ch!r} of {where}")

    # controls
    for i, c in enumerate(CONTROLS):
        if has(c):
            U[:, I_CTRL + i] = col(c)
    if not has("dF") and "flap_deg" in meta_d:
        U[:, I_CTRL + CONTROLS.index("dF")] = np.deg2rad(float(meta_d["flap_deg"]))
    if not has("dLG") and "gear" in meta_d:
        U[:, I_CTRL + CONTROLS.index("dLG")] = 1.0 if meta_d["gear"] == "down" else 0.0
    ic = aircraft.interconnect
    use_ic = (bool(meta_d.get("spoiler_interconnect", True)) and ic.gain != 0.0) if interconnect is None else interconnect
    dsp_from_da = False
    if not has("dsp") and use_ic:
        U[:, I_CTRL + CONTROLS.index("dsp")] = ic.spoiler(U[:, I_CTRL + CONTROLS.index("da")])
        dsp_from_da = True

    # mass properties
    if all(has(k) for k in ("mass", "Ixx", "Iyy", "Izz")):
        cg0 = aircraft.mass.empty_cg
        vals = [col("mass"), col("x_cg") if has("x_cg") else cg0[0], col("y_cg") if has("y_cg") else cg0[1],
                col("z_cg") if has("z_cg") else cg0[2], col("Ixx"), col("Iyy"), col("Izz"), col("Ixz") if has("Ixz") else 0.0]
        for j, v in enumerate(vals):
            U[:, I_MASS + j] = v
    else:
        if fuel_mass is None:
            if has("fuel_mass"):
                fuel_mass = col("fuel_mass")
            elif "fuel_mass" in meta_d.get("loading", {}):
                fuel_mass = float(meta_d["loading"]["fuel_mass"])
            else:
                raise SimulationError(
                    f"{where}: no mass properties: give fuel_mass=, a 'fuel_mass' channel, loading.fuel_mass in the "
                    "metadata, or channels mass, Ixx, Iyy, Izz (x_cg, y_cg, z_cg, Ixz optional)"
                )
        mp = aircraft.mass.properties(_as_series(fuel_mass, n, "fuel_mass"))
        U[:, I_MASS] = mp.mass
        U[:, I_MASS + 1:I_MASS + 4] = mp.cg
        U[:, I_MASS + 4] = mp.Ixx
        U[:, I_MASS + 5] = mp.Iyy
        U[:, I_MASS + 6] = mp.Izz
        U[:, I_MASS + 7] = mp.Ixz

    # engines and thrust
    for e, eng in enumerate(aircraft.engines):
        if has(eng.n1_channel):
            U[:, I_N1 + e] = col(eng.n1_channel)
        elif thrust == "engine":
            raise missing_channel(eng.n1_channel, list(src), where=where, needed_by=f"engine model of engine {eng.name!r}")
    if thrust == "recorded":
        if any(has(k) for k in FT_NAMES):
            for j, k in enumerate(FT_NAMES):
                if has(k):
                    U[:, I_FT + j] = col(k)
        else:
            for eng in aircraft.engines:
                ch = f"thrust_{eng.name}"
                if not has(ch):
                    continue
                T = col(ch)
                fx, fz = T * np.cos(eng.thrust_angle), -T * np.sin(eng.thrust_angle)
                rx = eng.position[0] - U[:, I_MASS + 1]
                ry = eng.position[1] - U[:, I_MASS + 2]
                rz = eng.position[2] - U[:, I_MASS + 3]
                U[:, I_FT] += fx
                U[:, I_FT + 2] += fz
                U[:, I_FT + 3] += ry * fz
                U[:, I_FT + 4] += rz * fx - rx * fz
                U[:, I_FT + 5] += -ry * fx
    elif thrust not in ("engine", "none"):
        raise SimulationError(f"thrust must be 'recorded', 'engine' or 'none', got {thrust!r}")

    # air mass
    w = np.asarray(wind_ned, float)
    if w.shape == (3,):
        U[:, I_WIND:I_WIND + 3] = w
    elif w.shape == (n, 3):
        U[:, I_WIND:I_WIND + 3] = w
    else:
        raise SimulationError(f"wind_ned must have shape (3,) or ({n}, 3), got {w.shape}")
    U[:, I_DTEMP] = float(delta_T)

    if initial is None and history is not None and has("V") and has("h"):
        initial = TrimCondition.from_history(history, n_avg=n_avg)
    elif initial is None and has("V") and has("h"):
        initial = TrimCondition(V=float(col("V")[0]), h=float(col("h")[0]))
    if turbulence is not None:
        if initial is None:
            raise SimulationError(f"{where}: turbulence needs the initial V and h (channels or initial=)")
        U[:, I_GUST:I_GUST + 3] = dryden_gusts(t_arr, initial.V, initial.h, turbulence)
    return SimInputs(t=t_arr, U=U, name=name, meta=meta_d, initial=initial, dsp_from_da=dsp_from_da,
                     interconnect=ic if dsp_from_da else None)
