"""Results as data: the JSON record and the CSV rows.

The text table (:mod:`.table`), the Markdown tables (:mod:`.markdown`) and the targets
check (:mod:`.targets`) are re-exported here (``report.table``, ``report.markdown``,
``report.targets``).

The JSON record (schema ``ofmpc-bench/1``)::

    {"schema": "ofmpc-bench/1", "command": str, "fingerprint": {...}, "config": {...},
     "scenarios": {name: {...}}, "timer_overhead_ns": float,
     "rows": [{"key": "scenario|backend|settings", "kind": "ofmpc" | "peer",
               "scenario", "backend", "settings": {...}, "settings_label",
               "status": "ok" | "skipped" | "error", "reason" | "error", ...,
               "step_us": {"n", "median", "p95", "p99", "max", "mean"}, "solve_us", ...,
               "floor": {"gain_us", "bare_us", "step_per_gain", "qp_step_per_bare", ...},
               "samples": {"step_ns": [...], "solve_ns": [...], "qp_step": [...]}}]}

Times are microseconds unless the key says otherwise.  Every timing is a summary with
its median, p95, p99, max and mean (:func:`.stats.summary`); the tables show median, p99
and max of each (a real-time loop is sized on its worst case).  ``samples.qp_step`` says
which of ``samples.step_ns`` were steps that called the QP solver (``qp_step_us``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

# the report's parts, re-exported here as before (ofmpc.bench.report.table, ...)
from .cells import COLUMNS, backend_label  # noqa: F401
from .markdown import markdown  # noqa: F401
from .table import LEGEND, LEGEND_WIDE, NARROW, WIDTH, table  # noqa: F401
from .targets import (  # noqa: F401
    STEP_CORE_TARGETS,
    TARGET_BARE,
    TARGET_GAIN,
    TARGET_PEERS,
    targets,
    targets_text,
)

SCHEMA = "ofmpc-bench/1"
ROW_KEYS = ("key", "kind", "scenario", "backend", "settings", "settings_label", "status")


class SchemaError(ValueError):
    """A file that is not an ``ofmpc bench`` JSON record."""


def write_json(results: dict[str, Any], path: str | Path) -> None:
    """Write the record ``results`` to ``path`` as JSON (NaN kept as ``NaN``)."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(results, fh, indent=1, allow_nan=True)
        fh.write("\n")


def load_json(path: str | Path) -> dict[str, Any]:
    """Read a record written by :func:`write_json` and check its layout (:func:`validate`).

    Raises
    ------
    SchemaError
        The file is not JSON, or not an ``ofmpc bench`` record.
    OSError
        The file cannot be read.
    """
    with open(path, encoding="utf-8") as fh:
        try:
            data = json.load(fh)
        except json.JSONDecodeError as exc:
            raise SchemaError(f"{path}: not JSON ({exc})") from exc
    validate(data, str(path))
    return data  # type: ignore[no-any-return]


def validate(data: Any, where: str = "results") -> None:
    """Check the top-level layout and every row's key fields; raise SchemaError."""
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise SchemaError(f"{where}: expected a JSON object with schema {SCHEMA!r}")
    for name in ("fingerprint", "config", "rows"):
        if name not in data:
            raise SchemaError(f"{where}: missing {name!r}")
    for i, row in enumerate(data["rows"]):
        missing = [k for k in ROW_KEYS if k not in row]
        if missing:
            raise SchemaError(f"{where}: row {i} lacks {missing}")
        if row["status"] not in ("ok", "skipped", "error"):
            raise SchemaError(f"{where}: row {i} has status {row['status']!r}")
        if row["status"] == "skipped" and not row.get("reason"):
            raise SchemaError(f"{where}: skipped row {i} gives no reason")
        if row["status"] == "error" and not row.get("error"):
            raise SchemaError(f"{where}: error row {i} gives no error")


# -- CSV -------------------------------------------------------------------------------
def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    elif isinstance(obj, list):
        out[prefix[:-1]] = json.dumps(obj)
    else:
        out[prefix[:-1]] = obj
    return out


def write_csv(results: dict[str, Any], path: str | Path) -> None:
    """One line per row; nested fields as dotted columns; samples and tracebacks left out."""
    flat = []
    for row in results["rows"]:
        slim = {k: v for k, v in row.items() if k not in ("samples", "traceback")}
        slim["settings"] = json.dumps(row.get("settings", {}), sort_keys=True)
        flat.append(_flatten(slim))
    columns: list[str] = []
    for item in flat:
        columns += [c for c in item if c not in columns]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        writer.writerows(flat)
