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
  :func:`ofmpc.testing.oracle.lstsq_plan`) moving, and the QP formed the long way
  (:func:`ofmpc.testing.oracle.qp_vectors`) solved by another backend with a first move
  of zero.  Anything less is a failure, reported as one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._report import fmt as _fmt
from .oracle import lstsq_plan, qp_vectors

__all__ = ["StalledOnLimits", "contraction", "further_steps", "stalled_on_limits"]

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
    rest = 1e-9 * scale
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
    checked_by, first = _resolve(P, h, w, u_prev, info.backend)
    if checked_by is None:
        return None
    du = first if mpc.form == "incremental" else first - u_prev
    if not np.max(np.abs(du)) <= 1e-6 * scale:
        return None  # another backend moves: the loop's plans were not the optimum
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
        f"verified QP plan with du = 0, and {checked_by} solving the last step's QP formed "
        f"the long way moves by {_fmt(du)}, while the plan without limits would move by "
        f"{_fmt(du_free)}. The limits allow the target; a longer N or Nu lets the horizon "
        f"see the way there.", e, du_free, checked_by)


def _resolve(P: Any, h: np.ndarray, w: np.ndarray, u_prev: np.ndarray,
             own: str) -> tuple[str | None, np.ndarray]:
    """The first move of the step's QP formed the long way, by a backend other than ``own``."""
    from ..solvers import Status, available_backends, get_backend

    names = [n for n in _RESOLVERS if n in available_backends() and n != own]
    if not names:
        return None, np.zeros(0)
    backend = get_backend(names[0])
    backend.setup(P.qp_data())
    g, lo, hi = qp_vectors(P, h, w, u_prev)
    sol = backend.solve(g, lo, hi)
    if sol.status is not Status.OPTIMAL:
        return None, np.zeros(0)
    return names[0], sol.x[: u_prev.size]
