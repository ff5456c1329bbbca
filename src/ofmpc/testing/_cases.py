"""The data the strategies draw: horizons, weights, tunings, whole closed-loop scenarios."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..controller import MPC
from ..limits import Limits
from ..models import ARXModel


@dataclass(frozen=True)
class Horizons:
    N: int
    Nu: int | tuple[int, ...]  # free moves, or block lengths (move blocking)
    No: int


@dataclass(frozen=True)
class Weights:
    Qy: Any
    Qu: Any


@dataclass(frozen=True)
class Tuning:
    """Horizons, weights and form: everything of an :class:`~ofmpc.MPC` but the model."""

    N: int
    Nu: int | tuple[int, ...]  # free moves, or block lengths (move blocking)
    No: int
    Qy: Any
    Qu: Any
    form: str = "incremental"

    @property
    def kwargs(self) -> dict[str, Any]:
        return {
            "N": self.N,
            "Nu": self.Nu,
            "No": self.No,
            "Qy": self.Qy,
            "Qu": self.Qu,
            "form": self.form,
        }

    def mpc(self, model: ARXModel, **kwargs: Any) -> MPC:
        """``ofmpc.MPC(model, **self.kwargs, **kwargs)``."""
        return MPC(model, **self.kwargs, **kwargs)


@dataclass
class Scenario:
    """A model, a tuning that stabilises it, a plant, signals and limits that fit together.

    ``measured_disturbance`` (per-sample ``(steps, nd)``, or ``None``) is the measured
    disturbance of a model with ``Bv``: it drives the plant's disturbance inputs and goes
    to the controller as ``v`` (:func:`ofmpc.simulate`'s ``measured_disturbance``).
    """

    model: ARXModel
    tuning: Tuning
    plant: ARXModel
    steps: int
    reference: np.ndarray
    input_disturbance: np.ndarray | None = None
    output_disturbance: np.ndarray | None = None
    limits: Limits | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    measured_disturbance: np.ndarray | None = None

    def __repr__(self) -> str:
        def sig(x: np.ndarray | None, size: int) -> str:
            if x is None:
                return "None"
            a = np.asarray(x, dtype=float).reshape(-1, size)
            if a.shape[0] == 1:
                return repr(a[0].tolist())
            change = [0] + [k for k in range(1, a.shape[0]) if np.any(a[k] != a[k - 1])]
            return "steps(" + ", ".join(f"{k}: {a[k].tolist()}" for k in change) + ")"

        ny, nu = self.model.ny, self.model.nu
        lim = "None"
        if self.limits is not None:
            r = self.limits.resolve(nu, ny)
            lim = ", ".join(
                f"{name}={getattr(r, name).tolist()}"
                for name in ("du_min", "du_max", "u_min", "u_max", "y_min", "y_max")
                if np.any(np.isfinite(getattr(r, name)))
            )
        def arx(m: ARXModel) -> str:
            bv = f", Bv={m.Bv.tolist()}" if getattr(m, "nd", 0) else ""
            return f"ARXModel(A={m.A.tolist()}, B={m.B.tolist()}{bv})"

        measured = ""
        if self.measured_disturbance is not None:
            nd = self.model.nd or self.plant.nd
            measured = f", measured_disturbance={sig(self.measured_disturbance, nd)}"
        return (
            f"Scenario(model={arx(self.model)}, tuning={self.tuning}, plant={arx(self.plant)}, "
            f"steps={self.steps}, reference={sig(self.reference, ny)}, "
            f"input_disturbance={sig(self.input_disturbance, nu)}, "
            f"output_disturbance={sig(self.output_disturbance, ny)}{measured}, "
            f"limits=Limits({lim}))"
        )

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:  # hypothesis / IPython
        printer.text(repr(self))

    def mpc(self, **kwargs: Any) -> MPC:
        """The controller: ``tuning.mpc(model, limits=limits, **kwargs)``."""
        return self.tuning.mpc(self.model, limits=self.limits, **kwargs)

    @property
    def signals(self) -> dict[str, Any]:
        """Keyword arguments for :func:`ofmpc.simulate` and the invariants.

        ``measured_disturbance`` is among them only when the scenario has one.
        """
        out: dict[str, Any] = {
            "reference": self.reference,
            "input_disturbance": self.input_disturbance,
            "output_disturbance": self.output_disturbance,
        }
        if self.measured_disturbance is not None:
            out["measured_disturbance"] = self.measured_disturbance
        return out
