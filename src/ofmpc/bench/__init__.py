"""``ofmpc bench``: closed-loop timing of every backend against the floors and peers.

Use from the command line (``ofmpc bench --help``) or from Python::

    from ofmpc import bench
    results = bench.run(bench.resolve(["paper-limits"]), backends=["daqp", "osqp"])
    print(bench.table(results))

Your own controller and plant: ``bench.run(bench.problem(make_mpc, plant, reference))``
(see :func:`.problem.problem`) or ``ofmpc bench --problem my_problem.py``.
"""

from .problem import load_problem, problem
from .recommend import recommendation
from .report import load_json, table, targets, write_csv, write_json
from .runner import RunConfig, Variant, register_backend
from .scenarios import GROUPS, SCENARIOS, Scenario, resolve
from .suite import run

__all__ = [
    "GROUPS",
    "RunConfig",
    "SCENARIOS",
    "Scenario",
    "Variant",
    "load_json",
    "load_problem",
    "problem",
    "recommendation",
    "register_backend",
    "resolve",
    "run",
    "table",
    "targets",
    "write_csv",
    "write_json",
]
