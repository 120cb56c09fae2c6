"""jaxmorph.envs: the Brax environment, and Brax's own PPO and SAC trainers run on it unchanged.

Expected values are computed here from the paper's numbers (the box [0.05, 0.60]^2 x [0, pi], the
ellipse's context [0, 1, 0, a, b, 0, 0]) and jaxmorph's reward function, never read back from the
environment under test.
"""

from __future__ import annotations

import functools
import subprocess
import sys

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_training
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo
from brax.training.agents.sac import networks as sac_networks
from brax.training.agents.sac import train as sac

import jaxmorph as jm
from jaxmorph import envs

LOW = np.array([0.05, 0.05, 0.0])
HIGH = np.array([0.60, 0.60, np.pi])
ELLIPSE = jm.Ellipse(0.40, 0.25)
POOL_A = np.array([0.30, 0.36, 0.44, 0.50])
POOL_B = np.array([0.15, 0.28, 0.20, 0.25])


def box_design(action):
    """The paper's tanh box, written out: low + (a + 1) / 2 * (high - low)."""
    a = np.asarray(action, np.float64)
    return LOW + 0.5 * (a + 1.0) * (HIGH - LOW)


def ellipse_context(a, b):
    """[one-hot kind (ellipse = 1 of circle, ellipse, rectangle), a, b, centre x, centre y]."""
    return np.array([0.0, 1.0, 0.0, a, b, 0.0, 0.0], np.float32)


REF_CHUNK = 64  # ref_reward evaluates fixed-size chunks: one compile of jm.reward for the whole file


@jax.jit
def _chunk_reward(design, a, b):
    """jm.reward, r_hyb with N = 720, of ``REF_CHUNK`` designs, each on its own ellipse (a, b)."""
    return jm.reward(design, jm.Ellipse(a, b), kind="hybrid", n_points=720)


def ref_reward(action, a=0.40, b=0.25):
    """jm.reward of the box design of ``action`` on the ellipse (a, b): r_hyb, N = 720.

    ``action`` is one action ``(3,)`` or a batch ``(n, 3)``; ``a`` and ``b`` are scalars or ``(n,)``
    (one ellipse per action). Padded to chunks of ``REF_CHUNK`` rows, so every call has one shape.
    """
    action = np.asarray(action, np.float64)
    single = action.ndim == 1
    action = action.reshape(-1, 3)
    n = len(action)
    a, b = (np.broadcast_to(np.asarray(v, np.float64), (n,)) for v in (a, b))
    out = []
    for i in range(0, n, REF_CHUNK):
        pad = REF_CHUNK - len(action[i : i + REF_CHUNK])
        design = np.pad(box_design(action[i : i + REF_CHUNK]), ((0, pad), (0, 0)), mode="edge")
        ab = (jnp.asarray(np.pad(v[i : i + REF_CHUNK], (0, pad), mode="edge"), jnp.float32) for v in (a, b))
        r = _chunk_reward(jnp.asarray(design, jnp.float32), *ab)
        out.append(np.asarray(r)[: REF_CHUNK - pad])
    out = np.concatenate(out)
    return float(out[0]) if single else out


def host_keys(n, seed):
    """``n`` raw PRNG keys, uint32 pairs drawn on the host (every pair is a threefry key; an eager
    ``jax.random.split`` would compile a program for every count)."""
    return jnp.asarray(np.random.default_rng(seed).integers(0, 2**32, (n, 2), dtype=np.uint32))


def host_actions(n, seed, dim=3):
    """``n`` actions uniform in ``[-1, 1]^dim``, float32, drawn on the host by NumPy."""
    return jnp.asarray(np.random.default_rng(seed).uniform(-1.0, 1.0, (n, dim)), jnp.float32)


@pytest.fixture(scope="module")
def env():
    return envs.MorphologyEnv()


@pytest.fixture(scope="module")
def pool_env():
    return envs.MorphologyEnv(jm.Problem(jm.Ellipse(jnp.asarray(POOL_A), jnp.asarray(POOL_B)), name="pool"))


@pytest.fixture(scope="module")
def jitted(env):
    return jax.jit(env.reset), jax.jit(env.step)


# ----------------------------------------------------------------------------------------------
# The Env API


def test_is_a_brax_env_with_the_paper_sizes(env):
    assert isinstance(env, brax.envs.Env)
    assert env.observation_size == 7 and env.action_size == 3
    assert isinstance(env.backend, str)
    assert env.unwrapped is env
    assert env.problem.name == "ellipse" and env.n_tasks is None
    assert envs.MorphologyEnv(jm.problems.paper("circle")).action_size == 1


def test_reset_shapes_and_dtypes(jitted):
    reset, _ = jitted
    s = reset(jax.random.PRNGKey(3))
    assert isinstance(s, brax.envs.State)
    assert s.pipeline_state is None
    assert s.obs.shape == (7,) and s.obs.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(s.obs), ellipse_context(0.40, 0.25))
    assert s.reward.shape == () and s.reward.dtype == jnp.float32 and float(s.reward) == 0.0
    assert s.done.shape == () and s.done.dtype == jnp.float32 and float(s.done) == 0.0
    assert set(s.metrics) == {"L1", "L2", "theta2", "coverage", "action_clipped"}
    assert s.info["design"].shape == (3,) and s.info["action"].shape == (3,)


def test_step_reward_is_jm_reward_of_the_box_design(jitted):
    reset, step = jitted
    s0 = reset(jax.random.PRNGKey(0))
    for action in ([0.0, 0.0, 0.0], [-0.0857, -0.7171, 0.3], [0.9, -0.95, -1.0], [-0.6, 0.2, 1.0]):
        s = step(s0, jnp.asarray(action, jnp.float32))
        np.testing.assert_allclose(float(s.reward), ref_reward(action), rtol=0, atol=2e-6)
        np.testing.assert_allclose(np.asarray(s.info["design"]), box_design(action), atol=1e-6)
        np.testing.assert_allclose(
            [float(s.metrics["L1"]), float(s.metrics["L2"]), float(s.metrics["theta2"])], box_design(action), atol=1e-6
        )
        assert float(s.done) == 1.0 and s.done.dtype == jnp.float32
        assert s.reward.dtype == jnp.float32
        assert float(s.metrics["action_clipped"]) == 0.0  # in the box: mapped, nothing clipped
        np.testing.assert_array_equal(np.asarray(s.obs), ellipse_context(0.40, 0.25))


def test_coverage_metric_matches_reward_terms(jitted):
    reset, step = jitted
    action = np.array([-0.9, -0.9, 0.0])  # L1 = L2 = 0.0775 m: reaches none of the ellipse
    s = step(reset(jax.random.PRNGKey(0)), jnp.asarray(action, jnp.float32))
    cov = float(jm.reward_terms(jnp.asarray(box_design(action), jnp.float32), ELLIPSE).coverage)
    assert cov == 0.0 and float(s.metrics["coverage"]) == cov
    action = np.array([0.0, -0.5, 0.0])
    s = step(reset(jax.random.PRNGKey(0)), jnp.asarray(action, jnp.float32))
    cov = float(jm.reward_terms(jnp.asarray(box_design(action), jnp.float32), ELLIPSE).coverage)
    np.testing.assert_allclose(float(s.metrics["coverage"]), cov, atol=1e-7)


def test_actions_outside_the_box_are_clipped_and_counted(jitted):
    reset, step = jitted
    s = step(reset(jax.random.PRNGKey(0)), jnp.asarray([1.7, -3.0, 0.2], jnp.float32))
    np.testing.assert_allclose(float(s.reward), ref_reward([1.0, -1.0, 0.2]), atol=2e-6)
    np.testing.assert_allclose(np.asarray(s.info["action"]), [1.0, -1.0, 0.2], atol=1e-7)
    assert float(s.metrics["action_clipped"]) == 2.0  # two components were outside [-1, 1]
    s = step(reset(jax.random.PRNGKey(0)), jnp.asarray([1.0, -1.0, 0.2], jnp.float32))  # the edges
    assert float(s.metrics["action_clipped"]) == 0.0


def test_bad_input_is_refused_with_a_clear_message(env):
    s = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"action must have shape \(3,\).*got shape \(2,\)"):
        env.step(s, jnp.zeros(2))
    with pytest.raises(ValueError, match=r"action must have shape \(3,\).*got shape \(4, 3\)"):
        env.step(s, jnp.zeros((4, 3)))
    with pytest.raises(TypeError, match=r"problem must be a jaxmorph.Problem, got .*Ellipse"):
        envs.MorphologyEnv(ELLIPSE)
    with pytest.raises(TypeError, match=r"problem must be a jaxmorph.Problem, got 'ellipse'"):
        envs.MorphologyEnv("ellipse")
    grid = jm.Problem(jm.Ellipse(jnp.full((2, 3), 0.4), 0.25))
    with pytest.raises(ValueError, match=r"batch shape \(K,\), got \(2, 3\)"):
        envs.MorphologyEnv(grid)
    with pytest.raises(TypeError, match=r"problem must be a jaxmorph.Problem or MorphologyEnv, got 3"):
        envs.policy_design(lambda p, deterministic: None, None, 3)


def test_jit_and_vmap_over_keys(env):
    states = jax.jit(jax.vmap(env.reset))(host_keys(16, 7))
    assert states.obs.shape == (16, 7) and states.done.shape == (16,)
    actions = host_actions(16, 8)
    out = jax.jit(jax.vmap(env.step))(states, actions)
    assert out.reward.shape == (16,) and out.info["design"].shape == (16, 3)
    np.testing.assert_array_equal(np.asarray(out.done), np.ones(16, np.float32))
    np.testing.assert_allclose(np.asarray(out.reward), ref_reward(np.asarray(actions)), atol=2e-6)


def test_n_link_problems_two_links_reward_is_the_closed_form_2r_reward():
    env3 = envs.MorphologyEnv(jm.arms.problem("ellipse", n=3, offsets=True))
    assert env3.action_size == 5 and env3.observation_size == 7
    assert env3.design_names == ("L1", "L2", "L3", "o2", "o3")
    env2 = envs.MorphologyEnv(jm.arms.problem("ellipse", n=2))  # DLS IK, no closed form inside
    assert env2.action_size == 2 and env2.design_names == ("L1", "L2")
    actions = np.array([[-0.0857, -0.7171], [0.0, -0.4], [0.3, 0.1], [-0.9, 0.9]], np.float32)
    states = jax.vmap(env2.reset)(host_keys(4, 0))
    out = jax.jit(jax.vmap(env2.step))(states, jnp.asarray(actions))
    np.testing.assert_array_equal(np.asarray(out.done), np.ones(4))
    np.testing.assert_allclose(np.asarray(out.info["design"]), box_design(np.c_[actions, np.zeros(4)])[:, :2], atol=1e-6)
    closed_form = ref_reward(np.c_[actions, np.zeros(4)])  # the 2R closed-form reward of (L1, L2)
    np.testing.assert_allclose(np.asarray(out.reward), closed_form, atol=3e-5)
    assert set(out.metrics) == {"L1", "L2", "coverage", "action_clipped"}


# ----------------------------------------------------------------------------------------------
# Task pools


def test_pool_reset_draws_tasks_uniformly_and_rewards_on_the_drawn_task(pool_env):
    assert pool_env.n_tasks == 4
    n = 4000
    states = jax.jit(jax.vmap(pool_env.reset))(host_keys(n, 11))
    idx = np.asarray(states.info["task_index"])
    counts = np.bincount(idx, minlength=4)
    assert counts.sum() == n and np.all(np.abs(counts - n / 4) < 4 * np.sqrt(n * 0.25 * 0.75))  # 4 sigma
    expected_obs = np.stack([ellipse_context(POOL_A[i], POOL_B[i]) for i in idx])
    np.testing.assert_allclose(np.asarray(states.obs), expected_obs, atol=1e-7)
    sub = slice(0, 12)
    actions = host_actions(12, 12)
    sub_states = jax.tree_util.tree_map(lambda x: np.asarray(x)[sub], states)  # on the host
    out = jax.jit(jax.vmap(pool_env.step))(sub_states, actions)
    expected = ref_reward(np.asarray(actions), POOL_A[idx[sub]], POOL_B[idx[sub]])
    np.testing.assert_allclose(np.asarray(out.reward), expected, atol=2e-6)


def _roll(wrapped, n_envs, n_steps, seed):
    """Step a batched wrapped env; per step the observation the action saw, the action, the reward."""
    state = jax.jit(wrapped.reset)(host_keys(n_envs, seed))
    step = jax.jit(wrapped.step)
    rows = []
    for t in range(n_steps):
        action = host_actions(n_envs, 100 + t)
        nxt = step(state, action)
        rows.append((np.asarray(state.obs), np.asarray(action), np.asarray(nxt.reward), np.asarray(nxt.done)))
        state = nxt
    return rows


def _check_rewards_match_observed_tasks(rows):
    for obs, action, reward, done in rows:
        np.testing.assert_array_equal(done, np.ones_like(done))
        np.testing.assert_allclose(reward, ref_reward(action, obs[:, 3], obs[:, 4]), atol=2e-6)


def test_brax_default_wrapper_keeps_each_env_on_its_task(pool_env):
    rows = _roll(brax_training.wrap(pool_env, episode_length=1), n_envs=6, n_steps=3, seed=5)
    _check_rewards_match_observed_tasks(rows)
    for obs, *_ in rows[1:]:  # AutoResetWrapper restores the first observation
        np.testing.assert_array_equal(obs, rows[0][0])


def test_jaxmorph_wrap_draws_a_new_task_every_episode(pool_env):
    rows = _roll(envs.wrap(pool_env, episode_length=1), n_envs=8, n_steps=6, seed=5)
    _check_rewards_match_observed_tasks(rows)
    tasks = np.array([[int(np.argmin(np.abs(POOL_A - o[3]))) for o in obs] for obs, *_ in rows])  # (steps, envs)
    assert np.any(tasks[1:] != tasks[:-1], axis=0).all()  # every env changed task at least once
    assert set(np.unique(tasks)) == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="randomization_fn"):
        envs.wrap(pool_env, randomization_fn=lambda sys: (sys, None))


# ----------------------------------------------------------------------------------------------
# Brax's registry


def test_registered_with_brax():
    env = brax.envs.get_environment(envs.ENV_NAME, problem=jm.problems.paper("rectangle"))
    assert isinstance(env, envs.MorphologyEnv) and env.problem.name == "rectangle"
    batched = brax.envs.create(envs.ENV_NAME, episode_length=1, batch_size=4)
    s = jax.jit(batched.reset)(jax.random.PRNGKey(0))
    assert s.obs.shape == (4, 7)
    s = jax.jit(batched.step)(s, jnp.zeros((4, 3)))
    np.testing.assert_allclose(np.asarray(s.reward), [ref_reward([0.0, 0.0, 0.0])] * 4, atol=2e-6)
    np.testing.assert_array_equal(np.asarray(s.done), np.ones(4))


# ----------------------------------------------------------------------------------------------
# Brax's trainers, unchanged (tiny budgets)


@functools.lru_cache(maxsize=None)
def random_design_rewards():
    """Rewards of 1,024 uniform random actions on the paper's ellipse (jm.reward, independent)."""
    return ref_reward(np.random.default_rng(0).uniform(-1.0, 1.0, (1024, 3)))


def _check_trained(make_policy, params, metrics, env, beat_quantile):
    out = envs.policy_design(make_policy, params, env)
    assert out.action.shape == (3,) and out.design.shape == (3,)
    np.testing.assert_allclose(np.asarray(out.design), box_design(np.asarray(out.action)), atol=1e-6)
    np.testing.assert_allclose(float(out.reward), ref_reward(np.asarray(out.action)), atol=2e-6)
    # the trained policy's design beats most random designs
    assert float(out.reward) > np.quantile(random_design_rewards(), beat_quantile)
    # brax's evaluator reports the reward and the design that the environment recorded; with a
    # deterministic eval every eval env plays the policy's mode, so they are that design's
    assert {"eval/episode_reward", "eval/episode_L1", "eval/episode_L2"} <= set(metrics)
    np.testing.assert_allclose(metrics["eval/episode_reward"], float(out.reward), atol=1e-5)
    np.testing.assert_allclose(
        [metrics["eval/episode_L1"], metrics["eval/episode_L2"]], np.asarray(out.design)[:2], atol=1e-5
    )
    assert metrics["eval/avg_episode_length"] == 1.0
    # brax's tanh-squashed actions are in [-1, 1]: the environment maps them, never clips them
    assert metrics["eval/episode_action_clipped"] == 0.0
    return out


@pytest.fixture(scope="module")
def ppo_run(env):
    net = functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(32, 32),
                            value_hidden_layer_sizes=(32, 32))
    with envs.brax_compat():
        return ppo.train(
            env, num_timesteps=2048, episode_length=1, num_envs=64, unroll_length=1, batch_size=64,
            num_minibatches=2, num_updates_per_batch=8, learning_rate=1e-3, num_evals=1, num_eval_envs=8,
            deterministic_eval=True, network_factory=net, seed=1,
        )


@pytest.fixture(scope="module")
def sac_run(env):
    # brax's SAC tunes alpha from alpha = 1; reward_scaling = 30 (brax's own knob) is alpha / 30 for
    # this one-step reward of ~1, so the tiny run learns
    net = functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=(32, 32))
    with envs.brax_compat():
        return sac.train(
            env, num_timesteps=1024, episode_length=1, num_envs=16, batch_size=64, min_replay_size=64,
            grad_updates_per_step=4, reward_scaling=30.0, learning_rate=1e-3, num_evals=1, num_eval_envs=8,
            deterministic_eval=True, network_factory=net, seed=1,
        )


def test_brax_ppo_train_runs_unchanged(ppo_run, env):
    make_policy, params, metrics = ppo_run
    _check_trained(make_policy, params, metrics, env, beat_quantile=0.95)


def test_brax_sac_train_runs_unchanged(sac_run, env):
    make_policy, params, metrics = sac_run
    _check_trained(make_policy, params, metrics, env, beat_quantile=0.9)


def test_policy_design_on_a_pool(ppo_run, pool_env):
    make_policy, params, _ = ppo_run  # any policy over 7-dim contexts will do
    out = envs.policy_design(make_policy, params, pool_env.problem)
    assert out.design.shape == (4, 3) and out.reward.shape == (4,)
    expected = ref_reward(np.asarray(out.action), POOL_A, POOL_B)
    np.testing.assert_allclose(np.asarray(out.reward), expected, atol=2e-6)


def test_device_put_replicated_shim_replicates():
    tree = {"w": jnp.arange(6.0).reshape(2, 3), "b": jnp.ones(2)}
    devices = jax.local_devices()
    with envs.brax_compat():
        rep = jax.device_put_replicated(tree, devices)
    n = len(devices)
    assert rep["w"].shape == (n, 2, 3) and rep["b"].shape == (n, 2)
    for i in range(n):
        np.testing.assert_array_equal(np.asarray(rep["w"][i]), np.asarray(tree["w"]))
    # the trainers pmap over axis "i"; the replicated state carries the sharding their pmapped
    # epochs return, so an epoch's first inputs match its outputs (one compile, not two)
    assert ppo._PMAP_AXIS_NAME == sac._PMAP_AXIS_NAME == "i"
    out = jax.pmap(lambda t: jax.tree_util.tree_map(lambda x: x + 1, t), axis_name="i")(rep)
    assert out["w"].sharding == rep["w"].sharding


def test_brax_compat_is_scoped_to_its_block():
    native = vars(jax).get("device_put_replicated")
    with envs.brax_compat():
        inside = jax.device_put_replicated
        with envs.brax_compat():  # nested: the same function, still there after the inner exit
            assert jax.device_put_replicated is inside
        assert jax.device_put_replicated is inside
    assert vars(jax).get("device_put_replicated") is native  # as before the outer block
    with pytest.raises(RuntimeError):
        with envs.brax_compat():
            raise RuntimeError("an error inside the block")
    assert vars(jax).get("device_put_replicated") is native


# ----------------------------------------------------------------------------------------------
# Import isolation


def test_import_jaxmorph_does_not_import_brax_and_envs_leaves_jax_as_it_was():
    code = (
        "import sys, jax\n"
        "before = hasattr(jax, 'device_put_replicated')\n"
        "import jaxmorph, jaxmorph.contextual, jaxmorph.ground_truth\n"
        "jaxmorph.optimize\n"
        "assert 'brax' not in sys.modules, sorted(m for m in sys.modules if m.startswith('brax'))\n"
        "import jaxmorph.envs\n"
        "assert 'brax' in sys.modules\n"
        "assert hasattr(jax, 'device_put_replicated') == before, before\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")
