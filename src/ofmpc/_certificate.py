"""The solver's own multipliers as a certificate of optimality: the check's first test.

An active-set solver (DAQP) ends on the equality-constrained optimum of its working set
and returns the multipliers of that set, exactly zero on every other row.  Its point ``x``
and multipliers ``y = (y_box, y_rows)`` (the convention of :mod:`ofmpc.solvers.kkt`:
``H x + g + C^T y + y_box = 0``, ``y >= 0`` at an upper bound) are then a certificate that
:class:`~ofmpc.refine.ActiveSetCheck` verifies on the QP's own data, by the tests of its
general way (the module docstring of :mod:`ofmpc.refine`) at rounding level,
``tol = ROUNDING kkt_tol`` (1e-12 by default: the solver's point is taken as it is only
where it is the optimum to rounding), each first applied unscaled (every scale is at least
1, so passing unscaled passes the scaled test):

* primal: every row within ``tol`` of its bounds (``gap = [hi - r; r - lo] >= -tol``;
  where that fails, each row relative to ``max(1, |bound|)``);
* dual signs and complementarity in one test: a multiplier ``> 0`` only where its row is
  on its upper bound within ``tol``, ``< 0`` only on its lower one (an equality row takes
  either sign); so every row off its bound has a multiplier of exactly zero;
* stationarity: ``||H x + g + C^T y||_2 <= tol``, and where that fails, each equation
  within ``tol`` of the size of its own terms, ``max(1, |g_i| + (|H| |x| + |R^T| |y|)_i)``
  (a scale common to all equations, such as ``max|g|``, passed OSQP's point 1.3e-3 off in
  a flat direction: the soft limits' weights, 5e3, set it).

A point that passes is accepted as it is: it meets the conditions the general way asks of
its refined plan, which on the same active set differs from it by rounding (the tests
compare the two).  One that fails any test goes the general way, which then decides as
without the certificate.  The residuals of the accepted :class:`Verdict` are computed when
first read.  Per step about ten numpy calls: one concatenation ``[x; y]``, one product
that gives ``H x + C^T y`` and ``[y; -y]``, the comparisons.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ._activeset import ROUNDING, Verdict, _Map
from ._eqsolve import stationarity

if TYPE_CHECKING:
    from .refine import ActiveSetCheck

__all__ = ["ROUNDING", "certified", "certifier"]

#: Largest stacked product ``[[H, R^T], [0, I], [0, -I]]`` (entries) used as one matrix;
#: beyond it ``H x + R^T y`` and ``[y; -y]`` are formed apart (the identity blocks would
#: cost more than the call they save).
_STACK_MAX = 4096


def certifier(H: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, bool]:
    """The certificate's product matrix for ``H`` and the check's rows ``R``.

    ``[[H, R^T], [0, I], [0, -I]]`` (``stacked``: ``M [x; y] = [H x + R^T y; y; -y]``) when
    small, else ``[H, R^T]``.
    """
    nz, nr = H.shape[0], rows.shape[0]
    top = np.ascontiguousarray(np.hstack([H, rows.T]))
    stacked = (nz + 2 * nr) * (nz + nr) <= _STACK_MAX
    if not stacked:
        return top, False
    eye = np.eye(nr)
    low = np.hstack([np.zeros((2 * nr, nz)), np.vstack([eye, -eye])])
    return np.ascontiguousarray(np.vstack([top, low])), True


def certified(check: ActiveSetCheck, x: np.ndarray, g: np.ndarray, E: np.ndarray,
              gap: np.ndarray, duals: tuple[Any, Any]) -> Verdict | None:
    """The verdict on ``x`` by the solver's multipliers ``duals``, or None (module docstring).

    ``E = [g; hi; -lo]`` and ``gap = [hi - R x; R x - lo]`` (flat) as
    :meth:`ActiveSetCheck.refine` formed them.
    """
    y_box, y_rows = duals
    if type(y_box) is not np.ndarray or type(y_rows) is not np.ndarray:
        return None
    nz, nb = x.size, check.nb
    if y_box.shape != (nz,) or y_rows.shape != (check.rows.shape[0] - nb,):
        return None
    tol = check.tol * ROUNDING
    if gap.size and not gap[gap.argmin()] >= -tol and not _Map._primal(E, gap) <= tol:
        return None  # (NaN fails)
    xy = np.concatenate((x, y_box, y_rows) if nb == nz else (x, y_box.take(check._box), y_rows))
    M, stacked = check._cert
    out = M.dot(xy)
    if stacked:  # out = [H x + R^T y; y; -y]
        y2 = out[nz:]
    else:
        y = xy[nz:]
        y2 = np.concatenate((y, np.negative(y)))
    side = y2 > 0.0
    on = gap[side]  # the gap of each multiplier's own side
    if on.size and not on[on.argmax()] <= tol:
        on = on / np.clip(np.abs(E[nz:][side]), 1.0, 1e300)  # (inf / 1e300: refused)
        if not on[on.argmax()] <= tol:
            return None
    grad = out[:nz]
    grad += g
    if not grad.dot(grad) <= tol * tol and not _stationarity(check, x, g, xy) <= tol:
        return None
    return Verdict._lazy(x.copy(), None, None, (_residuals, check, E, gap, xy))


def _stationarity(check: ActiveSetCheck, x: np.ndarray, g: np.ndarray,
                  xy: np.ndarray) -> float:
    """:func:`ofmpc._eqsolve.stationarity` of ``x`` with the multipliers ``y`` of ``xy``.

    ``xy = [x; y]``; the active rows are those where ``y != 0``.
    """
    y = xy[x.size :]
    A = np.flatnonzero(y)
    return stationarity(check._terms, x, g, A, y[A])


def _residuals(f: tuple[Any, ...], check: ActiveSetCheck, E: np.ndarray, gap: np.ndarray,
               xy: np.ndarray) -> tuple[Any, ...]:
    """The fields ``f`` of a certified :class:`Verdict` with its residuals filled in.

    The active rows are those with a nonzero multiplier (the solver's working set); the
    wrong-sign measure is zero by the test; the solver's point is the plan (moved 0);
    the stationarity residual is :func:`_stationarity`'s.
    """
    nz = check.H.shape[0]
    y = xy[nz:]
    A = np.flatnonzero(y)
    rows = A - check.nb
    rows.flags.writeable = False
    return (f[0], f[1], f[2], max(_Map._primal(E, gap), 0.0), 0.0,
            _stationarity(check, xy[:nz], E[:nz], xy), f[6], int(A.size), 0.0,
            rows, y[A])
