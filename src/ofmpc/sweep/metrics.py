r"""The metrics of one closed-loop run, computed from its :class:`~ofmpc.Trajectory`.

Over all outputs (sums for the integrals, worst case for the others):

``iae``, ``ise``
    :math:`\sum_k |e_k| dt` and :math:`\sum_k e_k^2 dt`, ``e = w - y_true``.
``overshoot``
    Largest excursion beyond the new level after a reference step, relative to the step
    (``0.1`` = 10 %); measured until the next change of the reference or a disturbance.
``settling_time``
    Longest time after a reference step until ``|e|`` stays within ``settle_band`` times
    the step (NaN when it never does before the next change of reference or disturbance).
``offset``
    Largest ``|mean(e)|`` over the last ``offset_window`` seconds of each phase in which the
    reference and the disturbances are constant (phases shorter than two windows are not
    judged); ``offset_free`` when it is at most ``offset_tol``.
``limit_activity``
    Fraction of steps whose applied ``u`` or ``du`` sits on a hard bound (within
    ``limit_tol`` relative to ``max(1, |bound|)``).
``hard_violation``, ``output_violation``
    Largest excess of the applied ``u``/``du`` over the hard limits and of ``y_true`` over
    the soft output limits; ``within_limits`` when they are at most ``limit_tol``
    (relative) and ``output_tol`` (absolute).  ``mpc_violation`` is the largest violation the
    controller's own verification found (``StepInfo.violation``).
``n_<status>``, ``n_path_<path>``, ``fallbacks``
    Steps per :class:`~ofmpc.Status` and per path; ``fallbacks = n_path_fallback``.
``step_median_us``, ``step_p99_us``
    Median and 99th percentile of the controller's step time; with ``wall_time`` and
    ``cpu_time`` of the whole run (timings: not reproducible, excluded from comparisons).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..solvers import Status
from ..stepinfo import PATHS
from ..trajectory import Trajectory

STATUS_COLUMNS = tuple(f"n_{s.value}" for s in Status)
PATH_COLUMNS = tuple(f"n_path_{p}" for p in PATHS)
METRIC_COLUMNS = (
    "iae",
    "ise",
    "overshoot",
    "settling_time",
    "offset",
    "offset_free",
    "limit_activity",
    "hard_violation",
    "output_violation",
    "mpc_violation",
    "within_limits",
    "fallbacks",
    *STATUS_COLUMNS,
    *PATH_COLUMNS,
)
TIMING_COLUMNS = ("step_median_us", "step_p99_us", "wall_time", "cpu_time")


def _phases(*signals: np.ndarray) -> list[int]:
    """Start indices of the phases in which all ``signals`` are constant (0 first)."""
    stacked = np.hstack(signals)
    change = np.nonzero(np.any(np.diff(stacked, axis=0) != 0, axis=1))[0] + 1
    return [0, *change.tolist()]


def _step_metrics(e: np.ndarray, w: np.ndarray, starts: list[int], dt: float, band: float):
    overshoot, settling = 0.0, 0.0
    ends = [*starts[1:], w.shape[0]]
    for k0, k1 in zip(starts[1:], ends[1:], strict=True):
        for j in range(w.shape[1]):
            delta = w[k0, j] - w[k0 - 1, j]  # 0 when the phase began with a disturbance
            if delta == 0:
                continue
            y_rel = -np.sign(delta) * e[k0:k1, j]  # > 0: beyond the new level
            overshoot = max(overshoot, float(max(y_rel.max(), 0.0)) / abs(delta))
            outside = np.nonzero(np.abs(e[k0:k1, j]) > band * abs(delta))[0]
            if outside.size and outside[-1] == k1 - k0 - 1:
                settling = np.nan
            elif outside.size and not np.isnan(settling):
                settling = max(settling, (outside[-1] + 1) * dt)
    return overshoot, settling


def _offset(e: np.ndarray, starts: list[int], dt: float, window: float) -> float:
    ends = [*starts[1:], e.shape[0]]
    span = max(int(round(window / dt)), 1)
    worst = 0.0
    for k0, k1 in zip(starts, ends, strict=True):
        if k1 - k0 >= 2 * span:  # a phase too short to settle is not judged
            worst = max(worst, float(np.max(np.abs(e[k1 - span : k1].mean(axis=0)))))
    return worst


def _limit_metrics(traj: Trajectory, limits: Any, rtol: float) -> tuple[float, float, float]:
    if limits is None:
        return 0.0, 0.0, 0.0
    lim = limits.resolve(traj.u.shape[1], traj.y.shape[1])
    active = np.zeros(len(traj), dtype=bool)
    hard = 0.0
    for sig, lo, hi in ((traj.u, lim.u_min, lim.u_max), (traj.du, lim.du_min, lim.du_max)):
        for bound, excess in ((hi, sig - hi), (lo, lo - sig)):
            finite = np.isfinite(bound)
            if not finite.any():
                continue
            tol = rtol * np.maximum(1.0, np.abs(bound[finite]))
            ex = excess[:, finite]
            active |= np.any(ex >= -tol, axis=1)
            hard = max(hard, float(np.max(ex / np.maximum(1.0, np.abs(bound[finite])))))
    out = 0.0
    for bound, excess in (
        (lim.y_max, traj.y_true - lim.y_max),
        (lim.y_min, lim.y_min - traj.y_true),
    ):
        finite = np.isfinite(bound)
        if finite.any():
            out = max(out, float(np.max(excess[:, finite])))
    return float(active.mean()), max(hard, 0.0), max(out, 0.0)


def compute(
    traj: Trajectory, limits: Any, settings: dict[str, float], mpc_violation: float = 0.0
) -> dict[str, Any]:
    """The metrics of :data:`METRIC_COLUMNS` and the step times of :data:`TIMING_COLUMNS`."""
    dt = float(traj.t[1] - traj.t[0]) if len(traj) > 1 else 1.0
    e = traj.e
    starts = _phases(traj.w, traj.input_disturbance, traj.output_disturbance)
    overshoot, settling = _step_metrics(e, traj.w, starts, dt, settings["settle_band"])
    offset = _offset(e, starts, dt, settings["offset_window"])
    activity, hard, out = _limit_metrics(traj, limits, settings["limit_tol"])
    row: dict[str, Any] = {
        "iae": float(np.abs(e).sum() * dt),
        "ise": float((e**2).sum() * dt),
        "overshoot": overshoot,
        "settling_time": settling,
        "offset": offset,
        "offset_free": bool(offset <= settings["offset_tol"]),
        "limit_activity": activity,
        "hard_violation": hard,
        "output_violation": out,
        "mpc_violation": float(mpc_violation),
        "within_limits": bool(hard <= settings["limit_tol"] and out <= settings["output_tol"]),
    }
    for s in Status:
        row[f"n_{s.value}"] = int(np.count_nonzero(traj.status == s.value))
    for p in PATHS:
        row[f"n_path_{p}"] = int(np.count_nonzero(traj.path == p))
    row["fallbacks"] = row["n_path_fallback"]
    st = traj.step_time[np.isfinite(traj.step_time)]
    row["step_median_us"] = float(np.median(st) * 1e6) if st.size else np.nan
    row["step_p99_us"] = float(np.percentile(st, 99) * 1e6) if st.size else np.nan
    return row
