"""Tests of jaxmorph.dynamics: the mass model, RNEA, the mass matrix, the 2R closed form, path
timing and the torque criteria.

Each test checks an independent fact: Pinocchio's ``rnea`` and ``crba`` on planar models built here
from the raw rod/tube formulas and point masses; torques worked out by hand (a stretched arm held
against gravity, uniform circular motion); exact derivatives of a closed-form 2R IK along an
analytic path (``jax.jacfwd``, chain rule); Gauss-Legendre quadrature of the cycle time; central
finite differences of the criteria. Kept small: the module runs in well under 40 s on 2 cores.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmorph import dynamics as dyn

import pinocchio as pin  # noqa: E402  (in the dev extra: a missing checker is an error, not a skip)

# Compiled once per argument structure and shape, shared by the tests below.
rnea = jax.jit(dyn.inverse_dynamics)
rnea_2r = jax.jit(dyn.inverse_dynamics_2r)
mass_matrix = jax.jit(dyn.mass_matrix)
gravity_torques = jax.jit(dyn.gravity_torques)
timing = jax.jit(dyn.joint_trajectory)
inertials = jax.jit(dyn.link_inertials)
stats = jax.jit(dyn.torque_stats)

PAD = 720  # batched per-state calls are padded to this many rows: one program per arm size and model layout


def _pad(x):
    x = np.asarray(x)
    assert len(x) <= PAD
    return np.concatenate([x, np.repeat(x[-1:], PAD - len(x), 0)])


def rows(fn, lengths, *states, model, base=None):
    """``fn(lengths, *states, model[, base])`` on ``k`` states ``(k, n)`` (and base angles, one
    number or ``(k,)``), evaluated on the states padded to ``PAD`` rows: every call of one arm size
    and model layout is the same compiled program. Rows are independent, so the first ``k`` are
    those of the unpadded call."""
    k = len(states[0])
    args = [_pad(x) for x in states]
    if base is not None:
        args.append(_pad(np.broadcast_to(np.asarray(base, np.float64), (k,))))
    return np.asarray(fn(lengths, *args[: len(states)], model, *args[len(states):]))[:k]


def rod(rho, ro, ri, length):
    """Mass and COM inertia about z of a uniform tube of ``length`` (by the textbook formulas)."""
    m = rho * np.pi * (ro**2 - ri**2) * length
    return m, m * (length**2 / 12 + (ro**2 + ri**2) / 4)


def pinocchio_arm(lengths, rho, ro, ri, motors, payload, g, base_angle=0.0):
    """A planar chain of RZ joints in Pinocchio: each link a tube with its COM at L/2 and, as a
    separate point-mass inertia, the next joint's motor (or the payload) at its distal end."""
    model = pin.Model()
    parent = 0
    n = len(lengths)
    for i, length in enumerate(lengths):
        rot = pin.utils.rotate("z", base_angle) if i == 0 else np.eye(3)
        placement = pin.SE3(rot, np.array([0.0 if i == 0 else lengths[i - 1], 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        m, izz = rod(rho, ro, ri, length)
        ixx = m * (ro**2 + ri**2) / 2  # about the tube's own axis: irrelevant to planar motion
        body = pin.Inertia(m, np.array([length / 2, 0.0, 0.0]), np.diag([ixx, izz, izz]))
        point = motors[i + 1] if i < n - 1 else payload
        body = body + pin.Inertia(point, np.array([length, 0.0, 0.0]), np.zeros((3, 3)))
        model.appendBodyToJoint(jid, body, pin.SE3.Identity())
        parent = jid
    model.gravity = pin.Motion(np.array([0.0, -g, 0.0]), np.zeros(3))
    return model


def random_arm(rng, n, g):
    lengths = rng.uniform(0.1, 0.7, n)
    ro = rng.uniform(0.01, 0.04)
    ri = rng.uniform(0.0, 0.9) * ro
    rho = rng.uniform(1000.0, 8000.0)
    motors = rng.uniform(0.0, 2.0, n)
    payload = rng.uniform(0.0, 3.0)
    model = dyn.MassModel(density=rho, outer_radius=ro, inner_radius=ri, motor_mass=motors, payload=payload, gravity=g)
    return lengths, (rho, ro, ri, motors, payload, g), model


# --------------------------------------------------------------------------------------------
# Against Pinocchio
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_rnea_and_mass_matrix_match_pinocchio(x64, rng, n):
    for g in (0.0, 9.81):
        lengths, raw, model = random_arm(rng, n, g)
        base = rng.uniform(-np.pi, np.pi)
        pm = pinocchio_arm(lengths, *raw, base_angle=base)
        data = pm.createData()
        q, qd, qdd = (rng.uniform(-np.pi, np.pi, (6, n)), rng.normal(0, 3, (6, n)), rng.normal(0, 10, (6, n)))
        ours = rows(rnea, lengths, q, qd, qdd, model=model, base=base)
        ref = np.stack([pin.rnea(pm, data, *x) for x in zip(q, qd, qdd)])
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        mm = rows(mass_matrix, lengths, q, model=model)
        for k in range(len(q)):
            c = pin.crba(pm, data, q[k])
            c = np.triu(c) + np.triu(c, 1).T
            np.testing.assert_allclose(mm[k], c, rtol=1e-9, atol=1e-12 * np.abs(c).max())
        np.testing.assert_allclose(mm, np.swapaxes(mm, -1, -2), atol=1e-14 * np.abs(mm).max())
        grav = rows(gravity_torques, lengths, q, model=model, base=base)
        ref_g = np.stack([pin.computeGeneralizedGravity(pm, data, x) for x in q])
        np.testing.assert_allclose(grav, ref_g, rtol=1e-9, atol=1e-12 + 1e-9 * np.abs(ref_g).max())


def test_defaults_are_a_solid_aluminium_rod(x64):
    lengths = np.array([0.5, 0.3])
    m, c, izz = (np.asarray(x) for x in inertials(lengths))
    m_ref, i_ref = rod(2700.0, 0.02, 0.0, lengths)
    np.testing.assert_allclose(m, m_ref, rtol=1e-14)
    np.testing.assert_allclose(c, lengths / 2, rtol=1e-14)
    np.testing.assert_allclose(izz, i_ref, rtol=1e-14)
    assert float(np.asarray(gravity_torques(lengths, np.zeros(2)))[0]) == 0.0  # no gravity by default (indexed in NumPy, not op by op)


# --------------------------------------------------------------------------------------------
# The 2R closed form and torques by hand
# --------------------------------------------------------------------------------------------


def test_2r_closed_form_equals_rnea(x64, rng):
    for g in (0.0, 9.81):
        lengths, _, model = random_arm(rng, 2, g)
        q, qd, qdd = rng.uniform(-np.pi, np.pi, (64, 2)), rng.normal(0, 3, (64, 2)), rng.normal(0, 10, (64, 2))
        base = rng.uniform(-np.pi, np.pi, 64)
        a = rows(rnea, lengths, q, qd, qdd, model=model, base=base)  # the Pinocchio test's program (n = 2)
        b = np.asarray(rnea_2r(lengths, q, qd, qdd, model, base))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(a).max())
    with pytest.raises(ValueError, match="2 links"):
        dyn.inverse_dynamics_2r(np.ones(3), np.zeros(3), np.zeros(3), np.zeros(3))


def test_gravity_torques_of_a_stretched_arm_by_hand(x64):
    l1, l2, ro, rho, g, motor2, payload = 0.6, 0.4, 0.025, 2700.0, 9.81, 1.3, 0.8
    m1, m2 = rho * np.pi * ro**2 * l1, rho * np.pi * ro**2 * l2
    model = dyn.MassModel(density=rho, outer_radius=ro, motor_mass=[5.0, motor2], payload=payload, gravity=g)
    # the base angle passed (0.0, the default) in every call: one program for the three
    tau = np.asarray(gravity_torques(np.array([l1, l2]), np.zeros(2), model, 0.0))
    tau1 = g * (m1 * l1 / 2 + m2 * (l1 + l2 / 2) + payload * (l1 + l2) + motor2 * l1)
    tau2 = g * (m2 * l2 / 2 + payload * l2)
    np.testing.assert_allclose(tau, [tau1, tau2], rtol=1e-13)
    # Pointing straight up it takes no torque; turned by the base to point down, the torques flip.
    np.testing.assert_allclose(gravity_torques(np.array([l1, l2]), np.array([np.pi / 2, 0.0]), model, 0.0), 0, atol=1e-12)
    np.testing.assert_allclose(gravity_torques(np.array([l1, l2]), np.zeros(2), model, np.pi), [-tau1, -tau2], rtol=1e-12)


def test_uniform_circular_motion_by_hand(x64):
    """q2 fixed, q1 = omega t, no gravity. Both links turn rigidly at omega: link 2's COM (folded:
    mass m2' = m2 + P at c2' = (m2 L2/2 + P L2) / m2' from the elbow) has the centripetal
    acceleration -omega^2 (L1 e1 + c2' e2), so the moment about the elbow is
    tau2 = c2' e2 x (m2' a) = -m2' omega^2 L1 c2' (e2 x e1) = m2' L1 c2' sin(q2) omega^2, and the
    whole arm, turning at constant speed about the base, needs no torque there: tau1 = 0."""
    l1, l2, ro, rho, payload, omega, q2 = 0.5, 0.35, 0.02, 2700.0, 1.5, 2.3, -1.1
    m2 = rho * np.pi * ro**2 * l2
    model = dyn.MassModel(density=rho, outer_radius=ro, motor_mass=0.7, payload=payload)
    lengths = np.array([l1, l2])
    tau2 = l1 * (m2 * l2 / 2 + payload * l2) * np.sin(q2) * omega**2
    q = np.stack([np.linspace(-np.pi, np.pi, 7), np.full(7, q2)], -1)
    qd = np.tile([omega, 0.0], (7, 1))
    out = rows(rnea, lengths, q, qd, np.zeros_like(q), model=model, base=0.0)
    np.testing.assert_allclose(out[:, 0], 0.0, atol=1e-13)
    np.testing.assert_allclose(out[:, 1], tau2, rtol=1e-13)
    # The same through the timing of the circle it traces (centred at the base).
    tr, tip = centred_circle(lengths, q2, 720, omega)
    out = rows(rnea, lengths, tr[1], tr[0].qd, tr[0].qdd, model=model, base=0.0)
    np.testing.assert_allclose(out[:, 0], 0.0, atol=1e-9 * abs(tau2))
    np.testing.assert_allclose(out[:, 1], tau2, rtol=1e-9)


# --------------------------------------------------------------------------------------------
# Path timing
# --------------------------------------------------------------------------------------------


def centred_circle(lengths, q2, n, omega):
    """The trajectory of a 2R arm at fixed ``q2`` turning joint 1 once per cycle at ``omega``."""
    s = np.arange(n) / n
    q1 = np.mod(2 * np.pi * s + np.pi / 3 + np.pi, 2 * np.pi) - np.pi  # wraps once in the cycle
    q = np.stack([q1, np.full(n, q2)], -1)
    a12 = q1 + q2
    tip = np.stack([lengths[0] * np.cos(q1) + lengths[1] * np.cos(a12), lengths[0] * np.sin(q1) + lengths[1] * np.sin(a12)], -1)
    radius = np.hypot(*tip[0])
    return (timing(q, tip, speed=float(omega * radius)), q), tip  # a Python float, as the other timings' speeds


def test_timing_of_a_circle_centred_at_the_base_is_exact(x64):
    lengths, q2, omega = np.array([0.4, 0.25]), -0.9, 1.7
    (tr, q), tip = centred_circle(lengths, q2, 720, omega)
    np.testing.assert_allclose(tr.qd, np.tile([omega, 0.0], (720, 1)), atol=1e-9)
    np.testing.assert_allclose(tr.qdd, 0.0, atol=1e-9)
    period = 2 * np.pi / omega
    np.testing.assert_allclose(tr.t, np.arange(720) / 720 * period, atol=1e-9 * period)
    np.testing.assert_allclose(tr.dt, period / 720, rtol=1e-9)
    # The same from the period: the perimeter from the samples is the circle's.
    tr2 = timing(q, tip, period=period)
    np.testing.assert_allclose(tr2.qd, tr.qd, atol=1e-9)
    np.testing.assert_allclose(np.sum(np.asarray(tr2.dt)), period, rtol=1e-12)


L2R = (0.4, 0.3)


def ik_2r(p):
    """Closed-form elbow-up IK of the arm L2R (written here, independently of the library)."""
    l1, l2 = L2R
    c = (p[0] ** 2 + p[1] ** 2 - l1**2 - l2**2) / (2 * l1 * l2)
    t2 = -jnp.arccos(c)
    return jnp.stack([jnp.arctan2(p[1], p[0]) - jnp.arctan2(l2 * jnp.sin(t2), l1 + l2 * jnp.cos(t2)), t2])


def ellipse(s, axes):
    """An off-centre ellipse with semi-axes ``axes`` at its parameter ``s`` (one turn per unit)."""
    return jnp.array([0.3, 0.1]) + axes * jnp.stack([jnp.cos(2 * jnp.pi * s), jnp.sin(2 * jnp.pi * s)])


@jax.jit
def exact_timing(s, axes, v):
    """Exact ``qd, qdd`` along ``q(s) = IK(ellipse(s))`` at tip speed ``v`` (chain rule, jacfwd)."""
    qf = lambda u: ik_2r(ellipse(u, axes))  # noqa: E731
    sdot = lambda u: v / jnp.linalg.norm(jax.jacfwd(ellipse)(u, axes))  # noqa: E731

    def one(u):
        q1, q2, sd = jax.jacfwd(qf)(u), jax.jacfwd(jax.jacfwd(qf))(u), sdot(u)
        return q1 * sd, q2 * sd**2 + q1 * sd * jax.grad(sdot)(u)

    return jax.vmap(one)(s)


@jax.jit
def sampled_ellipse(s, axes):
    """Joint angles (closed-form IK) and tip positions at the samples ``s``."""
    tip = jax.vmap(ellipse, (0, None))(s, axes)
    return jax.vmap(ik_2r)(tip), tip


def on_samples(fn, s, *args):
    """``fn(s, *args)`` (one of the two above, each sample on its own) for the samples ``s`` ``(n,)``,
    padded to ``PAD`` entries: one program for every ``n``. NumPy out."""
    n = len(s)
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], fn(_pad(s), *args))


@jax.jit
def tip_speed(u, axes):
    """|p'(u)| of the ellipse at the parameters ``u`` (one program, not op-by-op)."""
    return jax.vmap(lambda x: jnp.linalg.norm(jax.jacfwd(ellipse)(x, axes)))(u)


def timing_errors(axes, v, n):
    s = np.arange(n) / n
    tr = timing(*on_samples(sampled_ellipse, s, axes), speed=v)
    qd, qdd = on_samples(exact_timing, s, axes, v)
    rel = lambda a, b: float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))  # noqa: E731
    return tr, rel(tr.qd, qd), rel(tr.qdd, qdd)


@pytest.mark.parametrize("axes", [(0.15, 0.15), (0.18, 0.09)], ids=["circle", "ellipse"])
def test_timing_off_centre_matches_exact_derivatives_at_4th_order(x64, axes):
    axes, v = np.asarray(axes), 0.5
    _, e1_360, e2_360 = timing_errors(axes, v, 360)
    tr, e1, e2 = timing_errors(axes, v, 720)
    # measured: qd 3.6e-8 (circle) and 3.8e-8 (ellipse), qdd 6.0e-8 and 6.7e-8 of the peaks
    assert e1 < 6e-8 and e2 < 1e-7, (e1, e2)
    assert 12 < e1_360 / e1 < 20 and 12 < e2_360 / e2 < 20, (e1_360 / e1, e2_360 / e2)  # 2^4 = 16
    # The time of each sample: int_0^s |p'(u)| / v du, by 8-point Gauss-Legendre on each step.
    x, w = np.polynomial.legendre.leggauss(8)
    h = 1 / 720
    nodes = (np.arange(720)[:, None] + (x + 1) / 2) * h
    speed = np.asarray(tip_speed(nodes.ravel(), axes))
    steps = (speed.reshape(720, 8) @ w) * h / 2 / v
    t_ref = np.concatenate([[0.0], np.cumsum(steps)[:-1]])
    np.testing.assert_allclose(tr.t, t_ref, atol=1e-10 * t_ref[-1])
    np.testing.assert_allclose(np.sum(np.asarray(tr.dt)), np.sum(steps), rtol=1e-9)  # the period


def test_timing_in_float32_loses_accelerations_as_n_squared():
    """Rounding of float32 angles (~1e-7) is amplified by the second difference as N^2: measured
    qdd errors of 2.9e-4 (N = 180) and 4.5e-3 (N = 720) of the peak, qd 1.2e-5 and 3.2e-5."""
    errors = []
    for n in (180, 720):
        with jax.enable_x64(True):  # the float64 path and its exact derivatives (the programs above)
            s = np.arange(n) / n
            axes = np.array([0.18, 0.09])
            q, tip = on_samples(sampled_ellipse, s, axes)
            qd, qdd = on_samples(exact_timing, s, axes, 0.5)
        tr = timing(np.asarray(q, np.float32), np.asarray(tip, np.float32), speed=0.5)
        assert tr.qd.dtype == jnp.float32
        tr = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), tr)
        errors.append((np.max(np.abs(tr.qd - qd)) / np.max(np.abs(qd)), np.max(np.abs(tr.qdd - qdd)) / np.max(np.abs(qdd))))
    (d1_180, d2_180), (d1_720, d2_720) = errors
    assert d1_180 < 5e-5 and d1_720 < 1e-4, errors
    assert d2_180 < 1e-3 and d2_720 < 1.5e-2, errors


def test_timing_rejects_bad_arguments():
    q, tip = np.zeros((8, 2)), np.stack([np.cos(np.arange(8)), np.sin(np.arange(8))], -1)
    with pytest.raises(ValueError, match="speed and period"):
        dyn.joint_trajectory(q, tip)
    with pytest.raises(ValueError, match="speed and period"):
        dyn.joint_trajectory(q, tip, speed=1.0, period=2.0)
    for kw, name in [({"speed": 0.0}, "speed"), ({"speed": -1.0}, "speed"), ({"period": -2.0}, "period"),
                     ({"period": np.nan}, "period"), ({"speed": np.ones(2)}, "speed")]:
        with pytest.raises(ValueError, match=name):
            dyn.joint_trajectory(q, tip, **kw)
    with pytest.raises(ValueError, match="q must"):
        dyn.joint_trajectory(np.zeros(8), tip, speed=1.0)
    with pytest.raises(ValueError, match="tip must"):
        dyn.joint_trajectory(q, np.zeros((8, 3)), speed=1.0)
    with pytest.raises(ValueError, match="same number of samples"):
        dyn.joint_trajectory(q, tip[:7], speed=1.0)
    with pytest.raises(ValueError, match="at least 5"):
        dyn.joint_trajectory(q[:4], tip[:4], speed=1.0)
    with pytest.raises(ValueError, match="shape"):
        dyn.inverse_dynamics(np.ones(3), np.zeros(2), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="motor_mass"):
        dyn.inverse_dynamics(np.ones(3), np.zeros(3), np.zeros(3), np.zeros(3), dyn.MassModel(motor_mass=[1.0, 2.0]))


def test_mass_model_validation_names_the_field():
    for kw, name in [({"density": -1.0}, "model.density"), ({"outer_radius": 0.0}, "model.outer_radius"),
                     ({"payload": np.nan}, "model.payload"), ({"motor_mass": [0.0, -1.0]}, "model.motor_mass"),
                     ({"gravity": -9.81}, "model.gravity"), ({"inner_radius": 0.02}, "model.inner_radius")]:
        with pytest.raises(ValueError, match=name):
            dyn.MassModel(**kw)
    with pytest.raises(ValueError, match="0.03"):
        dyn.MassModel(outer_radius=0.02, inner_radius=0.03)
    with pytest.raises(TypeError, match="MassModel"):
        dyn.inverse_dynamics(np.ones(2), np.zeros(2), np.zeros(2), np.zeros(2), {"density": 1.0})
    # traced fields are not checked; a model built inside jit works
    f = jax.jit(lambda d: dyn.link_inertials(jnp.ones(2), dyn.MassModel(density=d))[0])
    np.testing.assert_allclose(f(-1.0), -np.pi * 0.02**2, rtol=1e-6)


# --------------------------------------------------------------------------------------------
# Transformations, precision, criteria and gradients
# --------------------------------------------------------------------------------------------


def test_vmap_over_models_and_float32(rng):
    lengths, q, qd, qdd = rng.uniform(0.1, 0.6, 3), *rng.normal(size=(3, 3))
    models = dyn.MassModel(density=np.array([1000.0, 2700.0, 7800.0]), gravity=9.81, motor_mass=np.tile([0.0, 0.5, 0.2], (3, 1)))
    axes = dyn.MassModel(density=0, outer_radius=None, inner_radius=None, motor_mass=0, payload=None, gravity=None)
    batched = jax.jit(jax.vmap(lambda m: rnea(lengths, q, qd, qdd, m, 0.0), in_axes=(axes,)))(models)  # one program
    assert batched.dtype == jnp.float32 and batched.shape == (3, 3)
    # broadcasting of batched fields without vmap gives the same
    np.testing.assert_allclose(rnea(lengths, q, qd, qdd, models, 0.0), batched, rtol=1e-6)
    batched = np.asarray(batched)
    with jax.enable_x64(True):  # each model on its own, in float64 (one compiled program for the three)
        for k, d in enumerate([1000.0, 2700.0, 7800.0]):
            model = dyn.MassModel(density=d, gravity=9.81, motor_mass=[0.0, 0.5, 0.2])
            ref = np.asarray(rnea(lengths, q, qd, qdd, model))
            np.testing.assert_allclose(batched[k], ref, rtol=2e-5, atol=1e-5 * np.max(np.abs(ref)))


def test_torque_stats_by_hand():
    tau = np.array([[1.0, -2.0], [-3.0, 0.5], [2.0, 1.0]], np.float32)
    qd = np.array([[0.5, 1.0], [1.0, -4.0], [-2.0, 0.0]], np.float32)
    dt = np.array([0.1, 0.2, 0.3], np.float32)
    st = jax.tree_util.tree_map(np.asarray, stats(tau, qd, dt))  # NumPy from here: no op-by-op programs
    np.testing.assert_allclose(st.peak_torque, [3.0, 2.0])
    np.testing.assert_allclose(st.rms_torque, np.sqrt([(0.1 + 1.8 + 1.2) / 0.6, (0.4 + 0.05 + 0.3) / 0.6]), rtol=1e-6)
    np.testing.assert_allclose(st.peak_speed, [2.0, 4.0])
    np.testing.assert_allclose(st.energy, 0.1 * (0.5 + 2.0) + 0.2 * (3.0 + 2.0) + 0.3 * (4.0 + 0.0), rtol=1e-6)
    batched = stats(np.stack([tau, 2 * tau]), np.stack([qd, qd]), np.stack([dt, dt]))
    np.testing.assert_allclose(batched.energy, [st.energy, 2 * st.energy], rtol=1e-6)
    with pytest.raises(ValueError, match="dt"):
        dyn.torque_stats(tau, qd, dt[:2])


def test_net_work_over_a_cycle_is_zero_and_energy_is_not(x64):
    # 720 samples timed by period: the program of the centred circle's timing by period (measured
    # |net| / energy: 5.9e-9 here, 1.5e-6 at 180 samples)
    q, tip = on_samples(sampled_ellipse, np.arange(720) / 720, np.array([0.18, 0.09]))
    tr = jax.tree_util.tree_map(np.asarray, timing(q, tip, period=1.5))
    model = dyn.MassModel(motor_mass=1.0, payload=0.5, gravity=9.81)
    tau = rows(rnea, np.asarray(L2R), q, tr.qd, tr.qdd, model=model, base=0.0)  # the circular-motion test's program
    net = float(np.sum(tau * tr.qd * tr.dt[:, None]))
    energy = float(stats(tau, tr.qd, tr.dt).energy)
    assert energy > 0.1 and abs(net) < 1e-5 * energy, (net, energy)


def test_gradient_of_torque_criteria_matches_finite_differences(x64):
    """d/dL of a peak and an RMS torque and the energy along an ellipse tracked by a 2R arm (the
    IK, the timing and the dynamics all depend on L)."""
    s = np.arange(64) / 64
    model = dyn.MassModel(motor_mass=0.8, payload=0.5, gravity=9.81)

    def ik(lengths, p):
        l1, l2 = lengths
        c = (p[0] ** 2 + p[1] ** 2 - l1**2 - l2**2) / (2 * l1 * l2)
        t2 = -jnp.arccos(c)
        return jnp.stack([jnp.arctan2(p[1], p[0]) - jnp.arctan2(l2 * jnp.sin(t2), l1 + l2 * jnp.cos(t2)), t2])

    def criteria(lengths):
        tip = jax.vmap(ellipse, (0, None))(s, np.array([0.18, 0.09]))
        q = jax.vmap(ik, (None, 0))(lengths, tip)
        tr = dyn.joint_trajectory(q, tip, period=2.0)
        st = dyn.torque_stats(dyn.inverse_dynamics(lengths, q, tr.qd, tr.qdd, model), tr.qd, tr.dt)
        return jnp.stack([st.peak_torque[0], st.rms_torque[1], st.energy])

    @jax.jit
    def value_and_jacobian(lengths):  # reverse mode (what jax.grad and the gradient method use): one pullback per criterion
        value, pullback = jax.vjp(criteria, lengths)
        return value, jax.vmap(pullback)(jnp.eye(3))[0]

    lengths = np.asarray(L2R)
    jac = np.asarray(value_and_jacobian(lengths)[1])
    h, e = 1e-6, np.eye(2)
    f = lambda x: np.asarray(value_and_jacobian(x)[0])  # noqa: E731  (the criteria at x, from the same program)
    fd = np.stack([(f(lengths + h * e[i]) - f(lengths - h * e[i])) / (2 * h) for i in range(2)], -1)
    assert np.all(np.isfinite(jac))
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-7 * np.abs(fd).max())


# --------------------------------------------------------------------------------------------
# Dynamics terms of a problem, against Pinocchio along a spectrally differentiated path
# --------------------------------------------------------------------------------------------


@jax.jit
def coverage_and_criteria(prob, design):
    """The coverage and the criteria terms of one design (the space's design vector) of ``prob``:
    only the terms these tests read, so that XLA drops the rest of the program."""
    terms = prob.terms(prob.space.from_design(design))
    return terms.coverage, terms.criteria


def _spectral(q, order):
    """Derivatives ``d^order q / ds^order`` of unwrapped joint angles ``q`` ``(N, k)`` at ``s = j / N``
    of a closed path, by FFT: a joint that winds (turns ``2 pi w`` per cycle) is ``2 pi w s`` plus a
    periodic part."""
    n = q.shape[0]
    step = np.angle(np.exp(1j * (q[0] - q[-1])))  # the last sample back to the first, wrapped
    wind = q[-1] - q[0] + step  # the turn of each joint over a cycle
    s = np.arange(n)[:, None] / n
    f = q - wind * s
    k = np.fft.fftfreq(n, 1.0 / n) * 2j * np.pi
    if n % 2 == 0:
        k[n // 2] = 0.0  # the Nyquist mode carries no derivative
    d = np.real(np.fft.ifft((k[:, None] ** order) * np.fft.fft(f, axis=0), axis=0))
    return d + wind if order == 1 else d


def test_problem_dynamics_terms_equal_pinocchio_along_the_path(x64):
    """An ArmSpace problem with a placed, turned base and Dynamics: its peak and RMS torques, peak
    speeds and energy equal those of an independent pipeline: the elbow-up IK in NumPy, the joint
    rates by FFT differentiation of q(s) and the analytic time law of the ellipse, Pinocchio's
    rnea, and the sums written out here."""
    import jaxmorph as jm

    a, b, c, base, turn, n, period = 0.12, 0.08, (0.25, 0.15), (0.02, -0.03), 0.4, 360, 1.5
    raw = (2700.0, 0.02, 0.012, (0.0, 0.6), 0.8, 9.81)
    mass = dyn.MassModel(density=raw[0], outer_radius=raw[1], inner_radius=raw[2], motor_mass=raw[3],
                         payload=raw[4], gravity=raw[5])
    space = jm.ArmSpace(lengths=((0.1, 0.6), (0.1, 0.6)), base=base, base_angle=turn)
    prob = jm.Problem(jm.Ellipse(a, b, center=c), space, n_points=n,
                      dynamics=dyn.Dynamics(mass, period=period, torque_limit=(3.0, 1.0)))
    l1, l2 = 0.34, 0.21
    design = np.array([l1, l2, *base, turn, 0.0, 0.0])
    coverage, criteria = coverage_and_criteria(prob, design)
    assert float(coverage) == 1.0
    # the path, its derivatives in s, and the time law at a constant speed v = perimeter / period
    s = np.arange(n) / n
    t = 2 * np.pi * s
    p = np.stack([c[0] + a * np.cos(t), c[1] + b * np.sin(t)], -1)
    ps = 2 * np.pi * np.stack([-a * np.sin(t), b * np.cos(t)], -1)
    pss = -(2 * np.pi) ** 2 * np.stack([a * np.cos(t), b * np.sin(t)], -1)
    speed_s = np.linalg.norm(ps, axis=-1)
    v = np.mean(speed_s) / period  # the periodic trapezoid rule is spectrally accurate here
    sdot = v / speed_s
    sddot = -sdot * v * np.sum(ps * pss, -1) / speed_s**3
    # elbow-up IK in the base frame (theta2 <= 0), angles unwrapped along the path
    rel = p - np.array(base)
    r2 = np.sum(rel**2, -1)
    th2 = -np.arccos((r2 - l1**2 - l2**2) / (2 * l1 * l2))
    th1 = np.arctan2(rel[:, 1], rel[:, 0]) - np.arctan2(l2 * np.sin(th2), l1 + l2 * np.cos(th2)) - turn
    q = np.unwrap(np.stack([th1, th2], -1), axis=0)
    qs, qss = _spectral(q, 1), _spectral(q, 2)
    qd = qs * sdot[:, None]
    qdd = qss * (sdot**2)[:, None] + qs * sddot[:, None]
    model = pinocchio_arm([l1, l2], *raw, base_angle=turn)
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(n)])
    dt = (1.0 / n) / sdot
    expect = {
        "peak_torque_1": np.abs(tau[:, 0]).max(), "peak_torque_2": np.abs(tau[:, 1]).max(),
        "rms_torque_1": np.sqrt(np.sum(dt * tau[:, 0] ** 2) / np.sum(dt)),
        "rms_torque_2": np.sqrt(np.sum(dt * tau[:, 1] ** 2) / np.sum(dt)),
        "peak_speed_1": np.abs(qd[:, 0]).max(), "peak_speed_2": np.abs(qd[:, 1]).max(),
        "energy": np.sum(dt[:, None] * np.abs(tau * qd)),
    }
    expect["peak_torque"] = max(expect["peak_torque_1"], expect["peak_torque_2"])
    expect["torque_excess"] = max(expect["peak_torque_1"] / 3.0 - 1, 0) + max(expect["peak_torque_2"] / 1.0 - 1, 0)
    assert expect["torque_excess"] > 0  # the limits bind
    for k, want in expect.items():
        np.testing.assert_allclose(float(criteria[k]), want, rtol=1e-6, err_msg=k)


def test_nlink_dynamics_terms_equal_pinocchio_on_the_ik_postures(x64):
    """A 3-link problem's dynamics terms equal Pinocchio's rnea on the postures the library's IK
    gives along the path (two warm-started cycles, the second timed), with the joint rates by FFT
    differentiation and the analytic time law of the circle: the terms' own timing and RNEA are
    checked, the IK is the library's. They agree to about 1e-4: the 4th-order differences of the terms
    against the spectral ones, on postures solved to the IK's tolerance."""
    import jaxmorph as jm
    from jaxmorph.arms import IKConfig, _ik_path, default_posture

    radius, center, n, period = 0.3, (0.12, 0.0), 256, 2.0
    lengths = np.array([0.25, 0.2, 0.15])
    raw = (2700.0, 0.02, 0.0, (0.0, 0.5, 0.3), 0.4, 9.81)
    mass = dyn.MassModel(density=raw[0], outer_radius=raw[1], inner_radius=raw[2], motor_mass=raw[3],
                         payload=raw[4], gravity=raw[5])
    prob = jm.arms.problem(jm.Circle(radius, center=center), n=3, n_points=n,
                           dynamics=dyn.Dynamics(mass, period=period))
    coverage, criteria = coverage_and_criteria(prob, lengths)
    assert float(coverage) == 1.0
    pts = np.asarray(jax.jit(lambda task: task.sample(n))(jm.Circle(radius, center=center)))
    r = np.linalg.norm(pts, axis=-1)
    cfg = IKConfig(segment=n)
    targets = np.stack([r, np.zeros(n)], -1)
    ik_path = jax.jit(_ik_path, static_argnums=3)  # one program for both cycles (eager: op by op)
    q1 = ik_path(lengths, targets, np.asarray(jax.jit(default_posture, static_argnums=0)(3)), cfg)
    q = np.array(ik_path(lengths, targets, np.asarray(q1)[-1], cfg))
    q[:, 0] += np.arctan2(pts[:, 1], pts[:, 0])  # the postures turned back onto the points
    q = np.unwrap(q, axis=0)
    sdot = np.full(n, 1.0 / period)  # a circle at uniform parameter: s advances at 1 / period
    qd = _spectral(q, 1) * sdot[:, None]
    qdd = _spectral(q, 2) * (sdot**2)[:, None]
    model = pinocchio_arm(lengths, *raw)
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(n)])
    for i in range(3):
        scale = np.abs(tau[:, i]).max()
        np.testing.assert_allclose(float(criteria[f"peak_torque_{i + 1}"]), scale, rtol=5e-4)
        rms = np.sqrt(np.mean(tau[:, i] ** 2))
        np.testing.assert_allclose(float(criteria[f"rms_torque_{i + 1}"]), rms, rtol=5e-4)
