"""
A noise filter for the incremental predictor
============================================

The DC servo ``10/(s(0.1s+1))`` at dt = 0.01 with 0.005 rad of white measurement noise.
The incremental predictor anchors on the raw measurement (eq. (15)), so the noise goes
straight into the moves.  The GPC observer polynomial ``T`` (``ARXModel(..., T=...)``)
predicts from the filtered past instead: same set-point response, same offset-free
steady state, far less actuator chatter.  From the command line::

    python examples/noise_filter.py --out out/noise_filter
"""

# %%
# The same servo, the same noise, with and without T
# --------------------------------------------------
import argparse
from pathlib import Path

import control

import ofmpc
from ofmpc.plotting import plot_trajectory

parser = argparse.ArgumentParser(description="Noise filter T")
parser.add_argument("--out", type=Path, default=Path("out/noise_filter"), help="output directory")
args = parser.parse_args()

servo = control.tf([10], [0.1, 1, 0])
args.out.mkdir(parents=True, exist_ok=True)
print(f"{'T':>16}  std(du), t >= 1 s   max |du|, t >= 1 s   IAE")
for T in (None, [1, -0.8], [1, -1.6, 0.64]):
    model = ofmpc.ARXModel.from_control(servo, dt=0.01, T=T)
    mpc = ofmpc.MPC(model, N=30, Nu=10, Qy=1.0, Qu=0.05)
    traj = ofmpc.simulate(mpc, servo, 600, reference=1.0, noise=0.005, seed=1)
    du = traj.du[traj.t >= 1.0]  # after the set-point move
    print(f"{str(T or [1]):>16}  {du.std():17.3f}  {abs(du).max():19.2f}  {traj.iae()[0]:.4f}")
    fig = plot_trajectory(traj, title=f"DC servo, 0.005 rad noise, T = {T or [1]}")
    fig.savefig(args.out / f"servo_T{len(T or [1]) - 1}.png", dpi=110)

# %%
# Offset-free with the filter, under mismatch and a load
# ------------------------------------------------------
# Plant gain +10 %, time constant +20 %, a constant load on the input from t = 3 s.
plant = control.tf([11], [0.12, 1, 0])
model = ofmpc.ARXModel.from_control(servo, dt=0.01, T=[1, -0.8])
traj = ofmpc.simulate(ofmpc.MPC(model, N=30, Nu=10, Qu=0.05), plant, 800, reference=1.0,
                      input_disturbance=ofmpc.signals.step(3.0, 0.5))
print(f"mismatch and load, with T: final error {traj.e[-1, 0]:.1e}")
