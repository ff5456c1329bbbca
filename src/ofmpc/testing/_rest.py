"""Why a closed loop with limits is still off its target at the end of a run.

:func:`~ofmpc.testing.invariants.assert_offset_free` asks the tracking error to vanish
once the signals are constant.  With limits, two things other than a fault can keep it
from doing so within the run, and this module tells them apart from a fault:

* **A slow tail.** With a limit active the loop moves at the rate of the law on that
  active set, which can be far slower than the unconstrained loop's (the harness sizes
  the run from that one).  :func:`contraction` measures the rate in the tail; the run is
  then lengthened by what that rate needs (:func:`further_steps`) and judged again.
* **A constrained equilibrium of the horizon** (:class:`StalledOnLimits`).  At rest,
  the free response is the measured output held, and the plan's cost falls along the
  way to the target only beyond the horizon: with a short one (N = 12, Nu = 1 was found)
  every step's optimum is to stay, with inputs on their limits and an offset, although
  the limits allow the target.  This is the method, not a fault: the offset-free
  property of eq. (16)-(22) is a property of the steady states the loop reaches, and a
  longer N or Nu removes this one.  :func:`stalled_on_limits` asks for it, independently
  of the controller: the loop at rest, every plan of the tail a verified QP plan, the
  unconstrained plan (a plain least squares of the paper's formulation,
  :func:`ofmpc.testing.oracle.lstsq_plan`) moving, and the QP formed the long way (the
  cost by :func:`ofmpc.testing.oracle.qp_vectors`, the limits by :func:`user_limits`
  from ``mpc.limits`` alone) solved by another backend, whose optimum the loop's plan
  (which stays) meets and matches in cost to 1e-7.
  Anything less is a failure, reported as one; so is a loop with output limits, whose
  slacks are the controller's own formulation.
* **A drift the model cannot see** (:class:`DriftsOnLimits`).  The cost (eq. 23-26)
  weights the tracking error and the increments only, so an input direction to which the
  model gives no steady-state effect (an over-actuated model's null space of its gain) is
  held by nothing but ``Qu``.  Where the plant's gain there is not zero, a move along it
  that lifts ``y`` for a sample leaves the plant's output lower for good; with another
  input on its limit the loop can repeat it every step and never settle (found by the
  nightly profile: a 1 x 2 model whose second input has gain 0, the plant's 0.094, the
  first input on ``u_max``).  :func:`drifts_on_limits` asks for it: every plan of the
  tail a verified QP plan, the inputs moving the same way on every sample of the tail,
  not slowing, along a direction the model's gain (``mpc.model``, not the predictor)
  sends to zero and the plant's does not, an input on an amplitude limit, and the last
  step's plan the optimum of its QP formed the long way (as above).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._limits import _gains
from ._report import fmt as _fmt
from .oracle import lstsq_plan, qp_vectors

__all__ = ["REST", "DriftsOnLimits", "StalledOnLimits", "contraction", "drifts_on_limits",
           "further_steps", "stalled_on_limits", "user_limits"]

#: A loop is at rest when its moves and its outputs' spread over the tail are within this,
#: relative to the size of the signals.
REST = 1e-9

#: The backends an independent re-solve prefers, in turn (another one than the loop's).
_RESOLVERS = ("clarabel", "proxsuite", "daqp", "osqp")


class StalledOnLimits(AssertionError):
    """The loop is at rest off its target, held by its limits: the horizon's optimum.

    Raised by :func:`~ofmpc.testing.invariants.assert_offset_free` only when the
    diagnosis of the module docstring holds in full; ``error`` is the tracking error at
    rest, ``du_free`` the first move of the plan without limits, ``checked_by`` the
    backend that re-solved the last step's QP.
    """

    def __init__(self, message: str, error: np.ndarray, du_free: np.ndarray,
                 checked_by: str) -> None:
        super().__init__(message)
        self.error, self.du_free, self.checked_by = error, du_free, checked_by


class DriftsOnLimits(AssertionError):
    """The loop does not settle: inputs drift where the model sees no steady-state effect.

    Raised by :func:`~ofmpc.testing.invariants.assert_offset_free` only when the
    diagnosis of the module docstring holds in full; ``drift`` is the inputs' move per
    sample at the end, ``model_gain`` and ``plant_gain`` the steady-state effect of a unit
    move along it in the model and in the plant, ``checked_by`` the backend that re-solved
    the last step's QP.
    """

    def __init__(self, message: str, drift: np.ndarray, model_gain: np.ndarray,
                 plant_gain: np.ndarray, checked_by: str) -> None:
        super().__init__(message)
        self.drift, self.model_gain, self.plant_gain = drift, model_gain, plant_gain
        self.checked_by = checked_by


def contraction(e: np.ndarray) -> float:
    """The per-sample rate at which the tracking error ``e`` (samples x outputs) shrinks.

    ``(max|e| of the second half / max|e| of the first half) ** (1 / half)``: below 1
    for a decaying error, about 1 for an offset or a limit cycle (NaN for no data).
    """
    half = e.shape[0] // 2
    if half < 2:
        return math.nan
    first = float(np.max(np.abs(e[:half])))
    second = float(np.max(np.abs(e[-half:])))
    if not first > 0.0:
        return math.nan
    return (second / first) ** (1.0 / (e.shape[0] - half))


def further_steps(rate: float, worst: float, bound: float, cap: int) -> int:
    """Samples a tail decaying at ``rate`` needs from ``worst`` to a decade below ``bound``.

    0 when the tail is not decaying fast enough to matter (``rate >= 0.999``, NaN) or
    when more than ``cap`` samples would be needed.
    """
    if not (0.0 < rate < 0.999) or not worst > bound:
        return 0
    need = math.ceil(math.log(10.0 * worst / bound) / -math.log(rate))
    return need if need <= cap else 0


def stalled_on_limits(mpc: Any, recs: list[Any], traj: Any, tail: int,
                      scale: float) -> StalledOnLimits | None:
    """The diagnosis of a constrained equilibrium (module docstring), or None.

    ``recs``, ``traj``: the run; ``tail``: the samples judged; ``scale``: the size of the
    signals (the tolerance's).
    """
    if mpc.limits is None or len(recs) < tail or tail < 2:
        return None
    rest = REST * scale
    if not (np.max(np.abs(traj.du[-tail:])) <= rest
            and np.max(np.ptp(traj.y_true[-tail:], axis=0)) <= rest):
        return None  # not at rest
    if any(r.info.path != "qp" for r in recs[-tail:]):
        return None  # at rest on the unconstrained law (or a fallback): a fault
    last = recs[-1]
    info, nu = last.info, mpc.nu
    P = getattr(info, "data", None)
    if P is None or not hasattr(P, "qp_data"):
        return None  # a record without the step's problem data (another controller)
    h, w, u_prev = info.history, info.reference, last.u_prev
    v = lstsq_plan(P, h, w)
    du_free = v[:nu] if mpc.form == "incremental" else v[:nu] - u_prev
    if not np.max(np.abs(du_free)) > 1e-6 * scale:
        return None  # the law without limits would stay too: not the limits' doing
    checked_by, x, gap = _resolve(mpc, P, h, w, u_prev, info.backend, info.z)
    if checked_by is None or not gap <= 1e-7:
        return None  # the loop's plan is not the optimum of the user's limits
    first = x[:nu]
    du = first if mpc.form == "incremental" else first - u_prev
    lim = mpc.limits.resolve(nu, mpc.ny)
    u = last.u
    on = np.flatnonzero((np.abs(u - lim.u_min) <= 1e-9 * scale)
                        | (np.abs(u - lim.u_max) <= 1e-9 * scale))
    e = traj.e[-1]
    return StalledOnLimits(
        f"offset-free tracking failed ({mpc.form}, N={mpc.N}, Nu={mpc.Nu}, No={mpc.No}): the "
        f"loop is at rest off its target, held by its limits (a constrained equilibrium of "
        f"the horizon, not a fault): w - y = {_fmt(e)}, u = {_fmt(u)} (inputs "
        f"{on.tolist()} on an amplitude limit); every plan of the last {tail} samples was a "
        f"verified QP plan with du = 0, as optimal as {checked_by}'s plan of the last step's "
        f"QP formed the long way (relative cost gap {gap:.1g}; its first move {_fmt(du)}), "
        f"while the plan without limits would move by "
        f"{_fmt(du_free)}. The limits allow the target; a longer N or Nu lets the horizon "
        f"see the way there.", e, du_free, checked_by)


def drifts_on_limits(mpc: Any, plant: Any, recs: list[Any], traj: Any, tail: int,
                     scale: float) -> DriftsOnLimits | None:
    """The diagnosis of a drift the model cannot see (module docstring), or None.

    ``plant``: the loop's plant (its steady-state gain, as ``steady_state_allowed``
    reads it); the rest as :func:`stalled_on_limits`.
    """
    if mpc.limits is None or len(recs) < tail or tail < 2:
        return None
    if any(r.info.path != "qp" for r in recs[-tail:]):
        return None  # a fallback or the unconstrained law in the tail: a fault
    nu = mpc.nu
    move = traj.u[-1] - traj.u[-tail]
    size = float(np.linalg.norm(move))
    if not size > REST * scale * tail:
        return None  # not drifting
    d = move / size
    along = traj.du[-tail + 1 :] @ d
    if not ((along > 0.0).all() and along[-1] >= 0.5 * along[0]):
        return None  # not one way on every sample, or slowing down: not a drift
    Km, Kp = _gains(mpc.model, nu)[0], _gains(plant, nu)[0]
    if Km is None or Kp is None or Km.shape != Kp.shape:
        return None
    km, kp = Km @ d, Kp @ d
    if not (np.linalg.norm(km) <= 1e-9 * max(1.0, float(np.abs(Km).max()))
            and np.linalg.norm(kp) > 1e-6 * max(1.0, float(np.abs(Kp).max()))):
        return None  # the model sees the drift (its law would hold it), or the plant not
    lim = mpc.limits.resolve(nu, mpc.ny)
    u = traj.u[-1]
    on = np.flatnonzero((np.abs(u - lim.u_min) <= 1e-9 * scale)
                        | (np.abs(u - lim.u_max) <= 1e-9 * scale))
    if not on.size:
        return None  # no input held by a limit: the linear loop, which the harness sized
    last = recs[-1]
    info = last.info
    P = getattr(info, "data", None)
    if P is None or not hasattr(P, "qp_data"):
        return None
    checked_by, _, gap = _resolve(mpc, P, info.history, info.reference, last.u_prev,
                                  info.backend, info.z)
    if checked_by is None or not gap <= 1e-7:
        return None  # the loop's plan is not the optimum of the user's limits
    step = traj.du[-1]
    moving = np.flatnonzero(np.abs(d) > 1e-6)
    return DriftsOnLimits(
        f"offset-free tracking failed ({mpc.form}, N={mpc.N}, Nu={mpc.Nu}, No={mpc.No}): the "
        f"loop does not settle: inputs {moving.tolist()} drift (du = {_fmt(step)} per "
        f"sample at the end, u = {_fmt(u)}, inputs {on.tolist()} on an amplitude limit) "
        f"along a direction the model gives no steady-state effect (model gain times it "
        f"{_fmt(km)}, the plant's {_fmt(kp)}); every plan of the last {tail} samples was a "
        f"verified QP plan, as optimal as {checked_by}'s plan of the last step's QP formed "
        f"the long way (relative cost gap {gap:.1g}). The cost weights only the error and "
        f"the increments: nothing holds an input the model deems without steady-state "
        f"effect, and the plant's mismatch there moves y (a model with the plant's "
        f"steady-state gain leaves no such direction).", step, km, kp, checked_by)


def _resolve(mpc: Any, P: Any, h: np.ndarray, w: np.ndarray, u_prev: np.ndarray,
             own: str, z: np.ndarray) -> tuple[str | None, np.ndarray, float]:
    """The step's QP formed the long way, solved by a backend other than ``own``.

    The cost from the predictor's maps (:func:`~ofmpc.testing.oracle.qp_vectors`), the
    limits from ``mpc.limits`` alone (:func:`user_limits`), not from the controller's rows:
    a row of the controller's own that is wrong (too tight) cannot make its stall look
    like the horizon's.  Returns the backend, its optimum, and the relative cost gap of the
    loop's plan ``z`` to it (inf where ``z`` breaks one of those limits by more than 1e-9
    relative; the plans may differ along flat directions, the costs not).  ``(None, ...)``
    without another backend, with output limits, or when that backend fails.
    """
    from ..solvers import QPData, Status, available_backends, get_backend

    names = [n for n in _RESOLVERS if n in available_backends() and n != own]
    rows = user_limits(mpc, u_prev)
    if not names or rows is None or P.nz != P.nv:
        return None, np.zeros(0), np.inf
    g, _, _ = qp_vectors(P, h, w, u_prev)
    C, lo, hi, lb, ub = rows
    H = np.array(P.H)
    backend = get_backend(names[0])
    backend.setup(QPData(H=H, g=g, C=C, l=lo, u=hi, lb=lb, ub=ub))
    sol = backend.solve(g)
    if sol.status is not Status.OPTIMAL:
        return None, np.zeros(0), np.inf
    tol = 1e-9 * max(1.0, float(np.abs(z).max()))
    r = C @ z
    if not ((r >= lo - tol).all() and (r <= hi + tol).all()
            and (z >= lb - tol).all() and (z <= ub + tol).all()):
        return names[0], sol.x, np.inf
    cost = [0.5 * x @ H @ x + g @ x for x in (z, sol.x)]
    return names[0], sol.x, abs(cost[0] - cost[1]) / max(1.0, abs(cost[1]))


def user_limits(mpc: Any, u_prev: np.ndarray) -> tuple[np.ndarray, ...] | None:
    """``(C, l, u, lb, ub)`` of a step's plan from ``mpc.limits``, built here, or None.

    One move (incremental: the increment; positional: the amplitude) per block, ``Nu``
    blocks: the amplitude of block ``j`` is ``u_prev + du_0 + .. + du_j`` (incremental)
    and its increment ``u_j - u_{j-1}`` (positional, ``u_{-1} = u_prev``).  None with
    output limits (their slacks are the controller's own formulation).
    """
    lim = mpc.limits.resolve(mpc.nu, mpc.ny)
    if np.isfinite(lim.y_min).any() or np.isfinite(lim.y_max).any():
        return None
    nu, nb = mpc.nu, mpc.Nu
    if mpc.form == "incremental":  # rate limits as the box, amplitudes as rows
        C = np.kron(np.tril(np.ones((nb, nb))), np.eye(nu))  # cumulative sums
        shift = -np.tile(u_prev, nb)
        lb, ub = np.tile(lim.du_min, nb), np.tile(lim.du_max, nb)
        lo, hi = np.tile(lim.u_min, nb) + shift, np.tile(lim.u_max, nb) + shift
    else:  # amplitudes as the box, rates as rows
        C = np.kron(np.eye(nb) - np.eye(nb, k=-1), np.eye(nu))  # first differences
        shift = np.concatenate([u_prev, np.zeros(nu * (nb - 1))])
        lb, ub = np.tile(lim.u_min, nb), np.tile(lim.u_max, nb)
        lo, hi = np.tile(lim.du_min, nb) + shift, np.tile(lim.du_max, nb) + shift
    return C, lo, hi, lb, ub
