"""Adaptive MPC: beats the fixed model on the drifting plant of the example, rebuilds only
when the model changed, switches bumplessly, starts safely from an identification phase."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from ofmpc import MPC, AdaptiveMPC, ARXModel, Excitation, simulate
from ofmpc.exceptions import ConfigurationError, InvalidOptionError, MeasurementError
from ofmpc.plants import ARXPlant

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "adaptive_tracking.py"
EXACT = ARXModel(a=[-1.8097, 0.8187], b=[0.004679, 0.004377], dt=0.1)  # ZOH of eq. (33)


def load_example():
    spec = importlib.util.spec_from_file_location("adaptive_tracking_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def example():
    return load_example()


@pytest.fixture(scope="module")
def drift_run(example):
    return example.run(steps=2000, noise=1e-4, seed=0)


def test_adaptive_tracks_better_than_fixed_after_the_drift(drift_run, example):
    fixed, adaptive = drift_run["fixed"]["iae_after"], drift_run["adaptive"]["iae_after"]
    assert adaptive / fixed < 0.5  # observed 0.33 (22.0 vs 67.1), seeds 0-2 within 0.001
    # The estimate has followed the plant: a_i to 1e-2, b_i to 20 % at the end.
    theta, truth = drift_run["adaptive"]["theta"][-1], drift_run["truth"][-1]
    np.testing.assert_allclose(theta[:2], truth[:2], atol=1e-2)
    np.testing.assert_allclose(theta[2:], truth[2:], rtol=0.2)
    # Offset-free at the end of the last plateau despite the drifted plant.
    assert abs(drift_run["adaptive"]["e"][-1]) < 1e-3


def test_rebuilds_are_counted_and_happen_only_after_the_drift_starts(drift_run, example):
    amp, t = drift_run["adaptive"]["controller"], drift_run["t"]
    flags = drift_run["adaptive"]["rebuilt"]
    assert flags.sum() == amp.rebuilds == amp.model_version
    assert amp.checks == 200 and 0 < amp.rebuilds <= 20  # observed 7 of 200 checks
    assert t[flags].min() >= example.DRIFT[0]  # eq. (34) vs the true plant: < 5 % change


def drifting_loop(example, steps, **options):
    plant = example.DriftingPlant()
    plant.reset()
    mpc = AdaptiveMPC(example.PAPER_MODEL, N=10, Nu=10, Qu=0.1, **options)
    u, infos = [], []
    for k in range(steps):
        u.append(mpc.step(plant.output(), example.reference(k * 0.1)))
        plant.advance(u[-1])
        infos.append(mpc.last)
    return mpc, np.array(u), infos


def test_a_rebuild_exactly_when_the_change_exceeds_the_tolerance(example):
    mpc, _, infos = drifting_loop(example, 1200, change_tol=0.05, p0=10.0)
    checked = [i for i in infos if np.isfinite(i.model_change)]
    assert len(checked) == 120 and mpc.rejected == 0
    for info in checked:
        assert info.rebuilt == (info.model_change > 0.05)
    assert sum(i.rebuilt for i in infos) == mpc.rebuilds > 0  # rebuilds only at checks


def test_never_rebuilding_is_exactly_the_fixed_controller(example):
    """With change_tol = inf the adaptive controller is the wrapped MPC, bit for bit."""
    _, u_adaptive, infos = drifting_loop(example, 800, change_tol=np.inf)
    plant = example.DriftingPlant()
    plant.reset()
    fixed = MPC(example.PAPER_MODEL, N=10, Nu=10, Qu=0.1)
    for k in range(800):
        u = fixed.step(plant.output(), example.reference(k * 0.1))
        plant.advance(u)
        np.testing.assert_array_equal(u, u_adaptive[k])
    assert not any(i.rebuilt for i in infos)


def test_no_rebuild_when_the_plant_is_the_model():
    plant = ARXPlant(EXACT.A, EXACT.B, 0.1)
    plant.reset()
    mpc = AdaptiveMPC(EXACT, N=10, Nu=10, Qu=0.1)
    changes = []
    for k in range(1000):
        mpc.step(plant.output(), 1.0 if (k // 100) % 2 == 0 else -1.0)
        plant.advance(mpc.u_prev)
        if np.isfinite(mpc.last.model_change):
            changes.append(mpc.last.model_change)
    assert mpc.rebuilds == 0 and mpc.checks == 100
    assert max(changes) < 1e-9  # noise-free data of the prior model change nothing


def test_switch_at_rest_is_bumpless():
    u0 = 0.5 / EXACT.dcgain()[0, 0]
    mpc = AdaptiveMPC(EXACT, N=10, Nu=10, Qu=0.1, change_tol=np.inf)
    mpc.reset(y=[0.5], u=[u0])
    for _ in range(5):
        mpc.step(0.5, 0.5)
    other = ARXModel(a=[-1.5, 0.6], b=[0.05, 0.02], dt=0.1)  # 5x the gain, other poles
    mpc.set_model(other)
    for _ in range(5):
        u = mpc.step(0.5, 0.5)
        assert abs(mpc.last.du[0]) < 1e-12 and u[0] == pytest.approx(u0, abs=1e-12)
    assert mpc.model is other and mpc.model_version == 1


def test_switch_keeps_the_controller_history():
    """The step after a switch is the new model's MPC continued from the old history."""
    plant = ARXPlant(EXACT.A, EXACT.B, 0.1)
    plant.reset()
    options = dict(N=10, Nu=10, Qu=0.1)
    mpc = AdaptiveMPC(EXACT, change_tol=np.inf, **options)
    for _ in range(15):  # in the middle of a transient
        plant.advance(mpc.step(plant.output(), 1.0))
    other = ARXModel(a=[-1.7, 0.75], b=[0.008, 0.006], dt=0.1)
    continued = MPC(other, **options)
    continued.restore(mpc.mpc.state(), same_model=False)  # a hand-over, on purpose
    restarted = MPC(other, **options)
    restarted.reset(u=mpc.u_prev)
    mpc.set_model(other)
    y = plant.output()
    u = mpc.step(y, 1.0)
    np.testing.assert_array_equal(u, continued.step(y, 1.0))
    assert abs(restarted.step(y, 1.0)[0] - u[0]) > 1e-3  # without the history it would jump


def test_identification_phase_then_offset_free_control():
    exc = Excitation(steps=300, amplitude=0.2, clock=2)
    mpc = AdaptiveMPC(None, N=10, Nu=10, Qu=0.1, dt=0.1, order=2, p0=1e4, excitation=exc)
    traj = simulate(mpc, ARXPlant(EXACT.A, EXACT.B, 0.1), 900, reference=1.0, u0=0.1)
    ident = traj.path == "identification"
    assert ident[:300].all() and ident.sum() <= 310  # control starts at the next check
    np.testing.assert_allclose(np.abs(traj.u[:300, 0] - 0.1), 0.2, atol=1e-15)  # hold +- PRBS
    assert mpc.phase == "control" and mpc.last.k == 899  # the step count runs on
    # Noise-free data; what is left is the zero prior's regularisation (observed 1e-3, 0.2 %).
    np.testing.assert_allclose(mpc.model.a, EXACT.a, atol=3e-3)
    np.testing.assert_allclose(mpc.model.b, EXACT.b, rtol=2e-2)
    assert abs(traj.e[-1, 0]) < 1e-8


def test_rejected_steps_change_nothing():
    mpc = AdaptiveMPC(EXACT, N=10)
    for k in range(20):
        mpc.step(0.01 * k, 1.0)
    updates, theta, k = mpc.rls.updates, mpc.rls.theta, mpc.k
    for y, w in ((np.nan, 1.0), (0.0, np.inf), ([0.0, 1.0], 1.0), (0.0, np.ones((3, 2)))):
        with pytest.raises(MeasurementError):
            mpc.step(y, w)
    assert (mpc.rls.updates, mpc.k) == (updates, k)
    np.testing.assert_array_equal(mpc.rls.theta, theta)


@pytest.mark.parametrize(
    "args, kwargs, error, match",
    [
        ((None,), {"dt": 0.1}, ConfigurationError, "excitation"),
        ((None,), {"excitation": Excitation()}, ConfigurationError, "dt"),
        (("model",), {}, ConfigurationError, "model"),
        ((EXACT,), {"change_tol": -1.0}, ConfigurationError, "change_tol"),
        ((EXACT,), {"update_every": 0}, ConfigurationError, "update_every"),
        ((EXACT,), {"excitation": {"steps": 3}}, ConfigurationError, "excitation"),
        ((EXACT,), {"horizon": 3}, InvalidOptionError, "unknown option"),
        ((EXACT,), {"forgetting": 2.0}, ConfigurationError, "forgetting"),
        ((EXACT,), {"N": 5, "Nu": 6}, ConfigurationError, "Nu"),
    ],
)
def test_bad_configuration(args, kwargs, error, match):
    with pytest.raises(error, match=match):
        AdaptiveMPC(*args, **kwargs)


def test_lower_order_initial_model_is_padded():
    """Zero coefficients up to the identified order: the same controller, a longer history."""
    guess = ARXModel(a=[-0.95], b=[0.05], dt=0.1)
    mpc = AdaptiveMPC(guess, N=10, Nu=10, Qu=0.1, order=3, change_tol=np.inf)
    assert mpc.model.n == 3 and mpc.rls.n == 3
    np.testing.assert_array_equal(mpc.rls.coefficients()[0][:, 0, 0], [-0.95, 0.0, 0.0])
    plain = MPC(guess, N=10, Nu=10, Qu=0.1)
    rng = np.random.default_rng(0)
    for _ in range(30):
        y = rng.normal(size=1)
        np.testing.assert_allclose(mpc.step(y, 1.0), plain.step(y, 1.0), rtol=0, atol=1e-12)
    mpc.set_model(guess)  # padded on adoption too
    assert mpc.model.n == 3
    with pytest.raises(ConfigurationError, match="order"):
        AdaptiveMPC(EXACT, order=1)


@pytest.mark.skipif(
    __import__("ofmpc").solvers.default_qp_backend() is None, reason="no QP backend installed"
)
def test_limits_hold_through_identification_rebuilds_and_control(example):
    """With du and u limits: the excitation is clipped to them, every rebuilt controller
    keeps them, and tracking stays offset-free where they allow the steady state."""
    from ofmpc import Limits

    lim = Limits(du_min=-0.05, du_max=0.05, u_min=0.0, u_max=1.6)
    exc = Excitation(steps=300, amplitude=0.3, clock=2)
    mpc = AdaptiveMPC(
        None, N=10, Nu=10, Qu=0.1, dt=0.1, order=2, p0=1e4, excitation=exc, limits=lim
    )
    traj = simulate(mpc, ARXPlant(EXACT.A, EXACT.B, 0.1), 1500, reference=1.0, u0=0.1)
    assert np.all(traj.u >= -1e-9) and np.all(traj.u <= 1.6 + 1e-9)
    assert np.all(np.abs(traj.du) <= 0.05 + 1e-9)
    assert (traj.path[:300] == "identification").all()
    assert set(traj.path[400:]) <= {"fast", "qp"}
    assert abs(traj.e[-1, 0]) < 1e-6
