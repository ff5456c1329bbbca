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
from operator import mul, sub
from typing import Any

import numpy as np
from scipy.linalg.blas import ddot

from ._firstmove import project1
from ._ladder import Outcome, QPSteps
from .disturbance import measured_disturbance
from .exceptions import MeasurementError
from .solvers import Solution, Status

__all__ = ["Stepping"]


class Stepping(QPSteps):
    """Plan, project, commit (mixed into :class:`~ofmpc.MPC`)."""

    fastpath: Any
    _d_buf: np.ndarray
    _dl: list[float] | None
    _du_pend: np.ndarray | None
    _d_next: np.ndarray
    _lazy: tuple[Any, Any] | None  # (d, du) of a lean step whose plan is not formed yet
    _plan_v: np.ndarray | None
    _lean: tuple[Any, ...] | None
    _first: np.ndarray | None
    _anchor: tuple[list[float], float] | None
    _fused: tuple[np.ndarray, np.ndarray] | None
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

    # The scalar route keeps d = [w; h] as a Python list (``_dl``) while it runs; the
    # vector route leaves its u_k pending (``_du_pend``: the buffer holds the step's data,
    # which its record shares).  Anything else that reads ``_d`` first brings the buffer
    # up to date (a new one, for the vector route: the record's data stay as they were).
    @property
    def _d(self) -> np.ndarray:
        """The committed data ``d = [w; h]`` (the array buffer, in step with the list)."""
        dl = self._dl
        if dl is not None:
            self._d_buf[:] = dl
            self._dl = None
        up = self._du_pend
        if up is not None:
            d = self._d_buf.copy()
            self.predictor.push_input(d[self.predictor.ny :], up)
            self._d_buf, self._du_pend = d, None
        return self._d_buf

    @_d.setter
    def _d(self, value: np.ndarray) -> None:
        self._d_buf = value
        self._dl = self._du_pend = None

    @property
    def _plan(self) -> np.ndarray | None:
        """The last plan ``v`` (warm start, fallback, hold); the scalar route's on demand."""
        if self._lazy is not None:
            self._plan_v = self._lean_plan(*self._lazy)
            self._lazy = None
        return self._plan_v

    @_plan.setter
    def _plan(self, value: np.ndarray | None) -> None:
        self._plan_v = value
        self._lazy = None

    def _lean_plan(self, d: Any, du: Any) -> np.ndarray:
        """The plan of a lean step (data ``d``): ``v = K d``, its first move the applied ``du``."""
        v = self.fastpath.plan_of(np.array(d))[0]
        v[: self.predictor.nu] = du
        v.flags.writeable = False
        return v

    def _lean_record(self, rec: tuple[Any, ...]) -> tuple[Any, ...]:
        """A lean step's record with its plan and data as arrays (read by ``last``)."""
        d = np.array(rec[15])
        v, c1 = self.fastpath.plan_of(d)
        v[: self.predictor.nu] = rec[2]
        P = rec[14]
        z = v if not P.ns else np.concatenate([v, np.zeros(P.ns)])
        z.flags.writeable = False
        return (*rec[:3], z, *rec[4:15], d, rec[16], c1, *rec[18:])

    def _step1(self, y: float, w: float, t0: float) -> np.ndarray:
        """:meth:`step` of a SISO controller called with floats: no arrays on the way.

        ``d = [w; y_k .. y_{k-n}; u_{k-1} ..]`` is a Python list; ``du_k = k_1 . d`` (the
        first row of the plan map).  With limits, the unconstrained plan meets every
        limit row iff the smallest slack ``min(c_s - F_s d)`` of the rows scaled to unit
        norm (:meth:`FastPath.scaled_rows`) is ``>= 0``; since each slack moves by at most
        ``max|d' - d|``, and by at most ``c . |d' - d|`` (``c_j`` the largest ``|F_s,ij|``
        of column ``j``: far less where the data move along columns the rows barely read),
        between two data vectors, a step whose ``d`` is within the last evaluated slack of
        that step's ``d`` (the anchor) by either measure meets them all without the
        product (:meth:`_meets_rows`).  The first move is projected onto the hard limits,
        ``u_k = u_{k-1} + du_k``, and ``u_k`` enters the history.  The plan itself is
        formed only when read (``last``, a fallback, :meth:`hold`).  A plan that misses a
        limit goes to the QP ladder on the array route.  Plausible data cannot fail here:
        the plan is proved finite at set-up (:class:`~ofmpc._setup.Runtime`).
        """
        k1, o1, S, lim1, anchored, rng, ltol, cw = self._lean  # type: ignore[misc]
        if not (abs(y) <= rng and abs(w) <= rng):
            self._plausible(y, w, None)
        hl = self._dl
        if hl is None:
            hl = self._d.tolist()
        if self._primed:
            d = [w, y, *hl[1 : o1 - 1], *hl[o1:]]
        else:
            d = [w, *(y,) * (o1 - 1), *hl[o1:]]
        ts = time.perf_counter()
        du = sum(map(mul, k1, d))
        anchor = self._anchor
        if S is None:
            path = "unconstrained"
        elif anchor is not None and (
                max(dev := [*map(abs, map(sub, d, anchor[0]))]) <= anchor[1]
                or sum(map(mul, cw, dev)) <= anchor[1]):
            path = "fast"  # every slack >= s_a - min(max|d - d_a|, c . |d - d_a|) >= 0
        elif self._meets_rows(d, S, anchored):
            path = "fast"
        else:  # a limit missed: the QP ladder, on arrays
            return self._lean_qp(d, t0)
        solve_time = time.perf_counter() - ts
        up = d[o1]
        if lim1 is not None:
            du = project1(du, up, *lim1)
        u = up + du
        self._dl = [*d[:o1], u, *d[o1:-1]]  # the commit: u_k into the history
        self._lazy = (d, du)
        self._primed = True
        k = self.k
        self.k = k + 1
        self._record = (k, u, du, None, Status.OPTIMAL, "solved", path, "qr", 0, solve_time,
                        time.perf_counter() - t0, 0.0, "configured", None, self.problem,
                        d, None, None, ltol)
        self._info = None
        return np.array((u,))

    def _meets_rows(self, d: list[float], S: np.ndarray, anchored: bool) -> bool:
        """The scalar route's fast-path test, evaluated: the plan of ``d`` meets every row.

        :meth:`_step1` tests the anchor ``(d_a, s_a)`` first: the last data evaluated and
        their smallest slack, kept while ``s_a >= 0``; every slack at ``d`` is at least
        ``s_a - min(max|d - d_a|, c . |d - d_a|)``.  This evaluation sets the anchor (when
        ``anchored``).
        """
        r = S.dot([*d, 1.0])  # c_s - F_s d (the constant folded in: no subtraction)
        slack = float(r[r.argmin()])  # argmin: a third of min's cost here; NaN propagates
        tol = _BORDER * (1.0 + max(map(abs, d)))
        if slack > tol:
            if anchored:  # the margin kept: inside the anchor the exact test agrees too
                self._anchor = (d, slack - tol)
            return True
        self._anchor = None
        if slack < -tol:
            return False
        dn = np.array(d)  # within rounding of a limit (or NaN): the plan itself decides
        return self._meets_exactly(dn, dn[1:])

    def _meets_exactly(self, dn: np.ndarray, hn: np.ndarray) -> bool:
        """The fast-path test on the plan itself (:meth:`FastPath.meets_limits`).

        Where the scaled rows put the plan within ``_BORDER`` (relative) of a limit, their
        folded rounding could decide otherwise than the general route: this test is its.
        """
        fp = self.fastpath
        return fp.meets_limits(fp.plan_of(dn)[0], hn)

    def _lean_qp(self, d: list[float], t0: float) -> np.ndarray:
        """A scalar-route step whose unconstrained plan misses a limit: the array route.

        The committed buffer becomes the spare (:meth:`_finish`): it is brought up to date
        only when the last vector step's record shares it (a pending ``u_k``); the list
        holds the committed data otherwise.
        """
        if self._du_pend is not None:
            self._d  # noqa: B018  (a new buffer: the record's data stay as they were)
        dn = self._d_next
        dn[:] = d
        o1 = self._lean[1]  # type: ignore[index]
        return self._finish(t0, dn, dn[1:], dn[:1], None, dn[o1 : o1 + 1].copy(),
                            self._options["time_limit"], True)

    def _step_vectors(self, y: np.ndarray, w: np.ndarray, t0: float) -> np.ndarray | None:
        """:meth:`step` with ``y`` and a constant ``w`` as float vectors of shape ``(ny,)``.

        The tentative data as in the general route, in the spare buffer; ``x . x`` of
        ``x = [w; y_k]`` there within ``data_range**2`` proves both finite and every entry
        within the data range (None when it is not, NaN included: the general route
        then decides exactly, and says why; nothing is committed).  An
        unconstrained incremental plan is applied here directly (no limits: nothing to
        project), the rest goes on to :meth:`_finish`.
        """
        pred = self.predictor
        ny = pred.ny
        dn = self._d_next
        hn = dn[ny:]
        up = self._du_pend
        if up is None:
            pred.measure(self._d[ny:], hn, y, self._primed)
        else:  # the last lean step's u_k not yet in its data: both shifts in one pass
            pred.shift_in(self._d_buf[ny:], up, hn, y)
        dn[:ny] = w
        x, rng = dn[: 2 * ny], self._options["data_range"]
        if not ddot(x, x) <= rng * rng:  # BLAS ddot: an overflow is inf, never a warning
            return None
        K1 = self._first  # (the input slot is read only where u_prev is not pending)
        if self._constrained:
            fused = self._fused
            if fused is None:
                return self._finish(t0, dn, hn, dn[:ny], None, hn[pred.input_slice].copy(),
                                    self._options["time_limit"])
            ts = time.perf_counter()  # the fast-path test and the first move: one product
            out = fused[0].dot(dn)
            r = fused[1] - out[pred.nu :]
            slack = float(r[r.argmin()])  # (argmin, not min: NaN propagates the same)
            tol = _BORDER * (1.0 + math.sqrt(ddot(dn, dn)))
            if not slack > tol and (slack < -tol or not self._meets_exactly(dn, hn)):
                return self._finish(t0, dn, hn, dn[:ny], None, hn[pred.input_slice].copy(),
                                    self._options["time_limit"], True)
            solve_time = time.perf_counter() - ts
            u_prev = hn[pred.input_slice].copy() if up is None else up
            du = self.problem.project(out[: pred.nu], u_prev)
            path = "fast"
        elif K1 is None or pred.form != "incremental" or not self._finite_by_bound:
            return self._finish(t0, dn, hn, dn[:ny], None, hn[pred.input_slice].copy(),
                                self._options["time_limit"])
        else:
            ts = time.perf_counter()  # the first move only: du_k = K_1 d; the plan on demand
            du = K1.dot(dn)
            solve_time = time.perf_counter() - ts
            u_prev = hn[pred.input_slice] if up is None else up
            path = "unconstrained"
        u = u_prev + du  # a new array (u_prev may be a view of the buffer)
        # The commit: dn (this step's data) becomes the committed buffer as it is, with
        # u_k pending (the next lean step shifts it in with y_{k+1}; anything else that
        # reads _d forms the data with it first): no copy for the record, no shift now.
        # dn is the spare again only two steps on, when this record is gone.
        self._d_next = self._d_buf
        self._d_buf, self._du_pend = dn, u
        self._lazy = (dn, du)
        self._primed = True
        k = self.k
        self.k = k + 1
        self._record = (k, u, du, None, Status.OPTIMAL, "solved", path, "qr", 0, solve_time,
                        time.perf_counter() - t0, 0.0, "configured", None, self.problem,
                        dn, None, None, self._options["limit_tol"])
        self._info = None
        return u.copy()

    def _finish(self, t0: float, dn: np.ndarray, hn: np.ndarray, w: np.ndarray,
                preview: np.ndarray | None, u_prev: np.ndarray, limit: float | None,
                missed: bool = False) -> np.ndarray:
        """The plan of this step, its first move applied and committed (steps 2-5).

        ``missed``: the caller's fast-path test failed already (straight to the QP
        ladder).  Never raises for a solver failure: the fallback applies.
        """
        out = self._plan_of(t0, dn, hn, w, u_prev, limit, missed)
        z, P, nu = out.z, out.data, self.predictor.nu
        # the hard limits hold exactly, not to a tolerance (ProblemData.project)
        if self.predictor.form == "incremental":
            if P.lim1 is not None and out.bounds is None:  # one input: on floats
                up = float(u_prev[0])
                z[0] = du1 = project1(float(z[0]), up, *P.lim1)
                du, u = np.array((du1,)), np.array((up + du1,))
            else:
                z[:nu] = P.project(z[:nu], u_prev, out.bounds)
                du = z[:nu].copy()
                u = u_prev + du
        else:
            z[:nu] = u_prev + P.project(z[:nu] - u_prev, u_prev, out.bounds)
            u = z[:nu].copy()
            du = u - u_prev
        d_used = dn.copy()  # the record's copy, before u_k enters the history
        self._d_next = self._d_buf  # (up to date here, or the last vector step's data:
        self._d = dn  # the spare, as its record goes now; a pending u_k is in dn)
        sol = out.solution
        return self._commit(hn, u, True, t0, (
            du, z, sol.status, sol.raw_status, out.path, out.backend, sol.iterations,
            out.solve_time, out.violation, out.rung, out.verdict, out.data, d_used, preview,
            out.c1))

    def _plan_of(self, t0, dn, hn, w, u_prev, limit, missed) -> Outcome:
        """The unconstrained / fast plan when it is the answer, else the QP ladder's."""
        fp = self.fastpath
        if not missed and (not self._constrained or self._options["fast_path"]):
            ts = time.perf_counter()
            v, c1, ok = fp.plan(dn, hn, w)
            t = time.perf_counter() - ts
            if not ok:
                raise MeasurementError(_OVERFLOW)
            if self._constrained:
                path = "fast" if fp.meets_limits(v, hn) else ""
            else:
                path = "unconstrained"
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


#: Relative distance to a limit within which the lean routes' folded rows leave the
#: fast-path decision to the plan itself (:meth:`Stepping._meets_exactly`).
_BORDER = 1e-9

_QR_SOLVED = Solution(x=np.zeros(0), status=Status.OPTIMAL, raw_status="solved")

_OVERFLOW = ("y, w, u_applied: the step's data make the plan non-finite (values too large "
             "for this model); the controller's state is unchanged")
