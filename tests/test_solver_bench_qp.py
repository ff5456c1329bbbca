"""``ofmpc bench qp DIR`` on the shipped QP set (benchmarks/qp_set), with real solvers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ofmpc.bench.qp import load_problem, run_qp_set
from ofmpc.cli import main
from ofmpc.solvers import Status, available_backends

QP_SET = Path(__file__).resolve().parents[1] / "benchmarks" / "qp_set"
NATIVE = [b for b in ("daqp", "osqp", "clarabel", "proxsuite") if b in available_backends()]

needs = pytest.mark.skipif(not {"daqp", "clarabel", "osqp"} <= set(NATIVE),
                           reason="needs daqp, osqp and clarabel")


def test_the_set_is_small_and_covers_its_families() -> None:
    files = sorted(QP_SET.glob("*.npz"))
    assert 20 <= len(files) <= 60
    assert sum(f.stat().st_size for f in files) < 2_000_000
    families = {f.stem.split("_")[0] for f in files}
    assert families == {"servo", "mimo", "psd", "terminal", "infeasible", "scaled"}


def test_load_problem_reads_qpsolvers_layout() -> None:
    qpsolvers = pytest.importorskip("qpsolvers")
    for name in ("terminal_N20_0", "psd_N12_0", "servo_N10_1"):
        path = QP_SET / f"{name}.npz"
        ref = qpsolvers.Problem.load(str(path))
        qp = load_problem(path)
        np.testing.assert_array_equal(qp.H, ref.P)
        np.testing.assert_array_equal(qp.g, ref.q)
        rows = 0 if ref.G is None else ref.G.shape[0]
        if ref.G is not None:
            np.testing.assert_array_equal(qp.C[:rows], ref.G)
            np.testing.assert_array_equal(qp.u[:rows], ref.h)
            assert np.all(qp.l[:rows] == -np.inf)
        if ref.A is not None:  # equality rows: l = u = b
            np.testing.assert_array_equal(qp.C[rows:], ref.A)
            np.testing.assert_array_equal(qp.l[rows:], ref.b)
            np.testing.assert_array_equal(qp.u[rows:], ref.b)
        expect_lb = -np.inf if ref.lb is None else ref.lb
        np.testing.assert_array_equal(qp.lb, np.broadcast_to(expect_lb, qp.lb.shape))
    assert np.linalg.eigvalsh(load_problem(QP_SET / "psd_N12_0.npz").H)[0] < 1e-9  # singular


@needs
def test_command_prints_the_table_and_writes_the_record(tmp_path, capsys) -> None:
    out = tmp_path / "qp.json"
    rc = main(["bench", "qp", str(QP_SET), "--backend", "daqp,osqp", "--backend", "clarabel",
               "--repeats", "1", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0  # no answer reached the caller as optimal while its residuals refute it
    for head in ("correct", "opt-but-wrong", "(caught)", "honest fail", "solve ms"):
        assert head in text
    records = json.loads(out.read_text())
    assert {r["backend"] for r in records} == {"daqp", "osqp", "clarabel"}
    assert len(records) == 3 * len(list(QP_SET.glob("*.npz")))
    by = {(r["problem"], r["backend"]): r for r in records}
    # the infeasible QP: certificates from OSQP and Clarabel, DAQP honest (unverified)
    for name in ("osqp", "clarabel"):
        assert by["infeasible_N10_0", name]["status"] == Status.INFEASIBLE.value
        assert by["infeasible_N10_0", name]["verdict"] == "correct"
    assert by["infeasible_N10_0", "daqp"]["verdict"] == "failure"
    # semidefinite and equality-constrained QPs are solved by all three
    for problem in ("psd_N12_0", "psd_N12_1", "terminal_N20_0", "terminal_N20_1"):
        for name in ("daqp", "osqp", "clarabel"):
            assert by[problem, name]["verdict"] == "correct", by[problem, name]


@needs
def test_table_gives_median_p99_and_max_of_the_solve_times(tmp_path, capsys) -> None:
    """The p99 and max columns, recomputed from the recorded solve times of each answer."""
    out = tmp_path / "qp.json"
    assert main(["bench", "qp", str(QP_SET), "--backend", "daqp", "--repeats", "3",
                 "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "solve ms    p99 ms    max ms" in lines[0]
    (row,) = [line.split() for line in lines[2:] if line.startswith("daqp ")]
    records = [r for r in json.loads(out.read_text()) if r["verdict"] == "correct"]
    times = sorted(t for r in records for t in r["times"])
    assert len(times) == 3 * len(records)
    # linear interpolation between closest ranks, by hand
    pos = 0.99 * (len(times) - 1)
    lo = int(pos)
    p99 = times[lo] + (times[min(lo + 1, len(times) - 1)] - times[lo]) * (pos - lo)
    medians = sorted(sorted(r["times"])[1] for r in records)  # the median of 3 repeats
    mid = len(medians) // 2
    median = medians[mid] if len(medians) % 2 else 0.5 * (medians[mid - 1] + medians[mid])
    solve_ms, p99_ms, max_ms = (float(x) for x in row[6:9])
    assert solve_ms == pytest.approx(median * 1e3, abs=5e-4)
    assert p99_ms == pytest.approx(p99 * 1e3, abs=5e-4)
    assert max_ms == pytest.approx(times[-1] * 1e3, abs=5e-4)
    assert median <= p99 <= times[-1]


def test_no_optimal_answer_on_the_set_fails_is_optimal() -> None:
    """Every installed backend at its defaults: OPTIMAL implies the layer's accuracy."""
    outcomes = run_qp_set(QP_SET, repeats=1)
    wrong = [(o.problem, o.backend, o.residual) for o in outcomes if o.verdict == "wrong"]
    assert not wrong
    for o in outcomes:
        if o.problem.startswith(("servo", "mimo", "psd", "terminal")) and o.backend in NATIVE:
            assert o.verdict == "correct", (o.problem, o.backend, o.raw_status)


def test_usage_errors(tmp_path, capsys) -> None:
    assert main(["bench", "qp", str(tmp_path)]) == 2
    assert "no .npz" in capsys.readouterr().err
    np.savez(tmp_path / "bad.npz", q=np.ones(2))
    assert main(["bench", "qp", str(tmp_path), "--backend", "daqp"]) == 2
    assert "needs P and q" in capsys.readouterr().err
