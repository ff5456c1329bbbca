r"""Measured disturbances ``v`` in the predictor: history slots, free response, preview.

A model with ``nd`` measured disturbances (:class:`~ofmpc.ARXModel`'s ``Bv``) predicts

.. math::

    \hat y = M h_k + G \Delta u + P \delta v

where the history ``h_k`` carries the measured ``v_k`` (and the past values the
increments need), so the free response ``f = M h_k`` already holds the disturbance's
effect with ``v`` held at ``v_k`` over the horizon: a constant disturbance needs nothing
else.  A *preview* of future values ``v_{k+1}, v_{k+2}, ...`` adds ``P \delta v``
(:func:`preview_response`), with ``\delta v_j = v_{k+j} - v_k`` (``j = 1 .. N-1``; a
disturbance has no direct feedthrough, so ``v_{k+N}`` does not reach ``y_{k+N}``).  ``P``
is the model's plain forced response to ``v``: in the incremental form the increments of
``\delta v`` propagate from zero, and with a noise filter ``T`` the filter cancels
(``T \cdot (\text{model} \cdot \delta v / T)``, linear and time-invariant from rest).

The preview's ``\delta v`` has slots in the history too, with ``P`` as their columns of
``M``: so ``f = M h`` is the whole known part of the prediction, and everything built on
``M`` (the folded maps of the unconstrained plan, the soft output limits' bounds, the
fast path's limit rows, the recorded ``y_pred``) includes the preview without a change.
:meth:`~ofmpc.Predictor.measure` rewrites them every step (zeros without a preview: ``v``
held at ``v_k``).

History slots, after those of :class:`~ofmpc.Predictor` (which keep their layout)::

    [..., v_k, v_{k-1}, ..., v_{k-n},  v^f_{k-1}, ..., v^f_{k-p},  dv_1, ..., dv_{N-1}]

the filtered part only with a noise filter (``p = max(n, m)``, as for ``y^f``;
``v^f_k = v_k - sum_i t_i v^f_{k-i}`` is folded into ``M``), ``dv_j`` the preview's
``\delta v_j``.  ``measure`` with ``v=None`` holds the last value (``v_k = v_{k-1}``): a
step without a new measurement of ``v``.

This module holds the functions :class:`~ofmpc.Predictor` calls; they read the
predictor's attributes (``n, ny, nd, N, form, T, model``) and import nothing above them.
"""

from __future__ import annotations

import reprlib
from typing import Any, cast

import numpy as np

from ._runtime import FINITE_MESSAGE, signal
from ._validation import all_bounded, as_float_array
from .exceptions import ConfigurationError, MeasurementError


# -- layout --------------------------------------------------------------------------------
def steady(pred: Any, v: np.ndarray | None) -> np.ndarray:
    """The ``v`` slots of a history at rest at ``v`` (zeros for ``None``), no preview."""
    if not pred.nd:
        return np.zeros(0)
    vk = np.zeros(pred.nd) if v is None else np.asarray(v, dtype=float)
    parts = [np.tile(vk, pred.n + 1)]
    if pred._p:
        parts.append(np.tile(vk / pred.T.sum(), pred._p))
    parts.append(np.zeros((pred.N - 1) * pred.nd))
    return np.concatenate(parts)


def measure(pred: Any, h: np.ndarray, out: np.ndarray, v: np.ndarray | None,
            primed: bool, v_preview: np.ndarray | None = None) -> None:
    """Write the ``v`` slots of ``out`` from ``h`` with ``v_k`` shifted in (``None``: held).

    ``v_preview`` (validated rows ``v_{k+1}, ...``) fills the preview slots; ``None``
    zeros them.  ``out`` holds a copy of ``h``'s slots after those of the outputs (as
    :meth:`~ofmpc.Predictor.measure` leaves it).
    """
    nd, o = pred.nd, pred._vo
    if primed and not pred._p:  # the common case: shift the values (out = h here already)
        end = o + (pred.n + 1) * nd
        out[o + nd : end] = h[o : end - nd]
        if v is not None:
            out[o : o + nd] = v
    else:
        _measure_values(pred, h, out, v, primed)
    start = o + (pred.n + 1 + pred._p) * nd  # the preview slots, last in the history
    if v_preview is None or v_preview.shape[0] == 0:
        out[start:] = 0.0
    else:
        out[start:] = _deviations(pred, v_preview, out[o : o + nd])


def _deviations(pred: Any, fut: np.ndarray, vk: np.ndarray) -> np.ndarray:
    """``v_{k+j} - v_k``, ``j = 1 .. N-1``, stacked; a short preview holds its last row."""
    rows = np.minimum(np.arange(1, pred.N), fut.shape[0]) - 1
    return (fut[rows] - vk).reshape(-1)


def _measure_values(pred: Any, h: np.ndarray, out: np.ndarray, v: np.ndarray | None,
                    primed: bool) -> None:
    nd, n, o = pred.nd, pred.n, pred._vo
    raw = out[o : o + (n + 1) * nd].reshape(n + 1, nd)
    old = h[o : o + (n + 1) * nd].reshape(n + 1, nd).copy()
    vk = old[0] if v is None else v
    p, t = pred._p, pred.T
    if p:
        f0 = o + (n + 1) * nd
        vf = out[f0 : f0 + p * nd].reshape(p, nd)
        old_f = h[f0 : f0 + p * nd].reshape(p, nd).copy()
    if not primed:
        raw[:] = vk
        if p:
            vf[:] = vk / t.sum()
        return
    if p:  # v^f_{k-1} = v_{k-1} - sum_i t_i v^f_{k-1-i}
        vf[1:] = old_f[:-1]
        vf[0] = old[0] - t[1:] @ old_f[: t.size - 1]
    raw[1:] = old[:-1]
    raw[0] = vk


# -- maps (built once) ---------------------------------------------------------------------
def free_response_columns(pred: Any) -> np.ndarray:
    """The columns of ``M`` for the ``v`` slots (values, filtered values, preview).

    The response of the predictions to the ``v`` slots with every other slot zero; ``M``
    is linear in ``h``, so these columns complete it.
    """
    values = _value_columns(pred)
    return np.hstack([values, preview_map(pred)])


def _value_columns(pred: Any) -> np.ndarray:
    n, ny, nd, N = pred.n, pred.ny, pred.nd, pred.N
    Bv, A = pred.model.Bv, pred.model.A
    p, t, m = pred._p, pred.T, pred.T.size - 1
    size = (n + 1) * nd + p * nd
    basis = np.eye(size)
    v_raw = basis[: (n + 1) * nd].reshape(n + 1, nd, size)  # v_raw[i] = v_{k-i}
    if pred.form == "positional":
        vs = {-i: v_raw[i] for i in range(n)}
        for j in range(1, N):
            vs[j] = v_raw[0]
        ys: dict[int, np.ndarray] = {-i: np.zeros((ny, size)) for i in range(n)}
        out = np.empty((N, ny, size))
        for j in range(1, N + 1):
            ys[j] = _total(Bv[i - 1] @ vs[j - i] - A[i - 1] @ ys[j - i] for i in range(1, n + 1))
            out[j - 1] = ys[j]
        return out.reshape(N * ny, size)
    if p:  # the filtered disturbance v^f = v / T, past from its slots
        vf_past = basis[(n + 1) * nd :].reshape(p, nd, size)
        vf = {-i: vf_past[i - 1] for i in range(1, p + 1)}
    else:  # T = 1: v^f = v
        vf = {-i: v_raw[i] for i in range(1, n + 1)}
    for j in range(0, N):  # v_{k+j} = v_k (held), filtered by 1/T
        vf[j] = v_raw[0] - sum(t[i] * vf[j - i] for i in range(1, m + 1))
    dv = {j: vf[j] - vf[j - 1] for j in range(1 - n, N)}
    dy: dict[int, np.ndarray] = {j: np.zeros((ny, size)) for j in range(1 - n, 1)}
    yf = {j: np.zeros((ny, size)) for j in range(-m, 1)}
    for j in range(1, N + 1):  # eq. (11), (15)-(17): only the disturbance moves
        dy[j] = _total(Bv[i - 1] @ dv[j - i] - A[i - 1] @ dy[j - i] for i in range(1, n + 1))
        yf[j] = yf[j - 1] + dy[j]
    out = np.empty((N, ny, size))
    for j in range(1, N + 1):
        out[j - 1] = sum(t[i] * yf[j - i] for i in range(m + 1))
    return out.reshape(N * ny, size)


def preview_map(pred: Any) -> np.ndarray:
    r"""``P``: the predictions' response to ``\delta v_j = v_{k+j} - v_k``, ``j = 1..N-1``.

    Shape ``(N ny, (N - 1) nd)``: eq. (4) run from rest with only ``v`` moving.
    """
    n, ny, nd, N = pred.n, pred.ny, pred.nd, pred.N
    Bv, A = pred.model.Bv, pred.model.A
    cols = (N - 1) * nd
    basis = np.eye(cols).reshape(N - 1, nd, cols) if cols else np.zeros((0, nd, 0))
    zero_v, zero_y = np.zeros((nd, cols)), np.zeros((ny, cols))
    vs = {j: (basis[j - 1] if 1 <= j <= N - 1 else zero_v) for j in range(1 - n, N)}
    ys = {j: zero_y for j in range(1 - n, 1)}
    out = np.empty((N, ny, cols))
    for j in range(1, N + 1):
        ys[j] = _total(Bv[i - 1] @ vs[j - i] - A[i - 1] @ ys[j - i] for i in range(1, n + 1))
        out[j - 1] = ys[j]
    return out.reshape(N * ny, cols)


def preview_response(pred: Any, v_future: Any, h: np.ndarray) -> np.ndarray:
    """The extra free response of a preview ``v_{k+1}, ...`` (rows), shape ``(N ny,)``.

    ``h`` is the history after :meth:`~ofmpc.Predictor.measure` (it holds ``v_k``).  A
    preview shorter than ``N - 1`` rows holds its last row; ``None`` or an empty preview
    gives zeros (``v`` held at ``v_k``, already in ``f = M h``).
    """
    out = np.zeros(pred.N * pred.ny)
    if v_future is None:
        return out
    fut = preview_signal(v_future, pred.nd, "v_preview")
    if fut.shape[0] == 0 or pred.N == 1:
        return out
    return pred.Pv @ _deviations(pred, fut, h[pred._vo : pred._vo + pred.nd])


# -- state-space models (ofmpc.statespace) -------------------------------------------------
def statespace_columns(pred: Any) -> np.ndarray:
    """A state-space predictor's columns of ``M`` for ``[v_k, v_{k-1}]`` and the preview.

    ``dv_k = v_k - v_{k-1}`` moves ``y_{k+j}`` by ``S^v_j dv_k`` (the step response of
    ``v``); the preview's ``v_{k+j} - v_k`` by the Markov parameters ``C A^(l-1) Bv``.
    """
    A, C, Bv = pred.model.A, pred.model.C, pred.model.Bv
    N, ny, nd = pred.N, pred.ny, pred.nd
    H = np.zeros((N, ny, nd))  # H[m] = C A^m Bv
    Ap = np.eye(pred.nx)
    for m in range(N):
        H[m] = C @ Ap @ Bv
        Ap = Ap @ A
    S = np.cumsum(H, axis=0)  # S[j-1] = sum_{m<j} C A^m Bv
    out = np.zeros((N, ny, (N + 1) * nd))
    out[:, :, :nd], out[:, :, nd : 2 * nd] = S, -S
    for j in range(1, N):  # preview slot j: v_{k+j} - v_k reaches y_{k+l}, l > j
        for l in range(j + 1, N + 1):
            out[l - 1, :, (j + 1) * nd : (j + 2) * nd] = H[l - j - 1]
    return out.reshape(N * ny, (N + 1) * nd)


def statespace_measure(pred: Any, h: np.ndarray, out: np.ndarray, v: np.ndarray | None,
                       primed: bool, v_preview: np.ndarray | None) -> None:
    """A state-space predictor's ``v`` slots: ``[v_k, v_{k-1}]``, then the preview."""
    o, nd = pred._vo, pred.nd
    old = h[o : o + nd].copy()
    vk = old if v is None else v
    out[o + nd : o + 2 * nd] = old if primed else vk
    out[o : o + nd] = vk
    slots = out[o + 2 * nd :]
    if v_preview is None or v_preview.shape[0] == 0:
        slots[:] = 0.0
    else:
        slots[:] = _deviations(pred, v_preview, vk)


# -- construction ----------------------------------------------------------------------------
def disturbance_columns(which: Any, total: int) -> list[int]:
    """Validated ``disturbance_inputs``: distinct input indices, leaving one input at least."""
    if which is None:
        return []
    items = [which] if isinstance(which, (int, np.integer)) else list(which)
    for j in items:
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 0 <= j < total:
            raise ConfigurationError(
                f"disturbance_inputs: expected indices of the system's inputs (0 .. "
                f"{total - 1}), found {which!r}"
            )
    if len(set(items)) != len(items) or len(items) >= total:
        raise ConfigurationError(
            f"disturbance_inputs: expected distinct indices leaving at least one manipulated "
            f"input of the {total}, found {which!r}"
        )
    return [int(j) for j in items]



# -- run-time validation -------------------------------------------------------------------
def measured_disturbance(pred: Any, v: Any, v_preview: Any) -> dict[str, np.ndarray]:
    """The validated ``v``/``v_preview`` of a control step as keywords for ``measure``.

    Empty when both are ``None`` (so a predictor without them is called as before).
    Raises :class:`MeasurementError` naming the argument; nothing is changed.
    """
    out: dict[str, np.ndarray] = {}
    if v is None and v_preview is None:
        return out
    nd = int(getattr(pred, "nd", 0))
    if v is not None:
        out["v"] = disturbance_signal(v, nd, "v")
    if v_preview is not None:
        out["v_preview"] = preview_signal(v_preview, nd, "v_preview")
    return out


def disturbance_signal(value: Any, nd: int, name: str = "v") -> np.ndarray:
    """A measured ``v_k`` as a float vector ``(nd,)``; :class:`MeasurementError` otherwise."""
    if not nd:
        raise MeasurementError(
            f"{name}: this controller's model has no measured disturbances (nd = 0); give "
            "the model bv=/Bv= (or ARXModel.from_control(..., disturbance_inputs=...))"
        )
    return signal(value, nd, name)  # the checks (and fast paths) of y and u_applied


def preview_signal(value: Any, nd: int, name: str = "v_preview") -> np.ndarray:
    """A preview ``v_{k+1}, ...`` as a float array ``(K, nd)``; :class:`MeasurementError`."""
    if not nd:
        raise MeasurementError(
            f"{name}: this controller's model has no measured disturbances (nd = 0)"
        )
    try:
        arr = as_float_array(value, name)
    except ValueError as exc:
        raise MeasurementError(str(exc)) from exc
    if arr.ndim == 1 and nd == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != nd:
        raise MeasurementError(
            f"{name}: expected a preview of shape (K, {nd}) (rows v_(k+1), v_(k+2), ...), "
            f"found {arr.shape}"
        )
    if not all_bounded(arr):
        raise MeasurementError(f"{name}: {FINITE_MESSAGE}, found {reprlib.repr(arr)}")
    return arr


def _total(terms: Any) -> np.ndarray:
    """``sum(terms)`` of arrays, typed as one (0 when there are none, as ``sum``'s)."""
    return cast(np.ndarray, sum(terms))
