"""The offset-free MPC controller: history buffers, ``step(y_k, w) -> u_k``, the last plan.

One control step (DESIGN.md, "Data flow of one control step"):

1. the measured ``y_k`` enters the history of past outputs (and so of output increments);
2. the predictor's constant map gives the free response ``f = M h_k`` (eq. (19)-(22));
3. the problem forms ``b = [Qy (w - f); 0]`` (eq. (30)) and, for a QP, ``g`` and the bounds;
4. :mod:`ofmpc.fastpath` gives the unconstrained plan of eq. (31) (QR factor folded into
   the maps, back substitution); with limits present it is kept when it meets every limit
   (the *fast path*), otherwise :mod:`ofmpc._ladder` solves the QP and verifies its plan;
5. ``u_k = u_{k-1} + du_k`` (eq. (32)); the history shifts; ``last`` records the step.
"""

from __future__ import annotations

import hashlib
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ._config import Configurable
from ._runtime import plausible, reference, signal
from ._setup import Built, checked_options, time_limit_option
from ._state import Persistence
from ._stepping import Stepping
from ._validation import (
    MAX_ABS,
    bounded_scalar,
    check_horizon_aliases,
    from_control_hint,
    is_control_system,
)
from .exceptions import ConfigurationError, InvalidOptionError
from .limits import Limits
from .models import ARXModel
from .predictor import Form, Predictor
from .solvers import Backend, Status
from .stepinfo import PATHS, StepInfo

if TYPE_CHECKING:
    from .diagnostics import Review

__all__ = ["MPC", "PATHS", "StepInfo"]


class MPC(Configurable, Persistence, Stepping):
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
        self.problem, self.fastpath, self.qp = built.problem, built.fastpath, built.qp
        self.solver_name, self._rungs = built.solver_name, built.rungs
        self._constrained = built.constrained
        self._unbounded = [b.name for r in built.rungs for b in r.backends
                           if not b.supports_time_limit]
        pred, P, fp = self.predictor, built.problem, built.fastpath
        # the plausibility window of u_applied: the amplitude range widened by its width
        # (or by the option u_window); the data range where an input has no limit
        rng, lim = self._options["data_range"], P.limits
        lo = np.full(self.nu, -np.inf) if lim is None else lim.u_min
        hi = np.full(self.nu, np.inf) if lim is None else lim.u_max
        width = self._options["u_window"]
        if width is None:
            width = np.where(np.isfinite(lo) & np.isfinite(hi), np.maximum(hi - lo, 1.0), rng)
        self._u_window = (np.where(np.isfinite(lo), lo - width, -rng),
                          np.where(np.isfinite(hi), hi + width, rng))
        self._fingerprint = hashlib.sha1(
            pred.M.tobytes() + pred.G.tobytes() + P.A_v.tobytes()).hexdigest()[:16]
        # The plan is refused when it is not finite or beyond ~1e154 (its square would
        # overflow).  For data within the data range, a plan map whose rows have absolute
        # sums below 1e150 / data_range proves it here, once (the per-step check then
        # runs only on the array route's general case).
        K = fp.gain[0] if fp.gain is not None else fp.gain_matrix()
        rows = np.abs(K).sum(axis=1).max(initial=0.0) if K.size else 0.0
        self._finite_by_bound = bool(rows * max(rng, 1.0) < 1e150)
        #: the scalar route: one output, one input, the plain ARX history (no noise
        #: filter, no extra slots), called with Python floats
        self._scalar = (pred.ny == 1 and pred.nu == 1 and type(pred) is Predictor
                        and not pred._p and pred.history_size == 2 * pred.n + 1)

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
    def last(self) -> StepInfo | None:
        """What the last step did (:class:`~ofmpc.StepInfo`), None before the first step."""
        if self._info is None and self._record is not None:
            self._info = StepInfo._of(self._record)
        return self._info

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
        self._record: tuple[Any, ...] | None = None  # the last step's fields (StepInfo)
        self._info: StepInfo | None = None

    # -- validation (module _runtime; kept as methods for subclasses) ----------------------
    _signal = staticmethod(signal)

    def _reference(self, w: Any) -> np.ndarray:
        return reference(w, self.ny, self.N, self.No)

    def _plausible(self, y: Any, w: Any, ua: np.ndarray | None) -> None:
        """Check the data range and the plausibility window of ``u_applied``.

        The data range is the option ``data_range`` (solvers misjudge feasible QPs built
        from data near 1e12).  The controller's state is unchanged.
        """
        plausible(y, w, ua, self._options["data_range"], self._u_window)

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
        if (self._scalar and type(y) is float and type(w) is float and u_applied is None
                and time_limit is None and -MAX_ABS <= y <= MAX_ABS
                and -MAX_ABS <= w <= MAX_ABS):
            return self._step1(y, w, t0)
        pred = self.predictor
        ny, nu = pred.ny, pred.nu
        yk = self._signal(y, ny, "y")
        wk = None if type(w) in (float, int) and bounded_scalar(w) else self._reference(w)
        ua = None if u_applied is None else self._signal(u_applied, nu, "u_applied")
        self._plausible(yk, w if wk is None else wk, ua)
        limit = self._options["time_limit"]
        if time_limit is not None:
            limit = time_limit_option(time_limit)
            if limit is not None and self._unbounded:
                raise InvalidOptionError(
                    f"time_limit: the backend(s) {self._unbounded} cannot be stopped by a "
                    "time limit, so this step's budget would not hold; the state is unchanged"
                )
        # Tentative data d_k = [w; h_k] in the spare buffer, committed only at the end.
        dn = self._d_next
        hn = dn[ny:]
        uslot = pred.input_slice
        pred.measure(self._d[ny:], hn, yk, self._primed)
        if ua is not None:
            hn[uslot] = ua
        u_prev = hn[uslot].copy()
        if wk is None or wk.shape[0] == ny:  # constant reference: part of d
            dn[:ny] = w if wk is None else wk
            wvec, preview = dn[:ny], None
        else:
            wvec = preview = wk
        return self._finish(t0, dn, hn, wvec, preview, u_prev, limit)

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
        return self._commit(h, u, self._primed or y is not None, t0, (
            np.zeros(nu), z, Status.OPTIMAL, "hold", "hold", "", 0, 0.0, 0.0, "", None,
            self.problem, d_used, None, None))

    def unconstrained_gain(self, first_move: bool = False) -> np.ndarray:
        """The gain ``K = R1^{-1} K_c1`` of the unconstrained plan ``v = K d`` (eq. (31)).

        ``d = [w; h_k]`` is the step's data (a constant reference, then the history in the
        layout of :class:`~ofmpc.Predictor`); the gain returned is a copy.

        ``first_move=True``: its first ``nu`` rows, the law ``v_0 = F d`` applied as
        ``u_k = u_{k-1} + v_0`` (incremental form) or ``u_k = v_0`` (positional).  The
        controller's own step applies the back substitution ``R1 v = K_c1 d`` (or, with
        ``explicit_gain``, this product): the same plan to rounding.
        """
        return self.fastpath.gain_matrix(first_move)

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



