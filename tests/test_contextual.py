"""Task pools, task sampling, policy scoring, and a small contextual PPO run on unseen ellipses."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import contextual as cx
from jaxmorph import presets
from jaxmorph.methods import ppo


@pytest.fixture(scope="module")
def base():
    return jm.problems.paper("ellipse")


@jax.jit
def single_reward(a, b, action):
    """The paper ellipse's reward of one design on one ellipse (a single-task problem)."""
    return jm.problems.paper("ellipse").replace(task=jm.Ellipse(a, b))(action)


# A trained policy's GREEDY actions, jit-compiled once per context shape (eagerly, each op of the
# networks would compile on its own); the config is static.
policy_action = jax.jit(ppo.policy_action, static_argnums=2)


def seed_row(tree, s):
    """Seed ``s`` of every array of ``tree``, indexed on the host (NumPy: no program per shape)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[s], tree)


# ----------------------------------------------------------------------------------------------
# Sampling and indexing task pools.


def test_random_ellipses_shapes_ranges_and_keys():
    pool = cx.random_ellipses(jax.random.PRNGKey(0), 500, a_range=(0.30, 0.50), b_range=(0.15, 0.30))
    assert isinstance(pool, jm.Ellipse) and pool.batch_shape == (500,) and cx.pool_size(pool) == 500
    a, b = np.asarray(pool.a), np.asarray(pool.b)
    assert a.min() >= 0.30 and a.max() <= 0.50 and b.min() >= 0.15 and b.max() <= 0.30
    # uniform: each half of each range holds about half the draws (binomial sd ~ 11)
    assert abs(np.sum(a < 0.40) - 250) < 60 and abs(np.sum(b < 0.225) - 250) < 60
    chex.assert_shape(pool.context(), (500, 7))
    again = cx.random_ellipses(jax.random.PRNGKey(0), 500)
    other = cx.random_ellipses(jax.random.PRNGKey(1), 500)
    np.testing.assert_array_equal(again.a, pool.a)
    assert not np.array_equal(other.a, pool.a)


@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(n=0), ValueError, r"n must be >= 1, got 0"),
        (dict(n=2.0), TypeError, r"n must be an integer, got 2.0"),
        (dict(n=4, a_range=(0.5, 0.3)), ValueError, r"a_range must be \(low, high\) with 0 < low < high, got \(0.5, 0.3\)"),
        (dict(n=4, b_range=(0.0, 0.3)), ValueError, r"b_range must be .* got \(0.0, 0.3\)"),
    ],
)
def test_random_ellipses_errors(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        cx.random_ellipses(jax.random.PRNGKey(0), **kw)


def test_task_at_indexes_every_leaf_and_broadcasts_shared_ones():
    pool = jm.Ellipse(jnp.array([0.30, 0.40, 0.50]), 0.25, center=jnp.array([[0.0, 0.1], [0.2, 0.0], [0.0, 0.0]]))
    one = cx.task_at(pool, 1)
    assert one.batch_shape == ()
    np.testing.assert_allclose(one.context(), jm.Ellipse(0.40, 0.25, center=(0.2, 0.0)).context())
    np.testing.assert_allclose(one.sample(64), jm.Ellipse(0.40, 0.25, center=(0.2, 0.0)).sample(64), atol=1e-7)
    sub = cx.task_at(pool, jnp.array([2, 0, 2]))
    assert sub.batch_shape == (3,)
    np.testing.assert_allclose(sub.a, [0.50, 0.30, 0.50])
    np.testing.assert_allclose(sub.b, [0.25, 0.25, 0.25])
    np.testing.assert_allclose(sub.center, [[0.0, 0.0], [0.0, 0.1], [0.0, 0.0]])
    # traced indices work (the agents draw a task per episode inside jit)
    a = jax.jit(lambda i: cx.task_at(pool, i).a)(jnp.array([1, 1]))
    np.testing.assert_allclose(a, [0.40, 0.40])
    with pytest.raises(ValueError, match=r"batch shape \(K,\), got \(\)"):
        cx.task_at(jm.Ellipse(0.4, 0.25), 0)
    assert cx.pool_size(jm.Ellipse(0.4, 0.25)) == 0


def test_evaluate_policy_rewards_each_design_on_its_own_task(base):
    tasks = cx.random_ellipses(jax.random.PRNGKey(3), 5)
    rng = np.random.default_rng(0)
    fixed = jnp.asarray(rng.uniform(-1, 1, (5, 3)), jnp.float32)
    # under jit (one compiled program, not op-by-op dispatch of the pool's reward)
    actions, rewards = jax.jit(lambda t: cx.evaluate_policy(lambda c: fixed, base, t))(tasks)
    np.testing.assert_array_equal(actions, fixed)
    chex.assert_shape(rewards, (5,))
    a, b, fixed, rewards = (np.asarray(x) for x in (tasks.a, tasks.b, fixed, rewards))
    for i in range(5):  # one single-task problem per design, built from scratch
        np.testing.assert_allclose(rewards[i], single_reward(a[i], b[i], fixed[i]), atol=1e-6)


def test_heuristic_actions_are_the_papers_closed_forms(base):
    tasks = jm.Ellipse(jnp.array([0.40, 0.35]), jnp.array([0.25, 0.20]))

    @jax.jit  # one compiled program (eagerly, each op would compile alone); the problem is an argument
    def designs(base, tasks):
        return {k: base.design(u) for k, u in cx.heuristic_actions(base, tasks).items()}

    d = designs(base, tasks)
    a, b = np.array([0.40, 0.35]), np.array([0.25, 0.20])
    l_eq = np.sqrt((a**2 + b**2) / 4)  # sqrt(E[r^2] / 2), E[r^2] = (a^2 + b^2) / 2
    np.testing.assert_allclose(np.asarray(d["equal-dex"])[:, :2], np.stack([l_eq, l_eq], -1), atol=1e-6)
    np.testing.assert_allclose(np.asarray(d["band-match"])[:, :2], np.stack([(a + b) / 2, (a - b) / 2], -1), atol=1e-6)


# ----------------------------------------------------------------------------------------------
# Contextual PPO: one policy for a distribution of ellipses, asked about unseen ones.

#: The paper's settings. The defaults are tuned for one task; with them (initial log_std -4.5),
#: this budget's policy proposes designs below the equal-dex baseline on some unseen tasks.
POOL_CFG = dict(presets.get("ppo", "paper"), widths=(32, 32))
POOL_BUDGET = 10240


@pytest.fixture(scope="module")
def pool_run(base):
    pool = cx.random_ellipses(jax.random.PRNGKey(7), 64)
    prob = base.replace(task=pool, name="ellipse-pool")
    return prob, jm.optimize("ppo", prob, seeds=(1, 2), budget=POOL_BUDGET, **POOL_CFG)


def test_pool_run_greedy_is_per_task_and_contexts_are_standardised(pool_run):
    prob, res = pool_run
    pool = prob.task
    chex.assert_shape(res.greedy_action, (2, 64, 3))
    chex.assert_shape(res.greedy_reward, (2, 64))
    ctx = np.asarray(pool.context())
    a, b = np.asarray(pool.a), np.asarray(pool.b)
    greedy_action, greedy_reward = np.asarray(res.greedy_action), np.asarray(res.greedy_reward)
    for s in range(2):
        params = seed_row(res.extras, s)
        np.testing.assert_allclose(policy_action(params, ctx, ppo.PPOConfig(**POOL_CFG)), greedy_action[s], atol=1e-6)
        for i in (0, 31, 63):  # GREEDY reward of pool task i is its own task's reward
            r = single_reward(a[i], b[i], greedy_action[s, i])
            np.testing.assert_allclose(greedy_reward[s, i], r, atol=1e-6)
    shift, scale = np.asarray(res.extras["obs_shift"])[0], np.asarray(res.extras["obs_scale"])[0]
    np.testing.assert_allclose(shift[3:5], ctx[:, 3:5].mean(0), rtol=1e-5)
    np.testing.assert_allclose(scale[3:5], ctx[:, 3:5].std(0), rtol=1e-5)
    # entries constant over the pool (kind one-hot, centre) are fed as they are
    np.testing.assert_array_equal(shift[[0, 1, 2, 5, 6]], 0.0)
    np.testing.assert_array_equal(scale[[0, 1, 2, 5, 6]], 1.0)


def test_policy_designs_for_unseen_tasks_beat_naive_baselines(base, pool_run):
    _, res = pool_run
    unseen = cx.random_ellipses(jax.random.PRNGKey(99), 16)  # not in the training pool
    a, b = np.asarray(unseen.a, np.float64), np.asarray(unseen.b, np.float64)

    def rewards(actions):  # each design on its own task, one single-task problem at a time
        return np.array([float(single_reward(a[i], b[i], jnp.asarray(actions[i], jnp.float32))) for i in range(len(a))])

    # equal-dex (the paper's naive baseline), computed here from its definition
    l_eq = np.sqrt((a**2 + b**2) / 4)
    u_eq = 2 * (l_eq - 0.05) / 0.55 - 1
    r_eq = rewards(np.stack([u_eq, u_eq, np.zeros_like(u_eq)], -1))
    # the best context-free design: the dense-grid optimum of the pool's mean ellipse, for all
    g = np.linspace(-1, 1, 301)
    grid = np.stack([*np.meshgrid(g, g, indexing="ij"), np.zeros((301, 301))], -1).reshape(-1, 3)
    mean_task = base.replace(task=jm.Ellipse(0.40, 0.225))
    u_single = grid[int(np.argmax(np.asarray(jax.jit(lambda x: mean_task(x))(jnp.asarray(grid, jnp.float32)))))]
    r_single = rewards(np.broadcast_to(u_single, (len(a), 3)))

    contexts = np.asarray(unseen.context())
    for s in range(res.n_seeds):
        u = np.asarray(policy_action(seed_row(res.extras, s), contexts, ppo.PPOConfig(**POOL_CFG)))
        r = rewards(u)
        assert np.all(r > r_eq), (r, r_eq)  # every unseen task, no re-optimisation
        assert np.mean(r - r_eq) > 0.15
        assert np.mean(r) > np.mean(r_single) + 0.2  # the policy uses the context
