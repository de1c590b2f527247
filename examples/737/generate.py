"""Fly JSBSim's Boeing 737 (``737``) through a small flight-test programme; write the data delivery
(provider-style CSV files) and ``truth.json``.

What is flown: four records of 16 s at 50 Hz from a trimmed cruise (15 000 ft, 250 KCAS, about
Mach 0.5, wings level, four headings, gear and flaps up), in light Dryden turbulence (MIL-F-8785C,
JSBSim ``turb-type`` 3, ``severity`` 3: probability of exceedance 10⁻², "light"; 15 kt at 20 ft)
(no steady wind).  The model's yaw damper (rudder += r-aero above Mach 0.11) has no switch: it
stays on, and the recorded rudder is the surface's, damper included.

* ``bt01_elevator_3211``  elevator 3-2-1-1 (0.6 s unit pulse), heading 360°
* ``bt02_elevator_doublet`` elevator doublet (1.2 s + 1.2 s), heading 090°
* ``bt03_aileron_doublet`` aileron doublet (1.5 s + 1.5 s), heading 180°
* ``bt04_rudder_doublet`` rudder doublet (2 s + 2 s), heading 270°

What is recorded is what an airliner flight-test installation gives, in its own names and units: a
nose boom (α and β vanes, pitot), an IMU at the cockpit eye point, the AHRS, GPS ground velocity,
surface position transducers (the left aileron's), each engine's thrust from the data system's
engine model (``THRUST_L_LBF``, ``THRUST_R_LBF``) and the fuel totaliser.  Every channel carries
white noise; the sensor errors and noise levels are the global5000 example's (α vane +0.5° and
+3 %, β vane +0.3°, pitot +2 kt, pitch gyro −0.1 °/s, yaw gyro +0.1 °/s, lateral accelerometer
+0.005 g).  The loaded aircraft's mass, CG and inertias (JSBSim's at the test point: the empty
aircraft with the XML's fuel load, 10 000 + 10 000 + 4 000 lb) are the weight-and-balance sheet's,
``[constants]`` in ``mapping.toml``.

How the records are flown and recorded: ``examples/jsbsim_flight_test.py``.  The truth
(``truth.json``) is read from the aircraft's XML (defusedxml), not from the flight: see
``truth()``.  The pipeline never reads it; the tests score against it.

Run:  python examples/737/generate.py   (deterministic: JSBSim's and NumPy's seeds are fixed)
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import jsbsim_flight_test as ft  # noqa: E402  (examples/jsbsim_flight_test.py)

MODEL = "737"


# the global5000 example's flight test: programme, installation, noise levels and sensor errors
PROGRAMME = ft.twin_jet_programme(MODEL, "bt", seed=737)


def truth(alpha: float, mach: float) -> dict[str, float]:
    """Local derivatives of the 737 aero model at *alpha* [rad] and *mach*, β = 0, clean, out of ground effect."""
    fns = ft.aero_functions(MODEL)
    v = {k: ft.value(fns[k]) for k in ("CLde", "CYb", "Clb", "Clp", "Clr", "Cldr", "Cmalpha", "Cmq", "Cmadot",
                                        "Cnb", "Cnr", "Cndr")}
    d = {
        "CL_alpha": ft.slope(ft.table_rows(fns["CLalpha"]), alpha), "CL_de": v["CLde"],
        "Cm_alpha": v["Cmalpha"], "Cm_qhat": v["Cmq"], "Cm_adothat": v["Cmadot"],
        "Cm_de": ft.interp(ft.table_rows(fns["Cmde"]), mach),
        "CY_beta": v["CYb"],
        "Cl_beta": v["Clb"], "Cl_phat": v["Clp"], "Cl_rhat": v["Clr"], "Cl_da": ft.interp(ft.table_rows(fns["Clda"]), mach),
        "Cl_dr": v["Cldr"],
        "Cn_beta": v["Cnb"], "Cn_rhat": v["Cnr"], "Cn_dr": v["Cndr"], "Cn_phat": 0.0, "Cn_da": 0.0,
    }
    return {k: float(x) for k, x in d.items()}


TRUTH_NOTE = (
    "Local derivatives of JSBSim's 737 aerodynamics (aircraft/737/737.xml, read with defusedxml) at the "
    "mean angle of attack and Mach of the elevator records (alpha_flown, mach_flown), beta = 0, flaps, "
    "speedbrake, spoilers and gear up, out of ground effect: constants are the <value> of the linear "
    "functions (CLde, CYb, Clb, Clp, Clr, Cldr, Cmalpha, Cmq, Cmadot, Cnb, Cnr, Cndr); CL_alpha the slope "
    "of the table CLalpha at alpha_flown; Cm_de and Cl_da the tables Cmde and Clda at mach_flown; the model "
    "has no Cnp and no Cnda (0).  Axes: CL, CD, CY wind axes (LIFT, DRAG, SIDE), Cl Cm Cn body axes about "
    "AERORP; per rad and per nondimensional body rate (phat = p b/2V, qhat = q cbar/2V, rhat = r b/2V of "
    "the rates relative to the air); de, da, dr are fcs/elevator-pos-rad, fcs/left-aileron-pos-rad (the "
    "model's aileron), fcs/rudder-pos-rad (the yaw damper's part included)."
)


main = ft.script(PROGRAMME, HERE, truth, TRUTH_NOTE)

if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
