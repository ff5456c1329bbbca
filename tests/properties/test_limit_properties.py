"""Properties with limits: they need a QP backend (skipped until one is available).

Backends listed in ``conftest.FALLS_BACK`` are known to fail some solves; for them the
failed steps are skipped and counted (every solved step is still checked), and hard
limits are checked at every step, fallback steps included.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given, target
from hypothesis import strategies as st

from ofmpc import simulate
from ofmpc.testing import invariants as inv
from ofmpc.testing import steady_state_allowed
from ofmpc.testing import strategies as sts

from .conftest import (
    FALLS_BACK,
    NATIVE_QP,
    QP_SOLVERS,
    WARM_STARTED,
    examples,
    needs_qp,
    offset_free_with_limits,
    solver,
)

pytestmark = needs_qp
native = st.sampled_from(NATIVE_QP or ["none"])
ALL_LIMITS = ("du", "u", "y")


def _active(report) -> None:
    event(f"limits active: {'yes' if report.active_steps > 0 else 'no'}")
    target(float(report.active_steps), label="active steps")
    if report.fallback_steps:
        event("some steps fell back")


def _limits_hold(s, backend):
    """Hard limits at every step, soft ones whenever they can be met; and in a loop that
    stays bounded, every step solved (fallback only for the FALLS_BACK backends).

    A constrained finite-horizon MPC is not guaranteed stable: short horizons with active
    limits can diverge (test_regressions.py has one), and there the solver's failures at
    1e15 are no backend's fault."""
    mpc = s.mpc(solver=solver(backend))
    report = inv.assert_limits_respected(mpc, s.plant, s.steps, allow_fallback=True, **s.signals)
    _active(report)
    traj = report.trajectory
    bounded = bool(np.abs(traj.y).max() < 1e3 and np.abs(traj.u).max() < 1e3)
    event("loop bounded" if bounded else "loop diverged")
    if bounded and report.fallback_steps and backend not in FALLS_BACK:
        inv.assert_limits_respected(s.mpc(solver=solver(backend)), s.plant, s.steps, **s.signals)


@examples(15)
@given(sts.scenarios(limits=ALL_LIMITS), native)
def test_hard_limits_always_soft_limits_whenever_feasible(s, backend):
    _limits_hold(s, backend)


@examples(8)
@given(sts.scenarios(ny=2, nu=3, max_order=2, limits=ALL_LIMITS), native)
def test_limits_over_actuated(s, backend):
    _limits_hold(s, backend)


@examples(8)
@given(sts.scenarios(max_delay=2, max_order=2, limits=ALL_LIMITS), native)
def test_limits_with_dead_time(s, backend):
    _limits_hold(s, backend)


@examples(8)
@given(sts.scenarios(limits=("du", "u"), form="positional", mismatch=False), native)
def test_limits_positional_form(s, backend):
    _limits_hold(s, backend)


@examples(15)
@given(sts.scenarios(limits=("du", "u"), settle=0.2), native)
def test_offset_free_whenever_the_limits_allow_the_steady_state(s, backend):
    """With a horizon that sees the step responses settle (to 20 %) and hard limits.  A
    shorter horizon can see an input act the wrong way and, with the other inputs
    saturated, lock the loop at an offset; soft output limits can lock it too (one slack
    per channel over the horizon).  Both are in test_regressions.py; a horizon that sees
    the responses settle can still be held so (test_disturbance_invariants.py), which the
    harness proves (StalledOnLimits) and conftest.offset_free_with_limits counts."""
    report = offset_free_with_limits(s.mpc(solver=solver(backend)), s.plant, **s.signals)
    if report is not None:
        event(f"fallback steps: {'some' if report.fallback_steps else 'none'}")


@examples(8)
@given(sts.scenarios(limits=ALL_LIMITS, steps=40))
def test_every_backend_equals_qr_when_no_limit_is_active(s):
    inv.assert_unconstrained_equivalence(
        s.mpc(solver="qr"), QP_SOLVERS, s.plant, 40, allow_fallback=FALLS_BACK, **s.signals
    )


@examples(8)
@given(sts.scenarios(limits=ALL_LIMITS, steps=40))
def test_backends_agree_with_active_limits(s):
    report = inv.assert_backends_agree(
        s.mpc(), QP_SOLVERS, s.plant, 40, allow_fallback=FALLS_BACK, **s.signals
    )
    _active(report)


@examples(8)
@given(sts.scenarios(limits=ALL_LIMITS, steps=40), st.sampled_from(WARM_STARTED or ["none"]))
def test_warm_start_does_not_change_the_answer(s, backend):
    mpc = s.mpc(solver=solver(backend))
    report = inv.assert_warm_start_invariant(
        mpc, s.plant, 40, allow_fallback=FALLS_BACK, **s.signals
    )
    _active(report)


@examples(6)
@given(sts.scenarios(limits=ALL_LIMITS, steps=300), native)
def test_incremental_bookkeeping_with_limits(s, backend):
    report = inv.assert_incremental_bookkeeping(
        s.mpc(solver=solver(backend)), s.plant, 300, **s.signals
    )
    assert report.steps == 300


@examples(6)
@given(sts.scenarios(limits=ALL_LIMITS, steps=20), native, st.integers(0, 15))
def test_rejected_steps_leave_a_limited_controller_unchanged(s, backend, k):
    mpc = s.mpc(solver=solver(backend))
    traj = simulate(mpc, s.plant, k + 1, **s.signals)
    inv.assert_rejected_step_leaves_state(mpc, traj.y[-1], traj.w[-1])


@examples(10)
@given(sts.scenarios(limits=ALL_LIMITS, constant_signals=True))
def test_scenario_limits_allow_the_steady_state_they_were_built_for(s):
    """The offset-free property's precondition holds for every generated scenario."""
    assert steady_state_allowed(
        s.mpc(solver=solver(NATIVE_QP[0])),
        s.plant,
        s.reference,
        s.input_disturbance,
        s.output_disturbance,
    )


@examples(8)
@given(sts.scenarios(limits=ALL_LIMITS, steps=30), native)
def test_the_harness_objective_is_the_controllers(s, backend):
    """assert_limits_respected judges soft-limit violations with its own J (predictor and
    weights, eq. (25)) plus the penalty: it must equal StepInfo.cost on every QP step."""
    from ofmpc.testing._limits import _tracking
    from ofmpc.testing._runs import run

    mpc = s.mpc(solver=solver(backend), fast_path=False)
    _, records = run(mpc, s.plant, 30, **s.signals)
    weight = s.limits.soft_weight
    for r in records:
        if r.info.path != "qp":
            continue
        L, res = _tracking(mpc, r.info.history, r.info.reference)
        e = L @ r.info.plan.ravel() - res
        slack = r.info.slack.ravel()
        J = float(e @ e + slack @ slack + weight * slack.sum())
        assert abs(J - r.info.cost) <= 1e-9 * max(1.0, abs(r.info.cost)), (J, r.info.cost)


# -- found by the properties (HYPOTHESIS_PROFILE=dev) ----------------------------------------
# Two outputs, soft limits, an input load that drives a soft limit out of the moves' reach
# while other rows land on their limits (degenerate active sets, as the measured-
# disturbance cases of test_disturbance_invariants.py): OSQP's plan passes the KKT check
# with its tracking objective 4.9e-10 above DAQP's (tolerance 1e-10); qpsolvers:clarabel's
# point got no verified optimum after 4 active-set corrections (dual 9.5e5) and fell
# back where DAQP solves.  Both are fixed; kept as regression tests.
_A = [[[-0.00030049244981764333, 0.0], [0.0, 0.0]], [[0.0044034503797551975, 0.0], [0.0, 0.0]]]
_DEGENERATE = {
    "osqp": ([0.6896491410389782, 0.27136366366068765, -0.25410038176340694,
              0.7304964053694889], (1.0, 1.0), -0.25,
             dict(du_min=-1.0, du_max=0.0625, u_min=-1.0, u_max=[1.0, 1.25], y_min=-0.0625,
                  y_max=0.5)),
    "qpsolvers:clarabel": ([0.23543048850660753, 0.27136366366068765, -0.08674407528174277,
                            0.7304964053694889], (0.5, 0.05), -0.2518422069427294,
                           dict(du_min=-0.05, du_max=0.05, u_min=-0.05,
                                u_max=[0.050000000000000065, 0.3018422069427294],
                                y_min=-0.05, y_max=0.05)),
}


@needs_qp
@pytest.mark.parametrize("backend", [
    # fixed: the check solves a dependent active set on its independent rows and tries
    # wider guesses (ofmpc.refine); osqp's plan had been accepted 4.9e-10 above DAQP's
    # objective (the agreement allows 1e-10)
    "osqp",
    # fixed (a strict xfail until then): qpsolvers:clarabel fell back, its interior point
    # reading a row 1e-7..1e-6 from its bound as active; the check now also tries a
    # narrower guess (ofmpc.refine._LOOSER)
    "qpsolvers:clarabel"])
def test_backends_agree_on_degenerate_soft_limits(backend):
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    if backend not in QP_SOLVERS:
        pytest.skip(f"{backend} is not installed")
    b, (Qy, Qu), load, lim = _DEGENERATE[backend]
    B = np.array(b).reshape(1, 2, 2).repeat(2, axis=0)
    model = ARXModel(A=_A, B=B)
    k = np.arange(40)[:, None]
    s = Scenario(model=model, plant=model, tuning=Tuning(N=6, Nu=1, No=0, Qy=Qy, Qu=Qu),
                 steps=40, reference=np.zeros((40, 2)),
                 input_disturbance=np.where(k >= 1, [0.0, load], 0.0),
                 output_disturbance=np.zeros((40, 2)), limits=Limits(**lim))
    inv.assert_backends_agree(s.mpc(), ["daqp", backend], s.plant, 40,
                              allow_fallback=FALLS_BACK, **s.signals)


def _parallel_soft_rows():
    """The scenario of the test below (None without qpsolvers:clarabel)."""
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    if "qpsolvers:clarabel" not in QP_SOLVERS:
        return None
    model = ARXModel(A=[[[-0.5, 0.0], [0.0, 0.0]]],
                     B=[[[0.22360679774997894, -0.11180339887498948],
                         [0.22360679774997896, 0.4472135954999579]]], dt=0.1)
    k = np.arange(40)[:, None]
    return Scenario(
        model=model, plant=model, tuning=Tuning(N=2, Nu=1, No=0, Qy=1.0, Qu=1.0), steps=40,
        reference=np.where(k >= 1, [0.0, 1.0], 0.0), input_disturbance=np.zeros((40, 2)),
        output_disturbance=np.zeros((40, 2)),
        limits=Limits(du_min=-1.0, du_max=0.0625, u_min=-1.0,
                      u_max=[1.8944271909999162, 2.7888543819998315], y_min=-0.5,
                      y_max=[0.125, 1.125]))


def test_qpsolvers_clarabel_warm_started_near_two_parallel_soft_rows():
    """qpsolvers:clarabel, warm-started: its interior point 1e-7 from two nearly parallel
    soft rows (one active at the optimum, the other 7.4e-8 from its bound) led the check's
    search astray (primal 0.87 after 4 corrections) and step 20 fell back (dev profile; a
    strict xfail until the check's own exact solve, ofmpc._dualqp)."""
    s = _parallel_soft_rows()
    if s is None:
        pytest.skip("qpsolvers:clarabel is not installed")
    inv.assert_warm_start_invariant(s.mpc(solver="qpsolvers:clarabel"), s.plant, 40,
                                    **s.signals)


@pytest.mark.skipif("daqp" not in NATIVE_QP or "clarabel" not in NATIVE_QP,
                    reason="needs daqp and clarabel")
@examples(10)
@given(sts.scenarios(limits=("du", "u"), steps=20), st.sampled_from(["incremental",
                                                                   "positional"]),
       st.booleans())
def test_the_harness_s_own_limit_rows_give_the_controller_s_plans(s, form, blocked):
    """``testing._rest.user_limits`` builds a step's du/u rows from ``mpc.limits`` alone
    (the stall diagnosis solves with them, so that a wrong row of the controller's cannot
    pass as the horizon's optimum): on drawn loops the controller's verified plan meets
    them, and another backend's optimum with them and the long-way cost has its cost
    (plans may differ along flat directions: over-actuated loops)."""
    from hypothesis import assume

    from ofmpc import MPC
    from ofmpc.solvers import QPData, Status, get_backend
    from ofmpc.testing import oracle
    from ofmpc.testing._rest import user_limits
    from ofmpc.testing._runs import run

    kw = dict(s.tuning.kwargs, form=form)
    if blocked:
        kw["Nu"] = [1, 2] if s.tuning.kwargs["N"] >= 3 else 1
    mpc = MPC(s.model, limits=s.limits, solver="daqp", **kw)
    _, recs = run(mpc, s.plant, 20, **s.signals)
    checked = 0
    for r in recs:
        if r.info.path != "qp":
            continue
        P, h, w = r.info.data, r.info.history, r.info.reference
        g, _, _ = oracle.qp_vectors(P, h, w, r.u_prev)
        C, lo, hi, lb, ub = user_limits(mpc, r.u_prev)
        backend = get_backend("clarabel")
        backend.setup(QPData(H=np.array(P.H), g=g, C=C, l=lo, u=hi, lb=lb, ub=ub))
        sol = backend.solve(g)
        assert sol.status is Status.OPTIMAL, sol.raw_status
        z = r.info.z  # the controller's plan: within the user's rows, and as good as any
        scale = max(1.0, float(np.abs(z).max()))
        assert (C @ z >= lo - 1e-9 * scale).all() and (C @ z <= hi + 1e-9 * scale).all()
        assert (z >= lb - 1e-9 * scale).all() and (z <= ub + 1e-9 * scale).all()
        cost = [0.5 * x @ P.H @ x + g @ x for x in (z, sol.x)]
        assert abs(cost[0] - cost[1]) <= 1e-7 * max(1.0, abs(cost[1])), cost
        checked += 1
    assume(checked)
