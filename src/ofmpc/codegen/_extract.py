"""The one adapter between a controller's internals and the code generator.

Everything the generated C needs is read here, and only here, into a plain
:class:`StepData` of arrays; the emitter never touches the controller.  When the step core
changes its data layout, this module is the one to update.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..controller import MPC
from ..exceptions import ConfigurationError
from ..models import ARXModel
from ..predictor import Predictor
from ..statespace import StateSpacePredictor


@dataclass(frozen=True)
class RungData:
    """The QP of one rung of the relaxation ladder (the limits as configured, or softened).

    ``min 1/2 z'Hz + g'z``, ``l <= C z <= u``, ``lb <= z <= ub`` with ``g_v = K_g [w; h]``
    (a preview: ``K_gw wp + K_gh h``), ``g_s = g_slack``; the row bounds ``l0, u0`` move
    with ``row_O u_{k-1}`` (the first ``m_hard`` rows) and ``M_soft h`` (the output rows).
    """

    nz: int
    ns: int
    H: np.ndarray
    C: np.ndarray
    l0: np.ndarray
    u0: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    m_hard: int
    row_O: np.ndarray
    row_channel: np.ndarray
    M_soft: np.ndarray
    K_g: np.ndarray
    K_gw: np.ndarray
    K_gh: np.ndarray
    g_slack: float


def rung_data(P: Any) -> RungData:
    """The :class:`RungData` of the problem ``P`` (``mpc.problem`` or a ladder rung's)."""
    return RungData(
        nz=int(P.nz), ns=int(P.ns), H=np.array(P.H), C=np.array(P.C), l0=np.array(P.l0),
        u0=np.array(P.u0), lb=np.array(P.lb), ub=np.array(P.ub), m_hard=int(P.m_hard),
        row_O=np.array(P.row_O), row_channel=np.array(P.row_channel, dtype=int),
        M_soft=np.array(P.M_soft), K_g=np.array(P.K_g),
        K_gw=np.array(P.K_gw), K_gh=np.array(P.K_gh), g_slack=0.5 * float(P.soft_weight))


@dataclass(frozen=True)
class StepData:
    """The constant data of one controller's step, as plain arrays (see :func:`extract`).

    Sizes: ``ny, nu, n`` (model), ``nv = Nu nu`` (plan), ``ns`` (slacks), ``nz = nv + ns``,
    ``hs`` (history length), ``o`` (where ``u_{k-1}`` sits in the history).
    """

    ny: int
    nu: int
    n: int
    N: int
    Nu: int
    nv: int
    ns: int
    nz: int
    hs: int
    o: int
    #: the noise filter ``T = [1, t_1 .. t_m]`` (``m = 0``: none): the raw history's
    #: length, then ``p`` filtered outputs and ``q`` filtered inputs
    T: np.ndarray
    raw: int
    p: int
    q: int
    #: a state-space model's observer (``nx = 0``: an ARX model): ``xhat_k = ss_F h_k``,
    #: at rest ``xhat = ss_rest [y; u]``
    nx: int
    ss_F: np.ndarray
    ss_rest: np.ndarray
    #: the unconstrained plan: ``R v = K_c1 [w; h]`` (R upper triangular), or ``gain``
    R: np.ndarray
    K_c1: np.ndarray
    gain: np.ndarray | None
    #: a reference preview ``wp`` (rows No+1 .. N): ``R v = K_pw wp + K_ph h``
    No: int
    K_pw: np.ndarray
    K_ph: np.ndarray
    #: the fast-path rows: a plan with zero slacks meets every limit iff ``W v + E h <= c``
    W: np.ndarray
    E: np.ndarray
    c: np.ndarray
    #: the QP ``min 1/2 z'Hz + g'z``, ``l <= C z <= u``, ``lb <= z <= ub``
    H: np.ndarray
    C: np.ndarray
    l0: np.ndarray
    u0: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    m_hard: int
    row_O: np.ndarray
    row_channel: np.ndarray
    M_soft: np.ndarray
    K_g: np.ndarray
    K_gw: np.ndarray
    K_gh: np.ndarray
    g_slack: float
    #: per-input hard limits of the first move (``+-inf`` where none)
    du_min: np.ndarray
    du_max: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    has_limits: bool
    positional: bool
    constrained: bool
    fast_path: bool
    warm_start: bool
    kkt_tol: float
    data_range: float
    u_window: tuple[np.ndarray, np.ndarray]
    #: the ladder's second rung (hard output limits softened), or None
    softened: RungData | None = None
    #: measured disturbances: ``nd`` of them, their history slots from ``vo`` on
    #: (:mod:`ofmpc.disturbance`; ``nd = 0``: none)
    nd: int = 0
    vo: int = 0

    @property
    def rungs(self) -> list[RungData]:
        """The QPs tried in turn: the limits as configured, then softened (if any)."""
        first = RungData(self.nz, self.ns, self.H, self.C, self.l0, self.u0, self.lb, self.ub,
                         self.m_hard, self.row_O, self.row_channel, self.M_soft, self.K_g,
                         self.K_gw, self.K_gh, self.g_slack)
        return [first] if self.softened is None else [first, self.softened]


def preview_vector(mpc: Any, w: Any) -> np.ndarray:
    """The reference of one step as ``MPC.step`` takes it: ``(ny,)`` or the flat preview.

    A preview ``(K, ny)`` is validated whole, padded with its last row and cut to the
    weighted rows ``No+1 .. N`` (``MPC.step``'s own conversion).

    Raises
    ------
    MeasurementError
        As ``MPC.step`` for a bad reference.
    """
    from .._runtime import reference

    return reference(w, mpc.ny, mpc.N, mpc.No)


def rerecord(info: Any, u: np.ndarray, du: np.ndarray, z: np.ndarray) -> Any:
    """A copy of the step record ``info`` (``MPC.last``) with another ``u``, ``du``, plan.

    Its derived figures (plan, slacks, predictions, cost, active limits) are then those of
    ``z``: the record of the generated step, for :class:`~._twin.LockstepMPC`.
    """
    fields = list(info._f)  # StepInfo's field tuple: k, u, du, z, ..., c1 (index 17), ...
    fields[1], fields[2], fields[3], fields[17] = u, du, z[: info.z.size], None
    return type(info)._of(tuple(fields))


def refuse_reason(mpc: object) -> str | None:
    """Why ``mpc`` cannot be generated as C (None when it can)."""
    if type(mpc) is not MPC:
        return (f"mpc: expected an ofmpc.MPC, found {type(mpc).__name__} (adaptive and "
                "state-space controllers are not generated)")
    pred = mpc.predictor
    if type(pred) is StateSpacePredictor:
        if pred.measured:
            return ("model: a state-space model with measured states (observer='measured') "
                    "is not generated; its observer form is")
    elif not isinstance(mpc.model, ARXModel) or type(pred) is not Predictor:
        return f"model: {type(mpc.model).__name__} is not generated (ARX and state-space are)"
    if mpc.options["time_limit"] is not None:
        return ("time_limit: a step budget in seconds is not generated; the C QP has an "
                "iteration cap (max_iter) instead")
    return None


def _history(pred: Any) -> dict[str, Any]:
    """The history's update: ARX (its noise filter) or a state-space observer."""
    if type(pred) is StateSpacePredictor:
        return {"T": np.ones(1), "raw": int(pred.history_size), "p": 0, "q": 0,
                "nx": int(pred.nx), "ss_F": np.array(pred._F), "ss_rest": np.array(pred._rest)}
    return {"T": np.array(pred.T, dtype=float), "raw": int(pred.raw_size), "p": int(pred._p),
            "q": int(pred._q), "nx": 0, "ss_F": np.zeros((0, 0)), "ss_rest": np.zeros((0, 0))}


def extract(mpc: MPC) -> StepData:
    """Read the constant data of ``mpc``'s step (its configuration as it is now).

    Raises
    ------
    ConfigurationError
        A configuration the generator does not support; the message names it.
    """
    why = refuse_reason(mpc)
    if why is not None:
        raise ConfigurationError(why)
    pred, P, opts = mpc.predictor, mpc.problem, mpc.options
    nu, ny = pred.nu, pred.ny
    lim = P.limits
    inf = np.full(nu, np.inf)
    fp = mpc.fastpath  # the QR factor, the folded maps, the explicit gain, the fast rows
    R = np.array(fp.R, dtype=float)
    gain = None if fp.gain is None else np.array(fp.gain[0])
    fast_W, fast_E, fast_c = fp.W, fp.E, fp.c
    lo_win, hi_win = mpc._u_window
    return StepData(
        ny=ny, nu=nu, n=pred.n, N=pred.N, Nu=pred.Nu, nv=P.nv, ns=P.ns, nz=P.nz,
        hs=pred.history_size, o=pred.input_slice.start, **_history(pred),
        R=R, K_c1=np.array(fp.K_c1), gain=gain, No=int(P.No), K_pw=np.array(fp.K_pw),
        K_ph=np.array(fp.K_ph),
        W=np.array(fast_W), E=np.array(fast_E), c=np.array(fast_c),
        H=np.array(P.H), C=np.array(P.C), l0=np.array(P.l0), u0=np.array(P.u0),
        lb=np.array(P.lb), ub=np.array(P.ub), m_hard=int(P.m_hard),
        row_O=np.array(P.row_O), row_channel=np.array(P.row_channel, dtype=int),
        M_soft=np.array(P.M_soft), K_g=np.array(P.K_g), K_gw=np.array(P.K_gw),
        K_gh=np.array(P.K_gh),
        g_slack=0.5 * float(P.soft_weight),
        du_min=inf * -1 if lim is None else np.array(lim.du_min),
        du_max=inf if lim is None else np.array(lim.du_max),
        u_min=inf * -1 if lim is None else np.array(lim.u_min),
        u_max=inf if lim is None else np.array(lim.u_max),
        has_limits=lim is not None, positional=mpc.form == "positional",
        constrained=bool(mpc._constrained),
        fast_path=bool(opts["fast_path"]), warm_start=bool(opts["warm_start"]),
        kkt_tol=float(opts["kkt_tol"]), data_range=float(opts["data_range"]),
        u_window=(np.array(lo_win, dtype=float), np.array(hi_win, dtype=float)),
        softened=rung_data(mpc._rungs[1].data) if len(mpc._rungs) > 1 else None,
        nd=int(getattr(pred, "nd", 0)), vo=int(getattr(pred, "_vo", pred.history_size)),
    )
