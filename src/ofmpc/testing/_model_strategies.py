"""Hypothesis strategies for models and systems (part of :mod:`ofmpc.testing.strategies`).

Stable ARX models (SISO/MIMO, dead time, measured disturbances, noise filters), continuous
systems with fractional delays, input sequences; re-exported by
:mod:`ofmpc.testing.strategies`, which builds tunings, limits and scenarios on them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ..models import ARXModel


def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def _array(shape: tuple[int, ...], lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, shape, elements=_floats(lo, hi))


# -- models ---------------------------------------------------------------------------------
@st.composite
def _poles(draw: Any, n: int, radius: float) -> list[complex]:
    poles: list[complex] = []
    while len(poles) < n:
        if n - len(poles) >= 2 and draw(st.booleans()):
            r = draw(_floats(0.0, radius))
            th = draw(_floats(0.05, math.pi - 0.05))
            poles += [r * np.exp(1j * th), r * np.exp(-1j * th)]
        else:
            poles.append(draw(_floats(-radius, radius)))
    return poles


@st.composite
def _orthogonal(draw: Any, size: int) -> np.ndarray:
    X = draw(_array((size, size), -1.0, 1.0))
    Q, R = np.linalg.qr(np.eye(size) + X)
    return Q * np.where(np.diag(R) >= 0, 1.0, -1.0)


def dead_time(model: ARXModel) -> int:
    """The longest input dead time of ``model`` in samples (leading zero ``B_i``)."""
    lags = []
    for j in range(model.nu):
        nonzero = np.nonzero(np.any(model.B[:, :, j] != 0, axis=1))[0]
        lags.append(int(nonzero[0]) if nonzero.size else model.n)
    return max(lags)


@st.composite
def arx_models(
    draw: Any,
    *,
    ny: int | None = None,
    nu: int | None = None,
    max_ny: int = 2,
    max_extra_inputs: int = 1,
    min_order: int = 1,
    max_order: int = 4,
    margin: float = 0.15,
    max_delay: int = 0,
    gain_range: tuple[float, float] = (0.5, 2.0),
    dt: float = 0.1,
    noise_filter: bool = False,
    max_disturbances: int = 0,
) -> ARXModel:
    """Stable ARX models (eq. (4)), SISO or MIMO with ``nu >= ny``.

    Each output channel gets ``n`` poles of modulus ``<= 1 - margin`` (real or complex
    pairs; the computed eigenvalues of a repeated pole can exceed that by ~1e-4); the
    channels are coupled by a similarity ``A_i = T D_i T^{-1}``, which keeps the poles.
    The steady-state gain is ``U diag(s) V`` with orthogonal ``U, V`` and singular values
    ``s`` in ``gain_range`` (full rank, condition <= ratio of the range); the ``B_i``
    spread it over the lags with a random shape.  ``max_delay > 0`` adds up to
    that many samples of dead time per input; ``noise_filter`` gives the model a noise
    filter ``T`` drawn by :func:`noise_filters` (shrinking to none); ``max_disturbances``
    gives it up to that many measured disturbances (``Bv``, shrinking to none; see
    :func:`measured_disturbance_models`).
    """
    ny = draw(st.integers(1, max_ny)) if ny is None else ny
    nu = draw(st.integers(ny, ny + max_extra_inputs)) if nu is None else nu
    if nu < ny:
        raise ValueError(f"arx_models: nu = {nu} < ny = {ny} (the gain cannot have full rank)")
    n = draw(st.integers(min_order, max_order))
    radius = 1.0 - margin
    D = np.zeros((n, ny, ny))
    for c in range(ny):
        D[:, c, c] = np.real(np.poly(draw(_poles(n, radius))))[1:]
    S = np.eye(ny)
    if ny > 1:
        S = S + draw(_array((ny, ny), -0.3 / ny, 0.3 / ny)) * (1 - np.eye(ny))
    A = np.einsum("ij,njk,kl->nil", S, D, np.linalg.inv(S))
    s = draw(_array((ny,), *gain_range))
    U, V = draw(_orthogonal(ny)), draw(_orthogonal(nu))
    K = U @ np.diag(s) @ V[:ny]
    B_sum = (np.eye(ny) + A.sum(axis=0)) @ K
    R = draw(_array((n, ny, nu), -1.0, 1.0))
    scale = np.linalg.norm(B_sum) / math.sqrt(ny * nu)
    B = B_sum / n + scale * (R - R.mean(axis=0))
    nd = draw(st.integers(0, max_disturbances))
    Bv = draw(_disturbance_coefficients(A, nd)) if nd else None
    model = ARXModel(A=A, B=B, dt=dt, T=draw(noise_filters()) if noise_filter else None, Bv=Bv)
    if max_delay:
        delays = draw(st.lists(st.integers(0, max_delay), min_size=nu, max_size=nu))
        model = model.with_delay(delays)
    return model


@st.composite
def _disturbance_coefficients(draw: Any, A: np.ndarray, nd: int) -> np.ndarray:
    """``Bv`` of shape ``(m, ny, nd)`` with a steady-state gain in ``[0.3, 2]`` per column.

    Up to two samples of dead time (leading zero coefficients); the lags spread the gain
    with a random shape, as for ``B``.
    """
    n, ny = A.shape[0], A.shape[1]
    lag = draw(st.integers(0, 2))
    K = draw(_array((ny, nd), 0.3, 2.0)) * draw(
        hnp.arrays(np.float64, (ny, nd), elements=st.sampled_from([-1.0, 1.0])))
    total = (np.eye(ny) + A.sum(axis=0)) @ K
    R = draw(_array((n, ny, nd), -1.0, 1.0))
    Bv = np.zeros((n + lag, ny, nd))
    Bv[lag:] = total / n + 0.5 * np.abs(total).max() * (R - R.mean(axis=0))
    return Bv


@st.composite
def measured_disturbance_models(draw: Any, *, nd: int | None = None, max_nd: int = 2,
                                **kwargs: Any) -> ARXModel:
    """:func:`arx_models` with ``nd >= 1`` measured disturbances (``Bv``).

    ``kwargs`` go to :func:`arx_models`; ``nd`` fixes the number (else ``1 .. max_nd``).
    """
    nd = draw(st.integers(1, max_nd)) if nd is None else nd
    model = draw(arx_models(**kwargs))
    Bv = draw(_disturbance_coefficients(model.A, nd))
    return ARXModel(A=np.array(model.A), B=np.array(model.B), Bv=Bv, dt=model.dt, T=model.T)


@st.composite
def noise_filters(draw: Any, *, max_order: int = 2, max_radius: float = 0.9) -> np.ndarray:
    """Noise filters ``T = [1, t_1, ..., t_m]`` (:class:`~ofmpc.ARXModel`'s ``T``).

    With real or complex roots of modulus ``<= max_radius``; shrinks to ``[1]`` (no filter).
    """
    m = draw(st.integers(0, max_order))
    return np.real(np.poly(draw(_poles(m, max_radius)))) if m else np.ones(1)


def fractional_delays(
    max_samples: float = 3.0, per_sample: int = 20
) -> st.SearchStrategy[float]:
    """Dead times in samples, whole or not, on a grid of ``1 / per_sample`` of a sample.

    The grid is such (so that a fine-step simulation at ``dt / per_sample`` can check them exactly).
    """
    top = int(round(max_samples * per_sample))
    return st.integers(0, top).map(lambda i: i / per_sample)


@st.composite
def continuous_systems(draw: Any, *, max_order: int = 3, max_rate: float = 5.0) -> Any:
    """Stable, strictly proper continuous SISO systems (``control.TransferFunction``).

    With real or complex poles of real part in ``[-max_rate, -0.2]`` and a random numerator of lower
    degree (python-control is imported only here).
    """
    import control

    n = draw(st.integers(1, max_order))
    poles: list[complex] = []
    while len(poles) < n:
        re = -draw(_floats(0.2, max_rate))
        if n - len(poles) >= 2 and draw(st.booleans()):
            im = draw(_floats(0.1, 3.0))
            poles += [complex(re, im), complex(re, -im)]
        else:
            poles.append(complex(re, 0.0))
    den = np.real(np.poly(poles))
    num = draw(_array((draw(st.integers(1, n)),), -2.0, 2.0))
    assume(abs(num[-1]) > 0.05)  # a nonzero steady-state gain
    assume(abs(num[0]) > 0.05)  # no near-zero leading coefficient (ill-posed degree)
    return control.tf(num, den)


def input_sequences(nu: int, length: int, max_abs: float = 1.0) -> st.SearchStrategy[np.ndarray]:
    """Input samples of shape ``(length, nu)`` in ``[-max_abs, max_abs]``."""
    return _array((length, nu), -max_abs, max_abs)


# -- tunings --------------------------------------------------------------------------------
def settling_horizon(model: ARXModel, tol: float, cap: int = 400) -> int:
    """The smallest ``N`` from which the step responses stay within ``tol`` of the gain.

    That is, ``||S_j - K||_2 <= tol ||K||_2`` for ``j >= N`` with ``K`` the steady-state gain,
    up to ``cap``.

    A horizon shorter than that can see an input act the wrong way (an inverse response)
    or too weakly; with limits active such a controller can lock at an offset.
    """
    K = model.dcgain()
    S = np.stack([model.simulate(np.tile(e, (cap + 1, 1))) for e in np.eye(model.nu)], axis=2)
    err = np.linalg.norm(S - K, ord=2, axis=(1, 2)) > tol * np.linalg.norm(K, 2)
    late = np.nonzero(err)[0]
    return int(late[-1]) + 1 if late.size else 1
