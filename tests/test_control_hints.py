"""A python-control system where an ofmpc model belongs, horizons under other tools' names,
and a discrete system at another period: each gets a hint saying what to do instead.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

import ofmpc
from ofmpc._validation import (
    HORIZON_ALIASES,
    check_horizon_aliases,
    from_control_hint,
    is_control_system,
)
from ofmpc.exceptions import ConfigurationError, InvalidOptionError
from ofmpc.plants import ControlPlant

TF = control.tf([1.0], [1.0, 2.0, 1.0])
TF_DISCRETE = control.c2d(TF, 0.1)
SYSTEMS = [TF, control.ss(TF), TF_DISCRETE]


@pytest.mark.parametrize("sys", SYSTEMS)
def test_arx_model_from_a_control_system_points_to_from_control(sys):
    hint = (r"python-control \w+ is not an ofmpc.ARXModel; "
            r"convert it with ofmpc.ARXModel.from_control")
    with pytest.raises(ConfigurationError, match="ARXModel: a " + hint):
        ofmpc.ARXModel(sys, dt=0.1)
    with pytest.raises(ConfigurationError, match=hint):
        ofmpc.ARXModel(a=[-0.5], b=sys)
    with pytest.raises(ConfigurationError, match=hint):
        ofmpc.ARXModel(A=sys, B=[[[1.0]]])


def test_the_hint_says_whether_dt_is_needed():
    assert "from_control(sys, dt=...)" in from_control_hint(TF)
    assert "give dt" in from_control_hint(TF)
    assert "from_control(sys) (it is sampled at its dt=0.1)" in from_control_hint(TF_DISCRETE)


@pytest.mark.parametrize("sys", SYSTEMS)
def test_simulate_with_a_control_system_as_controller_points_to_from_control(sys, paper_model):
    with pytest.raises(
        ConfigurationError,
        match=r"controller: expected an ofmpc.MPC .*the first argument is the controller, "
        r"built on a model: .*ofmpc.ARXModel.from_control\(sys.*simulate\(ofmpc.MPC\(model",
    ):
        ofmpc.simulate(sys, paper_model, 10)


def test_adaptive_mpc_with_a_control_system_points_to_from_control():
    with pytest.raises(ConfigurationError, match=r"model: expected an ofmpc.ARXModel or None, "
                       r"found TransferFunction; .*ofmpc.ARXModel.from_control\(sys, dt=\.\.\.\)"):
        ofmpc.AdaptiveMPC(TF, N=10)


def test_state_space_model_from_a_control_system_points_to_from_control():
    with pytest.raises(ConfigurationError,
                       match=r"StateSpaceModel: a python-control StateSpace is not a matrix A; "
                       r"convert it with ofmpc.StateSpaceModel.from_control\(sys, dt=\.\.\.\)"):
        ofmpc.StateSpaceModel(control.ss(TF), np.ones((2, 1)), np.ones((1, 2)))


def test_is_control_system():
    assert all(is_control_system(s) for s in SYSTEMS)
    assert not is_control_system(ofmpc.ARXModel(a=[-0.5], b=[1.0]))
    assert not is_control_system(np.eye(2))


@pytest.mark.parametrize(
    "build",
    [lambda dt: ofmpc.ARXModel.from_control(TF_DISCRETE, dt=dt),
     lambda dt: ofmpc.StateSpaceModel.from_control(control.ss(TF_DISCRETE), dt=dt),
     lambda dt: ControlPlant(TF_DISCRETE, dt=dt)],
)
def test_discrete_system_at_another_period_says_what_to_do(build):
    with pytest.raises(ConfigurationError) as info:
        build(0.2)
    msg = str(info.value)
    assert "dt=0.2 does not match the sampling period of the discrete sys (sys.dt=0.1)" in msg
    assert "leave dt out to use sys.dt=0.1" in msg
    assert "give sys in continuous time (it is then discretised exactly at dt)" in msg
    assert "dt=None or the same value" not in msg
    build(0.1)  # the same period is accepted
    build(None)


@pytest.mark.parametrize(("name", "ours"), sorted(HORIZON_ALIASES.items()))
def test_horizon_under_another_name_names_ours(name, ours):
    what = "prediction" if ours == "N" else "control"
    with pytest.raises(InvalidOptionError,
                       match=rf"MPC: unknown option '{name}'; the {what} horizon is {ours} here "
                       rf"\(as in the paper\): MPC\(model, {ours}=10\)"):
        check_horizon_aliases({name: 10})
    check_horizon_aliases({"fast_path": True})  # ofmpc's own options pass


def test_mpc_with_a_control_system_points_to_from_control():
    with pytest.raises(ConfigurationError, match=r"model: a python-control TransferFunction is "
                       r"not an ofmpc.ARXModel; convert it with "
                       r"ofmpc.ARXModel.from_control\(sys, dt=\.\.\.\)"):
        ofmpc.MPC(control.tf([1.0], [1.0, 2.0, 1.0]), N=10)


@pytest.mark.parametrize(("name", "ours"), [("Np", "N"), ("Nc", "Nu")])
def test_mpc_horizon_under_matlab_name_names_ours(paper_model, name, ours):
    with pytest.raises(InvalidOptionError, match=rf"MPC: unknown option '{name}'; the \w+ "
                       rf"horizon is {ours} here \(as in the paper\): MPC\(model, {ours}=5\)"):
        ofmpc.MPC(paper_model, **{name: 5})
