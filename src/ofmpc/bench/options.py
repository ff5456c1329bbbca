"""What the ``ofmpc bench`` command line parses: settings variants, backend lists, threads."""

from __future__ import annotations

import contextlib
from typing import Any

from ..exceptions import ConfigurationError

__all__ = ["backends", "blas_threads", "parse_settings", "parse_value", "split_list"]


def parse_value(text: str) -> Any:
    """The Python value of one ``--settings`` value.

    ``true``/``yes``/``on`` and ``false``/``no``/``off`` become booleans, ``none``/``null``
    becomes None (all case-insensitive), then an int or a float is tried; anything else is
    kept as the stripped text.
    """
    low = text.strip().lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text.strip()


def parse_settings(items: list[str] | None) -> list[dict[str, Any]]:
    """``["a=1,b=x", "default"]`` -> ``[{"a": 1, "b": "x"}, {}]``."""
    if not items:
        return [{}]
    variants = []
    for item in items:
        settings: dict[str, Any] = {}
        if item.strip().lower() not in ("", "default"):
            for part in item.split(","):
                key, eq, value = part.partition("=")
                if not eq or not key.strip():
                    raise ConfigurationError(
                        f"--settings: expected KEY=VALUE[,KEY=VALUE...], found {item!r}"
                    )
                settings[key.strip()] = parse_value(value)
        if settings not in variants:
            variants.append(settings)
    return variants


def split_list(items: list[str] | None) -> list[str] | None:
    """The names of repeatable comma lists (``["a,b", "c"]`` -> ``["a", "b", "c"]``)."""
    if not items:
        return None
    return [x.strip() for item in items for x in item.split(",") if x.strip()]


def blas_threads(threads: int) -> Any:
    """A context limiting BLAS to ``threads`` (threadpoolctl; a no-op without it)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=threads)


def backends(items: list[str] | None) -> list[str] | None:
    """The ``--backend`` names (``all``: every installed one), or None for the default."""
    from ..solvers import available_backends

    names = split_list(items)
    if names is None:
        return None
    out: list[str] = []
    for name in names:
        add = available_backends(include_qpsolvers=True) if name.lower() == "all" else [name]
        out += [n for n in add if n not in out]
    if not out:
        raise ConfigurationError("--backend: no backend named")
    return out
