"""The checks of the limits.

Two of them run the nominal transient from rest to ``w`` (the model as the plant) on
twins of the controller built with ``mpc.clone(...)``: one with the output limits made
hard (``output_limits_transient``, ``soft_weight``), one without limits.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.optimize

from ..exceptions import OFMPCError
from ..limits import Limits
from ..plants import as_plant
from .context import Context, Outcome, fmt

__all__ = ["CHECKS"]


def _twin(mpc: Any, limits: Limits | None) -> Any:
    """A twin of ``mpc`` at rest with ``limits``, on the default solver chain.

    The default chain and no time budget, as a probe of the configuration should run
    (a user's backend instance is not asked to solve, a busy machine changes nothing).
    """
    return mpc.clone(limits=limits, solver="qr", qp_solver=None, solver_options=None,
                     time_limit=None)


def _nominal_run(twin: Any, model: Any, w: np.ndarray, steps: int,
                 each: Any = None) -> np.ndarray:
    """The outputs of ``twin`` in loop with ``model`` (noise-free) from rest to ``w``.

    ``each(twin)`` is called after every step (to read ``twin.last``).
    """
    plant = as_plant(model)
    plant.reset(np.zeros(twin.nu))
    ys = []
    for _ in range(steps):
        y = plant.output()
        ys.append(y)
        u = twin.step(y, w)
        if each is not None:
            each(twin)
        plant.advance(u)
    return np.array(ys)


def _nominal_transient(c: Context) -> tuple[np.ndarray, float] | None:
    """The nominal transient from rest to ``w`` with the output limits made hard.

    The model is the plant, for ``3 N`` steps.  Returns the outputs and the largest
    multiplier of an output row, in the units of ``J`` (the QP's are ``J/2``); None when it
    cannot run.
    """
    mpc, w = c.mpc, c.w
    if w is None or not isinstance(mpc.limits, Limits) or not c.lim.y_channels.size:
        return None
    worst = [0.0]

    def multipliers(twin: Any) -> None:
        info = twin.last
        v = None if info is None or info.rung != "configured" else info.verdict
        if v is not None and v.rows is not None and v.multipliers is not None:
            on_y = v.rows >= twin.problem.m_hard  # C's rows: inputs first, then outputs
            if np.any(on_y):
                worst[0] = max(worst[0], 2.0 * float(np.abs(v.multipliers[on_y]).max()))

    try:
        twin = _twin(mpc, replace(mpc.limits, y_hard=True))
        ys = _nominal_run(twin, mpc.model, w, 3 * mpc.N, multipliers)
    except OFMPCError:  # a review never fails because of its own probe
        return None
    return ys, worst[0]


def _output_limits_in_transient(c: Context) -> Outcome:
    probe = _nominal_transient(c)
    lim, w = c.lim, c.w
    if probe is None or w is None:
        return "info", "give w (a constant reference) to check the output limits' transient", None
    free_y = _free_transient(c, w)
    span = np.maximum(np.abs(w), 1e-12)
    near = []
    for ch in lim.y_channels:
        peak_hi, peak_lo = free_y[:, ch].max(), free_y[:, ch].min()
        margin = 0.05 * span[ch]
        if peak_hi >= lim.y_max[ch] - margin or peak_lo <= lim.y_min[ch] + margin:
            near.append(int(ch))
    if near:
        msg = (f"the unconstrained transient to w = {fmt(w)} comes within 5 % of an output "
               f"limit (or beyond) on output(s) {near}: the limit will be active in the "
               "transient; with model error an exactly penalised limit on rows the moves "
               "barely reach can chatter (keep Limits.y_from='auto', check the loop against "
               "a mismatched plant)")
        return "warning", msg, float(len(near))
    return "info", "the unconstrained transient stays clear of the output limits", 0.0


def _free_transient(c: Context, w: np.ndarray) -> np.ndarray:
    """The outputs of the unconstrained twin from rest to ``w`` (``3 N`` steps)."""
    return _nominal_run(_twin(c.mpc, None), c.mpc.model, w, 3 * c.mpc.N)


def _soft_weight(c: Context) -> Outcome:
    lim = c.lim
    if not lim.soft_channels.size:
        return "info", "no soft output limits", None
    probe = _nominal_transient(c)
    if probe is None:
        return "info", "give w (a constant reference) to estimate the exactness bound", None
    _, bound = probe
    text = (f"largest multiplier of the hard output rows on the nominal transient to w: "
            f"{bound:.3g} (units of J); soft_weight {lim.soft_weight:.3g}")
    if lim.soft_weight <= bound:
        return "warning", (f"{text}: below it the soft limits are not exact (the loop may "
                           "violate them where a plan within them exists): raise "
                           "soft_weight above the bound"), bound
    return "info", f"{text}: exact", bound


def _frozen(c: Context) -> Outcome:
    lim = c.lim
    stuck = np.nonzero(((lim.du_min == 0.0) & (lim.du_max == 0.0)) | (lim.u_min == lim.u_max))[0]
    if stuck.size:
        msg = (
            f"input(s) {stuck.tolist()} cannot move (du_min = du_max = 0 or "
            "u_min = u_max): they are constants, not controls"
        )
        return "warning", msg, float(stuck.size)
    return "info", "every input can move", 0.0


def _initial_input(c: Context) -> Outcome:
    u, lim = c.mpc.u_prev, c.lim
    out = np.nonzero((u < lim.u_min) | (u > lim.u_max))[0]
    if out.size:
        msg = (
            f"u_(k-1) = {fmt(u)} lies outside [u_min, u_max] for input(s) "
            f"{out.tolist()}: the first steps will recover toward the range "
            "at the rate limit"
        )
        return "warning", msg, float(out.size)
    return "info", f"u_(k-1) = {fmt(u)} within [u_min, u_max]", 0.0


def _rate_vs_range(c: Context) -> Outcome:
    """Moves needed to cross the amplitude range at the rate limits, against Nu."""
    lim, Nu = c.lim, c.mpc.Nu
    span = lim.u_max - lim.u_min
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(lim.du_max > 0, span / lim.du_max, np.inf)
        down = np.where(lim.du_min < 0, span / -lim.du_min, np.inf)
    need = np.where(np.isfinite(span) & (span > 0), np.maximum(up, down), 0.0)
    worst = float(np.max(need))
    if not np.isfinite(worst) or worst <= Nu:
        value = worst if np.isfinite(worst) else None
        return "info", f"Nu = {Nu} moves at the rate limits cross every input's range", value
    j = int(np.argmax(need))
    msg = (
        f"input {j}: crossing [u_min, u_max] = [{lim.u_min[j]:g}, "
        f"{lim.u_max[j]:g}] at the rate limits takes "
        f"{int(np.ceil(worst - 1e-12))} moves but a plan has Nu = {Nu}: large "
        "reference changes are rate-limited over several plans (raise Nu, or "
        "relax du_min/du_max)"
    )
    return "warning", msg, worst


def _feasible(c: Context, y_lo: np.ndarray, y_hi: np.ndarray) -> bool:
    """Whether some u in [u_min, u_max] has y_lo <= G0 u <= y_hi (an LP)."""
    G0, lim = c.G0, c.lim
    if G0 is None:  # integrating model: the callers do not ask
        return False
    rows, rhs = [], []
    for sign, bound in ((1.0, y_hi), (-1.0, y_lo)):
        keep = np.isfinite(bound)
        rows.append(sign * G0[keep])
        rhs.append(sign * bound[keep])
    A_ub, b_ub = np.vstack(rows), np.concatenate(rhs)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(b_ub), initial=0.0)))
    bounds = [
        (a if np.isfinite(a) else None, b if np.isfinite(b) else None)
        for a, b in zip(lim.u_min.tolist(), lim.u_max.tolist(), strict=True)
    ]
    res = scipy.optimize.linprog(
        np.zeros(G0.shape[1]), A_ub=A_ub, b_ub=b_ub + tol, bounds=bounds, method="highs"
    )
    return bool(res.status == 0)


def _output_limits_reachable(c: Context) -> Outcome:
    lim = c.lim
    if not np.any(np.isfinite(lim.y_min) | np.isfinite(lim.y_max)):
        return "info", "no output limits", None
    if c.G0 is None:
        return "info", "integrating model: not checked", None
    if _feasible(c, lim.y_min, lim.y_max):
        return "info", "a steady state within [u_min, u_max] meets the soft output limits", None
    msg = (
        "no steady state within [u_min, u_max] meets the soft output limits "
        "[y_min, y_max]: the slack will be paid for good (relax the limits or "
        "widen the input range)"
    )
    return "warning", msg, None


def _steady_state_input(c: Context) -> Outcome:
    w, G0, lim = c.w, c.G0, c.lim
    if w is None:
        msg = (
            "no reference given: call review(w=...) to check it against the limits at steady state"
        )
        return "info", msg, None
    if G0 is None:
        return "info", "integrating model: not checked", None
    u_ls, *_ = np.linalg.lstsq(G0, w, rcond=None)
    if np.linalg.norm(G0 @ u_ls - w) > 1e-9 * max(1.0, float(np.linalg.norm(w))):
        msg = (
            f"w = {fmt(w)} has no exact steady state (see steady_state_gain); "
            "not checked against the limits"
        )
        return "info", msg, None
    if _feasible(c, w, w):
        text = f"w = {fmt(w)} is reachable at steady state within [u_min, u_max]"
        return "info", text + (f" (u_ss = {fmt(u_ls)})" if c.mpc.nu == c.mpc.ny else ""), None
    msg = (
        f"w = {fmt(w)} needs u_ss = {fmt(u_ls)} (nominal model), outside "
        f"[u_min, u_max] = [{fmt(lim.u_min)}, {fmt(lim.u_max)}]: the output "
        "will settle short of the reference"
    )
    return "warning", msg, None


def _reference_vs_output_limits(c: Context) -> Outcome:
    w, lim = c.w, c.lim
    if w is None:
        return "info", "no reference given", None
    out = np.nonzero((w < lim.y_min) | (w > lim.y_max))[0]
    if out.size:
        msg = (
            f"w = {fmt(w)} lies outside the soft output limits for output(s) "
            f"{out.tolist()}: the output will stop at the limit (or pay the "
            "slack)"
        )
        return "warning", msg, float(out.size)
    return "info", "w lies within the soft output limits", 0.0


#: ``(name, check)`` of a controller with limits, in the order of the report.
CHECKS: tuple[tuple[str, Callable[[Context], Outcome]], ...] = (
    ("output_limits_transient", _output_limits_in_transient),
    ("soft_weight", _soft_weight),
    ("frozen_inputs", _frozen),
    ("initial_input", _initial_input),
    ("rate_vs_range", _rate_vs_range),
    ("output_limits_reachable", _output_limits_reachable),
    ("steady_state_input", _steady_state_input),
    ("reference_vs_output_limits", _reference_vs_output_limits),
)
