r"""Adaptive operation: online identification feeding the predictor (the paper, Sec. VI).

:class:`AdaptiveMPC` wraps an :class:`~ofmpc.MPC` (composition) and an
:class:`~ofmpc.identification.RLSEstimator`.  Each step the estimator takes the measured
``y_k`` and the input applied over ``[k-1, k)``; every ``update_every`` steps the current
estimate is compared with the model in use by the **relative change of the step
response over the prediction horizon**,

.. math::

    \delta = \frac{\| S_{new} - S_{used} \|_F}{\| S_{used} \|_F}, \qquad
    S = [s_1; \dots; s_N], \; s_j = \text{output at } k+j \text{ after a unit step at } k

``S`` is the first block column of ``G`` (eq. (19)): exactly what the controller's
plans depend on over its horizon.  Only when ``delta > change_tol`` (and the estimate
passes the checks: finite, stable within ``stability_margin``, a well-posed problem) is a
new :class:`~ofmpc.MPC` built -- ``G``, the free-response map ``M``, the least-squares
and QP data and the backends' factorisations -- and the old controller's history and
plan are handed over with :meth:`MPC.state` / :meth:`MPC.restore`.  The incremental
form anchors every prediction on the measured ``y_k``, so the switch is bumpless: at
rest the first move after a model change is zero whatever the new model.

Safe start: an initial model, or an identification phase (:class:`Excitation`): a PRBS of
the given amplitude added to the holding input (the ``u`` of :meth:`reset`, zeros by
default) for ``steps`` samples, clipped to the limits, before control starts with the
first acceptable estimate.  An initial model must be good enough to hold the loop while
the estimates converge: the first checks see few data, and an estimate fitted to them
around a poor prior can be stable yet wrong (tests found a first-order guess of the
paper's plant replaced by a model with ``b_1 < 0`` after ten samples, and the loop
diverging).  With little prior knowledge, start with the identification phase.

What is *not* guarded: the estimate is only as good as the excitation; at rest on a
noisy plant it drifts (see :mod:`ofmpc.identification`), and the stability check is
then what keeps most drifted estimates out (in the paper's example, 10 minutes at rest
with noise 1e-4 or 1e-3 adopted 5 or 3 models, none worse than eq. (34) on the next
set-point step).  Set ``adapting = False`` to freeze the estimator.

Measured disturbances and the noise filter: the estimator identifies ``A`` and ``B``
only.  An initial model with measured disturbances (``Bv``) keeps its ``Bv`` in every
identified model (known, not identified; its effect ``sum Bv_i Delta v_{k-i}`` is taken
off the regression, so a moving ``v`` does not bias ``A`` and ``B``), and
``step(..., v=)`` goes to the inner controller.  Without such a model (no model: the
identification phase, whose models have no ``Bv``) a ``v`` is refused.  A noise filter
``T`` (the ``T=`` of the inner :class:`~ofmpc.MPC`, or the initial model's own ``T``)
is kept by every controller rebuilt.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any, cast

import numpy as np

from . import blocking
from ._adaptive_parts import (
    AdaptiveStepInfo,
    Excitation,
    _ExcitationStep,
    _padded,
    _probe_model,
    relative_change,
    step_response,
)
from ._validation import as_float_array, from_control_hint, is_control_system, positive_int
from .controller import MPC, StepInfo
from .disturbance import disturbance_signal, preview_signal
from .exceptions import ConfigurationError, MeasurementError
from .identification import RLSEstimator, prbs
from .models import ARXModel, _pad

__all__ = ["AdaptiveMPC", "AdaptiveStepInfo", "Excitation", "relative_change", "step_response"]


class AdaptiveMPC:
    """Offset-free MPC on an ARX model identified online (differenced-data RLS).

    Parameters
    ----------
    model
        The initial :class:`~ofmpc.ARXModel` (also the estimator's prior), or ``None``
        to start with the identification phase given by ``excitation``.
    N, Nu, No, Qy, Qu
        As for :class:`~ofmpc.MPC`.
    order
        ARX order identified (default: the initial model's ``n``, else 2); an initial
        model of lower order is padded with zero coefficients.
    ny, nu, dt
        Sizes and sampling period; needed only without an initial model.
    forgetting, p0, trace_max
        Of the :class:`~ofmpc.identification.RLSEstimator`: forgetting factor, initial
        covariance ``p0 I`` -- the prior uncertainty of the parameters; default 10 with
        an initial model (suits the scale of eq. (34)), 1e4 without (the zero prior must
        not weigh) --, wind-up guard bound (default ``tr P_0 / lambda``).
    update_every
        Samples between two comparisons of the estimate with the model in use.
    change_tol
        Relative step-response change (module docstring) above which the model is
        replaced; ``np.inf`` never replaces it, 0 replaces it at every check.
    stability_margin
        Estimates with a pole of modulus ``>= 1 - stability_margin`` are not adopted;
        ``None`` accepts unstable models.
    excitation
        The :class:`Excitation` of the identification phase (required without a model).
    **mpc_options
        Passed to every :class:`~ofmpc.MPC` built (``form``, ``limits``, ``solver``,
        ``qp_solver``, ``solver_options``, ``fast_path``, ``T``, ...).  A noise filter
        ``T`` -- given here or as the initial model's ``T`` (``T=`` wins) -- is kept by
        every model adopted.

    Notes
    -----
    An initial model with measured disturbances (``Bv``, ``nd > 0``) makes
    :meth:`step` take ``v=`` (and ``v_preview=``) for the inner controller; every
    identified model keeps that ``Bv`` (it is not identified) and the estimator removes
    its effect from the data.  Started without a model, the controller has no measured
    disturbances: the identification phase and the models it identifies cannot carry
    ``Bv``, so a ``v`` is refused (:class:`~ofmpc.ConfigurationError` naming ``v``).
    """

    def __init__(self, model: ARXModel | None = None, N: int = 10, Nu: Any = None,
                 No: int = 0, Qy: Any = 1.0, Qu: Any = 0.1, *, order: int | None = None,
                 ny: int | None = None, nu: int | None = None, dt: float | None = None,
                 forgetting: float = 0.99, p0: float | None = None,
                 trace_max: float | None = None,
                 update_every: int = 10, change_tol: float = 0.05,
                 stability_margin: float | None = 0.0, excitation: Excitation | None = None,
                 **mpc_options: Any) -> None:
        if model is not None and not isinstance(model, ARXModel):
            hint = f"; {from_control_hint(model)}" if is_control_system(model) else ""
            raise ConfigurationError(
                f"model: expected an ofmpc.ARXModel or None, found {type(model).__name__}{hint}"
            )
        if model is None:
            if excitation is None or dt is None:
                raise ConfigurationError(
                    "model: without an initial model give excitation=Excitation(...) and dt "
                    "(and ny, nu, order if not 1, 1, 2)"
                )
            ny, nu, order = ny or 1, nu or 1, order or 2
        else:
            ny, nu, dt = model.ny, model.nu, model.dt
            order = order or model.n
            model = _padded(model, order)
            if model.T.size > 1 and mpc_options.get("T") is None:
                mpc_options["T"] = model.T  # rebuilt controllers keep the model's filter
        if excitation is not None and not isinstance(excitation, Excitation):
            raise ConfigurationError(
                f"excitation: expected an ofmpc.Excitation, found {excitation!r}"
            )
        self.ny, self.nu, self.dt = int(ny), int(nu), float(dt)
        self.update_every = positive_int(update_every, "update_every")
        self.change_tol = float(change_tol)
        if not self.change_tol >= 0:
            raise ConfigurationError(f"change_tol: expected a number >= 0, found {change_tol!r}")
        self.stability_margin = stability_margin
        self.excitation = excitation
        self._mpc_args = dict(N=N, Nu=Nu, No=No, Qy=Qy, Qu=Qu, **mpc_options)
        if p0 is None:
            p0 = 10.0 if model is not None else 1e4
        self.rls = RLSEstimator(order, self.ny, self.nu, self.dt, forgetting=forgetting,
                                p0=p0, initial=model, trace_max=trace_max)
        # Build once now: it validates horizons, weights, limits and options at construction.
        probe = model if model is not None else _probe_model(order, self.ny, self.nu, self.dt)
        first = MPC(probe, **self._mpc_args)
        self.N = first.N
        self.mpc: MPC | None = first if model is not None else None
        self.model: ARXModel | None = model
        # measured disturbances: the initial model's Bv, kept (not identified)
        self._Bv = None if model is None or not model.nd else model.Bv.copy()
        self._v_names = None if model is None or not model.nd else model.disturbance_names
        self._limits, self._ns = first.problem.limits, first.problem.ns
        self._response = None if model is None else step_response(model, self.N)
        self.adapting = True  # False freezes the estimate (e.g. at rest on a noisy plant)
        self.model_version = 0
        self.rebuilds = 0  # models adopted after the first
        self.checks = 0  # comparisons made in the control phase
        self.rejected = 0  # estimates that changed enough but failed the checks
        self._prbs = np.zeros((1, self.nu))
        if excitation is not None:
            amp = np.broadcast_to(as_float_array(excitation.amplitude, "amplitude"), (self.nu,))
            self._prbs = amp * prbs(2**excitation.degree - 1, excitation.degree, 1,
                                    self.nu, excitation.seed)
        self.reset()

    # -- state ----------------------------------------------------------------------------
    def reset(self, y: Any = None, u: Any = None) -> None:
        """Start afresh at rest (as :meth:`MPC.reset`); the estimate and model are kept.

        Without a model yet the identification phase restarts, holding ``u``.
        """
        u0 = np.zeros(self.nu) if u is None else MPC._signal(u, self.nu, "u", ConfigurationError)
        if self.mpc is not None:
            self.mpc.reset(y, u)
        self._u_prev = u0.copy()
        self._u_hold = u0.copy()
        self.rls.reset_data()
        self._pairs: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.rls.n + 1)
        self._since_check = 0
        self._ident_k = 0
        self._v_past: np.ndarray | None = None  # rows v_{k-1}, v_{k-2}, ... (Bv models)
        self.k = 0
        self.last: AdaptiveStepInfo | None = None

    @property
    def phase(self) -> str:
        """``"identification"`` while the model is being identified, then ``"control"``."""
        return "identification" if self.mpc is None else "control"

    @property
    def nd(self) -> int:
        """The number of measured disturbances ``v`` :meth:`step` takes (0: none)."""
        return 0 if self._Bv is None else int(self._Bv.shape[2])

    @property
    def u_prev(self) -> np.ndarray:
        """The last applied input :math:`u_{k-1}`, shape ``(nu,)`` (a copy)."""
        return self._u_prev.copy()

    @property
    def Nu(self) -> int:
        """Control horizon: the inner controller's, or the one it will be built with."""
        if self.mpc is not None:
            return self.mpc.Nu
        return len(blocking.resolve(self._mpc_args["Nu"], self.N))  # moves or blocks

    # -- the step -------------------------------------------------------------------------
    def step(self, y: Any, w: Any, *, v: Any = None, v_preview: Any = None,
             u_applied: Any = None, time_limit: float | None = None) -> np.ndarray:
        """One step: identify from ``(y_k, u_{k-1})``, maybe adopt a new model, control.

        Same arguments and errors as :meth:`MPC.step`; a rejected call changes nothing.
        ``v``/``v_preview`` (the measured disturbance) go to the inner controller; they
        need an initial model with ``Bv`` (class notes): otherwise -- in particular
        started without a model, in and after the identification phase -- they raise
        :class:`~ofmpc.ConfigurationError`.
        """
        t0 = time.perf_counter()
        yk = MPC._signal(y, self.ny, "y")
        ua = None if u_applied is None else MPC._signal(u_applied, self.nu, "u_applied")
        dist = self._disturbance(v, v_preview)
        if self.mpc is not None:
            self.mpc._reference(w)  # reject a bad reference before anything changes
        else:
            try:
                finite_w = bool(np.all(np.isfinite(as_float_array(w, "w"))))
            except ValueError as exc:
                raise MeasurementError(str(exc)) from exc
            if not finite_w:
                raise MeasurementError(f"w: expected finite values, found {w!r}")
        u_prev = self._u_prev if ua is None else ua
        known, v_past = self._known(dist.get("v"))
        self.rls.update(yk, u_prev, learn=self.adapting, known=known)
        self._v_past = v_past
        if self._pairs:
            self._pairs[-1] = (self._pairs[-1][0], u_prev)
        change, rebuilt = float("nan"), False
        self._since_check += 1
        if self._since_check >= self.update_every:
            self._since_check = 0
            change, rebuilt = self._consider()
        base: StepInfo | _ExcitationStep
        if self.mpc is None:
            u, base = self._excite(u_prev)
        else:
            u = self.mpc.step(yk, w, u_applied=ua, time_limit=time_limit, **dist)
            base = cast(StepInfo, self.mpc.last)
        self._pairs.append((yk, u.copy()))
        self._u_prev = u.copy()
        self.k += 1
        phase = "identification" if base.path == "identification" else "control"
        self.last = AdaptiveStepInfo(base, time.perf_counter() - t0, phase=phase,
                                     model_version=self.model_version, rebuilt=rebuilt,
                                     model_change=change)
        return u

    def _disturbance(self, v: Any, v_preview: Any) -> dict[str, np.ndarray]:
        """The validated ``v``/``v_preview`` of a step (nothing is changed)."""
        if v is None and v_preview is None:
            return {}
        if not self.nd:
            given = "v" if v is not None else "v_preview"
            raise ConfigurationError(
                f"{given}: this AdaptiveMPC has no measured disturbances: the identified "
                f"models (RLS of A and B) cannot carry Bv; give an initial model with "
                f"bv=/Bv= (kept in every identified model) to use v"
                + (" (it has no model yet: identification phase)" if self.mpc is None else "")
            )
        out = {}
        if v is not None:
            out["v"] = disturbance_signal(v, self.nd, "v")
        if v_preview is not None:
            out["v_preview"] = preview_signal(v_preview, self.nd, "v_preview")
        return out

    def _known(self, v: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The known part ``sum_i Bv_i (v_{k-i} - v_{k-i-1})`` of ``Delta y_k``.

        And the past values with ``v_k`` shifted in (``None``: the last one held), for
        the caller to commit once the estimator has taken the sample.
        """
        if self._Bv is None:
            return None, None
        past = self._v_past
        if past is None:  # at rest at the first value
            past = np.tile(np.zeros(self.nd) if v is None else v, (self._Bv.shape[0] + 1, 1))
        known = np.einsum("ijk,ik->j", self._Bv, past[:-1] - past[1:])
        vk = past[0] if v is None else v
        return known, np.vstack([vk[None], past[:-1]])

    def _excite(self, u_prev: np.ndarray) -> tuple[np.ndarray, _ExcitationStep]:
        """The identification input: holding input + PRBS, within the limits."""
        clock = self.excitation.clock if self.excitation is not None else 1
        target = self._u_hold + self._prbs[(self._ident_k // clock) % len(self._prbs)]
        self._ident_k += 1
        lim = self._limits
        if lim is not None:
            du = np.clip(target - u_prev, lim.du_min, lim.du_max)
            target = np.clip(u_prev + du, lim.u_min, lim.u_max)
        Nu = self.Nu
        info = _ExcitationStep(k=self.k, u=target, du=target - u_prev,
                               plan=np.zeros((Nu, self.nu)),
                               y_pred=np.full((self.N, self.ny), np.nan),
                               slack=np.zeros(self._ns))
        return target.copy(), info

    # -- adaptation -----------------------------------------------------------------------
    def _consider(self) -> tuple[float, bool]:
        """Compare the estimate with the model in use; adopt it if it changed enough."""
        if self.mpc is None and self._ident_k < (self.excitation.steps if self.excitation else 0):
            return float("nan"), False
        try:
            candidate = self.rls.model()
        except ConfigurationError:
            return float("nan"), False  # no input effect estimated yet
        response = step_response(candidate, self.N)
        if self._response is None:  # identification phase: no model in use yet
            change = float("inf")
        else:
            self.checks += 1
            change = relative_change(response, self._response)
            if not change > self.change_tol:
                return change, False
        if not self._acceptable(candidate):
            self.rejected += 1
            return change, False
        try:
            self._adopt(candidate, response)
        except ConfigurationError:
            self.rejected += 1
            return change, False
        return change, True

    def _acceptable(self, model: ARXModel) -> bool:
        if self.stability_margin is None:
            return True
        return model.is_stable(self.stability_margin)

    def set_model(self, model: ARXModel) -> None:
        """Adopt ``model`` now (bumpless: the controller's history and plan carry over).

        The estimator is not changed; a model of lower order is padded with zeros.  A
        model without ``Bv`` keeps the one in use; the controller's noise filter ``T``
        replaces the model's.
        """
        if not isinstance(model, ARXModel) or (model.ny, model.nu) != (self.ny, self.nu) or (
                model.nd not in (0, self.nd)):
            raise ConfigurationError(f"model: expected an ARXModel with ny={self.ny}, nu={self.nu}"
                                     f" and nd={self.nd} (or 0: the Bv in use is kept)")
        model = _padded(model, self.rls.n)
        self._adopt(model, step_response(model, self.N))

    def _adopt(self, model: ARXModel, response: np.ndarray) -> None:
        if self._Bv is not None and not model.nd:  # an identified model: the known Bv
            model = ARXModel(A=model.A, B=model.B, Bv=_pad(self._Bv, model.n), dt=model.dt,
                             disturbance_names=self._v_names)
        new = MPC(model, **self._mpc_args)
        if self.mpc is not None:
            new.restore(self.mpc.state(), same_model=False)
            self.rebuilds += 1
            self.model_version += 1
        else:
            new.restore(self._replayed_state(new), same_model=False)
        self.mpc, self.model, self._response = new, model, response

    def _replayed_state(self, mpc: MPC) -> dict[str, Any]:
        """The new controller's state after the recorded samples ``(y_j, u_j)``, j < k."""
        pred, state = mpc.predictor, mpc.state()
        y0, u0 = self._pairs[0] if self._pairs else (np.zeros(self.ny), self._u_prev)
        h = pred.steady_history(y0, u0)
        tmp = h.copy()
        for yj, uj in self._pairs:
            pred.measure(h, tmp, yj, True)
            pred.push_input(tmp, uj)
            h, tmp = tmp, h
        state.update(history=h, primed=bool(self._pairs), plan=None, k=self.k)
        return state
