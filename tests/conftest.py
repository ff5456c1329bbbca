"""Shared fixtures: seeded random stable models and the paper's example."""

from __future__ import annotations

import numpy as np
import pytest

import ofmpc


def random_stable_arx(
    rng: np.random.Generator, n: int, ny: int, nu: int, radius: float = 0.9
) -> ofmpc.ARXModel:
    """A random stable ARX model: diagonal A_i from real/complex poles inside ``radius``."""
    A = np.zeros((n, ny, ny))
    for c in range(ny):
        poles = []
        while len(poles) < n:
            r = rng.uniform(0.2, radius)
            if n - len(poles) >= 2 and rng.random() < 0.5:
                th = rng.uniform(0.1, 1.2)
                poles += [r * np.exp(1j * th), r * np.exp(-1j * th)]
            else:
                poles.append(r * rng.choice([-1.0, 1.0]) if rng.random() < 0.2 else r)
        coeffs = np.real(np.poly(poles))[1:]
        A[:, c, c] = coeffs
    B = rng.normal(size=(n, ny, nu))
    return ofmpc.ARXModel(A=A, B=B, dt=0.1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def paper_model() -> ofmpc.ARXModel:
    """Eq. (34) as printed in the paper."""
    return ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)


def small_box_qp(rng: np.random.Generator):
    """A strictly convex QP of 5 variables, 3 rows in [-1, 1] and the box [-1, 1] (g = 0).

    ``H = A^T A + 0.1 I`` and ``C`` drawn from ``rng``: the shared case of the tests that
    compare a backend's entries (solve, solve_trusted, solve_lean) on the same QPs.
    """
    from ofmpc.solvers.base import QPData

    A = rng.standard_normal((8, 5))
    H = A.T @ A + 0.1 * np.eye(5)
    C = rng.standard_normal((3, 5))
    return QPData(H=H, g=np.zeros(5), C=C, l=-np.ones(3), u=np.ones(3), lb=-np.ones(5),
                  ub=np.ones(5))
