"""Gradient-based search (L-BFGS with a one-evaluation-per-step line search, and Adam)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxmorph as jm
from jaxmorph.methods import core, get_method, gradient

# The rewards the tests re-evaluate, compiled once per problem structure and dtype (an eager call
# of a problem dispatches its ops one by one and costs seconds per new shape): every batch of
# actions is padded to ROWS rows.
_rewards = jax.jit(lambda problem, actions: problem(actions))
ROWS = 64


def reward(problem, actions, dtype=jnp.float32):
    """The problem's rewards at ``actions`` (..., dim), as NumPy."""
    a = np.asarray(actions, dtype)
    flat = a.reshape(-1, a.shape[-1])
    k = len(flat)
    assert k <= ROWS
    padded = np.concatenate([flat, np.zeros((ROWS - k, flat.shape[1]), dtype)])
    return np.asarray(_rewards(problem, jnp.asarray(padded)))[:k].reshape(a.shape[:-1])


_phi = jax.jit(lambda space, u: space.phi(u))


def _host(tree):
    """A result's arrays as NumPy: indexing a device array compiles a small program per shape."""
    return jax.device_get(tree)


@pytest.fixture(scope="module")
def truth64(paper_truth):
    # conftest's float64 dense grid with zoom refinement (the optimum is interior and smooth)
    return paper_truth


@pytest.fixture(scope="module")
def gap64(truth64, reward64):
    """``gap64(name, action)``: the float64 dense-grid optimum minus the float64 reward at one
    action (conftest's ``reward64``, the dense grid's own program: an honest gap below 1e-6)."""

    def gap(name, action):
        return truth64[name] - float(reward64(name, np.asarray(action)[None])[0])

    return gap


@pytest.fixture
def run_counted(counting):
    """Run a freshly built method (so it is compiled anew with the counting problem)."""

    def run(config, problem, seeds=(0,), budget=None):
        res = core.solve_seeds(gradient.build(config), counting(problem), core.keys_from_seeds(seeds), budget)
        return _host(res), counting.calls()

    return run


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_lbfgs_from_the_centre_reaches_1e6_within_60_counted_evaluations(gap64, name, run_counted):
    prob = jm.problems.paper(name)
    res, calls = run_counted(gradient.GradientConfig(), prob, budget=60)
    # 60 counted evaluations (1 at init + 59 steps), each one real call; GREEDY is BEST, whose
    # reward is already known: no evaluation more
    assert res.n_evals == 60 and res.rewards.shape == (1, 60)
    assert len(calls) == res.n_evals
    # the first evaluation is the centre of the box
    assert float(res.rewards[0, 0]) == pytest.approx(float(reward(prob, np.zeros(3))), abs=1e-6)
    # the recorded rewards are the exact rewards at the recorded actions
    r_calls = np.sort(reward(prob, calls))
    np.testing.assert_allclose(r_calls, np.sort(res.rewards[0]), atol=1e-6)
    # the gap, with BEST re-evaluated in float64 against the float64 dense-grid optimum
    gap = gap64(name, res.best_action[0])
    assert -1e-9 <= gap <= 1e-6
    # theta2 has zero gradient: it stays at the centre
    assert float(res.best_action[0, 2]) == 0.0
    # GREEDY is BEST
    np.testing.assert_array_equal(res.greedy_action, res.best_action)
    np.testing.assert_array_equal(res.greedy_reward, res.best_reward)


def test_adam_counts_one_evaluation_per_step_and_gets_within_1e3(gap64, run_counted):
    prob = jm.problems.paper("ellipse")
    res, calls = run_counted(gradient.GradientConfig(optimizer="adam"), prob)
    # no evaluation at init, one per step, none for GREEDY (it is BEST)
    assert res.n_evals == 60 and len(calls) == 60
    gap = gap64("ellipse", res.best_action[0])
    assert -1e-9 <= gap <= 1e-3


def test_adam_steps_are_optax_adam_steps():
    """Two steps of the method equal two optax.adam steps on -reward(tanh(z)) from z = 0."""
    prob = jm.problems.paper("rectangle")
    method = get_method("gradient", optimizer="adam", learning_rate=0.1)
    k0, k1 = np.asarray(core.keys_from_seeds([0, 1]))  # jax.random.PRNGKey(0) and (1), made on the host
    state, _ = jax.jit(method.init)(k0, prob)
    step = jax.jit(method.step)
    adam = optax.adam(0.1)

    @jax.jit
    def reference(z, opt):
        g = jax.grad(lambda z: -prob(jnp.tanh(z)))(z)
        upd, opt = adam.update(g, opt, z)
        return optax.apply_updates(z, upd), opt

    z = np.zeros(3, np.float32)
    opt = jax.jit(adam.init)(z)  # (eagerly, each of its operations would compile a program of its own)
    for _ in range(2):
        state, ev = step(state, k1, prob)
        np.testing.assert_allclose(np.asarray(ev.actions)[0], np.tanh(np.asarray(z)), atol=1e-6)
        z, opt = reference(z, opt)
    np.testing.assert_allclose(np.asarray(state["z"])[0], np.asarray(z), atol=1e-6)


def test_random_starts_are_vmapped_and_scored_with_the_exact_reward(gap64):
    prob = jm.problems.paper("rectangle")
    kw = dict(seeds=(0,), budget=4 * 25, n_starts=4, start="random", temperature=3e-3)
    res = _host(jm.optimize("gradient", prob, **kw))
    assert res.n_evals == 100  # 4 at init + 24 steps x 4 starts
    # the 4 starts (the first 4 evaluations) are distinct random points, none the centre
    first = res.rewards[0, :4]
    assert len(set(first.tolist())) == 4 and np.min(np.abs(first - float(reward(prob, np.zeros(3))))) > 1e-6
    # BEST's reported reward is the exact reward (not the relaxed one used for the gradient)
    np.testing.assert_allclose(reward(prob, res.best_action), res.best_reward, atol=1e-6)
    relaxed = prob.replace(temperature=3e-3)
    assert abs(float(reward(relaxed, res.best_action[0])) - float(res.best_reward[0])) > 1e-7
    assert gap64("rectangle", res.best_action[0]) <= 1e-5
    # the same key gives identical results
    chex.assert_trees_all_equal(res, _host(jm.optimize("gradient", prob, **kw)))


def test_circle_from_random_starts_recovers_45_degrees():
    prob = jm.problems.paper("circle")
    res = _host(jm.optimize("gradient", prob, seeds=range(4), start="random"))
    assert res.n_evals == 60
    phi = np.degrees(np.asarray(_phi(prob.space, res.best_action)))
    np.testing.assert_allclose(phi, 45.0, atol=0.05)
    # the starts were random (from the centre, u = 0, the first evaluation would be the optimum)
    assert np.all(res.rewards[:, 0] < 0.999)


@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(optimizer="sgd"), ValueError, "unknown optimizer 'sgd'; accepted: 'lbfgs', 'adam'"),
        (dict(start="corner"), ValueError, "unknown start 'corner'; accepted: 'center', 'random'"),
        (dict(n_starts=0), ValueError, "n_starts must be >= 1, got 0"),
        (dict(budget=2.0), TypeError, "budget must be an integer, got 2.0"),
        (dict(learning_rate=-1.0), ValueError, r"learning_rate must be finite and > 0, got -1.0"),
        (dict(armijo=1.5), ValueError, r"armijo must be in \(0, 1\), got 1.5"),
        (dict(temperature=0.0), ValueError, r"temperature must be finite and > 0, got 0.0"),
        (dict(memory_size=0), ValueError, "memory_size must be >= 1, got 0"),
        (dict(lr=0.1), TypeError, "accepted: optimizer, n_starts, start, budget"),
    ],
)
def test_config_errors_name_the_field_and_value(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        get_method("gradient", **kw)
