"""The step's QP data formed the long way: a test oracle for the folded per-step path.

The controller never forms the free response ``f`` or the right-hand side ``b`` on its
step's path: :class:`~ofmpc.problem.StepWorkspace` and :mod:`ofmpc.fastpath` use maps
folded at set-up.  These functions form them as the paper writes them (eq. (19)-(31)),
from the predictor's maps and the constant problem data, so that tests (and the bench's
reference moves) can check the folded path against them.  They allocate freely; they
are not for a real-time loop.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["fast_path_margin", "free_response", "lstsq_plan", "qp_vectors", "rhs"]


def free_response(data: Any, h: np.ndarray) -> np.ndarray:
    """``f = M h_k`` (eq. (19)-(22))."""
    return data.predictor.M @ h  # type: ignore[no-any-return]


def rhs(data: Any, f: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``b = [Qy (w - f)_w; 0]`` (eq. (30)); ``w`` constant ``(ny,)`` or the weighted preview."""
    ny = data.predictor.ny
    rows = data.rows
    wt = np.tile(w, data.n_top // ny) if w.shape[0] == ny else w
    return np.concatenate([data.Qy_bar @ (wt - f[rows]), np.zeros(data.A_v.shape[0] - data.n_top)])


def qp_vectors(data: Any, h: np.ndarray, w: np.ndarray,
               u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(g, l, u)`` of this step's QP, formed: ``g_v = -A_v^T b``, the rows' bounds.

    ``g``'s slack part is ``soft_weight / 2``; the hard rows' bounds are ``l0 - O u_{k-1}``,
    the output rows' ``l0 - f_r``.
    """
    f = free_response(data, h)
    b = rhs(data, f, w)
    g = data.g0.copy()
    g[: data.nv] = -(data.A_v.T @ b)
    shift = np.concatenate([data.row_O @ u_prev, f[data.f_idx]])
    return g, data.l0 - shift[: data.l0.size], data.u0 - shift[: data.u0.size]


def lstsq_plan(data: Any, h: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The unconstrained plan by a plain least squares of ``A_v v = b`` (numpy's lstsq)."""
    b = rhs(data, free_response(data, h), w)
    return np.linalg.lstsq(data.A_v, b, rcond=None)[0]


def fast_path_margin(mpc: Any, info: Any) -> float:
    """How far the exact unconstrained plan of ``info``'s step is from missing a limit.

    ``max((W v + E h - c) / max(1, |c|))`` over the fast-path rows of ``mpc.fastpath``,
    with ``v`` the plain least-squares plan (:func:`lstsq_plan`) of the step's data: at
    most 0 where the fast path's plan meets every limit, positive where it misses one
    (``-inf`` without rows).  Two runs whose plans agree to rounding may take different
    paths only where this is within rounding of 0.
    """
    fp = mpc.fastpath
    if not fp.c.size:
        return -np.inf
    h = info.history
    v = lstsq_plan(info.data, h, info.reference)
    return float(np.max((fp.W @ v + fp.E @ h - fp.c) / np.maximum(1.0, np.abs(fp.c))))
