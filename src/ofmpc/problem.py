"""Horizons, weights and limits -> the condensed least-squares / QP data (eq. (23)-(31)).

The plan ``v`` (``du`` for the incremental form, ``u`` for the positional one) and, when
soft output limits exist, one slack per limited output row form ``z = [v; s]``.

* least squares (eq. (30)): ``A_v v = b`` with ``A_v = [Qy G_w; Qu]`` and
  ``b = [Qy (w - f)_w; 0]``, ``_w`` meaning the weighted rows ``j = No+1 .. N``;
* QP: ``min 1/2 z^T H z + g^T z`` with ``H = blkdiag(A_v^T A_v, I)``,
  ``g = [-A_v^T b; soft_weight / 2]``, box bounds on ``z`` and the limit rows of
  :mod:`ofmpc._rows`.

:class:`ProblemData` is everything that depends only on the model, horizons, weights and
limits: built once, complete at construction, immutable (its arrays are read-only and its
attributes cannot be rebound).  :class:`StepWorkspace` holds one step's vectors ``g, l, u``
in preallocated buffers; the controller owns one per problem.  Per step only
:meth:`StepWorkspace.fill` runs: ``g_v = K_g [w; h]`` and the row bounds, through maps
folded at set-up (``f`` and ``b`` are never formed on the step's path).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.linalg.blas import ddot

from ._firstmove import FLOAT_INPUTS, project1
from ._rows import first_reachable, limit_rows, verification_rows
from .exceptions import ConfigurationError
from .limits import Limits, ResolvedLimits
from .predictor import Predictor
from .solvers.base import QPData
from .weights import expand_weight

__all__ = ["Problem", "ProblemData", "StepWorkspace", "first_reachable"]


class ProblemData:
    """The constant least-squares and QP data of one controller (immutable).

    Parameters
    ----------
    predictor
        The :class:`~ofmpc.Predictor` (its maps ``M`` and ``G``).
    No, Qy, Qu
        Initial-insensitivity horizon and the weights as least-squares factors
        (:class:`~ofmpc.MPC`).
    limits
        :class:`~ofmpc.Limits` or None.
    soften
        Make every output limit soft (the relaxation ladder's second rung).
    """

    predictor: Predictor
    No: int
    Qy_bar: np.ndarray
    Qu_bar: np.ndarray
    rows: slice
    n_top: int
    nv: int
    ns: int
    nz: int
    QyG_T: np.ndarray
    Qy_const: np.ndarray
    QyM: np.ndarray
    K_g: np.ndarray
    K_gw: np.ndarray
    K_gh: np.ndarray
    A_v: np.ndarray
    hard_outputs: bool
    limits: ResolvedLimits | None
    to_u: np.ndarray
    u_offset: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    C: np.ndarray
    l0: np.ndarray
    u0: np.ndarray
    row_O: np.ndarray
    row_channel: np.ndarray
    m_hard: int
    f_idx: np.ndarray
    slack_rows: np.ndarray
    H: np.ndarray
    soft_weight: float
    g0: np.ndarray
    M_soft: np.ndarray
    box_scale: float
    lims: tuple[tuple[float, float, float, float], ...] | None
    lim1: tuple[float, float, float, float] | None
    has_constraints: bool
    Z2: np.ndarray
    lu0: np.ndarray
    checks_hard: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    checks_all: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    def __init__(self, predictor: Predictor, No: int = 0, Qy: Any = 1.0, Qu: Any = 0.1,
                 limits: Limits | None = None, *, soften: bool = False) -> None:
        P = predictor
        if isinstance(No, bool) or not isinstance(No, (int, np.integer)) or not 0 <= No < P.N:
            raise ConfigurationError(
                f"No: expected an integer with 0 <= No < N = {P.N}, found {No!r}"
            )
        if limits is not None and not isinstance(limits, Limits):
            raise ConfigurationError(
                f"limits: expected ofmpc.Limits or None, found {type(limits).__name__}"
            )
        set_ = object.__setattr__
        set_(self, "predictor", P)
        self._weights(int(No), Qy, Qu)
        lim: ResolvedLimits | None = None if limits is None else limits.resolve(P.nu, P.ny)
        #: some output limits are hard rows (the relaxation ladder's first rung)
        set_(self, "hard_outputs", lim is not None and bool(lim.hard_channels.size))
        if soften and lim is not None:
            lim = lim.softened()
        set_(self, "limits", lim)
        self._structure(lim)
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(
            f"ProblemData is immutable ({name!r}): build a new controller, or use "
            "MPC.update_limits / update_options, which rebuild it"
        )

    def _weights(self, No: int, Qy: Any, Qu: Any) -> None:
        P, set_ = self.predictor, object.__setattr__
        N, Nu, ny, nu = P.N, P.Nu, P.ny, P.nu
        Nw = N - No
        Qy_bar = expand_weight(Qy, ny, Nw, "Qy")
        if not np.any(Qy_bar):
            raise ConfigurationError("Qy: all output weights are zero; nothing would be tracked")
        rows = slice(No * ny, N * ny)
        QyG = Qy_bar @ P.G[rows]
        Qy_const = Qy_bar @ np.tile(np.eye(ny), (Nw, 1))  # Qy_bar @ tile(w)
        QyM = Qy_bar @ P.M[rows]
        QyG_T = np.ascontiguousarray(QyG.T)
        for name, value in (
            ("No", No), ("Qy_bar", Qy_bar), ("Qu_bar", expand_weight(Qu, nu, Nu, "Qu")),
            ("rows", rows), ("n_top", Nw * ny), ("nv", P.nv), ("QyG_T", QyG_T),
            ("Qy_const", Qy_const), ("QyM", QyM),
            # the QP's linear term g_v = -(Qy G)^T b_top folded through the maps:
            # g_v = K_g [w; h] (constant w), K_gw w + K_gh h (a weighted preview w)
            ("K_g", np.ascontiguousarray(-QyG_T @ np.hstack([Qy_const, -QyM]))),
            ("K_gw", np.ascontiguousarray(-QyG_T @ Qy_bar)),
            ("K_gh", np.ascontiguousarray(QyG_T @ QyM)),
        ):
            set_(self, name, value)
        set_(self, "A_v", np.vstack([QyG, self.Qu_bar]))

    def _structure(self, lim: ResolvedLimits | None) -> None:
        P, set_ = self.predictor, object.__setattr__
        rows = limit_rows(P, lim)
        for name in ("to_u", "u_offset", "lb", "ub", "C", "l0", "u0", "row_O", "row_channel",
                     "m_hard", "f_idx", "slack_rows", "ns"):
            set_(self, name, getattr(rows, name))
        nv, ns = self.nv, self.ns
        nz = nv + ns
        H = np.zeros((nz, nz))
        H[:nv, :nv] = self.A_v.T @ self.A_v
        H[nv:, nv:] = np.eye(ns)
        soft_weight = 0.0 if lim is None else lim.soft_weight
        g0 = np.zeros(nz)
        g0[nv:] = 0.5 * soft_weight  # the QP's 1/2: J/2 = ... + (w/2) s + s^2/2
        box = np.abs(np.concatenate([self.lb, self.ub]))
        for name, value in (
            ("nz", nz), ("H", 0.5 * (H + H.T)), ("soft_weight", soft_weight), ("g0", g0),
            ("M_soft", np.ascontiguousarray(P.M[self.f_idx])),
            ("box_scale", float(box[box < np.inf].max(initial=0.0))),
            #: each input's (du_min, du_max, u_min, u_max) as floats, up to FLOAT_INPUTS
            #: inputs (the projection and the recovery test on floats); lim1: one input's
            ("lims", None if lim is None or P.nu > FLOAT_INPUTS else tuple(tuple(
                float(v[i]) for v in (lim.du_min, lim.du_max, lim.u_min, lim.u_max))
                for i in range(P.nu))),
            ("has_constraints", bool(self.C.shape[0] or np.isfinite(self.lb[:nv]).any()
                                     or np.isfinite(self.ub[:nv]).any())),
        ):
            set_(self, name, value)
        set_(self, "lim1", self.lims[0] if self.lims is not None and P.nu == 1 else None)
        # the row bounds of a step, [l; u] = [l0; u0] - Z2 h: the hard rows move with
        # u_{k-1} (a part of h), the output rows with f = M h (StepWorkspace.fill)
        Z = np.zeros((self.C.shape[0], P.history_size))
        Z[: self.m_hard, P.input_slice] = self.row_O
        Z[self.m_hard :] = self.M_soft
        set_(self, "Z2", np.ascontiguousarray(np.vstack([Z, Z])))
        set_(self, "lu0", np.concatenate([self.l0, self.u0]))
        for name, m in (("checks_hard", self.m_hard), ("checks_all", self.C.shape[0])):
            set_(self, name, verification_rows(self.C, self.lb, self.ub, self.l0, self.u0, m))

    # -- set-up ------------------------------------------------------------------------
    def qp_data(self) -> QPData:
        """The constant QP data for a backend's ``setup``, as writable copies.

        Solvers such as DAQP take buffers they may write; this problem's arrays are
        read-only.  ``g``, ``l``, ``u`` are those of a step at rest from zero.
        """
        return QPData(H=self.H.copy(), g=self.g0.copy(), C=self.C.copy(), l=self.l0.copy(),
                      u=self.u0.copy(), lb=self.lb.copy(), ub=self.ub.copy(),
                      A=self.A_v.copy() if self.ns == 0 else None)

    def workspace(self) -> StepWorkspace:
        """A new :class:`StepWorkspace` for this problem's per-step vectors."""
        return StepWorkspace(self)

    # -- pure functions of the constant data ---------------------------------------------
    def rhs(self, f: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The least-squares right-hand side ``b = [Qy (w - f)_w; 0]`` (eq. (30)), new.

        ``w`` is a constant reference ``(ny,)`` or the weighted preview ``((N-No) ny,)``.
        """
        b = np.zeros(self.A_v.shape[0])
        if w.shape[0] == self.predictor.ny:
            b[: self.n_top] = self.Qy_const @ w - self.Qy_bar @ f[self.rows]
        else:
            b[: self.n_top] = self.Qy_bar @ (w - f[self.rows])
        return b

    def cost(self, z: np.ndarray, b: np.ndarray) -> float:
        """MPC cost ``||A_v v - b||^2`` plus the soft-limit penalty (eq. (25))."""
        r = self.A_v @ z[: self.nv] - b
        J = float(r @ r)
        if self.ns:
            s = z[self.nv :]
            J += float(s @ s + self.soft_weight * s.sum())
        return J

    def first_move_bounds(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on the first increment ``du_k`` implied by the hard limits at ``u_prev``.

        An input beyond its range by no more than rounding (``1e-12`` relative) counts as
        at the bound: the bounds then meet at the hold (``lo = hi``) instead of crossing,
        so a step resting on ``u_max`` with ``du_min = 0`` is not a recovery.
        """
        lim, nu = self.limits, self.predictor.nu
        if lim is None:
            return np.full(nu, -np.inf), np.full(nu, np.inf)
        lo = np.maximum(lim.du_min, lim.u_min - u_prev)
        hi = np.minimum(lim.du_max, lim.u_max - u_prev)
        cross = lo > hi
        if cross.any():
            rounding = 1e-12 * np.maximum(1.0, np.abs(u_prev))
            near = cross & (lo - hi <= rounding)
            if near.any():
                mid = np.where(lim.du_min > hi, lim.du_min, np.minimum(lim.du_max, lo))
                lo, hi = np.where(near, mid, lo), np.where(near, mid, hi)
        return lo, hi

    def project(self, du0: np.ndarray, u_prev: np.ndarray,
                bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The first increment clipped to this step's hard bounds, exactly.

        A verified plan meets the limits to a tolerance; the applied increment is clipped
        to ``[max(du_min, u_min - u_prev), min(du_max, u_max - u_prev)]``, so ``du`` meets
        its limits exactly and ``u_k = u_{k-1} + du_k`` (eq. (32), kept bit for bit) meets
        the amplitude limits to the rounding of that one addition.  An input beyond its
        range farther than one move returns gets its recovery move (toward the range at
        the rate limit).  ``bounds``: this step's :meth:`first_move_bounds`, when known.
        Up to :data:`FLOAT_INPUTS` inputs: the same arithmetic on Python floats
        (:func:`project1`).
        """
        if self.limits is None:
            return du0
        if self.lims is not None and bounds is None:
            return np.array([project1(a, b, *q) for a, b, q in zip(
                du0.tolist(), u_prev.tolist(), self.lims, strict=True)])
        lo, hi = self.first_move_bounds(u_prev) if bounds is None else bounds
        du = np.minimum(np.maximum(du0, lo), hi)
        cross = lo > hi  # an input beyond its range: its recovery move at the rate limit
        return np.where(cross, np.where(lo > 0, hi, lo), du) if cross.any() else du


class StepWorkspace:
    """One step's QP vectors ``g, l, u`` of a :class:`ProblemData`, in fixed buffers.

    ``g``, ``l`` and ``u`` are views of one buffer (refilled in place every step; the
    backends read them, the optimality check reads ``l`` and ``u`` together).
    """

    __slots__ = ("data", "g", "l", "u", "lu", "_buf", "_finite", "_c", "_d", "_bound")

    def __init__(self, data: ProblemData) -> None:
        self.data = data
        nz, m = data.nz, data.C.shape[0]
        buf = np.concatenate([data.g0, data.l0, data.u0])
        self._buf = buf
        self.g, self.lu = buf[:nz], buf[nz:]
        self.l, self.u = self.lu[:m], self.lu[m:]
        # g and the finite row bounds: their indices in [g; l; u] are fixed (data_scale)
        self._finite = None if np.isfinite(buf).all() else np.flatnonzero(np.isfinite(buf))
        # exceeds(): data_scale() <= k ||d||_2 + c after fill(d, ...) with a constant w
        # (|K_i d| <= ||K_i||_2 ||d||_2 row by row), k the largest row norm of K_g and Z2,
        # c the largest constant (the finite row bounds [l0; u0], the slacks' part of g0,
        # the box); 1e-9 covers the rounding of the products and of the norms (far more
        # than it can be for any size here)
        rownorm = [float(np.sqrt(np.square(M).sum(axis=1)).max(initial=0.0))
                  for M in (data.K_g, data.Z2)]
        lu0 = buf[nz:]
        const = np.concatenate([np.abs(data.g0[data.nv :]), np.abs(lu0[np.isfinite(lu0)])])
        self._bound = (max(rownorm) * (1.0 + 1e-9),
                       max(float(const.max(initial=0.0)), data.box_scale) * (1.0 + 1e-9))
        self._d: np.ndarray | None = None
        self._c = {soft: np.concatenate([data.checks_all[3] if soft else data.checks_hard[3],
                                         np.zeros((data.checks_all if soft
                                                   else data.checks_hard)[1].size)])
                   for soft in (False, True)}

    def fill(self, d: np.ndarray, h: np.ndarray, w: np.ndarray) -> None:
        """Fill this step's ``g``, ``l``, ``u`` from its data ``d = [w; h]``.

        ``g_v = K_g d`` (a weighted preview ``w``: ``K_gw w + K_gh h``); the row bounds are
        ``[l0; u0] - Z2 h``: the hard rows move by ``-O u_{k-1}`` (``u_{k-1}`` is read from
        its slot of ``h``), the output rows by ``-M_r h``.  (A measured disturbance and its
        preview are part of ``h``: :mod:`ofmpc.disturbance`.)
        """
        D = self.data
        gv = self.g[: D.nv]
        if w.shape[0] == D.predictor.ny:
            np.dot(D.K_g, d, out=gv)
            self._d = d
        else:
            np.dot(D.K_gw, w, out=gv)
            gv += D.K_gh @ h
            self._d = None
        if self.lu.size:
            # one product: u_{k-1} is a part of h (the controller passes h's own)
            np.subtract(D.lu0, D.Z2.dot(h), out=self.lu)

    def recovering(self, out: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Let the inputs ``out`` recover while the others are optimised.

        ``out`` are the inputs beyond their range farther than one move returns.  This
        step's amplitude rows of each such input are moved to where its recovery move at
        the rate limit takes it (``du = du_max`` from below, ``du_min`` from above), so the
        QP keeps every other limit and fixes that input's first move.  Call after
        :meth:`fill`; incremental form only.
        """
        move = np.where(lo > 0, hi, lo)  # as the controller's recovery
        D = self.data
        self._d = None  # the rows moved: exceeds() searches the vectors
        for c in np.flatnonzero(out):
            rows = np.flatnonzero(D.row_channel[: D.m_hard] == c)
            if move[c] < 0:  # above the range: cumulative moves <= the recovery move
                self.u[rows] = np.maximum(self.u[rows], move[c])
            else:  # below it: cumulative moves >= the recovery move
                self.l[rows] = np.minimum(self.l[rows], move[c])

    def data_scale(self) -> float:
        """The largest magnitude among this step's ``g`` and finite bounds (NaN if one is)."""
        v = self._buf if self._finite is None else self._buf.take(self._finite)
        if not v.size:
            return self.data.box_scale
        return max(max(float(v[v.argmax()]), -float(v[v.argmin()])), self.data.box_scale)

    def exceeds(self, limit: float) -> bool:
        """``data_scale() > limit``, decided by a bound first where it can be.

        After :meth:`fill` with a constant reference (``g = K_g d``, ``[l; u] = [l0; u0] -
        Z2 h``, ``h`` a part of ``d``), every entry :meth:`data_scale` reads is at most
        ``k ||d||_2 + c`` (``__init__``: ``k`` the largest row norm); when that is within
        ``limit`` the answer is no without reading the vectors, otherwise (and after
        :meth:`recovering`, a preview, or NaN data) :meth:`data_scale` decides.  The same
        answer either way; on the QP steps of the SISO examples the bound decides (a
        controller with large gains, ``k`` in the thousands, leaves it to the search).
        """
        d = self._d
        if d is not None:
            k, c = self._bound
            if k * math.sqrt(ddot(d, d)) + c <= limit:  # (NaN or inf: not within)
                return False
        return bool(self.data_scale() > limit)

    def violation(self, z: np.ndarray, tol: float = 0.0, soft: bool = True) -> float:
        """Largest violation of this step's limits by ``z`` beyond ``tol``.

        ``tol`` is relative to ``max(1, |bound|)``; 0.0 when all are met, ``inf`` for a
        non-finite ``z``.  ``soft=False`` skips the output rows (the library's verification
        of a QP plan).  Every finite bound is one row of ``V z <= c`` (built at set-up);
        per call one product and a gather of this step's row bounds.
        """
        V, idx, sign, c_box = self.data.checks_all if soft else self.data.checks_hard
        if not V.shape[0]:
            return 0.0 if np.isfinite(z).all() else float("inf")
        c = self._c[soft]
        c[c_box.size :] = sign * self.lu[idx]
        excess = V @ z - c
        excess -= tol * np.maximum(1.0, np.abs(c))
        worst = float(excess.max())
        if worst != worst:  # NaN: a non-finite z
            return float("inf")
        return max(worst, 0.0)


#: The name of the first version (same class).
Problem = ProblemData
