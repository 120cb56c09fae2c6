"""PSO: the paper's problems against dense-grid optima, and the update rule against numpy."""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.methods import core, get_method, pso

# Independent re-evaluations of the reward: one compiled program per problem structure (an eager
# call of a problem dispatches its ops one by one, a compile for each), every batch padded to ROWS
# rows (the initial swarm's), so that the swarm and the update rule's tests share it.
_rewards = jax.jit(lambda problem, actions: problem(actions))
ROWS = 20_000
_phi = jax.jit(lambda space, u: space.phi(u))


def reward(problem, actions):
    """The problem's float32 rewards at ``actions`` ``(k, dim)``, ``k <= ROWS``, as NumPy."""
    a = np.asarray(actions, np.float32)
    padded = np.concatenate([a, np.zeros((ROWS - len(a), a.shape[1]), np.float32)])
    return np.asarray(_rewards(problem, jnp.asarray(padded)))[: len(a)]


def _host(tree):
    """Arrays as NumPy: indexing a device array compiles a small program per shape."""
    return jax.device_get(tree)


@pytest.fixture(scope="module")
def truth(paper_truth):
    """The float64 dense-grid optima (conftest.py: independent of every method)."""
    return paper_truth


# ----------------------------------------------------------------------------------------------
# The paper's problems at the paper's budget.


@pytest.fixture(scope="module")
def circle():
    return _host(jm.optimize("pso", jm.problems.paper("circle"), seeds=range(5)))


def test_circle_recovers_45_degrees(circle):
    prob = jm.problems.paper("circle")
    res = circle
    assert res.n_evals == 3630 and res.curve.shape == (5, 3630)
    for actions in (res.best_action, res.greedy_action):
        phi = np.degrees(np.asarray(_phi(prob.space, actions)))
        np.testing.assert_array_less(np.abs(phi - 45.0), 0.05)
    # GREEDY (the global best) is BEST
    np.testing.assert_array_equal(np.asarray(res.greedy_action), np.asarray(res.best_action))


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_paper_problems_within_1e3_of_the_dense_grid(truth, reward64, name):
    res = jm.optimize("pso", jm.problems.paper(name), seeds=range(5))
    assert res.n_evals == 3630
    gap = truth[name] - reward64(name, res.best_action)
    np.testing.assert_array_less(gap, 1e-3)  # the target; PSO in fact gets much closer:
    np.testing.assert_array_less(gap, 1e-5)


def test_seeds_equal_single_calls(circle):
    prob = jm.problems.paper("circle")
    for s in range(5):
        one = _host(jm.optimize("pso", prob, seeds=(s,)))
        chex.assert_trees_all_close(
            jax.tree_util.tree_map(lambda x: x[s], circle),
            jax.tree_util.tree_map(lambda x: x[0], one),
            atol=1e-6,  # float32 reductions may round differently at another batch size
            rtol=0,
        )


def test_same_key_identical_and_other_keys_differ(circle):
    again = _host(jm.optimize("pso", jm.problems.paper("circle"), keys=core.keys_from_seeds(range(5))))
    chex.assert_trees_all_equal(circle, again)
    assert not np.array_equal(again.rewards[0], again.rewards[1])


# ----------------------------------------------------------------------------------------------
# Configuration and budget.


def test_defaults_are_the_papers_and_the_budget_counts_the_initial_swarm():
    m = get_method("pso")
    c = m.config
    assert (c.n_particles, c.iterations, c.inertia, c.c1, c.c2, c.init_velocity) == (30, 120, 0.72, 1.49, 1.49, 0.05)
    assert c.velocity_units == "physical"
    # the initial swarm is the first step's evaluation: 121 steps of 30 = 30 + 120 iterations x 30
    assert (m.init_evals, m.evals_per_step, m.default_budget) == (0, 30, 3630)
    assert core.n_steps_for_budget(m, None) == 121
    assert core.n_steps_for_budget(m, 100) == 3  # the initial swarm + 2 iterations = 90 <= 100
    with pytest.raises(ValueError, match=r"budget=29 is too small for 'pso'"):
        core.n_steps_for_budget(m, 29)


@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(n_particles=0), ValueError, r"n_particles must be >= 1, got 0"),
        (dict(n_particles=2.5), TypeError, r"n_particles must be an integer, got 2.5"),
        (dict(iterations=-1), ValueError, r"iterations must be >= 1, got -1"),
        (dict(inertia=-0.1), ValueError, r"inertia must be finite and >= 0, got -0.1"),
        (dict(c1=float("inf")), ValueError, r"c1 must be finite and >= 0, got inf"),
        (dict(c2="1.49"), TypeError, r"c2 must be a real number, got '1.49'"),
        (dict(init_velocity=True), TypeError, r"init_velocity must be a real number, got True"),
        (dict(velocity_units="rad"), ValueError, r"unknown velocity_units 'rad'; accepted: 'physical', 'action'"),
    ],
)
def test_config_errors_name_the_field_and_value(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        pso.PSOConfig(**kw)
    with pytest.raises(exc, match=msg):
        get_method("pso", **kw)


# ----------------------------------------------------------------------------------------------
# Units, initial swarm and the update rule.


@jax.jit
def _units_and_differences(phi_space, box):
    """Each space's units per action and its finite difference, in one compiled program (as PSO
    uses them; eagerly, each operation would compile a program of its own)."""
    # PhiSpace: d phi / d u, by finite differences of the space's own phi(u)
    u = jnp.asarray([[-0.5], [0.5]])
    dphi = (phi_space.phi(u[1:]) - phi_space.phi(u[:1])) / 1.0
    # BoxSpace: d design / d action, by finite differences of to_design
    a0, a1 = jnp.zeros(3), jnp.ones(3) * 0.5
    ddesign = (box.to_design(a1) - box.to_design(a0)) / 0.5
    return phi_space.units_per_action(jnp.float32), dphi, box.units_per_action(jnp.float32), ddesign


def test_units_per_action_is_the_derivative_of_the_parameter():
    phi_space = jm.problems.paper("circle").space
    box = jm.problems.paper("ellipse").space
    phi_units, dphi, box_units, ddesign = _host(_units_and_differences(phi_space, box))
    np.testing.assert_allclose(phi_units, dphi, rtol=1e-6)
    np.testing.assert_allclose(box_units, ddesign, rtol=1e-6)
    # the paper's 0.05 rad of phi, in action units
    np.testing.assert_allclose(0.05 / phi_units, 0.05 / (np.pi / 4 - 1e-3), rtol=1e-6)


@pytest.mark.parametrize(
    "name, units, vmax",
    [
        ("circle", "physical", [0.05 / (np.pi / 4 - 1e-3)]),  # 0.05 rad of phi
        ("ellipse", "physical", [0.05 / 0.275, 0.05 / 0.275, 0.05 / (np.pi / 2)]),  # m, m, rad
        ("ellipse", "action", [0.05, 0.05, 0.05]),
    ],
)
def test_initial_swarm(name, units, vmax):
    prob = jm.problems.paper(name)
    m = get_method("pso", n_particles=20_000, velocity_units=units)
    state, ev = _host(jax.jit(m.init)(np.asarray(core.keys_from_seeds([0]))[0], prob))  # PRNGKey(0)
    x, v = state.x, state.v
    # positions uniform in the box: range, mean and variance (1/3) of U[-1, 1]
    assert np.all(np.abs(x) <= 1) and np.all(x.max(0) > 0.999) and np.all(x.min(0) < -0.999)
    np.testing.assert_allclose(x.mean(0), 0, atol=0.03)
    np.testing.assert_allclose(x.var(0), 1 / 3, rtol=0.03)
    # velocities uniform in [-vmax, vmax] per coordinate
    vmax = np.asarray(vmax)
    assert np.all(np.abs(v) <= vmax * (1 + 1e-6)) and np.all(np.abs(v).max(0) > 0.999 * vmax)
    np.testing.assert_allclose(v.var(0), vmax**2 / 3, rtol=0.03)
    # init evaluates nothing; the first step evaluates the initial swarm, and the bests are then
    # consistent with it
    assert np.shape(ev.rewards) == (0,) and np.shape(ev.actions) == (0, x.shape[1])
    key = np.asarray(core.keys_from_seeds([1]))[0]
    first, ev1 = _host(jax.jit(m.step)(state, key, prob))
    np.testing.assert_array_equal(np.asarray(ev1.actions), x)
    r = np.asarray(ev1.rewards)
    np.testing.assert_allclose(r, reward(prob, x), rtol=2e-6, atol=1e-6)
    valid = ~np.isnan(r)
    np.testing.assert_array_equal(np.asarray(first.p_x)[valid], x[valid])
    np.testing.assert_array_equal(np.asarray(first.p_r)[valid], r[valid])
    i = int(np.nanargmax(r))
    np.testing.assert_array_equal(np.asarray(first.g_x), x[i])
    assert float(first.g_r) == r[i]


@functools.partial(jax.jit, static_argnums=1)
def _uniforms(key, shape):
    """``jax.random.uniform`` of each of the two keys ``jax.random.split(key)`` gives, stacked."""
    return jax.vmap(lambda k: jax.random.uniform(k, shape))(jax.random.split(key))


def test_one_step_matches_a_numpy_implementation():
    prob = jm.problems.paper("ellipse")
    m = get_method("pso")
    rng = np.random.default_rng(0)
    P, n = 30, 3
    x = rng.uniform(-1, 1, (P, n))
    x[:5] = 0.98 * np.sign(x[:5])  # near the faces, with large velocities: they get clipped
    v = rng.uniform(-0.1, 0.1, (P, n))
    v[:5] = 0.5 * np.sign(x[:5])
    p_x = np.clip(x + rng.normal(0, 0.2, (P, n)), -1, 1)
    p_r = reward(prob, p_x)
    g = int(np.argmax(p_r))
    state = pso.PSOState(*(np.asarray(a, np.float32) for a in (x, v, p_x, p_r, p_x[g], p_r[g])))
    key = np.asarray(core.keys_from_seeds([42]))[0]  # jax.random.PRNGKey(42)
    new, ev = _host(jax.jit(m.step)(state, key, prob))
    # the step evaluates the swarm it holds ...
    np.testing.assert_array_equal(ev.actions, state.x)
    r = ev.rewards
    np.testing.assert_allclose(r, reward(prob, x), rtol=2e-6, atol=1e-6)
    # ... updates the personal and global bests ...
    better = r > p_r
    p_x1 = np.where(better[:, None], state.x, state.p_x)
    np.testing.assert_array_equal(new.p_x, p_x1)
    np.testing.assert_array_equal(new.p_r, np.where(better, r, p_r))
    assert float(new.g_r) == max(p_r.max(), r.max())
    j = int(np.argmax(new.p_r))
    np.testing.assert_array_equal(new.g_x, new.p_x[j])
    # ... and moves it with the same uniforms r1, r2 (jax.random's, in one compiled program),
    # the update written out again
    r1, r2 = np.asarray(_uniforms(key, (P, n)), np.float64)
    v_ref = 0.72 * v + 1.49 * r1 * (p_x1 - x) + 1.49 * r2 * (np.asarray(new.g_x, np.float64) - x)
    x_ref = np.clip(x + v_ref, -1, 1)
    np.testing.assert_allclose(new.v, v_ref, atol=1e-5)
    np.testing.assert_allclose(new.x, x_ref, atol=1e-5)
    assert np.any(np.abs(x + v_ref) > 1) and np.all(np.abs(new.x) <= 1)  # clipping happened
