"""Soft Actor-Critic (SAC) for the single-step morphology bandit, as a :class:`~jaxmorph.methods.core.Method`.

Haarnoja et al. (2018), in the form Stable-Baselines3 implements (clipped double-Q, tanh-squashed
Gaussian policy with a state-dependent log-std, optional automatic entropy tuning), specialised to
the paper's setting (Section 4.1): observation = the task context, action = a point of ``[-1, 1]^dim``
(``tanh`` of the Gaussian sample; ``problem.design`` maps it to the physical box), reward returned at
once, every episode terminal.

Because every episode is terminal, the Bellman target ``r + gamma (1 - done) (min Q_targ(s', a') -
alpha log pi(a'|s'))`` is just ``r``. The target critic and ``tau`` are kept for fidelity with the
paper's Table 5 (the target critic is Polyak-updated after every gradient step), but neither it nor
``gamma`` enters any loss: changing ``gamma`` or ``tau`` gives bit-identical runs (a test checks it).

One step of the driver is ``episodes_per_step`` episodes (default 1, the paper's protocol) followed
by ``updates_per_step`` gradient updates (default 1) once ``learning_starts`` episodes (uniformly
random actions) are in the buffer. Per update (SB3's order):

1. sample a minibatch ``(s, a, r)`` with replacement and a fresh ``a_pi ~ pi(.|s)``;
2. (``auto_alpha``) one Adam step on ``log alpha`` for ``-log alpha * (log pi(a_pi|s) + H_target)``;
3. one Adam step on both critics for ``0.5 sum_i mean (Q_i(s, a) - r)^2``;
4. one Adam step on the actor for ``mean(alpha log pi(a_pi|s) - min_i Q_i(s, a_pi))``;
5. Polyak update of the target critic with ``tau``.

On a single task every row's ``s`` is the one context, so the policy's mean and std are the same
on every row: with ``dedupe_obs`` (the default) steps 2 and 4 compute them on one row and broadcast
them against each row's noise (the critics still see every row's ``a_pi``), the same losses and
gradients at 1/batch of the actor's cost.

The driver tracks BEST; GREEDY (:func:`recommend`) is the deterministic policy ``tanh(mean(s))``.
``Result.extras`` holds the trained actor (``"actor"``) and critics (``"critic"``) parameters and
``alpha`` per seed; :func:`policy_action` asks the trained policy for the design of any (unseen)
task.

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

__all__ = ["SACConfig", "SACState", "build", "sample_action", "policy_action", "sweep"]


# --------------------------------------------------------------------------------------------
# Config: a frozen dataclass; its numeric fields are pytree leaves (vmappable), the rest static.
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SACConfig(bandit.NumericConfig):
    """SAC settings. Defaults: the paper's Table 5 where it gives a value, else stated here.

    ``NUMERIC`` fields (``lr``, ``alpha``, ``tau``, ``gamma``) are the config's pytree leaves: a
    config holding arrays of them trains one agent per row under ``vmap`` (see :func:`sweep`).

    Args:
      episodes: default budget (episodes = reward evaluations per seed). Paper: 5,000.
      batch_size: minibatch size per update. Paper: 256.
      lr: Adam learning rate of actor, critics (and ``log alpha``). Paper: 3e-4.
      gamma: discount. Paper: 0.99. Inert: every episode is terminal.
      buffer_size: replay capacity (FIFO). Paper: 1e5.
      tau: Polyak coefficient of the target critic. Paper: 0.005. Inert (see the module docstring).
      alpha: entropy coefficient (the initial one when ``auto_alpha``). Paper: 0.2.
      auto_alpha: tune ``alpha`` to keep the policy entropy near ``target_entropy`` (SB3's
        ``ent_coef="auto"``). Default False (the paper's fixed 0.2).
      target_entropy: the entropy target of ``auto_alpha`` (default ``None``: ``-dim``).
      widths: hidden layer widths of actor and critics. Not in the paper; default (64, 64) (the
        paper protocol, 5 seeds x 5,000 episodes, trains in well under a minute on 2 CPU cores).
      activation: hidden-layer activation, ``"relu"`` (default, SB3's), ``"tanh"`` or ``"elu"``.
      learning_starts: episodes with uniformly random actions before the first update (default 256:
        one minibatch worth of data).
      episodes_per_step: episodes collected with the same policy before each round of updates
        (SB3's ``train_freq``; default 1 = the paper's protocol).
      updates_per_step: gradient updates after each step's episodes (SB3's ``gradient_steps``;
        default 1). ``episodes_per_step=k, updates_per_step=1`` makes k times fewer updates (faster,
        further from the paper's one update per episode).
      dedupe_obs: on a single task every minibatch row has the same observation, so each update
        evaluates the actor on one row and broadcasts it, and the critics' first layer meets the
        observation on one row (:func:`~jaxmorph.methods.bandit.policy_rows`,
        :class:`~jaxmorph.methods.nets.PartsDense`; the same loss and gradient up to float
        rounding, at 1/batch of the actor's FLOPs and of the critics' observation columns). Default
        True; False evaluates every row, as Stable-Baselines3 does (the benchmark's equal-work
        rows). A task pool always uses every row.
      progress_every: print a progress line every this many episodes (0: never).
    """

    episodes: int = 5000
    batch_size: int = 256
    lr: float = 3e-4
    gamma: float = 0.99
    buffer_size: int = 100_000
    tau: float = 0.005
    alpha: float = 0.2
    auto_alpha: bool = False
    target_entropy: float | None = None
    widths: tuple[int, ...] = (64, 64)
    activation: str = "relu"
    learning_starts: int = 256
    episodes_per_step: int = 1
    updates_per_step: int = 1
    dedupe_obs: bool = True
    progress_every: int = 0

    NUMERIC = ("lr", "alpha", "tau", "gamma")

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
        bandit.check_bool("auto_alpha", self.auto_alpha)
        bandit.check_real("alpha", self.alpha, low=0.0, low_open=self.auto_alpha)
        if self.target_entropy is not None:
            bandit.check_real("target_entropy", self.target_entropy)


class SACState(NamedTuple):
    actor: Any  # actor parameters
    critic: Any  # the two critics' parameters, stacked
    critic_target: Any  # Polyak average of ``critic`` (kept for fidelity; never read by a loss)
    log_alpha: jax.Array  # log of the entropy coefficient (auto_alpha only; else 0 and unused)
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    buffer: Buffer
    episodes: jax.Array  # episodes done (int32; the same for every seed)
    best_reward: jax.Array  # best reward seen (for progress lines; BEST itself is the driver's)


# --------------------------------------------------------------------------------------------
# Policy: a tanh-squashed diagonal Gaussian.
# --------------------------------------------------------------------------------------------


def sample_action(actor: nets.GaussianActor, params, obs: jax.Array, eps: jax.Array):
    """``a = tanh(u)``, ``u = mean(s) + std(s) * eps`` with ``eps ~ N(0, 1)`` given (the
    reparameterisation), and ``log pi(a|s)``."""
    mean, log_std = actor.apply(params, obs)
    u = mean + jnp.exp(log_std) * eps
    log_prob = jnp.sum(-0.5 * eps**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)
    # change of variables through tanh: log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable.
    log_prob -= jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), axis=-1)
    return jnp.tanh(u), log_prob


def policy_action(params, context: jax.Array, config: SACConfig | None = None) -> jax.Array:
    """The deterministic action ``tanh(mean(context))`` of a trained SAC actor.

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
    activation = bandit.ACTIVATIONS[(config or SACConfig()).activation]
    actor = nets.GaussianActor(widths, out // 2, activation)
    act = lambda p: jnp.tanh(actor.apply(p, jnp.asarray(context))[0])  # noqa: E731
    for _ in range(lead):
        act = jax.vmap(act)
    return act(params)


# --------------------------------------------------------------------------------------------
# The method.
# --------------------------------------------------------------------------------------------


def build(config: SACConfig) -> core.Method:
    """SAC as a :class:`~jaxmorph.methods.core.Method` (numeric fields may be traced: :func:`sweep`)."""
    act = bandit.ACTIVATIONS[config.activation]
    critic = nets.DoubleCritic(config.widths, act)
    tx = optax.adam(config.lr)
    n_episodes = config.episodes_per_step
    n_updates = config.updates_per_step

    def actor_for(problem):
        return nets.GaussianActor(config.widths, problem.dim, act)

    def init(key, problem):
        bandit.n_tasks(problem)  # validates a pool's batch shape
        obs = bandit.first_context(problem)[None]
        dim = problem.dim
        actor_params, critic_params = bandit.init_mlp_params(
            key, (actor_for(problem), (obs,)), (critic, (obs, jnp.zeros((1, dim), obs.dtype)))
        )
        # log alpha is trained only with auto_alpha (a fixed alpha may be 0; log alpha is then unused)
        log_alpha = jnp.log(jnp.asarray(config.alpha if config.auto_alpha else 1.0, obs.dtype))
        state = SACState(
            actor=actor_params,
            critic=critic_params,
            critic_target=critic_params,
            log_alpha=log_alpha,
            actor_opt=tx.init(actor_params),
            critic_opt=tx.init(critic_params),
            alpha_opt=tx.init(log_alpha),
            buffer=buffer_init(config.buffer_size, obs.shape[-1], dim, obs.dtype),
            episodes=jnp.zeros((), jnp.int32),
            best_reward=jnp.asarray(-jnp.inf, obs.dtype),
        )
        return state, core.Evals(jnp.zeros((0, dim), obs.dtype), jnp.zeros((0,), obs.dtype))

    def update(state: SACState, draws, problem) -> SACState:
        pi = actor_for(problem)
        target_entropy = -float(problem.dim) if config.target_entropy is None else config.target_entropy
        bits, eps = draws  # (batch,) words for the minibatch rows, (batch, dim) policy noise
        obs, action, reward = bandit.replay(state.buffer, bits)
        # the policy's mean and std, and the critics' observation columns, on one row when every row
        # holds the same context (policy_rows)
        obs_pi = bandit.policy_rows(problem, obs, config.dedupe_obs)

        # -- entropy coefficient
        log_alpha, alpha_opt = state.log_alpha, state.alpha_opt
        if config.auto_alpha:
            alpha = jnp.exp(log_alpha)
            _, log_prob = sample_action(pi, state.actor, obs_pi, eps)
            excess = jax.lax.stop_gradient(log_prob + target_entropy)
            grad = jax.grad(lambda la: -jnp.mean(la * excess))(log_alpha)
            upd, alpha_opt = tx.update(grad, alpha_opt, log_alpha)
            log_alpha = optax.apply_updates(log_alpha, upd)
        else:
            alpha = jnp.asarray(config.alpha, obs.dtype)

        # -- critics: the target is r (terminal episodes: no bootstrap, so no gamma, no target net)
        target = reward

        def critic_loss(p):
            q = critic.apply(p, obs_pi, action)  # (2, batch)
            return 0.5 * jnp.sum(jnp.mean((q - target) ** 2, axis=-1))

        grad = jax.grad(critic_loss)(state.critic)
        upd, critic_opt = tx.update(grad, state.critic_opt, state.critic)
        critic_params = optax.apply_updates(state.critic, upd)

        # -- actor (against the updated critics, on the same policy sample as the alpha step)
        def actor_loss(p):
            a, log_prob = sample_action(pi, p, obs_pi, eps)  # (batch, dim): eps differs per row
            q = jnp.min(critic.apply(critic_params, obs_pi, a), axis=0)
            return jnp.mean(alpha * log_prob - q)

        grad = jax.grad(actor_loss)(state.actor)
        upd, actor_opt = tx.update(grad, state.actor_opt, state.actor)
        actor_params = optax.apply_updates(state.actor, upd)

        # -- target critic (Polyak)
        critic_target = optax.incremental_update(critic_params, state.critic_target, config.tau)
        return state._replace(
            actor=actor_params, critic=critic_params, critic_target=critic_target, log_alpha=log_alpha,
            actor_opt=actor_opt, critic_opt=critic_opt, alpha_opt=alpha_opt,
        )

    def step(state: SACState, key, problem):
        # -- randomness, in two draws (each random-number call costs XLA compile time): policy noise
        #    for the episodes and for every update; words for random actions, tasks and minibatches
        dim, batch, dtype = problem.dim, config.batch_size, state.best_reward.dtype
        normal, bits = bandit.step_draws(
            key, (n_episodes + n_updates * batch, dim), n_episodes * (dim + 1) + n_updates * batch, dtype
        )
        eps_act, eps_update = normal[:n_episodes], normal[n_episodes:].reshape(n_updates, batch, dim)
        u_act = bandit.uniform_from_bits(bits[: n_episodes * dim], dtype).reshape(n_episodes, dim)
        bits_task = bits[n_episodes * dim : n_episodes * (dim + 1)]
        bits_update = bits[n_episodes * (dim + 1) :].reshape(n_updates, batch)

        # -- act: uniform random until learning_starts episodes are done, then the policy
        idx, obs = bandit.observe(bits_task, problem)
        a_pi, _ = sample_action(actor_for(problem), state.actor, obs, eps_act)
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
                return update(s, (bits_update[0], eps_update[0]), problem)
            return jax.lax.scan(lambda c, d: (update(c, d, problem), None), s, (bits_update, eps_update))[0]

        state = jax.lax.cond(episodes >= config.learning_starts, learn, lambda s: s, state)

        # -- bookkeeping
        best = jnp.maximum(state.best_reward, jnp.max(jnp.where(jnp.isnan(rewards), -jnp.inf, rewards)))
        bandit.report_progress("sac", config.progress_every, state.episodes, episodes, best)
        state = state._replace(episodes=episodes, best_reward=best)
        return state, core.Evals(actions, rewards)

    def recommend(state: SACState, problem):
        # every task of a pool gets its own GREEDY action: (dim,) or (K, dim)
        mean, _ = actor_for(problem).apply(state.actor, bandit.all_contexts(problem))
        return jnp.tanh(mean)

    def extras(state: SACState, problem):
        dtype = state.log_alpha.dtype
        alpha = jnp.exp(state.log_alpha) if config.auto_alpha else jnp.asarray(config.alpha, dtype)
        return {"actor": state.actor, "critic": state.critic, "alpha": alpha}

    return core.Method(
        name="sac",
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
    problem, seeds=(0,), budget=None, config: SACConfig = SACConfig(), keys=None, **values
) -> core.Result:
    """Train for every value of some numeric fields and every seed, in one jit call (one compile).

    Example: ``sac.sweep(problem, seeds=range(5), lr=[1e-4, 3e-4, 1e-3])``: a
    :class:`~jaxmorph.methods.core.Result` whose arrays have leading axes ``(3, 5)``. ``config``
    holds the static fields and the numeric fields not swept; ``values`` maps numeric fields
    (``SACConfig.NUMERIC``) to 1-D arrays of one length.
    """
    return bandit.sweep(build, config, problem, seeds, budget, keys, **values)


register("sac", SACConfig, build)
