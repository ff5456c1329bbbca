"""Names -> backends; a solver package is imported only when its backend is asked for.

Adding a backend is one file (``<solver>_.py`` with a :class:`~.base.Backend`
subclass) plus one line in :data:`_BACKENDS`.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

from ..exceptions import BackendNotAvailable, UnknownSolverError
from .base import Backend

#: backend name -> (module, class, package that must be importable, pip extra)
_BACKENDS: dict[str, tuple[str, str, str | None, str]] = {
    "qr": ("qr_", "QRBackend", None, ""),
    "daqp": ("daqp_", "DAQPBackend", "daqp", "daqp"),
    "osqp": ("osqp_", "OSQPBackend", "osqp", "osqp"),
    "proxsuite": ("proxsuite_", "ProxSuiteBackend", "proxsuite", "proxsuite"),
    "clarabel": ("clarabel_", "ClarabelBackend", "clarabel", "clarabel"),
}

#: Order in which a QP backend is chosen when none is named (fastest first, per benchmark).
#: Only time-bounded backends: ProxSuite has no time limit (see :func:`backend_notes`).
QP_PREFERENCE = ("daqp", "osqp", "clarabel")


def _installed(package: str | None) -> bool:
    return package is None or importlib.util.find_spec(package) is not None


def _module_present(module: str) -> bool:
    return importlib.util.find_spec(f"{__package__}.{module}") is not None


def known_backends() -> list[str]:
    """Every backend name ofmpc knows (installed or not), ``qpsolvers:<name>`` aside."""
    return [name for name, (mod, *_rest) in _BACKENDS.items() if _module_present(mod)]


def available_backends(include_qpsolvers: bool = False) -> list[str]:
    """Names of the backends whose solver package is installed."""
    names = [n for n in known_backends() if _installed(_BACKENDS[n][2])]
    if include_qpsolvers and _installed("qpsolvers") and _module_present("qpsolvers_"):
        import qpsolvers

        names += [f"qpsolvers:{s}" for s in sorted(qpsolvers.available_solvers)]
    return names


def backend_notes(include_qpsolvers: bool = False) -> dict[str, str]:
    """Why an installed backend is left out of the default choices, by name.

    Only backends with a reason are listed: one without a default time bound (ProxSuite:
    ProxQP has no time limit; ``qpsolvers:proxqp`` likewise), or of low accuracy.  The
    unconstrained ``qr`` backend is listed as such.  :func:`available_backends` keeps
    returning the plain list of names.
    """
    notes: dict[str, str] = {}
    for name in available_backends(include_qpsolvers):
        try:
            backend = get_backend(name)
        except (BackendNotAvailable, UnknownSolverError) as exc:
            notes[name] = str(exc)
            continue
        if not backend.handles_constraints:
            notes[name] = f"{name}: unconstrained problems only (the fast path)"
        elif backend.limitations:
            notes[name] = backend.limitations
    return notes


def default_qp_backend() -> str | None:
    """The preferred installed QP backend, or None when none is installed."""
    installed = available_backends()
    for name in QP_PREFERENCE:
        if name in installed:
            return name
    return None


def get_backend(name: str, **options: Any) -> Backend:
    """Instantiate the backend called ``name`` with validated ``options``.

    Raises
    ------
    UnknownSolverError
        No backend has that name (the message lists the installed ones).
    BackendNotAvailable
        The backend exists but its package is missing (the message is the pip command).
    """
    if not isinstance(name, str):
        raise UnknownSolverError(f"solver: expected a backend name (str), found {name!r}")
    key = name.strip().lower()
    if key.startswith("qpsolvers:"):
        if not _installed("qpsolvers"):
            raise BackendNotAvailable(
                f'solver {name!r} needs qpsolvers: pip install "ofmpc[qpsolvers]"'
            )
        module = importlib.import_module(f"{__package__}.qpsolvers_")
        return module.QPSolversBackend(solver=key.split(":", 1)[1], **options)  # type: ignore[no-any-return]
    if key not in _BACKENDS or not _module_present(_BACKENDS[key][0]):
        raise UnknownSolverError(
            f"solver {name!r} is unknown; installed backends: {available_backends(True)}"
        )
    module_name, cls_name, package, extra = _BACKENDS[key]
    if not _installed(package):
        raise BackendNotAvailable(
            f'solver {key!r} needs the package {package!r}: pip install "ofmpc[{extra}]"'
        )
    try:
        module = importlib.import_module(f"{__package__}.{module_name}")
    except ImportError as exc:  # the solver package is present but broken
        raise BackendNotAvailable(
            f'solver {key!r} failed to import ({exc}): pip install "ofmpc[{extra}]"'
        ) from exc
    cls: type[Backend] = getattr(module, cls_name)
    return cls(**options)
