"""Built-in benchmark scenarios: closed loops with reference and disturbance steps.

Each scenario is a controller configuration (model, horizons, weights, limits), a plant
with mild model mismatch, and per-sample reference and disturbance sequences chosen so
that, with limits, the limits are active part of the time (reference steps and
disturbance steps drive the unconstrained plan beyond them during transients).

Groups:

* ``core``: the paper's SISO example without and with limits, a MIMO 4x4 ARX, an
  over-actuated case (2 outputs, 3 inputs) and a delay-dominated case;
* ``scaling``: the sweep over the prediction horizon ``N`` (paper plant, ``Nu = N``) and
  over the number of channels (square MIMO, ``N = 20``, ``Nu = 5``), for the cost curves.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import control
import numpy as np

from ..controller import MPC
from ..exceptions import ConfigurationError
from ..limits import Limits
from ..models import ARXModel

DT = 0.1
DEFAULT_STEPS = 2000
#: Model (34): ZOH of 1 / (s^2 + 2 s + 1) at 0.1 s.
PAPER_PLANT = control.tf([1.0], [1.0, 2.0, 1.0])
#: Mild mismatch: gain +10 %, poles at -1 and -0.95.
PAPER_PLANT_MISMATCH = control.tf([1.1 * 0.95], [1.0, 1.95, 0.95])
PAPER_LIMITS = Limits(du_min=-0.5, du_max=0.5, u_min=-1.0, u_max=2.5)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop benchmark case.

    ``reference``, ``input_disturbance`` and ``output_disturbance`` map a number of
    steps to per-sample arrays of shape ``(steps, ny)`` / ``(steps, nu)`` / ``(steps, ny)``.
    """

    name: str
    title: str
    model: ARXModel
    plant: Any
    N: int
    Nu: int
    reference: Callable[[int], np.ndarray]
    input_disturbance: Callable[[int], np.ndarray]
    output_disturbance: Callable[[int], np.ndarray] | None = None
    No: int = 0
    Qy: Any = 1.0
    Qu: Any = 0.1
    limits: Limits | None = None
    steps: int = DEFAULT_STEPS
    group: str = "core"
    #: The sweep parameter (N or the number of channels) of a scaling scenario.
    size: int = 0
    tags: tuple[str, ...] = field(default=())

    @property
    def constrained(self) -> bool:
        """True when the scenario has limits."""
        return self.limits is not None

    @property
    def ny(self) -> int:
        """The number of outputs of the model."""
        return self.model.ny

    @property
    def nu(self) -> int:
        """The number of inputs of the model."""
        return self.model.nu

    def controller(self, solver: Any = "qr", **kwargs: Any) -> MPC:
        """A fresh controller of this scenario (``kwargs`` go to :class:`~ofmpc.MPC`)."""
        return MPC(
            self.model,
            N=self.N,
            Nu=self.Nu,
            No=self.No,
            Qy=self.Qy,
            Qu=self.Qu,
            limits=self.limits,
            solver=solver,
            **kwargs,
        )

    def signals(self, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(w, d_in, d_out)`` per sample for ``steps`` samples."""
        w = _shape(self.reference(steps), steps, self.ny, "reference")
        d_in = _shape(self.input_disturbance(steps), steps, self.nu, "input_disturbance")
        d_out = (
            np.zeros((steps, self.ny))
            if self.output_disturbance is None
            else _shape(self.output_disturbance(steps), steps, self.ny, "output_disturbance")
        )
        return w, d_in, d_out

    def describe(self) -> dict[str, Any]:
        """The configuration as plain data (for the JSON record)."""
        lim = None
        if self.limits is not None:
            lim = {
                k: np.asarray(getattr(self.limits, k), dtype=float).tolist()
                for k in ("du_min", "du_max", "u_min", "u_max", "y_min", "y_max")
            }
        return {
            "name": self.name,
            "title": self.title,
            "group": self.group,
            "size": self.size,
            "ny": self.ny,
            "nu": self.nu,
            "n": self.model.n,
            "N": self.N,
            "Nu": self.Nu,
            "No": self.No,
            "nv": self.Nu * self.nu,
            "steps": self.steps,
            "dt": self.model.dt,
            "limits": lim,
        }


def _shape(arr: np.ndarray, steps: int, size: int, name: str) -> np.ndarray:
    out = np.asarray(arr, dtype=float)
    if out.ndim == 1:
        out = out[:, None]
    if out.shape != (steps, size):
        raise ConfigurationError(f"{name}: expected shape {(steps, size)}, found {out.shape}")
    return out


def pattern(steps: int, period: int, levels: Any, phase: int = 0) -> np.ndarray:
    """Piecewise-constant sequence: ``levels`` cycled, one level per ``period`` samples.

    Sample ``k`` holds ``levels[((k + phase) // period) % len(levels)]``; the first
    ``period - phase`` samples hold ``levels[0]`` (shift with ``phase``).
    """
    lv = np.asarray(levels, dtype=float)
    idx = ((np.arange(steps) + phase) // period) % lv.shape[0]
    return lv[idx]


# -- plants and models ---------------------------------------------------------------------
def paper_model() -> ARXModel:
    """Model (34) of the paper (ZOH of (33) at 0.1 s)."""
    return ARXModel.from_control(PAPER_PLANT, dt=DT)


def coupled_arx(channels: int, nu: int | None = None, seed: int = 7) -> tuple[ARXModel, ARXModel]:
    """A stable, coupled ARX model of order 2 and a mildly mismatched plant of it.

    Diagonal ``A_i`` (one second-order denominator per output, poles 0.75-0.9); the
    ``B_i`` give a static gain ``I + 0.3 * coupling`` (``channels x nu``); the plant has
    its poles moved by up to 2 % and its ``B`` scaled by up to +-8 % per element.
    """
    nu = channels if nu is None else nu
    rng = np.random.default_rng(seed + 100 * channels + nu)
    A = np.zeros((2, channels, channels))
    A_plant = np.zeros_like(A)
    for c in range(channels):
        p1, p2 = rng.uniform(0.75, 0.9, size=2)
        A[:, c, c] = np.poly([p1, p2])[1:]
        s = rng.uniform(0.98, 1.02)
        A_plant[:, c, c] = np.poly([min(p1 * s, 0.95), min(p2 * s, 0.95)])[1:]
    gain = np.eye(channels, nu) + 0.3 * rng.uniform(-1.0, 1.0, size=(channels, nu)) * (
        1 - np.eye(channels, nu)
    )
    if nu > channels:
        gain[:, channels:] = rng.uniform(0.4, 0.9, size=(channels, nu - channels))

    def b_of(Am: np.ndarray, g: np.ndarray) -> np.ndarray:
        den = np.eye(channels) + Am.sum(axis=0)  # static gain: den^{-1} sum(B)
        total = den @ g
        return np.stack([0.6 * total, 0.4 * total])

    B = b_of(A, gain)
    B_plant = b_of(A_plant, gain) * (1.0 + 0.08 * rng.uniform(-1.0, 1.0, size=(channels, nu)))
    return ARXModel(A=A, B=B, dt=DT), ARXModel(A=A_plant, B=B_plant, dt=DT)


# -- the scenarios -------------------------------------------------------------------------
def _paper_signals():
    def ref(steps: int) -> np.ndarray:
        return pattern(steps, 100, [0.0, 1.0, -0.5, 1.5, 0.5, 2.0, 0.0], phase=80)

    def dist(steps: int) -> np.ndarray:
        return pattern(steps, 230, [0.0, 0.2, -0.1, 0.3, 0.0, -0.25], phase=50)

    return ref, dist


def paper(limits: bool = False, N: int = 10, group: str = "core") -> Scenario:
    """The paper's SISO example (model (34)), ``Nu = N``, on a mildly mismatched plant.

    Parameters
    ----------
    limits
        With the limits ``|du| <= 0.5``, ``-1 <= u <= 2.5`` (``paper-limits``).
    N
        The prediction and control horizon.
    group
        ``core``, or ``scaling`` for a point of the horizon sweep (named ``scale-N<N>``).
    """
    ref, dist = _paper_signals()
    name = "paper-limits" if limits else "paper"
    if group == "scaling":
        name = f"scale-N{N}"
    return Scenario(
        name=name,
        title=(
            f"paper SISO (34), N = Nu = {N}, Qy = 1, Qu = 0.1"
            + (", |du| <= 0.5, -1 <= u <= 2.5" if limits else ", no limits")
        ),
        model=paper_model(),
        plant=PAPER_PLANT_MISMATCH,
        N=N,
        Nu=N,
        Qy=1.0,
        Qu=0.1,
        limits=PAPER_LIMITS if limits else None,
        reference=ref,
        input_disturbance=dist,
        group=group,
        size=N if group == "scaling" else 0,
    )


def _mimo_signals(ny: int, nu: int, amplitude: float = 1.0):
    levels = np.array([0.0, 1.0, -0.6, 0.8, 0.2, -1.0, 0.5])

    def ref(steps: int) -> np.ndarray:
        cols = [
            amplitude * pattern(steps, 120, np.roll(levels, c), phase=17 * c) for c in range(ny)
        ]
        return np.column_stack(cols)

    def dist(steps: int) -> np.ndarray:
        dl = np.array([0.0, 0.15, -0.1, 0.2, 0.0, -0.15])
        return np.column_stack(
            [pattern(steps, 270, np.roll(dl, c), phase=60 + 31 * c) for c in range(nu)]
        )

    return ref, dist


def mimo(channels: int = 4, N: int = 30, Nu: int = 10, group: str = "core",
         limits: bool = True) -> Scenario:
    """A square coupled MIMO ARX case (:func:`coupled_arx`) with ``du`` and ``u`` limits.

    Parameters
    ----------
    channels
        The number of outputs and of inputs.
    N, Nu
        The prediction and control horizons.
    group
        ``core`` (named ``mimo4``), or ``scaling`` for a point of the channel sweep
        (named ``scale-ch<channels>``).
    limits
        False: the same case without limits (``mimo4-free``: the unconstrained MIMO step
        against its gain floor).
    """
    model, plant = coupled_arx(channels)
    ref, dist = _mimo_signals(channels, channels)
    name = "mimo4" if group == "core" else f"scale-ch{channels}"
    if not limits:
        name += "-free"
    return Scenario(
        name=name,
        title=f"MIMO {channels}x{channels} ARX (n = 2), N = {N}, Nu = {Nu}, "
        + ("du and u limits" if limits else "no limits"),
        model=model,
        plant=plant,
        N=N,
        Nu=Nu,
        Qy=1.0,
        Qu=0.3,
        limits=Limits(du_min=-0.3, du_max=0.3, u_min=-1.2, u_max=1.2) if limits else None,
        reference=ref,
        input_disturbance=dist,
        group=group,
        size=channels if group == "scaling" else 0,
    )


def overactuated() -> Scenario:
    """The over-actuated case: 2 outputs, 3 inputs, input 0 saturating."""
    model, plant = coupled_arx(2, nu=3)
    ref, dist = _mimo_signals(2, 3, amplitude=1.2)
    return Scenario(
        name="overactuated",
        title="over-actuated: 2 outputs, 3 inputs (n = 2), N = 20, Nu = 5; input 0 saturates",
        model=model,
        plant=plant,
        N=20,
        Nu=5,
        Qy=1.0,
        Qu=[0.2, 0.4, 0.8],
        limits=Limits(du_min=-0.4, du_max=0.4, u_min=[-0.6, -1.5, -1.5], u_max=[0.6, 1.5, 1.5]),
        reference=ref,
        input_disturbance=dist,
    )


def delay() -> Scenario:
    """The delay-dominated case: ``1/(s+1)`` with 20 samples (2 s) of dead time."""
    lag = control.tf([1.0], [1.0, 1.0])
    lag_plant = control.tf([1.1], [1.1, 1.0])
    model = ARXModel.from_control(lag, dt=DT).with_delay(20)
    plant = ARXModel.from_control(lag_plant, dt=DT).with_delay(20)

    def ref(steps: int) -> np.ndarray:
        return pattern(steps, 150, [0.0, 1.0, 0.2, 1.5, -0.5, 0.8], phase=130)

    def dist(steps: int) -> np.ndarray:
        return pattern(steps, 330, [0.0, 0.2, -0.2, 0.1], phase=80)

    return Scenario(
        name="delay",
        title="delay-dominated: 1/(s+1) with 2 s dead time (20 samples), N = 40, Nu = 5",
        model=model,
        plant=plant,
        N=40,
        Nu=5,
        Qy=1.0,
        Qu=0.5,
        limits=Limits(du_min=-0.25, du_max=0.25, u_min=-1.0, u_max=2.0),
        reference=ref,
        input_disturbance=dist,
    )


SCALING_N = (10, 20, 50, 100)
SCALING_CHANNELS = (1, 2, 4, 8)

#: name -> factory; built only when asked for.
SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "paper": lambda: paper(False),
    "paper-limits": lambda: paper(True),
    "mimo4": lambda: mimo(4),
    "mimo4-free": lambda: mimo(4, limits=False),
    "overactuated": overactuated,
    "delay": delay,
}
for _N in SCALING_N:
    SCENARIOS[f"scale-N{_N}"] = functools.partial(paper, True, N=_N, group="scaling")
for _c in SCALING_CHANNELS:
    SCENARIOS[f"scale-ch{_c}"] = functools.partial(mimo, _c, N=20, Nu=5, group="scaling")

GROUPS: dict[str, tuple[str, ...]] = {
    "core": ("paper", "paper-limits", "mimo4", "mimo4-free", "overactuated", "delay"),
    "scaling": tuple(f"scale-N{n}" for n in SCALING_N)
    + tuple(f"scale-ch{c}" for c in SCALING_CHANNELS),
}
GROUPS["all"] = GROUPS["core"] + GROUPS["scaling"]


def resolve(names: list[str] | None, steps: int | None = None) -> list[Scenario]:
    """Scenario objects for ``names`` (scenario or group names; default: ``core``)."""
    wanted: list[str] = []
    for name in names or ["core"]:
        key = name.strip().lower()
        known = {n.lower(): n for n in SCENARIOS}  # names are matched ignoring case
        expanded = GROUPS.get(key, (known.get(key, key),))
        for item in expanded:
            if item not in SCENARIOS:
                raise ConfigurationError(
                    f"scenario {name!r} is unknown; known: {sorted(SCENARIOS)}, "
                    f"groups: {sorted(GROUPS)}"
                )
            if item not in wanted:
                wanted.append(item)
    out = [SCENARIOS[n]() for n in wanted]
    if steps is not None:
        out = [replace(s, steps=steps) for s in out]
    return out
