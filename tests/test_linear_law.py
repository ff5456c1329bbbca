"""The unconstrained law as an LTI controller (issue 12, item 5): ``ofmpc.lti.linear_law``.

References: the controller's own ``step`` (same (w, y) sequence, move by move),
``control.feedback`` of the exported law with the model (and with a mismatched plant)
against ``ofmpc.simulate``, and for the margins the closed loop scaled by the gain margin
(its spectral radius must be 1) and python-control's frequency response.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

import ofmpc
from ofmpc import ARXModel, StateSpaceModel
from ofmpc.conversion import _arx_observer_form
from ofmpc.exceptions import ConfigurationError
from ofmpc.lti import law_matrices, linear_law, loop_margins, model_system
from ofmpc.testing import analysis

PAPER = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
MIMO = ARXModel(A=[np.array([[-0.6, 0.1], [0.0, -0.5]]), np.array([[0.05, 0.0], [0.02, 0.1]])],
                B=[np.array([[0.5, 0.1], [0.2, 0.4]]), np.array([[0.1, 0.0], [0.0, 0.2]])],
                dt=1.0)
OVER = ARXModel(A=[np.array([[-0.7]])], B=[np.array([[0.3, 0.1]])], dt=1.0)


def closed(Gp, law, ny):
    """w -> y of the loop y = Gp u, u = law [w; y]: control.feedback of Gp * law through
    the selector of its y inputs (one realisation: the law's state is shared)."""
    select = np.vstack([np.zeros((ny, ny)), np.eye(ny)])
    return control.feedback(Gp * law, select, sign=+1)[:, :ny]


def configs():
    return [
        pytest.param(PAPER, {"N": 10, "Qu": 0.1}, id="paper-stiff"),
        pytest.param(PAPER, {"N": 10, "Nu": 3, "No": 1, "Qu": 4.0}, id="paper-soft-Nu3-No1"),
        pytest.param(PAPER.with_noise_filter([1, -0.8]), {"N": 10, "Qu": 0.1}, id="paper-T"),
        pytest.param(PAPER, {"N": 10, "Qu": 0.1, "form": "positional"}, id="positional"),
        pytest.param(PAPER.with_delay(2), {"N": 12, "Nu": 4, "Qu": 0.3}, id="dead-time"),
        pytest.param(MIMO, {"N": 8, "Nu": 3, "Qu": [0.2, 0.5]}, id="mimo"),
        pytest.param(MIMO.with_noise_filter([1, -1.2, 0.36]), {"N": 8, "Qu": 0.3}, id="mimo-T"),
        pytest.param(OVER, {"N": 6, "Qu": 0.2}, id="over-actuated"),
        pytest.param(StateSpaceModel([[0.9, 0.1], [0.0, 0.7]], [[0.0], [1.0]], [[1.0, 0.0]],
                                     dt=0.1), {"N": 10, "Qu": 0.1}, id="state-space-kalman"),
    ]


@pytest.mark.parametrize(("model", "kw"), configs())
def test_law_reproduces_the_controller_moves(model, kw):
    mpc = ofmpc.MPC(model, **kw)
    law = linear_law(mpc)
    assert law.dt == model.dt and law.ninputs == 2 * mpc.ny and law.noutputs == mpc.nu
    rng = np.random.default_rng(0)
    mpc.reset(y=np.zeros(mpc.ny), u=np.zeros(mpc.nu))
    for _ in range(7):  # start the comparison from a state with history
        mpc.step(rng.normal(size=mpc.ny), rng.normal(size=mpc.ny))
    x = mpc.state()["history"].copy()
    A, B, C, D = (np.asarray(m) for m in (law.A, law.B, law.C, law.D))
    worst = scale = 0.0
    for _ in range(60):
        w, y = rng.normal(size=mpc.ny), rng.normal(size=mpc.ny)
        u = mpc.step(y, w)
        d = np.concatenate([w, y])
        u_law = C @ x + D @ d
        x = A @ x + B @ d
        worst = max(worst, float(np.abs(u - u_law).max()))
        scale = max(scale, float(np.abs(u).max()))
    assert worst <= 1e-10 * max(1.0, scale)


@pytest.mark.parametrize(("model", "kw"), [p for p in configs() if "positional" not in p.id])
def test_feedback_of_the_law_with_the_model_is_the_simulated_loop(model, kw):
    mpc = ofmpc.MPC(model, **kw)
    law = linear_law(mpc)
    ny = mpc.ny
    Gp = model_system(mpc)
    loop = closed(Gp, law, ny)
    steps = 80
    w = np.ones((steps, ny)) * np.linspace(1.0, -0.5, ny)
    plant = model if isinstance(model, ARXModel) else control.ss(model.A, model.B, model.C,
                                                                 0.0, model.dt)
    traj = ofmpc.simulate(mpc, plant, steps, reference=w[0])
    resp = control.forced_response(loop, np.arange(steps) * model.dt, w.T).outputs
    resp = np.atleast_2d(resp).T  # (steps, ny)
    np.testing.assert_allclose(traj.y_true, resp, rtol=0, atol=1e-9)


def test_feedback_with_a_mismatched_plant_and_offset_free_steady_state():
    mpc = ofmpc.MPC(PAPER.with_noise_filter([1, -0.8]), N=10, Qu=0.5)
    law = linear_law(mpc)
    plant = ARXModel(a=[-1.79, 0.80], b=[0.006, 0.004], dt=0.1)
    Gp = control.ss(*_arx_observer_form(plant.A, plant.B), 0.0, 0.1)
    loop = closed(Gp, law, 1)
    traj = ofmpc.simulate(mpc, plant, 300, reference=1.0)
    resp = control.forced_response(loop, np.arange(300) * 0.1, np.ones(300)).outputs
    np.testing.assert_allclose(traj.y_true[:, 0], resp, rtol=0, atol=1e-9)
    assert control.dcgain(loop) == pytest.approx(1.0, abs=1e-9)  # offset-free


def test_law_equals_the_unconstrained_moves_only_while_no_limit_is_active():
    lim = ofmpc.Limits(du_min=-0.05, du_max=0.05)
    mpc = ofmpc.MPC(PAPER, N=10, Qu=0.1, limits=lim)
    law = linear_law(mpc)
    mpc.reset(y=0.0, u=0.0)
    x = mpc.state()["history"].copy()
    u = mpc.step(0.0, 1.0)  # a unit step: the rate limit binds
    u_law = law.C @ x + law.D @ np.array([1.0, 0.0])
    assert mpc.last.path == "qp" and abs(u[0]) == pytest.approx(0.05)
    assert abs(u_law[0]) > 0.05
    small = ofmpc.MPC(PAPER, N=10, Qu=0.1, limits=lim)
    small.reset(y=0.0, u=0.0)
    u = small.step(0.0, 0.001)  # inactive: the fast path, the law's move
    assert small.last.path == "fast"
    u_law = law.C @ x + law.D @ np.array([0.001, 0.0])
    assert u[0] == pytest.approx(u_law[0], rel=1e-12)


def test_state_from_the_filtered_law_matches_the_analysis_closed_loop():
    """Two constructions of the closed loop agree: the raw-history one of
    ofmpc.testing.analysis and the one through the exported law."""
    mpc = ofmpc.MPC(PAPER, N=10, Qu=0.1)
    plant = ARXModel(a=[-1.79, 0.80], b=[0.006, 0.004], dt=0.1)
    raw = np.sort_complex(analysis.closed_loop_poles(mpc, plant))
    via_law = np.linalg.eigvals(analysis._closed_loop_with_law(mpc, plant))
    big = np.sort_complex(via_law[np.abs(via_law) > 1e-6])
    np.testing.assert_allclose(big, raw[np.abs(raw) > 1e-6], rtol=1e-7, atol=1e-9)


def loop_of(mpc):
    law = linear_law(mpc)
    return -1.0 * (law[:, mpc.ny :] * model_system(mpc))


@pytest.mark.parametrize("Qu", [0.1, 1.0, 4.0])
def test_siso_margins_against_independent_computations(Qu):
    mpc = ofmpc.MPC(PAPER, N=10, Qu=Qu)
    m = loop_margins(mpc)
    L = loop_of(mpc)
    # the gain margin: the loop with k L is marginally stable at k = GM
    if np.isfinite(m["gain_margin"]):
        cl = control.feedback(m["gain_margin"] * L, 1)
        assert np.max(np.abs(np.linalg.eigvals(cl.A))) == pytest.approx(1.0, abs=1e-7)
        cl = control.feedback(0.98 * m["gain_margin"] * L, 1)
        assert np.max(np.abs(np.linalg.eigvals(cl.A))) < 1.0
    # python-control's own margins (frequency-response method on a fine grid)
    omega = np.geomspace(1e-5, 1.0, 20000) * np.pi / 0.1
    gm, pm, *_ = control.stability_margins(control.frd(L, omega), returnall=False)
    assert m["phase_margin"] == pytest.approx(pm, abs=0.05)
    if np.isfinite(m["gain_margin"]):
        assert m["gain_margin"] == pytest.approx(gm, rel=1e-3)
    mag = np.abs(control.frequency_response(control.feedback(1, L), omega).magnitude)
    assert m["sensitivity_peak"] == pytest.approx(float(mag.max()), rel=1e-4)


def test_paper_example_margins_are_sensible():
    stiff = loop_margins(ofmpc.MPC(PAPER, N=10, Qu=0.1))
    soft = loop_margins(ofmpc.MPC(PAPER, N=10, Qu=4.0))
    assert 1.0 < soft["sensitivity_peak"] < stiff["sensitivity_peak"] < 2.0
    assert soft["phase_margin"] > stiff["phase_margin"] > 30.0
    assert stiff["gain_margin"] > 2.0


def test_mimo_margins_are_disk_bounds_of_the_sensitivity_peak():
    m = loop_margins(ofmpc.MPC(MIMO, N=8, Qu=0.3))
    ms = m["sensitivity_peak"]
    assert m["bounds"] == 1.0 and ms > 1.0
    assert m["gain_margin"] == pytest.approx(ms / (ms - 1.0))
    assert m["phase_margin"] == pytest.approx(np.degrees(2 * np.arcsin(1 / (2 * ms))))


def test_review_reports_the_margins():
    review = ofmpc.MPC(PAPER, N=10, Qu=0.1).review()
    f = review["loop_margins"]
    assert f.severity == "info" and "gain margin" in f.message and "phase margin" in f.message
    peak = loop_margins(ofmpc.MPC(PAPER, N=10, Qu=0.1))["sensitivity_peak"]
    assert f.value == pytest.approx(peak, rel=1e-3)
    weak = ofmpc.MPC(PAPER, N=3, Nu=3, Qu=0.001).review()["loop_margins"]
    assert "below the usual guidelines" in weak.message


def test_law_of_a_measured_state_controller_is_refused():
    ss = StateSpaceModel([[0.9]], [[1.0]], [[1.0]], dt=0.1, observer="measured")
    mpc = ofmpc.MPC(ss, N=5, Qu=0.1)
    with pytest.raises(ConfigurationError, match="measured states"):
        law_matrices(mpc)
    assert "not computed" in mpc.review()["loop_margins"].message


def test_the_controller_verbs_for_the_filter_and_the_law():
    import ofmpc as _o

    model = _o.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    a = _o.MPC(model, N=10, T=[1, -0.8])
    b = _o.MPC(model.with_noise_filter([1, -0.8]), N=10)
    for k in range(30):
        y = 0.01 * k
        assert np.array_equal(a.step(y, 1.0), b.step(y, 1.0))
    law = _o.MPC(model, N=10).linear_law()
    assert law.dt == 0.1 and law.ninputs == 2 and law.noutputs == 1
    with pytest.raises(_o.exceptions.ConfigurationError, match="^T: the noise filter needs"):
        _o.MPC(object(), N=10, T=[1, -0.8])  # type: ignore[arg-type]


@pytest.mark.parametrize("mimo", [False, True])
def test_law_of_a_measured_disturbance_model_takes_v_as_its_third_input(mimo):
    """(w, y, v) -> u, exact to the controller's moves with v stepping; the loop with the
    model is stable (no mode left at 1 by a held v) and its radius is the feedback law's."""
    from ofmpc.testing import closed_loop_radius

    rng = np.random.default_rng(3)
    if mimo:
        A = [np.diag([-0.9, -0.6]), np.diag([0.2, 0.05])]
        B = [rng.standard_normal((2, 2)) for _ in range(2)]
        Bv = [np.zeros((2, 1)), rng.standard_normal((2, 1)), rng.standard_normal((2, 1))]
        model = ofmpc.ARXModel(A=A, B=B, Bv=Bv, dt=1.0)
    else:
        model = ofmpc.ARXModel(a=[-1.5, 0.6], b=[0.1, 0.05], bv=[0.0, 0.2, 0.1], dt=1.0)
    mpc = ofmpc.MPC(model, N=12, Nu=4, Qu=0.4)
    law = linear_law(mpc)
    ny, nd = mpc.ny, model.nd
    assert law.ninputs == 2 * ny + nd and law.input_labels[-nd:][0].startswith("v[")
    mpc.reset(y=np.zeros(ny), u=np.zeros(mpc.nu))
    for _ in range(5):
        mpc.step(rng.normal(size=ny), rng.normal(size=ny), v=rng.normal(size=nd))
    x = mpc.state()["history"].copy()
    A_, B_, C_, D_ = (np.asarray(m) for m in (law.A, law.B, law.C, law.D))
    worst = scale = 0.0
    for k in range(50):
        w, y, v = rng.normal(size=ny), rng.normal(size=ny), np.full(nd, float(k // 10))
        u = mpc.step(y, w, v=v)
        d = np.concatenate([w, y, v])
        worst = max(worst, float(np.abs(u - (C_ @ x + D_ @ d)).max()))
        scale = max(scale, float(np.abs(u).max()))
        x = A_ @ x + B_ @ d
    assert worst <= 1e-10 * max(1.0, scale), (worst, scale)
    radius = closed_loop_radius(mpc, model.without_disturbances())
    feedback = closed_loop_radius(ofmpc.MPC(model.without_disturbances(), N=12, Nu=4, Qu=0.4),
                                  model.without_disturbances())
    assert radius < 1.0 and abs(radius - feedback) < 1e-6
