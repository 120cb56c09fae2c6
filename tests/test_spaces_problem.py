"""Tests of jaxmorph.spaces (action <-> design maps) and jaxmorph.problem (Problem, paper problems)."""

from __future__ import annotations

from typing import ClassVar

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.ground_truth import optimum

PAPER_LOW = np.array([0.05, 0.05, 0.0])  # Table 7: L_i in [0.05, 0.60] m; theta2 in [0, pi]
PAPER_HIGH = np.array([0.60, 0.60, np.pi])

# Problems are pytrees: one jitted caller, compiled once per problem structure and action shape.
call = jax.jit(lambda prob, action: prob(action))
reward_of = jax.jit(
    lambda d, t, kind, temperature: jm.reward(d, t, kind, temperature=temperature), static_argnums=(2, 3)
)

# --------------------------------------------------------------------------------------------
# BoxSpace
# --------------------------------------------------------------------------------------------


def test_box_space_maps_corners_to_bounds():
    space = jm.BoxSpace()
    assert space.dim == 3
    np.testing.assert_allclose(space.to_design(-jnp.ones(3)), PAPER_LOW, atol=1e-7)
    np.testing.assert_allclose(space.to_design(jnp.ones(3)), PAPER_HIGH, atol=1e-6)
    np.testing.assert_allclose(space.to_design(jnp.zeros(3)), (PAPER_LOW + PAPER_HIGH) / 2, atol=1e-6)
    # Component-wise and affine: a = (-1, 0, 1) -> (low, mid, high).
    np.testing.assert_allclose(
        space.to_design(jnp.array([-1.0, 0.0, 1.0])), [0.05, 0.325, np.pi], atol=1e-6
    )


def test_box_space_inverse_and_batches(rng):
    space = jm.BoxSpace()
    a = rng.uniform(-1, 1, (7, 5, 3)).astype(np.float32)
    d = space.to_design(a)
    assert d.shape == (7, 5, 3)
    np.testing.assert_allclose(d, PAPER_LOW + (a + 1) / 2 * (PAPER_HIGH - PAPER_LOW), atol=1e-6)
    assert np.all(d >= PAPER_LOW - 1e-6) and np.all(d <= PAPER_HIGH + 1e-6)
    np.testing.assert_allclose(space.from_design(d), a, atol=1e-5)
    np.testing.assert_allclose(space.to_design(space.from_design(d)), d, atol=1e-6)


def test_box_space_custom_bounds():
    space = jm.BoxSpace(low=(0.1, 0.2, -1.0), high=(0.3, 0.5, 1.0))
    np.testing.assert_allclose(space.to_design(jnp.array([-1.0, -1.0, -1.0])), [0.1, 0.2, -1.0], atol=1e-7)
    np.testing.assert_allclose(space.to_design(jnp.array([1.0, 0.0, 0.5])), [0.3, 0.35, 0.5], atol=1e-6)


@pytest.mark.parametrize(
    "kwargs,pattern",
    [
        (dict(low=(0.6, 0.05, 0.0), high=(0.05, 0.6, np.pi)), r"high must exceed low.*0\.6"),
        (dict(low=(0.0, 0.05, 0.0)), r"link-length bounds.*> 0.*0\.0"),
        (dict(low=(0.05, 0.05)), r"shape \(3,\).*\(2,\)"),
        (dict(high=(0.6, np.nan, 1.0)), r"high.*nan"),
        (dict(low=(-np.inf, 0.05, 0.0)), r"low.*inf"),
    ],
)
def test_box_space_bad_bounds(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        jm.BoxSpace(**kwargs)


def test_space_rejects_wrong_action_shape():
    with pytest.raises(ValueError, match=r"action.*\(\.\.\., 3\).*\(2,\)"):
        jm.BoxSpace().to_design(jnp.zeros(2))
    with pytest.raises(ValueError, match=r"action.*\(\.\.\., 1\).*\(4, 3\)"):
        jm.PhiSpace().to_design(jnp.zeros((4, 3)))


# --------------------------------------------------------------------------------------------
# PhiSpace
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("radius,eps", [(0.40, 1e-3), (0.25, 0.1)])
def test_phi_space_formula(radius, eps, x64):
    space = jm.PhiSpace(radius, eps)
    assert space.dim == 1
    u = np.linspace(-1, 1, 41)
    phi = np.pi / 4 + (np.pi / 4 - eps) * u  # paper: phi(u) = pi/4 + (pi/4 - eps) u
    np.testing.assert_allclose(space.phi(u[:, None]), phi, atol=1e-14)
    d = np.asarray(space.to_design(u[:, None]))
    np.testing.assert_allclose(d[:, 0], radius * np.cos(phi), atol=1e-14)
    np.testing.assert_allclose(d[:, 1], radius * np.sin(phi), atol=1e-14)
    np.testing.assert_allclose(d[:, 2], np.pi / 2, atol=1e-15)
    # L1^2 + L2^2 = R^2 (the circle constraint) and the range ends eps from the axes.
    np.testing.assert_allclose(d[:, 0] ** 2 + d[:, 1] ** 2, radius**2, atol=1e-14)
    np.testing.assert_allclose([phi[0], phi[-1]], [eps, np.pi / 2 - eps], atol=1e-15)
    np.testing.assert_allclose(space.from_design(d), u[:, None], atol=1e-12)
    # phi = 45 deg at u = 0: L1 = L2 = R / sqrt(2).
    np.testing.assert_allclose(d[20, :2], radius / np.sqrt(2), atol=1e-15)


@pytest.mark.parametrize(
    "kwargs,pattern",
    [
        (dict(radius=-0.4), r"radius.*-0\.4"),
        (dict(radius=np.inf), r"radius.*inf"),
        (dict(eps=0.0), r"eps.*0\.0"),
        (dict(eps=1.0), r"eps.*< pi/4.*1\.0"),
    ],
)
def test_phi_space_bad_arguments(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        jm.PhiSpace(**kwargs)


def test_spaces_are_pytrees_under_jit_and_grad():
    space = jm.BoxSpace()
    a = jnp.array([0.1, -0.5, 0.9])
    np.testing.assert_allclose(jax.jit(lambda s, x: s.to_design(x))(space, a), space.to_design(a), atol=1e-7)
    jac = jax.jacfwd(space.to_design)(a)
    np.testing.assert_allclose(jac, np.diag((PAPER_HIGH - PAPER_LOW) / 2), atol=1e-6)
    phi = jm.PhiSpace()
    g = jax.grad(lambda u: phi.phi(u))(jnp.array([0.3]))
    np.testing.assert_allclose(g, [np.pi / 4 - 1e-3], rtol=1e-6)
    assert len(jax.tree_util.tree_leaves(space)) == 2 and len(jax.tree_util.tree_leaves(phi)) == 2


# --------------------------------------------------------------------------------------------
# Problems
# --------------------------------------------------------------------------------------------


def test_paper_circle_problem():
    prob = jm.problems.paper("circle")
    assert isinstance(prob.task, jm.Circle) and prob.task.center is None
    assert float(prob.task.radius) == pytest.approx(0.40)
    assert isinstance(prob.space, jm.PhiSpace) and prob.dim == 1
    assert float(prob.space.radius) == pytest.approx(0.40) and float(prob.space.eps) == pytest.approx(1e-3)
    assert prob.kind == "relative" and prob.n_points == 720
    # Reward = w_norm = sin(2 phi), maximal (= 1) at phi = 45 deg, i.e. u = 0.
    u = jnp.linspace(-1, 1, 101)[:, None]
    r = np.asarray(call(prob, u))
    assert r.shape == (101,)
    phi = np.pi / 4 + (np.pi / 4 - 1e-3) * np.linspace(-1, 1, 101)
    np.testing.assert_allclose(r, np.sin(2 * phi), atol=1e-6)
    assert np.argmax(r) == 50


@pytest.mark.parametrize(
    "name,cls,params",
    [
        ("ellipse", jm.Ellipse, {"a": 0.40, "b": 0.25}),
        ("rectangle", jm.Rectangle, {"width": 0.70, "height": 0.40}),
    ],
)
def test_paper_box_problems(name, cls, params, rng):
    prob = jm.problems.paper(name)
    assert isinstance(prob.task, cls) and prob.task.center is None
    for field, value in params.items():
        assert float(getattr(prob.task, field)) == pytest.approx(value)
    assert isinstance(prob.space, jm.BoxSpace) and prob.dim == 3
    np.testing.assert_allclose(prob.space.low, PAPER_LOW, atol=1e-7)
    np.testing.assert_allclose(prob.space.high, PAPER_HIGH, atol=1e-6)
    assert prob.kind == "hybrid" and prob.n_points == 720 and prob.name == name
    w = prob.weights
    assert (float(w.unr), float(w.inner), float(w.outer), float(w.length)) == (5.0, 5.0, 5.0, 0.5)
    # Calling the problem = the public reward of the mapped design.
    a = rng.uniform(-1, 1, (64, 3)).astype(np.float32)
    expected = reward_of(jm.BoxSpace().to_design(a), cls(**params), "hybrid", None)
    np.testing.assert_allclose(call(prob, a), expected, atol=1e-6)
    # Overrides go through Problem.replace.
    p2 = jm.problems.paper(name, kind="norm", weights=jm.Weights(length=1.0))
    assert p2.kind == "norm" and isinstance(p2.task, cls) and p2.n_points == 720
    assert float(p2.weights.length) == 1.0


def test_paper_unknown_name():
    with pytest.raises(ValueError, match=r"paper problem.*'square'"):
        jm.problems.paper("square")


def test_problem_is_a_pytree_through_jit(rng):
    prob = jm.problems.paper("ellipse")
    a = jnp.asarray(rng.uniform(-1, 1, (64, 3)), jnp.float32)
    calls = []

    @jax.jit
    def f(p, x):
        calls.append(1)
        return p(x)

    expected = reward_of(prob.design(a), prob.task, "hybrid", None)
    np.testing.assert_allclose(f(prob, a), expected, atol=1e-6)
    # Another problem with the same structure reuses the compiled function (no retrace) ...
    other = prob.replace(task=jm.Ellipse(0.35, 0.3), weights=jm.Weights(unr=2.0))
    expected = jax.jit(lambda d, t, w: jm.reward(d, t, weights=w))(other.design(a), other.task, other.weights)
    np.testing.assert_allclose(f(other, a), expected, atol=1e-5)
    assert len(calls) == 1
    # ... and changes the rewards.
    assert not np.allclose(np.asarray(f(other, a)), np.asarray(f(prob, a)))
    leaves, treedef = jax.tree_util.tree_flatten(prob)
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert (back.kind, back.n_points, back.name, back.dim) == (prob.kind, prob.n_points, prob.name, prob.dim)
    chex.assert_trees_all_close(call(back, a), call(prob, a))
    # Static fields (kind) are part of the structure: a different kind is a different treedef.
    assert jax.tree_util.tree_structure(prob.replace(kind="raw")) != treedef


def test_problem_over_a_batch_of_tasks(rng):
    a = jnp.asarray(rng.uniform(-1, 1, (64, 3)), jnp.float32)
    widths = np.array([0.5, 0.7, 0.9], np.float32)
    batched = jm.Problem(jm.Rectangle(widths, 0.4), name="rectangle")
    got = np.asarray(call(batched, a[:, None, :]))  # actions (64, 1, 3) x tasks (3,) -> (64, 3)
    assert got.shape == (64, 3)
    singles = [jm.problems.paper("rectangle", task=jm.Rectangle(w, 0.4)) for w in widths]
    loop = np.stack([np.asarray(call(p, a)) for p in singles], -1)
    np.testing.assert_allclose(got, loop, atol=1e-6)


def test_problem_gradient_and_temperature():
    prob = jm.problems.paper("rectangle", temperature=1e-2)
    assert prob.temperature == 1e-2
    a = jnp.array([[0.2, -0.3, 0.5], [0.9, -0.9, -0.2]])
    g = jax.jit(jax.vmap(jax.grad(lambda p, x: p(x), argnums=1), in_axes=(None, 0)))(prob, a)
    assert np.all(np.isfinite(np.asarray(g))) and np.all(np.asarray(g[:, 2]) == 0.0)
    # The relaxed reward of a design deep inside the annulus is the exact one.
    inside = jnp.array([[0.0, 0.0, 0.0]])  # L1 = L2 = 0.325: the annulus [0, 0.65] covers the path
    np.testing.assert_allclose(call(prob, inside), call(prob.replace(temperature=None), inside), atol=1e-5)


def test_problem_nan_action_gives_nan():
    prob = jm.problems.paper("ellipse")
    r = np.asarray(call(prob, jnp.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, np.nan]])))
    assert np.isfinite(r[0]) and np.all(np.isnan(r[1:]))


@pytest.mark.parametrize(
    "kwargs,exc,pattern",
    [
        (dict(task="ellipse"), TypeError, r"task.*str"),
        (dict(space="box"), TypeError, r"space.*'box'"),
        (dict(kind="best"), ValueError, r"kind.*'best'"),
        (dict(temperature=0.0), ValueError, r"temperature.*0\.0"),
        (dict(temperature=-2.0), ValueError, r"temperature.*-2\.0"),
        (dict(weights=(5, 5, 5, 0.5)), TypeError, r"weights.*\(5, 5, 5, 0\.5\)"),
        (dict(n_points=0), ValueError, r"n_points.*0"),
    ],
)
def test_problem_bad_arguments(kwargs, exc, pattern):
    args = dict(task=jm.Ellipse(0.4, 0.25))
    args.update(kwargs)
    with pytest.raises(exc, match=pattern):
        jm.Problem(**args)
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'colour'"):
        jm.problems.paper("ellipse").replace(colour="red")


def test_a_problem_subclass_is_a_pytree_and_replace_keeps_it(rng):
    class Shifted(jm.Problem):  # a user's problem: the paper's reward plus a constant
        def __call__(self, action):
            return super().__call__(action) + 1.0

    base = jm.problems.paper("ellipse")
    prob = Shifted(base.task, base.space, base.kind, base.n_points, base.weights, base.temperature, "shifted")
    a = jnp.asarray(rng.uniform(-1, 1, (16, 3)), jnp.float32)
    other = prob.replace(task=jm.Ellipse(0.35, 0.3))
    assert type(other) is Shifted and other.name == "shifted"
    # through jit, as a pytree of the subclass, and against the base problem plus one
    got = jax.jit(lambda p, x: p(x))(other, a)
    np.testing.assert_allclose(got, base.replace(task=jm.Ellipse(0.35, 0.3))(a) + 1.0, atol=1e-6)
    back = jax.tree_util.tree_unflatten(*reversed(jax.tree_util.tree_flatten(other)))
    assert type(back) is Shifted
    # a bad replacement is refused like a bad constructor argument
    with pytest.raises(ValueError, match=r"kind.*'best'"):
        prob.replace(kind="best")


def test_a_users_space_made_with_jm_struct_runs_every_way():
    """A space of one's own, made with the public ``jm.struct.dataclass``: a pytree that jit, the
    driver and the ground truth take (designs with L1 >= L2 by construction)."""
    @jm.struct.dataclass(eq=False)
    class Ordered(jm.spaces.Space):
        top: float = 0.6
        dim: ClassVar[int] = 2

        def to_design(self, action):
            a = self._check_action(action)
            hi = 0.05 + 0.5 * (a[..., 0] + 1.0) * (self.top - 0.05)
            lo = 0.05 + 0.5 * (a[..., 1] + 1.0) * (hi - 0.05)
            return jnp.stack([hi, lo, jnp.full_like(hi, jnp.pi / 2)], axis=-1)

    prob = jm.problems.paper("ellipse").replace(space=Ordered())
    res = jm.optimize("random", prob, seeds=(1, 2), budget=64)
    d = np.asarray(res.best_design)
    assert np.all(d[:, 0] >= d[:, 1])
    np.testing.assert_allclose(res.best_reward, jm.reward(jnp.asarray(d), prob.task), rtol=0, atol=1e-6)
    assert [float(x) for x in jax.tree_util.tree_leaves(Ordered(top=0.5))] == [0.5]
    # its optimum is the paper box's (the ordered box holds one of the two mirror optima)
    gt = optimum(prob, x64=True)
    assert gt.reward == pytest.approx(optimum(jm.problems.paper("ellipse"), x64=True).reward, abs=1e-9)
