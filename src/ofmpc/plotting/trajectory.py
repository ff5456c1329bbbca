""":func:`plot_trajectory`: a closed-loop record, one panel per signal, channels overlaid."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, overload

import numpy as np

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
    _pyplot,
    _resolve,
    _save,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PANELS", "plot_trajectory"]

#: Panels of :func:`plot_trajectory` and what they show.
PANELS = {
    "wy": "reference w and output y",
    "u": "input u (staircase: held over each period)",
    "du": "input increment du = u_k - u_{k-1} (staircase)",
    "e": "tracking error e = w - y",
    "d": "input and output disturbances",
}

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
