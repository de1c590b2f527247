"""Standard channel names and their SI units (the table in docs/FORMATS.md).

Importers map source columns onto these names; a mapped standard channel must be given in a
unit convertible to the SI unit listed here (``alpha`` in ``"ft"`` is an error, not a silent
conversion).  Channels with other names are allowed and keep the SI unit of their source unit.
"""

from __future__ import annotations

from functools import lru_cache

from ..units import parse_unit, si_unit_of

# name -> (SI unit as aerofit writes it, meaning)
STANDARD_CHANNELS: dict[str, tuple[str, str]] = {
    "t": ("s", "time"),
    "V": ("m/s", "true airspeed"),
    "h": ("m", "pressure altitude"),
    "mach": ("1", "Mach number"),
    "qbar": ("Pa", "dynamic pressure"),
    "alpha": ("rad", "angle of attack at the CG"),
    "beta": ("rad", "sideslip at the CG"),
    "alpha_vane": ("rad", "raw angle-of-attack vane"),
    "beta_vane": ("rad", "raw sideslip vane"),
    "p": ("rad/s", "body roll rate"),
    "q": ("rad/s", "body pitch rate"),
    "r": ("rad/s", "body yaw rate"),
    "pdot": ("rad/s**2", "body roll acceleration"),
    "qdot": ("rad/s**2", "body pitch acceleration"),
    "rdot": ("rad/s**2", "body yaw acceleration"),
    "ax": ("m/s**2", "specific force x, body axes, at the CG"),
    "ay": ("m/s**2", "specific force y, body axes, at the CG"),
    "az": ("m/s**2", "specific force z, body axes, at the CG"),
    "phi": ("rad", "bank angle"),
    "theta": ("rad", "pitch angle"),
    "psi": ("rad", "heading angle"),
    "de": ("rad", "elevator"),
    "da": ("rad", "aileron"),
    "dr": ("rad", "rudder"),
    "dsp": ("rad", "spoiler"),
    "dH": ("rad", "stabilizer"),
    "det": ("rad", "elevator tab"),
    "dtr": ("rad", "rudder trim tab"),
    "dF": ("rad", "flap"),
    "dLG": ("1", "landing gear, 0 up .. 1 down"),
    "p_static": ("Pa", "static pressure"),
    "p_total": ("Pa", "total pressure"),
    "T_total": ("K", "total temperature"),
    "n1_left": ("%", "left engine fan speed"),
    "n1_right": ("%", "right engine fan speed"),
    "fuel_mass": ("kg", "fuel on board"),
    "mass": ("kg", "aircraft mass"),
    "x_cg": ("m", "CG x, body axes"),
    "y_cg": ("m", "CG y, body axes"),
    "z_cg": ("m", "CG z, body axes"),
    "Ixx": ("kg*m**2", "roll inertia"),
    "Iyy": ("kg*m**2", "pitch inertia"),
    "Izz": ("kg*m**2", "yaw inertia"),
    "Ixz": ("kg*m**2", "product of inertia"),
    "Fx_T": ("N", "thrust force x, body axes at CG"),
    "Fy_T": ("N", "thrust force y, body axes at CG"),
    "Fz_T": ("N", "thrust force z, body axes at CG"),
    "L_T": ("N*m", "thrust rolling moment"),
    "M_T": ("N*m", "thrust pitching moment"),
    "N_T": ("N*m", "thrust yawing moment"),
    "thrust": ("N", "total thrust of the engines, shared equally and along their thrust lines"),
}


# Quantities a column mapping's ``[constants]`` may give (standard channel names): the stages read
# each of them from a recorded channel first, then from such a constant (the same value at every
# sample), then from the aircraft file (aerofit.preprocess.inputs).
CONSTANT_INPUTS: tuple[str, ...] = ("mass", "x_cg", "y_cg", "z_cg", "Ixx", "Iyy", "Izz", "Ixz", "fuel_mass", "h", "rho")


def standard_unit(name: str) -> str | None:
    """The SI unit of a standard channel, or ``None`` for a non-standard name."""
    entry = STANDARD_CHANNELS.get(name)
    return entry[0] if entry else None


# The SI unit names aerofit writes; si_unit_of() can spell some of them in base units
# ("kilogram * meter / second ** 2") depending on how pint orders the dimensions.
_CANONICAL = ("N", "N*m", "kg*m**2", "Pa", "m/s**2", "m/s", "m", "kg", "s", "K", "m**2", "kg/s", "kg/m**3", "W", "J")


@lru_cache(maxsize=512)
def canonical_si_unit(unit: str) -> str:
    """The SI unit a value in *unit* converts to, spelled as aerofit writes it (``"lbf"`` -> ``"N"``)."""
    si = si_unit_of(unit)
    if si in _CANONICAL or si in ("rad", "rad/s", "rad/s**2", "1", "1/s", "1/s**2", "%"):
        return si
    from ..units import _ureg

    dim = _ureg.Quantity(1.0, parse_unit(unit)).dimensionality
    for cand in _CANONICAL:
        if _ureg.Quantity(1.0, parse_unit(cand)).dimensionality == dim:
            return cand
    return si


# offered as close matches when a unit string is unknown ("degz" -> "deg")
COMMON_UNITS = ("s", "ms", "deg", "rad", "deg/s", "rad/s", "deg/s**2", "rad/s**2", "m", "ft", "km", "m/s", "ft/s",
                "kts", "knot", "km/h", "g", "m/s**2", "ft/s**2", "Pa", "hPa", "psf", "psi", "inHg", "mbar", "K",
                "degC", "degF", "N", "lbf", "N*m", "ft*lbf", "kg", "lb", "slug", "kg*m**2", "slug*ft**2", "%", "1")
