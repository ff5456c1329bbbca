"""Closed loop: controller + plant + reference + disturbances -> :class:`Trajectory`."""

from __future__ import annotations

import warnings
from typing import Any

import control
import numpy as np

from ._validation import as_float_array, finite, from_control_hint, positive_int
from .exceptions import ConfigurationError, DimensionError
from .limits import Limits
from .models import ARXModel
from .plants import as_plant
from .signals import ShortSignalWarning, Signal, as_signal
from .trajectory import Trajectory


def simulate(
    controller: Any,
    plant: Any,
    steps: int,
    reference: Any = 0.0,
    *,
    input_disturbance: Any = None,
    output_disturbance: Any = None,
    measured_disturbance: Any = None,
    disturbance_inputs: Any = None,
    disturbance_preview: bool = False,
    noise: Any = None,
    seed: int | None = None,
    u0: Any = None,
    preview: bool = False,
    reset: bool = True,
    hold_last: bool | None = None,
) -> Trajectory:
    """Run ``controller`` against ``plant`` for ``steps`` samples.

    At each sample ``k`` the plant's output (plus the output disturbance and the noise)
    goes to ``controller.step(y_k, w_k)``; the returned ``u_k`` (plus the input
    disturbance) is held over ``[t_k, t_{k+1})``.

    Parameters
    ----------
    controller
        An :class:`~ofmpc.MPC` (anything with ``step(y, w)``, ``ny``, ``nu``, ``N`` and a
        ``model.dt``).
    plant
        An :class:`~ofmpc.ARXModel` (a different one than the controller's model gives
        model mismatch), a python-control ``StateSpace``/``TransferFunction`` (a continuous
        one is simulated exactly between samples, by zero-order hold), or a
        :class:`~ofmpc.plants.Plant`.  A discrete plant must have the controller's
        sampling period.
    steps
        Number of samples.
    reference, input_disturbance, output_disturbance
        Signals of time (see :mod:`ofmpc.signals`), constants or per-sample arrays.  The
        input disturbance adds to the plant input, the output disturbance to its output.
        An array of samples should cover the run (at least ``steps`` rows); see
        ``hold_last`` for a shorter one.  Both are *unmeasured*: the controller is not
        told of them.
    measured_disturbance
        A signal of time (as above) of ``nd`` channels: the plant's inputs beyond the
        controller's ``nu`` (a python-control plant with ``nu + nd`` inputs, or an
        :class:`~ofmpc.ARXModel` with ``Bv``).  It drives those inputs and, when the
        controller's model has measured disturbances, goes to ``step(y, w, v=v_k)`` too
        (feedforward); a controller without them (``model.without_disturbances()``) runs
        on feedback alone.
    disturbance_inputs
        Which inputs of the plant are the measured disturbances (0-based indices;
        default: the last ``nd``); the others take ``u`` in order.
    disturbance_preview
        Give the controller the preview ``v_{k+1} .. v_{k+N}`` of the measured
        disturbance as well (``step(..., v_preview=...)``).
    noise
        Standard deviation (``>= 0``) of white measurement noise, scalar or per output;
        ``None``: none.
    seed
        Seed of the noise generator.
    u0
        Initial input (scalar or per input); plant and controller start at rest at
        ``u0`` (zeros by default).
    preview
        Give the controller the reference preview ``w_{k+1} .. w_{k+N}`` instead of
        ``w_k``.  Near the end of the run the preview reaches past the last step; an
        array reference holds its last sample there.
    reset
        Reset the controller first (bumpless start at the first measurement).
    hold_last
        What to do with a signal array shorter than the run: ``True`` holds its last
        sample to the end; ``False`` refuses it (:class:`~ofmpc.ConfigurationError`);
        ``None`` (default) holds it and warns (:class:`~ofmpc.signals.ShortSignalWarning`),
        since a short array is more often a mistake (a wrong ``steps`` or ``dt``) than an
        intent.  Say which you mean to silence the warning.

    Returns
    -------
    Trajectory
        The record, with the channel names and time unit of the controller's model and
        the controller's limits (for figures).

    Raises
    ------
    ConfigurationError
        The controller is not one, the plant's sampling period differs from the
        controller's, ``noise`` is negative, or (with ``hold_last=False``) a signal array
        is shorter than the run.
    DimensionError
        Plant, signals, ``noise`` or ``u0`` have the wrong number of channels.

    Examples
    --------
    >>> import control, ofmpc
    >>> model = ofmpc.ARXModel.from_control(control.tf([1], [1, 2, 1]), dt=0.1)
    >>> traj = ofmpc.simulate(ofmpc.MPC(model, N=10, Qu=0.1), model, 200, reference=1.0)
    >>> bool(abs(traj.e[-1, 0]) < 1e-6)
    True
    """
    _check_controller(controller)
    steps = positive_int(steps, "steps")
    if hold_last is not None and not isinstance(hold_last, bool):
        raise ConfigurationError(f"hold_last: expected True, False or None, found {hold_last!r}")
    dt = float(getattr(controller, "dt", None) or controller.model.dt)  # AdaptiveMPC has dt
    ny, nu = controller.ny, controller.nu
    model = getattr(controller, "model", None)
    unit = str(getattr(model, "time_unit", "s"))
    _check_plant_dt(plant, dt, unit)
    sim_plant = as_plant(plant, dt)
    manip, which, nd_ctrl = _plant_inputs(controller, sim_plant, measured_disturbance,
                                          disturbance_inputs)
    v_sig = None if not which else _signal(
        0.0 if measured_disturbance is None else measured_disturbance, dt,
        "measured_disturbance", len(which), steps, hold_last)
    ref = _signal(reference, dt, "reference", ny, steps, hold_last)
    d_in = _signal(input_disturbance, dt, "input_disturbance", nu, steps, hold_last)
    d_out = _signal(output_disturbance, dt, "output_disturbance", ny, steps, hold_last)
    sigma = _noise(noise, ny)
    u_init = np.zeros(nu) if u0 is None else _channels(u0, nu, "u0")
    rng = np.random.default_rng(seed)
    u_plant = np.zeros(sim_plant.nu)
    u_plant[manip] = u_init
    if v_sig is not None:  # at rest with the disturbance's first value
        u_plant[which] = np.broadcast_to(v_sig(0.0), (len(which),))
    sim_plant.reset(u_plant)
    if reset:
        controller.reset(u=u_init)
    t = np.arange(steps) * dt
    out = {
        name: np.zeros((steps, size))
        for name, size in (
            ("y", ny),
            ("y_true", ny),
            ("u", nu),
            ("du", nu),
            ("w", ny),
            ("input_disturbance", nu),
            ("output_disturbance", ny),
            ("measured_disturbance", len(which)),
        )
    }
    status = np.empty(steps, dtype=object)
    path = np.empty(steps, dtype=object)
    solve_time, step_time, cost = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    u_prev = u_init
    N = controller.N
    for k in range(steps):
        tk = t[k]
        dk_out = np.broadcast_to(d_out(tk), (ny,))
        y_true = sim_plant.output() + dk_out
        y_meas = y_true if sigma is None else y_true + sigma * rng.standard_normal(ny)
        w_now = np.broadcast_to(ref(tk), (ny,))
        if preview:
            w = np.vstack([np.broadcast_to(ref(tk + j * dt), (ny,)) for j in range(1, N + 1)])
        else:
            w = w_now
        extra: dict[str, Any] = {}
        if v_sig is not None:
            vk = np.broadcast_to(v_sig(tk), (len(which),))
            u_plant[which] = out["measured_disturbance"][k] = vk
            if nd_ctrl:
                extra["v"] = vk
                if disturbance_preview:
                    extra["v_preview"] = np.vstack([
                        np.broadcast_to(v_sig(tk + j * dt), (len(which),))
                        for j in range(1, N + 1)])
        u = controller.step(y_meas, w, **extra)
        dk_in = np.broadcast_to(d_in(tk), (nu,))
        u_plant[manip] = u + dk_in
        sim_plant.advance(u_plant)
        info = controller.last
        out["y"][k], out["y_true"][k], out["u"][k] = y_meas, y_true, u
        out["du"][k], out["w"][k] = u - u_prev, w_now
        out["input_disturbance"][k], out["output_disturbance"][k] = dk_in, dk_out
        status[k] = info.status.value if info is not None else ""
        path[k] = info.path if info is not None else ""
        solve_time[k] = info.solve_time if info is not None else np.nan
        step_time[k] = info.step_time if info is not None else np.nan
        cost[k] = info.cost if info is not None else np.nan
        u_prev = u
    return Trajectory(
        t=t,
        status=status.astype(str),
        path=path.astype(str),
        solve_time=solve_time,
        step_time=step_time,
        cost=cost,
        input_names=_names(model, "input_names", nu),
        output_names=_names(model, "output_names", ny),
        time_unit=unit,
        limits=_limits(controller),
        **out,
    )


def _plant_inputs(controller: Any, plant: Any, measured: Any,
                  which: Any) -> tuple[list[int], list[int], int]:
    """``(manipulated, disturbance, nd)``: the plant's inputs for ``u`` and for ``v``.

    ``nd`` is the number of measured disturbances the controller's model takes (0: none,
    the controller is not given ``v``).
    """
    from .disturbance import disturbance_columns

    ny, nu = controller.ny, controller.nu
    nd = getattr(controller, "nd", None)  # AdaptiveMPC says; an MPC's predictor does
    if nd is None:
        nd = getattr(getattr(controller, "predictor", None), "nd", 0)
    nd = int(nd or 0)
    extra = plant.nu - nu
    if plant.ny != ny or extra < 0 or (extra and measured is None and which is None):
        more = (f"; give measured_disturbance= for the plant's {extra} other inputs"
                if plant.ny == ny and extra > 0 else "")
        raise DimensionError(
            f"plant: expected {ny} outputs and {nu} inputs as the controller, found "
            f"{plant.ny} and {plant.nu}{more}"
        )
    if not extra:
        if measured is not None or which is not None:
            raise DimensionError(
                f"measured_disturbance: the plant has {plant.nu} inputs, all taken by the "
                f"controller's u; a plant with a measured disturbance has nu + nd inputs "
                f"(an ARXModel with Bv, or a system with the disturbance as an input)"
            )
        return list(range(nu)), [], 0
    dist = (list(range(nu, plant.nu)) if which is None
            else disturbance_columns(which, plant.nu))
    if len(dist) != extra:
        raise DimensionError(
            f"disturbance_inputs: expected {extra} indices (the plant's {plant.nu} inputs "
            f"less the controller's {nu}), found {which!r}"
        )
    if nd and nd != extra:
        raise DimensionError(
            f"measured_disturbance: the controller's model takes {nd} measured "
            f"disturbances, the plant {extra}"
        )
    return [j for j in range(plant.nu) if j not in dist], dist, nd


def _check_controller(controller: Any) -> None:
    """A clear error for a plant or a model given where the controller belongs."""
    if callable(getattr(controller, "step", None)) and hasattr(controller, "last"):
        return
    found = type(controller).__name__
    hint = ""
    if isinstance(controller, control.LTI):
        hint = (
            f"; the first argument is the controller, built on a model: "
            f"{from_control_hint(controller)}, then "
            "simulate(ofmpc.MPC(model, N=...), plant, steps)"
        )
    elif isinstance(controller, ARXModel) or hasattr(controller, "advance"):
        hint = (
            "; the first argument is the controller, the second the plant: "
            "simulate(ofmpc.MPC(model, N=...), plant, steps)"
        )
    raise ConfigurationError(
        f"controller: expected an ofmpc.MPC (or any object with step(y, w) and last), "
        f"found {found}{hint}"
    )


def _check_plant_dt(plant: Any, dt: float, unit: str) -> None:
    """Refuse a sampled plant whose period is not the controller's, saying what to do."""
    if isinstance(plant, control.LTI):
        if not control.isdtime(plant, strict=True) or plant.dt is True:
            return  # continuous (discretised at dt) or unspecified period (taken as dt)
        plant_dt = float(plant.dt)
    elif isinstance(getattr(plant, "dt", None), (int, float, np.floating)):
        plant_dt = float(plant.dt)
    else:
        return  # as_plant gives its own error
    if np.isclose(plant_dt, dt, rtol=1e-9, atol=0.0):
        return
    raise ConfigurationError(
        f"plant: sampled every {plant_dt:g} {unit}, the controller every {dt:g} {unit}; "
        f"simulate runs both on the controller's period. Give the plant as a continuous-time "
        f"system (simulate discretises it exactly at {dt:g} {unit}), or build the "
        f"controller's model at the plant's period (e.g. "
        f"ARXModel.from_control(sys, dt={plant_dt:g}))"
    )


def _signal(
    value: Any, dt: float, name: str, size: int, steps: int, hold_last: bool | None
) -> Signal:
    sig = as_signal(value, dt, name, size=size)
    if sig.length is not None and sig.length < steps and hold_last is not True:
        what = (
            f"{name}: an array of {sig.length} samples for a run of {steps} steps; give at "
            f"least {steps} samples (row k is the value at t = k dt), or hold_last=True to "
            f"hold the last sample to the end of the run"
        )
        if hold_last is False:
            raise ConfigurationError(what)
        warnings.warn(f"{what} (held now)", ShortSignalWarning, stacklevel=3)
    try:
        first = sig(0.0)
    except Exception as exc:  # a user's callable: say which argument failed
        raise ConfigurationError(f"{name}: evaluating the signal at t = 0 failed: {exc}") from exc
    if first.ndim != 1 or first.size not in (1, size):
        expected = "one value per sample" if size == 1 else f"1 or {size} values per sample"
        raise DimensionError(
            f"{name}: expected {expected} (the controller's channels), found shape "
            f"{first.shape}"
        )
    return sig


def _channels(value: Any, size: int, name: str) -> np.ndarray:
    arr = finite(as_float_array(value, name), name)
    if arr.ndim == 0 or arr.shape == (1,):
        return np.full(size, float(arr.reshape(-1)[0]))
    if arr.shape != (size,):
        raise DimensionError(f"{name}: expected a scalar or shape ({size},), found {arr.shape}")
    return arr


def _noise(noise: Any, ny: int) -> np.ndarray | None:
    if noise is None:
        return None
    sigma = _channels(noise, ny, "noise")
    if np.any(sigma < 0):
        raise ConfigurationError(
            f"noise: expected a standard deviation >= 0 (scalar or one per output), found "
            f"{noise!r}"
        )
    return None if not np.any(sigma) else sigma


def _names(model: Any, attr: str, size: int) -> tuple[str, ...]:
    names = tuple(getattr(model, attr, None) or ())
    return names if len(names) == size else ()


def _limits(controller: Any) -> Limits | None:
    lim = getattr(controller, "limits", None)
    if lim is None:
        lim = getattr(getattr(controller, "mpc", None), "limits", None)  # AdaptiveMPC
    return lim if isinstance(lim, Limits) else None
