"""The report of a sweep: a table per tuning and three figures (matplotlib, Agg backend).

* ``summary.md`` / ``summary.csv``: per tuning, the runs, failures, the fraction that
  stayed offset-free and within limits, and the spread of IAE, overshoot and settling;
* ``figures/distributions.png``: metric distributions per tuning (box plots);
* ``figures/heatmap.png``: the tuning grid (its two longest axes) coloured by the fraction
  of runs offset-free and within limits, and by the median IAE;
* ``figures/worst.png``: the trajectories of the worst runs by IAE, replayed from their rows;
* ``figures/sensitivity.png`` and, in ``summary.md``, the tables of the three most telling
  draws: the robust fraction per tuning against each drawn value (:mod:`.sensitivity`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import sensitivity as sv
from .store import Store
from .study import Study

DIST_METRICS = ("iae", "overshoot", "settling_time", "offset", "limit_activity", "step_p99_us")


def label(study: Study, row: Any) -> str:
    """``"Qu=0.5"``, ``"N=10, Qu=0.5"``: the tuning of a row."""
    return ", ".join(f"{k}={row[k]}" for k in study.grid) or "nominal"


def summary(study: Study, df: Any) -> Any:
    """One row per tuning: counts, robustness fractions, metric medians and 95th percentiles."""
    import pandas as pd

    out = []
    for tuning, group in df.groupby("tuning", sort=True):
        ok = group[group["outcome"] == "ok"] if "outcome" in group else group
        first = group.iloc[0]
        entry: dict[str, Any] = {"tuning": int(tuning), "label": label(study, first)}
        entry.update({k: first[k] for k in study.grid})
        robust = (
            ok["offset_free"].astype(bool) & ok["within_limits"].astype(bool) if len(ok) else []
        )
        entry.update(
            runs=len(group),
            failed=int(len(group) - len(ok)),
            offset_free=float(ok["offset_free"].astype(bool).mean()) if len(ok) else np.nan,
            within_limits=float(ok["within_limits"].astype(bool).mean()) if len(ok) else np.nan,
            robust=float(np.mean(robust)) if len(ok) else np.nan,
        )
        for m in ("iae", "overshoot", "settling_time", "offset"):
            col = ok[m].astype(float) if len(ok) else pd.Series(dtype=float)
            entry[f"{m}_median"] = float(col.median()) if len(col) else np.nan
            entry[f"{m}_p95"] = float(col.quantile(0.95)) if len(col) else np.nan
        entry["not_settled"] = int(ok["settling_time"].isna().sum()) if len(ok) else 0
        entry["fallbacks_max"] = int(ok["fallbacks"].max()) if len(ok) else 0
        entry["step_median_us"] = float(ok["step_median_us"].median()) if len(ok) else np.nan
        out.append(entry)
    return pd.DataFrame(out)


def markdown(study: Study, table: Any) -> str:
    """The summary as a Markdown table (what ``ofmpc sweep`` prints)."""
    head = (
        "| tuning | runs | failed | offset-free | within limits | both | IAE median (p95) "
        "| overshoot median (p95) | settling median (p95) [s] | not settled | max fallbacks |"
    )
    lines = [f"# {study.name}", "", study.description, "", head, "|" + "---|" * 11]
    for _, r in table.iterrows():
        lines.append(
            f"| {r['label']} | {r['runs']} | {r['failed']} | {r['offset_free']:.0%} "
            f"| {r['within_limits']:.0%} | {r['robust']:.0%} "
            f"| {r['iae_median']:.3g} ({r['iae_p95']:.3g}) "
            f"| {r['overshoot_median']:.1%} ({r['overshoot_p95']:.1%}) "
            f"| {r['settling_time_median']:.3g} ({r['settling_time_p95']:.3g}) "
            f"| {r['not_settled']} | {r['fallbacks_max']} |"
        )
    return "\n".join(lines) + "\n"


def _figures(study: Study, df: Any, table: Any, folder: Path, worst: int, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    ok = df[df["outcome"] == "ok"]
    paths = []
    labels = list(table["label"])
    metrics = [m for m in DIST_METRICS if m in ok]
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.6), squeeze=False)
    for ax, m in zip(axes[0], metrics, strict=True):
        data = [ok.loc[ok["tuning"] == t, m].astype(float).dropna() for t in table["tuning"]]
        ax.boxplot([d.to_numpy() for d in data], showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=45, ha="right", fontsize=7)
        ax.set_title(m, fontsize=9)
        if m in ("offset", "iae") and all(len(d) and (d > 0).all() for d in data):
            ax.set_yscale("log")
    fig.suptitle(f"{study.name}: distributions per tuning ({len(ok)} runs)", fontsize=10)
    fig.tight_layout()
    paths.append(folder / "distributions.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    paths.append(_heatmap(study, table, folder, plt))
    if worst and len(ok):
        paths.append(_worst(study, ok, folder, plt, worst, out))
    return paths


def _heatmap(study: Study, table: Any, folder: Path, plt: Any) -> Path:
    keys = sorted(study.grid, key=lambda k: -len(study.grid[k]))[:2]
    rows_key = keys[1] if len(keys) > 1 else None
    cols_key = keys[0] if keys else None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (col, title, cmap) in zip(
        axes,
        (
            ("robust", "offset-free and within limits", "RdYlGn"),
            ("iae_median", "median IAE", "viridis"),
        ),
        strict=True,
    ):
        pivot = (
            table.pivot_table(index=rows_key, columns=cols_key, values=col, aggfunc="median")
            if cols_key and rows_key
            else table.set_index(cols_key)[[col]].T
            if cols_key
            else table[[col]]
        )
        vals = pivot.to_numpy(dtype=float)
        im = ax.imshow(
            vals,
            cmap=cmap,
            aspect="auto",
            vmin=0 if col == "robust" else None,
            vmax=1 if col == "robust" else None,
        )
        for (i, j), v in np.ndenumerate(vals):
            ax.text(
                j,
                i,
                f"{v:.0%}" if col == "robust" else f"{v:.3g}",
                ha="center",
                va="center",
                fontsize=8,
                color="white" if cmap == "viridis" and im.norm(v) < 0.5 else "black",
            )
        ax.set_xticks(range(vals.shape[1]), [str(c) for c in pivot.columns], fontsize=8)
        ax.set_yticks(range(vals.shape[0]), [str(i) for i in pivot.index], fontsize=8)
        ax.set_xlabel(cols_key or "")
        ax.set_ylabel(rows_key or "")
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax)
    fig.suptitle(f"{study.name}: tuning grid", fontsize=10)
    fig.tight_layout()
    path = folder / "heatmap.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _worst(study: Study, ok: Any, folder: Path, plt: Any, worst: int, out: Path) -> Path:
    from .driver import replay

    rows = ok.sort_values("iae", ascending=False).head(worst)
    fig, axes = plt.subplots(2, len(rows), figsize=(3.6 * len(rows), 5), squeeze=False)
    for j, (_, row) in enumerate(rows.iterrows()):
        traj, _ = replay(study, row)
        axes[0, j].plot(traj.t, traj.w, "k--", lw=0.8)
        axes[0, j].plot(traj.t, traj.y_true, lw=1)
        axes[0, j].set_title(
            f"run {row['run']}: {label(study, row)}\nIAE {row['iae']:.3g}", fontsize=8
        )
        axes[1, j].step(traj.t, traj.u, where="post", lw=1)
        axes[1, j].set_xlabel("t [s]", fontsize=8)
    axes[0, 0].set_ylabel("w, y")
    axes[1, 0].set_ylabel("u")
    fig.suptitle(f"{study.name}: the {len(rows)} worst runs by IAE (replayed)", fontsize=10)
    fig.tight_layout()
    path = folder / "worst.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(out: str | Path, *, figures: bool = True, worst: int = 4) -> str:
    """Write the summary (and figures) of the sweep in ``out``; return the Markdown summary.

    The files are ``summary.md``, ``summary.csv`` and, with ``figures``,
    ``figures/*.png``.
    """
    store = Store(out)
    df = store.read()
    study = store.study
    if not len(df):
        return f"{out}: no rows yet\n"
    table = summary(study, df)
    text = markdown(study, table)
    sens = sv.sensitivity(study, df)
    labels = dict(zip(table["tuning"], table["label"], strict=True))
    text += sv.markdown(sens, sv.telling(sens), labels)
    failed = df[df["outcome"] != "ok"]
    if len(failed):
        text += f"\n{len(failed)} run(s) failed; first: run {failed.iloc[0]['run']} (sample "
        text += f"{failed.iloc[0]['sample']}, seed {failed.iloc[0]['seed']}): "
        text += f"{failed.iloc[0]['error']}\n"
    out = Path(out)
    (out / "summary.md").write_text(text)
    table.to_csv(out / "summary.csv", index=False)
    if figures:
        _figures(study, df, table, out / "figures", worst, out)
        if len(sens):
            import matplotlib.pyplot as plt

            ranked = sv.telling(sens, k=12)
            ranked += [c for c in dict.fromkeys(sens["column"]) if c not in ranked]
            sv.figure(sens, ranked, labels, out / "figures", plt)
    return text
