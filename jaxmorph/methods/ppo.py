"""PPO (Schulman et al., 2017) for the single-step morphology bandit, in one file.

The paper (Section 4, Table 5) trains PPO as a *contextual bandit*: the observation is the task
context ``problem.task.context()``, the action is a design in the tanh box, the reward comes back at
once and every episode is terminal. This file is that agent, written top to bottom like a
purejaxrl reference implementation, as a :class:`~jaxmorph.methods.core.Method`::

    res = jaxmorph.optimize("ppo", jaxmorph.problems.paper("ellipse"), seeds=(1, 2, 3, 4, 5))

**Actions.** The policy is a diagonal Gaussian over *unsquashed* actions with a state-independent
``log_std`` (:class:`~jaxmorph.methods.nets.GaussianActor`). A rollout stores the raw Gaussian
sample ``u`` and its log-probability ``log N(u; mu(s), sigma)``; the environment applies
``tanh(u)`` only to compute the reward (the paper's "tanh-squashed outputs mapped to physical
ranges"). The clipped surrogate therefore compares probabilities of the raw samples, which is
exact: ``tanh`` is a fixed bijection applied by the environment, so the ratio of the squashed
densities equals the ratio of the raw ones (the Jacobian cancels). GREEDY is ``tanh(mu(s))``.

**One step = one rollout + one update.** Episodes are independent one-step bandits, so a rollout of
``rollout`` episodes under a fixed policy is sampled as one batch (``evals_per_step = rollout``);
then ``epochs`` passes over it in ``rollout / minibatch_size`` shuffled minibatches update the actor
and the value baseline with one Adam optimiser on the sum of the losses (as in SB3 / purejaxrl).
With one minibatch per rollout (the default) there is nothing to shuffle and no shuffle is done.

**Every episode is terminal**, so the return is the reward and the advantage is ``r - V(s)``
(there is nothing to discount and nothing for GAE to propagate).

**Task pools (contextual mode).** If ``problem.task`` is a batch of ``K`` tasks (batch shape
``(K,)``), each episode draws a task index uniformly, observes that task's context and is rewarded
on that task, so one policy learns the whole distribution; :func:`policy_action` then gives a design
for an unseen task without re-optimising. For a pool, ``recommend`` returns the ``(K, dim)`` GREEDY
actions of every pool task (so ``Result.greedy_reward`` is ``(S, K)``). Contexts are standardised
over the pool where they vary (entries constant over the pool, e.g. the kind one-hot, are left as
they are, so a single-task run sees the raw context); the shift and scale travel with the exported
parameters.

**Config.** :class:`PPOConfig` is a pytree dataclass, :mod:`jaxmorph._struct`: its numeric fields (``lr``,
``clip_eps``, ``ent_coef``, ``vf_coef``, ``max_grad_norm``, ``log_std_init``, ``adam_eps``) are
pytree leaves, which :func:`build` uses only in traceable arithmetic, so a sweep over them is one
``vmap``; its shape-like fields are static. Table 5 gives lr 3e-4, clip 0.2, minibatch 128 and
5,000 episodes (``preset="paper"``, with rollouts of 128 and ``log_std_init = -3``). The defaults
are chosen so that the final policy's mean (GREEDY) lands at the optimum within those 5,000
episodes (docs/rl.md): one minibatch per rollout of 32 (156 updates: the number of updates is what
buys progress, since each update moves the policy about as far as the clipped surrogate allows);
``log_std_init = -4.5`` (Adam moves the single free ``log_std`` by at most ``lr`` per step, so the
initial std stays the exploration scale of the whole run, and the mean settles on the optimum of the
reward smoothed by that spread, a bias that shrinks with its square); ``lr = 1e-4`` (less jitter at
the end); 20 epochs; no gradient clipping (with a small std the log-probability gradients are large,
and a clip at SB3's 0.5 would act on every step; when set, the actor's and the critic's gradients
are clipped separately); and SB3's PPO defaults for the rest ((64, 64) tanh networks, ``vf_coef``
0.5, ``ent_coef`` 0, ``adam_eps`` 1e-5, per-minibatch advantage normalisation).
"""

from __future__ import annotations

import math
from typing import Any

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import optax

from jaxmorph import _checks, _random
from jaxmorph.contextual import task_at
from jaxmorph.methods import bandit
from jaxmorph.methods.core import Evals, Method
from jaxmorph.methods.nets import MLP, GaussianActor, ValueNet
from jaxmorph.methods.bandit import static
from jaxmorph.methods.registry import register
from jaxmorph.problem import Problem

__all__ = ["PPOConfig", "PPOState", "build", "policy_action", "value"]


# ----------------------------------------------------------------------------------------------
# Config: numeric fields are pytree leaves (traceable, sweepable), shape-like fields static
# ----------------------------------------------------------------------------------------------
@struct.dataclass
class PPOConfig:
    """PPO settings. Table 5 fixes ``lr``, ``clip_eps``, ``minibatch_size`` and the 5,000-episode
    budget; the rest is left open by the paper and chosen here.

    Args:
      episodes: default budget (reward evaluations per seed). The driver never exceeds it, so a
        run makes ``episodes // rollout`` updates (5,000 // 32 = 156 updates = 4,992 episodes).
      rollout: episodes sampled per policy update (a multiple of ``minibatch_size``; default 32,
        the paper's runs 128).
      minibatch_size: episodes per gradient step (Table 5: batch size 128; default 32).
      epochs: passes over each rollout.
      widths: hidden widths of the actor and the value network.
      activation: ``"tanh"`` (the PPO convention of SB3 / purejaxrl), ``"relu"`` or ``"elu"``.
      normalize_obs: standardise contexts over the task pool where they vary.
      normalize_advantages: standardise advantages per minibatch.
      lr: Adam learning rate (Table 5: 3e-4; default 1e-4).
      clip_eps: surrogate clip range (Table 5: 0.2).
      ent_coef: entropy bonus coefficient.
      vf_coef: value-loss coefficient.
      max_grad_norm: gradient-norm clip, applied to the actor and the critic separately (``inf``,
        the default, disables it; SB3 uses 0.5).
      log_std_init: initial ``log_std`` of the Gaussian in pre-tanh units (default -4.5; the
        paper's runs -3, SB3 0).
      adam_eps: Adam's epsilon (1e-5 as in SB3 / purejaxrl).
    """

    episodes: int = static(5000)
    rollout: int = static(32)
    minibatch_size: int = static(32)
    epochs: int = static(20)
    widths: tuple = static((64, 64))
    activation: str = static("tanh")
    normalize_obs: bool = static(True)
    normalize_advantages: bool = static(True)
    lr: float = 1e-4
    clip_eps: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = float("inf")
    log_std_init: float = -4.5
    adam_eps: float = 1e-5

    def __post_init__(self):
        for name in ("episodes", "rollout", "minibatch_size", "epochs"):
            _checks.check_int(name, getattr(self, name))
        if self.rollout % self.minibatch_size:
            raise ValueError(
                f"rollout must be a multiple of minibatch_size={self.minibatch_size}, got {self.rollout!r}"
            )
        object.__setattr__(self, "widths", bandit.check_widths("widths", self.widths))
        _checks.check_choice("activation", self.activation, tuple(bandit.ACTIVATIONS))
        for name in ("normalize_obs", "normalize_advantages"):
            bandit.check_bool(name, getattr(self, name))
        for name in ("lr", "clip_eps", "adam_eps"):
            bandit.check_real(name, getattr(self, name), low=0.0, low_open=True)
        for name in ("ent_coef", "vf_coef"):
            bandit.check_real(name, getattr(self, name), low=0.0)
        bandit.check_real("log_std_init", self.log_std_init)
        bandit.check_real("max_grad_norm", self.max_grad_norm, low=0.0, low_open=True, allow_inf=True)


# ----------------------------------------------------------------------------------------------
# Networks and the Gaussian policy
# ----------------------------------------------------------------------------------------------
def _actor(config: PPOConfig, action_dim: int) -> GaussianActor:
    return GaussianActor(config.widths, action_dim, bandit.ACTIVATIONS[config.activation], state_independent_std=True)


def _critic(config: PPOConfig) -> ValueNet:
    return ValueNet(config.widths, bandit.ACTIVATIONS[config.activation])


def _log_prob(u, mean, log_std):
    """``log N(u; mean, exp(log_std))`` summed over the action axis (of the raw sample ``u``)."""
    z = (u - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi), axis=-1)


def _entropy(log_std):
    return jnp.sum(log_std + 0.5 * math.log(2 * math.pi * math.e), axis=-1)


def _clip_each(grads, max_norm):
    """Clip the actor's and the critic's gradients to global norm ``max_norm`` separately."""
    if isinstance(max_norm, float) and math.isinf(max_norm):  # off (a concrete inf): no ops at all
        return grads

    def clip(g):
        norm = optax.tree.norm(g)
        return jax.tree_util.tree_map(lambda x: x * jnp.minimum(1.0, max_norm / (norm + 1e-12)), g)

    return {k: clip(v) for k, v in grads.items()}


def _normalize(obs, shift, scale):
    return (obs - shift) / scale


@struct.dataclass
class PPOState:
    params: Any  # {"actor": ..., "critic": ...}
    opt_state: Any
    obs_shift: jax.Array  # (obs_dim,) context standardisation over the task pool
    obs_scale: jax.Array


# ----------------------------------------------------------------------------------------------
# The method
# ----------------------------------------------------------------------------------------------
def build(config: PPOConfig) -> Method:
    """The PPO :class:`~jaxmorph.methods.core.Method` for ``config``."""
    n_minibatches = config.rollout // config.minibatch_size
    optimizer = optax.adam(config.lr, eps=config.adam_eps)

    def contexts(problem: Problem):
        shape = problem.task.batch_shape
        if len(shape) > 1:
            raise ValueError(f"PPO takes one task or a pool of shape (K,), got task batch shape {shape}")
        return problem.task.context().astype(jnp.result_type(float))  # (obs_dim,) or (K, obs_dim)

    # -- init: networks, optimiser, context standardisation ------------------------------------
    def init(key, problem):
        ctx = contexts(problem)
        pool = jnp.atleast_2d(ctx)
        if config.normalize_obs:
            mu, sd = jnp.mean(pool, 0), jnp.std(pool, 0)
            varies = sd > 1e-6 * jnp.maximum(1.0, jnp.abs(mu))
            shift, scale = jnp.where(varies, mu, 0.0), jnp.where(varies, sd, 1.0)
        else:
            shift, scale = jnp.zeros_like(pool[0]), jnp.ones_like(pool[0])
        k_actor, k_critic = _random.split(key)
        obs0 = _normalize(pool[0], shift, scale)
        # the distributions of the modules' own initialisers, from one random draw per network
        # (``module.init`` draws every kernel separately: one random-number loop to compile each)
        mean_net = _actor(config, problem.dim)
        (mean_params,) = bandit.init_mlp_params(
            k_actor, (MLP(mean_net.widths, problem.dim, mean_net.activation, 0.01), (obs0,)), final_scale=0.01
        )
        (critic_params,) = bandit.init_mlp_params(k_critic, (_critic(config), (obs0,)))
        log_std = jnp.full((problem.dim,), config.log_std_init, obs0.dtype)
        actor_params = {"params": {"MLP_0": mean_params["params"], "log_std": log_std}}
        params = {"actor": actor_params, "critic": critic_params}
        # keep parameters in the active precision (float64 under x64)
        params = jax.tree_util.tree_map(lambda x: x.astype(jnp.result_type(float)), params)
        state = PPOState(params, optimizer.init(params), shift, scale)
        return state, Evals(jnp.zeros((0, problem.dim), obs0.dtype), jnp.zeros((0,), obs0.dtype))

    # -- loss: clipped surrogate + value regression - entropy bonus ----------------------------
    def loss_fn(params, batch, problem):
        obs, u, logp_old, adv, ret = batch
        mean, log_std = _actor(config, problem.dim).apply(params["actor"], obs)
        logp = _log_prob(u, mean, log_std)
        ratio = jnp.exp(logp - logp_old)
        if config.normalize_advantages:
            adv = (adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8)
        surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - config.clip_eps, 1 + config.clip_eps) * adv)
        v = _critic(config).apply(params["critic"], obs)
        value_loss = 0.5 * jnp.mean((v - ret) ** 2)
        entropy = jnp.mean(_entropy(log_std))
        return -jnp.mean(surrogate) + config.vf_coef * value_loss - config.ent_coef * entropy

    # -- step: one rollout of independent one-step episodes, then one PPO update ---------------
    def step(state, key, problem):
        k_task, k_noise, k_perm = _random.split(key, 3)
        ctx = contexts(problem)
        n = config.rollout

        # rollout: draw tasks (for a pool), contexts, raw Gaussian samples and their log-probs
        if ctx.ndim == 1:
            obs_raw = jnp.broadcast_to(ctx, (n,) + ctx.shape)
            episode_problem = problem
        else:
            idx = _random.randint(k_task, (n,), 0, ctx.shape[0])
            obs_raw = ctx[idx]
            episode_problem = problem.replace(task=task_at(problem.task, idx))
        obs = _normalize(obs_raw, state.obs_shift, state.obs_scale)
        mean, log_std = _actor(config, problem.dim).apply(state.params["actor"], obs)
        u = mean + jnp.exp(log_std) * _random.normal(k_noise, mean.shape, mean.dtype)
        logp = _log_prob(u, mean, log_std)
        v = _critic(config).apply(state.params["critic"], obs)
        action = jnp.tanh(u)  # the environment squashes; the agent keeps u
        reward = episode_problem(action)

        # every episode is terminal: the return is the reward, the advantage r - V(s)
        batch = (obs, u, logp, reward - v, reward)

        # update: `epochs` passes of shuffled minibatches
        def sgd_step(carry, mb):
            params, opt_state = carry
            grads = _clip_each(jax.grad(loss_fn)(params, mb, problem), config.max_grad_norm)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), None

        def epoch(carry, k):
            perm = _random.permutation(k, n)
            mbs = jax.tree_util.tree_map(
                lambda x: x[perm].reshape((n_minibatches, config.minibatch_size) + x.shape[1:]), batch
            )
            return jax.lax.scan(sgd_step, carry, mbs)[0], None

        carry = (state.params, state.opt_state)
        if n_minibatches == 1:  # the minibatch is the whole rollout: nothing to shuffle
            (params, opt_state), _ = jax.lax.scan(lambda c, _: sgd_step(c, batch), carry, None, config.epochs)
        else:
            (params, opt_state), _ = jax.lax.scan(epoch, carry, _random.split(k_perm, config.epochs))

        state = PPOState(params, opt_state, state.obs_shift, state.obs_scale)
        return state, Evals(action, reward)

    # -- GREEDY and exported parameters ---------------------------------------------------------
    def recommend(state, problem):
        obs = _normalize(contexts(problem), state.obs_shift, state.obs_scale)
        mean, _ = _actor(config, problem.dim).apply(state.params["actor"], obs)
        return jnp.tanh(mean)

    def extras(state, problem):
        return {**state.params, "obs_shift": state.obs_shift, "obs_scale": state.obs_scale}  # actor, critic

    return Method("ppo", init, step, recommend, config.rollout, 0, config.episodes, config, extras, pools=True,
                  compile_for="throughput")  # a training loop: XLA's default emitters


# ----------------------------------------------------------------------------------------------
# Using a trained policy on new tasks
# ----------------------------------------------------------------------------------------------
def _apply_exported(params, context, config, fn):
    widths, action_dim, lead = bandit.mlp_shape(params["actor"])
    config = (config or PPOConfig()).replace(widths=widths)

    def one(p):
        obs = _normalize(jnp.asarray(context), p["obs_shift"], p["obs_scale"])
        return fn(config, action_dim, p, obs)

    for _ in range(lead):
        one = jax.vmap(one)
    return one(params)


def policy_action(params, context, config: PPOConfig | None = None) -> jax.Array:
    """The GREEDY action ``tanh(mu(s))`` of a trained policy for task context(s) ``context``.

    Args:
      params: a PPO run's ``Result.extras`` (``{"actor", "critic", "obs_shift", "obs_scale"}``),
        with its leading seed axis (the output then has one too) or one seed's slice of it.
      context: ``task.context()`` of shape ``(..., obs_dim)``, also of tasks never trained on.
      config: the training config, for its ``activation`` (the widths are read off ``params``);
        default: the default config's.

    Returns:
      Actions ``(..., dim)`` in ``(-1, 1)``; ``problem.design`` maps them to designs.
    """

    def act(cfg, action_dim, p, obs):
        return jnp.tanh(_actor(cfg, action_dim).apply(p["actor"], obs)[0])

    return _apply_exported(params, context, config, act)


def value(params, context, config: PPOConfig | None = None) -> jax.Array:
    """The learned baseline ``V(s)`` (the expected reward under the final policy) for ``context``;
    arguments as for :func:`policy_action`."""
    return _apply_exported(params, context, config, lambda cfg, _, p, obs: _critic(cfg).apply(p["critic"], obs))


register("ppo", PPOConfig, build)
