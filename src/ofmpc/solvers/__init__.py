"""Backends behind one QP interface (see :mod:`ofmpc.solvers.base`)."""

from .base import Backend, QPData, Solution, Status, unconstrained_qp
from .registry import (
    available_backends,
    backend_notes,
    default_qp_backend,
    get_backend,
    known_backends,
)

__all__ = [
    "Backend",
    "QPData",
    "Solution",
    "Status",
    "available_backends",
    "backend_notes",
    "default_qp_backend",
    "get_backend",
    "known_backends",
    "unconstrained_qp",
]
