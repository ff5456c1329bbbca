"""
The controller as C99: export, compile, lockstep, timings
=========================================================

:func:`ofmpc.codegen.export_c` writes the paper's constrained controller (eq. (34),
``N = Nu = 10``, ``|du| <= 0.5``, ``-1 <= u <= 2.5``) as a self-contained ``ofmpc.h`` /
``ofmpc.c`` pair; :func:`ofmpc.codegen.compile` builds it with the system C compiler and
loads it.  The generated controller then runs in lockstep with the Python one over the
paper's closed loop, and the step is timed inside C (a generated harness) and through the
Python binding.  From the command line::

    python examples/export_c.py --out out/export_c
"""

# %%
# Export and compile
# ------------------
import argparse
import sys
from pathlib import Path

import numpy as np

from ofmpc.bench.scenarios import paper
from ofmpc.codegen import CompilerNotFound, compile, export_c, find_compiler
from ofmpc.codegen._harness import time_c
from ofmpc.codegen._lockstep import lockstep

parser = argparse.ArgumentParser(description="The paper's controller as generated C99")
parser.add_argument("--out", type=Path, default=Path("out/export_c"), help="output directory")
parser.add_argument("--steps", type=int, default=2000, help="closed-loop steps")
args, _ = parser.parse_known_args()

try:
    print("compiler:", find_compiler())
except CompilerNotFound as exc:  # the rest needs one
    print(exc)
    sys.exit(0)

scenario = paper(limits=True)
mpc = scenario.controller()
header, source = export_c(mpc, args.out, prefix="ofmpc")
print(f"wrote {header} and {source} ({len(source.read_text().splitlines())} lines)")
c = compile(mpc, args.out / "double")

# %%
# Lockstep with the Python controller
# -----------------------------------
# ``sync=True``: every step starts from the Python controller's state (the comparison of
# the step itself); ``sync=False``: two closed loops, each controller with its own plant.
steps = args.steps
w, d_in, d_out = scenario.signals(steps)
for sync in (True, False):
    out = lockstep(mpc, c, scenario.plant, w, steps, d_in=d_in, d_out=d_out, sync=sync)
    kinds = {p: sum(1 for q, _ in out.paths if q == p) for p, _ in set(out.paths)}
    print(f"{'same state' if sync else 'free loops'}: max |u_py - u_c| = {out.worst:.2e}, "
          f"path/status disagreements: {len(out.disagreements)}, paths {kinds}")
c32 = compile(mpc, args.out / "float", real="float")
out32 = lockstep(mpc, c32, scenario.plant, w, steps, d_in=d_in, d_out=d_out)
print(f"real=float: max |u_py - u_c| = {out32.worst:.2e} "
      f"(relative to max |u| {out32.worst / np.abs(out32.u).max():.1e}), "
      f"disagreements: {len(out32.disagreements)}")

# %%
# Timings inside C, and through the binding
# -----------------------------------------
# The harness replays the generated controller's own closed loop (recorded through the
# binding) 20 times and keeps each step's fastest time.
for limited in (False, True):
    sc = paper(limits=limited)
    m = sc.controller()
    stepper = compile(m, args.out / f"bind-{limited}")
    y_rec = np.empty((steps, 1))
    from ofmpc.plants import as_plant

    plant = as_plant(sc.plant, sc.model.dt)
    plant.reset(np.zeros(1))
    for k in range(steps):
        y_rec[k] = plant.output()
        plant.advance(stepper.step(float(y_rec[k, 0]), float(w[k, 0])) + d_in[k])
    t = time_c(m, y_rec, w, args.out / f"timing-{limited}")
    qp = sum(p == "qp" for p in t.paths)
    qp_text = (f"QP steps ({qp}): median {t.median_ns('qp') / 1e3:.3f} us, max "
               f"{t.max_ns('qp') / 1e3:.3f} us, worst iterations {t.iterations.max()}"
               if qp else "no QP steps")
    print(f"{sc.name:<13} C step: median {t.median_ns() / 1e3:.3f} us, max "
          f"{t.max_ns() / 1e3:.3f} us; {qp_text}; stack <= {t.stack_bytes} B, "
          f"state {t.state_bytes} B")
