"""
The paper's Section V: Fig. 2-5
===============================

Plant (33) ``1 / (s^2 + 2 s + 1)`` is simulated exactly between samples; the controller
uses model (34), its zero-order-hold discretisation at 0.1 s, with ``N = Nu = 10``,
``No = 0``, ``Qy = 1`` and ``Qu = 0.1`` (stiff) or ``4`` (soft).  The same run is
``ofmpc demo paper``.  From the command line::

    python examples/paper_figures.py --out out/paper

writes ``fig2.png`` .. ``fig5.png`` to ``out/paper`` and prints the steady-state error at
the end of each constant phase.
"""

# %%
# Run the three cases
# -------------------
# :func:`ofmpc.demo.run_cases` builds the controllers and simulates them; the table is the
# error ``e = w - y`` at the end of each phase in which reference and disturbance are
# constant.
import argparse
from pathlib import Path

from ofmpc import demo
from ofmpc.plotting import plot_trajectory

parser = argparse.ArgumentParser(description="The paper's Section V (Fig. 2-5)")
parser.add_argument("--out", type=Path, default=Path("out/paper"), help="output directory")
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

cases = {case.name: case for case in demo.run_cases()}
print(demo.table(list(cases.values())))

# %%
# Fig. 2: positional MPC, stiff
# -----------------------------
# The positional law penalises ``u`` itself (eq. (23)): the output settles with an offset.
fig = plot_trajectory(cases["fig2"].trajectory, title=cases["fig2"].title)
fig.savefig(args.out / "fig2.png", dpi=110)

# %%
# Fig. 3: offset-free (incremental) MPC, stiff
# --------------------------------------------
# Penalising the increments ``du`` (eq. (24)) and anchoring the predictions on the
# measured ``y_k`` (eq. (15)) removes the offset.
fig = plot_trajectory(cases["fig3"].trajectory, title=cases["fig3"].title)
fig.savefig(args.out / "fig3.png", dpi=110)

# %%
# Fig. 4-5: soft tuning, model mismatch, input disturbance
# --------------------------------------------------------
# The plant's gain is 20 % higher and its poles slower than the model's; the input
# disturbance ``d(t)`` changes level six times.  Each change is re-integrated.
fig4 = cases["fig4"]
fig = plot_trajectory(fig4.trajectory, title=fig4.title, panels=("wy", "u", "d"))
fig.savefig(args.out / "fig4.png", dpi=110)
fig = plot_trajectory(fig4.trajectory, title="Fig. 5: detail of e(t) = w(t) - y(t)",
                      panels=("e",))
fig.savefig(args.out / "fig5.png", dpi=110)
print(f"figures: {args.out}/fig2.png .. fig5.png")
