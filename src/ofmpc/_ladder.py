"""The QP side of a control step: the relaxation ladder, the verification, the fallback.

:class:`QPSteps` is a part of :class:`~ofmpc.MPC` (a mixin on the controller's state:
its rungs, options, last plan).  A step whose unconstrained plan misses a limit comes
here (DESIGN.md, "Data flow of one control step", 4):

* the first move's bounds at ``u_{k-1}``; beyond the amplitude range farther than one move
  returns: the recovery move (every input, or the QP keeps the others);
* each rung of the ladder (limits as configured, then softened), each backend of its chain
  in turn: this step's vectors in the rung's workspace, the solve (in exactly scaled units
  when the data are large), the optimality check (:mod:`ofmpc.refine`); the first verified
  plan wins;
* none verified: the documented fallback (the previous plan shifted by one move, clipped).
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from . import blocking
from ._firstmove import bounds1
from .solvers import Backend, Solution, Status

if TYPE_CHECKING:
    from ._setup import Rung
    from .problem import ProblemData, StepWorkspace

__all__ = ["Outcome", "QPSteps"]

#: Data scale beyond which a QP is handed to its solver in scaled units.
SCALE_FROM = 1e4


class Outcome:
    """How a step's plan was found (``solution``: what the record reads of the solve)."""

    __slots__ = ("z", "solution", "path", "backend", "data", "rung", "c1", "solve_time",
                 "violation", "verdict", "bounds")

    def __init__(self, z: np.ndarray, solution: Solution | Accepted, path: str, backend: str,
                 data: ProblemData, rung: str, c1: np.ndarray | None, solve_time: float,
                 violation: float = 0.0, verdict: Any = None) -> None:
        self.z, self.solution, self.path, self.backend = z, solution, path, backend
        self.data, self.rung, self.c1, self.solve_time = data, rung, c1, solve_time
        self.violation, self.verdict = violation, verdict
        self.bounds: tuple[np.ndarray, np.ndarray] | None = None


class Accepted:
    """A verified QP plan's status for the step's record (what the commit reads of it)."""

    __slots__ = ("raw_status", "iterations")
    status = Status.OPTIMAL

    def __init__(self, raw_status: str, iterations: int) -> None:
        self.raw_status, self.iterations = raw_status, iterations


class QPSteps:
    """The controller's QP steps (mixed into :class:`~ofmpc.MPC`)."""

    problem: ProblemData
    _rungs: list[Rung]
    _options: dict[str, Any]
    _plan: np.ndarray | None
    _reserve: float
    qp: Backend | None
    predictor: Any

    def _limited(self, dn, hn, w, u_prev, time_limit, t0) -> Outcome:
        """The plan of a step whose unconstrained plan misses a limit (module docstring)."""
        P = self.problem
        if P.lims is not None:  # few inputs: the bounds on floats; arrays only to recover
            if P.lim1 is not None:
                lo1, hi1 = bounds1(float(u_prev[0]), *P.lim1)
                inside = lo1 <= hi1
            else:
                each = (bounds1(up, *q) for up, q in zip(u_prev.tolist(), P.lims, strict=True))
                inside = all(lo <= hi for lo, hi in each)
            if inside:
                return self._qp(dn, hn, w, u_prev, None, None, time_limit, t0, None)
        lo, hi = P.first_move_bounds(u_prev)
        out = lo > hi
        if out.any():
            if out.all() or self.predictor.form != "incremental":
                found = self._recovery(u_prev, lo, hi)
            else:  # only those inputs recover; the QP optimises the others around theirs
                found = self._qp(dn, hn, w, u_prev, lo, hi, time_limit, t0, out)
        else:
            found = self._qp(dn, hn, w, u_prev, lo, hi, time_limit, t0, None)
        found.bounds = (lo, hi)  # the projection then reuses them
        return found

    def _qp(self, dn, hn, w, u_prev, lo, hi, time_limit, t0, out) -> Outcome:
        """Climb the ladder: each rung's backends in turn; the first verified plan wins.

        ``time_limit`` bounds the whole step: each solve gets what is left of it, less a
        reserve for the check after it (a running mean of its cost, doubled).
        """
        failures: list[str] = []
        status, solve_time, point = Status.ERROR, 0.0, None
        for rung in self._rungs:
            D, ws = rung.data, rung.workspace
            ws.fill(dn, hn, w)
            if out is not None:
                ws.recovering(out, lo, hi)
            for backend in rung.backends:
                budget = None
                if time_limit is not None and backend.supports_time_limit:
                    budget = time_limit - (time.perf_counter() - t0) - self._reserve
                    if budget <= 0.0:
                        failures.append(f"{backend.name}: the step's time budget was spent")
                        return self._fallback(u_prev, _failed(Status.TIME_LIMIT, failures,
                                                              point), solve_time)
                warm = None
                if self._options["warm_start"] and backend.supports_warm_start:
                    warm = self._warm(D.nz, D.nv)
                res, unit = scaled_solve(backend, ws, warm, budget)
                certify = backend.exact_duals
                if time_limit is None:
                    verdict, status, why, iterations, seconds, x = _verify(rung, res, certify,
                                                                           None, unit)
                else:  # the reserve for the check: a running mean of its cost, doubled
                    t_check = time.perf_counter()
                    verdict, status, why, iterations, seconds, x = _verify(
                        rung, res, certify, t0 + time_limit, unit)
                    self._reserve = 0.8 * self._reserve + 0.4 * (time.perf_counter() - t_check)
                solve_time += seconds
                if verdict is None:
                    failures.append(f"{backend.name}: {why}")
                    if rung is self._rungs[0]:  # the rejected point, for last.violation
                        point = x
                    continue
                z = cast(np.ndarray, verdict.z)
                self._plan = z[: D.nv].copy()
                if verdict.changes > 0:
                    why += f" (refined: {verdict.changes} active-set corrections)"
                elif verdict.changes < 0:
                    why += " (the solver's point verified as it is)"
                path = "qp"
                if out is not None:
                    path = "recovery"
                    why = (f"inputs {np.flatnonzero(out).tolist()} recover at the rate limit; "
                           f"the others optimised: {why}")
                return Outcome(z, Accepted(why, iterations), path, backend.name, D, rung.name,
                               None, solve_time, 0.0, verdict)
        return self._fallback(u_prev, _failed(status, failures, point), solve_time)

    def _warm(self, nz: int, nv: int) -> np.ndarray | None:
        """The warm start: the last plan shifted, zero slacks."""
        if self._plan is None:
            return None
        z = np.zeros(nz)
        z[:nv] = self._shifted(self._plan)
        return z

    def _shifted(self, v: np.ndarray) -> np.ndarray:
        """The plan ``v`` shifted by one sample: :func:`ofmpc.blocking.shift`.

        One move (last move: zero increment / held amplitude); with move blocking, the
        per-sample plan shifted and re-aggregated to the blocks, i.e. shifted by one block.
        """
        P = self.predictor
        return blocking.shift(v, getattr(P, "blocks", (1,) * P.Nu), P.nu, P.form)

    def _fallback(self, u_prev: np.ndarray, sol: Solution, solve_time: float) -> Outcome:
        """The documented fallback: the previous plan shifted by one move.

        Its first move is clipped to the hard limits; a zero increment when there is no
        previous plan.
        """
        P, nu = self.problem, self.predictor.nu
        if self._plan is not None:
            v = self._shifted(self._plan)
        else:
            v = np.zeros(P.nv)
            if self.predictor.form == "positional":
                v[:] = np.tile(u_prev, self.predictor.Nu)
        du0 = v[:nu] if self.predictor.form == "incremental" else v[:nu] - u_prev
        du0 = P.project(du0, u_prev)  # clipped to the hard limits (recovery beyond them)
        v[:nu] = du0 if self.predictor.form == "incremental" else u_prev + du0
        self._plan = v  # consecutive fallbacks keep shifting; no warm start from a failure
        z = np.concatenate([v, np.zeros(P.ns)])
        x = sol.x
        violation = self._rungs[0].workspace.violation(
            x, self._options["limit_tol"], soft=False) if x.shape == (P.nz,) and x.size else 0.0
        return Outcome(z, sol, "fallback", self.qp.name if self.qp else "", P, "", None,
                       solve_time, violation)

    def _recovery(self, u_prev: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Outcome:
        """Hard limits unreachable this step: move toward the amplitude range at the rate limit."""
        P, nu = self.problem, self.predictor.nu
        # Below the range: lo = u_min - u_prev > du_max = hi >= 0 -> move by hi (= du_max);
        # above it: hi = u_max - u_prev < du_min = lo <= 0 -> move by lo (= du_min).
        du0 = np.where(lo > hi, np.where(lo > 0, hi, lo), np.clip(0.0, lo, hi))
        z = np.zeros(P.nz)
        if self.predictor.form == "incremental":
            z[:nu] = du0
        else:
            z[: P.nv] = np.tile(u_prev + du0, self.predictor.Nu)
        self._plan = None
        sol = Solution(x=z, status=Status.INFEASIBLE,
                       raw_status="hard limits unreachable from u_{k-1}: recovering at the "
                       "rate limit")
        return Outcome(z, sol, "recovery", "", P, "", None, 0.0)


def _verify(rung: Rung, res: Solution | tuple[Any, ...], certify: bool,
            deadline: float | None = None, unit: float = 1.0) -> tuple[Any, ...]:
    """Judge the solver's answer ``res``: ``(verdict, status, text, iterations, seconds, x)``.

    ``res``: a :class:`Solution`, or the tuple of a finite OPTIMAL / INACCURATE point
    (:meth:`Backend.solve_lean`).  The verdict when the solver's point (or, stopped at its
    iteration limit, its last iterate) proves optimal, else None with the status to
    report and why; ``x`` is the point judged (the rejected point of a failure).
    ``certify``: the solver's multipliers are tried as a certificate first; ``deadline``
    (``perf_counter`` seconds): the end of the step's time budget, which the check's own
    solve does not run past; ``unit``: the scale the QP was solved in (:func:`scaled_solve`).
    """
    if type(res) is tuple:
        x, _, raw, iterations, seconds, y_box, y_rows = res
        status = Status.INACCURATE
    else:
        sol = cast(Solution, res)
        raw, iterations, seconds = sol.raw_status, sol.iterations, sol.solve_time
        x = sol.x if sol.candidate is None else sol.candidate
        if sol.status is Status.OPTIMAL or sol.status is Status.INACCURATE:
            status = Status.INACCURATE
        elif sol.status is Status.ITERATION_LIMIT and sol.candidate is not None:
            status, raw = sol.status, f"{raw} (last iterate)"
        else:
            return None, sol.status, raw, iterations, seconds, x
        if x.shape != (rung.data.nz,) or not np.isfinite(x).all():
            return (None, status, f"{raw} (verification: the plan is not a finite vector)",
                    iterations, seconds, x)
        y_box, y_rows = sol.y_box, sol.y_rows
    ws = rung.workspace
    verdict = rung.check.refine(x, ws.g, ws.l, ws.u, (y_box, y_rows), certify, deadline, unit)
    if not verdict.ok:
        return (None, status, f"{raw}; optimality check: {verdict.reason}", iterations,
                seconds, x)
    return verdict, Status.OPTIMAL, raw, iterations, seconds, x


def scaled_solve(backend: Backend, ws: StepWorkspace, warm: np.ndarray | None,
                 budget: float | None) -> tuple[Solution | tuple[Any, ...], float]:
    """Solve this step's QP, in scaled units when its data are large.

    With ``z = s zs`` the QP ``min 1/2 z'Hz + g'z, l <= Cz <= u, lb <= z <= ub`` is
    ``s^2`` times ``min 1/2 zs'H zs + (g/s)'zs`` with the bounds divided by ``s``: the same
    problem, whose vectors are of order one for ``s`` the size of the data (its multipliers
    ``s`` times smaller).  ``s`` is a power of two, so the scaling is exact in floating
    point.  Solvers misjudged feasible QPs built from data of 1e8 and more (Clarabel:
    every step failed); scaled, they solve them.  The point (and a stopped solve's last
    iterate) and the multipliers come back in the QP's units.
    The answer is :meth:`Backend.solve_lean`'s (a usable point as a tuple, scaled back
    when it stays finite; else a :class:`Solution`), scaled or not.
    Returns the answer and ``s`` (1.0 unscaled): the point is exact at best to ``s`` times
    the rounding (the optimality check's certificate allows for it).
    """
    D = ws.data
    if not ws.exceeds(SCALE_FROM):  # the vectors are the library's own: the trusted entry
        return backend.solve_lean(ws.g, ws.l, ws.u, D.lb, D.ub, warm, budget), 1.0
    s = 2.0 ** math.frexp(ws.data_scale())[1]
    out = backend.solve_lean(ws.g / s, ws.l / s, ws.u / s, D.lb / s, D.ub / s,
                             None if warm is None else warm / s, budget)
    if type(out) is tuple:  # a finite point: the lean answer, in the QP's units
        x, status, text, iterations, seconds, y_box, y_rows = out
        x = x * s
        text = f"{text} (scaled 1/{s:g})"
        y_box = None if y_box is None else y_box * s
        y_rows = None if y_rows is None else y_rows * s
        if math.isfinite(x.dot(x)):
            return (x, status, text, iterations, seconds, y_box, y_rows), s
        return Solution(x=x, status=status, raw_status=text, iterations=iterations,
                        solve_time=seconds, y_rows=y_rows, y_box=y_box), s
    sol = cast(Solution, out)
    cand = None if sol.candidate is None else sol.candidate * s
    # its KKT conditions times s are the QP's: the multipliers scale as z (exactly), so
    # an active-set solver's duals still certify the point (mpc.qp.exact_duals)
    y_rows = None if sol.y_rows is None else sol.y_rows * s
    y_box = None if sol.y_box is None else sol.y_box * s
    return Solution(x=sol.x * s, status=sol.status,
                    raw_status=f"{sol.raw_status} (scaled 1/{s:g})",
                    iterations=sol.iterations, solve_time=sol.solve_time, y_rows=y_rows,
                    y_box=y_box, candidate=cand), s


def _failed(status: Status, failures: list[str], point: np.ndarray | None) -> Solution:
    """The Solution reported on a fallback.

    It carries the last failure's status, every reason, and the last rejected point of the
    configured rung (its hard-limit violation is reported; none: an empty ``x``).
    """
    return Solution(x=np.zeros(0) if point is None else point, status=status,
                    raw_status="; ".join(failures))
