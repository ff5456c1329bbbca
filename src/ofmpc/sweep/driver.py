"""``run_study``: expand a study, run what is missing on an engine, write chunk by chunk.

The runs already in the output are skipped, the rest chunked, run on an engine, and each
finished chunk is written at once.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from ..exceptions import ConfigurationError
from .engines import SerialEngine, make_engine
from .runner import Run, _cell, execute, expand, run_chunk
from .store import Store, _pandas, order_columns, restore_dtypes
from .study import Study, load_study

#: A chunk should take this long so that an engine's per-task cost (measured: about 1 ms
#: for local processes, a few ms for Dask on loopback) stays well below 5 % of it.
TARGET_CHUNK_SECONDS = 0.25


class Progress:
    """``[#####.....] 120/800 0:14  3 failed`` redrawn in place on stderr."""

    def __init__(self, total: int, enabled: bool, stream: TextIO | None = None) -> None:
        self.total, self.enabled = max(total, 1), enabled
        self.stream = stream if stream is not None else sys.stderr
        self.done = self.failed = 0
        self.start = time.monotonic()

    def update(self, rows: list[dict[str, Any]]) -> None:
        """Count the finished ``rows`` (and the failed ones) and redraw the bar."""
        self.done += len(rows)
        self.failed += sum(r.get("outcome") != "ok" for r in rows)
        if self.enabled:
            filled = int(28 * self.done / self.total)
            t = int(time.monotonic() - self.start)
            extra = f"  {self.failed} failed" if self.failed else ""
            self.stream.write(
                f"\r[{'#' * filled}{'.' * (28 - filled)}] {self.done}/{self.total} "
                f"{t // 60}:{t % 60:02d}{extra}"
            )
            self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def chunk_size_for(run_seconds: float, n_runs: int, workers: int) -> int:
    """Runs per task: about :data:`TARGET_CHUNK_SECONDS` of work.

    But at least four tasks per worker while there are enough runs (load balance).
    """
    by_time = math.ceil(TARGET_CHUNK_SECONDS / max(run_seconds, 1e-4))
    by_balance = math.ceil(n_runs / (4 * max(workers, 1)))
    return max(1, min(by_time, by_balance))


def _lost(chunk: Any, exc: BaseException, study: Study) -> list[dict[str, Any]]:
    """Rows for the runs of a task that failed as a whole (run again by a resume)."""
    text = f"{type(exc).__name__}: {exc}"
    tunings = study.tunings()
    return [
        {
            "run": r,
            "tuning": t,
            "sample": s,
            "seed": study.seed,
            "study": study.digest,
            **{k: _cell(v) for k, v in tunings[t].items()},
            "outcome": "lost",
            "error": text,
        }
        for r, t, s in chunk
    ]


def run_study(
    study: Study | str | Path,
    out: str | Path | None = None,
    *,
    engine: Any = None,
    workers: int | None = None,
    resume: bool = False,
    chunk_size: int | None = None,
    progress: bool | None = None,
) -> Any:
    """Run every run of ``study`` and return the table, one row per run.

    Parameters
    ----------
    study
        A :class:`Study` or the path of a study file.
    out
        Folder for the rows (written chunk by chunk), the study and the report; ``None``:
        keep the rows in memory only.
    engine
        ``None`` or ``"processes"`` (local processes, the default), ``"serial"``, a
        ``distributed.Client`` or a scheduler address ``"tcp://host:port"``.
    workers
        Local processes (default: the number of CPUs).
    resume
        Continue the sweep in ``out``: runs that already have a row are not run again.
    chunk_size
        Runs per task; default: from a pilot run, so that a task takes about
        :data:`TARGET_CHUNK_SECONDS`.
    progress
        Progress bar on stderr (default: when stderr is a terminal).

    Returns
    -------
    pandas.DataFrame
        One row per run: ids and seed, tuning, drawn plant and scenario values, metrics
        (:mod:`ofmpc.sweep.metrics`), timings, ``outcome`` (``ok``, ``error``, ``timeout``,
        ``lost``) and ``error`` (the exception text).
    """
    pd = _pandas()
    if not isinstance(study, Study):
        study = load_study(study)
    if chunk_size is not None and (isinstance(chunk_size, bool) or int(chunk_size) < 1):
        raise ConfigurationError(f"chunk_size: expected a positive integer, found {chunk_size!r}")
    eng = make_engine(engine, workers)  # first: a bad engine leaves no output folder behind
    store = Store(out, study) if out is not None else None
    try:
        if store is not None:
            store.open(resume)
    except BaseException:
        eng.close()
        raise
    done = store.done() if store is not None and resume else set()
    pending = [r for r in expand(study) if r.run not in done]
    kept: list[dict[str, Any]] = []
    bar = Progress(len(pending), sys.stderr.isatty() if progress is None else progress)

    def finish(rows: list[dict[str, Any]]) -> None:
        if store is not None:
            store.write_part(rows)
        else:
            kept.extend(rows)
        bar.update(rows)

    try:
        if pending and chunk_size is None and not isinstance(eng, SerialEngine):
            pilot = pending.pop(0)  # its row is kept: a run is the same on every engine
            rows = run_chunk(study.source, [(pilot.run, pilot.tuning, pilot.sample)])
            finish(rows)
            chunk_size = chunk_size_for(rows[0]["wall_time"], len(pending), eng.workers)
        size = chunk_size or max(1, min(len(pending) // 20, 50))
        chunks = [
            [(r.run, r.tuning, r.sample) for r in pending[i : i + size]]
            for i in range(0, len(pending), size)
        ]
        for chunk, result in eng.run(study.source, chunks):
            finish(_lost(chunk, result, study) if isinstance(result, BaseException) else result)
    finally:
        eng.close()
        bar.close()
    if store is not None:
        return store.consolidate()
    df = pd.DataFrame(kept).sort_values("run", ignore_index=True)
    return restore_dtypes(df[order_columns(list(df.columns), study)], study)


def replay(study: Study | str | Path, row: Any) -> Any:
    """Run one row's closed loop again, in this process; returns ``(trajectory, row)``.

    ``row`` is a row of the table (a ``Series`` or a dict with ``run``, ``tuning`` and
    ``sample``); ``study`` the study or the output folder of the sweep.  The metrics of the
    returned row equal those of ``row`` bit for bit (timings aside).
    """
    from .runner import simulate_run
    from .store import load_study_of

    if not isinstance(study, Study):
        p = Path(study)
        study = load_study_of(p) if p.is_dir() else load_study(p)
    run = Run(int(row["run"]), int(row["tuning"]), int(row["sample"]))
    return simulate_run(study, run), execute(study, run)
