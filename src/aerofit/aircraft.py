"""Aircraft definition loaded from TOML (format: docs/FORMATS.md).

Geometry, mass-properties model (empty aircraft plus fuel tanks), engines with a thrust
table in N1, Mach and altitude, sensor locations, control limits and the aileron/spoiler
interconnect.  Numbers in the file are SI unless given as ``{ value = 598, unit = "ft^2" }``;
angles given in a table with ``unit = "deg"`` convert to radians.  Positions are body-axis
coordinates [m] (x forward, y right, z down) from the aircraft's body datum.

Unknown keys are errors naming the key and the file.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from .errors import SchemaError, suggest
from .units import to_si

Vec3 = tuple[float, float, float]


def _check_keys(d: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for k in d:
        if k not in allowed:
            raise SchemaError(f"unknown key {k!r} in {where}{suggest(k, allowed)}; allowed: {sorted(allowed)}")


def _require(d: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in d:
        raise SchemaError(f"missing key {key!r} in {where}")
    return d[key]


def _quantity(v: Any, expect: str, where: str) -> float:
    """A scalar given as a number (SI) or ``{value, unit}``."""
    if isinstance(v, Mapping):
        _check_keys(v, {"value", "unit"}, where)
        return float(to_si(float(_require(v, "value", where)), str(_require(v, "unit", where)), expect=expect))
    try:
        return float(v)
    except (TypeError, ValueError):
        raise SchemaError(f"{where} must be a number or {{value, unit}}, got {v!r}") from None


def _vec3(v: Any, where: str, unit: str = "m") -> Vec3:
    if isinstance(v, Mapping):
        _check_keys(v, {"value", "unit"}, where)
        unit = str(_require(v, "unit", where))
        v = _require(v, "value", where)
    arr = np.asarray(v, dtype=float)
    if arr.shape != (3,):
        raise SchemaError(f"{where} must be a 3-vector [x, y, z], got {v!r}")
    si = to_si(arr, unit, expect="m")
    return (float(si[0]), float(si[1]), float(si[2]))


def _positive(x: float, where: str, what: str) -> float:
    """*x* when finite and > 0, else a SchemaError naming the file and key."""
    if not (np.isfinite(x) and x > 0.0):
        raise SchemaError(f"{where} must be a positive {what}, got {x!r}")
    return x


def _check_inertia(Ixx: float, Iyy: float, Izz: float, Ixz: float, where: str) -> None:
    """The inertia tensor of a rigid body: positive moments, each no greater than the sum of the
    other two (the triangle inequalities, equality for a flat body), and Ixz² < Ixx·Izz (positive
    definite: otherwise the rate equations divide by zero or flip sign)."""
    for name, v in (("Ixx", Ixx), ("Iyy", Iyy), ("Izz", Izz)):
        _positive(v, f"{where} {name}", "moment of inertia [kg m²]")
    if not np.isfinite(Ixz):
        raise SchemaError(f"{where} Ixz must be a finite product of inertia [kg m²], got {Ixz!r}")
    tol = 1e-9 * (Ixx + Iyy + Izz)  # unit conversion rounding of a flat body's equality
    for a, b, c in (("Ixx", "Iyy", "Izz"), ("Iyy", "Izz", "Ixx"), ("Izz", "Ixx", "Iyy")):
        va, vb, vc = (dict(Ixx=Ixx, Iyy=Iyy, Izz=Izz)[k] for k in (a, b, c))
        if va + vb < vc - tol:
            raise SchemaError(f"{where} {c} = {vc:g} exceeds {a} + {b} = {va + vb:g}: the moments of inertia of a "
                              f"body must satisfy the triangle inequalities ({a} + {b} >= {c} and the like)")
    if Ixz * Ixz >= Ixx * Izz:
        raise SchemaError(f"{where} Ixz = {Ixz:g}: expected Ixz² < Ixx·Izz = {Ixx * Izz:g} (a positive definite "
                          "inertia tensor)")


@dataclass(frozen=True)
class Geometry:
    """Reference geometry: S [m²], b [m], c̄ [m], aerodynamic reference point [m]."""

    S: float
    b: float
    cbar: float
    ref_point: Vec3


@dataclass(frozen=True)
class Tank:
    name: str
    capacity: float  # [kg]
    position: Vec3  # [m]


@dataclass(frozen=True)
class PointMass:
    """A payload item (crew, passengers, ballast, instrumentation) as a point mass."""

    name: str
    mass: float  # [kg]
    position: Vec3  # [m]


def _placed_masses(m: Mapping[str, Any], key: str, amount: str, default: str, mw: str
                   ) -> list[tuple[str, float, Vec3]]:
    """``[mass] tanks`` / ``payload``: (name, mass [kg], position [m]) of each item, checked."""
    out = []
    for i, item in enumerate(m.get(key, [])):
        w = f"{mw} {key}[{i}]"
        _check_keys(item, {"name", amount, "position"}, w)
        value = _quantity(_require(item, amount, w), "kg", f"{w} {amount}")
        if not (np.isfinite(value) and value >= 0.0):
            raise SchemaError(f"{w} {amount} must be a mass >= 0 [kg], got {value!r}")
        out.append((str(item.get("name", f"{default}{i}")), value, _vec3(_require(item, "position", w), f"{w} position")))
    return out


def with_point_masses(empty_mass: float, empty_cg: Vec3, inertia: tuple[float, float, float, float],
                      items: tuple[PointMass, ...]) -> tuple[float, Vec3, tuple[float, float, float, float]]:
    """(mass, CG, (Ixx, Iyy, Izz, Ixz)) of the empty aircraft plus point masses, about the new CG
    (parallel-axis theorem; Ixz = ∫ x z dm as everywhere in aerofit).  Without items, the inputs
    exactly (no rounding of the CG by a mass ratio)."""
    if not items:
        Ixx, Iyy, Izz, Ixz = (float(x) for x in inertia)
        return float(empty_mass), (float(empty_cg[0]), float(empty_cg[1]), float(empty_cg[2])), (Ixx, Iyy, Izz, Ixz)
    m = empty_mass + sum(p.mass for p in items)
    r0 = np.asarray(empty_cg, float)
    cg = (empty_mass * r0 + sum((p.mass * np.asarray(p.position, float) for p in items), np.zeros(3))) / m
    Ixx, Iyy, Izz, Ixz = inertia
    for mass, r in [(empty_mass, r0), *[(p.mass, np.asarray(p.position, float)) for p in items]]:
        d = r - cg
        Ixx += mass * (d[1] ** 2 + d[2] ** 2)
        Iyy += mass * (d[0] ** 2 + d[2] ** 2)
        Izz += mass * (d[0] ** 2 + d[1] ** 2)
        Ixz += mass * d[0] * d[2]
    return float(m), (float(cg[0]), float(cg[1]), float(cg[2])), (float(Ixx), float(Iyy), float(Izz), float(Ixz))


@dataclass(frozen=True)
class MassProperties:
    """Mass [kg], CG [m] and inertia tensor components [kg m²] (body axes about the CG)."""

    mass: np.ndarray | float
    cg: np.ndarray  # (..., 3)
    Ixx: np.ndarray | float
    Iyy: np.ndarray | float
    Izz: np.ndarray | float
    Ixz: np.ndarray | float


#: Fuel readings up to this fraction above the tanks' capacity are taken as full tanks (a gauge's
#: noise on full tanks); more is an error.
FUEL_GAUGE_TOLERANCE = 0.02


@dataclass(frozen=True)
class MassModel:
    """Empty aircraft plus fuel tanks (point masses), fuel distributed in tank order by share.

    Fuel is split across tanks in proportion to capacity (a simple, documented schedule);
    tank fuel is a point mass at the tank position, added by the parallel-axis theorem.  From an
    aircraft file with ``payload`` items, ``empty_mass``, ``empty_cg`` and the inertias are the
    zero-fuel aircraft's: the empty one plus those point masses (:func:`with_point_masses`).
    """

    empty_mass: float
    empty_cg: Vec3
    Ixx: float
    Iyy: float
    Izz: float
    Ixz: float
    tanks: tuple[Tank, ...] = ()
    # the payload items already in empty_mass/empty_cg/inertia (the zero-fuel aircraft), kept to say so
    payload: tuple[PointMass, ...] = ()

    @property
    def fuel_capacity(self) -> float:
        return float(sum(t.capacity for t in self.tanks))

    def properties(self, fuel_mass: np.ndarray | float) -> MassProperties:
        """Mass properties for *fuel_mass* [kg] on board (vectorized).

        A reading up to :data:`FUEL_GAUGE_TOLERANCE` above the tanks' capacity is a gauge's noise
        on full tanks and is taken as full; more is an error naming both.
        """
        fuel = np.asarray(fuel_mass, dtype=float)
        cap = self.fuel_capacity
        if self.tanks and np.any(fuel > cap * (1 + FUEL_GAUGE_TOLERANCE)):
            raise SchemaError(f"fuel mass {float(np.max(fuel)):.1f} kg exceeds tank capacity {cap:.1f} kg by more "
                              f"than a gauge's error ({FUEL_GAUGE_TOLERANCE:.0%})")
        if self.tanks:
            fuel = np.minimum(fuel, cap)
        m = self.empty_mass + fuel
        r0 = np.asarray(self.empty_cg)
        moment = self.empty_mass * r0 + np.zeros(fuel.shape + (3,))
        parts = []
        for tk in self.tanks:
            mt = fuel * (tk.capacity / cap) if cap > 0 else fuel * 0.0
            rt = np.asarray(tk.position)
            moment = moment + mt[..., None] * rt
            parts.append((mt, rt))
        cg = moment / m[..., None]
        # inertia about the new CG: empty inertia shifted + tank point masses
        d0 = r0 - cg
        Ixx = self.Ixx + self.empty_mass * (d0[..., 1] ** 2 + d0[..., 2] ** 2)
        Iyy = self.Iyy + self.empty_mass * (d0[..., 0] ** 2 + d0[..., 2] ** 2)
        Izz = self.Izz + self.empty_mass * (d0[..., 0] ** 2 + d0[..., 1] ** 2)
        Ixz = self.Ixz + self.empty_mass * (d0[..., 0] * d0[..., 2])
        for mt, rt in parts:
            d = rt - cg
            Ixx = Ixx + mt * (d[..., 1] ** 2 + d[..., 2] ** 2)
            Iyy = Iyy + mt * (d[..., 0] ** 2 + d[..., 2] ** 2)
            Izz = Izz + mt * (d[..., 0] ** 2 + d[..., 1] ** 2)
            Ixz = Ixz + mt * (d[..., 0] * d[..., 2])
        # Ixz sign: aerofit uses the product of inertia Ixz = ∫ x z dm (positive for a nose-down
        # principal axis), the sign the rigid-body equations of aerofit.sim.eom use.
        return MassProperties(m, cg, Ixx, Iyy, Izz, Ixz)


@dataclass(frozen=True)
class ThrustTable:
    """Installed thrust per engine [N] on a grid of N1 [%], Mach, pressure altitude [m]."""

    n1: np.ndarray
    mach: np.ndarray
    altitude: np.ndarray
    thrust: np.ndarray  # shape (len(n1), len(mach), len(altitude))

    def __post_init__(self) -> None:
        shape = (len(self.n1), len(self.mach), len(self.altitude))
        if self.thrust.shape != shape:
            raise SchemaError(f"thrust table has shape {self.thrust.shape}, expected {shape} (n1, mach, altitude)")
        object.__setattr__(
            self,
            "_interp",
            RegularGridInterpolator((self.n1, self.mach, self.altitude), self.thrust, bounds_error=False, fill_value=None),
        )

    def __call__(self, n1: np.ndarray, mach: np.ndarray, altitude: np.ndarray) -> np.ndarray:
        n1, mach, altitude = np.broadcast_arrays(np.asarray(n1, float), np.asarray(mach, float), np.asarray(altitude, float))
        pts = np.stack(
            [np.clip(n1, self.n1[0], self.n1[-1]), np.clip(mach, self.mach[0], self.mach[-1]),
             np.clip(altitude, self.altitude[0], self.altitude[-1])], axis=-1,
        )
        return np.asarray(self._interp(pts))  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Engine:
    name: str
    position: Vec3  # thrust point [m]
    n1_channel: str  # e.g. "n1_left"
    thrust_angle: float = 0.0  # thrust line pitch relative to body x, nose up positive [rad]
    spool_momentum_100: float = 0.0  # engine angular momentum at 100 % N1 along +x_body [kg m²/s]


@dataclass(frozen=True)
class ControlLimit:
    min: float
    max: float
    rate: float = float("inf")  # [rad/s] (or 1/s for gear)


@dataclass(frozen=True)
class Interconnect:
    """Aileron→spoiler interconnect: dsp = gain·sign(da)·max(|da| − deadband, 0), limited.

    dsp is signed like δa: positive raises the right-wing spoiler (rolls right).
    """

    gain: float = 0.0
    deadband: float = 0.0  # [rad]
    max_deflection: float = 0.0  # [rad]

    def spoiler(self, da: np.ndarray) -> np.ndarray:
        da = np.asarray(da, dtype=float)
        raw = self.gain * np.sign(da) * np.maximum(np.abs(da) - self.deadband, 0.0)
        return np.clip(raw, -self.max_deflection, self.max_deflection)


@dataclass(frozen=True)
class Envelope:
    """States a simulation must stay within; leaving it marks a trajectory diverged."""

    alpha: tuple[float, float] = (-0.5, 0.8)  # [rad]
    beta: tuple[float, float] = (-0.5, 0.5)
    V: tuple[float, float] = (20.0, 400.0)  # [m/s]
    h: tuple[float, float] = (-500.0, 20000.0)  # [m]
    rate: float = 3.0  # max |p|,|q|,|r| [rad/s]


@dataclass(frozen=True)
class Aircraft:
    """Everything aerofit needs to know about an airframe."""

    name: str
    geometry: Geometry
    mass: MassModel
    engines: tuple[Engine, ...]
    thrust_table: ThrustTable | None
    sensors: dict[str, Vec3]
    controls: dict[str, ControlLimit]
    interconnect: Interconnect
    envelope: Envelope = field(default_factory=Envelope)
    source: str = ""
    notes: str = ""

    def sensor(self, name: str) -> Vec3:
        try:
            return self.sensors[name]
        except KeyError:
            raise SchemaError(
                f"aircraft {self.name!r} has no sensor location {name!r}{suggest(name, self.sensors)}"
            ) from None

    @classmethod
    def from_toml(cls, path: str | Path) -> Aircraft:
        from .tomlfile import load_toml

        path = Path(path)
        return cls.from_dict(load_toml(path, "aircraft file"), where=str(path), base_dir=path.parent)

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], where: str = "aircraft", base_dir: Path | None = None) -> Aircraft:
        _check_keys(doc, {"name", "notes", "geometry", "mass", "engines", "thrust_table", "sensors",
                          "controls", "interconnect", "envelope"}, where)
        g = _require(doc, "geometry", where)
        gw = f"{where} [geometry]"
        _check_keys(g, {"S", "b", "cbar", "ref_point"}, gw)
        geometry = Geometry(
            S=_positive(_quantity(_require(g, "S", gw), "m**2", f"{gw} S"), f"{gw} S", "reference area [m²]"),
            b=_positive(_quantity(_require(g, "b", gw), "m", f"{gw} b"), f"{gw} b", "span [m]"),
            cbar=_positive(_quantity(_require(g, "cbar", gw), "m", f"{gw} cbar"), f"{gw} cbar", "mean chord [m]"),
            ref_point=_vec3(_require(g, "ref_point", gw), f"{gw} ref_point"),
        )
        m = _require(doc, "mass", where)
        mw = f"{where} [mass]"
        _check_keys(m, {"empty_mass", "empty_cg", "Ixx", "Iyy", "Izz", "Ixz", "tanks", "payload"}, mw)
        tanks = [Tank(*item) for item in _placed_masses(m, "tanks", "capacity", "tank", mw)]
        payload = [PointMass(*item) for item in _placed_masses(m, "payload", "mass", "item", mw)]
        empty = _positive(_quantity(_require(m, "empty_mass", mw), "kg", f"{mw} empty_mass"), f"{mw} empty_mass",
                          "mass [kg]")
        empty_cg = _vec3(_require(m, "empty_cg", mw), f"{mw} empty_cg")
        inertia = (_quantity(_require(m, "Ixx", mw), "kg*m**2", f"{mw} Ixx"),
                   _quantity(_require(m, "Iyy", mw), "kg*m**2", f"{mw} Iyy"),
                   _quantity(_require(m, "Izz", mw), "kg*m**2", f"{mw} Izz"),
                   _quantity(m.get("Ixz", 0.0), "kg*m**2", f"{mw} Ixz"))
        _check_inertia(*inertia, mw)
        # the payload's point masses join the empty aircraft: the mass model's zero-fuel state
        zf_mass, zf_cg, zf_inertia = with_point_masses(empty, empty_cg, inertia, tuple(payload))
        mass = MassModel(empty_mass=zf_mass, empty_cg=zf_cg, Ixx=zf_inertia[0], Iyy=zf_inertia[1], Izz=zf_inertia[2],
                         Ixz=zf_inertia[3], tanks=tuple(tanks), payload=tuple(payload))
        engines = []
        for i, e in enumerate(doc.get("engines", [])):
            ew = f"{where} engines[{i}]"
            _check_keys(e, {"name", "position", "n1_channel", "thrust_angle_deg", "spool_momentum_100"}, ew)
            engines.append(Engine(
                name=str(e.get("name", f"engine{i}")),
                position=_vec3(_require(e, "position", ew), f"{ew} position"),
                n1_channel=str(e.get("n1_channel", f"n1_{i}")),
                thrust_angle=float(np.deg2rad(float(e.get("thrust_angle_deg", 0.0)))),
                spool_momentum_100=float(e.get("spool_momentum_100", 0.0)),
            ))
        table = None
        if "thrust_table" in doc:
            tt = doc["thrust_table"]
            tw = f"{where} [thrust_table]"
            _check_keys(tt, {"n1", "mach", "altitude", "altitude_unit", "thrust", "thrust_unit", "file"}, tw)
            if "file" in tt:
                fpath = (base_dir or Path(".")) / str(tt["file"])
                try:
                    with fpath.open("rb") as fh:
                        tt = {**tomllib.load(fh), **{k: v for k, v in tt.items() if k != "file"}}
                except (OSError, tomllib.TOMLDecodeError) as exc:
                    raise SchemaError(f"{tw}: cannot read thrust table file {fpath}: {exc}") from None
            try:
                table = ThrustTable(
                    n1=np.asarray(_require(tt, "n1", tw), float),
                    mach=np.asarray(_require(tt, "mach", tw), float),
                    altitude=to_si(np.asarray(_require(tt, "altitude", tw), float), str(tt.get("altitude_unit", "m")),
                                   expect="m"),
                    thrust=to_si(np.asarray(_require(tt, "thrust", tw), float), str(tt.get("thrust_unit", "N")), expect="N"),
                )
            except ValueError as exc:
                if isinstance(exc, SchemaError):
                    raise
                raise SchemaError(f"{tw}: {exc}") from None
        sensors = {str(k): _vec3(v, f"{where} [sensors] {k}") for k, v in doc.get("sensors", {}).items()}
        controls: dict[str, ControlLimit] = {}
        for k, c in doc.get("controls", {}).items():
            cw = f"{where} [controls] {k}"
            _check_keys(c, {"min", "max", "rate", "unit"}, cw)
            unit = str(c.get("unit", "rad"))
            exp = "1" if unit in ("1", "") else "rad"
            lo = float(to_si(float(_require(c, "min", cw)), unit, expect=exp))
            hi = float(to_si(float(_require(c, "max", cw)), unit, expect=exp))
            if lo >= hi:
                raise SchemaError(f"{cw}: min {lo} must be below max {hi}")
            rate = float(to_si(float(c["rate"]), unit, expect=exp)) if "rate" in c else float("inf")
            controls[str(k)] = ControlLimit(lo, hi, rate)
        ic = doc.get("interconnect", {})
        iw = f"{where} [interconnect]"
        _check_keys(ic, {"gain", "deadband_deg", "max_deflection_deg"}, iw)
        interconnect = Interconnect(
            gain=float(ic.get("gain", 0.0)),
            deadband=float(np.deg2rad(float(ic.get("deadband_deg", 0.0)))),
            max_deflection=float(np.deg2rad(float(ic.get("max_deflection_deg", 0.0)))),
        )
        env = doc.get("envelope", {})
        ew = f"{where} [envelope]"
        _check_keys(env, {"alpha_deg", "beta_deg", "V", "h", "rate_deg_s"}, ew)
        d = Envelope()
        envelope = Envelope(
            alpha=tuple(np.deg2rad(env["alpha_deg"])) if "alpha_deg" in env else d.alpha,  # type: ignore[arg-type]
            beta=tuple(np.deg2rad(env["beta_deg"])) if "beta_deg" in env else d.beta,  # type: ignore[arg-type]
            V=tuple(env.get("V", d.V)),  # type: ignore[arg-type]
            h=tuple(env.get("h", d.h)),  # type: ignore[arg-type]
            rate=float(np.deg2rad(env["rate_deg_s"])) if "rate_deg_s" in env else d.rate,
        )
        return cls(
            name=str(_require(doc, "name", where)),
            geometry=geometry, mass=mass, engines=tuple(engines), thrust_table=table,
            sensors=sensors, controls=controls, interconnect=interconnect, envelope=envelope,
            source=where, notes=str(doc.get("notes", "")),
        )

    def thrust(self, n1: Mapping[str, np.ndarray], mach: np.ndarray, altitude: np.ndarray) -> list[np.ndarray]:
        """Thrust [N] of each engine from its N1 channel, Mach and pressure altitude."""
        if self.thrust_table is None:
            raise SchemaError(f"aircraft {self.name!r} has no thrust table; supply a thrust channel")
        return [self.thrust_table(n1[e.n1_channel], mach, altitude) for e in self.engines]
