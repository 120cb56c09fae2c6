"""Export a designed arm to URDF and MJCF, read planar serial chains back, and run a design's path
in MuJoCo.

**Export** (:func:`urdf`, :func:`mjcf`). A design of an :class:`~jaxmorph.cell.ArmSpace` (the
full 7-vector), a :class:`~jaxmorph.spaces.BoxSpace` (``(L1, L2, theta2)``: the base at the origin,
free joints; ``theta2`` is a posture, not a dimension, and is not exported) or an
:class:`~jaxmorph.arms.NLinkSpace` (lengths, and the offsets of joints 2..n if the space has them)
becomes a serial chain of ``n`` links:

* the **base pose** is a fixed frame: the URDF's ``base_joint`` from the ``world`` link (origin
  ``(base_x, base_y, 0)``, yaw ``base_angle``), the MJCF's static body ``base`` (``pos`` and
  ``euler``);
* joint ``i`` (``joint1``..``jointn``) is revolute about its frame's z axis. Its frame is link
  ``i - 1``'s frame moved ``L_{i-1}`` along x (the base frame for joint 1) and **turned by the
  joint's offset**, so the exported joint variable is jaxmorph's ``q_i`` (``theta_i = q_i +
  offset_i``) and ``q = 0`` is the offset posture. Link ``i``'s frame is the joint's frame; the
  link runs along its x axis to the next joint, the last one to the ``tip`` (a fixed child link in
  the URDF, a site in the MJCF);
* **joint limits** bound ``q``: a limited joint is a URDF ``revolute`` joint with ``lower`` and
  ``upper`` (an MJCF hinge with ``range``), a free one a ``continuous`` joint (an unlimited hinge);
* **geometry**: each link is a capsule of the space's ``radius`` from its joint to the next, for
  visuals and collisions. The URDF has no capsule, so there it is a cylinder of the link's length
  and two spheres at its ends (the same solid); the MJCF has a ``capsule`` geom. A link of radius 0
  (BoxSpace, NLinkSpace, or an ArmSpace of radius 0) has no geometry;
* **inertials** come from the mass model, with :func:`~jaxmorph.dynamics.link_inertials`'
  folded parts: each link's mass (tube, plus the next joint's motor, plus the payload on the last
  link), its centre of mass on the link's x axis and its inertia. ``izz`` is the folded one, and
  ``iyy = izz``, ``ixx = m_tube (ro^2 + ri^2) / 2`` (the point masses lie on the axis), so the
  exported arm's inverse dynamics about z is jaxmorph's exactly. Default mass model: the
  problem's ``dynamics.mass`` if it has one, else :class:`~jaxmorph.dynamics.MassModel()` (2700
  kg/m^3 rods of 20 mm radius, no motors, no payload);
* the MJCF also holds gravity (``0 -g 0``, the model's), a torque motor per joint (``gear`` 1), and
  the **scene**: each obstacle a static geom of the world body, extruded in z well past the links'
  capsules: a :class:`~jaxmorph.scene.Disc` a vertical cylinder, a convex
  :class:`~jaxmorph.scene.Polygon` a mesh prism of its corners, a
  :class:`~jaxmorph.scene.HalfPlane` a large box behind its boundary line. Each obstacle geom has
  ``margin = gap = clearance``: MuJoCo lists every contact closer than the clearance (``data.ncon``)
  and applies no force until the shapes touch. The URDF describes the arm only.

Numbers are written with Python's ``repr`` (17 significant digits), so reading a file back gives
the same floats.

**Import** (:func:`load_urdf`, :func:`load_mjcf`) reads a planar serial chain into a
:class:`LoadedArm`: every moving joint revolute about ``+z`` of its frame, every frame turned about
z only, no branches, and a tip (a fixed child link of the last link in a URDF; a site of the last
body in an MJCF, the one named ``tip`` if there are several). Fixed joints between the links and
intermediate static bodies are composed. Anything else (a prismatic joint, an axis other than z, a
frame tilted out of the plane, a branching tree) is a ValueError naming the joint or the body, as
is a malformed file (naming the file); nothing is returned in part.

**Simulated execution** (:func:`simulate`): the design's IK postures along the task, timed by
:func:`~jaxmorph.dynamics.joint_trajectory`, are executed in MuJoCo on the exported MJCF by a
computed-torque controller: jaxmorph's inverse-dynamics torques as feed-forward plus a stiff PD on
the joint error, integrated by MuJoCo (its dynamics, its joint limits, its contacts). What it
checks is that the exported arm follows the path when driven with our torques, and that nothing
touches along the continuous motion between the samples too.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxmorph import _checks

__all__ = ["LoadedArm", "SimResult", "load_mjcf", "load_urdf", "mjcf", "simulate", "urdf"]

_ANGLE_TOL = 1e-9  # |roll|, |pitch| and off-axis components below this count as planar


# --------------------------------------------------------------------------------------------
# The arm record
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LoadedArm:
    """A planar serial arm of ``n`` links, in jaxmorph's conventions (:mod:`jaxmorph.cell`,
    :mod:`jaxmorph.arms`): ``theta_i = q_i + offset_i`` relative to link ``i - 1`` (link 1 relative
    to the base frame, turned by ``base_angle`` in the world); limits bound ``q``.

    Attributes:
      lengths: ``(n,)`` joint-to-joint lengths [m] (the last: joint n to the tip).
      base: ``(2,)`` joint 1's position in the world [m]. base_angle: the base frame's angle [rad].
      offsets: ``(n,)`` joint offsets [rad].
      limits: one entry per joint, ``(q_min, q_max)`` [rad] or ``None`` (free).
      radius: the links' capsule radius [m] (0: no link geometry).
      mass: ``(n,)`` link masses [kg]; com: ``(n, 2)`` centres of mass [m] in the link's frame
        (x along the link from its joint); izz: ``(n,)`` inertia about z through the COM [kg m^2].
      name: the robot's (model's) name.
    """

    lengths: np.ndarray
    base: np.ndarray
    base_angle: float
    offsets: np.ndarray
    limits: tuple
    radius: float
    mass: np.ndarray
    com: np.ndarray
    izz: np.ndarray
    name: str = "jaxmorph_arm"

    @property
    def n(self) -> int:
        """The number of links."""
        return len(self.lengths)

    @property
    def design(self) -> np.ndarray:
        """The full design of the space :meth:`space` gives: for 2 links the
        :class:`~jaxmorph.cell.ArmSpace` 7-vector ``(L1, L2, base_x, base_y, base_angle, offset1,
        offset2)``; for n >= 3 the :class:`~jaxmorph.arms.NLinkSpace` design ``(L1..Ln, o2..on)``
        (joint 1 is free there, so its offset and the base angle are a rotation the reward does not
        see; the base must be at the origin)."""
        if self.n == 2:
            return np.r_[self.lengths, self.base, self.base_angle, self.offsets].astype(np.float64)
        self._check_nlink()
        return np.r_[self.lengths, self.offsets[1:]].astype(np.float64)

    def _check_nlink(self):
        if np.any(self.base != 0):
            raise ValueError(f"an NLinkSpace arm has its base at the origin; this arm's base is {self.base.tolist()} "
                             "(move the task instead)")
        if any(lim is not None for lim in self.limits):
            raise ValueError("an NLinkSpace arm has free joints; this arm has joint limits "
                             f"{[None if x is None else list(x) for x in self.limits]}")

    def space(self, spread: float = 0.25, **kwargs):
        """A design space around this arm, to seed an optimisation: each link length a design
        variable in ``[L (1 - spread), L (1 + spread)]`` (within jaxmorph's length range), the rest
        as loaded. For 2 links an :class:`~jaxmorph.cell.ArmSpace` with the loaded base, base angle,
        offsets (fixed), limits and radius; ``kwargs`` go to it (``scene=``, ``branch=``, or any
        argument to override, e.g. ``base=((-0.1, 0.1), 0.0)``). For n >= 3 an
        :class:`~jaxmorph.arms.NLinkSpace` with offsets, each offset of joints 2..n free within
        ``+- pi/2`` of the loaded one (``kwargs`` go to it). :attr:`design` lies in the space."""
        from jaxmorph.arms import NLinkSpace
        from jaxmorph.cell import ArmSpace
        from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH

        _checks.check_positive_finite("spread", spread)
        if not spread < 1:
            raise ValueError(f"spread must be in (0, 1), got {spread!r}")
        lo = np.clip(self.lengths * (1 - spread), MIN_LENGTH, MAX_LENGTH)
        hi = np.clip(self.lengths * (1 + spread), MIN_LENGTH, MAX_LENGTH)
        if self.n == 2:
            args = dict(lengths=[(float(a), float(b)) for a, b in zip(lo, hi)], base=[float(x) for x in self.base],
                        base_angle=float(self.base_angle), offsets=[float(x) for x in self.offsets],
                        limits=[None if x is None else tuple(x) for x in self.limits], radius=float(self.radius))
            return ArmSpace(**{**args, **kwargs})
        self._check_nlink()
        o = self.offsets[1:]
        return NLinkSpace(self.n, low=np.r_[lo, o - np.pi / 2], high=np.r_[hi, o + np.pi / 2], offsets=True, **kwargs)

    def mass_model_matches(self, model) -> bool:
        """Whether ``model`` (a :class:`~jaxmorph.dynamics.MassModel`) gives these inertials to
        1e-9 (relative), the check that jaxmorph's dynamics of this arm are the file's."""
        from jaxmorph.dynamics import link_inertials

        with jax.enable_x64(True):
            m, c, i = (np.asarray(x, np.float64) for x in link_inertials(self.lengths, model))
        return bool(np.allclose(m, self.mass, rtol=1e-9, atol=0) and np.allclose(c, self.com[:, 0], rtol=1e-9, atol=0)
                    and np.allclose(self.com[:, 1], 0, atol=1e-12) and np.allclose(i, self.izz, rtol=1e-9, atol=0))


# --------------------------------------------------------------------------------------------
# From a design to the record
# --------------------------------------------------------------------------------------------


def _full_design(design, space) -> np.ndarray:
    """``design`` as float64, checked against ``space``'s full design shape."""
    from jaxmorph.arms import NLinkSpace
    from jaxmorph.cell import DESIGN_NAMES, ArmSpace
    from jaxmorph.spaces import BoxSpace

    d = _checks.as_float_array("design", design)
    if isinstance(space, ArmSpace) and space.n != 2:
        raise ValueError(f"export writes a 2R ArmSpace, a BoxSpace or an NLinkSpace; this ArmSpace has {space.n} "
                         "links (an n-link cell is not exported)")
    if isinstance(space, ArmSpace):
        want, what = (len(DESIGN_NAMES),), f"the full ArmSpace design {DESIGN_NAMES}"
    elif isinstance(space, BoxSpace):
        want, what = (3,), "a BoxSpace design (L1, L2, theta2)"
    else:
        want = (space.dim,)
        what = f"an NLinkSpace design of {space.n} lengths" + (f" and {space.n - 1} offsets" if space.offsets else "")
    if d.shape != want:
        raise ValueError(f"design must be {what}, of shape {want}, got shape {d.shape}")
    _checks.check_finite("design", d)
    if isinstance(space, ArmSpace):
        fixed = np.setdiff1d(np.arange(len(DESIGN_NAMES)), space.free)
        if not np.allclose(d[fixed], space.low[fixed], rtol=0, atol=1e-9):
            raise ValueError(f"design: its fixed entries {[DESIGN_NAMES[i] for i in fixed]} must be the space's "
                             f"{space.low[fixed].tolist()}, got {d[fixed].tolist()}")
    n = space.n if isinstance(space, NLinkSpace) else 2
    if not np.all(d[:n] > 0):
        raise ValueError(f"design: link lengths must be > 0, got {d[:n].tolist()}")
    return d


def _resolve(problem_or_space, mass):
    """``(space, scene or None, mass model)`` of the export's second and third arguments."""
    from jaxmorph.arms import NLinkSpace
    from jaxmorph.cell import ArmSpace
    from jaxmorph.dynamics import MassModel
    from jaxmorph.problem import Problem
    from jaxmorph.spaces import BoxSpace

    space, default = problem_or_space, MassModel()
    if isinstance(problem_or_space, Problem):
        space = problem_or_space.space
        if problem_or_space.dynamics is not None:
            default = problem_or_space.dynamics.mass
    if not isinstance(space, (ArmSpace, BoxSpace, NLinkSpace)):
        raise TypeError("problem_or_space must be a Problem or a space (ArmSpace, BoxSpace, NLinkSpace), got "
                        f"{type(problem_or_space).__name__}" + (f" with a {type(space).__name__}" if space is not
                                                                 problem_or_space else ""))
    mass = default if mass is None else mass
    if not isinstance(mass, MassModel):
        raise TypeError(f"mass must be a jaxmorph.MassModel or None, got {mass!r}")
    scene = space.scene if isinstance(space, ArmSpace) else None
    return space, scene, mass


def _arm_of(design, space, mass, name) -> LoadedArm:
    from jaxmorph.arms import NLinkSpace
    from jaxmorph.cell import ArmSpace
    from jaxmorph.dynamics import link_inertials

    d = _full_design(design, space)
    if isinstance(space, ArmSpace):
        lengths, base, angle, offsets = d[:2], d[2:4], float(d[4]), d[5:7]
        limits = tuple(tuple(float(x) for x in space.limits[j]) if space.limited[j] else None for j in range(2))
        radius = float(space.radius)
    elif isinstance(space, NLinkSpace):
        n = space.n
        lengths, base, angle = d[:n], np.zeros(2), 0.0
        offsets = np.r_[0.0, d[n:]] if space.offsets else np.zeros(n)
        limits, radius = (None,) * n, 0.0
    else:
        lengths, base, angle, offsets, limits, radius = d[:2], np.zeros(2), 0.0, np.zeros(2), (None, None), 0.0
    with jax.enable_x64(True):
        m, c, i = (np.asarray(x, np.float64) for x in link_inertials(np.asarray(lengths, np.float64), mass))
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(c)) and np.all(np.isfinite(i)) and np.all(m > 0)):
        raise ValueError(f"mass: the model gives a link of zero or undefined mass (masses {m.tolist()}); give the "
                         "links a density or the joints motors")
    return LoadedArm(np.array(lengths, np.float64), np.array(base, np.float64), angle, np.array(offsets, np.float64),
                     limits, radius, m, np.stack([c, np.zeros_like(c)], -1), i, name)


def _tube_ixx(lengths, mass_model):
    """The links' inertia about their own axis: the tubes' ``m (ro^2 + ri^2) / 2`` (point masses on
    the axis add nothing)."""
    ro, ri = float(np.asarray(mass_model.outer_radius)), float(np.asarray(mass_model.inner_radius))
    m_tube = float(np.asarray(mass_model.density)) * np.pi * (ro * ro - ri * ri) * np.asarray(lengths)
    return m_tube * (ro * ro + ri * ri) / 2


# --------------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------------


def _f(x) -> str:
    return repr(float(x))


def _v(*xs) -> str:
    return " ".join(_f(x) for x in xs)


def _check_name(name) -> str:
    if not isinstance(name, str) or not name or any(c in name for c in "<>&\"'") or name != name.strip():
        raise ValueError(f"name must be a non-empty string without XML special characters, got {name!r}")
    return name


def _write(text: str, path) -> str:
    if path is not None:
        from jaxmorph._io import atomic_write

        atomic_write(path, text)
    return text


def _urdf_text(arm: LoadedArm, ixx) -> str:
    out = ['<?xml version="1.0"?>', f'<!-- a planar {arm.n}-link arm exported by jaxmorph: joints about z; '
           'q = 0 is the offset posture -->', f'<robot name="{arm.name}">', '  <link name="world"/>',
           '  <joint name="base_joint" type="fixed">', '    <parent link="world"/>', '    <child link="base"/>',
           f'    <origin xyz="{_v(arm.base[0], arm.base[1], 0)}" rpy="{_v(0, 0, arm.base_angle)}"/>', '  </joint>',
           '  <link name="base"/>']
    parent, at = "base", 0.0
    for i in range(arm.n):
        j, link, L = f"joint{i + 1}", f"link{i + 1}", arm.lengths[i]
        lim = arm.limits[i]
        out += [f'  <joint name="{j}" type="{"continuous" if lim is None else "revolute"}">',
                f'    <parent link="{parent}"/>', f'    <child link="{link}"/>',
                f'    <origin xyz="{_v(at, 0, 0)}" rpy="{_v(0, 0, arm.offsets[i])}"/>', '    <axis xyz="0 0 1"/>']
        if lim is not None:
            out.append(f'    <limit lower="{_f(lim[0])}" upper="{_f(lim[1])}" effort="0" velocity="0"/>')
        out += ['  </joint>', f'  <link name="{link}">', '    <inertial>',
                f'      <origin xyz="{_v(arm.com[i, 0], arm.com[i, 1], 0)}" rpy="0 0 0"/>',
                f'      <mass value="{_f(arm.mass[i])}"/>',
                f'      <inertia ixx="{_f(ixx[i])}" ixy="0" ixz="0" iyy="{_f(arm.izz[i])}" iyz="0" izz="{_f(arm.izz[i])}"/>',
                '    </inertial>']
        if arm.radius > 0:  # a capsule: a cylinder along x and a sphere at each end
            r = _f(arm.radius)
            shapes = [(f'<origin xyz="{_v(L / 2, 0, 0)}" rpy="{_v(0, np.pi / 2, 0)}"/>',
                       f'<cylinder radius="{r}" length="{_f(L)}"/>'),
                      ('<origin xyz="0 0 0" rpy="0 0 0"/>', f'<sphere radius="{r}"/>'),
                      (f'<origin xyz="{_v(L, 0, 0)}" rpy="0 0 0"/>', f'<sphere radius="{r}"/>')]
            for kind in ("visual", "collision"):
                for origin, geometry in shapes:
                    out += [f'    <{kind}>', f'      {origin}', f'      <geometry>{geometry}</geometry>', f'    </{kind}>']
        out.append('  </link>')
        parent, at = link, L
    out += ['  <joint name="tip_joint" type="fixed">', f'    <parent link="{parent}"/>', '    <child link="tip"/>',
            f'    <origin xyz="{_v(at, 0, 0)}" rpy="0 0 0"/>', '  </joint>', '  <link name="tip"/>', '</robot>', '']
    return "\n".join(out)


def _obstacle_geoms(scene, extent: float, height: float) -> tuple[list[str], list[str]]:
    """``(assets, geoms)`` of the scene's obstacles (see the module doc)."""
    from jaxmorph.scene import Disc, HalfPlane, Polygon

    assets, geoms = [], []
    c = float(scene.clearance)
    contact = f'margin="{_f(c)}" gap="{_f(c)}" rgba="0.55 0.55 0.6 1"'
    for k, ob in enumerate(scene.obstacles):
        name = f"obstacle{k + 1}"
        if isinstance(ob, Disc):
            x, y = np.asarray(ob.center, np.float64)
            geoms.append(f'    <geom name="{name}" type="cylinder" pos="{_v(x, y, 0)}" '
                         f'size="{_v(float(ob.radius), height)}" {contact}/>')
        elif isinstance(ob, Polygon):
            v = np.asarray(ob.vertices, np.float64)
            verts = " ".join(_v(x, y, z) for x, y in v for z in (-height, height))
            assets.append(f'    <mesh name="{name}_prism" vertex="{verts}"/>')
            geoms.append(f'    <geom name="{name}" type="mesh" mesh="{name}_prism" {contact}/>')
        elif isinstance(ob, HalfPlane):
            p, nrm = np.asarray(ob.point, np.float64), np.asarray(ob.normal, np.float64)
            depth = extent
            ctr = p - nrm * depth  # the box's +y face on the boundary line, its -y side in the obstacle
            ang = math.atan2(nrm[1], nrm[0]) - np.pi / 2  # the box's y axis along the normal
            geoms.append(f'    <geom name="{name}" type="box" pos="{_v(ctr[0], ctr[1], 0)}" euler="{_v(0, 0, ang)}" '
                         f'size="{_v(4 * extent, depth, height)}" {contact}/>')
    return assets, geoms


def _mjcf_text(arm: LoadedArm, ixx, scene, gravity: float, min_radius: float = 0.0) -> str:
    reach = float(np.sum(arm.lengths))
    extent = reach + float(np.hypot(*arm.base)) + 1.0
    radius = max(arm.radius, min_radius)
    height = max(0.05, 4 * (radius + (float(scene.clearance) if scene is not None else 0.0)))
    assets, obstacles = _obstacle_geoms(scene, extent, height) if scene is not None else ([], [])
    out = [f'<mujoco model="{arm.name}">',
           f'  <!-- a planar {arm.n}-link arm exported by jaxmorph: hinges about z; q = 0 is the offset posture -->',
           '  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>',
           f'  <option gravity="{_v(0, -gravity if gravity else 0.0, 0)}" timestep="0.001" integrator="implicitfast"/>',
           f'  <statistic center="{_v(arm.base[0], arm.base[1], 0)}" extent="{_f(reach)}"/>']
    if assets:
        out += ['  <asset>', *assets, '  </asset>']
    out += ['  <worldbody>', *obstacles,
            f'    <body name="base" pos="{_v(arm.base[0], arm.base[1], 0)}" euler="{_v(0, 0, arm.base_angle)}">']
    indent, at = "      ", 0.0
    for i in range(arm.n):
        L, lim = arm.lengths[i], arm.limits[i]
        out.append(f'{indent}<body name="link{i + 1}" pos="{_v(at, 0, 0)}" euler="{_v(0, 0, arm.offsets[i])}">')
        rng = f' range="{_v(*lim)}" limited="true"' if lim is not None else ' limited="false"'
        out.append(f'{indent}  <joint name="joint{i + 1}" type="hinge" axis="0 0 1"{rng}/>')
        out.append(f'{indent}  <inertial pos="{_v(arm.com[i, 0], arm.com[i, 1], 0)}" mass="{_f(arm.mass[i])}" '
                   f'diaginertia="{_v(ixx[i], arm.izz[i], arm.izz[i])}"/>')
        if radius > 0:
            out.append(f'{indent}  <geom name="link{i + 1}" type="capsule" fromto="{_v(0, 0, 0, L, 0, 0)}" '
                       f'size="{_f(radius)}" rgba="0.2 0.45 0.8 1"/>')
        indent, at = indent + "  ", L
    out.append(f'{indent}<site name="tip" pos="{_v(at, 0, 0)}" size="{_f(max(radius, 0.005))}" rgba="0.9 0.3 0.1 1"/>')
    for i in reversed(range(arm.n)):
        indent = indent[:-2]
        out.append(f"{indent}</body>")
    out += ['    </body>', '  </worldbody>', '  <actuator>',
            *(f'    <motor name="motor{i + 1}" joint="joint{i + 1}" gear="1"/>' for i in range(arm.n)),
            '  </actuator>', '</mujoco>', '']
    return "\n".join(out)


def urdf(design, problem_or_space, mass=None, path=None, name: str = "jaxmorph_arm") -> str:
    """The URDF of a design: its text, also written atomically to ``path`` if given.

    Args:
      design: the space's full design (an ArmSpace's 7-vector; a BoxSpace's ``(L1, L2, theta2)``;
        an NLinkSpace's lengths [+ offsets of joints 2..n]).
      problem_or_space: a :class:`~jaxmorph.problem.Problem` or its space.
      mass: the :class:`~jaxmorph.dynamics.MassModel` of the inertials (default: the problem's
        ``dynamics.mass``, else ``MassModel()``).
      path: where to write the file (nothing is written on an error).
      name: the robot's name.

    Bad input raises ValueError (or TypeError) naming the argument. See the module doc for the
    frames, geometry and inertials.
    """
    name = _check_name(name)
    space, _, model = _resolve(problem_or_space, mass)
    arm = _arm_of(design, space, model, name)
    return _write(_urdf_text(arm, _tube_ixx(arm.lengths, model)), path)


def mjcf(design, problem_or_space, mass=None, path=None, name: str = "jaxmorph_arm") -> str:
    """The MJCF (MuJoCo's XML) of a design, with the scene's obstacles, gravity, a torque motor per
    joint and a ``tip`` site: its text, also written atomically to ``path`` if given. Arguments as
    :func:`urdf`."""
    name = _check_name(name)
    space, scene, model = _resolve(problem_or_space, mass)
    arm = _arm_of(design, space, model, name)
    return _write(_mjcf_text(arm, _tube_ixx(arm.lengths, model), scene, float(np.asarray(model.gravity))), path)


# --------------------------------------------------------------------------------------------
# Readers
# --------------------------------------------------------------------------------------------


def _parse(path):
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path} is not a text file: {exc}") from None
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"{path} is not well-formed XML: {exc}") from None


def _nums(where, text, count, default=None) -> np.ndarray:
    if text is None:
        if default is None:
            raise ValueError(f"{where}: missing")
        return np.asarray(default, np.float64)
    try:
        v = np.array([float(x) for x in text.split()], np.float64)
    except ValueError:
        raise ValueError(f"{where}: expected {count} numbers, got {text!r}") from None
    if v.shape != (count,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{where}: expected {count} finite numbers, got {text!r}")
    return v


def _z_angle(where, rot: np.ndarray) -> float:
    """The angle of a rotation matrix about z; a ValueError if it tilts z."""
    if abs(rot[2, 2] - 1) > _ANGLE_TOL or np.any(np.abs(rot[:2, 2]) > _ANGLE_TOL) or np.any(np.abs(rot[2, :2]) > _ANGLE_TOL):
        raise ValueError(f"{where}: the frame is tilted out of the plane (its z axis is {rot[:, 2].round(12).tolist()}); "
                         "a planar chain turns its frames about z only")
    return math.atan2(rot[1, 0], rot[0, 0])


def _rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _rot2(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


class _Frame:
    """A planar pose: a position (x, y) and an angle; ``then`` composes a child pose."""

    def __init__(self, xy=(0.0, 0.0), angle=0.0):
        self.xy, self.angle = np.asarray(xy, np.float64), float(angle)

    def then(self, xy, angle) -> "_Frame":
        return _Frame(self.xy + _rot2(self.angle) @ np.asarray(xy, np.float64), self.angle + angle)


def _build(file, name, joints, tip_xy, masses, coms, izzs, radius, base: _Frame) -> LoadedArm:
    """The record of a chain: ``joints`` a list of ``(joint name, origin (x, y, angle) in the
    previous moving frame, limits or None, ref)`` (the joint variable is the file's: an MJCF
    ``ref`` moves the zero posture, so it counts against the offset), the tip in the last frame, each link's inertial
    ``mass, com (x, y), izz`` in its frame."""
    n = len(joints)
    if n == 0:
        raise ValueError(f"{file}: no revolute joint: not an arm")
    pos = [np.asarray(j[1][:2], np.float64) for j in joints[1:]] + [np.asarray(tip_xy, np.float64)]
    lengths = np.array([math.hypot(*p) for p in pos])
    for i, L in enumerate(lengths):
        if not L > 0:
            what = f"joint {joints[i + 1][0]!r}" if i + 1 < n else "the tip"
            raise ValueError(f"{file}: {what} sits on joint {joints[i][0]!r}: a link of zero length")
    phi = np.array([math.atan2(p[1], p[0]) for p in pos])  # each link's direction in its frame
    psi = np.array([j[1][2] for j in joints]) - np.array([j[3] for j in joints])
    offsets = psi + phi - np.r_[0.0, phi[:-1]]
    offsets = (offsets + np.pi) % (2 * np.pi) - np.pi  # a turn changes nothing: report it in [-pi, pi)
    base_xy = base.then(joints[0][1][:2], 0.0).xy
    com = np.stack([_rot2(-phi[i]) @ np.asarray(coms[i], np.float64) for i in range(n)])
    limits = tuple(None if j[2] is None else (float(j[2][0]), float(j[2][1])) for j in joints)
    return LoadedArm(lengths, base_xy, float(base.angle), offsets, limits, float(radius), np.asarray(masses, np.float64),
                     com, np.asarray(izzs, np.float64), name)


def load_urdf(path) -> LoadedArm:
    """Read a planar serial chain from a URDF file (see the module doc) into a :class:`LoadedArm`.

    The chain starts at the root link; fixed joints compose; every moving joint must be
    ``revolute`` or ``continuous`` about ``+z`` (its ``axis``), every ``origin`` turned about z only
    (roll = pitch = 0); the tip is the end of the fixed joints after the last moving link. A
    link's inertial (``origin``, ``mass``, ``inertia``) gives its mass, COM and ``izz`` (the inertia
    turned into the link's frame); a link with none has zero mass. The radius is the first link
    geometry's (``cylinder``, ``sphere`` or ``capsule``; 0 if none)."""
    file = str(path)
    root = _parse(path)
    if root.tag != "robot":
        raise ValueError(f"{file}: not a URDF (the root element is <{root.tag}>, not <robot>)")
    links = {ln.get("name"): ln for ln in root.findall("link")}
    children: dict[str, list] = {}
    parents = {}
    for j in root.findall("joint"):
        jn = j.get("name")
        p, c = j.find("parent"), j.find("child")
        if jn is None or p is None or c is None or p.get("link") not in links or c.get("link") not in links:
            raise ValueError(f"{file}: joint {jn!r} needs a name and a <parent link> and <child link> that are links")
        children.setdefault(p.get("link"), []).append(j)
        if c.get("link") in parents:
            raise ValueError(f"{file}: link {c.get('link')!r} is the child of two joints")
        parents[c.get("link")] = jn
    roots = [ln for ln in links if ln not in parents]
    if len(roots) != 1:
        raise ValueError(f"{file}: expected one root link, got {roots}")

    def origin(where, el):
        o = el.find("origin")
        xyz = _nums(f"{where} origin xyz", None if o is None else o.get("xyz"), 3, (0, 0, 0))
        rpy = _nums(f"{where} origin rpy", None if o is None else o.get("rpy"), 3, (0, 0, 0))
        return xyz, _rpy_matrix(*rpy)

    def inertial(link):
        el = links[link].find("inertial")
        if el is None:
            return 0.0, (0.0, 0.0), 0.0
        xyz, rot = origin(f"link {link!r} inertial", el)
        m = el.find("mass")
        mass = _nums(f"link {link!r} mass value", None if m is None else m.get("value"), 1)[0]
        i = el.find("inertia")
        if i is None:
            raise ValueError(f"{file}: link {link!r}: an <inertial> needs an <inertia>")
        k = {a: _nums(f"link {link!r} inertia {a}", i.get(a), 1, (0.0,))[0] for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        tensor = np.array([[k["ixx"], k["ixy"], k["ixz"]], [k["ixy"], k["iyy"], k["iyz"]], [k["ixz"], k["iyz"], k["izz"]]])
        return mass, (xyz[0], xyz[1]), float((rot @ tensor @ rot.T)[2, 2])

    def link_radius(link):
        for kind in ("collision", "visual"):
            for el in links[link].findall(kind):
                g = el.find("geometry")
                for shape in ("cylinder", "sphere", "capsule"):
                    s = None if g is None else g.find(shape)
                    if s is not None:
                        return _nums(f"link {link!r} {shape} radius", s.get("radius"), 1)[0]
        return None

    joints, link = [], roots[0]
    base, pending = _Frame(), _Frame()  # pending: the fixed transforms since the last moving frame
    masses, coms, izzs, radius, fixed_after = [], [], [], None, 0
    while True:
        kids = children.get(link, [])
        if len(kids) > 1:
            raise ValueError(f"{file}: link {link!r} branches into joints {[k.get('name') for k in kids]}: "
                             "not a serial chain")
        if not kids:
            break
        j = kids[0]
        jn, jtype = j.get("name"), j.get("type")
        xyz, rot = origin(f"joint {jn!r}", j)
        angle = _z_angle(f"{file}: joint {jn!r} origin", rot)
        child = j.find("child").get("link")
        if jtype == "fixed":
            pending = pending.then(xyz[:2], angle)
            fixed_after += 1
        elif jtype in ("revolute", "continuous"):
            ax = j.find("axis")
            axis = _nums(f"joint {jn!r} axis xyz", None if ax is None else ax.get("xyz"), 3, (1, 0, 0))
            norm = np.linalg.norm(axis)
            if not (norm > 0 and np.allclose(axis / norm, (0, 0, 1), rtol=0, atol=_ANGLE_TOL)):
                raise ValueError(f"{file}: joint {jn!r} turns about {axis.tolist()}, not about +z: a planar chain's "
                                 "joints turn about parallel z axes")
            lim = None
            if jtype == "revolute":
                el = j.find("limit")
                lo = _nums(f"joint {jn!r} limit lower", None if el is None else el.get("lower"), 1, (0.0,))[0]
                hi = _nums(f"joint {jn!r} limit upper", None if el is None else el.get("upper"), 1, (0.0,))[0]
                if lo > hi:
                    raise ValueError(f"{file}: joint {jn!r}: limit lower {lo!r} exceeds upper {hi!r}")
                lim = (lo, hi)
            if joints:
                step = pending.then(xyz[:2], angle)
                joints.append((jn, (step.xy[0], step.xy[1], step.angle), lim, 0.0))
            else:  # the fixed joints before joint 1 are the base frame; joint 1's own origin its offset
                base = pending
                joints.append((jn, (xyz[0], xyz[1], angle), lim, 0.0))
            mass, com, izz = inertial(child)
            masses.append(mass), coms.append(com), izzs.append(izz)
            r = link_radius(child)
            radius = r if radius is None else radius
            pending, fixed_after = _Frame(), 0
        else:
            raise ValueError(f"{file}: joint {jn!r} is {jtype!r}: a planar chain has revolute (or continuous) joints "
                             "about z and fixed ones only")
        link = child
    if not joints:
        raise ValueError(f"{file}: no revolute or continuous joint: not an arm")
    if fixed_after == 0:
        raise ValueError(f"{file}: no tip: the last link {link!r} has no fixed child link to mark the tip")
    return _build(file, root.get("name") or "arm", joints, pending.xy, masses, coms, izzs,
                  0.0 if radius is None else radius, base)


def _axis_rotation(axis, a):
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s, t = math.cos(a), math.sin(a), 1 - math.cos(a)
    return np.array([[t * x * x + c, t * x * y - s * z, t * x * z + s * y],
                     [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
                     [t * x * z - s * y, t * y * z + s * x, t * z * z + c]])


def _mjcf_rotation(where, el, degrees: bool, seq: str) -> np.ndarray:
    """The rotation matrix of an MJCF element's orientation (quat, euler, axisangle, xyaxes, zaxis)."""
    unit = math.pi / 180 if degrees else 1.0
    given = [k for k in ("quat", "euler", "axisangle", "xyaxes", "zaxis") if el.get(k) is not None]
    if len(given) > 1:
        raise ValueError(f"{where}: more than one orientation ({given})")
    if not given:
        return np.eye(3)
    k = given[0]
    if k == "quat":
        w, x, y, z = _nums(f"{where} quat", el.get(k), 4)
        nq = math.sqrt(w * w + x * x + y * y + z * z)
        if nq == 0:
            raise ValueError(f"{where}: quat is zero")
        w, x, y, z = w / nq, x / nq, y / nq, z / nq
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    if k == "euler":
        angles = _nums(f"{where} euler", el.get(k), 3) * unit
        rot = np.eye(3)
        for ch, a in zip(seq, angles):
            r = _axis_rotation({"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[ch.lower()], a)
            rot = rot @ r if ch.islower() else r @ rot  # lowercase: axes that turn with the frame
        return rot
    if k == "axisangle":
        v = _nums(f"{where} axisangle", el.get(k), 4)
        if np.linalg.norm(v[:3]) == 0:
            raise ValueError(f"{where}: axisangle has a zero axis")
        return _axis_rotation(v[:3], v[3] * unit)
    if k == "xyaxes":
        v = _nums(f"{where} xyaxes", el.get(k), 6)
        x = v[:3] / np.linalg.norm(v[:3])
        y = v[3:] - x * (x @ v[3:])
        y = y / np.linalg.norm(y)
        return np.stack([x, y, np.cross(x, y)], -1)
    z = _nums(f"{where} zaxis", el.get(k), 3)
    z = z / np.linalg.norm(z)
    if np.allclose(z, (0, 0, 1), rtol=0, atol=_ANGLE_TOL):
        return np.eye(3)
    return np.diag([1.0, 1.0, -1.0]) if np.allclose(z, (0, 0, -1)) else np.array([[1, 0, z[0]], [0, 1, z[1]], [0, 0, z[2]]])


def _has_joint(body) -> bool:
    return any(el.tag in ("joint", "freejoint") for el in body.iter())


def load_mjcf(path) -> LoadedArm:
    """Read a planar serial chain from an MJCF file (see the module doc) into a :class:`LoadedArm`.

    The chain is the one body subtree of the world body that holds joints; bodies without a joint
    compose into the next frame; each moving body has one ``hinge`` joint at its origin about
    ``+z`` (``range`` and ``limited`` as MuJoCo reads them; ``ref`` shifts the joint variable);
    orientations (``quat``, ``euler``, ``axisangle``, ``xyaxes``, ``zaxis``; the compiler's
    ``angle`` and ``eulerseq``) must turn about z only; the tip is the last body's site (the one
    named ``tip`` if there are several). Each moving body needs an explicit ``<inertial>`` (MuJoCo
    would otherwise infer it from the geoms, which this reader does not); default classes are not
    read, so a chain element that uses one is refused. The radius is the first link's first
    capsule, cylinder or sphere geom (0 if none)."""
    file = str(path)
    root = _parse(path)
    if root.tag != "mujoco":
        raise ValueError(f"{file}: not an MJCF file (the root element is <{root.tag}>, not <mujoco>)")
    comp = root.find("compiler")
    degrees = (comp.get("angle", "degree") if comp is not None else "degree") != "radian"
    seq = comp.get("eulerseq", "xyz") if comp is not None else "xyz"
    if len(seq) != 3 or any(c not in "xyzXYZ" for c in seq):
        raise ValueError(f"{file}: compiler eulerseq {seq!r} is not three of x, y, z")
    autolimits = (comp.get("autolimits", "true") if comp is not None else "true") == "true"
    unit = math.pi / 180 if degrees else 1.0
    world = root.find("worldbody")
    if world is None:
        raise ValueError(f"{file}: no <worldbody>")

    def pose(where, el):
        xyz = _nums(f"{where} pos", el.get("pos"), 3, (0, 0, 0))
        return xyz, _z_angle(f"{file}: {where}", _mjcf_rotation(f"{file}: {where}", el, degrees, seq))

    joints, base, pending = [], _Frame(), _Frame()
    masses, coms, izzs, radius = [], [], [], None
    current, last_body = world, None
    while True:
        movers = [b for b in current.findall("body") if _has_joint(b)]
        if len(movers) > 1:
            names = [b.get("name") for b in movers]
            where = "the world body" if current is world else f"body {current.get('name')!r}"
            raise ValueError(f"{file}: {where} branches into bodies {names} that hold joints: not a serial chain")
        if not movers:
            break
        body = movers[0]
        bn = body.get("name") or "(unnamed)"
        if body.get("class") is not None or body.get("childclass") is not None:
            raise ValueError(f"{file}: body {bn!r} uses a default class, which load_mjcf does not read")
        xyz, angle = pose(f"body {bn!r}", body)
        own = [el for el in body if el.tag in ("joint", "freejoint")]
        if not own:
            pending = pending.then(xyz[:2], angle)
            current = body
            continue
        if len(own) > 1:
            raise ValueError(f"{file}: body {bn!r} has {len(own)} joints {[j.get('name') for j in own]}: a planar "
                             "serial chain has one hinge per link")
        j = own[0]
        jn = j.get("name") or f"(the joint of body {bn})"
        if j.tag == "freejoint" or j.get("type", "hinge") != "hinge":
            raise ValueError(f"{file}: joint {jn!r} is {'free' if j.tag == 'freejoint' else j.get('type')!r}: a "
                             "planar chain has hinge joints about z only")
        if j.get("class") is not None:
            raise ValueError(f"{file}: joint {jn!r} uses a default class, which load_mjcf does not read")
        axis = _nums(f"joint {jn!r} axis", j.get("axis"), 3, (0, 0, 1))
        norm = np.linalg.norm(axis)
        if not (norm > 0 and np.allclose(axis / norm, (0, 0, 1), rtol=0, atol=_ANGLE_TOL)):
            raise ValueError(f"{file}: joint {jn!r} turns about {axis.tolist()}, not about +z: a planar chain's "
                             "joints turn about parallel z axes")
        jpos = _nums(f"joint {jn!r} pos", j.get("pos"), 3, (0, 0, 0))
        if np.any(np.abs(jpos[:2]) > _ANGLE_TOL):
            raise ValueError(f"{file}: joint {jn!r} is not at its body's origin (pos {jpos.tolist()}); put the body "
                             "frame on the joint")
        ref = _nums(f"joint {jn!r} ref", j.get("ref"), 1, (0.0,))[0] * unit
        rng = j.get("range")
        limited = j.get("limited", "auto")
        if limited not in ("true", "false", "auto"):
            raise ValueError(f"{file}: joint {jn!r}: limited must be true, false or auto, got {limited!r}")
        is_limited = limited == "true" or (limited == "auto" and autolimits and rng is not None)
        lim = None
        if is_limited:
            lo, hi = _nums(f"joint {jn!r} range", rng, 2) * unit
            if lo > hi:
                raise ValueError(f"{file}: joint {jn!r}: range {lo!r} > {hi!r}")
            lim = (lo, hi)
        if joints:
            step = pending.then(xyz[:2], angle)
            joints.append((jn, (step.xy[0], step.xy[1], step.angle), lim, ref))
        else:
            base = pending
            joints.append((jn, (xyz[0], xyz[1], angle), lim, ref))
        inertial = body.find("inertial")
        if inertial is None:
            raise ValueError(f"{file}: body {bn!r} has no <inertial> (MuJoCo would infer one from its geoms); "
                             "load_mjcf reads explicit inertials only")
        ixyz = _nums(f"body {bn!r} inertial pos", inertial.get("pos"), 3)
        irot = _mjcf_rotation(f"{file}: body {bn!r} inertial", inertial, degrees, seq)
        mass = _nums(f"body {bn!r} inertial mass", inertial.get("mass"), 1)[0]
        if inertial.get("diaginertia") is not None:
            tensor = np.diag(_nums(f"body {bn!r} diaginertia", inertial.get("diaginertia"), 3))
        elif inertial.get("fullinertia") is not None:
            a, b, c, d, e, f = _nums(f"body {bn!r} fullinertia", inertial.get("fullinertia"), 6)
            tensor = np.array([[a, d, e], [d, b, f], [e, f, c]])
        else:
            raise ValueError(f"{file}: body {bn!r}: the <inertial> needs diaginertia or fullinertia")
        masses.append(mass), coms.append(ixyz[:2]), izzs.append(float((irot @ tensor @ irot.T)[2, 2]))
        if radius is None:
            for g in body.findall("geom"):
                if g.get("type", "sphere") in ("capsule", "cylinder", "sphere") and g.get("size") is not None:
                    radius = float(_nums(f"geom {g.get('name')!r} size", g.get("size").split()[0], 1)[0])
                    break
        pending, current, last_body = _Frame(), body, body
    if not joints:
        raise ValueError(f"{file}: no hinge joint: not an arm")
    sites = last_body.findall("site")
    named = [s for s in sites if s.get("name") == "tip"]
    if not named and len(sites) != 1:
        raise ValueError(f"{file}: no tip: the last body {last_body.get('name')!r} needs one site (or one named 'tip'); "
                         f"it has {len(sites)}")
    tip = _nums("the tip site pos", (named or sites)[0].get("pos"), 3, (0, 0, 0))
    return _build(file, root.get("model") or "arm", joints, tip[:2], masses, coms, izzs,
                  0.0 if radius is None else radius, base)


# --------------------------------------------------------------------------------------------
# Simulated execution
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SimResult:
    """What :func:`simulate` saw.

    Attributes:
      tracking_error: the largest distance [m] between the simulated tip at each sample's time and
        the sample's point (the last cycle).
      contact_steps: simulation steps with a contact closer than the scene's clearance (MuJoCo's
        contacts, ``data.ncon``, through the obstacles' margins): jaxmorph's collision test, in
        continuous time.
      touch_steps: steps with a contact at which the shapes overlap (distance < 0).
      min_distance: the smallest link-to-obstacle (or link-to-link) distance among those contacts
        [m]; ``inf`` if nothing came within the clearance.
      pairs: the geom pairs (names) that came within the clearance.
      feasible_share: the share of the samples that jaxmorph's checks call feasible.
      period: the cycle time [s]; steps: simulation steps run; peak_torque: ``(n,)`` the largest
        commanded torque per joint [N m].
      t, tip, q_desired, q: ``(steps,)`` times, ``(steps, 2)`` simulated tip positions and
        ``(steps, n)`` desired and simulated joint variables.
    """

    tracking_error: float
    contact_steps: int
    touch_steps: int
    min_distance: float
    pairs: tuple
    feasible_share: float
    period: float
    steps: int
    peak_torque: np.ndarray
    t: np.ndarray = field(repr=False)
    tip: np.ndarray = field(repr=False)
    q_desired: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)

    @property
    def collided(self) -> bool:
        """Whether any contact closer than the clearance occurred."""
        return self.contact_steps > 0


def _in_limits(q, limits):
    """Each joint's path ``q`` (N,) made continuous, shifted by whole turns to keep most of it (and
    then the least excess) inside its limits."""
    q = np.unwrap(q, axis=0)
    for j, lim in enumerate(limits):
        if lim is None:
            continue
        lo, hi = lim
        best = None
        for k in range(-3, 4):
            v = q[:, j] + 2 * np.pi * k
            excess = np.maximum(lo - v, 0) + np.maximum(v - hi, 0)
            key = (np.count_nonzero(excess > 0), excess.sum())
            if best is None or key < best[0]:
                best = (key, v)
        q[:, j] = best[1]
    return q


_JITTED: dict = {}


def _jit(fn, static_argnums):
    """``fn`` compiled once per process (one program instead of one per eager operation)."""
    if fn not in _JITTED:
        _JITTED[fn] = jax.jit(fn, static_argnums=static_argnums)
    return _JITTED[fn]


def simulate(design, problem, mass=None, n_points: int | None = None, period: float | None = None,
             speed: float | None = None, cycles: int = 1, timestep: float = 5e-4, bandwidth: float = 60.0) -> SimResult:
    """Run ``problem``'s path in MuJoCo on the exported MJCF of ``design``; report the tracking
    error and the contacts.

    The joint path is jaxmorph's: the IK postures of the problem's samples
    (:func:`~jaxmorph.cell.sample_status` on the branch the problem scores, for an
    :class:`~jaxmorph.cell.ArmSpace`; :func:`~jaxmorph.arms.inverse_kinematics` for an
    :class:`~jaxmorph.arms.NLinkSpace`), each joint kept continuous and inside its limits where it
    can be, timed at a constant tip speed by :func:`~jaxmorph.dynamics.joint_trajectory`. The
    controller is computed torque: jaxmorph's :func:`~jaxmorph.dynamics.inverse_dynamics` torques
    along that trajectory as feed-forward, plus a PD on the joint error with gains
    ``M_ii (bandwidth^2, 2 bandwidth)`` (``M`` MuJoCo's mass matrix at the start), through the
    model's torque motors; MuJoCo integrates its own dynamics with its joint limits and contacts.
    Between samples the reference is a cubic Hermite spline through the postures and velocities.

    Args:
      design: the space's full design (as :func:`mjcf`).
      problem: a :class:`~jaxmorph.problem.Problem` on an ArmSpace, BoxSpace or NLinkSpace, with a
        closed path task.
      mass: the mass model (default as :func:`mjcf`).
      n_points: path samples (default the problem's).
      period, speed: the timing (at most one); default the problem's ``dynamics`` timing, else a
        period of 2 s.
      cycles: path cycles to run (the tracking error is measured on the last).
      timestep: MuJoCo's time step [s]; bandwidth: the PD's natural frequency [rad/s].
    """
    import jax.numpy as jnp
    import mujoco

    from jaxmorph.arms import NLinkSpace, inverse_kinematics
    from jaxmorph.cell import ArmSpace, postures, sample_status
    from jaxmorph.dynamics import inverse_dynamics, joint_trajectory
    from jaxmorph.problem import Problem
    from jaxmorph.spaces import BoxSpace

    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    if period is not None and speed is not None:
        raise ValueError(f"give at most one of period and speed, got period={period!r} and speed={speed!r}")
    cycles = _checks.check_int("cycles", cycles, minimum=1)
    _checks.check_positive_finite("timestep", timestep)
    _checks.check_positive_finite("bandwidth", bandwidth)
    if n_points is not None:
        problem = problem.replace(n_points=_checks.check_int("n_points", n_points, minimum=5))
    space, scene, model = _resolve(problem, mass)
    if isinstance(space, BoxSpace):  # the paper's arm: the free 2R at the origin
        space, design = ArmSpace(), np.r_[_full_design(design, space)[:2], np.zeros(5)]
        problem = problem.replace(space=space)
    arm = _arm_of(design, space, model, "simulated")
    d = _full_design(design, space)
    with jax.enable_x64(True):
        if isinstance(space, ArmSpace):
            st = sample_status(problem, d)
            points = st["points"]
            theta = np.asarray(_jit(postures, (2,))(jnp.asarray(d), jnp.asarray(points), st["down"])[0], np.float64)
            feasible = float(np.mean(st["status"] == 0))
        else:
            points = np.asarray(problem.task.sample(problem.n_points), np.float64)
            ik = inverse_kinematics(jnp.asarray(arm.lengths), jnp.asarray(points), offsets=jnp.asarray(arm.offsets))
            theta = np.asarray(ik.angles, np.float64) + arm.offsets
            feasible = float(np.mean(np.asarray(ik.reachable)))
        q = _in_limits(theta - arm.offsets, arm.limits)
        timing = dict(period=period, speed=speed)
        if period is None and speed is None:
            dyn = problem.dynamics
            timing = dict(period=dyn.period, speed=dyn.speed) if dyn is not None else dict(period=2.0, speed=None)
        traj = _jit(joint_trajectory, ())(jnp.asarray(q), jnp.asarray(points), timing["speed"], timing["period"])
        t_k, qd_k, qdd_k = (np.asarray(x, np.float64) for x in (traj.t, traj.qd, traj.qdd))
        tau_k = np.asarray(_jit(inverse_dynamics, ())(jnp.asarray(arm.lengths), jnp.asarray(q + arm.offsets), traj.qd,
                                                      traj.qdd, model, jnp.asarray(arm.base_angle)), np.float64)
    cycle = float(np.sum(np.asarray(traj.dt)))
    # one more knot closes the cycle (a joint that turns a full revolution comes back a turn on)
    wrap = (q[0] - q[-1] + np.pi) % (2 * np.pi) - np.pi
    q_ext = np.vstack([q, q[-1] + wrap])
    drift = q_ext[-1] - q[0]
    tk = np.r_[t_k, cycle]
    qd_ext, tau_ext = np.vstack([qd_k, qd_k[:1]]), np.vstack([tau_k, tau_k[:1]])

    def reference(t):
        c, s = divmod(t, cycle)
        k = min(int(np.searchsorted(tk, s, side="right")) - 1, len(tk) - 2)
        h = tk[k + 1] - tk[k]
        u = (s - tk[k]) / h
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        qr = h00 * q_ext[k] + h10 * h * qd_ext[k] + h01 * q_ext[k + 1] + h11 * h * qd_ext[k + 1] + c * drift
        d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
        qdr = (d00 * q_ext[k] + d01 * q_ext[k + 1]) / h + d10 * qd_ext[k] + d11 * qd_ext[k + 1]
        return qr, qdr, (1 - u) * tau_ext[k] + u * tau_ext[k + 1]

    text = _mjcf_text(arm, _tube_ixx(arm.lengths, model), scene, float(np.asarray(model.gravity)), min_radius=1e-6)
    m = mujoco.MjModel.from_xml_string(text)
    m.opt.timestep = timestep
    data = mujoco.MjData(m)
    data.qpos[:], data.qvel[:] = q[0], qd_k[0]
    mujoco.mj_forward(m, data)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, data, full)
    kp, kd = np.diag(full) * bandwidth**2, np.diag(full) * 2 * bandwidth
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}" for g in range(m.ngeom)]
    clearance = float(scene.clearance) if scene is not None else 0.0
    steps = int(math.ceil(cycles * cycle / timestep))
    ts, tips, qs, qrefs = np.zeros(steps + 1), np.zeros((steps + 1, 2)), np.zeros((steps + 1, arm.n)), np.zeros((steps + 1, arm.n))
    ts[0], tips[0], qs[0], qrefs[0] = 0.0, data.site_xpos[site][:2], data.qpos, q[0]
    contact_steps = touch_steps = 0
    min_dist, pairs, peak = math.inf, set(), np.zeros(arm.n)
    for i in range(1, steps + 1):
        qr, qdr, ff = reference(data.time)
        data.ctrl[:] = ff + kp * (qr - data.qpos) + kd * (qdr - data.qvel)
        peak = np.maximum(peak, np.abs(data.ctrl))
        mujoco.mj_step(m, data)
        ts[i], tips[i], qs[i], qrefs[i] = data.time, data.site_xpos[site][:2], data.qpos, reference(data.time)[0]
        near = touch = False
        for c in data.contact[:data.ncon]:
            if c.dist < clearance:
                near = True
                touch |= c.dist < 0
                min_dist = min(min_dist, float(c.dist))
                pairs.add(tuple(sorted((names[c.geom1], names[c.geom2]))))
        contact_steps += near
        touch_steps += touch
    # the tracking error at the samples' times of the last cycle
    last = (cycles - 1) * cycle + t_k
    sim_tip = np.stack([np.interp(last, ts, tips[:, 0]), np.interp(last, ts, tips[:, 1])], -1)
    err = float(np.max(np.linalg.norm(sim_tip - points, axis=-1)))
    return SimResult(err, int(contact_steps), int(touch_steps), min_dist, tuple(sorted(pairs)), feasible, cycle, steps,
                     peak, ts, tips, qrefs, qs)
