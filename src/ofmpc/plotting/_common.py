"""What both figures share: matplotlib on demand, colours, labels, staircases and limit lines."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import BackendNotAvailable, ConfigurationError
from ..limits import Limits
from ..trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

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
