"""
Move blocking
=============

A long prediction horizon (N = 30) with few decision variables: ``Nu`` given as block
lengths, as MATLAB's ``ControlHorizon`` vector.  The input may change only at the start
of each block and is held within it; blocks summing to less than ``N`` extend the last
one to ``N``.  ``[1, 1, 2, 4, 8]`` covers 16 samples with 5 moves per input.  Compared
with 16 free moves (``Nu = 16``) and with 5 free moves (``Nu = 5``, the same QP size as
the blocks), on the paper's plant with a 20 % gain error, rate and amplitude limits and a
load step.  From the command line::

    python examples/move_blocking.py --out out/move_blocking
"""

# %%
# Three control horizons, one loop
# --------------------------------
import argparse
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # time with one BLAS thread
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import ofmpc  # noqa: E402
from ofmpc.plotting import plot_trajectory  # noqa: E402

parser = argparse.ArgumentParser(description="Move blocking")
parser.add_argument("--out", type=Path, default=Path("out/move_blocking"), help="output directory")
parser.add_argument("--steps", type=int, default=400, help="closed-loop samples")
args = parser.parse_args()

model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)  # eq. (34)
plant = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0056, 0.0053], dt=0.1)  # gain +20 %
limits = ofmpc.Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6)
reference = ofmpc.signals.steps([1.0, 15.0, 30.0], [1.0, 1.5, 0.2])
load = ofmpc.signals.step(22.0, 0.3)
args.out.mkdir(parents=True, exist_ok=True)

print(f"{'Nu':>18}  moves  QP vars  limit rows  median step [us]  QP steps  their median "
      "step / solve [us]  IAE")
for Nu in (16, [1, 1, 2, 4, 8], 5):
    mpc = ofmpc.MPC(model, N=30, Nu=Nu, Qy=1.0, Qu=0.1, limits=limits, solver="daqp")
    runs = []
    for _ in range(5):  # the same run five times; per step the fastest (a shared machine)
        mpc.reset()
        runs.append(ofmpc.simulate(mpc, plant, args.steps, reference=reference,
                                   input_disturbance=load))
    traj = runs[0]
    t = np.min([r.step_time for r in runs], axis=0) * 1e6
    ts = np.min([r.solve_time for r in runs], axis=0) * 1e6
    qp = np.asarray(traj.path) == "qp"
    P = mpc.problem
    mid = f"{np.median(t[qp]):.1f} / {np.median(ts[qp]):.1f}" if qp.any() else "-"
    print(f"{str(Nu):>18}  {mpc.Nu:5d}  {P.nv:7d}  {P.C.shape[0]:10d}  {np.median(t):16.1f}  "
          f"{qp.sum():8d}  {mid:>29}  {traj.iae()[0]:.3f}")
    fig = plot_trajectory(traj, title=f"N = 30, Nu = {Nu}")
    fig.savefig(args.out / f"blocking_{mpc.Nu}.png", dpi=110)

# %%
# Every step a QP: the backends on the three horizons
# ---------------------------------------------------
# ``fast_path=False`` solves a QP at every step; the medians of the per-step fastest of
# five identical runs.
backends = [b for b in ("daqp", "osqp", "clarabel", "proxsuite")
            if b in ofmpc.available_backends()]
print(f"{'backend':>10}  " + "  ".join(f"{str(Nu):>16}" for Nu in (16, [1, 1, 2, 4, 8], 5))
      + "   (median step [us], a QP every step)")
for backend in backends:
    cells = []
    for Nu in (16, [1, 1, 2, 4, 8], 5):
        mpc = ofmpc.MPC(model, N=30, Nu=Nu, Qu=0.1, limits=limits, solver=backend,
                        fast_path=False)
        times = []
        for _ in range(5):
            mpc.reset()
            times.append(ofmpc.simulate(mpc, plant, args.steps, reference=reference,
                                        input_disturbance=load).step_time)
        cells.append(f"{np.median(np.min(times, axis=0)) * 1e6:16.1f}")
    print(f"{backend:>10}  " + "  ".join(cells))

# %%
# The plan of a blocked controller
# --------------------------------
# ``mpc.last.plan`` has one row per block; :func:`ofmpc.blocking.expand` gives the
# per-sample moves (the block moves at the block starts, zero within the blocks).
mpc = ofmpc.MPC(model, N=30, Nu=[1, 1, 2, 4, 8], Qu=0.1, limits=limits, solver="daqp")
mpc.step(0.0, 1.0)
print("blocks", mpc.predictor.blocks, "plan", mpc.last.plan.ravel().round(4))
per_sample = ofmpc.blocking.expand(mpc.last.plan, mpc.predictor.blocks, mpc.nu)
print("moves at samples", np.flatnonzero(per_sample[:, 0]).tolist())
