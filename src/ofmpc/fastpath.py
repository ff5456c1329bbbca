"""The unconstrained plan of eq. (31) and the fast-path test (DESIGN.md, "The fast path").

The least-squares matrix ``A_v = [Qy G_w; Qu]`` is factorised once, ``A_v = Q1 R1``
(economic Householder QR).  The coefficients ``c1 = Q1^T b`` of the step's right-hand side
``b = [Qy (w - f)_w; 0]`` are linear in the step's data ``d = [w; h_k]`` (a constant
reference, then the history): folding ``Q1^T`` through the predictor's maps once gives
``c1 = K_c1 d`` (a preview ``w``: ``K_pw w + K_ph h``), so a step costs one matrix-vector
product and the back substitution ``R1 v = c1`` (LAPACK ``dtrtrs``), or, with the
explicit gain ``R1^{-1}`` folded in as well, one product.

With limits present the plan is kept when it meets every limit with zero slacks: every
finite limit is a row of ``W v + E h <= c`` (the box, the hard rows whose bounds move
with ``u_{k-1}``, which is part of ``h``, and the output rows whose bounds move with
``f = M h``).  Such a plan of the unconstrained problem is the QP optimum.

The controller's lean routes (:mod:`ofmpc._stepping`) need the plan only when it is read:
with ``K = R1^{-1} K_c1`` folded once, every limit row becomes a row of the data, scaled
to unit norm (:meth:`FastPath.scaled_rows`): one product with the first move's rows gives
the move and every slack at once, and the smallest slack bounds how far the next data may
move before any row can be missed.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dtrtrs

from .exceptions import IllPosedProblemError
from .problem import ProblemData

__all__ = ["FastPath"]


class FastPath:
    """The QR factor, the folded maps, the explicit gain and the fast-path rows.

    Parameters
    ----------
    data
        The controller's :class:`~ofmpc.problem.ProblemData`.
    explicit_gain
        Fold ``R1^{-1}`` into the maps (one product per step instead of the back
        substitution; the same plan to rounding).
    rank_tol
        ``A_v`` is refused as rank deficient when ``min |R_ii| <= rank_tol max(1, max |R_ii|)``.

    Raises
    ------
    IllPosedProblemError
        ``A_v`` is rank deficient (no unique plan).
    """

    def __init__(self, data: ProblemData, explicit_gain: bool = False,
                 rank_tol: float = 1e-10) -> None:
        Q1, R = scipy.linalg.qr(data.A_v, mode="economic")
        diag = np.abs(np.diag(R))
        if diag.size and diag.min() <= rank_tol * max(diag.max(), 1.0):
            raise IllPosedProblemError(
                "qr: the least-squares matrix [Qy G; Qu] is rank deficient "
                f"(smallest |R_ii| = {diag.min():.3g}); raise Qu or check the model's gain"
            )
        self.data = data
        self.R = np.asfortranarray(R)
        self.Q1T = np.ascontiguousarray(Q1.T)
        top = self.Q1T[:, : data.n_top]
        self.K_c1 = np.ascontiguousarray(top @ np.hstack([data.Qy_const, -data.QyM]))
        self.K_pw = np.ascontiguousarray(top @ data.Qy_bar)
        self.K_ph = np.ascontiguousarray(-top @ data.QyM)
        self.gain: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if explicit_gain:
            Rinv = scipy.linalg.solve_triangular(self.R, np.eye(data.nv))
            self.gain = (Rinv @ self.K_c1, Rinv @ self.K_pw, Rinv @ self.K_ph)
        self.W, self.E, self.c = self._rows()
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    def _rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every finite limit as a row of ``W v + E h <= c`` (slacks zero)."""
        D = self.data
        nv, m, P = D.nv, D.m_hard, D.predictor
        W, E, c = [], [], []
        eye = np.eye(nv)
        for sign, bound in ((-1.0, D.lb[:nv]), (1.0, D.ub[:nv])):
            fin = np.nonzero(np.isfinite(bound))[0]
            W.append(sign * eye[fin])
            E.append(np.zeros((fin.size, P.history_size)))
            c.append(sign * bound[fin])
        # hard rows: l0 - O u_prev <= C v <= u0 - O u_prev; soft: l0 - M_s h <= C v <= u0 - M_s h
        shift = np.zeros((D.C.shape[0], P.history_size))
        shift[:m, P.input_slice] = D.row_O
        if D.f_idx.size:
            shift[m:] = D.M_soft
        Cv = D.C[:, :nv]
        for sign, bound in ((-1.0, D.l0), (1.0, D.u0)):
            fin = np.nonzero(np.isfinite(bound))[0]
            W.append(sign * Cv[fin])
            E.append(sign * shift[fin])
            c.append(sign * bound[fin])
        return (np.ascontiguousarray(np.vstack(W)), np.ascontiguousarray(np.vstack(E)),
                np.concatenate(c))

    def plan(self, d: np.ndarray, h: np.ndarray,
             w: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, bool]:
        """The unconstrained plan ``v`` of this step: ``(v, c1, ok)``.

        ``d = [w; h]`` for a constant reference ``w`` (``(ny,)``); a weighted preview ``w``
        uses ``K_pw w + K_ph h``.  ``c1`` is None with the explicit gain.  ``ok`` is False
        for a failed or non-finite solve (a plan beyond ``1e154`` counts as one).
        """
        const = w.shape[0] == self.data.predictor.ny
        if self.gain is not None:  # explicit gain: c1 is not needed (cost: from the plan)
            Kc, Kw, Kh = self.gain
            v = Kc @ d if const else Kw @ w + Kh @ h
            return v, None, math.isfinite(v.dot(v))
        c1 = self.K_c1 @ d if const else self.K_pw @ w + self.K_ph @ h
        v, info = dtrtrs(self.R, c1)
        # v.v is finite iff every entry is
        return v, c1, info == 0 and math.isfinite(v.dot(v))

    def plan_of(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`plan` of a constant reference, ``d = [w; h]``, without the finite check.

        ``(v, c1)``; for callers that proved the plan finite for every ``d`` they accept
        (the controller's lean routes: the plan map's row sums times its data range).
        """
        if self.gain is None:
            c1 = self.K_c1.dot(d)
            return dtrtrs(self.R, c1)[0], c1
        return self.gain[0].dot(d), None

    def meets_limits(self, v: np.ndarray, h: np.ndarray) -> bool:
        """True when the plan ``v`` (slacks zero) meets every limit of this step exactly.

        ``u_{k-1}`` is read from ``h`` (it is part of the history); one stacked product.
        """
        if not self.c.size:
            return True
        lhs = self.W.dot(v)
        lhs += self.E.dot(h)
        return bool((lhs <= self.c).all())

    def scaled_rows(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Every limit row as a row of the data, scaled to unit 1-norm: ``(F_s, c_s)``.

        With ``K = R1^{-1} K_c1`` folded in, row ``i`` of ``F = W K + [0 E]`` is row ``i``
        of :meth:`meets_limits` at the unconstrained plan of ``d = [w; h]``; it holds iff
        ``c_s,i - F_s,i d >= 0``, and that slack is a distance: it shrinks by at most
        ``max|d' - d|`` from ``d`` to any ``d'``.  The rows differ from ``W v + E h`` by
        rounding amplified by at most the condition number of ``R1`` (the caller decides
        whether that is small enough).  Rows with ``F_i = 0`` (constant) are dropped when
        they hold; None when one cannot hold (the QP decides every step) or there are no
        rows.
        """
        if not self.c.size:
            return None
        P = self.data.predictor
        F = self.W @ self.gain_matrix()
        F[:, P.ny :] += self.E  # d = [w; h]
        norm = np.abs(F).sum(axis=1)
        keep = norm > 0
        if (self.c[~keep] < 0).any():
            return None
        with np.errstate(over="ignore"):  # c / a subnormal norm: an infinite slack, which
            c_s = self.c[keep] / norm[keep]  # is right (no data within range reaches it)
        return np.ascontiguousarray(F[keep] / norm[keep, None]), np.ascontiguousarray(c_s)

    def gain_matrix(self, first_move: bool = False) -> np.ndarray:
        """``K = R1^{-1} K_c1`` of the plan ``v = K d`` (new); ``first_move``: first rows."""
        K = scipy.linalg.solve_triangular(self.R, self.K_c1)
        return np.ascontiguousarray(K[: self.data.predictor.nu] if first_move else K)
