"""The method interface and driver, exercised with the simplest method (uniform random search)."""

import io
import subprocess
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.methods import core, registry


@pytest.fixture(scope="module")
def ellipse():
    return jm.problems.paper("ellipse")


@pytest.fixture(scope="module")
def pso_x64(ellipse):
    """A float64 PSO run (seed 5, 12 particles, inertia 0.9, c2 2.0): the single run that the sweep
    test compares a row of its sweep with, and the run whose GREEDY the greedy test reads (one
    program for both, seconds to compile)."""
    with jax.enable_x64(True):
        return _host(jm.optimize("pso", ellipse, seeds=(5,), budget=120, inertia=0.9, c2=2.0, n_particles=12))


def _host(tree):
    """A result's arrays as NumPy: indexing a device array compiles a small program per shape."""
    return jax.device_get(tree)


# Each distinct (method, seed count, budget) is a program of its own (seconds to compile), so the
# runs of random search below share one shape where its value does not matter to the assertion:
# two seeds and 320 evaluations (10 steps of 32). The seed counts 1 and 8 come with the test of
# batch independence, and the progress runs (a program with a callback) share 2 seeds x 1600.
BUDGET = 320
PROGRESS_BUDGET = 32 * 50

# Independent re-evaluations of the reward: one compiled program (an eager call of a problem
# dispatches its ops one by one and costs seconds per new shape), every batch padded to 8 rows.
_rewards = jax.jit(lambda problem, actions: problem(actions))


def reward(problem, actions):
    a = np.asarray(actions, np.float32)
    flat = a.reshape(-1, a.shape[-1])
    padded = np.concatenate([flat, np.zeros((8 - len(flat), flat.shape[1]), np.float32)])
    return np.asarray(_rewards(problem, jnp.asarray(padded)))[: len(flat)].reshape(a.shape[:-1])


_designs = jax.jit(lambda problem, actions: problem.design(actions))


def test_result_shapes_and_consistency(ellipse):
    res = jm.optimize("random", ellipse, seeds=(1, 2), budget=BUDGET)
    assert res.n_evals == BUDGET and res.n_seeds == 2
    chex.assert_shape(res.best_action, (2, 3))
    chex.assert_shape(res.best_design, (2, 3))
    chex.assert_shape(res.curve, (2, BUDGET))
    chex.assert_shape(res.rewards, (2, BUDGET))
    rewards = np.asarray(res.rewards)
    # best-so-far curve is the running max of the evaluation rewards, and ends at BEST
    np.testing.assert_array_equal(np.asarray(res.curve), np.maximum.accumulate(rewards, axis=1))
    np.testing.assert_array_equal(np.asarray(res.best_reward), rewards.max(axis=1))
    # BEST's reward is the problem's reward at BEST's action, re-evaluated independently
    np.testing.assert_allclose(reward(ellipse, res.best_action), res.best_reward, rtol=0, atol=1e-6)
    np.testing.assert_allclose(reward(ellipse, res.greedy_action), res.greedy_reward, rtol=0, atol=1e-6)
    np.testing.assert_allclose(_designs(ellipse, res.best_action), res.best_design, atol=1e-7)


@pytest.mark.parametrize(
    "name, kw, first",
    [("random", dict(budget=BUDGET), BUDGET), ("grid", dict(points=81), 81), ("cmaes", dict(budget=120), 12)],
)
def test_a_seeds_run_alone_first_last_or_among_seven_others_differs_by_rounding_only(ellipse, name, kw, first):
    """A seed's evaluations before any feedback (``first``: all of them for random search and the
    grid) agree to float32 rounding whatever batch the seed is in; XLA's CPU code depends on the
    number of seeds vmapped together, so they need not agree bit for bit (docs/methods.md, "Seeds
    and batches"). The property is the driver's; CMA-ES stands for the methods with feedback."""
    kw = dict(kw)
    budget = kw.pop("budget", None)

    def run(seeds):
        res = _host(jm.optimize(name, ellipse, seeds=seeds, budget=budget, **kw))
        return res.rewards[seeds.index(5), :first], float(res.best_reward[seeds.index(5)])

    alone, best = run((5,))
    for seeds in [(5, 9), (9, 5), (1, 2, 3, 5, 6, 7, 8, 4)]:
        other, other_best = run(seeds)
        np.testing.assert_allclose(other, alone, rtol=0, atol=4e-6)
        if first == budget or name == "grid":  # no feedback: the whole run, BEST included
            assert abs(other_best - best) <= 4e-6


def test_a_pso_run_is_the_same_bits_alone_first_last_or_among_seven_others(ellipse):
    """A seed's whole PSO run, fed back through ten swarm updates, is the same bits in any batch.
    (In a plain process what makes it so is that PSO evaluates each seed's swarm padded to whole
    panels of the reward's vector-matrix product, core.evaluate_in_panels; under this suite's
    settings the unpadded swarm happened to pass this check too, for a reason not pinned down.)"""

    def run(seeds):
        res = _host(jm.optimize("pso", ellipse, seeds=seeds, budget=330))
        return res.rewards[seeds.index(3)], res.best_action[seeds.index(3)]

    alone = run((3,))
    for seeds in [(3, 9), (9, 3), (1, 2, 3, 4, 5, 6, 7, 8)]:
        other = run(seeds)
        np.testing.assert_array_equal(other[0], alone[0])
        np.testing.assert_array_equal(other[1], alone[1])


def test_same_key_identical_and_different_keys_differ(ellipse):
    a = jm.optimize("random", ellipse, seeds=(7,), budget=320)
    b = jm.optimize("random", ellipse, seeds=(7,), budget=320)
    c = jm.optimize("random", ellipse, seeds=(8,), budget=320)
    chex.assert_trees_all_equal(a, b)
    assert not np.array_equal(np.asarray(a.rewards), np.asarray(c.rewards))


def test_loop_compiles_once(ellipse):
    jm.optimize("random", ellipse, seeds=(1, 2), budget=BUDGET)  # warm
    before = core._solve_seeds_jit._cache_size()
    for seeds in [(3, 4), (5, 6), (7, 8)]:
        jm.optimize("random", ellipse, seeds=seeds, budget=BUDGET)
    # a new task of the same structure reuses the compiled loop too (the task is traced data)
    jm.optimize("random", jm.problems.paper("ellipse").replace(task=jm.Ellipse(0.35, 0.2), name="ellipse"),
                seeds=(1, 2), budget=BUDGET)
    assert core._solve_seeds_jit._cache_size() == before


def test_greedy_is_scored_by_one_program_for_every_method_or_left_to_the_caller(ellipse, pso_x64):
    # The runs reuse programs of other tests (each costs seconds to compile): CMA-ES on 2 seeds x
    # 120 (the seeds test's and the progress test's), the hand-built method of
    # test_a_method_without_recommend_recommends_best and the float64 PSO run of the sweep test.
    keys = core.keys_from_seeds((11, 12))
    cmaes = core.solve_seeds(registry.get_method("cmaes"), ellipse, keys, budget=120)
    size = core._score_greedy._cache_size()
    # another method (a hand-built one with a recommendation of its own: a program of its own)
    # reuses that program
    other = core.solve_seeds(_ZERO_RECOMMEND, ellipse, keys, budget=40)
    assert core._score_greedy._cache_size() == size
    for res in (cmaes, other):
        np.testing.assert_allclose(res.greedy_reward, reward(ellipse, res.greedy_action), rtol=0, atol=1e-6)
    # PSO's GREEDY is its global best, BEST: its reward is BEST's, with no evaluation
    pso = pso_x64
    np.testing.assert_array_equal(pso.greedy_action, pso.best_action)
    np.testing.assert_array_equal(pso.greedy_reward, pso.best_reward)
    bare = core.solve_seeds(registry.get_method("cmaes"), ellipse, keys, budget=120, score_greedy=False)
    assert np.isnan(np.asarray(bare.greedy_reward)).all() and np.shape(bare.greedy_reward) == (2,)
    chex.assert_trees_all_equal(bare.replace(greedy_reward=cmaes.greedy_reward), cmaes)
    with pytest.raises(TypeError, match="score_greedy"):
        core.solve_seeds(registry.get_method("cmaes"), ellipse, keys, budget=120, score_greedy=1)


def test_budget_never_exceeded(ellipse):
    res = jm.optimize("random", ellipse, seeds=(0, 1), budget=BUDGET + 31)  # batch 32 -> 10 steps
    assert res.n_evals == BUDGET and res.curve.shape == (2, BUDGET)


def test_a_preset_is_a_starting_config_that_overrides_win_over():
    from jaxmorph import presets

    m = jm.get_method("ppo", preset="paper")
    want = presets.get("ppo", "paper")
    assert all(getattr(m.config, k) == v for k, v in want.items())
    m = jm.get_method("ppo", preset="paper", lr=2e-4)
    assert m.config.lr == 2e-4 and m.config.rollout == want["rollout"] == 128
    assert jm.get_method("sac", preset="paper").config != jm.get_method("sac").config
    with pytest.raises(ValueError, match=r"unknown preset 'fast' for 'sac'; accepted: paper, sb3"):
        jm.get_method("sac", preset="fast")
    with pytest.raises(ValueError, match=r"no presets for method 'cmaes'"):
        jm.optimize("cmaes", jm.problems.paper("ellipse"), preset="paper")
    with pytest.raises(TypeError, match=r"preset must be a preset name, got 3"):
        jm.get_method("ppo", preset=3)
    with pytest.raises(TypeError, match=r"\[\"preset='paper'\"\] need a method name"):
        jm.optimize(jm.get_method("ppo"), jm.problems.paper("ellipse"), preset="paper")


def test_error_messages(ellipse):
    with pytest.raises(ValueError, match=r"unknown method 'nope'.*accepted.*'random'"):
        jm.optimize("nope", ellipse)
    with pytest.raises(ValueError, match=r"budget must be >= 1, got 0"):
        jm.optimize("random", ellipse, budget=0)
    with pytest.raises(ValueError, match=r"budget=5 is too small"):
        jm.optimize("random", ellipse, budget=5)
    with pytest.raises(TypeError, match=r"unknown override\(s\) \['popsize'\].*accepted: batch, budget"):
        jm.optimize("random", ellipse, popsize=3)
    with pytest.raises(ValueError, match=r"seeds must be a non-empty 1-D sequence of integers"):
        jm.optimize("random", ellipse, seeds=())
    with pytest.raises(TypeError, match=r"problem must be a jaxmorph.Problem"):
        jm.optimize("random", "ellipse")
    with pytest.raises(TypeError, match=r"sigma_init must be a plain Python value.*jaxmorph.methods.sweep"):
        jm.get_method("cmaes", sigma_init=jnp.float32(0.2))


def test_every_seed_in_range_has_its_own_key_and_the_rest_are_refused(ellipse):
    # The key of a seed below 2^32 is jax.random.PRNGKey's (so results are what they always were);
    # above it, the 64 bits of the seed as (high word, low word), PRNGKey's rule with 64-bit ints.
    seeds = [0, 1, 2**32 - 1, 2**32, 2**40, 2**62, 2**63, 2**64 - 1]
    keys = np.asarray(core.keys_from_seeds(seeds))
    assert keys.dtype == np.uint32 and keys.shape == (8, 2)
    np.testing.assert_array_equal(keys, [[s >> 32, s % 2**32] for s in seeds])
    for s in (0, 1, 2**32 - 1):
        np.testing.assert_array_equal(keys[seeds.index(s)], jax.random.PRNGKey(s))
    assert len({tuple(k) for k in keys}) == len(seeds)
    a = _host(jm.optimize("random", ellipse, seeds=(0, 2**32), budget=BUDGET))
    assert not np.array_equal(a.best_action[0], a.best_action[1])
    for bad, exc, msg in [
        ((-1,), ValueError, r"seeds must lie in \[0, 2\*\*64 - 1\].*got -1"),
        ((2**64,), ValueError, r"got 18446744073709551616"),
        ((2**63, 0), None, None),
        ((3, 1, 3), ValueError, r"seeds must be distinct.*\[3\]"),
        ((1.0,), TypeError, r"seeds must hold integers, got 1.0"),
        ((True,), TypeError, r"seeds must hold integers, got True"),
        ("12", TypeError, r"seeds must be a sequence of integers"),
        ([[1, 2]], ValueError, r"1-D"),
    ]:
        if exc is None:
            core.keys_from_seeds(bad)  # a valid pair of seeds
            continue
        with pytest.raises(exc, match=msg):
            jm.optimize("random", ellipse, seeds=bad, budget=64)


def test_budgets_a_run_cannot_hold_are_refused_by_name(ellipse):
    for budget in (10**18, 2**63, 10**30):
        with pytest.raises(ValueError, match=rf"budget={budget} is too large"):
            jm.optimize("random", ellipse, seeds=(0,), budget=budget)
    # memory: 2 floats per evaluation and seed; a budget that fits in steps but not in memory
    total = core._memory_bytes()
    budget = 32 * (total // (2 * 4 * 32) + 1)
    with pytest.raises(ValueError, match=r"budget=\d+ is too large: the curve and rewards of 1 seed"):
        jm.optimize("random", ellipse, seeds=(0,), budget=budget)


def test_canonicalize_and_gap(ellipse):
    d = np.array([[0.1, 0.3, 1.0], [0.3, 0.1, 2.0]], np.float32)
    # compiled, as the methods use it (eagerly, each of its ops would compile a program of its own)
    np.testing.assert_allclose(jax.jit(core.canonicalize)(d), [[0.3, 0.1, 1.0], [0.3, 0.1, 2.0]])
    res = _host(jm.optimize("random", ellipse, seeds=(1, 2), budget=BUDGET))
    canon = res.canonical_designs()
    assert np.all(canon[:, 0] >= canon[:, 1])
    np.testing.assert_allclose(res.gap(1.0), 1.0 - np.asarray(res.best_reward))
    # evals_to_gap agrees with a direct scan of the curve
    opt = float(np.max(res.best_reward)) + 1e-3
    e = res.evals_to_gap(opt, 2e-3)
    for i in range(2):
        hits = np.nonzero(opt - res.curve[i] <= 2e-3)[0]
        assert e[i] == (hits[0] + 1 if hits.size else -1)


# --------------------------------------------------------------------------------------------
# A method without a recommendation of its own: GREEDY is BEST.
# --------------------------------------------------------------------------------------------


def _uniform_method(recommend):
    def init(key, problem):
        return jnp.zeros(()), core.Evals(jnp.zeros((0, problem.dim)), jnp.zeros((0,)))

    def step(state, key, problem):
        a = jax.random.uniform(key, (4, problem.dim), minval=-1.0, maxval=1.0)
        return state, core.Evals(a, problem(a))

    return core.Method("uniform", init, step, recommend, evals_per_step=4)


# One instance (its program, 2 seeds x 40 evaluations, compiles once for the two tests that run it)
_ZERO_RECOMMEND = _uniform_method(lambda s, p: jnp.zeros(p.dim))


def test_a_method_without_recommend_recommends_best(ellipse):
    # Random search is such a method (its Method's recommend is None); its run of the tests above
    # (one compiled program) stands for every method without a recommendation of its own.
    assert jm.get_method("random").recommend is None
    res = _host(jm.optimize("random", ellipse, seeds=(1, 2), budget=BUDGET))
    np.testing.assert_array_equal(res.best_reward, res.rewards.max(axis=1))
    np.testing.assert_array_equal(res.greedy_action, res.best_action)
    # GREEDY is evaluated once more, alone (float32 may round one ulp away from the batch of 32)
    np.testing.assert_allclose(res.greedy_reward, res.best_reward, atol=1e-6, rtol=0)
    # a Method built by hand, with a recommendation of its own: GREEDY is it, evaluated
    zero = _host(jm.optimize(_ZERO_RECOMMEND, ellipse, seeds=(1, 2), budget=40))
    np.testing.assert_array_equal(zero.greedy_action, np.zeros((2, 3)))
    np.testing.assert_allclose(zero.greedy_reward, float(reward(ellipse, np.zeros(3))), atol=1e-6)
    # BEST is still the best evaluation
    np.testing.assert_array_equal(zero.best_reward, zero.rewards.max(axis=1))


# --------------------------------------------------------------------------------------------
# Progress: compiled in only when asked for, the same numbers either way.
# --------------------------------------------------------------------------------------------


def test_progress_off_compiles_no_callback_and_on_reports_lines(ellipse, capsys):
    m = jm.get_method("cmaes")
    keys = core.keys_from_seeds((1, 2))
    for progress in (False, True):
        jaxpr = str(jax.make_jaxpr(lambda k: core._solve_seeds(m, 10, ellipse, k, progress=progress))(keys))
        assert ("debug_callback" in jaxpr) == progress
    off = jm.optimize("cmaes", ellipse, seeds=(1, 2), budget=120)
    capsys.readouterr()
    on = jm.optimize("cmaes", ellipse, seeds=(1, 2), budget=120, progress=True)
    jax.effects_barrier()
    chex.assert_trees_all_equal(on, off)
    lines = capsys.readouterr().err.strip().splitlines()
    # 10 generations of 12: a report after every one (fewer steps than PROGRESS_REPORTS), with
    # the evaluations done and the best reward so far over both seeds
    assert len(lines) == 10
    curve = np.asarray(off.curve)
    for g, line in enumerate(sorted(lines, key=lambda l: int(l.split(": ")[1].split("/")[0]))):
        done = 12 * (g + 1)
        assert line.startswith(f"cmaes on ellipse: {done}/120 evaluations, best reward ")
        assert float(line.rsplit(" ", 1)[1]) == pytest.approx(float(curve[:, done - 1].max()), abs=1e-5)


def test_progress_reports_at_most_every_twentieth_of_the_run(ellipse, capsys):
    capsys.readouterr()
    jm.optimize("random", ellipse, seeds=(0, 1), budget=PROGRESS_BUDGET, progress=True)  # 50 steps
    jax.effects_barrier()
    done = sorted(int(l.split(": ")[1].split("/")[0]) for l in capsys.readouterr().err.splitlines())
    # steps whose index crosses a multiple of 50 / 20 = 2.5 steps, and the last
    expected = [32 * (i + 1) for i in range(50) if (i + 1) * 20 // 50 > i * 20 // 50]
    assert done == expected and len(done) == core.PROGRESS_REPORTS and done[-1] == 1600
    with pytest.raises(TypeError, match=r"progress must be True or False, got 'yes'"):
        jm.optimize("random", ellipse, budget=64, progress="yes")


def test_progress_on_a_terminal_redraws_one_bar(ellipse, monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    # 50 steps (the runs of the test above): 20 reports, after steps 3, 5, 8, 10, 13, ..., 50
    res = _host(jm.optimize("random", ellipse, seeds=(0, 1), budget=PROGRESS_BUDGET, progress=True))
    jax.effects_barrier()
    out = term.getvalue()
    best = float(np.max(res.best_reward))
    # twenty redraws of one line (carriage returns, no newline until the end), a full bar at the end
    assert out.count("\r") == 20 and out.count("\n") == 1 and out.endswith(f"1600/1600 evaluations, best {best:.6g}\n")
    assert "\rrandom on ellipse [" + "#" * 30 + "] 1600/1600" in out
    assert "\rrandom on ellipse [" + "#" * 8 + "." * 22 + "] 416/1600" in out  # 30 * 13/50 = 7.8, rounded
    assert "\rrandom on ellipse [" + "#" * 2 + "." * 28 + "] 96/1600" in out  # 30 * 3/50 = 1.8, rounded


# --------------------------------------------------------------------------------------------
# Sweeps over numeric config fields.
# --------------------------------------------------------------------------------------------


def _row(res, h):
    return jax.tree_util.tree_map(lambda x: x[h], res)


def test_sweep_rows_are_the_single_runs(ellipse, x64, pso_x64):
    # In float64: the vmapped program may round float32 reductions differently from the single
    # run, and CMA-ES and PSO amplify a one-ulp difference over their generations. (Results are
    # compared on the host: indexing device arrays would compile a program per leaf.)
    sigmas = [0.1, 0.2, 0.35]
    sw = _host(core.sweep("cmaes", ellipse, seeds=(3, 4), budget=96, sigma_init=sigmas))
    chex.assert_shape(sw.rewards, (3, 2, 96))
    assert (sw.method, sw.n_evals) == ("cmaes", 96)
    # every row is the same vmapped program: one row (not the default) stands for all, and rows differ
    one = _host(jm.optimize("cmaes", ellipse, seeds=(3, 4), budget=96, sigma_init=sigmas[2]))
    chex.assert_trees_all_close(_row(sw, 2), one, atol=1e-9, rtol=0)
    assert not np.allclose(sw.rewards[0], sw.rewards[2])
    assert not np.allclose(sw.rewards[1], sw.rewards[2])
    # two fields at once, on another method, with a static field every row shares as an override
    # (one sweep for both facts: each x64 program costs seconds): value h of each together make row h
    sw = _host(jm.methods.sweep("pso", ellipse, seeds=(5,), budget=120, overrides={"n_particles": 12},
                                inertia=[0.5, 0.9], c2=[1.0, 2.0]))
    chex.assert_shape(sw.rewards, (2, 1, 120))
    chex.assert_trees_all_close(_row(sw, 1), pso_x64, atol=1e-9, rtol=0)


def test_sweep_refuses_what_it_cannot_vmap(ellipse):
    with pytest.raises(TypeError, match=r"cannot sweep \['popsize'\] of 'cmaes'.*numeric fields: sigma_init"):
        core.sweep("cmaes", ellipse, popsize=[8, 12])
    with pytest.raises(TypeError, match=r"unknown field\(s\) \['sigma'\] for method 'cmaes'"):
        core.sweep("cmaes", ellipse, sigma=[0.1])
    with pytest.raises(TypeError, match=r"numeric: none"):
        core.sweep("grid", ellipse)
    with pytest.raises(ValueError, match=r"sigma_init must lie in \[sigma_min, sigma_max\].*got 0\.9"):
        core.sweep("cmaes", ellipse, sigma_init=[0.2, 0.9])
    with pytest.raises(ValueError, match=r"inertia must be finite and >= 0, got -0\.1"):
        core.sweep("pso", ellipse, inertia=[-0.1])
    with pytest.raises(ValueError, match=r"1-D sequences of one length"):
        core.sweep("pso", ellipse, inertia=[0.5, 0.6], c1=[1.0])
    with pytest.raises(TypeError, match=r"both swept and overridden"):
        core.sweep("pso", ellipse, overrides={"inertia": 0.5}, inertia=[0.5])
    with pytest.raises(TypeError, match=r"unknown override\(s\) \['colour'\]"):
        core.sweep("pso", ellipse, overrides={"colour": 1}, inertia=[0.5])
    with pytest.raises(TypeError, match=r"method must be a method name"):
        core.sweep(jm.get_method("pso"), ellipse, inertia=[0.5])
    assert core.numeric_fields(type(jm.get_method("bo").config)) == ("lengthscale", "noise", "jitter", "xi")


def test_importing_jaxmorph_imports_no_method_module():
    code = (
        "import sys, jaxmorph as jm; names = jm.available(); "
        "assert {'sac', 'cmaes', 'grid'} <= set(names), names; "
        "mods = [m for m in sys.modules if m.startswith('jaxmorph.methods.') and m.rsplit('.', 1)[1] in "
        "('grid', 'pso', 'cmaes', 'bo', 'gradient', 'random_search', 'ppo', 'sac', 'ddpg', 'bandit')]; "
        "assert not mods, mods; jm.get_method('pso'); assert 'jaxmorph.methods.pso' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, env={**__import__("os").environ, "JAX_PLATFORMS": "cpu"})
