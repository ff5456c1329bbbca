"""
A robustness sweep: which tunings stay offset-free under plant mismatch?
========================================================================

:mod:`ofmpc.sweep` runs many independent closed loops from a declarative study: the
controller's model, a grid of tunings, a *distribution* of real plants and a scenario.
``examples/studies/paper_robustness.toml`` is the paper's example (model (34), limits on
``du``, ``u`` and a soft limit on ``y``) against plants whose gain, time constant and dead
time are drawn at random, for four values of ``Qu``.  Here the study is cut to a few
plants per tuning, run in this process; the full study runs with::

    ofmpc sweep examples/studies/paper_robustness.toml --out out/paper

From the command line this script writes its figures to ``--out DIR``::

    python examples/robustness_sweep.py --out out/sweep
"""

# %%
# The study, cut down
# -------------------
# A study file is plain TOML; :func:`ofmpc.sweep.from_dict` takes the same tables.
import argparse
import sys
from pathlib import Path

import numpy as np

from ofmpc import sweep
from ofmpc.plotting import plot_trajectory

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

parser = argparse.ArgumentParser(description="A robustness sweep of the paper's example")
parser.add_argument("--out", type=Path, default=Path("out/sweep"), help="output directory")
parser.add_argument("--samples", type=int, default=6, help="plants per tuning")
args = parser.parse_args()

here = Path(sys.argv[0]).resolve().parent  # examples/ (also when the docs build runs it)
tables = tomllib.loads((here / "studies" / "paper_robustness.toml").read_text())
tables["study"].update(samples=args.samples, steps=800)  # 80 s: the disturbance at 50 s
study = sweep.from_dict(tables)
print(f"{study.n_runs} runs: {len(study.tunings())} tunings x {args.samples} plants")

# %%
# Run it
# ------
# ``engine="serial"`` runs in this process; the default uses local processes and a
# ``dask.distributed`` client runs it on a cluster, unchanged.  One row per run: the
# tuning, the drawn plant, the metrics.
df = sweep.run_study(study, engine="serial", progress=False)
summary = df.groupby("Qu").agg(
    offset_free=("offset_free", "mean"),
    within_limits=("within_limits", "mean"),
    iae_median=("iae", "median"),
    settling_max=("settling_time", "max"),
)
print(summary.to_string(float_format=lambda x: f"{x:.3g}"))

# %%
# Offset-free for every plant, slower with a larger ``Qu``
# --------------------------------------------------------
# The integrated absolute error of each run against the plant's drawn gain, one colour per
# tuning: the incremental form removes the offset whatever the mismatch; ``Qu`` trades
# speed for gentleness.
import matplotlib.pyplot as plt  # noqa: E402

gain_column = next(c for c in df.columns if "gain" in c)
fig, ax = plt.subplots(figsize=(7.5, 3.8))
for qu, rows in df.groupby("Qu"):
    ax.plot(rows[gain_column], rows["iae"], "o", label=f"Qu = {qu:g}")
ax.set_xlabel(f"plant gain factor ({gain_column})")
ax.set_ylabel("IAE")
ax.grid(True, alpha=0.3)
ax.legend(fontsize=8)
fig.tight_layout()
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "sweep_iae.png", dpi=110)

# %%
# The worst run, again
# --------------------
# :func:`ofmpc.sweep.replay` reruns one row bit for bit and returns its trajectory.
worst = df.loc[df["iae"].idxmax()]
traj, _ = sweep.replay(study, worst)
title = f"worst IAE: Qu = {worst['Qu']:g}, {gain_column} = {worst[gain_column]:.2f}"
fig = plot_trajectory(traj, title=title, panels=("wy", "u", "du"))
fig.savefig(args.out / "sweep_worst.png", dpi=110)
print(f"largest offset over all runs: {np.nanmax(df['offset']):.1e}")
