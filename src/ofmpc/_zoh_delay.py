r"""Zero-order-hold sampling and input dead times, whole or fractional samples.

Private home of :func:`ofmpc.conversion.zoh_fractional` and
:func:`ofmpc.conversion.split_delay` (public there, where they are documented) and of
the ``delay`` argument check shared by :mod:`ofmpc.conversion` and :mod:`ofmpc.plants`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from .exceptions import ConfigurationError, DimensionError

# A delay within this many samples of an integer is that integer (float round-off).
_DELAY_SNAP = 1e-12


def _check_delay(delay: object, ny: int, nu: int, continuous: bool = False) -> np.ndarray:
    """Input dead times in samples as an ``(ny, nu)`` float array.

    ``None`` -> no delay; a number -> every element; a length-``nu`` sequence -> per input;
    an ``(ny, nu)`` array -> per element.  Non-integer delays (a fractional part of a
    sample) are accepted for a continuous system only, where the exact sampled model
    exists (:func:`zoh_fractional`); a value within ``1e-12`` of an integer is that integer
    (``0.3 / 0.1`` is 3 samples, not 2.9999999999999996).
    """
    if delay is None:
        return np.zeros((ny, nu))
    if isinstance(delay, bool) or isinstance(delay, str):
        raise ConfigurationError(f"delay must be a non-negative number of samples, got {delay!r}")
    if isinstance(delay, numbers.Real):
        arr = np.full((ny, nu), float(delay))
    else:
        if not isinstance(delay, (Sequence, np.ndarray)):
            raise ConfigurationError(
                "delay must be a number, a sequence of nu numbers or an (ny, nu) array "
                f"(samples), got {type(delay).__name__}"
            )
        raw = np.asarray(delay)
        if raw.dtype.kind not in "iuf":
            raise ConfigurationError(f"delay must hold numbers (samples), got dtype {raw.dtype}")
        if raw.shape == (nu,):
            arr = np.broadcast_to(raw, (ny, nu)).astype(float)
        elif raw.shape == (ny, nu):
            arr = raw.astype(float)
        else:
            raise DimensionError(
                f"delay must be a number, have shape (nu,) = ({nu},) or (ny, nu) = ({ny}, {nu}), "
                f"got shape {raw.shape}"
            )
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"delay must be finite (samples), got {arr.tolist()}")
    if np.any(arr < 0):
        raise ConfigurationError(f"delay must be non-negative (samples), got {arr.tolist()}")
    near = np.round(arr)
    arr = np.where(np.abs(arr - near) <= _DELAY_SNAP, near, arr)
    if not continuous and np.any(arr != near):
        raise ConfigurationError(
            f"delay must be whole samples for a discrete system, got {arr.tolist()}; a "
            "fractional dead time needs the continuous system (its exact sampling)"
        )
    return arr


def split_delay(delay: float) -> tuple[int, float]:
    """``(d, phi)`` with ``delay = d + phi``, ``d`` an integer and ``0 <= phi < 1``."""
    d = math.floor(delay)
    return int(d), float(delay - d)


def zoh_fractional(
    A: np.ndarray, B: np.ndarray, dt: float, phi: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Exact sampling of ``dx/dt = A x(t) + B u(t - (d + phi) dt)`` under a zero-order hold.

    With ``u(t) = u_k`` on ``[k dt, (k+1) dt)`` and the delay ``(d + phi) dt``, the delayed
    input equals ``u_{k-d-1}`` on the first ``phi dt`` of the period and ``u_{k-d}`` on the
    rest, so integrating the state equation over one period gives (the modified
    z-transform of sampled-data texts, e.g. Franklin, Powell and Workman, *Digital Control
    of Dynamic Systems*)

    .. math::

        x_{k+1} = \Phi x_k + \Gamma_0 u_{k-d} + \Gamma_1 u_{k-d-1}, \qquad
        \Phi = e^{A\,dt},\;
        \Gamma_0 = \int_0^{(1-\phi)dt} e^{As} ds\, B,\;
        \Gamma_1 = e^{A(1-\phi)dt} \int_0^{\phi\,dt} e^{As} ds\, B

    and ``Gamma_0 + Gamma_1`` is the ordinary ZOH ``Gamma``.  Each element of the sampled
    transfer function thus gains one numerator coefficient: the fractional part of the
    delay is one extra ``B_i`` (eq. (4)).

    Parameters
    ----------
    A, B
        Continuous state and input matrices.
    dt
        Sampling period.
    phi
        Fractional part of the delay in samples, ``0 <= phi < 1``.

    Returns
    -------
    tuple of numpy.ndarray
        ``(Phi, Gamma0, Gamma1)``; ``Gamma1`` is zero for ``phi = 0``.
    """
    Phi_a, Gam_a = _zoh(A, B, (1.0 - phi) * dt)
    if phi == 0.0:
        return Phi_a, Gam_a, np.zeros_like(Gam_a)
    Phi_b, Gam_b = _zoh(A, B, phi * dt)
    return Phi_a @ Phi_b, Gam_a, Phi_a @ Gam_b


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``dx/dt = A x + B u`` over ``dt``.

    Uses the matrix exponential of the augmented matrix ``[[A, B], [0, 0]] * dt``.
    """
    nx, nu = B.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx] = A
    M[:nx, nx:] = B
    E = scipy.linalg.expm(M * dt)
    return E[:nx, :nx], E[:nx, nx:]


# Public in ofmpc.conversion: keep the module they are documented (and pickled) under.
split_delay.__module__ = zoh_fractional.__module__ = "ofmpc.conversion"
