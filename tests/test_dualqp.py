"""The check's own exact solve (ofmpc._dualqp): the optimum's active set from nothing.

On drawn QPs its set's optimum is DAQP's; from a point a little off the optimum, with no
multipliers, the check then finds it; a wrong answer (limits ignored, a point far off) is
still rejected; rows that depend on each other and rows that cannot all hold are
handled.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from ofmpc import simulate
from ofmpc._dualqp import dual_active_set
from ofmpc.refine import ActiveSetCheck
from ofmpc.solvers import Status, get_backend
from ofmpc.solvers.base import QPData

from .test_refine_hot import _random_qp

needs_daqp = pytest.mark.skipif(
    "daqp" not in __import__("ofmpc").available_backends(), reason="needs daqp")


def _exact(check: ActiveSetCheck, g, l, u):  # noqa: E741
    """The exact solve's sides and its optimum on them (None, None: no set)."""
    lo, hi = check.bounds(l, u)
    slo, shi = (np.minimum(np.maximum(np.abs(b), 1.0), 1e300) for b in (lo, hi))
    t = scipy.linalg.solve_triangular(check.L, g, lower=True)
    side = dual_active_set(check, t, lo == hi, lo, hi, slo, shi)
    if side is None:
        return None, None
    A = np.flatnonzero(side)
    z, _ = check._solve(t, A, side[A], lo, hi)
    return side, z


def _daqp(H, C, lb, ub, l, u, g):  # noqa: E741
    backend = get_backend("daqp")
    backend.setup(QPData(H=H, g=g, C=C, l=l, u=u, lb=lb, ub=ub))
    return backend.solve(g, l, u, lb, ub)


@needs_daqp
@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31), nz=st.integers(1, 7), m=st.integers(1, 8))
def test_the_exact_solve_finds_daqp_s_optimum_on_drawn_qps(seed, nz, m):
    H, C, lb, ub, l, u, g = _random_qp(seed, nz, m)  # noqa: E741
    ref = _daqp(H, C, lb, ub, l, u, g)
    if ref.status is not Status.OPTIMAL:
        return  # an infeasible draw (DAQP gives no certificate to compare)
    check = ActiveSetCheck(H, C, lb, ub, np.linalg.cholesky(H))
    side, z = _exact(check, g, l, u)
    assert side is not None
    np.testing.assert_allclose(z, ref.x, rtol=0, atol=1e-8 * max(1.0, np.abs(ref.x).max()))


@needs_daqp
@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31), nz=st.integers(1, 6), m=st.integers(1, 6),
       off=st.sampled_from([1e-7, 1e-6, 1e-5]))
def test_the_check_finds_the_optimum_from_a_point_a_little_off_it(seed, nz, m, off):
    """No multipliers, a point a little off the optimum toward its interior (an
    interior-point solver's): the check proves the optimum, whatever the guesses read."""
    H, C, lb, ub, l, u, g = _random_qp(seed, nz, m)  # noqa: E741
    ref = _daqp(H, C, lb, ub, l, u, g)
    if ref.status is not Status.OPTIMAL:
        return
    center = _interior(C, lb, ub, l, u, ref.x)
    if center is None:
        return  # no interior to move toward (equality rows)
    x = ref.x + off * (center - ref.x)
    check = ActiveSetCheck(H, C, lb, ub, np.linalg.cholesky(H))
    check.use_maps = False
    v = check.refine(x, g, l, u)
    assert v.ok, v.reason
    np.testing.assert_allclose(v.z, ref.x, rtol=0, atol=1e-8 * max(1.0, np.abs(ref.x).max()))


def _interior(C, lb, ub, l, u, x):  # noqa: E741
    """A strictly feasible point: the Chebyshev-like centre by a tiny LP (None: none)."""
    from scipy.optimize import linprog

    nz = x.size
    rows = np.vstack([C, -C, np.eye(nz), -np.eye(nz)])
    b = np.concatenate([u, -l, ub, -lb])
    keep = np.isfinite(b)
    rows, b = rows[keep], b[keep]
    # max s: rows z + s <= b, s <= 1
    res = linprog(np.r_[np.zeros(nz), -1.0], A_ub=np.c_[rows, np.ones(len(b))], b_ub=b,
                  bounds=[(None, None)] * nz + [(None, 1.0)])
    if res.status != 0 or not res.x[-1] > 1e-6:
        return None
    return res.x[:nz]


@needs_daqp
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), nz=st.integers(1, 6), m=st.integers(1, 6))
def test_the_exact_solve_is_not_tried_for_a_point_off_its_rows(seed, nz, m):
    """The unconstrained optimum where a limit binds (a backend that ignored the limits):
    the check refines it as before (its guesses, at most ``max_changes`` corrections) but
    does not solve the QP in its stead."""
    import ofmpc.refine as refine

    H, C, lb, ub, l, u, g = _random_qp(seed, nz, m)  # noqa: E741
    check = ActiveSetCheck(H, C, lb, ub, np.linalg.cholesky(H))
    free = -np.linalg.solve(H, g)
    lo, hi = check.bounds(l, u)
    r = check.rows @ free
    if not (np.maximum(r - hi, lo - r) / np.maximum(np.abs(np.where(r > hi, hi, lo)), 1.0)
            ).max() > check.active_tol:
        return  # the limits do not bind
    calls = []
    real = refine.dual_active_set
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(refine, "dual_active_set", lambda *a: calls.append(1) or real(*a))
        check.refine(free, g, l, u)
    assert not calls


def test_the_exact_solve_s_plan_is_taken_only_near_the_solver_s_point(monkeypatch):
    """qpsolvers:clarabel's step 20 of test_limit_properties'
    test_qpsolvers_clarabel_warm_started_near_two_parallel_soft_rows: the exact solve's
    plan, 1e-7 from the solver's point, is taken; with ``NEAR`` below that distance the
    step falls back again."""
    import ofmpc.refine as refine
    from tests.properties.test_limit_properties import _parallel_soft_rows

    s = _parallel_soft_rows()
    if s is None:
        pytest.skip("qpsolvers:clarabel is not installed")
    paths, default = {}, refine.NEAR
    for near in (default, 1e-12):
        monkeypatch.setattr(refine, "NEAR", near)
        mpc = s.mpc(solver="qpsolvers:clarabel", warm_start=True)
        paths[near] = simulate(mpc, s.plant, 21, **{k: v[:21] for k, v in s.signals.items()}
                               ).path[20]
    assert paths == {default: "qp", 1e-12: "fallback"}


def test_a_row_dependent_on_the_working_set_takes_the_dual_step(monkeypatch):
    """``min 1/2 |z - (4, 4)|^2`` with the box row ``z1 <= 1`` and the rows ``0.5 z1 <=
    0.25`` (parallel to it) and ``z1 + z2 <= 7.5``: the box row is the most violated at the
    start and enters; then the parallel row, violated and dependent on it, takes the dual
    step along the dependence, which drops the box row.  The optimum ``(0.5, 4)``."""
    import ofmpc._dualqp as dualqp

    H, L = np.eye(2), np.eye(2)
    C = np.array([[0.5, 0.0], [1.0, 1.0]])
    lb, ub = np.full(2, -np.inf), np.array([1.0, np.inf])
    l, u = np.full(2, -np.inf), np.array([0.25, 7.5])  # noqa: E741
    g = -np.array([4.0, 4.0])
    steps = []
    real = np.linalg.lstsq

    def lstsq(a, b, rcond=None):  # records the dependence test's residual
        c = real(a, b, rcond=rcond)
        steps.append(float(np.abs(a @ c[0] - b).max()))
        return c

    monkeypatch.setattr(dualqp.np.linalg, "lstsq", lstsq)
    check = ActiveSetCheck(H, C, lb, ub, L)
    side, z = _exact(check, g, l, u)
    np.testing.assert_allclose(z, [0.5, 4.0], rtol=0, atol=1e-12)
    assert side.tolist() == [0, 1, 0]  # the box row left, the parallel row on its bound
    assert min(steps) <= 1e-12  # the dependent row was met
    v = check.refine(np.array([0.5 - 1e-7, 4.0 - 1e-7]), g, l, u)
    assert v.ok and np.allclose(v.z, [0.5, 4.0], rtol=0, atol=1e-12)


def test_rows_that_cannot_all_hold_give_no_set():
    """``z >= 1`` and ``z <= -1`` on the same row: primal infeasible, no set (and the check
    rejects any point)."""
    H = L = np.eye(1)
    C = np.array([[1.0], [1.0]])
    lb, ub = np.full(1, -np.inf), np.full(1, np.inf)
    l, u = np.array([1.0, -np.inf]), np.array([np.inf, -1.0])  # noqa: E741
    check = ActiveSetCheck(H, C, lb, ub, L)
    side, _ = _exact(check, np.zeros(1), l, u)
    assert side is None
    assert not check.refine(np.zeros(1), np.zeros(1), l, u).ok


def test_the_exact_solve_stops_at_the_step_s_deadline():
    """Each iteration costs an equality-constrained solve: past the step's time budget
    (``deadline``, passed down from the ladder) it gives up, and the check says no."""
    import time

    H, C, lb, ub, l, u, g = _random_qp(0, 10, 40)  # noqa: E741
    check = ActiveSetCheck(H, C, lb, ub, np.linalg.cholesky(H))
    lo, hi = check.bounds(l, u)
    slo, shi = (np.minimum(np.maximum(np.abs(b), 1.0), 1e300) for b in (lo, hi))
    t = scipy.linalg.solve_triangular(check.L, 10.0 * g, lower=True)
    args = (check, t, lo == hi, lo, hi, slo, shi)
    assert dual_active_set(*args) is not None
    assert dual_active_set(*args, deadline=time.perf_counter() - 1.0) is None


@pytest.mark.skipif("osqp" not in __import__("ofmpc").available_backends(),
                    reason="needs osqp")
@pytest.mark.parametrize("time_limit", [None, 0.5])
def test_the_ladder_hands_the_check_the_step_s_deadline(monkeypatch, paper_model,
                                                        time_limit):
    """With a step budget the check gets its end (``t0 + time_limit``); without, none."""
    import time

    import ofmpc

    seen = []
    real = ActiveSetCheck.refine

    def refine(self, *a):
        x, g, l, u, duals, certify, deadline, unit = a  # noqa: E741
        assert unit == 1.0  # (data of order one: solved unscaled)
        seen.append(deadline)
        return real(self, *a)

    monkeypatch.setattr(ActiveSetCheck, "refine", refine)
    mpc = ofmpc.MPC(paper_model, N=10, solver="osqp", fast_path=False,
                    limits=ofmpc.Limits(du_min=-0.05, du_max=0.05, u_min=-1.0, u_max=1.0),
                    time_limit=time_limit)
    t0 = time.perf_counter()
    mpc.step(0.0, 1.0)
    assert mpc.last.path == "qp" and len(seen) == 1
    if time_limit is None:
        assert seen[0] is None
    else:
        assert t0 < seen[0] <= time.perf_counter() + time_limit
