r"""Online identification: recursive least squares on differenced data (the paper, Sec. VI).

The ARX model (eq. (4)) differenced over two consecutive steps (eq. (10)) is linear in
its parameters:

.. math::

    \Delta y_k = \Theta^T \varphi_k + \varepsilon_k, \qquad
    \varphi_k = [-\Delta y_{k-1}; \dots; -\Delta y_{k-n};
                  \Delta u_{k-1}; \dots; \Delta u_{k-n}], \qquad
    \Theta^T = [A_1 \cdots A_n \; B_1 \cdots B_n]

one regressor for all outputs, ``Theta`` of shape ``(n ny + n nu, ny)``.  Constant
offsets and disturbances vanish in the differences, so no offset parameter is needed.
Least squares is consistent when ``eps_k`` is white, i.e. for the noise model
``A(q) y = B(q) u + e / (1 - q^-1)`` (random-walk disturbances, the usual CARIMA model
of incremental predictive control); white measurement noise on ``y`` instead gives a
coloured ``eps`` correlated with ``phi`` and a biased estimate, as for any
equation-error method -- keep the signal-to-noise ratio adequate (the paper's Sec. VI).

Recursion with forgetting (``P_k^{-1} = lambda_k P_{k-1}^{-1} + phi phi^T``):

.. math::

    \tilde P = P_{k-1} / \lambda_k, \quad
    K = \tilde P \varphi / (1 + \varphi^T \tilde P \varphi), \quad
    \Theta_k = \Theta_{k-1} + K (\Delta y_k - \Theta_{k-1}^T \varphi)^T, \quad
    P_k = \tilde P - K \varphi^T \tilde P

**Wind-up guard (bounded trace).**  Without excitation (``phi`` ~ 0, e.g. a constant
input at rest) plain exponential forgetting divides ``P`` by ``lambda`` every step and
``P`` grows as ``lambda^-k`` ("estimator wind-up"; Åström and Wittenmark, *Adaptive
Control*, 2nd ed., 1995, discuss it with remedies such as the constant-trace
algorithm).  Here the forgetting factor of each step is

.. math::

    \lambda_k = \min(1, \max(\lambda, \operatorname{tr} P_{k-1} / t_{max}))

so the inflated ``P~`` never has a trace above ``max(t_max, tr P_{k-1})``, and the
measurement update only lowers it: by induction ``tr P_k <= max(t_max, tr P_0)`` for
every data sequence.  While ``tr P_{k-1} <= lambda t_max`` the guard is inactive and the
estimate is *exactly* exponentially weighted least squares (tested against the batch
solution).  Unlike the constant-trace algorithm, which rescales ``P`` at every step, it
leaves well-excited estimation untouched.  ``trace_max=inf`` disables it.

**Noise.**  The guard bounds ``P``, not the *bias* learnt from uninformative data.
With white measurement noise on ``y`` the equation error is ``e_k - e_{k-1}``; in closed
loop the controller's reaction to ``e_{k-1}`` puts it into ``Delta u_{k-1}`` as well, so
the regressor and the error are correlated and, at rest, when the data are mostly
noise, the estimate drifts slowly (in the paper's example ``b_1`` grows).  Keep the
signal-to-noise ratio adequate (the paper's Sec. VI), or pause learning at rest
(``update(..., learn=False)``, ``AdaptiveMPC.adapting = False``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import as_float_array, positive_float, positive_int, vector
from .exceptions import ConfigurationError, DimensionError, NonFiniteError
from .models import ARXModel, _pad


class RLSEstimator:
    """Recursive least squares with exponential forgetting for ARX models, on differences.

    Parameters
    ----------
    n
        Model order (number of past increments in the regressor).
    ny, nu
        Numbers of outputs and inputs.
    dt
        Sampling period of the identified :class:`~ofmpc.ARXModel`.
    forgetting
        Forgetting factor ``lambda`` in ``(0, 1]``; the memory is about ``1 / (1 - lambda)``
        samples.
    p0
        Initial covariance ``P_0 = p0 I``: the prior uncertainty of the initial parameters
        (a large ``p0`` lets the first data dominate).
    initial
        Initial parameters: an :class:`~ofmpc.ARXModel` of order ``n`` (padded if lower),
        a ``Theta`` array of shape ``(n ny + n nu, ny)``, or ``None`` (zeros).
    trace_max
        Bound of the wind-up guard (module docstring); default ``tr P_0 / lambda`` (the
        prior after one forgetting step): the estimator never becomes more uncertain than
        it started, and the guard is inactive while ``tr P <= tr P_0``.  ``np.inf``
        disables the guard.
    """

    def __init__(self, n: int, ny: int = 1, nu: int = 1, dt: float = 1.0, *,
                 forgetting: float = 0.995, p0: float = 1e3, initial: Any = None,
                 trace_max: float | None = None) -> None:
        self.n = positive_int(n, "n")
        self.ny = positive_int(ny, "ny")
        self.nu = positive_int(nu, "nu")
        self.dt = positive_float(dt, "dt")
        lam = float(forgetting)
        if not 0.0 < lam <= 1.0:
            raise ConfigurationError(f"forgetting: expected 0 < lambda <= 1, found {forgetting!r}")
        self.forgetting = lam
        self.dim = self.n * (self.ny + self.nu)
        p0 = positive_float(p0, "p0")
        self.trace_max = self.dim * p0 / lam if trace_max is None else float(trace_max)
        if not self.trace_max > 0:
            raise ConfigurationError(f"trace_max: expected a positive number, found {trace_max!r}")
        self._theta = self._initial(initial)
        self._P = p0 * np.eye(self.dim)
        self.updates = 0  # parameter updates done
        self.guarded = 0  # updates whose forgetting the guard reduced
        self.last_forgetting = lam
        self.last_error = np.zeros(self.ny)  # a-priori prediction error of Delta y_k
        self.reset_data()

    def _initial(self, initial: Any) -> np.ndarray:
        n, ny, nu = self.n, self.ny, self.nu
        if initial is None:
            return np.zeros((self.dim, ny))
        if isinstance(initial, ARXModel):
            if (initial.ny, initial.nu) != (ny, nu) or initial.n > n:
                raise ConfigurationError(
                    f"initial: expected an ARX model with ny={ny}, nu={nu}, order <= {n}; "
                    f"found ny={initial.ny}, nu={initial.nu}, n={initial.n}"
                )
            A, B = _pad(initial.A, n), _pad(initial.B, n)
            return np.vstack([A.transpose(0, 2, 1).reshape(n * ny, ny),
                              B.transpose(0, 2, 1).reshape(n * nu, ny)])
        theta = as_float_array(initial, "initial")
        if theta.ndim == 1 and ny == 1:
            theta = theta[:, None]
        if theta.shape != (self.dim, ny):
            raise DimensionError(
                f"initial: expected Theta of shape ({self.dim}, {ny}), found {theta.shape}"
            )
        if not np.all(np.isfinite(theta)):
            raise NonFiniteError("initial: expected finite parameters")
        return theta.copy()

    # -- data ----------------------------------------------------------------------------
    def reset_data(self) -> None:
        """Forget the stored past samples (not the estimate).

        The next ``n + 1`` calls of :meth:`update` only refill the regressor.
        """
        self._y = np.zeros((self.n + 1, self.ny))  # row i: y_{k-1-i}
        self._u = np.zeros((self.n + 1, self.nu))  # row i: u_{k-1-i}
        self._seen = 0

    def update(self, y: Any, u_prev: Any, learn: bool = True, *, known: Any = None) -> bool:
        """Add the measurement ``y_k`` and the input ``u_{k-1}`` held over ``[k-1, k)``.

        Returns True when the parameters were updated (False while the regressor is
        still being filled, or with ``learn=False``: the samples then only keep the
        regressor current, the estimate and ``P`` stay as they are).  ``known``
        (shape ``(ny,)``) is a known part of ``Delta y_k`` taken off the regression's
        target, e.g. ``sum_i Bv_i Delta v_{k-i}`` of a measured disturbance through known
        coefficients (not identified).  Non-finite or wrongly shaped data raise before
        anything changes.
        """
        yk = vector(y, self.ny, "y", allow_scalar=self.ny == 1)
        uk = vector(u_prev, self.nu, "u_prev", allow_scalar=self.nu == 1)
        off = 0.0 if known is None else vector(known, self.ny, "known",
                                               allow_scalar=self.ny == 1)
        ready = self._seen >= self.n + 1
        # Shift u_{k-1} in first: the regressor uses Delta u_{k-1} .. Delta u_{k-n}.
        self._u[1:] = self._u[:-1]
        self._u[0] = uk
        updated = ready and learn
        if updated:
            dy = self._y[:-1] - self._y[1:]  # rows: Delta y_{k-1} .. Delta y_{k-n}
            du = self._u[:-1] - self._u[1:]  # rows: Delta u_{k-1} .. Delta u_{k-n}
            phi = np.concatenate([-dy.ravel(), du.ravel()])
            self._rls(phi, yk - self._y[0] - off)
        self._y[1:] = self._y[:-1]
        self._y[0] = yk
        self._seen += 1
        return updated

    def _rls(self, phi: np.ndarray, target: np.ndarray) -> None:
        err = target - self._theta.T @ phi
        P = self._P
        lam = min(1.0, max(self.forgetting, float(np.trace(P)) / self.trace_max))
        if lam > self.forgetting:
            self.guarded += 1
        Pt = P / lam
        Pphi = Pt @ phi
        denom = 1.0 + float(phi @ Pphi)
        K = Pphi / denom
        theta = self._theta + np.outer(K, err)
        P = Pt - np.outer(K, Pphi)
        P = 0.5 * (P + P.T)
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(P))):
            raise NonFiniteError(
                "RLS: the update produced non-finite values (data far out of scale?)"
            )
        self._theta, self._P = theta, P
        self.last_forgetting, self.last_error = lam, err
        self.updates += 1

    # -- results -------------------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """The estimate ``Theta`` (a copy), shape ``(n ny + n nu, ny)``."""
        return self._theta.copy()

    @property
    def P(self) -> np.ndarray:
        """The covariance (inverse weighted information) matrix (a copy)."""
        return self._P.copy()

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of shapes ``(n, ny, ny)`` and ``(n, ny, nu)`` from ``Theta``."""
        n, ny, nu = self.n, self.ny, self.nu
        th = self._theta
        A = th[: n * ny].reshape(n, ny, ny).transpose(0, 2, 1)
        B = th[n * ny :].reshape(n, nu, ny).transpose(0, 2, 1)
        return A.copy(), B.copy()

    def model(self) -> ARXModel:
        """The current estimate as an :class:`~ofmpc.ARXModel`.

        Raises
        ------
        ConfigurationError
            While every ``B_i`` is still zero.
        """
        A, B = self.coefficients()
        return ARXModel(A=A, B=B, dt=self.dt)


# Taps of maximum-length Fibonacci LFSRs (primitive polynomials), degree -> taps.
_TAPS = {3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5),
         10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1), 14: (14, 5, 3, 1),
         15: (15, 14), 16: (16, 15, 13, 4)}


def prbs(length: int, degree: int = 9, clock: int = 1, nu: int = 1, seed: int = 1) -> np.ndarray:
    """A pseudo-random binary sequence of +-1, shape ``(length, nu)``.

    A maximum-length sequence of period ``2**degree - 1`` bits (an LFSR on a primitive
    polynomial), each bit held for ``clock`` samples: its spectrum is flat up to about
    ``1 / (clock dt)`` Hz, which is what excites every mode of an ARX model.  Input ``j``
    uses the same sequence shifted by ``j * period // nu`` bits (nearly uncorrelated
    for a maximum-length sequence).  ``seed`` (nonzero) sets the register's start.
    """
    length, clock = positive_int(length, "length"), positive_int(clock, "clock")
    nu = positive_int(nu, "nu")
    if degree not in _TAPS:
        raise ConfigurationError(f"degree: expected one of {sorted(_TAPS)}, found {degree!r}")
    period = 2**degree - 1
    state = int(seed) % (period + 1) or 1
    bits = np.empty(period)
    taps = _TAPS[degree]
    for i in range(period):
        bits[i] = state & 1
        fb = 0
        for t in taps:
            fb ^= (state >> (degree - t)) & 1
        state = (state >> 1) | (fb << (degree - 1))
    seq = 2.0 * bits - 1.0
    nbits = -(-length // clock)
    out = np.empty((length, nu))
    for j in range(nu):
        idx = (np.arange(nbits) + j * (period // nu)) % period
        out[:, j] = np.repeat(seq[idx], clock)[:length]
    return out
