"""The offset-free MPC controller: history buffers, ``step(y_k, w) -> u_k``, the last plan.

One control step (DESIGN.md, "Data flow of one control step"):

1. the measured ``y_k`` enters the history of past outputs (and so of output increments);
2. the predictor's constant map gives the free response ``f = M h_k`` (eq. (19)-(22));
3. the problem forms ``b = [Qy (w - f); 0]`` (eq. (30)) and, for a QP, ``g`` and the bounds;
4. the QR backend solves the unconstrained least squares (eq. (31)); with limits present
   its plan is kept when it meets every limit (the *fast path*), otherwise a QP backend
   solves and the library verifies its plan;
5. ``u_k = u_{k-1} + du_k`` (eq. (32)); the history shifts; ``last`` records the step.
"""

from __future__ import annotations

import math
import reprlib
import time
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dtrtrs

from ._runtime import FINITE_MESSAGE, reference, signal
from ._setup import checked_options, make_qp_backends, time_limit_option
from ._setup import twin as _twin
from ._validation import all_bounded, as_float_array, bounded_scalar
from .exceptions import (
    ConfigurationError,
    MeasurementError,
)
from .limits import Limits
from .models import ARXModel
from .predictor import Form, Predictor
from .problem import Problem
from .refine import ActiveSetCheck
from .solvers import (
    Backend,
    Solution,
    Status,
    unconstrained_qp,
)
from .solvers.qr_ import QRBackend
from .stepinfo import PATHS, StepInfo

if TYPE_CHECKING:
    from .diagnostics import Review

__all__ = ["MPC", "PATHS", "StepInfo"]


class _Rung:
    """One rung of the relaxation ladder: a problem, its backend chain, its optimality check."""

    __slots__ = ("name", "problem", "backends", "check")

    def __init__(self, name: str, problem: Problem, backends: list[Backend], R: np.ndarray,
                 tol: float) -> None:
        self.name, self.problem, self.backends = name, problem, backends
        P = problem
        L = np.eye(P.nz)
        L[: P.nv, : P.nv] = R.T  # H_vv = A_v^T A_v = R1^T R1; the slack block is I
        self.check = ActiveSetCheck(P.H, P.C, P.lb, P.ub, L, tol=tol)
        for backend in backends:
            backend.setup(P.qp_data())


class MPC:
    """Offset-free model predictive controller (K. Belda's incremental ARX method).

    Parameters
    ----------
    model
        The :class:`~ofmpc.ARXModel` used for prediction.
    N, Nu, No
        Prediction, control and initial-insensitivity horizons: outputs ``y_{k+No+1} ..
        y_{k+N}`` are weighted, ``Nu`` moves are free (``du = 0`` after them).
        ``1 <= Nu <= N`` (default ``Nu = N``), ``0 <= No < N``.
    Qy, Qu
        Output and input weights as *least-squares factors* (they multiply residuals):
        ``J = ||Qy (y_hat - w)||^2 + ||Qu du||^2`` (eq. (24)-(26)), so the QP Hessian is
        ``G^T Qy^T Qy G + Qu^T Qu``.  A scalar, a per-channel vector, a per-step matrix or
        a full horizon matrix.
    form
        ``"incremental"`` (offset-free; ``Qu`` weighs ``du``) or ``"positional"`` (the
        paper's baseline of Fig. 2; ``Qu`` weighs ``u`` and an offset remains).
    limits
        :class:`~ofmpc.Limits`; ``None`` for an unconstrained controller.
    solver
        ``"qr"`` (the paper's QR least squares; with limits the fast path, then
        ``qp_solver``), a QP backend name (``"daqp"``, ``"osqp"``, ``"proxsuite"``,
        ``"clarabel"``, ``"qpsolvers:<name>"``) or a :class:`~ofmpc.solvers.Backend`.
    qp_solver
        With ``solver="qr"`` and limits: the QP backend for steps the fast path cannot
        take (default: the fastest installed, DAQP first).
    solver_options
        Options of the QP backend (validated by it).
    fast_path, warm_start, limit_tol, time_limit
        Try the unconstrained plan first (default True); warm-start QP backends that
        support it; relative tolerance of the hard-limit verification; per-step solver
        time budget in seconds (``None`` = none).
    explicit_gain
        Replace the per-step back substitution ``R1 z = c1`` by the precomputed explicit
        gain ``R1^{-1}`` (one matrix-vector product; the same plan to rounding).  Default
        False: the paper's back substitution.
    """

    def __init__(
        self,
        model: ARXModel,
        N: int = 10,
        Nu: int | None = None,
        No: int = 0,
        Qy: Any = 1.0,
        Qu: Any = 0.1,
        *,
        form: Form = "incremental",
        limits: Limits | None = None,
        solver: str | Backend = "qr",
        qp_solver: str | None = None,
        solver_options: dict[str, Any] | None = None,
        **options: Any,
    ) -> None:
        self.options = checked_options(options)
        self.model = model
        make = getattr(model, "predictor", None)  # a model may bring its own (state space)
        self.predictor = make(N, Nu, form) if callable(make) else Predictor(model, N, Nu, form)
        self.problem = Problem(self.predictor, No, Qy, Qu, limits)
        self.limits = limits
        P = self.problem
        self.qr = QRBackend()
        self.qr.setup(unconstrained_qp(P.H[: P.nv, : P.nv], np.zeros(P.nv), P.A_v))
        chain = make_qp_backends(P, solver, qp_solver, solver_options or {})
        self.qp: Backend | None = chain[0] if chain else None
        self.solver_name = self.qp.name if self.qp is not None and solver != "qr" else "qr"
        Q1T = cast(np.ndarray, self.qr.Q1)
        P.unconstrained_maps(Q1T)  # set up with A: Q1 exists
        self._R = self.qr.R
        tol = self.options["kkt_tol"]
        # The relaxation ladder (limits.py): the limits as configured, then, when some
        # output limits are hard, the same limits all soft.
        self._rungs: list[_Rung] = []
        if chain:
            self._rungs.append(_Rung("configured", P, chain, self._R, tol))
            if P.hard_outputs:
                soft = Problem(self.predictor, No, Qy, Qu, limits, soften=True)
                soft.unconstrained_maps(Q1T)
                self._rungs.append(_Rung("softened", soft, [_twin(b) for b in chain],
                                         self._R, tol))
        self._gain = None
        if self.options["explicit_gain"]:
            Rinv = scipy.linalg.solve_triangular(self._R, np.eye(P.nv))
            self._gain = (Rinv @ P.K_c1, Rinv @ P.K_pw, Rinv @ P.K_ph)
        self._constrained = self.qp is not None and (
            P.has_constraints or not self.options["fast_path"]
        )
        self.reset()

    # -- properties ---------------------------------------------------------------------
    @property
    def N(self) -> int:
        return self.predictor.N

    @property
    def Nu(self) -> int:
        return self.predictor.Nu

    @property
    def No(self) -> int:
        return self.problem.No

    @property
    def ny(self) -> int:
        return self.predictor.ny

    @property
    def nu(self) -> int:
        return self.predictor.nu

    @property
    def form(self) -> str:
        return self.predictor.form

    @property
    def u_prev(self) -> np.ndarray:
        """The last applied input ``u_{k-1}`` (a copy)."""
        return self._h[self.predictor.input_slice].copy()

    @property
    def _h(self) -> np.ndarray:
        """The committed history ``h_{k-1}`` (a view)."""
        return self._d[self.predictor.ny :]

    # -- state ------------------------------------------------------------------------------
    def reset(self, y: Any = None, u: Any = None) -> None:
        """Start afresh at rest: past outputs equal ``y`` and past inputs equal ``u``.

        With ``y=None`` the first measurement given to :meth:`step` fills the output
        history (a bumpless start from wherever the plant is); ``u=None`` means zeros.
        """
        P = self.predictor
        u0 = np.zeros(P.nu) if u is None else self._signal(u, P.nu, "u", ConfigurationError)
        y0 = np.zeros(P.ny) if y is None else self._signal(y, P.ny, "y", ConfigurationError)
        # d = [w; h]: the step's data vector (constant reference, then the history), two
        # buffers so that a step is committed only when it has succeeded.
        self._d = np.concatenate([np.zeros(P.ny), P.steady_history(y0, u0)])
        self._d_next = self._d.copy()
        self._primed = y is not None
        self._plan: np.ndarray | None = None  # last plan v (no slacks): warm start, fallback
        self.k = 0
        self.last: StepInfo | None = None

    # -- validation (module _runtime; kept as methods for subclasses) ----------------------
    _signal = staticmethod(signal)

    def _reference(self, w: Any) -> np.ndarray:
        return reference(w, self.ny, self.N, self.No)

    # -- the control step -----------------------------------------------------------------
    def step(
        self, y: Any, w: Any, *, u_applied: Any = None, time_limit: float | None = None
    ) -> np.ndarray:
        """One control step: measured ``y_k`` and reference ``w`` in, ``u_k`` out (eq. (32)).

        Parameters
        ----------
        y
            Measured output ``y_k``, shape ``(ny,)`` (a scalar for SISO).
        w
            Reference: a scalar, ``(ny,)`` (constant over the horizon) or a preview
            ``(K, ny)`` of ``w_{k+1}, ...`` (shorter previews hold their last value).
        u_applied
            What the actuator really applied at the previous step, if it differs from the
            last command (saturation, manual mode): the history follows it (no wind-up).
        time_limit
            Solver time budget in seconds for this step (overrides the option).

        Raises
        ------
        MeasurementError
            A wrongly shaped, non-real or non-finite ``y``, ``w`` or ``u_applied``, an
            entry beyond ``1e150`` in magnitude, or data that make the plan overflow; the
            controller's state is left exactly as it was (retry, or :meth:`hold`).
        InvalidOptionError
            ``time_limit`` is not ``None`` or a positive number; state unchanged.
        """
        t0 = time.perf_counter()
        pred = self.predictor
        ny, nu = pred.ny, pred.nu
        yk = self._signal(y, ny, "y")
        wk = None if type(w) in (float, int) and bounded_scalar(w) else self._reference(w)
        ua = None if u_applied is None else self._signal(u_applied, nu, "u_applied")
        # Tentative data d_k = [w; h_k] in the spare buffer, committed only at the end.
        d, dn = self._d, self._d_next
        hn = dn[ny:]
        uslot = pred.input_slice
        pred.measure(d[ny:], hn, yk, self._primed)
        if ua is not None:
            hn[uslot] = ua
        u_prev = hn[uslot].copy()
        if wk is None or wk.shape[0] == ny:  # constant reference: part of d
            dn[:ny] = w if wk is None else wk
            wvec, preview = dn[:ny], None
        else:
            wvec = preview = wk
        limit = self.options["time_limit"] if time_limit is None else time_limit_option(time_limit)
        out = self._solve(dn, hn, wvec, u_prev, limit, t0)
        z, P = out.z, out.problem
        if pred.form == "incremental":
            if out.path != "recovery":  # the hard limits hold exactly, not to a tolerance
                z[:nu] = P.project(z[:nu], u_prev)
            du = z[:nu].copy()
            u = u_prev + du
        else:
            if out.path != "recovery":
                z[:nu] = u_prev + P.project(z[:nu] - u_prev, u_prev)
            u = z[:nu].copy()
            du = u - u_prev
        # Commit.
        d_used = dn.copy()
        self._d, self._d_next = dn, d
        pred.push_input(hn, u)
        self._primed = True
        self.k += 1
        self.last = StepInfo(
            self.k - 1,
            u,
            du,
            z,
            out.solution.status,
            out.solution.raw_status,
            out.path,
            out.backend,
            out.solution.iterations,
            out.solve_time,
            time.perf_counter() - t0,
            out.violation,
            P,
            d_used,
            preview,
            out.c1,
            self.options["limit_tol"],
            out.rung,
            out.verdict,
        )
        return u.copy()

    def _unconstrained(self, dn: np.ndarray, hn: np.ndarray, w: np.ndarray):
        """The QR plan of eq. (31): ``c1 = Q1^T b`` from the folded maps, then ``R1 z = c1``.

        Returns ``(v, c1, ok, seconds)``; ``ok`` is False for a failed or non-finite solve.
        """
        P = self.problem
        t0 = time.perf_counter()
        const = w.shape[0] == self.ny
        if self._gain is not None:  # explicit gain: c1 is not needed (cost: from the plan)
            Kc, Kw, Kh = self._gain
            v = Kc @ dn if const else Kw @ w + Kh @ hn
            c1, info = None, 0
        else:
            c1 = P.K_c1 @ dn if const else P.K_pw @ w + P.K_ph @ hn
            v, info = dtrtrs(self._R, c1)
        t = time.perf_counter() - t0
        # v.v is finite iff every entry is (a plan beyond 1e154 counts as a failure)
        return v, c1, info == 0 and math.isfinite(v.dot(v)), t

    def _solve(self, dn, hn, w, u_prev, time_limit, t0) -> _Outcome:
        """The plan of this step and how it was found (never raises for a solver failure).

        Raises :class:`MeasurementError` (before any state changes) when the step's data
        make the unconstrained plan non-finite: the factor ``R1`` was checked non-singular
        at construction, so only data too large for the model can do that.
        """
        P = self.problem
        if not self._constrained or self.options["fast_path"]:
            v, c1, ok, t = self._unconstrained(dn, hn, w)
            if not ok:
                raise MeasurementError(
                    "y, w, u_applied: the step's data make the plan non-finite (values too "
                    "large for this model); the controller's state is unchanged"
                )
            if not self._constrained:
                path = "unconstrained"
            elif P.meets_limits(v, u_prev, hn):
                path = "fast"
            else:
                path = ""
            if path:
                self._plan = v
                z = v if P.ns == 0 else np.concatenate([v, np.zeros(P.ns)])
                return _Outcome(z, _QR_SOLVED, path, "qr", P, "configured", c1, t)
        lo, hi = P.first_move_bounds(u_prev)
        if np.any(lo > hi):
            return self._recovery(u_prev, lo, hi)
        return self._qp(dn, hn, w, u_prev, lo, hi, time_limit, t0)

    def _qp(self, dn, hn, w, u_prev, lo, hi, time_limit, t0) -> _Outcome:
        """Climb the ladder: each rung's backends in turn; the first verified plan wins.

        A backend's plan is accepted only when :class:`~ofmpc.refine.ActiveSetCheck`
        refines it on its active set to a point that satisfies the KKT conditions to
        ``kkt_tol``; the refined plan is applied.  ``time_limit`` bounds the whole step:
        each solve gets what is left of it.
        """
        failures: list[str] = []
        solve_time = 0.0
        sol: Solution | None = None
        for rung in self._rungs:
            P = rung.problem
            P.step_vectors(dn, hn, w, u_prev)
            warm = None
            for backend in rung.backends:
                budget = None
                if time_limit is not None and backend.supports_time_limit:
                    budget = time_limit - (time.perf_counter() - t0)
                    if budget <= 0.0:
                        sol = Solution(x=np.full(P.nz, np.nan), status=Status.TIME_LIMIT,
                                       raw_status="the step's time budget was spent")
                        failures.append(f"{backend.name}: budget spent")
                        break
                if self.options["warm_start"] and backend.supports_warm_start:
                    warm = self._warm(P) if warm is None else warm
                sol = backend.solve(P.g, P.l, P.u, P.lb, P.ub, warm_start=warm,
                                    time_limit=budget)
                solve_time += sol.solve_time
                if sol.status is Status.OPTIMAL or sol.status is Status.INACCURATE:
                    x = sol.x
                    if x.shape == (P.nz,) and np.isfinite(x).all():
                        verdict = rung.check.refine(x, P.g, P.l, P.u)
                        if verdict.ok:
                            z = cast(np.ndarray, verdict.z)
                            self._plan = z[: P.nv].copy()
                            raw = sol.raw_status
                            if verdict.changes:
                                raw += f" (refined: {verdict.changes} active-set corrections)"
                            accepted = Solution(x=z, status=Status.OPTIMAL, raw_status=raw,
                                                iterations=sol.iterations,
                                                solve_time=sol.solve_time)
                            return _Outcome(z, accepted, "qp", backend.name, P, rung.name,
                                            None, solve_time, 0.0, verdict)
                        failures.append(f"{backend.name}: {sol.raw_status}; optimality "
                                        f"check: {verdict.reason}")
                        sol = Solution(x=x, status=Status.INACCURATE,
                                       raw_status=failures[-1], iterations=sol.iterations,
                                       solve_time=sol.solve_time)
                        continue
                    failures.append(f"{backend.name}: {sol.raw_status} (verification: the "
                                    f"plan is not a finite vector of size {P.nz})")
                    sol = Solution(x=np.full(P.nz, np.nan), status=Status.INACCURATE,
                                   raw_status=failures[-1], iterations=sol.iterations,
                                   solve_time=sol.solve_time)
                    continue
                failures.append(f"{backend.name}: {sol.raw_status}")
            else:
                continue
            break  # the budget was spent
        if sol is None:  # not reached: a constrained controller has a rung with a backend
            sol = Solution(x=np.zeros(0), status=Status.ERROR, raw_status="no QP backend")
        if len(failures) > 1:
            sol = Solution(x=sol.x, status=sol.status, raw_status="; ".join(failures),
                           iterations=sol.iterations, solve_time=sol.solve_time)
        return self._fallback(u_prev, lo, hi, sol, solve_time)

    def _warm(self, P: Problem) -> np.ndarray | None:
        """The warm start for problem ``P``: the last plan shifted, zero slacks."""
        if self._plan is None:
            return None
        z = np.zeros(P.nz)
        z[: P.nv] = self._shifted(self._plan)
        return z

    def _shifted(self, v: np.ndarray) -> np.ndarray:
        """The plan ``v`` shifted by one move (last move: zero increment / held amplitude)."""
        nu, nv = self.nu, self.problem.nv
        out = v.copy()
        out[:-nu] = v[nu:nv]
        out[-nu:] = 0.0 if self.form == "incremental" else v[nv - nu : nv]
        return out

    def _fallback(self, u_prev, lo, hi, sol, solve_time: float) -> _Outcome:
        """The documented fallback: previous plan shifted by one, first move clipped to the
        hard limits; zero increment when there is no previous plan."""
        P, nu = self.problem, self.nu
        if self._plan is not None:
            v = self._shifted(self._plan)
        else:
            v = np.zeros(P.nv)
            if self.form == "positional":
                v[:] = np.tile(u_prev, self.Nu)
        du0 = v[:nu] if self.form == "incremental" else v[:nu] - u_prev
        du0 = np.clip(du0, lo, hi)
        v[:nu] = du0 if self.form == "incremental" else u_prev + du0
        self._plan = v  # consecutive fallbacks keep shifting; no warm start from a failure
        z = np.concatenate([v, np.zeros(P.ns)])
        x = sol.x
        violation = P.violation(x, self.options["limit_tol"], soft=False) if (
            x.shape == (P.nz,)) else np.inf
        return _Outcome(z, sol, "fallback", self.qp.name if self.qp else "", P, "", None,
                        solve_time, violation)

    def _recovery(self, u_prev, lo, hi) -> _Outcome:
        """Hard limits unreachable this step: move toward the amplitude range at the rate limit."""
        P, nu = self.problem, self.nu
        # Below the range: lo = u_min - u_prev > du_max = hi >= 0 -> move by hi (= du_max);
        # above it: hi = u_max - u_prev < du_min = lo <= 0 -> move by lo (= du_min).
        du0 = np.where(lo > hi, np.where(lo > 0, hi, lo), np.clip(0.0, lo, hi))
        z = np.zeros(P.nz)
        if self.form == "incremental":
            z[:nu] = du0
        else:
            z[: P.nv] = np.tile(u_prev + du0, self.Nu)
        self._plan = None
        sol = Solution(
            x=z,
            status=Status.INFEASIBLE,
            raw_status="hard limits unreachable from u_{k-1}: recovering at the rate limit",
        )
        return _Outcome(z, sol, "recovery", "", P, "", None, 0.0)

    # -- other verbs ------------------------------------------------------------------------
    def hold(self, y: Any = None) -> np.ndarray:
        """Re-apply the last input (``du = 0``) and keep the bookkeeping consistent.

        Use it when a step was rejected and no valid measurement is at hand.  ``y`` (if
        given and valid) enters the output history; otherwise the last measured output is
        assumed unchanged for this sample.  The input history shifts as after a step with
        ``du = 0``, the plan is shifted by one move (for a later fallback), ``last`` has
        ``path == "hold"``.  Before the first measurement, ``hold(y)`` starts at rest from
        ``y`` as :meth:`step` would, and ``hold()`` leaves the controller unprimed.

        Raises
        ------
        MeasurementError
            A bad ``y``; the state is left as it was.
        """
        t0 = time.perf_counter()
        pred, ny, nu = self.predictor, self.ny, self.nu
        yk = self._h[:ny].copy() if y is None else self._signal(y, ny, "y")
        h = self._h
        u = h[pred.input_slice].copy()
        # as step(): an unprimed controller (no measurement yet) starts at rest from y
        pred.measure(h.copy(), h, yk, self._primed)
        d_used = self._d.copy()  # d_k = [w; h_k] before u_k is shifted in, as in step()
        pred.push_input(h, u)
        self._primed = self._primed or y is not None
        if self._plan is not None:
            self._plan = self._shifted(self._plan)
        self.k += 1
        z = np.zeros(self.problem.nz)
        if self.form == "positional":
            z[: self.problem.nv] = np.tile(u, self.Nu)
        hold = Solution(x=z, status=Status.OPTIMAL, raw_status="hold")
        self.last = StepInfo(
            self.k - 1,
            u,
            np.zeros(nu),
            z,
            hold.status,
            hold.raw_status,
            "hold",
            "",
            0,
            0.0,
            time.perf_counter() - t0,
            0.0,
            self.problem,
            d_used,
            None,
            None,
            self.options["limit_tol"],
        )
        return u.copy()

    def state(self) -> dict[str, Any]:
        """The controller's run-time state as plain values (picklable); see :meth:`restore`.

        ``history`` (the past outputs and inputs, layout of :class:`~ofmpc.Predictor`),
        ``primed`` (a measurement has been seen), ``plan`` (the last plan, used for the
        warm start and the fallback), ``k`` (the step counter), and ``form`` and ``shape``
        to check the controller it is restored into.  A QP solver's own internal data
        (duals, working set) are not part of it: after a restore the next QP plan agrees
        with the original's to the solver's tolerance (bit for bit on the QR paths).
        """
        return {
            "history": self._h.copy(),
            "primed": self._primed,
            "plan": None if self._plan is None else self._plan.copy(),
            "k": self.k,
            "form": self.form,
            "shape": (self.predictor.history_size, self.problem.nv),
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state` of a controller with the same configuration.

        Everything is checked before anything is changed: a rejected state
        (:class:`ConfigurationError`) leaves the controller as it was.
        """
        expected = (self.predictor.history_size, self.problem.nv)
        try:
            hist = as_float_array(state["history"], "state['history']")
            plan = state["plan"]
            plan = None if plan is None else as_float_array(plan, "state['plan']")
            shape = tuple(state["shape"])
            primed, k, form = state["primed"], state["k"], state["form"]
        except (KeyError, TypeError) as exc:
            raise ConfigurationError(
                f"state: expected a dict from MPC.state(), found {reprlib.repr(state)}"
            ) from exc
        if form != self.form or shape != expected or hist.shape != (expected[0],):
            raise ConfigurationError(
                f"state: made by a controller of another configuration (form {form!r}, "
                f"history/plan sizes {shape}); expected form {self.form!r}, sizes {expected}"
            )
        if plan is not None and plan.shape != (expected[1],):
            raise ConfigurationError(
                f"state['plan']: expected shape ({expected[1]},), found {plan.shape}"
            )
        if not isinstance(primed, (bool, np.bool_)):
            raise ConfigurationError(f"state['primed']: expected a bool, found {primed!r}")
        # before the first measurement a predictor may hold NaN placeholders (measured
        # states); they are the only non-finite entries a state may carry
        own = self.predictor.steady_history(np.zeros(self.ny), np.zeros(self.nu))
        hist_ok = hist if primed else np.where(np.isnan(own) & np.isnan(hist), 0.0, hist)
        for name, arr in (("history", hist_ok), ("plan", plan)):
            if arr is not None and not all_bounded(arr):
                raise ConfigurationError(
                    f"state[{name!r}]: {FINITE_MESSAGE}, found {reprlib.repr(arr)}"
                )
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ConfigurationError(f"state['k']: expected an integer >= 0, found {k!r}")
        self._d[self.ny :] = hist
        self._d_next[:] = self._d
        self._primed = bool(primed)
        self._plan = plan
        self.k = int(k)
        self.last = None

    def review(self, w: Any = None) -> Review:
        """Check the configuration before it runs (as MATLAB's ``review``).

        Hessian conditioning, closed-loop stability of the unconstrained law on the
        model, steady-state gain rank, horizons versus dead time, and limits that can
        conflict (with ``w``, a constant reference, also at its steady state).  Returns
        a :class:`~ofmpc.diagnostics.Review`; ``print`` it to read it.  See
        :mod:`ofmpc.diagnostics` for the checks.
        """
        from .diagnostics import review

        return review(self, w)

    def __repr__(self) -> str:
        return (
            f"MPC(form={self.form!r}, N={self.N}, Nu={self.Nu}, No={self.No}, "
            f"ny={self.ny}, nu={self.nu}, solver={self.solver_name!r})"
        )


_QR_SOLVED = Solution(x=np.zeros(0), status=Status.OPTIMAL, raw_status="solved")


class _Outcome:
    """How a step's plan was found (internal to :meth:`MPC.step`)."""

    __slots__ = ("z", "solution", "path", "backend", "problem", "rung", "c1", "solve_time",
                 "violation", "verdict")

    def __init__(self, z: np.ndarray, solution: Solution, path: str, backend: str,
                 problem: Problem, rung: str, c1: np.ndarray | None, solve_time: float,
                 violation: float = 0.0, verdict: Any = None) -> None:
        self.z, self.solution, self.path, self.backend = z, solution, path, backend
        self.problem, self.rung, self.c1, self.solve_time = problem, rung, c1, solve_time
        self.violation, self.verdict = violation, verdict
