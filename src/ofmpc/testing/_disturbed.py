"""Measured disturbances for the strategies: step signals that move, their steady effect."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import strategies as st

from ..models import ARXModel


@st.composite
def measured_steps(draw: Any, nd: int, steps: int, *, min_abs: float = 0.2,
                   max_abs: float = 1.0, max_changes: int = 2) -> np.ndarray:
    """A measured disturbance ``(steps, nd)`` from zero with 1 .. ``max_changes`` steps.

    Every level after a step has each channel of magnitude in ``[min_abs, max_abs]``
    (either sign), so the disturbance really moves; the steps fall in the first half of
    the run (``steps >= 2``).
    """
    changes = draw(st.integers(1, max(1, max_changes)))
    times = sorted(draw(st.lists(st.integers(1, max(1, steps // 2)), min_size=changes,
                                 max_size=changes)))
    magnitude = st.floats(min_abs, max_abs, allow_nan=False, allow_infinity=False)
    out = np.zeros((steps, nd))
    for t0 in times:
        level = [draw(magnitude) * draw(st.sampled_from([1.0, -1.0])) for _ in range(nd)]
        out[t0:] = level
    return out


def levels(signal: np.ndarray | None, size: int) -> np.ndarray:
    """The distinct rows of a per-sample signal (a zero row for ``None``)."""
    if signal is None:
        return np.zeros((1, size))
    return np.unique(np.asarray(signal, dtype=float).reshape(-1, size), axis=0)


def output_effects(plant: ARXModel, v: np.ndarray | None) -> np.ndarray:
    """The steady output offsets ``K_v v`` of every level of ``v`` on ``plant``, ``(L, ny)``."""
    if v is None or not plant.nd:
        return np.zeros((1, plant.ny))
    return levels(v, plant.nd) @ plant.disturbance_dcgain().T
