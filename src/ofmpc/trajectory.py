"""The record of a closed-loop run: :class:`Trajectory`."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .limits import Limits

if TYPE_CHECKING:
    import pandas as pd

#: The per-sample vector signals of a :class:`Trajectory`, with the channels they run over.
VECTOR_SIGNALS = (
    ("y", "output"),
    ("y_true", "output"),
    ("u", "input"),
    ("du", "input"),
    ("w", "output"),
    ("input_disturbance", "input"),
    ("output_disturbance", "output"),
)
#: The per-sample scalar columns of a :class:`Trajectory`.
SCALAR_SIGNALS = ("status", "path", "solve_time", "step_time", "cost")
_LIMIT_NAMES = ("du_min", "du_max", "u_min", "u_max", "y_min", "y_max")


@dataclass
class Trajectory:
    """Closed-loop record, one row per sample ``k`` (time ``t = k dt``).

    :func:`~ofmpc.simulate` returns one.  Vector signals have shape ``(len(t), ny)`` or
    ``(len(t), nu)``; ``u[k]`` is the input applied (held) over ``[t_k, t_{k+1})``.

    Attributes
    ----------
    t
        Sample times, in :attr:`time_unit`.
    y
        Measured output given to the controller (disturbed, noisy).
    y_true
        Plant output with the output disturbance but without measurement noise.
    u, du
        Applied input ``u_k`` and its increment ``u_k - u_{k-1}``.
    w
        Reference ``w_k``.
    input_disturbance, output_disturbance
        Disturbances added to the plant input and output.
    status, path
        Per step: the solver status (``Status.value``) and the path of the step
        (``"unconstrained"``, ``"fast"``, ``"qp"``, ``"fallback"``, ...), see
        :class:`~ofmpc.StepInfo`.
    solve_time, step_time
        Seconds spent in the solver and in the whole control step.
    cost
        Cost ``J`` of each step's plan.
    input_names, output_names
        Channel names (from the controller's model: ``ARXModel(input_names=...)``);
        default ``u1, ...`` and ``y1, ...``.
    time_unit
        Unit of :attr:`t` (the model's ``time_unit``, ``"s"`` by default).
    limits
        The controller's :class:`~ofmpc.Limits` (``None`` without limits); figures draw
        them.
    measured_disturbance
        The measured disturbance ``v_k`` that drove the plant, shape ``(len(t), nd)``
        (``nd = 0`` columns in a run without one).
    """

    t: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    u: np.ndarray
    du: np.ndarray
    w: np.ndarray
    input_disturbance: np.ndarray
    output_disturbance: np.ndarray
    status: np.ndarray
    path: np.ndarray
    solve_time: np.ndarray
    step_time: np.ndarray
    cost: np.ndarray
    input_names: tuple[str, ...] = field(default=())
    output_names: tuple[str, ...] = field(default=())
    time_unit: str = "s"
    limits: Limits | None = None
    measured_disturbance: np.ndarray | None = None

    def __post_init__(self) -> None:
        ny, nu = self.y.shape[1], self.u.shape[1]
        if not self.input_names:
            self.input_names = tuple(f"u{j + 1}" for j in range(nu))
        if not self.output_names:
            self.output_names = tuple(f"y{j + 1}" for j in range(ny))
        self.input_names = tuple(str(x) for x in self.input_names)
        self.output_names = tuple(str(x) for x in self.output_names)

    @property
    def e(self) -> np.ndarray:
        """Tracking error ``w - y_true``, shape ``(len(t), ny)``."""
        return self.w - self.y_true

    @property
    def dt(self) -> float:
        """Sampling period (``t[1] - t[0]``; 1.0 for a record of one sample)."""
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else 1.0

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return int(self.y.shape[1])

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return int(self.u.shape[1])

    def __len__(self) -> int:
        return int(self.t.size)

    def window(self, t0: float, t1: float) -> np.ndarray:
        """Boolean mask of samples with ``t0 <= t < t1``."""
        return (self.t >= t0 - 1e-9) & (self.t < t1 - 1e-9)

    def steady_state_error(self, t_end: float, span: float = 1.0) -> np.ndarray:
        """Mean of ``w - y_true`` over ``[t_end - span, t_end)``, per output."""
        return self.e[self.window(t_end - span, t_end)].mean(axis=0)

    def iae(self) -> np.ndarray:
        """Integral of the absolute tracking error, per output."""
        return np.abs(self.e).sum(axis=0) * self.dt

    # -- export -----------------------------------------------------------------------
    def to_pandas(self) -> pd.DataFrame:
        """The record as a :class:`pandas.DataFrame` (needs pandas).

        One row per sample, indexed by ``t``; columns are a two-level index
        ``(signal, channel)`` with the channel names of the model, for example
        ``df["y"]["position [mm]"]``, ``df["u"]`` (all inputs) or ``df["path"]`` (the
        per-step scalars, whose channel level is empty).  The tracking error is the
        signal ``"e"``.

        Examples
        --------
        >>> df = traj.to_pandas()                                    # doctest: +SKIP
        >>> df["e"].abs().max()                                      # doctest: +SKIP
        >>> df[df["path", ""] == "qp"]                               # doctest: +SKIP
        """
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the environment
            from .exceptions import BackendNotAvailable

            raise BackendNotAvailable(
                'Trajectory.to_pandas needs pandas: pip install "ofmpc[pandas]"'
            ) from exc
        data: dict[tuple[str, str], np.ndarray] = {}
        for name, kind in (*VECTOR_SIGNALS[:2], ("e", "output"), *VECTOR_SIGNALS[2:]):
            arr = getattr(self, name)
            names = self.output_names if kind == "output" else self.input_names
            for j, channel in enumerate(names):
                data[(name, channel)] = arr[:, j]
        for name in SCALAR_SIGNALS:
            data[(name, "")] = getattr(self, name)
        df = pd.DataFrame(data, index=pd.Index(self.t, name=f"t [{self.time_unit}]"))
        df.columns = pd.MultiIndex.from_tuples(list(data), names=["signal", "channel"])
        return df

    def to_npz(self, path: str | Path) -> None:
        """Save every field to a compressed ``.npz`` file (no pickles; see :meth:`from_npz`)."""
        arrays: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "limits":
                if value is not None:
                    resolved = value.resolve(self.nu, self.ny)
                    for name in _LIMIT_NAMES:
                        arrays[f"limits_{name}"] = getattr(resolved, name)
                    arrays["limits_soft_weight"] = np.array(resolved.soft_weight)
            elif f.name in ("input_names", "output_names", "time_unit"):
                arrays[f.name] = np.array(value, dtype=str)
            else:
                arrays[f.name] = value
        np.savez_compressed(path, **arrays)

    @classmethod
    def from_npz(cls, path: str | Path) -> Trajectory:
        """Load a record written by :meth:`to_npz` (also files from before the metadata)."""
        with np.load(path, allow_pickle=False) as data:
            kwargs: dict[str, Any] = {}
            for f in fields(cls):
                if f.name in ("input_names", "output_names") and f.name in data:
                    kwargs[f.name] = tuple(data[f.name].tolist())
                elif f.name == "time_unit" and f.name in data:
                    kwargs[f.name] = str(data[f.name])
                elif f.name == "limits" and "limits_u_min" in data:
                    kwargs[f.name] = Limits(
                        **{name: data[f"limits_{name}"] for name in _LIMIT_NAMES},
                        soft_weight=float(data["limits_soft_weight"]),
                    )
                elif f.name in data:
                    kwargs[f.name] = data[f.name]
            return cls(**kwargs)

    def to_csv(self, path: str | Path) -> None:
        """One row per sample; vector signals become ``y0, y1, ...`` columns.

        The columns are numbered from 0 (stable across models); :meth:`to_pandas` uses
        the channel names instead.
        """
        cols: list[tuple[str, np.ndarray]] = [("t", self.t)]
        for name, _ in VECTOR_SIGNALS:
            arr = getattr(self, name)
            cols += [(f"{name}{j}", arr[:, j]) for j in range(arr.shape[1])]
        for name in SCALAR_SIGNALS:
            cols.append((name, getattr(self, name)))
        with open(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow([c[0] for c in cols])
            for k in range(len(self)):
                writer.writerow([_fmt(c[1][k]) for c in cols])


def _fmt(x: Any) -> str:
    return repr(float(x)) if isinstance(x, (float, np.floating)) else str(x)
