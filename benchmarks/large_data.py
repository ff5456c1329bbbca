"""QP steps of large data: how many the certificate decides, and what they cost.

The bench scenarios with limits, their reference, disturbances and limits all scaled by
``S`` (the same loop in other units: positions in um instead of mm, forces in mN), DAQP,
one closed loop each.  Per scenario and scale: the QP steps, those solved in scaled units
(data beyond ``SCALE_FROM``), those the certificate refused (the optimality check's
general way decided them: a few hundred us each instead of ~15), and the median and
largest QP step.  The moves are those of the unscaled loop times ``S``, to rounding.

    OMP_NUM_THREADS=1 python benchmarks/large_data.py [scenario ...]
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
from threadpoolctl import threadpool_limits

from ofmpc import Limits
from ofmpc.bench import runner, scenarios
from ofmpc.plants import as_plant

SCALES = (1.0, 300.0, 3000.0, 1e5)


def _scaled(sc: scenarios.Scenario, S: float) -> scenarios.Scenario:
    lim = sc.limits
    return dataclasses.replace(sc, limits=Limits(
        du_min=np.asarray(lim.du_min) * S, du_max=np.asarray(lim.du_max) * S,
        u_min=np.asarray(lim.u_min) * S, u_max=np.asarray(lim.u_max) * S))


def _certified(verdict: object) -> bool:
    """A verdict of the certificate: its residuals, not read yet, come from that module."""
    src = object.__getattribute__(verdict, "_src")
    return src is not None and getattr(src[0], "__module__", "") == "ofmpc._certificate"


def row(name: str, S: float) -> str:
    sc = _scaled(scenarios.SCENARIOS[name](), S)
    mpc = sc.controller("daqp")
    plant = as_plant(sc.plant, sc.model.dt)
    w, d_in, d_out = sc.signals(sc.steps)
    plant.reset(np.zeros(sc.nu))
    loop = runner.closed_loop(mpc, plant, w * S, d_in * S, d_out * S, sc.steps)
    qp = [k for k, i in enumerate(loop.infos) if i.path == "qp"]
    infos = [loop.infos[k] for k in qp]
    scaled = sum("(scaled 1/" in i.raw_status for i in infos)
    refused = sum(not _certified(i.verdict) for i in infos)
    fallback = sum(i.path == "fallback" for i in loop.infos)
    us = loop.step_ns[qp] / 1e3
    return (f"{name:13s} {S:>7g} {len(qp):>5d} {scaled:>7d} {refused:>9d} {fallback:>5d} "
            f"{np.median(us):>9.1f} {us.max():>9.1f}")


def main() -> None:
    names = sys.argv[1:] or ["paper-limits", "mimo4", "overactuated", "scale-N50"]
    with threadpool_limits(1):
        print("DAQP, one loop each, BLAS 1 thread; QP-step times in us")
        print(f"{'scenario':13s} {'scale':>7s} {'qp':>5s} {'scaled':>7s} {'refused':>9s} "
              f"{'fb':>5s} {'median':>9s} {'max':>9s}")
        for name in names:
            for S in SCALES:
                print(row(name, S), flush=True)


if __name__ == "__main__":
    main()
