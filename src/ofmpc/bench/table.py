"""The benchmark's text table: one line per row, ending with the recommendation."""

from __future__ import annotations

import textwrap
from typing import Any

from .cells import COLUMNS, cells
from .fingerprint import summary_line
from .recommend import criteria_line, recommendation
from .targets import targets_text

__all__ = ["LEGEND", "LEGEND_WIDE", "NARROW", "WIDTH", "table"]


#: The default table's columns and widths (fits :data:`WIDTH` characters): every row's
#: step time as median, p99 and max; ``wide=True`` shows :data:`~.cells.COLUMNS`.
NARROW = {"scenario": 12, "backend": 12, "settings": 8, "setup": 6, "step": 6, "p99": 6,
          "max": 6, "qp-step": 7, "fast%": 5, "nopt": 4, "viol": 5, "dev": 5, "IAE": 6}
WIDTH = 100
LEGEND_WIDE = (
    "solve = solver alone; qp p99, qp max = 99th percentile and maximum of qp-step; bare "
    "= that native solver's own update+solve on the same QPs (median, bare p99); x bare = "
    "qp-step / bare, p99 x = qp p99 / bare p99; x gain = step / (K d gain floor); "
)
LEGEND = (
    "times: us per step (setup: ms), medians unless p95/p99/max; step = whole mpc.step, "
    "p99 and max = its 99th percentile and maximum; qp-step = whole step on steps that "
    "called the QP solver; fast% = steps without a QP; nopt = steps not solved to "
    "optimality (fallback/recovery); viol = max hard-limit violation of applied u/du; dev = "
    "max |du0 - du0_ref| against a tight reference solution; IAE = sum over outputs of "
    "integral |w - y| dt"
)


def table(results: dict[str, Any], wide: bool = False, show_targets: bool = False) -> str:
    """The result table as text, ending with the recommendation.

    The default fits 100 columns; ``wide`` adds the floors (bare solver, gain product)
    and percentiles; ``show_targets`` adds the internal targets of issues 4 and 11.
    """
    cfg = results.get("config", {})
    columns = [(name, w if wide else NARROW[name]) for name, w in COLUMNS
               if wide or name in NARROW]
    fill = textwrap.TextWrapper(width=WIDTH, subsequent_indent="  ")
    lines = fill.wrap(
        f"ofmpc bench: {cfg.get('steps_label', '?')} steps x {cfg.get('repeats')} repeat(s), "
        f"warm-up {cfg.get('warmup')}, BLAS threads {cfg.get('threads')}"
    )
    lines += fill.wrap("machine: " + summary_line(results.get("fingerprint", {})))
    lines += fill.wrap(LEGEND + ("; " + LEGEND_WIDE.rstrip("; ") if wide else ""))
    header = " ".join(_fit(name, w, i > 2) for i, (name, w) in enumerate(columns))
    lines += ["", header, "-" * len(header)]
    for row in results["rows"]:
        if row["status"] == "skipped":
            lines.append(_clip(_key_cells(row, columns) + f" skipped: {row['reason']}", wide))
            continue
        if row["status"] == "error" and not row.get("step_us"):
            lines.append(_clip(_key_cells(row, columns) + f" ERROR: {row['error']}", wide))
            continue
        texts = cells(row)
        text = " ".join(_fit(texts[name], w, i > 2) for i, (name, w) in enumerate(columns))
        if row["status"] == "error":
            text += f"  ERROR: {row['error']}"
        lines.append(_clip(text, wide))
    if show_targets:
        lines += ["", *targets_text(results)]
    lines += ["", criteria_line(), recommendation(results)]
    return "\n".join(lines)


def _fit(text: str, width: int, right: bool) -> str:
    """``text`` padded to ``width``; cut with ``~`` when longer (the JSON has it whole)."""
    if len(text) > width:
        text = text[: width - 1] + "~"
    return f"{text:>{width}}" if right else f"{text:<{width}}"


def _clip(line: str, wide: bool) -> str:
    """``line`` cut to :data:`WIDTH` characters (with ``...``) unless ``wide``."""
    return line if wide or len(line) <= WIDTH else line[: WIDTH - 3] + "..."


def _key_cells(row: dict[str, Any], columns: Any = COLUMNS) -> str:
    """The scenario, backend and settings cells of ``row`` (a skipped or failed row)."""
    return " ".join(
        _fit(c, w, False)
        for c, (_, w) in zip(
            (row["scenario"], row["backend"], row["settings_label"]), columns[:3], strict=True
        )
    )
