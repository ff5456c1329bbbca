"""Invariants that compare controllers step by step.

Backends against QR, backends against each other, warm against cold starts (replayed on
the same recorded data).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

import numpy as np

from ..limits import Limits
from ._limits import planned_moves
from ._report import BAD_PATHS as _BAD_PATHS
from ._report import Report, step_data
from ._report import fmt as _fmt
from ._report import signals as _signals
from ._runs import StepRecord, each, rebuild, replay, run, solver_label
from .tolerances import Tolerance, tolerance_for


def _curvature(mpc: Any) -> float:
    """Smallest eigenvalue of the controller's QP Hessian (the strong convexity of J / 2)."""
    return float(np.linalg.eigvalsh(mpc.problem.H).min())


def _soft_weight(mpc: Any) -> float:
    return 0.0 if mpc.limits is None else float(mpc.limits.soft_weight)


def _may_fall_back(allow: bool | Collection[str], label: str) -> bool:
    return allow if isinstance(allow, bool) else label in allow


def _require_solved(records: Sequence[StepRecord], what: str, allow_fallback: bool) -> None:
    bad = [r for r in records if r.info.path in _BAD_PATHS]
    if bad and not allow_fallback:
        r = bad[0]
        raise AssertionError(
            f"{what}: step {r.k} took the {r.info.path} path (backend {r.info.backend}, status "
            f"{r.info.status.value}, {r.info.raw_status!r}); {len(bad)} of {len(records)} steps "
            f"were not solved.\ny_k = {_fmt(r.y)}, w = {_fmt(np.asarray(r.w, dtype=float))}, "
            f"u_(k-1) = {_fmt(r.u_prev)}"
        )


def _compare(
    ref: Sequence[StepRecord],
    got: Sequence[StepRecord],
    tol: Tolerance,
    what: str,
    report: Report,
    mu: float,
    allow_fallback: tuple[bool, bool] = (False, False),
    soft_weight: float = 0.0,
) -> None:
    for r, g in zip(ref, got, strict=True):
        gi, ri = g.info, r.info
        ref_bad, got_bad = ri.path in _BAD_PATHS, gi.path in _BAD_PATHS
        ref_may, got_may = allow_fallback
        if (ref_bad or got_bad) and (ref_may or not ref_bad) and (got_may or not got_bad):
            report.fallback_steps += 1
            continue
        if ref_bad:
            raise AssertionError(
                f"{what}: step {r.k}: the reference took the {ri.path} path (status "
                f"{ri.status.value}, {ri.raw_status!r}).\n{step_data(r)}"
            )
        if got_bad:
            raise AssertionError(
                f"{what}: step {r.k}: took the {gi.path} path (status {gi.status.value}, "
                f"{gi.raw_status!r}) where the reference solved ({ri.path}).\n{step_data(r)}\n"
                f"reference plan = {_fmt(ri.plan)}"
            )
        # plans and slacks (a reference without soft limits has zero slacks)
        s_ref, s_got = ri.slack.ravel(), gi.slack.ravel()
        if s_ref.size != s_got.size:
            s_ref = np.zeros(s_got.size)
        z_ref = np.concatenate([ri.plan.ravel(), s_ref])
        z_got = np.concatenate([gi.plan.ravel(), s_got])
        scale = float(np.max(np.abs(z_ref), initial=0.0))
        err = float(np.max(np.abs(z_got - z_ref), initial=0.0))
        # tracking part of J: the penalty's weight would magnify a 1e-12 slack to 1e-8
        J_ref = ri.cost - float(s_ref @ s_ref + soft_weight * s_ref.sum())
        J = gi.cost - float(s_got @ s_got + soft_weight * s_got.sum())
        cerr = abs(J - J_ref)
        plan_allowed, cost_allowed = tol.plan_allowed(scale, J_ref, mu), tol.cost_allowed(J_ref)
        report.max_plan_error = max(report.max_plan_error, err / plan_allowed)
        report.max_cost_error = max(report.max_cost_error, cerr / cost_allowed)
        if not (err <= plan_allowed and cerr <= cost_allowed):
            raise AssertionError(
                f"{what}: step {r.k}: plans differ by {err:.3g} (allowed {plan_allowed:.3g}), "
                f"tracking objectives {J!r} vs {J_ref!r} (difference {cerr:.3g}, allowed "
                f"{cost_allowed:.3g}; Hessian curvature {mu:.3g}).\n{step_data(r)}\n"
                f"reference plan ({ri.backend}, {ri.path}) = {_fmt(ri.plan)}, slack "
                f"{_fmt(s_ref)}\nplan ({gi.backend}, {gi.path}, {gi.status.value}) = "
                f"{_fmt(gi.plan)}, slack {_fmt(s_got)}"
            )
    report.steps = max(report.steps, len(ref))


def _inactive_limits(mpc: Any, records: Sequence[StepRecord]) -> Limits:
    """Limits that no recorded plan comes near.

    Wide boxes around every planned ``du``, ``u`` and predicted ``y`` (so the QP data have
    every kind of row, none active).
    """
    du, u, y = [], [], []
    for r in records:
        moves, amplitudes = planned_moves(r.info.plan, r.u_prev, mpc.form)
        du.append(moves)
        u.append(np.vstack([r.u_prev[None], amplitudes]))
        y.append(r.info.y_pred)
    du_all, u_all, y_all = np.vstack(du), np.vstack(u), np.vstack(y)

    def box(a: np.ndarray, zero: bool) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = a.min(axis=0), a.max(axis=0)
        if zero:
            lo, hi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        pad = 1.0 + (hi - lo) + np.maximum(np.abs(lo), np.abs(hi))
        return lo - pad, hi + pad

    (du_lo, du_hi), (u_lo, u_hi), (y_lo, y_hi) = (
        box(du_all, True),
        box(u_all, False),
        box(y_all, False),
    )
    return Limits(du_min=du_lo, du_max=du_hi, u_min=u_lo, u_max=u_hi, y_min=y_lo, y_max=y_hi)


def assert_unconstrained_equivalence(
    mpc: Any,
    solvers: Any,
    plant: Any = None,
    steps: int = 60,
    *,
    reference: Any = 1.0,
    input_disturbance: Any = None,
    output_disturbance: Any = None,
    inactive_limits: bool = True,
    tolerances: Mapping[str, Tolerance] | None = None,
    allow_fallback: bool | Collection[str] = False,
    measured_disturbance: Any = None,
) -> Report:
    """Every QP backend's plan equals the QR plan (eq. (31)) when no limit is active.

    The controller's configuration without limits runs in closed loop with ``plant``
    (default: its own model) on the QR path; each solver in ``solvers`` (names,
    :class:`~ofmpc.solvers.Backend` instances or factories) is then replayed on the same
    data with ``fast_path=False``, so it solves every step.  With ``inactive_limits`` the
    replay carries limits on ``du``, ``u`` and (soft) ``y`` that are wide enough never to be
    active, so the backend sees constraint rows and slacks and must still return the QR
    plan.  Plans and objectives must agree within the backend's :mod:`tolerance
    <ofmpc.testing.tolerances>`.  Every step must be solved; with ``allow_fallback`` the
    steps a backend failed (fallback path) are skipped and counted in
    ``Report.fallback_steps`` instead (``True`` for every backend, or a collection of
    backend names; the same holds for the other comparisons).  A
    ``measured_disturbance`` (as for :func:`ofmpc.simulate`) drives the run, and the
    replays are fed the same ``v`` (the same holds for the other comparisons).
    """
    qr = rebuild(mpc, solver="qr", limits=None)
    plant = mpc.model if plant is None else plant
    sig = _signals(reference, input_disturbance, output_disturbance, measured_disturbance)
    traj, ref = run(qr, plant, steps, **sig)
    limits = _inactive_limits(mpc, ref) if inactive_limits else None
    report = Report(trajectory=traj, active_steps=0)
    for solver in each(solvers):
        label = solver_label(solver)
        twin = rebuild(mpc, solver=solver, limits=limits, fast_path=False)
        got = replay(twin, ref)
        what = f"unconstrained equivalence of {label!r} with QR"
        tol = tolerance_for(label, tolerances)
        may = (False, _may_fall_back(allow_fallback, label))
        _compare(ref, got, tol, what, report, _curvature(twin), may, _soft_weight(twin))
    return report


def active_steps(mpc: Any, records: Sequence[StepRecord]) -> int:
    """Steps at which the limits changed the plan (the QR plan differs from it)."""
    free = replay(rebuild(mpc, solver="qr", limits=None), records)
    return sum(
        not np.allclose(f.info.plan, r.info.plan, rtol=1e-6, atol=1e-6)
        for f, r in zip(free, records, strict=True)
    )


def assert_backends_agree(
    mpc: Any,
    solvers: Any,
    plant: Any = None,
    steps: int = 60,
    *,
    reference: Any = 1.0,
    input_disturbance: Any = None,
    output_disturbance: Any = None,
    tolerances: Mapping[str, Tolerance] | None = None,
    allow_fallback: bool | Collection[str] = False,
    measured_disturbance: Any = None,
) -> Report:
    """All backends give the same plan and objective with the limits active.

    The first solver runs the limited controller in closed loop (``fast_path=False``:
    a QP every step); the others are replayed on the same data.  The QP is strictly
    convex, so its optimum is unique and every backend must find it: plans and objectives
    within the looser tolerance of the two backends compared.  ``Report.active_steps``
    counts the steps where a limit was active.
    """
    if mpc.limits is None:
        raise ValueError("assert_backends_agree: the controller has no limits")
    solvers = each(solvers)
    plant = mpc.model if plant is None else plant
    first = rebuild(mpc, solver=solvers[0], fast_path=False)
    traj, ref = run(
        first, plant, steps,
        **_signals(reference, input_disturbance, output_disturbance, measured_disturbance)
    )
    label0 = solver_label(solvers[0])
    may0 = _may_fall_back(allow_fallback, label0)
    _require_solved(ref, f"backend agreement: the reference backend {label0!r}", may0)
    report = Report(trajectory=traj, active_steps=active_steps(mpc, ref))
    tol0 = tolerance_for(label0, tolerances)
    for solver in solvers[1:]:
        label = solver_label(solver)
        tol1 = tolerance_for(label, tolerances)
        tol = Tolerance(plan=max(tol0.plan, tol1.plan), cost=max(tol0.cost, tol1.cost))
        got = replay(rebuild(mpc, solver=solver, fast_path=False), ref)
        what = f"backend agreement of {label!r} with {label0!r}"
        may = (may0, _may_fall_back(allow_fallback, label))
        _compare(ref, got, tol, what, report, _curvature(first), may, _soft_weight(first))
    return report


def assert_warm_start_invariant(
    mpc: Any,
    plant: Any = None,
    steps: int = 60,
    *,
    reference: Any = 1.0,
    input_disturbance: Any = None,
    output_disturbance: Any = None,
    tolerances: Mapping[str, Tolerance] | None = None,
    allow_fallback: bool | Collection[str] = False,
    measured_disturbance: Any = None,
) -> Report:
    """Warm starting the QP backend does not change the answer.

    The controller (``fast_path=False``, ``warm_start=True``) runs in closed loop; a twin
    with ``warm_start=False`` is replayed on the same data; plans and objectives must agree
    within the backend's tolerance.  ``Report.notes`` says when the backend does not
    support warm start (the property then holds trivially).
    """
    if mpc.qp is None:
        raise ValueError("assert_warm_start_invariant: the controller has no QP backend")
    plant = mpc.model if plant is None else plant
    warm = rebuild(mpc, fast_path=False, warm_start=True)
    traj, ref = run(
        warm, plant, steps,
        **_signals(reference, input_disturbance, output_disturbance, measured_disturbance)
    )
    cold = rebuild(mpc, fast_path=False, warm_start=False)
    got = replay(cold, ref)
    report = Report(trajectory=traj)
    qp = warm.qp
    assert qp is not None  # rebuilt from a controller with a QP backend
    if not qp.supports_warm_start:
        report.notes.append(f"{solver_label(qp)} does not support warm start")
    label = solver_label(qp)
    may = _may_fall_back(allow_fallback, label)
    _require_solved(ref, f"warm start ({label}): the warm-started run", may)
    # the reference here is the warm run: compare the cold plans against it
    what = f"warm start ({label}): the cold-started replay"
    tol = tolerance_for(label, tolerances)
    _compare(ref, got, tol, what, report, _curvature(warm), (may, may), _soft_weight(warm))
    if mpc.limits is not None:
        report.active_steps = active_steps(mpc, ref)
    return report


# -- closed-loop properties ------------------------------------------------------------------
