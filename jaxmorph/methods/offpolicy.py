"""The off-policy agent loop on the one-step bandit, written once for SAC and DDPG.

An agent (:class:`Agent`) is its networks and optimisers (``init``), its exploratory ``act``, its
``update`` (its losses and their optimiser steps on one minibatch) and its ``greedy`` action.
:func:`make_method` puts around it what every off-policy agent does, as a
:class:`~jaxmorph.methods.core.Method`. One driver step is:

1. *draw* every random number of the step at once (:func:`~jaxmorph.methods.bandit.step_draws`):
   the action noise of ``episodes_per_step`` episodes and of ``updates_per_step`` updates, and
   random words for warm-up actions, task indices and minibatch rows;
2. *act*: each episode observes its task's context (a task pool draws the task uniformly);
   the first ``learning_starts`` episodes act uniformly at random in ``[-1, 1]^dim``, later ones
   by the agent's ``act``;
3. *reward and store*: ``problem`` scores the actions (one step, terminal) and the replay buffer
   keeps ``(obs, action, reward)``;
4. *learn*: once ``learning_starts`` episodes are stored, ``updates_per_step`` updates, each on a
   minibatch drawn with replacement (an unbatched ``lax.cond``: the episode count is the same for
   every seed), its rewards standardised (``standardize_rewards``); then the running average of
   the actor's parameters takes the new ones in (``greedy_average``).

Every episode is terminal, so a critic's target is the reward itself: no discount, no bootstrap,
no target network. GREEDY (``recommend``) is the agent's ``greedy`` action, of the averaged actor
(``greedy_average``) or the last one, for every task (``(dim,)`` for one task, ``(K, dim)`` for a
pool of ``K``, each scored on its own task).

:class:`OffPolicyConfig` holds the fields every off-policy agent's config has; ``lr`` is a pytree
leaf, the rest is static.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import optax

from jaxmorph import _checks
from jaxmorph.methods import bandit, core
from jaxmorph.methods.bandit import static
from jaxmorph.methods.buffer import Buffer, buffer_add, buffer_init, buffer_sample
from jaxmorph.problem import Problem

__all__ = [
    "OffPolicyConfig", "Agent", "State", "ActorCritic", "make_method", "init_actor_critic", "gradient_step",
    "policy_rows", "policy_action",
]


@struct.dataclass
class OffPolicyConfig:
    """The settings every off-policy agent has. Defaults: chosen so that GREEDY lands at the
    optimum (docs/rl.md); the paper's Table 5 values are ``preset="paper"``
    (:mod:`jaxmorph.presets`).

    Args:
      episodes: default budget (episodes = reward evaluations per seed). Paper: 5,000.
      batch_size: minibatch size per update. Paper: 256.
      lr: Adam learning rate of every network (a pytree leaf: it may be traced or swept).
      buffer_size: replay capacity (FIFO). Paper: 1e5; default 1,000 (the critics fit the data
        near the current policy).
      widths: hidden layer widths of actor and critics. Not in the paper; default (64, 64).
      activation: hidden-layer activation, ``"relu"`` (default, SB3's), ``"tanh"`` or ``"elu"``.
      learning_starts: episodes with uniformly random actions before the first update (default
        256: one minibatch worth of data).
      episodes_per_step: episodes collected with the same policy before each round of updates
        (SB3's ``train_freq``; default 1 = the paper's protocol).
      updates_per_step: gradient updates after each step's episodes (SB3's ``gradient_steps``;
        default 1). ``episodes_per_step=k, updates_per_step=1`` makes k times fewer updates.
      dedupe_obs: on a single task every minibatch row has the same observation, so each update
        evaluates the actor on one row and broadcasts it, and the critics' first layer meets the
        observation on one row (:func:`policy_rows`, :class:`~jaxmorph.methods.nets.PartsDense`;
        the same loss and gradient up to float rounding, at 1/batch of the actor's FLOPs and of the
        critics' observation columns). Default True; False evaluates every row, as
        Stable-Baselines3 does. A task pool always uses every row.
      standardize_rewards: the critics fit each minibatch's rewards standardised (minus their
        mean, over their standard deviation; :func:`standardize`). Near the optimum the rewards
        the policy collects differ by about 1e-4 around 0.65: fitted to them raw, a critic places
        its maximum about 1e-2 off in the action; standardised, the variation it fits is of order
        one, and an affine map of a minibatch's targets moves no maximum. Default True; False
        (raw rewards) is the paper's and SB3's.
      greedy_average: GREEDY (and ``Result.extras["actor"]``) from an average of the actor's
        parameters over the learning steps: their mean over the first ``greedy_average`` steps,
        then an exponential average with weight ``1 / greedy_average`` per step. The actor
        jitters about the critics' maximum from update to update; the average does not.
        Training is the same. Default 100; 0 takes the last parameters (the paper's and SB3's).
    """

    episodes: int = static(5000)
    batch_size: int = static(256)
    lr: float = 3e-4
    buffer_size: int = static(1000)
    widths: tuple[int, ...] = static((64, 64))
    activation: str = static("relu")
    learning_starts: int = static(256)
    episodes_per_step: int = static(1)
    updates_per_step: int = static(1)
    dedupe_obs: bool = static(True)
    standardize_rewards: bool = static(True)
    greedy_average: int = static(100)

    def __post_init__(self):
        object.__setattr__(self, "widths", bandit.check_widths("widths", self.widths))
        for name in ("episodes", "batch_size", "buffer_size", "episodes_per_step", "updates_per_step"):
            _checks.check_int(name, getattr(self, name), minimum=1)
        _checks.check_int("learning_starts", self.learning_starts, minimum=0)
        _checks.check_int("greedy_average", self.greedy_average, minimum=0)
        bandit.check_bool("dedupe_obs", self.dedupe_obs)
        bandit.check_bool("standardize_rewards", self.standardize_rewards)
        _checks.check_choice("activation", self.activation, tuple(bandit.ACTIVATIONS))
        bandit.check_real("lr", self.lr, low=0.0, low_open=True)


class Agent(NamedTuple):
    """An off-policy agent, apart from the loop :func:`make_method` puts around it.

    Attributes:
      name: the method's name.
      init: ``(key, problem, obs (1, obs_dim)) -> params``: networks and optimiser states.
      act: ``(params, problem, obs (n, obs_dim), eps (n, dim)) -> actions (n, dim)`` in
        ``[-1, 1]``, the exploratory actions (``eps`` standard normal).
      update: ``(params, problem, (obs, action, reward), eps (update_noise, dim)) -> params``: one
        update on a minibatch; ``obs`` has one row on a single task (:func:`policy_rows`).
      greedy: ``(policy_params, problem, obs (..., obs_dim)) -> actions (..., dim)``: the
        deterministic action (GREEDY) of the policy's parameters.
      policy: ``params -> policy_params``: the parameters ``greedy`` takes (the actor's).
      extras: ``(params, policy_params) -> dict``, exported in ``Result.extras`` (per seed);
        ``policy_params`` are the parameters GREEDY comes from.
      update_noise: rows of standard normals each update draws (0: none).
    """

    name: str
    init: Callable
    act: Callable
    update: Callable
    greedy: Callable
    policy: Callable
    extras: Callable
    update_noise: int = 0


@struct.dataclass
class State:
    params: Any  # the agent's networks and optimiser states
    buffer: Buffer
    episodes: jax.Array  # episodes done (int32; the same for every seed)
    policy_avg: Any  # the running average of the policy's parameters (greedy_average > 0; else None)


@struct.dataclass
class ActorCritic:
    actor: Any  # actor parameters
    critic: Any  # critic parameters
    actor_opt: Any  # their optimiser states
    critic_opt: Any


def init_actor_critic(key, actor, critic, obs: jax.Array, dim: int, tx) -> ActorCritic:
    """Initial parameters of ``actor(obs)`` and ``critic(obs, action)`` (one random draw:
    :func:`~jaxmorph.methods.bandit.init_mlp_params`) and their states of optimiser ``tx``;
    ``obs`` is one row ``(1, obs_dim)``."""
    actor_params, critic_params = bandit.init_mlp_params(
        key, (actor, (obs,)), (critic, (obs, jnp.zeros((1, dim), obs.dtype)))
    )
    return ActorCritic(actor_params, critic_params, tx.init(actor_params), tx.init(critic_params))


def gradient_step(tx, loss: Callable, params, opt_state):
    """One step of optimiser ``tx`` on ``loss(params)``: the new ``(params, opt_state)``."""
    updates, opt_state = tx.update(jax.grad(loss)(params), opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def standardize(reward: jax.Array) -> jax.Array:
    """``(reward - mean) / std`` over the minibatch (``std`` taken as 1 where it is 0)."""
    sd = jnp.std(reward)
    return (reward - jnp.mean(reward)) / jnp.where(sd > 0, sd, jnp.ones_like(sd))


def policy_rows(problem: Problem, obs: jax.Array, dedupe: bool = True) -> jax.Array:
    """The observations an update evaluates the policy (and the critics' observation columns) on.

    A single task's minibatch holds its one context in every row, so the policy's output is the
    same on every row: with ``dedupe`` it is computed on one row and broadcast against the
    per-row noise and actions (reverse-mode differentiation sums the rows' gradients back into
    that one evaluation). The critics take this one row beside every row's action
    (:class:`~jaxmorph.methods.nets.PartsDense`). The loss and its gradient are the per-row ones
    up to float rounding. A task pool keeps every row (the rows differ).
    """
    if dedupe and bandit.n_tasks(problem) is None:
        return obs[:1]
    return obs


def make_method(agent: Agent, config: OffPolicyConfig) -> core.Method:
    """``agent`` in the off-policy loop (module docstring) as a :class:`~jaxmorph.methods.core.Method`."""
    n_episodes, n_updates, batch = config.episodes_per_step, config.updates_per_step, config.batch_size
    first_learning_step = max(1, -(-config.learning_starts // n_episodes))  # 1-based

    def init(key, problem):
        bandit.n_tasks(problem)  # validates a pool's batch shape
        obs = bandit.first_context(problem)[None]
        params = agent.init(key, problem, obs)
        state = State(
            params=params,
            buffer=buffer_init(config.buffer_size, obs.shape[-1], problem.dim, obs.dtype),
            episodes=jnp.zeros((), jnp.int32),
            policy_avg=agent.policy(params) if config.greedy_average else None,
        )
        return state, core.Evals(jnp.zeros((0, problem.dim), obs.dtype), jnp.zeros((0,), obs.dtype))

    def step(state: State, key, problem):
        # -- randomness, in two draws (each random-number call costs XLA compile time): normals for
        #    the episodes and the updates; words for random actions, tasks and minibatch rows
        dim, dtype = problem.dim, state.buffer.reward.dtype
        noise = agent.update_noise
        normal, bits = bandit.step_draws(
            key, (n_episodes + n_updates * noise, dim), n_episodes * (dim + 1) + n_updates * batch, dtype
        )
        eps_act, eps_update = normal[:n_episodes], normal[n_episodes:].reshape(n_updates, noise, dim)
        u_act = bandit.uniform_from_bits(bits[: n_episodes * dim], dtype).reshape(n_episodes, dim)
        bits_task = bits[n_episodes * dim : n_episodes * (dim + 1)]
        bits_update = bits[n_episodes * (dim + 1) :].reshape(n_updates, batch)

        # -- act: uniform random until learning_starts episodes are done, then the agent's action
        idx, obs = bandit.observe(bits_task, problem)
        warmup = state.episodes + jnp.arange(n_episodes) < config.learning_starts
        actions = jnp.where(warmup[:, None], 2.0 * u_act - 1.0, agent.act(state.params, problem, obs, eps_act))

        # -- reward (one step, terminal) and store
        rewards = bandit.episode_rewards(problem, idx, actions)
        buffer = buffer_add(state.buffer, obs, actions, rewards)
        episodes = state.episodes + n_episodes

        # -- learn (an unbatched cond: the episode count is the same for every seed)
        def one_update(params, draws):
            rows, eps = draws
            obs_b, action_b, reward_b = buffer_sample(buffer, rows)
            if config.standardize_rewards:
                reward_b = standardize(reward_b)
            minibatch = (policy_rows(problem, obs_b, config.dedupe_obs), action_b, reward_b)
            return agent.update(params, problem, minibatch, eps)

        def learn(params):
            if n_updates == 1:
                return one_update(params, (bits_update[0], eps_update[0]))
            return jax.lax.scan(lambda p, d: (one_update(p, d), None), params, (bits_update, eps_update))[0]

        learning = episodes >= config.learning_starts
        if not config.greedy_average:
            params = jax.lax.cond(learning, learn, lambda p: p, state.params)
            return State(params, buffer, episodes, None), core.Evals(actions, rewards)

        def learn_and_average(carry):
            params = learn(carry[0])
            # the mean of the policies since learning began, then an exponential average over the
            # last greedy_average steps
            steps = episodes // n_episodes - first_learning_step + 1  # learning steps so far
            weight = jnp.maximum(1.0 / steps, 1.0 / config.greedy_average)
            avg = jax.tree_util.tree_map(
                lambda a, p: a + weight.astype(a.dtype) * (p - a), carry[1], agent.policy(params)
            )
            return params, avg

        params, avg = jax.lax.cond(learning, learn_and_average, lambda c: c, (state.params, state.policy_avg))
        return State(params, buffer, episodes, avg), core.Evals(actions, rewards)

    def greedy_params(state: State):
        return state.policy_avg if config.greedy_average else agent.policy(state.params)

    def recommend(state: State, problem):
        return agent.greedy(greedy_params(state), problem, bandit.all_contexts(problem))

    return core.Method(
        name=agent.name,
        init=init,
        step=step,
        recommend=recommend,
        evals_per_step=n_episodes,
        init_evals=0,
        default_budget=config.episodes,
        config=config,
        extras=lambda state, problem: agent.extras(state.params, greedy_params(state)),
        pools=True,
        compile_for="throughput",  # training runs 23-30% faster with XLA's default emitters (docs/cache.md)
    )


def policy_action(params, context: jax.Array, activation: str, action: Callable) -> jax.Array:
    """A trained actor's action for task context(s), over any leading seed axes of ``params``.

    Args:
      params: actor parameters (``result.extras["actor"]``, with or without its seed axis), or
        the whole ``extras`` dict.
      context: task context(s) ``(..., obs_dim)``.
      activation: the hidden activation the actor was trained with (the widths are read off
        ``params``).
      action: ``(widths, out_units, activation_fn) -> ((params, obs) -> actions)``.
    """
    params = params.get("actor", params)
    widths, out, lead = bandit.mlp_shape(params)
    fn = action(widths, out, bandit.ACTIVATIONS[activation])
    act = lambda p: fn(p, jnp.asarray(context))  # noqa: E731
    for _ in range(lead):
        act = jax.vmap(act)
    return act(params)
