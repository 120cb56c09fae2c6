"""Tests of jaxmorph.arms: n-link kinematics, DLS IK, the n-link reward and its Problem support.

Each test checks an independent fact: the closed-form 2R IK and reward of jaxmorph for n = 2, a
hand-computed 3-link FK, finite differences, a NumPy determinant, brute-force reach, FK of the IK.
Kept small (short paths, few designs) and cheap to compile: every n-link reward program costs
seconds of XLA compilation, so the tests share a few (module-level jitted functions taking the
problem as an argument, one batch shape per problem) and inputs are NumPy arrays (no eager ops).
"""

from __future__ import annotations

import os
import subprocess
import sys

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
annulus = jax.jit(arms.annulus)
max_manipulability = jax.jit(arms.max_manipulability)
ik_2r = jax.jit(k2.inverse_kinematics)  # the closed form
# the 2R closed forms of jaxmorph.kinematics (FK, Jacobian, manipulability), in one program
closed_form_2r = jax.jit(lambda l, q: (k2.forward_kinematics(l, q), k2.jacobian(l, q),
                                       k2.manipulability_closed_form(l[..., 0], l[..., 1], q[..., 1])))
sample = jax.jit(lambda task, n: task.sample(n), static_argnums=1)
default_posture = jax.jit(arms.default_posture, static_argnums=(0, 1))  # one program, not five eager ops


def _terms_and_reward(prob, a):
    t = prob.terms(a)
    return t, reward_from_terms(t, prob.kind)


# The terms and rewards of a batch of actions (one program per problem structure and shape).
evaluate = jax.jit(_terms_and_reward)
# The same at a full design (the action computed in the program: no eager ops).
evaluate_design = jax.jit(lambda prob, d: _terms_and_reward(prob, prob.space.from_design(d)))


def _reward_and_terms(prob, x):
    t = prob.terms(x)
    return reward_from_terms(t, prob.kind), t  # prob(x), with its terms


# ``((rewards, terms), gradients)`` of a batch of actions, each row on its own (``jax.grad`` of
# ``prob(x)`` per action, reverse mode as the gradient methods take it): one program gives the
# terms, the rewards and the gradients, where separate programs would compile the reward twice.
evaluate_with_grads = jax.jit(
    lambda prob, a: jax.vmap(jax.value_and_grad(lambda x: _reward_and_terms(prob, x), has_aux=True))(a))

P3 = arms.problem("ellipse", n=3, n_points=16)  # a small 3-link problem: 16 path samples


def p3_eval(a):
    """``(rewards, terms, gradients)`` of P3 at up to 8 actions (padded with zeros): one compiled
    program for every test that evaluates P3."""
    a = np.asarray(a, np.float32).reshape(-1, 3)
    padded = np.zeros((8, 3), np.float32)
    padded[: len(a)] = a
    (r, t), g = evaluate_with_grads(P3, padded)
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[: len(a)], (r, t, g))


# --------------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------------


def test_fk_of_a_3_link_by_hand():
    lengths = np.array([1.0, 0.5, 0.25], np.float32)
    # Absolute link angles 90, 0, 90 deg: the tip is at (0 + 0.5 + 0, 1 + 0 + 0.25).
    q = np.array([np.pi / 2, -np.pi / 2, np.pi / 2], np.float32)
    np.testing.assert_allclose(fk(lengths, q), [0.5, 1.25], atol=1e-6)
    # Offsets are added to the joint variables.
    np.testing.assert_allclose(fk(lengths, np.zeros(3, np.float32), offsets=q), [0.5, 1.25], atol=1e-6)
    # Straight arm along x; batches broadcast.
    out = fk(np.broadcast_to(lengths, (4, 3)), np.zeros((4, 3), np.float32))
    np.testing.assert_allclose(out, np.tile([1.75, 0.0], (4, 1)), atol=1e-6)


def test_fk_and_jacobian_equal_the_2r_closed_form(x64, rng):
    lengths = rng.uniform(0.05, 0.6, (16, 2))
    q = rng.uniform(-np.pi, np.pi, (16, 2))
    fk_2r, jac_2r, manip_2r = closed_form_2r(lengths, q)
    np.testing.assert_allclose(fk(lengths, q), fk_2r, atol=1e-14)
    np.testing.assert_allclose(jac(lengths, q), jac_2r, atol=1e-14)
    np.testing.assert_allclose(manip(lengths, q), manip_2r, atol=1e-12)


def test_jacobian_matches_finite_differences(x64, rng):
    lengths = rng.uniform(0.05, 0.6, 5)
    q = rng.uniform(-np.pi, np.pi, 5)
    j = np.asarray(jac(lengths, q))
    h = 1e-6
    fd = np.stack([(np.asarray(fk(lengths, q + h * e)) - np.asarray(fk(lengths, q - h * e))) / (2 * h)
                   for e in np.eye(5)], -1)
    np.testing.assert_allclose(j, fd, atol=1e-8)


def test_manipulability_matches_a_numpy_determinant(x64, rng):
    for n in (3, 7):
        lengths = rng.uniform(0.05, 0.6, n)
        q = rng.uniform(-np.pi, np.pi, n)
        a = np.cumsum(q)
        # Column i: the tip velocity for joint i, sum over links m >= i of L_m (-sin a_m, cos a_m).
        j = np.stack([[-np.sum(lengths[i:] * np.sin(a[i:])), np.sum(lengths[i:] * np.cos(a[i:]))] for i in range(n)], 1)
        want = np.sqrt(np.linalg.det(j @ j.T))
        np.testing.assert_allclose(manip(lengths, q), want, rtol=1e-10)


def test_manipulability_is_zero_with_finite_gradient_at_a_singularity():
    lengths = np.array([0.3, 0.2, 0.1], np.float32)
    straight = np.zeros(3, np.float32)  # rank 1
    g = jax.jit(jax.grad(lambda q: arms.manipulability(lengths, q)))(straight)
    assert float(manip(lengths, straight)) == 0.0
    assert np.all(np.isfinite(g))


def test_annulus_matches_brute_force_reach(rng):
    for lengths in ([0.5, 0.1, 0.1], [0.2, 0.2, 0.3], [0.1, 0.4, 0.1]):  # a hole; none; the middle link longest
        lengths = np.asarray(lengths)
        q = rng.uniform(-np.pi, np.pi, (100_000, len(lengths)))
        r = np.linalg.norm(np.asarray(fk(lengths.astype(np.float32), q.astype(np.float32))), axis=-1)
        rmin, rmax = (float(x) for x in annulus(lengths.astype(np.float32)))
        assert rmax == pytest.approx(lengths.sum())
        assert r.max() <= rmax + 1e-6 and r.max() > rmax - 0.02
        assert r.min() >= rmin - 1e-6 and r.min() < rmin + 0.02
    # For n = 2, exactly the 2R reward's |L1 - L2| (float32 arithmetic, as NumPy does it).
    assert float(annulus(np.array([0.3132, 0.1279], np.float32))[0]) == float(abs(np.float32(0.3132) - np.float32(0.1279)))


def test_max_manipulability_is_l1_l2_for_two_links_and_bounds_every_posture(rng):
    assert float(max_manipulability(np.array([0.3, 0.2], np.float32))) == float(np.float32(0.3) * np.float32(0.2))
    for lengths in ([1.0, 1.0, 1.0], [0.129, 0.058, 0.289]):
        lengths = np.asarray(lengths, np.float32)
        q = rng.uniform(-np.pi, np.pi, (100_000, len(lengths))).astype(np.float32)
        sampled = float(np.max(np.asarray(manip(lengths, q))))  # NumPy's max (no eager jnp op)
        w_max = float(max_manipulability(lengths))
        assert sampled * 0.999 <= w_max <= sampled * 1.05  # the maximum, not the pair sum
    assert float(max_manipulability(np.ones(3, np.float32))) < 2.7  # sum_{i<j} L_i L_j would be 3


# --------------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------------


def test_ik_for_two_links_is_the_closed_form_elbow_up_solution():
    lengths = np.array([0.31, 0.13], np.float32)
    pts = sample(jm.Ellipse(0.40, 0.25), 64)  # every point inside the annulus [0.18, 0.44]
    res = ik(lengths, pts)
    want, ok = ik_2r(lengths, pts)
    assert np.all(np.asarray(ok)) and np.all(np.asarray(res.reachable))
    wrap = (np.asarray(res.angles) - np.asarray(want) + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(wrap, 0.0, atol=2e-4)


# The two 4-link IK tests below call one compiled solve: 40 targets, an explicit start and offsets.
N_IK4 = 40


def test_ik_then_fk_returns_reachable_targets(rng):
    n = 4
    lengths = rng.uniform(0.1, 0.4, n).astype(np.float32)
    rmin, rmax = (float(x) for x in annulus(lengths))
    t = np.linspace(0, 2 * np.pi, N_IK4, endpoint=False)
    r = rmin + (rmax - rmin) * (0.5 + 0.45 * np.sin(3 * t))  # a wavy closed path inside the annulus
    pts = np.stack([r * np.cos(t), r * np.sin(t)], -1).astype(np.float32)
    offsets = rng.uniform(-0.3, 0.3, n).astype(np.float32)
    res = ik(lengths, pts, offsets, offsets)  # the start posture given the offsets: the offsets (the default)
    assert np.all(np.asarray(res.reachable))
    tips = fk(lengths, res.angles, offsets)
    np.testing.assert_allclose(tips, pts, atol=1e-4 * float(rmax))


def test_points_outside_the_annulus_and_failed_solves_are_unreachable():
    lengths = np.array([0.4, 0.1, 0.05, 0.05], np.float32)  # annulus [0.2, 0.6]
    r = np.array([0.05, 0.19, 0.25, 0.4, 0.59, 0.61, 0.9], np.float32)
    pts = np.zeros((N_IK4, 2), np.float32)  # the 7 targets first: later ones do not change their solves
    pts[:, 0] = r[-1]
    pts[: len(r), 0] = r
    # the default start posture, zero offsets: the same solve as ik(lengths, pts), in the shared program
    res = ik(lengths, pts, np.asarray(default_posture(4, jnp.float32)), np.zeros(4, np.float32))
    np.testing.assert_array_equal(np.asarray(res.reachable)[: len(r)], [False, False, True, True, True, False, False])
    # Inside the annulus but with one iteration the solve cannot converge: counted as unreachable.
    starved = arms.IKConfig(iters=1, first_iters=1, polish=0, segment=1, max_step=1e-3)
    starved_problem = jm.Problem(jm.Circle(0.4), jm.NLinkSpace(3, ik=starved), n_points=16)
    terms, _ = evaluate_design(starved_problem, np.array([0.4, 0.1, 0.1], np.float32))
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
    m = len(a)
    if name == "ellipse":  # the gradient (one differentiable Gauss-Newton step) is the closed form's
        # four more actions, whose gradients are compared, in the same programs as the terms
        a = np.concatenate([a, np.array([[0.5, -0.3], [0.2, -0.6], [0.7, 0.1], [0.1, 0.0]], np.float32)])
        (rn, tn), gn = evaluate_with_grads(p2, a)
        (rc, tc), gc = evaluate_with_grads(paper, np.c_[a, np.zeros(len(a))].astype(np.float32))
        np.testing.assert_allclose(np.asarray(gn)[m:], np.asarray(gc)[m:, :2], atol=1e-4)
    else:
        tn, rn = evaluate(p2, a)
        tc, rc = evaluate(paper, np.c_[a, np.zeros(len(a))].astype(np.float32))
    tn, tc, rn, rc = jax.tree_util.tree_map(lambda x: np.asarray(x)[:m], (tn, tc, rn, rc))
    np.testing.assert_array_equal(tn.coverage, tc.coverage)
    # DLS converges to ~1e-6 of the reach at the annulus edges, where w is steep in r: 3e-5.
    np.testing.assert_allclose(tn.wn_bar, tc.wn_bar, atol=3e-5)
    np.testing.assert_allclose(tn.w_bar, tc.w_bar, atol=3e-5)
    np.testing.assert_allclose(tn.band_penalty, tc.band_penalty, atol=1e-7)
    np.testing.assert_allclose(rn, rc, atol=3e-5)
    assert np.all(np.isfinite(rn))


def test_nlink_space_problem_and_invalid_designs():
    space = jm.NLinkSpace(3, offsets=True)
    assert space.dim == 5
    # the box's corner, and a round trip, in one small program
    designs, back = jax.jit(lambda s, a: (s.to_design(a), s.from_design(s.to_design(a))))(
        space, np.array([[-1.0] * 5, [0.3] * 5], np.float32))
    designs, back = np.asarray(designs), np.asarray(back)  # indexed in NumPy (no eager ops)
    np.testing.assert_allclose(designs[0], [0.05] * 3 + [-np.pi] * 2, atol=1e-6)
    np.testing.assert_allclose(back[1], 0.3, atol=1e-6)
    prob = jm.Problem(jm.Ellipse(0.4, 0.25), space, n_points=32)
    assert prob.dim == 5 and "NLinkSpace" in repr(prob)
    leaves, tree = jax.tree_util.tree_flatten(prob)
    assert jax.tree_util.tree_unflatten(tree, leaves).space.n == 3
    _, terms, _ = p3_eval([[0.0, np.nan, 0.0], [0.0, 0.0, 0.0]])  # a NaN action is a NaN design
    assert np.isnan(terms.wn_bar[0]) and np.isfinite(terms.wn_bar[1])
    with pytest.raises(ValueError, match="3 components"):
        arms.nlink_terms(np.ones(4, np.float32), 3, False, jm.Circle(0.4), jm.Weights(), None,
                         np.array([0.16], np.float32), np.ones(1, np.float32))
    with pytest.raises(ValueError, match="> 0"):
        jm.NLinkSpace(3, low=0.0)


def test_gradients_of_the_nlink_reward_are_finite(rng):
    a = rng.uniform(-1, 1, (8, 3)).astype(np.float32)
    a[0] = [1.0, -1.0, -1.0]  # max L > others: a hole in the middle, samples inside it unreachable
    a[1] = [-1.0, -1.0, -1.0]  # reaches nothing
    a[2] = [0.0, 0.0, 0.0]
    _, _, g = p3_eval(a)  # jax.grad of P3(x) per action
    assert np.all(np.isfinite(g)) and np.any(np.abs(g[2]) > 0)


_GRADIENTS_AT_ANOTHER_ROUNDING = """
import sys, numpy as np, jax
from jaxmorph import arms
a = np.load(sys.argv[1])
p3 = arms.problem("ellipse", n=3, n_points=16)
np.save(sys.argv[1], np.asarray(jax.jit(jax.vmap(jax.grad(lambda x: p3(x[None])[0])))(a)))
"""


def test_gradients_of_the_nlink_reward_stay_finite_when_xla_rounds_otherwise(rng, tmp_path):
    # XLA's lowest backend optimisation level compiles the same program with other rounding (as
    # another backend would). There a maximum once had no entry equal to it, and jnp.max's
    # gradient divided by that count (0): +inf at the 5th of these actions.
    a = rng.uniform(-1, 1, (8, 3)).astype(np.float32)
    path = tmp_path / "a.npy"
    np.save(path, a)
    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('JAXMORPH_TEST_XLA_FLAGS', '')} --xla_backend_optimization_level=0"}
    subprocess.run([sys.executable, "-c", _GRADIENTS_AT_ANOTHER_ROUNDING, str(path)], env=env, check=True, timeout=300)
    g = np.load(path)
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g, p3_eval(a)[2], rtol=1e-3, atol=1e-4)  # the same gradients, to rounding


def test_batched_tasks_broadcast_against_designs():
    tasks = jm.Ellipse(a=jnp.array([0.35, 0.4]), b=0.25)
    a = np.array([[0.0, 0.0, 0.0], [0.5, -0.5, 0.2], [-0.3, 0.4, 0.9]], np.float32)
    out, rewards = evaluate(P3.replace(task=tasks), a[:, None])
    assert out.coverage.shape == (3, 2)
    # the second task is P3's: its column equals P3 evaluated on its own
    np.testing.assert_allclose(np.asarray(rewards)[:, 1], p3_eval(a)[0], atol=1e-6)


def test_methods_run_unchanged_on_a_3_link_problem():
    # results are read as NumPy arrays (eager jnp ops would each compile a program)
    res = jm.optimize("cmaes", P3, seeds=(0, 1), budget=48)
    best, first = np.asarray(res.best_reward), np.asarray(res.rewards)[:, 0]
    assert res.best_design.shape == (2, 3) and res.n_evals == 48
    assert np.all(np.isfinite(best)) and np.all(best >= first)
    res = jm.optimize("ppo", P3, seeds=(0,), budget=256, rollout=128, minibatch_size=128, epochs=1)
    assert res.best_design.shape == (1, 3) and res.n_evals == 256 and np.isfinite(np.asarray(res.best_reward)[0])
