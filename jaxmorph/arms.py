"""Planar n-link arms: forward kinematics, the Jacobian, manipulability, damped-least-squares IK,
the paper's reward terms for n links, and a design space that plugs them into :class:`Problem`.

Conventions: ``lengths`` ``(n,)`` = (L1, ..., Ln) in metres; ``angles`` ``(n,)`` are relative joint
angles (joint ``i`` turns link ``i`` relative to link ``i - 1``; link 1 relative to the base x axis);
optional joint ``offsets`` ``(n,)`` are added to the joint variables (the arm's zero posture), so
``forward_kinematics(L, q, o) == forward_kinematics(L, q + o)``. For n = 2 these are exactly the
conventions of :mod:`jaxmorph.kinematics`.

**Reachable set.** An n-link arm with free joints reaches exactly the annulus
``r_min <= |p| <= r_max`` with ``r_max = sum L`` and ``r_min = max(0, max L - (sum of the others))``
(= ``|L1 - L2|`` for n = 2). A path sample outside it is unreachable by construction; one inside it
is reachable when the IK below brings the tip within ``tol * sum L`` of it (failures are counted as
unreachable, never silently scored).

**Inverse kinematics** (:func:`inverse_kinematics`). Damped least squares with a fixed iteration
count, so it compiles into one ``jit``::

    e  = p_target - fk(q)                         # position error, metres
    A  = J J^T + lambda^2 I,  lambda^2 = |e|^2 / 2 + (damping * sum L)^2   (Levenberg-Marquardt)
    dq = J^T A^-1 e  +  gain * (I - J^T A^-1 J) grad_q h(q),   h = det(J J^T) / P^2
    P  = sum_{i<j} L_i L_j                         (a fixed scale: h is dimensionless)
    q  = q + clip(dq, -max_step, max_step)

*Redundancy resolution*: for n > 2 the task leaves an (n - 2)-dimensional self-motion; the second
term is a gradient step on the squared normalised manipulability ``h`` projected on the (damped)
null space of ``J``, so among the configurations reaching a point the IK drifts toward one of
higher manipulability (Liegeois' gradient projection). The last ``polish`` iterations drop it and
do plain DLS, so the position converges without the secondary objective pulling. The damping grows
with the error (large steps far away) and vanishes near convergence but for a small floor that keeps
``A`` invertible at singular postures. For n = 2 the null space is empty and the iteration converges
to the elbow-up solution of the closed form from the default start (elbow at -90 deg).

*Derivatives*: the iterations carry none (their inputs are held fixed); one damped Gauss-Newton
step from the solution, ``q + J^+ (p - fk(q))``, does: its value is the solution's (to the IK
tolerance) and its derivative is that of the minimum-norm posture correction keeping the tip on the
target, ``dq/dL = -J^+ dfk/dL`` (for n = 2, the closed form's implicit derivative; tested). Cheaper
to compile and run than differentiating the unrolled loop, and finite everywhere.

*Along the path*: path points are split into contiguous segments of ``segment`` points; segments are
solved in parallel (``vmap``), and within a segment points are solved in path order (``lax.scan``),
each warm-started from the previous point's solution (``iters`` iterations), the first from the
start posture (``first_iters`` iterations). Every start is first turned about the base so that its
tip points at the target (joint 1 is free: the problem is rotation invariant).

**Reward.** The reward of a planar arm depends on the path only through the sample radii (joint 1
rotates any configuration onto any point of the same radius, with the same manipulability), so the
IK is solved for targets ``(r_k, 0)`` in path order, with the task's symmetry-compressed radii and
their multiplicities, exactly like the 2R reward. The terms are the 2R reward's
(:class:`~jaxmorph.reward.Terms`, same names, same hybrid formula):

* ``coverage = N_reach / N``; ``w_k = sqrt(det(J J^T))`` at the IK solution; ``w_bar`` its mean over
  the reachable samples;
* ``wn_bar = w_bar / w_max`` with the **n-link normaliser** ``w_max(L)``, the largest manipulability
  of the arm over all postures (:func:`max_manipulability`): ``L1 L2`` for n = 2 (exactly, so
  ``wn = |sin theta2|`` there), and for n >= 3 the best of three fixed-iteration ascents on
  ``log det(J J^T)``: the manipulability of a posture the ascent reached, so never above the true
  maximum (its accuracy: docs/nlink.md). So ``wn`` is scale free and in ``[0, 1]`` up to the
  ascent's shortfall, like ``|sin theta2|``: the fraction of the arm's best manipulability used
  along the path. (The closed form ``sum_{i<j} L_i L_j`` is not a bound for n >= 3: docs/nlink.md.)
* ``B = W_in [b - r_min]_+^2 + W_out [r_max - a]_+^2`` on the reachable annulus above;
* ``D_unr = W_unr (1 - cov)``, ``D_len = W_len sum L``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph.dynamics import path_terms
from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH, max_at, safe_sqrt
from jaxmorph.reward import Terms, guarded_terms, penalties, reach_indicator
from jaxmorph.spaces import BoxSpace, Space
from jaxmorph.tasks import Points

__all__ = [
    "IKConfig",
    "IKResult",
    "NLinkSpace",
    "annulus",
    "default_posture",
    "forward_kinematics",
    "inverse_kinematics",
    "jacobian",
    "manipulability",
    "max_manipulability",
    "nlink_terms",
    "problem",
]


# --------------------------------------------------------------------------------------------
# Kinematics of one arm (vmap or the batched wrappers for many).
# --------------------------------------------------------------------------------------------


def _fk1(lengths, angles):
    a = jnp.cumsum(angles)
    return jnp.stack([jnp.sum(lengths * jnp.cos(a)), jnp.sum(lengths * jnp.sin(a))])


_jac1 = jax.jacfwd(_fk1, argnums=1)


def _with_offsets(angles, offsets):
    return angles if offsets is None else angles + offsets


def forward_kinematics(lengths, angles, offsets=None) -> jax.Array:
    """Tip position ``(..., 2)`` of arms ``lengths (..., n)`` at joint angles ``(..., n)``."""
    q = _with_offsets(jnp.asarray(angles), offsets)
    return jnp.vectorize(_fk1, signature="(n),(n)->(k)")(jnp.asarray(lengths), q)


def jacobian(lengths, angles, offsets=None) -> jax.Array:
    """``d(x, y) / d(q_1..q_n)`` by ``jax.jacfwd``, shape ``(..., 2, n)``."""
    q = _with_offsets(jnp.asarray(angles), offsets)
    return jnp.vectorize(_jac1, signature="(n),(n)->(k,n)")(jnp.asarray(lengths), q)


def _det_jjt(j):
    a = jnp.sum(j[..., 0, :] ** 2, -1)
    d = jnp.sum(j[..., 1, :] ** 2, -1)
    b = jnp.sum(j[..., 0, :] * j[..., 1, :], -1)
    return a * d - b * b


def manipulability(lengths, angles, offsets=None) -> jax.Array:
    """Yoshikawa's ``sqrt(det(J J^T))``, shape ``(...)``; 0 with a zero (finite) gradient where
    ``det`` rounds to <= 0 at a singular posture."""
    return safe_sqrt(_det_jjt(jacobian(lengths, angles, offsets)))


def _pair_sum(lengths) -> jax.Array:
    """``sum_{i<j} L_i L_j`` (``L1 L2`` for n = 2): the IK's scale for ``det(J J^T)``."""
    n = lengths.shape[-1]
    mask = np.triu(np.ones((n, n), bool), 1)
    outer = lengths[..., :, None] * lengths[..., None, :]
    return jnp.sum(jnp.where(mask, outer, 0.0), axis=(-2, -1))


def _max_manipulability1(lengths, iters: int):
    n = lengths.shape[0]
    if n == 2:
        return lengths[0] * lengths[1]
    dtype = lengths.dtype
    signs = (-1.0) ** np.arange(n - 1)
    starts = jnp.asarray(
        np.stack([np.r_[0, np.full(n - 1, -np.pi / n)], np.r_[0, np.full(n - 1, -np.pi / 2)], np.r_[0, -np.pi / 2 * signs]]),
        dtype,
    )

    fixed = jax.lax.stop_gradient(lengths)

    def ascend(q):
        def body(_, q):
            j = _jac1(fixed, q)
            g = _grad_det(fixed, q, j) / jnp.maximum(_det_jjt(j), jnp.finfo(dtype).tiny)  # d log det
            return q + jnp.clip(0.2 * g.at[0].set(0.0), -0.3, 0.3)

        return jax.lax.fori_loop(0, iters, body, q)

    # Gradient by the envelope theorem: d w_max / dL = dw/dL at the maximising posture (held fixed),
    # so no derivative flows through the ascent.
    w = safe_sqrt(_det_jjt(jax.vmap(_jac1, (None, 0))(lengths, jax.vmap(ascend)(starts))))
    return max_at(w)


def max_manipulability(lengths, iters: int = 80) -> jax.Array:
    """The n-link normaliser ``w_max``: the largest ``sqrt(det(J J^T))`` over all postures, shape
    ``(...)``. Exactly ``L1 L2`` for n = 2; for n >= 3 the best of ``iters`` steps of gradient
    ascent on ``log det(J J^T)`` from three fixed postures (curled by ``-pi/n``, by ``-pi/2``, and
    zig-zag), which converges from below (see the module doc for its accuracy)."""
    lengths = jnp.asarray(lengths)
    return jnp.vectorize(lambda l: _max_manipulability1(l, iters), signature="(n)->()")(lengths)


def annulus(lengths) -> tuple[jax.Array, jax.Array]:
    """``(r_min, r_max)`` of the reachable annulus: ``max(0, max L - others)`` and ``sum L``.

    The sum of the other links is summed directly (not ``sum L - max L``), so for n = 2 ``r_min``
    is exactly ``|L1 - L2|``, bit for bit as in the 2R reward.
    """
    lengths = jnp.asarray(lengths)
    i = jnp.argmax(lengths, axis=-1)
    n = lengths.shape[-1]
    is_max = jnp.arange(n) == i[..., None]
    lmax = max_at(lengths)
    others = jnp.sum(jnp.where(is_max, 0.0, lengths), axis=-1)
    return jnp.maximum(lmax - others, 0.0), jnp.sum(lengths, axis=-1)


def default_posture(n: int, dtype=None) -> jax.Array:
    """The IK's default start: joint 1 at 0, every other joint at ``-pi / n`` (for n = 2, the elbow
    at -90 deg, the closed form's elbow-up side)."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    return jnp.concatenate([jnp.zeros((1,), dtype), jnp.full((n - 1,), -jnp.pi / n, dtype)])


# --------------------------------------------------------------------------------------------
# Damped-least-squares IK.
# --------------------------------------------------------------------------------------------


class IKConfig(NamedTuple):
    """IK settings (all static: a change recompiles).

    Attributes:
      iters: DLS iterations per warm-started path point.
      first_iters: iterations for the first point of each segment (from the start posture),
        rounded up to a multiple of ``iters``.
      polish: final iterations of each solve without the null-space term.
      null_gain: step size of the null-space manipulability gradient (0: pure DLS).
      damping: floor of the damping, as a fraction of the arm's reach ``sum L``.
      tol: a reachable point's final position error must be ``<= tol * sum L``.
      segment: path points per warm-started segment (segments are solved in parallel).
      max_step: per-iteration clip of each joint step [rad].
    """

    iters: int = 8
    first_iters: int = 40
    polish: int = 4
    null_gain: float = 1.0
    damping: float = 1e-3
    tol: float = 1e-4
    segment: int = 16
    max_step: float = 0.5


class IKResult(NamedTuple):
    """IK solutions for ``M`` points: joint variables ``(M, n)`` (offsets not included), the final
    position error ``(M,)`` in metres, and ``reachable`` ``(M,)`` (inside the annulus and converged)."""

    angles: jax.Array
    error: jax.Array
    reachable: jax.Array


def _safe_angle(v):
    ok = jnp.sum(v * v) > jnp.finfo(v.dtype).tiny
    v = jnp.where(ok, v, jnp.array([1.0, 0.0], v.dtype))
    return jnp.arctan2(v[1], v[0])


def _aim(lengths, q, target):
    """Turn joint 1 so that the tip of posture ``q`` points at ``target``."""
    return q.at[0].add(_safe_angle(target) - _safe_angle(_fk1(lengths, q)))


def _grad_det(lengths, q, j):
    """``d det(J J^T) / dq`` in closed form (no nested autodiff, which dominated compile time).

    With ``R_i`` the vector from joint ``i`` to the tip, column ``i`` of ``J`` is ``perp(R_i)`` and
    ``dJ[:, i] / dq_k = -R_max(i, k)``; ``d det(M) = 2 tr(adj(M) J dJ^T)`` for ``M = J J^T``.
    """
    a = jnp.cumsum(q)
    links = lengths[:, None] * jnp.stack([jnp.cos(a), jnp.sin(a)], -1)  # (n, 2)
    r = jnp.cumsum(links[::-1], 0)[::-1]  # R_i = sum_{m >= i} link_m
    m00, m11, m01 = jnp.sum(j[0] ** 2), jnp.sum(j[1] ** 2), jnp.sum(j[0] * j[1])
    adj = jnp.stack([jnp.stack([m11, -m01]), jnp.stack([-m01, m00])])
    g = adj @ j  # (2, n)
    n = q.shape[0]
    idx = np.maximum(np.arange(n)[:, None], np.arange(n)[None, :])  # [k, i] -> max(i, k)
    return -2.0 * jnp.einsum("ai,kia->k", g, r[idx])


def _dls_inverse(j, e, floor):
    """``A^-1`` for the SPD ``A = J J^T + lambda^2 I``, ``lambda^2 = |e|^2 / 2 + floor`` (so a far
    miss takes a short step)."""
    lam2 = 0.5 * jnp.sum(e * e) + floor
    a = jnp.sum(j[0] ** 2) + lam2
    d = jnp.sum(j[1] ** 2) + lam2
    b = jnp.sum(j[0] * j[1])
    return jnp.stack([jnp.stack([d, -b]), jnp.stack([-b, a])]) / (a * d - b * b)


def _dls_solve(lengths, q, target, n_iter, cfg: IKConfig, scale):
    """``n_iter`` DLS iterations from ``q`` toward ``target`` (see the module doc)."""
    dtype = q.dtype
    floor = (cfg.damping * scale) ** 2
    p2 = _pair_sum(lengths) ** 2

    def body(t, q):
        j = _jac1(lengths, q)
        e = target - _fk1(lengths, q)
        inv = _dls_inverse(j, e, floor)
        dq = j.T @ (inv @ e)
        if cfg.null_gain:
            g = _grad_det(lengths, q, j) / p2  # gradient of h = det(J J^T) / P^2
            g_null = g - j.T @ (inv @ (j @ g))
            gain = jnp.where(t < n_iter - cfg.polish, jnp.asarray(cfg.null_gain, dtype), 0.0)
            dq = dq + gain * g_null
        return q + jnp.clip(dq, -cfg.max_step, cfg.max_step)

    return jax.lax.fori_loop(0, n_iter, body, _aim(lengths, q, target))


def _ik_path(lengths, points, start, cfg: IKConfig):
    """Joint variables ``(M, n)`` for the ``M`` points of one arm (segments in parallel, warm
    starts along each segment)."""
    m = points.shape[0]
    s = max(1, min(cfg.segment, m))
    g = -(-m // s)
    pad = g * s - m
    pts = jnp.concatenate([points, jnp.broadcast_to(points[-1:], (pad, 2))]) if pad else points
    pts = pts.reshape(g, s, 2)
    scale = jnp.sum(lengths)

    # The first point is solved ceil(first_iters / iters) times in a row, so one compiled solve
    # (``iters`` iterations) serves every point.
    reps = max(1, -(-cfg.first_iters // cfg.iters))

    def segment(seg):
        targets = jnp.concatenate([jnp.broadcast_to(seg[:1], (reps, 2)), seg[1:]])
        fl, fs = fixed[0], fixed[2]

        def step(q, target):
            q = _dls_solve(fl, q, target, cfg.iters, cfg, jnp.sum(fl))
            return q, q

        _, qs = jax.lax.scan(step, fs, targets)
        return qs[reps - 1 :]

    # The solve carries no derivative; one damped Gauss-Newton step from its solution does (module doc).
    fixed = jax.lax.stop_gradient((lengths, pts, start))
    q = jax.vmap(segment)(fixed[1]).reshape(g * s, -1)[:m]
    return jax.vmap(_gauss_newton, (None, 0, 0, None))(lengths, q, points, (cfg.damping * scale) ** 2)


def _gauss_newton(lengths, q, target, floor):
    """One damped Gauss-Newton step toward ``target``, with the solve's damping."""
    j = _jac1(lengths, q)
    e = target - _fk1(lengths, q)
    return q + j.T @ (_dls_inverse(j, e, floor) @ e)


def inverse_kinematics(lengths, points, start=None, offsets=None, config: IKConfig = IKConfig()) -> IKResult:
    """DLS inverse kinematics of one arm for a path of points (see the module doc).

    Args:
      lengths: ``(n,)`` link lengths (> 0).
      points: ``(M, 2)`` targets in path order (warm starts follow this order).
      start: ``(n,)`` physical start posture (default: the offsets if given, else
        :func:`default_posture`).
      offsets: optional ``(n,)`` joint offsets; the returned angles are joint variables ``q`` with
        ``forward_kinematics(lengths, q, offsets)`` at the targets.
      config: :class:`IKConfig`.

    Returns:
      :class:`IKResult`. ``jax.vmap`` it for many arms; it works under ``jit`` and ``grad``.
    """
    lengths = jnp.asarray(lengths)
    points = jnp.asarray(points, lengths.dtype)
    if lengths.ndim != 1 or points.ndim != 2 or points.shape[-1] != 2:
        raise ValueError(
            f"lengths must have shape (n,) and points (M, 2), got {lengths.shape} and {points.shape}"
        )
    n = lengths.shape[0]
    if start is None:
        start = default_posture(n, lengths.dtype) if offsets is None else jnp.asarray(offsets, lengths.dtype)
    q = _ik_path(lengths, points, jnp.asarray(start, lengths.dtype), config)
    err = safe_sqrt(jnp.sum((points - jax.vmap(_fk1, (None, 0))(lengths, q)) ** 2, -1))
    rmin, rmax = annulus(lengths)
    reachable = (reach_indicator(jnp.sum(points * points, -1), rmin, rmax) > 0) & (err <= config.tol * rmax)
    if offsets is not None:
        q = q - offsets
    return IKResult(q, err, reachable)


# --------------------------------------------------------------------------------------------
# Reward terms for n links.
# --------------------------------------------------------------------------------------------


def _terms1(lengths, start, extra_ok, r2, weight, lo, hi, msr, weights, temperature, cfg, criteria=(), tangents=None,
            dynamics=None, path=None):
    """Terms of one arm on one task's squared radii ``(M,)`` with multiplicities ``weight``."""
    dtype = r2.dtype
    valid = jnp.all((lengths >= MIN_LENGTH) & (lengths <= MAX_LENGTH)) & extra_ok  # NaN-safe: NaN fails both
    safe_l = jnp.where(valid, lengths, 0.1)  # keep NaN out of the IK (and its gradient)
    safe_start = jnp.where(valid, start, 0.0)
    rmin, rmax = annulus(safe_l)
    r = safe_sqrt(r2)
    targets = jnp.stack([r, jnp.zeros_like(r)], -1)
    q = _ik_path(safe_l, targets, safe_start, cfg)
    if dynamics is not None:  # a second cycle from the first one's end: the self-motion closes up
        q = _ik_path(safe_l, targets, q[-1], cfg)
    tips = jax.vmap(_fk1, (None, 0))(safe_l, q)
    err = safe_sqrt(jnp.sum((targets - tips) ** 2, -1))
    converged = (err <= cfg.tol * rmax).astype(dtype)
    ind = reach_indicator(r2, rmin, rmax, temperature) * converged
    jac = jax.vmap(_jac1, (None, 0))(safe_l, q)
    w = safe_sqrt(jax.vmap(_det_jjt)(jac))
    n_reach = jnp.sum(weight * ind)
    w_bar = jnp.sum(weight * ind * w) / jnp.maximum(n_reach, 1.0)
    wn_bar = w_bar / max_manipulability(safe_l)
    coverage = n_reach / jnp.sum(weight)
    # The 2R reward's band, unreachable and length penalties, on the n-link annulus; NaN if invalid.
    band_pen, unr, length = penalties(rmin, rmax, (lo, hi), coverage, weights)
    values = (coverage, w_bar, wn_bar, band_pen, unr, length, n_reach, rmin, rmax)
    extra = {c.name: c.evaluate(jac, weight, ind, tangents) for c in criteria}
    if dynamics is not None:  # the postures turned back onto the path's points, in path order
        angle, points = path
        extra.update(path_terms(dynamics, safe_l, q.at[:, 0].add(angle), points, ind))
    return guarded_terms(valid, values, jnp.asarray(msr, dtype), dtype, extra)


def nlink_terms(design, n, offsets, task, weights, temperature, r2, weight, config: IKConfig = IKConfig(),
                criteria=(), tangents=None, dynamics=None, path=None) -> Terms:
    """Reward terms of n-link designs on ``task`` given its squared radii ``r2`` and multiplicities.

    Args:
      design: ``(..., n)`` link lengths, or ``(..., 2n - 1)`` = lengths and the offsets of joints
        2..n (``offsets=True``), which are then the IK's start posture.
      n: number of links; offsets: whether the design carries joint offsets.
      task, weights, temperature, r2, weight: as in :func:`jaxmorph.reward.design_terms`.
      config: :class:`IKConfig`.
      criteria: :class:`~jaxmorph.criteria.Criterion` terms to add (``Terms.criteria``).
      tangents: ``(M, 2)`` the task direction at each of the ``M`` targets ``(sqrt(r2), 0)``,
        for directional criteria (the path tangent turned with the sample onto the x axis).
      dynamics, path: a :class:`~jaxmorph.dynamics.Dynamics` and ``(angle (M,), points (M, 2))``,
        each target's polar angle and the path's points, when ``r2`` is the whole path in order.

    Returns:
      :class:`~jaxmorph.reward.Terms` with the broadcast of the design and task batch shapes; NaN
      for a design with a link length outside [1e-6, 1e6] m (as the 2R reward) or a non-finite
      offset.
    """
    design = jnp.asarray(design)
    if not jnp.issubdtype(design.dtype, jnp.floating):
        design = design.astype(jnp.result_type(float))
    d = 2 * n - 1 if offsets else n
    if design.shape[-1:] != (d,):
        raise ValueError(f"a {n}-link design{' with offsets' if offsets else ''} has {d} components, got shape {design.shape}")
    dtype = jnp.result_type(design, r2)
    design = design.astype(dtype)
    lo, hi = task.band()
    msr = task.mean_sq_radius()
    batch = jnp.broadcast_shapes(design.shape[:-1], r2.shape[:-1], jnp.shape(lo), jnp.shape(msr))
    m = r2.shape[-1]
    k = int(np.prod(batch)) if batch else 1

    def flat(x, tail):
        return jnp.broadcast_to(jnp.asarray(x, dtype), batch + tail).reshape((k,) + tail)

    ds = flat(design, (d,))
    lengths = ds[:, :n]
    if offsets:
        start = jnp.concatenate([jnp.zeros((k, 1), dtype), ds[:, n:]], -1)
        extra_ok = jnp.all(jnp.isfinite(ds[:, n:]), -1)
    else:
        start = jnp.broadcast_to(default_posture(n, dtype), (k, n))
        extra_ok = jnp.ones((k,), bool)
    fn = jax.vmap(_terms1, (0, 0, 0, 0, None, 0, 0, 0, None, None, None, None, None, None, None))
    out = fn(
        lengths, start, extra_ok, flat(r2, (m,)), jnp.asarray(weight, dtype), flat(lo, ()), flat(hi, ()),
        flat(msr, ()), weights, temperature, config, tuple(criteria), tangents, dynamics, path,
    )
    return jax.tree_util.tree_map(lambda x: x.reshape(batch), out)


# --------------------------------------------------------------------------------------------
# The design space, and problems.
# --------------------------------------------------------------------------------------------


@struct.dataclass(eq=False)
class NLinkSpace(Space):
    """The tanh box for an n-link arm: one action per link length, ``L_i in [low, high]``, and with
    ``offsets=True`` one more per joint 2..n, its offset in ``[offset_low, offset_high]`` (the IK's
    start posture; default ``[-pi, 0]``, the elbow-up side). Designs are ``(L1..Ln[, o2..on])``.

    ``low`` and ``high`` are a scalar or ``(n,)`` per link, or ``(2n - 1,)`` with the offsets'
    bounds included (then ``offset_low`` and ``offset_high`` are not used). ``n``, ``offsets`` and
    ``ik`` are static (part of the pytree structure).

    Its :meth:`terms` is the n-link reward, so ``Problem(task, NLinkSpace(3))`` is a 3-link problem
    that every method optimises unchanged.
    """

    low: Any
    high: Any
    n: int = struct.field(pytree_node=False)
    offsets: bool = struct.field(pytree_node=False)
    ik: IKConfig = struct.field(pytree_node=False)

    def __init__(self, n: int, low=0.05, high=0.60, offsets: bool = False, offset_low=-np.pi,
                 offset_high=0.0, ik: IKConfig = IKConfig()):
        n = _checks.check_int("n", n, minimum=2)
        if not isinstance(ik, IKConfig):
            raise TypeError(f"ik must be an IKConfig, got {ik!r}")
        offsets = bool(offsets)
        if _checks.is_concrete((low, high)):
            dim = 2 * n - 1 if offsets else n

            def bounds(name, v, v_offset):
                v = _checks.as_float_array(name, v)
                if offsets and v.shape == (dim,):
                    return v.copy()
                v = np.broadcast_to(v, (n,))
                if offsets:
                    v = np.concatenate([v, np.broadcast_to(np.asarray(v_offset, np.float64), (n - 1,))])
                return v.copy()

            lo, hi = bounds("low", low, offset_low), bounds("high", high, offset_high)
            _checks.check_finite("low", lo)
            _checks.check_finite("high", hi)
            if not np.all(hi > lo):
                raise ValueError(f"high must exceed low component-wise, got low={lo.tolist()}, high={hi.tolist()}")
            if not np.all(lo[:n] > 0):
                raise ValueError(f"link-length bounds must be > 0, got low={lo[:n].tolist()}")
            low, high = lo, hi
        for name, value in (("low", low), ("high", high), ("n", n), ("offsets", offsets), ("ik", ik)):
            object.__setattr__(self, name, value)

    def __repr__(self):
        return f"NLinkSpace(n={self.n}, offsets={self.offsets})"

    @property
    def dim(self) -> int:
        return 2 * self.n - 1 if self.offsets else self.n

    # the tanh box's linear maps between actions and designs, component-wise
    to_design, from_design = BoxSpace.to_design, BoxSpace.from_design

    def terms(self, design, task, weights, temperature, r2, weight):
        return nlink_terms(design, self.n, self.offsets, task, weights, temperature, r2, weight, self.ik)

    supports_criteria = True

    @property
    def n_links(self) -> int:
        return self.n

    def problem_terms(self, design, problem):
        criteria, dynamics = problem.criteria, problem.dynamics
        if not criteria and dynamics is None:
            return super().problem_terms(design, problem)
        task = problem.task
        tangents = path = None
        ik = self.ik
        if dynamics is not None or any(c.directional for c in criteria):
            # every sample in path order, each with the path tangent turned as the sample is onto +x
            pts = task.sample(problem.n_points)
            r2 = jnp.sum(pts * pts, -1)
            weight = task.sample_weights(r2.dtype) if isinstance(task, Points) else jnp.ones(r2.shape[-1:], r2.dtype)
            r = safe_sqrt(r2)
            ok = r > 0
            cx = jnp.where(ok, pts[..., 0] / jnp.where(ok, r, 1.0), 1.0)
            sy = jnp.where(ok, pts[..., 1] / jnp.where(ok, r, 1.0), 0.0)
            if any(c.directional for c in criteria):
                u = task.tangents(problem.n_points)
                tangents = jnp.stack([cx * u[..., 0] + sy * u[..., 1], cx * u[..., 1] - sy * u[..., 0]], -1)
            if dynamics is not None:
                path = (jnp.arctan2(sy, cx), pts)
                ik = ik._replace(segment=max(ik.segment, r2.shape[-1]))  # one warm-started sweep: a smooth q(s)
        else:
            r2, weight = task.radii_sq(problem.n_points)
        return nlink_terms(design, self.n, self.offsets, task, problem.weights, problem.temperature, r2, weight,
                           ik, criteria, tangents, dynamics, path)


def problem(name_or_task, n: int = 3, offsets: bool = False, ik: IKConfig = IKConfig(), **overrides):
    """An n-link problem: one of the paper's (``"ellipse"``, ``"rectangle"``, by name, with its
    reward kind and N) or any task, with the :class:`NLinkSpace` of ``n`` links.

    ``overrides`` go to :meth:`~jaxmorph.problem.Problem.replace` (``kind=``, ``n_points=``, ...).
    """
    from jaxmorph.problem import Problem, paper

    space = NLinkSpace(n, offsets=offsets, ik=ik)
    if isinstance(name_or_task, str):
        base = paper(name_or_task)
        if name_or_task == "circle":  # the paper's circle lives on the 2R phi space; use r_hyb here
            base = base.replace(kind="hybrid", n_points=720)
        return base.replace(space=space, name=f"{name_or_task}-{n}link", **overrides)
    return Problem(name_or_task, space, **{"name": f"{type(name_or_task).__name__.lower()}-{n}link", **overrides})
