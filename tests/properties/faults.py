"""Deliberately wrong components, each one a plausible bug, for the fault-detection tests.

The backends wrap a *real* solver (they change what it is given or what it returns), so
what the invariants catch is a wrong answer from working numerics, not a mock's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ofmpc import MPC, Predictor
from ofmpc.solvers import Backend, QPData, Solution, Status, get_backend


# -- predictors ------------------------------------------------------------------------------
class PerturbedPredictor(Predictor):
    """``G`` (or ``M``) off by a relative ``1e-6`` in one entry: a slip in eq. (19)."""

    def __init__(self, *args: Any, which: str = "G", **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        mat = np.array(getattr(self, which))
        i, j = np.unravel_index(int(np.argmax(np.abs(mat))), mat.shape)
        mat[i, j] *= 1 + 1e-6
        mat.setflags(write=False)
        setattr(self, which, mat)


class UnanchoredPredictor(Predictor):
    """Incremental plan, but the free response is the model's own positional simulation:
    predictions are not anchored on the measured ``y_k`` (eq. (15)).  With a consistent
    history the predictions are the same; with mismatch or a disturbance they are not."""

    def __init__(self, model: Any, N: int, Nu: int | None = None, form: str = "incremental"):
        super().__init__(model, N, Nu, form)
        if form == "incremental":
            pos = Predictor(model, N, Nu, "positional")
            hold = np.tile(np.eye(self.nu), (self.Nu, 1))  # du = 0: u_{k-1} held
            pick = np.zeros((self.nu, self.history_size))
            pick[:, self.input_slice] = np.eye(self.nu)
            M = pos.M + pos.G @ hold @ pick
            M.setflags(write=False)
            self.M = M


# -- controllers -----------------------------------------------------------------------------
class Float32Actuator(MPC):
    """Returns ``u_k`` rounded to float32 (an actuator interface) while its own history
    keeps the float64 value: the applied input and the controller's record disagree."""

    def step(self, y: Any, w: Any, **kwargs: Any) -> np.ndarray:
        return super().step(y, w, **kwargs).astype(np.float32).astype(float)


class EagerMPC(MPC):
    """Writes the measurement into its history before validating it (a rejected NaN
    corrupts the state)."""

    def step(self, y: Any, w: Any, **kwargs: Any) -> np.ndarray:
        yk = np.asarray(y, dtype=float).reshape(-1) if not isinstance(y, str) else None
        if yk is not None and yk.shape == (self.ny,):
            self._d[self.ny : 2 * self.ny] = yk
        return super().step(y, w, **kwargs)


class LaxMPC(MPC):
    """Replaces a non-finite measurement by zero instead of rejecting it."""

    def step(self, y: Any, w: Any, **kwargs: Any) -> np.ndarray:
        arr = np.asarray(y, dtype=float) if not isinstance(y, str) else np.zeros(self.ny)
        return super().step(np.nan_to_num(arr, nan=0.0, posinf=0.0, neginf=0.0), w, **kwargs)


# -- backends --------------------------------------------------------------------------------
class _Wrapper(Backend):
    """A real backend (``inner``) behind a fault."""

    default_options = {"inner": "daqp"}

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self.inner = get_backend(self.options["inner"])
        self.supports_warm_start = self.inner.supports_warm_start  # type: ignore[misc]
        # the inner solver's claim: its multipliers, of the faulty QP, are then tried as a
        # certificate of the controller's QP, which must refuse them
        self.exact_duals = self.inner.exact_duals  # type: ignore[misc]


class DropsRows(_Wrapper):
    """Ignores limits: passes the solver no constraint rows (``drop="rows"``: amplitude and
    soft output rows of the incremental form), only the soft output rows
    (``drop="soft"``), or no box bounds (``drop="bounds"``: the ``du`` limits)."""

    name = "drops-rows"
    default_options = {"inner": "daqp", "drop": "rows"}

    def _setup(self, qp: QPData) -> None:
        drop = self.options["drop"]
        slack = (qp.lb == 0) & (qp.ub == np.inf)  # the soft limits' slack columns
        if drop == "rows":
            keep = np.zeros(qp.m, dtype=bool)
        elif drop == "soft":
            keep = ~np.any(qp.C[:, slack] != 0, axis=1)
        else:
            keep = np.ones(qp.m, dtype=bool)
        self._keep = keep
        self._free_box = drop == "bounds"
        lb, ub = self._box(qp.lb, qp.ub)
        self.inner.setup(
            QPData(H=qp.H, g=qp.g, C=qp.C[keep], l=qp.l[keep], u=qp.u[keep], lb=lb, ub=ub)
        )

    def _box(self, lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self._free_box:
            return lb, ub
        slack = (lb == 0) & (ub == np.inf)
        return np.where(slack, lb, -np.inf), np.full_like(ub, np.inf)

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        lb, ub = self._box(lb, ub)
        k = self._keep
        return self.inner.solve(g, l[k], u[k], lb, ub, warm_start=warm_start)


class DoubledHessian(_Wrapper):
    """Hands the solver ``2 H``: the ``1/2 x^T H x`` versus ``x^T H x`` convention mixed up."""

    name = "doubled-hessian"

    def _setup(self, qp: QPData) -> None:
        self.inner.setup(QPData(H=2 * qp.H, g=qp.g, C=qp.C, l=qp.l, u=qp.u, lb=qp.lb, ub=qp.ub))

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        return self.inner.solve(g, l, u, lb, ub, warm_start=warm_start)


class TrustsWarmStart(_Wrapper):
    """Returns the warm start as the solution when one is given (an iteration limit of
    zero, or a "converged" test passed by the initial point), the real solve otherwise."""

    name = "trusts-warm-start"

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self.supports_warm_start = True  # type: ignore[misc]

    def _setup(self, qp: QPData) -> None:
        self.inner.setup(qp)

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit) -> Solution:  # noqa: E741
        if warm_start is not None:
            return Solution(
                x=np.array(warm_start, dtype=float),
                status=Status.OPTIMAL,
                raw_status="warm start accepted",
            )
        return self.inner.solve(g, l, u, lb, ub)
