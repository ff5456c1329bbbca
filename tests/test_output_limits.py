"""Output limits that behave: the mismatched servo, dead times, the documented penalty,
hard limits with the relaxation ladder, and the optimality check of every QP plan."""

from __future__ import annotations

import control
import numpy as np
import pytest

import ofmpc
from ofmpc import MPC, Limits, Status, simulate
from ofmpc.solvers import Backend, available_backends, get_backend

NATIVE = [b for b in ("daqp", "clarabel", "osqp", "proxsuite") if b in available_backends()]
needs_daqp = pytest.mark.skipif("daqp" not in available_backends(), reason="needs daqp")

SERVO = ofmpc.ARXModel.from_control(control.tf([10], [0.1, 1, 0]), dt=0.01)
#: the plant: gain 10 % higher, time constant 20 % longer than the model
SERVO_PLANT = control.tf([11], [0.12, 1, 0])
#: measured max y (set point 1, soft y_max 1.02): 1.0721 for DAQP, Clarabel and ProxSuite
#: (the same plans: each is refined to the exact optimum); OSQP 1.0719 (it stops at its
#: iteration limit on 9 steps: their last iterates are rejected, the fallback moves).
#: Without y_max (rate and amplitude limits only) the loop overshoots to 1.140; with one
#: slack over the horizon and all rows it was a +-1.4 limit cycle.
OVERSHOOT: dict[str, float] = {}


def servo(solver: str, **limits) -> MPC:
    lim = Limits(u_min=-12, u_max=12, du_min=-2, du_max=2, y_max=1.02, **limits)
    return MPC(SERVO, N=30, Nu=10, Qy=1.0, Qu=0.05, limits=lim, solver="qr", qp_solver=solver)


@pytest.mark.parametrize("solver", NATIVE)
def test_the_mismatched_servo_settles_under_a_soft_limit_near_its_set_point(solver):
    traj = simulate(servo(solver), SERVO_PLANT, 500, reference=1.0)
    y = traj.y_true[:, 0]
    assert np.abs(y[-100:] - 1.0).max() < 1e-9  # settled, no limit cycle, no offset
    assert y.max() <= OVERSHOOT.get(solver, 1.075)
    rate = Limits(u_min=-12, u_max=12, du_min=-2, du_max=2)  # the same loop, no y_max
    free = MPC(SERVO, N=30, Nu=10, Qy=1.0, Qu=0.05, limits=rate, qp_solver=solver)
    assert simulate(free, SERVO_PLANT, 500, reference=1.0).y_true.max() > 1.13


@needs_daqp
def test_the_servo_rows_start_after_the_relative_degree():
    """The ZOH servo (relative degree 2) starts as t^2: y_{k+1} is left out of the QP."""
    mpc = servo("daqp")
    assert mpc.problem.f_idx.min() == 1
    assert servo("daqp", y_from=1).problem.f_idx.min() == 0
    # a dead time of 3 samples: its rows are left out whatever y_from says
    delayed = ofmpc.ARXModel(a=[-0.5], b=[0, 0, 0, 1.0], dt=0.1)
    lim = Limits(y_max=1.0, y_from=1)
    assert MPC(delayed, N=8, limits=lim, solver="daqp").problem.f_idx.min() == 3


def _two_by_two():
    num = [[[1.0], [0.5]], [[0.3], [1.0]]]
    den = [[[1.0, 1.0], [2.0, 1.0]], [[1.0, 1.0], [1.5, 1.0]]]
    model = ofmpc.ARXModel.from_control(control.tf(num, den), dt=0.1, delay=[[2, 0], [0, 3]])
    plant_num = [[[1.1], [0.5]], [[0.3], [0.9]]]
    plant = ofmpc.ARXModel.from_control(control.tf(plant_num, den), dt=0.1,
                                        delay=[[2, 0], [0, 3]])
    return model, plant


#: OSQP's ADMM is slow on the slack rows of active output limits.  At its default 10000
#: iterations this loop once had 50 of 300 steps fall back (|e| 8.5e-8 after 300 steps, a
#: strict xfail), and 8 on an AMD EPYC, where it settled; each was OSQP's point (or last
#: iterate) off its active rows by more than the check's 1e-6, which the check's wider
#: guesses (refine._LOOSER) now verify: 1 step falls back (a last iterate 2.2 off), at
#: 10000 as at 40000.  The README says so.
OSQP_FOR_OUTPUT_LIMITS = {"max_iter": 40000}


@pytest.mark.parametrize("solver, options", [(b, {}) for b in NATIVE] + (
    [("osqp", OSQP_FOR_OUTPUT_LIMITS)] if "osqp" in NATIVE else []))
def test_a_two_by_two_plant_with_dead_times_settles_under_output_limits(solver, options):
    model, plant = _two_by_two()
    lim = Limits(du_min=-0.5, du_max=0.5, u_min=-3, u_max=3, y_max=[1.05, 0.55])
    mpc = MPC(model, N=25, Nu=5, Qu=0.3, limits=lim, solver=solver, solver_options=options)
    traj = simulate(mpc, plant, 300, reference=[1.0, 0.5])
    assert np.abs(traj.e[-50:]).max() < 1e-8
    assert np.all(traj.y_true.max(axis=0) <= [1.05 + 0.02, 0.55 + 0.02])
    assert np.all(traj.u <= 3.0) and np.all(np.abs(np.diff(traj.u, axis=0)) <= 0.5 + 1e-12)


def _documented_plan(mpc: MPC, info) -> tuple[np.ndarray, np.ndarray]:
    """The plan and slacks of the documented objective, built here from the predictor and
    the weights (not the controller's QP): J = ||Qy(f + G v - w)||^2 + ||Qu v||^2 +
    sum(soft_weight s + s^2), rows y_hat <= y_max + s on the steps the QP limits."""
    from ofmpc.testing._limits import limited_rows

    qpsolvers = pytest.importorskip("qpsolvers")
    P, pred = mpc.problem, mpc.predictor
    lim = P.limits
    f = pred.M @ info.history
    rows = P.rows
    L = np.vstack([P.Qy_bar @ pred.G[rows], P.Qu_bar])
    r = np.concatenate([P.Qy_bar @ (np.tile(info.reference, pred.N) - f)[rows],
                        np.zeros(P.Qu_bar.shape[0])])
    idx = np.flatnonzero(limited_rows(mpc).ravel())
    nv, ns = P.nv, idx.size
    H = np.zeros((nv + ns, nv + ns))
    H[:nv, :nv] = 2 * L.T @ L
    H[nv:, nv:] = 2 * np.eye(ns)
    q = np.concatenate([-2 * L.T @ r, np.full(ns, lim.soft_weight)])
    G = np.hstack([pred.G[idx], -np.eye(ns)])
    h = np.tile(lim.y_max, pred.N)[idx] - f[idx]
    lb = np.concatenate([np.full(nv, -np.inf), np.zeros(ns)])
    x = qpsolvers.solve_qp(H, q, G, h, lb=lb, solver="daqp")
    return x[:nv], x[nv:]


@needs_daqp
def test_the_penalty_is_the_documented_one():
    """At rest on y_max = 1.05 with Qy = 30, w = 3 and a low soft_weight, violating the
    limit pays: the plan and its slacks are those of the documented objective, and
    StepInfo.cost is its value."""
    model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    mpc = MPC(model, N=10, Qy=30.0, Qu=0.1, limits=Limits(y_max=1.05, soft_weight=10.0),
              solver="daqp")
    mpc.reset(y=[1.05], u=[1.05 / model.dcgain()[0, 0]])
    mpc.step(1.05, 3.0)
    info = mpc.last
    v, s = _documented_plan(mpc, info)
    assert info.path == "qp" and s.max() > 0.1  # the limit is violated on purpose
    np.testing.assert_allclose(info.plan.ravel(), v, rtol=1e-7, atol=1e-9)
    slack = info.slack.ravel()[mpc.problem.slack_rows]
    np.testing.assert_allclose(slack, s, rtol=1e-7, atol=1e-9)
    L_v = mpc.problem.A_v @ v
    r = info.cost - float(s @ s + 10.0 * s.sum())
    b = mpc.problem.rhs(mpc.predictor.M @ info.history, info.reference)
    assert r == pytest.approx(float((L_v - b) @ (L_v - b)), rel=1e-9)


@needs_daqp
def test_hard_output_limits_hold_and_relax_only_when_they_cannot():
    model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    lim = Limits(du_min=-0.5, du_max=0.5, y_max=1.05, y_hard=True, y_from=1)
    mpc = MPC(model, N=10, Qu=0.1, limits=lim, solver="daqp")
    traj = simulate(mpc, model, 100, reference=1.0)
    assert traj.y_true.max() <= 1.05 + 1e-9  # nominal: held exactly
    rungs = {mpc.last.rung}
    # an output disturbance puts y beyond reach: the hard rows are infeasible, the ladder
    # softens them, and the loop goes on with verified plans
    mpc.reset()
    d = np.zeros((100, 1))
    d[30:] = 0.3
    for k in range(100):
        y = traj.y_true[min(k, 29), 0] + d[k, 0] if k >= 30 else traj.y_true[k, 0]
        mpc.step(y, 1.0)
        rungs.add(mpc.last.rung)
        if k >= 30:
            assert mpc.last.path in ("qp", "fast") and mpc.last.status is Status.OPTIMAL
    assert {"configured", "softened"} <= rungs


class Suboptimal(Backend):
    """A real DAQP solve, then a feasible but suboptimal point: halfway to zero."""

    name = "suboptimal"

    def _setup(self, qp):
        self.inner = get_backend("daqp")
        self.inner.setup(qp)

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit):
        sol = self.inner.solve(g, l, u, lb, ub)
        return type(sol)(x=0.5 * sol.x, status=sol.status, raw_status=sol.raw_status)


@needs_daqp
def test_a_feasible_suboptimal_plan_is_caught_by_the_optimality_check():
    model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    lim = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6)
    mpc = MPC(model, N=10, limits=lim, solver=Suboptimal(), fast_path=False)
    u = mpc.step(0.0, 1.0)
    assert mpc.last.path == "fallback" and mpc.last.status is Status.INACCURATE
    assert "optimality check" in mpc.last.raw_status and abs(u[0]) <= 0.08
    # a chain: the next backend gives the verified plan
    chain = MPC(model, N=10, limits=lim, solver=(Suboptimal(), "daqp"), fast_path=False)
    ref = MPC(model, N=10, limits=lim, solver="daqp", fast_path=False)
    np.testing.assert_array_equal(chain.step(0.0, 1.0), ref.step(0.0, 1.0))
    assert chain.last.backend == "daqp" and chain.last.path == "qp"


@pytest.mark.parametrize("solver", NATIVE)
def test_applied_moves_meet_the_hard_limits_exactly(solver):
    """Projection after verification: no violation at all of du, and of u at most the
    rounding of u_{k-1} + du_k."""
    model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    lim = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6)
    mpc = MPC(model, N=10, limits=lim, solver=solver)
    plant = ofmpc.plants.as_plant(control.tf([1.1], [1.0, 2.2, 1.0]), 0.1)
    plant.reset(np.zeros(1))
    du, u, u_prev = [], [], np.zeros(1)
    for k in range(1500):
        uk = mpc.step(plant.output(), 2.0 if (k // 150) % 2 else -1.0)
        assert np.array_equal(uk, u_prev + mpc.last.du)  # eq. (32), bit for bit
        du.append(mpc.last.du[0])
        u.append(uk[0])
        u_prev = uk
        plant.advance(uk)
    du, u = np.array(du), np.array(u)
    assert np.sum(np.abs(du) == 0.08) > 20  # the rate limit was active
    assert du.max() <= 0.08 and du.min() >= -0.08  # exactly
    assert u.max() <= 1.6 * (1 + 1e-15) and u.min() >= -0.2 * (1 + 1e-15)  # to rounding


def test_limits_are_checked_when_they_are_made():
    with pytest.raises(ofmpc.exceptions.InfeasibleLimitsError,
                       match=r"^limits: u_min > u_max for channel 0 \(2\.0 > 1\.0\)"):
        Limits(u_min=2, u_max=1)
    with pytest.raises(ofmpc.exceptions.ConfigurationError, match=r"^limits\.y_from"):
        Limits(y_max=1.0, y_from=0).resolve(1, 1)
    with pytest.raises(ofmpc.exceptions.ConfigurationError, match=r"^limits\.y_hard"):
        Limits(y_max=1.0, y_hard=[True]).resolve(1, 2)


@needs_daqp
def test_review_warns_of_a_limit_in_the_transient_and_of_an_inexact_soft_weight():
    r = servo("daqp").review(1.0)
    assert r["output_limits_transient"].severity == "warning"
    bound = r["soft_weight"].value
    assert r["soft_weight"].severity == "info" and 0.0 < bound < 1e4
    # below the bound the penalty is not exact: the loop violates the limit more
    low = servo("daqp", soft_weight=0.1 * bound)
    assert low.review(1.0)["soft_weight"].severity == "warning"
    y_low = simulate(low, SERVO, 300, reference=1.0).y_true.max()
    y_exact = simulate(servo("daqp"), SERVO, 300, reference=1.0).y_true.max()
    assert y_low > y_exact + 1e-3
    clear = MPC(SERVO, N=30, Nu=10, Qu=0.05, limits=Limits(y_max=3.0), solver="daqp")
    assert clear.review(1.0)["output_limits_transient"].severity == "info"
