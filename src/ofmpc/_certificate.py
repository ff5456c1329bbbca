"""The solver's own multipliers as a certificate of optimality: the check's first test.

An active-set solver (DAQP) ends on the equality-constrained optimum of its working set
and returns the multipliers of that set, exactly zero on every other row.  Its point ``x``
and multipliers ``y = (y_box, y_rows)`` (the convention of :mod:`ofmpc.solvers.kkt`:
``H x + g + C^T y + y_box = 0``, ``y >= 0`` at an upper bound) are then a certificate that
:class:`~ofmpc.refine.ActiveSetCheck` verifies on the QP's own data, by the tests of its
general way (the module docstring of :mod:`ofmpc.refine`) at rounding level,
``tol = ROUNDING kkt_tol`` (1e-12 by default: the solver's point is taken as it is only
where it is the optimum to rounding), each first applied unscaled (every scale is at least
1, so passing unscaled passes the scaled test; for a point solved in units of ``s``, the
primal and complementarity tests at ``min(s tol, kkt_tol)``, which passes both theirs):

* primal: every row within ``tol`` of its bounds (``gap = [hi - r; r - lo] >= -tol``;
  where that fails, each row within ``tol`` relative to its rounding scale ``max(1,
  |bound|, ||R_i||_1 max|x|, s)``: the size of its bound and of its terms at the size of
  the point (a solve leaves each entry off by the rounding of the whole point), and the
  unit ``s`` of a QP solved in scaled units (:func:`ofmpc._ladder.scaled_solve`), whose
  point is exact at best to ``s`` times the rounding -- rows of bound 0 of data of 3e2
  and 3e3 were met to 2e-12 and 3.4e-12, and scaled by ``max(1, |bound|)`` alone the test
  refused DAQP's points of such data on up to half the QP steps, sending them the general
  way; never beyond the check's own ``kkt_tol`` relative to ``max(1, |bound|)``);
* dual signs and complementarity in one test: a multiplier ``> 0`` only where its row is
  on its upper bound within ``tol``, ``< 0`` only on its lower one (an equality row takes
  either sign; scaled as the primal test); so every row off its bound has a multiplier of
  exactly zero;
* stationarity: ``||H x + g + C^T y||_2 <= tol``, and where that fails, each equation
  within ``tol`` of the size of its own terms, ``max(1, |g_i| + (|H| |x| + |R^T| |y|)_i)``
  (one product with ``|[H, R^T]|``, built at set-up; a scale common to all equations,
  such as ``max|g|``, passed OSQP's point 1.3e-3 off in a flat direction: the soft
  limits' weights, 5e3, set it).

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

from ._activeset import _MAX, ROUNDING, Verdict, _Map
from ._eqsolve import stationarity

if TYPE_CHECKING:
    from .refine import ActiveSetCheck

__all__ = ["ROUNDING", "certified", "certifier"]

#: Largest stacked product ``[[H, R^T], [0, I], [0, -I]]`` (entries) used as one matrix;
#: beyond it ``H x + R^T y`` and ``[y; -y]`` are formed apart (the identity blocks would
#: cost more than the call they save).
_STACK_MAX = 4096


def certifier(H: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, bool, np.ndarray]:
    """The certificate's product matrices for ``H`` and the check's rows ``R``.

    ``[[H, R^T], [0, I], [0, -I]]`` (``stacked``: ``M [x; y] = [H x + R^T y; y; -y]``) when
    small, else ``[H, R^T]``; and ``|[H, R^T]|``, whose product with ``|[x; y]|`` gives
    the terms' sizes of each stationarity equation.
    """
    nz, nr = H.shape[0], rows.shape[0]
    top = np.ascontiguousarray(np.hstack([H, rows.T]))
    size = np.abs(top)
    stacked = (nz + 2 * nr) * (nz + nr) <= _STACK_MAX
    if not stacked:
        return top, False, size
    eye = np.eye(nr)
    low = np.hstack([np.zeros((2 * nr, nz)), np.vstack([eye, -eye])])
    return np.ascontiguousarray(np.vstack([top, low])), True, size


def certified(check: ActiveSetCheck, x: np.ndarray, g: np.ndarray, E: np.ndarray,
              gap: np.ndarray, duals: tuple[Any, Any], unit: float = 1.0) -> Verdict | None:
    """The verdict on ``x`` by the solver's multipliers ``duals``, or None (module docstring).

    ``E = [g; hi; -lo]`` and ``gap = [hi - R x; R x - lo]`` (flat) as
    :meth:`ActiveSetCheck.refine` formed them; ``unit``: the scale ``x`` was solved in.
    """
    y_box, y_rows = duals
    if type(y_box) is not np.ndarray or type(y_rows) is not np.ndarray:
        return None
    nz, nb = x.size, check.nb
    if y_box.shape != (nz,) or y_rows.shape != (check.rows.shape[0] - nb,):
        return None
    tol = check.tol * ROUNDING
    # every row's rounding scale is at least max(1, unit), the general way's at least 1: a
    # row within `first` passes both, so the scales are formed only where one is not
    first = min(tol * unit, check.tol) if unit > 1.0 else tol
    scale = None
    if gap.size and not gap[gap.argmin()] >= -first:
        scale = _row_scale(check, E, x, unit)
        if not _MAX(-gap / scale, initial=0.0) <= tol or not _Map._primal(E, gap) <= check.tol:
            return None  # (NaN fails)
    xy = np.concatenate((x, y_box, y_rows) if nb == nz else (x, y_box.take(check._box), y_rows))
    M, stacked, size = check._cert
    out = M.dot(xy)
    if stacked:  # out = [H x + R^T y; y; -y]
        y2 = out[nz:]
    else:
        y = xy[nz:]
        y2 = np.concatenate((y, np.negative(y)))
    side = y2 > 0.0
    on = gap[side]  # the gap of each multiplier's own side
    if on.size and not on[on.argmax()] <= first:
        if scale is None:
            scale = _row_scale(check, E, x, unit)
        if not _MAX(on / scale[side], initial=0.0) <= tol or not _MAX(
                on / np.clip(np.abs(E[nz:][side]), 1.0, 1e300), initial=0.0) <= check.tol:
            return None  # (inf / 1e300: refused)
    grad = out[:nz]
    grad += g
    if not grad.dot(grad) <= tol * tol and not _per_equation(size, grad, g, xy) <= tol:
        return None
    return Verdict._lazy(x.copy(), None, None, (_residuals, check, E, gap, xy))


def _row_scale(check: ActiveSetCheck, E: np.ndarray, x: np.ndarray,
               unit: float) -> np.ndarray:
    """Each row's rounding scale in ``gap = [hi - R x; R x - lo]``.

    ``max(1, |bound|, ||R_i||_1 max|x|, unit)`` (``E = [g; hi; -lo]``): the size of the
    row's bound, of its terms were each entry of ``x`` as large as the largest (a solve
    leaves each entry off by the rounding of the whole point, not of itself: a row of
    moves summing to 1e-12, of data of 3e2, was met to 2e-12), and the unit the point was
    solved in (a point solved in units of ``s``, :func:`ofmpc._ladder.scaled_solve`, is
    exact at best to ``s`` times the rounding).  At an infinite bound ``1e300`` (a
    finite gap there is refused).
    """
    xmax = float(_MAX(np.abs(x), initial=0.0))
    size = np.maximum(np.abs(E[x.size :]), check._row_norms * xmax)
    return np.clip(size, max(1.0, unit), 1e300)


def _per_equation(size: np.ndarray, grad: np.ndarray, g: np.ndarray,
                  xy: np.ndarray) -> float:
    """:func:`ofmpc._eqsolve.stationarity`'s measure of ``grad = H x + g + R^T y``.

    ``max_i |grad_i| / max(1, |g_i| + (|H| |x| + |R^T| |y|)_i)`` with ``size = |[H, R^T]|``
    (built at set-up): one product with ``|[x; y]|``, where rows of zero multiplier add
    nothing, in place of the active rows' gathered ``|R_A^T| |y_A|``.  Large data fail the
    unscaled norm, so every QP step of theirs takes this test (3e3: 45 of 384 paper-limits
    steps, 1045 of 1048 mimo4 steps): 4.6-8.4 us, against 14-24 gathered
    (``benchmarks/per_equation.py``).  NaN fails.
    """
    scale = size.dot(np.abs(xy))
    scale += np.abs(g)
    np.maximum(scale, 1.0, out=scale)
    return float(_MAX(np.abs(grad) / scale, initial=0.0))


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
