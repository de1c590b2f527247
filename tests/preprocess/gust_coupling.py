"""Reference-campaign blocks flown with one vertical gust coupled to the aircraft, seen by the
air data alone, or absent (``benchmarks/fe_calibration_gust_coupling.py`` and
``test_compatibility_filter_error.py``).

The gust series is the campaign's Dryden vertical component (its intensity and seed per
maneuver), or a first-order Gauss–Markov series of the same intensity and seed with the
calibration's correlation time, as a vertical (NED) wind gust, one of the filter-error
calibration's own gust states:

* ``coupled``: the gust is the air mass's: it drives the aircraft (its aerodynamics, and so the
  accelerometers) and the air data, as in flight;
* ``decoupled``: the aircraft flies in still air and the air data alone see the gust (the vanes'
  angles and the pitot's Mach number from the air velocity less the gust rotated to body axes):
  the calibration's model, in which the gust is independent of the accelerations the
  kinematics integrate;
* ``still``: no gust anywhere.

Everything else (sensor errors, noise, dropouts, seeds) is the campaign's.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

VARIANTS = ("coupled", "decoupled", "still")


def _vertical_gust(ins: Any, env: Any, shape: str) -> np.ndarray:
    """The vertical gust series for *env* on the inputs' grid: the campaign's Dryden series (its
    w component), or a first-order Gauss–Markov one of the same intensity and seed with the
    calibration's correlation time (``gust_time_constant``, 5 s): the filter's own gust model."""
    t = np.asarray(ins.t, float)
    if shape == "dryden":
        from aerofit.sim.turbulence import Dryden, dryden_gusts

        turb = Dryden(intensity=env.turbulence_sigma, seed=env.turbulence_seed)
        return dryden_gusts(t, ins.initial.V, ins.initial.h, turb)[:, 2]
    from aerofit.preprocess import CompatibilityOptions

    phi = np.exp(-(t[1] - t[0]) / CompatibilityOptions().gust_time_constant)
    w = np.random.default_rng(env.turbulence_seed).standard_normal(t.size)
    g = np.empty(t.size)
    g[0] = env.turbulence_sigma * w[0]
    for k in range(1, t.size):
        g[k] = phi * g[k - 1] + env.turbulence_sigma * np.sqrt(1.0 - phi * phi) * w[k]
    return g


def gusty_air_data(outputs: np.ndarray, g_down: np.ndarray) -> np.ndarray:
    """The simulator's outputs with the air data (vanes, pitot, total temperature) seeing a
    vertical wind gust *g_down* (NED, positive down) the aircraft does not: the gust, rotated to
    body axes, is taken off the air velocity at the sensors (each vane's own angle at the CG's
    airspeed), the pitot's Mach number scaled by the speed ratio."""
    from aerofit.frames import euler_to_dcm
    from aerofit.sim._layout import O

    out = np.array(outputs)
    gb = euler_to_dcm(out[:, O["phi"]], out[:, O["theta"]], out[:, O["psi"]])[:, :, 2] * g_down[:, None]
    V, av, bv = out[:, O["V"]], out[:, O["alpha_vane"]], out[:, O["beta_vane"]]
    u, v, w = V * np.cos(bv) * np.cos(av) - gb[:, 0], V * np.sin(bv) - gb[:, 1], V * np.cos(bv) * np.sin(av) - gb[:, 2]
    speed = np.sqrt(u * u + v * v + w * w)
    out[:, O["alpha_vane"]] = np.arctan2(w, u)
    out[:, O["beta_vane"]] = np.arcsin(v / speed)
    ps, pt, tt = out[:, O["p_static"]], out[:, O["p_total"]], out[:, O["T_total"]]
    m2 = 5.0 * ((pt / ps) ** (2.0 / 7.0) - 1.0)  # the pitot's Mach number (subsonic, γ = 1.4)
    m2g = m2 * (speed / V) ** 2
    out[:, O["p_total"]] = ps * (1.0 + 0.2 * m2g) ** 3.5
    out[:, O["T_total"]] = tt / (1.0 + 0.2 * m2) * (1.0 + 0.2 * m2g)
    return out


def generate(out: Path, variant: str, seed: int, blocks: list[str], shape: str) -> None:
    """Generate the campaign's *blocks* into *out* with the gust of *variant*."""
    import aerofit.campaign.fly as fly
    import aerofit.campaign.generate as gen
    from aerofit.campaign.generate import generate_campaign
    from aerofit.sim._layout import I_WIND

    gusts: dict[str, np.ndarray] = {}
    real_inputs, real_record = fly._inputs, gen.record

    def inputs(aircraft, mp, env, *a, **kw):  # type: ignore[no-untyped-def]
        ins = real_inputs(aircraft, mp, dataclasses.replace(env, turbulence_sigma=0.0), *a, **kw)
        if variant == "still" or env.turbulence_sigma <= 0:
            return ins
        g = _vertical_gust(ins, env, shape)
        if variant == "coupled":  # the gust is the air mass's: it drives the aircraft and the sensors
            U = np.array(ins.U)
            U[:, I_WIND + 2] += g
            return dataclasses.replace(ins, U=U)
        gusts[mp.maneuver_id] = g
        return ins

    def record(fm, *a, **kw):  # type: ignore[no-untyped-def]
        g = gusts.get(fm.plan.maneuver_id)
        if g is not None:
            fm = dataclasses.replace(fm, outputs=gusty_air_data(fm.outputs, g))
        return real_record(fm, *a, **kw)

    fly._inputs, gen.record = inputs, record
    try:
        generate_campaign(out, seed=seed, blocks=blocks)
    finally:
        fly._inputs, gen.record = real_inputs, real_record
