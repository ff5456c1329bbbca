"""The equality-constrained optimum on an active set, for the optimality check.

:class:`~ofmpc.refine.ActiveSetCheck` (its steps 2 and 4) solves, on a guess ``A`` of the
active set, ``min 1/2 z^T H z + g^T z`` with the rows of ``A`` on their bounds, by the
range-space method with the factor ``H = L L^T`` the controller already has; dependent
rows (a degenerate vertex) are solved on an independent subset.  Beside it, the check's
multipliers of the right signs at a given point (NNLS), its stationarity measure, and the
check of the solver's point as it is (its last resort).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import scipy.optimize
from scipy.linalg.lapack import dgeqp3, dpotrf, dpotrs, dtrtrs

from ._activeset import _MAX, Verdict

if TYPE_CHECKING:
    from .refine import ActiveSetCheck

__all__ = ["on_active_set", "signed_multipliers", "stationarity", "verify_point"]

#: ``(H, |H|, R, |R|)``: the QP's Hessian and the check's rows, with their magnitudes.
Terms = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def on_active_set(L: np.ndarray, W: np.ndarray, rows: np.ndarray, t: np.ndarray,
                  A: np.ndarray, sA: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """The equality-constrained optimum on the rows ``A`` and its multipliers.

    ``L``: the factor of ``H = L L^T``; ``W = L^{-1} R^T`` of the check's rows ``R``;
    ``t = L^{-1} g``; ``sA``: the side of each row of ``A`` (-1 lower, else upper or
    equal), whose bound ``lo`` / ``hi`` it meets.  None (and the multipliers) when the
    solve is not finite.

    With one step of iterative refinement: the range-space solve loses digits where
    large multipliers meet a badly conditioned ``H`` (rows 1e-9 off their bounds at a
    degenerate vertex with multipliers of 2e4 and ``H``'s smallest eigenvalue 2.6e-3,
    where DAQP's point is exact); the correction, solved with the same factor from
    the residuals ``L^{-1}(H z + g + C_A^T lam) = t + L^T z + Y lam`` and
    ``d - C_A z``, restores them to rounding.
    """
    if not A.size:
        z, info = dtrtrs(L, t, lower=1, trans=1)
        return (None if info != 0 or not np.isfinite(z).all() else -z), np.zeros(0)
    Y = W[:, A]
    d = np.where(sA == -1, lo[A], hi[A])
    solve = _multipliers(Y)
    lam = solve(-(d + Y.T @ t))
    z, info = dtrtrs(L, t + Y @ lam, lower=1, trans=1)
    if info != 0 or not np.isfinite(z).all():
        return None, lam
    z = -z
    t2 = t + L.T @ z + Y @ lam  # the correction's t (its d: the rows' residual)
    dlam = solve(-(d - rows[A] @ z + Y.T @ t2))
    dz, info = dtrtrs(L, t2 + Y @ dlam, lower=1, trans=1)
    if info != 0 or not np.isfinite(dz).all():
        return z, lam
    return z - dz, lam + dlam


def _multipliers(Y: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The solve ``rhs -> lam`` of ``(Y^T Y) lam = rhs`` for the active set's ``Y``.

    Cholesky; rows dependent to rounding (a pivot below 1e-6 of the largest, ``cond``
    beyond about 1e12, or a residual beyond 1e-8) go to :func:`_on_independent_rows`,
    whose multipliers of the implied rows are zero where Cholesky's were noise along the
    dependence.
    """
    S = Y.T @ Y
    c, info = dpotrf(S, lower=1, clean=0)
    if info == 0:
        piv = np.diagonal(c)
        if piv[piv.argmin()] < 1e-6 * piv[piv.argmax()]:
            info = -1

    independent: list[Callable[[np.ndarray], np.ndarray]] = []  # made on first need

    def solve(rhs: np.ndarray) -> np.ndarray:
        if info == 0:
            lam, bad = dpotrs(c, rhs, lower=1)
            if bad == 0 and np.isfinite(lam).all() and not _MAX(np.abs(S @ lam - rhs)) > (
                    1e-8 * max(1.0, float(_MAX(np.abs(rhs))))):
                return lam
        if not independent:  # dependent rows (degenerate): one pivoted QR for both solves
            independent.append(_on_independent_rows(Y, S))
        return independent[0](rhs)
    return solve


def _on_independent_rows(Y: np.ndarray, S: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The solve ``rhs -> lam`` of ``S lam = rhs`` (``S = Y^T Y``) on ``Y``'s independent columns.

    Independent by a pivoted QR (``|R_ii| > 1e-10 |R_00|``; LAPACK's ``dgeqp3``, which
    ``scipy.linalg.qr(pivoting=True)`` calls, without that wrapper's 60-400 us); the rest
    get zero multipliers: at a degenerate vertex those rows are implied and hold exactly
    (the search checks it), where a least-squares multiplier of the whole set missed them
    by rounding.
    """
    qr, jpvt, _, _, info = dgeqp3(Y)
    if info != 0:  # (an argument LAPACK refused: not for a finite Y)
        _, R, piv = scipy.linalg.qr(Y, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
    else:
        diag, piv = np.abs(np.diagonal(qr)), jpvt - 1
    rank = int(np.count_nonzero(diag > 1e-10 * diag[0])) if diag.size and diag[0] > 0 else 0
    keep = np.sort(piv[:rank])
    Sk = S[np.ix_(keep, keep)]
    c, ok = dpotrf(Sk, lower=1, clean=0) if rank else (None, 0)

    def solve(rhs: np.ndarray) -> np.ndarray:
        lam = np.zeros(rhs.size)
        if rank:
            lam_k, info = dpotrs(c, rhs[keep], lower=1) if ok == 0 else (None, 1)
            lam[keep] = lam_k if info == 0 else np.linalg.lstsq(Sk, rhs[keep], rcond=None)[0]
        return lam
    return solve


def signed_multipliers(terms: Terms, tol: float, z: np.ndarray, g: np.ndarray,
                       A: np.ndarray, sA: np.ndarray) -> np.ndarray | None:
    """Multipliers of the right signs on the rows ``A`` that make ``z`` stationary (NNLS).

    None when none does to ``tol`` (:func:`stationarity`; ``terms = (H, |H|, R, |R|)``).
    """
    H, _, rows, _ = terms
    cols = rows[A].T * np.where(sA == -1, -1.0, 1.0)
    free = np.nonzero(sA == 2)[0]
    M = np.hstack([cols, -cols[:, free]]) if free.size else cols
    target = -(H @ z + g)
    mu, _ = scipy.optimize.nnls(M, target)
    lam = mu[: A.size] * np.where(sA == -1, -1.0, 1.0)
    if free.size:
        lam[free] -= mu[A.size :]
    return lam if stationarity(terms, z, g, A, lam) <= tol else None


def stationarity(terms: Terms, z: np.ndarray, g: np.ndarray, A: np.ndarray,
                 lam: np.ndarray) -> float:
    """``max_i |H z + g + C_A^T lam|_i / max(1, |g_i| + (|H| |z| + |C_A^T| |lam|)_i)``.

    Each equation by the size of its own terms (inf when not finite).  A scale common to
    all, such as ``max |g|``, is set by the largest terms (the soft limits' weights, 5e3)
    and passed residuals of 5e-6 in the equations of the moves, whose terms are of order
    1e-4: plans 3e-5 off in a flat direction.  ``terms = (H, |H|, R, |R|)``, the check's
    (built at set-up).
    """
    H, absH, rows, absR = terms
    grad = H @ z + g + rows[A].T @ lam
    if not np.isfinite(grad).all():
        return float("inf")
    scale = np.abs(g) + absH @ np.abs(z) + absR[A].T @ np.abs(lam)
    np.maximum(scale, 1.0, out=scale)
    return float(_MAX(np.abs(grad) / scale, initial=0.0))


def verify_point(check: ActiveSetCheck, x: np.ndarray, g: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, slo: np.ndarray, shi: np.ndarray) -> Verdict | None:
    """The solver's point itself, when it satisfies the KKT conditions to ``tol``.

    The multipliers of the right signs come from NNLS on its active rows.  The last
    resort for an ill-conditioned active set, whose refinement loses more than the
    solver had.
    """
    r = check.rows @ x
    primal = max(float(((r - hi) / shi).max(initial=0.0)),
                 float(((lo - r) / slo).max(initial=0.0)), 0.0)
    if primal > check.tol:
        return None
    at_hi = hi - r <= check.active_tol * shi
    at_lo = r - lo <= check.active_tol * slo
    side = np.where(lo == hi, 2, np.where(at_hi, 1, np.where(at_lo, -1, 0)))
    A = np.nonzero(side)[0]
    lam = (signed_multipliers(check._terms, check.tol, x, g, A, side[A])
           if A.size else np.zeros(0))
    if lam is None:
        return None
    stat = stationarity(check._terms, x, g, A, lam)
    if stat > check.tol:
        return None
    # complementarity: a row with a multiplier is on its bound within tol (without
    # it, qpsolvers:clarabel's point 2.3e-9 inside a rate limit, multiplier -0.18
    # there, was accepted 5.8e-7 from the optimum, its objective 2.7e-9 above)
    sA = side[A]
    off = np.where(sA == -1, (r - lo)[A] / slo[A], (hi - r)[A] / shi[A])
    if not (np.abs(np.where((lam != 0) & (sA != 2), off, 0.0)) <= check.tol).all():
        return None
    return Verdict(x.copy(), True, "", primal, 0.0, stat, -1, A.size, 0.0, A - check.nb, lam)
