"""The single-step contextual bandit the RL agents (SAC, DDPG, PPO) train on, and their shared plumbing.

The paper (Section 4.1) trains its agents on a one-step episode: the observation is the task
context (:meth:`~jaxmorph.tasks.Task.context`: kind one-hot, two size parameters, centre), the action
is a point of ``[-1, 1]^dim`` that ``problem.design`` maps to the physical box, the reward comes back
at once and the episode ends. This module holds what the agents need around that:

* :func:`step_draws`: all of a step's random numbers in two draws (jax.random's numbers, through
  :mod:`jaxmorph._random`), and integers and uniforms from random words;
* :func:`n_tasks`, :func:`observe`, :func:`episode_rewards`: a problem whose task has a batch shape
  ``(K,)`` is a *task pool* (:mod:`jaxmorph.contextual`): each episode draws a task index uniformly,
  observes that task's context and is rewarded by that task alone;
* :func:`init_mlp_params`: network initialisation from one random draw, and :func:`mlp_shape`: the
  widths of a trained actor read back from its parameters (``policy_action`` needs no config);
* :func:`static` config fields, and config validation helpers whose errors name the field and
  the value, and which let the placeholders JAX rebuilds a config with (tracers, ``None``,
  ``object()``) through.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import flax.linen as nn
from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, _random, contextual
from jaxmorph.problem import Problem

__all__ = [
    "step_draws", "uniform_from_bits",
    "index_from_bits", "n_tasks", "observe", "first_context", "all_contexts", "episode_rewards",
    "mlp_shape", "init_mlp_params", "ACTIVATIONS", "static", "check_real", "check_widths", "check_bool",
]

# --------------------------------------------------------------------------------------------
# Randomness: an agent draws all of a step's random numbers at once, through jaxmorph._random
# (jax.random's numbers from an unrolled threefry, quicker to compile than jax.random's rolled
# loop, and run as one fused elementwise kernel).
# --------------------------------------------------------------------------------------------


def step_draws(key: jax.Array, normal_shape: tuple[int, ...], n_bits: int, dtype=None):
    """All of one step's random numbers in two draws: standard normals of ``normal_shape`` and
    ``n_bits`` random 32-bit words (for uniform actions and sampled indices). The same numbers as
    ``jax.random.split``, ``normal`` and ``bits`` give."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    k_normal, k_bits = _random.split(key)
    return _random.normal(k_normal, normal_shape, dtype), _random.bits(k_bits, (n_bits,))


def uniform_from_bits(bits: jax.Array, dtype=None) -> jax.Array:
    """Uniform numbers in ``[0, 1)`` on a grid of ``2^-24``, one per random 32-bit word."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    return (bits >> 8).astype(dtype) * (1.0 / (1 << 24))


def index_from_bits(bits: jax.Array, n) -> jax.Array:
    """Uniform integers in ``[0, n)`` (``n >= 1``, may be traced), one per random 32-bit word; the
    modulo bias is below ``n / 2^32`` (2e-5 for a 1e5-row buffer)."""
    return (bits % jnp.asarray(n, jnp.uint32)).astype(jnp.int32)


# --------------------------------------------------------------------------------------------
# Task pools: a task whose parameters carry a leading axis (K,) is K tasks (jaxmorph.contextual).
# --------------------------------------------------------------------------------------------


def n_tasks(problem: Problem) -> int | None:
    """``K`` for a task pool (task batch shape ``(K,)``), ``None`` for a single task."""
    k = contextual.pool_size(problem.task)
    return k if k else None


def first_context(problem: Problem) -> jax.Array:
    """One observation, shape ``(obs,)``: the task's context (task 0's for a pool); used to
    initialise networks."""
    ctx = problem.task.context()
    return ctx if n_tasks(problem) is None else ctx[0]


def all_contexts(problem: Problem) -> jax.Array:
    """The observations GREEDY is asked for: ``(obs,)`` for one task, ``(K, obs)`` for a pool (one
    GREEDY action per task, each scored on its own task by ``problem``)."""
    return problem.task.context()


def observe(bits: jax.Array, problem: Problem):
    """Observations for ``len(bits)`` episodes: ``(task_index (n,) or None, obs (n, obs_dim))``; for
    a pool each episode's task is drawn uniformly (from one random 32-bit word each)."""
    k = n_tasks(problem)
    ctx = problem.task.context()
    if k is None:
        return None, jnp.broadcast_to(ctx, bits.shape + ctx.shape)
    idx = index_from_bits(bits, k)
    return idx, ctx[idx]


def episode_rewards(problem: Problem, idx, actions: jax.Array) -> jax.Array:
    """Rewards ``(n,)`` of ``actions (n, dim)``, each scored on its episode's task."""
    if idx is None:
        return problem(actions)
    return problem.replace(task=contextual.task_at(problem.task, idx))(actions)


# --------------------------------------------------------------------------------------------
# Reading a trained actor back.
# --------------------------------------------------------------------------------------------


def mlp_shape(params) -> tuple[tuple[int, ...], int, int]:
    """``(hidden widths, output units, extra leading axes)`` of a :class:`~jaxmorph.methods.nets.MLP`
    inside an actor's parameters (``{"params": {"MLP_0": {"Dense_0": ..., ...}}}``)."""
    mlp = params["params"]["MLP_0"]
    kernels = [mlp[f"Dense_{i}"]["kernel"] for i in range(len(mlp))]
    lead = kernels[0].ndim - 2
    widths = tuple(int(k.shape[-1]) for k in kernels[:-1])
    return widths, int(kernels[-1].shape[-1]), lead


# --------------------------------------------------------------------------------------------
# Config validation (errors name the field and show the value).
# --------------------------------------------------------------------------------------------

def static(default):
    """A config field that shapes the compiled program: static metadata, not a pytree leaf."""
    return struct.field(pytree_node=False, default=default)


#: Hidden-layer activations an agent's config may name.
ACTIVATIONS = {"relu": nn.relu, "tanh": nn.tanh, "elu": nn.elu}


def check_real(name: str, value: Any, low: float | None = None, high: float | None = None,
               low_open: bool = False, allow_inf: bool = False) -> None:
    """A real number in ``[low, high]`` (``(low, ...`` if ``low_open``), finite unless ``allow_inf``.

    A config's numeric fields are pytree leaves, and JAX rebuilds a config (calling its
    constructor) with tracers, ``None`` or ``object()`` in their place: only Python and NumPy
    scalars are checked, anything else but a bool or a string passes unchecked.
    """
    if isinstance(value, (bool, np.bool_, str, bytes)):
        _checks.check_real_type(name, value)  # raises
    if not isinstance(value, numbers.Real):
        return
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{name} must be {'a number' if allow_inf else 'finite'}, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        op = ">" if low_open else ">="
        raise ValueError(f"{name} must be {op} {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be <= {high}, got {value!r}")


def check_widths(name: str, value: Any) -> tuple[int, ...]:
    """A non-empty sequence of positive ints, returned as a tuple."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise TypeError(f"{name} must be a sequence of positive integers, got {value!r}")
    out = tuple(value)
    if not out:
        raise ValueError(f"{name} must hold at least one layer width, got {value!r}")
    for w in out:
        if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 1:
            raise ValueError(f"{name} must hold positive integers, got {value!r}")
    return tuple(int(w) for w in out)


def check_bool(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be a bool, got {value!r}")


# --------------------------------------------------------------------------------------------
# Network initialisation from one random draw.
# --------------------------------------------------------------------------------------------

_SQRT2 = float(np.sqrt(2.0))
#: ``erf(+-2 / sqrt 2)``: the truncated normal's bounds (+-2 standard deviations) in erf space.
_ERF_LO, _ERF_HI = float(-math.erf(2.0 / _SQRT2)), float(math.erf(2.0 / _SQRT2))
#: Standard deviation of a unit normal truncated to [-2, 2] (flax's variance-scaling constant).
_TRUNC_STD = 0.87962566103423978


def init_mlp_params(key: jax.Array, *specs, final_scale: float = 1.0) -> tuple:
    """Initial parameters of :mod:`~jaxmorph.methods.nets` modules, all drawn with ONE random call.

    The distributions are those of the modules' own initialisers (:class:`~jaxmorph.methods.nets.MLP`):
    every hidden ``Dense`` kernel is LeCun-normal (a normal truncated at 2 standard deviations,
    scaled to variance ``1 / fan_in``), the last ``Dense`` of each MLP is variance-scaling uniform
    (``fan_avg``, ``final_scale``), biases are zero; kernels with a leading ensemble axis (the
    stacked critics of :class:`~jaxmorph.methods.nets.DoubleCritic`) get independent draws per
    member. ``module.init`` derives a key per parameter (one ``fold_in`` each) and draws each
    separately, one threefry loop for XLA to compile per parameter. Here one uniform draw is
    reshaped into every kernel.

    Args:
      key: PRNG key.
      *specs: ``(module, example_inputs)`` pairs (only the inputs' shapes are used).
      final_scale: the ``final_scale`` of the modules' MLPs.

    Returns:
      One parameter pytree per spec, each with the structure of ``module.init(key, *inputs)``.
    """
    trees = [jax.eval_shape(m.init, jax.random.PRNGKey(0), *inputs)["params"] for m, inputs in specs]
    kernels = []  # (shape, dtype, is_last_layer) in traversal order

    def collect(tree):
        dense = sorted((k for k in tree if k.startswith("Dense_")), key=lambda k: int(k[6:]))
        for k, v in tree.items():
            if k.startswith("Dense_"):
                if set(v) != {"kernel", "bias"}:
                    raise NotImplementedError(f"unexpected parameters {sorted(v)} in layer {k!r}")
                kernels.append((v["kernel"].shape, v["kernel"].dtype, k == dense[-1]))
            elif isinstance(v, dict):
                collect(v)
            else:
                raise NotImplementedError(f"init_mlp_params handles Dense layers only, found {k!r}")

    for tree in trees:
        collect(tree)
    sizes = [int(np.prod(shape)) for shape, _, _ in kernels]
    u = jax.random.uniform(key, (sum(sizes),), kernels[0][1])
    offsets = np.cumsum([0] + sizes)
    values = []
    for (shape, dtype, last), lo, size in zip(kernels, offsets[:-1], sizes):
        x = u[lo : lo + size].reshape(shape).astype(dtype)
        fan_in, fan_out = shape[-2], shape[-1]
        if last:  # variance_scaling(final_scale, "fan_avg", "uniform")
            limit = math.sqrt(3.0 * final_scale / ((fan_in + fan_out) / 2.0))
            values.append(limit * (2.0 * x - 1.0))
        else:  # lecun_normal = variance_scaling(1, "fan_in", "truncated_normal")
            z = _SQRT2 * jax.lax.erf_inv(_ERF_LO + x * (_ERF_HI - _ERF_LO))
            values.append(jnp.clip(z, -2.0, 2.0) * (math.sqrt(1.0 / fan_in) / _TRUNC_STD))
    it = iter(values)

    def fill(tree):
        out = {}
        for k, v in tree.items():
            if k.startswith("Dense_"):
                out[k] = {"kernel": next(it), "bias": jnp.zeros(v["bias"].shape, v["bias"].dtype)}
            else:
                out[k] = fill(v)
        return out

    return tuple({"params": fill(tree)} for tree in trees)
