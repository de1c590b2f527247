"""JSBSim export flown in JSBSim (aero.export.jsbsim).

Known answer: JSBSim's own aerodynamic forces and moments, divided by its q̄ S (b, c̄), must equal
aerofit's evaluation of the same model (as tables, :func:`table_model`) on the states JSBSim
recorded (α, β, Mach, body rates, α̇, β̇, surfaces).  Both sides compute the same linear
interpolations in double precision, so the stated tolerance is 1e-9 on every coefficient;
a frame, sign, lever-arm or condition error shows up at 1e-3 or more.
"""

import numpy as np
import pytest

jsbsim = pytest.importorskip("jsbsim")

from aerofit.aero.export import table_model  # noqa: E402
from aerofit.aero.export.jsbsim import export_jsbsim, write_jsbsim_aircraft  # noqa: E402
from aerofit.aero.model import compute_variables  # noqa: E402
from aerofit.campaign import s3b  # noqa: E402
from aerofit.errors import ModelSpecError  # noqa: E402

FT = 0.3048

PROPS = ["aero/alpha-rad", "aero/beta-rad", "velocities/mach", "velocities/vt-fps", "aero/qbar-psf",
         "velocities/p-aero-rad_sec", "velocities/q-aero-rad_sec", "velocities/r-aero-rad_sec",
         "aero/alphadot-rad_sec", "aero/betadot-rad_sec", "fcs/elevator-pos-rad", "fcs/left-aileron-pos-rad",
         "fcs/right-aileron-pos-rad", "fcs/rudder-pos-rad", "fcs/spoiler-pos-rad", "fcs/flap-pos-rad",
         "fcs/flap-pos-deg", "gear/gear-pos-norm", "atmosphere/pressure-altitude",
         "forces/fbx-aero-lbs", "forces/fby-aero-lbs", "forces/fbz-aero-lbs",
         "moments/l-aero-lbsft", "moments/m-aero-lbsft", "moments/n-aero-lbsft",
         "metrics/Sw-sqft", "metrics/bw-ft", "metrics/cbarw-ft", "metrics/aero-rp-x-in", "metrics/aero-rp-y-in",
         "metrics/aero-rp-z-in", "inertia/cg-x-in", "inertia/cg-y-in", "inertia/cg-z-in"]


def fly(root, name, flap_deg, gear, seconds=4.0):
    """Elevator 3-2-1-1-like input, aileron and rudder sines from 10,000 ft, 250 kt; records PROPS."""
    fdm = jsbsim.FGFDMExec(str(root), None)
    fdm.set_debug_level(0)
    assert fdm.load_model(name)
    fdm["ic/h-sl-ft"], fdm["ic/vc-kts"], fdm["ic/alpha-deg"], fdm["ic/beta-deg"] = 10000.0, 250.0, 4.0, 1.0
    fdm["ic/q-rad_sec"] = 0.02
    fdm.run_ic()
    dt = fdm.get_delta_t()
    rec = {p: [] for p in PROPS}
    for i in range(int(seconds / dt)):
        t = i * dt
        step = 0.06 * (1 if t % 1.5 < 0.75 else -1) if t > 0.3 else 0.0
        fdm["fcs/elevator-pos-rad"] = step
        fdm["fcs/left-aileron-pos-rad"] = 0.05 * np.sin(2.1 * t)
        fdm["fcs/right-aileron-pos-rad"] = -0.05 * np.sin(2.1 * t)
        fdm["fcs/rudder-pos-rad"] = 0.04 * np.cos(1.7 * t)
        fdm["fcs/spoiler-pos-rad"] = max(0.0, 0.1 * np.sin(2.1 * t))
        fdm["fcs/flap-pos-deg"] = flap_deg
        fdm["gear/gear-pos-norm"] = 1.0 if gear == "down" else 0.0
        fdm.run()
        for p in PROPS:
            rec[p].append(fdm[p])
    return {k: np.array(v) for k, v in rec.items()}


def aerofit_side(model, ac, rec, meta):
    V = rec["velocities/vt-fps"] * FT
    ch = {"V": V, "alpha": rec["aero/alpha-rad"], "beta": rec["aero/beta-rad"], "mach": rec["velocities/mach"],
          "p": rec["velocities/p-aero-rad_sec"], "q": rec["velocities/q-aero-rad_sec"], "r": rec["velocities/r-aero-rad_sec"],
          "alpha_dot": rec["aero/alphadot-rad_sec"], "beta_dot": rec["aero/betadot-rad_sec"],
          "de": rec["fcs/elevator-pos-rad"], "dr": rec["fcs/rudder-pos-rad"], "dsp": rec["fcs/spoiler-pos-rad"],
          "da": 0.5 * (rec["fcs/left-aileron-pos-rad"] - rec["fcs/right-aileron-pos-rad"]),
          "dF": rec["fcs/flap-pos-rad"], "dLG": rec["gear/gear-pos-norm"], "qbar": rec["aero/qbar-psf"] * 47.88025898,
          "h": rec["atmosphere/pressure-altitude"] * FT}
    for k in ("dH", "det", "dtr", "dpylon"):
        ch[k] = np.zeros_like(V)
    g = ac.geometry
    x = compute_variables(ch, g.b, g.cbar, meta, needed=model.required_variables())
    return model.body_coefficients(x, meta)


def jsbsim_side(rec):
    """Body-axis coefficients from JSBSim's forces and moments, all in JSBSim's own (English) units."""
    qS = rec["aero/qbar-psf"] * rec["metrics/Sw-sqft"]
    F = np.stack([rec[f"forces/fb{a}-aero-lbs"] for a in "xyz"], axis=1)
    M_cg = np.stack([rec[f"moments/{a}-aero-lbsft"] for a in "lmn"], axis=1)
    # JSBSim reports moments about the CG; the model's are about AERORP.  Lever arm CG -> AERORP in
    # body axes from JSBSim's structural frame (x aft, z up, inches)
    d = np.stack([rec[f"metrics/aero-rp-{a}-in"] - rec[f"inertia/cg-{a}-in"] for a in "xyz"], axis=1) / 12.0
    r = d * np.array([-1.0, 1.0, -1.0])
    M_ref = M_cg - np.cross(r, F)
    C = np.empty((qS.size, 6))
    C[:, :3] = F / qS[:, None]
    C[:, 3] = M_ref[:, 0] / (qS * rec["metrics/bw-ft"])
    C[:, 4] = M_ref[:, 1] / (qS * rec["metrics/cbarw-ft"])
    C[:, 5] = M_ref[:, 2] / (qS * rec["metrics/bw-ft"])
    return C


@pytest.mark.parametrize(("which", "frame", "flap", "gear"), [
    ("baseline", "wind", 0.0, "up"),
    ("baseline", "stability", 25.0, "down"),
    ("truth", "wind", 35.0, "down"),
])
def test_jsbsim_flies_the_export_and_matches_aerofit(tmp_path, which, frame, flap, gear):
    model = s3b.baseline_model() if which == "baseline" else s3b.truth_model()
    ac = s3b.aircraft()
    root = write_jsbsim_aircraft(model, ac, tmp_path, "s3b", frame=frame)
    rec = fly(root, "s3b", flap, gear)
    n = rec["aero/qbar-psf"].size
    assert n > 400 and np.all(np.isfinite(rec["forces/fbz-aero-lbs"]))
    # the maneuver really exercises the model: alpha and beta move, rates are non-zero
    assert np.ptp(rec["aero/alpha-rad"]) > 0.01 and np.ptp(rec["velocities/p-aero-rad_sec"]) > 0.01
    assert np.allclose(rec["fcs/flap-pos-deg"], flap)
    meta = {"flap_deg": flap, "gear": gear}
    want = aerofit_side(table_model(model), ac, rec, meta)
    got = jsbsim_side(rec)
    err = np.max(np.abs(got - want), axis=0)
    assert np.all(err < 1e-9), dict(zip(["CX", "CY", "CZ", "Cl", "Cm", "Cn"], err, strict=True))
    # and the configuration terms mattered: the cruise model differs by far more than the tolerance
    if flap:
        other = aerofit_side(table_model(model), ac, rec, {"flap_deg": 0.0, "gear": "up"})
        assert np.max(np.abs(other - want)) > 1e-3


def test_jsbsim_export_refuses_bad_arguments(tmp_path):
    m = s3b.baseline_model()
    with pytest.raises(ModelSpecError, match="frame"):
        export_jsbsim(m, tmp_path / "a.xml", frame="body")
    with pytest.raises(ModelSpecError, match="not an aerofit variable"):
        export_jsbsim(m, tmp_path / "a.xml", properties={"elevator": "fcs/x"})


TRAJ_PROPS = ["attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad", "position/h-sl-ft", "velocities/p-rad_sec",
              "velocities/q-rad_sec", "velocities/r-rad_sec", "simulation/sim-time-sec"]


def _aerofit_flight(model, ac, rec):  # type: ignore[no-untyped-def]
    """aerofit's simulation of *model* from JSBSim's first recorded state, driven by its surfaces."""
    from aerofit.sim import SimModel, build_inputs, simulate
    from aerofit.sim.eom import initial_state

    t = rec["simulation/sim-time-sec"] - rec["simulation/sim-time-sec"][0]
    n = t.size
    ch = {"de": rec["fcs/elevator-pos-rad"], "da": 0.5 * (rec["fcs/left-aileron-pos-rad"] - rec["fcs/right-aileron-pos-rad"]),
          "dr": rec["fcs/rudder-pos-rad"], "dsp": rec["fcs/spoiler-pos-rad"], "dF": rec["fcs/flap-pos-rad"],
          "dLG": rec["gear/gear-pos-norm"], "fuel_mass": np.zeros(n)}  # the export's mass: fuel_mass=0
    ch.update({k: np.zeros(n) for k in ("dH", "det", "dtr", "dpylon")})
    ins = build_inputs(ac, t=t, channels=ch, meta={"flap_deg": 0.0, "gear": "up", "spoiler_interconnect": False},
                       thrust="none")  # the exported aircraft has no engines
    x0 = initial_state(rec["velocities/vt-fps"][0] * FT, rec["aero/alpha-rad"][0], rec["aero/beta-rad"][0],
                       rec["attitude/phi-rad"][0], rec["attitude/theta-rad"][0], rec["attitude/psi-rad"][0],
                       rec["velocities/p-rad_sec"][0], rec["velocities/q-rad_sec"][0], rec["velocities/r-rad_sec"][0],
                       h=rec["position/h-sl-ft"][0] * FT)
    res = simulate(SimModel(ac, aero=table_model(model)), ins, x0, mode="absolute")
    assert not res.diverged[0]
    return {c: res.output(c)[0] for c in ("p", "q", "r", "alpha", "beta", "V", "phi", "theta")}


def test_jsbsim_trajectory_of_the_export_matches_aerofit_simulation(tmp_path):
    """JSBSim flies the exported truth model (its own equations of motion, round rotating earth,
    its integrators); aerofit flies the same model from JSBSim's first state with its recorded
    surfaces.  Tolerance: 3 % of each channel's range over 4 s.  Measured: p 0.6 %, q 2.2 %,
    r 0.8 %, α 1.1 %, β 0.9 %, V 1.0 %, φ 1.1 %, θ 0.7 % — the largest at the elevator's square-wave
    switches (JSBSim holds each step's value, aerofit interpolates between samples) plus
    JSBSim's latitude-dependent gravity and earth rate.  A model error the size of the
    baseline's flaws (10–40 % in single derivatives) leaves the band (checked)."""
    ac = s3b.aircraft()
    root = write_jsbsim_aircraft(s3b.truth_model(), ac, tmp_path, "s3b", frame="wind")
    old = list(PROPS)
    PROPS.extend(TRAJ_PROPS)
    try:
        rec = fly(root, "s3b", 0.0, "up", seconds=4.0)
    finally:
        PROPS[:] = old
    flight = {"p": rec["velocities/p-rad_sec"], "q": rec["velocities/q-rad_sec"], "r": rec["velocities/r-rad_sec"],
              "alpha": rec["aero/alpha-rad"], "beta": rec["aero/beta-rad"], "V": rec["velocities/vt-fps"] * FT,
              "phi": rec["attitude/phi-rad"], "theta": rec["attitude/theta-rad"]}

    def rel_err(sim):  # type: ignore[no-untyped-def]
        return {c: float(np.max(np.abs(sim[c] - flight[c])) / np.ptp(flight[c])) for c in flight}

    same = rel_err(_aerofit_flight(s3b.truth_model(), ac, rec))
    assert all(v < 0.03 for v in same.values()), same
    flawed = rel_err(_aerofit_flight(s3b.baseline_model(), ac, rec))
    assert max(flawed.values()) > 0.1, flawed
