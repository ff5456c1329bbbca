"""Property-based testing of offset-free MPC: hypothesis strategies and invariants.

* :mod:`ofmpc.testing.strategies` -- hypothesis strategies for stable ARX models, horizons,
  weights, stabilising tunings, feasible limit sets, references, disturbances, mismatched
  plants and whole closed-loop scenarios (needs ``hypothesis``: ``pip install "ofmpc[test]"``);
* :mod:`ofmpc.testing.invariants` -- the properties of the method as ``assert_*`` functions
  that raise an informative ``AssertionError`` (no hypothesis needed);
* :mod:`ofmpc.testing.analysis` -- the closed-loop eigenvalues of the unconstrained law;
* :mod:`ofmpc.testing.tolerances` -- the per-backend tolerance table.

Example (pytest + hypothesis)::

    from hypothesis import given
    from ofmpc.testing import invariants as inv, strategies as sts

    @given(sts.scenarios())
    def test_offset_free(s):
        inv.assert_offset_free(s.mpc(), s.plant, **s.signals)
"""

from __future__ import annotations

from typing import Any

from . import analysis, invariants, oracle, tolerances
from ._rest import DriftsOnLimits, StalledOnLimits
from .analysis import closed_loop_poles, closed_loop_radius, linear_law, steady_state_input
from .invariants import (
    Report,
    assert_backends_agree,
    assert_incremental_bookkeeping,
    assert_limits_respected,
    assert_offset_free,
    assert_predictor_consistent,
    assert_rejected_step_leaves_state,
    assert_unconstrained_equivalence,
    assert_warm_start_invariant,
    steady_state_allowed,
)
from .tolerances import TOLERANCES, Tolerance, tolerance_for

__all__ = [
    "Report",
    "DriftsOnLimits",
    "StalledOnLimits",
    "TOLERANCES",
    "Tolerance",
    "analysis",
    "assert_backends_agree",
    "assert_incremental_bookkeeping",
    "assert_limits_respected",
    "assert_offset_free",
    "assert_predictor_consistent",
    "assert_rejected_step_leaves_state",
    "assert_unconstrained_equivalence",
    "assert_warm_start_invariant",
    "closed_loop_poles",
    "closed_loop_radius",
    "invariants",
    "linear_law",
    "oracle",
    "steady_state_allowed",
    "steady_state_input",
    "strategies",
    "tolerance_for",
    "tolerances",
]


def __getattr__(name: str) -> Any:
    # strategies import hypothesis: load them only when asked for
    if name == "strategies":
        import importlib

        return importlib.import_module(f"{__name__}.strategies")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
