"""The worked example of docs/cell.md: an arm on a bench, tracking a rectangle on a shelf beside a post.

Run:  python benchmarks/cell_example.py [--figures docs/figures]

1. The unconstrained optimum: the plain ``ArmSpace()`` (link lengths only, no limits or obstacles),
   by ``jaxmorph.ground_truth.optimum``.
2. That design in the real cell (floor, post, joint limits, link capsules, best elbow branch): the
   share of the path it loses to each cause.
3. The optimum of the real cell, and its losses.
4. The constrained optimum's margin: its rewards with either length moved by 0.1 mm.
5. The same two optima with the ground truth's default settings (finer, slower), for comparison.
6. Both designs drawn in the cell by ``jaxmorph.show.draw`` (``cell_unconstrained.png``,
   ``cell_constrained.png``).

The numbers printed are the ones quoted in docs/cell.md (the page's code computes them the same way).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import header  # noqa: E402

import jaxmorph as jm  # noqa: E402
from jaxmorph import ground_truth, show  # noqa: E402
from jaxmorph.reward import reward_from_terms  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SEARCH = dict(x64=True, resolution=101, n_starts=2, tol=1e-6)  # the settings of docs/cell.md
LOSSES = ("coverage", "lost_unreachable", "lost_joint_limit", "lost_collision", "branch_down")


def problems():
    """``(unconstrained, cell)``: the same task and reward, the plain space and the real cell."""
    shelf = jm.Rectangle(0.40, 0.20, center=(0.05, 0.40))
    scene = jm.Scene((jm.HalfPlane((0.0, -0.05), (0.0, 1.0)), jm.Disc((-0.05, 0.12), 0.05)), clearance=0.01)
    cell = jm.ArmSpace(limits=[(0.0, np.pi), (-2.2, 2.2)], radius=0.02, scene=scene, branch="best")
    free = jm.Problem(shelf, jm.ArmSpace(), kind="hybrid", n_points=240)
    return free, free.replace(space=cell)


def shares(t) -> str:
    return ", ".join(f"{k} {float(getattr(t, k)):.4f}" for k in LOSSES)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"), help="folder of the two PNGs")
    args = ap.parse_args(argv)
    print(header())
    t0 = time.perf_counter()
    free, real = problems()
    terms = jax.jit(lambda prob, a: prob.terms(a))
    designs = {}
    for name, prob in (("unconstrained", free), ("constrained", real)):
        gt = ground_truth.optimum(prob, **SEARCH)
        designs[name] = gt.design
        with jax.enable_x64(True):
            t = terms(real, real.space.from_design(gt.design))
        reward = float(reward_from_terms(t, real.kind))
        print(f"\n{name} optimum: L1 = {gt.design[0]:.4f} m, L2 = {gt.design[1]:.4f} m "
              f"(reward {gt.reward:.5f} in its own problem, {reward:.5f} in the cell)")
        print("  in the cell: " + shares(t))
    print("\nthe constrained optimum's lengths moved by 0.1 mm:")
    for i, step in ((0, 1e-4), (0, -1e-4), (1, 1e-4), (1, -1e-4)):
        moved = designs["constrained"].copy()
        moved[i] += step
        with jax.enable_x64(True):
            t = terms(real, real.space.from_design(moved))
        print(f"  L{i + 1} {1e3 * step:+.1f} mm: reward {float(reward_from_terms(t, real.kind)):.5f}, {shares(t)}")
    print("\nwith the ground truth's default settings (401 x 401 grid, 8 starts, tol 1e-10):")
    for name, prob in (("unconstrained", free), ("constrained", real)):
        gt = ground_truth.optimum(prob, x64=True)
        with jax.enable_x64(True):
            t = terms(real, real.space.from_design(gt.design))
        print(f"  {name}: L1 = {gt.design[0]:.4f} m, L2 = {gt.design[1]:.4f} m, reward {gt.reward:.5f} in its "
              f"own problem; in the cell: {shares(t)}")
    out = Path(args.figures)
    out.mkdir(parents=True, exist_ok=True)
    for name, design in designs.items():
        show.draw(real, design, out / f"cell_{name}.png")
        print(f"wrote {out / f'cell_{name}.png'}")
    print(f"\n({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
