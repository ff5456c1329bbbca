"""The user's own problem as a benchmark scenario: a controller factory, a plant, a reference.

From Python::

    from ofmpc import bench
    results = bench.run(bench.problem(make_mpc, plant, reference=1.0, steps=200))
    print(bench.table(results))

From the command line, ``ofmpc bench --problem my_problem.py`` imports the file and
reads the names in :data:`REQUIRED` and, if present, :data:`OPTIONAL`.
"""

from __future__ import annotations

import runpy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..controller import MPC
from ..exceptions import ConfigurationError
from .scenarios import Scenario

#: Names a ``--problem`` file must define.
REQUIRED = ("controller_factory", "plant", "reference")
#: Names a ``--problem`` file may define (the keywords of :func:`problem`).
OPTIONAL = ("steps", "input_disturbance", "output_disturbance", "name")
DEFAULT_STEPS = 500


@dataclass(frozen=True)
class ProblemScenario(Scenario):
    """A :class:`Scenario` whose controllers come from the user's factory."""

    factory: Callable[..., MPC] | None = None

    def controller(self, solver: Any = "qr", **kwargs: Any) -> MPC:
        """``factory(solver, **kwargs)``; ``kwargs`` only when a settings variant has some."""
        if self.factory is None:  # pragma: no cover - problem() always sets it
            raise ConfigurationError("ProblemScenario: no controller factory")
        return build(self.factory, solver, kwargs)


def build(factory: Callable[..., MPC], solver: Any, kwargs: dict[str, Any]) -> MPC:
    """``factory(solver, **kwargs)`` (``factory(solver)`` without options), checked."""
    kwargs = {k: v for k, v in kwargs.items() if v is not None}
    mpc = factory(solver, **kwargs) if kwargs else factory(solver)
    if not isinstance(mpc, MPC):
        raise ConfigurationError(
            f"controller_factory({solver!r}) returned {type(mpc).__name__}, expected an "
            "ofmpc.MPC"
        )
    return mpc


def problem(
    controller_factory: Callable[..., MPC],
    plant: Any,
    reference: Any,
    *,
    steps: int = DEFAULT_STEPS,
    input_disturbance: Any = 0.0,
    output_disturbance: Any = None,
    name: str = "problem",
) -> ProblemScenario:
    """A benchmark scenario of your own controller, plant and reference.

    Parameters
    ----------
    controller_factory
        ``controller_factory(solver) -> ofmpc.MPC``: your controller, built with the
        backend ``solver`` (a name such as ``"daqp"`` or a Backend).  With settings
        variants it is called as ``controller_factory(solver, solver_options=..., **opts)``
        (``opts``: MPC options such as ``warm_start``), so accept ``**kwargs`` to use them.
    plant
        What the controller drives: anything :func:`ofmpc.plants.as_plant` accepts (an
        ``ARXModel``, a python-control system, a Plant).
    reference
        A number, an array of shape ``(steps,)`` or ``(steps, ny)``, or a callable
        ``steps -> array`` of that shape.
    steps
        Closed-loop steps timed per repeat.
    input_disturbance, output_disturbance
        Like ``reference``, of shape ``(steps, nu)`` and ``(steps, ny)``.
    name
        The scenario's name in the report.

    Raises
    ------
    ConfigurationError
        The factory does not return an MPC, ``steps`` is not positive, or a signal has
        the wrong shape.
    """
    if not callable(controller_factory):
        raise ConfigurationError(
            f"controller_factory: expected a callable solver -> MPC, found "
            f"{type(controller_factory).__name__}"
        )
    if not isinstance(steps, int) or steps < 1:
        raise ConfigurationError(f"steps: expected a positive integer, found {steps!r}")
    probe = build(controller_factory, "qr", {})  # the model, horizons and limits
    sc = ProblemScenario(
        name=name,
        title=f"{name}: your controller (N = {probe.N}, Nu = {probe.Nu}) on your plant",
        model=probe.model,
        plant=plant,
        N=probe.N,
        Nu=probe.Nu,
        No=probe.No,
        limits=probe.limits,
        reference=_signal(reference, "reference", probe.ny),
        input_disturbance=_signal(input_disturbance, "input_disturbance", probe.nu),
        output_disturbance=None
        if output_disturbance is None
        else _signal(output_disturbance, "output_disturbance", probe.ny),
        steps=steps,
        group="problem",
        factory=controller_factory,
    )
    sc.signals(steps)  # shapes checked now, not inside the run
    return sc


def _signal(value: Any, name: str, size: int) -> Callable[[int], np.ndarray]:
    """A callable ``steps -> array`` for the signal ``name``.

    A callable is kept as it is; a number is held (on all ``size`` channels); an array
    must cover the run.
    """
    if callable(value):
        return value  # type: ignore[no-any-return]
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return lambda steps: np.full((steps, size), float(arr))

    def take(steps: int) -> np.ndarray:
        if arr.shape[0] < steps:
            raise ConfigurationError(
                f"{name}: has {arr.shape[0]} samples, the run needs {steps} (steps or warm-up) "
                "(give a longer array, a number or a callable steps -> array)"
            )
        return arr[:steps]

    return take


def load_problem(path: str | Path, steps: int | None = None) -> ProblemScenario:
    """The scenario defined by the Python file ``path`` (``ofmpc bench --problem``).

    The file must define :data:`REQUIRED` (``controller_factory``, ``plant``,
    ``reference``) and may define :data:`OPTIONAL`; ``steps`` given here wins over the
    file's.

    Raises
    ------
    ConfigurationError
        The file does not exist, fails to run, or lacks a required name.
    """
    file = Path(path)
    if not file.is_file():
        raise ConfigurationError(f"--problem {path}: no such file")
    try:
        names = runpy.run_path(str(file), run_name="ofmpc_bench_problem")
    except Exception as exc:
        raise ConfigurationError(
            f"--problem {path}: running the file failed: {type(exc).__name__}: {exc}"
        ) from exc
    missing = [n for n in REQUIRED if n not in names]
    if missing:
        raise ConfigurationError(
            f"--problem {path}: does not define {', '.join(missing)} (a problem file defines "
            f"{', '.join(REQUIRED)}; optional: {', '.join(OPTIONAL)})"
        )
    kwargs = {n: names[n] for n in OPTIONAL if n in names}
    kwargs.setdefault("name", file.stem)
    if steps is not None:
        kwargs["steps"] = steps
    return problem(names["controller_factory"], names["plant"], names["reference"], **kwargs)
