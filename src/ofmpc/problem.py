"""Horizons, weights and limits -> the condensed least-squares / QP data (eq. (23)-(31)).

The plan ``v`` (``du`` for the incremental form, ``u`` for the positional one) and, when
soft output limits exist, one slack per limited output channel form ``z = [v; s]``.

* least squares (eq. (30)): ``A_v v = b`` with ``A_v = [Qy G_w; Qu]`` and
  ``b = [Qy (w - f)_w; 0]``, ``_w`` meaning the weighted rows ``j = No+1 .. N``;
* QP: ``min 1/2 z^T H z + g^T z`` with ``H = blkdiag(A_v^T A_v, I)``,
  ``g = [-A_v^T b; soft_weight]``, box bounds on ``v`` (the increments of the
  incremental form, the amplitudes of the positional one), and rows for the other hard
  limit and for the soft output limits.

Everything that depends only on the model, horizons, weights and limits is built in the
constructor; per step only vectors are filled, in preallocated arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .exceptions import ConfigurationError
from .limits import Limits, ResolvedLimits
from .predictor import Predictor
from .solvers.base import QPData
from .weights import expand_weight


def first_reachable(first_move: np.ndarray, scale: float, y_from: int = 0) -> int:
    """The first predicted step (from 0) of an output whose limit rows enter the QP.

    ``first_move`` holds the output's response to the first move, one row per predicted
    step (its rows of ``G`` for ``du_k``).  Rows before it are fixed: a zero response (dead
    time), then the start of a response that grows faster than linearly, whose value is
    below 0.4 of the next one.  A ZOH-sampled plant of relative degree ``r`` starts as
    ``t^r``: ratios ``2^-r`` (1/4, then 4/9 for ``r = 2``; 1/8, 8/27, 27/64 for ``r = 3``),
    so the rule leaves out ``r - 1`` rows, which the current velocity (acceleration ...)
    fixes; a relative degree of one (ratio >= 1/2) loses none.  Limits on such rows are
    what made an exactly penalised limit chase the model error with full moves and turn
    a mismatched servo loop into a limit cycle; the later rows hold the limit.
    """
    g = np.abs(first_move).max(axis=1, initial=0.0)
    live = np.nonzero(g > 1e-12 * scale)[0]
    if not live.size:
        return first_move.shape[0]
    j = int(live[0])
    if y_from:  # given by the user (Limits.y_from, 1-based): only the dead time is skipped
        return max(j, y_from - 1)
    while j + 1 < g.size and g[j] < 0.4 * g[j + 1]:
        j += 1
    return j


class Problem:
    """Constant least-squares and QP data of one controller, and its per-step vectors."""

    def __init__(
        self,
        predictor: Predictor,
        No: int = 0,
        Qy: Any = 1.0,
        Qu: Any = 0.1,
        limits: Limits | None = None,
        *,
        soften: bool = False,
    ) -> None:
        P = predictor
        if isinstance(No, bool) or not isinstance(No, (int, np.integer)) or not 0 <= No < P.N:
            raise ConfigurationError(
                f"No: expected an integer with 0 <= No < N = {P.N}, found {No!r}"
            )
        if limits is not None and not isinstance(limits, Limits):
            raise ConfigurationError(
                f"limits: expected ofmpc.Limits or None, found {type(limits).__name__}"
            )
        self.predictor = P
        self.No = int(No)
        N, Nu, ny, nu = P.N, P.Nu, P.ny, P.nu
        Nw = N - self.No
        self.Qy_bar = expand_weight(Qy, ny, Nw, "Qy")
        self.Qu_bar = expand_weight(Qu, nu, Nu, "Qu")
        if not np.any(self.Qy_bar):
            raise ConfigurationError("Qy: all output weights are zero; nothing would be tracked")
        self.rows = slice(self.No * ny, N * ny)
        self.n_top = Nw * ny
        self.nv = P.nv
        QyG = self.Qy_bar @ P.G[self.rows]
        self.A_v = np.vstack([QyG, self.Qu_bar])
        self.QyG_T = np.ascontiguousarray(QyG.T)
        self.Qy_const = self.Qy_bar @ np.tile(np.eye(ny), (Nw, 1))  # Qy_bar @ tile(w)
        self.b = np.zeros(self.A_v.shape[0])
        self.limits: ResolvedLimits | None = None if limits is None else limits.resolve(nu, ny)
        #: some output limits are hard rows (the relaxation ladder's first rung)
        self.hard_outputs = self.limits is not None and bool(self.limits.hard_channels.size)
        if soften and self.limits is not None:  # the ladder's second rung
            self.limits = self.limits.softened()
        self._build_limits()

    # -- constant limit structure -----------------------------------------------------
    def _build_limits(self) -> None:
        P, lim, nv = self.predictor, self.limits, self.nv
        Nu, nu, N, ny = P.Nu, P.nu, P.N, P.ny
        inf = np.inf
        lower = np.kron(np.tril(np.ones((Nu, Nu))), np.eye(nu))  # u_plan = L du + E u_prev
        E = np.tile(np.eye(nu), (Nu, 1))
        first = np.zeros((Nu * nu, nu))
        first[:nu] = np.eye(nu)
        diff = np.eye(nv) - np.eye(nv, k=-nu)  # du_plan = D u - first u_prev
        if P.form == "incremental":
            self.to_u, self.u_offset, self.to_du, self.du_offset = (
                lower,
                E,
                np.eye(nv),
                np.zeros((nv, nu)),
            )
        else:
            self.to_u, self.u_offset, self.to_du, self.du_offset = (
                np.eye(nv),
                np.zeros((nv, nu)),
                diff,
                -first,
            )
        if lim is None:
            lo_box, hi_box = np.full(nv, -inf), np.full(nv, inf)
            self.hard_rows = np.zeros(0, dtype=int)
            self.row_channel = np.zeros(0, dtype=int)
            row_T: np.ndarray = np.zeros((0, nv))
            row_O = np.zeros((0, nu))
            row_lo = row_hi = np.zeros(0)
        else:
            du_lo, du_hi = np.tile(lim.du_min, Nu), np.tile(lim.du_max, Nu)
            u_lo, u_hi = np.tile(lim.u_min, Nu), np.tile(lim.u_max, Nu)
            if P.form == "incremental":
                lo_box, hi_box = du_lo, du_hi
                sel = np.nonzero(np.isfinite(u_lo) | np.isfinite(u_hi))[0]
                row_T, row_O, row_lo, row_hi = lower[sel], E[sel], u_lo[sel], u_hi[sel]
                self.row_channel = sel % nu  # the input of each amplitude row
            else:
                lo_box, hi_box = u_lo, u_hi
                self.row_channel = np.zeros(0, dtype=int)  # du rows: no per-input recovery
                sel = np.nonzero(np.isfinite(du_lo) | np.isfinite(du_hi))[0]
                row_T, row_O, row_lo, row_hi = diff[sel], -first[sel], du_lo[sel], du_hi[sel]
        self.m_hard = row_T.shape[0]
        # Output rows (limits.py): per limited channel c and each predicted step j whose
        # row of G is not zero (the moves can change it): G_r v + s >= y_min - f_r and
        # G_r v - s <= y_max - f_r, with one slack per (j, c) when the limit is soft and
        # none when it is hard.
        G = P.G
        G_scale = max(1.0, float(np.abs(G).max(initial=0.0)))
        y_min = np.full(ny, -inf) if lim is None else lim.y_min
        y_max = np.full(ny, inf) if lim is None else lim.y_max
        hard = np.zeros(ny, dtype=bool) if lim is None else lim.y_hard
        channels = np.zeros(0, dtype=int) if lim is None else lim.y_channels
        reach, soft_rows = {}, []
        y_from = 0 if lim is None else lim.y_from
        for c in channels:
            idx = np.arange(first_reachable(G[c::ny, :nu], G_scale, y_from), N) * ny + c
            reach[c] = idx
            if not hard[c]:
                soft_rows.append(idx)
        #: flat prediction index (j * ny + c, j from 0) of each slack
        self.slack_rows = np.concatenate(soft_rows) if soft_rows else np.zeros(0, dtype=int)
        self.ns = int(self.slack_rows.size)
        self.nz = nv + self.ns
        blocks_C, lo_y, hi_y, f_idx = [], [], [], []
        first_slack = nv
        for c in channels:
            idx = reach[c]
            for bound, s in ((y_min[c], 1.0), (y_max[c], -1.0)):
                if not np.isfinite(bound) or not idx.size:
                    continue
                rows = np.zeros((idx.size, self.nz))
                rows[:, :nv] = G[idx]
                if not hard[c]:
                    rows[:, first_slack : first_slack + idx.size] = s * np.eye(idx.size)
                blocks_C.append(rows)
                lo_y.append(np.full(idx.size, bound if s > 0 else -inf))
                hi_y.append(np.full(idx.size, bound if s < 0 else inf))
                f_idx.append(idx)
            if not hard[c]:
                first_slack += idx.size
        self.soft_weight = 0.0 if lim is None else lim.soft_weight
        C_hard = np.hstack([row_T, np.zeros((self.m_hard, self.ns))])
        self.C = np.vstack([C_hard] + blocks_C) if blocks_C else C_hard
        self.row_O = row_O
        self.l0 = np.concatenate([row_lo] + lo_y) if lo_y else row_lo.copy()
        self.u0 = np.concatenate([row_hi] + hi_y) if hi_y else row_hi.copy()
        self.f_idx = np.concatenate(f_idx) if f_idx else np.zeros(0, dtype=int)
        self.lb = np.concatenate([lo_box, np.zeros(self.ns)])
        self.ub = np.concatenate([hi_box, np.full(self.ns, inf)])
        self.H = np.zeros((self.nz, self.nz))
        self.H[:nv, :nv] = self.A_v.T @ self.A_v
        self.H[nv:, nv:] = np.eye(self.ns)
        self.H = 0.5 * (self.H + self.H.T)
        self.g = np.zeros(self.nz)
        self.g[nv:] = 0.5 * self.soft_weight  # the QP's 1/2: J/2 = ... + (w/2) s + s^2/2
        # one buffer for the row bounds (l and u are views): the verification gathers both
        m = self.C.shape[0]
        self._lu = np.concatenate([self.l0, self.u0])
        self.l, self.u = self._lu[:m], self._lu[m:]
        # the data scale of a step (controller._scaled_solve): the box is constant, the
        # finite row bounds are found at these indices of [l; u] (their pattern is fixed)
        self._lu_finite = np.flatnonzero(np.isfinite(self._lu))
        #: one input's (du_min, du_max, u_min, u_max) as floats (project's scalar route)
        self._lim1 = None if lim is None or nu != 1 else tuple(
            float(v[0]) for v in (lim.du_min, lim.du_max, lim.u_min, lim.u_max))
        box = np.abs(np.concatenate([self.lb, self.ub]))
        self._box_scale = float(box[box < inf].max(initial=0.0))
        self._verify_hard = self._verification_rows(self.m_hard)
        self._verify_all = self._verification_rows(m)
        self.has_constraints = bool(
            self.C.shape[0]
            or np.any(np.isfinite(self.lb[:nv]))
            or np.any(np.isfinite(self.ub[:nv]))
        )

    def unconstrained_maps(self, Q1T: np.ndarray) -> None:
        """Fold the predictor maps through ``Q1^T`` (eq. (31)) once, given the QR factor.

        Per step the coefficients ``c1 = Q1^T b`` then cost one matrix-vector product on
        the step's data ``d = [w; h]`` (constant reference) without forming ``f`` or ``b``:
        ``c1 = K_c1 d`` with ``K_c1 = Q1_top^T [Qy 1, -Qy M_w]``.  For a reference preview
        ``c1 = K_pw w + K_ph h``.
        """
        Q1T_top = Q1T[:, : self.n_top]
        QyM = self.Qy_bar @ self.predictor.M[self.rows]
        self.K_c1 = np.ascontiguousarray(Q1T_top @ np.hstack([self.Qy_const, -QyM]))
        self.K_pw = np.ascontiguousarray(Q1T_top @ self.Qy_bar)
        self.K_ph = np.ascontiguousarray(-Q1T_top @ QyM)
        # the QP's linear term g_v = -(Qy G)^T b_top, folded the same way
        self.K_g = np.ascontiguousarray(-self.QyG_T @ np.hstack([self.Qy_const, -QyM]))
        self.K_gw = np.ascontiguousarray(-self.QyG_T @ self.Qy_bar)
        self.K_gh = np.ascontiguousarray(self.QyG_T @ QyM)
        self._M_soft = np.ascontiguousarray(self.predictor.M[self.f_idx])
        self._fast_W, self._fast_E, self._fast_c = self._fast_path_rows()
        self._freeze()

    #: The constant data (set-up only): read-only once built, so that an edit of the
    #: weights or the limit rows cannot silently disagree with the maps folded from them
    #: (``MPC.update_limits`` / ``update_options`` rebuild them instead).  ``H``, ``C``
    #: and the box stay writable: C solvers (DAQP) refuse read-only buffers; the backends
    #: were given copies of them at set-up.
    _CONSTANT = ("Qy_bar", "Qu_bar", "A_v", "QyG_T", "Qy_const", "l0", "u0", "row_O", "K_c1",
                 "K_pw", "K_ph", "K_g", "K_gw", "K_gh", "_M_soft", "_fast_W", "_fast_E",
                 "_fast_c", "slack_rows", "f_idx")

    def _freeze(self) -> None:
        for name in self._CONSTANT:
            arr = getattr(self, name, None)
            if isinstance(arr, np.ndarray):
                arr.flags.writeable = False

    def _fast_path_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every finite limit as a row of ``W v - E h <= c`` for a plan ``v`` with zero slacks.

        The rows are the box on ``v``, the hard rows (their bounds move with ``u_{k-1}``,
        which is part of ``h``) and the soft output rows (their bounds move with ``f = M h``).
        """
        nv, m, P = self.nv, self.m_hard, self.predictor
        H = P.history_size
        uslot = P.input_slice
        W, E, c = [], [], []
        eye = np.eye(nv)
        for sign, bound in ((-1.0, self.lb[:nv]), (1.0, self.ub[:nv])):
            fin = np.nonzero(np.isfinite(bound))[0]
            W.append(sign * eye[fin])
            E.append(np.zeros((fin.size, H)))
            c.append(sign * bound[fin])
        # hard rows: l0 - O u_prev <= C v <= u0 - O u_prev; soft: l0 - M_s h <= C v <= u0 - M_s h
        shift = np.zeros((self.C.shape[0], H))
        shift[:m, uslot] = self.row_O
        if self.f_idx.size:
            shift[m:] = P.M[self.f_idx]
        Cv = self.C[:, :nv]
        for sign, bound in ((-1.0, self.l0), (1.0, self.u0)):
            fin = np.nonzero(np.isfinite(bound))[0]
            W.append(sign * Cv[fin])
            E.append(sign * shift[fin])
            c.append(sign * bound[fin])
        return (np.ascontiguousarray(np.vstack(W)), np.ascontiguousarray(np.vstack(E)),
                np.concatenate(c))

    def meets_limits(self, v: np.ndarray, u_prev: np.ndarray, h: np.ndarray) -> bool:
        """True when the plan ``v`` (slacks zero) meets every limit of this step exactly.

        The fast path's test: such a plan of the unconstrained problem is the QP optimum.
        ``u_prev`` is read from ``h`` (it is ``u_{k-1}`` there); one stacked product.
        """
        if not self._fast_c.size:
            return True
        return bool((self._fast_W @ v + self._fast_E @ h <= self._fast_c).all())

    def _verification_rows(self, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(V, idx, sign, c)``: rows ``V z <= c`` for every finite bound.

        The box rows come first, then the first ``m`` limit rows; ``c``'s row part is
        ``sign * lu[idx]`` per step.
        """
        nz, M = self.nz, self.C.shape[0]
        eye = np.eye(nz)
        lbf = np.nonzero(np.isfinite(self.lb))[0]
        ubf = np.nonzero(np.isfinite(self.ub))[0]
        lf = np.nonzero(np.isfinite(self.l0[:m]))[0]
        uf = np.nonzero(np.isfinite(self.u0[:m]))[0]
        V = np.vstack([-eye[lbf], eye[ubf], -self.C[lf], self.C[uf]])
        self._n_box_checks = lbf.size + ubf.size
        box = np.concatenate([-self.lb[lbf], self.ub[ubf]])
        idx = np.concatenate([lf, M + uf])
        sign = np.concatenate([-np.ones(lf.size), np.ones(uf.size)])
        c = np.concatenate([box, np.zeros(idx.size)])
        return np.ascontiguousarray(V), idx, sign, c

    def qp_data(self) -> QPData:
        """Give the constant QP data for a backend's ``setup``, as writable copies.

        Solvers such as DAQP take buffers they may write, and this problem's constant
        arrays are read-only.
        """
        A = None
        if self.ns == 0:
            A = self.A_v.copy()
        return QPData(
            H=self.H.copy(),
            g=self.g.copy(),
            C=self.C.copy(),
            l=self.l.copy(),
            u=self.u.copy(),
            lb=self.lb.copy(),
            ub=self.ub.copy(),
            A=A,
        )

    # -- per step -------------------------------------------------------------------------
    def rhs(self, f: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The least-squares right-hand side ``b = [Qy (w - f)_w; 0]`` (eq. (30)), in place.

        ``w`` is a constant reference ``(ny,)`` or the weighted preview ``((N-No) ny,)``.
        """
        top = self.b[: self.n_top]
        if w.shape[0] == self.predictor.ny:
            np.subtract(self.Qy_const @ w, self.Qy_bar @ f[self.rows], out=top)
        else:
            np.dot(self.Qy_bar, w - f[self.rows], out=top)
        return self.b

    def qp_vectors(self, b: np.ndarray, f: np.ndarray, u_prev: np.ndarray) -> None:
        """Fill ``g``, ``l``, ``u`` for this step (``H``, ``C`` and the box are constant)."""
        np.dot(self.QyG_T, b[: self.n_top], out=self.g[: self.nv])
        np.negative(self.g[: self.nv], out=self.g[: self.nv])
        m = self.m_hard
        if m:
            shift = self.row_O @ u_prev
            np.subtract(self.l0[:m], shift, out=self.l[:m])
            np.subtract(self.u0[:m], shift, out=self.u[:m])
        if self.f_idx.size:
            fy = f[self.f_idx]
            np.subtract(self.l0[m:], fy, out=self.l[m:])
            np.subtract(self.u0[m:], fy, out=self.u[m:])

    def step_vectors(self, d: np.ndarray, h: np.ndarray, w: np.ndarray, u_prev: np.ndarray) -> None:
        """:meth:`qp_vectors` without forming ``f`` or ``b``.

        ``g_v = K_g [w; h]`` through the maps folded at set-up (a preview ``w`` uses
        ``K_gw w + K_gh h``), and the row bounds.
        """
        gv = self.g[: self.nv]
        if w.shape[0] == self.predictor.ny:
            np.dot(self.K_g, d, out=gv)
        else:
            np.dot(self.K_gw, w, out=gv)
            gv += self.K_gh @ h
        m = self.m_hard
        if m:
            shift = self.row_O @ u_prev
            np.subtract(self.l0[:m], shift, out=self.l[:m])
            np.subtract(self.u0[:m], shift, out=self.u[:m])
        if self.f_idx.size:
            fy = self._M_soft @ h
            np.subtract(self.l0[m:], fy, out=self.l[m:])
            np.subtract(self.u0[m:], fy, out=self.u[m:])

    def recovering(self, out: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Let the inputs ``out`` recover while the others are optimised.

        ``out`` are the inputs beyond their range farther than one move returns.  This
        step's amplitude rows of each such input are moved to where its recovery move at
        the rate limit takes it (``du = du_max`` from below, ``du_min`` from above), so the
        QP keeps every other limit and fixes that input's first move.  Call after
        :meth:`step_vectors`; incremental form only.
        """
        move = np.where(lo > 0, hi, lo)  # as the controller's recovery
        m = self.m_hard
        for c in np.flatnonzero(out):
            rows = np.flatnonzero(self.row_channel[:m] == c)
            if move[c] < 0:  # above the range: cumulative moves <= the recovery move
                self.u[rows] = np.maximum(self.u[rows], move[c])
            else:  # below it: cumulative moves >= the recovery move
                self.l[rows] = np.minimum(self.l[rows], move[c])

    def violation(self, z: np.ndarray, tol: float = 0.0, soft: bool = True) -> float:
        """Largest violation of the current step's limits by ``z`` beyond ``tol``.

        ``tol`` is relative to ``max(1, |bound|)``; 0.0 when all are met, ``inf`` for a
        non-finite ``z``.  ``soft=False`` skips the output rows (the library's verification
        of a QP plan).

        Every finite bound is one row of ``V z <= c`` (built at set-up: ``-I``/``I`` rows for
        the box, ``-C``/``C`` rows for the limit rows); per call one product and a gather of
        this step's row bounds.
        """
        V, idx, sign, c = self._verify_all if soft else self._verify_hard
        if not V.shape[0]:
            return 0.0 if np.isfinite(z).all() else float("inf")
        c[self._n_box_checks :] = sign * self._lu[idx]
        excess = V @ z - c
        excess -= tol * np.maximum(1.0, np.abs(c))
        worst = float(excess.max())
        if worst != worst:  # NaN: a non-finite z
            return float("inf")
        return max(worst, 0.0)

    def data_scale(self) -> float:
        """The largest magnitude among this step's ``g`` and finite bounds."""
        size = max(float(np.abs(self.g).max(initial=0.0)), self._box_scale)
        if self._lu_finite.size:
            size = max(size, float(np.abs(self._lu.take(self._lu_finite)).max()))
        return size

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
        One input: the same arithmetic on Python floats (IEEE doubles as numpy's).
        """
        lim = self.limits
        if lim is None:
            return du0
        if self._lim1 is not None and bounds is None:
            return np.array((_project1(float(du0[0]), float(u_prev[0]), *self._lim1),))
        lo, hi = self.first_move_bounds(u_prev) if bounds is None else bounds
        du = np.minimum(np.maximum(du0, lo), hi)
        cross = lo > hi  # an input beyond its range: its recovery move at the rate limit
        return np.where(cross, np.where(lo > 0, hi, lo), du) if cross.any() else du

    def cost(self, z: np.ndarray, b: np.ndarray) -> float:
        """MPC cost ``||A_v v - b||^2`` plus the soft-limit penalty (eq. (25))."""
        r = self.A_v @ z[: self.nv] - b
        J = float(r @ r)
        if self.ns:
            s = z[self.nv :]
            J += float(s @ s + self.soft_weight * s.sum())
        return J


def _project1(du0: float, up: float, dmin: float, dmax: float, umin: float,
              umax: float) -> float:
    """:meth:`Problem.project` of one input, on floats (same steps, same rounding)."""
    lo = max(dmin, umin - up)
    hi = min(dmax, umax - up)
    if lo > hi:
        if lo - hi <= 1e-12 * max(1.0, abs(up)):  # beyond the range by rounding: at it
            mid = dmin if dmin > hi else min(dmax, lo)
            lo = hi = mid
        else:  # beyond its range: the recovery move at the rate limit
            return hi if lo > 0 else lo
    return min(max(du0, lo), hi)
