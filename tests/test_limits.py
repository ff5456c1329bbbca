"""Limits, QP backends behind the controller, the fast path, verification and fallback."""

import control
import numpy as np
import pytest

import ofmpc
from ofmpc import MPC, Limits, signals, simulate
from ofmpc.exceptions import BackendNotAvailable, InfeasibleLimitsError
from ofmpc.solvers import Backend, Solution, Status, available_backends, get_backend
from ofmpc.testing import oracle, tolerance_for

from .conftest import random_stable_arx

QP_BACKENDS = [
    "daqp",
    "osqp",
    "proxsuite",
    "clarabel",
    "qpsolvers:daqp",
    "qpsolvers:proxqp",
    "qpsolvers:clarabel",
    "qpsolvers:osqp",
]
#: Closed-loop agreement with the exact reference (native DAQP, an active-set method):
#: Backends that solve the degenerate soft-output-limit steps reliably (see README):
#: OSQP and ProxSuite hit their iteration limits there at tight tolerances.
SOFT_RELIABLE = ["daqp", "clarabel", "proxsuite", "osqp", "qpsolvers:daqp"]
#: The accepted first move of every backend is within this of the exact optimum: the
#: optimality check refines each plan on its active set (issue 10's goal: 1e-8).
ACCEPTED_MOVE_TOL = 1e-8
#: Fallbacks measured on 600 soft-limited lockstep steps (test below): osqp 114 (42 before
#: the check cached active-set maps: OSQP sits at its iteration limit on these steps, and
#: its outcome there flips with perturbations of 1e-9 in the reference's warm start; in
#: OSQP's own closed loop the counts are 57 with the maps and 63 without), proxsuite 1.
SOFT_FALLBACKS = {"osqp": 150, "proxsuite": 3}
PLANT = control.tf([1.1], [1.0, 2.2, 1.0])


def installed(name: str) -> bool:
    return name in available_backends(include_qpsolvers=True)


def backend_param(name):
    return pytest.param(
        name, marks=pytest.mark.skipif(not installed(name), reason=f"{name} not installed")
    )


BACKENDS = [backend_param(b) for b in QP_BACKENDS]
needs_daqp = pytest.mark.skipif(not installed("daqp"), reason="daqp not installed")


def paper_limits(**kw):
    base = dict(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6)
    base.update(kw)
    return Limits(**base)


def reference_and_disturbance():
    return (
        signals.steps([1.0, 15.0, 30.0, 45.0], [1.0, 1.5, 0.2, 1.2]),
        signals.steps([8.0, 38.0], [0.3, -0.2]),
    )


@pytest.mark.parametrize("backend", BACKENDS)
def test_inactive_limits_give_the_qr_plan(paper_model, backend):
    wide = Limits(du_min=-1e6, du_max=1e6, u_min=-1e6, u_max=1e6)
    qp = MPC(paper_model, N=10, limits=wide, solver=backend, fast_path=False)
    qr = MPC(paper_model, N=10)
    rng = np.random.default_rng(0)
    for _ in range(30):
        y, w = rng.normal(size=1), rng.normal(size=1)
        qp.step(y, w)
        qr.step(y, w)
        assert qp.last.path == "qp"
        tol = tolerance_for(backend)  # the one table: accepted plans are exact
        np.testing.assert_allclose(qp.last.plan, qr.last.plan, atol=tol.plan_allowed(1.0))


def _lockstep(model, lim, backend, steps=2000):
    """The reference (DAQP, exact active set) drives the plant; the tested backend solves
    the same QP every step from the same history.  Returns (move dev, cost dev, failures,
    steps with an active limit)."""
    ref_mpc = MPC(model, N=10, limits=lim, solver="daqp", fast_path=False)
    test_mpc = MPC(model, N=10, limits=lim, solver=backend, fast_path=False)
    plant = ofmpc.plants.as_plant(PLANT, 0.1)
    plant.reset(np.zeros(1))
    w_sig, d_sig = reference_and_disturbance()
    move, cost, failures, active = 0.0, 0.0, 0, 0
    for k in range(steps):
        t = 0.1 * (k % 600)
        y = plant.output()
        u_ref = ref_mpc.step(y, w_sig(t))
        assert ref_mpc.last.path == "qp", ref_mpc.last.raw_status
        test_mpc.step(y, w_sig(t))
        if test_mpc.last.path == "qp":
            move = max(move, float(np.max(np.abs(test_mpc.last.du - ref_mpc.last.du))))
            rel = abs(test_mpc.last.cost - ref_mpc.last.cost) / max(1.0, ref_mpc.last.cost)
            cost = max(cost, rel)
        else:
            failures += 1
        assert np.all(np.abs(test_mpc.last.du) <= 0.08 + 1e-6)  # fallback or not
        active += bool(np.any(np.abs(ref_mpc.last.plan) >= 0.08 - 1e-9))
        test_mpc.restore(ref_mpc.state())  # same history next step, only the solve differs
        plant.advance(u_ref + d_sig(t))
    return move, cost, failures, active


@needs_daqp
@pytest.mark.parametrize("backend", BACKENDS)
def test_active_limits_closed_loop_agree_with_reference(paper_model, backend):
    move, cost, failures, active = _lockstep(paper_model, paper_limits(), backend)
    assert active > 100  # the limits really were active part of the time
    assert failures == 0
    # every accepted plan is the exact optimum: refined on its active set (refine.py)
    assert move <= ACCEPTED_MOVE_TOL and cost <= 1e-9, (move, cost)


@needs_daqp
@pytest.mark.parametrize("backend", [backend_param(b) for b in SOFT_RELIABLE])
def test_soft_output_limit_closed_loop_agree_with_reference(paper_model, backend):
    move, cost, failures, _ = _lockstep(paper_model, paper_limits(y_max=1.3), backend, 600)
    # OSQP stops at its iteration limit on some of these soft-limited steps (its ADMM
    # converges slowly on the degenerate slack rows) and the check refuses the last
    # iterate of 7 in 10 of them; honest failures, each a fallback
    assert failures <= SOFT_FALLBACKS.get(backend, 0), failures
    assert move <= ACCEPTED_MOVE_TOL and cost <= 1e-9, (move, cost)


@pytest.mark.parametrize(
    "backend",
    [
        pytest.param(
            "qr",
            marks=pytest.mark.skipif(
                ofmpc.solvers.default_qp_backend() is None, reason="no QP backend installed"
            ),
        )
    ]
    + BACKENDS,
)
def test_hard_limits_hold_and_tracking_is_offset_free(paper_model, backend):
    lim = paper_limits()
    mpc = MPC(paper_model, N=10, limits=lim, solver=backend)
    w_sig, d_sig = reference_and_disturbance()
    tr = simulate(mpc, PLANT, 3000, reference=w_sig, input_disturbance=d_sig)
    tol = 1e-6
    assert np.all(tr.u <= 1.6 + tol) and np.all(tr.u >= -0.2 - tol)
    assert np.all(np.abs(tr.du) <= 0.08 + tol)
    assert set(tr.path) <= {"fast", "qp"}
    assert np.mean(tr.path == "fast") > 0.3  # the fast path takes most calm steps
    assert np.any(tr.path == "qp")
    # the limits allow the steady state of every phase: no offset at the end of each
    for t_end in (15.0, 30.0, 45.0, 60.0):
        k = int(round(t_end / 0.1)) - 1
        assert abs(tr.e[k, 0]) < 1e-6


@needs_daqp
def test_fast_path_plan_equals_qp_optimum(paper_model):
    lim = paper_limits()
    fast = MPC(paper_model, N=10, limits=lim, solver="daqp")
    full = MPC(paper_model, N=10, limits=lim, solver="daqp", fast_path=False)
    w_sig, d_sig = reference_and_disturbance()
    tr = simulate(fast, PLANT, 600, reference=w_sig, input_disturbance=d_sig)
    tr2 = simulate(full, PLANT, 600, reference=w_sig, input_disturbance=d_sig)
    np.testing.assert_allclose(tr.u, tr2.u, atol=1e-9)
    assert np.mean(tr.path == "fast") > 0.3 and np.all(tr2.path == "qp")


@needs_daqp
def test_soft_output_limit_met_when_feasible(paper_model):
    # y_from=1: every row the moves reach is limited: held to the plant's mismatch
    mpc = MPC(paper_model, N=10, Qu=0.1, limits=Limits(y_max=1.05, y_from=1), solver="daqp")
    tr = simulate(mpc, PLANT, 300, reference=signals.step(1.0, 1.0))
    assert tr.y_true.max() <= 1.05 + 1e-3  # unconstrained overshoots; here it is held
    # automatic rows: y_{k+1} of this relative-degree-2 plant is left out, so the limit
    # holds from the next sample on; the excess is within what one move changes y_{k+1}
    mpc = MPC(paper_model, N=10, Qu=0.1, limits=Limits(y_max=1.05), solver="daqp")
    assert mpc.problem.f_idx.min() == 1  # rows from y_{k+2}
    tr = simulate(mpc, PLANT, 300, reference=signals.step(1.0, 1.0))
    one_move = abs(mpc.predictor.G[0, 0]) * np.abs(tr.du).max()
    assert 1.05 < tr.y_true.max() <= 1.05 + 1e-3 + one_move
    free = simulate(MPC(paper_model, N=10, Qu=0.1), PLANT, 300, reference=signals.step(1.0, 1.0))
    assert free.y_true.max() > 1.05
    # an unreachable soft limit never makes the QP infeasible
    mpc = MPC(paper_model, N=10, limits=Limits(y_max=0.5, du_min=-0.05, du_max=0.05), solver="daqp")
    tr = simulate(mpc, PLANT, 300, reference=1.0, output_disturbance=signals.step(5.0, 0.8))
    assert set(tr.path) <= {"fast", "qp"} and np.all(np.isfinite(tr.u))
    assert np.all(tr.status == "optimal")


@pytest.mark.parametrize("backend", BACKENDS)
def test_setup_once_equals_fresh_setup_every_step(backend):
    rng = np.random.default_rng(5)
    model = random_stable_arx(rng, 2, 2, 3, radius=0.8)
    lim = Limits(du_min=-0.2, du_max=0.2, u_min=-1.0, u_max=1.0)
    mpc = MPC(model, N=12, Nu=4, limits=lim, solver=backend, fast_path=False)
    for k in range(40):
        y = rng.normal(size=2)
        mpc.step(y, [1.0, -1.0] if k < 20 else [-2.0, 2.0])
        P = mpc.problem
        fresh = get_backend(backend, **dict(mpc.qp.options))
        fresh.setup(P.qp_data())
        # this step's QP formed the long way (not the controller's folded workspace)
        h = mpc.last.history
        g, lo, hi = oracle.qp_vectors(P, h, mpc.last.reference, h[mpc.predictor.input_slice])
        sol = fresh.solve(g, lo, hi, P.lb, P.ub)
        # the controller applies the plan refined on the solver's active set (refine.py)
        verdict = mpc._rungs[0].check.refine(sol.x, g, lo, hi)
        assert verdict.ok, verdict
        np.testing.assert_allclose(mpc.last.z, verdict.z, atol=1e-9)


class Ignoring(Backend):
    """A real DAQP backend that drops every constraint row (a planted fault)."""

    name = "ignoring"
    default_options: dict = {}

    def _setup(self, qp):
        self.inner = get_backend("daqp")
        inf = np.full(qp.n, np.inf)
        self.inner.setup(
            ofmpc.solvers.QPData(
                H=qp.H, g=qp.g, C=np.zeros((0, qp.n)), l=np.zeros(0), u=np.zeros(0), lb=-inf, ub=inf
            )
        )

    def _solve(self, g, l, u, lb, ub, b, warm_start, time_limit):
        return self.inner.solve(g)


class Failing(Backend):
    """A real DAQP backend whose every ``period``-th solve reports an iteration limit."""

    name = "failing"
    default_options = {"period": 3, "nan": False}

    def _setup(self, qp):
        self.inner = get_backend("daqp")
        self.inner.setup(qp)
        self.calls = 0

    def _solve(self, g, l, u, lb, ub, b, warm_start, time_limit):
        self.calls += 1
        sol = self.inner.solve(g, l, u, lb, ub, warm_start=warm_start)
        if self.calls % self.options["period"]:
            return sol
        x = np.full_like(sol.x, np.nan) if self.options["nan"] else sol.x
        status = Status.OPTIMAL if self.options["nan"] else Status.ITERATION_LIMIT
        return Solution(x=x, status=status, raw_status="injected", iterations=1)


@needs_daqp
def test_verification_rejects_a_plan_that_violates_limits(paper_model):
    mpc = MPC(paper_model, N=10, limits=paper_limits(), solver=Ignoring(), fast_path=False)
    u = mpc.step(0.0, 1.0)
    assert mpc.last.status is Status.INACCURATE and "optimality check" in mpc.last.raw_status
    assert mpc.last.path == "fallback"
    assert abs(u[0]) <= 0.08  # the fallback is clipped to the hard limits


@needs_daqp
@pytest.mark.parametrize("nan", [False, True])
def test_fallback_is_the_shifted_previous_plan_clipped(paper_model, nan):
    lim = paper_limits()
    mpc = MPC(paper_model, N=10, limits=lim, solver=Failing(period=3, nan=nan), fast_path=False)
    y, fallbacks = 0.0, 0
    for _ in range(60):
        prev = None if mpc.last is None else mpc.last.plan.copy()
        u = mpc.step(y, 1.0)
        assert np.all(np.isfinite(u))
        if mpc.last.path == "fallback":
            fallbacks += 1
            expected = np.clip(prev[1, 0], -0.08, 0.08)
            assert mpc.last.du[0] == pytest.approx(expected)
            assert mpc.last.status is (Status.INACCURATE if nan else Status.ITERATION_LIMIT)
        y = 0.9 * y + 0.05 * u[0]
    assert mpc.qp.calls == 60 and fallbacks == 20  # every third solve was failed


@needs_daqp
def test_first_step_fallback_without_plan_holds(paper_model):
    mpc = MPC(paper_model, N=10, limits=paper_limits(), solver=Failing(period=1))
    u = mpc.step(0.0, 1.0)
    assert mpc.last.path == "fallback" and u[0] == 0.0


@needs_daqp
def test_recovery_moves_toward_the_range_at_the_rate_limit(paper_model):
    mpc = MPC(paper_model, N=10, limits=paper_limits(), solver="daqp")
    mpc.reset(y=[2.5], u=[2.0])  # u_{k-1} = 2.0 > u_max = 1.6, du_max = 0.08
    us = [mpc.step(2.5, 1.0)[0] for _ in range(3)]
    assert mpc.last.path == "recovery" and mpc.last.status is Status.INFEASIBLE
    np.testing.assert_allclose(us, [1.92, 1.84, 1.76])
    for _ in range(10):
        mpc.step(2.0, 1.0)
    assert mpc.last.path in ("fast", "qp") and mpc.u_prev[0] <= 1.6 + 1e-9


@needs_daqp
def test_u_applied_prevents_windup(paper_model):
    """The actuator saturates at 0.6 below the controller's range: with feedback of what
    was applied, the controller's u follows the actuator instead of winding up."""
    mpc = MPC(paper_model, N=10, limits=paper_limits(), solver="daqp")
    plant = ofmpc.plants.as_plant(paper_model, 0.1)
    plant.reset(np.zeros(1))
    applied = np.zeros(1)
    for k in range(400):
        u = mpc.step(plant.output(), 1.0, u_applied=applied if k else None)
        applied = np.minimum(u, 0.6)
        plant.advance(applied)
        assert u[0] <= 0.6 + 0.08 + 1e-9  # at most one move beyond what was applied
    assert mpc.u_prev[0] <= 0.68 + 1e-9


@pytest.mark.skipif("osqp" not in ofmpc.solvers.known_backends(), reason="no osqp backend")
def test_missing_backend_names_the_pip_extra(monkeypatch, paper_model):
    from ofmpc.solvers import registry

    monkeypatch.setattr(registry, "_installed", lambda package: package is None)
    with pytest.raises(BackendNotAvailable, match=r'pip install "ofmpc\[osqp\]"'):
        MPC(paper_model, N=10, limits=paper_limits(), solver="osqp")
    with pytest.raises(BackendNotAvailable, match=r"pip install"):
        MPC(paper_model, N=10, limits=paper_limits())  # qr + limits needs a QP backend


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"du_min": 1.0, "du_max": 0.5}, "du_min > du_max"),
        ({"u_min": [0.0, 1.0]}, "u_min"),
        ({"du_min": 0.1}, "du_min <= 0"),
        ({"y_min": np.nan}, "y_min"),
        ({"soft_weight": -1.0}, "soft_weight"),
    ],
)
def test_bad_limits(paper_model, kw, match):
    with pytest.raises((InfeasibleLimitsError, ValueError), match=match):
        MPC(paper_model, N=10, limits=Limits(**kw))
