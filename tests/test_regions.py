"""Region tasks, polylines and weighted points (jaxmorph.regions, Points(weights=...)) against
geometry computed here in NumPy (float64): point-in-region tests, dense boundary scans for the
radial band, Green's theorem with Gauss-Legendre quadrature and midpoint grids for the area mean
of |p|^2, arc-length positions for the polyline, repeated points for weights."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.reward import reward_from_terms
from jaxmorph.scene import Disc, Scene

# Compilation is most of this module's time, and each program costs some on top of its size: the
# float64 facts of every task below are one program (float64_facts), the float32 ones another
# (float32_facts), and each test of tasks in problems or of batches compiles one or two more.
sample = jax.jit(lambda task, n: task.sample(n), static_argnums=1)

# a non-convex simple polygon (an L with a notch), away from the origin, and one around it
NOTCHED = [[0.1, 0.1], [0.6, 0.1], [0.6, 0.3], [0.35, 0.2], [0.3, 0.5], [0.1, 0.5]]
AROUND = [[-0.3, -0.2], [0.4, -0.25], [0.1, 0.05], [0.35, 0.4], [-0.2, 0.3]]
PATH = [[0.1, 0.0], [0.4, 0.1], [0.3, 0.45], [-0.2, 0.3]]


def regions():
    """(task, numpy inside-test, closed-form E[r^2] or None) for every region kind and sampling."""
    out = []
    for s in ("grid", "halton"):
        c = np.array([0.2, -0.1])
        out += [
            (jm.DiscRegion(0.3, center=c, sampling=s), lambda p, c=c: np.linalg.norm(p - c, axis=-1) <= 0.3,
             0.3**2 / 2 + c @ c),
            (jm.AnnulusRegion(0.1, 0.25, center=c, sampling=s),
             lambda p, c=c: (np.linalg.norm(p - c, axis=-1) >= 0.1) & (np.linalg.norm(p - c, axis=-1) <= 0.25),
             (0.1**2 + 0.25**2) / 2 + c @ c),
            (jm.RectangleRegion(0.7, 0.4, center=c, sampling=s),
             lambda p, c=c: (np.abs(p - c) <= [0.35, 0.2]).all(-1), (0.7**2 + 0.4**2) / 12 + c @ c),
            (jm.PolygonRegion(NOTCHED, sampling=s), lambda p: in_polygon(p, np.array(NOTCHED)), None),
            (jm.PolygonRegion(AROUND, center=(0.05, 0.0), sampling=s),
             lambda p: in_polygon(p, np.array(AROUND) + [0.05, 0.0]), None),
        ]
    return out


REGIONS = regions()
NS = (1, 7, 50, 3000)


CENTRED = (jm.DiscRegion(0.3), jm.AnnulusRegion(0.1, 0.3))  # the equal-area polar grid, 101 samples
SHIFT = (0.05, -0.02)  # the centre of the shifted polylines (4000 samples)


@jax.jit
def _float64_facts(regions, centred, paths, shifted):
    out = dict(regions=[([t.sample(n) for n in NS], t.band(), t.mean_sq_radius()) for t in regions],
               centred=[(t.sample(101), t.mean_sq_radius()) for t in centred],
               shifted=[(t.sample(4000), t.band(), t.mean_sq_radius()) for t in shifted])
    open_path, closed_path = paths
    out["paths"] = dict(open57=open_path.sample(57), closed57=closed_path.sample(57), closed50=closed_path.sample(50),
                        closed_length=closed_path.length())
    return out


@functools.cache
def float64_facts():
    """In float64, in one compiled program (NumPy out): ``regions``: for each of REGIONS its samples
    (for each of NS), band and E[r^2]; ``centred``: samples (101) and E[r^2] of CENTRED;
    ``paths``: of Polyline(PATH) open and closed, 57 samples, the closed one's 50 samples and its
    length; ``shifted``: samples (4000), band and E[r^2] of Polyline(PATH, center=SHIFT), open and
    closed."""
    with jax.enable_x64(True):
        paths = (jm.Polyline(PATH), jm.Polyline(PATH, closed=True))
        shifted = tuple(jm.Polyline(PATH, closed=closed, center=SHIFT) for closed in (False, True))
        out = _float64_facts([r[0] for r in REGIONS], CENTRED, paths, shifted)
        return jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), out)


def facts(i):
    """Samples (for each of NS), band and E[r^2] of REGIONS[i] in float64."""
    return float64_facts()["regions"][i]


def vertices_of(task):
    c = np.zeros(2) if task.center is None else np.asarray(task.center)
    return np.asarray(task.vertices, np.float64) + c


def in_polygon(p, v):
    """Even-odd rule, written independently (winding of edge crossings to the right)."""
    inside = np.zeros(len(p), bool)
    for (x0, y0), (x1, y1) in zip(v, np.roll(v, -1, 0)):
        straddle = (y0 > p[:, 1]) != (y1 > p[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (p[:, 1] - y0) * (x1 - x0) / (y1 - y0)
        inside ^= straddle & (p[:, 0] < xc)
    return inside


def boundary(task, m=200_000):
    """Dense points on the boundary of a region (for its band)."""
    t = np.linspace(0, 2 * np.pi, m, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t)], -1)
    c = np.zeros(2) if task.center is None else np.asarray(task.center)
    if isinstance(task, jm.DiscRegion):
        return c + float(task.radius) * ring
    if isinstance(task, jm.AnnulusRegion):
        return np.concatenate([c + float(task.inner) * ring, c + float(task.outer) * ring])
    if isinstance(task, jm.RectangleRegion):
        w, h = float(task.width) / 2, float(task.height) / 2
        v = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
    else:
        v = np.asarray(task.vertices)
    return c + edge_points(v, np.roll(v, -1, 0), m // len(v) + 1)


def edge_points(p, q, m):
    s = np.linspace(0, 1, m)[:, None, None]
    return (p + s * (q - p)).reshape(-1, 2)


def green_mean_sq(v):
    """Area mean of x^2 + y^2 over a polygon by Green's theorem, int (x^3/3 dy - y^3/3 dx) over the
    boundary, each edge by 3-point Gauss-Legendre (exact for the cubic integrand)."""
    g, wg = np.polynomial.legendre.leggauss(3)
    s, wg = (g + 1) / 2, wg / 2
    moment = area = 0.0
    for p, q in zip(v, np.roll(v, -1, 0)):
        d = q - p
        x, y = p[0] + s * d[0], p[1] + s * d[1]
        moment += np.sum(wg * (x**3 / 3 * d[1] - y**3 / 3 * d[0]))
        area += np.sum(wg * (x * d[1] - y * d[0])) / 2
    return moment / area


def grid_mean_sq(inside, lo, hi, m=1500):
    """Midpoint quadrature of |p|^2 over a region on an m x m grid of its bounding box."""
    xs = lo[0] + (np.arange(m) + 0.5) * (hi[0] - lo[0]) / m
    ys = lo[1] + (np.arange(m) + 0.5) * (hi[1] - lo[1]) / m
    p = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    p = p[inside(p)]
    return np.mean(np.sum(p * p, -1))


# ----------------------------------------------------------------------------------------------


def test_exact_counts_and_every_sample_inside():
    for i, (task, inside, _) in enumerate(REGIONS):
        for n, pts in zip(NS, facts(i)[0]):
            assert pts.shape == (n, 2), (task, n)
            assert np.all(np.isfinite(pts))
            # inside the region (within 1e-12 of it: a sample on the boundary would pass)
            assert np.all(inside(pts) | inside(pts + 1e-12) | inside(pts - 1e-12)), (task, pts[~inside(pts)])
            assert len(np.unique(pts.round(12), axis=0)) == n, task  # n distinct points


@functools.cache
def float32_facts():
    """In float32 (the default), in one compiled program: the 16 samples of a centred rectangle and
    the bands of tasks with the origin inside or outside (test_band_is_the_radial_extent)."""
    tasks = dict(disc=jm.DiscRegion(0.3, center=(0.1, 0.0)), hole=jm.AnnulusRegion(0.2, 0.3, center=(0.05, 0.0)),
                 annulus=jm.AnnulusRegion(0.2, 0.3, center=(0.5, 0.0)), polygon=jm.PolygonRegion(AROUND))
    with jax.enable_x64(False):
        out = jax.jit(lambda rect, tasks: (rect.sample(16), {k: t.band() for k, t in tasks.items()}))(
            jm.RectangleRegion(0.4, 0.2), tasks)
        return jax.tree_util.tree_map(np.asarray, out)


def test_grid_of_a_square_number_is_the_regular_grid():
    pts = float32_facts()[0]  # RectangleRegion(0.4, 0.2).sample(16)
    xs, ys = np.unique(pts[:, 0].round(12)), np.unique(pts[:, 1].round(12))
    np.testing.assert_allclose(xs, -0.2 + 0.1 * (np.arange(4) + 0.5), atol=1e-7)
    np.testing.assert_allclose(ys, -0.1 + 0.05 * (np.arange(4) + 0.5), atol=1e-7)


def test_band_is_the_radial_extent():
    for i, (task, inside, _) in enumerate(REGIONS):
        if task.sampling == "halton":
            continue  # the band does not depend on sampling
        lo, hi = facts(i)[1]
        r = np.linalg.norm(boundary(task), axis=-1)
        ref_lo = 0.0 if inside(np.zeros((1, 2)))[0] else r.min()
        assert abs(lo - ref_lo) < 1e-9 and abs(hi - r.max()) < 1e-9, (task, (lo, hi), (ref_lo, r.max()))
    # the origin inside the disc, the annulus hole, the rectangle and the polygon (min 0), and outside
    bands = float32_facts()[1]
    assert float(bands["disc"][0]) == 0  # DiscRegion(0.3, center=(0.1, 0.0))
    np.testing.assert_allclose(bands["hole"], (0.15, 0.35), atol=1e-7)  # AnnulusRegion(0.2, 0.3, center=(0.05, 0.0))
    np.testing.assert_allclose(bands["annulus"], (0.2, 0.8), atol=1e-7)  # AnnulusRegion(0.2, 0.3, center=(0.5, 0.0))
    assert float(bands["polygon"][0]) == 0  # PolygonRegion(AROUND)


def test_mean_sq_radius_closed_forms_and_quadrature():
    for i, (task, inside, closed_form) in enumerate(REGIONS):
        if task.sampling == "halton":
            continue
        m = facts(i)[2]
        if closed_form is not None:
            assert abs(m - closed_form) < 1e-12, task
        else:
            assert abs(m - green_mean_sq(vertices_of(task))) < 1e-12, task
        b = boundary(task, 4000)
        ref = grid_mean_sq(inside, b.min(0), b.max(0))
        assert abs(m - ref) < 2e-3 * m, (task, m, ref)  # the grid's boundary error is O(1 / 1500)


def test_sampled_mean_converges_to_the_area_mean():
    for i, (task, _, _) in enumerate(REGIONS):
        samples, _, m = facts(i)
        errs = [abs(np.mean(np.sum(samples[NS.index(n)] ** 2, -1)) - m) / m for n in (50, 3000)]
        # (a polygon's strip grid: second order in the strip height times its edges' slope dx/dy)
        assert errs[1] < 1e-2 and errs[1] < errs[0] + 1e-12, (task, errs)
    # the equal-area polar grid integrates r^2 exactly on a centred disc and annulus (CENTRED, float64)
    for pts, m in float64_facts()["centred"]:
        assert abs(np.mean(np.sum(pts**2, -1)) - float(m)) < 1e-13


# ----------------------------------------------------------------------------------------------
# Polyline


def arc_positions(pts, chain):
    """Arc length of each point along the vertex chain (the first segment within 1e-9 of it)."""
    p, q = chain[:-1], chain[1:]
    seg = np.linalg.norm(q - p, axis=-1)
    start = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    out = []
    for x in pts:
        for a, b, l, s0 in zip(p, q, seg, start):
            t = np.dot(x - a, b - a) / l**2
            if -1e-12 <= t <= 1 + 1e-12 and np.linalg.norm(a + t * (b - a) - x) < 1e-9:
                out.append(s0 + t * l)
                break
        else:
            raise AssertionError(f"{x} is on no segment")
    return np.array(out), seg.sum()


def test_polyline_equal_arc_length_steps():
    v = np.array(PATH)
    paths = float64_facts()["paths"]  # Polyline(PATH) and Polyline(PATH, closed=True), float64
    open_pts, closed_pts = paths["open57"], paths["closed57"]
    s, total = arc_positions(open_pts, v)
    assert len(s) == 57 and np.all(open_pts[0] == v[0]) and np.all(open_pts[-1] == v[-1])
    np.testing.assert_allclose(np.diff(s), total / 56, rtol=0, atol=1e-12)
    s, perim = arc_positions(closed_pts, np.concatenate([v, v[:1]]))
    assert len(s) == 57 and np.all(closed_pts[0] == v[0])
    np.testing.assert_allclose(np.diff(np.concatenate([s, [perim]])), perim / 57, rtol=0, atol=1e-12)
    assert abs(float(paths["closed_length"]) - perim) < 1e-12


@pytest.mark.parametrize("closed", [False, True])
def test_polyline_band_and_mean_sq_radius(closed):
    v = np.array(PATH) + SHIFT  # Polyline(PATH, closed=closed, center=SHIFT)
    chain = np.concatenate([v, v[:1]]) if closed else v
    dense = edge_points(chain[:-1], chain[1:], 200_000)
    r = np.linalg.norm(dense, axis=-1)
    seg = np.linalg.norm(np.diff(chain, axis=0), axis=-1)
    g, wg = np.polynomial.legendre.leggauss(2)  # exact for the quadratic |p(t)|^2
    quad = sum(l * np.sum(wg / 2 * np.sum((a + ((g + 1) / 2)[:, None] * (b - a)) ** 2, -1))
               for a, b, l in zip(chain[:-1], chain[1:], seg)) / seg.sum()
    pts, (lo, hi), m = float64_facts()["shifted"][int(closed)]  # float64
    lo, hi, m = float(lo), float(hi), float(m)
    assert abs(lo - r.min()) < 1e-9 and abs(hi - r.max()) < 1e-12
    assert abs(m - quad) < 1e-12
    assert abs(np.mean(np.sum(pts**2, -1)) - m) < 1e-3 * m


# ----------------------------------------------------------------------------------------------
# Weighted points


def points_facts(design, task):
    """Every reward kind of ``design`` on a Points ``task`` (the public ``jm.reward``; ``"default"``:
    its default kind), its band, E[r^2] and its squared radii with multiplicities."""
    kinds = {kind: jm.reward(design, task, kind) for kind in jm.REWARD_KINDS}
    kinds["default"] = jm.reward(design, task)
    return kinds, task.band(), task.mean_sq_radius(), task.radii_sq()


@jax.jit
def _weights_facts(design, tasks, actions, problems):
    """points_facts of each task and the rewards of each problem at the actions, in one program."""
    return [points_facts(design, t) for t in tasks], [prob(actions) for prob in problems]


def test_weights_equal_repeated_points():
    xy = np.array([[0.3, 0.1], [0.1, 0.45], [-0.2, -0.25]])
    weighted = jm.Points(xy, weights=[1.0, 2.0, 3.0])
    repeated = jm.Points(np.repeat(xy, [1, 2, 3], axis=0))
    dropped = jm.Points(xy, weights=[1.0, 0.0, 1.0])  # a zero weight drops the point
    design = np.random.default_rng(0).uniform([0.05, 0.05, -1], [0.6, 0.6, 1], (64, 3))
    # ArmSpace, fast path (base at the origin) and general path (a fixed base elsewhere)
    actions = np.random.default_rng(1).uniform(-1, 1, (32, 2))
    bases = ((0.0, 0.0), (0.05, -0.02))
    problems = [jm.Problem(task, jm.ArmSpace(base=base)) for base in bases for task in (weighted, repeated)]
    facts, rewards = _weights_facts(design, (weighted, repeated, dropped, jm.Points(xy[[0, 2]])), actions, problems)
    (r_w, band_w, msr_w, (r2, w)), (r_r, band_r, msr_r, _), dropped_facts, kept_facts = facts
    for kind in jm.REWARD_KINDS:
        np.testing.assert_allclose(r_w[kind], r_r[kind], rtol=1e-6, atol=1e-6, err_msg=kind)
    np.testing.assert_allclose(band_w, band_r)
    np.testing.assert_allclose(msr_w, msr_r, rtol=1e-6)
    np.testing.assert_allclose(w, [0.5, 1.0, 1.5])
    # a zero weight drops the point: from the band as well
    np.testing.assert_allclose(dropped_facts[0]["default"], kept_facts[0]["default"], rtol=1e-6, atol=1e-6)
    for i, base in enumerate(bases):
        np.testing.assert_allclose(rewards[2 * i], rewards[2 * i + 1], rtol=1e-6, atol=1e-6, err_msg=str(base))


# ----------------------------------------------------------------------------------------------
# In problems


@jax.jit
def _cell_facts(design, task, problems, actions, free_base, free_actions):
    """In one program: the coverage of the reward terms of ``design`` on ``task`` (50 samples); the
    rewards, the coverage and the designs of ``actions`` for each problem (only what the test
    reads: XLA drops the rest); the rewards of ``free_base`` at ``free_actions``. Each problem's
    terms are traced once, its rewards combined from them as ``prob(actions)`` does (the same bits;
    tracing them twice cost a second of compilation)."""
    cells = []
    for prob in problems:
        terms = prob.terms(actions)
        cells.append((reward_from_terms(terms, prob.kind), terms.coverage, prob.space.to_design(actions)))
    return jm.reward_terms(design, task, n_points=50).coverage, cells, free_base(free_actions)


def test_regions_in_the_reward_and_in_a_cell():
    task = REGIONS[3][0]  # the notched polygon, grid
    design = np.array([[0.3, 0.25, 0.0], [0.4, 0.1, 0.0], [0.2, 0.2, 0.0]])
    # a cell: no limits, a post far away (the general path); coverage is the share of reachable samples
    far = Scene((Disc(center=(10.0, 10.0), radius=0.1),))
    path = jm.Polyline(PATH, closed=True)
    cases = ((REGIONS[0][0], facts(0)[0][NS.index(50)]), (REGIONS[8][0], facts(8)[0][NS.index(50)]),
             (path, float64_facts()["paths"]["closed50"]))  # (task, its 50 samples in float64)
    problems = [jm.Problem(t, jm.ArmSpace(scene=far), n_points=50) for t, _ in cases]
    assert not any(prob.space.fast_path for prob in problems)
    actions = np.random.default_rng(2).uniform(-1, 1, (16, 2))
    # a free base: the region is shifted to each design's base
    free_base = jm.Problem(REGIONS[3][0], jm.ArmSpace(base=((-0.2, 0.2), (-0.2, 0.2))), n_points=50)
    coverage, cells, free_rewards = _cell_facts(design, task, problems, actions, free_base,
                                                np.random.default_rng(3).uniform(-1, 1, (8, 4)))
    r = np.linalg.norm(facts(3)[0][NS.index(50)], axis=-1)
    l1, l2 = design[:, :1], design[:, 1:2]
    np.testing.assert_allclose(coverage, np.mean((r >= np.abs(l1 - l2)) & (r <= l1 + l2), -1), atol=1e-7)
    for (task, pts), (values, coverage, d) in zip(cases, cells):
        assert np.all(np.isfinite(np.asarray(values)))
        d = np.asarray(d, np.float64)
        r = np.linalg.norm(pts, axis=-1)
        lo, hi = np.abs(d[:, :1] - d[:, 1:2]), d[:, :1] + d[:, 1:2]
        reach = (r >= lo) & (r <= hi)
        near = (np.abs(r - lo) < 1e-5) | (np.abs(r - hi) < 1e-5)  # float32 samples may fall either side
        assert reach.mean() not in (0.0, 1.0)
        assert np.all(np.abs(np.asarray(coverage) - reach.mean(-1)) <= near.mean(-1) + 1e-6), task
    assert np.all(np.isfinite(np.asarray(free_rewards)))


def test_problem_files():
    load = jm.problem_file.loads
    prob = load('[task]\nkind = "annulus_region"\ninner = 0.1\nouter = 0.3\ncenter = [0.2, 0.1]\nsampling = "halton"\n')
    assert isinstance(prob.task, jm.AnnulusRegion) and prob.task.sampling == "halton"
    prob = load('[task]\nkind = "polyline"\nvertices = [[0.1, 0], [0.4, 0.1], [0.3, 0.4]]\nclosed = true\n')
    assert isinstance(prob.task, jm.Polyline) and prob.task.closed
    prob = load('[task]\nkind = "points"\nxy = [[0.1, 0], [0.4, 0.1]]\nweights = [1, 3]\n')
    np.testing.assert_array_equal(prob.task.weights, [1, 3])
    for kind, extra in (("disc_region", "radius = 0.2"), ("rectangle_region", "width = 0.2\nheight = 0.1"),
                        ("polygon_region", "vertices = [[0.1, 0], [0.4, 0.1], [0.3, 0.4]]")):
        assert load(f'[task]\nkind = "{kind}"\n{extra}\n').task.sampling == "grid"
    bad = [
        ('[task]\nkind = "disc_region"\nradius = 0.2\nsampling = "sobol"\n', ":4: task.sampling: unknown value"),
        ('[task]\nkind = "annulus_region"\ninner = 0.3\nouter = 0.2\n', ":3: task.inner: inner must be < outer"),
        ('[task]\nkind = "polygon_region"\nvertices = [[0, 0], [1, 1]]\n', ":3: task.vertices: vertices must"),
        ('[task]\nkind = "polyline"\nvertices = [[0, 0], [1, 1]]\nclosed = 1\n', ":4: task.closed: must be true"),
        ('[task]\nkind = "points"\nxy = [[0, 0.1], [1, 1]]\nweights = [1, -1]\n', ":4: task.weights: weights must"),
        ('[task]\nkind = "points"\nxy = [[0, 0.1]]\nweights = [1, "a"]\n', ":4: task.weights[1]: must be a number"),
        ('[task]\nkind = "polyline"\nvertices = [[0, 0], [1, 1]]\nsampling = "grid"\n',
         ":4: task.sampling: unknown key"),
    ]
    for text, message in bad:
        with pytest.raises(ValueError) as err:
            load(text)
        assert message in str(err.value), (text, str(err.value))


def test_bad_inputs_name_the_argument():
    cases = [
        (lambda: jm.DiscRegion(0.0), "radius"),
        (lambda: jm.DiscRegion(-0.1), "radius"),
        (lambda: jm.AnnulusRegion(0.3, 0.2), "inner"),
        (lambda: jm.AnnulusRegion(0.2, 0.2), "inner"),
        (lambda: jm.AnnulusRegion(0.0, 0.2), "inner"),
        (lambda: jm.RectangleRegion(0.2, -1.0), "height"),
        (lambda: jm.DiscRegion(0.2, sampling="sobol"), "sampling"),
        (lambda: jm.PolygonRegion([[0, 0], [1, 0]]), "vertices"),
        (lambda: jm.PolygonRegion([[0, 0], [1, 0], [0, 1], [1, 1]]), "vertices"),  # a bow tie
        (lambda: jm.PolygonRegion([[0, 0], [2, 0], [2, 1], [1, -1], [0, 1]]), "vertices"),  # edges cross
        (lambda: jm.PolygonRegion([[0, 0], [1, 0], [2, 0]]), "vertices"),  # no area
        (lambda: jm.PolygonRegion([[0, 0], [1, 0], [1, 0], [0, 1]]), "vertices"),  # a repeated corner
        (lambda: jm.PolygonRegion([[0, 0], [1, 0], [0, np.nan]]), "vertices"),
        (lambda: jm.PolygonRegion(NOTCHED, sampling="random"), "sampling"),
        (lambda: jm.Polyline([[0, 0]]), "vertices"),
        (lambda: jm.Polyline([[0, 0], [1, 0], [1, 0]]), "vertices"),
        (lambda: jm.Polyline([[0, 0], [1, 0], [0, 0]], closed=True), "vertices"),
        (lambda: jm.Polyline(PATH).sample(1), "n_points"),
        (lambda: jm.DiscRegion(0.2).sample(0), "n_points"),
        (lambda: jm.PolygonRegion(NOTCHED).sample(0), "n_points"),
        (lambda: jm.Points([[0.1, 0.0], [0.2, 0.0]], weights=[1.0, -1.0]), "weights"),
        (lambda: jm.Points([[0.1, 0.0], [0.2, 0.0]], weights=[0.0, 0.0]), "weights"),
        (lambda: jm.Points([[0.1, 0.0], [0.2, 0.0]], weights=[1.0, np.inf]), "weights"),
        (lambda: jm.Points([[0.1, 0.0], [0.2, 0.0]], weights=[1.0, 1.0, 1.0]), "weights"),
    ]
    for make, name in cases:
        with pytest.raises(ValueError, match=name):
            make()
    with pytest.raises(TypeError, match="closed"):
        jm.Polyline(PATH, closed=1)


def test_pytree_and_batches():
    disc = jm.DiscRegion(jnp.array([0.2, 0.3]), center=(0.1, 0.0))
    assert disc.batch_shape == (2,) and sample(disc, 10).shape == (2, 10, 2)
    poly = jm.PolygonRegion(np.stack([np.array(NOTCHED), np.array(NOTCHED) * 0.5]))
    assert poly.batch_shape == (2,)
    moved = poly.replace(center=jnp.array([0.1, 0.2]))
    *both, msr = jax.jit(lambda a, b: (a.sample(12), b.sample(12), a.mean_sq_radius()))(poly, moved)
    both, msr = [np.asarray(x) for x in both], np.asarray(msr)  # indexed in NumPy (no eager ops)
    np.testing.assert_allclose(msr[1], 0.25 * msr[0], rtol=1e-6)
    assert both[0].shape == (2, 12, 2)
    np.testing.assert_allclose(both[1], both[0] + np.array([0.1, 0.2]), atol=1e-6)
    np.testing.assert_allclose(both[0][1], 0.5 * both[0][0], atol=1e-6)  # the strip grid scales with the polygon
    leaves, tree = jax.tree_util.tree_flatten(jm.AnnulusRegion(0.1, 0.2, sampling="halton"))
    assert len(leaves) == 2 and jax.tree_util.tree_unflatten(tree, leaves).sampling == "halton"
