"""The floors every backend is measured against, and the tight reference solution.

* **Gain floor**: the bare cost of applying a precomputed unconstrained gain to the
  step's data, one fused matrix-vector product ``K d`` with ``K = R1^{-1} K_c1`` (the
  whole plan from ``d = [w; h_k]``), timed call by call like a control step; the
  closed loop times it after each step, on that step's data (:func:`.runner.closed_loop`).
* **Bare solver floor**: each native solver's own Python API, set up once on the
  controller's QP data and then, per recorded step, ``update`` of the step's vectors and
  ``solve``, with the same settings as the backend: the least a wrapper could cost.
* **Reference**: each step's QP re-solved by a tight-tolerance solver (DAQP with
  ``primal_tol = 1e-12``, else ProxSuite with ``eps_abs = 1e-12``); for an unconstrained
  problem the least-squares solution of eq. (30) by ``numpy.linalg.lstsq``.
"""

from __future__ import annotations

import gc
import importlib.util
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..solvers.solution import QPData
from ..testing import oracle
from .bare import (  # noqa: F401  (re-exported: floor.BARE, floor.BareDAQP, ... as before)
    BARE,
    BareClarabel,
    BareDAQP,
    BareOSQP,
    BareProxSuite,
    BareSolver,
)

#: One recorded step QP: (g, l, u, lb, ub), the vectors the controller gave its backend.
StepQP = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def timer_overhead_ns(samples: int = 2000) -> float:
    """Median cost of two back-to-back ``perf_counter_ns`` calls (included in every sample)."""
    clock = time.perf_counter_ns
    vals = np.empty(samples, dtype=np.int64)
    for k in range(samples):
        t0 = clock()
        vals[k] = clock() - t0
    return float(np.median(vals))


# -- bare solvers --------------------------------------------------------------------------
def native_solver_of(backend: str, qp_backend: str | None) -> str | None:
    """The native solver whose bare call is the floor of ``backend`` (None: no floor).

    ``qr`` rows solve their QP steps with ``qp_backend``; ``qpsolvers:<name>`` rows
    with the native ``name``.
    """
    key = backend.lower()
    if key == "qr":
        key = (qp_backend or "").lower()
    if key.startswith("qpsolvers:"):
        key = key.split(":", 1)[1]
    return key if key in BARE else None


def bare_options(native: str, backend_name: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """The ofmpc-backend options the bare ``native`` solver mirrors.

    A native backend row: that backend's own options.  A ``qpsolvers:<name>`` row: the
    options of ofmpc's native backend for ``name`` at their defaults (qpsolvers' option
    names are the solver's own and its defaults match the native backends').
    """
    if backend_name.lower().startswith("qpsolvers:"):
        from ..solvers import get_backend

        return dict(get_backend(BARE[native].backend).options)
    return dict(options)


def step_qps(mpc: Any, infos: Sequence[Any]) -> list[StepQP]:
    """The QPs a backend solved in a closed loop of ``mpc`` (its records ``infos``).

    One per QP or fallback step that did not go to the QR backend, formed the long way
    (:func:`ofmpc.testing.oracle.qp_vectors`) from the step's history and reference: the
    sequence :func:`replay` times the bare solver on.
    """
    P, pred = mpc.problem, mpc.predictor
    return [(*oracle.qp_vectors(P, i.history, i.reference, i.history[pred.input_slice]),
             P.lb.copy(), P.ub.copy())
            for i in infos if i.path in ("qp", "fallback") and i.backend != "qr"]


def replay(
    native: str, qp: QPData, sequence: Sequence[StepQP], options: Mapping[str, Any]
) -> dict[str, Any]:
    """Set up ``native`` on ``qp``, then time update+solve over ``sequence`` (GC off).

    Returns per-step nanoseconds, whether the solver reported success, the iterations,
    and the solver settings used; raises ImportError when the solver is missing.
    """
    cls = BARE[native]
    if importlib.util.find_spec(cls.package) is None:
        raise ImportError(f"{cls.package} is not installed")
    solver = cls(options)
    solver.setup(qp)
    clock = time.perf_counter_ns
    ns = np.empty(len(sequence), dtype=np.int64)
    ok = np.zeros(len(sequence), dtype=bool)
    iters = np.zeros(len(sequence), dtype=np.int64)
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k, (g, l, u, lb, ub) in enumerate(sequence):
            t0 = clock()
            _, good, it = solver.step(g, l, u, lb, ub)
            ns[k] = clock() - t0
            ok[k], iters[k] = good, it
    finally:
        if enabled:
            gc.enable()
    return {"ns": ns, "ok": ok, "iterations": iters, "settings": dict(solver.settings)}


# -- the reference solution ----------------------------------------------------------------
def reference_solver() -> str | None:
    """Name of the tight reference QP solver available here (None: none installed)."""
    for name in ("daqp", "proxsuite"):
        if importlib.util.find_spec(name) is not None:
            return name
    return None


def reference_qp(H, C, g, l, u, lb, ub, solver: str) -> np.ndarray | None:
    """The QP's solution to tight tolerances (None when the solver fails)."""
    if solver == "daqp":
        import daqp

        x, _, flag, _ = daqp.solve(
            H,
            g,
            C,
            np.concatenate([ub, u]),
            np.concatenate([lb, l]),
            primal_tol=1e-12,
            iter_limit=100000,
        )
        return np.asarray(x) if flag > 0 else None
    from proxsuite import proxqp

    qp = proxqp.dense.QP(H.shape[0], 0, C.shape[0], True)
    qp.settings.eps_abs = 1e-12
    qp.settings.eps_rel = 0.0
    qp.settings.eps_primal_inf = 1e-12
    qp.settings.eps_dual_inf = 1e-12
    qp.init(H=H, g=g, C=C, l=l, u=u, l_box=lb, u_box=ub)
    qp.solve()
    if qp.results.info.status != proxqp.QPSolverOutput.PROXQP_SOLVED:
        return None
    return np.asarray(qp.results.x)
