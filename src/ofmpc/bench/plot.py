"""The benchmark figure: per-step time distributions per backend, and the scaling curves.

Top: one panel per scenario (the non-scaling ones), a box plot of the whole-step time of
every backend (log scale; whiskers at p1/p99, the max as a dot), with the gain floor and
the median bare solver call drawn as lines.  Bottom: the median whole step on the steps
that called the QP solver against ``N`` (``scale-N*``) and against the number of channels
(``scale-ch*``), one curve per backend, and the gain floor.  Needs per-step samples in
the record (the default).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..plotting import _pyplot


def _rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    return [r for r in results["rows"] if r["status"] == "ok" and r.get("step_us")]


def _label(row: dict[str, Any]) -> str:
    name = row["backend"]
    if row["settings_label"] != "default":
        name += f"\n{row['settings_label']}"
    return name


def plot_results(results: dict[str, Any], path: str | Path) -> Path:
    """Draw the benchmark figure of a record and save it as ``path`` (PNG).

    Parameters
    ----------
    results
        A benchmark record (:mod:`.report`); the distributions need its samples.
    path
        The file to write.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        The record has no successful row.
    ImportError
        matplotlib is not installed.
    """
    plt = _pyplot()
    rows = _rows(results)
    scenarios = [
        s for s in dict.fromkeys(r["scenario"] for r in rows) if not s.startswith("scale-")
    ]
    scaling = [r for r in rows if r["scenario"].startswith("scale-")]
    ncols = max(min(len(scenarios), 3), 1)
    nrows_top = -(-len(scenarios) // ncols) if scenarios else 0
    nrows = nrows_top + (1 if scaling else 0)
    if nrows == 0:
        raise ValueError("the record has no successful rows to plot")
    fig = plt.figure(figsize=(5.2 * ncols, 3.8 * nrows), constrained_layout=True)
    grid = fig.add_gridspec(nrows, max(ncols, 2))
    for i, name in enumerate(scenarios):
        ax = fig.add_subplot(grid[i // ncols, i % ncols])
        _distribution(ax, [r for r in rows if r["scenario"] == name], name)
    if scaling:
        for j, (prefix, xlabel) in enumerate(
            (
                ("scale-N", "prediction horizon N (= Nu)"),
                ("scale-ch", "channels (ny = nu), N = 20, Nu = 5"),
            )
        ):
            ax = fig.add_subplot(grid[nrows - 1, j])
            _scaling(ax, [r for r in scaling if r["scenario"].startswith(prefix)], prefix, xlabel)
    fp = results.get("fingerprint", {})
    fig.suptitle(f"ofmpc bench: {fp.get('cpu', '')}, BLAS threads {fp.get('threads')}", fontsize=10)
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _distribution(ax: Any, rows: list[dict[str, Any]], title: str) -> None:
    data, labels, maxima = [], [], []
    for r in rows:
        samples = (r.get("samples") or {}).get("step_ns")
        if samples:
            data.append(np.asarray(samples, dtype=float) / 1e3)
            labels.append(_label(r))
            maxima.append(r["step_us"]["max"])
    if not data:
        ax.text(0.5, 0.5, "no samples in the record", ha="center", transform=ax.transAxes)
        ax.set_title(title, fontsize=9)
        return
    ax.boxplot(data, whis=(1, 99), showfliers=False, widths=0.6)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=35, ha="right", fontsize=7)
    ax.plot(range(1, len(maxima) + 1), maxima, "k.", ms=3, label="max")
    ax.set_yscale("log")
    gain = [r["floor"]["gain_us"]["median"] for r in rows if r.get("floor", {}).get("gain_us")]
    if gain:
        ax.axhline(float(np.median(gain)), color="tab:green", ls="--", lw=1, label="gain floor")
    for k, r in enumerate(rows, start=1):
        bare = r.get("floor", {}).get("bare_us")
        if bare and r.get("samples"):
            ax.plot([k - 0.3, k + 0.3], [bare["median"]] * 2, color="tab:red", lw=1.5)
    ax.plot([], [], color="tab:red", lw=1.5, label="bare solver (median)")
    ax.set_ylabel("whole step [us]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, loc="upper left")
    ax.grid(True, which="both", axis="y", alpha=0.3)


def _scaling(ax: Any, rows: list[dict[str, Any]], prefix: str, xlabel: str) -> None:
    by_backend: dict[str, list[tuple[int, float]]] = {}
    floor_pts: dict[int, float] = {}
    for r in rows:
        size = int(r["scenario"][len(prefix) :])
        stats = r.get("qp_step_us") or r["step_us"]  # the steps that do the work
        by_backend.setdefault(_label(r).replace("\n", " "), []).append((size, stats["median"]))
        gain = r.get("floor", {}).get("gain_us")
        if gain:
            floor_pts[size] = gain["median"]
    for name, pts in sorted(by_backend.items()):
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", ms=3, lw=1, label=name)
    if floor_pts:
        xs = sorted(floor_pts)
        ax.plot(xs, [floor_pts[x] for x in xs], "k--", lw=1, label="gain floor")
    ax.set_xscale("log")
    ax.set_yscale("log")
    sizes = sorted({p[0] for pts in by_backend.values() for p in pts})
    ax.set_xticks(sizes, [str(x) for x in sizes])
    ax.minorticks_off()
    ax.set_xlabel(xlabel)
    ax.set_ylabel("median whole step, QP steps [us]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
