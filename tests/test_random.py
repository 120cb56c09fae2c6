"""jaxmorph._random gives jax.random's numbers bit for bit (the unrolled threefry that compiles
quicker), for raw and typed keys, eagerly, under jit and under vmap; other key kinds and dtypes go to
jax.random itself."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry2x32_p

from jaxmorph import _random

SEEDS = (0, 7, 2**31 + 5, 2**32 - 1)


def _raw(keys):
    return jax.random.key_data(keys) if jnp.issubdtype(keys.dtype, jax.dtypes.prng_key) else keys


def _draws(key, mod):
    """Every kind of draw, from module ``mod`` (jax.random or jaxmorph._random)."""
    k1, k2, k3, k4, k5 = (mod.split(key, 5))
    return dict(
        split2=_raw(mod.split(key)), split300=_raw(mod.split(k1, 300)),
        bits=mod.bits(k2, (4, 5, 6)) if mod is _random else jax.random.bits(k2, (4, 5, 6), jnp.uint32),
        unit=mod.uniform(k3, (37,), jnp.float32),
        box=mod.uniform(k3, (8, 3), jnp.float32, -1.0, 1.0),
        rows=mod.uniform(k3, (4, 3), jnp.float32, jnp.array([-1.0, 0.0, 0.5]), jnp.array([1.0, 2.0, 0.6])),
        normal=mod.normal(k4, (32, 3), jnp.float32), scalar=mod.normal(k4, (), jnp.float32),
        coin=mod.bernoulli(k5, 0.3, (50,)), coins=mod.bernoulli(k5, jnp.array([0.1, 0.5, 0.9])),
        perm=mod.permutation(k5, 50), perm2=mod.permutation(k4, 2000),  # one and two rounds of sorting
        # spans below and above 2**16 (where 2**32 mod span wraps in 32 bits), an offset range, one value
        ints=mod.randint(k1, (2, 40, 2), 0, 40), wide=mod.randint(k2, (64,), 0, 100_003),
        shifted=mod.randint(k3, (9,), -7, 5), single=mod.randint(k4, (3,), 2, 3),
    )


# Every draw under jit, from a raw key and from the typed key that wraps it inside the program (so
# jaxmorph._random sees a typed key under jit, as it does for a typed argument): one program for both
# parametrizations below, in which XLA merges the two identical hashes (one compile, not two).
_ours_jit = jax.jit(lambda raw: {False: _draws(raw, _random), True: _draws(jax.random.wrap_key_data(raw), _random)})


@pytest.mark.parametrize("typed", [False, True], ids=["raw", "typed"])
def test_every_draw_is_jax_randoms_under_jit_and_vmap(typed):
    make = jax.random.key if typed else jax.random.PRNGKey
    for seed in SEEDS:  # the reference: jax.random, called eagerly (its own compiled draws)
        got, want = _ours_jit(jax.random.PRNGKey(seed))[typed], _draws(make(seed), jax.random)
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    # an eager call is a compiled one too (so it rounds as jax.random's compiled draws do)
    got, want = _draws(make(SEEDS[0]), _random), _draws(make(SEEDS[0]), jax.random)
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    # a typed key splits into typed keys, a raw one into raw keys
    assert jnp.issubdtype(_random.split(make(1)).dtype, jax.dtypes.prng_key) == typed
    if not typed:  # vmapped over keys: each row is that key's draws
        keys = jax.random.split(make(3), 4)
        got = {k: np.asarray(v) for k, v in jax.jit(jax.vmap(lambda k: _draws(k, _random)))(keys).items()}
        for i in range(4):
            want = _draws(keys[i], jax.random)
            for name in want:
                np.testing.assert_array_equal(got[name][i], want[name], err_msg=name)


def test_the_hash_is_the_threefry_primitive(rng):
    # random key and counter words, drawn by NumPy (an eager jax.random.bits would compile a program
    # of its own, threefry included, only to make the inputs)
    words = rng.integers(0, 2**32, (4, 64), dtype=np.uint32)
    # jitted, as the library calls it (eagerly, each of its ~100 operations would dispatch on its own)
    for x, y in zip(jax.jit(_random.threefry2x32)(words[0, 0], words[1, 0], words[2], words[3]),
                    threefry2x32_p.bind(words[0, 0], words[1, 0], words[2], words[3])):
        np.testing.assert_array_equal(x, y)


def test_other_keys_and_dtypes_go_to_jax_random():
    rbg = jax.random.key(1, impl="rbg")
    np.testing.assert_array_equal(jax.random.key_data(_random.split(rbg, 3)),
                                  jax.random.key_data(jax.random.split(rbg, 3)))
    np.testing.assert_array_equal(_random.normal(rbg, (3, 2)), jax.random.normal(rbg, (3, 2)))
    with jax.enable_x64(True):
        key = jax.random.PRNGKey(5)
        for got, want in [(_random.uniform(key, (3, 2), jnp.float64, -1, 1), jax.random.uniform(key, (3, 2), jnp.float64, -1, 1)),
                          (_random.normal(key, (3, 2), jnp.float64), jax.random.normal(key, (3, 2), jnp.float64)),
                          (_random.bernoulli(key, 0.5, (9,)), jax.random.bernoulli(key, 0.5, (9,))),
                          (_random.split(key, 4), jax.random.split(key, 4))]:
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)
    for dtype in (jnp.float16, jnp.bfloat16):
        np.testing.assert_array_equal(_random.uniform(jax.random.PRNGKey(2), (5,), dtype),
                                      jax.random.uniform(jax.random.PRNGKey(2), (5,), dtype))
