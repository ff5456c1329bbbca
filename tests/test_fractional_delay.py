"""Fractional dead time (issue 12, item 2): exact ZOH sampling with a delay that is not a
multiple of dt, in ``ARXModel.from_control`` and in ``ControlPlant``.

The reference is independent of the fractional formulas: a fine-step simulation at
``h = dt / M`` with the delay a whole number of fine steps (plain ZOH at ``h``, the input
held for ``M`` fine steps), sampled every ``M`` steps.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings

import ofmpc
from ofmpc.conversion import zoh_fractional
from ofmpc.exceptions import ConfigurationError, DimensionError
from ofmpc.plants import ControlPlant
from ofmpc.testing import strategies as ost

DT = 0.1
M = 20  # fine steps per sample
TOL = 1e-9


def fine_siso(sys: control.TransferFunction, u: np.ndarray, delay: float, dt: float) -> np.ndarray:
    """Samples y_k of a continuous SISO element driven by the held u_k delayed by
    ``delay`` samples, by plain ZOH on a grid ``dt / M`` (the delay: whole fine steps)."""
    ss = control.tf2ss(sys)
    A, B, C = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C))
    nx = A.shape[0]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, nx + 1))]]) * (dt / M))
    Ph, Gh = E[:nx, :nx], E[:nx, nx:]
    shift = int(round(delay * M))
    assert abs(shift - delay * M) < 1e-9, "the delay must be whole fine steps"
    u_fine = np.repeat(u, M)
    x = np.zeros(nx)
    y = np.empty(u.size)
    for m in range(u.size * M):
        if m % M == 0:
            y[m // M] = (C @ x)[0]
        um = u_fine[m - shift] if m >= shift else 0.0
        x = Ph @ x + Gh[:, 0] * um
    return y


def fine_mimo(G: control.TransferFunction, u: np.ndarray, delay: np.ndarray,
              dt: float) -> np.ndarray:
    """Element by element: y_i = sum_j G_ij (u_j delayed by delay[i, j])."""
    ny, nu = G.noutputs, G.ninputs
    y = np.zeros((u.shape[0], ny))
    for i in range(ny):
        for j in range(nu):
            el = control.tf(G.num[i][j], G.den[i][j])
            if np.any(el.num[0][0]):
                y[:, i] += fine_siso(el, u[:, j], float(delay[i, j]), dt)
    return y


def plant_response(plant: ControlPlant, u: np.ndarray) -> np.ndarray:
    plant.reset()
    y = np.empty((u.shape[0], plant.ny))
    for k in range(u.shape[0]):
        y[k] = plant.output()
        plant.advance(u[k])
    return y


def excitation(K: int, nu: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(K, nu))


SISO = [
    (control.tf([1], [1, 2, 1]), DT),  # the paper's eq. (33)
    (control.tf([10], [0.1, 1, 0]), 0.01),  # the DC servo: an integrator
    (control.tf([2, 1], [1, 3, 4, 2]), DT),
]


@pytest.mark.parametrize(("sys", "dt"), SISO)
@pytest.mark.parametrize("delay", [0.35, 1.0, 2.3, 8.1])
def test_siso_model_and_plant_match_a_fine_step_simulation(sys, dt, delay):
    u = excitation(120, 1)
    ref = fine_siso(sys, u[:, 0], delay, dt)
    model = ofmpc.ARXModel.from_control(sys, dt=dt, delay=delay)
    np.testing.assert_allclose(model.simulate(u)[:, 0], ref, rtol=0, atol=TOL)
    plant = ControlPlant(sys, dt=dt, delay=delay)
    np.testing.assert_allclose(plant_response(plant, u)[:, 0], ref, rtol=0, atol=TOL)


def test_fractional_part_adds_one_b_coefficient():
    sys = control.tf([1], [1, 2, 1])
    whole = ofmpc.ARXModel.from_control(sys, dt=DT, delay=2)
    frac = ofmpc.ARXModel.from_control(sys, dt=DT, delay=2.3)
    assert whole.n == 4 and frac.n == 5
    np.testing.assert_array_equal(frac.b[:2], 0.0)  # whole samples of dead time
    np.testing.assert_allclose(frac.a[:2], whole.a[:2], rtol=1e-12)
    # the same steady-state gain: a dead time does not change it
    np.testing.assert_allclose(frac.dcgain(), whole.dcgain(), rtol=1e-10)


def test_delay_close_to_an_integer_is_that_integer():
    sys = control.tf([1], [1, 2, 1])
    a = ofmpc.ARXModel.from_control(sys, dt=DT, delay=0.3 / 0.1)  # 2.9999999999999996
    b = ofmpc.ARXModel.from_control(sys, dt=DT, delay=3)
    np.testing.assert_array_equal(a.B, b.B)


def test_fractional_sampling_is_continuous_in_the_delay():
    A = np.array([[0.0, 1.0], [-1.0, -2.0]])
    B = np.array([[0.0], [1.0]])
    Phi, G0, G1 = zoh_fractional(A, B, DT, 0.0)
    np.testing.assert_array_equal(G1, 0.0)
    for phi in (1e-9, 0.5, 1 - 1e-9):
        Phi_f, G0f, G1f = zoh_fractional(A, B, DT, phi)
        np.testing.assert_allclose(Phi_f, Phi, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(G0f + G1f, G0, rtol=1e-12, atol=1e-16)
    _, G0f, G1f = zoh_fractional(A, B, DT, 1 - 1e-9)  # nearly one more sample
    np.testing.assert_allclose(G1f, G0, atol=1e-10)


def mimo_tf() -> control.TransferFunction:
    return control.tf(
        [[[1.0], [0.5]], [[0.8], [2.0]]],
        [[[1.0, 1.0], [1.0, 3.0, 2.0]], [[2.0, 1.0], [1.0, 1.5]]],
    )


@pytest.mark.parametrize(
    "delay", [1.5, [0.5, 2.25], np.array([[0.35, 1.0], [2.6, 0.0]])]
)
def test_mimo_transfer_function_with_per_element_delays(delay):
    G = mimo_tf()
    d = np.broadcast_to(np.asarray(delay, dtype=float), (2, 2))
    u = excitation(100, 2, seed=4)
    ref = fine_mimo(G, u, d, DT)
    model = ofmpc.ARXModel.from_control(G, dt=DT, delay=delay)
    np.testing.assert_allclose(model.simulate(u), ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(plant_response(ControlPlant(G, dt=DT, delay=delay), u), ref,
                               rtol=0, atol=TOL)


def test_mimo_state_space_with_per_input_delays():
    sys = control.ss([[-1.0, 0.5], [0.0, -2.0]], [[1.0, 0.0], [0.5, 1.0]],
                     [[1.0, 0.0], [0.3, 1.0]], np.zeros((2, 2)))
    delay = [0.4, 1.75]
    u = excitation(100, 2, seed=7)
    ref = np.zeros((100, 2))
    for j in range(2):  # superposition over inputs, each SISO path by the fine grid
        for i in range(2):
            el = control.ss(sys.A, sys.B[:, [j]], sys.C[[i], :], 0.0)
            ref[:, i] += fine_siso(control.ss2tf(el), u[:, j], delay[j], DT)
    model = ofmpc.ARXModel.from_control(sys, dt=DT, delay=delay)
    np.testing.assert_allclose(model.simulate(u), ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(plant_response(ControlPlant(sys, dt=DT, delay=delay), u), ref,
                               rtol=0, atol=TOL)


def test_plant_without_delay_is_unchanged():
    sys = control.tf([1], [1, 2, 1])
    u = excitation(50, 1)
    a = plant_response(ControlPlant(sys, dt=DT), u)
    b = plant_response(ControlPlant(sys, dt=DT, delay=0), u)
    np.testing.assert_array_equal(a, b)


def test_plant_reset_to_steady_state_with_delay():
    sys = control.tf([2], [1, 1])
    plant = ControlPlant(sys, dt=DT, delay=2.5)
    plant.reset(np.array([1.5]))
    for _ in range(10):
        np.testing.assert_allclose(plant.output(), [3.0], rtol=1e-12)
        plant.advance(np.array([1.5]))


def test_offset_free_through_a_fractional_delay_under_mismatch():
    """Model: 2 samples of dead time, nominal gain; plant: 2.4 samples, +20 % gain, and a
    constant input disturbance.  The incremental controller still ends at the reference."""
    sys = control.tf([1], [1, 2, 1])
    model = ofmpc.ARXModel.from_control(sys, dt=DT, delay=2)
    plant = ControlPlant(control.tf([1.2], [1, 2, 1]), dt=DT, delay=2.4)
    mpc = ofmpc.MPC(model, N=20, Nu=5, Qy=1.0, Qu=1.0)
    traj = ofmpc.simulate(mpc, plant, steps=400, reference=1.0, input_disturbance=0.2)
    assert abs(traj.y[-1, 0] - 1.0) < 1e-6


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"delay": -0.5}, ConfigurationError, "delay must be non-negative"),
        ({"delay": np.inf}, ConfigurationError, "delay must be finite"),
        ({"delay": float("nan")}, ConfigurationError, "delay must be finite"),
        ({"delay": [0.5, 1.0]}, DimensionError, "delay"),
        ({"delay": "2"}, ConfigurationError, "delay"),
    ],
)
def test_bad_delays_are_rejected_by_model_and_plant(kwargs, error, match):
    sys = control.tf([1], [1, 1])
    with pytest.raises(error, match=match):
        ofmpc.ARXModel.from_control(sys, dt=DT, **kwargs)
    with pytest.raises(error, match=match):
        ControlPlant(sys, dt=DT, **kwargs)


def test_fractional_delay_of_a_discrete_system_is_rejected():
    sys = control.tf([0.1], [1, -0.9], DT)
    with pytest.raises(ConfigurationError, match="whole samples for a discrete system"):
        ofmpc.ARXModel.from_control(sys, delay=1.5)
    with pytest.raises(ConfigurationError, match="whole samples for a discrete system"):
        ControlPlant(sys, delay=1.5)
    assert ControlPlant(sys, delay=2).delay.tolist() == [2.0]


def test_per_element_delays_of_a_state_space_plant_are_rejected():
    sys = control.ss([[-1.0]], [[1.0, 1.0]], [[1.0], [2.0]], np.zeros((2, 2)))
    with pytest.raises(ConfigurationError, match="one dead time per input"):
        ControlPlant(sys, dt=DT, delay=np.array([[0.5, 1.0], [1.5, 1.0]]))


@settings(max_examples=25, deadline=None)
@given(sys=ost.continuous_systems(), delay=ost.fractional_delays(4.0, per_sample=M))
def test_drawn_systems_and_delays_match_the_fine_step_simulation(sys, delay):
    u = excitation(60, 1, seed=11)
    ref = fine_siso(sys, u[:, 0], delay, DT)
    scale = max(1.0, float(np.abs(ref).max()))
    model = ofmpc.ARXModel.from_control(sys, dt=DT, delay=delay)
    np.testing.assert_allclose(model.simulate(u)[:, 0], ref, rtol=0, atol=TOL * scale)
    plant = ControlPlant(sys, dt=DT, delay=delay)
    np.testing.assert_allclose(plant_response(plant, u)[:, 0], ref, rtol=0, atol=TOL * scale)
