"""Tests of jaxmorph.arms: n-link kinematics, DLS IK, the n-link reward and its Problem support.

Each test checks an independent fact: the closed-form 2R IK and reward of jaxmorph for n = 2, a
hand-computed 3-link FK, finite differences, a NumPy determinant, brute-force reach, FK of the IK.
Kept small (short paths, few designs): the whole module runs in well under 40 s on 2 cores.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import arms
from jaxmorph import kinematics as k2
from jaxmorph.reward import reward_from_terms

# Compiled once per argument structure and shape, shared by the tests below (eager calls would
# compile every primitive on its own, which costs more than one jit per function).
fk = jax.jit(arms.forward_kinematics)
jac = jax.jit(arms.jacobian)
manip = jax.jit(arms.manipulability)
ik = jax.jit(arms.inverse_kinematics, static_argnames="config")
terms_of = jax.jit(lambda prob, a: prob.terms(a))
annulus = jax.jit(arms.annulus)
max_manipulability = jax.jit(arms.max_manipulability)
ik_2r = jax.jit(k2.inverse_kinematics)  # the closed form
sample = jax.jit(lambda task, n: task.sample(n), static_argnums=1)
P3 = arms.problem("ellipse", n=3, n_points=16)  # a small 3-link problem: 16 path samples


def p3_terms(a):
    """Terms of P3 at 8 actions (padded with zeros): one compiled shape for every test."""
    a = jnp.asarray(a, jnp.float32).reshape(-1, 3)
    return jax.tree_util.tree_map(lambda x: x[: len(a)], terms_of(P3, jnp.zeros((8, 3)).at[: len(a)].set(a)))

# --------------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------------


def test_fk_of_a_3_link_by_hand():
    lengths = jnp.array([1.0, 0.5, 0.25])
    # Absolute link angles 90, 0, 90 deg: the tip is at (0 + 0.5 + 0, 1 + 0 + 0.25).
    q = jnp.array([np.pi / 2, -np.pi / 2, np.pi / 2])
    np.testing.assert_allclose(fk(lengths, q), [0.5, 1.25], atol=1e-6)
    # Offsets are added to the joint variables.
    np.testing.assert_allclose(fk(lengths, jnp.zeros(3), offsets=q), [0.5, 1.25], atol=1e-6)
    # Straight arm along x; batches broadcast.
    out = fk(jnp.broadcast_to(lengths, (4, 3)), jnp.zeros((4, 3)))
    np.testing.assert_allclose(out, np.tile([1.75, 0.0], (4, 1)), atol=1e-6)


def test_fk_and_jacobian_equal_the_2r_closed_form(x64, rng):
    lengths = rng.uniform(0.05, 0.6, (16, 2))
    q = rng.uniform(-np.pi, np.pi, (16, 2))
    np.testing.assert_allclose(fk(lengths, q), k2.forward_kinematics(lengths, q), atol=1e-14)
    np.testing.assert_allclose(jac(lengths, q), k2.jacobian(lengths, q), atol=1e-14)
    np.testing.assert_allclose(
        manip(lengths, q), k2.manipulability_closed_form(lengths[:, 0], lengths[:, 1], q[:, 1]),
        atol=1e-12,
    )


def test_jacobian_matches_finite_differences(x64, rng):
    lengths = jnp.asarray(rng.uniform(0.05, 0.6, 5))
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, 5))
    j = np.asarray(jac(lengths, q))
    h = 1e-6
    fd = np.stack(
        [(fk(lengths, q.at[i].add(h)) - fk(lengths, q.at[i].add(-h))) / (2 * h)
         for i in range(5)], -1,
    )
    np.testing.assert_allclose(j, fd, atol=1e-8)


def test_manipulability_matches_a_numpy_determinant(x64, rng):
    for n in (3, 7):
        lengths = rng.uniform(0.05, 0.6, n)
        q = rng.uniform(-np.pi, np.pi, n)
        a = np.cumsum(q)
        # Column i: the tip velocity for joint i, sum over links m >= i of L_m (-sin a_m, cos a_m).
        j = np.stack([[-np.sum(lengths[i:] * np.sin(a[i:])), np.sum(lengths[i:] * np.cos(a[i:]))] for i in range(n)], 1)
        want = np.sqrt(np.linalg.det(j @ j.T))
        np.testing.assert_allclose(manip(jnp.asarray(lengths), jnp.asarray(q)), want, rtol=1e-10)


def test_manipulability_is_zero_with_finite_gradient_at_a_singularity():
    lengths = jnp.array([0.3, 0.2, 0.1])
    g = jax.jit(jax.grad(lambda q: arms.manipulability(lengths, q)))(jnp.zeros(3))  # straight arm: rank 1
    assert float(manip(lengths, jnp.zeros(3))) == 0.0
    assert np.all(np.isfinite(g))


def test_annulus_matches_brute_force_reach(rng):
    for lengths in ([0.5, 0.1, 0.1], [0.2, 0.2, 0.3], [0.1, 0.4, 0.1]):  # a hole; none; the middle link longest
        lengths = np.asarray(lengths)
        q = rng.uniform(-np.pi, np.pi, (100_000, len(lengths)))
        r = np.linalg.norm(np.asarray(fk(jnp.asarray(lengths), jnp.asarray(q))), axis=-1)
        rmin, rmax = (float(x) for x in annulus(jnp.asarray(lengths)))
        assert rmax == pytest.approx(lengths.sum())
        assert r.max() <= rmax + 1e-6 and r.max() > rmax - 0.02
        assert r.min() >= rmin - 1e-6 and r.min() < rmin + 0.02
    # For n = 2, exactly the 2R reward's |L1 - L2|.
    assert float(annulus(jnp.array([0.3132, 0.1279]))[0]) == float(jnp.abs(jnp.float32(0.3132) - jnp.float32(0.1279)))


def test_max_manipulability_is_l1_l2_for_two_links_and_bounds_every_posture(rng):
    assert float(max_manipulability(jnp.array([0.3, 0.2]))) == float(jnp.float32(0.3) * jnp.float32(0.2))
    for lengths in ([1.0, 1.0, 1.0], [0.129, 0.058, 0.289]):
        lengths = np.asarray(lengths)
        q = rng.uniform(-np.pi, np.pi, (100_000, len(lengths)))
        sampled = float(np.max(manip(jnp.asarray(lengths, jnp.float32), jnp.asarray(q, jnp.float32))))
        w_max = float(max_manipulability(jnp.asarray(lengths, jnp.float32)))
        assert sampled * 0.999 <= w_max <= sampled * 1.05  # the maximum, not the pair sum
    assert float(max_manipulability(jnp.ones(3))) < 2.7  # sum_{i<j} L_i L_j would be 3


# --------------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------------


def test_ik_for_two_links_is_the_closed_form_elbow_up_solution():
    lengths = jnp.array([0.31, 0.13])
    pts = sample(jm.Ellipse(0.40, 0.25), 64)  # every point inside the annulus [0.18, 0.44]
    res = ik(lengths, pts)
    want, ok = ik_2r(lengths, pts)
    assert bool(jnp.all(ok)) and bool(jnp.all(res.reachable))
    wrap = (np.asarray(res.angles - want) + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(wrap, 0.0, atol=2e-4)


def test_ik_then_fk_returns_reachable_targets(rng):
    n = 4
    lengths = jnp.asarray(rng.uniform(0.1, 0.4, n))
    rmin, rmax = (float(x) for x in annulus(lengths))
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    r = rmin + (rmax - rmin) * (0.5 + 0.45 * np.sin(3 * t))  # a wavy closed path inside the annulus
    pts = jnp.asarray(np.stack([r * np.cos(t), r * np.sin(t)], -1), jnp.float32)
    offsets = jnp.asarray(rng.uniform(-0.3, 0.3, n), jnp.float32)
    res = ik(lengths, pts, offsets=offsets)
    assert bool(jnp.all(res.reachable))
    tips = fk(lengths, res.angles, offsets)
    np.testing.assert_allclose(tips, pts, atol=1e-4 * float(rmax))


def test_points_outside_the_annulus_and_failed_solves_are_unreachable():
    lengths = jnp.array([0.4, 0.1, 0.1])  # annulus [0.2, 0.6]
    r = jnp.array([0.05, 0.19, 0.25, 0.4, 0.59, 0.61, 0.9])
    pts = jnp.stack([r, jnp.zeros_like(r)], -1)
    res = ik(lengths, pts)
    np.testing.assert_array_equal(res.reachable, [False, False, True, True, True, False, False])
    # Inside the annulus but with one iteration the solve cannot converge: counted as unreachable.
    starved = arms.IKConfig(iters=1, first_iters=1, polish=0, segment=1, max_step=1e-3)
    starved_problem = jm.Problem(jm.Circle(0.4), jm.NLinkSpace(3, ik=starved), n_points=16)
    terms = terms_of(starved_problem, starved_problem.space.from_design(jnp.array([0.4, 0.1, 0.1])))
    assert float(terms.coverage) == 0.0 and float(terms.unreach_penalty) == 5.0


# --------------------------------------------------------------------------------------------
# Reward and Problem
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_two_link_reward_equals_the_closed_form_reward(name, rng):
    p2 = arms.problem(name, n=2)
    paper = jm.problems.paper(name)
    a = rng.uniform(-1, 1, (64, 2)).astype(np.float32)
    # Designs with edges exactly on path samples: the band-match and the known optimum.
    if name == "ellipse":
        extra = np.array([[0.325, 0.075], [0.3132, 0.1279]])
        a = np.concatenate([a, np.asarray(p2.space.from_design(extra), np.float32)])
    tn = terms_of(p2, a)
    tc = terms_of(paper, np.c_[a, np.zeros(len(a))].astype(np.float32))
    np.testing.assert_array_equal(tn.coverage, tc.coverage)
    # DLS converges to ~1e-6 of the reach at the annulus edges, where w is steep in r: 3e-5.
    np.testing.assert_allclose(tn.wn_bar, tc.wn_bar, atol=3e-5)
    np.testing.assert_allclose(tn.w_bar, tc.w_bar, atol=3e-5)
    np.testing.assert_allclose(tn.band_penalty, tc.band_penalty, atol=1e-7)
    rn, rc = reward_from_terms(tn), reward_from_terms(tc)
    np.testing.assert_allclose(rn, rc, atol=3e-5)
    assert np.all(np.isfinite(rn))
    if name == "ellipse":  # the gradient (one differentiable Gauss-Newton step) is the closed form's
        a = jnp.array([[0.5, -0.3], [0.2, -0.6], [0.7, 0.1], [0.1, 0.0]])
        gn = jax.jit(jax.vmap(jax.grad(lambda x: p2(x))))(a)
        gc = jax.jit(jax.vmap(jax.grad(lambda x: paper(jnp.concatenate([x, jnp.zeros(1)])))))(a)
        np.testing.assert_allclose(gn, gc, atol=1e-4)


def test_nlink_space_problem_and_invalid_designs():
    space = jm.NLinkSpace(3, offsets=True)
    assert space.dim == 5
    np.testing.assert_allclose(space.to_design(-jnp.ones(5)), [0.05] * 3 + [-np.pi] * 2, atol=1e-6)
    np.testing.assert_allclose(space.from_design(space.to_design(jnp.full(5, 0.3))), 0.3, atol=1e-6)
    prob = jm.Problem(jm.Ellipse(0.4, 0.25), space, n_points=32)
    assert prob.dim == 5 and "NLinkSpace" in repr(prob)
    leaves, tree = jax.tree_util.tree_flatten(prob)
    assert jax.tree_util.tree_unflatten(tree, leaves).space.n == 3
    terms = p3_terms([[0.0, jnp.nan, 0.0], [0.0, 0.0, 0.0]])  # a NaN action is a NaN design
    assert np.isnan(terms.wn_bar[0]) and np.isfinite(terms.wn_bar[1])
    with pytest.raises(ValueError, match="3 components"):
        arms.nlink_terms(jnp.ones(4), 3, False, jm.Circle(0.4), jm.Weights(), None, jnp.array([0.16]), jnp.ones(1))
    with pytest.raises(ValueError, match="> 0"):
        jm.NLinkSpace(3, low=0.0)


def test_gradients_of_the_nlink_reward_are_finite(rng):
    a = rng.uniform(-1, 1, (8, 3)).astype(np.float32)
    a[0] = [1.0, -1.0, -1.0]  # max L > others: a hole in the middle, samples inside it unreachable
    a[1] = [-1.0, -1.0, -1.0]  # reaches nothing
    a[2] = [0.0, 0.0, 0.0]
    g = jax.jit(jax.vmap(jax.grad(lambda x: P3(x))))(a)
    assert np.all(np.isfinite(g)) and np.any(np.abs(g[2]) > 0)


def test_batched_tasks_broadcast_against_designs():
    tasks = jm.Ellipse(a=jnp.array([0.35, 0.4]), b=0.25)
    a = jnp.array([[0.0, 0.0, 0.0], [0.5, -0.5, 0.2], [-0.3, 0.4, 0.9]])
    out = terms_of(P3.replace(task=tasks), a[:, None])
    assert out.coverage.shape == (3, 2)
    np.testing.assert_allclose(reward_from_terms(out)[:, 1], reward_from_terms(p3_terms(a)), atol=1e-6)


def test_methods_run_unchanged_on_a_3_link_problem():
    res = jm.optimize("cmaes", P3, seeds=(0, 1), budget=48)
    assert res.best_design.shape == (2, 3) and res.n_evals == 48
    assert np.all(np.isfinite(res.best_reward)) and np.all(res.best_reward >= res.rewards[:, 0])
    res = jm.optimize("ppo", P3, seeds=(0,), budget=256, rollout=128, minibatch_size=128, epochs=1)
    assert res.best_design.shape == (1, 3) and res.n_evals == 256 and np.isfinite(float(res.best_reward[0]))
