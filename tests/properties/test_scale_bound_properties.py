"""The scaled-solve decision by a bound (:meth:`StepWorkspace.exceeds`), on drawn set-ups.

A QP step hands its QP to the solver in scaled units when the data scale (the largest of
``|g|`` and the finite row bounds) is beyond ``SCALE_FROM``.  After ``fill`` with a constant
reference the decision is first taken from the bound ``k ||d||_2 + c``: that bound must
hold on every drawn controller and data vector, and the decision must be the data
scale's own at every threshold, those at the scale itself (to one ulp) included.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from ofmpc._ladder import SCALE_FROM
from ofmpc.testing import strategies as sts

from .conftest import examples

ALL_LIMITS = ("du", "u", "y")


@examples(25)
@given(sts.scenarios(limits=ALL_LIMITS, steps=20), st.integers(0, 2**32 - 1),
       st.integers(-3, 9))
def test_the_bound_holds_and_decides_as_the_data_scale(s, seed, exponent):
    mpc = s.mpc(solver="qr")
    ws = mpc.problem.workspace()
    ny = mpc.ny
    rng = np.random.default_rng(seed)
    size = ny + mpc.predictor.history_size
    d = rng.standard_normal(size) * 10.0 ** exponent
    for j in range(size):  # one entry at a time: each column of K_g and Z2 alone
        e = np.zeros(size)
        e[j] = d[j]
        ws.fill(e, e[ny:], e[:ny])
        assert ws.data_scale() <= ws._bound[0] * abs(d[j]) + ws._bound[1], j
    ws.fill(d, d[ny:], d[:ny])
    scale = ws.data_scale()
    k, c = ws._bound
    assert scale <= k * math.sqrt(float(d @ d)) + c
    for limit in (SCALE_FROM, scale, np.nextafter(scale, 0.0), np.nextafter(scale, np.inf),
                  scale / 2, 2 * scale, k * math.sqrt(float(d @ d)) + c):
        assert ws.exceeds(limit) == (scale > limit), limit
    ws.recovering(np.zeros(mpc.nu, dtype=bool), np.zeros(mpc.nu), np.zeros(mpc.nu))
    assert ws.exceeds(scale) is False and ws.exceeds(np.nextafter(scale, 0.0)) is True
