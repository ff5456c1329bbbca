"""The limit rows of the condensed QP, built once per controller (DESIGN.md, "Limits").

For a plan ``v`` (increments or amplitudes over the control horizon) and slacks ``s``:

* the box on ``v`` (the increments of the incremental form, the amplitudes of the
  positional one);
* the hard rows of the other input limit, ``l0 - O u_{k-1} <= T v <= u0 - O u_{k-1}``;
* the output rows, per limited channel ``c`` and each predicted step ``j`` whose row of
  ``G`` is live (the moves can change it): ``G_r v + s >= y_min - f_r`` and
  ``G_r v - s <= y_max - f_r``, one slack per row when the limit is soft, none when hard.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .limits import ResolvedLimits
from .predictor import Predictor

__all__ = ["LimitRows", "first_reachable", "limit_rows", "verification_rows"]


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


@dataclass(frozen=True)
class LimitRows:
    """The constant limit structure of one problem (all arrays built once)."""

    to_u: np.ndarray  #: u_plan = to_u v + u_offset u_{k-1}
    u_offset: np.ndarray
    lb: np.ndarray  #: box on z = [v; s] (slacks >= 0)
    ub: np.ndarray
    C: np.ndarray  #: the limit rows (hard input rows first, then the output rows)
    l0: np.ndarray  #: their constant bounds
    u0: np.ndarray
    row_O: np.ndarray  #: the hard rows' bounds move by -row_O u_{k-1}
    row_channel: np.ndarray  #: the input of each amplitude row (incremental form)
    m_hard: int
    f_idx: np.ndarray  #: flat prediction index of each output row (bounds move by -f)
    slack_rows: np.ndarray  #: flat prediction index (j * ny + c) of each slack
    ns: int


def _input_rows(P: Predictor, lim: ResolvedLimits | None, nv: int):
    """Box, hard input rows and the plan-to-amplitude maps of either form."""
    Nu, nu = P.Nu, P.nu
    inf = np.inf
    lower = np.kron(np.tril(np.ones((Nu, Nu))), np.eye(nu))  # u_plan = L du + E u_prev
    E = np.tile(np.eye(nu), (Nu, 1))
    first = np.zeros((Nu * nu, nu))
    first[:nu] = np.eye(nu)
    diff = np.eye(nv) - np.eye(nv, k=-nu)  # du_plan = D u - first u_prev
    incremental = P.form == "incremental"
    to_u, u_offset = (lower, E) if incremental else (np.eye(nv), np.zeros((nv, nu)))
    if lim is None:
        empty = np.zeros(0)
        return (to_u, u_offset, np.full(nv, -inf), np.full(nv, inf), np.zeros((0, nv)),
                np.zeros((0, nu)), empty, empty, np.zeros(0, dtype=int))
    du_lo, du_hi = np.tile(lim.du_min, Nu), np.tile(lim.du_max, Nu)
    u_lo, u_hi = np.tile(lim.u_min, Nu), np.tile(lim.u_max, Nu)
    if incremental:
        sel = np.nonzero(np.isfinite(u_lo) | np.isfinite(u_hi))[0]
        return (to_u, u_offset, du_lo, du_hi, lower[sel], E[sel], u_lo[sel], u_hi[sel],
                sel % nu)
    sel = np.nonzero(np.isfinite(du_lo) | np.isfinite(du_hi))[0]
    return (to_u, u_offset, u_lo, u_hi, diff[sel], -first[sel], du_lo[sel], du_hi[sel],
            np.zeros(0, dtype=int))


def limit_rows(P: Predictor, lim: ResolvedLimits | None) -> LimitRows:
    """Every limit of a controller as constant rows of its QP (module docstring)."""
    nv, N, ny = P.nv, P.N, P.ny
    inf = np.inf
    to_u, u_offset, lo_box, hi_box, row_T, row_O, row_lo, row_hi, row_channel = (
        _input_rows(P, lim, nv))
    m_hard = row_T.shape[0]
    G = P.G
    G_scale = max(1.0, float(np.abs(G).max(initial=0.0)))
    y_min = np.full(ny, -inf) if lim is None else lim.y_min
    y_max = np.full(ny, inf) if lim is None else lim.y_max
    hard = np.zeros(ny, dtype=bool) if lim is None else lim.y_hard
    channels = np.zeros(0, dtype=int) if lim is None else lim.y_channels
    y_from = 0 if lim is None else lim.y_from
    reach = {int(c): np.arange(first_reachable(G[c::ny, : P.nu], G_scale, y_from), N) * ny + c
             for c in channels}
    soft = [reach[int(c)] for c in channels if not hard[c]]
    slack_rows = np.concatenate(soft) if soft else np.zeros(0, dtype=int)
    ns = int(slack_rows.size)
    nz = nv + ns
    blocks, lo_y, hi_y, f_idx = [], [], [], []
    first_slack = nv
    for c in channels:
        idx = reach[int(c)]
        for bound, s in ((y_min[c], 1.0), (y_max[c], -1.0)):
            if not np.isfinite(bound) or not idx.size:
                continue
            rows = np.zeros((idx.size, nz))
            rows[:, :nv] = G[idx]
            if not hard[c]:
                rows[:, first_slack : first_slack + idx.size] = s * np.eye(idx.size)
            blocks.append(rows)
            lo_y.append(np.full(idx.size, bound if s > 0 else -inf))
            hi_y.append(np.full(idx.size, bound if s < 0 else inf))
            f_idx.append(idx)
        if not hard[c]:
            first_slack += idx.size
    C_hard = np.hstack([row_T, np.zeros((m_hard, ns))])
    return LimitRows(
        to_u=to_u, u_offset=u_offset,
        lb=np.concatenate([lo_box, np.zeros(ns)]),
        ub=np.concatenate([hi_box, np.full(ns, inf)]),
        C=np.vstack([C_hard] + blocks) if blocks else C_hard,
        l0=np.concatenate([row_lo] + lo_y) if lo_y else np.asarray(row_lo, dtype=float),
        u0=np.concatenate([row_hi] + hi_y) if hi_y else np.asarray(row_hi, dtype=float),
        row_O=row_O, row_channel=row_channel, m_hard=m_hard,
        f_idx=np.concatenate(f_idx) if f_idx else np.zeros(0, dtype=int),
        slack_rows=slack_rows, ns=ns,
    )


def verification_rows(C: np.ndarray, lb: np.ndarray, ub: np.ndarray, l0: np.ndarray,
                      u0: np.ndarray, m: int) -> tuple[np.ndarray, ...]:
    """``(V, idx, sign, c_box)``: rows ``V z <= c`` for every finite bound (read-only).

    The box rows ``lb <= z <= ub`` come first (``c_box``), then the first ``m`` rows of
    ``l <= C z <= u``, whose right side is ``sign * [l; u][idx]`` per step (the pattern of
    finite bounds is that of ``l0, u0``).
    """
    nz, M = C.shape[1], C.shape[0]
    eye = np.eye(nz)
    lbf = np.nonzero(np.isfinite(lb))[0]
    ubf = np.nonzero(np.isfinite(ub))[0]
    lf = np.nonzero(np.isfinite(l0[:m]))[0]
    uf = np.nonzero(np.isfinite(u0[:m]))[0]
    V = np.ascontiguousarray(np.vstack([-eye[lbf], eye[ubf], -C[lf], C[uf]]))
    c_box = np.concatenate([-lb[lbf], ub[ubf]])
    idx = np.concatenate([lf, M + uf])
    sign = np.concatenate([-np.ones(lf.size), np.ones(uf.size)])
    for a in (V, idx, sign, c_box):
        a.flags.writeable = False
    return V, idx, sign, c_box
