"""
Fractional dead time
====================

A dead time that is not a whole number of samples, ``tau = 2.35 dt`` on the paper's
process ``1/(s^2 + 2s + 1)`` (eq. (33)).  :meth:`ofmpc.ARXModel.from_control` samples it
exactly (the modified z-transform: the fractional part is one more ``B`` coefficient)
and :class:`ofmpc.plants.ControlPlant` simulates the continuous plant with the same dead
time exactly between samples.  The model is checked against a fine-step simulation, then
a controller whose model rounds the dead time to 2 samples is compared with one that
knows it.  From the command line::

    python examples/fractional_dead_time.py --out out/fractional
"""

# %%
# The exact sampled model against a fine-step simulation
# ------------------------------------------------------
# On a grid 20 times finer the dead time is 47 whole fine steps: plain ZOH there needs no
# fractional formula.
import argparse
from pathlib import Path

import control
import numpy as np
import scipy.linalg

import ofmpc
from ofmpc.plants import ControlPlant
from ofmpc.plotting import plot_trajectory

parser = argparse.ArgumentParser(description="Fractional dead time")
parser.add_argument("--out", type=Path, default=Path("out/fractional"), help="output directory")
args = parser.parse_args()

dt, delay, M = 0.1, 2.35, 20
process = control.tf([1], [1, 2, 1])
model = ofmpc.ARXModel.from_control(process, dt=dt, delay=delay)
print(model)

ss = control.tf2ss(process)
A, B, C = (np.asarray(m) for m in (ss.A, ss.B, ss.C))
E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, 3))]]) * dt / M)
rng = np.random.default_rng(0)
u = rng.uniform(-1, 1, 200)
u_fine, shift, x, y_fine = np.repeat(u, M), round(delay * M), np.zeros(2), []
for m in range(u_fine.size):
    if m % M == 0:
        y_fine.append((C @ x)[0])
    x = E[:2, :2] @ x + E[:2, 2] * (u_fine[m - shift] if m >= shift else 0.0)
err = np.abs(model.simulate(u)[:, 0] - np.array(y_fine)).max()
print(f"largest difference to the fine-step simulation over 200 samples: {err:.2e}")

# %%
# Rounded dead time against the exact one
# ---------------------------------------
# The plant is the continuous process with the 2.35-sample dead time; both controllers
# are offset-free, the one whose model knows the fractional part tracks with less error.
plant = ControlPlant(process, dt=dt, delay=delay)
iae = {}
args.out.mkdir(parents=True, exist_ok=True)
for name, m in (("rounded (2 samples)", ofmpc.ARXModel.from_control(process, dt=dt, delay=2)),
                ("exact (2.35 samples)", model)):
    mpc = ofmpc.MPC(m, N=25, Nu=5, Qy=1.0, Qu=0.05)
    traj = ofmpc.simulate(mpc, plant, 300, reference=1.0, input_disturbance=0.2)
    iae[name] = float(traj.iae()[0])
    print(f"{name}: IAE {iae[name]:.4f}, final error {traj.e[-1, 0]:.1e}")
    fig = plot_trajectory(traj, title=f"dead time 2.35 dt, model {name}")
    fig.savefig(args.out / f"fractional_{name.split()[0]}.png", dpi=110)
