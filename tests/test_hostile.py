"""The run-time contract under hostile use (issue 17): one test per attack that broke it."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import ofmpc.solvers
from ofmpc import MPC, ARXModel, Limits, Status
from ofmpc.exceptions import ConfigurationError, InvalidOptionError, MeasurementError
from ofmpc.solvers import available_backends, get_backend

PAPER = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
LIMITS = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.3)
BACKENDS = [b for b in available_backends(include_qpsolvers=True) if b != "qr"]
NATIVE = [b for b in ("daqp", "osqp", "proxsuite", "clarabel") if b in available_backends()]
needs_daqp = pytest.mark.skipif("daqp" not in available_backends(), reason="needs daqp")


def _loop(mpcs, steps=200):
    """Run controllers side by side on the same measurements (the first one's plant)."""
    y1 = y2 = u1 = u2 = 0.0
    out = [[] for _ in mpcs]
    for k in range(steps):
        y = 0.0047 * u1 + 0.0044 * u2 + 1.81 * y1 - 0.82 * y2
        w = 1.2 if (k // 60) % 2 == 0 else 0.1
        us = [float(m.step(y, w)[0]) for m in mpcs]
        for o, u in zip(out, us, strict=True):
            o.append(u)
        u2, u1, y2, y1 = u1, us[0], y1, y
    return [np.array(o) for o in out]


@pytest.mark.parametrize("name", BACKENDS)
def test_copies_and_pickles_run_in_lockstep_with_the_original(name):
    """A copy re-creates its backend from the problem data (fresh workspace, its own bounds)
    and continues from the state: its moves equal the original's."""
    mpc = MPC(PAPER, N=10, limits=LIMITS, solver=name, fast_path=False)
    _loop([mpc], 30)
    twins = [copy.deepcopy(mpc), pickle.loads(pickle.dumps(mpc)), copy.copy(mpc)]
    assert all(t.qp is not mpc.qp for t in twins)
    runs = _loop([mpc, *twins], 150)
    for other in runs[1:]:
        np.testing.assert_allclose(other, runs[0], rtol=0, atol=1e-10)


def test_a_backend_instance_serves_one_controller():
    backend = get_backend(NATIVE[0]) if NATIVE else pytest.skip("no QP backend")
    first = MPC(PAPER, N=10, limits=LIMITS, solver=backend)
    with pytest.raises(ConfigurationError, match="already serves another controller"):
        MPC(PAPER, N=10, limits=LIMITS, solver=backend)
    second = MPC(PAPER, N=10, limits=LIMITS, solver=backend.fresh())  # the documented way
    a, b = _loop([first, second], 100)
    np.testing.assert_allclose(a, b, atol=1e-10)


@needs_daqp
def test_only_the_input_outside_its_range_recovers():
    """2 x 2; input 0 was driven to 3 (manual mode) beyond u_max = 1 with |du| <= 0.1: it
    walks back at the rate limit while input 1 follows its reference step at once."""
    model = ARXModel(A=[np.diag([-0.5, -0.6])], B=[np.eye(2)], dt=0.1)
    lim = Limits(du_min=-0.1, du_max=0.1, u_min=-1.0, u_max=1.0)
    mpc = MPC(model, N=8, Nu=3, Qu=0.1, limits=lim, solver="daqp")
    mpc.reset(y=[2.0, 0.0], u=[3.0, 0.0])
    u = mpc.step([2.0, 0.0], [0.5, 0.5])
    assert mpc.last.path == "recovery" and mpc.last.status is Status.OPTIMAL
    assert u[0] == pytest.approx(2.9, abs=1e-12)  # at the rate limit toward the range
    assert u[1] == pytest.approx(0.1, abs=1e-12)  # the healthy input moves (rate-limited)
    whole = MPC(model, N=8, Nu=3, Qu=0.1, limits=lim, solver="daqp")
    whole.reset(y=[2.0, 0.0], u=[3.0, 3.0])  # both outside: the plain recovery
    whole.step([2.0, 0.0], [0.5, 0.5])
    assert whole.last.path == "recovery" and whole.last.status is Status.INFEASIBLE


@needs_daqp
def test_rounding_at_a_bound_is_not_a_recovery():
    """du_min = 0 (the input may only rise) resting at u_max: 6.7e-16 of rounding above
    u_max used to make every later step a recovery; now the step holds and QPs go on."""
    lim = Limits(du_min=0.0, du_max=0.1, u_max=1.0)
    mpc = MPC(PAPER, N=10, limits=lim, solver="daqp")
    mpc.reset(y=[0.0], u=[1.0 + 6.7e-16])
    paths = []
    for _ in range(40):
        mpc.step(0.0, 5.0)
        paths.append(mpc.last.path)
    assert "recovery" not in paths and set(paths) <= {"qp", "fast"}
    assert np.all(mpc.u_prev <= 1.0 + 1e-15)


@needs_daqp
def test_configuration_is_read_only_and_changed_through_verbs():
    mpc = MPC(PAPER, N=10, limits=LIMITS, solver="daqp")
    with pytest.raises(AttributeError):
        mpc.limits = Limits(u_max=0.5)  # type: ignore[misc]
    with pytest.raises(TypeError):
        mpc.options["limit_tol"] = 1.0  # type: ignore[index]
    _loop([mpc], 40)
    u_before = float(mpc.u_prev[0])
    mpc.update_limits(Limits(du_min=-0.02, du_max=0.02, u_min=-0.1, u_max=0.5))
    u = np.concatenate([[u_before], _loop([mpc], 120)[0]])
    assert np.abs(np.diff(u)).max() <= 0.02 + 1e-12  # the new rate limit, from the next step
    assert u_before > 0.5 and u[1] == pytest.approx(u_before - 0.02)  # recovering into range
    assert u[-60:].max() <= 0.5  # and within it once back
    with pytest.raises(InvalidOptionError, match="^limit_tol"):
        mpc.update_options(limit_tol=float("nan"))
    mpc.update_options(fast_path=False)
    assert mpc.options["fast_path"] is False
    _loop([mpc], 5)
    assert mpc.last.path in ("qp", "fallback", "recovery")
    with pytest.raises(ConfigurationError):  # a bad limit leaves the controller as it was
        mpc.update_limits(Limits(u_max=[1.0, 2.0]))
    assert mpc.limits.u_max == 0.5


def test_implausible_inputs_and_foreign_states_are_rejected():
    mpc = MPC(PAPER, N=10, limits=Limits(u_min=-1.0, u_max=2.0))
    mpc.step(0.0, 1.0)
    before = mpc.state()
    with pytest.raises(MeasurementError, match="^u_applied: input 0 = -1e\\+100 is outside"):
        mpc.step(0.0, 1.0, u_applied=-1e100)
    with pytest.raises(MeasurementError, match="^u_applied: input 0 = 6 is outside"):
        mpc.step(0.0, 1.0, u_applied=6.0)  # window [-1 - 3, 2 + 3]
    mpc.step(0.0, 1.0, u_applied=4.5)  # inside the window: accepted (saturated actuator)
    other = MPC(ARXModel(a=[-1.7, 0.75], b=[0.008, 0.006], dt=0.1), N=10,
                limits=Limits(u_min=-1.0, u_max=2.0))
    with pytest.raises(ConfigurationError, match="another model, horizons or weights"):
        other.restore(before)
    other.restore(before, same_model=False)  # a deliberate hand-over


def test_masked_arrays_and_nan_anywhere_in_a_preview_are_rejected():
    mpc = MPC(PAPER, N=10)
    y = np.ma.masked_array([np.nan], mask=[True])
    with pytest.raises(MeasurementError, match="masked array"):
        mpc.step(y, 1.0)
    big = np.ma.masked_array(np.full(9, np.nan), mask=True)
    with pytest.raises(MeasurementError, match="masked array"):
        MPC(ARXModel(A=[np.eye(9) * 0.5], B=[np.eye(9)], dt=0.1), N=3).step(big, np.zeros(9))
    preview = np.ones((30, 1))
    preview[25] = np.nan  # beyond row N = 10
    with pytest.raises(MeasurementError, match="whole preview"):
        mpc.step(0.0, preview)
    assert mpc.k == 0


@pytest.mark.parametrize("name", NATIVE)
def test_huge_data_is_refused_or_tracked(name):
    """Beyond data_range (1e9): a clear MeasurementError, state unchanged; within it
    (w = 1e8, u limits 1e9) every backend tracks with verified plans."""
    lim = Limits(du_min=-1e8, du_max=1e8, u_min=-1e9, u_max=1e9)
    mpc = MPC(PAPER, N=10, limits=lim, solver=name)
    with pytest.raises(MeasurementError, match="supported data range"):
        mpc.step(0.0, 1e12)
    y1 = y2 = u1 = u2 = 0.0
    paths, raws = [], []
    for _ in range(300):
        y = 0.0047 * u1 + 0.0044 * u2 + 1.81 * y1 - 0.82 * y2
        u = float(mpc.step(y, 1e8)[0])
        paths.append(mpc.last.path)
        raws.append(mpc.last.raw_status)
        u2, u1, y2, y1 = u1, u, y1, y
    assert "fallback" not in paths and abs(y - 1e8) <= 1e-6 * 1e8
    # the QPs of data this large went to the solver in scaled units (scaled_solve)
    scaled = [r for p, r in zip(paths, raws, strict=True) if p == "qp" and "(scaled 1/" in r]
    assert scaled and len(scaled) == paths.count("qp")


def test_every_daqp_exit_flag_is_mapped():
    from ofmpc.solvers import daqp_

    for flag in (1, 2, -1, -2, -3, -4, -5, -6, -7, -8):
        assert flag in daqp_._STATUS


def test_the_notes_the_budget_error_points_to_exist():
    notes = ofmpc.solvers.backend_notes()
    if "proxsuite" in available_backends():
        assert "proxsuite" in notes and notes["proxsuite"]


def test_weights_and_folded_maps_cannot_be_edited_in_place():
    mpc = MPC(PAPER, N=10, Qu=0.1, limits=Limits(du_max=1.0, y_max=1.2))
    for owner, name in (("problem", "Qy_bar"), ("problem", "Qu_bar"), ("problem", "A_v"),
                        ("problem", "K_g"), ("problem", "H"), ("problem", "C"),
                        ("fastpath", "K_c1"), ("fastpath", "R"), ("fastpath", "W")):
        with pytest.raises(ValueError, match="read-only"):
            getattr(getattr(mpc, owner), name)[0, 0] = 5.0
    with pytest.raises(AttributeError, match="immutable"):
        mpc.problem.No = 3  # nor can its attributes be rebound
    mpc.step(0.0, 1.0)
    with pytest.raises(AttributeError, match="read-only"):
        mpc.last.path = "qp"  # type: ignore[misc]  # the record of a step is frozen
    mpc.update_options(limit_tol=1e-7)  # the validated way rebuilds the problem
    assert mpc.options["limit_tol"] == 1e-7
