"""Dump closed-loop moves of the built-in scenarios, to compare two trees' moves.

``PYTHONPATH=<tree>/src python benchmarks/moves_dump.py out.npz`` for each tree, then
compare the arrays (the issue-11 check: the rebuilt core's moves equal the old ones).
Series: the core scenarios and scale-N50 with qr, qr + explicit_gain, daqp, osqp and
clarabel over 600 steps, and a SISO loop fed Python floats (the scalar route).
"""
import sys

import numpy as np

from ofmpc import simulate
from ofmpc.bench import scenarios

out = {}
for sc in [*scenarios.resolve(["core"]), scenarios.SCENARIOS["scale-N50"]()]:
    steps = 600
    w, d_in, d_out = sc.signals(steps)
    for backend, kw in (("qr", {}), ("qr", {"explicit_gain": True}), ("daqp", {}), ("osqp", {}),
                        ("clarabel", {})):
        mpc = sc.controller(backend, **kw)
        tr = simulate(mpc, sc.plant, steps, reference=w, input_disturbance=d_in,
                      output_disturbance=d_out)
        key = f"{sc.name}/{backend}/{'eg' if kw else ''}"
        out[key] = np.asarray(tr.u)
        out[key + "/path"] = np.asarray([str(p) for p in tr.path])
# the SISO float route: a manual loop on Python floats (the paper model as its own plant)
for name in ("paper", "paper-limits"):
    sc = scenarios.resolve([name])[0]
    mpc = sc.controller("qr")
    a1, a2, b1, b2 = 1.81, -0.82, 0.0047, 0.0044
    y = y1 = y2 = u1 = u2 = 0.0
    us = []
    for k in range(600):
        w = 1.0 if (k // 150) % 2 == 0 else -0.5
        u = float(mpc.step(float(y), float(w))[0])
        us.append(u)
        y, y1, y2, u2, u1 = a1 * y + a2 * y1 + b1 * u + b2 * u1 + 0.01, y, y1, u1, u
    out[f"{name}/float-loop"] = np.asarray(us)
np.savez(sys.argv[1], **out)
print(len(out), "series")
