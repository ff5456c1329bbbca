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


def plausible(y: Any, w: Any, ua: np.ndarray | None, rng: float,
              window: tuple[np.ndarray, np.ndarray],
              dist: dict[str, np.ndarray] | None = None, rows: int = 0) -> None:
    """Check the data range of ``y``, ``w``, ``v``, ``v_preview`` and the window of ``u_applied``.

    Solvers misjudge feasible QPs built from data near 1e12 (the option ``data_range``);
    ``u_applied`` beyond its window is a wiring error, not a measurement.  ``dist`` holds
    the validated ``v``/``v_preview`` of the step; of the preview, the first ``rows`` rows
    (``v_{k+1} .. v_{k+N-1}``, those the plan reads) are held to the range, the rest only
    to being finite (as they were validated).
    """
    values: list[tuple[str, Any]] = [("y", y), ("w", w)]
    if dist:
        values += [(name, dist[name] if name == "v" else dist[name][:rows])
                   for name in ("v", "v_preview") if name in dist]
    for name, value in values:
        if type(value) is np.ndarray and not value.size:
            continue
        size = abs(value) if type(value) in (float, int) else (
            abs(float(value[0])) if value.shape == (1,) else float(np.abs(value).max()))
        if size > rng:
            raise MeasurementError(
                f"{name}: beyond the supported data range |{name}| <= {rng:g} (option "
                f"data_range), found {reprlib.repr(value)}; express the signals in "
                "units that keep them smaller, or raise data_range"
            )
    if ua is not None:
        lo, hi = window
        bad = np.flatnonzero((ua < lo) | (ua > hi))
        if bad.size:
            i = int(bad[0])
            raise MeasurementError(
                f"u_applied: input {i} = {ua[i]:g} is outside its plausibility window "
                f"[{lo[i]:g}, {hi[i]:g}] (the amplitude range widened by its width; "
                "option u_window); the controller's state is unchanged"
            )
