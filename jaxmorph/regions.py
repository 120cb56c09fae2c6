"""Region tasks, polylines: tasks scored over an area or along an arbitrary path.

A *region* task asks the tip to reach every point of an area; its reward is the mean over the area
(the reward's means over samples are area means, as the global conditioning index is a workspace
mean). Four shapes, each with an optional ``center`` offset:

* :class:`DiscRegion` ``(radius)``, :class:`AnnulusRegion` ``(inner, outer)``,
  :class:`RectangleRegion` ``(width, height)`` (axis-aligned);
* :class:`PolygonRegion` ``(vertices)``: any simple polygon, convex or not (its corners are
  ``vertices + center``).

Each samples exactly ``n`` points on a deterministic set, chosen by ``sampling``:

* ``"grid"`` (default): an *equal-area stratified grid*. The region is cut into ``n`` cells of
  equal area and each cell contributes its centre. The cells are rows of a unit square (row ``i``
  holds ``k_i`` cells and is ``k_i / n`` high, so every cell has area ``1 / n``; the counts
  ``k_i`` depend on ``n`` only) mapped onto the region by an area-preserving map: affine for a
  rectangle (``round(sqrt(n))`` rows of equal counts: the regular grid when ``n`` is a square),
  polar ``r = sqrt(u (R^2 - r0^2) + r0^2), theta = 2 pi v`` for a disc (rings of about equal
  width, ``~ pi (2i + 1)`` cells in ring ``i``) and an annulus (``round(sqrt(n / pi))`` rings of
  equal counts). For a polygon the rows are horizontal strips of area ``k_i A / n`` (the polygon's
  area CDF in ``y`` inverted exactly, it being piecewise quadratic) and a row's points are the
  centres of ``k_i`` equal pieces of the strip's middle chord (the horizontal line that halves
  its area; the chord is a union of intervals for a non-convex polygon).
* ``"halton"``: the 2-D Halton sequence (bases 2 and 3, indices ``1 .. n``) mapped by the same
  area-preserving maps; for a polygon, the Halton sequence on its bounding box, keeping the
  first ``n`` points inside (deterministic rejection).

Every sample lies inside the region. ``band()`` is the exact radial extent of the region about the
origin (``min |p|`` is 0 when the origin is inside) and ``mean_sq_radius()`` the exact area mean
of ``|p|^2`` (closed forms; the polygon's second moment of area).

:class:`Polyline` ``(vertices, closed=False)`` is a path through its vertices, resampled at equal
arc-length steps: open, ``n`` points from the first vertex to the last, both included (step
``L / (n - 1)``); closed, ``n`` points at arc lengths ``k P / n`` from the first vertex (as
:class:`~jaxmorph.tasks.Rectangle`). ``band()`` is its exact radial extent and
``mean_sq_radius()`` the exact arc-length mean of ``|p|^2``.

:class:`Spline` ``(control_points, closed=False)`` is the uniform Catmull-Rom spline through its
control points (C1), resampled by arc length like a polyline, with analytic tangents.

All are pytrees: their sizes, vertices and centre are leaves (``sampling`` and ``closed`` are
static), and everything here is jit-able, so :class:`~jaxmorph.cell.ArmSpace` problems shift
them to a moving base with ``task.replace(center=...)``.
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph import _struct as struct
from jaxmorph.kinematics import max_at, min_at
from jaxmorph.tasks import DEFAULT_N_POINTS, Task, _check_center, _check_n, _leaf, _set

__all__ = ["DiscRegion", "AnnulusRegion", "RectangleRegion", "PolygonRegion", "Polyline", "Spline", "SAMPLINGS"]

#: Accepted values of a region's ``sampling``.
SAMPLINGS = ("grid", "halton")


# ------------------------------------------------------------------------------------------------
# Deterministic point sets in the unit square.
# ------------------------------------------------------------------------------------------------


def _radical_inverse(i, base: int, xnp=np):
    """Van der Corput radical inverse of non-negative integers ``i`` (< 2^31) in ``base``."""
    digits = int(np.ceil(31 * np.log(2) / np.log(base)))
    dtype = np.float64 if xnp is np else jnp.result_type(float)
    power = base ** np.arange(digits)
    d = (i[..., None] // xnp.asarray(power, i.dtype)) % base
    return xnp.sum(d.astype(dtype) * xnp.asarray(1.0 / (base * power), dtype), -1)


def _halton(i, xnp=np):
    """The 2-D Halton points (bases 2, 3) of indices ``i``, shape ``i.shape + (2,)``."""
    return xnp.stack([_radical_inverse(i, 2, xnp), _radical_inverse(i, 3, xnp)], -1)


def _rows(n: int, profile: np.ndarray) -> np.ndarray:
    """Counts of cells per row, ``>= 0`` and summing to ``n``, proportional to ``profile``
    (largest remainders; ties to the earlier row)."""
    share = n * profile / profile.sum()
    k = np.floor(share).astype(np.int64)
    extra = n - k.sum()
    k[np.argsort(-(share - k), kind="stable")[:extra]] += 1
    return k[k > 0]


def _strata(counts: np.ndarray) -> np.ndarray:
    """Centres of the equal-area cells of rows with ``counts`` cells: ``(n, 2)`` of ``(u, v)``,
    ``v`` the row coordinate (row ``i`` is ``counts[i] / n`` high) and ``u`` along the row."""
    n = int(counts.sum())
    top = np.cumsum(counts)
    row = np.repeat(np.arange(len(counts)), counts)
    j = np.arange(n) - (top - counts)[row]
    u = (j + 0.5) / counts[row]
    v = (top - 0.5 * counts)[row] / n
    return np.stack([u, v], -1)


def _rect_counts(n: int) -> np.ndarray:
    m = max(1, int(round(np.sqrt(n))))
    return _rows(n, np.ones(m))


def _unit_points(n: int, sampling: str, polar: str | None = None) -> np.ndarray:
    """``n`` points ``(u, v)`` of the unit square (float64): the equal-area grid (rows along
    ``v``; for ``polar``, ``"disc"`` or ``"annulus"``, the rows are rings: ``v`` is the area
    fraction, ``u`` the angle fraction) or the Halton points ``1 .. n``."""
    if sampling == "halton":
        return _halton(np.arange(1, n + 1))
    if polar == "disc":
        m = max(1, int(round(np.sqrt(n / np.pi))))
        return _strata(_rows(n, 2 * np.arange(m) + 1.0))
    if polar == "annulus":
        return _strata(_rows(n, np.ones(max(1, int(round(np.sqrt(n / np.pi)))))))
    return _strata(_rect_counts(n))


def _polar_points(uv, r0_sq, r_sq):
    """The area-preserving map of the unit square onto the annulus ``r0 <= r <= R``:
    ``r = sqrt(v (R^2 - r0^2) + r0^2)``, ``theta = 2 pi u``."""
    r = jnp.sqrt(uv[:, 1] * (r_sq[..., None] - r0_sq[..., None]) + r0_sq[..., None])
    t = 2 * jnp.pi * uv[:, 0]
    return jnp.stack([r * jnp.cos(t), r * jnp.sin(t)], -1)


# ------------------------------------------------------------------------------------------------
# Shared checks and geometry.
# ------------------------------------------------------------------------------------------------


def _center_norm(task):
    return jnp.zeros(()) if task.center is None else jnp.linalg.norm(jnp.asarray(task.center), axis=-1)


def _check_sampling(sampling):
    _checks.check_choice("sampling", sampling, SAMPLINGS)


def _check_vertices(vertices, minimum: int, what: str):
    """Validate a concrete ``(..., V, 2)`` vertex array; return it as float64 (or as given)."""
    if not _checks.is_concrete(vertices):
        return vertices
    arr = _checks.as_float_array("vertices", vertices)
    if arr.ndim < 2 or arr.shape[-1] != 2 or arr.shape[-2] < minimum:
        raise ValueError(f"vertices must have shape (..., V, 2) with V >= {minimum} ({what}), got shape {arr.shape}")
    _checks.check_finite("vertices", arr)
    return _leaf(arr)


def _segment_distance_sq(p, q):
    """Squared distance from the origin to the segments ``p -> q`` (arrays ``(..., 2)``)."""
    d = q - p
    dd = jnp.sum(d * d, -1)
    t = jnp.clip(-jnp.sum(p * d, -1) / jnp.where(dd > 0, dd, 1.0), 0.0, 1.0)
    c = p + t[..., None] * d
    return jnp.sum(c * c, -1)


def _absolute(task):
    """The vertices of a polygon or polyline task in the base frame: ``vertices + center``."""
    v = jnp.asarray(task.vertices)
    return v if task.center is None else v + jnp.asarray(task.center)[..., None, :]


def _vertex_batch_shape(task):
    shapes = [jnp.shape(task.vertices)[:-2]]
    if task.center is not None:
        shapes.append(jnp.shape(task.center)[:-1])
    return jnp.broadcast_shapes(*shapes)


def _vertex_post_init(task, minimum, what):
    _set(task, vertices=_check_vertices(task.vertices, minimum, what), center=_check_center(task.center))
    try:
        _vertex_batch_shape(task)
    except ValueError:
        raise ValueError(f"{type(task).__name__}: vertices (..., V, 2) and center (..., 2) must broadcast "
                         f"together, got shapes {jnp.shape(task.vertices)} and {jnp.shape(task.center)}") from None


def _segments_cross(a, b, c, d) -> bool:
    """Whether the closed segments ``ab`` and ``cd`` intersect (float64 orientation tests)."""
    def orient(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    def on(p, q, r):  # r on segment pq, given collinear
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if o1 != o2 and o3 != o4:
        return True
    return bool((o1 == 0 and on(a, b, c)) or (o2 == 0 and on(a, b, d)) or (o3 == 0 and on(c, d, a))
                or (o4 == 0 and on(c, d, b)))


def _check_simple(vertices: np.ndarray) -> None:
    """ValueError naming ``vertices`` unless each polygon of the batch is simple, with a positive area."""
    for poly in vertices.reshape((-1,) + vertices.shape[-2:]):
        v = len(poly)
        nxt = np.roll(poly, -1, axis=0)
        if np.any(np.all(poly == nxt, axis=-1)):
            raise ValueError(f"vertices: a polygon must not repeat a corner (a zero-length edge), got {poly.tolist()}")
        area = 0.5 * np.sum(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1])
        if not abs(area) > 0:
            raise ValueError(f"vertices: the polygon has zero area, got {poly.tolist()}")
        for i in range(v):
            for j in range(i + 1, v):
                if j == i + 1 or (i == 0 and j == v - 1):  # neighbours share a corner
                    continue
                if _segments_cross(poly[i], nxt[i], poly[j], nxt[j]):
                    raise ValueError(f"vertices: the polygon must be simple, but edges {i} and {j} intersect "
                                     f"(corners {poly.tolist()})")


# ------------------------------------------------------------------------------------------------
# Regions with closed forms.
# ------------------------------------------------------------------------------------------------


class _Region(Task):
    """A task scored over an area; subclasses define the map of unit-square points onto it."""

    kind_index: ClassVar[int] = 3  # no one-hot entry of its own in the context (as Points)
    _polar: ClassVar[str | None] = None

    def __post_init__(self):
        _check_sampling(self.sampling)
        super().__post_init__()

    def _map(self, uv):
        raise NotImplementedError

    def _centered_sample(self, n):
        dtype = jnp.result_type(float)
        return self._map(jnp.asarray(_unit_points(n, self.sampling, self._polar), dtype))


@struct.dataclass(eq=False)
class DiscRegion(_Region):
    """The disc of ``radius`` metres about ``center`` (default the origin)."""

    radius: Any
    center: Any = None
    sampling: str = struct.static("grid")
    _size_fields: ClassVar[tuple[str, ...]] = ("radius",)
    _polar: ClassVar[str] = "disc"

    def _map(self, uv):
        r = jnp.asarray(self.radius)
        return _polar_points(uv, jnp.zeros_like(r), r * r)

    def band(self):
        r, d = jnp.broadcast_arrays(jnp.asarray(self.radius), _center_norm(self))
        return jnp.maximum(d - r, 0.0), d + r

    def mean_sq_radius(self):
        return self._plus_center_sq(0.5 * jnp.asarray(self.radius) ** 2)


@struct.dataclass(eq=False)
class AnnulusRegion(_Region):
    """The annulus ``inner <= |p - center| <= outer`` (metres)."""

    inner: Any
    outer: Any
    center: Any = None
    sampling: str = struct.static("grid")
    _size_fields: ClassVar[tuple[str, ...]] = ("inner", "outer")
    _polar: ClassVar[str] = "annulus"

    def __post_init__(self):
        super().__post_init__()
        if _checks.is_checkable(self.inner) and _checks.is_checkable(self.outer):
            if np.any(np.asarray(self.inner) >= np.asarray(self.outer)):
                raise ValueError(f"inner must be < outer, got inner={_checks._short(self.inner)}, "
                                 f"outer={_checks._short(self.outer)}")

    def _map(self, uv):
        return _polar_points(uv, jnp.asarray(self.inner) ** 2, jnp.asarray(self.outer) ** 2)

    def band(self):
        r0, r1, d = jnp.broadcast_arrays(jnp.asarray(self.inner), jnp.asarray(self.outer), _center_norm(self))
        return jnp.maximum(jnp.maximum(d - r1, r0 - d), 0.0), d + r1

    def mean_sq_radius(self):
        return self._plus_center_sq(0.5 * (jnp.asarray(self.inner) ** 2 + jnp.asarray(self.outer) ** 2))


@struct.dataclass(eq=False)
class RectangleRegion(_Region):
    """The axis-aligned rectangle ``width`` (along x) by ``height`` (along y), centred at ``center``."""

    width: Any
    height: Any
    center: Any = None
    sampling: str = struct.static("grid")
    _size_fields: ClassVar[tuple[str, ...]] = ("width", "height")

    def _map(self, uv):
        w = jnp.asarray(self.width)[..., None]
        h = jnp.asarray(self.height)[..., None]
        x, y = jnp.broadcast_arrays((uv[:, 0] - 0.5) * w, (uv[:, 1] - 0.5) * h)
        return jnp.stack([x, y], -1)

    def band(self):
        w, h = jnp.asarray(self.width) / 2, jnp.asarray(self.height) / 2
        c = jnp.zeros(2) if self.center is None else jnp.asarray(self.center)
        qx, qy = jnp.abs(c[..., 0]), jnp.abs(c[..., 1])
        lo = jnp.sqrt(jnp.maximum(qx - w, 0.0) ** 2 + jnp.maximum(qy - h, 0.0) ** 2)
        return jnp.broadcast_arrays(lo, jnp.sqrt((qx + w) ** 2 + (qy + h) ** 2))

    def mean_sq_radius(self):
        return self._plus_center_sq((jnp.asarray(self.width) ** 2 + jnp.asarray(self.height) ** 2) / 12)


# ------------------------------------------------------------------------------------------------
# Polygons.
# ------------------------------------------------------------------------------------------------


def _edges(v):
    x, y = v[:, 0], v[:, 1]
    return x, y, jnp.roll(x, -1), jnp.roll(y, -1)


def _inside(p, v):
    """Even-odd point-in-polygon test of points ``p`` ``(m, 2)`` against one polygon ``(V, 2)``."""
    x, y, x2, y2 = _edges(v)
    px, py = p[:, :1], p[:, 1:]
    up = (y > py) != (y2 > py)
    dy = jnp.where(y2 != y, y2 - y, 1.0)
    xc = x + (py - y) * (x2 - x) / dy
    return jnp.sum(up & (px < xc), -1) % 2 == 1


def _polygon_grid(v, n: int):
    """The equal-area strip grid of one polygon ``(V, 2)`` (see the module doc)."""
    counts = _rect_counts(n)
    x, y, x2, y2 = _edges(v)
    dy = y2 - y
    slope = (x2 - x) / jnp.where(dy != 0, dy, 1.0)
    cross_area = x * y2 - x2 * y
    orient = jnp.sign(jnp.sum(cross_area))

    def crossing(yq):  # edges crossed by the horizontal lines yq (..., 1): half-open in y
        return (jnp.minimum(y, y2) <= yq) & (yq < jnp.maximum(y, y2))

    # chord length L(y) = sum over crossed edges of +-x_e(y): linear between sorted vertex heights
    ys = jnp.sort(y)
    lo, hi = ys[:-1], ys[1:]
    on = crossing(0.5 * (lo + hi)[:, None])
    sign = jnp.sign(dy) * orient

    def chord(yq):
        return jnp.sum(jnp.where(on, sign * (x + (yq[:, None] - y) * slope), 0.0), -1)

    l0, l1 = chord(lo), chord(hi)
    cum = jnp.concatenate([jnp.zeros(1, l0.dtype), jnp.cumsum((hi - lo) * 0.5 * (l0 + l1))])
    top = np.cumsum(counts)
    target = cum[-1] * jnp.asarray((top - 0.5 * counts) / n, cum.dtype)  # each strip's middle area
    k = jnp.clip(jnp.searchsorted(cum, target, side="right") - 1, 0, len(lo) - 1)
    r, d, a0, a1 = target - cum[k], hi[k] - lo[k], l0[k], l1[k]
    # a0 t + (a1 - a0) t^2 / (2 d) = r, in the form without cancellation
    disc = jnp.maximum(a0 * a0 + 2 * r * (a1 - a0) / jnp.where(d > 0, d, 1.0), 0.0)
    denom = a0 + jnp.sqrt(disc)
    t = jnp.clip(2 * r / jnp.where(denom > 0, denom, 1.0), 0.0, d)
    y_row = lo[k] + t
    # the chord at each row's height: sorted crossings, paired (in, out)
    xs = jnp.sort(jnp.where(crossing(y_row[:, None]), x + (y_row[:, None] - y) * slope, jnp.inf), -1)
    pairs = len(x) // 2
    left, right = xs[:, 0:2 * pairs:2], xs[:, 1:2 * pairs:2]
    ok = jnp.isfinite(right)
    left = jnp.where(ok, left, 0.0)
    length = jnp.where(ok, right - left, 0.0)
    ends = jnp.cumsum(length, -1)
    row = np.repeat(np.arange(len(counts)), counts)
    j = np.arange(n) - (top - counts)[row]
    s = jnp.asarray((j + 0.5) / counts[row], ends.dtype) * ends[row, -1]
    q = jnp.minimum(jnp.sum(ends[row] <= s[:, None], -1), pairs - 1)
    px = left[row, q] + s - (ends[row, q] - length[row, q])
    return jnp.stack([px, y_row[row]], -1)


def _polygon_halton(v, n: int):
    """The first ``n`` Halton points (indices from 1) of the bounding box inside one polygon."""
    lo, hi = jnp.min(v, 0), jnp.max(v, 0)
    chunk = max(1024, 4 * n)
    fixed = jax.lax.stop_gradient((v, lo, hi))

    def body(state):
        start, count, idx = state
        i = start + jnp.arange(chunk, dtype=jnp.int32)
        fv, flo, fhi = fixed
        ins = _inside(flo + (fhi - flo) * _halton(i, jnp), fv)
        pos = count + jnp.cumsum(ins, dtype=jnp.int32) - 1
        idx = idx.at[jnp.where(ins & (pos < n), pos, n)].set(i, mode="drop")
        return start + chunk, count + jnp.sum(ins, dtype=jnp.int32), idx

    def more(state):  # a simple polygon has a positive area: the loop ends
        return (state[1] < n) & (state[0] < 2**31 - 2 * chunk)

    init = (jnp.int32(1), jnp.int32(0), jnp.ones(n, jnp.int32))
    idx = jax.lax.while_loop(more, body, init)[2]
    return lo + (hi - lo) * _halton(idx, jnp)


def _polygon_moments(v):
    """Area and the polar second moment ``int |p|^2 dA`` of polygons ``(..., V, 2)`` (signed alike)."""
    x, y = v[..., 0], v[..., 1]
    x2, y2 = jnp.roll(x, -1, -1), jnp.roll(y, -1, -1)
    c = x * y2 - x2 * y
    area = 0.5 * jnp.sum(c, -1)
    second = jnp.sum(c * (x * x + x * x2 + x2 * x2 + y * y + y * y2 + y2 * y2), -1) / 12
    return area, second


@struct.dataclass(eq=False)
class PolygonRegion(Task):
    """The simple polygon (convex or not) with corners ``vertices + center``: ``vertices`` of shape
    ``(..., V, 2)``, ``V >= 3``, in either orientation, without repeating the first corner."""

    vertices: Any
    center: Any = None
    sampling: str = struct.static("grid")
    kind_index: ClassVar[int] = 3

    def __post_init__(self):
        _check_sampling(self.sampling)
        _vertex_post_init(self, 3, "a polygon's corners")
        if _checks.is_concrete(self.vertices):
            _check_simple(np.asarray(self.vertices))

    @property
    def batch_shape(self):
        return _vertex_batch_shape(self)

    def sample(self, n=DEFAULT_N_POINTS):
        n = _check_n(n)
        one = _polygon_grid if self.sampling == "grid" else _polygon_halton
        v = _absolute(self)
        return jnp.vectorize(lambda w: one(w, n), signature="(v,d)->(n,d)")(v)

    def band(self):
        v = _absolute(self)
        d2 = _segment_distance_sq(v, jnp.roll(v, -1, -2))
        inside = jnp.vectorize(lambda w: _inside(jnp.zeros((1, 2), w.dtype), w)[0], signature="(v,d)->()")(v)
        lo = jnp.where(inside, 0.0, jnp.sqrt(min_at(d2)))
        return lo, jnp.sqrt(max_at(jnp.sum(v * v, -1)))

    def mean_sq_radius(self):
        area, second = _polygon_moments(_absolute(self))
        return second / area

    def area(self):
        """The polygon's area (square metres)."""
        return jnp.abs(_polygon_moments(_absolute(self))[0])

    def params(self):
        return jnp.stack(self.band(), -1)


# ------------------------------------------------------------------------------------------------
# Polylines.
# ------------------------------------------------------------------------------------------------


@struct.dataclass(eq=False)
class Polyline(Task):
    """A path through ``vertices + center`` (``vertices`` of shape ``(..., V, 2)``, ``V >= 2``),
    back to the first vertex when ``closed``; sampled at equal arc-length steps (module doc)."""

    vertices: Any
    closed: bool = struct.static(False)
    center: Any = None
    kind_index: ClassVar[int] = 3

    def __post_init__(self):
        if not isinstance(self.closed, (bool, np.bool_)):
            raise TypeError(f"closed must be True or False, got {self.closed!r}")
        _vertex_post_init(self, 2, "a path's vertices")
        if _checks.is_concrete(self.vertices):
            v = np.asarray(self.vertices)
            seg = np.linalg.norm(np.diff(self._ring(v), axis=-2), axis=-1)
            if np.any(seg == 0):
                raise ValueError("vertices: consecutive vertices must differ (a zero-length segment"
                                 + (", or the last vertex repeating the first of a closed path" if self.closed else "")
                                 + f"), got {v.tolist() if v.size <= 12 else 'shape ' + str(v.shape)}")

    def _ring(self, v):
        """The vertex chain, the first vertex appended when closed."""
        xnp = np if isinstance(v, np.ndarray) else jnp
        return xnp.concatenate([v, v[..., :1, :]], -2) if self.closed else v

    @property
    def batch_shape(self):
        return _vertex_batch_shape(self)

    def _segments(self):
        chain = self._ring(_absolute(self))
        return chain[..., :-1, :], chain[..., 1:, :]

    def sample(self, n=DEFAULT_N_POINTS):
        n = _check_n(n)
        if not self.closed and n < 2:
            raise ValueError(f"n_points must be >= 2 for an open Polyline (both ends are samples), got {n}")

        def one(p, q):
            i, t, _ = self._locate(p, q, n)
            pts = p[i] + t[:, None] * (q[i] - p[i])
            return pts if self.closed else pts.at[-1].set(q[-1])

        p, q = self._segments()
        return jnp.vectorize(one, signature="(s,d),(s,d)->(n,d)")(p, q)

    def _locate(self, p, q, n):
        """Each of the ``n`` samples' segment ``i``, its place ``t`` in [0, 1] along it, and the
        segments' lengths."""
        seg = jnp.linalg.norm(q - p, axis=-1)
        ends = jnp.cumsum(seg)
        total = ends[-1]
        k = jnp.arange(n, dtype=seg.dtype)
        s = k * total / n if self.closed else k * total / (n - 1)
        i = jnp.minimum(jnp.searchsorted(ends, s, side="right"), len(seg) - 1)
        return i, (s - (ends[i] - seg[i])) / seg[i], seg

    def tangents(self, n=DEFAULT_N_POINTS):
        """The direction of the segment each sample lies on (a vertex sample: the segment it
        starts; an open path's last sample: the last segment)."""
        n = _check_n(n)

        def one(p, q):
            i, _, seg = self._locate(p, q, n)
            return (q[i] - p[i]) / seg[i][:, None]

        p, q = self._segments()
        return jnp.vectorize(one, signature="(s,d),(s,d)->(n,d)")(p, q)

    def length(self):
        """The path's length (metres; the perimeter when closed)."""
        p, q = self._segments()
        return jnp.sum(jnp.linalg.norm(q - p, axis=-1), -1)

    def band(self):
        p, q = self._segments()
        v = _absolute(self)
        return jnp.sqrt(min_at(_segment_distance_sq(p, q))), jnp.sqrt(max_at(jnp.sum(v * v, -1)))

    def mean_sq_radius(self):
        p, q = self._segments()
        seg = jnp.linalg.norm(q - p, axis=-1)
        # along a segment, the mean of |p + t (q - p)|^2 over t in [0, 1] is (|p|^2 + p.q + |q|^2) / 3
        m = (jnp.sum(p * p, -1) + jnp.sum(p * q, -1) + jnp.sum(q * q, -1)) / 3
        return jnp.sum(seg * m, -1) / jnp.sum(seg, -1)

    def params(self):
        return jnp.stack(self.band(), -1)



# ------------------------------------------------------------------------------------------------
# Splines.
# ------------------------------------------------------------------------------------------------

# Gauss-Legendre nodes and weights on [0, 1] (8 points: exact for polynomials of degree 15)
_GL_X = 0.5 * (np.polynomial.legendre.leggauss(8)[0] + 1.0)
_GL_W = 0.5 * np.polynomial.legendre.leggauss(8)[1]
#: Sub-intervals per spline segment of the arc-length table.
_SPLINE_SUB = 16


def _catmull_rom_coeffs(p, closed):
    """The cubic coefficients ``(S, 4, 2)`` of the uniform Catmull-Rom segments through ``p``
    ``(V, 2)``: ``C(u) = c0 + c1 u + c2 u^2 + c3 u^3`` on segment ``i`` (from ``p_i`` to
    ``p_{i+1}``), ``u`` in [0, 1]."""
    if closed:
        ext = jnp.concatenate([p[-1:], p, p[:2]], 0)
    else:
        ext = jnp.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]], 0)
    p0, p1, p2, p3 = ext[:-3], ext[1:-2], ext[2:-1], ext[3:]
    return jnp.stack([p1, 0.5 * (p2 - p0), p0 - 2.5 * p1 + 2 * p2 - 0.5 * p3, 0.5 * (3 * (p1 - p2) + p3 - p0)], 1)


def _cr_eval(c, u):
    """Points and derivatives ``(..., 2)`` of segments' coefficients ``c`` ``(..., 4, 2)`` at ``u`` ``(...)``."""
    u = u[..., None]
    pos = c[..., 0, :] + u * (c[..., 1, :] + u * (c[..., 2, :] + u * c[..., 3, :]))
    vel = c[..., 1, :] + u * (2 * c[..., 2, :] + 3 * u * c[..., 3, :])
    return pos, vel


def _speed(c, u):
    v = _cr_eval(c, u)[1]
    return jnp.sqrt(jnp.sum(v * v, -1))


def _arc_table(c):
    """Cumulative arc length ``(S * K + 1,)`` at the sub-interval ends of every segment."""
    k = _SPLINE_SUB
    x, w = jnp.asarray(_GL_X, c.dtype), jnp.asarray(_GL_W, c.dtype)
    u = (jnp.arange(k, dtype=c.dtype)[:, None] + x[None, :]) / k  # (K, 8)
    sp = _speed(c[:, None, None], u[None])  # (S, K, 8)
    pieces = jnp.sum(sp * w, -1).reshape(-1) / k
    return jnp.concatenate([jnp.zeros((1,), c.dtype), jnp.cumsum(pieces)])


def _spline_locate(c, n, closed):
    """Each of the ``n`` equal-arc-length samples' segment and parameter ``u`` (Newton on the arc
    length from the table, 4 steps)."""
    k = _SPLINE_SUB
    table = _arc_table(c)
    total = table[-1]
    idx = jnp.arange(n, dtype=c.dtype)
    s = idx * total / n if closed else idx * total / (n - 1)
    j = jnp.clip(jnp.searchsorted(table, s, side="right", method="compare_all") - 1, 0, table.shape[0] - 2)
    seg, sub = j // k, j % k
    a = sub.astype(c.dtype) / k  # the sub-interval's start (in u)
    cs = c[seg]
    x, w = jnp.asarray(_GL_X, c.dtype), jnp.asarray(_GL_W, c.dtype)
    frac = (s - table[j]) / jnp.maximum(table[j + 1] - table[j], jnp.finfo(c.dtype).tiny)
    def newton(_, u):  # the arc length from the sub-interval's start to u, by Gauss-Legendre on [a, u]
        h = u - a
        partial = h * jnp.sum(_speed(cs[:, None], a[:, None] + h[:, None] * x) * w, -1)
        sp = _speed(cs, u)
        return jnp.clip(u - (table[j] + partial - s) / jnp.maximum(sp, jnp.finfo(c.dtype).tiny), a, a + 1.0 / k)

    return seg, jax.lax.fori_loop(0, 4, newton, a + frac / k)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _spline_sample(p, n, closed):
    """The ``n`` samples and unit tangents ``(..., n, 2)`` of splines through ``p`` ``(..., V, 2)``
    (compiled once per shape: eagerly, its many small operations would each compile)."""

    def one(p):
        c = _catmull_rom_coeffs(p, closed)
        seg, u = _spline_locate(c, n, closed)
        pts, v = _cr_eval(c[seg], u)
        if not closed:
            pts = pts.at[-1].set(p[-1]).at[0].set(p[0])
        norm = jnp.sqrt(jnp.sum(v * v, -1, keepdims=True))
        return pts, v / jnp.where(norm > 0, norm, 1.0)

    return jnp.vectorize(one, signature="(v,d)->(n,d),(n,d)")(p)


@functools.partial(jax.jit, static_argnums=1)
def _spline_extent(p, closed):
    """``(min |C|, max |C|, arc-length mean of |C|^2, length)`` ``(..., 4)`` of splines through ``p``."""

    def one(p):
        c = _catmull_rom_coeffs(p, closed)
        m = 64
        u = jnp.broadcast_to(jnp.arange(m + 1, dtype=p.dtype) / m, (c.shape[0], m + 1))
        cc = jnp.broadcast_to(c[:, None], (c.shape[0], m + 1) + c.shape[1:])

        def f(u):
            pos, vel = _cr_eval(cc, u)
            acc = 2 * cc[..., 2, :] + 6 * u[..., None] * cc[..., 3, :]
            return (jnp.sum(pos * pos, -1), 2 * jnp.sum(pos * vel, -1),
                    2 * (jnp.sum(vel * vel, -1) + jnp.sum(pos * acc, -1)))

        def refine(u, sign):  # Newton steps toward the local minima (sign 1) or maxima (-1) of |C|^2
            def body(_, u):
                _, g, h = f(u)
                h = sign * h
                step = jnp.where(h > 0, sign * g / jnp.where(h > 0, h, 1.0), 0.0)
                return jnp.clip(u - jnp.clip(step, -1.0 / m, 1.0 / m), 0.0, 1.0)

            return jax.lax.fori_loop(0, 6, body, u)

        r2 = f(u)[0]
        lo = jnp.minimum(min_at(jnp.ravel(r2)), min_at(jnp.ravel(f(refine(u, 1.0))[0])))
        hi = jnp.maximum(max_at(jnp.ravel(r2)), max_at(jnp.ravel(f(refine(u, -1.0))[0])))
        k = _SPLINE_SUB
        x, w = jnp.asarray(_GL_X, p.dtype), jnp.asarray(_GL_W, p.dtype)
        uq = ((jnp.arange(k, dtype=p.dtype)[:, None] + x[None, :]) / k)[None]
        pos, vel = _cr_eval(c[:, None, None], uq)
        sp = jnp.sqrt(jnp.sum(vel * vel, -1))
        length = jnp.sum(sp * w) / k
        msr = jnp.sum(sp * jnp.sum(pos * pos, -1) * w) / jnp.sum(sp * w)
        return jnp.stack([jnp.sqrt(lo), jnp.sqrt(hi), msr, length])

    return jnp.vectorize(one, signature="(v,d)->(k)")(p)


@struct.dataclass(eq=False)
class Spline(Task):
    """A smooth path through ``control_points + center`` (``(..., V, 2)``; ``V >= 2``, ``V >= 3``
    when ``closed``): the uniform Catmull-Rom spline, which passes through every control point
    with a continuous tangent (C1), its piece from ``p_i`` to ``p_{i+1}`` the cubic with
    tangents ``(p_{i+1} - p_{i-1}) / 2`` at its ends. An open spline's end pieces use the
    reflected points ``2 p_0 - p_1`` and ``2 p_{V-1} - p_{V-2}``; a closed one wraps around.

    Sampled by arc length, as :class:`Polyline` (open: ``n`` points from the first control point
    to the last, both included; closed: ``n`` points at ``k P / n``): a table of the arc length
    at 16 sub-intervals per piece, each by 8-point Gauss-Legendre quadrature of the speed
    ``|C'(u)|``, then four Newton steps on the arc length per sample (equal spacing to about
    1e-12 of the length in float64). ``tangents(n)`` are the analytic ``C'(u) / |C'(u)|``.
    ``band()`` is the radial extent (a dense scan of ``|C|^2`` refined by Newton steps) and
    ``mean_sq_radius()`` the arc-length mean of ``|p|^2`` (by the same quadrature).
    """

    control_points: Any
    closed: bool = struct.static(False)
    center: Any = None
    kind_index: ClassVar[int] = 3

    def __post_init__(self):
        if not isinstance(self.closed, (bool, np.bool_)):
            raise TypeError(f"closed must be True or False, got {self.closed!r}")
        v = self.control_points
        minimum = 3 if self.closed else 2
        if _checks.is_concrete(v):
            arr = _checks.as_float_array("control_points", v)
            if arr.ndim < 2 or arr.shape[-1] != 2 or arr.shape[-2] < minimum:
                raise ValueError(f"control_points must have shape (..., V, 2) with V >= {minimum} "
                                 f"({'closed' if self.closed else 'open'} spline), got shape {arr.shape}")
            _checks.check_finite("control_points", arr)
            ring = np.concatenate([arr, arr[..., :1, :]], -2) if self.closed else arr
            if np.any(np.linalg.norm(np.diff(ring, axis=-2), axis=-1) == 0):
                raise ValueError("control_points: consecutive points must differ"
                                 + (" (and the last must not repeat the first of a closed spline)" if self.closed else "")
                                 + f", got {arr.tolist() if arr.size <= 12 else 'shape ' + str(arr.shape)}")
            v = _leaf(arr)
        _set(self, control_points=v, center=_check_center(self.center))
        try:
            self.batch_shape
        except ValueError:
            raise ValueError(f"Spline: control_points (..., V, 2) and center (..., 2) must broadcast together, got "
                             f"shapes {jnp.shape(self.control_points)} and {jnp.shape(self.center)}") from None

    @property
    def batch_shape(self):
        shapes = [jnp.shape(self.control_points)[:-2]]
        if self.center is not None:
            shapes.append(jnp.shape(self.center)[:-1])
        return jnp.broadcast_shapes(*shapes)

    def _points(self):
        v = jnp.asarray(self.control_points)
        return v if self.center is None else v + jnp.asarray(self.center)[..., None, :]

    def sample(self, n=DEFAULT_N_POINTS):
        n = _check_n(n)
        if not self.closed and n < 2:
            raise ValueError(f"n_points must be >= 2 for an open Spline (both ends are samples), got {n}")
        return _spline_sample(self._points(), n, self.closed)[0]

    def tangents(self, n=DEFAULT_N_POINTS):
        """The unit tangents ``C'(u) / |C'(u)|`` at the ``n`` samples (direction of travel)."""
        n = _check_n(n)
        if not self.closed and n < 2:
            raise ValueError(f"n_points must be >= 2 for an open Spline (both ends are samples), got {n}")
        return _spline_sample(self._points(), n, self.closed)[1]

    def length(self):
        """The path's length (metres; the perimeter when closed)."""
        return _spline_extent(self._points(), self.closed)[..., 3]

    def band(self):
        e = _spline_extent(self._points(), self.closed)
        return e[..., 0], e[..., 1]

    def mean_sq_radius(self):
        return _spline_extent(self._points(), self.closed)[..., 2]

    def params(self):
        return jnp.stack(self.band(), -1)
