r"""Equations of predictions, built once per (model, N, Nu) -- paper eq. (10)-(22).

Both forms write the stacked predictions ``y_hat = [y_{k+1}; ...; y_{k+N}]`` as

.. math::

    \hat{y} = f + G v, \qquad f = M h_k

where ``h_k`` is the controller's raw history vector (layout below), ``v`` the plan and
``M``, ``G`` constant matrices.

* **incremental** (the paper's offset-free method): ``v = [du_k; ...; du_{k+Nu-1}]`` and
  ``du = 0`` after ``Nu`` moves.  The ARX model differenced over two consecutive steps
  (eq. (10)-(11)) propagates output increments (eq. (12)-(16)); outputs are anchored on
  the *measured* ``y_k`` (eq. (15), (17)).  In the paper's notation
  ``f = Sy y_k + Sx dx_k + Su du~_{k-1}`` (eq. (19)-(22)); :attr:`Sy`, :attr:`Sx`,
  :attr:`Su` are those maps and ``M`` is the same map written on raw samples.
* **positional** (the baseline of the paper's Fig. 2): ``v = [u_k; ...; u_{k+Nu-1}]``,
  ``u`` held at ``u_{k+Nu-1}`` after ``Nu`` moves; the cost penalises ``u`` itself
  (eq. (23)), which is what leaves a steady-state offset.

With move blocking (``Nu`` a list of block lengths, :mod:`ofmpc.blocking`) ``v`` has one
move per block: the increment at the block's first sample (incremental) or the amplitude
held over the block (positional); ``G``'s columns are those of the per-sample plan
combined by :func:`ofmpc.blocking.expansion`.

History layout (most recent first)::

    h_k = [y_k, y_{k-1}, ..., y_{k-n}, u_{k-1}, u_{k-2}, ..., u_{k-n}]

of length ``(n + 1) ny + n nu``.  Nothing here is recomputed per control step.

Noise filter
------------
A model with a noise filter ``T = [1, t_1, ..., t_m]`` (:class:`~ofmpc.ARXModel`'s ``T``,
the observer polynomial of GPC; Clarke, Mohtadi and Tuffs, *Automatica* 23(2), 1987)
takes the output noise as :math:`T(z^{-1}) e_k` instead of the white :math:`e_k` of
eq. (2), i.e. the CARIMA model :math:`A \Delta y_k = B \Delta u_k + T e_k`.  The
filtered signals :math:`y^f = y / T`, :math:`u^f = u / T` then follow eq. (4) with white
noise, so eq. (10)-(17) apply to them unchanged: with ``y^f_k`` as the anchor (eq. (15)),

.. math::

    \hat{y}^f_{k+j} = y^f_k + \sum_{l=1}^{j} \Delta\hat{y}^f_{k+l}, \qquad
    \hat{y}_{k+j} = \sum_{i=0}^{m} t_i \hat{y}^f_{k+j-i} \quad (t_0 = 1)

with the measured filtered values where ``k + j - i <= k``.  The forced part is that of
the model (``T`` cancels against ``1/T``), so ``G`` is unchanged and only ``M`` changes:
the free response now comes from the filtered past, where the raw measurement's noise is
smoothed by :math:`1/T`.  At rest ``y^f = y / T(1)`` and ``f = y_k``, so the controller
keeps its integral action (offset-free).  The history then carries the filter's states
after the raw part (which keeps its layout above)::

    h_k = [y_k, ..., y_{k-n}, u_{k-1}, ..., u_{k-n},
           y^f_{k-1}, ..., y^f_{k-p}, u^f_{k-2}, ..., u^f_{k-q-1}]

with ``p = max(n, m)``, ``q = max(n - 1, m)``; ``y^f_k`` and ``u^f_{k-1}`` are linear in
it (``y^f_k = y_k - sum_i t_i y^f_{k-i}``), so ``M`` folds them in and an input applied
other than commanded (``u_applied``) enters the filter exactly.  ``T = [1]`` is the
predictor above, bit for bit.

Measured disturbances
---------------------
A model with measured disturbances ``v`` (``Bv``) appends their slots to the history
(``v_k, ..., v_{k-n}``, and their filtered values with ``T``) and the columns of ``M``
for them, so ``f = M h`` holds ``v`` at its measured ``v_k``; :meth:`Predictor.measure`
takes ``v=`` and :meth:`Predictor.preview_response` gives the extra free response of a
preview of future ``v``.  See :mod:`ofmpc.disturbance`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from . import blocking
from . import disturbance as _dist
from ._filtered import filtered_free_response
from ._validation import MAX_ABS, positive_int
from .exceptions import ConfigurationError, IllPosedProblemError
from .models import ARXModel

Form = Literal["incremental", "positional"]


class Predictor:
    """Constant prediction maps ``M`` and ``G`` of eq. (19)-(21) for one model and horizon.

    Parameters
    ----------
    model
        The ARX model used for prediction.
    N
        Prediction horizon (number of predicted samples, ``N >= 1``).
    Nu
        Control horizon: the number of free moves (``1 <= Nu <= N``, ``du = 0`` after
        them), or move blocking as a list of block lengths summing to at most ``N``
        (MATLAB's ``ControlHorizon`` vector: the input may change only at the start of a
        block; the last block extends to ``N``; see :mod:`ofmpc.blocking`).  Defaults
        to ``N``.  The attribute :attr:`Nu` is then the number of blocks and
        :attr:`blocks` their lengths (summing to ``N``).
    form
        ``"incremental"`` (offset-free, default) or ``"positional"``.
    """

    def __init__(
        self, model: ARXModel, N: int, Nu: int | Sequence[int] | None = None,
        form: Form = "incremental"
    ) -> None:
        if not isinstance(model, ARXModel):
            raise ConfigurationError(
                f"model: expected an ofmpc.ARXModel, found {type(model).__name__}"
            )
        self.model = model
        self.N = positive_int(N, "N")
        #: block lengths summing to N (:mod:`ofmpc.blocking`); Nu = number of free moves
        self.blocks = blocking.resolve(Nu, self.N)
        self.Nu = len(self.blocks)
        if form not in ("incremental", "positional"):
            raise ConfigurationError(
                f"form: expected 'incremental' or 'positional', found {form!r}"
            )
        self.form: Form = form
        n, ny, nu = model.n, model.ny, model.nu
        self.n, self.ny, self.nu = n, ny, nu
        self.T = np.asarray(getattr(model, "T", np.ones(1)), dtype=float)
        m = self.T.size - 1
        if m and form != "incremental":
            raise ConfigurationError(
                f"T: the noise filter {self.T.tolist()} is defined for the incremental form "
                "(it filters the increments' anchor); expected form='incremental' or T=[1]"
            )
        self.raw_size = (n + 1) * ny + n * nu
        self._p = max(n, m) if m else 0  # filtered past outputs y^f_{k-1} .. y^f_{k-p}
        self._q = max(n - 1, m) if m else 0  # filtered past inputs u^f_{k-2} .. u^f_{k-q-1}
        self.history_size = self.raw_size + self._p * ny + self._q * nu
        self._o = (n + 1) * ny  # where the inputs start in the history
        self.nd = int(getattr(model, "nd", 0))  # measured disturbances (module docstring)
        self._vo = self.history_size  # where their slots start
        self.nv = self.Nu * nu
        eye_h = np.eye(self.history_size)
        y_hist, u_hist = self.split_history(eye_h)
        zero_v = np.zeros((self.N, nu, self.history_size))
        p = self.nv
        y0 = np.zeros((n + 1, ny, p))
        u0 = np.zeros((n, nu, p))
        # the plan's basis as per-sample inputs: moves at block starts / held amplitudes
        v_basis = blocking.expansion(self.blocks, nu, form).reshape(self.N, nu, p)
        with np.errstate(over="ignore", invalid="ignore"):  # checked just below
            self.M = filtered_free_response(self) if m else self._propagate(
                y_hist, u_hist, zero_v)
            self.G = self._propagate(y0, u0, v_basis)
        # NaN fails the comparison; beyond MAX_ABS the Hessian G^T G would overflow
        if not (np.abs(self.M).max() <= MAX_ABS and np.abs(self.G).max() <= MAX_ABS):
            rho = float(np.max(np.abs(model.poles())))
            raise IllPosedProblemError(
                f"N: the predictions over N = {self.N} steps overflow (the model is unstable, "
                f"largest |pole| = {rho:.4g}); expected a shorter N or a stable model"
            )
        if self.nd:  # the v slots come last (ofmpc.disturbance)
            self.M = np.hstack([self.M, _dist.free_response_columns(self)])
            self.history_size = self.M.shape[1]
        self.Pv = self.M[:, self.M.shape[1] - (self.N - 1) * self.nd :]  # preview columns
        for mat in (self.M, self.G, self.Pv):
            mat.setflags(write=False)

    # -- history --------------------------------------------------------------------
    def split_history(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Views ``(y_hist (n+1, ny, ...), u_hist (n, nu, ...))`` of a history ``h``."""
        n, ny, nu = self.n, self.ny, self.nu
        tail = h.shape[1:]
        y_hist = h[: (n + 1) * ny].reshape((n + 1, ny) + tail)
        u_hist = h[(n + 1) * ny : self.raw_size].reshape((n, nu) + tail)
        return y_hist, u_hist

    def steady_history(self, y: np.ndarray, u: np.ndarray,
                       v: np.ndarray | None = None) -> np.ndarray:
        """A history at rest: every past output equal to ``y``, every past input to ``u``.

        With a noise filter, the filtered ones equal ``y / T(1)`` and ``u / T(1)``; with
        measured disturbances every past ``v`` equals ``v`` (zeros for ``None``).
        """
        raw = [np.tile(y, self.n + 1), np.tile(u, self.n)]
        if self._p:
            g = 1.0 / self.T.sum()
            raw += [np.tile(g * y, self._p), np.tile(g * u, self._q)]
        return np.concatenate(raw + [_dist.steady(self, v)])

    @property
    def input_slice(self) -> slice:
        """Where ``u_{k-1}`` sits in the history vector."""
        o = (self.n + 1) * self.ny
        return slice(o, o + self.nu)

    def measure(self, h: np.ndarray, out: np.ndarray, y: np.ndarray, primed: bool = True,
                v: np.ndarray | None = None, v_preview: np.ndarray | None = None) -> None:
        """Write into ``out`` the history ``h`` with the new measurement ``y_k`` shifted in.

        ``primed=False`` (no measurement seen yet) fills every past output with ``y``: a
        bumpless start from wherever the plant is.  ``v`` is the measured disturbance
        ``v_k`` (shape ``(nd,)``, checked by the caller); ``None`` holds the last one.
        ``v_preview`` (shape ``(K, nd)``: ``v_{k+1}, ...``, checked by the caller) fills the
        preview slots, so that ``f = M h`` includes it; ``None``: ``v`` held at ``v_k``.
        ``h`` itself is not modified.
        """
        ny, o = self.ny, self._o
        if self._p:
            self._measure_filtered(h, out, y, primed)
        else:
            if primed:
                out[ny:o] = h[: o - ny]
                out[:ny] = y
            else:
                out[:o] = np.tile(y, self.n + 1)
            out[o:] = h[o:]
        if self.nd:
            _dist.measure(self, h, out, v, primed, v_preview)

    def preview_response(self, v_future: np.ndarray | None, h: np.ndarray) -> np.ndarray:
        r"""The extra free response ``P \delta v`` of a preview of the measured disturbance.

        ``v_future`` holds ``v_{k+1}, v_{k+2}, ...`` as rows (shape ``(K, nd)``; a 1-D
        array for ``nd = 1``), held at its last row beyond ``K``; ``h`` is the history
        after :meth:`measure` (it holds ``v_k``).  Returns the stacked ``(N ny,)`` vector
        to add to the free response without a preview (``measure(..., v_preview=...)``
        puts it into ``f = M h``); zeros for ``None``.  See :mod:`ofmpc.disturbance`.
        """
        return _dist.preview_response(self, v_future, h)

    def push_input(self, h: np.ndarray, u: np.ndarray) -> None:
        """Shift the applied ``u_k`` into the input part of ``h`` (in place)."""
        o, nu = self._o, self.nu
        if self._p:  # u^f_{k-1} from the u_{k-1} now final, then the raw inputs
            start = self.raw_size + self._p * self.ny
            uf = h[start : start + self._q * nu].reshape(self._q, nu)
            new = h[o : o + nu] - self.T[1:] @ uf[: self.T.size - 1]
            uf[1:] = uf[:-1].copy()
            uf[0] = new
            h[o + nu : self.raw_size] = h[o : self.raw_size - nu].copy()
            h[o : o + nu] = u
            return
        raw = self.raw_size
        h[o + nu : raw] = h[o : raw - nu]  # overlapping slices: numpy buffers the copy
        h[o : o + nu] = u

    def shift_in(self, h: np.ndarray, u: np.ndarray, out: np.ndarray, y: np.ndarray) -> None:
        """:meth:`measure` (primed) of ``h`` after :meth:`push_input` of ``u``, into ``out``.

        ``h`` is not modified; without a filter or measured disturbances, four copies.
        """
        ny, o, nu, raw = self.ny, self._o, self.nu, self.raw_size
        if self._p or raw != h.size:
            pushed = h.copy()
            self.push_input(pushed, u)
            self.measure(pushed, out, y)
            return
        out[:ny] = y
        out[ny:o] = h[: o - ny]
        out[o : o + nu] = u
        out[o + nu :] = h[o : raw - nu]

    def _measure_filtered(self, h: np.ndarray, out: np.ndarray, y: np.ndarray,
                          primed: bool) -> None:
        """:meth:`measure` with a noise filter.

        ``y^f_{k-1} = y_{k-1} - sum_i t_i y^f_{k-1-i}`` enters the filtered outputs,
        ``y_k`` the raw ones.
        """
        ny, o, raw = self.ny, self._o, self.raw_size
        out[o:] = h[o:]
        yf = out[raw : raw + self._p * ny].reshape(self._p, ny)
        if primed:
            old = h[raw : raw + self._p * ny].reshape(self._p, ny)
            new = h[:ny] - self.T[1:] @ old[: self.T.size - 1]
            yf[1:] = old[:-1]
            yf[0] = new
            out[ny:o] = h[: o - ny]
            out[:ny] = y
        else:
            out[:o] = np.tile(y, self.n + 1)
            yf[:] = y / self.T.sum()

    # -- the paper's maps ---------------------------------------------------------------
    @property
    def Sy(self) -> np.ndarray:
        """Map of the measured ``y_k`` in ``f`` (eq. (19)): the stacked identities."""
        return np.tile(np.eye(self.ny), (self.N, 1))

    @property
    def Sx(self) -> np.ndarray:
        """Map of ``dx_k = [dy_{k-n+1}; ...; dy_k]`` in ``f`` (eq. (19), incremental only)."""
        return self._increment_maps()[0]

    @property
    def Su(self) -> np.ndarray:
        """Map of the past input increments ``[du_{k-n+1}; ...; du_{k-1}]`` (eq. (20))."""
        return self._increment_maps()[1]

    def _increment_maps(self) -> tuple[np.ndarray, np.ndarray]:
        if self.form != "incremental":
            raise ConfigurationError("Sx/Su: defined for the incremental form only")
        if self._p:
            raise ConfigurationError(
                "Sx/Su: with a noise filter T the free response is eq. (19) on the filtered "
                "data (see the module docstring); use M"
            )
        n, ny, nu = self.n, self.ny, self.nu
        px, pu = n * ny, (n - 1) * nu
        # dx_k basis, oldest first (paper order), and du~_{k-1} basis, oldest first.
        dy = np.zeros((n, ny, px + pu))
        dy[::-1] = np.eye(px, px + pu).reshape(n, ny, px + pu)  # dy[i] = dy_{k-i}
        du_past = np.zeros((n, nu, px + pu))  # du_past[i] = du_{k-i}, i >= 1
        if pu:
            du_past[1:][::-1] = np.eye(pu, px + pu, px).reshape(n - 1, nu, px + pu)
        zeros = np.zeros((self.N, nu, px + pu))
        Y = self._propagate_increments(np.zeros((ny, px + pu)), dy, du_past, zeros)
        return Y[:, :px], Y[:, px:]

    # -- propagation (used at construction only) --------------------------------------
    def _propagate(self, y_hist: np.ndarray, u_hist: np.ndarray, v: np.ndarray) -> np.ndarray:
        if self.form == "incremental":
            n = self.n
            dy = y_hist[:n] - y_hist[1 : n + 1]  # dy[i] = dy_{k-i}
            du_past = np.zeros_like(u_hist)  # du_past[i] = du_{k-i} = u_{k-i} - u_{k-i-1}
            du_past[1:] = u_hist[:-1] - u_hist[1:]
            return self._propagate_increments(y_hist[0], dy, du_past, v)
        return self._propagate_positional(y_hist, u_hist, v)

    def _propagate_increments(self, y_k, dy, du_past, dv) -> np.ndarray:
        """The incremental predictions of eq. (11)-(17).

        ``dy_{k+j} = sum_i B_i du_{k+j-i} - A_i dy_{k+j-i}``,
        ``y_{k+j} = y_{k+j-1} + dy_{k+j}``.
        """
        n, N = self.n, self.N
        A, B = self.model.A, self.model.B
        p = y_k.shape[-1]
        dys = {-i: dy[i] for i in range(n)}  # time offset -> increment
        dus = {-i: du_past[i] for i in range(1, n)}
        zero_u = np.zeros((self.nu, p))
        for j in range(N):  # dv: per-sample increments (N or fewer, zero after)
            dus[j] = dv[j] if j < dv.shape[0] else zero_u
        out = np.empty((N, self.ny, p))
        y = y_k.copy()
        for j in range(1, N + 1):
            acc = np.zeros((self.ny, p))
            for i in range(1, n + 1):
                acc += B[i - 1] @ dus[j - i] - A[i - 1] @ dys[j - i]
            dys[j] = acc
            y = y + acc
            out[j - 1] = y
        return out.reshape(N * self.ny, p)

    def _propagate_positional(self, y_hist, u_hist, v) -> np.ndarray:
        """Eq. (4) run forward: y_{k+j} = sum_i B_i u_{k+j-i} - A_i y_{k+j-i}."""
        n, N = self.n, self.N
        A, B = self.model.A, self.model.B
        ys = {-i: y_hist[i] for i in range(n)}
        us = {-i: u_hist[i - 1] for i in range(1, n)}
        for j in range(N):  # v: per-sample amplitudes (held after the last)
            us[j] = v[min(j, v.shape[0] - 1)]
        p = v.shape[-1]
        out = np.empty((N, self.ny, p))
        for j in range(1, N + 1):
            acc = np.zeros((self.ny, p))
            for i in range(1, n + 1):
                acc += B[i - 1] @ us[j - i] - A[i - 1] @ ys[j - i]
            ys[j] = acc
            out[j - 1] = acc
        return out.reshape(N * self.ny, p)

    # -- per step -------------------------------------------------------------------------
    def free_response(self, h: np.ndarray) -> np.ndarray:
        """``f = M h`` (eq. (22)), shape ``(N ny,)``."""
        return self.M @ h

    def predict(self, h: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``y_hat = f + G v`` as an ``(N, ny)`` array (eq. (21))."""
        return (self.M @ h + self.G @ v).reshape(self.N, self.ny)
