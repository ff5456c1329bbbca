"""The project's own performance targets (issues 4 and 11), checked on a record."""

from __future__ import annotations

from typing import Any

from .cells import backend_label, num, ok_rows

__all__ = ["STEP_CORE_TARGETS", "TARGET_BARE", "TARGET_GAIN", "TARGET_PEERS", "targets",
           "targets_text"]

#: Targets of issue 4 (ratios are "at most", speed-ups "at least").
TARGET_GAIN = 3.0
TARGET_BARE = 1.5
TARGET_PEERS = {"qpmpc": 10.0, "python-control": 100.0}


def targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Each target of issue 4 with the measured figure and whether it is met.

    The bare-solver target is summarised per backend over the constrained scenarios
    (``value`` the worst ratio, ``detail`` the range and how many rows meet it).
    """
    out: list[dict[str, Any]] = []
    for row in ok_rows(results):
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
    for row in ok_rows(results):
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
                "row": f"{met}/{len(vals)} scenarios met; range {num(min(vals)[0])}-"
                f"{num(worst[0])} (worst: {worst[1]})",
                "value": worst[0],
                "met": met == len(vals),
            }
        )
    out += _step_core_targets(results)
    out += _peer_targets(results)
    return out


#: Issue 11's targets: (scenario, backend, figure of ``floor``, limit, what it says).
STEP_CORE_TARGETS = (
    ("mimo4-free", "qr", "step_per_gain", 4.0, "unconstrained step <= {:g}x gain floor"),
    ("paper-limits", "daqp", "step_per_gain", 4.0, "median step <= {:g}x gain floor"),
    ("paper-limits", "daqp", "qp_step_per_bare", 2.5, "QP step <= {:g}x bare solver"),
    ("paper-limits", "daqp", "qp_step_p99_per_bare_p99", 3.0,
     "QP-step p99 <= {:g}x bare p99"),
    ("mimo4", "daqp", "qp_step_per_bare", 2.0, "QP step <= {:g}x bare solver"),
    ("mimo4", "daqp", "qp_step_p99_per_bare_p99", 3.0, "QP-step p99 <= {:g}x bare p99"),
)


def _step_core_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for row in ok_rows(results):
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
    peers = list(ok_rows(results, "peer"))
    for peer in peers:
        ours = [r for r in ok_rows(results) if r["scenario"] == peer["scenario"]]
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
        lines.append(f"  {mark:>7}  {t['target']}: {num(t['value'])}  [{t['row']}]")
    lines.append("  (met/NOT MET of a bare-solver line: every scenario of that backend)")
    return lines
