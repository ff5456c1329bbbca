"""Invariants of closed-loop runs: limits respected, offset-free tracking, eq. (32)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..limits import ResolvedLimits
from ._comparisons import active_steps
from ._limits import (
    first_excess,
    planned_moves,
    soft_limit_excuse,
    steady_state_allowed,
    within_limited_rows,
)
from ._report import BAD_PATHS as _BAD_PATHS
from ._report import Report
from ._report import fmt as _fmt
from ._report import signals as _signals
from ._rest import REST, contraction, drifts_on_limits, further_steps, stalled_on_limits
from ._runs import StepRecord, run
from .analysis import closed_loop_radius


def _step_context(r: StepRecord) -> str:
    return (
        f"\ny_k = {_fmt(r.y)}, w = {_fmt(np.asarray(r.w, dtype=float))}, "
        f"u_(k-1) = {_fmt(r.u_prev)}, u_k = {_fmt(r.u)}\nplan = {_fmt(r.info.plan)}"
    )


def assert_limits_respected(
    mpc: Any,
    plant: Any = None,
    steps: int = 100,
    *,
    reference: Any = 1.0,
    input_disturbance: Any = None,
    output_disturbance: Any = None,
    noise: Any = None,
    seed: int | None = 0,
    tol: float = 1e-6,
    soft_tol: float = 1e-6,
    allow_fallback: bool = False,
    measured_disturbance: Any = None,
) -> Report:
    """Hard limits always hold in closed loop; soft output limits whenever they can.

    Checked at every step of a closed-loop run with ``plant``:

    * the applied ``u_k`` and ``du_k = u_k - u_{k-1}`` meet the hard limits, and so does the
      whole plan over the control horizon (within ``tol``, relative to ``max(1, |bound|)``;
      a controller whose ``limit_tol`` is looser must be checked with a looser ``tol``);
    * the predicted outputs of the plan meet the soft limits (within ``soft_tol``) whenever
      they can: a violation is accepted only when no plan meets every limit (an LP) or when
      the best plan that does (a QP) costs more than the violating plan *with* its penalty
      ``soft_weight * s + s^2`` -- the exact penalty is exact only while ``soft_weight``
      exceeds the step's multiplier, as :class:`~ofmpc.Limits` says.  Both are computed
      here from the predictor and the weights, not from the controller's QP rows.
      ``Report.soft_violations`` counts the accepted violations;
    * unless ``allow_fallback``, no step needed the fallback or recovery path (with limits
      feasible by construction and a healthy backend, every step is solved).

    ``measured_disturbance`` (as for :func:`ofmpc.simulate`) drives a plant's disturbance
    inputs and the controller's ``v``; the predictions checked then include it.

    A loop that diverges out of the controller's data range (a constrained loop of a
    mismatched plant can: an input on its limit leaves the others to a model whose gain
    may have the wrong sign) is checked on the steps before (``Report.steps`` is fewer
    than ``steps`` and ``Report.notes`` says so): the controller refuses such data, and
    the limits are a property of the steps it takes.
    """
    if mpc.limits is None:
        raise ValueError("assert_limits_respected: the controller has no limits")
    lim: ResolvedLimits = mpc.limits.resolve(mpc.nu, mpc.ny)
    plant = mpc.model if plant is None else plant
    sig = _signals(reference, input_disturbance, output_disturbance, measured_disturbance,
                   noise=noise, seed=seed)
    traj, recs = run(mpc, plant, steps, stop_beyond_range=True, **sig)
    report = Report(steps=len(recs), trajectory=traj)
    if len(recs) < steps:
        report.notes.append(f"the loop diverged out of the controller's data range (its "
                            f"output, or an input beyond its plausibility window) at step "
                            f"{len(recs)}: the limits were checked on the steps before")
    for r in recs:
        info = r.info
        where = f"step {r.k} ({info.path}, {info.backend}, status {info.status.value})"
        for name, value, lo, hi in (
            ("du_k", r.u - r.u_prev, lim.du_min, lim.du_max),
            ("u_k", r.u, lim.u_min, lim.u_max),
        ):
            msg = first_excess(value[None], lo, hi, tol)
            if msg:
                raise AssertionError(
                    f"hard limit broken at {where}: applied {name}{msg}{_step_context(r)}"
                )
        if info.path in _BAD_PATHS:
            report.fallback_steps += 1
            if not allow_fallback:
                raise AssertionError(
                    f"{where}: the controller fell back ({info.raw_status!r}) although the "
                    f"limits are feasible{_step_context(r)}"
                )
            continue
        moves, amplitudes = planned_moves(info.plan, r.u_prev, mpc.form)
        for name, value, lo, hi in (
            ("du", moves, lim.du_min, lim.du_max),
            ("u", amplitudes, lim.u_min, lim.u_max),
        ):
            msg = first_excess(value, lo, hi, tol)
            if msg:
                raise AssertionError(
                    f"hard limit broken at {where}: planned {name}{msg}{_step_context(r)}"
                )
        if lim.y_channels.size:
            y_lim = within_limited_rows(mpc, info.y_pred, lim)
            msg = first_excess(y_lim, lim.y_min, lim.y_max, soft_tol)
            if msg:
                excused, why = soft_limit_excuse(mpc, info, r.u_prev, lim)
                if not excused:
                    raise AssertionError(
                        f"soft output limit broken at {where} although a plan within every "
                        f"limit is better: predicted y{msg}, slack {_fmt(info.slack)}; {why}"
                        f"{_step_context(r)}\ny_pred = {_fmt(info.y_pred)}"
                    )
                report.soft_violations += 1
    report.active_steps = active_steps(mpc, recs)
    return report


def _final(value: Any, t: float, dt: float, size: int) -> np.ndarray:
    from ..signals import as_signal

    if value is None:
        return np.zeros(size)
    return np.broadcast_to(np.asarray(as_signal(value, dt, size=size)(t), dtype=float), (size,))


def _last_change(value: Any, size: int) -> int:
    """The last sample at which an array of per-sample values changes (0 otherwise)."""
    if value is None or callable(value):
        return 0
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or (arr.ndim == 1 and size > 1 and arr.shape == (size,)):
        return 0
    arr = arr.reshape(arr.shape[0], -1)
    changed = np.nonzero(np.any(np.diff(arr, axis=0) != 0, axis=1))[0]
    return int(changed[-1]) + 1 if changed.size else 0


def assert_offset_free(
    mpc: Any,
    plant: Any = None,
    *,
    reference: Any = 1.0,
    input_disturbance: Any = None,
    output_disturbance: Any = None,
    steps: int | None = None,
    tail: int | None = None,
    tol: float = 1e-6,
    measured_disturbance: Any = None,
) -> Report:
    """Zero steady-state error under constant disturbances and model mismatch.

    The controller runs in closed loop with ``plant`` (default: its own model); the
    reference and disturbances must be constant over the last ``tail`` samples (they may
    step before).  The tracking error ``w - y`` over that tail must be below
    ``tol * max(1, |w|, |d_in|, |d_out|)``.  ``steps`` defaults to the last change of the
    signals (given as per-sample arrays) plus what the unconstrained closed loop needs to
    settle by ten decades (from its spectral radius, ARX plants; 600 samples otherwise),
    twice that with limits.  A ``measured_disturbance`` (as for :func:`ofmpc.simulate`:
    the plant's disturbance inputs, and ``v`` for a controller whose model has ``Bv``)
    must be constant over the tail as well; its steps count as changes of the signals.

    With limits, a run the harness sized whose tail is still decaying (a limit active
    leaves the loop the slower rate of the law on that active set) is lengthened by what
    the rate measured in its tail needs, up to 8x in all (``Report.notes`` says so); so
    is one whose error holds while its moves still decay (a loop coming to rest off its
    target), until the moves are at rest, where the diagnosis below can tell.

    Raises ``ValueError`` when the limits do not allow the steady state (no input within
    the amplitude limits reaches the reference, or the reference is outside the soft output
    limits): offset-free tracking is then not claimed.  Raises
    :class:`~ofmpc.testing.StalledOnLimits` (an ``AssertionError``) for a loop at rest
    off its target that is proved held there by its limits, the horizon's own optimum (a
    constrained equilibrium: a longer horizon removes it; ``ofmpc.testing._rest``), and
    :class:`~ofmpc.testing.DriftsOnLimits` for one that never settles, proved to drift
    along inputs the model gives no steady-state effect while a limit holds another.
    """
    plant = mpc.model if plant is None else plant
    tail = max(10, mpc.N) if tail is None else tail
    nd = _disturbance_channels(mpc, plant, measured_disturbance)
    sized = 0  # the samples of a run the harness sized itself (it may lengthen that one)
    if steps is None:
        start = max(
            _last_change(reference, mpc.ny),
            _last_change(input_disturbance, mpc.nu),
            _last_change(output_disturbance, mpc.ny),
            _last_change(measured_disturbance, nd),
        )
        steps = sized = start + _settling_steps(mpc, plant) + tail
    dt = float(mpc.model.dt)
    t_end = (steps - 1) * dt
    w = _final(reference, t_end, dt, mpc.ny)
    d_in = _final(input_disturbance, t_end, dt, mpc.nu)
    d_out = _final(output_disturbance, t_end, dt, mpc.ny)
    v = _final(measured_disturbance, t_end, dt, nd)
    if mpc.limits is not None and not steady_state_allowed(
        mpc, plant, w, d_in, d_out, measured_disturbance=v if nd else None
    ):
        raise ValueError(
            f"assert_offset_free: the limits do not allow the steady state for w = {w}, "
            f"d_in = {d_in}, d_out = {d_out}, v = {v}; offset-free tracking is not claimed"
        )
    sig = _signals(reference, input_disturbance, output_disturbance, measured_disturbance)
    traj, recs = run(mpc, plant, steps, **sig)
    scale = max(1.0, float(np.max(np.abs(np.concatenate([w, d_in, d_out, v])))))
    e = traj.e[-tail:]
    worst = float(np.max(np.abs(e)))
    notes: list[str] = []
    for _ in range(3 if sized and mpc.limits is not None else 0):
        if worst <= tol * scale:
            break
        # a slow tail (a limit active: the law on that active set sets the rate): run on
        # for what the rate measured in the tail needs, up to 8x the sized run in all
        more = further_steps(contraction(e), worst, tol * scale, 8 * sized - steps)
        why = "the tail decayed slowly"
        if not more:  # an offset that holds while the loop still comes to rest: run on
            # until its moves and output changes are at rest over the tail (the diagnosis)
            moves = np.hstack([traj.du[-tail + 1 :], np.diff(traj.y_true[-tail:], axis=0)])
            more = further_steps(contraction(moves), float(np.max(np.abs(moves))),
                                 REST * scale / tail, 8 * sized - steps)
            why = "the loop was still coming to rest off its target"
        if not more:
            break
        steps += more
        traj, recs = run(mpc, plant, steps, **sig)
        e = traj.e[-tail:]
        worst = float(np.max(np.abs(e)))
        notes.append(f"run lengthened to {steps} samples: {why}")
    if not worst <= tol * scale:
        stalled = stalled_on_limits(mpc, recs, traj, tail, scale)
        if stalled is not None:
            raise stalled
        drift = drifts_on_limits(mpc, plant, recs, traj, tail, scale)
        if drift is not None:
            raise drift
        k, c = np.unravel_index(int(np.argmax(np.abs(e))), e.shape)
        raise AssertionError(
            f"offset-free tracking failed ({mpc.form}, N={mpc.N}, Nu={mpc.Nu}, No={mpc.No}): "
            f"|w - y| = {worst:.3g} > {tol * scale:.3g} over the last {tail} of {steps} "
            f"samples (output {c}, step {steps - tail + k}).\nw = {_fmt(w)}, d_in = "
            f"{_fmt(d_in)}, d_out = {_fmt(d_out)}, v = {_fmt(v)}\nfinal y = "
            f"{_fmt(traj.y_true[-1])}, final u = "
            f"{_fmt(traj.u[-1])}, final du = {_fmt(traj.du[-1])}\npaths in the tail: "
            f"{sorted(set(traj.path[-tail:].tolist()))}"
        )
    return Report(
        steps=steps,
        trajectory=traj,
        fallback_steps=sum(r.info.path in _BAD_PATHS for r in recs),
        max_plan_error=worst,
        notes=notes,
    )


def _disturbance_channels(mpc: Any, plant: Any, value: Any) -> int:
    """The plant's measured-disturbance inputs (its inputs beyond ``u``; 0 without ``v``)."""
    if value is None:
        return 0
    from ..plants import as_plant

    return max(as_plant(plant, float(mpc.model.dt)).nu - mpc.nu, 0)


def _settling_steps(mpc: Any, plant: Any) -> int:
    from ..models import ARXModel

    if not isinstance(plant, ARXModel):
        return 600
    rho = closed_loop_radius(mpc, plant)
    if not rho < 1.0:
        raise ValueError(
            f"assert_offset_free: the unconstrained closed loop is unstable (spectral radius "
            f"{rho:.6g}); offset-free tracking needs a stabilising tuning"
        )
    per_decade = math.log(10.0) / -math.log(max(rho, 0.3))
    factor = 1 if mpc.limits is None else 2
    return int(min(20000, factor * (10 * per_decade + 5 * mpc.N)))


def assert_incremental_bookkeeping(
    mpc: Any,
    plant: Any = None,
    steps: int = 1000,
    *,
    reference: Any = 1.0,
    input_disturbance: Any = None,
    output_disturbance: Any = None,
    noise: Any = None,
    seed: int | None = 0,
    measured_disturbance: Any = None,
) -> Report:
    """``u_k = u_{k-1} + du_k`` exactly (eq. (32)) and the increments sum to ``u``.

    In a closed-loop run: every applied ``u_k`` equals, bit for bit, the previous applied
    input plus the reported ``du_k``; ``du_k`` is the plan's first move; the controller's
    ``u_prev`` after each step is exactly the applied input; and over the whole run
    ``u_T - u_0`` equals the sum of the increments up to the rounding of ``T`` additions.
    ``measured_disturbance`` is as for :func:`assert_offset_free`.
    """
    if mpc.form != "incremental":
        raise ValueError("assert_incremental_bookkeeping: the controller is not incremental")
    plant = mpc.model if plant is None else plant
    sig = _signals(reference, input_disturbance, output_disturbance, measured_disturbance,
                   noise=noise, seed=seed)
    traj, recs = run(mpc, plant, steps, **sig)
    applied = recs[0].u_prev
    for r in recs:
        du = r.info.du
        if not np.array_equal(r.u_prev, applied):
            raise AssertionError(
                f"step {r.k}: the controller's u_(k-1) = {r.u_prev!r} is not the input it "
                f"returned at the previous step, {applied!r} (difference {r.u_prev - applied!r})"
            )
        if not np.array_equal(r.u, applied + du):
            raise AssertionError(
                f"step {r.k} ({r.info.path}): u_k = {r.u!r} but u_(k-1) + du_k = "
                f"{applied + du!r} (difference {r.u - (applied + du)!r}; du_k = {du!r})"
            )
        if not np.array_equal(du, r.info.plan[0]):
            raise AssertionError(
                f"step {r.k} ({r.info.path}): du_k = {du!r} is not the plan's first move "
                f"{r.info.plan[0]!r}"
            )
        applied = r.u
    if not np.array_equal(mpc.u_prev, applied):
        raise AssertionError(
            f"after the run the controller's u_prev = {mpc.u_prev!r} differs from the last "
            f"applied input {applied!r}"
        )
    increments = np.array([r.info.du for r in recs])
    total = np.array([math.fsum(col) for col in increments.T])
    drift = applied - recs[0].u_prev - total
    allowed = 4 * np.finfo(float).eps * np.sum(np.abs([r.u for r in recs]), axis=0) + 1e-300
    if np.any(np.abs(drift) > allowed):
        raise AssertionError(
            f"over {len(recs)} steps u_T - u_0 = {applied - recs[0].u_prev!r} but the "
            f"increments sum to {total!r} (drift {drift!r} > rounding bound {allowed!r})"
        )
    return Report(steps=len(recs), trajectory=traj, max_plan_error=float(np.max(np.abs(drift))))


# -- rejected steps -------------------------------------------------------------------------
