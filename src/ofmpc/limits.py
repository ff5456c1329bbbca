"""Limits on input increments, input amplitudes (hard) and outputs (soft or hard).

The output limits' formulation (what the QP of :mod:`ofmpc.problem` minimises):

* one slack ``s_{j,c} >= 0`` per limited output ``c`` and predicted step ``j``, on the
  rows ``y_min - s <= y_hat_{k+j} <= y_max + s``;
* the documented objective is ``J = ||Qy (y_hat - w)||^2 + ||Qu du||^2 +
  sum_{j,c} (soft_weight * s_{j,c} + s_{j,c}^2)`` (eq. (25) plus the exact penalty), and
  ``StepInfo.cost`` reports exactly that;
* rows only where the free moves can change the prediction: a step ``j`` whose row of
  ``G`` is zero (dead time, relative degree, ``Nu`` moves that cannot reach it) is left
  out of the QP, as no plan can change it; its prediction is still in ``MPC.last.y_pred``.

**Exactness.** The linear term makes the penalty *exact*: whenever some plan meets every
output limit, the soft QP returns the plan of the hard-limited QP, provided
``soft_weight`` exceeds the largest Lagrange multiplier of the output rows of that hard
QP, in the units of ``J`` (``soft_weight > ||lambda||_inf``; with one slack per step,
each multiplier is compared alone, not summed over the horizon).  ``MPC.review(w)``
estimates that multiplier on the nominal transient to ``w`` and warns when
``soft_weight`` is below it.

**Hard output limits** (``y_hard=True``, or per output): the rows carry no slack.  When
no plan meets them (a QP that is infeasible, or a solver that cannot solve it), the
controller climbs a documented *relaxation ladder*: rung ``"configured"`` (the limits as
given), then rung ``"softened"`` (the same limits with slacks and the exact penalty), then
the fallback; ``MPC.last.rung`` says which rung gave the plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validation import positive_float, vector
from .exceptions import ConfigurationError, InfeasibleLimitsError

_PAIRS = (("du_min", "du_max"), ("u_min", "u_max"), ("y_min", "y_max"))


@dataclass(frozen=True)
class Limits:
    """Limits over the horizons; each bound is a scalar or a per-channel vector (``+-inf`` allowed).

    Parameters
    ----------
    du_min, du_max
        Hard limits on input increments ``du_{k+j}``, ``j = 0..Nu-1``; ``du_min <= 0 <= du_max``
        so that holding the input is always allowed.
    u_min, u_max
        Hard limits on input amplitudes ``u_{k+j} = u_{k-1} + du_k + ... + du_{k+j}``.
    y_min, y_max
        Limits on the predicted outputs ``y_{k+1} .. y_{k+N}``.  Soft by default: one slack
        per output and predicted step with the exact penalty ``soft_weight * s + s^2``
        (in the units of the cost ``J`` of eq. (25)) keeps the QP feasible whatever the
        outputs do, and meets the limits whenever they can be met and ``soft_weight``
        exceeds the hard problem's multipliers (module docstring).
    soft_weight
        Linear (exact) penalty of an output-limit violation, per unit of violation and
        predicted step.
    y_hard
        ``True`` (all outputs), ``False`` (default) or a per-output sequence of bools: those
        output limits are hard rows of the QP, relaxed to soft ones only when they cannot
        be met (the relaxation ladder, module docstring).
    y_from
        The first predicted step ``j`` (1-based) whose output limits enter the QP.
        ``"auto"`` (default): after the dead time and the relative-degree start of the
        response, which the moves cannot change (:func:`ofmpc.problem.first_reachable`);
        an integer ``j >= 1``: from ``y_{k+j}`` on (rows of a dead time are left out
        whatever ``j``).  ``y_from=1`` holds a limit one sample sooner on a nominal model,
        at the price of robustness: an exactly penalised limit on a row the moves barely
        reach chases the model error with full moves.

    Raises
    ------
    InfeasibleLimitsError
        A lower bound above its upper bound, or ``du_min > 0`` / ``du_max < 0``, where the
        sizes already allow the check (per-channel vectors are checked again against the
        controller's sizes when it is built).
    """

    du_min: Any = -np.inf
    du_max: Any = np.inf
    u_min: Any = -np.inf
    u_max: Any = np.inf
    y_min: Any = -np.inf
    y_max: Any = np.inf
    soft_weight: float = 1e4
    y_hard: Any = False
    y_from: Any = "auto"

    def __post_init__(self) -> None:
        # Check what can be checked before the sizes are known (scalars, equal lengths),
        # so that Limits(u_min=2, u_max=1) fails here and not when an MPC is built.
        for lo, hi in _PAIRS:
            a, b = _loose(getattr(self, lo)), _loose(getattr(self, hi))
            if a is None or b is None or (a.size > 1 and b.size > 1 and a.size != b.size):
                continue
            A, B = np.broadcast_arrays(a, b)
            bad = np.nonzero(A > B)[0]
            if bad.size:
                j = int(bad[0])
                raise InfeasibleLimitsError(
                    f"limits: {lo} > {hi} for channel {j} ({A[j]} > {B[j]})"
                )

    def resolve(self, nu: int, ny: int) -> ResolvedLimits:
        """Per-channel float vectors, validated against ``nu`` inputs and ``ny`` outputs."""
        vals = {}
        for name, size in (
            ("du_min", nu),
            ("du_max", nu),
            ("u_min", nu),
            ("u_max", nu),
            ("y_min", ny),
            ("y_max", ny),
        ):
            vals[name] = vector(getattr(self, name), size, f"limits.{name}", allow_inf=True)
        for lo, hi in _PAIRS:
            bad = np.nonzero(vals[lo] > vals[hi])[0]
            if bad.size:
                j = int(bad[0])
                raise InfeasibleLimitsError(
                    f"limits: {lo} > {hi} for channel {j} ({vals[lo][j]} > {vals[hi][j]})"
                )
        for name, wrong in (("du_min", vals["du_min"] > 0), ("du_max", vals["du_max"] < 0)):
            if np.any(wrong):
                raise InfeasibleLimitsError(
                    f"limits.{name}: expected du_min <= 0 <= du_max (holding the input must "
                    f"be allowed), found {vals[name]}"
                )
        return ResolvedLimits(
            **vals,
            soft_weight=positive_float(self.soft_weight, "limits.soft_weight"),
            y_hard=_hard_flags(self.y_hard, ny),
            y_from=_first_step(self.y_from),
        )


def _loose(value: Any) -> np.ndarray | None:
    """``value`` as a 1-D float array when it is plainly numeric, else None (checked later)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.ndim > 1 or np.isnan(arr).any():
        return None
    return arr.ravel()


def _first_step(value: Any) -> int:
    """``0`` for ``"auto"``, else the validated 1-based step."""
    if isinstance(value, str) and value == "auto":
        return 0
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or (
            value < 1):
        raise ConfigurationError(
            f"limits.y_from: expected 'auto' or an integer >= 1, found {value!r}"
        )
    return int(value)


def _hard_flags(value: Any, ny: int) -> np.ndarray:
    if isinstance(value, (bool, np.bool_)):
        return np.full(ny, bool(value))
    try:
        flags = list(value)
    except TypeError:
        flags = None
    if (
        flags is None
        or len(flags) != ny
        or not all(isinstance(f, (bool, np.bool_)) for f in flags)
    ):
        raise ConfigurationError(
            f"limits.y_hard: expected True, False or {ny} bools (one per output), "
            f"found {value!r}"
        )
    return np.array(flags, dtype=bool)


@dataclass(frozen=True)
class ResolvedLimits:
    """:class:`Limits` checked and expanded to one entry per channel (``inf`` where absent).

    Built by :meth:`Limits.resolve` for a given ``nu`` and ``ny``; the rows of the QP are
    formed from it. Attributes as in :class:`Limits`, with ``y_hard`` a boolean array of
    length ``ny`` and ``y_from`` 0 when the first limited step is found automatically.
    """

    du_min: np.ndarray
    du_max: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    soft_weight: float
    y_hard: np.ndarray
    y_from: int = 0  # 0: automatic

    @property
    def has_du(self) -> bool:
        """True when some increment has a finite lower or upper limit."""
        return bool(np.any(np.isfinite(self.du_min)) or np.any(np.isfinite(self.du_max)))

    @property
    def has_u(self) -> bool:
        """True when some input has a finite lower or upper limit."""
        return bool(np.any(np.isfinite(self.u_min)) or np.any(np.isfinite(self.u_max)))

    @property
    def y_channels(self) -> np.ndarray:
        """Indices of outputs with a finite limit (soft or hard)."""
        return np.nonzero(np.isfinite(self.y_min) | np.isfinite(self.y_max))[0]

    @property
    def soft_channels(self) -> np.ndarray:
        """Indices of outputs with a finite *soft* limit."""
        return self.y_channels[~self.y_hard[self.y_channels]]

    @property
    def hard_channels(self) -> np.ndarray:
        """Indices of outputs with a finite *hard* limit."""
        return self.y_channels[self.y_hard[self.y_channels]]

    def softened(self) -> ResolvedLimits:
        """The same limits with every output limit soft (the ladder's second rung)."""
        return ResolvedLimits(self.du_min, self.du_max, self.u_min, self.u_max, self.y_min,
                              self.y_max, self.soft_weight, np.zeros_like(self.y_hard),
                              self.y_from)

    @property
    def any(self) -> bool:
        """True when any increment, input or output is limited."""
        return self.has_du or self.has_u or self.y_channels.size > 0
