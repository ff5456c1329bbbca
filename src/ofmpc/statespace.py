r"""State-space models in the incremental form -- the paper's eq. (1), (9) and (16)-(22).

The model (eq. (1) without its disturbances) is

.. math::

    x_{k+1} = A x_k + B u_k, \qquad y_k = C x_k

strictly proper (no ``D``).  Subtracting it over two consecutive steps removes every
constant offset (an input disturbance ``B d``, an output offset ``d_y``, a wrong
operating point):

.. math::

    \Delta x_{k+1} = A \Delta x_k + B \Delta u_k, \qquad
    \hat y_{k+j} = y_k + C (\Delta x_{k+1} + \dots + \Delta x_{k+j})

so, as for ARX models (eq. (15)-(17)), predictions are anchored on the *measured* ``y_k``
and the plan is the sequence of input increments (eq. (19)-(21)).

The state increment ``dx_k = x_k - x_{k-1}`` comes from one of two sources (``observer=``):

* ``"kalman"`` (default) or a gain matrix ``L``: a current-estimator observer run on the
  model,

  .. math::

      \hat x_k = \hat x_{k|k-1} + L (y_k - C \hat x_{k|k-1}), \qquad
      \hat x_{k|k-1} = A \hat x_{k-1} + B u_{k-1}

  It assumes ``(A, C)`` detectable (observable modes may be placed; unobservable ones
  must be stable) and needs the error matrix ``(I - L C) A`` to be stable.  Constant
  disturbances and a constant model mismatch make ``\hat x`` *biased*, but the bias
  converges to a constant, so ``d\hat x_k = \hat x_k - \hat x_{k-1}`` converges to the
  true increment and, at rest, to zero: the anchoring on ``y_k`` absorbs the rest and
  tracking stays offset-free.  ``"kalman"`` uses the steady-state Kalman gain for the
  covariances ``process_noise`` (``Q``, default ``I``) and ``measurement_noise`` (``R``,
  default ``I``) of ``v_k`` and ``e_k`` in eq. (1).  The update is linear in the
  history, so it is folded into the constant map ``M``: no per-step matrices.
* ``"measured"``: the user measures ``x_k`` and passes it each step with
  :class:`ofmpc.StateSpaceMPC` (``step(y, w, x=...)``).

Measured disturbances ``v`` (``Bv=``) enter the state as the inputs do,
``x_{k+1} = A x_k + B u_k + B_v v_k``; their increments propagate with the input
increments (``\Delta x_{k+1} = A \Delta x_k + B \Delta u_k + B_v \Delta v_k``) and the
observer's prediction takes them too.  The history carries ``v_k, v_{k-1}`` and the slots
of a preview of future ``v`` (see :mod:`ofmpc.disturbance`).

Only the incremental form is implemented for state-space models.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg

from . import disturbance as _dist
from ._arx_args import _samples
from ._ss_predictor import StateSpacePredictor
from ._validation import as_float_array, finite, is_control_system, positive_float
from .exceptions import ConfigurationError, DimensionError, IllPosedProblemError

#: Largest spectral radius of the observer error matrix (I - L C) A that is accepted.
_STABLE = 1.0 - 1e-9


class StateSpaceModel:
    """A discrete, strictly proper state-space model ``x+ = A x + B u``, ``y = C x``.

    Parameters
    ----------
    A, B, C
        Shapes ``(nx, nx)``, ``(nx, nu)``, ``(ny, nx)``.
    dt
        Sampling period in seconds.
    observer
        Source of the state increment: ``"kalman"`` (steady-state Kalman gain, default),
        an observer gain ``L`` of shape ``(nx, ny)`` (current-estimator form, see the
        module docstring) or ``"measured"`` (states measured, use
        :class:`~ofmpc.StateSpaceMPC`).
    process_noise, measurement_noise
        Covariances ``Q`` ``(nx, nx)`` and ``R`` ``(ny, ny)`` for ``"kalman"`` (default
        identities; only their ratio matters, and it sets how fast the observer trusts
        the measurement).
    Bv
        Measured-disturbance matrix, shape ``(nx, nd)``: ``x_{k+1} = A x_k + B u_k +
        Bv v_k`` (see the module docstring).  Default: none (``nd = 0``).

    Examples
    --------
    >>> import control
    >>> model = StateSpaceModel.from_control(control.tf([1], [1, 2, 1]), dt=0.1)
    >>> model.nx, model.ny, model.nu
    (2, 1, 1)
    """

    def __init__(self, A: Any, B: Any, C: Any, dt: float = 1.0, *, observer: Any = "kalman",
                 process_noise: Any = None, measurement_noise: Any = None,
                 Bv: Any = None) -> None:
        if is_control_system(A):
            raise ConfigurationError(
                f"StateSpaceModel: a python-control {type(A).__name__} is not a matrix A; "
                "convert it with ofmpc.StateSpaceModel.from_control(sys, dt=...)"
            )
        A_arr = finite(_matrix(A, "A"), "A")
        nx = A_arr.shape[0]
        if A_arr.shape != (nx, nx) or nx == 0:
            raise DimensionError(f"A: expected a non-empty square matrix, found {A_arr.shape}")
        B_arr = finite(_matrix(B, "B"), "B")
        if B_arr.shape[0] != nx or B_arr.shape[1] == 0:
            raise DimensionError(f"B: expected shape ({nx}, nu) to match A, found {B_arr.shape}")
        C_arr = finite(_matrix(C, "C"), "C")
        if C_arr.shape[1] != nx or C_arr.shape[0] == 0:
            raise DimensionError(f"C: expected shape (ny, {nx}) to match A, found {C_arr.shape}")
        if not np.any(B_arr):
            raise ConfigurationError("B: all input coefficients are zero; the input has no effect")
        if not np.any(C_arr):
            raise ConfigurationError("C: all output coefficients are zero; nothing is measured")
        self.Bv = np.zeros((nx, 0)) if Bv is None else finite(_matrix(Bv, "Bv"), "Bv")
        if self.Bv.shape[0] != nx:
            raise DimensionError(f"Bv: expected shape ({nx}, nd) to match A, found "
                                 f"{self.Bv.shape}")
        if Bv is not None and not np.any(self.Bv):
            raise ConfigurationError("Bv: all measured-disturbance coefficients are zero (no "
                                     "effect); leave Bv out for a model without them")
        self.A, self.B, self.C = A_arr, B_arr, C_arr
        for mat in (self.A, self.B, self.C, self.Bv):
            mat.setflags(write=False)
        self.dt = positive_float(dt, "dt")
        self.observer, self.L = self._observer(observer, process_noise, measurement_noise)

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def from_control(cls, sys: Any, dt: float | None = None, *,
                     disturbance_inputs: Any = None, **kwargs: Any) -> StateSpaceModel:
        """Convert a python-control ``StateSpace`` (or a SISO ``TransferFunction``).

        A continuous system is discretised once by zero-order hold at ``dt``; a discrete
        one is taken as it is (``dt`` ``None`` or equal to ``sys.dt``).  A nonzero ``D``
        (direct feedthrough) is rejected: the predictor needs ``y_k`` independent of
        ``u_k``.  ``disturbance_inputs`` (indices of inputs of ``sys``) are measured
        disturbances: their columns of the sampled ``B`` become ``Bv``, as in
        :meth:`ofmpc.ARXModel.from_control`.  ``kwargs`` go to the constructor
        (``observer=``, noise covariances).
        """
        import control

        from .conversion import _check_system, _resolve_dt, _zoh

        _check_system(sys)
        sample, continuous = _resolve_dt(sys, dt)
        if isinstance(sys, control.TransferFunction):
            try:
                sys = control.tf2ss(sys)
            except control.ControlMIMONotImplemented as exc:
                raise ConfigurationError(
                    "sys: a MIMO TransferFunction needs slycot to be realised; pass a "
                    "control.StateSpace, or use ofmpc.ARXModel.from_control"
                ) from exc
        A, B, C, D = (np.array(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
        scale = max(1.0, float(np.max(np.abs(C) @ np.abs(B), initial=0.0)))
        if np.any(np.abs(D) > 1e-12 * scale):
            raise ConfigurationError(
                "sys: D is nonzero (direct feedthrough: y_k would depend on u_k); the "
                "incremental predictor needs a strictly proper model -- remove D or add a "
                "one-sample delay"
            )
        if continuous:
            A, B = _zoh(A, B, sample)
        dist = _dist.disturbance_columns(disturbance_inputs, B.shape[1])
        if dist:
            manip = [j for j in range(B.shape[1]) if j not in dist]
            kwargs["Bv"] = B[:, dist]
            B = B[:, manip]
        return cls(A, B, C, sample, **kwargs)

    def _observer(self, observer: Any, Q: Any, R: Any) -> tuple[str, np.ndarray | None]:
        nx, ny = self.nx, self.ny
        if isinstance(observer, str):
            if observer == "measured":
                return "measured", None
            if observer != "kalman":
                raise ConfigurationError(
                    f"observer: expected 'kalman', 'measured' or a gain matrix (nx, ny), "
                    f"found {observer!r}"
                )
            Qn = np.eye(nx) if Q is None else _covariance(Q, nx, "process_noise")
            Rn = np.eye(ny) if R is None else _covariance(R, ny, "measurement_noise")
            try:
                P = scipy.linalg.solve_discrete_are(self.A.T, self.C.T, Qn, Rn)
                L = np.linalg.solve(self.C @ P @ self.C.T + Rn, self.C @ P).T
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise ConfigurationError(
                    f"observer: no steady-state Kalman gain ({exc}); (A, C) must be "
                    "detectable -- give a gain matrix or observer='measured'"
                ) from exc
            kind = "kalman"
        else:
            if Q is not None or R is not None:
                raise ConfigurationError(
                    "process_noise/measurement_noise: only used with observer='kalman'"
                )
            L = finite(_matrix(observer, "observer"), "observer")
            if L.shape != (nx, ny):
                raise DimensionError(
                    f"observer: expected a gain of shape ({nx}, {ny}), found {L.shape}"
                )
            kind = "gain"
        radius = float(np.max(np.abs(np.linalg.eigvals((np.eye(nx) - L @ self.C) @ self.A))))
        if not radius < _STABLE:
            raise ConfigurationError(
                f"observer: the estimation error matrix (I - L C) A is not stable "
                f"(spectral radius {radius:.6g})"
            )
        L.setflags(write=False)
        return kind, L

    # -- properties ---------------------------------------------------------------------
    @property
    def nx(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return int(self.C.shape[0])

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @property
    def nd(self) -> int:
        """Number of measured disturbances ``v`` (0 without them)."""
        return int(self.Bv.shape[1])

    def dcgain(self) -> np.ndarray:
        """Steady-state gain ``C (I - A)^{-1} B``, shape ``(ny, nu)``."""
        den = np.eye(self.nx) - self.A
        if np.linalg.cond(den) > 1e12:
            raise IllPosedProblemError("dcgain: I - A is singular (integrating model)")
        return self.C @ np.linalg.solve(den, self.B)

    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A`` (the discrete poles), complex array of length ``nx``."""
        return np.linalg.eigvals(self.A)

    def is_stable(self, margin: float = 0.0) -> bool:
        """True when every pole lies inside the circle of radius ``1 - margin``."""
        return bool(np.all(np.abs(self.poles()) < 1.0 - margin))

    def predictor(self, N: int, Nu: Any = None, form: str = "incremental"
                  ) -> StateSpacePredictor:
        """The :class:`StateSpacePredictor` for this model (used by :class:`~ofmpc.MPC`)."""
        return StateSpacePredictor(self, N, Nu, form)

    # -- simulation ---------------------------------------------------------------------
    def simulate(self, u: Any, x0: Any = None, return_states: bool = False, *,
                 v: Any = None) -> Any:
        """Open-loop response ``y_0 .. y_{T-1}`` to inputs ``u_0 .. u_{T-1}`` from ``x_0``.

        ``v`` (shape ``(T, nd)``, zeros by default) are the measured disturbances.
        Returns ``y`` of shape ``(T, ny)``, and with ``return_states=True`` also the
        states ``x_0 .. x_{T-1}`` of shape ``(T, nx)``.
        """
        nu, nx = self.nu, self.nx
        u_arr = finite(_samples(u, nu, "u"), "u")
        vs = np.zeros((u_arr.shape[0], self.nd)) if v is None else finite(
            _samples(v, self.nd, "v"), "v")
        if vs.shape[0] != u_arr.shape[0]:
            raise DimensionError(f"v: expected {u_arr.shape[0]} samples as u, found "
                                 f"{vs.shape[0]}")
        x = np.zeros(nx) if x0 is None else finite(as_float_array(x0, "x0"), "x0")
        if x.shape != (nx,):
            raise DimensionError(f"x0: expected shape ({nx},), found {x.shape}")
        xs = np.empty((u_arr.shape[0], nx))
        for k in range(u_arr.shape[0]):
            xs[k] = x
            x = self.A @ x + self.B @ u_arr[k] + self.Bv @ vs[k]
        ys = xs @ self.C.T
        return (ys, xs) if return_states else ys

    def __repr__(self) -> str:
        dist = f", nd={self.nd}" if self.nd else ""
        return (f"StateSpaceModel(nx={self.nx}, ny={self.ny}, nu={self.nu}{dist}, dt={self.dt}, "
                f"observer={self.observer!r})")



def _matrix(value: Any, name: str) -> np.ndarray:
    arr = as_float_array(value, name)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise DimensionError(f"{name}: expected a 2-D matrix, found shape {arr.shape}")
    return arr


def _covariance(value: Any, size: int, name: str) -> np.ndarray:
    arr = finite(_matrix(value, name), name)
    if arr.shape == (1, 1) and size > 1:
        arr = arr[0, 0] * np.eye(size)
    if arr.shape != (size, size):
        raise DimensionError(f"{name}: expected shape ({size}, {size}), found {arr.shape}")
    arr = 0.5 * (arr + arr.T)
    if np.min(np.linalg.eigvalsh(arr)) < 0:
        raise ConfigurationError(f"{name}: expected a positive semi-definite covariance")
    return arr
