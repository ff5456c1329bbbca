"""Small studies shared by the sweep tests (a few runs of 150 steps each)."""

from __future__ import annotations

import copy
from typing import Any

BASE: dict[str, Any] = {
    "study": {"name": "small", "seed": 7, "samples": 3, "steps": 150},
    "model": {"a": [-1.81, 0.82], "b": [0.0047, 0.0044], "dt": 0.1},
    "controller": {
        "N": 10,
        "Qy": 1.0,
        "solver": "qr",
        "qp_solver": "daqp",
        "limits": {"du_min": -0.1, "du_max": 0.1, "u_min": -0.5, "u_max": 1.8, "y_max": 1.2},
    },
    "grid": {"Qu": [0.1, 1.0]},
    "plant": {
        "num": [1.0],
        "den": [1.0, 2.0, 1.0],
        "gain": {"uniform": [0.7, 1.4]},
        "time_constant": {"uniform": [0.8, 1.3]},
        "extra_delay": {"integers": [0, 1]},
    },
    "scenario": {
        "reference": {"times": [0.5], "levels": [1.0]},
        "input_disturbance": {"times": [8.0], "levels": [{"uniform": [-0.3, 0.3]}]},
        "noise": {"choice": [0.0, 0.001]},
    },
}


def study_dict(**tables: Any) -> dict[str, Any]:
    """:data:`BASE` with tables (or ``"table.key"`` entries) replaced; ``None`` deletes."""
    data = copy.deepcopy(BASE)
    for key, value in tables.items():
        table, _, field = key.partition("__")
        if field:
            if value is None:
                data[table].pop(field, None)
            else:
                data.setdefault(table, {})[field] = value
        elif value is None:
            data.pop(table, None)
        else:
            data[table] = value
    return data


TOML = """
[study]
name = "small-toml"
seed = 11
samples = 2
steps = 120

[model]
a = [-1.81, 0.82]
b = [0.0047, 0.0044]
dt = 0.1

[controller]
N = 10
Qy = 1.0
limits = { du_min = -0.1, du_max = 0.1, u_max = 1.8 }

[grid]
Qu = [0.1, 4.0]

[plant]
num = [1.0]
den = [1.0, 2.0, 1.0]
gain = { uniform = [0.8, 1.2] }

[scenario]
reference = { times = [0.5], levels = [1.0] }
"""
