"""Boundary validation helpers (python-control's ``_ssmatrix`` / ``_check_shape`` spirit).

Convert once to float arrays and say which argument, what was expected and what was found.
"""

from __future__ import annotations

import math
import numbers
import reprlib
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .exceptions import ConfigurationError, DimensionError, InvalidOptionError, NonFiniteError

#: Largest magnitude accepted for a run-time signal (measurement, reference, applied
#: input): the squares of larger values overflow double precision, so a step could not
#: compute with them.  No physical signal in consistent units comes near it.
MAX_ABS = 1e150


def all_finite(arr: np.ndarray) -> bool:
    """True when every entry of the float array ``arr`` is finite.

    For the few entries of a control step's signals, Python's ``math.isfinite`` over
    the list is several times cheaper than ``np.all(np.isfinite(arr))``.
    """
    if arr.size <= 8:
        return all(map(math.isfinite, arr.reshape(-1).tolist()))
    return bool(np.isfinite(arr).all())


def all_bounded(arr: np.ndarray) -> bool:
    """True when every entry of ``arr`` is finite and at most :data:`MAX_ABS` in magnitude.

    NaN fails the comparison.
    """
    if arr.size <= 8:
        return all(map(MAX_ABS.__ge__, map(abs, arr.reshape(-1).tolist())))
    return bool((np.abs(arr) <= MAX_ABS).all())


def bounded_scalar(value: float | int) -> bool:
    """:func:`all_bounded` for a Python ``float`` or ``int`` (huge ints do not overflow)."""
    return -MAX_ABS <= value <= MAX_ABS


def is_control_system(value: Any) -> bool:
    """True when ``value`` is a python-control system (``TransferFunction``, ``StateSpace``).

    python-control is not imported here: an object of it exists only once it was imported.
    """
    control = sys.modules.get("control")
    lti = getattr(control, "LTI", None) if control is not None else None
    return lti is not None and isinstance(value, lti)


def from_control_hint(system: Any) -> str:
    """The advice for a python-control ``system`` given where an ``ARXModel`` belongs.

    Parameters
    ----------
    system
        The python-control system the user passed.

    Returns
    -------
    str
        A sentence naming :meth:`ofmpc.ARXModel.from_control`, with the system's sampling
        period where it has one.
    """
    dt = getattr(system, "dt", None)
    discrete = isinstance(dt, (int, float)) and not isinstance(dt, bool) and dt > 0
    call = "ofmpc.ARXModel.from_control(sys)" if discrete else (
        "ofmpc.ARXModel.from_control(sys, dt=...)")
    how = (f"it is sampled at its dt={dt!r}" if discrete
           else "give dt, the sampling period of the zero-order hold")
    return (f"a python-control {type(system).__name__} is not an ofmpc.ARXModel; convert it "
            f"with {call} ({how})")


#: Names of the horizons in MATLAB's ``mpc`` and in GPC texts, with the name ofmpc uses.
HORIZON_ALIASES = {
    "Np": "N", "PredictionHorizon": "N", "N2": "N", "Hp": "N",
    "Nc": "Nu", "ControlHorizon": "Nu", "Hc": "Nu",
}


def check_horizon_aliases(options: Mapping[str, Any], where: str = "MPC") -> None:
    """Refuse a horizon given under another tool's name, naming ofmpc's.

    Parameters
    ----------
    options
        The keyword arguments that are not ofmpc's own names.
    where
        The callee, for the message.

    Raises
    ------
    InvalidOptionError
        For a name in :data:`HORIZON_ALIASES` (``Np=10``: "use N=10").
    """
    for name, value in options.items():
        ours = HORIZON_ALIASES.get(name)
        if ours is not None:
            what = "prediction horizon" if ours == "N" else "control horizon"
            raise InvalidOptionError(
                f"{where}: unknown option {name!r}; the {what} is {ours} here (as in the "
                f"paper): {where}(model, {ours}={value!r})"
            )


def _is_real(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def as_float_array(value: Any, name: str) -> np.ndarray:
    """``value`` as a (new) float64 array, or a :class:`DimensionError` naming ``name``.

    Only real numbers are accepted: strings (even numeric ones), booleans, complex
    values (whose imaginary part a cast would silently drop), ``None`` and ragged
    sequences are rejected, as are integers too large for a float.
    """
    if value is None or isinstance(value, (str, bytes, bool, np.bool_)):
        raise DimensionError(f"{name}: expected real numbers, found {type(value).__name__}")
    if isinstance(value, np.ma.MaskedArray):
        # a masked entry has no value: its data underneath (often NaN or stale) must
        # not pass for a measurement; the caller decides what fills it
        raise DimensionError(
            f"{name}: expected a plain array, found a masked array; fill it explicitly "
            "(numpy.ma.filled(x, value)) or give the missing samples to MPC.hold()"
        )
    try:
        raw = value if isinstance(value, np.ndarray) else np.asarray(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise DimensionError(
            f"{name}: expected a regular array of real numbers, found {reprlib.repr(value)}"
        ) from exc
    kind = raw.dtype.kind
    if kind == "O":
        if not all(map(_is_real, raw.flat)):
            raise DimensionError(
                f"{name}: expected a regular array of real numbers, found {reprlib.repr(value)}"
            )
    elif kind not in "iuf":
        raise DimensionError(f"{name}: expected real numbers, found dtype {raw.dtype}")
    try:
        return raw.astype(float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise DimensionError(
            f"{name}: expected real numbers representable as floats, found {reprlib.repr(value)}"
        ) from exc


def finite(arr: np.ndarray, name: str, error: type[Exception] = NonFiniteError) -> np.ndarray:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(np.atleast_1d(arr)))[0]
        raise error(
            f"{name}: expected finite values, found {np.atleast_1d(arr)[tuple(bad)]} "
            f"at index {tuple(int(i) for i in bad)}"
        )
    return arr


def check_shape(arr: np.ndarray, shape: Sequence[int], name: str) -> np.ndarray:
    if arr.shape != tuple(shape):
        raise DimensionError(f"{name}: expected shape {tuple(shape)}, found {arr.shape}")
    return arr


def vector(
    value: Any, size: int, name: str, *, allow_scalar: bool = True, allow_inf: bool = False
) -> np.ndarray:
    """A length-``size`` float vector from a scalar (broadcast) or a vector."""
    arr = as_float_array(value, name)
    if arr.ndim == 0 and allow_scalar:
        arr = np.full(size, float(arr))
    elif arr.ndim == 2 and 1 in arr.shape and arr.size == size:
        arr = arr.reshape(size)
    if arr.shape != (size,):
        expected = f"a scalar or shape ({size},)" if allow_scalar else f"shape ({size},)"
        raise DimensionError(f"{name}: expected {expected}, found shape {arr.shape}")
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise NonFiniteError(
            f"{name}: expected {'non-NaN' if allow_inf else 'finite'} values, found {arr}"
        )
    return arr


def positive_int(value: Any, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigurationError(f"{name}: expected an integer >= {minimum}, found {value!r}")
    if value < minimum:
        raise ConfigurationError(f"{name}: expected an integer >= {minimum}, found {value}")
    return int(value)


def positive_float(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name}: expected a positive number, found {value!r}") from exc
    if not np.isfinite(out) or out <= 0:
        raise ConfigurationError(f"{name}: expected a positive finite number, found {value!r}")
    return out
