"""The replay buffer of the off-policy agents: preallocated arrays of ``(obs, action, reward)`` rows.

Every episode of the bandit is terminal, so a transition is the observation (the task context), the
executed action (in ``[-1, 1]^dim``, after squashing, noise and clipping) and its reward; there is
no next state and no done flag. The buffer is a pytree of fixed-size arrays (``capacity`` rows) with
a write position and a fill count, so it lives inside ``lax.scan`` and vmaps over seeds; it takes
``capacity * (obs_dim + action_dim + 1)`` floats per seed. :func:`buffer_sample` draws rows with
replacement from given random words (cheaper to compile than a ``randint`` per update).
"""

from __future__ import annotations

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp

from jaxmorph.methods.bandit import index_from_bits

__all__ = ["Buffer", "buffer_init", "buffer_add", "buffer_sample"]


@struct.dataclass
class Buffer:
    obs: jax.Array  # (capacity, obs_dim)
    action: jax.Array  # (capacity, action_dim)
    reward: jax.Array  # (capacity,)
    pos: jax.Array  # next row to write
    size: jax.Array  # rows filled


def buffer_init(capacity: int, obs_dim: int, action_dim: int, dtype=None) -> Buffer:
    """An empty buffer of ``capacity`` rows."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    return Buffer(
        obs=jnp.zeros((capacity, obs_dim), dtype),
        action=jnp.zeros((capacity, action_dim), dtype),
        reward=jnp.zeros((capacity,), dtype),
        pos=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def buffer_add(buf: Buffer, obs: jax.Array, action: jax.Array, reward: jax.Array) -> Buffer:
    """Append a batch of ``k`` transitions (``obs (k, o)``, ``action (k, a)``, ``reward (k,)``),
    overwriting the oldest rows once full (FIFO)."""
    capacity = buf.reward.shape[0]
    k = reward.shape[0]
    idx = (buf.pos + jnp.arange(k)) % capacity
    return Buffer(
        obs=buf.obs.at[idx].set(obs.astype(buf.obs.dtype)),
        action=buf.action.at[idx].set(action.astype(buf.action.dtype)),
        reward=buf.reward.at[idx].set(reward.astype(buf.reward.dtype)),
        pos=(buf.pos + k) % capacity,
        size=jnp.minimum(buf.size + k, capacity),
    )


def buffer_sample(buf: Buffer, bits: jax.Array):
    """A minibatch ``(obs, action, reward)`` of ``len(bits)`` rows drawn uniformly *with
    replacement* from the filled rows, one random 32-bit word per row."""
    rows = index_from_bits(bits, jnp.maximum(buf.size, 1))
    return buf.obs[rows], buf.action[rows], buf.reward[rows]
