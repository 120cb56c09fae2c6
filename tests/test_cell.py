"""A 2R arm in a cell (jaxmorph.cell, jaxmorph.scene) against computations written here in NumPy.

* signed distances of segments to discs and convex polygons: the support-function identity
  ``sd(A, B) = max over unit u of (min_B u.x - max_A u.x)`` for convex sets, maximised over a dense
  fan of directions (exact in the limit, both apart and overlapping); half-planes by their formula;
* both IK branches: arccos of the law of cosines, checked by forward kinematics;
* joint limits: ``q + 2 pi k`` in ``[q_min, q_max]`` for some integer ``k``;
* coverage under a joint-1 limit on a circle, counted by hand; a joint-2 limit on the ellipse,
  from the closed-form threshold radius;
* the whole per-sample reward in NumPy, its dense-grid optimum against the ground truth search.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import ground_truth
from jaxmorph.cell import ArmSpace, postures
from jaxmorph.scene import Disc, HalfPlane, Polygon, Scene, segment_distance

# One compiled program per problem structure (the problem is traced data: its values, the scene's
# included, change nothing in the program).
rewards = jax.jit(lambda prob, a: prob(a))
# the rewards of several problems in one program (cheaper to compile than one program each)
rewards_of_each = jax.jit(lambda probs, actions: [prob(a) for prob, a in zip(probs, actions)])
terms_of = jax.jit(lambda prob, a: prob.terms(a))


def _read_terms(prob, a):
    """The five terms the NumPy reference gives, ``(k, 5)``, and the designs ``(k, 7)``."""
    t = prob.terms(a)
    return jnp.stack([t.coverage, t.wn_bar, t.lost_unreachable, t.lost_joint_limit, t.lost_collision], -1), prob.design(a)


# the elbow-up and the elbow-down problem of one scene in one program, only the terms read (XLA
# drops the rest): about 25% less to compile than two programs of every term
terms_of_both_branches = jax.jit(lambda up, down, a_up, a_down: (_read_terms(up, a_up), _read_terms(down, a_down)))


def _fields_at_design(probs, design, fields):
    """``[{field: term}]``: the named terms of the design vector ``design`` under each problem."""
    out = []
    for prob in probs:
        terms = prob.terms(prob.space.from_design(design))
        out.append({f: getattr(terms, f) for f in fields})
    return out


# only the terms a test reads (XLA drops the others: about half the compile time of every term),
# of one or more problems in one program
fields_at_design = jax.jit(_fields_at_design, static_argnums=2)
rewards_and_designs = jax.jit(lambda prob, a: (prob(a), prob.design(a)))
band_and_sample = jax.jit(lambda task, n: (task.band(), task.sample(n)), static_argnums=1)  # one program, not two
sample = jax.jit(lambda task, n: task.sample(n), static_argnums=1)
posture = jax.jit(postures, static_argnums=2)
distance = jax.jit(segment_distance)
grad_distance = jax.jit(jax.grad(segment_distance, argnums=(1, 2)))


# ----------------------------------------------------------------------------------------------
# NumPy references


def sd_support(a, b, shape_points, shape_radius=0.0):
    """Signed distance between segment [a, b] and the convex hull of ``shape_points`` widened by
    ``shape_radius``: the max over directions ``u`` of the gap between the two projections, on a
    fan of directions refined five times around the best one."""
    seg, pts = np.stack([a, b]), np.asarray(shape_points)

    def gap(t):
        u = np.stack([np.cos(t), np.sin(t)], -1)
        return np.min(pts @ u.T, 0) - shape_radius - np.max(seg @ u.T, 0)

    t = np.linspace(0, 2 * np.pi, 20_000, endpoint=False)
    for _ in range(6):
        g = gap(t)
        best, step = t[np.argmax(g)], t[1] - t[0]
        t = np.linspace(best - 2 * step, best + 2 * step, 2001)
    return float(np.max(gap(t)))


def np_ik(l1, l2, p, down):
    r2 = np.sum(p * p, -1)
    c = np.clip((r2 - l1**2 - l2**2) / (2 * l1 * l2), -1, 1)
    t2 = np.arccos(c) * (1 if down else -1)
    t1 = np.arctan2(p[..., 1], p[..., 0]) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    return t1, t2


def np_within(q, lo, hi):
    k = np.arange(-3, 4)
    w = q[..., None] + 2 * np.pi * k
    return np.any((w >= lo) & (w <= hi), -1)


def np_seg_inside_polygon(a, b, v):
    """Whether segment [a, b] meets the convex counter-clockwise polygon ``v`` (k, 2)."""
    w = np.roll(v, -1, 0)
    cr = lambda o, p, q: (p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (q[..., 0] - o[..., 0])  # noqa: E731
    inside_a = np.all(cr(v, w, a[..., None, :]) >= 0, -1)
    d1, d2 = cr(a[..., None, :], b[..., None, :], v), cr(a[..., None, :], b[..., None, :], w)
    d3, d4 = cr(v, w, a[..., None, :]), cr(v, w, b[..., None, :])
    return inside_a | np.any((d1 * d2 <= 0) & (d3 * d4 <= 0), -1)


def np_point_seg(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def np_seg_polygon_gap(a, b, v):
    """Unsigned distance of segment [a, b] to polygon ``v``: 0 if they meet, else the least
    endpoint-to-edge distance."""
    w = np.roll(v, -1, 0)
    A, B = a[..., None, :], b[..., None, :]
    d = np.minimum.reduce([np_point_seg(A, v, w), np_point_seg(B, v, w), np_point_seg(v, A, B), np_point_seg(w, A, B)])
    return np.where(np_seg_inside_polygon(a, b, v), 0.0, np.min(d, -1))


def np_terms(design, points, limits, radius, discs=(), polygons=(), planes=(), clearance=0.0, down=False):
    """(coverage, wn_bar, lost_unreachable, lost_joint_limit, lost_collision) of one design (7,)."""
    l1, l2, bx, by, beta, o1, o2 = design
    base = np.array([bx, by])
    d = points - base
    R = np.array([[np.cos(beta), np.sin(beta)], [-np.sin(beta), np.cos(beta)]])
    local = d @ R.T
    r = np.linalg.norm(local, axis=-1)
    reach = (r >= abs(l1 - l2) - 1e-9) & (r <= l1 + l2 + 1e-9)
    t1, t2 = np_ik(l1, l2, local, down)
    ok = np.ones(len(points), bool)
    for q, lim in ((t1 - o1, limits[0]), (t2 - o2, limits[1])):
        if lim is not None:
            ok &= np_within(q, *lim)
    elbow = base + l1 * np.stack([np.cos(beta + t1), np.sin(beta + t1)], -1)
    tip = elbow + l2 * np.stack([np.cos(beta + t1 + t2), np.sin(beta + t1 + t2)], -1)
    free = np.ones(len(points), bool)
    for a, b in ((np.broadcast_to(base, elbow.shape), elbow), (elbow, tip)):
        for c, rad in discs:
            free &= np_point_seg(np.asarray(c), a, b) - rad >= radius + clearance
        for v in polygons:
            free &= np_seg_polygon_gap(a, b, np.asarray(v)) >= radius + clearance
        for p0, n in planes:
            n = np.asarray(n) / np.linalg.norm(n)
            free &= np.minimum((a - p0) @ n, (b - p0) @ n) >= radius + clearance
    feas = reach & ok & free
    s = np.sqrt(np.clip(((l1 + l2) ** 2 - r * r) * (r * r - (l1 - l2) ** 2), 0, None)) / (2 * l1 * l2)
    wn = np.sum(s * feas) / max(feas.sum(), 1)
    return feas.mean(), wn, (~reach).mean(), (reach & ~ok).mean(), (reach & ok & ~free).mean()


def random_polygon(rng, center, size, k=5):
    """A convex k-gon: corners at jittered angles on a circle (jitter < half a sector)."""
    ang = 2 * np.pi * (np.arange(k) + rng.uniform(-0.4, 0.4, k)) / k
    return center + size * np.stack([np.cos(ang), np.sin(ang)], -1)


# ----------------------------------------------------------------------------------------------
# distances


def test_segment_distances_equal_the_support_function_maximum(rng, x64):
    discs, polys = [], []
    for _ in range(40):
        a, b = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        c, rad = rng.uniform(-0.6, 0.6, 2), rng.uniform(0.05, 0.5)
        ours = float(distance(Disc(c, rad), a, b))
        discs.append((ours, sd_support(a, b, [c], rad)))
        v = random_polygon(rng, rng.uniform(-0.5, 0.5, 2), rng.uniform(0.1, 0.7), k=3 if len(polys) % 2 else 6)
        ours = float(distance(Polygon(v), a, b))
        polys.append((ours, sd_support(a, b, v)))
    discs, polys = np.array(discs), np.array(polys)
    # both signs occur (apart and overlapping), and every value is the brute-force one
    assert (discs[:, 1] < 0).sum() > 5 and (discs[:, 1] > 0).sum() > 5
    assert (polys[:, 1] < 0).sum() > 5 and (polys[:, 1] > 0).sum() > 5
    np.testing.assert_allclose(discs[:, 0], discs[:, 1], atol=1e-9)
    np.testing.assert_allclose(polys[:, 0], polys[:, 1], atol=1e-9)


def test_half_plane_and_touching_cases(x64):
    floor = HalfPlane((0.0, -0.1), (0.0, 2.0))  # the normal is normalised
    assert float(distance(floor, jnp.array([0.0, 0.3]), jnp.array([1.0, 0.5]))) == pytest.approx(0.4)
    assert float(distance(floor, jnp.array([0.0, 0.3]), jnp.array([1.0, -0.5]))) == pytest.approx(-0.4)
    square = Polygon([(0, 0), (0, 1), (1, 1), (1, 0)])  # clockwise: stored counter-clockwise
    np.testing.assert_allclose(square.vertices, [(1, 0), (1, 1), (0, 1), (0, 0)])
    # a segment lying on an edge touches (distance 0); one through the middle is 0.5 deep
    assert float(distance(square, jnp.array([0.2, 0.0]), jnp.array([0.8, 0.0]))) == 0.0
    assert float(distance(square, jnp.array([-1.0, 0.5]), jnp.array([2.0, 0.5]))) == pytest.approx(-0.5)
    # corner region: the distance to the corner, not to an edge's line
    assert float(distance(square, jnp.array([2.0, 2.0]), jnp.array([3.0, 3.0]))) == pytest.approx(np.sqrt(2))


def test_distance_gradients_are_finite_at_contacts_and_inside(x64):
    square = Polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    post = Disc((0.5, 0.5), 0.2)
    cases = [((0.2, 0.0), (0.8, 0.0)), ((0.5, 0.5), (0.5, 0.5)), ((-1, 0.5), (2, 0.5)), ((0, 0), (1, 1))]
    for ob in (square, post, HalfPlane((0, 0), (0, 1))):
        for a, b in cases:
            g = grad_distance(ob, jnp.array(a, float), jnp.array(b, float))
            assert all(np.all(np.isfinite(x)) for x in g), (ob, a, b)


def test_bad_shapes_are_refused_naming_the_argument():
    with pytest.raises(ValueError, match="convex"):
        Polygon([(0, 0), (1, 0), (0.2, 0.2), (0, 1)])
    with pytest.raises(ValueError, match="vertices"):
        Polygon([(0, 0), (1, 0)])
    with pytest.raises(ValueError, match="radius"):
        Disc((0, 0), -0.1)
    with pytest.raises(ValueError, match="normal"):
        HalfPlane((0, 0), (0, 0))
    with pytest.raises(ValueError, match="clearance"):
        Scene((), clearance=-1.0)
    with pytest.raises(TypeError, match=r"obstacles\[1\]"):
        Scene((Disc((0, 0), 1.0), "wall"))


# ----------------------------------------------------------------------------------------------
# IK, limits and the per-sample reward


def test_both_branches_reach_the_target_and_match_numpy(rng, x64):
    design = np.array([0.31, 0.17, 0.05, -0.02, 0.3, 0.0, 0.0])
    pts = rng.uniform(-0.45, 0.45, (500, 2))
    r = np.linalg.norm(pts - design[2:4], axis=-1)
    reach = (r > 0.14 + 1e-6) & (r < 0.48 - 1e-6)
    for down in (False, True):
        theta, joints = posture(jnp.asarray(design), jnp.asarray(pts), down)
        theta, joints = np.asarray(theta), np.asarray(joints)
        np.testing.assert_allclose(joints[reach, 2], pts[reach], atol=1e-12)  # the tip is on the target
        np.testing.assert_allclose(joints[:, 0], np.broadcast_to(design[2:4], (500, 2)))
        R = np.array([[np.cos(0.3), np.sin(0.3)], [-np.sin(0.3), np.cos(0.3)]])
        t1, t2 = np_ik(0.31, 0.17, (pts - design[2:4]) @ R.T, down)
        np.testing.assert_allclose(theta[reach, 1], t2[reach], atol=1e-9)
        np.testing.assert_allclose(np.cos(theta[reach, 0] - t1[reach]), 1.0, atol=1e-12)
        assert np.all(theta[reach, 1] >= 0) if down else np.all(theta[reach, 1] <= 0)


def test_the_reward_terms_equal_a_numpy_implementation_on_random_cells(rng, x64):
    """Random scenes of one structure (two joint limits, two posts, a 5-gon, a floor), so one
    program serves them all, and one scene with free joints and no obstacles."""
    task = jm.Ellipse(0.40, 0.25, center=(0.05, 0.1))
    pts = np.asarray(sample(task, 180))
    checked = {"joint": 0, "collision": 0}
    for trial in range(6):
        if trial < 5:
            limits = [tuple(np.sort(rng.uniform(-4, 4, 2))) for _ in range(2)]
            discs = [(rng.uniform(-0.5, 0.5, 2), rng.uniform(0.02, 0.1)) for _ in range(2)]
            polys = [random_polygon(rng, rng.uniform(-0.5, 0.5, 2), rng.uniform(0.05, 0.2))]
            planes = [((0.0, rng.uniform(-0.6, -0.2)), (rng.uniform(-0.3, 0.3), 1.0))]
        else:
            limits, discs, polys, planes = [None, None], [], [], []
        radius, clearance = rng.uniform(0, 0.02), rng.uniform(0, 0.02)
        scene = Scene(tuple(Disc(c, r) for c, r in discs) + tuple(Polygon(v) for v in polys)
                      + tuple(HalfPlane(p, n) for p, n in planes), clearance=clearance)
        probs, actions = [], []
        for down in (False, True):
            space = ArmSpace(lengths=((0.1, 0.5), (0.05, 0.4)), base=((-0.1, 0.1), (-0.1, 0.1)),
                             base_angle=(-1.0, 1.0), offsets=((-0.5, 0.5), (-0.5, 0.5)), limits=limits,
                             radius=radius, scene=scene, branch="down" if down else "up")
            probs.append(jm.Problem(task, space, n_points=180))
            actions.append(rng.uniform(-1, 1, (6, space.dim)))
        for down, (got_all, designs) in zip((False, True), terms_of_both_branches(*probs, *actions)):
            got_all, designs = np.asarray(got_all), np.asarray(designs)
            for i, d in enumerate(designs):
                ref = np_terms(d, pts, limits, radius, discs, polys, planes, clearance, down)
                got = got_all[i]
                np.testing.assert_allclose(got, ref, atol=1e-9)
                checked["joint"] += ref[3] > 0
                checked["collision"] += ref[4] > 0
    assert checked["joint"] > 3 and checked["collision"] > 3  # both causes were exercised


def test_a_joint_1_limit_on_a_circle_leaves_the_quarter_counted_by_hand(x64):
    l1, l2, R, N = 0.3, 0.2, 0.4, 720
    # elbow up: theta1 = phi + delta with delta = atan2(L2 sin|t2|, L1 + L2 cos t2) > 0
    t2 = -np.arccos((R**2 - l1**2 - l2**2) / (2 * l1 * l2))
    delta = -np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    phis = 2 * np.pi * np.arange(N) / N
    # theta1 in [0, pi/2]  <=>  phi in [-delta, pi/2 - delta] (mod 2 pi): a quarter turn
    lo, hi = -delta, np.pi / 2 - delta
    by_hand = np.sum(np.mod(phis - lo, 2 * np.pi) <= hi - lo) / N
    assert by_hand == 0.25  # delta is not a multiple of the 0.5-degree spacing
    space = ArmSpace(lengths=(l1, (0.1, 0.3)), limits=[(0.0, np.pi / 2), None])
    prob = jm.Problem(jm.Circle(R), space, kind="hybrid", n_points=N)
    (terms,) = fields_at_design((prob,), np.array([l1, l2, 0, 0, 0, 0, 0.0]),
                                ("coverage", "lost_joint_limit", "lost_unreachable"))
    assert float(terms["coverage"]) == by_hand
    assert float(terms["lost_joint_limit"]) == 0.75 and float(terms["lost_unreachable"]) == 0.0


def test_a_joint_2_limit_on_the_ellipse_matches_the_threshold_radius(x64):
    l1, l2, qmin = 0.31319, 0.12788, -2.0
    # elbow up, |theta2| <= 2.0  <=>  r^2 >= r*^2 = L1^2 + L2^2 + 2 L1 L2 cos(2.0)
    r_star2 = l1**2 + l2**2 + 2 * l1 * l2 * np.cos(qmin)
    t = 2 * np.pi * np.arange(720) / 720
    r2 = (0.40 * np.cos(t)) ** 2 + (0.25 * np.sin(t)) ** 2
    inside = (r2 >= (l1 - l2) ** 2) & (r2 <= (l1 + l2) ** 2)
    expected = np.mean(inside & (r2 >= r_star2))
    assert 0.1 < expected < np.mean(inside)  # the limit binds on part of the path
    probs = {}
    for invariant in (True, False):  # the fast path, and every point solved (an obstacle far away)
        scene = Scene() if invariant else Scene((Disc((9.0, 9.0), 0.1),))
        space = ArmSpace(lengths=((0.05, 0.6), (0.05, 0.6)), limits=[None, (qmin, 0.5)], scene=scene)
        assert space.fast_path is invariant
        probs[invariant] = jm.problems.paper("ellipse", space=space)
    terms = fields_at_design(tuple(probs.values()), np.array([l1, l2, 0, 0, 0, 0, 0.0]), ("coverage",))
    for invariant, t in zip(probs, terms):
        assert float(t["coverage"]) == pytest.approx(expected, abs=1e-12), f"fast path: {invariant}"


def test_the_general_pipeline_equals_the_fast_path_and_the_paper_reward():
    """Float32, the paper's ellipse and rectangle: every point solved against the radii."""
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (64, 2)).astype(np.float32)
    a3 = np.concatenate([actions, np.zeros((64, 1), np.float32)], -1)
    for name in ("ellipse", "rectangle"):
        paper = jm.problems.paper(name)
        fast = paper.replace(space=ArmSpace())
        general = paper.replace(space=ArmSpace(scene=Scene((Disc((50.0, 50.0), 1.0),))))
        ref, r_fast, r_general = (np.asarray(r) for r in rewards_of_each((paper, fast, general), (a3, actions, actions)))
        np.testing.assert_allclose(r_fast, ref, atol=2e-6)
        np.testing.assert_allclose(r_general, ref, atol=2e-6)


def test_best_branch_keeps_the_better_of_up_and_down(rng):
    limits = [None, (0.2, 2.8)]  # only elbow-down postures are within the joint-2 limit
    actions = rng.uniform(-1, 1, (32, 2)).astype(np.float32)
    branches = ("up", "down", "best")
    probs = tuple(jm.problems.paper("ellipse", space=ArmSpace(limits=limits, branch=b)) for b in branches)
    r = dict(zip(branches, (np.asarray(x) for x in rewards_of_each(probs, (actions,) * 3))))  # one program
    np.testing.assert_allclose(r["best"], np.maximum(r["up"], r["down"]), rtol=1e-6)  # another branch's ops: rounding
    assert np.all(r["down"] >= r["up"]) and np.any(r["down"] > r["up"])


@jax.jit
def value_and_grads(actions, prob):
    """Rewards of a batch of actions ``(k, d)`` and each one's gradient ``(k, d)``: forward mode, one
    tangent per action coordinate, both in one program (cheaper to compile than reverse mode). The
    rewards do not couple the rows, so one ``jvp`` of the batch repeated ``d`` times, copy ``i``
    along ``e_i``, gives every partial derivative (cheaper to compile than a ``vmap`` over the
    tangents)."""
    k, d = actions.shape
    r, dr = jax.jvp(prob, (jnp.tile(actions, (d, 1)),), (jnp.repeat(jnp.eye(d, dtype=actions.dtype), k, axis=0),))
    return r[:k], dr.reshape(d, k).T


def test_smooth_feasibility_tends_to_the_exact_one_and_has_finite_gradients(x64):
    scene = Scene((Disc((0.2, 0.35), 0.05), Polygon([(-0.5, -0.5), (-0.2, -0.5), (-0.2, -0.3)]),
                   HalfPlane((0, -0.45), (0, 1))), clearance=0.01)
    space = ArmSpace(base=(0.02, 0.0), limits=[(-2.5, 2.5), (-2.8, -0.1)], radius=0.01, scene=scene)
    exact = jm.problems.paper("ellipse", space=space)
    actions = np.random.default_rng(5).uniform(-1, 1, (16, 2))
    r0 = np.asarray(rewards(exact, actions))
    errs = []
    for t in (1e-3, 1e-5, 1e-7):  # one program (the temperature is data): the rewards and their gradients
        r, g = value_and_grads(actions, exact.replace(temperature=t))
        assert np.all(np.isfinite(np.asarray(g))), t
        errs.append(np.max(np.abs(np.asarray(r) - r0)))
    assert errs[-1] < 1e-3 and errs[0] > errs[-1]


def test_the_constrained_optimum_equals_a_numpy_dense_grid(x64):
    """Two design variables, a post and a joint-1 limit: the ground truth's search against the
    NumPy reward on a dense grid."""
    task = jm.Rectangle(0.5, 0.3, center=(0.0, 0.35))
    discs = [((0.2013, 0.1387), 0.0607)]  # no sample exactly at a contact distance
    limits = [(0.0, np.pi), (-3.0, -0.3)]
    space = ArmSpace(lengths=((0.1, 0.7), (0.05, 0.5)), limits=limits, radius=0.01,
                     scene=Scene((Disc(*discs[0]),)))
    prob = jm.Problem(task, space, kind="hybrid", n_points=240)
    # blocks of 17 x 17 designs (a refinement window): the search compiles two block shapes, not three
    gt = ground_truth.optimum(prob, x64=True, resolution=81, chunk=17 * 17)
    band, pts = band_and_sample(task, 240)
    pts = np.asarray(pts)
    w = jm.Weights()
    b, a = (float(x) for x in band)

    def np_reward(d):
        cov, wn, *_ = np_terms(d, pts, limits, 0.01, discs)
        l1, l2 = d[:2]
        band = w.inner * max(b - abs(l1 - l2), 0) ** 2 + w.outer * max(l1 + l2 - a, 0) ** 2
        return wn - band - w.unr * (1 - cov) - w.length * (l1 + l2)

    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 31), np.linspace(-1, 1, 31)), -1).reshape(-1, 2)
    ours, designs = (np.asarray(x) for x in rewards_and_designs(prob, grid))
    ref = np.array([np_reward(d) for d in designs])
    # the same rewards on the grid, but where a sample sits on a limit or a contact to rounding
    # (then one sample's weight, W_unr / N, apart)
    one_sample = w.unr / 240
    diff = np.abs(ours - ref)
    assert np.mean(diff < 1e-9) > 0.99 and np.max(diff) < 2 * one_sample
    # the search's optimum is at least the grid's best and close to it; at the optimum a sample
    # is on an edge (the reward jumps there), so NumPy may count it one way or the other
    assert gt.reward >= ref.max() - 1e-12 and gt.reward - ref.max() < 5e-3
    assert abs(np_reward(gt.design) - gt.reward) < one_sample + 1e-9
    unconstrained = ground_truth.optimum(prob.replace(space=ArmSpace(lengths=((0.1, 0.7), (0.05, 0.5)))), x64=True,
                                         resolution=81, chunk=17 * 17)
    free_d = unconstrained.design
    *_, lj, lc = np_terms(free_d, pts, limits, 0.01, discs)
    assert lj + lc > 0  # the unconstrained optimum breaks a limit or hits the post


def test_methods_run_unchanged_on_an_arm_space():
    space = ArmSpace(base=((-0.1, 0.1), 0.05), limits=[(-2.0, 2.0), None],
                     scene=Scene((HalfPlane((0, -0.3), (0, 1)),)))
    prob = jm.problems.paper("ellipse", space=space, n_points=240)
    for m, b in (("cmaes", 64),):
        res = jm.optimize(m, prob, seeds=(1, 2), budget=b)
        np.testing.assert_allclose(np.asarray(rewards(prob, res.best_action)), np.asarray(res.best_reward), atol=1e-6)


def test_bad_arm_spaces_are_refused_naming_the_argument():
    cases = [
        (dict(limits=[(1.0, 0.0), None]), r"limits\[0\]"),
        (dict(limits=[(0.0, np.inf), None]), r"limits\[0\]"),
        (dict(limits=[None]), "limits"),
        (dict(radius=-0.1), "radius"),
        (dict(lengths=((0.3, 0.1), 0.2)), "lengths"),
        (dict(lengths=(0.1,)), "lengths"),  # three or more are an n-link cell (tests/test_nlink_cell.py)
        (dict(base=(np.nan, 0.0)), "base"),
        (dict(branch="left"), "branch"),
        (dict(lengths=(0.3, 0.2)), "design variable"),
    ]
    for kw, match in cases:
        with pytest.raises(ValueError, match=match):
            ArmSpace(**kw)
    with pytest.raises(TypeError, match="scene"):
        ArmSpace(scene=[Disc((0, 0), 1.0)])
