"""Pytree dataclasses (jaxmorph._struct): structures that tell classes apart, unflatten without
validation, static fields in the structure."""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import _struct as struct
from jaxmorph.problem import Problem


class _Subclass(Problem):
    def __call__(self, action):
        return super().__call__(action) + 1.0


def _instances():
    return {
        "circle": jm.Circle(0.3, center=(0.1, 0.0)),
        "ellipse": jm.Ellipse(0.4, 0.25, center=(0.1, 0.0)),
        "rectangle": jm.Rectangle(0.4, 0.25, center=(0.1, 0.0)),
        "box": jm.BoxSpace(),
        "phi": jm.PhiSpace(),
        "problem": jm.problems.paper("ellipse"),
        "subclass": _Subclass(jm.Ellipse(0.4, 0.25)),
    }


def test_structures_of_different_classes_never_compare_equal():
    trees = _instances()
    for (a, x), (b, y) in itertools.combinations(trees.items(), 2):
        assert jax.tree_util.tree_structure(x) != jax.tree_util.tree_structure(y), (a, b)
    # ... while two objects of one class with one static layout share a structure (one program)
    assert jax.tree_util.tree_structure(jm.Ellipse(0.3, 0.2)) == jax.tree_util.tree_structure(jm.Ellipse(0.5, 0.1))


def test_a_jitted_function_runs_each_class_its_own_program():
    f = jax.jit(lambda t: t.sample(16))
    for task in (jm.Ellipse(0.7, 0.4, center=(0.05, -0.1)), jm.Rectangle(0.7, 0.4, center=(0.05, -0.1)),
                 jm.Ellipse(0.7, 0.4, center=(0.05, -0.1))):
        np.testing.assert_allclose(f(task), task.sample(16), atol=1e-6)
    sub = _Subclass(jm.Ellipse(0.4, 0.25))
    plain = Problem(jm.Ellipse(0.4, 0.25))
    g = jax.jit(lambda p, a: p(a))
    a = jnp.zeros(3)
    np.testing.assert_allclose(g(sub, a) - g(plain, a), 1.0, rtol=1e-6)


def test_unflatten_does_not_validate_but_construction_and_replace_do():
    # a gradient with respect to a task is a task of cotangents (here a negative semi-axis)
    g = jax.grad(lambda t: jm.reward(jnp.array([0.3, 0.13, 1.0]), t))(jm.Ellipse(0.4, 0.25))
    assert isinstance(g, jm.Ellipse) and float(g.a) < 0
    with pytest.raises(ValueError, match=r"a must be finite and > 0, got -1.0"):
        jm.Ellipse(-1.0, 0.25)
    with pytest.raises(ValueError, match=r"b must be finite and > 0, got 0.0"):
        jm.Ellipse(0.4, 0.25).replace(b=0.0)
    with pytest.raises(ValueError, match=r"radius must be finite and > 0, got -1.0"):
        jm.Circle(jnp.array(-1.0))  # a concrete JAX array is a value to check too
    jax.jit(lambda r: jm.Circle(r).radius)(-1.0)  # a tracer is not (a task built inside jit)
    sub = _Subclass(jm.Ellipse(0.4, 0.25))
    assert type(sub.replace(name="x")) is _Subclass


def test_static_fields_are_structure_and_data_fields_are_leaves():
    @struct.dataclass
    class C:
        x: float
        n: int = struct.static(3)
        w: tuple = struct.field(pytree_node=False, default=(1, 2))

    leaves, tree = jax.tree_util.tree_flatten(C(1.5))
    assert leaves == [1.5]
    assert tree != jax.tree_util.tree_structure(C(1.5, n=4))
    assert [str(k) for k, _ in jax.tree_util.tree_flatten_with_path(C(1.5))[0]] == ["(GetAttrKey(name='x'),)"]
    c = jax.tree_util.tree_unflatten(tree, [2.5])
    assert (c.x, c.n, c.w) == (2.5, 3, (1, 2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.x = 1.0
    assert jax.jit(lambda c: c.x * c.n)(C(2.0)) == 6.0
