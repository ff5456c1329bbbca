""":func:`plot_step`: what one control step planned, the past, the predicted outputs."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from .. import blocking
from ..exceptions import ConfigurationError
from ..limits import Limits
from ..trajectory import Trajectory
from ._common import (
    _axis_label,
    _color,
    _hold,
    _label,
    _legend,
    _limit_lines,
    _names,
    _pyplot,
    _resolve,
    _save,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["plot_step"]


@overload
def plot_step(
    step: Any,
    path: None = None,
    *,
    model: Any = None,
    limits: Limits | None = None,
    past: Trajectory | None = None,
    past_steps: int | None = None,
    title: str = "",
) -> Figure: ...


@overload
def plot_step(
    step: Any,
    path: str | Path,
    *,
    model: Any = None,
    limits: Limits | None = None,
    past: Trajectory | None = None,
    past_steps: int | None = None,
    title: str = "",
) -> Path: ...


def plot_step(
    step: Any,
    path: str | Path | None = None,
    *,
    model: Any = None,
    limits: Limits | None = None,
    past: Trajectory | None = None,
    past_steps: int | None = None,
    title: str = "",
) -> Path | Figure:
    """Draw what one control step planned: the past, the plan, the predicted outputs.

    Three panels over ``t_k - past .. t_k + N dt``: outputs (past measurements, the
    prediction ``y_pred`` from the measured ``y_k``, the reference and the soft output
    limits), the input ``u`` and the increment ``du`` (the plan as a staircase, held
    after ``Nu`` moves, with their hard limits).  A vertical line marks ``t_k``.

    Parameters
    ----------
    step
        A :class:`~ofmpc.StepInfo` (``mpc.last``), or the controller itself (its
        ``last``, ``model`` and ``limits`` are used).
    path
        Where to write the PNG; ``None``: return the open figure instead.
    model
        The controller's model, for the sampling period, channel names and time unit
        (default: a period of 1 and the time axis in samples).
    limits
        Limits to draw (default: the controller's when ``step`` is the controller).
    past
        The run so far (a :class:`~ofmpc.Trajectory` whose sample ``k`` is this step,
        as :func:`~ofmpc.simulate` records): a longer past than the model's own
        history.
    past_steps
        How many past samples to draw (default ``N``).
    title
        Figure title (default: step, path and cost).

    Returns
    -------
    pathlib.Path or matplotlib.figure.Figure
        ``path`` when given (the figure is closed), else the figure.

    Examples
    --------
    >>> traj = ofmpc.simulate(mpc, plant, 40, reference=1.0)         # doctest: +SKIP
    >>> fig = plot_step(mpc, past=traj)                              # doctest: +SKIP
    """
    info = step
    if hasattr(step, "last") and hasattr(step, "step"):  # a controller
        info = step.last
        model = step.model if model is None else model
        limits = getattr(step, "limits", None) if limits is None else limits
    if info is None or not hasattr(info, "y_pred"):
        raise ConfigurationError(
            f"step: expected a StepInfo (mpc.last after at least one mpc.step) or a "
            f"controller, found {type(info).__name__}"
        )
    plt = _pyplot()
    y_pred, plan = np.asarray(info.y_pred), np.asarray(info.plan)
    N, ny = y_pred.shape
    nu = plan.shape[1]
    if getattr(model, "dt", None):
        dt, unit = float(model.dt), str(getattr(model, "time_unit", "s"))
    elif past is not None:
        dt, unit = past.dt, past.time_unit
    else:
        dt, unit = 1.0, ""  # the time axis in samples
    out_names = _names(model, "output_names", ny, "y", past)
    in_names = _names(model, "input_names", nu, "u", past)
    lim = _resolve(limits, nu, ny)
    tk = info.k * dt
    du_plan, u_plan = _plan(info, plan, N)
    t_plan = tk + dt * np.arange(N + 1)  # plan held after Nu moves, to the horizon's end
    u_full, du_full = _hold(u_plan), _hold(du_plan)
    t_y, y_past, t_u, u_past, t_du, du_past = _past(info, past, past_steps or N, dt, ny)
    fig, axes = plt.subplots(3, 1, figsize=(9.5, 6.6), sharex=True)
    ax_y, ax_u, ax_du = axes
    _outputs(ax_y, info, (t_y, y_past), t_plan, out_names, lim)
    _staircases(ax_u, "u", in_names, (t_u, u_past), (t_plan, u_full), lim)
    _staircases(ax_du, "du", in_names, (t_du, du_past), (t_plan, du_full), lim)
    for ax in axes:
        ax.axvline(tk, color="0.4", lw=0.8)
        ax.axvspan(tk, t_plan[-1], color="0.5", alpha=0.06, lw=0)
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
        _legend(ax)
    ax_du.set_xlabel(f"t [{unit}]" if unit else "k (samples)")
    cost = float(info.cost)
    fig.suptitle(title or f"step k = {info.k}: path {info.path!r}, cost J = {cost:.4g}")
    fig.tight_layout()
    return fig if path is None else _save(plt, fig, path)


def _outputs(ax: Axes, info: Any, past: tuple[np.ndarray, np.ndarray], t_plan: np.ndarray,
             names: tuple[str, ...], lim: Any) -> None:
    """The output panel: measured past, prediction from ``y_k``, reference, soft limits."""
    y_pred = np.asarray(info.y_pred)
    N, ny = y_pred.shape
    t_y, y_past = past
    tk = t_plan[0]
    y_k = np.asarray(info.history)[:ny]
    w = np.asarray(info.reference, dtype=float).reshape(-1, ny)
    t_w = t_plan[1:] if w.shape[0] == 1 else t_plan[N + 1 - w.shape[0] :]
    w = np.repeat(w, N, axis=0) if w.shape[0] == 1 else w
    for j, name in enumerate(names):
        c = _color(j, ny)
        ax.plot(t_y, y_past[:, j], "o-", ms=2.5, lw=1.0, color=c,
                label=_label("y", name, ny) + " measured")
        ax.plot(np.r_[tk, t_plan[1:]], np.r_[y_k[j], y_pred[:, j]], "s--", ms=2.5, lw=1.0,
                color=c, alpha=0.8, label=_label("y", name, ny) + " predicted")
        ax.plot(t_w, w[:, j], "-.", lw=1.0, color="k" if ny == 1 else c,
                label=_label("w", name, ny))
    _limit_lines(ax, lim, "y", names, soft=True)
    ax.set_ylabel(_axis_label("y", names))


def _staircases(
    ax: Axes,
    signal: str,
    names: tuple[str, ...],
    applied: tuple[np.ndarray, np.ndarray],
    plan: tuple[np.ndarray, np.ndarray],
    lim: Any,
) -> None:
    """Applied (solid) and planned (dashed) staircases of ``u`` or ``du``, with limits."""
    for j, name in enumerate(names):
        c = _color(j, len(names))
        ax.plot(applied[0], applied[1][:, j], drawstyle="steps-post", lw=1.2, color=c,
                label=_label(signal, name, len(names)) + " applied")
        ax.plot(plan[0], plan[1][:, j], drawstyle="steps-post", ls="--", lw=1.2, color=c,
                label=_label(signal, name, len(names)) + " plan")
    _limit_lines(ax, lim, signal, names)
    ax.set_ylabel(_axis_label(signal, names))


def _predictor(info: Any) -> Any:
    """The predictor of the step's controller (``StepInfo.predictor``), or None."""
    return getattr(info, "predictor", None)


def _plan(info: Any, plan: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample increments and amplitudes ``(N, nu)`` of the plan (either form).

    Held after the last move; with move blocking, held within each block.
    """
    u_prev = np.asarray(info.u) - np.asarray(info.du)
    predictor = _predictor(info)
    form = str(getattr(info, "form", None) or getattr(predictor, "form", "incremental"))
    Nu, nu = plan.shape
    blocks = getattr(predictor, "blocks", None)
    if blocks is None or len(blocks) != Nu or sum(blocks) != N:
        blocks = (1,) * (Nu - 1) + (N - Nu + 1,)
    per_sample = blocking.expand(plan, blocks, nu, form)
    if form == "positional":
        return np.diff(np.vstack([u_prev, per_sample]), axis=0), per_sample
    return per_sample, u_prev + np.cumsum(per_sample, axis=0)


def _past(
    info: Any, past: Trajectory | None, count: int, dt: float, ny: int
) -> tuple[np.ndarray, ...]:
    """Times and values of the past.

    Outputs up to ``y_k``; inputs and increments up to ``u_{k-1}``, each staircase closed
    at ``t_k``.
    """
    k = int(info.k)
    y_k = np.asarray(info.history)[:ny]
    u_prev = np.asarray(info.u) - np.asarray(info.du)
    if past is not None:
        if k >= len(past):
            raise ConfigurationError(
                f"past: the record has {len(past)} samples, the step is k = {k}; give the "
                f"run that led to this step"
            )
        lo = max(0, k - count)
        t_y, y = past.t[lo : k + 1], np.vstack([past.y[lo:k], y_k])
        if k == lo:  # the first step: no past input in the record
            t_u, u, du = np.array([(k - 1) * dt]), u_prev[None], np.zeros((1, u_prev.size))
        else:
            t_u, u, du = past.t[lo:k], past.u[lo:k], past.du[lo:k]
        t_end = np.append(t_u, k * dt)
        return t_y, y, t_end, _hold(u), t_end, _hold(du)
    predictor = _predictor(info)
    split = getattr(predictor, "split_history", None)
    if callable(split) and getattr(predictor, "n", None):
        y_hist, u_hist = split(np.asarray(info.history))  # most recent first
        y_hist = np.asarray(y_hist).reshape(-1, ny)[::-1]
        u_hist = np.asarray(u_hist).reshape(y_hist.shape[0] - 1, -1)[::-1]
        t_y = (k - np.arange(y_hist.shape[0])[::-1]) * dt
        t_end = np.append(t_y[:-1], k * dt)
        # the increment of the oldest input needs the one before it: not in the history
        return (t_y, y_hist, t_end, _hold(u_hist), t_end[1:],
                _hold(np.diff(u_hist, axis=0)) if u_hist.shape[0] > 1 else u_hist * 0.0)
    t_end = np.array([(k - 1) * dt, k * dt])
    return (np.array([k * dt]), y_k[None], t_end, np.vstack([u_prev, u_prev]),
            t_end, np.zeros((2, u_prev.size)))
