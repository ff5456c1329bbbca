"""ProxSuite's ProxQP, dense backend: set up once, vectors updated, cold start per solve.

``proxqp.dense.QP(n, 0, m, box)`` with native box constraints (``box`` only when some
``lb``/``ub`` is finite at set-up; a later finite box bound is then refused, ERROR).
Infinite bounds and equality rows (``l_i = u_i``) are native; a sparse ``H`` or ``C`` is
densified; a positive semidefinite ``H`` is accepted.  ``init`` happens in
:meth:`~ProxSuiteBackend.setup` (the preconditioner and factorisation); per step
``update(g=, l=, u=, l_box=, u_box=)`` then ``solve()``.  No throwaway solve: the "first
``solve()`` is mandatory" of SOLVERS.md holds for ``WARM_START_WITH_PREVIOUS_RESULT`` only
(update before any solve segfaulted, reproduced here); with the equality-constrained
initial guess used here update-then-solve straight after ``init`` ran 200 times without
fault and equal to a fresh solve (tests/test_solver_backends.py checks it).

Pitfalls (proxsuite 0.8.0, seen here) and what is done about them:

* ``WARM_START_WITH_PREVIOUS_RESULT`` segfaulted and gave false PRIMAL_INFEASIBLE exits
  on 8-23 % of feasible closed-loop steps.  User warm starts (``solve(x, y, z)``) fared
  no better: with the previous step's ``x`` and ``z`` (or ``z = 0``) every step of a
  feasible sequence ran to MAX_ITER_REACHED (3.6 s a step with ``max_iter = 1000``);
  from ``x = 0`` it hit the iteration limit too.  So every solve is a cold start (the
  default equality-constrained initial guess) and
  :attr:`~ProxSuiteBackend.supports_warm_start` is False: ``warm_start`` is ignored.
* The default ``eps_primal_inf = 1e-4`` gave false "primal infeasible" exits: both
  infeasibility tolerances default to 1e-12 here.
* Its residual tests alone stopped 3e-4 above the optimal cost on a feasible MPC QP
  (x off by 7e-5), so the duality gap is checked too, to an absolute 1e-9.  Measured on
  3000 steps of the paper example with limits (``ofmpc bench --scenario paper-limits
  --backend proxsuite --steps 3000``) with the iteration limits below: gap 1e-9 gave no
  fallback and first moves within 2e-8 of the reference; 1e-8 none and 1e-6; 1e-7
  absolute + 1e-7 relative 6 fallbacks, and a false PRIMAL_INFEASIBLE on a step of
  tests/test_limits.py that 1e-9 and 1e-8 solve.
* PRIMAL_INFEASIBLE comes back INFEASIBLE only when ProxQP's duals pass the layer's
  certificate check, otherwise INACCURATE (raw status kept).  With these tolerances
  contradictory limits were not detected at all: ProxQP ran to its iteration limit.
* There is no time limit in ProxQP: the ``time_limit`` argument is ignored
  (:attr:`~ProxSuiteBackend.supports_time_limit` is False), the backend is marked
  unbounded (:attr:`~ProxSuiteBackend.limitations`) and left out of the default choice.
  Only ``max_iter = 1000`` (outer) x ``max_iter_in = 200`` bounds a solve; one
  degenerate step at N = 60 took 3.7 s at ``max_iter = 300`` (SOLVERS.md).

Duals: ``results.z`` (rows of ``C``, then the box), in the layer's convention.

Status map: PROXQP_SOLVED -> OPTIMAL; PROXQP_MAX_ITER_REACHED -> ITERATION_LIMIT;
PROXQP_PRIMAL_INFEASIBLE -> INFEASIBLE if its certificate checks, else INACCURATE;
PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE (only with ``primal_infeasibility_solving``, never
set here), PROXQP_DUAL_INFEASIBLE, PROXQP_NOT_RUN -> ERROR.
"""

from __future__ import annotations

import time

import numpy as np
from proxsuite import proxqp

from .base import Backend, QPData, Solution, Status, checked_data, describe, step_data_error

_STATUS = {
    "PROXQP_SOLVED": Status.OPTIMAL,
    "PROXQP_MAX_ITER_REACHED": Status.ITERATION_LIMIT,
    "PROXQP_PRIMAL_INFEASIBLE": Status.INFEASIBLE,
    "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": Status.ERROR,
    "PROXQP_DUAL_INFEASIBLE": Status.ERROR,
    "PROXQP_NOT_RUN": Status.ERROR,
}


class ProxSuiteBackend(Backend):
    """ProxQP dense with the workspace reused; cold-started, tight tolerances.

    Options are ProxQP settings of the same names: ``max_iter``, ``max_iter_in``,
    ``eps_abs``, ``eps_rel``, ``eps_primal_inf``, ``eps_dual_inf``,
    ``check_duality_gap``, ``eps_duality_gap_abs``, ``eps_duality_gap_rel``,
    ``compute_preconditioner`` and ``verbose``.
    """

    name = "proxsuite"
    supports_warm_start = False  # see the module docstring
    updates_in_place = True
    supports_time_limit = False
    handles_constraints = True
    extra = "proxsuite"
    verify_default = True  # the layer checks its OPTIMAL answers (Backend.verify_default)
    default_options = {
        "max_iter": 1000,
        "max_iter_in": 200,
        "eps_abs": 1e-9,
        "eps_rel": 0.0,
        "eps_primal_inf": 1e-12,
        "eps_dual_inf": 1e-12,
        "check_duality_gap": True,
        "eps_duality_gap_abs": 1e-9,
        "eps_duality_gap_rel": 0.0,
        "compute_preconditioner": True,
        "verbose": False,
    }

    def _setup(self, qp: QPData) -> None:
        H, C = checked_data(qp, self.name)
        n, m = qp.n, qp.m
        self._n, self._m = n, m
        self._box = bool(np.isfinite(qp.lb).any() or np.isfinite(qp.ub).any())
        solver = proxqp.dense.QP(n, 0, m, self._box)
        settings = solver.settings
        for key, value in self.options.items():
            if key != "compute_preconditioner":
                setattr(settings, key, value)
        settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        box = {"l_box": np.array(qp.lb, dtype=float), "u_box": np.array(qp.ub, dtype=float)}
        solver.init(H=np.ascontiguousarray(H), g=np.array(qp.g, dtype=float),
                    C=C if m else None,
                    l=np.array(qp.l, dtype=float) if m else None,
                    u=np.array(qp.u, dtype=float) if m else None,
                    compute_preconditioner=bool(self.options["compute_preconditioner"]),
                    **(box if self._box else {}))
        self._solver = solver  # no solve here: see the module docstring

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        t0 = time.perf_counter()
        why = step_data_error(self._n, self._m, g, l, u, lb, ub)
        if not why and not self._box and (np.isfinite(lb).any() or np.isfinite(ub).any()):
            why = "a box bound became finite but none was at set-up; set up again"
        if why:
            return self._failed(Status.ERROR, why, time.perf_counter() - t0)
        solver = self._solver
        try:
            if self._box:
                solver.update(g=g, l=l, u=u, l_box=lb, u_box=ub)
            elif self._m:
                solver.update(g=g, l=l, u=u)
            else:
                solver.update(g=g)
            solver.solve()
            results = solver.results
            info = results.info
            name = info.status.name
            x = np.array(results.x)
            z = np.array(results.z)
        except Exception as exc:  # the solver's own errors never escape
            return self._failed(Status.ERROR, describe(exc),
                                time.perf_counter() - t0)
        t = time.perf_counter() - t0
        m = self._m
        y_rows = z[:m] if z.shape[0] >= m else None
        y_box = z[m:] if self._box and z.shape[0] == m + self._n else np.zeros(self._n)
        return self._finish(x, _STATUS.get(name, Status.ERROR), name, int(info.iter), g, t,
                            y_rows, y_box)

    @property
    def limitations(self) -> str:
        """Why ProxSuite is not among the default choices: it has no time limit."""
        return ("proxsuite: ProxQP has no time limit; only its iteration limits "
                f"(max_iter = {self.options['max_iter']} x max_iter_in = "
                f"{self.options['max_iter_in']}) bound a solve, which took seconds on "
                "degenerate MPC steps; left out of the default choice")
