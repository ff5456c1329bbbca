"""The floors every backend is measured against, and the tight reference solution.

* **Gain floor**: the bare cost of applying a precomputed unconstrained gain to the
  step's data, one fused matrix-vector product ``K d`` with ``K = R1^{-1} K_c1`` (the
  whole plan from ``d = [w; h_k]``), timed call by call like a control step.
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
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..solvers.base import QPData

#: One recorded step QP: (g, l, u, lb, ub), the vectors the controller gave its backend.
StepQP = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def time_gain_floor(K: np.ndarray, data: Sequence[np.ndarray]) -> np.ndarray:
    """Nanoseconds of ``K @ d`` for each ``d`` in ``data`` (GC off, one call per sample)."""
    clock = time.perf_counter_ns
    out = np.empty(len(data), dtype=np.int64)
    enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(min(50, len(data))):  # warm-up
            K @ data[0]
        for k, d in enumerate(data):
            t0 = clock()
            K @ d
            out[k] = clock() - t0
    finally:
        if enabled:
            gc.enable()
    return out


def timer_overhead_ns(samples: int = 2000) -> float:
    """Median cost of two back-to-back ``perf_counter_ns`` calls (included in every sample)."""
    clock = time.perf_counter_ns
    vals = np.empty(samples, dtype=np.int64)
    for k in range(samples):
        t0 = clock()
        vals[k] = clock() - t0
    return float(np.median(vals))


# -- bare solvers --------------------------------------------------------------------------
class BareSolver(ABC):
    """One native solver's API, without ofmpc: ``setup`` once, then ``step`` per QP.

    ``settings`` are the ofmpc backend's options (:attr:`Backend.options`), translated by
    :meth:`translate` the way that backend translates them, so both run with the same
    solver settings.  Per step only what the solver's API needs is done: the vectors
    copied into the solver's layout, ``update``, ``solve``; no validation, no status
    mapping, no verification (that is the wrapper's cost the ratio exposes).
    """

    name = ""
    package = ""
    backend = ""  # the ofmpc backend whose options this solver's settings mirror

    def __init__(self, options: Mapping[str, Any] | None = None) -> None:
        self.settings = self.translate(dict(options or {}))

    @staticmethod
    def translate(options: dict[str, Any]) -> dict[str, Any]:
        """The solver's settings for the ofmpc backend's ``options``.

        The base class passes them through unchanged; subclasses translate them as their
        backend does.
        """
        return options

    @abstractmethod
    def setup(self, qp: QPData) -> None:
        """Set the solver up once on the controller's QP data ``qp``."""

    @abstractmethod
    def step(self, g, l, u, lb, ub) -> tuple[np.ndarray, bool, int]:
        """Update the step's vectors, solve; return ``(x, ok, iterations)``."""


class BareDAQP(BareSolver):
    """DAQP's ``Model``: ``update(f=, bupper=, blower=)`` then ``solve``."""

    name = package = backend = "daqp"

    @staticmethod
    def translate(options: dict[str, Any]) -> dict[str, Any]:
        """DAQP's settings: the tolerances, ``max_iter`` as ``iter_limit``, ``time_limit``.

        Other options are dropped; no time limit is DAQP's ``time_limit = 0``.
        """
        out: dict[str, Any] = {k: options[k] for k in ("primal_tol", "dual_tol") if k in options}
        if "max_iter" in options:
            out["iter_limit"] = int(options["max_iter"])
        limit = options.get("time_limit")
        out["time_limit"] = 0.0 if limit is None else float(limit)  # DAQP: 0 = none
        return out

    def setup(self, qp: QPData) -> None:
        """Set up a ``daqp.Model`` with the bounds first, then the rows ``C``.

        Raises
        ------
        RuntimeError
            DAQP's set-up returned a negative exit flag.
        """
        import daqp

        self.n = qp.n
        self.bu = np.concatenate([qp.ub, qp.u])
        self.bl = np.concatenate([qp.lb, qp.l])
        self.model = daqp.Model()
        flag, _ = self.model.setup(np.array(qp.H), qp.g.copy(), np.array(qp.C), self.bu, self.bl)
        if flag < 0:
            raise RuntimeError(f"daqp setup failed, exitflag {flag}")
        self.model.settings = dict(self.settings)

    def step(self, g, l, u, lb, ub):
        """Update the step's vectors, solve; return ``(x, ok, iterations)``."""
        n, bu, bl = self.n, self.bu, self.bl
        bu[:n] = ub
        bu[n:] = u
        bl[:n] = lb
        bl[n:] = l
        self.model.update(f=g, bupper=bu, blower=bl)
        x, _, flag, info = self.model.solve()
        return x, flag > 0, int(info["iterations"])


def _sparse_rows(qp: QPData):
    """``[C; I]`` as CSC and the bounds ``[l; lb]``, ``[u; ub]``."""
    import scipy.sparse as sp

    A = sp.csc_matrix(np.vstack([qp.C, np.eye(qp.n)]))
    return A, np.concatenate([qp.l, qp.lb]), np.concatenate([qp.u, qp.ub])


class BareOSQP(BareSolver):
    """OSQP's public ``update``/``solve``; it warm-starts from its previous solution."""

    name = package = backend = "osqp"

    @staticmethod
    def translate(options: dict[str, Any]) -> dict[str, Any]:
        """OSQP's settings: ``options`` as given, quiet unless set.

        No time limit becomes ``time_limit = 1e10``.
        """
        out = {k: v for k, v in options.items() if k != "time_limit"}
        limit = options.get("time_limit")
        out["time_limit"] = 1e10 if limit is None else float(limit)
        out.setdefault("verbose", False)
        return out

    def setup(self, qp: QPData) -> None:
        """Set up OSQP on the upper triangle of ``H`` and the rows ``[C; I]``."""
        import osqp
        import scipy.sparse as sp

        A, lo, hi = _sparse_rows(qp)
        self.lo, self.hi = lo, hi  # OSQP 1.x maps +-inf to its own infinity
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.triu(sp.csc_matrix(qp.H), format="csc"), qp.g.copy(), A, lo, hi, **self.settings
        )
        self._solved = osqp.SolverStatus.OSQP_SOLVED

    def step(self, g, l, u, lb, ub):
        """Update the step's vectors, solve; return ``(x, ok, iterations)``."""
        m = l.shape[0]
        lo, hi = self.lo, self.hi
        lo[:m] = l
        lo[m:] = lb
        hi[:m] = u
        hi[m:] = ub
        self.solver.update(q=g, l=lo, u=hi)
        res = self.solver.solve(raise_error=False)
        return res.x, res.info.status_val == self._solved, int(res.info.iter)


class BareProxSuite(BareSolver):
    """ProxQP dense, cold-started (the equality-constrained initial guess) as the backend."""

    name = package = backend = "proxsuite"

    def setup(self, qp: QPData) -> None:
        """Set up a dense ProxQP with box constraints and solve once.

        ``compute_preconditioner`` (default True) is passed to ``init``, the other
        settings are set on the solver's settings.
        """
        from proxsuite import proxqp

        self.qp = proxqp.dense.QP(qp.n, 0, qp.m, True)
        settings = dict(self.settings)
        precond = bool(settings.pop("compute_preconditioner", True))
        for key, value in settings.items():
            setattr(self.qp.settings, key, value)
        self.qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        m = qp.m
        self.qp.init(
            H=np.array(qp.H),
            g=qp.g.copy(),
            C=np.array(qp.C) if m else None,
            l=qp.l.copy() if m else None,
            u=qp.u.copy() if m else None,
            l_box=qp.lb.copy(),
            u_box=qp.ub.copy(),
            compute_preconditioner=precond,
        )
        self.qp.solve()
        self._solved = proxqp.QPSolverOutput.PROXQP_SOLVED

    def step(self, g, l, u, lb, ub):
        """Update the step's vectors, solve; return ``(x, ok, iterations)``."""
        self.qp.update(g=g, l=l, u=u, l_box=lb, u_box=ub)
        self.qp.solve()
        res = self.qp.results
        return res.x, res.info.status == self._solved, int(res.info.iter)


class BareClarabel(BareSolver):
    """Clarabel with the rows of every finite bound, ``update(q=, b=)`` then ``solve``."""

    name = package = backend = "clarabel"

    @staticmethod
    def translate(options: dict[str, Any]) -> dict[str, Any]:
        """Clarabel's settings: ``options`` as given, quiet unless set, presolve off.

        No time limit becomes ``time_limit = inf``; presolve is off because Clarabel
        refuses data updates with it.
        """
        out = {k: v for k, v in options.items() if k != "time_limit"}
        limit = options.get("time_limit")
        out["time_limit"] = float("inf") if limit is None else float(limit)
        out.setdefault("verbose", False)
        out["presolve_enable"] = False  # or Clarabel refuses data updates
        return out

    def setup(self, qp: QPData) -> None:
        """Set up Clarabel with one nonnegative-cone row per finite bound of ``[C; I]``."""
        import clarabel
        import scipy.sparse as sp

        A, lo, hi = _sparse_rows(qp)
        dense = A.toarray()
        self.up_rows = np.nonzero(np.isfinite(hi))[0]
        self.lo_rows = np.nonzero(np.isfinite(lo))[0]
        rows = np.vstack([dense[self.up_rows], -dense[self.lo_rows]])
        self.m = qp.m
        self.b = np.concatenate([hi[self.up_rows], -lo[self.lo_rows]])
        settings = clarabel.DefaultSettings()
        for key, value in self.settings.items():
            setattr(settings, key, value)
        cones = [clarabel.NonnegativeConeT(rows.shape[0])] if rows.shape[0] else []
        self.solver = clarabel.DefaultSolver(
            sp.triu(sp.csc_matrix(qp.H), format="csc"),
            qp.g.copy(),
            sp.csc_matrix(rows),
            self.b.copy(),
            cones,
            settings,
        )
        self._solved = clarabel.SolverStatus.Solved
        self._hi = np.empty_like(hi)
        self._lo = np.empty_like(lo)

    def step(self, g, l, u, lb, ub):
        """Update the step's vectors, solve; return ``(x, ok, iterations)``."""
        m = self.m
        hi, lo = self._hi, self._lo
        hi[:m] = u
        hi[m:] = ub
        lo[:m] = l
        lo[m:] = lb
        k = self.up_rows.size
        self.b[:k] = hi[self.up_rows]
        self.b[k:] = -lo[self.lo_rows]
        self.solver.update(q=g, b=self.b)
        sol = self.solver.solve()
        return np.asarray(sol.x), sol.status == self._solved, int(sol.iterations)


BARE: dict[str, type[BareSolver]] = {
    "daqp": BareDAQP,
    "osqp": BareOSQP,
    "proxsuite": BareProxSuite,
    "proxqp": BareProxSuite,
    "clarabel": BareClarabel,
}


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
