"""Random quantities of a study: a fixed value or a distribution table, drawn from a seed.

In a study file every drawn quantity is either a plain value (a number, or a list: one
value per channel or element) or a one-key table naming its distribution::

    gain = { uniform = [0.7, 1.3] }          # a factor drawn uniformly in [0.7, 1.3]
    time_constant = { loguniform = [0.8, 1.25] }
    level = { normal = [0.3, 0.05] }         # mean, standard deviation
    delay = { integers = [0, 2] }            # 0, 1 or 2 (both ends included)
    noise = { choice = [0.0, 0.001] }

A distribution draws one independent value per element of the shape the caller asks for
(per channel, per transfer-function element), always in the same order, so a study's
draws depend on its seed and its structure only.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import ConfigurationError

KINDS = ("uniform", "loguniform", "normal", "integers", "choice")

_HINT = (
    "a number, a list of numbers, or a distribution table such as {uniform = [lo, hi]}, "
    "{loguniform = [lo, hi]}, {normal = [mean, std]}, {integers = [lo, hi]}, {choice = [...]}"
)


def _real(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


@dataclass(frozen=True)
class Dist:
    """One random (or fixed) quantity: ``kind`` is ``"fixed"`` or one of :data:`KINDS`."""

    kind: str
    args: tuple[Any, ...]
    field: str

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...] = ()) -> np.ndarray:
        """Values of ``shape`` (a fixed value is broadcast, checked against ``shape``)."""
        size = int(np.prod(shape)) if shape else 1
        if self.kind == "fixed":
            value = np.asarray(self.args[0], dtype=float)
            try:
                return np.array(np.broadcast_to(value, shape), dtype=float)
            except ValueError:
                raise ConfigurationError(
                    f"{self.field}: expected a scalar or shape {shape}, found shape {value.shape}"
                ) from None
        lo, hi = (self.args + (None,))[:2]
        if self.kind == "uniform":
            out = rng.uniform(lo, hi, size)
        elif self.kind == "loguniform":
            out = np.exp(rng.uniform(math.log(lo), math.log(hi), size))
        elif self.kind == "normal":
            out = rng.normal(lo, hi, size)
        elif self.kind == "integers":
            out = rng.integers(int(lo), int(hi) + 1, size).astype(float)
        else:  # choice
            out = np.asarray(self.args, dtype=float)[rng.integers(0, len(self.args), size)]
        return out.reshape(shape) if shape else out.reshape(())

    @property
    def is_random(self) -> bool:
        """True unless the distribution is a fixed value."""
        return self.kind != "fixed"


def parse(value: Any, field: str, *, integer: bool = False, positive: bool = False) -> Dist:
    """A :class:`Dist` from a study-file value; :class:`ConfigurationError` naming ``field``.

    ``integer`` requires whole numbers (dead times in samples), ``positive`` values > 0
    (factors, standard deviations).
    """
    if isinstance(value, dict):
        if len(value) != 1 or next(iter(value)) not in KINDS:
            raise ConfigurationError(
                f"{field}: expected one of the distributions {', '.join(KINDS)} as the only key, "
                f"found {sorted(value)}"
            )
        kind, args = next(iter(value.items()))
        if not isinstance(args, (list, tuple)) or not all(_real(a) for a in args):
            raise ConfigurationError(f"{field}.{kind}: expected a list of numbers, found {args!r}")
        args = tuple(float(a) for a in args)
        _check_args(kind, args, f"{field}.{kind}", integer, positive)
        return Dist(kind, args, field)
    arr = _fixed(value, field)
    if integer and np.any(arr != np.round(arr)):
        raise ConfigurationError(f"{field}: expected whole numbers (samples), found {value!r}")
    if integer and np.any(arr < 0):
        raise ConfigurationError(f"{field}: expected non-negative whole numbers, found {value!r}")
    if positive and np.any(arr <= 0):
        raise ConfigurationError(f"{field}: expected positive values, found {value!r}")
    return Dist("fixed", (arr,), field)


def _fixed(value: Any, field: str) -> np.ndarray:
    if _real(value):
        return np.asarray(float(value))
    if isinstance(value, (list, tuple)):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"{field}: expected {_HINT}, found {value!r}") from None
        if arr.dtype == object or not np.all(np.isfinite(arr)) or _has_bool(value):
            raise ConfigurationError(f"{field}: expected {_HINT}, found {value!r}")
        return arr
    raise ConfigurationError(f"{field}: expected {_HINT}, found {value!r}")


def _has_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    return False


def _check_args(kind: str, args: tuple[float, ...], field: str, integer: bool, positive: bool):
    if kind == "choice":
        if not args:
            raise ConfigurationError(f"{field}: expected at least one value")
        values = np.asarray(args)
    else:
        if len(args) != 2:
            raise ConfigurationError(f"{field}: expected two numbers, found {len(args)}")
        lo, hi = args
        if kind == "normal":
            if hi < 0:
                raise ConfigurationError(f"{field}: the standard deviation must be >= 0")
            if integer or positive:
                raise ConfigurationError(
                    f"{field}: a normal distribution can draw values out of range here; "
                    "use uniform, loguniform, integers or choice"
                )
            return
        if lo > hi:
            raise ConfigurationError(f"{field}: expected lo <= hi, found [{lo}, {hi}]")
        if kind == "loguniform" and lo <= 0:
            raise ConfigurationError(f"{field}: a log-uniform range needs lo > 0, found {lo}")
        values = np.asarray(args)
    if integer and (kind in ("uniform", "loguniform") or np.any(values != np.round(values))):
        raise ConfigurationError(
            f"{field}: expected whole numbers of samples: use {{integers = [lo, hi]}} or "
            "{choice = [...]} with whole numbers"
        )
    if integer and np.any(values < 0):
        raise ConfigurationError(f"{field}: expected non-negative whole numbers")
    if positive and np.any(values <= 0):
        raise ConfigurationError(f"{field}: expected positive values, found {list(args)}")
