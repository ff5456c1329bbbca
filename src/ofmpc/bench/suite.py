"""A whole benchmark run: rows x repeats (interleaved), peers, fingerprint, one record."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from ..exceptions import ConfigurationError
from . import floor, runner, summarize
from .fingerprint import fingerprint, usable_cores
from .progress import Progress
from .report import SCHEMA
from .scenarios import Scenario, resolve

SUITES: dict[str, dict[str, Any]] = {
    "quick": {"scenarios": ["core"], "repeats": 1},
    "full": {"scenarios": ["all"], "repeats": 3},
}


@contextlib.contextmanager
def pinned_threads(threads: int) -> Iterator[str]:
    """Limit BLAS/OpenMP pools to ``threads`` (threadpoolctl); yields how it was pinned."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield "not pinned: threadpoolctl missing (pip install 'ofmpc[bench]')"
        return
    with threadpool_limits(limits=threads):
        yield "threadpoolctl"


def check_threads(threads: int) -> int:
    """``threads`` checked as a BLAS thread count: a positive integer, at most the cores.

    Raises
    ------
    ConfigurationError
        ``threads`` is not a positive integer, or exceeds the cores this process may use
        (:func:`.fingerprint.usable_cores`).
    """
    cores = usable_cores()
    if not isinstance(threads, int) or threads < 1:
        raise ConfigurationError(f"--threads: expected a positive integer, found {threads!r}")
    if threads > cores:
        raise ConfigurationError(
            f"--threads {threads}: this process may use {cores} core(s); the budget is the ceiling"
        )
    return threads


def run(
    scenarios: Sequence[Scenario] | Scenario | None = None,
    backends: list[str] | None = None,
    variants: list[dict[str, Any]] | None = None,
    cfg: runner.RunConfig | None = None,
    threads: int = 1,
    progress: bool | None = None,
    peers: str | Path | None = None,
    command: str = "",
) -> dict[str, Any]:
    """Run the benchmark and return its JSON-ready record (see :mod:`.report`).

    ``scenarios``: one :class:`Scenario` (such as :func:`.problem.problem`'s) or several;
    default: the ``core`` group.
    """
    cfg = cfg or runner.RunConfig()
    if isinstance(scenarios, Scenario):
        scenarios = [scenarios]
    scenarios = list(scenarios) if scenarios is not None else resolve(None)
    variants = variants or [{}]
    threads = check_threads(threads)
    rows = runner.rows_for(scenarios, backends, variants)
    peer_jobs = _peer_jobs(peers, scenarios)
    bar = Progress(
        cfg.repeats * len(rows) + len(peer_jobs),
        enabled=sys.stderr.isatty() if progress is None else progress,
    )
    with pinned_threads(threads) as how:
        overhead = floor.timer_overhead_ns()
        for rep in range(cfg.repeats):
            for row in rows:
                bar.update(f"{rep + 1}/{cfg.repeats} {row.key}")
                runner.run_once(row, cfg)
                bar.update(advance=1)
            for job in peer_jobs if rep == 0 else ():  # peers: one repeat (slow, 10-1000x)
                bar.update(f"{rep + 1}/{cfg.repeats} {job.key}")
                job.run_once(cfg)
                bar.update(advance=1)
        bar.close()
        fp = fingerprint(threads)
    fp["thread_pinning"] = how
    out_rows = [summarize.finish(r, cfg) for r in rows] + [j.finish(cfg) for j in peer_jobs]
    return {
        "schema": SCHEMA,
        "command": command,
        "fingerprint": fp,
        "config": _config(cfg, scenarios, threads, variants, backends, peers),
        "timer_overhead_ns": overhead,
        "scenarios": {s.name: s.describe() for s in scenarios},
        "rows": out_rows,
    }


def _peer_jobs(peers: str | Path | None, scenarios: list[Scenario]) -> list[Any]:
    """The peer implementations' rows for ``scenarios`` (none without ``peers``)."""
    if peers is None:
        return []
    from .peers import load_peers, peer_rows
    from .problem import ProblemScenario

    if any(isinstance(s, ProblemScenario) for s in scenarios):
        raise ConfigurationError(
            "peers: they restate the built-in scenarios' problems, not your own "
            "controller's; leave --peers out with --problem"
        )
    return peer_rows(load_peers(peers), scenarios)


def _config(cfg: runner.RunConfig, scenarios: list[Scenario], threads: int,
            variants: list[dict[str, Any]], backends: list[str] | None,
            peers: str | Path | None) -> dict[str, Any]:
    """The record's ``config``: how the run was set up."""
    return {
        "steps": cfg.steps,
        "steps_label": cfg.steps
        if cfg.steps is not None
        else "/".join(sorted({str(s.steps) for s in scenarios})),
        "repeats": cfg.repeats,
        "warmup": cfg.warmup,
        "threads": threads,
        "warm_start": sorted({v.get("warm_start", True) for v in variants}),
        "variants": variants,
        "backends": backends,
        "peers": str(peers) if peers is not None else None,
    }


def has_errors(results: dict[str, Any]) -> bool:
    """True when a row of the record ``results`` failed (status ``error``)."""
    return any(r["status"] == "error" for r in results["rows"])
