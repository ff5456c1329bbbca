"""Linear analysis of a controller in closed loop with an ARX plant.

Without active limits the controller's first move is a linear function of the step's
data (eq. (30)-(32)): ``u_k = F_h h_k + F_w w``, where ``h_k`` is the history vector
(layout of :class:`~ofmpc.Predictor`).  :func:`linear_law` measures ``F_h`` and ``F_w``
by probing the controller itself through its public API (``state``/``restore``/``step``),
so it describes what the code does, not what the paper says it should do.
:func:`closed_loop_matrix` closes that law around an ARX plant.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..models import ARXModel
from ._runs import rebuild

__all__ = [
    "closed_loop_matrix",
    "closed_loop_poles",
    "closed_loop_radius",
    "linear_law",
    "steady_state_input",
]


def linear_law(mpc: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(F_h, F_w)`` with ``u_k = F_h h_k + F_w w`` for the controller without its limits.

    A controller with limits is probed through an unconstrained twin (same model, horizons,
    weights and form).  The controller's own state is restored afterwards.
    """
    twin = mpc if getattr(mpc, "limits", None) is None else rebuild(mpc, limits=None, solver="qr")
    pred = twin.predictor
    n, ny, nu, size = pred.n, pred.ny, pred.nu, pred.history_size
    saved = twin.state()
    o = (n + 1) * ny

    def probe(h: np.ndarray, w: np.ndarray) -> np.ndarray:
        # committed history h_{k-1} whose shift by the measurement y_k = h[:ny] gives h
        committed = np.concatenate([h[ny:o], np.zeros(ny), h[o:]])
        twin.restore({**saved, "history": committed, "primed": True, "plan": None, "k": 0})
        return np.asarray(twin.step(h[:ny].copy(), w), dtype=float)

    try:
        zero_w = np.zeros(ny)
        base = probe(np.zeros(size), zero_w)
        F_h = np.column_stack([probe(e, zero_w) - base for e in np.eye(size)])
        F_w = np.column_stack([probe(np.zeros(size), e) - base for e in np.eye(ny)])
    finally:
        twin.restore(saved)
    if np.any(base != 0.0):
        raise AssertionError(f"linear_law: the controller is not linear: u = {base} at rest at 0")
    return F_h.reshape(nu, size), F_w.reshape(nu, ny)


def closed_loop_matrix(mpc: Any, plant: ARXModel) -> np.ndarray:
    """The transition matrix of the unconstrained controller in closed loop with ``plant``.

    The joint state is ``X_k = [y_k, ..., y_{k-Ly+1}, u_{k-1}, ..., u_{k-Lu}]`` with
    ``Ly = max(n + 1, n_p)`` and ``Lu = max(n, n_p - 1)`` (``n``: the controller model's
    order, ``n_p``: the plant's), with the reference at zero.
    """
    if not isinstance(plant, ARXModel):
        raise TypeError(f"plant: expected an ofmpc.ARXModel, found {type(plant).__name__}")
    pred = mpc.predictor
    n, ny, nu = pred.n, pred.ny, pred.nu
    if (plant.ny, plant.nu) != (ny, nu):
        raise ValueError(
            f"plant: expected {ny} outputs and {nu} inputs, found {plant.ny}, {plant.nu}"
        )
    if pred.history_size != (n + 1) * ny + n * nu:  # a history with filter states (T)
        return _closed_loop_with_law(mpc, plant)
    F_h, _ = linear_law(mpc)
    n_p = plant.n
    Ly, Lu = max(n + 1, n_p), max(n, n_p - 1)
    size = Ly * ny + Lu * nu
    Ap, Bp = plant.A, plant.B

    def advance(X: np.ndarray) -> np.ndarray:
        Y = X[: Ly * ny].reshape(Ly, ny)
        U = X[Ly * ny :].reshape(Lu, nu)
        h = np.concatenate([Y[: n + 1].ravel(), U[:n].ravel()])
        u = F_h @ h
        past_u = np.vstack([u[None], U])  # u_k, u_{k-1}, ...
        y_next = sum(Bp[i] @ past_u[i] - Ap[i] @ Y[i] for i in range(n_p))
        return np.concatenate([y_next, Y[:-1].ravel(), u, U[:-1].ravel()])

    return np.column_stack([advance(e) for e in np.eye(size)])


def _closed_loop_with_law(mpc: Any, plant: ARXModel) -> np.ndarray:
    """:func:`closed_loop_matrix` for any history layout, from the exported LTI law.

    The law is :func:`ofmpc.lti.law_matrices`: state ``[y_k.., u_{k-1}.., c_k]`` with ``c_k``
    the controller's committed history (its filter states included).
    """
    from ..lti import law_matrices

    if getattr(mpc, "limits", None) is not None:
        mpc = rebuild(mpc, limits=None, solver="qr")
    Ac, Bc, Cc, Dc = law_matrices(mpc)
    ny, nu, n_p = mpc.ny, mpc.nu, plant.n
    Ly, Lu, H = max(n_p, 1), max(n_p - 1, 0), Ac.shape[0]
    By, Dy = Bc[:, ny : 2 * ny], Dc[:, ny : 2 * ny]  # the y inputs (v, if any, is zero)
    Ap, Bp = plant.A, plant.B

    def advance(X: np.ndarray) -> np.ndarray:
        Y = X[: Ly * ny].reshape(Ly, ny)
        U = X[Ly * ny : Ly * ny + Lu * nu].reshape(Lu, nu)
        c = X[Ly * ny + Lu * nu :]
        u = Cc @ c + Dy @ Y[0]
        past_u = np.vstack([u[None], U])  # u_k, u_{k-1}, ...
        y_next = sum(Bp[i] @ past_u[i] - Ap[i] @ Y[i] for i in range(n_p))
        return np.concatenate([y_next, Y[:-1].ravel(), past_u[:Lu].ravel(), Ac @ c + By @ Y[0]])

    return np.column_stack([advance(e) for e in np.eye(Ly * ny + Lu * nu + H)])


def closed_loop_poles(mpc: Any, plant: ARXModel) -> np.ndarray:
    """Eigenvalues of :func:`closed_loop_matrix`, largest modulus first."""
    lam = np.linalg.eigvals(closed_loop_matrix(mpc, plant))
    return lam[np.argsort(-np.abs(lam), kind="stable")]


def closed_loop_radius(mpc: Any, plant: ARXModel, tol: float = 1e-7) -> float:
    """Spectral radius of the closed loop, not counting the input's free directions.

    An incremental controller of an over-actuated plant (``nu > ny``) leaves ``nu - ny``
    closed-loop eigenvalues at exactly 1: any input in the null space of the plant's
    steady-state gain is an equilibrium.  Those are removed (when they are within ``tol``
    of 1) before the radius is taken; anything else at or beyond 1 counts.
    """
    lam = closed_loop_poles(mpc, plant)
    free = max(mpc.nu - mpc.ny, 0) if mpc.form == "incremental" else 0
    if free:
        near_one = np.argsort(np.abs(lam - 1.0), kind="stable")[:free]
        keep = np.ones(lam.size, dtype=bool)
        keep[near_one[np.abs(lam[near_one] - 1.0) < tol]] = False
        lam = lam[keep]
    return float(np.max(np.abs(lam))) if lam.size else 0.0


def steady_state_input(
    plant: Any,
    w: Any,
    input_disturbance: Any = 0.0,
    output_disturbance: Any = 0.0,
) -> np.ndarray:
    """The least-norm input ``u`` with ``K_p (u + d_in) + d_out = w`` at rest.

    ``K_p`` is the plant's steady-state gain (full row rank for a square or over-actuated
    plant, so the equation has solutions).
    """
    K = np.asarray(plant.dcgain(), dtype=float)
    ny, nu = K.shape
    w = np.broadcast_to(np.asarray(w, dtype=float), (ny,))
    d_in = np.broadcast_to(np.asarray(input_disturbance, dtype=float), (nu,))
    d_out = np.broadcast_to(np.asarray(output_disturbance, dtype=float), (ny,))
    return np.linalg.pinv(K) @ (w - d_out - K @ d_in)
