"""The existing invariants over move-blocked horizons (``Nu`` as block lengths, issue 12).

The scenarios are those of test_closed_loop_properties.py and test_limit_properties.py
with ``blocked=True``: the same properties must hold when the input may change only at
the start of each block.
"""

from __future__ import annotations

import pytest
from hypothesis import event, given
from hypothesis import strategies as st

from ofmpc import Predictor, simulate
from ofmpc.testing import invariants as inv
from ofmpc.testing import strategies as sts
from ofmpc.testing._runs import rebuild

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


def _rebuilt_keeps_the_blocks(mpc):
    """The comparisons run on controllers rebuilt from ``mpc``: they must be blocked too."""
    assert rebuild(mpc).predictor.blocks == mpc.predictor.blocks


@st.composite
def blocked_predictor_cases(draw, max_delay=0):
    model = draw(sts.arx_models(max_delay=max_delay))
    h = draw(sts.blocked_horizons(model, max_N=15))
    form = draw(st.sampled_from(["incremental", "positional"]))
    pred = Predictor(model, h.N, h.Nu, form)
    past = draw(sts.input_sequences(model.nu, model.n + draw(st.integers(0, 3))))
    plan = draw(sts.input_sequences(model.nu, len(h.Nu)))
    initial_y = draw(sts.input_sequences(model.ny, model.n, max_abs=2.0))
    return pred, plan, past, initial_y


@examples(30)
@given(blocked_predictor_cases(max_delay=2))
def test_blocked_predictions_equal_the_models_simulation(case):
    pred, plan, past, initial_y = case
    inv.assert_predictor_consistent(pred, plan, past, initial_y=initial_y)


@examples(15)
@given(sts.scenarios(blocked=True))
def test_offset_free_with_move_blocking(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(8)
@given(sts.scenarios(ny=2, nu=3, max_order=2, constant_signals=True, blocked=True))
def test_offset_free_over_actuated_with_move_blocking(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(8)
@given(sts.scenarios(steps=300, blocked=True), st.integers(0, 2**16))
def test_incremental_bookkeeping_with_move_blocking(s, seed):
    inv.assert_incremental_bookkeeping(s.mpc(), s.plant, 300, noise=0.01, seed=seed, **s.signals)


@examples(8)
@given(sts.scenarios(steps=20, blocked=True), st.integers(0, 15))
def test_rejected_steps_leave_a_blocked_controller_unchanged(s, k):
    mpc = s.mpc()
    traj = simulate(mpc, s.plant, k + 1, reset=True, **s.signals)
    inv.assert_rejected_step_leaves_state(mpc, traj.y[-1], traj.w[-1])


@needs_qp
@examples(12)
@given(sts.scenarios(limits=ALL_LIMITS, blocked=True), native)
def test_limits_hold_with_move_blocking(s, backend):
    report = inv.assert_limits_respected(s.mpc(solver=solver(backend)), s.plant, s.steps,
                                         allow_fallback=backend in FALLS_BACK, **s.signals)
    event(f"limits active: {'yes' if report.active_steps else 'no'}")


@needs_qp
@examples(8)
@given(sts.scenarios(limits=("du", "u"), form="positional", mismatch=False, blocked=True), native)
def test_limits_hold_positional_with_move_blocking(s, backend):
    inv.assert_limits_respected(s.mpc(solver=solver(backend)), s.plant, s.steps,
                                allow_fallback=backend in FALLS_BACK, **s.signals)


@needs_qp
@examples(10)
@given(sts.scenarios(limits=("du", "u"), settle=0.2, blocked=True), native)
def test_offset_free_with_limits_and_move_blocking(s, backend):
    offset_free_with_limits(s.mpc(solver=solver(backend)), s.plant, **s.signals)


@needs_qp
@examples(6)
@given(sts.scenarios(limits=ALL_LIMITS, steps=40, blocked=True))
def test_backends_agree_with_move_blocking(s):
    _rebuilt_keeps_the_blocks(s.mpc())
    inv.assert_backends_agree(s.mpc(), QP_SOLVERS, s.plant, 40, allow_fallback=FALLS_BACK,
                              **s.signals)


@needs_qp
@examples(6)
@given(sts.scenarios(limits=ALL_LIMITS, steps=40, blocked=True),
       st.sampled_from(WARM_STARTED or ["none"]))
def test_warm_start_does_not_change_a_blocked_answer(s, backend):
    _rebuilt_keeps_the_blocks(s.mpc())
    inv.assert_warm_start_invariant(s.mpc(solver=solver(backend)), s.plant, 40,
                                    allow_fallback=FALLS_BACK, **s.signals)


# -- found by the properties (HYPOTHESIS_PROFILE=dev) ----------------------------------------
# A blocked horizon whose first block is 7 samples long, 3 inputs of which the third acts
# only as a small offset: the Hessian is flat along a direction (curvature ~0.1), and
# OSQP's point passes the optimality check (KKT to kkt_tol = 1e-9) while its tracking
# objective is 1.6e-10 above DAQP's (the one tolerance table allows 1e-10).  The same
# class of case fails the warm-start property (objectives 1.1e-10 apart).  Kept until the
# check (or the tolerance table) resolves flat directions consistently.
_FLAT_A = [[[0.5809555765017587, -0.03598247101426538],
            [0.13863712527004912, -0.5475329837884445]],
           [[-2.1527455595142266e-17, 1.7454162479134703e-16],
            [-6.724927004441281e-16, 5.452477561831573e-15]],
           [[0.0, 0.0], [0.0, 0.0]]]
_FLAT_B = [[[0.1423298850817834, -0.07755051009426625, -0.11863072491986124],
            [-0.189751629452352, 0.06909329137396057, 5.919309307530975e-49]],
           [[0.1423298850817834, -0.07755051009426625, 0.05931536245992893],
            [0.27087573418289035, -0.08989916202896357, 5.919309307530975e-49]],
           [[0.5058180180854872, 0.13710978460120257, 0.059315362459932304],
            [-0.011805542072561799, 0.24703937875375076, 5.919309307530975e-49]]]
_FLAT_PLANT_A = [[[0.56864330912023, -0.03521988980824024],
                  [0.13569897057393673, -0.5359290457778949]],
                 [[-2.0624656271578005e-17, 1.6722185306546816e-16],
                  [-6.442902985216333e-16, 5.2238163978210135e-15]],
                 [[0.0, 0.0], [0.0, 0.0]]]
_FLAT_PLANT_B = [[[0.14420741783512198, -0.07567297734092766, -0.11675319216652263],
                  [-0.18554486431108452, 0.07330005651522804, 0.00420676514126747]],
                 [[0.13800330952950376, -0.08187708564654585, 0.05498878690764933],
                  [0.26456596771960134, -0.09620892849225253, -0.006309766463288966]],
                 [[0.4813342392196386, 0.11262600573535389, 0.03483158359408362],
                  [-0.020006993542530722, 0.23883792728378184, -0.008201451469968925]]]


@needs_qp
@pytest.mark.skipif("osqp" not in QP_SOLVERS, reason="the case is OSQP's")
def test_backends_agree_on_a_flat_blocked_horizon():
    """Found by the dev profile: a flat direction of a blocked horizon; OSQP's plan passed
    the KKT check with a tracking objective 1.6e-10 above DAQP's (the agreement allows
    1e-10), and its last iterate at step 1 fell back.  A strict xfail until the check
    solved dependent active sets on independent rows, required each row of the set to
    hold and tried wider guesses (ofmpc.refine)."""
    import numpy as np

    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    k = np.arange(40)[:, None]
    s = Scenario(
        model=ARXModel(A=_FLAT_A, B=_FLAT_B), plant=ARXModel(A=_FLAT_PLANT_A, B=_FLAT_PLANT_B),
        tuning=Tuning(N=10, Nu=(7, 1, 1, 1), No=0, Qy=1.8872394965786965,
                      Qu=0.34350206313075227),
        steps=40, reference=np.zeros((40, 2)), input_disturbance=np.zeros((40, 3)),
        output_disturbance=np.where(k >= 1, 0.14552362390791673, 0.0) * np.ones((40, 2)),
        limits=Limits(du_min=-0.05, du_max=0.05,
                      u_min=[-0.360152257564625, -0.3683203868040645, -0.05],
                      u_max=[0.05, 0.05, 0.07355420143245137], y_min=-0.05,
                      y_max=0.19552362390791672))
    inv.assert_backends_agree(s.mpc(), ["daqp", "osqp"], s.plant, 40,
                              allow_fallback=FALLS_BACK, **s.signals)


# Found by the dev profile: over-actuated 2 x 3, N = 3, blocks (2, 1), u_0 resting on its
# upper limit.  The loop settles, but slowly: |w - y| was still 2.1e-6 after the 142
# samples the harness sized from the unconstrained loop (bound 1e-6), with the plans
# verified on every step; the active limit leaves the slower rate of the law on that
# active set.  A strict xfail until the harness measured the tail's rate and ran on for it.
_Z = [[0.0, 0.0], [0.0, 0.0]]
_B1 = [[0.13608276348795434, -0.22881973810254064, -0.08908708063747478],
       [0.06804138174397717, 0.14547859349066158, 0.0445435403187374]]
_B2 = [[0.13608276348795434, 0.05985539649227222, -0.08908708063747478],
       [0.06804138174397717, 0.14547859349066158, 0.0445435403187374]]


@needs_qp
def test_offset_free_with_an_active_limit_and_blocks_settles_slowly():
    import numpy as np

    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    model = ARXModel(A=[_Z, _Z, _Z], B=[_B1, _B2, _B2])
    s = Scenario(model=model, plant=model, tuning=Tuning(N=3, Nu=(2, 1), No=0, Qy=1.0, Qu=1.0),
                 steps=80, reference=np.ones((80, 2)), input_disturbance=np.zeros((80, 3)),
                 output_disturbance=np.zeros((80, 2)),
                 limits=Limits(du_min=-1.0, du_max=1.0, u_min=[-1.0, -1.0, -1.534522483824849],
                               u_max=[2.5744897427831788, 1.4343073414159542, 0.125]))
    report = inv.assert_offset_free(s.mpc(), s.plant, **s.signals)
    assert report.steps > 142 and "lengthened" in report.notes[0]
    # the rate measured in the tail, not a longer run for every case: sized as before
    with pytest.raises(AssertionError, match="offset-free tracking failed"):
        inv.assert_offset_free(s.mpc(), s.plant, steps=142, **s.signals)


# Found by the nightly profile: over-actuated 2 x 3, N = 9, blocks (6, 1, 1, 1), u_0 on its
# upper limit.  The loop comes to rest off its target, but geometrically (|du| 1.4e-9 after
# the 155 samples sized from the unconstrained loop, at rest only near 300): not yet at rest,
# so the harness could not diagnose it and failed it as a fault.  It now runs on until the
# moves rest, then proves the constrained equilibrium of the horizon; N = 20 reaches the
# target.
_A3 = [[[0.0, 0.0], [0.0, -1.4533686325659672]], [[0.0, 0.0], [0.0, 0.5625]], _Z]
_C1 = [[0.4714045207910315, 0.2721655269759086, -0.38490017945975047],
       [0.0, -0.24286860440690855, 0.021002341455023606]]
_C3 = [_C1[0], [0.0, 0.5748425971956724, 0.021002341455023606]]


@needs_qp
def test_a_loop_coming_to_rest_off_target_on_its_limits_is_diagnosed():
    import numpy as np

    from ofmpc import MPC, ARXModel, Limits
    from ofmpc.testing import StalledOnLimits

    model = ARXModel(A=_A3, B=[_C1, _C1, _C3])
    lim = Limits(du_min=-1.0, du_max=1.0, u_min=-1.0,
                 u_max=[1.3535533905932735, 2.020620726159657, 1.2886751345948122])

    def mpc(N):
        return MPC(model, N=N, Nu=(6, 1, 1, 1), Qy=1.0, Qu=0.5, limits=lim)

    w = np.array([1.0, 1.0])
    with pytest.raises(StalledOnLimits, match=r"inputs \[0\] on an amplitude limit"):
        inv.assert_offset_free(mpc(9), model, reference=w)
    # sized as before: given the 155 samples, the loop is not at rest, an ordinary failure
    with pytest.raises(AssertionError, match="offset-free tracking failed") as exc:
        inv.assert_offset_free(mpc(9), model, reference=w, steps=155)
    assert not isinstance(exc.value, StalledOnLimits)
    report = inv.assert_offset_free(mpc(20), model, reference=w)
    assert np.abs(report.trajectory.e[-1]).max() <= 1e-6  # (assert_offset_free passed)
