"""The solver's multipliers as a certificate (``ofmpc._certificate``): what it accepts.

The certificate takes the solver's point as it is when the point and the solver's own
multipliers satisfy the KKT conditions at rounding level.  These tests plant each kind of
wrong certificate (a wrong sign, a multiplier on a row off its bound, a point off its
rows, a point not stationary, a point off in a flat direction, non-finite multipliers) and
check that each is refused and that the general way then decides; on drawn QPs and in
closed loops drawn by the harness, a certified plan must be the general way's.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ofmpc
from ofmpc import simulate
from ofmpc._certificate import ROUNDING, certified
from ofmpc.refine import ActiveSetCheck
from ofmpc.solvers import Status, get_backend
from ofmpc.solvers.base import QPData
from ofmpc.testing import strategies as sts

from .test_refine_hot import _random_qp

needs_daqp = pytest.mark.skipif("daqp" not in ofmpc.available_backends(), reason="needs daqp")
needs_osqp = pytest.mark.skipif("osqp" not in ofmpc.available_backends(), reason="needs osqp")

INF2 = (np.full(2, -np.inf), np.full(2, np.inf))
L1, U1 = np.array([-np.inf]), np.array([1.0])
G = np.array([-2.0, -2.0])  # min 1/2 |z|^2 + g'z, z1 + z2 <= 1: the optimum (0.5, 0.5)
X = np.array([0.5, 0.5])
Y_BOX, Y_ROW = np.zeros(2), np.array([1.5])  # z + g + lam (1, 1) = 0


def _unit_check() -> ActiveSetCheck:
    return ActiveSetCheck(np.eye(2), np.array([[1.0, 1.0]]), *INF2, np.eye(2))


def _certify(check, x, g, l, u, y_box, y_rows, unit=1.0):  # noqa: E741
    """The certificate's verdict as refine forms its inputs (None: refused)."""
    E = np.concatenate((g, check._ubox, u, check._nlbox, -l))
    gap = E[g.size :] - np.vstack([check.rows, -check.rows]) @ x
    return certified(check, x, g, E, gap, (y_box, y_rows), unit)


def test_a_right_certificate_is_accepted_as_it_is_with_its_residuals():
    check = _unit_check()
    v = _certify(check, X, G, L1, U1, Y_BOX, Y_ROW)
    assert v is not None and v.ok and v.changes == 0
    assert v.z is not X and np.array_equal(v.z, X)  # the solver's point, a copy
    # residuals read later, from the certificate's own vectors
    assert v.rows.tolist() == [0] and v.active == 1 and v.moved == 0.0
    np.testing.assert_array_equal(v.multipliers, [1.5])
    assert v.primal == 0.0 and v.dual == 0.0 and v.stationarity == 0.0
    assert check.refine(X, G, L1, U1, (Y_BOX, Y_ROW)) == v  # refine's first test


@pytest.mark.parametrize(("case", "x", "y_row"), [
    ("wrong sign", X, np.array([-1.5])),
    ("a multiplier on a row off its bound", np.array([0.4, 0.4]), np.array([1.6])),
    ("no multiplier where one is needed", X, np.array([0.0])),
    ("a multiplier on a row 1e-9 inside its bound", X - 5e-10, Y_ROW + 5e-10),
    ("beyond its row by 1e-9", X + 5e-10, Y_ROW - 5e-10),
    ("not stationary by 1e-10", X, Y_ROW + 1e-10),
    ("a NaN multiplier", X, np.array([np.nan])),
])
def test_a_wrong_certificate_is_refused_and_the_general_way_decides(case, x, y_row):
    check = _unit_check()
    assert _certify(check, x, G, L1, U1, Y_BOX, y_row) is None, case
    v = check.refine(x, G, L1, U1, (Y_BOX, y_row))
    assert v.ok
    np.testing.assert_allclose(v.z, [0.5, 0.5], rtol=0, atol=1e-15)


def test_a_certificate_off_in_a_flat_direction_is_refused_at_rounding_level():
    """A flat direction (curvature 1e-6) with gradients of 5e3 elsewhere: a stationarity
    residual of 1e-9 moves the plan by 1e-3 there.  The check's own ``tol`` relative to
    the gradient's scale would pass it; the certificate's rounding level per equation
    does not (OSQP's point through qpsolvers, 1.3e-3 off, was accepted that way)."""
    H = np.diag([1e-6, 1.0])
    check = ActiveSetCheck(H, np.array([[0.0, 1.0]]), *INF2, np.sqrt(H))
    g = np.array([-1e-6, -5e3])  # optimum z1 = 1, z2 on its row at 1 (lam = 5e3 - 1)
    x_opt = np.array([1.0, 1.0])
    l, u = np.array([-np.inf]), np.array([1.0])  # noqa: E741
    y_row = np.array([5e3 - 1.0])
    assert _certify(check, x_opt, g, l, u, np.zeros(2), y_row) is not None
    x_off = np.array([1.0 + 1e-3, 1.0])  # the residual in z1: 1e-9, 1e-3 of the plan
    assert _certify(check, x_off, g, l, u, np.zeros(2), y_row) is None
    v = check.refine(x_off, g, l, u, (np.zeros(2), y_row))
    assert v.ok
    np.testing.assert_allclose(v.z, x_opt, rtol=0, atol=1e-12)


def test_the_scaled_tests_accept_rounding_of_large_data():
    """Bounds and gradients of 1e8: the unscaled tests fail at rounding; the scaled ones
    (each row by its bound, each equation by its terms) accept it."""
    check = ActiveSetCheck(np.eye(2), np.array([[1.0, 0.0]]), *INF2, np.eye(2))
    g = np.array([-3e8, 0.0])
    l, u = np.array([-np.inf]), np.array([1e8])  # noqa: E741
    x = np.array([np.nextafter(1e8, np.inf), 0.0])  # beyond its row by its last bit
    y_row = np.array([2e8])
    v = _certify(check, x, g, l, u, np.zeros(2), y_row)
    assert v is not None and v.primal <= check.tol * ROUNDING
    assert v.stationarity <= check.tol * ROUNDING
    far = np.array([1e8 * (1 + 1e-10), 0.0])  # 1e-10 relative beyond: refused
    assert _certify(check, far, g, l, u, np.zeros(2), y_row) is None


@pytest.mark.parametrize("size", [1.0, 1e3])
def test_a_row_of_bound_zero_is_judged_at_the_size_of_the_point(size):
    """A row ``x1 - x2 <= 0`` active at a point of entries ``size``: a solve leaves each
    entry off by the rounding of the whole point, so the row is judged relative to
    ``||R_i||_1 max|x|`` (its bound, 0, gives no scale), and never beyond the check's own
    ``kkt_tol`` relative to ``max(1, |bound|)``."""
    check = ActiveSetCheck(np.eye(2), np.array([[1.0, -1.0]]), *INF2, np.eye(2))
    l, u = np.array([-np.inf]), np.array([0.0])  # noqa: E741
    y_row = np.array([0.5])

    def at(excess):  # the point beyond its row by ``excess``, stationary with y_row
        x = np.array([size + excess, size])
        return _certify(check, x, -x - check.rows.T @ y_row, l, u, np.zeros(2), y_row)

    tol = check.tol * ROUNDING  # 1e-12
    assert at(0.0) is not None
    assert at(0.5 * tol * 2 * size) is not None  # within rounding of the point's size
    assert at(4 * tol * 2 * size) is None  # beyond it
    assert at(2 * check.tol) is None  # beyond the check's own tol: never certified


def test_a_point_solved_in_scaled_units_is_judged_at_its_unit():
    """``unit``: a QP solved in units of ``s`` (scaled_solve) has a point exact at best to
    ``s`` times the rounding: a row of bound 0 met to 1e-12 s passes with that unit and
    not without it; beyond the check's own ``kkt_tol`` never."""
    check = ActiveSetCheck(np.eye(2), np.array([[1.0, -1.0]]), *INF2, np.eye(2))
    l, u = np.array([-np.inf]), np.array([0.0])  # noqa: E741
    y_row = np.array([0.5])
    s = 2.0 ** 9
    tol = check.tol * ROUNDING
    for excess, with_unit, without in ((0.5 * tol * s, True, False),
                                       (4 * tol * s, False, False),
                                       (2 * check.tol, False, False)):
        x = np.array([0.25 + excess, 0.25])
        g = -x - check.rows.T @ y_row
        assert (_certify(check, x, g, l, u, np.zeros(2), y_row, s) is not None) == with_unit
        assert (_certify(check, x, g, l, u, np.zeros(2), y_row) is not None) == without


@needs_daqp
def test_scaled_solves_keep_their_multipliers_and_large_data_are_certified(monkeypatch):
    """A QP of large data is solved in scaled units (``z = s zs``): its multipliers scale
    as ``z`` and come back with the point, which the certificate then judges at the unit
    ``s``.  The paper's loop with data of 3e3: the certificate decides every QP step (it
    decided 26 of 84 when scaled solves lost their multipliers and rows of bound 0 were
    judged at 1e-12 of their bound)."""
    from ofmpc import _certificate, _ladder, refine

    S = 3000.0
    model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    lim = ofmpc.Limits(du_min=-0.5 * S, du_max=0.5 * S, u_min=-1.0 * S, u_max=2.5 * S)
    mpc = ofmpc.MPC(model, N=10, Nu=10, Qy=1.0, Qu=0.1, limits=lim, solver="daqp")
    calls, solves = [], []
    real, solve = _certificate.certified, _ladder.scaled_solve

    def spy(*a):
        out = real(*a)
        calls.append(out is not None)
        return out

    def scaled(backend, ws, warm, budget):
        res, unit = solve(backend, ws, warm, budget)
        if unit != 1.0:  # the lean answer (x, ..., y_box, y_rows) or a Solution
            x, y_box, y_rows = ((res[0], res[5], res[6]) if type(res) is tuple
                                else (res.x, res.y_box, res.y_rows))
            D = ws.data
            kkt = D.H @ x + ws.g + D.C.T @ y_rows + y_box
            solves.append((unit, float(np.abs(kkt).max()), float(np.abs(ws.g).max())))
        return res, unit

    monkeypatch.setattr(refine, "certified", spy)
    monkeypatch.setattr(_ladder, "scaled_solve", scaled)
    y1 = y2 = u1 = u2 = 0.0
    paths = []
    for k in range(400):
        y = 0.0047 * u1 + 0.0044 * u2 + 1.81 * y1 - 0.82 * y2
        u = float(mpc.step(y, S * (1.0 if (k // 100) % 2 == 0 else -0.5))[0])
        paths.append(mpc.last.path)
        u2, u1, y2, y1 = u1, u, y1, y
    qp = paths.count("qp")
    assert qp > 50 and len(calls) == qp and all(calls)
    assert solves and all(unit > 1e3 and kkt <= 1e-9 * gmax for unit, kkt, gmax in solves)


@needs_daqp
def test_a_scaled_point_that_overflows_in_the_qp_s_units_is_refused(monkeypatch):
    """The scaled solve returns DAQP's lean answer scaled back by ``s``; a point whose
    scaled-back size is not finite (``x s`` overflowing, or its norm) comes back as a
    :class:`Solution`, not as the lean tuple (which promises a finite point), and the
    check refuses it with the reason; a finite one comes back as the tuple, equal to the
    plan the step applied."""
    from ofmpc import _ladder

    S = 3e4  # beyond SCALE_FROM: solved in scaled units
    model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    lim = ofmpc.Limits(du_min=-0.5 * S, du_max=0.5 * S, u_min=-1.0 * S, u_max=2.5 * S)
    mpc = ofmpc.MPC(model, N=10, Nu=10, Qu=0.1, limits=lim, solver="daqp")
    y1 = y2 = u1 = u2 = 0.0
    while True:
        y = 0.0047 * u1 + 0.0044 * u2 + 1.81 * y1 - 0.82 * y2
        u = float(mpc.step(y, S)[0])
        u2, u1, y2, y1 = u1, u, y1, y
        if mpc.last.path == "qp":
            break
    assert "(scaled 1/" in mpc.last.raw_status
    rung = mpc._rungs[0]
    backend = mpc.qp
    res, unit = _ladder.scaled_solve(backend, rung.workspace, None, None)
    assert type(res) is tuple and unit > 1.0  # the same QP again: the same plan
    np.testing.assert_allclose(res[0], mpc.last.z, rtol=0, atol=1e-9 * S)
    lean = backend.solve_lean
    for fault in (1e308, 1e300):  # x s not finite; x s finite, its norm not
        monkeypatch.setattr(backend, "solve_lean",
                            lambda *a, f=fault: (lean(*a)[0] * f, *lean(*a)[1:]))
        with np.errstate(over="ignore"):  # the planted fault's overflow
            res, unit = _ladder.scaled_solve(backend, rung.workspace, None, None)
        assert type(res) is not tuple and unit > 1.0
        verdict, _, why, *_ = _ladder._verify(rung, res, True, None, unit)
        if fault == 1e308:
            assert verdict is None and "not a finite vector" in why, why
        else:  # the check's own solve may find the optimum: then it is the step's plan
            assert verdict is None or np.abs(verdict.z - mpc.last.z).max() <= 1e-9 * S


def test_multipliers_of_the_wrong_shape_or_none_are_no_certificate():
    check = _unit_check()
    assert _certify(check, X, G, L1, U1, None, Y_ROW) is None
    assert _certify(check, X, G, L1, U1, np.zeros(3), Y_ROW) is None
    assert _certify(check, X, G, L1, U1, Y_BOX, np.array([1.5, 0.0])) is None


@needs_daqp
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), nz=st.integers(1, 7), m=st.integers(1, 6))
def test_daqp_s_certified_plan_is_the_general_way_s_on_drawn_qps(seed, nz, m):
    H, C, lb, ub, l, u, g = _random_qp(seed, nz, m)  # noqa: E741
    backend = get_backend("daqp")
    backend.setup(QPData(H=H, g=g, C=C, l=l, u=u, lb=lb, ub=ub))
    sol = backend.solve(g, l, u, lb, ub)
    if sol.status is not Status.OPTIMAL:
        return
    L = np.linalg.cholesky(H)
    cert, general = (ActiveSetCheck(H, C, lb, ub, L) for _ in range(2))
    general.use_maps = general.use_certificates = False
    a = cert.refine(sol.x, g, l, u, (sol.y_box, sol.y_rows))
    b = general.refine(sol.x, g, l, u)
    assert b.ok
    # DAQP's optimum is certified (2897 of 2897 drawn in a 3000-seed scan of this family)
    assert a.ok and a.moved == 0.0 and a.z is not sol.x
    np.testing.assert_allclose(a.z, b.z, rtol=0, atol=1e-10 * max(1.0, np.abs(b.z).max()))
    assert a.primal <= 1e-12 and a.stationarity <= 1e-12


@needs_daqp
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), nz=st.integers(1, 7), m=st.integers(1, 40),
       size=st.sampled_from([1.0, 3e3, 1e5]), off=st.sampled_from([0.0, 1e-9, 1e-3]))
def test_the_per_equation_test_is_the_stationarity_measure(seed, nz, m, size, off):
    """The certificate's one-product measure (``|[H, R^T]| |[x; y]|``) is
    ``_eqsolve.stationarity``'s on the active rows, to rounding: at DAQP's optimum of
    drawn QPs of data of size 1..1e5 and at points moved off it (stacked and split
    products: up to 40 rows)."""
    from ofmpc._certificate import _per_equation
    from ofmpc._eqsolve import stationarity

    H, C, lb, ub, l, u, g = _random_qp(seed, nz, m)  # noqa: E741
    lb, ub, l, u, g = lb * size, ub * size, l * size, u * size, g * size  # noqa: E741
    backend = get_backend("daqp")
    backend.setup(QPData(H=H, g=g, C=C, l=l, u=u, lb=lb, ub=ub))
    sol = backend.solve(g, l, u, lb, ub)
    if sol.status is not Status.OPTIMAL:
        return
    check = ActiveSetCheck(H, C, lb, ub, np.linalg.cholesky(H))
    x = sol.x + off * size * np.random.default_rng(seed).standard_normal(nz)
    box = sol.y_box if check.nb == nz else sol.y_box.take(check._box)  # as certified
    xy = np.concatenate((x, box, sol.y_rows))
    grad = H @ x + g + check.rows.T @ xy[nz:]
    A = np.flatnonzero(xy[nz:])
    want = stationarity(check._terms, x, g, A, xy[nz:][A])
    got = _per_equation(check._cert[2], grad, g, xy)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-15)


@needs_daqp
@needs_osqp
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), nz=st.integers(1, 7), m=st.integers(1, 6))
def test_an_inexact_solver_s_point_is_never_certified_off_the_optimum(seed, nz, m):
    """OSQP's point and multipliers (its default accuracy): certified only where they are
    the optimum to 1e-9; the plan the check accepts is DAQP's either way."""
    H, C, lb, ub, l, u, g = _random_qp(seed, nz, m)  # noqa: E741
    exact, osqp = get_backend("daqp"), get_backend("osqp")
    qp = QPData(H=H, g=g, C=C, l=l, u=u, lb=lb, ub=ub)
    exact.setup(qp)
    osqp.setup(qp)
    ref, sol = exact.solve(g, l, u, lb, ub), osqp.solve(g, l, u, lb, ub)
    if ref.status is not Status.OPTIMAL or sol.status is not Status.OPTIMAL:
        return
    check = ActiveSetCheck(H, C, lb, ub, np.linalg.cholesky(H))
    v = check.refine(sol.x, g, l, u, (sol.y_box, sol.y_rows))
    tol = 1e-9 * max(1.0, np.abs(ref.x).max())
    if v.ok:
        np.testing.assert_allclose(v.z, ref.x, rtol=0, atol=tol)
    if v.ok and v.moved == 0.0 and not np.allclose(sol.x, ref.x, rtol=0, atol=tol):
        pytest.fail("OSQP's point certified off the optimum")


@needs_daqp
@settings(max_examples=8, deadline=None)
@given(sts.scenarios(limits=("du", "u", "y")))
def test_closed_loops_with_certificates_move_as_the_general_way(s):
    """Drawn by the harness: the loop with certificates and the one without (maps and the
    general way) take the same paths and moves (1e-9), and the certificate decides most
    of the QP steps.  The two plans of a step agree to rounding, so the loops may part
    where a fast-path decision is at a limit to rounding (the exact test's margin within
    1e-9): they are compared up to there."""
    from ofmpc import _certificate
    from ofmpc.testing import oracle
    from ofmpc.testing._runs import run

    runs = []
    for cert in (True, False):
        mpc = s.mpc(solver="daqp")
        for rung in mpc._rungs:
            rung.check.use_certificates = cert
        calls = []
        real = _certificate.certified

        def spy(*a, _real=real, _calls=calls):
            out = _real(*a)
            _calls.append(out is not None)
            return out
        try:
            _certificate_module_patch(spy)
            _, recs = run(mpc, s.plant, s.steps, **s.signals)
        finally:
            _certificate_module_patch(real)
        runs.append((mpc, recs, calls))
    (mpc, rec_a, calls), (_, rec_b, none) = runs
    assert not none  # without certificates it is never asked
    paths = [(a.info.path, b.info.path) for a, b in zip(rec_a, rec_b, strict=True)]
    k = next((i for i, (a, b) in enumerate(paths) if a != b), len(paths))
    if k < len(paths):  # one loop took the fast path: its test was at a limit to rounding
        fast = rec_a[k] if paths[k][0] == "fast" else rec_b[k]
        assert "fast" in paths[k] and abs(oracle.fast_path_margin(mpc, fast.info)) <= 1e-9, paths[k]
    u_a, u_b = (np.array([r.u for r in recs[:k]]).reshape(k, -1) for recs in (rec_a, rec_b))
    np.testing.assert_allclose(u_a, u_b, rtol=0, atol=1e-9 * max(1.0, np.abs(u_b).max(initial=0)))
    qp = sum(r.info.path == "qp" for r in rec_a)
    assert len(calls) >= qp and (qp == 0 or sum(calls) >= 0.8 * qp)


def _certificate_module_patch(fn):
    from ofmpc import refine

    refine.certified = fn


def test_without_rows_the_certificate_is_stationarity_alone():
    """No limit rows (an unconstrained QP through a QP backend): the optimum is certified
    by stationarity; a point of the doubled Hessian's problem is not."""
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    check = ActiveSetCheck(H, np.zeros((0, 2)), *INF2, np.linalg.cholesky(H))
    g = np.array([1.0, -1.0])
    x = np.linalg.solve(H, -g)
    none = np.zeros(0)
    v = check.refine(x, g, none, none, (np.zeros(2), none))
    assert v.ok and v.moved == 0.0 and v.active == 0 and v.rows.size == 0
    assert _certify(check, np.linalg.solve(2 * H, -g), g, none, none, np.zeros(2), none) is None


@needs_daqp
@needs_osqp
def test_the_certificate_is_tried_for_active_set_solvers_only(monkeypatch):
    """DAQP (and qpsolvers' active-set solvers) declare exact multipliers; OSQP's and the
    interior-point solvers' points never pass the certificate, so the controller does not
    spend the attempt on them (their plans go the general way, verified as before)."""
    from ofmpc import MPC, ARXModel, Limits, refine
    from ofmpc.solvers import get_backend

    assert get_backend("daqp").exact_duals and not get_backend("osqp").exact_duals
    assert not get_backend("clarabel").exact_duals
    if "qpsolvers:daqp" in ofmpc.available_backends(include_qpsolvers=True):
        assert get_backend("qpsolvers:daqp").exact_duals
        assert not get_backend("qpsolvers:osqp").exact_duals
    calls: list[bool] = []
    real = refine.certified
    monkeypatch.setattr(refine, "certified",
                        lambda *a: calls.append(True) or real(*a))
    model = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    limits = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6)
    for name, tried in (("osqp", False), ("daqp", True)):
        calls.clear()
        mpc = MPC(model, N=10, limits=limits, solver=name)
        tr = simulate(mpc, model, 60, reference=1.2)
        assert "qp" in [str(p) for p in tr.path]
        assert bool(calls) is tried, name
