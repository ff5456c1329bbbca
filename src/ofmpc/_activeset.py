"""The verdict of the optimality check, and the affine map of one active set.

:class:`~ofmpc.refine.ActiveSetCheck` keeps, for each active set it meets twice, the
equality-constrained optimum on that set as an affine map of the step's data (``_Map``),
so that a step whose active set proves right costs a few products.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

if TYPE_CHECKING:
    from .refine import ActiveSetCheck

__all__ = ["Verdict"]


@dataclass(frozen=True)
class Verdict:
    """Outcome of :meth:`ActiveSetCheck.refine`.

    Attributes
    ----------
    z
        The refined plan (None when rejected).
    ok
        The refined plan satisfies the KKT conditions to the tolerance.
    reason
        Why it was rejected (``""`` when accepted).
    primal, dual, stationarity
        The largest relative primal violation, wrong-sign multiplier and stationarity
        residual of the last candidate.
    changes
        Active-set corrections needed (0: the solver's own active set was right; -1: the
        refinement failed and the solver's point itself was proved optimal).
    active
        Number of active rows of the accepted plan.
    rows, multipliers
        The active rows of the accepted plan (indices into the box rows, then the rows
        of ``C``) and their multipliers, in the units of the QP's objective ``J/2``.
    moved
        ``max|z - x|`` relative to ``max(1, max|z|)``: how far the solver's point was from
        the verified optimum (0 for an exact solver; large for a wrong point whose active
        set happened to be right, which the check then corrects).
    """

    z: np.ndarray | None
    ok: bool
    reason: str
    primal: float
    dual: float
    stationarity: float
    changes: int
    active: int
    moved: float = float("nan")
    rows: np.ndarray | None = None
    multipliers: np.ndarray | None = None


_MAX = np.maximum.reduce

#: Memory kept for the maps of the active sets met (bytes); beyond it they are rebuilt.
_MAP_BUDGET = 16 * 2**20

#: Active sets remembered before their second sight makes a map.
_SEEN_MAX = 4096

#: Largest condition number of an active set's system ``Y^T Y`` whose map is kept.
_MAP_COND = 1e8


class _Map:
    """The equality-constrained optimum on one active set as an affine map.

    With ``t = L^{-1} g``, ``Y = L^{-1} C_A^T`` and ``S = Y^T Y`` (:meth:`ActiveSetCheck._solve`):
    ``lambda = -S^{-1} (d + Y^T t)`` and ``z = -L^{-T} (t + Y lambda)``, so
    ``[z; lambda] = K [g; d]`` with ``K`` computed once per active set.  Its candidate is
    judged by the same primal, dual and stationarity tests as the general way.
    """

    __slots__ = ("K", "gd", "take", "wsign", "RAT", "A", "rows", "nz", "nbytes")

    def __init__(self, K: np.ndarray, take: np.ndarray, wsign: np.ndarray, RAT: np.ndarray,
                 A: np.ndarray, rows: np.ndarray) -> None:
        self.K, self.take, self.wsign, self.RAT, self.A, self.rows = K, take, wsign, RAT, A, rows
        self.nz = K.shape[1] - A.size
        self.gd = np.empty(K.shape[1])
        self.nbytes = K.nbytes + RAT.nbytes

    @classmethod
    def build(cls, check: ActiveSetCheck, side: np.ndarray) -> _Map | None:
        A = np.nonzero(side)[0]
        sA = side[A]
        nr = check.rows.shape[0]
        Hinv = check._Hinv
        if A.size:
            # with P_A = H^{-1} C_A^T: S = C_A H^{-1} C_A^T = Y^T Y, a block of the
            # precomputed C H^{-1} C^T; lambda = -S^{-1} (d + P_A^T g), z = -H^{-1} g - P_A lambda
            S = check._RHR[np.ix_(A, A)]
            if not np.isfinite(S).all():
                return None
            c, info = dpotrf(S, lower=1, clean=1)
            if info != 0:
                return None
            Sinv, info = dpotrs(c, np.eye(A.size), lower=1)
            # 1-norm condition number (exact for the inverse computed)
            if info != 0 or (np.abs(S).sum(axis=0).max() * np.abs(Sinv).sum(axis=0).max()
                             > _MAP_COND):
                return None
            PA = check._HinvRT[:, A]
            PS = PA @ Sinv
            nz = Hinv.shape[0]
            K = np.empty((nz + A.size, nz + A.size))
            np.subtract(PS @ PA.T, Hinv, out=K[:nz, :nz])
            K[:nz, nz:] = PS
            np.negative(PS.T, out=K[nz:, :nz])
            np.negative(Sinv, out=K[nz:, nz:])
        else:
            K = -Hinv
        if not np.isfinite(K).all():
            return None
        # d: the active bound of each row, the lower one where only it is met
        take = np.where(sA == -1, nr + A, A)
        wsign = np.where(sA == 1, -1.0, np.where(sA == -1, 1.0, 0.0))
        RAT = np.ascontiguousarray(check.rows[A].T)
        rows = A - check.nb
        rows.flags.writeable = False  # shared by the verdicts of this set
        return cls(np.ascontiguousarray(K), take, wsign, RAT, A, rows)

    def verdict(self, check: ActiveSetCheck, x: np.ndarray, g: np.ndarray, b: np.ndarray,
                scale: np.ndarray) -> Verdict | None:
        """The accepted candidate of this set, or None (then the general way decides)."""
        nz, gd, tol = self.nz, self.gd, check.tol
        gd[:nz] = g
        gd[nz:] = b.reshape(-1)[self.take]
        out = self.K @ gd
        z, lam = out[:nz], out[nz:]
        rh = check._RH @ z
        nr = check.rows.shape[0]
        v = rh[:nr] - b
        v *= check._sgn
        v /= scale  # [(rz - hi)/shi; (lo - rz)/slo]
        primal = max(_MAX(v, axis=None, initial=0.0), 0.0)
        gscale = max(1.0, _MAX(np.abs(g), initial=0.0))
        dual = max(_MAX(self.wsign * lam, initial=0.0) / gscale, 0.0)
        if primal > tol or dual > tol:
            return None
        Hz = rh[nr:]
        grad = Hz + g
        grad += self.RAT @ lam
        stat = _MAX(np.abs(grad), initial=0.0) / max(gscale, _MAX(np.abs(Hz), initial=0.0))
        if stat > tol:
            return None
        moved = _MAX(np.abs(z - x), initial=0.0) / max(1.0, _MAX(np.abs(z), initial=0.0))
        return Verdict(z, True, "", float(primal), float(dual), float(stat), 0, self.A.size,
                       float(moved), self.rows, lam)
