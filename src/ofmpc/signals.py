"""References and disturbances as functions of time, evaluated at the sampling instants.

Every helper returns a :class:`Signal`: call it with a time in seconds to get a 1-D
array; signals add (``a + b``) and scale (``2.0 * a``).  :func:`as_signal` also accepts
a constant, a callable ``t -> value`` or an array of per-sample values.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ._validation import as_float_array, finite
from .exceptions import ConfigurationError, DimensionError


class ShortSignalWarning(UserWarning):
    """An array of samples shorter than the run it is used in: its last sample is held.

    :func:`~ofmpc.simulate` warns with it unless told ``hold_last=True`` (hold silently)
    or ``hold_last=False`` (refuse); make it an error everywhere with
    ``warnings.simplefilter("error", ShortSignalWarning)``.
    """


class Signal:
    """A vector-valued function of time ``t`` (in the model's time unit, seconds by default).

    Parameters
    ----------
    fn
        ``t -> value`` (a scalar or a per-channel vector).
    size
        Number of channels, when known.
    label
        A short description for ``repr``.
    length
        Number of samples when the signal was built from an array of per-sample values
        (:func:`as_signal`); ``None`` for a function of time.  After its last sample
        such a signal holds the last value; :func:`~ofmpc.simulate` refuses a record
        shorter than the run unless told ``hold_last=True``.
    """

    def __init__(
        self,
        fn: Callable[[float], Any],
        size: int | None = None,
        label: str = "",
        length: int | None = None,
    ) -> None:
        self._fn = fn
        self.size = size
        self.label = label
        self.length = length

    def __call__(self, t: float) -> np.ndarray:
        """The value at time ``t``, a 1-D float array."""
        return np.atleast_1d(np.asarray(self._fn(t), dtype=float))

    def __add__(self, other: Any) -> Signal:
        o = as_signal(other)
        known = [n for n in (self.length, o.length) if n is not None]
        return Signal(
            lambda t: self(t) + o(t),
            self.size,
            f"{self.label} + {o.label}",
            length=min(known) if known else None,
        )

    __radd__ = __add__

    def __mul__(self, gain: float) -> Signal:
        return Signal(
            lambda t: gain * self(t), self.size, f"{gain} * {self.label}", length=self.length
        )

    __rmul__ = __mul__

    def sample(self, times: Sequence[float] | np.ndarray) -> np.ndarray:
        """Values at ``times``, shape ``(len(times), size)``."""
        return np.vstack([self(float(t)) for t in times])

    def __repr__(self) -> str:
        return f"Signal({self.label or self._fn!r})"


def constant(value: Any) -> Signal:
    """A constant (scalar or per-channel)."""
    v = np.atleast_1d(finite(as_float_array(value, "value"), "value"))
    return Signal(lambda t: v, v.size, f"constant({v.tolist()})")


def steps(times: Sequence[float], levels: Sequence[Any], initial: Any = 0.0) -> Signal:
    """Piecewise-constant: ``initial`` before ``times[0]``, then ``levels[i]`` from ``times[i]``."""
    t_arr = as_float_array(times, "times").reshape(-1)
    if np.any(np.diff(t_arr) < 0):
        raise ConfigurationError(f"times: expected non-decreasing switching times, found {t_arr}")
    if not np.all(np.isfinite(t_arr)):
        raise ConfigurationError(f"times: expected finite switching times, found {t_arr}")
    lv = [np.atleast_1d(finite(as_float_array(x, "levels"), "levels")) for x in levels]
    if len(lv) != t_arr.size:
        raise DimensionError(
            f"levels: expected {t_arr.size} levels (one per time), found {len(lv)}"
        )
    init = np.atleast_1d(finite(as_float_array(initial, "initial"), "initial"))
    sizes = {v.size for v in [init, *lv]} - {1}
    if len(sizes) > 1:
        raise DimensionError(
            f"levels: expected the same number of channels in initial and every level "
            f"(or scalars), found sizes {[v.size for v in [init, *lv]]}"
        )

    def fn(t: float) -> np.ndarray:
        i = int(np.searchsorted(t_arr, t + 1e-9 * max(1.0, abs(t)), side="right"))
        return init if i == 0 else lv[i - 1]

    return Signal(fn, init.size, f"steps({t_arr.tolist()})")


def step(time: float, level: Any, initial: Any = 0.0) -> Signal:
    """A single step from ``initial`` to ``level`` at ``time``."""
    return steps([time], [level], initial)


def sinusoid(
    amplitude: Any,
    period: float,
    *,
    offset: Any = 0.0,
    phase: float = 0.0,
    start: float = -np.inf,
    stop: float = np.inf,
) -> Signal:
    """``offset + amplitude sin(2 pi (t - start) / period + phase)`` on ``[start, stop)``.

    Zero outside that interval.
    """
    if not period > 0:
        raise ConfigurationError(f"period: expected a positive number, found {period!r}")
    amp = np.atleast_1d(as_float_array(amplitude, "amplitude"))
    off = np.atleast_1d(as_float_array(offset, "offset"))
    t0 = 0.0 if not np.isfinite(start) else start

    def fn(t: float) -> np.ndarray:
        if t < start or t >= stop:
            return np.zeros(max(amp.size, off.size))
        return off + amp * np.sin(2 * np.pi * (t - t0) / period + phase)

    return Signal(fn, max(amp.size, off.size), f"sinusoid({amp.tolist()}, {period})")


def ramp(slope: Any, start: float = 0.0, stop: float = np.inf) -> Signal:
    """Zero until ``start``, then rising by ``slope`` per time unit until ``stop``, then held."""
    sl = np.atleast_1d(finite(as_float_array(slope, "slope"), "slope"))
    if not stop >= start:
        raise ConfigurationError(f"ramp: expected start <= stop, found start={start}, stop={stop}")
    return Signal(lambda t: sl * (min(max(t, start), stop) - start), sl.size, "ramp")


def as_signal(
    value: Any, dt: float | None = None, name: str = "signal", size: int | None = None
) -> Signal:
    """A :class:`Signal` from a Signal, callable, constant, or array of per-sample values.

    An array gives row ``k`` at ``t = k dt``, the last row held (:attr:`Signal.length` says
    how many rows there are).

    A 1-D array is per-sample values of a single channel, unless ``size`` (the number of
    channels) equals its length: then it is a per-channel constant (for one channel, a
    one-element array is a constant either way).

    Parameters
    ----------
    value
        A :class:`Signal`, a callable ``t -> value``, ``None`` (zero), a constant (scalar
        or per-channel vector) or an array of samples, shape ``(K,)`` or ``(K, size)``.
    dt
        Sampling period of an array of samples.
    name
        Name of the argument, for error messages.
    size
        Number of channels expected (disambiguates a 1-D array, see above).
    """
    if isinstance(value, Signal):
        return value
    if value is None:
        return constant(0.0)
    if callable(value):
        return Signal(value)
    arr = finite(as_float_array(value, name), name)
    per_channel = size is not None and arr.shape == (size,)
    if arr.ndim <= 1 and (arr.ndim == 0 or dt is None or per_channel):
        return constant(arr)
    if dt is None:
        raise ConfigurationError(f"{name}: an array of samples needs the sampling period")
    samples = arr[:, None] if arr.ndim == 1 else arr

    def fn(t: float) -> np.ndarray:
        k = min(int(round(t / dt)), samples.shape[0] - 1)
        return samples[max(k, 0)]

    return Signal(fn, samples.shape[1], f"samples{samples.shape}", length=samples.shape[0])
