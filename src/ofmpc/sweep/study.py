"""A declarative study, read from a TOML file (or a ``.py`` file).

It holds the controller's model, a tuning grid, a distribution of real plants, a scenario
and the metrics' settings.

A study file (``examples/studies/paper_robustness.toml`` is a complete one)::

    [study]        name, seed, samples (plants drawn per tuning), steps, timeout (s per run)
    [model]        the controller's model: a, b (SISO ARX) | A, B (MIMO ARX) | num, den
                   (continuous transfer function, ZOH at dt) with delay (samples); dt
    [controller]   fixed keywords of ofmpc.MPC (N, Nu, No, Qy, Qu, form, solver, qp_solver,
                   solver_options, limits = {du_min = ..., ...}, fast_path, ...)
    [grid]         keyword = [values]: the Cartesian product is the list of tunings;
                   "limits.u_max" = [...] varies one bound
    [plant]        the real plant: num, den (continuous), delay (samples), and its mismatch:
                   gain, time_constant (factors per element: G(s) -> g G(tau s)),
                   extra_delay (samples per element) -- numbers or distribution tables
    [scenario]     reference, input_disturbance, output_disturbance ({times, levels} or a
                   constant; levels may be distributions), noise (std), preview
    [metrics]      settle_band, offset_window, offset_tol, limit_tol, output_tol

A ``.py`` study defines ``STUDY`` (a dict of the same tables) and may define
``controller(model, **keywords) -> MPC``, a factory used instead of ``ofmpc.MPC``.  The
study's source text travels to the workers, so a remote cluster needs no copy of the file.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import sys
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._setup import DEFAULT_OPTIONS
from ..exceptions import ConfigurationError
from .distributions import Dist, parse

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TABLES: dict[str, frozenset[str]] = {
    "study": frozenset({"name", "description", "seed", "samples", "steps", "timeout"}),
    "model": frozenset({"a", "b", "A", "B", "num", "den", "delay", "dt"}),
    "controller": frozenset(
        {
            "N",
            "Nu",
            "No",
            "Qy",
            "Qu",
            "form",
            "limits",
            "solver",
            "qp_solver",
            "solver_options",
        }
    )
    | frozenset(DEFAULT_OPTIONS),  # the controller's options, as MPC accepts them
    "grid": frozenset(),  # checked against the controller's keywords below
    "plant": frozenset({"num", "den", "delay", "gain", "time_constant", "extra_delay"}),
    "scenario": frozenset(
        {"reference", "input_disturbance", "output_disturbance", "noise", "preview"}
    ),
    "metrics": frozenset({"settle_band", "offset_window", "offset_tol", "limit_tol", "output_tol"}),
}
REQUIRED = ("study", "model", "plant")
LIMIT_KEYS = frozenset({"du_min", "du_max", "u_min", "u_max", "y_min", "y_max", "soft_weight"})
METRIC_DEFAULTS = {
    "settle_band": 0.02,
    "offset_window": 2.0,
    "offset_tol": 1e-3,
    "limit_tol": 1e-6,
    "output_tol": 1e-3,
}


@dataclass(frozen=True)
class Signal:
    """A piecewise-constant signal: ``levels[i]`` from ``times[i]`` (0 before ``times[0]``)."""

    times: tuple[float, ...]
    levels: tuple[Dist, ...]


@dataclass(frozen=True)
class Study:
    """A parsed, validated study.  Build one with :func:`load_study` or :func:`from_dict`."""

    name: str
    seed: int
    samples: int
    steps: int
    timeout: float | None
    model: dict[str, Any]
    controller: dict[str, Any]
    grid: dict[str, list[Any]]
    plant: dict[str, Any]
    mismatch: dict[str, Dist]
    scenario: dict[str, Any]
    metrics: dict[str, float]
    source: tuple[str, str]  # ("toml" | "py" | "dict", text): what the workers rebuild from
    factory: Callable[..., Any] | None = field(default=None, compare=False)
    description: str = ""

    @property
    def dt(self) -> float:
        """The sampling period of the model, in the model's time unit."""
        return float(self.model["dt"])

    @property
    def digest(self) -> str:
        """Hash of the study's source: the output of one study is never resumed by another."""
        return hashlib.sha256(f"{self.source[0]}\n{self.source[1]}".encode()).hexdigest()[:16]

    def tunings(self) -> list[dict[str, Any]]:
        """The Cartesian product of the grid, in file order (the last key varies fastest)."""
        keys = list(self.grid)
        return [
            dict(zip(keys, combo, strict=True)) for combo in itertools.product(*self.grid.values())
        ]

    @property
    def n_runs(self) -> int:
        """Number of runs: tunings times samples."""
        return len(self.tunings()) * self.samples


def load_study(path: str | Path) -> Study:
    """Read a ``.toml`` or ``.py`` study file; :class:`ConfigurationError` naming the field."""
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError(f"study file {str(p)!r} does not exist")
    text = p.read_text()
    if p.suffix == ".toml":
        return from_source("toml", text, where=p.name)
    if p.suffix == ".py":
        return from_source("py", text, where=p.name)
    raise ConfigurationError(f"study file {p.name!r}: expected a .toml or .py file")


def from_source(kind: str, text: str, where: str = "study") -> Study:
    """Rebuild a study from its source text (what a worker receives)."""
    factory = None
    if kind == "toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigurationError(f"{where}: not valid TOML: {exc}") from None
    elif kind == "py":
        module = types.ModuleType("ofmpc_study")
        module.__file__ = where
        exec(compile(text, where, "exec"), module.__dict__)  # the user's own study file
        data = getattr(module, "STUDY", None)
        if not isinstance(data, dict):
            raise ConfigurationError(f"{where}: a .py study must define STUDY, a dict of tables")
        factory = getattr(module, "controller", None)
        if factory is not None and not callable(factory):
            raise ConfigurationError(f"{where}: controller must be a function (model, **kw)")
    elif kind == "dict":
        data = json.loads(text)
    else:
        raise ConfigurationError(f"unknown study source kind {kind!r}")
    return _parse(data, (kind, text), factory, where)


def from_dict(data: dict[str, Any]) -> Study:
    """A study from a dict of tables (the TOML structure), e.g. built in a test."""
    try:
        text = json.dumps(data, sort_keys=False)
    except TypeError as exc:
        raise ConfigurationError(
            f"study: expected plain data (numbers, lists, tables): {exc}"
        ) from None
    return from_source("dict", text)


def _table(data: dict[str, Any], name: str, where: str) -> dict[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigurationError(f"{where}: [{name}] must be a table, found {value!r}")
    allowed = TABLES[name]
    unknown = sorted(set(value) - allowed) if allowed else []
    if unknown:
        raise ConfigurationError(
            f"{where}: [{name}] has unknown field(s) {unknown}; allowed: {sorted(allowed)}"
        )
    return value


def _int(table: dict[str, Any], key: str, field_name: str, default: int | None = None) -> int:
    value = table.get(key, default)
    if value is None:
        raise ConfigurationError(f"{field_name}: required (a positive integer)")
    if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "seed" else 1):
        raise ConfigurationError(f"{field_name}: expected a positive integer, found {value!r}")
    return value


def _parse(
    data: dict[str, Any], source: tuple[str, str], factory: Callable[..., Any] | None, where: str
) -> Study:
    unknown = sorted(set(data) - set(TABLES))
    if unknown:
        raise ConfigurationError(f"{where}: unknown table(s) {unknown}; allowed: {sorted(TABLES)}")
    for name in REQUIRED:
        if name not in data:
            raise ConfigurationError(f"{where}: the table [{name}] is required")
    tables = {name: _table(data, name, where) for name in TABLES}
    st = tables["study"]
    timeout = st.get("timeout")
    if timeout is not None and (
        isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or timeout <= 0
    ):
        raise ConfigurationError(f"study.timeout: expected seconds > 0, found {timeout!r}")
    model = dict(tables["model"])
    dt = model.get("dt")
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
        raise ConfigurationError(f"model.dt: expected a sampling period > 0 s, found {dt!r}")
    if not ({"a", "b"} <= set(model) or {"A", "B"} <= set(model) or {"num", "den"} <= set(model)):
        raise ConfigurationError(
            "model: expected a and b (SISO ARX), A and B (MIMO ARX) or num and den "
            f"(transfer function), found {sorted(model)}"
        )
    controller = dict(tables["controller"])
    _check_limits(controller.get("limits"), "controller.limits")
    grid = _grid(tables["grid"])
    plant = dict(tables["plant"])
    if not {"num", "den"} <= set(plant):
        raise ConfigurationError("plant: num and den (a continuous transfer function) required")
    mismatch = {
        "gain": parse(plant.get("gain", 1.0), "plant.gain", positive=True),
        "time_constant": parse(
            plant.get("time_constant", 1.0), "plant.time_constant", positive=True
        ),
        "extra_delay": parse(plant.get("extra_delay", 0), "plant.extra_delay", integer=True),
    }
    parse(plant.get("delay", 0), "plant.delay", integer=True)
    metrics = dict(METRIC_DEFAULTS)
    for key, value in tables["metrics"].items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
            raise ConfigurationError(f"metrics.{key}: expected a number > 0, found {value!r}")
        metrics[key] = float(value)
    study = Study(
        name=str(st.get("name", "study")),
        description=str(st.get("description", "")),
        seed=_int(st, "seed", "study.seed", 0),
        samples=_int(st, "samples", "study.samples"),
        steps=_int(st, "steps", "study.steps"),
        timeout=None if timeout is None else float(timeout),
        model=model,
        controller=controller,
        grid=grid,
        plant=plant,
        mismatch=mismatch,
        scenario=_scenario(tables["scenario"]),
        metrics=metrics,
        source=source,
        factory=factory,
    )
    from .build import check_study  # builds the model and every tuning once

    check_study(study)
    return study


def _check_limits(value: Any, field_name: str) -> None:
    if value is None:
        return
    if not isinstance(value, dict):
        raise ConfigurationError(f"{field_name}: expected a table of bounds, found {value!r}")
    unknown = sorted(set(value) - LIMIT_KEYS)
    if unknown:
        raise ConfigurationError(
            f"{field_name}: unknown bound(s) {unknown}; allowed: {sorted(LIMIT_KEYS)}"
        )


def _grid(table: dict[str, Any]) -> dict[str, list[Any]]:
    grid: dict[str, list[Any]] = {}
    for key, values in table.items():
        name = f"grid.{key}"
        if key.startswith("limits."):
            if key[7:] not in LIMIT_KEYS:
                raise ConfigurationError(
                    f"{name}: unknown bound {key[7:]!r}; allowed: {sorted(LIMIT_KEYS)}"
                )
        elif key not in TABLES["controller"] or key == "limits":
            allowed = sorted(TABLES["controller"] - {"limits"})
            raise ConfigurationError(
                f"{name}: not a keyword of ofmpc.MPC a grid can vary; allowed: {allowed} "
                "and limits.<bound>"
            )
        if not isinstance(values, list) or not values:
            raise ConfigurationError(
                f"{name}: expected a non-empty list of values, found {values!r}"
            )
        grid[key] = values
    return grid


def _scenario(table: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"preview": table.get("preview", False)}
    if not isinstance(out["preview"], bool):
        raise ConfigurationError(
            f"scenario.preview: expected true or false, found {out['preview']!r}"
        )
    for key in ("reference", "input_disturbance", "output_disturbance"):
        out[key] = _signal(table.get(key, 0.0), f"scenario.{key}")
    out["noise"] = parse(table.get("noise", 0.0), "scenario.noise")
    if not out["noise"].is_random and (out["noise"].args[0] < 0).any():
        raise ConfigurationError("scenario.noise: expected standard deviations >= 0")
    return out


def _signal(value: Any, field_name: str) -> Signal:
    if not isinstance(value, dict) or set(value) - {"times", "levels"}:
        if (
            isinstance(value, dict)
            and len(value) == 1
            and next(iter(value)) in ("uniform", "loguniform", "normal", "integers", "choice")
        ):
            return Signal((0.0,), (parse(value, field_name),))
        if isinstance(value, dict):
            raise ConfigurationError(
                f"{field_name}: expected {{times = [...], levels = [...]}}, a constant or a "
                f"distribution, found fields {sorted(value)}"
            )
        return Signal((0.0,), (parse(value, field_name),))
    times, levels = value.get("times"), value.get("levels")
    if not isinstance(times, list) or not all(
        isinstance(t, (int, float)) and not isinstance(t, bool) for t in times
    ):
        raise ConfigurationError(
            f"{field_name}.times: expected a list of times in s, found {times!r}"
        )
    if any(b < a for a, b in zip(times, times[1:], strict=False)):
        raise ConfigurationError(
            f"{field_name}.times: expected non-decreasing times, found {times}"
        )
    if not isinstance(levels, list) or len(levels) != len(times):
        raise ConfigurationError(
            f"{field_name}.levels: expected a list of {len(times)} levels (one per time), "
            f"found {levels!r}"
        )
    return Signal(
        tuple(float(t) for t in times),
        tuple(parse(v, f"{field_name}.levels[{i}]") for i, v in enumerate(levels)),
    )
