"""The preprocessing stage (the paper's DATPAR): one call per maneuver.

:func:`preprocess` runs, in order:

1. heading (and other angle) unwrapping, NaN-aware;
2. dropout detection and repair (short gaps interpolated, long gaps reported or split);
3. resampling to a uniform rate (when the record is not uniform or a rate is asked for);
4. removal of known time skews, and estimation + removal of attitude skews against the gyros;
5. air data: pressure altitude, Mach, static temperature, true airspeed, density and dynamic
   pressure from ``p_static``, ``p_total`` (and ``T_total``), or from recorded ``V`` and ``h``;
6. weight and balance (mass, CG, inertias) and thrust forces and moments;
7. angular accelerations (smoothed derivatives of the rates) unless recorded;
8. accelerometers moved from the IMU to the CG;
9. α, β at the CG from the boom vanes (rotation-rate position correction), α̇ and β̇;
10. stability-axis rates and nondimensional rates.

Every input is a recorded channel, else the maneuver's constant of that name (``meta.loading``,
a column mapping's ``[constants]``), else taken from the aircraft (:mod:`aerofit.preprocess.inputs`);
``PreprocessResult.sources`` says which, and missing inputs are all named in one error before
any step runs.  The input is never modified; the result is a new :class:`TimeHistory` whose
derived channels carry the stage that made them in ``provenance``.  Channel names and units are the standard
ones (docs/FORMATS.md); additional channels made here: ``T_static`` [K], ``rho`` [kg/m³],
``alpha_dot``, ``beta_dot`` [rad/s], ``p_s``, ``r_s`` [rad/s], ``phat qhat rhat pshat rshat
adothat bdothat`` [-], ``h_engine`` [kg m²/s] (engine spool angular momentum along +x body).

Sensor locations are read from the aircraft: ``imu`` (accelerometers), ``alpha_vane``,
``beta_vane``, optionally ``pitot``.  A missing location means "at the CG" and is noted.

A longitudinal-only record (none of ``p r ay beta beta_vane``: :mod:`aerofit.preprocess.axes`)
needs no lateral channel: the steps take ``p = r = 0``, ``ay = 0``, ``β = 0`` where they need
them, say so in ``notes`` and ``sources["lateral states"]``, and make only the longitudinal
channels (``qdot``, α, ``alpha_dot``, ``qhat``, ``adothat``).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..aircraft import Aircraft, MassProperties
from ..errors import DataError, SchemaError, missing_inputs
from ..records import RESAMPLE_ABOVE, UNIFORM_EXACT, Channel, Maneuver, TimeHistory, grid_jitter
from .airdata import accel_to_cg, air_data, air_data_from_airspeed, stability_quantities, vanes_to_cg
from .axes import LATERAL_DERIVED, ZERO_SOURCE, ZERO_STATES, body_rates, longitudinal_only, zero_states_note
from .differentiate import DerivMethod, smooth_derivative
from .dropouts import DropoutReport, InterpMethod, repair_dropouts, split_at_gaps
from .inputs import CHANNEL, CONSTANT, Missing, constants_of, group_sources
from .loading import MASS_CHANNELS, THRUST_CHANNELS, mass_channels, mass_inputs_missing, thrust_loads, weight_and_balance
from .signals import (
    SkewEstimate,
    apply_time_shifts,
    estimate_time_skew,
    is_uniform,
    kinematic_attitude,
    resample,
    shift_channel,
    snap_to_grid,
)
from .signals import unwrap_angles as _unwrap_angles

if TYPE_CHECKING:
    from ..records import ImportedFile

log = logging.getLogger(__name__)

STAGE = "preprocess"
AT_CG = "imu→cg"  # Channel.source of accelerometer channels already moved to the CG
ANGLE_UNITS = {"alpha": "rad", "beta": "rad", "alpha_dot": "rad/s", "beta_dot": "rad/s", "p_s": "rad/s", "r_s": "rad/s",
               "pdot": "rad/s**2", "qdot": "rad/s**2", "rdot": "rad/s**2"}


@dataclass(frozen=True)
class PreprocessOptions:
    """Settings of :func:`preprocess` (defaults follow SIDPAC practice)."""

    max_gap: float = 0.1  # [s] longest dropout gap interpolated
    interpolation: InterpMethod = "linear"
    long_gaps: Literal["report", "split", "error"] = "report"
    min_segment: float = 2.0  # [s] shortest piece kept when splitting
    sentinels: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    spike_window: int = 0  # Hampel window [samples]; 0 = off
    spike_threshold: float = 8.0
    unwrap: tuple[str, ...] = ("psi",)
    rate: float | None = None  # [Hz] resample rate; None = keep uniform records as they are
    resample_method: Literal["linear", "pchip", "cubic"] = "linear"
    time_shifts: Mapping[str, float] = field(default_factory=dict)  # known skews [s] to remove
    estimate_skew: tuple[str, ...] = ()  # attitude channels (phi, theta, psi) aligned to the gyros
    max_skew: float = 0.3  # [s]
    derivative: DerivMethod = "spectral"  # for angular accelerations, alpha_dot, beta_dot
    cutoff: float | None = None  # [Hz] smoothing cut-off of the derivatives (None: Wiener)
    air_data: Literal["auto", "pressures", "channels"] = "auto"
    temperature_recovery: float = 1.0
    delta_T: float = 0.0  # [K] ISA temperature offset when no temperature is recorded
    accel_at: Literal["auto", "imu", "cg"] = "auto"

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["sentinels"] = {k: list(v) for k, v in self.sentinels.items()}
        d["time_shifts"] = dict(self.time_shifts)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PreprocessOptions:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            from ..errors import suggest

            k = sorted(unknown)[0]
            raise SchemaError(f"unknown preprocess option {k!r}{suggest(k, names)}")
        kw = dict(d)
        for k in ("unwrap", "estimate_skew"):
            if k in kw:
                kw[k] = tuple(kw[k])
        if "sentinels" in kw:
            kw["sentinels"] = {k: tuple(v) for k, v in kw["sentinels"].items()}
        return cls(**kw)


@dataclass(frozen=True)
class PreprocessResult:
    """Output of :func:`preprocess`."""

    data: TimeHistory  # the whole maneuver, derived channels added
    segments: tuple[TimeHistory, ...]  # pieces free of long gaps (== (data,) unless split)
    dropouts: DropoutReport
    skews: dict[str, SkewEstimate]  # estimated and removed [s]
    notes: tuple[str, ...]
    sources: dict[str, str] = field(default_factory=dict)  # input -> where it came from (preprocess.inputs)

    def summary(self) -> str:
        lines = [f"{self.data.name}: {self.data.n} samples at {1 / self.data.dt:.4g} Hz, {len(self.segments)} segment(s)",
                 "  dropouts: " + self.dropouts.summary().replace("\n", "\n  ")]
        for k, s in self.skews.items():
            lines.append(f"  time skew {k}: {s.tau * 1000:.2f} ms removed")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.data.name, "n": self.data.n, "rate_hz": 1.0 / self.data.dt,
                "segments": [s.name for s in self.segments], "dropouts": self.dropouts.to_dict(),
                "skews": {k: dataclasses.asdict(v) for k, v in self.skews.items()}, "notes": list(self.notes),
                "sources": dict(self.sources)}


def _ch(values: np.ndarray, unit: str, stage: str = STAGE, source: str = "") -> Channel:
    """A derived channel; non-finite samples (from unrepaired gaps) are flagged as dropouts."""
    v = np.asarray(values, dtype=float)
    bad = ~np.isfinite(v)
    return Channel(v, unit, stage, source=source, dropouts=bad if bad.any() else None)


def sensor_offset(aircraft: Aircraft, name: str, cg: np.ndarray, notes: list[str] | None = None) -> np.ndarray:
    """Offset sensor − CG [m] (n, 3); a sensor the aircraft does not locate is taken at the CG."""
    if name in aircraft.sensors:
        return np.asarray(aircraft.sensors[name], dtype=float) - cg
    if notes is not None:
        msg = f"aircraft {aircraft.name!r} gives no location for sensor {name!r}; taken at the CG"
        if msg not in notes:
            notes.append(msg)
    return np.zeros_like(cg)


def angular_accelerations(th: TimeHistory, method: DerivMethod = "spectral", cutoff: float | None = None) -> np.ndarray:
    """(n, 3) body angular accelerations: recorded ``pdot, qdot, rdot`` or smoothed derivatives.

    A longitudinal-only record (:mod:`aerofit.preprocess.axes`): ``ṗ = ṙ = 0``, ``q̇`` the
    ``qdot`` channel or the smoothed derivative of ``q``.
    """
    if all(c in th for c in ("pdot", "qdot", "rdot")):
        return np.column_stack([th["pdot"], th["qdot"], th["rdot"]])
    if longitudinal_only(th):
        th.require(["q"], needed_by="angular accelerations")
        qd = np.asarray(th["qdot"]) if "qdot" in th else smooth_derivative(th["q"], th.dt, method, cutoff=cutoff)
        z = np.zeros(th.n)
        return np.column_stack([z, qd, z])
    th.require(["p", "q", "r"], needed_by="angular accelerations")
    return np.column_stack([smooth_derivative(th[c], th.dt, method, cutoff=cutoff) for c in ("p", "q", "r")])


def accelerations_at_cg(
    th: TimeHistory, aircraft: Aircraft, cg: np.ndarray, *, accel_at: str = "auto",
    omega_dot: np.ndarray | None = None, notes: list[str] | None = None,
) -> tuple[np.ndarray, bool]:
    """Specific force at the CG (n, 3) and whether it was transferred from the IMU.

    ``accel_at="auto"`` transfers when the aircraft locates an ``imu`` and the ``ax`` channel
    has not been transferred already (its ``source`` is not ``AT_CG``, the mark this function's
    callers put on transferred channels); ``"imu"`` always transfers; ``"cg"`` never does.
    A longitudinal-only record (:mod:`aerofit.preprocess.axes`) has ``ay = 0`` and ``p = r = 0``
    (the transfer then leaves the y component at zero).
    """
    lon = longitudinal_only(th)
    if lon:
        th.require(["ax", "az"], needed_by="accelerometers")
        a = np.column_stack([th["ax"], np.zeros(th.n), th["az"]])
    else:
        th.require(["ax", "ay", "az"], needed_by="accelerometers")
        a = np.column_stack([th["ax"], th["ay"], th["az"]])
    if accel_at not in ("auto", "imu", "cg"):
        raise SchemaError(f"accel_at must be 'auto', 'imu' or 'cg', got {accel_at!r}")
    transfer = accel_at == "imu" or (accel_at == "auto" and th.channel("ax").source != AT_CG
                                      and "imu" in aircraft.sensors)
    if not transfer:
        return a, False
    if not lon:
        th.require(["p", "q", "r"], needed_by="accelerometer transfer IMU→CG")
    r = sensor_offset(aircraft, "imu", cg, notes)
    omega = body_rates(th)
    wd = angular_accelerations(th) if omega_dot is None else omega_dot
    return accel_to_cg(a, omega, wd, r), True


ALTITUDE_STEP = ("air data from recorded V (density needs the altitude: record h or p_static, "
                 "or give h, or the air density rho, as a mapping constant)")


def air_data_channels(th: TimeHistory, options: PreprocessOptions, notes: list[str],
                      constants: Mapping[str, float] | None = None,
                      sources: dict[str, str] | None = None) -> dict[str, Channel]:
    """h, mach, T_static, V, rho, qbar from pitot-static data or recorded V and h.

    With recorded V the altitude is the ``h`` channel, else the pressure altitude of
    ``p_static``, else the constant ``h`` of *constants* (noted), else -- with an air density
    ``rho`` recorded or constant [kg/m^3] -- the ISA density altitude of that density (with
    ``delta_T``; noted), so that q̄ = ½ρV² with the given density and Mach is that altitude's;
    *sources* gets where the air data (``"air data"``) and, with recorded V, the altitude
    (``"h"``) came from.
    """
    consts = constants or {}
    src_of = sources if sources is not None else {}
    mode = options.air_data
    have_p = "p_static" in th and "p_total" in th
    if mode == "pressures" or (mode == "auto" and have_p):
        th.require(["p_static", "p_total"], needed_by="air data from pressures")
        ad = air_data(th["p_static"], th["p_total"], th["T_total"] if "T_total" in th else None,
                      recovery=options.temperature_recovery, delta_T=options.delta_T)
        if "T_total" not in th:
            notes.append(f"no T_total: ISA{options.delta_T:+g} K temperature used for V")
        src = "p_static, p_total" + (", T_total" if "T_total" in th else "")
        src_of["air data"] = src
    else:
        th.require(["V"], needed_by="air data (record p_static and p_total, or V)")
        if "h" in th:
            h = th["h"]
            src_of["h"] = CHANNEL
        elif "p_static" in th:
            from ..atmosphere import pressure_altitude

            h = pressure_altitude(th["p_static"])
            src_of["h"] = "pressure altitude of p_static"
        elif "h" in consts:
            h = np.full(th.n, float(consts["h"]))
            src_of["h"] = CONSTANT
            notes.append(f"no altitude channel: pressure altitude 'h' is the constant {float(consts['h']):.6g} m "
                         "(maneuver loading) at every sample")
        elif "rho" in th or "rho" in consts:
            from ..atmosphere import density_altitude

            rho, rsrc = (np.asarray(th["rho"], float), CHANNEL) if "rho" in th else (
                np.full(th.n, float(consts["rho"])), CONSTANT)
            try:
                levels = {float(r): density_altitude(float(r), options.delta_T) for r in np.unique(rho)}
            except ValueError as exc:
                raise DataError(f"air density 'rho' ({rsrc}): {exc}") from None
            h = np.array([levels[float(r)] for r in rho])
            src_of["h"] = f"ISA density altitude of rho ({rsrc})"
            notes.append(f"no altitude channel: 'h' is the ISA{options.delta_T:+g} K density altitude of the air "
                         f"density rho ({rsrc}, {float(np.mean(rho)):.6g} kg/m^3 mean), so q̄ = ½ρV² with it")
        else:
            th.require(["h"], needed_by=ALTITUDE_STEP)
        T = None
        if "T_static" in th:
            T = th["T_static"]
        elif "T_total" in th:
            from ..atmosphere import static_temperature

            a_guess = np.sqrt(1.4 * 287.05287 * th["T_total"])
            T = static_temperature(th["T_total"], th["V"] / a_guess, options.temperature_recovery)
        ad = air_data_from_airspeed(th["V"], h, T, options.delta_T)
        src = "V, h"
        src_of["air data"] = src
        out = {"T_static": _ch(ad.T, "K", source=src), "rho": _ch(ad.rho, "kg/m**3", source=src)}
        for k, unit in (("h", "m"), ("mach", "1"), ("qbar", "Pa")):
            if k not in th:
                out[k] = _ch(getattr(ad, k), unit, source="constant" if k == "h" and src_of["h"] == CONSTANT else src)
        return out
    return {"h": _ch(ad.h, "m", source=src), "mach": _ch(ad.mach, "1", source=src), "T_static": _ch(ad.T, "K", source=src),
            "V": _ch(ad.V, "m/s", source=src), "rho": _ch(ad.rho, "kg/m**3", source=src), "qbar": _ch(ad.qbar, "Pa", source=src)}


def flow_angle_channels(
    th: TimeHistory, aircraft: Aircraft, cg: np.ndarray, *, alpha_vane: np.ndarray | None = None,
    beta_vane: np.ndarray | None = None, V: np.ndarray | None = None, omega: np.ndarray | None = None,
    stage: str = STAGE, notes: list[str] | None = None,
) -> dict[str, Channel]:
    """α, β at the CG from the vanes (position-corrected); recorded α, β are kept if no vanes.

    A longitudinal-only record (:mod:`aerofit.preprocess.axes`) has no β: the α-vane correction
    takes ``β = 0`` and ``p = r = 0``, and only α is made.
    """
    out: dict[str, Channel] = {}
    lon = longitudinal_only(th)
    av = alpha_vane if alpha_vane is not None else (th["alpha_vane"] if "alpha_vane" in th else None)
    bv = beta_vane if beta_vane is not None else (th["beta_vane"] if "beta_vane" in th else None)
    if av is None and bv is None:
        th.require(["alpha"] if lon else ["alpha", "beta"],
                   needed_by="flow angles (record alpha_vane/beta_vane or alpha/beta)")
        return out
    VV = th["V"] if V is None else V
    om = body_rates(th) if omega is None else omega
    a_in = av if av is not None else th["alpha"]
    b_in = bv if bv is not None else (np.zeros(th.n) if lon else th["beta"])
    ra = sensor_offset(aircraft, "alpha_vane", cg, notes) if av is not None else np.zeros_like(cg)
    rb = sensor_offset(aircraft, "beta_vane", cg, notes) if bv is not None else np.zeros_like(cg)
    a, b = vanes_to_cg(VV, a_in, b_in, om, ra, rb)
    if av is not None:
        out["alpha"] = _ch(a, "rad", stage, source="alpha_vane at CG")
    if bv is not None:
        out["beta"] = _ch(b, "rad", stage, source="beta_vane at CG")
    return out


def stability_channels(th: TimeHistory, aircraft: Aircraft, derivative: DerivMethod = "spectral",
                       cutoff: float | None = None, stage: str = STAGE) -> dict[str, Channel]:
    """α̇, β̇, p_s, r_s and the nondimensional rates from p, q, r, V, α, β.

    A longitudinal-only record (:mod:`aerofit.preprocess.axes`): α̇, ``qhat`` and ``adothat``
    only (the others are made of the lateral states).
    """
    if longitudinal_only(th):
        th.require(["q", "V", "alpha"], needed_by="stability-axis quantities")
        ad = smooth_derivative(th["alpha"], th.dt, derivative, cutoff=cutoff)
        k_lon = aircraft.geometry.cbar / (2.0 * np.asarray(th["V"], dtype=float))
        return {"alpha_dot": _ch(ad, "rad/s", stage), "qhat": _ch(th["q"] * k_lon, "1", stage),
                "adothat": _ch(ad * k_lon, "1", stage)}
    th.require(["p", "q", "r", "V", "alpha", "beta"], needed_by="stability-axis quantities")
    ad = smooth_derivative(th["alpha"], th.dt, derivative, cutoff=cutoff)
    bd = smooth_derivative(th["beta"], th.dt, derivative, cutoff=cutoff)
    g = aircraft.geometry
    sq = stability_quantities(th["p"], th["q"], th["r"], th["V"], th["alpha"], g.b, g.cbar, ad, bd)
    out = {"alpha_dot": _ch(ad, "rad/s", stage), "beta_dot": _ch(bd, "rad/s", stage)}
    for k, v in sq.items():
        out[k] = _ch(v, "rad/s" if k in ("p_s", "r_s") else "1", stage)
    return out


def preprocess_inputs_missing(th: TimeHistory, options: PreprocessOptions | None = None,
                              constants: Mapping[str, float] | None = None) -> Missing:
    """Every input :func:`preprocess` needs that neither a channel, a constant nor the aircraft gives,
    with the step that needs it (in the order of the steps).  A longitudinal-only record
    (:mod:`aerofit.preprocess.axes`) needs no lateral channel."""
    opt = options or PreprocessOptions()
    lon = longitudinal_only(th)
    consts = constants or {}
    miss: Missing = []
    if opt.air_data == "pressures" or (opt.air_data == "auto" and "p_static" in th and "p_total" in th):
        miss += [(c, "air data from pressures") for c in ("p_static", "p_total") if c not in th]
    else:
        if "V" not in th:
            miss.append(("V", "air data (record p_static and p_total, or V)"))
        if "h" not in th and "p_static" not in th and "h" not in consts and "rho" not in th and "rho" not in consts:
            miss.append(("h", ALTITUDE_STEP))
    miss += mass_inputs_missing(th, consts)
    miss += [(c, "preprocess (angular rates)") for c in (("q",) if lon else ("p", "q", "r")) if c not in th]
    miss += [(c, "accelerometers") for c in (("ax", "az") if lon else ("ax", "ay", "az")) if c not in th]
    miss += [(angle, "flow angles (record alpha_vane/beta_vane or alpha/beta)")
             for angle in (("alpha",) if lon else ("alpha", "beta")) if angle not in th and f"{angle}_vane" not in th]
    return miss


def _mass_note(sources: Mapping[str, str]) -> str | None:
    """A note when the mass properties are not all recorded, nor all the aircraft's model at the recorded fuel."""
    mass = {k: sources[k] for k in MASS_CHANNELS}
    kinds = set(mass.values())
    if len(kinds) == 1 and "constant" not in next(iter(kinds)):
        return None
    return "mass properties: " + group_sources({k: "constant (maneuver loading)" if v == CONSTANT else v
                                                for k, v in mass.items()})


def preprocess(data: Maneuver | TimeHistory | ImportedFile, aircraft: Aircraft | None = None,
               options: PreprocessOptions | None = None) -> PreprocessResult:
    """Run the preprocessing stage on one maneuver (see module docstring).

    *data* is a Maneuver, a TimeHistory, or what :func:`aerofit.store.importers.read_file`
    returns (an ImportedFile, taken as the Maneuver of its metadata and data; ``aerofit.read_maneuver``
    gives the Maneuver directly).

    Raises
    ------
    SchemaError
        *aircraft* is not given (or is not an Aircraft), or *data* is none of the three.
    ChannelError
        Inputs the steps need are missing: one error names each of them and the step that needs it
        (:func:`preprocess_inputs_missing`; inputs come from channels, then the maneuver's constants
        ``meta.loading``, then the aircraft: :mod:`aerofit.preprocess.inputs`).
    DataError
        ``long_gaps="error"`` and a gap is longer than ``max_gap``.
    """
    data, aircraft = _as_record(data, aircraft)
    opt = options or PreprocessOptions()
    th = data.data if isinstance(data, Maneuver) else data
    constants = constants_of(data)
    missing = preprocess_inputs_missing(th, opt, constants)
    if missing:
        raise missing_inputs(missing, th, where=th.name or "time history")
    notes: list[str] = []
    sources: dict[str, str] = {}

    th = _unwrap_angles(th, opt.unwrap, STAGE)
    th, report = repair_dropouts(th, max_gap=opt.max_gap, method=opt.interpolation, sentinels=opt.sentinels,
                                 spike_window=opt.spike_window, spike_threshold=opt.spike_threshold)
    if report.unrepaired:
        if opt.long_gaps == "error":
            g = report.unrepaired[0]
            raise DataError(f"{th.name or 'maneuver'}: channel {g.channel!r} has a {g.duration:.3f} s gap at t={g.t_start:.3f} s "
                            f"(rows {g.start}-{g.stop - 1}), longer than max_gap={opt.max_gap} s")
        notes.append(f"{len(report.unrepaired)} gap(s) longer than {opt.max_gap} s left flagged")
    jitter = grid_jitter(th.t)
    if opt.rate is not None or not is_uniform(th.t):
        th = resample(th, opt.rate, method=opt.resample_method)
        notes.append(f"resampled to {1 / th.dt:.4g} Hz")
    elif jitter > UNIFORM_EXACT:
        th = snap_to_grid(th)
        notes.append(f"time stamps moved onto the uniform {1 / th.dt:.6g} Hz grid (interval jitter up to "
                     f"{jitter:.2g} of the interval, below the {RESAMPLE_ABOVE:g} that resamples)")
    th = apply_time_shifts(th, opt.time_shifts, STAGE)
    skews: dict[str, SkewEstimate] = {}
    for name in opt.estimate_skew:
        if name not in ("phi", "theta", "psi"):
            raise SchemaError(f"estimate_skew supports the attitude channels phi, theta, psi; got {name!r}")
        ref = kinematic_attitude(th)[name]
        est = estimate_time_skew(th.t, ref, th[name], opt.max_skew, drift=True)
        th = shift_channel(th, name, est.tau, STAGE)
        skews[name] = est

    new: dict[str, Channel] = {}
    new.update(air_data_channels(th, opt, notes, constants, sources))
    th = th.with_channels(new)

    mp = weight_and_balance(th, aircraft, constants, sources)
    if "fuel_mass" in th and aircraft.mass.tanks and any(sources.get(c) not in (CHANNEL, CONSTANT)
                                                          for c in MASS_CHANNELS):
        over = float(np.nanmax(th["fuel_mass"])) - aircraft.mass.fuel_capacity
        if over > 0:
            notes.append(f"fuel_mass reads up to {over:.3g} kg above the tanks' capacity "
                         f"({aircraft.mass.fuel_capacity:.6g} kg): taken as full tanks there (a gauge's noise)")
    if not all(c in th for c in MASS_CHANNELS):
        th = th.with_channels(mass_channels(mp, sources=sources))
    mass_note = _mass_note(sources)
    if mass_note:
        notes.append(mass_note)
    if all(c in th for c in THRUST_CHANNELS):
        sources["thrust"] = "channels"
    else:  # recorded components stay as they are; only the missing ones (and h_engine) are added
        tl = thrust_loads(th, aircraft, mp.cg)
        th = th.with_channels({k: c for k, c in tl.channels().items() if k not in th})
        sources["thrust"] = tl.source
        notes.extend(tl.notes)

    lon = longitudinal_only(th)
    if lon:  # the lateral states are taken as zero: said in the notes and the sources
        notes.append(zero_states_note("accelerometer transfer IMU→CG, vane position correction",
                                      f"lateral channels not made: {', '.join(LATERAL_DERIVED)}"))
        sources["lateral states"] = f"{', '.join(ZERO_STATES)}: {ZERO_SOURCE}"
        th.require(["q"], needed_by="preprocess (angular rates)")
        if "qdot" not in th:
            th = th.with_channels({"qdot": _ch(angular_accelerations(th, opt.derivative, opt.cutoff)[:, 1],
                                               "rad/s**2")})
    else:
        th.require(["p", "q", "r"], needed_by="preprocess (angular rates)")
    if not lon and not all(c in th for c in ("pdot", "qdot", "rdot")):
        wd = angular_accelerations(th, opt.derivative, opt.cutoff)
        th = th.with_channels({c: _ch(wd[:, i], "rad/s**2") for i, c in enumerate(("pdot", "qdot", "rdot"))})
    a_cg, moved = accelerations_at_cg(th, aircraft, mp.cg, accel_at=opt.accel_at, notes=notes)
    if moved:
        th = th.with_channels({c: _ch(a_cg[:, i], "m/s**2", source=AT_CG) for i, c in enumerate(("ax", "ay", "az"))
                               if not (lon and c == "ay")})
    th = th.with_channels(flow_angle_channels(th, aircraft, mp.cg, notes=notes))
    th = th.with_channels(stability_channels(th, aircraft, opt.derivative, opt.cutoff))

    if opt.long_gaps == "split" and report.unrepaired:
        segments = tuple(split_at_gaps(th, min_duration=opt.min_segment))
        if not segments:
            raise DataError(f"{th.name or 'maneuver'}: no piece of at least {opt.min_segment} s is free of long gaps")
    else:
        segments = (th,)
    for n in notes:
        log.info("%s: %s", th.name or "maneuver", n)
    return PreprocessResult(th, segments, report, skews, tuple(notes), sources)


def _as_record(data: Any, aircraft: Any) -> tuple[Maneuver | TimeHistory, Aircraft]:
    """*data* and *aircraft* as preprocess takes them; a clear error for a missing aircraft or a record
    of another kind."""
    from ..records import ImportedFile

    if isinstance(data, ImportedFile):
        data = Maneuver(data.meta, data.data)
    if not isinstance(data, Maneuver | TimeHistory):
        raise SchemaError(f"preprocess: 'data' must be a Maneuver, a TimeHistory or an ImportedFile "
                          f"(aerofit.read_maneuver(path, mapping) reads a file into a Maneuver), got {type(data).__name__}")
    if aircraft is None:
        raise SchemaError("preprocess needs the aircraft (argument 'aircraft', the second): "
                          "preprocess(maneuver, Aircraft.from_toml('aircraft.toml'))")
    if not isinstance(aircraft, Aircraft):
        raise SchemaError(f"preprocess: 'aircraft' must be an Aircraft (Aircraft.from_toml('aircraft.toml')), "
                          f"got {type(aircraft).__name__}")
    return data, aircraft


def mass_properties_of(th: TimeHistory) -> MassProperties:
    """Mass properties from the mass channels of a preprocessed history."""
    th.require(list(MASS_CHANNELS), needed_by="mass properties")
    return MassProperties(np.array(th["mass"]), np.column_stack([th["x_cg"], th["y_cg"], th["z_cg"]]),
                          np.array(th["Ixx"]), np.array(th["Iyy"]), np.array(th["Izz"]), np.array(th["Ixz"]))
