"""Rigid-body dynamics of planar n-link arms: a mass model, recursive Newton-Euler inverse dynamics,
the mass matrix, the 2R closed form, timing of a closed path, and torque criteria.

Conventions are those of :mod:`jaxmorph.arms`: ``lengths`` ``(..., n)`` = (L1, ..., Ln) in metres;
``q`` ``(..., n)`` are relative joint angles (joint ``i`` turns link ``i`` relative to link
``i - 1``; link 1 relative to the base x axis) and here they are the *absolute joint variables*,
offsets included (adding offsets is the caller's business). Every joint is revolute about z. The
base frame is turned by ``base_angle`` relative to the world, whose gravity points along -y; so the
absolute angle of link ``i`` in the world is ``base_angle + q_1 + ... + q_i``. Every function is
pure JAX and works under ``jit``, ``vmap`` and ``grad``, in float32 and float64.

**Mass model** (:class:`MassModel`). Link ``i`` is a uniform tube of density ``rho``, outer radius
``ro`` and inner radius ``ri`` (``ri = 0``: a solid rod)::

    m_i   = rho * pi * (ro^2 - ri^2) * L_i            mass
    c_i   = L_i / 2                                   centre of mass, from joint i along the link
    I_i   = m_i * (L_i^2 / 12 + (ro^2 + ri^2) / 4)    about the COM, about z (a hollow cylinder
                                                      about a transverse axis)

The motor of joint ``i >= 2`` is a point mass ``motor_mass`` at the distal end of link ``i - 1``
(joint 1's motor sits on the base and adds nothing); the payload is a point mass at the tip. A point
mass at the distal end of a link moves with it, so :func:`link_inertials` folds it into that link by
the parallel-axis theorem: with ``mp`` the point mass at ``L``,

    M = m + mp,   C = (m c + mp L) / M,   I_C = I + m (c - C)^2 + mp (L - C)^2.

**Inverse dynamics** (:func:`inverse_dynamics`): recursive Newton-Euler on the folded inertials.
The forward pass gives each link's angular velocity ``w_i = qd_1 + ... + qd_i`` and acceleration
``al_i = qdd_1 + ... + qdd_i`` and, in the world frame, the linear acceleration of each joint and
COM, starting from a base acceleration of ``+g`` along the world's +y (gravity as a fictitious
acceleration of the base)::

    a_{i+1} = a_i + al_i perp(L_i e_i) - w_i^2 L_i e_i,   e_i = (cos theta_i, sin theta_i)
    a_ci    = a_i + al_i perp(C_i e_i) - w_i^2 C_i e_i

The backward pass accumulates the force ``f_i = M_i a_ci + f_{i+1}`` that link ``i - 1`` exerts on
link ``i`` and the moment about joint ``i``::

    tau_i = I_Ci al_i + C_i e_i x (M_i a_ci) + L_i e_i x f_{i+1} + tau_{i+1}

(``x`` the planar cross product). The torque is the z moment the joint's motor supplies.
:func:`inverse_dynamics_2r` is the textbook closed form ``M(q) qdd + C(q, qd) qd + g(q)`` for n = 2
(tested equal to RNEA and to Pinocchio).

**Timing a closed path** (:func:`joint_trajectory`): the path's samples ``k = 0..N-1`` sit at
uniform steps ``h = 1/N`` of its own periodic parameter ``s``. Derivatives in ``s`` are periodic
4th-order central finite differences (joint-angle differences wrapped to (-pi, pi]), the tip moves
at a constant speed ``v`` (given, or ``perimeter / period``), and the time law is
``sdot = v / |p_s|``, ``sddot = sdot d(sdot)/ds``, ``qd = q_s sdot``,
``qdd = q_ss sdot^2 + q_s sddot``. Errors are ``O(N^-4)`` for a smooth path.

**Criteria** (:func:`torque_stats`): peak and RMS torque, peak joint speed and the positive
mechanical work per cycle.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph import _struct as struct
from jaxmorph.kinematics import max_at, safe_sqrt

__all__ = [
    "MassModel",
    "Trajectory",
    "TorqueStats",
    "link_inertials",
    "inverse_dynamics",
    "inverse_dynamics_2r",
    "mass_matrix",
    "gravity_torques",
    "joint_trajectory",
    "torque_stats",
    "Dynamics",
    "path_terms",
]


# --------------------------------------------------------------------------------------------
# The mass model
# --------------------------------------------------------------------------------------------


@struct.dataclass(eq=False)
class MassModel:
    """Masses of a planar arm's links, motors and payload. A pytree (every field a leaf), so a
    batch of models can be vmapped.

    Args:
      density: link material density [kg/m^3] (default 2700, aluminium).
      outer_radius: the links' outer radius [m] (default 0.02).
      inner_radius: the links' inner radius [m]; 0 (default) is a solid rod, > 0 a tube; must be
        below ``outer_radius``.
      motor_mass: mass [kg] of each joint's motor, one scalar for every joint or a per-joint
        sequence ``(n,)`` (its last axis is the joints); the motor of joint ``i >= 2`` is a point
        mass at the distal end of link ``i - 1``; joint 1's sits on the base and adds nothing (its
        entry is ignored). Default 0.
      payload: point mass [kg] at the tip (default 0).
      gravity: gravitational acceleration [m/s^2] along the world's -y (default 0: the arm moves in
        a horizontal plane; 9.81: in a vertical plane).

    Values are checked (finite and >= 0, ``outer_radius > 0``, ``inner_radius < outer_radius``)
    when concrete; traced values (inside ``jit``) are not.
    """

    density: Any = 2700.0
    outer_radius: Any = 0.02
    inner_radius: Any = 0.0
    motor_mass: Any = 0.0
    payload: Any = 0.0
    gravity: Any = 0.0

    def __post_init__(self):
        for name in ("density", "inner_radius", "motor_mass", "payload", "gravity"):
            _checks.check_nonnegative_finite(f"model.{name}", getattr(self, name))
        _checks.check_positive_finite("model.outer_radius", self.outer_radius)
        if _checks.is_checkable((self.inner_radius, self.outer_radius)):
            ri = _checks.as_float_array("model.inner_radius", self.inner_radius)
            ro = _checks.as_float_array("model.outer_radius", self.outer_radius)
            if not np.all(ri < ro):
                raise ValueError(
                    f"model.inner_radius must be < model.outer_radius, got inner_radius={_checks._short(ri)} "
                    f"and outer_radius={_checks._short(ro)}"
                )


def _model_leaves(model: MassModel, n: int, dtype):
    """The model's fields as arrays of ``dtype``; ``motor_mass`` broadcast to ``(..., n)``."""
    if not isinstance(model, MassModel):
        raise TypeError(f"model must be a MassModel, got {type(model).__name__}")
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    motor = f(model.motor_mass)
    motor = jnp.broadcast_to(motor[..., None], motor.shape + (n,)) if motor.ndim == 0 else motor
    if motor.shape[-1] != n:
        raise ValueError(f"model.motor_mass must be a scalar or have {n} entries (one per joint), got shape {motor.shape}")
    return f(model.density), f(model.outer_radius), f(model.inner_radius), motor, f(model.payload), f(model.gravity)


def _inertials1(lengths, density, ro, ri, motor, payload):
    """Folded ``(mass, com, izz)`` ``(n,)`` of one arm (see the module doc)."""
    m = density * jnp.pi * (ro * ro - ri * ri) * lengths
    c = lengths / 2
    izz = m * (lengths * lengths / 12 + (ro * ro + ri * ri) / 4)
    # point mass at the distal end of link i: the motor of joint i + 1, the payload on the last link
    mp = jnp.concatenate([motor[1:], payload[None]])
    mass = m + mp
    com = (m * c + mp * lengths) / mass
    izz = izz + m * (c - com) ** 2 + mp * (lengths - com) ** 2
    return mass, com, izz


def _dtype(*xs):
    dt = jnp.result_type(*xs)
    return dt if jnp.issubdtype(dt, jnp.floating) else jnp.result_type(float)


def _as_lengths(lengths):
    lengths = jnp.asarray(lengths)
    if lengths.ndim < 1 or lengths.shape[-1] < 1:
        raise ValueError(f"lengths must have shape (..., n) with n >= 1, got {lengths.shape}")
    return lengths


def link_inertials(lengths, model: MassModel = MassModel()) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(mass, com, izz)``, each ``(..., n)``: each link's mass [kg], its centre of mass [m] along
    the link from its proximal joint, and its moment of inertia [kg m^2] about the COM about z, with
    the point masses at its distal end (the next joint's motor; the payload on the last link)
    folded in by the parallel-axis theorem (module doc)."""
    lengths = _as_lengths(lengths)
    dtype = _dtype(lengths)
    n = lengths.shape[-1]
    rho, ro, ri, motor, payload, _ = _model_leaves(model, n, dtype)
    fn = jnp.vectorize(_inertials1, signature="(n),(),(),(),(n),()->(n),(n),(n)")
    return fn(lengths.astype(dtype), rho, ro, ri, motor, payload)


# --------------------------------------------------------------------------------------------
# Recursive Newton-Euler
# --------------------------------------------------------------------------------------------


def _rnea1(lengths, q, qd, qdd, rho, ro, ri, motor, payload, g, base_angle):
    """Joint torques ``(n,)`` of one arm at one state (module doc), written on scalar x and y
    components (under ``vmap`` every quantity is one array over the batch, which XLA's CPU backend
    vectorises best)."""
    mass, com, izz = _inertials1(lengths, rho, ro, ri, motor, payload)
    n = lengths.shape[0]
    theta, w, al = base_angle, 0.0, 0.0
    ax, ay = jnp.zeros_like(g), g  # base acceleration: +g along the world's +y
    links = []
    for i in range(n):  # forward pass (n is static and small)
        theta, w, al = theta + q[i], w + qd[i], al + qdd[i]
        ex, ey = jnp.cos(theta), jnp.sin(theta)
        w2 = w * w
        # a point at distance d along the link: a + al perp(d e) - w^2 d e, perp(x, y) = (-y, x)
        acx, acy = ax - com[i] * (al * ey + w2 * ex), ay + com[i] * (al * ex - w2 * ey)
        links.append((ex, ey, acx, acy, al))
        ax, ay = ax - lengths[i] * (al * ey + w2 * ex), ay + lengths[i] * (al * ex - w2 * ey)
    fx, fy, t = 0.0, 0.0, 0.0
    taus = [None] * n
    for i in reversed(range(n)):  # backward pass: f_i = M_i a_ci + f_{i+1}; moments about joint i
        ex, ey, acx, acy, al = links[i]
        fix, fiy = mass[i] * acx, mass[i] * acy
        t = izz[i] * al + com[i] * (ex * fiy - ey * fix) + lengths[i] * (ex * fy - ey * fx) + t
        fx, fy = fix + fx, fiy + fy
        taus[i] = t
    return jnp.stack(taus)


def _state(lengths, *arrays):
    lengths = _as_lengths(lengths)
    dtype = _dtype(lengths, *arrays)
    n = lengths.shape[-1]
    out = [lengths.astype(dtype)]
    for name, x in zip(("q", "qd", "qdd"), arrays):
        x = jnp.asarray(x, dtype)
        if x.ndim < 1 or x.shape[-1] != n:
            raise ValueError(f"{name} must have shape (..., {n}) like lengths, got {x.shape}")
        out.append(x)
    return dtype, n, out


_SIG = "(n),(n),(n),(n),(),(),(),(n),(),(),()->(n)"


def inverse_dynamics(lengths, q, qd, qdd, model: MassModel = MassModel(), base_angle=0.0) -> jax.Array:
    """Joint torques ``tau`` ``(..., n)`` [N m] by recursive Newton-Euler (module doc).

    Args:
      lengths: ``(..., n)`` link lengths [m].
      q, qd, qdd: ``(..., n)`` joint angles (offsets included) [rad], velocities [rad/s] and
        accelerations [rad/s^2].
      model: :class:`MassModel`; its fields may carry batch dimensions too (``motor_mass``'s last
        axis is the joints).
      base_angle: rotation [rad] of the base frame relative to the world (gravity is along the
        world's -y), broadcast like the batch.

    Leading dimensions of every argument broadcast.
    """
    dtype, n, (lengths, q, qd, qdd) = _state(lengths, q, qd, qdd)
    rho, ro, ri, motor, payload, g = _model_leaves(model, n, dtype)
    fn = jnp.vectorize(_rnea1, signature=_SIG)
    return fn(lengths, q, qd, qdd, rho, ro, ri, motor, payload, g, jnp.asarray(base_angle, dtype))


def gravity_torques(lengths, q, model: MassModel = MassModel(), base_angle=0.0) -> jax.Array:
    """``g(q)`` ``(..., n)``: the torques that hold the arm still at ``q`` (zero velocity and
    acceleration)."""
    dtype, n, (lengths, q) = _state(lengths, q)
    z = jnp.zeros_like(q)
    return inverse_dynamics(lengths, q, z, z, model, base_angle)


def _mass_matrix1(lengths, q, rho, ro, ri, motor, payload, base_angle):
    z = jnp.zeros_like(q)
    eye = jnp.eye(q.shape[0], dtype=q.dtype)
    col = lambda u: _rnea1(lengths, q, z, u, rho, ro, ri, motor, payload, jnp.zeros_like(rho), base_angle)  # noqa: E731
    return jax.vmap(col, out_axes=1)(eye)  # column j: the torques of a unit acceleration of joint j


def mass_matrix(lengths, q, model: MassModel = MassModel()) -> jax.Array:
    """The joint-space mass matrix ``M(q)`` ``(..., n, n)`` [kg m^2]: column ``j`` is RNEA's torque
    for a unit acceleration of joint ``j`` at zero velocity and gravity (symmetric up to rounding)."""
    dtype, n, (lengths, q) = _state(lengths, q)
    rho, ro, ri, motor, payload, _ = _model_leaves(model, n, dtype)
    fn = jnp.vectorize(_mass_matrix1, signature="(n),(n),(),(),(),(n),(),()->(n,n)")
    return fn(lengths, q, rho, ro, ri, motor, payload, jnp.zeros((), dtype))


def _id2r1(lengths, q, qd, qdd, rho, ro, ri, motor, payload, g, base_angle):
    (m1, m2), (c1, c2), (i1, i2) = _inertials1(lengths, rho, ro, ri, motor, payload)
    l1 = lengths[0]
    cq2, sq2 = jnp.cos(q[1]), jnp.sin(q[1])
    m11 = i1 + i2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cq2)
    m12 = i2 + m2 * (c2**2 + l1 * c2 * cq2)
    m22 = i2 + m2 * c2**2
    h = m2 * l1 * c2 * sq2
    a1 = base_angle + q[0]
    a12 = a1 + q[1]
    g1 = g * ((m1 * c1 + m2 * l1) * jnp.cos(a1) + m2 * c2 * jnp.cos(a12))
    g2 = g * m2 * c2 * jnp.cos(a12)
    tau1 = m11 * qdd[0] + m12 * qdd[1] - h * (2 * qd[0] * qd[1] + qd[1] ** 2) + g1
    tau2 = m12 * qdd[0] + m22 * qdd[1] + h * qd[0] ** 2 + g2
    return jnp.stack([tau1, tau2])


def inverse_dynamics_2r(lengths, q, qd, qdd, model: MassModel = MassModel(), base_angle=0.0) -> jax.Array:
    """The closed form ``M(q) qdd + C(q, qd) qd + g(q)`` for n = 2, shape ``(..., 2)``; with the
    folded inertials ``(m_i, c_i, I_i)`` of :func:`link_inertials`::

        M11 = I1 + I2 + m1 c1^2 + m2 (L1^2 + c2^2 + 2 L1 c2 cos q2)
        M12 = I2 + m2 (c2^2 + L1 c2 cos q2),    M22 = I2 + m2 c2^2
        h   = m2 L1 c2 sin q2
        tau1 = M11 qdd1 + M12 qdd2 - h (2 qd1 qd2 + qd2^2) + g ((m1 c1 + m2 L1) cos a1 + m2 c2 cos a12)
        tau2 = M12 qdd1 + M22 qdd2 + h qd1^2 + g m2 c2 cos a12

    with ``a1 = base_angle + q1`` and ``a12 = a1 + q2`` the links' angles in the world.
    """
    dtype, n, (lengths, q, qd, qdd) = _state(lengths, q, qd, qdd)
    if n != 2:
        raise ValueError(f"inverse_dynamics_2r needs 2 links, got lengths of shape {lengths.shape}")
    rho, ro, ri, motor, payload, g = _model_leaves(model, n, dtype)
    fn = jnp.vectorize(_id2r1, signature=_SIG)
    return fn(lengths, q, qd, qdd, rho, ro, ri, motor, payload, g, jnp.asarray(base_angle, dtype))


# --------------------------------------------------------------------------------------------
# Timing a closed path
# --------------------------------------------------------------------------------------------


class Trajectory(NamedTuple):
    """A timed closed path of ``N`` samples.

    Attributes:
      t: ``(N,)`` time [s] at each sample, ``t_0 = 0``.
      dt: ``(N,)`` time weight [s] of each sample for an integral over one cycle (the periodic
        trapezoid rule, ``h / sdot``); ``sum(dt)`` is the period.
      qd: ``(N, n)`` joint velocities [rad/s].
      qdd: ``(N, n)`` joint accelerations [rad/s^2].
    """

    t: jax.Array
    dt: jax.Array
    qd: jax.Array
    qdd: jax.Array


def _wrap(x):
    """``x`` wrapped to (-pi, pi]."""
    return jnp.pi - jnp.mod(jnp.pi - x, 2 * jnp.pi)


def _shifted_differences(f, wrap: bool):
    """``(f[k+2] - f[k], f[k+1] - f[k], f[k-1] - f[k], f[k-2] - f[k])`` along axis 0, periodic;
    with ``wrap`` each one-step difference is wrapped to (-pi, pi] before they are summed."""
    step = f - jnp.roll(f, 1, 0)  # step[k] = f[k] - f[k-1]
    if wrap:
        step = _wrap(step)
    p1 = jnp.roll(step, -1, 0)  # f[k+1] - f[k]
    p2 = p1 + jnp.roll(step, -2, 0)  # f[k+2] - f[k]
    m1 = -step  # f[k-1] - f[k]
    m2 = m1 - jnp.roll(step, 1, 0)  # f[k-2] - f[k]
    return p2, p1, m1, m2


def _d1(f, h, wrap=False):
    p2, p1, m1, m2 = _shifted_differences(f, wrap)
    return (-p2 + 8 * p1 - 8 * m1 + m2) / (12 * h)


def _d12(f, h, wrap=False):
    p2, p1, m1, m2 = _shifted_differences(f, wrap)
    return (-p2 + 8 * p1 - 8 * m1 + m2) / (12 * h), (-p2 + 16 * p1 + 16 * m1 - m2) / (12 * h * h)


def _check_scalar(name, value):
    if _checks.is_checkable(value):
        arr = _checks.as_float_array(name, value)
        if arr.ndim != 0:
            raise ValueError(f"{name} must be a scalar, got an array of shape {arr.shape}")
        _checks.check_positive_finite(name, arr)
    elif jnp.ndim(value) != 0:
        raise ValueError(f"{name} must be a scalar, got shape {jnp.shape(value)}")


def joint_trajectory(q, tip, speed=None, period=None) -> Trajectory:
    """Time a closed path sampled at uniform steps of its own parameter, at a constant tip speed.

    Args:
      q: ``(N, n)`` joint angles [rad] at the ``N`` samples of a CLOSED path, in order, at
        ``s_k = k / N`` of its periodic parameter ``s`` (one cycle; the sample after the last is
        the first). Angle differences between neighbours are wrapped to (-pi, pi], so angles may
        wrap (a joint that turns a full revolution per cycle is fine); neighbours must differ by
        less than pi.
      tip: ``(N, 2)`` tip positions [m] at those samples.
      speed: constant tip speed ``v`` [m/s], or
      period: the cycle time [s]; then ``v = perimeter / period`` with the perimeter
        ``sum_k |p_s(s_k)| / N`` (the periodic trapezoid rule for ``int |dp/ds| ds``). Exactly
        one of ``speed`` and ``period`` must be given.

    Returns:
      :class:`Trajectory`. Derivatives in ``s`` are the periodic 4th-order central differences
      ``f_s = (-f[k+2] + 8 f[k+1] - 8 f[k-1] + f[k-2]) / (12 h)`` and
      ``f_ss = (-f[k+2] + 16 f[k+1] - 30 f[k] + 16 f[k-1] - f[k-2]) / (12 h^2)``, ``h = 1 / N``;
      then ``sdot = v / |p_s|``, ``sddot = sdot d(sdot)/ds`` (the same stencil on ``sdot``),
      ``qd = q_s sdot`` and ``qdd = q_ss sdot^2 + q_s sddot``. ``dt_k = h / sdot_k``; ``t`` is the
      cumulative integral of ``1 / sdot`` by the 4th-order rule
      ``int_{s_j}^{s_j+1} f = h (-f[j-1] + 13 f[j] + 13 f[j+1] - f[j+2]) / 24``.

      **Error order**: for a smooth path, ``qd``, ``qdd`` and ``t`` are accurate to ``O(N^-4)``
      (a 2R arm tracing an off-centre circle or ellipse at constant speed: the largest error of
      ``qd`` is about 4e-8 and of ``qdd`` about 7e-8 of their peaks at N = 720 in float64, falling
      16-fold per doubling of N). A circle centred at the base (``q2`` constant, ``q1`` linear in
      ``s``) is timed exactly up to rounding. Rounding of the sampled angles is amplified by the
      second difference as ``eps N^2``: in float32 the error of ``qdd`` is about 3e-4 of its peak
      at N = 180 and 5e-3 at N = 720 (``qd``: 1e-5 and 3e-5), so time accelerations in float64, or
      with fewer samples, where they matter.
      A path with corners (a rectangle) is not smooth: there the error falls more slowly, and the
      accelerations at a corner grow with N.
    """
    if (speed is None) == (period is None):
        raise ValueError(
            f"give exactly one of speed and period, got speed={speed!r} and period={period!r}"
        )
    q = jnp.asarray(q)
    tip = jnp.asarray(tip)
    dtype = _dtype(q, tip)
    q, tip = q.astype(dtype), tip.astype(dtype)
    if q.ndim != 2:
        raise ValueError(f"q must have shape (N, n), got {q.shape}")
    if tip.ndim != 2 or tip.shape[1] != 2:
        raise ValueError(f"tip must have shape (N, 2), got {tip.shape}")
    if tip.shape[0] != q.shape[0]:
        raise ValueError(f"q and tip must have the same number of samples N, got q {q.shape} and tip {tip.shape}")
    if q.shape[0] < 5:
        raise ValueError(f"q must have at least 5 samples (the 5-point stencil), got {q.shape}")
    if speed is not None:
        _check_scalar("speed", speed)
    else:
        _check_scalar("period", period)
    n_samples = q.shape[0]
    h = 1.0 / n_samples
    ps = _d1(tip, h)
    ds = safe_sqrt(jnp.sum(ps * ps, -1))  # |dp/ds|
    if speed is not None:
        v = jnp.asarray(speed, dtype)
    else:
        v = jnp.sum(ds) * h / jnp.asarray(period, dtype)
    sdot = v / ds
    sddot = sdot * _d1(sdot, h)
    qs, qss = _d12(q, h, wrap=True)
    qd = qs * sdot[:, None]
    qdd = qss * (sdot * sdot)[:, None] + qs * sddot[:, None]
    inv = 1.0 / sdot
    dt = h * inv
    seg = h * (-jnp.roll(inv, 1) + 13 * inv + 13 * jnp.roll(inv, -1) - jnp.roll(inv, -2)) / 24
    t = jnp.concatenate([jnp.zeros((1,), dtype), jnp.cumsum(seg[:-1])])
    return Trajectory(t, dt, qd, qdd)


# --------------------------------------------------------------------------------------------
# Criteria
# --------------------------------------------------------------------------------------------


class TorqueStats(NamedTuple):
    """Torque criteria of one cycle (leading batch dimensions of the inputs kept).

    Attributes:
      peak_torque: ``(..., n)`` ``max_k |tau_ik|`` [N m].
      rms_torque: ``(..., n)`` ``sqrt(sum_k dt_k tau_ik^2 / sum_k dt_k)`` [N m].
      peak_speed: ``(..., n)`` ``max_k |qd_ik|`` [rad/s].
      energy: ``(...)`` positive mechanical work per cycle ``sum_i sum_k |tau_ik qd_ik| dt_k`` [J].
    """

    peak_torque: jax.Array
    rms_torque: jax.Array
    peak_speed: jax.Array
    energy: jax.Array


def torque_stats(tau, qd, dt) -> TorqueStats:
    """Peak and RMS torque, peak speed and energy of a cycle of ``N`` samples.

    Args:
      tau: ``(..., N, n)`` joint torques [N m] (:func:`inverse_dynamics` along a trajectory).
      qd: ``(..., N, n)`` joint velocities [rad/s] (:attr:`Trajectory.qd`).
      dt: ``(..., N)`` time weights [s] (:attr:`Trajectory.dt`).

    Returns:
      :class:`TorqueStats`. The net work ``sum_i int tau_i qd_i dt`` over a closed cycle is zero
      without friction (the arm returns to its state), so ``energy`` is the *absolute* work
      ``int |tau_i qd_i| dt``: what the motors must supply when braking energy is not recovered
      (no regeneration). Every entry is differentiable (the peaks are maxima: their gradient is
      that of the sample attaining it; the RMS of an identically zero torque has a zero gradient).
    """
    tau = jnp.asarray(tau)
    qd = jnp.asarray(qd)
    dt = jnp.asarray(dt)
    if tau.ndim < 2 or qd.shape[-2:] != tau.shape[-2:]:
        raise ValueError(f"tau and qd must have shape (..., N, n), got tau {tau.shape} and qd {qd.shape}")
    if dt.shape[-1:] != tau.shape[-2:-1]:
        raise ValueError(f"dt must have shape (..., N) with N = {tau.shape[-2]}, got {dt.shape}")
    w = dt[..., :, None]
    peak = max_at(jnp.abs(tau), -2)
    rms = safe_sqrt(jnp.sum(w * tau * tau, -2) / jnp.sum(w, -2))
    speed = max_at(jnp.abs(qd), -2)
    energy = jnp.sum(jnp.abs(tau * qd) * w, (-2, -1))
    return TorqueStats(peak, rms, speed, energy)


# --------------------------------------------------------------------------------------------
# Dynamics as named terms of a problem
# --------------------------------------------------------------------------------------------


@struct.dataclass(eq=False)
class Dynamics:
    """The dynamics terms of a :class:`~jaxmorph.problem.Problem`: the task path traversed once at
    a constant tip speed, the torques of the arm's IK postures along it, and motor limits.

    Args:
      mass: the :class:`MassModel` (default: aluminium rods of 20 mm radius, no motors, no payload,
        a horizontal plane).
      speed: the constant tip speed [m/s], or
      period: the cycle time [s] (then the speed is the path's length over it). Exactly one.
      torque_limit: optional motor torque limit [N m], one for every joint or one per joint.
      speed_limit: optional joint speed limit [rad/s], one for every joint or one per joint.

    The problem's terms gain, for joints ``i = 1..n``: ``peak_torque_i`` and ``rms_torque_i``
    [N m] and ``peak_speed_i`` [rad/s]; ``peak_torque`` (the largest over the joints), ``energy``
    (the positive mechanical work per cycle [J], :func:`torque_stats`), and with limits
    ``torque_excess`` / ``speed_excess``: ``sum_i [peak_i / limit_i - 1]_+``, 0 for a design
    within its motors' limits (a penalty to weigh in a composed reward). They are taken over the
    feasible samples (peaks over the samples of feasibility >= 1/2, means weighted by it), so
    they describe the path an arm executes in full when its coverage is 1. A pytree: every number
    is a leaf.
    """

    mass: MassModel = MassModel()
    speed: Any = None
    period: Any = None
    torque_limit: Any = None
    speed_limit: Any = None

    def __post_init__(self):
        if not isinstance(self.mass, MassModel):
            raise TypeError(f"mass must be a jaxmorph.dynamics.MassModel, got {self.mass!r}")
        if (self.speed is None) == (self.period is None):
            raise ValueError(f"give exactly one of speed and period, got speed={self.speed!r} and period={self.period!r}")
        for name in ("speed", "period", "torque_limit", "speed_limit"):
            value = getattr(self, name)
            if value is not None:
                _checks.check_positive_finite(name, value)

    def names(self, n: int) -> tuple[str, ...]:
        """The names of the terms it adds for an arm of ``n`` links."""
        per = tuple(f"{k}_{i}" for k in ("peak_torque", "rms_torque", "peak_speed") for i in range(1, n + 1))
        limits = (("torque_excess",) if self.torque_limit is not None else ()) + (
            ("speed_excess",) if self.speed_limit is not None else ())
        return per + ("peak_torque", "energy") + limits


def path_terms(spec: Dynamics, lengths, q, tip, feasible, base_angle=0.0) -> dict:
    """The terms of :class:`Dynamics` for one arm along one closed path: joint angles ``q``
    ``(N, n)`` (offsets included) and tip targets ``tip`` ``(N, 2)`` at the path's samples, in
    order, and each sample's feasibility ``(N,)``."""
    n = q.shape[-1]
    traj = joint_trajectory(q, tip, speed=spec.speed, period=spec.period)
    solve = inverse_dynamics_2r if n == 2 else inverse_dynamics
    tau = solve(lengths, q, traj.qd, traj.qdd, spec.mass, base_angle)
    counts = (feasible >= 0.5)[:, None]
    w = (traj.dt * feasible)[:, None]
    total = jnp.sum(w, 0)
    peak = max_at(jnp.where(counts, jnp.abs(tau), 0.0), 0)
    speed = max_at(jnp.where(counts, jnp.abs(traj.qd), 0.0), 0)
    rms = safe_sqrt(jnp.sum(w * tau * tau, 0) / jnp.where(total > 0, total, 1.0))
    out = {}
    for k, v in (("peak_torque", peak), ("rms_torque", rms), ("peak_speed", speed)):
        out.update({f"{k}_{i + 1}": v[i] for i in range(n)})
    out["peak_torque"] = max_at(peak)
    out["energy"] = jnp.sum(w * jnp.abs(tau * traj.qd))
    for name, limit, value in (("torque_excess", spec.torque_limit, peak), ("speed_excess", spec.speed_limit, speed)):
        if limit is not None:
            out[name] = jnp.sum(jnp.maximum(value / jnp.broadcast_to(jnp.asarray(limit, value.dtype), (n,)) - 1.0, 0.0))
    return out
