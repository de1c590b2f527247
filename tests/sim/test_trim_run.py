"""Trim and run the S-3B-class truth model: residuals, steady flight, the kernel = the derivative.

Known answers: a trim is a point where the state derivative vanishes (u̇ v̇ ẇ ṗ q̇ ṙ = 0 to
1e-8 is the issue's acceptance); flown from its trim with the trim controls the aircraft stays
in steady flight; a steady turn at ψ̇ has bank tan φ = ψ̇ V / g when coordinated (Stevens & Lewis
§3.6, exact for β = 0, γ = 0 only up to the α/θ coupling, so checked to 1 %).
"""

from __future__ import annotations

import numpy as np
import pytest
from _sim_helpers import cruise_inputs

from aerofit.errors import TrimError
from aerofit.sim import OUTPUT_NAMES, TrimCondition, evaluate, simulate
from aerofit.sim._integrate import run_one
from aerofit.sim._layout import N_OUT, N_STATE
from aerofit.sim.trim import trim_general, trim_longitudinal


@pytest.fixture(scope="module")
def inputs(aircraft):
    return cruise_inputs(aircraft, np.arange(0.0, 10.0, 0.02))


def test_longitudinal_trim_residual(truth_model, inputs):
    tr = trim_longitudinal(truth_model, inputs)
    # solved equations u̇ ẇ q̇ (the truth model's roll-off bias leaves ṗ: reported, not solved)
    assert np.max(np.abs(tr.residual[[0, 2, 4]])) < 1e-8
    assert tr.lateral_residual > 1e-3
    assert tr.phi == 0.0 and tr.beta == 0.0
    assert tr.theta == pytest.approx(tr.alpha)
    assert 30.0 < tr.n1 < 100.0


def test_general_trim_steady_flight(truth_model, inputs):
    tr = trim_general(truth_model, inputs)
    assert np.max(np.abs(tr.residual)) < 1e-8
    xdot, out = evaluate(truth_model, inputs.about_trim(tr), tr.x0)
    assert np.max(np.abs(xdot[3:6])) < 1e-8 and np.max(np.abs(xdot[10:13])) < 1e-8
    res = simulate(truth_model, inputs, tr, mode="increments")
    assert res.success
    # trimmed: after 10 s airspeed, alpha and rates are unchanged (truncation only)
    assert np.max(np.abs(res.output("V")[0] - 150.0)) < 1e-6
    assert np.max(np.abs(res.output("alpha")[0] - tr.alpha)) < 1e-8
    assert np.max(np.abs(res.states[0, :, 10:13])) < 1e-8


def test_steady_turn_and_sideslip(truth_model, inputs):
    turn = trim_general(truth_model, inputs, TrimCondition(V=150.0, h=3000.0, turn_rate=np.deg2rad(3.0)))
    assert np.max(np.abs(turn.residual)) < 1e-8
    assert np.tan(turn.phi) == pytest.approx(np.deg2rad(3.0) * 150.0 / truth_model.gravity, rel=0.01)
    res = simulate(truth_model, inputs, turn, mode="increments")
    psi = np.unwrap(res.output("psi")[0])
    rate = np.polyfit(res.t[0], psi, 1)[0]
    assert rate == pytest.approx(np.deg2rad(3.0), rel=1e-6)
    assert np.max(np.abs(res.output("phi")[0] - turn.phi)) < 1e-6
    slip = trim_general(truth_model, inputs, TrimCondition(V=150.0, h=3000.0, beta=np.deg2rad(4.0)))
    assert np.max(np.abs(slip.residual)) < 1e-8
    assert slip.beta == pytest.approx(np.deg2rad(4.0))
    # steady sideslip to the right needs left rudder... sign by the model: rudder and aileron nonzero
    assert abs(slip.controls["dr"]) > np.deg2rad(0.5) and abs(slip.phi) > np.deg2rad(0.1)
    res = simulate(truth_model, inputs, slip, mode="increments")
    assert np.max(np.abs(res.output("beta")[0] - slip.beta)) < 1e-7


def test_no_trim_raises_and_names_the_limit(truth_model, aircraft):
    t = np.arange(0.0, 1.0, 0.02)
    slow = cruise_inputs(aircraft, t, V=45.0, h=0.0, fuel=5000.0)
    with pytest.raises(TrimError, match="no trim found"):
        trim_longitudinal(truth_model, slow)


def test_kernel_matches_derivative(truth_model, inputs):
    """The batch kernel's outputs at t0 equal the stand-alone derivative (a regression: scratch
    arrays freed under reference-count-free views were reused by the aero model's allocations)."""
    tr = trim_general(truth_model, inputs)
    ins = inputs.about_trim(tr)
    th = np.ascontiguousarray(truth_model.theta0)
    act = np.ascontiguousarray(truth_model.active(ins.meta))
    S, O = np.empty((ins.n, N_STATE)), np.empty((ins.n, N_OUT))
    st, _ = run_one(np.array(tr.x0), np.ascontiguousarray(ins.U), ins.n, ins.dt, 1, th, act, truth_model.ca,
                    truth_model.pack(truth_model.uses_angle_rates(th)), *truth_model.thrust_arrays(), S, O)
    assert st == 0
    _, out = evaluate(truth_model, ins, tr.x0)
    np.testing.assert_allclose(O[0], [out[n] for n in OUTPUT_NAMES], rtol=1e-12, atol=1e-12)


def test_serial_and_parallel_batches_agree(truth_model, inputs):
    """The batch on numba's threads and on the calling thread: the same numbers, bit for bit
    (each trajectory is integrated by the same compiled run_one either way)."""
    tr = trim_general(truth_model, inputs)
    rng = np.random.default_rng(5)
    th = np.asarray(truth_model.theta0)[None, :] * (1 + 0.01 * rng.standard_normal((6, truth_model.n_params)))
    a = simulate(truth_model, inputs, tr, theta=th, mode="increments", parallel=False)
    b = simulate(truth_model, inputs, tr, theta=th, mode="increments", parallel=True)
    np.testing.assert_array_equal(a.outputs, b.outputs)
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.outputs[0], a.outputs[1])  # the parameter sets differ
