"""A controller's configuration verbs: read-only limits and options, validated changes, clones.

:class:`Configurable` is a part of :class:`~ofmpc.MPC`: every change goes through a full
rebuild (:meth:`MPC._build`) that is applied only when it succeeded, so a rejected change
leaves the controller as it was.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, cast

from ._setup import checked_options
from .solvers import Backend

if TYPE_CHECKING:
    from .controller import MPC
    from .limits import Limits

__all__ = ["Configurable"]


class Configurable:
    """Configuration of a controller (mixed into :class:`~ofmpc.MPC`)."""

    _config: dict[str, Any]
    _options: dict[str, Any]
    model: Any

    def _build(self, limits: Any, options: dict[str, Any], solver: Any,
               qp_solver: Any) -> Any:  # pragma: no cover - MPC defines it
        raise NotImplementedError

    def _apply(self, built: Any) -> None:  # pragma: no cover - MPC defines it
        raise NotImplementedError

    # -- configuration, read-only; changed only through validated verbs ------------------
    @property
    def limits(self) -> Limits | None:
        """The limits (read-only: :meth:`update_limits` changes them)."""
        return cast("Limits | None", self._config["limits"])

    @property
    def options(self) -> Mapping[str, Any]:
        """The controller's options (a read-only view: :meth:`update_options`)."""
        return MappingProxyType(self._options)

    def _chain(self) -> Any:
        """The configured solver chain as fresh backends (names stay names)."""
        def fresh(item: Any) -> Any:
            if isinstance(item, Backend):
                return item.fresh()
            if isinstance(item, (tuple, list)):
                return type(item)(fresh(i) for i in item)
            return item
        return fresh(self._config["solver"]), fresh(self._config["qp_solver"])

    def update_limits(self, limits: Limits | None) -> None:
        """Replace the limits.

        Every row, bound and backend that depends on them is rebuilt before the next step
        (the history and the last plan are kept).

        Raises
        ------
        ConfigurationError
            The new limits do not fit this controller; it is left as it was.
        """
        solver, qp_solver = self._chain()
        built = self._build(limits, self._options, solver, qp_solver)
        self._config = {**self._config, "limits": limits, "solver": solver,
                        "qp_solver": qp_solver}
        self._apply(built)

    def update_options(self, **options: Any) -> None:
        """Change options (validated as in the constructor) and rebuild what they affect.

        Raises
        ------
        InvalidOptionError
            An unknown name or a bad value; the controller is left as it was.
        """
        merged = checked_options({**self._options, **options})
        solver, qp_solver = self._chain()
        built = self._build(self.limits, merged, solver, qp_solver)
        self._options = merged
        self._config = {**self._config, "solver": solver, "qp_solver": qp_solver}
        self._apply(built)

    def clone(self, **overrides: Any) -> MPC:
        """A new controller of this configuration, with ``overrides`` applied.

        ``overrides`` are constructor arguments.  The new controller has fresh backends
        and is at rest (not a copy of the run-time state).
        """
        solver, qp_solver = self._chain()
        config = {**self._config, "solver": solver, "qp_solver": qp_solver,
                  **dict(self._options), **overrides}
        return _type_of(self)(self.model, **config)



def _type_of(obj: Any) -> type[MPC]:
    return cast("type[MPC]", type(obj))
