"""Soft Actor-Critic (SAC) for the single-step morphology bandit, as a :class:`~jaxmorph.methods.core.Method`.

Haarnoja et al. (2018), in the form Stable-Baselines3 implements (clipped double-Q, tanh-squashed
Gaussian policy with a state-dependent log-std, optional automatic entropy tuning), in the
off-policy loop of :mod:`jaxmorph.methods.offpolicy` (random warm-up, replay, one update per
episode by default). Every episode is terminal, so the critics' target is the reward ``r`` itself.
Per update (SB3's order):

1. a minibatch ``(s, a, r)`` (drawn by the loop) and a fresh ``a_pi ~ pi(.|s)``;
2. (``auto_alpha``) one Adam step on ``log alpha`` for ``-log alpha * (log pi(a_pi|s) + H_target)``;
3. one Adam step on both critics for ``0.5 sum_i mean (Q_i(s, a) - r)^2``;
4. one Adam step on the actor for ``mean(alpha log pi(a_pi|s) - min_i Q_i(s, a_pi))``, against the
   updated critics.

GREEDY is the deterministic policy ``tanh(mean(s))`` of the actor averaged over the learning steps
(``greedy_average``; the last actor with ``greedy_average=0``). ``Result.extras`` holds that actor
(``"actor"``) and the critics (``"critic"``) parameters and ``alpha`` per seed; :func:`policy_action`
asks the trained policy for the design of any (unseen) task.
"""

from __future__ import annotations

from typing import Any

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import optax

from jaxmorph.methods import bandit, core, nets, offpolicy
from jaxmorph.methods.bandit import static
from jaxmorph.methods.registry import register

__all__ = ["SACConfig", "SACParams", "build", "sample_action", "policy_action"]


# --------------------------------------------------------------------------------------------
# Config: lr, alpha and target_entropy are pytree leaves, the rest is static.
# --------------------------------------------------------------------------------------------


@struct.dataclass
class SACConfig(offpolicy.OffPolicyConfig):
    """SAC settings: those of :class:`~jaxmorph.methods.offpolicy.OffPolicyConfig` (``lr``: paper
    3e-4, default 1e-3), and

    Args:
      alpha: entropy coefficient (the initial one when ``auto_alpha``). Paper: 0.2, the default
        too (with standardised rewards it weighs the entropy against rewards of unit spread).
      auto_alpha: tune ``alpha`` to keep the policy entropy near ``target_entropy`` (SB3's
        ``ent_coef="auto"``). Default False (the paper's fixed ``alpha``).
      target_entropy: the entropy target of ``auto_alpha`` (default ``None``: ``-dim``).
      log_std_min: the floor of the policy's ``log_std`` (pre-tanh units; its ceiling is 2).
        Default -20, SB3's.
    """

    lr: float = 1e-3
    alpha: float = 0.2
    auto_alpha: bool = static(False)
    target_entropy: float | None = None
    log_std_min: float = static(-20.0)

    def __post_init__(self):
        super().__post_init__()
        bandit.check_bool("auto_alpha", self.auto_alpha)
        bandit.check_real("alpha", self.alpha, low=0.0, low_open=self.auto_alpha)
        bandit.check_real("target_entropy", self.target_entropy)
        bandit.check_real("log_std_min", self.log_std_min, high=nets.GaussianActor.log_std_max)
        if self.log_std_min >= nets.GaussianActor.log_std_max:
            raise ValueError(f"log_std_min must be < {nets.GaussianActor.log_std_max}, got {self.log_std_min!r}")


@struct.dataclass
class SACParams:
    nets: offpolicy.ActorCritic  # the actor and the two critics (stacked), with their Adam states
    log_alpha: Any  # log of the entropy coefficient (auto_alpha; else None)
    alpha_opt: Any  # its Adam state (auto_alpha; else None)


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
    """The deterministic action ``tanh(mean(context))`` of a trained SAC actor: actions ``(..., dim)`` in ``(-1, 1)``
    (``problem.design(action)`` is the design), for task context(s) ``context`` ``(..., 7)``, also
    of tasks never trained on. ``params`` is ``result.extras`` or its ``"actor"`` (with the seed
    axis, which the output then keeps, or one seed's slice); ``config`` gives the ``activation``
    (default: the default config's; the widths are read off ``params``)."""

    def action(widths, out, activation):
        actor = nets.GaussianActor(widths, out // 2, activation)
        return lambda p, obs: jnp.tanh(actor.apply(p, obs)[0])

    return offpolicy.policy_action(params, context, (config or SACConfig()).activation, action)


def build(config: SACConfig) -> core.Method:
    """SAC as a :class:`~jaxmorph.methods.core.Method` (traceable in the config's leaves)."""
    activation = bandit.ACTIVATIONS[config.activation]
    critic = nets.DoubleCritic(config.widths, activation)
    tx = optax.adam(config.lr)
    policy = lambda problem: nets.GaussianActor(config.widths, problem.dim, activation, log_std_min=config.log_std_min)  # noqa: E731

    def init(key, problem, obs):
        log_alpha = jnp.log(jnp.asarray(config.alpha, obs.dtype)) if config.auto_alpha else None
        return SACParams(
            nets=offpolicy.init_actor_critic(key, policy(problem), critic, obs, problem.dim, tx),
            log_alpha=log_alpha,
            alpha_opt=tx.init(log_alpha) if config.auto_alpha else None,
        )

    def act(p: SACParams, problem, obs, eps):
        return sample_action(policy(problem), p.nets.actor, obs, eps)[0]

    def update(p: SACParams, problem, minibatch, eps) -> SACParams:
        obs, action, reward = minibatch  # obs: one row on a single task (offpolicy.policy_rows)
        pi, n = policy(problem), p.nets

        # -- entropy coefficient
        log_alpha, alpha_opt = p.log_alpha, p.alpha_opt
        if config.auto_alpha:
            target_entropy = -float(problem.dim) if config.target_entropy is None else config.target_entropy
            alpha = jnp.exp(log_alpha)
            _, log_prob = sample_action(pi, n.actor, obs, eps)
            excess = jax.lax.stop_gradient(log_prob + target_entropy)
            log_alpha, alpha_opt = offpolicy.gradient_step(tx, lambda la: -jnp.mean(la * excess), log_alpha, alpha_opt)
        else:
            alpha = jnp.asarray(config.alpha, obs.dtype)

        # -- critics: the target is r (every episode is terminal)
        def critic_loss(c):
            q = critic.apply(c, obs, action)  # (2, batch)
            return 0.5 * jnp.sum(jnp.mean((q - reward) ** 2, axis=-1))

        critic_params, critic_opt = offpolicy.gradient_step(tx, critic_loss, n.critic, n.critic_opt)

        # -- actor (against the updated critics, on the same policy sample as the alpha step)
        def actor_loss(a_params):
            a, log_prob = sample_action(pi, a_params, obs, eps)  # (batch, dim): eps differs per row
            q = jnp.min(critic.apply(critic_params, obs, a), axis=0)
            return jnp.mean(alpha * log_prob - q)

        actor_params, actor_opt = offpolicy.gradient_step(tx, actor_loss, n.actor, n.actor_opt)
        n = offpolicy.ActorCritic(actor_params, critic_params, actor_opt, critic_opt)
        return SACParams(n, log_alpha, alpha_opt)

    def greedy(actor_params, problem, obs):
        return jnp.tanh(policy(problem).apply(actor_params, obs)[0])

    def extras(p: SACParams, actor_params):
        alpha = jnp.exp(p.log_alpha) if config.auto_alpha else jnp.asarray(config.alpha, jnp.result_type(float))
        return {"actor": actor_params, "critic": p.nets.critic, "alpha": alpha}

    agent = offpolicy.Agent(
        "sac", init, act, update, greedy, lambda p: p.nets.actor, extras, update_noise=config.batch_size
    )
    return offpolicy.make_method(agent, config)


register("sac", SACConfig, build)
