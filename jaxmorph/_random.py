"""``jax.random``'s numbers, quicker to compile: split, bits, uniform, normal, Bernoulli, integer
and permutation draws for threefry keys.

JAX lowers the Threefry-2x32 hash as a rolled loop, which XLA's CPU compiler takes about 0.3 s to
compile at every call site of a program (a step of CMA-ES or PSO has several, the driver two
more). Written out here as its 20 unrolled rounds, it compiles in about a fifth of that and gives
the same words: every function below returns exactly what its ``jax.random`` namesake returns
(tested bit for bit; each is jit-compiled, as jax.random's are, so that an eager call rounds as a
compiled one does), for raw ``uint32[2]`` keys and typed threefry keys in JAX's default
partitionable mode. Anything else (another key implementation, a 64-bit or 16-bit float, more
than ``2**32`` numbers in one draw) goes to ``jax.random`` itself.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["threefry2x32", "split", "bits", "uniform", "normal", "bernoulli", "randint", "permutation"]

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def threefry2x32(k1: jax.Array, k2: jax.Array, x1: jax.Array, x2: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The Threefry-2x32 hash (20 rounds) of counters ``(x1, x2)`` under key ``(k1, k2)``, all
    ``uint32``, unrolled: the same words as JAX's ``threefry2x32`` primitive."""
    ks = (k1, k2, k1 ^ k2 ^ np.uint32(0x1BD11BDA))
    x1, x2 = x1 + ks[0], x2 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x1 = x1 + x2
            x2 = ((x2 << np.uint32(r)) | (x2 >> np.uint32(32 - r))) ^ x1
        x1 = x1 + ks[(i + 1) % 3]
        x2 = x2 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x1, x2


_THREEFRY = None


def _words(key, n: int):
    """The two ``uint32`` words of a threefry key (raw ``uint32[2]`` or typed) when this module
    can draw ``n`` numbers from it exactly as jax.random does; else ``None``."""
    global _THREEFRY
    if not jax.config.jax_threefry_partitionable or n >= 2**32:
        return None
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if _THREEFRY is None:
            _THREEFRY = jax.random.key_impl(jax.random.key(0, impl="threefry2x32"))
        if key.shape != () or jax.random.key_impl(key) != _THREEFRY:
            return None
        key = jax.random.key_data(key)
    if key.dtype != jnp.uint32 or key.shape != (2,):
        return None
    return key[0], key[1]


def _hash(k1, k2, n: int) -> tuple[jax.Array, jax.Array]:
    """The hash of counters ``0 .. n-1`` (high words 0): jax.random's counters for ``n`` numbers."""
    lo = jax.lax.iota(jnp.uint32, n)
    return threefry2x32(k1, k2, jnp.zeros_like(lo), lo)


@partial(jax.jit, static_argnums=(1,))
def split(key: jax.Array, num: int = 2) -> jax.Array:
    """``jax.random.split(key, num)``: ``num`` new keys, raw ``(num, 2)`` for a raw key, typed
    ``(num,)`` for a typed one."""
    words = _words(key, num)
    if words is None:
        return jax.random.split(key, num)
    b1, b2 = _hash(*words, num)
    out = jnp.stack([b1, b2], axis=-1)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(out, impl="threefry2x32")
    return out


@partial(jax.jit, static_argnums=(1,))
def bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """``jax.random.bits(key, shape, uint32)``."""
    shape = tuple(shape)
    n = math.prod(shape)
    words = _words(key, n)
    if words is None:
        return jax.random.bits(key, shape, jnp.uint32)
    b1, b2 = _hash(*words, n)
    return (b1 ^ b2).reshape(shape)


@partial(jax.jit, static_argnums=(1, 2))
def uniform(key: jax.Array, shape: tuple[int, ...] = (), dtype=None, minval=0.0, maxval=1.0) -> jax.Array:
    """``jax.random.uniform(key, shape, dtype, minval, maxval)``."""
    shape = tuple(shape)
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    if dtype != jnp.float32 or _words(key, math.prod(shape)) is None:
        return jax.random.uniform(key, shape, dtype, minval, maxval)
    minval = jax.lax.broadcast_to_rank(jax.lax.convert_element_type(minval, dtype), len(shape))
    maxval = jax.lax.broadcast_to_rank(jax.lax.convert_element_type(maxval, dtype), len(shape))
    one = np.array(1.0, np.float32).view(np.uint32)
    floats = jax.lax.bitcast_convert_type((bits(key, shape) >> np.uint32(9)) | one, jnp.float32) - np.float32(1.0)
    return jax.lax.max(minval, floats * (maxval - minval) + minval)


@partial(jax.jit, static_argnums=(1, 2))
def normal(key: jax.Array, shape: tuple[int, ...] = (), dtype=None) -> jax.Array:
    """``jax.random.normal(key, shape, dtype)``: ``sqrt(2) erfinv(u)``, ``u`` uniform in ``(-1, 1)``."""
    shape = tuple(shape)
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    if dtype != jnp.float32 or _words(key, math.prod(shape)) is None:
        return jax.random.normal(key, shape, dtype)
    lo = np.nextafter(np.float32(-1.0), np.float32(0.0))
    u = uniform(key, shape, dtype, lo, np.float32(1.0))
    return np.float32(np.sqrt(2.0)) * jax.lax.erf_inv(u)


@partial(jax.jit, static_argnums=(2,))
def bernoulli(key: jax.Array, p=0.5, shape: tuple[int, ...] | None = None) -> jax.Array:
    """``jax.random.bernoulli(key, p, shape)`` (its default ``mode="low"``): ``uniform < p``."""
    dtype = jax.lax.dtype(p)
    if not jnp.issubdtype(dtype, jnp.floating):
        return jax.random.bernoulli(key, p, shape)
    p = jax.lax.convert_element_type(p, dtype)
    shape = np.shape(p) if shape is None else tuple(shape)
    return uniform(key, shape, dtype) < p


@partial(jax.jit, static_argnums=(1, 2, 3))
def randint(key: jax.Array, shape: tuple[int, ...], minval: int, maxval: int) -> jax.Array:
    """``jax.random.randint(key, shape, minval, maxval)`` (int32) for Python-int bounds: two words
    per number, ``(hi * 2**32 + lo) mod span`` computed in 32 bits, as jax.random does."""
    shape = tuple(shape)
    i32 = np.iinfo(np.int32)
    if (not all(isinstance(v, int) for v in (minval, maxval)) or not i32.min <= minval <= i32.max
            or not i32.min <= maxval <= i32.max or _words(key, math.prod(shape)) is None):
        return jax.random.randint(key, shape, minval, maxval)
    span = maxval - minval if maxval > minval else 1  # jax.random: minval where maxval <= minval
    half = (2**16) % span
    multiplier = np.uint32((half * half) % 2**32 % span)  # 2**32 mod span, with jax.random's uint32 wrap
    k1, k2 = split(key)
    hi, lo = bits(k1, shape), bits(k2, shape)
    span = np.uint32(span)
    offset = (hi % span * multiplier + lo % span) % span
    return np.int32(minval) + offset.astype(jnp.int32)


@partial(jax.jit, static_argnums=(1,))
def permutation(key: jax.Array, n: int) -> jax.Array:
    """``jax.random.permutation(key, n)`` for an int ``n``: ``arange(n)`` sorted by random words,
    as many rounds as jax.random takes (one below n = 1,625)."""
    if _words(key, n) is None:
        return jax.random.permutation(key, n)
    x = jnp.arange(n)
    for _ in range(int(np.ceil(3 * np.log(max(1, n)) / np.log(np.iinfo(np.uint32).max)))):
        key, subkey = split(key)
        x = jax.lax.sort_key_val(bits(subkey, (n,)), x, 0)[1]
    return x
