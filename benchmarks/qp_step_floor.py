"""The floor of a QP step in CPython: a hand-written minimal step with the same checks.

Issue 11 asks the library's QP steps to cost at most 2.5x (paper-limits) and 2x (mimo4)
the bare DAQP ``update`` + ``solve`` of the same QPs, their p99 at most 3x the bare p99.
This script writes the least a verified QP step can do in Python, for a controller with
DAQP and hard limits only (paper-limits, mimo4 or any such bench scenario), and times it
on the QP steps of one closed loop, replayed back to back (hot caches, as the bench's bare
replay):

* the QP vectors in one product (``[K_g; Z2] d``) and one subtraction;
* DAQP's ``update`` and ``solve`` on its ``Model`` (the bare part, also timed alone);
* the certificate at rounding level (1e-12) with DAQP's multipliers: every row met,
  every nonzero multiplier on its own side's bound, ``|H x + g + R^T y| <= tol``;
* the first move projected onto the hard limits on floats, and ``u = u_prev + du``.

No validation of the data, no fast-path test, no fallback, no record, no time budget: the
library's step does all of these.  Each minimal move is compared with the library's (1e-9).

A fourth row times DAQP's own ``update`` + ``solve`` inside the library's closed loop (its
model wrapped, one Python call more per method): between two steps the loop runs the
plant and the rest of the step, so DAQP starts on colder caches than in the back-to-back
replay.  That row is the part of the library's QP step no Python glue can cut.

    OMP_NUM_THREADS=1 python benchmarks/qp_step_floor.py [SCENARIO ...]
"""

from __future__ import annotations

import gc
import sys
import time

import daqp
import numpy as np
from threadpoolctl import threadpool_limits

from ofmpc._firstmove import project1
from ofmpc.bench import runner, scenarios
from ofmpc.plants import as_plant

TOL = 1e-12


class _Timed:
    """A DAQP model whose ``update`` + ``solve`` are timed (``ns``, one entry per solve)."""

    def __init__(self, model: daqp.Model) -> None:
        object.__setattr__(self, "_m", model)
        object.__setattr__(self, "ns", [])
        object.__setattr__(self, "_t", 0)

    def update(self, **kw):
        t0 = time.perf_counter_ns()
        out = self._m.update(**kw)
        object.__setattr__(self, "_t", time.perf_counter_ns() - t0)
        return out

    def solve(self):
        t0 = time.perf_counter_ns()
        out = self._m.solve()
        self.ns.append(self._t + time.perf_counter_ns() - t0)
        return out

    def __getattr__(self, name: str):
        return getattr(self._m, name)

    def __setattr__(self, name: str, value) -> None:
        setattr(self._m, name, value)


def floor(name: str) -> None:
    """Time the minimal step, the bare solver and the library's step on ``name``."""
    with threadpool_limits(1):
        sc = scenarios.SCENARIOS[name]()
        mpc = sc.controller("daqp")
        plant = as_plant(sc.plant, sc.model.dt)
        w, d_in, d_out = sc.signals(sc.steps)
        plant.reset(np.zeros(sc.nu))
        timed = _Timed(mpc.qp._model)  # DAQP's model inside ofmpc's backend
        mpc.qp._model = timed
        loop = runner.closed_loop(mpc, plant, w, d_in, d_out, sc.steps)
        mpc.qp._model = timed._m
        qp = [i for i in loop.infos if i.path == "qp"]
        library_ns = loop.step_ns[[i.path == "qp" for i in loop.infos]]
        P = mpc.problem
        nz, m, ny = P.nz, P.C.shape[0], mpc.ny
        if nz != P.nv:  # g = K_g d below has no slack part
            raise SystemExit("qp_step_floor: written for limits without soft output limits")
        K = np.ascontiguousarray(np.vstack([P.K_g, np.hstack([np.zeros((2 * m, ny)), P.Z2])]))
        model = daqp.Model()
        bu, bl = np.concatenate([P.ub, P.u0]), np.concatenate([P.lb, P.l0])
        model.setup(P.H.copy(), P.g0.copy(), P.C.copy(), bu.copy(), bl.copy())
        model.settings = {"primal_tol": 1e-11, "dual_tol": 1e-12, "iter_limit": 10000}
        R = np.vstack([np.eye(nz), P.C])
        M = np.hstack([P.H, R.T])
        hi, lo = bu.copy(), bl.copy()
        o1 = mpc.predictor.input_slice.start + ny
        if P.lims is None:
            raise SystemExit("qp_step_floor: written for limits of up to 8 inputs")
        lims, nu = P.lims, mpc.nu
        dn = np.empty(K.shape[1])

        def step(d: list[float]) -> list[float] | None:
            dn[:] = d
            out = K.dot(dn)
            g = out[:nz]
            lu = P.lu0 - out[nz:]
            bu[nz:] = hi[nz:] = lu[m:]
            bl[nz:] = lo[nz:] = lu[:m]
            model.update(f=g, bupper=bu, blower=bl)
            x, _, flag, info = model.solve()
            if flag != 1:
                return None
            lam = info["lam"]
            r = R.dot(x)
            gh, gl = hi - r, r - lo
            if gh.min() < -TOL or gl.min() < -TOL:
                return None
            pos, neg = lam > 0, lam < 0
            if (pos.any() and gh[pos].max() > TOL) or (neg.any() and gl[neg].max() > TOL):
                return None
            s = M.dot(np.concatenate([x, lam]))
            s += g
            if s.dot(s) > TOL * TOL:
                return None
            return [d[o1 + j] + project1(float(x[j]), d[o1 + j], *lims[j]) for j in range(nu)]

        data = [[*i.reference.tolist(), *i.history.tolist()] for i in qp]
        minimal, bare, same = [], [], 0
        gc.disable()
        try:
            for _ in range(3):
                for d, info in zip(data, qp, strict=True):
                    t0 = time.perf_counter_ns()
                    u = step(d)
                    minimal.append(time.perf_counter_ns() - t0)
                    same += u is not None and bool(np.abs(np.subtract(u, info.u)).max() <= 1e-9)
                    t0 = time.perf_counter_ns()  # the same QP again: DAQP alone
                    model.update(f=K[:nz].dot(dn), bupper=bu, blower=bl)
                    model.solve()
                    bare.append(time.perf_counter_ns() - t0)
        finally:
            gc.enable()
    rows = [("minimal verified QP step (hot replay)", minimal),
            ("bare DAQP update + solve (hot, + g product)", bare),
            ("the library's QP step (in the loop)", library_ns),
            ("  DAQP update + solve in it (in the loop)", np.array(timed.ns))]
    b50, b99 = (np.percentile(bare, q) / 1e3 for q in (50, 99))
    print(f"{name}, DAQP, {len(qp)} QP steps x 3, BLAS 1 thread (us)")
    print(f"  {'':44s}{'median':>8s}{'x bare':>8s}{'p99':>9s}{'x bare':>8s}")
    for label, ns in rows:
        a50, a99 = (np.percentile(ns, q) / 1e3 for q in (50, 99))
        print(f"  {label:44s}{a50:8.2f}{a50 / b50:7.2f}x{a99:9.2f}{a99 / b99:7.2f}x")
    print(f"  minimal moves equal to the library's (1e-9): {same // 3} of {len(qp)}")


def main() -> None:
    for name in sys.argv[1:] or ["paper-limits", "mimo4"]:
        floor(name)


if __name__ == "__main__":
    main()
