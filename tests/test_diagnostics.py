"""mpc.review() and StepInfo.active_limits."""

from __future__ import annotations

import pickle

import control
import numpy as np
import pytest
import scipy.linalg

import ofmpc
from ofmpc import MPC, ARXModel, Limits, StateSpaceModel, StateSpaceMPC
from ofmpc.diagnostics import Finding, Review, closed_loop_matrices, dead_times
from ofmpc.exceptions import DimensionError
from ofmpc.solvers import Backend, default_qp_backend
from ofmpc.stepinfo import ActiveLimit

PAPER = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
QP = default_qp_backend()
needs_qp = pytest.mark.skipif(QP is None, reason="needs a QP backend (none installed)")
OVERACTUATED = ARXModel(
    A=[np.diag([-0.5, -0.3]), np.diag([0.1, 0.05])],
    B=[np.array([[1.0, 0.2, 0.0], [0.1, 1.0, 0.5]]), np.array([[0.3, 0, 0.1], [0, 0.2, 0]])],
)


class NoSolve(Backend):
    """A constrained backend that is never asked to solve: review() only reads the
    configuration, so limits can be reviewed without a QP package."""

    name = "nosolve"

    def _setup(self, qp):
        pass

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit):
        raise AssertionError("review() must not solve")


def limited(limits, model=PAPER, **kw):
    return MPC(model, limits=limits, solver=NoSolve(), **kw)


# -- the closed loop -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "model, kwargs",
    [
        (PAPER, {}),
        (PAPER, {"form": "positional", "N": 8, "Nu": 3}),
        (PAPER, {"No": 2, "Qy": 2.0, "Qu": 0.5}),
        (OVERACTUATED, {"N": 8, "Nu": 3}),
        (ARXModel(a=[-0.5], b=[0, 0, 1.0]), {"N": 6, "Nu": 3}),  # dead time
    ],
    ids=["siso", "positional", "No", "mimo-overactuated", "dead-time"],
)
def test_closed_loop_matrices_reproduce_the_closed_loop(model, kwargs):
    """h_{k+1} = Phi h_k + Gam w is the loop that step() and the model really run."""
    mpc = MPC(model, **kwargs)
    Phi, Gam = closed_loop_matrices(mpc)
    plant = ofmpc.plants.as_plant(model, model.dt)
    plant.reset(np.zeros(model.nu))
    mpc.reset(y=np.zeros(model.ny), u=np.zeros(model.nu))
    w = np.linspace(0.5, 1.0, model.ny)
    h = mpc.state()["history"]
    for _ in range(40):
        u = mpc.step(plant.output(), w)
        np.testing.assert_allclose(mpc.last.history, h, rtol=1e-10, atol=1e-12)
        plant.advance(u)
        h = Phi @ mpc.last.history + Gam @ w


def test_review_of_the_paper_example_passes():
    report = MPC(PAPER, N=10, Qu=0.1).review(w=1.0)
    assert isinstance(report, Review) and report.ok and not report.warnings
    assert {
        "hessian_conditioning",
        "closed_loop_stability",
        "steady_state_gain",
        "horizon_vs_dead_time",
        "insensitivity_vs_dead_time",
        "control_horizon_vs_dead_time",
        "limits",
    } <= set(report.names)
    assert len(set(report.names)) == len(report.names)
    rho = report["closed_loop_stability"].value
    assert 0.0 < rho < 1.0
    cl = np.max(np.abs(np.linalg.eigvals(closed_loop_matrices(MPC(PAPER, N=10))[0])))
    assert rho == pytest.approx(cl)
    s = np.linalg.svd(MPC(PAPER, N=10).problem.A_v, compute_uv=False)
    assert report["hessian_conditioning"].value == pytest.approx((s[0] / s[-1]) ** 2)
    text = str(report)
    assert text.startswith("review of MPC(form='incremental', N=10") and "0 errors" in text
    assert all(name in text for name in report.names)


def test_review_api():
    report = MPC(PAPER, N=10).review()
    assert "limits" in report and "nonsense" not in report
    with pytest.raises(KeyError, match="no check named 'nonsense'"):
        report["nonsense"]
    f = report["steady_state_gain"]
    assert isinstance(f, Finding) and f.severity in ("info", "warning", "error")
    assert f.value == 1
    with pytest.raises(DimensionError, match=r"^w: expected a scalar or shape \(1,\)"):
        MPC(PAPER, N=10).review(w=[1.0, 2.0])


def test_unstable_closed_loop_is_an_error_and_really_diverges():
    # a non-minimum-phase plant (zero at -2) inverted by a one-step horizon
    nmp = ARXModel(a=[-0.5], b=[1.0, 2.0])
    mpc = MPC(nmp, N=1, Qu=0.01)
    f = mpc.review()["closed_loop_stability"]
    assert f.severity == "error" and f.value > 1.0 and "expected < 1" in f.message
    plant = ofmpc.plants.as_plant(nmp, 1.0)
    plant.reset(np.zeros(1))
    for _ in range(40):
        plant.advance(mpc.step(plant.output(), 1.0))
    assert abs(plant.output()[0]) > 1e3  # the finding is real
    assert MPC(nmp, N=10, Qu=0.5).review()["closed_loop_stability"].severity == "info"


def test_slow_closed_loop_is_a_warning():
    f = MPC(PAPER, N=10, Qu=30.0).review()["closed_loop_stability"]
    assert f.severity == "warning" and 0.995 < f.value < 1.0 and "slow" in f.message


def test_overactuated_neutral_directions_are_not_instability():
    f = MPC(OVERACTUATED, N=8, Nu=3).review()["closed_loop_stability"]
    assert f.severity == "info" and f.value < 1.0 and "1 eigenvalue at 1 left out" in f.message
    assert (
        np.isclose(
            np.abs(np.linalg.eigvals(closed_loop_matrices(MPC(OVERACTUATED, N=8, Nu=3))[0])), 1.0
        ).sum()
        == 1
    )


def test_hessian_conditioning():
    f = limited(Limits(du_max=1.0, du_min=-1.0), N=30, Qu=1e-4).review()["hessian_conditioning"]
    assert f.severity == "warning" and f.value > 1e8  # a QP backend works on H
    assert MPC(PAPER, N=30, Qu=1e-4).review()["hessian_conditioning"].severity == "info"


def test_steady_state_gain_rank():
    under = ARXModel(A=[np.diag([-0.5, -0.3])], B=[np.array([[1.0], [0.5]])])
    f = MPC(under, N=5).review()["steady_state_gain"]
    assert f.severity == "warning" and f.value == 1 and "expected 2" in f.message
    near = ARXModel(A=[np.diag([-0.5, -0.5])], B=[np.array([[1.0, 1.0], [1.0, 1.0 + 1e-8]])])
    f = MPC(near, N=5).review()["steady_state_gain"]
    assert f.severity == "warning" and "some references need huge inputs" in f.message
    f = MPC(ARXModel(a=[-1.0], b=[1.0]), N=5).review()["steady_state_gain"]
    assert f.severity == "info" and "integrating" in f.message


def test_dead_time_checks():
    delayed = ARXModel(a=[-0.5], b=[0, 0, 0, 1.0])
    assert dead_times(MPC(delayed, N=5)).tolist() == [3]
    r = MPC(delayed, N=3).review()
    assert r["horizon_vs_dead_time"].severity == "error"
    assert "expected N > dead time 3" in r["horizon_vs_dead_time"].message
    r = MPC(delayed, N=6).review()
    assert r["horizon_vs_dead_time"].severity == "info"
    f = r["control_horizon_vs_dead_time"]
    assert f.severity == "warning" and "expected Nu <= N - dead time = 3" in f.message
    # the warning is true: the moves past N - d are zero in every plan
    mpc = MPC(delayed, N=6)
    for k in range(5):
        mpc.step(0.1 * k, 1.0)
        np.testing.assert_array_equal(mpc.last.plan[3:], 0.0)
    assert MPC(delayed, N=6, Nu=3).review()["control_horizon_vs_dead_time"].severity == "info"
    assert "No = 3 would drop" in r["insensitivity_vs_dead_time"].message
    # an input without any effect
    dead_input = ARXModel(A=[[[-0.5]]], B=[[[1.0, 0.0]]])
    assert dead_times(MPC(dead_input, N=5)).tolist() == [0, -1]
    f = MPC(dead_input, N=5).review()["horizon_vs_dead_time"]
    assert f.severity == "warning" and "input(s) [1]" in f.message


# -- limits ------------------------------------------------------------------------------------
def test_limits_that_conflict():
    lim = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.3)
    r = limited(lim, N=10).review(w=2.0)  # u_ss = 2 / 0.909 = 2.2 > u_max
    assert r.ok  # conflicts are warnings: the controller still runs safely
    f = r["rate_vs_range"]
    assert f.severity == "warning" and f.value == pytest.approx(1.8 / 0.08)
    assert "takes 23 moves but a plan has Nu = 10" in f.message
    f = r["steady_state_input"]
    assert (
        f.severity == "warning"
        and "needs u_ss = 2.1978 (nominal model), outside [u_min, u_max] = [-0.2, 1.6]" in f.message
    )
    assert r["reference_vs_output_limits"].severity == "warning"
    assert r["output_limits_reachable"].severity == "info"
    ok = limited(lim, N=10).review(w=1.0)
    for name in ("steady_state_input", "reference_vs_output_limits", "output_limits_reachable"):
        assert ok[name].severity == "info", ok[name]
    assert "no reference given" in limited(lim, N=10).review()["steady_state_input"].message


def test_limits_unreachable_outputs_frozen_inputs_and_initial_input():
    f = limited(Limits(u_min=1.0, u_max=2.0, y_max=0.5)).review()["output_limits_reachable"]
    assert f.severity == "warning"  # y_ss >= 0.909 * 1.0 > 0.5 for every admissible u
    mimo = limited(Limits(du_min=[-1, 0, -1], du_max=[1, 0, 1]), model=OVERACTUATED, N=6)
    f = mimo.review()["frozen_inputs"]
    assert f.severity == "warning" and "input(s) [1]" in f.message
    mpc = limited(Limits(u_min=0.0, u_max=1.0))
    mpc.reset(u=[3.0])
    assert mpc.review()["initial_input"].severity == "warning"
    f = limited(Limits(du_min=-1.0, du_max=1.0, u_min=0.0, u_max=1.0)).review()["rate_vs_range"]
    assert f.severity == "info"


def test_overactuated_steady_state_uses_every_input():
    # no single input can reach w, together they can: the LP finds it
    lim = Limits(u_min=-0.6, u_max=0.6)
    f = limited(lim, model=OVERACTUATED, N=6).review(w=[1.0, 1.0])["steady_state_input"]
    assert f.severity == "info", f
    f = limited(lim, model=OVERACTUATED, N=6).review(w=[5.0, 5.0])["steady_state_input"]
    assert f.severity == "warning", f


# -- active limits -------------------------------------------------------------------------------
def brute_force_active(mpc: MPC, tol: float) -> set[tuple]:
    """Every (signal, channel, step, bound) met within tol, from first principles."""
    info, lim = mpc.last, mpc.problem.limits
    u_prev = info.history[mpc.predictor.input_slice]
    plan = info.plan
    du = plan if mpc.form == "incremental" else np.diff(np.vstack([u_prev, plan]), axis=0)
    u = u_prev + np.cumsum(du, axis=0)
    out = set()
    for sig, vals, lo, hi, first in (
        ("du", du, lim.du_min, lim.du_max, 0),
        ("u", u, lim.u_min, lim.u_max, 0),
        ("y", info.y_pred, lim.y_min, lim.y_max, 1),
    ):
        for j in range(vals.shape[0]):
            for c in range(vals.shape[1]):
                if np.isfinite(lo[c]) and vals[j, c] <= lo[c] + tol * max(1, abs(lo[c])):
                    out.add((sig, c, j + first, "min"))
                if np.isfinite(hi[c]) and vals[j, c] >= hi[c] - tol * max(1, abs(hi[c])):
                    out.add((sig, c, j + first, "max"))
    return out


@needs_qp
@pytest.mark.parametrize("form", ["incremental", "positional"])
def test_active_limits_name_signal_step_and_bound(form):
    lim = Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.3)
    mpc = MPC(PAPER, N=10, limits=lim, form=form, Qu=0.1 if form == "incremental" else 0.01)
    plant = ofmpc.plants.as_plant(PAPER, 0.1)
    plant.reset(np.zeros(1))
    seen = set()
    for k in range(300):
        w = 1.5 if k < 150 else -0.1
        u = mpc.step(plant.output(), w)
        plant.advance(u)
        active = mpc.last.active_limits
        assert all(isinstance(a, ActiveLimit) for a in active)
        got = {(a.signal, a.channel, a.step, a.bound) for a in active}
        assert got == brute_force_active(mpc, mpc.options["limit_tol"])
        for a in active:
            bound = getattr(mpc.problem.limits, f"{a.signal}_{a.bound}")[a.channel]
            assert a.value == bound
        seen |= {(a.signal, a.bound) for a in active}
        if mpc.last.path == "fast":
            assert mpc.last.find_active_limits(0.0) == ()  # the fast path meets every limit
    # the run hit the rate limit both ways, the amplitude ceiling and the output limit
    assert {("du", "max"), ("du", "min"), ("y", "max")} <= seen, seen


@needs_qp
def test_active_limits_of_a_first_move_at_the_rate_limit():
    mpc = MPC(PAPER, N=10, limits=Limits(du_min=-0.08, du_max=0.08))
    mpc.step(0.0, 1.0)  # a reference step: the first moves saturate
    assert ActiveLimit("du", 0, 0, "max", 0.08) in mpc.last.active_limits
    steps = [a.step for a in mpc.last.active_limits]
    assert steps == sorted(steps)


@needs_qp
def test_active_limits_on_recovery_and_hold():
    mpc = MPC(PAPER, N=10, limits=Limits(du_min=-0.08, du_max=0.08, u_min=0.0, u_max=1.6))
    mpc.reset(y=[2.0], u=[2.0])  # above u_max: recovery at the rate limit
    mpc.step(2.0, 1.0)
    assert mpc.last.path == "recovery"
    active = mpc.last.active_limits
    assert ActiveLimit("du", 0, 0, "min", -0.08) in active
    assert ActiveLimit("u", 0, 0, "max", 1.6) in active  # still beyond it: reported
    mpc.hold()
    assert all(a.signal != "du" for a in mpc.last.active_limits)  # du = 0 is inside


def test_no_limits_no_active_limits():
    mpc = MPC(PAPER, N=10)
    mpc.step(0.0, 1.0)
    assert mpc.last.active_limits == ()


# -- state-space models --------------------------------------------------------------------
def ss_model(observer="kalman"):
    Ac, Bc = np.array([[-2.0, -1.0], [1.0, 0.0]]), np.array([[1.0], [0.0]])
    E = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * 0.1)  # zero-order hold
    return StateSpaceModel(E[:2, :2], E[:2, 2:], np.array([[0.0, 1.0]]), dt=0.1, observer=observer)


@pytest.mark.parametrize("observer", ["kalman", "measured"])
def test_closed_loop_of_a_state_space_controller(observer):
    """s = [x; h]: the plant's state and the controller's history, checked against the loop."""
    model = ss_model(observer)
    mpc = StateSpaceMPC(model, N=10, Qu=0.1)
    Phi, Gam = closed_loop_matrices(mpc)
    x, w = np.zeros(2), np.array([1.0])
    mpc.reset(y=np.zeros(1), u=np.zeros(1))
    s = None
    for k in range(40):
        u = mpc.step(model.C @ x, w, x=x if observer == "measured" else None)
        sk = np.concatenate([x, mpc.last.history])
        if k > 1:  # after the start-up (unprimed history)
            np.testing.assert_allclose(sk, s, rtol=1e-10, atol=1e-12)
        x = model.A @ x + model.B @ u
        s = Phi @ sk + Gam @ w
    r = mpc.review(w=1.0)
    assert r.ok and not r.warnings, str(r)
    # the same plant as an ARX model (1 / (s + 1)^2 at 0.1 s): the same closed loop
    arx = ofmpc.ARXModel.from_control(control.tf([1.0], [1.0, 2.0, 1.0]), dt=0.1)
    rho_arx = MPC(arx, N=10, Qu=0.1).review()["closed_loop_stability"].value
    assert r["closed_loop_stability"].value == pytest.approx(rho_arx, rel=1e-6)


def test_state_space_dead_time_from_the_predictor():
    # y = x2 and u enters x1 only: C B = 0, C A B != 0 -- one sample of dead time
    model = StateSpaceModel([[0.5, 0.0], [1.0, 0.5]], [[1.0], [0.0]], [[0.0, 1.0]])
    mpc = MPC(model, N=5)
    assert dead_times(mpc).tolist() == [1]
    r = mpc.review()
    assert r["horizon_vs_dead_time"].severity == "info"
    assert r["control_horizon_vs_dead_time"].severity == "warning"  # Nu = 5 > N - 1
    assert MPC(model, N=1, Qu=0.1).review()["horizon_vs_dead_time"].severity == "error"


def test_unprimed_measured_state_space_state_restores():
    """Measured states are NaN placeholders until the first measurement: allowed there."""
    fresh, other = (
        StateSpaceMPC(ss_model("measured"), N=10),
        StateSpaceMPC(ss_model("measured"), N=10),
    )
    saved = pickle.loads(pickle.dumps(fresh.state()))
    assert np.isnan(saved["history"]).any() and not saved["primed"]
    other.restore(saved)
    x = np.array([0.1, 0.2])
    np.testing.assert_array_equal(fresh.step(0.2, 1.0, x=x), other.step(0.2, 1.0, x=x))
    primed = fresh.state()
    primed["history"][2] = np.nan  # once primed, no NaN is accepted
    with pytest.raises(ofmpc.ConfigurationError, match=r"state\['history'\]"):
        other.restore(primed)


@needs_qp
def test_time_budget_a_backend_would_ignore_is_refused():
    lim = Limits(du_min=-0.08, du_max=0.08)
    assert MPC(PAPER, N=10).review()["time_budget"].severity == "info"
    f = MPC(PAPER, N=10, limits=lim, solver="daqp", time_limit=1e-3).review()["time_budget"]
    assert f.severity == "info" and f.value == 1e-3
    if "proxsuite" in ofmpc.available_backends():  # it cannot be stopped: no budget holds
        with pytest.raises(ofmpc.exceptions.ConfigurationError,
                           match=r"^time_limit: the backend\(s\) \['proxsuite'\] cannot"):
            MPC(PAPER, N=10, limits=lim, solver="proxsuite", time_limit=1e-3)
