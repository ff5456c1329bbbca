"""The lean QP step (issue 11): the kept-map verdict, the lazy Verdict, DAQP's lean route.

Every plan the hot path accepts must be proved on the candidate itself: these tests plant
wrong candidates in a kept map (perturbed z, a wrong-sign multiplier, a violated row, a
non-finite one) and check that the map's verdict rejects each and that the general way
then decides; on drawn QPs the map's verdict must equal the general way's
(``ActiveSetCheck.use_maps = False``).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ofmpc
from ofmpc import simulate
from ofmpc._activeset import _Map
from ofmpc.bench import scenarios
from ofmpc.refine import ActiveSetCheck, Verdict
from ofmpc.solvers import Solution, Status, get_backend
from ofmpc.solvers.base import QPData

from .conftest import small_box_qp

needs_daqp = pytest.mark.skipif("daqp" not in ofmpc.available_backends(), reason="needs daqp")
INF2 = (np.full(2, -np.inf), np.full(2, np.inf))


def _unit_check() -> ActiveSetCheck:
    """``min 1/2 |z|^2 + g'z`` with the one row ``z1 + z2 <= 1``."""
    return ActiveSetCheck(np.eye(2), np.array([[1.0, 1.0]]), *INF2, np.eye(2))


def _E(check: ActiveSetCheck, g, l, u) -> np.ndarray:  # noqa: E741
    """The hot path's ``[g; hi; -lo]`` (refine builds it the same way)."""
    return np.concatenate((g, check._ubox, u, check._nlbox, -l))


@pytest.fixture
def map_calls(monkeypatch):
    """The verdicts the kept maps gave (None: rejected), in order."""
    seen: list[Verdict | None] = []
    verdict = _Map.verdict

    def spy(self, check, E, x):
        out = verdict(self, check, E, x)
        seen.append(out)
        return out
    monkeypatch.setattr(_Map, "verdict", spy)
    return seen


def _kept(check: ActiveSetCheck, x, g, l, u) -> _Map:  # noqa: E741
    """The map of the active set read from ``x`` (seen twice: made)."""
    for _ in range(2):
        check.refine(x, g, l, u)
    made = [m for m in check._maps.values() if m is not None]
    assert len(made) == 1
    return made[0]


L1, U1 = np.array([-np.inf]), np.array([1.0])


def test_the_map_s_candidate_and_its_lazy_residuals_are_the_optimum_s(map_calls):
    check = _unit_check()
    g = np.array([-2.0, -2.0])
    x = np.array([0.5 + 1e-7, 0.5 - 2e-7])  # the solver's point, a little off
    check.refine(x, g, L1, U1)
    v = check.refine(x, g, L1, U1)
    assert map_calls and map_calls[-1] is v and v.ok and v.changes == 0
    np.testing.assert_allclose(v.z, [0.5, 0.5], rtol=0, atol=1e-15)
    # residuals read later, from the candidate's own vectors: the exact KKT quantities
    assert v.rows.tolist() == [0] and v.active == 1
    np.testing.assert_allclose(v.multipliers, [1.5], rtol=0, atol=1e-14)  # z + g + lam = 0
    assert v.primal <= 1e-15 and v.dual == 0.0 and v.stationarity <= 1e-15
    assert v.moved == pytest.approx(2e-7, rel=1e-6)  # max|z - x| / max(1, |z|)


def test_a_planted_perturbed_candidate_is_rejected_by_the_map():
    check = _unit_check()
    g = np.array([-2.0, -2.0])
    x = np.array([0.5, 0.5])
    made = _kept(check, x, g, L1, U1)
    E = _E(check, g, L1, U1)
    assert made.verdict(check, E, x) is not None
    made.K[0] += 1e-6 * np.sign(made.K[0] + 0.5)  # z1 off by ~1e-6, along the row
    assert made.verdict(check, E, x) is None  # not stationary: rejected
    v = check.refine(x, g, L1, U1)  # the general way decides
    assert v.ok
    np.testing.assert_allclose(v.z, [0.5, 0.5], rtol=0, atol=1e-14)


def test_a_wrong_sign_multiplier_from_the_map_is_rejected(map_calls):
    check = _unit_check()
    x = np.array([0.5, 0.5])
    made = _kept(check, x, np.array([-2.0, -2.0]), L1, U1)  # the map of {row at its upper}
    g = np.array([-0.4, -0.4])  # the optimum (0.4, 0.4) is inside: on the row lam = -0.1
    assert made.verdict(check, _E(check, g, L1, U1), x) is None
    map_calls.clear()
    v = check.refine(x, g, L1, U1)  # x reads the row active: its map is tried, refused
    assert map_calls[0] is None
    assert v.ok and v.changes == 1 and v.active == 0
    np.testing.assert_allclose(v.z, [0.4, 0.4], rtol=0, atol=1e-15)


def test_a_candidate_violating_a_row_is_rejected_by_the_map(map_calls):
    check = _unit_check()
    x = np.array([0.2, 0.2])
    made = _kept(check, x, np.array([-0.2, -0.2]), L1, U1)  # the map of the empty set
    assert made.A.size == 0
    g = np.array([-2.0, -2.0])  # unconstrained optimum (2, 2): z1 + z2 = 4 > 1
    assert made.verdict(check, _E(check, g, L1, U1), x) is None
    map_calls.clear()
    v = check.refine(x, g, L1, U1)
    assert map_calls[0] is None and v.ok and v.changes == 1
    np.testing.assert_allclose(v.z, [0.5, 0.5], rtol=0, atol=1e-15)


def test_a_non_finite_candidate_is_rejected_by_the_map():
    check = _unit_check()
    g, x = np.array([-2.0, -2.0]), np.array([0.5, 0.5])
    made = _kept(check, x, g, L1, U1)
    made.K[1, 0] = np.nan
    assert made.verdict(check, _E(check, g, L1, U1), x) is None


def test_the_scaled_tests_decide_where_the_unscaled_bound_does_not():
    """Gradients of 2e6: a stationarity residual of 1e-5 is within tol * scale (accepted)."""
    check = ActiveSetCheck(np.eye(2), np.array([[1.0, 0.0]]), *INF2, np.eye(2))
    g = np.array([-2e6, 0.0])
    lo, hi = np.array([-np.inf]), np.array([1e6])
    x = np.array([1e6, 0.0])
    made = _kept(check, x, g, lo, hi)  # z1 on its row; z2 = 0
    E = _E(check, g, lo, hi)
    K0 = made.K.copy()
    for eps, accepted in ((1e-5, True), (1e-2, False)):
        made.K[:] = K0
        made.K[1, 0] += eps / g[0]  # z2 = eps: the residual H z + g is eps in z2
        v = made.verdict(check, E, x)
        assert (v is not None) is accepted, eps
        if accepted:
            assert v.stationarity == pytest.approx(eps / 2e6, rel=1e-6)


def _random_qp(seed: int, nz: int, m: int):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((nz + 2, nz))
    H = A.T @ A + 0.1 * np.eye(nz)
    C = rng.standard_normal((m, nz))
    lb = np.where(rng.random(nz) < 0.5, -rng.uniform(0.1, 1.0, nz), -np.inf)
    ub = np.where(rng.random(nz) < 0.5, rng.uniform(0.1, 1.0, nz), np.inf)
    l = -rng.uniform(0.1, 1.0, m)  # noqa: E741
    u = rng.uniform(0.1, 1.0, m)
    if nz >= 2 and rng.random() < 0.3:
        u[0] = l[0]  # an equality row
    g = 3.0 * rng.standard_normal(nz)
    return H, C, lb, ub, l, u, g


@needs_daqp
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), nz=st.integers(1, 7), m=st.integers(1, 6),
       split=st.booleans())
def test_the_map_s_verdict_is_the_general_way_s_on_drawn_qps(seed, nz, m, split):
    """``split``: the products with C and [C; H] as a large C has them (not [C; -C])."""
    H, C, lb, ub, l, u, g = _random_qp(seed, nz, m)  # noqa: E741
    backend = get_backend("daqp")
    backend.setup(QPData(H=H, g=g, C=C, l=l, u=u, lb=lb, ub=ub))
    sol = backend.solve(g, l, u, lb, ub)
    if sol.status is not Status.OPTIMAL:
        return  # an infeasible draw: nothing to verify
    L = np.linalg.cholesky(H)
    hot, general = (ActiveSetCheck(H, C, lb, ub, L) for _ in range(2))
    hot.use_certificates = general.use_certificates = False  # (test_certificate.py)
    general.use_maps = False
    if split:
        hot._Rs = None
    duals = (sol.y_box, sol.y_rows)
    hot.refine(sol.x, g, l, u, duals)
    a = hot.refine(sol.x, g, l, u, duals)  # from the map, when its system is well posed
    b = general.refine(sol.x, g, l, u, duals)
    assert a.ok == b.ok
    if not a.ok:
        return
    np.testing.assert_allclose(a.z, b.z, rtol=0, atol=1e-9 * max(1.0, np.abs(b.z).max()))
    for v in (a, b):  # each an optimum by an independent test of the KKT conditions
        r = C @ v.z
        scale = max(1.0, np.abs(g).max())
        assert (r <= u + 1e-8).all() and (r >= l - 1e-8).all()
        assert (v.z <= ub + 1e-8).all() and (v.z >= lb - 1e-8).all()
        full = np.zeros(nz + m)
        box = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        idx = np.concatenate([box, nz + np.arange(m)])[v.rows + box.size]
        full[idx] = v.multipliers
        grad = H @ v.z + g + full[:nz] + C.T @ full[nz:]
        assert np.abs(grad).max() <= 1e-8 * max(scale, np.abs(H @ v.z).max())
    assert a.primal <= 1e-9 and a.dual <= 1e-9 and a.stationarity <= 1e-9


@needs_daqp
def test_a_mimo_closed_loop_with_maps_moves_as_without():
    """mimo4 (4 inputs, N = 30 rows of limits): the kept maps change no move (1e-10)."""
    sc = scenarios.SCENARIOS["mimo4"]()
    steps = 200
    w, d_in, d_out = sc.signals(steps)
    runs = []
    for maps in (True, False):
        mpc = sc.controller("daqp")
        for rung in mpc._rungs:  # (no certificate: DAQP's steps would never reach a map)
            rung.check.use_maps = maps
            rung.check.use_certificates = False
        tr = simulate(mpc, sc.plant, steps, reference=w, input_disturbance=d_in,
                      output_disturbance=d_out)
        runs.append((np.asarray(tr.u), [str(p) for p in tr.path], mpc._rungs[0].check))
    (u_a, p_a, hot), (u_b, p_b, _) = runs
    assert p_a == p_b and p_a.count("qp") > 20
    assert any(m is not None for m in hot._maps.values())
    np.testing.assert_allclose(u_a, u_b, rtol=0, atol=1e-10)


def test_a_verdict_is_read_only_and_pickles_with_its_residuals():
    check = _unit_check()
    g, x = np.array([-2.0, -2.0]), np.array([0.5, 0.5])
    check.refine(x, g, L1, U1)
    v = check.refine(x, g, L1, U1)
    with pytest.raises(AttributeError, match="read-only"):
        v.ok = False  # type: ignore[misc]
    w = pickle.loads(pickle.dumps(v))
    assert w == v and w.multipliers[0] == pytest.approx(1.5)
    made = Verdict(None, False, "why", 1.0, 0.0, 0.0, 2, 1)
    assert made.reason == "why" and made.changes == 2 and np.isnan(made.moved)
    assert "reason='why'" in repr(made)


@needs_daqp
def test_daqp_s_lean_route_is_its_trusted_solve():
    rng = np.random.default_rng(5)
    qp = small_box_qp(rng)
    lb, ub = qp.lb, qp.ub
    pub, lean = get_backend("daqp"), get_backend("daqp")
    pub.setup(qp)
    lean.setup(qp)
    boxes = [(lb, ub), (0.3 * lb, 0.2 * ub)]
    for b in (*boxes, *boxes):
        for arr in b:
            arr.flags.writeable = False
    for k in range(16):
        g = 3 * rng.standard_normal(5)
        blo, bhi = boxes[k % 2] if k < 8 else boxes[0]
        if k >= 8:  # a writeable box, changed in place between calls, is read each time
            blo, bhi = -np.ones(5), np.ones(5)
            bhi[k % 5] = 0.1 * k
        a = pub.solve(g, qp.l, qp.u, blo, bhi)
        out = lean.solve_lean(g, qp.l, qp.u, blo, bhi)
        assert type(out) is tuple
        x, status, raw, its, t, y_box, y_rows = out
        assert a.status is status is Status.OPTIMAL and raw == a.raw_status
        np.testing.assert_array_equal(a.x, x)
        np.testing.assert_array_equal(a.y_box, y_box)
        np.testing.assert_array_equal(a.y_rows, y_rows)
        assert t > 0 and its == a.iterations
    # an infeasible QP: a Solution by the rules of solve() (INACCURATE, x all NaN)
    bad = lean.solve_lean(np.zeros(5), np.array([2.0, -np.inf, -np.inf]) * 1e3,
                          np.array([np.inf, np.inf, np.inf]), lb, ub)
    assert isinstance(bad, Solution)
    assert bad.status is Status.INACCURATE and not np.isfinite(bad.x).any()


def test_the_data_scale_by_index_searches_is_the_largest_finite_magnitude():
    mpc = ofmpc.MPC(ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1), N=10,
                    limits=ofmpc.Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, y_max=1.3),
                    solver="qr")
    ws = mpc.problem.workspace()
    buf = np.concatenate([ws.g, ws.l, ws.u])
    fin = np.isfinite(buf)
    assert not fin.all()  # u_max and y_min are absent: infinite bounds
    rng = np.random.default_rng(2)
    for _ in range(50):
        vals = rng.standard_normal(buf.size) * 10.0 ** rng.integers(-3, 6)
        ws.g[:], ws.l[:], ws.u[:] = np.split(np.where(fin, vals, buf),
                                             [ws.g.size, ws.g.size + ws.l.size])
        expect = max(float(np.abs(vals[fin]).max()), mpc.problem.box_scale)
        assert ws.data_scale() == expect
    ws.g[0] = np.nan
    assert np.isnan(ws.data_scale())
