"""Figures: staircases, limit lines on every limited signal, channel names and units."""

from __future__ import annotations

import numpy as np
import pytest

import ofmpc
from ofmpc import signals
from ofmpc.exceptions import ConfigurationError

mpl = pytest.importorskip("matplotlib")
plotting = pytest.importorskip("ofmpc.plotting")
needs_qp = pytest.mark.skipif(
    ofmpc.solvers.default_qp_backend() is None, reason='no QP backend: pip install "ofmpc[daqp]"'
)


@pytest.fixture
def mimo_model() -> ofmpc.ARXModel:
    A = [np.diag([-0.8, -0.7])]
    B = [np.array([[0.2, 0.05], [0.0, 0.3]])]
    return ofmpc.ARXModel(
        A=A, B=B, dt=0.5, time_unit="min",
        input_names=["steam [kg/h]", "coolant [l/min]"],
        output_names=["T [degC]", "p [bar]"],
    )


def _lines(ax):
    return {line.get_label(): line for line in ax.get_lines()}


def _close(fig):
    import matplotlib.pyplot as plt

    plt.close(fig)


@needs_qp
def test_per_channel_limit_vectors_names_units_and_staircases(mimo_model):
    """`Limits(u_max=[1, 2])` used to crash with TypeError; every limited signal gets lines."""
    lim = ofmpc.Limits(u_max=[1.0, 2.0], du_min=-0.3, du_max=0.3, y_max=[np.inf, 1.5])
    mpc = ofmpc.MPC(mimo_model, N=8, Qu=0.2, limits=lim)
    ref = signals.steps([1.0], [[1.0, 1.0]])
    traj = ofmpc.simulate(mpc, mimo_model, 40, reference=ref)
    assert traj.limits is lim and traj.time_unit == "min"
    fig = plotting.plot_trajectory(traj, panels=("wy", "u", "du", "e", "d"))
    ax_wy, ax_u, ax_du = fig.axes[:3]
    wy, u, du = _lines(ax_wy), _lines(ax_u), _lines(ax_du)
    assert {"y T [degC]", "w p [bar]", "y soft limits p [bar]"} <= set(wy)
    assert {"u steam [kg/h]", "u coolant [l/min]", "u limits steam [kg/h]"} <= set(u)
    assert "du limits" in du  # equal bounds on every channel: one red line pair
    assert u["u steam [kg/h]"].get_drawstyle() == "steps-post"
    assert du["du coolant [l/min]"].get_drawstyle() == "steps-post"
    limit_levels = sorted(
        float(line.get_ydata()[0]) for line in ax_u.get_lines() if "limits" in str(line.get_label())
        or line.get_label() == "_nolegend_"
    )
    assert limit_levels == [1.0, 2.0]
    assert fig.axes[-1].get_xlabel() == "t [min]"
    # the last input is held for one more period: the staircase ends at t_end + dt
    assert u["u steam [kg/h]"].get_xdata()[-1] == pytest.approx(traj.t[-1] + 0.5)
    _close(fig)


def test_default_names_keep_the_paper_look(paper_model, tmp_path):
    traj = ofmpc.simulate(ofmpc.MPC(paper_model, N=10), paper_model, 30, reference=1.0)
    assert traj.output_names == ("y1",) and traj.input_names == ("u1",)
    out = plotting.plot_trajectory(traj, tmp_path / "f.png", "title")
    assert out.exists() and out.stat().st_size > 10_000
    fig = plotting.plot_trajectory(traj)
    assert {"w(t)", "y(t)"} <= set(_lines(fig.axes[0]))
    assert fig.axes[-1].get_xlabel() == "t [s]"
    _close(fig)


def test_unknown_panel_and_empty_window_are_refused(paper_model):
    traj = ofmpc.simulate(ofmpc.MPC(paper_model, N=10), paper_model, 10)
    with pytest.raises(ConfigurationError, match="panels: expected"):
        plotting.plot_trajectory(traj, panels=("y",))
    fig = plotting.plot_trajectory(traj, panels="du")  # a single panel as a string
    assert len(fig.axes) == 1 and fig.axes[0].get_ylabel() == "du"
    _close(fig)
    with pytest.raises(ConfigurationError, match="window"):
        plotting.plot_trajectory(traj, window=(100.0, 200.0))
    with pytest.raises(ConfigurationError, match="limits: expected an ofmpc.Limits"):
        plotting.plot_trajectory(traj, limits={"u_max": 1.0})


@needs_qp
def test_plot_step_draws_past_plan_prediction_and_limits(paper_model, tmp_path):
    lim = ofmpc.Limits(du_min=-0.05, du_max=0.05, u_max=1.5, y_max=1.2)
    mpc = ofmpc.MPC(paper_model, N=10, Nu=4, Qu=0.1, limits=lim)
    traj = ofmpc.simulate(mpc, paper_model, 25, reference=1.0)
    fig = plotting.plot_step(mpc, past=traj)
    ax_y, ax_u, ax_du = fig.axes
    y = _lines(ax_y)
    pred = y["y(t) predicted"]
    np.testing.assert_allclose(pred.get_ydata()[1:], mpc.last.y_pred[:, 0])
    assert pred.get_ydata()[0] == pytest.approx(traj.y[-1, 0])  # anchored on y_k
    assert "y soft limits" in y
    plan = _lines(ax_u)["u(t) plan"]
    assert plan.get_drawstyle() == "steps-post"
    u_plan = mpc.last.u - mpc.last.du + np.cumsum(mpc.last.plan[:, 0])
    np.testing.assert_allclose(plan.get_ydata()[:4], u_plan)
    np.testing.assert_allclose(plan.get_ydata()[4:], u_plan[-1])  # held after Nu moves
    assert "u limits" in _lines(ax_u) and "du limits" in _lines(ax_du)
    _close(fig)
    # a StepInfo alone: the model's own history is the past, time in samples
    fig = plotting.plot_step(mpc.last)
    assert fig.axes[-1].get_xlabel() == "k (samples)"
    _close(fig)
    assert plotting.plot_step(mpc.last, tmp_path / "s.png", model=paper_model).exists()


def test_plot_step_positional_and_before_any_step(paper_model):
    mpc = ofmpc.MPC(paper_model, N=6, form="positional")
    with pytest.raises(ConfigurationError, match="at least one mpc.step"):
        plotting.plot_step(mpc)
    ofmpc.simulate(mpc, paper_model, 5, reference=1.0)
    fig = plotting.plot_step(mpc)
    plan = _lines(fig.axes[1])["u(t) plan"]
    np.testing.assert_allclose(plan.get_ydata()[:6], mpc.last.plan[:, 0])
    _close(fig)


def test_plot_step_reads_the_public_predictor_and_form_of_a_step_record(paper_model):
    """StepInfo's public predictor and form (no private problem data): the positional
    plan drawn as amplitudes and the model's own history as the past; a record without
    a predictor still draws (its past is y_k alone)."""
    from types import SimpleNamespace

    mpc = ofmpc.MPC(paper_model, N=6, form="positional")
    ofmpc.simulate(mpc, paper_model, 5, reference=1.0)
    last = mpc.last
    assert not hasattr(last, "_problem") and last.form == "positional"
    fields = {name: getattr(last, name) for name in
              ("k", "u", "du", "plan", "y_pred", "history", "reference", "cost", "path")}
    record = SimpleNamespace(**fields, predictor=mpc.predictor, form="positional")
    fig = plotting.plot_step(record)
    plan = _lines(fig.axes[1])["u(t) plan"]
    np.testing.assert_allclose(plan.get_ydata()[:6], last.plan[:, 0])  # positional: u itself
    y_hist = mpc.predictor.split_history(np.asarray(last.history))[0]
    measured = _lines(fig.axes[0])["y(t) measured"].get_ydata()
    np.testing.assert_allclose(measured, np.asarray(y_hist).ravel()[::-1])  # the model's past
    _close(fig)
    bare = SimpleNamespace(**fields)  # no predictor, no form: incremental, past y_k only
    fig = plotting.plot_step(bare)
    assert len(_lines(fig.axes[0])["y(t) measured"].get_ydata()) == 1
    _close(fig)


def test_to_pandas_names_channels(mimo_model):
    pd = pytest.importorskip("pandas")
    traj = ofmpc.simulate(ofmpc.MPC(mimo_model, N=5), mimo_model, 12, reference=[1.0, 0.5])
    df = traj.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == 12
    assert df.index.name == "t [min]"
    np.testing.assert_array_equal(df["u"]["coolant [l/min]"].to_numpy(), traj.u[:, 1])
    np.testing.assert_array_equal(df["e"]["p [bar]"].to_numpy(), traj.e[:, 1])
    assert list(df["path"].unique()) == ["unconstrained"]


def test_metadata_round_trips_npz(mimo_model, tmp_path):
    lim = ofmpc.Limits(u_max=[1.0, 2.0])
    traj = ofmpc.simulate(ofmpc.MPC(mimo_model, N=5, limits=lim), mimo_model, 8)
    traj.to_npz(tmp_path / "r.npz")
    back = ofmpc.Trajectory.from_npz(tmp_path / "r.npz")
    assert back.input_names == traj.input_names and back.time_unit == "min"
    np.testing.assert_array_equal(back.limits.u_max, [1.0, 2.0])
