"""Running controllers for the invariants: twins, recorded closed loops, replays."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..controller import MPC
from ..simulation import simulate
from ..solvers import Backend
from ..stepinfo import StepInfo
from ..trajectory import Trajectory

_KEEP = object()


def rebuild(mpc: MPC, *, solver: Any = _KEEP, limits: Any = _KEEP, **options: Any) -> MPC:
    """A fresh controller (same class) with ``mpc``'s configuration: :meth:`MPC.clone`.

    ``solver`` is a backend name, a :class:`~ofmpc.solvers.Backend` (cloned: a backend is
    set up for one controller only) or a zero-argument factory of one; by default the
    controller's own chain, fresh.  ``limits`` and ``options`` (``fast_path``,
    ``warm_start``, ...) override the controller's.
    """
    overrides: dict[str, Any] = dict(options)
    if limits is not _KEEP:
        overrides["limits"] = limits
    if solver is not _KEEP:
        overrides["solver"] = clone_backend(solver)
        overrides["qp_solver"] = None
    return mpc.clone(**overrides)


def clone_backend(solver: Any) -> Any:
    """A fresh, not yet set-up copy of ``solver`` (names and factories pass through)."""
    if isinstance(solver, Backend):
        cls: Any = type(solver)
        inner = getattr(solver, "solver", None)  # qpsolvers: the solver name is positional
        if isinstance(inner, str):
            return cls(inner, **solver.options)
        return cls(**solver.options)
    if callable(solver):
        return solver()
    return solver


def solver_label(solver: Any) -> str:
    """The name a backend is asked for by (``qpsolvers:<solver>`` for qpsolvers')."""
    if isinstance(solver, Backend):
        inner = getattr(solver, "solver", None)
        return f"{solver.name}:{inner}" if isinstance(inner, str) else solver.name
    if isinstance(solver, str):
        return solver
    return getattr(solver, "__name__", repr(solver))


@dataclass
class StepRecord:
    """One recorded control step: the input before it, the applied input, what it did.

    ``v`` and ``v_preview`` are the measured disturbance and its preview the step was
    given (``None``: none), so that a replay feeds them again.
    """

    k: int
    u_prev: np.ndarray
    u: np.ndarray
    y: np.ndarray
    w: Any
    info: StepInfo
    v: np.ndarray | None = None
    v_preview: np.ndarray | None = None

    @property
    def disturbance(self) -> dict[str, Any]:
        """``v``/``v_preview`` as keywords of ``step`` (empty without them)."""
        out = {"v": self.v, "v_preview": self.v_preview}
        return {key: value for key, value in out.items() if value is not None}


class _BeyondRange(Exception):
    """The loop left the controller's data range at step ``k`` (an output, or an input)."""

    def __init__(self, k: int) -> None:
        super().__init__(k)
        self.k = k


class Recorder:
    """Wraps a controller for :func:`ofmpc.simulate` and keeps every step's record.

    ``stop_beyond_range``: a measurement beyond the controller's ``data_range``, or an
    input beyond its plausibility window (data its ``step`` would refuse with a
    ``MeasurementError``, as measurement or as ``u_applied`` of a replay), ends the run
    (:func:`run`).
    """

    def __init__(self, mpc: MPC, stop_beyond_range: bool = False) -> None:
        self.mpc = mpc
        self.records: list[StepRecord] = []
        self._range = (mpc._options["data_range"], *mpc._u_window) if stop_beyond_range else None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.mpc, name)

    @property
    def last(self) -> StepInfo | None:
        return self.mpc.last

    def reset(self, *args: Any, **kwargs: Any) -> None:
        self.mpc.reset(*args, **kwargs)

    def step(self, y: Any, w: Any, **kwargs: Any) -> np.ndarray:
        y_arr = np.array(y, dtype=float, ndmin=1)
        if self._range is not None and not np.abs(y_arr).max() <= self._range[0]:
            raise _BeyondRange(len(self.records))
        u_prev = self.mpc.u_prev
        u = self.mpc.step(y, w, **kwargs)
        info = self.mpc.last
        assert info is not None  # set by every step
        v, v_preview = (kwargs.get(key) for key in ("v", "v_preview"))
        self.records.append(
            StepRecord(len(self.records), u_prev, np.array(u, copy=True), y_arr, w, info,
                       None if v is None else np.array(v, dtype=float, copy=True),
                       None if v_preview is None else np.array(v_preview, dtype=float))
        )
        if self._range is not None and not ((u >= self._range[1]) & (u <= self._range[2])).all():
            raise _BeyondRange(len(self.records))  # the next step's u_(k-1): this one is the last
        return u


def run(mpc: MPC, plant: Any, steps: int, *, stop_beyond_range: bool = False,
        **signals: Any) -> tuple[Trajectory, list[StepRecord]]:
    """``ofmpc.simulate`` with every step recorded.

    ``signals`` go to :func:`~ofmpc.simulate` (a ``measured_disturbance`` drives the
    plant's disturbance inputs and, for a model with ``Bv``, the controller's ``v``).
    ``stop_beyond_range``: a loop whose plant output leaves the controller's data range or
    whose input leaves its plausibility window (a diverging loop: data ``step`` would
    refuse) is the run up to there, shorter than ``steps`` (run again for that many
    steps: the same records).
    """
    rec = Recorder(mpc, stop_beyond_range)
    try:
        traj = simulate(rec, plant, steps, hold_last=True, **signals)
    except _BeyondRange as stop:
        if not stop.k:
            raise
        return run(mpc, plant, stop.k, **signals)
    return traj, rec.records


def replay(mpc: MPC, records: Sequence[StepRecord]) -> list[StepRecord]:
    """Feed ``mpc`` the measurements and references of ``records``.

    The recorded controller's inputs are passed as ``u_applied`` (and the recorded
    measured disturbance as ``v``/``v_preview``), so every step sees exactly the same data.
    """
    mpc.reset(u=records[0].u_prev if records else None)
    out: list[StepRecord] = []
    for r in records:
        u = mpc.step(r.y, r.w, u_applied=r.u_prev if r.k else None, **r.disturbance)
        info = mpc.last
        assert info is not None  # set by every step
        out.append(StepRecord(r.k, r.u_prev, np.array(u, copy=True), r.y, r.w, info,
                              r.v, r.v_preview))
    return out


def each(solvers: Any) -> list[Any]:
    if isinstance(solvers, (str, Backend)) or callable(solvers):
        return [solvers]
    return list(solvers)
