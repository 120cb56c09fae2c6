"""Ground truth by dense grid + zoom, checked against independent searches."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.ground_truth import optimum


@pytest.fixture(scope="module")
def truths():
    return {n: optimum(jm.problems.paper(n), x64=True) for n in ("circle", "ellipse", "rectangle")}


def test_circle_optimum_is_the_closed_form(truths):
    gt = truths["circle"]
    # Yoshikawa: L1 = L2 = R / sqrt(2), phi = 45 deg, w_norm = 1
    np.testing.assert_allclose(gt.design[:2], [0.4 / np.sqrt(2)] * 2, atol=1e-9)
    assert abs(gt.reward - 1.0) < 1e-12


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_no_design_on_a_fine_independent_grid_beats_it(truths, name):
    prob = jm.problems.paper(name)
    gt = truths[name]
    # an independent search: a 0.5 mm grid over (L1, L2) in the box, evaluated directly on designs
    ls = np.arange(0.05, 0.6, 0.0005)
    l1, l2 = np.meshgrid(ls, ls, indexing="ij")
    designs = jnp.stack([jnp.asarray(l1.ravel()), jnp.asarray(l2.ravel()), jnp.full(l1.size, 1.0)], -1)
    r = np.asarray(jm.reward(designs, prob.task))
    assert r.max() <= gt.reward + 1e-6
    assert r.max() >= gt.reward - 1e-3  # and the grid's best is close to it
    # the reward at the reported design, recomputed from the design, is the reported reward
    np.testing.assert_allclose(float(jm.reward(jnp.asarray(gt.design), prob.task)), gt.reward, atol=1e-6)


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_local_optimality(truths, name):
    prob = jm.problems.paper(name)
    gt = truths[name]
    rng = np.random.default_rng(0)
    for scale in (1e-3, 1e-5):
        pert = gt.design[None, :] + np.c_[rng.normal(0, scale, (256, 2)), np.zeros(256)]
        assert float(np.max(jm.reward(jnp.asarray(pert), prob.task))) <= gt.reward + 1e-6
    assert gt.design[0] >= gt.design[1]


def test_bad_arguments():
    with pytest.raises(TypeError, match="problem must be a jaxmorph.Problem"):
        optimum("ellipse")
    with pytest.raises(ValueError, match="resolution must be >= 3, got 1"):
        optimum(jm.problems.paper("ellipse"), resolution=1)


@pytest.mark.parametrize("name", ["circle", "ellipse", "rectangle"])
def test_the_stored_paper_optima_are_what_the_search_finds(name):
    """The stored optimum is the search's, to a few ulp: float64 sums round differently on
    different CPUs, and the two mirror images (L1, L2) and (L2, L1) of the symmetric paper problems
    score within an ulp of each other, so the action a search keeps may be either mirror image
    (the canonical design, L1 >= L2, is the same)."""
    stored = optimum(jm.problems.paper(name), x64=True)
    found = optimum(jm.problems.paper(name), x64=True, reuse=False)
    assert (stored.source, found.source) == ("stored", "searched") and stored.n_evals == found.n_evals
    assert abs(stored.reward - found.reward) <= 4 * np.spacing(found.reward)
    # the search stops at cells of 1e-10 action units; the mirror images lie within a few of them
    np.testing.assert_allclose(stored.design, found.design, rtol=0, atol=1e-8)
    mirrored = found.action[[1, 0, 2]] if name != "circle" else found.action
    assert min(np.abs(stored.action - a).max() for a in (found.action, mirrored)) <= 1e-8


def test_an_optimum_is_searched_once_per_problem_and_settings(monkeypatch):
    from jaxmorph import ground_truth

    calls = []
    search = ground_truth._search
    monkeypatch.setattr(ground_truth, "_search", lambda *a: calls.append(a) or search(*a))
    prob = jm.problems.paper("ellipse", n_points=90)
    first = optimum(prob, resolution=41, tol=1e-6)
    first.design[:] = 0.0  # a caller writing into its arrays changes nothing stored
    again = optimum(jm.problems.paper("ellipse", n_points=90), resolution=41, tol=1e-6)  # an equal problem
    assert len(calls) == 1 and again.reward == first.reward and again.design[0] > 0
    assert (first.source, again.source) == ("searched", "reused")
    optimum(prob, resolution=41, tol=1e-5)  # other settings
    optimum(jm.problems.paper("ellipse", n_points=91), resolution=41, tol=1e-6)  # another problem
    optimum(prob.replace(task=jm.Ellipse(0.4, 0.26)), resolution=41, tol=1e-6)  # another value
    optimum(prob, resolution=41, tol=1e-6, reuse=False)
    assert len(calls) == 5
    # the stored paper optima are for the default settings in float64 only
    optimum(jm.problems.paper("circle"), resolution=101)
    assert len(calls) == 6


def test_score_is_the_float64_reward_of_the_actions():
    import jax

    from jaxmorph.ground_truth import score

    rng = np.random.default_rng(3)
    for name in ("circle", "ellipse"):
        prob = jm.problems.paper(name)
        a = rng.uniform(-1, 1, (4, 5, prob.dim))
        with jax.enable_x64(True):
            d = np.asarray(prob.design(jnp.asarray(a)))
            ref = np.asarray(jm.reward(jnp.asarray(d), prob.task, kind=prob.kind, n_points=prob.n_points))
        got = score(prob, a)
        assert got.dtype == np.float64 and got.shape == (4, 5)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match=r"actions must have shape \(\.\.\., 3\), got \(2, 2\)"):
        score(jm.problems.paper("ellipse"), np.zeros((2, 2)))


def test_a_results_gap_is_never_negative_and_rescores_in_float64(truths):
    import jax

    from jaxmorph.methods.core import Result

    prob, gt = jm.problems.paper("ellipse"), truths["ellipse"]
    # seed 0 at the optimum, its float32 reward rounded above the float64 optimum; seed 1 off it
    actions = np.stack([gt.action, gt.action + np.array([0.05, -0.02, 0.0])])
    with jax.enable_x64(True):  # the reference rewards, from the designs, independent of score()
        r64 = np.asarray(jm.reward(jnp.asarray(prob.design(jnp.asarray(actions))), prob.task))
    r32 = np.array([np.nextafter(np.float32(gt.reward), np.float32(1)), np.float32(r64[1])], np.float32)
    assert r32[0] > gt.reward and r64[0] <= gt.reward + 1e-12
    z = np.zeros((2, 1), np.float32)
    res = Result(actions, actions, r32, actions, actions, r32, z, z, n_evals=1)
    # the run's own rewards: the one above the optimum is the reference
    np.testing.assert_array_equal(res.gap(gt.reward), float(r32[0]) - r32.astype(np.float64))
    assert res.gap(gt.reward, "greedy")[0] == 0.0 and np.all(res.gap(gt.reward) >= 0)
    # re-scored in float64: the optimum is the reference and every gap its float64 gap
    got = res.gap(gt.reward, problem=prob)
    np.testing.assert_allclose(got, np.maximum(gt.reward, r64.max()) - r64, rtol=0, atol=1e-14)
    assert np.all(got >= 0) and got[1] > 1e-3
    line = res.summary(gt.reward, prob).splitlines()[1]
    assert f"gap={got[0]:.2e}" in line and "-" not in line.split("gap=")[1]
