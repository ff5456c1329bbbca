"""The generated C timing harness and the ``ofmpc bench --codegen`` rows."""

from __future__ import annotations

import numpy as np
import pytest

from ofmpc.bench.codegen_rows import codegen_rows, table
from ofmpc.bench.scenarios import SCENARIOS
from ofmpc.codegen import CompilerNotFound, compile, find_compiler
from ofmpc.codegen._harness import time_c

try:
    find_compiler()
    NO_CC = ""
except CompilerNotFound as exc:  # pragma: no cover - the machine has gcc
    NO_CC = str(exc)

pytestmark = pytest.mark.skipif(bool(NO_CC), reason=NO_CC or "a C compiler is needed")


def test_harness_replays_the_binding_exactly(tmp_path):
    """The harness, fed the binding's own measurements, gives the same inputs and paths."""
    sc = SCENARIOS["paper-limits"]()
    mpc = sc.controller()
    c = compile(mpc, tmp_path / "a")
    w, _, _ = sc.signals(200)
    ys = 1.2 * np.sin(0.05 * np.arange(200))[:, None]
    us, paths = [], []
    for k in range(200):
        us.append(c.step(float(ys[k, 0]), float(w[k, 0])))
        paths.append(c.path)
    t = time_c(mpc, ys, w[:200], tmp_path / "b", repeats=3)
    np.testing.assert_array_equal(t.u, np.array(us))
    assert t.paths == paths
    assert t.step_ns.shape == (200,) and (t.step_ns > 0).all()
    assert t.mean_ns > 0 and t.median_ns("qp") == t.median_ns("qp")
    assert t.stack_bytes > 0 and t.state_bytes > 0
    assert np.isnan(t.median_ns("hold"))


def test_codegen_rows_table():
    rows = codegen_rows(["paper-limits"], steps=150)
    (row,) = rows
    assert row.replay_deviation == 0.0
    assert row.qp_steps > 0 and row.worst_iterations >= 1
    assert 0 < row.c_median <= row.c_max
    # the QP steps through the binding, and bare DAQP on the Python controller's QPs
    assert 0 < row.binding_qp_median <= row.binding_qp_p99
    assert 0 < row.bare_qp_median <= row.bare_qp_p99
    text = table(rows)
    assert "paper-limits" in text and "QP med" in text and "bare DAQP" in text
    ratio = f"{row.binding_qp_median / row.bare_qp_median:.2f}x"
    assert ratio in text.split("bare p99)")[1]


def test_bench_cli_codegen(capsys):
    from ofmpc.cli import main

    assert main(["bench", "--codegen", "--scenario", "paper", "--steps", "50"]) == 0
    assert "generated C step" in capsys.readouterr().out
