"""Robust designs (jaxmorph.robust) against independent facts.

* the yield of a circle centred at the base under Gaussian length errors: ``Phi((mu1 + mu2 - R) /
  sqrt(sigma1^2 + sigma2^2))`` (the inner edge far away); under a Gaussian base error only, the
  Rayleigh law ``1 - exp(-m^2 / (2 sigma^2))`` of the base's distance against the outer margin m;
* zero tolerance is the nominal problem: its rewards and its dense-grid optimum;
* the sampled mean against Gauss-Hermite quadrature; quadrature against Gaussian moments of a
  polynomial (exact up to degree 2m - 1, not beyond);
* CVaR and worst case against NumPy on the nominal rewards of designs perturbed here;
* the sensitivity against central finite differences of the terms in float64.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

import jaxmorph as jm
from jaxmorph import ground_truth
from jaxmorph.cell import ArmSpace
from jaxmorph.robust import RobustProblem, Tolerances, parameter_names, robust_terms, sensitivity

rewards = jax.jit(lambda prob, a: prob(a))
# the rewards of several problems at the same actions, in one program (what they share is computed once)
rewards_of_each = jax.jit(lambda probs, a: [prob(a) for prob in probs])
# the rewards of designs (the space's design vectors), through their actions
rewards_of_designs = jax.jit(lambda prob, d: prob(prob.space.from_design(d)))
# the terms and the reward of a design, through its action
terms_of_design = jax.jit(lambda prob, d: (prob.terms(prob.space.from_design(d)), prob(prob.space.from_design(d))))
_from_design = jax.jit(lambda space, d: space.from_design(d))
built = jax.jit(lambda rp, d: rp.built(d))


def ellipse(n_points=60, **kw):
    return jm.Problem(jm.Ellipse(0.40, 0.25), jm.BoxSpace(), kind="hybrid", n_points=n_points, **kw)


def action_of(problem, design):
    with jax.enable_x64(True):
        return np.asarray(_from_design(problem.space, np.asarray(design, np.float64)), np.float64)


# ----------------------------------------------------------------------------------------------
# Yield against closed forms


def test_yield_of_a_circle_under_length_errors_is_the_normal_cdf_of_the_outer_margin():
    R, mu, sig = 0.40, np.array([0.25, 0.152]), np.array([1.0e-3, 1.5e-3])
    prob = jm.Problem(jm.Circle(R), jm.BoxSpace(), kind="hybrid", n_points=36)
    rp = RobustProblem(prob, Tolerances(lengths=sig), statistic="yield", n_samples=4096, seed=3)
    design = np.array([mu[0], mu[1], 1.0])
    out = robust_terms(design, rp, of="design")
    assert abs(mu[0] - mu[1]) < R - 20 * sig.max()  # the inner edge never binds
    expected = norm.cdf((mu.sum() - R) / math.hypot(*sig))
    assert 0.5 < expected < 0.95
    assert abs(out["yield"] - expected) < 4 * out["yield_se"]
    assert out["yield_se"] == pytest.approx(math.sqrt(out["yield"] * (1 - out["yield"]) / 4096))
    # the robust reward is the same number, in the problem's float32
    assert float(rewards(rp, action_of(prob, design).astype(np.float32))) == pytest.approx(out["yield"], abs=2e-3)


def test_yield_under_a_base_error_is_rayleigh_also_for_a_fixed_base_on_the_fast_path():
    # the base is fixed at the origin in the space (the fast path scores radii about the origin),
    # but the built base lands elsewhere: the farthest path point is then R + |b|.
    R, margin, sig = 0.40, 1.5e-3, 1.0e-3
    prob = jm.Problem(jm.Circle(R), jm.ArmSpace(), kind="hybrid", n_points=720)
    assert prob.space.fast_path and 2 not in prob.space.free
    rp = RobustProblem(prob, Tolerances(base=sig), statistic="yield", n_samples=2048, seed=1)
    design = np.array([0.25, 0.15 + margin, 0.0, 0.0, 0.0, 0.0, 0.0])
    out = robust_terms(design, rp, of="design")
    expected = 1 - math.exp(-margin**2 / (2 * sig**2))
    assert abs(out["yield"] - expected) < 4 * out["yield_se"]
    assert out["nominal_yield"] == 1.0


# ----------------------------------------------------------------------------------------------
# Zero tolerance is the nominal problem


def test_tiny_tolerance_recovers_the_nominal_rewards_and_optimum():
    prob = ellipse(40)
    rp = RobustProblem(prob, Tolerances(lengths=1e-10), n_samples=2)
    acts = np.random.default_rng(0).uniform(-0.9, 0.9, (16, 3))
    with jax.enable_x64(True):
        robust, nominal = rewards_of_each((rp, prob), jnp.asarray(acts))
        np.testing.assert_allclose(np.asarray(robust), np.asarray(nominal), rtol=0, atol=1e-8)
    # a 17 x 17 initial grid, the size of the refinement windows: one compiled block shape per problem
    gt_nom = ground_truth.optimum(prob, resolution=17, x64=True)
    gt_rob = ground_truth.optimum(rp, resolution=17, x64=True)
    assert gt_rob.reward == pytest.approx(gt_nom.reward, abs=1e-8)
    np.testing.assert_allclose(gt_rob.design, gt_nom.design, atol=1e-6)


# ----------------------------------------------------------------------------------------------
# Sample against quadrature, quadrature against moments


def test_sampled_mean_agrees_with_gauss_hermite_quadrature():
    prob = ellipse(60)
    tol = Tolerances(lengths=(4e-3, 3e-3))
    design = np.array([0.30, 0.14, 1.0])
    sample = robust_terms(design, RobustProblem(prob, tol, n_samples=2048, seed=5), of="design")
    quad = robust_terms(design, RobustProblem(prob, tol, method="quadrature", nodes=8), of="design")
    assert quad["n_evals"] == 64 and quad["degree"] == 15
    assert abs(sample["mean"] - quad["mean"]) < 4 * sample["mean_se"]
    assert sample["mean"] != quad["mean"]


def test_quadrature_integrates_polynomials_of_the_parameters_exactly_to_its_degree():
    mu, s = np.array([0.3, 0.15]), np.array([0.02, 0.01])
    rp = RobustProblem(ellipse(), Tolerances(lengths=s), method="quadrature", nodes=3)  # degree 5 per parameter
    with jax.enable_x64(True):
        arms, w = (np.asarray(v) for v in built(rp, np.array([mu[0], mu[1], 1.0])))  # sliced in NumPy, not op by op
    x, y = arms[:, 0], arms[:, 1]
    assert np.all(arms[:, 2] == 1.0)  # theta2 untouched

    def m(k, mu, s):  # Gaussian raw moments
        return {0: 1, 1: mu, 2: mu**2 + s**2, 3: mu**3 + 3 * mu * s**2, 4: mu**4 + 6 * mu**2 * s**2 + 3 * s**4,
                5: mu**5 + 10 * mu**3 * s**2 + 15 * mu * s**4,
                6: mu**6 + 15 * mu**4 * s**2 + 45 * mu**2 * s**4 + 15 * s**6}[k]

    for i, j in [(0, 0), (1, 0), (2, 3), (5, 5), (4, 1)]:
        exact = m(i, mu[0], s[0]) * m(j, mu[1], s[1])
        assert np.sum(w * x**i * y**j) == pytest.approx(exact, rel=1e-13)
    # degree 6 in one parameter is beyond the 3-node rule: it misses by 6! / 3! ... of s^6 terms
    assert abs(np.sum(w * x**6) - m(6, mu[0], s[0])) > 1e-3 * s[0] ** 6


# ----------------------------------------------------------------------------------------------
# CVaR and worst against NumPy


def test_cvar_and_worst_agree_with_numpy_on_independently_perturbed_designs():
    prob = ellipse(60)
    n, seed, sig = 200, 7, np.array([6e-3, 4e-3])
    mu = np.array([0.33, 0.10, 0.5])
    z = np.random.default_rng(seed).standard_normal((n, 2))  # the documented draws
    designs = np.tile(mu, (n, 1))
    designs[:, :2] += z * sig
    alphas = (0.1, 0.13)
    with jax.enable_x64(True):
        r = np.asarray(rewards_of_designs(prob, designs), np.float64)
        a = jnp.asarray(action_of(prob, mu))
        # every statistic of both alphas in one program (the built arms' rewards are computed once)
        rps = {(s, alpha): RobustProblem(prob, Tolerances(lengths=sig), statistic=s, alpha=alpha, n_samples=n,
                                         seed=seed) for alpha in alphas for s in ("mean", "cvar", "worst")}
        values = rewards_of_each(tuple(rps.values()), a)
        stats = {key: float(v) for key, v in zip(rps, values)}
    for alpha in alphas:
        got = {s: stats[s, alpha] for s in ("mean", "cvar", "worst")}
        # lower-tail CVaR, Rockafellar-Uryasev: max over t of t - E[(t - r)+] / alpha (attained at a sample)
        cvar = max(t - np.mean(np.maximum(t - r, 0)) / alpha for t in r)
        assert got["mean"] == pytest.approx(np.mean(r), abs=1e-12)
        assert got["cvar"] == pytest.approx(cvar, abs=1e-12)
        assert got["worst"] == pytest.approx(np.min(r), abs=1e-12)
        if alpha == 0.1:
            assert got["cvar"] == pytest.approx(np.mean(np.sort(r)[:20]), abs=1e-12)
        rep = robust_terms(mu, RobustProblem(prob, Tolerances(lengths=sig), alpha=alpha, n_samples=n, seed=seed),
                           of="design")
        assert rep["cvar"] == pytest.approx(cvar, abs=1e-12) and rep["worst"] == pytest.approx(np.min(r), abs=1e-12)
        assert rep["mean_se"] == pytest.approx(np.std(r, ddof=1) / math.sqrt(n))


def test_an_invalid_built_arm_is_the_worst_outcome():
    # the CVaR test's nominal, sample size, seed and tolerance shape, so the report's program is
    # that test's (the draws are constants of the program, the tolerances data), loaded from the
    # run's compilation cache. With sigma = 0.2 at L = 0.06 a built length is negative with
    # probability Phi(-0.3) = 0.38: about 0.62 of the 200 built arms are invalid (none: P < 1e-80).
    prob = ellipse(60)
    rp = RobustProblem(prob, Tolerances(lengths=(0.2, 0.2)), n_samples=200, seed=7)  # lengths go negative
    out = robust_terms(np.array([0.06, 0.06, 1.0]), rp, of="design")
    assert np.isnan(out["mean"]) and np.isnan(out["cvar"]) and np.isnan(out["worst"])
    assert out["yield"] < 1.0


# ----------------------------------------------------------------------------------------------
# Sensitivity against finite differences


def _flat(t, reward):
    out = {k: float(v) for k, v in t._asdict().items() if k != "criteria"}
    out.update({k: float(v) for k, v in t.criteria.items()})
    out["reward"] = float(reward)
    return out


def _central_differences(problem, design, step=1e-6):
    """``{term: {parameter: (f(d + h e_i) - f(d - h e_i)) / 2h}}`` of the terms of actions (every
    entry of ``problem``'s space a design variable), in float64."""
    out = {}
    with jax.enable_x64(True):
        for i, name in enumerate(parameter_names(problem.space)):
            hi, lo = np.array(design, np.float64), np.array(design, np.float64)
            hi[i] += step
            lo[i] -= step
            fh, fl = (_flat(*terms_of_design(problem, d)) for d in (hi, lo))
            for term in fh:
                out.setdefault(term, {})[name] = (fh[term] - fl[term]) / (2 * step)
    return out


def _compare(sens, fd):
    assert set(sens) == set(fd)
    for term, row in fd.items():
        for name, value in row.items():
            assert sens[term][name] == pytest.approx(value, rel=1e-5, abs=1e-7), (term, name, sens[term][name], value)


def test_sensitivity_of_a_placed_arm_in_a_cell_equals_central_differences():
    # every entry a design variable, so that central differences run through actions; a joint-2
    # limit, a criterion and a temperature (smooth coverage)
    free = ArmSpace(lengths=((0.05, 0.6), (0.05, 0.6)), base=((-0.2, 0.2), (-0.2, 0.2)), base_angle=(-1.0, 1.0),
                    offsets=((-1.0, 1.0), (-1.0, 1.0)), limits=((-2.0, 2.0), (-2.0, -0.8)))
    crit = jm.Criterion("inverse_condition", aggregate="mean", name="kappa")
    prob = jm.Problem(jm.Ellipse(0.40, 0.25), free, kind={"coverage": 1.0, "kappa": 0.5, "w_bar": 2.0},
                      n_points=48, temperature=0.01, criteria=crit)
    design = np.array([0.33, 0.17, 0.03, -0.02, 0.2, 0.1, -0.15])
    sens = sensitivity(design, prob)
    assert set(sens["reward"]) == set(parameter_names(free)) | {"value"}
    _compare(sens, _central_differences(prob, design))
    assert abs(sens["coverage"]["offset2"]) > 1e-3 and abs(sens["coverage"]["base_x"]) > 1e-3
    # the same arm with its base, base angle and offsets fixed in the space: the same gradients
    fixed = ArmSpace(lengths=((0.05, 0.6), (0.05, 0.6)), base=(0.03, -0.02), base_angle=0.2, offsets=(0.1, -0.15),
                     limits=((-2.0, 2.0), (-2.0, -0.8)))
    sens_fixed = sensitivity(design, prob.replace(space=fixed))
    for term, row in sens.items():
        for name, value in row.items():
            assert sens_fixed[term][name] == pytest.approx(value, rel=1e-9, abs=1e-12), (term, name)


def test_sensitivity_of_the_paper_ellipse_equals_central_differences():
    prob = ellipse(60, temperature=0.005)
    design = np.array([0.31319, 0.12788, 1.0])
    sens = sensitivity(design, prob)
    assert set(sens["reward"]) == {"L1", "L2", "value"}
    fd = _central_differences(prob, design)
    _compare(sens, {k: {n: v for n, v in row.items() if n in ("L1", "L2")} for k, row in fd.items()})
    # exact feasibility: no gradient through coverage
    assert sensitivity(design, ellipse(60))["coverage"]["L1"] == 0.0


# ----------------------------------------------------------------------------------------------
# Optimisers, replace, bad input


def test_every_method_runs_on_it_and_replace_reaches_the_nominal():
    rp = RobustProblem(ellipse(30), Tolerances(lengths=2e-3), statistic="cvar", n_samples=8)
    res = jm.optimize("cmaes", rp, budget=64)
    assert np.isfinite(np.asarray(res.best_reward)).all()
    r2 = rp.replace(kind="norm", statistic="mean")
    assert r2.problem.kind == r2.kind and r2.statistic == "mean" and r2.n_samples == 8
    assert rp.replace(temperature=0.01).problem.temperature == 0.01
    assert rp.replace(tolerances=Tolerances(lengths=(0.0, 1e-3))).perturbed == (1,)


@pytest.mark.parametrize("kwargs, name", [
    (dict(tolerances=Tolerances(lengths=[1e-3, 1e-3, 1e-3])), "tolerances.lengths"),
    (dict(tolerances=Tolerances(base=1e-3)), "tolerances.base"),
    (dict(statistic="median"), "statistic"),
    (dict(alpha=0.0), "alpha"),
    (dict(n_samples=1), "n_samples"),
    (dict(method="mc"), "method"),
    (dict(method="quadrature", nodes=70), "nodes"),
])
def test_bad_arguments_raise_value_errors_naming_them(kwargs, name):
    kwargs = {"tolerances": Tolerances(lengths=1e-3), **kwargs}
    with pytest.raises(ValueError, match=name):
        RobustProblem(ellipse(), **kwargs)


def test_bad_tolerances_and_reports_raise_value_errors_naming_them():
    for field in ("lengths", "offsets", "base", "base_angle"):
        for bad in (-1e-3, float("nan"), float("inf")):
            with pytest.raises(ValueError, match=f"tolerances.{field}"):
                Tolerances(**{field: bad})
    with pytest.raises(ValueError, match="tolerances.base_angle"):
        Tolerances(base_angle=[1e-3, 1e-3])
    with pytest.raises(ValueError, match="quadrature"):
        RobustProblem(jm.Problem(jm.Circle(0.4), ArmSpace(), n_points=30), Tolerances(lengths=1e-3, base=1e-3,
                      base_angle=1e-3), method="quadrature")
    rp = RobustProblem(ellipse(), Tolerances(lengths=1e-3))
    with pytest.raises(ValueError, match="action"):
        robust_terms(np.zeros(2), rp)
    with pytest.raises(ValueError, match="design"):
        sensitivity(np.zeros(4), ellipse())
