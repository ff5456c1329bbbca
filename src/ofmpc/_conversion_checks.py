"""Argument checks of the conversions: sampling periods, python-control systems, ARX arrays.

Private helpers of :mod:`ofmpc.conversion` (re-exported there), shared with
:mod:`ofmpc.plants` and :mod:`ofmpc.statespace`: each returns the checked value or raises
an :mod:`ofmpc.exceptions` error that names the argument.
"""

from __future__ import annotations

import math
import numbers

import control
import numpy as np

from .exceptions import ConfigurationError, DimensionError, NonFiniteError

_LTI = (control.StateSpace, control.TransferFunction)


def _check_dt(dt: object, name: str = "dt") -> float:
    """Return ``dt`` as a positive finite float or raise :class:`ConfigurationError`."""
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise ConfigurationError(
            f"{name} must be a positive number (sampling period in s), got {dt!r}"
        )
    value = float(dt)
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigurationError(f"{name} must be a positive finite number, got {dt!r}")
    return value


def _check_system(sys: object, name: str = "sys") -> None:
    """Raise :class:`ConfigurationError` unless ``sys`` is a python-control LTI system."""
    if not isinstance(sys, _LTI):
        raise ConfigurationError(
            f"{name} must be a python-control StateSpace or TransferFunction, "
            f"got {type(sys).__name__}"
        )


def _resolve_dt(sys: control.LTI, dt: object, name: str = "sys") -> tuple[float, bool]:
    """Sampling period to use for ``sys`` and whether ``sys`` is continuous.

    Parameters
    ----------
    sys
        A python-control system.
    dt
        The ``dt`` argument the caller gave (``None`` if not given).
    name
        Name of the system argument, for messages.

    Returns
    -------
    tuple of (float, bool)
        The sampling period and ``True`` when ``sys`` is continuous (to be discretised).
    """
    if control.isctime(sys, strict=True):
        if dt is None:
            raise ConfigurationError(
                f"{name} is continuous-time: give dt (the sampling period of the ZOH "
                "discretisation)"
            )
        return _check_dt(dt), True
    if control.isdtime(sys, strict=True):
        if sys.dt is True:
            if dt is None:
                raise ConfigurationError(
                    f"{name} is discrete-time with an unspecified sampling period (dt=True): "
                    "give dt"
                )
            return _check_dt(dt), False
        sys_dt = float(sys.dt)
        if dt is None:
            return sys_dt, False
        value = _check_dt(dt)
        if not math.isclose(value, sys_dt, rel_tol=1e-12, abs_tol=0.0):
            raise ConfigurationError(
                f"dt={value!r} does not match the sampling period of the discrete {name} "
                f"(sys.dt={sys_dt!r}): leave dt out to use sys.dt={sys_dt!r}; a discrete "
                f"system is not resampled, so for another period give {name} in continuous "
                f"time (it is then discretised exactly at dt)"
            )
        return value, False
    raise ConfigurationError(
        f"{name} has an unspecified timebase (dt=None); create it with dt=0 (continuous) "
        "or dt>0 (discrete)"
    )


def _check_arx(A: object, B: object) -> tuple[np.ndarray, np.ndarray]:
    r"""Validate ARX coefficient arrays and return them as float arrays.

    Parameters
    ----------
    A
        Array of shape ``(n, ny, ny)``, ``A[i-1]`` the matrix :math:`\mathbf{A}_i` of eq. (6).
    B
        Array of shape ``(n, ny, nu)``, ``B[i-1]`` the matrix :math:`\mathbf{B}_i` of eq. (6).

    Returns
    -------
    tuple of numpy.ndarray
        ``(A, B)`` as new float arrays.
    """
    try:
        A = np.array(A, dtype=float)
        B = np.array(B, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"A and B must be numeric arrays: {exc}") from None
    if A.ndim != 3 or A.shape[1] != A.shape[2] or A.shape[0] < 1 or A.shape[1] < 1:
        raise DimensionError(f"A must have shape (n, ny, ny) with n, ny >= 1, got {A.shape}")
    n, ny = A.shape[0], A.shape[1]
    if B.ndim != 3 or B.shape[0] != n or B.shape[1] != ny or B.shape[2] < 1:
        raise DimensionError(
            f"B must have shape (n, ny, nu) = ({n}, {ny}, nu) to match A {A.shape}, got {B.shape}"
        )
    if not np.all(np.isfinite(A)):
        raise NonFiniteError("A contains NaN or infinity")
    if not np.all(np.isfinite(B)):
        raise NonFiniteError("B contains NaN or infinity")
    return A, B
