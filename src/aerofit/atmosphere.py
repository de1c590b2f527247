"""International Standard Atmosphere (U.S. Standard Atmosphere 1976), 0-86 km geopotential.

All inputs and outputs SI.  Altitudes are geopotential pressure altitudes [m] (the flight-test
convention: pressure altitude from static pressure).  Vectorized over NumPy arrays.

References
----------
U.S. Standard Atmosphere, 1976, NOAA/NASA/USAF, Table 4 (layer base values).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

R_AIR = 287.05287  # specific gas constant of dry air [J/(kg K)], 1976 standard (R*/M0)
GAMMA = 1.4
G0 = 9.80665  # [m/s^2]
T0 = 288.15  # [K]
P0 = 101325.0  # [Pa]
RHO0 = P0 / (R_AIR * T0)  # 1.225 [kg/m^3]
A0 = float(np.sqrt(GAMMA * R_AIR * T0))  # 340.294 [m/s]

# Layer base geopotential altitude [m], lapse rate [K/m].
_H_BASE = np.array([0.0, 11000.0, 20000.0, 32000.0, 47000.0, 51000.0, 71000.0, 84852.0])
_LAPSE = np.array([-0.0065, 0.0, 0.0010, 0.0028, 0.0, -0.0028, -0.0020, 0.0])


def _layer_bases() -> tuple[np.ndarray, np.ndarray]:
    t = [T0]
    p = [P0]
    for i in range(len(_H_BASE) - 1):
        dh = _H_BASE[i + 1] - _H_BASE[i]
        t_next = t[-1] + _LAPSE[i] * dh
        if _LAPSE[i] == 0.0:
            p_next = p[-1] * np.exp(-G0 * dh / (R_AIR * t[-1]))
        else:
            p_next = p[-1] * (t_next / t[-1]) ** (-G0 / (R_AIR * _LAPSE[i]))
        t.append(t_next)
        p.append(p_next)
    return np.array(t), np.array(p)


_T_BASE, _P_BASE = _layer_bases()


@dataclass(frozen=True)
class AtmosphereState:
    """ISA state at one or more altitudes (arrays broadcast like the input)."""

    temperature: np.ndarray  # [K]
    pressure: np.ndarray  # [Pa]
    density: np.ndarray  # [kg/m^3]
    speed_of_sound: np.ndarray  # [m/s]


def isa(h: np.ndarray | float, delta_T: float = 0.0) -> AtmosphereState:
    """ISA temperature, pressure, density and speed of sound at geopotential altitude *h* [m].

    ``delta_T`` [K] offsets temperature (a hot/cold day) without changing the
    pressure-altitude relation, as air-data practice does.
    """
    h = np.asarray(h, dtype=float)
    hc = np.clip(h, -5000.0, 86000.0)
    i = np.clip(np.searchsorted(_H_BASE, hc, side="right") - 1, 0, len(_H_BASE) - 2)
    lapse = _LAPSE[i]
    tb = _T_BASE[i]
    pb = _P_BASE[i]
    dh = hc - _H_BASE[i]
    t = tb + lapse * dh
    iso = lapse == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        p_grad = pb * (t / tb) ** (-G0 / (R_AIR * np.where(iso, 1.0, lapse)))
    p_iso = pb * np.exp(-G0 * dh / (R_AIR * tb))
    p = np.where(iso, p_iso, p_grad)
    t_actual = t + delta_T
    rho = p / (R_AIR * t_actual)
    a = np.sqrt(GAMMA * R_AIR * t_actual)
    return AtmosphereState(t_actual, p, rho, a)


def pressure_altitude(p_static: np.ndarray | float) -> np.ndarray:
    """Geopotential pressure altitude [m] from static pressure [Pa] (inverse of :func:`isa`)."""
    p = np.asarray(p_static, dtype=float)
    # layers ordered by decreasing pressure
    i = np.clip(np.searchsorted(-_P_BASE, -p, side="right") - 1, 0, len(_H_BASE) - 2)
    lapse = _LAPSE[i]
    tb = _T_BASE[i]
    pb = _P_BASE[i]
    iso = lapse == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        h_grad = _H_BASE[i] + tb / np.where(iso, 1.0, lapse) * (
            (p / pb) ** (-R_AIR * np.where(iso, 1.0, lapse) / G0) - 1.0
        )
    h_iso = _H_BASE[i] - R_AIR * tb / G0 * np.log(p / pb)
    return np.where(iso, h_iso, h_grad)


def density_altitude(rho: float, delta_T: float = 0.0) -> float:
    """The geopotential altitude [m] where :func:`isa` (with *delta_T*) has density *rho* [kg/m^3].

    Density falls monotonically with altitude, so the root is unique; outside the table
    (-5 km to 86 km) it is an error naming the density.
    """
    from scipy.optimize import brentq

    rho = float(rho)
    lo, hi = -5000.0, 86000.0

    def f(h: float) -> float:
        return float(isa(h, delta_T).density) - rho

    if not (math.isfinite(rho) and rho > 0.0) or f(lo) < 0.0 or f(hi) > 0.0:
        raise ValueError(f"air density {rho!r} kg/m^3 is outside the ISA table "
                         f"({float(isa(hi, delta_T).density):.3g} to {float(isa(lo, delta_T).density):.4g})")
    return float(brentq(f, lo, hi, xtol=1e-9, rtol=1e-14))


def mach_from_pressures(p_static: np.ndarray, p_total: np.ndarray) -> np.ndarray:
    """Subsonic Mach number from static and (pitot) total pressure, isentropic flow."""
    ratio = np.asarray(p_total, dtype=float) / np.asarray(p_static, dtype=float)
    return np.sqrt(2.0 / (GAMMA - 1.0) * (np.maximum(ratio, 1.0) ** ((GAMMA - 1.0) / GAMMA) - 1.0))


def total_pressure(p_static: np.ndarray, mach: np.ndarray) -> np.ndarray:
    """Pitot total pressure [Pa] for subsonic Mach (inverse of :func:`mach_from_pressures`)."""
    m = np.asarray(mach, dtype=float)
    return np.asarray(p_static) * (1.0 + 0.5 * (GAMMA - 1.0) * m**2) ** (GAMMA / (GAMMA - 1.0))


def static_temperature(t_total: np.ndarray, mach: np.ndarray, recovery: float = 1.0) -> np.ndarray:
    """Static temperature [K] from total temperature with probe recovery factor."""
    m = np.asarray(mach, dtype=float)
    return np.asarray(t_total) / (1.0 + recovery * 0.5 * (GAMMA - 1.0) * m**2)


def total_temperature(t_static: np.ndarray, mach: np.ndarray, recovery: float = 1.0) -> np.ndarray:
    """Total temperature [K] a probe with *recovery* reads (inverse of :func:`static_temperature`)."""
    m = np.asarray(mach, dtype=float)
    return np.asarray(t_static) * (1.0 + recovery * 0.5 * (GAMMA - 1.0) * m**2)
