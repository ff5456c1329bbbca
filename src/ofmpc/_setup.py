"""Configuration of a controller: its options and the choice of its QP backend."""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING, Any

import numpy as np

from .exceptions import BackendNotAvailable, ConfigurationError, InvalidOptionError
from .solvers import Backend, available_backends, default_qp_backend, get_backend

if TYPE_CHECKING:
    from .problem import Problem

DEFAULT_OPTIONS: dict[str, Any] = {
    "fast_path": True,
    "warm_start": True,
    "limit_tol": 1e-6,
    "time_limit": None,
    "explicit_gain": False,
    "kkt_tol": 1e-9,
}


def make_qp_backends(P: Problem, solver: Any, qp_solver: Any,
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


def twin(backend: Backend) -> Backend:
    """A fresh backend of the same kind and options (for another problem of the ladder)."""
    return type(backend)(**backend.options)


def _choose_qp_backend(P: Problem, solver: Any, qp_solver: str | None,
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
