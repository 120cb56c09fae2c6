"""Grid search: a uniform grid over the coordinates the reward depends on, evaluated in chunks.

* On a 1-D problem (the circle's :class:`~jaxmorph.spaces.PhiSpace`) it is the paper's phi sweep
  (Section 3.2): ``points`` actions ``u_i = (2 i - (points - 1)) / (points - 1)`` uniformly over
  ``[-1, 1]``, endpoints included. With the paper's map ``phi(u) = pi/4 + (pi/4 - eps) u``,
  ``u = 0`` is ``phi = 45 deg`` exactly, so an odd ``points`` (the default 2025) contains the
  analytical optimum; the spacing is ``(pi/4 - eps) * 2 / (points - 1)`` rad (0.0444 deg).
* On the 3-D box it is the 2-D (L1, L2) grid of Section 3.2: ``side x side`` points with
  ``side = sqrt(points)`` (default 45 x 45), in row-major order (L1 outer, L2 inner). The
  action's theta2 never enters the reward (see :mod:`jaxmorph.reward`), so it is held at the
  centre of its range (action 0, theta2 = pi/2) instead of multiplying the grid by a redundant
  axis.

In general the grid spans the coordinates the reward depends on (the space's
:attr:`~jaxmorph.spaces.Space.effective_dims`) with ``points ** (1 / k)`` points per axis for ``k``
of them; ``points`` must be a ``k``-th power. Every other action coordinate is held at 0.

Chunks. Each ``step`` evaluates the next ``chunk`` grid points (``evals_per_step = chunk``), so
the driver's ``lax.scan`` walks the grid chunk by chunk and memory stays bounded by one chunk
whatever the grid size. If ``chunk`` does not divide ``points``, the last chunk wraps around and
re-evaluates the first grid points (real, counted evaluations); the default chunk is the largest
divisor of ``points`` not above 1024, so by default no point is evaluated twice. The default
budget is the whole grid (``ceil(points / chunk)`` chunks); a smaller budget evaluates a prefix of
the grid in the order above.

Why ``points`` and not a per-axis resolution: a method's default budget is fixed when it is built
from its config, before it sees a problem, and the default budget is the whole grid; giving the
total number of points makes that budget the same for the 1-D sweep and the 2-D grid.

Recommendation (GREEDY): none of its own, so the driver's BEST, the best grid point evaluated
(the first one in grid order among ties). It is deterministic: every seed gives the same result.
"""

from __future__ import annotations

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph.methods.core import Evals, Method
from jaxmorph.methods.registry import register

__all__ = ["GridConfig", "build", "grid_side", "grid_axis", "grid_points", "default_chunk"]

#: Largest default chunk (evaluations per step).
MAX_DEFAULT_CHUNK = 1024


def default_chunk(points: int) -> int:
    """The largest divisor of ``points`` not above :data:`MAX_DEFAULT_CHUNK`."""
    return max(d for d in range(1, min(points, MAX_DEFAULT_CHUNK) + 1) if points % d == 0)


@struct.dataclass
class GridConfig:
    """Grid-search settings (all static: they fix the shapes of the program).

    Args:
      points: total grid points (the default budget): the 1-D sweep's size, or ``side ** k`` for a
        ``k``-D grid (default 2025 = 45 x 45; odd, so the 1-D sweep contains phi = 45 deg).
      chunk: grid points evaluated per step (``None``: the largest divisor of ``points`` not above
        1024); at most ``points``. A chunk that does not divide ``points`` wraps around in its last
        step: the first grid points are evaluated again, and those evaluations count (the budget
        pays for them), so a divisor wastes nothing.
    """

    points: int = struct.field(pytree_node=False, default=2025)
    chunk: int | None = struct.field(pytree_node=False, default=None)

    def __post_init__(self):
        _checks.check_int("points", self.points)
        if self.chunk is not None:
            _checks.check_int("chunk", self.chunk)
            if self.chunk > self.points:
                raise ValueError(f"chunk={self.chunk} must be <= points={self.points} (a step would evaluate "
                                 "grid points more than once)")

    @property
    def chunk_size(self) -> int:
        return default_chunk(self.points) if self.chunk is None else self.chunk

    @property
    def n_chunks(self) -> int:
        return -(-self.points // self.chunk_size)


def grid_side(points: int, k: int) -> int:
    """Points per axis of a ``k``-D grid of ``points`` points; raises unless ``points`` is a k-th power."""
    side = round(points ** (1.0 / k))
    for s in (side - 1, side, side + 1):
        if s >= 1 and s**k == points:
            return s
    lo, hi = side if side**k < points else side - 1, side + 1 if side**k < points else side
    raise ValueError(
        f"points={points} must be side**{k} for a {k}-D grid over the problem's effective "
        f"coordinates (e.g. {lo**k} = {lo}**{k} or {hi**k} = {hi}**{k})"
    )


def grid_axis(side: int) -> np.ndarray:
    """The ``side`` coordinates of one axis, ``(2 i - (side - 1)) / (side - 1)``, in float64.

    Computed in NumPy (correctly rounded; XLA may divide by multiplying with a reciprocal, one ulp
    off): the middle point of an odd ``side`` is exactly 0 and the endpoints are exactly +-1.
    """
    i = np.arange(side)
    return (2 * i - (side - 1)) / (side - 1) if side > 1 else np.zeros(1)


def grid_points(index: jax.Array, side: int, k: int, dtype) -> jax.Array:
    """Coordinates in ``[-1, 1]^k`` of flat grid indices (row-major, first axis slowest)."""
    axis = jnp.asarray(grid_axis(side), dtype)
    coords = []
    rest = index
    for _ in range(k):
        coords.append(axis[rest % side])
        rest = rest // side
    return jnp.stack(coords[::-1], axis=-1)


def build(config: GridConfig) -> Method:
    """The :class:`~jaxmorph.methods.core.Method` for ``config``."""
    chunk = config.chunk_size

    def init(key, problem):
        dtype = jnp.result_type(float)
        grid_side(config.points, len(problem.space.effective_dims))  # validate early, with a clear error
        return jnp.zeros((), jnp.int32), Evals(jnp.zeros((0, problem.dim), dtype), jnp.zeros((0,), dtype))

    def step(i, key, problem):
        dtype = jnp.result_type(float)
        dims = problem.space.effective_dims
        k = len(dims)
        side = grid_side(config.points, k)
        index = (i * chunk + jnp.arange(chunk, dtype=jnp.int32)) % config.points
        x = grid_points(index, side, k, dtype)
        actions = jnp.zeros((chunk, problem.dim), dtype).at[:, jnp.asarray(dims)].set(x)
        return i + 1, Evals(actions, problem(actions))

    return Method(
        name="grid",
        init=init,
        step=step,
        evals_per_step=chunk,
        init_evals=0,
        default_budget=config.n_chunks * chunk,
        config=config,
    )


register("grid", GridConfig, build)
