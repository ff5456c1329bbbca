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

import hashlib
import math
import reprlib
import time
from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dtrtrs

from ._runtime import FINITE_MESSAGE, reference, signal
from ._setup import Built, Rung, checked_options, time_limit_option
from ._validation import (
    all_bounded,
    as_float_array,
    bounded_scalar,
    check_horizon_aliases,
    from_control_hint,
    is_control_system,
)
from .exceptions import (
    ConfigurationError,
    InvalidOptionError,
    MeasurementError,
)
from .limits import Limits
from .models import ARXModel
from .predictor import Form, Predictor
from .problem import Problem
from .solvers import (
    Backend,
    Solution,
    Status,
)
from .stepinfo import PATHS, StepInfo

if TYPE_CHECKING:
    from .diagnostics import Review

__all__ = ["MPC", "PATHS", "StepInfo"]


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
    T
        Noise filter of the incremental predictor (the observer polynomial of GPC, e.g.
        ``[1, -0.8]``): the same as ``model.with_noise_filter(T)``; ``None``: none.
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
        T: Any = None,
        **options: Any,
    ) -> None:
        if is_control_system(model):
            raise ConfigurationError(f"model: {from_control_hint(model)}")
        check_horizon_aliases(options)
        self._options = checked_options(options)
        if T is not None:  # the noise filter is the model's (its noise polynomial)
            with_filter = getattr(model, "with_noise_filter", None)
            if with_filter is None:
                raise ConfigurationError(
                    f"T: the noise filter needs an ofmpc.ARXModel, found {type(model).__name__}"
                )
            model = with_filter(T)
        self.model = model
        make = getattr(model, "predictor", None)  # a model may bring its own (state space)
        self.predictor = make(N, Nu, form) if callable(make) else Predictor(model, N, Nu, form)
        self._config: dict[str, Any] = {
            "N": N, "Nu": Nu, "No": No, "Qy": Qy, "Qu": Qu, "form": form, "limits": limits,
            "solver": solver, "qp_solver": qp_solver, "solver_options": solver_options,
        }
        self._apply(self._build(limits, self._options, solver, qp_solver))
        self.reset()

    def _build(self, limits: Limits | None, options: dict[str, Any], solver: Any,
               qp_solver: Any) -> Built:
        c = self._config
        return Built(self.predictor, c["No"], c["Qy"], c["Qu"], limits, solver, qp_solver,
                     c["solver_options"] or {}, options, self)

    def _apply(self, built: Built) -> None:
        self.problem, self.qr, self.qp = built.problem, built.qr, built.qp
        self.solver_name, self._R, self._rungs = built.solver_name, built.R, built.rungs
        self._gain, self._constrained = built.gain, built.constrained
        self._unbounded = [b.name for r in built.rungs for b in r.backends
                           if not b.supports_time_limit]
        # the plausibility window of u_applied: the amplitude range widened by its width
        # (or by the option u_window); the data range where an input has no limit
        rng, lim = self._options["data_range"], built.problem.limits
        lo = np.full(self.nu, -np.inf) if lim is None else lim.u_min
        hi = np.full(self.nu, np.inf) if lim is None else lim.u_max
        width = self._options["u_window"]
        if width is None:
            width = np.where(np.isfinite(lo) & np.isfinite(hi), np.maximum(hi - lo, 1.0), rng)
        self._u_window = (np.where(np.isfinite(lo), lo - width, -rng),
                          np.where(np.isfinite(hi), hi + width, rng))
        self._fingerprint = hashlib.sha1(
            self.predictor.M.tobytes() + self.predictor.G.tobytes()
            + self.problem.A_v.tobytes()).hexdigest()[:16]

    def _plausible(self, y: np.ndarray, w: Any, ua: np.ndarray | None) -> None:
        """Check the data range and the plausibility window of ``u_applied``.

        The data range is the option ``data_range`` (solvers misjudge feasible QPs built
        from data near 1e12).  The controller's state is unchanged.
        """
        rng = self._options["data_range"]
        for name, value in (("y", y), ("w", w)):
            size = abs(value) if type(value) in (float, int) else (
                abs(float(value[0])) if value.shape == (1,) else float(np.abs(value).max()))
            if size > rng:
                raise MeasurementError(
                    f"{name}: beyond the supported data range |{name}| <= {rng:g} (option "
                    f"data_range), found {reprlib.repr(value)}; express the signals in "
                    "units that keep them smaller, or raise data_range"
                )
        if ua is not None:
            lo, hi = self._u_window
            bad = np.flatnonzero((ua < lo) | (ua > hi))
            if bad.size:
                i = int(bad[0])
                raise MeasurementError(
                    f"u_applied: input {i} = {ua[i]:g} is outside its plausibility window "
                    f"[{lo[i]:g}, {hi[i]:g}] (the amplitude range widened by its width; "
                    "option u_window); the controller's state is unchanged"
                )

    # -- configuration, read-only; changed only through validated verbs ------------------
    @property
    def limits(self) -> Limits | None:
        """The limits (read-only: :meth:`update_limits` changes them)."""
        return cast("Limits | None", self._config["limits"])

    @property
    def options(self) -> Mapping[str, Any]:
        """The controller's options (a read-only view: :meth:`update_options`)."""
        return MappingProxyType(self._options)

    def _chain(self) -> Any:
        """The configured solver chain as fresh backends (names stay names)."""
        def fresh(item: Any) -> Any:
            if isinstance(item, Backend):
                return item.fresh()
            if isinstance(item, (tuple, list)):
                return type(item)(fresh(i) for i in item)
            return item
        return fresh(self._config["solver"]), fresh(self._config["qp_solver"])

    def update_limits(self, limits: Limits | None) -> None:
        """Replace the limits.

        Every row, bound and backend that depends on them is rebuilt before the next step
        (the history and the last plan are kept).

        Raises
        ------
        ConfigurationError
            The new limits do not fit this controller; it is left as it was.
        """
        solver, qp_solver = self._chain()
        built = self._build(limits, self._options, solver, qp_solver)
        self._config = {**self._config, "limits": limits, "solver": solver,
                        "qp_solver": qp_solver}
        self._apply(built)

    def update_options(self, **options: Any) -> None:
        """Change options (validated as in the constructor) and rebuild what they affect.

        Raises
        ------
        InvalidOptionError
            An unknown name or a bad value; the controller is left as it was.
        """
        merged = checked_options({**self._options, **options})
        solver, qp_solver = self._chain()
        built = self._build(self.limits, merged, solver, qp_solver)
        self._options = merged
        self._config = {**self._config, "solver": solver, "qp_solver": qp_solver}
        self._apply(built)

    def clone(self, **overrides: Any) -> MPC:
        """A new controller of this configuration, with ``overrides`` applied.

        ``overrides`` are constructor arguments.  The new controller has fresh backends
        and is at rest (not a copy of the run-time state).
        """
        solver, qp_solver = self._chain()
        config = {**self._config, "solver": solver, "qp_solver": qp_solver,
                  **dict(self._options), **overrides}
        return type(self)(self.model, **config)

    def __reduce__(self) -> tuple[Any, ...]:
        """Copies and pickles re-create the controller from its configuration.

        The copy has fresh backends set up from the problem data and continues from
        :meth:`state` (the record of the last step, ``last``, is not carried over).
        """
        solver, qp_solver = self._chain()
        config = {**self._config, "solver": solver, "qp_solver": qp_solver,
                  **dict(self._options)}
        return (_remake, (type(self), self.model, config, self.state()))

    # -- properties ---------------------------------------------------------------------
    @property
    def N(self) -> int:
        """The prediction horizon: outputs ``y_{k+1} .. y_{k+N}`` are predicted."""
        return self.predictor.N

    @property
    def Nu(self) -> int:
        """The control horizon: ``Nu`` moves are free (``du = 0`` after them)."""
        return self.predictor.Nu

    @property
    def No(self) -> int:
        """The initial-insensitivity horizon: outputs ``y_{k+No+1} .. y_{k+N}`` are weighted."""
        return self.problem.No

    @property
    def ny(self) -> int:
        """The number of outputs."""
        return self.predictor.ny

    @property
    def nu(self) -> int:
        """The number of inputs."""
        return self.predictor.nu

    @property
    def form(self) -> str:
        """``"incremental"`` (offset-free; ``Qu`` weighs ``du``) or ``"positional"``."""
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
        self._reserve = 0.0  # seconds kept from a step budget for the work after a solve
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
        self._plausible(yk, w if wk is None else wk, ua)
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
        limit = self._options["time_limit"]
        if time_limit is not None:
            limit = time_limit_option(time_limit)
            if limit is not None and self._unbounded:
                raise InvalidOptionError(
                    f"time_limit: the backend(s) {self._unbounded} cannot be stopped by a "
                    "time limit, so this step's budget would not hold; the state is unchanged"
                )
        out = self._solve(dn, hn, wvec, u_prev, limit, t0)
        z, P = out.z, out.problem
        # the hard limits hold exactly, not to a tolerance (Problem.project)
        if pred.form == "incremental":
            z[:nu] = P.project(z[:nu], u_prev, out.bounds)
            du = z[:nu].copy()
            u = u_prev + du
        else:
            z[:nu] = u_prev + P.project(z[:nu] - u_prev, u_prev, out.bounds)
            u = z[:nu].copy()
            du = u - u_prev
        # Commit: the tentative buffer becomes the history.
        d_used = dn.copy()
        self._d, self._d_next = dn, d
        sol = out.solution
        return self._commit(
            hn, u, True, t0, du=du, z=z, status=sol.status, raw_status=sol.raw_status,
            path=out.path, backend=out.backend, iterations=sol.iterations,
            solve_time=out.solve_time, violation=out.violation, problem=P, d=d_used,
            preview=preview, c1=out.c1, rung=out.rung, verdict=out.verdict)

    def _commit(self, h: np.ndarray, u: np.ndarray, primed: bool, t0: float,
                **record: Any) -> np.ndarray:
        """Commit ``u_k``: the one commit of :meth:`step` and :meth:`hold`.

        ``u_k`` is shifted into the history ``h``, the step counted and ``last`` recorded;
        returns a copy of ``u_k``.
        """
        self.predictor.push_input(h, u)
        self._primed = primed
        self.k += 1
        self.last = StepInfo(k=self.k - 1, u=u, step_time=time.perf_counter() - t0,
                             limit_tol=self._options["limit_tol"], **record)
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
        if not self._constrained or self._options["fast_path"]:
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
        out = lo > hi
        if out.any():
            if out.all() or self.form != "incremental":
                found = self._recovery(u_prev, lo, hi)
            else:  # only those inputs recover; the QP optimises the others around theirs
                found = self._qp(dn, hn, w, u_prev, lo, hi, time_limit, t0, out)
        else:
            found = self._qp(dn, hn, w, u_prev, lo, hi, time_limit, t0)
        found.bounds = (lo, hi)  # project() then reuses them
        return found

    def _qp(self, dn, hn, w, u_prev, lo, hi, time_limit, t0, out=None) -> _Outcome:
        """Climb the ladder: each rung's backends in turn; the first verified plan wins.

        A backend's plan is accepted only when :class:`~ofmpc.refine.ActiveSetCheck`
        refines it on its active set to a point that satisfies the KKT conditions to
        ``kkt_tol``; the refined plan is applied.  ``time_limit`` bounds the whole step:
        each solve gets what is left of it.  ``out``: the inputs that recover this step
        (:meth:`Problem.recovering`); the step's path is then ``"recovery"``.
        """
        failures: list[str] = []
        status, solve_time, point = Status.ERROR, 0.0, np.zeros(0)
        for rung in self._rungs:
            P = rung.problem
            P.step_vectors(dn, hn, w, u_prev)
            if out is not None:
                P.recovering(out, lo, hi)
            for backend in rung.backends:
                budget = None
                if time_limit is not None and backend.supports_time_limit:
                    # what is left, less a reserve for the check after the solve (a running
                    # mean of its cost, doubled), so that the whole step holds the budget
                    budget = time_limit - (time.perf_counter() - t0) - self._reserve
                    if budget <= 0.0:
                        failures.append(f"{backend.name}: the step's time budget was spent")
                        return self._fallback(u_prev, lo, hi, _failed(
                            Status.TIME_LIMIT, failures, point), solve_time)
                warm = None
                if self._options["warm_start"] and backend.supports_warm_start:
                    warm = self._warm(P)
                sol = _scaled_solve(backend, P, warm, budget)
                solve_time += sol.solve_time
                t_check = time.perf_counter()
                verdict, status, why = self._verify(rung, sol)
                self._reserve = 0.8 * self._reserve + 0.4 * (time.perf_counter() - t_check)
                if verdict is None:
                    failures.append(f"{backend.name}: {why}")
                    if P is self.problem:  # the rejected point, for last.violation
                        point = sol.x if sol.candidate is None else sol.candidate
                    continue
                z = cast(np.ndarray, verdict.z)
                self._plan = z[: P.nv].copy()
                if verdict.changes > 0:
                    why += f" (refined: {verdict.changes} active-set corrections)"
                elif verdict.changes < 0:
                    why += " (the solver's point verified as it is)"
                path = "qp"
                if out is not None:
                    path = "recovery"
                    why = (f"inputs {np.flatnonzero(out).tolist()} recover at the rate limit; "
                           f"the others optimised: {why}")
                accepted = Solution(x=z, status=Status.OPTIMAL, raw_status=why,
                                    iterations=sol.iterations, solve_time=sol.solve_time)
                return _Outcome(z, accepted, path, backend.name, P, rung.name, None,
                                solve_time, 0.0, verdict)
        return self._fallback(u_prev, lo, hi, _failed(status, failures, point), solve_time)

    @staticmethod
    def _verify(rung: Rung, sol: Solution) -> tuple[Any, Status, str]:
        """Judge the solver's point: ``(verdict, status, text)``.

        The verdict when the solver's point (or, stopped at its iteration limit, its last
        iterate) proves optimal, else None with the status to report and why.
        """
        P, raw = rung.problem, sol.raw_status
        if sol.status is Status.OPTIMAL or sol.status is Status.INACCURATE:
            x, status = sol.x, Status.INACCURATE
        elif sol.status is Status.ITERATION_LIMIT and sol.candidate is not None:
            x, status, raw = sol.candidate, sol.status, f"{raw} (last iterate)"
        else:
            return None, sol.status, raw
        if x.shape != (P.nz,) or not np.isfinite(x).all():
            return None, status, f"{raw} (verification: the plan is not a finite vector)"
        verdict = rung.check.refine(x, P.g, P.l, P.u, (sol.y_box, sol.y_rows))
        if not verdict.ok:
            return None, status, f"{raw}; optimality check: {verdict.reason}"
        return verdict, Status.OPTIMAL, raw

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
        """The documented fallback: the previous plan shifted by one move.

        Its first move is clipped to the hard limits; a zero increment when there is no
        previous plan.
        """
        P, nu = self.problem, self.nu
        if self._plan is not None:
            v = self._shifted(self._plan)
        else:
            v = np.zeros(P.nv)
            if self.form == "positional":
                v[:] = np.tile(u_prev, self.Nu)
        du0 = v[:nu] if self.form == "incremental" else v[:nu] - u_prev
        du0 = P.project(du0, u_prev)  # clipped to the hard limits (recovery beyond them)
        v[:nu] = du0 if self.form == "incremental" else u_prev + du0
        self._plan = v  # consecutive fallbacks keep shifting; no warm start from a failure
        z = np.concatenate([v, np.zeros(P.ns)])
        x = sol.x
        violation = P.violation(x, self._options["limit_tol"], soft=False) if (
            x.shape == (P.nz,) and x.size) else 0.0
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
        if self._plan is not None:
            self._plan = self._shifted(self._plan)
        z = np.zeros(self.problem.nz)
        if self.form == "positional":
            z[: self.problem.nv] = np.tile(u, self.Nu)
        return self._commit(
            h, u, self._primed or y is not None, t0, du=np.zeros(nu), z=z,
            status=Status.OPTIMAL, raw_status="hold", path="hold", backend="",
            iterations=0, solve_time=0.0, violation=0.0, problem=self.problem, d=d_used,
            preview=None, c1=None)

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
            "fingerprint": self._fingerprint,
        }

    def restore(self, state: dict[str, Any], *, same_model: bool = True) -> None:
        """Continue from a :meth:`state` of a controller with the same configuration.

        Everything is checked before anything is changed: a rejected state
        (:class:`ConfigurationError`) leaves the controller as it was.  The state's
        fingerprint (of the model, horizons and weights) must be this controller's;
        ``same_model=False`` hands a history over to a controller of an updated model on
        purpose (what :class:`~ofmpc.AdaptiveMPC` does after a re-identification).
        """
        expected = (self.predictor.history_size, self.problem.nv)
        try:
            hist = as_float_array(state["history"], "state['history']")
            plan = state["plan"]
            plan = None if plan is None else as_float_array(plan, "state['plan']")
            shape = tuple(state["shape"])
            primed, k, form = state["primed"], state["k"], state["form"]
            fingerprint = state["fingerprint"]
        except (KeyError, TypeError) as exc:
            raise ConfigurationError(
                f"state: expected a dict from MPC.state(), found {reprlib.repr(state)}"
            ) from exc
        if form != self.form or shape != expected or hist.shape != (expected[0],):
            raise ConfigurationError(
                f"state: made by a controller of another configuration (form {form!r}, "
                f"history/plan sizes {shape}); expected form {self.form!r}, sizes {expected}"
            )
        if same_model and fingerprint != self._fingerprint:
            raise ConfigurationError(
                f"state: made by a controller of another model, horizons or weights "
                f"(fingerprint {fingerprint!r}, this one {self._fingerprint!r}); a history "
                "means nothing to another model"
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

    def unconstrained_gain(self, first_move: bool = False) -> np.ndarray:
        """The gain ``K = R1^{-1} K_c1`` of the unconstrained plan ``v = K d`` (eq. (31)).

        ``d = [w; h_k]`` is the step's data (a constant reference, then the history in the
        layout of :class:`~ofmpc.Predictor`); the gain returned is a copy.

        ``first_move=True``: its first ``nu`` rows, the law ``v_0 = F d`` applied as
        ``u_k = u_{k-1} + v_0`` (incremental form) or ``u_k = v_0`` (positional).  The
        controller's own step applies the back substitution ``R1 v = K_c1 d`` (or, with
        ``explicit_gain``, this product): the same plan to rounding.
        """
        K = scipy.linalg.solve_triangular(self._R, self.problem.K_c1)
        return np.ascontiguousarray(K[: self.nu] if first_move else K)

    def linear_law(self) -> Any:
        """The unconstrained law as a discrete ``control.StateSpace`` from ``[w; y]`` to ``u``.

        Exact to this controller's moves without limits; see :func:`ofmpc.lti.linear_law`.
        """
        from .lti import linear_law

        return linear_law(self)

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


def _remake(cls: type, model: Any, config: dict[str, Any], state: dict[str, Any]) -> MPC:
    """Unpickle / copy a controller (:meth:`MPC.__reduce__`)."""
    mpc: MPC = cls(model, **config)
    mpc.restore(state)
    return mpc


#: Data scale beyond which a QP is handed to its solver in scaled units.
_SCALE_FROM = 1e4


def _scaled_solve(backend: Backend, P: Problem, warm: np.ndarray | None,
                  budget: float | None) -> Solution:
    """Solve this step's QP, in scaled units when its data are large.

    With ``z = s zs`` the QP ``min 1/2 z'Hz + g'z, l <= Cz <= u, lb <= z <= ub`` is
    ``s^2`` times ``min 1/2 zs'H zs + (g/s)'zs`` with the bounds divided by ``s``: the same
    problem, whose vectors are of order one for ``s`` the size of the data.  ``s`` is a
    power of two, so the scaling is exact in floating point.  Solvers misjudged feasible
    QPs built from data of 1e8 and more (Clarabel: every step failed); scaled, they solve
    them.  The point (and a stopped solve's last iterate) comes back in the QP's units.
    """
    size = P.data_scale()
    if not size > _SCALE_FROM:  # the vectors are the library's own: the trusted entry
        return backend.solve_trusted(P.g, P.l, P.u, P.lb, P.ub, warm, budget)
    s = 2.0 ** math.frexp(size)[1]
    sol = backend.solve_trusted(P.g / s, P.l / s, P.u / s, P.lb / s, P.ub / s,
                                None if warm is None else warm / s, budget)
    cand = None if sol.candidate is None else sol.candidate * s
    return Solution(x=sol.x * s, status=sol.status, raw_status=f"{sol.raw_status} (scaled 1/{s:g})",
                    iterations=sol.iterations, solve_time=sol.solve_time, candidate=cand)


def _failed(status: Status, failures: list[str], point: np.ndarray) -> Solution:
    """The Solution reported on a fallback.

    It carries the last failure's status, every reason, and the last rejected point of the
    configured rung (its hard-limit violation is reported).
    """
    return Solution(x=point, status=status, raw_status="; ".join(failures))


class _Outcome:
    """How a step's plan was found (internal to :meth:`MPC.step`)."""

    __slots__ = ("z", "solution", "path", "backend", "problem", "rung", "c1", "solve_time",
                 "violation", "verdict", "bounds")

    def __init__(self, z: np.ndarray, solution: Solution, path: str, backend: str,
                 problem: Problem, rung: str, c1: np.ndarray | None, solve_time: float,
                 violation: float = 0.0, verdict: Any = None) -> None:
        self.z, self.solution, self.path, self.backend = z, solution, path, backend
        self.problem, self.rung, self.c1, self.solve_time = problem, rung, c1, solve_time
        self.violation, self.verdict = violation, verdict
        self.bounds: tuple[np.ndarray, np.ndarray] | None = None
