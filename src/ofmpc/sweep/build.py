"""From a study and a run to the objects of one closed loop.

The objects are the model, controller, real plant, reference, disturbances and noise.

The draws of sample ``s`` come from ``numpy.random.SeedSequence(seed, spawn_key=(s,))``
alone, in a fixed order (plant gains, time constants, extra dead times per element, then
the scenario's levels, the noise level and the noise seed), so every tuning meets the same
plants and disturbances (common random numbers) and one run replays from its row.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import control
import numpy as np

from .. import signals
from ..controller import MPC
from ..exceptions import ConfigurationError, OFMPCError
from ..limits import Limits
from ..models import ARXModel
from .distributions import Dist

if TYPE_CHECKING:  # annotations only: study.py calls check_study (no import cycle)
    from .study import Signal, Study


@dataclass
class Draw:
    """What one sample drew: the real plant (ARX, exact ZOH), signals and recorded values."""

    plant: ARXModel
    reference: signals.Signal
    input_disturbance: signals.Signal
    output_disturbance: signals.Signal
    noise: np.ndarray | None
    noise_seed: int
    values: dict[str, float]  # the drawn parameters, as row columns


def rng_of(study: Study, sample: int) -> np.random.Generator:
    """The generator of sample ``sample`` (independent of the tuning and of the engine)."""
    return np.random.default_rng(np.random.SeedSequence(study.seed, spawn_key=(sample,)))


def make_model(study: Study) -> ARXModel:
    """The controller's model of ``study`` (``num``/``den``, ``a``/``b`` or ``A``/``B``).

    Raises
    ------
    ConfigurationError
        Naming the ``model`` table when the model cannot be built.
    """
    m = study.model
    try:
        if "num" in m:
            sys = control.tf(m["num"], m["den"])
            return ARXModel.from_control(sys, dt=study.dt, delay=m.get("delay"))
        if "a" in m:
            return ARXModel(a=m["a"], b=m["b"], dt=study.dt)
        return ARXModel(A=m["A"], B=m["B"], dt=study.dt)
    except (OFMPCError, ValueError, TypeError) as exc:
        raise ConfigurationError(f"model: {exc}") from exc


def mpc_keywords(study: Study, tuning: dict[str, Any]) -> dict[str, Any]:
    """The keywords of ``ofmpc.MPC`` for one tuning (fixed ones overridden by the grid)."""
    kw = {k: v for k, v in study.controller.items() if k != "limits"}
    limits = dict(study.controller.get("limits") or {})
    for key, value in tuning.items():
        if key.startswith("limits."):
            limits[key[7:]] = value
        else:
            kw[key] = value
    if limits:
        kw["limits"] = Limits(**limits)
    return kw


def make_controller(study: Study, tuning: dict[str, Any], model: ARXModel | None = None) -> Any:
    """The controller of one tuning: the study's factory (default :class:`~ofmpc.MPC`).

    Parameters
    ----------
    study
        The study.
    tuning
        One point of the grid (:meth:`Study.tunings`).
    model
        The model, when already built (:func:`make_model` otherwise).
    """
    model = make_model(study) if model is None else model
    kw = mpc_keywords(study, tuning)
    factory = study.factory if study.factory is not None else MPC
    return factory(model, **kw)


def _scale_time(poly: list[float], tau: float) -> list[float]:
    """Coefficients of ``p(tau s)`` from those of ``p(s)`` (highest power first)."""
    deg = len(poly) - 1
    return [float(c) * tau ** (deg - i) for i, c in enumerate(poly)]


def _elements(study: Study) -> tuple[list[list[list[float]]], list[list[list[float]]]]:
    """The plant's numerators and denominators as ``[ny][nu]`` lists of coefficients."""
    num, den = study.plant["num"], study.plant["den"]
    if num and all(isinstance(c, (int, float)) for c in num):
        return [[list(num)]], [[list(den)]]
    return num, den


def nominal_plant(study: Study) -> ARXModel:
    """The real plant without mismatch (every factor 1, no extra dead time)."""
    return _plant(study, None)[0]


def _plant(study: Study, rng: np.random.Generator | None) -> tuple[ARXModel, dict[str, float]]:
    """The real plant and the drawn values (``rng`` None: no mismatch, no values)."""
    num, den = _elements(study)
    ny, nu = len(num), len(num[0])
    shape = (ny, nu)
    siso = shape == (1, 1)
    mm = study.mismatch
    if rng is None:
        gain, tau, extra = np.ones(shape), np.ones(shape), np.zeros(shape)
    else:
        gain = mm["gain"].draw(rng, shape)
        tau = mm["time_constant"].draw(rng, shape)
        extra = mm["extra_delay"].draw(rng, shape)
    base = np.broadcast_to(np.asarray(study.plant.get("delay", 0), dtype=float), shape)
    delay = (base + extra).astype(int)
    snum = [
        [[gain[i, j] * c for c in _scale_time(num[i][j], tau[i, j])] for j in range(nu)]
        for i in range(ny)
    ]
    sden = [[_scale_time(den[i][j], tau[i, j]) for j in range(nu)] for i in range(ny)]
    try:
        sys = control.tf(snum, sden) if not siso else control.tf(snum[0][0], sden[0][0])
        plant = ARXModel.from_control(sys, dt=study.dt, delay=delay.tolist())
    except (OFMPCError, ValueError, TypeError) as exc:
        raise ConfigurationError(f"plant: {exc}") from exc
    values: dict[str, float] = {}
    if rng is None:
        return plant, values
    for name, arr in (("gain", gain), ("time_constant", tau), ("delay", delay)):
        for i in range(ny):
            for j in range(nu):
                values[name if siso else f"{name}[{i},{j}]"] = float(arr[i, j])
    return plant, values


def _signal(spec: Signal, rng: np.random.Generator, size: int, name: str, values: dict) -> Any:
    levels = []
    for i, dist in enumerate(spec.levels):
        level = dist.draw(rng, (size,))
        if dist.is_random:
            for j in range(size):
                values[f"{name}[{i}]" if size == 1 else f"{name}[{i},{j}]"] = float(level[j])
        levels.append(level)
    if spec.times == (0.0,):
        return signals.constant(levels[0])
    return signals.steps(list(spec.times), levels, initial=np.zeros(size))


def draw(study: Study, sample: int, ny: int, nu: int) -> Draw:
    """The plant, signals and noise of sample ``sample`` (see the module's docstring)."""
    rng = rng_of(study, sample)
    plant, values = _plant(study, rng)
    sc = study.scenario
    ref = _signal(sc["reference"], rng, ny, "reference", values)
    d_in = _signal(sc["input_disturbance"], rng, nu, "input_disturbance", values)
    d_out = _signal(sc["output_disturbance"], rng, ny, "output_disturbance", values)
    noise_dist: Dist = sc["noise"]
    noise = noise_dist.draw(rng, (ny,))
    if noise_dist.is_random:
        for j in range(ny):
            values["noise" if ny == 1 else f"noise[{j}]"] = float(noise[j])
    if np.any(noise < 0):
        raise ConfigurationError(f"scenario.noise: drew a negative standard deviation {noise}")
    noise_seed = int(rng.integers(0, 2**63 - 1))
    return Draw(plant, ref, d_in, d_out, noise if np.any(noise > 0) else None, noise_seed, values)


def check_study(study: Study) -> None:
    """Build the model, the nominal plant and every tuning's controller once, in the driver.

    This is done so that a bad value fails before any run, naming its field.
    """
    model = make_model(study)
    plant = nominal_plant(study)
    if (plant.ny, plant.nu) != (model.ny, model.nu):
        raise ConfigurationError(
            f"plant: expected {model.ny} outputs and {model.nu} inputs as the model, found "
            f"{plant.ny} and {plant.nu}"
        )
    for dist in study.scenario["noise"], *study.mismatch.values():
        if not dist.is_random:
            dist.draw(
                np.random.default_rng(0),
                (model.ny, model.nu) if dist.field.startswith("plant") else (model.ny,),
            )
    for tuning in study.tunings() or [{}]:
        try:
            make_controller(study, tuning, model)
        except (OFMPCError, ValueError, TypeError) as exc:
            raise _tuning_error(tuning, exc) from exc
        except Exception as exc:  # a user's factory may raise anything: name the tuning
            if study.factory is None:
                raise
            raise _tuning_error(tuning, exc) from exc


def _tuning_error(tuning: dict[str, Any], exc: Exception) -> ConfigurationError:
    where = ", ".join(f"{k}={v!r}" for k, v in tuning.items()) or "controller"
    keys = " / ".join(f"grid.{k}" for k in tuning) or "controller"
    text = str(exc) if isinstance(exc, (OFMPCError, ValueError)) else f"{type(exc).__name__}: {exc}"
    return ConfigurationError(f"{keys} (tuning {where}): {text}")
