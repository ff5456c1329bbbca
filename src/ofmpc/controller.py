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

import time
from collections.abc import Sequence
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
from .disturbance import measured_disturbance
from .exceptions import ConfigurationError, InvalidOptionError
from .limits import Limits
from .models import ARXModel
from .predictor import Form, Predictor
from .solvers import Backend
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
        ``1 <= Nu <= N`` (default ``Nu = N``), ``0 <= No < N``.  ``Nu`` may also be a
        list of block lengths (move blocking, MATLAB's ``ControlHorizon`` vector): the
        input changes only at the start of each block and is held within it, the last
        block extended to ``N`` (:mod:`ofmpc.blocking`); :attr:`Nu` is then the number
        of blocks and :attr:`blocks` their lengths.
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
        False: the paper's back substitution.  Either way, the lean routes (a SISO
        controller fed floats or ``(1,)`` arrays, float vectors of shape ``(ny,)``) apply
        the first move from the first rows of ``R1^{-1} K_c1`` (the back substitution
        done once at set-up, :meth:`unconstrained_gain`) when ``cond(R1) <= 1e8``, and
        form the rest of the plan only when it is read; the moves agree with the
        per-step back substitution to rounding (``benchmarks/moves_replay.py``).
    """

    def __init__(
        self,
        model: ARXModel,
        N: int = 10,
        Nu: int | Sequence[int] | None = None,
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
        run = built.runtime(self.predictor, self._options)
        self._u_window, self._fingerprint = run.u_window, run.fingerprint
        self._finite_by_bound, self._yshape, self._lean, self._first, self._fused = (
            run.finite_by_bound, run.yshape, run.lean, run.first, run.fused)
        self._anchor = None  # the scalar route's last evaluated limit rows (new rows now)

    # -- properties ---------------------------------------------------------------------
    @property
    def N(self) -> int:
        """The prediction horizon: outputs ``y_{k+1} .. y_{k+N}`` are predicted."""
        return self.predictor.N

    @property
    def Nu(self) -> int:
        """The control horizon: ``Nu`` moves are free (``du = 0`` after them).

        With move blocking, the number of blocks (one move per block and input).
        """
        return self.predictor.Nu

    @property
    def blocks(self) -> tuple[int, ...]:
        """The move blocks' lengths, summing to ``N`` (:mod:`ofmpc.blocking`).

        An integer ``Nu`` is ``Nu - 1`` blocks of one sample and a last one to ``N``.
        """
        return tuple(getattr(self.predictor, "blocks", (1,) * (self.Nu - 1) + (
            self.N - self.Nu + 1,)))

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
            if self._record[3] is None:  # the scalar route's: plan and data formed now
                self._record = self._lean_record(self._record)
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
        self._plan = None  # last plan v (no slacks): warm start, fallback
        self._reserve = 0.0  # seconds kept from a step budget for the work after a solve
        self.k = 0
        self._record: tuple[Any, ...] | None = None  # the last step's fields (StepInfo)
        self._info: StepInfo | None = None

    # -- validation (module _runtime; kept as methods for subclasses) ----------------------
    _signal = staticmethod(signal)

    def _reference(self, w: Any) -> np.ndarray:
        return reference(w, self.ny, self.N, self.No)

    def _plausible(self, y: Any, w: Any, ua: np.ndarray | None,
                   dist: dict[str, np.ndarray] | None = None) -> None:
        """Check the data range and the plausibility window of ``u_applied``.

        The data range is the option ``data_range`` (solvers misjudge feasible QPs built
        from data near 1e12); it holds for ``y``, ``w``, ``v`` and the rows of
        ``v_preview`` the plan reads.  The controller's state is unchanged.
        """
        plausible(y, w, ua, self._options["data_range"], self._u_window, dist, self.N - 1)

    # -- the control step -----------------------------------------------------------------
    def step(
        self, y: Any, w: Any, *, v: Any = None, v_preview: Any = None, u_applied: Any = None,
        time_limit: float | None = None,
    ) -> np.ndarray:
        """One control step: measured ``y_k`` and reference ``w`` in, ``u_k`` out (eq. (32)).

        Parameters
        ----------
        y
            Measured output ``y_k``, shape ``(ny,)`` (a scalar for SISO).
        w
            Reference: a scalar, ``(ny,)`` (constant over the horizon) or a preview
            ``(K, ny)`` of ``w_{k+1}, ...`` (shorter previews hold their last value).
        v
            Measured disturbance ``v_k``, shape ``(nd,)``, for a model with measured
            disturbances (``Bv``): the feedforward.  ``None`` holds the last one.
        v_preview
            Known future ``v_{k+1}, v_{k+2}, ...`` as rows ``(K, nd)`` (held at the last
            row beyond ``K``); ``None``: ``v`` held at ``v_k`` over the horizon.  Both
            enter the history, so the free response ``f = M h`` includes them
            (:mod:`ofmpc.disturbance`).
        u_applied
            What the actuator really applied at the previous step, if it differs from the
            last command (saturation, manual mode): the history follows it (no wind-up).
        time_limit
            Solver time budget in seconds for this step (overrides the option).

        Raises
        ------
        MeasurementError
            A wrongly shaped, non-real or non-finite ``y``, ``w``, ``v``, ``v_preview`` or
            ``u_applied``, a value beyond the option ``data_range`` (``v_preview``: in the
            rows the plan reads), or data that make the plan overflow; the
            controller's state is left exactly as it was (retry, or :meth:`hold`).
        InvalidOptionError
            ``time_limit`` is not ``None`` or a positive number; state unchanged.
        """
        t0 = time.perf_counter()
        if (self._lean is not None and type(y) is float and type(w) is float
                and u_applied is None
                and time_limit is None and v is None and v_preview is None
                and -MAX_ABS <= y <= MAX_ABS
                and -MAX_ABS <= w <= MAX_ABS):
            return self._step1(y, w, t0)
        if (type(y) is np.ndarray and type(w) is np.ndarray and u_applied is None
                and time_limit is None and v is None and v_preview is None
                and y.shape == w.shape == self._yshape
                and y.dtype == w.dtype == _F64):
            # a measurement and a constant reference as float vectors, checked on the way
            # (finite, within the data range; NaN fails and goes the general way)
            if self._lean is not None:  # SISO: the scalar route, the same arithmetic
                rng = self._options["data_range"]
                yf, wf = float(y[0]), float(w[0])
                if abs(yf) <= rng and abs(wf) <= rng:
                    return self._step1(yf, wf, t0)
            else:
                u = self._step_vectors(y, w, t0)
                if u is not None:
                    return u
        pred = self.predictor
        ny, nu = pred.ny, pred.nu
        yk = self._signal(y, ny, "y")
        wk = None if type(w) in (float, int) and bounded_scalar(w) else self._reference(w)
        ua = None if u_applied is None else self._signal(u_applied, nu, "u_applied")
        dist = None if v is None and v_preview is None else measured_disturbance(
            pred, v, v_preview)
        self._plausible(yk, w if wk is None else wk, ua, dist)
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
        if dist is None:
            pred.measure(self._d[ny:], hn, yk, self._primed)
        else:  # measured disturbances into the history (ofmpc.disturbance)
            pred.measure(self._d[ny:], hn, yk, self._primed, **dist)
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
    def unconstrained_gain(self, first_move: bool = False) -> np.ndarray:
        """The gain ``K = R1^{-1} K_c1`` of the unconstrained plan ``v = K d`` (eq. (31)).

        ``d = [w; h_k]`` is the step's data (a constant reference, then the history in the
        layout of :class:`~ofmpc.Predictor`); the gain returned is a copy.

        ``first_move=True``: its first ``nu`` rows, the law ``v_0 = F d`` applied as
        ``u_k = u_{k-1} + v_0`` (incremental form) or ``u_k = v_0`` (positional).  The
        controller's general route applies the back substitution ``R1 v = K_c1 d`` (or,
        with ``explicit_gain``, this product), its lean routes the first rows of this
        product: the same plan to rounding.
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

    def _nu_repr(self) -> str:
        """``Nu`` as given: the number of moves, or the blocks with move blocking."""
        blocks = self.blocks
        return str(self.Nu) if max(blocks[:-1], default=1) == 1 else str(list(blocks))

    def __repr__(self) -> str:
        return (
            f"MPC(form={self.form!r}, N={self.N}, Nu={self._nu_repr()}, No={self.No}, "
            f"ny={self.ny}, nu={self.nu}, solver={self.solver_name!r})"
        )


_F64 = np.dtype(np.float64)
