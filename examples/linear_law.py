"""
The unconstrained law as an LTI controller
==========================================

:func:`ofmpc.lti.linear_law` returns the controller's unconstrained law as a discrete
python-control ``StateSpace`` from ``(w, y)`` to ``u``: margins, sensitivity and
closed-loop responses with python-control's own tools.  The paper's example (eq. (34)),
stiff (``Qu = 0.1``) and soft (``Qu = 4``).  From the command line::

    python examples/linear_law.py --out out/linear_law
"""

# %%
# Export, close the loop, compare with the simulation
# ---------------------------------------------------
import argparse
from pathlib import Path

import control
import matplotlib.pyplot as plt
import numpy as np

import ofmpc
from ofmpc.lti import linear_law, loop_margins, model_system

parser = argparse.ArgumentParser(description="The unconstrained law as an LTI controller")
parser.add_argument("--out", type=Path, default=Path("out/linear_law"), help="output directory")
args = parser.parse_args()

model = ofmpc.ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
omega = np.geomspace(1e-3, 1.0, 500) * np.pi / model.dt
fig, ax = plt.subplots(figsize=(6, 4))
for Qu in (0.1, 4.0):
    mpc = ofmpc.MPC(model, N=10, Nu=10, Qy=1.0, Qu=Qu)
    law = linear_law(mpc)
    Gp = model_system(mpc)
    select = np.vstack([0.0, 1.0])  # feed y back into the law's y input
    loop = control.feedback(Gp * law, select, sign=+1)[:, 0]  # w -> y
    traj = ofmpc.simulate(mpc, model, 100, reference=1.0)
    resp = control.step_response(loop, np.arange(100) * model.dt).outputs
    m = loop_margins(mpc)
    print(f"Qu = {Qu}: |simulate - feedback| = {np.abs(traj.y_true[:, 0] - resp).max():.1e}; "
          f"GM {m['gain_margin']:.3g} ({20 * np.log10(m['gain_margin']):.1f} dB), "
          f"PM {m['phase_margin']:.1f} deg, Ms {m['sensitivity_peak']:.3f}")
    L = -1.0 * (law[:, 1:] * Gp)
    S = control.feedback(1, L)
    ax.loglog(omega, control.frequency_response(S, omega).magnitude, label=f"|S|, Qu = {Qu}")
ax.set_xlabel("frequency [rad/s]")
ax.legend()
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "sensitivity.png", dpi=110)
print(ofmpc.MPC(model, N=10, Qu=0.1).review()["loop_margins"].message)
