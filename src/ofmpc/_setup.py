"""Configuration of a controller: its options and the choice of its QP backend."""

from __future__ import annotations

import hashlib
import math
import numbers
from typing import TYPE_CHECKING, Any

import numpy as np

from .exceptions import BackendNotAvailable, ConfigurationError, InvalidOptionError
from .fastpath import FastPath
from .predictor import Predictor
from .problem import ProblemData
from .refine import ActiveSetCheck
from .solvers import Backend, available_backends, default_qp_backend, get_backend

if TYPE_CHECKING:
    from .limits import Limits

DEFAULT_OPTIONS: dict[str, Any] = {
    "fast_path": True,
    "warm_start": True,
    "limit_tol": 1e-6,
    "time_limit": None,
    "explicit_gain": False,
    "kkt_tol": 1e-9,
    "data_range": 1e9,
    "u_window": None,
}


def make_qp_backends(P: ProblemData, solver: Any, qp_solver: Any,
                     solver_options: dict[str, Any]) -> list[Backend]:
    """The chain of QP backends a controller tries in turn (empty: unconstrained QR only).

    ``solver`` (or, with ``solver="qr"``, ``qp_solver``) may be one name or Backend, or a
    tuple/list of them: a plan one backend cannot deliver (failed, or rejected by the
    optimality check) is asked of the next.  ``solver_options`` go to every backend made
    from a name.
    """
    if isinstance(solver, (tuple, list)):
        if not solver:
            raise ConfigurationError("solver: expected a backend name, a Backend or a "
                                     "non-empty sequence of them, found an empty sequence")
        return [b for item in solver for b in make_qp_backends(P, item, qp_solver,
                                                                solver_options)]
    if isinstance(qp_solver, (tuple, list)):
        if not qp_solver:
            raise ConfigurationError("qp_solver: expected a backend name or a non-empty "
                                     "sequence of them, found an empty sequence")
        return [b for item in qp_solver for b in make_qp_backends(P, solver, item,
                                                                   solver_options)]
    qp = _choose_qp_backend(P, solver, qp_solver, solver_options)
    if qp is None:
        return []
    if not qp.handles_constraints and (P.has_constraints or P.ns):
        arg = "qp_solver" if qp_solver is not None else "solver"
        raise ConfigurationError(
            f"{arg}: expected a backend that handles limits, found {qp.name!r} "
            f"(unconstrained only); installed: {available_backends(True)}"
        )
    return [qp]


class Rung:
    """One rung of the relaxation ladder: its problem data and workspace, backends, check."""

    __slots__ = ("name", "data", "workspace", "backends", "check")

    def __init__(self, name: str, data: ProblemData, backends: list[Backend], R: np.ndarray,
                 tol: float, owner: object) -> None:
        self.name, self.data, self.backends = name, data, backends
        self.workspace = data.workspace()
        L = np.eye(data.nz)
        L[: data.nv, : data.nv] = R.T  # H_vv = A_v^T A_v = R1^T R1; the slack block is I
        self.check = ActiveSetCheck(data.H, data.C, data.lb, data.ub, L, tol=tol)
        for backend in backends:
            backend.claim(owner)
            backend.setup(data.qp_data())


class Built:
    """What a controller computes from its configuration (set-up, never per step)."""

    def __init__(self, predictor: Predictor, No: int, Qy: Any, Qu: Any, limits: Limits | None,
                 solver: Any, qp_solver: Any, solver_options: dict[str, Any],
                 options: dict[str, Any], owner: object) -> None:
        self.problem = P = ProblemData(predictor, No, Qy, Qu, limits)
        self.fastpath = FastPath(P, options["explicit_gain"])
        chain = make_qp_backends(P, solver, qp_solver, solver_options)
        self.qp: Backend | None = chain[0] if chain else None
        named = isinstance(solver, str) and solver.strip().lower() == "qr"
        self.solver_name = "qr" if self.qp is None or named else self.qp.name
        R = self.fastpath.R
        tol = options["kkt_tol"]
        # the relaxation ladder (limits.py): the limits as configured, then, when some
        # output limits are hard, the same limits all soft
        self.rungs: list[Rung] = []
        if chain:
            _check_budget(chain, options["time_limit"])
            self.rungs.append(Rung("configured", P, chain, R, tol, owner))
            if P.hard_outputs:
                soft = ProblemData(predictor, No, Qy, Qu, limits, soften=True)
                self.rungs.append(Rung("softened", soft, [b.fresh() for b in chain], R,
                                       tol, owner))
        self.constrained = self.qp is not None and (P.has_constraints or not options["fast_path"])

    def runtime(self, predictor: Any, options: dict[str, Any]) -> Runtime:
        """The step's set-up beyond the problem (:class:`Runtime`)."""
        return Runtime(predictor, self.problem, self.fastpath, options, self.constrained)


class Runtime:
    """What a step reads of its configuration besides the problem (set-up, once)."""

    __slots__ = ("u_window", "fingerprint", "finite_by_bound", "yshape", "scalar", "lean",
                 "first", "fused")

    def __init__(self, predictor: Any, P: ProblemData, fp: FastPath,
                 options: dict[str, Any], constrained: bool = False) -> None:
        # the plausibility window of u_applied: the amplitude range widened by its width
        # (or by the option u_window); the data range where an input has no limit
        rng, lim, nu = options["data_range"], P.limits, predictor.nu
        lo = np.full(nu, -np.inf) if lim is None else lim.u_min
        hi = np.full(nu, np.inf) if lim is None else lim.u_max
        width = options["u_window"]
        if width is None:
            width = np.where(np.isfinite(lo) & np.isfinite(hi), np.maximum(hi - lo, 1.0), rng)
        self.u_window = (np.where(np.isfinite(lo), lo - width, -rng),
                         np.where(np.isfinite(hi), hi + width, rng))
        self.fingerprint = hashlib.sha1(predictor.M.tobytes() + predictor.G.tobytes()
                                        + P.A_v.tobytes()).hexdigest()[:16]
        # The plan is refused when it is not finite or beyond ~1e154 (its square would
        # overflow).  For data within the data range, a plan map whose rows have absolute
        # sums below 1e150 / data_range proves it here, once (the per-step check then
        # runs only on the array route's general case).
        K = fp.gain[0] if fp.gain is not None else fp.gain_matrix()
        rows = np.abs(K).sum(axis=1).max(initial=0.0) if K.size else 0.0
        self.finite_by_bound = bool(rows * max(rng, 1.0) < 1e150)
        self.yshape = (predictor.ny,)
        #: the scalar route: one output, one input, the incremental form (its plan's first
        #: entry is du_k), the plain ARX history (no noise filter, no extra slots), called
        #: with Python floats
        self.scalar = (predictor.ny == 1 and predictor.nu == 1 and type(predictor) is Predictor
                       and predictor.form == "incremental" and not predictor._p
                       and predictor.history_size == 2 * predictor.n + 1)
        #: the lean routes: the first move from the folded map ``K_1`` (the plan formed
        #: when read), where the plan is proved finite and ``R1`` is well conditioned;
        #: with limits and the fast path, the limit rows folded too (``S = [K_1; F_s]``)
        lean = (predictor.form == "incremental" and self.finite_by_bound and K.size > 0
                and np.linalg.cond(fp.R) <= COND_MAX)
        rows = fp.scaled_rows() if lean and constrained and options["fast_path"] else None
        if constrained and rows is None:  # limits whose test is not folded: the general way
            lean = False
        self.first = np.ascontiguousarray(K[: predictor.nu]) if lean else None
        self.fused = None if rows is None else (
            np.ascontiguousarray(np.vstack([K[: predictor.nu], rows[0]])), rows[1])
        self.lean = _lean(predictor, P, K, options, rows) if lean and self.scalar else None


#: Largest condition number of ``R1`` for which the lean routes use a folded first-move
#: map (``R1^{-1}`` folded in, its rounding amplified at most by this much).
COND_MAX = 1e8


#: Longest ``d`` for which the scalar route measures its distance to the last evaluated
#: one on Python floats (beyond it, every step evaluates the limit rows).
ANCHOR_MAX = 16


def _lean(predictor: Any, P: ProblemData, K: np.ndarray, options: dict[str, Any],
          rows: tuple[np.ndarray, np.ndarray] | None) -> tuple[Any, ...]:
    """The scalar route's set-up (:meth:`Stepping._step1`).

    ``(k_1, o1, S, lim1, anchored, data_range, limit_tol, c)``: ``k_1`` is the first row
    of the plan map as Python floats (``du_k = k_1 . d``), ``o1`` the slot of ``u_{k-1}``
    in ``d``; with limits, ``S = [-F_s, c_s]`` holds the fast-path rows scaled to unit norm
    (:meth:`FastPath.scaled_rows`; else None), so that ``S [d; 1] = c_s - F_s d`` are
    their slacks in one product, and ``c_j = max_i |F_s,ij|`` (floats) weighs the anchor's
    second distance; ``anchored``: ``d`` is short enough for the distance test.
    """
    S, cw = None, None
    if rows is not None:
        S = np.ascontiguousarray(np.hstack([-rows[0], rows[1][:, None]]))
        cw = np.abs(rows[0]).max(axis=0).tolist()
    anchored = 1 + predictor.history_size <= ANCHOR_MAX
    return (K[0].tolist(), predictor._o + 1, S, P.lim1, anchored, options["data_range"],
            options["limit_tol"], cw)


def _check_budget(chain: list[Backend], time_limit: float | None) -> None:
    """Check that a step budget has backends that can be stopped.

    ProxSuite and most qpsolvers paths cannot be stopped: they would run past it.
    """
    if time_limit is None:
        return
    unbounded = [b.name for b in chain if not b.supports_time_limit]
    if unbounded:
        raise ConfigurationError(
            f"time_limit: the backend(s) {unbounded} cannot be stopped by a time limit, so "
            f"a step budget of {time_limit:g} s would not hold; choose one that can "
            "(daqp, osqp, clarabel: see ofmpc.solvers.backend_notes()) or drop time_limit"
        )


def _choose_qp_backend(P: ProblemData, solver: Any, qp_solver: str | None,
                       solver_options: dict[str, Any]) -> Backend | None:
    if qp_solver is not None and not (isinstance(solver, str) and solver.strip() == "qr"):
        raise ConfigurationError(
            f"qp_solver: only used with solver='qr' (the fast path), found "
            f"qp_solver={qp_solver!r} with solver={solver!r}"
        )
    if isinstance(solver, Backend):
        if solver_options:
            raise InvalidOptionError(
                "solver_options: give the options to the Backend instance itself"
            )
        return solver
    if not isinstance(solver, str):
        raise ConfigurationError(
            f"solver: expected a backend name or Backend, found {solver!r}"
        )
    if solver.strip().lower() != "qr":
        return get_backend(solver, **solver_options)
    if qp_solver is None and solver_options:
        # options only make sense for a QP backend
        qp_solver = default_qp_backend()
        if qp_solver is None:
            raise BackendNotAvailable(
                f"solver_options: {sorted(solver_options)} are options of a QP backend "
                'and none is installed: pip install "ofmpc[daqp]"'
            )
    if not (P.has_constraints or P.ns):
        if qp_solver is None:
            return None
        return get_backend(qp_solver, **solver_options)
    name = qp_solver or default_qp_backend()
    if name is None:
        raise BackendNotAvailable(
            'limits need a QP backend and none is installed: pip install "ofmpc[daqp]"'
        )
    return get_backend(name, **solver_options)


def checked_options(options: dict[str, Any]) -> dict[str, Any]:
    """The controller's options with defaults; unknown names and bad values rejected."""
    unknown = sorted(set(options) - set(DEFAULT_OPTIONS))
    if unknown:
        raise InvalidOptionError(
            f"MPC: unknown option(s) {unknown}; accepted: {sorted(DEFAULT_OPTIONS)}"
        )
    out = {**DEFAULT_OPTIONS, **options}
    for name in ("fast_path", "warm_start", "explicit_gain"):
        if not isinstance(out[name], (bool, np.bool_)):
            raise InvalidOptionError(f"{name}: expected True or False, found {out[name]!r}")
        out[name] = bool(out[name])
    tol = out["limit_tol"]
    if (
        isinstance(tol, (bool, np.bool_))
        or not isinstance(tol, numbers.Real)
        or not (0.0 <= float(tol) < math.inf)
    ):
        raise InvalidOptionError(f"limit_tol: expected a finite number >= 0, found {tol!r}")
    out["limit_tol"] = float(tol)
    kkt = out["kkt_tol"]
    if (
        isinstance(kkt, (bool, np.bool_))
        or not isinstance(kkt, numbers.Real)
        or not (0.0 < float(kkt) < 1e-2)
    ):
        raise InvalidOptionError(
            f"kkt_tol: expected a number with 0 < kkt_tol < 1e-2, found {kkt!r}"
        )
    out["kkt_tol"] = float(kkt)
    for name in ("data_range", "u_window"):
        value = out[name]
        if value is None and name == "u_window":
            continue
        if (isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real)
                or not (0.0 < float(value) <= 1e150)):
            raise InvalidOptionError(
                f"{name}: expected a positive number <= 1e150"
                f"{' or None' if name == 'u_window' else ''}, found {value!r}"
            )
        out[name] = float(value)
    out["time_limit"] = time_limit_option(out["time_limit"])
    return out


def time_limit_option(value: Any) -> float | None:
    """``None`` (no budget) or a positive number of seconds (``inf`` means none)."""
    if value is None:
        return None
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, numbers.Real)
        or not float(value) > 0.0
    ):
        raise InvalidOptionError(
            f"time_limit: expected None or a positive number of seconds, found {value!r}"
        )
    return None if value == math.inf else float(value)
