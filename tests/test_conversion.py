"""Tests of ofmpc.conversion against python-control (no mocks)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from ofmpc.conversion import arx_dc_gain, arx_from_control, tf_from_arx
from ofmpc.exceptions import ConfigurationError, DimensionError

DT = 0.1


def simulate_arx(A: np.ndarray, B: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Eq. (4) from rest: y_k = sum B_i u_{k-i} - sum A_i y_{k-i}; u has shape (K, nu)."""
    n, ny, _ = B.shape
    K = u.shape[0]
    y = np.zeros((K, ny))
    for k in range(K):
        for i in range(1, min(n, k) + 1):
            y[k] += B[i - 1] @ u[k - i] - A[i - 1] @ y[k - i]
    return y


def tf_response(sys: control.TransferFunction, u: np.ndarray) -> np.ndarray:
    """Response of a discrete (MIMO) TF, element by element (MIMO TFs need slycot otherwise)."""
    K = u.shape[0]
    T = np.arange(K) * sys.dt
    y = np.zeros((K, sys.noutputs))
    for i in range(sys.noutputs):
        for j in range(sys.ninputs):
            element = control.tf(sys.num[i][j], sys.den[i][j], sys.dt)
            y[:, i] += control.forced_response(element, T, u[:, j]).outputs
    return y


def sample_element(sys: control.TransferFunction, i: int, j: int) -> control.TransferFunction:
    """ZOH of element (i, j) (c2d is SISO-only for TFs without slycot); zero stays zero."""
    element = control.tf(sys.num[i][j], sys.den[i][j])
    if not np.any(sys.num[i][j]):
        return control.tf([0.0], [1.0], DT)
    return control.c2d(element, DT, method="zoh")


def mimo_tf() -> control.TransferFunction:
    """2 x 3 continuous TF; row 0 has three different denominators, row 1 a shared one."""
    num = [[[1.0], [2.0], [1.0, 3.0]], [[1.0], [3.0, 1.0], [0.0]]]
    den = [[[1.0, 1.0], [1.0, 2.0], [1.0, 3.0, 2.5]], [[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0]]]
    return control.tf(num, den)


def random_stable_ss(rng: np.random.Generator, nx: int, ny: int, nu: int) -> control.StateSpace:
    A = rng.normal(size=(nx, nx))
    A = A / (1.2 * np.max(np.abs(np.linalg.eigvals(A))))
    return control.ss(
        A, rng.normal(size=(nx, nu)), rng.normal(size=(ny, nx)), np.zeros((ny, nu)), DT
    )


# --------------------------------------------------------------------------- paper example


def test_paper_eq_34_from_eq_33():
    A, B, dt = arx_from_control(control.tf([1], [1, 2, 1]), dt=DT)
    assert A.shape == (2, 1, 1) and B.shape == (2, 1, 1) and dt == DT
    assert np.round(A[:, 0, 0], 2).tolist() == [-1.81, 0.82]
    assert np.round(B[:, 0, 0], 4).tolist() == [0.0047, 0.0044]
    ref = control.c2d(control.tf([1], [1, 2, 1]), DT, method="zoh")
    den = ref.den[0][0] / ref.den[0][0][0]
    num = ref.num[0][0] / ref.den[0][0][0]
    np.testing.assert_allclose(A[:, 0, 0], den[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(B[:, 0, 0], num, rtol=0, atol=1e-12)


def test_paper_example_state_space_route_agrees():
    A_tf, B_tf, _ = arx_from_control(control.tf([1], [1, 2, 1]), dt=DT)
    A_ss, B_ss, _ = arx_from_control(control.tf2ss(control.tf([1], [1, 2, 1])), dt=DT)
    np.testing.assert_allclose(A_ss, A_tf, atol=1e-12)
    np.testing.assert_allclose(B_ss, B_tf, atol=1e-12)


def test_discrete_tf_passes_through_unchanged():
    sys = control.tf([0.5, 0.2], [2.0, -1.0, 0.3], DT)  # leading den coefficient 2
    A, B, dt = arx_from_control(sys)
    assert dt == DT
    np.testing.assert_allclose(A[:, 0, 0], [-0.5, 0.15], atol=1e-15)
    np.testing.assert_allclose(B[:, 0, 0], [0.25, 0.1], atol=1e-15)
    A2, B2, _ = arx_from_control(sys, dt=DT)
    np.testing.assert_array_equal(A2, A)
    np.testing.assert_array_equal(B2, B)


def test_unspecified_discrete_timebase_takes_dt():
    A, B, dt = arx_from_control(control.tf([1.0], [1.0, -0.5], True), dt=0.2)
    assert dt == 0.2
    np.testing.assert_allclose(A[:, 0, 0], [-0.5])
    np.testing.assert_allclose(B[:, 0, 0], [1.0])


# --------------------------------------------------------------------------- MIMO


def test_mimo_tf_matches_elementwise_zoh_response():
    sys = mimo_tf()
    A, B, dt = arx_from_control(sys, dt=DT)
    assert B.shape[1:] == (2, 3) and A.shape[1:] == (2, 2)
    for k in range(A.shape[0]):  # common denominator per output row: A_i diagonal
        np.testing.assert_array_equal(A[k], np.diag(np.diag(A[k])))
    assert A.shape[0] == 4  # row 0: (s+1)(s+2)(s^2+3s+2.5)
    np.testing.assert_array_equal(A[2:, 1, 1], 0.0)  # row 1: shared den counted once
    sampled = [[sample_element(sys, i, j) for j in range(3)] for i in range(2)]
    ref = control.tf(
        [[s.num[0][0] for s in row] for row in sampled],
        [[s.den[0][0] for s in row] for row in sampled],
        DT,
    )
    u = np.random.default_rng(1).normal(size=(60, 3))
    np.testing.assert_allclose(simulate_arx(A, B, u), tf_response(ref, u), rtol=0, atol=1e-10)
    impulse = np.zeros((40, 3))
    impulse[0] = 1.0
    np.testing.assert_allclose(
        simulate_arx(A, B, impulse), tf_response(ref, impulse), rtol=0, atol=1e-10
    )


def test_mimo_state_space_matches_forced_response():
    rng = np.random.default_rng(2)
    sys = random_stable_ss(rng, nx=4, ny=2, nu=3)
    A, B, dt = arx_from_control(sys)
    assert A.shape == (4, 2, 2) and B.shape == (4, 2, 3) and dt == DT
    u = rng.normal(size=(80, 3))
    ref = control.forced_response(sys, np.arange(80) * DT, u.T).outputs.T
    np.testing.assert_allclose(simulate_arx(A, B, u), ref, rtol=0, atol=1e-10)


def test_continuous_mimo_state_space_is_zoh_sampled():
    rng = np.random.default_rng(3)
    Ac = rng.normal(size=(3, 3)) - 3.0 * np.eye(3)
    sys_c = control.ss(Ac, rng.normal(size=(3, 2)), rng.normal(size=(2, 3)), np.zeros((2, 2)))
    A, B, _ = arx_from_control(sys_c, dt=DT)
    sys_d = control.c2d(sys_c, DT, method="zoh")
    u = rng.normal(size=(50, 2))
    ref = control.forced_response(sys_d, np.arange(50) * DT, u.T).outputs.T
    np.testing.assert_allclose(simulate_arx(A, B, u), ref, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------- delays


@pytest.mark.parametrize("delay", [2, [0, 1, 3], np.array([[1, 0, 2], [3, 1, 0]])])
def test_delay_shifts_response_exactly(delay):
    sys = mimo_tf()
    A0, B0, _ = arx_from_control(sys, dt=DT)
    A, B, _ = arx_from_control(sys, dt=DT, delay=delay)
    d = np.broadcast_to(np.asarray(delay), (2, 3))
    row_order = [4, 2]  # orders of the undelayed rows
    assert A.shape[0] == max(row_order[i] + int(d[i].max()) for i in range(2))
    K = 40
    for j in range(3):
        u = np.zeros((K, 3))
        u[:, j] = np.random.default_rng(j).normal(size=K)
        y0 = simulate_arx(A0, B0, u)
        y = simulate_arx(A, B, u)
        for i in range(2):
            shift = int(d[i, j])
            np.testing.assert_array_equal(y[:shift, i], 0.0)
            np.testing.assert_allclose(y[shift:, i], y0[: K - shift, i], rtol=0, atol=1e-12)


def test_delay_zero_leading_b_coefficients():
    A, B, _ = arx_from_control(control.tf([1], [1, 2, 1]), dt=DT, delay=3)
    assert A.shape == (5, 1, 1)
    np.testing.assert_array_equal(B[:3, 0, 0], 0.0)
    np.testing.assert_array_equal(A[2:, 0, 0], 0.0)
    np.testing.assert_allclose(B[3:, 0, 0], [0.004678840160444, 0.004377076845618], rtol=1e-12)


# --------------------------------------------------------------------------- rejections


@pytest.mark.parametrize(
    "sys",
    [
        control.tf([1.0, 1.0], [1.0, 2.0]),
        control.tf([1.0, 0.5], [1.0, -0.5], DT),
        control.ss([[0.5]], [[1.0]], [[1.0]], [[0.3]], DT),
        control.ss(-np.eye(2), np.ones((2, 2)), np.eye(2), [[0.0, 0.0], [0.0, 1.0]]),
    ],
)
def test_feedthrough_rejected(sys):
    with pytest.raises(ConfigurationError, match="feedthrough"):
        arx_from_control(sys, dt=DT)


def test_tiny_feedthrough_is_round_off():
    sys = control.tf([1e-18, 0.5], [1.0, -0.5], DT)
    A, B, _ = arx_from_control(sys)
    np.testing.assert_allclose(B[:, 0, 0], [0.5])


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"sys": 42}, ConfigurationError, "sys must be a python-control"),
        ({"sys": np.eye(2)}, ConfigurationError, "sys must be"),
        ({"sys": control.tf([1], [1, 1])}, ConfigurationError, "give dt"),
        ({"sys": control.tf([1], [1, 1]), "dt": -0.1}, ConfigurationError, "dt must be"),
        ({"sys": control.tf([1], [1, 1]), "dt": True}, ConfigurationError, "dt must be"),
        ({"sys": control.tf([1], [1, -0.5], 0.1), "dt": 0.2}, ConfigurationError, "dt=0.2"),
        ({"sys": control.tf([1], [1, -0.5], True)}, ConfigurationError, "give dt"),
        ({"sys": control.tf([1], [1, 1], None), "dt": 0.1}, ConfigurationError, "timebase"),
        ({"sys": control.tf([1, 0, 0], [1, 1]), "dt": 0.1}, ConfigurationError, "improper"),
        ({"sys": control.tf([1], [1, 1]), "dt": 0.1, "delay": -1}, ConfigurationError, "delay"),
        ({"sys": control.tf([1], [1, -0.5], 0.1), "delay": 1.5}, ConfigurationError, "delay"),
        ({"sys": control.tf([1], [1, 1]), "dt": 0.1, "delay": np.nan}, ConfigurationError,
         "delay"),
        ({"sys": control.tf([1], [1, 1]), "dt": 0.1, "delay": [1, 2]}, DimensionError, "delay"),
        ({"sys": mimo_tf(), "dt": 0.1, "delay": np.ones((3, 2), int)}, DimensionError, "delay"),
        ({"sys": mimo_tf(), "dt": 0.1, "delay": [0, -1, 0]}, ConfigurationError, "delay"),
        ({"sys": mimo_tf(), "dt": 0.1, "delay": ["a", "b", "c"]}, ConfigurationError, "delay"),
    ],
)
def test_bad_arguments_raise_naming_the_argument(kwargs, error, match):
    with pytest.raises(error, match=match):
        arx_from_control(**kwargs)


# --------------------------------------------------------------------------- inverse and gain


def test_tf_from_arx_round_trip():
    A, B, dt = arx_from_control(mimo_tf(), dt=DT, delay=[0, 1, 2])
    sys = tf_from_arx(A, B, dt)
    assert control.isdtime(sys, strict=True) and sys.dt == DT
    assert (sys.noutputs, sys.ninputs) == (2, 3)
    A2, B2, dt2 = arx_from_control(sys)
    assert dt2 == dt
    np.testing.assert_allclose(A2, A, rtol=0, atol=1e-14)
    np.testing.assert_allclose(B2, B, rtol=0, atol=1e-14)


def test_tf_from_arx_coupled_A_matches_recursion():
    rng = np.random.default_rng(4)
    A = 0.2 * rng.normal(size=(2, 2, 2))
    B = rng.normal(size=(2, 2, 3))
    sys = tf_from_arx(A, B, DT)
    u = rng.normal(size=(40, 3))
    np.testing.assert_allclose(tf_response(sys, u), simulate_arx(A, B, u), rtol=0, atol=1e-10)


def test_arx_dc_gain_matches_control_dcgain():
    sys = mimo_tf()
    A, B, _ = arx_from_control(sys, dt=DT, delay=1)
    np.testing.assert_allclose(arx_dc_gain(A, B), control.dcgain(sys), rtol=1e-10, atol=1e-12)
    rng = np.random.default_rng(5)
    sys_d = random_stable_ss(rng, 3, 2, 2)
    A, B, _ = arx_from_control(sys_d)
    np.testing.assert_allclose(arx_dc_gain(A, B), control.dcgain(sys_d), rtol=1e-9, atol=1e-12)


def test_arx_dc_gain_singular_and_shapes():
    integrator = arx_from_control(control.tf([1.0], [1.0, -1.0], DT))
    with pytest.raises(ConfigurationError, match="z = 1"):
        arx_dc_gain(integrator[0], integrator[1])
    with pytest.raises(DimensionError, match="A must have shape"):
        arx_dc_gain(np.zeros((2, 2)), np.zeros((2, 2, 1)))
    with pytest.raises(DimensionError, match="B must have shape"):
        arx_dc_gain(np.zeros((2, 1, 1)), np.zeros((3, 1, 1)))
    with pytest.raises(ValueError, match="NaN"):
        arx_dc_gain(np.full((1, 1, 1), np.nan), np.zeros((1, 1, 1)))
