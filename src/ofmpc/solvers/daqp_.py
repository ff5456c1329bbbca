"""DAQP: a dual active-set solver for small dense QPs, used through its ``Model`` object.

The model is set up once; per step ``update(f=, bupper=, blower=)`` replaces the vectors
in its workspace and ``solve()`` starts from the previous working set (a hot start), so
no initial guess is passed and :attr:`DAQPBackend.supports_warm_start` is False.

Constraints: DAQP reads the first ``n`` bounds as simple bounds on ``z`` and the rest as
the rows of ``C``, so ``bupper = [ub; u]`` and ``blower = [lb; l]``; infinite entries and
equal bounds (equality rows) are native.  A sparse ``H`` or ``C`` is densified.  A
positive semidefinite ``H`` is accepted: DAQP regularises a singular one itself (its
``eps_prox`` default, "automatic").  Time-bounded by default (``time_limit = 1`` s).

Duals: ``info["lam"]`` (box first, then the rows), the layer's convention.  DAQP gives
no certificate of infeasibility (``lam`` is zero at exit flag -1), so its "infeasible"
comes back INACCURATE, marked unverified, x all NaN.

Status map (exit flags): ``1`` optimal -> OPTIMAL; ``2`` soft optimal (optimal with soft
constraints relaxed; no constraint is declared soft here, so this is unexpected) ->
INACCURATE; ``-1`` -> INACCURATE (infeasible, unverified); ``-4`` -> ITERATION_LIMIT;
``-7`` -> TIME_LIMIT; ``-2`` cycling, ``-3`` unbounded, ``-5`` nonconvex, ``-6``
overdetermined initial set, ``-8`` unsupported and anything else -> ERROR.  At a failed
exit DAQP's iterate was seen violating bounds by about 500, so ``x`` is never returned
then, and the next solve starts from an empty working set.

The time limit is looked at only every few dozen iterations (a limit of 1e-9 s stopped
DAQP after 32 iterations): a solve that needs fewer finishes, OPTIMAL, despite any limit.
"""

from __future__ import annotations

import math
import time
from typing import Any

import daqp
import numpy as np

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

_STATUS = {
    1: (Status.OPTIMAL, "optimal"),
    2: (Status.INACCURATE, "soft optimal"),
    -1: (Status.INFEASIBLE, "infeasible"),
    -2: (Status.ERROR, "cycling"),
    -3: (Status.ERROR, "unbounded"),
    -4: (Status.ITERATION_LIMIT, "iteration limit"),
    -5: (Status.ERROR, "nonconvex"),
    -6: (Status.ERROR, "overdetermined initial active set"),
    -7: (Status.TIME_LIMIT, "time limit"),
    -8: (Status.ERROR, "unsupported problem"),
}

#: The status and raw text of each documented exit flag.
_RAW = {flag: (status, f"{text} (exitflag {flag})") for flag, (status, text) in _STATUS.items()}


class DAQPBackend(Backend):
    """DAQP ``Model``: set up once, vectors updated in place, hot-started working set.

    Options
    -------
    max_iter
        DAQP's ``iter_limit`` (active-set changes).
    time_limit
        Seconds per solve, or None for no limit; the ``time_limit`` argument of
        :meth:`solve` overrides it for one call.
    primal_tol, dual_tol
        DAQP's feasibility tolerances (its defaults are 1e-6 and 1e-12; the primal one is
        tightened to 1e-11 here, so that limits are met to solver precision and the
        optimality check's certificate takes DAQP's point as it is: at 1e-9 DAQP left a
        row of a degenerate vertex 1.7e-10 off, which the check then solved on its own at
        0.2-1 ms, on 1-3 of ~380 QP steps of the bench scenarios and up to 46 with data of
        3e2; at 1e-11 none, with the same iterations, on the bench scenarios at data
        scales 1, 3e2 and 3e3 and on 950 drawn loops).
    eta_prox
        DAQP's tolerance of the proximal-point iterations it runs on a singular ``H``
        (only then): at its default (-1) it stopped after one outer iteration with the
        objective 2e-6 above the optimum on a rank-1 ``H`` (a hypothesis example of
        tests/test_solver_kkt.py); at 1e-10 the answer met ``ACCURACY``.
    """

    name = "daqp"
    supports_warm_start = False  # the model hot-starts from its previous working set
    exact_duals = True  # a dual active-set method: its working set's multipliers
    updates_in_place = True
    supports_time_limit = True
    handles_constraints = True
    extra = "daqp"
    default_options = {
        "max_iter": 10000,
        "time_limit": DEFAULT_TIME_LIMIT,
        "primal_tol": 1e-11,
        "dual_tol": 1e-12,
        "eta_prox": 1e-10,
    }

    def _setup(self, qp: QPData) -> None:
        H, C = checked_data(qp, self.name)
        n, m = qp.n, qp.m
        self._n, self._m = n, m
        self._bu = np.empty(n + m)
        self._bl = np.empty(n + m)
        self._box: tuple[Any, Any] = (None, None)
        self._fill(qp.u, qp.ub, qp.l, qp.lb)
        self._sense0 = np.zeros(n + m, dtype=np.intc)
        self._reset = False
        self._time_limit = self._limit(None)
        self._model = daqp.Model()
        flag, _ = self._model.setup(np.ascontiguousarray(H), np.array(qp.g, dtype=float),
                                    C, self._bu, self._bl)
        if flag < 0:
            raise RuntimeError(f"daqp: Model.setup failed with exit flag {flag}")
        self._model.settings = {
            "iter_limit": int(self.options["max_iter"]),
            "primal_tol": float(self.options["primal_tol"]),
            "dual_tol": float(self.options["dual_tol"]),
            "eta_prox": float(self.options["eta_prox"]),
            "time_limit": self._time_limit,
        }

    def _limit(self, time_limit: float | None) -> float:
        limit = self.options["time_limit"] if time_limit is None else time_limit
        return 0.0 if limit is None else float(limit)  # DAQP: 0 means no limit

    def _fill(self, u: Any, ub: Any, l: Any, lb: Any) -> None:  # noqa: E741
        """``bupper = [ub; u]``, ``blower = [lb; l]``.

        The box part is not copied again for the same read-only ``ub``, ``lb`` as the
        last call's (the controller's constant ones).
        """
        n = self._n
        if ub is not self._box[0] or lb is not self._box[1]:
            self._bu[:n] = ub
            self._bl[:n] = lb
            kept = all(isinstance(b, np.ndarray) and not b.flags.writeable for b in (ub, lb))
            self._box = (ub, lb) if kept else (None, None)
        self._bu[n:] = u
        self._bl[n:] = l

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        t0 = time.perf_counter()
        why = step_data_error(self._n, self._m, g, l, u, lb, ub)
        if why:
            return self._failed(Status.ERROR, why, time.perf_counter() - t0)
        out = self._run(g, l, u, lb, ub, time_limit, t0)
        if isinstance(out, Solution):
            return out
        x, status, text, iterations, t, lam = out
        n = self._n
        return self._finish(x, status, text, iterations, g, t,
                            None if lam is None else lam[n:], None if lam is None else lam[:n])

    def solve_trusted(self, g, l, u, lb, ub, warm_start=None, time_limit=None) -> Solution:  # noqa: E741
        """:meth:`Backend.solve_trusted`: DAQP's update and solve, without re-validation.

        Goes the way of :meth:`solve` before :meth:`setup` and with ``verify`` on.
        """
        out = self.solve_lean(g, l, u, lb, ub, warm_start, time_limit)
        if type(out) is not tuple:
            return out
        x, status, text, iterations, t, y_box, y_rows = out
        return Solution(x, status, text, iterations, solve_time=t, y_rows=y_rows, y_box=y_box)

    def solve_lean(self, g, l, u, lb, ub, warm_start=None, time_limit=None) -> Any:  # noqa: E741
        """:meth:`Backend.solve_lean`: a finite OPTIMAL / INACCURATE point as a tuple."""
        if self.qp is None or self.verify:
            return self.solve(g, l, u, lb, ub, warm_start=warm_start, time_limit=time_limit)
        t0 = time.perf_counter()
        out = self._run(g, l, u, lb, ub, time_limit, t0)
        if type(out) is not tuple:
            return out
        x, status, text, iterations, t, lam = out
        n = self._n
        y_rows, y_box = (None, None) if lam is None else (lam[n:], lam[:n])
        if ((status is Status.OPTIMAL or status is Status.INACCURATE)
                and x.shape == (n,) and math.isfinite(x.dot(x))):
            return x, status, text, iterations, t, y_box, y_rows
        return self._lean(x, status, text, iterations, t, (g, l, u, lb, ub), y_rows, y_box)

    def _run(self, g, l, u, lb, ub, time_limit, t0) -> Any:  # noqa: E741
        """Update and solve.

        Returns ``(x, status, text, iterations, seconds, lam)`` or a failed
        :class:`Solution`.
        """
        try:
            limit = self._limit(time_limit)
            if limit != self._time_limit:
                self._model.settings = {"time_limit": limit}
                self._time_limit = limit
            self._fill(u, ub, l, lb)
            if self._reset:  # after a failed exit: forget the working set
                flag = self._model.update(f=g, bupper=self._bu, blower=self._bl,
                                          sense=self._sense0)
                self._reset = False
            else:
                flag = self._model.update(f=g, bupper=self._bu, blower=self._bl)
            if flag < 0:
                return self._failed(Status.ERROR, f"update failed with exit flag {flag}",
                                    time.perf_counter() - t0)
            x, _fval, exitflag, info = self._model.solve()
        except Exception as exc:  # the solver's own errors never escape
            self._reset = True
            return self._failed(Status.ERROR, describe(exc),
                                time.perf_counter() - t0)
        t = time.perf_counter() - t0
        # a flag outside the documented list (4 was seen on data of 1e100): positive ones
        # are DAQP's successes, so the point goes to the caller's check as inaccurate
        flag = int(exitflag)
        status, text = _RAW.get(flag) or (
            Status.INACCURATE if flag > 0 else Status.ERROR,
            f"undocumented exit flag (exitflag {flag})")
        if flag < 0:
            self._reset = True
        lam = info.get("lam") if flag > 0 else None  # -1: no certificate (see above)
        return x, status, text, int(info.get("iterations", 0)), t, lam
