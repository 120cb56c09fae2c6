"""A 2R arm in a real cell: joint limits, the elbow branch, base placement, joint offsets, link
capsules and obstacles, as a design space every method optimises unchanged. (Given n >= 3 link
lengths, :class:`ArmSpace` is an n-link cell, with self-collision and tool orientation:
:mod:`jaxmorph.nlink_cell`.)

:class:`ArmSpace` is a :class:`~jaxmorph.spaces.Space`. Its design is the vector
``(L1, L2, base_x, base_y, base_angle, offset1, offset2)``; each entry is fixed (a number) or a
design variable with bounds (a ``(low, high)`` pair), and the action has one component per design
variable, mapped linearly from ``[-1, 1]`` to its bounds (the tanh box of the paper). The arm's
joint ``i`` turns link ``i`` by ``theta_i = q_i + offset_i`` relative to link ``i - 1`` (link 1
relative to the base's x axis, which the base angle turns); the joint variable ``q_i`` is what a
joint limit ``[q_min, q_max]`` bounds. Links are capsules of ``radius`` metres around the segments
base-elbow and elbow-tip, kept ``scene.clearance`` metres from every obstacle of the
:class:`~jaxmorph.scene.Scene`.

**Per sample** of the task path (points in the world frame, turned into the base frame):

1. *reachable*: ``|L1 - L2| <= |p| <= L1 + L2`` (the 2R reward's test, with its few-ulp tolerance);
2. *posture*: closed-form IK on the chosen branch, elbow up (``theta2 <= 0``, the paper's) or down;
   *within limits* when every limited joint's ``q_i``, taken modulo a turn, lies in its range (a
   range of a full turn or more never binds);
3. *collision free* when both link capsules keep the clearance from every obstacle
   (:func:`~jaxmorph.scene.segment_distance` >= ``radius + clearance``).

A sample is feasible when all three hold; ``coverage`` is the feasible share, and the terms report
the share lost to each cause, in that order (a sample counts against the first test it fails):
``lost_unreachable + lost_joint_limit + lost_collision = 1 - coverage``. ``w_bar`` and ``wn_bar``
are the mean manipulability ``L1 L2 |sin theta2|`` and ``|sin theta2|`` over the feasible samples,
and the band, unreachability and length penalties are the paper's (the band is the task's radial
extent about the base), so every reward kind means what it means for the paper's problems.

**The branch is chosen per path**, not per sample: a real arm cannot switch elbow mid-path without
passing a singularity. ``branch="up"`` or ``"down"`` fixes it; ``"best"`` scores both and keeps the
better reward (of the problem's kind) for each design.

**Smooth feasibility.** With the problem's ``temperature`` ``T`` (metres), each test becomes a
sigmoid of a signed margin: the reachability margins of the 2R reward, each limited joint's angle
margin times ``L1 + L2`` (an arc length at full reach), and each capsule's distance margin; a
sample's feasibility is their product, which tends to the exact 0/1 tests as ``T -> 0``.

**Fast path.** When the problem is rotation invariant (the base fixed at the origin, joint 1 free
and no obstacles), a sample's feasibility and manipulability depend on its radius only, so the
task's symmetry-compressed radii are scored, as in the paper's reward; otherwise every point is
solved. Both give the same terms to float32 rounding where both apply; the choice is automatic.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph import _struct as struct
from jaxmorph.dynamics import path_terms
from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH, safe_sqrt
from jaxmorph.reward import penalties, reach_indicator, reward_from_terms
from jaxmorph.scene import Scene
from jaxmorph.spaces import Space
from jaxmorph.tasks import Points, Task

__all__ = ["ArmSpace", "CellTerms", "BRANCHES", "DESIGN_NAMES", "STATUS_NAMES", "free_arm_terms", "postures", "sample_feasibility", "sample_jacobians",
           "sample_status"]

#: The entries of an :class:`ArmSpace` design, in order.
DESIGN_NAMES = ("L1", "L2", "base_x", "base_y", "base_angle", "offset1", "offset2")
#: Accepted values of ``branch``.
BRANCHES = ("up", "down", "best")

# The n-link pipeline (jaxmorph.nlink_cell) registers its entry points here when it is imported
# (jaxmorph/__init__ imports it). This module cannot import it: it builds on jaxmorph.arms, which
# imports jaxmorph.problem, which imports this module.
_NLINK: dict = {}


class CellTerms(NamedTuple):
    """:class:`~jaxmorph.reward.Terms` (same names and meaning, feasibility in place of
    reachability) and the share of samples lost to each cause."""

    coverage: jax.Array  #: feasible share of the samples
    w_bar: jax.Array  #: mean ``L1 L2 |sin theta2|`` over the feasible samples [m^2]
    wn_bar: jax.Array  #: mean ``|sin theta2|`` over the feasible samples
    band_penalty: jax.Array
    unreach_penalty: jax.Array  #: ``W_unr (1 - coverage)``
    length_penalty: jax.Array
    n_reach: jax.Array  #: number of feasible samples
    r_min: jax.Array
    r_max: jax.Array
    mean_sq_radius: jax.Array  #: ``E[r^2]`` about the base
    lost_unreachable: jax.Array  #: share outside the reachable annulus
    lost_joint_limit: jax.Array  #: share reachable, but only past a joint limit
    lost_collision: jax.Array  #: share reachable within the limits, but a link collides
    branch_down: jax.Array  #: 1.0 where the elbow-down branch was scored, else 0.0
    criteria: dict = {}  #: the problem's :class:`~jaxmorph.criteria.Criterion` terms, by name


def _safe_atan2(y, x):
    ok = (x != 0) | (y != 0)
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), 0.0)


def _cos_sin2(l1, l2, r2):
    """``cos theta2`` (law of cosines, clipped) and ``|sin theta2|`` from the factored form, which
    stays accurate at the annulus edges: ``sqrt((r_max^2 - r^2)(r^2 - r_min^2)) / (2 L1 L2)``."""
    den = 2 * l1 * l2
    c = jnp.clip((r2 - l1 * l1 - l2 * l2) / den, -1.0, 1.0)
    return c, safe_sqrt(((l1 + l2) ** 2 - r2) * (r2 - (l1 - l2) ** 2)) / den


def _elbow_and_tip(design, px, py, down):
    """World positions of the elbow and the tip of the IK posture for world points ``(px, py)``
    (separate x and y arrays, which XLA's CPU backend vectorises best), and the squared radii about
    the base, with no trigonometry: the elbow is ``L1`` along the base-to-target direction ``u``
    turned by ``-delta``, ``(cos delta, sin delta) = (L1 + L2 cos theta2, L2 sin theta2) / rho``, and
    the tip is ``rho u``, ``rho`` the tip's distance from the base in that posture (``|p - base|``
    when reachable; stretched or folded when not)."""
    l1, l2, bx, by = design[0], design[1], design[2], design[3]
    dx, dy = px - bx, py - by
    r2 = dx * dx + dy * dy
    r = safe_sqrt(r2)
    inv_r = 1.0 / jnp.where(r > 0, r, 1.0)
    ux, uy = jnp.where(r > 0, dx * inv_r, 1.0), dy * inv_r
    c, s = _cos_sin2(l1, l2, r2)
    s = s if down else -s  # sin theta2: elbow up is theta2 <= 0
    x, y = l1 + l2 * c, l2 * s
    rho = safe_sqrt(x * x + y * y)
    inv = 1.0 / jnp.where(rho > 0, rho, 1.0)
    cd, sd = jnp.where(rho > 0, x * inv, 1.0), y * inv
    # the elbow: L1 (cos delta u - sin delta n), n = u turned by +90 degrees
    ex, ey = bx + l1 * (cd * ux + sd * uy), by + l1 * (cd * uy - sd * ux)
    return (ex, ey), (bx + rho * ux, by + rho * uy), r2


def _theta1(design, ex, ey):
    """Joint 1's angle: the direction of the first link relative to the base's x axis."""
    return _safe_atan2(ey - design[3], ex - design[2]) - design[4]


def postures(design, points, down: bool = False):
    """Joint angles and joint positions of designs ``(7,)`` at world points ``(m, 2)``.

    Returns:
      ``(theta, joints)``: relative joint angles ``(m, 2)`` (``theta1`` in ``(-pi, pi]``) and the
      positions of the base, the elbow and the tip ``(m, 3, 2)`` in the world frame.
    """
    points = jnp.asarray(points)
    (ex, ey), (tx, ty), r2 = _elbow_and_tip(design, points[..., 0], points[..., 1], down)
    l1, l2 = design[0], design[1]
    t1 = _theta1(design, ex, ey)
    t1 = jnp.mod(t1 + jnp.pi, 2 * jnp.pi) - jnp.pi
    c, s = _cos_sin2(l1, l2, r2)
    t2 = jnp.arctan2(s, c) if down else -jnp.arctan2(s, c)
    elbow, tip = jnp.stack([ex, ey], -1), jnp.stack([tx, ty], -1)
    joints = jnp.stack([jnp.broadcast_to(design[2:4], elbow.shape), elbow, tip], -2)
    return jnp.stack([t1, t2], -1), joints


def _limit_margin(q, lo, hi):
    """Signed angular margin of ``q`` to the range ``[lo, hi]`` taken modulo a turn (> 0 inside)."""
    turn = 2 * jnp.pi
    w = lo + jnp.mod(q - lo, turn)  # in [lo, lo + 2 pi)
    inside = jnp.minimum(w - lo, hi - w)
    outside = -jnp.minimum(w - hi, lo + turn - w)
    return jnp.where(w <= hi, inside, outside)


def _indicator(margin, temperature, scale=1.0):
    if temperature is None:
        return (margin >= 0).astype(margin.dtype)
    return jax.nn.sigmoid(margin * scale / temperature)


def sample_feasibility(space: "ArmSpace", design, points, r2, temperature=None, down: bool = False):
    """Per-sample indicators ``(reach, limits, collision_free)`` and ``|sin theta2|`` of one
    design ``(7,)``: at world ``points`` ``(m, 2)`` (the general pipeline), or, with ``points=None``,
    at squared radii ``r2`` ``(m,)`` about a base at the origin (the fast path: joint 1 free, no
    obstacles)."""
    l1, l2 = design[0], design[1]
    pose = points is not None and (space.limited[0] or bool(space.scene.obstacles))
    if points is not None:
        px, py = points[..., 0], points[..., 1]
    if pose:
        (ex, ey), (tx, ty), r2 = _elbow_and_tip(design, px, py, down)
    elif points is not None:
        dx, dy = px - design[2], py - design[3]
        r2 = dx * dx + dy * dy
    rmin, rmax = jnp.abs(l1 - l2), l1 + l2
    gap_in, gap_out = r2 - (l1 - l2) ** 2, (l1 + l2) ** 2 - r2
    reach = reach_indicator(r2, rmin, rmax, temperature, gap_in, gap_out)
    cos2, sin2 = _cos_sin2(l1, l2, r2)
    limits = jnp.ones_like(r2)
    for j in range(2):
        if not space.limited[j]:
            continue
        if j == 0:
            t = _theta1(design, ex, ey)
        else:  # theta2 from the radius alone
            t = jnp.arctan2(sin2, cos2)
            t = t if down else -t
        margin = _limit_margin(t - design[5 + j], space.limits[j][0], space.limits[j][1])
        limits = limits * _indicator(margin, temperature, rmax)
    free = jnp.ones_like(r2)
    if pose and space.scene.obstacles:
        need = space.radius + space.scene.clearance
        bx, by = jnp.broadcast_to(design[2], ex.shape), jnp.broadcast_to(design[3], ey.shape)
        for link in ((bx, by, ex, ey), (ex, ey, tx, ty)):
            for dist in space.scene.distances_xy(*link):
                free = free * _indicator(dist - need, temperature)
    return reach, limits, free, sin2


def sample_jacobians(design, points, r2, down: bool = False):
    """The 2 x 2 Jacobians ``(m, 2, 2)`` of one design's IK postures: in the world frame at world
    ``points`` ``(m, 2)``, or, with ``points=None``, in link 1's frame at squared radii ``r2``
    (enough for every measure that does not need the task direction). Columns: the tip's velocity
    per unit speed of each joint, ``perp(tip - base)`` and ``perp(tip - elbow)``; no trigonometry."""
    l1, l2 = design[0], design[1]
    if points is None:
        c, s = _cos_sin2(l1, l2, r2)
        s = s if down else -s
        rows = ((-l2 * s, -l2 * s), (l1 + l2 * c, l2 * c))
    else:
        (ex, ey), (tx, ty), _ = _elbow_and_tip(design, points[..., 0], points[..., 1], down)
        rows = ((design[3] - ty, ey - ty), (tx - design[2], tx - ex))
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def _seen_from(task: Task, base) -> Task:
    """The task in coordinates centred on a base at ``base`` (for its band and ``E[r^2]``)."""
    if isinstance(task, Points):
        return task.replace(xy=jnp.asarray(task.xy) - base)
    center = jnp.zeros(2) if task.center is None else jnp.asarray(task.center)
    return task.replace(center=center - base)


def _terms1(space, design, points, r2, weight, band, msr, weights, temperature, down, criteria=(), tangents=None,
            dynamics=None):
    dtype = design.dtype
    l1, l2 = design[0], design[1]
    valid = (
        (l1 >= MIN_LENGTH) & (l1 <= MAX_LENGTH) & (l2 >= MIN_LENGTH) & (l2 <= MAX_LENGTH)
        & jnp.all(jnp.isfinite(design))
    )
    safe = jnp.where(valid, design, jnp.asarray([0.1, 0.1, 0, 0, 0, 0, 0], dtype))  # NaN-free kernels
    reach, limits, free, sin2 = sample_feasibility(space, safe, points, r2, temperature, down)
    feasible = reach * limits * free
    n_total = jnp.sum(weight)

    def total(x):  # a product with the multiplicities: XLA's CPU backend runs it faster than a reduction
        return jnp.dot(x, weight, precision=jax.lax.Precision.HIGHEST)

    def share(x):
        return total(x) / n_total

    n_feas = total(feasible)
    wn_bar = total(feasible * sin2) / jnp.maximum(n_feas, 1.0)
    sl1, sl2 = safe[0], safe[1]
    coverage = n_feas / n_total
    r_min, r_max = jnp.abs(sl1 - sl2), sl1 + sl2
    band_pen, unr, length = penalties(r_min, r_max, band, coverage, weights)
    values = dict(
        coverage=coverage, w_bar=wn_bar * sl1 * sl2, wn_bar=wn_bar, band_penalty=band_pen,
        unreach_penalty=unr, length_penalty=length, n_reach=n_feas, r_min=r_min, r_max=r_max,
        mean_sq_radius=jnp.asarray(msr, dtype), lost_unreachable=share(1 - reach),
        lost_joint_limit=share(reach * (1 - limits)), lost_collision=share(reach * limits * (1 - free)),
        branch_down=jnp.asarray(float(down), dtype),
    )
    nan = jnp.asarray(jnp.nan, dtype)
    extra = {}
    if criteria:
        jac = sample_jacobians(safe, points, r2, down)
        extra = {c.name: jnp.where(valid, c.evaluate(jac, weight, feasible, tangents), nan) for c in criteria}
    if dynamics is not None:
        (ex, ey), _, radii_sq = _elbow_and_tip(safe, points[..., 0], points[..., 1], down)
        t2 = jnp.arctan2(*_cos_sin2(safe[0], safe[1], radii_sq)[::-1])
        q = jnp.stack([_theta1(safe, ex, ey), t2 if down else -t2], -1)
        more = path_terms(dynamics, safe[:2], q, points, feasible, safe[4])
        extra.update({k: jnp.where(valid, v, nan) for k, v in more.items()})
    return CellTerms(**{k: jnp.where(valid, v, nan) for k, v in values.items()}, criteria=extra)


def _bounds(name: str, value: Any, default: Any, count: int) -> np.ndarray:
    """``(count, 2)`` rows (low, high): ``value`` has one entry per component (a single entry when
    ``count`` is 1, or one number for all), each a number (fixed: low = high) or a (low, high) pair."""
    value = default if value is None else value
    scalar = not isinstance(value, (tuple, list, np.ndarray)) or (isinstance(value, np.ndarray) and value.ndim == 0)
    entries = [value] * count if scalar else [value] if count == 1 else list(value)
    if not isinstance(entries, (list, tuple)) or len(entries) != count:
        raise ValueError(f"{name} must have {count} entries, each a number or a (low, high) pair, got {value!r}")
    rows = []
    for e in entries:
        arr = _checks.as_float_array(name, e)
        if arr.shape not in ((), (2,)):
            raise ValueError(f"{name}: each entry must be a number or a (low, high) pair, got {value!r}")
        rows.append(np.broadcast_to(arr, (2,)))
    arr = np.array(rows, np.float64)
    _checks.check_finite(name, arr)
    if np.any(arr[:, 0] > arr[:, 1]):
        raise ValueError(f"{name}: low must not exceed high, got {arr.tolist()}")
    return arr


@struct.dataclass(eq=False)
class ArmSpace(Space):
    """A 2R arm with optional base placement, joint offsets, joint limits, link capsules and a scene.

    Args:
      lengths: ``(L1, L2)``, each a number (fixed) or ``(low, high)`` (a design variable). Default:
        the paper's box, ``((0.05, 0.60), (0.05, 0.60))`` m.
      base: the base position ``(x, y)``, each coordinate a number or ``(low, high)``; default the
        origin. ``base_angle``: the base's rotation (radians), fixed or bounded; default 0.
      offsets: each joint's offset (radians: ``theta_i = q_i + offset_i``), fixed or bounded;
        default 0.
      limits: joint limits ``[q_min, q_max]`` (radians) per joint, ``None`` for a free joint:
        ``None`` (all free) or a sequence of one entry per joint, each ``None`` or ``(q_min, q_max)``.
      radius: the links' capsule radius in metres (>= 0).
      scene: a :class:`~jaxmorph.scene.Scene` of obstacles and the clearance; default none.
      branch: ``"up"`` (the paper's), ``"down"`` or ``"best"`` (see the module doc).
      pipeline: ``"auto"`` (the fast path where it applies) or ``"points"`` (every point solved,
        always; for checks and benchmarks).
      orientation: for n >= 3 links only: ``None`` (a position task), a fixed world angle of the
        last link (radians), or ``"tangent"`` (the path's direction plus ``orientation_offset``).
      rotation_length: the characteristic length (metres, > 0) weighing the tool angle against
        position in the n-link IK and manipulability (default 0.1 m).
      ik: the n-link IK's :class:`~jaxmorph.arms.IKConfig` (default ``IKConfig()``).

    ``lengths`` with ``n >= 3`` entries makes an n-link cell (:mod:`jaxmorph.nlink_cell`: the
    design ``(L1..Ln, base_x, base_y, base_angle, offset1..offsetn)``, ``space.design_names``, one
    offset and one limit per joint, self-collision of non-adjacent links, optional tool
    orientation); with two it is the 2R arm above. Bad values raise ValueError naming the argument.
    """

    low: Any
    high: Any
    limits: Any
    radius: Any
    scene: Scene
    free: tuple = struct.field(pytree_node=False)
    limited: tuple = struct.field(pytree_node=False)
    branch: str = struct.field(pytree_node=False)
    fast_path: bool = struct.field(pytree_node=False)
    n: int = struct.field(pytree_node=False)  #: number of links
    orientation: Any = struct.field(pytree_node=False)  #: None, "fixed" or "tangent" (n >= 3)
    tool_angle: float = struct.field(pytree_node=False)  #: the fixed angle, or the tangent's offset [rad]
    rotation_length: float = struct.field(pytree_node=False)  #: weighs rotation against translation [m]
    ik: Any = struct.field(pytree_node=False)  #: the n-link IK's settings (:class:`~jaxmorph.arms.IKConfig`)

    def __init__(self, lengths=None, base=None, base_angle=None, offsets=None, limits=None, radius=0.0,
                 scene: Scene | None = None, branch: str = "up", pipeline: str = "auto", orientation=None,
                 orientation_offset=0.0, rotation_length=0.1, ik=None):
        n = _n_links(lengths)
        rows = np.concatenate([
            _bounds("lengths", lengths, ((0.05, 0.60), (0.05, 0.60)), n),
            _bounds("base", base, 0.0, 2),
            _bounds("base_angle", base_angle, 0.0, 1),
            _bounds("offsets", offsets, 0.0, n),
        ])
        if np.any(rows[:n, 0] < MIN_LENGTH) or np.any(rows[:n, 1] > MAX_LENGTH):
            raise ValueError(f"lengths must lie in [{MIN_LENGTH:g}, {MAX_LENGTH:g}] m, got {rows[:n].tolist()}")
        lim, limited = _limits(limits, n)
        mode, tool_angle = _orientation(orientation, orientation_offset, n)
        _checks.check_positive_finite("rotation_length", rotation_length)
        if ik is not None or n >= 3:  # the n-link IK's settings (unused by 2R)
            ik = _NLINK["ik_config"](ik)
        _checks.check_nonnegative_finite("radius", radius)
        scene = Scene() if scene is None else scene
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a jaxmorph.scene.Scene or None, got {scene!r}")
        _checks.check_choice("branch", branch, BRANCHES)
        _checks.check_choice("pipeline", pipeline, ("auto", "points"))
        free = tuple(int(i) for i in np.flatnonzero(rows[:, 1] > rows[:, 0]))
        if not free:
            raise ValueError("an ArmSpace needs at least one design variable (a (low, high) pair), got none")
        # the fast path: base fixed at the origin, joint 1 free, no obstacles (decided here, statically)
        invariant = (bool(np.all(rows[2:4] == 0)) and not limited[0] and not scene.obstacles and pipeline == "auto"
                     and n == 2)
        values = dict(low=rows[:, 0], high=rows[:, 1], limits=lim, radius=np.float64(radius), scene=scene,
                      free=free, limited=limited, branch=branch, fast_path=invariant, n=n, orientation=mode,
                      tool_angle=tool_angle, rotation_length=float(rotation_length), ik=ik)
        for k, v in values.items():
            object.__setattr__(self, k, v)

    def __repr__(self):
        names = [self.design_names[i] for i in self.free]
        extra = f"n={self.n}, " if self.n != 2 else ""
        return (f"ArmSpace({extra}variables={names}, limited={self.limited}, branch={self.branch!r}, "
                f"scene={len(self.scene.obstacles)} obstacles)")

    @property
    def design_names(self) -> tuple[str, ...]:
        """The entries of a design, in order: :data:`DESIGN_NAMES` for 2 links,
        :func:`jaxmorph.nlink_cell.design_names` for n."""
        if self.n == 2:
            return DESIGN_NAMES
        return _NLINK["design_names"](self.n)

    @property
    def n_links(self) -> int:
        return self.n

    @property
    def dim(self) -> int:
        return len(self.free)

    def _full(self, action):
        a = jnp.zeros(jnp.shape(action)[:-1] + (len(self.low),), jnp.result_type(action, float))
        return a.at[..., np.array(self.free)].set(action)

    def to_design(self, action):
        a = self._full(self._check_action(action))
        return self.low + 0.5 * (a + 1.0) * (self.high - self.low)

    def from_design(self, design):
        d = jnp.asarray(design)[..., np.array(self.free)]
        lo, hi = jnp.asarray(self.low)[np.array(self.free)], jnp.asarray(self.high)[np.array(self.free)]
        return 2.0 * (d - lo) / (hi - lo) - 1.0

    def units_per_action(self, dtype):
        span = jnp.asarray(self.high, dtype) - jnp.asarray(self.low, dtype)
        return 0.5 * span[np.array(self.free)]

    supports_criteria = True

    @property
    def term_names(self) -> tuple[str, ...]:
        return tuple(f for f in CellTerms._fields if f != "criteria")

    def canonical(self, design):
        return np.array(design, np.float64)  # swapping the links is no symmetry here (limits, base, obstacles)

    def problem_terms(self, design, problem) -> CellTerms:
        if self.n >= 3:
            return _NLINK["problem_terms"](self, design, problem)
        task = problem.task
        if tuple(task.batch_shape) != ():
            raise ValueError(f"an ArmSpace problem scores one task, but the task is a batch (shape {task.batch_shape})")
        design = jnp.asarray(design)
        dtype = jnp.result_type(design, float)
        design = design.astype(dtype)
        batch = design.shape[:-1]
        flat = design.reshape((-1, design.shape[-1]))
        # The samples are computed once, before the designs meet them: the barrier keeps XLA from
        # fusing their trigonometry into the per-design loops, where it would run once per design.
        criteria, dynamics = problem.criteria, problem.dynamics
        directional = any(c.directional for c in criteria)
        tangents = None
        if self.fast_path and not directional and dynamics is None:
            r2, weight = jax.lax.optimization_barrier(task.radii_sq(problem.n_points))
            points, seen = None, task
        else:
            points = jax.lax.optimization_barrier(jnp.asarray(task.sample(problem.n_points), dtype))
            if directional:
                tangents = jax.lax.optimization_barrier(jnp.asarray(task.tangents(problem.n_points), dtype))
            weight = task.sample_weights(dtype) if isinstance(task, Points) else jnp.ones(points.shape[:1], dtype)
            r2, seen = None, None
        if seen is None and not {2, 3} & set(self.free):  # a fixed base: one view for every design
            seen = _seen_from(task, jnp.asarray(self.low[2:4], dtype))
        downs = {"up": (False,), "down": (True,), "best": (False, True)}[self.branch]
        results = []
        for down in downs:
            def one(d, down=down):
                view = seen if seen is not None else _seen_from(task, d[2:4])
                return _terms1(self, d, points, r2, weight, view.band(), view.mean_sq_radius(), problem.weights,
                               problem.temperature, down, criteria, tangents, dynamics)
            results.append(jax.vmap(one)(flat))
        out = results[0]
        if len(results) == 2:
            r_up, r_down = (jnp.nan_to_num(reward_from_terms(t, problem.kind), nan=-jnp.inf) for t in results)
            pick = r_down > r_up
            out = jax.tree_util.tree_map(lambda u, v: jnp.where(pick, v, u), results[0], results[1])
        return jax.tree_util.tree_map(lambda x: x.reshape(batch), out)


def _n_links(lengths) -> int:
    """The number of links ``lengths`` gives: one per entry of a sequence (2 for a number or None)."""
    if not isinstance(lengths, (tuple, list, np.ndarray)) or (isinstance(lengths, np.ndarray) and lengths.ndim == 0):
        return 2
    n = len(lengths)
    if n < 2:
        raise ValueError(f"lengths must have at least 2 entries (one per link), got {lengths!r}")
    return n


def _orientation(orientation, offset, n):
    """``(mode, angle)``: ``(None, 0.0)``, ``("fixed", angle)`` or ``("tangent", offset)``."""
    if orientation is None:
        if _checks.is_concrete(offset) and float(np.asarray(offset)) != 0.0:
            raise ValueError(f"orientation_offset needs orientation='tangent', got orientation=None and "
                             f"orientation_offset={offset!r}")
        return None, 0.0
    if n < 3:
        raise ValueError(f"orientation needs an arm of n >= 3 links (a 2R arm has no freedom left for the tool "
                         f"angle), got orientation={orientation!r} with {n} links")
    if isinstance(orientation, str):
        _checks.check_choice("orientation", orientation, ("tangent",))
        value = _checks.as_real("orientation_offset", offset)
        _checks.check_finite("orientation_offset", value)
        return "tangent", value
    value = _checks.as_real("orientation", orientation)
    _checks.check_finite("orientation", value)
    if float(np.asarray(offset)) != 0.0:
        raise ValueError(f"orientation_offset goes with orientation='tangent', got orientation={orientation!r} "
                         f"(a fixed angle) and orientation_offset={offset!r}")
    return "fixed", value


def _limits(limits, n: int = 2) -> tuple[np.ndarray, tuple[bool, ...]]:
    if limits is None:
        limits = (None,) * n
    if not isinstance(limits, (tuple, list)) or len(limits) != n:
        raise ValueError(f"limits must be None or {n} entries (one per joint), each None or (q_min, q_max), got "
                         f"{limits!r}")
    rows, limited = [], []
    for i, row in enumerate(limits):
        if row is None:
            rows.append((-np.pi, np.pi))
            limited.append(False)
            continue
        arr = _checks.as_float_array(f"limits[{i}]", row)
        if arr.shape != (2,):
            raise ValueError(f"limits[{i}] must be (q_min, q_max) or None, got {row!r}")
        _checks.check_finite(f"limits[{i}]", arr)
        if arr[0] > arr[1]:
            raise ValueError(f"limits[{i}]: q_min must not exceed q_max, got {arr.tolist()}")
        rows.append(tuple(arr))
        limited.append(bool(arr[1] - arr[0] < 2 * np.pi))  # a full turn or more never binds
    return np.array(rows, np.float64), tuple(limited)


#: The 2R arm at the origin with free joints and no obstacles (the fast path's configuration).
_FREE_ARM = ArmSpace()

#: The per-sample status codes of :func:`sample_status`, by code.
STATUS_NAMES = ("feasible", "unreachable", "joint limit", "collision")


@jax.jit
def _status(problem, design):
    """The terms of one full design and, on the branch they score, each sample's status code, the
    joints and the samples."""
    space = problem.space
    terms = problem.terms(space.from_design(design))
    points = jnp.asarray(problem.task.sample(problem.n_points), design.dtype)
    per_branch = []
    for down in {"up": (False,), "down": (True,), "best": (False, True)}[space.branch]:
        reach, limits, free, _ = sample_feasibility(space, design, points, None, None, down)
        code = jnp.where(reach < 0.5, 1, jnp.where(limits < 0.5, 2, jnp.where(free < 0.5, 3, 0)))
        per_branch.append((code, postures(design, points, down)[1]))
    code, joints = per_branch[-1]
    if len(per_branch) == 2:
        code, joints = (jnp.where(terms.branch_down > 0.5, v, u) for u, v in zip(*per_branch))
    return terms, code, joints, points


def sample_status(problem, design) -> dict:
    """What happens at each path sample of ``problem`` for one full design ``(7,)`` (float64).

    Returns a dict of NumPy arrays: ``points`` ``(N, 2)`` (the task's samples, world frame),
    ``joints`` ``(N, 3, 2)`` (base, elbow, tip) on the branch the problem scores (for ``"best"``,
    the one :meth:`~jaxmorph.problem.Problem.terms` picks), ``status`` ``(N,)`` codes of
    :data:`STATUS_NAMES` (0 feasible, 1 unreachable, 2 joint limit, 3 collision: the first test a
    sample fails, as the terms count it; exact tests, no temperature) and ``down`` (bool).
    """
    space = problem.space
    if not isinstance(space, ArmSpace):
        raise TypeError(f"problem must have an ArmSpace, got {type(space).__name__}")
    design = _checks.as_float_array("design", design)
    names = space.design_names
    if design.shape != (len(names),):
        raise ValueError(f"design must be a full design {names} of shape ({len(names)},), got shape {design.shape}")
    _checks.check_finite("design", design)
    fixed = np.setdiff1d(np.arange(len(names)), space.free)
    if not np.allclose(design[fixed], space.low[fixed], rtol=0, atol=1e-9):
        raise ValueError(f"design: its fixed entries {[names[i] for i in fixed]} must be the space's "
                         f"{space.low[fixed].tolist()}, got {design[fixed].tolist()}")
    if space.n >= 3:
        return _NLINK["sample_status"](problem, design)
    with jax.enable_x64(True):
        terms, code, joints, points = _status(problem, jnp.asarray(design))
        return dict(points=np.asarray(points, np.float64), joints=np.asarray(joints, np.float64),
                    status=np.asarray(code, np.int64), down=bool(terms.branch_down > 0.5))


def free_arm_terms(design, problem) -> CellTerms:
    """:class:`CellTerms`, criteria included, of the paper's designs ``(..., 3)`` = (L1, L2,
    theta2) for ``problem``: the 2R arm at the origin with free joints and no obstacles, the
    pipeline an :class:`~jaxmorph.spaces.BoxSpace` problem with criteria uses. A non-finite
    theta2 makes the design invalid (NaN terms), as in the paper's reward."""
    design = jnp.asarray(design)
    dtype = jnp.result_type(design, float)
    design = design.astype(dtype)
    l1 = jnp.where(jnp.isfinite(design[..., 2]), design[..., 0], jnp.nan)
    zeros = jnp.zeros(design.shape[:-1] + (5,), dtype)
    full = jnp.concatenate([l1[..., None], design[..., 1:2], zeros], -1)
    return _FREE_ARM.problem_terms(full, problem)
