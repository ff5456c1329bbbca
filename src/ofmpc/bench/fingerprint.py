"""The machine fingerprint stored with every benchmark result.

CPU model and cores, load, Python, numpy and its BLAS (as threadpoolctl sees the loaded
libraries, and as numpy was built), the versions of the solver packages, and the BLAS
threads the run was pinned to.  Absolute times are only comparable between runs with
the same fingerprint; ratios inside one run are the robust figures.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

#: Packages whose versions are recorded (installed or not).
PACKAGES = (
    "ofmpc",
    "numpy",
    "scipy",
    "control",
    "daqp",
    "osqp",
    "proxsuite",
    "clarabel",
    "qpsolvers",
    "threadpoolctl",
    "qpmpc",
    "cvxpy",
)


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def usable_cores() -> int:
    """The number of CPU cores this process may run on.

    Its CPU affinity set on Linux; elsewhere ``os.cpu_count()`` (1 when unknown).
    """
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def versions() -> dict[str, str | None]:
    """The installed version of each package of :data:`PACKAGES` (None when missing).

    ofmpc run from a source tree without installed metadata is recorded as
    ``"<__version__> (source)"``.
    """
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    if out["ofmpc"] is None:  # run from a source tree
        from .. import __version__

        out["ofmpc"] = f"{__version__} (source)"
    return out


def blas_info() -> dict[str, Any]:
    """Loaded BLAS/OpenMP libraries (threadpoolctl) and numpy's build configuration."""
    info: dict[str, Any] = {}
    try:
        from threadpoolctl import threadpool_info

        info["threadpools"] = [
            {
                k: d.get(k)
                for k in (
                    "user_api",
                    "internal_api",
                    "version",
                    "num_threads",
                    "threading_layer",
                    "architecture",
                    "prefix",
                )
            }
            for d in threadpool_info()
        ]
    except ImportError:
        info["threadpools"] = None
        info["note"] = "threadpoolctl not installed: BLAS threads not pinned"
    try:
        import numpy as np

        cfg = np.show_config(mode="dicts")
        deps = cfg.get("Build Dependencies", {}) if isinstance(cfg, dict) else {}
        info["numpy_build"] = {
            k: {f: v.get(f) for f in ("name", "version", "openblas configuration")}
            for k, v in deps.items()
            if isinstance(v, dict)
        }
    except (TypeError, ValueError, AttributeError):  # numpy < 1.25 has no mode="dicts"
        info["numpy_build"] = None
    return info


def git_commit() -> str | None:
    """The short git commit of the tree this module is in; None outside a git checkout.

    None too when git is missing or does not answer within 5 seconds.
    """
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def fingerprint(threads: int | None = None) -> dict[str, Any]:
    """Describe this machine and process; call it inside the thread limit of the run."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "usable_cores": usable_cores(),
        "loadavg": load,
        "platform": platform.platform(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "executable": sys.executable,
        "threads": threads,
        "blas": blas_info(),
        "versions": versions(),
        "git": git_commit(),
    }


def summary_line(fp: dict[str, Any]) -> str:
    """One line for the top of a table."""
    v = fp.get("versions", {})
    pools = fp.get("blas", {}).get("threadpools") or []
    blas = (
        ", ".join(
            f"{p.get('internal_api')} {p.get('version')} x{p.get('num_threads')}" for p in pools
        )
        or "BLAS unknown"
    )
    return (
        f"{fp.get('cpu')} ({fp.get('usable_cores')}/{fp.get('cores')} cores, load "
        f"{fp.get('loadavg')}), {fp.get('python')}, numpy {v.get('numpy')} [{blas}], "
        f"threads {fp.get('threads')}"
    )
