"""ofmpc: constrained, offset-free model predictive control on QP solvers."""

from . import signals, solvers
from .adaptive import AdaptiveMPC, AdaptiveStepInfo, Excitation
from .controller import MPC, StepInfo
from .exceptions import (
    BackendNotAvailable,
    ConfigurationError,
    DimensionError,
    IllPosedProblemError,
    InfeasibleLimitsError,
    InvalidOptionError,
    MeasurementError,
    NonFiniteError,
    OFMPCError,
    UnknownSolverError,
)
from .identification import RLSEstimator
from .limits import Limits
from .models import ARXModel
from .predictor import Predictor
from .problem import Problem, ProblemData, StepWorkspace
from .simulation import simulate
from .solvers import Solution, Status, available_backends
from .statespace import StateSpaceModel, StateSpacePredictor
from .statespace_mpc import StateSpaceMPC
from .trajectory import Trajectory

__version__ = "0.1.0"

__all__ = [
    "ARXModel",
    "Limits",
    "MPC",
    "Predictor",
    "Problem",
    "ProblemData",
    "StepWorkspace",
    "StepInfo",
    "Trajectory",
    "signals",
    "simulate",
    "BackendNotAvailable",
    "ConfigurationError",
    "DimensionError",
    "IllPosedProblemError",
    "InfeasibleLimitsError",
    "InvalidOptionError",
    "MeasurementError",
    "NonFiniteError",
    "OFMPCError",
    "Solution",
    "Status",
    "UnknownSolverError",
    "available_backends",
    "solvers",
    # state space and adaptive operation (issue 7)
    "AdaptiveMPC",
    "AdaptiveStepInfo",
    "Excitation",
    "RLSEstimator",
    "StateSpaceMPC",
    "StateSpaceModel",
    "StateSpacePredictor",
]
