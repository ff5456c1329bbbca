"""Per-backend facts of the solver layer: time bounds and notes (issue 10 item 5), the
ProxSuite set-up without a throwaway solve, the layer's own verification of answers."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from ofmpc.solvers import Status, available_backends, default_qp_backend, get_backend, registry
from ofmpc.solvers.base import DEFAULT_TIME_LIMIT

from .test_backends import TOL, _installed, random_qp, reference_qp, set_up

NATIVE = ["daqp", "osqp", "clarabel", "proxsuite"]


@pytest.mark.parametrize("name", [n for n in NATIVE if n != "proxsuite"])
def test_native_backends_are_time_bounded_by_default(name: str) -> None:
    if name not in available_backends():
        pytest.skip(f"{name} missing")
    backend = get_backend(name)
    assert backend.supports_time_limit and backend.time_bounded
    assert backend.options["time_limit"] == DEFAULT_TIME_LIMIT
    assert not backend.limitations
    assert not get_backend(name, time_limit=None).time_bounded  # lifted on request


def test_proxsuite_is_marked_unbounded_and_left_out_of_the_default() -> None:
    if "proxsuite" not in available_backends():
        pytest.skip("proxsuite missing")
    notes = registry.backend_notes(include_qpsolvers=True)
    assert "no time limit" in notes["proxsuite"] and "default" in notes["proxsuite"]
    assert "proxsuite" not in registry.QP_PREFERENCE
    assert default_qp_backend() != "proxsuite"
    assert not get_backend("proxsuite").time_bounded
    for name in notes:  # every note names its backend
        assert notes[name].startswith(name)
    assert "qr" in notes and "unconstrained" in notes["qr"]
    if _installed("qpsolvers:proxqp"):
        assert "no time limit" in notes["qpsolvers:proxqp"]
    assert isinstance(available_backends(True), list)  # the old return type is kept


@pytest.mark.parametrize("solver, option", [("osqp", "time_limit"), ("clarabel", "time_limit"),
                                            ("daqp", "time_limit"), ("highs", "time_limit"),
                                            ("scs", "time_limit_secs")])
def test_qpsolvers_solvers_get_their_own_time_limit(solver: str, option: str) -> None:
    pytest.importorskip("qpsolvers")
    from ofmpc.solvers import qpsolvers_

    assert qpsolvers_.TIME_OPTION[solver] == option
    if not _installed(f"qpsolvers:{solver}"):
        return  # the table entry is what a fresh machine gets
    backend = get_backend(f"qpsolvers:{solver}")
    assert backend.options[option] == DEFAULT_TIME_LIMIT and backend.time_bounded


def test_scs_is_tightened_through_qpsolvers() -> None:
    pytest.importorskip("qpsolvers")
    from ofmpc.solvers import qpsolvers_

    assert qpsolvers_.SOLVER_DEFAULTS["scs"] == {"eps_abs": 1e-9, "eps_rel": 0.0}


@pytest.mark.skipif(not _installed("proxsuite"), reason="proxsuite missing")
def test_proxsuite_setup_runs_no_solve_and_first_solve_is_right() -> None:
    qp = random_qp(3, n=6, m=5)
    backend = set_up("proxsuite", qp)
    assert backend._solver.results.info.iter == 0  # init only, no solve
    for k in range(5):  # first and later solves equal the reference
        g = qp.g * (1 + k)
        sol = backend.solve(g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        ref = reference_qp(qp.H, g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
        np.testing.assert_allclose(sol.x, ref, atol=TOL["proxsuite"], rtol=0)


@pytest.mark.skipif(not _installed("proxsuite"), reason="proxsuite missing")
def test_proxsuite_update_before_any_solve_does_not_crash() -> None:
    """The segfault of SOLVERS.md (warm start with the previous result, update before any
    solve) must not happen with the initial guess used here: run in a child process."""
    code = """
import numpy as np
from ofmpc.solvers import QPData, get_backend
rng = np.random.default_rng(1)
for trial in range(50):
    n, m = 6, 5
    M = rng.standard_normal((n, n))
    qp = QPData(H=M @ M.T + np.eye(n), g=rng.standard_normal(n), C=rng.standard_normal((m, n)),
                l=-np.ones(m), u=np.ones(m), lb=-np.ones(n), ub=np.ones(n))
    b = get_backend("proxsuite")
    b.setup(qp)
    assert b.solve(qp.g + rng.standard_normal(n)).status.value == "optimal"
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", (done.returncode, done.stderr)


@pytest.mark.skipif(not _installed("clarabel"), reason="clarabel missing")
def test_verification_turns_a_refuted_optimal_into_inaccurate() -> None:
    """Clarabel says Solved with a dual residual of 1.9e-6 on a badly scaled QP of the
    shipped set; with ``verify`` (its default) the layer reports INACCURATE, x kept."""
    from pathlib import Path

    from ofmpc.bench.qp import load_problem

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "qp_set" / "scaled_N20_0.npz"
    qp = load_problem(path)
    checked = set_up("clarabel", qp).solve(qp.g)
    raw = get_backend("clarabel", verify=False)
    raw.setup(qp)
    unchecked = raw.solve(qp.g)
    assert unchecked.status is Status.OPTIMAL and not unchecked.is_optimal()
    assert checked.status is Status.INACCURATE and "verification" in checked.raw_status
    np.testing.assert_array_equal(checked.x, unchecked.x)


@pytest.mark.parametrize("name", ["daqp", "osqp", "clarabel", "proxsuite", "qpsolvers:daqp"])
def test_verify_defaults(name: str) -> None:
    if not _installed(name):
        pytest.skip(f"{name} missing")
    expected = name not in ("daqp", "osqp")
    assert get_backend(name).verify is expected
    assert get_backend(name, verify=not expected).verify is (not expected)


def test_sparse_set_up_keeps_solving_after_updates() -> None:
    import scipy.sparse as sp

    for name in ("osqp", "clarabel"):
        if not _installed(name):
            continue
        qp = random_qp(8)
        sparse = dataclasses.replace(qp, H=sp.csc_matrix(qp.H), C=sp.csc_matrix(qp.C))
        backend = set_up(name, sparse)
        for k in range(3):
            g = qp.g + k
            sol = backend.solve(g)
            ref = reference_qp(qp.H, g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
            np.testing.assert_allclose(sol.x, ref, atol=TOL[name], rtol=0)
