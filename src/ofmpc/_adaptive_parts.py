"""Parts of :class:`~ofmpc.AdaptiveMPC`: its records and its model helpers.

The identification phase's settings and step record, the step record of the adaptive
controller, the step response and change metric of the model comparison.  Kept apart
from :mod:`ofmpc.adaptive` (which re-exports them) to keep that module short.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .exceptions import ConfigurationError
from .models import ARXModel, _pad
from .solvers import Status


@dataclass(frozen=True)
class Excitation:
    """The identification phase of an :class:`AdaptiveMPC` started without a model.

    Attributes
    ----------
    steps
        Length of the phase in samples (control starts at the first acceptable estimate
        after it; the excitation continues until then).
    amplitude
        PRBS amplitude, scalar or per input: the input is ``u_hold +- amplitude``.
    clock
        Samples per PRBS bit (1 excites up to the Nyquist frequency; larger values move
        the energy to lower frequencies, e.g. about the plant's bandwidth).
    degree, seed
        Register length (period ``2**degree - 1`` bits) and start of the PRBS.
    """

    steps: int = 300
    amplitude: Any = 0.1
    clock: int = 1
    degree: int = 9
    seed: int = 1


class AdaptiveStepInfo:
    """:class:`~ofmpc.StepInfo` plus what the adaptation did (``AdaptiveMPC.last``).

    Every attribute of the underlying step (``u``, ``du``, ``plan``, ``path``, ``status``,
    ``y_pred``, ``cost``, ...) reads through.  ``path`` is ``"identification"`` during the
    identification phase (the input is the excitation; ``plan`` is zero and ``y_pred``
    NaN).  ``model_version`` counts the models adopted (0: the initial or first identified
    model); ``rebuilt`` is True on a step whose plan already used a newly adopted model;
    ``model_change`` is the change metric computed this step (NaN when no check was due).
    """

    def __init__(self, base: Any, step_time: float, phase: str = "control",
                 model_version: int = 0, rebuilt: bool = False,
                 model_change: float = float("nan")) -> None:
        self._base = base
        self.step_time = step_time
        self.phase = phase
        self.model_version = model_version
        self.rebuilt = rebuilt
        self.model_change = model_change

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._base, name)

    def __repr__(self) -> str:
        return (f"AdaptiveStepInfo(phase={self.phase!r}, model_version={self.model_version}, "
                f"rebuilt={self.rebuilt}, base={self._base!r})")


@dataclass(frozen=True)
class _ExcitationStep:
    """The record of an identification-phase step (no controller has run)."""

    k: int
    u: np.ndarray
    du: np.ndarray
    plan: np.ndarray
    y_pred: np.ndarray
    slack: np.ndarray
    cost: float = float("nan")
    status: Status = Status.OPTIMAL
    raw_status: str = "identification: excitation"
    path: str = "identification"
    backend: str = ""
    iterations: int = 0
    solve_time: float = 0.0
    step_time: float = 0.0
    violation: float = 0.0


def step_response(model: ARXModel, N: int) -> np.ndarray:
    """Outputs ``s_1 .. s_N`` after a unit step of each input at ``k = 0``, ``(N, ny, nu)``."""
    n, ny, nu = model.n, model.ny, model.nu
    A, B = model.A, model.B
    cum_B = np.cumsum(B, axis=0)  # with u_j = I for j >= 0: sum_i B_i u_{j-i} = sum_{i<=j} B_i
    S = np.zeros((N + 1, ny, nu))  # S[j]: y_j, y_0 = 0 (no feedthrough)
    for j in range(1, N + 1):
        acc = cum_B[min(j, n) - 1].copy()
        for i in range(1, min(j, n + 1)):
            acc -= A[i - 1] @ S[j - i]
        S[j] = acc
    return S[1:]


def relative_change(new: np.ndarray, old: np.ndarray) -> float:
    """``||new - old||_F / ||old||_F`` (infinite when ``old`` is zero and ``new`` is not)."""
    den = float(np.linalg.norm(old))
    num = float(np.linalg.norm(new - old))
    return num / den if den > 0 else (0.0 if num == 0 else float("inf"))


def _padded(model: ARXModel, order: int) -> ARXModel:
    """``model`` with zero coefficients up to ``order`` (same dynamics, longer history)."""
    if model.n > order:
        raise ConfigurationError(f"order: expected >= the model's order {model.n}, found {order}")
    if model.n == order:
        return model
    return ARXModel(A=_pad(model.A, order), B=_pad(model.B, order), dt=model.dt,
                    Bv=_pad(model.Bv, order) if model.nd else None,
                    disturbance_names=model.disturbance_names if model.nd else None,
                    T=model.T if model.T.size > 1 else None)


def _probe_model(n: int, ny: int, nu: int, dt: float) -> ARXModel:
    """A placeholder model with the right sizes, to validate the MPC settings early."""
    B = np.zeros((n, ny, nu))
    B[0] = np.eye(ny, nu) + 1e-3
    return ARXModel(A=np.zeros((n, ny, ny)), B=B, dt=dt)
