"""Measured disturbances ``v``: the model layer and the predictor (issue 12, item 1).

The predictor is checked against a forward simulation of the model (``ARXModel.simulate``
with ``v``), SISO and MIMO, both forms, with and without a noise filter and a preview.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ofmpc
from ofmpc.exceptions import ConfigurationError, DimensionError, MeasurementError
from ofmpc.predictor import Predictor
from ofmpc.testing.strategies import measured_disturbance_models

TOL = 1e-10


def _siso() -> ofmpc.ARXModel:
    return ofmpc.ARXModel(a=[-1.5, 0.6], b=[0.1, 0.05], bv=[0.2, -0.1, 0.05], dt=1.0)


def _mimo(seed: int = 1) -> ofmpc.ARXModel:
    rng = np.random.default_rng(seed)
    A = [0.3 * rng.standard_normal((2, 2)) for _ in range(2)]
    B = [rng.standard_normal((2, 3)) for _ in range(2)]
    Bv = [rng.standard_normal((2, 2)) for _ in range(3)]
    return ofmpc.ARXModel(A=A, B=B, Bv=Bv, dt=1.0)


def _prediction_error(model, N, Nu, form, K, seed=0):
    """Largest |y_hat - y| over the horizon, predictor vs ``model.simulate``, over max(1, |y|)."""
    rng = np.random.default_rng(seed)
    P = Predictor(model, N, Nu, form)
    ny, nu, nd = model.ny, model.nu, model.nd
    T0 = 20
    u = rng.standard_normal((T0 + N + 1, nu))
    v = rng.standard_normal((T0 + N + 1, nd))
    v[0] = 0.0  # the bumpless start takes the past at rest at v_0 = 0, as the simulation
    plan = rng.standard_normal((Nu, nu))
    up = u[T0 - 1].copy()
    for j in range(N):
        up = (up + plan[j] if j < Nu else up) if form == "incremental" else plan[min(j, Nu - 1)]
        u[T0 + j] = up
    if T0 + K + 1 < v.shape[0]:
        v[T0 + K + 1 :] = v[T0 + K]  # beyond the preview v is held (at v_k without one)
    y = model.simulate(u, v=v)
    h = P.steady_history(np.zeros(ny), np.zeros(nu))
    hn = h.copy()
    for k in range(T0 + 1):
        P.measure(h, hn, y[k], primed=k > 0, v=v[k])
        if k == T0:
            break
        P.push_input(hn, u[k])
        h, hn = hn, h
    preview = v[T0 + 1 : T0 + 1 + K] if K else None
    extra = P.preview_response(preview, hn)
    y_hat = P.predict(hn, plan.ravel()) + extra.reshape(N, ny)
    err = float(np.abs(y_hat - y[T0 + 1 : T0 + 1 + N]).max())
    # the same preview through the history's slots: f = M h holds it
    P.measure(h, hn, y[T0], primed=True, v=v[T0], v_preview=preview)
    inside = float(np.abs(P.predict(hn, plan.ravel()) - y[T0 + 1 : T0 + 1 + N]).max())
    return max(err, inside) / max(1.0, float(np.abs(y).max()))


@pytest.mark.parametrize("form", ["incremental", "positional"])
@pytest.mark.parametrize("K", [0, 1, 3, 40])
@pytest.mark.parametrize("mimo", [False, True])
def test_predictor_matches_forward_simulation(form, K, mimo):
    model = _mimo() if mimo else _siso()
    assert _prediction_error(model, 8, 3, form, K) < TOL


@pytest.mark.parametrize("K", [0, 3, 40])
@pytest.mark.parametrize(("mimo", "T"), [(False, [1, -0.8]), (True, [1, -0.5, 0.06])])
def test_predictor_with_noise_filter_matches_forward_simulation(K, mimo, T):
    model = (_mimo() if mimo else _siso()).with_noise_filter(T)
    assert _prediction_error(model, 7, 2, "incremental", K) < TOL


@settings(max_examples=30, deadline=None)
@given(model=st.one_of(measured_disturbance_models(max_order=3, max_delay=2),
                       measured_disturbance_models(max_order=2, noise_filter=True)),
       data=st.data())
def test_property_predictor_matches_forward_simulation(model, data):
    """Drawn models (ofmpc.testing.strategies): any horizon, plan, preview length and form."""
    N = data.draw(st.integers(1, 10), label="N")
    Nu = data.draw(st.integers(1, N), label="Nu")
    forms = ["incremental"] if model.T.size > 1 else ["incremental", "positional"]
    form = data.draw(st.sampled_from(forms), label="form")
    K = data.draw(st.integers(0, N + 2), label="K")
    assert _prediction_error(model, N, Nu, form, K, seed=N + 7 * K) < 1e-9


def test_v_held_when_not_given():
    """``measure(..., v=None)`` is a step with ``v_k = v_{k-1}``."""
    model = _siso()
    P = Predictor(model, 5)
    h = P.steady_history(np.zeros(1), np.zeros(1), np.array([2.0]))
    a, b = np.empty_like(h), np.empty_like(h)
    P.measure(h, a, np.array([0.3]), True)
    P.measure(h, b, np.array([0.3]), True, v=np.array([2.0]))
    np.testing.assert_array_equal(a, b)


def test_constant_disturbance_at_rest_gives_flat_free_response():
    model = _mimo().with_noise_filter([1, -0.7])
    P = Predictor(model, 6)
    y0, u0, v0 = np.array([1.0, -2.0]), np.array([0.5, 0.1, -0.3]), np.array([3.0, 1.0])
    f = P.free_response(P.steady_history(y0, u0, v0))
    np.testing.assert_allclose(f, np.tile(y0, 6), atol=1e-12)


def test_no_disturbance_history_unchanged():
    model = ofmpc.ARXModel(a=[-0.9], b=[0.2])
    P = Predictor(model, 4)
    assert P.nd == 0 and P.history_size == 3 and P.Pv.shape == (4, 0)
    with_v = Predictor(_siso(), 4)
    assert with_v.history_size == 4 * 1 + 3 * 1 + 4 * 1 + 3 * 1  # y, u, v values, preview
    np.testing.assert_array_equal(P.preview_response(None, np.zeros(3)), np.zeros(4))


# -- the model ------------------------------------------------------------------------------
def test_model_attributes_and_names():
    m = _siso()
    assert (m.n, m.nd) == (3, 1)
    np.testing.assert_array_equal(m.bv, [0.2, -0.1, 0.05])
    assert m.disturbance_names == ("v1",)
    assert "bv=" in repr(m)
    np.testing.assert_allclose(m.disturbance_dcgain(), [[0.15 / 0.1]])
    plain = m.without_disturbances()
    assert plain.nd == 0 and plain.n == 3
    assert m.with_noise_filter([1, -0.5]).nd == 1 and m.with_delay(2).nd == 1
    np.testing.assert_array_equal(m.with_delay(2).Bv[:3], m.Bv)  # v not delayed


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"a": [-0.9], "b": [0.1], "bv": [0.0, 0.0]}, ConfigurationError, "bv: all"),
        ({"a": [-0.9], "b": [0.1], "bv": [[1.0]]}, DimensionError, "bv: expected"),
        ({"a": [-0.9], "b": [0.1], "bv": [np.nan]}, Exception, "bv"),
        ({"a": [-0.9], "b": [0.1], "Bv": [[[1.0]]]}, ConfigurationError, "Bv: the MIMO"),
        ({"A": [[[-0.9]]], "B": [[[0.1]]], "bv": [1.0]}, ConfigurationError, "bv: the SISO"),
        ({"A": np.zeros((1, 2, 2)), "B": np.ones((1, 2, 1)), "Bv": np.ones((1, 3, 1))},
         DimensionError, "Bv: each"),
        ({"a": [-0.9], "b": [0.1], "bv": [1.0], "disturbance_names": ["a", "b"]},
         DimensionError, "disturbance_names"),
    ],
)
def test_model_validation_names_the_argument(kwargs, error, match):
    with pytest.raises(error, match=match):
        ofmpc.ARXModel(**kwargs)


def test_simulate_validates_v():
    m = _siso()
    with pytest.raises(DimensionError, match="v: expected 4 samples"):
        m.simulate(np.zeros(4), v=np.zeros(3))
    with pytest.raises(DimensionError, match="v_past"):
        m.simulate(np.zeros(4), v=np.zeros(4), v_past=np.zeros(2))


def test_simulate_superposition():
    """y(u, v) = y(u, 0) + y(0, v): v enters as an input with the coefficients Bv."""
    m = _mimo()
    rng = np.random.default_rng(3)
    u, v = rng.standard_normal((30, 3)), rng.standard_normal((30, 2))
    both = m.simulate(u, v=v)
    np.testing.assert_allclose(both, m.simulate(u) + m.simulate(np.zeros((30, 3)), v=v),
                               atol=1e-12)
    joined = ofmpc.ARXModel(A=m.A, B=np.concatenate([m.B, m.Bv], axis=2))
    np.testing.assert_allclose(both, joined.simulate(np.hstack([u, v])), atol=1e-12)


# -- from_control ---------------------------------------------------------------------------
def _wood_berry() -> control.TransferFunction:
    num = [[[12.8], [-18.9], [3.8]], [[6.6], [-19.4], [4.9]]]
    den = [[[16.7, 1], [21.0, 1], [14.9, 1]], [[10.9, 1], [14.4, 1], [13.2, 1]]]
    return control.tf(num, den)


def test_from_control_splits_disturbance_inputs():
    sys = _wood_berry()
    delay = np.array([[1.0, 3.0, 8.1], [7.0, 3.0, 3.4]])
    m = ofmpc.ARXModel.from_control(sys, dt=1.0, delay=delay, disturbance_inputs=[2])
    full = ofmpc.ARXModel.from_control(sys, dt=1.0, delay=delay)
    assert (m.nu, m.nd) == (2, 1)
    np.testing.assert_array_equal(m.B, full.B[:, :, :2])
    np.testing.assert_array_equal(m.Bv, full.B[:, :, 2:])
    np.testing.assert_allclose(m.disturbance_dcgain(), [[3.8], [4.9]], rtol=1e-9)
    np.testing.assert_allclose(m.dcgain(), [[12.8, -18.9], [6.6, -19.4]], rtol=1e-9)


def test_from_control_disturbance_step_matches_continuous_simulation():
    """A step of v at a sample: the model's samples are those of the delayed continuous plant."""
    sys = _wood_berry()
    m = ofmpc.ARXModel.from_control(sys, dt=1.0, delay=[[1, 3, 8.1], [7, 3, 3.4]],
                                    disturbance_inputs=[2])
    T = 60
    v = np.ones((T, 1))
    y = m.simulate(np.zeros((T, 2)), v=v)
    t = np.arange(T, dtype=float)
    for i, (gain, tau, dead) in enumerate([(3.8, 14.9, 8.1), (4.9, 13.2, 3.4)]):
        exact = np.where(t > dead, gain * (1 - np.exp(-(t - dead) / tau)), 0.0)
        np.testing.assert_allclose(y[:, i], exact, atol=1e-9)


@pytest.mark.parametrize("bad", [[3], [0, 0], [0, 1, 2], ["a"], [True]])
def test_from_control_rejects_bad_disturbance_inputs(bad):
    with pytest.raises(ConfigurationError, match="disturbance_inputs"):
        ofmpc.ARXModel.from_control(_wood_berry(), dt=1.0, disturbance_inputs=bad)


def test_from_control_names_follow_the_split():
    sys = control.tf([[[1], [2]]], [[[1, 1], [1, 2]]], inputs=["q", "feed"], outputs=["x"])
    m = ofmpc.ARXModel.from_control(sys, dt=0.1, disturbance_inputs=[1])
    assert m.input_names == ("q",) and m.disturbance_names == ("feed",)


def test_signal_validation():
    from ofmpc.disturbance import disturbance_signal, preview_signal

    with pytest.raises(MeasurementError, match=r"v: expected shape \(2,\)"):
        disturbance_signal([1.0], 2)
    with pytest.raises(MeasurementError, match="v: expected finite"):
        disturbance_signal([1.0, np.inf], 2)
    with pytest.raises(MeasurementError, match="no measured disturbances"):
        disturbance_signal(1.0, 0)
    with pytest.raises(MeasurementError, match="v_preview: expected a preview"):
        preview_signal(np.zeros((3, 1)), 2)
    with pytest.raises(MeasurementError, match="v_preview: expected finite"):
        preview_signal([[np.nan]], 1)


@pytest.mark.parametrize("form", ["incremental", "positional"])
def test_v_beyond_the_data_range_is_refused_with_the_state_unchanged(form):
    """v and the preview rows the plan reads (v_(k+1) .. v_(k+N-1)) are held to data_range
    as y and w are (solvers misjudge QPs built from data near 1e12): MeasurementError
    naming the argument, state unchanged; rows beyond N-1 are never read and pass."""
    model = ofmpc.ARXModel(a=[-1.5, 0.6], b=[0.1, 0.05], bv=[0.0, 0.2, 0.1], dt=1.0)
    lim = ofmpc.Limits(du_min=-0.3, du_max=0.3, u_min=-1.0, u_max=1.0)
    mpc = ofmpc.MPC(model, N=6, Qu=0.1, limits=lim, form=form, data_range=1e6)
    for k in range(4):
        mpc.step(0.1 * k, 1.0, v=0.05 * k)
    before = mpc.state()
    inside = np.zeros((10, 1))
    inside[4] = 1e6  # row N - 2, read, on the range's edge
    far = np.zeros((10, 1))
    far[5] = 2e6  # row N - 1 = v_(k+6): not read by the plan
    for kw, name in ((dict(v=2e6), "v"), (dict(v=-2e6), "v"),
                     (dict(v_preview=[0.0, 0.0, 0.0, 0.0, 2e6]), "v_preview"),
                     (dict(v=0.0, v_preview=[[-3e6]]), "v_preview")):
        with pytest.raises(MeasurementError, match=rf"^{name}: beyond the supported data range"):
            mpc.step(0.3, 1.0, **kw)
        assert mpc.k == 4 and np.array_equal(mpc.state()["history"], before["history"])
    a, b = (ofmpc.MPC(model, N=6, Qu=0.1, limits=lim, form=form, data_range=1e6)
            for _ in range(2))
    a.restore(before)
    b.restore(before)
    u_far = a.step(0.3, 1.0, v=0.1, v_preview=far)
    u_zero = b.step(0.3, 1.0, v=0.1, v_preview=np.zeros((10, 1)))
    np.testing.assert_array_equal(u_far, u_zero)  # the row beyond N-1 never reaches the plan
    assert np.isfinite(mpc.step(0.3, 1.0, v=1e6, v_preview=inside)).all()


# -- state-space models -----------------------------------------------------------------------
@pytest.mark.parametrize("observer", ["kalman", "measured"])
@pytest.mark.parametrize("K", [0, 3])
def test_statespace_predictor_matches_forward_simulation(observer, K):
    from ofmpc.statespace import StateSpaceModel

    rng = np.random.default_rng(4)
    nx, ny, nu, nd, N, Nu, T0 = 3, 2, 2, 2, 7, 3, 80
    A = rng.standard_normal((nx, nx))
    A = 0.8 * A / max(abs(np.linalg.eigvals(A)))
    B, C = rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))
    m = StateSpaceModel(A, B, C, 1.0, Bv=rng.standard_normal((nx, nd)), observer=observer)
    P = m.predictor(N, Nu)
    u = rng.standard_normal((T0 + N + 1, nu))
    v = rng.standard_normal((T0 + N + 1, nd))
    plan = rng.standard_normal((Nu, nu))
    for j in range(N):
        u[T0 + j] = u[T0 + j - 1] + (plan[j] if j < Nu else 0.0)
    v[T0 + K + 1 :] = v[T0 + K]
    y, x = m.simulate(u, v=v, return_states=True)
    h = P.steady_history(np.zeros(ny), np.zeros(nu))
    hn = h.copy()
    xs = (lambda k: x[k]) if observer == "measured" else (lambda k: None)
    for k in range(T0 + 1):
        P.measure(h, hn, y[k], k > 0, x=xs(k), v=v[k])
        if k == T0:
            break
        P.push_input(hn, u[k])
        h, hn = hn, h
    preview = v[T0 + 1 : T0 + 1 + K] if K else None
    y_hat = P.predict(hn, plan.ravel()) + P.preview_response(preview, hn).reshape(N, ny)
    np.testing.assert_allclose(y_hat, y[T0 + 1 : T0 + 1 + N], atol=TOL, rtol=0)
    P.measure(h, hn, y[T0], True, x=xs(T0), v=v[T0], v_preview=preview)
    np.testing.assert_allclose(P.predict(hn, plan.ravel()), y[T0 + 1 : T0 + 1 + N],
                               atol=TOL, rtol=0)


def test_statespace_from_control_and_validation():
    from ofmpc.statespace import StateSpaceModel

    sys = control.ss([[-1.0]], [[1.0, 2.0]], [[1.0]], [[0.0, 0.0]])
    m = StateSpaceModel.from_control(sys, dt=0.1, disturbance_inputs=[1])
    assert (m.nu, m.nd) == (1, 1)
    np.testing.assert_allclose(m.Bv, 2 * m.B)
    assert "nd=1" in repr(m)
    with pytest.raises(DimensionError, match="Bv: expected shape"):
        StateSpaceModel([[0.5]], [[1.0]], [[1.0]], Bv=[[1.0], [2.0]])
    with pytest.raises(ConfigurationError, match="Bv: all"):
        StateSpaceModel([[0.5]], [[1.0]], [[1.0]], Bv=[[0.0]])
    with pytest.raises(DimensionError, match="v: expected 3 samples"):
        m.simulate(np.zeros(3), v=np.zeros(2))
