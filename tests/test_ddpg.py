"""DDPG-specific facts: the exploration noise and the config.

The training runs (quality, GREEDY, determinism, sweeps, task pools) are tested for SAC and DDPG
alike in ``test_rl_common.py``.
"""

import functools

import jax
import numpy as np
import pytest

from jaxmorph import presets
from jaxmorph.methods import bandit, ddpg, nets


def test_exploration_is_clipped_gaussian_noise_around_the_actor():
    actor = nets.DeterministicActor((8,), 3)
    # the observations and the noise come from the host (jax.random's normals would add their own compile)
    obs = np.zeros((20000, 7), np.float32)
    obs[:, 1] = 1.0
    eps = np.random.default_rng(1).standard_normal((20000, 3)).astype(np.float32)

    # LLVM's optimisations off: half the compile time of a program that runs for milliseconds; the
    # values differ from an optimised build's only in rounding, which the comparisons allow for
    @functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})
    def draw(obs, eps):
        (params,) = bandit.init_mlp_params(jax.random.PRNGKey(0), (actor, (obs[:1],)))
        return (actor.apply(params, obs[:1])[0], ddpg.explore(actor, params, obs, 0.1, eps),
                ddpg.explore(actor, params, obs, 5.0, eps))

    mu, a, far = (np.asarray(x) for x in draw(obs, eps))
    assert np.all(np.abs(mu) < 0.7)
    np.testing.assert_allclose(a, np.clip(mu + 0.1 * eps, -1, 1), atol=1e-6)
    np.testing.assert_allclose(a.mean(0), mu, atol=4e-3)  # mu is well inside the box: no clipping
    np.testing.assert_allclose(a.std(0), 0.1, rtol=0.03)
    assert far.min() == -1.0 and far.max() == 1.0  # clipped to the box


def test_ddpg_specific_config_errors():
    with pytest.raises(ValueError, match=r"noise_std must be >= 0.0, got -0.1"):
        ddpg.DDPGConfig(noise_std=-0.1)


def test_the_paper_preset_follows_table_5():
    c = ddpg.DDPGConfig(**presets.get("ddpg", "paper"))
    assert (c.episodes, c.batch_size, c.lr, c.buffer_size) == (5000, 256, 1e-3, 100_000)
    assert c.noise_std == 0.1 and c.widths == (64, 64)
    d = ddpg.DDPGConfig()  # the defaults: the same budget, batch, learning rate and networks
    assert (d.episodes, d.batch_size, d.lr, d.widths) == (5000, 256, 1e-3, (64, 64))
