"""Invariants of the method, as functions that raise an informative ``AssertionError``.

Each ``assert_*`` function runs a controller (closed loop, replay or a single call),
checks one property and, when it fails, says which step, which numbers and by how much.
They return a :class:`Report` (what was checked: steps, active limits, worst errors) so
a test can also check that the property was exercised.  Use them from your own tests::

    from ofmpc.testing import invariants as inv
    inv.assert_offset_free(mpc, plant, reference=1.0, input_disturbance=0.2)

A precondition that does not hold (for example limits that exclude the steady state an
offset-free claim needs) raises ``ValueError``, not ``AssertionError``: the property does
not apply.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import blocking
from ..exceptions import MeasurementError
from ..predictor import Predictor
from ._closed_loop import (
    assert_incremental_bookkeeping,
    assert_limits_respected,
    assert_offset_free,
)
from ._comparisons import (
    assert_backends_agree,
    assert_unconstrained_equivalence,
    assert_warm_start_invariant,
)
from ._limits import steady_state_allowed
from ._report import Report
from ._report import fmt as _fmt
from ._rest import DriftsOnLimits, StalledOnLimits
from ._runs import rebuild
from .tolerances import tolerance_for

__all__ = [
    "Report",
    "DriftsOnLimits",
    "StalledOnLimits",
    "assert_backends_agree",
    "assert_incremental_bookkeeping",
    "assert_limits_respected",
    "assert_offset_free",
    "assert_predictor_consistent",
    "assert_rejected_step_leaves_state",
    "assert_unconstrained_equivalence",
    "assert_warm_start_invariant",
    "steady_state_allowed",
]


def assert_predictor_consistent(
    predictor: Predictor,
    plan: Any,
    past_u: Any,
    *,
    initial_y: Any = None,
    model: Any = None,
    rtol: float = 1e-9,
    atol: float = 1e-9,
) -> Report:
    """``f + G v`` equals the model's own simulation of the same inputs (eq. (16)-(22)).

    The model (default ``predictor.model``) is simulated from the initial outputs
    ``initial_y`` (shape ``(n, ny)``, zeros by default) through the inputs ``past_u``
    (shape ``(P, nu)``, ``P >= n``, oldest first, ending with ``u_{k-1}``) and then the
    plan (``(Nu, nu)``: increments for the incremental form, amplitudes for the positional
    one; held after ``Nu`` moves, or within each block with move blocking).  The history
    ``h_k`` is read off that simulation and the predictions ``y_{k+1} .. y_{k+N}`` must
    equal the simulated outputs.
    """
    model = predictor.model if model is None else model
    n, ny, nu, N, Nu = predictor.n, predictor.ny, predictor.nu, predictor.N, predictor.Nu
    v = np.asarray(plan, dtype=float).reshape(Nu, nu)
    past = np.asarray(past_u, dtype=float).reshape(-1, nu)
    P = past.shape[0]
    if P < n:
        raise ValueError(f"past_u: expected at least n = {n} past inputs, found {P}")
    blocks = getattr(predictor, "blocks", (1,) * (Nu - 1) + (N - Nu + 1,))
    per_sample = blocking.expand(v, blocks, nu, predictor.form)  # (N, nu), held in blocks
    future = past[-1] + np.cumsum(per_sample, axis=0) if predictor.form == "incremental" \
        else per_sample
    u_all = np.vstack([past, future, future[-1:]])
    y_init = np.zeros((model.n, ny)) if initial_y is None else np.asarray(initial_y, float)
    y = model.simulate(u_all, y_past=y_init.reshape(model.n, ny))
    h = np.concatenate([y[P - np.arange(n + 1)].ravel(), u_all[P - 1 - np.arange(n)].ravel()])
    predicted = np.asarray(predictor.predict(h, v.ravel()), dtype=float).reshape(N, ny)
    expected = y[P + 1 : P + N + 1]
    err = np.abs(predicted - expected)
    bound = atol + rtol * np.abs(expected)
    if not np.all(err <= bound):
        j, c = np.unravel_index(int(np.argmax(err - bound)), err.shape)
        raise AssertionError(
            f"predictor inconsistent with its model ({predictor.form}, n={n}, ny={ny}, nu={nu}, "
            f"N={N}, Nu={Nu}): y_hat[k+{j + 1}][{c}] = {predicted[j, c]!r} but the model "
            f"simulates {expected[j, c]!r} (error {err[j, c]:.3g} > {bound[j, c]:.3g}).\n"
            f"plan = {_fmt(v)}\npast_u = {_fmt(past)}\ninitial_y = {_fmt(y_init)}\n"
            f"predicted = {_fmt(predicted)}\nsimulated = {_fmt(expected)}"
        )
    return Report(steps=1, max_plan_error=float(err.max(initial=0.0)))


# -- comparisons of controllers -------------------------------------------------------------


def _default_bad_steps(ny: int, nu: int, nd: int = 0) -> list[dict[str, Any]]:
    nan_y, inf_w, nan_u = np.zeros(ny), np.zeros(ny), np.zeros(nu)
    nan_y[-1], inf_w[0], nan_u[0] = np.nan, np.inf, np.nan
    bad_v: list[dict[str, Any]] = []
    if nd:  # a model with measured disturbances: bad v and v_preview too
        nan_v, inf_p = np.zeros(nd), np.zeros((3, nd))
        nan_v[-1], inf_p[1, 0] = np.nan, np.inf
        bad_v = [{"v": nan_v}, {"v": np.zeros(nd + 1)}, {"v": "not a number"},
                 {"v_preview": inf_p}, {"v_preview": np.zeros((2, nd + 1))}]
    return bad_v + [
        {"y": nan_y},
        {"y": np.full(ny, -np.inf)},
        {"y": np.zeros(ny + 1)},
        {"y": "not a number"},
        {"w": inf_w},
        {"w": np.zeros((2, ny + 1))},
        {"u_applied": nan_u},
        {"u_applied": np.zeros(nu + 1)},
    ]


def _snapshot(mpc: Any) -> dict[str, Any]:
    s = mpc.state()
    return {**copy.deepcopy(s), "last": mpc.last, "u_prev": mpc.u_prev}


def _same(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    diff = []
    for key in a.keys() | b.keys():
        x, y = a.get(key), b.get(key)
        if key == "last":
            if x is not y:
                diff.append("last (the StepInfo was replaced)")
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is None or y is None or not np.array_equal(x, y, equal_nan=True):
                diff.append(f"{key}: {x!r} -> {y!r}")
        elif x != y:
            diff.append(f"{key}: {x!r} -> {y!r}")
    return sorted(diff)


def assert_rejected_step_leaves_state(
    mpc: Any,
    y: Any,
    w: Any,
    bad_steps: Sequence[Mapping[str, Any]] | None = None,
    *,
    v: Any = None,
) -> Report:
    """A rejected ``step`` leaves the controller exactly as it was.

    Each entry of ``bad_steps`` replaces some of ``y``, ``w``, ``u_applied`` (and ``v``,
    ``v_preview``) of a valid step (default: NaN, infinite, wrongly shaped and non-numeric
    values of each; of ``v`` and ``v_preview`` too when the controller's model has measured
    disturbances).  ``v`` is the valid step's measured disturbance, if any.  Every such
    call must raise :class:`~ofmpc.exceptions.MeasurementError` and leave ``state()``,
    ``last`` and ``u_prev`` unchanged; afterwards the valid step ``(y, w)`` must give the
    same input as a twin that never saw the bad calls (the same configuration, restored from
    ``state()`` before them).
    """
    nd = int(getattr(getattr(mpc, "predictor", None), "nd", 0) or 0)
    bad_steps = _default_bad_steps(mpc.ny, mpc.nu, nd) if bad_steps is None else bad_steps
    good = {} if v is None else {"v": v}
    # a twin from the public state, not copy.deepcopy: native solver objects either refuse
    # to be copied or (ProxSuite) copy into one that fails every solve
    twin = rebuild(mpc)
    twin.restore(mpc.state())
    for bad in bad_steps:
        call = {"y": y, "w": w, "u_applied": None, **good, **bad}
        before = _snapshot(mpc)
        try:
            mpc.step(**call)
        except MeasurementError:
            pass
        except Exception as exc:
            raise AssertionError(
                f"step with {dict(bad)!r} raised {type(exc).__name__}: {exc} (expected "
                f"MeasurementError)"
            ) from exc
        else:
            raise AssertionError(
                f"step with {dict(bad)!r} was accepted (expected MeasurementError)"
            )
        changed = _same(before, _snapshot(mpc))
        if changed:
            raise AssertionError(
                f"rejected step with {dict(bad)!r} changed the controller state: "
                + "; ".join(changed)
            )
    u, u_twin = mpc.step(y, w, **good), twin.step(y, w, **good)
    tol = tolerance_for(mpc.last.backend or "qr")
    scale = float(np.max(np.abs(u_twin), initial=0.0))
    err = float(np.max(np.abs(np.asarray(u) - np.asarray(u_twin)), initial=0.0))
    if not err <= tol.plan_allowed(scale):
        raise AssertionError(
            f"after {len(bad_steps)} rejected steps the valid step gives u = {u!r}, but a "
            f"twin that never saw them gives {u_twin!r} (difference {err:.3g})"
        )
    return Report(steps=len(bad_steps) + 1, max_plan_error=err)
