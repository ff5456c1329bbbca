"""The existing invariants over models with measured disturbances (``Bv``, issue 12).

The scenarios are those of test_closed_loop_properties.py and test_limit_properties.py
with ``measured_disturbances=True``: a model with one or two measured disturbances, a
plant with the same disturbance inputs (its ``Bv`` off by a gain error under mismatch),
and a measured disturbance that steps during the run, driving the plant and given to the
controller as ``v`` (feedforward).  The first tests check that the harness really does
that (so that the properties below are about a moving ``v``, not one held at zero).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, event, given
from hypothesis import strategies as st

from ofmpc import MPC, simulate
from ofmpc.testing import invariants as inv
from ofmpc.testing import strategies as sts
from ofmpc.testing._runs import rebuild, replay, run
from ofmpc.testing.analysis import closed_loop_radius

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

native = st.sampled_from(NATIVE_QP or ["none"])
ALL_LIMITS = ("du", "u", "y")
MEASURED = {"measured_disturbances": True}


# -- the harness drives v ----------------------------------------------------------------------
@examples(10)
@given(sts.scenarios(**MEASURED))
def test_scenarios_draw_a_measured_disturbance_that_moves(s):
    nd = s.model.nd
    assert nd >= 1 and s.plant.nd == nd
    v = s.measured_disturbance
    assert v.shape == (s.steps, nd)
    assert np.all(v[0] == 0.0)  # from rest
    moved = v[np.any(v != 0.0, axis=1)]
    assert moved.size and np.all(np.abs(moved) >= 0.2)  # every level really moves
    assert s.signals["measured_disturbance"] is v


@examples(10)
@given(sts.scenarios(**MEASURED))
def test_runs_feed_v_and_replays_repeat_it(s):
    """Every step gets ``v_k``; a replay with it repeats the run, one without it does not."""
    mpc = s.mpc()
    traj, recs = run(mpc, s.plant, s.steps, **s.signals)
    got = np.array([r.v for r in recs])
    np.testing.assert_array_equal(got, s.measured_disturbance)
    np.testing.assert_array_equal(traj.measured_disturbance, s.measured_disturbance)
    again = replay(rebuild(mpc), recs)
    np.testing.assert_array_equal([r.u for r in again], [r.u for r in recs])
    # v must move the predictions for its absence to show (Bv v can cancel: Bv = [-1, -1]
    # with v = [1, -1] was drawn by the dev profile)
    effect = np.einsum("kij,tj->kti", np.asarray(s.model.Bv), np.asarray(s.measured_disturbance))
    assume(np.abs(np.diff(effect, axis=1)).max(initial=0.0) > 1e-6)
    blind = [type(r)(r.k, r.u_prev, r.u, r.y, r.w, r.info) for r in recs]  # v dropped
    ignored = replay(rebuild(mpc), blind)
    assert not np.allclose([r.u for r in ignored], [r.u for r in recs], rtol=0, atol=1e-9)


@examples(10)
@given(sts.scenarios(**MEASURED))
def test_the_stability_precondition_reads_the_feedback_only(s):
    """``closed_loop_radius`` of a controller with ``Bv`` is that of its feedback part.

    v is an exogenous input: the loop's dynamics are those of the same controller and
    plant without ``Bv`` (computed by another route: the probed law, not ``law_matrices``).
    """
    mpc = s.mpc()
    plain = MPC(s.model.without_disturbances(), **s.tuning.kwargs)
    rho = closed_loop_radius(mpc, s.plant)
    assert rho < 1.0
    assert abs(rho - closed_loop_radius(plain, s.plant.without_disturbances())) < 1e-7


# -- closed loop without limits ------------------------------------------------------------------
@examples(15)
@given(sts.scenarios(**MEASURED))
def test_offset_free_with_measured_disturbances(s):
    report = inv.assert_offset_free(s.mpc(), s.plant, **s.signals)
    ran, v = report.trajectory.measured_disturbance, s.measured_disturbance
    k = min(len(ran), len(v))  # the run may be shorter or longer (the last v held)
    np.testing.assert_array_equal(ran[:k], v[:k])
    np.testing.assert_array_equal(ran[k:], np.broadcast_to(v[-1], ran[k:].shape))


@examples(6)
@given(sts.scenarios(ny=2, nu=3, max_order=2, constant_signals=True, **MEASURED))
def test_offset_free_over_actuated_with_measured_disturbances(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(6)
@given(sts.scenarios(noise_filter=True, max_delay=1, max_order=2, **MEASURED))
def test_offset_free_with_measured_disturbances_a_noise_filter_and_dead_time(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(5)
@given(sts.scenarios(blocked=True, **MEASURED))
def test_offset_free_with_measured_disturbances_and_move_blocking(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(6)
@given(sts.scenarios(steps=300, **MEASURED), st.integers(0, 2**16))
def test_incremental_bookkeeping_with_measured_disturbances(s, seed):
    inv.assert_incremental_bookkeeping(s.mpc(), s.plant, 300, noise=0.01, seed=seed, **s.signals)


@examples(8)
@given(sts.scenarios(steps=20, **MEASURED), st.integers(0, 15))
def test_rejected_steps_leave_a_disturbed_controller_unchanged(s, k):
    mpc = s.mpc()
    traj = simulate(mpc, s.plant, k + 1, reset=True, **s.signals)
    report = inv.assert_rejected_step_leaves_state(mpc, traj.y[-1], traj.w[-1],
                                                   v=traj.measured_disturbance[-1])
    assert report.steps == 8 + 5 + 1  # the bad v and v_preview were tried as well


# -- with limits ---------------------------------------------------------------------------------
@needs_qp
@examples(8)
@given(sts.scenarios(limits=ALL_LIMITS, **MEASURED), native)
def test_limits_hold_with_measured_disturbances(s, backend):
    report = inv.assert_limits_respected(s.mpc(solver=solver(backend)), s.plant, s.steps,
                                         allow_fallback=backend in FALLS_BACK, **s.signals)
    event(f"limits active: {'yes' if report.active_steps else 'no'}")


@needs_qp
@examples(5)
@given(sts.scenarios(limits=("du", "u"), form="positional", mismatch=False, **MEASURED), native)
def test_limits_hold_positional_with_measured_disturbances(s, backend):
    inv.assert_limits_respected(s.mpc(solver=solver(backend)), s.plant, s.steps,
                                allow_fallback=backend in FALLS_BACK, **s.signals)


@needs_qp
@examples(6)
@given(sts.scenarios(limits=("du", "u"), settle=0.2, **MEASURED), native)
def test_offset_free_with_limits_and_measured_disturbances(s, backend):
    offset_free_with_limits(s.mpc(solver=solver(backend)), s.plant, **s.signals)


@needs_qp
@examples(4)
@given(sts.scenarios(steps=40, **MEASURED))
def test_unconstrained_equivalence_with_measured_disturbances(s):
    inv.assert_unconstrained_equivalence(s.mpc(), QP_SOLVERS, s.plant, 40,
                                         allow_fallback=FALLS_BACK, **s.signals)


@needs_qp
@examples(4)
@given(sts.scenarios(limits=("du", "u"), steps=40, **MEASURED))
def test_backends_agree_with_measured_disturbances(s):
    # hard limits only.  With soft output limits the dev profile now passes (40 examples)
    # but the nightly one finds qpsolvers:clarabel falling back at degenerate vertices
    # where DAQP solves (test_qpsolvers_clarabel_agrees_inside_a_rate_limit, a strict
    # xfail); the acceptances of points off the optimum it had found (clarabel's 4e-8,
    # qpsolvers:clarabel's 5.8e-7) are fixed: per-equation stationarity, and
    # complementarity in the check's last resort
    inv.assert_backends_agree(s.mpc(), QP_SOLVERS, s.plant, 40, allow_fallback=FALLS_BACK,
                              **s.signals)


@needs_qp
@examples(4)
@given(sts.scenarios(limits=ALL_LIMITS, steps=40, **MEASURED),
       st.sampled_from(WARM_STARTED or ["none"]))
def test_warm_start_does_not_change_the_answer_with_measured_disturbances(s, backend):
    inv.assert_warm_start_invariant(s.mpc(solver=solver(backend)), s.plant, 40,
                                    allow_fallback=FALLS_BACK, **s.signals)


# -- the steady state a measured disturbance needs -----------------------------------------------
@needs_qp
def test_steady_state_allowed_counts_the_measured_disturbance():
    """Plant gain 2 from u, -1 from v; |u| <= 1: at w = 0, v = 1 needs u = 0.5, v = 3 u = 1.5."""
    import control

    from ofmpc import ARXModel, Limits
    from ofmpc.testing import steady_state_allowed

    model = ARXModel(a=[-0.5], b=[1.0], bv=[-0.5], dt=1.0)  # gains 1 / 0.5 = 2 and -1
    mpc = MPC(model, N=5, limits=Limits(u_min=-1.0, u_max=1.0), solver=NATIVE_QP[0])
    assert steady_state_allowed(mpc, model, 0.0, measured_disturbance=1.0)
    assert not steady_state_allowed(mpc, model, 0.0, measured_disturbance=3.0)
    assert steady_state_allowed(mpc, model, 0.0)  # v = 0 (not given)
    assert steady_state_allowed(mpc, model, 1.0, measured_disturbance=-1.0)  # u = 0
    assert not steady_state_allowed(mpc, model, 1.0, measured_disturbance=1.0)  # u = 1: margin
    # a python-control plant with the disturbance as its last input: the same gains
    sys = control.tf([[[2.0], [-1.0]]], [[[1.0, 0.0], [1.0, 0.0]]], dt=1.0)
    assert steady_state_allowed(mpc, sys, 0.0, measured_disturbance=1.0)
    assert not steady_state_allowed(mpc, sys, 0.0, measured_disturbance=3.0)


# -- found by the properties ---------------------------------------------------------------------
# Shrunk cases of test_backends_agree over soft output limits (ALL_LIMITS): a v step drives a
# soft limit out of the moves' reach (du at its bound, a positive slack) while the next
# predictions land exactly on their limits (zero slacks: a degenerate vertex, seven active
# rows for five variables).  The active-set refinement (ofmpc.refine) solved that set by a
# least-squares multiplier, which missed its own rows by 1.1e-9 (its multipliers ~5e3), and
# then re-entered the rows already active until it gave up: every QP backend but DAQP (whose
# point is exact) fell back, on almost any point within 1e-9 of the optimum.  Dependent
# active rows are now dropped before the solve (_eqsolve._on_independent_rows).
_SISO = dict(A=[[[0.0]]], B=[[[1.0]]], Bv=[[[-1.0]]], dt=0.1)
_MIMO = dict(A=np.zeros((1, 2, 2)), B=[[[1.0, 0.0], [0.0, 1.0]]], Bv=[[[-1.0], [-0.5]]], dt=0.1)


def _degenerate(shape, solver="daqp"):
    from ofmpc import ARXModel, Limits

    if shape == "siso":
        model = ARXModel(**_SISO)
        lim = Limits(du_min=-1.0, du_max=0.25, u_min=-1.0, u_max=2.0, y_min=-0.5, y_max=0.5)
        return model, MPC(model, N=3, Nu=2, No=1, Qy=1.5, Qu=0.125, limits=lim, solver=solver)
    model = ARXModel(**_MIMO)
    lim = Limits(du_min=[-1.0, -1.0], du_max=[0.25, 0.25], u_min=[-1.0, -1.0],
                 u_max=[2.0, 1.5], y_min=[-0.25, -0.25], y_max=[0.5, 0.5])
    return model, MPC(model, N=4, Nu=2, No=2, Qy=1.0, Qu=0.05078125, limits=lim, solver=solver)


@needs_qp
@pytest.mark.parametrize("backend", ["clarabel", "osqp", "proxsuite", "qpsolvers:clarabel",
                                     "qpsolvers:osqp"])
@pytest.mark.parametrize("shape", ["siso", "mimo"])
def test_backends_agree_on_a_degenerate_soft_limit_after_a_v_step(shape, backend):
    """Every backend's plan verified and equal to DAQP's through the degenerate steps (the
    former strict xfail: SISO qpsolvers:clarabel's point accepted as it was, 5.3e-10 off in
    its tracking objective; MIMO clarabel, osqp and qpsolvers:clarabel falling back)."""
    from ofmpc import available_backends

    if backend not in available_backends(include_qpsolvers=True):
        pytest.skip(f"{backend} not available")
    model, mpc = _degenerate(shape)
    v = np.zeros((40, 1))
    v[1:] = 1.0
    inv.assert_backends_agree(mpc, ["daqp", backend], model, 40, reference=0.0,
                              measured_disturbance=v)


@needs_qp
@examples(30)
@given(st.sampled_from(["siso", "mimo", "over"]), st.floats(-10.0, -4.0),
       st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8))
def test_the_check_verifies_points_near_a_degenerate_vertex(shape, exponent, direction):
    """At the degenerate step (the v step's), any point within 1e-4 of DAQP's optimum (as
    a solver's is) refines to that optimum and is verified.  Before: 75 of 100 random
    points at 1e-9 rejected, all at 1e-8; with dependent rows dropped, all within 1e-7
    verified, most beyond 1e-6 (the active tolerance) not, until the wider guesses."""
    mpc, z = _at_the_v_step(shape)
    verdict = _checked(mpc, z + 10.0 ** exponent * np.resize(np.array(direction), z.size))
    assert verdict.ok, verdict.reason
    assert np.abs(verdict.z - z).max() <= 1e-9 * max(1.0, float(np.abs(z).max()))


#: qpsolvers:clarabel's point at the v step of :func:`_overactuated_soft` (this machine's).
_CLARABEL_POINT = np.array([0.12500000034112985, 0.125000000331826, -0.2523919534218409,
                            0.47493661724567804, 0.47493661724567804, 0.4748116799358565,
                            0.4748116799358565])


def _overactuated_soft(solver="daqp"):
    """Found by the dev profile once soft output limits joined the backend property: 2 x 3,
    Nu = 1, a v step.  With dependent rows dropped from the set's solve but not required
    to hold, the check accepted qpsolvers:clarabel's plan with the moves at the opposite
    limits (objective 13249 against the optimum's 9498)."""
    from ofmpc import ARXModel, Limits

    b = [[[0.49999950099924895, -0.0004999980059895089, -0.0004990014989967664],
          [0.0004995000009982507, 0.4999995014970044, -0.0004990014989967665]]]
    model = ARXModel(A=np.zeros((1, 2, 2)), B=b, Bv=[[[-0.3, -0.3], [-0.3, -0.3]]])
    lim = Limits(du_min=-1.0, du_max=0.125, u_min=[-0.25, -0.25, -0.2523952071951845],
                 u_max=[1.2636976024005935, 1.261298808378436, 0.0625], y_min=-0.0625,
                 y_max=0.5)
    return model, MPC(model, N=2, Nu=1, No=0, Qy=0.5, Qu=1.0, limits=lim, solver=solver)


def _at_the_v_step(shape):
    """A DAQP controller of the case ``shape`` after its v step, and its verified plan."""
    if "daqp" not in NATIVE_QP:
        pytest.skip("needs daqp")
    _, mpc = _overactuated_soft() if shape == "over" else _degenerate(shape)
    ny, nd = mpc.ny, 2 if shape == "over" else 1
    mpc.step(np.zeros(ny), np.zeros(ny), v=np.zeros(nd))
    mpc.step(np.zeros(ny), np.zeros(ny), v=np.ones(nd))
    assert mpc.last.path == "qp"
    return mpc, np.asarray(mpc.last.z)


def _checked(mpc, x):
    """The check's verdict on the point ``x`` of the last step's QP, the general way (a
    kept map would judge its own candidate)."""
    rung = mpc._rungs[0]
    ws, check = rung.workspace, rung.check
    check.use_maps = False
    try:
        return check.refine(x, ws.g, ws.l, ws.u)
    finally:
        check.use_maps = True


@needs_qp
@examples(40)
@given(st.sampled_from(["siso", "mimo", "over"]), st.floats(-10.0, 0.0),
       st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8),
       st.sampled_from(["optimum", "solver", "box"]))
def test_an_accepted_plan_is_the_optimum_from_any_point(shape, exponent, direction, base):
    """Whatever point the check is given (near the optimum, near a solver's point that
    misleads the first guess, or anywhere in a box around the optimum, as a wrong
    solver's), a plan it accepts is DAQP's optimum: the same plan and the same objective.
    A rejection is allowed (the fallback is honest); a wrong acceptance is the failure
    this guards against."""
    mpc, z = _at_the_v_step(shape)
    ws, H = mpc._rungs[0].workspace, mpc._rungs[0].data.H
    dirn = np.resize(np.array(direction), z.size)
    if base == "box":
        x = dirn * max(1.0, float(np.abs(z).max()))
    else:
        x = (_CLARABEL_POINT if base == "solver" and shape == "over" else z) + (
            10.0 ** exponent * dirn)
    verdict = _checked(mpc, x)
    if verdict.ok:
        def J(p):
            return 0.5 * p @ H @ p + ws.g @ p

        scale = max(1.0, float(np.abs(z).max()))
        assert np.abs(verdict.z - z).max() <= 1e-7 * scale, (verdict.z, z)
        assert J(verdict.z) <= J(z) + 1e-9 * max(1.0, abs(J(z)))


@needs_qp
def test_a_point_off_its_active_rows_by_more_than_the_tolerance_is_verified():
    """qpsolvers:clarabel's point at the v step of _overactuated_soft (3.3e-6 from u_min of
    the third input, beyond the 1e-6 active tolerance): the first guess misses that row and
    its corrections add two parallel lower bounds of one input; the check then accepted a
    wrong plan (the moves at their other limits) before complementarity was required, and
    rejected the point after.  A wider guess (100 x the tolerance) verifies it."""
    mpc, z = _at_the_v_step("over")
    verdict = _checked(mpc, _CLARABEL_POINT)
    assert verdict.ok, verdict.reason
    assert np.abs(verdict.z - z).max() <= 1e-9


# Found by the dev profile: over-actuated 2 x 3, N = 12, Nu = 1, a measured disturbance
# stepping to 1 at k = 1; the loop comes to rest with u_0 and u_2 on their lower limits and
# both outputs off target (|w - y| = 1.55), every step a verified QP plan with du = 0.  Every
# backend rests there (DAQP, Clarabel, OSQP, ProxSuite), the target is reachable at
# u = [1.95, 0.59, 1.0], and N = 30 or Nu = 2 reach it: a constrained equilibrium of the
# short horizon (the plan without limits would push u_0 and u_2 further down), which the
# harness now proves and reports as StalledOnLimits (a strict xfail until then).
_AV = [[[-1.953368632565967, 0.0], [0.0, 0.0]], [[1.2891843162829835, 0.0], [0.0, 0.0]],
       [[-0.28125, 0.0], [0.0, 0.0]]]
_BV1 = [[-0.2577195024705511, -0.008955428486712349, -0.005484057555107546],
        [0.13608276348795434, 0.28721347895177635, -0.10050378152592121]]
_BV2 = [[0.1511360983307394, -0.008955428486712349, -0.005484057555107546],
        [0.13608276348795434, 0.28721347895177635, -0.10050378152592121]]
_BVV = [[[-0.018188561239005512], [-0.3333333333333333]]] * 3


def _two_limits(N: int, Nu: int):
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    model = ARXModel(A=_AV, B=[_BV1, _BV2, _BV2], Bv=_BVV)
    v = np.ones((80, 1))
    v[0] = 0.0
    return Scenario(model=model, plant=model, tuning=Tuning(N=N, Nu=Nu, No=0, Qy=1.0, Qu=1.0),
                    steps=80, reference=np.zeros((80, 2)), input_disturbance=np.zeros((80, 3)),
                    output_disturbance=np.zeros((80, 2)), measured_disturbance=v,
                    limits=Limits(du_min=-1.0, du_max=1.0,
                                  u_min=[-1.0, -1.0, -1.603022689155527],
                                  u_max=[2.224744871391589, 1.3692744729379986, 1.0]))


@needs_qp
def test_a_one_move_horizon_rests_on_two_limits_off_its_target():
    """The harness proves the constrained equilibrium (comment above) and says what holds
    the loop; a longer horizon, or a second move, reaches the target."""
    from ofmpc.testing import StalledOnLimits

    s = _two_limits(12, 1)
    with pytest.raises(StalledOnLimits, match=r"inputs \[0, 2\] on an amplitude limit") as exc:
        inv.assert_offset_free(s.mpc(), s.plant, **s.signals)
    np.testing.assert_allclose(exc.value.error, [1.5463105, 0.5519177], atol=1e-6)
    assert exc.value.du_free[0] < -0.1 and exc.value.du_free[2] < -0.1  # down, into the limits
    assert exc.value.checked_by
    for N, Nu in ((30, 1), (12, 2)):
        t = _two_limits(N, Nu)
        inv.assert_offset_free(t.mpc(), t.plant, **t.signals)


@needs_qp
@pytest.mark.parametrize("fault", ["another optimum", "a row tighter than the user's",
                                   "no free move", "a fallback"])
def test_a_rest_off_target_is_a_failure_unless_proved_held_by_the_limits(monkeypatch, fault):
    """The diagnosis asks each of its conditions: where the QP formed the long way has
    another optimum (its reference moved), where the controller's amplitude rows are
    tighter than the user's limits (seen as the user's limits 0.5 wider than the
    controller's), where the law without limits would not move, or where a step of the
    tail is not a verified QP plan, the rest off target is an ordinary failure, not
    StalledOnLimits."""
    from ofmpc.testing import StalledOnLimits, _rest

    if fault == "another optimum":
        real = _rest.qp_vectors
        monkeypatch.setattr(_rest, "qp_vectors", lambda P, h, w, u: real(P, h, w + 1.0, u))
    elif fault == "a row tighter than the user's":
        real_rows = _rest.user_limits

        def wider(mpc, u_prev):
            C, lo, hi, lb, ub = real_rows(mpc, u_prev)
            return C, lo - 0.5, hi + 0.5, lb, ub

        monkeypatch.setattr(_rest, "user_limits", wider)
    elif fault == "no free move":
        monkeypatch.setattr(_rest, "lstsq_plan", lambda P, h, w: np.zeros(P.nv))
    else:
        import dataclasses

        from ofmpc.testing import _closed_loop

        real_run = _closed_loop.run

        def run(*a, **kw):
            traj, recs = real_run(*a, **kw)
            recs[-1] = dataclasses.replace(recs[-1], info=_Fallback(recs[-1].info))
            return traj, recs

        monkeypatch.setattr(_closed_loop, "run", run)
    s = _two_limits(12, 1)
    with pytest.raises(AssertionError, match="offset-free tracking failed") as exc:
        inv.assert_offset_free(s.mpc(), s.plant, **s.signals)
    assert not isinstance(exc.value, StalledOnLimits)


# Found by the nightly profile: a 1 x 2 model whose second input has no steady-state
# effect (B_1 + B_2 = 0 in its column), the plant's 0.094; N = 2, Nu = 1, a measured
# disturbance stepping to 1.  The first input's rate limit (0.25) makes the QP use the
# second for the transient, which leaves the plant needing more of the first than u_max;
# with it on u_max, each step lifts y for a sample by moving the second input down (the
# model sees no lasting effect), the plant's output sinks further, and the second input
# ramps at its rate limit for ever.  With the model as its plant the loop settles on
# target.  Every longer horizon tried (N up to 20, Nu up to 3) drifts the same way: the
# cost weights only the error and the increments (DriftsOnLimits).
_NULL_B = [[[0.5, -0.35355339059327373]], [[0.5, 0.35355339059327373]]]
_NULL_PLANT_B = [[[0.5137293696318805, -0.33982402096139314]],
                 [[0.5800206303681195, 0.43357402096139314]]]


def _null_drift(plant_b=_NULL_PLANT_B):
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    zero, bv = [[[0.0]], [[0.0]]], [[[-0.5]], [[-0.5]]]
    model = ARXModel(A=zero, B=_NULL_B, Bv=bv)
    v = np.ones((80, 1))
    v[0] = 0.0
    return Scenario(model=model, plant=ARXModel(A=zero, B=plant_b, Bv=bv),
                    tuning=Tuning(N=2, Nu=1, No=0, Qy=1.0, Qu=0.5), steps=80,
                    reference=np.zeros((80, 1)), input_disturbance=np.zeros((80, 2)),
                    output_disturbance=np.zeros((80, 1)), measured_disturbance=v,
                    limits=Limits(du_min=[-1.0, -1.0], du_max=[0.25, 0.25],
                                  u_min=[-1.0, -np.inf], u_max=[1.032617504051864, np.inf]))


@needs_qp
def test_an_input_the_model_deems_without_steady_state_effect_drifts_on_a_limit():
    """The harness proves the drift (comment above) and names the drifting input and the
    one on its limit; with the model as its plant the same loop is offset-free."""
    from ofmpc.testing import DriftsOnLimits

    s = _null_drift()
    with pytest.raises(DriftsOnLimits, match=r"inputs \[1\] drift .* inputs \[0\] on an "
                       r"amplitude limit") as exc:
        inv.assert_offset_free(s.mpc(solver="daqp"), s.plant, **s.signals)
    np.testing.assert_allclose(exc.value.drift, [0.0, -1.0], atol=1e-12)  # its rate limit
    np.testing.assert_allclose(exc.value.model_gain, [0.0], atol=1e-15)
    np.testing.assert_allclose(exc.value.plant_gain, [-0.09375], rtol=1e-9)
    assert exc.value.checked_by
    inv.assert_offset_free(s.mpc(solver="daqp"), s.model, **s.signals)


@needs_qp
@pytest.mark.parametrize("fault", ["the model sees it", "another optimum", "a fallback",
                                   "not one way"])
def test_a_loop_that_does_not_settle_is_a_failure_unless_proved_a_drift(monkeypatch, fault):
    """The diagnosis asks each of its conditions: where the model's gain sees the drift
    (read as the plant's), where the QP formed the long way has another optimum (its
    reference moved the other way: the plan's vertex stays optimal for a small move), where a
    step of the tail is not a verified QP plan, or where the inputs do not move the same
    way on every sample of the tail, the loop that does not settle is an ordinary
    failure, not DriftsOnLimits."""
    import dataclasses

    from ofmpc.testing import DriftsOnLimits, _closed_loop, _rest

    if fault == "the model sees it":
        real_gains = _rest._gains
        s0 = _null_drift()
        monkeypatch.setattr(_rest, "_gains", lambda m, nu: real_gains(s0.plant, nu))
    elif fault == "another optimum":
        real = _rest.qp_vectors
        monkeypatch.setattr(_rest, "qp_vectors", lambda P, h, w, u: real(P, h, w - 5.0, u))
    else:
        real_run = _closed_loop.run

        def run(*a, **kw):
            traj, recs = real_run(*a, **kw)
            if fault == "a fallback":
                recs[-1] = dataclasses.replace(recs[-1], info=_Fallback(recs[-1].info))
            else:
                traj.du[-3] = -traj.du[-3]
            return traj, recs

        monkeypatch.setattr(_closed_loop, "run", run)
    s = _null_drift()
    with pytest.raises(AssertionError, match="offset-free tracking failed") as exc:
        inv.assert_offset_free(s.mpc(solver="daqp"), s.plant, **s.signals)
    assert not isinstance(exc.value, DriftsOnLimits)


class _Fallback:
    """A step record's info read as a fallback step's (the rest unchanged)."""

    path = "fallback"

    def __init__(self, info):
        self._info = info

    def __getattr__(self, name):
        return getattr(self._info, name)


def _clarabel_inside_a_rate_limit():
    """Found by the nightly profile once soft output limits joined the backend property:
    2 x 2, N = 2, Nu = 1, a measured disturbance step; at step 10 qpsolvers:clarabel's
    point lies 2.3e-9 inside the lower rate limit of the first input, where DAQP's optimum
    is on it (multiplier -0.18)."""
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    model = ARXModel(A=[[[0.0, 0.0], [0.0, -0.5]]],
                     B=[[[0.44721359549995787, -0.22360679774997896],
                         [0.11180339887498948, 0.22360679774997896]]],
                     Bv=[[[-0.5], [-0.25]]])
    k = np.arange(40)[:, None]
    return Scenario(
        model=model, plant=model, tuning=Tuning(N=2, Nu=1, No=0, Qy=1.0, Qu=0.5), steps=40,
        reference=np.tile([-1.0, 0.0], (40, 1)), input_disturbance=np.zeros((40, 2)),
        output_disturbance=np.zeros((40, 2)),
        measured_disturbance=np.where(k >= 1, 0.5, 0.0) * np.ones((40, 1)),
        limits=Limits(du_min=[-0.0625, -0.0625], du_max=[1.0, 1.0],
                      u_min=[-2.7888543819998324, -1.0], u_max=[1.0, 2.118033988749895],
                      y_min=[-1.5, -0.5], y_max=[0.125, 0.125]))


def _needs_clarabel_via_qpsolvers():
    from ofmpc import available_backends

    if "daqp" not in NATIVE_QP or "qpsolvers:clarabel" not in available_backends(
            include_qpsolvers=True):
        pytest.skip("needs daqp and qpsolvers:clarabel")


def test_a_point_inside_its_bound_with_a_multiplier_there_is_not_accepted():
    """The check's last resort (the solver's point as it is) asks complementarity too:
    qpsolvers:clarabel's point, 2.3e-9 inside the rate limit that carries a multiplier of
    -0.18, had been accepted 5.8e-7 from the optimum (objective 2.7e-9 above, the
    agreement allows 1e-10).  Every plan accepted on the way is DAQP's; at step 10 the
    check now rejects the point (an honest fallback) or finds the optimum."""
    _needs_clarabel_via_qpsolvers()
    s = _clarabel_inside_a_rate_limit()
    ref, mpc = s.mpc(solver="daqp"), s.mpc(solver="qpsolvers:clarabel")
    for tr_mpc in (ref, mpc):
        simulate(tr_mpc, s.plant, 11, **{k: v[:11] for k, v in s.signals.items()})
    assert ref.last.path == "qp"
    if mpc.last.path == "qp":
        np.testing.assert_allclose(mpc.last.z, ref.last.z, rtol=0, atol=1e-9)
    else:
        assert mpc.last.path == "fallback"
        assert "no verified optimum" in mpc.last.raw_status


def test_qpsolvers_clarabel_agrees_inside_a_rate_limit():
    """qpsolvers:clarabel at a degenerate soft-limit vertex: the search from its interior
    point (rows within 1e-6 of two nearly parallel soft rows) found no verified optimum
    in 4 corrections and the step fell back where DAQP solves (nightly profile; a strict
    xfail until the check's own exact solve, ofmpc._dualqp)."""
    _needs_clarabel_via_qpsolvers()
    s = _clarabel_inside_a_rate_limit()
    inv.assert_backends_agree(s.mpc(), ["daqp", "qpsolvers:clarabel"], s.plant, 40,
                              **s.signals)


# Found by the nightly profile (test_limits_hold_with_measured_disturbances): a 1 x 2 loop,
# N = 2, Nu = 1, the first input limited, the second free and of the wrong sign in the model
# (-0.055 where the plant has +0.038), a measured disturbance from step 1.  Once the first
# input rests on its limit the loop diverges on the second; after ~70 steps its output is
# beyond the controller's data range (1e9), which step() refuses, and the harness failed
# the property with that MeasurementError.  The limits are a property of the steps the
# controller takes: the harness now checks them up to there and says so.
@needs_qp
def test_limits_are_checked_up_to_where_a_diverging_loop_leaves_the_data_range():
    from ofmpc import ARXModel, Limits

    model = ARXModel(A=[[[0.0]]], B=[[[0.49694186733680945, -0.055215763037423274]]],
                     Bv=[[[-1.0]]])
    plant = ARXModel(A=[[[0.0]]], B=[[[0.49694186733680945, 0.03796083708822849]]],
                     Bv=[[[-1.0]]])
    limits = Limits(du_min=[-1.0, -np.inf], du_max=[1.0, np.inf], u_min=[-1.0, -np.inf],
                    u_max=[2.5006335866393643, np.inf], y_min=-0.5, y_max=0.5)
    mpc = MPC(model, N=2, Nu=1, Qy=1.0, Qu=0.0625, limits=limits, solver="daqp")
    v = np.ones((80, 1))
    v[0] = 0.0
    report = inv.assert_limits_respected(mpc, plant, 80, reference=0.0, measured_disturbance=v)
    assert 10 < report.steps < 80 and "diverged" in report.notes[0]
    u = report.trajectory.u
    assert np.abs(u[:, 1]).max() > 1e6  # it did diverge, on the free input
    assert u[:, 0].max() <= limits.u_max[0] and np.abs(np.diff(u[:, 0])).max() <= 1.0 + 1e-12
