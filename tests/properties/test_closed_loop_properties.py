"""Closed-loop properties without limits: offset-free tracking, eq. (32) bookkeeping,
rejected steps.  (With limits: test_limit_properties.py.)"""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from ofmpc.testing import invariants as inv
from ofmpc.testing import strategies as sts

from .conftest import examples


@examples(15)
@given(sts.scenarios())
def test_offset_free_under_mismatch_and_step_disturbances(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(10)
@given(sts.scenarios(max_delay=2, max_order=2))
def test_offset_free_with_dead_time(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(10)
@given(sts.scenarios(ny=2, nu=3, max_order=2, constant_signals=True))
def test_offset_free_over_actuated(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(10)
@given(sts.scenarios(steps=300), st.integers(0, 2**16))
def test_incremental_bookkeeping(s, seed):
    inv.assert_incremental_bookkeeping(s.mpc(), s.plant, 300, noise=0.01, seed=seed, **s.signals)


@examples(10)
@given(sts.scenarios(steps=20), st.integers(0, 15))
def test_rejected_steps_leave_the_state_unchanged(s, k):
    from ofmpc import simulate

    mpc = s.mpc()
    traj = simulate(mpc, s.plant, k + 1, reset=True, **s.signals)
    inv.assert_rejected_step_leaves_state(mpc, traj.y[-1], traj.w[-1])


@examples(10)
@given(sts.scenarios(noise_filter=True))
def test_offset_free_with_a_noise_filter(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(5)
@given(sts.scenarios(ny=2, nu=3, max_order=2, constant_signals=True, noise_filter=True))
def test_offset_free_over_actuated_with_a_noise_filter(s):
    inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


@examples(5)
@given(sts.scenarios(steps=300, noise_filter=True), st.integers(0, 2**16))
def test_incremental_bookkeeping_with_a_noise_filter(s, seed):
    inv.assert_incremental_bookkeeping(s.mpc(), s.plant, 300, noise=0.01, seed=seed, **s.signals)


@examples(5)
@given(sts.scenarios(steps=20, noise_filter=True), st.integers(0, 15))
def test_rejected_steps_leave_the_state_unchanged_with_a_noise_filter(s, k):
    from ofmpc import simulate

    mpc = s.mpc()
    traj = simulate(mpc, s.plant, k + 1, reset=True, **s.signals)
    inv.assert_rejected_step_leaves_state(mpc, traj.y[-1], traj.w[-1])
