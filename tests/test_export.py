"""URDF and MJCF export, checked by independent loaders (MuJoCo for both files, Pinocchio for the
URDF), the readers' round trips, their errors, and the simulated execution of the worked example of
docs/cell.md in MuJoCo."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pinocchio
import pytest

import jaxmorph as jm
from jaxmorph import export
from jaxmorph.arms import forward_kinematics, jacobian
from jaxmorph.criteria import yoshikawa
from jaxmorph.dynamics import inverse_dynamics, link_inertials

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from cell_example import problems  # noqa: E402

MASS = jm.MassModel(density=2000.0, outer_radius=0.025, inner_radius=0.015, motor_mass=[0.7, 0.4, 0.3, 0.2][:2],
                    payload=0.5, gravity=9.81)
SCENE = jm.Scene((jm.Disc((0.4, 0.3), 0.05), jm.Polygon([(-0.3, 0.2), (-0.1, 0.25), (-0.2, 0.4)]),
                  jm.HalfPlane((0.0, -0.3), (0.1, 1.0))), clearance=0.01)


def _cases():
    """``(label, design, space, mass)``: a placed, turned 2R with offsets, limits and a scene; n = 3
    with offsets; n = 4 without."""
    arm = jm.ArmSpace(lengths=((0.1, 0.5), (0.1, 0.5)), base=(0.12, -0.07), base_angle=0.4, offsets=(0.3, -0.5),
                      limits=[(-1.0, 2.5), None], radius=0.015, scene=SCENE)
    return [
        ("2R", np.array([0.37, 0.23, 0.12, -0.07, 0.4, 0.3, -0.5]), arm, MASS),
        ("3-link", np.array([0.3, 0.2, 0.15, -0.6, 0.4]), jm.NLinkSpace(3, offsets=True, offset_low=-np.pi, offset_high=np.pi),
         jm.MassModel(motor_mass=0.3, payload=0.2, gravity=9.81)),
        ("4-link", np.array([0.25, 0.2, 0.15, 0.1]), jm.NLinkSpace(4), jm.MassModel(gravity=9.81, payload=1.0)),
    ]


# Compiled once per shape and shared (eager calls would compile every primitive on its own)
_fk = jax.jit(forward_kinematics)
_jac = jax.jit(jacobian)
_inverse_dynamics = jax.jit(inverse_dynamics)
_yoshikawa = jax.jit(yoshikawa)
_link_inertials = jax.jit(link_inertials)
_terms_at_design = jax.jit(lambda prob, d: prob.terms(prob.space.from_design(d)))
_distance = jax.jit(jm.scene.segment_distance)
_from_design = jax.jit(lambda space, d: space.from_design(d))

CASES = _cases()
IDS = [c[0] for c in CASES]


def _expected(design, space):
    """``(lengths, base, base_angle, offsets, limits)`` of a design, read from the design itself."""
    if isinstance(space, jm.ArmSpace):
        return design[:2], design[2:4], design[4], design[5:7], [(-1.0, 2.5), None]
    n = space.n
    offsets = np.r_[0.0, design[n:]] if space.offsets else np.zeros(n)
    return design[:n], np.zeros(2), 0.0, offsets, [None] * n


def _ours(design, space, q):
    """Tip ``(k, 2)`` and Jacobian ``(k, 2, n)`` of jaxmorph at joint variables ``q`` ``(k, n)``."""
    lengths, base, angle, offsets, _ = _expected(design, space)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    with jax.enable_x64(True):
        tip = np.asarray(_fk(jnp.asarray(lengths), jnp.asarray(q), jnp.asarray(offsets)))
        jac = np.asarray(_jac(jnp.asarray(lengths), jnp.asarray(q), jnp.asarray(offsets)))
    return base + tip @ rot.T, rot @ jac


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    made = {}
    for label, design, space, mass in CASES:
        u, m = out / f"{label}.urdf", out / f"{label}.xml"
        made[label] = (export.urdf(design, space, mass, path=u), export.mjcf(design, space, mass, path=m), u, m)
    return made


K = 1000  # joint samples per kinematics check: one shape, so _fk and _jac compile once per arm


def _random_q(rng, n, k=K):
    return rng.uniform(-np.pi, np.pi, (k, n))


@pytest.mark.parametrize("fmt", ["mjcf", "urdf"])
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_mujoco_kinematics_equal_ours(case, fmt, files, rng):
    label, design, space, _ = case
    u, m, _, _ = files[label]
    model = mujoco.MjModel.from_xml_string(m if fmt == "mjcf" else u)  # MuJoCo 4.1 reads URDF too
    data = mujoco.MjData(model)
    n = len(_expected(design, space)[0])
    assert model.nq == n and model.nv == n
    q = _random_q(rng, n)
    tips, jacs = _ours(design, space, q)
    last = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"link{n}")
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tip")
    jp, jr = np.zeros((3, n)), np.zeros((3, n))
    worst_x = worst_j = 0.0
    for k in range(len(q)):
        data.qpos[:] = q[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        if fmt == "mjcf":
            tip = data.site_xpos[site].copy()
            mujoco.mj_jacSite(model, data, jp, jr, site)
        else:  # MuJoCo fuses the URDF's fixed tip link into the last link: the tip is L_n along its x axis
            tip = data.xpos[last] + data.xmat[last].reshape(3, 3) @ np.array([_expected(design, space)[0][-1], 0, 0])
            mujoco.mj_jac(model, data, jp, jr, tip, last)
        worst_x = max(worst_x, np.max(np.abs(tip[:2] - tips[k])), abs(tip[2]))
        worst_j = max(worst_j, np.max(np.abs(jp[:2] - jacs[k])), np.max(np.abs(jp[2])))
        assert np.allclose(jr[:2], 0, atol=1e-12) and np.allclose(jr[2], 1, atol=1e-12)  # every joint about world z
    assert worst_x < 1e-9 and worst_j < 1e-9, (worst_x, worst_j)


def _pin(urdf_text, gravity):
    model = pinocchio.buildModelFromXML(urdf_text)
    model.gravity.linear = np.array([0.0, -gravity, 0.0])
    return model, model.createData()


def _pin_q(model, q):
    """Pinocchio's configuration of joint variables ``q``: a continuous joint is (cos, sin)."""
    out = np.zeros(model.nq)
    for i, joint in enumerate(model.joints[1:]):
        if joint.nq == 2:
            out[joint.idx_q:joint.idx_q + 2] = np.cos(q[i]), np.sin(q[i])
        else:
            out[joint.idx_q] = q[i]
    return out


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_pinocchio_kinematics_manipulability_and_rnea_equal_ours(case, files, rng):
    label, design, space, mass = case
    lengths, _, angle, offsets, _ = _expected(design, space)
    n = len(lengths)
    model, data = _pin(files[label][0], float(mass.gravity))
    assert model.nv == n
    frame = model.getFrameId("tip")
    k = K
    q, qd, qdd = _random_q(rng, n, k), rng.normal(0, 2, (k, n)), rng.normal(0, 5, (k, n))
    tips, jacs = _ours(design, space, q)
    with jax.enable_x64(True):
        tau = np.asarray(_inverse_dynamics(lengths, q + offsets, qd, qdd, mass, angle))
        w = np.asarray(_yoshikawa(jnp.asarray(jacs)))
    worst = np.zeros(4)
    for i in range(k):
        pq = _pin_q(model, q[i])
        pinocchio.forwardKinematics(model, data, pq)
        pinocchio.updateFramePlacements(model, data)
        jac = pinocchio.computeFrameJacobian(model, data, pq, frame, pinocchio.LOCAL_WORLD_ALIGNED)[:2]
        torque = pinocchio.rnea(model, data, pq, qd[i], qdd[i])
        w_pin = np.sqrt(np.linalg.det(jac @ jac.T))
        worst = np.maximum(worst, [np.max(np.abs(data.oMf[frame].translation[:2] - tips[i])),
                                   np.max(np.abs(jac - jacs[i])), abs(w_pin - w[i]),
                                   np.max(np.abs(torque - tau[i])) / max(1.0, np.max(np.abs(tau[i])))])
    assert np.all(worst < 1e-9), worst


@pytest.mark.parametrize("fmt", ["urdf", "mjcf"])
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_export_then_load_gives_the_same_arm(case, fmt, files):
    label, design, space, mass = case
    _, _, u, m = files[label]
    arm = export.load_urdf(u) if fmt == "urdf" else export.load_mjcf(m)
    lengths, base, angle, offsets, limits = _expected(design, space)
    with jax.enable_x64(True):
        mass_, com, izz = (np.asarray(x) for x in _link_inertials(lengths, mass))
    for got, want in ((arm.lengths, lengths), (arm.base, base), (arm.base_angle, angle), (arm.offsets, offsets),
                      (arm.mass, mass_), (arm.com[:, 0], com), (arm.com[:, 1], 0 * com), (arm.izz, izz)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert arm.limits == tuple(None if x is None else tuple(x) for x in limits)
    assert arm.radius == (space.radius if isinstance(space, jm.ArmSpace) else 0.0)
    assert arm.name == "jaxmorph_arm" and arm.n == len(lengths)
    assert arm.mass_model_matches(mass)


def test_a_loaded_arm_seeds_an_optimisation_and_scores_as_exported(files):
    label, design, space, mass = CASES[0]
    arm = export.load_mjcf(files[label][3])
    seeded = arm.space(scene=SCENE)
    np.testing.assert_allclose(arm.design, design, atol=1e-12)
    assert seeded.free == (0, 1) and np.all(np.abs(np.asarray(_from_design(seeded, arm.design))) < 1)
    task = jm.Ellipse(0.2, 0.12, center=(0.3, 0.25))
    with jax.enable_x64(True):
        ours = _terms_at_design(jm.Problem(task, space), jnp.asarray(design))
        theirs = _terms_at_design(jm.Problem(task, seeded), jnp.asarray(arm.design))
    np.testing.assert_allclose(float(theirs.coverage), float(ours.coverage), atol=1e-12)
    np.testing.assert_allclose(float(theirs.w_bar), float(ours.w_bar), rtol=1e-9)
    three = export.load_urdf(files["3-link"][2])
    s3 = three.space()
    assert isinstance(s3, jm.NLinkSpace) and s3.offsets and s3.n == 3
    np.testing.assert_allclose(three.design, CASES[1][1], atol=1e-12)
    assert np.all(np.abs(np.asarray(_from_design(s3, three.design))) < 1)


def test_the_mjcf_holds_the_scene_and_its_clearance(files):
    model = mujoco.MjModel.from_xml_string(files["2R"][1])
    names = [model.geom(i).name for i in range(model.ngeom)]
    assert names[:3] == ["obstacle1", "obstacle2", "obstacle3"] and {"link1", "link2"} <= set(names)
    types = [int(model.geom(f"obstacle{k}").type[0]) for k in (1, 2, 3)]
    assert types == [mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_MESH, mujoco.mjtGeom.mjGEOM_BOX]
    assert np.all(model.geom_margin[:3] == 0.01) and np.all(model.geom_gap[:3] == 0.01)
    np.testing.assert_allclose(model.opt.gravity, [0, -9.81, 0])
    assert model.nu == 2 and model.jnt_limited.tolist() == [1, 0]
    np.testing.assert_allclose(model.jnt_range[0], [-1.0, 2.5])
    # the link capsules keep the radius; the distance to each obstacle is jaxmorph's
    data = mujoco.MjData(model)
    design = CASES[0][1]
    qs = np.array([[0.3, 0.2], [1.9, -1.0], [-0.8, 2.0]])
    tips, _ = _ours(design, CASES[0][2], np.resize(qs, (K, 2)))  # padded to the kinematics tests' shape
    for q, tip in zip(qs, tips):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        theta = q + design[5:7]
        elbow = design[2:4] + design[0] * np.array([np.cos(design[4] + theta[0]), np.sin(design[4] + theta[0])])
        for link, (a, b) in (("link1", (design[2:4], elbow)), ("link2", (elbow, tip))):
            g1 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, link)
            for k, ob in enumerate(SCENE.obstacles):
                g2 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{k + 1}")
                theirs = mujoco.mj_geomDistance(model, data, g1, g2, 10.0, None)
                with jax.enable_x64(True):
                    ours = float(_distance(ob, jnp.asarray(a), jnp.asarray(b))) - 0.015
                assert abs(theirs - ours) < (1e-7 if ours > 0 else 2e-5), (link, k, theirs, ours)


def test_boxspace_and_problem_defaults(tmp_path):
    text = export.urdf([0.3, 0.2, 1.0], jm.BoxSpace())
    arm = export.load_urdf(_put(tmp_path / "box.urdf", text))
    np.testing.assert_allclose(arm.lengths, [0.3, 0.2], atol=0)
    with jax.enable_x64(True):
        np.testing.assert_allclose(arm.mass, np.asarray(_link_inertials(np.array([0.3, 0.2]), jm.MassModel())[0]))
    heavy = jm.MassModel(payload=2.0, gravity=9.81)
    prob = jm.Problem(jm.Ellipse(0.3, 0.2), jm.ArmSpace(), dynamics=jm.Dynamics(mass=heavy, period=2.0))
    arm = export.load_mjcf(_put(tmp_path / "p.xml", export.mjcf([0.3, 0.2, 0, 0, 0, 0, 0], prob)))
    assert arm.mass_model_matches(heavy) and not arm.mass_model_matches(jm.MassModel())


def _put(path, text):
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------
# Errors: clear, naming the culprit, no partial result, no file
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad, match", [
    (np.zeros(6), r"design must be the full ArmSpace design .* shape \(7,\), got shape \(6,\)"),
    ([0.3, 0.2, 0, 0, 0, 0, np.nan], "design"),
    ([0.3, 0.2, 0.5, 0, 0, 0, 0], r"fixed entries"),
    ([-0.3, 0.2, 0, 0, 0, 0, 0], "link lengths must be > 0"),
])
@pytest.mark.parametrize("fmt", ["urdf", "mjcf"])
def test_a_wrong_design_is_a_valueerror_and_writes_nothing(bad, match, fmt, tmp_path):
    out = tmp_path / "arm.out"
    with pytest.raises(ValueError, match=match):
        getattr(export, fmt)(bad, jm.ArmSpace(), path=out)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_wrong_arguments_are_named(tmp_path):
    with pytest.raises(ValueError, match="NLinkSpace design of 3 lengths"):
        export.urdf([0.1, 0.2], jm.NLinkSpace(3))
    with pytest.raises(TypeError, match="problem_or_space"):
        export.mjcf([0.1, 0.2, 0.3], jm.PhiSpace(0.4, 1e-3))
    with pytest.raises(TypeError, match="mass"):
        export.mjcf([0.1, 0.2, 0.3], jm.BoxSpace(), mass=3.0)
    with pytest.raises(ValueError, match="name"):
        export.urdf([0.1, 0.2, 0.3], jm.BoxSpace(), name="a<b")
    with pytest.raises(ValueError, match="zero or undefined mass"):
        export.urdf([0.1, 0.2, 0.3], jm.BoxSpace(), mass=jm.MassModel(density=0.0))


GOOD_URDF = export.urdf(CASES[1][1], CASES[1][2], CASES[1][3])
GOOD_MJCF = export.mjcf(CASES[0][1], CASES[0][2], CASES[0][3])


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace('name="joint2" type="continuous"', 'name="joint2" type="prismatic"'), r"joint 'joint2' is 'prismatic'"),
    (lambda s: s.replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>', 1), r"joint 'joint1' turns about \[1.0, 0.0, 0.0\]"),
    (lambda s: s.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 -1"/>', 1), r"joint 'joint1' turns about"),
    (lambda s: s.replace('rpy="0.0 0.0 -0.6"', 'rpy="0.2 0.0 -0.6"'), r"joint 'joint2' origin: the frame is tilted"),
    (lambda s: s.replace("</robot>", '<joint name="extra" type="fixed"><parent link="link1"/><child link="x"/></joint>'
                                     '<link name="x"/></robot>'), r"link 'link1' branches into joints \['joint2', 'extra'\]"),
    (lambda s: s.replace("<robot", "<robut", 1), "not well-formed"),
    (lambda s: s[: len(s) // 2], "not well-formed"),
    (lambda s: s.replace('<mass value="', '<mass value="x'), r"mass value"),
    (lambda s: s.replace('<link name="tip"/>', "").replace(s[s.index('  <joint name="tip_joint"'):s.index('<link name="tip"/>')], ""),
     "no tip"),
])
def test_a_bad_urdf_is_a_valueerror_naming_the_joint_or_file(edit, match, tmp_path):
    path = _put(tmp_path / "bad.urdf", edit(GOOD_URDF))
    with pytest.raises(ValueError, match=match) as info:
        export.load_urdf(path)
    if "well-formed" in match:
        assert str(path) in str(info.value)


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace('name="joint2" type="hinge"', 'name="joint2" type="slide"'), r"joint 'joint2' is 'slide'"),
    (lambda s: s.replace('name="joint1" type="hinge" axis="0 0 1"', 'name="joint1" type="hinge" axis="0 1 0"'),
     r"joint 'joint1' turns about \[0.0, 1.0, 0.0\]"),
    (lambda s: s.replace('<body name="link2" pos="0.37 0.0 0.0" euler="0.0 0.0 -0.5">',
                         '<body name="link2" pos="0.37 0.0 0.0" euler="0.3 0.0 -0.5">'), r"body 'link2': the frame is tilted"),
    (lambda s: s.replace('<site name="tip"', ''.join(f'<body name="{b}"><joint name="j{b}"/><inertial pos="0 0 0" '
                                                     'mass="1" diaginertia="1 1 1"/></body>' for b in ("side", "other"))
                         + '<site name="tip"'), r"body 'link2' branches into bodies \['side', 'other'\]"),
    (lambda s: s.replace("</mujoco>", ""), "not well-formed"),
    (lambda s: s.replace('<site name="tip"', '<site name="a"/><site name="b"'), "no tip"),
])
def test_a_bad_mjcf_is_a_valueerror_naming_the_joint_or_body(edit, match, tmp_path):
    text = edit(GOOD_MJCF)
    assert text != GOOD_MJCF
    with pytest.raises(ValueError, match=match):
        export.load_mjcf(_put(tmp_path / "bad.xml", text))


def test_mjcf_orientations_in_degrees_quaternions_and_ref(tmp_path):
    """Another author's planar MJCF: degrees, a quaternion, a static mount body, a ``ref``."""
    q = float(np.cos(0.25)), 0.0, 0.0, float(np.sin(0.25))  # a turn of 0.5 rad about z
    text = f"""<mujoco model="other"><worldbody>
      <body name="mount" pos="0.2 0.1 0.3" quat="{' '.join(map(repr, q))}">
        <body name="a" euler="0 0 30"><joint name="ja" range="-90 90" ref="10"/>
          <inertial pos="0.1 0.02 0" mass="1" diaginertia="0.01 0.02 0.03"/><geom type="capsule" size="0.01" fromto="0 0 0 0.3 0 0"/>
          <body name="b" pos="0.3 0 0"><joint name="jb" axis="0 0 2"/>
            <inertial pos="0.1 0 0" mass="0.5" diaginertia="0.01 0.03 0.04"/><site pos="0 0.2 0"/></body></body></body>
    </worldbody></mujoco>"""
    arm = export.load_mjcf(_put(tmp_path / "o.xml", text))
    deg = np.pi / 180
    np.testing.assert_allclose(arm.lengths, [0.3, 0.2], atol=1e-15)
    np.testing.assert_allclose(arm.base, [0.2, 0.1], atol=1e-15)
    np.testing.assert_allclose(arm.base_angle, 0.5, atol=1e-15)
    np.testing.assert_allclose(arm.offsets, [20 * deg, np.pi / 2], atol=1e-15)  # ref moves q = 0; the tip is along y
    assert arm.limits == ((-90 * deg, 90 * deg), None) and arm.radius == 0.01
    np.testing.assert_allclose(arm.com, [[0.1, 0.02], [0.0, -0.1]], atol=1e-15)
    np.testing.assert_allclose(arm.izz, [0.03, 0.04])
    # MuJoCo agrees on the tip, with qpos = our q
    model = mujoco.MjModel.from_xml_string(text)
    data = mujoco.MjData(model)
    for qv in ([0.3, -0.4], [1.0, 2.0]):
        data.qpos[:] = qv
        mujoco.mj_kinematics(model, data)
        tip = arm.base + np.array(_fk(arm.lengths, np.asarray(qv) + arm.offsets, None)) @ np.array(
            [[np.cos(0.5), np.sin(0.5)], [-np.sin(0.5), np.cos(0.5)]])
        np.testing.assert_allclose(data.site_xpos[0][:2], tip, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Simulated execution of the worked example of docs/cell.md
# ---------------------------------------------------------------------------------------------


def test_the_feasible_optimum_runs_the_path_without_contact_and_the_unconstrained_one_collides():
    free, real = problems()
    constrained = np.array([0.35795972, 0.28966693, 0, 0, 0, 0, 0])  # docs/cell.md's optimum
    run = export.simulate(constrained, real, n_points=120)
    assert run.feasible_share == 1.0
    assert run.contact_steps == 0 and run.touch_steps == 0 and run.pairs == () and not run.collided
    assert run.tracking_error < 0.01  # the rectangle's corners at 0.6 m/s: mm, not more
    slow = export.simulate(constrained, real, n_points=120, period=6.0)
    assert slow.tracking_error < run.tracking_error / 2 and not slow.collided
    unconstrained = np.array([0.4114, 0.1802, 0, 0, 0, 0, 0])
    bad = export.simulate(unconstrained, real, n_points=120)
    assert bad.feasible_share < 0.9
    assert bad.collided and bad.touch_steps > 0 and bad.min_distance < 0
    assert ("link1", "obstacle2") in bad.pairs  # the post


def test_simulate_checks_its_arguments():
    free, real = problems()
    with pytest.raises(ValueError, match="design"):
        export.simulate(np.zeros(3), real)
    with pytest.raises(ValueError, match="at most one of period and speed"):
        export.simulate(np.r_[0.3, 0.2, np.zeros(5)], real, period=1.0, speed=1.0)


# ---------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------

CELL_TOML = """
[task]
kind = "rectangle"
width = 0.40
height = 0.20
center = [0.05, 0.40]

[arm]
limits = [[0.0, 3.141592653589793], [-2.2, 2.2]]
radius = 0.02
branch = "best"

[scene]
clearance = 0.01
[[scene.obstacle]]
kind = "halfplane"
point = [0.0, -0.05]
normal = [0.0, 1.0]
[[scene.obstacle]]
kind = "disc"
center = [-0.05, 0.12]
radius = 0.05

[reward]
n_points = 240
"""


def test_the_export_command_writes_a_file_that_loads_back(tmp_path, capsys):
    from jaxmorph.cli import main

    toml = _put(tmp_path / "cell.toml", CELL_TOML)
    for fmt, load in (("mjcf", export.load_mjcf), ("urdf", export.load_urdf)):
        out = tmp_path / f"arm.{fmt}"
        assert main(["export", str(toml), "--design", "0.358", "0.2897", "--format", fmt, "--out", str(out)]) == 0
        arm = load(out)
        np.testing.assert_allclose(arm.lengths, [0.358, 0.2897], atol=0)
        assert arm.limits == ((0.0, np.pi), (-2.2, 2.2)) and arm.radius == 0.02
        assert f"wrote {out}" in capsys.readouterr().out
    full = tmp_path / "full.xml"
    assert main(["export", str(toml), "--design", "0.358", "0.2897", "0", "0", "0", "0", "0", "--out", str(full)]) == 0
    assert export.load_mjcf(full).lengths.tolist() == [0.358, 0.2897]
    for argv, msg in ((["--design", "0.3"], "--design takes 2 values"), (["--design", "x", "y"], "must be numbers"),
                      (["--design", "0.3", "0.2", "0.1", "0", "0", "0", "0"], "fixed entries"),
                      (["--design", "0.3", "0.2", "--format", "sdf"], "invalid choice")):
        out = tmp_path / "never.xml"
        with pytest.raises(SystemExit) as exc:
            main(["export", str(toml), *argv, "--out", str(out)])
        assert exc.value.code == 2 and msg in capsys.readouterr().err and not out.exists()
