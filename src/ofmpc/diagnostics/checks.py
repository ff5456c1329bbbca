""":func:`review`: run every check on a controller and collect the :class:`.Review`."""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import vector
from ..exceptions import IllPosedProblemError
from . import limit_checks as lc
from . import loop
from .context import Context, Controller, Outcome
from .findings import Finding, Review

__all__ = ["CHECKS", "LIMIT_CHECKS", "review"]

#: The checks of every controller, in the order of the report.
CHECKS = loop.CHECKS

#: The checks of a controller with limits, after :data:`CHECKS`.
LIMIT_CHECKS = lc.CHECKS


def _no_limits(c: Context) -> Outcome:
    return "info", "no limits: the unconstrained law runs alone", None


def review(mpc: Controller, w: Any = None) -> Review:
    """Check ``mpc``'s configuration.

    ``w`` (optional) is a constant reference to check against the limits at steady state.
    See :meth:`MPC.review`.
    """
    w_arr = None if w is None else vector(w, mpc.ny, "w")
    try:
        G0: np.ndarray | None = mpc.model.dcgain()
    except IllPosedProblemError:
        G0 = None
    lim = mpc.problem.limits
    ctx = Context(mpc, lim, G0, loop.dead_times(mpc), w_arr)
    checks = list(CHECKS)
    if lim is None or not lim.any:
        checks.append(("limits", _no_limits))
    else:
        checks += LIMIT_CHECKS
    findings = tuple(
        Finding(sev, name, msg, val) for name, check in checks for sev, msg, val in [check(ctx)]
    )
    return Review(title=repr(mpc), findings=findings)
