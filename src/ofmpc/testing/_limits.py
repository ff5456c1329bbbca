"""Independent checks of limits: planned moves, excess over bounds, LP feasibility.

These re-derive what the limits mean from the public objects (the predictor's ``M`` and
``G``, :class:`~ofmpc.Limits`), not from the problem layer's rows, so that they can catch
a mistake in those rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import linprog, minimize

from ..limits import ResolvedLimits
from ..problem import first_reachable


def limited_rows(mpc: Any) -> np.ndarray:
    """``(N, ny)`` mask of the predictions an output limit applies to.

    Per limited output, the steps from :func:`ofmpc.problem.first_reachable` on (the
    documented rule: dead time and the relative-degree start of the response are left out).
    """
    pred = mpc.predictor
    G = np.asarray(pred.G)
    ny, nu = pred.ny, pred.nu
    scale = max(1.0, float(np.abs(G).max(initial=0.0)))
    y_from = mpc.problem.limits.y_from if mpc.problem.limits is not None else 0
    mask = np.zeros((pred.N, ny), dtype=bool)
    for c in range(ny):
        mask[first_reachable(G[c::ny, :nu], scale, y_from):, c] = True
    return mask


def output_excess(mpc: Any, y: np.ndarray, lim: ResolvedLimits) -> np.ndarray:
    """``(N, ny)`` excess of the predictions ``y`` over the output limits.

    On the limited rows; zero elsewhere.
    """
    exc = np.maximum(np.maximum(lim.y_min - y, y - lim.y_max), 0.0)
    return np.where(limited_rows(mpc), exc, 0.0)


def within_limited_rows(mpc: Any, y: np.ndarray, lim: ResolvedLimits) -> np.ndarray:
    """``y`` with the rows no limit applies to moved inside the limits.

    For :func:`first_excess`.
    """
    return np.where(limited_rows(mpc), y, np.clip(y, lim.y_min, lim.y_max))


def planned_moves(plan: np.ndarray, u_prev: np.ndarray, form: str) -> tuple[np.ndarray, np.ndarray]:
    """``(du, u)`` over the control horizon, each ``(Nu, nu)``, for a plan of either form."""
    plan = np.asarray(plan, dtype=float)
    if form == "incremental":
        return plan, u_prev + np.cumsum(plan, axis=0)
    return np.diff(np.vstack([u_prev[None], plan]), axis=0), plan


def first_excess(value: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float) -> str:
    """``""`` when ``lo <= value <= hi`` row-wise, else the worst excess described.

    The tolerance is ``tol * max(1, |bound|)``; the description reads
    ``"[j][c] = x > bound (by e)"``.
    """
    value = np.atleast_2d(value)
    lo_ex = np.where(np.isfinite(lo), lo - value - tol * np.maximum(1.0, np.abs(lo)), -np.inf)
    hi_ex = np.where(np.isfinite(hi), value - hi - tol * np.maximum(1.0, np.abs(hi)), -np.inf)
    bad = np.isnan(value)
    if not (np.any(lo_ex > 0) or np.any(hi_ex > 0) or np.any(bad)):
        return ""
    if np.any(bad):
        j, c = np.argwhere(bad)[0]
        return f"[{j}][{c}] = nan"
    worst_lo, worst_hi = lo_ex.max(), hi_ex.max()
    if worst_lo >= worst_hi:
        j, c = np.unravel_index(int(np.argmax(lo_ex)), lo_ex.shape)
        return (
            f"[{j}][{c}] = {float(value[j, c])!r} < {float(lo[c])!r} (by {lo[c] - value[j, c]:.3g})"
        )
    j, c = np.unravel_index(int(np.argmax(hi_ex)), hi_ex.shape)
    return f"[{j}][{c}] = {float(value[j, c])!r} > {float(hi[c])!r} (by {value[j, c] - hi[c]:.3g})"


def _rows(T: np.ndarray, offset: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """``lo <= T v + offset <= hi`` as ``A_ub v <= b_ub`` (finite bounds only)."""
    A, b = [], []
    up, dn = np.isfinite(hi), np.isfinite(lo)
    if np.any(up):
        A.append(T[up])
        b.append(hi[up] - offset[up])
    if np.any(dn):
        A.append(-T[dn])
        b.append(offset[dn] - lo[dn])
    return A, b


def _constraints(mpc: Any, history: np.ndarray, u_prev: np.ndarray, lim: ResolvedLimits):
    """Every limit of the step as ``A v <= b`` plus box bounds on the plan ``v``.

    The soft output limits are taken as hard rows.
    """
    pred = mpc.predictor
    N, Nu, nu = pred.N, pred.Nu, pred.nu
    nv = Nu * nu
    lower = np.kron(np.tril(np.ones((Nu, Nu))), np.eye(nu))
    diff = np.eye(nv) - np.eye(nv, k=-nu)
    first = np.zeros(nv)
    first[:nu] = u_prev
    du_lo, du_hi = np.tile(lim.du_min, Nu), np.tile(lim.du_max, Nu)
    u_lo, u_hi = np.tile(lim.u_min, Nu), np.tile(lim.u_max, Nu)
    if pred.form == "incremental":
        box_lo, box_hi = du_lo, du_hi
        A, b = _rows(lower, np.tile(u_prev, Nu), u_lo, u_hi)
    else:
        box_lo, box_hi = u_lo, u_hi
        A, b = _rows(diff, -first, du_lo, du_hi)
    mask = limited_rows(mpc).ravel()
    inf = np.full(mask.size, np.inf)
    Ay, by = _rows(
        np.asarray(pred.G), pred.M @ history, np.where(mask, np.tile(lim.y_min, N), -inf),
        np.where(mask, np.tile(lim.y_max, N), inf),
    )
    A, b = A + Ay, b + by
    bounds = [
        (None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
        for lo, hi in zip(box_lo, box_hi, strict=True)
    ]
    A_ub = np.vstack(A) if A else np.zeros((0, nv))
    b_ub = np.concatenate(b) if b else np.zeros(0)
    return A_ub, b_ub, bounds


def _tracking(mpc: Any, history: np.ndarray, reference: np.ndarray):
    """The cost of eq. (25) as ``(L, r)`` with ``J(v) = ||L v - r||^2``.

    ``J(v) = ||Qy (w - f - G v)||^2 + ||Qu v||^2`` on the weighted rows.
    """
    P, pred = mpc.problem, mpc.predictor
    rows = P.rows
    w = np.asarray(reference, dtype=float)
    if w.size == pred.ny:
        w = np.tile(w, (rows.stop - rows.start) // pred.ny)
    f = (pred.M @ history)[rows]
    L = np.vstack([P.Qy_bar @ np.asarray(pred.G)[rows], P.Qu_bar])
    r = np.concatenate([P.Qy_bar @ (w - f), np.zeros(P.Qu_bar.shape[0])])
    return L, r


def soft_limit_excuse(
    mpc: Any, info: Any, u_prev: np.ndarray, lim: ResolvedLimits
) -> tuple[bool, str]:
    """Whether a violation of the soft output limits by the step's plan is justified.

    ``(True, why)`` when no plan meets every limit (an LP), or when the best plan that does
    (a QP, SLSQP) costs more than the step's plan *with its penalty*: the exact penalty
    ``soft_weight * s + s^2`` then prefers the violation (``soft_weight`` below the
    multiplier of that step).  ``(False, why)`` when a plan within every limit would have
    been cheaper even for the penalised objective: the plan is not the QP's optimum.
    """
    A_ub, b_ub, bounds = _constraints(mpc, info.history, u_prev, lim)
    nv = A_ub.shape[1]
    lp = linprog(np.zeros(nv), A_ub=A_ub if A_ub.size else None,
                 b_ub=b_ub if b_ub.size else None, bounds=bounds, method="highs")  # fmt: skip
    if lp.status != 0:
        return True, "no plan meets every limit"
    L, r = _tracking(mpc, info.history, info.reference)

    def J(v: np.ndarray) -> float:
        e = L @ v - r
        return float(e @ e)

    res = minimize(
        J,
        lp.x,
        jac=lambda v: 2.0 * L.T @ (L @ v - r),
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "ineq", "fun": lambda v: b_ub - A_ub @ v, "jac": lambda v: -A_ub}]
        if A_ub.size
        else [],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    v_h = res.x if res.success and np.all(A_ub @ res.x <= b_ub + 1e-9) else lp.x
    J_h = J(v_h)
    v = np.asarray(info.plan, dtype=float).ravel()
    y = np.asarray(info.y_pred, dtype=float)
    s = output_excess(mpc, y, lim).ravel()
    J_plan = J(v) + float(s @ s + lim.soft_weight * s.sum())
    why = (
        f"penalised objective of the plan {J_plan!r}, best plan within every limit "
        f"{J_h!r} (soft_weight {lim.soft_weight})"
    )
    return J_plan <= J_h + 1e-6 * max(1.0, abs(J_h)), why


def _dc_gain(plant: Any) -> np.ndarray | None:
    if hasattr(plant, "dcgain") and hasattr(plant, "A") and hasattr(plant, "B"):
        return np.atleast_2d(np.asarray(plant.dcgain(), dtype=float))
    try:
        import control
    except ImportError:  # pragma: no cover - control is a dependency
        return None
    if isinstance(plant, (control.StateSpace, control.TransferFunction)):
        return np.atleast_2d(np.asarray(control.dcgain(plant), dtype=float))
    return None


def _gains(plant: Any, nu: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The plant's steady-state gains of ``u`` and of its measured disturbance ``v``.

    An ARX model's ``dcgain`` and ``disturbance_dcgain``; a system with more than ``nu``
    inputs has its disturbance inputs last (as :func:`ofmpc.simulate` by default).
    """
    K = _dc_gain(plant)
    if K is None:
        return None, None
    if callable(getattr(plant, "disturbance_dcgain", None)) and getattr(plant, "nd", None):
        return K, np.atleast_2d(np.asarray(plant.disturbance_dcgain(), dtype=float))
    if K.shape[1] > nu:
        return K[:, :nu], K[:, nu:]
    return K, None


def steady_state_allowed(
    mpc: Any,
    plant: Any,
    w: Any,
    input_disturbance: Any = 0.0,
    output_disturbance: Any = 0.0,
    margin: float = 1e-6,
    *,
    measured_disturbance: Any = None,
) -> bool:
    """Whether the controller's limits allow the steady state of ``plant`` at ``w``.

    Some input ``u`` with ``K_p (u + d_in) + K_v v + d_out = w`` must lie within the
    amplitude limits (by ``margin``), and ``w`` within the soft output limits.  ``K_v v``
    is the steady effect of a constant measured disturbance ``v`` (``None``: zero) on a
    plant with disturbance inputs.  ``True`` without limits; for a plant whose gain is
    unknown only the output limits are checked.
    """
    if mpc.limits is None:
        return True
    lim = mpc.limits.resolve(mpc.nu, mpc.ny)
    ny, nu = mpc.ny, mpc.nu
    w = np.broadcast_to(np.asarray(w, dtype=float), (ny,))
    d_in = np.broadcast_to(np.asarray(input_disturbance, dtype=float), (nu,))
    d_out = np.broadcast_to(np.asarray(output_disturbance, dtype=float), (ny,))
    if np.any(w < lim.y_min) or np.any(w > lim.y_max):
        return False
    K, Kv = _gains(plant, nu)
    if K is None:
        return True
    if Kv is not None and measured_disturbance is not None:
        v = np.broadcast_to(np.asarray(measured_disturbance, dtype=float), (Kv.shape[1],))
        d_out = d_out + Kv @ v
    lo = np.where(np.isfinite(lim.u_min), lim.u_min + margin, -np.inf)
    hi = np.where(np.isfinite(lim.u_max), lim.u_max - margin, np.inf)
    if np.any(lo > hi):
        return False
    res = linprog(
        np.zeros(nu),
        A_eq=K,
        b_eq=w - d_out - K @ d_in,
        bounds=[
            (None if not np.isfinite(a) else a, None if not np.isfinite(c) else c)
            for a, c in zip(lo, hi, strict=True)
        ],
        method="highs",
    )
    return bool(res.status == 0)
