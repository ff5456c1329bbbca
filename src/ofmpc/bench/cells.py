"""One row of a benchmark record as table cells: numbers, percentages, backend labels.

Shared by the text table (:mod:`.table`), the Markdown tables (:mod:`.markdown`) and the
recommendation (:mod:`.recommend`).  Every timing of a row is reported as its median, its
99th percentile and its maximum (a real-time loop is sized on its worst case).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from .stats import med

__all__ = ["COLUMNS", "backend_label", "cells", "num", "ok_rows", "pct"]


def num(x: Any, digits: int = 3) -> str:
    """``x`` in at most ``digits`` significant figures (``-`` for None, ``nan``, ``0``)."""
    if x is None:
        return "-"
    x = float(x)
    if x != x:
        return "nan"
    if x == 0:
        return "0"
    if abs(x) >= 1000:
        return f"{x:.0f}"
    if abs(x) < 1e-3:
        return f"{x:.0e}"
    return f"{x:.{digits}g}"


def pct(x: Any) -> str:
    """A share ``x`` (0..1) as a whole percentage, ``-`` for None."""
    return "-" if x is None else f"{100 * float(x):.0f}"


#: Every column of the wide table: (name, width).  A timing is its median unless the name
#: says p95, p99 or max; ``cells(row)[name]`` is the text of one row's cell.
COLUMNS = (
    ("scenario", 13),
    ("backend", 16),
    ("settings", 10),
    ("setup", 8),
    ("step", 7),
    ("p95", 7),
    ("p99", 7),
    ("max", 7),
    ("solve", 7),
    ("qp-step", 7),
    ("qp p99", 7),
    ("qp max", 7),
    ("bare", 6),
    ("bare p99", 8),
    ("x bare", 6),
    ("p99 x", 5),
    ("x gain", 6),
    ("iters", 7),
    ("fast%", 5),
    ("nopt", 4),
    ("viol", 6),
    ("dev", 6),
    ("IAE", 6),
)


def backend_label(row: dict[str, Any]) -> str:
    """``qr+daqp`` for a QR row whose QP steps went to DAQP; the backend name otherwise."""
    qp = row.get("qp_backend")
    if row["backend"] == "qr" and qp and qp != "qr":
        return f"qr+{qp}"
    return str(row["backend"])


def cells(row: dict[str, Any]) -> dict[str, str]:
    """The text of every cell of ``row`` (a row of a record), keyed by column name."""
    fl = row.get("floor", {})
    st = row.get("step_us") or {}
    qs = row.get("qp_step_us") or {}
    bare = fl.get("bare_us") or {}
    it = row.get("iterations")
    paths = row.get("paths", {})
    fast = None
    if paths:
        fast = paths.get("fast", 0.0) + paths.get("unconstrained", 0.0)
    dev = (row.get("deviation") or {}).get("max")
    out = {
        "scenario": row["scenario"],
        "backend": backend_label(row),
        "settings": row["settings_label"],
        "setup": num(med(row.get("setup_ms"))),
        "step": num(st.get("median")),
        "p95": num(st.get("p95")),
        "p99": num(st.get("p99")),
        "max": num(st.get("max")),
        "solve": num(med(row.get("solve_us"))),
        "qp-step": num(qs.get("median")),
        "qp p99": num(qs.get("p99")),
        "qp max": num(qs.get("max")),
        "bare": num(bare.get("median")),
        "bare p99": num(bare.get("p99")),
        "x bare": num(fl.get("qp_step_per_bare")),
        "p99 x": num(fl.get("qp_step_p99_per_bare_p99")),
        "x gain": num(fl.get("step_per_gain")),
        "iters": "-" if not it else f"{it['median']:g}/{it['max']}",
        "fast%": pct(fast),
        "nopt": "-" if row.get("nonoptimal_steps") is None else str(row["nonoptimal_steps"]),
        "viol": num(row.get("violation"), 2),
        "dev": num(dev, 2),
        "IAE": num(row.get("iae"), 4),
    }
    return out


def ok_rows(results: dict[str, Any], kind: str = "ofmpc") -> Iterable[dict[str, Any]]:
    """The rows of ``kind`` (``"ofmpc"`` or ``"peer"``) that ran and have step times."""
    for row in results["rows"]:
        if row["status"] == "ok" and row.get("kind", "ofmpc") == kind and row.get("step_us"):
            yield row
