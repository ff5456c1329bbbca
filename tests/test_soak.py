"""Soak: 10^6 closed-loop steps with disturbances, limits and faults (slow, not default).

Run it with::

    PYTHONPATH=src python -m pytest -m slow -s tests/test_soak.py

(``OFMPC_SOAK_STEPS`` changes the number of steps; default 10^6.)  A mismatched plant
with changing input and output disturbances, measurement noise and a reference that
jumps every few hundred steps, some of it beyond the soft output limit; hard rate and
amplitude limits active a good part of the time.  Every 2500 steps one fault, in turn:
an iteration-limit failure and an infeasible QP injected through the real DAQP solver
(:class:`tests.test_faults.Injecting`), a 1 ns time budget, a rejected NaN measurement
followed by ``hold()``, and a restart from a pickled ``state()`` into a new controller.

Checked at every step: a finite move within the hard limits; the incremental bookkeeping
(``u_k - u_0`` against a compensated sum of the reported ``du``, eq. (32)); each injected
failure gives its documented status and the shifted, clipped previous plan; a restart
gives the move the running controller gives.  The figures are printed at the end.
"""

from __future__ import annotations

import math
import os
import pickle
import time
from collections import Counter

import numpy as np
import pytest

from ofmpc import MPC, ARXModel, Limits
from ofmpc.exceptions import ConfigurationError, MeasurementError
from ofmpc.solvers import Status

from .test_faults import Injecting, installed

STEPS = int(os.environ.get("OFMPC_SOAK_STEPS", "1000000"))
FAULT_EVERY = 2500
FAULTS = ("iteration_limit", "infeasible", "time_limit", "nan_then_hold", "restart", "manual",
          "attack")
#: A foreign controller state (another model with the same sizes): restore must refuse it.
FOREIGN = MPC(ARXModel(a=[-1.7, 0.75], b=[0.008, 0.006], dt=0.1), N=10, Nu=10, Qu=0.3,
              limits=Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.3)).state()
MODEL = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
LIMITS = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.3)
#: The plant: the model with its gain +8 % and its poles moved (stable, mismatched).
PLANT_A, PLANT_B = (-1.805, 0.816), (0.0056, 0.0052)
#: DAQP gives no infeasibility certificate, so its "infeasible" is reported INACCURATE
#: (the solver layer keeps INFEASIBLE for checked certificates only).
DOCUMENTED = {"iteration_limit": {Status.ITERATION_LIMIT}, "infeasible": {Status.INACCURATE}}


def new_controller() -> MPC:
    return MPC(MODEL, N=10, Nu=10, Qy=1.0, Qu=0.3, limits=LIMITS, solver=Injecting())


class Compensated:
    """Neumaier's compensated running sum: the exact sum of the terms to ~1 ulp."""

    def __init__(self) -> None:
        self.s = self.c = 0.0

    def add(self, x: float) -> None:
        t = self.s + x
        if abs(self.s) >= abs(x):
            self.c += (self.s - t) + x
        else:
            self.c += (x - t) + self.s
        self.s = t

    @property
    def value(self) -> float:
        return self.s + self.c


@pytest.mark.slow
@pytest.mark.skipif(not installed("daqp"), reason="the soak uses DAQP (the fastest backend)")
def test_soak():
    rng = np.random.default_rng(20240611)
    mpc = new_controller()
    du_lo, du_hi, u_lo, u_hi = -0.08, 0.08, -0.2, 1.6
    y1 = y2 = 0.0  # plant outputs y_{k-1}, y_{k-2}
    p1 = p2 = 0.0  # plant inputs (with disturbance) u_{k-1}, u_{k-2}
    u0 = float(mpc.u_prev[0])
    total = Compensated()
    w, d_in, d_out = 0.0, 0.0, 0.0
    paths, statuses, faults, injected = Counter(), Counter(), Counter(), Counter()
    worst_violation = worst_drift = worst_restart = worst_du = 0.0
    verified_iterates = budget_fallbacks = 0
    rejected_plans: list[str] = []
    rejected = holds = recoveries = restart_fallbacks = 0
    pending: tuple[str, np.ndarray, np.ndarray] | None = None
    prev_plan = None
    t0 = time.perf_counter()
    for k in range(STEPS):
        if k % 400 == 0:
            w = float(rng.uniform(-0.3, 1.5))  # above y_max = 1.3 at times
        if k % 700 == 0:
            d_in = float(rng.uniform(-0.3, 0.3))
        if k % 1100 == 0:
            d_out = float(rng.uniform(-0.2, 0.2))
        y_true = PLANT_B[0] * p1 + PLANT_B[1] * p2 - PLANT_A[0] * y1 - PLANT_A[1] * y2
        y = y_true + d_out + 5e-4 * float(rng.standard_normal())
        fault = FAULTS[(k // FAULT_EVERY) % len(FAULTS)] if k % FAULT_EVERY == 0 and k else None
        u_before = float(mpc.u_prev[0])
        if fault:
            faults[fault] += 1
        if fault in DOCUMENTED:  # consumed by the next QP solve (the fast path solves none)
            mpc.qp.inject(fault)
            pending = (fault, len(mpc.qp.injected))
        if fault == "nan_then_hold":
            state = mpc.state()
            with pytest.raises(MeasurementError):
                mpc.step(math.nan, w)
            assert mpc.state()["history"].tolist() == state["history"].tolist()
            rejected += 1
            u = mpc.hold(y)
            holds += 1
        elif fault == "restart":
            restarted = new_controller()
            restarted.restore(pickle.loads(pickle.dumps(mpc.state())))
            for m in (mpc, restarted):  # a failure right away: both fall back on the plan
                m.qp.inject("iteration_limit")
            u = mpc.step(y, w)
            u_new = restarted.step(y, w)
            worst_restart = max(worst_restart, float(np.max(np.abs(u - u_new))))
            mpc = restarted
            u = u_new
            restart_fallbacks += mpc.last.path == "fallback"
        elif fault == "manual":  # the actuator was driven beyond u_max by hand
            u = mpc.step(y, w, u_applied=u_hi + 0.5)
            assert mpc.last.path == "recovery" and float(mpc.last.du[0]) == du_lo
            u0, total, u_before = u_hi + 0.5, Compensated(), u_hi + 0.5
        elif fault == "attack":  # hostile calls: each refused, the state unchanged
            state = mpc.state()
            for bad in (1e12, np.ma.masked_array([y], mask=[True])):
                with pytest.raises(MeasurementError):
                    mpc.step(bad, w)
            with pytest.raises(MeasurementError):
                mpc.step(y, w, u_applied=-1e100)
            with pytest.raises(ConfigurationError):
                mpc.restore(FOREIGN)
            assert pickle.dumps(mpc.state()) == pickle.dumps(state)
            rejected += 4
            u = mpc.step(y, w)
        else:
            u = mpc.step(y, w, time_limit=1e-9 if fault == "time_limit" else None)
        info = mpc.last
        uk, duk = float(u[0]), float(info.du[0])
        if info.path == "fallback" and fault is None and pending is None:
            rejected_plans.append(info.raw_status)  # no fault planted: the check said no
        if fault == "time_limit" and info.path != "fast":  # the step's budget was spent
            assert info.status is Status.TIME_LIMIT and info.path == "fallback", info
            budget_fallbacks += 1
        paths[info.path] += 1
        statuses[info.status] += 1
        # an injection consumed by this step: documented status and fallback
        if pending is not None and len(mpc.qp.injected) > pending[1]:
            kind = pending[0]
            status = mpc.qp.injected[-1]
            injected[(kind, status.value)] += 1
            if status is not Status.OPTIMAL and info.path == "qp":
                # the last iterate of a stopped solve, proved optimal by the check
                assert "last iterate" in info.raw_status and info.status is Status.OPTIMAL, (
                    info.raw_status, info.status, status)
                verified_iterates += 1
            elif status is not Status.OPTIMAL:  # a one-iteration solve can succeed
                assert status in DOCUMENTED[kind], (k, kind, status)
                assert info.path == "fallback" and info.status is status
                lo = max(du_lo, u_lo - u_before)
                hi = min(du_hi, u_hi - u_before)
                assert duk == min(max(float(prev_plan[1, 0]), lo), hi)
            pending = None
        # every step: finite, within the hard limits, bookkeeping exact to rounding
        assert math.isfinite(uk) and math.isfinite(y)
        if info.path == "recovery":  # back toward the range at the rate limit, from above
            assert duk == du_lo and uk > u_hi - 0.08, (k, uk, duk)
            recoveries += 1
        else:
            worst_violation = max(worst_violation, uk - u_hi, u_lo - uk, 0.0)
        worst_violation = max(worst_violation, duk - du_hi, du_lo - duk)
        worst_du = max(worst_du, duk - du_hi, du_lo - duk, 0.0)
        total.add(duk)
        drift = abs((uk - u0) - total.value)
        worst_drift = max(worst_drift, drift)
        assert uk == float(mpc.u_prev[0])
        prev_plan = info.plan
        p2, p1 = p1, uk + d_in
        y2, y1 = y1, y_true
    wall = time.perf_counter() - t0
    fallbacks = paths["fallback"]
    report = {
        "steps": STEPS,
        "wall_s": round(wall, 1),
        "us_per_step": round(1e6 * wall / STEPS, 1),
        "paths": dict(paths),
        "statuses": {s.value: n for s, n in statuses.items()},
        "faults": dict(faults),
        "injections (kind, status)": {f"{a}:{b}": n for (a, b), n in injected.items()},
        "fallbacks": fallbacks,
        "rejected": rejected,
        "holds": holds,
        "recoveries": recoveries,
        "max_hard_violation": worst_violation,
        "max_du_violation": worst_du,
        "verified_last_iterates": verified_iterates,
        "time_limit_fallbacks": budget_fallbacks,
        "restart_fallbacks": restart_fallbacks,
        "unplanted_fallbacks": len(rejected_plans),
        "first_unplanted": rejected_plans[:3],
        "max_bookkeeping_drift": worst_drift,
        "max_restart_move_difference": worst_restart,
        "final_u_minus_u0": uk - u0,
    }
    print("\nsoak:", report)
    # the applied move is projected onto the hard limits after verification: du exactly,
    # u = u_{k-1} + du to the rounding of that addition (1e-12 relative)
    assert worst_du == 0.0
    assert worst_violation <= 1e-12 * 1.6
    # u_k = u_{k-1} + du_k in floats: a rounding error of at most eps |u| per step
    assert worst_drift <= STEPS * np.finfo(float).eps * 2.0
    assert worst_restart <= 1e-9
    assert paths["qp"] > STEPS // 20 and paths["fast"] > STEPS // 5  # limits really active
    assert sum(n for (_, s), n in injected.items() if s != "optimal") > 0
    assert budget_fallbacks > 0  # the 1 ns budgets are honoured and checked
    assert recoveries >= faults["manual"] * 6  # 0.5 above u_max: 7 moves of 0.08 back
    # DAQP plans the optimality check refused with no fault planted: honest fallbacks,
    # rare (15 of 438,000 QP steps when measured)
    assert len(rejected_plans) <= 1e-4 * paths["qp"]
    assert fallbacks + verified_iterates == budget_fallbacks + len(rejected_plans) + (
        restart_fallbacks) + sum(
        n for (_, s), n in injected.items() if s != "optimal")
