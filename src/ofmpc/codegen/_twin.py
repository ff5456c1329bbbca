"""The generated controller with its Python original beside it, for ``ofmpc.testing``.

:class:`LockstepMPC` looks like an :class:`~ofmpc.MPC` to the invariants of
:mod:`ofmpc.testing` (and to :func:`ofmpc.simulate`): its moves are the generated
controller's, while the Python controller takes the same step from the same state, so
``last`` describes that step and every move is checked against Python's as it is made.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..exceptions import MeasurementError
from ._extract import rerecord
from ._lockstep import tie
from ._stepper import CompiledMPC, load_state


class LockstepMPC:
    """Run ``stepper`` (generated from ``mpc``) with ``mpc`` checking every step.

    ``step``, ``hold``, ``reset``, ``state`` and ``restore`` act on the generated
    controller; before each step the Python controller holds the generated one's state
    and takes the same step, which must give the same move (to ``tol``, relative to
    ``max(1, |u|)``), path and status, and must reject what the generated step rejects.
    Every other attribute is the Python controller's (model, horizons, limits, ``last``).

    Raises
    ------
    AssertionError
        From a step whose move, path, status or acceptance differ.
    """

    def __init__(self, mpc: Any, stepper: CompiledMPC, tol: float = 1e-9) -> None:
        self._mpc, self._c, self._tol = mpc, stepper, tol
        self.reset()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._mpc, name)

    @property
    def last(self) -> Any:
        """The Python controller's record of the step both took (``u``, ``du``: generated)."""
        return self._last

    @property
    def u_prev(self) -> np.ndarray:
        """The generated controller's last applied input."""
        return self._c.u_prev

    @property
    def k(self) -> int:
        """The step counter."""
        return self._c.k

    def reset(self, y: Any = None, u: Any = None) -> None:
        """Both controllers at rest (as :meth:`MPC.reset <ofmpc.MPC.reset>`)."""
        self._mpc.reset(y, u)
        self._c.reset(y, u)
        self._last: Any = None

    def state(self) -> dict[str, Any]:
        """The generated controller's state in the form of :meth:`MPC.state`."""
        core, own = self._c._core, self._mpc.state()
        return {**own, "history": np.array(core.h[:], dtype=float), "primed": bool(core.primed),
                "plan": np.array(core.plan[: own["shape"][1]], dtype=float)
                if core.has_plan else None, "k": int(core.k)}

    def restore(self, state: dict[str, Any], *, same_model: bool = True) -> None:
        """Give both controllers ``state`` (checked by the Python controller first)."""
        self._mpc.restore(state, same_model=same_model)
        load_state(self._c, state)

    def _sync(self) -> None:
        info = self._mpc.last
        self._mpc.restore(self.state())  # (it forgets its record: ours is kept)
        self._last = rerecord(info, self._c.u_prev, self._c.du, self._c.z)

    def step(self, y: Any, w: Any, *, v: Any = None, v_preview: Any = None,
             u_applied: Any = None, time_limit: Any = None) -> np.ndarray:
        """One step of the generated controller, checked against the Python one's."""
        del time_limit  # the generated step has an iteration cap instead
        kw = {"v": v, "v_preview": v_preview, "u_applied": u_applied}
        try:
            u = self._c.step(y, w, **kw)
        except MeasurementError:
            try:
                self._mpc.step(y, w, **kw)
            except MeasurementError:
                raise
            raise AssertionError(f"the generated step rejected y={y!r}, w={w!r}, "
                                 f"v={v!r}, v_preview={v_preview!r}, "
                                 f"u_applied={u_applied!r}; Python accepted them") from None
        try:
            u_py = self._mpc.step(y, w, **kw)
        except MeasurementError as exc:
            raise AssertionError(f"Python rejected a step the generated one took: {exc}") from exc
        info = self._mpc.last
        gap = float(np.abs(u - u_py).max())
        if not gap <= self._tol * max(1.0, float(np.abs(u_py).max())):
            raise AssertionError(f"step {info.k}: generated u = {u}, Python u = {u_py} "
                                 f"(|gap| {gap:.3g}, path {info.path})")
        statuses = (info.status.value, self._c.status.value if self._c.status else "")
        if ((info.path, info.status) != (self._c.path, self._c.status)
                and not tie(self._mpc, info, (info.path, self._c.path), statuses, gap)):
            raise AssertionError(f"step {info.k}: generated path/status {self._c.path}/"
                                 f"{self._c.status}, Python {info.path}/{info.status}")
        self._sync()
        return u

    def hold(self, y: Any = None, *, v: Any = None) -> np.ndarray:
        """Both hold (as :meth:`MPC.hold <ofmpc.MPC.hold>`)."""
        u = self._c.hold(y, v=v)
        self._mpc.hold(y, v=v)
        self._sync()
        return u
