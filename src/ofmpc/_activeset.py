"""The verdict of the optimality check, and the affine map of one active set.

:class:`~ofmpc.refine.ActiveSetCheck` keeps, for each active set it meets twice, the
equality-constrained optimum on that set as an affine map of the step's data (``_Map``),
so that a step whose active set proves right costs a few products.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

if TYPE_CHECKING:
    from .refine import ActiveSetCheck

__all__ = ["Verdict"]

_NAN = float("nan")
_FIELDS = ("z", "ok", "reason", "primal", "dual", "stationarity", "changes", "active",
           "moved", "rows", "multipliers")


class Verdict:
    """Outcome of :meth:`ActiveSetCheck.refine` (read-only).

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

    Notes
    -----
    A plan accepted from a kept map was judged by bounds that imply the tests (each
    residual below ``tol`` before its scale is applied); its exact residuals, ``moved``
    and ``multipliers`` are computed from the candidate's own vectors when first read.
    """

    __slots__ = ("_f", "_src")
    _f: tuple[Any, ...]
    _src: tuple[Any, ...] | None

    def __init__(self, z: np.ndarray | None, ok: bool, reason: str, primal: float,
                 dual: float, stationarity: float, changes: int, active: int,
                 moved: float = _NAN, rows: np.ndarray | None = None,
                 multipliers: np.ndarray | None = None) -> None:
        object.__setattr__(self, "_f", (z, ok, reason, primal, dual, stationarity, changes,
                                        active, moved, rows, multipliers))
        object.__setattr__(self, "_src", None)

    @classmethod
    def _lazy(cls, z: np.ndarray, active: int | None, rows: np.ndarray | None,
              src: tuple[Any, ...]) -> Verdict:
        """An accepted plan whose residuals are computed when first read.

        ``src = (fn, *args)``: ``fn(fields, *args)`` gives the fields with them filled in
        (:meth:`_Map.residuals`, :func:`certificate_residuals`); ``rows`` None: computed
        then too.
        """
        self = object.__new__(cls)
        object.__setattr__(self, "_f", (z, True, "", None, None, None, 0, active, None,
                                        rows, None))
        object.__setattr__(self, "_src", src)
        return self

    def _get(self, i: int) -> Any:
        src = self._src
        if src is not None:
            object.__setattr__(self, "_f", src[0](self._f, *src[1:]))
            object.__setattr__(self, "_src", None)
        return self._f[i]

    z = property(lambda self: self._f[0], doc="The refined plan (None when rejected).")
    ok = property(lambda self: self._f[1], doc="The plan satisfies the KKT conditions.")
    reason = property(lambda self: self._f[2], doc="Why it was rejected.")
    primal = property(lambda self: self._get(3), doc="Largest relative primal violation.")
    dual = property(lambda self: self._get(4), doc="Largest relative wrong-sign multiplier.")
    stationarity = property(lambda self: self._get(5), doc="Relative stationarity residual.")
    changes = property(lambda self: self._f[6], doc="Active-set corrections needed.")
    active = property(lambda self: self._get(7), doc="Number of active rows.")
    moved = property(lambda self: self._get(8), doc="How far the solver's point was.")
    rows = property(lambda self: self._get(9), doc="The active rows of the accepted plan.")
    multipliers = property(lambda self: self._get(10), doc="Their multipliers.")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"Verdict is read-only: cannot set {name!r}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Verdict):
            return NotImplemented
        return all(_same(getattr(self, k), getattr(other, k)) for k in _FIELDS)

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self) -> tuple[Any, ...]:
        return (Verdict, tuple(getattr(self, k) for k in _FIELDS))

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={getattr(self, k)!r}" for k in _FIELDS)
        return f"Verdict({inner})"


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is b or (a is not None and b is not None and np.array_equal(a, b))
    return bool(a == b) or (a != a and b != b)  # NaN equals NaN here


_MAX = np.maximum.reduce
_SUM = np.add.reduce

#: Rounding level, as a fraction of the check's ``tol`` (1e-12 at the default
#: ``kkt_tol``): the certificate's tolerance (:mod:`ofmpc._certificate`: the solver's
#: point is taken as it is only at that level, since the general way's plan is the
#: exact optimum of its active set while that one is the solver's), and the wrong-signed
#: multipliers a plan may have and be accepted at once (within ``tol`` only when no set
#: without those rows verifies: :meth:`ActiveSetCheck._search`).  At the check's ``tol``
#: itself, OSQP's point through qpsolvers, 1.3e-3 off in a flat direction, passed the
#: stationarity test scaled by ``|g| = 5e3``, the soft limits' weights.
ROUNDING = 1e-3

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
    ``[z; lambda] = K [g; d]`` with ``K`` computed once per active set.  Signs are folded
    in, exactly (each factor is +-1): the columns of ``d`` read the step's signed bounds
    ``sb = [hi; -lo]`` (:meth:`ActiveSetCheck.refine`), and the rows of ``lambda`` give
    ``w lambda`` (``w = -1`` at a lower bound, else 1), so a right sign is ``w lambda >= 0``,
    and ``RAT = C_A^T diag(w)`` gives ``C_A^T lambda`` from them (for a small ``C``,
    ``HRA = [H, RAT]`` gives ``H z + C_A^T lambda`` in one product).  The candidate is
    judged by the same primal, dual and stationarity tests as the general way, on its own
    vectors.
    """

    __slots__ = ("K", "idx", "RAT", "HRA", "signed", "w", "A", "rows", "nz", "nbytes")

    def __init__(self, K: np.ndarray, idx: np.ndarray, RAT: np.ndarray,
                 HRA: np.ndarray | None, signed: np.ndarray | None, w: np.ndarray,
                 A: np.ndarray, rows: np.ndarray) -> None:
        self.K, self.idx, self.RAT, self.HRA = K, idx, RAT, HRA
        self.signed, self.w, self.A, self.rows = signed, w, A, rows
        self.nz = RAT.shape[0]
        self.nbytes = K.nbytes + (RAT if HRA is None else HRA).nbytes

    @classmethod
    def build(cls, check: ActiveSetCheck, side: np.ndarray) -> _Map | None:
        """The map of the active set ``side`` (+1 upper, -1 lower, 2 equality, 0 inactive).

        None when its system is ill-conditioned: that set always goes the general way.
        """
        A = np.flatnonzero(side)
        sA = side[A]
        Hinv = check._Hinv
        nz, k = Hinv.shape[0], A.size
        low = sA == -1
        w = 1.0 - 2.0 * low  # -1 at a lower bound, else 1: the sign folded in (exact)
        K = np.empty((nz + k, nz + k))
        if k:
            # with P_A = H^{-1} C_A^T: S = C_A H^{-1} C_A^T = Y^T Y, a block of the
            # precomputed C H^{-1} C^T; lambda = -S^{-1} (d + P_A^T g), z = -H^{-1} g - P_A lambda
            S = check._RHR.take(A, axis=0).take(A, axis=1)
            if not check._RHR_finite and not np.isfinite(S).all():
                return None
            c, info = dpotrf(S, lower=1, clean=1)
            if info != 0:
                return None
            Sinv, info = dpotrs(c, np.eye(k), lower=1)
            # 1-norm condition number (exact for the inverse computed)
            if info != 0 or (_MAX(_SUM(np.abs(S), axis=0)) * _MAX(_SUM(np.abs(Sinv), axis=0))
                             > _MAP_COND):
                return None
            PA = check._HinvRT.take(A, axis=1)
            PS = PA @ Sinv
            # K = [[P_A S^-1 P_A^T - H^-1, P_A S^-1], [-S^-1 P_A^T, -S^-1]], its d columns
            # times w (d read from sb = [hi; -lo]) and its lambda rows times w
            np.subtract(PS @ PA.T, Hinv, out=K[:nz, :nz])
            np.multiply(PS, w, out=K[:nz, nz:])
            np.negative(K[:nz, nz:].T, out=K[nz:, :nz])
            np.multiply(Sinv, np.multiply.outer(-w, w), out=K[nz:, nz:])
        else:
            np.negative(Hinv, out=K)
        if not np.isfinite(K).all():
            return None
        if check._Rs is None:  # a large C: H z comes from the product [C; H] z
            HRA, RAT = None, check._RT.take(A, axis=1)
            RAT *= w
        else:  # H kept beside C_A^T w (a small C: a few kB a set)
            HRA = np.empty((nz, nz + k))
            HRA[:, :nz] = check.H
            np.multiply(check._RT.take(A, axis=1), w, out=HRA[:, nz:])
            RAT = HRA[:, nz:]
        signed = np.flatnonzero(sA != 2) if (sA == 2).any() else None
        rows = A - check.nb
        rows.flags.writeable = False  # shared by the verdicts of this set
        # d: the active bound of each row, the lower one where only it is met
        idx = np.concatenate((check._nz_range, nz + A + check.rows.shape[0] * low))
        return cls(K, idx, RAT, HRA, signed, w, A, rows)

    def verdict(self, check: ActiveSetCheck, E: np.ndarray, x: np.ndarray) -> Verdict | None:
        """The accepted candidate of this set, or None (then the general way decides).

        ``E = [g; sb]`` (:meth:`ActiveSetCheck.refine`).  Each test first compares the
        unscaled residual with ``tol`` (every scale is at least 1, so passing it passes
        the test); only a candidate that fails that bound is judged by the scaled test.
        """
        nz, tol = self.nz, check.tol
        out = self.K.dot(E.take(self.idx))
        z = out[:nz]
        Rs, HRA = check._Rs, self.HRA
        if Rs is None or HRA is None:  # a large C: [C z; H z] in one product
            rh = check._RH.dot(z)
            nr = rh.size - nz
            gap = (E[nz:].reshape(2, nr) - check._sgn * rh[:nr]).reshape(-1)
        else:  # a small C: [C; -C] z
            gap = E[nz:] - Rs.dot(z)
        # gap = [hi - rz; rz - lo], >= 0 where feasible
        if not gap[gap.argmin()] >= -tol and not self._primal(E, gap) <= tol:
            return None
        lw = out[nz:]
        s = lw if self.signed is None else lw.take(self.signed)
        strict = tol * ROUNDING  # a wrong-signed multiplier beyond rounding: the general way
        if s.size and not -s[s.argmin()] <= strict and not self._dual(E, s) <= strict:
            return None
        if Rs is None or HRA is None:
            grad = rh[nr:] + E[:nz]
            grad += self.RAT.dot(lw)
        else:
            grad = HRA.dot(out)
            grad += E[:nz]
        if not grad.dot(grad) <= tol * tol and not self._stationarity(check.H, E, z,
                                                                     grad) <= tol:
            return None
        return Verdict._lazy(z.copy(), self.A.size, self.rows,
                             (self.residuals, check.H, E, out, gap, grad, x))

    @staticmethod
    def _primal(E: np.ndarray, gap: np.ndarray) -> float:
        nz = E.size - gap.size
        scale = np.clip(np.abs(E[nz:]), 1.0, 1e300)
        p = float(_MAX(-gap / scale, initial=0.0))  # -inf at an infinite bound; NaN: rejected
        return p if p == p else float("inf")

    def _dual(self, E: np.ndarray, s: np.ndarray) -> float:
        gscale = max(1.0, float(_MAX(np.abs(E[: self.nz]), initial=0.0)))
        return max(float(_MAX(-s, initial=0.0)) / gscale, 0.0)

    def _stationarity(self, H: np.ndarray, E: np.ndarray, z: np.ndarray,
                      grad: np.ndarray) -> float:
        gscale = max(1.0, float(_MAX(np.abs(E[: self.nz]), initial=0.0)))
        Hz = H @ z
        stat = float(_MAX(np.abs(grad), initial=0.0)) / max(
            gscale, float(_MAX(np.abs(Hz), initial=0.0)))
        return stat if np.isfinite(grad).all() else float("inf")

    def residuals(self, f: tuple[Any, ...], H: np.ndarray, E: np.ndarray, out: np.ndarray,
                  gap: np.ndarray, grad: np.ndarray, x: np.ndarray) -> tuple[Any, ...]:
        """The fields ``f`` of an accepted :class:`Verdict` with its residuals filled in.

        From the candidate's own vectors kept at the check (``out = [z; w lambda]``,
        ``gap``, ``grad``; ``x`` the solver's point).
        """
        nz = self.nz
        z, lw = out[:nz], out[nz:]
        s = lw if self.signed is None else lw.take(self.signed)
        moved = float(_MAX(np.abs(z - x), initial=0.0)) / max(
            1.0, float(_MAX(np.abs(z), initial=0.0)))
        return (f[0], f[1], f[2], max(self._primal(E, gap), 0.0), self._dual(E, s),
                self._stationarity(H, E, z, grad), f[6], f[7], moved, f[9], self.w * lw)
