"""Run-time checks of a control step's inputs (measurements, references, applied inputs).

They raise before the controller changes any state, so a rejected step leaves it as it was.
"""

from __future__ import annotations

import reprlib
from typing import Any

import numpy as np

from ._validation import MAX_ABS, all_bounded, as_float_array, bounded_scalar
from .exceptions import MeasurementError

FINITE_MESSAGE = f"expected finite values of magnitude <= {MAX_ABS:g}"


def signal(
    value: Any, size: int, name: str, error: type[Exception] = MeasurementError
) -> np.ndarray:
    """A run-time signal as a float vector of ``size``; ``error`` names ``name`` otherwise."""
    if size == 1 and type(value) in (float, int):  # the common SISO case, fast
        if bounded_scalar(value):
            return np.array((value,), dtype=float)
        raise error(f"{name}: {FINITE_MESSAGE}, found {reprlib.repr(value)}")
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,):
        arr = value
    else:
        try:
            arr = as_float_array(value, name)
        except ValueError as exc:
            raise error(str(exc)) from exc
        if arr.ndim == 0 and size == 1:
            arr = arr.reshape(1)
        if arr.shape != (size,):
            raise error(f"{name}: expected shape ({size},), found {arr.shape}")
    if not all_bounded(arr):
        raise error(f"{name}: {FINITE_MESSAGE}, found {reprlib.repr(arr)}")
    return arr

def reference(w: Any, ny: int, N: int, No: int) -> np.ndarray:
    """The reference of one step: ``(ny,)`` (constant) or the weighted preview flattened."""
    if type(w) is np.ndarray and w.dtype == np.float64 and w.shape == (ny,):
        arr = w
    else:
        try:
            arr = as_float_array(w, "w")
        except ValueError as exc:
            raise MeasurementError(str(exc)) from exc
        if arr.ndim == 0:
            arr = np.full(ny, float(arr))
        elif arr.ndim == 1 and ny == 1 and arr.size > 1:
            arr = arr[:, None]
        if arr.ndim == 2 and arr.shape[1] == ny and arr.shape[0] >= 1:
            if not all_bounded(arr):  # the whole preview, rows beyond N included
                raise MeasurementError(f"w: {FINITE_MESSAGE} in the whole preview, found "
                                       f"{reprlib.repr(arr)}")
            K = arr.shape[0]
            if K < N:  # a short preview holds its last value
                arr = np.vstack([arr, np.repeat(arr[-1:], N - K, axis=0)])
            arr = arr[No:N].reshape(-1)
        elif arr.shape != (ny,):
            raise MeasurementError(
                f"w: expected a scalar, shape ({ny},) or a preview of shape (K, {ny}), "
                f"found {arr.shape}"
            )
    if not all_bounded(arr):
        raise MeasurementError(f"w: {FINITE_MESSAGE}, found {reprlib.repr(arr)}")
    return arr
