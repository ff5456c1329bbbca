"""Checks shared by the QP backends: the set-up's matrices and each step's vectors.

Solvers misbehave on bad data rather than refuse it (SOLVERS.md), so the data are
checked here, once at set-up and cheaply per step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import IllPosedProblemError, InfeasibleLimitsError, NonFiniteError

if TYPE_CHECKING:
    from .base import QPData

#: Bounds of this magnitude or more count as infinite (Clarabel fails on 1e19 and more).
INFINITE_BOUND = 1e19

#: ``H`` is refused as indefinite when its smallest eigenvalue is below
#: ``-PSD_TOL * max(1, largest eigenvalue)``; rounding in forming ``H`` is ~1e-16 of that.
PSD_TOL = 1e-9

#: Above this size the eigenvalue check of a sparse ``H`` uses ``eigsh`` instead of a
#: dense decomposition.
_DENSE_CHECK_MAX = 3000


def step_data_error(n: int, m: int, g: Any, l: Any, u: Any, lb: Any, ub: Any) -> str:  # noqa: E741
    """Why a step's vectors must not reach a solver; ``""`` when they may.

    Solvers misbehave on such data rather than refuse it: with NaN in ``g`` OSQP ran to
    its iteration limit, ProxSuite for 52 s and DAQP reported "optimal" with x = NaN;
    OSQP silently drops a whole update with ``l > u`` and solves the old data, and reads
    vectors of the wrong length without complaint.  Checked here, in about 4 us: the
    shapes, ``g`` finite, ``l <= u`` and ``lb <= ub`` (which also rejects a NaN bound).
    """
    for vec, size, label in ((g, n, "g"), (l, m, "l"), (u, m, "u"), (lb, n, "lb"), (ub, n, "ub")):
        if np.shape(vec) != (size,):
            return f"{label}: expected shape {(size,)}, found {np.shape(vec)}"
    if np.isfinite(g).all() and np.less_equal(l, u).all() and np.less_equal(lb, ub).all():
        return ""
    return _explain(g, l, u, lb, ub)


def _explain(g: Any, l: Any, u: Any, lb: Any, ub: Any) -> str:  # noqa: E741
    g = np.asarray(g, dtype=float)
    if not np.isfinite(g).all():
        return f"g is not finite at index {int(np.flatnonzero(~np.isfinite(g))[0])}"
    for lo, hi, names in ((l, u, ("l", "u")), (lb, ub, ("lb", "ub"))):
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        for vec, label in ((lo, names[0]), (hi, names[1])):
            if np.isnan(vec).any():
                return f"{label} contains NaN at index {int(np.flatnonzero(np.isnan(vec))[0])}"
        bad = np.flatnonzero(~(lo <= hi))
        if bad.size:
            i = int(bad[0])
            return f"{names[0]} > {names[1]} at index {i} ({lo[i]:.6g} > {hi[i]:.6g})"
    return "invalid step data"


def describe(exc: Exception, limit: int = 300) -> str:
    """``"Type: message"`` of a solver's exception, cut to ``limit`` characters."""
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def symmetrised(H: Any) -> np.ndarray | sp.csc_matrix:
    """``(H + H^T) / 2``: a dense array, or CSC when ``H`` is sparse."""
    if sp.issparse(H):
        H = sp.csc_matrix(H, dtype=float)
        return sp.csc_matrix(0.5 * (H + H.T))
    H = np.asarray(H, dtype=float)
    return 0.5 * (H + H.T)


def _finite(M: Any) -> bool:
    return bool(np.isfinite(M.data).all() if sp.issparse(M) else np.isfinite(M).all())


def hessian_eigenvalues(H: Any) -> tuple[float, float] | None:
    """``None`` when ``H`` (symmetric) is positive definite, else its extreme eigenvalues.

    Positive definite means that the Cholesky factorisation succeeds; otherwise the
    smallest and largest eigenvalues are returned.
    """
    dense = H.toarray() if sp.issparse(H) and H.shape[0] <= _DENSE_CHECK_MAX else H
    if sp.issparse(dense):
        from scipy.sparse.linalg import eigsh

        lo = float(eigsh(dense, k=1, which="SA", return_eigenvectors=False)[0])
        hi = float(eigsh(dense, k=1, which="LA", return_eigenvectors=False)[0])
        return None if lo > 0 else (lo, hi)
    if dense.shape[0] == 0:
        return None
    try:
        np.linalg.cholesky(dense)
        return None
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(dense)
        return float(eig[0]), float(eig[-1])


def checked_data(qp: QPData, who: str, *, semidefinite: bool = True,
                 sparse: bool = False) -> tuple[Any, Any]:
    """Validate the constant data of ``qp``; return ``(H, C)`` as the backend takes them.

    ``H`` is symmetrised once (solvers read an asymmetric ``H`` differently: upper
    triangle or whole).  It must be positive semidefinite: OSQP, ProxSuite and Clarabel
    missed an eigenvalue of -1e-3, so the eigenvalues are checked here (a Cholesky
    factorisation first; the eigenvalues only when it fails), and a smallest eigenvalue
    below ``-PSD_TOL * max(1, largest)`` is refused.  A singular ``H`` is refused too
    when ``semidefinite`` is False (the backend cannot take one).  ``C`` must be finite
    and the first step's vectors valid, with infinities of the right sign only (``l, lb``
    never ``+inf``, ``u, ub`` never ``-inf``).  With ``sparse`` a ``scipy.sparse`` input
    stays sparse (CSC); otherwise both matrices are dense arrays.

    Raises
    ------
    NonFiniteError, IllPosedProblemError, InfeasibleLimitsError
    """
    H, C = qp.H, qp.C
    if not (_finite(H) and _finite(C)):
        raise NonFiniteError(f"{who}: H and C must be finite")
    H = symmetrised(H)
    eig = hessian_eigenvalues(H)
    if eig is not None:
        lo, hi = eig
        if lo < -PSD_TOL * max(1.0, hi):
            raise IllPosedProblemError(
                f"{who}: the Hessian H is not positive semidefinite (smallest eigenvalue "
                f"{lo:.3g}, largest {hi:.3g})")
        if not semidefinite:
            raise IllPosedProblemError(
                f"{who}: the Hessian H is singular (positive semidefinite, smallest "
                f"eigenvalue {lo:.3g}) and {who} needs a positive definite one; use "
                "clarabel, daqp, osqp or proxsuite")
    why = step_data_error(qp.n, qp.m, qp.g, qp.l, qp.u, qp.lb, qp.ub)
    if why:
        nonfinite = not np.isfinite(qp.g).all() or any(
            np.isnan(vec).any() for vec in (qp.l, qp.u, qp.lb, qp.ub))
        cls = NonFiniteError if nonfinite else InfeasibleLimitsError
        raise cls(f"{who}: set-up data: {why}")
    for vec, label, wrong in ((qp.l, "l", np.inf), (qp.lb, "lb", np.inf),
                              (qp.u, "u", -np.inf), (qp.ub, "ub", -np.inf)):
        if (np.asarray(vec) == wrong).any():
            raise InfeasibleLimitsError(f"{who}: set-up data: {label} contains {wrong}")
    if sparse:
        return H, (sp.csc_matrix(C, dtype=float) if sp.issparse(C) else np.asarray(C, float))
    dense_H = sp.csc_matrix(H).toarray() if sp.issparse(H) else np.asarray(H)
    dense_C = C.toarray() if sp.issparse(C) else np.asarray(C, dtype=float)
    return np.ascontiguousarray(dense_H), np.ascontiguousarray(dense_C)


def checked_hessian(qp: QPData, who: str, semidefinite: bool = True) -> np.ndarray:
    """The dense, symmetrised ``H`` of ``qp`` after :func:`checked_data`."""
    H, _ = checked_data(qp, who, semidefinite=semidefinite)
    return np.asarray(H)
