"""Realising a python-control system for exact simulation: channels and their dead times.

Private helpers of :class:`ofmpc.plants.ControlPlant`: a (MIMO) transfer function becomes
one SISO realisation per nonzero element (a *channel*), and the ``delay`` argument becomes
one dead time per channel.
"""

from __future__ import annotations

import control
import numpy as np

from ._zoh_delay import _check_delay
from .exceptions import ConfigurationError


def _tf_realisation(sys: control.TransferFunction) -> tuple[np.ndarray, ...]:
    """State-space matrices of a (MIMO) transfer function, one SISO realisation per element.

    Exact, not minimal: python-control converts MIMO transfer functions only with slycot,
    so the SISO realisations (scipy) are stacked block-diagonally.  Each nonzero element
    ``(i, j)`` is one *channel*: a column of ``B`` (and of ``D``) that reads input ``j``
    and writes output ``i``, so that each element can carry its own dead time.

    Returns ``(A, B, C, D, channels)`` with ``B`` of shape ``(nx, nc)``, ``D`` of shape
    ``(ny, nc)`` and ``channels`` the ``(nc, 2)`` int array of ``(output, input)`` pairs.
    """
    ny, nu = sys.noutputs, sys.ninputs
    blocks = []
    for i in range(ny):
        for j in range(nu):
            if not np.any(sys.num[i][j]):
                continue  # a zero element adds nothing (and scipy warns on it)
            element = control.tf(sys.num[i][j], sys.den[i][j], sys.dt)
            ss = control.tf2ss(element)
            blocks.append((i, j, np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C),
                           float(ss.D[0, 0])))
    nx = sum(blk[2].shape[0] for blk in blocks)
    nc = len(blocks)
    A = np.zeros((nx, nx))
    B = np.zeros((nx, nc))
    C = np.zeros((ny, nx))
    D = np.zeros((ny, nc))
    start = 0
    for c, (i, _, a, b, cc, d) in enumerate(blocks):
        stop = start + a.shape[0]
        A[start:stop, start:stop] = a
        if a.shape[0]:
            B[start:stop, c] = b[:, 0]
            C[i, start:stop] = cc[0]
        D[i, c] = d
        start = stop
    channels = np.array([(i, j) for i, j, *_ in blocks], dtype=int).reshape(nc, 2)
    return A, B, C, D, channels


def _channel_delays(delay: object, sys: control.LTI, channels: np.ndarray | None,
                    continuous: bool) -> np.ndarray:
    """Dead time in samples of each channel.

    A channel is an input of a state-space system or an element of a transfer function;
    the forms of ``delay`` are those of ``arx_from_control``.
    """
    ny, nu = sys.noutputs, sys.ninputs
    per = _check_delay(delay, ny, nu, continuous)  # (ny, nu)
    if channels is not None:
        return per[channels[:, 0], channels[:, 1]]
    if np.any(per != per[0]):
        raise ConfigurationError(
            f"delay: a StateSpace plant takes one dead time per input (a number or shape "
            f"({nu},)), found a per-element array {per.tolist()}; give a TransferFunction"
        )
    return per[0]
