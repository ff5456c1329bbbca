r"""ARX models (paper eq. (2)-(7)).

Sign convention as the paper:

.. math::

    y_k = \sum_{i=1}^{n} B_i u_{k-i} - \sum_{i=1}^{n} A_i y_{k-i} \; (+ e_k)

with ``A_i`` of shape ``(ny, ny)`` and ``B_i`` of shape ``(ny, nu)``.  SISO is MIMO with
``ny = nu = 1``; ``nu > ny`` (over-actuated systems) is allowed.

Measured disturbances
---------------------
A model may also have ``nd`` *measured disturbances* ``v`` (a feed flow, an ambient
temperature: signals that are measured but not manipulated), entering as the inputs do:

.. math::

    y_k = \sum_{i=1}^{n} B_i u_{k-i} + \sum_{i=1}^{n} B^v_i v_{k-i}
          - \sum_{i=1}^{n} A_i y_{k-i}

with ``Bv_i`` of shape ``(ny, nd)`` (``bv=`` / ``Bv=``), no direct feedthrough (as for
``u``: ``v_k`` is measured with ``y_k`` and first moves ``y_{k+1}``).  The name follows the
state-space ``Bv`` (:class:`~ofmpc.statespace.StateSpaceModel`); ``C`` is not used because
it already means the noise polynomial of the CARIMA model (this model's ``T``) and the
output matrix of a state-space model.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._arx_args import (
    _coefficients,
    _control_names,
    _disturbance_matrices,
    _matrices,
    _pad,
    channel_names,
    noise_filter,
)
from ._arx_simulate import simulate_arx
from ._validation import (
    finite,
    from_control_hint,
    is_control_system,
    positive_float,
)
from .disturbance import disturbance_columns
from .exceptions import ConfigurationError, DimensionError, IllPosedProblemError


class ARXModel:
    r"""A discrete-time ARX model, SISO (``a=``, ``b=``) or MIMO (``A=``, ``B=``).

    Parameters
    ----------
    a, b
        SISO coefficients ``[a_1, ..., a_n]`` and ``[b_1, ..., b_m]`` of eq. (2); the
        shorter one is padded with zeros.  Input dead time is written as leading zeros
        of ``b`` (or use :meth:`with_delay`).
    A, B
        MIMO coefficient matrices ``[A_1, ..., A_n]`` (each ``ny x ny``) and
        ``[B_1, ..., B_m]`` (each ``ny x nu``) of eq. (4), or arrays of shape
        ``(n, ny, ny)`` and ``(m, ny, nu)``.
    dt
        Sampling period, in ``time_unit``.
    input_names, output_names
        Names of the input and output channels, one per channel (``nu`` and ``ny``
        strings), used by figures, :class:`~ofmpc.Trajectory` and
        :meth:`~ofmpc.Trajectory.to_pandas`.  A name may carry its unit, as in
        ``"position [mm]"``.  Default: ``u1, u2, ...`` and ``y1, y2, ...``.
    time_unit
        Unit of ``dt`` and of time in figures (``"s"`` by default; ``"min"``, ``"ms"``,
        ...).  The library never converts it: signals of time are evaluated in it.
    bv, Bv
        Measured-disturbance coefficients (see the module docstring): SISO ``bv`` a 1-D
        vector ``[bv_1, ..., bv_m]`` (one disturbance), MIMO ``Bv`` matrices
        ``[Bv_1, ..., Bv_m]`` (each ``ny x nd``) or an array ``(m, ny, nd)``.  Default: no
        measured disturbance (``nd = 0``).
    disturbance_names
        Names of the ``nd`` measured disturbances (default ``v1, v2, ...``).
    T
        Noise filter (the observer or *T polynomial* of GPC) ``[1, t_1, ..., t_m]``, the
        coefficients of :math:`T(z^{-1}) = 1 + t_1 z^{-1} + \dots + t_m z^{-m}`, stable
        (every root of :math:`z^m + t_1 z^{m-1} + \dots + t_m` inside the unit circle).
        It is the modeller's estimate of the colour of the output noise, the ``C``
        polynomial of the CARIMA model :math:`A \Delta y = B \Delta u + T e`, so it
        lives with the model; :class:`~ofmpc.Predictor` (and thus :class:`~ofmpc.MPC`)
        reads it and predicts from filtered past outputs and inputs (see "Noise filter"
        in :mod:`ofmpc.predictor`).  Default ``[1]``: no filter, the paper's predictor.

    Examples
    --------
    The discrete model of the paper's example, eq. (34):

    >>> model = ARXModel(a=[-1.81, 0.82], b=[0.0047, 0.0044], dt=0.1)
    >>> model.n, model.ny, model.nu
    (2, 1, 1)

    Channel names (with units) and the time unit, for figures and tables:

    >>> heater = ARXModel(a=[-0.9], b=[0.2], dt=0.5, time_unit="min",
    ...                   input_names=["power [kW]"], output_names=["temperature [degC]"])
    >>> heater.output_names, heater.time_unit
    (('temperature [degC]',), 'min')
    """

    def __init__(
        self,
        a: Sequence[float] | np.ndarray | None = None,
        b: Sequence[float] | np.ndarray | None = None,
        *,
        A: Any = None,
        B: Any = None,
        dt: float = 1.0,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        time_unit: str = "s",
        T: Sequence[float] | np.ndarray | None = None,
        bv: Sequence[float] | np.ndarray | None = None,
        Bv: Any = None,
        disturbance_names: Sequence[str] | None = None,
    ) -> None:
        for value in (a, b, A, B, bv, Bv):
            if is_control_system(value):
                raise ConfigurationError(f"ARXModel: {from_control_hint(value)}")
        siso = a is not None or b is not None
        mimo = A is not None or B is not None
        if siso and mimo:
            raise ConfigurationError("ARXModel: give either a=/b= (SISO) or A=/B= (MIMO), not both")
        if siso:
            if a is None or b is None:
                raise ConfigurationError("ARXModel: SISO needs both a= and b=")
            a_arr = finite(_coefficients(a, "a"), "a")
            b_arr = finite(_coefficients(b, "b"), "b")
            A_arr = a_arr.reshape(-1, 1, 1)
            B_arr = b_arr.reshape(-1, 1, 1)
        elif mimo:
            if A is None or B is None:
                raise ConfigurationError("ARXModel: MIMO needs both A= and B=")
            A_arr = finite(_matrices(A, "A"), "A")
            B_arr = finite(_matrices(B, "B"), "B")
        else:
            raise ConfigurationError("ARXModel: give a=/b= (SISO) or A=/B= (MIMO)")
        ny = A_arr.shape[1]
        if A_arr.shape[2] != ny:
            raise DimensionError(f"A: each A_i must be square (ny x ny), found {A_arr.shape[1:]}")
        if B_arr.shape[1] != ny:
            raise DimensionError(
                f"B: each B_i must have ny = {ny} rows (as A_i), found shape {B_arr.shape[1:]}"
            )
        if not np.any(B_arr):
            raise ConfigurationError("B: all input coefficients are zero; the input has no effect")
        Bv_arr = _disturbance_matrices(bv, Bv, siso, ny)
        n = max(A_arr.shape[0], B_arr.shape[0], Bv_arr.shape[0])
        self.A = _pad(A_arr, n)
        self.B = _pad(B_arr, n)
        self.Bv = _pad(Bv_arr, n)
        for mat in (self.A, self.B, self.Bv):
            mat.setflags(write=False)
        self.dt = positive_float(dt, "dt")
        self.input_names = channel_names(input_names, self.nu, "u", "input_names")
        self.disturbance_names = channel_names(disturbance_names, self.nd, "v",
                                               "disturbance_names")
        self.output_names = channel_names(output_names, self.ny, "y", "output_names")
        if not isinstance(time_unit, str) or not time_unit.strip():
            raise ConfigurationError(
                f"time_unit: expected a non-empty string such as 's' or 'min', found "
                f"{time_unit!r}"
            )
        self.time_unit = time_unit
        self.T = noise_filter(T)

    # -- construction ---------------------------------------------------------------
    @classmethod
    def from_control(
        cls,
        sys: Any,
        dt: float | None = None,
        delay: Any = None,
        *,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        time_unit: str = "s",
        T: Sequence[float] | np.ndarray | None = None,
        disturbance_inputs: Sequence[int] | None = None,
        disturbance_names: Sequence[str] | None = None,
    ) -> ARXModel:
        """Convert a python-control ``TransferFunction`` or ``StateSpace``.

        A continuous system is discretised by zero-order hold at ``dt``; a discrete one
        is taken as it is.  MIMO transfer functions get a common denominator per output
        row.  ``delay`` adds input dead time in samples (a number, one per input, or one
        per element): whole samples as leading zero ``B`` coefficients; for a continuous
        system also a fractional part (``delay=8.1``), sampled exactly (the modified
        z-transform, :func:`~ofmpc.conversion.zoh_fractional`): one more ``B``
        coefficient.  ``input_names``, ``output_names``, ``time_unit`` and ``T`` are as
        in :class:`ARXModel`; names default to the system's own signal names when
        python-control has non-default ones.

        ``disturbance_inputs`` lists the inputs of ``sys`` (0-based indices) that are
        measured disturbances ``v`` rather than manipulated inputs: their columns become
        ``Bv`` (in the order given), the others ``B``.  The whole system is sampled at
        once, so ``delay`` (one per input of ``sys``, or per element) covers them too and
        every output row keeps one common denominator.  The zero-order hold assumes
        ``v`` constant between samples, as it is for ``u``: exact for a disturbance that
        moves in steps at the samples (a step of the feed flow), an approximation of the
        order of ``dt`` times its rate of change otherwise.
        """
        from .conversion import arx_from_control

        A, B, sample = arx_from_control(sys, dt=dt, delay=delay)
        labels = _control_names(sys, "input_labels", "u")
        dist = disturbance_columns(disturbance_inputs, B.shape[2])
        manip = [j for j in range(B.shape[2]) if j not in dist]
        if input_names is None and labels is not None:
            input_names = [labels[j] for j in manip]
        if disturbance_names is None and labels is not None and dist:
            disturbance_names = [labels[j] for j in dist]
        if output_names is None:
            output_names = _control_names(sys, "output_labels", "y")
        return cls(
            A=A,
            B=B[:, :, manip],
            Bv=B[:, :, dist] if dist else None,
            dt=sample,
            input_names=input_names,
            output_names=output_names,
            disturbance_names=disturbance_names,
            time_unit=time_unit,
            T=T,
        )

    def with_noise_filter(self, T: Sequence[float] | np.ndarray | None) -> ARXModel:
        """The same model with the noise filter ``T`` (``None`` or ``[1]``: none).

        ``MPC(model.with_noise_filter([1, -0.8]), ...)`` is the incremental controller with
        the T-filtered predictor (:class:`~ofmpc.Predictor`).
        """
        return ARXModel(A=np.array(self.A), B=np.array(self.B), dt=self.dt, **self.metadata(),
                        T=T, **self._disturbances())

    def with_delay(self, delay: int | Sequence[int]) -> ARXModel:
        """The same model with ``delay`` extra samples of input dead time (per input or all)."""
        d = np.broadcast_to(np.asarray(delay), (self.nu,))
        if not np.issubdtype(d.dtype, np.integer) or np.any(d < 0):
            raise ConfigurationError(f"delay: expected non-negative integers, found {delay!r}")
        B = np.zeros((self.n + int(d.max()), self.ny, self.nu))
        for j, dj in enumerate(d):
            B[dj : dj + self.n, :, j] = self.B[:, :, j]
        return ARXModel(A=np.array(self.A), B=B, dt=self.dt, **self.metadata(),
                        T=self.T, **self._disturbances())

    def without_disturbances(self) -> ARXModel:
        """The same model without its measured disturbances (``Bv`` dropped, ``nd = 0``).

        A controller of it has no feedforward: the disturbance's effect is then met by
        the feedback alone (for comparisons, as in ``examples/wood_berry_feedforward.py``).
        """
        return ARXModel(A=np.array(self.A), B=np.array(self.B), dt=self.dt, **self.metadata(),
                        T=self.T)

    def _disturbances(self) -> dict[str, Any]:
        if not self.nd:
            return {}
        return {"Bv": np.array(self.Bv), "disturbance_names": self.disturbance_names}

    def metadata(self) -> dict[str, Any]:
        """``input_names``, ``output_names`` and ``time_unit`` as keyword arguments.

        For building a related model with the same channel names:
        ``ARXModel(A=..., B=..., dt=model.dt, **model.metadata())``.
        """
        return {
            "input_names": self.input_names,
            "output_names": self.output_names,
            "time_unit": self.time_unit,
        }

    # -- properties -----------------------------------------------------------------
    @property
    def n(self) -> int:
        """Model order (number of past samples used)."""
        return int(self.A.shape[0])

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return int(self.A.shape[1])

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[2])

    @property
    def nd(self) -> int:
        """Number of measured disturbances ``v`` (0 without them)."""
        return int(self.Bv.shape[2])

    @property
    def a(self) -> np.ndarray:
        """SISO denominator coefficients ``[a_1, ..., a_n]``."""
        self._require_siso("a")
        return self.A[:, 0, 0].copy()

    @property
    def b(self) -> np.ndarray:
        """SISO numerator coefficients ``[b_1, ..., b_n]``."""
        self._require_siso("b")
        return self.B[:, 0, 0].copy()

    @property
    def bv(self) -> np.ndarray:
        """SISO measured-disturbance coefficients ``[bv_1, ..., bv_n]`` (one disturbance)."""
        if self.ny != 1 or self.nd != 1:
            raise ConfigurationError(
                "bv: defined for one output and one measured disturbance; use .Bv"
            )
        return self.Bv[:, 0, 0].copy()

    def disturbance_dcgain(self) -> np.ndarray:
        """Steady-state gain ``(I + sum A_i)^{-1} sum Bv_i`` of ``v``, shape ``(ny, nd)``."""
        den = np.eye(self.ny) + self.A.sum(axis=0)
        try:
            return np.linalg.solve(den, self.Bv.sum(axis=0))
        except np.linalg.LinAlgError as exc:
            raise IllPosedProblemError(
                "disturbance_dcgain: I + sum A_i is singular (integrating model)"
            ) from exc

    def _require_siso(self, what: str) -> None:
        if self.ny != 1 or self.nu != 1:
            raise ConfigurationError(
                f"{what}: defined for SISO models; use .{what.upper()} for MIMO"
            )

    def dcgain(self) -> np.ndarray:
        """Steady-state gain ``(I + sum A_i)^{-1} sum B_i``, shape ``(ny, nu)``."""
        den = np.eye(self.ny) + self.A.sum(axis=0)
        try:
            return np.linalg.solve(den, self.B.sum(axis=0))
        except np.linalg.LinAlgError as exc:
            raise IllPosedProblemError(
                "dcgain: I + sum A_i is singular (integrating model)"
            ) from exc

    def poles(self) -> np.ndarray:
        """Eigenvalues of the companion matrix of the output recursion."""
        n, ny = self.n, self.ny
        comp = np.zeros((n * ny, n * ny))
        comp[:ny, :] = -np.hstack(list(self.A))
        comp[ny:, :-ny] = np.eye((n - 1) * ny)
        return np.linalg.eigvals(comp)

    def is_stable(self, margin: float = 0.0) -> bool:
        """True when every pole lies inside the circle of radius ``1 - margin``."""
        return bool(np.all(np.abs(self.poles()) < 1.0 - margin))

    # -- simulation -----------------------------------------------------------------
    def simulate(
        self,
        u: Any,
        y_past: Any = None,
        u_past: Any = None,
        *,
        v: Any = None,
        v_past: Any = None,
    ) -> np.ndarray:
        """Open-loop response ``y_0 .. y_{T-1}`` to inputs ``u_0 .. u_{T-1}``.

        ``y_k`` uses ``u_{k-1}, ..., u_{k-n}`` (no direct feedthrough).  ``y_past`` and
        ``u_past`` hold the ``n`` samples before ``k = 0``, oldest first (shape
        ``(n, ny)`` and ``(n, nu)``, zeros by default).  ``v`` (shape ``(T, nd)``) and
        ``v_past`` (``(n, nd)``) are the measured disturbances, as ``u`` (zeros by
        default).

        Returns
        -------
        y : ndarray, shape ``(T, ny)``
        """
        return simulate_arx(self.A, self.B, self.Bv, u, y_past, u_past, v, v_past)

    def __repr__(self) -> str:
        tail = f", T={self.T.tolist()}" if self.T.size > 1 else ""
        if self.ny == self.nu == 1 and self.nd <= 1:
            dist = f", bv={self.bv.tolist()}" if self.nd else ""
            return (f"ARXModel(a={self.a.tolist()}, b={self.b.tolist()}{dist}, dt={self.dt}"
                    f"{tail})")
        dist = f", nd={self.nd}" if self.nd else ""
        return f"ARXModel(n={self.n}, ny={self.ny}, nu={self.nu}{dist}, dt={self.dt}{tail})"
