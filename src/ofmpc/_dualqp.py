"""An exact solve of the check's QP when every guess from the solver's point fails.

:class:`~ofmpc.refine.ActiveSetCheck` guesses the active set from the solver's point and
corrects it a few times (its steps 1-5); from an interior point a little off a
degenerate vertex (two nearly parallel soft rows, one active, the other 7e-8 from its
bound) the corrections, which let every violated row enter at once, went astray and a
QP that DAQP solves fell back.  This is the check's own way to the active set then: the
dual active-set method of Goldfarb and Idnani (*Math. Programming* 27, 1983), as DAQP
runs it (Arnström, Bemporad and Axehill, *IEEE TAC* 67(8), 2022), with each
equality-constrained problem solved anew on the working set by
:func:`~ofmpc._eqsolve.on_active_set` (a few rows, a rare path: no factor updates):

* start from the unconstrained optimum with the equality rows;
* while the working set's optimum has a multiplier of the wrong sign, move the dual
  iterate toward it until the first multiplier reaches zero, and drop that row;
* else the most violated row enters; a row dependent on the working set (its bound
  inconsistent with theirs at the current point) first takes the dual step along the
  dependence, dropping the row whose multiplier reaches zero first; none does: the
  rows cannot all hold (primal infeasible), no set;
* none violated: the working set is the optimum's.

Only the active set is returned: the check verifies its optimum by its own tests, as any
other guess (a set that fails them is no answer), and takes it only for a solver's point
that meets every row and lies within :data:`NEAR` of it.  The dual objective grows at every
step, so no set recurs but through degeneracy, which the iteration cap stops.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .refine import ActiveSetCheck

__all__ = ["NEAR", "dual_active_set", "iteration_cap"]

#: How far (relative, max norm) from the solver's point the plan of this solve may be to
#: be accepted: the check pins the active set of an answer a little off (1e-7 there),
#: it does not stand in for a solver whose answer is wrong (a backend that ignored the
#: limits is rejected, as before: its step falls back, with the failure reported).
NEAR = 1e-3


def iteration_cap(nz: int) -> int:
    """Iterations of :func:`dual_active_set` for ``nz`` unknowns.

    Each adds or drops one row, and an optimum has at most ``nz`` independent active rows.
    """
    return 3 * nz + 10


def dual_active_set(check: ActiveSetCheck, t: np.ndarray, equal: np.ndarray,
                    lo: np.ndarray, hi: np.ndarray, slo: np.ndarray, shi: np.ndarray,
                    deadline: float | None = None) -> np.ndarray | None:
    """The sides (+1 upper, -1 lower, 2 equality, 0 inactive) of the optimum's rows, or None.

    ``t = L^{-1} g``; ``equal``: the rows with equal bounds; ``lo``, ``hi`` the rows'
    bounds and ``slo``, ``shi`` their scales ``max(1, |bound|)`` (the check's).  None
    also after :func:`iteration_cap` ``(nz)`` iterations or past ``deadline``
    (``time.perf_counter()`` seconds): each costs an equality-constrained solve (60 us
    with 10 rows active, about 1 ms with 90), so the whole is milliseconds, not the
    microseconds of a step: the step's time budget bounds it.
    """
    rows, tol = check.rows, check.tol
    nr = rows.shape[0]
    side = np.where(equal, 2, 0)
    mu = np.zeros(nr)  # the dual iterate: signed multipliers, >= 0 on inequality rows
    for _ in range(iteration_cap(rows.shape[1])):
        if deadline is not None and time.perf_counter() > deadline:
            return None
        A = np.flatnonzero(side)
        sA = side[A]
        z, lam = check._solve(t, A, sA, lo, hi)
        if z is None:
            return None
        sign = np.where(sA == -1, -1.0, 1.0)
        target = lam * sign
        bad = (sA != 2) & (target < 0.0)
        if bad.any():  # toward the set's optimum until the first multiplier is zero
            cur = mu[A]
            alpha = cur[bad] / (cur[bad] - target[bad])
            k = int(np.argmin(alpha))
            mu[A] = cur + alpha[k] * (target - cur)
            drop = A[bad][k]
            side[drop], mu[drop] = 0, 0.0
            continue
        mu[:] = 0.0
        mu[A] = target
        rz = rows @ z
        v_hi, v_lo = (rz - hi) / shi, (lo - rz) / slo
        viol = np.maximum(v_hi, v_lo)
        viol[A] = -np.inf
        j = int(np.argmax(viol)) if viol.size else 0
        if not viol.size or not viol[j] > tol:
            return side
        sj = 1 if v_hi[j] >= v_lo[j] else -1
        if A.size:  # a row dependent on the working set: the dual step along it first
            c, *_ = np.linalg.lstsq(rows[A].T, rows[j], rcond=None)
            if np.abs(rows[A].T @ c - rows[j]).max() <= 1e-10 * max(1.0, np.abs(rows[j]).max()):
                rate = sign * sj * c  # d(mu_A)/d(mu_j) = -rate
                ineq = (sA != 2) & (rate > 0.0)
                if not ineq.any():
                    return None  # the rows cannot all hold
                steps = mu[A][ineq] / rate[ineq]
                k = int(np.argmin(steps))
                mu[A] -= steps[k] * rate
                drop = A[ineq][k]
                side[drop], mu[drop] = 0, 0.0
                mu[j] = steps[k]
        side[j] = sj
    return None
