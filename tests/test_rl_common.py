"""Facts true of both off-policy agents (SAC and DDPG) on the morphology bandit.

CI-sized: (32, 32) networks and short budgets. Compiling is most of the cost (each distinct config /
seed count / problem structure / budget compiles once, 5-10 s on this CPU), so every training run
is made once per session (``functools.cache``) and read by every test that needs it.

Float32 training amplifies rounding: a seed trained in a batch of five and alone (XLA's batched
matmuls round differently) agree to ~1e-6 for the first couple of hundred updates and then drift
apart chaotically, as any two RL runs with perturbed arithmetic do. "vmapped equals sequential" is
therefore checked on the first ``PREFIX`` episodes of the five-seed run against short single-seed
runs (the driver's per-step keys do not depend on the run length, so the prefixes are the same
computation).

The single-seed circle runs double as the one-row (``dedupe_obs``, the default) side of the
every-row comparison, so that comparison compiles one program per agent, not two. The checks of
networks and draws run each as one jit-compiled program, on NumPy inputs (eager op-by-op dispatch
and ``jax.random`` draws would compile dozens of tiny programs), and those of the checks' own
programs that need not match a library program bit for bit compile without LLVM's optimisations
(``QUICK``).
"""

from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import _random, ground_truth, presets
from jaxmorph.methods import bandit, core, ddpg, nets, offpolicy, sac

AGENTS = ("sac", "ddpg")
MODULES = {"sac": sac, "ddpg": ddpg}
CONFIGS = {"sac": sac.SACConfig, "ddpg": ddpg.DDPGConfig}
#: The pytree leaves of each config (every other field is static).
NUMERIC = {"sac": ("lr", "alpha", "target_entropy"), "ddpg": ("lr", "noise_std")}
#: The CI-sized runs: the paper's settings (``preset="paper"``: raw rewards, GREEDY from the last
#: parameters, SAC's fixed alpha 0.2, DDPG's noise 0.1) with (32, 32) networks. The defaults have
#: their own tests at the end of this file.
SMALL = {agent: tuple(presets.get(agent, "paper").items()) + (("widths", (32, 32)),) for agent in AGENTS}
SEEDS = (1, 2, 3, 4, 5)
#: Circle runs (the 1-degree test). DDPG's GREEDY is the argmax of its critic: a ReLU critic is
#: piecewise linear and, at (32, 32), places the flat top of sin(2 phi) only to 1-2 degrees, while
#: a tanh critic is smooth and places it to ~0.1-0.3 degree; SAC needs no such help. SAC tunes its
#: entropy coefficient here (from the paper's 0.2): the circle's single-seed runs are also the
#: one-row side of ``test_dedupe_obs_is_the_every_row_update``, which needs every loss SAC has
#: (the fixed-alpha SAC is the ellipse runs').
CIRCLE_KW = {"sac": SMALL["sac"] + (("auto_alpha", True),), "ddpg": SMALL["ddpg"] + (("activation", "tanh"),)}
CIRCLE_BUDGET = {"sac": 1500, "ddpg": 2500}
#: Ellipse runs (BEST within 2% of the dense-grid optimum), with the default activation. SAC with
#: the paper's lr (3e-4) drives its samples to the optimum only with (64, 64) networks and most of
#: the paper's 5,000 episodes; at (32, 32) it stays near the wide-annulus design its entropy bonus
#: prefers and BEST is left to the luck of exploration, so CI uses lr 1e-3.
ELLIPSE_KW = {"sac": SMALL["sac"] + (("lr", 1e-3),), "ddpg": SMALL["ddpg"]}
ELLIPSE_BUDGET = {"sac": 2000, "ddpg": 1500}
#: The task-pool runs (SAC tunes its entropy coefficient there too; with alpha starting at the
#: paper's 0.2 its policy stays wide and reads the context more slowly than DDPG's).
POOL_KW = {"sac": SMALL["sac"] + (("auto_alpha", True),), "ddpg": SMALL["ddpg"]}
POOL_BUDGET = {"sac": 1500, "ddpg": 1000}
#: Episodes of the single-seed circle runs compared with the five-seed ones (256 random, 144 updates).
PREFIX = 400


def problem(name: str):
    if name == "pool":  # two ellipses of very different sizes: their optimal designs differ ~2x
        return jm.problems.paper("ellipse").replace(
            task=jm.Ellipse(jnp.array([0.40, 0.20]), jnp.array([0.25, 0.12])), name="pool"
        )
    return jm.problems.paper(name)


# ----------------------------------------------------------------------------------------------
# The shared runs: each computed once per session.


@functools.cache
def run(agent: str, name: str, seeds: tuple, budget: int, kw: tuple) -> core.Result:
    return jm.optimize(agent, problem(name), seeds=seeds, budget=budget, **dict(kw))


@functools.cache
def optimum(name: str) -> float:
    """The dense-grid + zoom optimum (independent of every method)."""
    return ground_truth.optimum(problem(name)).reward


def circle(agent):
    return run(agent, "circle", SEEDS, CIRCLE_BUDGET[agent], CIRCLE_KW[agent])


def ellipse(agent):
    return run(agent, "ellipse", SEEDS, ELLIPSE_BUDGET[agent], ELLIPSE_KW[agent])


@functools.cache
def counted(agent):
    """The circle runs' method with its ``step`` wrapped to record each trace (one per compile of
    the driver), and the record."""
    method, traces = jm.get_method(agent, **dict(CIRCLE_KW[agent])), []

    def step(state, key, prob):
        traces.append(prob)
        return method.step(state, key, prob)

    return method._replace(step=step), traces


@functools.cache
def singles(agent):
    """One single-seed run of ``PREFIX`` episodes per seed (one compile, reused)."""
    return [jm.optimize(counted(agent)[0], problem("circle"), seeds=(s,), budget=PREFIX) for s in SEEDS]


#: XLA options for this module's own small programs (the checks' arithmetic, not the agents'
#: training, which the library compiles): LLVM's optimisations off. They run for milliseconds, and
#: LLVM is half of their compile time; their values differ from an optimised build's only in
#: rounding, which every comparison of them allows for.
QUICK = {"xla_backend_optimization_level": 0}
quick_jit = functools.partial(jax.jit, compiler_options=QUICK)

#: A problem's reward at some actions, under jit (the problem is an argument: one compile per problem
#: structure and action shape, shared by the tests, instead of op-by-op dispatch of the reward).
reward = quick_jit(lambda prob, actions: prob(actions))


def numpy_tree(tree):
    """``tree`` with NumPy leaves (slicing and comparing them then compiles nothing)."""
    return jax.tree_util.tree_map(np.asarray, tree)


def true_phi(space, actions):
    """The circle's angle phi (radians) of ``actions``, in closed form: pi/4 + (pi/4 - eps) a_0."""
    return np.pi / 4 + (np.pi / 4 - float(space.eps)) * np.asarray(actions)[..., 0]


def true_circle_reward(space, actions):
    """The circle's reward in closed form: w_bar / (R^2 / 2) = sin(2 phi) (paper, Section 5.1)."""
    return np.sin(2 * true_phi(space, actions))


# ----------------------------------------------------------------------------------------------
# Quality against independent references.


@pytest.mark.parametrize("agent", AGENTS)
def test_circle_greedy_within_1_degree_of_45(agent):
    res = circle(agent)
    phi = np.degrees(true_phi(problem("circle").space, res.greedy_action))
    print(f"{agent} circle GREEDY phi (deg): {np.round(phi, 3)}")
    np.testing.assert_array_less(np.abs(phi - 45.0), 1.0)
    # the reward recorded for GREEDY is the closed form at its action
    closed_form = true_circle_reward(problem("circle").space, res.greedy_action)
    np.testing.assert_allclose(res.greedy_reward, closed_form, atol=2e-6)


@pytest.mark.parametrize("agent", AGENTS)
def test_ellipse_best_within_2_percent_of_the_dense_grid(agent):
    res = ellipse(agent)
    opt = optimum("ellipse")
    best, greedy = res.gap(opt) / opt, res.gap(opt, "greedy") / opt
    print(f"{agent} ellipse relative gaps: BEST {np.round(best, 5)}  GREEDY {np.round(greedy, 4)}")
    np.testing.assert_array_less(best, 0.02)
    assert np.all(best >= -1e-6)  # nothing beats the optimum (up to float32 rounding)
    # BEST and GREEDY rewards are the problem's reward at their actions, re-evaluated
    ell = problem("ellipse")
    np.testing.assert_allclose(reward(ell, res.best_action), res.best_reward, atol=1e-6)
    np.testing.assert_allclose(reward(ell, res.greedy_action), res.greedy_reward, atol=1e-6)
    # the training curve: one reward per episode, BEST is its maximum, the curve its running max
    r = np.asarray(res.rewards)
    assert r.shape == (5, ELLIPSE_BUDGET[agent]) and res.n_evals == ELLIPSE_BUDGET[agent]
    np.testing.assert_array_equal(np.asarray(res.best_reward), r.max(axis=1))
    np.testing.assert_array_equal(np.asarray(res.curve), np.maximum.accumulate(r, axis=1))


@pytest.mark.parametrize("agent", AGENTS)
def test_critic_matches_the_true_reward_at_the_sampled_actions(agent):
    """After training on the circle, Q(s, a) ~ sin(2 phi(a)) where the agent samples actions."""
    res = circle(agent)
    cfg = CONFIGS[agent](**dict(CIRCLE_KW[agent]))
    act = bandit.ACTIVATIONS[cfg.activation]
    task, space = problem("circle").task, problem("circle").space
    eps = np.random.default_rng(100).standard_normal((res.n_seeds, 1024, 1)).astype(np.float32)
    uniform = np.linspace(-1, 1, 1024, dtype=np.float32)[:, None]

    # every seed's sampled actions and its critic there and on the uniform grid (one compile; the
    # task's context is computed in it too)
    @quick_jit
    @functools.partial(jax.vmap, in_axes=(0, 0, None))
    def critic_at(params, eps_i, task):
        obs = task.context()
        if agent == "sac":  # the final stochastic policy's actions: tanh(mean + std * noise)
            mean, log_std = jm.methods.nets.GaussianActor(cfg.widths, 1, act).apply(params["actor"], obs)
            a = jnp.tanh(mean + jnp.exp(log_std) * eps_i)
            q = lambda a: jnp.min(jm.methods.nets.DoubleCritic(cfg.widths, act).apply(  # noqa: E731
                params["critic"], jnp.broadcast_to(obs, (1024, 7)), a), axis=0)
        else:  # the final deterministic action plus the exploration noise
            a = jnp.clip(ddpg.policy_action(params, obs, cfg) + cfg.noise_std * eps_i, -1, 1)
            q = lambda a: jm.methods.nets.Critic(cfg.widths, act).apply(  # noqa: E731
                params["critic"], jnp.broadcast_to(obs, (1024, 7)), a)
        return a, q(a), q(uniform)

    actions, q_actions, q_uniforms = (np.asarray(x) for x in critic_at(res.extras, eps, task))
    for i, (a, q_a, q_uniform) in enumerate(zip(actions, q_actions, q_uniforms)):
        # where the agent acts, the critic is the reward to < 1% (the reward spans [0, 1])
        err = np.abs(q_a - true_circle_reward(space, a))
        q95 = np.quantile(err, 0.95)
        assert err.mean() < 0.01 and q95 < 0.03, (agent, i, err.mean(), q95)
        # and across the whole box (seen in the random warm-up) it still has the reward's shape
        err = np.abs(q_uniform - true_circle_reward(space, uniform))
        assert err.mean() < 0.1, (agent, i, err.mean())


# ----------------------------------------------------------------------------------------------
# Determinism, batching, compile-once.


@pytest.mark.parametrize("agent", AGENTS)
def test_greedy_is_the_policys_deterministic_action(agent):
    """SAC: tanh of the Gaussian's mean; DDPG: the actor's output (no noise); and policy_action
    gives the same from the exported parameters."""
    res = ellipse(agent)

    # the actor's output and policy_action, each on one seed's slice (vmap), in one compile (the
    # task's context computed in it too)
    @quick_jit
    @functools.partial(jax.vmap, in_axes=(0, None))
    def outputs(params, task):
        ctx = task.context()
        if agent == "sac":
            out = nets.GaussianActor((32, 32), 3).apply(params, ctx)[0]  # the Gaussian's mean
        else:
            out = nets.DeterministicActor((32, 32), 3).apply(params, ctx)
        return out, MODULES[agent].policy_action(params, ctx)

    out, policy = (np.asarray(x) for x in outputs(res.extras["actor"], problem("ellipse").task))
    expected = np.tanh(out) if agent == "sac" else out
    greedy = np.asarray(res.greedy_action)
    for i in range(res.n_seeds):
        np.testing.assert_allclose(greedy[i], expected[i], atol=1e-6)
        np.testing.assert_allclose(policy[i], greedy[i], atol=1e-6)
    assert np.all(np.abs(greedy) < 1)


@pytest.mark.parametrize("agent", AGENTS)
def test_exported_critics(agent):
    """SAC exports two independent critics (clipped double-Q) and its fixed alpha; DDPG one critic."""
    res = ellipse(agent)
    if agent == "sac":
        k = np.asarray(res.extras["critic"]["params"]["VmapCritic_0"]["MLP_0"]["Dense_0"]["kernel"])
        assert k.shape == (5, 2, 7 + 3, 32) and not np.allclose(k[:, 0], k[:, 1])
        np.testing.assert_array_equal(np.asarray(res.extras["alpha"]), np.float32(0.2))
    else:
        k = np.asarray(res.extras["critic"]["params"]["MLP_0"]["Dense_0"]["kernel"])
        assert k.shape == (5, 7 + 3, 32)


# ----------------------------------------------------------------------------------------------
# Determinism, batching, compile-once, sweeps.


@pytest.mark.parametrize("agent", AGENTS)
def test_vmapped_seeds_equal_sequential_runs(agent):
    five = circle(agent)
    for i, one in enumerate(singles(agent)):
        # random warm-up and the first 144 updates: equal up to float32 rounding
        np.testing.assert_allclose(
            np.asarray(five.rewards)[i, :PREFIX], np.asarray(one.rewards)[0], atol=1e-5, rtol=0
        )


@pytest.mark.parametrize("agent", AGENTS)
def test_same_key_identical_and_other_keys_differ(agent):
    first = singles(agent)[0]
    again = jm.optimize(counted(agent)[0], problem("circle"), seeds=(SEEDS[0],), budget=PREFIX)
    chex.assert_trees_all_equal(again, first)
    assert not np.array_equal(np.asarray(first.rewards), np.asarray(singles(agent)[1].rewards))


@pytest.mark.parametrize("agent", AGENTS)
def test_training_compiles_once(agent):
    method, traces = counted(agent)
    singles(agent)  # five calls with new keys
    before = len(traces)
    jm.optimize(method, problem("circle"), seeds=(11,), budget=PREFIX)
    other = problem("circle").replace(task=jm.Circle(0.35), space=jm.PhiSpace(0.35))  # traced data
    jm.optimize(method, other, seeds=(12,), budget=PREFIX)
    assert before >= 1 and len(traces) == before


@pytest.mark.parametrize("agent", AGENTS)
def test_a_sweep_row_is_the_run_with_that_rows_values(agent):
    """``core.sweep`` vmaps a config over numeric fields: a row is the single run with that row's
    values (to float32 rounding: see the module docstring), and rows differ."""
    lr = CONFIGS[agent](**dict(CIRCLE_KW[agent])).lr
    field, default, other = {"sac": ("alpha", 0.2, 0.05), "ddpg": ("noise_std", 0.1, 0.3)}[agent]
    circ = problem("circle")
    fixed = {k: v for k, v in CIRCLE_KW[agent] if k not in ("lr", field)}  # the swept ones
    sw = core.sweep(agent, circ, seeds=(SEEDS[0],), budget=PREFIX, overrides=fixed,
                    lr=[lr / 3, lr], **{field: [other, default]})
    chex.assert_shape(sw.best_reward, (2, 1))
    chex.assert_shape(sw.rewards, (2, 1, PREFIX))
    # the second row is the single run with its values, the circle runs' (to float32 rounding)
    alone = singles(agent)[0]  # that run, compiled once for the tests above
    np.testing.assert_allclose(np.asarray(sw.rewards)[1], np.asarray(alone.rewards), atol=1e-5, rtol=0)
    np.testing.assert_allclose(np.asarray(sw.greedy_action)[1], np.asarray(alone.greedy_action), atol=1e-4)
    # the second row trains differently (the random warm-up before learning starts is the same)
    r = np.asarray(sw.rewards)[:, 0]
    np.testing.assert_allclose(r[0, :256], r[1, :256], atol=1e-6)
    assert np.abs(r[0, 300:] - r[1, 300:]).max() > 1e-2


# ----------------------------------------------------------------------------------------------
# Contextual mode: a pool of tasks, one policy.


def test_pool_episodes_observe_and_score_their_own_task():
    pool = problem("pool")
    rng = np.random.default_rng(1)
    a = rng.uniform(-1, 1, (64, 3)).astype(np.float32)
    bits = rng.integers(0, 2**32, (64,), dtype=np.uint32)
    ones = [jm.problems.paper("ellipse").replace(task=task)  # built independently
            for task in (jm.Ellipse(0.40, 0.25), jm.Ellipse(0.20, 0.12))]

    @quick_jit  # the pool's episodes, and each task's own problem at every action (one compile)
    def episodes(pool, ones, bits, a):
        idx, obs = bandit.observe(bits, pool)
        return idx, obs, bandit.episode_rewards(pool, idx, a), [(p.task.context(), p(a)) for p in ones]

    idx, obs, r, per_task = jax.tree_util.tree_map(np.asarray, episodes(pool, ones, bits, a))
    assert set(idx.tolist()) == {0, 1}
    for k, (context, r_k) in enumerate(per_task):
        np.testing.assert_allclose(obs[idx == k], np.broadcast_to(context, (int((idx == k).sum()), 7)))
        np.testing.assert_allclose(r[idx == k], r_k[idx == k], atol=1e-6)


@pytest.mark.parametrize("agent", AGENTS)
def test_one_policy_for_a_pool_gives_each_task_its_own_design(agent):
    res = run(agent, "pool", (1,), POOL_BUDGET[agent], POOL_KW[agent])
    pool = problem("pool")

    @quick_jit  # the policy's actions for the pool's tasks and what the checks below read of them
    def read(pool, actor):
        act = MODULES[agent].policy_action(actor, pool.task.context())  # (seeds, tasks, 3)
        tasks = [pool.replace(task=jm.Ellipse(pool.task.a[i], pool.task.b[i])) for i in range(2)]
        return act, pool.design(act[0]), pool(act[0]), pool(act[0, ::-1]), [p(act[0, i]) for i, p in enumerate(tasks)]

    act, design, own, swapped, single_rewards = jax.tree_util.tree_map(np.asarray, read(pool, res.extras["actor"]))
    chex.assert_shape(act, (1, 2, 3))
    print(f"{agent} pool: designs {np.round(design, 3).tolist()}, rewards own {own}, swapped {swapped}")
    # the policy reads the context: the small ellipse gets the smaller arm (reach L1 + L2) ...
    assert design[1, :2].sum() < design[0, :2].sum(), design
    # ... and each task's own design, scored on that task, beats the other task's design
    assert own[1] > swapped[1] and (agent == "sac" or own[0] > swapped[0]), (own, swapped)
    # GREEDY is the policy's design for every task of the pool, each scored on its own task
    chex.assert_shape(res.greedy_action, (1, 2, 3))
    np.testing.assert_allclose(act, res.greedy_action, atol=1e-6)
    for i in range(2):  # each task as a problem of its own, at the policy's design for it
        np.testing.assert_allclose(np.asarray(res.greedy_reward)[0, i], single_rewards[i], atol=1e-6)
    if agent == "sac":  # the policy starts wider than the target entropy -3: alpha falls from 0.2
        assert np.all(np.asarray(res.extras["alpha"]) < 0.2)


# ----------------------------------------------------------------------------------------------
# The interface.


@pytest.mark.parametrize("agent", AGENTS)
def test_registered_with_the_paper_budget(agent):
    m = jm.get_method(agent)
    assert agent in jm.available() and m.default_budget == 5000 and m.evals_per_step == 1
    assert core.n_steps_for_budget(m, None) == 5000


@pytest.mark.parametrize("agent", AGENTS)
def test_config_leaves_are_its_numeric_fields(agent):
    cls = CONFIGS[agent]
    c = cls(widths=[16, 16], **({"target_entropy": -2.0} if agent == "sac" else {}))
    assert c.widths == (16, 16) and hash(c) == hash(c.replace(widths=(16, 16)))
    leaves, treedef = jax.tree_util.tree_flatten_with_path(c)
    assert tuple(jax.tree_util.keystr(p)[1:] for p, _ in leaves) == NUMERIC[agent]
    doubled = jax.tree_util.tree_unflatten(treedef, [2 * x for _, x in leaves])
    assert doubled.lr == 2 * c.lr and doubled.widths == (16, 16) and doubled.batch_size == c.batch_size
    # JAX rebuilds configs with placeholders: they pass the constructor's checks
    assert jax.tree_util.tree_unflatten(treedef, [object()] * len(leaves)).widths == (16, 16)
    # ... and the method is traceable in every leaf (what a sweep over any of them needs)
    circ = problem("circle")

    def first_rewards(values):
        method = MODULES[agent].build(jax.tree_util.tree_unflatten(treedef, values))
        return core.solve(method, circ, jax.random.PRNGKey(0), 2)["rewards"]

    out = jax.eval_shape(first_rewards, [jnp.float32(x) for _, x in leaves])
    assert out.shape == (2,)


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(batch_size=0), ValueError, r"batch_size must be >= 1, got 0"),
        (dict(buffer_size=12.5), TypeError, r"buffer_size must be an integer, got 12.5"),
        (dict(learning_starts=-1), ValueError, r"learning_starts must be >= 0, got -1"),
        (dict(widths=(32, 0)), ValueError, r"widths must hold positive integers, got \(32, 0\)"),
        (dict(widths=64), TypeError, r"widths must be a sequence of positive integers, got 64"),
        (dict(lr=0.0), ValueError, r"lr must be > 0.0, got 0.0"),
        (dict(lr="fast"), TypeError, r"lr must be a real number, got 'fast'"),
        (dict(lr=True), TypeError, r"lr must be a real number, got True"),
        (dict(lr=float("nan")), ValueError, r"lr must be finite, got nan"),
        (dict(updates_per_step=0), ValueError, r"updates_per_step must be >= 1, got 0"),
        (dict(activation="gelu"), ValueError, r"unknown activation 'gelu'; accepted: 'relu', 'tanh', 'elu'"),
        (dict(gamma=0.99), TypeError, r"unknown override\(s\) \['gamma'\]"),  # no effect: not a field
        (dict(tau=0.005), TypeError, r"unknown override\(s\) \['tau'\]"),
    ],
)
def test_config_errors_name_the_field_and_value(agent, kw, exc, msg):
    with pytest.raises(exc, match=msg):
        jm.get_method(agent, **kw)


@pytest.mark.parametrize("agent", AGENTS)
def test_replace_validates_like_the_constructor(agent):
    with pytest.raises(ValueError, match=r"lr must be > 0.0, got -0.1"):
        CONFIGS[agent]().replace(lr=-0.1)


@pytest.mark.parametrize("agent", AGENTS)
def test_presets(agent):
    assert presets.names(agent) == ("paper", "sb3")
    cls = CONFIGS[agent]
    # the paper's Table 5, and the choices its reproduction was run with where the paper is silent
    paper = cls(**presets.get(agent, "paper"))
    table5 = {"sac": dict(lr=3e-4, alpha=0.2, auto_alpha=False, log_std_min=-20.0),
              "ddpg": dict(lr=1e-3, noise_std=0.1)}[agent]
    common = dict(episodes=5000, batch_size=256, buffer_size=100_000, widths=(64, 64), activation="relu",
                  learning_starts=256, episodes_per_step=1, updates_per_step=1, dedupe_obs=True,
                  standardize_rewards=False, greedy_average=0)
    assert paper == cls(**common, **table5)
    assert cls() != paper
    sb3 = cls(**presets.get(agent, "sb3"))
    assert sb3.buffer_size == 1_000_000 and sb3.learning_starts == 100 and sb3.batch_size == 256
    assert not sb3.standardize_rewards and sb3.greedy_average == 0
    with pytest.raises(ValueError, match=r"unknown preset 'fast' for"):
        presets.get(agent, "fast")


def test_init_has_the_distributions_of_the_modules_own_initialisers():
    """One-draw init (compile time) vs Flax's per-parameter init: same structure, same laws."""
    obs, act = np.zeros((1, 7), np.float32), np.zeros((1, 3), np.float32)  # host arrays: no program
    net = jm.methods.nets.Critic((16,))  # a hidden (LeCun-normal) and a final (uniform) layer
    pair = jm.methods.nets.DoubleCritic((16,))
    keys = np.random.default_rng(0).integers(0, 2**32, (256, 2), dtype=np.uint32)  # 256 threefry keys

    @quick_jit  # every draw below in one compile
    def draws(keys):
        ours = jax.vmap(lambda k: bandit.init_mlp_params(k, (net, (obs, act)))[0])(keys)
        flax = jax.vmap(lambda k: net.init(k, obs, act))(keys)
        # an ensemble (the stacked critics) and a second module, from one draw
        return ours, flax, bandit.init_mlp_params(keys[0], (pair, (obs, act)), (pair, (obs, act)))

    ours, flax, (pair_ours, again) = numpy_tree(draws(keys))
    assert jax.tree_util.tree_structure(ours) == jax.tree_util.tree_structure(flax)
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(ours), jax.tree_util.tree_leaves(flax)):
        x, y = x.ravel(), y.ravel()
        assert x.shape == y.shape, path
        if "bias" in jax.tree_util.keystr(path):
            np.testing.assert_array_equal(x, 0.0)
            continue
        # same support and the same first two moments (to sampling error; >= 4,096 draws)
        assert abs(x.std() / y.std() - 1) < 0.05 and abs(x.mean()) < 0.1 * y.std(), path
        np.testing.assert_allclose(np.abs(x).max(), np.abs(y).max(), rtol=0.03)
    # an ensemble (the stacked critics): Flax's structure, and its members start different
    flax_shapes = jax.eval_shape(pair.init, keys[0], obs, act)
    assert jax.tree_util.tree_structure(pair_ours) == jax.tree_util.tree_structure(flax_shapes)
    k = pair_ours["params"]["VmapCritic_0"]["MLP_0"]["Dense_0"]["kernel"]
    assert k.shape == (2, 10, 16) and not np.allclose(k[0], k[1])
    # several modules from one draw: independent parameters
    assert not np.allclose(k, again["params"]["VmapCritic_0"]["MLP_0"]["Dense_0"]["kernel"])


@pytest.mark.parametrize("agent", AGENTS)
def test_dedupe_obs_is_the_every_row_update(agent):
    """On a single task every minibatch row holds the one context, so evaluating the actor on one
    row (``dedupe_obs``, the default) is the every-row update SB3 computes, to float32 rounding (a
    task pool keeps every row: ``test_policy_rows``). The one-row runs are the single-seed circle
    runs (``singles``: 256 random episodes, then 144 updates on minibatches of 256), SAC's with its
    learned temperature: every loss SAC has (actor, critics, temperature) meets the one-row path."""
    circ, keys = problem("circle"), core.keys_from_seeds(SEEDS[:1])
    r1 = singles(agent)[0]  # the one-row run
    one_row = counted(agent)[0]

    def compiled(method, **options):
        """The driver's program for ``method`` (the one ``jm.optimize`` runs; for the one-row run,
        the single runs' program, already compiled), built with XLA ``options``, and its FLOP count."""
        lowered = core._solve_jit_for(method).lower(method, PREFIX, circ, keys, progress=False)
        program = lowered.compile(compiler_options=options or None)
        ca = program.cost_analysis()
        return program, float((ca[0] if isinstance(ca, (list, tuple)) else ca)["flops"])

    # the every-row program with LLVM's optimisations off (``QUICK``: half the compile time; XLA's own
    # passes, and so the FLOP count, are unchanged, and the code it runs only rounds differently,
    # which the comparison below allows for anyway)
    (_, flops1), (program0, flops0) = compiled(one_row), compiled(
        jm.get_method(agent, dedupe_obs=False, **dict(CIRCLE_KW[agent])), **QUICK)
    r0 = program0(circ, keys)  # the every-row run
    # the one-row path is the one taken (fewer FLOPs: the actor's work no longer scales with batch)
    print(f"{agent} FLOPs one row {flops1:.3g} every row {flops0:.3g}")
    assert flops1 < 0.9 * flops0
    np.testing.assert_allclose(np.asarray(r1.rewards), np.asarray(r0["rewards"]), atol=1e-5, rtol=0)
    for net in ("actor", "critic"):
        chex.assert_trees_all_close(r1.extras[net], r0["extras"][net], atol=2e-6, rtol=1e-5)
    # ... and the updates did move the actor (the comparison is not of two untouched inits): the
    # parameters before any update, what solve's init draws from its key (solve's own split)
    init = quick_jit(lambda k: one_row.extras(one_row.init(_random.split(k)[0], circ)[0], circ)["actor"])
    untouched = init(np.asarray(keys)[0])
    moved = jax.tree_util.tree_map(lambda a, b: np.abs(a[0] - b).max(), numpy_tree(r1.extras["actor"]),
                                   numpy_tree(untouched))
    assert max(jax.tree_util.tree_leaves(moved)) > 1e-4


def test_policy_rows():
    """One row on a single task; every row (the same array) on a pool or with ``dedupe=False``."""
    obs = jnp.asarray(np.arange(12.0, dtype=np.float32).reshape(4, 3))  # made on the host: no program
    assert offpolicy.policy_rows(problem("ellipse"), obs).shape == (1, 3)
    assert offpolicy.policy_rows(problem("ellipse"), obs, dedupe=False) is obs
    assert offpolicy.policy_rows(problem("pool"), obs) is obs


def test_double_critic_is_each_critic_on_the_shared_inputs():
    """The ensemble (each member on its own copy of the inputs, behind an optimisation barrier)
    gives what each member's own Critic gives on the shared inputs: values and gradients (under
    jit), and each seed's values under vmap over a seed axis of parameters."""
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((32, 7)).astype(np.float32)
    act = rng.uniform(-1, 1, (32, 3)).astype(np.float32)
    pair = jm.methods.nets.DoubleCritic((16, 8))
    member = jm.methods.nets.Critic((16, 8))

    def member_params(p, i):
        return {"params": jax.tree_util.tree_map(lambda x: x[i], p["params"]["VmapCritic_0"])}

    def loss_pair(p, a):
        q = pair.apply(p, obs, a)
        return jnp.sum(jnp.min(q, axis=0) ** 2) + jnp.sum(q[1])

    def loss_members(p, a):
        q = jnp.stack([member.apply(member_params(p, i), obs, a) for i in range(2)])
        return jnp.sum(jnp.min(q, axis=0) ** 2) + jnp.sum(q[1])

    # parameters with the ensemble's structure, drawn on the host: kernels ~ N(0, 1 / fan_in) (the
    # members' differ), biases ~ N(0, 0.1^2)
    def draw(path, x):
        scale = 1 / np.sqrt(x.shape[-2]) if "kernel" in jax.tree_util.keystr(path) else 0.1
        return (scale * rng.standard_normal(x.shape)).astype(np.float32)

    key = jax.ShapeDtypeStruct((2,), jnp.uint32)  # a threefry key's shape (eval_shape runs nothing)
    params = jax.tree_util.tree_map_with_path(draw, jax.eval_shape(pair.init, key, obs, act))

    @quick_jit  # every value and gradient below in one compile
    def both(params, act):
        stacked = jax.tree_util.tree_map(lambda x: jnp.stack([x, 2 * x]), params)
        doubled = jax.tree_util.tree_map(lambda x: 2 * x, params)
        return dict(
            q=pair.apply(params, obs, act),
            members=[member.apply(member_params(params, i), obs, act) for i in range(2)],
            g_pair=jax.grad(loss_pair, argnums=(0, 1))(params, act),
            g_members=jax.grad(loss_members, argnums=(0, 1))(params, act),
            # vmapped over a seed axis of parameters: each seed's values
            q_seeds=jax.vmap(lambda p: pair.apply(p, obs, act))(stacked),
            q_doubled=pair.apply(doubled, obs, act),
        )

    out = numpy_tree(both(params, act))
    for i in range(2):
        np.testing.assert_allclose(out["q"][i], out["members"][i], rtol=1e-6, atol=1e-6)
    for x, y in zip(jax.tree_util.tree_leaves(out["g_pair"]), jax.tree_util.tree_leaves(out["g_members"])):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out["q_seeds"][0], out["q"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(out["q_seeds"][1], out["q_doubled"], rtol=1e-6, atol=1e-6)


def test_step_draws_are_jax_randoms_numbers():
    """A step's two draws are jax.random's split, normal and bits, under jit and vmap (the
    unrolled threefry itself: tests/test_random.py)."""
    def reference(key, shape, n):
        k_normal, k_bits = jax.random.split(key)
        return jax.random.normal(k_normal, shape, jnp.float32), jax.random.bits(k_bits, (n,), jnp.uint32)

    keys = np.random.default_rng(3).integers(0, 2**32, (5, 2), dtype=np.uint32)  # five threefry keys
    # compiled as the library's programs are (not ``quick_jit``): the numbers must agree bit for bit
    draws = jax.jit(jax.vmap(lambda k: bandit.step_draws(k, (4, 3), 9, jnp.float32)))
    normal, bits = (np.asarray(x) for x in draws(keys))
    one = jax.jit(reference, static_argnums=(1, 2))  # jax.random's draws for one key at a time (one compile)
    for i in range(5):
        for x, y in zip((normal[i], bits[i]), one(keys[i], (4, 3), 9)):
            np.testing.assert_array_equal(x, y)
    with jax.enable_x64(True):  # float64 normals come from jax.random itself (one float64 compile)
        got, expected = jax.jit(lambda key: (
            bandit.step_draws(key, (3, 2), 5, jnp.float64)[0],
            jax.random.normal(jax.random.split(key)[0], (3, 2), jnp.float64),
        ))(np.array([0, 5], np.uint32))  # jax.random.PRNGKey(5)
        assert got.dtype == jnp.float64
        np.testing.assert_array_equal(got, expected)


def test_parts_dense_is_dense_on_the_concatenation():
    """PartsDense on (one observation row, many action rows) gives nn.Dense on the broadcast
    concatenation, values and gradients, with nn.Dense's parameters; on an array it is nn.Dense."""
    import flax.linen as flax_nn

    rng = np.random.default_rng(0)
    obs = rng.standard_normal((1, 7)).astype(np.float32)
    act = rng.standard_normal((16, 3)).astype(np.float32)
    layer, dense = jm.methods.nets.PartsDense(5), flax_nn.Dense(5)

    def loss_parts(p, o, a):
        return jnp.sum(jnp.tanh(layer.apply(p, (o, a))) ** 2)

    def loss_full(p, o, a):
        return jnp.sum(jnp.tanh(dense.apply(p, jnp.concatenate([jnp.broadcast_to(o, (16, 7)), a], -1))) ** 2)

    @quick_jit  # every value and gradient below in one compile
    def both(key, obs, act):
        full = jnp.concatenate([jnp.broadcast_to(obs, (16, 7)), act], -1)
        params = layer.init(key, (obs, act))
        return dict(
            params=params, ref_params=dense.init(key, full),
            parts=layer.apply(params, (obs, act)), dense=dense.apply(params, full),
            parts_on_array=layer.apply(params, full),
            g_parts=jax.grad(loss_parts, argnums=(0, 1, 2))(params, obs, act),
            g_full=jax.grad(loss_full, argnums=(0, 1, 2))(params, obs, act),
        )

    out = both(np.array([0, 2], np.uint32), obs, act)  # jax.random.PRNGKey(2)
    params, ref_params = out["params"], out["ref_params"]
    out = numpy_tree(out)
    for x, y in zip(jax.tree_util.tree_leaves(out["params"]), jax.tree_util.tree_leaves(out["ref_params"])):
        np.testing.assert_array_equal(x, y)
    assert jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(ref_params)
    np.testing.assert_allclose(out["parts"], out["dense"], rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(out["parts_on_array"], out["dense"])
    for x, y in zip(jax.tree_util.tree_leaves(out["g_parts"]), jax.tree_util.tree_leaves(out["g_full"])):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    # a critic's MLP keeps the parameter tree of a plain stack of Dense layers (shapes only: no compile)
    key = jax.ShapeDtypeStruct((2,), jnp.uint32)  # a threefry key's shape
    tree = jax.eval_shape(jm.methods.nets.Critic((8, 4)).init, key, obs, act)["params"]["MLP_0"]
    assert sorted(tree) == ["Dense_0", "Dense_1", "Dense_2"] and tree["Dense_0"]["kernel"].shape == (10, 8)


# ----------------------------------------------------------------------------------------------
# The defaults' two off-policy choices: standardised critic targets and an averaged GREEDY.


def test_standardize_is_the_minibatch_z_score():
    r = np.array([0.6480, 0.6485, 0.6479, 0.6484, 0.6486], np.float32)
    z = np.asarray(jax.jit(offpolicy.standardize)(r))
    r64 = r.astype(np.float64)
    # to the float32 rounding of rewards near 0.65, in units of their spread (2.8e-4): about 2e-4
    tol = 4 * np.finfo(np.float32).eps * np.abs(r64).max() / r64.std()
    np.testing.assert_allclose(z, (r64 - r64.mean()) / r64.std(), rtol=0, atol=tol)
    # a minibatch of equal rewards: zeros, not NaN
    np.testing.assert_array_equal(np.asarray(jax.jit(offpolicy.standardize)(np.full(4, 0.65, np.float32))), 0.0)


@pytest.mark.parametrize("agent", AGENTS)
def test_greedy_is_the_average_of_the_actor_over_the_learning_steps(agent):
    """``greedy_average=N``: the mean of the actor's parameters over the first N learning steps,
    then an exponential average (weight 1/N) — checked against both sums computed in float64 from
    the actor after every step, and GREEDY is the averaged actor's action."""
    n, starts, steps = 3, 4, 9
    m = jm.get_method(agent, widths=(8,), batch_size=4, learning_starts=starts, greedy_average=n)
    ell = problem("ellipse")
    actor_of = (lambda s: s.params.nets.actor) if agent == "sac" else (lambda s: s.params.actor)
    step = jax.jit(lambda s, k: m.step(s, k, ell)[0])
    state = m.init(np.asarray(jax.random.PRNGKey(0)), ell)[0]
    initial = numpy_tree(actor_of(state))
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(1), steps))
    actors, avgs = [], []
    for k in keys:
        state = step(state, k)
        actors.append(numpy_tree(actor_of(state)))
        avgs.append(numpy_tree(state.policy_avg))
    leaves = lambda t: [np.asarray(x, np.float64) for x in jax.tree_util.tree_leaves(t)]  # noqa: E731
    for i in range(steps):
        learned = list(range(starts - 1, i + 1))  # steps (0-based) whose episodes reached learning_starts
        if not learned:
            want = leaves(initial)
        elif len(learned) <= n:
            want = [np.mean(xs, axis=0) for xs in zip(*(leaves(actors[j]) for j in learned))]
        else:  # the mean of the first n, then weight 1/n for each later step
            first = [np.mean(xs, axis=0) for xs in zip(*(leaves(actors[j]) for j in learned[:n]))]
            later = learned[n:]
            want = [
                (1 - 1 / n) ** len(later) * f
                + sum((1 / n) * (1 - 1 / n) ** (len(later) - 1 - t) * a for t, a in enumerate(xs))
                for f, *xs in zip(first, *(leaves(actors[j]) for j in later))
            ]
        for got, w in zip(leaves(avgs[i]), want):
            np.testing.assert_allclose(got, w, rtol=1e-5, atol=1e-6)
    assert not all(np.allclose(a, b) for a, b in zip(leaves(avgs[-1]), leaves(actors[-1])))
    # GREEDY (and the exported actor) is the averaged actor's deterministic action
    greedy = np.asarray(jax.jit(lambda s: m.recommend(s, ell))(state))
    ctx = np.asarray(bandit.first_context(ell))
    want = np.asarray(MODULES[agent].policy_action(avgs[-1], ctx, m.config))
    np.testing.assert_allclose(greedy, want, rtol=1e-6, atol=1e-6)
    extras = jax.jit(lambda s: m.extras(s, ell))(state)
    chex.assert_trees_all_close(numpy_tree(extras["actor"]), avgs[-1], rtol=0, atol=0)


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
@pytest.mark.parametrize("agent", AGENTS)
def test_the_defaults_put_greedy_within_1e4_of_the_optimum(agent, name):
    """With the defaults and the paper's budget the final policy's own design (GREEDY), not only
    the best one sampled, is within 1e-4 of the dense-grid optimum for every seed (float64
    re-scoring; 2 seeds here, whose gaps are about 1e-6, and 10 in ``benchmarks/rl_defaults.py``)."""
    prob = problem(name)
    res = jm.optimize(agent, prob, seeds=(0, 1))
    assert res.n_evals == 5000
    gap = ground_truth.optimum(prob, x64=True).reward - ground_truth.score(prob, res.greedy_action)
    print(f"{agent} {name}: GREEDY gaps {np.array2string(gap, precision=2)}")
    assert np.all(gap <= 1e-4) and np.all(gap >= -1e-7)
