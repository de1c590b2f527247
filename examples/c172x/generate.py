"""Fly JSBSim's Cessna 172 (``c172x``) through a small flight-test programme; write the data
delivery (provider-style CSV files) and ``truth.json``.

What is flown: four records of 16 s at 50 Hz from a trimmed cruise (5500 ft, 100 KCAS, wings
level, four headings), in light Dryden turbulence (MIL-F-8785C, JSBSim ``turb-type`` 3,
``severity`` 2: probability of exceedance 10⁻¹, 15 kt at 20 ft) (no steady wind):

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

How the records are flown and recorded: ``examples/jsbsim_flight_test.py``.

The truth (``truth.json``) is read from the aircraft's XML (defusedxml), not from the flight:
see ``truth()``.  The pipeline never reads it; the tests score against it.

Run:  python examples/c172x/generate.py   (deterministic: JSBSim's and NumPy's seeds are fixed)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import jsbsim_flight_test as ft  # noqa: E402  (examples/jsbsim_flight_test.py)

MODEL = "c172x"

# record id, maneuver type, heading [deg], control, input (time → normalised command)
_unit = 0.45


# The c172x elevator actuator has a hysteresis of 0.05 rad: after a pulse the surface stays 1.43 deg
# off trim (and the aircraft dives or climbs away).  The pilot's last, small pulse the other way
# (1.43 deg: 1.43/23 of the positive and 1.43/28 of the negative command range) puts it back.
_HYST_UP, _HYST_DOWN = 1.43 / 23.0, -1.43 / 28.0


def _elevator(amplitude: float, widths: list[float], signs: list[float]):  # type: ignore[no-untyped-def]
    end = 1.5 + sum(widths)
    reset = _HYST_UP if signs[-1] < 0 else _HYST_DOWN
    return lambda t: amplitude * ft.pulses(t, 1.5, widths, signs) + (reset if end + 0.3 <= t < end + 0.6 else 0.0)


MANEUVERS = [
    ("tp01_elevator_3211", "elevator_3211", 0.0, "elevator",
     _elevator(0.24, [3 * _unit, 2 * _unit, _unit, _unit], [1, -1, 1, -1])),
    ("tp02_elevator_doublet", "elevator_doublet", 90.0, "elevator", _elevator(0.22, [0.8, 0.8], [-1, 1])),
    ("tp03_aileron_doublet", "aileron_doublet", 180.0, "aileron",
     lambda t: 0.35 * ft.pulses(t, 1.5, [1.0, 1.0], [1, -1])),
    ("tp04_rudder_doublet", "rudder_doublet", 270.0, "rudder",
     lambda t: 0.45 * ft.pulses(t, 1.5, [1.5, 1.5], [1, -1])),
]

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




def _load(fdm) -> None:  # type: ignore[no-untyped-def]
    fdm["inertia/pointmass-weight-lbs[5]"] = 0.0  # the asymmetric "PesticideBomb" store off


def _start(fdm) -> None:  # type: ignore[no-untyped-def]
    fdm["fcs/mixture-cmd-norm"] = 0.87
    fdm["fcs/throttle-cmd-norm"] = 0.75
    fdm["propulsion/magneto_cmd"] = 3
    fdm["propulsion/set-running"] = -1


PROGRAMME = ft.Programme(
    model=MODEL, altitude_ft=5500.0, vc_kts=100.0, maneuvers=MANEUVERS,
    boom_in=(-10.0, -200.0, 58.0),  # the air-data boom at the left wing tip, ahead of the leading edge
    controls={"ELEV_DEG": "fcs/elevator-pos-rad", "AIL_DEG": "fcs/effective-aileron-pos",
              "RUD_DEG": "fcs/rudder-pos-rad"},
    thrust={"THRUST_LBF": "propulsion/engine/thrust-lbs"},
    noise=NOISE, errors=ERRORS, seed=172,
    severity=2,  # MIL-F-8785C probability of exceedance 1e-1 (README: why not the 1e-2 'light' curve)
    setup=_load, start=_start,
)


def truth(alpha: float, mach: float) -> dict[str, float]:
    """Local derivatives of the c172x aero model at angle of attack *alpha* [rad], β = 0, flaps up."""
    fns = ft.aero_functions(MODEL)
    wbh = ft.table_rows(fns["CLwbh"])[1:]  # rows alpha-rad; column 1: stall-hyst-norm 0
    cla = next(k for k, td in enumerate(fns["CLalpha"].iter("tableData")) if td.get("breakPoint") == "0")
    cla_rows = ft.table_rows(fns["CLalpha"], cla)  # flaps 0: rows alpha-deg, columns beta-deg
    beta0 = cla_rows[0].index(0.0) + 1

    def cl_static(a: float) -> float:  # CLwbh(alpha) + alpha · CLalpha(alpha-deg, beta 0, flap 0)
        return ft.interp(wbh, a) + a * ft.interp(cla_rows[1:], np.degrees(a), beta0)

    da = 0.5 * np.radians(1.0)
    cl_alpha = (cl_static(alpha + da) - cl_static(alpha - da)) / (2 * da)
    v = {k: ft.value(fns[k]) for k in ("CLDe", "CLq", "CLadot", "Cmo", "Cmalpha", "Cmq", "Cmadot", "Cmde", "CYdr",
                                        "CYda", "CYp", "CYr", "Clp", "Clda", "Cldr", "Cnp", "Cnr", "Cnda", "Cndr")}
    d = {
        "CL_alpha": cl_alpha, "CL_de": v["CLDe"], "CL_qhat": v["CLq"], "CL_adothat": v["CLadot"],
        "CL_0": cl_static(alpha) - cl_alpha * alpha,
        "Cm_0": v["Cmo"], "Cm_alpha": v["Cmalpha"], "Cm_qhat": v["Cmq"], "Cm_adothat": v["Cmadot"], "Cm_de": v["Cmde"],
        "CY_beta": ft.slope(ft.table_rows(fns["CYb"]), 0.0), "CY_dr": v["CYdr"], "CY_da": v["CYda"],
        "CY_phat": v["CYp"], "CY_rhat": v["CYr"],
        "Cl_beta": ft.slope(ft.table_rows(fns["Clb"]), 0.0), "Cl_phat": v["Clp"],
        "Cl_rhat": ft.interp(ft.table_rows(fns["Clr"]), alpha), "Cl_da": v["Clda"], "Cl_dr": v["Cldr"],
        "Cn_beta": ft.slope(ft.table_rows(fns["Cnb"]), 0.0), "Cn_phat": v["Cnp"], "Cn_rhat": v["Cnr"],
        "Cn_da": v["Cnda"], "Cn_dr": v["Cndr"],
    }
    return {k: float(x) for k, x in d.items()}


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


main = ft.script(PROGRAMME, HERE, truth, TRUTH_NOTE)

if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
