"""Results as data: the JSON record, CSV rows, the text table and the targets check.

The JSON record (schema ``ofmpc-bench/1``)::

    {"schema": "ofmpc-bench/1", "command": str, "fingerprint": {...}, "config": {...},
     "scenarios": {name: {...}}, "timer_overhead_ns": float,
     "rows": [{"key": "scenario|backend|settings", "kind": "ofmpc" | "peer",
               "scenario", "backend", "settings": {...}, "settings_label",
               "status": "ok" | "skipped" | "error", "reason" | "error", ...,
               "step_us": {"n", "median", "p95", "p99", "max", "mean"}, "solve_us", ...,
               "floor": {"gain_us", "bare_us", "step_per_gain", "qp_step_per_bare", ...},
               "samples": {"step_ns": [...], "solve_ns": [...]}}]}

Times are microseconds unless the key says otherwise.
"""

from __future__ import annotations

import csv
import json
import textwrap
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .fingerprint import summary_line
from .stats import med

SCHEMA = "ofmpc-bench/1"
ROW_KEYS = ("key", "kind", "scenario", "backend", "settings", "settings_label", "status")
#: Targets of issue 4 (ratios are "at most", speed-ups "at least").
TARGET_GAIN = 3.0
TARGET_BARE = 1.5
TARGET_PEERS = {"qpmpc": 10.0, "python-control": 100.0}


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


# -- text table ------------------------------------------------------------------------
def _num(x: Any, digits: int = 3) -> str:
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


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * float(x):.0f}"


COLUMNS = (
    ("scenario", 13),
    ("backend", 16),
    ("settings", 10),
    ("setup ms", 8),
    ("step", 7),
    ("p95", 7),
    ("p99", 7),
    ("max", 7),
    ("solve", 7),
    ("qp-step", 7),
    ("bare", 6),
    ("x bare", 6),
    ("qp p99", 7),
    ("bare p99", 8),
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


def _cells(row: dict[str, Any]) -> list[str]:
    fl = row.get("floor", {})
    st = row.get("step_us") or {}
    it = row.get("iterations")
    paths = row.get("paths", {})
    fast = None
    if paths:
        fast = paths.get("fast", 0.0) + paths.get("unconstrained", 0.0)
    dev = (row.get("deviation") or {}).get("max")
    return [
        row["scenario"],
        backend_label(row),
        row["settings_label"],
        _num(med(row.get("setup_ms"))),
        _num(st.get("median")),
        _num(st.get("p95")),
        _num(st.get("p99")),
        _num(st.get("max")),
        _num(med(row.get("solve_us"))),
        _num(med(row.get("qp_step_us"))),
        _num(med(fl.get("bare_us"))),
        _num(fl.get("qp_step_per_bare")),
        _num((row.get("qp_step_us") or {}).get("p99")),
        _num((fl.get("bare_us") or {}).get("p99")),
        _num(fl.get("qp_step_p99_per_bare_p99")),
        _num(fl.get("step_per_gain")),
        "-" if not it else f"{it['median']:g}/{it['max']}",
        _pct(fast),
        "-" if row.get("nonoptimal_steps") is None else str(row["nonoptimal_steps"]),
        _num(row.get("violation"), 2),
        _num(dev, 2),
        _num(row.get("iae"), 4),
    ]


#: The default table's columns (fits 100 characters); ``wide=True`` shows :data:`COLUMNS`.
NARROW = {"scenario": 12, "backend": 14, "settings": 9, "setup ms": 8, "step": 6, "p99": 6,
          "qp-step": 7, "fast%": 5, "nopt": 4, "viol": 6, "dev": 6, "IAE": 6}
WIDTH = 100
LEGEND_WIDE = (
    "times: us per step, medians unless p95/p99/max; step = whole mpc.step; solve = solver "
    "alone; qp-step = whole step on steps that called the QP solver; bare = that native "
    "solver's own update+solve on the same QPs; x bare = qp-step / bare; qp p99, bare p99 = "
    "their 99th percentiles, p99 x = their ratio; x gain = step / (K d gain floor); "
)
LEGEND = (
    "times: us per step, medians unless p99; step = whole mpc.step; qp-step = whole step on "
    "steps that called the QP solver; fast% = steps without a QP; nopt = steps not solved to "
    "optimality (fallback/recovery); viol = max hard-limit violation of applied u/du; dev = "
    "max |du0 - du0_ref| against a tight reference solution; IAE = sum over outputs of "
    "integral |w - y| dt"
)


def table(results: dict[str, Any], wide: bool = False, show_targets: bool = False) -> str:
    """The result table as text, ending with the recommendation.

    The default fits 100 columns; ``wide`` adds the floors (bare solver, gain product)
    and percentiles; ``show_targets`` adds the internal targets of issues 4 and 11.
    """
    from .recommend import criteria_line, recommendation

    cfg = results.get("config", {})
    keep = [i for i, (name, _) in enumerate(COLUMNS) if wide or name in NARROW]
    columns = [COLUMNS[i] if wide else (COLUMNS[i][0], NARROW[COLUMNS[i][0]]) for i in keep]
    fill = textwrap.TextWrapper(width=WIDTH, subsequent_indent="  ")
    lines = fill.wrap(
        f"ofmpc bench: {cfg.get('steps_label', '?')} steps x {cfg.get('repeats')} repeat(s), "
        f"warm-up {cfg.get('warmup')}, BLAS threads {cfg.get('threads')}"
    )
    lines += fill.wrap("machine: " + summary_line(results.get("fingerprint", {})))
    lines += fill.wrap((LEGEND_WIDE if wide else "") + LEGEND)
    header = " ".join(_fit(name, w, i > 2) for i, (name, w) in enumerate(columns))
    lines += ["", header, "-" * len(header)]
    for row in results["rows"]:
        if row["status"] == "skipped":
            lines.append(_clip(_key_cells(row, columns) + f" skipped: {row['reason']}", wide))
            continue
        if row["status"] == "error" and not row.get("step_us"):
            lines.append(_clip(_key_cells(row, columns) + f" ERROR: {row['error']}", wide))
            continue
        cells = [c for i, c in enumerate(_cells(row)) if i in keep]
        text = " ".join(
            _fit(c, w, i > 2) for i, (c, (_, w)) in enumerate(zip(cells, columns, strict=True))
        )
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
    return line if wide or len(line) <= WIDTH else line[: WIDTH - 3] + "..."


def _key_cells(row: dict[str, Any], columns: Any = COLUMNS) -> str:
    return " ".join(
        _fit(c, w, False)
        for c, (_, w) in zip(
            (row["scenario"], row["backend"], row["settings_label"]), columns[:3], strict=True
        )
    )


# -- targets ---------------------------------------------------------------------------
def _ok_rows(results: dict[str, Any], kind: str = "ofmpc") -> Iterable[dict[str, Any]]:
    for row in results["rows"]:
        if row["status"] == "ok" and row.get("kind", "ofmpc") == kind and row.get("step_us"):
            yield row


def targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target of issue 4 with the measured figure and whether it is met.

    The bare-solver target is summarised per backend over the constrained scenarios
    (``value`` the worst ratio, ``detail`` the range and how many rows meet it).
    """
    out: list[dict[str, Any]] = []
    for row in _ok_rows(results):
        if row["scenario"] == "paper" and row["backend"] == "qr":
            r = row["floor"].get("step_per_gain")
            out.append(
                {
                    "target": f"paper, unconstrained: step <= {TARGET_GAIN:g}x gain floor",
                    "row": row["key"],
                    "value": r,
                    "met": None if r is None else r <= TARGET_GAIN,
                }
            )
    by_backend: dict[str, list[tuple[float, str]]] = {}
    for row in _ok_rows(results):
        r = row.get("floor", {}).get("qp_step_per_bare")
        if r is not None and not row["backend"].startswith("qpsolvers:"):
            key = f"{backend_label(row)} [{row['settings_label']}]"
            by_backend.setdefault(key, []).append((r, row["scenario"]))
    for key, vals in by_backend.items():
        met = sum(v <= TARGET_BARE for v, _ in vals)
        worst = max(vals)
        out.append(
            {
                "target": f"with limits: QP step <= {TARGET_BARE:g}x bare solver, {key}",
                "row": f"{met}/{len(vals)} scenarios met; range {_num(min(vals)[0])}-"
                f"{_num(worst[0])} (worst: {worst[1]})",
                "value": worst[0],
                "met": met == len(vals),
            }
        )
    out += _step_core_targets(results)
    out += _peer_targets(results)
    return out


#: Issue 11's targets: (scenario, backend, figure of ``floor``, limit, what it says).
STEP_CORE_TARGETS = (
    ("paper-limits", "daqp", "step_per_gain", 4.0, "median step <= {:g}x gain floor"),
    ("paper-limits", "daqp", "qp_step_per_bare", 2.5, "QP step <= {:g}x bare solver"),
    ("paper-limits", "daqp", "qp_step_p99_per_bare_p99", 3.0,
     "QP-step p99 <= {:g}x bare p99"),
    ("mimo4", "daqp", "qp_step_per_bare", 2.0, "QP step <= {:g}x bare solver"),
    ("mimo4", "daqp", "qp_step_p99_per_bare_p99", 3.0, "QP-step p99 <= {:g}x bare p99"),
)


def _step_core_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for row in _ok_rows(results):
        if row["settings_label"] != "default":
            continue
        for scenario, backend, figure, limit, text in STEP_CORE_TARGETS:
            if row["scenario"] != scenario or row["backend"] != backend:
                continue
            r = row.get("floor", {}).get(figure)
            out.append({"target": f"(issue 11) {scenario}, {backend}: {text.format(limit)}",
                        "row": row["key"], "value": r,
                        "met": None if r is None else r <= limit})
    return out


def _peer_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    peers = list(_ok_rows(results, "peer"))
    for peer in peers:
        ours = [r for r in _ok_rows(results) if r["scenario"] == peer["scenario"]]
        if not ours:
            continue
        best = min(ours, key=lambda r: r["step_us"]["median"])
        speedup = peer["step_us"]["median"] / best["step_us"]["median"]
        need = next((v for k, v in TARGET_PEERS.items() if peer["backend"] == f"peer:{k}"), None)
        out.append(
            {
                "target": f"{best['backend']} vs {peer['backend']}"
                + (f": >= {need:g}x faster" if need else " (no target)"),
                "row": peer["key"],
                "value": speedup,
                "met": None if need is None else speedup >= need,
            }
        )
    return out


def targets_text(results: dict[str, Any]) -> list[str]:
    """The lines of the targets check (:func:`targets`): met or not, value and row."""
    items = targets(results)
    if not items:
        return ["targets: none measurable in this run"]
    lines = ["targets (issue 4) and (issue 11) where marked:"]
    for t in items:
        mark = {True: "met", False: "NOT MET", None: "-"}[t["met"]]
        lines.append(f"  {mark:>7}  {t['target']}: {_num(t['value'])}  [{t['row']}]")
    lines.append("  (met/NOT MET of a bare-solver line: every scenario of that backend)")
    return lines


# -- markdown --------------------------------------------------------------------------
def markdown(results: dict[str, Any]) -> str:
    """The ofmpc rows, the peers and the scaling sweep as Markdown tables."""
    fp = results.get("fingerprint", {})
    out = [
        f"Machine: {summary_line(fp)}; ofmpc {fp.get('versions', {}).get('ofmpc')} "
        f"(git {fp.get('git')}), {fp.get('date')}.",
        "",
        "| scenario | backend | settings | step med | p99 | QP steps | QP-step med | bare med "
        "| x bare | x gain | iters med/max | non-opt | max viol | max dev | IAE |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in results["rows"]:
        if row.get("kind", "ofmpc") != "ofmpc" or row["scenario"].startswith("scale-"):
            continue
        if row["status"] != "ok" or not row.get("step_us"):
            why = row.get("reason") or row.get("error")
            out.append(
                f"| {row['scenario']} | {row['backend']} | {row['settings_label']} | "
                f"{row['status']}: {why} |" + " |" * 11
            )
            continue
        c = dict(zip((n for n, _ in COLUMNS), _cells(row), strict=True))
        share = row.get("solver_share")
        out.append(
            f"| {row['scenario']} | {c['backend']} | {row['settings_label']} | {c['step']} | "
            f"{c['p99']} | {_pct(share)}% | {c['qp-step']} | {c['bare']} | {c['x bare']} | "
            f"{c['x gain']} | {c['iters']} | {c['nopt']} | {c['viol']} | {c['dev']} | {c['IAE']} |"
        )
    out += ["", *_markdown_peers(results), "", *_markdown_scaling(results)]
    return "\n".join(out)


def _markdown_peers(results: dict[str, Any]) -> list[str]:
    peers = [r for r in results["rows"] if r.get("kind") == "peer"]
    if not peers:
        return []
    out = [
        "| scenario | implementation | step med | p99 | max dev from reference | IAE "
        "| best ofmpc row | its step med | speed-up |",
        "|---|---|---:|---:|---:|---:|---|---:|---:|",
    ]
    for peer in peers:
        name = f"{peer['backend']} ({peer['settings'].get('via', '')})"
        if peer["status"] != "ok" or not peer.get("step_us"):
            why = peer.get("reason") or peer.get("error")
            out.append(f"| {peer['scenario']} | {name} | {peer['status']}: {why} |" + " |" * 6)
            continue
        ours = [r for r in _ok_rows(results) if r["scenario"] == peer["scenario"]]
        best = min(ours, key=lambda r: r["step_us"]["median"]) if ours else None
        dev = (peer.get("deviation") or {}).get("max")
        out.append(
            f"| {peer['scenario']} | {name} | {_num(peer['step_us']['median'])} | "
            f"{_num(peer['step_us']['p99'])} | {_num(dev, 2)} | {_num(peer.get('iae'), 4)} | "
            + (
                f"{best['backend']} | {_num(best['step_us']['median'])} | "
                f"{peer['step_us']['median'] / best['step_us']['median']:.3g}x |"
                if best
                else "- | - | - |"
            )
        )
    return out


def _markdown_scaling(results: dict[str, Any]) -> list[str]:
    rows = [r for r in _ok_rows(results) if r["scenario"].startswith("scale-")]
    if not rows:
        return []
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    backends = list(dict.fromkeys((r["backend"], r["settings_label"]) for r in rows))
    out = [
        "Scaling sweep: median whole step on the steps that called the QP solver [us] "
        "(x bare in brackets):",
        "",
        "| backend | " + " | ".join(scen) + " |",
        "|---|" + "---:|" * len(scen),
    ]
    for backend, label in backends:
        cells = []
        for s in scen:
            row = next(
                (
                    r
                    for r in rows
                    if r["scenario"] == s
                    and r["backend"] == backend
                    and r["settings_label"] == label
                ),
                None,
            )
            if row is None:
                cells.append("-")
                continue
            xb = row.get("floor", {}).get("qp_step_per_bare")
            stats = row.get("qp_step_us") or row["step_us"]
            cells.append(_num(stats["median"]) + (f" ({_num(xb)})" if xb else ""))
        name = backend if label == "default" else f"{backend} {label}"
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    gain = []
    for s in scen:
        g = next((r["floor"].get("gain_us") for r in rows if r["scenario"] == s), None)
        gain.append(_num(g["median"]) if g else "-")
    out.append("| gain floor K d | " + " | ".join(gain) + " |")
    return out
