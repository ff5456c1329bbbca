r"""The results and the constant data of the QP layer: Status, Solution, QPData.

Plain data shared by every backend (:mod:`.base`) and by their callers: one status
vocabulary for all solvers, the frozen result of one solve with the residuals the layer
computes on first access (:mod:`.kkt`), and the constant part of the QP given once to
:meth:`~ofmpc.solvers.Backend.setup`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from .kkt import ACCURACY, Residuals, StepData, residuals

__all__ = ["QPData", "Residuals", "Solution", "Status", "unconstrained_qp"]


class Status(enum.Enum):
    """Outcome of one solve, one vocabulary for all backends."""

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    TIME_LIMIT = "time_limit"
    ERROR = "error"

    @property
    def ok(self) -> bool:
        """True only for :attr:`OPTIMAL`."""
        return self is Status.OPTIMAL


@dataclass(frozen=True)
class Solution:
    """Result of one :meth:`Backend.solve`.

    Attributes
    ----------
    x
        The solution vector; all NaN when the solver produced nothing usable.
    status
        The unified status.
    raw_status
        The solver's own status, as text.
    iterations
        Iterations reported by the solver (0 for direct methods).
    objective
        ``1/2 x^T H x + g^T x`` at ``x`` as reported or recomputed (NaN if unknown).
    solve_time
        Wall-clock seconds of the update and solve calls.
    y_rows, y_box
        The solver's duals of the rows ``l <= C x <= u`` and of the bounds ``lb <= x <=
        ub`` in the convention of :mod:`.kkt` (``H x + g + C^T y_rows + y_box = 0``,
        positive on upper-active bounds); ``None`` when the solver gave none.  For
        :attr:`Status.INFEASIBLE` they are the Farkas certificate the layer checked.
    data
        The step's QP data the residuals are computed from (set by the layer).
    candidate
        On a solve stopped by an iteration or time limit: the solver's last iterate, when
        finite, for a caller that verifies it itself (the MPC controller refines it on its
        active set and applies it only if it proves optimal); ``x`` stays all NaN.
    """

    x: np.ndarray
    status: Status
    raw_status: str = ""
    iterations: int = 0
    objective: float = float("nan")
    solve_time: float = 0.0
    y_rows: np.ndarray | None = None
    y_box: np.ndarray | None = None
    data: StepData | None = field(default=None, repr=False, compare=False)
    candidate: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def found(self) -> bool:
        """True when the status is :attr:`Status.OPTIMAL`."""
        return self.status is Status.OPTIMAL

    @cached_property
    def residuals(self) -> Residuals | None:
        """Primal and dual residuals and duality gap of ``x``, computed by the layer.

        Computed on first access (:func:`.kkt.residuals`), with duals fitted on the active
        set when the solver gave none.  ``None`` when ``x`` is not a finite vector.
        """
        data, x = self.data, self.x
        if data is None or x.shape != (data.n,) or not np.isfinite(x).all():
            return None
        y, yb = self.y_rows, self.y_box
        if y is None or yb is None or np.shape(y) != (data.m,) or np.shape(yb) != (data.n,):
            y = yb = None  # none, or not duals of this problem: estimated
        return residuals(data, x, y, yb)

    def is_optimal(self, eps: float = ACCURACY) -> bool:
        """Whether the residuals are within ``eps``, whatever the status says.

        ``eps`` is relative (:meth:`.kkt.Residuals.within`).
        """
        res = self.residuals
        return res is not None and res.within(eps)


@dataclass(frozen=True)
class QPData:
    """The constant part of the QP, given once to :meth:`Backend.setup`.

    ``l, u, lb, ub, g`` are the first step's vectors; their infinite entries stay
    infinite for the life of the set-up (rows with both bounds infinite may be dropped
    by a backend), and so do its equality rows (``l_i = u_i``) for the backends that pass
    them as equalities (Clarabel).  ``H`` and ``C`` may be ``scipy.sparse`` matrices
    (kept sparse by OSQP and Clarabel, densified by the dense solvers).  ``A`` is the
    least-squares factor (``H = A^T A``) when known.
    """

    H: Any
    g: np.ndarray
    C: Any
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray | None = None

    @property
    def n(self) -> int:
        """The number of variables (the order of ``H``)."""
        return int(self.H.shape[0])

    @property
    def m(self) -> int:
        """The number of constraint rows (of ``C``)."""
        return int(self.C.shape[0])

    def objective(self, x: np.ndarray, g: np.ndarray) -> float:
        """The QP's objective ``1/2 x'Hx + g'x`` at ``x`` for the linear term ``g``."""
        return float(0.5 * x @ np.asarray(self.H @ x).reshape(-1) + g @ x)


def unconstrained_qp(H: np.ndarray, g: np.ndarray, A: np.ndarray | None = None) -> QPData:
    """A :class:`QPData` without constraint rows and with infinite bounds."""
    n = H.shape[0]
    inf = np.full(n, np.inf)
    return QPData(H=H, g=g, C=np.zeros((0, n)), l=np.zeros(0), u=np.zeros(0),
                  lb=-inf, ub=inf.copy(), A=A)
