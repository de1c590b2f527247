"""Aircraft files with impossible geometry or mass properties are refused on load.

Provenance: constructed files, a valid aircraft (the values of tests/estimate/test_oe_cli.py)
with one key changed to a value no airframe has.  The user report: S = 0 and the like were
accepted and gave NaN coefficients with exit status 0.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from aerofit.aircraft import Aircraft
from aerofit.cli import main
from aerofit.errors import SchemaError

GOOD = """
name = "generic-jet"
[geometry]
S = 30.0
b = 16.0
cbar = 2.0
ref_point = [0.0, 0.0, 0.0]
[mass]
empty_mass = 8000.0
empty_cg = [0.0, 0.0, 0.0]
Ixx = 3.0e4
Iyy = 5.0e4
Izz = 7.5e4
Ixz = 1.5e3
"""


def _with(tmp_path: Path, key: str, value: str) -> Path:
    text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", GOOD, flags=re.M)
    assert n == 1
    p = tmp_path / "ac.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(("key", "value", "expected"), [
    ("S", "0.0", r"\[geometry\] S must be a positive reference area \[m²\], got 0\.0"),
    ("S", "-30.0", r"\[geometry\] S must be a positive reference area"),
    ("S", "nan", r"\[geometry\] S must be a positive reference area \[m²\], got nan"),
    ("b", "0.0", r"\[geometry\] b must be a positive span \[m\], got 0\.0"),
    ("cbar", "-2.0", r"\[geometry\] cbar must be a positive mean chord \[m\], got -2\.0"),
    ("empty_mass", "0.0", r"\[mass\] empty_mass must be a positive mass \[kg\], got 0\.0"),
    ("empty_mass", "-8000.0", r"\[mass\] empty_mass must be a positive mass \[kg\], got -8000\.0"),
    ("Iyy", "0.0", r"\[mass\] Iyy must be a positive moment of inertia \[kg m²\], got 0\.0"),
    # 3e4 + 5e4 = 8e4 < 9e4: no body has these moments
    ("Izz", "9.0e4", r"\[mass\] Izz = 90000 exceeds Ixx \+ Iyy = 80000: .*triangle inequalities"),
    ("Ixx", "1.3e5", r"\[mass\] Ixx = 130000 exceeds Iyy \+ Izz = 125000"),
    ("Iyy", "1.1e5", r"\[mass\] Iyy = 110000 exceeds Izz \+ Ixx = 105000"),
    # Ixz² = 2.5e9 > Ixx Izz = 2.25e9
    ("Ixz", "5.0e4", r"\[mass\] Ixz = 50000: expected Ixz² < Ixx·Izz = 2\.25e\+09"),
])
def test_impossible_values_are_refused_naming_file_key_and_expectation(tmp_path, key, value, expected):
    path = _with(tmp_path, key, value)
    with pytest.raises(SchemaError, match=re.escape(str(path)) + " " + expected):
        Aircraft.from_toml(path)


def test_limits_that_are_possible_load(tmp_path):
    # a flat body (Ixx + Iyy = Izz exactly) and no product of inertia are real
    ac = Aircraft.from_toml(_with(tmp_path, "Izz", "8.0e4"))
    assert ac.mass.Izz == ac.mass.Ixx + ac.mass.Iyy
    assert Aircraft.from_toml(_with(tmp_path, "Ixz", "0.0")).mass.Ixz == 0.0


def test_the_command_line_refuses_the_file_with_exit_status_1(tmp_path, capsys):
    path = _with(tmp_path, "S", "0.0")
    db = str(tmp_path / "db")
    assert main(["--db", db, "-q", "db", "init"]) == 0
    assert main(["--db", db, "-q", "db", "import", str(tmp_path / "none.csv"), "--aircraft", str(path)]) == 1
    assert f"{path} [geometry] S must be a positive reference area" in capsys.readouterr().err


def test_a_fuel_gauge_reading_a_little_over_capacity_is_full_tanks() -> None:
    # Known answer: tanks of 1500 + 500 kg.  A reading 0.5 % over (a gauge's noise on full tanks;
    # the JSBSim Global 5000 record read 0.3 kg over) gives exactly the full-tank properties; 5 %
    # over is an error naming the capacity and the tolerance.
    import numpy as np

    from aerofit.aircraft import FUEL_GAUGE_TOLERANCE

    ac = Aircraft.from_dict({
        "name": "t", "geometry": {"S": 30.0, "b": 14.0, "cbar": 2.3, "ref_point": [0.0, 0.0, 0.0]},
        "mass": {"empty_mass": 6000.0, "empty_cg": [0.0, 0.0, 0.0], "Ixx": 2.0e4, "Iyy": 4.0e4, "Izz": 5.5e4,
                 "Ixz": 1.5e3, "tanks": [{"name": "wing", "capacity": 1500.0, "position": [0.3, 0.0, 0.2]},
                                         {"name": "fuselage", "capacity": 500.0, "position": [-1.0, 0.0, -0.1]}]}})
    full, near = ac.mass.properties(2000.0), ac.mass.properties(np.array([1990.0, 2010.0]))
    assert float(near.mass[1]) == float(full.mass) and float(near.Iyy[1]) == float(full.Iyy)
    assert float(near.mass[0]) == 7990.0
    assert FUEL_GAUGE_TOLERANCE == 0.02
    with pytest.raises(SchemaError, match="exceeds tank capacity 2000.0 kg by more than a gauge's error"):
        ac.mass.properties(2100.0)


def test_payload_point_masses_join_the_empty_aircraft() -> None:
    # Known answer by hand (parallel-axis theorem): a 1000 kg empty aircraft at the origin with
    # Ixx = Iyy = Izz = 1000, Ixz = 0, plus a 100 kg pilot at (1, 0, 0.5) m (in pounds in the
    # file): mass 1100 kg, CG (1/11, 0, 1/22) m; the same as the file that gives those numbers.
    lb = 0.45359237
    doc = {"name": "t", "geometry": {"S": 16.0, "b": 11.0, "cbar": 1.5, "ref_point": [0.0, 0.0, 0.0]},
           "mass": {"empty_mass": 1000.0, "empty_cg": [0.0, 0.0, 0.0], "Ixx": 1000.0, "Iyy": 1000.0, "Izz": 1000.0,
                    "Ixz": 0.0, "payload": [{"name": "pilot", "mass": {"value": 100.0 / lb, "unit": "pound"},
                                             "position": [1.0, 0.0, 0.5]}]}}
    mm = Aircraft.from_dict(doc).mass
    cg = (1.0 / 11.0, 0.0, 0.5 / 11.0)
    d_e, d_p = (0.0 - cg[0], 0.0 - cg[2]), (1.0 - cg[0], 0.5 - cg[2])  # (dx, dz) of each mass from the CG
    assert mm.empty_mass == pytest.approx(1100.0, rel=1e-12) and mm.empty_cg == pytest.approx(cg, rel=1e-12)
    assert mm.Ixx == pytest.approx(1000.0 + 1000.0 * d_e[1] ** 2 + 100.0 * d_p[1] ** 2, rel=1e-12)
    assert mm.Iyy == pytest.approx(1000.0 + 1000.0 * (d_e[0] ** 2 + d_e[1] ** 2) + 100.0 * (d_p[0] ** 2 + d_p[1] ** 2),
                                   rel=1e-12)
    assert mm.Izz == pytest.approx(1000.0 + 1000.0 * d_e[0] ** 2 + 100.0 * d_p[0] ** 2, rel=1e-12)
    assert mm.Ixz == pytest.approx(1000.0 * d_e[0] * d_e[1] + 100.0 * d_p[0] * d_p[1], rel=1e-12)
    assert [p.name for p in mm.payload] == ["pilot"]
    doc["mass"]["payload"] = [{"name": "x", "mass": -1.0, "position": [0, 0, 0]}]
    with pytest.raises(SchemaError, match=r"payload\[0\] mass must be a mass >= 0"):
        Aircraft.from_dict(doc)
