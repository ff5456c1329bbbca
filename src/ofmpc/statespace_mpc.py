"""An MPC whose step also takes the measured state ``x_k``.

For state-space models with ``observer="measured"``.

:class:`~ofmpc.MPC` itself accepts any :class:`~ofmpc.StateSpaceModel`; with the
default observer its API is unchanged.  Only when the states are *measured* does a step
need one more input, and :class:`StateSpaceMPC` adds it as a keyword instead of changing
:meth:`MPC.step` for everyone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .controller import MPC
from .exceptions import ConfigurationError, MeasurementError
from .statespace import StateSpaceModel, StateSpacePredictor


class StateSpaceMPC(MPC):
    """:class:`~ofmpc.MPC` for a :class:`~ofmpc.StateSpaceModel`, with ``step(y, w, x=...)``.

    Same parameters as :class:`~ofmpc.MPC`.  With ``observer="measured"`` every
    :meth:`step` needs the measured state ``x_k``; with an observer ``x`` must be left
    out (the observer supplies the state increment).
    """

    predictor: StateSpacePredictor  # type: ignore[assignment]

    def __init__(self, model: StateSpaceModel, *args: Any, **kwargs: Any) -> None:
        if not isinstance(model, StateSpaceModel):
            raise ConfigurationError(
                f"model: expected an ofmpc.StateSpaceModel, found {type(model).__name__}"
            )
        super().__init__(model, *args, **kwargs)  # type: ignore[arg-type]

    def step(self, y: Any, w: Any, *, x: Any = None, v: Any = None, v_preview: Any = None,
             u_applied: Any = None, time_limit: float | None = None) -> np.ndarray:
        """One control step; ``x`` is the measured state ``x_k`` (shape ``(nx,)``).

        ``v`` and ``v_preview`` (measured disturbances) as in :meth:`MPC.step`.

        Raises
        ------
        MeasurementError
            ``x`` missing, wrongly shaped or non-finite with measured states, or given
            when the model has an observer; the controller's state is left unchanged.
        """
        pred = self.predictor
        pred.stage_state(self._state(x))
        try:
            return super().step(y, w, v=v, v_preview=v_preview, u_applied=u_applied,
                                time_limit=time_limit)
        finally:
            pred.stage_state(None)

    def hold(self, y: Any = None, x: Any = None, *, v: Any = None) -> np.ndarray:
        """:meth:`MPC.hold`; without ``x`` a measured state is assumed unchanged."""
        pred = self.predictor
        if pred.measured and x is None:
            last = self._h[pred._xs]
            pred.stage_state(None if np.isnan(last[0]) else last.copy())
        else:
            pred.stage_state(self._state(x))
        try:
            return super().hold(y, v=v)
        finally:
            pred.stage_state(None)

    def _state(self, x: Any) -> np.ndarray | None:
        pred = self.predictor
        if not pred.measured:
            if x is not None:
                raise MeasurementError(
                    "x: this model's state increment comes from its observer; build the "
                    "model with observer='measured' to pass measured states"
                )
            return None
        if x is None:
            raise MeasurementError("x: this model's states are measured; pass x_k")
        return self._signal(x, pred.nx, "x")
