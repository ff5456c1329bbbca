"""Run a generated controller and its Python original side by side on one closed loop."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..plants import as_plant
from ._stepper import CompiledMPC, load_state


@dataclass(frozen=True)
class Lockstep:
    """What :func:`lockstep` recorded, one entry per step.

    Attributes
    ----------
    deviation
        ``max |u_python - u_c|`` of each step.
    paths, statuses
        ``(python, c)`` pairs of each step's path and status value.
    iterations
        The C QP's iterations of each step.
    u
        The Python controller's inputs (the loop's), shape ``(steps, nu)``.
    y
        The measured outputs given to both, shape ``(steps, ny)``.
    ties
        Steps where one took the fast path and the other a QP while the unconstrained
        plan lay on a limit to rounding (``|max(W v + E h - c)| <= TIE`` relative) and
        both applied the same move: either path is right there, and rounding decides.
    """

    deviation: np.ndarray
    paths: list[tuple[str, str]]
    statuses: list[tuple[str, str]]
    iterations: np.ndarray
    u: np.ndarray
    y: np.ndarray
    ties: frozenset[int] = frozenset()

    @property
    def worst(self) -> float:
        """The largest deviation of a first move."""
        return float(self.deviation.max(initial=0.0))

    @property
    def disagreements(self) -> list[int]:
        """Steps whose path or status differ (a tie on a limit excepted: :attr:`ties`)."""
        return [k for k, (p, s) in enumerate(zip(self.paths, self.statuses, strict=True))
                if (p[0] != p[1] or s[0] != s[1]) and k not in self.ties]


#: Relative distance of the unconstrained plan to a limit within which a fast/QP
#: disagreement of two implementations is a tie (:attr:`Lockstep.ties`).
TIE = 1e-9


def tie(mpc: Any, info: Any, paths: tuple[str, str], statuses: tuple[str, str],
        dev: float) -> bool:
    """Whether a step's fast/QP disagreement is a tie on a limit (same move, plan on it).

    ``info``: the Python controller's record of the step; ``dev``: ``max |u - u_c|``.
    """
    if set(paths) != {"fast", "qp"} or set(statuses) != {"optimal"}:
        return False
    fp, h = mpc.fastpath, info.history
    if not fp.c.size or dev > TIE * max(1.0, float(np.abs(info.u).max())):
        return False
    v = fp.plan_of(np.concatenate([info.reference, h]))[0]
    margin = (fp.W @ v + fp.E @ h - fp.c) / np.maximum(1.0, np.abs(fp.c))
    return abs(float(margin.max())) <= TIE


def lockstep(mpc: Any, stepper: CompiledMPC, plant: Any, w: np.ndarray, steps: int, *,
             d_in: np.ndarray | None = None, d_out: np.ndarray | None = None,
             sync: bool = True, u0: Any = None, u_applied: Any = None) -> Lockstep:
    """Drive ``plant`` with ``mpc`` and step ``stepper`` on the same measurements.

    Parameters
    ----------
    mpc, stepper
        The Python controller and its generated twin; both are reset first (at rest at
        ``u0``, default zeros).
    plant
        Anything :func:`ofmpc.plants.as_plant` takes (``dt`` from ``mpc.model``).
    w
        The reference per step, shape ``(steps, ny)``.
    d_in, d_out
        Input and output disturbances per step (default none).
    sync
        ``True``: one loop; the stepper gets the Python controller's measurement and,
        before each step, its :meth:`~ofmpc.MPC.state`, so every step starts from the
        same state and the comparison is of the step itself.  ``False``: two closed
        loops, each controller with its own copy of the plant (the same disturbances),
        so rounding differences evolve through a stable closed loop (a shared
        measurement would feed them through the controller alone, which may be unstable
        on its own).
    u_applied
        ``None`` or a function ``u -> the input the actuator applies``: the loop applies
        it and both controllers are told (``u_applied``) at the next step.
    """
    ny, nu = mpc.ny, mpc.nu
    p = as_plant(plant, mpc.model.dt)
    q = p if sync else as_plant(plant, mpc.model.dt)
    zeros = np.zeros(nu) if u0 is None else np.broadcast_to(np.asarray(u0, float), (nu,))
    p.reset(np.array(zeros))
    q.reset(np.array(zeros))
    mpc.reset(u=zeros)
    stepper.reset(u=zeros)
    d_in = np.zeros((steps, nu)) if d_in is None else d_in
    d_out = np.zeros((steps, ny)) if d_out is None else d_out
    dev, iters = np.empty(steps), np.empty(steps, dtype=int)
    us, ys = np.empty((steps, nu)), np.empty((steps, ny))
    paths, statuses = [], []
    ties: set[int] = set()
    applied = applied_c = None
    for k in range(steps):
        y = p.output() + d_out[k]
        yc = y if sync else q.output() + d_out[k]
        if sync:
            load_state(stepper, mpc.state())
        u = mpc.step(y, w[k], u_applied=applied)
        uc = stepper.step(yc, w[k], u_applied=applied if sync else applied_c)
        info = mpc.last
        dev[k] = float(np.abs(u - uc).max())
        iters[k] = stepper.iterations
        paths.append((info.path, stepper.path))
        statuses.append((info.status.value, stepper.status.value if stepper.status else ""))
        if info.path != stepper.path and sync and tie(mpc, info, paths[-1], statuses[-1],
                                                      dev[k]):
            ties.add(k)
        if u_applied is not None:
            applied = np.asarray(u_applied(u), dtype=float)
            applied_c = np.asarray(u_applied(uc), dtype=float)
        p.advance((u if applied is None else applied) + d_in[k])
        if not sync:
            q.advance((uc if applied_c is None else applied_c) + d_in[k])
        us[k], ys[k] = u, y
    return Lockstep(dev, paths, statuses, iters, us, ys, frozenset(ties))
