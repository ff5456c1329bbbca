r"""The unconstrained control law as an LTI system (as ``ss(mpc)`` in MATLAB).

Without active limits the move of one step is linear in the step's data (eq. (30)-(32)):
the QR solution ``R_1 v = c_1`` with ``c_1 = K_{c1} [w; h_k]`` (:class:`~ofmpc.Problem`)
gives the first move ``v_0 = F [w; h_k]``, ``F = (R_1^{-1} K_{c1})_{1:nu}``, and

.. math::

    u_k = u_{k-1} + v_0 \quad \text{(incremental, eq. (32))}, \qquad
    u_k = v_0 \quad \text{(positional)}.

The history is the controller's state.  With ``c_k`` the history committed after step
``k - 1`` (what :meth:`MPC.state` calls ``history``), the predictor's bookkeeping is
linear too: the measurement gives ``h_k = S c_k + E y_k`` (:meth:`Predictor.measure`),
the applied input ``c_{k+1} = P_h h_k + P_u u_k`` (:meth:`Predictor.push_input`).  With
``u_k = L h_k + F_w w_k`` (``L = F_h`` plus, incremental, the selector of ``u_{k-1}``)
the law is the discrete state-space system

.. math::

    c_{k+1} = (P_h + P_u L) S\, c_k + P_u F_w\, w_k + (P_h + P_u L) E\, y_k, \qquad
    u_k = L S\, c_k + F_w\, w_k + L E\, y_k

from ``(w_k, y_k)`` (a constant reference over the horizon) to ``u_k``.  ``S``, ``E``,
``P_h``, ``P_u`` are read off the predictor's own methods on unit vectors, so the system
reproduces the controller's moves (to rounding) for any predictor with that interface,
the noise-filtered one included.  It is not minimal: its order is the history's size.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import control
import numpy as np

from .exceptions import ConfigurationError

if TYPE_CHECKING:
    from .controller import MPC

__all__ = ["law_matrices", "linear_law", "loop_margins", "model_system"]


def law_matrices(mpc: MPC) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of :func:`linear_law`.

    ``B`` and ``D`` have the ``w`` columns first, then the ``y`` columns.
    """
    pred = mpc.predictor
    if getattr(pred, "measured", False):
        raise ConfigurationError(
            "mpc: a controller of a state-space model with measured states takes x_k as a "
            "third input; its linear law is not exported (use an observer model)"
        )
    ny, nu, H = pred.ny, pred.nu, pred.history_size
    F = mpc.unconstrained_gain(first_move=True)  # v_0 = F [w; h_k]
    Fw, Fh = F[:, :ny], F[:, ny:]
    L = Fh.copy()
    if pred.form == "incremental":
        L[:, pred.input_slice] += np.eye(nu)
    S, E = np.empty((H, H)), np.empty((H, ny))
    Ph, Pu = np.empty((H, H)), np.empty((H, nu))
    out, zero_y, zero_u, zero_h = np.empty(H), np.zeros(ny), np.zeros(nu), np.zeros(H)
    for i, e in enumerate(np.eye(H)):
        pred.measure(e, out, zero_y, True)
        S[:, i] = out
        h = e.copy()
        pred.push_input(h, zero_u)
        Ph[:, i] = h
    for j, e in enumerate(np.eye(ny)):
        pred.measure(zero_h, out, e, True)
        E[:, j] = out
    for j, e in enumerate(np.eye(nu)):
        h = zero_h.copy()
        pred.push_input(h, e)
        Pu[:, j] = h
    N_ = Ph + Pu @ L
    A = N_ @ S
    B = np.hstack([Pu @ Fw, N_ @ E])
    C = L @ S
    D = np.hstack([Fw, L @ E])
    return A, B, C, D


def linear_law(mpc: MPC) -> control.StateSpace:
    """The unconstrained law of ``mpc`` as a discrete python-control ``StateSpace``.

    Inputs ``[w_k; y_k]`` (``2 ny``: a constant reference, then the measurement), outputs
    ``u_k`` (``nu``), sampling period ``mpc.model.dt``, state the controller's committed
    history (module docstring).  From the state ``mpc.state()["history"]`` it gives the
    moves :meth:`MPC.step` gives while no limit is active (on the fast path or without
    limits).  Close it around a plant ``Gp`` (from ``u`` to ``y``) with
    ``control.feedback(Gp * law, np.vstack([np.zeros((ny, ny)), np.eye(ny)]), sign=+1)
    [:, :ny]`` (from ``w`` to ``y``; one realisation, the law's state shared by both of its
    inputs -- ``feedback(Gp, law[:, ny:], sign=+1) * law[:, :ny]`` is the same transfer
    function but duplicates the controller's integrator, a pole-zero pair at ``z = 1``).

    Examples
    --------
    >>> import ofmpc
    >>> model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    >>> law = linear_law(ofmpc.MPC(model, N=10, Qu=0.1))
    >>> law.ninputs, law.noutputs, law.dt
    (2, 1, 0.1)
    """
    A, B, C, D = law_matrices(mpc)
    names_y = list(getattr(mpc.model, "output_names", [f"y{j + 1}" for j in range(mpc.ny)]))
    names_u = list(getattr(mpc.model, "input_names", [f"u{j + 1}" for j in range(mpc.nu)]))
    return control.ss(A, B, C, D, float(mpc.model.dt),
                      inputs=[f"w[{n}]" for n in names_y] + [f"y[{n}]" for n in names_y],
                      outputs=[f"u[{n}]" for n in names_u], name="mpc_law")


def model_system(mpc: MPC) -> control.StateSpace:
    """The controller's model as a discrete ``StateSpace`` from ``u`` to ``y``.

    An ARX model (eq. (4)) in the block observer form (``-A_i`` in the first block column,
    ``B_i`` stacked, ``y_k`` the first block), a state-space model as it is.
    """
    from .conversion import _arx_observer_form
    from .models import ARXModel

    model: Any = mpc.model
    if isinstance(model, ARXModel):
        F, G, Hm = _arx_observer_form(np.asarray(model.A), np.asarray(model.B))
        return control.ss(F, G, Hm, np.zeros((model.ny, model.nu)), model.dt)
    return control.ss(model.A, model.B, model.C, np.zeros((model.ny, model.nu)), model.dt)


def loop_margins(mpc: MPC, points: int = 2000) -> dict[str, float]:
    """Stability margins of the unconstrained law in loop with the model.

    The loop is broken at the plant input.

    With the law's feedback part ``K_y`` (from ``y`` to ``u``) and the model ``P``, the
    loop transfer at the input is ``L(z) = -K_y(z) P(z)`` (negative-feedback convention)
    and the input sensitivity ``S(z) = (I + L(z))^{-1}``.  Returned:

    * ``sensitivity_peak``: ``M_s = max_w sigma_max(S(e^{j w dt}))`` over ``points``
      frequencies up to Nyquist (log-spaced);
    * ``gain_margin`` (a factor, ``inf`` when the phase never crosses -180 deg) and
      ``phase_margin`` (degrees) of ``L`` for ``nu = 1`` (``control.stability_margins``);
      for ``nu > 1`` the guaranteed disk bounds ``M_s / (M_s - 1)`` and
      ``2 arcsin(1 / (2 M_s))`` that hold for a simultaneous perturbation of every input
      channel, with ``"bounds": 1.0``.
    """
    law = linear_law(mpc)
    ny, nu = mpc.ny, mpc.nu
    L = -1.0 * (law[:, ny:] * model_system(mpc))
    dt = float(mpc.model.dt)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (L.A, L.B, L.C, L.D))
    I_x = np.eye(A.shape[0])

    def at(w: float) -> np.ndarray:  # L(e^{j w dt})
        return C @ np.linalg.solve(np.exp(1j * w * dt) * I_x - A, B) + D

    omega = np.geomspace(1e-5, 1.0, points) * np.pi / dt
    Lw = np.array([at(w) for w in omega])
    S = np.linalg.inv(np.eye(nu) + Lw)
    peak = float(np.linalg.svd(S, compute_uv=False)[:, 0].max())
    out: dict[str, float] = {"sensitivity_peak": peak, "bounds": float(nu > 1)}
    if nu == 1:
        out["gain_margin"], out["phase_margin"] = _siso_margins(lambda w: at(w)[0, 0], omega,
                                                                Lw[:, 0, 0])
    else:
        out["gain_margin"] = peak / (peak - 1.0) if peak > 1.0 else np.inf
        out["phase_margin"] = float(np.degrees(2.0 * np.arcsin(min(1.0, 1.0 / (2.0 * peak)))))
    return out


def _siso_margins(at: Any, omega: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Gain margin (factor) and phase margin (degrees) of a SISO loop ``L``.

    From its response on the grid ``omega``, each crossing refined by Brent's method on ``at``.

    Phase crossovers: ``Im L = 0`` with ``Re L < 0`` (also at Nyquist, where ``L`` is
    real); GM ``= 1 / |L|`` there, the smallest.  Gain crossovers: ``|L| = 1``; PM ``=
    180 + arg L`` (degrees, wrapped to ``(-180, 180]``), the smallest.  ``inf`` when there
    is no crossing.
    """
    from scipy.optimize import brentq

    gm, pm = np.inf, np.inf
    im, mag = values.imag, np.abs(values) - 1.0
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        w = brentq(lambda x: at(x).imag, omega[i], omega[i + 1], xtol=1e-14)
        v = at(w)
        if v.real < 0:
            gm = min(gm, 1.0 / abs(v))
    if values[-1].real < 0 and abs(values[-1].imag) < 1e-9 * max(1.0, abs(values[-1])):
        gm = min(gm, 1.0 / abs(values[-1]))  # Nyquist: L is real there
    for i in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
        w = brentq(lambda x: abs(at(x)) - 1.0, omega[i], omega[i + 1], xtol=1e-14)
        phase = np.degrees(np.angle(at(w)))  # in (-180, 180]
        pm = min(pm, 180.0 + phase if phase <= 0 else phase - 180.0)
    return float(gm), float(pm)
