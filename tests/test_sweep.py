"""ofmpc.sweep: study files and their errors, seeding and replay, failures, resume, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")

from ofmpc import ConfigurationError  # noqa: E402
from ofmpc.sweep import (  # noqa: E402
    METRIC_COLUMNS,
    TIMING_COLUMNS,
    expand,
    from_dict,
    load_results,
    load_study,
    replay,
    run_study,
)
from ofmpc.sweep.build import draw, make_controller, nominal_plant  # noqa: E402
from ofmpc.sweep.metrics import compute  # noqa: E402
from ofmpc.sweep.store import Store  # noqa: E402

from .sweep_cases import TOML, study_dict  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "studies"


def metrics_of(df: pd.DataFrame) -> pd.DataFrame:
    """The reproducible part of a table: everything but the timings."""
    drop = [c for c in TIMING_COLUMNS if c in df]
    return df.drop(columns=drop).sort_values("run", ignore_index=True)


# -- study files and their errors -------------------------------------------------------------
def test_toml_study_loads_and_expands(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(TOML)
    study = load_study(path)
    assert study.tunings() == [{"Qu": 0.1}, {"Qu": 4.0}]
    runs = expand(study)
    assert [(r.run, r.tuning, r.sample) for r in runs] == [
        (0, 0, 0),
        (1, 0, 1),
        (2, 1, 0),
        (3, 1, 1),
    ]


@pytest.mark.parametrize("name", ["paper_robustness.toml", "mimo_deadtime.toml"])
def test_example_studies_load(name):
    study = load_study(EXAMPLES / name)
    assert study.n_runs >= 100
    assert nominal_plant(study).ny == make_controller(study, study.tunings()[0]).ny


BAD = [
    ({"study__samples": 0}, r"study\.samples: expected a positive integer"),
    ({"study__steps": "many"}, r"study\.steps: expected a positive integer"),
    ({"study__colour": 1}, r"\[study\] has unknown field\(s\) \['colour'\]"),
    ({"model__dt": -0.1}, r"model\.dt: expected a sampling period > 0"),
    ({"plant__gain": {"uniform": [1.3, 0.7]}}, r"plant\.gain\.uniform: expected lo <= hi"),
    ({"plant__gain": {"gauss": [1, 0.1]}}, r"plant\.gain: expected one of the distributions"),
    ({"plant__gain": "big"}, r"plant\.gain: expected a number"),
    ({"plant__extra_delay": {"uniform": [0, 2]}}, r"plant\.extra_delay.*whole numbers"),
    ({"plant__den": None}, r"plant: num and den"),
    ({"grid": {"Qx": [1.0]}}, r"grid\.Qx: not a keyword of ofmpc\.MPC"),
    ({"grid": {"Qu": []}}, r"grid\.Qu: expected a non-empty list"),
    ({"grid": {"limits.u_top": [1.0]}}, r"grid\.limits\.u_top: unknown bound"),
    ({"grid": {"Qu": [0.1, -1.0]}}, r"grid\.Qu \(tuning Qu=-1\.0\): .*Qu"),
    ({"grid": {"N": [10, 0]}}, r"grid\.N \(tuning N=0\): .*N"),
    (
        {"grid": {"limits.u_max": [1.8, -1.0]}},
        r"grid\.limits\.u_max \(tuning limits\.u_max=-1\.0\)",
    ),
    ({"grid": {"solver": ["qr", "nosuch"]}}, r"grid\.solver \(tuning solver='nosuch'\)"),
    ({"controller__limits": {"du_top": 1}}, r"controller\.limits: unknown bound"),
    (
        {"scenario__reference": {"times": [1, 2], "levels": [1]}},
        r"reference\.levels: expected a list of 2",
    ),
    ({"scenario__noise": -0.1}, r"scenario\.noise: expected standard deviations >= 0"),
    ({"scenario__preview": "yes"}, r"scenario\.preview: expected true or false"),
    ({"metrics": {"offset_tol": 0}}, r"metrics\.offset_tol: expected a number > 0"),
    ({"weather": {}}, r"unknown table\(s\) \['weather'\]"),
    ({"plant": None}, r"the table \[plant\] is required"),
]


@pytest.mark.parametrize(("change", "message"), BAD)
def test_bad_studies_name_the_field(change, message):
    with pytest.raises(ConfigurationError, match=message):
        from_dict(study_dict(**change))


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[study\nname = 1")
    with pytest.raises(ConfigurationError, match=r"bad\.toml: not valid TOML"):
        load_study(bad)
    with pytest.raises(ConfigurationError, match="does not exist"):
        load_study(tmp_path / "none.toml")
    (tmp_path / "s.yaml").write_text("")
    with pytest.raises(ConfigurationError, match=r"expected a \.toml or \.py file"):
        load_study(tmp_path / "s.yaml")


def test_mimo_plant_must_match_the_model():
    mimo = {"num": [[[1.0], [0.5]], [[0.3], [2.0]]], "den": [[[1, 1], [2, 1]], [[3, 1], [1, 1]]]}
    with pytest.raises(ConfigurationError, match="plant: expected 1 outputs and 1 inputs"):
        from_dict(study_dict(plant=mimo))


# -- seeding: common random numbers, replay -----------------------------------------------
def test_draws_depend_on_seed_and_sample_only():
    study = from_dict(study_dict())
    a, b = draw(study, 1, 1, 1), draw(study, 1, 1, 1)
    assert a.values == b.values and a.noise_seed == b.noise_seed
    np.testing.assert_array_equal(a.plant.B, b.plant.B)
    assert draw(study, 2, 1, 1).values != a.values
    other = from_dict(study_dict(study__seed=8))
    assert draw(other, 1, 1, 1).values != a.values


def test_every_tuning_meets_the_same_plants_and_replay_is_exact(tmp_path):
    df = run_study(from_dict(study_dict()), tmp_path / "o", engine="serial", progress=False)
    assert len(df) == 6 and (df["outcome"] == "ok").all()
    drawn = ["gain", "time_constant", "delay", "input_disturbance[0]"]
    t0 = df[df["tuning"] == 0][drawn].reset_index(drop=True)
    t1 = df[df["tuning"] == 1][drawn].reset_index(drop=True)
    pd.testing.assert_frame_equal(t0, t1)
    assert df["n_path_qp"].sum() > 0  # the limits bind: DAQP steps are part of the comparison
    for _, row in df.iterrows():
        traj, again = replay(tmp_path / "o", row)  # from the output folder alone
        for col in METRIC_COLUMNS:
            same = again[col] == row[col] or (
                isinstance(row[col], float) and math.isnan(row[col]) and math.isnan(again[col])
            )
            assert same, (row["run"], col, row[col], again[col])
        assert len(traj) == 150


# -- metrics ---------------------------------------------------------------------------------
def test_metrics_of_a_known_trajectory():
    from ofmpc import Trajectory

    n = 100
    t = np.arange(n) * 0.1
    w = np.where(t >= 1.0, 1.0, 0.0)[:, None]
    y = w.copy()
    y[10:20, 0] = 1.5  # 50 % overshoot for 1 s after the step, then exact
    z = np.zeros((n, 1))
    traj = Trajectory(
        t=t,
        y=y,
        y_true=y,
        u=z,
        du=z,
        w=w,
        input_disturbance=z,
        output_disturbance=z,
        status=np.array(["optimal"] * n),
        path=np.array(["fast"] * 99 + ["fallback"]),
        solve_time=np.zeros(n),
        step_time=np.full(n, 1e-5),
        cost=np.zeros(n),
    )
    settings = {
        "settle_band": 0.02,
        "offset_window": 1.0,
        "offset_tol": 1e-3,
        "limit_tol": 1e-6,
        "output_tol": 1e-3,
    }
    m = compute(traj, None, settings)
    assert m["overshoot"] == pytest.approx(0.5)
    assert m["settling_time"] == pytest.approx(1.0)
    assert m["iae"] == pytest.approx(0.5) and m["ise"] == pytest.approx(0.25)
    assert m["offset"] == 0.0 and m["offset_free"]
    assert m["fallbacks"] == 1 and m["n_optimal"] == n
    assert m["step_median_us"] == pytest.approx(10.0)


# -- failures are rows -------------------------------------------------------------------------
def test_a_run_that_raises_is_a_row_with_its_error_and_seed(tmp_path):
    # a plant gain 40 times the model's: the loop is unstable, y overflows and step() raises
    data = study_dict(plant__gain={"choice": [1.0, 40.0]}, study__steps=600, study__samples=6)
    data["controller"].pop("limits")
    # the whole float range: only the diverging gain-40 loops overflow it in 600 steps (at
    # the default data_range of 1e9 some slower divergences stop too)
    data["controller"]["data_range"] = 1e150
    df = run_study(from_dict(data), engine="serial", progress=False)
    failed = df[df["outcome"] == "error"]
    assert 0 < len(failed) < len(df)
    assert failed["error"].str.contains("MeasurementError").all()
    assert (failed["seed"] == 7).all() and (failed["gain"] == 40.0).all()
    assert (df.loc[df["outcome"] == "ok", "gain"] == 1.0).all()
    assert df.loc[df["outcome"] == "ok", "iae"].notna().all()


def test_a_run_past_its_timeout_is_a_row(tmp_path):
    df = run_study(from_dict(study_dict(study__timeout=1e-4)), engine="serial", progress=False)
    assert (df["outcome"] == "timeout").all()
    assert df["error"].str.contains("RunTimeout: run exceeded the study's timeout").all()


def test_a_python_study_with_a_factory(tmp_path):
    data = study_dict(grid={"Qu": [0.1, 0.2]})
    path = tmp_path / "s.py"
    path.write_text(
        "import ofmpc\n"
        f"STUDY = {data!r}\n"
        "def controller(model, Qu, **kw):\n"
        "    if Qu == 0.2 and kw.pop('fail', True):\n"
        "        raise RuntimeError('factory refused Qu=0.2')\n"
        "    return ofmpc.MPC(model, Qu=Qu, **kw)\n"
    )
    with pytest.raises(
        ConfigurationError, match=r"grid\.Qu \(tuning Qu=0\.2\): RuntimeError: factory refused"
    ):
        load_study(path)
    path.write_text(path.read_text().replace("kw.pop('fail', True)", "False"))
    df = run_study(load_study(path), engine="serial", progress=False)
    assert (df["outcome"] == "ok").all() and len(df) == 6


# -- output folder, resume -------------------------------------------------------------------
def test_resume_after_a_killed_sweep_loses_no_row_and_redoes_none(tmp_path):
    study = from_dict(study_dict(study__samples=4))  # 8 runs
    out = tmp_path / "o"
    full = run_study(study, tmp_path / "ref", engine="serial", progress=False)
    # a sweep killed after two chunks: its finished parts, no consolidated table
    store = Store(out, study)
    store.open(resume=False)
    first = full[full["run"].isin([0, 1, 2])]
    store.write_part(first.to_dict("records"))
    store.write_part(full[full["run"] == 5].to_dict("records"))
    (store.parts / "part-0000006-1-0.tmp").write_text("half a file")  # killed while writing
    resumed = run_study(study, out, engine="serial", resume=True, progress=False)
    assert sorted(resumed["run"]) == list(range(8))
    kept = resumed[resumed["run"].isin([0, 1, 2, 5])]
    # the rows written before the kill are the same rows (timings too: not run again)
    pd.testing.assert_frame_equal(
        kept.reset_index(drop=True),
        full[full["run"].isin([0, 1, 2, 5])].reset_index(drop=True),
        check_dtype=False,
    )
    pd.testing.assert_frame_equal(metrics_of(resumed), metrics_of(full), check_dtype=False)
    assert not list(store.parts.glob("part-*.parquet")) and (out / "runs.parquet").exists()
    # a second resume has nothing left to do
    again = run_study(study, out, engine="serial", resume=True, progress=False)
    pd.testing.assert_frame_equal(again, resumed)


def test_output_folder_guards(tmp_path):
    study = from_dict(study_dict(study__samples=1))
    run_study(study, tmp_path / "o", engine="serial", progress=False)
    with pytest.raises(ConfigurationError, match="already holds the rows.*--resume"):
        run_study(study, tmp_path / "o", engine="serial", progress=False)
    other = from_dict(study_dict(study__samples=1, study__seed=99))
    with pytest.raises(ConfigurationError, match="--resume: .* holds another study"):
        run_study(other, tmp_path / "o", engine="serial", resume=True, progress=False)
    assert len(load_results(tmp_path / "o")) == 2
    with pytest.raises(ConfigurationError, match="--workers: expected a positive integer"):
        run_study(study, tmp_path / "w", workers=0, progress=False)
    with pytest.raises(ConfigurationError, match="chunk_size: expected a positive integer"):
        run_study(study, tmp_path / "w", engine="serial", chunk_size=0, progress=False)
    with pytest.raises(ConfigurationError, match="engine: expected 'serial', 'processes'"):
        run_study(study, tmp_path / "w", engine="local", progress=False)
    assert not (tmp_path / "w").exists()  # a bad engine leaves no output folder behind


def test_cli_sweep_report_and_errors(tmp_path, capsys):
    from ofmpc.cli import main

    study = tmp_path / "s.toml"
    study.write_text(TOML)
    out = tmp_path / "o"
    assert main(["sweep", str(study), "--serial", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "| Qu=0.1 | 2 | 0 |" in text and "4 rows in" in text
    for fig in ("distributions.png", "heatmap.png", "worst.png"):
        assert (out / "figures" / fig).stat().st_size > 1000
    (out / "summary.md").unlink()
    assert main(["sweep", "report", str(out), "--no-figures"]) == 0
    assert (out / "summary.md").exists()
    meta = json.loads((out / "study.json").read_text())
    assert meta["runs"] == 4 and meta["kind"] == "toml"
    study.write_text(TOML.replace("samples = 2", "samples = -2"))
    assert main(["sweep", str(study), "--serial", "--out", str(tmp_path / "x")]) == 2
    assert "study.samples: expected a positive integer" in capsys.readouterr().err
    assert main(["sweep", "report", str(tmp_path / "nothing")]) == 2
    assert "not the output of a sweep" in capsys.readouterr().err


def test_a_sweep_killed_for_real_resumes_without_losing_or_redoing_rows(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    study = tmp_path / "s.toml"
    study.write_text(
        TOML.replace("samples = 2", "samples = 30").replace("steps = 120", "steps = 300")
    )
    out = tmp_path / "o"
    cmd = [
        sys.executable,
        "-m",
        "ofmpc.cli",
        "sweep",
        str(study),
        "--out",
        str(out),
        "--serial",
        "--chunk-size",
        "1",
        "--quiet",
        "--no-figures",
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while len(list((out / "parts").glob("part-*.parquet"))) < 5:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert time.monotonic() < deadline, "the sweep wrote no rows"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = load_results(out)
    assert 5 <= len(before) < 60 and not (out / "runs.parquet").exists()
    after = run_study(load_study(study), out, engine="serial", resume=True, progress=False)
    assert sorted(after["run"]) == list(range(60))
    kept = after.set_index("run").loc[before["run"], "wall_time"].to_numpy()
    assert (kept == before["wall_time"].to_numpy()).all()  # the same rows: not run again


def test_sensitivity_tells_which_draws_break_a_tuning():
    from ofmpc.sweep import sensitivity as sv

    study = from_dict(study_dict())
    n = 8
    df = pd.DataFrame(
        {
            "run": range(2 * n),
            "tuning": [0] * n + [1] * n,
            "sample": list(range(n)) * 2,
            "seed": 7,
            "study": "x",
            "Qu": [0.1] * n + [1.0] * n,
            "gain": [0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5] * 2,
            "delay": [0, 1] * n,
            "noise": 0.0,
            "offset_free": [True] * 6 + [False] * 2 + [True] * n,
            "within_limits": True,
            "outcome": ["ok"] * (2 * n - 1) + ["error"],
            "error": "",
        }
    )
    assert sv.drawn_columns(study, df) == ["gain", "delay"]  # noise does not vary
    sens = sv.sensitivity(study, df)
    assert sv.telling(sens) == ["gain", "delay"]
    gain = sens[sens["column"] == "gain"]
    assert list(gain.loc[gain["tuning"] == 0, "robust"]) == [1.0, 1.0, 1.0, 0.0]  # quartiles
    assert list(gain.loc[gain["tuning"] == 1, "robust"]) == [1.0, 1.0, 1.0, 0.5]  # the error
    text = sv.markdown(sens, ["delay"], {0: "Qu=0.1", 1: "Qu=1.0"})
    assert "| delay | plants | Qu=0.1 | Qu=1.0 |" in text and "| 0 | 4 | 75% | 100% |" in text


def test_without_pyarrow_the_tables_are_csv_and_read_back_the_same(tmp_path, monkeypatch):
    from ofmpc.sweep import store

    study = from_dict(study_dict(study__samples=2))
    parquet = run_study(study, tmp_path / "p", engine="serial", progress=False)
    monkeypatch.setattr(store, "table_format", lambda: "csv")
    csv = run_study(study, tmp_path / "c", engine="serial", progress=False)
    assert (tmp_path / "c" / "runs.csv").exists() and not (tmp_path / "c" / "runs.parquet").exists()
    back = load_results(tmp_path / "c")
    pd.testing.assert_frame_equal(metrics_of(back), metrics_of(parquet), check_dtype=False)
    pd.testing.assert_frame_equal(metrics_of(csv), metrics_of(parquet), check_dtype=False)
