r"""Clarabel: an interior-point solver, set up once with a fixed row structure.

Clarabel takes ``A z + s = b`` with ``s`` in a product of cones.  The rows of ``C`` and
the box (``[C; I]``, bounds ``lo = [l; lb]``, ``hi = [u; ub]``) are stacked as

.. math::

    E z + s = lo_E \;(s = 0), \qquad
    \begin{bmatrix} K \\ -K \end{bmatrix} z + s =
    \begin{bmatrix} hi_K \\ -lo_K \end{bmatrix} \;(s \ge 0)

where ``E`` are the equality rows at set-up (``l_i = u_i``: a ``ZeroConeT``; splitting
them into two inequalities made Clarabel 2.5x slower) and ``K`` the others; a side that
is infinite at set-up (magnitude ``>= 1e19``, which Clarabel cannot take: an infinite
``b`` made it report DualInfeasible) is dropped.  The structure is fixed, so per step
only ``update(q=, b=)`` runs; a bound that was infinite must stay so, a kept one must stay
finite and an equality row must stay one, otherwise the step is refused (ERROR, "set up
again") rather than solved wrongly.  ``H`` and ``C`` may be sparse and stay so; a
positive semidefinite ``H`` is accepted.  ``presolve_enable`` is off (with it Clarabel
refuses data updates) and ``verbose`` defaults to False (Clarabel's default is True).
Clarabel has no warm start.  Time-bounded by default (``time_limit = 1`` s).

Duals: Clarabel's ``z`` (``P x + q + A^T z = 0``, ``z`` in the dual cone) mapped back onto
the rows: ``y = z_hi - z_lo`` (equality rows: ``z``), the layer's convention.  On
PrimalInfeasible ``z`` is the certificate (``A^T z = 0``, ``b^T z < 0``), checked by the
layer.

Status map: Solved -> OPTIMAL; AlmostSolved -> INACCURATE; PrimalInfeasible,
AlmostPrimalInfeasible -> INFEASIBLE if the certificate checks (else INACCURATE);
MaxIterations -> ITERATION_LIMIT; MaxTime -> TIME_LIMIT; DualInfeasible,
AlmostDualInfeasible (unbounded: possible with a singular ``H``), NumericalError,
InsufficientProgress (not even the reduced tolerances were met), Unsolved,
CallbackTerminated -> ERROR.
"""

from __future__ import annotations

import time
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp

from .base import (
    DEFAULT_TIME_LIMIT,
    INFINITE_BOUND,
    Backend,
    QPData,
    Solution,
    Status,
    checked_data,
    describe,
    step_data_error,
)

_STATUS = {
    "Solved": Status.OPTIMAL,
    "AlmostSolved": Status.INACCURATE,
    "PrimalInfeasible": Status.INFEASIBLE,
    "AlmostPrimalInfeasible": Status.INFEASIBLE,
    "MaxIterations": Status.ITERATION_LIMIT,
    "MaxTime": Status.TIME_LIMIT,
}


class ClarabelBackend(Backend):
    """Clarabel with a fixed structure: ``update(q=, b=)`` then ``solve()`` per step.

    Options are Clarabel settings of the same names (``max_iter``, ``tol_gap_abs``,
    ``tol_gap_rel``, ``tol_feas``, ``tol_infeas_abs``, ``tol_infeas_rel``,
    ``tol_ktratio``, ``equilibrate_enable``, ``verbose``) and ``time_limit`` in seconds or
    None for none (the ``time_limit`` argument of :meth:`solve` overrides it).
    """

    name = "clarabel"
    supports_warm_start = False
    updates_in_place = True
    supports_time_limit = True
    handles_constraints = True
    extra = "clarabel"
    verify_default = True  # the layer checks its OPTIMAL answers (Backend.verify_default)
    default_options = {
        "max_iter": 200,
        "time_limit": DEFAULT_TIME_LIMIT,
        "tol_gap_abs": 1e-10,
        "tol_gap_rel": 1e-10,
        "tol_feas": 1e-10,
        "tol_infeas_abs": 1e-8,
        "tol_infeas_rel": 1e-8,
        "tol_ktratio": 1e-8,
        "equilibrate_enable": True,
        "verbose": False,
    }

    def _setup(self, qp: QPData) -> None:
        H, C = checked_data(qp, self.name, sparse=True)
        n, m = qp.n, qp.m
        self._n, self._m = n, m
        lo, hi = self._bounds(qp.l, qp.u, qp.lb, qp.ub)
        eq = (lo == hi) & (np.abs(hi) < INFINITE_BOUND)
        up = ~eq & (hi < INFINITE_BOUND)
        down = ~eq & (lo > -INFINITE_BOUND)
        self._eq, self._up, self._down = (np.flatnonzero(v) for v in (eq, up, down))
        self._free_up, self._free_down = np.flatnonzero(~eq & ~up), np.flatnonzero(~eq & ~down)
        K = sp.vstack([sp.csc_matrix(C), sp.eye(n, format="csc")], format="csr")
        A = sp.vstack([K[self._eq], K[self._up], -K[self._down]], format="csc")
        self._sizes = (self._eq.size, self._up.size, self._down.size)
        self._rhs = np.empty(sum(self._sizes))
        self._fill(lo, hi)
        settings = clarabel.DefaultSettings()
        settings.presolve_enable = False
        for key, value in self.options.items():
            if key != "time_limit":
                setattr(settings, key, value)
        self._time_limit = self._limit(None)
        settings.time_limit = self._time_limit
        self._settings = settings
        e, k, d = self._sizes
        cones = ([clarabel.ZeroConeT(e)] if e else []) + (
            [clarabel.NonnegativeConeT(k + d)] if k + d else [])
        self._solver = clarabel.DefaultSolver(
            sp.triu(sp.csc_matrix(H), format="csc"), np.array(qp.g, dtype=float), A,
            self._rhs.copy(), cones, settings)

    def _limit(self, time_limit: float | None) -> float:
        limit = self.options["time_limit"] if time_limit is None else time_limit
        return float("inf") if limit is None else float(limit)

    def _bounds(self, l: Any, u: Any, lb: Any, ub: Any) -> tuple[np.ndarray, np.ndarray]:  # noqa: E741
        return np.concatenate((l, lb)), np.concatenate((u, ub))

    def _fill(self, lo: np.ndarray, hi: np.ndarray) -> None:
        e, k, _ = self._sizes
        rhs = self._rhs
        rhs[:e] = hi[self._eq]
        rhs[e:e + k] = hi[self._up]
        np.negative(lo[self._down], out=rhs[e + k:])

    def _pattern_error(self, lo: np.ndarray, hi: np.ndarray) -> str:
        if not (np.abs(self._rhs) < INFINITE_BOUND).all():
            return "a bound that was finite at set-up became infinite (>= 1e19); set up again"
        if not ((hi[self._free_up] >= INFINITE_BOUND).all()
                and (lo[self._free_down] <= -INFINITE_BOUND).all()):
            return "a bound that was infinite at set-up became finite; set up again"
        if self._eq.size and not np.array_equal(lo[self._eq], hi[self._eq]):
            return "an equality row (l = u at set-up) got l < u; set up again"
        return ""

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        t0 = time.perf_counter()
        why = step_data_error(self._n, self._m, g, l, u, lb, ub)
        if not why:
            lo, hi = self._bounds(l, u, lb, ub)
            self._fill(lo, hi)
            why = self._pattern_error(lo, hi)
        if why:
            return self._failed(Status.ERROR, why, time.perf_counter() - t0)
        try:
            limit = self._limit(time_limit)
            if limit != self._time_limit:
                self._settings.time_limit = limit
                self._solver.update(settings=self._settings)
                self._time_limit = limit
            self._solver.update(q=np.asarray(g, dtype=float), b=self._rhs)
            result = self._solver.solve()
            name = str(result.status)
            x = np.array(result.x, dtype=float)
            z = np.array(result.z, dtype=float)
            iterations = int(result.iterations)
        except Exception as exc:  # the solver's own errors never escape
            return self._failed(Status.ERROR, describe(exc),
                                time.perf_counter() - t0)
        t = time.perf_counter() - t0
        y_rows, y_box = self._duals(z)
        return self._finish(x, _STATUS.get(name, Status.ERROR), name, iterations, g, t,
                            y_rows, y_box)

    def _duals(self, z: np.ndarray) -> tuple[Any, Any]:
        """Clarabel's ``z`` as ``(y_rows, y_box)`` (module docstring)."""
        if z.shape != self._rhs.shape:
            return None, None
        e, k, _ = self._sizes
        y = np.zeros(self._m + self._n)
        y[self._eq] = z[:e]
        y[self._up] += z[e:e + k]
        y[self._down] -= z[e + k:]
        return y[:self._m], y[self._m:]
