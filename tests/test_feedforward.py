"""Feedforward of measured disturbances through ``MPC.step(y, w, v=..., v_preview=...)``.

Every plan is compared with an independent computation: the free response and the
forced response are obtained by forward simulation of the model (``ARXModel.simulate``
with ``v``), the unconstrained plan by a plain lstsq of the stacked problem, the plan with
limits by an independent QP (qpsolvers' Clarabel on the same stacked problem).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ofmpc
from ofmpc.exceptions import MeasurementError

TOL = 1e-8


def _siso() -> ofmpc.ARXModel:
    return ofmpc.ARXModel(a=[-1.5, 0.6], b=[0.1, 0.05], bv=[0.0, 0.2, 0.1], dt=1.0)


def _mimo() -> ofmpc.ARXModel:
    rng = np.random.default_rng(7)
    A = [np.diag([-0.9, -0.6]), np.diag([0.2, 0.05])]
    B = [rng.standard_normal((2, 2)) for _ in range(2)]
    Bv = [np.zeros((2, 2)), rng.standard_normal((2, 2)), rng.standard_normal((2, 2))]
    return ofmpc.ARXModel(A=A, B=B, Bv=Bv, dt=1.0)


def _drive(mpc, model, k, seed=0, scale=1.0):
    """Run ``mpc`` ``k`` steps on ``model`` with random applied inputs and disturbances.

    Returns ``(u, v, y)``: ``u_0 .. u_{k-1}``, ``v_0 .. v_k``, ``y_0 .. y_k``.
    """
    rng = np.random.default_rng(seed)
    nu, nd = model.nu, model.nd
    u = scale * rng.standard_normal((k, nu))
    v = scale * rng.standard_normal((k + 1, nd))
    u[0] = 0.0
    v[0] = 0.0  # the bumpless start: at rest at zero, as the simulation
    y = model.simulate(np.vstack([u, np.zeros((1, nu))]), v=v)
    mpc.reset()
    for j in range(k):
        mpc.step(y[j], np.zeros(model.ny), v=v[j], u_applied=u[j - 1] if j else None)
    return u, v, y


def _independent(model, u, v, future, N, Nu):
    """``(f, G)`` by forward simulation: ``u`` held at ``u_{k-1}``, ``v`` as ``future``."""
    k, nu = u.shape[0], model.nu
    v_all = np.vstack([v, future])  # v_0 .. v_{k+N}

    def sim(extra):
        u_all = np.vstack([u, np.repeat(u[-1:], N + 1, axis=0) + extra])
        return model.simulate(u_all, v=v_all[: u_all.shape[0]])[k + 1 : k + 1 + N].ravel()

    f = sim(np.zeros((N + 1, nu)))
    G = np.zeros((N * model.ny, Nu * nu))
    for i in range(Nu):
        for c in range(nu):
            bump = np.zeros((N + 1, nu))
            bump[i:, c] = 1.0
            G[:, i * nu + c] = sim(bump) - f
    return f, G


def _future(v, K, N, rng):
    """A preview of ``K`` rows and the future it means (held beyond ``K``), ``N`` rows."""
    if K == 0:
        return None, np.repeat(v[-1:], N, axis=0)
    rows = rng.standard_normal((K, v.shape[1]))
    held = np.vstack([rows, np.repeat(rows[-1:], max(N - K, 0), axis=0)])[:N]
    return rows, held


@pytest.mark.parametrize("K", [0, 2, 30])
@pytest.mark.parametrize("mimo", [False, True])
@pytest.mark.parametrize("T", [None, [1.0, -0.7]])
def test_unconstrained_feedforward_is_the_lstsq_plan(K, mimo, T):
    model = _mimo() if mimo else _siso()
    model = model.with_noise_filter(T)
    N, Nu, qu = 12, 4, 0.3
    mpc = ofmpc.MPC(model, N=N, Nu=Nu, Qy=1.0, Qu=qu)
    u, v, y = _drive(mpc, model, 15)
    rng = np.random.default_rng(1)
    preview, future = _future(v, K, N, rng)
    w = np.array([0.5, -0.2])[: model.ny]
    mpc.step(y[-1], w, v=v[-1], v_preview=preview, u_applied=u[-1])
    f, G = _independent(model, u, v, future, N, Nu)
    A = np.vstack([G, qu * np.eye(Nu * model.nu)])
    b = np.concatenate([np.tile(w, N) - f, np.zeros(Nu * model.nu)])
    plan = np.linalg.lstsq(A, b, rcond=None)[0]
    np.testing.assert_allclose(mpc.last.plan.ravel(), plan, atol=TOL, rtol=0)
    np.testing.assert_allclose(mpc.last.y_pred.ravel(), f + G @ plan, atol=TOL, rtol=0)
    # the fast path: limits that the plan meets (the soft output rows' bounds move with
    # f = M h, preview included): the same plan, no QP
    y_pred = (f + G @ plan).reshape(N, model.ny)
    loose = ofmpc.Limits(du_min=-1e3, du_max=1e3, y_min=y_pred.min(axis=0) - 1e-3,
                         y_max=y_pred.max(axis=0) + 1e-3, y_from=1)
    twin = ofmpc.MPC(model, N=N, Nu=Nu, Qy=1.0, Qu=qu, limits=loose)
    _drive(twin, model, 15)
    twin.step(y[-1], w, v=v[-1], v_preview=preview, u_applied=u[-1])
    assert twin.last.path == "fast"
    np.testing.assert_allclose(twin.last.plan.ravel(), plan, atol=TOL, rtol=0)


def test_feedforward_changes_the_plan():
    """Not vacuous: the same step without v (held at its last value) plans otherwise."""
    model = _siso()
    mpc = ofmpc.MPC(model, N=10, Qu=0.3)
    u, v, y = _drive(mpc, model, 12)
    state = mpc.state()
    a = mpc.step(y[-1], 0.0, v=v[-1] + 1.0, u_applied=u[-1])
    mpc.restore(state)
    b = mpc.step(y[-1], 0.0, u_applied=u[-1])
    assert abs(a[0] - b[0]) > 1e-3


@pytest.mark.parametrize("mimo", [False, True])
@pytest.mark.parametrize("K", [0, 30])
@pytest.mark.parametrize("hard", [True, False])
def test_plan_with_limits_is_the_independent_qp(mimo, K, hard):
    """Limits set to bind the unconstrained plan: the QP plan is Clarabel's on the same data.

    Soft output limits with a large exact penalty give the hard plan (module ``limits``).
    """
    qpsolvers = pytest.importorskip("qpsolvers")
    model = _mimo() if mimo else _siso()
    N, Nu, qu = 10, 3, 0.2
    ny, nu = model.ny, model.nu
    free = ofmpc.MPC(model, N=N, Nu=Nu, Qy=1.0, Qu=qu)
    u, v, y = _drive(free, model, 14, seed=3, scale=0.4)
    preview, future = _future(v, K, N, np.random.default_rng(2))
    w = np.full(ny, 0.7)
    f, G = _independent(model, u, v, future, N, Nu)
    plan0 = np.linalg.lstsq(np.vstack([G, qu * np.eye(Nu * nu)]),
                            np.concatenate([np.tile(w, N) - f, np.zeros(Nu * nu)]),
                            rcond=None)[0]
    y0 = (f + G @ plan0).reshape(N, ny)
    reach = np.any(G != 0, axis=1)
    y_max = y0.max(axis=0) - 0.3 * np.ptp(y0, axis=0)  # binds the plan above
    lim = dict(du_min=-0.8 * np.abs(plan0).max(), du_max=0.8 * np.abs(plan0).max(),
               u_min=-3.0, u_max=3.0, y_min=-np.inf, y_max=y_max)
    mpc = ofmpc.MPC(model, N=N, Nu=Nu, Qy=1.0, Qu=qu,
                    limits=ofmpc.Limits(**lim, y_hard=hard, y_from=1, soft_weight=1e4))
    _drive(mpc, model, 14, seed=3, scale=0.4)
    mpc.step(y[-1], w, v=v[-1], v_preview=preview, u_applied=u[-1])
    H = G.T @ G + qu**2 * np.eye(Nu * nu)
    g = -G.T @ (np.tile(w, N) - f)
    S = np.kron(np.tril(np.ones((Nu, Nu))), np.eye(nu))  # u_{k+j} - u_{k-1}
    u0 = np.tile(u[-1], Nu)
    rows = np.vstack([S, -S, G[reach]])
    rhs = np.concatenate([3.0 - u0, u0 + 3.0, np.tile(y_max, N)[reach] - f[reach]])
    box = np.full(Nu * nu, lim["du_max"])
    sparse = pytest.importorskip("scipy.sparse")
    x = qpsolvers.solve_qp(sparse.csc_matrix(H), g, sparse.csc_matrix(rows), rhs, lb=-box,
                           ub=box, solver="clarabel",
                           tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert x is not None, "the independent QP found no solution"
    assert np.min(rhs - rows @ x) < 1e-6  # an output limit binds
    assert mpc.last.path == "qp" and mpc.last.rung == "configured"
    np.testing.assert_allclose(mpc.last.plan.ravel(), x, atol=1e-6, rtol=0)
    if not hard:
        assert float(np.max(mpc.last.slack, initial=0.0)) < 1e-7


# -- bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"v": [1.0, 2.0]}, r"v: expected shape \(1,\)"),
        ({"v": np.nan}, "v: expected finite"),
        ({"v": "x"}, "v"),
        ({"v_preview": np.zeros((3, 2))}, "v_preview: expected a preview"),
        ({"v_preview": [[np.inf]]}, "v_preview: expected finite"),
    ],
)
def test_bad_v_is_rejected_and_state_unchanged(kwargs, match):
    model = _siso()
    mpc = ofmpc.MPC(model, N=8, Qu=0.3)
    _drive(mpc, model, 6)
    before, last = mpc.state(), mpc.last
    with pytest.raises(MeasurementError, match=match):
        mpc.step(0.1, 0.0, **kwargs)
    after = mpc.state()
    assert mpc.last is last and after["k"] == before["k"]
    np.testing.assert_array_equal(after["history"], before["history"])
    if "v" in kwargs:
        with pytest.raises(MeasurementError, match=match):
            mpc.hold(0.1, **kwargs)
        np.testing.assert_array_equal(mpc.state()["history"], before["history"])


def test_v_for_a_model_without_disturbances_is_rejected():
    mpc = ofmpc.MPC(ofmpc.ARXModel(a=[-0.9], b=[0.1]), N=5)
    with pytest.raises(MeasurementError, match="no measured disturbances"):
        mpc.step(0.0, 0.0, v=1.0)


def test_hold_takes_v_into_the_history():
    model = _siso()
    a, b = ofmpc.MPC(model, N=8, Qu=0.3), ofmpc.MPC(model, N=8, Qu=0.3)
    for mpc in (a, b):
        mpc.step(0.0, 0.0, v=0.0)
    a.hold(0.0, v=1.0)
    b.step(0.0, 0.0, v=1.0, u_applied=b.u_prev)  # a step that measured the same
    vo = a.predictor._vo  # the v slots (the inputs differ: b moved)
    np.testing.assert_array_equal(a.state()["history"][vo:], b.state()["history"][vo:])
    assert a.state()["history"][vo] == 1.0


# -- closed loop -------------------------------------------------------------------------------
def _mismatched(model: ofmpc.ARXModel) -> ofmpc.ARXModel:
    lags = np.arange(1, model.n + 1)[:, None, None]
    return ofmpc.ARXModel(A=model.A * 0.97**lags, B=model.B * 1.15, Bv=model.Bv * 0.8,
                          dt=model.dt)


@pytest.mark.parametrize("mimo", [False, True])
@pytest.mark.parametrize("T", [None, [1.0, -0.6]])
@pytest.mark.parametrize("limited", [False, True])
def test_offset_free_under_mismatch_with_v_on(mimo, T, limited):
    """Mismatch, unmeasured input and output steps, a measured v that steps: no offset."""
    model = (_mimo() if mimo else _siso()).with_noise_filter(T)
    ny, nu, nd = model.ny, model.nu, model.nd
    limits = ofmpc.Limits(du_min=-0.5, du_max=0.5, u_min=-5.0, u_max=5.0) if limited else None
    mpc = ofmpc.MPC(model, N=15, Nu=4, Qu=0.5, limits=limits)
    steps = 400
    k = np.arange(steps)[:, None]
    v = np.where(k >= 20, 1.0, 0.0) * np.ones(nd) - np.where(k >= 150, 0.5, 0.0)
    traj = ofmpc.simulate(
        mpc, _mismatched(model), steps, reference=np.where(k >= 5, 0.5, 0.0) * np.ones(ny),
        input_disturbance=np.where(k >= 60, 0.2, 0.0) * np.ones(nu),
        output_disturbance=np.where(k >= 100, -0.3, 0.0) * np.ones(ny),
        measured_disturbance=v, disturbance_preview=True)
    assert np.abs(traj.e[-30:]).max() < 1e-6


def test_feedforward_beats_feedback_on_a_measured_step():
    model = _mimo()
    v = np.where(np.arange(120) >= 10, 1.0, 0.0)[:, None] * np.ones(2)
    iae = []
    for m in (model.without_disturbances(), model):
        traj = ofmpc.simulate(ofmpc.MPC(m, N=15, Nu=4, Qu=0.5), model, 120,
                              measured_disturbance=v)
        iae.append(np.abs(traj.e).sum())
    assert iae[1] < 0.5 * iae[0]


def test_statespace_controller_takes_v():
    from ofmpc.statespace import StateSpaceModel

    model = StateSpaceModel([[0.9, 0.1], [0.0, 0.7]], [[0.0], [1.0]], [[1.0, 0.0]], 1.0,
                            Bv=[[0.0], [0.5]])
    iae = []
    for ff in (False, True):
        mpc = ofmpc.StateSpaceMPC(model, N=15, Nu=4, Qu=0.3)
        y, x = 0.0, np.zeros(2)
        total = 0.0
        for k in range(80):
            vk = 1.0 if k >= 10 else 0.0
            u = mpc.step(y, 0.0, v=vk) if ff else mpc.step(y, 0.0)
            x = model.A @ x + model.B @ u + model.Bv[:, 0] * vk
            y = float((model.C @ x)[0])
            total += abs(y)
        iae.append(total)
    assert iae[1] < 0.1 * iae[0]  # v enters where u does: feedforward cancels it


# -- property: offset-free over drawn models -------------------------------------------------
def _settle(mpc, plant, tail):
    import math

    from ofmpc.testing.analysis import closed_loop_radius

    rho = closed_loop_radius(mpc, plant)
    return int(12 * math.log(10.0) / -math.log(max(rho, 0.3)) + 5 * mpc.N + tail)


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_property_offset_free_with_v_on(data):
    """Drawn model with Bv, a stabilising tuning, a mismatched plant (gain, poles, Bv),
    unmeasured input and output steps and a measured v that steps, given with a preview.
    """
    from ofmpc.testing import strategies as strat

    model = data.draw(strat.measured_disturbance_models(max_order=3, max_delay=1), label="model")
    plain = model.without_disturbances()  # the feedback law does not depend on Bv
    tuning = data.draw(strat.tunings(plain, max_radius=0.9), label="tuning")
    plant = data.draw(strat.mismatched_plants(tuning.mpc(plain), max_radius=0.9), label="plant")
    scale = data.draw(strat._floats(0.7, 1.3), label="Bv scale")
    plant = ofmpc.ARXModel(A=plant.A, B=plant.B, Bv=model.Bv * scale, dt=model.dt)
    tail = max(10, tuning.N)
    steps = 60 + _settle(tuning.mpc(plain), plant.without_disturbances(), tail)
    ny, nu, nd = model.ny, model.nu, model.nd
    ref = data.draw(strat.references(ny), label="w")
    d_in = data.draw(strat.disturbances(nu, 60), label="d_in")
    d_out = data.draw(strat.disturbances(ny, 60), label="d_out")
    v = data.draw(strat.disturbances(nd, 60, max_abs=1.0), label="v")
    traj = ofmpc.simulate(tuning.mpc(model), plant, steps, reference=ref,
                          input_disturbance=d_in, output_disturbance=d_out,
                          measured_disturbance=v, disturbance_preview=True, hold_last=True)
    assert np.abs(traj.e[-tail:]).max() < 1e-6 * max(1.0, float(np.abs(ref).max()))


def test_preview_helps_where_the_disturbance_is_faster_than_the_input():
    """v acts at once, u after two samples: only a preview lets the plan cancel it."""
    m = ofmpc.ARXModel(a=[-0.8], b=[0.0, 0.0, 0.2], bv=[0.2], dt=1.0)
    v = np.where(np.arange(80) >= 30, 1.0, 0.0)
    iae = [float(ofmpc.simulate(ofmpc.MPC(mod, N=20, Nu=5, Qu=0.1), m, 80,
                                measured_disturbance=v, disturbance_preview=p).iae()[0])
           for mod, p in ((m.without_disturbances(), False), (m, False), (m, True))]
    assert iae[2] < 0.25 * iae[1] and iae[1] < 0.75 * iae[0]  # 0.128 < 0.699 < 1.223
