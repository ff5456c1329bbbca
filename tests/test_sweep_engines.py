"""The same study gives the same metrics, bit for bit, serially, on local processes and on a
dask.distributed LocalCluster (loopback only); a lost task loses only its own runs."""

from __future__ import annotations

import pytest

pd = pytest.importorskip("pandas")

from ofmpc.cli import main  # noqa: E402
from ofmpc.sweep import from_dict, load_results, load_study, run_study  # noqa: E402
from ofmpc.sweep.driver import chunk_size_for  # noqa: E402
from ofmpc.sweep.engines import ProcessEngine, SerialEngine  # noqa: E402

from .sweep_cases import TOML, study_dict  # noqa: E402
from .test_sweep import metrics_of  # noqa: E402

# QR fast path and DAQP on the limited steps; noise on half the samples
STUDY = study_dict(study__samples=4, grid={"Qu": [0.1, 1.0], "N": [8, 12]})  # 16 runs


@pytest.fixture(scope="module")
def serial():
    df = run_study(from_dict(STUDY), engine="serial", progress=False)
    assert (df["outcome"] == "ok").all() and len(df) == 16
    assert df["n_path_qp"].sum() > 0 and df["n_path_fast"].sum() > 0
    return df


@pytest.mark.parametrize("start_method", [None, "forkserver"])
def test_local_processes_equal_serial_bit_for_bit(serial, tmp_path, start_method):
    engine = ProcessEngine(2, start_method)
    df = run_study(from_dict(STUDY), tmp_path / "o", engine=engine, chunk_size=3, progress=False)
    pd.testing.assert_frame_equal(metrics_of(df), metrics_of(serial), check_exact=True)


def test_dask_local_cluster_equals_serial_bit_for_bit(serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            worker_dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        df = run_study(from_dict(STUDY), tmp_path / "o", engine=client, progress=False)
        again = run_study(
            from_dict(STUDY),
            tmp_path / "a",
            engine=cluster.scheduler_address,
            chunk_size=5,
            progress=False,
        )
        assert client.status == "running"  # a Client given by the caller stays open
        study = tmp_path / "s.toml"
        study.write_text(TOML)
        cmd = ["sweep", str(study), "--scheduler", cluster.scheduler_address, "--quiet"]
        assert main([*cmd, "--out", str(tmp_path / "cli"), "--no-figures"]) == 0
    pd.testing.assert_frame_equal(metrics_of(df), metrics_of(serial), check_exact=True)
    pd.testing.assert_frame_equal(metrics_of(again), metrics_of(serial), check_exact=True)
    by_cli = load_results(tmp_path / "cli")
    direct = run_study(load_study(study), engine="serial", progress=False)
    pd.testing.assert_frame_equal(metrics_of(by_cli), metrics_of(direct), check_exact=True)


class _LosingEngine(SerialEngine):
    """Serial, but the task of the second chunk fails as a whole (a worker lost)."""

    def run(self, source, chunks):
        for i, (chunk, rows) in enumerate(super().run(source, chunks)):
            yield chunk, (RuntimeError("worker lost") if i == 1 else rows)


def test_a_lost_task_loses_only_its_runs_and_resume_redoes_them(serial, tmp_path):
    out = tmp_path / "o"
    df = run_study(from_dict(STUDY), out, engine=_LosingEngine(), chunk_size=4, progress=False)
    lost = df[df["outcome"] == "lost"]
    assert list(lost["run"]) == [4, 5, 6, 7]
    assert lost["error"].str.contains("RuntimeError: worker lost").all()
    assert (df.loc[df["outcome"] != "lost", "outcome"] == "ok").all()
    resumed = run_study(from_dict(STUDY), out, engine="serial", resume=True, progress=False)
    pd.testing.assert_frame_equal(metrics_of(resumed), metrics_of(serial), check_exact=True)


def test_chunk_size_keeps_tasks_long_and_workers_busy():
    assert chunk_size_for(0.05, 1000, 2) == 5  # 0.25 s per task
    assert chunk_size_for(0.05, 16, 2) == 2  # at least four tasks per worker
    assert chunk_size_for(10.0, 1000, 2) == 1
    assert ProcessEngine(2).start_method in ("fork", "forkserver", "spawn")
