r"""The one interface every backend implements.

All backends solve the same dense QP

.. math::

    \min_z \tfrac12 z^T H z + g^T z \quad \text{s.t.} \quad
    l \le C z \le u, \qquad lb \le z \le ub

``H`` (symmetric positive semidefinite; dense or ``scipy.sparse``), ``C`` (dense or
sparse) and the *pattern* of infinite entries of ``l, u, lb, ub`` are fixed at
:meth:`Backend.setup`; per control step only the vectors ``g, l, u, lb, ub`` change
(:meth:`Backend.solve`).  An equality row is a row with ``l_i = u_i``; backends pass it
to the solver as an equality where the solver has them.  The least-squares backend (QR,
paper eq. (29)-(31)) also receives the factor ``A`` with ``H = A^T A`` at set-up; per
step it works from ``g = -A^T b`` like every other backend.  The results and the constant
data (:class:`Status`, :class:`Solution`, :class:`QPData`) live in :mod:`.solution`.

Backends know QPs, not MPC.  They never raise for a numerical failure: they return a
:class:`Solution` whose :class:`Status` says what happened, with the solver's raw status
beside it.  The layer judges every answer itself, never trusting a status alone: each
:class:`Solution` carries the solver's duals (sign convention in :mod:`.kkt`) and computes,
on first access, the primal and dual residuals and the duality gap of its point
(:attr:`Solution.residuals`, :meth:`Solution.is_optimal`); :attr:`Status.INFEASIBLE` is
returned only with a Farkas certificate the layer checked (otherwise the solver's
"infeasible" becomes :attr:`Status.INACCURATE`, its raw status kept).  Whether a plan is
good enough to apply is decided by the caller (the controller) from these.
"""

from __future__ import annotations

import itertools
import math
import time
import weakref
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from ..exceptions import BackendNotSetUp, ConfigurationError, DimensionError, InvalidOptionError
from .checks import (  # noqa: F401  (re-exported: the backends' shared checks)
    INFINITE_BOUND,
    checked_data,
    checked_hessian,
    describe,
    step_data_error,
    symmetrised,
)
from .kkt import ACCURACY, StepData, certificate_error
from .solution import (  # noqa: F401  (re-exported: ofmpc.solvers.base.QPData etc. as before)
    QPData,
    Residuals,
    Solution,
    Status,
    unconstrained_qp,
)

#: A default bound on one solve's wall-clock time (seconds) for every backend that has a
#: time limit: a guard against hangs (HiGHS hung for 90 s on one MPC QP), not a budget;
#: the QPs of a control loop take micro- to milliseconds.  ``time_limit=None`` lifts it.
DEFAULT_TIME_LIMIT = 1.0

_TOKENS = itertools.count(1)


@dataclass
class _Timer:
    start: float = field(default_factory=time.perf_counter)

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


class Backend(ABC):
    """Base class of all backends.

    Subclasses set the class attributes below, list their accepted options with
    their defaults in :attr:`default_options`, and implement :meth:`_setup` and
    :meth:`_solve`.  The constructor only stores (validated) options; :meth:`setup`
    does the work (factorisation, workspace allocation).
    """

    name: ClassVar[str] = "base"
    #: The solver accepts an initial guess.
    supports_warm_start: ClassVar[bool] = False
    #: Per-step data are updated in the solver's workspace (no rebuild).
    updates_in_place: ClassVar[bool] = True
    #: The solver honours a wall-clock limit (``time_limit`` option / argument).
    supports_time_limit: ClassVar[bool] = False
    #: The backend solves constrained QPs (the QR backend does not).
    handles_constraints: ClassVar[bool] = True
    #: The backend takes a singular (positive semidefinite) ``H``.
    accepts_semidefinite: ClassVar[bool] = True
    #: The solver ends on an active set and returns its multipliers to rounding (an
    #: active-set method: DAQP), so the controller's check tries them first as a
    #: certificate (:mod:`ofmpc._certificate`); interior-point and first-order points
    #: never pass it, and the attempt would only cost them about ten numpy calls a step.
    exact_duals: ClassVar[bool] = False
    #: The layer checks every OPTIMAL answer's residuals against :data:`.kkt.ACCURACY`
    #: and turns a failing one into INACCURATE (x and duals kept); ``verify=`` at
    #: construction overrides it.  The check costs ~20 us a solve (25 numpy calls), so it
    #: is on by default only where that is small beside the solve (Clarabel, ProxSuite:
    #: hundreds of us; qpsolvers' rebuild per call); DAQP's and OSQP's stopping rules met
    #: the accuracy on every test.  Off for other subclasses (wrappers, user backends):
    #: their callers judge them with :attr:`Solution.residuals`.
    verify_default: ClassVar[bool] = False
    #: Option names with defaults; unknown names are rejected.
    default_options: ClassVar[Mapping[str, Any]] = {}
    #: The pip extra that installs the solver.
    extra: ClassVar[str] = ""

    def __init__(self, *, verify: bool | None = None, **options: Any) -> None:
        self.verify = self.verify_default if verify is None else bool(verify)
        unknown = sorted(set(options) - set(self.default_options))
        if unknown:
            raise InvalidOptionError(
                f"{self.name}: unknown option(s) {unknown}; "
                f"accepted: {sorted(self.default_options)}"
            )
        self.options: dict[str, Any] = {**self.default_options, **options}
        self.qp: QPData | None = None
        self.setup_time: float = float("nan")
        self._token = next(_TOKENS)
        self._step: tuple[Any, ...] = ()
        self._owner: Any = None  # weak reference to the controller it serves
        self._kkt: tuple[Any, Any] = (None, None)

    @property
    def time_bounded(self) -> bool:
        """A solve stops by itself within a stated time by default."""
        return self.supports_time_limit and self.options.get("time_limit") is not None

    @property
    def limitations(self) -> str:
        """Why this backend is not among the default choices (``""`` when it may be)."""
        if self.handles_constraints and not self.time_bounded:
            return (f"{self.name}: no time limit by default (only its iteration limit "
                    "bounds a solve)")
        return ""

    # -- identity: one controller, fresh copies -------------------------------------
    def _init_spec(self) -> tuple[tuple[Any, ...], dict[str, Any]]:
        """The constructor arguments that make an equal, not yet set-up backend."""
        return (), {"verify": self.verify, **self.options}

    def fresh(self) -> Backend:
        """A new backend of the same kind and options, not set up.

        What a copy or a pickle of a backend is: its solver's workspace is never copied
        (DAQP, OSQP and Clarabel objects cannot be, and ProxSuite's copy failed every
        solve); the copy is set up again from the problem data by whoever uses it.
        """
        args, kwargs = self._init_spec()
        return type(self)(*args, **kwargs)

    def __reduce__(self) -> tuple[Any, ...]:
        args, kwargs = self._init_spec()
        return (_remake, (type(self), args, kwargs))

    def claim(self, owner: object) -> None:
        """Bind this backend to ``owner`` (a controller); one backend serves one controller.

        Raises
        ------
        ConfigurationError
            Another live controller holds it already (a second set-up would replace the
            first one's workspace and every step of the first would then fail).
        """
        held = None if self._owner is None else self._owner()
        if held is not None and held is not owner:
            raise ConfigurationError(
                f"solver: this {self.name!r} Backend instance already serves another "
                "controller; give each controller its own (backend.fresh(), or a name)"
            )
        self._owner = weakref.ref(owner)

    # -- lifecycle -----------------------------------------------------------------
    def setup(self, qp: QPData) -> None:
        """Factorise / allocate once for the constant data ``qp``."""
        n, m = qp.n, qp.m
        _check(qp.H, (n, n), "H")
        _check(qp.C, (m, n), "C")
        for vec, size, label in ((qp.g, n, "g"), (qp.lb, n, "lb"), (qp.ub, n, "ub"),
                                 (qp.l, m, "l"), (qp.u, m, "u")):
            _check(vec, (size,), label)
        timer = _Timer()
        self.qp = qp
        try:
            self._setup(qp)
        except Exception:
            self.qp = None  # a failed set-up leaves the backend "not set up"
            raise
        self.setup_time = timer.elapsed()
        # the matrices the layer judges answers with (symmetrised as the solver saw H)
        C = qp.C if hasattr(qp.C, "toarray") else np.asarray(qp.C, dtype=float)
        self._kkt = (symmetrised(qp.H), C)

    def solve(
        self,
        g: np.ndarray,
        l: np.ndarray | None = None,
        u: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
        *,
        warm_start: np.ndarray | None = None,
        time_limit: float | None = None,
    ) -> Solution:
        """Solve with this step's vectors (``None`` keeps the set-up's values).

        Never raises for a numerical failure of the solver; the returned
        :class:`Solution` carries the status and the data its residuals are computed
        from.  A solver's "infeasible" is kept only with a certificate that passes
        :func:`.kkt.certificate_error`; otherwise it becomes :attr:`Status.INACCURATE`
        (x all NaN, the raw status kept with the reason).  Shapes are the caller's
        contract (the problem layer builds them) and are not re-checked here per step.
        """
        if self.qp is None:
            raise BackendNotSetUp(f"{self.name}: call setup() before solve()")
        qp = self.qp
        step = (g, qp.l if l is None else l, qp.u if u is None else u,
                qp.lb if lb is None else lb, qp.ub if ub is None else ub)
        self._step = step
        sol = self._solve(*step, warm_start, time_limit)
        data = sol.data
        if data is None or data.owner != self._token:  # a wrapper's or hand-made Solution
            sol = self._judged(sol, step)
        if sol.status is Status.INFEASIBLE:
            sol = self._checked_infeasible(sol)
        elif self.verify and sol.status is Status.OPTIMAL and not sol.is_optimal(ACCURACY):
            res = sol.residuals
            worst = f"{res.worst():.2g}" if res is not None else "not computable"
            sol = replace(sol, status=Status.INACCURATE,
                          raw_status=f"{sol.raw_status} (verification: residuals above the layer's "
                          f"accuracy {ACCURACY:g}: worst {worst})")
        return sol

    def solve_trusted(self, g: np.ndarray, l: np.ndarray, u: np.ndarray,  # noqa: E741
                      lb: np.ndarray, ub: np.ndarray, warm_start: np.ndarray | None = None,
                      time_limit: float | None = None) -> Solution:
        """:meth:`solve` for vectors the library built itself (the MPC controller's step).

        Their shapes, finiteness and ordering (``l <= u``) hold by construction, so a
        backend may skip re-validating them, computing the objective and attaching the
        step's data: the caller judges the point itself (:mod:`ofmpc.refine`).  Every
        other rule of :meth:`solve` holds: an "infeasible" without a checked certificate
        comes back INACCURATE, and with ``verify`` on the residuals are checked.  This
        default is :meth:`solve`; backends with a leaner route override it.
        """
        return self.solve(g, l, u, lb, ub, warm_start=warm_start, time_limit=time_limit)

    def solve_lean(self, g: np.ndarray, l: np.ndarray, u: np.ndarray,  # noqa: E741
                   lb: np.ndarray, ub: np.ndarray, warm_start: np.ndarray | None = None,
                   time_limit: float | None = None) -> Solution | tuple[Any, ...]:
        """:meth:`solve_trusted` for a caller that verifies a usable point itself.

        The controller's ladder: when the solver returns a finite point with status
        OPTIMAL or INACCURATE (and ``verify`` is off), a backend with a lean route returns
        the tuple ``(x, status, raw_status, iterations, solve_time, y_box, y_rows)``
        instead of a :class:`Solution`; every other outcome is the :class:`Solution` of
        :meth:`solve_trusted`, by its rules.  This default is :meth:`solve_trusted`.
        """
        return self.solve_trusted(g, l, u, lb, ub, warm_start, time_limit)

    def _lean(self, x: Any, status: Status, raw: str, iterations: int, t: float,
              step: tuple[Any, ...], y_rows: Any = None, y_box: Any = None) -> Solution:
        """The :class:`Solution` of a trusted solve (:meth:`solve_trusted`).

        An OPTIMAL or INACCURATE finite point comes without objective or step data; any
        other outcome by the rules of :meth:`solve` (:meth:`_finish`, the certificate
        check).
        """
        if (status is Status.OPTIMAL or status is Status.INACCURATE) and not self.verify:
            x = np.asarray(x, dtype=float)
            if self.qp is not None and x.shape == (self.qp.n,) and math.isfinite(x @ x):
                return Solution(x, status, raw, iterations, solve_time=t, y_rows=y_rows,
                                y_box=y_box)
        self._step = step
        sol = self._finish(x, status, raw, iterations, step[0], t, y_rows, y_box)
        if sol.status is Status.INFEASIBLE:
            return self._checked_infeasible(sol)
        if self.verify and sol.status is Status.OPTIMAL and not sol.is_optimal(ACCURACY):
            return replace(sol, status=Status.INACCURATE,
                           raw_status=f"{sol.raw_status} (verification: residuals above "
                           f"the layer's accuracy {ACCURACY:g})")
        return sol

    def _judged(self, sol: Solution, step: tuple[Any, ...]) -> Solution:
        """``sol`` with this call's data attached (when it has a point or a certificate)."""
        if sol.status is not Status.INFEASIBLE and not (
                sol.x.shape == (self.qp.n if self.qp else -1,) and np.isfinite(sol.x).all()):
            return sol if sol.data is None else replace(sol, data=None)
        try:
            data = self._data(step)
        except ValueError:  # the step's vectors did not fit: nothing to judge by
            return sol
        return replace(sol, data=data)

    def _checked_infeasible(self, sol: Solution) -> Solution:
        why = ("no step data" if sol.data is None
               else certificate_error(sol.data, sol.y_rows, sol.y_box))
        if not why:
            return sol if "certificate checked" in sol.raw_status else replace(
                sol, raw_status=f"{sol.raw_status} (certificate checked)")
        n = self.qp.n if self.qp is not None else 0
        return replace(sol, x=np.full(n, np.nan), status=Status.INACCURATE,
                       raw_status=f"{sol.raw_status} (infeasibility unverified: {why})")

    @abstractmethod
    def _setup(self, qp: QPData) -> None: ...

    @abstractmethod
    def _solve(
        self,
        g: np.ndarray,
        l: np.ndarray,
        u: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        warm_start: np.ndarray | None,
        time_limit: float | None,
    ) -> Solution: ...

    # -- helpers for subclasses ------------------------------------------------------
    def _failed(self, status: Status, raw: str, t: float, iterations: int = 0) -> Solution:
        n = self.qp.n if self.qp is not None else 0
        return Solution(x=np.full(n, np.nan), status=status, raw_status=raw,
                        iterations=iterations, solve_time=t)

    def _finish(self, x: Any, status: Status, raw: str, iterations: int, g: np.ndarray,
                t: float, y_rows: Any = None, y_box: Any = None) -> Solution:
        """The :class:`Solution` of a finished solve, by one rule for all backends.

        ``x`` is kept only for :attr:`Status.OPTIMAL` and :attr:`Status.INACCURATE`, and
        only when finite (a non-finite ``x`` turns the status into ERROR); for every other
        status ``x`` is all NaN, never the solver's last iterate.  ``y_rows, y_box`` are
        the duals (for :attr:`Status.INFEASIBLE`: the solver's certificate) in the
        convention of :mod:`.kkt`, or None.
        """
        if status is Status.INFEASIBLE:
            sol = self._failed(status, raw, t, iterations)
            return replace(sol, y_rows=y_rows, y_box=y_box, data=self._data(self._step))
        if status is Status.ITERATION_LIMIT or status is Status.TIME_LIMIT:
            sol = self._failed(status, raw, t, iterations)
            try:
                it = np.asarray(x, dtype=float)
            except (TypeError, ValueError):
                return sol
            n = self.qp.n if self.qp is not None else -1
            if it.shape == (n,) and np.isfinite(it).all():
                return replace(sol, candidate=it.copy())
            return sol
        if status is not Status.OPTIMAL and status is not Status.INACCURATE:
            return self._failed(status, raw, t, iterations)
        x = np.asarray(x, dtype=float)
        if self.qp is None or x.shape != (self.qp.n,) or not np.isfinite(x).all():
            return self._failed(Status.ERROR, f"{raw} (but x is not a finite vector)", t,
                                iterations)
        H = self._kkt[0]
        return Solution(x=x, status=status, raw_status=raw, iterations=iterations,
                        objective=float(0.5 * x @ (H @ x) + g @ x), solve_time=t,
                        y_rows=y_rows, y_box=y_box,
                        data=self._data(self._step))

    def _data(self, step: tuple[Any, ...]) -> StepData:
        """The :class:`~.kkt.StepData` of this call (``step = (g, l, u, lb, ub)``)."""
        g, l, u, lb, ub = step  # noqa: E741
        H, C = self._kkt
        return StepData(H, C, g, l, u, lb, ub, owner=self._token)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"


def _remake(cls: type, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Backend:
    """Unpickle / copy a backend: a fresh instance, not set up (:meth:`Backend.fresh`)."""
    return cls(*args, **kwargs)  # type: ignore[no-any-return]


def _check(arr: np.ndarray, shape: tuple[int, ...], label: str) -> None:
    if np.shape(arr) != shape:
        raise DimensionError(f"QP data {label!r}: expected shape {shape}, found {np.shape(arr)}")


