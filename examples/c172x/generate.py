"""Fly JSBSim's Cessna 172 (``c172x``) through a small flight-test programme; write the data
delivery (provider-style CSV files) and ``truth.json``.

What is flown: four records of 16 s at 50 Hz from a trimmed cruise (5500 ft, 100 KCAS, wings
level, four headings), in light Dryden turbulence (MIL-F-8785C, JSBSim ``turb-type`` 3,
probability of exceedance 10⁻², 15 kt at 20 ft) and a steady 12 kt wind from 250°:

* ``tp01_elevator_3211``  elevator 3-2-1-1 (0.45 s unit pulse), heading 360°
* ``tp02_elevator_doublet`` elevator doublet (0.8 s + 0.8 s), heading 090°
* ``tp03_aileron_doublet`` aileron doublet (1 s + 1 s) then neutral, heading 180°
* ``tp04_rudder_doublet`` rudder doublet (1.5 s + 1.5 s), heading 270°

What is recorded is what a light-aircraft flight-test installation gives, in its own names and
units: a wing-tip air-data boom (α and β vanes, pitot), an IMU at the pilot's eye point
(JSBSim ``accelerations/a-pilot-*``), an AHRS, GPS ground velocity, surface position
transducers, the engine's thrust from the engine monitor and the fuel totaliser.  Every channel
carries white noise; the α vane has a bias of +0.6° and a scale error of +4 %, the β vane a bias
of −0.4°, the pitot a +1.5 kt bias, the pitch gyro +0.2 °/s, the roll gyro −0.15 °/s and the
normal accelerometer +0.01 g.  The mass properties (the aircraft with pilot, three passengers
and baggage; JSBSim's asymmetric "PesticideBomb" point mass removed) are not recorded: they are
the weight-and-balance sheet's, given as ``[constants]`` in ``mapping.toml``.

JSBSim conventions used (tests/reconstruct/test_jsbsim.py): structural frame x aft, y right,
z up [in] → aerofit body axes; accelerometer samples read one frame after the state they belong
to; ``inertia/ixz-slugs_ft2`` is the negative of aerofit's ``Ixz``.

The truth (``truth.json``) is read from the aircraft's XML (defusedxml), not from the flight:
see ``truth()``.  The pipeline never reads it; the tests score against it.

Run:  python examples/c172x/generate.py   (deterministic: JSBSim's and NumPy's seeds are fixed)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MODEL = "c172x"
HZ_SIM, HZ_REC, T_REC = 200, 50, 16.0
SEED = 172
WIND_KT, WIND_FROM_DEG = 12.0, 250.0
SEVERITY = 2  # MIL-F-8785C probability of exceedance 1e-1 (README: why not the 1e-2 'light' curve)
FT, IN, LB, SLUG = 0.3048, 0.0254, 0.45359237, 14.593902937206364
KT = 1852.0 / 3600.0

# record id, maneuver type, heading [deg], input surface, command (time → normalised deflection)
_unit = 0.45


def _pulses(t: float, t0: float, widths: list[float], signs: list[float]) -> float:
    edge = t0
    for w, s in zip(widths, signs, strict=True):
        if edge <= t < edge + w:
            return s
        edge += w
    return 0.0


# The c172x elevator actuator has a hysteresis of 0.05 rad: after a pulse the surface stays 1.43 deg
# off trim (and the aircraft dives or climbs away).  The pilot's last, small pulse the other way
# (1.43 deg: 1.43/23 of the positive and 1.43/28 of the negative command range) puts it back.
_HYST_UP, _HYST_DOWN = 1.43 / 23.0, -1.43 / 28.0


def _elevator(amplitude: float, widths: list[float], signs: list[float]):  # type: ignore[no-untyped-def]
    end = 1.5 + sum(widths)
    reset = _HYST_UP if signs[-1] < 0 else _HYST_DOWN
    return lambda t: amplitude * _pulses(t, 1.5, widths, signs) + (reset if end + 0.3 <= t < end + 0.6 else 0.0)


MANEUVERS = [
    ("tp01_elevator_3211", "elevator_3211", 0.0, "elevator",
     _elevator(0.24, [3 * _unit, 2 * _unit, _unit, _unit], [1, -1, 1, -1])),
    ("tp02_elevator_doublet", "elevator_doublet", 90.0, "elevator", _elevator(0.22, [0.8, 0.8], [-1, 1])),
    ("tp03_aileron_doublet", "aileron_doublet", 180.0, "aileron",
     lambda t: 0.35 * _pulses(t, 1.5, [1.0, 1.0], [1, -1])),
    ("tp04_rudder_doublet", "rudder_doublet", 270.0, "rudder",
     lambda t: 0.45 * _pulses(t, 1.5, [1.5, 1.5], [1, -1])),
]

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
de fcs/elevator-pos-rad
da fcs/effective-aileron-pos
dr fcs/rudder-pos-rad
thrust propulsion/engine/thrust-lbs
fuel propulsion/total-fuel-lbs
alpha aero/alpha-rad
beta aero/beta-rad
rpm propulsion/engine/engine-rpm
gear forces/fbz-gear-lbs
""".strip().splitlines())  # name → JSBSim property

# sensor positions: the air-data boom at the left wing tip, ahead of the leading edge [body axes, m]
BOOM_STRUCTURAL_IN = (-10.0, -200.0, 58.0)
NOISE = {  # white noise, 1 σ, in the recorded unit
    "ALPHA_DEG": 0.08, "BETA_DEG": 0.08, "TAS_KT": 0.3, "PALT_FT": 4.0, "P_DPS": 0.08, "Q_DPS": 0.08,
    "R_DPS": 0.08, "AX_G": 0.004, "AY_G": 0.004, "AZ_G": 0.006, "ROLL_DEG": 0.08, "PITCH_DEG": 0.08,
    "HDG_DEG": 0.15, "GPS_VN_KT": 0.1, "GPS_VE_KT": 0.1, "GPS_VD_KT": 0.15, "ELEV_DEG": 0.05,
    "AIL_DEG": 0.05, "RUD_DEG": 0.05, "THRUST_LBF": 2.0, "FUEL_LB": 0.3,
}
ERRORS = {  # the sensor errors the calibration is to find: (bias, scale factor − 1)
    "ALPHA_DEG": (0.6, 0.04), "BETA_DEG": (-0.4, 0.0), "TAS_KT": (1.5, 0.0), "Q_DPS": (0.2, 0.0),
    "P_DPS": (-0.15, 0.0), "AZ_G": (0.01, 0.0),
}


def structural_to_body(x: float, y: float, z: float) -> np.ndarray:
    """JSBSim structural frame (x aft, y right, z up, inches) → aerofit body axes [m]."""
    return np.array([-x * IN, y * IN, -z * IN])


def _new_fdm():  # type: ignore[no-untyped-def]
    import jsbsim

    fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
    fdm.set_debug_level(0)
    fdm.load_model(MODEL)
    fdm.set_dt(1.0 / HZ_SIM)
    return fdm


def fly(mid: str, heading: float, surface: str, command, seed: int) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """One record: trim, switch the turbulence on, fly the input; every property at every frame."""
    fdm = _new_fdm()
    fdm["inertia/pointmass-weight-lbs[5]"] = 0.0  # the asymmetric "PesticideBomb" store off
    fdm["simulation/randomseed"] = seed
    fdm["ic/h-sl-ft"] = 5500.0
    fdm["ic/vc-kts"] = 100.0
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/psi-true-deg"] = heading
    fdm["ic/lat-geod-deg"] = 40.0
    fdm["ic/long-gc-deg"] = -100.0
    fdm.run_ic()
    # the steady wind after run_ic (which resets the atmosphere's wind to the IC's, zero)
    fdm["atmosphere/wind-north-fps"] = WIND_KT * KT / FT * np.cos(np.radians(WIND_FROM_DEG + 180.0))
    fdm["atmosphere/wind-east-fps"] = WIND_KT * KT / FT * np.sin(np.radians(WIND_FROM_DEG + 180.0))
    fdm["fcs/mixture-cmd-norm"] = 0.87
    fdm["fcs/throttle-cmd-norm"] = 0.75
    fdm["propulsion/magneto_cmd"] = 3
    fdm["propulsion/set-running"] = -1
    for _ in range(HZ_SIM):
        fdm.run()
    fdm["simulation/do_simple_trim"] = 1
    base = {k: fdm[f"fcs/{k}-cmd-norm"] for k in ("elevator", "aileron", "rudder")}
    fdm["atmosphere/turb-type"] = 3  # MIL-F-8785C Dryden
    fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = 15 * KT / FT
    fdm["atmosphere/turbulence/milspec/severity"] = SEVERITY
    n = int(T_REC * HZ_SIM) + 2
    rec: dict[str, list[float]] = {k: [] for k in PROPS}
    t0 = fdm["simulation/sim-time-sec"]
    for _ in range(n):
        t = fdm["simulation/sim-time-sec"] - t0
        fdm[f"fcs/{surface}-cmd-norm"] = base[surface] + command(t)
        fdm.run()
        for k, prop in PROPS.items():
            rec[k].append(fdm[prop])
    out = {k: np.array(v) for k, v in rec.items()}
    out["t"] = out["t"] - out["t"][0]
    if np.any(out["gear"] != 0.0):
        raise RuntimeError(f"{mid}: the gear touched the ground")
    return out


def mass_properties() -> dict[str, float]:
    """The loaded aircraft at the trimmed test point (SI, aerofit's body axes and Ixz sign)."""
    fdm = _new_fdm()
    fdm["inertia/pointmass-weight-lbs[5]"] = 0.0
    fdm["ic/h-sl-ft"] = 5500.0
    fdm["ic/vc-kts"] = 100.0
    fdm.run_ic()
    cg = structural_to_body(fdm["inertia/cg-x-in"], fdm["inertia/cg-y-in"], fdm["inertia/cg-z-in"])
    k = SLUG * FT**2
    return {"mass": fdm["inertia/mass-slugs"] * SLUG, "x_cg": cg[0], "y_cg": cg[1], "z_cg": cg[2],
            "Ixx": fdm["inertia/ixx-slugs_ft2"] * k, "Iyy": fdm["inertia/iyy-slugs_ft2"] * k,
            "Izz": fdm["inertia/izz-slugs_ft2"] * k, "Ixz": -fdm["inertia/ixz-slugs_ft2"] * k}


def sensors(raw: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The recorded channels at HZ_REC, in the provider's units, with its sensor errors."""
    step = HZ_SIM // HZ_REC
    now = np.arange(0, raw["t"].size - 1, step)
    later = now + 1  # accelerometer and rate samples that belong to a frame come one frame later
    fps_kt = FT / KT
    cg_to_boom = structural_to_body(*BOOM_STRUCTURAL_IN) - _cg_body()
    p, q, r = raw["p"][later], raw["q"][later], raw["r"][later]
    u, v, w = raw["u"][now], raw["v"][now], raw["w"][now]
    x, y, z = cg_to_boom / FT
    ub, vb, wb = u + q * z - r * y, v + r * x - p * z, w + p * y - q * x
    vv = np.sqrt(ub**2 + vb**2 + wb**2)
    g0 = 9.80665 / FT
    true = {
        "TIME_S": raw["t"][now],
        "TAS_KT": vv * fps_kt, "PALT_FT": raw["hp"][now],
        "ALPHA_DEG": np.degrees(np.arctan2(wb, ub)), "BETA_DEG": np.degrees(np.arcsin(vb / vv)),
        "P_DPS": np.degrees(p), "Q_DPS": np.degrees(q), "R_DPS": np.degrees(r),
        "AX_G": raw["ax"][later] / g0, "AY_G": raw["ay"][later] / g0, "AZ_G": -raw["az"][later] / g0,
        "ROLL_DEG": np.degrees(raw["phi"][now]), "PITCH_DEG": np.degrees(raw["theta"][now]),
        "HDG_DEG": np.degrees(raw["psi"][now]) % 360.0,
        "GPS_VN_KT": raw["vn"][now] * fps_kt, "GPS_VE_KT": raw["ve"][now] * fps_kt,
        "GPS_VD_KT": raw["vd"][now] * fps_kt,
        "ELEV_DEG": np.degrees(raw["de"][now]), "AIL_DEG": np.degrees(raw["da"][now]),
        "RUD_DEG": np.degrees(raw["dr"][now]), "THRUST_LBF": raw["thrust"][now], "FUEL_LB": raw["fuel"][now],
    }
    out = {"TIME_S": true["TIME_S"]}
    for k, x_true in true.items():
        if k == "TIME_S":
            continue
        bias, scale = ERRORS.get(k, (0.0, 0.0))
        out[k] = (1.0 + scale) * x_true + bias + NOISE[k] * rng.standard_normal(x_true.size)
    out["HDG_DEG"] = out["HDG_DEG"] % 360.0
    return out


def _cg_body() -> np.ndarray:
    m = mass_properties()
    return np.array([m["x_cg"], m["y_cg"], m["z_cg"]])


def write_csv(path: Path, cols: dict[str, np.ndarray], meta: dict[str, str]) -> None:
    digits = {"TIME_S": 3, "PALT_FT": 1, "THRUST_LBF": 1, "FUEL_LB": 2, "TAS_KT": 2, "GPS_VN_KT": 2,
              "GPS_VE_KT": 2, "GPS_VD_KT": 2, "AX_G": 4, "AY_G": 4, "AZ_G": 4}
    names = list(cols)
    lines = [f"# {k} = {v}" for k, v in meta.items()]
    lines.append(",".join(names))
    fmt = [f"{{:.{digits.get(k, 3)}f}}" for k in names]
    for i in range(cols["TIME_S"].size):
        lines.append(",".join(f.format(cols[k][i]) for f, k in zip(fmt, names, strict=True)))
    path.write_text("\n".join(lines) + "\n")


# --- truth from the XML --------------------------------------------------------------------------

def _xml_root():  # type: ignore[no-untyped-def]
    import jsbsim
    from defusedxml import ElementTree

    return ElementTree.parse(Path(jsbsim.get_default_root_dir()) / "aircraft" / MODEL / f"{MODEL}.xml").getroot()


def _functions(root) -> dict:  # type: ignore[no-untyped-def]
    return {f.get("name").split("/")[-1]: f for f in root.iter("function") if f.get("name", "").startswith("aero/")}


def _value(fn) -> float:  # type: ignore[no-untyped-def]
    (v,) = fn.iter("value")
    return float(v.text)


def _table_rows(text: str) -> list[list[float]]:
    return [[float(x) for x in line.split()] for line in text.strip().splitlines() if line.split()]


def _slope_1d(fn) -> float:  # type: ignore[no-untyped-def]
    """Slope through zero of a 1-D table symmetric about 0 (−x … 0 … x)."""
    rows = _table_rows(next(fn.iter("tableData")).text)
    (x0, y0), (x1, y1) = rows[-2], rows[-1]
    return (y1 - y0) / (x1 - x0)


def _interp_rows(rows: list[list[float]], x: float, col: int) -> float:
    xs = [r[0] for r in rows]
    ys = [r[col] for r in rows]
    return float(np.interp(x, xs, ys))


def truth(alpha: float) -> dict:
    """Local derivatives of the c172x aero model at angle of attack *alpha* [rad], β = 0, flaps up."""
    fns = _functions(_xml_root())

    def cl_static(a: float) -> float:
        # CLwbh: table in alpha-rad (column stall-hyst-norm = 0); CLalpha: alpha · table(alpha-deg,
        # beta-deg, flap): the flap-0 breakpoint, beta-0 column
        wbh = _table_rows(next(fns["CLwbh"].iter("tableData")).text)[1:]
        data = [td for td in fns["CLalpha"].iter("tableData") if td.get("breakPoint") == "0"][0]
        rows = _table_rows(data.text)
        beta0 = rows[0].index(0.0) + 1
        return _interp_rows(wbh, a, 1) + a * _interp_rows(rows[1:], np.degrees(a), beta0)

    da = 0.5 * np.radians(1.0)
    cl_alpha = (cl_static(alpha + da) - cl_static(alpha - da)) / (2 * da)
    clr = _table_rows(next(fns["Clr"].iter("tableData")).text)
    d = {
        "CL_alpha": cl_alpha, "CL_de": _value(fns["CLDe"]), "CL_qhat": _value(fns["CLq"]),
        "CL_adothat": _value(fns["CLadot"]), "CL_0": cl_static(alpha) - cl_alpha * alpha,
        "Cm_0": _value(fns["Cmo"]), "Cm_alpha": _value(fns["Cmalpha"]), "Cm_qhat": _value(fns["Cmq"]),
        "Cm_adothat": _value(fns["Cmadot"]), "Cm_de": _value(fns["Cmde"]),
        "CY_beta": _slope_1d(fns["CYb"]), "CY_dr": _value(fns["CYdr"]), "CY_da": _value(fns["CYda"]),
        "CY_phat": _value(fns["CYp"]), "CY_rhat": _value(fns["CYr"]),
        "Cl_beta": _slope_1d(fns["Clb"]), "Cl_phat": _value(fns["Clp"]), "Cl_rhat": _interp_rows(clr, alpha, 1),
        "Cl_da": _value(fns["Clda"]), "Cl_dr": _value(fns["Cldr"]),
        "Cn_beta": _slope_1d(fns["Cnb"]), "Cn_phat": _value(fns["Cnp"]), "Cn_rhat": _value(fns["Cnr"]),
        "Cn_da": _value(fns["Cnda"]), "Cn_dr": _value(fns["Cndr"]),
    }
    return {k: float(v) for k, v in d.items()}


TRUTH_NOTE = (
    "Local derivatives of JSBSim's c172x aerodynamics (aircraft/c172x/c172x.xml, read with defusedxml) at "
    "the mean angle of attack of the elevator records (alpha_flown), beta = 0, flaps up, out of ground "
    "effect: constants are the <value> of the linear coefficient functions (CLDe, CLq, CLadot, Cmo, "
    "Cmalpha, Cmq, Cmadot, Cmde, CYdr, CYda, CYp, CYr, Clp, Clda, Cldr, Cnp, Cnr, Cnda, Cndr); CY_beta, "
    "Cl_beta, Cn_beta the slopes of the tables CYb, Clb, Cnb (linear through zero); Cl_rhat the table Clr "
    "at alpha_flown; CL_alpha the central-difference slope (±0.5 deg) of CLwbh(alpha) + "
    "alpha*CLalpha(alpha_deg, beta 0, flap 0), the model's two lift terms.  Axes: CL, CD, CY wind axes "
    "(JSBSim's LIFT, DRAG, SIDE), Cl Cm Cn body axes about the aerodynamic reference point AERORP; per rad "
    "and per nondimensional body rate (phat = p b/2V, qhat = q cbar/2V, rhat = r b/2V; JSBSim uses "
    "p-aero, q-aero, r-aero, the rates relative to the turbulent air); de, da, dr are "
    "fcs/elevator-pos-rad, fcs/effective-aileron-pos = (left - right)/2, fcs/rudder-pos-rad."
)


def main(out: Path = HERE) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    mp = mass_properties()
    alphas = []
    for i, (mid, mtype, heading, surface, command) in enumerate(MANEUVERS):
        raw = fly(mid, heading, surface, command, seed=SEED + i)
        cols = sensors(raw, rng)
        if surface == "elevator":
            alphas.append(float(np.mean(raw["alpha"])))
        meta = {"test_point": f'"{mid}"', "maneuver_type": f'"{mtype}"', "heading_deg": f"{heading:g}",
                "block": '"F1"'}
        write_csv(out / f"{mid}.csv", cols, meta)
        print(f"{mid}: {cols['TIME_S'].size} samples, alpha {np.degrees(raw['alpha']).min():.2f} … "
              f"{np.degrees(raw['alpha']).max():.2f} deg, beta ±{np.degrees(np.abs(raw['beta']).max()):.2f} deg, "
              f"TAS {cols['TAS_KT'].mean():.1f} kt")
    alpha = float(np.mean(alphas))
    doc = {"aircraft": MODEL, "jsbsim": _jsbsim_version(), "alpha_flown_rad": alpha, "note": TRUTH_NOTE,
           "mass_properties": mp, "sensor_errors": {k: {"bias": b, "scale": s} for k, (b, s) in ERRORS.items()},
           "derivatives": truth(alpha)}
    (out / "truth.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def _jsbsim_version() -> str:
    import jsbsim

    return str(jsbsim.__version__)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
