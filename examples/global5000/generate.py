"""Fly JSBSim's Bombardier Global 5000 (``global5000``) through a small flight-test programme;
write the data delivery (provider-style CSV files) and ``truth.json``.

What is flown: four records of 16 s at 50 Hz from a trimmed cruise (15 000 ft, 250 KCAS, about
Mach 0.5, wings level, four headings), yaw damper off (as for identification maneuvers), in light
Dryden turbulence (MIL-F-8785C, JSBSim ``turb-type`` 3, ``severity`` 3: probability of
exceedance 10⁻², "light"; 15 kt at 20 ft) (no steady wind):

* ``fl01_elevator_3211``  elevator 3-2-1-1 (0.6 s unit pulse), heading 360°
* ``fl02_elevator_doublet`` elevator doublet (1.2 s + 1.2 s), heading 090°
* ``fl03_aileron_doublet`` aileron doublet (1.5 s + 1.5 s), heading 180°
* ``fl04_rudder_doublet`` rudder doublet (2 s + 2 s), heading 270°

What is recorded is what a business-jet flight-test installation gives, in its own names and
units: a nose boom (α and β vanes, pitot), an IMU at the cockpit eye point (18 m ahead of the
CG), the AHRS, GPS ground velocity, surface position transducers (the left aileron's), each
engine's thrust from the engine model of the data system (``THRUST_L_LBF``, ``THRUST_R_LBF``) and
the fuel totaliser.  Every channel carries white noise; the α vane reads 0.5° high and 3 % large,
the β vane 0.3° high, the pitot 2 kt high, the pitch gyro −0.1 °/s, the yaw gyro 0.1 °/s, the
lateral accelerometer 0.005 g.  The loaded aircraft's mass and CG follow from the aircraft's
mass model (operating empty aircraft with its payload, three tanks) and the recorded fuel; its
inertias are the weight-and-balance sheet's, ``[constants]`` in ``mapping.toml``.

How the records are flown and recorded: ``examples/jsbsim_flight_test.py``.  The truth
(``truth.json``) is read from the aircraft's XML (defusedxml), not from the flight: see
``truth()``.  The pipeline never reads it; the tests score against it.

Run:  python examples/global5000/generate.py   (deterministic: JSBSim's and NumPy's seeds are fixed)
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import jsbsim_flight_test as ft  # noqa: E402  (examples/jsbsim_flight_test.py)

MODEL = "global5000"


def _load(fdm) -> None:  # type: ignore[no-untyped-def]
    for k in range(3):  # an hour after take-off: 7300 of 8098 lb in each tank
        fdm[f"propulsion/tank[{k}]/contents-lbs"] = 7300.0


def _start(fdm) -> None:  # type: ignore[no-untyped-def]
    fdm["fcs/yaw-damper-enable"] = 0
    ft.start_twin_jet(fdm)


PROGRAMME = ft.twin_jet_programme(MODEL, "fl", seed=5000, setup=_load, start=_start)


def truth(alpha: float, mach: float) -> dict[str, float]:
    """Local derivatives of the global5000 aero model at *alpha* [rad] and *mach*, β = 0, clean."""
    fns = ft.aero_functions(MODEL)
    v = {k: ft.value(fns[k]) for k in ("Lift_elevator", "Side_beta", "Roll_beta", "Roll_damp", "Roll_yaw",
                                        "Roll_aileron", "Roll_rudder", "Pitch_alpha", "Pitch_damp", "Pitch_alphadot",
                                        "Yaw_beta", "Yaw_damp", "Yaw_rudder", "Yaw_aileron")}
    d = {
        "CL_alpha": ft.slope(ft.table_rows(fns["Lift_alpha"]), alpha), "CL_de": v["Lift_elevator"],
        "Cm_alpha": v["Pitch_alpha"], "Cm_qhat": v["Pitch_damp"], "Cm_adothat": v["Pitch_alphadot"],
        "Cm_de": ft.interp(ft.table_rows(fns["Pitch_elevator"]), mach),
        "CY_beta": v["Side_beta"],
        "Cl_beta": v["Roll_beta"], "Cl_phat": v["Roll_damp"], "Cl_rhat": v["Roll_yaw"], "Cl_da": v["Roll_aileron"],
        "Cl_dr": v["Roll_rudder"],
        "Cn_beta": v["Yaw_beta"], "Cn_rhat": v["Yaw_damp"], "Cn_dr": v["Yaw_rudder"], "Cn_da": v["Yaw_aileron"],
    }
    return {k: float(x) for k, x in d.items()}


TRUTH_NOTE = (
    "Local derivatives of JSBSim's global5000 aerodynamics (aircraft/global5000/global5000.xml, read with "
    "defusedxml) at the mean angle of attack and Mach of the elevator records (alpha_flown, mach_flown), "
    "beta = 0, flaps, spoilers and gear up, out of ground effect: constants are the <value> of the linear "
    "functions (Lift_elevator, Side_beta, Roll_beta, Roll_damp, Roll_yaw, Roll_aileron, Roll_rudder, "
    "Pitch_alpha, Pitch_damp, Pitch_alphadot, Yaw_beta, Yaw_damp, Yaw_rudder, Yaw_aileron); CL_alpha the "
    "slope of the table Lift_alpha at alpha_flown; Cm_de the table Pitch_elevator at mach_flown.  Axes: CL, "
    "CD, CY wind axes (LIFT, DRAG, SIDE), Cl Cm Cn body axes about AERORP; per rad and per nondimensional "
    "body rate (phat = p b/2V, qhat = q cbar/2V, rhat = r b/2V of the rates relative to the air); de, da, dr "
    "are fcs/elevator-pos-rad, fcs/left-aileron-pos-rad (the model's aileron), fcs/rudder-pos-rad."
)


main = ft.script(PROGRAMME, HERE, truth, TRUTH_NOTE)

if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
