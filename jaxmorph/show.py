"""A picture of an arm (2R or n links) in its work cell: :func:`draw`.

The obstacles, the task path, the reachable annulus about the base, the arm at a few postures along
the path (link capsules to scale) and every path sample coloured by what happens there
(:func:`jaxmorph.cell.sample_status`). Matplotlib is imported only when a figure is drawn, with
the non-interactive Agg backend.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, ground_truth
from jaxmorph.cell import STATUS_NAMES, ArmSpace, _status, sample_status
from jaxmorph.problem import Problem
from jaxmorph.regions import AnnulusRegion, DiscRegion, PolygonRegion, Polyline, RectangleRegion, Spline
from jaxmorph.reward import reward_from_terms
from jaxmorph.scene import Disc, HalfPlane, Polygon
from jaxmorph.tasks import Points

__all__ = ["draw"]

_STATUS_COLORS = ("tab:green", "tab:gray", "tab:orange", "tab:red")


def _clip(corners, point, normal):
    """The part of the convex polygon ``corners`` behind the line (``normal . (p - point) <= 0``)."""
    s = (corners - point) @ normal
    out = []
    for i in range(len(corners)):
        j = (i + 1) % len(corners)
        if s[i] <= 0:
            out.append(corners[i])
        if (s[i] < 0) != (s[j] < 0) and s[i] != s[j]:
            out.append(corners[i] + s[i] / (s[i] - s[j]) * (corners[j] - corners[i]))
    return np.array(out)


def draw(problem, design=None, path=None, n_poses: int = 8):
    """A matplotlib Figure of ``problem``'s arm (an :class:`~jaxmorph.cell.ArmSpace`) in its cell.

    Args:
      problem: a :class:`~jaxmorph.problem.Problem` whose space is an ArmSpace.
      design: the full design (``space.design_names``: ``(7,)`` for 2R, ``(2n + 3,)`` for n links); ``None`` draws the
        ground-truth optimum (:func:`jaxmorph.ground_truth.optimum`, float64), for a space of at most
        two design variables.
      path: where to write the figure as a PNG (atomically), if given.
      n_poses: postures drawn, spread evenly along the path.
    """
    from jaxmorph.report import _plt, _save

    if not isinstance(problem, Problem) or not isinstance(problem.space, ArmSpace):
        raise TypeError(f"problem must be a jaxmorph.Problem with an ArmSpace, got {problem!r}")
    _checks.check_int("n_poses", n_poses, minimum=0)
    space = problem.space
    if design is None:
        if space.dim > 2:
            raise ValueError(f"design=None draws the ground-truth optimum, which needs at most 2 design variables; "
                             f"this space has {space.dim}: pass design")
        design = ground_truth.optimum(problem, x64=True).design
    s = sample_status(problem, design)  # checks the design
    design = np.asarray(design, np.float64)
    pts, joints, status = s["points"], s["joints"], s["status"]
    n = space.n
    base = design[n:n + 2]
    status_of = _status
    if n >= 3:
        from jaxmorph.nlink_cell import _status as status_of
    with jax.enable_x64(True):
        reward = float(reward_from_terms(status_of(problem, jnp.asarray(design))[0], problem.kind))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    # the view: the path, the arm and the bounded obstacles, with a margin
    shapes = [np.asarray(o.center) + float(o.radius) * np.array([[-1, -1], [1, 1]]) if isinstance(o, Disc)
              else np.asarray(o.vertices) for o in space.scene.obstacles if not isinstance(o, HalfPlane)]
    # ... and the foot of the base on each half-plane's line, so that a strip of it shows
    feet = [base - np.dot(base - o.point, o.normal) * np.asarray(o.normal) for o in space.scene.obstacles
            if isinstance(o, HalfPlane)]
    extent = np.concatenate([pts, joints.reshape(-1, 2), *shapes, np.reshape(feet, (-1, 2))])
    lo, hi = extent.min(0), extent.max(0)
    lo, hi = lo - 0.1 * (hi - lo).max(), hi + 0.1 * (hi - lo).max()
    box = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
    obstacle = dict(facecolor="0.55", edgecolor="0.3", alpha=0.6, zorder=1)
    for o in space.scene.obstacles:
        if isinstance(o, Disc):
            ax.add_patch(plt.Circle(np.asarray(o.center), float(o.radius), **obstacle))
        elif isinstance(o, Polygon):
            ax.add_patch(plt.Polygon(np.asarray(o.vertices), closed=True, **obstacle))
        elif isinstance(o, HalfPlane):
            part = _clip(box, np.asarray(o.point, np.float64), np.asarray(o.normal, np.float64))
            if len(part) >= 3:
                ax.add_patch(plt.Polygon(part, closed=True, hatch="//", **obstacle))
    ax.add_patch(plt.Rectangle((0, 0), 0, 0, label="obstacle", **obstacle))  # one legend entry for all
    t = np.linspace(0, 2 * np.pi, 361)
    if n == 2:
        radii = ((abs(design[0] - design[1]), "r_min = |L1 − L2|"), (design[0] + design[1], "r_max = L1 + L2"))
    else:
        lengths = design[:n]
        radii = ((max(0.0, lengths.max() - (lengths.sum() - lengths.max())), "r_min"), (lengths.sum(), "r_max = ΣL"))
    for rad, lab in radii:
        ax.plot(base[0] + rad * np.cos(t), base[1] + rad * np.sin(t), "--", color="0.4", lw=1,
                label=f"{lab} = {rad:.3f} m", zorder=2)
    task = problem.task
    if isinstance(task, (Points, Polyline, Spline)) or not isinstance(task, (DiscRegion, AnnulusRegion,
                                                                            RectangleRegion, PolygonRegion)):
        # a path (a region shows as its coloured samples alone)
        closed = not isinstance(task, (Points, Polyline, Spline)) or (isinstance(task, (Polyline, Spline))
                                                                      and task.closed)
        ring = np.concatenate([pts, pts[:1]]) if closed else pts
        ax.plot(ring[:, 0], ring[:, 1], color="tab:green", lw=1, alpha=0.5, label="task path", zorder=2)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.tight_layout(rect=(0, 0, 0.7, 1))  # room on the right for the legend
    ax.apply_aspect()
    width_pt = ax.get_window_extent().width * 72 / fig.dpi
    lw = max(2 * float(space.radius) * width_pt / (hi[0] - lo[0]), 1.5)  # a capsule's width, in points
    for i in np.linspace(0, len(pts), n_poses, endpoint=False).astype(int):
        c = "tab:blue" if status[i] == 0 else _STATUS_COLORS[status[i]]
        ax.plot(joints[i, :, 0], joints[i, :, 1], "-", color=c, lw=lw, alpha=0.35, solid_capstyle="round", zorder=3)
        ax.plot(joints[i, :, 0], joints[i, :, 1], "o", color="k", ms=3, zorder=4)
    side = ("elbow down" if s["down"] else "elbow up") if n == 2 else f"{n} links, {'down' if s['down'] else 'up'} start"
    ax.plot([], [], "-o", color="tab:blue", lw=3, ms=3, label=f"arm ({side})")
    for code, (name, color) in enumerate(zip(STATUS_NAMES, _STATUS_COLORS)):
        share = float(np.mean(status == code))
        ax.scatter(pts[status == code, 0], pts[status == code, 1], s=9, color=color, zorder=5,
                   label=f"{name}: {share:.1%}")
    ax.plot(*base, "ks", ms=7, zorder=6)
    values = ", ".join(f"{space.design_names[i]} = {design[i]:.4f}" for i in space.free)
    ax.set_title(f"{values}\n{problem.kind} reward {reward:.4f}", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    if path is not None:
        _save(fig, path, crop=True)  # closes the figure (it is still returned, complete)
    return fig
