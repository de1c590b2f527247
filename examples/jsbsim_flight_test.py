"""A flight-test programme flown in JSBSim, written as a flight-test centre delivers it.

Shared by the JSBSim examples (``examples/c172x/generate.py``, ``examples/global5000/generate.py``,
``examples/737/generate.py``):
each gives a :class:`Programme` (the aircraft, the test point, the maneuvers, its sensors and
their errors) and its truth from the aircraft's XML; this module flies the records and writes
the provider-style CSV files and ``truth.json``.

Per record: the initial condition, the engines started, a full trim (``simulation/do_simple_trim``
1) in still air (no steady wind: the c172x does not trim in one), then JSBSim's Dryden turbulence
(``atmosphere/turb-type`` 3, MIL-F-8785C, 15 kt at 20 ft, the programme's ``severity``) and the
maneuver's input on one control.  The recorded channels, at ``HZ_REC`` from JSBSim's ``HZ_SIM`` frames:

* air data at the boom (``Programme.boom_in``): true airspeed and the vane angles of the local
  air-relative velocity (``velocities/[uvw]-aero-fps`` plus ω × r), pressure altitude;
* the IMU at the pilot's eye point (``accelerations/a-pilot-*``: JSBSim computes them from the
  previous frame's accelerations, so the samples that belong to a frame are read one frame
  later, as are the body rates; tests/reconstruct/test_jsbsim.py);
* Euler angles, GPS ground velocity, surface positions, engine thrust, fuel.

Every channel gets white noise, some a bias and a scale error (``Programme.noise``,
``Programme.errors``).  Positions: JSBSim's structural frame (x aft, y right, z up, inches) →
aerofit's body axes (x forward, y right, z down, metres); JSBSim's ``inertia/ixz-slugs_ft2`` is
the negative of aerofit's ``Ixz``.  XML is read with defusedxml.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

HZ_SIM, HZ_REC = 200, 50
FT, IN, SLUG = 0.3048, 0.0254, 14.593902937206364
KT = 1852.0 / 3600.0

# name → JSBSim property, what every record needs
PROPS = dict(line.split() for line in """
t simulation/sim-time-sec
vt velocities/vt-fps
hp atmosphere/pressure-altitude
u velocities/u-aero-fps
v velocities/v-aero-fps
w velocities/w-aero-fps
p velocities/p-rad_sec
q velocities/q-rad_sec
r velocities/r-rad_sec
ax accelerations/a-pilot-x-ft_sec2
ay accelerations/a-pilot-y-ft_sec2
az accelerations/a-pilot-z-ft_sec2
phi attitude/phi-rad
theta attitude/theta-rad
psi attitude/psi-rad
vn velocities/v-north-fps
ve velocities/v-east-fps
vd velocities/v-down-fps
fuel propulsion/total-fuel-lbs
alpha aero/alpha-rad
beta aero/beta-rad
mach velocities/mach
gear forces/fbz-gear-lbs
""".strip().splitlines())

Maneuver = tuple[str, str, float, str, Callable[[float], float]]  # id, type, heading [deg], control, input


@dataclass
class Programme:
    model: str                      # JSBSim aircraft
    altitude_ft: float
    vc_kts: float
    maneuvers: list[Maneuver]       # the input is added to the trimmed fcs/<control>-cmd-norm
    boom_in: tuple[float, float, float]  # air-data boom, JSBSim structural frame [in]
    controls: dict[str, str]        # column [deg] → surface property [rad]
    thrust: dict[str, str]          # column [lbf] → engine thrust property
    noise: dict[str, float]         # column → white noise, 1 σ, in the column's unit
    errors: dict[str, tuple[float, float]]  # column → (bias, scale factor − 1)
    seed: int
    severity: int                   # JSBSim milspec severity (2: probability of exceedance 1e-1)
    duration_s: float = 16.0
    setup: Callable[[Any], None] = lambda fdm: None   # before the initial condition (loading)
    start: Callable[[Any], None] = lambda fdm: None   # after it: the engines running
    digits: dict[str, int] = field(default_factory=dict)


def pulses(t: float, t0: float, widths: list[float], signs: list[float]) -> float:
    """A sequence of unit pulses from *t0*: widths [s] and signs (a doublet, a 3-2-1-1)."""
    edge = t0
    for w, s in zip(widths, signs, strict=True):
        if edge <= t < edge + w:
            return s
        edge += w
    return 0.0


def structural_to_body(x: float, y: float, z: float) -> np.ndarray:
    """JSBSim structural frame (x aft, y right, z up, inches) → aerofit body axes [m]."""
    return np.array([-x * IN, y * IN, -z * IN])


def _fdm(prog: Programme):  # type: ignore[no-untyped-def]
    import jsbsim

    fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
    fdm.set_debug_level(0)
    fdm.load_model(prog.model)
    fdm.set_dt(1.0 / HZ_SIM)
    prog.setup(fdm)
    fdm["ic/h-sl-ft"] = prog.altitude_ft
    fdm["ic/vc-kts"] = prog.vc_kts
    return fdm


def fly(prog: Programme, heading: float, control: str, command: Callable[[float], float],
        seed: int, turbulence: bool = True, extra: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """One record: trim, turbulence on, the input; every property at every JSBSim frame.

    *turbulence* False: still air (``turb-type`` 0), for benchmarks; *extra*: more properties
    to record (name → JSBSim property), for benchmarks (benchmarks/jsbsim_turbulence_bound.py)."""
    fdm = _fdm(prog)
    fdm["simulation/randomseed"] = seed
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/psi-true-deg"] = heading
    fdm["ic/lat-geod-deg"] = 40.0
    fdm["ic/long-gc-deg"] = -100.0
    fdm.run_ic()
    prog.start(fdm)
    for _ in range(HZ_SIM):
        fdm.run()
    fdm["simulation/do_simple_trim"] = 1
    base = fdm[f"fcs/{control}-cmd-norm"]
    if turbulence:
        fdm["atmosphere/turb-type"] = 3  # MIL-F-8785C Dryden
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = 15 * KT / FT
        fdm["atmosphere/turbulence/milspec/severity"] = prog.severity
    else:
        fdm["atmosphere/turb-type"] = 0  # none
    props = PROPS | prog.controls | prog.thrust | (extra or {})
    rec: dict[str, list[float]] = {k: [] for k in props}
    t0 = fdm["simulation/sim-time-sec"]
    for _ in range(int(prog.duration_s * HZ_SIM) + 2):
        fdm[f"fcs/{control}-cmd-norm"] = base + command(fdm["simulation/sim-time-sec"] - t0)
        fdm.run()
        for k, prop in props.items():
            rec[k].append(fdm[prop])
    out = {k: np.array(v) for k, v in rec.items()}
    out["t"] = out["t"] - out["t"][0]
    if np.any(out["gear"] != 0.0):
        raise RuntimeError(f"{prog.model}: the gear touched the ground")
    return out


def mass_properties(prog: Programme) -> dict[str, float]:
    """The loaded aircraft at the test point (SI, aerofit's body axes and Ixz sign)."""
    fdm = _fdm(prog)
    fdm.run_ic()
    cg = structural_to_body(fdm["inertia/cg-x-in"], fdm["inertia/cg-y-in"], fdm["inertia/cg-z-in"])
    k = SLUG * FT**2
    return {"mass": fdm["inertia/mass-slugs"] * SLUG, "x_cg": cg[0], "y_cg": cg[1], "z_cg": cg[2],
            "Ixx": fdm["inertia/ixx-slugs_ft2"] * k, "Iyy": fdm["inertia/iyy-slugs_ft2"] * k,
            "Izz": fdm["inertia/izz-slugs_ft2"] * k, "Ixz": -fdm["inertia/ixz-slugs_ft2"] * k}


def sensors(prog: Programme, raw: dict[str, np.ndarray], cg: np.ndarray,
            rng: np.random.Generator, gyros: tuple[str, str, str] = ("p", "q", "r"),
            boom: tuple[str, str, str] = ("p", "q", "r"), rates_at: str = "later") -> dict[str, np.ndarray]:
    """The recorded channels at HZ_REC, in the provider's units, with its sensor errors.

    *gyros*: the *raw* entries the rate channels (P_DPS, Q_DPS, R_DPS) record; *boom*: those of the
    ω in the boom's ω × r; both by default the inertial rates (a benchmark's other choice, the
    air-relative rates, changes those channels only); *rates_at* ``"now"``: the rates of the frame
    whose aerodynamics the sample's air data and forces belong to (a benchmark's choice)."""
    now = np.arange(0, raw["t"].size - 1, HZ_SIM // HZ_REC)
    later = now + 1  # accelerometer and rate samples that belong to a frame come one frame later
    fps_kt = FT / KT
    at = later if rates_at == "later" else now
    p, q, r = (raw[k][at] for k in boom)
    pg, qg, rg = (raw[k][at] for k in gyros)
    u, v, w = raw["u"][now], raw["v"][now], raw["w"][now]
    x, y, z = (structural_to_body(*prog.boom_in) - cg) / FT
    ub, vb, wb = u + q * z - r * y, v + r * x - p * z, w + p * y - q * x
    vv = np.sqrt(ub**2 + vb**2 + wb**2)
    g0 = 9.80665 / FT
    true = {
        "TAS_KT": vv * fps_kt, "PALT_FT": raw["hp"][now],
        "ALPHA_DEG": np.degrees(np.arctan2(wb, ub)), "BETA_DEG": np.degrees(np.arcsin(vb / vv)),
        "P_DPS": np.degrees(pg), "Q_DPS": np.degrees(qg), "R_DPS": np.degrees(rg),
        "AX_G": raw["ax"][later] / g0, "AY_G": raw["ay"][later] / g0, "AZ_G": -raw["az"][later] / g0,
        "ROLL_DEG": np.degrees(raw["phi"][now]), "PITCH_DEG": np.degrees(raw["theta"][now]),
        "HDG_DEG": np.degrees(raw["psi"][now]) % 360.0,
        "GPS_VN_KT": raw["vn"][now] * fps_kt, "GPS_VE_KT": raw["ve"][now] * fps_kt,
        "GPS_VD_KT": raw["vd"][now] * fps_kt,
        **{k: np.degrees(raw[k][now]) for k in prog.controls},
        **{k: raw[k][now] for k in prog.thrust},
        "FUEL_LB": raw["fuel"][now],
    }
    out = {"TIME_S": raw["t"][now]}
    for k, x_true in true.items():
        bias, scale = prog.errors.get(k, (0.0, 0.0))
        out[k] = (1.0 + scale) * x_true + bias + prog.noise[k] * rng.standard_normal(x_true.size)
    out["HDG_DEG"] = out["HDG_DEG"] % 360.0
    return out


DIGITS = {"TIME_S": 3, "PALT_FT": 1, "FUEL_LB": 2, "TAS_KT": 2, "GPS_VN_KT": 2, "GPS_VE_KT": 2, "GPS_VD_KT": 2,
          "AX_G": 4, "AY_G": 4, "AZ_G": 4}


# The jet examples' flight-test installation (examples/global5000, examples/737): the noise of each
# channel and the sensor errors put in
JET_NOISE = {  # white noise, 1 σ, in the recorded unit
    "ALPHA_DEG": 0.05, "BETA_DEG": 0.05, "TAS_KT": 0.3, "PALT_FT": 5.0, "P_DPS": 0.05, "Q_DPS": 0.05,
    "R_DPS": 0.05, "AX_G": 0.003, "AY_G": 0.003, "AZ_G": 0.005, "ROLL_DEG": 0.05, "PITCH_DEG": 0.05,
    "HDG_DEG": 0.1, "GPS_VN_KT": 0.1, "GPS_VE_KT": 0.1, "GPS_VD_KT": 0.15, "ELEV_DEG": 0.03,
    "AIL_DEG": 0.03, "RUD_DEG": 0.03, "THRUST_L_LBF": 15.0, "THRUST_R_LBF": 15.0, "FUEL_LB": 2.0,
}
JET_ERRORS = {  # the sensor errors the calibration is to find: (bias, scale factor − 1)
    "ALPHA_DEG": (0.5, 0.03), "BETA_DEG": (0.3, 0.0), "TAS_KT": (2.0, 0.0), "Q_DPS": (-0.1, 0.0),
    "R_DPS": (0.1, 0.0), "AY_G": (0.005, 0.0),
}


def start_twin_jet(fdm: Any) -> None:
    """After the initial condition: both engines running at 70 % throttle, gear up."""
    fdm["fcs/throttle-cmd-norm[0]"] = 0.7
    fdm["fcs/throttle-cmd-norm[1]"] = 0.7
    fdm["propulsion/set-running"] = -1
    fdm["gear/gear-cmd-norm"] = 0.0
    fdm["gear/gear-pos-norm"] = 0.0


def twin_jet_programme(model: str, prefix: str, seed: int, **changes: Any) -> Programme:
    """The jet examples' flight test: 15 000 ft at 250 kt, :func:`jet_maneuvers`, a nose boom, the
    surfaces and the two engines' thrust recorded, :data:`JET_NOISE` and :data:`JET_ERRORS`, JSBSim's
    MIL-F-8785C 'light' turbulence (severity 3: the 1e-1 curve is zero above 10 000 ft); *changes*
    replace fields (``setup``, ``start``)."""
    fields: dict[str, Any] = dict(
        model=model, altitude_ft=15000.0, vc_kts=250.0, maneuvers=jet_maneuvers(prefix),
        boom_in=(-30.0, 0.0, 20.0),  # nose boom
        controls={"ELEV_DEG": "fcs/elevator-pos-rad", "AIL_DEG": "fcs/left-aileron-pos-rad",
                  "RUD_DEG": "fcs/rudder-pos-rad"},
        thrust={"THRUST_L_LBF": "propulsion/engine[0]/thrust-lbs", "THRUST_R_LBF": "propulsion/engine[1]/thrust-lbs"},
        noise=JET_NOISE, errors=JET_ERRORS, seed=seed, start=start_twin_jet, severity=3)
    fields.update(changes)
    return Programme(**fields)


def jet_maneuvers(prefix: str) -> list[Maneuver]:
    """The jet examples' programme: (record id, maneuver type, heading [deg], control, input) of an
    elevator 3-2-1-1 (0.6 s unit), an elevator doublet, an aileron and a rudder doublet, one per
    heading, record ids ``<prefix>01_elevator_3211`` ..."""
    unit = 0.6
    return [
        (f"{prefix}01_elevator_3211", "elevator_3211", 0.0, "elevator",
         lambda t: 0.07 * pulses(t, 1.5, [3 * unit, 2 * unit, unit, unit], [1, -1, 1, -1])),
        (f"{prefix}02_elevator_doublet", "elevator_doublet", 90.0, "elevator",
         lambda t: 0.07 * pulses(t, 1.5, [1.2, 1.2], [-1, 1])),
        (f"{prefix}03_aileron_doublet", "aileron_doublet", 180.0, "aileron",
         lambda t: 0.15 * pulses(t, 1.5, [1.5, 1.5], [1, -1])),
        (f"{prefix}04_rudder_doublet", "rudder_doublet", 270.0, "rudder",
         lambda t: 0.15 * pulses(t, 1.5, [2.0, 2.0], [1, -1])),
    ]


def write_csv(path: Path, cols: dict[str, np.ndarray], meta: dict[str, str], digits: dict[str, int]) -> None:
    names = list(cols)
    lines = [f"# {k} = {v}" for k, v in meta.items()]
    lines.append(",".join(names))
    fmt = [f"{{:.{digits.get(k, 3)}f}}" for k in names]
    for i in range(cols["TIME_S"].size):
        lines.append(",".join(f.format(cols[k][i]) for f, k in zip(fmt, names, strict=True)))
    path.write_text("\n".join(lines) + "\n")


def deliver(prog: Programme, out: Path, truth: Callable[[float, float], dict[str, float]], note: str,
            mach_from: str = "elevator") -> dict:
    """Fly every maneuver, write its CSV file and ``truth.json`` (truth at the flown α and Mach)."""
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(prog.seed)
    mp = mass_properties(prog)
    cg = np.array([mp["x_cg"], mp["y_cg"], mp["z_cg"]])
    alphas, machs = [], []
    digits = DIGITS | {k: 1 for k in prog.thrust} | prog.digits
    for i, (mid, mtype, heading, control, command) in enumerate(prog.maneuvers):
        raw = fly(prog, heading, control, command, seed=prog.seed + i)
        cols = sensors(prog, raw, cg, rng)
        if control == mach_from:
            alphas.append(float(np.mean(raw["alpha"])))
            machs.append(float(np.mean(raw["mach"])))
        meta = {"test_point": f'"{mid}"', "maneuver_type": f'"{mtype}"', "heading_deg": f"{heading:g}",
                "block": '"F1"'}
        write_csv(out / f"{mid}.csv", cols, meta, digits)
        print(f"{mid}: {cols['TIME_S'].size} samples, alpha {np.degrees(raw['alpha']).min():.2f} … "
              f"{np.degrees(raw['alpha']).max():.2f} deg, beta ±{np.degrees(np.abs(raw['beta']).max()):.2f} deg, "
              f"TAS {cols['TAS_KT'].mean():.1f} kt, Mach {raw['mach'].mean():.3f}")
    alpha, mach = float(np.mean(alphas)), float(np.mean(machs))
    import jsbsim

    doc = {"aircraft": prog.model, "jsbsim": str(jsbsim.__version__), "alpha_flown_rad": alpha, "mach_flown": mach,
           "note": note, "mass_properties": mp,
           "sensor_errors": {k: {"bias": b, "scale": s} for k, (b, s) in prog.errors.items()},
           "derivatives": truth(alpha, mach)}
    (out / "truth.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def script(prog: Programme, here: Path, truth: Callable[[float, float], dict[str, float]],
           note: str) -> Callable[..., dict]:
    """An example's ``main(out=None)``: :func:`deliver` into *out*, by default the example's folder."""
    def main(out: Path | None = None) -> dict:
        return deliver(prog, here if out is None else Path(out), truth, note)

    return main


# --- reading the aircraft's aerodynamics -------------------------------------------------------

def aero_functions(model: str) -> dict[str, Any]:
    """The aircraft XML's ``aero/...`` functions by their last name component (defusedxml)."""
    import jsbsim
    from defusedxml import ElementTree

    root = ElementTree.parse(Path(jsbsim.get_default_root_dir()) / "aircraft" / model / f"{model}.xml").getroot()
    return {f.get("name").split("/")[-1]: f for f in root.iter("function") if f.get("name", "").startswith("aero/")}


def value(fn: Any) -> float:
    """The single ``<value>`` of a linear coefficient function."""
    (v,) = fn.iter("value")
    return float(v.text)


def table_rows(fn: Any, index: int = 0) -> list[list[float]]:
    """The rows of a function's *index*-th ``<tableData>``."""
    text = list(fn.iter("tableData"))[index].text
    return [[float(x) for x in line.split()] for line in text.strip().splitlines() if line.split()]


def interp(rows: list[list[float]], x: float, col: int = 1) -> float:
    return float(np.interp(x, [r[0] for r in rows], [r[col] for r in rows]))


def slope(rows: list[list[float]], x: float, col: int = 1, dx: float = 1e-4) -> float:
    """Central-difference slope of a 1-D table at *x* (the table is piecewise linear)."""
    return (interp(rows, x + dx, col) - interp(rows, x - dx, col)) / (2 * dx)
