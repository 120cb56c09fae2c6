"""jaxmorph.designer: families, the ordered space, a designer trained through the reward.

A designer's answers are re-scored in float64 against each task's own optimum
(:func:`jaxmorph.ground_truth.optimum`), never against the training objective. The networks and
the step counts are tiny: a full-size run is ``benchmarks/amortize.py``.
"""

from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import designer as am
from jaxmorph import contextual as cx
from jaxmorph.ground_truth import optimum, score

FAMILY = am.EllipseFamily(a=(0.36, 0.44), b=(0.20, 0.28))
BASE = jm.problems.paper("ellipse")  # the paper's box and r_hyb: where every design is re-scored

#: ``jax.jit`` for the checks' own programs that are compared with nothing bit for bit: LLVM's
#: optimisations off (they run for microseconds, and LLVM is about a third of their compile time;
#: IEEE arithmetic is the same, at most the rounding of a fused or reordered op differs).
quick_jit = functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})


@jax.jit
def box_action(designer, task):
    """``designer.box_action(task)`` as one compiled program per task shape (the designer is data;
    eagerly, each of its ops would compile on its own)."""
    return designer.box_action(task)


@jax.jit
def design(designer, task):
    """``designer(task)``, compiled in the same way."""
    return designer(task)


@pytest.fixture(scope="module")
def trained():
    return am.amortize(FAMILY, steps=300, batch=32, widths=(16, 16), lr=1e-2, finetune_steps=0, seed=0)


#: ``family.sample(key, n)`` as one compiled program per family and pool size (the family is static;
#: eagerly, the draw and each of its ops would compile on their own).
sample = jax.jit(lambda family, key, n: family.sample(key, n), static_argnums=(0, 2))


@pytest.fixture(scope="module")
def unseen():
    return sample(FAMILY, jax.random.PRNGKey(7), 5)


@pytest.fixture(scope="module")
def truths(unseen):
    return [optimum(BASE.replace(task=cx.task_at(unseen, i)), resolution=101, x64=True) for i in range(5)]


# ---------------------------------------------------------------------------------------------
# Families
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, name", [
    (dict(a=(0.5, 0.3)), "a"),  # low > high
    (dict(b=(-0.1, 0.2)), "b"),  # not a length
    (dict(a=(0.3, float("nan"))), "a"),
    (dict(center_x=(0.2, 0.1)), "center_x"),
    (dict(center_y=(0.0, float("inf"))), "center_y"),
    (dict(a="wide"), "a"),
    (dict(a=(0.1, 0.2, 0.3)), "a"),
])
def test_bad_family_ranges_raise_naming_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        am.EllipseFamily(**kwargs)


def test_bad_ranges_of_the_other_families_raise():
    with pytest.raises(ValueError, match="width"):
        am.RectangleFamily(width=(0.0, 0.5))
    with pytest.raises(ValueError, match="radius"):
        am.CircleFamily(radius=(0.5, 0.4))


@pytest.mark.parametrize("family", [
    am.EllipseFamily(center_x=(-0.05, 0.05)), am.RectangleFamily(), am.CircleFamily(radius=0.4)])
def test_samples_lie_in_the_ranges_and_features_in_the_unit_box(family):
    tasks = family.sample(jax.random.PRNGKey(3), 500)
    assert isinstance(tasks, family.task_class) and tasks.batch_shape == (500,)
    values = np.asarray(family.values(tasks))
    for j, (lo, hi) in enumerate(family.ranges.values()):
        assert np.all(values[:, j] >= lo - 1e-7) and np.all(values[:, j] <= hi + 1e-7)
    f = np.asarray(family.features(tasks))
    assert np.all(np.abs(f) <= 1 + 1e-6)
    fixed = [lo == hi for lo, hi in family.ranges.values()]
    np.testing.assert_array_equal(f[:, fixed], 0.0)  # a fixed parameter (the centre here, or R) is 0
    assert (tasks.center is None) == family.centred  # a centred family keeps the compressed radii


def test_family_describes_only_its_own_task_kind():
    with pytest.raises(TypeError, match="Ellipse"):
        FAMILY.features(jm.Rectangle(0.7, 0.4))


# ---------------------------------------------------------------------------------------------
# The ordered space
# ---------------------------------------------------------------------------------------------
def test_ordered_space_is_the_box_up_to_the_link_swap():
    space = am.OrderedSpace()
    u = np.asarray(jax.random.uniform(jax.random.PRNGKey(0), (200, 3), minval=-1, maxval=1))

    # the maps in one compiled program (eagerly, each of their ops would compile alone). The spaces
    # are arguments, not captured constants: jax 0.10 keeps the float32 buffer it made of a captured
    # NumPy leaf and hands it to a later float64 (x64) call given the same leaf (score, below).
    @jax.jit
    def maps(space, box, u):
        d = space.to_design(u)
        swapped = d[:, jnp.array([1, 0, 2])]
        # the mirror design in the paper's box
        return d, space.from_design(d), space.from_design(swapped), box.from_design(swapped)

    d, back, back_swapped, box_actions = (np.asarray(x) for x in maps(space, BASE.space, u))
    assert np.all(d[:, 0] >= d[:, 1]) and np.all(d[:, 1] >= 0.05 - 1e-7) and np.all(d[:, 0] <= 0.60 + 1e-7)
    np.testing.assert_allclose(back, u, atol=2e-5)
    np.testing.assert_allclose(back_swapped, u, atol=2e-5)  # swapped links: the same
    ordered = BASE.replace(space=space)
    np.testing.assert_allclose(score(ordered, u), score(BASE, box_actions), atol=1e-6)


# ---------------------------------------------------------------------------------------------
# The designer
# ---------------------------------------------------------------------------------------------
def test_designer_is_a_pure_function_of_the_task(trained, unseen):
    designer = trained.designer
    eager = designer(unseen)
    chex.assert_shape(eager, (5, 3))

    @quick_jit  # the designer passed through jit as data; vmapped and single-task calls traced in it
    def traced(d, t):
        one_by_one = jax.vmap(lambda a, b: d(jm.Ellipse(a, b)))(t.a, t.b)
        return d(t), one_by_one, d(cx.task_at(t, 2))

    jitted, one_by_one, single = traced(designer, unseen)
    np.testing.assert_allclose(jitted, eager, atol=1e-6)
    np.testing.assert_allclose(one_by_one, eager, atol=1e-6)
    chex.assert_shape(single, (3,))
    np.testing.assert_allclose(single, np.asarray(eager)[2], atol=1e-6)
    # a pytree: its leaves are the parameters, so it passes through jit as data
    assert len(jax.tree_util.tree_leaves(designer)) == len(jax.tree_util.tree_leaves(designer.params)) + len(
        jax.tree_util.tree_leaves(designer.space))


def test_designer_answers_are_near_each_tasks_own_optimum(trained, unseen, truths):
    opt = np.array([g.reward for g in truths])
    gap = opt - score(BASE.replace(task=unseen), box_action(trained.designer, unseen))
    assert np.all(gap >= -1e-9), gap  # the ground truth is the maximum
    heur = jax.jit(cx.heuristic_actions)(BASE, unseen)  # the problem is an argument (data)
    band_gap = opt - score(BASE.replace(task=unseen), heur["band-match"])
    assert np.all(gap < band_gap), (gap, band_gap)  # better than the paper's closed form on every task
    assert np.all(gap < 2e-3), gap
    # its designs are the ordered ones, near the optimum's own (L1 >= L2) design
    d = np.asarray(trained.designer(unseen))
    np.testing.assert_allclose(d[:, :2], np.array([g.design[:2] for g in truths]), atol=0.02)


def test_training_curve_and_evaluation_count(trained):
    chex.assert_shape(trained.curve, (300,))
    assert trained.n_evals == 300 * 32
    assert np.all(np.isfinite(trained.curve))
    assert np.mean(trained.curve[-50:]) > np.mean(trained.curve[:50])  # the reward went up


@pytest.fixture(scope="module")
def loss_and_grads(trained):
    """``{output: (value, grads)}`` of the training loss for every output map, in one compiled
    program (the designer, the problem and the tasks are its arguments)."""
    problem = BASE.replace(space=am.OrderedSpace())
    designers = tuple(trained.designer.replace(output=o) for o in am.OUTPUTS)
    # tasks inside the family, and tasks far outside it (outputs beyond the bounds: clipped)
    tasks = jm.Ellipse(jnp.array([0.40, 0.36, 2.0, 0.01]), jnp.array([0.25, 0.27, 1.5, 0.005]))

    @quick_jit
    def value_and_grads(designers, problem, tasks):
        return [jax.value_and_grad(lambda p, d=d: am.loss(d.replace(params=p), problem, tasks))(d.params)
                for d in designers]

    return dict(zip(am.OUTPUTS, value_and_grads(designers, problem, tasks)))


@pytest.mark.parametrize("output", am.OUTPUTS)
def test_gradient_of_the_training_loss_is_finite(loss_and_grads, output):
    value, grads = loss_and_grads[output]
    assert np.isfinite(value)
    assert all(np.all(np.isfinite(g)) for g in jax.tree_util.tree_leaves(grads))
    assert any(np.any(g != 0) for g in jax.tree_util.tree_leaves(grads))


def test_clip_output_reaches_a_bound_exactly():
    # circles of R <= 0.6 have their optimum on the L2 = 0.05 bound (box and hybrid reward). The
    # fine-tuning phase has the main phase's steps and batch, so both phases run one compiled
    # program (its learning rates are traced data).
    family = am.CircleFamily(radius=(0.35, 0.45))
    out = am.amortize(family, steps=200, batch=16, widths=(8,), lr=1e-2, finetune_steps=200, finetune_batch=16)
    tasks = sample(family, jax.random.PRNGKey(1), 3)
    d = np.asarray(design(out.designer, tasks))
    truths = [optimum(BASE.replace(task=cx.task_at(tasks, i)), resolution=101, x64=True) for i in range(3)]
    assert all(g.design[1] == pytest.approx(0.05, abs=1e-9) for g in truths)  # the truth is on the bound
    np.testing.assert_allclose(d[:, 1], 0.05, atol=1e-7)
    chex.assert_shape(out.curve, (400,))  # both phases
    assert out.n_evals == 200 * 16 + 200 * 16


# ---------------------------------------------------------------------------------------------
# Warm-started L-BFGS
# ---------------------------------------------------------------------------------------------
def test_warm_lbfgs_from_the_centre_is_the_gradient_method():
    problem = BASE.replace(task=jm.Ellipse(0.38, 0.22))
    # 30 evaluations: the count of the designer's warm start below (one compiled warm_lbfgs)
    res = jm.optimize("gradient", problem, seeds=(0,), budget=30)
    actions, rewards = am.warm_lbfgs(problem, jnp.zeros(3), 30)
    np.testing.assert_allclose(rewards, np.asarray(res.rewards)[0], rtol=1e-5)  # float32, two programs
    chex.assert_shape(actions, (30, 3))


def test_warm_lbfgs_from_a_designer_starts_at_its_answer(trained, unseen, truths):
    problem = BASE.replace(task=cx.task_at(unseen, 0))
    start = np.asarray(box_action(trained.designer, cx.task_at(unseen, 0)))
    actions, rewards = (np.asarray(x) for x in am.warm_lbfgs(problem, start, 30))
    np.testing.assert_allclose(actions[0, :2], start[:2], atol=1e-5)
    assert float(np.max(rewards)) >= float(rewards[0])
    best = score(problem, actions[int(np.argmax(rewards))])
    assert truths[0].reward - best < 1e-5  # L-BFGS from there finds the task's own optimum
    assert am.evals_to_gap(rewards, truths[0].reward, 1.0) == 1


# ---------------------------------------------------------------------------------------------
# Bad arguments
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, name", [
    (dict(space="polar"), "space"), (dict(kind="best"), "kind"), (dict(steps=0), "steps"),
    (dict(batch=-3), "batch"), (dict(widths=()), "widths"), (dict(lr=-1.0), "lr"),
    (dict(output="relu"), "output"), (dict(final_lr_ratio=2.0), "final_lr_ratio"),
])
def test_bad_arguments_raise_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        am.amortize(FAMILY, **kwargs)


def test_family_must_be_a_family():
    with pytest.raises(TypeError, match="family"):
        am.amortize(jm.Ellipse(0.4, 0.25))


def test_lazy_export():
    assert jm.EllipseFamily is am.EllipseFamily and jm.amortize is am.amortize
    assert callable(jm.amortize)  # the module is callable as the function: jm.amortize(family, ...)
