"""Counterexamples the property suite found, kept as explicit regression tests."""

from __future__ import annotations

import numpy as np
import pytest

import ofmpc


@pytest.mark.parametrize("name", ["reference", "output_disturbance", "input_disturbance"])
def test_simulate_takes_a_per_channel_vector_as_a_constant(name):
    """Found while writing the harness's signal handling: ``simulate`` read a
    per-channel constant such as ``reference=[1.0, -1.0]`` as per-sample SISO values (w =
    [1, 1] at k = 0, then [-1, -1]), because ``signals.as_signal`` turned every 1-D array
    into samples once ``dt`` was known."""
    model = ofmpc.ARXModel(
        A=[np.diag([-0.5, -0.3])], B=[[[1.0, 0.2, 0.0], [0.0, 1.0, 0.5]]], dt=0.1
    )
    mpc = ofmpc.MPC(model, N=5, Qu=0.3)
    size = model.nu if name == "input_disturbance" else model.ny
    value = np.arange(1.0, size + 1.0) * [1, -1, 1][:size]
    traj = ofmpc.simulate(mpc, model, 4, **{name: value})
    np.testing.assert_array_equal(getattr(traj, "w" if name == "reference" else name), [value] * 4)


def test_simulate_still_takes_a_siso_array_as_samples():
    model = ofmpc.ARXModel(a=[-0.5], b=[1.0], dt=0.1)
    traj = ofmpc.simulate(ofmpc.MPC(model, N=5), model, 4, reference=[0.0, 1.0, 2.0],
                           hold_last=True)
    np.testing.assert_array_equal(traj.w[:, 0], [0.0, 1.0, 2.0, 2.0])


# -- backends the limit properties found failing (conftest.FALLS_BACK) --------------------
# Shrunk counterexamples of test_limit_properties.py.  Strict xfail: when a backend is
# fixed the test passes, fails as XPASS, and the backend comes off FALLS_BACK.
def _backend(name: str, reason: str | None = None):
    from .conftest import FALLS_BACK

    available = name in ofmpc.available_backends(include_qpsolvers=True)
    return [
        pytest.mark.skipif(not available, reason=f"backend {name!r} not available"),
        pytest.mark.xfail(strict=True, reason=f"{name}: {reason or FALLS_BACK.get(name, '')}"),
    ]


def _fixed(name: str):
    """A regression that was a strict xfail until the optimality check (refine.py) and the
    per-step slacks of the soft output limits: it must keep passing."""
    available = name in ofmpc.available_backends(include_qpsolvers=True)
    return [pytest.mark.skipif(not available, reason=f"backend {name!r} not available")]


def _first_steps(solver: str, model, steps: int, reference: float, **tuning):
    mpc = ofmpc.MPC(model, solver=solver, fast_path=False, **tuning)
    traj = ofmpc.simulate(mpc, model, steps, reference=reference)
    return list(traj.path), list(traj.status)


@pytest.mark.parametrize("solver", [pytest.param(name, marks=_fixed(name)) for name in ("osqp",)])
def test_osqp_solves_a_five_variable_soft_limited_qp(solver):
    """The first step of a two-tap FIR plant with every kind of limit: DAQP solves it in 3
    iterations, Clarabel in 9, ProxSuite in 13; OSQP stops at its 10000-iteration limit
    and the controller falls back (du = 0)."""
    model = ofmpc.ARXModel(A=[[[0.0]], [[0.0]]], B=[[[0.25]], [[0.25]]], dt=0.1)
    limits = ofmpc.Limits(du_min=-1.0, du_max=1.0, u_min=-1.0, u_max=2.0, y_min=-0.5, y_max=1.0)
    paths, _ = _first_steps(solver, model, 1, 0.5, N=4, Nu=4, Qy=2.0, Qu=0.125, limits=limits)
    assert paths == ["qp"]


@pytest.mark.parametrize(
    "solver", [pytest.param(name, marks=_fixed(name)) for name in ("qpsolvers:osqp",)]
)
def test_qpsolvers_osqp_solves_a_first_order_step(solver):
    """Step 1 of a first-order loop with soft output limits: 'osqp: not found'."""
    model = ofmpc.ARXModel(a=[-0.5], b=[0.25], dt=0.1)
    limits = ofmpc.Limits(du_min=-1.0, du_max=1.0, u_min=-1.0, u_max=3.0, y_min=-0.5, y_max=1.5)
    paths, _ = _first_steps(solver, model, 3, 1.0, N=2, Nu=2, Qu=0.125, limits=limits)
    assert paths == ["qp"] * 3


@pytest.mark.parametrize(
    "solver", [pytest.param(name, marks=_backend(name)) for name in ("qpsolvers:proxqp",)]
)
def test_qpsolvers_proxqp_solves_the_trivial_qp(solver):
    """At rest at the reference the optimum is z = 0 (no move, no slack); ProxQP through
    qpsolvers reports 'not found' (its infeasibility tolerances cannot be passed)."""
    model = ofmpc.ARXModel(a=[0.0], b=[1.0], dt=0.1)
    limits = ofmpc.Limits(du_min=-1, du_max=1, u_min=-1, u_max=1, y_min=-0.125, y_max=0.125)
    paths, _ = _first_steps(solver, model, 1, 0.0, N=2, Nu=1, Qu=1.0, limits=limits)
    assert paths == ["qp"]


@pytest.mark.parametrize(
    "solver", [pytest.param(name, marks=_fixed(name)) for name in ("proxsuite",)]
)
def test_proxsuite_solves_a_degenerate_over_actuated_step(solver):
    """test_limits_over_actuated (dev profile): from step ~59 on the loop rests near the
    reference and the optimum is z ~ 0 with many rows active; ProxSuite stops at its
    iteration limit (30000-90000 iterations; 7 variables, 24 rows, cond(H) = 135) on about
    five steps where DAQP needs 3 iterations and Clarabel 15."""
    inf = np.inf
    model = ofmpc.ARXModel(
        A=[[[0.121377159854207, 0.0], [-1.734723475976807e-18, 0.121377159854207]],
           [[0.00949430039807707, 0.0], [0.0, 0.00949430039807707]]],
        B=[[[0.3808466819533843, 0.00606063744884977, 0.20894674643887962],
            [-0.003971134497194341, 0.5521969271067177, -6.899270743510252e-05]],
           [[0.5468531164099261, -0.006022482823059627, 0.20969151381397338],
            [0.003971134497194339, 0.9617996807818006, -6.899270743510252e-05]]],
        dt=0.1,
    )  # fmt: skip
    plant = ofmpc.ARXModel(
        A=[[[0.11898557212447904, 0.0], [-1.7005428823247522e-18, 0.11898557212447904]],
           [[0.009123839415204447, 0.0], [0.0, 0.009123839415204447]]],
        B=[[[0.3755194324373361, -0.010307898554713557, 0.20601179367976488],
            [-0.0038595989533495327, 0.552346875446318, 0.004675224787855751]],
           [[0.5368065416042809, -0.02863816789298563, 0.2091962588321408],
            [0.0038559371023323824, 0.9616510988879051, 0.008361147231684362]]],
        dt=0.1,
    )  # fmt: skip
    limits = ofmpc.Limits(
        du_min=[-inf, -1.0, -inf], du_max=[inf, 0.7689505520350021, inf],
        u_min=[-1.8297521770431464, -inf, -0.8859868355713609],
        u_max=[0.34762050497168384, inf, 1.0115724106954858],
        y_min=[-1.3616189288320584, -inf], y_max=[0.6623425320181848, inf],
    )  # fmt: skip
    T = 80
    ref, d_in, d_out = np.zeros((T, 2)), np.zeros((T, 3)), np.zeros((T, 2))
    ref[:] = [-5.960464477539063e-08, 0.5972153192958851]
    ref[10:] = [1e-300, 2.2169898987361915e-266]
    ref[28:] = [-0.9999999999999999, 0.08690268043087035]
    d_in[17:] = [-1.192092896e-07, -0.17436341847069553, -6.524193200740408e-196]
    d_out[36:] = [0.16234253201818483, 0.042299904832582]
    Qu = [1.67752658, 1.31258866, 0.51130968]
    mpc = ofmpc.MPC(
        model, N=10, Nu=2, No=2, Qy=1.0778041675813532, Qu=Qu, limits=limits, solver=solver
    )
    signals = {"reference": ref, "input_disturbance": d_in, "output_disturbance": d_out}
    traj = ofmpc.simulate(mpc, plant, T, **signals)
    assert "fallback" not in set(traj.path.tolist())


@pytest.mark.parametrize(
    "solver", [pytest.param(name, marks=_fixed(name)) for name in ("proxsuite",)]
)
def test_proxsuite_defaults_do_not_stall_the_loop(solver):
    """A 2 x 2 loop (test_hard_limits_always_soft_limits_whenever_feasible): with its
    former default options (10000 outer x 1500 inner iterations) ProxSuite spent 0.1-4.9
    million iterations, 1.5-63 s, on each of steps 32-39 before falling back; DAQP solves
    the run in 10 ms.  Fixed by the bounded defaults (1000 x 200, issue 10 item 5).
    Checked up to step 32 (~1.5 s): no step may need 100000 iterations."""
    inf = np.inf
    model = ofmpc.ARXModel(
        A=[[[-0.4744872134508717, -0.02532184934447916],
            [0.03147907192534396, -0.05386782616495109]],
           [[-0.3007341887911465, -0.019612948131870943],
            [0.024382002930043296, 0.025055058031646385]]],
        B=[[[-0.480247765796118, -0.43158098647025134],
            [-0.03734924054268329, 0.11225265940747914]],
           [[0.40009424378131286, 0.0830238790800341],
            [0.5285005984816402, 0.20593662418708775]],
           [[0.06972639340402681, 0.047351683793912844],
            [0.5285005984816402, 1.0796998061447605]]],
        dt=0.1,
    )  # fmt: skip
    plant = ofmpc.ARXModel(
        A=[[[-0.4508228008019181, -0.02405895610956076],
            [0.029909095481870082, -0.05118124066647487]],
           [[-0.2714848017999569, -0.017705394114640057],
            [0.022010610963643262, 0.022618204771296647]]],
        B=[[[-0.4866111053003827, -0.4287141327686158],
            [-0.019850307680792545, 0.11150700109020072]],
           [[0.37127223724265146, 0.08247237815083099],
            [0.502307796118179, 0.20456865341946504]],
           [[0.06876116407520605, 0.04703714178622731],
            [0.6101301195657897, 1.0725277075515927]]],
        dt=0.1,
    )  # fmt: skip
    limits = ofmpc.Limits(
        du_min=[-inf, -0.13026277699787986], du_max=[inf, 0.15135003023166643],
        u_min=[-inf, -1.0979424067571113], u_max=[inf, 1.7371255567450294],
        y_min=[-0.8474229508728934, -0.2999412840418662],
        y_max=[1.1743686355312835, 0.6799550452999769],
    )  # fmt: skip
    T = 33
    ref, d_in = np.zeros((T, 2)), np.zeros((T, 2))
    ref[:], ref[6:] = [0.8004481002218848, 0.2], [-0.5687923559465949, 1e-05]
    d_in[4:] = [0.2, -0.07378870899039652]
    mpc = ofmpc.MPC(model, N=9, Nu=2, No=1, Qy=1.0019773097876863, Qu=[0.10355033, 0.25],
                    limits=limits, solver=solver)  # fmt: skip
    iterations = [info.iterations for info in _infos(mpc, plant, T, ref, d_in)]
    assert max(iterations) < 100_000, iterations


def _infos(mpc, plant, steps, reference, input_disturbance):
    from ofmpc.testing._runs import run

    _, records = run(mpc, plant, steps, reference=reference, input_disturbance=input_disturbance)
    return [r.info for r in records]


_COPY = "a deep copy of the controller fails every QP solve"


@pytest.mark.parametrize(
    "solver", [pytest.param(name, marks=_fixed(name)) for name in ("proxsuite",)]
)
def test_a_deep_copied_proxsuite_controller_still_solves(solver):
    """Found by test_rejected_steps_leave_a_limited_controller_unchanged, whose twin was a
    ``copy.deepcopy``: DAQP, OSQP and Clarabel refuse to be copied (TypeError), but the
    ProxSuite backend copies into a ProxQP object whose every ``update`` raises
    (``ValueError`` from proxqp/dense/wrapper.hpp), so the copy silently runs on the
    fallback path (status ERROR).  It should either copy into a working solver or refuse."""
    import copy

    model = ofmpc.ARXModel(a=[0.0], b=[1.0], dt=0.1)
    limits = ofmpc.Limits(du_min=-1, du_max=0.5, u_min=-1, u_max=2, y_min=-0.5, y_max=1.5)
    mpc = ofmpc.MPC(model, N=2, Nu=1, Qu=1.0, limits=limits, solver=solver)
    mpc.step(0.0, 1.0)
    twin = copy.deepcopy(mpc)
    np.testing.assert_array_equal(twin.step(0.0, 1.0), mpc.step(0.0, 1.0))
    assert twin.last.path == "qp"


# -- limitations of the formulation the properties found (not backend faults) -------------
@pytest.mark.skipif(not ofmpc.solvers.default_qp_backend(), reason="needs a QP backend")
@pytest.mark.skipif(not ofmpc.solvers.default_qp_backend(), reason="needs a QP backend")
def test_soft_output_limits_do_not_lock_the_loop_at_an_offset():
    """test_offset_free_whenever_the_limits_allow_the_steady_state (dev profile, then
    shrunk by hand): a plant with poles -0.81, -0.75, -0.5, N = 2, Nu = 1 and soft limits
    |y| <= 0.5 locked at y = 2.83 with w = 0 -- an offset, and a standing violation -- when
    one slack per channel paid for the largest violation over the horizon: any move lowers
    one predicted output and raises the other, so that maximum only grew and du = 0 was
    the exact optimum.  With one slack per output and predicted step (limits.py) the sum
    of the violations is penalised, the move down is worth it, and the loop converges at
    its closed-loop rate (|e| 2e-5 after 100 steps, 2e-10 after 200, 1e-15 after 300)."""
    model = ofmpc.ARXModel(a=[2.0625, 1.390625, 0.3046875], b=[1.5859375] * 3, dt=0.1)
    mpc = ofmpc.MPC(model, N=2, Nu=1, Qy=1.0, Qu=2.0, limits=ofmpc.Limits(y_min=-0.5, y_max=0.5))
    d_in = np.zeros((300, 1))
    d_in[1:] = 0.25
    traj = ofmpc.simulate(mpc, model, 300, reference=0.0, input_disturbance=d_in)
    assert np.abs(traj.e[-20:, 0]).max() < 1e-12, traj.y_true[-1]
    assert np.all(traj.path[100:] == "fast")  # off the limits: settled, unconstrained


@pytest.mark.skipif(not ofmpc.solvers.default_qp_backend(), reason="needs a QP backend")
def test_a_constrained_loop_can_diverge_and_the_hard_limits_still_hold():
    """test_hard_limits_always_soft_limits_whenever_feasible (dev profile): over-actuated
    (2 x 3), N = 3, Nu = 1, a rate limit on input 0 only.  The unconstrained law is stable
    (spectral radius 0.68, review() passes); with input 0 held at its rate limit the other
    two inputs grow without bound (u ~ 1e13 after 80 steps), and so do the outputs.  With
    N = 10, Nu = 3 the same loop settles.  Finite-horizon MPC without terminal ingredients
    is not guaranteed stable under constraints; what ofmpc guarantees -- the hard limits --
    still holds at every step, and the soft limit is violated only where the penalty, at
    this scale, prefers it (assert_limits_respected)."""
    from ofmpc.testing import invariants as inv

    B1 = [
        [0.19245008972987523, -0.13608276348795437, -0.23570226039551587],
        [0.04811252243246881, -0.21250042209941394, 0.0],
    ]
    B2 = [[0.19245008972987523, -0.13608276348795437, -0.23570226039551587],
          [0.04811252243246881, 0.20831228366567273, 0.0]]  # fmt: skip
    model = ofmpc.ARXModel(A=[np.diag([0.0, -1.0]), np.diag([0.0, 0.25])], B=[B1, B2, B2],
                           dt=0.1)  # fmt: skip
    inf = np.inf
    limits = ofmpc.Limits(du_min=[-0.0625, -inf, -inf], du_max=[1.0, inf, inf],
                          u_min=[-7 / 6, -inf, -inf], u_max=[1.0, inf, inf],
                          y_min=[-0.5, -inf], y_max=[0.5, inf])  # fmt: skip
    d_in = np.zeros((80, 3))
    d_in[1:, 0] = 0.25
    # the whole float range: this loop diverges on purpose (u ~ 1e13), past the default 1e9
    short = ofmpc.MPC(model, N=3, Nu=1, Qu=0.25, limits=limits, data_range=1e150)
    report = inv.assert_limits_respected(short, model, 80, reference=0.0, input_disturbance=d_in,
                                         allow_fallback=True)  # fmt: skip
    assert np.abs(report.trajectory.u).max() > 1e6  # diverged
    longer = ofmpc.MPC(model, N=10, Nu=3, Qu=0.25, limits=limits)
    traj = inv.assert_limits_respected(longer, model, 80, reference=0.0, input_disturbance=d_in)
    assert np.abs(traj.trajectory.e[-1]).max() < 1e-6


@pytest.mark.skipif(not ofmpc.solvers.default_qp_backend(), reason="needs a QP backend")
def test_a_horizon_shorter_than_an_inverse_response_can_lock_a_limited_loop():
    """test_offset_free_whenever_the_limits_allow_the_steady_state (dev profile, before
    its horizons had to settle): a 1 x 2 FIR plant whose second input responds the wrong
    way first (b = -0.366, 0.341, 0.341: gain +0.316).  Over N = 2 that input looks
    negative, so with the first input at u_max the controller drives the second to u_min
    and stops at y = 0.82 for w = 1, though u = [1.1987, -0.43] is within the limits.  With
    N = 3 (the settling horizon of this FIR, strategies.settling_horizon) it is offset-free.
    A tuning hazard of finite horizons, not a fault of the code, which the harness proves
    and names (StalledOnLimits)."""
    from ofmpc.testing import StalledOnLimits
    from ofmpc.testing import invariants as inv
    from ofmpc.testing.strategies import settling_horizon

    b1, b2 = 0.316227766016838, [-0.3659952654520859, 0.34111151573446186, 0.34111151573446186]
    model = ofmpc.ARXModel(A=np.zeros((3, 1, 1)), B=[[[b1, b]] for b in b2], dt=0.1)
    limits = ofmpc.Limits(du_min=-1.0, du_max=1.0, u_min=-1.0, u_max=[1.198683298050514, 0.5662])
    short = ofmpc.MPC(model, N=2, Nu=1, Qu=1.0, limits=limits)
    with pytest.raises(StalledOnLimits, match=r"inputs \[0, 1\] on an amplitude limit"):
        inv.assert_offset_free(short, model, reference=1.0)
    assert settling_horizon(model, 0.2) == 3
    inv.assert_offset_free(ofmpc.MPC(model, N=3, Nu=1, Qu=1.0, limits=limits), model, reference=1.0)


@pytest.mark.parametrize(
    "solver", [pytest.param(name, marks=_backend(name)) for name in ("proxsuite",)]
)
def test_proxsuite_solves_a_soft_limited_step_of_an_unstable_blocked_loop(solver):
    """test_backends_agree_with_move_blocking (nightly profile): an open-loop unstable
    2 x 2 model (a pole near 1.66), blocks (7, 1), soft output limits, an output
    disturbance from step 1.  ProxSuite reports PROXQP_PRIMAL_INFEASIBLE on the feasible
    QP of step 1 (its certificate fails the check: unverified, so the fallback); DAQP and
    Clarabel solve every step."""
    A = [[[1.6648062070654028, 0.0036645429162446433], [0.0, -0.0862337468270196]],
         [[0.6948666092983248, 0.0014542035466210902], [0.0, -1.0546489615505358e-10]],
         [[-8.010688328526544e-30, 1.804683381587917e-22], [0.0, -8.62337480500315e-20]]]
    B = [[[0.05867053699922925, -0.9061073441216227], [1.1555708757001106, -0.3160339309066564]],
         [[0.4222910777083807, -0.25780862872831845], [0.06702651157931494, 0.7073099766824713]],
         [[0.05867053699922925, -1.2994503297644355], [0.06702651157931494, -0.3160339309066564]]]
    model = ofmpc.ARXModel(A=A, B=B, dt=0.1)
    limits = ofmpc.Limits(du_min=[-np.inf, -0.05], du_max=[np.inf, 0.05],
                          u_min=[-np.inf, -0.3967780764757367], u_max=[np.inf, 0.05],
                          y_min=-0.34224878890231447, y_max=0.05)
    d_out = np.zeros((3, 2))
    d_out[1:] = -0.2922487889023145
    mpc = ofmpc.MPC(model, N=8, Nu=(7, 1), Qy=[1.24595109, 1.0059055], Qu=[1.58522834, 0.05],
                    limits=limits, solver=solver)
    traj = ofmpc.simulate(mpc, model, 3, reference=0.0, output_disturbance=d_out)
    assert "fallback" not in list(traj.path), list(traj.path)
