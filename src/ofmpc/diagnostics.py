"""``MPC.review()``: check a configuration before it runs (as MATLAB's ``review``).

Each check gives one :class:`Finding` (``"info"`` when it passed, ``"warning"`` or
``"error"`` otherwise) with a readable message and the figure it is based on.  The
checks use the controller's own constant data (``A_v``, the folded maps, the QR factor)
and the model; nothing is simulated.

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
* limits: ``frozen_inputs``, ``initial_input``, ``rate_vs_range``,
  ``output_limits_reachable`` and, given a reference ``w``, ``steady_state_input`` and
  ``reference_vs_output_limits``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import scipy.linalg
import scipy.optimize

from . import blocking
from ._validation import vector
from .exceptions import IllPosedProblemError
from .models import ARXModel

if TYPE_CHECKING:
    from .controller import MPC

__all__ = ["Finding", "Review", "closed_loop_matrices", "dead_times", "review"]

SEVERITIES = ("info", "warning", "error")


@dataclass(frozen=True)
class Finding:
    """One check of :meth:`MPC.review`.

    Attributes
    ----------
    severity
        ``"info"`` (passed, or for information), ``"warning"`` or ``"error"``.
    name
        The check (unique within a review), e.g. ``"closed_loop_stability"``.
    message
        What was found and, when it did not pass, what to change.
    value
        The figure the check is based on (a condition number, a spectral radius, a
        rank, a number of moves), or ``None``.
    """

    severity: str
    name: str
    message: str
    value: float | None = None


@dataclass(frozen=True)
class Review:
    """The report of :meth:`MPC.review`: a list of findings, readable with ``print``."""

    title: str
    findings: tuple[Finding, ...]

    @property
    def errors(self) -> tuple[Finding, ...]:
        """The findings of severity ``"error"``, in order."""
        return tuple(f for f in self.findings if f.severity == "error")

    @property
    def warnings(self) -> tuple[Finding, ...]:
        """The findings of severity ``"warning"``, in order."""
        return tuple(f for f in self.findings if f.severity == "warning")

    @property
    def ok(self) -> bool:
        """True when no check gave an error (warnings allowed)."""
        return not self.errors

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the checks, in order (``review[name]`` gives one finding)."""
        return tuple(f.name for f in self.findings)

    def __getitem__(self, name: str) -> Finding:
        for f in self.findings:
            if f.name == name:
                return f
        raise KeyError(f"review: no check named {name!r}; checks: {list(self.names)}")

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __str__(self) -> str:
        ne, nw = len(self.errors), len(self.warnings)
        lines = [
            f"review of {self.title}: {ne} error{'s' * (ne != 1)}, "
            f"{nw} warning{'s' * (nw != 1)}, {len(self.findings) - ne - nw} passed"
        ]
        width = max((len(f.name) for f in self.findings), default=0)
        for f in self.findings:
            tag = "ok" if f.severity == "info" else f.severity.upper()
            lines.append(f"  {tag:<8} {f.name:<{width}}  {f.message}")
        return "\n".join(lines)


# -- the checks ---------------------------------------------------------------------------
#: What a check returns: severity, message, value.
Outcome = tuple[str, str, "float | None"]


@dataclass(frozen=True)
class _Context:
    """What the checks read.

    The controller, its resolved limits, the model's steady-state gain (None for an
    integrating model), the dead times and the reference (or None).
    """

    mpc: MPC
    lim: Any
    G0: np.ndarray | None
    dead: np.ndarray
    w: np.ndarray | None


def review(mpc: MPC, w: Any = None) -> Review:
    """Check ``mpc``'s configuration.

    ``w`` (optional) is a constant reference to check against the limits at steady state.
    See :meth:`MPC.review`.
    """
    w_arr = None if w is None else vector(w, mpc.ny, "w")
    try:
        G0: np.ndarray | None = mpc.model.dcgain()
    except IllPosedProblemError:
        G0 = None
    lim = mpc.problem.limits
    ctx = _Context(mpc, lim, G0, dead_times(mpc), w_arr)
    checks = list(_CHECKS)
    if lim is None or not lim.any:
        checks.append(
            ("limits", lambda c: ("info", "no limits: the unconstrained law runs alone", None))
        )
    else:
        checks += _LIMIT_CHECKS
    findings = tuple(
        Finding(sev, name, msg, val) for name, check in checks for sev, msg, val in [check(ctx)]
    )
    return Review(title=repr(mpc), findings=findings)


def _conditioning(c: _Context) -> Outcome:
    s = np.linalg.svd(c.mpc.problem.A_v, compute_uv=False)
    cond = float((s[0] / s[-1]) ** 2) if s[-1] > 0 else np.inf
    uses_qp = c.mpc.qp is not None
    warn, err = (1e8, 1e12) if uses_qp else (1e12, 1e16)
    text = f"cond(H) = {cond:.3g} for H = A_v^T A_v (the QR path works on A_v: {cond**0.5:.3g})"
    if cond > err:
        return "error", f"{text}; expected below {err:.0e}: raise Qu, shorten N or rescale", cond
    if cond > warn:
        who = "QP backends" if uses_qp else "the QR solve"
        return "warning", f"{text}; above {warn:.0e} {who} may lose accuracy: raise Qu", cond
    return "info", text, cond


def closed_loop_matrices(mpc: MPC) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gam)`` of the loop of the unconstrained law with the model as the plant.

    The loop is ``s_{k+1} = Phi s_k + Gam w`` for a constant reference ``w``.

    The loop state ``s_k`` is the controller's history ``h_k`` (layout of its predictor)
    for an ARX model, whose outputs are a function of it (eq. (4)), and ``[x_k; h_k]``
    for a state-space model (``x`` the plant's state, ``x_{k+1} = A x_k + B u_k``,
    ``y_k = C x_k``).  The law is the first move of eq. (31), ``v_0 = F [w; h_k]`` with
    ``F = (R1^{-1} K_c1)_{1:nu}``, applied as ``u_k = u_{k-1} + v_0`` (incremental,
    eq. (32)) or ``u_k = v_0`` (positional); the controller's own ``push_input`` and
    ``measure`` carry the history to the next sample.
    """
    pred = mpc.predictor
    model: Any = mpc.model  # an ARXModel or a StateSpaceModel
    ny = pred.ny
    F = mpc.unconstrained_gain(first_move=True)
    arx = isinstance(model, ARXModel)
    nx = 0 if arx else int(model.A.shape[0])
    size = pred.history_size
    basis = np.eye(ny + nx + size)  # columns: w, x (state space), h
    out = np.empty((nx + size, basis.shape[1]))
    for col in range(basis.shape[1]):
        w, x, h = np.split(basis[:, col], [ny, ny + nx])
        h = h.copy()
        v0 = F @ np.concatenate([w, h])
        u = h[pred.input_slice] + v0 if pred.form == "incremental" else v0
        if arx:
            n = pred.n
            y_past = pred.split_history(h)[0][:n].copy()  # y_k .. y_{k-n+1}
            pred.push_input(h, u)
            u_hist = pred.split_history(h)[1]  # u_k .. u_{k-n+1}
            x_next = np.zeros(0)
            y_next = sum(model.B[i] @ u_hist[i] - model.A[i] @ y_past[i] for i in range(n))
        else:
            pred.push_input(h, u)
            x_next = model.A @ x + model.B @ u
            y_next = model.C @ x_next
        nxt = np.empty(size)
        if arx or not getattr(pred, "measured", False):
            pred.measure(h, nxt, y_next, True)
        else:
            cast(Any, pred).measure(h, nxt, y_next, True, x=x_next)  # StateSpacePredictor
        out[:, col] = np.concatenate([x_next, nxt])
    return out[:, ny:], out[:, :ny]


def _closed_loop(c: _Context) -> Outcome:
    mpc = c.mpc
    eig = np.linalg.eigvals(closed_loop_matrices(mpc)[0])
    # inputs the steady state does not see (nu > rank G(1)) can rest anywhere: as many
    # eigenvalues of the incremental loop sit at exactly 1 (neutral, not unstable)
    neutral = 0
    if mpc.form == "incremental" and c.G0 is not None:
        neutral = mpc.nu - int(np.linalg.matrix_rank(c.G0))
    note = ""
    if neutral:
        at_one = np.argsort(np.abs(eig - 1.0))[:neutral]
        if np.all(np.abs(eig[at_one] - 1.0) < 1e-6):
            eig = np.delete(eig, at_one)
            note = (
                f" ({neutral} eigenvalue{'s' * (neutral > 1)} at 1 left out: input "
                "directions without steady-state effect, neutral)"
            )
    rho = float(np.max(np.abs(eig))) if eig.size else 0.0
    text = f"spectral radius {rho:.6g} of the unconstrained law on the model{note}"
    if rho >= 1.0 - 1e-9:
        msg = (
            f"{text}; expected < 1: the nominal loop is unstable: lengthen N, "
            "raise Qu or check the model"
        )
        return "error", msg, rho
    if rho > 0.995:
        tau = -1.0 / np.log(rho)
        return "warning", f"{text}: stable but slow (time constant ~{tau:.0f} samples)", rho
    return "info", f"{text} (< 1: stable)", rho


def _margins(c: _Context) -> Outcome:
    """Report the loop's robustness margins as information.

    The classic guidelines (``M_s <= 2``, i.e. 6 dB; GM >= 2, 6 dB; PM >= 30 deg) are
    named when the loop falls short of them: they are rules of thumb, not faults, and the
    closed-loop stability has its own check.
    """
    from .exceptions import ConfigurationError
    from .lti import loop_margins

    try:
        m = loop_margins(c.mpc, points=1000)
    except ConfigurationError as exc:
        return "info", f"not computed: {exc}", None
    ms, gm, pm = m["sensitivity_peak"], m["gain_margin"], m["phase_margin"]
    gm_db = 20.0 * np.log10(gm) if np.isfinite(gm) else np.inf
    kind = "disk bounds for all inputs at once" if m["bounds"] else "at the plant input"
    text = (f"sensitivity peak Ms = {ms:.4g}, gain margin {gm:.4g} ({gm_db:.3g} dB), phase "
            f"margin {pm:.4g} deg ({kind}; loop of the unconstrained law with the model)")
    if ms > 2.0 or (not m["bounds"] and (gm < 2.0 or pm < 30.0)):
        text += ("; below the usual guidelines Ms <= 2, GM >= 2 (6 dB), PM >= 30 deg: little "
                 "robustness to model error (raise Qu, lengthen N, or a noise filter T)")
    return "info", text, ms


def _steady_state_gain(c: _Context) -> Outcome:
    ny, nu = c.mpc.ny, c.mpc.nu
    if c.G0 is None:
        msg = (
            "integrating model (I + sum A_i is singular): the steady-state gain "
            "is infinite; rank not checked"
        )
        return "info", msg, None
    rank = int(np.linalg.matrix_rank(c.G0))
    cond = float(np.linalg.cond(c.G0)) if rank else np.inf
    text = f"rank {rank} of the {ny}x{nu} steady-state gain (ny = {ny})"
    if rank < ny:
        msg = (
            f"{text}; expected {ny}: only {rank} output direction(s) can "
            "follow an arbitrary constant reference, the others keep an "
            "offset"
        )
        return "warning", msg, rank
    if cond > 1e6:
        return "warning", f"{text}, condition {cond:.3g}: some references need huge inputs", rank
    return "info", f"{text}, condition {cond:.3g}", rank


def dead_times(mpc: MPC) -> np.ndarray:
    """Input dead times in samples.

    ``y_{k+d+1}`` is the first output that ``u_k`` moves (the smallest over the outputs);
    ``-1`` for an input with no effect at all.

    From the leading zero ``B_i`` of an ARX model; for another model from the first
    move's column of the predictor's ``G`` (so ``-1`` there means no effect within N).
    """
    nu, ny = mpc.nu, mpc.ny
    if isinstance(mpc.model, ARXModel):
        first = np.any(mpc.model.B != 0.0, axis=1)  # (n, nu): B_i moves some output
    else:
        first = np.any(mpc.predictor.G[:, :nu].reshape(mpc.N, ny, nu) != 0.0, axis=1)
    out = np.full(nu, -1)
    for j in range(nu):
        nz = np.nonzero(first[:, j])[0]
        if nz.size:
            out[j] = int(nz[0])
    return out


def _dmin(c: _Context) -> int:
    live = c.dead[c.dead >= 0]
    return int(live.min()) if live.size else 0


def _horizon(c: _Context) -> Outcome:
    N, d, dmin = c.mpc.N, c.dead, _dmin(c)
    per = f" (per input {d.tolist()})" if c.mpc.nu > 1 else ""
    if dmin >= N or not np.any(d >= 0):  # (-1 everywhere: no input acts within N)
        shown = f"dead time {dmin}{per}" if np.any(d >= 0) else f"the dead time{per}"
        msg = f"N = {N}; expected N > {shown}: no predicted output depends on any move"
        return "error", msg, float(dmin)
    idle = [j for j in range(c.mpc.nu) if d[j] < 0 or d[j] >= N]
    if idle:
        msg = (
            f"input(s) {idle} move no predicted output within N = {N} (dead "
            f"times per input {d.tolist()}; -1: no effect within N): they stay "
            "at rest"
        )
        return "warning", msg, float(dmin)
    return "info", f"N = {N} > dead time {dmin}{per}", float(dmin)


def _insensitivity(c: _Context) -> Outcome:
    No, dmin = c.mpc.No, _dmin(c)
    if No < dmin:
        msg = (
            f"No = {No} < dead time {dmin}: outputs {_outputs(No + 1, dmin)} "
            f"cannot be influenced; No = {dmin} would drop them from the cost "
            "with the same plan"
        )
        return "info", msg, float(No)
    if No > dmin:
        msg = (
            f"No = {No} > dead time {dmin}: outputs {_outputs(dmin + 1, No)}, "
            "which the moves do influence, are not weighted (intended for "
            "non-minimum-phase plants)"
        )
        return "info", msg, float(No)
    return "info", f"No = {No} = dead time", float(No)


def _control_horizon(c: _Context) -> Outcome:
    Nu, dmin = c.mpc.Nu, _dmin(c)
    useful = c.mpc.N - dmin
    if useful <= 0:
        return "info", "no move acts within N (see horizon_vs_dead_time)", float(Nu)
    blocks = getattr(c.mpc.predictor, "blocks", (1,) * Nu)
    if max(blocks[:-1], default=1) > 1:  # move blocking: the moves start at the block starts
        late = int(np.count_nonzero(blocking.starts(blocks) >= useful))
        name = f"Nu = {list(blocks)} ({Nu} blocks)"
        if late:
            return "warning", (
                f"{name}: the last {late} block move(s) act after y_(k+N) (dead time "
                f"{dmin}) and stay zero; expected blocks starting before N - dead time "
                f"= {useful}"), float(Nu)
        return "info", f"{name}: every block starts before N - dead time = {useful}", float(Nu)
    if Nu > useful:
        msg = (
            f"Nu = {Nu}: the last {Nu - useful} move(s) act after y_(k+N) "
            f"(dead time {dmin}) and stay zero; expected Nu <= N - dead time "
            f"= {useful}"
        )
        return "warning", msg, float(Nu)
    return "info", f"Nu = {Nu} <= N - dead time = {useful}", float(Nu)


def _fmt(x: np.ndarray) -> str:
    """A signal for a message: ``0.5`` for one channel, ``[0.5, 1]`` for several."""
    vals = [f"{float(v):.6g}" for v in np.ravel(x)]
    return vals[0] if len(vals) == 1 else f"[{', '.join(vals)}]"


def _outputs(first: int, last: int) -> str:
    return f"y_(k+{first})" if first == last else f"y_(k+{first}..k+{last})"


# -- limits ---------------------------------------------------------------------------------
def _frozen(c: _Context) -> Outcome:
    lim = c.lim
    stuck = np.nonzero(((lim.du_min == 0.0) & (lim.du_max == 0.0)) | (lim.u_min == lim.u_max))[0]
    if stuck.size:
        msg = (
            f"input(s) {stuck.tolist()} cannot move (du_min = du_max = 0 or "
            "u_min = u_max): they are constants, not controls"
        )
        return "warning", msg, float(stuck.size)
    return "info", "every input can move", 0.0


def _initial_input(c: _Context) -> Outcome:
    u, lim = c.mpc.u_prev, c.lim
    out = np.nonzero((u < lim.u_min) | (u > lim.u_max))[0]
    if out.size:
        msg = (
            f"u_(k-1) = {_fmt(u)} lies outside [u_min, u_max] for input(s) "
            f"{out.tolist()}: the first steps will recover toward the range "
            "at the rate limit"
        )
        return "warning", msg, float(out.size)
    return "info", f"u_(k-1) = {_fmt(u)} within [u_min, u_max]", 0.0


def _rate_vs_range(c: _Context) -> Outcome:
    """Moves needed to cross the amplitude range at the rate limits, against Nu."""
    lim, Nu = c.lim, c.mpc.Nu
    span = lim.u_max - lim.u_min
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(lim.du_max > 0, span / lim.du_max, np.inf)
        down = np.where(lim.du_min < 0, span / -lim.du_min, np.inf)
    need = np.where(np.isfinite(span) & (span > 0), np.maximum(up, down), 0.0)
    worst = float(np.max(need))
    if not np.isfinite(worst) or worst <= Nu:
        value = worst if np.isfinite(worst) else None
        return "info", f"Nu = {Nu} moves at the rate limits cross every input's range", value
    j = int(np.argmax(need))
    msg = (
        f"input {j}: crossing [u_min, u_max] = [{lim.u_min[j]:g}, "
        f"{lim.u_max[j]:g}] at the rate limits takes "
        f"{int(np.ceil(worst - 1e-12))} moves but a plan has Nu = {Nu}: large "
        "reference changes are rate-limited over several plans (raise Nu, or "
        "relax du_min/du_max)"
    )
    return "warning", msg, worst


def _feasible(c: _Context, y_lo: np.ndarray, y_hi: np.ndarray) -> bool:
    """Whether some u in [u_min, u_max] has y_lo <= G0 u <= y_hi (an LP)."""
    G0, lim = c.G0, c.lim
    if G0 is None:  # integrating model: the callers do not ask
        return False
    rows, rhs = [], []
    for sign, bound in ((1.0, y_hi), (-1.0, y_lo)):
        keep = np.isfinite(bound)
        rows.append(sign * G0[keep])
        rhs.append(sign * bound[keep])
    A_ub, b_ub = np.vstack(rows), np.concatenate(rhs)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(b_ub), initial=0.0)))
    bounds = [
        (a if np.isfinite(a) else None, b if np.isfinite(b) else None)
        for a, b in zip(lim.u_min.tolist(), lim.u_max.tolist(), strict=True)
    ]
    res = scipy.optimize.linprog(
        np.zeros(G0.shape[1]), A_ub=A_ub, b_ub=b_ub + tol, bounds=bounds, method="highs"
    )
    return bool(res.status == 0)


def _output_limits_reachable(c: _Context) -> Outcome:
    lim = c.lim
    if not np.any(np.isfinite(lim.y_min) | np.isfinite(lim.y_max)):
        return "info", "no output limits", None
    if c.G0 is None:
        return "info", "integrating model: not checked", None
    if _feasible(c, lim.y_min, lim.y_max):
        return "info", "a steady state within [u_min, u_max] meets the soft output limits", None
    msg = (
        "no steady state within [u_min, u_max] meets the soft output limits "
        "[y_min, y_max]: the slack will be paid for good (relax the limits or "
        "widen the input range)"
    )
    return "warning", msg, None


def _steady_state_input(c: _Context) -> Outcome:
    w, G0, lim = c.w, c.G0, c.lim
    if w is None:
        msg = (
            "no reference given: call review(w=...) to check it against the limits at steady state"
        )
        return "info", msg, None
    if G0 is None:
        return "info", "integrating model: not checked", None
    u_ls, *_ = np.linalg.lstsq(G0, w, rcond=None)
    if np.linalg.norm(G0 @ u_ls - w) > 1e-9 * max(1.0, float(np.linalg.norm(w))):
        msg = (
            f"w = {_fmt(w)} has no exact steady state (see steady_state_gain); "
            "not checked against the limits"
        )
        return "info", msg, None
    if _feasible(c, w, w):
        text = f"w = {_fmt(w)} is reachable at steady state within [u_min, u_max]"
        return "info", text + (f" (u_ss = {_fmt(u_ls)})" if c.mpc.nu == c.mpc.ny else ""), None
    msg = (
        f"w = {_fmt(w)} needs u_ss = {_fmt(u_ls)} (nominal model), outside "
        f"[u_min, u_max] = [{_fmt(lim.u_min)}, {_fmt(lim.u_max)}]: the output "
        "will settle short of the reference"
    )
    return "warning", msg, None


def _reference_vs_output_limits(c: _Context) -> Outcome:
    w, lim = c.w, c.lim
    if w is None:
        return "info", "no reference given", None
    out = np.nonzero((w < lim.y_min) | (w > lim.y_max))[0]
    if out.size:
        msg = (
            f"w = {_fmt(w)} lies outside the soft output limits for output(s) "
            f"{out.tolist()}: the output will stop at the limit (or pay the "
            "slack)"
        )
        return "warning", msg, float(out.size)
    return "info", "w lies within the soft output limits", 0.0


def _time_budget(c: _Context) -> Outcome:
    limit, qp = c.mpc.options["time_limit"], c.mpc.qp
    if qp is None:
        return "info", "no QP backend: the QR solve needs no time budget", limit
    if limit is None:
        return "info", f"no time budget for {qp.name} (step(time_limit=...) sets one)", None
    if not qp.supports_time_limit:
        msg = (
            f"time_limit = {limit:g} s is ignored by {qp.name}, which has no time limit: "
            "only its iteration limit bounds a solve (choose daqp, osqp or clarabel)"
        )
        return "warning", msg, limit
    return "info", f"time_limit = {limit:g} s per solve, honoured by {qp.name}", limit


_CHECKS = (
    ("hessian_conditioning", _conditioning),
    ("closed_loop_stability", _closed_loop),
    ("loop_margins", _margins),
    ("steady_state_gain", _steady_state_gain),
    ("horizon_vs_dead_time", _horizon),
    ("insensitivity_vs_dead_time", _insensitivity),
    ("control_horizon_vs_dead_time", _control_horizon),
    ("time_budget", _time_budget),
)
def _nominal_transient(c: _Context) -> tuple[np.ndarray, float] | None:
    """The nominal transient from rest to ``w`` with the output limits made hard.

    The model is the plant, for ``3 N`` steps.  Returns the outputs and the largest
    multiplier of an output row, in the units of ``J`` (the QP's are ``J/2``); None when it
    cannot run.
    """
    from dataclasses import replace

    from .controller import MPC
    from .limits import Limits
    from .plants import as_plant

    mpc, w = c.mpc, c.w
    if w is None or not isinstance(mpc.limits, Limits) or not c.lim.y_channels.size:
        return None
    P = mpc.problem
    try:
        twin = MPC(mpc.model, mpc.N, _control_blocks(mpc), mpc.No, Qy=P.Qy_bar, Qu=P.Qu_bar,
                   form=mpc.predictor.form, limits=replace(mpc.limits, y_hard=True))
    except Exception:  # noqa: BLE001 - a review never fails because of its own probe
        return None
    plant = as_plant(mpc.model)
    plant.reset(np.zeros(mpc.nu))
    worst, ys = 0.0, []
    for _ in range(3 * mpc.N):
        y = plant.output()
        ys.append(y)
        u = twin.step(y, w)
        info = twin.last
        v = None if info is None or info.rung != "configured" else info.verdict
        if v is not None and v.rows is not None and v.multipliers is not None:
            on_y = v.rows >= twin.problem.m_hard  # C's rows: inputs first, then outputs
            if np.any(on_y):
                worst = max(worst, 2.0 * float(np.abs(v.multipliers[on_y]).max()))
        plant.advance(u)
    return np.array(ys), worst


def _output_limits_in_transient(c: _Context) -> Outcome:
    probe = _nominal_transient(c)
    lim, w = c.lim, c.w
    if probe is None or w is None:
        return "info", "give w (a constant reference) to check the output limits' transient", None
    free_y = _free_transient(c)
    span = np.maximum(np.abs(w), 1e-12)
    near = []
    for ch in lim.y_channels:
        peak_hi, peak_lo = free_y[:, ch].max(), free_y[:, ch].min()
        margin = 0.05 * span[ch]
        if peak_hi >= lim.y_max[ch] - margin or peak_lo <= lim.y_min[ch] + margin:
            near.append(int(ch))
    if near:
        msg = (f"the unconstrained transient to w = {_fmt(w)} comes within 5 % of an output "
               f"limit (or beyond) on output(s) {near}: the limit will be active in the "
               "transient; with model error an exactly penalised limit on rows the moves "
               "barely reach can chatter (keep Limits.y_from='auto', check the loop against "
               "a mismatched plant)")
        return "warning", msg, float(len(near))
    return "info", "the unconstrained transient stays clear of the output limits", 0.0


def _control_blocks(mpc: Any) -> Any:
    """The control horizon to rebuild ``mpc`` with: its blocks, or ``Nu``."""
    return getattr(mpc.predictor, "blocks", mpc.Nu)


def _free_transient(c: _Context) -> np.ndarray:
    from .controller import MPC
    from .simulation import simulate

    mpc, P = c.mpc, c.mpc.problem
    free = MPC(mpc.model, mpc.N, _control_blocks(mpc), mpc.No, Qy=P.Qy_bar, Qu=P.Qu_bar,
               form=mpc.predictor.form)
    return simulate(free, mpc.model, 3 * mpc.N, reference=c.w).y_true


def _soft_weight(c: _Context) -> Outcome:
    lim = c.lim
    if not lim.soft_channels.size:
        return "info", "no soft output limits", None
    probe = _nominal_transient(c)
    if probe is None:
        return "info", "give w (a constant reference) to estimate the exactness bound", None
    _, bound = probe
    text = (f"largest multiplier of the hard output rows on the nominal transient to w: "
            f"{bound:.3g} (units of J); soft_weight {lim.soft_weight:.3g}")
    if lim.soft_weight <= bound:
        return "warning", (f"{text}: below it the soft limits are not exact (the loop may "
                           "violate them where a plan within them exists): raise "
                           "soft_weight above the bound"), bound
    return "info", f"{text}: exact", bound


_LIMIT_CHECKS = (
    ("output_limits_transient", _output_limits_in_transient),
    ("soft_weight", _soft_weight),
    ("frozen_inputs", _frozen),
    ("initial_input", _initial_input),
    ("rate_vs_range", _rate_vs_range),
    ("output_limits_reachable", _output_limits_reachable),
    ("steady_state_input", _steady_state_input),
    ("reference_vs_output_limits", _reference_vs_output_limits),
)
