"""Engines that run chunks of a study: serial, local processes, ``dask.distributed``.

Every engine runs :func:`~ofmpc.sweep.runner.run_chunk` on ``(source, chunk)`` and yields
``(chunk, rows)`` as chunks finish, in any order; a chunk whose task failed as a whole (a
worker died, a task could not be sent) yields ``(chunk, exception)`` and the driver records
its runs as ``"lost"``, so nothing else is lost with it.

Local processes use :class:`concurrent.futures.ProcessPoolExecutor`: it is in the standard
library, yields results as they finish (so rows are written as they come), and with chunks
of ~0.25 s the per-task cost of either pool is far below 5 % of a task, so joblib/loky
(measured alongside in ``benchmarks/sweep_scaling.py``) would buy nothing but a dependency.
What matters is starting the workers: importing numpy, scipy and python-control takes
seconds per process on a loaded machine, so on Linux a single-threaded driver (the CLI)
forks its workers (nothing to import); a driver with threads (a Dask client, a GUI) could
deadlock a forked child, so it starts them from a ``forkserver`` that imports ofmpc once
(``spawn`` where there is no forkserver).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from ..exceptions import ConfigurationError
from .runner import run_chunk

Chunk = Sequence[tuple[int, int, int]]
Outcome = tuple[Chunk, Any]


def _pin_blas() -> None:
    """Process initializer: one BLAS thread, set before numpy loads its BLAS."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def default_start_method() -> str:
    """``fork`` on Linux from a single-threaded process, else ``forkserver`` or ``spawn``."""
    methods = multiprocessing.get_all_start_methods()
    if sys.platform == "linux" and "fork" in methods and threading.active_count() == 1:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


class SerialEngine:
    """Runs the chunks one after the other in this process."""

    name = "serial"
    workers = 1

    def run(self, source: tuple[str, str], chunks: Sequence[Chunk]) -> Iterator[Outcome]:
        """Run ``chunks`` in order; yield each with its rows."""
        for chunk in chunks:
            yield chunk, run_chunk(source, chunk)

    def close(self) -> None:
        """Nothing to release."""
        pass


class ProcessEngine:
    """``workers`` local processes (default: the number of CPUs)."""

    name = "processes"

    def __init__(self, workers: int | None = None, start_method: str | None = None) -> None:
        if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
            raise ConfigurationError(f"--workers: expected a positive integer, found {workers!r}")
        self.workers = int(workers) if workers else (os.cpu_count() or 1)
        self.start_method = start_method or default_start_method()
        self._pool: ProcessPoolExecutor | None = None

    def run(self, source: tuple[str, str], chunks: Sequence[Chunk]) -> Iterator[Outcome]:
        """Run ``chunks`` on a process pool; yield each with its rows (or exception) as it ends."""
        ctx = multiprocessing.get_context(self.start_method)
        if self.start_method == "forkserver":
            ctx.set_forkserver_preload(["ofmpc.sweep.runner"])
        self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_pin_blas)
        futures: dict[Future, Chunk] = {
            self._pool.submit(run_chunk, source, chunk): chunk for chunk in chunks
        }
        try:
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    exc = fut.exception()
                    yield futures[fut], (exc if exc is not None else fut.result())
        finally:
            self.close()

    def close(self) -> None:
        """Shut the pool down, cancelling what has not started."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskEngine:
    """A ``dask.distributed`` cluster as an engine.

    Give a ``Client`` you made, or a scheduler address (``tcp://host:8786``) to which the
    engine connects (and which it closes at the end).
    """

    name = "dask"

    def __init__(self, client: Any) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ImportError(
                'the Dask engine needs dask.distributed: pip install "ofmpc[dask]"'
            ) from None
        self._own = isinstance(client, str)
        if self._own:
            try:
                client = Client(client, timeout="10s")
            except OSError as exc:
                raise ConfigurationError(f"--scheduler: cannot reach {client!r}: {exc}") from exc
        self.client = client
        info = client.scheduler_info()
        self.workers = max(sum(w.get("nthreads", 1) for w in info["workers"].values()), 1)

    def run(self, source: tuple[str, str], chunks: Sequence[Chunk]) -> Iterator[Outcome]:
        """Submit ``chunks`` to the cluster; yield each with its rows (or exception) when done."""
        from distributed import as_completed

        futures = {}
        for chunk in chunks:
            fut = self.client.submit(run_chunk, source, list(chunk), pure=False)
            futures[fut.key] = (fut, chunk)
        try:
            for fut in as_completed([f for f, _ in futures.values()]):
                chunk = futures[fut.key][1]
                try:
                    yield chunk, fut.result()
                except Exception as exc:  # the task failed as a whole: its runs are lost
                    yield chunk, exc
        finally:
            for fut, _ in futures.values():
                if not fut.done():
                    fut.cancel()

    def close(self) -> None:
        """Close the client if the engine opened it."""
        if self._own:
            self.client.close()


def make_engine(engine: Any = None, workers: int | None = None) -> Any:
    """The engine named by ``engine``.

    ``None``/``"processes"`` (local processes), ``"serial"``, a ``distributed.Client``, a
    scheduler address ``"tcp://..."``, or an engine object.
    """
    if engine is None or engine == "processes":
        return ProcessEngine(workers)
    if engine == "serial":
        return SerialEngine()
    if isinstance(engine, str):
        if "://" not in engine:
            raise ConfigurationError(
                f"engine: expected 'serial', 'processes' or a scheduler address such as "
                f"tcp://127.0.0.1:8786, found {engine!r}"
            )
        return DaskEngine(engine)
    if hasattr(engine, "run") and hasattr(engine, "workers"):
        return engine
    if type(engine).__name__ == "Client":
        return DaskEngine(engine)
    raise ConfigurationError(f"engine: expected a name, an address or a Client, found {engine!r}")
