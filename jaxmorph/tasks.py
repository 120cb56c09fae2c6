"""Task paths: the end-effector paths a 2R arm has to track.

Every task is a JAX pytree whose leaves are its size parameters (and its centre, when it has one),
so a batch of tasks is simply a task whose parameters are arrays: ``Ellipse(a=jnp.array([.3, .4]),
b=.25)`` is two ellipses, and tasks pass through ``jit``, ``vmap`` and ``grad`` like any array.

Sampling follows the paper (Section 4.2, Table 7):

* circle and ellipse at ``t_k = 2 pi k / n``, ``k = 0 .. n-1``, with ``x = a cos t, y = b sin t``;
* rectangle (width along x, height along y) at arc lengths ``s_k = k P / n`` along the perimeter
  ``P = 2 (w + h)``, starting at the corner ``(-w/2, -h/2)`` and running counter-clockwise along
  the bottom edge first;
* then shifted by ``center``.

The reward depends on a path only through the squared radii ``|p_k|^2`` of its samples
(:meth:`Task.radii_sq`). Centred paths are symmetric, so equal radii are stored once with an integer
weight: exact, and 4x (ellipse), 2x (rectangle) or 720x (circle) less work per design.
"""

from __future__ import annotations

from typing import Any, ClassVar

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH, max_at, min_at

__all__ = ["Task", "Circle", "Ellipse", "Rectangle", "Points", "DEFAULT_N_POINTS"]

#: Number of path samples the paper uses (Table 7) and the default everywhere.
DEFAULT_N_POINTS = 720


def _leaf(x: Any) -> Any:
    """Store Python / NumPy numbers as float64 NumPy arrays; keep anything else (JAX arrays,
    tracers, the placeholders of an unflatten) as it is.

    Keeping concrete parameters in float64 means a task computes in whatever precision is active
    (float32 by default, float64 under ``jax.enable_x64``) without having been rounded at
    construction.
    """
    return np.asarray(x, dtype=np.float64) if _checks.is_concrete(x) else x


def _set(obj: Any, **values: Any) -> None:
    """Set fields of a frozen dataclass from its ``__post_init__``."""
    for name, value in values.items():
        object.__setattr__(obj, name, value)


def _check_n(n: Any) -> int:
    return _checks.check_int("n_points", n, minimum=1)


def _check_length_range(name: str, value) -> None:
    """A task size outside [MIN_LENGTH, MAX_LENGTH] metres (where the reward is defined) is refused."""
    if _checks.is_checkable(value):
        arr = _checks.as_float_array(name, value)
        if np.any(arr < MIN_LENGTH) or np.any(arr > MAX_LENGTH):
            raise ValueError(f"{name} must lie in [{MIN_LENGTH:g}, {MAX_LENGTH:g}] m (where the reward is "
                             f"defined in float32), got {_checks._short(value)}")


class Task:
    """Base class of every task path. Subclasses are pytree dataclasses (:mod:`jaxmorph._struct`) whose fields are
    the pytree leaves, and define the geometry."""

    #: Index of the task kind in the context one-hot (see :meth:`context`).
    kind_index: ClassVar[int] = -1

    # -- geometry ----------------------------------------------------------------------------
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading shape of the task parameters (``()`` for a single task)."""
        shapes = [jnp.shape(getattr(self, f)) for f in self._size_fields]
        if getattr(self, "center", None) is not None:
            shapes.append(jnp.shape(self.center)[:-1])
        return jnp.broadcast_shapes(*shapes)

    _size_fields: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        """Validate a shape task: every size field finite and > 0, the centre a finite (x, y)."""
        for name in self._size_fields:
            _checks.check_positive_finite(name, getattr(self, name))
            _check_length_range(name, getattr(self, name))
        _set(self, **{name: _leaf(getattr(self, name)) for name in self._size_fields},
             center=_check_center(self.center))
        try:
            self.batch_shape
        except ValueError:  # a batch of tasks whose parameters do not broadcast together
            shapes = {n: tuple(jnp.shape(getattr(self, n))) for n in self._size_fields}
            if self.center is not None:
                shapes["center"] = tuple(jnp.shape(self.center))
            raise ValueError(
                f"{type(self).__name__}: the parameters of a batch of tasks must broadcast together "
                f"(center with a trailing (x, y) axis), got shapes {shapes}"
            ) from None

    def _centered_sample(self, n: int) -> jax.Array:
        raise NotImplementedError

    def sample(self, n: int = DEFAULT_N_POINTS) -> jax.Array:
        """``n`` points along the path, shape ``batch_shape + (n, 2)``."""
        n = _check_n(n)
        pts = self._centered_sample(n)
        if getattr(self, "center", None) is not None:
            pts = pts + jnp.asarray(self.center)[..., None, :]
        return pts

    def tangents(self, n: int = DEFAULT_N_POINTS) -> jax.Array:
        """Unit tangents ``batch_shape + (n, 2)`` of the path at its ``n`` samples, in the direction
        of travel (the task direction of the directional criteria, :mod:`jaxmorph.criteria`)."""
        raise ValueError(f"{type(self).__name__} is not a path: it has no direction of travel at its samples "
                         "(a directional criterion needs a Circle, Ellipse, Rectangle, Polyline, Spline or Points path)")

    def radii_sq(self, n: int = DEFAULT_N_POINTS) -> tuple[jax.Array, jax.Array]:
        """Squared radii of the ``n`` samples, compressed by symmetry.

        Returns:
          ``(r2, weight)`` with ``r2`` of shape ``batch_shape + (m,)`` and integer-valued ``weight``
          of shape ``(m,)`` summing to ``n``: the multiset of ``|p_k|^2`` over the ``n`` samples.
        """
        pts = self.sample(n)
        r2 = jnp.sum(pts * pts, axis=-1)
        return r2, jnp.ones((n,), r2.dtype)

    def band(self) -> tuple[jax.Array, jax.Array]:
        """The radial band ``(b, a)`` the annulus should match: the radial extent of the path."""
        raise NotImplementedError

    def mean_sq_radius(self) -> jax.Array:
        """``E[r^2]`` along the path (closed forms of the paper's Appendix A)."""
        raise NotImplementedError

    def _plus_center_sq(self, m):
        """``E[r^2]`` of the shifted path from ``m``, that of the centred one: ``m + |center|^2``."""
        return m if self.center is None else m + jnp.sum(jnp.asarray(self.center) ** 2, axis=-1)

    def params(self) -> jax.Array:
        """Size parameters as an array of shape ``batch_shape + (k,)``."""
        vals = [jnp.broadcast_to(getattr(self, f), self.batch_shape) for f in self._size_fields]
        return jnp.stack(vals, axis=-1)

    def context(self) -> jax.Array:
        """A fixed-length descriptor ``[one-hot kind (3), p1, p2, cx, cy]`` for contextual policies.

        Circle: ``p = (R, R)``; ellipse ``(a, b)``; rectangle ``(w, h)``.
        """
        shape = self.batch_shape
        onehot = jnp.broadcast_to(jax.nn.one_hot(self.kind_index, 3), shape + (3,))
        p = self.params()
        if p.shape[-1] == 1:
            p = jnp.concatenate([p, p], axis=-1)
        c = (
            jnp.zeros(shape + (2,), p.dtype)
            if getattr(self, "center", None) is None
            else jnp.broadcast_to(self.center, shape + (2,))
        )
        return jnp.concatenate([onehot.astype(p.dtype), p, c], axis=-1)


def _check_center(center: Any) -> Any:
    if center is None:
        return None
    if _checks.is_concrete(center):
        arr = _checks.as_float_array("center", center)
        if arr.ndim < 1 or arr.shape[-1] != 2:
            raise ValueError(f"center must have shape (..., 2), got shape {arr.shape} ({center!r})")
        _checks.check_finite("center", center)
    return _leaf(center)


@struct.dataclass(eq=False)
class Circle(Task):
    """Circle of radius ``radius`` (metres), centred at the base unless ``center`` is given."""

    radius: Any
    center: Any = None
    _size_fields: ClassVar[tuple[str, ...]] = ("radius",)
    kind_index: ClassVar[int] = 0

    def _centered_sample(self, n):
        t = 2 * jnp.pi * jnp.arange(n) / n
        r = jnp.asarray(self.radius)[..., None]
        return jnp.stack([r * jnp.cos(t), r * jnp.sin(t)], axis=-1)

    def tangents(self, n=DEFAULT_N_POINTS):
        t = 2 * jnp.pi * jnp.arange(_check_n(n)) / n
        u = jnp.stack([-jnp.sin(t), jnp.cos(t)], axis=-1)
        return jnp.broadcast_to(u, self.batch_shape + u.shape)

    def radii_sq(self, n=DEFAULT_N_POINTS):
        n = _check_n(n)
        if self.center is not None:
            return super().radii_sq(n)
        r2 = jnp.asarray(self.radius)[..., None] ** 2
        return r2, jnp.full((1,), float(n), r2.dtype)

    def band(self):
        r = jnp.asarray(self.radius)
        if self.center is None:
            return r, r
        d = jnp.linalg.norm(jnp.asarray(self.center), axis=-1)
        return jnp.abs(r - d), r + d

    def mean_sq_radius(self):
        return self._plus_center_sq(jnp.asarray(self.radius) ** 2)


@struct.dataclass(eq=False)
class Ellipse(Task):
    """Ellipse with semi-axis ``a`` along x and ``b`` along y (metres)."""

    a: Any
    b: Any
    center: Any = None
    _size_fields: ClassVar[tuple[str, ...]] = ("a", "b")
    kind_index: ClassVar[int] = 1

    def _centered_sample(self, n):
        t = 2 * jnp.pi * jnp.arange(n) / n
        a = jnp.asarray(self.a)[..., None]
        b = jnp.asarray(self.b)[..., None]
        x, y = jnp.broadcast_arrays(a * jnp.cos(t), b * jnp.sin(t))
        return jnp.stack([x, y], axis=-1)

    def tangents(self, n=DEFAULT_N_POINTS):
        t = 2 * jnp.pi * jnp.arange(_check_n(n)) / n
        a = jnp.asarray(self.a)[..., None]
        b = jnp.asarray(self.b)[..., None]
        x, y = jnp.broadcast_arrays(-a * jnp.sin(t), b * jnp.cos(t))
        norm = jnp.sqrt(x * x + y * y)
        return jnp.stack([x / norm, y / norm], axis=-1)

    def radii_sq(self, n=DEFAULT_N_POINTS):
        n = _check_n(n)
        if self.center is not None or n % 2:
            return super().radii_sq(n)
        a = jnp.asarray(self.a)[..., None]
        b = jnp.asarray(self.b)[..., None]
        if n % 4 == 0:
            # t_k, pi - t_k, pi + t_k, 2 pi - t_k share a radius: keep k = 0 .. n/4.
            k = np.arange(n // 4 + 1)
            w = np.full(k.shape, 4.0)
            w[0] = w[-1] = 2.0
        else:
            # t_k and 2 pi - t_k share a radius: keep k = 0 .. n/2.
            k = np.arange(n // 2 + 1)
            w = np.full(k.shape, 2.0)
            w[0] = w[-1] = 1.0
        t = 2 * jnp.pi * jnp.asarray(k) / n
        r2 = (a * jnp.cos(t)) ** 2 + (b * jnp.sin(t)) ** 2
        return r2, jnp.asarray(w, r2.dtype)

    def band(self):
        a, b = jnp.broadcast_arrays(jnp.asarray(self.a), jnp.asarray(self.b))
        if self.center is None:
            return jnp.minimum(a, b), jnp.maximum(a, b)
        return _ellipse_extent(a, b, jnp.asarray(self.center))

    def mean_sq_radius(self):
        return self._plus_center_sq(0.5 * (jnp.asarray(self.a) ** 2 + jnp.asarray(self.b) ** 2))


def _ellipse_extent(a, b, center, n_dense: int = 4096, newton: int = 4):
    """Min and max of |c + (a cos t, b sin t)| over t: dense scan, then Newton on d|p|^2/dt = 0."""
    a = a[..., None]
    b = b[..., None]
    cx = center[..., 0:1]
    cy = center[..., 1:2]

    def f(t):
        return (cx + a * jnp.cos(t)) ** 2 + (cy + b * jnp.sin(t)) ** 2

    def refine(t):
        for _ in range(newton):
            x, y = cx + a * jnp.cos(t), cy + b * jnp.sin(t)
            dx, dy = -a * jnp.sin(t), b * jnp.cos(t)
            g = 2 * (x * dx + y * dy)
            h = 2 * (dx * dx + dy * dy + x * (-a * jnp.cos(t)) + y * (-b * jnp.sin(t)))
            step = jnp.where(jnp.abs(h) > 1e-12, g / jnp.where(jnp.abs(h) > 1e-12, h, 1.0), 0.0)
            t = t - jnp.clip(step, -np.pi / n_dense, np.pi / n_dense)
        return t

    t = 2 * jnp.pi * jnp.arange(n_dense) / n_dense
    vals = f(t)
    t_lo = jnp.take_along_axis(jnp.broadcast_to(t, vals.shape), jnp.argmin(vals, -1)[..., None], -1)
    t_hi = jnp.take_along_axis(jnp.broadcast_to(t, vals.shape), jnp.argmax(vals, -1)[..., None], -1)
    both = f(refine(jnp.concatenate([t_lo, t_hi], -1)))  # one elementwise pass for the two
    lo = jnp.minimum(min_at(vals), both[..., 0])
    hi = jnp.maximum(max_at(vals), both[..., 1])
    return jnp.sqrt(lo), jnp.sqrt(hi)


@struct.dataclass(eq=False)
class Rectangle(Task):
    """Axis-aligned rectangle, ``width`` along x and ``height`` along y (metres)."""

    width: Any
    height: Any
    center: Any = None
    _size_fields: ClassVar[tuple[str, ...]] = ("width", "height")
    kind_index: ClassVar[int] = 2

    def _perimeter_points(self, s):
        w = jnp.asarray(self.width)[..., None]
        h = jnp.asarray(self.height)[..., None]
        s = jnp.broadcast_to(s, jnp.broadcast_shapes(w.shape, h.shape, s.shape))
        # Bottom edge, right edge, top edge, left edge (counter-clockwise from (-w/2, -h/2)).
        x = jnp.where(
            s < w,
            -w / 2 + s,
            jnp.where(s < w + h, w / 2, jnp.where(s < 2 * w + h, w / 2 - (s - w - h), -w / 2)),
        )
        y = jnp.where(
            s < w,
            -h / 2,
            jnp.where(s < w + h, -h / 2 + (s - w), jnp.where(s < 2 * w + h, h / 2, h / 2 - (s - 2 * w - h))),
        )
        return jnp.stack([x, y], axis=-1)

    def _centered_sample(self, n, k=None):
        w = jnp.asarray(self.width)[..., None]
        h = jnp.asarray(self.height)[..., None]
        k = jnp.arange(n) if k is None else k
        s = k * (2 * (w + h)) / n
        return self._perimeter_points(s)

    def tangents(self, n=DEFAULT_N_POINTS):
        """The direction of the edge each sample lies on (a corner sample: the edge it starts)."""
        w = jnp.asarray(self.width)[..., None]
        h = jnp.asarray(self.height)[..., None]
        s = jnp.arange(_check_n(n)) * (2 * (w + h)) / n
        edge = jnp.where(s < w, 0, jnp.where(s < w + h, 1, jnp.where(s < 2 * w + h, 2, 3)))
        return jnp.asarray([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], s.dtype)[edge]

    def radii_sq(self, n=DEFAULT_N_POINTS):
        n = _check_n(n)
        if self.center is not None or n % 2:
            return super().radii_sq(n)
        # s_k and s_k + P/2 are images under a half-turn about the centre: keep k = 0 .. n/2 - 1.
        pts = self._centered_sample(n, k=jnp.arange(n // 2))
        r2 = jnp.sum(pts * pts, axis=-1)
        return r2, jnp.full((n // 2,), 2.0, r2.dtype)

    def band(self):
        w, h = jnp.broadcast_arrays(jnp.asarray(self.width), jnp.asarray(self.height))
        if self.center is None:
            return 0.5 * jnp.minimum(w, h), 0.5 * jnp.sqrt(w * w + h * h)
        q = jnp.abs(-jnp.asarray(self.center))
        qx, qy = q[..., 0], q[..., 1]
        hi = jnp.sqrt((qx + w / 2) ** 2 + (qy + h / 2) ** 2)
        inside = (qx <= w / 2) & (qy <= h / 2)
        lo_in = jnp.minimum(w / 2 - qx, h / 2 - qy)
        lo_out = jnp.sqrt(jnp.maximum(qx - w / 2, 0.0) ** 2 + jnp.maximum(qy - h / 2, 0.0) ** 2)
        return jnp.where(inside, lo_in, lo_out), hi

    def mean_sq_radius(self):
        w = jnp.asarray(self.width)
        h = jnp.asarray(self.height)
        return self._plus_center_sq((w**3 + 3 * w * h**2 + 3 * h * w**2 + h**3) / (12 * (w + h)))


@struct.dataclass(eq=False)
class Points(Task):
    """Any user-supplied path: ``xy`` of shape ``(..., n, 2)`` in metres, in the base frame.

    ``sample(n)`` returns the points themselves; ``n`` must equal their number (nothing is
    resampled or dropped silently). ``band()`` is their radial extent ``[min |p|, max |p|]`` and
    ``mean_sq_radius()`` the sample mean of ``|p|^2``.

    ``weights`` (optional, shape ``(n,)``, shared by a batch of paths; finite, >= 0, not all zero)
    weighs each point in every mean and share of the reward, as if it were repeated: ``radii_sq``
    returns them scaled to sum to ``n``, ``mean_sq_radius()`` is the weighted mean and ``band()``
    the extent of the points of positive weight.
    """

    xy: Any
    weights: Any = None
    kind_index: ClassVar[int] = 3

    def __post_init__(self):
        if _checks.is_concrete(self.xy):
            arr = _checks.as_float_array("xy", self.xy)
            if arr.ndim < 2 or arr.shape[-1] != 2 or arr.shape[-2] < 1:
                raise ValueError(f"xy must have shape (..., n, 2) with n >= 1, got shape {arr.shape}")
            _checks.check_finite("xy", self.xy)
        _set(self, xy=_leaf(self.xy))
        if self.weights is not None and _checks.is_checkable(self.weights):
            w = _checks.as_float_array("weights", self.weights)
            if w.shape != (self.n_points,):
                raise ValueError(f"weights must have shape ({self.n_points},), one per point of xy, got shape {w.shape}")
            _checks.check_nonnegative_finite("weights", w)
            if not np.sum(w) > 0:
                raise ValueError(f"weights must not all be zero, got {_checks._short(w)}")
        _set(self, weights=None if self.weights is None else _leaf(self.weights))

    def sample_weights(self, dtype):
        """The weight of each point, summing to ``n`` (all ones without ``weights``)."""
        if self.weights is None:
            return jnp.ones((self.n_points,), dtype)
        w = jnp.asarray(self.weights, dtype)
        return w * (self.n_points / jnp.sum(w))

    @property
    def n_points(self) -> int:
        return int(jnp.shape(self.xy)[-2])

    @property
    def batch_shape(self):
        return tuple(jnp.shape(self.xy)[:-2])

    def sample(self, n=None):
        if n is not None:
            n = _check_n(n)
            if n != self.n_points:
                raise ValueError(
                    f"n_points={n} does not match the {self.n_points} points of this Points task; "
                    "pass n_points=None (or resample the path yourself)"
                )
        return jnp.asarray(self.xy)

    def tangents(self, n=None):
        """The path's direction at each point, by central differences of its neighbours, the
        points taken as a closed path (the last joined to the first)."""
        xy = self.sample(n)
        d = jnp.roll(xy, -1, -2) - jnp.roll(xy, 1, -2)
        norm = jnp.sqrt(jnp.sum(d * d, -1, keepdims=True))
        return d / jnp.where(norm > 0, norm, 1.0)

    def radii_sq(self, n=None):
        pts = self.sample(n)
        r2 = jnp.sum(pts * pts, axis=-1)
        return r2, self.sample_weights(r2.dtype)

    def band(self):
        r = jnp.sqrt(jnp.sum(jnp.asarray(self.xy) ** 2, axis=-1))
        if self.weights is None:
            return min_at(r), max_at(r)
        used = jnp.asarray(self.weights) > 0
        return min_at(jnp.where(used, r, jnp.inf)), max_at(jnp.where(used, r, -jnp.inf))

    def mean_sq_radius(self):
        r2 = jnp.sum(jnp.asarray(self.xy) ** 2, axis=-1)
        if self.weights is None:
            return jnp.mean(r2, -1)
        return jnp.sum(r2 * self.sample_weights(r2.dtype), -1) / self.n_points

    def params(self):
        return jnp.stack(self.band(), -1)


def default_n_points(task: Task, n_points: int | None) -> int | None:
    """Resolve ``n_points=None``: the paper's 720 for parametric paths, all points for ``Points``."""
    if isinstance(task, Points):
        return None if n_points is None else _check_n(n_points)
    return DEFAULT_N_POINTS if n_points is None else _check_n(n_points)

