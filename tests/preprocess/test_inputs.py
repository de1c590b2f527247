"""Where each input of preprocess and reconstruct comes from: a recorded channel, a mapping constant, the aircraft.

Provenance: the record is written here as a CSV of another aircraft's flight-test centre (no
altitude channel, no mass-property channels, the mass properties and the test altitude given as
the column mapping's ``[constants]`` in the centre's units) from the analytic longitudinal flight
of _flight.py (closed-form V, α, θ; exact kinematics).  The expected values are the constants
converted with the exact unit definitions (1 lb = 0.45359237 kg, 1 ft = 0.3048 m, 1 slug =
1 lbf s²/ft, lbf = lb · 9.80665 m/s²), the ISA 1976 density at the constant altitude, and the
aircraft's mass model evaluated by hand-independent code (MassModel.properties) at the constant
fuel mass.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from _flight import lon_flight, make_aircraft, truth

from aerofit.aircraft import Aircraft
from aerofit.atmosphere import isa
from aerofit.errors import ChannelError, SchemaError, UnitError
from aerofit.preprocess import PreprocessOptions, preprocess
from aerofit.records import Maneuver
from aerofit.store import read_file

LB = 0.45359237
FT = 0.3048
SLUG_FT2 = LB * 9.80665 / FT * FT**2  # slug ft² in kg m²: (lbf s²/ft) ft²
DEG = np.pi / 180
G0 = 9.80665
OPTS = PreprocessOptions(accel_at="cg")  # the record's accelerometers are at the CG


def _aircraft() -> Aircraft:
    """The test aircraft without engines: these records carry no thrust (thrust inputs: test_thrust_inputs.py)."""
    return dataclasses.replace(make_aircraft(), engines=())

COLUMNS = {  # channel -> (column, unit, scale to that unit from SI)
    "V": ("KTAS", "kts", 3600 / 1852), "alpha": ("AOA", "deg", 1 / DEG), "beta": ("AOS", "deg", 1 / DEG),
    "p": ("P", "deg/s", 1 / DEG), "q": ("Q", "deg/s", 1 / DEG), "r": ("R", "deg/s", 1 / DEG),
    "ax": ("NX", "g", 1 / G0), "ay": ("NY", "g", 1 / G0), "az": ("NZ", "g", 1 / G0),
    "phi": ("PHI", "deg", 1 / DEG), "theta": ("THETA", "deg", 1 / DEG), "psi": ("PSI", "deg", 1 / DEG),
}
CONSTANTS = """
[constants]
mass = { value = 15000, unit = "pound" }
x_cg = { value = 0.5, unit = "ft" }
y_cg = 0.0
z_cg = { value = 0.3, unit = "ft" }
Ixx = { value = 15000, unit = "slug*ft**2" }
Iyy = { value = 30000, unit = "slug*ft**2" }
Izz = { value = 42000, unit = "slug*ft**2" }
Ixz = { value = 1100, unit = "slug*ft**2" }
h = { value = 6500, unit = "ft" }
"""


def _write(tmp: Path, drop: tuple[str, ...] = (), extra: dict[str, tuple[str, str, np.ndarray]] | None = None,
           constants: str = CONSTANTS) -> Maneuver:
    """The record as CSV + mapping, imported through the ordinary importer."""
    t = np.arange(0.0, 12.0, 0.02)
    tr = truth(lon_flight(), t)
    si = {"V": tr.V, "alpha": tr.alpha, "beta": tr.beta, "p": tr.omega[:, 0], "q": tr.omega[:, 1],
          "r": tr.omega[:, 2], "ax": tr.a_cg[:, 0], "ay": tr.a_cg[:, 1], "az": tr.a_cg[:, 2],
          "phi": tr.phi, "theta": tr.theta, "psi": tr.psi}
    cols = {"TIME": ("t", "s", t)}
    for ch, (col, unit, k) in COLUMNS.items():
        if ch not in drop:
            cols[col] = (ch, unit, si[ch] * k)
    for col, (ch, unit, v) in (extra or {}).items():
        cols[col] = (ch, unit, v)
    names = list(cols)
    rows = [",".join(names)] + [",".join(repr(float(cols[c][2][i])) for c in names) for i in range(t.size)]
    (tmp / "F1.csv").write_text("\n".join(rows) + "\n")
    mapping = "[channels]\n" + "".join(f'{ch} = {{ column = "{col}", unit = "{unit}" }}\n'
                                       for col, (ch, unit, _) in cols.items())
    (tmp / "map.toml").write_text(mapping + constants)
    imp = read_file(tmp / "F1.csv", tmp / "map.toml")
    return Maneuver(imp.meta, imp.data)


def test_mapping_constants_feed_weight_and_balance_and_air_data(tmp_path: Path) -> None:
    m = _write(tmp_path)
    assert "h" not in m.data and "x_cg" not in m.data  # the record has neither
    res = preprocess(m, _aircraft(), OPTS)
    th, n = res.data, m.data.n
    expect = {"mass": 15000 * LB, "x_cg": 0.5 * FT, "y_cg": 0.0, "z_cg": 0.3 * FT, "Ixx": 15000 * SLUG_FT2,
              "Iyy": 30000 * SLUG_FT2, "Izz": 42000 * SLUG_FT2, "Ixz": 1100 * SLUG_FT2}
    for k, v in expect.items():
        np.testing.assert_allclose(th[k], np.full(n, v), rtol=1e-14, atol=0, err_msg=k)
        assert th.channel(k).provenance == "weight_balance" and "constant" in th.channel(k).source, k
        assert res.sources[k] == "constant", k
    h = 6500 * FT
    np.testing.assert_allclose(th["h"], np.full(n, h), rtol=1e-14)
    np.testing.assert_allclose(th["rho"], np.full(n, float(isa(h).density)), rtol=1e-12)
    np.testing.assert_allclose(th["qbar"], 0.5 * float(isa(h).density) * m.data["V"] ** 2, rtol=1e-12)
    assert res.sources["h"] == "constant"
    assert any("constant" in note and "mass" in note for note in res.notes), res.notes
    assert any("constant" in note and "'h'" in note for note in res.notes), res.notes


def test_a_recorded_channel_wins_over_a_constant_and_a_constant_over_the_aircraft(tmp_path: Path) -> None:
    ac = _aircraft()
    n = 600
    x_rec = np.full(n, 0.21)  # recorded CG x, differs from the constant
    only_mass = ('\n[constants]\nmass = { value = 15000, unit = "pound" }\nx_cg = 9.0\nfuel_mass = 800.0\n'
                 'h = { value = 6500, unit = "ft" }\n')
    m = _write(tmp_path, extra={"XCG": ("x_cg", "m", x_rec)}, constants=only_mass)
    res = preprocess(m, ac, OPTS)
    th = res.data
    np.testing.assert_array_equal(th["x_cg"], x_rec)
    assert th.channel("x_cg").provenance == "raw" and res.sources["x_cg"] == "channel"
    np.testing.assert_allclose(th["mass"], 15000 * LB, rtol=1e-15)  # the constant, not the model's 6800 kg
    mp = ac.mass.properties(800.0)  # the rest from the aircraft's mass model at the constant fuel mass
    for k, v in (("y_cg", mp.cg[1]), ("z_cg", mp.cg[2]), ("Ixx", mp.Ixx), ("Iyy", mp.Iyy), ("Izz", mp.Izz),
                 ("Ixz", mp.Ixz)):
        np.testing.assert_allclose(th[k], float(v), rtol=1e-15, err_msg=k)
        assert res.sources[k] == "aircraft mass model (fuel_mass constant)", k


def test_every_missing_input_is_named_at_once_with_its_step(tmp_path: Path) -> None:
    m = _write(tmp_path, drop=("q", "az"), constants="")
    with pytest.raises(ChannelError) as exc:
        preprocess(m, _aircraft(), OPTS)
    msg = str(exc.value)
    assert msg.startswith("11 inputs are missing in F1: "), msg
    assert "channel 'h' (needed by air data from recorded V" in msg
    assert "channel 'q' (needed by preprocess (angular rates))" in msg
    assert "channel 'az' (needed by accelerometers)" in msg
    for k in ("mass", "x_cg", "y_cg", "z_cg", "Ixx", "Iyy", "Izz", "Ixz"):
        assert f"channel '{k}' (needed by weight and balance (record fuel_mass" in msg, k
    assert "available: " in msg


def test_one_missing_input_keeps_the_one_channel_message(tmp_path: Path) -> None:
    m = _write(tmp_path, drop=("q",))
    with pytest.raises(ChannelError, match=r"^channel 'q' is missing in F1 \(needed by preprocess \(angular rates\)\)"):
        preprocess(m, _aircraft(), OPTS)


def test_constants_are_checked_against_the_quantity_they_name(tmp_path: Path) -> None:
    with pytest.raises(UnitError, match=r"\[constants\] h: unit 'kg'"):
        _write(tmp_path, constants='[constants]\nh = { value = 3, unit = "kg" }\n')
    with pytest.raises(SchemaError, match=r"unknown constant 'altitude' in .*map\.toml \[constants\].*'h'"):
        _write(tmp_path, constants='[constants]\naltitude = { value = 3, unit = "ft" }\n')


def test_a_constant_air_density_gives_the_dynamic_pressure(tmp_path: Path) -> None:
    # The textbook record: no altitude, the test day's air density given as a mapping constant
    # (in slug/ft³, the provider's unit: 1 slug/ft³ = 515.378818 kg/m³).  q̄ = ½ρV² with exactly
    # that density, the altitude is its ISA density altitude, and the notes say so.
    rho = 0.0015381 * LB * G0 / FT / FT**3  # 0.0015381 slug/ft³ ≈ 0.7927 kg/m³
    consts = CONSTANTS.replace('h = { value = 6500, unit = "ft" }', 'rho = { value = 0.0015381, unit = "slug/ft**3" }')
    m = _write(tmp_path, constants=consts)
    assert "h" not in m.data and "h" not in m.meta.loading
    res = preprocess(m, _aircraft(), OPTS)
    th = res.data
    np.testing.assert_allclose(th["rho"], rho, rtol=1e-9)
    np.testing.assert_allclose(th["qbar"], 0.5 * rho * m.data["V"] ** 2, rtol=1e-9)
    np.testing.assert_allclose(float(isa(th["h"][0]).density), rho, rtol=1e-12)
    assert "density altitude" in res.sources["h"]
    assert any("density altitude" in note for note in res.notes), res.notes
