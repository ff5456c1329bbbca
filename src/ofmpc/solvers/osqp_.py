"""OSQP 1.x: ADMM on the sparse form ``l <= A z <= u``, set up once, vectors updated.

``A`` stacks the rows of ``C`` that have a finite bound at set-up and an identity row
for each variable with a finite ``lb`` or ``ub`` (OSQP has no native box); rows with
both bounds infinite are dropped, and a later finite bound on a dropped row is refused
(ERROR) rather than silently ignored.  Infinite bounds are clipped to ``OSQP_INFTY`` by
OSQP's ``update``.  The public ``update``/``solve`` are used; OSQP's private low-level
object would save about 13 us a step (measured) but is not an API.

Pitfalls handled (seen with osqp 1.1.3): an update with ``l > u`` is dropped whole by
OSQP, so such data never reaches it (ERROR); on infeasibility ``x`` is filled with the
finite "NaN" 2143289344.0, so ``x`` is returned only for SOLVED / SOLVED_INACCURATE and
then checked; statuses are compared by name, their integers changed between versions.

Accuracy: polishing would make answers exact on the active set but prints "Polishing
not needed" to stdout from C on every solve without active constraints, even with
``verbose=False``; it is therefore off by default, and the tolerances are tight instead
(``eps_abs = eps_rel = 1e-7``; OSQP's default 1e-3 left limit violations of 2.4e-3).

OSQP's termination tests primal and dual residuals and (1.x, ``check_dualgap``) the
duality gap, each to ``eps_abs + eps_rel * scale``, the same form as the layer's own
:meth:`~ofmpc.solvers.kkt.Residuals.within`; at 1e-7 its OPTIMAL answers meet the layer's
``ACCURACY`` (1e-6).  ``H`` and ``C`` may be sparse and stay so; equality rows (``l = u``)
are native (OSQP gives them a larger step size).  A positive semidefinite ``H`` is
accepted.  Time-bounded by default (``time_limit = 1`` s, see ``DEFAULT_TIME_LIMIT``).

Duals: ``y`` of OSQP's rows, split into the rows of ``C`` and the box (zero for dropped
rows); OSQP's convention is the layer's.  On PRIMAL_INFEASIBLE its ``prim_inf_cert`` is
the certificate, checked by the layer: OSQP reported "primal infeasible" on a feasible
QP (SOLVERS.md), which then comes back INACCURATE.

Status map: SOLVED -> OPTIMAL; SOLVED_INACCURATE -> INACCURATE; PRIMAL_INFEASIBLE(_INACCURATE)
-> INFEASIBLE if its certificate checks, else INACCURATE; MAX_ITER_REACHED ->
ITERATION_LIMIT; TIME_LIMIT_REACHED -> TIME_LIMIT; DUAL_INFEASIBLE(_INACCURATE) (an
unbounded problem: possible with a singular ``H``), NON_CVX, UNSOLVED -> ERROR; SIGINT
raises KeyboardInterrupt.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from .base import (
    DEFAULT_TIME_LIMIT,
    Backend,
    QPData,
    Solution,
    Status,
    checked_data,
    describe,
    step_data_error,
)

#: The finite number OSQP writes into ``x`` as "NaN".
OSQP_FAKE_NAN = 2143289344.0

_STATUS = {
    "OSQP_SOLVED": Status.OPTIMAL,
    "OSQP_SOLVED_INACCURATE": Status.INACCURATE,
    "OSQP_PRIMAL_INFEASIBLE": Status.INFEASIBLE,
    "OSQP_PRIMAL_INFEASIBLE_INACCURATE": Status.INFEASIBLE,
    "OSQP_DUAL_INFEASIBLE": Status.ERROR,
    "OSQP_DUAL_INFEASIBLE_INACCURATE": Status.ERROR,
    "OSQP_MAX_ITER_REACHED": Status.ITERATION_LIMIT,
    "OSQP_TIME_LIMIT_REACHED": Status.TIME_LIMIT,
    "OSQP_NON_CVX": Status.ERROR,
    "OSQP_UNSOLVED": Status.ERROR,
}

#: OSQP's time_limit when none is wanted (its own default).
_NO_TIME_LIMIT = 1e10


class OSQPBackend(Backend):
    """OSQP with the workspace reused: ``update(q=, l=, u=)`` then ``solve()`` per step.

    Options are OSQP settings of the same names (see the OSQP documentation), with
    ``time_limit`` in seconds or None for none (the ``time_limit`` argument of
    :meth:`solve` overrides it for one call).  ``polishing=True`` gives answers exact on
    the active set but prints to stdout on some solves (see the module docstring).
    """

    name = "osqp"
    supports_warm_start = True
    updates_in_place = True
    supports_time_limit = True
    handles_constraints = True
    extra = "osqp"
    default_options = {
        "max_iter": 10000,
        "time_limit": DEFAULT_TIME_LIMIT,
        "eps_abs": 1e-7,
        "eps_rel": 1e-7,
        "eps_prim_inf": 1e-9,
        "eps_dual_inf": 1e-9,
        "polishing": False,
        "polish_refine_iter": 3,
        "rho": 0.1,
        "sigma": 1e-6,
        "alpha": 1.6,
        "adaptive_rho": True,
        "scaling": 10,
        "check_termination": 25,
        "warm_starting": True,
        "verbose": False,
    }

    def _setup(self, qp: QPData) -> None:
        H, C = checked_data(qp, self.name, sparse=True)
        n, m = qp.n, qp.m
        self._n, self._m = n, m
        rows = np.flatnonzero(np.isfinite(qp.l) | np.isfinite(qp.u))
        box = np.flatnonzero(np.isfinite(qp.lb) | np.isfinite(qp.ub))
        # None = keep all (no fancy indexing per step); else the kept indices.
        self._rows = None if rows.size == m else rows
        self._box = None if box.size == n else box
        self._dropped_rows = None if rows.size == m else np.setdiff1d(np.arange(m), rows)
        self._dropped_box = None if box.size == n else np.setdiff1d(np.arange(n), box)
        A = sp.vstack([sp.csc_matrix(C)[rows], sp.eye(n, format="csc")[box]], format="csc")
        self._mr = rows.size
        self._lo = np.empty(rows.size + box.size)
        self._hi = np.empty(rows.size + box.size)
        self._fill(qp.l, qp.u, qp.lb, qp.ub)
        settings = {k: v for k, v in self.options.items() if k != "time_limit"}
        self._time_limit = self._limit(None)
        self._solver = osqp.OSQP()
        self._solver.setup(sp.triu(sp.csc_matrix(H), format="csc"), np.array(qp.g, dtype=float),
                           A, self._lo, self._hi, time_limit=self._time_limit, **settings)

    def _limit(self, time_limit: float | None) -> float:
        limit = self.options["time_limit"] if time_limit is None else time_limit
        return _NO_TIME_LIMIT if limit is None else float(limit)

    def _fill(self, l: Any, u: Any, lb: Any, ub: Any) -> None:  # noqa: E741
        k = self._mr
        lo, hi = self._lo, self._hi
        if self._rows is None:
            lo[:k], hi[:k] = l, u
        else:
            lo[:k], hi[:k] = np.take(l, self._rows), np.take(u, self._rows)
        if self._box is None:
            lo[k:], hi[k:] = lb, ub
        else:
            lo[k:], hi[k:] = np.take(lb, self._box), np.take(ub, self._box)

    def _pattern_error(self, l: Any, u: Any, lb: Any, ub: Any) -> str:  # noqa: E741
        """A bound that became finite on a row dropped at set-up."""
        for idx, lo, hi, label in ((self._dropped_rows, l, u, "row of C"),
                                   (self._dropped_box, lb, ub, "variable")):
            if idx is None:
                continue
            if np.isfinite(np.take(lo, idx)).any() or np.isfinite(np.take(hi, idx)).any():
                return (f"a bound on a {label} that was unbounded at set-up became finite; "
                        "set up again")
        return ""

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        t0 = time.perf_counter()
        why = step_data_error(self._n, self._m, g, l, u, lb, ub) or self._pattern_error(
            l, u, lb, ub)
        if not why and warm_start is not None and np.shape(warm_start) != (self._n,):
            why = f"warm_start: expected shape {(self._n,)}, found {np.shape(warm_start)}"
        if why:
            return self._failed(Status.ERROR, why, time.perf_counter() - t0)
        try:
            limit = self._limit(time_limit)
            if limit != self._time_limit:
                self._solver.update_settings(time_limit=limit)
                self._time_limit = limit
            self._fill(l, u, lb, ub)
            self._solver.update(q=g, l=self._lo, u=self._hi)
            if warm_start is not None and np.isfinite(warm_start).all():
                self._solver.warm_start(x=np.asarray(warm_start, dtype=float))
            result = self._solver.solve(raise_error=False)
            info = result.info
            name = osqp.SolverStatus(info.status_val).name
            x = result.x
            y = result.prim_inf_cert if name.startswith("OSQP_PRIMAL_INF") else result.y
        except Exception as exc:  # the solver's own errors never escape
            return self._failed(Status.ERROR, describe(exc),
                                time.perf_counter() - t0)
        t = time.perf_counter() - t0
        if name == "OSQP_SIGINT":
            raise KeyboardInterrupt("osqp: interrupted (SIGINT)")
        status = _STATUS.get(name, Status.ERROR)
        raw = str(info.status)
        if (x == OSQP_FAKE_NAN).any():
            if status in (Status.OPTIMAL, Status.INACCURATE):
                status, raw = Status.ERROR, f"{raw} (but x holds OSQP's NaN value)"
            x = None  # never a candidate iterate either
        y_rows, y_box = self._duals(y)
        return self._finish(x, status, raw, int(info.iter), g, t, y_rows, y_box)

    def _duals(self, y: Any) -> tuple[Any, Any]:
        """OSQP's ``y`` (rows kept, then box rows kept) as ``(y_rows, y_box)``."""
        if y is None or np.shape(y) != (self._lo.size,):
            return None, None
        k = self._mr
        if self._rows is None:
            y_rows = y[:k]
        else:
            y_rows = np.zeros(self._m)
            y_rows[self._rows] = y[:k]
        if self._box is None:
            y_box = y[k:]
        else:
            y_box = np.zeros(self._n)
            y_box[self._box] = y[k:]
        return y_rows, y_box
