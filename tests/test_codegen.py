"""Generated C99 step (ofmpc.codegen): lockstep with the Python controller over closed loops."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from ofmpc import MPC, ARXModel, Limits
from ofmpc.bench.scenarios import PAPER_LIMITS, SCENARIOS, paper
from ofmpc.codegen import CompilerNotFound, compile, find_compiler
from ofmpc.codegen._lockstep import lockstep
from ofmpc.exceptions import ConfigurationError, MeasurementError

try:
    find_compiler()
    NO_CC = ""
except CompilerNotFound as exc:  # pragma: no cover - the machine has gcc
    NO_CC = str(exc)

needs_cc = pytest.mark.skipif(bool(NO_CC), reason=NO_CC or "a C compiler is needed")

SOFT = Limits(du_min=-0.5, du_max=0.5, u_min=-1.0, u_max=2.5, y_min=-0.6, y_max=1.6)


def soft_scenario():
    """The paper example with soft output limits the reference runs into."""
    from dataclasses import replace

    return replace(paper(True), name="paper-soft", limits=SOFT)


CASES = {**{k: SCENARIOS[k] for k in ("paper", "paper-limits", "mimo4", "overactuated",
                                      "delay")}, "paper-soft": soft_scenario}
STEPS = {"mimo4": 240, "delay": 300}


@functools.cache
def built(name: str, real: str = "double", **options):
    sc = CASES[name]()
    mpc = sc.controller(**options)
    return sc, mpc, compile(mpc, real=real)


def run(name: str, sync: bool = True, real: str = "double", **kw):
    sc, mpc, c = built(name, real)
    steps = STEPS.get(name, 400)
    w, d_in, d_out = sc.signals(steps)
    return lockstep(mpc, c, sc.plant, w, steps, d_in=d_in, d_out=d_out, sync=sync, **kw)


@needs_cc
@pytest.mark.parametrize("name", list(CASES))
def test_lockstep_each_step_from_the_same_state(name):
    """Given Python's state at every step, the C step gives the same move, path, status."""
    out = run(name)
    assert out.worst <= 1e-10, f"{name}: first moves differ by {out.worst:.3g}"
    assert not out.disagreements, [(k, out.paths[k], out.statuses[k])
                                   for k in out.disagreements[:5]]
    kinds = {p for p, _ in out.paths}
    if name != "paper":
        assert "qp" in kinds, f"{name}: no QP step exercised ({kinds})"


@needs_cc
@pytest.mark.parametrize("name", list(CASES))
def test_lockstep_free_running(name):
    """Two closed loops, each controller with its own plant: the same paths and moves.

    The rounding differences then evolve through the stable closed loop; over 2000 steps
    measured at most 2.5e-10 (paper-soft), 7e-11 (paper-limits), 3e-12 elsewhere.
    """
    out = run(name, sync=False)
    assert not out.disagreements, [(k, out.paths[k]) for k in out.disagreements[:5]]
    assert out.worst <= 1e-9, out.worst


@needs_cc
@pytest.mark.parametrize(("name", "bound"), [("paper-limits", 1e-4), ("paper-soft", 1e-4),
                                             ("mimo4", 3e-3), ("overactuated", 2e-3)])
def test_float_deviation_is_small(name, bound):
    """``real="float"``: the same paths; moves within the measured float deviation.

    Measured (synced, 400/240 steps): paper 4.1e-5, paper-soft 4.1e-5, mimo4 1.1e-3,
    over-actuated 5.7e-4.
    """
    out = run(name, sync=True, real="float")
    assert 0 < out.worst <= bound, out.worst
    assert not out.disagreements, out.disagreements[:5]


def _capped_loop(sc, mpc, steps):
    """Python and C (iteration cap 1) from the same state each step of a closed loop.

    Yields ``(uc, u, u_prev, state, path, status)`` per step; the plant follows Python.
    """
    from ofmpc.codegen._stepper import load_state
    from ofmpc.plants import as_plant

    c = compile(mpc, max_iter=2)
    plant = as_plant(sc.plant, sc.model.dt)
    w, d_in, _ = sc.signals(steps)
    plant.reset(np.zeros(4))
    mpc.reset(u=np.zeros(4))
    for k in range(steps):
        y = plant.output()
        state = mpc.state()
        load_state(c, state)
        uc = c.step(y, w[k])
        u_prev = state["history"][mpc.predictor.input_slice]
        u = mpc.step(y, w[k])
        yield uc, u, u_prev, state, c.path, c.status
        plant.advance(u + d_in[k])


def _first_move_bounds(lim, u_prev):
    return (np.maximum(lim.du_min, lim.u_min - u_prev),
            np.minimum(lim.du_max, lim.u_max - u_prev))


@needs_cc
def test_planted_fault_iteration_cap_gives_the_fallback():
    """With one QP iteration allowed, steps that need more fall back: previous plan shifted."""
    sc = SCENARIOS["mimo4"]()
    mpc = sc.controller()
    lim = mpc.problem.limits
    fallbacks = 0
    for uc, u, u_prev, state, path, status in _capped_loop(sc, mpc, 120):
        if path == "fallback":
            fallbacks += 1
            assert status.value == "iteration_limit"
            plan = state["plan"]
            shifted = np.zeros(4) if plan is None else plan[4:8]
            lo, hi = _first_move_bounds(lim, u_prev)
            np.testing.assert_allclose(uc, u_prev + np.clip(shifted, lo, hi), atol=1e-12)
        else:
            np.testing.assert_allclose(uc, u, atol=1e-10)
    assert fallbacks >= 5


@needs_cc
def test_rejected_input_leaves_the_state():
    """NaN/inf/huge y or w and an implausible u_applied: MeasurementError, state unchanged."""
    sc, mpc, c = built("paper-limits")
    c.reset()
    for k in range(5):
        c.step(0.1 * k, 1.0)
    before = c.state_bytes()
    bad = [dict(y=np.nan), dict(y=np.inf), dict(w=-np.inf), dict(w=np.nan), dict(y=2e9),
           dict(u_applied=np.nan), dict(u_applied=1e6)]
    for case in bad:
        call = {"y": 0.5, "w": 1.0, "u_applied": None, **case}
        with pytest.raises(MeasurementError, match="state is unchanged"):
            c.step(call["y"], call["w"], u_applied=call["u_applied"])
        assert c.state_bytes() == before, case
    twin = compile(mpc)
    twin.reset()
    for k in range(5):
        twin.step(0.1 * k, 1.0)
    assert c.step(0.5, 1.0) == pytest.approx(twin.step(0.5, 1.0), abs=0)
    before = c.state_bytes()
    for w in (np.ones((3, 2)), np.array([[1.0], [np.nan]]), np.full((40, 1), 1e12)):
        with pytest.raises(MeasurementError):  # a bad preview
            c.step(0.5, w)
        assert c.state_bytes() == before


@needs_cc
def test_float64_arrays_take_the_same_step_and_the_same_checks():
    """MIMO y and w as float64 arrays (the binding's fast route) or as lists: same steps;
    NaN, inf or data beyond the range in either array is refused by the C step with the
    state unchanged; other dtypes and shapes go through the converting route."""
    sc, mpc, c = built("mimo4")
    twin = compile(mpc)
    c.reset()
    twin.reset()
    rng = np.random.default_rng(7)
    for _ in range(30):
        y, w = rng.normal(size=4), rng.normal(size=4)
        assert np.array_equal(c.step(y, w), twin.step(y.tolist(), w.tolist()))
        assert (c.path, c.status) == (twin.path, twin.status)
    before = c.state_bytes()
    ok = np.zeros(4)
    for bad in (np.nan, np.inf, -np.inf, 2e12):
        y, w = ok.copy(), ok.copy()
        y[2] = bad
        with pytest.raises(MeasurementError, match="state is unchanged"):
            c.step(y, ok)
        w[1] = bad
        with pytest.raises(MeasurementError, match="state is unchanged"):
            c.step(ok, w)
        assert c.state_bytes() == before, bad
    for y in (np.zeros(3), np.zeros((4, 1)), np.array(["0"] * 4)):
        with pytest.raises(MeasurementError):
            c.step(y, ok)
        assert c.state_bytes() == before
    y32 = rng.normal(size=4).astype(np.float32)
    assert np.array_equal(c.step(y32, ok), twin.step(y32.astype(float).tolist(), [0.0] * 4))


@needs_cc
def test_hold_and_u_applied_in_lockstep():
    """hold() between steps, and an actuator that saturates below the limits (u_applied)."""
    sc, mpc, c = built("paper-limits")
    out = run("paper-limits", u_applied=lambda u: np.clip(u, -0.8, 2.0))
    assert out.worst <= 1e-10 and not out.disagreements
    mpc.reset()
    c.reset()
    for k in range(60):
        y = np.sin(0.1 * k)
        if k % 7 == 3:
            np.testing.assert_allclose(mpc.hold(y if k % 2 else None),
                                       c.hold(y if k % 2 else None), atol=1e-10)
            assert c.path == "hold"
            continue
        np.testing.assert_allclose(mpc.step(y, 1.5), c.step(y, 1.5), atol=1e-10)
        assert mpc.last.path == c.path


@needs_cc
@pytest.mark.parametrize("u0", [5.0, -4.0])
def test_recovery_from_beyond_the_range(u0):
    """Started beyond u_max (or below u_min): both recover at the rate limit."""
    out = run("paper-limits", u0=u0)
    assert out.paths[0] == ("recovery", "recovery")
    assert out.worst <= 1e-10 and not out.disagreements


@needs_cc
def test_partial_recovery_overactuated():
    """One input beyond its range, the others optimised around it: path recovery, optimal."""
    out = run("overactuated", u0=[1.5, 0.0, 0.0])
    assert out.paths[0] == ("recovery", "recovery")
    assert out.statuses[0] == ("optimal", "optimal")
    assert out.worst <= 1e-10 and not out.disagreements


@needs_cc
@pytest.mark.parametrize("options", [{"explicit_gain": True}, {"fast_path": False},
                                     {"warm_start": False}, {"No": 2}])
def test_options_in_lockstep(options):
    sc = paper(True)
    mpc = sc.controller(**options) if "No" not in options else MPC(
        sc.model, N=10, No=2, Qu=0.1, limits=PAPER_LIMITS)
    c = compile(mpc)
    w, d_in, _ = sc.signals(250)
    out = lockstep(mpc, c, sc.plant, w, 250, d_in=d_in)
    assert out.worst <= 1e-10 and not out.disagreements


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"limits": PAPER_LIMITS, "time_limit": 0.01}, "time_limit"),
])
def test_unsupported_configurations_refused(kwargs, match):
    from ofmpc.codegen import export_c

    mpc = MPC(paper().model, N=10, **kwargs)
    with pytest.raises(ConfigurationError, match=match):
        export_c(mpc, "/nonexistent-never-written")


def test_adaptive_and_other_objects_refused(tmp_path):
    from ofmpc.codegen import export_c

    with pytest.raises(ConfigurationError, match="expected an ofmpc.MPC"):
        export_c(object(), tmp_path)


def test_measured_state_space_model_refused(tmp_path):
    import control

    from ofmpc.codegen import export_c
    from ofmpc.statespace import StateSpaceModel

    sys = control.c2d(control.ss(control.tf([1.0], [1.0, 1.0])), 0.1)
    model = StateSpaceModel.from_control(sys, observer="measured")
    with pytest.raises(ConfigurationError, match="measured"):
        export_c(MPC(model, N=10), tmp_path)


@needs_cc
@pytest.mark.parametrize("limits", [None, PAPER_LIMITS, SOFT])
def test_state_space_observer_in_lockstep(limits):
    """A state-space model with its observer (Kalman gain): xhat updated in C."""
    import control

    from ofmpc.statespace import StateSpaceModel

    plant = control.tf([1.0], [1.0, 2.0, 1.0])
    model = StateSpaceModel.from_control(control.c2d(control.ss(plant), 0.1))
    mpc = MPC(model, N=10, Qu=0.1, limits=limits)
    c = compile(mpc)
    sc = paper(True)
    w, d_in, _ = sc.signals(300)
    noise = 0.01 * np.random.default_rng(3).standard_normal((300, 1))
    for sync in (True, False):
        out = lockstep(mpc, c, sc.plant, w, 300, d_in=d_in, d_out=noise, sync=sync)
        tol = 1e-10 if limits is not SOFT else 1e-9
        assert out.worst <= tol and not out.disagreements, (sync, out.worst)
        assert limits is None or "qp" in {p for p, _ in out.paths}
    from ofmpc.codegen import LockstepMPC

    twin = LockstepMPC(mpc, c)
    twin.reset(y=[0.2], u=[0.4])  # at rest: xhat at the observer's fixed point
    np.testing.assert_allclose(twin.state()["history"], mpc.state()["history"], atol=1e-14)
    for k in range(20):
        if k % 6 == 2:
            twin.hold(None if k % 4 else np.array([0.25]))
        else:
            twin.step(np.array([0.2 + 0.01 * k]), np.array([1.0]))


def test_no_compiler_names_what_to_install(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(CompilerNotFound, match="install gcc"):
        compile(MPC(paper().model, N=5))


def test_bad_arguments(tmp_path):
    from ofmpc.codegen import export_c

    mpc = MPC(paper().model, N=5)
    with pytest.raises(ConfigurationError, match="prefix"):
        export_c(mpc, tmp_path, prefix="9bad")
    with pytest.raises(ConfigurationError, match="real"):
        export_c(mpc, tmp_path, real="long double")
    with pytest.raises(ConfigurationError, match="max_iter"):
        export_c(mpc, tmp_path, max_iter=0)


@needs_cc
def test_smallest_qp_compiles_and_agrees():
    """nz = 1 (a static gain, N = 2, Nu = 1): GCC's bounds analysis once refused it."""
    from ofmpc import ARXModel

    model = ARXModel(A=[[[0.0]]], B=[[[1.0]]])
    mpc = MPC(model, N=2, Nu=1, Qu=1.0, limits=Limits(du_min=-0.3, du_max=0.3))
    c = compile(mpc)
    w = np.repeat([[0.0], [1.0], [-1.0], [0.5]], 10, axis=0)
    out = lockstep(mpc, c, model, w, 40)
    assert out.worst <= 1e-12 and not out.disagreements
    assert {p for p, _ in out.paths} == {"fast", "qp"}


@needs_cc
def test_lockstep_mpc_catches_a_different_controller():
    """The invariants' adapter fails loudly when the generated step is not the Python one."""
    from ofmpc import simulate
    from ofmpc.codegen import LockstepMPC

    sc = paper(True)
    other = MPC(sc.model, N=10, Qu=0.2, limits=PAPER_LIMITS)  # another weight
    twin = LockstepMPC(sc.controller(), compile(other))
    with pytest.raises(AssertionError, match="generated u"):
        simulate(twin, sc.model, 30, reference=1.0)
    same = LockstepMPC(sc.controller(), compile(sc.controller()))
    traj = simulate(same, sc.model, 60, reference=1.0)
    assert same.last.u == pytest.approx(traj.u[-1], abs=0)
    assert set(traj.path) >= {"qp", "fast"}


@needs_cc
@pytest.mark.parametrize(("name", "No"), [("paper-limits", 0), ("paper-soft", 3), ("mimo4", 0),
                                          ("overactuated", 2)])
def test_preview_in_lockstep(name, No):
    """A reference preview (short ones hold their last row, long ones are cut)."""
    from dataclasses import replace

    from ofmpc.codegen._stepper import load_state
    from ofmpc.plants import as_plant

    sc = replace(CASES[name](), No=No)
    mpc = sc.controller()
    c = compile(mpc)
    steps = 150
    w, d_in, _ = sc.signals(steps + 60)
    plant = as_plant(sc.plant, sc.model.dt)
    plant.reset(np.zeros(sc.nu))
    mpc.reset(u=np.zeros(sc.nu))
    worst, paths = 0.0, set()
    for k in range(steps):
        y = plant.output()
        preview = w[k + 1 : k + 1 + (k % 7) * 9 + 1]
        load_state(c, mpc.state())
        u = mpc.step(y, preview)
        uc = c.step(y, preview)
        worst = max(worst, float(np.abs(u - uc).max()))
        assert (mpc.last.path, mpc.last.status) == (c.path, c.status), k
        paths.add(c.path)
        plant.advance(u + d_in[k])
    assert worst <= 1e-10, worst
    assert "qp" in paths


@needs_cc
@pytest.mark.parametrize("T", [[1.0, -0.8], [1.0, -1.2, 0.36]])
@pytest.mark.parametrize("limits", [None, PAPER_LIMITS, SOFT])
def test_noise_filter_in_lockstep(T, limits):
    """The noise filter T (its filtered history updated in C), with and without limits.

    With soft output limits and measurement noise the moves agree to 2.3e-10 (measured;
    the same without T): the exact penalty's weight (1e4) scales the QP's gradient, and
    both QPs are solved exactly only to that rounding.
    """
    sc = paper(True)
    mpc = MPC(sc.model, N=10, Qu=0.1, T=T, limits=limits)
    c = compile(mpc)
    steps = 300
    w, d_in, _ = sc.signals(steps)
    noise = 0.02 * np.random.default_rng(1).standard_normal((steps, 1))
    for sync in (True, False):
        out = lockstep(mpc, c, sc.plant, w, steps, d_in=d_in, d_out=noise, sync=sync)
        tol = 1e-10 if limits is not SOFT else 1e-9
        assert out.worst <= tol and not out.disagreements, (sync, out.worst)
    c.reset(y=[0.3], u=[0.2])  # at rest: the filtered history y / T(1), u / T(1)
    mpc.reset(y=[0.3], u=[0.2])
    from ofmpc.codegen._twin import LockstepMPC

    twin = LockstepMPC(mpc, c)
    twin.reset(y=[0.3], u=[0.2])
    np.testing.assert_array_equal(twin.state()["history"], mpc.state()["history"])
    for k in range(20):
        if k % 5 == 2:
            twin.hold(0.3 + 0.01 * k if k % 2 else None)
        else:
            twin.step(0.3 + 0.01 * k, 1.0)


@needs_cc
@pytest.mark.parametrize("y_hard", [True, (True,)])
def test_hard_output_limits_and_the_ladder_in_lockstep(y_hard):
    """Hard output limits: the configured rung, and the softened one when they cannot hold."""
    from ofmpc.codegen._stepper import load_state
    from ofmpc.plants import as_plant

    sc = paper(True)
    lim = Limits(du_min=-0.5, du_max=0.5, u_min=-1.0, u_max=2.5, y_min=-0.6, y_max=1.6,
                 y_hard=y_hard)
    mpc = MPC(sc.model, N=10, Qu=0.1, limits=lim)
    c = compile(mpc)
    steps = 400
    w, d_in, _ = sc.signals(steps)
    d_out = np.where((np.arange(steps) // 37) % 5 == 3, 0.5, 0.0)[:, None]  # kicks
    plant = as_plant(sc.plant, sc.model.dt)
    plant.reset(np.zeros(1))
    mpc.reset(u=np.zeros(1))
    worst, seen = 0.0, set()
    for k in range(steps):
        y = plant.output() + d_out[k]
        load_state(c, mpc.state())
        u, uc = mpc.step(y, w[k]), c.step(y, w[k])
        info = mpc.last
        assert (info.path, info.status, info.rung) == (c.path, c.status, c.rung), k
        worst = max(worst, float(np.abs(u - uc).max()))
        seen.add((info.path, info.rung))
        plant.advance(u + d_in[k])
    assert worst <= 1e-9, worst
    assert {("qp", "configured"), ("qp", "softened")} <= seen, seen


@needs_cc
@pytest.mark.parametrize("limits", [None, PAPER_LIMITS, SOFT])
def test_positional_form_in_lockstep(limits):
    """The paper's positional baseline (Fig. 2): plan of amplitudes, held after Nu moves."""
    sc = paper(True)
    mpc = MPC(sc.model, N=10, Nu=4, Qu=0.1, form="positional", limits=limits)
    c = compile(mpc)
    w, d_in, _ = sc.signals(300)
    for sync in (True, False):
        out = lockstep(mpc, c, sc.plant, w, 300, d_in=d_in, sync=sync)
        assert out.worst <= 1e-9 and not out.disagreements, (sync, out.worst)
    for u0 in (5.0, -4.0):  # beyond the range: recovery, then the hold and the fallback
        out = lockstep(mpc, c, sc.plant, w, 40, d_in=d_in, u0=u0)
        assert out.worst <= 1e-9 and not out.disagreements
    from ofmpc.codegen import LockstepMPC

    twin = LockstepMPC(mpc, c)
    for k in range(30):  # arrays: MPC.step's array route (floats: see the xfail below)
        if k % 4 == 1:
            twin.hold(None if k % 8 == 1 else np.array([0.1 * k]))
        else:
            twin.step(np.array([0.05 * k]), np.array([1.0]))


def test_positional_scalar_route_equals_the_array_route():
    """Independent of the C: the same positional controller, floats versus arrays."""
    sc = paper(True)
    a = MPC(sc.model, N=10, Nu=4, Qu=0.1, form="positional")
    b = MPC(sc.model, N=10, Nu=4, Qu=0.1, form="positional")
    for k in range(4):
        np.testing.assert_allclose(a.step(0.05 * k, 1.0),
                                   b.step(np.array([0.05 * k]), np.array([1.0])), atol=1e-12)


@needs_cc
def test_positional_fallback_planted_fault():
    """Positional, iteration cap 1: the fallback holds the previous plan's amplitudes."""
    sc = SCENARIOS["mimo4"]()
    mpc = MPC(sc.model, N=15, Nu=5, Qu=0.3, form="positional", limits=sc.limits)
    lim = mpc.problem.limits
    fallbacks = 0
    for uc, _u, u_prev, state, path, _status in _capped_loop(sc, mpc, 80):
        if path == "fallback":
            fallbacks += 1
            plan = state["plan"]
            target = u_prev if plan is None else plan[4:8]
            lo, hi = _first_move_bounds(lim, u_prev)
            np.testing.assert_allclose(uc, u_prev + np.clip(target - u_prev, lo, hi),
                                       atol=1e-12)
    assert fallbacks >= 3


@needs_cc
@pytest.mark.parametrize("real", ["double", "float"])
def test_warning_free_at_every_optimisation_level(tmp_path, real):
    """-std=c99 -Wall -Wextra -Werror -pedantic at -O0/-O1/-O3/-Os, every feature on."""
    import subprocess

    from ofmpc.codegen import CFLAGS, export_c

    sc = paper(True)
    hard = Limits(du_min=-0.5, du_max=0.5, u_min=-1.0, u_max=2.5, y_max=1.6, y_hard=True)
    configs = {
        "plain": MPC(sc.model, N=10),
        "ladder_T": MPC(sc.model, N=10, T=[1.0, -0.8], limits=hard),
        "positional_gain": MPC(sc.model, N=10, Nu=3, form="positional", limits=SOFT,
                               explicit_gain=True, fast_path=False),
        "measured_T": MPC(ARXModel(a=[-1.5, 0.6], b=[0.1, 0.05], bv=[0.0, 0.2, 0.1], dt=1.0,
                                   T=[1.0, -0.8]), N=10, limits=hard),
    }
    flags = [f for f in CFLAGS if not f.startswith("-O")]
    for name, mpc in configs.items():
        _, c_file = export_c(mpc, tmp_path / name, real=real)
        for opt in ("-O0", "-O1", "-O3", "-Os"):
            done = subprocess.run([find_compiler(), *flags, opt, "-c", "-o",
                                   str(tmp_path / name / "x.o"), str(c_file)],
                                  capture_output=True, text=True, check=False)
            assert done.returncode == 0, (name, opt, done.stderr[:2000])


def _run_main(directory):
    """Build ``main.c`` with the generated ``ctl.c`` in ``directory``, run it: its lines."""
    import subprocess

    from ofmpc.codegen import CFLAGS

    exe = directory / "main"
    done = subprocess.run([find_compiler(), *CFLAGS, "-o", str(exe), str(directory / "main.c"),
                           str(directory / "ctl.c"), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return subprocess.run([str(exe)], capture_output=True, text=True,
                          check=True).stdout.splitlines()


@needs_cc
def test_a_plain_c_program_uses_the_pair(tmp_path):
    """The pair on its own: a C main (no Python) steps it and prints what Python computes."""
    from ofmpc.codegen import export_c

    mpc = paper(True).controller()
    export_c(mpc, tmp_path, prefix="ctl")
    (tmp_path / "main.c").write_text(r"""
#include <stdio.h>
#include "ctl.h"
int main(void)
{
    ctl_state s;  /* static memory only: no allocation anywhere */
    double u0[1] = {0.0}, y[1], w[1] = {1.0}, u[1], bad[1] = {0.0};
    ctl_init(&s, 0, u0);
    for (int k = 0; k < 40; k++) {
        y[0] = 0.03 * k;
        int status = ctl_step(&s, y, w, u);
        printf("%.17g %d %d\n", u[0], s.path, status);
    }
    bad[0] = bad[0] / bad[0];  /* NaN */
    printf("%d %ld\n", ctl_step(&s, bad, w, u), s.k);
    return 0;
}
""")
    lines = _run_main(tmp_path)
    paths = {0: "unconstrained", 1: "fast", 2: "qp"}
    assert {int(line.split()[1]) for line in lines[:40]} == {1, 2}  # fast and QP steps
    for k, line in enumerate(lines[:40]):
        u, path, status = line.split()
        assert float(u) == pytest.approx(float(mpc.step(np.array([0.03 * k]), 1.0)[0]),
                                         abs=1e-10)
        assert paths[int(path)] == mpc.last.path and int(status) == 0
    assert lines[40] == "-1 40"  # REJECTED, the step counter unchanged


# -- move blocking -----------------------------------------------------------------------------
@needs_cc
@pytest.mark.parametrize("form", ["incremental", "positional"])
@pytest.mark.parametrize("Nu", [[1, 1, 2, 4, 8], [3, 2, 5], [2, 2, 2]])
def test_move_blocking_in_lockstep(form, Nu):
    """Blocked horizons (first block of one sample or more): the same moves (1e-9), paths
    and statuses as Python from the same state, holds included; from beyond the range
    (recovery) too."""
    from ofmpc.codegen import LockstepMPC

    mpc = MPC(paper().model, N=16, Nu=Nu, Qu=0.1, form=form, limits=PAPER_LIMITS)
    assert max(mpc.predictor.blocks[:-1]) > 1
    c = compile(mpc)
    twin = LockstepMPC(mpc, c)
    rng = np.random.default_rng(0)
    paths = set()
    for k in range(200):
        y = 1.2 * np.sin(0.05 * k) + 0.1 * rng.normal()
        if k % 17 == 5:
            twin.hold(y)
        else:
            twin.step(float(y), 1.5 * float(np.sign(np.sin(0.02 * k))))
        paths.add(twin.last.path)
    assert {"qp", "hold"} <= paths
    w = np.ones((60, 1))
    for u0 in (5.0, -4.0):  # beyond the range: recovery, then back
        out = lockstep(mpc, c, paper().plant, w, 60, u0=u0)
        assert out.worst <= 1e-9 and not out.disagreements
        assert ("recovery", "recovery") in out.paths


@needs_cc
@pytest.mark.parametrize("form", ["incremental", "positional"])
def test_blocked_fallback_is_the_plan_shifted_by_one_block(form):
    """Iteration cap 2 (a planted fault): a capped step applies ofmpc.blocking.shift of the
    previous plan (the Python controller's, loaded each step), first move clipped; the
    first step, without a plan, a zero move (a held amplitude); other steps are Python's."""
    from ofmpc import blocking
    from ofmpc.codegen._stepper import load_state

    Nu = [3, 2, 5]
    mpc = MPC(paper().model, N=16, Nu=Nu, Qu=0.1, form=form, limits=PAPER_LIMITS)
    c = compile(mpc, max_iter=2)
    lim, blocks = mpc.problem.limits, mpc.predictor.blocks
    seen = {"fallback": 0, "other": 0}
    for k in range(200):
        y, w = 1.2 * np.sin(0.05 * k), 1.5 * float(np.sign(np.sin(0.02 * k)))
        state = mpc.state()
        load_state(c, state)
        uc = c.step(float(y), w)
        up = state["history"][mpc.predictor.input_slice]
        u = mpc.step(float(y), w)
        if c.path != "fallback":
            seen["other"] += 1
            np.testing.assert_allclose(uc, u, atol=1e-9)
            continue
        seen["fallback"] += 1
        plan = state["plan"]
        if plan is None:
            v = np.zeros(len(Nu)) if form == "incremental" else np.tile(up, len(Nu))
        else:
            v = blocking.shift(plan, blocks, 1, form)
        du = v[:1] if form == "incremental" else v[:1] - up
        lo, hi = _first_move_bounds(lim, up)
        np.testing.assert_allclose(uc, up + np.clip(du, lo, hi), atol=1e-12)
    assert seen["fallback"] >= 100, seen


# -- measured disturbances (v, v_preview) ----------------------------------------------------
def _measured_models():
    rng = np.random.default_rng(7)
    A = [np.diag([-0.9, -0.6]), np.diag([0.2, 0.05])]
    B = [rng.standard_normal((2, 2)) for _ in range(2)]
    Bv = [np.zeros((2, 2)), rng.standard_normal((2, 2)), rng.standard_normal((2, 2))]
    siso = {"a": [-1.5, 0.6], "b": [0.1, 0.05], "bv": [0.0, 0.2, 0.1], "dt": 1.0}
    return {"siso": ARXModel(**siso), "siso_T": ARXModel(**siso, T=[1.0, -1.2, 0.4]),
            "mimo": ARXModel(A=A, B=B, Bv=Bv, dt=1.0),
            "mimo_T": ARXModel(A=A, B=B, Bv=Bv, dt=1.0, T=[1.0, -0.8])}


MEASURED = _measured_models()
LIMITS_V = Limits(du_min=-0.3, du_max=0.3, u_min=-1.0, u_max=1.0)


_TUNINGS_V = {
    "free": {"N": 10}, "limits": {"N": 10, "limits": LIMITS_V},
    "soft-y": {"N": 12, "Nu": 3, "No": 2, "limits": Limits(
        du_min=-0.3, du_max=0.3, u_min=-1.0, u_max=1.0, y_min=-2.0, y_max=2.0)},
    "positional": {"N": 8, "form": "positional", "limits": LIMITS_V}, "N1": {"N": 1}}


@needs_cc
@pytest.mark.parametrize(("name", "kwargs"), [  # (the noise filter: incremental form only)
    pytest.param(m, kw, id=f"{m}-{t}") for m in MEASURED for t, kw in _TUNINGS_V.items()
    if not (t == "positional" and m.endswith("_T"))])
def test_measured_disturbances_in_lockstep(name, kwargs):
    """v, v_preview (short, long, empty), a reference preview and hold(v) in any order,
    from an unprimed start: every move equal to Python's from the same state (LockstepMPC:
    1e-9), the same path and status; the v slots of the C history equal, bit for bit,
    those of a Python controller given the same calls (they depend on v alone)."""
    from ofmpc.codegen import LockstepMPC

    model = MEASURED[name]
    mpc, ref = MPC(model, Qu=0.1, **kwargs), MPC(model, Qu=0.1, **kwargs)
    twin = LockstepMPC(mpc, compile(mpc))
    ny, nd, vo = model.ny, model.nd, mpc.predictor._vo
    rng = np.random.default_rng(3)
    seen = set()
    for k in range(120):
        y, w, r = rng.normal(size=ny), rng.normal(size=ny), int(rng.integers(0, 7))
        v = rng.normal(size=nd)
        fut = rng.normal(size=(int(rng.integers(0, 16)), nd))
        seen.add(r)
        calls = [("step", (y, w), {}), ("step", (y, w), {"v": v}),
                 ("step", (y, w), {"v": v, "v_preview": fut}),
                 ("step", (y, w), {"v_preview": fut}),  # v held, a preview
                 ("step", (y, rng.normal(size=(int(rng.integers(1, 14)), ny))),
                  {"v": v, "v_preview": fut}),
                 ("hold", (y if k % 2 else None,), {"v": v}), ("hold", (None,), {})]
        verb, args, kw = calls[r]
        getattr(twin, verb)(*args, **kw)
        getattr(ref, verb)(*args, **kw)
        np.testing.assert_array_equal(twin.state()["history"][vo:], ref.state()["history"][vo:])
    assert seen == set(range(7))
    assert np.abs(twin.state()["history"][vo:]).max() > 0


@needs_cc
def test_bad_measured_disturbances_are_refused_with_the_state_unchanged():
    """NaN/inf/huge v or v_preview (any row, those beyond N too), a wrong shape, or v for a
    model without measured disturbances: MeasurementError as MPC.step, state unchanged."""
    mpc = MPC(MEASURED["mimo"], N=6, Qu=0.1, limits=LIMITS_V)
    c = compile(mpc)
    c.reset()
    for k in range(5):
        c.step(np.full(2, 0.1 * k), np.ones(2), v=np.full(2, 0.05 * k))
    before = c.state_bytes()
    far = np.zeros((20, 2))
    far[15, 1] = np.nan  # beyond N - 1 = 5: never read, still refused (as MPC.step)
    bad = [dict(v=[np.nan, 0.0]), dict(v=[0.0, np.inf]), dict(v=[1e200, 0.0]), dict(v=[0.0]),
           dict(v="a"), dict(v_preview=np.full((3, 2), np.inf)), dict(v_preview=far),
           dict(v_preview=np.zeros((2, 3))), dict(v=[0.0, 0.0], v_preview=np.zeros(4))]
    for case in bad:
        with pytest.raises(MeasurementError):
            mpc.step(np.zeros(2), np.ones(2), **case)
        with pytest.raises(MeasurementError):
            c.step(np.zeros(2), np.ones(2), **case)
        assert c.state_bytes() == before, case
    with pytest.raises(MeasurementError):
        c.hold(v=[np.nan, 0.0])
    assert c.state_bytes() == before
    plain = compile(paper(True).controller())
    for case in (dict(v=0.1), dict(v_preview=[0.1, 0.2])):
        with pytest.raises(MeasurementError, match="no measured disturbances"):
            plain.step(0.1, 1.0, **case)
    with pytest.raises(MeasurementError, match="no measured disturbances"):
        plain.hold(v=0.1)


@needs_cc
def test_v_beyond_the_data_range_is_refused_as_mpc_step_refuses_it():
    """The generated step holds v and the preview rows it reads to DATA_RANGE as MPC.step
    does (refused, state unchanged); a row beyond N - 1 is not read by either; the hold,
    which builds no plan, takes what MPC.hold takes."""
    mpc = MPC(MEASURED["mimo"], N=6, Qu=0.1, limits=LIMITS_V, data_range=1e6)
    c = compile(mpc)
    c.reset()
    for k in range(4):
        vk = np.full(2, 0.05 * k)
        np.testing.assert_allclose(c.step(np.full(2, 0.1 * k), np.ones(2), v=vk),
                                   mpc.step(np.full(2, 0.1 * k), np.ones(2), v=vk), atol=1e-10)
    before = c.state_bytes()
    read, far = np.zeros((10, 2)), np.zeros((10, 2))
    read[4, 1] = 2e6  # row N - 2: read by the plan
    far[5, 0] = 2e6  # row N - 1: never read
    for case in (dict(v=[2e6, 0.0]), dict(v=[0.0, -2e6]), dict(v=[0.0, 0.0], v_preview=read)):
        with pytest.raises(MeasurementError, match="data range"):
            mpc.step(np.zeros(2), np.ones(2), **case)
        with pytest.raises(MeasurementError, match="data range"):
            c.step(np.zeros(2), np.ones(2), **case)
        assert c.state_bytes() == before, case
    np.testing.assert_allclose(c.step(np.zeros(2), np.ones(2), v=[1e6, 0.0], v_preview=far),
                               mpc.step(np.zeros(2), np.ones(2), v=[1e6, 0.0], v_preview=far),
                               atol=1e-10 * 1e6)
    np.testing.assert_allclose(c.hold(v=[2e6, 0.0]), mpc.hold(v=[2e6, 0.0]), atol=1e-10)


@needs_cc
def test_a_plain_c_program_feeds_v(tmp_path):
    """The C API on its own: PREFIX_step_measured with v and a short preview, as Python;
    both w and wp, or neither, and a negative row count are REJECTED."""
    from ofmpc.codegen import export_c

    mpc = MPC(MEASURED["siso"], N=10, Qu=0.1, limits=LIMITS_V)
    export_c(mpc, tmp_path, prefix="ctl")
    (tmp_path / "main.c").write_text(r"""
#include <stdio.h>
#include "ctl.h"
int main(void)
{
    ctl_state s;
    double y[1], w[1] = {1.0}, v[1], vp[2], u[1];
    ctl_init(&s, 0, 0);
    for (int k = 0; k < 30; k++) {
        y[0] = 0.03 * k; v[0] = 0.1 * (k % 7); vp[0] = v[0] + 0.2; vp[1] = v[0] - 0.1;
        int status = ctl_step_measured(&s, y, w, 0, v, vp, 2, 0, u);
        printf("%.17g %d\n", u[0], status);
    }
    printf("%d %d %d %ld\n", ctl_step_measured(&s, y, w, w, v, 0, 0, 0, u),
           ctl_step_measured(&s, y, 0, 0, v, 0, 0, 0, u),
           ctl_step_measured(&s, y, w, 0, v, vp, -1, 0, u), s.k);
    return 0;
}
""")
    lines = _run_main(tmp_path)
    for k, line in enumerate(lines[:30]):
        u, status = line.split()
        vk = 0.1 * (k % 7)
        expect = mpc.step(0.03 * k, 1.0, v=vk, v_preview=[vk + 0.2, vk - 0.1])
        assert float(u) == pytest.approx(float(expect[0]), abs=1e-10) and int(status) == 0
    assert lines[30] == "-1 -1 -1 30"


@needs_cc
def test_a_polish_that_fails_the_check_is_not_applied(monkeypatch):
    """finish() keeps the polished pair only when it verifies: with a planted fault that
    moves the polished point off (x[0] += 0.1), every QP step falls back on the dual
    method's own pair, so the moves are still Python's; with the revert disabled too, the
    planted fault shows (a control: the fault does reach the plan)."""
    from ofmpc.codegen import _emit

    polish_end = "    for (int k = 0; k < NZ; k++) x[k] += dot4(&JA(k, 0), e, NZ);\n"
    assert polish_end in _emit.QP
    faulty = _emit.QP.replace(polish_end, polish_end + "    x[0] += (real)0.1;\n")
    sc = SCENARIOS["paper-limits"]()
    w = sc.signals(200)[0]
    monkeypatch.setattr(_emit, "QP", faulty)
    mpc = sc.controller()
    out = lockstep(mpc, compile(mpc), sc.plant, w, 200)
    assert ("qp", "qp") in out.paths
    assert out.worst <= 1e-10 and not out.disagreements
    keep = "    if (verify(s, iq) == @PU@_OPTIMAL) return @PU@_OPTIMAL;\n"
    assert keep in faulty
    monkeypatch.setattr(_emit, "QP", faulty.replace(keep, "    return verify(s, iq);\n"))
    out = lockstep(mpc, compile(mpc), sc.plant, w, 200)
    assert out.worst > 1e-3 or out.disagreements
