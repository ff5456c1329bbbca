"""The free-response map ``M`` of a predictor with a noise filter ``T`` (construction only).

The derivation is in :mod:`ofmpc.predictor`'s module docstring ("Noise filter"): eq.
(11)-(17) on the filtered past, then multiplied by ``T``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .predictor import Predictor

__all__ = ["filtered_free_response"]


def filtered_free_response(pred: Predictor) -> np.ndarray:
    """``M`` of the predictor ``pred`` with a noise filter (the predictor's module docstring).

    Eq. (11)-(17) on the filtered past, future ``u`` held at ``u_{k-1}`` (``du = 0``),
    then multiplied by ``T``.
    """
    n, N, ny, nu = pred.n, pred.N, pred.ny, pred.nu
    t, m = pred.T, pred.T.size - 1
    H = pred.history_size
    basis = np.eye(H)
    y_hist, u_hist = pred.split_history(basis)
    raw = pred.raw_size
    yf_past = basis[raw : raw + pred._p * ny].reshape(pred._p, ny, H)
    uf_past = basis[raw + pred._p * ny :].reshape(pred._q, nu, H)
    yf = {-i: yf_past[i - 1] for i in range(1, pred._p + 1)}  # time offset -> y^f
    uf = {-i: uf_past[i - 2] for i in range(2, pred._q + 2)}
    yf[0] = y_hist[0] - sum(t[i] * yf[-i] for i in range(1, m + 1))
    uf[-1] = u_hist[0] - sum(t[i] * uf[-1 - i] for i in range(1, m + 1))
    for j in range(N):  # free response: u_{k+j} = u_{k-1}, filtered by 1/T
        uf[j] = u_hist[0] - sum(t[i] * uf[j - i] for i in range(1, m + 1))
    du = {j: uf[j] - uf[j - 1] for j in range(1 - n, N)}
    dy = {j: yf[j] - yf[j - 1] for j in range(1 - n, 1)}
    A, B = pred.model.A, pred.model.B
    for j in range(1, N + 1):  # eq. (11), (15)-(17) in the filtered domain
        acc = np.zeros((ny, H))
        for i in range(1, n + 1):
            acc += B[i - 1] @ du[j - i] - A[i - 1] @ dy[j - i]
        dy[j] = acc
        yf[j] = yf[j - 1] + acc
    out = np.empty((N, ny, H))
    for j in range(1, N + 1):
        out[j - 1] = sum(t[i] * yf[j - i] for i in range(m + 1))
    return out.reshape(N * ny, H)
