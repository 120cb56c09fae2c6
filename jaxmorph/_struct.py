"""Frozen dataclasses that are pytrees: ``flax.struct``'s interface, registered as custom nodes.

``dataclass`` and ``field`` take the arguments of ``struct.dataclass`` and
``struct.field``: every field is a pytree leaf unless declared ``field(pytree_node=False)``
(static: part of the tree structure, as shape-like settings must be). The difference is how the
class is registered with JAX:

* ``flax.struct`` registers through ``jax.tree_util.register_dataclass``, whose tree structures
  compare equal across *different* classes with the same number of leaves and equal static values
  (jax 0.10: ``tree_structure(Ellipse(...)) == tree_structure(Rectangle(...))``, though their
  hashes differ). A jit cache that meets two such structures in one bucket then runs the program
  traced for one class on the other: a silently wrong number. Here each class is registered with
  ``register_pytree_with_keys``, whose structures compare the class, so an ellipse, a rectangle
  and a problem subclass each get their own program (``tests/test_struct.py`` checks that
  structures of different classes differ).
* Unflattening rebuilds an instance without calling ``__init__``: JAX rebuilds pytrees with
  placeholders and with values that need not be valid parameters (a gradient with respect to a
  task is a task of cotangents), so validation in ``__post_init__`` runs only when a user builds
  or ``replace``-s an object.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax

__all__ = ["dataclass", "field", "static"]


def field(pytree_node: bool = True, **kwargs: Any):
    """A dataclass field; ``pytree_node=False`` makes it static (``struct.field``'s contract)."""
    metadata = dict(kwargs.pop("metadata", None) or {})
    metadata["pytree_node"] = pytree_node
    return dataclasses.field(metadata=metadata, **kwargs)


def static(default: Any):
    """A static field with a default: part of the tree structure, not a leaf."""
    return field(pytree_node=False, default=default)


def dataclass(clz: type | None = None, **kwargs: Any):
    """Make ``clz`` a frozen dataclass (``frozen=True`` unless given) registered as a pytree.

    Leaves are the fields whose metadata has ``pytree_node`` true (the default); the others are
    static. ``replace(**changes)`` returns a validated copy of the same class.
    """
    if clz is None:
        return lambda c: dataclass(c, **kwargs)
    if "_jaxmorph_struct" in clz.__dict__:
        return clz
    kwargs.setdefault("frozen", True)
    clz = dataclasses.dataclass(**kwargs)(clz)
    fields = dataclasses.fields(clz)
    data = tuple(f.name for f in fields if f.metadata.get("pytree_node", True))
    meta = tuple(f.name for f in fields if not f.metadata.get("pytree_node", True))
    keys = tuple(jax.tree_util.GetAttrKey(n) for n in data)

    def flatten_with_keys(obj):
        return [(k, getattr(obj, n)) for k, n in zip(keys, data)], tuple(getattr(obj, n) for n in meta)

    def flatten(obj):
        return [getattr(obj, n) for n in data], tuple(getattr(obj, n) for n in meta)

    def unflatten(aux, children):
        obj = object.__new__(clz)
        for n, v in zip(meta, aux):
            object.__setattr__(obj, n, v)
        for n, v in zip(data, children):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(clz, flatten_with_keys, unflatten, flatten)
    clz.replace = lambda self, **changes: dataclasses.replace(self, **changes)
    clz._jaxmorph_struct = True
    return clz
