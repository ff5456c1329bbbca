"""Benchmark rows of the generated C controller (``ofmpc bench --codegen``).

For each scenario: the generated step closes the loop through its Python binding (each
step timed with ``perf_counter_ns``), and that loop's measurements are then replayed in
the generated C timing harness (:mod:`ofmpc.codegen._harness`), which times every step
inside C.  The replay takes the same path as the loop, so the C inputs equal the binding's
exactly; the Python controller's own unconstrained step (the same scenario without limits)
is timed alongside for comparison.

Against the solver floor of issue 11: the Python controller with DAQP closes the same
loop, and bare DAQP (``update`` + ``solve``, :func:`.floor.replay`) is timed on the QPs
of its QP steps; the generated step's QP steps (in C and through the binding) are quoted
as ratios to that bare median, and the binding's p99 to the bare p99.
"""

from __future__ import annotations

import gc
import tempfile
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..exceptions import BackendNotAvailable
from ..plants import as_plant
from . import floor
from .runner import closed_loop
from .scenarios import Scenario, resolve

#: The scenarios of the rows by default: the paper example without and with limits.
DEFAULT = ("paper", "paper-limits")


@dataclass(frozen=True)
class CodegenRow:
    """One scenario's figures (times in ns per step)."""

    scenario: str
    real: str
    steps: int
    c_median: float
    c_max: float
    c_qp_median: float
    c_qp_max: float
    qp_steps: int
    binding_median: float
    binding_qp_median: float
    binding_qp_p99: float
    bare_qp_median: float
    bare_qp_p99: float
    python_unconstrained_median: float
    worst_iterations: int
    stack_bytes: int
    state_bytes: int
    replay_deviation: float

    def as_dict(self) -> dict[str, Any]:
        """The row as plain data (for a JSON record)."""
        return dict(self.__dict__)


def _loop(step: Any, plant: Any, w: np.ndarray, d_in: np.ndarray, d_out: np.ndarray,
          steps: int, siso: bool,
          paths: list[str] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive ``plant`` with ``step``: ``(ns per step, measured y, u)``.

    ``paths``, if given, receives each step's path (``step.__self__.path``, read after
    the clock has stopped).
    """
    ns = np.empty(steps, dtype=np.int64)
    ys, us = np.empty((steps, w.shape[1])), np.empty((steps, d_in.shape[1]))
    clock = time.perf_counter_ns
    enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(steps):
            y = plant.output() + d_out[k]
            yk, wk = (float(y[0]), float(w[k, 0])) if siso else (y, w[k])
            t0 = clock()
            u = step(yk, wk)
            ns[k] = clock() - t0
            if paths is not None:
                paths.append(step.__self__.path)
            plant.advance(u + d_in[k])
            ys[k], us[k] = y, u
    finally:
        if enabled:
            gc.enable()
    return ns, ys, us


def codegen_row(sc: Scenario, steps: int | None = None, real: str = "double",
                repeats: int = 20) -> CodegenRow:
    """The figures of one scenario (see the module docstring)."""
    from ..codegen import compile as compile_c
    from ..codegen._harness import time_c

    steps = sc.steps if steps is None else steps
    w, d_in, d_out = sc.signals(steps)
    nu, siso = sc.nu, sc.ny == 1
    mpc = sc.controller()
    with tempfile.TemporaryDirectory(prefix="ofmpc-bench-c-") as tmp:
        stepper = compile_c(mpc, tmp, real=real)
        plant = as_plant(sc.plant, sc.model.dt)
        plant.reset(np.zeros(nu))
        stepper.reset(u=np.zeros(nu))
        bind_paths: list[str] = []
        bind_ns, ys, us = _loop(stepper.step, plant, w, d_in, d_out, steps, siso, bind_paths)
        timing = time_c(mpc, ys, w, tmp, real=real, repeats=repeats)
    bind_qp = bind_ns[np.array([p == "qp" for p in bind_paths], dtype=bool)]
    bare = _bare_daqp(sc, w, d_in, d_out, steps)
    free = replace(sc, limits=None).controller()
    plant = as_plant(sc.plant, sc.model.dt)
    plant.reset(np.zeros(nu))
    free.reset(u=np.zeros(nu))
    py_ns, _, _ = _loop(free.step, plant, w, d_in, d_out, steps, siso)
    qp = [p in ("qp", "recovery", "fallback") for p in timing.paths]
    return CodegenRow(
        scenario=sc.name, real=real, steps=steps, c_median=timing.median_ns(),
        c_max=timing.max_ns(), c_qp_median=timing.median_ns("qp"),
        c_qp_max=timing.max_ns("qp"), qp_steps=int(sum(qp)),
        binding_median=float(np.median(bind_ns)),
        binding_qp_median=_pct(bind_qp, 50), binding_qp_p99=_pct(bind_qp, 99),
        bare_qp_median=_pct(bare, 50), bare_qp_p99=_pct(bare, 99),
        python_unconstrained_median=float(np.median(py_ns)),
        worst_iterations=int(timing.iterations.max(initial=0)),
        stack_bytes=timing.stack_bytes, state_bytes=timing.state_bytes,
        replay_deviation=float(np.abs(timing.u - us).max(initial=0.0)))


def _pct(ns: np.ndarray, q: float) -> float:
    return float(np.percentile(ns, q)) if len(ns) else float("nan")


def _bare_daqp(sc: Scenario, w: np.ndarray, d_in: np.ndarray, d_out: np.ndarray,
               steps: int) -> np.ndarray:
    """Bare DAQP's ns on the QPs of the Python controller's QP steps in the same loop.

    Empty where DAQP is not installed or the loop takes no QP step.
    """
    try:
        mpc = sc.controller("daqp")
    except BackendNotAvailable:  # DAQP missing: no floor (the columns say "-")
        return np.empty(0)
    plant = as_plant(sc.plant, sc.model.dt)
    plant.reset(np.zeros(sc.nu))
    mpc.reset(u=np.zeros(sc.nu))
    loop = closed_loop(mpc, plant, w, d_in, d_out, steps)
    qps = floor.step_qps(mpc, [i for i in loop.infos if i.path == "qp"])
    if not qps or mpc.qp is None:
        return np.empty(0)
    return floor.replay("daqp", mpc.problem.qp_data(), qps, dict(mpc.qp.options))["ns"]


def codegen_rows(names: list[str] | None = None, steps: int | None = None,
                 real: str = "double", repeats: int = 20) -> list[CodegenRow]:
    """The rows of ``names`` (scenario or group names; default :data:`DEFAULT`)."""
    return [codegen_row(sc, steps, real, repeats) for sc in resolve(names or list(DEFAULT))]


def table(rows: list[CodegenRow]) -> str:
    """The rows as a text table (times in microseconds)."""
    head = (f"{'scenario':<14} {'real':<6} {'C med':>7} {'C max':>7} {'QP med':>7} "
            f"{'QP max':>7} {'QP n':>5} {'bind':>7} {'bind QP':>7} {'py unc':>7} "
            f"{'iters':>5} {'stack B':>7} {'state B':>7}")
    lines = ["generated C step (us per step; C: timed inside C, bind: through ctypes, "
             "py unc: the Python controller without limits)", head, "-" * len(head)]

    def us(x: float) -> str:
        return "-" if x != x else f"{x / 1e3:.3f}"

    def ratio(a: float, b: float) -> str:
        return "-" if not a == a or not b > 0 else f"{a / b:.2f}x"

    for r in rows:
        lines.append(
            f"{r.scenario:<14} {r.real:<6} {us(r.c_median):>7} {us(r.c_max):>7} "
            f"{us(r.c_qp_median):>7} {us(r.c_qp_max):>7} {r.qp_steps:>5} "
            f"{us(r.binding_median):>7} {us(r.binding_qp_median):>7} "
            f"{us(r.python_unconstrained_median):>7} "
            f"{r.worst_iterations:>5} {r.stack_bytes:>7} {r.state_bytes:>7}")
    head = (f"{'scenario':<14} {'bare QP':>8} {'bare p99':>8} {'C QP':>7} {'bind QP':>8} "
            f"{'bind p99':>8}")
    lines += ["", "QP steps against bare DAQP update + solve on the Python controller's QPs "
              "of the same loop (issue 11's floor; ratios to the bare median, p99 to the "
              "bare p99)", head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.scenario:<14} {us(r.bare_qp_median):>8} {us(r.bare_qp_p99):>8} "
            f"{ratio(r.c_qp_median, r.bare_qp_median):>7} "
            f"{ratio(r.binding_qp_median, r.bare_qp_median):>8} "
            f"{ratio(r.binding_qp_p99, r.bare_qp_p99):>8}")
    return "\n".join(lines)
