"""The Python side of a compiled controller: ``step(y, w)`` over ctypes."""

from __future__ import annotations

import ctypes
import reprlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import as_float_array
from ..disturbance import measured_disturbance
from ..exceptions import ConfigurationError, MeasurementError, OFMPCError
from ..solvers import Status

#: C status codes -> :class:`~ofmpc.Status` (``-1``, a rejected input, raises instead)
STATUSES = {0: Status.OPTIMAL, 1: Status.INACCURATE, 2: Status.INFEASIBLE,
            3: Status.ITERATION_LIMIT, 4: Status.TIME_LIMIT, 5: Status.ERROR}
#: C path codes -> ``StepInfo.path``
PATHS = {0: "unconstrained", 1: "fast", 2: "qp", 3: "fallback", 4: "recovery", 5: "hold",
         -1: ""}
REJECTED = -1
#: C rung codes -> ``StepInfo.rung``
RUNGS = {0: "configured", 1: "softened", -1: ""}


def _committed(real: Any, hs: int, nv: int, nza: int, nu: int) -> type[ctypes.Structure]:
    """The committed fields of ``PREFIX_state`` (the generated header's layout)."""

    class Committed(ctypes.Structure):
        _fields_ = [("h", real * hs), ("plan", real * max(1, nv)), ("has_plan", ctypes.c_int),
                    ("primed", ctypes.c_int), ("k", ctypes.c_long), ("nws", ctypes.c_int),
                    ("factored", ctypes.c_int), ("ws_rung", ctypes.c_int),
                    ("ws", ctypes.c_int * nza), ("path", ctypes.c_int),
                    ("status", ctypes.c_int), ("iterations", ctypes.c_int),
                    ("du", real * nu), ("z", real * nza), ("rung", ctypes.c_int)]

    return Committed


class CompiledMPC:
    """A generated controller loaded from its shared library (made by :func:`compile`).

    ``step(y, w, u_applied=None)``, ``hold(y=None)`` and ``reset(y=None, u=None)`` as
    :class:`~ofmpc.MPC`'s (``w`` a constant or a preview); after a step, ``path``,
    ``status`` and ``iterations`` say what the C step did.

    Attributes
    ----------
    directory
        Where the generated files and the library are.
    real
        ``"double"`` or ``"float"``.
    """

    def __init__(self, lib: ctypes.CDLL, prefix: str, real: str, sizes: tuple[int, ...],
                 directory: Path, reference: Callable[[Any], np.ndarray]) -> None:
        ny, nu, hs, nv, nza, self._o, nwy, nd, N = sizes
        self._to_reference = reference
        self._lib, self.real, self.ny, self.nu, self.nd = lib, real, ny, nu, nd
        self.directory = directory
        self._ct = ctypes.c_double if real == "double" else ctypes.c_float
        self._dtype = np.float64 if real == "double" else np.float32
        ptr = ctypes.POINTER(self._ct)
        self._init = getattr(lib, f"{prefix}_init")
        self._step = getattr(lib, f"{prefix}_step_applied")
        self._step_preview = getattr(lib, f"{prefix}_step_preview")
        self._step_preview.argtypes = [ctypes.c_void_p] * 5
        self._step_preview.restype = ctypes.c_int
        self._wp = (self._ct * max(1, nwy))()
        self._wp_np = np.ctypeslib.as_array(self._wp)
        self._hold = getattr(lib, f"{prefix}_hold")
        size = getattr(lib, f"{prefix}_state_size")
        size.restype = ctypes.c_ulong
        self._init.argtypes = [ctypes.c_void_p, ptr, ptr]
        self._step.argtypes = [ctypes.c_void_p] * 5  # addresses: the cheapest call
        self._hold.argtypes = [ctypes.c_void_p, ptr, ptr]
        for fn in (self._init, self._step, self._hold):
            fn.restype = ctypes.c_int
        if nd:  # measured disturbances: v_k and up to N-1 preview rows
            self._step_v = getattr(lib, f"{prefix}_step_measured")
            self._step_v.argtypes = [ctypes.c_void_p] * 6 + [ctypes.c_int] + [ctypes.c_void_p] * 2
            self._hold_v = getattr(lib, f"{prefix}_hold_measured")
            self._hold_v.argtypes = [ctypes.c_void_p] * 4
            for fn in (self._step_v, self._hold_v):
                fn.restype = ctypes.c_int
            self._v = (self._ct * nd)()
            self._vp_rows = max(0, N - 1)
            self._vp = (self._ct * max(1, self._vp_rows * nd))()
        self._state = ctypes.create_string_buffer(int(size()))
        self._y, self._w = (self._ct * ny)(), (self._ct * ny)()
        self._ua, self._u = (self._ct * nu)(), (self._ct * nu)()
        self._core = _committed(self._ct, hs, nv, nza, nu).from_buffer(self._state)
        self._addr = [ctypes.addressof(b) for b in (self._state, self._y, self._w, self._ua,
                                                    self._u)]
        self._y_np, self._w_np, self._u_np = (np.ctypeslib.as_array(b)
                                              for b in (self._y, self._w, self._u))
        self._shape = (ny,)
        self.status: Status | None = None
        self.path = ""
        self.iterations = 0
        self.rung = ""
        self.reset()
        if (self._core.path, self._core.k, self._core.rung) != (-1, 0, 0):
            raise OFMPCError(  # the mirror of the header's struct is wrong: never read it
                f"the binding's view of {prefix}_state does not match the generated header")

    # -- state ----------------------------------------------------------------------------
    def reset(self, y: Any = None, u: Any = None) -> None:
        """Start at rest as :meth:`MPC.reset <ofmpc.MPC.reset>`."""
        yv = None if y is None else self._fill(self._y, y, self.ny, "y", ConfigurationError)
        uv = None if u is None else self._fill(self._ua, u, self.nu, "u", ConfigurationError)
        if self._init(self._state, yv, uv) == REJECTED:
            raise ConfigurationError(f"y, u: expected finite values, found {y!r}, {u!r}")
        self.status, self.path, self.iterations = None, "", 0

    def state_bytes(self) -> bytes:
        """The committed state (history, plan, working set, counters) as bytes."""
        return self._state.raw[: ctypes.sizeof(self._core)]

    # -- steps ----------------------------------------------------------------------------
    def step(self, y: Any, w: Any, *, v: Any = None, v_preview: Any = None,
             u_applied: Any = None) -> np.ndarray:
        """One step of the generated controller: ``u_k`` (as ``MPC.step``).

        ``v`` (a measured disturbance ``v_k``, ``None``: the last one held) and
        ``v_preview`` (rows ``v_{k+1}, ...``) as :meth:`MPC.step <ofmpc.MPC.step>` takes
        them, for a model with measured disturbances.

        Raises
        ------
        MeasurementError
            The C step rejected ``y``, ``w``, ``v``, ``v_preview`` or ``u_applied``
            (non-finite, beyond the data range or the plausibility window), or they have
            the wrong shape; the state is unchanged.
        """
        if v is not None or v_preview is not None:
            return self._step_measured(y, w, v, v_preview, u_applied)
        # the common cases, fast: a float (SISO) or a float64 array of shape (ny,); the C
        # step checks the values (finite, within the data range) as for any other input
        if type(y) is float and self.ny == 1:
            self._y[0] = y
        elif type(y) is np.ndarray and y.dtype == _F64 and y.shape == self._shape:
            self._y_np[:] = y
        else:
            self._fill(self._y, y, self.ny, "y")
        call = self._step
        a_state, a_y, a_w, a_ua, a_u = self._addr
        if type(w) is float or type(w) is int:
            self._w_np[:] = w
        elif type(w) is np.ndarray and w.dtype == _F64 and w.shape == self._shape:
            self._w_np[:] = w
        else:
            vec = self._to_reference(w)
            if vec.shape == (self.ny,):
                self._w_np[:] = vec
            else:  # a preview: rows No+1 .. N
                self._wp_np[:] = vec
                call, a_w = self._step_preview, ctypes.addressof(self._wp)
        ua: int | None = a_ua
        if u_applied is not None:
            self._fill(self._ua, u_applied, self.nu, "u_applied")
        else:
            ua = None
        code = call(a_state, a_y, a_w, ua, a_u)
        if code == REJECTED:
            raise MeasurementError(
                f"y, w, u_applied: rejected by the generated step (non-finite, beyond the "
                f"data range or the plausibility window): y={reprlib.repr(y)}, "
                f"w={reprlib.repr(w)}; the state is unchanged")
        return self._record(code)

    def _step_measured(self, y: Any, w: Any, v: Any, v_preview: Any,
                       u_applied: Any) -> np.ndarray:
        """:meth:`step` with ``v`` or ``v_preview`` (checked as ``MPC.step`` checks them)."""
        dist = measured_disturbance(self, v, v_preview)  # MeasurementError for nd = 0
        self._fill(self._y, y, self.ny, "y")
        vec = self._to_reference(w)
        wp = None
        if vec.shape == (self.ny,):
            self._w_np[:] = vec
        else:
            self._wp_np[:] = vec
            wp = self._wp
        if u_applied is not None:
            self._fill(self._ua, u_applied, self.nu, "u_applied")
        vk = dist.get("v")
        if vk is not None:
            np.ctypeslib.as_array(self._v)[:] = vk
        rows = 0
        fut = dist.get("v_preview")
        if fut is not None:  # validated whole; the C step reads rows up to N-1 only
            rows = min(fut.shape[0], self._vp_rows)
            np.ctypeslib.as_array(self._vp)[: rows * self.nd] = fut[:rows].reshape(-1)
        code = self._step_v(self._state, self._y, None if wp is not None else self._w, wp,
                            None if vk is None else self._v, self._vp if rows else None,
                            rows, None if u_applied is None else self._ua, self._u)
        if code == REJECTED:
            raise MeasurementError(
                f"y, w, v, v_preview, u_applied: rejected by the generated step (non-finite, "
                f"beyond the data range or the plausibility window): y={reprlib.repr(y)}, "
                f"w={reprlib.repr(w)}, v={reprlib.repr(v)}; the state is unchanged")
        return self._record(code)

    def hold(self, y: Any = None, *, v: Any = None) -> np.ndarray:
        """Re-apply the last input (``du = 0``), as :meth:`MPC.hold <ofmpc.MPC.hold>`."""
        yv = None if y is None else self._fill(self._y, y, self.ny, "y")
        if v is not None:
            np.ctypeslib.as_array(self._v)[:] = measured_disturbance(self, v, None)["v"]
            code = self._hold_v(self._state, yv, self._v, self._u)
        else:
            code = self._hold(self._state, yv, self._u)
        if code == REJECTED:
            raise MeasurementError(f"y, v: expected finite values, found y={reprlib.repr(y)}, "
                                   f"v={reprlib.repr(v)}")
        return self._record(0)

    @property
    def du(self) -> np.ndarray:
        """The last step's increment ``du_k`` (``u_k = u_{k-1} + du_k`` in C, eq. (32))."""
        return np.array(self._core.du[:], dtype=float)

    @property
    def z(self) -> np.ndarray:
        """The last step's plan (its first move as applied) and slacks."""
        return np.array(self._core.z[:], dtype=float)

    @property
    def k(self) -> int:
        """The step counter."""
        return int(self._core.k)

    @property
    def u_prev(self) -> np.ndarray:
        """The last applied input ``u_{k-1}``."""
        return np.array(self._core.h[self._o : self._o + self.nu], dtype=float)

    def _record(self, code: int) -> np.ndarray:
        core = self._core
        self.path, self.status = PATHS[core.path], STATUSES[code]
        self.rung = RUNGS[core.rung]
        self.iterations = core.iterations
        return self._u_np.astype(float)

    # -- conversion -------------------------------------------------------------------------
    def _fill(self, buf: Any, value: Any, size: int, name: str,
              error: type[Exception] = MeasurementError) -> Any:
        try:
            arr = as_float_array(value, name)
        except ValueError as exc:
            raise error(str(exc)) from exc
        if arr.ndim == 0 and size == 1:
            arr = arr.reshape(1)
        if arr.shape != (size,):
            raise error(f"{name}: expected shape ({size},), found {arr.shape}")
        np.ctypeslib.as_array(buf)[:] = arr.astype(self._dtype)
        return buf


_F64 = np.dtype(np.float64)


def load_state(stepper: CompiledMPC, state: dict[str, Any]) -> None:
    """Give ``stepper`` the run-time state of :meth:`MPC.state <ofmpc.MPC.state>`.

    The history, the plan and ``primed`` (the QP's working set is kept: it changes
    the iterations only).  For lockstep tests that start each step from the same state.
    """
    core = stepper._core
    hist = np.asarray(state["history"], dtype=float)
    if hist.shape != (len(core.h),):
        raise ConfigurationError(f"state['history']: expected shape ({len(core.h)},), "
                                 f"found {hist.shape}")
    core.h[:] = hist.tolist()
    plan = state["plan"]
    core.has_plan = int(plan is not None)
    if plan is not None:
        core.plan[: len(plan)] = np.asarray(plan, dtype=float).tolist()
    core.primed = int(bool(state["primed"]))
    core.k = int(state["k"])
