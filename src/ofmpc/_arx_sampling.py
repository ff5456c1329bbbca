r"""Sampling python-control systems into per-row ARX polynomials (eq. (4)).

Private machinery of :func:`ofmpc.conversion.arx_from_control`: polynomial helpers, the
per-element sampling of a ``TransferFunction`` (common denominator per output row) and
the Markov-parameter numerators of a ``StateSpace`` system, with fractional input delays
(:func:`ofmpc.conversion.zoh_fractional`).
"""

from __future__ import annotations

import control
import numpy as np

from ._zoh_delay import _zoh, zoh_fractional
from .exceptions import ConfigurationError, NonFiniteError

# |b_0| below this fraction of the element's coefficient scale counts as zero (round-off).
_FEEDTHROUGH_RTOL = 1e-12
# Two monic denominators whose coefficients differ by less than this (relative) are the same.
_SAME_DEN_RTOL = 1e-9


def _trim(p: np.ndarray) -> np.ndarray:
    """Drop exact leading zeros of a polynomial (descending powers); ``[0.]`` if all zero."""
    nz = np.flatnonzero(p)
    return p[nz[0] :] if nz.size else np.zeros(1)


def _pad(p: np.ndarray, length: int) -> np.ndarray:
    """Left-pad a polynomial (descending powers) with zeros to ``length`` coefficients."""
    return np.concatenate([np.zeros(length - p.size), p])


def _normalise(num: object, den: object, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Monic denominator and numerator padded to the same length (descending powers).

    For a discrete element the returned arrays are also the coefficients in powers of
    :math:`z^{-1}`: ``den = [1, a_1, ..., a_m]``, ``num = [b_0, b_1, ..., b_m]``.
    """
    num = _trim(np.atleast_1d(np.asarray(num, dtype=float)).ravel())
    den = _trim(np.atleast_1d(np.asarray(den, dtype=float)).ravel())
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise NonFiniteError(f"sys {where} has NaN or infinite coefficients")
    if den[0] == 0.0:
        raise ConfigurationError(f"sys {where} has a zero denominator")
    if num.size > den.size:
        raise ConfigurationError(
            f"sys {where} is improper (numerator degree {num.size - 1} > denominator degree "
            f"{den.size - 1}); it is not causal"
        )
    if not np.any(num):
        return np.zeros(1), np.ones(1)  # a zero element does not add its poles to the row
    return _pad(num, den.size) / den[0], den / den[0]


def _feedthrough_error(where: str) -> ConfigurationError:
    return ConfigurationError(
        f"sys {where} has direct feedthrough (nonzero b_0 / D: y_k would depend on u_k). "
        "ARX models in ofmpc are strictly proper (eq. (2) has no b_0 term); ZOH sampling of a "
        "strictly proper continuous system is fine. Remove the feedthrough or add a delay "
        "of one sample to the discrete system."
    )


def _same_poly(p: np.ndarray, q: np.ndarray) -> bool:
    if p.size != q.size:
        return False
    scale = max(1.0, float(np.max(np.abs(p))), float(np.max(np.abs(q))))
    return bool(np.max(np.abs(p - q)) <= _SAME_DEN_RTOL * scale)


def _tf_element(sys: control.TransferFunction, i: int, j: int, dt: float, continuous: bool,
                phi: float = 0.0):
    """Discrete ``(num0, num1, den)`` of element ``(i, j)``, normalised.

    ``b_0`` is checked and zeroed.  ``num1`` is the part delayed by one more sample
    (fractional delay ``phi``, :func:`zoh_fractional`; zero for ``phi = 0``).
    """
    where = f"element (output {i}, input {j})"
    num, den = _normalise(sys.num[i][j], sys.den[i][j], where)
    if continuous:
        if num[0] != 0.0:
            raise _feedthrough_error(where)
        if not np.any(num):
            return num, np.zeros_like(num), den
        if phi > 0.0:
            ss = control.tf2ss(control.tf(num, den))
            a, n0, n1 = _sampled_numerators(
                np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C), dt, phi
            )
            return n0[0, 0], n1[0, 0], a
        # ZOH sampling acts element by element (it is linear in G), so sampling each SISO
        # element is exact for the MIMO system; control.c2d is SISO-only for TFs without slycot.
        sampled = control.c2d(control.tf(num, den), dt, method="zoh")
        num, den = _normalise(sampled.num[0][0], sampled.den[0][0], where)
        num[0] = 0.0  # exact for ZOH of a strictly proper system; removes round-off
        return num, np.zeros_like(num), den
    scale = float(np.max(np.abs(num)))
    if abs(num[0]) > _FEEDTHROUGH_RTOL * scale:
        raise _feedthrough_error(where)
    num[0] = 0.0
    return num, np.zeros_like(num), den


def _sampled_numerators(A: np.ndarray, B: np.ndarray, C: np.ndarray, dt: float, phi: float):
    """``(a, num0, num1)``: ``det(zI - Phi)`` and the numerators of the two input terms.

    The numerators have shape ``(ny, nu, nx + 1)`` (powers of ``z^-1``), for the two input
    terms of :func:`zoh_fractional`, computed by Markov parameters (see
    :func:`_markov_numerators`).
    """
    Phi, G0, G1 = zoh_fractional(A, B, dt, phi)
    a = np.real(np.poly(Phi)) if Phi.shape[0] else np.ones(1)
    return a, _markov_numerators(Phi, G0, C, a), _markov_numerators(Phi, G1, C, a)


def _markov_numerators(Phi: np.ndarray, Gamma: np.ndarray, C: np.ndarray, a: np.ndarray):
    """``Bt_k = sum_{j<k} a_j C Phi^{k-j-1} Gamma`` (k = 1..nx), shape ``(ny, nu, nx + 1)``."""
    nx = Phi.shape[0]
    H = np.empty((nx, C.shape[0], Gamma.shape[1]))
    CP = C.copy()
    for k in range(nx):  # H[k] = C Phi^k Gamma
        H[k] = CP @ Gamma
        CP = CP @ Phi
    num = np.zeros((C.shape[0], Gamma.shape[1], nx + 1))
    for k in range(1, nx + 1):
        num[:, :, k] = sum(a[j] * H[k - j - 1] for j in range(k))
    return num


def _rows_from_tf(sys: control.TransferFunction, dt: float, continuous: bool,
                  phis: np.ndarray | None = None):
    """Per output row: common monic denominator ``D_i`` and the scaled numerators (eq. (4)).

    Returns ``(D_i, nums0, nums1)`` with ``nums1`` the parts delayed by one more sample.
    """
    ny, nu = sys.noutputs, sys.ninputs
    phis = np.zeros((ny, nu)) if phis is None else phis
    rows = []
    for i in range(ny):
        elements = [_tf_element(sys, i, j, dt, continuous, float(phis[i, j])) for j in range(nu)]
        distinct: list[np.ndarray] = []
        which: list[int] = []
        for _, _, den in elements:
            for p, known in enumerate(distinct):
                if _same_poly(den, known):
                    which.append(p)
                    break
            else:
                distinct.append(den)
                which.append(len(distinct) - 1)
        row_den = np.ones(1)
        for den in distinct:
            row_den = np.polymul(row_den, den)
        nums = np.zeros((2, nu, row_den.size))
        for j, (num0, num1, _) in enumerate(elements):
            for part, num in enumerate((num0, num1)):
                scaled = num
                for q, den in enumerate(distinct):
                    if q != which[j]:
                        scaled = np.polymul(scaled, den)
                nums[part, j] = _pad(scaled, row_den.size)
        rows.append((row_den, nums[0], nums[1]))
    return rows


def _rows_from_ss(sys: control.StateSpace, dt: float, continuous: bool,
                  phis: np.ndarray | None = None):
    """Common denominator ``det(zI - Phi)`` and numerators from Markov parameters.

    With ``a(z) = det(zI - Phi) = z^m + a_1 z^{m-1} + ... + a_m`` (``a_0 = 1``) and Markov
    parameters ``H_k = C Phi^{k-1} Gamma``, the transfer matrix is
    ``G(z) = (sum_k Bt_k z^{-k}) / (1 + sum_k a_k z^{-k})`` with
    ``Bt_k = sum_{j=0}^{k-1} a_j H_{k-j}`` (k = 1..m); exact by Cayley-Hamilton.  With
    fractional delays ``phis`` (per element) each element takes the numerators of its own
    ``Gamma_0`` and ``Gamma_1`` (:func:`zoh_fractional`); ``Phi`` is the same for all.
    """
    A = np.asarray(sys.A, dtype=float)
    Bm = np.asarray(sys.B, dtype=float)
    C = np.asarray(sys.C, dtype=float)
    D = np.asarray(sys.D, dtype=float)
    for label, mat in (("A", A), ("B", Bm), ("C", C), ("D", D)):
        if not np.all(np.isfinite(mat)):
            raise NonFiniteError(f"sys.{label} contains NaN or infinity")
    ny, nu = D.shape
    nx = A.shape[0]
    phis = np.zeros((ny, nu)) if phis is None else phis
    if continuous and nx:
        Phi, Gamma = _zoh(A, Bm, dt)
    else:
        Phi, Gamma = A, Bm
    a = np.real(np.poly(Phi)) if nx else np.ones(1)
    H = np.empty((nx, ny, nu))
    CP = C.copy()
    for k in range(nx):  # H[k] = C Phi^k Gamma
        H[k] = CP @ Gamma
        CP = CP @ Phi
    scale = max(float(np.max(np.abs(D), initial=0.0)), float(np.max(np.abs(H), initial=0.0)))
    big = np.argwhere(np.abs(D) > _FEEDTHROUGH_RTOL * scale)
    if big.size:
        i, j = big[0]
        raise _feedthrough_error(f"element (output {i}, input {j}) (D[{i}, {j}] = {D[i, j]:g})")
    num0 = _markov_numerators(Phi, Gamma, C, a)
    num1 = np.zeros_like(num0)
    for phi in np.unique(phis[phis > 0]):
        _, n0, n1 = _sampled_numerators(A, Bm, C, dt, float(phi))
        mask = phis == phi
        num0[mask], num1[mask] = n0[mask], n1[mask]
    return [(a, num0[i], num1[i]) for i in range(ny)]
