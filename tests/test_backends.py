"""The QP backends against exact references, with real solvers (no mocks).

The reference for constrained problems is an exhaustive active-set search
(:func:`reference_qp`): with ``H > 0`` the optimum is the minimiser of the
equality-constrained QP on its own active set, so the feasible candidate of least cost
over all active sets *is* the optimum, to linear-solve precision and independent of any
QP solver.  Tolerances below are derived from each solver's stopping rule as set by
its backend's defaults, with a margin of about 10 on what was measured here.
"""

# ruff: noqa: E741  (l, u are the lower and upper bounds, as in the backend interface)
from __future__ import annotations

import importlib.util
import itertools

import numpy as np
import pytest

from ofmpc.exceptions import (
    BackendNotAvailable,
    BackendNotSetUp,
    IllPosedProblemError,
    InvalidOptionError,
    UnknownSolverError,
)
from ofmpc.solvers import QPData, Status, get_backend, registry

#: Allowed |x - x_ref| and constraint violation per backend (one table for all tests).
#: Exact methods (DAQP, active set) to 1e-8; interior point (Clarabel, gaps 1e-8) 1e-6;
#: ProxQP (eps_abs 1e-9 + duality gap 1e-9) 1e-6; ADMM (OSQP, eps 1e-7) 1e-5.
TOL = {
    "daqp": 1e-8,
    "osqp": 1e-5,
    "proxsuite": 1e-6,
    "clarabel": 1e-6,
    "qpsolvers:daqp": 1e-8,
    "qpsolvers:osqp": 1e-5,
    "qpsolvers:proxqp": 1e-6,
    "qpsolvers:clarabel": 1e-6,
}

#: Documented outcomes of a solve whose constraints contradict each other: INFEASIBLE
#: only with a certificate the layer checked (OSQP, Clarabel).  DAQP gives none, so its
#: "infeasible" is INACCURATE (unverified); ProxSuite never reports infeasibility with its
#: tolerances at 1e-12 (and an unverified PRIMAL_INFEASIBLE would be INACCURATE);
#: qpsolvers only says "not found".
INFEASIBLE_STATUSES = {
    "daqp": {Status.INACCURATE},
    "osqp": {Status.INFEASIBLE},
    "clarabel": {Status.INFEASIBLE},
    "proxsuite": {Status.ITERATION_LIMIT, Status.INACCURATE},
}

#: The option that caps the iterations, where it is not ``max_iter``.
ITER_OPTION = {"qpsolvers:daqp": "iter_limit"}

_PACKAGE = {"daqp": "daqp", "osqp": "osqp", "proxsuite": "proxsuite", "clarabel": "clarabel"}


def _installed(name: str) -> bool:
    if name.startswith("qpsolvers:"):
        if importlib.util.find_spec("qpsolvers") is None:
            return False
        import qpsolvers

        return name.split(":", 1)[1] in qpsolvers.available_solvers
    return importlib.util.find_spec(_PACKAGE[name]) is not None


@pytest.fixture(params=[
    pytest.param(name, marks=pytest.mark.skipif(not _installed(name), reason=f"{name} missing"))
    for name in TOL
])
def qp_backend_name(request: pytest.FixtureRequest) -> str:
    """Every QP backend whose package is installed."""
    return str(request.param)


# -- problems and references ------------------------------------------------------------

def random_qp(seed: int, n: int = 4, m: int = 3, scale: float = 10.0,
              spread: float = 1.0) -> QPData:
    """A well-conditioned QP with two-sided, one-sided and infinite bounds.

    ``spread`` scales the finite bounds: at 1e3 none is active.
    """
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    H = M @ M.T + n * np.eye(n)
    C = rng.standard_normal((m, n))
    g = scale * rng.standard_normal(n)
    l = -spread * rng.uniform(0.5, 1.5, m)
    u = spread * rng.uniform(0.5, 1.5, m)
    lb = -spread * rng.uniform(0.2, 1.0, n)
    ub = spread * rng.uniform(0.2, 1.0, n)
    l[0], u[1 % m] = -np.inf, np.inf
    lb[min(2, n - 1)], ub[n - 1] = -np.inf, np.inf
    return QPData(H=H, g=g, C=C, l=l, u=u, lb=lb, ub=ub)


def reference_qp(H, g, C, l, u, lb, ub) -> np.ndarray:
    """The exact optimum by exhaustive search over active sets (small problems only)."""
    n = len(g)
    A = np.vstack([C, np.eye(n)])
    lo, hi = np.concatenate([l, lb]), np.concatenate([u, ub])
    rows = [i for i in range(len(lo)) if np.isfinite(lo[i]) or np.isfinite(hi[i])]
    best, best_cost = None, np.inf
    for sides in itertools.product((0, -1, 1), repeat=len(rows)):
        act = [(i, s) for i, s in zip(rows, sides, strict=True) if s]
        if len(act) > n or any(not np.isfinite(lo[i] if s < 0 else hi[i]) for i, s in act):
            continue
        E = A[[i for i, _ in act]].reshape(len(act), n)
        e = np.array([lo[i] if s < 0 else hi[i] for i, s in act])
        K = np.block([[H, E.T], [E, np.zeros((len(act), len(act)))]])
        try:
            x = np.linalg.solve(K, np.concatenate([-g, e]))[:n]
        except np.linalg.LinAlgError:
            continue
        Ax = A @ x
        if np.all(Ax >= lo - 1e-10) and np.all(Ax <= hi + 1e-10):
            cost = 0.5 * x @ H @ x + g @ x
            if cost < best_cost:
                best, best_cost = x, cost
    assert best is not None, "the test problem is infeasible"
    return best


def violation(qp: QPData, x: np.ndarray, l=None, u=None, lb=None, ub=None) -> float:
    l, u = (qp.l if l is None else l), (qp.u if u is None else u)
    lb, ub = (qp.lb if lb is None else lb), (qp.ub if ub is None else ub)
    Cx = qp.C @ x
    return float(max(np.max(l - Cx, initial=0), np.max(Cx - u, initial=0),
                     np.max(lb - x, initial=0), np.max(x - ub, initial=0)))


def infeasible_qp(n: int = 4) -> QPData:
    """Rows of C demanding z1 >= 1 and z1 <= -1."""
    base = random_qp(0, n=n)
    C = np.vstack([base.C, np.eye(1, n), np.eye(1, n)])
    l = np.concatenate([base.l, [1.0, -np.inf]])
    u = np.concatenate([base.u, [np.inf, -1.0]])
    return QPData(H=base.H, g=base.g, C=C, l=l, u=u, lb=base.lb * 10, ub=base.ub * 10)


def iter_option(name: str) -> str:
    return ITER_OPTION.get(name, "max_iter")


def set_up(name: str, qp: QPData, **options) -> object:
    backend = get_backend(name, **options)
    backend.setup(qp)
    return backend


# -- accuracy ---------------------------------------------------------------------------

def test_unconstrained_equals_linear_solve(qp_backend_name: str) -> None:
    tol = TOL[qp_backend_name]
    for seed in range(3):
        qp = random_qp(seed, n=6, m=4, spread=1e3, scale=1.0)
        sol = set_up(qp_backend_name, qp).solve(qp.g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        np.testing.assert_allclose(sol.x, np.linalg.solve(qp.H, -qp.g), atol=tol, rtol=0)
        assert sol.objective == pytest.approx(qp.objective(sol.x, qp.g), abs=1e-12)
        assert sol.solve_time > 0.0


def test_no_constraints_at_all(qp_backend_name: str) -> None:
    qp = random_qp(5, n=5, m=2, scale=1.0)
    inf = np.full(qp.n, np.inf)
    bare = QPData(H=qp.H, g=qp.g, C=np.zeros((0, qp.n)), l=np.zeros(0), u=np.zeros(0),
                  lb=-inf, ub=inf)
    sol = set_up(qp_backend_name, bare).solve(qp.g)
    assert sol.status is Status.OPTIMAL, sol.raw_status
    np.testing.assert_allclose(sol.x, np.linalg.solve(qp.H, -qp.g),
                               atol=TOL[qp_backend_name], rtol=0)


def test_active_constraints_equal_reference(qp_backend_name: str) -> None:
    tol = TOL[qp_backend_name]
    for seed in range(4):
        qp = random_qp(seed)
        ref = reference_qp(qp.H, qp.g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
        assert violation(qp, np.linalg.solve(qp.H, -qp.g)) > 0.1  # limits do bind
        sol = set_up(qp_backend_name, qp).solve(qp.g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        np.testing.assert_allclose(sol.x, ref, atol=tol, rtol=0)
        assert violation(qp, sol.x) <= tol
        assert sol.objective == pytest.approx(qp.objective(ref, qp.g), abs=10 * tol)


def test_asymmetric_hessian_is_symmetrised(qp_backend_name: str) -> None:
    qp = random_qp(7)
    skew = np.triu(np.ones((qp.n, qp.n)), 1)
    lopsided = QPData(H=qp.H + skew - skew.T, g=qp.g, C=qp.C, l=qp.l, u=qp.u,
                      lb=qp.lb, ub=qp.ub)
    ref = reference_qp(qp.H, qp.g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
    sol = set_up(qp_backend_name, lopsided).solve(qp.g)
    np.testing.assert_allclose(sol.x, ref, atol=TOL[qp_backend_name], rtol=0)


def _steps(qp: QPData, count: int, seed: int = 11):
    """Changing step vectors with the set-up's pattern of infinite entries."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        g = qp.g + 5.0 * rng.standard_normal(qp.n)
        shift = rng.uniform(-0.3, 0.3)
        widen = rng.uniform(0.5, 1.5)
        yield (g, qp.l * widen + shift, qp.u * widen + shift,
               qp.lb * widen + 0.5 * shift, qp.ub * widen + 0.5 * shift)


def test_updates_equal_fresh_setup(qp_backend_name: str) -> None:
    tol = TOL[qp_backend_name]
    qp = random_qp(3)
    reused = set_up(qp_backend_name, qp)
    for g, l, u, lb, ub in _steps(qp, 12):
        step_qp = QPData(H=qp.H, g=g, C=qp.C, l=l, u=u, lb=lb, ub=ub)
        updated = reused.solve(g, l, u, lb, ub)
        fresh = set_up(qp_backend_name, step_qp).solve(g)
        assert updated.status is Status.OPTIMAL and fresh.status is Status.OPTIMAL
        np.testing.assert_allclose(updated.x, fresh.x, atol=tol, rtol=0)
        np.testing.assert_allclose(updated.x, reference_qp(qp.H, g, qp.C, l, u, lb, ub),
                                   atol=tol, rtol=0)


def test_warm_start_does_not_change_the_answer(qp_backend_name: str) -> None:
    tol = TOL[qp_backend_name]
    qp = random_qp(4)
    backend = set_up(qp_backend_name, qp)
    previous = backend.solve(qp.g).x
    for g, l, u, lb, ub in _steps(qp, 5, seed=3):
        ref = reference_qp(qp.H, g, qp.C, l, u, lb, ub)
        for guess in (previous, np.zeros(qp.n), previous + 10.0, np.full(qp.n, np.nan)):
            sol = backend.solve(g, l, u, lb, ub, warm_start=guess)
            assert sol.status is Status.OPTIMAL, sol.raw_status
            np.testing.assert_allclose(sol.x, ref, atol=tol, rtol=0)
        previous = sol.x
    if backend.supports_warm_start:
        bad = backend.solve(qp.g, warm_start=np.zeros(qp.n + 1))
        assert bad.status is Status.ERROR and "warm_start" in bad.raw_status


# -- faults -----------------------------------------------------------------------------

def _assert_failed(sol, allowed) -> None:
    assert sol.status in allowed, (sol.status, sol.raw_status)
    assert sol.status is not Status.OPTIMAL
    assert np.isnan(sol.x).all()


def test_iteration_limit(qp_backend_name: str) -> None:
    qp = random_qp(1, n=6, m=5)
    backend = set_up(qp_backend_name, qp, **{iter_option(qp_backend_name): 1})
    # qpsolvers reports only "not found"; the native backends say why.
    allowed = ({Status.ERROR} if qp_backend_name.startswith("qpsolvers:")
               else {Status.ITERATION_LIMIT})
    for g, l, u, lb, ub in _steps(qp, 2):
        _assert_failed(backend.solve(g, l, u, lb, ub), allowed)


def _big_qp(n: int = 80) -> QPData:
    """Big enough for DAQP to look at its clock (it does so every few dozen iterations)."""
    rng = np.random.default_rng(0)
    M = rng.standard_normal((n, n))
    H = M @ M.T + n * np.eye(n)
    C = rng.standard_normal((2 * n, n))
    return QPData(H=H, g=100 * rng.standard_normal(n), C=C, l=np.full(2 * n, -0.1),
                  u=np.full(2 * n, 0.1), lb=np.full(n, -0.01), ub=np.full(n, 0.01))


def test_time_limit(qp_backend_name: str) -> None:
    backend = get_backend(qp_backend_name)
    if not backend.supports_time_limit:
        pytest.skip(f"{qp_backend_name} has no time limit (documented)")
    qp = _big_qp()
    backend.setup(qp)
    _assert_failed(backend.solve(-qp.g, time_limit=1e-9), {Status.TIME_LIMIT})
    after = backend.solve(qp.g)  # the per-call limit is undone, the failure forgotten
    assert after.status is Status.OPTIMAL, after.raw_status
    fresh = set_up(qp_backend_name, qp).solve(qp.g)
    np.testing.assert_allclose(after.x, fresh.x, atol=TOL[qp_backend_name], rtol=0)
    limited = set_up(qp_backend_name, qp, time_limit=1e-9)
    _assert_failed(limited.solve(-qp.g), {Status.TIME_LIMIT})


def test_infeasible_constraints(qp_backend_name: str) -> None:
    allowed = INFEASIBLE_STATUSES.get(qp_backend_name, {Status.ERROR})
    backend = set_up(qp_backend_name, infeasible_qp())
    _assert_failed(backend.solve(backend.qp.g), allowed)


@pytest.mark.parametrize("fault, message", [
    ("nan_g", "g"), ("inf_g", "g"), ("nan_l", "NaN"), ("l_gt_u", "l > u"), ("lb_gt_ub", "lb > ub"),
    ("short_g", "shape"),
])
def test_bad_step_data_is_refused_and_harmless(qp_backend_name: str, fault: str,
                                               message: str) -> None:
    qp = random_qp(2)
    backend = set_up(qp_backend_name, qp)
    g, l, u, lb, ub = qp.g.copy(), qp.l.copy(), qp.u.copy(), qp.lb.copy(), qp.ub.copy()
    if fault == "nan_g":
        g[1] = np.nan
    elif fault == "inf_g":
        g[0] = np.inf
    elif fault == "nan_l":
        l[1] = np.nan
    elif fault == "l_gt_u":
        l[2], u[2] = 1.0, -1.0
    elif fault == "lb_gt_ub":
        lb[0], ub[0] = 0.5, 0.4
    else:
        g = g[:-1]
    sol = backend.solve(-qp.g * 0.5 if fault == "l_gt_u" else g, l, u, lb, ub)
    _assert_failed(sol, {Status.ERROR})
    assert message in sol.raw_status
    # The refused data never reached the solver: the next step is answered correctly
    # (OSQP would otherwise have dropped the update and kept the old data).
    g2 = qp.g * 0.5
    ref = reference_qp(qp.H, g2, qp.C, qp.l, qp.u, qp.lb, qp.ub)
    np.testing.assert_allclose(backend.solve(g2).x, ref, atol=TOL[qp_backend_name], rtol=0)


# -- set-up, options, registry ----------------------------------------------------------

def test_indefinite_hessian_is_refused(qp_backend_name: str) -> None:
    qp = random_qp(0)
    H = qp.H - (np.linalg.eigvalsh(qp.H)[0] + 1e-3) * np.eye(qp.n)  # one eigenvalue -1e-3
    bad = QPData(H=H, g=qp.g, C=qp.C, l=qp.l, u=qp.u, lb=qp.lb, ub=qp.ub)
    backend = get_backend(qp_backend_name)
    with pytest.raises(IllPosedProblemError, match="not positive semidefinite"):
        backend.setup(bad)
    with pytest.raises(BackendNotSetUp):  # a failed set-up leaves it not set up
        backend.solve(qp.g)


def test_solve_before_setup(qp_backend_name: str) -> None:
    with pytest.raises(BackendNotSetUp, match="setup"):
        get_backend(qp_backend_name).solve(np.zeros(3))


def test_unknown_option_is_refused(qp_backend_name: str) -> None:
    if qp_backend_name.startswith("qpsolvers:"):
        # Documented: options go through to the solver unchecked, as qpsolvers does.
        # The solver's complaint comes back as an ERROR, never as an exception.
        backend = set_up(qp_backend_name, random_qp(0), no_such_option=1)
        sol = backend.solve(backend.qp.g)
        _assert_failed(sol, {Status.ERROR})
        assert sol.raw_status
        return
    with pytest.raises(InvalidOptionError, match="no_such_option"):
        get_backend(qp_backend_name, no_such_option=1)


def test_solutions_do_not_alias_solver_memory(qp_backend_name: str) -> None:
    qp = random_qp(1)
    backend = set_up(qp_backend_name, qp)
    first = backend.solve(qp.g)
    kept = first.x.copy()
    backend.solve(-qp.g)
    np.testing.assert_array_equal(first.x, kept)


def test_declared_capabilities(qp_backend_name: str) -> None:
    backend = get_backend(qp_backend_name)
    assert backend.handles_constraints
    assert backend.updates_in_place is (not qp_backend_name.startswith("qpsolvers:"))
    assert backend.extra


#: Backends that refuse a change of the set-up's pattern of infinite bounds, per change:
#: OSQP drops rows of C with both bounds infinite; Clarabel drops every infinite side.
PATTERN_REFUSED = {
    "row_gets_bound": {"osqp", "clarabel"},
    "side_gets_bound": {"clarabel"},
    "side_loses_bound": {"clarabel"},
}


@pytest.mark.parametrize("change", sorted(PATTERN_REFUSED))
def test_change_of_infinite_pattern(qp_backend_name: str, change: str) -> None:
    """Refused (ERROR, "set up again") where rows were dropped; otherwise solved right."""
    qp = random_qp(6)
    l, u = qp.l.copy(), qp.u.copy()
    l[2], u[2] = -np.inf, np.inf  # row 2 unbounded at set-up
    qp = QPData(H=qp.H, g=qp.g, C=qp.C, l=l, u=u, lb=qp.lb, ub=qp.ub)
    backend = set_up(qp_backend_name, qp)
    l, u = qp.l.copy(), qp.u.copy()
    if change == "row_gets_bound":
        l[2], u[2] = -0.2, 0.2
    elif change == "side_gets_bound":
        l[0] = -0.5  # was -inf
    else:
        u[0] = np.inf  # was finite
    sol = backend.solve(qp.g, l, u, qp.lb, qp.ub)
    if qp_backend_name in PATTERN_REFUSED[change]:
        _assert_failed(sol, {Status.ERROR})
        assert "set up again" in sol.raw_status
    else:
        assert sol.status is Status.OPTIMAL, sol.raw_status
        ref = reference_qp(qp.H, qp.g, qp.C, l, u, qp.lb, qp.ub)
        np.testing.assert_allclose(sol.x, ref, atol=TOL[qp_backend_name], rtol=0)


@pytest.mark.skipif(not _installed("clarabel"), reason="clarabel missing")
def test_clarabel_treats_huge_bounds_as_infinite() -> None:
    qp = random_qp(8)
    huge = QPData(H=qp.H, g=qp.g, C=qp.C, l=np.where(np.isinf(qp.l), -1e20, qp.l),
                  u=np.where(np.isinf(qp.u), 1e19, qp.u), lb=qp.lb, ub=qp.ub)
    sol = set_up("clarabel", huge).solve(qp.g)
    assert sol.status is Status.OPTIMAL, sol.raw_status
    ref = reference_qp(qp.H, qp.g, qp.C, qp.l, qp.u, qp.lb, qp.ub)
    np.testing.assert_allclose(sol.x, ref, atol=TOL["clarabel"], rtol=0)


def test_unknown_solver_lists_installed() -> None:
    installed = registry.available_backends(include_qpsolvers=True)
    with pytest.raises(UnknownSolverError, match="installed") as info:
        get_backend("nonexistent")
    for name in installed:
        assert name in str(info.value)


@pytest.mark.skipif(not _installed("qpsolvers:daqp"), reason="qpsolvers missing")
def test_unknown_qpsolvers_solver_lists_installed() -> None:
    import qpsolvers

    with pytest.raises(UnknownSolverError) as info:
        get_backend("qpsolvers:nonexistent")
    for name in qpsolvers.available_solvers:
        assert name in str(info.value)


@pytest.mark.parametrize("name, package, extra", [
    ("daqp", "daqp", "daqp"), ("osqp", "osqp", "osqp"), ("proxsuite", "proxsuite", "proxsuite"),
    ("clarabel", "clarabel", "clarabel"), ("qpsolvers:daqp", "qpsolvers", "qpsolvers"),
])
def test_missing_package_gives_install_command(monkeypatch: pytest.MonkeyPatch, name: str,
                                               package: str, extra: str) -> None:
    real = registry._installed
    monkeypatch.setattr(registry, "_installed", lambda pkg: pkg != package and real(pkg))
    with pytest.raises(BackendNotAvailable, match=rf'pip install "ofmpc\[{extra}\]"'):
        get_backend(name)
