"""Peers: the same problem solved per step by other libraries, timed in the same run.

Peer implementations live outside the package, in ``benchmarks/peers/`` (see its
``__init__.py`` for the interface); :func:`load_peers` imports that folder as a package.
A peer row is timed like an ofmpc row (``perf_counter_ns`` around ``step``, GC off, after
a warm-up), in the first repeat only (peers are 10-1000 times slower); its first moves
are checked against the tight reference solution of ofmpc's QP at the same history
(rebuilt from the measured outputs and applied inputs), and its applied moves against
the limits.  A peer whose packages are missing, or that cannot
state a scenario's problem, is a skipped row with the reason.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ConfigurationError
from ..plants import as_plant
from ..predictor import Predictor
from ..problem import Problem
from .runner import (
    RowResult,
    RunConfig,
    Variant,
    _fail,
    limits_metrics,
    reference_move,
    reference_solver_for,
)
from .scenarios import Scenario

PACKAGE = "ofmpc_bench_peers"


def load_peers(folder: str | Path) -> list[Any]:
    """Every ``PEERS`` entry of the modules in ``folder`` (imported as one package)."""
    path = Path(folder)
    init = path / "__init__.py"
    if not init.is_file():
        raise ConfigurationError(f"--peers {folder}: no peer package there (no __init__.py)")
    if PACKAGE not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            PACKAGE, init, submodule_search_locations=[str(path)]
        )
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[PACKAGE] = module
        spec.loader.exec_module(module)
    peers: list[Any] = []
    for info in pkgutil.iter_modules([str(path)]):
        if info.name in ("common",) or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{PACKAGE}.{info.name}")
        peers += list(getattr(module, "PEERS", []))
    return peers


@dataclass
class PeerJob:
    """One peer on one scenario: a row of kind ``peer``."""

    peer: Any
    row: RowResult

    @property
    def key(self) -> str:
        """The row's key, ``scenario|peer:<name>|via=<label>``."""
        return self.row.key

    def run_once(self, cfg: RunConfig) -> None:
        """One timed run of the peer; an exception makes the row an error row.

        Does nothing when the row is already skipped or failed.
        """
        row = self.row
        if row.status != "ok":
            return
        try:
            _peer_run(self.peer, row, cfg)
        except Exception as exc:  # a peer that fails is a row with its error
            _fail(row, exc)

    def finish(self, cfg: RunConfig) -> dict[str, Any]:
        """The row as plain data (JSON-ready), as :func:`.summarize.finish` gives it."""
        from .summarize import finish

        return finish(self.row, cfg)


def peer_rows(peers: list[Any], scenarios: list[Scenario]) -> list[PeerJob]:
    """One job per peer on each constrained ``core`` scenario.

    A job whose peer lacks a required package, or cannot state the scenario's problem
    (``peer.supports``), starts as a skipped row with the reason.

    Parameters
    ----------
    peers
        The peer objects (:func:`load_peers`).
    scenarios
        The run's scenarios; the others are left out.

    Returns
    -------
    list of PeerJob
        The jobs, scenario by scenario.
    """
    jobs = []
    for sc in scenarios:
        if not sc.constrained or sc.group != "core":  # the peer targets: limits, core cases
            continue
        for peer in peers:
            row = RowResult(sc, Variant(f"peer:{peer.name}", (("via", peer.label),)), kind="peer")
            missing = [p for p in peer.requires if importlib.util.find_spec(p) is None]
            reason = f"not installed: {', '.join(missing)}" if missing else peer.supports(sc)
            if reason:
                row.status, row.reason = "skipped", reason
            jobs.append(PeerJob(peer, row))
    return jobs


def _loop(ctrl: Any, plant: Any, w, d_in, d_out, steps: int):
    import gc

    clock = time.perf_counter_ns
    ny = w.shape[1]
    ns = np.empty(steps, dtype=np.int64)
    ys, us = np.empty((steps, ny)), np.empty((steps, d_in.shape[1]))
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        for k in range(steps):
            y = plant.output() + d_out[k]
            t0 = clock()
            u = ctrl.step(y, w[k])
            ns[k] = clock() - t0
            plant.advance(u + d_in[k])
            ys[k], us[k] = y, u
    finally:
        if enabled:
            gc.enable()
    return ns, ys, us


def _peer_run(peer: Any, row: RowResult, cfg: RunConfig) -> None:
    sc = row.scenario
    steps = min(sc.steps if cfg.steps is None else cfg.steps, getattr(peer, "max_steps", 10**9))
    w, d_in, d_out = sc.signals(max(steps, cfg.warmup))
    zeros = np.zeros(sc.nu)
    plant = as_plant(sc.plant, sc.model.dt)
    warm = min(cfg.warmup, steps, getattr(peer, "max_warmup", 10**9))
    if warm:
        plant.reset(zeros)
        _loop(peer.build(sc), plant, w, d_in, d_out, warm)
    t0 = time.perf_counter_ns()
    ctrl = peer.build(sc)
    row.setup_ns.append(time.perf_counter_ns() - t0)
    plant.reset(zeros)
    ns, ys, us = _loop(ctrl, plant, w, d_in, d_out, steps)
    row.step_ns.append(ns)
    row.iae.append(np.abs(w[:steps] - ys).sum(axis=0) * sc.model.dt)
    pred = Predictor(sc.model, sc.N, sc.Nu)
    P = Problem(pred, sc.No, sc.Qy, sc.Qu, sc.limits)
    limits_metrics(row, P.limits, us, ys)
    if cfg.reference:
        row.deviation.append(_deviation(P, pred, w[:steps], ys, us))
        row.reference_solver = reference_solver_for(P)


def _deviation(P: Problem, pred: Predictor, w, ys, us) -> np.ndarray:
    """|du_peer - du_ref| per step, the history rebuilt from what the peer saw and did."""
    ref = reference_solver_for(P)
    h = pred.steady_history(np.zeros(pred.ny), np.zeros(pred.nu))
    dev = np.full(ys.shape[0], np.nan)
    for k in range(ys.shape[0]):
        hn = np.empty_like(h)
        pred.measure(h, hn, ys[k], primed=k > 0)
        u_prev = hn[pred.input_slice].copy()
        first = reference_move(P, pred, ref, hn, w[k])
        if first is not None:
            dev[k] = float(np.max(np.abs(us[k] - u_prev - first)))
        pred.push_input(hn, us[k])
        h = hn
    return dev
