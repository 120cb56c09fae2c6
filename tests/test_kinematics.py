"""Tests of jaxmorph.kinematics: FK, the Jacobian of eq. (2), elbow-up IK and manipulability."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from jaxmorph import kinematics as K

fk = jax.jit(K.forward_kinematics)
ik = jax.jit(K.inverse_kinematics)
jac = jax.jit(K.jacobian)
jac_autodiff = jax.jit(jax.vmap(jax.jacfwd(K.forward_kinematics, argnums=1)))
manip = jax.jit(K.manipulability)
manip_cf = jax.jit(K.manipulability_closed_form)

N_CFG = 2048  # one batch size everywhere: each jitted function compiles once per dtype
# safe_sqrt and its derivative, in one program (eagerly, each operation would compile on its own)
safe_sqrt_and_grad = jax.jit(lambda x: (K.safe_sqrt(x), jax.vmap(jax.grad(K.safe_sqrt))(x)))


def random_configs(rng, n, dtype):
    lengths = rng.uniform(0.05, 0.6, (n, 2)).astype(dtype)
    angles = rng.uniform(-np.pi, np.pi, (n, 2)).astype(dtype)
    return lengths, angles


def ref_fk(lengths, angles):
    l1, l2 = lengths[:, 0], lengths[:, 1]
    t1, t2 = angles[:, 0], angles[:, 1]
    return np.stack([l1 * np.cos(t1) + l2 * np.cos(t1 + t2), l1 * np.sin(t1) + l2 * np.sin(t1 + t2)], -1)


def targets_in_annulus(rng, lengths, dtype):
    """Targets at radii across the annulus, a quarter of them exactly on an edge (in ``dtype``)."""
    n = lengths.shape[0]
    l1, l2 = lengths[:, 0].astype(dtype), lengths[:, 1].astype(dtype)
    rmin, rmax = np.abs(l1 - l2), l1 + l2  # computed in the working dtype: exactly on the edges
    u = rng.uniform(0, 1, n)
    u[: n // 8] = 0.0
    u[n // 8 : n // 4] = 1.0
    u[n // 4 : n // 4 + n // 16] = 1e-7
    u[n // 4 + n // 16 : n // 4 + n // 8] = 1 - 1e-7
    r = (rmin + u * (rmax - rmin)).astype(dtype)
    r[: n // 8] = rmin[: n // 8]
    r[n // 8 : n // 4] = rmax[n // 8 : n // 4]
    ang = rng.uniform(-np.pi, np.pi, n)
    # Edge targets along the axes keep |p| exactly equal to the edge radius in the dtype.
    axis = rng.integers(0, 4, n)
    onaxis = np.arange(n) < n // 4
    ang[onaxis] = axis[onaxis] * np.pi / 2
    x = np.where(onaxis, np.round(np.cos(ang)) * r, r * np.cos(ang)).astype(dtype)
    y = np.where(onaxis, np.round(np.sin(ang)) * r, r * np.sin(ang)).astype(dtype)
    return np.stack([x, y], -1)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_forward_kinematics_formula(rng, dtype):
    with jax.enable_x64(dtype == np.float64):
        lengths, angles = random_configs(rng, N_CFG, dtype)
        np.testing.assert_allclose(fk(lengths, angles), ref_fk(lengths.astype(float), angles.astype(float)),
                                   atol=1e-6 if dtype == np.float32 else 1e-14)


def test_jacobian_equals_autodiff_of_fk(rng, x64):
    lengths, angles = random_configs(rng, N_CFG, np.float64)
    np.testing.assert_allclose(jac(lengths, angles), jac_autodiff(lengths, angles), atol=1e-14)
    # Also against central differences of an independent NumPy FK.
    h = 1e-6
    num = np.stack(
        [(ref_fk(lengths, angles + h * e) - ref_fk(lengths, angles - h * e)) / (2 * h) for e in np.eye(2)], -1
    )
    np.testing.assert_allclose(jac(lengths, angles), num, atol=1e-8)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_manipulability_closed_form_equals_sqrt_det(rng, dtype):
    with jax.enable_x64(dtype == np.float64):
        lengths, angles = random_configs(rng, N_CFG, dtype)
        angles[:10, 1] = 0.0  # singular: stretched
        angles[10:20, 1] = np.pi  # singular: folded
        closed = manip_cf(lengths[:, 0], lengths[:, 1], angles[:, 1])
        from_j = manip(lengths, angles)
        eps = np.finfo(dtype).eps
        scale = (lengths[:, 0] + lengths[:, 1]).astype(float) ** 2
        generic = np.abs(np.sin(angles[:, 1].astype(float))) > 0.05
        np.testing.assert_allclose(
            np.asarray(from_j)[generic], np.asarray(closed)[generic], rtol=1e2 * eps, atol=1e3 * eps * scale.max()
        )
        # Near a singularity sqrt(det) amplifies the rounding of det (~eps (L1 + L2)^4) to ~sqrt(eps).
        assert np.all(np.abs(np.asarray(from_j, float) - np.asarray(closed, float)) <= 4 * np.sqrt(eps) * scale)
        tol = 1e-6 if dtype == np.float32 else 1e-13
        # Independent: |det J| from NumPy on the autodiff Jacobian, and L1 L2 |sin theta2|.
        j = np.asarray(jac_autodiff(lengths, angles), np.float64)
        np.testing.assert_allclose(closed, np.abs(np.linalg.det(j)), atol=tol)
        np.testing.assert_allclose(
            closed, lengths[:, 0] * lengths[:, 1] * np.abs(np.sin(angles[:, 1].astype(float))), atol=tol
        )
        assert np.all(np.isfinite(jax.jit(jax.vmap(jax.grad(K.manipulability)))(lengths, angles)))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_ik_then_fk_returns_target(rng, dtype):
    with jax.enable_x64(dtype == np.float64):
        lengths = rng.uniform(0.05, 0.6, (N_CFG, 2)).astype(dtype)
        lengths[:100, 1] = lengths[:100, 0]  # L1 = L2 (the annulus reaches the base)
        targets = targets_in_annulus(rng, lengths, dtype)
        angles, reachable = ik(lengths, targets)
        assert angles.dtype == dtype
        assert np.all(np.asarray(reachable)), "targets inside or on the annulus are reachable"
        err = np.linalg.norm(np.asarray(fk(lengths, angles), np.float64) - targets, axis=-1)
        angles = np.asarray(angles)  # NumPy from here: no eager operations
        scale = lengths.sum(-1)
        tol = 2e-6 if dtype == np.float32 else 1e-12
        assert np.max(err / scale) < tol, np.max(err / scale)
        # theta1 in [-pi, pi], theta2 in [-pi, 0] (elbow-up).
        assert np.all(np.abs(np.asarray(angles[:, 0])) <= np.pi + 1e-6)
        # |theta2| is the law-of-cosines angle (independent arccos, away from the edges).
        l1, l2 = lengths[:, 0].astype(float), lengths[:, 1].astype(float)
        r2 = np.sum(targets.astype(float) ** 2, -1)
        c = (r2 - l1**2 - l2**2) / (2 * l1 * l2)
        inner = np.abs(c) < 0.999
        np.testing.assert_allclose(-np.asarray(angles[inner, 1], float), np.arccos(c[inner]),
                                   atol=1e-4 if dtype == np.float32 else 1e-10)


def test_elbow_up_convention(rng):
    lengths = rng.uniform(0.05, 0.6, (N_CFG, 2)).astype(np.float32)
    targets = targets_in_annulus(rng, lengths, np.float32)
    angles, _ = ik(lengths, targets)
    theta1, theta2 = np.asarray(angles).T
    assert np.all(theta2 <= 0) and np.all(theta2 >= -np.pi - 1e-6)
    # The elbow lies on the counter-clockwise side of the base-to-target line (cross product >= 0),
    # i.e. above the line for a target on the +x axis.
    elbow = lengths[:, :1] * np.stack([np.cos(theta1), np.sin(theta1)], -1)
    cross = targets[:, 0] * elbow[:, 1] - targets[:, 1] * elbow[:, 0]
    assert np.all(cross >= -1e-6)
    # a target on the +x axis (the batch shape of the others: the same compiled program)
    a = np.asarray(ik(np.tile(np.float32([0.3, 0.2]), (N_CFG, 1)), np.tile(np.float32([0.4, 0.0]), (N_CFG, 1)))[0])[0]
    elbow_y = 0.3 * np.sin(float(a[0]))
    assert float(a[1]) < 0 and elbow_y > 0


def test_reachable_flag_against_radii(rng):
    n = N_CFG
    lengths = rng.uniform(0.05, 0.6, (n, 2)).astype(np.float32)
    l1, l2 = lengths[:, 0].astype(float), lengths[:, 1].astype(float)
    rmin, rmax = np.abs(l1 - l2), l1 + l2
    r = rng.uniform(0, 1.3, n) * rmax
    ang = rng.uniform(-np.pi, np.pi, n)
    targets = np.stack([r * np.cos(ang), r * np.sin(ang)], -1).astype(np.float32)
    _, reachable = ik(lengths, targets)
    expected = (r >= rmin) & (r <= rmax)
    # Skip targets within float32 ambiguity of an edge (1e-4 relative).
    clear = (np.abs(r - rmin) > 1e-4 * rmax) & (np.abs(r - rmax) > 1e-4 * rmax)
    np.testing.assert_array_equal(np.asarray(reachable)[clear], expected[clear])
    assert 0.1 < expected.mean() < 0.9
    # Clearly outside: 1% beyond either edge.
    out = np.concatenate([targets * 1.01 * (rmax / r)[:, None], targets * 0.99 * (rmin / r)[:, None]])
    inner_ok = np.concatenate([np.ones(n, bool), rmin > 1e-3])
    reach_out = np.concatenate([np.asarray(ik(lengths, q.astype(np.float32))[1]) for q in np.split(out, 2)])
    assert not np.any(reach_out[inner_ok])


def test_unreachable_targets_give_finite_boundary_configuration(rng):
    lengths = rng.uniform(0.05, 0.6, (N_CFG, 2)).astype(np.float32)
    l1, l2 = lengths[:, 0], lengths[:, 1]
    rmin, rmax = np.abs(l1 - l2), l1 + l2
    ang = rng.uniform(-np.pi, np.pi, N_CFG)
    unit = np.stack([np.cos(ang), np.sin(ang)], -1)
    r = np.where(np.arange(N_CFG) % 2 == 0, 1.5 * rmax, 0.5 * rmin)
    targets = (unit * r[:, None]).astype(np.float32)
    angles, reachable = ik(lengths, targets)
    angles = np.asarray(angles)
    keep = rmin > 1e-3
    assert not np.any(np.asarray(reachable)[keep])
    assert np.all(np.isfinite(angles))
    # Stretched (theta2 = 0) beyond r_max, folded (|theta2| = pi) inside r_min, pointing at the target.
    t2 = angles[:, 1]
    np.testing.assert_allclose(t2[::2], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.abs(t2[1::2][keep[1::2]]), np.pi, atol=1e-6)
    p = np.asarray(fk(lengths, angles))
    direction = p / np.linalg.norm(p, axis=-1, keepdims=True)
    np.testing.assert_allclose(direction[keep], unit[keep], atol=1e-4)


def test_safe_sqrt():
    x = np.array([-1.0, 0.0, 1e-30, 4.0], np.float32)
    y, g = safe_sqrt_and_grad(x)
    np.testing.assert_allclose(y, [0.0, 0.0, 1e-15, 2.0], rtol=1e-6)
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_allclose(g[-1], 0.25)


# The max and min, their gradients, one program for every axis and input
_extremes = jax.jit(lambda x: [(f(x, a), jax.grad(lambda y: jax.numpy.sum(f(y, a) * w))(x))
                               for f in (K.max_at, K.min_at) for a, w in ((0, np.arange(1.0, 6.0)), (-1, np.arange(1.0, 5.0)))])


def test_max_at_and_min_at_are_the_max_and_min_with_the_gradient_on_one_entry(rng):
    x = rng.normal(size=(4, 5)).astype(np.float32)
    x[1, 2] = x[1, 4] = x[1].max() + 1.0  # a tie along the last axis: the first entry gets it
    x[3, 0] = np.nan  # NaN wins, as in jnp.max
    for (value, grad), np_f, np_arg, axis, w in zip(
            _extremes(x), (np.max, np.max, np.min, np.min), (np.argmax, np.argmax, np.argmin, np.argmin),
            (0, -1, 0, -1), (np.arange(1.0, 6.0), np.arange(1.0, 5.0)) * 2):
        np.testing.assert_array_equal(value, np_f(x, axis=axis))  # the same bits
        want = np.zeros_like(x)  # the weight of each output on its first extreme entry
        idx = np_arg(x, axis=axis)
        for k, i in enumerate(idx):
            want[(i, k) if axis == 0 else (k, i)] = w[k]
        np.testing.assert_array_equal(grad, want)
