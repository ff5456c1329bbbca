"""Careless inputs to simulate, signals and the model metadata: a clear error or hint each.

Each error is a project exception (``ofmpc.OFMPCError``, also a ``ValueError``) whose
message names the argument and what was expected.
"""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

import ofmpc
from ofmpc import signals
from ofmpc.exceptions import ConfigurationError, DimensionError, NonFiniteError
from ofmpc.signals import ShortSignalWarning


@pytest.fixture
def mpc(paper_model):
    return ofmpc.MPC(paper_model, N=10, Qu=0.1)


@pytest.mark.parametrize("noise", [-0.1, [-0.1], -1e-12])
def test_negative_noise_is_refused(mpc, paper_model, noise):
    with pytest.raises(ConfigurationError, match=r"noise: expected a standard deviation >= 0"):
        ofmpc.simulate(mpc, paper_model, 10, noise=noise)


@pytest.mark.parametrize(
    ("noise", "error", "match"),
    [([0.1, 0.2], DimensionError, r"noise: expected a scalar or shape \(1,\)"),
     (np.nan, NonFiniteError, "noise: expected finite"),
     ("0.1", DimensionError, "noise: expected real numbers")],
)
def test_noise_of_the_wrong_kind_is_refused(mpc, paper_model, noise, error, match):
    with pytest.raises(error, match=match):
        ofmpc.simulate(mpc, paper_model, 10, noise=noise)


def test_zero_noise_is_no_noise(mpc, paper_model):
    tr = ofmpc.simulate(mpc, paper_model, 10, reference=1.0, noise=0.0)
    np.testing.assert_array_equal(tr.y, tr.y_true)


@pytest.mark.parametrize("name", ["reference", "input_disturbance", "output_disturbance"])
def test_signal_array_shorter_than_the_run_is_said(mpc, paper_model, name):
    """Held with a word by default; refused with hold_last=False; silent with True."""
    with pytest.warns(
        ShortSignalWarning, match=rf"{name}: an array of 50 samples for a run of 80 steps.*"
        r"hold_last=True"
    ):
        ofmpc.simulate(mpc, paper_model, 80, **{name: np.ones(50)})
    with pytest.raises(ConfigurationError, match=rf"{name}: an array of 50 samples"):
        ofmpc.simulate(mpc, paper_model, 80, hold_last=False, **{name: np.ones(50)})


def test_the_warning_points_at_the_callers_line(mpc, paper_model):
    with pytest.warns(ShortSignalWarning) as record:
        ofmpc.simulate(mpc, paper_model, 20, reference=np.ones(10))
    assert record[0].filename == __file__


def test_hold_last_is_the_explicit_opt_in(mpc, paper_model):
    ref = np.r_[np.zeros(10), np.ones(40)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tr = ofmpc.simulate(mpc, paper_model, 80, reference=ref, hold_last=True)
        full = ofmpc.simulate(mpc, paper_model, 50, reference=ref, hold_last=False)
        one = ofmpc.simulate(mpc, paper_model, 5, reference=np.array([1.0]))  # a constant
    np.testing.assert_array_equal(tr.w[:, 0], np.r_[ref, np.ones(30)])
    np.testing.assert_array_equal(full.w[:, 0], ref)  # exactly long enough: fine
    np.testing.assert_array_equal(one.w[:, 0], np.ones(5))
    with pytest.raises(ConfigurationError, match="hold_last: expected True, False or None"):
        ofmpc.simulate(mpc, paper_model, 5, hold_last="yes")


def test_a_sum_of_signals_keeps_the_shortest_record(mpc, paper_model):
    sig = signals.as_signal(np.ones(20), 0.1, "reference") + signals.step(1.0, 0.5)
    assert sig.length == 20
    with pytest.raises(ConfigurationError, match="20 samples for a run of 30"):
        ofmpc.simulate(mpc, paper_model, 30, reference=sig, hold_last=False)


def test_signal_with_the_wrong_number_of_channels(mpc, paper_model):
    with pytest.raises(DimensionError, match=r"reference: expected one value per sample"):
        ofmpc.simulate(mpc, paper_model, 10, reference=np.ones((10, 2)))
    with pytest.raises(DimensionError, match=r"u0: expected a scalar or shape \(1,\)"):
        ofmpc.simulate(mpc, paper_model, 10, u0=[0.0, 1.0])


def test_plant_on_another_period_gets_advice_simulate_can_follow(mpc):
    discrete = control.c2d(control.tf([1], [1, 2, 1]), 0.2)
    with pytest.raises(ConfigurationError) as info:
        ofmpc.simulate(mpc, discrete, 10)
    msg = str(info.value)
    assert "sampled every 0.2 s, the controller every 0.1 s" in msg
    assert "continuous-time" in msg and "ARXModel.from_control(sys, dt=0.2)" in msg
    assert "dt=None" not in msg  # simulate has no dt argument
    slow = ofmpc.ARXModel(a=[-0.5], b=[1.0], dt=0.5)
    with pytest.raises(ConfigurationError, match="sampled every 0.5 s"):
        ofmpc.simulate(mpc, slow, 10)


def test_swapped_controller_and_plant_get_a_hint(mpc, paper_model):
    with pytest.raises(ConfigurationError, match="the first argument is the controller"):
        ofmpc.simulate(paper_model, mpc, 10)
    with pytest.raises(ConfigurationError, match="the first argument is the controller"):
        ofmpc.simulate(control.tf([1], [1, 1]), paper_model, 10)


@pytest.mark.parametrize("steps", [0, 10.0, "10", True])
def test_steps_must_be_a_positive_integer(mpc, paper_model, steps):
    with pytest.raises(ConfigurationError, match="steps: expected an integer >= 1"):
        ofmpc.simulate(mpc, paper_model, steps)


def test_signals_refuse_careless_values():
    with pytest.raises(NonFiniteError, match="levels"):
        signals.steps([1.0], [np.nan])
    with pytest.raises(DimensionError, match="same number of channels"):
        signals.steps([1.0, 2.0], [[1.0, 2.0], [1.0, 2.0, 3.0]])
    with pytest.raises(ConfigurationError, match="start <= stop"):
        signals.ramp(1.0, start=5.0, stop=1.0)
    with pytest.raises(NonFiniteError, match="reference"):
        signals.as_signal([1.0, np.inf], 0.1, "reference")
    with pytest.raises(ConfigurationError, match="period"):
        signals.sinusoid(1.0, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [({"input_names": ["a", "b"]}, DimensionError, "input_names: expected 1 names"),
     ({"output_names": [""]}, ConfigurationError, "output_names: expected non-empty"),
     ({"output_names": [3]}, ConfigurationError, "output_names: expected non-empty strings"),
     ({"time_unit": ""}, ConfigurationError, "time_unit: expected a non-empty string"),
     ({"time_unit": 60}, ConfigurationError, "time_unit")],
)
def test_model_metadata_is_validated(kwargs, error, match):
    with pytest.raises(error, match=match):
        ofmpc.ARXModel(a=[-0.5], b=[1.0], dt=0.1, **kwargs)


def test_model_metadata_defaults_and_propagation():
    m = ofmpc.ARXModel(A=[np.eye(2) * -0.5], B=[np.eye(2)], dt=0.1)
    assert m.input_names == ("u1", "u2") and m.output_names == ("y1", "y2")
    assert m.time_unit == "s"
    named = ofmpc.ARXModel(a=[-0.5], b=[1.0], dt=2.0, time_unit="min", input_names="valve")
    assert named.input_names == ("valve",)
    assert named.with_delay(2).metadata() == named.metadata()
    with pytest.raises(ConfigurationError, match="distinct"):
        ofmpc.ARXModel(A=[np.eye(2) * -0.5], B=[np.eye(2)], input_names=["a", "a"])
