"""Per-step first moves of two trees on identical data (issue 11: "equal to 1e-12").

``PYTHONPATH=<old tree>/src python benchmarks/moves_replay.py dump old.npz`` runs the core
scenarios and scale-N50 in closed loop (600 steps; qr, qr + explicit_gain, daqp, osqp)
and keeps, for every step, the controller's state before it (``MPC.state()``), the
measurement, the reference and the applied move; then
``PYTHONPATH=<new tree>/src python benchmarks/moves_replay.py compare old.npz`` restores
a controller of the other tree to each of those states and takes that one step with the
same measurement and reference (the way ``ofmpc bench`` does: Python floats for SISO,
float vectors for MIMO).  It prints, per series, the largest ``|du_new - du_old|``
relative to ``max(1, |du_old|)`` and the steps whose paths differ.  Every step starts
from the same data, so rounding differences cannot accumulate (through the plant, or
through the controller's own input history).  A QP backend that keeps a working set
across steps (DAQP) starts each restored step from its previous one on this machine,
not the old tree's.
"""
import sys

import numpy as np

from ofmpc import simulate
from ofmpc.bench import scenarios

SERIES = (("qr", {}), ("qr", {"explicit_gain": True}), ("daqp", {}), ("osqp", {}))
STEPS = 600


def _cases():
    for sc in [*scenarios.resolve(["core"]), scenarios.SCENARIOS["scale-N50"]()]:
        for backend, kw in SERIES:
            yield sc, backend, kw, f"{sc.name}/{backend}/{'eg' if kw else ''}"


class _Recorder:
    """The controller, with its state kept before every step."""

    def __init__(self, mpc):
        self.mpc, self.states = mpc, []

    def __getattr__(self, name):
        return getattr(self.mpc, name)

    def step(self, y, w, **kw):
        self.states.append(self.mpc.state())
        return self.mpc.step(y, w, **kw)


def dump(path: str) -> None:
    out = {}
    for sc, backend, kw, key in _cases():
        w, d_in, d_out = sc.signals(STEPS)
        rec = _Recorder(sc.controller(backend, **kw))
        tr = simulate(rec, sc.plant, STEPS, reference=w, input_disturbance=d_in,
                      output_disturbance=d_out)
        out[key + "/y"], out[key + "/w"] = np.asarray(tr.y), np.asarray(w[:STEPS])
        out[key + "/du"] = np.diff(np.vstack([np.zeros(tr.u.shape[1]), tr.u]), axis=0)
        out[key + "/path"] = np.asarray([str(p) for p in tr.path])
        out[key + "/hist"] = np.array([s["history"] for s in rec.states])
        out[key + "/primed"] = np.array([s["primed"] for s in rec.states])
        plans = [s["plan"] for s in rec.states]
        n = next((p.size for p in plans if p is not None), 0)
        out[key + "/plan"] = np.array([np.full(n, np.nan) if p is None else p for p in plans])
        out[key + "/k"] = np.array([s["k"] for s in rec.states])
    np.savez(path, **out)


def compare(path: str) -> None:
    old = np.load(path)
    worst = 0.0
    for sc, backend, kw, key in _cases():
        if key + "/y" not in old.files:
            continue
        mpc = sc.controller(backend, **kw)
        ys, ws, du_old = old[key + "/y"], old[key + "/w"], old[key + "/du"]
        siso, err, paths = mpc.ny == 1, 0.0, []
        base = mpc.state()
        for k in range(ys.shape[0]):
            plan = old[key + "/plan"][k]
            mpc.restore({**base, "history": old[key + "/hist"][k],
                         "primed": bool(old[key + "/primed"][k]), "k": int(old[key + "/k"][k]),
                         "plan": None if np.isnan(plan).any() else plan})
            u_prev = mpc.u_prev
            if siso:
                u = mpc.step(float(ys[k, 0]), float(ws[k, 0]))
            else:
                u = mpc.step(ys[k].copy(), ws[k].copy())
            d = np.abs((u - u_prev) - du_old[k]) / np.maximum(1.0, np.abs(du_old[k]))
            err = max(err, float(d.max()))
            if mpc.last.path != old[key + "/path"][k]:
                paths.append(k)
        worst = max(worst, err)
        print(f"{key:32s} max rel |du - du_old| {err:.2e}  path differs at {len(paths)} steps"
              + (f" {paths[:5]}" if paths else ""))
    print(f"worst {worst:.2e}")


if __name__ == "__main__":
    {"dump": dump, "compare": compare}[sys.argv[1]](sys.argv[2])
