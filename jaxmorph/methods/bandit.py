"""The single-step contextual bandit the RL agents (SAC, DDPG) train on, and their shared plumbing.

The paper (Section 4.1) trains its agents on a one-step episode: the observation is the task
context (:meth:`~jaxmorph.tasks.Task.context`: kind one-hot, two size parameters, centre), the action
is a point of ``[-1, 1]^dim`` that ``problem.design`` maps to the physical box, the reward comes back
at once and the episode ends. This module holds what every off-policy agent needs around that:

* :func:`step_draws`, :func:`replay`: all of a step's random numbers in two draws (compile time;
  jax.random's numbers from an unrolled threefry, without the CPU's rolled loop), and minibatches
  drawn with replacement from the replay buffer;
* :func:`n_tasks`, :func:`observe`, :func:`episode_rewards`: a problem whose task has a batch shape
  ``(K,)`` is a *task pool* (:mod:`jaxmorph.contextual`): each episode draws a task index uniformly,
  observes that task's context and is rewarded by that task alone;
* :func:`report_progress`: progress lines from inside the compiled loop (``jax.debug.callback``);
* :class:`NumericConfig` and :func:`sweep`: configs whose numeric fields are pytree leaves, and
  the driver vmapped over stacked values of them (a learning-rate sweep is one compiled call);
* :func:`mlp_shape`: the widths of a trained actor read back from its parameters, so that
  ``policy_action(params, context)`` needs no config;
* :func:`init_mlp_params`: network initialisation from one random draw (compile time);
* config validation helpers whose errors name the field and the value.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import sys
from typing import Any, Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, contextual
from jaxmorph.methods import core
from jaxmorph.problem import Problem

__all__ = [
    "step_draws", "random_split", "random_bits", "random_normal", "threefry2x32", "uniform_from_bits",
    "index_from_bits", "replay", "n_tasks", "observe",
    "first_context", "all_contexts", "episode_rewards", "report_progress", "NumericConfig", "sweep", "mlp_shape",
    "init_mlp_params", "ACTIVATIONS", "check_real", "check_widths", "check_bool",
]

# --------------------------------------------------------------------------------------------
# Randomness. On a CPU, jax.random's threefry hash is lowered as a rolled loop (five trips of four
# rounds), one XLA while loop per call: inside a training step each costs tens of microseconds of
# loop overhead per step for a few hundred words. An agent draws all of a step's random numbers at
# once, through an unrolled threefry written here that gives jax.random's bits exactly (tested
# against jax.random.split, bits and normal) in one fused elementwise kernel.
# --------------------------------------------------------------------------------------------

_THREEFRY_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def threefry2x32(k1: jax.Array, k2: jax.Array, x1: jax.Array, x2: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The Threefry-2x32 hash (20 rounds) of counters ``(x1, x2)`` under key ``(k1, k2)``, all
    ``uint32``, unrolled: the same words as JAX's ``threefry2x32`` primitive."""
    ks = (k1, k2, k1 ^ k2 ^ np.uint32(0x1BD11BDA))
    x1, x2 = x1 + ks[0], x2 + ks[1]
    for i in range(5):
        for r in _THREEFRY_ROTATIONS[i % 2]:
            x1 = x1 + x2
            x2 = ((x2 << np.uint32(r)) | (x2 >> np.uint32(32 - r))) ^ x1
        x1 = x1 + ks[(i + 1) % 3]
        x2 = x2 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x1, x2


def _key_words(key: jax.Array) -> tuple[jax.Array, jax.Array] | None:
    """The two ``uint32`` words of a threefry key (raw ``uint32[2]`` or typed), else ``None``."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if jax.random.key_impl(key) != jax.random.key_impl(jax.random.key(0, impl="threefry2x32")):
            return None
        key = jax.random.key_data(key)
    if key.dtype != jnp.uint32 or key.shape != (2,):
        return None
    return key[0], key[1]


def _threefry_words(k1, k2, n: int) -> tuple[jax.Array, jax.Array]:
    """The hash of counters ``0 .. n-1`` (high words 0): jax.random's counters for a draw of ``n``."""
    lo = jax.lax.iota(jnp.uint32, n)
    return threefry2x32(k1, k2, jnp.zeros_like(lo), lo)


def random_split(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``jax.random.split(key)`` as two raw keys (the same words), unrolled for a threefry key."""
    words = _key_words(key)
    if words is None or not jax.config.jax_threefry_partitionable:
        a, b = jax.random.split(key)
        return a, b
    b1, b2 = _threefry_words(*words, 2)
    return jnp.stack([b1[0], b2[0]]), jnp.stack([b1[1], b2[1]])


def random_bits(key: jax.Array, n: int) -> jax.Array:
    """``jax.random.bits(key, (n,), uint32)`` (the same words), unrolled for a threefry key."""
    words = _key_words(key)
    if words is None or not jax.config.jax_threefry_partitionable:
        return jax.random.bits(key, (n,), jnp.uint32)
    b1, b2 = _threefry_words(*words, n)
    return b1 ^ b2


def random_normal(key: jax.Array, shape: tuple[int, ...], dtype=None) -> jax.Array:
    """``jax.random.normal(key, shape, dtype)`` (the same numbers), unrolled for a threefry key and
    a 32-bit float: uniform in ``(-1, 1)`` from the words' top 23 bits, then ``sqrt(2) erfinv``."""
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    if _key_words(key) is None or dtype != jnp.float32 or not jax.config.jax_threefry_partitionable:
        return jax.random.normal(key, shape, dtype)
    words = random_bits(key, math.prod(shape))
    one = np.array(1.0, np.float32).view(np.uint32)
    floats = jax.lax.bitcast_convert_type((words >> np.uint32(9)) | one, jnp.float32) - np.float32(1.0)
    lo = np.nextafter(np.float32(-1.0), np.float32(0.0))
    u = jnp.maximum(lo, floats * (np.float32(1.0) - lo) + lo)
    return (np.float32(np.sqrt(2.0)) * jax.lax.erf_inv(u)).reshape(shape)


def step_draws(key: jax.Array, normal_shape: tuple[int, ...], n_bits: int, dtype=None):
    """All of one step's random numbers in two draws: standard normals of ``normal_shape`` and
    ``n_bits`` random 32-bit words (for uniform actions and sampled indices). The same numbers as
    ``jax.random.split``, ``normal`` and ``bits`` give, without their rolled loops."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    k_normal, k_bits = random_split(key)
    return random_normal(k_normal, normal_shape, dtype), random_bits(k_bits, n_bits)


def uniform_from_bits(bits: jax.Array, dtype=None) -> jax.Array:
    """Uniform numbers in ``[0, 1)`` on a grid of ``2^-24``, one per random 32-bit word."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    return (bits >> 8).astype(dtype) * (1.0 / (1 << 24))


def index_from_bits(bits: jax.Array, n) -> jax.Array:
    """Uniform integers in ``[0, n)`` (``n >= 1``, may be traced), one per random 32-bit word; the
    modulo bias is below ``n / 2^32`` (2e-5 for a 1e5-row buffer)."""
    return (bits % jnp.asarray(n, jnp.uint32)).astype(jnp.int32)


def replay(buf, bits: jax.Array):
    """A minibatch ``(obs, action, reward)`` of ``len(bits)`` rows drawn uniformly *with
    replacement* from the filled rows of a :class:`~jaxmorph.methods.buffer.Buffer`."""
    rows = index_from_bits(bits, jnp.maximum(buf.size, 1))
    return buf.obs[rows], buf.action[rows], buf.reward[rows]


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


def policy_rows(problem: Problem, obs: jax.Array, dedupe: bool = True) -> jax.Array:
    """The observations an update evaluates the policy (and the critics' observation columns) on.

    A single task's minibatch holds its one context in every row, so the policy's output is the
    same on every row: with ``dedupe`` it is computed on one row and broadcast against the
    per-row noise and actions (reverse-mode differentiation sums the rows' gradients back into
    that one evaluation). The critics take this one row beside every row's action
    (:class:`~jaxmorph.methods.nets.PartsDense`). The loss and its gradient are the per-row ones
    up to float rounding, at ``1 / batch`` of the policy's FLOPs. A task pool keeps every row (the
    rows differ).
    """
    if dedupe and n_tasks(problem) is None:
        return obs[:1]
    return obs


def episode_rewards(problem: Problem, idx, actions: jax.Array) -> jax.Array:
    """Rewards ``(n,)`` of ``actions (n, dim)``, each scored on its episode's task."""
    if idx is None:
        return problem(actions)
    return problem.replace(task=contextual.task_at(problem.task, idx))(actions)


# --------------------------------------------------------------------------------------------
# Progress from inside the compiled loop.
# --------------------------------------------------------------------------------------------


def _print_progress(name: str, episodes, best) -> None:
    line = f"[{name}] episodes {int(episodes):>8d}  best reward {float(best):.6f}"
    print(line, file=sys.stderr, flush=True)


def report_progress(name: str, every: int, before, after, best) -> None:
    """Print a line when the episode count crosses a multiple of ``every`` (0: never).

    The counts are the same for every seed (they never depend on the key), so the test is an
    unbatched ``lax.cond`` and costs nothing between reports. Under ``vmap`` JAX calls the callback
    once per seed, so each report is one line per run.
    """
    if not every:
        return
    crossed = (after // every) > (before // every)
    jax.lax.cond(
        crossed,
        lambda: jax.debug.callback(functools.partial(_print_progress, name), after, best),
        lambda: None,
    )


# --------------------------------------------------------------------------------------------
# Configs whose numeric fields are pytree leaves, and sweeps over them (one vmap).
# --------------------------------------------------------------------------------------------


class NumericConfig:
    """Mixin for a frozen dataclass config: its ``NUMERIC`` fields are the pytree leaves, the other
    fields are static. ``jax.vmap`` over a config whose numeric leaves are stacked arrays therefore
    trains one agent per row; unflattening skips ``__post_init__`` (JAX rebuilds configs with
    tracers)."""

    NUMERIC: tuple[str, ...] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        jax.tree_util.register_pytree_node_class(cls)

    def replace(self, **kw):
        """A copy with some fields replaced (validated)."""
        return dataclasses.replace(self, **kw)

    @classmethod
    def _static_fields(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls) if f.name not in cls.NUMERIC)

    def tree_flatten(self):
        static = tuple(getattr(self, f) for f in self._static_fields())
        return tuple(getattr(self, f) for f in self.NUMERIC), static

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        for f, v in zip(cls._static_fields(), aux):
            object.__setattr__(obj, f, v)
        for f, v in zip(cls.NUMERIC, children):
            object.__setattr__(obj, f, v)
        return obj


def _sweep_impl(make_method, config, n_steps, problem, keys, arrays):
    names = type(config).NUMERIC
    _, treedef = jax.tree_util.tree_flatten(config)

    def one(values):
        cfg = jax.tree_util.tree_unflatten(treedef, [values.get(n, getattr(config, n)) for n in names])
        method = make_method(cfg)
        return jax.vmap(lambda k: core.solve(method, problem, k, n_steps))(keys)

    return jax.vmap(one)(arrays)


_sweep_jit = jax.jit(_sweep_impl, static_argnums=(0, 1, 2))


def sweep(make_method: Callable, config, problem: Problem, seeds=(0,), budget=None, keys=None, **values):
    """Train for every value of some numeric config fields and every seed, in one jit call.

    Args:
      make_method: ``config -> Method``, traceable in the numeric fields.
      config: the base config (its static fields, and the numeric fields not swept).
      problem: the problem (one task or a pool).
      seeds: integer seeds; ignored when ``keys`` is given.
      budget: episodes per run (default: the config's).
      keys: PRNG keys ``(S, 2)`` instead of ``seeds``.
      **values: numeric fields (``type(config).NUMERIC``) -> 1-D arrays of one length ``H``.

    Returns:
      A :class:`~jaxmorph.methods.core.Result` whose arrays have leading axes ``(H, S)``.
    """
    numeric = type(config).NUMERIC
    if not values:
        raise TypeError(f"sweep needs at least one numeric field to sweep; numeric: {', '.join(numeric)}")
    unknown = sorted(set(values) - set(numeric))
    if unknown:
        raise TypeError(f"cannot sweep {unknown}: only numeric fields are vmappable ({', '.join(numeric)})")
    dtype = jnp.result_type(float)
    arrays = {k: jnp.asarray(v, dtype) for k, v in values.items()}
    shapes = {k: tuple(a.shape) for k, a in arrays.items()}
    if any(len(s) != 1 for s in shapes.values()) or len({s[0] for s in shapes.values()}) != 1:
        raise ValueError(f"swept values must be 1-D arrays of equal length, got shapes {shapes}")
    for k, a in arrays.items():  # validate every value eagerly; errors name the field
        for x in np.asarray(a):
            config.replace(**{k: float(x)})
    method = make_method(config)
    n_steps = core.n_steps_for_budget(method, budget)
    keys = core.keys_from_seeds(seeds) if keys is None else keys
    out = _sweep_jit(make_method, config, n_steps, problem, keys, arrays)
    n_evals = method.init_evals + n_steps * method.evals_per_step
    return core.Result(**out, n_evals=n_evals, method=method.name, problem=problem.name)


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

#: Hidden-layer activations an agent's config may name.
ACTIVATIONS = {"relu": nn.relu, "tanh": nn.tanh, "elu": nn.elu}


def check_real(name: str, value: Any, low: float | None = None, high: float | None = None,
               low_open: bool = False) -> None:
    """A plain real number (not an array: configs are hashable) in ``[low, high]`` (``(low, ...`` if
    ``low_open``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    _checks.check_finite(name, value)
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
    separately: on a CPU each of those ~20 threefry loops costs XLA about 0.3 s of compile time,
    which was half the compile time of a whole training run. Here one uniform draw is reshaped
    into every kernel.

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
