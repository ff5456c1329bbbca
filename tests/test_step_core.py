"""The lean step (issue 11): kept active-set maps, the trusted solver entry, the data scale."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ofmpc
from ofmpc import MPC, ARXModel, Limits
from ofmpc.exceptions import MeasurementError
from ofmpc.refine import ActiveSetCheck
from ofmpc.solvers import Status, get_backend

from .conftest import random_stable_arx, small_box_qp

needs_daqp = pytest.mark.skipif("daqp" not in ofmpc.available_backends(), reason="needs daqp")
PAPER = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
LIMITS = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.3)


def _run(mpc, steps=300):
    y1 = y2 = u1 = u2 = 0.0
    out = []
    for k in range(steps):
        y = 0.0047 * u1 + 0.0044 * u2 + 1.81 * y1 - 0.82 * y2
        w = 1.2 if (k // 60) % 2 == 0 else 0.1
        u = float(mpc.step(y, w)[0])
        out.append((u, mpc.last.path, mpc.last.verdict))
        u2, u1, y2, y1 = u1, u, y1, y
    return out


@needs_daqp
@pytest.mark.parametrize("fast_path", [True, False])
def test_kept_maps_give_the_general_way_s_plans(monkeypatch, fast_path):
    """The map of an active set is exact to rounding: the plans agree to 1e-10.  (Without
    the certificate, which would decide DAQP's steps before any map.)"""
    monkeypatch.setattr(ActiveSetCheck, "use_certificates", False)
    with_maps = _run(MPC(PAPER, N=10, limits=LIMITS, solver="daqp", fast_path=fast_path))
    monkeypatch.setattr(ActiveSetCheck, "use_maps", False)
    general = _run(MPC(PAPER, N=10, limits=LIMITS, solver="daqp", fast_path=fast_path))
    assert [p for _, p, _ in with_maps] == [p for _, p, _ in general]
    u_a = np.array([u for u, _, _ in with_maps])
    u_b = np.array([u for u, _, _ in general])
    np.testing.assert_allclose(u_a, u_b, rtol=0, atol=1e-10)
    qp = [v for _, p, v in with_maps if p == "qp"]
    assert qp and all(v.ok and v.changes == 0 for v in qp)


def test_a_map_that_fails_leaves_the_decision_to_the_general_way():
    """A guess whose candidate violates a row is corrected as before (changes > 0)."""
    H = np.eye(2)
    C = np.array([[1.0, 1.0]])
    check = ActiveSetCheck(H, C, np.full(2, -np.inf), np.full(2, np.inf), np.eye(2))
    g = np.array([-2.0, -2.0])  # unconstrained optimum (2, 2); the row x1 + x2 <= 1 binds
    x = np.array([0.0, 0.0])  # a point that reads no row active
    v = check.refine(x, g, np.array([-np.inf]), np.array([1.0]))
    assert v.ok and v.changes == 1
    np.testing.assert_allclose(v.z, [0.5, 0.5], atol=1e-14)
    v2 = check.refine(np.array([0.5, 0.5]), g, np.array([-np.inf]), np.array([1.0]))
    assert v2.ok and v2.changes == 0  # now from the map of {row active}
    np.testing.assert_allclose(v2.z, [0.5, 0.5], atol=1e-14)
    np.testing.assert_allclose(v2.multipliers, [1.5], atol=1e-14)


def test_the_solver_s_duals_are_a_second_guess():
    """A point whose geometry misreads the active set is still verified from its duals."""
    H = np.eye(2)
    C = np.array([[1.0, 1.0]])
    check = ActiveSetCheck(H, C, np.full(2, -np.inf), np.full(2, np.inf), np.eye(2),
                           max_changes=0)
    g = np.array([-2.0, -2.0])
    x = np.array([0.0, 0.0])
    lo, hi = np.array([-np.inf]), np.array([1.0])
    assert not check.refine(x, g, lo, hi).ok  # no correction allowed: rejected
    v = check.refine(x, g, lo, hi, (np.zeros(2), np.array([1.5])))
    assert v.ok
    np.testing.assert_allclose(v.z, [0.5, 0.5], atol=1e-14)


@needs_daqp
def test_the_trusted_entry_solves_as_solve_does():
    rng = np.random.default_rng(3)
    qp = small_box_qp(rng)
    pub, lean = get_backend("daqp"), get_backend("daqp")
    pub.setup(qp)
    lean.setup(qp)
    for _ in range(20):
        g = 3 * rng.standard_normal(5)
        a = pub.solve(g, qp.l, qp.u, qp.lb, qp.ub)
        b = lean.solve_trusted(g, qp.l, qp.u, qp.lb, qp.ub)
        assert a.status is b.status is Status.OPTIMAL
        np.testing.assert_array_equal(a.x, b.x)
        assert b.y_rows is not None and b.y_box is not None  # duals kept: a second guess
    # an infeasible QP: no certificate from DAQP, so INACCURATE by the rules of solve()
    bad = lean.solve_trusted(np.zeros(5), np.array([2.0, -np.inf, -np.inf]) * 1e3,
                             np.array([np.inf, np.inf, np.inf]), qp.lb, qp.ub)
    assert bad.status is Status.INACCURATE and not np.isfinite(bad.x).any()


def test_the_data_scale_is_the_largest_finite_entry():
    """Over g and the finite bounds (their pattern is fixed at set-up, as backends assume)."""
    mpc = MPC(PAPER, N=10, limits=LIMITS, solver="qr")
    P = mpc.problem
    ws = P.workspace()
    ws.g[:] = 0.0
    ws.g[3] = -7.0
    ws.l[np.isfinite(ws.l)] = -3.0
    fin = np.flatnonzero(np.isfinite(ws.u))
    ws.u[fin] = 1.0
    ws.u[fin[0]] = 40.0
    lb, ub = np.abs(P.lb), np.abs(P.ub)
    box = max(lb[np.isfinite(lb)].max(initial=0), ub[np.isfinite(ub)].max(initial=0))
    assert ws.data_scale() == max(40.0, 7.0, box)


def test_one_input_s_projection_on_floats_is_the_array_route_bit_for_bit():
    """project() of a SISO controller runs on Python floats; the same steps as the arrays."""
    mpc = MPC(PAPER, N=10, limits=Limits(du_min=-0.08, du_max=0.05, u_min=-0.2, u_max=1.6),
              solver="qr")
    P = mpc.problem
    rng = np.random.default_rng(7)
    u_prevs = np.concatenate([rng.uniform(-1.0, 2.5, 300), [1.6, -0.2, 1.6 + 1e-13,
                                                             -0.2 - 1e-13, 1.65, -0.28]])
    for up in u_prevs:
        u_prev = np.array([up])
        for du0 in (rng.uniform(-0.3, 0.3), 0.0, 0.05, -0.08, 1.0, -1.0):
            d = np.array([du0])
            scalar = P.project(d, u_prev)
            array = P.project(d, u_prev, P.first_move_bounds(u_prev))
            assert scalar.tobytes() == array.tobytes(), (up, du0)


def test_the_unconstrained_gain_gives_the_controller_s_moves():
    """``MPC.unconstrained_gain()``: v = K [w; h], the first move u_k - u_{k-1}."""
    mpc = MPC(PAPER, N=10, Nu=4, Qu=0.3, solver="qr")
    F = mpc.unconstrained_gain(first_move=True)
    assert F.shape == (1, mpc.unconstrained_gain().shape[1]) == (1, 1 + mpc.predictor.history_size)
    mpc.reset(y=0.0, u=0.0)
    y1 = y2 = u1 = u2 = 0.0
    for _ in range(30):
        y = 1.81 * y1 - 0.82 * y2 + 0.0047 * u1 + 0.0044 * u2
        h = mpc._h.copy()
        mpc.predictor.measure(h.copy(), h, np.array([y]), True)
        u_prev = mpc.u_prev
        u = float(mpc.step(y, 1.0)[0])
        np.testing.assert_allclose(u - u_prev, F @ np.concatenate([[1.0], h]), atol=1e-12)
        u2, u1, y2, y1 = u1, u, y1, y


def test_the_vector_and_general_routes_give_the_same_moves():
    """Float vectors take the lean route (one reduction proves them in range; the first
    move from the first-move map ``K_1 d``), lists the general one (back substitution):
    the same moves and plans to rounding, the same paths.  The SISO float route and its
    array twin are the same arithmetic: bit for bit."""
    rng = np.random.default_rng(11)
    model = random_stable_arx(rng, 2, 3, 2)
    for limits in (None, Limits(du_min=-0.05, du_max=0.05, u_min=-1.0, u_max=1.0)):
        lean, general = MPC(model, N=8, Nu=3, limits=limits), MPC(model, N=8, Nu=3, limits=limits)
        for k in range(60):
            y, w = rng.normal(size=3), np.array([1.0, -1.0, 0.5]) * (k // 20)
            u1, u2 = lean.step(y, w), general.step(y.tolist(), w.tolist())
            np.testing.assert_allclose(u1, u2, rtol=1e-13, atol=1e-13)
            assert lean.last.path == general.last.path
            np.testing.assert_allclose(lean.last.z, general.last.z, rtol=1e-12, atol=1e-12)
            assert lean.last.du.tolist() == lean.last.z[: lean.nu].tolist()  # the applied move
    siso, twin = MPC(PAPER, N=10), MPC(PAPER, N=10)
    for _ in range(40):
        y = float(rng.normal())
        assert siso.step(y, 1.0).tolist() == twin.step(np.array([y]), np.array([1.0])).tolist()
    for bad in (np.array([np.nan, 0.0, 0.0]), np.array([1e10, 0.0, 0.0]),
                np.array([np.inf, 0.0, 0.0]), np.array([2e154, 0.0, 0.0])):
        before = lean.state()
        with pytest.raises(MeasurementError, match="^y: "):
            lean.step(bad, np.zeros(3))
        assert lean.state()["history"].tolist() == before["history"].tolist()


#: Limits of the route comparison: binding on part of the run (fast and QP steps).
ROUTE_LIMITS = Limits(du_min=-0.05, du_max=0.05, u_min=-1.0, u_max=2.0, y_max=1.02)


@pytest.mark.parametrize("form", ["incremental", "positional"])
@pytest.mark.parametrize("limits", [None, ROUTE_LIMITS])
def test_the_siso_float_route_equals_the_array_route_in_both_forms(form, limits):
    """Python floats (the scalar route where it applies) and (1,) arrays: the same moves,
    paths and plans, bit for bit, in both forms, with and without limits; lists (the
    general route: back substitution, the fast-path test on the plan), from the same
    state at every step, the same to rounding, on the same paths."""
    a, b, c = (MPC(PAPER, N=10, Qu=0.3, form=form, limits=limits) for _ in range(3))
    y = y1 = u1 = 0.0  # the model as the plant (eq. (34)), a load of 0.01 on the output
    paths = set()
    for k in range(240):
        w = 1.0 if k < 120 else -0.5
        c.restore(a.state())  # rounding differences would add up in the input history
        ua, ub, uc = a.step(y, w), b.step(np.array([y]), np.array([w])), c.step([y], [w])
        assert ua.tolist() == ub.tolist() and a.last.path == b.last.path, k
        assert a.last.z.tolist() == b.last.z.tolist()
        np.testing.assert_allclose(ua, uc, rtol=1e-12, atol=1e-13, err_msg=str(k))
        assert a.last.path == c.last.path, k
        np.testing.assert_allclose(a.last.z, c.last.z, rtol=1e-10, atol=1e-12)
        paths.add(a.last.path)
        u = float(ua[0])
        y, y1, u1 = 1.81 * y - 0.82 * y1 + 0.0047 * u + 0.0044 * u1 + 0.01, y, u
    assert paths == ({"unconstrained"} if limits is None else {"fast", "qp"})


def test_the_record_of_a_step_cannot_reach_into_the_controller():
    """last.z is read-only (it is the controller's kept plan on the QR paths); last's
    history and reference are copies: a later step leaves an earlier record as it was."""
    mpc = MPC(PAPER, N=10, limits=Limits(du_min=-0.05, du_max=0.05))
    mpc.step(0.0, 1.0)
    info = mpc.last
    z, h = info.z.copy(), info.history.copy()
    with pytest.raises(ValueError, match="read-only"):
        info.z[0] = 1.0
    for k in range(5):
        mpc.step(0.01 * k, -1.0)
    assert info.z.tolist() == z.tolist() and info.history.tolist() == h.tolist()


def test_vectors_within_the_range_whose_square_sum_is_beyond_it_go_the_general_way():
    """The vector route's test (``x . x <= data_range**2``) is sufficient, not necessary:
    data within the range whose square sum exceeds it are decided by the general route,
    accepted there, and give the same moves to rounding; beyond the range they fail."""
    model = random_stable_arx(np.random.default_rng(5), 2, 3, 2)
    a, b = MPC(model, N=8, Nu=3, data_range=1.0), MPC(model, N=8, Nu=3, data_range=1.0)
    for k in range(20):
        y = np.full(3, 0.9 * (-1) ** k)
        ua, ub = a.step(y, np.array([0.95, -0.95, 0.9])), b.step(y.tolist(), [0.95, -0.95, 0.9])
        np.testing.assert_allclose(ua, ub, rtol=1e-13, atol=1e-13)
    before = a.state()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow of the test is no warning
        for bad in (np.array([1.01, 0.0, 0.0]), np.array([2e154, 2e154, 0.0])):
            with pytest.raises(MeasurementError, match="^y: "):
                a.step(bad, np.zeros(3))
    assert a.state()["history"].tolist() == before["history"].tolist()


@pytest.mark.parametrize("side", [1 - 1e-6, 1 + 1e-6])
def test_the_scalar_routes_anchor_is_a_proof_and_no_more(side):
    """The fast-path test of the scalar route skips the product when ``d`` is within the
    anchor radius ``s_a`` of the last evaluated ``d_a`` (its smallest scaled slack less a
    margin of 1e-9 relative; every scaled row moves by at most ``max|d - d_a|``).  At the
    worst direction for the tightest row, data at ``(1 - 1e-6) s_a`` are accepted without
    the product; at ``(1 + 1e-6)`` times the row's own slack the row is missed: that step is
    a QP, on the general route too."""
    mpc = MPC(PAPER, N=10, limits=ROUTE_LIMITS)
    for _ in range(3):
        mpc.step(0.0, 0.0)
    assert mpc.last.path == "fast" and mpc._anchor is not None
    d_a, s_a = mpc._anchor
    S = mpc._lean[2]  # [-F_s, c_s]: the slacks are S [d; 1]
    Fs, cs = -S[:, :-1], S[:, -1]
    slack = cs - Fs @ d_a
    i = int(np.argmin(slack))
    assert 0 < s_a < slack[i]
    reach = (1 - 1e-6) * s_a if side < 1 else (1 + 1e-6) * slack[i]
    target = np.array(d_a) + reach * np.sign(Fs[i])
    o1 = mpc._lean[1]
    hist = np.concatenate([target[2:o1], [target[o1 - 1]], target[o1:]])
    twin = MPC(PAPER, N=10, limits=ROUTE_LIMITS)
    for c in (mpc, twin):
        c.restore({**mpc.state(), "history": hist})
    assert mpc._anchor == (d_a, s_a)  # a proof for any data: kept across restore
    calls = []
    exact = type(mpc)._meets_rows
    mpc._meets_rows = lambda *a: calls.append(1) or exact(mpc, *a)  # counts evaluations
    mpc.step(float(target[1]), float(target[0]))
    twin.step([float(target[1])], [float(target[0])])
    assert mpc.last.history.tolist()[: o1 - 1] == target[1:o1].tolist()  # the data built
    expected = "fast" if side < 1 else "qp"
    assert mpc.last.path == twin.last.path == expected
    assert len(calls) == (0 if side < 1 else 1)  # inside the anchor: no product at all


@pytest.mark.parametrize("side", [1 - 1e-6, 1 + 1e-6])
def test_the_scalar_routes_column_bound_is_a_proof_and_no_more(side):
    """The anchor's second bound: every scaled row moves by at most ``c . |d - d_a|``
    (``c_j`` the largest ``|F_s,ij|`` of column ``j``), far less than ``max|d - d_a|`` when
    the data move along columns the rows barely read (the past inputs here).  Along such
    a column, beyond the first bound: at ``(1 - 1e-6) s_a / c_j`` accepted without the
    product; at ``(1 + 1e-6)`` times the tightest row's own distance the row is missed and
    the step is a QP, on the general route too."""
    mpc = MPC(PAPER, N=10, limits=ROUTE_LIMITS)
    for _ in range(3):
        mpc.step(0.0, 0.0)
    d_a, s_a = mpc._anchor
    S, o1, cw = mpc._lean[2], mpc._lean[1], np.array(mpc._lean[7])
    Fs, cs = -S[:, :-1], S[:, -1]
    j = o1 + 1  # u_{k-2}: read by every row, by little
    assert 0 < cw[j] < 0.5
    i = int(np.argmax(np.abs(Fs[:, j])))
    slack_i = float(cs[i] - Fs[i] @ d_a)
    reach = (1 - 1e-6) * s_a / cw[j] if side < 1 else (1 + 1e-6) * slack_i / abs(Fs[i, j])
    assert reach > s_a  # beyond the first bound's radius either way
    target = np.array(d_a)
    target[j] += reach * np.sign(Fs[i, j])
    hist = np.concatenate([target[2:o1], [target[o1 - 1]], target[o1:]])
    twin = MPC(PAPER, N=10, limits=ROUTE_LIMITS)
    for c in (mpc, twin):
        c.restore({**mpc.state(), "history": hist})
    calls = []
    exact = type(mpc)._meets_rows
    mpc._meets_rows = lambda *a: calls.append(1) or exact(mpc, *a)
    mpc.step(float(target[1]), float(target[0]))
    twin.step([float(target[1])], [float(target[0])])
    assert mpc.last.history.tolist() == target[1:].tolist()
    expected = "fast" if side < 1 else "qp"
    assert mpc.last.path == twin.last.path == expected
    assert len(calls) == (0 if side < 1 else 1)


def test_new_limits_drop_the_anchor():
    """The anchor proves the rows it was evaluated on: new limits (new rows) drop it."""
    mpc = MPC(PAPER, N=10, limits=ROUTE_LIMITS)
    mpc.step(0.0, 0.0)
    assert mpc._anchor is not None
    mpc.update_limits(Limits(du_min=-0.01, du_max=0.01))
    assert mpc._anchor is None
    mpc.step(0.0, 0.0)
    assert mpc.last.path == "fast" and mpc._anchor is not None


@pytest.mark.parametrize("limits", [None, ROUTE_LIMITS])
def test_an_ill_conditioned_factor_keeps_the_back_substitution(monkeypatch, limits):
    """Beyond ``COND_MAX`` (here lowered below ``cond(R1)``) no lean route folds
    ``R1^{-1}``: floats, vectors and lists all take the per-step back substitution, and
    the moves are bit for bit the general route's."""
    from ofmpc import _setup

    monkeypatch.setattr(_setup, "COND_MAX", 1.0)
    a, b = MPC(PAPER, N=10, limits=limits), MPC(PAPER, N=10, limits=limits)
    assert a._lean is None and a._first is None and a._fused is None
    y = y1 = u1 = 0.0
    for k in range(60):
        w = 1.0 if k < 30 else -0.5
        ua, ub = a.step(y, w), b.step([y], [w])
        assert ua.tolist() == ub.tolist() and a.last.path == b.last.path
        u = float(ua[0])
        y, y1, u1 = 1.81 * y - 0.82 * y1 + 0.0047 * u + 0.0044 * u1 + 0.01, y, u


def test_a_limit_row_with_a_subnormal_norm_has_an_infinite_slack_and_no_warning():
    """Found by the nightly profile (a RuntimeWarning at set-up): a row of the fast-path
    test whose data coefficients are subnormal (2e-310) and whose bound is 1 scales to an
    infinite slack, which is right (no data within range reaches the row), without numpy's
    overflow warning."""
    from ofmpc.fastpath import FastPath

    fp = object.__new__(FastPath)

    class _Data:
        class predictor:  # noqa: N801  (read as data.predictor.ny)
            ny = 1

    fp.__dict__.update(data=_Data, c=np.array([1.0, 2.0]), W=np.array([[1e-310], [1.0]]),
                       E=np.zeros((2, 1)))
    fp.gain_matrix = lambda first_move=False: np.array([[1.0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        F_s, c_s = fp.scaled_rows()
    assert c_s[0] == np.inf and c_s[1] == 1.0
    np.testing.assert_allclose(np.abs(F_s).sum(axis=1), 1.0)
