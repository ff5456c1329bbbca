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

from .conftest import FALLS_BACK, NATIVE_QP, QP_SOLVERS, WARM_STARTED, examples, needs_qp, solver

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
    inv.assert_offset_free(s.mpc(solver=solver(backend)), s.plant, **s.signals)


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
    # hard limits only: with soft output limits see the strict xfail at the end of the file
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
# prediction lands exactly on its limit (zero slack: a degenerate active set).  The
# active-set refinement (ofmpc.refine) then finds no verified optimum: QP backends fall
# back where DAQP solves, or a solver's point is accepted as it is and the tracking
# objectives differ by more than the tolerance.  Not specific to v (the same data through
# an output disturbance would do) but made likely by a known, stepping v; the property
# above runs without soft output limits until this is fixed.
_SISO = dict(A=[[[0.0]]], B=[[[1.0]]], Bv=[[[-1.0]]], dt=0.1)
_MIMO = dict(A=np.zeros((1, 2, 2)), B=[[[1.0, 0.0], [0.0, 1.0]]], Bv=[[[-1.0], [-0.5]]], dt=0.1)


@needs_qp
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="degenerate soft-limit active set after a v step: SISO, qpsolvers:clarabel's point "
    "accepted as it is, tracking objectives 5.3e-10 apart > 1.1e-10; MIMO, clarabel (and "
    "osqp, qpsolvers:clarabel) fall back: 'no verified optimum after 4 active-set "
    "corrections' where DAQP solves",
)
@pytest.mark.parametrize("case", ["siso-qpsolvers:clarabel", "mimo-clarabel"])
def test_backends_agree_on_a_degenerate_soft_limit_after_a_v_step(case):
    from ofmpc import ARXModel, Limits, available_backends

    shape, backend = case.split("-", 1)
    if backend not in available_backends(include_qpsolvers=True):
        pytest.skip(f"{backend} not available")
    if shape == "siso":
        model = ARXModel(**_SISO)
        lim = Limits(du_min=-1.0, du_max=0.25, u_min=-1.0, u_max=2.0, y_min=-0.5, y_max=0.5)
        mpc = MPC(model, N=3, Nu=2, No=1, Qy=1.5, Qu=0.125, limits=lim)
    else:
        model = ARXModel(**_MIMO)
        lim = Limits(du_min=[-1.0, -1.0], du_max=[0.25, 0.25], u_min=[-1.0, -1.0],
                     u_max=[2.0, 1.5], y_min=[-0.25, -0.25], y_max=[0.5, 0.5])
        mpc = MPC(model, N=4, Nu=2, No=2, Qy=1.0, Qu=0.05078125, limits=lim)
    v = np.zeros((40, 1))
    v[1:] = 1.0
    inv.assert_backends_agree(mpc, ["daqp", backend], model, 40, reference=0.0,
                              measured_disturbance=v)


# Found by the dev profile (and there on the tree before this session's step changes too):
# over-actuated 2 x 3, N = 12, Nu = 1, a measured disturbance stepping to 1 at k = 1; the
# loop comes to rest with u_0 and u_2 on their lower limits and both outputs off target
# (|w - y| = 1.55), every step a verified QP plan with du = 0.  The harness judged the
# steady state allowed by the limits; a stuck constrained equilibrium of the one-move
# horizon, or a steady-state test that misses the disturbance: not resolved.
_AV = [[[-1.953368632565967, 0.0], [0.0, 0.0]], [[1.2891843162829835, 0.0], [0.0, 0.0]],
       [[-0.28125, 0.0], [0.0, 0.0]]]
_BV1 = [[-0.2577195024705511, -0.008955428486712349, -0.005484057555107546],
        [0.13608276348795434, 0.28721347895177635, -0.10050378152592121]]
_BV2 = [[0.1511360983307394, -0.008955428486712349, -0.005484057555107546],
        [0.13608276348795434, 0.28721347895177635, -0.10050378152592121]]
_BVV = [[[-0.018188561239005512], [-0.3333333333333333]]] * 3


@needs_qp
@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "over-actuated, Nu = 1, a measured disturbance step: at rest with two inputs on their "
    "limits and |w - y| = 1.55, every plan verified; found by the dev profile"))
def test_offset_free_with_limits_and_a_measured_disturbance_on_two_limits():
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    model = ARXModel(A=_AV, B=[_BV1, _BV2, _BV2], Bv=_BVV)
    v = np.ones((80, 1))
    v[0] = 0.0
    s = Scenario(model=model, plant=model, tuning=Tuning(N=12, Nu=1, No=0, Qy=1.0, Qu=1.0),
                 steps=80, reference=np.zeros((80, 2)), input_disturbance=np.zeros((80, 3)),
                 output_disturbance=np.zeros((80, 2)), measured_disturbance=v,
                 limits=Limits(du_min=-1.0, du_max=1.0, u_min=[-1.0, -1.0, -1.603022689155527],
                               u_max=[2.224744871391589, 1.3692744729379986, 1.0]))
    inv.assert_offset_free(s.mpc(solver="daqp"), s.plant, **s.signals)
