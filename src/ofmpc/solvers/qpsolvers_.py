"""Any solver qpsolvers knows, through ``qpsolvers.solve_problem`` (``"qpsolvers:<name>"``).

qpsolvers builds a new solver every call: nothing is reused between steps, so
:attr:`QPSolversBackend.updates_in_place` is False and :attr:`~Solution.solve_time`
honestly includes the rebuild.  It is here for comparison and for solvers without a
native backend, not for the control loop.

Per call, equality rows (``l_i = u_i``) become ``A z = b``; the other rows of
``l <= C z <= u`` become ``G z <= h`` with the rows ``C`` (finite ``u``) and ``-C``
(finite ``l``).  ``lb, ub`` are passed natively when every entry is finite; mixed finite
and infinite box bounds are turned into rows of ``G`` too, since some qpsolvers
interfaces (Clarabel) fail on infinite box entries.  ``H`` and ``C`` stay sparse for the
solvers in ``qpsolvers.sparse_solvers`` and are densified for the others.  The warm
start is passed as ``initvals`` (solvers that ignore it ignore it).  The duals qpsolvers
returns (``y``, ``z``, ``z_box``) are mapped back onto the rows (the layer's convention);
where a solver gives none the layer estimates them.

Options are passed through to the underlying solver unchecked (qpsolvers' own
convention), so a misspelt option is an error of that solver (a Solution with status
ERROR) or silently ignored, not an :class:`~ofmpc.exceptions.InvalidOptionError`.
Option names are the solver's: DAQP's iteration limit is ``iter_limit``, not
``max_iter``.  ``time_limit`` has no generic meaning in qpsolvers: each solver's own
option is set in :data:`SOLVER_DEFAULTS` (1 s, ``DEFAULT_TIME_LIMIT``; HiGHS hung for
over 90 s on one MPC QP without it), and a solver without one is marked unbounded
(:attr:`QPSolversBackend.limitations`).  Defaults that differ from the solvers' own, so
that OPTIMAL answers meet the layer's ``ACCURACY``: DAQP ``eta_prox = 1e-10`` (see the
native backend); OSQP ``eps_abs = eps_rel = 1e-7``
(its 1e-3 left limits violated by 2.4e-3); ProxQP ``eps_abs = 1e-9``, ``eps_rel = 0``
and the duality gap checked to 1e-9 (without it ProxQP stopped with x off by 4e-5), at
most 1000 iterations; SCS
``eps_abs = 1e-9``, ``eps_rel = 0`` (at its defaults it returned "solved" with wrong
answers on 25 of 62 MPC QPs, x off by up to 5.8; at these it solved all 62).  qpsolvers
cannot pass ProxQP's infeasibility tolerances, whose default 1e-4 gave false
"infeasible" exits: prefer the native ``proxsuite`` backend.

Status: qpsolvers only reports ``found``; found with a finite ``x`` -> OPTIMAL, anything
else -> ERROR (``x`` is filled even on failure and is not returned then; no
infeasibility certificate reaches this layer).  The solver warnings qpsolvers emits on
failure are silenced (a control loop warns never per step).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..exceptions import UnknownSolverError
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

#: Each solver's own name for a wall-clock limit in seconds (None: it has none).
TIME_OPTION: dict[str, str | None] = {
    "clarabel": "time_limit",
    "daqp": "time_limit",
    "highs": "time_limit",
    "osqp": "time_limit",
    "proxqp": None,
    "scs": "time_limit_secs",
}

#: Defaults that differ from the solvers' own (see the module docstring).
SOLVER_DEFAULTS: dict[str, dict[str, Any]] = {
    "daqp": {"eta_prox": 1e-10},
    "osqp": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 10000},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "check_duality_gap": True,
               "eps_duality_gap_abs": 1e-9, "max_iter": 1000},
    "scs": {"eps_abs": 1e-9, "eps_rel": 0.0},
}

#: Active-set solvers: they end on a working set and return its multipliers to rounding
#: (:attr:`Backend.exact_duals`: the controller's check tries them as a certificate).
ACTIVE_SET = frozenset({"daqp", "quadprog", "qpoases"})

#: Solvers left out of comparisons by default, with the reason.
LOW_ACCURACY: dict[str, str] = {}


class QPSolversBackend(Backend):
    """A qpsolvers solver, rebuilt per call.

    Parameters
    ----------
    solver
        A name in ``qpsolvers.available_solvers``.
    **options
        Passed to ``qpsolvers.solve_problem`` and on to the solver, unchecked.
    """

    name = "qpsolvers"
    supports_warm_start = True
    updates_in_place = False
    supports_time_limit = False
    handles_constraints = True
    extra = "qpsolvers"
    verify_default = True  # the layer checks its OPTIMAL answers (Backend.verify_default)

    def __init__(self, solver: str, *, verify: bool | None = None, **options: Any) -> None:
        installed = sorted(qpsolvers.available_solvers)
        if solver not in installed:
            raise UnknownSolverError(
                f"qpsolvers has no installed solver {solver!r}; installed: {installed}"
            )
        super().__init__(verify=verify)  # no named options to validate: all go through
        self.solver = solver
        self.exact_duals = solver in ACTIVE_SET  # type: ignore[misc]
        timed = TIME_OPTION.get(solver)
        defaults = {timed: DEFAULT_TIME_LIMIT} if timed else {}
        self.options = {"verbose": False, **defaults, **SOLVER_DEFAULTS.get(solver, {}),
                        **options}
        self._sparse = solver in qpsolvers.sparse_solvers

    def _init_spec(self) -> tuple[tuple[Any, ...], dict[str, Any]]:
        return (self.solver,), {"verify": self.verify, **self.options}

    @property
    def time_bounded(self) -> bool:
        """The solver has a time option and a time limit is set for it."""
        timed = TIME_OPTION.get(self.solver)
        return timed is not None and self.options.get(timed) is not None

    @property
    def limitations(self) -> str:
        """Why this solver is not among the default choices (``""`` when it may be)."""
        if self.solver in LOW_ACCURACY:
            return f"qpsolvers:{self.solver}: {LOW_ACCURACY[self.solver]}"
        if not self.time_bounded:
            why = ("the solver has no time limit" if TIME_OPTION.get(self.solver, "") is None
                   else "no time limit is set for it")
            return f"qpsolvers:{self.solver}: {why}; only its iteration limit bounds a solve"
        return ""

    def _setup(self, qp: QPData) -> None:
        self._H, C = checked_data(qp, f"qpsolvers:{self.solver}", sparse=self._sparse)
        self._n, self._m = qp.n, qp.m
        self._C = sp.csr_matrix(C) if sp.issparse(C) else C  # rows are picked per call
        self._eye = sp.eye(self._n, format="csr") if sp.issparse(C) else np.eye(self._n)

    def _problem(self, g: Any, l: Any, u: Any, lb: Any, ub: Any) -> tuple[Any, ...]:  # noqa: E741
        C = self._C
        l, u = np.asarray(l, dtype=float), np.asarray(u, dtype=float)
        eq = np.isfinite(u) & (l == u)
        up, lo = np.isfinite(u) & ~eq, np.isfinite(l) & ~eq
        lb, ub = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
        box_lo, box_up = np.isfinite(lb), np.isfinite(ub)
        native = bool(box_lo.all() and box_up.all())
        G_rows, h_rows = [C[up], -C[lo]], [u[up], -l[lo]]
        if not native:
            G_rows += [self._eye[box_up], -self._eye[box_lo]]
            h_rows += [ub[box_up], -lb[box_lo]]
        if sp.issparse(C):  # qpsolvers takes CSC only
            G, A = sp.vstack(G_rows, format="csc"), sp.csc_matrix(C[eq])
        else:
            G, A = np.vstack(G_rows), C[eq]
        h = np.concatenate(h_rows)
        A, b = (A, u[eq]) if eq.any() else (None, None)
        problem = qpsolvers.Problem(self._H, np.asarray(g, dtype=float),
                                    G if h.size else None, h if h.size else None, A, b,
                                    lb=lb if native else None, ub=ub if native else None)
        return problem, (eq, up, lo, box_up, box_lo, native)

    def _duals(self, result: Any, parts: tuple[Any, ...]) -> tuple[Any, Any]:
        """The duals ``y, z, z_box`` of qpsolvers mapped onto ``(y_rows, y_box)``.

        None where they are missing.
        """
        eq, up, lo, box_up, box_lo, native = parts
        z = getattr(result, "z", None)
        z = np.zeros(0) if z is None and not (up.any() or lo.any() or not native) else z
        y_eq = getattr(result, "y", None) if eq.any() else np.zeros(0)
        z_box = getattr(result, "z_box", None) if native else np.zeros(self._n)
        if z is None or y_eq is None or z_box is None:
            return None, None
        z, y_eq, z_box = (np.asarray(v, dtype=float).reshape(-1) for v in (z, y_eq, z_box))
        k, j = int(up.sum()), int(lo.sum())
        kb, jb = int(box_up.sum()), int(box_lo.sum())
        if z.size != k + j + (0 if native else kb + jb) or y_eq.size != int(eq.sum()):
            return None, None
        y_rows = np.zeros(self._m)
        y_rows[eq] = y_eq
        y_rows[up] += z[:k]
        y_rows[lo] -= z[k:k + j]
        y_box = np.array(z_box) if native else np.zeros(self._n)
        if not native:
            y_box[box_up] += z[k + j:k + j + kb]
            y_box[box_lo] -= z[k + j + kb:]
        return y_rows, y_box

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        t0 = time.perf_counter()
        why = step_data_error(self._n, self._m, g, l, u, lb, ub)
        if not why and warm_start is not None and np.shape(warm_start) != (self._n,):
            why = f"warm_start: expected shape {(self._n,)}, found {np.shape(warm_start)}"
        if why:
            return self._failed(Status.ERROR, why, time.perf_counter() - t0)
        initvals = None
        if warm_start is not None and np.isfinite(warm_start).all():
            initvals = np.asarray(warm_start, dtype=float)
        try:
            problem, parts = self._problem(g, l, u, lb, ub)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = qpsolvers.solve_problem(problem, solver=self.solver,
                                                 initvals=initvals, **self.options)
        except Exception as exc:  # the solver's own errors never escape
            return self._failed(Status.ERROR, describe(exc),
                                time.perf_counter() - t0)
        t = time.perf_counter() - t0
        found = bool(result.found)
        raw = f"{self.solver}: {'found' if found else 'not found'}"
        y_rows, y_box = self._duals(result, parts) if found else (None, None)
        return self._finish(result.x, Status.OPTIMAL if found else Status.ERROR, raw, 0, g, t,
                            y_rows, y_box)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(solver={self.solver!r}, {self.options})"
