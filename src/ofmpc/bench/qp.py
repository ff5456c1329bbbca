"""``ofmpc bench qp DIR``: time and judge every backend on a folder of QPs.

The QPs are ``.npz`` files in qpsolvers' ``Problem.save`` layout: ``P, q`` and the
optional ``G, h`` (``G x <= h``), ``A, b`` (``A x = b``) and ``lb, ub`` (a missing one is
stored as a pickled ``None``, read here as absent).  Each becomes the layer's form
``l <= C x <= u, lb <= x <= ub`` with ``C = [G; A]``, ``l = [-inf; b]``, ``u = [h; b]``
(equality rows: ``l = u``).

Every backend is set up once per problem and solved ``repeats`` times on the same data
(the first solve is judged; the solve time is the median over the repeats).  The
judgement is the layer's own, by residuals, never the solver's status alone
(:meth:`~ofmpc.solvers.Solution.is_optimal` at ``accuracy``):

* **correct**: OPTIMAL and within the accuracy, or INFEASIBLE (which the layer returns
  only with a Farkas certificate it checked);
* **optimal but wrong**: the solver said solved, but its residuals exceed the accuracy
  (or the problem was proven infeasible by another backend's certificate).  Of these,
  **caught** counts the ones the layer itself turned into INACCURATE (backends with
  ``verify`` on, :attr:`~ofmpc.solvers.Backend.verify_default`); the others reached the
  caller as OPTIMAL;
* **honest failure**: any other status (a refused set-up included), the solver saying
  it did not solve the problem.

Backends run with their default options (``verify`` included).

The median solve time is over the problems a backend answered correctly (each problem's
median over its repeats); ``p99`` and ``max`` are over every timed solve of those
answers.  ``dJ`` is the largest objective difference from the best correct answer on the
same problem, relative to ``max(1, |J|)``.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ConfigurationError, OFMPCError
from ..solvers import QPData, Status, available_backends, get_backend
from ..solvers.kkt import ACCURACY

__all__ = ["QPOutcome", "load_problem", "run_qp_set", "table"]


def load_problem(path: str | Path) -> QPData:
    """A qpsolvers ``Problem`` npz file as :class:`~ofmpc.solvers.QPData`."""
    with np.load(path, allow_pickle=False) as data:
        def get(key: str) -> np.ndarray | None:
            try:
                value = data[key]
            except (KeyError, ValueError):  # absent, or a pickled None
                return None
            return None if value.dtype == object else np.asarray(value, dtype=float)

        P, q = get("P"), get("q")
        if P is None or q is None:
            raise ConfigurationError(f"{path}: a QP needs P and q")
        G, h, A, b, lb, ub = (get(k) for k in ("G", "h", "A", "b", "lb", "ub"))
    n = q.shape[0]
    P = np.atleast_2d(P)
    rows, lo, hi = [np.zeros((0, n))], [np.zeros(0)], [np.zeros(0)]
    if G is not None and h is not None:
        G, h = np.atleast_2d(G).reshape(-1, n), np.atleast_1d(h)
        rows.append(G)
        lo.append(np.full(h.shape[0], -np.inf))
        hi.append(h)
    if A is not None and b is not None:
        A, b = np.atleast_2d(A).reshape(-1, n), np.atleast_1d(b)
        rows.append(A)
        lo.append(b)
        hi.append(b)
    inf = np.full(n, np.inf)
    return QPData(H=P, g=q, C=np.vstack(rows), l=np.concatenate(lo), u=np.concatenate(hi),
                  lb=-inf if lb is None else np.atleast_1d(lb),
                  ub=inf.copy() if ub is None else np.atleast_1d(ub))


@dataclass
class QPOutcome:
    """One backend on one problem."""

    problem: str
    backend: str
    verdict: str  # "correct", "wrong" (reached the caller as OPTIMAL), "caught", "failure"
    status: str
    raw_status: str
    objective: float = math.nan
    residual: float = math.nan  # the worst relative residual (Residuals.worst)
    setup_time: float = math.nan
    solve_time: float = math.nan
    times: list[float] = field(default_factory=list)


def _one(name: str, path: Path, qp: QPData, repeats: int, accuracy: float) -> QPOutcome:
    backend = get_backend(name)
    try:
        backend.setup(qp)
    except OFMPCError as exc:
        return QPOutcome(path.stem, name, "failure", "refused", str(exc))
    first = backend.solve(qp.g)
    times = [first.solve_time] + [backend.solve(qp.g).solve_time for _ in range(repeats - 1)]
    res = first.residuals
    if first.status is Status.INFEASIBLE:
        verdict = "correct"
    elif first.status is Status.OPTIMAL:
        verdict = "correct" if first.is_optimal(accuracy) else "wrong"
    elif first.status is Status.INACCURATE and "(verification:" in first.raw_status:
        verdict = "caught"  # the solver said solved; the layer's residual check refused it
    else:
        verdict = "failure"
    return QPOutcome(path.stem, name, verdict, first.status.value, first.raw_status,
                     first.objective, res.worst() if res is not None else math.nan,
                     backend.setup_time, statistics.median(times), times)


def run_qp_set(folder: str | Path, backends: list[str] | None = None, repeats: int = 3,
               accuracy: float = ACCURACY) -> list[QPOutcome]:
    """Every backend on every ``*.npz`` QP of ``folder`` (module docstring)."""
    paths = sorted(Path(folder).glob("*.npz"))
    if not paths:
        raise ConfigurationError(f"{folder}: no .npz QP files found")
    if repeats < 1:
        raise ConfigurationError("--repeats must be >= 1")
    names = backends or [b for b in available_backends(include_qpsolvers=True) if b != "qr"]
    out: list[QPOutcome] = []
    for path in paths:
        qp = load_problem(path)
        rows = [_one(name, path, qp, repeats, accuracy) for name in names]
        if any(r.status == Status.INFEASIBLE.value for r in rows):  # proven infeasible
            for r in rows:
                if r.status == Status.OPTIMAL.value:
                    r.verdict = "wrong"

        out += rows
    return out


def summary(outcomes: list[QPOutcome]) -> list[dict[str, Any]]:
    """One row per backend: counts of each verdict, median (p99, max) times, worst dJ."""
    best: dict[str, float] = {}
    for o in outcomes:
        if o.verdict == "correct" and math.isfinite(o.objective):
            best[o.problem] = min(best.get(o.problem, math.inf), o.objective)
    rows = []
    for name in dict.fromkeys(o.backend for o in outcomes):
        mine = [o for o in outcomes if o.backend == name]
        good = [o for o in mine if o.verdict == "correct"]
        dJ = [abs(o.objective - best[o.problem]) / max(1.0, abs(best[o.problem]))
              for o in good if o.problem in best and math.isfinite(o.objective)]
        rows.append({
            "backend": name,
            "problems": len(mine),
            "correct": len(good),
            "wrong": sum(o.verdict in ("wrong", "caught") for o in mine),
            "caught": sum(o.verdict == "caught" for o in mine),
            "failure": sum(o.verdict == "failure" for o in mine),
            "solve_ms": _median([o.solve_time for o in good]) * 1e3,
            # the tail over every timed solve of the correct answers (repeats included)
            "solve_p99_ms": _percentile([t for o in good for t in o.times], 99.0) * 1e3,
            "solve_max_ms": max((t for o in good for t in o.times), default=math.nan) * 1e3,
            "setup_ms": _median([o.setup_time for o in good]) * 1e3,
            "dJ": max(dJ, default=math.nan),
        })
    return rows


def _median(values: list[float]) -> float:
    values = [v for v in values if math.isfinite(v)]
    return statistics.median(values) if values else math.nan


def _percentile(values: list[float], q: float) -> float:
    values = [v for v in values if math.isfinite(v)]
    return float(np.percentile(values, q)) if values else math.nan


def table(outcomes: list[QPOutcome], details: bool = False) -> str:
    """The per-backend table (and, with ``details``, every non-correct answer)."""
    head = (f"{'backend':<20} {'problems':>8} {'correct':>8} {'opt-but-wrong':>13} "
            f"{'(caught)':>8} {'honest fail':>11} {'solve ms':>9} {'p99 ms':>9} "
            f"{'max ms':>9} {'setup ms':>9} {'max dJ':>8}")
    lines = [head, "-" * len(head)]
    for r in summary(outcomes):
        lines.append(f"{r['backend']:<20} {r['problems']:>8} {r['correct']:>8} {r['wrong']:>13} "
                     f"{r['caught']:>8} {r['failure']:>11} {r['solve_ms']:>9.3f} "
                     f"{r['solve_p99_ms']:>9.3f} {r['solve_max_ms']:>9.3f} "
                     f"{r['setup_ms']:>9.3f} {r['dJ']:>8.1e}")
    if details:
        lines.append("")
        for o in outcomes:
            if o.verdict != "correct":
                lines.append(f"{o.problem:<20} {o.backend:<20} {o.verdict:<8} {o.status:<16} "
                             f"residual {o.residual:.1e}  {o.raw_status[:90]}")
    return "\n".join(lines)
