"""Small statistics helpers for per-step timings."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

QUANTILES = (("median", 50.0), ("p95", 95.0), ("p99", 99.0))


def summary(values: Any, scale: float = 1.0) -> dict[str, float] | None:
    """``{n, median, p95, p99, max, mean}`` of ``values * scale``; None when empty."""
    arr = np.asarray(values, dtype=float) * scale
    if arr.size == 0:
        return None
    out: dict[str, float] = {"n": int(arr.size)}
    qs = np.percentile(arr, [q for _, q in QUANTILES])
    for (name, _), val in zip(QUANTILES, qs, strict=True):
        out[name] = float(val)
    out["max"] = float(arr.max())
    out["mean"] = float(arr.mean())
    return out


def ratio(num: float | None, den: float | None) -> float | None:
    """``num / den`` or None when either is missing or the denominator is not positive."""
    if num is None or den is None or not den > 0 or not math.isfinite(num):
        return None
    return float(num) / float(den)


def med(stats: dict[str, float] | None) -> float | None:
    """The median of a :func:`summary`, or None when there is none."""
    return None if stats is None else stats.get("median")
