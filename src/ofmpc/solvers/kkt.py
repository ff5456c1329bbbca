r"""The layer's own judgement of a solve: KKT residuals, dual estimates, Farkas certificates.

For the QP of :mod:`ofmpc.solvers.base`,

.. math::

    \min_z \tfrac12 z^T H z + g^T z \quad \text{s.t.} \quad
    l \le C z \le u, \qquad lb \le z \le ub,

the sign convention of the duals, one for every backend, is

.. math::

    H z + g + C^T y + y_{box} = 0, \qquad
    y_i \ge 0 \text{ where } (Cz)_i = u_i, \quad y_i \le 0 \text{ where } (Cz)_i = l_i

(the same for ``y_box`` on ``lb, ub``; an equality row ``l_i = u_i`` takes either sign).
Writing :math:`\sigma(y) = u^T y^+ + l^T y^- + ub^T y_{box}^+ + lb^T y_{box}^-` (``y^+``,
``y^-`` the positive and negative parts) for the support function of the bounds, the
residuals computed here are

* primal: :math:`\max(0, l - Cz, Cz - u, lb - z, z - ub)` (infinity norm);
* dual: :math:`\|H z + g + C^T y + y_{box}\|_\infty`;
* duality gap: :math:`|z^T H z + g^T z + \sigma(y)|` (primal minus dual objective; at a
  feasible, stationary point it is the complementarity :math:`\sum y^+(u - Cz) +
  |y^-|(Cz - l)`).

A dual on an infinite side (``y_i > 0`` with ``u_i = inf``) is not dual feasible: it is
dropped before the residuals are formed, so it shows in the dual residual.  Each residual
is judged relative to the size of its terms, as OSQP judges its own
(:meth:`Residuals.within`).

A certificate of primal infeasibility is a ``(y, y_box)`` with ``C^T y + y_box = 0`` and
:math:`\sigma(y) < 0`: every feasible ``z`` would give :math:`0 = y^T C z + y_{box}^T z
\le \sigma(y)`.  :func:`certificate_error` checks one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: The one accuracy the layer states: a solve is optimal when each residual is at most
#: ``ACCURACY * (1 + scale)`` (see :meth:`Residuals.within`).  Every backend's default
#: tolerances are set so that its OPTIMAL answers meet it (tests/test_solver_kkt.py).
ACCURACY = 1e-6

#: Relative tolerance of a Farkas certificate (:func:`certificate_error`).
CERTIFICATE_TOL = 1e-6


@dataclass(frozen=True)
class Residuals:
    """KKT residuals of a point and its duals, computed by the layer (module docstring).

    Attributes
    ----------
    primal, dual, gap
        The primal residual (largest bound violation), the dual residual (stationarity)
        and the duality gap, absolute.
    primal_scale, dual_scale, gap_scale
        The size of the terms each is made of: ``max(|Cz|, |z|)``, ``max(|Hz|, |g|,
        |C^T y|, |y_box|)``, ``max(|z^T H z|, |g^T z|, |sigma(y)|)``.
    duals
        ``"solver"`` when the solver's duals were used, ``"estimated"`` when the layer
        fitted them on the active set of ``z`` (:func:`estimate_duals`), ``"none"`` when
        there are no constraints.
    """

    primal: float
    dual: float
    gap: float
    primal_scale: float
    dual_scale: float
    gap_scale: float
    duals: str

    def within(self, eps: float = ACCURACY) -> bool:
        """Each residual at most ``eps * (1 + its scale)``."""
        return (self.primal <= eps * (1.0 + self.primal_scale)
                and self.dual <= eps * (1.0 + self.dual_scale)
                and self.gap <= eps * (1.0 + self.gap_scale))

    def worst(self) -> float:
        """The largest of the three residuals relative to ``1 + scale``."""
        return max(self.primal / (1.0 + self.primal_scale),
                   self.dual / (1.0 + self.dual_scale),
                   self.gap / (1.0 + self.gap_scale))


class StepData:
    """What a :class:`~ofmpc.solvers.base.Solution` needs to be judged later.

    ``H`` and ``C`` are the set-up's matrices (kept by reference: they are constant);
    the step's vectors are copied once, into one array, so that a caller reusing its
    buffers cannot change the verdict.
    """

    __slots__ = ("H", "C", "owner", "vec", "n", "m")

    def __init__(self, H: Any, C: Any, g: Any, l: Any, u: Any, lb: Any, ub: Any,  # noqa: E741
                 *, owner: object = None) -> None:
        self.H, self.C, self.owner = H, C, owner
        self.n, self.m = int(np.shape(g)[0]), int(np.shape(l)[0])
        # [g; lo; hi] with lo = [l; lb], hi = [u; ub]: the stacked rows [C; I]
        self.vec = np.concatenate((g, l, lb, u, ub)).astype(float, copy=False)

    def split(self) -> tuple[np.ndarray, ...]:
        """``(g, l, u, lb, ub)``."""
        n, m, v = self.n, self.m, self.vec
        k = n + m
        return v[:n], v[n:k], v[k + n:k + n + m], v[k:k + n], v[k + n + m:]

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(g, lo, hi)`` with ``lo = [l; lb]``, ``hi = [u; ub]``."""
        n, k, v = self.n, self.n + self.m, self.vec
        return v[:n], v[n:n + k], v[n + k:]


def _parts(y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float]:
    """``y`` with its components on infinite sides dropped, and its support ``sigma``."""
    pos = (y > 0) & np.isfinite(hi)
    neg = (y < 0) & np.isfinite(lo)
    kept = np.where(pos | neg, y, 0.0)
    sigma = float(hi[pos] @ y[pos] + lo[neg] @ y[neg])
    return kept, sigma


def residuals(data: StepData, x: np.ndarray, y: np.ndarray | None,
              y_box: np.ndarray | None) -> Residuals:
    """The KKT residuals of ``x`` with duals ``(y, y_box)`` (estimated when ``None``).

    Written on the stacked rows ``[C; I]`` with few numpy calls (each costs ~1 us here):
    about 15 us for a few dozen variables, paid only when asked for.  Non-finite duals
    give NaN residuals, which no accuracy accepts.
    """
    g, lo, hi = data.stacked()
    H, C, m, n = data.H, data.C, data.m, data.n
    if n == 0:
        return Residuals(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, "none")
    Cx = C @ x
    source = "solver"
    if y is None or y_box is None:
        y, y_box = estimate_duals(data, x, Cx)
        source = "estimated" if np.isfinite(lo).any() or np.isfinite(hi).any() else "none"
    Ax = np.concatenate((Cx, x))
    w = np.concatenate((y, y_box))
    pos = (w > 0) & (hi < np.inf)
    neg = (w < 0) & (lo > -np.inf)
    w = w * (pos | neg)  # duals on infinite sides dropped
    sigma = float(np.where(pos, hi, np.where(neg, lo, 0.0)) @ w)
    Hx = H @ x
    Cty = C.T @ w[:m]
    yb = w[m:]
    stat = Hx + g + Cty + yb
    k = n + m
    primal = max(0.0, float(_max(np.concatenate((lo - Ax, Ax - hi)))))
    # |stat|, |Ax|, |Hx|, |g|, |Cty|, |yb| in one reduction
    big = abs(np.concatenate((stat, Ax, Hx, g, Cty, yb)))
    dual, a_x, h_x, g_n, c_y, y_n = _maxat(big, (0, n, n + k, 2 * n + k, 3 * n + k,
                                                 4 * n + k)).tolist()
    xHx, gx = float(x @ Hx), float(g @ x)
    return Residuals(
        primal=primal,
        dual=dual,
        gap=abs(xHx + gx + sigma),
        primal_scale=a_x,
        dual_scale=max(h_x, g_n, c_y, y_n),
        gap_scale=max(abs(xHx), abs(gx), abs(sigma)),
        duals=source,
    )


_maxat = np.maximum.reduceat
_max = np.maximum.reduce


def _norm(v: np.ndarray) -> float:
    return float(_max(abs(v))) if v.size else 0.0


def estimate_duals(data: StepData, x: np.ndarray,
                   Cx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Duals for a solver that gives none: least squares on the active set of ``x``.

    A bound is taken as active when ``x`` lies within ``1e-7 (1 + |bound|)`` of it; the
    multipliers of the active rows minimise ``|H x + g + E^T w|`` (``E`` the active rows
    of ``[C; I]``), then the sign convention is imposed by dropping wrong-signed ones
    (they show in the dual residual).  Exact when ``x`` is the optimum and the active
    rows are independent; otherwise only as good as a fit.
    """
    g, l, u, lb, ub = data.split()
    H, C = data.H, data.C
    if Cx is None:
        Cx = np.asarray(C @ x).reshape(-1)
    y, y_box = np.zeros(data.m), np.zeros(data.n)
    near_rows = _active(Cx, l, u)
    near_box = _active(x, lb, ub)
    rows, cols = np.flatnonzero(near_rows != 0), np.flatnonzero(near_box != 0)
    if rows.size + cols.size == 0:
        return y, y_box
    Crows = C[rows]
    Crows = Crows.toarray() if hasattr(Crows, "toarray") else np.asarray(Crows)
    E = np.vstack([Crows, np.eye(data.n)[cols]])
    r = -(np.asarray(H @ x).reshape(-1) + g)
    w = np.linalg.lstsq(E.T, r, rcond=None)[0]
    sign = np.concatenate([near_rows[rows], near_box[cols]])
    eq = np.concatenate([l[rows] == u[rows], lb[cols] == ub[cols]])
    w = np.where(eq | (w * sign >= 0), w, 0.0)  # upper-active >= 0, lower-active <= 0
    y[rows], y_box[cols] = w[:rows.size], w[rows.size:]
    return y, y_box


def _active(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """+1 near the upper bound, -1 near the lower one (equal bounds: +1), else 0."""
    with np.errstate(invalid="ignore"):
        up = np.isfinite(hi) & (np.abs(v - hi) <= 1e-7 * (1.0 + np.abs(hi)))
        down = np.isfinite(lo) & (np.abs(v - lo) <= 1e-7 * (1.0 + np.abs(lo)))
    return np.where(up, 1, np.where(down, -1, 0))


def certificate_error(data: StepData, y: Any, y_box: Any,
                      tol: float = CERTIFICATE_TOL) -> str:
    r"""Why ``(y, y_box)`` does not prove the bounds of ``data`` infeasible; ``""`` if it does.

    Components on infinite sides are dropped.  The stationarity residual ``r = C^T y +
    y_box`` is moved onto ``y_box`` wherever the needed side of the box is finite (that
    makes the certificate exact there); the rest must be at most ``tol`` relative to
    ``|C|^T |y|``, and :math:`\sigma(y)` must be below ``-tol`` relative to the sum of
    its terms' magnitudes.
    """
    g, l, u, lb, ub = data.split()
    if y is None or y_box is None:
        return "the solver gave no certificate"
    y, y_box = np.asarray(y, dtype=float), np.asarray(y_box, dtype=float)
    if y.shape != (data.m,) or y_box.shape != (data.n,):
        return "the certificate has the wrong shape"
    if not (np.isfinite(y).all() and np.isfinite(y_box).all()):
        return "the certificate is not finite"
    y, _ = _parts(y, l, u)
    y_box, _ = _parts(y_box, lb, ub)
    C = data.C
    r = np.asarray(C.T @ y).reshape(-1) + y_box
    moved = y_box - r
    can = np.where(moved > 0, np.isfinite(ub), np.where(moved < 0, np.isfinite(lb), True))
    y_box = np.where(can, moved, y_box)
    rest = np.where(can, 0.0, r)
    absC = abs(C) if hasattr(C, "toarray") else np.abs(C)
    size = _norm(np.asarray(absC.T @ np.abs(y)).reshape(-1)) + _norm(y_box)
    if size == 0.0:
        return "the certificate is zero"
    if _norm(rest) > tol * size:
        return f"C^T y + y_box = 0 fails by {_norm(rest):.3g} (relative {_norm(rest) / size:.3g})"
    _, s_rows = _parts(y, l, u)
    _, s_box = _parts(y_box, lb, ub)
    sigma = s_rows + s_box
    terms = (float(np.abs(np.where(y > 0, u, np.where(y < 0, l, 0.0)) * y).sum())
             + float(np.abs(np.where(y_box > 0, ub, np.where(y_box < 0, lb, 0.0)) * y_box).sum()))
    if not sigma < -tol * terms:
        return f"the bounds' support is {sigma:.3g}, not negative"
    return ""
