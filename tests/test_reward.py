"""Tests of jaxmorph.reward against a second, plain-NumPy float64 implementation of the paper.

The reference below is written straight from Section 4.2 of the paper: it samples all N = 720 path
points itself (no symmetry trick), solves elbow-up IK with ``arccos`` and counts reachability with
the paper's interval test. Nothing in it comes from jaxmorph.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxmorph as jm
from jaxmorph.reward import reward_from_terms

KINDS = ("raw", "norm", "band", "hybrid", "relative")
PAPER_WEIGHTS = dict(unr=5.0, inner=5.0, outer=5.0, length=0.5)  # Table 5
N = 720

# --------------------------------------------------------------------------------------------
# The NumPy reference (float64)
# --------------------------------------------------------------------------------------------


def ref_points(spec, n=N):
    """Path samples of a task spec ``(kind, params, center)`` per the paper / issue (Table 7)."""
    kind, p, center = spec
    k = np.arange(n)
    if kind in ("circle", "ellipse"):
        a, b = (p, p) if kind == "circle" else p
        t = 2 * np.pi * k / n
        pts = np.stack([a * np.cos(t), b * np.sin(t)], -1)
    elif kind == "rectangle":
        w, h = p
        s = k * 2 * (w + h) / n
        bottom, right, top = s < w, s < w + h, s < 2 * w + h
        x = np.where(bottom, -w / 2 + s, np.where(right, w / 2, np.where(top, w / 2 - (s - w - h), -w / 2)))
        y = np.where(bottom, -h / 2, np.where(right, -h / 2 + s - w, np.where(top, h / 2, h / 2 - (s - 2 * w - h))))
        pts = np.stack([x, y], -1)
    else:  # "points"
        pts = np.asarray(p, float)
    return pts + (0.0 if center is None else np.asarray(center, float))


def ref_band(spec):
    """The paper's band for centred paths; the radial extent of a dense sample otherwise."""
    kind, p, center = spec
    if kind == "points":
        r = np.hypot(*ref_points(spec).T)
        return r.min(), r.max()
    if center is None:
        if kind == "circle":
            return p, p
        if kind == "ellipse":
            return min(p), max(p)
        w, h = p
        return 0.5 * min(w, h), 0.5 * np.hypot(w, h)
    r = np.hypot(*ref_points(spec, 400_000).T)
    return r.min(), r.max()


def ref_mean_sq_radius(spec):
    kind, p, center = spec
    c2 = 0.0 if center is None else float(np.sum(np.square(center)))
    if kind == "circle":
        return p**2 + c2
    if kind == "ellipse":
        return 0.5 * (p[0] ** 2 + p[1] ** 2) + c2
    if kind == "rectangle":
        w, h = p
        return (w**3 + 3 * w * h**2 + 3 * h * w**2 + h**3) / (12 * (w + h)) + c2
    return float(np.mean(np.sum(ref_points(spec) ** 2, -1)))


def ref_terms(l1, l2, spec, weights=PAPER_WEIGHTS, edge_tol=1e-12):
    """Per-design terms for designs ``l1, l2`` of shape (D,), vectorised over the N samples.

    ``edge_tol`` (metres) only makes points lying on an edge (up to float64 rounding) reachable.
    """
    l1 = np.asarray(l1, float)[:, None]
    l2 = np.asarray(l2, float)[:, None]
    pts = ref_points(spec)
    r = np.hypot(pts[:, 0], pts[:, 1])[None, :]
    rmin, rmax = np.abs(l1 - l2), l1 + l2
    reach = (r >= rmin - edge_tol) & (r <= rmax + edge_tol)
    c = (r**2 - l1**2 - l2**2) / (2 * l1 * l2)
    theta2 = -np.arccos(np.clip(c, -1.0, 1.0))  # elbow-up IK
    wn = np.abs(np.sin(theta2))
    w = np.abs(l1 * l2 * np.sin(theta2))
    n_reach = reach.sum(-1)
    cov = n_reach / r.shape[-1]
    safe = np.maximum(n_reach, 1)
    w_bar = np.where(n_reach > 0, (w * reach).sum(-1) / safe, 0.0)
    wn_bar = np.where(n_reach > 0, (wn * reach).sum(-1) / safe, 0.0)
    b, a = ref_band(spec)
    rmin, rmax = rmin[:, 0], rmax[:, 0]
    band = weights["inner"] * np.maximum(b - rmin, 0) ** 2 + weights["outer"] * np.maximum(rmax - a, 0) ** 2
    d_unr = weights["unr"] * (1 - cov)
    d_len = weights["length"] * (l1[:, 0] + l2[:, 0])
    rewards = {
        "raw": w_bar - d_unr - d_len,
        "norm": wn_bar - d_unr - d_len,
        "band": -band - d_unr - d_len,
        "hybrid": wn_bar - band - d_unr - d_len,
        "relative": w_bar / (0.5 * ref_mean_sq_radius(spec)),
    }
    terms = dict(coverage=cov, w_bar=w_bar, wn_bar=wn_bar, band_penalty=band, r_min=rmin, r_max=rmax)
    return rewards, terms


def edge_distance(l1, l2, spec):
    """Distance from each design's annulus edges to the nearest path sample (D,)."""
    r = np.hypot(*ref_points(spec).T)[None, :]
    l1 = np.asarray(l1, float)[:, None]
    l2 = np.asarray(l2, float)[:, None]
    return np.minimum(np.abs(r - np.abs(l1 - l2)).min(-1), np.abs(r - (l1 + l2)).min(-1))


# --------------------------------------------------------------------------------------------
# Tasks under test (specs are built in the test's dtype: construct inside jax.enable_x64)
# --------------------------------------------------------------------------------------------

_POINTS_XY = np.random.default_rng(7).uniform(-0.45, 0.45, (N, 2))  # N: shares compiles with the test below

SPECS = {
    "circle": ("circle", 0.40, None),
    "ellipse": ("ellipse", (0.40, 0.25), None),
    "rectangle": ("rectangle", (0.70, 0.40), None),
    "ellipse_off": ("ellipse", (0.30, 0.50), (0.05, -0.10)),
    "rectangle_off": ("rectangle", (0.60, 0.30), (0.10, 0.05)),
    "points": ("points", _POINTS_XY, None),
}
PAPER = ("circle", "ellipse", "rectangle")


def build(spec):
    kind, p, center = spec
    if kind == "circle":
        return jm.Circle(p, center=center)
    if kind == "ellipse":
        return jm.Ellipse(*p, center=center)
    if kind == "rectangle":
        return jm.Rectangle(*p, center=center)
    return jm.Points(p)


def as_f32_spec(spec):
    """The spec with its numbers rounded to float32, as the float32 task stores them."""
    kind, p, center = spec
    r = lambda x: None if x is None else np.asarray(np.float32(x), np.float64)  # noqa: E731
    p32 = float(r(p)) if kind == "circle" else (r(p) if kind == "points" else tuple(float(v) for v in r(p)))
    return kind, p32, None if center is None else tuple(float(v) for v in r(center))


# One batch size for random designs, so that each jitted function compiles once per task
# structure and dtype; smaller sets of designs are padded to it (see ``pad``).
DB = 256


def random_designs(rng, n=DB, dtype=np.float32):
    d = rng.uniform([0.05, 0.05, 0.0], [0.60, 0.60, np.pi], (n, 3)).astype(dtype)
    d[: n // 20, 1] = d[: n // 20, 0]  # some L1 = L2
    return d


def pad(d):
    """Repeat a few designs to the standard batch of DB rows (take the first rows of the result)."""
    d = np.asarray(d)
    return np.resize(d, (DB, 3)).astype(d.dtype)


def rewards_of(terms):
    return jnp.stack([reward_from_terms(terms, k) for k in KINDS], -1)


@jax.jit
def evaluate(design, task):
    """The five exact rewards ``(..., 5)`` and the named terms."""
    terms = jm.reward_terms(design, task)
    return rewards_of(terms), terms


@jax.jit
def evaluate_soft(design, task, temperature):
    """The five rewards with the smooth reachability relaxation at ``temperature``."""
    return rewards_of(jm.reward_terms(design, task, temperature=temperature))


band_of = jax.jit(lambda task: task.band())
sample_of = jax.jit(lambda task, n: task.sample(n), static_argnums=1)  # one program per structure and n


def evaluate_many(d, task):
    """``evaluate`` over any number of designs, in chunks of DB (no recompilation)."""
    n = len(d)
    chunks = [np.asarray(evaluate(pad(d[i : i + DB]), task)[0])[: min(DB, n - i)] for i in range(0, n, DB)]
    return np.concatenate(chunks)


COEF = jnp.arange(1.0, 2 * len(KINDS) + 1)  # distinct weights: the total is finite iff every part is


def _all_values(d, task, temperature):
    exact = rewards_of(jm.reward_terms(d, task))
    soft = rewards_of(jm.reward_terms(d, task, temperature=temperature))
    return jnp.concatenate([exact, soft], -1)


@jax.jit
def values_and_grad(design, task, temperature):
    """For one design: every reward (exact, relaxed) and jax.grad of their weighted total."""

    def total(d):
        vals = _all_values(d, task, temperature)
        return jnp.sum(COEF.astype(vals.dtype) * vals), vals

    g, vals = jax.grad(total, has_aux=True)(design)
    return vals, g


@jax.jit
def directional(design, direction, task, temperature):
    """Forward-mode derivative of every reward (exact, relaxed) along ``direction``."""
    return jax.jvp(lambda d: _all_values(d, task, temperature), (design,), (direction,))


def test_reward_and_reward_terms_are_the_public_combination(rng):
    task = build(SPECS["ellipse"])
    d = random_designs(rng)
    r, t = evaluate(d, task)
    for i, kind in enumerate(KINDS):
        np.testing.assert_allclose(jm.reward(d, task, kind), r[:, i], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(jm.reward(d, task), r[:, KINDS.index("hybrid")], rtol=1e-6, atol=1e-7)
    named = {"coverage", "w_bar", "wn_bar", "band_penalty", "unreach_penalty", "length_penalty"}
    assert named <= set(t._fields)


# --------------------------------------------------------------------------------------------
# The paper's closed-form facts
# --------------------------------------------------------------------------------------------


def test_w_max_on_circle(x64):
    for radius in (0.2, 0.4, 0.55):
        task = jm.Circle(radius)
        _, t = evaluate(pad([[radius / np.sqrt(2), radius / np.sqrt(2), np.pi / 2]]), task)
        w_bar, wn_bar, coverage = (np.asarray(x)[0] for x in (t.w_bar, t.wn_bar, t.coverage))
        np.testing.assert_allclose(float(w_bar), radius**2 / 2, rtol=1e-12)
        np.testing.assert_allclose(float(wn_bar), 1.0, rtol=1e-12)
        assert float(coverage) == 1.0
        # It is the maximum over the circle constraint L1^2 + L2^2 = R^2 (a phi sweep).
        phi = np.linspace(0.01, np.pi / 2 - 0.01, DB)
        sweep = np.stack([radius * np.cos(phi), radius * np.sin(phi), np.full_like(phi, np.pi / 2)], -1)
        w = np.asarray(evaluate(sweep, task)[1].w_bar)
        assert w.max() <= radius**2 / 2 + 1e-15
        np.testing.assert_allclose(w, radius**2 * np.sin(2 * phi) / 2, rtol=1e-10)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_circle_phi_reward_is_sin_2phi(dtype):
    with jax.enable_x64(dtype == np.float64):
        prob = jm.problems.paper("circle")
        u = np.linspace(-1.0, 1.0, 2001)
        phi = np.pi / 4 + (np.pi / 4 - 1e-3) * u  # the paper's phi(u), eps = 1e-3
        got = np.asarray(jax.jit(lambda p, a: p(a))(prob, u[:, None].astype(dtype)), np.float64)
        np.testing.assert_allclose(got, np.sin(2 * phi), atol=1e-6)
        assert abs(got[1000] - 1.0) < 1e-6  # phi = 45 deg


# --------------------------------------------------------------------------------------------
# Invariances: theta2 is redundant; L1 <-> L2 symmetry
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", PAPER + ("ellipse_off",))
def test_reward_ignores_theta2(name, rng):
    task = build(SPECS[name])
    d = random_designs(rng)
    base = np.asarray(evaluate(d, task)[0])
    soft = np.asarray(evaluate_soft(d, task, 1e-3))
    for theta2 in (0.0, np.pi / 2, np.pi, -5.0, 10.0):
        d2 = d.copy()
        d2[:, 2] = theta2
        np.testing.assert_array_equal(np.asarray(evaluate(d2, task)[0]), base)
        np.testing.assert_array_equal(np.asarray(evaluate_soft(d2, task, 1e-3)), soft)


# Design gradients see the path only through its sample radii (one compile per path structure
# is costly in float64): the ellipse stands for all paths here, the property tests cover the rest.
@pytest.mark.parametrize("name", ["ellipse"])
def test_theta2_gradient_is_exactly_zero(name, rng, x64):
    task = build(SPECS[name])
    d = random_designs(rng, dtype=np.float64)
    e3 = np.zeros_like(d)
    e3[:, 2] = 1.0
    _, tangent = directional(d, e3, task, 1e-2)
    assert np.all(np.asarray(tangent) == 0.0)  # every kind, exact and relaxed (forward mode)


@pytest.mark.parametrize("name", PAPER)
def test_theta2_reverse_mode_gradient_is_exactly_zero(name, rng):
    task = HYP_POINTS[name]
    for x in random_designs(rng, 16):
        _, g = values_and_grad(x, task, 1e-2)  # jax.grad of every reward, exact and relaxed
        g = np.asarray(g)
        assert float(g[2]) == 0.0 and float(g[0]) != 0.0


@pytest.mark.parametrize("name", list(SPECS))
def test_reward_symmetric_in_link_lengths(name, rng):
    task = build(SPECS[name])
    d = random_designs(rng)
    swapped = d[:, [1, 0, 2]]
    np.testing.assert_allclose(evaluate(swapped, task)[0], evaluate(d, task)[0], rtol=0, atol=1e-6)
    if name in HYP_TASKS:  # (the relaxed reward compiles separately: paper paths only)
        np.testing.assert_allclose(
            evaluate_soft(swapped, task, 1e-3), evaluate_soft(d, task, 1e-3), rtol=0, atol=1e-6
        )


# --------------------------------------------------------------------------------------------
# Agreement with the NumPy reference
# --------------------------------------------------------------------------------------------

TERM_KEYS = ("coverage", "w_bar", "wn_bar", "band_penalty", "r_min", "r_max")


@pytest.mark.parametrize("name", list(SPECS))
def test_matches_numpy_reference_float32(name, rng):
    spec32 = as_f32_spec(SPECS[name])
    task = build(SPECS[name])
    d = random_designs(rng)
    l1, l2 = d[:, 0].astype(float), d[:, 1].astype(float)
    # Designs with a sample within 0.1 mm of an annulus edge are ambiguous in float32 (the sample
    # counts or not depending on rounding); designs exactly on edges are tested on their own.
    clear = edge_distance(l1, l2, spec32) > 1e-4
    assert clear.mean() > 0.6  # (the 720 random points are dense in radius)
    ref, ref_t = ref_terms(l1, l2, spec32)
    got, t = evaluate(d, task)
    got = np.asarray(got, np.float64)
    for i, kind in enumerate(KINDS):
        np.testing.assert_allclose(got[clear, i], ref[kind][clear], atol=1e-5, rtol=0, err_msg=kind)
    for key in TERM_KEYS:
        got_t = np.asarray(getattr(t, key))[clear]
        np.testing.assert_allclose(got_t, ref_t[key][clear], atol=1e-5, err_msg=key)


@pytest.mark.parametrize("name", PAPER + ("ellipse_off",))
def test_matches_numpy_reference_float64(name, rng, x64):
    spec = SPECS[name]
    task = build(spec)
    d = random_designs(rng, dtype=np.float64)
    l1, l2 = d[:, 0], d[:, 1]
    clear = edge_distance(l1, l2, spec) > 1e-9
    ref, ref_t = ref_terms(l1, l2, spec)
    got, t = evaluate(d, task)
    assert got.dtype == np.float64
    for i, kind in enumerate(KINDS):
        np.testing.assert_allclose(np.asarray(got)[clear, i], ref[kind][clear], atol=1e-9, rtol=0, err_msg=kind)
    for key in TERM_KEYS:
        got_t = np.asarray(getattr(t, key))[clear]
        np.testing.assert_allclose(got_t, ref_t[key][clear], atol=1e-9, err_msg=key)


def test_custom_weights_match_reference(rng):
    spec = SPECS["rectangle"]
    d = random_designs(rng)
    l1, l2 = d[:, 0].astype(float), d[:, 1].astype(float)
    clear = edge_distance(l1, l2, as_f32_spec(spec)) > 1e-4
    w = dict(unr=1.5, inner=0.0, outer=12.0, length=0.1)
    ref, _ = ref_terms(l1, l2, as_f32_spec(spec), weights=w)
    got = np.asarray(jax.jit(lambda d, t, w: jm.reward(d, t, weights=w))(d, build(spec), jm.Weights(**w)))
    np.testing.assert_allclose(got[clear], ref["hybrid"][clear], atol=1e-5)


def test_points_task_equals_parametric_path(rng):
    # A user path given as the ellipse's own 720 samples scores like the ellipse.
    spec32 = as_f32_spec(SPECS["ellipse"])
    pts = jm.Points(ref_points(spec32).astype(np.float32))
    d = random_designs(rng)
    clear = edge_distance(d[:, 0], d[:, 1], spec32) > 1e-4
    as_points = np.asarray(evaluate(d, pts)[0])[clear]
    np.testing.assert_allclose(as_points, np.asarray(evaluate(d, build(SPECS["ellipse"]))[0])[clear], atol=2e-6)


# --------------------------------------------------------------------------------------------
# The paper's baselines and the dense-grid optimum (Table 7)
# --------------------------------------------------------------------------------------------


def baselines(spec):
    """Equal-dex (L = sqrt(E[r^2]/2), Appendix A) and band-match (L1, L2 = (a +- b)/2) designs."""
    l_star = np.sqrt(ref_mean_sq_radius(spec) / 2)
    b, a = ref_band(spec)
    return {
        "equal_dex": (l_star, l_star),
        "band_match": ((a + b) / 2, (a - b) / 2),
        "band_match_swapped": ((a - b) / 2, (a + b) / 2),
    }


@pytest.mark.parametrize("name", ["ellipse", "rectangle", "ellipse_off"])
def test_baselines_match_reference(name):
    spec = SPECS[name]
    base = baselines(spec)
    l1, l2 = np.array(list(base.values())).T
    ref, ref_t = ref_terms(l1, l2, spec)
    np.testing.assert_array_equal(ref_t["coverage"], 1.0)  # both baselines reach the whole path
    d = np.stack([l1, l2, np.full(3, np.pi / 2)], -1)
    got32, t32 = evaluate(pad(d.astype(np.float32)), build(spec))
    with jax.enable_x64(True):
        got64, t64 = evaluate(pad(d), build(spec))
        got64, cov64 = np.asarray(got64)[:3], np.asarray(t64.coverage)[:3]
    np.testing.assert_array_equal(np.asarray(t32.coverage)[:3], 1.0)
    np.testing.assert_array_equal(cov64, 1.0)
    for i, kind in enumerate(KINDS):
        np.testing.assert_allclose(np.asarray(got32, np.float64)[:3, i], ref[kind], atol=1e-5, err_msg=kind)
        np.testing.assert_allclose(got64[:, i], ref[kind], atol=1e-9, err_msg=kind)


@pytest.mark.parametrize("name", ["ellipse", "rectangle", "ellipse_off"])
def test_band_match_float32_equals_float64(name):
    # The band-match annulus equals the task band: the samples at r = b and r = a lie exactly on
    # its edges and must count as reachable in float32 as in float64.
    def band_match_rewards():
        task = build(SPECS[name])
        b, a = (np.asarray(x) for x in band_of(task))  # in the task's dtype
        d = np.array([[(a + b) / 2, (a - b) / 2, 1.0], [(a - b) / 2, (a + b) / 2, 1.0]], a.dtype)
        r, t = evaluate(pad(d), task)
        return np.asarray(r, np.float64)[:2], np.asarray(t.coverage)[:2]

    r32, c32 = band_match_rewards()
    with jax.enable_x64(True):
        r64, c64 = band_match_rewards()
    np.testing.assert_array_equal(c32, 1.0)
    np.testing.assert_array_equal(c64, 1.0)
    np.testing.assert_allclose(r32, r64, atol=1e-5, rtol=0)


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_dense_grid_optimum_matches_reference(name):
    spec = SPECS[name]
    spec32 = as_f32_spec(spec)
    g = np.linspace(0.05, 0.60, 111)  # 5 mm grid on the paper's box
    l1, l2 = (x.ravel() for x in np.meshgrid(g, g, indexing="ij"))
    d = np.stack([l1, l2, np.full_like(l1, np.pi / 2)], -1).astype(np.float32)
    l1, l2 = d[:, 0].astype(float), d[:, 1].astype(float)
    ref = ref_terms(l1, l2, spec32)[0]["hybrid"]
    got = evaluate_many(d, build(spec))[:, KINDS.index("hybrid")].astype(np.float64)
    clear = edge_distance(l1, l2, spec32) > 1e-4
    np.testing.assert_allclose(got[clear], ref[clear], atol=1e-5)
    # Same optimum value, and each argmax is optimal for the other implementation.
    np.testing.assert_allclose(got.max(), ref.max(), atol=1e-5)
    np.testing.assert_allclose(ref[np.argmax(got)], ref.max(), atol=1e-5)
    np.testing.assert_allclose(got[np.argmax(ref)], got.max(), atol=1e-5)
    # The optimum beats both baselines and is an interior design of the box.
    for l1b, l2b in baselines(spec).values():
        assert ref.max() >= ref_terms([l1b], [l2b], spec)[0]["hybrid"][0]
    best = d[np.argmax(ref)]
    assert 0.05 < best[0] < 0.6 and 0.05 < best[1] < 0.6


# --------------------------------------------------------------------------------------------
# No NaN anywhere (hypothesis property tests)
# --------------------------------------------------------------------------------------------

HYP_TASKS = {name: build(SPECS[name]) for name in PAPER}
# The design gradient sees a path only through its sample radii; the property tests run on the
# paper paths' own 720 samples as Points tasks, which share one compiled function.
HYP_POINTS = {name: jm.Points(sample_of(task, N)) for name, task in HYP_TASKS.items()}
TEMPS = (1e-2, 1e-6)


def _task_radii(name):
    r2, _ = HYP_POINTS[name].radii_sq()
    b, a = band_of(HYP_TASKS[name])
    return sorted({float(b), float(a), *np.sqrt(np.asarray(r2, np.float64)).ravel().tolist()})


TASK_RADII = {name: _task_radii(name) for name in HYP_TASKS}


def f32(x):
    return float(np.float32(x))


length = st.floats(f32(0.05), f32(0.60), width=32)
angle = st.floats(0.0, f32(np.pi), width=32)
task_names = st.sampled_from(sorted(HYP_TASKS))
HYP = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def assert_finite_everywhere(design, name):
    d = np.asarray(design, np.float32)
    for t in TEMPS:
        vals, grad = values_and_grad(d, HYP_POINTS[name], t)
        assert np.all(np.isfinite(np.asarray(vals))), (name, d, t, np.asarray(vals))
        assert np.all(np.isfinite(np.asarray(grad))), (name, d, t, np.asarray(grad))


@HYP
@given(task_names, length, length, angle)
def test_no_nan_in_box(name, l1, l2, theta2):
    assert_finite_everywhere([l1, l2, theta2], name)


@HYP
@given(task_names, length, angle)
def test_no_nan_equal_links(name, l, theta2):
    assert_finite_everywhere([l, l, theta2], name)


@HYP
@given(task_names, st.data(), length, st.sampled_from(["r_max", "r_min_long_first", "r_min_short_first"]))
def test_no_nan_edge_at_sample_radius(name, data, l1, mode):
    # r_min or r_max exactly at a sample radius or a band edge (computed in float32).
    r = np.float32(data.draw(st.sampled_from(TASK_RADII[name])))
    l1 = np.float32(l1)
    l2 = {"r_max": r - l1, "r_min_long_first": l1 - r, "r_min_short_first": l1 + r}[mode]
    if l2 <= 0:
        l1 = l2 = r / np.float32(2)  # r_max = r with L1 = L2
    assert_finite_everywhere([l1, l2, 0.3], name)
    assert_finite_everywhere([l2, l1, 0.3], name)


@HYP
@given(task_names, st.floats(f32(0.005), f32(0.09), width=32), st.floats(f32(0.005), f32(0.09), width=32))
def test_no_nan_unreachable_short_arm(name, l1, l2):
    assert_finite_everywhere([l1, l2, 1.0], name)


@HYP
@given(task_names, st.floats(f32(0.55), f32(0.60), width=32), st.floats(f32(0.005), f32(0.05), width=32))
def test_no_nan_unreachable_hollow_annulus(name, l1, l2):
    assert_finite_everywhere([l1, l2, 1.0], name)
    assert_finite_everywhere([l2, l1, 1.0], name)


def test_no_nan_on_random_and_boundary_designs(rng):
    d = random_designs(rng, 64)
    for name in HYP_TASKS:
        # Band-match and equal-dex designs and the box corners, too.
        b, a = (float(x) for x in band_of(HYP_POINTS[name]))
        special = [[a / 2, a / 2, np.pi], [b / 2, b / 2, 0.0], [0.05, 0.05, 0.0], [0.6, 0.6, np.pi],
                   [0.05, 0.6, 0.0], [0.6, 0.05, np.pi]]
        if (a - b) / 2 >= 1e-6:  # band-match (for the circle L2 = (a - b) / 2 is 0 or an ulp: not a length)
            special.append([(a + b) / 2, (a - b) / 2, 0.0])
        for x in np.concatenate([d, np.asarray(special, np.float32)]):
            assert_finite_everywhere(x, name)
    # The real Ellipse task (symmetry-compressed radii with weights), at its band edges, at
    # sample radii and with L1 = L2, through jax.grad.
    ellipse = HYP_TASKS["ellipse"]
    edges = [[0.325, 0.075, 0.0], [0.075, 0.325, 0.0], [0.2, 0.2, 1.0], [0.125, 0.125, 1.0], [0.3, 0.1, 0.0]]
    r = np.asarray(TASK_RADII["ellipse"], np.float32)[::20]
    edges += [[x / 2, x / 2, 0.0] for x in r] + [[0.5, 0.5 - x, 0.0] for x in r]
    for x in np.asarray(edges, np.float32):
        for t in TEMPS:
            vals, grad = values_and_grad(x, ellipse, t)
            assert np.all(np.isfinite(np.asarray(vals))) and np.all(np.isfinite(np.asarray(grad))), x


# --------------------------------------------------------------------------------------------
# Gradients: central finite differences (float64) at interior designs away from kinks
# --------------------------------------------------------------------------------------------


def interior_designs(rng, spec):
    d = random_designs(rng, 10 * DB, np.float64)
    l1, l2 = d[:, 0], d[:, 1]
    b, a = ref_band(spec)
    ok = (
        (edge_distance(l1, l2, spec) > 2e-3)  # coverage constant nearby, sqrt singularities far
        & (np.abs(np.abs(l1 - l2) - b) > 2e-3)  # band-penalty kinks
        & (np.abs(l1 + l2 - a) > 2e-3)
        & (np.abs(l1 - l2) > 2e-3)  # the |L1 - L2| kink
    )
    assert ok.sum() >= DB
    return d[ok][:DB]


@pytest.mark.parametrize("name", ["ellipse"])
def test_gradients_match_finite_differences(name, rng, x64):
    spec = SPECS[name]
    task = build(spec)
    temperature = 1e-2
    d = interior_designs(rng, spec)
    h = 1e-6

    def values(x):
        exact = np.asarray(evaluate(x, task)[0])
        return np.concatenate([exact, np.asarray(evaluate_soft(x, task, temperature))], -1)

    for j in range(3):
        e = np.zeros_like(d)
        e[:, j] = 1.0
        fd = (values(d + h * e) - values(d - h * e)) / (2 * h)
        _, tangent = directional(d, e, task, temperature)  # forward mode, every kind
        np.testing.assert_allclose(np.asarray(tangent), fd, atol=2e-6, rtol=1e-5, err_msg=f"component {j}")
    # (Reverse mode is JAX's transpose of this forward derivative; its finiteness is checked by
    # the property tests above.)


# --------------------------------------------------------------------------------------------
# Batching: vmap, loops, tasks x designs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["ellipse"])
def test_vmap_equals_loop_and_batched_call(name, rng):
    task = HYP_TASKS[name]
    d = random_designs(rng)
    hybrid = KINDS.index("hybrid")
    loop = np.array([float(jm.reward(x, task)) for x in d[:16]])  # one design at a time (eager)
    batched = np.asarray(evaluate(d, task)[0])
    vmapped = np.asarray(jax.vmap(evaluate, in_axes=(0, None))(d, task)[0])
    np.testing.assert_allclose(batched[:16, hybrid], loop, atol=1e-6)
    # float32 sums over the samples may be accumulated in another order: a few ulps
    np.testing.assert_allclose(vmapped, batched, rtol=1e-6, atol=1e-6)
    if name == "ellipse":
        # Any leading batch shape; and the eager (not jitted) public call.
        grid = np.asarray(evaluate(d.reshape(16, 16, 3), task)[0])
        np.testing.assert_allclose(grid.reshape(DB, -1), batched, atol=1e-6)
        np.testing.assert_allclose(jm.reward(d, task, "raw"), batched[:, 0], atol=1e-6)


def test_batch_of_tasks_times_batch_of_designs(rng):
    a = np.array([0.30, 0.40, 0.50], np.float32)
    b = np.array([0.25, 0.20, 0.45], np.float32)
    c = np.array([[0.0, 0.0], [0.05, -0.1], [-0.1, 0.02]], np.float32)
    d = random_designs(rng)
    for make in (lambda i=slice(None): jm.Rectangle(a[i] * 2, b[i] * 2, center=c[i]),):
        got = np.asarray(evaluate(d[:8, None, :], make())[0])  # (8 designs, 3 tasks, kinds)
        assert got.shape == (8, 3, len(KINDS))
        loop = np.stack([np.asarray(evaluate(d, make(j))[0])[:8] for j in range(3)], 1)
        np.testing.assert_allclose(got, loop, atol=1e-6)
        # vmap over the tasks gives the same.
        vm = np.asarray(jax.vmap(evaluate, in_axes=(None, 0))(d, make())[0])  # (3 tasks, DB, kinds)
        # (float32 sums over the samples may be accumulated in another order: a few ulps)
        np.testing.assert_allclose(np.swapaxes(vm, 0, 1)[:8], loop, rtol=1e-6, atol=1e-6)


def test_weights_are_a_pytree_vmap_over_sweep():
    task = build(SPECS["ellipse"])
    d = jnp.array([[0.30, 0.12, 1.0], [0.21, 0.05, 0.4], [0.5, 0.45, 2.0]])
    sweep = jm.Weights(
        unr=jnp.array([0.0, 1.0, 5.0, 10.0]),
        inner=jnp.array([5.0, 0.5, 5.0, 1.0]),
        outer=jnp.array([5.0, 2.0, 0.0, 3.0]),
        length=jnp.array([0.5, 0.0, 0.25, 1.0]),
    )
    assert len(jax.tree_util.tree_leaves(sweep)) == 4
    one = jax.jit(lambda w: jm.reward(d, task, "hybrid", weights=w))
    got = np.asarray(jax.jit(jax.vmap(one))(sweep))
    for i in range(4):
        w = {k: float(getattr(sweep, k)[i]) for k in ("unr", "inner", "outer", "length")}
        np.testing.assert_allclose(got[i], np.asarray(one(jm.Weights(**w))), atol=1e-6)
        ref, _ = ref_terms(np.asarray(d)[:, 0], np.asarray(d)[:, 1], as_f32_spec(SPECS["ellipse"]), weights=w)
        np.testing.assert_allclose(got[i], ref["hybrid"], atol=1e-5)
    # Defaults are the paper's Table 5.
    w0 = jm.Weights()
    assert {k: float(getattr(w0, k)) for k in PAPER_WEIGHTS} == PAPER_WEIGHTS


# --------------------------------------------------------------------------------------------
# Smooth reachability relaxation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name,dtype",
    [("ellipse", np.float32), ("rectangle", np.float32), ("ellipse_off", np.float32), ("ellipse", np.float64)],
)
def test_temperature_to_zero_converges_to_exact(name, dtype, rng):
    with jax.enable_x64(dtype == np.float64):
        spec = SPECS[name]
        task = build(spec)
        d = random_designs(rng, dtype=dtype)
        b, a = (np.asarray(x) for x in band_of(task))
        d[0] = [(a + b) / 2, (a - b) / 2, 1.0]  # band-match: samples exactly on both edges
        clear = edge_distance(d[:, 0], d[:, 1], spec) > 1e-3
        exact = np.asarray(evaluate(d, task)[0], np.float64)
        max_err, mean_err = [], []
        for t in (1e-2, 1e-3, 1e-4, 1e-6):
            err = np.abs(np.asarray(evaluate_soft(d, task, t), np.float64) - exact)
            max_err.append(err[clear].max())
            mean_err.append(err.mean())
        # Decreasing, until float32 saturates the sigmoids to exactly the indicator (then only the
        # rounding of the two paths' float32 sums differs: a few ulps of rewards of order 1-5).
        floor = 0.0 if dtype == np.float64 else 2e-6
        assert all(y < x or y <= floor for x, y in zip(max_err, max_err[1:])), max_err
        assert all(y < x or y <= floor for x, y in zip(mean_err, mean_err[1:])), mean_err
        assert max_err[-1] < 1e-5, max_err
        # In the limit the samples on the band-match design's edges count, as in the exact reward.
        np.testing.assert_allclose(np.asarray(evaluate_soft(d, task, 1e-24))[0], exact[0], atol=1e-5)


def test_soft_coverage_has_gradient_where_exact_is_flat():
    task = build(SPECS["ellipse"])

    @jax.jit
    def grads(d):
        cov = jax.grad(lambda x: jm.reward_terms(x, task, temperature=2e-2).coverage)(d)
        cov_exact = jax.grad(lambda x: jm.reward_terms(x, task).coverage)(d)
        hyb = jax.grad(lambda x: jm.reward(x, task, temperature=2e-2))(d)
        return cov, cov_exact, hyb

    # Partly reachable (r_max = 0.3 inside the band [0.25, 0.4]), fully unreachable (r_max = 0.1),
    # and too short (r_max = 0.2).
    for d in (jnp.array([0.2, 0.1, 1.0]), jnp.array([0.05, 0.05, 1.0]), jnp.array([0.15, 0.05, 1.0])):
        cov, cov_exact, hyb = (np.asarray(x) for x in grads(d))
        assert np.all(cov_exact == 0.0)
        assert cov[0] > 0 and cov[1] > 0 and cov[2] == 0  # longer links reach more of the path
    # The relaxed r_hyb pushes a too-short arm outwards through its coverage term.
    assert hyb[0] > 0 and hyb[1] > 0


def test_soft_relaxation_limits():
    # Deep inside the annulus the soft indicator is 1; far outside, 0.
    task = jm.Circle(0.4)
    inside = jm.reward_terms(jnp.array([0.3, 0.3, 1.0]), task, temperature=1e-3)
    outside = jm.reward_terms(jnp.array([0.1, 0.1, 1.0]), task, temperature=1e-3)
    np.testing.assert_allclose(float(inside.coverage), 1.0, atol=1e-6)
    np.testing.assert_allclose(float(outside.coverage), 0.0, atol=1e-6)


# --------------------------------------------------------------------------------------------
# Invalid designs and bad input
# --------------------------------------------------------------------------------------------

BAD_DESIGNS = np.array(
    [
        [0.3, 0.2, 1.0],  # valid
        [np.nan, 0.2, 1.0],
        [0.3, np.nan, 1.0],
        [0.0, 0.2, 1.0],
        [0.3, -0.1, 1.0],
        [np.inf, 0.2, 1.0],
        [0.3, 0.2, np.nan],
        [0.2, 0.3, 1.0],  # valid
    ],
    np.float32,
)


@pytest.mark.parametrize("name", PAPER)
def test_invalid_design_gives_nan_inside_jit(name):
    task = build(SPECS[name])
    out = np.asarray(evaluate(pad(BAD_DESIGNS), task)[0])[: len(BAD_DESIGNS)]
    soft = np.asarray(evaluate_soft(pad(BAD_DESIGNS), task, 1e-3))[: len(BAD_DESIGNS)]
    for r in (out, soft):
        assert np.all(np.isfinite(r[[0, -1]]))
        assert np.all(np.isnan(r[1:-1])), r


def test_reward_checked_raises_naming_the_design():
    task = build(SPECS["ellipse"])
    good = BAD_DESIGNS[[0, -1, 0]]
    np.testing.assert_allclose(jm.reward_checked(good, task), jm.reward(good, task), atol=1e-7)
    with pytest.raises(ValueError, match=r"design #1.*L1=nan"):
        jm.reward_checked(BAD_DESIGNS[[0, 1, 0]], task)
    with pytest.raises(ValueError, match=r"design #0.*theta2=nan"):
        jm.reward_checked(BAD_DESIGNS[[6, 0, 0]], task)


@pytest.mark.parametrize(
    "call,exc,pattern",
    [
        (lambda d, t: jm.reward(d, t, kind="foo"), ValueError, r"kind.*'foo'"),
        (lambda d, t: jm.reward(d, t, kind="Hybrid"), ValueError, r"kind.*'Hybrid'"),
        (lambda d, t: jm.reward(d, t, kind=3), ValueError, r"kind.*3"),
        (lambda d, t: jm.reward(d, t, temperature=0.0), ValueError, r"temperature.*0\.0"),
        (lambda d, t: jm.reward(d, t, temperature=-1e-3), ValueError, r"temperature.*-0\.001"),
        (lambda d, t: jm.reward(d, t, temperature=np.nan), ValueError, r"temperature.*nan"),
        (lambda d, t: jm.reward_terms(d, t, temperature=np.inf), ValueError, r"temperature.*inf"),
        (lambda d, t: jm.reward(d, t, n_points=0), ValueError, r"n_points.*0"),
        (lambda d, t: jm.reward(d, t, n_points=7.5), TypeError, r"n_points.*7\.5"),
        (lambda d, t: jm.reward(d, t, weights={"unr": 1.0}), TypeError, r"weights.*'unr'"),
        (lambda d, t: jm.reward(d[..., :2], t), ValueError, r"design.*\(\.\.\., 3\).*\(2,\)"),
        (lambda d, t: jm.reward(jnp.ones((4, 4)), t), ValueError, r"design.*\(4, 4\)"),
        (lambda d, t: jm.reward(0.3, t), ValueError, r"design.*\(\)"),
        (lambda d, t: jm.reward_terms(jnp.ones(2), t), ValueError, r"design.*\(2,\)"),
        (lambda d, t: jm.reward(d, "ellipse"), TypeError, r"task.*str"),
        (lambda d, t: jm.reward(d, (0.4, 0.25)), TypeError, r"task.*tuple"),
        (lambda d, t: jm.reward_terms(d, None), TypeError, r"task.*NoneType"),
    ],
)
def test_bad_reward_input_raises(call, exc, pattern):
    with pytest.raises(exc, match=pattern):
        call(jnp.array([0.3, 0.2, 1.0]), jm.Ellipse(0.4, 0.25))


@pytest.mark.parametrize("field", ["unr", "inner", "outer", "length"])
@pytest.mark.parametrize(
    "value,pattern", [(-1.0, r"-1\.0"), (np.nan, "nan"), (np.inf, "inf"), ([1.0, -2.0], r"-2\.0")]
)
def test_bad_weights_raise(field, value, pattern):
    with pytest.raises(ValueError, match=rf"weights\.{field}.*{pattern}"):
        jm.Weights(**{field: value})


def test_zero_weights_leave_mean_normalised_manipulability():
    w = jm.Weights(unr=0.0, inner=0.0, outer=0.0, length=0.0)
    d = jnp.array([0.3, 0.2, 1.0])
    task = jm.Ellipse(0.4, 0.25)
    t = jm.reward_terms(d, task, weights=w)
    np.testing.assert_allclose(float(jm.reward(d, task, weights=w)), float(t.wn_bar), rtol=1e-6)


def test_large_batches_are_blocked_exactly():
    """Batches above 2 x CHUNK are evaluated in padded blocks; the result equals small calls."""
    import sys

    chunk = sys.modules["jaxmorph.reward"].CHUNK
    task = jm.Ellipse(0.4, 0.25)
    d = np.random.default_rng(3).uniform(0.05, 0.6, (2 * chunk + 77, 3)).astype(np.float32)
    valid = d.copy()
    valid[5] = [0.3, 0.2, 0.1]
    d[5] = [np.nan, 0.2, 0.1]  # an invalid design stays NaN in its block
    big = np.asarray(jm.reward(d, task))
    # five small calls of 425 designs (<= 2 x CHUNK: not blocked), all of one shape (one compile)
    small = np.concatenate([np.asarray(jm.reward(b, task)) for b in np.array_split(d, 5)])
    np.testing.assert_allclose(big, small, rtol=0, atol=1e-6)
    assert np.isnan(big[5]) and np.isfinite(np.delete(big, 5)).all()
    # the gradient through the blocks, jitted (one program rather than its operations one by one)
    g = np.asarray(jax.jit(jax.grad(lambda x: jm.reward(x, task).sum()))(valid))
    assert g.shape == d.shape and np.isfinite(g).all()


@pytest.mark.parametrize("task", [jm.Ellipse(0.40, 0.25), jm.Rectangle(0.70, 0.40)], ids=repr)
def test_float32_terms_stay_accurate_at_ten_million_points(task):
    """The sums over samples are pairwise above PAIRWISE_FROM radii: at 10^7 points the float32
    coverage and mean manipulability match a float64 NumPy evaluation of the same samples."""
    n, (l1, l2) = 10**7, (float(np.float32(0.3132)), float(np.float32(0.1279)))  # the float32 design
    t = jm.reward_terms(jnp.array([l1, l2, 1.5708]), task, n_points=n)
    # the task's own float32 samples (its sample(), jitted: one program), in float64 from here
    x, y = np.asarray(sample_of(task, n), np.float64).T
    r2 = x * x + y * y
    reach = (r2 >= (l1 - l2) ** 2) & (r2 <= (l1 + l2) ** 2)
    c = (r2[reach] - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    assert abs(float(t.coverage) - reach.mean()) <= 1e-6
    assert abs(float(t.wn_bar) - np.sqrt(1 - c * c).mean()) <= 1e-6
    assert float(t.n_reach) == pytest.approx(reach.sum(), rel=1e-7)
