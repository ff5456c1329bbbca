"""Hypothesis profiles of the property suite, chosen by ``HYPOTHESIS_PROFILE``.

* ``ci`` (default): few examples, derandomized (the same examples on every run), no
  example database -- the whole suite stays in CI's budget and a failure reproduces;
* ``dev``: more examples, random, with the local database (shrunk failures replay);
* ``nightly``: many examples, for a scheduled job.

Every profile has ``deadline=None``: solver times vary from machine to machine.
A property test scales its own count with ``examples(n)`` (``n`` examples under ``ci``).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, Phase, settings

import ofmpc

_COMMON = {"deadline": None, "print_blob": True}
settings.register_profile(
    "ci",
    max_examples=10,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
    # no "explain" phase: it reruns a failure hundreds of times, which CI cannot afford
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
    **_COMMON,
)
settings.register_profile("dev", max_examples=100, **_COMMON)
settings.register_profile(
    "nightly", max_examples=1000, suppress_health_check=[HealthCheck.too_slow], **_COMMON
)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
settings.load_profile(PROFILE)

#: Examples per test relative to the ``ci`` count (the other profiles scale it up).
_SCALE = {"ci": 1, "dev": 10, "nightly": 100}


def examples(n: int) -> settings:
    """``settings(max_examples=...)``: ``n`` under ``ci``, 10 x under ``dev``, 100 x nightly."""
    return settings(max_examples=n * _SCALE.get(PROFILE, 1))


#: Backends the properties found failing some solves (the controller then falls back):
#: their properties run with ``allow_fallback`` (failed steps skipped and counted, every
#: solved step still checked).  Each had a strict-xfail regression test in
#: test_regressions.py (OSQP's and qpsolvers:osqp's now pass; they still fall back on other
#: steps, at the rates below); a backend that no longer falls back comes off this list.
FALLS_BACK = {
    # measured 2026-12 on drawn soft-limited loops (strategies.scenarios(limits=("du", "u",
    # "y"), steps=40), 400 loops x 40 steps): the rates fell as the check learned to verify
    # more answers (they were 5 %, 9 % and 50 %); ProxSuite (200 iterations, SOLVER_OPTIONS)
    # fell back on 0 of 16000 steps, but the nightly profile then drew soft-limited loops
    # of open-loop unstable models with move blocking where it claims "primal infeasible"
    # on feasible QPs (the claim unverified, so the fallback; DAQP and Clarabel solve them)
    "proxsuite": "'primal infeasible' (unverified) on rare feasible soft-limited QPs (0 of 16000"
                 " drawn steps; found by the nightly profile with move blocking)",
    "osqp": "a fallback on ~0.03 % of soft-limited closed-loop steps (5 of 16000)",
    "qpsolvers:osqp": "'not found' on ~0.15 % of soft-limited closed-loop steps (23 of 16000)",
    "qpsolvers:proxqp": "'not found' on ~6 % of soft-limited steps (195 of 3200), trivial QPs"
                        " included",
}

#: QP backends available (native first, then qpsolvers'), never "qr".
QP_BACKENDS = [b for b in ofmpc.available_backends(include_qpsolvers=True) if b != "qr"]
NATIVE_QP = [b for b in QP_BACKENDS if not b.startswith("qpsolvers:")]

#: Options the properties run a backend with, when its defaults are unfit for a loop:
#: ProxSuite's (10000 outer x 1500 inner iterations) spent 63 s on one step of a 2 x 2
#: loop (test_regressions.py); bounded here, a solve is at most ~0.5 s.  On 9000 generated
#: steps the solved ones needed <= 150 inner iterations under these bounds.
SOLVER_OPTIONS = {"proxsuite": {"max_iter": 200, "max_iter_in": 200}}


def solver(name: str):
    """``name``, or a backend instance with :data:`SOLVER_OPTIONS` (cloned per controller)."""
    options = SOLVER_OPTIONS.get(name)
    return ofmpc.solvers.get_backend(name, **options) if options else name


QP_SOLVERS = [solver(b) for b in QP_BACKENDS]
#: The backends that take a warm start (for the others the warm-start property is moot).
WARM_STARTED = [b for b in QP_BACKENDS if ofmpc.solvers.get_backend(b).supports_warm_start]

needs_qp = pytest.mark.skipif(
    not QP_BACKENDS,
    reason="no QP backend available (limits need one): ofmpc.available_backends() has only qr",
)


def offset_free_with_limits(mpc, plant, **signals):
    """``assert_offset_free`` for a drawn controller with limits: a loop proved held at rest
    off its target by its limits (``StalledOnLimits``: the horizon's own optimum, every
    plan verified and re-solved by another backend, the target reachable) is the
    finite-horizon hazard of test_regressions.py, not a fault; so is one proved to drift
    along inputs the model gives no steady-state effect while a limit holds another
    (``DriftsOnLimits``: the cost weights only the increments, and the plant's mismatch
    there moves y; test_disturbance_invariants.py).  Both are counted as events, and the
    report is None.  Any other failure fails the test."""
    from hypothesis import event

    from ofmpc.testing import DriftsOnLimits, StalledOnLimits
    from ofmpc.testing import invariants as inv

    try:
        return inv.assert_offset_free(mpc, plant, **signals)
    except StalledOnLimits:
        event("at rest on a limit off the target: the horizon's optimum (StalledOnLimits)")
        return None
    except DriftsOnLimits:
        event("drifting where the model sees no steady-state effect (DriftsOnLimits)")
        return None
