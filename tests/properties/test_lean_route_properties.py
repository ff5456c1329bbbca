"""The lean routes against the general route, on drawn set-ups.

A SISO controller fed ``(1,)`` float arrays (as :func:`ofmpc.simulate` does) takes the
scalar route: the first move from the first-row gain ``k_1 . d``, with limits the
fast-path test fused into one product of its scaled rows (:meth:`FastPath.scaled_rows`), the
plan formed only when read.  MIMO controllers fed float vectors take the vector route
(``du = K_1 d``; with limits the same rows, in one product with ``K_1``).  Replaying the same
data with ``u_applied`` takes the general route (back substitution, the fast-path test on
the plan itself): the moves, paths and plans must agree to rounding, and each lean
decision must be the exact test's.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given

from ofmpc.testing import oracle
from ofmpc.testing import strategies as sts
from ofmpc.testing._runs import replay, run

from .conftest import examples, needs_qp

ALL_LIMITS = ("du", "u", "y")


def _agree(s) -> None:
    lean = s.mpc()
    traj, rec = run(lean, s.plant, s.steps, **s.signals)
    general = replay(s.mpc(), rec)
    nu = lean.nu
    for a, b in zip(rec, general, strict=True):
        ia, ib = a.info, b.info
        np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9, err_msg=f"step {a.k}")
        assert ia.du.tolist() == ia.z[:nu].tolist()  # the plan's first move is the applied
        if ia.path in ("unconstrained", "fast"):
            v = oracle.lstsq_plan(ia.data, ia.history, ia.reference)
            np.testing.assert_allclose(ia.z[: v.size], v, rtol=1e-8, atol=1e-8)
        if ia.path != ib.path:  # only where the exact test is at a limit to rounding
            assert abs(oracle.fast_path_margin(lean, ia)) <= 1e-9, (a.k, ia.path, ib.path)
        elif ia.path == "fast":
            assert oracle.fast_path_margin(lean, ia) <= 1e-9, a.k
        elif ia.path == "qp":
            assert oracle.fast_path_margin(lean, ia) > -1e-9, a.k


@examples(15)
@given(sts.scenarios(ny=1, nu=1))
def test_scalar_route_equals_the_general_route_unconstrained(s):
    _agree(s)


@needs_qp
@examples(15)
@given(sts.scenarios(ny=1, nu=1, limits=ALL_LIMITS))
def test_scalar_route_equals_the_general_route_with_limits(s):
    _agree(s)


@examples(10)
@given(sts.scenarios(ny=2, max_order=2))
def test_vector_route_equals_the_general_route(s):
    _agree(s)


@needs_qp
@examples(10)
@given(sts.scenarios(ny=2, max_order=2, limits=ALL_LIMITS))
def test_vector_route_equals_the_general_route_with_limits(s):
    _agree(s)


@examples(10)
@given(sts.scenarios(ny=1, nu=1, steps=30))
def test_the_plan_formed_on_demand_is_the_one_the_state_and_hold_carry(s):
    """``state()['plan']`` after a scalar-route step is that step's plan; ``hold`` shifts it."""
    mpc = s.mpc()
    _, rec = run(mpc, s.plant, s.steps, **s.signals)
    state = mpc.state()
    z = mpc.last.z[: mpc.problem.nv]
    assert state["plan"].tolist() == z.tolist()
    twin = s.mpc()
    twin.restore(state)
    mpc.hold()
    twin.hold()
    assert mpc.state()["plan"].tolist() == twin.state()["plan"].tolist()
    np.testing.assert_array_equal(mpc.state()["plan"][:-1], z[1:])
