"""The worked example of docs/export.md: docs/cell.md's constrained optimum exported, loaded in
MuJoCo, run along its path, and drawn.

Run:  python benchmarks/export_example.py [--out DIR] [--figures docs/figures]

1. The constrained optimum of the real cell (``jaxmorph.ground_truth.optimum`` with docs/cell.md's
   settings) and the unconstrained one.
2. Both exported to URDF and MJCF (``cell_arm.urdf``, ``cell_arm.xml`` in --out), read back and
   compared with the design.
3. Both run along the path in MuJoCo by ``jaxmorph.export.simulate`` (N = 120): tracking error,
   contacts, the geom pairs in contact.
4. Figures: ``export_postures.png``, postures of the constrained optimum along the path rendered
   offscreen by MuJoCo (``MUJOCO_GL=egl``; where no OpenGL context can be made, the arm is drawn
   from MuJoCo's kinematics with matplotlib), and ``export_tracking.png``, the simulated tips of
   both designs over the path, contacts marked.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _common import header  # noqa: E402
from cell_example import SEARCH, problems  # noqa: E402

from jaxmorph import export, ground_truth  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _frames(xml: str, qs, size=(360, 360)):
    """MuJoCo's offscreen renders of the model at each joint vector, seen from above; None if no
    OpenGL context can be made."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    try:
        renderer = mujoco.Renderer(m, *size)
    except Exception as exc:  # no EGL / OSMesa here
        print(f"(no offscreen OpenGL: {type(exc).__name__}: {exc}; drawing with matplotlib instead)")
        return None
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (0.05, 0.25, 0.0)
    cam.distance, cam.elevation, cam.azimuth = 1.5, -90.0, 90.0
    out = []
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        renderer.update_scene(d, cam)
        out.append(renderer.render().copy())
    renderer.close()
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=".", help="folder of the exported files (default: here)")
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"), help="folder of the two PNGs")
    args = ap.parse_args(argv)
    print(header())
    t0 = time.perf_counter()
    free, real = problems()
    designs = {"constrained": ground_truth.optimum(real, **SEARCH).design,
               "unconstrained": ground_truth.optimum(free, **SEARCH).design}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    best = designs["constrained"]
    xml = export.mjcf(best, real, path=out / "cell_arm.xml")
    export.urdf(best, real, path=out / "cell_arm.urdf")
    for load, f in ((export.load_mjcf, "cell_arm.xml"), (export.load_urdf, "cell_arm.urdf")):
        arm = load(out / f)
        print(f"{f}: lengths {arm.lengths.tolist()}, limits {arm.limits}, radius {arm.radius}, masses "
              f"{np.round(arm.mass, 4).tolist()} kg; design read back exactly: {bool(np.all(arm.design == best))}")
    runs = {}
    for name, d in designs.items():
        r = export.simulate(d, real, n_points=120)
        runs[name] = r
        print(f"{name}: L = ({d[0]:.4f}, {d[1]:.4f}) m, feasible share {r.feasible_share:.4f}; in MuJoCo over "
              f"{r.period:.2f} s: tracking error {1e3 * r.tracking_error:.2f} mm, steps within the clearance "
              f"{r.contact_steps} of {r.steps}, touching {r.touch_steps}, closest {r.min_distance:.4f} m, pairs {r.pairs}")
    from jaxmorph.report import _plt, _save

    plt = _plt()
    figs = Path(args.figures)
    figs.mkdir(parents=True, exist_ok=True)
    run = runs["constrained"]
    picks = np.linspace(0, len(run.t) - 1, 5)[:-1].astype(int)
    frames = _frames(xml, run.q[picks])
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.4))
    for ax, k, img in zip(axes, picks, frames or [None] * 4):
        if img is not None:
            ax.imshow(img)
            ax.set_xticks([]), ax.set_yticks([])
        else:  # MuJoCo's own kinematics, drawn
            import mujoco

            m = mujoco.MjModel.from_xml_string(xml)
            dd = mujoco.MjData(m)
            dd.qpos[:] = run.q[k]
            mujoco.mj_kinematics(m, dd)
            pts = np.array([dd.xpos[m.body("link1").id], dd.xpos[m.body("link2").id], dd.site_xpos[0]])
            ax.plot(pts[:, 0], pts[:, 1], "o-", lw=4)
            ax.set_aspect("equal")
        ax.set_title(f"t = {run.t[k]:.2f} s")
    fig.suptitle("the exported constrained optimum in MuJoCo, along its path (seen from above)")
    print(f"wrote {_save(fig, figs / 'export_postures.png')}")
    fig, ax = plt.subplots(figsize=(6, 5))
    st = real.replace(n_points=120)
    pts = np.asarray(st.task.sample(120))
    ax.plot(*np.vstack([pts, pts[:1]]).T, "k--", lw=1, label="task path")
    for name, color in (("constrained", "tab:blue"), ("unconstrained", "tab:red")):
        r = runs[name]
        ax.plot(r.tip[:, 0], r.tip[:, 1], color=color, lw=1.5,
                label=f"{name}: error {1e3 * r.tracking_error:.1f} mm, {r.touch_steps} steps touching")
    for ob in real.space.scene.obstacles:
        if hasattr(ob, "radius"):
            ax.add_patch(plt.Circle(np.asarray(ob.center), float(ob.radius), color="0.6"))
    ax.axhspan(-0.15, -0.05, color="0.8")
    ax.set_aspect("equal"), ax.set_xlim(-0.4, 0.5), ax.set_ylim(-0.15, 0.6), ax.legend(fontsize=8, loc="lower right")
    ax.set_title("simulated tip paths (MuJoCo, computed torque)")
    print(f"wrote {_save(fig, figs / 'export_tracking.png')}")
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
