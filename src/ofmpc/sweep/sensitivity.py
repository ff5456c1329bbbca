"""Where the tunings fail: the robust fraction per tuning against each drawn value.

The robust fraction (offset-free and within limits) per tuning against each drawn value
(plant gains, time constants, dead times, disturbance levels, noise), so a report says
*which* plants break a tuning, not only how many.

A drawn column with at most six distinct values is grouped by value, any other by quartile.
A run that failed (error, timeout, lost) counts as not robust.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .metrics import METRIC_COLUMNS, TIMING_COLUMNS
from .store import ID_COLUMNS
from .study import Study

MAX_VALUES = 6


def drawn_columns(study: Study, df: Any) -> list[str]:
    """The columns of drawn values that vary over the table."""
    fixed = {*ID_COLUMNS, *study.grid, *METRIC_COLUMNS, *TIMING_COLUMNS, "outcome", "error"}
    return [c for c in df.columns if c not in fixed and df[c].nunique(dropna=True) > 1]


def _bins(col: Any) -> Any:
    import pandas as pd

    if col.nunique() <= MAX_VALUES:
        return col.map(lambda v: f"{v:g}")
    cut = pd.qcut(col, 4, duplicates="drop")
    return cut.map(lambda iv: f"{iv.left:.3g}..{iv.right:.3g}").astype(str)


def sensitivity(study: Study, df: Any) -> Any:
    """Long table: ``column, bin, order, tuning, runs, robust`` (robust is a fraction)."""
    import pandas as pd

    robust = df["outcome"] == "ok"
    for flag in ("offset_free", "within_limits"):
        robust &= df[flag].fillna(False).astype(bool) if flag in df else False
    frames = []
    for col in drawn_columns(study, df):
        values = df[col].astype(float)
        bins = _bins(values)
        order = values.groupby(bins).transform("min")
        part = pd.DataFrame({"bin": bins, "order": order, "tuning": df["tuning"], "r": robust})
        agg = part.groupby(["bin", "order", "tuning"], as_index=False).agg(
            runs=("r", "size"), robust=("r", "mean")
        )
        agg.insert(0, "column", col)
        frames.append(agg)
    if not frames:
        return pd.DataFrame(columns=["column", "bin", "order", "tuning", "runs", "robust"])
    return pd.concat(frames, ignore_index=True).sort_values(["column", "order", "tuning"])


def telling(sens: Any, k: int = 3) -> list[str]:
    """The ``k`` drawn columns along which the robust fraction changes most (for any tuning)."""
    if not len(sens):
        return []
    spread = sens.groupby(["column", "tuning"])["robust"].agg(lambda r: r.max() - r.min())
    score = spread.groupby("column").max().sort_values(ascending=False)
    return [c for c, s in score.items() if s > 0][:k]


def markdown(sens: Any, columns: list[str], labels: dict[int, str]) -> str:
    """One table per column: bins as rows, tunings as columns, robust fraction in the cells."""
    lines = []
    for col in columns:
        part = sens[sens["column"] == col]
        pivot = part.pivot_table(index=["order", "bin"], columns="tuning", values="robust")
        runs = part.groupby(["order", "bin"])["runs"].max()  # the same plants for each tuning
        tunings = list(pivot.columns)
        lines += ["", f"Offset-free and within limits by `{col}`:", ""]
        lines.append(f"| {col} | plants | " + " | ".join(labels[t] for t in tunings) + " |")
        lines.append("|---|---:|" + "---:|" * len(tunings))
        for (order, b), row in pivot.iterrows():
            cells = " | ".join(f"{v:.0%}" for v in row.to_numpy())
            lines.append(f"| {b} | {runs.loc[(order, b)]} | {cells} |")
    return "\n".join(lines) + ("\n" if lines else "")


def figure(sens: Any, columns: list[str], labels: dict[int, str], folder: Path, plt: Any) -> Path:
    """``sensitivity.png``: robust fraction against each drawn column, one line per tuning."""
    columns = columns[:12]
    n = max(len(columns), 1)
    ncol = min(n, 4)
    nrow = int(np.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.0 * nrow), squeeze=False)
    for ax, col in zip(axes.flat, columns, strict=False):
        part = sens[sens["column"] == col]
        bins = list(dict.fromkeys(part.sort_values("order")["bin"]))
        for tuning, group in part.groupby("tuning"):
            g = group.set_index("bin").reindex(bins)
            ax.plot(range(len(bins)), g["robust"], marker="o", lw=1, label=labels[tuning])
        ax.set_xticks(range(len(bins)), bins, fontsize=7, rotation=30)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(col, fontsize=9)
    for ax in list(axes.flat)[len(columns) :]:
        ax.axis("off")
    axes[0, 0].set_ylabel("offset-free and within limits")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path = folder / "sensitivity.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
