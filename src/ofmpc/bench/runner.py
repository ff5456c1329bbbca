"""Closed-loop timing of one (scenario, backend, settings) row, and the run loop.

One *run* of a row: build the controller (timed: the set-up), drive the scenario's
plant for a warm-up, reset both, then the timed closed loop: ``perf_counter_ns`` around
each ``mpc.step`` with garbage collection disabled.  After the loop (untimed) every
step's QP is rebuilt from the step's recorded data (``StepInfo.history`` and
``.reference``) to compute the first move of a tight reference solution, and the
sequence of QPs the backend really solved is replayed through the bare native solver
(:mod:`.floor`).  Rows run repeat by repeat, interleaved, so that drift of the shared
machine hits every backend alike.

Failures are data: a backend that is not installed gives a ``skipped`` row with the
reason; any exception while building or running gives an ``error`` row with the
exception and its traceback.  Nothing is swallowed silently.
"""

from __future__ import annotations

import gc
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._setup import DEFAULT_OPTIONS
from ..controller import MPC
from ..exceptions import BackendNotAvailable, UnknownSolverError
from ..plants import as_plant
from ..solvers import Backend, available_backends
from ..testing import oracle
from . import floor
from .scenarios import Scenario

#: Settings keys that are options of :class:`~ofmpc.MPC`; every other key is a solver option.
MPC_OPTIONS = frozenset(DEFAULT_OPTIONS)  # the controller's own option names
#: Backends benchmarked by default besides the native ones (rebuild-per-call baselines).
DEFAULT_QPSOLVERS = ("qpsolvers:daqp", "qpsolvers:osqp")

#: name -> factory ``(**solver_options) -> Backend`` of extra backends (tests, plugins).
CUSTOM_BACKENDS: dict[str, Callable[..., Backend]] = {}


def register_backend(name: str, factory: Callable[..., Backend]) -> None:
    """Make ``factory`` benchmarkable as ``--backend name`` (a Backend class or callable)."""
    CUSTOM_BACKENDS[name.lower()] = factory


@dataclass(frozen=True)
class Variant:
    """The key of a row besides its scenario: a backend and its settings."""

    backend: str
    settings: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def of(cls, backend: str, settings: dict[str, Any] | None = None) -> Variant:
        """The variant of ``backend`` with ``settings`` (sorted by key, so order is moot)."""
        return cls(backend, tuple(sorted((settings or {}).items())))

    @property
    def label(self) -> str:
        """The settings as ``k=v,k=v`` (booleans lower-case), or ``default`` when none."""
        if not self.settings:
            return "default"
        return ",".join(f"{k}={_fmt_value(v)}" for k, v in self.settings)

    def split(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(MPC options, solver options)``."""
        mpc = {k: v for k, v in self.settings if k in MPC_OPTIONS}
        solver = {k: v for k, v in self.settings if k not in MPC_OPTIONS}
        return mpc, solver


def _fmt_value(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else f"{v}"


@dataclass
class RunConfig:
    """How every row of a run is run.

    Attributes
    ----------
    steps
        Closed-loop steps per run; None: each scenario's own.
    repeats
        Timed runs per row.
    warmup
        Untimed steps before each timed run.
    samples
        Whether the record keeps the per-step samples.
    reference
        Whether each step's first move is checked against a tight reference solution.
    floors
        Whether the gain floor and the bare solver floor are timed.
    """

    steps: int | None = None  # None: each scenario's own
    repeats: int = 1
    warmup: int = 200
    samples: bool = True
    reference: bool = True
    floors: bool = True


def default_backends(scenario: Scenario) -> list[str]:
    """Rows run when no ``--backend`` is given.

    Everything installed for constrained cases (and the default qpsolvers baselines);
    ``qr`` alone for unconstrained ones (there every backend takes the same QR path).
    """
    if not scenario.constrained:
        return ["qr"]
    installed = available_backends(include_qpsolvers=False)
    listed = available_backends(include_qpsolvers=True)
    return installed + [b for b in DEFAULT_QPSOLVERS if b in listed]


def make_controller(scenario: Scenario, variant: Variant) -> MPC:
    """A fresh controller of ``scenario`` with the backend and settings of ``variant``.

    The variant's MPC options go to :class:`~ofmpc.MPC`; its solver options to the factory
    of a :data:`CUSTOM_BACKENDS` backend, else to the named backend (``solver_options``).
    """
    mpc_opts, solver_opts = variant.split()
    name = variant.backend
    custom = CUSTOM_BACKENDS.get(name.lower())
    if custom is not None:
        return scenario.controller(custom(**solver_opts), **mpc_opts)
    return scenario.controller(name, solver_options=solver_opts or None, **mpc_opts)


@dataclass
class Loop:
    """What one timed closed loop recorded (arrays of length ``steps``)."""

    step_ns: np.ndarray
    infos: list[Any]
    y: np.ndarray
    u: np.ndarray
    w: np.ndarray
    gain_ns: np.ndarray | None = None


def closed_loop(
    mpc: MPC, plant: Any, w: np.ndarray, d_in: np.ndarray, d_out: np.ndarray, steps: int,
    gain: np.ndarray | None = None,
) -> Loop:
    """Drive ``plant`` with ``mpc`` for ``steps`` samples; ``perf_counter_ns`` per step.

    SISO signals are passed as Python floats (the controller's cheapest input), MIMO
    ones as float64 vectors.  Garbage collection is off during the loop.  ``gain``: the
    gain floor ``K d`` is timed after every step on that step's data ``d = [w; h_k]``,
    interleaved with the steps so that both see the same state of the machine (timed
    after the loop, the same product was seen to take 0.65 or 1.3 us from one run to the
    next on this shared machine).
    """
    ny, nu = mpc.ny, mpc.nu
    siso = ny == 1
    w_in = w[:steps, 0].tolist() if siso else list(w[:steps])
    clock = time.perf_counter_ns
    step = mpc.step
    step_ns = np.empty(steps, dtype=np.int64)
    gain_ns = None if gain is None else np.empty(steps, dtype=np.int64)
    infos: list[Any] = [None] * steps
    ys, us = np.empty((steps, ny)), np.empty((steps, nu))
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        for k in range(steps):
            y = plant.output() + d_out[k]
            yk = float(y[0]) if siso else y
            t0 = clock()
            u = step(yk, w_in[k])
            t1 = clock()
            step_ns[k] = t1 - t0
            infos[k] = info = mpc.last
            if gain_ns is not None and info is not None:
                d = np.concatenate([info.reference, info.history])
                t0 = clock()
                gain @ d
                gain_ns[k] = clock() - t0
            plant.advance(u + d_in[k])
            ys[k], us[k] = y, u
    finally:
        if enabled:
            gc.enable()
    return Loop(step_ns, infos, ys, us, w[:steps], gain_ns)


@dataclass
class RowResult:
    """Accumulates the repeats of one row."""

    scenario: Scenario
    variant: Variant
    status: str = "ok"
    reason: str = ""
    error: str = ""
    trace: str = ""
    setup_ns: list[int] = field(default_factory=list)
    backend_setup_s: list[float] = field(default_factory=list)
    step_ns: list[np.ndarray] = field(default_factory=list)
    solve_s: list[np.ndarray] = field(default_factory=list)
    paths: list[np.ndarray] = field(default_factory=list)
    statuses: list[np.ndarray] = field(default_factory=list)
    iterations: list[np.ndarray] = field(default_factory=list)
    deviation: list[np.ndarray] = field(default_factory=list)
    violation: float = 0.0
    y_excess: float | None = None
    iae: list[np.ndarray] = field(default_factory=list)
    bare: list[dict[str, Any]] = field(default_factory=list)
    bare_error: str = ""
    qp_backend: str | None = None
    native: str | None = None
    reference_solver: str | None = None
    gain_ns: list[np.ndarray] = field(default_factory=list)
    gain_shape: list[int] | None = None
    kind: str = "ofmpc"

    @property
    def key(self) -> str:
        """The row's key, ``scenario|backend|settings label``."""
        return f"{self.scenario.name}|{self.variant.backend}|{self.variant.label}"


def run_once(row: RowResult, cfg: RunConfig) -> None:
    """One repeat of ``row``; turns any exception into a skipped or error row."""
    if row.status != "ok":
        return
    sc = row.scenario
    steps = sc.steps if cfg.steps is None else cfg.steps
    try:
        t0 = time.perf_counter_ns()
        mpc = make_controller(sc, row.variant)
        row.setup_ns.append(time.perf_counter_ns() - t0)
    except (BackendNotAvailable, UnknownSolverError) as exc:
        row.status, row.reason = "skipped", f"{type(exc).__name__}: {exc}"
        return
    except Exception as exc:  # a backend that fails at set-up is a row with its error
        _fail(row, exc)
        return
    try:
        _timed_run(row, mpc, sc, steps, cfg)
    except Exception as exc:
        _fail(row, exc)


def _fail(row: RowResult, exc: BaseException) -> None:
    row.status = "error"
    row.error = f"{type(exc).__name__}: {exc}"
    row.trace = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)[-6:])


def _timed_run(row: RowResult, mpc: MPC, sc: Scenario, steps: int, cfg: RunConfig) -> None:
    plant = as_plant(sc.plant, sc.model.dt)
    w, d_in, d_out = sc.signals(max(steps, cfg.warmup))
    zeros = np.zeros(sc.nu)
    if cfg.warmup:
        plant.reset(zeros)
        closed_loop(mpc, plant, w, d_in, d_out, min(cfg.warmup, steps))
    plant.reset(zeros)
    mpc.reset(u=zeros)
    gain = mpc.unconstrained_gain() if cfg.floors else None
    loop = closed_loop(mpc, plant, w, d_in, d_out, steps, gain)
    infos = loop.infos
    row.step_ns.append(loop.step_ns)
    row.solve_s.append(np.array([i.solve_time for i in infos]))
    row.paths.append(np.array([i.path for i in infos]))
    row.statuses.append(np.array([i.status.value for i in infos]))
    row.iterations.append(np.array([i.iterations for i in infos]))
    row.backend_setup_s.append(getattr(mpc.qp, "setup_time", float("nan")) if mpc.qp else 0.0)
    row.qp_backend = mpc.qp.name if mpc.qp is not None else None
    limits_metrics(row, mpc.problem.limits, loop.u, loop.y)
    row.iae.append(np.abs(loop.w - loop.y).sum(axis=0) * sc.model.dt)
    if cfg.reference or cfg.floors:
        dev, sequence = _offline(row, mpc, infos, cfg.reference)
        if cfg.reference:
            row.deviation.append(dev)
        if gain is not None and loop.gain_ns is not None:
            row.gain_ns.append(loop.gain_ns)
            row.gain_shape = list(gain.shape)
        if cfg.floors:
            _bare_floor(row, mpc, sequence)


def limits_metrics(row: RowResult, lim: Any, u: np.ndarray, y: np.ndarray) -> None:
    """Record in ``row`` the largest limit violations of the applied moves and outputs.

    ``row.violation``: the largest hard-limit violation of the *applied* moves (``u`` and
    its increments from rest at zero); ``row.y_excess``: the largest soft output-limit
    excess.  Both keep the largest over the repeats.  ``lim``: ResolvedLimits or None
    (nothing to record).
    """
    if lim is None:
        return
    du = np.diff(np.vstack([np.zeros((1, u.shape[1])), u]), axis=0)
    worst = max(
        float(np.max(lim.du_min - du, initial=0.0)),
        float(np.max(du - lim.du_max, initial=0.0)),
        float(np.max(lim.u_min - u, initial=0.0)),
        float(np.max(u - lim.u_max, initial=0.0)),
    )
    row.violation = max(row.violation, worst)
    if lim.y_channels.size:
        exc = max(
            float(np.max(lim.y_min - y, initial=0.0)), float(np.max(y - lim.y_max, initial=0.0))
        )
        row.y_excess = max(row.y_excess or 0.0, exc)


def reference_solver_for(P: Any) -> str | None:
    """``"lstsq"`` for an unconstrained problem, else the tight QP solver (None: none)."""
    return floor.reference_solver() if (P.has_constraints or P.ns > 0) else "lstsq"


def reference_move(P: Any, pred: Any, ref: str | None, h: np.ndarray, w: np.ndarray):
    """The first move ``du_k`` of the tight reference solution.

    At history ``h`` and reference ``w``; None when there is no reference solver or it
    failed.  The QP is formed the long way (:mod:`ofmpc.testing.oracle`), not through the
    controller's folded maps.
    """
    z: np.ndarray | None
    if ref == "lstsq":
        z = oracle.lstsq_plan(P, h, w)
    elif ref is None:
        return None
    else:
        g, lo, hi = oracle.qp_vectors(P, h, w, h[pred.input_slice])
        z = floor.reference_qp(P.H.copy(), P.C.copy(), g, lo, hi, P.lb.copy(), P.ub.copy(),
                               ref)  # copies: C solvers take writable buffers
        if z is None:
            return None
    nu = pred.nu
    return z[:nu] if pred.form == "incremental" else z[:nu] - h[pred.input_slice]


def _offline(row: RowResult, mpc: MPC, infos: list[Any], with_reference: bool):
    """Per step: the reference first move's deviation; the QPs the backend solved."""
    P, pred = mpc.problem, mpc.predictor
    ref = reference_solver_for(P)
    row.reference_solver = ref if with_reference else None
    dev = np.full(len(infos), np.nan)
    for k, info in enumerate(infos):
        if with_reference and info.path not in ("recovery", "hold"):
            first = reference_move(P, pred, ref, info.history, info.reference)
            if first is not None:
                dev[k] = float(np.max(np.abs(info.du - first)))
    return dev, floor.step_qps(mpc, infos)


def _bare_floor(row: RowResult, mpc: MPC, sequence: list[floor.StepQP]) -> None:
    native = floor.native_solver_of(row.variant.backend, row.qp_backend)
    row.native = native
    if native is None or not sequence:
        return
    options = dict(mpc.qp.options) if mpc.qp is not None else {}
    try:
        options = floor.bare_options(native, row.variant.backend, options)
        res = floor.replay(native, mpc.problem.qp_data(), sequence, options)
    except Exception as exc:  # recorded in the row, the timings stand
        row.bare_error = f"{type(exc).__name__}: {exc}"
        return
    row.bare.append(res)


def rows_for(
    scenarios: Iterable[Scenario], backends: list[str] | None, variants: list[dict[str, Any]]
) -> list[RowResult]:
    """The rows of a run: scenario x backend x settings variant."""
    rows = []
    for sc in scenarios:
        names = backends or default_backends(sc)
        for name in names:
            for settings in variants:
                rows.append(RowResult(sc, Variant.of(name, _scoped(settings, name))))
    return rows


def _scoped(settings: dict[str, Any], backend: str) -> dict[str, Any]:
    """Unscoped keys apply to every backend, ``backend.key`` only to that backend."""
    out: dict[str, Any] = {}
    for key, value in settings.items():
        scope, dot, name = key.rpartition(".")
        if not dot:
            out[key] = value
        elif scope.lower() == backend.lower():
            out[name] = value
    return out
