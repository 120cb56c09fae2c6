"""Method registry and the front door :func:`optimize`.

Each method module registers a frozen config dataclass and a builder ``config -> Method``. Built
methods are cached per config, so ``optimize`` with the same name and overrides reuses the same
:class:`~jaxmorph.methods.core.Method` object and the same compiled loop.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

from jaxmorph import _checks
from jaxmorph.methods.core import Method, Result, keys_from_seeds, solve_seeds
from jaxmorph.problem import Problem

__all__ = ["register", "get_method", "available", "optimize", "is_registry_method"]

_REGISTRY: dict[str, tuple[type, Callable[[Any], Method]]] = {}


def register(name: str, config_cls: type, build: Callable[[Any], Method]) -> None:
    """Register a method ``name`` with its frozen config dataclass and builder."""
    _REGISTRY[name] = (config_cls, build)


def available() -> tuple[str, ...]:
    """Names accepted by :func:`optimize` and :func:`get_method`."""
    _load_builtin()
    return tuple(sorted(_REGISTRY))


def _load_builtin() -> None:
    # Importing the modules registers them; done lazily to keep import time small.
    import jaxmorph.methods.builtin  # noqa: F401


@functools.lru_cache(maxsize=None)
def _build(name: str, config: Any) -> Method:
    return _REGISTRY[name][1](config)


def is_registry_method(method: Any) -> bool:
    """Whether ``method`` is the object jaxmorph's own builder made for its config.

    Such a method is determined by its name and config (and jaxmorph's source), which is what
    the program cache (:mod:`jaxmorph.cache`) keys on; hand-built or user-registered methods are not.
    """
    if not isinstance(method, Method) or method.name not in _REGISTRY:
        return False
    config_cls, build = _REGISTRY[method.name]
    if type(method.config) is not config_cls or not getattr(build, "__module__", "").startswith("jaxmorph."):
        return False
    try:
        return _build(method.name, method.config) is method
    except TypeError:  # an unhashable config (array fields)
        return False


def get_method(name: str, **overrides: Any) -> Method:
    """The method ``name`` with its default config, with ``overrides`` applied."""
    _load_builtin()
    _checks.check_choice("method", name, tuple(sorted(_REGISTRY)))
    config_cls, _ = _REGISTRY[name]
    fields = [f.name for f in dataclasses.fields(config_cls)]
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise TypeError(
            f"unknown override(s) {unknown} for method {name!r}; accepted: {', '.join(fields)}"
        )
    config = config_cls(**overrides)
    return _build(name, config)


def optimize(
    method: str | Method,
    problem: Problem,
    seeds=(0,),
    budget: int | None = None,
    keys=None,
    devices=None,
    **overrides: Any,
) -> Result:
    """Run ``method`` on ``problem`` for every seed in one jit-compiled call.

    Args:
      method: a name from :func:`available` or a :class:`Method`.
      problem: a :class:`~jaxmorph.problem.Problem`.
      seeds: integer seeds (one run each); ignored when ``keys`` is given.
      budget: reward evaluations per seed (default: the method's paper budget). Never exceeded:
        the number of steps is the largest that fits.
      keys: PRNG keys of shape ``(S, 2)`` (or typed keys) instead of ``seeds``.
      devices: shard the seeds over devices: ``None`` (default device), ``"all"``, an int or a
        sequence of devices (see :func:`~jaxmorph.methods.core.solve_seeds`; seed counts that do
        not divide the devices are padded, and the padding runs dropped).
      **overrides: config fields of the method (e.g. ``popsize=16`` for CMA-ES).

    Returns:
      A :class:`~jaxmorph.methods.core.Result` with one row per seed.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    if isinstance(method, Method):
        if overrides:
            raise TypeError(f"overrides {sorted(overrides)} need a method name, not a Method object")
        m = method
    elif isinstance(method, str):
        m = get_method(method, **overrides)
    else:
        raise TypeError(f"method must be a name or a Method, got {method!r}; accepted names: {', '.join(available())}")
    if keys is None:
        keys = keys_from_seeds(seeds)
    return solve_seeds(m, problem, keys, budget, devices=devices)
