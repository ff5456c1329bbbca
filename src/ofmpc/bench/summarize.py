"""A row's repeats summarised as plain data: timing statistics, quality, floors, ratios."""

from __future__ import annotations

from typing import Any

import numpy as np

from .runner import RowResult, RunConfig
from .stats import med, ratio, summary


def finish(row: RowResult, cfg: RunConfig) -> dict[str, Any]:
    """The row as plain data (JSON-ready)."""
    sc, v = row.scenario, row.variant
    out: dict[str, Any] = {
        "key": row.key,
        "kind": row.kind,
        "scenario": sc.name,
        "backend": v.backend,
        "settings": dict(v.settings),
        "settings_label": v.label,
        "status": row.status,
    }
    if row.status == "skipped":
        out["reason"] = row.reason
        return out
    if row.status == "error":
        out["error"], out["traceback"] = row.error, row.trace
    if not row.step_ns:
        return out
    out.update(_timing(row))
    out.update(_quality(row))
    out["floor"] = _floors(row, out)
    if cfg.samples:
        out["samples"] = {"step_ns": np.concatenate(row.step_ns).tolist()}
        if row.solve_s:
            solve_ns = np.round(np.concatenate(row.solve_s) * 1e9).astype(np.int64)
            out["samples"]["solve_ns"] = solve_ns.tolist()
        if row.paths:  # which samples are QP steps (the qp_step_us statistics)
            out["samples"]["qp_step"] = _solver_steps(np.concatenate(row.paths)).tolist()
    return out


def _timing(row: RowResult) -> dict[str, Any]:
    step_us = np.concatenate(row.step_ns) / 1e3
    out: dict[str, Any] = {
        "repeats": len(row.step_ns),
        "steps": int(row.step_ns[0].size),
        "setup_ms": summary(np.array(row.setup_ns), 1e-6),
        "step_us": summary(step_us),
        "repeat_median_us": [float(np.median(s) / 1e3) for s in row.step_ns],
    }
    if row.paths:  # ofmpc rows: what the controller reported per step
        out.update(_paths(row, step_us))
    return out


def _paths(row: RowResult, step_us: np.ndarray) -> dict[str, Any]:
    solve_us = np.concatenate(row.solve_s) * 1e6
    paths = np.concatenate(row.paths)
    solver = _solver_steps(paths)
    iters = np.concatenate(row.iterations)[solver]
    names, counts = np.unique(paths, return_counts=True)
    return {
        "qp_backend": row.qp_backend,
        "backend_setup_ms": float(np.nanmedian(row.backend_setup_s) * 1e3),
        "solve_us": summary(solve_us),
        "qp_step_us": summary(step_us[solver]),
        "qp_solve_us": summary(solve_us[solver]),
        "fast_step_us": summary(step_us[np.isin(paths, ("fast", "unconstrained"))]),
        "iterations": {"median": float(np.median(iters)),
                       "p99": float(np.percentile(iters, 99.0)), "max": int(iters.max())}
        if iters.size
        else None,
        "paths": {str(n): float(c) / paths.size for n, c in zip(names, counts, strict=True)},
        "solver_share": float(solver.mean()),
        "nonoptimal_steps": int(np.sum(np.concatenate(row.statuses) != "optimal")),
    }


def _solver_steps(paths: np.ndarray) -> np.ndarray:
    """Which steps called the QP solver (paths ``qp`` and ``fallback``)."""
    return np.isin(paths, ("qp", "fallback"))


def _quality(row: RowResult) -> dict[str, Any]:
    out: dict[str, Any] = {"violation": row.violation, "y_excess": row.y_excess}
    iae = np.mean(np.stack(row.iae), axis=0)
    out["iae"] = float(iae.sum())
    out["iae_channels"] = iae.tolist()
    if row.deviation:
        dev = np.concatenate(row.deviation)
        good = dev[np.isfinite(dev)]
        out["deviation"] = {
            "reference": row.reference_solver,
            "max": float(good.max()) if good.size else None,
            "median": float(np.median(good)) if good.size else None,
            "checked": int(good.size),
            "steps": int(dev.size),
        }
    return out


def _floors(row: RowResult, timing: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"native": row.native}
    if row.gain_ns:
        out["gain_us"] = summary(np.concatenate(row.gain_ns) / 1e3)
        out["gain_shape"] = row.gain_shape
    if row.bare:
        ns = np.concatenate([b["ns"] for b in row.bare])
        ok = np.concatenate([b["ok"] for b in row.bare])
        it = np.concatenate([b["iterations"] for b in row.bare])
        out["bare_us"] = summary(ns / 1e3)
        out["bare_ok_share"] = float(ok.mean())
        out["bare_iterations_median"] = float(np.median(it))
        out["bare_settings"] = {k: _jsonable(v) for k, v in row.bare[0]["settings"].items()}
    if row.bare_error:
        out["bare_error"] = row.bare_error
    out["step_per_gain"] = ratio(med(timing.get("step_us")), med(out.get("gain_us")))
    out["qp_step_per_bare"] = ratio(med(timing.get("qp_step_us")), med(out.get("bare_us")))
    out["qp_step_p99_per_bare_p99"] = ratio((timing.get("qp_step_us") or {}).get("p99"),
                                            (out.get("bare_us") or {}).get("p99"))
    out["qp_solve_per_bare"] = ratio(med(timing.get("qp_solve_us")), med(out.get("bare_us")))
    return out


def _jsonable(v: Any) -> Any:
    return v if isinstance(v, (bool, int, float, str, type(None))) else repr(v)
