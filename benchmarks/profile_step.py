"""Where the time of one control step goes: ``perf_counter_ns`` around its parts, in the loop.

Runs a scenario's closed loop with the controller's internal calls wrapped by timers (the
layers of DESIGN.md: ``FastPath.plan`` / ``meets_limits``, ``StepWorkspace.fill`` /
``exceeds`` / ``data_scale`` / ``violation``, ``ProblemData.first_move_bounds``, the backend's
``solve_trusted`` / ``solve_lean``, the optimality check ``refine``, ``MPC._shifted``,
``Predictor.measure`` / ``push_input``, ``MPC._plan_of`` and the SISO float route
``MPC._step1`` as wholes), then prints the median of each part over the steps of each
path (unconstrained, fast, QP) next to the median whole step.  Each wrapper adds about
0.2 us to the step it is in; the rest of ``step`` (validation, copies, the record) is the
difference.  For scale it also times a hand-written minimal unconstrained step and the
bare gain product ``K1 d``.

    python benchmarks/profile_step.py                       # paper (unconstrained)
    python benchmarks/profile_step.py paper-limits daqp     # fast-path and QP steps
"""

from __future__ import annotations

import argparse
import gc
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ofmpc.bench import floor, runner, scenarios
from ofmpc.plants import as_plant

PARTS = (
    ("mpc", "_step1", "SISO float route _step1 as a whole (shift, plan, test, commit)"),
    ("fastpath", "plan", "unconstrained plan: c1 = K_c1 d, dtrtrs, finite check"),
    ("fastpath", "meets_limits", "fast-path test meets_limits(v)"),
    ("workspace", "fill", "QP vectors fill (g = K_g d, l, u)"),
    ("problem", "first_move_bounds", "recovery test first_move_bounds"),
    ("qp", "solve_trusted", "backend solve_trusted (the library's own vectors)"),
    ("qp", "solve_lean", "backend solve_lean (the ladder's: a usable point as a tuple)"),
    ("workspace", "exceeds", "scaled solve or not (the bound, else the data scale)"),
    ("workspace", "data_scale", "data scale of the QP (where the bound does not decide)"),
    ("check", "refine", "optimality check refine (KKT on the active set)"),
    ("workspace", "violation", "verification violation(x)"),
    ("mpc", "_shifted", "shifted plan (warm start)"),
    ("predictor", "measure", "history: measure y"),
    ("predictor", "push_input", "history: push u"),
    ("mpc", "_plan_of", "_plan_of as a whole (the plan: fast path or the QP ladder)"),
)


def instrument(mpc: Any) -> dict[str, list[tuple[int, int]]]:
    """Wrap the parts of ``mpc``; records ``(step index, ns)`` per call."""
    rungs = getattr(mpc, "_rungs", None)
    owners = {"mpc": mpc, "problem": mpc.problem, "predictor": mpc.predictor, "qp": mpc.qp,
              "fastpath": mpc.fastpath, "check": rungs[0].check if rungs else None,
              "workspace": rungs[0].workspace if rungs else None}
    marks: dict[str, list[tuple[int, int]]] = {}
    clock = time.perf_counter_ns
    for owner, name, label in PARTS:
        obj = owners[owner]
        if obj is None or not hasattr(obj, name):
            continue
        fn = getattr(obj, name)
        store = marks.setdefault(label, [])

        def wrapped(*a: Any, _fn: Callable[..., Any] = fn, _s: list = store, **kw: Any) -> Any:
            t0 = clock()
            out = _fn(*a, **kw)
            _s.append((mpc.k, clock() - t0))
            return out

        try:
            object.__setattr__(obj, name, wrapped)  # ProblemData refuses setattr
        except AttributeError:  # a class with __slots__ (StepWorkspace): wrap its method
            unbound = getattr(type(obj), name)

            def method(self: Any, *a: Any, _fn: Callable[..., Any] = unbound,
                       _s: list = store, **kw: Any) -> Any:
                t0 = clock()
                out = _fn(self, *a, **kw)
                _s.append((mpc.k, clock() - t0))
                return out

            setattr(type(obj), name, method)
    return marks


def minimal_step(mpc: Any, infos: list[Any], ys: np.ndarray, ws: np.ndarray) -> tuple[float, float]:
    """Median ns of a hand-written unconstrained step (shift ``y`` into ``d``,
    ``u = u_prev + K1 d``, shift ``u`` in; no validation, no record) and of ``K1 d``."""
    pred, ny, nu = mpc.predictor, mpc.ny, mpc.nu
    K1 = mpc.unconstrained_gain(first_move=True)
    d = np.concatenate([infos[0].reference, infos[0].history])
    o = ny + (pred.n + 1) * ny  # where u_{k-1} sits in d
    clock = time.perf_counter_ns
    out = np.empty((2, len(infos)), dtype=np.int64)
    gc.disable()
    try:
        for k in range(len(infos)):
            t0 = clock()
            d[:ny] = ws[k]
            d[2 * ny : o] = d[ny : o - ny]
            d[ny : 2 * ny] = ys[k]
            u = d[o : o + nu] + K1 @ d
            d[o + nu :] = d[o:-nu]
            d[o : o + nu] = u
            t1 = clock()
            K1 @ d
            out[:, k] = (t1 - t0, clock() - t1)
    finally:
        gc.enable()
    overhead = floor.timer_overhead_ns(500)
    return float(np.median(out[0])) - overhead, float(np.median(out[1])) - overhead


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper")
    ap.add_argument("backend", nargs="?", default="qr")
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        sc = scenarios.SCENARIOS[args.scenario]()
        mpc = sc.controller(args.backend)
        plant = as_plant(sc.plant, sc.model.dt)
        w, d_in, d_out = sc.signals(sc.steps)
        plant.reset(np.zeros(sc.nu))
        runner.closed_loop(mpc, plant, w, d_in, d_out, 300)  # warm-up
        plant.reset(np.zeros(sc.nu))
        mpc.reset(u=np.zeros(sc.nu))
        plain = runner.closed_loop(mpc, plant, w, d_in, d_out, sc.steps)
        plant.reset(np.zeros(sc.nu))
        mpc.reset(u=np.zeros(sc.nu))
        marks = instrument(mpc)
        loop = runner.closed_loop(mpc, plant, w, d_in, d_out, sc.steps)
        minimal, k1 = minimal_step(mpc, loop.infos, loop.y, loop.w)
    paths = np.array([i.path for i in loop.infos])
    print(f"{sc.name}, backend {args.backend} (medians in us; {sc.steps} steps)")
    kinds = [p for p in ("unconstrained", "fast", "qp") if (paths == p).any()]
    print(f"  {'':58s}" + "".join(f"{p:>14s}" for p in kinds))
    row = [np.median(plain.step_ns[paths == p]) / 1e3 for p in kinds]
    print(f"  {'whole step, not instrumented':58s}" + "".join(f"{x:14.2f}" for x in row))
    row = [np.median(loop.step_ns[paths == p]) / 1e3 for p in kinds]
    print(f"  {'whole step, instrumented':58s}" + "".join(f"{x:14.2f}" for x in row))
    for label, rec in marks.items():
        if not rec:
            continue
        ks = np.array([r[0] for r in rec])
        ns = np.array([r[1] for r in rec]) / 1e3
        cells = []
        for p in kinds:
            sel = np.isin(ks, np.nonzero(paths == p)[0])
            cells.append(f"{np.median(ns[sel]):14.2f}" if sel.any() else f"{'-':>14s}")
        print(f"  {label:58s}" + "".join(cells))
    print(
        f"for scale: a hand-written minimal unconstrained step (shift y in, u = u_prev + K1 d, "
        f"shift u in) {minimal / 1e3:.2f} us; K1 d alone {k1 / 1e3:.2f} us"
    )


if __name__ == "__main__":
    main()
