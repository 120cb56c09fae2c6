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

__all__ = ["Disc", "Polygon", "HalfPlane", "Scene", "segment_distance"]


def _ps_sq(px, py, ax, ay, bx, by, inv_len2=None):
    """Squared distance from point ``(px, py)`` to segment ``[(ax, ay), (bx, by)]``.

    Everything here works on separate x and y arrays of any (broadcasting) shape: XLA's CPU backend
    vectorises that form well, and ``(..., 2)`` arrays, or small trailing axes of edges or links,
    poorly (several times slower). ``inv_len2``: ``1 / |b - a|^2`` (0 for a point) if known."""
    abx, aby, apx, apy = bx - ax, by - ay, px - ax, py - ay
    if inv_len2 is None:
        inv_len2 = _inv_len2(abx, aby)
    t = jnp.clip((apx * abx + apy * aby) * inv_len2, 0.0, 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    return dx * dx + dy * dy


def _inv_len2(dx, dy):
    len2 = dx * dx + dy * dy
    return jnp.where(len2 > 0, 1.0 / jnp.where(len2 > 0, len2, 1.0), 0.0)


def _cross3(ox, oy, px, py, qx, qy):
    """``(p - o) x (q - o)``."""
    return (px - ox) * (qy - oy) - (py - oy) * (qx - ox)


def _crossing(ax, ay, bx, by, cx, cy, dx, dy):
    """Whether segments ``[a, b]`` and ``[c, d]`` share a point, collinear ones aside (for those
    the endpoint distances below are 0 exactly when they overlap)."""
    d1, d2 = _cross3(ax, ay, bx, by, cx, cy), _cross3(ax, ay, bx, by, dx, dy)
    d3, d4 = _cross3(cx, cy, dx, dy, ax, ay), _cross3(cx, cy, dx, dy, bx, by)
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0))


def _seg_seg_sq(ax, ay, bx, by, cx, cy, dx, dy, inv_ab=None, inv_cd=None):
    """Squared distance between segments that do not cross: the least endpoint-to-segment one."""
    inv_ab = _inv_len2(bx - ax, by - ay) if inv_ab is None else inv_ab
    inv_cd = _inv_len2(dx - cx, dy - cy) if inv_cd is None else inv_cd
    return jnp.minimum(
        jnp.minimum(_ps_sq(ax, ay, cx, cy, dx, dy, inv_cd), _ps_sq(bx, by, cx, cy, dx, dy, inv_cd)),
        jnp.minimum(_ps_sq(cx, cy, ax, ay, bx, by, inv_ab), _ps_sq(dx, dy, ax, ay, bx, by, inv_ab)),
    )


def _xy(p):
    p = jnp.asarray(p)
    return p[..., 0], p[..., 1]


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

    def distance_xy(self, ax, ay, bx, by, inv_len2=None) -> jax.Array:
        c = jnp.asarray(self.center)
        return safe_sqrt(_ps_sq(c[0], c[1], ax, ay, bx, by, inv_len2)) - self.radius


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

    def distance_xy(self, ax, ay, bx, by, inv_len2=None) -> jax.Array:
        p0, n = jnp.asarray(self.point), jnp.asarray(self.normal)
        return jnp.minimum((ax - p0[0]) * n[0] + (ay - p0[1]) * n[1], (bx - p0[0]) * n[0] + (by - p0[1]) * n[1])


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

    def distance_xy(self, ax, ay, bx, by, inv_len2=None) -> jax.Array:
        v = jnp.asarray(self.vertices)
        w = jnp.roll(v, -1, axis=0)
        inv_ab = _inv_len2(bx - ax, by - ay) if inv_len2 is None else inv_len2
        mx, my = ay - by, bx - ax  # the segment's normal
        mlen = safe_sqrt(mx * mx + my * my)
        inv_m = 1.0 / jnp.where(mlen > 0, mlen, 1.0)
        shape = jnp.broadcast_shapes(*(jnp.shape(x) for x in (ax, ay, bx, by)))
        dtype = jnp.result_type(ax, ay, bx, by, v)

        def edge(carry, corners):  # one edge of elementwise work on the segments' arrays
            gap_edges, lo, hi, inside, crossed, sq = carry
            vx, vy, wx, wy = corners
            ex, ey = wx - vx, wy - vy
            elen = jnp.sqrt(ex * ex + ey * ey)
            nx, ny = ey / elen, -ex / elen  # outward unit normal (counter-clockwise corners)
            h = nx * vx + ny * vy
            da, db = ax * nx + ay * ny - h, bx * nx + by * ny - h
            proj = ((vx - ax) * mx + (vy - ay) * my) * inv_m  # the corner's side of the segment's line
            return (
                jnp.maximum(gap_edges, jnp.minimum(da, db)),  # > 0: outside this edge
                jnp.minimum(lo, proj), jnp.maximum(hi, proj), inside & (da <= 0),
                crossed | _crossing(ax, ay, bx, by, vx, vy, wx, wy),
                jnp.minimum(sq, _seg_seg_sq(ax, ay, bx, by, vx, vy, wx, wy, inv_ab, 1.0 / (elen * elen))),
            ), None

        full = lambda x: jnp.full(shape, x, dtype)  # noqa: E731
        init = (full(-jnp.inf), full(jnp.inf), full(-jnp.inf), jnp.ones(shape, bool), jnp.zeros(shape, bool),
                full(jnp.inf))
        # a loop over the edges: one edge's program, not k copies (k copies compile slowly, and a
        # leading edge axis runs slowly)
        (gap_edges, lo, hi, inside, crossed, sq), _ = jax.lax.scan(edge, init, (v[:, 0], v[:, 1], w[:, 0], w[:, 1]))
        # separating axes: the edge normals and the segment's normal; <= 0 exactly when they overlap
        gap_seg = jnp.where(mlen > 0, jnp.maximum(lo, -hi), -jnp.inf)
        sat = jnp.maximum(gap_edges, gap_seg)
        return jnp.where(crossed | inside, jnp.minimum(sat, 0.0), safe_sqrt(sq))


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
        """Signed distances ``(..., k)`` of segments ``[a, b]`` ``(..., 2)`` to the ``k`` obstacles."""
        xy = (*_xy(a), *_xy(b))
        if not self.obstacles:
            return jnp.zeros(jnp.broadcast_shapes(*(jnp.shape(x) for x in xy)) + (0,), jnp.result_type(*xy))
        return jnp.stack(self.distances_xy(*xy), -1)

    def distances_xy(self, ax, ay, bx, by) -> list:
        """The same by components: one array per obstacle, of the broadcast shape of the inputs."""
        inv = _inv_len2(bx - ax, by - ay)
        return [o.distance_xy(ax, ay, bx, by, inv) for o in self.obstacles]


def segment_distance(obstacle, a, b) -> jax.Array:
    """Signed distance from segments ``[a, b]`` ``(..., 2)`` to one obstacle."""
    if not isinstance(obstacle, _SHAPES):
        raise TypeError(f"obstacle must be a Disc, Polygon or HalfPlane, got {obstacle!r}")
    return obstacle.distance_xy(*_xy(a), *_xy(b))
