"""Deep Deterministic Policy Gradient (DDPG) for the single-step morphology bandit, as a
:class:`~jaxmorph.methods.core.Method`.

Lillicrap et al. (2016), in the form Stable-Baselines3 implements (TD3 without its tricks: one
critic, no policy delay, no target-policy smoothing), in the off-policy loop of
:mod:`jaxmorph.methods.offpolicy` (random warm-up, replay, one update per episode by default). The
actor is ``mu(s) = tanh(MLP(s))``, executed with Gaussian exploration noise ``N(0, noise_std^2)``
and clipped to ``[-1, 1]``. Every episode is terminal, so the critic's target is the reward ``r``
itself. Per update (SB3's order):

1. a minibatch ``(s, a, r)`` (drawn by the loop);
2. one Adam step on the critic for ``mean (Q(s, a) - r)^2``;
3. one Adam step on the actor for ``-mean Q(s, mu(s))`` against the updated critic (on a single
   task every row's ``s`` is the one context: computed on one row, ``dedupe_obs``).

GREEDY is the output ``mu(s)`` (no noise) of the actor averaged over the learning steps
(``greedy_average``; the last actor with ``greedy_average=0``). ``Result.extras`` holds that actor
(``"actor"``) and the critic (``"critic"``) parameters per seed; :func:`policy_action` asks the trained
policy for the design of any (unseen) task.
"""

from __future__ import annotations

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import optax

from jaxmorph.methods import bandit, core, nets, offpolicy
from jaxmorph.methods.bandit import static
from jaxmorph.methods.registry import register

__all__ = ["DDPGConfig", "build", "explore", "policy_action"]


# --------------------------------------------------------------------------------------------
# Config: lr and noise_std are pytree leaves, the rest is static.
# --------------------------------------------------------------------------------------------


@struct.dataclass
class DDPGConfig(offpolicy.OffPolicyConfig):
    """DDPG settings: those of :class:`~jaxmorph.methods.offpolicy.OffPolicyConfig` (``lr``: paper
    1e-3, the default too; ``buffer_size``: default 500), and

    Args:
      noise_std: standard deviation of the Gaussian exploration noise, in action units (the box
        ``[-1, 1]``). Not in the paper; default 0.005 (samples close enough to the policy's action
        that the critic resolves the reward's curvature there); the paper's runs used 0.1 (the
        common DDPG/TD3 choice).
    """

    lr: float = 1e-3
    buffer_size: int = static(500)
    noise_std: float = 0.005

    def __post_init__(self):
        super().__post_init__()
        bandit.check_real("noise_std", self.noise_std, low=0.0)


def explore(actor: nets.DeterministicActor, params, obs: jax.Array, noise_std, eps: jax.Array) -> jax.Array:
    """The executed action ``clip(mu(s) + noise_std * eps, -1, 1)``, ``eps ~ N(0, 1)`` given (SB3's
    NormalActionNoise)."""
    return jnp.clip(actor.apply(params, obs) + noise_std * eps, -1.0, 1.0)


def policy_action(params, context: jax.Array, config: DDPGConfig | None = None) -> jax.Array:
    """The action ``mu(context)`` of a trained DDPG actor: actions ``(..., dim)`` in ``(-1, 1)``
    (``problem.design(action)`` is the design), for task context(s) ``context`` ``(..., 7)``, also
    of tasks never trained on. ``params`` is ``result.extras`` or its ``"actor"`` (with the seed
    axis, which the output then keeps, or one seed's slice); ``config`` gives the ``activation``
    (default: the default config's; the widths are read off ``params``)."""

    def action(widths, out, activation):
        return nets.DeterministicActor(widths, out, activation).apply

    return offpolicy.policy_action(params, context, (config or DDPGConfig()).activation, action)


def build(config: DDPGConfig) -> core.Method:
    """DDPG as a :class:`~jaxmorph.methods.core.Method` (traceable in the config's leaves)."""
    activation = bandit.ACTIVATIONS[config.activation]
    critic = nets.Critic(config.widths, activation)
    tx = optax.adam(config.lr)
    mu = lambda problem: nets.DeterministicActor(config.widths, problem.dim, activation)  # noqa: E731

    def init(key, problem, obs) -> offpolicy.ActorCritic:
        return offpolicy.init_actor_critic(key, mu(problem), critic, obs, problem.dim, tx)

    def act(n: offpolicy.ActorCritic, problem, obs, eps):
        return explore(mu(problem), n.actor, obs, config.noise_std, eps)

    def update(n: offpolicy.ActorCritic, problem, minibatch, eps) -> offpolicy.ActorCritic:
        obs, action, reward = minibatch  # obs: one row on a single task (offpolicy.policy_rows)

        # -- critic: the target is r (every episode is terminal)
        def critic_loss(c):
            return jnp.mean((critic.apply(c, obs, action) - reward) ** 2)

        critic_params, critic_opt = offpolicy.gradient_step(tx, critic_loss, n.critic, n.critic_opt)

        # -- actor: ascend the updated critic along the deterministic policy
        def actor_loss(a_params):
            return -jnp.mean(critic.apply(critic_params, obs, mu(problem).apply(a_params, obs)))

        actor_params, actor_opt = offpolicy.gradient_step(tx, actor_loss, n.actor, n.actor_opt)
        return offpolicy.ActorCritic(actor_params, critic_params, actor_opt, critic_opt)

    def greedy(actor_params, problem, obs):
        return mu(problem).apply(actor_params, obs)

    def extras(n: offpolicy.ActorCritic, actor_params):
        return {"actor": actor_params, "critic": n.critic}

    agent = offpolicy.Agent("ddpg", init, act, update, greedy, lambda n: n.actor, extras)
    return offpolicy.make_method(agent, config)


register("ddpg", DDPGConfig, build)
