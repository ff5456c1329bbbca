r"""Conversion between python-control systems and ofmpc's ARX coefficient arrays.

The ARX model of the paper, eq. (4) and (7), is

.. math::

    \mathbf{y}_k = \sum_{i=1}^{n} \mathbf{B}_i \mathbf{u}_{k-i}
                  - \sum_{i=1}^{n} \mathbf{A}_i \mathbf{y}_{k-i}

with :math:`\mathbf{A}_i` of shape ``(ny, ny)`` and :math:`\mathbf{B}_i` of shape ``(ny, nu)``
(eq. (6)). In ofmpc the coefficients are stored as arrays ``A`` of shape ``(n, ny, ny)`` and ``B``
of shape ``(n, ny, nu)`` with ``A[i-1]`` :math:`= \mathbf{A}_i` and ``B[i-1]``
:math:`= \mathbf{B}_i`. There is no :math:`\mathbf{B}_0` term: the model is strictly proper,
:math:`\mathbf{y}_k` does not depend on :math:`\mathbf{u}_k`.

Example (paper eq. (33) -> (34)): :math:`1/(s^2 + 2s + 1)` sampled with a zero-order hold at
0.1 s gives ``A[:, 0, 0] = [-1.8097, 0.8187]`` and ``B[:, 0, 0] = [0.004679, 0.004377]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np

from ._arx_sampling import _FEEDTHROUGH_RTOL as _FEEDTHROUGH_RTOL
from ._arx_sampling import _SAME_DEN_RTOL as _SAME_DEN_RTOL
from ._arx_sampling import _feedthrough_error as _feedthrough_error
from ._arx_sampling import _markov_numerators as _markov_numerators
from ._arx_sampling import _normalise as _normalise
from ._arx_sampling import _pad as _pad
from ._arx_sampling import _rows_from_ss, _rows_from_tf
from ._arx_sampling import _same_poly as _same_poly
from ._arx_sampling import _sampled_numerators as _sampled_numerators
from ._arx_sampling import _tf_element as _tf_element
from ._arx_sampling import _trim as _trim
from ._conversion_checks import _LTI as _LTI
from ._conversion_checks import _check_arx, _check_dt, _check_system, _resolve_dt
from ._zoh_delay import _DELAY_SNAP as _DELAY_SNAP
from ._zoh_delay import _check_delay, zoh_fractional
from ._zoh_delay import _zoh as _zoh
from ._zoh_delay import split_delay as split_delay
from .exceptions import ConfigurationError

__all__ = ["arx_dc_gain", "arx_from_control", "tf_from_arx", "zoh_fractional"]

# A matrix whose condition number exceeds this is treated as singular.
_SINGULAR_COND = 1e12


def arx_from_control(
    sys: control.StateSpace | control.TransferFunction,
    dt: float | None = None,
    delay: int | Sequence[int] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    r"""ARX coefficients (eq. (4), (6)) of a python-control system.

    .. math::

        \mathbf{y}_k = \sum_{i=1}^{n} \mathbf{B}_i \mathbf{u}_{k-i}
                      - \sum_{i=1}^{n} \mathbf{A}_i \mathbf{y}_{k-i}

    A continuous system is sampled with a zero-order hold (exact step-invariant
    discretisation, as in eq. (33) -> (34)). The returned :math:`\mathbf{A}_i` are diagonal:

    * ``TransferFunction``: row ``i`` gets the common denominator :math:`D_i`, the product of
      the distinct element denominators of that row (identical monic polynomials, compared
      with a relative tolerance of 1e-9, count once; elements equal to zero contribute
      nothing). Each numerator is multiplied by :math:`D_i / \mathrm{den}_{ij}`. Rows of lower
      order are padded with zero coefficients. No other pole-zero cancellation is attempted.
    * ``StateSpace``: every row gets :math:`\det(zI - \Phi)` (so ``n`` equals the number of
      states); the numerators come from the Markov parameters :math:`C \Phi^{k-1} \Gamma`
      (see ``_rows_from_ss``), exact by the Cayley-Hamilton theorem.

    Parameters
    ----------
    sys
        SISO or MIMO python-control ``TransferFunction`` or ``StateSpace``, continuous or
        discrete, strictly proper after sampling (no direct feedthrough).
    dt
        Sampling period in seconds. Required for a continuous ``sys`` and for a discrete
        ``sys`` with ``sys.dt is True``; otherwise ``None`` or equal to ``sys.dt``.
    delay
        Input dead time in samples: a number (all inputs), a sequence of ``nu`` numbers (per
        input) or an ``(ny, nu)`` array (per element). A whole delay of ``d`` multiplies the
        element by :math:`z^{-d}`: its first ``d`` coefficients :math:`b_1 .. b_d` become zero
        and ``n`` grows so that every coefficient fits (``A`` is padded with zero matrices).
        A continuous ``sys`` also takes a fractional delay ``d + phi`` (``0 < phi < 1``,
        e.g. ``8.1``): the exact ZOH sampling of :func:`zoh_fractional`, one more ``B_i``
        coefficient (the element becomes
        :math:`z^{-d} (N_0(z^{-1}) + z^{-1} N_1(z^{-1})) / D(z^{-1})`).

    Returns
    -------
    A : numpy.ndarray
        Shape ``(n, ny, ny)``, ``A[i-1]`` :math:`= \mathbf{A}_i`; diagonal matrices.
    B : numpy.ndarray
        Shape ``(n, ny, nu)``, ``B[i-1]`` :math:`= \mathbf{B}_i`.
    dt : float
        The sampling period of the ARX model.

    Raises
    ------
    ConfigurationError
        ``sys`` is not a python-control system, is improper, has direct feedthrough, has an
        unspecified timebase; ``dt`` is missing, not positive or does not match ``sys.dt``;
        ``delay`` is negative, not finite, or fractional for a discrete ``sys``
        (``DimensionError`` for a wrong shape).
    NonFiniteError
        ``sys`` has NaN or infinite coefficients.

    Examples
    --------
    >>> import control
    >>> A, B, dt = arx_from_control(control.tf([1], [1, 2, 1]), dt=0.1)  # eq. (33)
    >>> A[:, 0, 0].round(2), B[:, 0, 0].round(4)  # eq. (34)
    (array([-1.81,  0.82]), array([0.0047, 0.0044]))
    """
    _check_system(sys)
    dt_out, continuous = _resolve_dt(sys, dt)
    ny, nu = sys.noutputs, sys.ninputs
    delays = _check_delay(delay, ny, nu, continuous)
    whole = np.floor(delays).astype(int)
    phis = delays - whole  # fractional parts, 0 <= phi < 1
    if isinstance(sys, control.StateSpace):
        rows = _rows_from_ss(sys, dt_out, continuous, phis)
    else:
        rows = _rows_from_tf(sys, dt_out, continuous, phis)
    extra = (phis > 0).astype(int)  # a fractional delay adds one coefficient
    n = max(1, max(den.size - 1 + int((whole[i] + extra[i]).max())
                   for i, (den, _, _) in enumerate(rows)))
    A = np.zeros((n, ny, ny))
    B = np.zeros((n, ny, nu))
    for i, (den, nums0, nums1) in enumerate(rows):
        m = den.size - 1
        A[:m, i, i] = den[1:]
        for j in range(nu):
            d = int(whole[i, j])
            B[d : d + m, i, j] = nums0[j, 1:]
            if extra[i, j]:
                B[d + 1 : d + 1 + m, i, j] += nums1[j, 1:]
    return A, B, dt_out


def _arx_observer_form(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, ...]:
    """Block observer realisation of eq. (7): ``x_{k+1} = F x_k + G u_k``, ``y_k = H x_k``.

    ``F`` has ``-A_i`` in its first block column and identities on the block superdiagonal,
    ``G`` stacks ``B_1 .. B_n`` and ``H = [I 0 ... 0]`` (``n * ny`` states).
    """
    n, ny, nu = B.shape
    F = np.zeros((n * ny, n * ny))
    F[:, :ny] = -A.reshape(n * ny, ny)
    F[: (n - 1) * ny, ny:] = np.eye((n - 1) * ny)
    G = B.reshape(n * ny, nu).copy()
    H = np.zeros((ny, n * ny))
    H[:, :ny] = np.eye(ny)
    return F, G, H


def tf_from_arx(A: np.ndarray, B: np.ndarray, dt: float) -> control.TransferFunction:
    r"""Discrete transfer matrix of an ARX model (eq. (4)), for round trips and inspection.

    When every :math:`\mathbf{A}_i` is diagonal, element ``(i, j)`` is

    .. math::

        G_{ij}(z) = \frac{b^{ij}_1 z^{-1} + \dots + b^{ij}_n z^{-n}}
                         {1 + a^{ii}_1 z^{-1} + \dots + a^{ii}_n z^{-n}}

    so ``arx_from_control(tf_from_arx(A, B, dt))`` returns ``A`` and ``B`` again. For coupled
    (non-diagonal) :math:`\mathbf{A}_i` the denominator is :math:`\det(zI - F)` of the block
    observer realisation (order ``n * ny``), common to every element.

    Parameters
    ----------
    A
        Shape ``(n, ny, ny)``.
    B
        Shape ``(n, ny, nu)``.
    dt
        Sampling period in seconds, > 0.

    Returns
    -------
    control.TransferFunction
        Discrete-time, ``ny`` outputs and ``nu`` inputs, with sampling period ``dt``.
    """
    A, B = _check_arx(A, B)
    dt = _check_dt(dt)
    n, ny, nu = B.shape
    off_diagonal = A * (1.0 - np.eye(ny))
    if not np.any(off_diagonal):
        dens = [np.concatenate([[1.0], A[:, i, i]]) for i in range(ny)]
        nums = [[np.concatenate([[0.0], B[:, i, j]]) for j in range(nu)] for i in range(ny)]
    else:
        F, G, H = _arx_observer_form(A, B)
        ss = control.ss(F, G, H, np.zeros((ny, nu)), dt)
        rows = _rows_from_ss(ss, dt, continuous=False)
        dens = [den for den, _, _ in rows]
        nums = [[row_nums[j] for j in range(nu)] for _, row_nums, _ in rows]
    den_lists = [[dens[i] for _ in range(nu)] for i in range(ny)]
    return control.tf(nums, den_lists, dt)


def arx_dc_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    r"""Steady-state gain of an ARX model (eq. (4) with constant signals).

    .. math::

        \mathbf{K} = \Big(\mathbf{I} + \sum_{i=1}^{n} \mathbf{A}_i\Big)^{-1}
                      \sum_{i=1}^{n} \mathbf{B}_i

    Parameters
    ----------
    A
        Shape ``(n, ny, ny)``.
    B
        Shape ``(n, ny, nu)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(ny, nu)``: a constant input ``u`` gives the steady output ``K @ u``.

    Raises
    ------
    ConfigurationError
        When :math:`\mathbf{I} + \sum \mathbf{A}_i` is singular: the model has a pole at
        :math:`z = 1` (an integrator) and no finite steady-state gain.
    """
    A, B = _check_arx(A, B)
    M = np.eye(A.shape[1]) + A.sum(axis=0)
    if np.linalg.cond(M) > _SINGULAR_COND:
        raise ConfigurationError(
            "I + sum(A_i) is singular: the ARX model has a pole at z = 1 (an integrator), "
            "so its steady-state gain is undefined"
        )
    return np.linalg.solve(M, B.sum(axis=0))
