"""The unconstrained MIMO step (mimo4's model, no limits) against its gain floor ``K d``.

Fed float64 vectors (the vector route); BLAS pinned to one thread.  Run it with two trees
to compare them (``PYTHONPATH=<tree>/src python benchmarks/mimo_unconstrained.py``).
"""

import time

import numpy as np
from threadpoolctl import threadpool_limits

from ofmpc import MPC
from ofmpc.bench import scenarios

with threadpool_limits(1):
    sc = scenarios.SCENARIOS["mimo4"]()
    mpc = MPC(sc.model, N=sc.N, Nu=sc.Nu, Qy=sc.Qy, Qu=sc.Qu)
    rng = np.random.default_rng(0)
    ys = [rng.normal(size=sc.ny) for _ in range(3000)]
    w = np.ones(sc.ny)
    K = mpc.unconstrained_gain()
    d = np.concatenate([w, np.zeros(K.shape[1] - sc.ny)])
    t = []
    for k in range(3000):
        t0 = time.perf_counter_ns()
        mpc.step(ys[k], w)
        t.append(time.perf_counter_ns() - t0)
    f = []
    for _ in range(3000):
        t0 = time.perf_counter_ns()
        K @ d
        f.append(time.perf_counter_ns() - t0)
    s, g = np.median(t[500:]) / 1e3, np.median(f[500:]) / 1e3
    print(f"mimo4 unconstrained step {s:.2f} us, K d {g:.2f} us, ratio {s / g:.1f}  (K {K.shape})")
