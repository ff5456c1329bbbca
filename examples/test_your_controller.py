"""
Test your own controller
========================

Check your own model and tuning with ofmpc's property harness, in a few lines of pytest.
Run it with::

    pip install "ofmpc[test,daqp]"
    pytest examples/test_your_controller.py    # or: python examples/test_your_controller.py

Replace the four definitions under "your set-up" by yours.  Every ``inv.assert_*`` raises
an ``AssertionError`` that names the step and the numbers when the property fails.
"""

from __future__ import annotations

import sys

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ofmpc
from ofmpc.testing import invariants as inv
from ofmpc.testing import strategies as sts

# -- your set-up --------------------------------------------------------------------------
MODEL = ofmpc.ARXModel.from_control(control.tf([1], [1, 2, 1]), dt=0.1)  # eq. (33) -> (34)
TUNING = {"N": 10, "Nu": 10, "Qy": 1.0, "Qu": 0.1}
LIMITS = ofmpc.Limits(du_min=-0.5, du_max=0.5, u_min=-2.0, u_max=3.0, y_max=2.2)
PLANT = control.tf([1.2], [1, 2.4, 1])  # the real system: other gain, other poles

QP = ofmpc.solvers.default_qp_backend()  # limits need a QP backend (DAQP first)
needs_qp = pytest.mark.skipif(QP is None, reason='no QP backend: pip install "ofmpc[daqp]"')


def controller(**options):
    return ofmpc.MPC(MODEL, **TUNING, **options)


# -- the checks -------------------------------------------------------------------------------
def test_predictions_are_the_models_own():
    rng = np.random.default_rng(0)
    plan, past_u = rng.normal(size=(TUNING["Nu"], 1)), rng.normal(size=(MODEL.n, 1))
    inv.assert_predictor_consistent(controller().predictor, plan, past_u)


def test_offset_free_on_the_real_plant():
    inv.assert_offset_free(controller(), PLANT, reference=1.0, input_disturbance=0.3)


@settings(max_examples=20, deadline=None)
@given(w=st.floats(-1.0, 2.0), d_in=st.floats(-0.3, 0.3), d_out=st.floats(-0.2, 0.2))
def test_offset_free_over_the_operating_range(w, d_in, d_out):
    inv.assert_offset_free(
        controller(), PLANT, reference=w, input_disturbance=d_in, output_disturbance=d_out
    )


@settings(max_examples=20, deadline=None)
@given(plant=sts.mismatched_plants(controller(), max_gain_error=0.3, max_pole_shift=0.05))
def test_offset_free_for_any_plant_within_30_percent_gain_error(plant):
    inv.assert_offset_free(controller(), plant, reference=1.0, input_disturbance=0.2)


def test_bookkeeping_and_rejected_steps():
    inv.assert_incremental_bookkeeping(controller(), PLANT, 1000, reference=1.0, noise=0.01)
    mpc = controller()
    ofmpc.simulate(mpc, PLANT, 20, reference=1.0)
    inv.assert_rejected_step_leaves_state(mpc, y=0.9, w=1.0)


@needs_qp
def test_limits_hold_and_the_steady_state_is_still_reached():
    inv.assert_limits_respected(controller(limits=LIMITS), PLANT, 200, reference=2.0)
    inv.assert_offset_free(controller(limits=LIMITS), PLANT, reference=2.0, input_disturbance=0.3)


@needs_qp
def test_every_installed_backend_gives_the_same_plan():
    backends = [b for b in ofmpc.available_backends() if b != "qr"]
    inv.assert_unconstrained_equivalence(controller(), backends, PLANT, 50, reference=1.0)
    inv.assert_backends_agree(
        controller(limits=LIMITS), backends, PLANT, 50, reference=2.0, allow_fallback=["osqp"]
    )


if __name__ == "__main__":  # `python examples/test_your_controller.py [--out DIR]` (nox)
    import subprocess

    sys.exit(
        subprocess.call([sys.executable, "-m", "pytest", __file__, "-q", "-p", "no:cacheprovider"])
    )
