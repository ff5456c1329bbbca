"""Optimality of a QP plan, verified: refine on the active set, then check the KKT conditions.

A solver's status is not proof (``shared/SOLVERS.md``): OSQP's first moves were up to
1e-4 off the optimum along flat directions while it reported "solved", SCS through
qpsolvers 1e-1.  A plan is therefore accepted only after this check:

0. an active-set solver's point and multipliers (``certify``: the backend's
   ``exact_duals``) are first checked as a certificate at rounding level
   (:mod:`ofmpc._certificate`); a point that passes is accepted as it is, any other goes
   on to 1;
1. the rows the solver's point meets within ``active_tol`` (relative to
   ``max(1, |bound|)``) form a guess of the active set ``A``;
2. the equality-constrained problem on ``A`` is solved exactly (:mod:`ofmpc._eqsolve`,
   with one step of iterative refinement) with the factor the controller already has
   (``H = L L^T`` with ``L = blkdiag(R1^T, I)``, ``R1`` of the QR of eq. (31)): with
   ``Y = L^{-1} C_A^T`` (columns of a matrix built at set-up),
   ``(Y^T Y) lambda = -(d + Y^T L^{-1} g)`` and ``L^T z = -(L^{-1} g + Y lambda)``;
3. the refined ``z`` must meet every row within ``tol`` (primal feasibility) and each
   multiplier must have the sign of its side (dual feasibility: ``lambda >= 0`` at an
   upper bound, ``<= 0`` at a lower one, free at an equality row; a wrong sign within
   ``tol`` but beyond rounding, ``ROUNDING tol``, is accepted only when no set without
   that row verifies: the row leaves as in 5 first); the stationarity residual
   ``H z + g + C_A^T lambda`` is computed with the QP's own ``H`` and each equation must
   be within ``tol`` of the size of its own terms (:func:`ofmpc._eqsolve.stationarity`);
   complementarity: inactive rows have ``lambda = 0``, and every row of ``A`` must be on
   its bound at ``z`` within ``tol`` (independent rows are, by the solve; a row that is
   not leaves ``A``);
4. a degenerate active set (dependent rows, as when a rate limit and an amplitude
   limit meet at the same move) is solved on independent rows (QR with column
   pivoting; the others get no multiplier and must hold as in 3) and has many
   multipliers: the non-negative least squares (NNLS) on the active columns looks for
   one of the right signs before any row leaves;
5. when 3-4 fail, the active set is corrected (violated rows enter; when none is, or when
   their entering would return to a set already tried, the row with the most
   wrong-signed multiplier leaves) and 2-4 are repeated, at most ``max_changes`` times;
6. when none of these guesses verifies (from an interior point a little off a degenerate
   vertex the corrections can go astray) and the solver's point meets every row within
   ``active_tol``, the check finds the active set itself: a dual active-set solve from
   the unconstrained optimum (:mod:`ofmpc._dualqp`), whose set is verified by 2-5 as any
   guess, and whose plan is accepted only within ``NEAR`` (1e-3, relative) of the
   solver's point: the check refines a solver's answer, it does not replace a wrong one;
7. when no refinement passes (an ill-conditioned active set, whose equality-constrained
   solve loses digits), the solver's point itself is checked: within ``tol`` of every
   row, with multipliers of the right signs (NNLS) that make it stationary to ``tol``,
   each row with a multiplier on its bound within ``tol``.
   A point that passes is accepted as it is; otherwise the plan is rejected.

An accepted plan is then the QP's optimum to rounding, whatever the solver's accuracy.

The hot path: the equality-constrained optimum of 2 is an affine map of the step's data;
the map of each active set met twice is kept (:class:`~ofmpc._activeset._Map`), so a step
whose set has one costs about twenty numpy calls: one concatenated vector
``[g; hi; -lo]``, the rows' distances to their bounds at ``x`` (the set's key), then the
map's candidate ``[z; lambda]``, its rows ``C z`` (primal), the signs of ``lambda`` (dual)
and ``H z + g + C_A^T lambda`` (stationarity), each first compared unscaled with ``tol``
(every scale is at least 1, so passing that passes the test) and by the scaled test only
when it does not pass.  The candidate failing any test goes the general way (2-7).  The
residuals of the :class:`Verdict` of a mapped plan are computed when first read.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dtrtrs

from ._activeset import _MAP_BUDGET, _MAX, _SEEN_MAX, ROUNDING, Verdict, _Map
from ._certificate import certified, certifier
from ._dualqp import NEAR, dual_active_set
from ._eqsolve import on_active_set, signed_multipliers, stationarity, verify_point

__all__ = ["ActiveSetCheck", "Verdict"]

#: Factors of ``active_tol`` of the other active-set guesses tried when the first fails,
#: each verified as the first: a narrower one (an interior point's row 6.7e-7 from its
#: bound, inactive at the optimum, read as active: qpsolvers:clarabel fell back where
#: DAQP solved), then wider ones (a solver's point off its active rows by more).
_LOOSER = (1e-2, 1e2, 1e4)

#: Largest ``C`` (entries, box rows included) whose products read it stacked as ``[C; -C]``.
_STACK_MAX = 4096


class ActiveSetCheck:
    """The optimality check of the QP ``min 1/2 z^T H z + g^T z, lo <= C z <= hi, lb <= z <= ub``.

    Parameters
    ----------
    H, C, lb, ub
        The constant QP data (``lb, ub`` constant: the box of the problem).
    L
        A lower-triangular factor with ``H = L L^T`` (to rounding).
    tol
        Relative tolerance of the KKT conditions of the refined plan.
    active_tol
        Relative distance to a bound within which a row of the solver's point counts
        as active.
    max_changes
        Active-set corrections tried before the plan is rejected.
    """

    #: Keep the affine map of each active set met (False: every step the general way;
    #: the tests compare the two).
    use_maps = True

    #: Accept the solver's point when its own multipliers prove it optimal
    #: (:mod:`ofmpc._certificate`; False: the maps and the general way only).
    use_certificates = True

    def __init__(self, H: np.ndarray, C: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                 L: np.ndarray, tol: float = 1e-9, active_tol: float = 1e-6,
                 max_changes: int = 4) -> None:
        nz = H.shape[0]
        box = np.nonzero(np.isfinite(lb) | np.isfinite(ub))[0]
        self.H = H
        self.rows = np.ascontiguousarray(np.vstack([np.eye(nz)[box], C]))
        self.nb = box.size
        self._box = box
        self._lb, self._ub = lb[box], ub[box]
        self.L = np.asfortranarray(L)
        self.W = np.ascontiguousarray(
            scipy.linalg.solve_triangular(L, self.rows.T, lower=True))  # L^{-1} C^T
        self.tol, self.active_tol, self.max_changes = tol, active_tol, max_changes
        # per step, E = [g; sb] with the signed bounds sb = [hi; -lo] of every row (box
        # rows first, their part constant): gap = sb - [r; -r] = [hi - r; r - lo] >= 0 is
        # each row's distance to its bound (r = C x); [C; H] z gives a candidate's r and H z.
        # Small C: [r; -r] from one product with [C; -C] (one call less; beyond, reading C
        # twice costs more than the call)
        self._RH = np.ascontiguousarray(np.vstack([self.rows, H]))
        self._Rs: np.ndarray | None = None
        if self.rows.size <= _STACK_MAX:
            self._Rs = np.ascontiguousarray(np.vstack([self.rows, -self.rows]))
        self._ubox, self._nlbox = self._ub.copy(), -self._lb
        self._eqbox = self._lb == self._ub
        self._sgn = np.array([[1.0], [-1.0]])
        Linv = scipy.linalg.solve_triangular(L, np.eye(nz), lower=True)
        self._Hinv = Linv.T @ Linv  # H^{-1}, for the maps of the active sets
        self._HinvRT = np.ascontiguousarray(self._Hinv @ self.rows.T)
        self._RHR = self.W.T @ self.W  # C H^{-1} C^T (box rows first)
        self._RHR_finite = bool(np.isfinite(self._RHR).all())
        self._RT = np.ascontiguousarray(self.rows.T)
        self._nz_range = np.arange(nz)
        self._cert = certifier(H, self.rows)
        # (H, |H|, R, |R|): the stationarity residual and its per-equation scale
        self._terms = (H, np.abs(H), self.rows, np.abs(self.rows))
        # ||R_i||_1 of each row of gap = [hi - R x; R x - lo] (the certificate's scale)
        norms = np.abs(self.rows).sum(axis=1)
        self._row_norms = np.concatenate((norms, norms))
        self._maps: dict[bytes, _Map | None] = {}
        self._seen: dict[bytes, int] = {}  # active sets met, before a map is made
        self._map_bytes = 0

    def bounds(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounds of every row in this step (box rows first)."""
        return np.concatenate([self._lb, l]), np.concatenate([self._ub, u])

    def refine(self, x: np.ndarray, g: np.ndarray, l: np.ndarray, u: np.ndarray,
               duals: tuple[Any, Any] | None = None, certify: bool = True,
               deadline: float | None = None, unit: float = 1.0) -> Verdict:
        """Refine the solver's point ``x`` on its active set and verify the KKT conditions.

        ``duals``: the solver's multipliers ``(y_box, y_rows)`` of the bounds and the rows
        (the convention of :mod:`ofmpc.solvers.kkt`), when it gave them: where the search
        from the active set read from ``x`` fails, the one their signs show is tried too
        (a point a little off the optimum misreads rows near their bounds); first, with
        ``certify``, they are checked as a certificate (:mod:`ofmpc._certificate`; the
        controller passes its backend's :attr:`~ofmpc.solvers.Backend.exact_duals`).
        ``deadline`` (``time.perf_counter()`` seconds, or None): the check's own solve
        (step 6) gives up there (the step's time budget).  ``unit``: the scale ``x`` was
        solved in (a power of two; ``x`` is exact at best to ``unit`` times the rounding,
        which the certificate allows for).

        The equality-constrained optimum on an active set is an affine map of ``(g, d)``
        (``d`` the active bounds); the map of each active set met is computed once and
        kept (:class:`_Map`), so a step whose guess proves right costs a few products.
        Any candidate the map gives that fails a check goes the general way below, which
        gives the same answer as without the map (to rounding).
        """
        E = np.concatenate((g, self._ubox, u, self._nlbox, np.negative(l)))
        sb = E[self._nz_range.size :]
        if self._Rs is None:  # gap = [hi - r; r - lo]
            gap = (sb.reshape(2, -1) - self._sgn * self.rows.dot(x)).reshape(-1)
        else:
            gap = sb - self._Rs.dot(x)
        if certify and duals is not None and self.use_certificates:
            verdict = certified(self, x, g, E, gap, duals, unit)
            if verdict is not None:
                return verdict
        sb, gap = sb.reshape(2, -1), gap.reshape(2, -1)
        thr = np.abs(sb)  # active_tol * max(1, |bound|); at an infinite bound gap = thr = inf
        np.maximum(thr, 1.0, out=thr)
        thr *= self.active_tol
        act = gap < thr
        eq = l == u
        made = self._maps.get(act.tobytes() + eq.tobytes()) if self.use_maps else None
        verdict = (self._mapped(act, eq, E, x) if made is None
                   else made.verdict(self, E, x))
        if verdict is not None:
            return verdict
        nr = self.rows.shape[0]
        act = act.reshape(2, nr)
        b = sb.reshape(2, nr) * self._sgn  # [hi; lo]
        scale = np.minimum(np.maximum(np.abs(b), 1.0), 1e300)
        equal = np.concatenate((self._eqbox, eq))
        lo, hi, slo, shi = b[1], b[0], scale[1], scale[0]
        t, info = dtrtrs(self.L, g, lower=1)
        if info != 0:
            return Verdict(None, False, "singular factor", np.inf, np.inf, np.inf, 0, 0)
        gscale = max(1.0, float(_MAX(np.abs(g), initial=0.0)))
        # side: +1 upper bound active, -1 lower, 2 equality (free sign), 0 inactive
        side = np.where(equal, 2, np.where(act[0], 1, np.where(act[1], -1, 0)))
        guess = side.copy()
        found, last, side = self._search(side, t, x, g, lo, hi, slo, shi, gscale)
        if found is not None:
            return found
        if isinstance(last, Verdict):  # a singular system or a stationarity failure
            return last
        y = self._row_duals(duals)
        if y is not None:
            small = 1e-9 * gscale
            by_dual = np.array([y > small, y < -small])
            if not (by_dual == act).all():
                verdict = self._mapped(by_dual.reshape(-1), eq, E, x)
                if verdict is not None:
                    return verdict
                side_d = np.where(equal, 2, np.where(by_dual[0], 1, np.where(by_dual[1], -1, 0)))
                found, _, _ = self._search(side_d, t, x, g, lo, hi, slo, shi, gscale)
                if found is not None:
                    return found
        for looser in _LOOSER:  # narrower and wider guesses (_LOOSER)
            wide = (gap < thr * looser).reshape(2, nr)
            side_w = np.where(equal, 2, np.where(wide[0], 1, np.where(wide[1], -1, 0)))
            if (side_w == guess).all():
                continue
            guess = side_w
            found, _, _ = self._search(side_w.copy(), t, x, g, lo, hi, slo, shi, gscale)
            if found is not None:
                return found
        # the check's own solve, for a point that meets every row (an answer a little off)
        exact = (dual_active_set(self, t, equal, lo, hi, slo, shi, deadline)
                 if _Map._primal(E, gap.reshape(-1)) <= self.active_tol else None)
        if exact is not None:
            found, _, _ = self._search(exact, t, x, g, lo, hi, slo, shi, gscale)
            if found is not None and found.moved <= NEAR:
                return found
        direct = verify_point(self, x, g, lo, hi, slo, shi)
        if direct is not None:  # the solver's own point, proved optimal as it is
            return direct
        primal, dual, stat = last
        return Verdict(None, False,
                       f"no verified optimum after {self.max_changes} active-set corrections "
                       f"(primal {primal:.3g}, dual {dual:.3g})", primal, dual, stat,
                       self.max_changes, int(np.count_nonzero(side)))

    def _row_duals(self, duals: tuple[Any, Any] | None) -> np.ndarray | None:
        """The solver's duals of every row (box rows first), or None."""
        if duals is None:
            return None
        y_box, y_rows = duals
        if y_box is None or y_rows is None:
            return None
        y_box, y_rows = np.asarray(y_box, dtype=float), np.asarray(y_rows, dtype=float)
        nz, m = self.L.shape[0], self.rows.shape[0] - self.nb
        if y_box.shape != (nz,) or y_rows.shape != (m,):
            return None
        out = np.concatenate([y_box[self._box], y_rows])
        return out if np.isfinite(out).all() else None

    def _mapped(self, act: np.ndarray, eq: np.ndarray, E: np.ndarray,
                x: np.ndarray) -> Verdict | None:
        """The verdict of the kept map of the active set ``act``, when it proves optimal.

        ``eq``: the rows of ``C`` with equal bounds this step.
        """
        if not self.use_maps:
            return None
        key = act.tobytes() + eq.tobytes()
        cached = self._maps.get(key)
        if cached is None:  # a set met once is not worth a map (large N meets many)
            self._seen[key] = self._seen.get(key, 0) + 1
            if self._seen[key] < 2 or key in self._maps:
                return None
            if len(self._seen) > _SEEN_MAX:
                self._seen.clear()
            cached = self._map(act, eq, key)
            if cached is None:
                return None
        return cached.verdict(self, E, x)

    def _search(self, side: np.ndarray, t: np.ndarray, x: np.ndarray, g: np.ndarray,
                lo: np.ndarray, hi: np.ndarray, slo: np.ndarray, shi: np.ndarray,
                gscale: float) -> tuple[Verdict | None, Any, np.ndarray]:  # noqa: PLR0913
        """Steps 2-5 of the module docstring from the guess ``side``.

        Returns ``(accepted verdict or None, the last residuals or a rejecting verdict,
        the last side)``.
        """
        last: tuple[float, float, float] = (np.inf, np.inf, np.inf)
        # a plan whose wrong-signed multipliers are within tol but beyond rounding is kept
        # aside while the row leaves: the set without it, if it verifies, is the better
        # plan (a multiplier of -4.8e-6 within tol of |g| = 5e3, the soft limits' weight,
        # left OSQP's plan 3.2e-5 from the optimum in a flat direction)
        strict, loose = self.tol * ROUNDING, None
        seen: set[bytes] = set()
        for changes in range(self.max_changes + 1):
            seen.add(side.tobytes())
            A = np.nonzero(side)[0]
            z, lam = self._solve(t, A, side[A], lo, hi)
            if z is None:
                return None, Verdict(None, False, "the active set's system is singular",
                                     *last, changes, A.size), side
            rz = self.rows @ z
            v_hi = (rz - hi) / shi
            v_lo = (lo - rz) / slo
            primal = max(float(_MAX(v_hi, initial=0.0)), float(_MAX(v_lo, initial=0.0)), 0.0)
            sA = side[A]
            # complementarity: each row of the set on its bound at z (a dependent row is
            # only where implied); a row z leaves is not active: it leaves the set
            off = np.abs(np.where(sA == -1, v_lo.take(A), v_hi.take(A)))  # (scaled)
            worst = float(_MAX(off, initial=0.0))
            if not worst <= self.tol:
                last = (max(primal, worst), np.inf, np.inf)
                side[A[~(off <= self.tol)]] = 0
                continue
            wrong = np.where(sA == 1, -lam, np.where(sA == -1, lam, 0.0)) / gscale
            dual = max(float(_MAX(wrong, initial=0.0)), 0.0)
            if primal <= self.tol and dual > strict:
                # a degenerate active set (dependent rows) has many multipliers: look
                # for one of the right signs at this z before giving a row up
                lam_nn = signed_multipliers(self._terms, self.tol, z, g, A, sA)
                if lam_nn is not None:
                    lam, dual = lam_nn, 0.0
            stat = stationarity(self._terms, z, g, A, lam)
            last = (primal, dual, stat)
            if primal <= self.tol and dual <= self.tol:
                if stat > self.tol:
                    return loose, Verdict(None, False, f"stationarity residual {stat:.3g}",
                                          *last, changes, A.size), side
                moved = float(_MAX(np.abs(z - x), initial=0.0)) / max(
                    1.0, float(_MAX(np.abs(z), initial=0.0)))
                verdict = Verdict(z, True, "", *last, changes, A.size, moved, A - self.nb, lam)
                if dual <= strict:
                    return verdict, last, side
                loose = verdict if loose is None else loose
            # correct the active set: violated rows enter; when none is, the row with the
            # most wrong-signed multiplier leaves
            enter_hi = (v_hi > self.tol) & (side != 2)
            enter_lo = (v_lo > self.tol) & (side != 2)
            if enter_hi.any() or enter_lo.any():
                if (side[enter_hi] == 1).all() and (side[enter_lo] == -1).all():
                    break  # only active rows missed (the solve lost digits): no new guess
                entered = side.copy()
                entered[enter_hi] = 1
                entered[enter_lo] = -1
                if entered.tobytes() not in seen or not dual > strict:
                    side = entered
                    continue
                # back to a set already tried (a row dropped as dependent re-enters): the
                # row with the most wrong-signed multiplier leaves instead
            side[A[int(np.argmax(wrong))]] = 0
        return loose, last, side

    def _map(self, act: np.ndarray, eq: np.ndarray, key: bytes) -> _Map | None:
        """The affine map of the active set ``(act, eq)``, kept for later steps.

        None when its system is ill-conditioned: that set always goes the general way.
        """
        act = act.reshape(2, -1)
        equal = np.concatenate((self._eqbox, eq))
        side = np.where(equal, 2, np.where(act[0], 1, np.where(act[1], -1, 0)))
        made = _Map.build(self, side)
        if self._map_bytes > _MAP_BUDGET:  # a bounded memory: start afresh
            self._maps.clear()
            self._map_bytes = 0
        self._maps[key] = made
        self._map_bytes += 0 if made is None else made.nbytes
        return made

    def _solve(self, t: np.ndarray, A: np.ndarray, sA: np.ndarray, lo: np.ndarray,
               hi: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """The optimum on the rows ``A``: :func:`~ofmpc._eqsolve.on_active_set`."""
        return on_active_set(self.L, self.W, self.rows, t, A, sA, lo, hi)
