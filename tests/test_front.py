"""Pareto fronts: exact hypervolume, non-dominated filtering, the knee, the front methods against
the closed-form front of a centred circle, and vector objectives of a problem."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import pareto
from jaxmorph.methods import front as fr


def _hv_inclusion_exclusion(g, ref):
    """The volume of the union of the boxes [g_i, ref] (minimisation), by inclusion-exclusion over
    every non-empty subset: exact, independent of the sweep."""
    g = g[np.all(g < ref, 1)]
    total = 0.0
    for k in range(1, len(g) + 1):
        for sub in itertools.combinations(range(len(g)), k):
            corner = np.max(g[list(sub)], 0)
            total += (-1) ** (k + 1) * np.prod(np.maximum(ref - corner, 0))
    return total


@pytest.mark.parametrize("m", [2, 3])
def test_hypervolume_equals_inclusion_exclusion(rng, m):
    for _ in range(20):
        k = rng.integers(1, 9)
        f = rng.uniform(0, 1, (k, m))
        signs = rng.choice([-1.0, 1.0], m)
        ref_min = np.full(m, 1.1)  # in minimised coordinates; some points may lie beyond it
        f_min = f.copy()
        f_min[rng.uniform(size=k) < 0.2] = 1.2  # points that do not dominate the reference
        objectives = -signs * f_min  # back to the stated senses
        reference = -signs * ref_min
        want = _hv_inclusion_exclusion(f_min, ref_min)
        assert pareto.hypervolume(objectives, signs, reference) == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_hypervolume_of_a_known_staircase_and_bad_input():
    # minimise both: points (1, 3), (2, 2), (3, 1) against (4, 4): 3 + 2 + 1 = 6
    f = np.array([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0]])
    assert pareto.hypervolume(f, (-1, -1), (4, 4)) == 6.0
    # maximise the first: the same set mirrored
    assert pareto.hypervolume(-f * [1, 1] * [-1, 1] * -1, (1, -1), (-4, 4)) == 6.0
    with pytest.raises(ValueError, match="2 or 3 objectives"):
        pareto.hypervolume(np.zeros((2, 4)), (1, 1, 1, 1), np.zeros(4))
    with pytest.raises(ValueError, match="reference"):
        pareto.hypervolume(f, (-1, -1), (4, np.nan))
    with pytest.raises(ValueError, match="signs"):
        pareto.hypervolume(f, (-1, 0), (4, 4))


@pytest.mark.parametrize("k", [30, pareto._PAIRWISE + 30])  # all pairs at once; row by row
def test_nondominated_equals_a_brute_force_check(rng, k):
    for _ in range(10 if k < 100 else 1):
        f = rng.integers(0, 5, (k, 3)).astype(float)  # ties on purpose
        signs = np.array([1.0, -1.0, 1.0])
        f[3] = np.nan
        keep = pareto.nondominated(f, signs)
        g = -signs * f
        for i in range(len(f)):
            if not np.all(np.isfinite(g[i])):
                assert not keep[i]
                continue
            dominated = any(np.all(g[j] <= g[i]) and np.any(g[j] < g[i]) for j in range(len(f))
                            if np.all(np.isfinite(g[j])))
            first_copy = not any(np.array_equal(g[j], g[i]) for j in range(i))
            assert keep[i] == (not dominated and first_copy)


def test_the_seeds_fronts_filtered_at_once_are_each_seeds_own(rng):
    """What optimize_front filters all seeds' points with: the masks of nondominated (brute-force
    checked above) slice by slice, with ties, and with a NaN row (the slice-by-slice path)."""
    signs = np.array([1.0, -1.0])
    f = rng.integers(0, 6, (5, 30, 2)).astype(float)
    want = np.stack([pareto.nondominated(x, signs) for x in f])
    np.testing.assert_array_equal(pareto._nondominated_stack(f, signs), want)
    f[2, 7] = np.nan
    want = np.stack([pareto.nondominated(x, signs) for x in f])
    np.testing.assert_array_equal(pareto._nondominated_stack(f, signs), want)


def test_the_knee_of_a_convex_front_is_its_corner():
    # minimise both; the front (0, 1), (0.1, 0.1), (1, 0) has its knee at (0.1, 0.1)
    f = np.array([[0.0, 1.0], [0.5, 0.4], [0.1, 0.1], [1.0, 0.0]])
    assert pareto.knee(f, (-1, -1)) == 2
    # three objectives: the point nearest the ideal corner, far from the plane of the extremes
    f3 = np.array([[0, 1, 1], [1, 0, 1], [1, 1, 0], [0.2, 0.2, 0.2]], float)
    assert pareto.knee(f3, (-1, -1, -1)) == 3


def test_jax_ranks_and_domination_equal_numpy(rng):
    g = rng.integers(0, 4, (25, 2)).astype(np.float32)
    rank = np.asarray(jax.jit(fr.ranks)(jnp.asarray(g)))
    left = np.ones(len(g), bool)
    level = 0
    while left.any():  # peel fronts with the NumPy filter (signs +1: maximise)
        idx = np.flatnonzero(left)
        sub = g[idx]
        keep = np.array([not any(np.all(sub[j] >= sub[i]) and np.any(sub[j] > sub[i]) for j in range(len(sub)))
                         for i in range(len(sub))])
        assert np.all(rank[idx[keep]] == level)
        left[idx[keep]] = False
        level += 1
    # peeled only until `enough` rows have a rank (NSGA-II's survival): the first fronts that hold
    # them keep their ranks, the later ones get len(g)
    for enough in (1, 10, 25):
        part = np.asarray(jax.jit(fr.ranks, static_argnums=1)(jnp.asarray(g), enough))
        depth = next(r for r in range(level) if np.sum(rank <= r) >= enough)
        np.testing.assert_array_equal(part, np.where(rank <= depth, rank, len(g)))



def test_the_survivors_are_numpys_lexsort_order(rng):
    # NSGA-II keeps the first p rows by rank, then crowding (descending), then index: NumPy's
    # stable lexsort of (-crowding, rank) gives that order independently; ties and infinite
    # crowding (a front's ends) included
    survivors = jax.jit(fr._survivors, static_argnums=2)
    for trial in range(20):
        rank = rng.integers(0, 1 + trial % 5, 80).astype(np.int32)
        crowd = rng.choice([0.0, 0.25, 1.0, np.inf], 80) if trial % 2 else rng.random(80)
        crowd = crowd.astype(np.float32)
        order = np.lexsort((-crowd, rank), axis=0)
        np.testing.assert_array_equal(np.asarray(survivors(jnp.asarray(rank), jnp.asarray(crowd), 40)), order[:40])

# --------------------------------------------------------------------------------------------
# The front methods on the centred circle: best mean w at total length S is (R/2) sqrt(S^2 - R^2)
# --------------------------------------------------------------------------------------------

R = 0.3


@pytest.fixture(scope="module")
def circle_problem():
    # the problem the `jaxmorph front` test below loads from its file (an ArmSpace of L1, L2; the
    # circle is centred at the base, so the elbow angle alone sets w): the same structure, so the
    # command reuses the NSGA-II program compiled here (seconds of compilation each)
    return jm.Problem(jm.Circle(R), jm.ArmSpace(), kind="raw", n_points=16,
                      objectives=[("w_bar", "max"), ("r_max", "min")], name="circle")


def _relative_errors(front):
    """Each point's shortfall from the closed-form front at its total length, relative to the
    front's largest manipulability (the value itself vanishes at S = R)."""
    f = front.objectives
    s, w = f[:, 1], f[:, 0]
    true = (R / 2) * np.sqrt(np.maximum(s**2 - R**2, 0))
    assert np.all(w <= true + 1e-6 * true.max())  # nothing beats the closed form
    return np.abs(w - true)[s > R] / true.max()


def _distances(front):
    """Each point's distance to the closed-form curve ``(S, (R/2) sqrt(S^2 - R^2))``, ``S`` in
    ``[R, 1.2]``, with manipulability in units of the curve's largest and length in units of its
    span: the least over a dense grid of the curve near the point (steps of 1e-6 m)."""
    f = front.objectives
    w_top, s_span = (R / 2) * np.sqrt(1.2**2 - R**2), 1.2 - R
    out = []
    for s, w in zip(f[:, 1], f[:, 0]):
        if s <= R:
            continue
        grid = np.linspace(max(R, s - 0.02), s + 0.02, 40001)
        curve = (R / 2) * np.sqrt(np.maximum(grid**2 - R**2, 0))
        out.append(np.hypot((w - curve) / w_top, (s - grid) / s_span).min())
    return np.asarray(out)


@pytest.mark.parametrize("method, kw, max_dist, max_rel, median_rel", [
    ("chebyshev", dict(inner="gradient"), 1e-6, 1e-6, 1e-6),
    ("chebyshev", dict(n_weights=8), 1e-4, 3e-4, 5e-5),  # measured here: 4.5e-5 / 7.7e-6 at most
    # NSGA-II's population alone lies ~2e-3 (median) below the front, at its spacing; its polish
    # (the default) moves every point onto it: measured here, distance 2.4e-5 at most, shortfall
    # 2.1e-4 / 5.3e-9 (plain NSGA-II: 2.2e-2 / 2.3e-3). The shortfall at a point's own length is
    # the larger measure where the curve is steep (S near R: dw/dS grows without bound)
    ("nsga2", dict(), 1e-4, 1e-3, 1e-7),
], ids=["chebyshev-lbfgs", "chebyshev-cmaes", "nsga2"])
def test_front_methods_find_the_circle_front(circle_problem, method, kw, max_dist, max_rel, median_rel):
    res = fr.optimize_front(method, circle_problem, seeds=(0, 1), budget=2000, **kw)
    assert res.n_evals <= 2000 and res.names == ("w_bar", "r_max") and res.senses == ("max", "min")
    if method == "nsga2":  # 28 generations of 40, then 40 polishes of 1 + 20 evaluations
        assert res.n_evals == 40 * (28 + 1) + 40 * 21
    for front in res.fronts:
        rel = _relative_errors(front)
        assert len(rel) >= 6
        assert rel.max() <= max_rel and np.median(rel) <= median_rel
        assert _distances(front).max() <= max_dist
        # every point is non-dominated, and the hypervolume is that of the points (exact)
        assert np.all(pareto.nondominated(front.objectives, (1, -1)))
        assert front.hypervolume == pytest.approx(pareto.hypervolume(front.objectives, (1, -1), res.reference))
        assert 0 <= front.knee < len(front.objectives)


def test_a_polished_point_dominates_the_one_it_came_from(circle_problem):
    # a random population (not a front): every objective of every polished point at least its start's,
    # most points strictly better, in the problem's own objectives (scored apart from the polish)
    pop = jnp.asarray(np.random.default_rng(3).uniform(-1, 1, (40, circle_problem.dim)), jnp.float32)
    g = fr._signed(circle_problem, pop)
    polished, g_polished = jax.jit(lambda p, x, g: fr._polish(p, x, g, 20))(circle_problem, pop, g)
    before = np.asarray(circle_problem.objective_values(pop)) * np.asarray(circle_problem.objective_signs)
    after = np.asarray(circle_problem.objective_values(polished)) * np.asarray(circle_problem.objective_signs)
    np.testing.assert_allclose(np.asarray(g_polished), after, rtol=1e-6, atol=1e-7)  # what it says they score
    assert np.all(after >= before)
    assert np.mean(np.any(after > before, -1)) > 0.9


def test_the_polish_step_solves_its_quadratic_programme(rng):
    # max c.d - |d|^2 / (2 eta), c = sum of a's rows, s.t. u + a d >= margin: the enumeration of
    # active sets against SciPy's SLSQP on random programmes of 1 to 4 constraints
    from scipy.optimize import minimize

    step = jax.jit(fr._cone_step)
    for trial in range(24):
        m = 1 + trial % 4
        d = m + 1 + trial % 3
        a = rng.normal(size=(m, d))
        u = rng.uniform(-0.02, 0.02, m)
        eta, margin = 10.0 ** rng.uniform(-2, 0), 1e-3
        c = a.sum(0)
        ref = minimize(lambda x: -(c @ x) + x @ x / (2 * eta), np.zeros(d), jac=lambda x: -c + x / eta,
                       constraints=[{"type": "ineq", "fun": lambda x: u + a @ x - margin, "jac": lambda x: a}],
                       method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        assert ref.success
        delta, found = step(jnp.asarray(u, jnp.float32), jnp.asarray(a, jnp.float32), jnp.float32(eta),
                            jnp.float32(margin))
        assert bool(found)
        np.testing.assert_allclose(np.asarray(delta), ref.x, rtol=1e-3, atol=1e-5)
    # inconsistent constraints (gain in x and in -x at once): no step
    delta, found = step(jnp.zeros(2), jnp.asarray([[1.0], [-1.0]]), jnp.float32(1.0), jnp.float32(1e-3))
    assert not bool(found) and np.all(np.asarray(delta) == 0)


def test_the_polish_is_refused_for_more_objectives_than_it_can_enumerate():
    names = ["w_bar", "r_max", "coverage", "r_min", "wn_bar", "band_penalty", "unreach_penalty", "length_penalty",
             "n_reach"]
    objectives = [(n, "max" if i % 2 == 0 else "min") for i, n in enumerate(names)]
    prob = jm.Problem(jm.Circle(R), jm.ArmSpace(), kind="raw", n_points=16, objectives=objectives, name="nine")
    with pytest.raises(ValueError, match="polish=20 needs at most 8 objectives.*has 9.*polish=0"):
        fr.optimize_front("nsga2", prob, seeds=(0,), budget=2000)


def test_the_hypervolume_is_bounded_by_the_true_fronts(circle_problem):
    """The area under the closed-form front (an integral) bounds every found front's hypervolume;
    the L-BFGS batch's front, on the curve, has the staircase area of the curve at its lengths."""
    ref = (0.0, 1.3)
    # the seeds and budgets of the test above: its compiled programs are reused
    res = fr.optimize_front("chebyshev", circle_problem, seeds=(0, 1), budget=2000, inner="gradient", reference=ref)
    s = np.linspace(R, 1.2, 200001)
    w = (R / 2) * np.sqrt(s**2 - R**2)
    true_hv = np.trapezoid(w, s) + (1.3 - 1.2) * w[-1]  # the area dominated by the whole curve
    front = res.fronts[0]
    assert front.hypervolume <= true_hv * (1 + 1e-9)
    on_curve = np.stack([(R / 2) * np.sqrt(np.maximum(front.objectives[:, 1] ** 2 - R**2, 0)),
                         front.objectives[:, 1]], -1)
    assert front.hypervolume == pytest.approx(pareto.hypervolume(on_curve, (1, -1), ref), rel=1e-9)
    nsga = fr.optimize_front("nsga2", circle_problem, seeds=(0, 1), budget=2000, reference=ref)
    assert 0.8 * true_hv <= nsga.fronts[0].hypervolume <= true_hv


def test_objectives_of_a_problem_and_their_errors(circle_problem):
    a = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (5, circle_problem.dim)), jnp.float32)
    composed = circle_problem.replace(objectives=[("dex", "max", {"w_bar": 1.0, "unreach_penalty": -2.0}),
                                                  ("r_max", "min")])
    # the objectives, the terms and the composed objectives, under one jit (one compile, not three)
    f, t, fc = jax.jit(lambda p, c, a: (p.objective_values(a), p.terms(a), c.objective_values(a)))(
        circle_problem, composed, a)
    f, fc, w_bar, r_max, unreach = (np.asarray(x) for x in (f, fc, t.w_bar, t.r_max, t.unreach_penalty))
    np.testing.assert_array_equal(f, np.stack([w_bar, r_max], -1))
    np.testing.assert_allclose(fc[:, 0], w_bar - 2 * unreach, rtol=1e-6)
    with pytest.raises(ValueError, match="sense"):
        circle_problem.replace(objectives=[("w_bar", "up"), ("r_max", "min")])
    with pytest.raises(ValueError, match="'nope'"):
        circle_problem.replace(objectives=[("nope", "max"), ("r_max", "min")])
    with pytest.raises(ValueError, match="at least two"):
        circle_problem.replace(objectives=[("w_bar", "max")])
    with pytest.raises(ValueError, match="no objectives"):
        fr.optimize_front("nsga2", jm.problems.paper("ellipse"))
    with pytest.raises(ValueError, match="too small"):
        fr.optimize_front("nsga2", circle_problem, budget=50)
    with pytest.raises(ValueError, match="polish=20: it needs at least 920"):
        fr.optimize_front("nsga2", circle_problem, budget=900)
    with pytest.raises(ValueError, match="polish"):
        fr.optimize_front("nsga2", circle_problem, budget=2000, polish=-1)
    with pytest.raises(TypeError, match="unknown override"):
        fr.optimize_front("nsga2", circle_problem, budget=400, popsize=10)


def test_the_front_command_writes_every_seeds_front_as_csv(tmp_path, capsys):
    from jaxmorph import cli

    toml = tmp_path / "circle.toml"
    toml.write_text('[task]\nkind = "circle"\nradius = 0.3\n[reward]\nkind = "raw"\nn_points = 16\n')
    out, fig = tmp_path / "front.csv", tmp_path / "front.png"
    code = cli.main(["front", str(toml), "--objectives", "w_bar:max", "r_max:min", "--seeds", "1", "2",
                     "--budget", "2000", "--out", str(out), "--figure", str(fig)])
    assert code == 0 and fig.stat().st_size > 0
    rows = np.genfromtxt(out, delimiter=",", names=True)
    assert set(np.unique(rows["seed"])) == {1.0, 2.0}
    for s in (1.0, 2.0):
        r = rows[rows["seed"] == s]
        f = np.stack([r["w_bar"], r["r_max"]], -1)
        assert np.all(pareto.nondominated(f, (1, -1))) and r["knee"].sum() == 1
        np.testing.assert_allclose(r["L1"] + r["L2"], r["r_max"], rtol=1e-9)  # the designs are the points'
    assert "hypervolume" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli.main(["front", str(toml), "--objectives", "w_bar:up", "r_max:min"])
