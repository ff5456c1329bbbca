"""A test of the tests: planted mutants of the controller must each be caught.

Each mutant breaks one guarantee the way a plausible bug would (the verification off,
the time limit dropped, ``hold()`` not shifting the inputs, ``state()`` dropping the plan,
the recovery off, ...).  The detectors are the suite's own checks: targeted tests and a
short soak (``tests/test_soak.py`` with fewer steps).  A mutant is killed when one
detector fails under it; every mutant must be killed, and the detectors must all pass
on the code as it is.  The kill rate is printed (``pytest -s tests/test_mutants.py``).
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Callable, Iterator

import numpy as np
import pytest

import ofmpc
from ofmpc import _stepping, refine
from ofmpc import controller as ctl
from ofmpc.exceptions import MeasurementError
from ofmpc.fastpath import FastPath
from ofmpc.problem import Problem
from ofmpc.refine import ActiveSetCheck, Verdict

from . import (
    test_certificate,
    test_faults,
    test_hostile,
    test_output_limits,
    test_soak,
    test_step_core,
)

needs_daqp = pytest.mark.skipif("daqp" not in ofmpc.available_backends(),
                                reason="the detectors use DAQP")
PAPER = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)


# -- the mutants ------------------------------------------------------------------------
def _no_verification(mp: pytest.MonkeyPatch) -> None:
    def accept(self, x, g, l, u, duals=None, certify=True, deadline=None,  # noqa: E741
               unit=1.0):
        return Verdict(x.copy(), True, "", 0.0, 0.0, 0.0, 0, 0, 0.0)
    mp.setattr(ActiveSetCheck, "refine", accept)


def _certificate_accepts_every_point(mp: pytest.MonkeyPatch) -> None:
    def accept(check, x, g, E, gap, duals, unit=1.0):
        return Verdict(x.copy(), True, "", 0.0, 0.0, 0.0, 0, 0, 0.0)
    mp.setattr(refine, "certified", accept)  # the solver's multipliers taken on trust


def _time_limit_dropped(mp: pytest.MonkeyPatch) -> None:
    qp = ctl.MPC._qp

    def no_budget(self, dn, hn, w, u_prev, lo, hi, time_limit, t0, out):
        return qp(self, dn, hn, w, u_prev, lo, hi, None, t0, out)
    mp.setattr(ctl.MPC, "_qp", no_budget)


def _hold_does_not_shift_inputs(mp: pytest.MonkeyPatch) -> None:
    hold = ctl.MPC.hold

    def stuck(self, y=None):
        self.predictor.push_input = lambda h, u: None  # the input history stays put
        try:
            return hold(self, y)
        finally:
            del self.predictor.push_input
    mp.setattr(ctl.MPC, "hold", stuck)


def _state_drops_the_plan(mp: pytest.MonkeyPatch) -> None:
    state = ctl.MPC.state
    mp.setattr(ctl.MPC, "state", lambda self: {**state(self), "plan": None})


def _recovery_disabled(mp: pytest.MonkeyPatch) -> None:
    def fall_back(self, u_prev, lo, hi):
        sol = ofmpc.solvers.Solution(x=np.zeros(0), status=ofmpc.Status.INFEASIBLE,
                                     raw_status="mutant")
        return self._fallback(u_prev, sol, 0.0)
    mp.setattr(ctl.MPC, "_recovery", fall_back)


def _projection_disabled(mp: pytest.MonkeyPatch) -> None:
    mp.setattr(Problem, "project", lambda self, du0, u_prev, bounds=None: du0)
    mp.setattr(_stepping, "project1", lambda du0, up, *lim: du0)  # the scalar route's


def _fallback_not_shifted(mp: pytest.MonkeyPatch) -> None:
    mp.setattr(ctl.MPC, "_shifted", lambda self, v: v.copy())


def _rejected_step_changes_state(mp: pytest.MonkeyPatch) -> None:
    step = ctl.MPC.step

    def leaky(self, y, w, **kw):
        try:
            return step(self, y, w, **kw)
        except MeasurementError:
            self.k += 1
            self._h[0] += 1e-3
            raise
    mp.setattr(ctl.MPC, "step", leaky)


def _data_range_dropped(mp: pytest.MonkeyPatch) -> None:
    mp.setattr(ctl.MPC, "_plausible", lambda self, y, w, ua, dist=None: None)


def _fingerprint_ignored(mp: pytest.MonkeyPatch) -> None:
    restore = ctl.MPC.restore
    mp.setattr(ctl.MPC, "restore", lambda self, s, same_model=True: restore(self, s,
                                                                              same_model=False))


def _lean_test_accepts_every_plan(mp: pytest.MonkeyPatch) -> None:
    scaled = FastPath.scaled_rows

    def blind(self):
        out = scaled(self)
        return None if out is None else (out[0], np.full(out[1].shape, np.inf))
    mp.setattr(FastPath, "scaled_rows", blind)


MUTANTS: dict[str, Callable[[pytest.MonkeyPatch], None]] = {
    "verification disabled": _no_verification,
    "the certificate accepts every point with multipliers": _certificate_accepts_every_point,
    "time limit dropped": _time_limit_dropped,
    "hold() does not shift the inputs": _hold_does_not_shift_inputs,
    "state() drops the plan": _state_drops_the_plan,
    "recovery disabled": _recovery_disabled,
    "projection onto the hard limits disabled": _projection_disabled,
    "fallback plan not shifted": _fallback_not_shifted,
    "a rejected step changes the state": _rejected_step_changes_state,
    "data range and u_applied window dropped": _data_range_dropped,
    "restore() ignores the model fingerprint": _fingerprint_ignored,
    "the lean routes' fast-path test accepts every plan": _lean_test_accepts_every_plan,
}


# -- the detectors: the suite's own checks ------------------------------------------------
def _soak(mp: pytest.MonkeyPatch) -> None:
    mp.setattr(test_soak, "STEPS", 60_000)
    test_soak.test_soak()


DETECTORS: dict[str, Callable[[pytest.MonkeyPatch], None]] = {
    "suboptimal plan caught": lambda mp: (
        test_output_limits.test_a_feasible_suboptimal_plan_is_caught_by_the_optimality_check()),
    "time budget": lambda mp: test_faults.test_time_budget_gives_documented_status_and_fallback(
        "daqp"),
    "hold shifts": lambda mp: (
        test_faults.test_hold_reapplies_the_last_move_and_shifts_both_histories("siso-limits")),
    "restore after a fallback": lambda mp: test_faults.test_state_restores_after_a_fallback(
        "daqp"),
    "recovery": lambda mp: test_faults.test_unreachable_limits_recover_on_every_backend("daqp"),
    "applied moves exact": lambda mp: (
        test_output_limits.test_applied_moves_meet_the_hard_limits_exactly("daqp")),
    "rejected step": lambda mp: (
        test_faults.test_rejected_step_leaves_state_exactly_unchanged("mimo-limits")),
    "implausible inputs": lambda mp: (
        test_hostile.test_implausible_inputs_and_foreign_states_are_rejected()),
    "lean routes = general route": lambda mp: (
        test_step_core.test_the_siso_float_route_equals_the_array_route_in_both_forms(
            "incremental", test_step_core.ROUTE_LIMITS)),
    "certificate": lambda mp: (
        test_certificate.test_a_wrong_certificate_is_refused_and_the_general_way_decides(
            "a multiplier on a row off its bound", np.array([0.4, 0.4]), np.array([1.6]))),
    "soak (60 000 steps)": _soak,
}


@contextlib.contextmanager
def _planted(mutant: str | None) -> Iterator[pytest.MonkeyPatch]:
    mp = pytest.MonkeyPatch()
    try:
        if mutant is not None:
            MUTANTS[mutant](mp)
        yield mp
    finally:
        mp.undo()


def _misfit(mutant: str | None, exc: BaseException) -> None:
    """A mutant whose stand-in no longer takes the arguments the code passes is no kill.

    (The verification-off mutant was twice 'killed' by a TypeError after ``refine`` took
    a new argument, once by the soak alone.)
    """
    if isinstance(exc, TypeError) and re.search(r"positional argument|keyword argument",
                                                str(exc)):
        raise AssertionError(f"the mutant {mutant!r} does not fit the code: {exc}") from exc


def _first_failure(mutant: str | None) -> str | None:
    """The first detector that fails with ``mutant`` planted (None: all pass)."""
    for name, detect in DETECTORS.items():
        with _planted(mutant) as mp:
            try:
                detect(mp)
            except (Exception, pytest.fail.Exception) as exc:  # noqa: BLE001 - any failure kills
                _misfit(mutant, exc)
                return f"{name}: {type(exc).__name__}"
    return None


@needs_daqp
def test_the_detectors_pass_on_the_code_as_it_is():
    assert _first_failure(None) is None


@needs_daqp
def test_every_planted_mutant_is_killed():
    killed = {m: _first_failure(m) for m in MUTANTS}
    rate = sum(v is not None for v in killed.values()) / len(killed)
    print(f"\nmutant kill rate {rate:.0%} ({len(killed)} mutants)")
    for m, by in killed.items():
        print(f"  {m}: {'killed by ' + by if by else 'SURVIVED'}")
    assert all(killed.values()), {m: by for m, by in killed.items() if by is None}


@pytest.mark.slow
@needs_daqp
def test_the_soak_alone_kills_most_mutants():
    """The soak by itself (60 000 steps, its planted faults) against every mutant."""
    killed = {}
    for m in MUTANTS:
        with _planted(m) as mp:
            try:
                _soak(mp)
                killed[m] = False
            except (Exception, pytest.fail.Exception) as exc:  # noqa: BLE001
                _misfit(m, exc)
                killed[m] = True
    rate = sum(killed.values()) / len(killed)
    print(f"\nsoak-only kill rate {rate:.0%}: survivors {[m for m, k in killed.items() if not k]}")
    assert rate >= SOAK_KILL_RATE


#: Measured: 8 of 12 (9 of 11 before DAQP's multipliers became the check's certificate).
#: The four the soak alone misses are killed by the targeted detectors: the verification
#: off and the certificate taken on trust need a wrong solver (the soak's DAQP is right);
#: hold() not shifting the inputs changes nothing the soak compares (its plans stay
#: feasible); and with the projection off, every plan the soak applies now meets its
#: bounds exactly anyway (DAQP's certified points, the general way's refined plans after
#: iterative refinement, where the refined plans had been off by rounding), so only
#: "applied moves exact" (a point a little beyond a limit) shows it.
SOAK_KILL_RATE = 0.65
