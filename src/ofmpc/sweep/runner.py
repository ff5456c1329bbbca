"""One run and one chunk of runs: what a worker executes, on any engine.

A worker receives the study's *source text* and a list of :class:`Run`; it rebuilds the
study once (cached by its digest), pins BLAS to one thread, and returns one row (a plain
dict) per run.  A run that raises, or exceeds the study's ``timeout``, becomes a row with
``outcome`` ``"error"`` / ``"timeout"``, the exception text and its seed; the other runs of
the chunk go on.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..exceptions import OFMPCError
from ..simulation import simulate
from ..trajectory import Trajectory
from . import metrics as met
from .build import Draw, draw, make_controller, make_model
from .study import Study, from_source

_CACHE: dict[str, Study] = {}


class RunTimeout(OFMPCError, TimeoutError):
    """A run exceeded the study's ``timeout`` (checked after every control step)."""


@dataclass(frozen=True)
class Run:
    """One closed loop of a study: tuning ``tuning`` on plant sample ``sample``."""

    run: int
    tuning: int
    sample: int


def expand(study: Study) -> list[Run]:
    """Every run of ``study``: ``run = tuning * samples + sample``."""
    n_tunings = len(study.tunings())
    return [
        Run(t * study.samples + s, t, s) for t in range(n_tunings) for s in range(study.samples)
    ]


class _Watched:
    """The controller as ``simulate`` sees it: records ``last.violation``, enforces the timeout."""

    def __init__(self, mpc: Any, timeout: float | None) -> None:
        self._mpc = mpc
        self._deadline = None if timeout is None else time.perf_counter() + timeout
        self._timeout = timeout
        self.violation = 0.0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._mpc, name)

    def step(self, *args: Any, **kwargs: Any) -> Any:
        u = self._mpc.step(*args, **kwargs)
        last = self._mpc.last
        v = getattr(last, "violation", 0.0)
        if v and v > self.violation:
            self.violation = float(v)
        if self._deadline is not None and time.perf_counter() > self._deadline:
            raise RunTimeout(
                f"run exceeded the study's timeout of {self._timeout:g} s "
                f"at step {getattr(last, 'k', '?')}"
            )
        return u


def _cell(value: Any) -> Any:
    """A grid value as a table cell: numbers and strings as they are, the rest as JSON."""
    if isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value)


def prepare(study: Study, run: Run) -> tuple[Any, Draw]:
    """The controller of ``run``'s tuning and the draws of its sample."""
    mpc = make_controller(study, study.tunings()[run.tuning], make_model(study))
    return mpc, draw(study, run.sample, mpc.ny, mpc.nu)


def _closed_loop(study: Study, mpc: Any, d: Draw) -> tuple[Trajectory, float]:
    watched = _Watched(mpc, study.timeout)
    traj = simulate(
        watched,
        d.plant,
        study.steps,
        d.reference,
        input_disturbance=d.input_disturbance,
        output_disturbance=d.output_disturbance,
        noise=d.noise,
        seed=d.noise_seed,
        preview=study.scenario["preview"],
    )
    return traj, watched.violation


def simulate_run(study: Study, run: Run) -> Trajectory:
    """The closed-loop trajectory of ``run`` (raises what the run raises)."""
    mpc, d = prepare(study, run)
    return _closed_loop(study, mpc, d)[0]


def execute(study: Study, run: Run) -> dict[str, Any]:
    """The row of one run (never raises for a failure of the run itself)."""
    tuning = study.tunings()[run.tuning]
    row: dict[str, Any] = {
        "run": run.run,
        "tuning": run.tuning,
        "sample": run.sample,
        "seed": study.seed,
        "study": study.digest,
    }
    row.update({key: _cell(value) for key, value in tuning.items()})
    start, cpu = time.perf_counter(), time.process_time()
    try:
        mpc, d = prepare(study, run)
        row.update(d.values)  # recorded before the loop runs: a failed row keeps its draws
        traj, violation = _closed_loop(study, mpc, d)
        row.update(met.compute(traj, getattr(mpc, "limits", None), study.metrics, violation))
        row["outcome"], row["error"] = "ok", ""
    except Exception as exc:  # a failed run is data, not the end of the sweep
        row["outcome"] = "timeout" if isinstance(exc, TimeoutError) else "error"
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" ({last[0].filename.rsplit(os.sep, 1)[-1]}:{last[0].lineno})" if last else ""
        row["error"] = f"{type(exc).__name__}: {exc}{where}"
    row["wall_time"] = time.perf_counter() - start
    row["cpu_time"] = time.process_time() - cpu
    return row


def _study(source: tuple[str, str]) -> Study:
    key = source[0] + ":" + hashlib.sha256(source[1].encode()).hexdigest()
    study = _CACHE.get(key)
    if study is None:
        study = from_source(*source)
        _CACHE.clear()
        _CACHE[key] = study
    return study


def run_chunk(source: tuple[str, str], runs: Sequence[tuple[int, int, int]]) -> list[dict]:
    """Execute ``runs`` (``(run, tuning, sample)`` triples) of the study given by ``source``.

    BLAS is pinned to one thread.  The entry point of every engine's workers.
    """
    study = _study(source)
    with _OneBlasThread():
        return [execute(study, Run(*r)) for r in runs]


class _OneBlasThread:
    """``threadpoolctl.threadpool_limits(1)`` when installed.

    The environment variables are set too, for libraries loaded later.
    """

    def __enter__(self) -> None:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            self._ctx = None
            return
        self._ctx = threadpool_limits(limits=1)
        self._ctx.__enter__()

    def __exit__(self, *exc: object) -> None:
        if self._ctx is not None:
            self._ctx.__exit__(*exc)


def empty_chunk(source: tuple[str, str], runs: Sequence[tuple[int, int, int]]) -> list[dict]:
    """A task that does no run: measures an engine's per-task overhead (benchmarks)."""
    _study(source)
    return [{"run": r[0]} for r in runs]


__all__ = ["Run", "RunTimeout", "execute", "expand", "run_chunk", "simulate_run"]
