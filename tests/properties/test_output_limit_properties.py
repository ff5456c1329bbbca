"""Soft output limits never turn a converging mismatched loop into an oscillation."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

import ofmpc
from ofmpc.testing import strategies as sts

from .conftest import examples

STEPS = 300


def _tail(traj: ofmpc.Trajectory, n: int = 60) -> tuple[float, float]:
    """(largest |e|, range of y) over the last ``n`` samples."""
    e = np.abs(traj.e[-n:, 0]).max()
    y = traj.y_true[-n:, 0]
    return float(e), float(y.max() - y.min())


@examples(12)
@given(data=st.data())
def test_a_soft_limit_with_margin_never_makes_a_converging_loop_oscillate(data):
    """SISO models, stabilising tunings and mismatched plants drawn by ofmpc.testing;
    the unconstrained loop converges to a unit step (else the draw is discarded).  A soft
    ``y_max`` the set point respects by a margin (2 % to 50 %) must leave a loop that still
    converges, to the set point, with no sustained oscillation."""
    model = data.draw(sts.arx_models(ny=1, nu=1, max_order=3, max_delay=2))
    tuning = data.draw(sts.tunings(model, max_N=20, max_Nu=5, max_No=0, settle=0.05))
    free = tuning.mpc(model)
    plant = data.draw(sts.mismatched_plants(free, max_gain_error=0.1, max_pole_shift=0.05))
    traj = ofmpc.simulate(free, plant, STEPS, reference=1.0)
    e_free, _ = _tail(traj)
    assume(e_free < 1e-6)  # the unconstrained loop converges
    margin = data.draw(st.floats(0.02, 0.5))
    limited = tuning.mpc(model, limits=ofmpc.Limits(y_max=1.0 + margin), solver="daqp")
    traj = ofmpc.simulate(limited, plant, STEPS, reference=1.0)
    e, spread = _tail(traj)
    assert np.all(np.isin(traj.path, ["fast", "qp"])), set(traj.path)
    assert e < 1e-6 and spread < 1e-6, (e, spread, traj.y_true[-5:, 0])
