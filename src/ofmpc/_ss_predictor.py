r"""The constant prediction maps of a state-space model -- the paper's eq. (19)-(22).

Home of :class:`ofmpc.statespace.StateSpacePredictor` (public and documented there): the
history layout, the observer folded into the free-response map ``M`` and the per-step
calls :class:`~ofmpc.Problem` and :class:`~ofmpc.MPC` make.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from . import blocking
from . import disturbance as _dist
from ._validation import positive_int
from .exceptions import ConfigurationError, MeasurementError

if TYPE_CHECKING:
    from .statespace import StateSpaceModel


def _is_statespace_model(obj: object) -> bool:
    """``isinstance(obj, ofmpc.statespace.StateSpaceModel)`` without importing it.

    ``ofmpc.statespace`` imports this module (``StateSpaceModel.predictor``), so the
    class is recognised by its place in the MRO instead of by an import cycle.
    """
    return any(c.__module__ == "ofmpc.statespace" and c.__qualname__ == "StateSpaceModel"
               for c in type(obj).__mro__)


class StateSpacePredictor:
    """Constant maps ``M``, ``G`` (``y_hat = M h + G du``, eq. (19)-(21)) of a state-space model.

    It offers the attributes and methods :class:`~ofmpc.Problem` and :class:`~ofmpc.MPC`
    use from :class:`~ofmpc.Predictor` (``N``, ``Nu``, ``n``, ``ny``, ``nu``, ``nv``,
    ``form``, ``model``, ``M``, ``G``, ``history_size``, ``input_slice``,
    ``steady_history``, ``measure``, ``push_input``), so both accept it unchanged.

    History layout (``y_k`` first, ``u_{k-1}`` last)::

        observer:  h_k = [y_k, xhat_{k-1}, u_{k-1}]
        measured:  h_k = [y_k, x_k, x_{k-1}, u_{k-1}]

    With an observer the estimate ``xhat_k`` (and so ``dxhat_k``) is a linear function
    of ``h_k``, folded into ``M``; :meth:`push_input` stores ``xhat_k`` when the step is
    committed, after the controller has put the really applied ``u_{k-1}`` in ``h_k``.
    """

    def __init__(self, model: StateSpaceModel, N: int, Nu: Any = None,
                 form: str = "incremental") -> None:
        if not _is_statespace_model(model):
            raise ConfigurationError(
                f"model: expected an ofmpc.StateSpaceModel, found {type(model).__name__}"
            )
        if form != "incremental":
            raise ConfigurationError(
                f"form: state-space models support the incremental form only, found {form!r}"
            )
        self.model, self.form = model, form
        self.N = positive_int(N, "N")
        self.blocks = blocking.resolve(Nu, self.N)  # block lengths (ofmpc.blocking)
        self.Nu = len(self.blocks)
        nx, ny, nu = model.nx, model.ny, model.nu
        self.nx, self.ny, self.nu, self.n = nx, ny, nu, nx
        self.nv = self.Nu * nu
        self.measured = model.observer == "measured"
        self._staged: np.ndarray | None = None
        self.nd = nd = model.nd
        self._uo = ny + (2 * nx if self.measured else nx)  # where u_{k-1} sits
        self._vo = self._uo + nu  # v_k, v_{k-1}, then the preview slots
        self.history_size = self._vo + (2 * nd + (self.N - 1) * nd if nd else 0)
        self._xs = slice(ny, ny + nx)  # x_k (measured) or xhat_{k-1} (observer)
        self._xp = slice(ny + nx, ny + 2 * nx)  # x_{k-1} (measured only)
        self.dx_map = self._increment_map()
        self._Phi, self.G = self._prediction_maps()
        Sy = np.zeros((self.N * ny, self.history_size))
        Sy[:, :ny] = np.tile(np.eye(ny), (self.N, 1))
        self.M = Sy + self._Phi @ self.dx_map  # f = y_k + Sx dx_k (eq. (19)-(22))
        if nd:
            self.M[:, self._vo :] += _dist.statespace_columns(self)
        self.Pv = self.M[:, self._vo + 2 * nd :]  # the preview's columns (zero width: none)
        for mat in (self.M, self.G, self.dx_map, self.Pv):
            mat.setflags(write=False)

    def _increment_map(self) -> np.ndarray:
        """``T`` with ``dx_k = T h_k``; for an observer also its update and fixed point."""
        model, nx, ny = self.model, self.nx, self.ny
        T = np.zeros((nx, self.history_size))
        if self.measured:
            T[:, self._xs], T[:, self._xp] = np.eye(nx), -np.eye(nx)
            return T
        L = np.asarray(model.L)
        ILC = np.eye(nx) - L @ model.C
        # xhat_k = F h_k = L y_k + (I - LC) (A xhat_{k-1} + B u_{k-1} + Bv v_{k-1})
        self._F = np.zeros((nx, self.history_size))
        self._F[:, :ny], self._F[:, self._xs] = L, ILC @ model.A
        self._F[:, self._uo : self._vo] = ILC @ model.B
        nd = self.nd
        self._F[:, self._vo + nd : self._vo + 2 * nd] = ILC @ model.Bv  # v_{k-1}
        T[:, self._xs] = -np.eye(nx)
        T += self._F
        # Observer fixed point for constant (y, u, v): xhat = rest @ [y; u; v].
        Fy, Fx = self._F[:, :ny], self._F[:, self._xs]
        Fu, Fv = self._F[:, self._uo : self._vo], ILC @ model.Bv
        self._rest = np.linalg.solve(np.eye(nx) - Fx, np.hstack([Fy, Fu, Fv]))
        self._buf = np.zeros(nx)
        return T

    def _prediction_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``Phi`` (rows ``C (A + ... + A^j)``) and ``G`` (step responses ``S_{j-i}``), eq. (19)."""
        A, B, C = self.model.A, self.model.B, self.model.C
        N, Nu, nx, ny, nu = self.N, self.Nu, self.nx, self.ny, self.nu
        Phi = np.zeros((N, ny, nx))
        S = np.zeros((N + 1, ny, nu))  # S_j = sum_{p<j} C A^p B
        Ap, acc = np.eye(nx), np.zeros((ny, nx))
        for j in range(1, N + 1):
            S[j] = S[j - 1] + C @ Ap @ B
            Ap = Ap @ A
            acc = acc + C @ Ap
            Phi[j - 1] = acc
        G = np.zeros((N, ny, Nu, nu))
        first = blocking.starts(self.blocks)  # each block's move acts from its first sample
        for j in range(1, N + 1):
            for i in range(Nu):
                if first[i] < j:
                    G[j - 1, :, i, :] = S[j - first[i]]
        return Phi.reshape(N * ny, nx), G.reshape(N * ny, self.nv)

    # -- the paper's maps -------------------------------------------------------------------
    @property
    def Sy(self) -> np.ndarray:
        """Map of the measured ``y_k`` in ``f`` (eq. (19)): the stacked identities."""
        return np.tile(np.eye(self.ny), (self.N, 1))

    @property
    def Sx(self) -> np.ndarray:
        """Map of ``dx_k`` in ``f``: rows ``C (A + ... + A^j)`` (eq. (19))."""
        return self._Phi.copy()

    # -- history ------------------------------------------------------------------------------
    @property
    def input_slice(self) -> slice:
        """Where ``u_{k-1}`` sits in the history vector."""
        return slice(self._uo, self._vo)

    def steady_history(self, y: np.ndarray, u: np.ndarray,
                       v: np.ndarray | None = None) -> np.ndarray:
        """A history at rest at output ``y``, input ``u`` and disturbance ``v`` (``dx = 0``).

        Observer: ``xhat`` is the observer's fixed point for constant ``(y, u, v)``.
        Measured: the states are unknown until the first measurement (NaN placeholders;
        the first :meth:`measure` sets ``x_{k-1} = x_k``).
        """
        nd = self.nd
        vk = np.zeros(nd) if v is None else np.asarray(v, dtype=float)
        tail = [np.tile(vk, 2), np.zeros((self.N - 1) * nd)] if nd else []
        if self.measured:
            return np.concatenate([y, np.full(2 * self.nx, np.nan), u] + tail)
        return np.concatenate([y, self._rest @ np.concatenate([y, u, vk]), u] + tail)

    def measure(self, h: np.ndarray, out: np.ndarray, y: np.ndarray, primed: bool = True,
                x: np.ndarray | None = None, v: np.ndarray | None = None,
                v_preview: np.ndarray | None = None) -> None:
        """Write into ``out`` the history ``h`` with ``y_k`` (and, if measured, ``x_k``) in.

        ``primed=False`` (no measurement yet): a bumpless start, zero state increment.
        ``x`` defaults to the state staged by :meth:`stage_state`.  ``v`` and
        ``v_preview`` as in :meth:`ofmpc.Predictor.measure`.  ``h`` is not modified.
        """
        ny, uslot = self.ny, self.input_slice
        out[uslot] = h[uslot]
        if self.nd:
            _dist.statespace_measure(self, h, out, v, primed, v_preview)
        if self.measured:
            xk = self._staged if x is None else x
            if xk is None:
                raise MeasurementError(
                    "x: this model's states are measured; pass them with "
                    "ofmpc.StateSpaceMPC.step(y, w, x=...)"
                )
            prev = h[self._xs]
            out[self._xp] = prev if primed and not np.isnan(prev[0]) else xk
            out[self._xs] = xk
        elif primed:
            out[self._xs] = h[self._xs]
        else:
            vk = out[self._vo : self._vo + self.nd]
            out[self._xs] = self._rest @ np.concatenate([y, h[uslot], vk])
        out[:ny] = y

    def preview_response(self, v_future: Any, h: np.ndarray) -> np.ndarray:
        """The extra free response of a preview of ``v`` (as :class:`~ofmpc.Predictor`)."""
        return _dist.preview_response(self, v_future, h)

    def stage_state(self, x: np.ndarray | None) -> None:
        """Set (or clear) the measured ``x_k`` the next :meth:`measure` uses."""
        self._staged = x

    def push_input(self, h: np.ndarray, u: np.ndarray) -> None:
        """Commit the step (in place): store ``xhat_k`` (observer) and the applied ``u_k``."""
        if not self.measured:
            np.dot(self._F, h, out=self._buf)
            h[self._xs] = self._buf
        h[self.input_slice] = u

    def shift_in(self, h: np.ndarray, u: np.ndarray, out: np.ndarray, y: np.ndarray) -> None:
        """:meth:`measure` (primed) of ``h`` after :meth:`push_input` of ``u``, into ``out``."""
        pushed = h.copy()  # h itself is not modified
        self.push_input(pushed, u)
        self.measure(pushed, out, y)

    def state_increment(self, h: np.ndarray) -> np.ndarray:
        """``dx_k`` (or its estimate) from the history ``h_k``."""
        return self.dx_map @ h

    # -- per step -------------------------------------------------------------------------------
    def free_response(self, h: np.ndarray) -> np.ndarray:
        """``f = y_k + Sx dx_k = M h`` (eq. (22)), shape ``(N ny,)``."""
        return self.M @ h

    def predict(self, h: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``y_hat = f + G du`` as an ``(N, ny)`` array (eq. (21))."""
        return (self.M @ h + self.G @ v).reshape(self.N, self.ny)


# Public in ofmpc.statespace: keep the module it is documented (and pickled) under.
StateSpacePredictor.__module__ = "ofmpc.statespace"
