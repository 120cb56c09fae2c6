"""An arm of n >= 3 links in a cell (jaxmorph.nlink_cell through jm.ArmSpace) against independent
computations:

* forward kinematics and the SE(2) Jacobian (3 x n) against Pinocchio, to 1e-12 in float64;
* the joint-limited IK against the Robotics Toolbox's ``ik_LM`` with joint limits, on random targets
  (the solutions' forward kinematics by Pinocchio, their limits, the feasibility decisions);
* self-collision distances against a NumPy brute force (a convex minimisation per pair);
* a 3-link arm on a circle whose joint-1 limit leaves the arc counted by hand, at many link lengths
  (the library's dense-grid optimum of a coverage reward against the hand count's);
* the smooth reward tending to the exact one as the temperature goes to 0, with finite gradients;
* the spline task's arc-length sampling and tangents against NumPy quadrature and differences;
* a problem file of an n-link cell, and ``jaxmorph show`` drawing it.

One compiled program per structure, shared through module-level jitted functions: the module runs
in about 25 s on 2 cores.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import nlink_cell as nc
from jaxmorph import problem_file
from jaxmorph.arms import IKConfig
from jaxmorph.reward import reward_from_terms

import pinocchio as pin  # noqa: E402  (in the dev extra: a missing checker is an error, not a skip)
import roboticstoolbox as rtb  # noqa: E402

fk = jax.jit(nc.forward_kinematics)
jac = jax.jit(nc.jacobian, static_argnums=2)
self_dist = jax.jit(nc.self_distances)
grad_det3 = jax.jit(nc._grad_det3)


def pinocchio_arm(design, n):
    """A planar chain of RZ joints in Pinocchio: the base placed and turned, joint i at L_{i-1} along
    link i-1, a tool frame at Ln along the last link."""
    lengths, base, angle = design[:n], design[n:n + 2], design[n + 2]
    model = pin.Model()
    parent, placement = 0, pin.SE3(pin.utils.rotate("z", angle), np.array([base[0], base[1], 0.0]))
    for i in range(n):
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        model.appendBodyToJoint(parent, pin.Inertia.Identity(), pin.SE3.Identity())
        placement = pin.SE3(np.eye(3), np.array([lengths[i], 0.0, 0.0]))
    tool = model.addFrame(pin.Frame("tool", parent, 0, placement, pin.FrameType.OP_FRAME))
    return model, tool


def pin_fk(model, tool, q):
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    m = data.oMf[tool]
    return m.translation[:2], np.arctan2(m.rotation[1, 0], m.rotation[0, 0]), data


def random_design(rng, n):
    return np.r_[rng.uniform(0.1, 0.4, n), rng.uniform(-0.3, 0.3, 2), rng.uniform(-np.pi, np.pi, 1 + n)]


# ----------------------------------------------------------------------------------------------
# Kinematics against Pinocchio


@pytest.mark.parametrize("n", [3, 5])
def test_fk_and_se2_jacobian_equal_pinocchio(x64, rng, n):
    for _ in range(4):
        design = random_design(rng, n)
        q = rng.uniform(-np.pi, np.pi, n)
        model, tool = pinocchio_arm(design, n)
        pq = q + design[n + 3:]  # Pinocchio's joints carry the offsets
        tip, angle, data = pin_fk(model, tool, pq)
        joints, phi = (np.asarray(x) for x in fk(design, q))
        np.testing.assert_allclose(joints[-1], tip, atol=1e-12)
        np.testing.assert_allclose(joints[1:-1], [data.oMi[i + 1].translation[:2] for i in range(1, n)], atol=1e-12)
        assert abs(np.angle(np.exp(1j * (float(phi) - angle)))) < 1e-12
        j6 = pin.computeFrameJacobian(model, data, pq, tool, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(np.asarray(jac(design, q, 3)), j6[[0, 1, 5]], atol=1e-12)


def test_null_space_gradient_of_the_se2_manipulability_is_its_derivative(x64, rng):
    """The closed form the IK's null-space step uses, against central differences."""
    n, ell = 5, 0.13
    lengths, theta = rng.uniform(0.1, 0.4, n), rng.uniform(-3, 3, n)

    def det(t):
        j = np.asarray(jac(np.r_[lengths, np.zeros(n + 3)], t, 3)) * [[1], [1], [ell]]
        return np.linalg.det(j @ j.T)

    j = np.asarray(jac(np.r_[lengths, np.zeros(n + 3)], theta, 3)) * [[1], [1], [ell]]
    g = np.asarray(grad_det3(lengths, theta, j))
    h = 1e-6
    fd = [(det(theta + h * e) - det(theta - h * e)) / (2 * h) for e in np.eye(n)]
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-10)  # differences of an O(1e-3) determinant


# ----------------------------------------------------------------------------------------------
# Joint-limited IK against the Robotics Toolbox

N_IK, LIM_IK = 4, np.array([[-1.5, 1.5], [-2.0, 0.3], [-2.0, 2.0], [-1.0, 1.0]])
DESIGN_IK = np.r_[0.3, 0.25, 0.2, 0.1, 0.05, -0.02, 0.3, 0.1, -0.2, 0.0, 0.2]
ik_batch = jax.jit(jax.vmap(lambda d, t: nc.inverse_kinematics(d, t[None], LIM_IK, config=IKConfig(segment=1)),
                            (None, 0)))


def rtb_arm(design, n, limits):
    """The same chain as a Robotics Toolbox ETS (base translation and turn, then Rz(q_i + o_i) tx(L_i)
    per link: the offsets as fixed rotations, the limits on q_i)."""
    lengths, base, angle, offsets = design[:n], design[n:n + 2], design[n + 2], design[n + 3:]
    ets = [rtb.ET.tx(base[0]), rtb.ET.ty(base[1]), rtb.ET.Rz(angle)]
    for i in range(n):
        ets += [rtb.ET.Rz(offsets[i]), rtb.ET.Rz(qlim=limits[i]), rtb.ET.tx(lengths[i])]
    return rtb.ETS(ets)


@pytest.mark.parametrize("rows", [3])  # the position-only IK: the hand-counted circles below
def test_limited_ik_agrees_with_robotics_toolbox(x64, rng, rows):
    n, m = N_IK, 60
    model, tool = pinocchio_arm(DESIGN_IK, n)
    ets = rtb_arm(DESIGN_IK, n, LIM_IK)
    # targets: half posed within the limits (reachable), half anywhere in the free arm's annulus
    q_true = rng.uniform(LIM_IK[:, 0], LIM_IK[:, 1], (m, n))
    targets = np.array([np.r_[pin_fk(model, tool, q + DESIGN_IK[n + 3:])[:2]] for q in q_true])
    free = rng.uniform(-np.pi, np.pi, (m // 2, n))
    targets[m // 2:] = [np.r_[pin_fk(model, tool, q + DESIGN_IK[n + 3:])[:2]] for q in free]
    targets = np.c_[targets[:, :2], targets[:, 2]][:, :rows]
    q, err = ik_batch(DESIGN_IK, targets)
    q, err = np.asarray(q)[:, 0], np.asarray(err)[:, 0]
    tol = IKConfig().tol * DESIGN_IK[:n].sum()
    ours = err <= tol
    assert np.all((q >= LIM_IK[:, 0]) & (q <= LIM_IK[:, 1]))  # every posture within the limits
    for k in np.flatnonzero(ours):  # a solved target is reached (Pinocchio's forward kinematics)
        tip, angle, _ = pin_fk(model, tool, q[k] + DESIGN_IK[n + 3:])
        assert np.linalg.norm(tip - targets[k, :2]) <= tol
        if rows == 3:
            assert abs(np.angle(np.exp(1j * (angle - targets[k, 2])))) * 0.1 <= tol
    mask = np.array([1, 1, 0, 0, 0, 1.0 if rows == 3 else 0.0])
    theirs = []
    for t in targets:
        pose = np.eye(4)
        phi = t[2] if rows == 3 else 0.0
        pose[:2, :2] = [[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]]
        pose[:2, 3] = t[:2]
        sol = ets.ik_LM(pose, mask=mask, joint_limits=True, tol=1e-12, slimit=100)
        theirs.append(bool(sol.success))
        if sol.success:
            assert np.all((sol.q >= LIM_IK[:, 0] - 1e-9) & (sol.q <= LIM_IK[:, 1] + 1e-9))
    theirs = np.array(theirs)
    assert theirs[: m // 2].all()  # the posed targets are reachable within the limits
    # a single local solve from the elbow-up start, against the toolbox's 100 random restarts
    assert np.mean(ours[: m // 2]) >= 0.9, ours.astype(int)
    assert np.mean(ours == theirs) >= 0.85, (ours.astype(int), theirs.astype(int))


# ----------------------------------------------------------------------------------------------
# Self-collision against NumPy


def np_point_segment(p, a, b):
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return np.linalg.norm(p - a - t * ab)


def np_points_segment(p, a, b):
    """:func:`np_point_segment` for points ``p`` ``(k, 2)`` at once (the same formula)."""
    ab = b - a
    t = np.clip((p - a) @ ab / np.dot(ab, ab), 0.0, 1.0)
    return np.linalg.norm(p - a - t[:, None] * ab, axis=-1)


def np_segment_distance(a, b, c, d):
    """Brute force: ``min_s dist(a + s (b - a), [c, d])`` (convex in ``s``) on a dense grid, then
    golden-section search around the best grid point."""
    f = lambda s: np_point_segment(a + s * (b - a), c, d)  # noqa: E731
    grid = np.linspace(0, 1, 401)
    k = int(np.argmin(np_points_segment(a + grid[:, None] * (b - a), c, d)))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, 400)]
    g = (np.sqrt(5) - 1) / 2
    for _ in range(80):
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        lo, hi = (lo, x2) if f(x1) <= f(x2) else (x1, hi)
    return min(f(0.5 * (lo + hi)), f(0.0), f(1.0))


def np_cross(a, b, c, d):
    def orient(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    return orient(a, b, c) * orient(a, b, d) < 0 and orient(c, d, a) * orient(c, d, b) < 0


def test_self_distances_equal_numpy_brute_force(x64, rng):
    n = 5
    crossed = 0
    for _ in range(12):
        lengths = rng.uniform(0.1, 0.4, n)
        q = rng.uniform(-np.pi, np.pi, n) if _ % 2 else rng.choice([-1, 1], n) * rng.uniform(1.8, 3.1, n)  # folded
        joints = np.asarray(fk(np.r_[lengths, np.zeros(n + 3)], q)[0])
        sd = np.asarray(self_dist(joints))
        pairs = [(i, j) for i in range(n) for j in range(i + 2, n)]
        assert sd.shape == (len(pairs),)
        for k, (i, j) in enumerate(pairs):
            a, b, c, d = joints[i], joints[i + 1], joints[j], joints[j + 1]
            if np_cross(a, b, c, d):  # crossing: minus the least endpoint-to-segment distance
                crossed += 1
                want = -min(np_point_segment(a, c, d), np_point_segment(b, c, d), np_point_segment(c, a, b),
                            np_point_segment(d, a, b))
            else:
                want = np_segment_distance(a, b, c, d)
            assert abs(sd[k] - want) < 1e-9, (i, j, sd[k], want)
    assert crossed > 0  # the sample holds crossing links


# ----------------------------------------------------------------------------------------------
# A 3-link arm on a circle with a joint-1 limit, counted by hand; problem files; show

R, L23, N_CIRCLE = 0.35, 0.15, 72


def phi_max(l1):
    """The largest tip direction off link 1 at radius R, links 2 and 3 (equal, free) stretched."""
    return np.arccos((R * R + l1 * l1 - (2 * L23) ** 2) / (2 * R * l1))


def circle_cell_toml(q_min_deg, q_max_deg, clearance=0.0, radius=0.0, disc=(5.0, 5.0)):
    return f"""
[task]
kind = "circle"
radius = {R}
center = [0.0, 0.0]

[arm]
lengths = [[0.2, 0.4], {L23}, {L23}]
limits = [[{float(q_min_deg)!r}, {float(q_max_deg)!r}], "free", "free"]
limits_unit = "deg"
radius = {radius}

[scene]
clearance = {clearance}
[[scene.obstacle]]
kind = "disc"
center = [{disc[0]}, {disc[1]}]
radius = 0.05

[reward]
kind = "hybrid"
n_points = {N_CIRCLE}
"""


L1_HAND = 0.3
PHI_HAND = np.degrees(phi_max(L1_HAND))
# the feasible arc [q_min - phi_max, q_max + phi_max] = [2.5, 182.5] deg: samples 5, 10, ..., 180 deg
HAND_TOML = circle_cell_toml(2.5 + PHI_HAND, 182.5 - PHI_HAND)
HAND = problem_file.loads(HAND_TOML, "circle.toml")


def full(problem, l1):
    d = np.asarray(problem.space.low, np.float64).copy()
    d[0] = l1
    return d


def test_joint1_limit_leaves_the_arc_counted_by_hand():
    st = jm.cell.sample_status(HAND, full(HAND, L1_HAND))
    want = np.zeros(N_CIRCLE, int) + 2  # joint limit ...
    want[1:37] = 0  # ... but the 36 samples at 5 .. 180 deg
    np.testing.assert_array_equal(st["status"], want)
    assert st["joints"].shape == (N_CIRCLE, 4, 2)
    lim = np.asarray(HAND.space.limits)
    assert np.all((st["angles"][:, 0] >= lim[0, 0]) & (st["angles"][:, 0] <= lim[0, 1]))
    with jax.enable_x64(True):
        terms = nc._status(HAND, jnp.asarray(full(HAND, L1_HAND)))[0]
    assert float(terms.coverage) == 36 / 72 and float(terms.lost_joint_limit) == 36 / 72
    assert float(terms.lost_unreachable) == 0 and float(terms.lost_collision) == 0


def test_dense_grid_optimum_of_coverage_equals_the_hand_count():
    """A score of the share within the joint limits minus 0.2 L1 over L1 in [0.2, 0.4]: the
    library's share at every grid design equals the count of samples in the hand-computed arc, so
    their optima agree; the samples it marks as colliding are links 1 and 3 crossing (NumPy)."""
    l1s = np.linspace(0.2, 0.4, 21)
    lo, hi = np.asarray(HAND.space.limits)[0]
    ours, hand = [], []
    for l1 in l1s:
        start, width = lo - phi_max(l1), hi - lo + 2 * phi_max(l1)
        ang = np.mod(2 * np.pi * np.arange(N_CIRCLE) / N_CIRCLE - start, 2 * np.pi)  # from the arc's start
        margin = np.degrees(np.min(np.minimum(np.abs(ang - width), np.minimum(ang, 2 * np.pi - ang))))
        if margin < 0.5:  # a sample on the arc's edge is a singular posture: not a test of counting
            continue
        hand.append(np.mean(ang <= width) - 0.2 * l1)
        st = jm.cell.sample_status(HAND, full(HAND, l1))
        ours.append(np.mean(st["status"] != 2) - 0.2 * l1)
        assert not np.any(st["status"] == 1)
        for k in np.flatnonzero(st["status"] == 3):  # no obstacle in reach: self-collision, links 1 and 3
            assert np_cross(*st["joints"][k, [0, 1, 2, 3]]), (l1, k)
    assert len(hand) >= 15
    np.testing.assert_allclose(ours, hand, atol=1e-12)
    assert int(np.argmax(ours)) == int(np.argmax(hand))


def test_problem_file_of_an_nlink_cell_and_show(tmp_path):
    space = HAND.space
    assert space.n == 3 and space.dim == 1 and space.limited == (True, False, False)
    assert space.design_names[:3] == ("L1", "L2", "L3") and len(space.low) == 9
    text = circle_cell_toml(0.0, 90.0).replace('[arm]', '[arm]\norientation = "tangent"\norientation_offset = 90')
    text = text.replace('kind = "circle"\nradius = 0.35\ncenter = [0.0, 0.0]',
                        'kind = "spline"\ncontrol_points = [[0.3, 0.0], [0.0, 0.3], [-0.3, 0.0]]\nclosed = true')
    p = problem_file.loads(text, "t.toml")
    assert isinstance(p.task, jm.Spline) and p.task.closed
    assert p.space.orientation == "tangent" and p.space.tool_angle == np.pi / 2
    bad = circle_cell_toml(0.0, 90.0).replace('"free", "free"]', '"free"]')
    with pytest.raises(ValueError, match=r"t.toml:\d+: arm.limits: must have 3 entries"):
        problem_file.loads(bad, "t.toml")
    with pytest.raises(ValueError, match=r"arm.orientation: .*n >= 3"):
        problem_file.loads(circle_cell_toml(0, 90).replace("[[0.2, 0.4], 0.15, 0.15]", "[0.3, 0.3]")
                           .replace('"free", "free"]', '"free"]').replace("[arm]", "[arm]\norientation = 0.5"), "t.toml")
    # jaxmorph show draws it
    from jaxmorph import cli

    path = tmp_path / "circle.toml"
    path.write_text(HAND_TOML)
    assert cli.main(["show", str(path), "--design", str(L1_HAND), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 10_000


def test_bad_values_name_the_argument():
    three = ((0.1, 0.4), 0.2, 0.2)
    with pytest.raises(ValueError, match="limits"):
        jm.ArmSpace(lengths=three, limits=[(0, 1), None])
    with pytest.raises(ValueError, match=r"limits\[2\].*q_min"):
        jm.ArmSpace(lengths=three, limits=[None, None, (1.0, 0.0)])
    with pytest.raises(ValueError, match="offsets"):
        jm.ArmSpace(lengths=three, offsets=(0.0, 0.0))
    with pytest.raises(ValueError, match="orientation"):
        jm.ArmSpace(lengths=three, orientation="normal")
    with pytest.raises(ValueError, match="orientation.*n >= 3"):
        jm.ArmSpace(orientation=0.3)
    with pytest.raises(ValueError, match="rotation_length"):
        jm.ArmSpace(lengths=three, orientation=0.3, rotation_length=0.0)
    with pytest.raises(ValueError, match="orientation"):
        jm.ArmSpace(lengths=three, orientation=float("nan"))
    with pytest.raises(ValueError, match="lengths"):
        jm.ArmSpace(lengths=[(0.1, 0.4)])
    with pytest.raises(ValueError, match="radius"):
        jm.ArmSpace(lengths=three, radius=-0.01)
    with pytest.raises(ValueError, match="control_points"):
        jm.Spline([(0.0, 0.0), (0.0, 0.0), (1.0, 0.0)])


# ----------------------------------------------------------------------------------------------
# Smooth feasibility and gradients

def _total(a, p):
    r = p(a)
    return jnp.sum(r), r


# rewards of a batch of actions, and each one's gradient (the rewards do not couple the rows)
_value_grad = jax.jit(jax.value_and_grad(_total, has_aux=True))
# one program each, not one per eager operation
reward_of_terms = jax.jit(reward_from_terms, static_argnums=1)
from_design = jax.jit(lambda space, d: space.from_design(d))


def value_grad(a, p):
    (_, r), g = _value_grad(a, p)
    return r, g


def test_smooth_reward_tends_to_the_exact_one_and_gradients_are_finite(x64):
    """The circle cell with a post in the way, thick links and a clearance (the same structure as
    the hand-counted one, so its exact program is shared): every cause of loss occurs."""
    exact = problem_file.loads(circle_cell_toml(20.0, 150.0, clearance=0.01, radius=0.02, disc=(-0.3, 0.1)), "c.toml")
    l1s = np.r_[np.linspace(0.2, 0.4, 6), 0.2, 0.4]
    terms = [nc._status(exact, full(exact, l1))[0] for l1 in l1s]
    r_exact = np.array([float(reward_of_terms(t, exact.kind)) for t in terms])
    for t in terms:
        shares = float(t.lost_unreachable) + float(t.lost_joint_limit) + float(t.lost_collision)
        assert abs(shares - (1 - float(t.coverage))) < 1e-12
    assert any(float(t.lost_collision) > 0 for t in terms) and all(float(t.lost_joint_limit) > 0 for t in terms)
    a = from_design(exact.space, np.array([full(exact, l1) for l1 in l1s]))
    gaps = []
    for temp in (1e-2, 1e-3, 1e-5, 1e-8):
        r, g = value_grad(a, exact.replace(temperature=temp))
        assert np.all(np.isfinite(np.asarray(g))), temp
        gaps.append(np.max(np.abs(np.asarray(r) - r_exact)))
    assert gaps[-1] < 1e-6 and gaps[-1] <= gaps[0], gaps
    assert np.any(np.abs(np.asarray(value_grad(a, exact.replace(temperature=1e-2))[1])) > 0)


def test_fixed_tool_angle_coverage_is_the_wrist_count(x64):
    """SE(2): with the tool held at a fixed angle, a target is reachable exactly when its wrist (the
    target moved back by L3 along the tool) is in the annulus of links 1 and 2 (joints free)."""
    l1, l2, l3, phi = 0.3, 0.2, 0.15, 0.4
    space = jm.ArmSpace(lengths=((0.2, 0.4), l2, l3), base=(0.05, -0.02), orientation=phi)
    task = jm.Ellipse(0.42, 0.25, center=(0.05, 0.0))
    p = jm.Problem(task, space, n_points=60)
    st = jm.cell.sample_status(p, np.r_[l1, l2, l3, 0.05, -0.02, 0.0, 0.0, 0.0, 0.0])
    w = st["points"] - (0.05, -0.02) - l3 * np.array([np.cos(phi), np.sin(phi)])
    r = np.linalg.norm(w, axis=1)
    assert np.min(np.abs(r - (l1 + l2))) > 1e-3 and np.min(np.abs(r - (l1 - l2))) > 1e-3  # no sample on an edge
    want = np.where((r >= l1 - l2) & (r <= l1 + l2), 0, 1)
    assert 0 < np.sum(want == 0) < len(want)
    np.testing.assert_array_equal(st["status"], want)
    tip = st["joints"][:, -1]
    ok = want == 0
    np.testing.assert_allclose(tip[ok], st["points"][ok], atol=1e-4 * (l1 + l2 + l3))
    last = st["joints"][:, -1] - st["joints"][:, -2]
    np.testing.assert_allclose(np.arctan2(last[ok, 1], last[ok, 0]), phi, atol=1e-3)


def test_spline_arc_length_and_tangents_against_numpy(x64):
    pts = np.array([(0.3, 0.1), (0.1, 0.35), (-0.25, 0.2), (-0.1, -0.1)])
    for closed in (False, True):
        s = jm.Spline(pts, closed=closed)
        n = 40
        x = np.asarray(s.sample(n))
        # the Catmull-Rom curve in NumPy, densely: the arc length between consecutive samples
        ext = np.r_[[pts[-1]], pts, pts[:2]] if closed else np.r_[[2 * pts[0] - pts[1]], pts, [2 * pts[-1] - pts[-2]]]
        u = np.linspace(0, 1, 20_001)
        basis = np.stack([-u + 2 * u**2 - u**3, 2 - 5 * u**2 + 3 * u**3, u + 4 * u**2 - 3 * u**3, -u**2 + u**3], 1) / 2
        curve = np.concatenate([basis @ ext[i:i + 4] for i in range(len(ext) - 3)])
        arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))]
        total = arc[-1]
        want_s = np.arange(n) * total / (n if closed else n - 1)
        idx = np.argmin(np.linalg.norm(curve[:, None] - x[None], axis=-1), 0)
        np.testing.assert_allclose(arc[idx], want_s, atol=2e-4)  # the dense curve's own resolution
        np.testing.assert_allclose(float(s.length()), total, rtol=1e-6)
        np.testing.assert_allclose(x[0], pts[0], atol=1e-12)
        tg = np.asarray(s.tangents(n))
        fd = curve[np.minimum(idx + 1, len(curve) - 1)] - curve[np.maximum(idx - 1, 0)]
        fd /= np.linalg.norm(fd, axis=1, keepdims=True)
        np.testing.assert_allclose(tg, fd, atol=1e-3)
        r = np.linalg.norm(curve, axis=1)
        np.testing.assert_allclose(np.asarray(s.band()), (r.min(), r.max()), atol=1e-6)
        seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
        mid = 0.5 * (curve[1:] + curve[:-1])
        np.testing.assert_allclose(float(s.mean_sq_radius()), np.sum(seg * np.sum(mid**2, 1)) / seg.sum(), rtol=1e-6)
