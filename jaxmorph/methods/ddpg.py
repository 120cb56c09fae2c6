"""Deep Deterministic Policy Gradient (DDPG) for the single-step morphology bandit, as a
:class:`~jaxmorph.methods.core.Method`.

Lillicrap et al. (2016), in the form Stable-Baselines3 implements (TD3 without its tricks: one
critic, no policy delay, no target-policy smoothing), specialised to the paper's setting
(Section 4.1): observation = the task context, action = ``tanh(MLP(s))`` in ``(-1, 1)^dim``
(``problem.design`` maps it to the physical box), executed with Gaussian exploration noise
``N(0, noise_std^2)`` and clipped to ``[-1, 1]``, reward returned at once, every episode terminal.

Because every episode is terminal, the Bellman target ``r + gamma (1 - done) Q_targ(s',
mu_targ(s'))`` is just ``r``. The target actor and critic and ``tau`` are kept for fidelity with the
paper's Table 5 (both targets are Polyak-updated after every gradient step), but neither they nor
``gamma`` enter any loss: changing ``gamma`` or ``tau`` gives bit-identical runs (a test checks it).

One step of the driver is ``episodes_per_step`` episodes (default 1, the paper's protocol) followed
by ``updates_per_step`` gradient updates (default 1) once ``learning_starts`` episodes (uniformly
random actions) are in the buffer. Per update (SB3's order):

1. sample a minibatch ``(s, a, r)`` with replacement;
2. one Adam step on the critic for ``mean (Q(s, a) - r)^2``;
3. one Adam step on the actor for ``-mean Q(s, mu(s))`` (the updated critic). On a single task
   every row's ``s`` is the one context, so the mean is one row's value: with ``dedupe_obs`` (the
   default) it is computed on one row, the same loss and gradient at 1/batch of the cost;
4. Polyak update of the target critic and target actor with ``tau``.

The driver tracks BEST; GREEDY (:func:`recommend`) is the actor's output ``mu(s)`` (no noise).
``Result.extras`` holds the trained actor (``"actor"``) and critic (``"critic"``) parameters per
seed; use :func:`policy_action` to ask the trained policy for the design of any (unseen) task.

**Task pools (contextual mode).** If ``problem.task`` has a batch shape ``(K,)``, every episode
draws one of the K tasks uniformly, observes that task's context and is rewarded by that task
alone; GREEDY is then the policy's action for every task of the pool (``greedy_action`` of shape
``(S, K, dim)``, ``greedy_reward`` ``(S, K)``, each task scored on its own reward, as PPO does), and
:func:`policy_action` gives the action for any context.

**Memory.** The replay buffer takes ``buffer_size * (7 + dim + 1) * 4`` bytes per seed in float32:
4.4 MB at the paper's 1e5 rows and ``dim = 3``, so 128 seeds in one call take 563 MB (networks and
optimiser state add about 0.2 MB per seed at (64, 64)).

**Randomness** is drawn once per step (:func:`~jaxmorph.methods.bandit.step_draws`): each
random-number call costs XLA compile time. The numbers are ``jax.random``'s (threefry) exactly, from
an unrolled hash: a CPU lowers ``jax.random``'s as a rolled loop whose trips cost about 7% of a
(64, 64) SAC update.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from jaxmorph import _checks
from jaxmorph.methods import bandit, core, nets
from jaxmorph.methods.buffer import Buffer, buffer_add, buffer_init
from jaxmorph.methods.registry import register

__all__ = ["DDPGConfig", "DDPGState", "build", "explore", "policy_action", "sweep"]


# --------------------------------------------------------------------------------------------
# Config: a frozen dataclass; its numeric fields are pytree leaves (vmappable), the rest static.
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DDPGConfig(bandit.NumericConfig):
    """DDPG settings. Defaults: the paper's Table 5 where it gives a value, else stated here.

    ``NUMERIC`` fields (``lr``, ``noise_std``, ``tau``, ``gamma``) are the config's pytree leaves: a
    config holding arrays of them trains one agent per row under ``vmap`` (see :func:`sweep`).

    Args:
      episodes: default budget (episodes = reward evaluations per seed). Paper: 5,000.
      batch_size: minibatch size per update. Paper: 256.
      lr: Adam learning rate of actor and critic. Paper: 1e-3.
      gamma: discount. Paper: 0.99. Inert: every episode is terminal.
      buffer_size: replay capacity (FIFO). Paper: 1e5.
      tau: Polyak coefficient of the target networks. Paper: 0.005. Inert (module docstring).
      noise_std: standard deviation of the Gaussian exploration noise, in action units (the box
        ``[-1, 1]``). Not in the paper; default 0.1 (the common DDPG/TD3 choice).
      widths: hidden layer widths of actor and critic. Not in the paper; default (64, 64).
      activation: hidden-layer activation, ``"relu"`` (default, SB3's), ``"tanh"`` or ``"elu"``. A
        smooth critic locates a flat maximum much more precisely (on the circle, GREEDY within
        0.1-0.2 deg of 45 deg where ReLU's piecewise-linear critic is off by 1-2 deg at (32, 32)).
      learning_starts: episodes with uniformly random actions before the first update (default 256).
      episodes_per_step: episodes collected with the same policy before each round of updates
        (SB3's ``train_freq``; default 1 = the paper's protocol).
      updates_per_step: gradient updates after each step's episodes (SB3's ``gradient_steps``;
        default 1). ``episodes_per_step=k, updates_per_step=1`` makes k times fewer updates (faster,
        further from the paper's one update per episode).
      dedupe_obs: on a single task every minibatch row has the same observation, so each update
        evaluates the actor on one row and broadcasts it, and the critic's first layer meets the
        observation on one row (:func:`~jaxmorph.methods.bandit.policy_rows`,
        :class:`~jaxmorph.methods.nets.PartsDense`; the same loss and gradient up to float
        rounding, at 1/batch of the actor's FLOPs and of the critic's observation columns). Default
        True; False evaluates every row, as Stable-Baselines3 does (the benchmark's equal-work
        rows). A task pool always uses every row.
      progress_every: print a progress line every this many episodes (0: never).
    """

    episodes: int = 5000
    batch_size: int = 256
    lr: float = 1e-3
    gamma: float = 0.99
    buffer_size: int = 100_000
    tau: float = 0.005
    noise_std: float = 0.1
    widths: tuple[int, ...] = (64, 64)
    activation: str = "relu"
    learning_starts: int = 256
    episodes_per_step: int = 1
    updates_per_step: int = 1
    dedupe_obs: bool = True
    progress_every: int = 0

    NUMERIC = ("lr", "noise_std", "tau", "gamma")

    def __post_init__(self):
        object.__setattr__(self, "widths", bandit.check_widths("widths", self.widths))
        for name in ("episodes", "batch_size", "buffer_size", "episodes_per_step", "updates_per_step"):
            _checks.check_int(name, getattr(self, name), minimum=1)
        _checks.check_int("learning_starts", self.learning_starts, minimum=0)
        _checks.check_int("progress_every", self.progress_every, minimum=0)
        bandit.check_bool("dedupe_obs", self.dedupe_obs)
        _checks.check_choice("activation", self.activation, tuple(bandit.ACTIVATIONS))
        bandit.check_real("lr", self.lr, low=0.0, low_open=True)
        bandit.check_real("gamma", self.gamma, low=0.0, high=1.0)
        bandit.check_real("tau", self.tau, low=0.0, high=1.0)
        bandit.check_real("noise_std", self.noise_std, low=0.0)


class DDPGState(NamedTuple):
    actor: Any  # actor parameters
    critic: Any  # critic parameters
    actor_target: Any  # Polyak averages (kept for fidelity; never read by a loss)
    critic_target: Any
    actor_opt: Any
    critic_opt: Any
    buffer: Buffer
    episodes: jax.Array  # episodes done (int32; the same for every seed)
    best_reward: jax.Array  # best reward seen (for progress lines; BEST itself is the driver's)


def explore(actor: nets.DeterministicActor, params, obs: jax.Array, noise_std, eps: jax.Array) -> jax.Array:
    """The executed action ``clip(mu(s) + noise_std * eps, -1, 1)``, ``eps ~ N(0, 1)`` given (SB3's
    NormalActionNoise)."""
    return jnp.clip(actor.apply(params, obs) + noise_std * eps, -1.0, 1.0)


def policy_action(params, context: jax.Array, config: DDPGConfig | None = None) -> jax.Array:
    """The action ``mu(context)`` of a trained DDPG actor.

    Args:
      params: actor parameters, ``result.extras["actor"]`` (with its leading seed axis: the output
        then has one too) or one seed's slice of it; or the whole ``extras`` dict.
      context: task context(s) ``(..., 7)`` (``task.context()``), also of tasks never trained on.
      config: the training config, for its ``activation`` (the widths are read off ``params``);
        default: the default config's.

    Returns:
      Actions ``(..., dim)`` in ``(-1, 1)``; ``problem.design(action)`` is the design.
    """
    params = params.get("actor", params)
    widths, out, lead = bandit.mlp_shape(params)
    activation = bandit.ACTIVATIONS[(config or DDPGConfig()).activation]
    actor = nets.DeterministicActor(widths, out, activation)
    act = lambda p: actor.apply(p, jnp.asarray(context))  # noqa: E731
    for _ in range(lead):
        act = jax.vmap(act)
    return act(params)


# --------------------------------------------------------------------------------------------
# The method.
# --------------------------------------------------------------------------------------------


def build(config: DDPGConfig) -> core.Method:
    """DDPG as a :class:`~jaxmorph.methods.core.Method` (numeric fields may be traced: :func:`sweep`)."""
    act = bandit.ACTIVATIONS[config.activation]
    critic = nets.Critic(config.widths, act)
    tx = optax.adam(config.lr)
    n_episodes = config.episodes_per_step
    n_updates = config.updates_per_step

    def actor_for(problem):
        return nets.DeterministicActor(config.widths, problem.dim, act)

    def init(key, problem):
        bandit.n_tasks(problem)  # validates a pool's batch shape
        obs = bandit.first_context(problem)[None]
        dim = problem.dim
        actor_params, critic_params = bandit.init_mlp_params(
            key, (actor_for(problem), (obs,)), (critic, (obs, jnp.zeros((1, dim), obs.dtype)))
        )
        state = DDPGState(
            actor=actor_params,
            critic=critic_params,
            actor_target=actor_params,
            critic_target=critic_params,
            actor_opt=tx.init(actor_params),
            critic_opt=tx.init(critic_params),
            buffer=buffer_init(config.buffer_size, obs.shape[-1], dim, obs.dtype),
            episodes=jnp.zeros((), jnp.int32),
            best_reward=jnp.asarray(-jnp.inf, obs.dtype),
        )
        return state, core.Evals(jnp.zeros((0, dim), obs.dtype), jnp.zeros((0,), obs.dtype))

    def update(state: DDPGState, bits, problem) -> DDPGState:
        mu = actor_for(problem)
        obs, action, reward = bandit.replay(state.buffer, bits)  # (batch,) words: the minibatch rows
        # On a single task every row holds the same context: the critic's observation columns, mu(s)
        # and Q(s, mu(s)) are one row's (policy_rows).
        obs_pi = bandit.policy_rows(problem, obs, config.dedupe_obs)

        # -- critic: the target is r (terminal episodes: no bootstrap, so no gamma, no target nets)
        target = reward

        def critic_loss(p):
            return jnp.mean((critic.apply(p, obs_pi, action) - target) ** 2)

        grad = jax.grad(critic_loss)(state.critic)
        upd, critic_opt = tx.update(grad, state.critic_opt, state.critic)
        critic_params = optax.apply_updates(state.critic, upd)

        # -- actor: ascend the updated critic along the deterministic policy
        def actor_loss(p):
            return -jnp.mean(critic.apply(critic_params, obs_pi, mu.apply(p, obs_pi)))

        grad = jax.grad(actor_loss)(state.actor)
        upd, actor_opt = tx.update(grad, state.actor_opt, state.actor)
        actor_params = optax.apply_updates(state.actor, upd)

        # -- target networks (Polyak)
        return state._replace(
            actor=actor_params,
            critic=critic_params,
            actor_target=optax.incremental_update(actor_params, state.actor_target, config.tau),
            critic_target=optax.incremental_update(critic_params, state.critic_target, config.tau),
            actor_opt=actor_opt,
            critic_opt=critic_opt,
        )

    def step(state: DDPGState, key, problem):
        # -- randomness, in two draws (each random-number call costs XLA compile time): exploration
        #    noise; words for random actions, tasks and the minibatches of every update
        dim, batch, dtype = problem.dim, config.batch_size, state.best_reward.dtype
        n_bits = n_episodes * (dim + 1) + n_updates * batch
        eps, bits = bandit.step_draws(key, (n_episodes, dim), n_bits, dtype)
        u_act = bandit.uniform_from_bits(bits[: n_episodes * dim], dtype).reshape(n_episodes, dim)
        bits_task = bits[n_episodes * dim : n_episodes * (dim + 1)]
        bits_update = bits[n_episodes * (dim + 1) :].reshape(n_updates, batch)

        # -- act: uniform random until learning_starts episodes are done, then mu(s) + noise
        idx, obs = bandit.observe(bits_task, problem)
        a_pi = explore(actor_for(problem), state.actor, obs, config.noise_std, eps)
        a_random = 2.0 * u_act - 1.0
        warmup = state.episodes + jnp.arange(n_episodes) < config.learning_starts
        actions = jnp.where(warmup[:, None], a_random, a_pi)

        # -- reward (one step, terminal) and store
        rewards = bandit.episode_rewards(problem, idx, actions)
        state = state._replace(buffer=buffer_add(state.buffer, obs, actions, rewards))
        episodes = state.episodes + n_episodes

        # -- learn (an unbatched cond: the episode count is the same for every seed)
        def learn(s):
            if n_updates == 1:
                return update(s, bits_update[0], problem)
            return jax.lax.scan(lambda c, b: (update(c, b, problem), None), s, bits_update)[0]

        state = jax.lax.cond(episodes >= config.learning_starts, learn, lambda s: s, state)

        # -- bookkeeping
        best = jnp.maximum(state.best_reward, jnp.max(jnp.where(jnp.isnan(rewards), -jnp.inf, rewards)))
        bandit.report_progress("ddpg", config.progress_every, state.episodes, episodes, best)
        state = state._replace(episodes=episodes, best_reward=best)
        return state, core.Evals(actions, rewards)

    def recommend(state: DDPGState, problem):
        # every task of a pool gets its own GREEDY action: (dim,) or (K, dim)
        return actor_for(problem).apply(state.actor, bandit.all_contexts(problem))

    def extras(state: DDPGState, problem):
        return {"actor": state.actor, "critic": state.critic}

    return core.Method(
        name="ddpg",
        init=init,
        step=step,
        recommend=recommend,
        evals_per_step=n_episodes,
        init_evals=0,
        default_budget=config.episodes,
        config=config,
        extras=extras,
    )


def sweep(
    problem, seeds=(0,), budget=None, config: DDPGConfig = DDPGConfig(), keys=None, **values
) -> core.Result:
    """Train for every value of some numeric fields and every seed, in one jit call (one compile).

    Example: ``ddpg.sweep(problem, seeds=range(5), lr=[3e-4, 1e-3])``: a
    :class:`~jaxmorph.methods.core.Result` whose arrays have leading axes ``(2, 5)``. ``config``
    holds the static fields and the numeric fields not swept; ``values`` maps numeric fields
    (``DDPGConfig.NUMERIC``) to 1-D arrays of one length.
    """
    return bandit.sweep(build, config, problem, seeds, budget, keys, **values)


register("ddpg", DDPGConfig, build)
