"""A Brax environment for a :class:`~jaxmorph.problem.Problem`, so Brax's own trainers run on it.

This module imports ``brax`` (the ``brax`` extra: ``pip install -e ".[brax]"``); ``import jaxmorph``
never does. :class:`MorphologyEnv` is the paper's single-step contextual bandit (Section 4.1) as a
``brax.envs.Env``:

* ``reset(rng)`` -> a ``brax.envs.State`` whose observation is the task context
  (:meth:`~jaxmorph.tasks.Task.context`: kind one-hot, two size parameters, centre). For a task
  pool (a task of batch shape ``(K,)``, :mod:`jaxmorph.contextual`) reset draws a task uniformly
  from ``rng``;
* ``step(state, action)`` -> reward ``problem(action)`` (the one reward evaluation, on the task
  the observation described), ``done = 1``: every episode is one step, terminal, never truncated;
* ``state.metrics`` carries the design, one metric per component (:attr:`MorphologyEnv.design_names`:
  ``L1``, ``L2``, ``theta2`` for the 2R spaces; ``L1`` .. ``Ln`` and the offsets ``o2`` .. ``on`` for
  an :class:`~jaxmorph.arms.NLinkSpace`), the ``coverage`` of the step and ``action_clipped`` (see
  below), so Brax's evaluator reports ``eval/episode_L1`` etc. beside ``eval/episode_reward``;
  ``state.info`` carries ``design`` (design size,), ``action`` (dim,) and ``task_index``.

Actions: the map is the paper's tanh box, exactly as jaxmorph's own agents use it. Brax's PPO and
SAC policies (``NormalTanhDistribution``) already squash their Gaussian sample with ``tanh``, so the
action the environment receives lies in ``[-1, 1]^dim``, which is where jaxmorph's agents are
after their own ``tanh``; the environment then applies the problem's space unchanged
(:class:`~jaxmorph.spaces.BoxSpace`: ``design = low + (action + 1) / 2 * (high - low)``, linear),
so a Brax policy and a jaxmorph agent that output the same squashed action get the same design and
reward. An action outside ``[-1, 1]`` (Brax's trainers never send one; a hand-written caller might)
is **clipped** to the box before the map, and ``metrics["action_clipped"]`` counts the components
that were clipped (0 for every Brax trainer step: ``eval/episode_action_clipped`` shows it).

Brax's trainers take it unchanged (inside :func:`brax_compat` on a JAX without
``jax.device_put_replicated``, see below)::

    from brax.training.agents.ppo import train as ppo
    env = MorphologyEnv(jm.problems.paper("ellipse"))
    with brax_compat():
        make_policy, params, metrics = ppo.train(env, num_timesteps=..., episode_length=1, ...)
    policy_design(make_policy, params, env.problem).design      # the trained policy's design

Task pools and Brax's auto-reset: Brax's default training wrapper (``brax.envs.training.wrap``)
resets a finished episode to the *first* state it ever saw (``AutoResetWrapper`` caches the first
observation), so each of the ``num_envs`` parallel environments keeps the task it drew at reset
until the trainer resets the environments again (PPO's ``num_resets_per_eval``). Observation and
reward always stay consistent (the environment keeps its task index across steps), but to draw a
fresh task for *every* episode, as :mod:`jaxmorph.methods.bandit` does, pass
``wrap_env_fn=jaxmorph.envs.wrap`` to ``ppo.train`` / ``sac.train``. For a single task the two are
identical.

The environment is registered with Brax as ``"jaxmorph"``:
``brax.envs.get_environment("jaxmorph", problem=...)``.

Compatibility: brax 0.14.2's trainers (``ppo.train``, ``sac.train``, ``brax.training.pmap``) call
``jax.device_put_replicated``, which JAX 0.10 no longer provides (google/brax issue 671), so on a
current JAX they fail before training starts. Inside ``with brax_compat():`` that one name exists,
*only if JAX lacks it*, as ``flax.jax_utils.replicate`` (flax's public in-line definition of it: a
stack of copies placed with a ``NamedSharding`` over the devices) on a mesh axis named ``"i"``, and
it is removed again on exit. Importing this module changes nothing in JAX.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Any, Callable, Iterator, NamedTuple, Optional

import jax
import jax.numpy as jnp
from flax import jax_utils as _flax_jax_utils
from brax import envs as brax_envs
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers import training as brax_training

from jaxmorph import contextual
from jaxmorph.problem import Problem
from jaxmorph.problem import paper as _paper

__all__ = [
    "MorphologyEnv", "RedrawTaskWrapper", "wrap", "policy_design", "PolicyDesign", "ENV_NAME",
    "brax_compat",
]

#: The name under which :class:`MorphologyEnv` is registered with ``brax.envs``.
ENV_NAME = "jaxmorph"

#: The pmap axis name of brax's trainers (``_PMAP_AXIS_NAME`` in ``brax.training.agents.*.train``).
_BRAX_PMAP_AXIS = "i"

#: Brax's State is float32 throughout (its trainers strip weak types and build float32 buffers).
_DTYPE = jnp.float32


class MorphologyEnv(Env):
    """A :class:`~jaxmorph.problem.Problem` as a one-step ``brax.envs.Env``.

    Args:
      problem: the problem (default: the paper's ellipse, ``jm.problems.paper("ellipse")``). Its
        task may be a pool of batch shape ``(K,)``; reset then draws a task uniformly.

    Attributes:
      problem: the wrapped problem.
      n_tasks: ``K`` for a pool, ``None`` for a single task.
      design_names: the names of the design's components, its metrics in ``state.metrics``.
    """

    def __init__(self, problem: Optional[Problem] = None):
        if problem is None:
            problem = _paper("ellipse")
        if not isinstance(problem, Problem):
            raise TypeError(f"problem must be a jaxmorph.Problem, got {problem!r} ({type(problem).__name__})")
        k = contextual.pool_size(problem.task)  # raises for a batch shape other than () or (K,)
        self.problem = problem
        self.n_tasks = k if k else None
        self._contexts = jnp.asarray(problem.task.context(), _DTYPE)
        self.design_names = _design_names(problem)

    def __repr__(self):
        pool = "" if self.n_tasks is None else f", pool of {self.n_tasks} tasks"
        return f"MorphologyEnv({self.problem!r}{pool})"

    # -- the brax.envs.Env API ------------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return int(self._contexts.shape[-1])

    @property
    def action_size(self) -> int:
        return int(self.problem.dim)

    @property
    def backend(self) -> str:
        """No physics pipeline: the "dynamics" is one closed-form reward evaluation."""
        return "jaxmorph"

    def reset(self, rng: jax.Array) -> State:
        """A fresh episode: the task (drawn from ``rng`` for a pool) and its context."""
        idx = self.draw_task(rng)
        zero = jnp.zeros((), _DTYPE)
        info = {
            "task_index": idx,
            "design": jnp.zeros((len(self.design_names),), _DTYPE),
            "action": jnp.zeros((self.action_size,), _DTYPE),
        }
        metrics = {**{name: zero for name in self.design_names}, "coverage": zero, "action_clipped": zero}
        return State(
            pipeline_state=None, obs=self.context(idx), reward=zero, done=zero, metrics=metrics, info=info
        )

    def step(self, state: State, action: jax.Array) -> State:
        """Reward the design of ``action`` on the state's task; the episode ends (``done = 1``)."""
        shape = tuple(jnp.shape(action))
        if shape != (self.action_size,):
            raise ValueError(
                f"action must have shape ({self.action_size},) for {type(self.problem.space).__name__} "
                f"(one environment; Brax's VmapWrapper batches), got shape {shape}"
            )
        action = jnp.asarray(action, _DTYPE)
        n_clipped = jnp.sum(jnp.abs(action) > 1.0).astype(_DTYPE)  # reported, never silent
        action = jnp.clip(action, -1.0, 1.0)
        idx = state.info["task_index"]
        problem = self.problem_at(idx)
        design = problem.design(action)
        terms = problem.terms(action)
        reward = problem(action).astype(_DTYPE)  # the problem's own reward (a RobustProblem's, say)
        design = design.astype(_DTYPE)
        metrics = {  # keep what wrappers added (EvalWrapper keeps "reward" there)
            **state.metrics, **{name: design[i] for i, name in enumerate(self.design_names)},
            "coverage": jnp.asarray(terms.coverage, _DTYPE), "action_clipped": n_clipped,
        }
        info = {**state.info, "design": design, "action": action}
        return state.replace(
            obs=self.context(idx), reward=reward, done=jnp.ones((), _DTYPE), metrics=metrics, info=info
        )

    # -- helpers ---------------------------------------------------------------------------------

    def draw_task(self, rng: jax.Array) -> jax.Array:
        """A uniformly drawn task index (``int32``; always 0 for a single task)."""
        if self.n_tasks is None:
            return jnp.zeros((), jnp.int32)
        return jax.random.randint(rng, (), 0, self.n_tasks, jnp.int32)

    def context(self, idx: jax.Array) -> jax.Array:
        """The observation for task ``idx`` (shape ``(observation_size,)``)."""
        return self._contexts if self.n_tasks is None else self._contexts[idx]

    def problem_at(self, idx: jax.Array) -> Problem:
        """The problem restricted to task ``idx`` of the pool (the problem itself for one task)."""
        if self.n_tasks is None:
            return self.problem
        return self.problem.replace(task=contextual.task_at(self.problem.task, idx))


def _design_names(problem: Problem) -> tuple[str, ...]:
    """Names of the design components: (L1, L2, theta2) for the 2R spaces, L1..Ln[, o2..on] for n links."""
    size = jax.eval_shape(problem.design, jax.ShapeDtypeStruct((problem.dim,), _DTYPE)).shape[-1]
    n = getattr(problem.space, "n", None)  # NLinkSpace: n link lengths, then n - 1 joint offsets
    if n is None:
        return ("L1", "L2", "theta2")[:size] if size <= 3 else tuple(f"d{i}" for i in range(size))
    return tuple(f"L{i + 1}" for i in range(n)) + tuple(f"o{i + 2}" for i in range(size - n))


class RedrawTaskWrapper(Wrapper):
    """Brax's ``AutoResetWrapper``, except that a finished episode starts on a *newly drawn* task.

    Wraps a batched (vmapped) :class:`MorphologyEnv`. Brax's own auto-reset restores the first
    observation an environment ever had; for a task pool this wrapper instead draws a task
    uniformly for every new episode (from a per-environment key kept in ``info["redraw_key"]``),
    so one training run sees the whole pool, as the jaxmorph agents do.
    """

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        # a key per environment, independent of the one reset drew the first task from
        state.info["redraw_key"] = jax.vmap(lambda k: jax.random.fold_in(k, 1))(rng)
        return state

    def step(self, state: State, action: jax.Array) -> State:
        base = self.env.unwrapped
        if not isinstance(base, MorphologyEnv):
            raise TypeError(f"RedrawTaskWrapper wraps a MorphologyEnv, got {type(base).__name__}")
        if "steps" in state.info:  # as AutoResetWrapper: a new episode starts its step count at 0
            state.info.update(steps=jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"]))
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        keys = jax.vmap(jax.random.split)(state.info["redraw_key"])
        new_idx = jax.vmap(base.draw_task)(keys[:, 1])
        done = state.done.astype(bool)
        idx = jnp.where(done, new_idx, state.info["task_index"])
        obs = jax.vmap(base.context)(idx)
        state.info.update(task_index=idx, redraw_key=keys[:, 0])
        return state.replace(obs=obs)


def wrap(
    env: Env,
    episode_length: int = 1,
    action_repeat: int = 1,
    randomization_fn: Optional[Callable] = None,
) -> Wrapper:
    """``brax.envs.training.wrap`` with :class:`RedrawTaskWrapper` in place of Brax's auto-reset.

    Pass it as ``wrap_env_fn=jaxmorph.envs.wrap`` to ``ppo.train`` / ``sac.train`` to draw a new
    pool task for every episode. The signature is Brax's.
    """
    if randomization_fn is not None:
        raise ValueError(f"randomization_fn is not supported by MorphologyEnv (no brax System), got {randomization_fn!r}")
    env = brax_training.VmapWrapper(env)
    env = brax_training.EpisodeWrapper(env, episode_length, action_repeat)
    return RedrawTaskWrapper(env)


class PolicyDesign(NamedTuple):
    """What a trained policy proposes: ``action (..., dim)``, ``design (..., design size)``, ``reward (...)``."""

    action: jax.Array
    design: jax.Array
    reward: jax.Array


def policy_design(
    make_policy: Callable, params: Any, problem: Problem | MorphologyEnv | None = None,
    deterministic: bool = True, key: Optional[jax.Array] = None,
) -> PolicyDesign:
    """The design a trained Brax policy proposes for the problem's task (each task of a pool).

    Args:
      make_policy, params: what ``brax.training.agents.ppo.train`` / ``sac.train`` return (their
        first two outputs).
      problem: the problem (or the :class:`MorphologyEnv`) the policy was trained on; default the
        paper's ellipse.
      deterministic: use the policy's mode (its GREEDY design); ``False`` samples an action.
      key: PRNG key for a sampled action (default ``PRNGKey(0)``).

    Returns:
      :class:`PolicyDesign`: the action (clipped to ``[-1, 1]`` as the environment does), the design
      and its reward, with a leading ``(K,)`` axis for a pool.
    """
    if isinstance(problem, MorphologyEnv):
        problem = problem.problem
    problem = _paper("ellipse") if problem is None else problem
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem or MorphologyEnv, got {problem!r}")
    key = jax.random.PRNGKey(0) if key is None else key

    @jax.jit  # one compile for the policy and the reward (eagerly, each op would compile alone)
    def run(params, problem, key):
        policy = make_policy(params, deterministic=deterministic)

        def act(contexts):
            action, _ = policy(jnp.asarray(contexts, _DTYPE), key)
            return jnp.clip(action, -1.0, 1.0)  # a no-op for brax's tanh-squashed policies

        action, reward = contextual.evaluate_policy(act, problem)
        return PolicyDesign(action=action, design=problem.design(action), reward=reward)

    return run(params, problem, key)


_compat_lock = threading.Lock()
_compat_depth = 0  # nested or concurrent brax_compat() blocks that installed the shim


@contextlib.contextmanager
def brax_compat() -> Iterator[None]:
    """Within the block, ``jax.device_put_replicated`` exists, for brax's trainers.

    On a JAX that has it, nothing changes. On one that lacks it (JAX >= 0.10) it is set to
    ``flax.jax_utils.replicate(tree, devices)`` on brax's pmap axis (the same contract: a leading
    axis of one copy per device, sharded over ``devices``) and removed when the last open block
    exits; blocks may nest and run in several threads.
    """
    global _compat_depth
    with _compat_lock:
        if _compat_depth == 0 and hasattr(jax, "device_put_replicated"):
            installed = False
        else:
            if _compat_depth == 0:
                jax.device_put_replicated = _device_put_replicated
            _compat_depth += 1
            installed = True
    try:
        yield
    finally:
        if installed:
            with _compat_lock:
                _compat_depth -= 1
                if _compat_depth == 0:
                    del jax.device_put_replicated


def _device_put_replicated(x: Any, devices) -> Any:
    """``jax.device_put_replicated`` as flax defines it in line, on a mesh axis named ``"i"``.

    ``"i"`` is the pmap axis name of brax's trainers, so the replicated training state carries the
    sharding that their pmapped epochs return: the first epoch's inputs then match its outputs and
    the epoch compiles once, not twice (the mesh's axis name is part of the sharding JAX caches on).
    """
    return _flax_jax_utils.replicate(x, devices, axis_name=_BRAX_PMAP_AXIS)


brax_envs.register_environment(ENV_NAME, MorphologyEnv)
