"""
MIMO with dead times and per-channel limits
===========================================

A two-by-two process with coupling and input dead times, given as a python-control
transfer-function matrix and converted by :meth:`ofmpc.ARXModel.from_control` (zero-order
hold, a common denominator per output row, dead times as leading zero ``B``
coefficients).  The channels carry names with units, the limits are per-channel vectors,
and the record goes to pandas for a summary.  From the command line::

    python examples/mimo_dead_times.py --out out/mimo
"""

# %%
# The process and its model
# -------------------------
# Element ``(i, j)`` is the response of output ``i`` to input ``j``; ``delay`` gives the
# dead time of each element in samples.
import argparse
from pathlib import Path

import control

import ofmpc
from ofmpc import signals
from ofmpc.plotting import plot_step, plot_trajectory

parser = argparse.ArgumentParser(description="MIMO with dead times and per-channel limits")
parser.add_argument("--out", type=Path, default=Path("out/mimo"), help="output directory")
args = parser.parse_args()

G = control.tf(
    [[[1.0], [0.5]], [[0.3], [2.0]]],
    [[[1.0, 2.0, 1.0], [1.0, 3.0, 2.0]], [[1.0, 1.0], [1.0, 4.0, 4.0]]],
)
model = ofmpc.ARXModel.from_control(
    G, dt=0.1, delay=[[0, 3], [2, 0]],
    input_names=["heater [kW]", "valve [%]"],
    output_names=["temperature [K]", "level [m]"],
)
print(model, "poles inside the unit circle:", model.is_stable())

# %%
# Controller with per-channel limits
# ----------------------------------
# Each bound is a scalar (all channels) or one value per channel.  The horizon covers the
# dead times and the slowest step response.
limits = ofmpc.Limits(u_min=[-1.0, -0.5], u_max=[1.0, 2.0], du_min=-0.2, du_max=0.2)
mpc = ofmpc.MPC(model, N=25, Nu=8, Qy=[1.0, 1.0], Qu=[0.3, 0.3], limits=limits)
reference = signals.steps([1.0, 15.0], [[0.5, 0.8], [0.8, 0.2]])
disturbance = signals.step(22.0, [0.0, 0.3])  # a load on the valve channel
plant = control.tf(  # the real process: gains 10 % off
    [[[1.1], [0.5]], [[0.3], [1.8]]],
    [[[1.0, 2.0, 1.0], [1.0, 3.0, 2.0]], [[1.0, 1.0], [1.0, 4.0, 4.0]]],
)
plant_model = ofmpc.ARXModel.from_control(plant, dt=0.1, delay=[[0, 3], [2, 0]])
traj = ofmpc.simulate(mpc, plant_model, 350, reference=reference,
                      input_disturbance=disturbance)

# %%
# The run
# -------
# One legend entry per channel, the limits in the channel's colour where they differ.
args.out.mkdir(parents=True, exist_ok=True)
fig = plot_trajectory(traj, title="2x2 process with dead times", panels=("wy", "u", "du", "e"))
fig.savefig(args.out / "mimo.png", dpi=110)

# %%
# The record as a table
# ---------------------
# :meth:`~ofmpc.Trajectory.to_pandas` indexes by time and names the columns by signal and
# channel: the worst error per output after the last reference step, and how the steps
# were solved.
try:
    df = traj.to_pandas()
except ImportError:
    print('pandas is not installed: pip install "ofmpc[pandas]"')
else:
    late = df[df.index >= 20.0]
    print(late["e"].abs().max().to_string())
    print(df["path"].value_counts().to_string())

# %%
# The first step after the second reference change
# -------------------------------------------------
# The plan moves both inputs at once against the coupling; the dead times (2 and 3
# samples on the cross couplings) are inside the predictions, so no move is wasted.
part = ofmpc.simulate(mpc, plant_model, 151, reference=reference,
                      input_disturbance=disturbance)
fig = plot_step(mpc, past=part)
fig.savefig(args.out / "mimo_step.png", dpi=110)
print(f"figures: {args.out}")
