"""Properties of generated C controllers on the harness's drawn closed loops.

The invariants of :mod:`ofmpc.testing` checked on the generated step: it agrees with the
Python controller (an independent implementation) step for step, the hard limits hold on
its own closed loop, it is offset-free, and a rejected step leaves its state.  Each
example compiles a controller (~0.3 s), so the counts are small.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ofmpc.codegen import CompilerNotFound, compile, find_compiler
from ofmpc.codegen._lockstep import lockstep
from ofmpc.exceptions import MeasurementError
from ofmpc.testing import steady_state_allowed
from ofmpc.testing import strategies as sts
from ofmpc.testing._closed_loop import _settling_steps

from .conftest import examples

try:
    find_compiler()
    NO_CC = ""
except CompilerNotFound as exc:  # pragma: no cover - the machine has gcc
    NO_CC = str(exc)

pytestmark = pytest.mark.skipif(bool(NO_CC), reason=NO_CC or "a C compiler is needed")


def _signals(s, steps):
    def rows(x, size):
        if x is None:
            return np.zeros((steps, size))
        a = np.asarray(x, dtype=float).reshape(-1, size)
        return np.vstack([a, np.repeat(a[-1:], max(0, steps - a.shape[0]), axis=0)])[:steps]

    return (rows(s.reference, s.model.ny), rows(s.input_disturbance, s.model.nu),
            rows(s.output_disturbance, s.model.ny))


@examples(6)
@given(sts.scenarios(steps=80, max_order=2, limits=("du", "u", "y")))
def test_generated_step_equals_python(s):
    """From the same state, the same move (1e-9), path and status at every step."""
    mpc = s.mpc()
    c = compile(mpc)
    w, d_in, d_out = _signals(s, s.steps)
    out = lockstep(mpc, c, s.plant, w, s.steps, d_in=d_in, d_out=d_out)
    scale = max(1.0, float(np.abs(out.u).max()))
    assert out.worst <= 1e-9 * scale, out.worst
    assert not out.disagreements, [(k, out.paths[k], out.statuses[k])
                                   for k in out.disagreements[:3]]


@examples(6)
@given(sts.scenarios(steps=80, max_order=2, limits=("du", "u")))
def test_generated_limits_respected(s):
    """The generated controller's own closed loop: every applied du and u within its limits."""
    mpc = s.mpc()
    c = compile(mpc)
    lim = s.limits.resolve(mpc.nu, mpc.ny)
    w, d_in, d_out = _signals(s, s.steps)
    from ofmpc.plants import as_plant

    plant = as_plant(s.plant, mpc.model.dt)
    plant.reset(np.zeros(mpc.nu))
    u_prev = np.zeros(mpc.nu)
    for k in range(s.steps):
        u = c.step(plant.output() + d_out[k], w[k])
        du = u - u_prev
        tol = 1e-9
        assert np.all(du >= lim.du_min - tol) and np.all(du <= lim.du_max + tol), (k, du)
        assert np.all(u >= lim.u_min - tol) and np.all(u <= lim.u_max + tol), (k, u)
        plant.advance(u + d_in[k])
        u_prev = u


@examples(5)
@given(sts.scenarios(max_order=2, constant_signals=True, limits=("du",)))
def test_generated_offset_free(s):
    """Constant reference and disturbances, model mismatch: zero steady-state error."""
    mpc = s.mpc()
    w, d_in, d_out = _signals(s, 1)
    if not steady_state_allowed(mpc, s.plant, w[0], d_in[0], d_out[0]):
        return
    steps = _settling_steps(mpc, s.plant) + 20
    c = compile(mpc)
    from ofmpc.plants import as_plant

    plant = as_plant(s.plant, mpc.model.dt)
    plant.reset(np.zeros(mpc.nu))
    errors = []
    for _ in range(steps):
        y = plant.output() + d_out[0]
        u = c.step(y, w[0])
        plant.advance(u + d_in[0])
        errors.append(np.abs(w[0] - y).max())
    scale = max(1.0, float(np.abs(np.concatenate([w[0], d_in[0], d_out[0]])).max()))
    assert max(errors[-10:]) <= 1e-6 * scale, max(errors[-10:])


@examples(5)
@given(sts.scenarios(steps=20, max_order=2, limits=("du", "u", "y")), st.integers(0, 15))
def test_generated_rejected_step_leaves_state(s, k):
    """Non-finite y or w: MeasurementError, the state byte for byte as it was."""
    mpc = s.mpc()
    c = compile(mpc)
    w, _, _ = _signals(s, k + 1)
    for j in range(k):
        c.step(np.full(mpc.ny, 0.1 * j), w[j])
    before = c.state_bytes()
    for y, wk in ((np.full(mpc.ny, np.nan), w[k]), (np.zeros(mpc.ny), np.full(mpc.ny, np.inf))):
        with pytest.raises(MeasurementError):
            c.step(y, wk)
        assert c.state_bytes() == before


# -- the invariants of ofmpc.testing themselves, on the generated controller ----------------
from ofmpc.codegen import LockstepMPC  # noqa: E402
from ofmpc.testing import invariants as inv  # noqa: E402


@examples(5)
@given(sts.scenarios(max_order=2, limits=("du", "u", "y")))
def test_invariant_limits_respected_on_generated(s):
    mpc = s.mpc()
    inv.assert_limits_respected(LockstepMPC(mpc, compile(mpc)), s.plant, s.steps, **s.signals)


@examples(5)
@given(sts.scenarios(max_order=2))
def test_invariant_offset_free_on_generated(s):
    mpc = s.mpc()
    inv.assert_offset_free(LockstepMPC(mpc, compile(mpc)), s.plant, **s.signals)


@examples(4)
@given(sts.scenarios(steps=20, max_order=2, limits=("du", "u")), st.integers(0, 15))
def test_invariant_rejected_step_leaves_state_on_generated(s, k):
    from ofmpc import simulate

    mpc = s.mpc()
    twin = LockstepMPC(mpc, compile(mpc))
    traj = simulate(twin, s.plant, k + 1, reset=True, **s.signals)
    inv.assert_rejected_step_leaves_state(twin, traj.y[-1], traj.w[-1])


@examples(4)
@given(sts.scenarios(steps=200, max_order=2, limits=("du", "u")), st.integers(0, 2**16))
def test_invariant_incremental_bookkeeping_on_generated(s, seed):
    mpc = s.mpc()
    inv.assert_incremental_bookkeeping(LockstepMPC(mpc, compile(mpc)), s.plant, 200,
                                       noise=0.01, seed=seed, **s.signals)


@examples(3)
@given(sts.scenarios(max_order=2, noise_filter=True, limits=("du", "u")))
def test_invariant_limits_respected_with_a_noise_filter_on_generated(s):
    mpc = s.mpc()
    inv.assert_limits_respected(LockstepMPC(mpc, compile(mpc)), s.plant, s.steps, **s.signals)


# -- measured disturbances (v, fed forward), on the generated controller ---------------------
MEASURED = {"measured_disturbances": True}


@examples(4)
@given(sts.scenarios(max_order=2, limits=("du", "u", "y"), **MEASURED))
def test_invariant_limits_respected_with_measured_disturbances_on_generated(s):
    mpc = s.mpc()
    report = inv.assert_limits_respected(LockstepMPC(mpc, compile(mpc)), s.plant, s.steps,
                                         **s.signals)
    assert np.ptp(report.trajectory.measured_disturbance, axis=0).max() > 0  # v moved


@examples(4)
@given(sts.scenarios(max_order=2, **MEASURED))
def test_invariant_offset_free_with_measured_disturbances_on_generated(s):
    mpc = s.mpc()
    inv.assert_offset_free(LockstepMPC(mpc, compile(mpc)), s.plant, **s.signals)


@examples(3)
@given(sts.scenarios(steps=20, max_order=2, limits=("du", "u"), **MEASURED),
       st.integers(0, 15))
def test_invariant_rejected_step_leaves_state_with_measured_disturbances_on_generated(s, k):
    from ofmpc import simulate

    mpc = s.mpc()
    twin = LockstepMPC(mpc, compile(mpc))
    traj = simulate(twin, s.plant, k + 1, reset=True, **s.signals)
    report = inv.assert_rejected_step_leaves_state(twin, traj.y[-1], traj.w[-1],
                                                   v=traj.measured_disturbance[-1])
    assert report.steps == 8 + 5 + 1  # the bad v and v_preview were tried as well


@examples(3)
@given(sts.scenarios(max_order=2, noise_filter=True, limits=("du", "u"), **MEASURED))
def test_invariant_limits_respected_with_a_noise_filter_and_v_on_generated(s):
    mpc = s.mpc()
    inv.assert_limits_respected(LockstepMPC(mpc, compile(mpc)), s.plant, s.steps, **s.signals)


# -- move blocking, on the generated controller ---------------------------------------------
@examples(4)
@given(sts.scenarios(max_order=2, blocked=True, limits=("du", "u", "y")))
def test_invariant_limits_respected_with_move_blocking_on_generated(s):
    mpc = s.mpc()
    inv.assert_limits_respected(LockstepMPC(mpc, compile(mpc)), s.plant, s.steps, **s.signals)


@examples(4)
@given(sts.scenarios(max_order=2, blocked=True, **MEASURED))
def test_invariant_offset_free_with_move_blocking_and_v_on_generated(s):
    mpc = s.mpc()
    inv.assert_offset_free(LockstepMPC(mpc, compile(mpc)), s.plant, **s.signals)


# -- found by the properties (HYPOTHESIS_PROFILE=dev) ----------------------------------------
# An over-actuated 2 x 3 loop with a measured disturbance and soft output limits (found by
# the ci profile): at step 1 the generated QP's plan, verified, was 2.6e-9 from the optimum
# (H of condition 98, 28 active-set changes) while DAQP's was 7e-15 from it: the dual
# method's incremental iterates carry every step's rounding.  A last Newton step on the
# final active set (``polish``, kept when it verifies) gives the optimum to rounding.
_A = [[[0.0360619023599662, 3.819803664866097e-09],
       [-3.819803664866097e-09, 0.004019066791670425]],
      [[0.3813166614156193, 4.4891877673832523e-08],
       [-4.489187767383253e-08, 0.004736297381362349]], [[0.0, 0.0], [0.0, 0.0]],
      [[0.0, 0.0], [0.0, 0.0]]]
_B = [[[0.4479148735120347, -1.3063450446467284, -1.2506946874195348],
       [0.2695331708294534, 0.29206397812657264, -0.5910404504725556]],
      [[1.1963794829660368, 0.36202523991219093, -0.3352745760365555],
       [0.5825475662144626, 1.1916327174450203, 0.591032532278346]],
      np.zeros((2, 3)), np.zeros((2, 3))]
_BV = [[[0.0], [0.0]], [[0.0], [0.0]], [[2.1720646444151224], [-0.04768542705865553]],
       [[0.24084636762440947], [0.9971178536518976]]]


def test_generated_plan_is_the_optimum_on_an_over_actuated_soft_limited_step():
    from ofmpc import MPC, ARXModel, Limits, simulate

    model = ARXModel(A=_A, B=_B, Bv=_BV)
    limits = Limits(du_min=[-np.inf, -0.8313220953252556, -np.inf],
                    du_max=[np.inf, 0.7189364039154412, np.inf],
                    u_min=[-0.5986686294003768, -0.8116637442615413, -np.inf],
                    u_max=[1.0723959751158039, 0.8427363310472644, np.inf],
                    y_min=[-1.162732081949835, -np.inf], y_max=[0.49999999999999994, np.inf])
    mpc = MPC(model, N=10, Nu=1, No=2, Qy=1.9738905482819002, Qu=2.0, limits=limits)
    twin = LockstepMPC(mpc, compile(mpc), tol=1e-12)  # was 2.6e-9 apart at step 1
    v = np.array([[0.0]] + [[-0.7103738446781065]] * 5)
    traj = simulate(twin, model, 6, reference=np.tile([0.0, 0.039011279531979026], (6, 1)),
                    measured_disturbance=v, reset=True)
    assert "qp" in list(traj.path[:3])

# Over-actuated (2 outputs, 3 inputs), N = 3, No = 1, soft output and hard input limits at
# their bounds: once the generated step took the fast path where Python solved a QP (a
# borderline fast-path test, the plan on a limit to rounding: a tie, now recognised by
# lockstep), once the moves differ by 8.9e-7 on the same path (two verified plans of a
# degenerate problem; kept until the generated QP and the Python check resolve such sets
# alike).
_OVER = {
    "path": ([0.408248290463863, -0.2672612419124244, -0.10910894511799618,
              0.2041241452319315, 0.4008918628686366, -0.2182178902359924], 1, 2.0,
             [-2.6994897427831788, -0.7845224838248483, -0.25], [1.0, 1.0, 2.3093073414159546]),
    "moves": ([0.408248290463863, -0.2461829819586654, -0.15075567228888181,
               0.2041241452319315, 0.4308202184276645, -0.15075567228888181], 2, 1.0,
              [-3.4494897427831788, -1.7385489458759964, -1.0], [1.0, 1.0, 2.206045378311055]),
}


def _over(case):
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    b, Nu, Qy, u_min, u_max = _OVER[case]
    model = ARXModel(A=np.zeros((1, 2, 2)), B=np.array(b).reshape(1, 2, 3))
    return Scenario(model=model, plant=model, tuning=Tuning(N=3, Nu=Nu, No=1, Qy=Qy, Qu=1.0),
                    steps=80, reference=-np.ones((80, 2)), input_disturbance=np.zeros((80, 3)),
                    output_disturbance=np.zeros((80, 2)),
                    limits=Limits(du_min=-0.125, du_max=1.0, u_min=u_min, u_max=u_max,
                                  y_min=-1.5, y_max=0.5))


def test_generated_step_on_degenerate_over_actuated_limits():
    """Over-actuated, limits at their bounds (found by the dev profile; a strict xfail
    until the certificate): the general way's plan of this degenerate QP was 8.9e-7 from
    the C step's; DAQP's point, certified by its own multipliers, is the C step's."""
    test_generated_step_equals_python.hypothesis.inner_test(_over("moves"))


def test_a_fast_qp_tie_on_a_limit_is_no_disagreement():
    """The "path" case of the dev profile: the plan on a limit to rounding (C fast, Python
    QP there on the machine that found it).  Either path is right there (lockstep's
    ``ties``); which one each implementation takes depends on the last bit of its
    arithmetic (it changed with the BLAS kernel), so the test does not ask for a tie
    itself: it checks that the case is on the border, that every border step is a tie
    whichever path C takes, and that Python forced to the QP at each border decision (a
    right answer there) still agrees with C.  A disagreement off a limit still counts
    (test_generated_step_equals_python)."""
    from ofmpc.codegen._lockstep import tie

    s = _over("path")
    w, d_in, d_out = _signals(s, s.steps)
    mpc = s.mpc()
    out = lockstep(mpc, compile(mpc), s.plant, w, s.steps, d_in=d_in, d_out=d_out)
    assert not out.disagreements
    assert all(set(out.paths[k]) == {"fast", "qp"} for k in out.ties)
    assert out.worst <= 1e-9 * max(1.0, float(np.abs(out.u).max()))
    forced = s.mpc()
    border: list[int] = []
    # the plan within 1e-9 of a limit: the lean route leaves the decision to the plan
    # itself (_meets_exactly); here it is forced to the QP
    forced._meets_exactly = lambda dn, hn: border.append(forced.k) or False
    out = lockstep(forced, compile(forced), s.plant, w, s.steps, d_in=d_in, d_out=d_out)
    assert len(border) >= 10 and not out.disagreements
    assert out.worst <= 1e-9 * max(1.0, float(np.abs(out.u).max()))
    assert out.ties <= set(border)  # ties only where the plan is on a limit
    # the border steps (QPs here) are ties had C gone fast: the tie rule measures the
    # distance to the limit in its own units (47 of the 49 on the machine that wrote this)
    from ofmpc.plants import as_plant

    p = as_plant(s.plant, forced.model.dt)
    p.reset(np.zeros(forced.nu))
    forced.reset(u=np.zeros(forced.nu))
    border.clear()
    ties = 0
    for k in range(s.steps):
        y = p.output() + d_out[k]
        u = forced.step(y, w[k])
        if border and border[-1] == k:
            info = forced.last
            assert info.path == "qp"
            ties += tie(forced, info, ("qp", "fast"), ("optimal", "optimal"), 0.0)
        p.advance(u + d_in[k])
    assert ties >= 10


def test_generated_step_equals_python_with_the_plan_on_a_limit():
    """Found by the dev profile: one output, two inputs, the plan on a limit to rounding at
    step 40.  The lean route's folded rows said "missed" where the plan itself (and the
    generated step) met the limit; the lean routes now leave a decision within 1e-9 of a
    limit to the plan itself, and the paths agree."""
    from ofmpc import ARXModel, Limits
    from ofmpc.testing._cases import Scenario, Tuning

    model = ARXModel(A=[[[0.0]]], B=[[[0.8682431421244592, 0.49613893835683387]]])
    s = Scenario(model=model, plant=model, tuning=Tuning(N=2, Nu=1, No=0, Qy=1.0, Qu=1.0),
                 steps=80, reference=np.ones((80, 1)), input_disturbance=np.zeros((80, 2)),
                 output_disturbance=np.zeros((80, 1)),
                 limits=Limits(du_min=[-1.0, -1.0], du_max=[0.25, 0.25], u_min=[-1.0, -1.0],
                               u_max=[0.9932431421244592, 0.6211389383568339], y_min=[-0.5],
                               y_max=[1.5]))
    test_generated_step_equals_python.hypothesis.inner_test(s)


def test_a_tie_needs_the_plan_on_a_limit_the_same_move_and_both_optimal():
    """lockstep's tie is narrow: a plan off its limits, different moves, another pair of
    paths or a non-optimal status is a disagreement."""
    from ofmpc import MPC, ARXModel, Limits
    from ofmpc.codegen._lockstep import tie

    model = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    mpc = MPC(model, N=10, limits=Limits(du_min=-0.05, du_max=0.05, u_min=-1.0, u_max=1.0))
    mpc.step(0.0, 0.0)  # at rest: the plan (zero) far inside every limit
    info, ok = mpc.last, ("optimal", "optimal")
    assert info.path == "fast"
    assert not tie(mpc, info, ("fast", "qp"), ok, 0.0)
    u = 0.0
    for _ in range(40):  # a reference step: the rate limit binds, then releases
        u = float(mpc.step(0.0, 1.0)[0])
        if mpc.last.path == "qp":
            break
    info = mpc.last
    assert info.path == "qp" and abs(u) > 0
    assert not tie(mpc, info, ("fast", "qp"), ok, 0.0)  # the unconstrained plan violates
    assert not tie(mpc, info, ("fast", "fallback"), ok, 0.0)
    assert not tie(mpc, info, ("fast", "qp"), ("optimal", "inaccurate"), 0.0)
