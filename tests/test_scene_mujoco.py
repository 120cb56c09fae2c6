"""Link-to-obstacle distances against MuJoCo's collision detection (``mujoco.mj_geomDistance``).

The planar cell is laid in MuJoCo's z = 0 plane: a link is a capsule of its radius along the
segment, a disc a tall vertical cylinder, a convex polygon a tall prism (a mesh of its corners at
z = +-1), a half-plane MuJoCo's plane with the same normal. The shapes are tall, so the 3-D signed
distance MuJoCo computes (negative: penetration depth) is the planar one: jaxmorph's
``segment_distance(obstacle, a, b) - radius``. MuJoCo's convex solver stops at its own tolerance,
so gaps agree to 1e-7 and depths to 2e-5.
"""

from __future__ import annotations

import jax
import mujoco  # installed with brax, in the dev extra
import numpy as np

from jaxmorph.scene import Disc, HalfPlane, Polygon, segment_distance

distance = jax.jit(segment_distance)  # one program per obstacle kind (and corner count)


def _model(corners, center, radius, point, normal):
    corners, center, point, normal = (np.asarray(x, float).tolist() for x in (corners, center, point, normal))
    radius = float(radius)
    verts = " ".join(f"{x!r} {y!r} {z}" for x, y in corners for z in (-1.0, 1.0))
    xml = f"""<mujoco><asset><mesh name="prism" vertex="{verts}"/></asset><worldbody>
      <geom name="link" type="capsule" fromto="0 0 0 0.3 0.1 0" size="0.01"/>
      <geom name="disc" type="cylinder" pos="{center[0]!r} {center[1]!r} 0" size="{radius!r} 1.0"/>
      <geom name="polygon" type="mesh" mesh="prism"/>
      <geom name="plane" type="plane" pos="{point[0]!r} {point[1]!r} 0" zaxis="{normal[0]!r} {normal[1]!r} 0"
            size="5 5 0.1"/>
    </worldbody></mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def _mujoco_distance(m, d, a, b, rho, name):
    """MuJoCo's signed distance between the capsule along [a, b] (radius rho) and geom ``name``."""
    u = np.r_[b - a, 0.0]
    length = np.linalg.norm(u)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, u / length)
    m.geom_pos[0], m.geom_quat[0] = np.r_[(a + b) / 2, 0.0], quat
    m.geom_size[0, :2] = [rho, length / 2]
    mujoco.mj_kinematics(m, d)
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
    return mujoco.mj_geomDistance(m, d, 0, gid, 10.0, np.zeros(6))


def test_capsule_distances_equal_mujocos_apart_and_overlapping(rng):
    pairs = {"disc": [], "polygon": [], "plane": []}
    with jax.enable_x64(True):
        for _ in range(8):
            ang = 2 * np.pi * (np.arange(5) + rng.uniform(-0.4, 0.4, 5)) / 5
            corners = rng.uniform(-0.3, 0.3, 2) + rng.uniform(0.1, 0.3) * np.stack([np.cos(ang), np.sin(ang)], -1)
            center, radius = rng.uniform(-0.4, 0.4, 2), rng.uniform(0.05, 0.3)
            normal = rng.normal(size=2)
            normal /= np.linalg.norm(normal)
            point = rng.uniform(-0.3, 0.3, 2)
            m = _model(corners, center, radius, point, normal)
            d = mujoco.MjData(m)
            a, b = rng.uniform(-0.6, 0.6, (10, 2)), rng.uniform(-0.6, 0.6, (10, 2))
            rho = rng.uniform(0.001, 0.03, 10)
            for name, ob in (("disc", Disc(center, radius)), ("polygon", Polygon(corners)),
                             ("plane", HalfPlane(point, normal))):
                ours = np.asarray(distance(ob, a, b)) - rho
                for k in range(10):
                    pairs[name].append((ours[k], _mujoco_distance(m, d, a[k], b[k], rho[k], name)))
    for name, p in pairs.items():
        p = np.array(p)
        apart = p[:, 1] > 0
        assert apart.sum() > 5 and (~apart).sum() > 5, name  # both cases were drawn
        np.testing.assert_allclose(p[apart, 0], p[apart, 1], atol=1e-7, err_msg=name)
        np.testing.assert_allclose(p[~apart, 0], p[~apart, 1], atol=2e-5, err_msg=name)


def test_postures_on_both_branches_are_mujocos_forward_kinematics(rng):
    """The angles ``cell.postures`` returns, set as MuJoCo's hinge angles, put MuJoCo's elbow and
    tip where ``postures`` says, for a placed and turned base."""
    import jax.numpy as jnp

    from jaxmorph.cell import postures

    l1, l2, bx, by, beta = 0.31, 0.17, 0.05, -0.02, 0.4
    xml = f"""<mujoco><compiler angle="radian"/><worldbody>
      <body name="base" pos="{bx} {by} 0" euler="0 0 {beta}"><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
        <joint name="q1" type="hinge" axis="0 0 1"/>
        <body name="upper" pos="0 0 0"><site name="shoulder"/>
          <body name="fore" pos="{l1} 0 0"><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
            <joint name="q2" type="hinge" axis="0 0 1"/><site name="elbow"/>
            <site name="tip" pos="{l2} 0 0"/>
          </body>
        </body>
      </body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    pts = rng.uniform(-0.45, 0.45, (50, 2))
    with jax.enable_x64(True):
        design = jnp.array([l1, l2, bx, by, beta, 0.0, 0.0])
        for down in (False, True):
            theta, joints = (np.asarray(x) for x in postures(design, jnp.asarray(pts), down))
            for k in range(len(pts)):
                d.qpos[:] = theta[k]
                mujoco.mj_kinematics(m, d)
                sites = [d.site(n).xpos[:2] for n in ("shoulder", "elbow", "tip")]
                np.testing.assert_allclose(np.array(sites), joints[k], atol=1e-12)
