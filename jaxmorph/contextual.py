"""Contextual mode: task distributions, task pools, and scoring a policy on unseen tasks.

The paper's RL agents observe the task context ``task.context()`` (kind one-hot, two size
parameters, centre), so one policy can be trained on a *distribution* of tasks and then asked for a
design for a task it has never seen, with no further reward evaluations. This module holds the
pieces that are not specific to one agent:

* a **task pool** is simply a batched task (``Ellipse(a=jnp.array([...]), b=jnp.array([...]))``,
  batch shape ``(K,)``); :func:`pool_size` and :func:`task_at` index it (the RL agents draw a task
  per episode with ``task_at(pool, idx)``);
* :func:`random_ellipses` samples such a pool;
* :func:`evaluate_policy` scores a policy's designs on a pool of tasks, each on its own task;
* :func:`baseline_designs` gives the paper's closed-form baselines (equal-dex and band-match,
  Section 5.2's settings table) for a task or a pool, and :func:`heuristic_actions` the same as
  actions of the tanh box;
* :func:`ground_truths` runs :func:`jaxmorph.ground_truth.optimum` for each task of a pool.

One thing to know when training a policy on a distribution: the reward is symmetric in L1 <-> L2,
so every task has two mirror optima, and a Gaussian policy whose mean is a smooth function of the
context must pick the same mirror everywhere. Where it picks L1 > L2 in one region of task space
and L1 < L2 in another, the tasks in between get L1 ~ L2, a poor design. A design space with the
symmetry quotiented out (L1 >= L2) removes it; ``benchmarks/contextual.py`` measures both.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, _random
from jaxmorph.problem import Problem
from jaxmorph.spaces import BoxSpace
from jaxmorph.tasks import Ellipse, Points, Task

__all__ = [
    "pool_size", "task_at", "random_ellipses", "evaluate_policy", "baseline_designs", "heuristic_actions",
    "ground_truths",
]


def pool_size(task: Task) -> int:
    """``K`` for a pool of batch shape ``(K,)``; 0 for a single task (batch shape ``()``)."""
    shape = tuple(task.batch_shape)
    if len(shape) > 1:
        raise ValueError(f"a task pool must have batch shape (K,), got {shape}")
    return int(shape[0]) if shape else 0


def task_at(task: Task, index) -> Task:
    """Task(s) ``index`` of a pool: an int gives one task, an int array of shape ``(n,)`` a pool of
    ``n`` tasks (leaves broadcast to the pool's batch shape first, so a shared scalar parameter
    such as ``b=0.25`` works). Works under ``jit``/``vmap`` with a traced ``index``."""
    shape = tuple(task.batch_shape)
    if len(shape) != 1:
        raise ValueError(f"task_at needs a pool of batch shape (K,), got {shape}")
    picked = {}
    for f in dataclasses.fields(task):
        x = getattr(task, f.name)
        if x is None:
            continue
        x = jnp.asarray(x)  # the trailing axes of one task's leaf: a path's (n, 2), a centre's (2,)
        tail = x.shape[-2:] if isinstance(task, Points) else (2,) if f.name == "center" else ()
        picked[f.name] = jnp.broadcast_to(x, shape + tail)[index]
    return task.replace(**picked)


def _check_range(name, r):
    lo, hi = (float(v) for v in r)
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"{name} must be (low, high) with 0 < low < high, got {tuple(r)!r}")
    return lo, hi


def random_ellipses(key: jax.Array, n: int, a_range=(0.30, 0.50), b_range=(0.15, 0.30)) -> Ellipse:
    """A pool of ``n`` centred ellipses with ``a ~ U(a_range)`` and ``b ~ U(b_range)`` (independent).

    Args:
      key: PRNG key.
      n: pool size.
      a_range, b_range: ``(low, high)`` in metres, ``0 < low < high``.

    Returns:
      An :class:`~jaxmorph.tasks.Ellipse` of batch shape ``(n,)``.
    """
    n = _checks.check_int("n", n)
    a_lo, a_hi = _check_range("a_range", a_range)
    b_lo, b_hi = _check_range("b_range", b_range)
    ka, kb = _random.split(key)
    a = _random.uniform(ka, (n,), minval=a_lo, maxval=a_hi)
    b = _random.uniform(kb, (n,), minval=b_lo, maxval=b_hi)
    return Ellipse(a, b)


def evaluate_policy(act: Callable, problem: Problem, tasks: Task | None = None):
    """A policy's designs for each task of a pool, each rewarded on its own task.

    Args:
      act: ``contexts (K, obs_dim) -> actions (K, dim)``, e.g.
        ``lambda c: ppo.policy_action(params, c, config)``.
      problem: the problem whose reward, space and sample count are used.
      tasks: a pool of batch shape ``(K,)`` (default: ``problem.task``).

    Returns:
      ``(actions (K, dim), rewards (K,))``.
    """
    tasks = problem.task if tasks is None else tasks
    pool_size(tasks)
    actions = act(tasks.context())
    return actions, problem.replace(task=tasks)(actions)


def baseline_designs(tasks: Task) -> dict[str, jax.Array]:
    """The paper's closed-form baselines (Section 5.2) as designs ``(L1, L2, theta2)``, per task.

    * equal-dex: ``L1 = L2 = sqrt(E[r^2] / 2)``;
    * band-match: for the task's radial band ``[b, a]``, ``L1 = (a + b) / 2``, ``L2 = (a - b) / 2``;

    both with ``theta2 = pi / 2`` (which never enters the reward). Computed in JAX's default float
    type (float64 under ``jax.enable_x64``).

    Returns:
      ``{"equal-dex": designs (..., 3), "band-match": designs (..., 3)}`` for a task of batch
      shape ``...``.
    """
    l_eq = jnp.sqrt(tasks.mean_sq_radius() / 2)
    lo, hi = tasks.band()

    def design(l1, l2):
        l1, l2 = jnp.broadcast_arrays(jnp.asarray(l1), jnp.asarray(l2))
        return jnp.stack([l1, l2, jnp.full_like(l1, jnp.pi / 2)], axis=-1)

    return {"equal-dex": design(l_eq, l_eq), "band-match": design((hi + lo) / 2, (hi - lo) / 2)}


def heuristic_actions(problem: Problem, tasks: Task | None = None) -> dict[str, jax.Array]:
    """:func:`baseline_designs` as actions of the problem's tanh box, per task (default:
    ``problem.task``): ``{"equal-dex": actions (..., 3), "band-match": actions (..., 3)}``."""
    if not isinstance(problem.space, BoxSpace):
        raise ValueError(f"heuristic baselines need the BoxSpace, got {type(problem.space).__name__}")
    tasks = problem.task if tasks is None else tasks
    return {k: jnp.clip(problem.space.from_design(d), -1.0, 1.0) for k, d in baseline_designs(tasks).items()}


def ground_truths(problem: Problem, tasks: Task | None = None, **optimum_kw) -> list:
    """:func:`jaxmorph.ground_truth.optimum` for every task of a pool (a Python loop).

    ``optimum_kw`` go to ``optimum`` (e.g. ``resolution=201`` for a faster, coarser first grid; the
    zoom refinement still reaches ``tol``).
    """
    from jaxmorph import ground_truth

    tasks = problem.task if tasks is None else tasks
    k = pool_size(tasks)
    return [ground_truth.optimum(problem.replace(task=task_at(tasks, i)), **optimum_kw) for i in range(k)]
