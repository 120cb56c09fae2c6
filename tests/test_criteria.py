"""Design criteria (jaxmorph.criteria) against facts computed independently of the code under test.

* the per-posture measures against NumPy's SVD on random 2 x n and 3 x n Jacobians;
* the n-link Jacobian and the toolbox measures of the Robotics Toolbox (``jacob0``,
  ``manipulability``) on random planar arms;
* closed forms of the 2R arm (isotropy at L2/L1 = 1/sqrt(2), theta2 = 135 deg; singularities;
  ``w = L1 L2 |sin theta2|``);
* gradients: finite at exact singularities and repeated singular values, equal to central
  differences elsewhere;
* the aggregations against NumPy (weighted means, the feasible minimum, the smooth minimum's
  bounds, CVaR on the expanded sample list);
* the composed rewards against the paper's formulas written out here, bit for bit in float32;
* the criteria terms of whole problems (a 2R cell with a base offset and a joint limit, the paper's
  box, n-link spaces) against a NumPy implementation of the IK, the Jacobian, the path tangent,
  the measures and the aggregations;
* the smooth feasibility: a composed reward with criteria has the gradient of a central difference.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import criteria as C
from jaxmorph.criteria import Criterion
from jaxmorph.reward import reward_from_terms

# Compilation is most of this module's time, so it compiles few programs: the measure-level
# computations are one program (the kit below; each call fills in the inputs it needs, the others
# are zeros and their outputs ignored), the problems' terms one program per problem, of one action
# and only the terms a test reads. Inputs go in as NumPy arrays: jnp.asarray compiles a small program
# for each new shape (the jitted functions take NumPy as they are).
terms_of = jax.jit(lambda prob, a: prob.terms(a))
rewards_and_terms_of = jax.jit(lambda prob, a: (prob(a), prob.terms(a)))
# of one action (a program of one action compiles faster than one of a batch):
value_and_gradient = jax.jit(lambda prob, a: jax.value_and_grad(prob)(a))  # its reward and gradient (reverse mode)
ik = jax.jit(jm.arms.inverse_kinematics)


def _reading(*fields):
    """A compiled ``(prob, action) -> ({field: terms.field}, criteria, design)``: only the terms a
    test reads, so that XLA drops the rest of the program (a fraction of its compile time)."""
    def read(prob, a):
        t = prob.terms(a)
        return {f: getattr(t, f) for f in fields}, t.criteria, prob.design(a)
    return jax.jit(read)


criteria_of = _reading()
criteria_and_losses_of = _reading("coverage", "lost_joint_limit", "lost_unreachable")
criteria_and_coverage_of = _reading("coverage")


def read_each(reader, prob, actions):
    """``reader(prob, action)`` for each action (one compiled program of a single action; NumPy out)."""
    return [jax.tree_util.tree_map(np.asarray, reader(prob, a)) for a in actions]

NAMES = ("yoshikawa", "inverse_condition", "min_singular", "velocity_along", "force_along")


def all_measures(j, u):
    """The five measures of one Jacobian and sigma_max, as a vector (for batched values and jacobians)."""
    return jnp.stack([C.yoshikawa(j), C.inverse_condition(j), C.min_singular(j), C.velocity_along(j, u),
                      C.force_along(j, u), C.singular_extremes(j)[1]])


def arm_measures(lengths, angles, u):
    return all_measures(jm.arms.jacobian(lengths, angles), u)


PAD = 64  # batched inputs are padded to this many rows
SHAPES = ((2, 2), (2, 3), (2, 4), (2, 5), (3, 3), (3, 4), (3, 5))  # the Jacobian shapes (m, n) below
KIT_INPUTS = {  # name: shape of every input of the kit (float64)
    **{f"J{m}x{n}": (PAD, m, n) for m, n in SHAPES}, **{f"u{m}x{n}": (PAD, m) for m, n in SHAPES},
    **{f"{k}{n}": (3, n) for n in (2, 3, 4, 5) for k in ("jac_lengths", "jac_angles")},
    **{f"scale_in{n}": (3, n) for n in (3, 4, 5)}, "scale_batch": (5, 3, 4), "length": (),
    **{f"{k}{n}": (PAD, n) for n in (2, 3) for k in ("arm_lengths", "arm_angles")},
    **{f"arm_u{n}": (PAD, 2) for n in (2, 3)},
    **{f"{k}{n}": (n,) for n in (2, 3) for k in ("grad_arm_lengths", "grad_arm_angles")},
    **{f"grad_arm_u{n}": (2,) for n in (2, 3)},
    "grad_J3": (3, 3), "grad_J4": (3, 4), "grad_u3": (3,), "grad_u4": (3,),
}


@jax.jit
def _kit(x):
    """Every measure-level computation of this module, on the inputs ``x`` (:data:`KIT_INPUTS`)."""
    measures = jnp.vectorize(all_measures, signature="(m,n),(m)->(k)")
    out = {f"measures{m}x{n}": measures(x[f"J{m}x{n}"], x[f"u{m}x{n}"]) for m, n in SHAPES}
    out["dispatched"] = [C.measure(name, x["J2x3"], x["u2x3"]) for name in NAMES]  # the dispatcher, on one shape
    for n in (2, 3, 4, 5):
        out[f"jacobian{n}"] = jm.arms.jacobian(x[f"jac_lengths{n}"], x[f"jac_angles{n}"])
    for n in (3, 4, 5):
        out[f"scaled{n}"] = C.scale_rotation(x[f"scale_in{n}"], x["length"])
    out["scaled_batch"] = C.scale_rotation(x["scale_batch"], x["length"])
    for n in (2, 3):
        out[f"arm_measures{n}"] = jax.vmap(arm_measures)(x[f"arm_lengths{n}"], x[f"arm_angles{n}"], x[f"arm_u{n}"])
        # forward mode: a fraction of reverse mode's compile time here
        out[f"grad_arm{n}"] = jax.jacfwd(arm_measures, argnums=(0, 1))(
            x[f"grad_arm_lengths{n}"], x[f"grad_arm_angles{n}"], x[f"grad_arm_u{n}"])
    for n in (3, 4):
        out[f"grad_J{n}"] = jax.jacfwd(all_measures)(x[f"grad_J{n}"], x[f"grad_u{n}"])
    # and reverse mode once (3 x 3 Jacobians)
    out["grad_J_rev3"] = jax.grad(lambda j, u: jnp.sum(all_measures(j, u)[:4]))(x["grad_J3"], x["grad_u3"])
    return out


def kit(**given):
    """The kit's outputs (NumPy) for the inputs ``given`` (by name; zeros for the others)."""
    x = {k: np.zeros(shape) for k, shape in KIT_INPUTS.items()}
    for k, v in given.items():
        assert np.shape(v) == KIT_INPUTS[k], (k, np.shape(v))
        x[k] = np.asarray(v, np.float64)
    return jax.tree_util.tree_map(np.asarray, _kit(x))


def _pad(x):
    x = np.asarray(x)
    assert len(x) <= PAD
    return np.concatenate([x, np.repeat(x[-1:], PAD - len(x), 0)])


def measures_of_j(j, u, dispatched=False):
    """The five measures and sigma_max of Jacobians (k, m, n) with directions (k, m) (u is broadcast if
    (m,)); with ``dispatched``, also the dispatcher's five measures (2 x 3 Jacobians)."""
    j = np.asarray(j)
    k, m, n = j.shape
    out = kit(**{f"J{m}x{n}": _pad(j), f"u{m}x{n}": _pad(np.broadcast_to(np.asarray(u), (k, m)))})
    got = out[f"measures{m}x{n}"][:k]
    return (got, [v[:k] for v in out["dispatched"]]) if dispatched else got


def jacobian(lengths, angles):
    """The planar Jacobians (3, 2, n) of three arms (3, n)."""
    n = np.shape(lengths)[-1]
    return kit(**{f"jac_lengths{n}": lengths, f"jac_angles{n}": angles})[f"jacobian{n}"]


def scaled(j, length):
    """scale_rotation of one SE(2) Jacobian (3, n) or of the batch (5, 3, 4)."""
    j = np.asarray(j)
    if j.ndim == 3:
        return kit(scale_batch=j, length=length)["scaled_batch"]
    return kit(**{f"scale_in{j.shape[-1]}": j, "length": length})[f"scaled{j.shape[-1]}"]


def arm_measures_batch(lengths, angles, u):
    """``arm_measures`` of arms (k, n) (lengths or angles broadcast), directions (2,) or (k, 2)."""
    lengths, angles = np.broadcast_arrays(np.asarray(lengths), np.asarray(angles))
    k, n = lengths.shape
    u = np.broadcast_to(np.asarray(u), (k, 2))
    out = kit(**{f"arm_lengths{n}": _pad(lengths), f"arm_angles{n}": _pad(angles), f"arm_u{n}": _pad(u)})
    return out[f"arm_measures{n}"][:k]


def grad_in_arm(lengths, angles, u):
    """The forward-mode Jacobian of ``arm_measures`` in (lengths, angles) of one arm: ``(6, n)`` each."""
    n = np.shape(lengths)[0]
    return kit(**{f"grad_arm_lengths{n}": lengths, f"grad_arm_angles{n}": angles, f"grad_arm_u{n}": u})[f"grad_arm{n}"]


def grad_in_j(j, u):
    """The forward-mode Jacobian ``(6, 3, n)`` of ``all_measures`` in one 3 x n Jacobian (n = 3, 4)."""
    n = np.shape(j)[-1]
    return kit(**{f"grad_J{n}": j, f"grad_u{n}": u})[f"grad_J{n}"]


def grads_in_j(j, u):
    """For one 3 x 3 Jacobian: the forward-mode Jacobian of ``all_measures`` and the reverse-mode
    gradient of the sum of its first four entries."""
    out = kit(grad_J3=j, grad_u3=u)
    return out["grad_J3"], out["grad_J_rev3"]


# ----------------------------------------------------------------------------------------------
# NumPy references


def np_measures(j, u):
    """(sigma_min, sigma_max, yoshikawa, 1/kappa, velocity_along, force_along) of J (..., m, n)."""
    s = np.linalg.svd(j, compute_uv=False)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    g_inv = np.linalg.inv(j @ np.swapaxes(j, -1, -2))
    va = 1.0 / np.sqrt(np.einsum("...i,...ij,...j->...", u, g_inv, u))
    fa = 1.0 / np.linalg.norm(np.einsum("...mn,...m->...n", j, u), axis=-1)
    return s[..., -1], s[..., 0], np.prod(s, -1), s[..., -1] / s[..., 0], va, fa


def np_jacobian(lengths, q):
    """The 2 x n planar Jacobian, written out: column i = perp(tip - joint i)."""
    a = np.cumsum(q)
    links = lengths[:, None] * np.stack([np.cos(a), np.sin(a)], -1)
    r = np.cumsum(links[::-1], 0)[::-1]
    return np.stack([-r[:, 1], r[:, 0]])


def np_mean(x, w):
    return np.sum(w * np.where(w > 0, x, 0)) / np.sum(w) if np.sum(w) > 0 else 0.0


def np_cvar(x, w, alpha):
    """Mean of the worst alpha share of the weighted samples (the boundary sample in part)."""
    keep = w > 0
    x, w = x[keep], w[keep]
    if w.sum() == 0:
        return 0.0
    order = np.argsort(x)
    x, w = x[order], w[order]
    budget, acc, used = alpha * w.sum(), 0.0, 0.0
    for xi, wi in zip(x, w):
        take = min(wi, budget - used)
        if take <= 0:
            break
        acc += take * xi
        used += take
    return acc / budget


def np_aggregate(x, w, how, alpha=None):
    if how == "mean":
        return np_mean(x, w)
    if how == "min":
        return float(np.min(x[w > 0])) if np.any(w > 0) else 0.0
    return np_cvar(x, w, alpha)


def np_2r_samples(design, points, tangents, base=(0.0, 0.0), limit2=None):
    """Per-sample feasibility and measures of a 2R design (L1, L2, ...) at world points: elbow-up
    IK by arccos, the Jacobian of the posture, the measures by SVD (NaN where infeasible)."""
    l1, l2 = design[0], design[1]
    d = points - np.asarray(base)
    r = np.linalg.norm(d, axis=-1)
    reach = (r >= abs(l1 - l2)) & (r <= l1 + l2)
    c = np.clip((r * r - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1, 1)
    t2 = -np.arccos(c)
    t1 = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    within = np.ones_like(reach)
    margin = np.min(np.abs(np.stack([r - abs(l1 - l2), r - (l1 + l2)])), 0)
    if limit2 is not None:
        shifted = t2[:, None] + 2 * np.pi * np.arange(-2, 3)
        within = np.any((shifted >= limit2[0]) & (shifted <= limit2[1]), -1)
        margin = np.minimum(margin, np.min(np.abs(shifted[:, :, None] - np.asarray(limit2)), (1, 2)))
    feas = reach & within
    s1, c1, s12, c12 = np.sin(t1), np.cos(t1), np.sin(t1 + t2), np.cos(t1 + t2)
    j = np.stack([np.stack([-l1 * s1 - l2 * s12, -l2 * s12], -1), np.stack([l1 * c1 + l2 * c12, l2 * c12], -1)], -2)
    u = tangents / np.linalg.norm(tangents, axis=-1, keepdims=True)
    out = {name: np.full(len(points), np.nan) for name in NAMES}
    smin, smax, w, ic, va, fa = np_measures(j[feas], u[feas])
    for name, v in zip(NAMES, (w, ic, smin, va, fa)):
        out[name][feas] = v
    return feas, out, margin


def ellipse_samples(a, b, n):
    t = 2 * np.pi * np.arange(n) / n
    return np.stack([a * np.cos(t), b * np.sin(t)], -1), np.stack([-a * np.sin(t), b * np.cos(t)], -1)


# ----------------------------------------------------------------------------------------------
# 1. measures against NumPy's SVD


def test_measures_equal_numpy_svd_on_random_jacobians(rng, x64):
    for m, ns in ((2, (2, 3, 4, 5)), (3, (3, 4, 5))):
        for n in ns:
            j = rng.normal(size=(40, m, n))
            u = rng.normal(size=(40, m))
            u /= np.linalg.norm(u, axis=-1, keepdims=True)
            smin, smax, w, ic, va, fa = np_measures(j, u)
            got, by_name = measures_of_j(j, u, dispatched=True) if (m, n) == (2, 3) else (measures_of_j(j, u), None)
            np.testing.assert_allclose(got[:, 5], smax, rtol=1e-12)  # sigma_max of singular_extremes
            for k, ref in enumerate((w, ic, smin, va, fa)):
                np.testing.assert_allclose(got[:, k], ref, rtol=1e-11, atol=1e-13, err_msg=f"{NAMES[k]} {m}x{n}")
                if by_name is not None:  # the dispatcher, on one shape
                    np.testing.assert_allclose(by_name[k], ref, rtol=1e-11, atol=1e-13)
            # the direction is normalised: a scaled u gives the same directional measures
            got2 = measures_of_j(j, 3.7 * u)
            np.testing.assert_allclose(got2[:, 3:5], got[:, 3:5], rtol=1e-13)


def test_scale_rotation_multiplies_the_third_row_only(rng, x64):
    j = rng.normal(size=(5, 3, 4))
    out = np.asarray(scaled(j, 0.37))
    np.testing.assert_array_equal(out[:, :2], j[:, :2])
    np.testing.assert_array_equal(out[:, 2], j[:, 2] * 0.37)
    # the singular values of the scaled Jacobian are NumPy's of the scaled matrix (yoshikawa: column 0)
    ref = j.copy()
    ref[:, 2] *= 0.37
    np.testing.assert_allclose(measures_of_j(out, np.ones(3))[:, 0],
                               np.prod(np.linalg.svd(ref, compute_uv=False), -1),
                               rtol=1e-12)


def _ones(shape):
    """A JAX array of ones (put on the device: no op is compiled for it, as jnp.asarray would)."""
    return jax.device_put(np.ones(shape))


def test_shape_errors_name_j_and_u():
    with pytest.raises(ValueError, match="J"):
        C.yoshikawa(_ones((4, 5)))
    with pytest.raises(ValueError, match="J"):
        C.inverse_condition(_ones((1, 3)))
    with pytest.raises(ValueError, match="J"):
        C.min_singular(_ones((3, 2)))  # fewer joints than task rows
    with pytest.raises(ValueError, match="J"):
        C.scale_rotation(_ones((2, 3)), 0.5)
    with pytest.raises(ValueError, match="u"):
        C.velocity_along(_ones((2, 3)), _ones(3))
    with pytest.raises(ValueError, match="u"):
        C.force_along(_ones((3, 3)), _ones(2))
    with pytest.raises(ValueError, match="u"):
        C.measure("velocity_along", _ones((2, 3)))
    with pytest.raises(ValueError, match="measure"):
        C.measure("dexterity", _ones((2, 3)))


def test_a_jacobian_without_a_row_axis_is_a_value_error_naming_j():
    # A 1-D J has no row axis: the documented shape error, not an IndexError from inside.
    with pytest.raises(ValueError, match="J"):
        C.yoshikawa(_ones(3))


# ----------------------------------------------------------------------------------------------
# 2. the Robotics Toolbox as a peer


def test_jacobian_and_measures_equal_the_robotics_toolbox(rng, x64):
    import roboticstoolbox as rtb
    xy = [True, True, False, False, False, False]
    se2 = [True, True, False, False, False, True]
    for n in (2, 3, 4, 5):
        lengths = rng.uniform(0.1, 0.6, (3, n))
        qs = rng.uniform(-np.pi, np.pi, (3, n))
        ours = np.asarray(jacobian(lengths, qs))
        for lens, q, j in zip(lengths, qs, ours):
            ets = rtb.ETS([e for length in lens for e in (rtb.ET.Rz(), rtb.ET.tx(float(length)))])
            robot = rtb.Robot(ets)
            j0 = robot.jacob0(q)
            np.testing.assert_allclose(j, j0[:2], atol=1e-12)
            np.testing.assert_allclose(j0[5], np.ones(n), atol=1e-12)  # the SE(2) row: d(sum q)/dq
            np.testing.assert_allclose(np_jacobian(lens, q), j, atol=1e-12)
            # the measures (columns 0-2: yoshikawa, inverse_condition, min_singular) in one padded
            # program per Jacobian shape (those of the NumPy test above)
            ours_m = measures_of_j(j[None], np.ones(2))[0]
            j3 = np.vstack([j, np.ones((1, n))])
            if n >= 3:
                ours3_m = measures_of_j(j3[None], np.ones(3))[0]
                ours_s_m = measures_of_j(np.asarray(scaled(j3, 0.3))[None], np.ones(3))[0]
            for k, method in enumerate(("yoshikawa", "invcondition", "minsingular")):
                ref = robot.manipulability(q, method=method, axes=xy)
                assert float(ours_m[k]) == pytest.approx(float(ref), rel=1e-9, abs=1e-12), (n, method)
                if n >= 3:
                    ref3 = robot.manipulability(q, method=method, axes=se2)
                    assert float(ours3_m[k]) == pytest.approx(float(ref3), rel=1e-9, abs=1e-12), (n, method)
                    # the rotation row scaled by a length: the toolbox given the scaled Jacobian
                    js = j0.copy()
                    js[5] *= 0.3
                    ref_s = robot.manipulability(J=js, method=method, axes=se2)
                    assert float(ours_s_m[k]) == pytest.approx(float(ref_s), rel=1e-9, abs=1e-12), (n, method)


# ----------------------------------------------------------------------------------------------
# 3. closed forms of the 2R arm


def test_two_link_closed_forms(rng, x64):
    l1 = 0.4
    lengths = np.array([l1, l1 / np.sqrt(2)])
    u = np.array([0.6, 0.8])
    # every posture below in one batched call
    postures = [(t1, t2) for t1 in (0.0, 0.7, -2.0) for t2 in (3 * np.pi / 4, 0.0, np.pi, -np.pi)]
    ms = dict(zip(postures, arm_measures_batch(lengths[None], np.array(postures), u)))
    for t1 in (0.0, 0.7, -2.0):
        m = ms[t1, 3 * np.pi / 4]
        assert m[1] == pytest.approx(1.0, abs=1e-12)  # isotropic: 1/kappa = 1
        assert m[2] == pytest.approx(np.sqrt(l1 * l1 / np.sqrt(2) / 1.0 * np.sin(3 * np.pi / 4)), rel=1e-12)
        # isotropic: every direction reaches sigma, and the force along it is 1 / sigma
        assert m[3] == pytest.approx(m[2], rel=1e-12) and m[4] == pytest.approx(1 / m[2], rel=1e-12)
        for t2 in (0.0, np.pi, -np.pi):
            m = ms[t1, t2]
            np.testing.assert_allclose(m[:4], 0.0, atol=1e-12)
    ls = rng.uniform(0.05, 0.6, (50, 2))
    qs = rng.uniform(-np.pi, np.pi, (50, 2))
    w = arm_measures_batch(ls, qs, u)[:, 0]
    np.testing.assert_allclose(w, ls[:, 0] * ls[:, 1] * np.abs(np.sin(qs[:, 1])), rtol=1e-12, atol=1e-15)


def test_velocity_along_a_singular_jacobian_within_its_range_is_the_reachable_speed(x64):
    # Fully stretched 2R arm: J has rank 1, its range is the direction perpendicular to the arm.
    # The module's definition -- "the tip speed reached along u per unit joint-speed norm ... 0
    # where J cannot move along u (singular, and u off the range of J)" -- gives, for u in the
    # range, max{t : J qdot = t u, |qdot| = 1} = 1 / |J^+ u| = sigma_max (here sqrt((L1+L2)^2 + L2^2)).
    l1, l2 = 0.3, 0.2
    j = jacobian(np.tile([l1, l2], (3, 1)), np.zeros((3, 2)))[0]  # (three copies: the kit's input shape)
    np.testing.assert_array_equal(j, [[0.0, 0.0], [l1 + l2, l2]])  # along x: exact
    u = np.array([0.0, 1.0])
    expected = 1.0 / np.linalg.norm(np.linalg.pinv(j) @ u)
    assert expected == pytest.approx(np.hypot(l1 + l2, l2), rel=1e-12)
    # off the range (along the arm) the arm cannot move: 0, and a force along it needs no torque
    radial = np.array([1.0, 0.0])
    # velocity_along and force_along (columns 3 and 4 of the measures), radially and along u
    (*_, v_radial, f_radial, _), (*_, v_u, f_u, _) = measures_of_j(np.stack([j, j]), np.stack([radial, u]))
    assert float(v_radial) == 0.0
    assert float(f_radial) == np.inf
    assert float(f_u) == pytest.approx(1 / np.linalg.norm(j.T @ u), rel=1e-12)
    assert float(v_u) == pytest.approx(expected, rel=1e-9)


# ----------------------------------------------------------------------------------------------
# 4. gradients


def _finite(tree):
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(tree))


def test_gradients_are_finite_at_singularities_and_repeated_singular_values(rng, x64):
    u2 = np.asarray([0.6, -0.8])
    l_iso = np.asarray([0.4, 0.4 / np.sqrt(2)])
    cases = [
        (np.asarray([0.3, 0.2]), np.asarray([0.5, 0.0])),  # stretched
        (np.asarray([0.3, 0.2]), np.asarray([0.5, np.pi])),  # folded
        (np.asarray([0.25, 0.25]), np.asarray([0.1, np.pi])),  # folded onto the base: J = 0 at L1 = L2
        (l_iso, np.asarray([0.2, 3 * np.pi / 4])),  # isotropic: repeated singular values
        (l_iso, np.asarray([0.2, -3 * np.pi / 4])),
        (np.asarray([0.3, 0.2, 0.1]), np.zeros(3)),  # a 3-link arm fully stretched
        (np.asarray([0.3, 0.2, 0.1]), np.asarray([0.0, np.pi, 0.0])),
    ]
    for lengths, angles in cases:
        g = grad_in_arm(lengths, angles, u2)
        assert _finite(g), (lengths, angles)
        # the direction radial to a stretched arm: force_along is inf there, its gradient still finite
        g = grad_in_arm(lengths, angles, np.asarray([np.cos(0.5), np.sin(0.5)]))
        assert _finite(g), (lengths, angles)
    u3 = np.asarray([0.3, -0.5, 0.81])
    for n in (3, 4):
        q, _ = np.linalg.qr(rng.normal(size=(n, 3)))
        iso = 0.7 * q.T  # orthogonal rows of equal norm: J J^T = 0.49 I (a triple eigenvalue)
        np.testing.assert_allclose(iso @ iso.T, 0.49 * np.eye(3), atol=1e-14)
        double = q.T * np.array([[0.5], [0.5], [0.2]])  # a double eigenvalue
        rank1 = np.outer(rng.normal(size=3), rng.normal(size=n))
        rank2 = np.outer(rng.normal(size=3), rng.normal(size=n)) + np.outer(rng.normal(size=3), rng.normal(size=n))
        stretched = np.vstack([np_jacobian(np.full(n, 0.2), np.zeros(n)), np.ones(n)])
        for j in (iso, double, rank1, rank2, stretched, np.zeros((3, n))):
            # forward mode, and for n = 3 reverse mode too
            assert _finite(grads_in_j(j, u3) if n == 3 else grad_in_j(j, u3)), j
        # the values there are NumPy's
        got = measures_of_j(iso[None], u3)[0]
        np.testing.assert_allclose(got, [0.7**3, 1.0, 0.7, 0.7, 1 / 0.7, 0.7], rtol=1e-12)
        # rank 1: sigma_min = w / sqrt(lambda_2 lambda_3) is a quotient of two roundoffs there, so it
        # is 0 only to sqrt(eps) of the scale (NumPy's SVD: to eps)
        got = measures_of_j(rank1[None], u3)[0]
        scale = np.linalg.norm(rank1)
        np.testing.assert_allclose(got[[0, 3]], 0.0, atol=1e-14 * scale**3)
        np.testing.assert_allclose(got[[1, 2]], 0.0, atol=1e-7 * scale)


def _central(f, x, h):
    out = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e.flat[i] = h
        out.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(out, -1)


def test_gradients_equal_central_differences_at_generic_postures(rng, x64):
    h = 1e-6
    for n in (2, 3):
        lengths = rng.uniform(0.1, 0.5, n)
        angles = rng.uniform(-2.5, 2.5, n)
        u = rng.normal(size=2)
        gl, ga = (np.asarray(x) for x in grad_in_arm(lengths, angles, u))

        # every perturbation in one batched call
        def f_l(ls):
            return arm_measures_batch(ls, angles[None], u)

        def f_a(qs):
            return arm_measures_batch(lengths[None], qs, u)

        for grad, x0, f in ((gl, lengths, f_l), (ga, angles, f_a)):
            steps = np.concatenate([x0 + h * np.eye(n), x0 - h * np.eye(n)])
            vals = f(steps)
            fd = ((vals[:n] - vals[n:]) / (2 * h)).T  # (6, n)
            np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd)))
    u3 = rng.normal(size=3)
    for n in (3, 4):
        j = rng.normal(size=(3, n))
        if n == 3:  # reverse mode: the same gradient
            g, rev = (np.asarray(x) for x in grads_in_j(j, u3))  # (6, 3, n), (3, n)
            np.testing.assert_allclose(rev, g[:4].sum(0), rtol=1e-12, atol=1e-14)
        else:
            g = np.asarray(grad_in_j(j, u3))
        steps = np.concatenate([j + h * np.eye(3 * n).reshape(-1, 3, n), j - h * np.eye(3 * n).reshape(-1, 3, n)])
        vals = measures_of_j(steps, np.asarray(u3))
        fd = ((vals[: 3 * n] - vals[3 * n:]) / (2 * h)).T.reshape(6, 3, n)
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd)))


# ----------------------------------------------------------------------------------------------
# 5. aggregations


@functools.partial(jax.jit, static_argnums=0)
def _aggregate_all(hows, arrays):
    return [C.aggregate(x, w, how, **dict(zip(names, values))) for (how, names), (x, w, values) in zip(hows, arrays)]


def aggregate_all(calls):
    """``{key: C.aggregate(x, weight, how, **kw)}`` for ``calls`` ``{key: (x, weight, how, kw)}``, all in
    one compiled program (the keyword values traced)."""
    keys = tuple(calls)
    hows = tuple((calls[k][2], tuple(sorted(calls[k][3]))) for k in keys)
    arrays = tuple((calls[k][0], calls[k][1], tuple(calls[k][3][n] for n in sorted(calls[k][3]))) for k in keys)
    return dict(zip(keys, (np.asarray(v) for v in _aggregate_all(hows, arrays))))


def test_mean_and_min_weigh_multiplicity_and_feasibility(rng, x64):
    x = rng.normal(size=30)
    mult = rng.integers(0, 4, 30).astype(float)
    feas = rng.uniform(0, 1, 30)
    feas[:5] = 0.0
    feas[5:10] = 1.0
    w = mult * feas
    xb = rng.normal(size=(3, 30))  # a batch of tasks
    xn = x.copy()
    xn[feas == 0] = np.nan  # infeasible samples holding NaN
    calls = {"mean": (x, mult, "mean", dict(feasible=feas)), "min": (x, mult, "min", dict(feasible=feas)),
             "batch": (xb, mult, "mean", dict(feasible=feas)), "nan mean": (xn, mult, "mean", dict(feasible=feas)),
             "nan min": (xn, mult, "min", dict(feasible=feas)),
             "min below 1/2": (x, mult, "min", dict(feasible=np.full(30, 0.49)))}
    for how, kw in (("mean", {}), ("min", {}), ("smooth_min", {"temperature": 0.1}), ("cvar", {"alpha": 0.3})):
        calls["infeasible", how] = (x, mult, how, dict(feasible=np.zeros(30), **kw))
        calls["no weight", how] = (x, np.zeros(30), how, kw)
    got = aggregate_all(calls)
    assert float(got["mean"]) == pytest.approx(np.sum(w * x) / np.sum(w), rel=1e-13)
    counts = (mult > 0) & (feas >= 0.5)
    assert float(got["min"]) == np.min(x[counts])
    # a batch of tasks: one value per row
    np.testing.assert_allclose(got["batch"], [np.sum(w * r) / np.sum(w) for r in xb], rtol=1e-13)
    # infeasible samples count for nothing, whatever they hold
    assert float(got["nan mean"]) == pytest.approx(np.sum(w * x) / np.sum(w), rel=1e-13)
    assert float(got["nan min"]) == np.min(x[counts])
    # no sample counts: every aggregation is 0
    for how in ("mean", "min", "smooth_min", "cvar"):
        assert float(got["infeasible", how]) == 0.0, how
        assert float(got["no weight", how]) == 0.0, how
    # feasibility below 1/2 everywhere: the minimum has no sample
    assert float(got["min below 1/2"]) == 0.0


def test_smooth_min_lies_between_min_and_mean_and_tends_to_the_min(rng, x64):
    x = rng.uniform(0.2, 1.0, 25)
    mult = rng.integers(1, 5, 25).astype(float)
    lo, mean = np.min(x), np.sum(mult * x) / np.sum(mult)
    temps = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001)
    # every temperature in one vmapped call
    smooth = np.asarray(jax.jit(jax.vmap(lambda t: C.aggregate(x, mult, "smooth_min", temperature=t)))(np.array(temps)))
    gaps = []
    for t, sm in zip(temps, smooth):
        sm = float(sm)
        ref = -t * np.log(np.sum(mult * np.exp(-(x - lo) / t)) / np.sum(mult)) + lo
        assert sm == pytest.approx(ref, rel=1e-12)
        assert lo <= sm <= mean
        # -T log(sum w e^{-x/T} / W) <= min + T log(W / w_argmin)
        assert sm - lo <= t * np.log(np.sum(mult) / mult[np.argmin(x)]) + 1e-15
        gaps.append(sm - lo)
    assert np.all(np.diff(gaps) < 0) and gaps[-1] < 1e-2


def test_cvar_is_the_mean_of_the_worst_share_of_the_expanded_samples(rng, x64):
    x = rng.normal(size=12)
    mult = rng.integers(1, 4, 12)
    feas = np.ones(12)
    feas[[2, 7]] = 0.0
    expanded = np.sort(np.repeat(x[feas > 0], mult[feas > 0]))
    total = expanded.size
    ks = (1, 3, total // 2, total - 1, total)
    partial = (0.05, 0.21, 0.5 + 0.5 / total, 0.77)
    a = np.linspace(0.3, 0.31, 11)
    alphas = np.array([k / total for k in ks] + list(partial) + [1.0] + list(a))
    # every alpha in one vmapped call
    cvar = jax.jit(jax.vmap(lambda al: C.aggregate(x, mult.astype(float), "cvar", alpha=al, feasible=feas)))
    values = [float(v) for v in np.asarray(cvar(alphas))]
    # alpha W an integer: the mean of the alpha W smallest entries of the repeated list
    for k, got in zip(ks, values[:5]):
        assert got == pytest.approx(np.mean(expanded[:k]), rel=1e-12), k
    # otherwise the boundary sample counts in part
    for alpha, got in zip(partial, values[5:9]):
        budget = alpha * total
        k = int(np.floor(budget))
        ref = (np.sum(expanded[:k]) + (budget - k) * expanded[k]) / budget
        assert got == pytest.approx(ref, rel=1e-12), alpha
        assert got == pytest.approx(np_cvar(x, mult * feas, alpha), rel=1e-12)
    # alpha = 1: the mean
    mean = np.sum(mult * feas * x) / np.sum(mult * feas)
    assert values[9] == pytest.approx(mean, rel=1e-12)
    # continuous in alpha
    vals = np.array(values[10:])
    assert np.max(np.abs(np.diff(vals))) < 0.01


def test_cvar_ignores_infinite_values_outside_the_worst_share(x64):
    # force_along is inf where a force along u needs no torque; such a sample is the best, not in
    # the worst share, so the CVaR is that of the finite samples: (1 + 2) / 2.
    x = np.array([1.0, 2.0, np.inf, 4.0])
    assert float(jax.jit(C.aggregate, static_argnames="how")(x, np.ones(4), "cvar", alpha=0.5)) == 1.5


def test_bad_aggregation_arguments_raise_naming_them():
    x, w = jax.device_put(np.arange(4.0)), _ones(4)
    with pytest.raises(ValueError, match="aggregate"):
        C.aggregate(x, w, "median")
    with pytest.raises(ValueError, match="temperature"):
        C.aggregate(x, w, "smooth_min")
    with pytest.raises(ValueError, match="alpha"):
        Criterion("yoshikawa", "cvar", alpha=0.0)
    with pytest.raises(ValueError, match="alpha"):
        Criterion("yoshikawa", "cvar", alpha=1.5)
    with pytest.raises(ValueError, match="temperature"):
        Criterion("min_singular", "smooth_min")
    with pytest.raises(ValueError, match="temperature"):
        Criterion("min_singular", "smooth_min", temperature=-0.1)
    with pytest.raises(ValueError, match="aggregate"):
        Criterion("min_singular", "median")
    with pytest.raises(ValueError, match="measure"):
        Criterion("dexterity")
    with pytest.raises(ValueError, match="name"):
        Criterion("yoshikawa", name="not an identifier")


def test_aggregate_refuses_an_alpha_or_temperature_outside_its_domain():
    # aggregate's documented domain: alpha in (0, 1], temperature > 0 (as Criterion enforces).
    x, w = jax.device_put(np.arange(1.0, 5.0)), _ones(4)
    for alpha in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="alpha"):
            C.aggregate(x, w, "cvar", alpha=alpha)
    with pytest.raises(ValueError, match="temperature"):
        C.aggregate(x, w, "smooth_min", temperature=-1.0)


# ----------------------------------------------------------------------------------------------
# 6. compositions


def test_paper_kinds_are_their_formulas_bit_for_bit_in_float32(rng):
    prob = jm.problems.paper("ellipse")
    actions = rng.uniform(-1, 1, (256, 3)).astype(np.float32)
    t = terms_of(prob, actions)
    assert t.wn_bar.dtype == jnp.float32
    w, wn, b, unr, ln = (np.asarray(x) for x in
                         (t.w_bar, t.wn_bar, t.band_penalty, t.unreach_penalty, t.length_penalty))
    common = -unr - ln
    hand = {"raw": w + common, "norm": wn + common, "band": -b + common, "hybrid": (wn - b) + common}
    for kind, ref in hand.items():
        got = np.asarray(reward_from_terms(t, kind))
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, ref, err_msg=kind)
        np.testing.assert_array_equal(np.asarray(jax.jit(reward_from_terms, static_argnums=1)(t, kind)), ref)
        # the paper's formula left to right: equal to float32 rounding
        np.testing.assert_allclose(got, {"raw": w - unr - ln, "norm": wn - unr - ln, "band": -b - unr - ln,
                                         "hybrid": wn - b - unr - ln}[kind], rtol=0, atol=1e-6)
        # the same pairs as a composed kind give the same bits
        pairs = dict(C.PAPER_COMPOSITIONS[kind])
        np.testing.assert_array_equal(np.asarray(reward_from_terms(t, C.composition(pairs))), ref)
    # inside one program too: the problem's reward is the formula on the same terms, bit for bit
    def in_jit(a):
        t = prob.terms(a)
        common = -t.unreach_penalty - t.length_penalty
        forms = {"raw": t.w_bar + common, "norm": t.wn_bar + common, "band": -t.band_penalty + common,
                 "hybrid": (t.wn_bar - t.band_penalty) + common}
        return {k: reward_from_terms(t, k) for k in forms}, forms, prob(a)

    got, forms, called = jax.jit(in_jit)(actions)
    for kind in forms:
        np.testing.assert_array_equal(np.asarray(got[kind]), np.asarray(forms[kind]), err_msg=kind)
    np.testing.assert_array_equal(np.asarray(called), np.asarray(forms["hybrid"]))
    # (XLA may contract the fused sum, so against the terms read back it agrees to rounding)
    np.testing.assert_allclose(np.asarray(called), hand["hybrid"], rtol=0, atol=1e-6)


def test_composed_kinds(rng, x64):
    prob = jm.problems.paper("ellipse", kind={"wn_bar": 2.0, "length_penalty": -1.0}, n_points=60)
    actions = rng.uniform(-1, 1, (16, 3))
    rewards, t = rewards_and_terms_of(prob, actions)
    np.testing.assert_array_equal(np.asarray(rewards), 2.0 * np.asarray(t.wn_bar) - np.asarray(t.length_penalty))
    base = jm.problems.paper("ellipse")
    with pytest.raises(ValueError, match="dexterity"):
        base.replace(kind={"wn_bar": 1.0, "dexterity": 1.0})
    with pytest.raises(ValueError, match="wn_bar"):
        base.replace(kind={"wn_bar": float("nan")})
    with pytest.raises(ValueError, match="length_penalty"):
        base.replace(kind={"wn_bar": 1.0, "length_penalty": float("inf")})
    with pytest.raises(ValueError, match="kind"):
        base.replace(kind={})
    # a criterion's name may be used in a kind; a criterion named as a term is refused
    crit = Criterion("inverse_condition")
    assert jm.problems.paper("ellipse", criteria=crit, kind={"inverse_condition_mean": 1.0}).kind == (
        ("inverse_condition_mean", 1.0),)
    with pytest.raises(ValueError, match="wn_bar"):
        jm.problems.paper("ellipse", criteria=Criterion("yoshikawa", name="wn_bar"))
    with pytest.raises(ValueError, match="coverage"):
        jm.Problem(jm.Ellipse(0.4, 0.25), jm.ArmSpace(), criteria=Criterion("yoshikawa", name="coverage"))
    with pytest.raises(ValueError, match="distinct"):
        jm.problems.paper("ellipse", criteria=(Criterion("yoshikawa"), Criterion("yoshikawa")))
    with pytest.raises(ValueError, match="criteria"):
        jm.problems.paper("circle", criteria=Criterion("yoshikawa"))  # the phi space solves no postures
    with pytest.raises(ValueError, match="yoshikawa_mean"):  # a term a composition names must exist
        C.compose(t, (("yoshikawa_mean", 1.0),))


# ----------------------------------------------------------------------------------------------
# 7. problems against NumPy

CRITERIA = (
    Criterion("inverse_condition", "min"),
    Criterion("min_singular", "mean"),
    Criterion("yoshikawa", "cvar", alpha=0.25),
    Criterion("velocity_along", "mean"),
    Criterion("force_along", "min"),
)
UNDIRECTED = CRITERIA[:3]


def np_criteria(design, points, tangents, base=(0.0, 0.0), limit2=None, criteria=CRITERIA):
    feas, per, margin = np_2r_samples(design, points, tangents, base, limit2)
    w = feas.astype(float)
    return {c.name: np_aggregate(per[c.measure], w, c.aggregate, c.alpha) for c in criteria}, feas, margin


def _check_against(got, ref):
    for name, v in ref.items():
        assert float(got[name]) == pytest.approx(v, rel=1e-9, abs=1e-12), name


def test_arm_space_criteria_equal_numpy(x64):
    task = jm.Ellipse(0.4, 0.25)
    base, limit2 = (0.05, -0.03), (-2.6, -0.3)
    space = jm.ArmSpace(base=base, limits=(None, limit2))
    prob = jm.Problem(task, space, n_points=90, criteria=CRITERIA)
    designs = np.array([[0.25, 0.2], [0.3, 0.15], [0.2, 0.2], [0.32, 0.12], [0.45, 0.1]])
    actions = 2 * (designs - 0.05) / 0.55 - 1
    pts, tan = ellipse_samples(0.4, 0.25, 90)
    lost_limit = lost_reach = 0
    for fields, criteria, d in read_each(criteria_and_losses_of, prob, actions):
        ref, feas, margin = np_criteria(d, pts, tan, base, limit2)
        assert np.min(margin) > 1e-6  # no sample on a boundary of its tests
        assert feas.sum() > 10
        _check_against(criteria, ref)
        assert float(fields["coverage"]) == pytest.approx(feas.mean(), abs=1e-12)
        lost_limit += float(fields["lost_joint_limit"])
        lost_reach += float(fields["lost_unreachable"])
    assert lost_limit > 0 and lost_reach > 0  # both the joint limit and the annulus bind somewhere


def test_box_space_criteria_equal_numpy_on_both_pipelines(x64):
    pts, tan = ellipse_samples(0.4, 0.25, 90)
    designs = np.array([[0.25, 0.2, 1.0], [0.3, 0.15, 0.0], [0.2, 0.22, 2.0], [0.33, 0.12, 3.0]])
    lo, hi = np.array([0.05, 0.05, 0.0]), np.array([0.6, 0.6, np.pi])
    actions = 2 * (designs - lo) / (hi - lo) - 1
    for crits in (CRITERIA, UNDIRECTED):  # the points pipeline, and the fast path (compressed radii)
        prob = jm.problems.paper("ellipse", criteria=crits, n_points=90)
        for _, criteria, d in read_each(criteria_of, prob, actions):
            ref, feas, margin = np_criteria(d, pts, tan, criteria=crits)
            assert np.min(margin) > 1e-6 and feas.sum() > 10
            _check_against(criteria, ref)


def test_nlink_criteria_equal_the_two_link_values_and_numpy_for_three_links(x64):
    pts, tan = ellipse_samples(0.4, 0.25, 90)
    lengths = np.array([[0.25, 0.2], [0.3, 0.15], [0.33, 0.12]])
    prob2 = jm.arms.problem("ellipse", n=2, criteria=CRITERIA, n_points=90)
    for d, (_, criteria, _) in zip(lengths, read_each(criteria_of, prob2, 2 * (lengths - 0.05) / 0.55 - 1)):
        ref = np_criteria(d, pts, tan)[0]
        for name, v in ref.items():
            assert float(criteria[name]) == pytest.approx(v, rel=1e-6, abs=1e-9), name
    # three links: NumPy measures on the postures the library's IK returns
    crit3 = (Criterion("velocity_along", "mean"), Criterion("force_along", "min"),
             Criterion("yoshikawa", "cvar", alpha=0.25), Criterion("inverse_condition", "mean"))
    prob3 = jm.arms.problem("ellipse", n=3, criteria=crit3, n_points=90)
    lengths3 = np.array([[0.2, 0.15, 0.1], [0.2, 0.1, 0.05]])  # covers the ellipse; misses its far ends
    terms = read_each(criteria_and_coverage_of, prob3, 2 * (lengths3 - 0.05) / 0.55 - 1)
    r = np.linalg.norm(pts, axis=-1)
    targets = np.stack([r, np.zeros_like(r)], -1)
    phi = np.arctan2(pts[:, 1], pts[:, 0])
    u = tan / np.linalg.norm(tan, axis=-1, keepdims=True)
    cs, sn = np.cos(-phi), np.sin(-phi)
    u_local = np.stack([cs * u[:, 0] - sn * u[:, 1], sn * u[:, 0] + cs * u[:, 1]], -1)  # turned as the sample onto +x
    for i, (ls, (fields, criteria, _)) in enumerate(zip(lengths3, terms)):
        sol = ik(ls, targets)
        q, feas = np.asarray(sol.angles), np.asarray(sol.reachable)
        assert feas.sum() == (90 if i == 0 else (r <= 0.35 - 1e-6).sum()) and 10 < feas.sum()
        assert float(fields["coverage"]) == pytest.approx(feas.mean(), abs=1e-12)
        j = np.stack([np_jacobian(ls, qk) for qk in q])
        smin, smax, w, ic, va, fa = np_measures(j, u_local)
        per = dict(velocity_along=va, force_along=fa, yoshikawa=w, inverse_condition=ic)
        for c in crit3:
            ref = np_aggregate(np.where(feas, per[c.measure], np.nan), feas.astype(float), c.aggregate, c.alpha)
            assert float(criteria[c.name]) == pytest.approx(ref, rel=1e-7), c.name


# ----------------------------------------------------------------------------------------------
# 8. the smooth feasibility makes criteria differentiable in the design


def test_composed_reward_with_criteria_has_the_gradient_of_a_central_difference(x64):
    crits = (Criterion("inverse_condition", "mean"), Criterion("velocity_along", "smooth_min", temperature=0.05))
    space = jm.ArmSpace(lengths=((0.1, 0.5), (0.05, 0.4)), base=(0.05, -0.03), limits=(None, (-2.6, -0.3)))
    prob = jm.Problem(jm.Ellipse(0.4, 0.25), space, n_points=60, criteria=crits, temperature=0.01,
                      kind={"inverse_condition_mean": 1.0, "velocity_along_smooth_min": 0.5,
                            "unreach_penalty": -1.0, "length_penalty": -1.0})
    h = 1e-6
    a = np.array([[0.1, 0.3], [0.5, -0.2], [-0.3, 0.6]])
    e = h * np.eye(2)
    steps = np.concatenate([a[:, None] + e, a[:, None] - e]).reshape(-1, 2)  # (+, -) x design x axis
    # one program for every action: its reward and the reward's gradient (reverse mode; a program
    # of one action compiles faster than one of a batch)
    vals, grads = (np.array(x) for x in zip(*(value_and_gradient(prob, x) for x in np.concatenate([a, steps]))))
    g, vals = grads[:3], vals[3:].reshape(2, 3, 2)
    assert np.all(np.isfinite(g)) and np.all(np.abs(g) > 1e-6)
    fd = (vals[0] - vals[1]) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
