"""Hypothesis strategies for offset-free MPC set-ups that are valid by construction.

Models are stable with a margin and have a well-conditioned, full-rank steady-state
gain; tunings stabilise their model; limit sets contain the start and the steady state
they must allow; mismatched plants keep the closed loop stable for the tuning drawn (the
closed-loop eigenvalues of the unconstrained law are computed, not hoped for).  Draws
are small (orders <= 4, two outputs, one spare input, horizons <= 12) so that a property
runs its examples in seconds, and they shrink towards simple cases (zero poles, no
coupling, nominal plant, no delay).

Every strategy here needs ``hypothesis`` (the ``test`` extra).
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

import numpy as np
from hypothesis import assume, note
from hypothesis import strategies as st

from ..controller import MPC
from ..limits import Limits
from ..models import ARXModel
from ._cases import Horizons, Scenario, Tuning, Weights
from ._disturbed import measured_steps, output_effects
from ._model_strategies import (
    _array,
    _floats,
    arx_models,
    continuous_systems,
    dead_time,
    fractional_delays,
    input_sequences,
    measured_disturbance_models,
    noise_filters,
    settling_horizon,
)
from .analysis import closed_loop_radius, steady_state_input

# the model strategies are documented here, where users import them from
for _public in (arx_models, continuous_systems, dead_time, fractional_delays, input_sequences,
                measured_disturbance_models, noise_filters, settling_horizon):
    _public.__module__ = __name__

__all__ = [
    "Horizons",
    "Scenario",
    "Tuning",
    "Weights",
    "arx_models",
    "blocked_horizons",
    "continuous_systems",
    "dead_time",
    "disturbances",
    "fractional_delays",
    "horizons",
    "input_sequences",
    "limit_sets",
    "measured_disturbance_models",
    "measured_steps",
    "mismatched_plants",
    "noise_filters",
    "references",
    "scenarios",
    "settling_horizon",
    "tunings",
    "weights",
]

LIMIT_KINDS = frozenset({"du", "u", "y"})


@st.composite
def horizons(
    draw: Any,
    model: ARXModel | None = None,
    *,
    max_N: int = 12,
    max_Nu: int | None = None,
    max_No: int = 2,
    min_N: int = 2,
) -> Horizons:
    """``(N, Nu, No)`` valid together: ``1 <= Nu <= N``, ``0 <= No < N``, ``N >= min_N``.

    With a model, the weighted outputs ``k+No+1 .. k+N`` include at least two the plan can
    move (``N - No >= dead time + 2``).
    """
    lead = 2 + (dead_time(model) if model is not None else 0)
    N = draw(st.integers(max(lead, min_N), max(lead, min_N, max_N)))
    Nu = draw(st.integers(1, N if max_Nu is None else max(1, min(N, max_Nu))))
    No = draw(st.integers(0, min(max_No, N - lead)))
    return Horizons(N, Nu, No)


@st.composite
def blocked_horizons(
    draw: Any,
    model: ARXModel | None = None,
    *,
    max_N: int = 12,
    max_blocks: int | None = 4,
    max_No: int = 2,
    min_N: int = 2,
) -> Horizons:
    """:func:`horizons` with move blocking: ``Nu`` a tuple of block lengths.

    ``B`` blocks (``2 <= B <= max(2, max_blocks)``, at most ``N``) of positive lengths
    summing to at most ``N`` (a shorter sum is extended to ``N`` by the controller, as
    MATLAB's).  Lengths that would be an integer ``Nu`` (ones, then the rest) are given
    the rest to the first block instead, so that every draw with ``N > B`` blocks moves.
    """
    h = draw(horizons(model, max_N=max_N, max_Nu=max_blocks, max_No=max_No, min_N=min_N))
    B = min(h.N, max(2, h.Nu))
    total = draw(st.integers(B, h.N))
    cuts = draw(st.lists(st.integers(1, total - 1), min_size=B - 1, max_size=B - 1, unique=True))
    edges = [0, *sorted(cuts), total]
    lengths = [b - a for a, b in zip(edges[:-1], edges[1:], strict=True)]
    if max(lengths[:-1]) == 1:  # ones, the last extended to N: an integer Nu
        lengths = [1 + h.N - B] + [1] * (B - 1)
    return Horizons(h.N, tuple(lengths), h.No)


@st.composite
def weights(draw: Any, ny: int, nu: int, *, per_channel: bool = True) -> Weights:
    """``Qy`` in ``[0.5, 2]`` and ``Qu`` in ``[0.05, 2]``, scalars or per-channel vectors.

    They are (least-squares factors, as the controller takes them).
    """

    def one(size: int, lo: float, hi: float) -> st.SearchStrategy[Any]:
        scalar = _floats(lo, hi)
        return st.one_of(scalar, _array((size,), lo, hi)) if per_channel else scalar

    return Weights(Qy=draw(one(ny, 0.5, 2.0)), Qu=draw(one(nu, 0.05, 2.0)))


@st.composite
def tunings(
    draw: Any,
    model: ARXModel,
    *,
    form: str = "incremental",
    max_N: int = 12,
    max_Nu: int | None = 4,
    max_No: int = 2,
    max_radius: float = 0.9,
    settle: float | None = None,
    blocked: bool = False,
) -> Tuning:
    """Horizons and weights whose unconstrained closed loop with ``model`` is stable.

    Its spectral radius is ``<= max_radius`` (input-null-space directions aside, see
    :func:`~ofmpc.testing.analysis.closed_loop_radius`).  A drawn ``Qu`` that does not
    stabilise is raised (x4, three times) before the draw is rejected.  With ``settle``,
    ``N`` is at least :func:`settling_horizon` ``(model, settle)`` (``max_N`` grows to it):
    what offset-free tracking *with active limits* needs.  ``blocked`` draws move
    blocking (:func:`blocked_horizons`).
    """
    min_N = 2 if settle is None else settling_horizon(model, settle)
    max_N = max(max_N, min_N)
    if blocked:
        h = draw(blocked_horizons(model, max_N=max_N, max_blocks=max_Nu, max_No=max_No,
                                  min_N=min_N))
    else:
        h = draw(horizons(model, max_N=max_N, max_Nu=max_Nu, max_No=max_No, min_N=min_N))
    w = draw(weights(model.ny, model.nu))
    for attempt in range(4):
        Qu = w.Qu * 4.0**attempt
        tuning = Tuning(h.N, h.Nu, h.No, w.Qy, Qu, form)
        rho = closed_loop_radius(tuning.mpc(model), model)
        if rho <= max_radius:
            note(f"nominal closed-loop radius {rho:.4f}")
            return tuning
    assume(False)
    raise AssertionError("unreachable")  # pragma: no cover


@st.composite
def mismatched_plants(
    draw: Any,
    mpc: MPC,
    *,
    max_gain_error: float = 0.2,
    max_pole_shift: float = 0.05,
    max_radius: float = 0.9,
    plant_margin: float = 0.02,
) -> ARXModel:
    """Plants that differ from ``mpc.model`` in gain and poles yet stay in its reach.

    The plant's inputs pass through ``I + E`` (``||E||_2 <= max_gain_error``: actuator gain
    and cross-coupling errors) and all its poles are scaled by ``1 + p``
    (``|p| <= max_pole_shift``, the plant staying stable by ``plant_margin``).  When the
    closed loop of the unconstrained law with that plant has a spectral radius above
    ``max_radius`` the perturbation is halved (four times, then the nominal model, which
    the tuning must stabilise).  A model with measured disturbances gives a plant with
    ``Bv (1 + e_v)`` (``|e_v| <= max_gain_error``, one scalar: a feedforward gain error).
    """
    model, nu = mpc.model, mpc.nu
    direction = draw(_array((nu, nu), -1.0, 1.0))
    size = draw(_floats(0.0, max_gain_error))
    nrm = float(np.linalg.norm(direction, 2))
    E = size * direction / nrm if nrm > 0 else np.zeros((nu, nu))
    p = draw(_floats(-max_pole_shift, max_pole_shift))
    biggest = float(np.max(np.abs(model.poles()), initial=0.0))
    if biggest > 0:
        p = min(p, (1.0 - plant_margin) / biggest - 1.0)
    lags = np.arange(1, model.n + 1)[:, None, None]
    e_v = draw(_floats(-max_gain_error, max_gain_error)) if model.nd else 0.0
    for t in (1.0, 0.5, 0.25, 0.125, 0.0625, 0.0):
        rho = 1.0 + t * p
        bv = {"Bv": model.Bv * (1.0 + t * e_v)} if model.nd else {}
        plant = ARXModel(A=model.A * rho**lags, B=model.B @ (np.eye(nu) + t * E), dt=model.dt,
                         **bv)
        radius = closed_loop_radius(mpc, plant)
        if radius <= max_radius:
            note(f"plant: ||E|| = {t * size:.4f}, pole scale {rho:.4f}, closed loop {radius:.4f}")
            return plant
    assume(False)
    raise AssertionError("unreachable")  # pragma: no cover


# -- signals --------------------------------------------------------------------------------
@st.composite
def _piecewise(
    draw: Any, size: int, steps: int | None, max_abs: float, max_changes: int, start_zero: bool
) -> np.ndarray:
    level = _array((size,), -max_abs, max_abs)
    if steps is None:
        return draw(level)
    changes = draw(st.integers(0 if not start_zero else 1, max(max_changes, int(start_zero))))
    times = sorted(
        draw(st.lists(st.integers(1, max(1, steps // 2)), min_size=changes, max_size=changes))
    )
    out = np.zeros((steps, size)) if start_zero else np.tile(draw(level), (steps, 1))
    for t0 in times:
        out[t0:] = draw(level)
    return out


def references(
    ny: int, steps: int | None = None, *, max_abs: float = 1.0, max_changes: int = 2
) -> st.SearchStrategy[np.ndarray]:
    """A constant reference ``(ny,)``, or with ``steps`` a piecewise-constant one.

    The latter has shape ``(steps, ny)`` (per-sample values, as :func:`ofmpc.simulate` takes
    them) and its last change is in the first half of the run.
    """
    return _piecewise(ny, steps, max_abs, max_changes, start_zero=False)


def disturbances(
    size: int, steps: int | None = None, *, max_abs: float = 0.3, max_changes: int = 1
) -> st.SearchStrategy[np.ndarray]:
    """A constant disturbance ``(size,)``, or with ``steps`` steps from zero.

    The steps (shape ``(steps, size)``) fall in the first half of the run.
    """
    return _piecewise(size, steps, max_abs, max_changes, start_zero=True)


def _final(signal: np.ndarray | None, size: int) -> np.ndarray:
    if signal is None:
        return np.zeros(size)
    return np.asarray(signal, dtype=float).reshape(-1, size)[-1]


def _levels(signal: np.ndarray | None, size: int) -> np.ndarray:
    if signal is None:
        return np.zeros((1, size))
    return np.unique(np.asarray(signal, dtype=float).reshape(-1, size), axis=0)


# -- limits ---------------------------------------------------------------------------------
@st.composite
def limit_sets(
    draw: Any,
    nu: int,
    ny: int,
    *,
    kinds: Collection[str] = ("du", "u"),
    u_inside: Any = None,
    y_inside: Any = None,
    partial: bool = True,
) -> Limits:
    """:class:`~ofmpc.Limits` feasible by construction.

    ``du_min < 0 < du_max`` (holding the input is always allowed); the amplitude range
    contains 0 (the start) and every row of ``u_inside`` (e.g. the steady-state inputs the
    run needs) with a margin; the soft output range contains 0 and every row of
    ``y_inside`` (references, initial outputs).  ``kinds`` picks which of ``"du"``, ``"u"``,
    ``"y"`` are limited; with ``partial`` some channels may be left unlimited.
    """
    unknown = set(kinds) - LIMIT_KINDS
    if unknown:
        raise ValueError(f"limit_sets: unknown kinds {sorted(unknown)}; use {sorted(LIMIT_KINDS)}")
    inf = np.inf

    def on(size: int) -> np.ndarray:
        if not partial:
            return np.ones(size, dtype=bool)
        free = np.array(draw(st.lists(st.booleans(), min_size=size, max_size=size)))
        limited = ~free  # shrinks towards every channel limited
        limited[0] |= not np.any(limited)
        return limited

    def around(points: np.ndarray, size: int, lo_m: float, hi_m: float):
        pts = np.vstack([np.zeros((1, size)), points.reshape(-1, size)])
        lo = pts.min(axis=0) - draw(_array((size,), lo_m, hi_m))
        hi = pts.max(axis=0) + draw(_array((size,), lo_m, hi_m))
        return lo, hi

    kw: dict[str, Any] = {}
    if "du" in kinds:
        mask = on(nu)
        kw["du_min"] = np.where(mask, -draw(_array((nu,), 0.05, 1.0)), -inf)
        kw["du_max"] = np.where(mask, draw(_array((nu,), 0.05, 1.0)), inf)
    if "u" in kinds:
        mask = on(nu)
        pts = np.zeros((0, nu)) if u_inside is None else np.asarray(u_inside, dtype=float)
        lo, hi = around(pts, nu, 0.05, 1.0)
        kw["u_min"], kw["u_max"] = np.where(mask, lo, -inf), np.where(mask, hi, inf)
    if "y" in kinds:
        mask = on(ny)
        pts = np.zeros((0, ny)) if y_inside is None else np.asarray(y_inside, dtype=float)
        lo, hi = around(pts, ny, 0.05, 0.5)
        kw["y_min"], kw["y_max"] = np.where(mask, lo, -inf), np.where(mask, hi, inf)
    return Limits(**kw)


# -- whole closed loops ----------------------------------------------------------------------
@st.composite
def scenarios(
    draw: Any,
    *,
    steps: int = 80,
    ny: int | None = None,
    nu: int | None = None,
    max_order: int = 3,
    max_delay: int = 0,
    form: str = "incremental",
    mismatch: bool = True,
    disturbed: bool = True,
    limits: Collection[str] = (),
    max_radius: float = 0.9,
    constant_signals: bool = False,
    settle: float | None = None,
    noise_filter: bool = False,
    blocked: bool = False,
    measured_disturbances: bool = False,
) -> Scenario:
    """Closed-loop set-ups: model, tuning, plant, reference, disturbances and limits.

    A stabilising tuning, a (mismatched) plant, reference and disturbances, and limits of the
    given ``kinds`` that allow every steady state the run passes through (and the start).
    ``settle`` is passed to :func:`tunings`. ``constant_signals`` draws constants instead of
    piecewise-constant signals; ``noise_filter`` gives the model a noise filter ``T``;
    ``blocked`` draws move blocking (:func:`blocked_horizons`).  ``disturbed`` is about
    the *unmeasured* disturbances; ``measured_disturbances`` draws a model with ``Bv``
    (:func:`measured_disturbance_models`, one or two), a plant with the same disturbance
    inputs and a measured disturbance that steps during the run (:func:`measured_steps`,
    in ``Scenario.measured_disturbance``: fed to the plant and to ``step(..., v=)``).
    """
    kw: dict[str, Any] = dict(ny=ny, nu=nu, max_order=max_order, max_delay=max_delay,
                              noise_filter=noise_filter)
    model = draw(measured_disturbance_models(**kw) if measured_disturbances else arx_models(**kw))
    tuning = draw(tunings(model, form=form, max_radius=max_radius, settle=settle,
                          blocked=blocked))
    plant = draw(mismatched_plants(tuning.mpc(model), max_radius=max_radius)) if mismatch else model
    sig_steps = None if constant_signals else steps
    ref = draw(references(model.ny, sig_steps))
    d_in = draw(disturbances(model.nu, sig_steps)) if disturbed else None
    d_out = draw(disturbances(model.ny, sig_steps)) if disturbed else None
    v = draw(measured_steps(model.nd, steps)) if measured_disturbances else None
    lim = None
    if limits:
        # every (reference, disturbance) combination the run can rest at, for the plant
        u_need = [
            steady_state_input(plant, w, a, b + c)
            for w in _levels(ref, model.ny)
            for a in _levels(d_in, model.nu)
            for b in _levels(d_out, model.ny)
            for c in output_effects(plant, v)
        ]
        y_need = np.vstack([_levels(ref, model.ny), _levels(d_out, model.ny)])
        lim = draw(
            limit_sets(model.nu, model.ny, kinds=limits, u_inside=np.array(u_need), y_inside=y_need)
        )
    return Scenario(model, tuning, plant, steps, ref, d_in, d_out, lim, measured_disturbance=v)
