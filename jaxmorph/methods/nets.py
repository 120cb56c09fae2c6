"""Small Flax networks shared by the RL agents (SAC, DDPG, PPO).

All are plain MLPs over the observation (the task context) and, for critics, the action. Widths are
static module attributes so one config compiles to one program.
"""

from __future__ import annotations

from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

__all__ = ["PartsDense", "MLP", "GaussianActor", "DeterministicActor", "Critic", "DoubleCritic", "ValueNet"]


class PartsDense(nn.Dense):
    """``nn.Dense`` (the same parameters and, on an array, the same computation) that also takes a
    tuple of input parts, concatenated along the last axis.

    Parts of one leading shape are concatenated first. Parts whose leading shapes differ but
    broadcast (one observation row against 256 action rows) each meet their own rows of the
    kernel, and the products broadcast: a one-row part costs one row of matmul instead of 256.
    """

    @nn.compact
    def __call__(self, inputs):
        parts = tuple(inputs) if isinstance(inputs, (tuple, list)) else (inputs,)
        if len({jnp.shape(p)[:-1] for p in parts}) == 1:
            parts = (jnp.concatenate(parts, -1),) if len(parts) > 1 else parts
        sizes = [jnp.shape(p)[-1] for p in parts]
        kernel = self.param("kernel", self.kernel_init, (sum(sizes), self.features), self.param_dtype)
        bias = self.param("bias", self.bias_init, (self.features,), self.param_dtype) if self.use_bias else None
        *parts, kernel, bias = self.promote_dtype(*parts, kernel, bias, dtype=self.dtype)
        y, start = None, 0
        for part, size in zip(parts, sizes):
            term = jax.lax.dot_general(
                part, kernel[start : start + size], (((part.ndim - 1,), (0,)), ((), ())), precision=self.precision
            )
            y, start = term if y is None else y + term, start + size
        if bias is not None:
            y += jnp.reshape(bias, (1,) * (y.ndim - 1) + (-1,))
        return y


class MLP(nn.Module):
    """Dense layers of ``widths`` with ``activation``, then a linear layer of ``out`` units.

    ``x`` is an array or a tuple of parts of the input (see :class:`PartsDense`, the first layer).
    """

    widths: Sequence[int]
    out: int
    activation: Callable = nn.relu
    final_scale: float = 1.0

    @nn.compact
    def __call__(self, x):
        # explicit names: the parameter tree of a plain stack of nn.Dense (Dense_0, Dense_1, ...)
        for i, w in enumerate(self.widths):
            x = self.activation((PartsDense if i == 0 else nn.Dense)(w, name=f"Dense_{i}")(x))
        init = nn.initializers.variance_scaling(self.final_scale, "fan_avg", "uniform")
        last = PartsDense if not self.widths else nn.Dense
        return last(self.out, kernel_init=init, name=f"Dense_{len(self.widths)}")(x)


class GaussianActor(nn.Module):
    """A diagonal Gaussian over pre-squash actions: returns ``(mean, log_std)``.

    ``state_independent_std=True`` makes ``log_std`` a free parameter (the PPO convention);
    otherwise it is a network head clipped to ``[log_std_min, log_std_max]`` (the SAC convention).
    """

    widths: Sequence[int]
    action_dim: int
    activation: Callable = nn.relu
    state_independent_std: bool = False
    log_std_init: float = 0.0
    log_std_min: float = -20.0
    log_std_max: float = 2.0

    @nn.compact
    def __call__(self, obs):
        if self.state_independent_std:
            mean = MLP(self.widths, self.action_dim, self.activation, final_scale=0.01)(obs)
            log_std = self.param(
                "log_std", nn.initializers.constant(self.log_std_init), (self.action_dim,)
            )
            log_std = jnp.broadcast_to(log_std, mean.shape)
        else:
            out = MLP(self.widths, 2 * self.action_dim, self.activation)(obs)
            mean, log_std = jnp.split(out, 2, axis=-1)
            log_std = jnp.clip(log_std, self.log_std_min, self.log_std_max)
        return mean, log_std


class DeterministicActor(nn.Module):
    """``tanh(MLP(obs))``: an action in ``(-1, 1)^action_dim`` (DDPG)."""

    widths: Sequence[int]
    action_dim: int
    activation: Callable = nn.relu

    @nn.compact
    def __call__(self, obs):
        return jnp.tanh(MLP(self.widths, self.action_dim, self.activation)(obs))


class Critic(nn.Module):
    """``Q(obs, action)`` -> scalar."""

    widths: Sequence[int]
    activation: Callable = nn.relu

    @nn.compact
    def __call__(self, obs, action):
        # obs may have one row against action's many (one task's context): see PartsDense
        return MLP(self.widths, 1, self.activation)((obs, action))[..., 0]


class DoubleCritic(nn.Module):
    """Two independent critics (clipped double-Q), returned stacked: shape ``(2, ...)``."""

    widths: Sequence[int]
    activation: Callable = nn.relu
    n: int = 2

    @nn.compact
    def __call__(self, obs, action):
        ensemble = nn.vmap(
            Critic,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=0,
            out_axes=0,
            axis_size=self.n,
        )
        # Each critic gets its own copy of the (small) inputs, behind an optimisation barrier. With
        # the inputs shared, XLA merges the critics' first layers into one wider matmul whose
        # output, its input gradient and its weight gradient are then transposed between the
        # (critic, row, unit) and (row, critic x unit) layouts, for no arithmetic. Batched per critic, every layer stays in the (critic, row, unit)
        # layout. The values are the shared-input ones (the copy is exact).
        copies = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (self.n,) + jnp.shape(x)), (obs, action))
        obs_n, action_n = jax.lax.optimization_barrier(copies)
        return ensemble(self.widths, self.activation)(obs_n, action_n)


class ValueNet(nn.Module):
    """``V(obs)`` -> scalar (PPO's baseline)."""

    widths: Sequence[int]
    activation: Callable = nn.tanh

    @nn.compact
    def __call__(self, obs):
        return MLP(self.widths, 1, self.activation)(obs)[..., 0]

