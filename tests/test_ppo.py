"""PPO on the morphology bandit: quality against independent references, determinism, compile-once.

CI-sized: the paper's settings (``preset="paper"``: rollouts of 128) with (32, 32) networks and
2,560 episodes (20 updates). Every compiled run is a module-scoped fixture shared by the tests (each
distinct config / seed count / problem structure compiles once). The defaults' own test is
``test_the_defaults_put_every_seeds_greedy_within_1e4_of_the_optimum``.

The ellipse runs are in float64. PPO's training amplifies rounding chaotically (an irrelevant
theta2 axis random-walks, and BEST picks one sample among thousands), so in float32 a seed run in a
batch of 5 and alone (XLA's batched matmuls round differently) drift apart by up to 1e-2 after
20 updates; in float64 they agree to 1e-12, which makes "vmapped equals sequential" and "a sweep
equals separate runs" testable at tight tolerances. The circle runs in float32, the default.
"""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import ground_truth, presets
from jaxmorph.methods import core, ppo

CFG = dict(presets.get("ppo", "paper"), widths=(32, 32))
BUDGET = 2560  # 20 updates of 128 episodes
SEEDS = (1, 2, 3, 4, 5)


@pytest.fixture(scope="module")
def ellipse():
    return jm.problems.paper("ellipse")


@pytest.fixture(scope="module")
def optimum(ellipse):
    """The ellipse's optimum by the library's dense grid + zoom (independent of every method)."""
    return ground_truth.optimum(ellipse).reward


def optimize64(*args, **kw):
    with jax.enable_x64(True):
        return jm.optimize(*args, **kw)


@pytest.fixture(scope="module")
def five(ellipse):
    return optimize64("ppo", ellipse, seeds=SEEDS, budget=BUDGET, **CFG)


@pytest.fixture(scope="module")
def counted():
    """The method with its ``step`` wrapped to record each trace (one per compile of the driver),
    and the record."""
    method, traces = jm.get_method("ppo", **CFG), []

    def step(state, key, prob):
        traces.append(prob)
        return method.step(state, key, prob)

    return method._replace(step=step), traces


@pytest.fixture(scope="module")
def singles(ellipse, counted):
    return [optimize64(counted[0], ellipse, seeds=(s,), budget=BUDGET) for s in SEEDS]


def row(res, i):
    """Row ``i`` of every array of ``res``, indexed on the host (NumPy: no program per shape)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[i], res)


# The exported-policy functions, jit-compiled once per input shape (eagerly, each of their ops
# would compile on its own); the config is static (its activation picks the network).
policy_action = jax.jit(ppo.policy_action, static_argnums=2)
value = jax.jit(ppo.value, static_argnums=2)
#: The contexts of some tasks, stacked: one program per task structure (eagerly, the context's
#: one-hot, concatenations and the stack would each compile on their own); read on the host.
contexts = jax.jit(lambda *tasks: jnp.stack([task.context() for task in tasks]))


def assert_same_run(a, b):
    """Two float64 runs of the same computation: equal to 1e-10 everywhere except BEST's action.

    BEST is an argmax over thousands of samples, and near the optimum two samples can tie to
    1e-13 in reward (the rewards here agree to ~1e-13), so either may be picked: BEST's reward
    still agrees to 1e-10 and both actions are within 1e-5 of each other.
    """
    blank = dict(best_action=0.0, best_design=0.0)
    chex.assert_trees_all_close(dataclasses.replace(a, **blank), dataclasses.replace(b, **blank), atol=1e-10, rtol=0)
    np.testing.assert_allclose(a.best_action, b.best_action, atol=1e-5, rtol=0)
    np.testing.assert_allclose(a.best_design, b.best_design, atol=1e-5, rtol=0)


# ----------------------------------------------------------------------------------------------
# Quality.


def test_ellipse_within_2_percent_of_the_dense_grid(five, ellipse, optimum):
    assert five.n_evals == BUDGET and five.n_seeds == 5 and five.best_reward.dtype == jnp.float64
    # BEST's and GREEDY's actions re-evaluated by the problem itself in float64, in one call
    # (ground_truth.score: the problem's reward under x64, jitted; its (10, 3) program is also the
    # one that re-scores the defaults test's ten ellipse seeds below)
    r = ground_truth.score(ellipse, np.concatenate([five.best_action, five.greedy_action]))
    for rewards in (r[:5], r[5:]):
        rel_gap = (optimum - rewards) / optimum
        np.testing.assert_array_less(rel_gap, 0.02)
    np.testing.assert_allclose(r[5:], five.greedy_reward, atol=1e-12)
    # GREEDY is tanh of the policy mean: strictly inside the box
    assert np.all(np.abs(np.asarray(five.greedy_action)) < 1)


@pytest.fixture(scope="module")
def circle_runs():
    """The circle (phi space) and a constant-reward probe of the same structure (one compile):
    with eps -> pi/4 the phi space collapses onto phi = 45 deg, so every action earns
    sin(2 phi) = 1 to float32 rounding."""
    circle = jm.problems.paper("circle")
    probe = circle.replace(space=jm.PhiSpace(0.40, np.pi / 4 - 1e-6))
    res = jm.optimize("ppo", circle, seeds=(1, 2), budget=BUDGET, **CFG)
    res_probe = jm.optimize("ppo", probe, seeds=(1, 2), budget=BUDGET, **CFG)
    return res, probe, res_probe


def test_circle_greedy_within_1_degree_of_45(circle_runs):
    res, _, _ = circle_runs
    eps = 1e-3
    for actions in (res.greedy_action, res.best_action):
        phi = np.degrees(np.pi / 4 + (np.pi / 4 - eps) * np.asarray(actions)[:, 0])
        np.testing.assert_array_less(np.abs(phi - 45.0), 1.0)


def test_value_net_learns_the_mean_reward_of_a_constant_reward(circle_runs):
    _, probe, res = circle_runs
    r = np.asarray(res.rewards)
    np.testing.assert_allclose(r, 1.0, rtol=0, atol=1e-6)  # the probe really is constant
    ctx = np.asarray(contexts(probe.task))[0]
    for i in range(res.n_seeds):
        v = float(value(row(res.extras, i), ctx, None))  # widths read off the parameters
        assert v == pytest.approx(1.0, abs=0.02)  # from V = 0 at initialisation


# ----------------------------------------------------------------------------------------------
# Determinism and batching.


def test_vmapped_seeds_equal_sequential_runs(five, singles):
    for i, one in enumerate(singles):
        assert_same_run(row(five, i), row(one, 0))


def test_same_key_identical_and_other_keys_differ(ellipse, counted, singles):
    again = optimize64(counted[0], ellipse, seeds=(SEEDS[0],), budget=BUDGET)
    chex.assert_trees_all_equal(again, singles[0])
    assert not np.array_equal(np.asarray(singles[0].rewards), np.asarray(singles[1].rewards))


def test_training_compiles_once(ellipse, counted, singles):
    method, traces = counted
    before = len(traces)  # after the five single-seed runs
    optimize64(method, ellipse, seeds=(6,), budget=BUDGET)
    other_task = ellipse.replace(task=jm.Ellipse(0.35, 0.20))  # same structure: traced data
    optimize64(method, other_task, seeds=(7,), budget=BUDGET)
    assert before >= 1 and len(traces) == before


def test_a_sweep_row_is_the_run_with_that_rows_values(ellipse, singles):
    """``core.sweep`` vmaps a config over numeric fields: a row is the single run with that row's
    values, and rows differ. (At lr 1e-3 float64 rounding grows ~10x per update for the first updates and
    two runs of the same computation agree only to ~1e-7; at 1e-4 and 3e-4 they agree to ~1e-13.)
    The second row holds the tests' config (the paper's), so its single run is ``singles[0]``
    (compiled once for the tests above) rather than a run of its own."""
    assert (CFG["lr"], CFG["clip_eps"]) == (3e-4, 0.2)
    with jax.enable_x64(True):
        fixed = {k: v for k, v in CFG.items() if k not in ("lr", "clip_eps")}  # the swept ones
        sw = core.sweep("ppo", ellipse, seeds=(SEEDS[0],), budget=BUDGET, overrides=fixed, lr=[1e-4, 3e-4],
                        clip_eps=[0.3, 0.2])
    chex.assert_shape(sw.best_reward, (2, 1))
    assert_same_run(row(sw, 1), singles[0])
    assert not np.allclose(np.asarray(sw.rewards)[0], np.asarray(sw.rewards)[1])


# ----------------------------------------------------------------------------------------------
# The exported policy.


def test_extras_give_the_greedy_policy_for_any_context(five, ellipse):
    cfg = ppo.PPOConfig(**CFG)
    greedy = np.asarray(five.greedy_action)
    with jax.enable_x64(True):
        batch = np.asarray(contexts(ellipse.task, jm.Ellipse(0.3, 0.2)))  # the ellipse's context, another's
        for i in range(five.n_seeds):
            a = policy_action(row(five.extras, i), batch[0], cfg)
            np.testing.assert_allclose(a, greedy[i], atol=1e-12)
        # with the seed axis, and without the config (widths are read off the parameters)
        both = policy_action(five.extras, batch, None)
        chex.assert_shape(both, (5, 2, 3))
        np.testing.assert_allclose(np.asarray(both)[:, 0], greedy, atol=1e-12)
    # a single task: the context is fed as it is (no standardisation over a one-task "pool")
    np.testing.assert_array_equal(five.extras["obs_shift"], 0.0)
    np.testing.assert_array_equal(five.extras["obs_scale"], 1.0)


# ----------------------------------------------------------------------------------------------
# Configuration.


def test_the_paper_preset_follows_table_5_and_the_defaults_keep_its_budget():
    c = ppo.PPOConfig(**presets.get("ppo", "paper"))
    assert (c.episodes, c.minibatch_size, c.lr, c.clip_eps) == (5000, 128, 3e-4, 0.2)
    for m in (jm.get_method("ppo"), jm.get_method("ppo", preset="paper")):
        assert m.default_budget == 5000 and m.evals_per_step == m.config.rollout
        assert core.n_steps_for_budget(m, None) * m.config.rollout == 4992


@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(rollout=200), ValueError, r"rollout must be a multiple of minibatch_size=32, got 200"),
        (dict(epochs=0), ValueError, r"epochs must be >= 1, got 0"),
        (dict(minibatch_size=12.5), TypeError, r"minibatch_size must be an integer, got 12.5"),
        (dict(widths=(32, 0)), ValueError, r"widths must hold positive integers, got \(32, 0\)"),
        (dict(widths=64), TypeError, r"widths must be a sequence of positive integers, got 64"),
        (dict(activation="gelu"), ValueError, r"unknown activation 'gelu'; accepted: 'relu', 'tanh', 'elu'"),
        (dict(lr=0.0), ValueError, r"lr must be > 0.0, got 0.0"),
        (dict(lr="fast"), TypeError, r"lr must be a real number, got 'fast'"),
        (dict(clip_eps=float("nan")), ValueError, r"clip_eps must be finite, got nan"),
        (dict(ent_coef=-1.0), ValueError, r"ent_coef must be >= 0.0, got -1.0"),
        (dict(log_std_init=float("inf")), ValueError, r"log_std_init must be finite, got inf"),
        (dict(max_grad_norm=0.0), ValueError, r"max_grad_norm must be > 0.0, got 0.0"),
        (dict(max_grad_norm=float("nan")), ValueError, r"max_grad_norm must be a number, got nan"),
        (dict(normalize_obs=1), TypeError, r"normalize_obs must be a bool, got 1"),
    ],
)
def test_config_errors_name_the_field_and_value(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        ppo.PPOConfig(**kw)
    with pytest.raises(exc, match=msg):  # replace validates like the constructor
        ppo.PPOConfig().replace(**kw)


@pytest.mark.parametrize("field", ["gamma", "gae_lambda", "progress_every"])
def test_fields_without_effect_are_not_fields(field):
    # every episode is terminal: no discount, nothing for GAE to propagate; progress is the driver's
    with pytest.raises(TypeError, match=rf"unknown override\(s\) \['{field}'\]"):
        jm.get_method("ppo", **{field: 0.5})


def test_config_leaves_are_its_numeric_fields():
    c = ppo.PPOConfig(widths=[16, 16])
    assert c.widths == (16, 16) and hash(c) == hash(ppo.PPOConfig(widths=(16, 16)))
    leaves, treedef = jax.tree_util.tree_flatten_with_path(c)
    names = tuple(jax.tree_util.keystr(p)[1:] for p, _ in leaves)
    assert names == ("lr", "clip_eps", "ent_coef", "vf_coef", "max_grad_norm", "log_std_init", "adam_eps")
    doubled = jax.tree_util.tree_unflatten(treedef, [2 * x for _, x in leaves])
    assert doubled.lr == 2 * c.lr and doubled.widths == (16, 16)
    assert jax.tree_util.tree_unflatten(treedef, [object()] * len(leaves)).widths == (16, 16)
    # the method is traceable in every leaf (what a sweep over any of them needs)
    ellipse = jm.problems.paper("ellipse")

    def rewards(values):
        method = ppo.build(jax.tree_util.tree_unflatten(treedef, values))
        return core.solve(method, ellipse, jax.random.PRNGKey(0), 2)["rewards"]

    assert jax.eval_shape(rewards, [jnp.float32(x) for _, x in leaves]).shape == (2 * c.rollout,)


def test_presets():
    assert presets.names("ppo") == ("paper", "sb3")
    # Table 5, with the rollout and initial spread the reproduction was run with
    assert ppo.PPOConfig(**presets.get("ppo", "paper")) == ppo.PPOConfig(
        episodes=5000, rollout=128, minibatch_size=128, lr=3e-4, clip_eps=0.2, log_std_init=-3.0
    )
    assert ppo.PPOConfig() != ppo.PPOConfig(**presets.get("ppo", "paper"))
    sb3 = ppo.PPOConfig(**presets.get("ppo", "sb3"))
    assert (sb3.rollout, sb3.minibatch_size, sb3.epochs) == (2048, 64, 10)
    assert (sb3.max_grad_norm, sb3.log_std_init, sb3.normalize_obs) == (0.5, 0.0, False)


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_the_defaults_put_every_seeds_greedy_within_1e4_of_the_optimum(name):
    """With the defaults, after the paper's 5,000 episodes the final policy's own answer, not
    only the best design sampled, is within 1e-4 of the dense-grid optimum for each of 10 seeds
    (float64 re-scoring of the returned actions)."""
    prob = jm.problems.paper(name)
    res = jm.optimize("ppo", prob, seeds=tuple(range(10)))
    assert res.n_evals <= 5000
    gap = ground_truth.optimum(prob, x64=True).reward - ground_truth.score(prob, res.greedy_action)
    print(f"{name}: GREEDY gaps {np.array2string(gap, precision=2)}")
    assert np.all(gap <= 1e-4) and np.all(gap >= -1e-7)
