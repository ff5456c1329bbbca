"""A generated C timing harness: the step timed inside C over a recorded sequence.

``PREFIX_bench.c`` (written next to the controller) replays recorded measurements and
references ``repeats`` times from rest, timing every step with ``clock_gettime``
(``CLOCK_MONOTONIC``); per step the fastest of the repeats is kept (the noise of a shared
machine only ever adds time).  It is built with the controller into its own library,
with ``-fstack-usage``, whose report gives the stack each function of the step needs.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._build import build_shared, export_c, library_path

BENCH = r"""/* @P@_bench.c: timing harness by ofmpc.codegen; not part of the controller. */
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "@P@.h"

static long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long)t.tv_sec * 1000000000L + t.tv_nsec;
}

static @P@_state bench_state;

/* n steps of (ys, ws), repeats times from rest at u0: per step the fastest time (ns),
   the path and the QP iterations; us the inputs; returns the whole-loop ns of the fastest
   repeat (no per-step timers inside: the mean step) */
long @P@_bench(int n, int repeats, const @P@_real *ys, const @P@_real *ws,
               const @P@_real *u0, long *ns, int *paths, int *iters, @P@_real *us)
{
    long best = -1;
    for (int r = 0; r < 2 * repeats; r++) {
        long start = now_ns();
        @P@_init(&bench_state, 0, u0);
        for (int k = 0; k < n; k++) {
            if (r < repeats) {
                long t0 = now_ns();
                @P@_step(&bench_state, ys + k * @PU@_NY, ws + k * @PU@_NY, us + k * @PU@_NU);
                long dt = now_ns() - t0;
                if (r == 0 || dt < ns[k]) ns[k] = dt;
                paths[k] = bench_state.path;
                iters[k] = bench_state.iterations;
            } else {
                @P@_step(&bench_state, ys + k * @PU@_NY, ws + k * @PU@_NY, us + k * @PU@_NU);
            }
        }
        long total = now_ns() - start;
        if (r >= repeats && (best < 0 || total < best)) best = total;
    }
    return best;
}
"""


@dataclass(frozen=True)
class CTiming:
    """What the harness measured over one recorded sequence.

    Attributes
    ----------
    step_ns
        Per step, the fastest of the repeats (ns, one timer pair included).
    mean_ns
        The whole loop's fastest repeat divided by the steps (no per-step timers).
    paths, iterations
        Per step, the C path name and the QP's iterations.
    u
        The C controller's inputs.
    stack_bytes
        The stack the step needs: the sum over the functions of the controller in the
        ``-fstack-usage`` report (none is recursive, so no call chain needs more).
    state_bytes
        ``sizeof(PREFIX_state)``: the static memory of one controller.
    """

    step_ns: np.ndarray
    mean_ns: float
    paths: list[str]
    iterations: np.ndarray
    u: np.ndarray
    stack_bytes: int
    state_bytes: int

    def median_ns(self, path: str | None = None) -> float:
        """The median step time (of the steps that took ``path``, if given)."""
        sel = self._select(path)
        return float(np.median(sel)) if sel.size else float("nan")

    def max_ns(self, path: str | None = None) -> float:
        """The slowest step (of the steps that took ``path``, if given)."""
        sel = self._select(path)
        return float(sel.max()) if sel.size else float("nan")

    def _select(self, path: str | None) -> np.ndarray:
        if path is None:
            return self.step_ns
        return self.step_ns[np.array([p == path for p in self.paths], dtype=bool)]


def stack_usage(library: Path, prefix: str) -> int:
    """The sum of the stack frames ``-fstack-usage`` reports for ``PREFIX.c``'s functions.

    GCC writes the report of ``PREFIX.c`` built into ``library`` as
    ``library-PREFIX.su`` (0 when there is none: another compiler).
    """
    total = 0
    for su in library.parent.glob(f"{library.name}-{prefix}.su"):
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            if len(parts) >= 2 and parts[1].strip().isdigit():
                total += int(parts[1])
    return total


def time_c(mpc: Any, ys: np.ndarray, ws: np.ndarray, directory: str | Path, *,
           prefix: str = "ofmpc", real: str = "double", repeats: int = 20,
           u0: Any = None, max_iter: int | None = None, cc: str | None = None) -> CTiming:
    """Build ``mpc``'s generated step with the harness and time it over ``(ys, ws)``.

    ``ys``, ``ws``: the measured outputs and references of each step, shape
    ``(steps, ny)`` (a recorded closed loop of the Python controller, say); the C
    controller starts at rest at ``u0`` (default zeros) before its first measurement.
    """
    from ._stepper import PATHS

    out = Path(directory)
    _, c_path = export_c(mpc, out, prefix, real, max_iter=max_iter)
    bench = out / f"{prefix}_bench.c"
    bench.write_text(BENCH.replace("@PU@", prefix.upper()).replace("@P@", prefix))
    lib_path = build_shared([c_path, bench], library_path(out, f"{prefix}_bench"), cc,
                            extra=("-fstack-usage",))
    lib = ctypes.CDLL(str(lib_path))
    ct = ctypes.c_double if real == "double" else ctypes.c_float
    dt = np.float64 if real == "double" else np.float32
    n, nu = ys.shape[0], mpc.nu
    y = np.ascontiguousarray(ys, dtype=dt)
    w = np.ascontiguousarray(ws, dtype=dt)
    u_start = np.zeros(nu, dtype=dt) if u0 is None else np.asarray(u0, dtype=dt)
    ns = np.zeros(n, dtype=np.int64)
    paths = np.zeros(n, dtype=np.int32)
    iters = np.zeros(n, dtype=np.int32)
    us = np.zeros((n, nu), dtype=dt)
    fn = getattr(lib, f"{prefix}_bench")
    fn.restype = ctypes.c_long
    ptr = ctypes.POINTER(ct)
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ptr, ptr, ptr, ctypes.POINTER(ctypes.c_long),
                   ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int), ptr]
    total = fn(n, repeats, y.ctypes.data_as(ptr), w.ctypes.data_as(ptr),
               u_start.ctypes.data_as(ptr), ns.ctypes.data_as(ctypes.POINTER(ctypes.c_long)),
               paths.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
               iters.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), us.ctypes.data_as(ptr))
    size = getattr(lib, f"{prefix}_state_size")
    size.restype = ctypes.c_ulong
    return CTiming(ns.astype(float), total / n, [PATHS[int(p)] for p in paths],
                   iters.astype(int), us.astype(float), stack_usage(lib_path, prefix), int(size()))
