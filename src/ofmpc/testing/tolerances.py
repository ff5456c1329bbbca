"""How closely a backend's plan and objective must match a reference, per backend.

Tolerances are *relative*.  Objectives ``J`` (the tracking cost of eq. (25); the slacks of
soft limits are compared with the plan) match when ``|J - J_ref| <= cost * max(1, |J_ref|)``.
Plans (and slacks) match when
``max|x - x_ref| <= max(plan * max(1, max|x_ref|), 2 sqrt(cost * max(1, |J_ref|) / mu))``:
the second term is what the objective tolerance implies for a strictly convex QP
(``J(x) - J(x*) >= mu ||x - x*||^2`` with ``mu`` the smallest eigenvalue of the QP
Hessian ``H``, since ``J`` has Hessian ``2 H``), so an interior-point or first-order method
that meets the objective to its accuracy is not failed for the flat directions of a
badly conditioned problem.

Since every QP plan the controller accepts is refined on its active set and verified to
satisfy the KKT conditions (:mod:`ofmpc.refine`), the accepted plans of every backend
are the exact optimum to rounding, whatever the solver's own accuracy: one tolerance for
all, ``plan = 1e-8`` (the goal of the trusted-constraints work), ``cost = 1e-10``.  The
property suite passes with it under the ``dev`` profile (10 x the ``ci`` examples); the
closed-loop lockstep of ``tests/test_limits.py`` measured 0.0 (bit-identical plans).  A
backend's failures are fallbacks, counted apart, never a looser tolerance.  (Before the
check, the table ranged from 1e-7 for DAQP to 5e-2 for OSQP through qpsolvers.)
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["DEFAULT_TOLERANCE", "TOLERANCES", "Tolerance", "tolerance_for"]


@dataclass(frozen=True)
class Tolerance:
    """Relative tolerances on the plan and on the objective (see the module docstring)."""

    plan: float
    cost: float

    def plan_allowed(self, scale: float, J_ref: float = 0.0, mu: float = math.inf) -> float:
        """The allowed plan difference for a plan of size ``scale`` (module docstring)."""
        derived = 2.0 * math.sqrt(self.cost * max(1.0, abs(J_ref)) / mu) if mu > 0 else math.inf
        return max(self.plan * max(1.0, scale), derived)

    def cost_allowed(self, J_ref: float) -> float:
        """The allowed objective difference from ``J_ref``."""
        return self.cost * max(1.0, abs(J_ref))


#: Per-backend tolerances (keys: backend names; ``qpsolvers:<name>`` without an entry of
#: its own falls back to ``qpsolvers``: qpsolvers runs a solver with its own defaults, not
#: with the native backend's tighter ones).
TOLERANCES: dict[str, Tolerance] = {
    "qr": Tolerance(plan=1e-9, cost=1e-12),
    "daqp": Tolerance(plan=1e-8, cost=1e-10),
    "proxsuite": Tolerance(plan=1e-8, cost=1e-10),
    "clarabel": Tolerance(plan=1e-8, cost=1e-10),
    "osqp": Tolerance(plan=1e-8, cost=1e-10),
    "qpsolvers": Tolerance(plan=1e-8, cost=1e-10),
}

DEFAULT_TOLERANCE = Tolerance(plan=1e-8, cost=1e-10)


def tolerance_for(name: str, table: Mapping[str, Tolerance] | None = None) -> Tolerance:
    """The tolerance of the backend ``name``.

    Its exact key, else (``qpsolvers:<x>``) the ``qpsolvers`` entry, else the entry of the
    name's leading word, else :data:`DEFAULT_TOLERANCE`.
    """
    merged = {**TOLERANCES, **(table or {})}
    key = name.strip().lower()
    candidates = [key, re.split(r"[^a-z0-9_]", key, maxsplit=1)[0]]
    for cand in candidates:
        if cand in merged:
            return merged[cand]
    return DEFAULT_TOLERANCE
