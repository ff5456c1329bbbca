"""The ofmpc rows, the peers and the scaling sweep of a record as Markdown tables.

Every timing is given as its median, 99th percentile and maximum (a real-time loop is
sized on its worst case).
"""

from __future__ import annotations

from typing import Any

from .cells import backend_label, cells, num, ok_rows, pct
from .fingerprint import summary_line

__all__ = ["MARKDOWN_COLUMNS", "markdown"]

#: The ofmpc table after scenario, backend and settings: (header, cell of :func:`.cells`);
#: ``"QP steps"`` is the share of steps that called the QP solver.
MARKDOWN_COLUMNS = (
    ("step med", "step"), ("step p99", "p99"), ("step max", "max"), ("QP steps", ""),
    ("QP-step med", "qp-step"), ("QP-step p99", "qp p99"), ("QP-step max", "qp max"),
    ("bare med", "bare"), ("bare p99", "bare p99"), ("x bare", "x bare"),
    ("x gain", "x gain"), ("iters med/max", "iters"), ("non-opt", "nopt"),
    ("max viol", "viol"), ("max dev", "dev"), ("IAE", "IAE"),
)


def markdown(results: dict[str, Any]) -> str:
    """The ofmpc rows, the peers and the scaling sweep as Markdown tables."""
    fp = results.get("fingerprint", {})
    out = [
        f"Machine: {summary_line(fp)}; ofmpc {fp.get('versions', {}).get('ofmpc')} "
        f"(git {fp.get('git')}), {fp.get('date')}; times in us.",
        "",
        "| scenario | backend | settings | " + " | ".join(h for h, _ in MARKDOWN_COLUMNS) + " |",
        "|---|---|---|" + "---:|" * len(MARKDOWN_COLUMNS),
    ]
    for row in results["rows"]:
        if row.get("kind", "ofmpc") != "ofmpc" or row["scenario"].startswith("scale-"):
            continue
        if row["status"] != "ok" or not row.get("step_us"):
            why = row.get("reason") or row.get("error")
            out.append(
                f"| {row['scenario']} | {row['backend']} | {row['settings_label']} | "
                f"{row['status']}: {why} |" + " |" * (len(MARKDOWN_COLUMNS) - 1)
            )
            continue
        c = cells(row)
        texts = [c[key] if key else f"{pct(row.get('solver_share'))}%"
                 for _, key in MARKDOWN_COLUMNS]
        out.append(f"| {row['scenario']} | {c['backend']} | {row['settings_label']} | "
                   + " | ".join(texts) + " |")
    out += ["", *_markdown_peers(results), "", *_markdown_scaling(results)]
    return "\n".join(out)


def _markdown_peers(results: dict[str, Any]) -> list[str]:
    peers = [r for r in results["rows"] if r.get("kind") == "peer"]
    if not peers:
        return []
    out = [
        "| scenario | implementation | step med | p99 | max | max dev from reference | IAE "
        "| best ofmpc row | its step med | speed-up |",
        "|---|---|---:|---:|---:|---:|---:|---|---:|---:|",
    ]
    for peer in peers:
        name = f"{peer['backend']} ({peer['settings'].get('via', '')})"
        if peer["status"] != "ok" or not peer.get("step_us"):
            why = peer.get("reason") or peer.get("error")
            out.append(f"| {peer['scenario']} | {name} | {peer['status']}: {why} |" + " |" * 7)
            continue
        ours = [r for r in ok_rows(results) if r["scenario"] == peer["scenario"]]
        best = min(ours, key=lambda r: r["step_us"]["median"]) if ours else None
        dev = (peer.get("deviation") or {}).get("max")
        st = peer["step_us"]
        out.append(
            f"| {peer['scenario']} | {name} | {num(st['median'])} | {num(st['p99'])} | "
            f"{num(st['max'])} | {num(dev, 2)} | {num(peer.get('iae'), 4)} | "
            + (
                f"{backend_label(best)} | {num(best['step_us']['median'])} | "
                f"{st['median'] / best['step_us']['median']:.3g}x |"
                if best
                else "- | - | - |"
            )
        )
    return out


def _markdown_scaling(results: dict[str, Any]) -> list[str]:
    rows = [r for r in ok_rows(results) if r["scenario"].startswith("scale-")]
    if not rows:
        return []
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    backends = list(dict.fromkeys((r["backend"], r["settings_label"]) for r in rows))
    out = [
        "Scaling sweep: whole step on the steps that called the QP solver, median / p99 / "
        "max [us] (x bare in brackets, medians):",
        "",
        "| backend | " + " | ".join(scen) + " |",
        "|---|" + "---:|" * len(scen),
    ]
    for backend, label in backends:
        texts = []
        for s in scen:
            row = next((r for r in rows if r["scenario"] == s and r["backend"] == backend
                        and r["settings_label"] == label), None)
            if row is None:
                texts.append("-")
                continue
            xb = row.get("floor", {}).get("qp_step_per_bare")
            st = row.get("qp_step_us") or row["step_us"]
            texts.append(f"{num(st['median'])} / {num(st['p99'])} / {num(st['max'])}"
                         + (f" ({num(xb)})" if xb else ""))
        name = backend if label == "default" else f"{backend} {label}"
        out.append(f"| {name} | " + " | ".join(texts) + " |")
    gain = []
    for s in scen:
        g = next((r["floor"].get("gain_us") for r in rows if r["scenario"] == s), None)
        gain.append(f"{num(g['median'])} / {num(g['p99'])} / {num(g['max'])}" if g else "-")
    out.append("| gain floor K d | " + " | ".join(gain) + " |")
    return out
