"""Eager argument validation shared by the public constructors.

Values a user passes (Python numbers and strings, NumPy arrays and scalars, concrete JAX arrays)
are inspected; a bad one raises an error that names the argument and shows the value. Tracers (a
task built inside ``jit``) and the placeholders JAX puts into a pytree while it transforms one
(``None``, ``object()``, abstract values) pass unchecked. JAX rebuilds pytrees without calling
their constructors (:mod:`jaxmorph._struct`), so a gradient with respect to a task, whose values
need not be valid parameters, is never checked.
"""

from __future__ import annotations

import numbers
from typing import Any

import jax
import numpy as np

_HOST = (numbers.Number, str, bytes, np.ndarray, np.generic)


def is_concrete(x: Any) -> bool:
    """True when ``x`` is host data to inspect: every leaf a Python number, string or bytes or a NumPy
    value (not a JAX array, tracer or placeholder), and at least one leaf."""
    leaves = jax.tree_util.tree_leaves(x)
    return bool(leaves) and all(isinstance(leaf, _HOST) for leaf in leaves)


def is_checkable(x: Any) -> bool:
    """True when ``x`` has values to validate: host data (:func:`is_concrete`) or concrete JAX
    arrays a user passed in (not tracers or placeholders). Pytrees rebuilt by JAX (unflatten, a
    gradient) never reach a constructor's checks (:mod:`jaxmorph._struct`)."""
    leaves = jax.tree_util.tree_leaves(x)
    return bool(leaves) and all(
        isinstance(leaf, _HOST) or (isinstance(leaf, jax.Array) and not isinstance(leaf, jax.core.Tracer))
        for leaf in leaves
    )


def _short(value: Any) -> str:
    arr = np.asarray(value)
    if arr.size <= 6:
        return repr(arr.tolist()) if arr.ndim else repr(arr.item())
    return f"array of shape {arr.shape} (min {np.nanmin(arr)!r}, max {np.nanmax(arr)!r})"


def as_float_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float array, or a TypeError naming ``name``: only real numbers are accepted
    (no strings, booleans, complex numbers, ragged or object arrays, each of which NumPy would
    convert or truncate without a word)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise TypeError(f"{name} must be a real number or array of real numbers, got {value!r}") from exc
    if arr.dtype.kind not in "iuf":
        raise TypeError(
            f"{name} must be a real number or array of real numbers, got {_short_any(value)} (dtype {arr.dtype})"
        )
    return arr.astype(float)


def _short_any(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_real_type(name: str, value: Any) -> None:
    """A TypeError naming ``name`` unless ``value`` is a Python or NumPy real number (not a bool)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")


def as_real(name: str, value: Any) -> float:
    """A real scalar (Python or NumPy number, or a 0-d real array) as a float, else a TypeError."""
    arr = as_float_array(name, value)
    if arr.ndim != 0:
        raise TypeError(f"{name} must be a real number, got an array of shape {arr.shape}")
    return float(arr)


def check_positive_finite(name: str, value: Any) -> None:
    """Raise ValueError unless every entry of a concrete ``value`` is finite and > 0."""
    if not is_checkable(value):
        return
    arr = as_float_array(name, value)
    if not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise ValueError(f"{name} must be finite and > 0, got {_short(value)}")


def check_nonnegative_finite(name: str, value: Any) -> None:
    """Raise ValueError unless every entry of a concrete ``value`` is finite and >= 0."""
    if not is_checkable(value):
        return
    arr = as_float_array(name, value)
    if not np.all(np.isfinite(arr)) or not np.all(arr >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {_short(value)}")


def check_finite(name: str, value: Any) -> None:
    if not is_checkable(value):
        return
    arr = as_float_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {_short(value)}")


def check_int(name: str, value: Any, minimum: int = 1) -> int:
    """Return ``value`` as an int, raising TypeError/ValueError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def check_choice(name: str, value: Any, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"unknown {name} {value!r}; accepted: {', '.join(repr(c) for c in choices)}")
    return value
