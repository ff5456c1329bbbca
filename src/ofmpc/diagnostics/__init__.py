"""``MPC.review()``: check a configuration before it runs (as MATLAB's ``review``).

Each check gives one :class:`Finding` (``"info"`` when it passed, ``"warning"`` or
``"error"`` otherwise) with a readable message and the figure it is based on.  The
checks use the controller's own constant data (``A_v``, the folded maps, the QR factor)
and the model; nothing is simulated but the nominal transient of two twins built with
``mpc.clone(...)`` (:mod:`.limit_checks`).

* ``hessian_conditioning`` -- ``cond(H)`` of ``H = A_v^T A_v`` (eq. (29)-(30));
* ``closed_loop_stability`` -- the spectral radius of the loop of the *unconstrained*
  law (its first move, eq. (31)-(32)) with the model as the plant;
* ``loop_margins`` -- gain and phase margins and the sensitivity peak of the loop of the
  unconstrained law with the model, broken at the plant input
  (:func:`ofmpc.lti.loop_margins`);
* ``steady_state_gain`` -- the rank of the model's steady-state gain against ``ny``;
* ``horizon_vs_dead_time``, ``insensitivity_vs_dead_time``, ``control_horizon_vs_dead_time``
  -- ``N``, ``No`` and ``Nu`` against the input dead times (leading zero ``B_i``);
* ``time_budget`` -- a ``time_limit`` the QP backend would ignore (ProxSuite, qpsolvers);
* limits: ``output_limits_transient``, ``soft_weight``, ``frozen_inputs``,
  ``initial_input``, ``rate_vs_range``, ``output_limits_reachable`` and, given a
  reference ``w``, ``steady_state_input`` and ``reference_vs_output_limits``.

The package never imports the controller: it reads what a controller exposes
(:class:`.context.Controller`).  Its modules: :mod:`.findings` (the report),
:mod:`.loop` (the loop of the unconstrained law, horizons and dead times),
:mod:`.limit_checks` (the limits), :mod:`.checks` (:func:`review`, the list of checks).
"""

from .checks import review
from .context import Outcome
from .findings import SEVERITIES, Finding, Review
from .loop import closed_loop_matrices, dead_times

__all__ = ["SEVERITIES", "Finding", "Outcome", "Review", "closed_loop_matrices", "dead_times",
           "review"]
