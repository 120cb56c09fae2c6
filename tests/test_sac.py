"""SAC-specific facts: the squashed-Gaussian policy and the entropy coefficient's config.

The training runs (quality, GREEDY, determinism, sweeps, task pools) are tested for SAC and DDPG
alike in ``test_rl_common.py``.
"""

import functools

import chex
import jax
import numpy as np
import pytest

from jaxmorph import presets
from jaxmorph.methods import bandit, nets, sac


def test_log_prob_is_the_tanh_squashed_gaussian_density():
    actor = nets.GaussianActor((8,), 3)
    # observations and noise drawn on the host (jax.random's normals would add their own compiles)
    rng = np.random.default_rng(0)
    obs = (0.5 * rng.standard_normal((4096, 7))).astype(np.float32)
    eps = rng.standard_normal((4096, 3)).astype(np.float32)

    # LLVM's optimisations off: half the compile time of a program that runs for milliseconds; the
    # values differ from an optimised build's only in rounding, which the comparisons allow for
    @functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})
    def draw(obs, eps):
        (params,) = bandit.init_mlp_params(jax.random.PRNGKey(1), (actor, (obs[:1],)))
        return sac.sample_action(actor, params, obs, eps), actor.apply(params, obs)

    (a, log_prob), (mean, log_std) = draw(obs, eps)
    chex.assert_shape((a, log_prob), ((4096, 3), (4096,)))
    mean, log_std = np.asarray(mean, np.float64), np.asarray(log_std, np.float64)
    a = np.asarray(a, np.float64)
    # the reparameterisation: a = tanh(mean + std * eps)
    np.testing.assert_allclose(a, np.tanh(mean + np.exp(log_std) * eps), atol=1e-6)
    ok = np.all(np.abs(a) < 0.999, axis=-1)  # where atanh of a float32 tanh is still accurate
    assert ok.mean() > 0.95
    a, mean, log_std = a[ok], mean[ok], log_std[ok]
    # an independent density: u = atanh(a) ~ N(mean, std), and |da/du| = 1 - a^2
    u, std = np.arctanh(a), np.exp(log_std)
    gauss = -0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    ref = np.sum(gauss - np.log1p(-a * a), axis=-1)
    np.testing.assert_allclose(np.asarray(log_prob)[ok], ref, atol=2e-3, rtol=0)


def test_sac_specific_config_errors():
    with pytest.raises(ValueError, match=r"alpha must be > 0.0, got 0.0"):
        sac.SACConfig(alpha=0.0, auto_alpha=True)  # log alpha is trained: alpha must start > 0
    assert sac.SACConfig(alpha=0.0).alpha == 0.0  # a fixed alpha of 0 (no entropy bonus) is allowed
    with pytest.raises(TypeError, match=r"auto_alpha must be a bool, got 1"):
        sac.SACConfig(auto_alpha=1)
    with pytest.raises(TypeError, match=r"target_entropy must be a real number, got 'low'"):
        sac.SACConfig(target_entropy="low")


def test_the_paper_preset_follows_table_5():
    c = sac.SACConfig(**presets.get("sac", "paper"))
    assert (c.episodes, c.batch_size, c.lr, c.buffer_size, c.alpha) == (5000, 256, 3e-4, 100_000, 0.2)
    assert c.auto_alpha is False and c.widths == (64, 64)
    d = sac.SACConfig()  # the defaults: the same budget, batch and networks
    assert (d.episodes, d.batch_size, d.widths, d.auto_alpha) == (5000, 256, (64, 64), False)
    with pytest.raises(ValueError, match=r"log_std_min must be < 2.0, got 2.0"):
        sac.SACConfig(log_std_min=2.0)
