"""Every configuration error, table-driven: the exception class and its message.

Each message names the argument, what was expected and what was found (issue 6, item 1).
The rows are grouped as the issue lists them: model coefficients, an ill-posed predictor,
weights, horizons, limits, options, solvers.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import ofmpc
from ofmpc import MPC, ARXModel, Limits
from ofmpc.exceptions import (
    BackendNotAvailable,
    ConfigurationError,
    DimensionError,
    IllPosedProblemError,
    InfeasibleLimitsError,
    InvalidOptionError,
    NonFiniteError,
    OFMPCError,
    UnknownSolverError,
)
from ofmpc.solvers import default_qp_backend

PAPER = {"a": [-1.81, 0.82], "b": [0.0047, 0.0044], "dt": 0.1}
HAS_QP = default_qp_backend() is not None


def paper(**kwargs):
    return MPC(ARXModel(**PAPER), **kwargs)


def mimo(**kwargs):
    A = [np.diag([-0.5, -0.3])]
    B = [np.array([[1.0, 0.2, 0.0], [0.1, 1.0, 0.5]])]
    return MPC(ARXModel(A=A, B=B, dt=0.1), **kwargs)


# (id, call, exception, regex on the message)
CASES = [
    # -- model coefficients -----------------------------------------------------------------
    (
        "a NaN",
        lambda: ARXModel(a=[-1.8, np.nan], b=[1.0]),
        NonFiniteError,
        r"^a: expected finite values, found nan at index \(1,\)",
    ),
    (
        "b inf",
        lambda: ARXModel(a=[-0.5], b=[np.inf]),
        NonFiniteError,
        r"^b: expected finite values, found inf",
    ),
    (
        "B NaN (MIMO)",
        lambda: ARXModel(A=[np.eye(2) * 0.1], B=[[[1.0], [np.nan]]]),
        NonFiniteError,
        r"^B: expected finite values, found nan at index \(0, 1, 0\)",
    ),
    (
        "a complex",
        lambda: ARXModel(a=np.array([0.5 + 1j]), b=[1.0]),
        DimensionError,
        r"^a: expected real numbers, found dtype complex128",
    ),
    (
        "a strings",
        lambda: ARXModel(a=["0.5"], b=[1.0]),
        DimensionError,
        r"^a: expected real numbers, found dtype <U3",
    ),
    (
        "b bools",
        lambda: ARXModel(a=[0.5], b=[True]),
        DimensionError,
        r"^b: expected real numbers, found dtype bool",
    ),
    (
        "a int too large",
        lambda: ARXModel(a=[10**400], b=[1.0]),
        DimensionError,
        r"^a: expected real numbers representable as floats, found",
    ),
    (
        "a empty",
        lambda: ARXModel(a=[], b=[1.0]),
        DimensionError,
        r"^a: expected a non-empty 1-D coefficient vector, found shape \(0,\)",
    ),
    (
        "a 2-D",
        lambda: ARXModel(a=[[0.5, 0.1]], b=[1.0]),
        DimensionError,
        r"^a: expected a non-empty 1-D coefficient vector, found shape \(1, 2\)",
    ),
    (
        "A not square",
        lambda: ARXModel(A=np.zeros((1, 2, 3)), B=np.ones((1, 2, 1))),
        DimensionError,
        r"^A: each A_i must be square \(ny x ny\), found \(2, 3\)",
    ),
    (
        "B rows != ny",
        lambda: ARXModel(A=np.zeros((1, 2, 2)), B=np.ones((1, 3, 1))),
        DimensionError,
        r"^B: each B_i must have ny = 2 rows \(as A_i\), found shape \(3, 1\)",
    ),
    (
        "A 4-D",
        lambda: ARXModel(A=np.zeros((1, 1, 2, 2)), B=np.ones((1, 2, 1))),
        DimensionError,
        r"^A: expected a list of matrices \(shape \(n, rows, cols\)\), found shape",
    ),
    (
        "A ragged",
        lambda: ARXModel(A=[np.eye(2), np.eye(3)], B=np.ones((1, 2, 1))),
        DimensionError,
        r"^A: expected a regular array of real numbers, found",
    ),
    (
        "B all zero",
        lambda: ARXModel(a=[0.5], b=[0.0, 0.0]),
        ConfigurationError,
        r"^B: all input coefficients are zero",
    ),
    (
        "a and A",
        lambda: ARXModel(a=[0.5], b=[1.0], A=[[[0.5]]], B=[[[1.0]]]),
        ConfigurationError,
        r"either a=/b= \(SISO\) or A=/B= \(MIMO\)",
    ),
    (
        "dt zero",
        lambda: ARXModel(a=[0.5], b=[1.0], dt=0),
        ConfigurationError,
        r"^dt: expected a positive finite number, found 0",
    ),
    (
        "dt NaN",
        lambda: ARXModel(a=[0.5], b=[1.0], dt=np.nan),
        ConfigurationError,
        r"^dt: expected a positive finite number, found nan",
    ),
    (
        "model not ARX",
        lambda: MPC("model"),
        ConfigurationError,
        r"^model: expected an ofmpc.ARXModel, found str",
    ),
    # -- ill-posed predictor: singular Hessian -----------------------------------------------
    (
        "predictions overflow",
        lambda: MPC(ARXModel(a=[-1e10], b=[1.0]), N=40),
        IllPosedProblemError,
        r"^N: the predictions over N = 40 steps overflow \(the model is unstable, "
        r"largest \|pole\| = 1e\+10\); expected a shorter N",
    ),
    (
        "unstable, huge G",
        lambda: MPC(ARXModel(a=[-2.5], b=[1.0]), N=60),
        IllPosedProblemError,
        r"rank deficient \(smallest \|R_ii\| = 0\.1\); raise Qu",
    ),
    (
        "Qu=0, dead time >= N",
        lambda: MPC(ARXModel(a=[-0.5], b=[0, 0, 0, 1.0]), N=3, Qu=0),
        IllPosedProblemError,
        r"rank deficient \(smallest \|R_ii\| = 0\)",
    ),
    (
        "Qu=0, Nu moves past N - dead time",
        lambda: MPC(ARXModel(a=[-0.5], b=[0, 0, 1.0]), N=5, Nu=5, Qu=0),
        IllPosedProblemError,
        r"rank deficient",
    ),
    ("Qu=0, over-actuated", lambda: mimo(N=5, Qu=0), IllPosedProblemError, r"rank deficient"),
    (
        "Qu=0, an input without effect",
        lambda: MPC(ARXModel(A=[[[-0.5]]], B=[[[1.0, 0.0]]]), N=5, Qu=0),
        IllPosedProblemError,
        r"rank deficient",
    ),
    # -- weights ----------------------------------------------------------------------------
    (
        "Qy negative",
        lambda: paper(Qy=-1.0),
        ConfigurationError,
        r"^Qy: expected non-negative weights, found -1\.0",
    ),
    (
        "Qu negative entry",
        lambda: mimo(Qu=[0.1, -0.1, 0.1]),
        ConfigurationError,
        r"^Qu: expected non-negative weights, found \[ 0\.1 -0\.1  0\.1\]",
    ),
    (
        "Qu wrong length",
        lambda: paper(N=10, Qu=[0.1, 0.2]),
        DimensionError,
        r"^Qu: expected a scalar, shape \(1,\), \(1, 1\) or \(10, 10\), found shape \(2,\)",
    ),
    (
        "Qy wrong matrix",
        lambda: mimo(N=4, Qy=np.ones((3, 3))),
        DimensionError,
        r"^Qy: expected a scalar, shape \(2,\), \(2, 2\) or \(8, 8\), found shape \(3, 3\)",
    ),
    ("Qy NaN", lambda: paper(Qy=np.nan), NonFiniteError, r"^Qy: expected finite weights"),
    ("Qy all zero", lambda: paper(Qy=0.0), ConfigurationError, r"^Qy: all output weights are zero"),
    (
        "Qu complex",
        lambda: paper(Qu=0.1j),
        DimensionError,
        r"^Qu: expected real numbers, found dtype complex128",
    ),
    # -- horizons ---------------------------------------------------------------------------
    ("N zero", lambda: paper(N=0), ConfigurationError, r"^N: expected an integer >= 1, found 0"),
    (
        "N float",
        lambda: paper(N=2.5),
        ConfigurationError,
        r"^N: expected an integer >= 1, found 2\.5",
    ),
    (
        "N str",
        lambda: paper(N="10"),
        ConfigurationError,
        r"^N: expected an integer >= 1, found '10'",
    ),
    (
        "N bool",
        lambda: paper(N=True),
        ConfigurationError,
        r"^N: expected an integer >= 1, found True",
    ),
    (
        "Nu zero",
        lambda: paper(N=5, Nu=0),
        ConfigurationError,
        r"^Nu: expected an integer >= 1, found 0",
    ),
    (
        "Nu > N",
        lambda: paper(N=5, Nu=6),
        ConfigurationError,
        r"^Nu: expected 1 <= Nu <= N = 5, found 6",
    ),
    (
        "No negative",
        lambda: paper(N=5, No=-1),
        ConfigurationError,
        r"^No: expected an integer with 0 <= No < N = 5, found -1",
    ),
    (
        "No = N",
        lambda: paper(N=5, No=5),
        ConfigurationError,
        r"^No: expected an integer with 0 <= No < N = 5, found 5",
    ),
    (
        "No float",
        lambda: paper(N=5, No=1.5),
        ConfigurationError,
        r"^No: expected an integer with 0 <= No < N = 5, found 1\.5",
    ),
    (
        "form",
        lambda: paper(form="velocity"),
        ConfigurationError,
        r"^form: expected 'incremental' or 'positional', found 'velocity'",
    ),
    # -- limits -----------------------------------------------------------------------------
    (
        "u_min > u_max",
        lambda: paper(limits=Limits(u_min=2.0, u_max=1.0)),
        InfeasibleLimitsError,
        r"^limits: u_min > u_max for channel 0 \(2\.0 > 1\.0\)",
    ),
    (
        "du_min > du_max",
        lambda: mimo(limits=Limits(du_min=[-1, 0.5, -1], du_max=[1, 0.2, 1])),
        InfeasibleLimitsError,
        r"^limits: du_min > du_max for channel 1 \(0\.5 > 0\.2\)",
    ),
    (
        "y_min > y_max",
        lambda: paper(limits=Limits(y_min=1.0, y_max=0.0)),
        InfeasibleLimitsError,
        r"^limits: y_min > y_max for channel 0 \(1\.0 > 0\.0\)",
    ),
    (
        "du_min > 0",
        lambda: paper(limits=Limits(du_min=0.1, du_max=1.0)),
        InfeasibleLimitsError,
        r"^limits\.du_min: expected du_min <= 0 <= du_max .*, found \[0\.1\]",
    ),
    (
        "u_min wrong size",
        lambda: paper(limits=Limits(u_min=[0.0, 0.0])),
        DimensionError,
        r"^limits\.u_min: expected a scalar or shape \(1,\), found shape \(2,\)",
    ),
    (
        "y_max wrong size",
        lambda: mimo(limits=Limits(y_max=[1.0, 2.0, 3.0])),
        DimensionError,
        r"^limits\.y_max: expected a scalar or shape \(2,\), found shape \(3,\)",
    ),
    (
        "u_max NaN",
        lambda: paper(limits=Limits(u_max=np.nan)),
        NonFiniteError,
        r"^limits\.u_max: expected non-NaN values, found \[nan\]",
    ),
    (
        "soft_weight zero",
        lambda: paper(limits=Limits(y_max=1.0, soft_weight=0.0)),
        ConfigurationError,
        r"^limits\.soft_weight: expected a positive finite number, found 0\.0",
    ),
    (
        "limits a dict",
        lambda: paper(limits={"u_max": 1.0}),
        ConfigurationError,
        r"^limits: expected ofmpc.Limits or None, found dict",
    ),
    # -- options ----------------------------------------------------------------------------
    (
        "unknown option",
        lambda: paper(horizon=3),
        InvalidOptionError,
        r"^MPC: unknown option\(s\) \['horizon'\]; accepted: \['data_range', 'explicit_gain', ",
    ),
    (
        "fast_path not bool",
        lambda: paper(fast_path="no"),
        InvalidOptionError,
        r"^fast_path: expected True or False, found 'no'",
    ),
    (
        "limit_tol negative",
        lambda: paper(limit_tol=-1e-6),
        InvalidOptionError,
        r"^limit_tol: expected a finite number >= 0, found -1e-06",
    ),
    (
        "time_limit zero",
        lambda: paper(time_limit=0.0),
        InvalidOptionError,
        r"^time_limit: expected None or a positive number of seconds, found 0\.0",
    ),
    (
        "time_limit str",
        lambda: paper(time_limit="1ms"),
        InvalidOptionError,
        r"^time_limit: expected None or a positive number of seconds, found '1ms'",
    ),
    # -- solvers ----------------------------------------------------------------------------
    (
        "unknown solver",
        lambda: paper(solver="gurobi"),
        UnknownSolverError,
        r"^solver 'gurobi' is unknown; installed backends: \['qr'",
    ),
    (
        "unknown qp_solver",
        lambda: paper(qp_solver="cplex"),
        UnknownSolverError,
        r"^solver 'cplex' is unknown; installed backends: \['qr'",
    ),
    (
        "solver not a name",
        lambda: paper(solver=3),
        ConfigurationError,
        r"^solver: expected a backend name or Backend, found 3",
    ),
    (
        "qp_solver without qr",
        lambda: paper(solver="osqp", qp_solver="daqp"),
        ConfigurationError,
        r"^qp_solver: only used with solver='qr' .*found qp_solver='daqp' with solver='osqp'",
    ),
    (
        "qp_solver cannot limit",
        lambda: paper(limits=Limits(u_max=1.0), qp_solver="qr"),
        ConfigurationError,
        r"^qp_solver: expected a backend that handles limits, found 'qr' \(unconstrained only\); "
        r"installed: \['qr'",
    ),
]


@pytest.mark.parametrize("call, error, pattern", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_configuration_error(call, error, pattern):
    with pytest.raises(error) as info:
        call()
    assert re.search(pattern, str(info.value)), str(info.value)
    # one root, and the built-in a caller would catch
    assert isinstance(info.value, OFMPCError)
    assert isinstance(info.value, ValueError)


def test_case_ids_are_unique():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))


@pytest.mark.skipif(HAS_QP, reason="checks the message when no QP backend is installed")
def test_limits_without_a_qp_backend():
    with pytest.raises(BackendNotAvailable, match=r'pip install "ofmpc\[daqp\]"') as info:
        paper(limits=Limits(u_max=1.0))
    assert isinstance(info.value, ImportError) and isinstance(info.value, OFMPCError)
    with pytest.raises(BackendNotAvailable, match=r"^solver_options: \['foo'\] are options"):
        paper(solver_options={"foo": 1})


@pytest.mark.skipif(not HAS_QP, reason="needs a QP backend to validate its options")
def test_unknown_backend_option():
    name = default_qp_backend()
    with pytest.raises(InvalidOptionError, match=rf"^{name}: unknown option\(s\) \['foo'\]"):
        paper(limits=Limits(u_max=1.0), solver_options={"foo": 1})
    with pytest.raises(InvalidOptionError, match=rf"^{name}: unknown option\(s\) \['foo'\]"):
        paper(solver=name, solver_options={"foo": 1})


def test_options_for_a_backend_instance_are_rejected():
    backend = ofmpc.solvers.get_backend("qr")
    with pytest.raises(InvalidOptionError, match="^solver_options: give the options to the"):
        paper(solver=backend, solver_options={"rank_tol": 1e-9})


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"y": [1.0, 2.0]}, r"^y: expected shape \(1,\), found \(2,\)"),
        ({"u": np.nan}, r"^u: expected finite values of magnitude <= 1e\+150, found nan"),
        ({"u": "0"}, r"^u: expected real numbers, found str"),
    ],
)
def test_reset_rejects_bad_values(kwargs, pattern):
    mpc = paper()
    mpc.step(0.3, 1.0)
    before = mpc.state()
    with pytest.raises(ConfigurationError, match=pattern):
        mpc.reset(**kwargs)
    np.testing.assert_array_equal(mpc.state()["history"], before["history"])
