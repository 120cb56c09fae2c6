"""Tests of jaxmorph.tasks against independent NumPy geometry (float64).

Every expected value here is computed in this file from the issue's sampling spec and the paper's
formulas (Section 4.2, Table 7, Appendix A), never read back from jaxmorph.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm

# --------------------------------------------------------------------------------------------
# Independent reference geometry
# --------------------------------------------------------------------------------------------


def ref_ellipse(a, b, n, center=(0.0, 0.0)):
    t = 2 * np.pi * np.arange(n) / n
    return np.stack([a * np.cos(t), b * np.sin(t)], -1) + np.asarray(center, float)


def ref_rectangle(w, h, n, center=(0.0, 0.0)):
    """Arc-length sampling from (-w/2, -h/2), counter-clockwise, bottom edge first (scalar loop)."""
    perim = 2 * (w + h)
    out = []
    for k in range(n):
        s = k * perim / n
        if s <= w:
            p = (-w / 2 + s, -h / 2)
        elif s <= w + h:
            p = (w / 2, -h / 2 + (s - w))
        elif s <= 2 * w + h:
            p = (w / 2 - (s - w - h), h / 2)
        else:
            p = (-w / 2, h / 2 - (s - 2 * w - h))
        out.append(p)
    return np.asarray(out) + np.asarray(center, float)


def rectangle_at(w, h, s, center=None):
    """Points at arc lengths ``s`` (vectorised; for dense samples)."""
    bottom, right, top = s < w, s < w + h, s < 2 * w + h
    x = np.where(bottom, -w / 2 + s, np.where(right, w / 2, np.where(top, w / 2 - (s - w - h), -w / 2)))
    y = np.where(bottom, -h / 2, np.where(right, -h / 2 + s - w, np.where(top, h / 2, h / 2 - (s - 2 * w - h))))
    return np.stack([x, y], -1) + (np.zeros(2) if center is None else np.asarray(center))


def rectangle_arc_length(p, w, h):
    """Arc length of a boundary point p (centred rectangle), measured from (-w/2, -h/2), CCW."""
    x, y = p
    tol = 1e-6
    if abs(y + h / 2) < tol and x < w / 2 - tol:
        return x + w / 2
    if abs(x - w / 2) < tol and y < h / 2 - tol:
        return w + y + h / 2
    if abs(y - h / 2) < tol and x > -w / 2 + tol:
        return w + h + (w / 2 - x)
    assert abs(x + w / 2) < tol, p
    return 2 * w + h + (h / 2 - y)


def paper_band(task_kind, p):
    """The paper's band [b, a] (Section 4.2) for centred paths."""
    if task_kind == "circle":
        return p, p
    if task_kind == "ellipse":
        return min(p), max(p)
    w, h = p
    return 0.5 * min(w, h), 0.5 * np.hypot(w, h)


def paper_mean_sq_radius(task_kind, p):
    """Appendix A closed forms."""
    if task_kind == "circle":
        return p**2
    if task_kind == "ellipse":
        a, b = p
        return 0.5 * (a * a + b * b)
    w, h = p
    return (w**3 + 3 * w * h**2 + 3 * h * w**2 + h**3) / (12 * (w + h))


def make(task_kind, p, center=None):
    if task_kind == "circle":
        return jm.Circle(p, center=center)
    if task_kind == "ellipse":
        return jm.Ellipse(*p, center=center)
    return jm.Rectangle(*p, center=center)


def ref_sample(task_kind, p, n, center=None):
    c = (0.0, 0.0) if center is None else center
    if task_kind == "circle":
        return ref_ellipse(p, p, n, c)
    if task_kind == "ellipse":
        return ref_ellipse(*p, n, c)
    return ref_rectangle(*p, n, c)


SHAPES = [
    ("circle", 0.4),
    ("circle", 0.13),
    ("ellipse", (0.40, 0.25)),
    ("ellipse", (0.2, 0.55)),
    ("rectangle", (0.70, 0.40)),
    ("rectangle", (0.3, 0.9)),
]
# Off-centre: origin inside the path, near it, and outside it.
CENTERS = [None, (0.05, -0.1), (-0.31, 0.22), (1.0, 0.7)]


def f64(x):
    return np.asarray(x, np.float64)


# Sample counts used below: n divisible by 4, by 2 only, and odd, small and large.
NS = (1, 3, 4, 8, 10, 37, 64, 101, 720)
NR = (720, 12, 4, 10, 2, 7, 1)  # radii_sq: the three symmetry cases of the compression


def _describer(ns):
    @jax.jit
    def describe(t):
        """Everything a task computes, in one compiled call per task structure and dtype."""
        return {
            "sample": {n: t.sample(n) for n in ns},
            "radii_sq": {n: t.radii_sq(n) for n in NR},
            "band": t.band(),
            "msr": t.mean_sq_radius(),
        }

    return describe


# The tests read off-centre paths at 64 and 720 samples only: their program leaves out the other
# sample counts (each sample count adds to the compile time of every task structure).
NS_OFF = (64, 720)
_describe_centred, _describe_off = _describer(NS), _describer(NS_OFF)


def describe(t):
    return (_describe_centred if t.center is None else _describe_off)(t)


# The float32 checks need only the paper's N = 720 (a smaller program to compile).
paper_n_f32 = jax.jit(lambda t: (t.sample(720), t.radii_sq(720), t.band()))


def j_sample(t, n):
    return describe(t)["sample"][n]


def j_radii_sq(t, n):
    return describe(t)["radii_sq"][n]


def j_band(t):
    return describe(t)["band"]


def j_msr(t):
    return describe(t)["msr"]


# --------------------------------------------------------------------------------------------
# sample()
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind,p", SHAPES)
def test_sample_follows_spec(kind, p, x64):
    for n in NS:
        got = f64(j_sample(make(kind, p), n))
        assert got.shape == (n, 2)
        np.testing.assert_allclose(got, ref_sample(kind, p, n), atol=1e-12)


def test_sample_float32_close_to_float64_spec():
    for kind, p in SHAPES:
        got = paper_n_f32(make(kind, p))[0]
        assert got.dtype == jnp.float32
        np.testing.assert_allclose(f64(got), ref_sample(kind, p, 720), atol=1e-6)


def test_ellipse_specific_points(x64):
    pts = f64(j_sample(jm.Ellipse(0.4, 0.25), 4))  # t = 0, pi/2, pi, 3 pi/2
    np.testing.assert_allclose(pts, [[0.4, 0], [0, 0.25], [-0.4, 0], [0, -0.25]], atol=1e-15)
    pts = f64(j_sample(jm.Circle(2.0), 8))
    s = np.sqrt(2.0)
    np.testing.assert_allclose(
        pts, [[2, 0], [s, s], [0, 2], [-s, s], [-2, 0], [-s, -s], [0, -2], [s, -s]], atol=1e-14
    )


def test_rectangle_specific_points(x64):
    # Unit square, 8 samples: corners and edge midpoints, CCW from the bottom-left corner.
    pts = f64(j_sample(jm.Rectangle(1.0, 1.0), 8))
    expected = [[-0.5, -0.5], [0, -0.5], [0.5, -0.5], [0.5, 0], [0.5, 0.5], [0, 0.5], [-0.5, 0.5], [-0.5, 0]]
    np.testing.assert_allclose(pts, expected, atol=1e-14)
    # The paper's rectangle, P = 2.2: s = 0, 0.55, 1.1, 1.65.
    pts = f64(j_sample(jm.Rectangle(0.7, 0.4), 4))
    np.testing.assert_allclose(pts, [[-0.35, -0.2], [0.2, -0.2], [0.35, 0.2], [-0.2, 0.2]], atol=1e-14)
    # Bottom edge first: the first samples lie on y = -h/2 with x increasing.
    pts = f64(j_sample(jm.Rectangle(0.7, 0.4), 720))
    assert np.allclose(pts[:50, 1], -0.2) and np.all(np.diff(pts[:50, 0]) > 0)


@pytest.mark.parametrize("w,h,n", [(0.7, 0.4, 720), (0.3, 0.9, 37), (1.0, 1.0, 10), (0.5, 0.05, 101)])
def test_rectangle_arc_length_spacing(w, h, n, x64):
    pts = f64(j_sample(jm.Rectangle(w, h), n))
    perim = 2 * (w + h)
    # Every sample is on the boundary ...
    np.testing.assert_allclose(np.maximum(np.abs(pts[:, 0]) / (w / 2), np.abs(pts[:, 1]) / (h / 2)), 1.0)
    # ... at arc length k P / n, so consecutive samples are P / n apart along the perimeter.
    s = np.array([rectangle_arc_length(q, w, h) for q in pts])
    np.testing.assert_allclose(s, np.arange(n) * perim / n, atol=1e-9)
    ds = np.diff(np.append(s, perim))
    np.testing.assert_allclose(ds, perim / n, atol=1e-9)
    # Counter-clockwise: a positive signed (shoelace) area.
    if n >= 4:
        x, y = pts[:, 0], pts[:, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        assert area > 0


@pytest.mark.parametrize("kind,p", SHAPES)
def test_center_shifts_samples(kind, p, x64):
    base = f64(j_sample(make(kind, p), 64))
    for center in CENTERS[1:]:
        moved = f64(j_sample(make(kind, p, center), 64))
        np.testing.assert_allclose(moved, base + np.asarray(center), atol=1e-14)
        np.testing.assert_allclose(moved, ref_sample(kind, p, 64, center), atol=1e-12)


# --------------------------------------------------------------------------------------------
# radii_sq(): symmetry-compressed multiset of |p_k|^2
# --------------------------------------------------------------------------------------------


def expand_multiset(r2, weight):
    r2 = f64(r2)
    weight = f64(weight)
    counts = np.rint(weight).astype(int)
    np.testing.assert_array_equal(weight, counts)  # integer-valued weights
    assert np.all(counts >= 1)
    return np.sort(np.repeat(r2, counts))


@pytest.mark.parametrize("kind,p", SHAPES)
@pytest.mark.parametrize("center", CENTERS[:3])
def test_radii_sq_is_multiset_of_sample_radii(kind, p, center, x64):
    task = make(kind, p, center)
    for n in NR:
        r2, weight = j_radii_sq(task, n)
        assert r2.shape[-1] == weight.shape[-1]
        assert float(np.asarray(weight).sum()) == n
        pts = ref_sample(kind, p, n, center)
        expected = np.sort(np.sum(pts * pts, -1))
        np.testing.assert_allclose(expand_multiset(r2, weight), expected, atol=1e-12, err_msg=f"n={n}")


def test_radii_sq_compresses_centred_paper_paths():
    assert paper_n_f32(jm.Circle(0.4))[1][0].shape[-1] < 720 / 4
    assert paper_n_f32(jm.Ellipse(0.4, 0.25))[1][0].shape[-1] <= 720 / 4 + 1
    assert paper_n_f32(jm.Rectangle(0.7, 0.4))[1][0].shape[-1] <= 720 / 2


def test_radii_sq_float32_multiset():
    for kind, p in SHAPES:
        r2, weight = paper_n_f32(make(kind, p))[1]
        pts = ref_sample(kind, p, 720)
        np.testing.assert_allclose(expand_multiset(r2, weight), np.sort(np.sum(pts**2, -1)), atol=1e-6)


# --------------------------------------------------------------------------------------------
# band()
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind,p", SHAPES)
def test_band_centred_equals_paper_formulas(kind, p, x64):
    lo, hi = j_band(make(kind, p))
    np.testing.assert_allclose([float(lo), float(hi)], paper_band(kind, p), rtol=1e-14)


def test_band_paper_values():
    # Table 7 values: ellipse [0.25, 0.40], rectangle [0.20, sqrt(0.65)/2], circle [0.4, 0.4].
    np.testing.assert_allclose(paper_n_f32(jm.Ellipse(0.40, 0.25))[2], (0.25, 0.40), rtol=1e-7)
    np.testing.assert_allclose(paper_n_f32(jm.Rectangle(0.70, 0.40))[2], (0.20, np.sqrt(0.65) / 2), rtol=1e-7)
    np.testing.assert_allclose(paper_n_f32(jm.Circle(0.4))[2], (0.4, 0.4), rtol=1e-7)


@pytest.mark.parametrize("kind,p", SHAPES)
@pytest.mark.parametrize("center", CENTERS)
def test_band_is_radial_extent_of_dense_sample(kind, p, center, x64):
    n_dense = 400_000
    if kind == "rectangle":
        w, h = p
        pts = rectangle_at(w, h, np.linspace(0, 2 * (w + h), n_dense, endpoint=False), center)
        spacing = 2 * (w + h) / n_dense
    else:
        pts = ref_sample(kind, p, n_dense, center)
        spacing = 2 * np.pi * np.max(p) / n_dense
    r = np.hypot(pts[:, 0], pts[:, 1])
    lo, hi = j_band(make(kind, p, center))
    # The band is the exact extent; a dense sample can only miss it by a fraction of the spacing.
    assert float(lo) <= r.min() + 1e-12 and float(hi) >= r.max() - 1e-12
    np.testing.assert_allclose([float(lo), float(hi)], [r.min(), r.max()], atol=spacing)


def test_band_off_centre_ellipse_precise(x64):
    # Extent of an off-centre ellipse to 1e-9 against a 1e6-point sample (quadratic convergence).
    for a, b, c in [(0.4, 0.25, (0.05, -0.1)), (0.3, 0.5, (0.2, 0.45)), (0.4, 0.25, (1.0, 0.7))]:
        pts = ref_ellipse(a, b, 1_000_000, c)
        r = np.hypot(pts[:, 0], pts[:, 1])
        lo, hi = j_band(jm.Ellipse(a, b, center=c))
        np.testing.assert_allclose([float(lo), float(hi)], [r.min(), r.max()], atol=1e-9)


def test_band_of_points():
    xy = np.array([[0.1, 0.2], [-0.3, 0.0], [0.0, 0.05], [0.2, -0.2]])
    lo, hi = jax.jit(lambda t: t.band())(jm.Points(xy))
    r = np.hypot(xy[:, 0], xy[:, 1])
    np.testing.assert_allclose([float(lo), float(hi)], [r.min(), r.max()], rtol=1e-6)


# --------------------------------------------------------------------------------------------
# mean_sq_radius()
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind,p", SHAPES)
@pytest.mark.parametrize("center", CENTERS)
def test_mean_sq_radius_closed_form_and_sample_mean(kind, p, center, x64):
    got = float(j_msr(make(kind, p, center)))
    c2 = 0.0 if center is None else float(np.sum(np.square(center)))
    # Appendix A closed form (+ |c|^2 for an off-centre path: the path's mean point is its centre).
    np.testing.assert_allclose(got, paper_mean_sq_radius(kind, p) + c2, rtol=1e-12)
    # Sample mean of r^2 over a large uniform sample.
    if kind == "rectangle":
        w, h = p
        pts = rectangle_at(w, h, (np.arange(200_000) + 0.5) * 2 * (w + h) / 200_000, center)  # midpoints
    else:
        pts = ref_sample(kind, p, 200_000, center)
    np.testing.assert_allclose(got, np.mean(np.sum(pts**2, -1)), rtol=1e-6)


def test_mean_sq_radius_matches_jaxmorph_samples(x64):
    # Sample means over the paper's 720 samples: exact for the ellipse (a trigonometric
    # polynomial), O(1/n^2) for the rectangle (a periodic, piecewise-quadratic r^2(s)).
    for kind, p in SHAPES:
        for center in CENTERS[:2]:
            task = make(kind, p, center)
            pts = f64(j_sample(task, 720))
            np.testing.assert_allclose(float(j_msr(task)), np.mean(np.sum(pts**2, -1)), rtol=5e-5)


def test_mean_sq_radius_of_points():
    xy = np.random.default_rng(0).normal(size=(33, 2))
    msr = jax.jit(lambda t: t.mean_sq_radius())(jm.Points(xy))
    np.testing.assert_allclose(float(msr), np.mean(np.sum(xy**2, -1)), rtol=1e-6)


# --------------------------------------------------------------------------------------------
# Batches, jit, vmap, pytrees
# --------------------------------------------------------------------------------------------


def _batched_cases():
    rng = np.random.default_rng(3)
    k = 4
    a = rng.uniform(0.1, 0.6, k)
    b = rng.uniform(0.1, 0.6, k)
    c = rng.uniform(-0.2, 0.2, (k, 2))
    return [
        (jm.Circle(0.3, center=c), [jm.Circle(0.3, center=c[i]) for i in range(k)]),
        (jm.Ellipse(a, 0.25), [jm.Ellipse(a[i], 0.25) for i in range(k)]),
        (jm.Ellipse(a, b, center=c), [jm.Ellipse(a[i], b[i], center=c[i]) for i in range(k)]),
        (jm.Rectangle(a, b), [jm.Rectangle(a[i], b[i]) for i in range(k)]),
        (jm.Points(rng.normal(size=(k, 9, 2))), None),
    ]


def _all_methods(t, n):
    return t.sample(n), t.radii_sq(n), t.band(), t.mean_sq_radius()


j_all = jax.jit(_all_methods, static_argnums=1)


def _describe_all(t, n):
    """``_all_methods(t, n)`` read from ``describe``'s program (compiled already for the single
    tasks' structures by the tests above: no program of their own)."""
    d = describe(t)
    return d["sample"][n], d["radii_sq"][n], d["band"], d["msr"]


@pytest.mark.parametrize("case", range(5))
def test_batched_task_equals_loop(case, x64):
    batched, singles = _batched_cases()[case]
    if singles is None:  # Points
        singles = [jm.Points(batched.xy[i]) for i in range(batched.xy.shape[0])]
        n, single = None, j_all
    else:
        n, single = 720, _describe_all  # 720: one of the sample counts describe computes
    assert batched.batch_shape == (len(singles),)
    got = j_all(batched, n)
    loop = [single(t, n) for t in singles]
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *loop)
    sample, (r2, w), band, msr = got
    chex.assert_trees_all_close(
        (sample, r2, band, msr), (stacked[0], stacked[1][0], stacked[2], stacked[3]), atol=1e-12
    )
    chex.assert_trees_all_close(w, loop[0][1][1])


def test_tasks_pass_through_jit_and_vmap():
    rng = np.random.default_rng(4)
    a = rng.uniform(0.1, 0.6, 3).astype(np.float32)
    b = rng.uniform(0.1, 0.6, 3).astype(np.float32)
    c = rng.uniform(-0.2, 0.2, (3, 2)).astype(np.float32)
    vm = jax.jit(jax.vmap(lambda t: _all_methods(t, 16)))
    for batched in [jm.Ellipse(a, b, center=c), jm.Rectangle(a, b)]:
        singles = [jax.tree_util.tree_map(lambda x, i=i: np.asarray(x)[i], batched) for i in range(3)]
        loop = [j_all(t, 16) for t in singles]
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *loop)
        got = vm(batched)
        chex.assert_trees_all_close(got[0], stacked[0], atol=1e-6)
        chex.assert_trees_all_close(got[1][0], stacked[1][0], atol=1e-6)
        chex.assert_trees_all_close(got[2:], stacked[2:], atol=1e-6)


def test_task_is_a_pytree():
    t = jm.Ellipse(0.4, 0.25, center=(0.1, 0.0))
    leaves, treedef = jax.tree_util.tree_flatten(t)
    assert len(leaves) == 3
    t2 = jax.tree_util.tree_unflatten(treedef, [2 * x for x in leaves])
    assert isinstance(t2, jm.Ellipse)
    np.testing.assert_allclose(float(t2.a), 0.8)
    assert len(jax.tree_util.tree_leaves(jm.Circle(0.4))) == 1  # center=None is no leaf
    with pytest.raises(AttributeError):
        t.a = 1.0
    assert float(t.replace(a=0.3).a) == pytest.approx(0.3)


def test_grad_through_task_parameters(x64):
    # d E[r^2] / d(a, b) = (a, b) for the ellipse; its band [b, a] has d a / d a = 1 (a > b).
    # (each gradient jitted: one program rather than its operations one by one)
    g = jax.jit(jax.grad(lambda a, b: jm.Ellipse(a, b).mean_sq_radius(), argnums=(0, 1)))(0.4, 0.25)
    np.testing.assert_allclose(g, (0.4, 0.25), rtol=1e-12)
    np.testing.assert_allclose(float(jax.jit(jax.grad(lambda a: jm.Ellipse(a, 0.25).band()[1]))(0.4)), 1.0)
    # The rectangle's outer band radius sqrt(w^2 + h^2) / 2 has derivative w / (2 sqrt(w^2 + h^2)).
    g = jax.jit(jax.grad(lambda w: jm.Rectangle(w, 0.4).band()[1]))(0.7)
    np.testing.assert_allclose(float(g), 0.7 / 2 / np.hypot(0.7, 0.4), rtol=1e-12)


def test_points_roundtrip():
    xy = np.random.default_rng(5).normal(size=(11, 2))
    p = jm.Points(xy)
    assert p.n_points == 11 and p.batch_shape == ()
    np.testing.assert_allclose(p.sample(), xy, rtol=1e-6)
    np.testing.assert_allclose(p.sample(11), xy, rtol=1e-6)
    r2, w = p.radii_sq()
    np.testing.assert_allclose(r2, np.sum(xy**2, -1), rtol=1e-6)
    np.testing.assert_array_equal(w, np.ones(11))
    jitted = jax.jit(lambda q: q.sample())(p)
    np.testing.assert_allclose(jitted, xy, rtol=1e-6)


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------

BAD_SIZES = [
    (lambda: jm.Circle(-1.0), ValueError, r"radius.*-1\.0"),
    (lambda: jm.Circle(0.0), ValueError, r"radius.*0\.0"),
    (lambda: jm.Circle(np.nan), ValueError, r"radius.*nan"),
    (lambda: jm.Circle(np.inf), ValueError, r"radius.*inf"),
    (lambda: jm.Circle([0.3, -0.2]), ValueError, r"radius.*-0\.2"),
    (lambda: jm.Ellipse(0.4, -0.25), ValueError, r"\bb\b.*-0\.25"),
    (lambda: jm.Ellipse(np.inf, 0.25), ValueError, r"\ba\b.*inf"),
    (lambda: jm.Ellipse(0.0, 0.25), ValueError, r"\ba\b.*0\.0"),
    (lambda: jm.Rectangle(0.0, 0.4), ValueError, r"width.*0\.0"),
    (lambda: jm.Rectangle(0.7, -np.inf), ValueError, r"height.*-inf"),
    (lambda: jm.Rectangle(0.7, np.nan), ValueError, r"height.*nan"),
    (lambda: jm.Rectangle("wide", 0.4), TypeError, r"width.*'wide'"),
    (lambda: jm.Circle(0.4, center=(1.0, 2.0, 3.0)), ValueError, r"center.*\(3,\)"),
    (lambda: jm.Circle(0.4, center=1.0), ValueError, r"center.*\(\)"),
    (lambda: jm.Ellipse(0.4, 0.2, center=(np.nan, 0.0)), ValueError, r"center.*nan"),
    (lambda: jm.Rectangle(0.4, 0.2, center=(0.0, np.inf)), ValueError, r"center.*inf"),
    (lambda: jm.Points(np.zeros((5, 3))), ValueError, r"xy.*\(5, 3\)"),
    (lambda: jm.Points(np.zeros((0, 2))), ValueError, r"xy.*\(0, 2\)"),
    (lambda: jm.Points(np.zeros(4)), ValueError, r"xy.*\(4,\)"),
    (lambda: jm.Points([[0.0, np.nan]]), ValueError, r"xy.*nan"),
]


@pytest.mark.parametrize("make_bad,exc,pattern", BAD_SIZES)
def test_bad_task_raises_naming_argument_and_value(make_bad, exc, pattern):
    with pytest.raises(exc, match=pattern):
        make_bad()


@pytest.mark.parametrize("task", [jm.Circle(0.4), jm.Ellipse(0.4, 0.25), jm.Rectangle(0.7, 0.4)])
def test_bad_n_points(task):
    for bad in (0, -3):
        with pytest.raises(ValueError, match=rf"n_points.*{bad}"):
            task.sample(bad)
        with pytest.raises(ValueError, match=rf"n_points.*{bad}"):
            task.radii_sq(bad)
    with pytest.raises(TypeError, match=r"n_points.*2\.5"):
        task.sample(2.5)
    with pytest.raises(TypeError, match=r"n_points.*True"):
        task.sample(True)


def test_points_with_wrong_n_raises():
    p = jm.Points(np.zeros((5, 2)) + 0.1)
    with pytest.raises(ValueError, match=r"n_points=4.*5 points"):
        p.sample(4)
    with pytest.raises(ValueError, match=r"n_points=6.*5 points"):
        p.radii_sq(6)
    with pytest.raises(ValueError, match=r"n_points.*0"):
        p.sample(0)


def test_a_closed_spline_is_timed_like_the_circle_it_traces():
    # A closed Catmull-Rom spline through 256 points of a circle traces that circle (radial error
    # O(h^4), curvature O(h^2)), so at one tip speed its torque terms are the circle's; an open
    # spline is not a cycle and is refused.
    R, t = 0.3, 2 * np.pi * np.arange(256) / 256
    spline = jm.Spline(np.stack([R * np.cos(t), R * np.sin(t)], -1), closed=True)
    dyn = jm.Dynamics(jm.MassModel(payload=1.0, gravity=9.81), speed=0.5)
    space = jm.ArmSpace(lengths=((0.1, 0.4), (0.1, 0.4)))
    names = ("peak_torque_1", "peak_torque_2", "rms_torque_1", "rms_torque_2", "peak_speed_1", "energy")
    problems = [jm.Problem(task, space, n_points=64, dynamics=dyn) for task in (spline, jm.Circle(R))]
    # both problems' terms in one compiled program (cheaper to compile than two)
    both = jax.jit(lambda x: [p.terms(x) for p in problems])(jnp.array([[0.3, -0.2]]))
    got = [[float(terms.criteria[k][0]) for k in names] for terms in both]
    np.testing.assert_allclose(got[0], got[1], rtol=1e-4)
    with pytest.raises(ValueError, match="closed Polyline or Spline"):
        jm.Problem(jm.Spline(spline.control_points[:8]), space, dynamics=dyn)
