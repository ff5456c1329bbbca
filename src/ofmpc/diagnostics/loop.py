"""The checks of the loop of the unconstrained law, its conditioning, horizons and dead times.

Each ``_check(c)`` takes the :class:`.context.Context` and returns an
:data:`.context.Outcome`; :func:`closed_loop_matrices` and :func:`dead_times` are public.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np

from .. import blocking
from ..exceptions import ConfigurationError
from ..lti import loop_margins
from ..models import ARXModel
from .context import Context, Controller, Outcome, outputs

__all__ = ["CHECKS", "closed_loop_matrices", "dead_times"]


def _conditioning(c: Context) -> Outcome:
    s = np.linalg.svd(c.mpc.problem.A_v, compute_uv=False)
    cond = float((s[0] / s[-1]) ** 2) if s[-1] > 0 else np.inf
    uses_qp = c.mpc.qp is not None
    warn, err = (1e8, 1e12) if uses_qp else (1e12, 1e16)
    text = f"cond(H) = {cond:.3g} for H = A_v^T A_v (the QR path works on A_v: {cond**0.5:.3g})"
    if cond > err:
        return "error", f"{text}; expected below {err:.0e}: raise Qu, shorten N or rescale", cond
    if cond > warn:
        who = "QP backends" if uses_qp else "the QR solve"
        return "warning", f"{text}; above {warn:.0e} {who} may lose accuracy: raise Qu", cond
    return "info", text, cond


def closed_loop_matrices(mpc: Controller) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gam)`` of the loop of the unconstrained law with the model as the plant.

    The loop is ``s_{k+1} = Phi s_k + Gam w`` for a constant reference ``w``.

    The loop state ``s_k`` is the controller's history ``h_k`` (layout of its predictor)
    for an ARX model, whose outputs are a function of it (eq. (4)), and ``[x_k; h_k]``
    for a state-space model (``x`` the plant's state, ``x_{k+1} = A x_k + B u_k``,
    ``y_k = C x_k``).  The law is the first move of eq. (31), ``v_0 = F [w; h_k]`` with
    ``F = (R1^{-1} K_c1)_{1:nu}``, applied as ``u_k = u_{k-1} + v_0`` (incremental,
    eq. (32)) or ``u_k = v_0`` (positional); the controller's own ``push_input`` and
    ``measure`` carry the history to the next sample.
    """
    pred = mpc.predictor
    model: Any = mpc.model  # an ARXModel or a StateSpaceModel
    ny = pred.ny
    F = mpc.unconstrained_gain(first_move=True)
    arx = isinstance(model, ARXModel)
    nx = 0 if arx else int(model.A.shape[0])
    size = pred.history_size
    basis = np.eye(ny + nx + size)  # columns: w, x (state space), h
    out = np.empty((nx + size, basis.shape[1]))
    for col in range(basis.shape[1]):
        w, x, h = np.split(basis[:, col], [ny, ny + nx])
        h = h.copy()
        v0 = F @ np.concatenate([w, h])
        u = h[pred.input_slice] + v0 if pred.form == "incremental" else v0
        if arx:
            n = pred.n
            y_past = pred.split_history(h)[0][:n].copy()  # y_k .. y_{k-n+1}
            pred.push_input(h, u)
            u_hist = pred.split_history(h)[1]  # u_k .. u_{k-n+1}
            x_next = np.zeros(0)
            y_next = sum(model.B[i] @ u_hist[i] - model.A[i] @ y_past[i] for i in range(n))
        else:
            pred.push_input(h, u)
            x_next = model.A @ x + model.B @ u
            y_next = model.C @ x_next
        nxt = np.empty(size)
        if arx or not getattr(pred, "measured", False):
            pred.measure(h, nxt, y_next, True)
        else:
            cast(Any, pred).measure(h, nxt, y_next, True, x=x_next)  # StateSpacePredictor
        out[:, col] = np.concatenate([x_next, nxt])
    return out[:, ny:], out[:, :ny]


def _closed_loop(c: Context) -> Outcome:
    mpc = c.mpc
    eig = np.linalg.eigvals(closed_loop_matrices(mpc)[0])
    # inputs the steady state does not see (nu > rank G(1)) can rest anywhere: as many
    # eigenvalues of the incremental loop sit at exactly 1 (neutral, not unstable)
    neutral = 0
    if mpc.form == "incremental" and c.G0 is not None:
        neutral = mpc.nu - int(np.linalg.matrix_rank(c.G0))
    note = ""
    if neutral:
        at_one = np.argsort(np.abs(eig - 1.0))[:neutral]
        if np.all(np.abs(eig[at_one] - 1.0) < 1e-6):
            eig = np.delete(eig, at_one)
            note = (
                f" ({neutral} eigenvalue{'s' * (neutral > 1)} at 1 left out: input "
                "directions without steady-state effect, neutral)"
            )
    rho = float(np.max(np.abs(eig))) if eig.size else 0.0
    text = f"spectral radius {rho:.6g} of the unconstrained law on the model{note}"
    if rho >= 1.0 - 1e-9:
        msg = (
            f"{text}; expected < 1: the nominal loop is unstable: lengthen N, "
            "raise Qu or check the model"
        )
        return "error", msg, rho
    if rho > 0.995:
        tau = -1.0 / np.log(rho)
        return "warning", f"{text}: stable but slow (time constant ~{tau:.0f} samples)", rho
    return "info", f"{text} (< 1: stable)", rho


def _margins(c: Context) -> Outcome:
    """Report the loop's robustness margins as information.

    The classic guidelines (``M_s <= 2``, i.e. 6 dB; GM >= 2, 6 dB; PM >= 30 deg) are
    named when the loop falls short of them: they are rules of thumb, not faults, and the
    closed-loop stability has its own check.
    """
    try:
        m = loop_margins(cast(Any, c.mpc), points=1000)
    except ConfigurationError as exc:
        return "info", f"not computed: {exc}", None
    ms, gm, pm = m["sensitivity_peak"], m["gain_margin"], m["phase_margin"]
    gm_db = 20.0 * np.log10(gm) if np.isfinite(gm) else np.inf
    kind = "disk bounds for all inputs at once" if m["bounds"] else "at the plant input"
    text = (f"sensitivity peak Ms = {ms:.4g}, gain margin {gm:.4g} ({gm_db:.3g} dB), phase "
            f"margin {pm:.4g} deg ({kind}; loop of the unconstrained law with the model)")
    if ms > 2.0 or (not m["bounds"] and (gm < 2.0 or pm < 30.0)):
        text += ("; below the usual guidelines Ms <= 2, GM >= 2 (6 dB), PM >= 30 deg: little "
                 "robustness to model error (raise Qu, lengthen N, or a noise filter T)")
    return "info", text, ms


def _steady_state_gain(c: Context) -> Outcome:
    ny, nu = c.mpc.ny, c.mpc.nu
    if c.G0 is None:
        msg = (
            "integrating model (I + sum A_i is singular): the steady-state gain "
            "is infinite; rank not checked"
        )
        return "info", msg, None
    rank = int(np.linalg.matrix_rank(c.G0))
    cond = float(np.linalg.cond(c.G0)) if rank else np.inf
    text = f"rank {rank} of the {ny}x{nu} steady-state gain (ny = {ny})"
    if rank < ny:
        msg = (
            f"{text}; expected {ny}: only {rank} output direction(s) can "
            "follow an arbitrary constant reference, the others keep an "
            "offset"
        )
        return "warning", msg, rank
    if cond > 1e6:
        return "warning", f"{text}, condition {cond:.3g}: some references need huge inputs", rank
    return "info", f"{text}, condition {cond:.3g}", rank


def dead_times(mpc: Controller) -> np.ndarray:
    """Input dead times in samples.

    ``y_{k+d+1}`` is the first output that ``u_k`` moves (the smallest over the outputs);
    ``-1`` for an input with no effect at all.

    From the leading zero ``B_i`` of an ARX model; for another model from the first
    move's column of the predictor's ``G`` (so ``-1`` there means no effect within N).
    """
    nu, ny = mpc.nu, mpc.ny
    if isinstance(mpc.model, ARXModel):
        first = np.any(mpc.model.B != 0.0, axis=1)  # (n, nu): B_i moves some output
    else:
        first = np.any(mpc.predictor.G[:, :nu].reshape(mpc.N, ny, nu) != 0.0, axis=1)
    out = np.full(nu, -1)
    for j in range(nu):
        nz = np.nonzero(first[:, j])[0]
        if nz.size:
            out[j] = int(nz[0])
    return out


def _dmin(c: Context) -> int:
    live = c.dead[c.dead >= 0]
    return int(live.min()) if live.size else 0


def _horizon(c: Context) -> Outcome:
    N, d, dmin = c.mpc.N, c.dead, _dmin(c)
    per = f" (per input {d.tolist()})" if c.mpc.nu > 1 else ""
    if dmin >= N or not np.any(d >= 0):  # (-1 everywhere: no input acts within N)
        shown = f"dead time {dmin}{per}" if np.any(d >= 0) else f"the dead time{per}"
        msg = f"N = {N}; expected N > {shown}: no predicted output depends on any move"
        return "error", msg, float(dmin)
    idle = [j for j in range(c.mpc.nu) if d[j] < 0 or d[j] >= N]
    if idle:
        msg = (
            f"input(s) {idle} move no predicted output within N = {N} (dead "
            f"times per input {d.tolist()}; -1: no effect within N): they stay "
            "at rest"
        )
        return "warning", msg, float(dmin)
    return "info", f"N = {N} > dead time {dmin}{per}", float(dmin)


def _insensitivity(c: Context) -> Outcome:
    No, dmin = c.mpc.No, _dmin(c)
    if No < dmin:
        msg = (
            f"No = {No} < dead time {dmin}: outputs {outputs(No + 1, dmin)} "
            f"cannot be influenced; No = {dmin} would drop them from the cost "
            "with the same plan"
        )
        return "info", msg, float(No)
    if No > dmin:
        msg = (
            f"No = {No} > dead time {dmin}: outputs {outputs(dmin + 1, No)}, "
            "which the moves do influence, are not weighted (intended for "
            "non-minimum-phase plants)"
        )
        return "info", msg, float(No)
    return "info", f"No = {No} = dead time", float(No)


def _control_horizon(c: Context) -> Outcome:
    Nu, dmin = c.mpc.Nu, _dmin(c)
    useful = c.mpc.N - dmin
    if useful <= 0:
        return "info", "no move acts within N (see horizon_vs_dead_time)", float(Nu)
    blocks = getattr(c.mpc.predictor, "blocks", (1,) * Nu)
    if max(blocks[:-1], default=1) > 1:  # move blocking: the moves start at the block starts
        late = int(np.count_nonzero(blocking.starts(blocks) >= useful))
        name = f"Nu = {list(blocks)} ({Nu} blocks)"
        if late:
            return "warning", (
                f"{name}: the last {late} block move(s) act after y_(k+N) (dead time "
                f"{dmin}) and stay zero; expected blocks starting before N - dead time "
                f"= {useful}"), float(Nu)
        return "info", f"{name}: every block starts before N - dead time = {useful}", float(Nu)
    if Nu > useful:
        msg = (
            f"Nu = {Nu}: the last {Nu - useful} move(s) act after y_(k+N) "
            f"(dead time {dmin}) and stay zero; expected Nu <= N - dead time "
            f"= {useful}"
        )
        return "warning", msg, float(Nu)
    return "info", f"Nu = {Nu} <= N - dead time = {useful}", float(Nu)


def _time_budget(c: Context) -> Outcome:
    limit, qp = c.mpc.options["time_limit"], c.mpc.qp
    if qp is None:
        return "info", "no QP backend: the QR solve needs no time budget", limit
    if limit is None:
        return "info", f"no time budget for {qp.name} (step(time_limit=...) sets one)", None
    if not qp.supports_time_limit:
        msg = (
            f"time_limit = {limit:g} s is ignored by {qp.name}, which has no time limit: "
            "only its iteration limit bounds a solve (choose daqp, osqp or clarabel)"
        )
        return "warning", msg, limit
    return "info", f"time_limit = {limit:g} s per solve, honoured by {qp.name}", limit


#: ``(name, check)`` of every controller, in the order of the report.
CHECKS: tuple[tuple[str, Callable[[Context], Outcome]], ...] = (
    ("hessian_conditioning", _conditioning),
    ("closed_loop_stability", _closed_loop),
    ("loop_margins", _margins),
    ("steady_state_gain", _steady_state_gain),
    ("horizon_vs_dead_time", _horizon),
    ("insensitivity_vs_dead_time", _insensitivity),
    ("control_horizon_vs_dead_time", _control_horizon),
    ("time_budget", _time_budget),
)
