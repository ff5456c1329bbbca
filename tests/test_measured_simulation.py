"""``ofmpc.simulate`` with a measured disturbance, apart from the unmeasured ones."""

from __future__ import annotations

import control
import numpy as np
import pytest

import ofmpc
from ofmpc.exceptions import DimensionError
from ofmpc.plants import as_plant


def _model() -> ofmpc.ARXModel:
    return ofmpc.ARXModel(a=[-1.5, 0.6], b=[0.1, 0.05], bv=[0.0, 0.2, 0.1], dt=1.0)


def test_arx_plant_takes_v_as_its_last_inputs():
    m = _model()
    plant = as_plant(m)
    assert plant.nu == 2
    rng = np.random.default_rng(0)
    u, v = rng.standard_normal((25, 1)), rng.standard_normal((25, 1))
    ys = []
    for k in range(25):
        ys.append(plant.output())
        plant.advance(np.array([u[k, 0], v[k, 0]]))
    np.testing.assert_allclose(np.array(ys), m.simulate(u, v=v), atol=1e-12)


def test_feedback_only_controller_against_a_disturbed_plant():
    """A controller without Bv sees v only through y; the plant is driven by it."""
    m = _model()
    mpc = ofmpc.MPC(m.without_disturbances(), N=10, Qu=0.3)
    v = np.where(np.arange(80) >= 5, 1.0, 0.0)
    traj = ofmpc.simulate(mpc, m, 80, measured_disturbance=v)
    np.testing.assert_array_equal(traj.measured_disturbance[:, 0], v)
    # replay: the plant's output is the model's response to (u, v)
    np.testing.assert_allclose(traj.y_true, m.simulate(traj.u, v=v[:, None]), atol=1e-12)
    assert abs(traj.e[-1, 0]) < 1e-6  # offset-free on feedback alone


def test_disturbance_inputs_pick_the_plant_columns():
    sys = control.tf([[[1.0], [2.0]]], [[[1.0, 1.0], [1.0, 3.0]]])
    model = ofmpc.ARXModel.from_control(sys, dt=0.2, disturbance_inputs=[0])
    plant_model = ofmpc.ARXModel.from_control(sys, dt=0.2)
    mpc = ofmpc.MPC(model.without_disturbances(), N=8, Qu=0.1)
    v = np.where(np.arange(40) >= 3, 0.5, 0.0)  # from rest at zero, as the model below
    traj = ofmpc.simulate(mpc, sys, 40, measured_disturbance=v, disturbance_inputs=[0])
    both = np.column_stack([traj.measured_disturbance[:, 0], traj.u[:, 0]])
    np.testing.assert_allclose(traj.y_true, plant_model.simulate(both), atol=1e-9)


def test_simulate_refuses_inconsistent_disturbance_set_ups():
    m = _model()
    plain = m.without_disturbances()
    mpc = ofmpc.MPC(plain, N=5)
    with pytest.raises(DimensionError, match="give measured_disturbance="):
        ofmpc.simulate(mpc, m, 5)
    with pytest.raises(DimensionError, match="measured_disturbance: the plant has 1 inputs"):
        ofmpc.simulate(mpc, plain, 5, measured_disturbance=1.0)
    with pytest.raises(DimensionError, match="disturbance_inputs: expected 2 indices"):
        two = ofmpc.ARXModel(A=m.A, B=np.concatenate([m.B, m.Bv, m.Bv], axis=2))
        ofmpc.simulate(mpc, two, 5, measured_disturbance=[1.0, 1.0], disturbance_inputs=[1])
    with pytest.raises(DimensionError, match="measured_disturbance: expected"):
        ofmpc.simulate(mpc, m, 5, measured_disturbance=np.zeros((5, 2)))
