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


def _ps_sq(px, py, ax, ay, bx, by, inv_len2=None):
    """Squared distance from point ``(px, py)`` to segment ``[(ax, ay), (bx, by)]``, by components
    (XLA's CPU backend fuses this form well; the stacked ``(..., 2)`` form of several of them it
    does not). ``inv_len2``: ``1 / |b - a|^2`` (0 for a point) if already known."""
    abx, aby, apx, apy = bx - ax, by - ay, px - ax, py - ay
    if inv_len2 is None:
        inv_len2 = _inv_len2(abx, aby)
    t = jnp.clip((apx * abx + apy * aby) * inv_len2, 0.0, 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    return dx * dx + dy * dy


def _inv_len2(dx, dy):
    len2 = dx * dx + dy * dy
    return jnp.where(len2 > 0, 1.0 / jnp.where(len2 > 0, len2, 1.0), 0.0)


def _point_segment_sq(p, a, b):
    return _ps_sq(p[..., 0], p[..., 1], a[..., 0], a[..., 1], b[..., 0], b[..., 1])


def point_segment_distance(p, a, b) -> jax.Array:
    """Distance from points ``p`` to segments ``[a, b]`` (all ``(..., 2)``); a zero-length segment
    is its point."""
    return safe_sqrt(_point_segment_sq(p, a, b))


def _segments_cross(a, b, c, d):
    """Whether segments ``[a, b]`` and ``[c, d]`` share a point (touching counts)."""
    d1, d2 = _cross(b - a, c - a), _cross(b - a, d - a)
    d3, d4 = _cross(d - c, a - c), _cross(d - c, b - c)
    proper = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    # collinear segments cross only when they overlap; the point distances below see that as 0
    collinear = (d1 == 0) & (d2 == 0)
    return proper & ~collinear


def _segment_segment_sq(a, b, c, d):
    """Squared distance between segments ``[a, b]`` and ``[c, d]`` when they do not cross: the
    least of the four endpoint-to-segment distances."""
    (ax, ay), (bx, by), (cx, cy), (dx, dy) = ((p[..., 0], p[..., 1]) for p in (a, b, c, d))
    inv_ab, inv_cd = _inv_len2(bx - ax, by - ay), _inv_len2(dx - cx, dy - cy)
    return jnp.minimum(
        jnp.minimum(_ps_sq(ax, ay, cx, cy, dx, dy, inv_cd), _ps_sq(bx, by, cx, cy, dx, dy, inv_cd)),
        jnp.minimum(_ps_sq(cx, cy, ax, ay, bx, by, inv_ab), _ps_sq(dx, dy, ax, ay, bx, by, inv_ab)),
    )


def segment_segment_distance(a, b, c, d) -> jax.Array:
    """Distance between segments ``[a, b]`` and ``[c, d]``: 0 where they cross, else the least of
    the four endpoint-to-segment distances."""
    return jnp.where(_segments_cross(a, b, c, d), 0.0, safe_sqrt(_segment_segment_sq(a, b, c, d)))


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
        ex, ey = w[:, 0] - v[:, 0], w[:, 1] - v[:, 1]
        elen = jnp.sqrt(ex * ex + ey * ey)
        nx, ny = ey / elen, -ex / elen  # outward unit normals for counter-clockwise corners
        h = nx * v[:, 0] + ny * v[:, 1]
        ax, ay, bx, by = (x[..., None] for x in (a[..., 0], a[..., 1], b[..., 0], b[..., 1]))
        # separation along each edge normal: > 0 for some edge iff the segment lies outside it
        da, db = ax * nx + ay * ny - h, bx * nx + by * ny - h
        gap_edges = jnp.max(jnp.minimum(da, db), -1)
        # ... and along the segment's own normal (both sides)
        mx, my = ay - by, bx - ax
        mlen = safe_sqrt(mx * mx + my * my)
        inv = 1.0 / jnp.where(mlen > 0, mlen, 1.0)
        proj = ((v[:, 0] - ax) * mx + (v[:, 1] - ay) * my) * inv  # corners relative to the line
        gap_seg = jnp.where(mlen[..., 0] > 0, jnp.maximum(jnp.min(proj, -1), -jnp.max(proj, -1)), -jnp.inf)
        sat = jnp.maximum(gap_edges, gap_seg)  # <= 0 exactly when they overlap
        inside = jnp.all(da <= 0, -1)
        crossed = jnp.any(_segments_cross(a[..., None, :], b[..., None, :], v, w), -1) | inside
        gap = safe_sqrt(jnp.min(_segment_segment_sq(a[..., None, :], b[..., None, :], v, w), -1))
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
