"""The bare solver floor: each native solver's own API, set up once, updated per step.

Per recorded step: ``update`` of the step's vectors and ``solve`` (:func:`.floor.replay`
times it).

One class per native solver, with the same settings as the ofmpc backend it mirrors
(:meth:`BareSolver.translate`); :data:`BARE` maps solver names to them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..solvers.solution import QPData

__all__ = ["BARE", "BareClarabel", "BareDAQP", "BareOSQP", "BareProxSuite", "BareSolver"]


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
