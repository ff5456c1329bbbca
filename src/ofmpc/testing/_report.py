"""What an invariant checked, and how its failure messages format numbers."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..trajectory import Trajectory
from ._runs import StepRecord

BAD_PATHS = ("fallback", "recovery")


@dataclass
class Report:
    """What an invariant checked.

    Attributes
    ----------
    steps
        Control steps checked.
    active_steps
        Steps at which a limit changed the plan (the constrained plan differs from the
        unconstrained one), where that is measured; ``-1`` otherwise.
    fallback_steps
        Steps that took the controller's fallback or recovery path.
    soft_violations
        Steps whose plan violated a soft output limit for a valid reason (no plan meets
        every limit, or the penalty prefers the violation).
    max_plan_error, max_cost_error
        Worst relative differences found (comparisons only).
    trajectory
        The closed-loop run, when there was one.
    """

    steps: int = 0
    active_steps: int = -1
    fallback_steps: int = 0
    soft_violations: int = 0
    max_plan_error: float = 0.0
    max_cost_error: float = 0.0
    trajectory: Trajectory | None = None
    notes: list[str] = field(default_factory=list)


def fmt(x: Any) -> str:
    return np.array2string(np.asarray(x, dtype=float), precision=12, max_line_width=120)


# -- predictor ------------------------------------------------------------------------------


def step_data(r: StepRecord) -> str:
    """The data of a recorded step, for a failure message."""
    return f"y_k = {fmt(r.y)}, w = {fmt(np.asarray(r.w, dtype=float))}, u_(k-1) = {fmt(r.u_prev)}"


def signals(reference: Any, input_disturbance: Any, output_disturbance: Any,
            measured_disturbance: Any = None, **extra: Any) -> dict[str, Any]:
    """Keyword arguments for :func:`ofmpc.simulate` (the measured disturbance if given)."""
    out = {
        "reference": reference,
        "input_disturbance": input_disturbance,
        "output_disturbance": output_disturbance,
        **extra,
    }
    if measured_disturbance is not None:
        out["measured_disturbance"] = measured_disturbance
    return out
