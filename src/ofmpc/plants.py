r"""Simulated plants for closed-loop simulation.

A plant is sampled with period ``dt``; at sample ``k`` it shows its measurement
:math:`\mathbf{y}_k` (:meth:`Plant.output`) and is then driven over
:math:`[t_k, t_k + dt)` by an input held constant (zero-order hold, :meth:`Plant.advance`).
Disturbances are added by the simulator: an input disturbance ``d`` is applied with
``plant.advance(u + d)``, an output disturbance by adding it to ``plant.output()``.

Adapters:

* :class:`ControlPlant` wraps a python-control ``StateSpace`` or ``TransferFunction``;
* :class:`ARXPlant` runs the ARX recursion of eq. (4) from coefficient arrays;
* :func:`as_plant` picks the right one.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import control
import numpy as np

from ._realisation import _channel_delays, _tf_realisation
from .conversion import (
    _check_arx,
    _check_dt,
    _check_system,
    _resolve_dt,
    arx_dc_gain,
    zoh_fractional,
)
from .exceptions import ConfigurationError, DimensionError, NonFiniteError

__all__ = ["ARXPlant", "ControlPlant", "Plant", "as_plant"]

_SINGULAR_COND = 1e12


@runtime_checkable
class Plant(Protocol):
    """What the simulator needs from a plant.

    Attributes
    ----------
    ny : int
        Number of outputs.
    nu : int
        Number of inputs.
    dt : float
        Sampling period in seconds.
    """

    ny: int
    nu: int
    dt: float

    def reset(self, u0: np.ndarray | None = None) -> None:
        """Go to the steady state for the constant input ``u0`` (zeros if ``None``)."""

    def output(self) -> np.ndarray:
        r"""Return the measurement :math:`\mathbf{y}_k` at the current sample, shape ``(ny,)``."""

    def advance(self, u: np.ndarray) -> None:
        """Hold ``u`` over :math:`[t_k, t_k + dt)` and move to sample ``k + 1``."""


def _check_input(u: object, nu: int, name: str) -> np.ndarray:
    """Return ``u`` as a float vector of shape ``(nu,)`` (a scalar is accepted when ``nu == 1``)."""
    try:
        arr = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a numeric array of shape ({nu},)") from None
    if arr.ndim == 0 and nu == 1:
        arr = arr.reshape(1)
    if arr.shape != (nu,):
        raise DimensionError(f"{name} must have shape ({nu},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} contains NaN or infinity")
    return arr


class ControlPlant:
    r"""A python-control system as a sampled plant, optionally with input dead times.

    A continuous system is discretised once, exactly, with a zero-order hold (matrix
    exponential of the augmented matrix), so :meth:`advance` is a few matrix-vector
    products.  Without dead time

    .. math::

        x_{k+1} = \Phi x_k + \Gamma u_k, \qquad y_k = C x_k + D u_{k-1}

    With a dead time of ``d + phi`` samples on a channel (``d`` whole, ``0 <= phi < 1``),
    the delayed held input is ``u_{k-d-1}`` for the first ``phi dt`` of the period and
    ``u_{k-d}`` for the rest, and the state moves exactly as (``zoh_fractional``)

    .. math::

        x_{k+1} = \Phi x_k + \Gamma_0 u_{k-d} + \Gamma_1 u_{k-d-1},
        \qquad y_k = C x_k + D u_{k-d-1}

    so the samples are those of the continuous plant with the delay, whatever ``phi``.
    The measurement uses the input held at measurement time (``u_{k-1}`` without delay):
    ``output()`` is read before the new input is computed. A strictly proper plant
    (``D = 0``) is unaffected.

    Parameters
    ----------
    sys
        SISO or MIMO python-control ``StateSpace`` or ``TransferFunction``. A MIMO transfer
        function is realised element by element (exact, not minimal).
    dt
        Sampling period in seconds. Required for a continuous ``sys``; for a discrete ``sys``
        ``None`` (use ``sys.dt``) or equal to ``sys.dt``.
    delay
        Input dead time in samples (``dead time / dt``): a number, one per input (shape
        ``(nu,)``) or, for a ``TransferFunction``, one per element (shape ``(ny, nu)``).
        Fractional values need a continuous ``sys``.  Default: none.

    Attributes
    ----------
    ny, nu : int
        Numbers of outputs and inputs.
    dt : float
        Sampling period.
    Phi, Gamma, C, D : numpy.ndarray
        The discrete state-space matrices used by the simulation (without dead time: the
        ``Gamma`` and ``D`` seen by the inputs; with dead time ``Gamma = Gamma_0 +
        Gamma_1`` summed over the channels of each input).
    delay : numpy.ndarray
        Dead time in samples per channel (per input for a ``StateSpace``, per nonzero
        element for a ``TransferFunction``).
    """

    def __init__(self, sys: control.StateSpace | control.TransferFunction,
                 dt: float | None = None, delay: object = None):
        _check_system(sys)
        self.dt, continuous = _resolve_dt(sys, dt)
        self.ny, self.nu = sys.noutputs, sys.ninputs
        channels: np.ndarray | None
        if isinstance(sys, control.StateSpace):
            A, B, C, D = (np.array(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
            channels = None
            inputs = np.arange(self.nu)
        else:
            A, B, C, D, channels = _tf_realisation(sys)
            inputs = channels[:, 1]
        for label, mat in (("A", A), ("B", B), ("C", C), ("D", D)):
            if not np.all(np.isfinite(mat)):
                raise NonFiniteError(f"sys.{label} contains NaN or infinity")
        self.delay = _channel_delays(delay, sys, channels, continuous)
        whole = np.floor(self.delay).astype(int)
        phis = self.delay - whole
        nx = A.shape[0]
        Phi, G0, G1 = A, B.copy(), np.zeros_like(B)
        if continuous and nx:
            for phi in np.unique(phis):
                cols = phis == phi
                Phi, G0[:, cols], G1[:, cols] = zoh_fractional(A, B[:, cols], self.dt, phi)
        to_inputs = np.zeros((inputs.size, self.nu))  # channel c reads input inputs[c]
        to_inputs[np.arange(inputs.size), inputs] = 1.0
        self.Phi, self.C = Phi, C
        self.Gamma, self.D = (G0 + G1) @ to_inputs, D @ to_inputs
        self._G0, self._G1, self._Dc = G0, G1, D
        self._inputs, self._d0 = inputs, whole
        self._d1 = whole + (phis > 0)  # register row of u_{k-d-1}-type terms (0: u_k)
        self._Dd = whole + 1  # row of the input the feedthrough sees, u_{k-d-1}
        depth = int(max(self._Dd.max(initial=0), self._d1.max(initial=0))) + 1
        I_Phi = np.eye(nx) - Phi
        # Equilibrium map x_ss = (I - Phi)^{-1} Gamma u0, when it exists.
        self._x_ss = (
            np.linalg.solve(I_Phi, self.Gamma)
            if nx and np.linalg.cond(I_Phi) < _SINGULAR_COND else None
        )
        self._x = np.zeros(nx)
        self._ubuf = np.zeros((depth, self.nu))  # row r: u_{k-r} once u_k is applied

    @property
    def nx(self) -> int:
        """Number of states."""
        return self._x.size

    @property
    def x(self) -> np.ndarray:
        """Copy of the current state :math:`x_k`."""
        return self._x.copy()

    def reset(self, u0: np.ndarray | None = None) -> None:
        r"""Go to the steady state for the constant input ``u0``.

        Parameters
        ----------
        u0
            Shape ``(nu,)``; zeros if ``None``. The state becomes
            :math:`(I - \Phi)^{-1} \Gamma u_0`, the equilibrium (meant for stable plants),
            and every past input (the dead-time registers) ``u0``.
            When :math:`I - \Phi` is singular (a pole at :math:`z = 1`, e.g. an integrator) no
            equilibrium exists for a nonzero ``u0`` and the state is set to zero.
        """
        u0 = np.zeros(self.nu) if u0 is None else _check_input(u0, self.nu, "u0")
        self._ubuf[:] = u0
        if self._x_ss is None:
            self._x = np.zeros(self.nx)
        else:
            self._x = self._x_ss @ u0

    def output(self) -> np.ndarray:
        """Measurement :math:`y_k = C x_k + D u_{k-d-1}`, shape ``(ny,)``."""
        # before advance shifts u_k in, row r - 1 holds u_{k-r}
        held = self._ubuf[self._Dd - 1, self._inputs]
        return self.C @ self._x + self._Dc @ held

    def advance(self, u: np.ndarray) -> None:
        r"""Hold ``u`` (shape ``(nu,)``) over one period.

        Per channel, :math:`x_{k+1} = \Phi x_k + \Gamma_0 u_{k-d} + \Gamma_1 u_{k-d-1}`.
        """
        u = _check_input(u, self.nu, "u")
        buf = self._ubuf
        buf[1:] = buf[:-1].copy()
        buf[0] = u
        ch = self._inputs
        self._x = self.Phi @ self._x + self._G0 @ buf[self._d0, ch] + self._G1 @ buf[self._d1, ch]


class ARXPlant:
    r"""An ARX model (eq. (4)) as a sampled plant.

    Keeps shift registers of the last ``n`` outputs :math:`y_k, \dots, y_{k-n+1}` and inputs
    :math:`u_{k-1}, \dots, u_{k-n}`; :meth:`advance` computes

    .. math::

        \mathbf{y}_{k+1} = \sum_{i=1}^{n} \mathbf{B}_i \mathbf{u}_{k+1-i}
                          - \sum_{i=1}^{n} \mathbf{A}_i \mathbf{y}_{k+1-i}

    Parameters
    ----------
    A
        Shape ``(n, ny, ny)``, ``A[i-1]`` :math:`= \mathbf{A}_i`.
    B
        Shape ``(n, ny, nu)``, ``B[i-1]`` :math:`= \mathbf{B}_i`.
    dt
        Sampling period in seconds, > 0.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, dt: float):
        self.A, self.B = _check_arx(A, B)
        self.dt = _check_dt(dt)
        self.n, self.ny, self.nu = self.B.shape
        # [A_1 ... A_n] and [B_1 ... B_n] side by side, matching the registers' row order.
        self._A_row = np.concatenate(list(self.A), axis=1)
        self._B_row = np.concatenate(list(self.B), axis=1)
        try:
            self._gain: np.ndarray | None = arx_dc_gain(self.A, self.B)
        except ConfigurationError:
            self._gain = None
        self._y = np.zeros((self.n, self.ny))  # row r: y_{k-r}
        self._u = np.zeros((self.n, self.nu))  # row r: u_{k-1-r}

    def reset(self, u0: np.ndarray | None = None) -> None:
        """Fill the registers with the steady state for the constant input ``u0``.

        Parameters
        ----------
        u0
            Shape ``(nu,)``; zeros if ``None``. Past inputs become ``u0`` and past outputs
            ``arx_dc_gain(A, B) @ u0``. With a pole at :math:`z = 1` (no steady-state gain)
            the past outputs are set to zero.
        """
        u0 = np.zeros(self.nu) if u0 is None else _check_input(u0, self.nu, "u0")
        y0 = np.zeros(self.ny) if self._gain is None else self._gain @ u0
        self._y[:] = y0
        self._u[:] = u0

    def output(self) -> np.ndarray:
        r"""Measurement :math:`\mathbf{y}_k`, shape ``(ny,)``."""
        return self._y[0].copy()

    def advance(self, u: np.ndarray) -> None:
        """Apply ``u`` (shape ``(nu,)``) as :math:`u_k` and compute :math:`y_{k+1}`."""
        u = _check_input(u, self.nu, "u")
        self._u[1:] = self._u[:-1]
        self._u[0] = u
        y_next = self._B_row @ self._u.ravel() - self._A_row @ self._y.ravel()
        self._y[1:] = self._y[:-1]
        self._y[0] = y_next


def _is_plant(obj: object) -> bool:
    return all(hasattr(obj, name) for name in ("ny", "nu", "dt")) and all(
        callable(getattr(obj, name, None)) for name in ("reset", "output", "advance")
    )


def as_plant(obj: object, dt: float | None = None) -> Plant:
    """Return ``obj`` as a :class:`Plant`.

    Parameters
    ----------
    obj
        One of: an object that already satisfies :class:`Plant` (returned unchanged); a
        python-control ``StateSpace`` or ``TransferFunction`` (wrapped in
        :class:`ControlPlant`); an ARX model with attributes ``A`` (``(n, ny, ny)`` array),
        ``B`` (``(n, ny, nu)`` array) and ``dt`` (wrapped in :class:`ARXPlant`; a model's
        measured disturbances ``Bv`` become its last ``nd`` inputs).
    dt
        Sampling period. Needed for a continuous system; otherwise ``None`` or equal to the
        object's own ``dt``.

    Returns
    -------
    Plant

    Raises
    ------
    ConfigurationError
        ``obj`` is none of the above, or ``dt`` does not match the object's ``dt``.
    """
    if isinstance(obj, (control.StateSpace, control.TransferFunction)):
        return ControlPlant(obj, dt)
    if _is_plant(obj):
        own_dt = obj.dt  # type: ignore[attr-defined]
    elif (
        isinstance(getattr(obj, "A", None), np.ndarray)
        and isinstance(getattr(obj, "B", None), np.ndarray)
        and getattr(obj, "dt", None) is not None
    ):
        own_dt = obj.dt  # type: ignore[attr-defined]
    else:
        raise ConfigurationError(
            "plant must be a Plant (ny, nu, dt, reset, output, advance), a python-control "
            "StateSpace or TransferFunction, or an ARX model with A, B and dt; "
            f"got {type(obj).__name__}"
        )
    if dt is not None and not np.isclose(_check_dt(dt), float(own_dt), rtol=1e-12, atol=0.0):
        raise ConfigurationError(f"dt={dt!r} does not match the plant's own dt={own_dt!r}")
    if _is_plant(obj):
        return obj  # type: ignore[return-value]
    B = obj.B  # type: ignore[attr-defined]
    Bv = getattr(obj, "Bv", None)
    if isinstance(Bv, np.ndarray) and Bv.ndim == 3 and Bv.shape[2]:
        B = np.concatenate([B, Bv], axis=2)  # measured disturbances: the last inputs
    return ARXPlant(obj.A, B, own_dt)  # type: ignore[attr-defined]
