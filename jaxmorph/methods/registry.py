"""Method registry: each method's name, its config class and its builder ``config -> Method``.

A method module calls :func:`register` when it is imported. The built-in methods are listed here
by name and module (:data:`BUILTIN`) and their modules are imported on first use, so importing
jaxmorph imports none of them (nor optax, which the RL agents and gradient search use). Built methods are cached per
config, so the same name and overrides give the same :class:`~jaxmorph.methods.core.Method` object
and reuse the same compiled loop. :func:`jaxmorph.methods.optimize` and
:func:`jaxmorph.methods.sweep` are the front doors.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from typing import Any, Callable

from jaxmorph import _checks

__all__ = ["BUILTIN", "register", "lookup", "get_method", "available"]

#: The built-in methods and the module that registers each (imported by :func:`lookup`).
BUILTIN = {
    "grid": "jaxmorph.methods.grid",
    "pso": "jaxmorph.methods.pso",
    "cmaes": "jaxmorph.methods.cmaes",
    "bo": "jaxmorph.methods.bo",
    "gradient": "jaxmorph.methods.gradient",
    "random": "jaxmorph.methods.random_search",
    "ppo": "jaxmorph.methods.ppo",
    "sac": "jaxmorph.methods.sac",
    "ddpg": "jaxmorph.methods.ddpg",
}

_REGISTRY: dict[str, tuple[type, Callable[[Any], Any]]] = {}


def register(name: str, config_cls: type, build: Callable[[Any], Any]) -> None:
    """Register a method ``name`` with its frozen config dataclass and builder ``config -> Method``."""
    _REGISTRY[name] = (config_cls, build)


def available() -> tuple[str, ...]:
    """Names accepted by :func:`~jaxmorph.methods.optimize` and :func:`get_method` (the built-in
    ones and any registered), without importing any method module."""
    return tuple(sorted(set(BUILTIN) | set(_REGISTRY)))


def lookup(name: str) -> tuple[type, Callable[[Any], Any]]:
    """``(config class, builder)`` of method ``name``, importing a built-in method's module on first use."""
    _checks.check_choice("method", name, available())
    if name not in _REGISTRY:
        importlib.import_module(BUILTIN[name])
    return _REGISTRY[name]


@functools.lru_cache(maxsize=None)
def _build(name: str, config: Any):
    return _REGISTRY[name][1](config)


def get_method(name: str, preset: str | None = None, **overrides: Any):
    """The :class:`~jaxmorph.methods.core.Method` ``name`` with its default config, with
    ``overrides`` of config fields applied; ``preset`` (a name from
    :func:`jaxmorph.presets.names`, e.g. ``"paper"`` or ``"sb3"`` for the RL agents) starts
    from that preset's fields instead, and ``overrides`` still win."""
    config_cls, _ = lookup(name)
    if preset is not None:
        from jaxmorph import presets

        if not isinstance(preset, str):
            raise TypeError(f"preset must be a preset name, got {preset!r}")
        overrides = {**presets.get(name, preset), **overrides}
    fields = [f.name for f in dataclasses.fields(config_cls)]
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise TypeError(
            f"unknown override(s) {unknown} for method {name!r}; accepted: {', '.join(fields)}"
        )
    for key, value in overrides.items():  # a built method is cached on its (hashable) config
        try:
            hash(value)
        except TypeError:
            raise TypeError(
                f"{key} must be a plain Python value (a number, string or tuple), got {value!r}; "
                f"to vary a numeric field as an array use jaxmorph.methods.sweep"
            ) from None
    return _build(name, config_cls(**overrides))
