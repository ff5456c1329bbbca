"""The report's last line: which backend to choose, by how much, and whether that is noise.

A row *passes* when it ran, its first moves agree with the tight reference solution
(``deviation.max <= max_dev``), its applied moves respect the hard limits
(``violation <= max_violation``) and few of its steps fell back or were not solved to
optimality (``nonoptimal_steps <= max_fallback`` of the steps).  Among the
(backend, settings) pairs that pass on every scenario they ran, the fastest by median
step wins (over several scenarios: the geometric mean over the scenarios they share).
The margin over the next one *exceeds the noise* when the winner's slowest repeat is
still faster than the runner-up's fastest repeat (repeat medians); with one repeat the
noise is unknown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .cells import backend_label

MAX_DEV = 1e-4
MAX_VIOLATION = 1e-6
MAX_FALLBACK = 0.01


@dataclass(frozen=True)
class Candidate:
    """One (backend, settings) pair: its speed over the compared scenarios."""

    label: str
    median_us: float
    low_us: float  # from the fastest repeat of each scenario
    high_us: float  # from the slowest repeat
    repeats: int


def passes(
    row: dict[str, Any],
    max_dev: float = MAX_DEV,
    max_violation: float = MAX_VIOLATION,
    max_fallback: float = MAX_FALLBACK,
) -> bool:
    """Whether ``row`` ran, is accurate, respects the limits and rarely falls back."""
    if row["status"] != "ok" or not row.get("step_us"):
        return False
    dev = (row.get("deviation") or {}).get("max")
    if dev is not None and not dev <= max_dev:
        return False
    if not (row.get("violation") or 0.0) <= max_violation:
        return False
    steps = row.get("steps", 0) * row.get("repeats", 1)
    bad = row.get("nonoptimal_steps") or 0
    return not (steps and bad > max_fallback * steps)


def _label(row: dict[str, Any]) -> str:
    label = backend_label(row)  # as in the table: qr+daqp for QR with DAQP on its QP steps
    return label if row["settings_label"] == "default" else f"{label} [{row['settings_label']}]"


def candidates(results: dict[str, Any], **limits: float) -> list[Candidate]:
    """The passing pairs, fastest first, timed on the scenarios where there is a choice."""
    rows = [r for r in results["rows"] if r.get("kind", "ofmpc") == "ofmpc"]
    by_pair: dict[str, dict[str, dict[str, Any]]] = {}
    failed: set[str] = set()
    for row in rows:
        by_pair.setdefault(_label(row), {})[row["scenario"]] = row
        if row["status"] != "skipped" and not passes(row, **limits):
            failed.add(_label(row))
    pairs = {k: v for k, v in by_pair.items() if k not in failed}
    pairs = {k: {s: r for s, r in v.items() if r["status"] == "ok"} for k, v in pairs.items()}
    pairs = {k: v for k, v in pairs.items() if v}
    counts: dict[str, int] = {}
    for scen in pairs.values():
        for s in scen:
            counts[s] = counts.get(s, 0) + 1
    shared = {s for s, c in counts.items() if c > 1} or set(counts)
    out = []
    for label, scen in pairs.items():
        if not shared <= set(scen):
            continue
        out.append(_candidate(label, [scen[s] for s in sorted(shared)]))
    return sorted(out, key=lambda c: c.median_us)


def _gmean(values: list[float]) -> float:
    return math.exp(sum(math.log(v) for v in values) / len(values))


def _candidate(label: str, rows: list[dict[str, Any]]) -> Candidate:
    reps = [r.get("repeat_median_us") or [r["step_us"]["median"]] for r in rows]
    return Candidate(
        label=label,
        median_us=_gmean([r["step_us"]["median"] for r in rows]),
        low_us=_gmean([min(x) for x in reps]),
        high_us=_gmean([max(x) for x in reps]),
        repeats=min(len(x) for x in reps),
    )


def recommendation(results: dict[str, Any], width: int = 100, **limits: float) -> str:
    """One line: the fastest passing backend, its margin over the next, and the noise.

    The spread of the repeats is left out if the line would be longer than ``width``.
    """
    ranked = candidates(results, **limits)
    if not ranked:
        return "recommended: none; no backend passed (see the nopt, viol and dev columns)"
    best = ranked[0]
    head = f"recommended: {best.label}, {best.median_us:.3g} us/step"
    if len(ranked) == 1:
        return head + "; the only backend that passed"
    nxt = ranked[1]
    head += f", {_pct(nxt.median_us / best.median_us - 1.0)} ahead of {nxt.label}"
    if min(best.repeats, nxt.repeats) < 2:
        return head + ": noise unknown, try --repeats 3"
    spread = max(best.high_us / best.low_us, nxt.high_us / nxt.low_us) - 1.0
    head += ": beyond the noise" if best.high_us < nxt.low_us else ": within the noise"
    line = head + f" (spread {_pct(spread)})"
    return line if len(line) <= width else head


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%" if abs(x) < 0.1 else f"{100 * x:.0f}%"


def criteria_line(
    max_dev: float = MAX_DEV,
    max_violation: float = MAX_VIOLATION,
    max_fallback: float = MAX_FALLBACK,
) -> str:
    """What *passes* means, for the line above the recommendation."""
    return (
        f"pass: dev <= {max_dev:.0e}, viol <= {max_violation:.0e}, nopt <= "
        f"{100 * max_fallback:g}% of steps; rank: median step; noise: spread of repeats"
    )
