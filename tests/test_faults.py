"""Run-time faults: rejected input leaves the state exactly as it was, hold(), the time
budget, saved state, fuzzing of step(), and injected solver failures on every backend."""

from __future__ import annotations

import json
import math
import os
import pickle
import time
import warnings

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ofmpc import MPC, ARXModel, Limits, StateSpaceModel
from ofmpc.exceptions import ConfigurationError, InvalidOptionError, MeasurementError
from ofmpc.solvers import Backend, Status, available_backends, default_qp_backend, get_backend

from .conftest import random_stable_arx

PAPER = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
QP = default_qp_backend()
needs_qp = pytest.mark.skipif(QP is None, reason="needs a QP backend (none installed)")


def mimo_model() -> ARXModel:
    return random_stable_arx(np.random.default_rng(3), 2, 2, 3, radius=0.8)


def ss_model() -> StateSpaceModel:
    """1 / (s + 1)^2 at 0.1 s in state space, with the default (Kalman) observer."""
    Ac, Bc = np.array([[-2.0, -1.0], [1.0, 0.0]]), np.array([[1.0], [0.0]])
    E = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * 0.1)  # zero-order hold
    return StateSpaceModel(E[:2, :2], E[:2, 2:], np.array([[0.0, 1.0]]), dt=0.1)


def paper_limits() -> Limits:
    return Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.3)


#: Controllers under test, by name: a factory each (limits ones need a QP backend).
CONTROLLERS = {
    "siso": lambda: MPC(PAPER, N=10),
    "siso-preview-positional": lambda: MPC(PAPER, N=8, Nu=3, No=1, form="positional"),
    "mimo": lambda: MPC(mimo_model(), N=12, Nu=4, Qu=0.3),
    "siso-limits": lambda: MPC(PAPER, N=10, limits=paper_limits()),
    "mimo-limits": lambda: MPC(
        mimo_model(),
        N=12,
        Nu=4,
        Qu=0.3,
        limits=Limits(du_min=-0.2, du_max=0.2, u_min=-1.0, u_max=1.0, y_min=-1.5, y_max=1.5),
    ),
    "state-space-limits": lambda: MPC(ss_model(), N=10, limits=paper_limits()),
}


def controller_param(name):
    marks = [needs_qp] if "limits" in name else []
    return pytest.param(name, marks=marks)


ALL = [controller_param(n) for n in CONTROLLERS]
ARX = [controller_param(n) for n in CONTROLLERS if not n.startswith("state-space")]


def drive(mpc: MPC, steps: int, seed: int = 0) -> None:
    """A few valid steps on a simple loop so that history, plan and limits are non-trivial."""
    rng = np.random.default_rng(seed)
    for k in range(steps):
        y = 0.3 * np.sin(0.4 * k) + 0.05 * rng.normal(size=mpc.ny)
        mpc.step(y, np.full(mpc.ny, 1.0 if k < steps // 2 else -0.5))


def assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key])
        else:
            assert a[key] == b[key], key


def valid_signal(mpc: MPC, k: int):
    y = np.full(mpc.ny, 0.2 + 0.01 * k)
    w = np.linspace(0.5, 1.0, mpc.ny)
    return y, w


# -- rejected input -----------------------------------------------------------------------
def bad_inputs(ny: int, nu: int):
    """(label, y, w, u_applied, argument named in the message)."""
    good_y, good_w = np.zeros(ny), np.ones(ny)
    return [
        ("y NaN", np.full(ny, np.nan), good_w, None, "y"),
        ("y inf", np.full(ny, -np.inf), good_w, None, "y"),
        ("y 1e308", np.full(ny, 1e308), good_w, None, "y"),
        ("y int 10**400", 10**400 if ny == 1 else [10**400] * ny, good_w, None, "y"),
        ("y too long", np.zeros(ny + 1), good_w, None, "y"),
        ("y 2-D", np.zeros((ny, 1)) if ny > 1 else np.zeros((1, 2)), good_w, None, "y"),
        ("y complex", np.zeros(ny, dtype=complex), good_w, None, "y"),
        ("y bool", np.zeros(ny, dtype=bool), good_w, None, "y"),
        ("y str", ["0.1"] * ny, good_w, None, "y"),
        ("y None", None, good_w, None, "y"),
        ("y ragged", [[0.0], [0.0, 1.0]], good_w, None, "y"),
        ("w NaN", good_y, np.full(ny, np.nan), None, "w"),
        (
            "w inf preview",
            good_y,
            np.vstack([np.ones((3, ny)), np.full((1, ny), np.inf)]),
            None,
            "w",
        ),
        ("w 1e200", good_y, 1e200, None, "w"),
        ("w wrong width", good_y, np.ones((4, ny + 1)), None, "w"),
        ("w empty preview", good_y, np.ones((0, ny)), None, "w"),
        ("w 3-D", good_y, np.ones((2, ny, 1, 1)), None, "w"),
        ("w str", good_y, "one", None, "w"),
        ("w complex", good_y, 1.0 + 0.5j, None, "w"),
        ("u_applied NaN", good_y, good_w, np.full(nu, np.nan), "u_applied"),
        ("u_applied wrong size", good_y, good_w, np.zeros(nu + 1), "u_applied"),
        ("u_applied 1e300", good_y, good_w, np.full(nu, 1e300), "u_applied"),
        ("u_applied bool", good_y, good_w, True if nu == 1 else [True] * nu, "u_applied"),
    ]


@pytest.mark.parametrize("name", ALL)
def test_rejected_step_leaves_state_exactly_unchanged(name):
    mpc, twin = CONTROLLERS[name](), CONTROLLERS[name]()
    drive(mpc, 12)
    drive(twin, 12)
    for k, (label, y, w, ua, arg) in enumerate(bad_inputs(mpc.ny, mpc.nu)):
        before, last = mpc.state(), mpc.last
        with pytest.raises(MeasurementError, match=rf"^{arg}: ") as info:
            mpc.step(y, w, u_applied=ua)
        assert isinstance(info.value, ValueError), label
        assert_same_state(before, mpc.state())
        assert mpc.last is last, label  # last still describes the last accepted step
        ys, ws = valid_signal(mpc, k)
        np.testing.assert_array_equal(mpc.step(ys, ws), twin.step(ys, ws), err_msg=label)
        np.testing.assert_array_equal(mpc.last.z, twin.last.z, err_msg=label)


def test_data_that_overflow_the_plan_are_rejected():
    # a gain of ~1e6 from y to du: y = 1e150 is in range, but its plan overflows
    tiny = ARXModel(a=[-0.5], b=[1e-6])
    wide = {"data_range": 1e150}  # the default range (1e9) would refuse y = 1e150 first
    mpc, twin = MPC(tiny, N=5, Qu=1e-6, **wide), MPC(tiny, N=5, Qu=1e-6, **wide)
    mpc.step(0.1, 0.0)
    twin.step(0.1, 0.0)
    before = mpc.state()
    with (
        warnings.catch_warnings(),  # numpy's overflow warning, before the rejection
        pytest.raises(MeasurementError, match="the step's data make the plan non-finite"),
    ):
        warnings.simplefilter("ignore", RuntimeWarning)
        mpc.step(1e150, 0.0)
    assert_same_state(before, mpc.state())
    np.testing.assert_array_equal(mpc.step(0.2, 1.0), twin.step(0.2, 1.0))


@pytest.mark.parametrize("bad", [-1.0, 0.0, "fast", True, float("nan")])
def test_bad_time_limit_at_step_is_rejected_before_anything_changes(bad):
    mpc = MPC(PAPER, N=10)
    drive(mpc, 5)
    before = mpc.state()
    with pytest.raises(InvalidOptionError, match="^time_limit: expected None or a positive"):
        mpc.step(0.1, 1.0, time_limit=bad)
    assert_same_state(before, mpc.state())


def test_time_limit_infinite_means_none():
    a, b = MPC(PAPER, N=10, time_limit=math.inf), MPC(PAPER, N=10)
    assert a.options["time_limit"] is None
    # the general route (back substitution) against the scalar route (first-row gain)
    np.testing.assert_allclose(a.step(0.1, 1.0, time_limit=math.inf), b.step(0.1, 1.0),
                               rtol=1e-14, atol=0)
    assert a.last.path == b.last.path == "unconstrained"


# -- hold -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ARX)  # reads the ARX history layout
def test_hold_reapplies_the_last_move_and_shifts_both_histories(name):
    mpc = CONTROLLERS[name]()
    drive(mpc, 10)
    pred, ny, nu = mpc.predictor, mpc.ny, mpc.nu
    h0 = mpc.state()["history"]
    y_hist0, u_hist0 = pred.split_history(h0)
    y_new = np.full(ny, 0.42)
    u = mpc.hold(y_new)
    np.testing.assert_array_equal(u, u_hist0[0])  # the last applied input, again
    y_hist, u_hist = pred.split_history(mpc.state()["history"])
    np.testing.assert_array_equal(y_hist[0], y_new)
    np.testing.assert_array_equal(y_hist[1:], y_hist0[:-1])
    np.testing.assert_array_equal(u_hist[0], u_hist0[0])  # u_k = u_{k-1}
    np.testing.assert_array_equal(u_hist[1:], u_hist0[:-1])
    info = mpc.last
    assert info.path == "hold" and info.k == 10 and mpc.k == 11
    np.testing.assert_array_equal(info.du, np.zeros(nu))
    # its record describes the held step: h_k (y_k in, u_k not yet), and y_pred of holding
    np.testing.assert_array_equal(info.history[:ny], y_new)
    np.testing.assert_array_equal(info.history[pred.input_slice], u_hist0[0])
    np.testing.assert_allclose(info.y_pred, pred.predict(info.history, info.z[: mpc.problem.nv]))
    # without a measurement the last one is assumed unchanged
    mpc.hold()
    y_hist2, _ = pred.split_history(mpc.state()["history"])
    np.testing.assert_array_equal(y_hist2[0], y_new)
    np.testing.assert_array_equal(y_hist2[1], y_new)


def test_hold_rejects_bad_y_and_keeps_state():
    mpc = MPC(PAPER, N=10)
    drive(mpc, 4)
    before = mpc.state()
    with pytest.raises(MeasurementError, match="^y: "):
        mpc.hold(np.nan)
    assert_same_state(before, mpc.state())


def test_hold_before_the_first_step_is_bumpless():
    # hold(y) on a fresh controller starts at rest from y, as step() would
    mpc, twin = MPC(PAPER, N=10), MPC(PAPER, N=10)
    mpc.hold(0.7)
    twin.reset(y=[0.7])
    np.testing.assert_array_equal(mpc.step(0.7, 1.0), twin.step(0.7, 1.0))
    # hold() without y keeps it unprimed: the first measurement still fills the history
    mpc, fresh = MPC(PAPER, N=10), MPC(PAPER, N=10)
    mpc.hold()
    assert mpc.state()["primed"] is False
    np.testing.assert_array_equal(mpc.step(0.7, 1.0), fresh.step(0.7, 1.0))


@pytest.mark.parametrize("name", ALL)
def test_bookkeeping_through_steps_holds_and_rejections(name):
    """sum of du == u_k - u_0 (eq. (32)) whatever mix of steps, holds and rejected calls."""
    mpc = CONTROLLERS[name]()
    rng = np.random.default_rng(11)
    u0 = mpc.u_prev
    total = np.zeros(mpc.nu)
    for k in range(300):
        y = rng.normal(size=mpc.ny)
        r = rng.random()
        if r < 0.1:
            u = mpc.hold(y if r < 0.05 else None)
        elif r < 0.2:
            with pytest.raises(MeasurementError):
                mpc.step(np.nan, 1.0)
            continue
        else:
            u = mpc.step(y, rng.normal(size=mpc.ny))
        total += mpc.last.du
        np.testing.assert_array_equal(u, mpc.u_prev)
        np.testing.assert_allclose(u - u0, total, rtol=0, atol=1e-12 * (1 + k))


# -- saved state -------------------------------------------------------------------------
PLAIN = (np.ndarray, bool, int, str, tuple, type(None))


@pytest.mark.parametrize("name", ALL)
def test_state_is_plain_picklable_and_restarts_without_a_bump(name):
    original = CONTROLLERS[name]()
    drive(original, 25)
    saved = original.state()
    assert all(isinstance(v, PLAIN) for v in saved.values()), saved
    # a new process: a fresh controller of the same configuration, the state unpickled
    restarted = CONTROLLERS[name]()
    restarted.restore(pickle.loads(pickle.dumps(saved)))
    assert_same_state(saved, restarted.state())
    exact = "limits" not in name  # a QP solver's own warm data are not part of the state
    for k in range(30):
        y, w = valid_signal(original, k)
        w = w * (1.0 if k < 15 else -2.0)  # a reference step: limits become active
        u1, u2 = original.step(y, w), restarted.step(y, w)
        assert original.last.path == restarted.last.path
        if exact:
            np.testing.assert_array_equal(u1, u2)
        else:
            np.testing.assert_allclose(u1, u2, rtol=0, atol=1e-7)
        restarted.restore(original.state())  # stay in lockstep on the QP paths
    assert restarted.k == original.k


def test_state_survives_json():
    """Plain values: a state written as JSON (lists) restores the same."""
    a = MPC(PAPER, N=10)
    drive(a, 9)
    saved = a.state()
    text = json.dumps({k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in saved.items()})
    b = MPC(PAPER, N=10)
    b.restore(json.loads(text))
    np.testing.assert_array_equal(a.step(0.3, 1.0), b.step(0.3, 1.0))


@pytest.mark.parametrize(
    "change, pattern",
    [
        (lambda s: s.pop("primed"), r"^state: expected a dict from MPC.state\(\)"),
        (lambda s: s.update(history=s["history"][:-1]), r"another configuration"),
        (lambda s: s.update(form="positional"), r"form 'positional'.*expected form 'incremental'"),
        (lambda s: s.update(shape=(1, 2)), r"another configuration"),
        (
            lambda s: s.update(history=np.full_like(s["history"], np.nan)),
            r"^state\['history'\]: expected finite values",
        ),
        (lambda s: s.update(plan=np.ones(3)), r"^state\['plan'\]: expected shape \(10,\)"),
        (lambda s: s.update(plan=np.full(10, np.inf)), r"^state\['plan'\]: expected finite"),
        (
            lambda s: s.update(history=s["history"].astype(complex)),
            r"^state\['history'\]: expected real numbers",
        ),
        (lambda s: s.update(k=-1), r"^state\['k'\]: expected an integer >= 0, found -1"),
        (lambda s: s.update(primed="yes"), r"^state\['primed'\]: expected a bool"),
    ],
)
def test_a_bad_state_is_rejected_and_changes_nothing(change, pattern):
    source = MPC(PAPER, N=10)
    drive(source, 6)
    bad = source.state()
    change(bad)
    target = MPC(PAPER, N=10)
    drive(target, 3, seed=1)
    before = target.state()
    with pytest.raises(ConfigurationError, match=pattern):
        target.restore(bad)
    assert_same_state(before, target.state())


def test_state_of_a_positional_controller_is_refused_by_an_incremental_one():
    pos = MPC(PAPER, N=10, form="positional")
    with pytest.raises(ConfigurationError, match="another configuration"):
        MPC(PAPER, N=10).restore(pos.state())


# -- fuzzing step() ---------------------------------------------------------------------
SPECIAL = [np.nan, np.inf, -np.inf, 1e308, -1e308, 1e151, 1e150, -1e150, 0.0, -0.0, 5e-324]
floats = st.one_of(st.sampled_from(SPECIAL), st.floats(-10, 10))
DTYPES = ["float64", "float32", "int64", "int8", "uint8", "bool", "complex128", "object", "<U4"]


@st.composite
def arrays(draw):
    dtype = draw(st.sampled_from(DTYPES))
    shape = draw(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4))
    values = draw(st.lists(floats, min_size=1, max_size=1))[0]
    arr = np.full(shape, values if dtype not in ("bool", "<U4") else 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if dtype in ("int64", "int8", "uint8"):
            arr = np.nan_to_num(np.clip(arr, -100, 100)).astype(dtype)
        elif dtype == "object":
            arr = arr.astype(object)
        else:
            arr = arr.astype(dtype)
    return arr


odd = st.one_of(
    floats,
    st.integers(min_value=-(10**400), max_value=10**400),
    st.booleans(),
    st.complex_numbers(max_magnitude=10),
    st.text(max_size=3),
    st.none(),
    st.lists(floats, max_size=5),
    st.lists(st.lists(floats, max_size=3), max_size=3),  # ragged too
    st.lists(st.one_of(floats, st.text(max_size=1), st.none()), max_size=3),
    arrays(),
)

#: One action: which argument carries the odd value (or none: a valid step), and it.
action = st.tuples(st.sampled_from(["y", "w", "u_applied", "valid"]), odd)


def fuzz(name: str, actions) -> None:
    mpc, twin = CONTROLLERS[name](), CONTROLLERS[name]()
    drive(mpc, 6)
    drive(twin, 6)
    for k, (where, value) in enumerate(actions):
        y, w = valid_signal(mpc, k)
        kwargs = {"y": y, "w": w, "u_applied": None}
        if where != "valid":
            kwargs[where] = value
        before = mpc.state()
        try:
            u = mpc.step(**kwargs)
        except MeasurementError:
            assert_same_state(before, mpc.state())
            continue  # the twin never sees it
        assert np.all(np.isfinite(u)) and u.shape == (mpc.nu,)
        np.testing.assert_array_equal(u, twin.step(**kwargs))  # an accepted input: same move
    y, w = valid_signal(mpc, 99)
    np.testing.assert_array_equal(mpc.step(y, w), twin.step(y, w))
    np.testing.assert_array_equal(mpc.last.z, twin.last.z)


FUZZ_SETTINGS = settings(
    max_examples=int(os.environ.get("OFMPC_FUZZ_EXAMPLES", "150")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


@pytest.mark.parametrize("name", ALL)
@FUZZ_SETTINGS
@given(actions=st.lists(action, min_size=1, max_size=6))
def test_fuzz_step_only_documented_errors_and_no_trace(name, actions):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and no warning either, accepted or rejected
        fuzz(name, actions)


# -- injected solver failures, on every backend --------------------------------------------
QP_BACKENDS = [
    "daqp",
    "osqp",
    "proxsuite",
    "clarabel",
    "qpsolvers:daqp",
    "qpsolvers:osqp",
    "qpsolvers:proxqp",
    "qpsolvers:clarabel",
]
S = Status
#: The documented status of each injection (the backends' module docstrings): infeasible,
#: iteration limit, time limit (None: the backend has no time limit and ignores it).
#: INFEASIBLE only with a certificate the solver layer checked: DAQP gives none
#: (INACCURATE, "unverified").
EXPECTED = {
    "daqp": ({S.INACCURATE}, {S.ITERATION_LIMIT}, {S.TIME_LIMIT}),
    "osqp": ({S.INFEASIBLE}, {S.ITERATION_LIMIT}, {S.TIME_LIMIT}),
    "clarabel": ({S.INFEASIBLE}, {S.ITERATION_LIMIT}, {S.TIME_LIMIT}),
    # an unverified PRIMAL_INFEASIBLE is INACCURATE; contradictory limits usually run to
    # the iteration limit instead
    "proxsuite": ({S.ITERATION_LIMIT, S.INACCURATE}, {S.ITERATION_LIMIT}, None),
    # qpsolvers only says found / not found
    "qpsolvers": ({S.ERROR}, {S.ERROR}, None),
}
#: Each backend's own name for an iteration limit of one.
ONE_ITERATION = {"qpsolvers:daqp": {"iter_limit": 1}}
#: ProxQP has no time limit: on contradictory limits its default max_iter = 10000 ran
#: 13 s here (a hang, in a control loop); the injection test caps it.
INFEASIBLE_OPTIONS = {"proxsuite": {"max_iter": 300}}


def expected(name: str):
    return EXPECTED["qpsolvers" if name.startswith("qpsolvers:") else name]


def installed(name: str) -> bool:
    return name in available_backends(include_qpsolvers=True)


BACKENDS = [
    pytest.param(b, marks=pytest.mark.skipif(not installed(b), reason=f"{b} not installed"))
    for b in QP_BACKENDS
]


class Injecting(Backend):
    """A real backend with faults injected through the real solver, on demand.

    ``inject("infeasible")``: the next solve gets contradictory (each one consistent)
    bounds -- the first move's box is moved above its amplitude row -- and the real
    solver must notice.  ``inject("iteration_limit")``: the next solve is done by a fresh
    instance of the same solver limited to one iteration.  Otherwise every call goes to
    the real solver unchanged.  ``injected`` lists the statuses the injections returned.
    """

    name = "injecting"
    supports_warm_start = True
    default_options = {"backend": "daqp", "options": {}}

    def _setup(self, qp):
        self.inner = get_backend(self.options["backend"], **self.options["options"])
        self.inner.setup(qp)
        self.name = f"injecting:{self.inner.name}"
        self.supports_time_limit = self.inner.supports_time_limit
        self.exact_duals = self.inner.exact_duals  # as the real solver (the certificate)
        self.pending: str | None = None
        self.injected: list[Status] = []
        self.calls = 0

    def inject(self, fault: str) -> None:
        self.pending = fault

    def _solve(self, g, l, u, lb, ub, warm_start, time_limit):  # noqa: E741
        self.calls += 1
        fault, self.pending = self.pending, None
        warm = warm_start if self.inner.supports_warm_start else None
        if fault is None:
            return self.inner.solve(g, l, u, lb, ub, warm_start=warm, time_limit=time_limit)
        if fault == "iteration_limit":
            name = self.options["backend"]
            limited = get_backend(name, **ONE_ITERATION.get(name, {"max_iter": 1}))
            limited.setup(self.qp)
            sol = limited.solve(g, l, u, lb, ub)
        else:
            C = self.qp.C
            assert C[0, 0] == 1.0 and np.count_nonzero(C[0]) == 1  # u_k - u_{k-1} = du_k
            lb, ub = lb.copy(), ub.copy()
            lb[0], ub[0] = u[0] + 1.0, u[0] + 2.0  # du_k above u_max - u_{k-1}
            sol = self.inner.solve(g, l, u, lb, ub)
        self.injected.append(sol.status)
        return sol


def shifted_clipped(mpc: MPC, plan: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """The documented fallback move: the previous plan shifted by one, its first move
    clipped to this step's hard limits."""
    lo, hi = mpc.problem.first_move_bounds(u_prev)
    return np.clip(plan[1], lo, hi)


def injected_controller(name: str, fault: str) -> MPC:
    opts = INFEASIBLE_OPTIONS.get(name, {}) if fault == "infeasible" else {}
    backend = Injecting(backend=name, options=opts)
    return MPC(PAPER, N=10, limits=paper_limits(), solver=backend, fast_path=False)


@pytest.mark.parametrize("fault", ["infeasible", "iteration_limit"])
@pytest.mark.parametrize("name", BACKENDS)
def test_injected_failure_gives_documented_status_and_fallback(name, fault):
    mpc = injected_controller(name, fault)
    twin = MPC(PAPER, N=10, limits=paper_limits(), solver=name, fast_path=False)
    y = 0.0
    for k in range(12):  # a reference step: the rate limit is active for many moves
        if k == 8:
            plan, u_prev = mpc.last.plan.copy(), mpc.u_prev
            mpc.qp.inject(fault)
        u = mpc.step(y, 1.0)
        twin_u = twin.step(y, 1.0)
        info = mpc.last
        assert np.all(np.isfinite(u))
        if k == 8:
            # what the real solver said on the contradictory data it was given ...
            (inner,) = mpc.qp.injected
            assert inner in expected(name)[0 if fault == "infeasible" else 1], info
            # ... and the wrapper's answer as its solver layer judges it: the data the
            # controller gave are consistent, so the certificate cannot check for them
            assert info.status is (S.INACCURATE if inner is S.INFEASIBLE else inner), info
            assert info.path == "fallback"
            np.testing.assert_allclose(info.du, shifted_clipped(mpc, plan, u_prev), atol=1e-12)
            assert np.all(np.abs(info.du) <= 0.08 + 1e-12)
            twin.restore(mpc.state())  # from here on both run the same history again
        elif twin.last.path == "qp":  # the backend solves this QP normally
            assert info.path == "qp" and info.status is Status.OPTIMAL
            np.testing.assert_allclose(u, twin_u, atol=1e-6)
        y = 0.9 * y + 0.2 * u[0]


def big_problem(solver) -> MPC:
    """A QP that needs over 100 DAQP iterations from a cold working set (DAQP reads its
    clock only every 32 iterations)."""
    model = random_stable_arx(np.random.default_rng(3), 2, 2, 3, radius=0.8)
    lim = Limits(du_min=-0.01, du_max=0.01, u_min=-1.0, u_max=1.0)
    return MPC(model, N=25, Nu=10, Qu=0.05, limits=lim, solver=solver, fast_path=False)


@pytest.mark.parametrize("name", BACKENDS)
def test_time_budget_gives_documented_status_and_fallback(name):
    mpc, twin = big_problem(name), big_problem(name)
    for m in (mpc, twin):
        m.step([0.0, 0.0], [5.0, -5.0])
    plan, u_prev = mpc.last.plan.copy(), mpc.u_prev
    doc = expected(name)[2]
    assert mpc.qp.supports_time_limit == (doc is not None)
    if doc is None:  # it cannot be stopped: a budget is refused, the state unchanged
        before = mpc.state()
        with pytest.raises(InvalidOptionError, match=r"^time_limit: the backend\(s\)"):
            mpc.step([0.01, -0.01], [-5.0, 5.0], time_limit=1e-9)
        assert_same_state(before, mpc.state())
        return
    t0 = time.perf_counter()
    mpc.step([0.01, -0.01], [-5.0, 5.0], time_limit=1e-9)  # the working set turns over
    elapsed = time.perf_counter() - t0
    twin.step([0.01, -0.01], [-5.0, 5.0])
    info = mpc.last
    assert info.status in doc and info.path == "fallback", info
    np.testing.assert_allclose(info.du, shifted_clipped(mpc, plan, u_prev), atol=1e-12)
    assert elapsed < 0.05  # running out is a status, not a hang
    # the option does the same as the argument, and the next step without it recovers
    opt = big_problem(get_backend(name, time_limit=1e-9))
    opt.step([0.0, 0.0], [5.0, -5.0])
    assert opt.last.status in doc
    mpc.step([0.02, -0.02], [-5.0, 5.0])
    assert mpc.last.status in (Status.OPTIMAL, twin.last.status)


@pytest.mark.parametrize("name", BACKENDS)
def test_unreachable_limits_recover_on_every_backend(name):
    """The controller's own infeasibility: u_{k-1} beyond u_max by more than one move."""
    mpc = MPC(PAPER, N=10, limits=paper_limits(), solver=name)
    mpc.reset(y=[2.5], u=[2.0])
    us = [mpc.step(2.5, 1.0)[0] for _ in range(3)]
    assert mpc.last.path == "recovery" and mpc.last.status is Status.INFEASIBLE
    np.testing.assert_allclose(us, [1.92, 1.84, 1.76])


@pytest.mark.parametrize("name", BACKENDS)
def test_state_restores_after_a_fallback(name):
    mpc = injected_controller(name, "iteration_limit")
    for k in range(6):
        if k == 5:
            mpc.qp.inject("iteration_limit")
        mpc.step(0.05 * k, 1.0)
    assert mpc.last.path == "fallback"
    other = injected_controller(name, "iteration_limit")
    other.restore(pickle.loads(pickle.dumps(mpc.state())))
    for _ in range(3):  # the next fallback shifts the same plan in both
        mpc.qp.inject("iteration_limit")
        other.qp.inject("iteration_limit")
        np.testing.assert_array_equal(mpc.step(0.3, 1.0), other.step(0.3, 1.0))
