"""The existing invariants over move-blocked horizons (``Nu`` as block lengths, issue 12).

The scenarios are those of test_closed_loop_properties.py and test_limit_properties.py
with ``blocked=True``: the same properties must hold when the input may change only at
the start of each block.
"""

from __future__ import annotations

from hypothesis import event, given
from hypothesis import strategies as st

from ofmpc import Predictor, simulate
from ofmpc.testing import invariants as inv
from ofmpc.testing import strategies as sts
from ofmpc.testing._runs import rebuild

from .conftest import FALLS_BACK, NATIVE_QP, QP_SOLVERS, WARM_STARTED, examples, needs_qp, solver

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
    inv.assert_offset_free(s.mpc(solver=solver(backend)), s.plant, **s.signals)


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
