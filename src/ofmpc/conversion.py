r"""Conversion between python-control systems and ofmpc's ARX coefficient arrays.

The ARX model of the paper, eq. (4) and (7), is

.. math::

    \mathbf{y}_k = \sum_{i=1}^{n} \mathbf{B}_i \mathbf{u}_{k-i}
                  - \sum_{i=1}^{n} \mathbf{A}_i \mathbf{y}_{k-i}

with :math:`\mathbf{A}_i` of shape ``(ny, ny)`` and :math:`\mathbf{B}_i` of shape ``(ny, nu)``
(eq. (6)). In ofmpc the coefficients are stored as arrays ``A`` of shape ``(n, ny, ny)`` and ``B``
of shape ``(n, ny, nu)`` with ``A[i-1]`` :math:`= \mathbf{A}_i` and ``B[i-1]``
:math:`= \mathbf{B}_i`. There is no :math:`\mathbf{B}_0` term: the model is strictly proper,
:math:`\mathbf{y}_k` does not depend on :math:`\mathbf{u}_k`.

Example (paper eq. (33) -> (34)): :math:`1/(s^2 + 2s + 1)` sampled with a zero-order hold at
0.1 s gives ``A[:, 0, 0] = [-1.8097, 0.8187]`` and ``B[:, 0, 0] = [0.004679, 0.004377]``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import control
import numpy as np
import scipy.linalg

from .exceptions import ConfigurationError, DimensionError, NonFiniteError

__all__ = ["arx_dc_gain", "arx_from_control", "tf_from_arx", "zoh_fractional"]

# |b_0| below this fraction of the element's coefficient scale counts as zero (round-off).
_FEEDTHROUGH_RTOL = 1e-12
# Two monic denominators whose coefficients differ by less than this (relative) are the same.
_SAME_DEN_RTOL = 1e-9
# A matrix whose condition number exceeds this is treated as singular.
_SINGULAR_COND = 1e12
# A delay within this many samples of an integer is that integer (float round-off).
_DELAY_SNAP = 1e-12

_LTI = (control.StateSpace, control.TransferFunction)


# --------------------------------------------------------------------------- validation helpers


def _check_dt(dt: object, name: str = "dt") -> float:
    """Return ``dt`` as a positive finite float or raise :class:`ConfigurationError`."""
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise ConfigurationError(
            f"{name} must be a positive number (sampling period in s), got {dt!r}"
        )
    value = float(dt)
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigurationError(f"{name} must be a positive finite number, got {dt!r}")
    return value


def _check_system(sys: object, name: str = "sys") -> None:
    """Raise :class:`ConfigurationError` unless ``sys`` is a python-control LTI system."""
    if not isinstance(sys, _LTI):
        raise ConfigurationError(
            f"{name} must be a python-control StateSpace or TransferFunction, "
            f"got {type(sys).__name__}"
        )


def _resolve_dt(sys: control.LTI, dt: object, name: str = "sys") -> tuple[float, bool]:
    """Sampling period to use for ``sys`` and whether ``sys`` is continuous.

    Parameters
    ----------
    sys
        A python-control system.
    dt
        The ``dt`` argument the caller gave (``None`` if not given).
    name
        Name of the system argument, for messages.

    Returns
    -------
    tuple of (float, bool)
        The sampling period and ``True`` when ``sys`` is continuous (to be discretised).
    """
    if control.isctime(sys, strict=True):
        if dt is None:
            raise ConfigurationError(
                f"{name} is continuous-time: give dt (the sampling period of the ZOH "
                "discretisation)"
            )
        return _check_dt(dt), True
    if control.isdtime(sys, strict=True):
        if sys.dt is True:
            if dt is None:
                raise ConfigurationError(
                    f"{name} is discrete-time with an unspecified sampling period (dt=True): "
                    "give dt"
                )
            return _check_dt(dt), False
        sys_dt = float(sys.dt)
        if dt is None:
            return sys_dt, False
        value = _check_dt(dt)
        if not math.isclose(value, sys_dt, rel_tol=1e-12, abs_tol=0.0):
            raise ConfigurationError(
                f"dt={value!r} does not match the sampling period of the discrete {name} "
                f"(sys.dt={sys_dt!r}): leave dt out to use sys.dt={sys_dt!r}; a discrete "
                f"system is not resampled, so for another period give {name} in continuous "
                f"time (it is then discretised exactly at dt)"
            )
        return value, False
    raise ConfigurationError(
        f"{name} has an unspecified timebase (dt=None); create it with dt=0 (continuous) "
        "or dt>0 (discrete)"
    )


def _check_arx(A: object, B: object) -> tuple[np.ndarray, np.ndarray]:
    r"""Validate ARX coefficient arrays and return them as float arrays.

    Parameters
    ----------
    A
        Array of shape ``(n, ny, ny)``, ``A[i-1]`` the matrix :math:`\mathbf{A}_i` of eq. (6).
    B
        Array of shape ``(n, ny, nu)``, ``B[i-1]`` the matrix :math:`\mathbf{B}_i` of eq. (6).

    Returns
    -------
    tuple of numpy.ndarray
        ``(A, B)`` as new float arrays.
    """
    try:
        A = np.array(A, dtype=float)
        B = np.array(B, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"A and B must be numeric arrays: {exc}") from None
    if A.ndim != 3 or A.shape[1] != A.shape[2] or A.shape[0] < 1 or A.shape[1] < 1:
        raise DimensionError(f"A must have shape (n, ny, ny) with n, ny >= 1, got {A.shape}")
    n, ny = A.shape[0], A.shape[1]
    if B.ndim != 3 or B.shape[0] != n or B.shape[1] != ny or B.shape[2] < 1:
        raise DimensionError(
            f"B must have shape (n, ny, nu) = ({n}, {ny}, nu) to match A {A.shape}, got {B.shape}"
        )
    if not np.all(np.isfinite(A)):
        raise NonFiniteError("A contains NaN or infinity")
    if not np.all(np.isfinite(B)):
        raise NonFiniteError("B contains NaN or infinity")
    return A, B


def _check_delay(delay: object, ny: int, nu: int, continuous: bool = False) -> np.ndarray:
    """Input dead times in samples as an ``(ny, nu)`` float array.

    ``None`` -> no delay; a number -> every element; a length-``nu`` sequence -> per input;
    an ``(ny, nu)`` array -> per element.  Non-integer delays (a fractional part of a
    sample) are accepted for a continuous system only, where the exact sampled model
    exists (:func:`zoh_fractional`); a value within ``1e-12`` of an integer is that integer
    (``0.3 / 0.1`` is 3 samples, not 2.9999999999999996).
    """
    if delay is None:
        return np.zeros((ny, nu))
    if isinstance(delay, bool) or isinstance(delay, str):
        raise ConfigurationError(f"delay must be a non-negative number of samples, got {delay!r}")
    if isinstance(delay, numbers.Real):
        arr = np.full((ny, nu), float(delay))
    else:
        if not isinstance(delay, (Sequence, np.ndarray)):
            raise ConfigurationError(
                "delay must be a number, a sequence of nu numbers or an (ny, nu) array "
                f"(samples), got {type(delay).__name__}"
            )
        raw = np.asarray(delay)
        if raw.dtype.kind not in "iuf":
            raise ConfigurationError(f"delay must hold numbers (samples), got dtype {raw.dtype}")
        if raw.shape == (nu,):
            arr = np.broadcast_to(raw, (ny, nu)).astype(float)
        elif raw.shape == (ny, nu):
            arr = raw.astype(float)
        else:
            raise DimensionError(
                f"delay must be a number, have shape (nu,) = ({nu},) or (ny, nu) = ({ny}, {nu}), "
                f"got shape {raw.shape}"
            )
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"delay must be finite (samples), got {arr.tolist()}")
    if np.any(arr < 0):
        raise ConfigurationError(f"delay must be non-negative (samples), got {arr.tolist()}")
    near = np.round(arr)
    arr = np.where(np.abs(arr - near) <= _DELAY_SNAP, near, arr)
    if not continuous and np.any(arr != near):
        raise ConfigurationError(
            f"delay must be whole samples for a discrete system, got {arr.tolist()}; a "
            "fractional dead time needs the continuous system (its exact sampling)"
        )
    return arr


def split_delay(delay: float) -> tuple[int, float]:
    """``(d, phi)`` with ``delay = d + phi``, ``d`` an integer and ``0 <= phi < 1``."""
    d = math.floor(delay)
    return int(d), float(delay - d)


def zoh_fractional(
    A: np.ndarray, B: np.ndarray, dt: float, phi: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Exact sampling of ``dx/dt = A x(t) + B u(t - (d + phi) dt)`` under a zero-order hold.

    With ``u(t) = u_k`` on ``[k dt, (k+1) dt)`` and the delay ``(d + phi) dt``, the delayed
    input equals ``u_{k-d-1}`` on the first ``phi dt`` of the period and ``u_{k-d}`` on the
    rest, so integrating the state equation over one period gives (the modified
    z-transform of sampled-data texts, e.g. Franklin, Powell and Workman, *Digital Control
    of Dynamic Systems*)

    .. math::

        x_{k+1} = \Phi x_k + \Gamma_0 u_{k-d} + \Gamma_1 u_{k-d-1}, \qquad
        \Phi = e^{A\,dt},\;
        \Gamma_0 = \int_0^{(1-\phi)dt} e^{As} ds\, B,\;
        \Gamma_1 = e^{A(1-\phi)dt} \int_0^{\phi\,dt} e^{As} ds\, B

    and ``Gamma_0 + Gamma_1`` is the ordinary ZOH ``Gamma``.  Each element of the sampled
    transfer function thus gains one numerator coefficient: the fractional part of the
    delay is one extra ``B_i`` (eq. (4)).

    Parameters
    ----------
    A, B
        Continuous state and input matrices.
    dt
        Sampling period.
    phi
        Fractional part of the delay in samples, ``0 <= phi < 1``.

    Returns
    -------
    tuple of numpy.ndarray
        ``(Phi, Gamma0, Gamma1)``; ``Gamma1`` is zero for ``phi = 0``.
    """
    Phi_a, Gam_a = _zoh(A, B, (1.0 - phi) * dt)
    if phi == 0.0:
        return Phi_a, Gam_a, np.zeros_like(Gam_a)
    Phi_b, Gam_b = _zoh(A, B, phi * dt)
    return Phi_a @ Phi_b, Gam_a, Phi_a @ Gam_b


# --------------------------------------------------------------------------- polynomial helpers


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``dx/dt = A x + B u`` over ``dt``.

    Uses the matrix exponential of the augmented matrix ``[[A, B], [0, 0]] * dt``.
    """
    nx, nu = B.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx] = A
    M[:nx, nx:] = B
    E = scipy.linalg.expm(M * dt)
    return E[:nx, :nx], E[:nx, nx:]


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


# --------------------------------------------------------------------------- public functions


def arx_from_control(
    sys: control.StateSpace | control.TransferFunction,
    dt: float | None = None,
    delay: int | Sequence[int] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    r"""ARX coefficients (eq. (4), (6)) of a python-control system.

    .. math::

        \mathbf{y}_k = \sum_{i=1}^{n} \mathbf{B}_i \mathbf{u}_{k-i}
                      - \sum_{i=1}^{n} \mathbf{A}_i \mathbf{y}_{k-i}

    A continuous system is sampled with a zero-order hold (exact step-invariant
    discretisation, as in eq. (33) -> (34)). The returned :math:`\mathbf{A}_i` are diagonal:

    * ``TransferFunction``: row ``i`` gets the common denominator :math:`D_i`, the product of
      the distinct element denominators of that row (identical monic polynomials, compared
      with a relative tolerance of 1e-9, count once; elements equal to zero contribute
      nothing). Each numerator is multiplied by :math:`D_i / \mathrm{den}_{ij}`. Rows of lower
      order are padded with zero coefficients. No other pole-zero cancellation is attempted.
    * ``StateSpace``: every row gets :math:`\det(zI - \Phi)` (so ``n`` equals the number of
      states); the numerators come from the Markov parameters :math:`C \Phi^{k-1} \Gamma`
      (see ``_rows_from_ss``), exact by the Cayley-Hamilton theorem.

    Parameters
    ----------
    sys
        SISO or MIMO python-control ``TransferFunction`` or ``StateSpace``, continuous or
        discrete, strictly proper after sampling (no direct feedthrough).
    dt
        Sampling period in seconds. Required for a continuous ``sys`` and for a discrete
        ``sys`` with ``sys.dt is True``; otherwise ``None`` or equal to ``sys.dt``.
    delay
        Input dead time in samples: a number (all inputs), a sequence of ``nu`` numbers (per
        input) or an ``(ny, nu)`` array (per element). A whole delay of ``d`` multiplies the
        element by :math:`z^{-d}`: its first ``d`` coefficients :math:`b_1 .. b_d` become zero
        and ``n`` grows so that every coefficient fits (``A`` is padded with zero matrices).
        A continuous ``sys`` also takes a fractional delay ``d + phi`` (``0 < phi < 1``,
        e.g. ``8.1``): the exact ZOH sampling of :func:`zoh_fractional`, one more ``B_i``
        coefficient (the element becomes
        :math:`z^{-d} (N_0(z^{-1}) + z^{-1} N_1(z^{-1})) / D(z^{-1})`).

    Returns
    -------
    A : numpy.ndarray
        Shape ``(n, ny, ny)``, ``A[i-1]`` :math:`= \mathbf{A}_i`; diagonal matrices.
    B : numpy.ndarray
        Shape ``(n, ny, nu)``, ``B[i-1]`` :math:`= \mathbf{B}_i`.
    dt : float
        The sampling period of the ARX model.

    Raises
    ------
    ConfigurationError
        ``sys`` is not a python-control system, is improper, has direct feedthrough, has an
        unspecified timebase; ``dt`` is missing, not positive or does not match ``sys.dt``;
        ``delay`` is negative, not finite, or fractional for a discrete ``sys``
        (``DimensionError`` for a wrong shape).
    NonFiniteError
        ``sys`` has NaN or infinite coefficients.

    Examples
    --------
    >>> import control
    >>> A, B, dt = arx_from_control(control.tf([1], [1, 2, 1]), dt=0.1)  # eq. (33)
    >>> A[:, 0, 0].round(2), B[:, 0, 0].round(4)  # eq. (34)
    (array([-1.81,  0.82]), array([0.0047, 0.0044]))
    """
    _check_system(sys)
    dt_out, continuous = _resolve_dt(sys, dt)
    ny, nu = sys.noutputs, sys.ninputs
    delays = _check_delay(delay, ny, nu, continuous)
    whole = np.floor(delays).astype(int)
    phis = delays - whole  # fractional parts, 0 <= phi < 1
    if isinstance(sys, control.StateSpace):
        rows = _rows_from_ss(sys, dt_out, continuous, phis)
    else:
        rows = _rows_from_tf(sys, dt_out, continuous, phis)
    extra = (phis > 0).astype(int)  # a fractional delay adds one coefficient
    n = max(1, max(den.size - 1 + int((whole[i] + extra[i]).max())
                   for i, (den, _, _) in enumerate(rows)))
    A = np.zeros((n, ny, ny))
    B = np.zeros((n, ny, nu))
    for i, (den, nums0, nums1) in enumerate(rows):
        m = den.size - 1
        A[:m, i, i] = den[1:]
        for j in range(nu):
            d = int(whole[i, j])
            B[d : d + m, i, j] = nums0[j, 1:]
            if extra[i, j]:
                B[d + 1 : d + 1 + m, i, j] += nums1[j, 1:]
    return A, B, dt_out


def _arx_observer_form(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, ...]:
    """Block observer realisation of eq. (7): ``x_{k+1} = F x_k + G u_k``, ``y_k = H x_k``.

    ``F`` has ``-A_i`` in its first block column and identities on the block superdiagonal,
    ``G`` stacks ``B_1 .. B_n`` and ``H = [I 0 ... 0]`` (``n * ny`` states).
    """
    n, ny, nu = B.shape
    F = np.zeros((n * ny, n * ny))
    F[:, :ny] = -A.reshape(n * ny, ny)
    F[: (n - 1) * ny, ny:] = np.eye((n - 1) * ny)
    G = B.reshape(n * ny, nu).copy()
    H = np.zeros((ny, n * ny))
    H[:, :ny] = np.eye(ny)
    return F, G, H


def tf_from_arx(A: np.ndarray, B: np.ndarray, dt: float) -> control.TransferFunction:
    r"""Discrete transfer matrix of an ARX model (eq. (4)), for round trips and inspection.

    When every :math:`\mathbf{A}_i` is diagonal, element ``(i, j)`` is

    .. math::

        G_{ij}(z) = \frac{b^{ij}_1 z^{-1} + \dots + b^{ij}_n z^{-n}}
                         {1 + a^{ii}_1 z^{-1} + \dots + a^{ii}_n z^{-n}}

    so ``arx_from_control(tf_from_arx(A, B, dt))`` returns ``A`` and ``B`` again. For coupled
    (non-diagonal) :math:`\mathbf{A}_i` the denominator is :math:`\det(zI - F)` of the block
    observer realisation (order ``n * ny``), common to every element.

    Parameters
    ----------
    A
        Shape ``(n, ny, ny)``.
    B
        Shape ``(n, ny, nu)``.
    dt
        Sampling period in seconds, > 0.

    Returns
    -------
    control.TransferFunction
        Discrete-time, ``ny`` outputs and ``nu`` inputs, with sampling period ``dt``.
    """
    A, B = _check_arx(A, B)
    dt = _check_dt(dt)
    n, ny, nu = B.shape
    off_diagonal = A * (1.0 - np.eye(ny))
    if not np.any(off_diagonal):
        dens = [np.concatenate([[1.0], A[:, i, i]]) for i in range(ny)]
        nums = [[np.concatenate([[0.0], B[:, i, j]]) for j in range(nu)] for i in range(ny)]
    else:
        F, G, H = _arx_observer_form(A, B)
        ss = control.ss(F, G, H, np.zeros((ny, nu)), dt)
        rows = _rows_from_ss(ss, dt, continuous=False)
        dens = [den for den, _, _ in rows]
        nums = [[row_nums[j] for j in range(nu)] for _, row_nums, _ in rows]
    den_lists = [[dens[i] for _ in range(nu)] for i in range(ny)]
    return control.tf(nums, den_lists, dt)


def arx_dc_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    r"""Steady-state gain of an ARX model (eq. (4) with constant signals).

    .. math::

        \mathbf{K} = \Big(\mathbf{I} + \sum_{i=1}^{n} \mathbf{A}_i\Big)^{-1}
                      \sum_{i=1}^{n} \mathbf{B}_i

    Parameters
    ----------
    A
        Shape ``(n, ny, ny)``.
    B
        Shape ``(n, ny, nu)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(ny, nu)``: a constant input ``u`` gives the steady output ``K @ u``.

    Raises
    ------
    ConfigurationError
        When :math:`\mathbf{I} + \sum \mathbf{A}_i` is singular: the model has a pole at
        :math:`z = 1` (an integrator) and no finite steady-state gain.
    """
    A, B = _check_arx(A, B)
    M = np.eye(A.shape[1]) + A.sum(axis=0)
    if np.linalg.cond(M) > _SINGULAR_COND:
        raise ConfigurationError(
            "I + sum(A_i) is singular: the ARX model has a pole at z = 1 (an integrator), "
            "so its steady-state gain is undefined"
        )
    return np.linalg.solve(M, B.sum(axis=0))
