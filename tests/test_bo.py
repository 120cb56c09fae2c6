"""Bayesian optimisation: the GP and EI against closed forms, and the method on the paper's problems."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import ground_truth
from jaxmorph.methods import bo, core, get_method

# jitted once per shape: far fewer compilations than running the pieces op by op. The float64
# tests below share their shapes (N observations in 2-D, M query points), so that each of these
# compiles once in float64.
fit_gp = jax.jit(bo.fit_gp)
posterior = jax.jit(bo.posterior)
expected_improvement = jax.jit(bo.expected_improvement)
standardize = jax.jit(bo.standardize, static_argnums=2)
N, M = 9, 50
_phi = jax.jit(lambda space, u: space.phi(u))


def _host(tree):
    """Arrays as NumPy: indexing a device array compiles a small program per shape."""
    return jax.device_get(tree)


# ----------------------------------------------------------------------------------------------
# A NumPy reference GP (float64, explicit inverse) and EI (math.erf)


def _np_gp(x, y, xs, ls, diag):
    def k(a, b):
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
        return np.exp(-0.5 * d2 / ls**2)

    kinv = np.linalg.inv(k(x, x) + diag * np.eye(len(x)))
    ks = k(xs, x)
    mean = ks @ kinv @ y
    var = 1.0 - np.einsum("ij,jk,ik->i", ks, kinv, ks)
    return mean, np.sqrt(np.maximum(var, 0.0))


def _np_ei(mean, std, best, xi):
    out = []
    for m, s in zip(mean, std):
        imp = m - best - xi
        z = imp / s
        cdf = 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))
        pdf = math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
        out.append(imp * cdf + s * pdf)
    return np.array(out)


def test_posterior_mean_interpolates_the_observations(rng, x64):
    x = rng.uniform(-1, 1, (N, 2))
    y = rng.normal(size=N)
    gp = fit_gp(jnp.asarray(x), jnp.asarray(y), np.ones(N, bool), 0.4, 1e-10)
    # at the observations (the first N of M query points; the others only fill the shape)
    mean, std = posterior(gp, jnp.asarray(np.concatenate([x, rng.uniform(-1, 1, (M - N, 2))])))
    np.testing.assert_allclose(np.asarray(mean)[:N], y, atol=1e-6)
    np.testing.assert_allclose(np.asarray(std)[:N], 0.0, atol=1e-4)


def test_posterior_mean_interpolates_in_float32_with_the_default_jitter(rng):
    x = rng.uniform(-1, 1, (7, 2)).astype(np.float32)
    y = rng.normal(size=7).astype(np.float32)
    diag = 1e-10 + bo.default_jitter(jnp.float32)
    gp = fit_gp(jnp.asarray(x), jnp.asarray(y), np.ones(7, bool), 0.4, diag)
    mean, _ = posterior(gp, jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(mean), y, atol=1e-3)


def test_posterior_and_ei_match_a_numpy_reference(rng, x64):
    x = rng.uniform(-1, 1, (N, 2))
    y = np.sin(3 * x[:, 0]) + x[:, 1] ** 2
    xs = rng.uniform(-1, 1, (M, 2))
    ls, diag = 0.5, 1e-6
    gp = fit_gp(jnp.asarray(x), jnp.asarray(y), np.ones(N, bool), ls, diag)
    mean, std = posterior(gp, jnp.asarray(xs))
    ref_mean, ref_std = _np_gp(x, y, xs, ls, diag)
    np.testing.assert_allclose(np.asarray(mean), ref_mean, atol=1e-8)
    np.testing.assert_allclose(np.asarray(std), ref_std, atol=1e-7)
    best, xi = float(y.max()), 0.01  # Python floats, as in the call below (one program for both)
    ei = expected_improvement(jnp.asarray(ref_mean), jnp.asarray(ref_std), best, xi)
    np.testing.assert_allclose(np.asarray(ei), _np_ei(ref_mean, ref_std, best, xi), rtol=1e-10, atol=1e-14)
    # EI with zero uncertainty is the plain improvement (the two cases, repeated to the shape above)
    ei0 = expected_improvement(jnp.asarray(np.resize([1.5, 0.5], M)), np.zeros(M), 1.0, 0.1)
    np.testing.assert_allclose(np.asarray(ei0), np.resize([0.4, 0.0], M))


def test_masked_buffer_gives_the_gp_of_the_valid_rows(rng, x64):
    x = rng.uniform(-1, 1, (N, 2))
    y = rng.normal(size=N)
    mask = np.array([1, 1, 0, 1, 0, 1, 1, 0, 0], bool)
    x_garbage = np.where(mask[:, None], x, 123.0)
    xs = rng.uniform(-1, 1, (M, 2))
    gp = fit_gp(jnp.asarray(x_garbage), jnp.asarray(np.where(mask, y, 7.0)), jnp.asarray(mask), 0.3, 1e-8)
    mean, std = posterior(gp, jnp.asarray(xs))
    ref_mean, ref_std = _np_gp(x[mask], y[mask], xs, 0.3, 1e-8)
    np.testing.assert_allclose(np.asarray(mean), ref_mean, atol=1e-7)
    np.testing.assert_allclose(np.asarray(std), ref_std, atol=1e-6)


def test_standardize_with_and_without_a_floor(rng, x64):
    y = rng.normal(size=10) * 3.0
    mask = np.arange(10) < 8
    out = np.asarray(standardize(jnp.asarray(y), jnp.asarray(mask)))
    v = y[mask]
    np.testing.assert_allclose(out[mask], (v - v.mean()) / v.std(), atol=1e-12)
    np.testing.assert_array_equal(out[~mask], 0.0)
    out = np.asarray(standardize(jnp.asarray(y), jnp.asarray(mask), 0.75))
    f = np.maximum(v, np.quantile(v, 0.75))
    np.testing.assert_allclose(out[mask], (f - f.mean()) / f.std(), atol=1e-12)


def test_paper_lengthscale_units():
    # 0.12 rad of phi; one action unit of the circle's PhiSpace is pi/4 - eps rad
    space = jm.problems.paper("circle").space
    assert float(space.length_scale()) == pytest.approx(0.12 / (math.pi / 4 - 1e-3), rel=1e-6)
    assert float(jm.BoxSpace().length_scale()) == pytest.approx(0.15298, abs=1e-5)


# ----------------------------------------------------------------------------------------------
# The method


def test_circle_recovers_45_degrees_at_the_paper_budget_with_honest_counts(counting):
    prob = jm.problems.paper("circle")
    res = _host(core.solve_seeds(bo.build(bo.BOConfig()), counting(prob), core.keys_from_seeds(range(8))))
    calls = counting.calls()
    assert res.n_evals == 45 == get_method("bo").default_budget
    # 8 seeds x (45 counted evaluations + 1 uncounted GREEDY evaluation by the driver)
    assert len(calls) == 8 * (res.n_evals + 1)
    phi = np.degrees(np.asarray(_phi(prob.space, res.best_action)))
    np.testing.assert_allclose(phi, 45.0, atol=0.05)
    # after the 5 uniform initial points, every evaluation is a point of the 2,000-point grid
    grid = np.linspace(-1.0, 1.0, 2000)
    on_grid = np.min(np.abs(calls[:, :1] - grid[None, :]), axis=1) < 1e-6
    assert on_grid.sum() >= 8 * 40
    # GREEDY is the best observed point
    np.testing.assert_array_equal(res.greedy_action, res.best_action)


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_box_within_1e3_of_the_optimum(name):
    prob = jm.problems.paper(name)
    # the float64 dense-grid optimum at ground_truth's default settings (stored with the package,
    # recomputed by test_ground_truth.py: no search here)
    optimum = ground_truth.optimum(prob, x64=True).reward
    res = _host(jm.optimize("bo", prob, seeds=range(6)))  # the paper's budget: 5 + 40 evaluations
    assert res.n_evals == 45
    gap = optimum - res.best_reward
    assert np.all(gap <= 1e-3) and np.all(gap >= -1e-6)
    # theta2 is held at the centre (dims="effective")
    np.testing.assert_array_equal(res.best_action[:, 2], 0.0)
    # the same key gives identical results; other keys differ
    again = _host(jm.optimize("bo", prob, seeds=range(6)))
    chex.assert_trees_all_equal(res, again)
    assert len({float(r) for r in res.best_reward}) > 1


def test_a_budget_beyond_the_buffer_replaces_the_worst_observation():
    prob = jm.problems.paper("circle")
    res = _host(jm.optimize("bo", prob, seeds=(0, 1), budget=30, n_init=3, n_iter=7))  # buffer of 10
    assert res.n_evals == 30
    assert np.all(np.isfinite(res.rewards))
    np.testing.assert_array_equal(res.best_reward, res.rewards.max(axis=1))
    assert np.all(res.best_reward > 0.999)


def test_a_budget_within_the_initial_points_evaluates_the_first_of_them():
    prob = jm.problems.paper("ellipse")
    full = _host(jm.optimize("bo", prob, seeds=(0, 1)))
    short = _host(jm.optimize("bo", prob, seeds=(0, 1), budget=3))  # n_init = 5: no EI step
    assert short.n_evals == 3
    np.testing.assert_array_equal(short.rewards, full.rewards[:, :3])
    np.testing.assert_array_equal(short.best_reward, full.rewards[:, :3].max(axis=1))


@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(n_init=0), ValueError, "n_init must be >= 1, got 0"),
        (dict(n_iter=2.5), TypeError, "n_iter must be an integer, got 2.5"),
        (dict(lengthscale=-0.1), ValueError, r"lengthscale must be finite and > 0, got -0.1"),
        (dict(noise=-1.0), ValueError, r"noise must be finite and >= 0, got -1.0"),
        (dict(jitter=float("nan")), ValueError, r"jitter must be finite and >= 0, got nan"),
        (dict(xi=-0.01), ValueError, r"xi must be finite and >= 0, got -0.01"),
        (dict(n_local=-1), ValueError, "n_local must be >= 0, got -1"),
        (dict(floor_quantile=1.5), ValueError, r"floor_quantile must be .*\[0, 1\], 'auto' or None, got 1.5"),
        (dict(floor_quantile="high"), ValueError, r"floor_quantile .* got 'high'"),
        (dict(dims="some"), ValueError, "unknown dims 'some'; accepted: 'effective', 'all'"),
        (dict(kernel="matern"), TypeError, "accepted: n_init, n_iter, lengthscale"),
    ],
)
def test_config_errors_name_the_field_and_value(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        get_method("bo", **kw)


def test_defaults_are_the_papers_except_xi():
    c = bo.BOConfig()
    assert (c.n_init, c.n_iter, c.noise, c.n_candidates) == (5, 40, 1e-10, 2000)
    assert c.lengthscale is None and c.xi == 0.0  # the paper's xi = 0.01 is one override away
    assert bo.floor_quantile(c, 1) is None and bo.floor_quantile(c, 2) == 0.75
