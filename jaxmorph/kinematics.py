"""Planar 2R kinematics: forward kinematics, the Jacobian (paper eq. 2), closed-form elbow-up IK
and Yoshikawa manipulability.

Conventions: ``lengths`` has shape ``(..., 2)`` = (L1, L2) in metres, ``angles`` ``(..., 2)`` =
(theta1, theta2) in radians, ``points`` ``(..., 2)`` = (x, y) in metres in the base frame; leading
dimensions broadcast. Every function is pure and works under ``jit``, ``vmap`` and ``grad``.

Elbow-up: of the two IK branches we return ``theta2 = -arccos(c)`` in ``[-pi, 0]``, which puts the
elbow on the counter-clockwise side of the base-to-target line (above it for a target on the +x
axis). Manipulability depends on ``|sin theta2|`` only, so the branch does not change any reward.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "forward_kinematics",
    "jacobian",
    "inverse_kinematics",
    "manipulability",
    "manipulability_closed_form",
    "reach_tolerance",
    "annulus_tolerance",
    "safe_sqrt",
]


#: The range of lengths in metres (link lengths, task sizes) the reward is defined on: a micrometre
#: to a thousand kilometres. Every product and square the reward forms, down to ``L^4``, stays a
#: normal float32 number there, so rewards and gradients are finite (see :mod:`jaxmorph.reward`).
MIN_LENGTH, MAX_LENGTH = 1e-6, 1e6


def safe_sqrt(x: jax.Array) -> jax.Array:
    """``sqrt(max(x, 0))`` whose gradient is finite everywhere (0 where ``x <= 0``)."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def max_at(x: jax.Array, axis: int = -1) -> jax.Array:
    """``jnp.max(x, axis)``, the same values, with the gradient on the first maximal entry.

    ``jnp.max``'s gradient is the indicator of the entries equal to the maximum divided by their
    count. XLA may compute ``x`` once for the maximum and again, in another fusion, for the
    comparison; where the two round differently no entry equals the maximum, the count is 0 and
    the gradient is ``inf``. Taking the entry at ``argmax`` compares nothing and divides by
    nothing (at a tie the gradient goes to the first maximal entry: a subgradient).
    """
    i = jnp.argmax(x, axis=axis, keepdims=True)
    return jnp.squeeze(jnp.take_along_axis(x, i, axis=axis), axis)


def min_at(x: jax.Array, axis: int = -1) -> jax.Array:
    """``jnp.min(x, axis)`` with the gradient on the first minimal entry (see :func:`max_at`)."""
    i = jnp.argmin(x, axis=axis, keepdims=True)
    return jnp.squeeze(jnp.take_along_axis(x, i, axis=axis), axis)


def reach_tolerance(l1: jax.Array, l2: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
    """Tolerances on squared radii for the inner and outer edge of the reachable annulus.

    A point exactly on ``r_min`` or ``r_max`` must count as reachable in float32 as in float64,
    although rounding puts it a few ulps on either side. Reachable means
    ``r_min^2 - tol_in <= r^2 <= r_max^2 + tol_out`` with

    * ``tol_in = 4 eps r_min (r_min + r_max)``: the rounding of ``(L1 - L2)^2`` (an absolute error of
      about an ulp of ``L1`` in ``L1 - L2``, doubled by the square) and of ``r^2`` near ``r_min``;
    * ``tol_out = 4 eps r_max^2``.

    That is a few ulps of each edge and no more: a path whose radius is stationary at an extreme
    (an ellipse near its minor axis) has neighbouring samples only ~1e-6 apart in ``r^2`` at
    N = 720, and a looser tolerance scaled by ``r_max^2`` at both edges would admit them.
    """
    return annulus_tolerance(jnp.abs(l1 - l2), l1 + l2, dtype)


def annulus_tolerance(rmin: jax.Array, rmax: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
    """:func:`reach_tolerance` for any annulus ``[rmin, rmax]`` (also the n-link arms')."""
    eps = float(jnp.finfo(dtype).eps)
    return 4 * eps * rmin * (rmin + rmax), 4 * eps * rmax * rmax


def forward_kinematics(lengths: jax.Array, angles: jax.Array) -> jax.Array:
    """End-effector position (paper eq. 1). Returns shape ``(..., 2)``."""
    l1, l2 = lengths[..., 0], lengths[..., 1]
    t1, t2 = angles[..., 0], angles[..., 1]
    x = l1 * jnp.cos(t1) + l2 * jnp.cos(t1 + t2)
    y = l1 * jnp.sin(t1) + l2 * jnp.sin(t1 + t2)
    return jnp.stack([x, y], axis=-1)


def jacobian(lengths: jax.Array, angles: jax.Array) -> jax.Array:
    """The 2x2 Jacobian d(x, y)/d(theta1, theta2) of eq. (2). Returns shape ``(..., 2, 2)``."""
    l1, l2 = lengths[..., 0], lengths[..., 1]
    t1, t12 = angles[..., 0], angles[..., 0] + angles[..., 1]
    row0 = jnp.stack([-l1 * jnp.sin(t1) - l2 * jnp.sin(t12), -l2 * jnp.sin(t12)], axis=-1)
    row1 = jnp.stack([l1 * jnp.cos(t1) + l2 * jnp.cos(t12), l2 * jnp.cos(t12)], axis=-1)
    return jnp.stack([row0, row1], axis=-2)


def manipulability(lengths: jax.Array, angles: jax.Array) -> jax.Array:
    """Yoshikawa's index ``sqrt(det(J J^T))`` from the Jacobian."""
    j = jacobian(lengths, angles)
    return safe_sqrt(jnp.linalg.det(j @ jnp.swapaxes(j, -1, -2)))


def manipulability_closed_form(l1: jax.Array, l2: jax.Array, theta2: jax.Array) -> jax.Array:
    """Closed form of eq. (3): ``L1 L2 |sin theta2|``."""
    return l1 * l2 * jnp.abs(jnp.sin(theta2))


def inverse_kinematics(lengths: jax.Array, points: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Closed-form elbow-up IK.

    Args:
      lengths: ``(..., 2)`` link lengths, both > 0.
      points: ``(..., 2)`` targets.

    Returns:
      ``(angles, reachable)``: ``angles`` of shape ``(..., 2)`` and a boolean ``reachable`` of shape
      ``(...)``, true when ``|L1 - L2| <= |p| <= L1 + L2`` (with :func:`reach_tolerance`). Where a
      target is unreachable the angles are those of the nearest boundary configuration (fully
      stretched or folded, pointing at the target); check ``reachable`` before using them.
    """
    l1, l2 = lengths[..., 0], lengths[..., 1]
    x, y = points[..., 0], points[..., 1]
    r2 = x * x + y * y
    rmax2 = (l1 + l2) ** 2
    rmin2 = (l1 - l2) ** 2
    tol_in, tol_out = reach_tolerance(l1, l2, jnp.result_type(r2))
    reachable = (r2 - rmin2 >= -tol_in) & (rmax2 - r2 >= -tol_out)
    # cos(theta2) from the law of cosines; sin from the factored form, which stays accurate at the
    # band edges: 1 - c^2 = (rmax^2 - r^2)(r^2 - rmin^2) / (2 L1 L2)^2.
    den = 2 * l1 * l2
    c = jnp.clip((r2 - l1 * l1 - l2 * l2) / den, -1.0, 1.0)
    s = safe_sqrt((rmax2 - r2) * (r2 - rmin2)) / den
    theta2 = -jnp.arctan2(s, c)  # elbow-up branch, theta2 in [-pi, 0]
    theta1 = jnp.arctan2(y, x) - jnp.arctan2(l2 * jnp.sin(theta2), l1 + l2 * jnp.cos(theta2))
    theta1 = jnp.mod(theta1 + jnp.pi, 2 * jnp.pi) - jnp.pi
    return jnp.stack([theta1, theta2], axis=-1), reachable
