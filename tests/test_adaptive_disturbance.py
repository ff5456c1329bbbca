"""AdaptiveMPC with measured disturbances (``v``) and a noise filter ``T`` (issue 12).

Independent references: a plain :class:`~ofmpc.MPC` on the same model stepped in lockstep,
the plant's own coefficients (noise-free data identify them), and a plain least-squares
fit of the differenced data.
"""

from __future__ import annotations

import numpy as np
import pytest

from ofmpc import MPC, AdaptiveMPC, ARXModel, Excitation, simulate
from ofmpc.exceptions import ConfigurationError, MeasurementError
from ofmpc.identification import RLSEstimator

MODEL = ARXModel(a=[-1.5, 0.6], b=[0.1, 0.05], bv=[0.2, 0.1], dt=1.0)
PLANT = ARXModel(a=[-1.45, 0.58], b=[0.12, 0.045], bv=[0.2, 0.1], dt=1.0)  # Bv as the model's
FILTER = [1.0, -0.8]


def _signals(steps: int = 400):
    k = np.arange(steps)
    v = np.where(k >= 30, 1.0, 0.0) - np.where(k >= 180, 2.5, 0.0) + np.where(k >= 300, 1.0, 0.0)
    w = np.where(k >= 100, 1.0, 0.0) - np.where(k >= 250, 0.5, 0.0)
    return w, v


# -- v goes to the inner controller --------------------------------------------------------------
def test_v_reaches_the_inner_controller_bit_for_bit():
    """Without adaptation, AdaptiveMPC(model) is MPC(model) stepped with the same v."""
    rng = np.random.default_rng(0)
    adaptive = AdaptiveMPC(MODEL, N=10, Qu=0.3, change_tol=np.inf)
    plain = MPC(MODEL, N=10, Qu=0.3)
    assert adaptive.nd == 1
    for k in range(60):
        y, w, v = rng.standard_normal(3)
        preview = rng.standard_normal((3, 1)) if k % 7 == 3 else None
        u_a = adaptive.step(y, w, v=v, v_preview=preview)
        u_p = plain.step(y, w, v=v, v_preview=preview)
        np.testing.assert_array_equal(u_a, u_p)
    # and v matters: after a step of v the plan differs from one without it
    with_v, without = (AdaptiveMPC(MODEL, N=10, Qu=0.3, change_tol=np.inf) for _ in range(2))
    with_v.step(0.0, 1.0, v=0.0)
    without.step(0.0, 1.0, v=0.0)
    assert not np.allclose(with_v.step(0.0, 1.0, v=2.0), without.step(0.0, 1.0))


def test_simulate_gives_an_adaptive_controller_its_v():
    w, v = _signals(120)
    adaptive = AdaptiveMPC(MODEL, N=10, Qu=0.3, change_tol=np.inf)
    traj = simulate(adaptive, PLANT, 120, reference=w, measured_disturbance=v)
    ref = simulate(MPC(MODEL, N=10, Qu=0.3), PLANT, 120, reference=w, measured_disturbance=v)
    np.testing.assert_array_equal(traj.u, ref.u)
    feedback = simulate(MPC(MODEL.without_disturbances(), N=10, Qu=0.3), PLANT, 120,
                        reference=w, measured_disturbance=v)
    assert not np.allclose(traj.u, feedback.u)  # the feedforward acted


def test_identified_models_keep_bv_and_the_loop_stays_offset_free():
    w, v = _signals()
    adaptive = AdaptiveMPC(MODEL, N=10, Qu=0.3, change_tol=0.0, update_every=5, p0=1e4,
                           forgetting=1.0)
    traj = simulate(adaptive, PLANT, 400, reference=w, measured_disturbance=v)
    assert adaptive.rebuilds > 10 and adaptive.rejected == 0
    np.testing.assert_array_equal(adaptive.model.Bv, MODEL.Bv)
    assert adaptive.mpc.predictor.nd == 1
    assert abs(traj.e[-1, 0]) < 1e-6
    # the known Bv's effect is taken off the regression: the plant's A, B are found
    # (observed within 5e-5; with v's effect left in the data b came out 0.04, 0.01)
    np.testing.assert_allclose(adaptive.model.a, PLANT.a, atol=1e-3)
    np.testing.assert_allclose(adaptive.model.b, PLANT.b, atol=1e-3)


def test_the_estimator_removes_a_known_disturbance_effect_exactly():
    """RLSEstimator(known=...) equals the plain lstsq of the corrected differenced data."""
    rng = np.random.default_rng(1)
    T = 200
    u = rng.choice([-1.0, 1.0], size=(T, 1))
    v = np.cumsum(0.5 * rng.standard_normal((T, 1)), axis=0)
    y = PLANT.simulate(u, v=v) + 1e-3 * rng.standard_normal((T, 1))  # noise: not exact
    rls = RLSEstimator(2, forgetting=1.0, p0=1e8)
    rows, targets = [], []
    for k in range(T):
        known = None
        if k >= 3:
            known = sum(PLANT.Bv[i - 1] @ (v[k - i] - v[k - i - 1]) for i in (1, 2))
        if rls.update(y[k], u[k - 1] if k else np.zeros(1), known=known):
            dy = y[k - 1 : k - 3 : -1, 0] - y[k - 2 : k - 4 if k > 3 else None : -1, 0]
            du = u[k - 1 : k - 3 : -1, 0] - u[k - 2 : k - 4 if k > 3 else None : -1, 0]
            rows.append(np.concatenate([-dy, du]))
            targets.append(y[k, 0] - y[k - 1, 0] - known[0])
    theta, *_ = np.linalg.lstsq(np.array(rows), np.array(targets), rcond=None)
    np.testing.assert_allclose(rls.theta[:, 0], theta, rtol=1e-5, atol=1e-7)


# -- v refused where no model can carry it --------------------------------------------------------
@pytest.mark.parametrize("keyword", ["v", "v_preview"])
def test_v_is_refused_without_a_disturbance_model(keyword):
    value = 1.0 if keyword == "v" else np.ones((2, 1))
    plain = AdaptiveMPC(MODEL.without_disturbances(), N=10, Qu=0.3)
    plain.step(0.0, 1.0)
    before = (plain.k, plain.rls.updates, plain.rls.theta.copy(), plain.u_prev)
    with pytest.raises(ConfigurationError, match=rf"^{keyword}: .*cannot carry Bv"):
        plain.step(0.0, 1.0, **{keyword: value})
    assert (plain.k, plain.rls.updates) == before[:2]
    np.testing.assert_array_equal(plain.rls.theta, before[2])
    ident = AdaptiveMPC(None, N=10, Qu=0.3, dt=1.0, excitation=Excitation(steps=20))
    with pytest.raises(ConfigurationError, match=rf"^{keyword}: .*identification phase"):
        ident.step(0.0, 1.0, **{keyword: value})
    assert ident.k == 0 and ident.nd == 0


def test_a_bad_v_is_a_measurement_error_that_changes_nothing():
    adaptive = AdaptiveMPC(MODEL, N=10, Qu=0.3)
    adaptive.step(0.1, 1.0, v=0.5)
    k, updates, u_prev = adaptive.k, adaptive.rls.updates, adaptive.u_prev
    state = adaptive.mpc.state()
    for bad in ({"v": np.nan}, {"v": [1.0, 2.0]}, {"v_preview": np.full((2, 1), np.inf)}):
        with pytest.raises(MeasurementError, match=f"^{next(iter(bad))}"):
            adaptive.step(0.1, 1.0, **bad)
    assert (adaptive.k, adaptive.rls.updates) == (k, updates)
    np.testing.assert_array_equal(adaptive.u_prev, u_prev)
    np.testing.assert_array_equal(adaptive.mpc.state()["history"], state["history"])


def test_set_model_keeps_bv_or_refuses_another_nd():
    adaptive = AdaptiveMPC(MODEL, N=10, Qu=0.3)
    adaptive.set_model(PLANT.without_disturbances())
    np.testing.assert_array_equal(adaptive.model.Bv, MODEL.Bv)
    two = ARXModel(A=PLANT.A, B=PLANT.B, Bv=np.concatenate([PLANT.Bv, PLANT.Bv], axis=2))
    with pytest.raises(ConfigurationError, match="nd=1"):
        adaptive.set_model(two)


# -- the noise filter survives re-identification ------------------------------------------------
@pytest.mark.parametrize("where", ["model", "option"])
def test_a_noise_filter_survives_reidentification(where):
    plain = MODEL.without_disturbances()
    model, options = (plain.with_noise_filter(FILTER), {}) if where == "model" else (
        plain, {"T": FILTER})
    adaptive = AdaptiveMPC(model, N=10, Qu=0.3, change_tol=0.0, update_every=5, **options)
    rng = np.random.default_rng(2)
    plant = PLANT.without_disturbances()
    traj = simulate(adaptive, plant, 200, reference=np.repeat([0.0, 1.0, -0.5, 0.5], 50),
                    noise=1e-3, seed=3)
    assert adaptive.rebuilds > 5 and adaptive.rejected == 0  # before: every rebuild refused
    np.testing.assert_array_equal(adaptive.mpc.model.T, FILTER)
    # the rebuilt controller is the filtered MPC of the adopted model, continued
    twin = MPC(adaptive.model, N=10, Qu=0.3, T=FILTER)
    twin.restore(adaptive.mpc.state())
    y, w = rng.standard_normal(2)
    np.testing.assert_array_equal(adaptive.step(y, w), twin.step(y, w))
    assert np.all(np.isfinite(traj.u))


def test_a_noise_filter_and_a_measured_disturbance_together():
    w, v = _signals(300)
    adaptive = AdaptiveMPC(MODEL, N=10, Qu=0.3, T=FILTER, change_tol=0.0, update_every=5)
    traj = simulate(adaptive, PLANT, 300, reference=w, measured_disturbance=v)
    assert adaptive.rebuilds > 5 and adaptive.rejected == 0
    np.testing.assert_array_equal(adaptive.mpc.model.T, FILTER)
    np.testing.assert_array_equal(adaptive.model.Bv, MODEL.Bv)
    assert abs(traj.e[-1, 0]) < 1e-6
