"""The certificate's per-equation stationarity test on large data: one product or gathered.

Data of size 3e2 and more fail the certificate's unscaled norm, so every QP step of theirs
takes the per-equation test ``max_i |grad_i| / max(1, |g_i| + (|H| |x| + |R^T| |y|)_i)``.
This script captures those calls in the closed loops of ``benchmarks/large_data.py``
(DAQP), then times, on the same inputs interleaved, the certificate's measure
(``_certificate._per_equation``: one product of ``|[H, R^T]|`` with ``|[x; y]|``) and the
general way's (``_eqsolve.stationarity`` on the active rows, gathered), and compares the
two measures and their decisions at the certificate's level (1e-12).

    OMP_NUM_THREADS=1 python benchmarks/per_equation.py
"""

from __future__ import annotations

import gc
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ofmpc import _certificate, refine

sys.path.insert(0, str(Path(__file__).parent))
import large_data  # noqa: E402

CASES = (("paper-limits", 1e5), ("mimo4", 3e3), ("overactuated", 1e5), ("scale-N50", 3e3))


def main() -> None:
    calls: list[tuple[np.ndarray, ...]] = []
    checks: list[refine.ActiveSetCheck] = []
    measure, check_refine = _certificate._per_equation, refine.ActiveSetCheck.refine

    def captured(size, grad, g, xy):
        calls.append((size, grad.copy(), g.copy(), xy.copy()))
        return measure(size, grad, g, xy)

    def kept(self, *args, **kwargs):
        if not checks or checks[-1] is not self:
            checks.append(self)
        return check_refine(self, *args, **kwargs)

    _certificate._per_equation = captured
    refine.ActiveSetCheck.refine = kept
    print("DAQP, the per-equation calls of one closed loop each, timed 3x interleaved, "
          "BLAS 1 thread (us, medians)")
    with threadpool_limits(1):
        for name, S in CASES:
            calls.clear()
            checks.clear()
            large_data.row(name, S)
            check = checks[-1]
            nz = check.H.shape[0]
            one, gathered, diff, top, same = [], [], 0.0, 0.0, 0
            gc.disable()
            try:
                for _ in range(3):
                    for size, grad, g, xy in calls:
                        t0 = time.perf_counter_ns()
                        a = measure(size, grad, g, xy)
                        t1 = time.perf_counter_ns()
                        b = _certificate._stationarity(check, xy[:nz], g, xy)
                        t2 = time.perf_counter_ns()
                        one.append(t1 - t0)
                        gathered.append(t2 - t1)
                        diff, top = max(diff, abs(a - b)), max(top, b)
                        same += (a <= 1e-12) == (b <= 1e-12)
            finally:
                gc.enable()
            m1, m2 = np.median(one) / 1e3, np.median(gathered) / 1e3
            print(f"  {name:13s} {S:>7g}  calls {len(calls):5d}  one product {m1:6.2f}  "
                  f"gathered {m2:6.2f}  ratio {m2 / m1:5.2f}x  max |diff| {diff:.1e}  "
                  f"largest measure {top:.1e}  same decision {same // 3}/{len(calls)}",
                  flush=True)


if __name__ == "__main__":
    main()
