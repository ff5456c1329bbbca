"""``ofmpc bench``: end to end on tiny configurations, the record's schema, skips, errors."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest

from ofmpc import bench
from ofmpc._setup import DEFAULT_OPTIONS
from ofmpc.bench import cli as bench_cli
from ofmpc.bench import report, runner, scenarios
from ofmpc.cli import main
from ofmpc.exceptions import BackendNotAvailable, ConfigurationError
from ofmpc.solvers import Backend, Solution, Status, available_backends, registry

TINY = ["--steps", "40", "--warmup", "5", "--no-progress"]
needs_qp = pytest.mark.skipif(
    registry.default_qp_backend() is None, reason="no QP backend installed yet"
)


@pytest.fixture(autouse=True)
def _no_custom_backends():
    saved = dict(runner.CUSTOM_BACKENDS)
    yield
    runner.CUSTOM_BACKENDS.clear()
    runner.CUSTOM_BACKENDS.update(saved)


def run_cli(tmp_path, *args):
    out = tmp_path / "run.json"
    rc = main(["bench", *TINY, "--json", str(out), *args])
    return rc, report.load_json(out)


def rows_by_backend(data):
    return {r["backend"]: r for r in data["rows"]}


# -- end to end ----------------------------------------------------------------------------
def test_cli_end_to_end_paper(tmp_path, capsys):
    rc, data = run_cli(tmp_path, "--scenario", "paper", "--csv", str(tmp_path / "r.csv"))
    assert rc == 0
    text = capsys.readouterr().out
    assert "paper" in text and "targets (issue 4)" not in text  # only with --targets
    assert text.rstrip().splitlines()[-3].startswith("recommended: qr, ")  # then the files
    (row,) = data["rows"]
    assert row["key"] == "paper|qr|default" and row["status"] == "ok"
    assert row["steps"] == 40 and row["repeats"] == 1
    for name in ("step_us", "solve_us", "setup_ms"):
        assert set(row[name]) >= {"n", "median", "p95", "p99", "max"}
        assert 0 < row[name]["median"] <= row[name]["p95"] <= row[name]["p99"] <= row[name]["max"]
    assert row["paths"] == {"unconstrained": 1.0}
    assert row["deviation"]["reference"] == "lstsq" and row["deviation"]["max"] < 1e-9
    assert row["floor"]["gain_us"]["median"] > 0 and row["floor"]["step_per_gain"] > 1
    assert len(row["samples"]["step_ns"]) == 40
    assert row["iae"] > 0 and row["violation"] == 0.0
    with open(tmp_path / "r.csv", newline="") as fh:
        (line,) = list(csv.DictReader(fh))
    assert line["key"] == "paper|qr|default" and float(line["step_us.median"]) > 0


def test_fingerprint_and_threads(tmp_path):
    _, data = run_cli(tmp_path, "--scenario", "paper", "--no-samples")
    fp = data["fingerprint"]
    assert fp["cpu"] and fp["cores"] >= 1 and fp["threads"] == 1
    assert fp["versions"]["numpy"] == np.__version__
    assert "python" in fp and "blas" in fp
    pools = fp["blas"]["threadpools"]
    if pools is not None:  # threadpoolctl installed: every BLAS pool pinned to 1
        assert fp["thread_pinning"] == "threadpoolctl"
        assert all(p["num_threads"] == 1 for p in pools if p["user_api"] == "blas")
    assert "samples" not in data["rows"][0]
    assert data["config"]["threads"] == 1


def test_report_rerenders_saved_run(tmp_path, capsys):
    run_cli(tmp_path, "--scenario", "paper", "--settings", "explicit_gain=true")
    first = capsys.readouterr().out
    rc = main(["bench", "report", str(tmp_path / "run.json"), "--csv", str(tmp_path / "x.csv")])
    assert rc == 0
    again = capsys.readouterr().out
    # the same table, re-rendered from the file (the trailing file notes differ)
    assert again.split("\nrecommended")[0] == first.split("\nrecommended")[0]
    assert "explicit_gain=true" in again
    assert (tmp_path / "x.csv").exists()


def test_report_rejects_foreign_json(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"rows": []}))
    assert main(["bench", "report", str(bad)]) == 2
    assert "schema" in capsys.readouterr().err


def test_schema_validation():
    good = {"schema": report.SCHEMA, "fingerprint": {}, "config": {}, "rows": []}
    report.validate(good)
    row = dict.fromkeys(report.ROW_KEYS, "x") | {"status": "skipped"}
    with pytest.raises(report.SchemaError, match="no reason"):
        report.validate(good | {"rows": [row]})
    with pytest.raises(report.SchemaError, match="status"):
        report.validate(good | {"rows": [row | {"status": "fine"}]})


# -- skipped and failing backends ------------------------------------------------------------
def test_unknown_backend_is_skipped(tmp_path):
    rc, data = run_cli(tmp_path, "--scenario", "paper", "--backend", "nonexistent")
    assert rc == 0
    (row,) = data["rows"]
    assert row["status"] == "skipped" and "nonexistent" in row["reason"]
    assert "step_us" not in row


def test_backend_with_missing_package_is_skipped(tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "_installed", lambda package: package is None)
    rc, data = run_cli(tmp_path, "--scenario", "paper-limits", "--backend", "daqp,osqp")
    assert rc == 0
    for row in data["rows"]:
        assert row["status"] == "skipped", row
        assert row["reason"]


def test_missing_package_reported_by_custom_factory(tmp_path):
    def factory(**_):
        raise BackendNotAvailable('solver "fancy" needs fancy: pip install fancy')

    bench.register_backend("fancy", factory)
    rc, data = run_cli(tmp_path, "--scenario", "paper", "--backend", "fancy")
    assert rc == 0
    assert rows_by_backend(data)["fancy"]["status"] == "skipped"
    assert "pip install fancy" in rows_by_backend(data)["fancy"]["reason"]


class _Boom(Backend):
    """A QP backend that fails on its first solve."""

    name = "boom"

    def _setup(self, qp):
        self.n = qp.n

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit):
        raise RuntimeError("boom: the solver crashed")


class _BadSetup(_Boom):
    name = "badsetup"

    def _setup(self, qp):
        raise MemoryError("cannot allocate the workspace")


def test_failing_backend_is_a_row_with_its_error(tmp_path, capsys):
    bench.register_backend("boom", _Boom)
    bench.register_backend("badsetup", _BadSetup)
    rc, data = run_cli(
        tmp_path, "--scenario", "paper-limits", "--steps", "300", "--backend", "boom,badsetup"
    )
    assert rc == 1  # an error row makes the command fail, after writing everything
    rows = rows_by_backend(data)
    assert rows["boom"]["status"] == "error"
    assert "RuntimeError: boom: the solver crashed" in rows["boom"]["error"]
    assert "_solve" in rows["boom"]["traceback"]
    assert rows["badsetup"]["status"] == "error"
    assert "MemoryError" in rows["badsetup"]["error"]
    out = capsys.readouterr().out
    assert "ERROR: RuntimeError: boom" in out and "ERROR: MemoryError" in out


class _Unsolved(Backend):
    """A backend that never finds a solution: steps fall back, the row still stands."""

    name = "unsolved"

    def _setup(self, qp):
        self.n = qp.n

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit):
        return Solution(x=np.full(self.n, np.nan), status=Status.ERROR, raw_status="no")


def test_solver_failures_are_counted_not_hidden(tmp_path):
    bench.register_backend("unsolved", _Unsolved)
    rc, data = run_cli(
        tmp_path, "--scenario", "paper-limits", "--steps", "300", "--backend", "unsolved"
    )
    row = rows_by_backend(data)["unsolved"]
    assert rc == 0 and row["status"] == "ok"
    assert row["paths"].get("fallback", 0) > 0
    assert row["nonoptimal_steps"] == round(row["paths"]["fallback"] * 300)
    assert row["violation"] <= 1e-12  # the fallback is clipped to the hard limits


# -- constrained rows with a real QP backend ------------------------------------------------
@needs_qp
def test_constrained_row_has_floors_and_reference(tmp_path):
    qp = registry.default_qp_backend()
    rc, data = run_cli(
        tmp_path, "--scenario", "paper-limits", "--steps", "400", "--backend", f"qr,{qp}"
    )
    assert rc == 0
    for row in data["rows"]:
        assert row["status"] == "ok"
        assert 0 < row["solver_share"] < 1  # limits active part of the time
        assert row["qp_step_us"]["n"] == round(row["solver_share"] * 400)
        fl = row["floor"]
        assert fl["native"] == qp and fl["bare_us"]["n"] == row["qp_step_us"]["n"]
        assert fl["qp_step_per_bare"] > 0 and fl["bare_ok_share"] == 1.0
        assert row["deviation"]["checked"] == 400 and row["deviation"]["max"] < 1e-5
        assert row["violation"] < 1e-6


@needs_qp
def test_warm_and_cold_variants(tmp_path):
    qp = registry.default_qp_backend()
    _, data = run_cli(tmp_path, "--scenario", "paper-limits", "--backend", qp, "--warm", "--cold")
    labels = sorted(r["settings_label"] for r in data["rows"])
    assert labels == ["warm_start=false", "warm_start=true"]


# -- pieces --------------------------------------------------------------------------------
def test_mpc_option_names_match_the_controller():
    assert runner.MPC_OPTIONS == set(DEFAULT_OPTIONS)


def test_settings_parsing_and_scoping():
    assert bench_cli.parse_settings(None) == [{}]
    parsed = bench_cli.parse_settings(["eps_abs=1e-6,polishing=true,max_iter=50", "default"])
    assert parsed == [{"eps_abs": 1e-6, "polishing": True, "max_iter": 50}, {}]
    with pytest.raises(ConfigurationError, match="KEY=VALUE"):
        bench_cli.parse_settings(["eps_abs"])
    rows = runner.rows_for(
        [scenarios.paper(True)], ["osqp", "daqp"], [{"osqp.eps_abs": 1e-6, "fast_path": False}]
    )
    got = {r.variant.backend: r.variant for r in rows}
    assert got["osqp"].label == "eps_abs=1e-06,fast_path=false"
    assert got["daqp"].label == "fast_path=false"
    assert got["osqp"].split() == ({"fast_path": False}, {"eps_abs": 1e-6})


def test_threads_beyond_the_budget_are_refused(capsys):
    assert main(["bench", *TINY, "--scenario", "paper", "--threads", "999"]) == 2
    assert "ceiling" in capsys.readouterr().err


def test_unknown_scenario_is_a_usage_error(capsys):
    assert main(["bench", *TINY, "--scenario", "nope"]) == 2
    assert "known" in capsys.readouterr().err


def test_list(capsys):
    assert main(["bench", "--list"]) == 0
    out = capsys.readouterr().out
    assert "paper-limits" in out and "scale-N100" in out and "qr" in out


def test_default_backends():
    assert runner.default_backends(scenarios.paper(False)) == ["qr"]
    constrained = runner.default_backends(scenarios.paper(True))
    assert constrained[0] == "qr"
    assert set(available_backends()) <= set(constrained)


@pytest.mark.parametrize("name", scenarios.GROUPS["core"])
def test_core_scenarios_are_long_and_activate_their_limits(name):
    sc = scenarios.SCENARIOS[name]()
    assert sc.steps >= 2000
    w, d_in, d_out = sc.signals(sc.steps)
    assert np.unique(w, axis=0).shape[0] >= 3 and np.unique(d_in, axis=0).shape[0] >= 3
    if not sc.constrained:
        return
    # without limits the closed loop moves beyond them part of the time (not always)
    free = replace(sc, limits=None)
    traj = _simulate(free)
    lim = sc.limits.resolve(sc.nu, sc.ny)
    beyond = (
        (traj.du < lim.du_min)
        | (traj.du > lim.du_max)
        | (traj.u < lim.u_min)
        | (traj.u > lim.u_max)
    ).any(axis=1)
    assert 0.02 < beyond.mean() < 0.9


def _simulate(sc):
    import ofmpc

    w, d_in, d_out = sc.signals(sc.steps)
    return ofmpc.simulate(
        sc.controller("qr"),
        sc.plant,
        sc.steps,
        reference=w,
        input_disturbance=d_in,
        output_disturbance=d_out,
    )


def test_scaling_group_sizes():
    names = scenarios.GROUPS["scaling"]
    sizes = [(s.name, s.size, s.N, s.nu) for s in scenarios.resolve(["scaling"])]
    assert [s[0] for s in sizes] == list(names)
    assert [s[2] for s in sizes if s[0].startswith("scale-N")] == [10, 20, 50, 100]
    assert [s[3] for s in sizes if s[0].startswith("scale-ch")] == [1, 2, 4, 8]


def test_gain_floor_is_timed_in_the_loop_and_timer():
    """The gain floor is timed after each step on that step's own data."""
    from ofmpc.bench import floor
    from ofmpc.plants import as_plant

    sc = scenarios.paper(False)
    mpc, plant = sc.controller("qr"), as_plant(sc.plant, sc.model.dt)
    w, d_in, d_out = sc.signals(50)
    K = mpc.unconstrained_gain()
    loop = runner.closed_loop(mpc, plant, w, d_in, d_out, 50, K)
    assert loop.gain_ns is not None and loop.gain_ns.shape == (50,) and (loop.gain_ns > 0).all()
    assert runner.closed_loop(mpc, plant, w, d_in, d_out, 5).gain_ns is None
    assert floor.timer_overhead_ns(50) >= 0


# -- peers -----------------------------------------------------------------------------------
PEERS_DIR = __import__("pathlib").Path(__file__).resolve().parents[1] / "benchmarks" / "peers"


def _peer_common():
    from ofmpc.bench.peers import load_peers

    load_peers(PEERS_DIR)  # imports the folder as a package
    import importlib

    return importlib.import_module("ofmpc_bench_peers.common")


@pytest.mark.parametrize("name", ["paper", "mimo4", "overactuated", "delay"])
def test_peer_state_space_predicts_like_the_predictor(name):
    from ofmpc import Predictor

    common = _peer_common()
    sc = scenarios.SCENARIOS[name]()
    pred = Predictor(sc.model, sc.N, sc.Nu)
    Ax, Bx, Cy, Su = common.incremental_ss(sc.model.A, sc.model.B)
    rng = np.random.default_rng(1)
    h = rng.normal(size=pred.history_size)
    v = rng.normal(size=pred.nv)
    du = np.zeros((sc.N, sc.nu))
    du[: sc.Nu] = v.reshape(sc.Nu, sc.nu)
    x, ys = h.copy(), []
    for j in range(sc.N):
        x = Ax @ x + Bx @ du[j]
        ys.append(Cy @ x)
    expected = pred.M @ h + pred.G @ v
    np.testing.assert_allclose(np.concatenate(ys), expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(Su @ h, h[pred.input_slice])


def test_peer_history_matches_the_controller_layout():
    from ofmpc import Predictor

    common = _peer_common()
    sc = scenarios.SCENARIOS["overactuated"]()
    pred = Predictor(sc.model, sc.N, sc.Nu)
    hist = common.History(sc.model.n, sc.ny, sc.nu)
    h = pred.steady_history(np.zeros(sc.ny), np.zeros(sc.nu))
    rng = np.random.default_rng(2)
    for k in range(6):
        y, u = rng.normal(size=sc.ny), rng.normal(size=sc.nu)
        hn = np.empty_like(h)
        pred.measure(h, hn, y, primed=k > 0)
        np.testing.assert_array_equal(hist.measure(y), hn)
        pred.push_input(hn, u)
        hist.applied(u)
        h = hn


def test_missing_peer_package_is_a_skipped_row(tmp_path):
    rc, data = run_cli(
        tmp_path,
        "--scenario",
        "paper-limits",
        "--backend",
        "qr",
        "--peers",
        str(PEERS_DIR),
        "--steps",
        "30",
    )
    peers = [r for r in data["rows"] if r["kind"] == "peer"]
    assert {r["backend"] for r in peers} >= {"peer:qpmpc", "peer:python-control", "peer:cvxpy"}
    for r in peers:
        assert r["status"] in ("ok", "skipped"), r
        if r["status"] == "skipped":
            assert r["reason"].startswith("not installed")
        else:
            assert r["deviation"]["max"] < 0.1 and r["step_us"]["median"] > 0


def test_the_table_has_qp_step_p99_beside_the_bare_solver_s():
    """Issue 11: the worst case of a QP step against the bare solver's, per row."""
    from ofmpc.bench.report import COLUMNS
    from ofmpc.bench.targets import _step_core_targets

    names = [c for c, _ in COLUMNS]
    assert names.index("qp p99") < names.index("bare p99") < names.index("p99 x")
    row = {"status": "ok", "kind": "ofmpc", "step_us": {"median": 1.0},
           "scenario": "mimo4", "backend": "daqp", "settings_label": "default", "key": "k",
           "floor": {"qp_step_per_bare": 1.5, "qp_step_p99_per_bare_p99": 3.5}}
    got = {t["target"]: t["met"] for t in _step_core_targets({"rows": [row]})}
    assert got == {"(issue 11) mimo4, daqp: QP step <= 2x bare solver": True,
                   "(issue 11) mimo4, daqp: QP-step p99 <= 3x bare p99": False}
