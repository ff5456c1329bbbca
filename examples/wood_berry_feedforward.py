"""
Measured-disturbance feedforward on the Wood-Berry column
=========================================================

The Wood-Berry distillation column (Wood and Berry, *Chem. Eng. Sci.* 28, 1973): top and
bottom compositions ``xD``, ``xB`` [mol %] from reflux ``R`` and steam ``S`` [lb/min],
and the feed flow ``F`` [lb/min] as a measured disturbance, time in minutes:

.. math::

    \\begin{bmatrix} x_D \\\\ x_B \\end{bmatrix} =
    \\begin{bmatrix}
      \\frac{12.8 e^{-s}}{16.7 s + 1} & \\frac{-18.9 e^{-3 s}}{21 s + 1} &
      \\frac{3.8 e^{-8.1 s}}{14.9 s + 1} \\\\
      \\frac{6.6 e^{-7 s}}{10.9 s + 1} & \\frac{-19.4 e^{-3 s}}{14.4 s + 1} &
      \\frac{4.9 e^{-3.4 s}}{13.2 s + 1}
    \\end{bmatrix}
    \\begin{bmatrix} R \\\\ S \\\\ F \\end{bmatrix}

Sampled at 1 min (the feed's fractional dead times 8.1 and 3.4 min exactly), with the
feed as the model's measured disturbance (``disturbance_inputs=[2]``).  A feed step of
+0.3 lb/min at t = 10 min is met by feedback alone (a model without the feed column) and
with feedforward (``step(y, w, v=F_k)``), on the nominal plant and on one whose feed gains
are 20 % larger than the model's.  From the command line::

    python examples/wood_berry_feedforward.py --out out/wood_berry
"""

# %%
# The model and the plant
# -----------------------
import argparse
from pathlib import Path

import control
import numpy as np

import ofmpc
from ofmpc.plants import ControlPlant
from ofmpc.plotting import plot_trajectory

parser = argparse.ArgumentParser(description="Wood-Berry feedforward")
parser.add_argument("--out", type=Path, default=Path("out/wood_berry"), help="output directory")
parser.add_argument("--steps", type=int, default=150, help="samples (minutes) to simulate")
args = parser.parse_args()


def wood_berry(feed_gain: float = 1.0) -> control.TransferFunction:
    """The column's transfer matrix, inputs (R, S, F); ``feed_gain`` scales the F column."""
    num = [[[12.8], [-18.9], [3.8 * feed_gain]], [[6.6], [-19.4], [4.9 * feed_gain]]]
    den = [[[16.7, 1], [21.0, 1], [14.9, 1]], [[10.9, 1], [14.4, 1], [13.2, 1]]]
    return control.tf(num, den)


DELAY = [[1.0, 3.0, 8.1], [7.0, 3.0, 3.4]]  # minutes = samples at dt = 1 min
model = ofmpc.ARXModel.from_control(
    wood_berry(), dt=1.0, delay=DELAY, disturbance_inputs=[2], time_unit="min",
    input_names=["R reflux [lb/min]", "S steam [lb/min]"],
    output_names=["xD top [mol%]", "xB bottom [mol%]"], disturbance_names=["F feed [lb/min]"])
print(model)

# %%
# Feedback alone against feedforward
# ----------------------------------
# The same tuning for both; the feedback-only controller's model has no feed column.
feed = np.where(np.arange(args.steps) >= 10, 0.3, 0.0)
args.out.mkdir(parents=True, exist_ok=True)
print(f"feed step +0.3 lb/min at t = 10 min, {args.steps} min; IAE [mol% min]")
print(f"{'plant':<22}{'controller':<16}{'IAE xD':>9}{'IAE xB':>9}")
for plant_name, gain in (("nominal", 1.0), ("feed gains +20 %", 1.2)):
    plant = ControlPlant(wood_berry(gain), dt=1.0, delay=DELAY)
    for name, m in (("feedback only", model.without_disturbances()), ("feedforward", model)):
        mpc = ofmpc.MPC(m, N=40, Nu=5, Qy=1.0, Qu=0.3)
        traj = ofmpc.simulate(mpc, plant, args.steps, measured_disturbance=feed)
        iae = traj.iae()
        print(f"{plant_name:<22}{name:<16}{iae[0]:9.3f}{iae[1]:9.3f}")
        if gain == 1.0:
            fig = plot_trajectory(traj, title=f"Wood-Berry, feed step, {name}")
            fig.savefig(args.out / f"wood_berry_{name.split()[0]}.png", dpi=110)
