"""
Constrained tracking on every backend
=====================================

The paper's plant with hard limits on ``du`` and ``u`` and a soft limit on ``y``, run on
every installed backend side by side.  The table gives, per backend, the share of steps
on the fast path (the unconstrained QR plan met every limit, no QP solved), the median
step time, the largest hard-limit violation and the largest deviation of ``u`` from the
default run (QR fast path + DAQP).  From the command line::

    python examples/constrained_tracking.py --out out/constrained
"""

# %%
# Set-up
# ------
# A mild mismatch between plant and model, reference steps, two disturbance steps.
import argparse
from pathlib import Path

import control
import numpy as np

import ofmpc
from ofmpc import signals
from ofmpc.plotting import plot_step, plot_trajectory

parser = argparse.ArgumentParser(description="Constrained tracking on every backend")
parser.add_argument("--out", type=Path, default=Path("out/constrained"), help="output directory")
parser.add_argument("--steps", type=int, default=600)
args = parser.parse_args()

PLANT = control.tf([1.1], [1.0, 2.2, 1.0])  # mild mismatch against model (34)
MODEL = ofmpc.ARXModel.from_control(
    control.tf([1], [1, 2, 1]), dt=0.1, input_names=["voltage [V]"],
    output_names=["position [mm]"],
)
LIMITS = ofmpc.Limits(du_min=-0.08, du_max=0.08, u_min=-0.2, u_max=1.6, y_max=1.25)
REFERENCE = signals.steps([1.0, 15.0, 30.0, 45.0], [1.0, 1.5, 0.2, 1.2])
DISTURBANCE = signals.steps([8.0, 38.0], [0.3, -0.2])


def run(solver: str, steps: int = args.steps) -> tuple[ofmpc.MPC, ofmpc.Trajectory]:
    """One closed-loop run with the given backend."""
    mpc = ofmpc.MPC(MODEL, N=10, Nu=10, Qy=1.0, Qu=0.1, limits=LIMITS, solver=solver)
    traj = ofmpc.simulate(mpc, PLANT, steps, reference=REFERENCE, input_disturbance=DISTURBANCE)
    return mpc, traj


# %%
# Every backend
# -------------
backends = ["qr"] + [b for b in ofmpc.available_backends() if b != "qr"]
runs = {name: run(name)[1] for name in backends}
ref = runs["qr"]
print(f"{'backend':<12} {'fast':>6} {'median step':>12} {'max violation':>14} "
      f"{'max |u - u_qr|':>14}")
for name, tr in runs.items():
    viol = max(np.max(tr.u - LIMITS.u_max), np.max(LIMITS.u_min - tr.u),
               np.max(np.abs(tr.du) - LIMITS.du_max), 0.0)
    print(f"{name:<12} {np.mean(tr.path == 'fast'):>6.0%} "
          f"{np.median(tr.step_time) * 1e6:>10.1f}us {viol:>14.2e} "
          f"{np.max(np.abs(tr.u - ref.u)):>14.2e}")

# %%
# The default run against its limits
# -----------------------------------
# Inputs and increments are drawn as staircases (each value is held over one period);
# the dashed lines are the limits, recorded from the controller in ``traj.limits``.
args.out.mkdir(parents=True, exist_ok=True)
fig = plot_trajectory(ref, title="Paper plant with du, u limits and soft y <= 1.25",
                      panels=("wy", "u", "du"))
fig.savefig(args.out / "constrained_tracking.png", dpi=110)

# %%
# One step from the inside
# ------------------------
# Stop the run at 16 s, while the output approaches its soft limit after the reference
# step to 1.5: :func:`~ofmpc.plotting.plot_step` shows the past, the plan (dashed
# staircase), the predicted outputs ``mpc.last.y_pred`` and the limits.
mpc, part = run("qr", steps=160)
print(mpc.last)
print("active limits:", *mpc.last.active_limits[:4], sep="\n  ")
fig = plot_step(mpc, past=part)
fig.savefig(args.out / "constrained_step.png", dpi=110)
print(f"figures: {args.out}")
