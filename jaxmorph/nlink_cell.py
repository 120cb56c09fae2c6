"""An arm of n >= 3 links in a work cell: the pipeline behind ``jm.ArmSpace(lengths=<n entries>)``.

:class:`~jaxmorph.cell.ArmSpace` with three or more lengths dispatches here; its design is the
vector ``(L1..Ln, base_x, base_y, base_angle, offset1..offsetn)`` (:func:`design_names`), each
entry fixed or a bounded design variable, as for 2R. Joint ``i`` turns link ``i`` by
``theta_i = q_i + offset_i`` relative to link ``i - 1`` (link 1 relative to the base's x axis,
which the base angle turns); a joint limit ``[q_min, q_max]`` bounds ``q_i``.

**Per sample** of the task (world points, turned into the base frame, and, with an orientation,
the tool angle the last link must hold):

1. *inside the reachable set* of the free arm: the annulus ``[max(0, max L - others), sum L]``
   (:func:`jaxmorph.arms.annulus`); with an orientation, the *wrist* (the target moved back by
   ``Ln`` along the tool direction) inside the annulus of links 1..n-1;
2. *solved*: the joint-limited IK below ends within ``tol * sum L`` of the target (position, and
   the tool angle's error times ``rotation_length``); its posture is within every limit by
   construction;
3. *collision free*: every link capsule keeps ``radius + clearance`` from every obstacle, and
   every pair of non-adjacent links (``|i - j| >= 2``) keeps ``2 radius + clearance`` between their
   segments (self-collision; adjacent links share a joint and are left to the joint limits).

A sample outside the reachable set, or not solved with no limited joint resting on a limit, is lost
as *unreachable*; one inside it that is not solved while a limited joint rests on a limit is lost
to the *joint limit*; a solved one that collides, to *collision*; so ``lost_unreachable +
lost_joint_limit + lost_collision = 1 - coverage``, as :class:`~jaxmorph.cell.CellTerms` for 2R.

**Joint-limited DLS** (:func:`inverse_kinematics`). Each iteration is the damped least-squares
step of :mod:`jaxmorph.arms` (damping ``|e|^2 / 2 + (damping sum L)^2``, the null-space
manipulability gradient while ``n`` exceeds the task's rows, ``max_step`` per joint) as a
*projected active-set step*: the unconstrained step is computed; every limited joint resting on a
bound whose step points out of its range is frozen (its Jacobian column removed); the step is
recomputed for the other joints, and the posture is clipped to the limits. A frozen joint leaves
the active set as soon as its step points back inside. This was chosen over plain clamping (clip
after an unconstrained step) and a log barrier: clamping keeps asking the frozen joint for motion
it cannot make, so the others get a step computed for a different arm (on 400 random targets posed
within the limits of a 4-link arm, each solved from the default start alone, the active set reached
98.2 % of them, 93.5 % with the tool angle; clamping 91.5 % and 88.5 %), and a barrier keeps every
joint strictly inside its range, so a target that needs a joint at its stop converges only to the
barrier's offset. Along a path the IK is warm-started from the previous
sample, in segments solved in parallel, exactly as :func:`jaxmorph.arms.inverse_kinematics`;
the first sample of a segment starts from the branch's posture (``"up"``: joints 2..n at
``-pi / n``, :func:`jaxmorph.arms.default_posture`; ``"down"``: at ``+pi / n``) projected into the
limits, and joint 1 is first turned toward the target (then clipped to its limit). A sample is
judged on the posture reached from its predecessor (the arm tracks the path; it does not jump to
another branch), so where a joint stops at its limit on the way, a sample that another branch could
reach counts as lost to the joint limit (docs/nlink.md measures it against the Robotics Toolbox's
global restarts).

*Derivatives*: the iterations carry none; one damped Gauss-Newton step from the solution, over the
joints not resting on a limit, does (the derivative of the minimum-norm posture correction, as in
:mod:`jaxmorph.arms`), and the posture is clipped to the limits after it, so gradients are finite
everywhere (tested) and a joint at its stop has zero derivative.

**Tool orientation** (``orientation`` of the ArmSpace): ``None`` (a position task), a fixed world
angle of the last link (radians), or ``"tangent"``: the path's direction of travel
(``task.tangents``) plus ``orientation_offset``. The IK and the Jacobian are then SE(2),
``(x, y, phi)`` with ``3 x n`` Jacobians, and the rotation row is weighted by the characteristic
length ``rotation_length`` (metres; default 0.1 m, a tool of 10 cm:
:func:`jaxmorph.criteria.scale_rotation`): the IK's error is ``(e_x, e_y, rotation_length e_phi)``
and the manipulability ``sqrt(det(J_s J_s^T))`` of the scaled Jacobian ``J_s`` (m^3).

**Terms** (:class:`~jaxmorph.cell.CellTerms`, same names as for 2R): ``w_bar`` the mean
manipulability (``sqrt(det(J J^T))``, m^2, or of ``J_s``, m^3) over the feasible samples and
``wn_bar = w_bar / w_max``, ``w_max`` the arm's largest manipulability over all postures (for a
position task :func:`jaxmorph.arms.max_manipulability`; with an orientation, the same fixed-start
ascent on ``log det(J_s J_s^T)``); the band (the task's radial extent about the base, on the free
arm's annulus), unreachability and length penalties are the paper's.

**Smooth feasibility** with the problem's temperature ``T`` (metres): the reachable-set test is the
2R reward's sigmoid of the annulus margins, *solved* is ``sigmoid((tol sum L - error) / T)`` (the
limited IK's residual is the joint limit's smooth penalty), and each capsule's clearance margin goes
through ``sigmoid(margin / T)``; their product tends to the exact tests as ``T -> 0`` (tested).

There is no radius fast path for n >= 3 cells: every sample is solved, even where the problem is
rotation invariant. The IK resolves the arm's redundancy by warm-starting each sample from the one
before it, so a sample's posture, and its manipulability, depends on the samples before it and not
only on its radius: the symmetry-compressed radii (what :class:`~jaxmorph.arms.NLinkSpace` solves
for the free n-link arm at the origin) reach other postures, with a mean manipulability up to
7e-3 apart on the paper's ellipse (``python benchmarks/nlink.py``), not the float32 agreement a
fast path must have.
"""

from __future__ import annotations

import numpy as np
import jax
import jax.numpy as jnp

from jaxmorph import arms, cell
from jaxmorph.arms import IKConfig, annulus
from jaxmorph.cell import CellTerms, _indicator, _seen_from
from jaxmorph.criteria import DIRECTIONAL, yoshikawa
from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH, max_at, safe_sqrt
from jaxmorph.reward import penalties, reach_indicator, reward_from_terms
from jaxmorph.scene import _crossing, _inv_len2, _seg_seg_sq
from jaxmorph.tasks import Points

__all__ = ["design_names", "forward_kinematics", "jacobian", "inverse_kinematics", "self_distances",
           "problem_terms", "sample_status"]


def design_names(n: int) -> tuple[str, ...]:
    """The entries of an n-link :class:`~jaxmorph.cell.ArmSpace` design, in order (for n = 2,
    :data:`jaxmorph.cell.DESIGN_NAMES`)."""
    return (tuple(f"L{i + 1}" for i in range(n)) + ("base_x", "base_y", "base_angle")
            + tuple(f"offset{i + 1}" for i in range(n)))


def _split(design, n):
    return design[:n], design[n:n + 2], design[n + 2], design[n + 3:2 * n + 3]


def _rot(c, s, x, y):
    return c * x - s * y, s * x + c * y


# ------------------------------------------------------------------------------------------------
# Kinematics of one arm in its base frame (theta: relative physical angles, q + offsets).
# ------------------------------------------------------------------------------------------------


def _joints_base(lengths, theta):
    """Joint positions ``(n + 1, 2)`` in the base frame (the base first, the tip last) and the
    absolute link angles ``(n,)``."""
    a = jnp.cumsum(theta)
    links = jnp.stack([lengths * jnp.cos(a), lengths * jnp.sin(a)], -1)
    return jnp.concatenate([jnp.zeros((1, 2), links.dtype), jnp.cumsum(links, 0)]), a


def _jac_base(joints, rows):
    """The Jacobian ``(rows, n)`` of the tip (and the tool angle) from the joint positions: column
    ``i`` is ``perp(tip - joint_i)`` (and 1)."""
    r = joints[-1] - joints[:-1]
    cols = [-r[:, 1], r[:, 0]]
    if rows == 3:
        cols.append(jnp.ones_like(r[:, 0]))
    return jnp.stack(cols)


def _wrap(x):
    return jnp.mod(x + jnp.pi, 2 * jnp.pi) - jnp.pi


def forward_kinematics(design, q):
    """World joint positions ``(..., n + 1, 2)`` (base first, tip last) and the world tool angle
    ``(...)`` (the last link's direction) of one n-link design ``(2n + 3,)`` at joint variables
    ``q`` ``(..., n)`` (offsets not included)."""
    design, q = jnp.asarray(design), jnp.asarray(q)
    n = q.shape[-1]
    lengths, base, angle, offsets = _split(design, n)

    def one(qi):
        joints, a = _joints_base(lengths, qi + offsets)
        x, y = _rot(jnp.cos(angle), jnp.sin(angle), joints[:, 0], joints[:, 1])
        return jnp.stack([x + base[0], y + base[1]], -1), a[-1] + angle

    return jnp.vectorize(one, signature="(n)->(k,d),()")(q)


def jacobian(design, q, rows: int = 3):
    """The world-frame Jacobian ``(..., rows, n)`` of the tip position (and, for ``rows = 3``, the
    tool angle: SE(2)) with respect to the joint variables ``q`` ``(..., n)``."""
    design, q = jnp.asarray(design), jnp.asarray(q)
    n = q.shape[-1]
    lengths, _, angle, offsets = _split(design, n)
    c, s = jnp.cos(angle), jnp.sin(angle)

    def one(qi):
        j = _jac_base(_joints_base(lengths, qi + offsets)[0], rows)
        x, y = _rot(c, s, j[0], j[1])
        return jnp.concatenate([jnp.stack([x, y]), j[2:]])

    return jnp.vectorize(one, signature="(n)->(r,n)")(q)


# ------------------------------------------------------------------------------------------------
# Joint-limited DLS (module doc).
# ------------------------------------------------------------------------------------------------


def _inv_spd(a):
    """Inverse of small SPD matrices ``(m, m)``, m in (2, 3), by cofactors."""
    if a.shape[-1] == 2:
        return jnp.stack([jnp.stack([a[1, 1], -a[0, 1]]), jnp.stack([-a[1, 0], a[0, 0]])]) / (
            a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])
    c = jnp.stack([jnp.cross(a[1], a[2]), jnp.cross(a[2], a[0]), jnp.cross(a[0], a[1])])
    return c.T / jnp.dot(a[0], c[0])


def _errors(lengths, theta, target, ell, rows):
    """Scaled Jacobian ``(rows, n)``, the error ``(rows,)`` (metres) and the joint positions."""
    joints, a = _joints_base(lengths, theta)
    j = _jac_base(joints, rows)
    e = target[:2] - joints[-1]
    if rows == 3:
        j = j.at[2].multiply(ell)
        e = jnp.concatenate([e, (ell * _wrap(target[2] - a[-1]))[None]])
    return j, e, joints


def _det(m):
    """Determinant of a small symmetric matrix ``(m, m)``, m in (2, 3)."""
    if m.shape[-1] == 2:
        return m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return jnp.dot(m[0], jnp.cross(m[1], m[2]))


def _grad_det3(lengths, theta, j):
    """``d det(J_s J_s^T) / dq`` for the scaled SE(2) Jacobian ``J_s`` ``(3, n)`` in closed form: as
    :func:`jaxmorph.arms._grad_det` (``dJ[:2, i] / dq_k = -R_max(i, k)``; the rotation row is
    constant), with ``d det(M) = 2 tr(adj(M) J dJ^T)``."""
    a = jnp.cumsum(theta)
    links = lengths[:, None] * jnp.stack([jnp.cos(a), jnp.sin(a)], -1)
    r = jnp.cumsum(links[::-1], 0)[::-1]  # R_i = sum_{m >= i} link_m
    m = j @ j.T
    adj = jnp.stack([jnp.cross(m[1], m[2]), jnp.cross(m[2], m[0]), jnp.cross(m[0], m[1])])  # symmetric
    g = (adj @ j)[:2]
    n = theta.shape[0]
    idx = np.maximum(np.arange(n)[:, None], np.arange(n)[None, :])
    return -2.0 * jnp.einsum("ai,kia->k", g, r[idx])


def _h(lengths, theta, ell, rows, p2):
    j = _jac_base(_joints_base(lengths, theta)[0], rows)
    if rows == 3:
        j = j.at[2].multiply(ell)
    return _det(j @ j.T) / p2


class _Arm:
    """What the IK needs of one arm (traced arrays and static settings)."""

    def __init__(self, lengths, offsets, lo, hi, limited, rows, ell, cfg: IKConfig):
        self.lengths, self.offsets, self.lo, self.hi = lengths, offsets, lo, hi
        self.limited = np.asarray(limited, bool)
        self.rows, self.ell, self.cfg = rows, ell, cfg
        self.scale = jnp.sum(lengths)
        self.floor = (cfg.damping * self.scale) ** 2
        n = lengths.shape[0]
        p = arms._pair_sum(lengths)
        self.p2 = p * p * (ell * ell * n if rows == 3 else 1.0)
        self.null = bool(cfg.null_gain) and n > rows

    def clip(self, q):
        return jnp.where(self.limited, jnp.clip(q, self.lo, self.hi), q)

    def at_limit(self, q):
        return self.limited & ((q <= self.lo) | (q >= self.hi))

    def step_dir(self, q, target, null_gain):
        """The active-set DLS step at ``q``."""
        j, e, _ = _errors(self.lengths, q + self.offsets, target, self.ell, self.rows)
        lam2 = 0.5 * jnp.sum(e * e) + self.floor
        eye = jnp.eye(self.rows, dtype=q.dtype)
        g = None
        if self.null and self.rows == 2:  # the closed form of jaxmorph.arms
            g = arms._grad_det(self.lengths, q + self.offsets, j) / self.p2
        elif self.null:
            g = _grad_det3(self.lengths, q + self.offsets, j) / self.p2

        def direction(free):
            jm = j * free
            inv = _inv_spd(jm @ jm.T + lam2 * eye)
            dq = jm.T @ (inv @ e)
            if g is not None:
                gm = g * free
                dq = dq + null_gain * (gm - jm.T @ (inv @ (jm @ gm)))
            return dq * free

        dq = direction(jnp.ones_like(q))
        if not self.limited.any():
            return dq
        out = (self.limited & (q <= self.lo) & (dq < 0)) | (self.limited & (q >= self.hi) & (dq > 0))
        return direction(jnp.where(out, 0.0, 1.0).astype(q.dtype))

    def aim(self, q, target):
        tip = _joints_base(self.lengths, q + self.offsets)[0][-1]
        turn = arms._safe_angle(target[:2]) - arms._safe_angle(tip)
        return self.clip(q.at[0].add(turn))

    def solve(self, q, target, n_iter):
        cfg = self.cfg

        def body(t, q):
            gain = jnp.where(t < n_iter - cfg.polish, jnp.asarray(cfg.null_gain, q.dtype), 0.0)
            dq = self.step_dir(q, target, gain)
            return self.clip(q + jnp.clip(dq, -cfg.max_step, cfg.max_step))

        return jax.lax.fori_loop(0, n_iter, body, self.aim(q, target))

    def gauss_newton(self, q, target):
        """One damped Gauss-Newton step over the joints not resting on a limit, then clipped."""
        j, e, _ = _errors(self.lengths, q + self.offsets, target, self.ell, self.rows)
        free = jnp.where(self.at_limit(q), 0.0, 1.0).astype(q.dtype)
        jm = j * free
        inv = _inv_spd(jm @ jm.T + (0.5 * jnp.sum(e * e) + self.floor) * jnp.eye(self.rows, dtype=q.dtype))
        return self.clip(q + free * (jm.T @ (inv @ e)))


def _project_start(q, lo, hi, limited):
    """A start posture inside the limits: each limited joint's angle taken modulo a turn into its
    range when it fits, else the nearer bound (on the circle)."""
    w = lo + jnp.mod(q - lo, 2 * jnp.pi)
    near = jnp.where(w - hi < lo + 2 * jnp.pi - w, hi, lo)
    return jnp.where(np.asarray(limited), jnp.where(w <= hi, w, near), q)


def _ik_path(arm: _Arm, targets, start):
    """Joint variables ``(M, n)`` along targets ``(M, rows)`` in the base frame (module doc)."""
    cfg = arm.cfg
    m, k = targets.shape
    s = max(1, min(cfg.segment, m))
    g = -(-m // s)
    pad = g * s - m
    pts = jnp.concatenate([targets, jnp.broadcast_to(targets[-1:], (pad, k))]) if pad else targets
    pts = pts.reshape(g, s, k)
    reps = max(1, -(-cfg.first_iters // cfg.iters))
    fixed = jax.lax.stop_gradient((arm.lengths, arm.offsets, arm.lo, arm.hi, arm.ell, pts, start))
    fa = _Arm(*fixed[:4], arm.limited, arm.rows, fixed[4], cfg)

    def segment(seg):
        seq = jnp.concatenate([jnp.broadcast_to(seg[:1], (reps, k)), seg[1:]])

        def step(q, target):
            q = fa.solve(q, target, cfg.iters)
            return q, q

        return jax.lax.scan(step, fixed[6], seq)[1][reps - 1:]

    q = jax.lax.stop_gradient(jax.vmap(segment)(fixed[5]).reshape(g * s, -1)[:m])
    return jax.vmap(arm.gauss_newton)(q, targets)


def _limit_rows(limits, limited, n, dtype):
    lim = jnp.reshape(jnp.asarray(limits, dtype), (n, 2))
    return lim[:, 0], lim[:, 1], tuple(bool(x) for x in limited)


def inverse_kinematics(design, targets, limits=None, start=None, rotation_length: float = 0.1,
                       config: IKConfig = IKConfig()):
    """Joint-limited DLS IK of one n-link design ``(2n + 3,)`` (see :func:`design_names`) along
    world targets ``(M, 2)`` (positions) or ``(M, 3)`` (positions and world tool angles), in path
    order (warm starts follow it).

    Args:
      limits: ``(n, 2)`` rows ``[q_min, q_max]`` (a row spanning a full turn or more is free), or
        ``None`` (every joint free).
      start: ``(n,)`` start joint variables (default: the elbow-up posture of the module doc).
      rotation_length: the characteristic length weighting the tool angle's error (metres).
      config: :class:`~jaxmorph.arms.IKConfig`.

    Returns:
      ``(q, error)``: joint variables ``(M, n)`` (offsets not included), within the limits, and the
      final error ``(M,)`` in metres (position, and ``rotation_length`` times the angle error).
    """
    design = jnp.asarray(design)
    dtype = jnp.result_type(design, float)
    design = design.astype(dtype)
    n = (design.shape[-1] - 3) // 2
    if design.ndim != 1 or design.shape[0] != 2 * n + 3 or n < 2:
        raise ValueError(f"design must be one n-link design (2n + 3,), got shape {design.shape}")
    targets = jnp.asarray(targets, dtype)
    if targets.ndim != 2 or targets.shape[-1] not in (2, 3):
        raise ValueError(f"targets must have shape (M, 2) or (M, 3), got {targets.shape}")
    if limits is None:
        limits = np.tile([-np.pi, np.pi], (n, 1))
        limited = (False,) * n
    else:
        limits = np.asarray(limits, np.float64)
        if limits.shape != (n, 2):
            raise ValueError(f"limits must have shape ({n}, 2), got {limits.shape}")
        limited = tuple(bool(x) for x in limits[:, 1] - limits[:, 0] < 2 * np.pi)
    lo, hi, limited = _limit_rows(limits, limited, n, dtype)
    lengths, base, angle, offsets = _split(design, n)
    local = _to_base(targets, base, angle)
    rows = targets.shape[-1]
    arm = _Arm(lengths, offsets, lo, hi, limited, rows, jnp.asarray(rotation_length, dtype), config)
    if start is None:
        start = arms.default_posture(n, dtype) - offsets
    start = _project_start(jnp.asarray(start, dtype), lo, hi, limited)
    q = _ik_path(arm, local, start)
    err = jax.vmap(lambda qi, t: jnp.linalg.norm(_errors(lengths, qi + offsets, t, arm.ell, rows)[1]))(q, local)
    return q, err


def _to_base(targets, base, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    x, y = _rot(c, -s, targets[:, 0] - base[0], targets[:, 1] - base[1])
    cols = [x, y] + ([_wrap(targets[:, 2] - angle)] if targets.shape[-1] == 3 else [])
    return jnp.stack(cols, -1)


# ------------------------------------------------------------------------------------------------
# Self-collision.
# ------------------------------------------------------------------------------------------------


def _pairs(n):
    return np.array([(i, j) for i in range(n) for j in range(i + 2, n)], np.int64).reshape(-1, 2)


def _signed_seg_seg(ax, ay, bx, by, cx, cy, dx, dy):
    """Signed distance between segments: the distance when they do not cross, minus the least
    endpoint-to-segment distance when they do (continuous: it is 0 when they touch)."""
    d = safe_sqrt(_seg_seg_sq(ax, ay, bx, by, cx, cy, dx, dy, _inv_len2(bx - ax, by - ay), _inv_len2(dx - cx, dy - cy)))
    return jnp.where(_crossing(ax, ay, bx, by, cx, cy, dx, dy), -d, d)


def self_distances(joints):
    """Signed segment distances ``(..., P)`` between the non-adjacent links of postures given by
    their joint positions ``(..., n + 1, 2)``, for the pairs ``(i, j)``, ``j >= i + 2``, in
    lexicographic order (module doc); ``P = (n - 1)(n - 2) / 2``."""
    joints = jnp.asarray(joints)
    p = _pairs(joints.shape[-2] - 1)
    if not len(p):
        return jnp.zeros(joints.shape[:-2] + (0,), joints.dtype)
    x, y = joints[..., 0], joints[..., 1]
    i, j = p[:, 0], p[:, 1]
    return _signed_seg_seg(x[..., i], y[..., i], x[..., i + 1], y[..., i + 1], x[..., j], y[..., j],
                           x[..., j + 1], y[..., j + 1])


# ------------------------------------------------------------------------------------------------
# Terms.
# ------------------------------------------------------------------------------------------------


def _max_w_se2(lengths, ell, iters: int = 80):
    """``w_max`` of the scaled SE(2) Jacobian: the best of three fixed-start ascents on
    ``log det(J_s J_s^T)`` (the starts of :func:`jaxmorph.arms.max_manipulability`); its
    gradient by the envelope theorem."""
    n = lengths.shape[0]
    dtype = lengths.dtype
    signs = (-1.0) ** np.arange(n - 1)
    starts = jnp.asarray(np.stack([np.r_[0, np.full(n - 1, -np.pi / n)], np.r_[0, np.full(n - 1, -np.pi / 2)],
                                   np.r_[0, -np.pi / 2 * signs]]), dtype)
    fl, fe = jax.lax.stop_gradient((lengths, ell))

    def ascend(q):
        def body(_, q):
            j = _jac_base(_joints_base(fl, q)[0], 3).at[2].multiply(fe)
            g = _grad_det3(fl, q, j) / jnp.maximum(_det(j @ j.T), jnp.finfo(dtype).tiny)  # d log det
            return q + jnp.clip(0.2 * g.at[0].set(0.0), -0.3, 0.3)

        return jax.lax.fori_loop(0, iters, body, q)

    qs = jax.vmap(ascend)(starts)
    return max_at(jax.vmap(lambda q: safe_sqrt(_h(lengths, q, ell, 3, 1.0)))(qs))


def _limits_of(space, dtype):
    return _limit_rows(space.limits, space.limited, space.n, dtype)


def _terms1(space, design, targets_w, weight, band, msr, weights, temperature, start_sign, criteria, tangents):
    """The terms of one design at world targets ``(M, 2 | 3)``."""
    n, dtype = space.n, design.dtype
    lengths = design[:n]
    valid = jnp.all((lengths >= MIN_LENGTH) & (lengths <= MAX_LENGTH)) & jnp.all(jnp.isfinite(design))
    default = jnp.concatenate([jnp.full((n,), 0.1, dtype), jnp.zeros((n + 3,), dtype)])
    safe = jnp.where(valid, design, default)
    lengths, base, angle, offsets = _split(safe, n)
    lo, hi, limited = _limits_of(space, dtype)
    rows = targets_w.shape[-1]
    ell = jnp.asarray(space.rotation_length, dtype)
    arm = _Arm(lengths, offsets, lo, hi, limited, rows, ell, space.ik)
    local = _to_base(targets_w, base, angle)
    start = jnp.concatenate([jnp.zeros((1,), dtype), jnp.full((n - 1,), start_sign * np.pi / n, dtype)]) - offsets
    q = _ik_path(arm, local, _project_start(start, lo, hi, limited))

    # 1. inside the free arm's reachable set
    rmin, rmax = annulus(lengths)
    if rows == 3:  # the wrist, Ln back along the tool
        wx = local[:, 0] - lengths[-1] * jnp.cos(local[:, 2])
        wy = local[:, 1] - lengths[-1] * jnp.sin(local[:, 2])
        r2 = wx * wx + wy * wy
        reach = reach_indicator(r2, *annulus(lengths[:-1]), temperature)
    else:
        r2 = local[:, 0] ** 2 + local[:, 1] ** 2
        reach = reach_indicator(r2, rmin, rmax, temperature)
    # 2. solved by the limited IK
    jac, e, joints = jax.vmap(lambda qi, t: _errors(lengths, qi + offsets, t, ell, rows))(q, local)
    err = safe_sqrt(jnp.sum(e * e, -1))
    solved = _indicator(space.ik.tol * rmax - err, temperature)
    at_limit = jnp.any(jax.vmap(arm.at_limit)(q), -1).astype(dtype)
    # 3. collision free: obstacles and non-adjacent links
    need = space.radius + space.scene.clearance
    x, y = joints[..., 0], joints[..., 1]
    c, s = jnp.cos(angle), jnp.sin(angle)
    xw, yw = _rot(c, s, x, y)
    xw, yw = xw + base[0], yw + base[1]
    free = jnp.ones_like(err)
    if space.scene.obstacles:
        for dist in space.scene.distances_xy(xw[:, :-1], yw[:, :-1], xw[:, 1:], yw[:, 1:]):
            free = free * jnp.prod(_indicator(dist - need, temperature), -1)
    if n >= 3:
        sd = self_distances(joints)
        free = free * jnp.prod(_indicator(sd - (need + space.radius), temperature), -1)
    feasible = reach * solved * free

    n_total = jnp.sum(weight)

    def share(v):
        return jnp.sum(v * weight) / n_total

    n_feas = jnp.sum(feasible * weight)
    w = yoshikawa(jac)
    w_bar = jnp.sum(feasible * weight * w) / jnp.maximum(n_feas, 1.0)
    w_max = _max_w_se2(lengths, ell) if rows == 3 else arms.max_manipulability(lengths)
    coverage = n_feas / n_total
    band_pen, unr, length = penalties(rmin, rmax, band, coverage, weights)
    unsolved = reach * (1 - solved)
    values = dict(
        coverage=coverage, w_bar=w_bar, wn_bar=w_bar / w_max, band_penalty=band_pen, unreach_penalty=unr,
        length_penalty=length, n_reach=n_feas, r_min=rmin, r_max=rmax, mean_sq_radius=jnp.asarray(msr, dtype),
        lost_unreachable=share(1 - reach + unsolved * (1 - at_limit)), lost_joint_limit=share(unsolved * at_limit),
        lost_collision=share(reach * solved * (1 - free)), branch_down=jnp.asarray(float(start_sign > 0), dtype),
    )
    nan = jnp.asarray(jnp.nan, dtype)
    extra = {}
    if criteria:
        if tangents is not None:  # into the base frame (the Jacobians' frame)
            u = jnp.stack(_rot(c, -s, tangents[:, 0], tangents[:, 1]), -1)
            if rows == 3:
                u = jnp.concatenate([u, jnp.zeros_like(u[:, :1])], -1)
        else:
            u = None
        extra = {cr.name: jnp.where(valid, cr.evaluate(jac, weight, feasible, u), nan) for cr in criteria}
    status = (reach, solved, at_limit, free, q, xw, yw)
    return CellTerms(**{k: jnp.where(valid, v, nan) for k, v in values.items()}, criteria=extra), status


def _targets(space, task, n_points, dtype):
    """World targets ``(M, 2 | 3)``, the sample weights and the tangents (or None)."""
    pts = jnp.asarray(task.sample(n_points), dtype)
    weight = task.sample_weights(dtype) if isinstance(task, Points) else jnp.ones(pts.shape[:1], dtype)
    tangents = None
    if space.orientation == "tangent":
        tangents = jnp.asarray(task.tangents(n_points), dtype)
        phi = jnp.arctan2(tangents[:, 1], tangents[:, 0]) + space.tool_angle
        pts = jnp.concatenate([pts, phi[:, None]], -1)
    elif space.orientation == "fixed":
        pts = jnp.concatenate([pts, jnp.full(pts.shape[:1] + (1,), space.tool_angle, dtype)], -1)
    return pts, weight, tangents


def _branches(space):
    return {"up": (-1.0,), "down": (1.0,), "best": (-1.0, 1.0)}[space.branch]


def _evaluate(space, problem, flat):
    """Terms ``(k,)`` of designs ``(k, 2n + 3)`` and each sample's status on the branch they score:
    codes ``(k, M)`` (:data:`jaxmorph.cell.STATUS_NAMES`, exact tests), world joints
    ``(k, M, n + 1, 2)`` and joint variables ``(k, M, n)``."""
    task = problem.task
    if tuple(task.batch_shape) != ():
        raise ValueError(f"an ArmSpace problem scores one task, but the task is a batch (shape {task.batch_shape})")
    if problem.dynamics is not None:
        raise ValueError("dynamics are not available for an ArmSpace of n >= 3 links (use NLinkSpace or a 2R ArmSpace)")
    dtype = flat.dtype
    criteria = problem.criteria
    directional = any(c.measure in DIRECTIONAL for c in criteria)
    targets, weight, tangents = _targets(space, task, problem.n_points, dtype)
    if directional and tangents is None:
        tangents = jnp.asarray(task.tangents(problem.n_points), dtype)
    targets = jax.lax.optimization_barrier(targets)
    n = space.n
    fixed_base = not {n, n + 1} & set(space.free)
    seen = _seen_from(task, jnp.asarray(space.low[n:n + 2], dtype)) if fixed_base else None
    results = []
    for sign in _branches(space):
        def one(d, sign=sign):
            view = seen if seen is not None else _seen_from(task, d[n:n + 2])
            terms, (reach, solved, at_limit, free, q, xw, yw) = _terms1(
                space, d, targets, weight, view.band(), view.mean_sq_radius(), problem.weights, problem.temperature,
                sign, criteria, tangents)
            code = jnp.where(reach < 0.5, 1, jnp.where(solved < 0.5, jnp.where(at_limit > 0.5, 2, 1),
                                                       jnp.where(free < 0.5, 3, 0)))
            return terms, (code, jnp.stack([xw, yw], -1), q)
        results.append(jax.vmap(one)(flat))
    out = results[0]
    if len(results) == 2:
        r_up, r_down = (jnp.nan_to_num(reward_from_terms(t[0], problem.kind), nan=-jnp.inf) for t in results)
        pick = r_down > r_up

        def choose(u, v):
            return jnp.where(pick.reshape(pick.shape + (1,) * (u.ndim - 1)), v, u)

        out = jax.tree_util.tree_map(choose, results[0], results[1])
    return out


def problem_terms(space, design, problem):
    """:class:`~jaxmorph.cell.CellTerms` of designs ``(..., 2n + 3)`` for ``problem`` (the
    :meth:`ArmSpace.problem_terms <jaxmorph.cell.ArmSpace.problem_terms>` of n >= 3 links)."""
    design = jnp.asarray(design)
    dtype = jnp.result_type(design, float)
    design = design.astype(dtype)
    batch = design.shape[:-1]
    terms = _evaluate(space, problem, design.reshape((-1, design.shape[-1])))[0]
    return jax.tree_util.tree_map(lambda x: x.reshape(batch), terms)


@jax.jit
def _status(problem, design):
    """Terms, status codes, world joints, the samples and the joint variables of one design."""
    terms, (code, joints, q) = _evaluate(problem.space, problem, design[None])
    points = _targets(problem.space, problem.task, problem.n_points, design.dtype)[0][:, :2]
    return jax.tree_util.tree_map(lambda x: x[0], terms), code[0], joints[0], points, q[0]


def sample_status(problem, design) -> dict:
    """What happens at each sample of an n-link cell ``problem`` for one full design ``(2n + 3,)``
    (float64): ``points`` ``(N, 2)``, ``joints`` ``(N, n + 1, 2)`` (base to tip, world frame),
    ``angles`` ``(N, n)`` (the joint variables), ``status`` ``(N,)`` codes of
    :data:`jaxmorph.cell.STATUS_NAMES` (exact tests) and ``down`` (the branch scored)."""
    with jax.enable_x64(True):
        terms, code, joints, points, q = _status(problem, jnp.asarray(design, jnp.float64))
        return dict(points=np.asarray(points, np.float64), joints=np.asarray(joints, np.float64),
                    angles=np.asarray(q, np.float64), status=np.asarray(code, np.int64),
                    down=bool(terms.branch_down > 0.5))


def _ik_config(ik):
    ik = IKConfig() if ik is None else ik
    if not isinstance(ik, IKConfig):
        raise TypeError(f"ik must be a jaxmorph.arms.IKConfig or None, got {ik!r}")
    return ik


cell._NLINK.update(problem_terms=problem_terms, sample_status=sample_status, design_names=design_names,
                   ik_config=_ik_config)
