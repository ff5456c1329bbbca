"""Matplotlib figures of a closed-loop run and of one control step (needs the ``plot`` extra).

* :func:`plot_trajectory` -- a :class:`~ofmpc.Trajectory`: reference and output, inputs
  and increments as staircases (held over each period), errors and disturbances, the
  limits drawn on every limited signal, one legend entry per channel.
* :func:`plot_step` -- what one step planned (``mpc.last``): the past, the plan as a
  staircase, the predicted outputs and the limits.

Channel names and the time unit come from the model (``ARXModel(input_names=...,
output_names=..., time_unit=...)``).  Both functions write a PNG when given a ``path``
(and return it) or return the open :class:`matplotlib.figure.Figure` otherwise.
"""

from ._common import _pyplot  # noqa: F401  (ofmpc.bench.plot draws with it)
from .step import plot_step
from .trajectory import PANELS, plot_trajectory

__all__ = ["PANELS", "plot_step", "plot_trajectory"]
