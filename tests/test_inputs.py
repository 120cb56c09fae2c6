"""Hostile inputs get an error that names the argument and the value, never a silently wrong number."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.ground_truth import optimum
from jaxmorph.problem import Problem

TASK = jm.Ellipse(0.40, 0.25)
GOOD = [0.3132, 0.1279, 1.5708]


@pytest.mark.parametrize(
    "design, words",
    [
        (np.array([0.3132 + 5j, 0.1279, 1.5708]), "complex128"),  # NumPy would drop the imaginary part
        (jnp.array([0.3132 + 5j, 0.1279, 1.5708]), "complex64"),
        ([[0.3, 0.1, 1.0], [0.2, 0.1]], "[[0.3, 0.1, 1.0], [0.2, 0.1]]"),  # ragged
        (["0.3", "0.1", "1.0"], "<U3"),
        (np.array([True, True, False]), "bool"),
        (np.array([0.3, 0.1, 1.0], dtype=object), "object"),
    ],
)
def test_a_design_that_is_not_real_numbers_is_refused_by_name(design, words):
    for f in (jm.reward, jm.reward_terms, jm.reward_checked):
        with pytest.raises(TypeError, match="design") as info:
            f(design, TASK)
        assert words in str(info.value)


def test_real_designs_of_every_real_dtype_give_the_same_reward():
    ref = float(jm.reward(jnp.asarray(GOOD, jnp.float32), TASK))
    for d in (GOOD, tuple(GOOD), np.asarray(GOOD), np.asarray(GOOD, np.float32)):
        assert float(jm.reward(d, TASK)) == ref
    # integers are real numbers too (metres): the same as their float values
    assert float(jm.reward(np.array([1, 1, 0]), TASK)) == float(jm.reward(jnp.array([1.0, 1.0, 0.0]), TASK))


@pytest.mark.parametrize(
    "make, exc, words",
    [
        (lambda: jm.Circle(radius="0.4"), TypeError, "radius"),
        (lambda: jm.Ellipse(a=0.4, b=b"0.25"), TypeError, "b"),
        (lambda: jm.Rectangle(width=0.7, height=True), TypeError, "height"),
        (lambda: jm.Ellipse(a=0.4 + 0j, b=0.25), TypeError, "complex"),
        (lambda: jm.Ellipse(a=[0.3, 0.4], b=[0.2, 0.25, 0.1]), ValueError, "{'a': (2,), 'b': (3,)}"),
        (lambda: jm.Circle(radius=[0.3, 0.4], center=np.zeros((3, 2))), ValueError, "'center': (3, 2)"),
        (lambda: jm.reward(jnp.asarray(GOOD), TASK, temperature="0.1"), TypeError, "temperature"),
        (lambda: jm.Weights(unr="5"), TypeError, "weights.unr"),
    ],
)
def test_task_and_reward_parameters_must_be_real_and_broadcast(make, exc, words):
    with pytest.raises(exc) as info:
        make()
    assert words in str(info.value)


def test_a_batch_of_tasks_that_broadcasts_is_accepted():
    assert jm.Ellipse(a=[0.3, 0.4], b=0.25).batch_shape == (2,)
    assert jm.Circle(radius=[[0.3], [0.4]], center=np.zeros((3, 2))).batch_shape == (2, 3)


@pytest.mark.parametrize("method", ["cmaes", "random", "pso", "grid", "bo", "gradient"])
def test_single_task_methods_refuse_a_task_batch_with_advice(method):
    pool = Problem(jm.Ellipse(a=[0.3, 0.4], b=0.25))
    with pytest.raises(ValueError) as info:
        jm.optimize(method, pool, seeds=(1,))
    msg = str(info.value)
    assert f"method {method!r}" in msg and "batch shape (2,)" in msg and "task_at" in msg and "'sac'" in msg


def test_optimum_refuses_a_task_batch_with_advice():
    with pytest.raises(ValueError, match=r"optimum\(\) optimises one design .* \(batch shape \(2,\)\)"):
        optimum(Problem(jm.Ellipse(a=[0.3, 0.4], b=0.25)))


@pytest.mark.parametrize(
    "keys, words",
    [
        (np.zeros((2, 3), np.uint32), "shape (2, 3)"),
        (np.zeros((2, 2)), "dtype float64"),
        (np.zeros((2,), np.uint32), "shape (2,)"),
        (np.zeros((0, 2), np.uint32), "shape (0, 2)"),
        (jax.random.wrap_key_data(np.zeros((2, 2, 2), np.uint32)), "typed PRNG keys"),  # typed, shape (2, 2)
    ],
)
def test_keys_of_the_wrong_shape_or_type_are_refused_by_name(keys, words):
    with pytest.raises(ValueError, match="keys must be") as info:
        jm.optimize("random", jm.problems.paper("ellipse"), keys=keys, budget=64)
    assert words in str(info.value)


# The random-search runs below share one program (each distinct seed count and budget compiles
# one of its own): two seeds and 320 evaluations, as in test_methods_core.py (the same program,
# which the test run's compilation cache may already hold).
SEEDS, BUDGET = (0, 1), 320


def test_typed_and_raw_keys_give_the_same_runs():
    prob = jm.problems.paper("ellipse")
    n = len(SEEDS)
    raw = jm.optimize("random", prob, keys=jax.vmap(jax.random.PRNGKey)(jnp.arange(n)), budget=BUDGET)
    typed = jm.optimize("random", prob, keys=jax.vmap(jax.random.key)(jnp.arange(n)), budget=BUDGET)
    np.testing.assert_array_equal(np.asarray(raw.best_action), np.asarray(typed.best_action))


def test_gaps_need_a_real_optimum():
    res = jm.optimize("random", jm.problems.paper("ellipse"), seeds=SEEDS, budget=BUDGET)
    for bad in ("0.6", True, 0.6 + 0j, [0.6, 0.7]):
        with pytest.raises(TypeError, match="optimum must be a real number"):
            res.gap(bad)
        with pytest.raises(TypeError, match="optimum must be a real number"):
            res.evals_to_gap(bad, 1e-3)
    with pytest.raises(TypeError, match="tol must be a real number"):
        res.evals_to_gap(0.6, "1e-3")
    np.testing.assert_allclose(res.gap(np.float32(0.75)), 0.75 - np.asarray(res.best_reward), rtol=1e-6)
