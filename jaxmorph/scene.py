"""Keep-out shapes of a work cell and the signed distances of arm links to them.

A :class:`Scene` holds obstacles: :class:`Disc` (a post), :class:`Polygon` (convex: a box, a shelf,
a fixture) and :class:`HalfPlane` (a floor, a wall), and a ``clearance`` in metres. Links are
capsules: the segment between two joints, widened by a radius. A posture collides when a link's
capsule comes closer than the clearance to an obstacle, that is when the signed distance from the
link's segment to the obstacle is below ``radius + clearance``.

Signed distances (metres, :func:`segment_distance`) are exact: positive is the gap between a
segment and a shape, negative the depth of their overlap (for a polygon, the smallest translation
that separates them, by the separating axes of its edges and the segment). They are continuous,
and their gradients are finite everywhere (square roots behind safe ``where``\\ s), so the smooth
collision penalty of :mod:`jaxmorph.cell`, ``sigmoid((d - radius - clearance) / T)``, has useful
gradients and tends to the exact 0/1 test as ``T -> 0``.

All functions broadcast over leading dimensions and work under ``jit``, ``vmap`` and ``grad``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph import _struct as struct
from jaxmorph.kinematics import safe_sqrt

__all__ = [
    "Disc", "Polygon", "HalfPlane", "Scene", "point_segment_distance", "segment_segment_distance",
    "segment_distance",
]


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _dot(u, v):
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def point_segment_distance(p, a, b) -> jax.Array:
    """Distance from points ``p`` to segments ``[a, b]`` (all ``(..., 2)``); a zero-length segment
    is its point."""
    ab, ap = b - a, p - a
    len2 = _dot(ab, ab)
    t = jnp.clip(_dot(ap, ab) / jnp.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return safe_sqrt(_dot(d, d))


def _segments_cross(a, b, c, d):
    """Whether segments ``[a, b]`` and ``[c, d]`` share a point (touching counts)."""
    d1, d2 = _cross(b - a, c - a), _cross(b - a, d - a)
    d3, d4 = _cross(d - c, a - c), _cross(d - c, b - c)
    proper = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    # collinear segments cross only when they overlap; the point distances below see that as 0
    collinear = (d1 == 0) & (d2 == 0)
    return proper & ~collinear


def segment_segment_distance(a, b, c, d) -> jax.Array:
    """Distance between segments ``[a, b]`` and ``[c, d]``: 0 where they cross, else the least of
    the four endpoint-to-segment distances."""
    ends = jnp.minimum(
        jnp.minimum(point_segment_distance(a, c, d), point_segment_distance(b, c, d)),
        jnp.minimum(point_segment_distance(c, a, b), point_segment_distance(d, a, b)),
    )
    return jnp.where(_segments_cross(a, b, c, d), 0.0, ends)


def _point(name: str, value: Any):
    if _checks.is_concrete(value):
        arr = _checks.as_float_array(name, value)
        if arr.shape != (2,):
            raise ValueError(f"{name} must be a point (x, y), got shape {arr.shape} ({value!r})")
        _checks.check_finite(name, arr)
        return arr
    return value


@struct.dataclass(eq=False)
class Disc:
    """A disc of ``radius`` metres about ``center`` (a post, seen from above)."""

    center: Any
    radius: Any

    def __post_init__(self):
        object.__setattr__(self, "center", _point("center", self.center))
        if _checks.is_concrete(self.radius):
            _checks.check_positive_finite("radius", self.radius)

    def distance(self, a, b) -> jax.Array:
        return point_segment_distance(jnp.asarray(self.center), a, b) - self.radius


@struct.dataclass(eq=False)
class HalfPlane:
    """The half-plane behind a line: the line through ``point`` with unit ``normal`` pointing into
    the free side; the obstacle is ``{p: normal . (p - point) < 0}``. A floor at height ``h`` is
    ``HalfPlane((0, h), (0, 1))``."""

    point: Any
    normal: Any

    def __post_init__(self):
        object.__setattr__(self, "point", _point("point", self.point))
        n = _point("normal", self.normal)
        if isinstance(n, np.ndarray):
            norm = float(np.hypot(*n))
            if norm == 0:
                raise ValueError(f"normal must be a non-zero vector, got {self.normal!r}")
            n = n / norm
        object.__setattr__(self, "normal", n)

    def distance(self, a, b) -> jax.Array:
        p0, n = jnp.asarray(self.point), jnp.asarray(self.normal)
        return jnp.minimum(_dot(a - p0, n), _dot(b - p0, n))


@struct.dataclass(eq=False)
class Polygon:
    """A convex polygon with ``vertices`` ``(k, 2)``, k >= 3, in either winding (stored
    counter-clockwise). A non-convex or degenerate polygon is refused: split it into convex parts."""

    vertices: Any

    def __post_init__(self):
        v = self.vertices
        if _checks.is_concrete(v):
            v = _checks.as_float_array("vertices", v)
            if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
                raise ValueError(f"vertices must have shape (k, 2) with k >= 3, got shape {v.shape}")
            _checks.check_finite("vertices", v)
            e = np.roll(v, -1, axis=0) - v
            turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
            if np.all(turn < 0):
                v = v[::-1].copy()
            elif not np.all(turn > 0):
                raise ValueError(
                    "vertices must be a convex polygon with no repeated or collinear corners (split a "
                    f"non-convex shape into convex parts), got {v.tolist()}"
                )
        object.__setattr__(self, "vertices", v)

    def distance(self, a, b) -> jax.Array:
        v = jnp.asarray(self.vertices)
        w = jnp.roll(v, -1, axis=0)
        edge = w - v
        normal = jnp.stack([edge[:, 1], -edge[:, 0]], -1)  # outward for counter-clockwise corners
        normal = normal / jnp.linalg.norm(normal, axis=-1, keepdims=True)
        a_, b_ = a[..., None, :], b[..., None, :]
        # separation along each edge normal: > 0 for some edge iff the segment lies outside it
        h = jnp.sum(normal * v, -1)
        gap_edges = jnp.minimum(_dot(a_, normal), _dot(b_, normal)) - h
        # ... and along the segment's own normal (both sides)
        ab = b - a
        m = jnp.stack([-ab[..., 1], ab[..., 0]], -1)
        mlen = safe_sqrt(_dot(m, m))
        m = m / jnp.where(mlen > 0, mlen, 1.0)[..., None]
        proj = _dot(v, m[..., None, :]) - _dot(a, m)[..., None]  # corners relative to the line
        gap_seg = jnp.where(mlen > 0, jnp.maximum(jnp.min(proj, -1), -jnp.max(proj, -1)), -jnp.inf)
        sat = jnp.maximum(jnp.max(gap_edges, -1), gap_seg)  # <= 0 exactly when they overlap
        inside = jnp.all(_dot(a_, normal) - h <= 0, -1)
        crossed = jnp.any(_segments_cross(a_, b_, v, w), -1) | inside
        gap = jnp.min(segment_segment_distance(a_, b_, v, w), -1)
        return jnp.where(crossed, jnp.minimum(sat, 0.0), gap)


_SHAPES = (Disc, Polygon, HalfPlane)


@struct.dataclass(eq=False)
class Scene:
    """Obstacles (a tuple of :class:`Disc`, :class:`Polygon`, :class:`HalfPlane`) and the
    ``clearance`` (metres, >= 0) every link capsule must keep from them and, for arms of three or
    more links, non-adjacent links from each other."""

    obstacles: tuple = ()
    clearance: Any = 0.0

    def __post_init__(self):
        obs = self.obstacles
        if isinstance(obs, _SHAPES):
            obs = (obs,)
        if not isinstance(obs, (tuple, list)):
            raise TypeError(f"obstacles must be a tuple of Disc, Polygon or HalfPlane, got {obs!r}")
        for i, o in enumerate(obs):
            if not isinstance(o, _SHAPES):
                raise TypeError(f"obstacles[{i}] must be a Disc, Polygon or HalfPlane, got {o!r}")
        if _checks.is_concrete(self.clearance):
            _checks.check_nonnegative_finite("clearance", self.clearance)
        object.__setattr__(self, "obstacles", tuple(obs))

    def distances(self, a, b) -> jax.Array:
        """Signed distances ``(..., k)`` of segments ``[a, b]`` to the ``k`` obstacles."""
        if not self.obstacles:
            return jnp.zeros(jnp.broadcast_shapes(a.shape, b.shape)[:-1] + (0,), jnp.result_type(a, b))
        return jnp.stack([o.distance(a, b) for o in self.obstacles], -1)


def segment_distance(obstacle, a, b) -> jax.Array:
    """Signed distance from segments ``[a, b]`` ``(..., 2)`` to one obstacle."""
    if not isinstance(obstacle, _SHAPES):
        raise TypeError(f"obstacle must be a Disc, Polygon or HalfPlane, got {obstacle!r}")
    return obstacle.distance(jnp.asarray(a), jnp.asarray(b))
