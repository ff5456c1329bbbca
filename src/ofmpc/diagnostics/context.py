"""What the checks read: the :class:`Controller` they review and the shared :class:`Context`.

The checks never import the controller: a controller is whatever has the public face
below (:class:`ofmpc.MPC` and its subclasses do), so the layers stay one way round.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["Context", "Controller", "Outcome", "fmt", "outputs"]

#: What a check returns: severity, message, value.
Outcome = tuple[str, str, "float | None"]


class Controller(Protocol):
    """The part of a controller a review reads (:class:`ofmpc.MPC` has it).

    ``problem`` is the controller's constant problem data (``A_v``, ``Qy_bar``,
    ``Qu_bar``, ``limits``, ``m_hard``), ``predictor`` its predictor; ``clone`` builds a
    twin of the configuration with constructor arguments overridden.
    """

    @property
    def model(self) -> Any: ...  # noqa: D102
    @property
    def predictor(self) -> Any: ...  # noqa: D102
    @property
    def problem(self) -> Any: ...  # noqa: D102
    @property
    def qp(self) -> Any: ...  # noqa: D102
    @property
    def last(self) -> Any: ...  # noqa: D102
    @property
    def N(self) -> int: ...  # noqa: D102
    @property
    def Nu(self) -> int: ...  # noqa: D102
    @property
    def No(self) -> int: ...  # noqa: D102
    @property
    def ny(self) -> int: ...  # noqa: D102
    @property
    def nu(self) -> int: ...  # noqa: D102
    @property
    def form(self) -> str: ...  # noqa: D102
    @property
    def u_prev(self) -> np.ndarray: ...  # noqa: D102
    @property
    def limits(self) -> Any: ...  # noqa: D102
    @property
    def options(self) -> Mapping[str, Any]: ...  # noqa: D102

    def unconstrained_gain(self, first_move: bool = False) -> np.ndarray: ...  # noqa: D102
    def clone(self, **overrides: Any) -> Any: ...  # noqa: D102
    def step(self, y: Any, w: Any) -> np.ndarray: ...  # noqa: D102


@dataclass(frozen=True)
class Context:
    """What the checks read.

    The controller, its resolved limits, the model's steady-state gain (None for an
    integrating model), the dead times and the reference (or None).
    """

    mpc: Controller
    lim: Any
    G0: np.ndarray | None
    dead: np.ndarray
    w: np.ndarray | None


def fmt(x: np.ndarray) -> str:
    """A signal for a message: ``0.5`` for one channel, ``[0.5, 1]`` for several."""
    vals = [f"{float(v):.6g}" for v in np.ravel(x)]
    return vals[0] if len(vals) == 1 else f"[{', '.join(vals)}]"


def outputs(first: int, last: int) -> str:
    """``y_(k+first)`` or ``y_(k+first..k+last)``: predicted outputs for a message."""
    return f"y_(k+{first})" if first == last else f"y_(k+{first}..k+{last})"
