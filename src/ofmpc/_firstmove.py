"""The first move's bounds and projection on Python floats, input by input.

:meth:`ProblemData.first_move_bounds` and :meth:`ProblemData.project
<ofmpc.problem.ProblemData.project>` for controllers of up to :data:`FLOAT_INPUTS`
inputs, with the same steps and the same rounding as the array versions.
"""

from __future__ import annotations

__all__ = ["FLOAT_INPUTS", "bounds1", "project1"]


#: Inputs up to which the first move's bounds and projection are computed on Python
#: floats (a few numpy calls cost more than that many float comparisons).
FLOAT_INPUTS = 8


def bounds1(up: float, dmin: float, dmax: float, umin: float,
            umax: float) -> tuple[float, float]:
    """:meth:`ProblemData.first_move_bounds` of one input, on floats (same steps, same rounding)."""
    lo = max(dmin, umin - up)
    hi = min(dmax, umax - up)
    if lo > hi and lo - hi <= 1e-12 * max(1.0, abs(up)):  # beyond the range by rounding: at it
        lo = hi = dmin if dmin > hi else min(dmax, lo)
    return lo, hi


def project1(du0: float, up: float, dmin: float, dmax: float, umin: float,
             umax: float) -> float:
    """:meth:`ProblemData.project` of one input, on floats (same steps, same rounding)."""
    lo, hi = umin - up, umax - up  # bounds1's max/min as comparisons (the same choices)
    lo, hi = (lo if lo > dmin else dmin), (hi if hi < dmax else dmax)
    if lo <= hi:  # the common case
        x = lo if lo > du0 else du0
        return hi if hi < x else x
    lo, hi = bounds1(up, dmin, dmax, umin, umax)
    if lo > hi:  # beyond its range: the recovery move at the rate limit
        return hi if lo > 0 else lo
    return min(max(du0, lo), hi)
