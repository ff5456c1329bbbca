"""The step's path after validation: the scalar route, the plan, the projection, the commit.

:class:`Stepping` is a part of :class:`~ofmpc.MPC` (DESIGN.md, "Data flow of one control
step", 2-5): :meth:`MPC.step` validates its inputs and fills the tentative data
``d_k = [w; h_k]``; from there the plan comes from :mod:`ofmpc.fastpath` (unconstrained,
or the fast path when it meets every limit) or from the QP ladder (:mod:`ofmpc._ladder`),
its first move is projected onto the hard limits, and the one commit shifts ``u_k`` into
the history and keeps the record of the step.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ._ladder import Outcome, QPSteps
from .disturbance import measured_disturbance
from .exceptions import MeasurementError
from .problem import project1
from .solvers import Solution, Status

__all__ = ["Stepping"]


class Stepping(QPSteps):
    """Plan, project, commit (mixed into :class:`~ofmpc.MPC`)."""

    fastpath: Any
    _d: np.ndarray
    _d_next: np.ndarray
    _primed: bool
    _constrained: bool
    _finite_by_bound: bool
    _options: dict[str, Any]
    _record: tuple[Any, ...] | None
    _info: Any
    k: int

    def _plausible(self, y: Any, w: Any, ua: np.ndarray | None) -> None:  # pragma: no cover
        raise NotImplementedError

    def _signal(self, value: Any, size: int, name: str) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    @property
    def _h(self) -> np.ndarray:  # pragma: no cover - MPC defines it
        raise NotImplementedError

    def _step1(self, y: float, w: float, t0: float) -> np.ndarray:
        """:meth:`step` of a SISO controller called with floats: no arrays built per step.

        The same arithmetic as the array route (the history shift, the plan, the
        projection of the first move, ``u_k = u_{k-1} + du_k``), on the controller's own
        buffers and Python floats; QP steps continue on the array route.
        """
        rng = self._options["data_range"]
        if not (abs(y) <= rng and abs(w) <= rng):
            self._plausible(y, w, None)
        d, dn = self._d, self._d_next
        o1 = self.predictor._o + 1  # u_{k-1} in d = [w; y_k .. y_{k-n}; u_{k-1} ..]
        if self._primed:
            dn[2:o1] = d[1 : o1 - 1]
            dn[1] = y
        else:
            dn[1:o1] = y
        dn[o1:] = d[o1:]
        dn[0] = w
        if self._constrained and not self._options["fast_path"]:  # every step a QP
            return self._finish(t0, dn, dn[1:], dn[:1], None, dn[o1 : o1 + 1].copy(),
                                self._options["time_limit"])
        fp = self.fastpath
        ts = time.perf_counter()
        v, c1 = fp.plan_of(dn)
        solve_time = time.perf_counter() - ts
        if not self._finite_by_bound and not math.isfinite(v.dot(v)):
            raise MeasurementError(_OVERFLOW)
        if self._constrained:
            if not fp.meets_limits(v, dn[1:]):
                return self._finish(t0, dn, dn[1:], dn[:1], None, dn[o1 : o1 + 1].copy(),
                                    self._options["time_limit"], (v, c1))
            path = "fast"
        else:
            path = "unconstrained"
        up = float(dn[o1])
        du = float(v[0])
        lim1 = self.problem.lim1
        if lim1 is not None:
            du = project1(du, up, *lim1)
            v[0] = du
        u = up + du
        self._plan = v
        z = v if not self.problem.ns else np.concatenate([v, np.zeros(self.problem.ns)])
        d_used = dn.copy()
        self._d, self._d_next = dn, d
        dn[o1 + 1 :] = dn[o1:-1]  # push u_k into the history (overlap: numpy buffers it)
        dn[o1] = u
        self._primed = True
        k = self.k
        self.k = k + 1
        z.flags.writeable = False  # the record's plan (shared with the kept plan): read-only
        self._record = (k, u, du, z, Status.OPTIMAL, "solved", path, "qr", 0, solve_time,
                        time.perf_counter() - t0, 0.0, "configured", None, self.problem,
                        d_used, None, c1, self._options["limit_tol"])
        self._info = None
        return np.array((u,))

    def _step_vectors(self, y: np.ndarray, w: np.ndarray, t0: float) -> np.ndarray:
        """:meth:`step` with ``y`` and a constant ``w`` as checked float vectors.

        The tentative data as in the general route; an unconstrained incremental plan is
        applied here directly (no limits: nothing to project), the rest goes on to
        :meth:`_finish`.
        """
        pred = self.predictor
        ny = pred.ny
        dn = self._d_next
        hn = dn[ny:]
        pred.measure(self._d[ny:], hn, y, self._primed)
        dn[:ny] = w
        u_prev = hn[pred.input_slice].copy()
        if self._constrained or pred.form != "incremental" or not self._finite_by_bound:
            return self._finish(t0, dn, hn, dn[:ny], None, u_prev,
                                self._options["time_limit"])
        fp = self.fastpath
        ts = time.perf_counter()
        v, c1 = fp.plan_of(dn)
        solve_time = time.perf_counter() - ts
        self._plan = v
        du = v[: pred.nu].copy()
        u = u_prev + du
        d_used = dn.copy()
        self._d, self._d_next = dn, self._d
        return self._commit(hn, u, True, t0, (
            du, v, Status.OPTIMAL, "solved", "unconstrained", "qr", 0, solve_time, 0.0,
            "configured", None, self.problem, d_used, None, c1))

    def _finish(self, t0: float, dn: np.ndarray, hn: np.ndarray, w: np.ndarray,
                preview: np.ndarray | None, u_prev: np.ndarray, limit: float | None,
                known: tuple[np.ndarray, Any] | None = None) -> np.ndarray:
        """The plan of this step, its first move applied and committed (steps 2-5).

        ``known``: the unconstrained plan ``(v, c1)`` when the caller has it already.
        Never raises for a solver failure: the fallback applies.
        """
        out = self._plan_of(t0, dn, hn, w, u_prev, limit, known)
        z, P, nu = out.z, out.data, self.predictor.nu
        # the hard limits hold exactly, not to a tolerance (ProblemData.project)
        if self.predictor.form == "incremental":
            z[:nu] = P.project(z[:nu], u_prev, out.bounds)
            du = z[:nu].copy()
            u = u_prev + du
        else:
            z[:nu] = u_prev + P.project(z[:nu] - u_prev, u_prev, out.bounds)
            u = z[:nu].copy()
            du = u - u_prev
        d_used = dn.copy()  # the record's copy, before u_k enters the history
        self._d, self._d_next = dn, self._d
        sol = out.solution
        return self._commit(hn, u, True, t0, (
            du, z, sol.status, sol.raw_status, out.path, out.backend, sol.iterations,
            out.solve_time, out.violation, out.rung, out.verdict, out.data, d_used, preview,
            out.c1))

    def _plan_of(self, t0, dn, hn, w, u_prev, limit, known) -> Outcome:
        """The unconstrained / fast plan when it is the answer, else the QP ladder's."""
        fp = self.fastpath
        if not self._constrained or self._options["fast_path"]:
            ts = time.perf_counter()
            v, c1, ok = (known[0], known[1], True) if known else fp.plan(dn, hn, w)
            t = time.perf_counter() - ts
            if not ok:
                raise MeasurementError(_OVERFLOW)
            if known is None and self._constrained:
                path = "fast" if fp.meets_limits(v, hn) else ""
            else:
                path = "" if self._constrained else "unconstrained"
            if path:
                self._plan = v
                P = self.problem
                z = v if P.ns == 0 else np.concatenate([v, np.zeros(P.ns)])
                return Outcome(z, _QR_SOLVED, path, "qr", P, "configured", c1, t)
        return self._limited(dn, hn, w, u_prev, limit, t0)

    def _commit(self, h: np.ndarray, u: np.ndarray, primed: bool, t0: float,
                fields: tuple[Any, ...]) -> np.ndarray:
        """Commit ``u_k``: the one commit of :meth:`step` and :meth:`hold`.

        ``u_k`` is shifted into the history ``h``, the step counted and its record kept
        (``fields``: those of :class:`StepInfo` after ``u``, up to ``c1``); returns a copy
        of ``u_k``.
        """
        self.predictor.push_input(h, u)
        self._primed = primed
        k = self.k
        self.k = k + 1
        du, z, status, raw, path, backend, its, solve_time, violation, rung, verdict, data, \
            d_used, preview, c1 = fields
        z.flags.writeable = False  # the record's plan (shared with the kept plan): read-only
        self._record = (k, u, du, z, status, raw, path, backend, its, solve_time,
                        time.perf_counter() - t0, violation, rung, verdict, data, d_used,
                        preview, c1, self._options["limit_tol"])
        self._info = None
        return u.copy()



    def hold(self, y: Any = None, *, v: Any = None) -> np.ndarray:
        """Re-apply the last input (``du = 0``) and keep the bookkeeping consistent.

        Use it when a step was rejected and no valid measurement is at hand.  ``y`` (if
        given and valid) enters the output history; otherwise the last measured output is
        assumed unchanged for this sample.  The input history shifts as after a step with
        ``du = 0``, the plan is shifted by one sample (:func:`ofmpc.blocking.shift`: one
        move, or one block with move blocking; for a later fallback), ``last`` has
        ``path == "hold"``.  Before the first measurement, ``hold(y)`` starts at rest from
        ``y`` as :meth:`step` would, and ``hold()`` leaves the controller unprimed.  ``v``
        (a measured disturbance ``v_k``) enters the history as in :meth:`step`; ``None``
        holds the last one.

        Raises
        ------
        MeasurementError
            A bad ``y`` or ``v``; the state is left as it was.
        """
        t0 = time.perf_counter()
        pred = self.predictor
        ny, nu = pred.ny, pred.nu
        yk = self._h[:ny].copy() if y is None else self._signal(y, ny, "y")
        dist = measured_disturbance(pred, v, None)
        h = self._h
        u = h[pred.input_slice].copy()
        # as step(): an unprimed controller (no measurement yet) starts at rest from y
        pred.measure(h.copy(), h, yk, self._primed, **dist)
        d_used = self._d.copy()  # d_k = [w; h_k] before u_k is shifted in, as in step()
        if self._plan is not None:
            self._plan = self._shifted(self._plan)
        z = np.zeros(self.problem.nz)
        if pred.form == "positional":
            z[: self.problem.nv] = np.tile(u, pred.Nu)
        return self._commit(h, u, self._primed or y is not None, t0, (
            np.zeros(nu), z, Status.OPTIMAL, "hold", "hold", "", 0, 0.0, 0.0, "", None,
            self.problem, d_used, None, None))


_QR_SOLVED = Solution(x=np.zeros(0), status=Status.OPTIMAL, raw_status="solved")

_OVERFLOW = ("y, w, u_applied: the step's data make the plan non-finite (values too large "
             "for this model); the controller's state is unchanged")
