r"""Open-loop simulation of an ARX model (paper eq. (2) with measured disturbances).

Private home of the recursion behind :meth:`ofmpc.ARXModel.simulate`:

.. math::

    y_k = \sum_{i=1}^{n} B_i u_{k-i} + \sum_{i=1}^{n} B^v_i v_{k-i}
          - \sum_{i=1}^{n} A_i y_{k-i}
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._arx_args import _past, _samples
from .exceptions import DimensionError


def simulate_arx(A: np.ndarray, B: np.ndarray, Bv: np.ndarray, u: Any, y_past: Any = None,
                 u_past: Any = None, v: Any = None, v_past: Any = None) -> np.ndarray:
    """Response ``y_0 .. y_{T-1}`` of the ARX arrays ``A``, ``B``, ``Bv`` to ``u`` and ``v``.

    Arguments and result as :meth:`ofmpc.ARXModel.simulate`, whose arrays are already checked.
    """
    n, ny, nu, nd = A.shape[0], A.shape[1], B.shape[2], Bv.shape[2]
    u_arr = _samples(u, nu, "u")
    T = u_arr.shape[0]
    v_arr = np.zeros((T, nd)) if v is None else _samples(v, nd, "v")
    if v_arr.shape[0] != T:
        raise DimensionError(f"v: expected {T} samples as u, found {v_arr.shape[0]}")
    yp = _past(y_past, (n, ny), "y_past")
    up = _past(u_past, (n, nu), "u_past")
    vp = _past(v_past, (n, nd), "v_past")
    ys = np.vstack([yp, np.zeros((T, ny))])
    us = np.vstack([up, u_arr])
    vs = np.vstack([vp, v_arr])
    for k in range(T):
        kk = k + n
        acc = np.zeros(ny)
        for i in range(1, n + 1):
            acc += (B[i - 1] @ us[kk - i] + Bv[i - 1] @ vs[kk - i]
                    - A[i - 1] @ ys[kk - i])
        ys[kk] = acc
    return ys[n:]
