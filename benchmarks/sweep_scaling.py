"""Scaling of ``ofmpc.sweep`` on this machine: 1 vs 2 local workers, ProcessPoolExecutor vs
joblib/loky, and the per-task overhead of the Dask path (LocalCluster on loopback).

    python benchmarks/sweep_scaling.py [--samples 25] [--repeats 3]

Workload: ``examples/studies/paper_robustness.toml`` cut to ``--samples`` plants per tuning
(4 tunings, 700 steps per run).  Local wall times include starting the workers (what a
user waits for); the Dask sweep is timed on a cluster already up.  The Dask per-task
overhead is the worker time one empty task costs (``--dask-tasks`` empty tasks on 2
workers).  BLAS is pinned to one thread in every worker.  The machine is shared: each
figure is the best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import resource
import statistics
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ofmpc.sweep import load_study, run_study  # noqa: E402
from ofmpc.sweep.driver import TARGET_CHUNK_SECONDS, chunk_size_for  # noqa: E402
from ofmpc.sweep.runner import empty_chunk, expand, run_chunk  # noqa: E402
from ofmpc.sweep.study import from_source  # noqa: E402

STUDY = Path(__file__).resolve().parents[1] / "examples" / "studies" / "paper_robustness.toml"


def study_with(samples: int):
    kind, text = load_study(STUDY).source
    text = re.sub(r"^samples = \d+", f"samples = {samples}", text, flags=re.M)
    return from_source(kind, text)


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def cpu_seconds() -> float:
    """CPU time of this process and of its reaped children (the pool's workers)."""
    me, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def chunks_of(study, size: int):
    runs = [(r.run, r.tuning, r.sample) for r in expand(study)]
    return [runs[i : i + size] for i in range(0, len(runs), size)]


def loky(study, size: int, workers: int) -> None:
    from joblib import Parallel, delayed

    par = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered")
    for _ in par(delayed(run_chunk)(study.source, c) for c in chunks_of(study, size)):
        pass


def dask_overhead(study, workers: int, tasks: int) -> dict[str, float]:
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        client.gather(
            client.map(empty_chunk, [study.source] * workers, [[(0, 0, 0)]] * workers, pure=False)
        )  # workers warm, study cached
        t0 = time.perf_counter()
        futs = [
            client.submit(empty_chunk, study.source, [(i, 0, 0)], pure=False) for i in range(tasks)
        ]
        client.gather(futs)
        empty = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_study(study, engine=client, progress=False)
        sweep = time.perf_counter() - t0
    return {"per_task_s": empty * workers / tasks, "sweep_s": sweep}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=25)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dask-tasks", type=int, default=400)
    args = ap.parse_args()
    study = study_with(args.samples)
    n = study.n_runs
    rows = run_study(dataclasses.replace(study), engine="serial", progress=False)
    run_s = statistics.median(rows["wall_time"])
    size = chunk_size_for(run_s, n, 2)
    print(
        f"study: {n} runs of {study.steps} steps, median run {run_s * 1e3:.1f} ms; "
        f"default chunk {size} runs (~{size * run_s:.2f} s, target {TARGET_CHUNK_SECONDS} s)"
    )
    print(f"load average before: {os.getloadavg()[0]:.2f} (the 2 cores are shared)")
    configs = {
        "serial (this process)": lambda: run_study(study, engine="serial", progress=False),
        "processes, 1 worker": lambda: run_study(study, workers=1, progress=False),
        "processes, 2 workers": lambda: run_study(study, workers=2, progress=False),
    }
    wall: dict[str, float] = {}
    share: dict[str, float] = {}
    useful: dict[str, float] = {}
    for _ in range(args.repeats):  # interleaved, so that a burst of load hits all alike
        for name, fn in configs.items():
            cpu0 = cpu_seconds()
            t0 = time.perf_counter()
            df = fn()
            t = time.perf_counter() - t0
            spent = cpu_seconds() - cpu0  # driver + workers (reaped at pool shutdown)
            if t < wall.get(name, float("inf")):
                wall[name] = t
                share[name] = df["cpu_time"].sum() / df["wall_time"].sum()
                useful[name] = df["cpu_time"].sum() / spent
    for name, t in wall.items():
        print(
            f"{name:28s} {t:6.2f} s   runs got {share[name]:.0%} of a CPU while running; "
            f"{useful[name]:.0%} of the CPU time spent was the runs'"
        )
    t_s, t1, t2 = (
        wall["serial (this process)"],
        wall["processes, 1 worker"],
        wall["processes, 2 workers"],
    )
    print(
        f"2 vs 1 worker: speed-up {t1 / t2:.2f}, efficiency {t1 / (2 * t2):.0%} (vs serial "
        f"{t_s / (2 * t2):.0%}); load average after {os.getloadavg()[0]:.2f}"
    )
    try:
        tl = best(lambda: loky(study, size, 2), args.repeats)
        print(
            f"joblib/loky, 2 workers       {tl:6.2f} s   (same chunks; its workers are reused "
            "between repeats, so start-up is not counted)"
        )
    except ImportError:
        print("joblib not installed: loky not measured")
    try:
        d = dask_overhead(study, 2, args.dask_tasks)
    except ImportError:
        print('dask.distributed not installed (pip install "ofmpc[dask]")')
        return
    chunk_s = size * run_s
    print(f"dask LocalCluster, 2 workers {d['sweep_s']:6.2f} s   (cluster already up)")
    print(
        f"dask per-task overhead       {d['per_task_s'] * 1e3:6.2f} ms of worker time per task "
        f"= {d['per_task_s'] / chunk_s:.1%} of a default chunk ({chunk_s:.2f} s), "
        f"{d['per_task_s'] / run_s:.0%} of a single run"
    )


if __name__ == "__main__":
    main()
