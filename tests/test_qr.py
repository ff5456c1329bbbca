"""The paper's QR backend (eq. (30)-(31)) against another least-squares route."""

import numpy as np
import pytest

from ofmpc import MPC
from ofmpc.exceptions import BackendNotSetUp, IllPosedProblemError, InvalidOptionError
from ofmpc.solvers import QPData, Status, get_backend, unconstrained_qp

from .conftest import random_stable_arx


@pytest.mark.parametrize("seed", range(5))
def test_qr_plan_equals_lstsq_and_cost_equals_recomputed(seed):
    rng = np.random.default_rng(seed)
    model = random_stable_arx(rng, 2, 2, 3)
    mpc = MPC(model, N=12, Nu=6, No=2, Qy=[1.0, 3.0], Qu=0.2)
    for _ in range(20):
        mpc.step(rng.normal(size=2), rng.normal(size=2))
        info = mpc.last
        b = mpc.problem.rhs(mpc.predictor.M @ mpc.last.history, mpc.last.reference).copy()
        ref = np.linalg.lstsq(mpc.problem.A_v, b, rcond=None)[0]
        np.testing.assert_allclose(info.plan.ravel(), ref, rtol=1e-9, atol=1e-12)
        r = mpc.problem.A_v @ info.plan.ravel() - b
        assert info.cost == pytest.approx(float(r @ r), rel=1e-8, abs=1e-12 * float(b @ b))
        assert info.status is Status.OPTIMAL and info.path == "unconstrained"


def test_qr_backend_from_hessian_only_matches():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(9, 4))
    b = rng.normal(size=9)
    H, g = A.T @ A, -A.T @ b
    be = get_backend("qr")
    be.setup(unconstrained_qp(H, g))
    np.testing.assert_allclose(be.solve(g).x, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-10)


def test_qr_backend_with_factor_solves_from_g_as_the_paper_route():
    # set up with A: solve(g) from g = -A^T b alone, coefficients + back substitution
    # (eq. (31)) the paper's route; both equal a plain lstsq
    rng = np.random.default_rng(5)
    A = rng.normal(size=(11, 5))
    b = rng.normal(size=11)
    be = get_backend("qr")
    be.setup(unconstrained_qp(A.T @ A, -A.T @ b, A=A))
    ref = np.linalg.lstsq(A, b, rcond=None)[0]
    sol = be.solve(-A.T @ b)
    np.testing.assert_allclose(sol.x, ref, rtol=1e-10, atol=1e-12)
    r = A @ ref - b
    assert sol.objective == pytest.approx(0.5 * float(r @ r)
                                          - 0.5 * float(b @ b), rel=1e-10)
    z, info = be.back_substitute(be.coefficients(b))
    assert info == 0
    np.testing.assert_allclose(z, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(be.R.T @ be.R, A.T @ A, rtol=1e-12, atol=1e-12)
    with pytest.raises(TypeError):
        be.solve(-A.T @ b, b=b)  # the QR-only right-hand side left the QP interface


def test_qr_rank_deficient_is_rejected():
    A = np.zeros((4, 2))
    A[:, 0] = 1.0
    be = get_backend("qr")
    with pytest.raises(IllPosedProblemError, match="rank deficient"):
        be.setup(
            QPData(
                H=A.T @ A,
                g=np.zeros(2),
                C=np.zeros((0, 2)),
                l=np.zeros(0),
                u=np.zeros(0),
                lb=-np.ones(2) * np.inf,
                ub=np.ones(2) * np.inf,
                A=A,
            )
        )


def test_zero_input_weight_with_gain_deficient_horizon_is_ill_posed(paper_model):
    # Qu = 0 and No = N - 1 leave one weighted output for ten moves: singular Hessian.
    with pytest.raises(IllPosedProblemError):
        MPC(paper_model, N=10, Nu=10, No=9, Qu=0.0)


def test_backend_lifecycle_errors():
    be = get_backend("qr")
    with pytest.raises(BackendNotSetUp):
        be.solve(np.zeros(2))
    with pytest.raises(InvalidOptionError, match="unknown option"):
        get_backend("qr", tolerance=1.0)


def test_folded_step_vectors_equal_the_formed_ones():
    """StepWorkspace.fill (g through maps folded at set-up) equals the oracle (f, b formed)."""
    from ofmpc import Limits
    from ofmpc.predictor import Predictor
    from ofmpc.problem import ProblemData
    from ofmpc.testing import oracle

    rng = np.random.default_rng(4)
    model = random_stable_arx(rng, 2, 2, 3)
    lim = Limits(du_min=-0.3, du_max=0.3, u_min=-1.0, u_max=1.0, y_min=-2.0, y_max=2.0)
    P = ProblemData(Predictor(model, 9, 3), 1, [1.0, 2.0], 0.3, lim)
    ws = P.workspace()
    for preview in (False, True):
        h = rng.normal(size=P.predictor.history_size)
        w = rng.normal(size=(8 * 2,)) if preview else rng.normal(size=2)
        d = np.concatenate([w if not preview else np.zeros(2), h])
        u_prev = h[P.predictor.input_slice]  # fill reads u_{k-1} from the history
        g, lo, hi = oracle.qp_vectors(P, h, w, u_prev)
        ws.fill(d, h, w)
        np.testing.assert_allclose(ws.g, g, atol=1e-12)
        np.testing.assert_allclose(ws.l, lo, atol=1e-12)
        np.testing.assert_allclose(ws.u, hi, atol=1e-12)


def test_the_fast_plan_equals_a_plain_least_squares():
    """FastPath.plan (QR folded into the maps, back substitution; or the explicit gain)
    equals numpy's lstsq of the formed problem, with and without a preview."""
    from ofmpc.fastpath import FastPath
    from ofmpc.predictor import Predictor
    from ofmpc.problem import ProblemData
    from ofmpc.testing import oracle

    rng = np.random.default_rng(9)
    model = random_stable_arx(rng, 2, 2, 3)
    P = ProblemData(Predictor(model, 9, 4), 2, [1.0, 2.0], 0.3)
    for explicit in (False, True):
        fp = FastPath(P, explicit_gain=explicit)
        for preview in (False, True):
            h = rng.normal(size=P.predictor.history_size)
            w = rng.normal(size=(7 * 2,)) if preview else rng.normal(size=2)
            d = np.concatenate([w if not preview else np.zeros(2), h])
            v, c1, ok = fp.plan(d, h, w)
            assert ok and (c1 is None) == explicit
            np.testing.assert_allclose(v, oracle.lstsq_plan(P, h, w), atol=1e-11)
            if not preview:  # the lean routes' plan_of: the same plan
                np.testing.assert_array_equal(fp.plan_of(d)[0], v)


def test_fast_path_test_agrees_with_the_verification():
    """meets_limits (stacked rows, slacks zero) == (violation of [v; 0] is zero)."""
    from ofmpc import Limits
    from ofmpc.fastpath import FastPath
    from ofmpc.predictor import Predictor
    from ofmpc.problem import ProblemData

    rng = np.random.default_rng(8)
    model = random_stable_arx(rng, 2, 2, 2)
    lim = Limits(du_min=[-0.3, -np.inf], du_max=[0.3, 0.5], u_min=-1.0, u_max=[1.0, np.inf],
                 y_min=[-2.0, -np.inf], y_max=2.0)
    P = ProblemData(Predictor(model, 8, 3), 0, 1.0, 0.3, lim)
    fp, ws = FastPath(P), P.workspace()
    agree = {True: 0, False: 0}
    for _ in range(400):
        h = rng.normal(size=P.predictor.history_size) * 0.5
        w = rng.normal(size=2)
        v = rng.normal(size=P.nv) * 0.1
        ws.fill(np.concatenate([w, h]), h, w)
        z = np.concatenate([v, np.zeros(P.ns)])
        expected = ws.violation(z, 0.0) == 0.0
        assert fp.meets_limits(v, h) == expected
        agree[expected] += 1
    assert agree[True] > 20 and agree[False] > 20  # both outcomes were exercised
