"""Validation of the ARX model's arguments (coefficients, names, noise filter, signals).

Kept apart from :mod:`ofmpc.models` so that the model class reads as the model; the
public ones are re-exported there.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._validation import as_float_array, finite
from .exceptions import ConfigurationError, DimensionError


def noise_filter(T: Any) -> np.ndarray:
    r"""The validated noise filter ``[1, t_1, ..., t_m]`` (read-only; ``[1.]`` for ``None``).

    Raises
    ------
    ConfigurationError
        ``T`` is not a finite 1-D vector, does not start with 1, or is not stable (a root
        of :math:`z^m + t_1 z^{m-1} + \dots + t_m` on or outside the unit circle: the
        filter :math:`1/T` of the past data would diverge).
    """
    if T is None:
        out = np.ones(1)
    else:
        out = finite(_coefficients(T, "T"), "T").copy()
        if out[0] != 1.0:
            raise ConfigurationError(
                f"T: expected a noise filter starting with 1 ([1, t_1, ..., t_m], monic), "
                f"found {out.tolist()}; divide it by its first coefficient"
            )
        out = np.trim_zeros(out, "b")
        if out.size > 1:
            rho = float(np.max(np.abs(np.roots(out))))
            if rho >= 1.0:
                raise ConfigurationError(
                    f"T: expected a stable filter (roots of z^m + t_1 z^(m-1) + ... inside the "
                    f"unit circle), found {out.tolist()} with a root of modulus {rho:.6g}"
                )
    out.setflags(write=False)
    return out


def channel_names(
    names: Sequence[str] | None, size: int, prefix: str, name: str
) -> tuple[str, ...]:
    """Validated channel names: ``size`` distinct non-empty strings.

    The default ``prefix1 .. prefix{size}`` when ``names`` is ``None``.
    """
    if names is None:
        return tuple(f"{prefix}{j + 1}" for j in range(size))
    if isinstance(names, str):
        names = [names]
    out = tuple(names)
    if len(out) != size:
        raise DimensionError(f"{name}: expected {size} names (one per channel), found {len(out)}")
    for item in out:
        if not isinstance(item, str) or not item.strip():
            raise ConfigurationError(f"{name}: expected non-empty strings, found {item!r}")
    if len(set(out)) != size:
        raise ConfigurationError(f"{name}: expected distinct names, found {list(out)}")
    return out


def _control_names(sys: Any, attr: str, prefix: str) -> list[str] | None:
    """python-control's signal names unless they are its defaults (``u[0]``, ``y[0]``)."""
    labels = list(getattr(sys, attr, None) or [])
    if not labels or all(lab == f"{prefix}[{j}]" for j, lab in enumerate(labels)):
        return None
    return [str(lab) for lab in labels]


def _disturbance_matrices(bv: Any, Bv: Any, siso: bool, ny: int) -> np.ndarray:
    """The ``Bv`` coefficients as an ``(m, ny, nd)`` array (``nd = 0`` when none are given)."""
    if bv is not None and Bv is not None:
        raise ConfigurationError("ARXModel: give either bv= (SISO) or Bv= (MIMO), not both")
    if bv is not None and not siso:
        raise ConfigurationError("bv: the SISO form goes with a=/b=; with A=/B= give Bv=")
    if Bv is not None and siso:
        raise ConfigurationError("Bv: the MIMO form goes with A=/B=; with a=/b= give bv=")
    if bv is not None:
        arr = finite(_coefficients(bv, "bv"), "bv").reshape(-1, 1, 1)
    elif Bv is not None:
        arr = finite(_matrices(Bv, "Bv"), "Bv")
        if arr.shape[1] != ny or arr.shape[2] == 0:
            raise DimensionError(
                f"Bv: each Bv_i must have ny = {ny} rows (as A_i) and nd >= 1 columns, found "
                f"shape {arr.shape[1:]}"
            )
    else:
        return np.zeros((1, ny, 0))
    name = "bv" if bv is not None else "Bv"
    if not np.any(arr):
        raise ConfigurationError(
            f"{name}: all measured-disturbance coefficients are zero (no effect); leave "
            f"{name} out for a model without measured disturbances"
        )
    return arr


def _samples(value: Any, size: int, name: str) -> np.ndarray:
    arr = as_float_array(value, name)
    if arr.ndim == 1 and size == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != size:
        raise DimensionError(f"{name}: expected shape (T, {size}), found {arr.shape}")
    return arr


def _past(value: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    if value is None:
        return np.zeros(shape)
    arr = as_float_array(value, name)
    if arr.size != shape[0] * shape[1]:
        raise DimensionError(f"{name}: expected shape {shape} (oldest first), found {arr.shape}")
    return finite(arr.reshape(shape), name)


def _coefficients(value: Any, name: str) -> np.ndarray:
    arr = as_float_array(value, name)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or arr.size == 0:
        raise DimensionError(
            f"{name}: expected a non-empty 1-D coefficient vector, found shape {arr.shape}"
        )
    return arr


def _matrices(value: Any, name: str) -> np.ndarray:
    arr = as_float_array(value, name)
    if arr.ndim == 2:  # a single matrix: first-order model
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[0] == 0:
        raise DimensionError(
            f"{name}: expected a list of matrices (shape (n, rows, cols)), found shape {arr.shape}"
        )
    return arr


def _pad(arr: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros((n,) + arr.shape[1:])
    out[: arr.shape[0]] = arr
    return out
