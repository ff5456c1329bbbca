"""``MPC.last``: what one control step did."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .solvers import Status

if TYPE_CHECKING:
    from .problem import ProblemData

#: Paths a step can take, as reported in ``StepInfo.path``.
PATHS = ("unconstrained", "fast", "qp", "fallback", "recovery", "hold")

_SIGNALS = ("du", "u", "y")


@dataclass(frozen=True)
class ActiveLimit:
    """A limit that the plan of a step meets with equality (within a tolerance).

    Attributes
    ----------
    signal
        ``"du"`` (input increment), ``"u"`` (input amplitude) or ``"y"`` (soft output
        limit; a predicted output beyond it counts as active too).
    channel
        Input (``du``, ``u``) or output (``y``) channel, from 0.
    step
        Horizon step: ``j`` of ``du_{k+j}`` / ``u_{k+j}`` (``0 .. Nu-1``; ``0`` is the move
        applied now) or of ``y_{k+j}`` (``1 .. N``).
    bound
        ``"min"`` or ``"max"``.
    value
        The bound's value.
    """

    signal: str
    channel: int
    step: int
    bound: str
    value: float


class StepInfo:
    """What one control step did (``MPC.last``); frozen.

    Built with keyword arguments only (the controller's one commit of
    :meth:`~ofmpc.MPC.step` and :meth:`~ofmpc.MPC.hold`).  It holds copies of the step's
    data and the controller's immutable :class:`~ofmpc.problem.ProblemData`, never a
    live buffer: a later step cannot change what it says.  The derived fields (the
    plan's predictions, its cost, the active limits) are computed from its own data on
    first access.

    Attributes
    ----------
    k
        Step index (0 for the first step after a reset).
    u, du
        The applied input ``u_k`` and its increment ``u_k - u_{k-1}``.
    z
        The applied plan with its slacks, ``[v; s]``.
    status, raw_status
        The unified :class:`~ofmpc.Status` and the backend's own status text, after the
        library's own verification of the plan.
    path
        ``"unconstrained"`` (no limits), ``"fast"`` (limits present and the unconstrained
        plan met them: no QP solved), ``"qp"``, ``"fallback"`` (the solve failed or was
        rejected: previous plan shifted by one move and clipped to the hard limits),
        ``"recovery"`` (the hard limits cannot be met from ``u_{k-1}``: move toward them at
        the rate limit), ``"hold"`` (:meth:`MPC.hold`).
    backend
        The backend that produced the plan (``"qr"`` on the unconstrained and fast paths).
    iterations, solve_time, step_time
        Solver iterations; seconds spent in the solver and in the whole ``step``.
    violation
        Largest hard-limit violation of the rejected solver point on a fallback (0 if none).
    rung
        The rung of the relaxation ladder that gave the plan: ``"configured"`` (the limits
        as configured; also on the fast and unconstrained paths), ``"softened"`` (hard
        output limits could not be met and were relaxed to soft ones), ``""`` (fallback,
        recovery, hold).
    verdict
        The optimality check of a QP plan (:class:`~ofmpc.refine.Verdict`: KKT residuals,
        active-set corrections); None on the other paths.
    predictor, form
        The controller's :class:`~ofmpc.Predictor` (immutable maps) and its form.

    The plan, predictions, cost and active limits are the properties :attr:`plan`,
    :attr:`y_pred`, :attr:`cost` and :attr:`active_limits`.
    """

    __slots__ = ("_f", "_cache")
    _f: tuple[Any, ...]
    _cache: dict[str, Any]

    def __init__(self, *, k: int, u: Any, du: Any, z: np.ndarray, status: Status,
                 raw_status: str, path: str, backend: str, iterations: int,
                 solve_time: float, step_time: float, violation: float, data: ProblemData,
                 d: np.ndarray, preview: np.ndarray | None = None,
                 c1: np.ndarray | None = None, limit_tol: float = 1e-6, rung: str = "",
                 verdict: Any = None) -> None:
        object.__setattr__(self, "_f", (
            k, u, du, z, status, raw_status, path, backend, iterations, solve_time,
            step_time, violation, rung, verdict, data, d, preview, c1, limit_tol))
        object.__setattr__(self, "_cache", {})

    @classmethod
    def _of(cls, fields: tuple[Any, ...]) -> StepInfo:
        """A record from the controller's field tuple (order of ``_FIELDS``), unchecked."""
        info = cls.__new__(cls)
        object.__setattr__(info, "_f", fields)
        object.__setattr__(info, "_cache", {})
        return info

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"StepInfo is read-only ({name!r})")

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickles and copies carry the fields (the cache is recomputed)."""
        return (StepInfo._of, (self._f,))

    k = property(lambda self: self._f[0], doc="Step index (0 after a reset).")
    u = property(lambda self: _vec(self._f[1]), doc="The applied input ``u_k``.")
    du = property(lambda self: _vec(self._f[2]), doc="The applied increment ``du_k``.")
    z = property(lambda self: self._f[3], doc="The applied plan and slacks ``[v; s]``.")
    status = property(lambda self: self._f[4], doc="The unified :class:`~ofmpc.Status`.")
    raw_status = property(lambda self: self._f[5], doc="The backend's own status text.")
    path = property(lambda self: self._f[6], doc="The path the step took (``PATHS``).")
    backend = property(lambda self: self._f[7], doc="The backend that produced the plan.")
    iterations = property(lambda self: self._f[8], doc="Solver iterations.")
    solve_time = property(lambda self: self._f[9], doc="Seconds in the solver.")
    step_time = property(lambda self: self._f[10], doc="Seconds in the whole step.")
    violation = property(lambda self: self._f[11], doc="Hard-limit violation of a rejected point.")
    rung = property(lambda self: self._f[12], doc="The rung of the relaxation ladder.")
    verdict = property(lambda self: self._f[13], doc="The optimality check of a QP plan.")
    data = property(lambda self: self._f[14], doc="The controller's immutable problem data.")

    @property
    def predictor(self) -> Any:
        """The controller's :class:`~ofmpc.Predictor` (its maps are read-only)."""
        return self._f[14].predictor

    @property
    def form(self) -> str:
        """``"incremental"`` or ``"positional"``."""
        return str(self._f[14].predictor.form)

    @property
    def plan(self) -> np.ndarray:
        """The optimised plan, shape ``(Nu, nu)``.

        Increments (incremental form) or amplitudes (positional form); after a fallback,
        the plan actually applied.
        """
        P = self.data
        return self.z[: P.nv].reshape(P.predictor.Nu, P.predictor.nu)

    @property
    def slack(self) -> np.ndarray:
        """Output-limit slacks, shape ``(N, ny)``: ``s_{j,c}`` at row ``j - 1``.

        Zero where the output has no soft limit or the row is not in the QP.
        """
        P = self.data
        pred = P.predictor
        s = np.zeros(pred.N * pred.ny)
        s[P.slack_rows] = self.z[P.nv :]
        return s.reshape(pred.N, pred.ny)

    @property
    def history(self) -> np.ndarray:
        """The history vector ``h_k`` the step used (layout: :class:`~ofmpc.Predictor`)."""
        return self._f[15][self.data.predictor.ny :]

    @property
    def reference(self) -> np.ndarray:
        """The reference used: ``(ny,)`` constant, or the weighted preview, flattened."""
        if self._f[16] is not None:
            return self._f[16]  # type: ignore[no-any-return]
        return self._f[15][: self.data.predictor.ny]

    @property
    def y_pred(self) -> np.ndarray:
        """Predicted outputs ``y_{k+1} .. y_{k+N}`` under :attr:`plan`, shape ``(N, ny)``.

        Computed on first access (``y_hat = M h_k + G v``, eq. (19)-(22)).
        """
        if "y_pred" not in self._cache:
            pred = self.data.predictor
            yp = pred.M @ self.history + pred.G @ self.z[: self.data.nv]
            self._cache["y_pred"] = yp.reshape(pred.N, pred.ny)
        return self._cache["y_pred"]  # type: ignore[no-any-return]

    @property
    def cost(self) -> float:
        """``J`` of eq. (25) for :attr:`plan`, plus the soft-limit penalty.

        On the QR paths the squared norm of the loss vector ``c2`` of eq. (31); NaN after
        :meth:`~ofmpc.MPC.hold`.  Computed on first access.
        """
        if "cost" not in self._cache:
            P = self.data
            if self.path == "hold":
                J = float("nan")
            else:
                b = P.rhs(P.predictor.M @ self.history, self.reference)
                c1 = self._f[17]
                if c1 is not None:  # the loss vector of eq. (31): J = ||b||^2 - ||c1||^2
                    J = max(float(b @ b - c1 @ c1), 0.0)
                else:
                    J = P.cost(self.z, b)
            self._cache["cost"] = J
        return self._cache["cost"]  # type: ignore[no-any-return]

    @property
    def active_limits(self) -> tuple[ActiveLimit, ...]:
        """The limits the plan meets with equality, as :class:`ActiveLimit`.

        Ordered by signal, horizon step and bound, within the controller's ``limit_tol``
        relative to ``max(1, |bound|)``.  Computed on first access; see
        :meth:`find_active_limits`.
        """
        if "active" not in self._cache:
            self._cache["active"] = self.find_active_limits(self._f[18])
        return self._cache["active"]  # type: ignore[no-any-return]

    def find_active_limits(self, tol: float = 1e-6) -> tuple[ActiveLimit, ...]:
        """The limits that ``plan`` meets within ``tol`` (relative to ``max(1, |bound|)``).

        They are ordered by signal (``du``, ``u``, ``y``), horizon step, channel and bound.

        The bounds are this step's: the increment and amplitude limits over the control
        horizon (amplitudes ``u_{k+j} = u_{k-1} + du_k + ... + du_{k+j}`` from this step's
        ``u_{k-1}``) and the soft output limits on the predictions :attr:`y_pred`.
        """
        P = self.data
        lim = P.limits
        if lim is None:
            return ()
        pred = P.predictor
        v = self.z[: P.nv].reshape(pred.Nu, pred.nu)
        u_prev = self.history[pred.input_slice]
        if pred.form == "incremental":
            du, u = v, u_prev + np.cumsum(v, axis=0)
        else:
            du, u = np.diff(np.vstack([u_prev, v]), axis=0), v
        y = self.y_pred if lim.y_channels.size else None
        found = []
        for signal, values, lo, hi, first in (
            ("du", du, lim.du_min, lim.du_max, 0),
            ("u", u, lim.u_min, lim.u_max, 0),
            ("y", y, lim.y_min, lim.y_max, 1),
        ):
            if values is None:
                continue
            for bound, limit in (("min", lo), ("max", hi)):
                for c in np.nonzero(np.isfinite(limit))[0]:
                    b = float(limit[c])
                    slack = tol * max(1.0, abs(b))
                    col = values[:, c]
                    hit = col <= b + slack if bound == "min" else col >= b - slack
                    for j in np.nonzero(hit)[0]:
                        found.append(ActiveLimit(signal, int(c), int(j) + first, bound, b))
        found.sort(key=lambda a: (_SIGNALS.index(a.signal), a.step, a.channel, a.bound))
        return tuple(found)

    def __repr__(self) -> str:
        return (
            f"StepInfo(k={self.k}, u={self.u}, du={self.du}, path={self.path!r}, "
            f"status={self.status.value!r}, backend={self.backend!r}, "
            f"solve_time={self.solve_time:.3g}, step_time={self.step_time:.3g})"
        )


def _vec(value: Any) -> np.ndarray:
    """A signal of the record as an array (the scalar path records Python floats)."""
    return np.array((value,)) if type(value) is float else value  # type: ignore[no-any-return]
