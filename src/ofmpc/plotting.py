"""Matplotlib figures of a closed-loop run and of one control step (needs the ``plot`` extra).

* :func:`plot_trajectory` -- a :class:`~ofmpc.Trajectory`: reference and output, inputs
  and increments as staircases (held over each period), errors and disturbances, the
  limits drawn on every limited signal, one legend entry per channel.
* :func:`plot_step` -- what one step planned (``mpc.last``): the past, the plan as a
  staircase, the predicted outputs and the limits.

Channel names and the time unit come from the model (``ARXModel(input_names=...,
output_names=..., time_unit=...)``).  Both functions write a PNG when given a ``path``
(and return it) or return the open :class:`matplotlib.figure.Figure` otherwise.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from .exceptions import BackendNotAvailable, ConfigurationError
from .limits import Limits
from .trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: Panels of :func:`plot_trajectory` and what they show.
PANELS = {
    "wy": "reference w and output y",
    "u": "input u (staircase: held over each period)",
    "du": "input increment du = u_k - u_{k-1} (staircase)",
    "e": "tracking error e = w - y",
    "d": "input and output disturbances",
}
_LIMIT_STYLE: dict[str, Any] = {"ls": "--", "lw": 0.9, "alpha": 0.9}


def _pyplot() -> Any:
    try:
        import matplotlib

        if not matplotlib.get_backend().lower().startswith(("agg", "module://")):
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise BackendNotAvailable('plotting needs matplotlib: pip install "ofmpc[plot]"') from exc
    return plt


@overload
def plot_trajectory(
    traj: Trajectory,
    path: None = None,
    title: str = "",
    panels: tuple[str, ...] = ...,
    limits: Limits | None = None,
    window: tuple[float, float] | None = None,
) -> Figure: ...


@overload
def plot_trajectory(
    traj: Trajectory,
    path: str | Path,
    title: str = "",
    panels: tuple[str, ...] = ...,
    limits: Limits | None = None,
    window: tuple[float, float] | None = None,
) -> Path: ...


def plot_trajectory(
    traj: Trajectory,
    path: str | Path | None = None,
    title: str = "",
    panels: tuple[str, ...] = ("wy", "u", "e"),
    limits: Limits | None = None,
    window: tuple[float, float] | None = None,
) -> Path | Figure:
    """Draw a closed-loop record, one panel per signal, channels overlaid.

    Parameters
    ----------
    traj
        The record (from :func:`~ofmpc.simulate`).
    path
        Where to write the PNG; ``None``: return the open figure instead.
    title
        Figure title.
    panels
        Any of ``"wy"`` (reference and output), ``"u"``, ``"du"``, ``"e"`` (error
        ``w - y``) and ``"d"`` (disturbances), top to bottom.
    limits
        Limits to draw (dashed lines on the ``y``, ``u`` and ``du`` panels, one per
        limited channel; scalars or per-channel vectors); default: the controller's,
        recorded in ``traj.limits``.  ``Limits()`` draws none.
    window
        ``(t0, t1)``: draw only ``t0 <= t < t1``.

    Returns
    -------
    pathlib.Path or matplotlib.figure.Figure
        ``path`` when given (the figure is closed), else the figure.

    Examples
    --------
    >>> fig = plot_trajectory(traj, panels=("wy", "u", "du"))         # doctest: +SKIP
    >>> plot_trajectory(traj, "out/run.png", window=(0.0, 20.0))      # doctest: +SKIP
    """
    if isinstance(panels, str):
        panels = (panels,)  # panels="u": one panel
    panels = tuple(panels)
    unknown = [p for p in panels if p not in PANELS]
    if unknown or not panels:
        raise ConfigurationError(
            f"panels: expected a non-empty tuple of {sorted(PANELS)}, found {panels!r}"
        )
    plt = _pyplot()
    lim = _resolve(traj.limits if limits is None else limits, traj.nu, traj.ny)
    fig, axes = plt.subplots(len(panels), 1, figsize=(9.5, 1.9 * len(panels) + 0.8), sharex=True)
    axes = [axes] if len(panels) == 1 else list(axes)
    mask = np.ones(len(traj), bool) if window is None else traj.window(*window)
    if not np.any(mask):
        raise ConfigurationError(f"window: no sample of the record in {window!r}")
    for ax, panel in zip(axes, panels, strict=True):
        _draw_panel(ax, panel, traj, mask, lim)
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)  # absolute values on the axis
        _legend(ax)
    axes[-1].set_xlabel(f"t [{traj.time_unit}]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig if path is None else _save(plt, fig, path)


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
    Nu, nu = plan.shape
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
    du_plan, u_plan = _plan(info, plan)
    t_plan = tk + dt * np.arange(N + 1)  # plan held after Nu moves, to the horizon's end
    u_full = _hold(np.vstack([u_plan, np.repeat(u_plan[-1:], N - Nu, axis=0)]))
    du_full = _hold(np.vstack([du_plan, np.zeros((N - Nu, nu))]))
    t_y, y_past, t_u, u_past, t_du, du_past = _past(info, past, past_steps or N, dt, ny)
    fig, axes = plt.subplots(3, 1, figsize=(9.5, 6.6), sharex=True)
    ax_y, ax_u, ax_du = axes
    y_k = np.asarray(info.history)[:ny]
    w = np.asarray(info.reference, dtype=float).reshape(-1, ny)
    t_w = t_plan[1:] if w.shape[0] == 1 else t_plan[N + 1 - w.shape[0] :]
    w = np.repeat(w, N, axis=0) if w.shape[0] == 1 else w
    for j, name in enumerate(out_names):
        c = _color(j, ny)
        ax_y.plot(t_y, y_past[:, j], "o-", ms=2.5, lw=1.0, color=c,
                  label=_label("y", name, ny) + " measured")
        ax_y.plot(np.r_[tk, t_plan[1:]], np.r_[y_k[j], y_pred[:, j]], "s--", ms=2.5, lw=1.0,
                  color=c, alpha=0.8, label=_label("y", name, ny) + " predicted")
        ax_y.plot(t_w, w[:, j], "-.", lw=1.0, color="k" if ny == 1 else c,
                  label=_label("w", name, ny))
    _limit_lines(ax_y, lim, "y", out_names, soft=True)
    ax_y.set_ylabel(_axis_label("y", out_names))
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


# -- helpers ----------------------------------------------------------------------------------
def _draw_panel(ax: Axes, panel: str, traj: Trajectory, mask: np.ndarray, lim: Any) -> None:
    """One panel of :func:`plot_trajectory`: every channel of one signal, its limits."""
    t = traj.t[mask]
    t_hold = np.append(t, t[-1] + traj.dt)  # the last input is held for one more period
    out_names, in_names = traj.output_names, traj.input_names
    if panel == "wy":
        for j, name in enumerate(out_names):
            color = _color(j, len(out_names))
            w_color = "k" if len(out_names) == 1 else color
            ax.plot(t, traj.w[mask, j], "-.", color=w_color, lw=1.0,
                    label=_label("w", name, len(out_names)))
            ax.plot(t, traj.y_true[mask, j], color=color, lw=1.3,
                    label=_label("y", name, len(out_names)))
        _limit_lines(ax, lim, "y", out_names, soft=True)
        ax.set_ylabel(_axis_label("w, y", out_names))
    elif panel in ("u", "du"):
        values = traj.u if panel == "u" else traj.du
        for j, name in enumerate(in_names):
            ax.plot(t_hold, _hold(values[mask, j]), drawstyle="steps-post", lw=1.2,
                    color=_color(j, len(in_names)), label=_label(panel, name, len(in_names)))
        _limit_lines(ax, lim, panel, in_names)
        ax.set_ylabel(_axis_label(panel, in_names))
    elif panel == "e":
        for j, name in enumerate(out_names):
            ax.plot(t, traj.e[mask, j], lw=1.0, color=_color(j, len(out_names)),
                    label=_label("e", name, len(out_names)))
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(_axis_label("e = w - y", out_names))
    else:  # "d"
        for j, name in enumerate(in_names):
            ax.plot(t_hold, _hold(traj.input_disturbance[mask, j]), "--",
                    drawstyle="steps-post", lw=1.0, color=_color(j, len(in_names)),
                    label=_label("d", name, len(in_names)) if len(in_names) == 1
                    else f"d_in {name}")
        for j, name in enumerate(out_names):
            if np.any(traj.output_disturbance[:, j]):
                ax.plot(t, traj.output_disturbance[mask, j], ":", lw=1.2,
                        color=_color(j, len(out_names)), label=f"d_out {name}")
        ax.set_ylabel("d")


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


def _save(plt: Any, fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _resolve(limits: Any, nu: int, ny: int) -> Any:
    if limits is None:
        return None
    if not isinstance(limits, Limits):
        raise ConfigurationError(
            f"limits: expected an ofmpc.Limits, found {type(limits).__name__}"
        )
    return limits.resolve(nu, ny)


def _color(j: int, count: int) -> str:
    return "C0" if count == 1 else f"C{j % 10}"


def _default(name: str) -> bool:
    return len(name) >= 2 and name[0] in "uy" and name[1:].isdigit()


def _label(symbol: str, name: str, count: int) -> str:
    if count == 1 and _default(name):
        return f"{symbol}(t)"
    return f"{symbol} {name}"


def _axis_label(symbol: str, names: tuple[str, ...]) -> str:
    if len(names) == 1 and not _default(names[0]):
        return f"{symbol}\n{names[0]}"
    return symbol


def _hold(values: np.ndarray) -> np.ndarray:
    """``values`` with its last row repeated: the end of the last step of a staircase."""
    return np.concatenate([values, values[-1:]], axis=0)


def _legend(ax: Axes) -> None:
    """One legend per panel, outside on the right, so that it never hides a curve."""
    _, labels = ax.get_legend_handles_labels()
    if labels:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5, frameon=False)


def _limit_lines(
    ax: Axes, lim: Any, signal: str, names: tuple[str, ...], soft: bool = False
) -> None:
    """Dashed lines at every finite bound of ``signal``, in the channel's colour."""
    if lim is None:
        return
    lo, hi = getattr(lim, f"{signal}_min"), getattr(lim, f"{signal}_max")
    kind = "soft limits" if soft else "limits"
    labelled: set[str] = set()

    def label(key: str, text: str) -> str:
        if key in labelled:
            return "_nolegend_"
        labelled.add(key)
        return text

    for values in (lo, hi):
        finite = np.isfinite(values)
        if not np.any(finite):
            continue
        if len(names) == 1 or np.all(values == values[0]):
            ax.axhline(float(values[finite][0]), color="r", **_LIMIT_STYLE,
                       label=label("all", f"{signal} {kind}"))
            continue
        for j in np.nonzero(finite)[0]:
            ax.axhline(float(values[j]), color=_color(int(j), len(names)), **_LIMIT_STYLE,
                       label=label(str(j), f"{signal} {kind} {names[j]}"))


def _names(model: Any, attr: str, size: int, prefix: str, past: Trajectory | None) -> tuple:
    names = tuple(getattr(model, attr, None) or ())
    if len(names) != size and past is not None:
        names = past.output_names if prefix == "y" else past.input_names
    if len(names) != size:
        names = tuple(f"{prefix}{j + 1}" for j in range(size))
    return names


def _plan(info: Any, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Increments and amplitudes of the plan (incremental or positional form)."""
    u_prev = np.asarray(info.u) - np.asarray(info.du)
    predictor = getattr(info, "predictor", None)
    if getattr(predictor, "form", "incremental") == "positional":
        u_plan = plan
        du_plan = np.diff(np.vstack([u_prev, plan]), axis=0)
    else:
        du_plan = plan
        u_plan = u_prev + np.cumsum(plan, axis=0)
    return du_plan, u_plan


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
    predictor = getattr(info, "predictor", None)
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
