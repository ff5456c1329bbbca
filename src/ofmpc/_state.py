"""A controller's run-time state as plain values: ``state()``, ``restore()``, copies, pickles.

:class:`Persistence` is a part of :class:`~ofmpc.MPC`.  A state is checked whole before
anything changes: a rejected one leaves the controller as it was.
"""

from __future__ import annotations

import reprlib
from typing import Any

import numpy as np

from ._runtime import FINITE_MESSAGE
from ._validation import all_bounded, as_float_array
from .exceptions import ConfigurationError

__all__ = ["Persistence"]


class Persistence:
    """State, restore, copy and pickle (mixed into :class:`~ofmpc.MPC`)."""

    _d: np.ndarray
    _d_next: np.ndarray
    _primed: bool
    _plan: np.ndarray | None
    _fingerprint: str
    _config: dict[str, Any]
    _options: dict[str, Any]
    k: int
    model: Any
    predictor: Any
    problem: Any

    @property
    def _h(self) -> np.ndarray:  # pragma: no cover - MPC defines it
        raise NotImplementedError
    _record: Any
    _info: Any

    def _chain(self) -> Any:  # pragma: no cover - Configurable defines it
        raise NotImplementedError

    def __reduce__(self) -> tuple[Any, ...]:
        """Copies and pickles re-create the controller from its configuration.

        The copy has fresh backends set up from the problem data and continues from
        :meth:`state` (the record of the last step, ``last``, is not carried over).
        """
        solver, qp_solver = self._chain()
        config = {**self._config, "solver": solver, "qp_solver": qp_solver,
                  **dict(self._options)}
        return (_remake, (type(self), self.model, config, self.state()))


    def state(self) -> dict[str, Any]:
        """The controller's run-time state as plain values (picklable); see :meth:`restore`.

        ``history`` (the past outputs and inputs, layout of :class:`~ofmpc.Predictor`),
        ``primed`` (a measurement has been seen), ``plan`` (the last plan, used for the
        warm start and the fallback), ``k`` (the step counter), and ``form`` and ``shape``
        to check the controller it is restored into.  A QP solver's own internal data
        (duals, working set) are not part of it: after a restore the next QP plan agrees
        with the original's to the solver's tolerance (bit for bit on the QR paths).
        """
        return {
            "history": self._h.copy(),
            "primed": self._primed,
            "plan": None if self._plan is None else self._plan.copy(),
            "k": self.k,
            "form": self.predictor.form,
            "shape": (self.predictor.history_size, self.problem.nv),
            "fingerprint": self._fingerprint,
        }

    def restore(self, state: dict[str, Any], *, same_model: bool = True) -> None:
        """Continue from a :meth:`state` of a controller with the same configuration.

        Everything is checked before anything is changed: a rejected state
        (:class:`ConfigurationError`) leaves the controller as it was.  The state's
        fingerprint (of the model, horizons and weights) must be this controller's;
        ``same_model=False`` hands a history over to a controller of an updated model on
        purpose (what :class:`~ofmpc.AdaptiveMPC` does after a re-identification).
        """
        expected = (self.predictor.history_size, self.problem.nv)
        try:
            hist = as_float_array(state["history"], "state['history']")
            plan = state["plan"]
            plan = None if plan is None else as_float_array(plan, "state['plan']")
            shape = tuple(state["shape"])
            primed, k, form = state["primed"], state["k"], state["form"]
            fingerprint = state["fingerprint"]
        except (KeyError, TypeError) as exc:
            raise ConfigurationError(
                f"state: expected a dict from MPC.state(), found {reprlib.repr(state)}"
            ) from exc
        if form != self.predictor.form or shape != expected or hist.shape != (expected[0],):
            raise ConfigurationError(
                f"state: made by a controller of another configuration (form {form!r}, "
                f"history/plan sizes {shape}); expected form {self.predictor.form!r}, "
                f"sizes {expected}"
            )
        if same_model and fingerprint != self._fingerprint:
            raise ConfigurationError(
                f"state: made by a controller of another model, horizons or weights "
                f"(fingerprint {fingerprint!r}, this one {self._fingerprint!r}); a history "
                "means nothing to another model"
            )
        if plan is not None and plan.shape != (expected[1],):
            raise ConfigurationError(
                f"state['plan']: expected shape ({expected[1]},), found {plan.shape}"
            )
        if not isinstance(primed, (bool, np.bool_)):
            raise ConfigurationError(f"state['primed']: expected a bool, found {primed!r}")
        # before the first measurement a predictor may hold NaN placeholders (measured
        # states); they are the only non-finite entries a state may carry
        pred = self.predictor
        own = pred.steady_history(np.zeros(pred.ny), np.zeros(pred.nu))
        hist_ok = hist if primed else np.where(np.isnan(own) & np.isnan(hist), 0.0, hist)
        for name, arr in (("history", hist_ok), ("plan", plan)):
            if arr is not None and not all_bounded(arr):
                raise ConfigurationError(
                    f"state[{name!r}]: {FINITE_MESSAGE}, found {reprlib.repr(arr)}"
                )
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ConfigurationError(f"state['k']: expected an integer >= 0, found {k!r}")
        self._d[self.predictor.ny :] = hist
        self._d_next[:] = self._d
        self._primed = bool(primed)
        self._plan = plan
        self.k = int(k)
        self._record = None
        self._info = None



def _remake(cls: type, model: Any, config: dict[str, Any], state: dict[str, Any]) -> Any:
    """Unpickle / copy a controller (:meth:`Persistence.__reduce__`)."""
    mpc = cls(model, **config)
    mpc.restore(state)
    return mpc
