"""CMA-ES: the paper's problems against dense-grid optima, and the internals against a second
implementation of Hansen's tutorial, quadratics and a neutral (flat) direction."""

import functools
import math

import chex
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.methods import cmaes, core, get_method
from jaxmorph.methods.core import from_ask_tell


def _host(tree):
    """Arrays as NumPy: indexing or slicing a device array compiles a small program per shape."""
    return jax.device_get(tree)


#: ``repair`` compiled (eagerly, each of its operations would compile a program of its own).
_repair = jax.jit(cmaes.repair, static_argnums=1)


@pytest.fixture(scope="module")
def truth(paper_truth):
    """The float64 dense-grid optima (conftest.py: independent of every method)."""
    return paper_truth


# ----------------------------------------------------------------------------------------------
# The paper's problems at the paper's budget.


@pytest.fixture(scope="module")
def circle64():
    """The circle at the paper's budget, 5 seeds, in float64 (also the float64 front-door test)."""
    with jax.enable_x64(True):
        return _host(jm.optimize("cmaes", jm.problems.paper("circle"), seeds=range(5)))


def test_circle_recovers_45_degrees(circle64):
    res = circle64
    assert res.n_evals == 720
    assert res.best_reward.dtype == res.best_action.dtype == res.curve.dtype == jnp.float64
    eps = float(jm.problems.paper("circle").space.eps)
    for actions in (res.best_action, res.greedy_action):
        phi = np.degrees(np.pi / 4 + (np.pi / 4 - eps) * np.asarray(actions)[:, 0])
        np.testing.assert_array_less(np.abs(phi - 45.0), 0.05)


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_paper_problems_within_1e5_of_the_dense_grid(truth, reward64, name):
    res = jm.optimize("cmaes", jm.problems.paper(name), seeds=range(5))  # float32
    assert res.n_evals == 720 and res.best_reward.dtype == jnp.float32
    for actions in (res.best_action, res.greedy_action):
        gap = truth[name] - reward64(name, actions)
        np.testing.assert_array_less(gap, 1e-5)


def test_seeds_equal_single_calls(circle64):
    # A reduction may round differently at another batch size (1 ulp), and where rewards tie to
    # an ulp (sin 2 phi is flat at its top: for |phi - 45 deg| < 1e-8 rad in float64) that can
    # flip a ranking, so runs agree to 1e-7, far below every tolerance above. (In float32 the
    # ties start at 1e-4 rad, within the paper's budget.)
    with jax.enable_x64(True):
        prob = jm.problems.paper("circle")
        for s in range(5):
            one = _host(jm.optimize("cmaes", prob, seeds=(s,)))
            chex.assert_trees_all_close(
                jax.tree_util.tree_map(lambda x: x[s], circle64),
                jax.tree_util.tree_map(lambda x: x[0], one),
                atol=1e-7,
                rtol=0,
            )


def test_same_key_identical_and_other_keys_differ(circle64):
    with jax.enable_x64(True):
        again = _host(jm.optimize("cmaes", jm.problems.paper("circle"), keys=core.keys_from_seeds(range(5))))
    chex.assert_trees_all_equal(circle64, again)
    assert not np.array_equal(again.rewards[0], again.rewards[1])


# ----------------------------------------------------------------------------------------------
# Configuration.


@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(popsize=1), ValueError, r"popsize must be >= 2, got 1"),
        (dict(popsize=12.0), TypeError, r"popsize must be an integer, got 12.0"),
        (dict(mu=13), ValueError, r"mu must be <= popsize=12, got 13"),
        (dict(mu=0), ValueError, r"mu must be >= 1, got 0"),
        (dict(generations=0), ValueError, r"generations must be >= 1, got 0"),
        (dict(sigma_init=-0.1), ValueError, r"sigma_init must be finite and > 0, got -0.1"),
        (dict(sigma_min=float("nan")), ValueError, r"sigma_min must be finite and > 0, got nan"),
        (dict(sigma_min=0.6), ValueError, r"sigma_min must be < sigma_max, got sigma_min=0.6, sigma_max=0.5"),
        (dict(sigma_init=0.7, sigma_max=0.6), ValueError, r"sigma_init must lie in .* got 0.7"),
        (dict(sigma_max="big"), TypeError, r"sigma_max must be a real number, got 'big'"),
        (dict(elitist="yes"), TypeError, r"elitist must be a bool, got 'yes'"),
        (dict(active=1), TypeError, r"active must be a bool, got 1"),
        (dict(bounds="wrap"), ValueError, r"unknown bounds 'wrap'; accepted: 'clip', 'reflect'"),
        (dict(max_condition=0.5), ValueError, r"max_condition must be finite and > 1, got 0.5"),
    ],
)
def test_config_errors_name_the_field_and_value(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        cmaes.CMAESConfig(**kw)
    with pytest.raises(exc, match=msg):
        get_method("cmaes", **kw)


def test_defaults_are_the_papers():
    m = get_method("cmaes")
    c = m.config
    assert (c.popsize, c.n_parents, c.generations) == (12, 6, 60)
    assert m.default_budget == 720 and m.evals_per_step == 12 and m.init_evals == 0
    assert (c.sigma_init, c.sigma_min, c.sigma_max, c.elitist, c.bounds) == (0.2, 1e-4, 0.5, True, "clip")
    assert core.n_steps_for_budget(m, 100) == 8  # budgets are never exceeded


# ----------------------------------------------------------------------------------------------
# Internals.


@pytest.mark.parametrize("n", [1, 2, 3, 10])
def test_strategy_parameters_follow_the_tutorial(n):
    lam, mu = 12, 6
    st = cmaes.strategy(n, lam, mu, active=True)
    # Hansen's tutorial, Table 1, written out again
    wp = np.array([math.log((lam + 1) / 2) - math.log(i) for i in range(1, lam + 1)])
    mueff = sum(wp[:mu]) ** 2 / sum(wp[:mu] ** 2)
    mueff_neg = sum(wp[mu:]) ** 2 / sum(wp[mu:] ** 2)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + 2 * mueff / 2))
    cs = (mueff + 2) / (n + mueff + 5)
    ds = 1 + 2 * max(0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    amin = min(1 + c1 / cmu, 1 + 2 * mueff_neg / (mueff + 2), (1 - c1 - cmu) / (n * cmu))
    np.testing.assert_allclose(
        [st.mueff, st.c_1, st.c_mu, st.c_sigma, st.d_sigma, st.c_c],
        [mueff, c1, cmu, cs, ds, cc], rtol=1e-12,
    )
    np.testing.assert_allclose(st.weights[:mu], wp[:mu] / wp[:mu].sum(), rtol=1e-12)
    np.testing.assert_allclose(st.weights[mu:], amin * wp[mu:] / np.abs(wp[mu:]).sum(), rtol=1e-12)
    assert np.all(np.diff(st.weights) < 0)
    # E||N(0, I)||, against a Monte-Carlo estimate
    z = np.random.default_rng(0).standard_normal((200_000, n))
    np.testing.assert_allclose(st.chi_n, np.linalg.norm(z, axis=1).mean(), rtol=5e-3)
    # without active CMA the worst lambda - mu samples get no weight
    assert np.all(cmaes.strategy(n, lam, mu, active=False).weights[mu:] == 0)


def _random_state(rng, n, dtype=jnp.float64, lam=12):
    a = rng.standard_normal((n, n))
    cov = a @ a.T / n + 0.3 * np.eye(n)
    w, v = np.linalg.eigh(cov)
    mean = rng.uniform(-0.3, 0.3, n)
    samples = mean + 0.3 * rng.standard_normal((lam, n))
    samples[:3, 0] = [1.3, -1.25, 1.1]  # a few outside the box
    # NumPy leaves (the compiled ask and tell take them as they take device arrays; converting
    # each on the device would compile a small program per dtype)
    return cmaes.CMAESState(
        mean=np.asarray(mean, dtype),
        sigma=np.asarray(0.3, dtype),
        cov=np.asarray(cov, dtype),
        eigvecs=np.asarray(v, dtype),
        eigvals=np.asarray(w, dtype),
        p_sigma=np.asarray(rng.standard_normal(n) * 0.5, dtype),
        p_c=np.asarray(rng.standard_normal(n) * 0.1, dtype),
        generation=np.asarray(3, np.int32),
        best_x=np.asarray(rng.uniform(-0.5, 0.5, n), dtype),
        best_r=np.asarray(0.9, dtype),
        samples=np.asarray(samples, dtype),
    )


def _reference_tell(state, r, active, elitist, bounds, lam=12, mu=6):
    """One generation of the tutorial's CMA-ES in plain numpy (maximisation), with the documented
    bound handling and elitism; the samples are ``state.samples``."""
    s = {k: np.asarray(v, np.float64) for k, v in state._asdict().items()}
    x = s["samples"]
    n = x.shape[1]
    m, sigma, C = s["mean"], float(s["sigma"]), s["cov"]
    w, B = np.linalg.eigh(C)
    Cis = B @ np.diag(w**-0.5) @ B.T
    wp = np.log((lam + 1) / 2) - np.log(np.arange(1, lam + 1))
    mueff = wp[:mu].sum() ** 2 / (wp[:mu] ** 2).sum()
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    cs = (mueff + 2) / (n + mueff + 5)
    ds = 1 + 2 * max(0, np.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    chi = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    weights = np.zeros(lam)
    weights[:mu] = wp[:mu] / wp[:mu].sum()
    if active:
        mneg = wp[mu:].sum() ** 2 / (wp[mu:] ** 2).sum()
        a = min(1 + c1 / cmu, 1 + 2 * mneg / (mueff + 2), (1 - c1 - cmu) / (n * cmu))
        weights[mu:] = a * wp[mu:] / np.abs(wp[mu:]).sum()
    ys = [(xi - m) / sigma for xi in x]
    rs = list(r)
    if elitist:  # the documented elitism: the elite's step, shortened to a Mahalanobis length
        ye = (s["best_x"] - m) / sigma
        limit = np.sqrt(n) + 2 * n / (n + 2)
        ye = ye * min(1.0, limit / np.linalg.norm(Cis @ ye))
        ys.append(ye)
        rs.append(float(s["best_r"]))
    order = sorted(range(len(rs)), key=lambda i: -rs[i])[:lam]
    Y = np.array([ys[i] for i in order])
    yw = weights[:mu] @ Y[:mu]
    mean = m + sigma * yw
    if bounds == "clip":
        mean = np.clip(mean, -1, 1)
        yw = (mean - m) / sigma
    ps = (1 - cs) * s["p_sigma"] + np.sqrt(cs * (2 - cs) * mueff) * Cis @ yw
    g = int(s["generation"]) + 1
    hs = np.linalg.norm(ps) / np.sqrt(1 - (1 - cs) ** (2 * g)) < (1.4 + 2 / (n + 1)) * chi
    pc = (1 - cc) * s["p_c"] + hs * np.sqrt(cc * (2 - cc) * mueff) * yw
    wc = np.array([wi if wi >= 0 else wi * n / np.sum((Cis @ yi) ** 2) for wi, yi in zip(weights, Y)])
    dh = (1 - hs) * cc * (2 - cc)
    C = (1 + c1 * dh - c1 - cmu * weights.sum()) * C + c1 * np.outer(pc, pc) + cmu * sum(
        wi * np.outer(yi, yi) for wi, yi in zip(wc, Y)
    )
    sigma = sigma * np.exp(cs / ds * (np.linalg.norm(ps) / chi - 1))
    return dict(mean=mean, sigma=sigma, cov=C, p_sigma=ps, p_c=pc)


def _reflect_reference(v):
    v = float(v)
    while abs(v) > 1:
        v = 2.0 - v if v > 1 else -2.0 - v
    return v


@pytest.mark.parametrize(
    "bounds, active, elitist",
    [("clip", True, True), ("reflect", False, False)],  # the defaults, and every option flipped
)
def test_one_generation_matches_a_numpy_implementation(bounds, active, elitist):
    rng = np.random.default_rng(1 + 2 * active + elitist)
    n = 3
    fns = cmaes.ask_tell(cmaes.CMAESConfig(active=active, elitist=elitist, bounds=bounds))
    prob = jm.problems.paper("ellipse")
    r = rng.standard_normal(12)
    with jax.enable_x64(True):
        state = _random_state(rng, n)
        if elitist:  # an elite mean and far: its step is shortened
            state = state._replace(best_x=np.asarray([0.9, 0.95, -1.2]), best_r=np.asarray(0.7))
        x = np.asarray(state.samples)
        assert np.any(np.abs(x) > 1)  # some samples need repair
        actions = np.clip(x, -1, 1) if bounds == "clip" else np.vectorize(_reflect_reference)(x)
        tell = jax.jit(lambda s, a, r: fns.tell(s, a, r, None, prob))
        new = tell(state, jnp.asarray(actions), jnp.asarray(r))
    ref = _reference_tell(state, r, active, elitist, bounds)
    for k, v in ref.items():
        np.testing.assert_allclose(np.asarray(getattr(new, k)), v, rtol=1e-10, atol=1e-13, err_msg=k)
    # the stored eigendecomposition is that of the new covariance
    V, w = np.asarray(new.eigvecs), np.asarray(new.eigvals)
    np.testing.assert_allclose((V * w) @ V.T, ref["cov"], atol=1e-13)
    # the elite is the (unrepaired) sample of the best evaluation so far
    best_r0 = float(state.best_r)
    i = int(np.argmax(r))
    expect = x[i] if r[i] > best_r0 else np.asarray(state.best_x)
    np.testing.assert_array_equal(np.asarray(new.best_x), expect)
    assert float(new.best_r) == max(best_r0, r.max())
    if bounds == "clip":
        assert np.all(np.abs(np.asarray(new.mean)) <= 1)


def test_samples_have_covariance_sigma2_C_and_are_repaired():
    rng = np.random.default_rng(5)
    fns = cmaes.ask_tell(cmaes.CMAESConfig(popsize=40_000))
    state = _random_state(rng, 3, jnp.float32, lam=40_000)._replace(
        mean=np.zeros(3, np.float32), sigma=np.float32(0.05))
    prob = jm.problems.paper("ellipse")
    ask = jax.jit(lambda s, k: fns.ask(s, k, prob))
    k0, k1 = np.asarray(core.keys_from_seeds([0, 1]))  # jax.random.PRNGKey(0) and (1), made on the host
    x, new = _host(ask(state, k0))
    assert x.shape == (40_000, 3) and np.max(np.abs(x)) < 1.0  # far from the bounds: unclipped
    np.testing.assert_array_equal(new.samples, x)
    emp = np.cov(np.asarray(x, np.float64).T)
    C = 0.05**2 * np.asarray(state.cov, np.float64)
    np.testing.assert_allclose(emp, C, rtol=0, atol=0.04 * np.abs(C).max())  # ~5 standard errors
    # far from the centre, samples are repaired into the box
    x, new = _host(ask(state._replace(mean=np.asarray([0.99, -0.99, 0.0], np.float32)), k1))
    assert np.max(np.abs(x)) <= 1.0 < np.max(np.abs(new.samples))


@flax.struct.dataclass
class Quadratic:
    """``-(x - c)^T H (x - c)`` on the action box: a minimal problem (``dim`` and a call)."""

    c: jax.Array
    H: jax.Array

    @property
    def dim(self) -> int:
        return jnp.shape(self.c)[0]

    def __call__(self, a):
        d = a - jnp.asarray(self.c)
        return -jnp.einsum("...i,ij,...j->...", d, jnp.asarray(self.H), d)


@functools.lru_cache(maxsize=None)
def _runner(config, generations, x64):
    """Jitted ``(problem, keys) -> (states, best reward per generation)``, one compile per config."""
    m = from_ask_tell("cmaes", *cmaes.ask_tell(config), config.popsize)

    def run(prob, key):
        s, _ = m.init(key, prob)

        def body(s, k):
            s, ev = m.step(s, k, prob)
            return s, (s, jnp.max(ev.rewards))

        return jax.lax.scan(body, s, jax.random.split(key, generations))[1]

    return jax.jit(jax.vmap(run, in_axes=(None, 0)))


def _trajectory(config, prob, seeds, generations):
    """``(states, best reward per generation)`` of every seed, as NumPy (slicing device arrays
    would compile a program per slice)."""
    keys = core.keys_from_seeds(seeds)  # jax.random.PRNGKey(seed) for each, made on the host
    return _host(_runner(config, generations, bool(jax.config.read("jax_enable_x64")))(prob, keys))


#: The internals run in float64 on 3-D quadratics for 300 generations with no floor on sigma,
#: so that they share one compiled loop.
_DEEP = cmaes.CMAESConfig(sigma_min=1e-12)
_GENS = 300


def _rotated_hessian_with_a_flat_axis():
    th = np.pi / 6
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    H = np.zeros((3, 3))
    H[:2, :2] = rot @ np.diag([1.0, 100.0]) @ rot.T  # axis 3 is flat, like theta2
    return H, rot


def test_covariance_learns_the_inverse_hessian():
    H, rot = _rotated_hessian_with_a_flat_axis()
    c = np.array([0.2, -0.1, 0.0])
    Hi = np.linalg.inv(H[:2, :2])
    target = Hi / np.trace(Hi)
    with jax.enable_x64(True):
        states, _ = _trajectory(_DEEP, Quadratic(c, H), range(5), _GENS)
    C = np.asarray(states.cov[:, 40:60, :2, :2])  # (seed, generation, 2, 2), well into the run
    shape = C / np.trace(C, axis1=-2, axis2=-1)[..., None, None]
    err = np.linalg.norm(shape - target, axis=(-2, -1)) / np.linalg.norm(target)
    assert np.median(err) < 0.1, np.median(err)
    # within that block, the long axis is the Hessian's flat direction
    w, v = np.linalg.eigh(C[:, -1])
    assert np.all(np.abs(v[:, :, -1] @ rot[:, 0]) > 0.98)
    assert np.all(np.linalg.norm(np.asarray(states.mean[:, 100, :2]) - c[:2], axis=-1) < 1e-10)


def test_a_flat_axis_stays_numerically_sound():
    # the third axis never enters the reward (like theta2): 300 generations must not blow up C
    H, _ = _rotated_hessian_with_a_flat_axis()
    with jax.enable_x64(True):
        states, _ = _trajectory(_DEEP, Quadratic(np.array([0.2, -0.1, 0.0]), H), range(5), _GENS)
    _check_sound(states, 1e14, sigma_min=2e-12)


def _check_sound(states, max_cond, sigma_min):
    for leaf in jax.tree_util.tree_leaves(states):
        assert np.all(np.isfinite(np.asarray(leaf)))
    w = np.asarray(states.eigvals, np.float64)
    sig = np.asarray(states.sigma, np.float64)
    cond = w.max(-1) / w.min(-1)
    assert np.all(cond <= max_cond * (1 + 1e-4)) and cond.max() > 1e3  # the guard was needed
    assert np.all((sig >= sigma_min * (1 - 1e-6)) & (sig <= 1.0 * (1 + 1e-6)))
    std = sig[..., None] * np.sqrt(w)
    eps = np.finfo(np.asarray(states.cov).dtype).eps
    assert np.all(std <= 1.0 * (1 + 1e-5)) and np.all(std >= 2 * eps * (1 - 1e-3))
    # C is symmetric positive definite and matches its stored eigendecomposition
    C = np.asarray(states.cov[:, -1], np.float64)
    V = np.asarray(states.eigvecs[:, -1], np.float64)
    np.testing.assert_allclose(C, np.swapaxes(C, -1, -2), rtol=0, atol=0)
    np.testing.assert_allclose(C, np.einsum("sij,sj,skj->sik", V, w[:, -1], V), rtol=0,
                               atol=1e-5 * np.abs(C).max())
    assert np.all(w > 0)


def test_the_sphere_converges_fast_and_stays_round():
    c = np.array([0.3, -0.2, 0.1])
    with jax.enable_x64(True):
        states, best = _trajectory(_DEEP, Quadratic(c, np.eye(3)), range(5), _GENS)
    dist = np.linalg.norm(np.asarray(states.mean) - c, axis=-1)  # (seed, generation)
    # log-linear convergence: 720 evaluations take the mean from 0.37 to below 1e-6 ...
    assert np.all(dist[:, 59] < 1e-6), dist[:, 59]
    # ... at a steady rate: at least 5 orders of magnitude from generation 20 to 80
    assert np.all(dist[:, 79] < 1e-5 * dist[:, 19])
    w = np.asarray(states.eigvals[:, 20:80])
    assert np.all(w.max(-1) / w.min(-1) < 10)
    assert np.all(-np.asarray(best[:, 79]) < 1e-14)


def test_an_optimum_on_the_faces_of_the_box():
    # the unconstrained optimum (1.5, -2, 0.5) lies outside: the box's best point is (1, -1, 0.5)
    target = np.array([1.0, -1.0, 0.5])
    config = _DEEP  # bounds="clip" ("reflect" at a face: the next test, and the numpy check)
    with jax.enable_x64(True):
        prob = Quadratic(np.array([1.5, -2.0, 0.5]), np.eye(3))
        states, best = _trajectory(config, prob, range(5), _GENS)
        d = target - prob.c
        f_star = -float(d @ prob.H @ d)  # the quadratic at the box's best point, in NumPy
        recommend = jax.jit(jax.vmap(jax.vmap(lambda s: cmaes.ask_tell(config).recommend(s, prob))))
        rec = np.asarray(recommend(states))  # (seed, generation, 3)
    gap = f_star - np.maximum.accumulate(np.asarray(best), axis=1)
    assert np.all(gap[:, 149] < 1e-8), gap[:, 149]
    np.testing.assert_allclose(rec[:, 149], np.broadcast_to(target, (5, 3)), atol=1e-4)
    assert np.all(np.abs(rec) <= 1.0)
    assert np.all(np.abs(np.asarray(states.mean)) <= 1.0)  # the mean itself never leaves the box


def test_theta2_on_the_paper_ellipse_in_float32_with_reflection(truth, reward64):
    # 500 generations (8x the paper's) in float32, where a blown-up C would show first; with
    # bounds="reflect", whose mean is free to leave the box (it stands for its reflection)
    config = cmaes.CMAESConfig(bounds="reflect")
    states, _ = _trajectory(config, jm.problems.paper("ellipse"), range(5), 500)
    assert states.mean.dtype == states.cov.dtype == states.sigma.dtype == jnp.float32
    _check_sound(states, 1e6, sigma_min=2e-4)
    rec = np.asarray(_repair(states.mean, "reflect"))  # (seed, generation, 3)
    assert np.all(np.abs(rec) <= 1)
    assert np.all(truth["ellipse"] - reward64("ellipse", rec[:, 59]) < 1e-5)  # the paper's budget
    assert np.all(truth["ellipse"] - reward64("ellipse", rec[:, -1]) < 1e-5)


def test_bounds_repair():
    x = np.array([-5.5, -3.0, -1.5, -1.0, -0.2, 0.0, 0.7, 1.0, 1.3, 2.5, 3.5, 7.25])
    np.testing.assert_allclose(_repair(jnp.asarray(x), "clip"), np.clip(x, -1, 1))
    np.testing.assert_allclose(
        _repair(jnp.asarray(x), "reflect"), [_reflect_reference(v) for v in x], atol=1e-6
    )
