"""The solver layer judges its answers itself (issue 16), with real solvers.

Every QP backend, through the one fixture and tolerance table of test_backends.py:
residuals computed by the layer equal a plain independent computation; planted faults
(a feasible but suboptimal point reported optimal, a false "infeasible") are caught;
infeasibility is reported only with a certificate that holds; semidefinite Hessians,
equality rows and sparse input are solved or refused clearly; random well-posed QPs
drawn by hypothesis never get an OPTIMAL answer that fails ``is_optimal``.
"""

# ruff: noqa: E741, F811  (l, u: the bounds, as in the backends; the shared fixture is imported)
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ofmpc.exceptions import IllPosedProblemError
from ofmpc.solvers import Backend, QPData, Solution, Status, get_backend
from ofmpc.solvers.kkt import ACCURACY

from .test_backends import (  # noqa: F401  (qp_backend_name: the shared fixture)
    TOL,
    infeasible_qp,
    qp_backend_name,
    random_qp,
    reference_qp,
    set_up,
)


# -- an independent computation, written out plainly --------------------------------------
def plain_residuals(qp: QPData, x, y, y_box, g=None):
    """Primal residual, dual residual, gap: loops over rows, no shared code with the layer."""
    g = qp.g if g is None else g
    n, m = qp.n, qp.m
    C = np.asarray(qp.C.toarray() if sp.issparse(qp.C) else qp.C)
    H = np.asarray(qp.H.toarray() if sp.issparse(qp.H) else qp.H)
    H = (H + H.T) / 2
    primal = 0.0
    for i in range(m):
        ci = sum(C[i, j] * x[j] for j in range(n))
        primal = max(primal, qp.l[i] - ci, ci - qp.u[i])
    for j in range(n):
        primal = max(primal, qp.lb[j] - x[j], x[j] - qp.ub[j])
    # duals on an infinite side do not count (they are not dual feasible)
    y = [0.0 if (y[i] > 0 and qp.u[i] == np.inf) or (y[i] < 0 and qp.l[i] == -np.inf)
         else y[i] for i in range(m)]
    yb = [0.0 if (y_box[j] > 0 and qp.ub[j] == np.inf) or (y_box[j] < 0 and qp.lb[j] == -np.inf)
          else y_box[j] for j in range(n)]
    dual = 0.0
    for j in range(n):
        r = sum(H[j, k] * x[k] for k in range(n)) + g[j] + sum(C[i, j] * y[i] for i in range(m))
        dual = max(dual, abs(r + yb[j]))
    support = sum(qp.u[i] * y[i] if y[i] > 0 else qp.l[i] * y[i] for i in range(m) if y[i])
    support += sum(qp.ub[j] * yb[j] if yb[j] > 0 else qp.lb[j] * yb[j] for j in range(n) if yb[j])
    xHx = sum(x[j] * H[j, k] * x[k] for j in range(n) for k in range(n))
    gap = abs(xHx + sum(g[j] * x[j] for j in range(n)) + support)
    return primal, dual, gap


def with_equality(qp: QPData, row: int = 1) -> QPData:
    """``qp`` with row ``row`` of C turned into an equality (at the reference's value)."""
    ref = reference_qp(qp.H, qp.g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
    l, u = qp.l.copy(), qp.u.copy()
    l[row] = u[row] = float(qp.C[row] @ ref) + 0.05
    return dataclasses.replace(qp, l=l, u=u)


def semidefinite_qp(seed: int, n: int = 6, rank: int = 3) -> QPData:
    """A rank-deficient H, bounded by a finite box on every variable."""
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, rank))
    C = rng.standard_normal((2, n))
    return QPData(H=M @ M.T, g=rng.standard_normal(n), C=C, l=np.array([-1.0, -np.inf]),
                  u=np.array([1.0, 0.5]), lb=-np.ones(n), ub=np.ones(n))


# -- residuals ----------------------------------------------------------------------------
def test_residuals_equal_an_independent_computation(qp_backend_name: str) -> None:
    for seed in range(4):
        qp = random_qp(seed, n=5, m=4)
        sol = set_up(qp_backend_name, qp).solve(qp.g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        res = sol.residuals
        assert res is not None and res.duals == "solver"
        primal, dual, gap = plain_residuals(qp, sol.x, sol.y_rows, sol.y_box)
        scale = 1e-12 * (1 + res.dual_scale + res.gap_scale)
        assert res.primal == pytest.approx(primal, abs=1e-12)
        assert res.dual == pytest.approx(dual, abs=scale)
        assert res.gap == pytest.approx(gap, abs=scale)
        assert sol.is_optimal(), res


def test_residuals_are_of_the_step_not_of_later_buffers(qp_backend_name: str) -> None:
    qp = random_qp(2)
    backend = set_up(qp_backend_name, qp)
    g = qp.g.copy()
    sol = backend.solve(g)
    g *= -3.0  # a caller reusing its buffer
    assert sol.is_optimal(), sol.residuals


def test_duals_do_not_alias_solver_memory(qp_backend_name: str) -> None:
    qp = random_qp(1)
    backend = set_up(qp_backend_name, qp)
    first = backend.solve(qp.g)
    kept = (first.y_rows.copy(), first.y_box.copy())
    backend.solve(-qp.g)
    np.testing.assert_array_equal(first.y_rows, kept[0])
    np.testing.assert_array_equal(first.y_box, kept[1])


# -- planted faults -----------------------------------------------------------------------
class Suboptimal(Backend):
    """A real backend whose answer is moved halfway to a feasible point (z = 0), reported
    OPTIMAL with the real duals (or none)."""

    name = "suboptimal"
    default_options = {"inner": "daqp", "duals": True}

    def _setup(self, qp):
        self.inner = get_backend(self.options["inner"])
        self.inner.setup(qp)

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit):
        sol = self.inner.solve(g, l, u, lb, ub)
        keep = self.options["duals"]
        return Solution(x=0.5 * sol.x, status=Status.OPTIMAL, raw_status="planted",
                        y_rows=sol.y_rows if keep else None, y_box=sol.y_box if keep else None)


class FalselyInfeasible(Backend):
    """A real backend that reports INFEASIBLE with some "certificate" on a feasible QP."""

    name = "falsely-infeasible"
    default_options = {"inner": "daqp", "certificate": "none"}

    def _setup(self, qp):
        self.inner = get_backend(self.options["inner"])
        self.inner.setup(qp)

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit):
        sol = self.inner.solve(g, l, u, lb, ub)
        kind = self.options["certificate"]
        y, yb = {"none": (None, None), "duals": (sol.y_rows, sol.y_box),
                 "random": (np.random.default_rng(0).standard_normal(len(l)),
                            np.random.default_rng(1).standard_normal(len(g)))}[kind]
        return Solution(x=np.full(len(g), np.nan), status=Status.INFEASIBLE,
                        raw_status="planted infeasible", y_rows=y, y_box=yb)


def test_a_feasible_suboptimal_answer_fails_is_optimal(qp_backend_name: str) -> None:
    for duals in (True, False):
        qp = random_qp(3)
        ref = reference_qp(qp.H, qp.g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
        backend = Suboptimal(inner=qp_backend_name, duals=duals)
        backend.setup(qp)
        sol = backend.solve(qp.g)
        assert sol.residuals.primal == 0.0  # feasible ...
        assert qp.objective(sol.x, qp.g) > qp.objective(ref, qp.g) + 1e-3  # ... not optimal
        assert not sol.is_optimal(), sol.residuals
        assert not sol.is_optimal(1e-3)
        assert sol.residuals.duals == ("solver" if duals else "estimated")


@pytest.mark.parametrize("certificate", ["none", "duals", "random"])
def test_a_false_infeasibility_flag_becomes_inaccurate(qp_backend_name: str,
                                                       certificate: str) -> None:
    qp = random_qp(4)
    backend = FalselyInfeasible(inner=qp_backend_name, certificate=certificate)
    backend.setup(qp)
    sol = backend.solve(qp.g)
    assert sol.status is Status.INACCURATE, sol.raw_status
    assert "unverified" in sol.raw_status and "planted infeasible" in sol.raw_status
    assert np.isnan(sol.x).all()


def test_infeasible_only_with_a_certificate_that_holds(qp_backend_name: str) -> None:
    qp = infeasible_qp()
    sol = set_up(qp_backend_name, qp).solve(qp.g)
    assert sol.status is not Status.OPTIMAL
    if sol.status is not Status.INFEASIBLE:
        return  # DAQP, ProxSuite, qpsolvers: documented in test_backends.py
    y, yb = sol.y_rows, sol.y_box
    y = np.where((y > 0) & np.isinf(qp.u) | (y < 0) & np.isinf(qp.l), 0.0, y)
    yb = np.where((yb > 0) & np.isinf(qp.ub) | (yb < 0) & np.isinf(qp.lb), 0.0, yb)
    size = np.abs(y).max() + np.abs(yb).max()
    assert np.abs(qp.C.T @ y + yb).max() <= 1e-6 * size
    on, onb = y != 0, yb != 0
    support = (np.where(y > 0, qp.u, qp.l)[on] * y[on]).sum() + (
        np.where(yb > 0, qp.ub, qp.lb)[onb] * yb[onb]).sum()
    assert support < -1e-6 * size
    assert "certificate checked" in sol.raw_status


# -- semidefinite, equality rows, sparse --------------------------------------------------
def test_semidefinite_hessian_is_solved(qp_backend_name: str) -> None:
    for seed in range(3):
        qp = semidefinite_qp(seed)
        assert np.linalg.eigvalsh(qp.H)[:3].max() < 1e-12  # three zero eigenvalues
        best = set_up("clarabel", qp).solve(qp.g)
        sol = set_up(qp_backend_name, qp).solve(qp.g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        assert sol.is_optimal(), sol.residuals
        assert sol.objective == pytest.approx(best.objective, abs=10 * TOL[qp_backend_name])


def test_qr_refuses_a_semidefinite_hessian_clearly() -> None:
    qp = semidefinite_qp(0)
    with pytest.raises(IllPosedProblemError, match="not positive definite"):
        get_backend("qr").setup(qp)


def test_indefinite_hessian_still_refused_with_its_eigenvalue() -> None:
    qp = random_qp(0)
    H = qp.H - (np.linalg.eigvalsh(qp.H)[0] + 1e-3) * np.eye(qp.n)
    with pytest.raises(IllPosedProblemError, match=r"smallest eigenvalue -0.001"):
        get_backend("daqp").setup(dataclasses.replace(qp, H=H))


def test_equality_rows_are_met_and_optimal(qp_backend_name: str) -> None:
    tol = TOL[qp_backend_name]
    for seed in range(3):
        qp = with_equality(random_qp(seed))
        ref = reference_qp(qp.H, qp.g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
        sol = set_up(qp_backend_name, qp).solve(qp.g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        assert abs(qp.C[1] @ sol.x - qp.u[1]) <= tol
        np.testing.assert_allclose(sol.x, ref, atol=tol, rtol=0)
        assert sol.is_optimal(), sol.residuals


def test_clarabel_refuses_an_equality_row_that_opens() -> None:
    qp = with_equality(random_qp(0))
    backend = set_up("clarabel", qp)
    u = qp.u.copy()
    u[1] += 0.1
    sol = backend.solve(qp.g, qp.l, u)
    assert sol.status is Status.ERROR and "set up again" in sol.raw_status


def test_sparse_input_equals_dense(qp_backend_name: str) -> None:
    tol = TOL[qp_backend_name]
    for qp in (random_qp(5), with_equality(random_qp(6)), semidefinite_qp(1)):
        sparse = dataclasses.replace(qp, H=sp.csc_matrix(qp.H), C=sp.csr_matrix(qp.C))
        dense = set_up(qp_backend_name, qp).solve(qp.g)
        sol = set_up(qp_backend_name, sparse).solve(qp.g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        assert sol.objective == pytest.approx(dense.objective, abs=10 * tol)
        assert sol.is_optimal(), sol.residuals
        if np.linalg.eigvalsh(qp.H)[0] > 1e-6:  # unique optimum
            np.testing.assert_allclose(sol.x, dense.x, atol=tol, rtol=0)


# -- random well-posed QPs ----------------------------------------------------------------
@st.composite
def well_posed_qps(draw) -> QPData:
    n = draw(st.integers(1, 6))
    m = draw(st.integers(0, 5))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    rank = draw(st.integers(1, n))
    M = rng.standard_normal((n, rank)) * 10.0 ** rng.uniform(-1, 1)
    H = M @ M.T + draw(st.sampled_from([0.0, 1e-3, 1.0])) * np.eye(n)
    C = rng.standard_normal((m, n))
    x0 = rng.uniform(-1, 1, n)  # a feasible point
    Cx0 = C @ x0
    l = Cx0 - rng.uniform(0, 1, m) * draw(st.sampled_from([1.0, 1e-3]))
    u = Cx0 + rng.uniform(0, 1, m)
    if m:
        l[rng.random(m) < 0.2] = -np.inf
        eq = rng.random(m) < 0.2
        l[eq] = u[eq] = Cx0[eq]
    lb, ub = x0 - rng.uniform(0.1, 2, n), x0 + rng.uniform(0.1, 2, n)  # bounded: well posed
    g = rng.standard_normal(n) * 10.0 ** rng.uniform(-1, 2)
    return QPData(H=H, g=g, C=C, l=l, u=u, lb=lb, ub=ub)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(qp=well_posed_qps())
def test_no_optimal_answer_fails_is_optimal(qp: QPData) -> None:
    from .test_backends import _installed

    for name in TOL:
        if not _installed(name):
            continue
        sol = set_up(name, qp).solve(qp.g)
        if sol.status is Status.OPTIMAL:
            assert sol.is_optimal(ACCURACY), (name, sol.residuals)


def test_fixed_variables_are_met_and_optimal(qp_backend_name: str) -> None:
    """``lb_j = ub_j``: a zero-cone row for Clarabel, equal bounds elsewhere."""
    qp = random_qp(7)
    lb, ub = qp.lb.copy(), qp.ub.copy()
    lb[0] = ub[0] = 0.1
    fixed = dataclasses.replace(qp, lb=lb, ub=ub)
    ref = reference_qp(qp.H, qp.g, qp.C, qp.l, qp.u, lb, ub)
    sol = set_up(qp_backend_name, fixed).solve(qp.g)
    assert sol.status is Status.OPTIMAL, sol.raw_status
    np.testing.assert_allclose(sol.x, ref, atol=TOL[qp_backend_name], rtol=0)
    assert sol.is_optimal(), sol.residuals


def test_estimated_duals_equal_the_solvers_on_a_nondegenerate_optimum() -> None:
    from ofmpc.solvers.kkt import estimate_duals

    for seed in range(4):
        qp = random_qp(seed)
        sol = set_up("daqp", qp).solve(qp.g)
        y, yb = estimate_duals(sol.data, sol.x)
        np.testing.assert_allclose(y, sol.y_rows, atol=1e-8)
        np.testing.assert_allclose(yb, sol.y_box, atol=1e-8)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(qp=well_posed_qps())
def test_estimated_duals_accept_an_exact_optimum(qp: QPData) -> None:
    """Without the solver's duals (as for a solver that gives none) the layer's estimate
    still accepts DAQP's exact optimum."""
    sol = set_up("daqp", qp).solve(qp.g)
    if sol.status is Status.OPTIMAL:
        bare = dataclasses.replace(sol, y_rows=None, y_box=None)
        assert bare.residuals.duals in ("estimated", "none")
        assert bare.is_optimal(ACCURACY), bare.residuals
