"""The paper's solver: orthogonal-triangular decomposition and back substitution.

Eq. (30)-(31): the least-squares system ``A z = b`` with ``A = [Qy G; Qu]`` is
factorised once, ``A = Q R``; per step only ``c1 = Q1^T b`` and the triangular solve
``R1 z = c1`` remain.  The optimal cost is the squared norm of the loss vector,
``J = c2^T c2 = ||b||^2 - ||c1||^2``.  The controller takes that route itself
(:meth:`QRBackend.coefficients`, :meth:`QRBackend.back_substitute` on the factor
:attr:`QRBackend.R`); :meth:`~ofmpc.solvers.Backend.solve` works from the linear term
``g = -A^T b`` as every backend does, by two triangular solves ``R^T R z = -g``.

This backend solves the *unconstrained* problem only (``handles_constraints`` is
False); with limits present the controller uses it as the fast path and hands the
step to a QP backend when the unconstrained plan violates a limit.  Its residuals are
those of the unconstrained optimum against whatever bounds it was given (a plan that
violates them is not :meth:`~ofmpc.solvers.Solution.is_optimal`).  ``A`` (or, without
it, ``H``) must have full rank: a semidefinite ``H`` is refused here
(:attr:`~QRBackend.accepts_semidefinite` is False).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dtrtrs

from ..exceptions import IllPosedProblemError
from .base import Backend, QPData, Solution, Status


class QRBackend(Backend):
    """Householder QR of the least-squares factor, factorised once (eq. (31))."""

    name = "qr"
    supports_warm_start = False
    updates_in_place = True
    handles_constraints = False
    accepts_semidefinite = False
    default_options = {"rank_tol": 1e-10}

    def _setup(self, qp: QPData) -> None:
        if qp.A is None:
            # Only the Hessian is known: use its Cholesky factor as the LS factor.
            try:
                R = scipy.linalg.cholesky(qp.H, lower=False)
            except np.linalg.LinAlgError as exc:
                raise IllPosedProblemError(
                    "qr: the Hessian H is not positive definite; the problem is ill-posed"
                ) from exc
            self.Q1 = None
        else:
            Q1, R = scipy.linalg.qr(qp.A, mode="economic")
            self.Q1 = np.ascontiguousarray(Q1.T)  # stored transposed: c1 = Q1T @ b
        diag = np.abs(np.diag(R))
        if diag.size and diag.min() <= self.options["rank_tol"] * max(diag.max(), 1.0):
            raise IllPosedProblemError(
                "qr: the least-squares matrix [Qy G; Qu] is rank deficient "
                f"(smallest |R_ii| = {diag.min():.3g}); raise Qu or check the model's gain"
            )
        self.R = np.asfortranarray(R)
        self.n = R.shape[0]

    def coefficients(self, b: np.ndarray) -> np.ndarray:
        """``c1 = Q1^T b`` of eq. (31)."""
        if self.Q1 is None:
            raise IllPosedProblemError("qr: set up from H alone (no factor A): no Q1 to apply")
        return self.Q1 @ b

    def back_substitute(self, c1: np.ndarray) -> tuple[np.ndarray, int]:
        """Solve ``R1 z = c1`` by back substitution (LAPACK ``dtrtrs``)."""
        z, info = dtrtrs(self.R, c1, lower=0, trans=0, unitdiag=0, overwrite_b=0)
        return z, int(info)

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        """The unconstrained optimum from ``g``: ``R^T R z = -g``, two triangular solves.

        With ``g = -A^T b`` this is the least-squares plan of eq. (31) (``R^T c1 = A^T b``
        gives ``c1 = Q1^T b`` for a full-rank ``A``); the controller's own step uses the
        folded ``c1`` and :meth:`back_substitute` instead.
        """
        t0 = time.perf_counter()
        y, info1 = dtrtrs(self.R, -np.asarray(g, dtype=float), lower=0, trans=1)
        z, info = dtrtrs(self.R, y, lower=0)
        info = info or info1
        t = time.perf_counter() - t0
        if info != 0 or not np.all(np.isfinite(z)):
            return self._failed(Status.ERROR, f"dtrtrs info={info}", t)
        objective = float(0.5 * z @ (self.qp.H @ z) + g @ z) if self.qp else float("nan")
        data = self._data((g, l, u, lb, ub))
        return Solution(x=z, status=Status.OPTIMAL, raw_status="solved", iterations=0,
                        objective=objective, solve_time=t, data=data)
