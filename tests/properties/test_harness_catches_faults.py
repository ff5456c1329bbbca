"""Every invariant catches a planted fault (an invariant that cannot fail is a defect).

Each test feeds an invariant a deliberately wrong component from :mod:`.faults` and
asserts the ``AssertionError``; where it matters, the same call on the correct component
passes (so the failure is the fault's, not the set-up's).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given

import ofmpc
from ofmpc import MPC, ARXModel, Limits, Predictor
from ofmpc.testing import invariants as inv
from ofmpc.testing import strategies as sts

from ..conftest import random_stable_arx
from .conftest import NATIVE_QP, examples, needs_qp
from .faults import (
    DoubledHessian,
    DropsRows,
    EagerMPC,
    Float32Actuator,
    LaxMPC,
    PerturbedPredictor,
    TrustsWarmStart,
    UnanchoredPredictor,
)

MODEL = ARXModel(a=[-0.8], b=[0.2], dt=0.1)  # first order, unit gain
PLANT = ARXModel(a=[-0.82], b=[0.25], dt=0.1)  # gain 1.39, slower pole
#: Limits that the unconstrained step response breaks: the aggressive tuning overshoots
#: u_max, moves faster than du_max and overshoots y_max.
LIMITS = Limits(du_min=-0.3, du_max=0.3, u_min=-0.2, u_max=1.3, y_min=-0.5, y_max=1.02)
HARD = Limits(du_min=-0.3, du_max=0.3, u_min=-0.2, u_max=1.3)
TUNING = {"N": 10, "Nu": 3, "Qu": 0.05}
QP = NATIVE_QP[0] if NATIVE_QP else "daqp"


# -- predictor consistency --------------------------------------------------------------------
@pytest.mark.parametrize("which", ["G", "M"])
@pytest.mark.parametrize("form", ["incremental", "positional"])
def test_predictor_consistency_catches_a_perturbed_map(which, form):
    rng = np.random.default_rng(3)
    model = random_stable_arx(rng, 3, 2, 3)
    plan, past = np.ones((4, 3)), rng.normal(size=(5, 3))
    inv.assert_predictor_consistent(Predictor(model, 8, 4, form), plan, past)  # the control
    wrong = PerturbedPredictor(model, 8, 4, form, which=which)
    with pytest.raises(AssertionError, match="predictor inconsistent with its model"):
        inv.assert_predictor_consistent(wrong, plan, past)


@examples(10)
@given(sts.arx_models())
def test_predictor_consistency_catches_a_perturbed_G_on_every_model(model):
    pred = PerturbedPredictor(model, 6, 3)
    with pytest.raises(AssertionError, match="predictor inconsistent"):
        inv.assert_predictor_consistent(pred, np.ones((3, model.nu)), np.ones((model.n, model.nu)))


# -- offset-free ------------------------------------------------------------------------------
SIGNALS = {"reference": 1.0, "input_disturbance": 0.1, "output_disturbance": -0.05}


def test_offset_free_catches_the_positional_form():
    """The positional form (no integrator: the paper's Fig. 2) leaves an offset."""
    inv.assert_offset_free(MPC(MODEL, **TUNING), PLANT, **SIGNALS)  # the control
    with pytest.raises(AssertionError, match="offset-free tracking failed"):
        inv.assert_offset_free(MPC(MODEL, **TUNING, form="positional"), PLANT, **SIGNALS)


def test_offset_free_catches_a_predictor_not_anchored_on_y_k(monkeypatch):
    monkeypatch.setattr(ofmpc.controller, "Predictor", UnanchoredPredictor)
    mpc = MPC(MODEL, **TUNING)
    assert isinstance(mpc.predictor, UnanchoredPredictor)
    # predictor consistency cannot see it: with a consistent history the predictions agree
    inv.assert_predictor_consistent(mpc.predictor, np.ones((3, 1)), np.ones((2, 1)))
    with pytest.raises(AssertionError, match="offset-free tracking failed"):
        inv.assert_offset_free(mpc, PLANT, steps=400, **SIGNALS)


@examples(8)
@given(sts.scenarios(form="positional", constant_signals=True))
def test_offset_free_catches_the_positional_form_on_generated_loops(s):
    """The positional form's weight on ``u`` itself leaves an offset that grows with the
    input the steady state needs; where that input is 0 (found by the nightly profile:
    a reference of 0.25 met by an output disturbance of 0.25) there is none to catch."""
    from ofmpc.testing.analysis import steady_state_input

    u_ss = steady_state_input(s.plant, s.reference, s.input_disturbance, s.output_disturbance)
    assume(np.max(np.abs(u_ss)) > 0.2)
    with pytest.raises(AssertionError, match="offset-free tracking failed"):
        inv.assert_offset_free(s.mpc(), s.plant, **s.signals)


# -- bookkeeping and rejected steps -----------------------------------------------------------
def test_bookkeeping_catches_an_applied_input_that_differs_from_the_record():
    inv.assert_incremental_bookkeeping(MPC(MODEL, **TUNING), PLANT, 200, **SIGNALS)
    with pytest.raises(AssertionError, match=r"u_\(k-1\)|u_k"):
        inv.assert_incremental_bookkeeping(
            Float32Actuator(MODEL, **TUNING), PLANT, 200, reference=1 / 3
        )


@pytest.mark.parametrize(
    "cls, match", [(EagerMPC, "changed the controller state"), (LaxMPC, "was accepted")]
)
def test_rejected_step_invariant_catches_state_changes_and_accepted_garbage(cls, match):
    good = MPC(MODEL, **TUNING)
    bad = cls(MODEL, **TUNING)
    for mpc in (good, bad):
        for k in range(5):
            mpc.step(0.1 * k, 1.0)
    inv.assert_rejected_step_leaves_state(good, 0.5, 1.0)
    with pytest.raises(AssertionError, match=match):
        inv.assert_rejected_step_leaves_state(bad, 0.5, 1.0)


# -- backends and limits (need a real QP solver) ----------------------------------------------
@needs_qp
def test_the_fault_scenario_has_active_limits():
    report = inv.assert_limits_respected(
        MPC(MODEL, **TUNING, limits=LIMITS, solver=QP), PLANT, 60, reference=1.0
    )
    assert report.active_steps >= 5


@needs_qp
def test_unconstrained_equivalence_catches_a_doubled_hessian():
    """Without limits the active set is empty: the optimality check computes the exact
    optimum itself, so a backend with a doubled Hessian is corrected (not merely caught),
    and the equivalence holds; the harness still catches it when the check is bypassed
    through the solver layer, as a user of ofmpc.solvers alone would see it."""
    mpc = MPC(MODEL, **TUNING)
    inv.assert_unconstrained_equivalence(mpc, [QP], PLANT, 30)
    inv.assert_unconstrained_equivalence(mpc, [DoubledHessian(inner=QP)], PLANT, 30)
    twin = MPC(MODEL, **TUNING, solver=DoubledHessian(inner=QP), fast_path=False)
    twin.step(0.0, 1.0)
    assert twin.last.path == "qp" and twin.last.verdict.moved > 0.1


@needs_qp
@pytest.mark.parametrize("drop", ["rows", "soft", "bounds"])
def test_backend_agreement_catches_a_backend_that_ignores_a_limit(drop):
    mpc = MPC(MODEL, **TUNING, limits=LIMITS, solver=QP)
    with pytest.raises(AssertionError, match="backend agreement of 'drops-rows'"):
        inv.assert_backends_agree(mpc, [QP, DropsRows(inner=QP, drop=drop)], PLANT, 40)


@needs_qp
@pytest.mark.parametrize(
    "drop, limits, options, match",
    [
        # the controller's optimality check (refine.py) corrects a plan whose active set
        # is one or two rows off: the loop stays right and the correction is recorded
        ("rows", HARD, {}, None),
        ("bounds", HARD, {}, "fell back"),  # the controller's own check rejects the plan
        ("rows", LIMITS, {}, "fell back"),
        ("soft", LIMITS, {}, "fell back"),
        ("rows", HARD, {"limit_tol": 1e3}, None),  # corrected whatever the tolerance
    ],
)
def test_limits_invariant_catches_a_backend_that_ignores_a_limit(drop, limits, options, match):
    good = MPC(MODEL, **TUNING, limits=limits, solver=QP, **options)
    inv.assert_limits_respected(good, PLANT, 60, reference=1.0)
    bad = MPC(MODEL, **TUNING, limits=limits, solver=DropsRows(inner=QP, drop=drop), **options)
    if match is None:
        from ofmpc.testing._runs import run

        inv.assert_limits_respected(bad, PLANT, 60, reference=1.0)
        bad.reset()
        _, records = run(bad, PLANT, 60, reference=np.ones((60, 1)))
        moved = [r.info.verdict.moved for r in records if r.info.verdict is not None]
        assert moved and max(moved) > 1e-3  # the solver's points were wrong, and corrected
        return
    with pytest.raises(AssertionError, match=match):
        inv.assert_limits_respected(bad, PLANT, 60, reference=1.0)


@needs_qp
def test_warm_start_invariant_catches_a_backend_that_returns_the_warm_start():
    inv.assert_warm_start_invariant(MPC(MODEL, **TUNING, limits=LIMITS, solver=QP), PLANT, 40)
    bad = MPC(MODEL, **TUNING, limits=LIMITS, solver=TrustsWarmStart(inner=QP))
    with pytest.raises(AssertionError, match="warm start"):
        inv.assert_warm_start_invariant(bad, PLANT, 40)


@needs_qp
def test_offset_free_with_limits_catches_the_positional_form():
    lim = Limits(du_min=-0.3, du_max=0.3, u_min=-2.0, u_max=2.0)
    inv.assert_offset_free(MPC(MODEL, **TUNING, limits=lim, solver=QP), PLANT, **SIGNALS)
    with pytest.raises(AssertionError, match="offset-free tracking failed") as exc:
        inv.assert_offset_free(
            MPC(MODEL, **TUNING, limits=lim, solver=QP, form="positional"), PLANT, **SIGNALS
        )
    assert not isinstance(exc.value, ofmpc.testing.StalledOnLimits)  # a fault, not the limits


def test_offset_free_refuses_limits_that_exclude_the_steady_state():
    """Not a fault but a precondition: u_max below the needed input -> ValueError."""
    lim = Limits(u_min=-0.5, u_max=0.5)  # the plant needs u = (1 + 0.05) / 1.39 - 0.1 ~ 0.66

    class _Limited:  # steady_state_allowed reads these only
        limits, ny, nu, N, Nu, No, form = lim, 1, 1, 10, 3, 0, "incremental"
        model = MODEL

    assert not inv.steady_state_allowed(_Limited, PLANT, 1.0, 0.1, -0.05)
    with pytest.raises(ValueError, match="do not allow the steady state"):
        inv.assert_offset_free(_Limited, PLANT, steps=10, **SIGNALS)
