"""Move blocking (issue 12, item 4): ``Nu`` as block lengths, against independent computations.

The reference problem is built here from a forward simulation of the ARX model
(``ARXModel.simulate``), not from the predictor: the outputs over the horizon as an affine
function of the block values, with the block-constant per-sample inputs written out
sample by sample.  Its plain least-squares solution (unconstrained) and a QP with the
``du``/``u`` limits on *every sample* of the horizon (solved by Clarabel through qpsolvers
on these matrices) are what the blocked controller must reproduce.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import scipy.sparse

import ofmpc
from ofmpc import MPC, Limits, Predictor, blocking
from ofmpc.exceptions import ConfigurationError, DimensionError
from ofmpc.testing import invariants as inv

from .conftest import random_stable_arx
from .test_backends import TOL, qp_backend_name  # noqa: F401  (the backend fixture)

CASES = [  # (ny, nu, N, blocks as given): sums below N extend the last block
    (1, 1, 12, [1, 2, 4, 5]),
    (1, 1, 12, [2, 3]),
    (2, 2, 10, [1, 1, 3]),
    (2, 3, 9, [3, 1, 2, 3]),
]
FORMS = ["incremental", "positional"]
needs_clarabel = pytest.mark.skipif(
    importlib.util.find_spec("qpsolvers") is None or importlib.util.find_spec("clarabel") is None,
    reason="the reference QP needs qpsolvers and clarabel",
)


def _block_of(blocks, N):
    """Block index of each sample, from the lengths as given (the last extends to N)."""
    idx, b, left = [], 0, blocks[0]
    for _ in range(N):
        if left == 0 and b + 1 < len(blocks):
            b, left = b + 1, blocks[b + 1]
        idx.append(b)
        left -= 1
    return np.array(idx)


def _inputs(x, blocks, N, nu, form, u_prev):
    """Per-sample inputs u_k .. u_{k+N-1} of block values ``x``, written out sample by sample."""
    x = x.reshape(len(blocks), nu)
    owner = _block_of(blocks, N)
    u = np.empty((N, nu))
    for j in range(N):
        b = owner[j]
        if form == "positional":
            u[j] = x[b]
        else:  # a move at the first sample of each block, nothing within it
            u[j] = u_prev + x[: b + 1].sum(axis=0)
    return u


class Reference:
    """The stacked problem from a forward simulation: y = y0 + S x, u = u0 + T x."""

    def __init__(self, model, U_past, blocks, N, form, Qy, Qu, w):
        nu = model.nu
        self.K = U_past.shape[0]
        nv = len(blocks) * nu
        self.u_prev = U_past[-1]

        def run(x):
            u = _inputs(x, blocks, N, nu, form, self.u_prev)
            y = model.simulate(np.vstack([U_past, u, u[-1:]]))
            return y[self.K + 1 : self.K + N + 1].ravel(), u.ravel()

        self.y0, self.u0 = run(np.zeros(nv))
        cols = [run(e) for e in np.eye(nv)]
        self.S = np.column_stack([c[0] - self.y0 for c in cols])
        self.T = np.column_stack([c[1] - self.u0 for c in cols])
        W = np.tile(np.asarray(w, float), N)
        self.A = np.vstack([Qy * self.S, Qu * np.eye(nv)])
        self.b = np.concatenate([Qy * (W - self.y0), np.zeros(nv)])
        self.N, self.nu = N, nu

    def lstsq(self):
        return np.linalg.lstsq(self.A, self.b, rcond=None)[0]

    def qp(self, lim):
        """The QP with the limits on every sample: u_j and u_j - u_{j-1}, j = 0 .. N-1."""
        import qpsolvers

        N, nu = self.N, self.nu
        D = np.eye(N * nu) - np.eye(N * nu, k=-nu)  # per-sample increments of u
        du0 = D @ self.u0 - np.concatenate([self.u_prev, np.zeros((N - 1) * nu)])
        G = np.vstack([self.T, -self.T, D @ self.T, -D @ self.T])
        m = N * nu
        h = np.concatenate([lim["u_max"] - self.u0, self.u0 - lim["u_min"],
                            lim["du_max"] - du0, du0 - lim["du_min"]]) + np.zeros(4 * m)
        H, g = self.A.T @ self.A, -self.A.T @ self.b
        x = qpsolvers.solve_qp(scipy.sparse.csc_matrix(H), g, scipy.sparse.csc_matrix(G), h,
                               solver="clarabel", tol_gap_abs=1e-11, tol_gap_rel=1e-11,
                               tol_feas=1e-11)
        assert x is not None, "the reference QP failed"
        self.active = bool(np.any(G @ x >= h - 1e-7))  # some limit binds the optimum
        return x


def _driven(mpc, model, rng, w, K=8, scale=0.3):
    """Run ``mpc`` on the model's own outputs for known applied inputs; return them."""
    U = np.vstack([scale * rng.uniform(-1, 1, size=(K, model.nu))])
    Y = model.simulate(np.vstack([U, np.zeros((1, model.nu))]))
    for k in range(K + 1):
        mpc.step(Y[k], w, u_applied=U[k - 1] if k else None)
    return U


# -- configuration ------------------------------------------------------------------------
@pytest.mark.parametrize("bad, match", [
    ([5, 5, 3], "sum to 13; expected at most N = 12"),
    ([2, 0, 3], "positive integers, found 0"),
    ([2, -1], "positive integers, found -1"),
    ([2, 1.5], "positive integers, found 1.5"),
    ([2.0, 3.0], "positive integers, found 2.0"),
    ([True, 2], "positive integers, found True"),
    ([], "at least one block"),
    (np.ones((2, 2), dtype=int), "1-D sequence"),
    ("123", "an integer or a sequence"),
    (13, "1 <= Nu <= N = 12"),
    (0, "expected an integer >= 1, found 0"),
])
def test_bad_blocks_are_rejected_naming_nu(paper_model, bad, match):
    with pytest.raises(ConfigurationError, match=r"^Nu: .*" + match.replace("(", r"\(")):
        Predictor(paper_model, 12, bad)
    with pytest.raises(ConfigurationError, match="^Nu: "):
        MPC(paper_model, N=12, Nu=bad)


def test_blocks_are_normalised_and_an_integer_nu_is_unchanged(paper_model):
    assert Predictor(paper_model, 12, [1, 2, 4]).blocks == (1, 2, 9)  # MATLAB: last extends
    assert Predictor(paper_model, 12, np.array([3, 4, 5])).blocks == (3, 4, 5)
    assert Predictor(paper_model, 12, 4).blocks == (1, 1, 1, 9)
    assert Predictor(paper_model, 12).blocks == (1,) * 12
    for form in FORMS:
        p = Predictor(paper_model, 12, [1, 2, 4], form)
        assert (p.Nu, p.nv, p.G.shape) == (3, 3, (12, 3))
        # an integer Nu is the blocks [1] * Nu: the same G, bit for bit
        a, b = Predictor(paper_model, 12, 4, form), Predictor(paper_model, 12, [1, 1, 1, 1], form)
        assert np.array_equal(a.G, b.G) and np.array_equal(a.M, b.M)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("ny, nu, N, blocks", CASES)
def test_predictor_matches_forward_simulation(rng, form, ny, nu, N, blocks):
    model = random_stable_arx(rng, 2, ny, nu)
    pred = Predictor(model, N, blocks, form)
    for _ in range(3):
        plan, past = rng.normal(size=(pred.Nu, nu)), rng.normal(size=(4, nu))
        inv.assert_predictor_consistent(pred, plan, past, initial_y=rng.normal(size=(2, ny)))


# -- expand and shift ---------------------------------------------------------------------
@pytest.mark.parametrize("blocks", [(1, 1, 2, 4, 8), (3, 1, 1, 2), (2, 1), (5,), (1, 1, 1)])
@pytest.mark.parametrize("form", FORMS)
def test_shift_is_the_per_sample_shift_reaggregated(rng, blocks, form):
    nu, N = 2, sum(blocks)
    v = rng.normal(size=(len(blocks), nu))
    per = blocking.expand(v, blocks, nu, form)
    np.testing.assert_array_equal(per, (blocking.expansion(blocks, nu, form) @ v.ravel())
                                  .reshape(N, nu))
    # the definition: the per-sample input trajectory shifted by one sample (last held),
    # each block taking its value at the block's last sample
    u = np.cumsum(per, axis=0) if form == "incremental" else per
    shifted = np.vstack([u[1:], u[-1:]])
    ends = np.cumsum(blocks) - 1
    at_ends = shifted[ends]
    expected = np.diff(np.vstack([u[:1], at_ends]), axis=0) if form == "incremental" else at_ends
    out = blocking.shift(v, blocks, nu, form)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-14)
    assert blocking.shift(v.ravel(), blocks, nu, form).shape == (len(blocks) * nu,)
    # so its moves and amplitudes are among the old plan's (limits carry over)
    np.testing.assert_array_equal(out[:-1], v[1:])


def test_expand_and_shift_reject_a_plan_of_the_wrong_shape():
    with pytest.raises(DimensionError, match=r"v: expected a plan of shape \(6,\) or \(3, 2\)"):
        blocking.shift(np.zeros(5), (1, 2, 3), 2)
    with pytest.raises(DimensionError, match="v: expected"):
        blocking.expand(np.zeros((2, 3)), (1, 2, 3), 2)


# -- the controller against the independent problem -------------------------------------
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("ny, nu, N, blocks", CASES)
def test_unconstrained_plan_equals_lstsq_of_block_constant_inputs(rng, form, ny, nu, N, blocks):
    model = random_stable_arx(rng, 2, ny, nu)
    Qy, Qu, w = 1.3, 0.4, rng.normal(size=ny)
    mpc = MPC(model, N=N, Nu=blocks, Qy=Qy, Qu=Qu, form=form)
    U = _driven(mpc, model, rng, w)
    ref = Reference(model, U, blocks, N, form, Qy, Qu, w).lstsq()
    plan = mpc.last.plan
    assert plan.shape == (len(blocks), nu)
    np.testing.assert_allclose(plan.ravel(), ref, rtol=1e-9, atol=1e-10)
    first = ref[:nu] if form == "positional" else U[-1] + ref[:nu]
    np.testing.assert_allclose(mpc.last.u, first, rtol=1e-9, atol=1e-10)
    # the explicit law v = K [w; h_k] agrees too
    d = np.concatenate([w, mpc.last.history])
    np.testing.assert_allclose(mpc.unconstrained_gain() @ d, ref, rtol=1e-8, atol=1e-9)


LIMITS = {"du_min": -0.15, "du_max": 0.12, "u_min": -0.4, "u_max": 0.35}


@needs_clarabel
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("ny, nu, N, blocks", CASES)
def test_qp_plan_equals_reference_qp_with_limits_on_every_sample(rng, form, ny, nu, N, blocks):
    model = random_stable_arx(rng, 2, ny, nu)
    Qy, Qu, w = 1.0, 0.05, 3.0 * rng.normal(size=ny)
    mpc = MPC(model, N=N, Nu=blocks, Qy=Qy, Qu=Qu, form=form, limits=Limits(**LIMITS),
              solver="daqp", fast_path=False)
    U = _driven(mpc, model, rng, w, scale=0.1)
    ref = Reference(model, U, blocks, N, form, Qy, Qu, w)
    x = ref.qp(LIMITS)
    assert mpc.last.status.name == "OPTIMAL"
    np.testing.assert_allclose(mpc.last.plan.ravel(), x, rtol=0, atol=1e-6)
    assert ref.active, "no limit binds the optimum: the test would prove nothing"


@needs_clarabel
@pytest.mark.parametrize("form", FORMS)
def test_every_backend_blocked_closed_loop(qp_backend_name, rng, form):  # noqa: F811
    model = random_stable_arx(rng, 2, 2, 2)
    blocks, N, w = [1, 1, 2, 4], 10, np.array([2.0, -1.5])
    lim = Limits(**LIMITS)
    mpc = MPC(model, N=N, Nu=blocks, Qu=0.05, form=form, limits=lim, solver=qp_backend_name)
    plant = random_stable_arx(np.random.default_rng(7), 2, 2, 2)  # a different plant
    traj = ofmpc.simulate(mpc, plant, 40, reference=w, input_disturbance=[0.02, -0.01])
    du = np.diff(np.vstack([np.zeros(2), traj.u]), axis=0)
    tol = 1e-12
    assert np.all(traj.u <= 0.35 + tol) and np.all(traj.u >= -0.4 - tol)
    assert np.all(du <= 0.12 + tol) and np.all(du >= -0.15 - tol)
    assert np.any(np.isclose(traj.u, 0.35)) or np.any(np.isclose(du, 0.12))  # limits were hit
    # the last plan against the reference QP built from the same history
    fresh = MPC(model, N=N, Nu=blocks, Qu=0.05, form=form, limits=lim, solver=qp_backend_name,
                fast_path=False)
    U = _driven(fresh, model, rng, w, scale=0.1)
    x = Reference(model, U, blocks, N, form, 1.0, 0.05, w).qp(LIMITS)
    np.testing.assert_allclose(fresh.last.plan.ravel(), x, rtol=0,
                               atol=10 * TOL[qp_backend_name] + 1e-6)


@pytest.mark.parametrize("form, blocks", [("incremental", [1, 1, 2, 4, 8]),
                                          ("incremental", [3, 5, 7]),
                                          ("incremental", [2, 4])])
def test_offset_free_under_mismatch_with_blocking(paper_model, form, blocks):
    plant = ofmpc.ARXModel(a=[-1.79, 0.805], b=[0.0056, 0.005], dt=0.1)
    mpc = MPC(paper_model, N=sum(blocks) + 2, Nu=blocks, Qu=0.1)
    inv.assert_offset_free(mpc, plant, reference=1.0, input_disturbance=0.2,
                           output_disturbance=-0.1)
    lim = MPC(paper_model, N=sum(blocks) + 2, Nu=blocks, Qu=0.1, solver="daqp",
              limits=Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6))
    inv.assert_offset_free(lim, plant, reference=1.0, input_disturbance=0.2)
    inv.assert_limits_respected(lim, plant, 200, reference=1.0, input_disturbance=0.2)


def test_state_space_predictor_blocks(rng):
    control = pytest.importorskip("control")
    sys = control.c2d(control.tf([1.0], [1.0, 1.2, 1.0]), 0.2)
    ss_model = ofmpc.StateSpaceModel.from_control(sys)
    arx = ofmpc.ARXModel.from_control(sys)
    blocks = [1, 2, 3]
    a = ss_model.predictor(10, blocks)
    b = Predictor(arx, 10, blocks)
    assert a.blocks == b.blocks == (1, 2, 7)
    np.testing.assert_allclose(a.G, b.G, rtol=1e-9, atol=1e-12)
    # a state-space controller with blocks and a rate limit, offset-free under mismatch
    mpc = MPC(ss_model, N=20, Nu=[1, 2, 4, 8], Qu=0.1, limits=Limits(du_min=-0.3, du_max=0.3),
              solver="daqp" if importlib.util.find_spec("daqp") else "qr")
    plant = control.c2d(control.tf([1.2], [1.0, 1.3, 1.0]), 0.2)
    traj = ofmpc.simulate(mpc, plant, 300, reference=1.0, input_disturbance=0.2)
    assert mpc.last.plan.shape == (4, 1) and abs(traj.e[-1, 0]) < 1e-9
    assert np.abs(np.diff(traj.u[:, 0], prepend=0.0)).max() <= 0.3 + 1e-12


@pytest.mark.skipif(importlib.util.find_spec("daqp") is None, reason="daqp not installed")
@pytest.mark.parametrize("form", FORMS)
def test_fallback_applies_the_plan_shifted_by_one_sample(paper_model, form):
    from .test_limits import Failing  # DAQP whose every 2nd solve reports an iteration limit

    lim = Limits(du_min=-0.5, du_max=0.5, u_min=-5.0, u_max=5.0)
    mpc = MPC(paper_model, N=12, Nu=[2, 1, 3, 4], limits=lim, solver=Failing(period=2),
              fast_path=False, form=form)
    mpc.step(0.0, 1.0)
    assert mpc.last.path == "qp"
    previous = mpc.last.plan.copy()
    mpc.step(0.001, 1.0)
    assert mpc.last.path == "fallback"
    expected = blocking.shift(previous, mpc.predictor.blocks, 1, form)
    np.testing.assert_allclose(mpc.last.plan, expected, rtol=0, atol=1e-12)  # clip: rounding
    np.testing.assert_array_equal(expected[:-1], previous[1:])  # within the limits: no clip


# -- the controller's face: Nu, blocks, state, hold, copies ---------------------------------
def test_controller_reports_its_blocks_and_checks_restored_states(paper_model):
    import copy
    import pickle

    mpc = MPC(paper_model, N=12, Nu=[1, 2, 3])
    assert (mpc.Nu, mpc.blocks) == (3, (1, 2, 9))
    assert "Nu=[1, 2, 9]" in repr(mpc)
    assert MPC(paper_model, N=12, Nu=4).blocks == (1, 1, 1, 9)
    assert "Nu=4," in repr(MPC(paper_model, N=12, Nu=4))
    for k in range(5):
        mpc.step(0.1 * k, 1.0)
    state = mpc.state()
    assert state["blocks"] == (1, 2, 9) and state["plan"].shape == (3,)
    other = MPC(paper_model, N=12, Nu=[3, 2, 1])  # the same sizes, other blocks
    before = other.state()
    with pytest.raises(ConfigurationError, match=r"move blocks \[1, 2, 9\]; this one has "
                                                 r"\[3, 2, 7\]"):
        other.restore(state, same_model=False)
    assert _same_state(other.state(), before)  # a rejected state changes nothing
    older = {key: value for key, value in state.items() if key != "blocks"}  # saved before
    twin = MPC(paper_model, N=12, Nu=[1, 2, 3])
    twin.restore(older)
    for made in (twin, copy.deepcopy(mpc), pickle.loads(pickle.dumps(mpc)), mpc.clone()):
        assert made.blocks == (1, 2, 9)
    u_twin, u_orig = twin.step(0.6, 1.0), copy.deepcopy(mpc).step(0.6, 1.0)
    np.testing.assert_array_equal(u_twin, u_orig)


def _same_state(a, b):
    return all(np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k]
               for k in a)


@pytest.mark.parametrize("form", FORMS)
def test_hold_shifts_the_plan_by_one_sample(paper_model, form):
    mpc = MPC(paper_model, N=12, Nu=[1, 2, 3], form=form)
    mpc.step(0.0, 1.0)
    plan = mpc.last.plan.copy()
    mpc.hold(0.0)
    np.testing.assert_array_equal(mpc.state()["plan"].reshape(3, 1),
                                  blocking.shift(plan, mpc.blocks, 1, form))


def test_adaptive_controller_takes_blocks(paper_model):
    amc = ofmpc.AdaptiveMPC(paper_model, N=12, Nu=[1, 2, 3], Qu=0.1)
    assert amc.Nu == 3
    traj = ofmpc.simulate(amc, paper_model, 150, reference=1.0)
    assert amc.mpc.blocks == (1, 2, 9) and abs(traj.e[-1, 0]) < 1e-6


def test_review_counts_block_moves_past_the_dead_time():
    model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0, 0, 0, 0, 0, 0, 0.0047, 0.0044], dt=0.1)

    def finding(Nu):
        review = MPC(model, N=10, Nu=Nu).review()
        return next(f for f in review.findings if f.name == "control_horizon_vs_dead_time")

    late = finding([2, 3, 4])  # blocks start at 0, 2, 5; moves from 4 on act after y_(k+10)
    assert late.severity == "warning" and "the last 1 block move(s)" in late.message
    assert finding([2, 2]).severity == "info"
    assert finding(3).message == "Nu = 3 <= N - dead time = 4"  # an integer Nu as before


def test_linear_law_of_a_blocked_controller_reproduces_its_moves(paper_model):
    control = pytest.importorskip("control")
    from ofmpc.lti import linear_law, model_system

    mpc = MPC(paper_model, N=30, Nu=[1, 1, 2, 4, 8], Qu=0.1)
    loop = control.feedback(model_system(mpc) * linear_law(mpc), np.vstack([0.0, 1.0]),
                            sign=+1)[:, 0]
    traj = ofmpc.simulate(mpc, paper_model, 100, reference=1.0)
    step = control.step_response(loop, np.arange(100) * 0.1).outputs
    np.testing.assert_allclose(traj.y_true[:, 0], step, atol=1e-9)


def test_step_figure_holds_the_plan_within_blocks(paper_model):
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    from ofmpc.plotting import plot_step

    mpc = MPC(paper_model, N=12, Nu=[1, 2, 3], Qu=0.1)
    mpc.step(0.0, 1.0)
    fig = plot_step(mpc)
    line = next(ln for ln in fig.axes[1].get_lines() if ln.get_label() == "u(t) plan")
    u = np.cumsum(mpc.last.plan[:, 0])  # the block amplitudes (u_prev = 0)
    np.testing.assert_allclose(line.get_ydata()[:13], np.repeat(u, [1, 2, 10]), rtol=1e-12)
    matplotlib.pyplot.close(fig)
