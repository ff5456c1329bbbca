"""Monte-Carlo robustness and tuning studies: many independent closed loops.

They run on this machine (local processes, the default) or on a ``dask.distributed``
cluster, unchanged.

.. code-block:: python

    from ofmpc import sweep

    study = sweep.load_study("examples/studies/paper_robustness.toml")
    df = sweep.run_study(study, out="out/paper")         # local processes
    df = sweep.run_study(study, out="out/paper", engine=client)  # a distributed.Client
    traj, row = sweep.replay(study, df.iloc[0])         # one run again, bit for bit
    sweep.write_report("out/paper")                     # summary.md and figures/

Needs the ``sweep`` extra (pandas, pyarrow, matplotlib); the Dask engine the ``dask`` extra.
"""

from .driver import replay, run_study
from .engines import DaskEngine, ProcessEngine, SerialEngine, make_engine
from .metrics import METRIC_COLUMNS, TIMING_COLUMNS
from .report import write_report
from .runner import Run, RunTimeout, execute, expand
from .store import load_results, load_study_of
from .study import Study, from_dict, load_study

__all__ = [
    "DaskEngine",
    "METRIC_COLUMNS",
    "ProcessEngine",
    "Run",
    "RunTimeout",
    "SerialEngine",
    "Study",
    "TIMING_COLUMNS",
    "execute",
    "expand",
    "from_dict",
    "load_results",
    "load_study",
    "load_study_of",
    "make_engine",
    "replay",
    "run_study",
    "write_report",
]
